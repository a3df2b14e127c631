"""Sparse Cholesky factorization: the one place the package asks for one.

``cholesky(A)`` factors a symmetric matrix (its lower triangle is read) with the supernodal
multifrontal Cholesky of ``cpp/cholesky.hpp``: a fill-reducing ordering (AMD, and METIS nested
dissection too when AMD's factor would cost over 2e8 flops, whichever predicts the smaller
nnz(L)) is computed once on the graph of the
matrix's b x b blocks (b detected, or given), and when the predicted sparse work exceeds
dense work the matrix is factored as one dense front. Fronts above 2e7 multiply-adds are
factored by fixed 256 x 256 tiles on ``_core.threads()`` threads (``SHONAN_GTSAM_THREADS``,
docs/performance.md): the factor is bitwise the same for any thread count.

A factorization P A P^T = L L^T that completes with all pivots positive proves that A + E is
positive definite for the backward error E, ||E||_2 <= ``factor.error_bound`` (Demmel's
componentwise bound |E| <= gamma_{k+1} |L| |L|^T, Higham Thm 10.3); hence lambda_min(A) >
-error_bound. A non-positive or non-finite pivot means "not proven positive definite"
(``factor.positive_definite`` is False), never an exception; invalid input (non-finite
entries, non-square, empty) raises ValueError.

The symbolic part (ordering, supernodes: :func:`analyse`) depends only on the pattern: every
matrix the certificate factors (the connection Laplacian L, C - sigma I of every level and
every trial shift) has the node graph of the problem with d x d blocks, so
:meth:`shonan_gtsam.Problem.cholesky_analysis` computes it once and every factorization of
the problem reuses it (``cholesky(A, analysis=...)``). It also predicts the memory of a
factorization before any numeric work, which :func:`choose_eigensolver` compares with a
memory budget to pick the direct path (factorization, proven) or the iterative one
(:func:`shonan_gtsam.eigen.lobpcg_eigenpairs`, estimated).

Ctrl-C and deadlines act inside the C++: the analysis and the factorization poll Python's
signal handlers every few milliseconds of work (also while AMD or METIS run, on a helper
thread), so Ctrl-C raises ``KeyboardInterrupt`` within milliseconds; a ``deadline``
(a :func:`time.perf_counter` value: the argument, or the innermost :func:`deadline_scope`)
raises :class:`DeadlineExceeded`. A stopped factorization leaves no factor; an uninterrupted
one is bitwise that of a build without polling.
"""

from __future__ import annotations

import contextlib
import contextvars
import math
import os
import time
from typing import cast

import numpy as np
import scipy.sparse as sp

from . import _core

#: Orderings: "auto" (AMD, or METIS where it predicts less fill on costly factors, or dense), or
#: forced.
ORDERINGS = ("auto", "amd", "metis", "dense")


#: The factor's precisions (:func:`cholesky`): "double" for every proof, "single" where
#: nothing is proven.
PRECISIONS = ("double", "single")

#: Raised by :func:`analyse`, :func:`cholesky` and ``factor.factorize`` when their deadline
#: passes inside the C++ (a ``TimeoutError``).
DeadlineExceeded = _core.DeadlineExceeded

_DEADLINE = contextvars.ContextVar("shonan_gtsam_factorization_deadline", default=math.inf)


@contextlib.contextmanager
def deadline_scope(deadline: float):
    """Within the ``with`` block, every :func:`analyse` and :func:`cholesky` called without a
    ``deadline`` of its own (those made by the certificate's and the spectral start's
    helpers too) stops at ``deadline`` (a :func:`time.perf_counter` value, or the enclosing
    scope's if earlier) with :class:`DeadlineExceeded`."""
    deadline = float(deadline)
    if math.isnan(deadline):
        raise ValueError("deadline must be a time.perf_counter() value or inf, got nan")
    token = _DEADLINE.set(min(deadline, _DEADLINE.get()))
    try:
        yield
    finally:
        _DEADLINE.reset(token)


def current_deadline(deadline: float | None = None) -> float:
    """``deadline`` if given, else the innermost :func:`deadline_scope`'s (inf: none)."""
    return _DEADLINE.get() if deadline is None else float(deadline)


def check_deadline(deadline: float | None = None) -> None:
    """:class:`DeadlineExceeded` if :func:`current_deadline` (``deadline``) has passed: the
    check made before Python-side work that cannot poll (building a pattern, a Laplacian)."""
    if time.perf_counter() >= current_deadline(deadline):
        raise DeadlineExceeded("the deadline passed before the work began")


