"""Issue 27.4: measurements that cancel exactly leave a zero block of the connection
Laplacian, which every matrix factored with the problem's shared Cholesky analysis (the
level systems, C - sigma I at other points) still has: the analysis comes from the graph."""

import numpy as np
import pytest
import scipy.sparse as sp

from conftest import random_problem
from shonan_gtsam import Problem, factorization, solve
from shonan_gtsam.certificate import certificate_matrix, lambda_blocks

#: Four rotations whose sum is 0: as parallel measurements of one edge their Laplacian block
#: -sum kappa R_ij vanishes, and their cost sum ||R_j - R_i R_k||^2 = 24 - 2 tr(R_j^T R_i
#: sum R_k) is 24 at every point.
CANCELLING = np.array(
    [np.eye(3), np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]), np.diag([-1.0, -1, 1])]
)
CASES = [
    dict(method="SL"),
    dict(method="S3"),
    dict(method="SA"),
    dict(method="SL", init="random", seed=0),
    dict(method="S3", init="random", seed=0),
    dict(method="SL", backend="gtsam"),
]


def _with_cancelling_pair(problem: Problem | None, i: int, j: int) -> Problem:
    """``problem`` (or nothing) plus the four CANCELLING measurements of edge (i, j)."""
    edges, rotations, weights = [[i, j]] * 4, list(CANCELLING), [1.0] * 4
    if problem is not None:
        edges = np.concatenate([problem.keys[problem.edges], edges])
        rotations = np.concatenate([problem.rotations, CANCELLING])
        weights = np.concatenate([problem.weights, weights])
    return Problem.from_arrays(edges, rotations, weights)


def _dense_lambda_min(problem: Problem, R: np.ndarray) -> float:
    """lambda_min(C) at the rotations R by a dense eigensolver (Shonan eq. 21)."""
    C = certificate_matrix(problem.laplacian(), lambda_blocks(problem, R))
    return float(np.linalg.eigvalsh(C.toarray())[0])


def test_the_analysis_has_the_graphs_blocks_where_the_laplacian_is_zero():
    problem = _with_cancelling_pair(None, 0, 1)
    assert problem.laplacian()[:3, 3:].count_nonzero() == 0  # stored, as zeros
    system = sp.csc_matrix(np.ones((6, 6)) + 6 * np.eye(6))  # a level system's pattern
    assert factorization.cholesky(system, analysis=problem.cholesky_analysis()).positive_definite


@pytest.mark.parametrize("options", CASES, ids=lambda o: "-".join(map(str, o.values())))
def test_a_cancelling_pair_alone_is_solved(options):
    problem = _with_cancelling_pair(None, 0, 1)
    result = solve(problem, **options)
    assert result.cost == pytest.approx(24.0, rel=1e-12)
    assert result.lower_bound <= result.cost
    assert result.certified and result.cost - result.lower_bound <= result.tolerance
    assert _dense_lambda_min(problem, result.rotations) >= -1e-12


@pytest.mark.parametrize("options", CASES, ids=lambda o: "-".join(map(str, o.values())))
def test_a_cancelling_pair_inside_a_graph_adds_its_constant(options):
    """A cycle of 8 nodes plus the pair on its chord (0, 4): every cost and bound is the
    cycle's plus 24, and L has a zero off-diagonal block there."""
    cycle, _ = random_problem(8, 0, 3, 0.2, seed=4)
    cycle = Problem.from_arrays(
        np.concatenate([cycle.keys[cycle.edges], [[7, 0]]]),
        np.concatenate([cycle.rotations, [np.eye(3)]]),
        np.concatenate([cycle.weights, [1.0]]),
    )
    problem = _with_cancelling_pair(cycle, 0, 4)
    assert problem.laplacian()[:3, 12:15].count_nonzero() == 0  # stored, as zeros
    result, alone = solve(problem, **options), solve(cycle, **options)
    assert result.lower_bound <= result.cost
    assert problem.cost(result.rotations) == pytest.approx(cycle.cost(result.rotations) + 24.0)
    if result.certified:
        assert alone.certified
        # both within their tolerance of the optimum, and f* with the pair = f* + 24
        assert abs(result.cost - (alone.cost + 24.0)) <= max(result.tolerance, alone.tolerance)
        assert _dense_lambda_min(problem, result.rotations) >= -1e-8 * result.cost
