"""Eigenpairs and proven shifts: the one place the package computes eigenvalues.

Four paths serve the certificate, the spectral and chordal starts and the baselines:

- Shift-invert (:func:`shift_invert_eigs`): with sigma proven below the spectrum of a
  symmetric A (:func:`proven_shift`: a Cholesky of A - sigma I with positive pivots,
  :mod:`shonan_gtsam.factorization`), the largest eigenvalues theta of OP = (A - sigma I)^-1
  are 1 / (lambda - sigma) for the lowest lambda of A, found by thick-restart Lanczos
  (:func:`largest_eigenpairs`) or scipy's ``eigsh``, one sparse solve per product.
  :func:`lowest_eigenpairs` runs it from sigma = -1e-6 mean(diag A) with a double factor;
  :func:`shift_invert_lowest`, its direct path, takes the factor's precision, and the
  spectral start asks for single precision, which serves where it is accurate enough
  (:data:`SINGLE_RANGE`, :data:`SINGLE_ERROR`).
- Block Krylov (:func:`block_krylov_lowest`): Rayleigh-Ritz pairs of A (:func:`ritz`,
  :func:`rayleigh_ritz`) on the space that the solves of a nearby G grow from start blocks,
  to a residual checked in A itself (the chordal start's G: the Laplacian grounded at an
  anchor).
- Proven bounds (:func:`proven_lower_eigenvalue`, :func:`eigenvalue_margin`): a positive
  factorization of fl(A - sigma I) proves lambda_min(A) >= sigma - ||E||_1 - u max|diag|;
  :func:`gershgorin_lower` bounds the shift search from below.
- Without a factorization (:func:`lobpcg_eigenpairs`): scipy's LOBPCG (Knyazev 2001)
  preconditioned by the inverse of the shifted d x d diagonal blocks (:func:`block_jacobi`),
  as SE-Sync's author answered the same memory wall (Rosen, RA-L 2022). Nothing there is
  proven: a Ritz pair (lambda, v) with residual r = ||A v - lambda v|| only shows that
  *some* eigenvalue lies within r of lambda, not that none lies below, so a result built
  on it is ``ESTIMATED_OPTIMAL`` at best (docs/certification.md, "Without a
  factorization"). Its Rayleigh quotient does prove lambda_min <= lambda, so a negative one
  is a genuine descent direction for the escape.

Thick-restart Lanczos (:func:`largest_eigenpairs`): with V (N x j) orthonormal, the Rayleigh
quotient T = V^T OP V (j x j) and the residual vector w, OP V = V T + w e_j^T holds
throughout (full reorthogonalization keeps V orthonormal to working precision, and T is kept
as a dense matrix). A Ritz pair (theta, V y) of T has residual ||OP V y - theta V y|| =
||w|| |y_j|; the iteration stops when each of the k largest has residual <= tol theta
(ARPACK's criterion). When the basis is full, it restarts thick (Wu & Simon, SIAM J. Matrix
Anal. Appl. 22, 2000): the best Ritz vectors are kept, T becomes their diagonal of Ritz
values bordered by the row ||w|| y_j, and w continues the basis. From one start vector it
finds one copy of a multiple eigenvalue, so several eigenpairs (k > 1) are left to ``eigsh``.

A ``deadline`` (a :func:`time.perf_counter` value; None: the innermost
:func:`shonan_gtsam.factorization.deadline_scope`'s) ends Lanczos before its next product
with the current Ritz pairs, and :class:`Recorder` stops a deadline-bound
:func:`lowest_eigenpairs` between two solves.
"""

from __future__ import annotations

import collections
import math
import time
import warnings

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from . import factorization

#: The unit roundoff u of float64 (2^-53): every rounding bound of the package is in it.
UNIT_ROUNDOFF = np.finfo(float).eps / 2


def gamma(k):
    """Higham's gamma_k = k u / (1 - k u) (Accuracy and Stability, Lemma 3.1) of a count or
    an array of counts, rounded up: the factor (1 + 4u) covers the rounding of the three
    operations, nextafter the last."""
    k = np.asarray(k, dtype=float)
    value = np.nextafter(
        k * UNIT_ROUNDOFF / (1 - k * UNIT_ROUNDOFF) * (1 + 4 * UNIT_ROUNDOFF), np.inf
    )
    return float(value) if value.ndim == 0 else value


#: Factor by which the trial shift grows while C - sigma I is not positive definite.
_SHIFT_GROWTH = 8.0

