"""shonan_bench.gtsam_peer: GTSAM's staircase step for step, and a measured fact about
GTSAM 4.3's eigenvalue test, checked against dense linear algebra on its own matrix."""

import numpy as np
import pytest

from shonan_bench import paper
from shonan_bench.gtsam_peer import gtsam_from_problem, gtsam_staircase
from shonan_gtsam.graph import rotations_to_values

#: Shonan Table 2's n = 20, sigma = 0.2 row, seeds 0..4 (seeds 1 and 3 climb above p = 5).
SEEDS = range(5)


def trial(seed):
    problem, start = paper.table2_problem(20, 0.2, seed)
    return problem, start, gtsam_from_problem(problem)


@pytest.mark.parametrize("seed", SEEDS)
def test_staircase_is_gtsam_run(seed):
    """Same lambda_min and rotations as ShonanAveraging3.run(initial, 5, 30)."""
    problem, start, shonan = trial(seed)
    values, lambda_min = shonan.run(rotations_to_values(np.arange(problem.n), start), 5, 30)
    run = gtsam_staircase(shonan, start, 5, 30)
    assert run.lambda_min == lambda_min
    for k in range(problem.n):
        np.testing.assert_allclose(
            run.values.atRot3(k).matrix(), values.atRot3(k).matrix(), atol=1e-12
        )


def test_staircase_raises_at_p_max_as_run_does():
    problem, start, shonan = trial(1)
    with pytest.raises(RuntimeError):
        shonan.run(rotations_to_values(np.arange(problem.n), start), 5, 5)
    with pytest.raises(RuntimeError, match="p = 5"):
        gtsam_staircase(shonan, start, 5, 5)


def test_gtsam_lambda_min_test_passes_a_non_optimal_point():
    """GTSAM 4.3 (seed 1): at p = 6 it reports lambda_min = -6.5e-9, above its threshold
    -1e-4, while dense eigvalsh of its own certificate matrix computeA_ gives -0.0922; its
    lifted cost is 33 times the optimum, its rounded rotations' 196 times. lifted_lambda
    (our upper bound) finds that eigenvalue."""
    problem, start, shonan = trial(1)
    run = gtsam_staircase(shonan, start, 5, 30)
    dense = np.linalg.eigvalsh(shonan.computeA_(run.Q))[0]
    optimum = paper.solve(problem, method="C-RAveSS").cost / 2  # GTSAM's 0.5 f
    assert run.p == 6 and run.lambda_min > -1e-4
    assert dense == pytest.approx(-0.0922345, abs=1e-6)
    assert shonan.costAt(run.p, run.Q) > 30 * optimum
    assert shonan.cost(run.values) > 150 * optimum
    checked = paper.lifted_lambda(problem, run.lifted)
    assert dense - 1e-12 <= checked <= dense + 1e-9  # an upper bound, up to rounding
