import numpy as np
import pytest
import scipy.sparse as sp

from conftest import random_problem
from shonan_gtsam import _core, so, solve
from shonan_gtsam.certificate import certificate_matrix, certify, lambda_blocks
from shonan_gtsam.eigen import proven_lower_eigenvalue


def dense_certificate(problem, S):
    L = problem.laplacian().toarray()
    n, p, d = S.shape
    St = np.swapaxes(S, 1, 2).reshape(n * d, p)
    Z = St @ St.T
    LZ = L @ Z
    C = L.copy()
    for i in range(n):
        block = slice(d * i, d * i + d)
        C[block, block] -= 0.5 * (LZ[block, block] + LZ[block, block].T)
    return C


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("p", [3, 5])
def test_certificate_matches_dense_eigh(seed, p):
    problem, _ = random_problem(n=30 + 10 * seed, extra=40, d=3, noise=0.3, seed=seed)
    S = so.random_rotations(problem.n, p, np.random.default_rng(seed))[:, :, :3]
    C = certificate_matrix(problem.laplacian(), lambda_blocks(problem, S))
    np.testing.assert_allclose(C.toarray(), dense_certificate(problem, S), atol=1e-12)
    eigenvalues, eigenvectors = np.linalg.eigh(C.toarray())
    cert = certify(problem, S, slack=1e-9)
    assert cert.converged
    assert abs(cert.lambda_min - eigenvalues[0]) <= 1e-9 * max(1, abs(eigenvalues[0]))
    v = cert.eigenvector.ravel()
    if eigenvalues[1] - eigenvalues[0] > 1e-6:  # simple eigenvalue: same vector up to sign
        assert abs(abs(v @ eigenvectors[:, 0]) - 1) < 1e-8
    assert np.linalg.norm(C @ v - cert.lambda_min * v) <= 1e-8
    assert cert.lambda_lower <= eigenvalues[0]  # proven bound is below the truth
    assert cert.trace == pytest.approx(problem.cost(S), rel=1e-12)


def test_ldlt_inertia_counts_negative_eigenvalues():
    rng = np.random.default_rng(0)
    A = rng.standard_normal((40, 40))
    A = A + A.T
    for sigma in (-3.0, 0.0, 2.5):
        factor = _core.SparseLDLT(sp.csc_matrix(A - sigma * np.eye(40)))
        assert factor.negative_pivots == int((np.linalg.eigvalsh(A) < sigma).sum())
    lowest = np.linalg.eigvalsh(A)[0]
    factor, margin = proven_lower_eigenvalue(sp.csc_matrix(A), lowest - 1e-6)
    assert factor is not None and 0 < margin < 1e-10
    assert proven_lower_eigenvalue(sp.csc_matrix(A), lowest + 1e-6)[0] is None


@pytest.mark.parametrize("seed", range(5))
def test_lower_bound_never_above_optimum(seed):
    """The bound at arbitrary points, and at the solution, is below the certified optimum."""
    problem, _ = random_problem(n=20, extra=25, d=3, noise=0.15, seed=seed)
    result = solve(problem, method="SL", seed=seed)
    assert result.certified
    rng = np.random.default_rng(seed)
    for p in (3, 4, 6):
        S = so.random_rotations(problem.n, p, rng)[:, :, :3]
        assert certify(problem, S, slack=1e-9).lower_bound(3, problem.n) <= result.cost + 1e-9
    assert result.lower_bound <= result.cost
    # Many random starts of plain SO(3) descent never beat the certified optimum.
    for trial in range(5):
        other = solve(problem, method="S3", init="random", seed=100 + trial)
        assert other.cost >= result.cost - result.suboptimality - 1e-9


@pytest.mark.parametrize("seed", range(3))
def test_certificate_without_eigenpair_proves_the_same_bound(seed):
    """eigenpair=False at an optimum: the same proof (bound, lambda_lower, shift) and no
    Lanczos pair; at a random point (first shift fails) the eigenpair is computed anyway."""
    problem, _ = random_problem(n=25, extra=30, d=3, noise=0.1, seed=seed)
    result = solve(problem, method="SL", seed=seed)
    assert result.certified
    S, slack = result.rotations, 0.25 * result.tolerance  # the staircase's slack
    full = certify(problem, S, slack=slack)
    bare = certify(problem, S, slack=slack, eigenpair=False)
    assert full.psd_within_slack and bare.psd_within_slack
    assert (bare.bound, bare.lambda_lower, bare.margin) == (
        full.bound,
        full.lambda_lower,
        full.margin,
    )
    assert np.isnan(bare.lambda_min) and np.isnan(bare.residual) and not bare.converged
    assert bare.lower_bound(3, problem.n) == full.lower_bound(3, problem.n)
    R = so.random_rotations(problem.n, 3, np.random.default_rng(seed))
    saddle = certify(problem, R, slack=1e-9, eigenpair=False)
    assert not saddle.psd_within_slack and saddle.converged
    assert saddle.lambda_min == pytest.approx(certify(problem, R, slack=1e-9).lambda_min, rel=1e-9)
