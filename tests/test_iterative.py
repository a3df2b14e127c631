"""The iterative eigensolver path (shonan_gtsam.eigen's LOBPCG) against the direct one and dense
eigvalsh, the memory budget that chooses between them, and the status logic: estimated
results are never certified."""

import numpy as np
import pytest
import scipy.sparse as sp

from conftest import random_problem
from shonan_gtsam import Status, factorization, so, solve, synthetic
from shonan_gtsam.certificate import certificate_matrix, certify, certify_rotations, lambda_blocks
from shonan_gtsam.eigen import block_jacobi, lobpcg_eigenpairs
from shonan_gtsam.initialization import spectral_init
from shonan_gtsam.result import classify


def test_block_jacobi_inverts_the_shifted_diagonal_blocks():
    rng = np.random.default_rng(0)
    blocks = rng.standard_normal((50, 3, 3))
    blocks = blocks @ np.swapaxes(blocks, 1, 2) + np.eye(3)
    off = sp.random(150, 150, 0.02, random_state=1, format="csr")
    off = off - sp.block_diag(
        [off[3 * k : 3 * k + 3, 3 * k : 3 * k + 3].toarray() for k in range(50)]
    )
    A = sp.block_diag(list(blocks), format="csr") + off + off.T
    X = rng.standard_normal((150, 2))
    mu = min(0.0, np.linalg.eigvalsh(blocks).min()) - 0.5 * A.diagonal().mean()
    expected = np.linalg.solve(blocks - mu * np.eye(3), X.reshape(50, 3, 2)).reshape(150, 2)
    M = block_jacobi(A, 3)  # off-block entries ignored
    np.testing.assert_allclose(M.matmat(X), expected, rtol=1e-10)
    with pytest.raises(ValueError, match="does not divide"):
        block_jacobi(A, 4)


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("p", [3, 5])
def test_iterative_direct_and_dense_lambda_min_agree(seed, p):
    """lambda_min(C) by LOBPCG, by the proven direct path and by dense eigvalsh agree within
    the iterative residual; the iterative certificate proves nothing."""
    problem, _ = random_problem(n=60, extra=80, d=3, noise=0.3, seed=seed)
    S = so.random_rotations(problem.n, p, np.random.default_rng(seed))[:, :, :3]
    dense = np.linalg.eigvalsh(
        certificate_matrix(problem.laplacian(), lambda_blocks(problem, S)).toarray()
    )[0]
    direct = certify(problem, S, slack=1e-6, eigensolver="direct")
    estimate = certify(problem, S, slack=1e-6, eigensolver="iterative")
    assert direct.proven and direct.lambda_lower <= dense
    assert estimate.converged and not estimate.proven
    assert abs(estimate.lambda_min - dense) <= max(estimate.residual, 1e-9)
    assert abs(estimate.lambda_min - direct.lambda_min) <= max(estimate.residual, 1e-9)
    assert estimate.bound == -np.inf and np.isnan(estimate.lambda_lower)
    assert estimate.lower_bound(3, problem.n) == -np.inf
    v = estimate.eigenvector.ravel()
    assert abs(np.linalg.norm(v) - 1) < 1e-12
    assert estimate.estimated_bound == pytest.approx(
        max(  # never below 0: f* >= 0
            0.0, estimate.trace + 3 * problem.n * min(0.0, estimate.lambda_min - estimate.residual)
        )
    )


def test_lobpcg_lowest_eigenpairs_match_eigh():
    problem, _ = synthetic.slam_graph(150, 2)
    L = problem.laplacian()
    values, vectors, residuals, converged = lobpcg_eigenpairs(L, 2, block=2, tol=1e-9)
    exact = np.linalg.eigvalsh(L.toarray())[:2]
    assert converged and np.all(residuals <= 1e-9)
    np.testing.assert_allclose(values, exact, atol=1e-8)


def test_spectral_init_iterative_matches_direct():
    """The iterative initialization's rotations cost the same as the direct one's."""
    problem, _ = random_problem(n=60, extra=100, d=3, noise=0.1, seed=4)
    direct = spectral_init(problem, eigensolver="direct")
    estimated = spectral_init(problem, eigensolver="iterative")
    assert problem.cost(estimated) == pytest.approx(problem.cost(direct), rel=1e-6)


