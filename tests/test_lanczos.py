"""Thick-restart Lanczos and shift-invert (shonan_gtsam.eigen) against dense eigh."""

import numpy as np
import pytest
import scipy.sparse as sp

from conftest import random_problem
from shonan_gtsam import eigen, factorization


def spd(N: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.standard_normal((N, N)))
    return (Q * rng.uniform(0.1, 10.0, N)) @ Q.T


@pytest.mark.parametrize("k, basis", [(1, 6), (3, 10), (3, 40), (5, 12)])
def test_largest_eigenpairs_equal_dense_eigh(k, basis):
    """Small bases force many thick restarts; the pairs still converge to eigh's."""
    M = spd(120, k)
    values, vectors = np.linalg.eigh(M)
    theta, X, converged = eigen.largest_eigenpairs(
        lambda x: M @ x, 120, k, np.ones(120), tol=1e-12, basis=basis
    )
    assert converged
    np.testing.assert_allclose(theta, values[::-1][:k], rtol=1e-10)
    np.testing.assert_allclose(X.T @ X, np.eye(k), atol=1e-12)
    residual = np.linalg.norm(M @ X - X * theta, axis=0)
    assert residual.max() <= 1e-9 * theta.max()


def test_invariant_start_and_exhausted_products():
    M = np.diag(np.arange(1.0, 31.0))
    e = np.zeros(30)
    e[-1] = 1.0  # an eigenvector: the Krylov space is invariant at once
    theta, X, converged = eigen.largest_eigenpairs(lambda x: M @ x, 30, 3, e, tol=1e-12)
    assert converged
    np.testing.assert_allclose(np.sort(theta)[::-1], [30, 29, 28], rtol=1e-10)
    _, _, converged = eigen.largest_eigenpairs(
        lambda x: M @ x, 30, 3, np.ones(30), tol=1e-14, basis=8, max_products=9
    )
    assert not converged
    with pytest.raises(ValueError):
        eigen.largest_eigenpairs(lambda x: x, 3, 3, np.ones(3))


@pytest.mark.parametrize("d", [2, 3])
def test_shift_invert_eigs_equal_dense_eigh_on_a_laplacian(d):
    problem, _ = random_problem(n=300, extra=400, d=d, noise=0.2, seed=d)
    L = problem.laplacian()
    sigma = -1e-3
    factor = factorization.cholesky((L - sigma * sp.identity(L.shape[0])).tocsc())
    values, vectors, converged = eigen.shift_invert_eigs(L, factor, sigma, 3)
    assert converged
    dense = np.linalg.eigvalsh(L.toarray())[:3]
    np.testing.assert_allclose(values, dense, rtol=1e-8, atol=1e-12)
    residual = np.linalg.norm(L @ vectors - vectors * values, axis=0)
    assert residual.max() <= 1e-8 * abs(L.diagonal()).max()


def test_k_above_one_finds_every_copy_of_a_multiple_eigenvalue():
    """A noiseless graph's d lowest eigenvalues are one d-fold zero: every copy comes back
    (single-vector Lanczos alone would find one), as does the double spectrum in 2D."""
    for d in (2, 3):
        problem, _ = random_problem(n=200, extra=300, d=d, noise=0.0, seed=d)
        L = problem.laplacian()
        sigma = -1e-3
        factor = factorization.cholesky((L - sigma * sp.identity(L.shape[0])).tocsc())
        values, vectors, converged = eigen.shift_invert_eigs(L, factor, sigma, d)
        dense = np.linalg.eigvalsh(L.toarray())[:d]
        assert converged
        np.testing.assert_allclose(values, dense, atol=1e-9)
        assert np.linalg.matrix_rank(vectors, tol=1e-6) == d


def test_rayleigh_ritz_on_an_eigenvector_span_gives_its_eigenpairs():
    """Exact eigenvectors (mixed, with a dependent column the SVD basis drops) give their
    eigenvalues and A X; fewer dimensions than k give None."""
    M = spd(60, 7)
    values, vectors = np.linalg.eigh(M)
    mixed = vectors[:, :3] @ np.linalg.qr(np.random.default_rng(0).standard_normal((3, 3)))[0]
    basis = np.column_stack([mixed, mixed @ [1.0, 2.0, 3.0]])
    theta, X, MX = eigen.rayleigh_ritz(M, basis, 3)
    np.testing.assert_allclose(theta, values[:3], rtol=1e-12)
    np.testing.assert_allclose(MX, M @ X, atol=1e-12)
    np.testing.assert_allclose(np.abs(X.T @ vectors[:, :3]), np.eye(3), atol=1e-10)
    theta_qr = eigen.rayleigh_ritz(M, mixed, 3, orthonormalize="qr")[0]
    np.testing.assert_allclose(theta_qr, values[:3], rtol=1e-12)
    assert eigen.rayleigh_ritz(M, basis, 4) is None


@pytest.mark.parametrize("d", [2, 3])
def test_block_krylov_lowest_with_a_grounded_laplacian_equals_dense_eigh(d):
    """Solves of L grounded at node 0 (its block row and column those of I) grow the space
    from the anchor's unit vectors: the d lowest pairs of L to the residual asked, for d = 2
    with one column solved per block (L commutes with I (x) J)."""
    problem, _ = random_problem(n=40, extra=60, d=d, noise=0.1, seed=2)
    L = problem.laplacian()
    N = L.shape[0]
    free = np.ones(N)
    free[:d] = 0.0
    G = (sp.diags(free) @ L @ sp.diags(free) + sp.diags(1.0 - free)).tocsc()
    G_inverse = np.linalg.inv(G.toarray())
    E = np.eye(N)[:, :d]
    start = G_inverse @ (-(L[:, :d].toarray() * free[:, None]) + E)
    twin = (lambda x: (x.reshape(-1, 2)[:, ::-1] * [-1.0, 1.0]).ravel()) if d == 2 else None
    tol = 1e-9 * float(L.diagonal().mean())
    pairs = eigen.block_krylov_lowest(
        L, lambda b: G_inverse @ b, [E, start], d, tol=tol, max_solves=40, twin=twin
    )
    assert pairs is not None and pairs[2] and not pairs.stopped
    theta, X, _ = pairs
    np.testing.assert_allclose(theta, np.linalg.eigvalsh(L.toarray())[:d], atol=10 * tol)
    assert np.linalg.norm(L @ X - X * theta, axis=0).max() <= 1.01 * tol
