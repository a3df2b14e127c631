"""Shonan paper (000_…), Table 1 (Sec. 5.1): SA from a Haar-random point of SO(5)^n on the
SLAM benchmarks, its terminal level p, lambda_min >= -1e-4 at termination, and f_SDP.

Weights. The paper ran GTSAM's C++ Shonan code of 2020 on the g2o files; that code kept every
measurement (Table 1's m counts cubicle's 16869 edges, duplicates included) and converted each
Pose3 noise model with ``ConvertPose3NoiseModel``: kappa = 1/sigma^2 when the three rotation
sigmas are equal, and kappa = 1 (``defaultToUnit``) otherwise; its printed f_SDP is GTSAM's
cost 0.5 sum kappa ||R_j - R_i R_ij||^2. That is :func:`shonan_bench.paper.table1_problem`
(``weights="isotropic"``) and ``Problem.gtsam_error_from_cost``. The evidence: smallGrid3D
(sigma = 0.2 on every edge) gives 484.976, printed 4.850e2, while unit weights give 19.40 and our
cost f (no 0.5) 969.95; sphere2500 and parking-garage have anisotropic rotation noise on every
edge, so the paper's code used unit weights there, and cubicle mixes both (6099 isotropic edges).

Rows that cannot match. The printed f_SDP of sphere (5.024), garage (0.2043) and cubicle
(31.29) lie above the certified optimum of the same problem (4.432858, 0.001291839,
30.26189): a cost above f(R) >= f* >= f_SDP is not the SDP optimum, but the cost of a point
the paper's lambda_min test accepted, which can lie up to 0.5 d n |lambda_min| above it
(0.63, 0.29 and 0.83 with the printed lambda_min; cubicle's gap, 1.03, exceeds even that).
None of the other readings tried (kappa from the information trace, unit weights,
1/sigma_z^2, the smallest eigenvalue of the rotation information, with f or 0.5 f) gives the
printed values as optima either. So these rows assert that the run's proven bracket
[lower bound, cost] holds the lowest value we have certified (a measured constant), and that
the printed value lies above the bracket, instead of matching it. The paper's terminal p for
sphere is 6; from these seeds ours is 5 (a single run's terminal level depends on the start and
on where the local solver stops, not only on the problem). The extracted paper text lost the
torus row, so torus3D has no published value.
"""

import functools
import math

import pytest
from paper_values import SHONAN_TABLE1

import shonan_gtsam as sg
from conftest import local
from shonan_bench import paper
from shonan_gtsam import Status

pytestmark = pytest.mark.regression

#: The lowest cost we have certified in the paper's convention (GTSAM's 0.5 sum kappa
#: ||.||^2), and our terminal level p from init="random", seed=0 (measured here). cubicle's
#: value was once 30.2618855, a point inside the bracket [30.2618851, 30.2620326] of the
#: older, looser proof (PRECISION_LIMIT there); the a-posteriori margin now certifies it at
#: [30.2620250, 30.2620326] (2.5e-7 relative), and the value is that run's cost.
MEASURED = {
    "smallGrid3D": (484.97607268, 5),
    "parking-garage": (0.0012918389741, 5),
    "sphere2500": (4.4328576147, 5),
    "cubicle": (30.2620325611, 5),
    "torus3D": (12188.386284, 5),
}
#: Relative rounding of the MEASURED constants.
ROUNDING = 1e-9
#: Rows whose published terminal level ours does not reproduce.
P_DIFFERS = {"sphere2500"}
#: The paper's lambda_min test (Sec. 5.1).
LAMBDA_THRESHOLD = -1e-4
#: Half a unit of the 4th significant digit of the printed f_SDP (x.xxx e k).
PRINTED_DIGITS = 4

ROWS = [
    pytest.param("smallGrid3D", id="shonan-table1-smallGrid"),
    pytest.param("parking-garage", id="shonan-table1-garage"),
    pytest.param("sphere2500", id="shonan-table1-sphere", marks=pytest.mark.slow),
    pytest.param("cubicle", id="shonan-table1-cubicle", marks=pytest.mark.slow),
    pytest.param("torus3D", id="shonan-table1-torus", marks=pytest.mark.slow),
]


@functools.cache
def solved(name):
    problem = paper.table1_problem(local(name))
    return problem, sg.solve(problem, method="SA", init="random", seed=0, eigenpair=True)


def half_unit(value: float) -> float:
    """Half a unit in the last digit of ``value`` printed with PRINTED_DIGITS digits."""
    return 0.5 * 10.0 ** (math.floor(math.log10(abs(value))) - PRINTED_DIGITS + 1)


@pytest.mark.parametrize("name", ROWS)
def test_terminal_level(name):
    """SA starts at p = 5 (Haar-random) and terminates at the measured level, the paper's
    except on sphere (6)."""
    _, result = solved(name)
    assert result.levels[0].p == paper.P_MIN
    assert result.p == MEASURED[name][1]
    published = SHONAN_TABLE1[name]["p"]
    if published is not None:
        assert (result.p == published) == (name not in P_DIFFERS)


@pytest.mark.parametrize("name", ROWS)
def test_lambda_min_at_termination(name):
    """lambda_min >= -1e-4 at termination (the paper's test); our proven bound certifies the
    result on every row, cubicle included (kappa from 1 to 400: the old margin, d n times
    Demmel's bound, stopped it at the floating-point limit, relative bound 5e-6; the
    a-posteriori residual bound of docs/certification.md certifies it at 1e-6)."""
    _, result = solved(name)
    assert result.lambda_min >= LAMBDA_THRESHOLD
    assert result.status is Status.CERTIFIED


@pytest.mark.parametrize("name", ROWS)
def test_f_sdp(name):
    """f_SDP in the paper's convention: this run's proven bracket [lower bound, cost] holds
    the lowest certified value; smallGrid matches the print to its precision; elsewhere the
    printed value lies above the bracket (module docstring)."""
    problem, result = solved(name)
    ours, lower = (
        problem.gtsam_error_from_cost(result.cost),
        problem.gtsam_error_from_cost(result.lower_bound),
    )
    reference = MEASURED[name][0]
    assert lower <= reference * (1 + ROUNDING) and reference <= ours * (1 + ROUNDING)
    published = SHONAN_TABLE1[name]["f_sdp"]
    if name == "smallGrid3D":
        assert abs(ours - published) <= half_unit(published)
    elif published is not None:
        assert published - ours > half_unit(published)