#: Largest matrix order for which the eigenpairs fall back to a dense ``eigh`` (about
#: 72 MB and a few seconds at 3000) when shift-invert Lanczos returns too few vectors.
DENSE_EIGEN_LIMIT = 3000

#: LOBPCG iterations before giving up (reported as not converged).
MAX_ITERATIONS = 2000

#: The range of L's diagonal (the weighted degrees) within which its factor is made in
#: single precision (float's normal range is 1.2e-38 .. 3.4e38, and every entry of a
#: positive semidefinite matrix and of its factor is at most its largest diagonal entry):
#: weights beyond it, which Problem's WEIGHT_RANGE allows, take the double factor.
SINGLE_RANGE = (1e-30, 1e30)

#: Largest relative error bound of the single-precision start's solves (:func:`_single_error`)
#: whose Lanczos pairs are taken as they are (docs/performance.md: what the benchmark graphs
#: reach); weights over 16 decades, a noiseless graph (lambda_1 = 0) or a nearly noiseless
#: one exceed it. Beyond it the pairs' residuals are checked in double
#: (:func:`_ritz_in_double`), and only where they fail is the double factor made.
SINGLE_ERROR = 1e-2


# ---------------------------------------------------------------------------- Lanczos


class Eigenpairs(tuple):
    """``(theta, X, converged)``, unpacked as a 3-tuple, with ``stopped``: True when the
    deadline ended the iteration (then ``converged`` is False and the pairs are the current
    Ritz pairs)."""

    stopped: bool

    def __new__(cls, theta, X, converged, stopped: bool = False):
        self = super().__new__(cls, (theta, X, converged))
        self.stopped = stopped
        return self


