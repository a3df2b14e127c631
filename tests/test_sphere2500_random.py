"""sphere2500 from Haar-random starts: SA certifies GTSAM's optimum from every seed."""

import pytest

import shonan_gtsam as sg
from shonan_gtsam import Status

pytestmark = pytest.mark.slow  # the default suite certifies sphere2500 in test_solve.py

#: Our cost f at the optimum: twice GTSAM 4.3.0's ShonanAveraging3.cost 44.328579.
SPHERE2500_COST = 88.657158


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_sphere2500_sa_random_init_certified(sphere2500, seed):
    result = sg.solve(sphere2500, method="SA", init="random", seed=seed)
    assert result.certified and result.status is Status.CERTIFIED
    assert result.cost == pytest.approx(SPHERE2500_COST, rel=1e-6)
    assert result.levels[0].p == 5
    assert result.lower_bound <= result.cost
    assert result.relative_suboptimality <= 1e-6