@pytest.mark.parametrize("d", [2, 3])
def test_solve_forced_iterative_is_estimated_optimal_at_the_direct_optimum(d):
    problem, _ = random_problem(n=80, extra=120, d=d, noise=0.2, seed=d)
    direct = solve(problem, method="SL")
    estimated = solve(problem, method="SL", eigensolver="iterative")
    assert direct.status is Status.CERTIFIED and direct.factorization["eigensolver"] == "direct"
    assert direct.estimated_lower_bound == direct.lower_bound
    assert estimated.status is Status.ESTIMATED_OPTIMAL and not estimated.certified
    assert estimated.lower_bound == -np.inf and estimated.suboptimality == np.inf
    assert estimated.factorization.eigensolver == "iterative"
    assert estimated.factorization.nnz_L == 0 and estimated.factorization.ordering == ""
    assert estimated.cost == pytest.approx(direct.cost, rel=1e-8)
    assert estimated.cost - estimated.estimated_lower_bound <= estimated.tolerance
    assert all(np.isnan(level.lambda_lower) for level in estimated.levels)
    assert "not proven" in estimated.summary()


def test_iterative_escape_from_a_saddle_reaches_the_optimum():
    """From a random start that traps p = 3 at a saddle (test_staircase's), the staircase
    escapes along LOBPCG's eigenvector and ends at the certified optimum's cost."""
    problem, _ = random_problem(n=30, extra=15, d=3, noise=0.3, seed=0)
    optimum = solve(problem, method="SL")
    estimated = solve(problem, method="SL", init="random", seed=100, eigensolver="iterative")
    assert estimated.status is Status.ESTIMATED_OPTIMAL and estimated.p > 3
    assert estimated.levels[0].lambda_min < -0.1
    assert estimated.cost == pytest.approx(optimum.cost, rel=1e-7)


def test_certify_rotations_iterative_is_never_certified():
    problem, _ = random_problem(n=50, extra=60, d=3, noise=0.1, seed=5)
    R = solve(problem, method="SL").rotations
    direct = certify_rotations(problem, R, "given", eigensolver="direct")
    estimated = certify_rotations(problem, R, "given", eigensolver="iterative")
    assert direct.status is Status.CERTIFIED and direct.factorization["nnz_L"] > 0
    assert estimated.status is Status.ESTIMATED_OPTIMAL and not estimated.certified


def test_unproven_status_logic():
    """classify at a single point whose certificate is an estimate: never CERTIFIED."""
    problem, _ = random_problem(n=40, extra=40, d=3, noise=0.2, seed=1)
    S = so.random_rotations(problem.n, 3, np.random.default_rng(0))
    cert = certify(problem, S, slack=1e-6, eigensolver="iterative")

    def status(estimate):
        return classify(cert, 1.0, 1e-6, lower=-np.inf, estimate=estimate)

    assert status(1.0 - 1e-9) is Status.ESTIMATED_OPTIMAL
    cert.converged = False
    assert status(0.0) is Status.EIG_IMPRECISE
    cert.converged, cert.psd_within_slack = True, True
    assert status(0.0) is Status.NOT_TIGHT
    cert.psd_within_slack = False
    assert status(0.0) is Status.SUBOPTIMAL


def test_memory_budget_chooses_the_path_and_errors_name_the_size():
    problem, _ = random_problem(n=60, extra=80, d=3, noise=0.2, seed=2)
    analysis = problem.cholesky_analysis()
    needed = factorization.direct_bytes(analysis)
    assert factorization.choose_eigensolver(problem, "auto", needed)[0] == "direct"
    path, none = factorization.choose_eigensolver(problem, "auto", needed - 1)
    assert path == "iterative" and none is None
    with pytest.raises(MemoryError, match=f"{needed} bytes"):
        factorization.choose_eigensolver(problem, "direct", needed - 1)
    with pytest.raises(MemoryError, match="iterative eigensolver needs about"):
        factorization.choose_eigensolver(problem, "auto", 1000)
    with pytest.raises(MemoryError, match="iterative eigensolver needs about"):
        solve(problem, method="SL", memory_budget=1000)
    with pytest.raises(ValueError, match="eigensolver must be one of"):
        solve(problem, method="SL", eigensolver="lanczos")
    with pytest.raises(ValueError, match="memory_budget must be > 0"):
        factorization.choose_eigensolver(problem, "auto", 0)
    result = solve(problem, method="SL", memory_budget=needed - 1)
    assert result.status is Status.ESTIMATED_OPTIMAL and not result.certified
    assert 0 < factorization.available_memory()
