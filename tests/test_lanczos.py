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
