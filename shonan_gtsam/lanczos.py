"""Thick-restart Lanczos for the few largest eigenpairs of a symmetric positive operator.

The eigensolver behind :func:`shonan_gtsam.certificate.shift_invert_eigs` for one eigenpair
(the certificate's, and the d = 2 spectral start's): applied to OP = (A - sigma I)^-1 with
sigma proven below the spectrum of A, the largest eigenvalues theta of OP are
1 / (lambda - sigma) for the lowest lambda of A. It replaces scipy's ``eigsh`` there: scipy
1.17's ARPACK spends more in computing the Ritz vectors (``dseupd``) than in the whole
iteration (48 of 66 ms on parking-garage's 4983 x 4983 certificate). From one start vector it
finds one copy of a multiple eigenvalue, so several eigenpairs (k > 1) are left to ``eigsh``.

With V (N x j) orthonormal, the Rayleigh quotient T = V^T OP V (j x j) and the residual
vector w, OP V = V T + w e_j^T holds throughout (full reorthogonalization keeps V orthonormal
to working precision, and T is kept as a dense matrix). A Ritz pair (theta, V y) of T has
residual ||OP V y - theta V y|| = ||w|| |y_j|; the iteration stops when each of the k largest
has residual <= tol theta (ARPACK's criterion). When the basis is full, it restarts thick
(Wu & Simon, SIAM J. Matrix Anal. Appl. 22, 2000): the best Ritz vectors are kept, T becomes
their diagonal of Ritz values bordered by the row ||w|| y_j, and w continues the basis.

A ``deadline`` (a :func:`time.perf_counter` value) ends the iteration before the next product
once it has passed, with the current Ritz pairs (``converged`` False, ``stopped`` True).
"""
from __future__ import annotations

import math
import time

import numpy as np


class Eigenpairs(tuple):
    """``(theta, X, converged)``, unpacked as a 3-tuple, with ``stopped``: True when the
    deadline ended the iteration (then ``converged`` is False and the pairs are the current
    Ritz pairs)."""

    def __new__(cls, theta, X, converged, stopped: bool = False):
        self = super().__new__(cls, (theta, X, converged))
        self.stopped = stopped
        return self


def largest_eigenpairs(apply, N: int, k: int, v0: np.ndarray, *, tol: float = 1e-10,
                       basis: int = 20, max_products: int = 1000,
                       deadline: float = math.inf) -> Eigenpairs:
    """(theta, X, converged): the k largest eigenpairs of the symmetric positive operator
    ``apply`` (x (N,) -> OP x), theta descending, X (N, k) orthonormal; an
    :class:`Eigenpairs` (its ``stopped`` says whether the deadline ended it).

    ``basis`` vectors at most are kept (a restart keeps about half of them); the iteration
    stops at convergence or after ``max_products`` products, returning the best pairs, or,
    once ``deadline`` (a :func:`time.perf_counter` value; inf: none) has passed and the basis
    holds at least k vectors, before the next product with the current Ritz pairs
    (``converged`` False, ``stopped`` True). Without a deadline the result is unchanged.
    """
    if not 1 <= k < N:
        raise ValueError(f"need 1 <= k < N, got k = {k}, N = {N}")
    m = min(N, max(basis, 2 * k + 2))
    keep = min(m - 1, max(k + 1, m // 2))
    V = np.zeros((N, m))
    T = np.zeros((m, m))
    V[:, 0] = v0 / np.linalg.norm(v0)
    j, products = 0, 0      # V[:, :j] holds the basis; V[:, j] the next vector
    while True:
        if j >= k and time.perf_counter() >= deadline:   # T[:j, :j] = V[:, :j]^T OP V[:, :j]
            theta, Y = np.linalg.eigh(T[:j, :j])
            theta, Y = theta[::-1], Y[:, ::-1]
            return Eigenpairs(theta[:k], V[:, :j] @ Y[:, :k], False, stopped=True)
        w = apply(V[:, j])
        products += 1
        for _ in range(2):   # classical Gram-Schmidt, twice: orthogonal to working precision
            h = V[:, :j + 1].T @ w
            w = w - V[:, :j + 1] @ h
            T[:j + 1, j] += h
        T[j, :j] = T[:j, j]
        j += 1
        beta = float(np.linalg.norm(w))
        invariant = beta <= 1e-14 * max(float(np.abs(T[:j, :j]).max()), 1e-300)
        if not (invariant or j == m or j == N or products >= max_products
                or (j >= k and (j - k) % 2 == 0)):
            V[:, j] = w / beta   # Ritz pairs every other product: their eigh costs as much
            continue
        theta, Y = np.linalg.eigh(T[:j, :j])
        theta, Y = theta[::-1], Y[:, ::-1]
        residual = beta * np.abs(Y[j - 1, :])
        converged = j >= k and bool(np.all(residual[:k] <= tol * np.abs(theta[:k])))
        if converged or (invariant and j >= k) or products >= max_products or j == N:
            X = V[:, :j] @ Y[:, :k]
            return Eigenpairs(theta[:k], X, converged or (invariant and j >= k))
        if invariant:   # an invariant subspace smaller than k: continue from a fresh vector
            w = np.random.default_rng(products).standard_normal(N)
            w -= V[:, :j] @ (V[:, :j].T @ w)
            beta = float(np.linalg.norm(w))
        if j == m:   # thick restart on the `keep` best Ritz vectors
            V[:, :keep] = V @ Y[:, :keep]
            T[:] = 0.0
            T[np.arange(keep), np.arange(keep)] = theta[:keep]
            j = keep    # the next product fills the border T[:keep, keep] = beta Y[m-1, :keep]
        V[:, j] = w / beta