def analyse(
    A: sp.spmatrix,
    *,
    block: int = 0,
    ordering: str = "auto",
    deadline: float | None = None,
    like: _core.CholeskyAnalysis | None = None,
) -> _core.CholeskyAnalysis:
    """Ordering and supernodal symbolic analysis of the pattern of A (lower triangle). Any
    matrix whose b x b block graph lies within A's can be factored with it. Ctrl-C raises
    ``KeyboardInterrupt`` within milliseconds.

    Parameters
    ----------
    A : square sparse matrix (its pattern is read).
    block : the size b of the blocks whose graph is ordered (0: detected from the pattern).
    ordering : one of :data:`ORDERINGS`.
    deadline : a :func:`time.perf_counter` value (None: :func:`current_deadline`) past which
        the analysis raises :class:`DeadlineExceeded`.
    like : an analysis of the same node graph with any block size, whose node ordering is
        taken (no ordering is computed, ``ordering`` unused; ``block`` must be given): one
        ordering serves the Laplacian, the level systems and the pose certificate.

    Returns
    -------
    _core.CholeskyAnalysis
        ``ordering`` (the one chosen), ``nnz_L``, ``nnz_A`` (lower triangle), ``fill`` =
        nnz_L / nnz_A, ``flops``, ``supernodes``, ``factor_bytes`` (what one numeric factor
        keeps) and ``factorization_bytes`` (predicted peak of one factorization: the panels,
        the update matrices alive at once, the permuted copy of A).
    """
    _check_ordering(ordering)
    return _core.cholesky_analysis(
        sp.csc_matrix(A),
        block=block,
        ordering=ordering,
        deadline=current_deadline(deadline),
        like=like,
    )


def graph_pattern(edges: np.ndarray, n: int, block: int) -> sp.csc_matrix:
    """The pattern (ones) of the node graph of ``edges`` on n nodes with block x block
    blocks: full blocks (i, j) and (j, i) of every edge, and the diagonal blocks; rows sorted
    (``_core.block_pattern``, cpp/block_sparse.hpp).

    Parameters
    ----------
    edges : (m, 2) integer node pairs.
    n : the number of nodes.
    block : the block size.

    Returns
    -------
    scipy.sparse.csc_matrix
        (n block) x (n block), ones on the pattern.

    It is the connection Laplacian's pattern (:meth:`shonan_gtsam.Problem.laplacian` stores
    zeros where blocks vanish), whatever the values: parallel measurements with sum kappa
    R_ij = 0 leave L_ij = 0, and the level systems and C = L - BlockDiag(Lambda) keep a block
    there (a matrix factored with the analysis of this pattern may hold any subset).
    """
    N = n * block
    indptr, indices, data = _core.block_pattern(
        np.ascontiguousarray(edges, dtype=np.int64).reshape(-1, 2), n, block
    )
    pattern = sp.csc_matrix((data, indices, indptr), shape=(N, N))
    pattern.has_sorted_indices = True
    return pattern


def minus_block_diagonal(A: sp.spmatrix, blocks: np.ndarray) -> sp.csc_matrix:
    """A - BlockDiag(blocks) (CSC) for a symmetric A (n d x n d) and symmetric blocks
    (n, d, d): on A's pattern, a copy of its values with the diagonal blocks' entries changed
    (``_core.diagonal_block_positions``), where A stores every nonzero of ``blocks`` with rows
    sorted (a CSR A's arrays are then its CSC ones); else the sparse difference."""
    n, d, _ = blocks.shape
    if A.format in ("csc", "csr") and A.has_sorted_indices:
        # an int64 array (n, d, d): the binding returns it as an object (its stub says so)
        positions = cast(np.ndarray, _core.diagonal_block_positions(A.indptr, A.indices, n, d))
        stored = positions >= 0
        if stored.all() or not np.any(blocks[~stored]):
            data = np.array(A.data)
            data[positions[stored]] -= blocks[stored]
            # own index arrays: A's may be read-only, and the factorization takes writable ones
            out = sp.csc_matrix((data, np.array(A.indices), np.array(A.indptr)), shape=A.shape)
            out.has_sorted_indices = True
            return out
    rows = (d * np.arange(n)[:, None, None] + np.arange(d)[None, :, None]).repeat(d, axis=2)
    cols = np.swapaxes(rows, 1, 2)
    diagonal = sp.csr_matrix((blocks.ravel(), (rows.ravel(), cols.ravel())), shape=A.shape)
    out = (A - diagonal).tocsc()
    out.sort_indices()
    return out


