"""Sparse Cholesky factorization: the one place the package asks for one.

``cholesky(A)`` factors a symmetric matrix (its lower triangle is read) with the supernodal
multifrontal Cholesky of ``cpp/cholesky.hpp``: a fill-reducing ordering (AMD, and METIS nested
dissection too when AMD's factor would cost over 2e8 flops, whichever predicts the smaller
nnz(L)) is computed once on the graph of the
matrix's b x b blocks (b detected, or given), and when the predicted sparse work exceeds
dense work the matrix is factored as one dense front.

A factorization P A P^T = L L^T that completes with all pivots positive proves that A + E is
positive definite for the backward error E, ||E||_2 <= ``factor.error_bound`` (Demmel's
componentwise bound |E| <= gamma_{k+1} |L| |L|^T, Higham Thm 10.3); hence lambda_min(A) >
-error_bound. A non-positive or non-finite pivot means "not proven positive definite"
(``factor.positive_definite`` is False), never an exception; invalid input (non-finite
entries, non-square, empty) raises ValueError.
"""
from __future__ import annotations

import scipy.sparse as sp

from . import _core

#: Orderings: "auto" (AMD, or METIS where it predicts less fill on costly factors, or dense), or forced.
ORDERINGS = ("auto", "amd", "metis", "dense")


def cholesky(A: sp.spmatrix, *, block: int = 0, ordering: str = "auto") -> _core.Cholesky:
    """Supernodal Cholesky of the symmetric matrix A (lower triangle read).

    Parameters
    ----------
    A : square sparse matrix, symmetric.
    block : size b of the blocks whose graph is ordered (d for the connection Laplacian and
        the certificate C, p(p-1)/2 for the LM systems); 0 detects it from the pattern.
    ordering : one of ``ORDERINGS``.

    Returns
    -------
    The factor: ``positive_definite``, ``solve(b)`` for b of shape (N, k), ``error_bound``,
    ``backward_bound()`` and ``residual_bound(A, budget)`` (bounds on sum |E| and ||E||_1 that
    the certificate uses, cpp/margin.hpp),
    ``fill`` (nnz(L) / nnz(lower A)), ``nnz_L``, ``ordering`` (the one used), ``block``,
    ``factorize(A2)`` to refactor new values of the same pattern.
    """
    if ordering not in ORDERINGS:
        raise ValueError(f"ordering must be one of {ORDERINGS}, got {ordering!r}")
    return _core.Cholesky(sp.csc_matrix(A), block=block, ordering=ordering)
