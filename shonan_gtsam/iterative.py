"""The iterative eigensolver path: lowest eigenpairs without any factorization.

When the sparse Cholesky of the certificate does not fit the memory budget
(:func:`shonan_gtsam.factorization.choose_eigensolver`) or the user asks for it
(``eigensolver="iterative"``), lambda_min(C) and the spectral initialization's eigenvectors
come from scipy's LOBPCG (Knyazev 2001) preconditioned by the inverse of the matrix's d x d
diagonal blocks (block Jacobi), as SE-Sync's author answered the same wall (Rosen, RA-L 2022).

Nothing here is proven: a Ritz pair (lambda, v) with residual r = ||A v - lambda v|| only
shows that *some* eigenvalue lies within r of lambda, not that none lies below, so a result
built on it is ``ESTIMATED_OPTIMAL`` at best, never ``CERTIFIED``
(docs/certification.md, "Without a factorization"). Its Rayleigh quotient does prove
lambda_min <= lambda, so a negative one is a genuine descent direction for the escape.
"""
from __future__ import annotations

import warnings

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

#: LOBPCG iterations before giving up (reported as not converged).
MAX_ITERATIONS = 2000


def block_jacobi(A: sp.spmatrix, block: int) -> spla.LinearOperator:
    """LOBPCG's preconditioner: the inverse of A's b x b diagonal blocks, each shifted to
    A_ii - mu I with mu = min(0, smallest eigenvalue of any diagonal block) - 0.5 mean|diag A|,
    as a linear operator. It is symmetric positive definite even where A is indefinite (a
    certificate C away from the optimum), and by Cauchy interlacing mu stays below the
    blocks' spectra; measured on 900 x 900 certificates, LOBPCG converges in 50-200
    iterations with it, and in thousands with the unshifted blocks' absolute values."""
    N = A.shape[0]
    if N % block:
        raise ValueError(f"block size {block} does not divide the matrix size {N}")
    A = sp.coo_matrix(sp.csr_matrix(A))   # duplicates summed
    inside = A.row // block == A.col // block
    blocks = np.zeros((N // block, block, block))
    blocks[A.row[inside] // block, A.row[inside] % block, A.col[inside] % block] = A.data[inside]
    w, V = np.linalg.eigh(0.5 * (blocks + np.swapaxes(blocks, 1, 2)))
    scale = float(np.abs(A.diagonal()).mean()) or 1.0
    mu = min(0.0, float(w.min(initial=0.0))) - 0.5 * scale
    inverse = (V / (w - mu)[:, None, :]) @ np.swapaxes(V, 1, 2)

    def apply(X):
        X = np.asarray(X).reshape(N, -1)
        return (inverse @ X.reshape(N // block, block, -1)).reshape(N, -1)
    return spla.LinearOperator((N, N), matvec=apply, matmat=apply, dtype=float)


def lowest_eigenpairs(A: sp.spmatrix, k: int, *, block: int, tol: float, seed: int = 0,
                      max_iterations: int = MAX_ITERATIONS):
    """(values, vectors, residuals, converged): estimates of the k smallest eigenpairs of the
    symmetric A by block-Jacobi preconditioned LOBPCG (block of k + 2 vectors, which keeps
    the wanted ones apart from the next), ascending.

    ``residuals[i]`` = ||A v_i - values[i] v_i|| of the unit vectors; ``converged`` is whether
    all k are below ``tol``. Estimates only (module docstring).
    """
    N = A.shape[0]
    size = min(k + 2, N)
    X = np.random.default_rng(seed).standard_normal((N, size))
    if 5 * size >= N:   # LOBPCG needs N >> block: tiny matrices are solved densely
        values, vectors = np.linalg.eigh(A.toarray())
    else:
        A = sp.csr_matrix(A)
        with warnings.catch_warnings():   # non-convergence is reported by the residuals
            warnings.simplefilter("ignore", UserWarning)
            values, vectors = spla.lobpcg(A, X, M=block_jacobi(A, block), tol=tol,
                                          largest=False, maxiter=max_iterations)
    order = np.argsort(values)[:k]
    values, vectors = values[order], vectors[:, order]
    vectors = vectors / np.linalg.norm(vectors, axis=0)
    residuals = np.linalg.norm(A @ vectors - vectors * values, axis=0)
    return values, vectors, residuals, bool(np.all(residuals <= tol))
