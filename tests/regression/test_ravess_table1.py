"""RAveSS paper (001_…), Table 1: f* = -(3n + 2 sum tr(R~_ij R_j R_i^T)) at the certified
optimum of the rotation-only SLAM graphs (kappa = 1, the first measurement per pair, as that
paper kept), to the printed precision (3 decimals).

Both readings of the files are checked. Built from the quaternions as printed (not
re-normalized, :func:`shonan_bench.paper.ravess_objective` with the norms), every row
rounds to the published value: that is the reading the paper used. Re-normalized (how this
package and GTSAM read a file), f* is the value SE-Sync and RAveSS's own code agree on to
1e-4 (../shared/datasets/README.md); for Garage and Cubicle it then differs from the print
by more than half a unit of the last decimal. SE-Sync's sphere2500 is not a Table 1 row (the
paper's "Sphere" is sphere_bignoise_vertex3, n = 2200); its SE-Sync optimum is checked with
the re-normalized reading only.
"""

import functools

import pytest
from paper_values import RAVESS_TABLE1

import shonan_gtsam as sg
from conftest import local
from shonan_bench import paper

pytestmark = pytest.mark.regression

#: f* with re-normalized quaternions, measured with SE-Sync and RAveSS
#: (../shared/datasets/README.md).
RENORMALIZED = {
    "smallGrid3D": -2118.2019,
    "parking-garage": -42632.9974,
    "sphere_bignoise_vertex3": -56981.6918,
    "torus3D": -69227.0581,
    "cubicle": -92163.0796,
    "sphere2500": -37185.1343,
}
#: Half a unit of the third decimal, the paper's printed precision.
PRINTED = 5e-4
#: Rows whose printed f* only the unnormalized reading gives.
UNNORMALIZED_ONLY = {"parking-garage", "cubicle"}


def ids(name):
    row = RAVESS_TABLE1.get(name)
    return f"ravess-table1-{row['label']}" if row else f"datasets-README-{name}"


@functools.cache
def solved(name):
    """(problem, quaternion norms, default solve) of a graph in the paper's reading."""
    problem, norms = paper.ravess_problem(local(name))
    return problem, norms, sg.solve(problem)


@pytest.mark.parametrize("name", list(RENORMALIZED), ids=ids)
def test_certified_at_renormalized_optimum(name):
    """Re-normalized reading: certified, at the SE-Sync/RAveSS optimum (1e-4), and the proven
    bound, converted, brackets it."""
    problem, _, result = solved(name)
    assert result.certified
    assert paper.ravess_objective(problem, result.rotations) == pytest.approx(
        problem.ravess_objective_from_cost(result.cost), abs=1e-9
    )
    assert problem.ravess_objective_from_cost(result.cost) == pytest.approx(
        RENORMALIZED[name], abs=1e-4
    )
    assert problem.ravess_objective_from_cost(result.lower_bound) <= RENORMALIZED[name] + 1e-4


@pytest.mark.parametrize("name", list(RAVESS_TABLE1), ids=ids)
def test_f_star_as_printed(name):
    """As-printed reading: f* rounds to the published value; the re-normalized reading does
    so except on Garage and Cubicle. (Grid3D and Rim are not in the shared datasets.)"""
    problem, norms, result = solved(name)
    published = RAVESS_TABLE1[name]["f_star"]
    assert paper.ravess_objective(problem, result.rotations, norms) == pytest.approx(
        published, abs=PRINTED
    )
    renormalized = abs(problem.ravess_objective_from_cost(result.cost) - published)
    assert (renormalized > PRINTED) == (name in UNNORMALIZED_ONLY)