def cholesky(
    A: sp.spmatrix,
    *,
    block: int = 0,
    ordering: str = "auto",
    analysis: _core.CholeskyAnalysis | None = None,
    precision: str = "double",
    deadline: float | None = None,
):
    """Supernodal Cholesky P A P^T = L L^T of the symmetric matrix A (lower triangle read).

    Parameters
    ----------
    A : square sparse matrix, symmetric.
    block : size b of the blocks whose graph is ordered (d for the connection Laplacian and
        the certificate C, p(p-1)/2 for the LM systems); 0 detects it from the pattern.
    ordering : one of ``ORDERINGS``.
    analysis : a shared :func:`analyse` of a pattern containing A's (then ``block`` and
        ``ordering`` are those of the analysis): no ordering is recomputed. Factors made from
        one analysis are independent: one that fails leaves the others intact.
    precision : one of :data:`PRECISIONS`. ``"single"`` gives a ``_core.SingleCholesky``:
        float panels (half the memory and bandwidth, twice the SIMD width) of the same A,
        with ``solve`` and the structure but no error bounds: it proves nothing, and serves
        where none is needed (preconditioners, the spectral start's shift-invert).
    deadline : a :func:`time.perf_counter` value (None: :func:`current_deadline`, inf when no
        :func:`deadline_scope` is open) at which the analysis or factorization stops with
        :class:`DeadlineExceeded`; Ctrl-C stops it within milliseconds (KeyboardInterrupt).
        ``factor.factorize(A2, deadline=...)`` takes one too.

    Returns
    -------
    _core.Cholesky or _core.SingleCholesky
        ``positive_definite``, ``solve(b)`` for b of shape (N, k), ``error_bound``,
        ``backward_bound()`` and ``residual_bound(A, budget)`` (bounds on sum |E| and
        ||E||_1 that the certificate uses, cpp/margin.hpp), ``fill`` (nnz(L) / nnz(lower
        A)), ``nnz_L``, ``ordering`` (the one used), ``block``, ``factorize(A2)`` to refactor
        new values of the same pattern, ``analysis``.
    """
    _check_ordering(ordering)
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
    if analysis is not None and block not in (0, analysis.block):
        raise ValueError(f"block {block} differs from the analysis' block {analysis.block}")
    factor = _core.Cholesky if precision == "double" else _core.SingleCholesky
    return factor(
        sp.csc_matrix(A),
        block=block,
        ordering=ordering,
        analysis=analysis,
        deadline=current_deadline(deadline),
    )


def ldlt(A: sp.spmatrix):
    """Eigen's simplicial LDL^T of the symmetric A (lower triangle read, AMD ordering,
    cpp/ldlt.hpp): it completes wherever no pivot is zero, so it solves the semidefinite or
    indefinite systems on which :func:`cholesky` stops. The factor: ``ok`` (no zero or
    non-finite pivot), ``solve(b)`` for b (N, k), ``negative_pivots`` (the number of pivots
    < 0, by Sylvester's law of inertia that of eigenvalues < 0 of the matrix factored exactly,
    P A P^T + E; no pivot is zero when ``ok``), ``min_pivot``, ``error_bound`` and
    ``residual_bound(A, budget)``.
    Invalid input raises ValueError. The certificate's proofs use :func:`cholesky`."""
    return _core.SparseLDLT(sp.csc_matrix(A))


def _check_ordering(ordering: str) -> None:
    if ordering not in ORDERINGS:
        raise ValueError(f"ordering must be one of {ORDERINGS}, got {ordering!r}")


def summary(analysis: _core.CholeskyAnalysis | None, eigensolver: str):
    """What :attr:`shonan_gtsam.Result.factorization` reports
    (:class:`shonan_gtsam.result.FactorizationInfo`): the eigensolver path taken and, for the
    direct path, the certificate's factorization (ordering, nnz_L, nnz_A, fill,
    factor_bytes)."""
    from .result import FactorizationInfo

    if analysis is None:
        return FactorizationInfo(eigensolver=eigensolver)
    return FactorizationInfo(
        eigensolver=eigensolver,
        ordering=analysis.ordering,
        nnz_L=int(analysis.nnz_L),
        nnz_A=int(analysis.nnz_A),
        fill=float(analysis.fill),
        factor_bytes=int(analysis.factor_bytes),
    )


# ---------------------------------------------------------------------------- memory
#: The eigensolver paths: "direct" (sparse Cholesky: proven bounds, shift-invert Lanczos),
#: "iterative" (LOBPCG, :mod:`shonan_gtsam.eigen`: estimated, nothing proven), "auto"
#: (direct when its predicted memory fits the budget, else iterative).
EIGENSOLVERS = ("auto", "direct", "iterative")
#: Default memory budget: this fraction of the available physical memory.
MEMORY_FRACTION = 0.5


#: Seconds a reading of :func:`available_memory` is reused (a solve asks several times).
MEMINFO_TTL_S = 1.0
_meminfo: list = [-math.inf, 0]  # (time.monotonic() of the last reading, bytes)


def available_memory() -> int:
    """Available physical memory in bytes: MemAvailable of /proc/meminfo, else
    ``os.sysconf`` (available pages times the page size); read again after
    :data:`MEMINFO_TTL_S` seconds."""
    now = time.monotonic()
    if now - _meminfo[0] < MEMINFO_TTL_S:
        return _meminfo[1]
    _meminfo[:] = [now, _read_available_memory()]
    return _meminfo[1]