def largest_eigenpairs(
    apply,
    N: int,
    k: int,
    v0: np.ndarray,
    *,
    tol: float = 1e-10,
    basis: int = 20,
    max_products: int = 1000,
    deadline: float = math.inf,
) -> Eigenpairs:
    """The k largest eigenpairs of a symmetric positive operator by thick-restart Lanczos
    with full reorthogonalization (module docstring), each to ||OP x - theta x|| <= tol theta.

    Parameters
    ----------
    apply : the operator, x (N,) -> OP x.
    N : its order.
    k : how many eigenpairs, 1 <= k < N.
    v0 : the start vector (N,).
    tol : the relative residual of convergence (ARPACK's criterion).
    basis : most vectors kept (a restart keeps about half of them).
    max_products : products after which the best pairs are returned unconverged.
    deadline : a :func:`time.perf_counter` value (inf: none) past which, once the basis
        holds at least k vectors, the current Ritz pairs are returned before the next
        product (``converged`` False, ``stopped`` True). Without one the result is unchanged.

    Returns
    -------
    Eigenpairs
        (theta, X, converged): theta (k,) descending, X (N, k) orthonormal, and ``stopped``.
    """
    if not 1 <= k < N:
        raise ValueError(f"need 1 <= k < N, got k = {k}, N = {N}")
    m = min(N, max(basis, 2 * k + 2))
    keep = min(m - 1, max(k + 1, m // 2))
    V = np.zeros((N, m), order="F")  # contiguous columns
    T = np.zeros((m, m))
    V[:, 0] = v0 / np.linalg.norm(v0)
    j, products = 0, 0  # V[:, :j] holds the basis; V[:, j] the next vector
    while True:
        if j >= k and time.perf_counter() >= deadline:  # T[:j, :j] = V[:, :j]^T OP V[:, :j]
            theta, Y = np.linalg.eigh(T[:j, :j])
            theta, Y = theta[::-1], Y[:, ::-1]
            return Eigenpairs(theta[:k], V[:, :j] @ Y[:, :k], False, stopped=True)
        w = apply(V[:, j])
        products += 1
        for _ in range(2):  # classical Gram-Schmidt, twice: orthogonal to working precision
            h = V[:, : j + 1].T @ w
            w = w - V[:, : j + 1] @ h
            T[: j + 1, j] += h
        T[j, :j] = T[:j, j]
        j += 1
        beta = float(np.linalg.norm(w))
        invariant = beta <= 1e-14 * max(float(np.abs(T[:j, :j]).max()), 1e-300)
        if not (
            invariant
            or j == m
            or j == N
            or products >= max_products
            or (j >= k and (j - k) % 2 == 0)
        ):
            V[:, j] = w / beta  # Ritz pairs every other product: their eigh costs as much
            continue
        theta, Y = np.linalg.eigh(T[:j, :j])
        theta, Y = theta[::-1], Y[:, ::-1]
        residual = beta * np.abs(Y[j - 1, :])
        converged = j >= k and bool(np.all(residual[:k] <= tol * np.abs(theta[:k])))
        if converged or (invariant and j >= k) or products >= max_products or j == N:
            X = V[:, :j] @ Y[:, :k]
            return Eigenpairs(theta[:k], X, converged or (invariant and j >= k))
        if invariant:  # an invariant subspace smaller than k: continue from a fresh vector
            w = np.random.default_rng(products).standard_normal(N)
            w -= V[:, :j] @ (V[:, :j].T @ w)
            beta = float(np.linalg.norm(w))
        if j == m:  # thick restart on the `keep` best Ritz vectors
            V[:, :keep] = V @ Y[:, :keep]
            T[:] = 0.0
            T[np.arange(keep), np.arange(keep)] = theta[:keep]
            j = keep  # the next product fills the border T[:keep, keep] = beta Y[m-1, :keep]
        V[:, j] = w / beta


# ---------------------------------------------------------------------------- Rayleigh-Ritz


def ritz(H: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """(theta (k,), W (K, k)): the k lowest eigenpairs of the symmetric part of the
    projection H = Q^T A Q (K x K) of a symmetric A on an orthonormal basis Q (N x K), whose
    Rayleigh-Ritz pairs are (theta_i, Q w_i): the best approximations of A's eigenpairs from
    span(Q) (Parlett, The Symmetric Eigenvalue Problem, Sec. 11.4)."""
    theta, W = np.linalg.eigh(0.5 * (H + H.T))
    return theta[:k], W[:, :k]


def rayleigh_ritz(A, basis: np.ndarray, k: int, *, orthonormalize: str = "svd"):
    """(theta (k,), X (N, k), A X): the k Rayleigh-Ritz pairs of smallest values of the
    symmetric A on span(``basis``) (:func:`ritz`), or None when that span has fewer than k
    dimensions or is not finite.

    ``orthonormalize`` makes the orthonormal basis Q: ``"svd"`` keeps the left singular
    vectors of singular value > 1e-10 s_1 (columns that are nearly dependent, as the last
    solves' results are, span fewer dimensions), ``"qr"`` keeps every column (vectors already
    nearly orthonormal)."""
    if orthonormalize == "qr":
        Q = np.linalg.qr(basis)[0]
    else:
        U, s, _ = np.linalg.svd(basis, full_matrices=False)
        Q = U[:, s > 1e-10 * s[0]] if s[0] > 0 else U[:, :0]
    if Q.shape[1] < k or not np.all(np.isfinite(Q)):
        return None
    product = A @ Q
    theta, W = ritz(Q.T @ product, k)
    return theta, Q @ W, product @ W


def block_krylov_lowest(
    A,
    solve,
    blocks: list[np.ndarray],
    k: int,
    *,
    tol: float,
    max_solves: int,
    deadline: float = math.inf,
    twin=None,
) -> Eigenpairs | None:
    """The k Rayleigh-Ritz pairs of smallest values of the symmetric A on the block Krylov
    space span{B_1, ..., B_s, S B_s, S^2 B_s, ...} of the start ``blocks`` B (N x b each)
    and the operator S = ``solve`` (x (N, c) -> G^-1 x for a G near A), grown one block
    solve at a time until every residual ||A x - theta x|| <= ``tol`` (``converged``; checked
    once all start blocks are in) or after ``max_solves`` solves.

    Each new block is orthogonalized twice against the orthonormal basis V; H = V^T A V and
    M = (A V)^T (A V) grow by its rows, so the residual of a Ritz pair (theta, V w) is
    sqrt(w^T M w - theta^2) without forming it. ``twin``, an orthogonal J (x (N,) -> J x)
    with J^2 = -I that commutes with A and G, makes the space J-invariant: one column of each
    block is solved, the other is J times it (blocks of two columns).

    Returns
    -------
    Eigenpairs or None
        (theta (k,) ascending, X (N, k), converged), ``stopped`` when ``deadline`` (a
        :func:`time.perf_counter` value) cut the iteration short; None where a solve is not
        finite.
    """
    N = A.shape[0]
    width = sum(block.shape[1] for block in blocks) + max_solves * blocks[-1].shape[1]
    V, AV = np.zeros((N, width), order="F"), np.zeros((N, width), order="F")  # contiguous columns
    H, M = np.zeros((width, width)), np.zeros((width, width))
    K, block, converged, stopped = 0, blocks[0], False, False
    for step in range(max_solves + len(blocks)):
        if not np.all(np.isfinite(block)):
            return None
        for _ in range(2):
            block = block - V[:, :K] @ (V[:, :K].T @ block)
        block, upper = np.linalg.qr(block)
        block = block[:, np.abs(np.diag(upper)) > 1e-12 * max(np.abs(upper).max(), 1e-300)]
        b = block.shape[1]
        V[:, K : K + b], AV[:, K : K + b] = block, A @ block
        H[: K + b, K : K + b] = V[:, : K + b].T @ AV[:, K : K + b]
        M[: K + b, K : K + b] = AV[:, : K + b].T @ AV[:, K : K + b]
        H[K : K + b, :K], M[K : K + b, :K] = H[:K, K : K + b].T, M[:K, K : K + b].T
        K += b
        theta, W = ritz(H[:K, :K], k)
        squares = np.einsum("ki,kl,li->i", W, M[:K, :K], W) - theta**2
        converged = step >= len(blocks) - 1 and (np.sqrt(max(squares.max(), 0.0)) <= tol or b == 0)
        stopped = not converged and time.perf_counter() >= deadline
        if converged or stopped or step >= max_solves + len(blocks) - 1:
            break
        if step + 1 < len(blocks):
            block = blocks[step + 1]
        elif twin is None:
            block = solve(block)
        else:
            x = solve(block[:, :1])[:, 0]
            block = np.column_stack([x, twin(x)])
    return Eigenpairs(theta, V[:, :K] @ W, converged, stopped=stopped)


# ---------------------------------------------------------------------------- shifts and bounds


def gershgorin_lower(A: sp.spmatrix) -> float:
    """min_i (a_ii - sum_{j != i} |a_ij|) <= lambda_min(A)."""
    A = sp.csr_matrix(A)
    diagonal = A.diagonal()
    off = np.asarray(abs(A).sum(axis=1)).ravel() - np.abs(diagonal)
    return float((diagonal - off).min())


def factor_shifted(
    A: sp.spmatrix, sigma: float, block: int = 0, analysis=None, precision: str = "double"
):
    """A - sigma I and its Cholesky factorization if every pivot is positive.

    Parameters
    ----------
    A : sparse symmetric matrix.
    sigma : the shift.
    block : the size of the blocks whose graph is ordered (0: detected).
    analysis : a :func:`shonan_gtsam.factorization.analyse` of A's pattern to reuse, or None.
    precision : one of :data:`shonan_gtsam.factorization.PRECISIONS`.

    Returns
    -------
    (shifted, factor)
        shifted = fl(A - sigma I) (CSC) and its :func:`shonan_gtsam.factorization.cholesky`,
        or None where a pivot is not positive.
    """
    shifted = factorization.minus_block_diagonal(
        A, np.broadcast_to(sigma * np.eye(1), (A.shape[0], 1, 1))
    )
    factor = factorization.cholesky(shifted, block=block, analysis=analysis, precision=precision)
    if not factor.positive_definite:
        return shifted, None
    return shifted, factor


def eigenvalue_margin(shifted: sp.spmatrix, factor, norm1: float | None = None) -> float:
    """m with lambda_min(A) >= sigma - m, for ``factor`` the positive Cholesky L L^T of
    ``shifted`` = fl(A - sigma I): ||E||_2 <= ||E||_1 of the residual E = P shifted P^T -
    L L^T (evaluated in compensated arithmetic, cpp/margin.hpp), plus one rounding of each
    shifted diagonal entry.

    Parameters
    ----------
    shifted : the float matrix fl(A - sigma I) that was factored.
    factor : its positive definite factor.
    norm1 : that ||E||_1 bound when already computed (None: ``factor.residual_bound``).

    Returns
    -------
    float
        The margin m, rounded upward.
    """
    if norm1 is None:
        norm1 = factor.residual_bound(shifted)[1]
    diagonal = float(np.abs(shifted.diagonal()).max(initial=0.0))
    return np.nextafter(norm1 + UNIT_ROUNDOFF * diagonal * (1 + 4 * UNIT_ROUNDOFF), np.inf)


def proven_lower_eigenvalue(A: sp.spmatrix, sigma: float):
    """(factorization, margin) if A - sigma I is positive definite, else (None, None).

    A positive factorization proves lambda_min(A) >= sigma - margin (:func:`eigenvalue_margin`).
    """
    shifted, factor = factor_shifted(A, sigma)
    if factor is None:
        return None, None
    return factor, eigenvalue_margin(shifted, factor)


def proven_shift(A: sp.spmatrix, sigma: float, analysis=None, precision: str = "double"):
    """The first shift sigma' below the spectrum of A that a positive Cholesky proves:
    ``sigma`` first, then shifts from min(8 sigma, -1e-3 mean(diag A)) growing by 8 down to
    :func:`gershgorin_lower` (FloatingPointError below it).

    Parameters
    ----------
    A : sparse symmetric matrix.
    sigma : the first shift tried.
    analysis : a :func:`shonan_gtsam.factorization.analyse` of A's pattern that every trial
        reuses, or None.
    precision : ``"double"``, or ``"single"``, whose factor proves nothing: it only places
        the shift below the float matrix's spectrum, for shift-invert.

    Returns
    -------
    (sigma', factor, shifted, first)
        The shift, the positive factor of ``shifted`` = fl(A - sigma' I)
        (:func:`factor_shifted`), and whether the first shift succeeded.
    """
    shifted, factor = factor_shifted(A, sigma, analysis=analysis, precision=precision)
    if factor is not None:
        return sigma, factor, shifted, True
    scale = float(np.abs(A.diagonal()).mean()) or 1.0  # A's diagonal may be negative (RAveSS)
    sigma = min(sigma * _SHIFT_GROWTH, -1e-3 * scale)
    floor = gershgorin_lower(A)
    shifted, factor = factor_shifted(A, sigma, analysis=analysis, precision=precision)
    while factor is None:
        if not sigma >= floor:
            raise FloatingPointError("Cholesky failed below the Gershgorin bound")
        sigma *= _SHIFT_GROWTH
        shifted, factor = factor_shifted(A, sigma, analysis=analysis, precision=precision)
    return sigma, factor, shifted, False


# ---------------------------------------------------------------------------- shift-invert


def shift_invert_eigs(
    A: sp.spmatrix,
    factor,
    sigma: float,
    k: int,
    *,
    seed: int = 0,
    tol: float = 1e-10,
    deadline: float | None = None,
):
    """k eigenpairs of A nearest above sigma, from the largest eigenpairs (theta, x) of
    (A - sigma I)^-1 (one sparse solve per product): lambda = sigma + 1 / theta.

    For k = 1 by thick-restart Lanczos (:func:`largest_eigenpairs`), for k > 1 by scipy's
    ``eigsh``, whose many implicit restarts let rounding reveal every copy of a multiple
    eigenvalue (single-vector Lanczos finds one copy only: the d lowest eigenvalues of a
    noiseless graph's Laplacian are one d-fold eigenvalue;
    :func:`shonan_gtsam.initialization.spectral_init` treats the d = 2 case with k = 1).
    Weights spanning many decades can make (A - sigma I)^-1 too ill-conditioned to converge;
    then a dense ``eigh`` of A gives the pairs, up to order :data:`DENSE_EIGEN_LIMIT` (beyond
    it the unconverged ones are returned). These eigenpairs are estimates (reported, and the
    escape direction), never part of a proof.

    Parameters
    ----------
    A : sparse symmetric matrix.
    factor : a factorization of A - sigma I (anything with ``solve(b)`` for b (N, 1)).
    sigma : the shift, below the wanted eigenvalues.
    k : how many eigenpairs.
    seed : seed of the start vector.
    tol : each Ritz pair (theta, x) of OP = (A - sigma I)^-1 to ||OP x - theta x|| <= tol theta.
    deadline : a ``time.perf_counter()`` value (None: the innermost
        :func:`shonan_gtsam.factorization.deadline_scope`'s) at which Lanczos stops with its
        current pairs.

    Returns
    -------
    (values, vectors, converged)
        values (k,) ascending, vectors (N, k); on non-convergence the best available pairs.
    """
    deadline = factorization.current_deadline(deadline)
    N = A.shape[0]
    values, vectors, converged = np.zeros(0), np.zeros((N, 0)), False
    solve = lambda x: factor.solve(x.reshape(-1, 1)).ravel()  # noqa: E731
    v0 = np.random.default_rng(seed).standard_normal(N)
    if k == 1 < N:
        theta, vectors, converged = largest_eigenpairs(
            solve, N, k, v0, tol=tol, basis=20, max_products=max(1000, N), deadline=deadline
        )
        values = sigma + 1.0 / theta
        converged = converged and bool(np.all(np.isfinite(values)))
    elif k < N:
        inverse = spla.LinearOperator((N, N), matvec=solve, dtype=float)
        try:
            values, vectors = spla.eigsh(
                A,
                k=k,
                sigma=sigma,
                OPinv=inverse,
                which="LM",
                v0=v0,
                ncv=min(N - 1, 2 * k + 6),
                tol=tol,
                maxiter=max(1000, N),
            )
            converged = True
        except spla.ArpackNoConvergence as failure:
            if len(failure.eigenvalues) == k:
                values, vectors = failure.eigenvalues, failure.eigenvectors
        except spla.ArpackError:  # e.g. error 3 on tiny matrices (N close to ncv)
            pass
    if not converged and N <= DENSE_EIGEN_LIMIT and time.perf_counter() < deadline:
        values, vectors = np.linalg.eigh(A.toarray())
        values, vectors, converged = values[:k], vectors[:, :k], True
    order = np.argsort(values)
    return values[order], vectors[:, order], converged


def lowest_eigenvectors(A, k: int, **options) -> np.ndarray:
    """The k eigenvectors (columns) of the smallest eigenvalues of a sparse positive
    semidefinite A (see :func:`lowest_eigenpairs`, which takes ``options``)."""
    return lowest_eigenpairs(A, k, **options)[1]


def lowest_eigenpairs(
    A,
    k: int,
    *,
    seed: int = 0,
    analysis=None,
    iterative: bool = False,
    tol: float = 1e-10,
    deadline: float = math.inf,
):
    """The k smallest eigenpairs of a sparse symmetric positive semidefinite A.

    Shift-invert Lanczos (:func:`shift_invert_eigs`) around a shift that the Cholesky of
    A - sigma I proves is below the spectrum (:func:`proven_shift` from
    sigma = -1e-6 mean(diag A)); where Lanczos does not converge (weights spanning many
    decades make (A - sigma I)^-1 ill-conditioned) a dense ``eigh`` gives the pairs up to
    order :data:`DENSE_EIGEN_LIMIT`, and beyond it the unconverged pairs are returned with
    ``converged`` False: still a start, whose result the certificate judges; where fewer
    than k come back, ``FloatingPointError`` says why.

    Parameters
    ----------
    A : sparse symmetric matrix.
    k : how many eigenpairs.
    seed : seed of the start vector.
    analysis : a :func:`shonan_gtsam.factorization.analyse` of A's pattern that every
        factorization reuses, or None.
    iterative : no factorization: Jacobi-preconditioned LOBPCG (:func:`lobpcg_eigenpairs`)
        to a residual of 1e-4 mean(diag A), enough for a start (docs/performance.md).
    tol : the shift-invert Lanczos tolerance (:func:`shift_invert_eigs`).
    deadline : a :func:`time.perf_counter` value (inf: none, the result unchanged) that
        stops the direct path's factorizations (inside the C++) and solves: then the pairs
        are the Rayleigh-Ritz pairs of A on the last solves' results, ``converged`` False
        and ``stopped`` True, or, when no solve had finished,
        :class:`shonan_gtsam.factorization.DeadlineExceeded` is raised. The iterative path
        does not stop inside.

    Returns
    -------
    Eigenpairs
        (values (k,) ascending, vectors (N, k), converged), with ``stopped``.
    """
    if iterative:
        scale = float(A.diagonal().mean()) or 1.0
        values, vectors, _, converged = lobpcg_eigenpairs(
            A, k, block=1, tol=1e-4 * abs(scale), seed=seed
        )
        return Eigenpairs(values, vectors, converged)
    deadline = float(deadline)
    if math.isnan(deadline):
        raise ValueError("deadline must be a time.perf_counter() value or inf, got nan")
    if deadline == math.inf:
        return Eigenpairs(*shift_invert_lowest(A, k, seed, analysis, tol)[:3])
    recorder = Recorder(deadline, 2 * k + 6)
    try:
        with factorization.deadline_scope(deadline):
            return Eigenpairs(
                *shift_invert_lowest(A, k, seed, analysis, tol, "double", recorder)[:3]
            )
    except Stopped:
        pass
    except factorization.DeadlineExceeded:
        if recorder.factor is None:
            raise
    pairs = recorder.ritz_pairs(A, k)
    if pairs is None:
        raise factorization.DeadlineExceeded(
            "the deadline passed before the eigensolver's first solves"
        )
    return Eigenpairs(*pairs, False, stopped=True)


def shift_invert_lowest(
    A, k: int, seed: int, analysis, tol: float, precision: str = "double", recorder=None
):
    """:func:`lowest_eigenpairs`' direct path, with the factor of A - sigma I it used.

    A ``"single"`` factor is made only for entries of A within :data:`SINGLE_RANGE`
    (:func:`fits_single`), and the double one replaces it where its factorization fails, its
    Lanczos does not converge, or its solves may be less accurate than :data:`SINGLE_ERROR`
    (:func:`_single_error`) and the pairs fail the residual check in double
    (:func:`_ritz_in_double`).

    Parameters
    ----------
    A : sparse symmetric positive semidefinite matrix.
    k : how many eigenpairs.
    seed : seed of the start vector.
    analysis : a :func:`shonan_gtsam.factorization.analyse` of A's pattern, or None.
    tol : the shift-invert Lanczos tolerance.
    precision : the factor's, ``"double"`` or ``"single"``.
    recorder : a :class:`Recorder` that sees every solve and raises :class:`Stopped` at its
        deadline, or None.

    Returns
    -------
    (values, vectors, converged, factor)
    """
    if precision == "single" and not fits_single(A):
        precision = "double"
    scale = float(np.abs(A.diagonal()).mean()) or 1.0
    try:
        sigma, factor, _, _ = proven_shift(A, -1e-6 * scale, analysis, precision)
        operator = factor if recorder is None else recorder.watch(factor)
        values, vectors, converged = shift_invert_eigs(A, operator, sigma, k, seed=seed, tol=tol)
    except FloatingPointError:
        if precision == "double":
            raise
        converged = False
    if precision == "single":
        if converged and vectors.shape[1] == k and _single_error(A, sigma, values) > SINGLE_ERROR:
            values, vectors, converged = _ritz_in_double(A, vectors, tol)
        if not (converged and vectors.shape[1] == k):
            return shift_invert_lowest(A, k, seed, analysis, tol, "double", recorder)
    if vectors.shape[1] == k:
        return values, vectors, converged, factor
    N, diagonal = A.shape[0], A.diagonal()
    raise FloatingPointError(
        f"shift-invert Lanczos returned {vectors.shape[1]} of the {k} lowest eigenvectors of "
        f"a {N} x {N} matrix (diagonal from {diagonal.min():.3g} to {diagonal.max():.3g}: "
        f"weights spanning many decades make it ill-conditioned), and it is above the dense "
        f"fallback's limit {DENSE_EIGEN_LIMIT}; rescale or drop the weakest "
        "measurements"
    )


def _ritz_in_double(A, vectors: np.ndarray, tol: float):
    """(values, vectors, converged): the Rayleigh-Ritz pairs of A on the span of ``vectors``
    (found with single-precision solves that may be inaccurate; :func:`rayleigh_ritz`),
    converged when every residual ||A x - theta x|| <= tol ||A||_inf: what the double factor's
    Lanczos guarantees (its ||OP x - theta x|| <= tol theta, OP = (A - sigma I)^-1, gives
    ||A x - lambda x|| <= tol ||A - sigma I||), whatever the single solves' error."""
    pairs = rayleigh_ritz(A, vectors, vectors.shape[1], orthonormalize="qr")
    if pairs is None:
        return np.zeros(0), vectors, False
    values, vectors, product = pairs
    residual = np.linalg.norm(product - vectors * values, axis=0).max()
    norm = float(abs(A).sum(axis=1).max())
    return values, vectors, bool(residual <= tol * norm)


def fits_single(A) -> bool:
    """Whether the diagonal of the positive semidefinite A (the weighted degrees, for a
    Laplacian: every entry of A and of its factor is at most the largest) lies within
    :data:`SINGLE_RANGE`: a smaller off-diagonal entry that float flushes to zero perturbs A
    by less than float's own rounding of the diagonal."""
    diagonal = np.abs(A.diagonal())
    return bool(SINGLE_RANGE[0] <= diagonal.min() and diagonal.max() <= SINGLE_RANGE[1])


def _single_error(A, sigma: float, values: np.ndarray) -> float:
    """u_float kappa(A - sigma I), the relative error bound of a single-precision solve, with
    kappa <= (||A||_inf - sigma) / (lambda_1 - sigma) from the lowest Ritz value."""
    norm = float(abs(A).sum(axis=1).max())
    return float(np.finfo(np.float32).eps / 2 * (norm - sigma) / (values.min() - sigma))


class Stopped(Exception):
    """The spectral start's deadline passed between two solves."""


class Recorder:
    """Watches the shift-invert solves of a deadline-bound spectral start: raises
    :class:`Stopped` before a solve once ``deadline`` has passed, and keeps the last
    ``keep`` results OP x (they span the directions the eigensolver converges to) and the
    last factor, for :meth:`ritz_vectors`."""

    def __init__(self, deadline: float, keep: int):
        self.deadline = deadline
        self.results: collections.deque[np.ndarray] = collections.deque(maxlen=keep)
        self.factor = None

    def watch(self, factor):
        self.factor = factor
        return _Watched(factor, self)

    def ritz_vectors(self, A, k: int):
        """The k Rayleigh-Ritz vectors of A of smallest Ritz values on the span of the kept
        results (N x k), or None when that span has fewer than k dimensions."""
        pairs = self.ritz_pairs(A, k)
        return None if pairs is None else pairs[1]

    def has(self, k: int) -> bool:
        """Whether k results are kept (else :meth:`ritz_vectors` is None, whatever A)."""
        return len(self.results) >= k

    def ritz_pairs(self, A, k: int) -> tuple[np.ndarray, np.ndarray] | None:
        """(values (k,), vectors (N, k)) of :meth:`ritz_vectors` (:func:`rayleigh_ritz`), or
        None."""
        if not self.has(k):
            return None
        pairs = rayleigh_ritz(A, np.column_stack(list(self.results)), k)
        return None if pairs is None else pairs[:2]


class _Watched:
    """A factor whose ``solve`` the :class:`Recorder` watches (the rest is the factor's)."""

    def __init__(self, factor, recorder: Recorder):
        self._factor, self._recorder = factor, recorder

    def solve(self, b):
        if time.perf_counter() >= self._recorder.deadline:
            raise Stopped
        x = self._factor.solve(b)
        self._recorder.results.extend(np.asarray(x).T)
        return x

    def __getattr__(self, name):
        return getattr(self._factor, name)


# ---------------------------------------------------------------------------- LOBPCG


def block_jacobi(A: sp.spmatrix, block: int) -> spla.LinearOperator:
    """LOBPCG's preconditioner: the inverse of A's b x b diagonal blocks, each shifted to
    A_ii - mu I with mu = min(0, smallest eigenvalue of any diagonal block) - 0.5 mean|diag A|,
    as a linear operator. It is symmetric positive definite even where A is indefinite (a
    certificate C away from the optimum), and by Cauchy interlacing mu stays below the
    blocks' spectra (docs/performance.md: what the shift saves over the unshifted blocks'
    absolute values)."""
    N = A.shape[0]
    if N % block:
        raise ValueError(f"block size {block} does not divide the matrix size {N}")
    A = sp.coo_matrix(sp.csr_matrix(A))  # duplicates summed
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


def lobpcg_eigenpairs(
    A: sp.spmatrix,
    k: int,
    *,
    block: int,
    tol: float,
    seed: int = 0,
    max_iterations: int = MAX_ITERATIONS,
):
    """Estimates of the k smallest eigenpairs of the symmetric A by block-Jacobi
    preconditioned LOBPCG (:func:`block_jacobi`; a block of k + 2 vectors, which keeps the
    wanted ones apart from the next). Estimates only (module docstring).

    Parameters
    ----------
    A : sparse symmetric matrix.
    k : how many eigenpairs.
    block : the size b of the diagonal blocks that precondition.
    tol : the residual ||A v - lambda v|| of convergence.
    seed : seed of the start block.
    max_iterations : LOBPCG iterations before giving up.

    Returns
    -------
    (values, vectors, residuals, converged)
        values (k,) ascending, unit vectors (N, k), residuals[i] = ||A v_i - values[i] v_i||,
        and whether all k are below ``tol``.
    """
    N = A.shape[0]
    size = min(k + 2, N)
    X = np.random.default_rng(seed).standard_normal((N, size))
    if 5 * size >= N:  # LOBPCG needs N >> block: tiny matrices are solved densely
        values, vectors = np.linalg.eigh(A.toarray())
    else:
        A = sp.csr_matrix(A)
        with warnings.catch_warnings():  # non-convergence is reported by the residuals
            warnings.simplefilter("ignore", UserWarning)
            values, vectors = spla.lobpcg(
                A, X, M=block_jacobi(A, block), tol=tol, largest=False, maxiter=max_iterations
            )
    order = np.argsort(values)[:k]
    values, vectors = values[order], vectors[:, order]
    vectors = vectors / np.linalg.norm(vectors, axis=0)
    residuals = np.linalg.norm(A @ vectors - vectors * values, axis=0)
    return values, vectors, residuals, bool(np.all(residuals <= tol))