def _read_available_memory() -> int:
    try:
        with open("/proc/meminfo") as meminfo:
            for line in meminfo:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return int(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))


def direct_bytes(analysis: _core.CholeskyAnalysis) -> int:
    """Predicted peak bytes of the direct path: one factorization while a proven factor of
    the same pattern is kept (the certificate's tightening step) and the spectral start's
    single-precision factor (half a double one) preconditions the first level."""
    return int(np.ceil(analysis.factorization_bytes + 1.5 * analysis.factor_bytes))


def iterative_bytes(N: int, nnz: int, block: int) -> int:
    """Predicted peak bytes of the iterative path: the matrix and a shifted copy (value and
    index each), the block-Jacobi preconditioner (block x block per block row) and LOBPCG's
    ~16 blocks of N x k vectors (k = block + 2).

    Parameters
    ----------
    N : the matrix order.
    nnz : its stored entries.
    block : the preconditioner's block size.

    Returns
    -------
    int
        24 nnz + 8 N block + 128 N (block + 2).
    """
    return int(24 * nnz + 8 * N * block + 8 * 16 * N * (block + 2))


def memory_budget(budget: float | None) -> float:
    """The budget in bytes: ``budget`` itself, or :data:`MEMORY_FRACTION` of
    :func:`available_memory` when None."""
    if budget is None:
        return MEMORY_FRACTION * available_memory()
    if not budget > 0:
        raise ValueError(f"memory_budget must be > 0 bytes, got {budget!r}")
    return float(budget)


def memory_error(needed: float, budget: float | None, what: str, remedy: str) -> MemoryError | None:
    """The ``MemoryError`` to raise where ``needed`` bytes exceed the budget.

    Parameters
    ----------
    needed : the predicted bytes.
    budget : bytes, or None (:func:`memory_budget`'s default).
    what : what needs them, for the message.
    remedy : what the user may do instead, for the message.

    Returns
    -------
    MemoryError or None
        None where ``needed`` fits, else the error naming ``what``, the budget and ``remedy``.
    """
    limit = memory_budget(budget)
    if needed <= limit:
        return None
    return MemoryError(
        f"{what} needs about {_size(needed)}, above the memory budget of {_size(limit)}; {remedy}"
    )


def choose_eigensolver(problem, eigensolver: str = "auto", budget: float | None = None):
    """The eigensolver path of a problem under a memory budget: "auto" takes the direct path
    when :func:`direct_bytes` fits the budget (:func:`memory_budget`), else the iterative one.
    Raises ``MemoryError`` naming the bytes needed when the requested path (or, for "auto",
    even the iterative one) does not fit.

    Parameters
    ----------
    problem : a :class:`shonan_gtsam.Problem`.
    eigensolver : one of :data:`EIGENSOLVERS`.
    budget : bytes, or None (:func:`memory_budget`'s default).

    Returns
    -------
    (path, analysis)
        "direct" with the problem's cached :meth:`cholesky_analysis
        <shonan_gtsam.Problem.cholesky_analysis>`, or "iterative" with None.
    """
    if eigensolver not in EIGENSOLVERS:
        raise ValueError(f"eigensolver must be one of {EIGENSOLVERS}, got {eigensolver!r}")
    limit = memory_budget(budget)
    N = problem.n * problem.d
    if eigensolver != "iterative":
        analysis = problem.cholesky_analysis()
        needed = direct_bytes(analysis)
        if needed <= limit:
            return "direct", analysis
        if eigensolver == "direct":
            raise MemoryError(
                f"the sparse Cholesky of the {N} x {N} certificate needs about "
                f"{_size(needed)} (nnz(L) = {analysis.nnz_L}, {analysis.ordering} "
                f"ordering), above the memory budget of {_size(limit)}; use "
                "eigensolver='iterative' or 'auto' (estimated, not proven)"
            )
    iterative = iterative_bytes(N, problem.laplacian().nnz + N * problem.d, problem.d)
    if iterative <= limit:
        return "iterative", None
    direct = "" if eigensolver == "iterative" else f"the factorization {_size(needed)}, "
    raise MemoryError(
        f"the {N} x {N} eigenproblem does not fit the memory budget of "
        f"{_size(limit)}: {direct}the iterative eigensolver needs about "
        f"{_size(iterative)}"
    )


def _size(nbytes: float) -> str:
    """Bytes as text in the largest unit below them (e.g. '12.3 GB')."""
    for unit, scale in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if nbytes >= scale:
            return f"{nbytes / scale:.3g} {unit} ({int(nbytes)} bytes)"
    return f"{int(nbytes)} bytes"
