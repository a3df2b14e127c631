"""Initial rotations: seeded random (the Shonan paper's protocol), spectral and anchored
chordal.

The spectral start takes a ``deadline`` (a :func:`time.perf_counter` value): at it the
factorizations (inside the C++) and the shift-invert eigensolver stop, and the start is the
current Ritz vectors rounded to rotations (or, before any solve, the spanning-tree chaining
of the measurements, :func:`tree_start`), flagged ``stopped``.
"""
from __future__ import annotations

import collections
import math
import time

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph

from . import so
from . import certificate, factorization
from .iterative import lowest_eigenpairs as iterative_eigenpairs
from .certificate import proven_shift, shift_invert_eigs
from .lanczos import Eigenpairs
from .problem import Problem
from .rounding import round_solution


def random_init(problem: Problem, p: int, rng: np.random.Generator) -> np.ndarray:
    """n Haar-random rotations of SO(p) (Shonan Sec. 5: "a randomly-sampled point Q in
    SO(p)^n at level p"), shape (n, p, p)."""
    return so.random_rotations(problem.n, p, rng)


#: Relative residual tolerance of the spectral start's eigenvectors (ARPACK's criterion,
#: ||OP x - theta x|| <= tol theta for OP = (L - sigma I)^-1): a start, refined by LM. On a
#: 3e4-node 3D SLAM-like graph 1e-4 takes 14 sparse solves where 1e-10 takes 23, and its
#: rounded cost is 2e-10 relative above.
START_TOL = 1e-4
#: Precision of the spectral start's factor of L - sigma I (:func:`spectral_start`).
START_PRECISION = "single"
#: The range of L's diagonal (the weighted degrees) within which its factor is made in
#: single precision (float's normal range is 1.2e-38 .. 3.4e38, and every entry of a
#: positive semidefinite matrix and of its factor is at most its largest diagonal entry):
#: weights beyond it, which Problem's WEIGHT_RANGE allows, take the double factor.
SINGLE_RANGE = (1e-30, 1e30)
#: Largest relative error bound of the single-precision start's solves (:func:`_single_error`)
#: whose Lanczos pairs are taken as they are: 2e-4 to 6e-4 on the graphs of ``shonan bench
#: scale``; weights over 16 decades (tests/test_robustness.py), a noiseless graph
#: (lambda_1 = 0) or a nearly noiseless one (parking-garage) exceed it. Beyond it the pairs'
#: residuals are checked in double (:func:`_ritz_in_double`), and only where they fail is
#: the double factor made.
SINGLE_ERROR = 1e-2

#: Residual ||L x - theta x|| / mean(diag L) of the chordal start's Ritz vectors at which its
#: iteration stops (:func:`chordal_start`): a start, which LM refines; at it the rounded
#: start is as near the optimum as the spectral start's (docs/performance.md).
CHORDAL_TOL = 1e-5
#: Most block solves of the chordal start's iteration after the chordal solve.
CHORDAL_MAX_SOLVES = 20


class SpectralStart(tuple):
    """``(R, factor)`` of :func:`spectral_start`, unpacked as a pair, with ``stopped``: True
    when its deadline cut the eigensolver short (R is then the current Ritz vectors rounded,
    or :func:`tree_start` when no solve had finished; a valid start either way)."""

    def __new__(cls, R: np.ndarray, factor, stopped: bool = False):
        self = super().__new__(cls, (R, factor))
        self.stopped = stopped
        return self

    @property
    def rotations(self) -> np.ndarray:
        return self[0]

    @property
    def factor(self):
        return self[1]


def spectral_init(problem: Problem, **options) -> np.ndarray:
    """Rotations (n, d, d) from the d eigenvectors of L with the smallest eigenvalues
    (:func:`spectral_start`, which takes ``options``, ``deadline`` included, without its
    factor)."""
    return spectral_start(problem, **options)[0]


def spectral_start(problem: Problem, *, eigensolver: str = "auto",
                   memory_budget: float | None = None, tol: float | None = None,
                   precision: str | None = None,
                   deadline: float = math.inf) -> SpectralStart:
    """(R, factor): rotations (n, d, d) from the d eigenvectors of L with the smallest
    eigenvalues, and the positive definite Cholesky factor of L - sigma I (sigma <= 0) that
    the eigensolver used (None on the iterative path), which can precondition LM
    (:func:`shonan_gtsam.native.pcg_plan`). The factor is in single precision
    (:data:`START_PRECISION`; :func:`shonan_gtsam.factorization.cholesky`) where float can
    hold L and solve accurately enough (:data:`SINGLE_RANGE`, :data:`SINGLE_ERROR`; else in
    double): the start needs its eigenvectors to :data:`START_TOL` only, and agrees with the
    double factor's to 1e-5 (tested). On a 3D SLAM-like graph of 10^5 nodes the single factor
    takes half the memory, factors 1.8x and solves 1.5x faster.

    With Y (dn x d) those eigenvectors, Y Y^T is the best rank-d approximation of the
    relaxation's solution in the noiseless limit (L R^T = 0 there), so the blocks
    S_i = Y_i^T form a point of R^{d x d n} that Shonan Algorithm 1 rounds to SO(d)^n. The
    eigenvectors come from :func:`lowest_eigenpairs`, by the path that ``eigensolver`` and
    ``memory_budget`` choose (:func:`shonan_gtsam.factorization.choose_eigensolver`; the
    direct one reuses the problem's :meth:`Problem.cholesky_analysis`).

    For d = 2 every block of L is a multiple of a rotation or of I, so L commutes with
    I_n (x) J (J the rotation by pi/2) and each eigenvalue is double, with eigenspace
    span{v, (I (x) J) v}: one eigenvector v gives both columns of Y. (Lanczos from one start
    vector would otherwise wait for rounding errors to reveal the second copy: 134 instead of
    ~35 sparse solves on a 10^5-node 2D graph.)

    ``tol`` and ``precision`` (default :data:`START_TOL` and :data:`START_PRECISION`, a
    start's) are the eigenvectors' tolerance and the factor's precision: chordal linear
    averaging, whose result these rotations are, asks for 1e-10 in double.

    ``deadline`` (a :func:`time.perf_counter` value; inf, the default: none, and the result
    is unchanged) stops the analysis and factorizations inside the C++
    (:func:`shonan_gtsam.factorization.deadline_scope`) and the eigensolver before its next
    sparse solve: the start is then the Rayleigh-Ritz vectors of L on the last solves'
    results, rounded as above, or :func:`tree_start` when none had finished; the result's
    ``stopped`` is True and its factor the last positive definite one made (or None). The
    iterative path (LOBPCG) is not stopped inside: past the deadline before it starts, the
    start is :func:`tree_start`.
    """
    deadline = float(deadline)
    if math.isnan(deadline):
        raise ValueError("deadline must be a time.perf_counter() value or inf, got nan")
    if deadline == math.inf:
        return SpectralStart(*_spectral(problem, eigensolver, memory_budget, tol, precision))
    recorder = _Recorder(deadline, 2 * _k(problem.d) + 6)
    try:
        if time.perf_counter() >= deadline:
            raise _Stopped
        with factorization.deadline_scope(deadline):
            return SpectralStart(*_spectral(problem, eigensolver, memory_budget, tol, precision,
                                            recorder))
    except (_Stopped, factorization.DeadlineExceeded):
        pass
    k = _k(problem.d)
    vectors = recorder.ritz_vectors(problem.laplacian(), k) if recorder.has(k) else None
    R = tree_start(problem) if vectors is None else _rotations(problem, vectors)
    return SpectralStart(R, recorder.factor, stopped=True)


def _k(d: int) -> int:
    """Eigenvectors the spectral start computes (d = 2: one, see :func:`spectral_start`)."""
    return 1 if d == 2 else d


def _spectral(problem: Problem, eigensolver: str, memory_budget, tol, precision, recorder=None):
    """(R, factor) of :func:`spectral_start`; ``recorder`` (a :class:`_Recorder`) watches
    the shift-invert solves for the deadline."""
    path, analysis = factorization.choose_eigensolver(problem, eigensolver, memory_budget)
    k = _k(problem.d)
    L = problem.laplacian()
    if path == "iterative":
        vectors, factor = lowest_eigenpairs(L, k, iterative=True)[1], None
    else:
        _, vectors, _, factor = _shift_invert_lowest(
            L, k, 0, analysis, START_TOL if tol is None else tol,
            START_PRECISION if precision is None else precision, recorder)
    return _rotations(problem, vectors), factor


def _rotations(problem: Problem, vectors: np.ndarray) -> np.ndarray:
    """Shonan Algorithm 1's rounding of the blocks of the lowest eigenvectors (dn x k)."""
    d, n = problem.d, problem.n
    if d == 2:
        v = vectors.reshape(n, 2)
        Y = np.stack([v, v[:, ::-1] * [-1.0, 1.0]], axis=2)  # columns v_i, J v_i
    else:   # rows d i .. d i + d
        Y = vectors.reshape(n, d, d)
    return round_solution(np.swapaxes(Y, 1, 2))  # S_i = Y_i^T, shape (n, d, d)


def lowest_eigenvectors(A, k: int, **options) -> np.ndarray:
    """The k eigenvectors (columns) of the smallest eigenvalues of a sparse positive
    semidefinite A (see :func:`lowest_eigenpairs`, which takes ``options``)."""
    return lowest_eigenpairs(A, k, **options)[1]


def lowest_eigenpairs(A, k: int, *, seed: int = 0, analysis=None, iterative: bool = False,
                      tol: float = 1e-10, deadline: float = math.inf):
    """(values, vectors, converged): the k smallest eigenpairs of a sparse symmetric A.

    Shift-invert Lanczos around a shift that the Cholesky of A - sigma I proves is below the
    spectrum (from sigma = -1e-6 mean(diag A)), every factorization reusing ``analysis``
    (:func:`shonan_gtsam.factorization.analyse` of A's pattern) when given; where Lanczos
    does not converge (weights spanning many decades make (A - sigma I)^-1 ill-conditioned)
    a dense ``eigh`` gives the pairs up to order
    :data:`shonan_gtsam.certificate.DENSE_EIGEN_LIMIT`, and beyond it the unconverged pairs
    are returned with ``converged`` False (:func:`shonan_gtsam.certificate.shift_invert_eigs`):
    still a start, whose result the certificate judges; where fewer than k come back,
    ``FloatingPointError`` says why. With ``iterative`` there is no
    factorization: Jacobi-preconditioned LOBPCG to a residual of 1e-4 mean(diag A)
    (:func:`shonan_gtsam.iterative.lowest_eigenpairs`; enough for a start: on a 3000-node
    SLAM graph its rounded cost is 6e-5 above the exact vectors', 7x faster than to 1e-8).
    ``tol``: the shift-invert Lanczos tolerance
    (:func:`shonan_gtsam.certificate.shift_invert_eigs`).

    Returns a :class:`shonan_gtsam.lanczos.Eigenpairs` (unpacked as the triple). ``deadline``
    (a :func:`time.perf_counter` value; inf: none, the result unchanged) stops the direct
    path's factorizations (inside the C++) and solves: then the pairs are the Rayleigh-Ritz
    pairs of A on the last solves' results, ``converged`` False and ``stopped`` True, or,
    when no solve had finished, :class:`shonan_gtsam.factorization.DeadlineExceeded` is
    raised. The iterative path does not stop inside.
    """
    if iterative:
        scale = float(A.diagonal().mean()) or 1.0
        values, vectors, _, converged = iterative_eigenpairs(A, k, block=1, tol=1e-4 * abs(scale),
                                                             seed=seed)
        return Eigenpairs(values, vectors, converged)
    deadline = float(deadline)
    if math.isnan(deadline):
        raise ValueError("deadline must be a time.perf_counter() value or inf, got nan")
    if deadline == math.inf:
        return Eigenpairs(*_shift_invert_lowest(A, k, seed, analysis, tol)[:3])
    recorder = _Recorder(deadline, 2 * k + 6)
    try:
        with factorization.deadline_scope(deadline):
            return Eigenpairs(*_shift_invert_lowest(A, k, seed, analysis, tol, "double",
                                                    recorder)[:3])
    except _Stopped:
        pass
    except factorization.DeadlineExceeded:
        if recorder.factor is None:
            raise
    pairs = recorder.ritz_pairs(A, k)
    if pairs is None:
        raise factorization.DeadlineExceeded("the deadline passed before the eigensolver's "
                                             "first solves")
    return Eigenpairs(*pairs, False, stopped=True)


def _shift_invert_lowest(A, k: int, seed: int, analysis, tol: float, precision: str = "double",
                         recorder=None):
    """(values, vectors, converged, factor) of :func:`lowest_eigenpairs`' direct path, with
    the factor of A - sigma I it used, in ``precision``. A ``"single"`` one is made only for
    entries of A within :data:`SINGLE_RANGE`, and the double one replaces it where its
    factorization fails, its Lanczos does not converge, or its solves may be less accurate
    than :data:`SINGLE_ERROR` (:func:`_single_error`). A ``recorder`` (:class:`_Recorder`)
    sees every solve and raises :class:`_Stopped` at its deadline."""
    if precision == "single" and not _fits_single(A):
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
            return _shift_invert_lowest(A, k, seed, analysis, tol, "double", recorder)
    if vectors.shape[1] == k:
        return values, vectors, converged, factor
    N, diagonal = A.shape[0], A.diagonal()
    raise FloatingPointError(
        f"shift-invert Lanczos returned {vectors.shape[1]} of the {k} lowest eigenvectors of "
        f"a {N} x {N} matrix (diagonal from {diagonal.min():.3g} to {diagonal.max():.3g}: "
        f"weights spanning many decades make it ill-conditioned), and it is above the dense "
        f"fallback's limit {certificate.DENSE_EIGEN_LIMIT}; rescale or drop the weakest "
        "measurements")


def _ritz_in_double(A, vectors: np.ndarray, tol: float):
    """(values, vectors, converged): the Rayleigh-Ritz pairs of A on the span of ``vectors``
    (found with single-precision solves that may be inaccurate), converged when every
    residual ||A x - theta x|| <= tol ||A||_inf: what the double factor's Lanczos guarantees
    (its ||OP x - theta x|| <= tol theta, OP = (A - sigma I)^-1, gives
    ||A x - lambda x|| <= tol ||A - sigma I||), whatever the single solves' error."""
    basis, _ = np.linalg.qr(vectors)
    product = A @ basis
    values, rotation = np.linalg.eigh(basis.T @ product)
    vectors, product = basis @ rotation, product @ rotation
    residual = np.linalg.norm(product - vectors * values, axis=0).max()
    norm = float(abs(A).sum(axis=1).max())
    return values, vectors, bool(residual <= tol * norm)


def _fits_single(A) -> bool:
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


def chordal_start(problem: Problem, *, eigensolver: str = "auto",
                  memory_budget: float | None = None,
                  deadline: float = math.inf) -> SpectralStart:
    """(R, factor): the anchored chordal relaxation refined to the spectral start's
    eigenvectors with its own factor, rounded, and that positive definite Cholesky factor,
    which can precondition LM as the spectral start's does
    (:func:`shonan_gtsam.native.pcg_plan`). One factorization where the single-precision
    one serves.

    With Y (dn x d) of blocks Y_i = R_i^T, f(R) = tr(Y^T L Y) (docs/conventions.md).
    Dropping R_i in SO(d) and fixing Y_a = I at the anchor a (the node of largest weighted
    degree) leaves a linear least-squares problem with normal equations L_ff Y_f = -L_fa
    (f: the other nodes), solved as G Y = B: G is L with block row and column a replaced by
    those of the identity (a pattern within the problem's, so the factorization reuses
    :meth:`Problem.cholesky_analysis`) and B = -L_{:,a} with block a set to I.

    G = L + Delta with Delta supported on block row and column a (rank <= 2d), so an
    eigenvector of L of eigenvalue lambda, v = (G - lambda I)^-1 Delta v, lies near the block
    Krylov space of G^-1 on range(G^-1 Delta) = span{E_a, Y} (E_a: the anchor's unit vectors;
    G^-1 E_a = E_a). :func:`_grounded_iteration` grows that space one block solve at a time
    and takes the Rayleigh-Ritz vectors of L of the d smallest values, until their residual
    ||L x - theta x|| is below :data:`CHORDAL_TOL` mean(diag L) (or after
    :data:`CHORDAL_MAX_SOLVES` solves); they are rounded as the spectral start's
    (Shonan Algorithm 1). The residual is L's own, in double, so the factor may be in
    single precision (:data:`START_PRECISION`, where G's diagonal lies within
    :data:`SINGLE_RANGE`): its solves only span the space. Where the single factor is not
    positive definite or its iteration does not converge, the double one replaces it.

    G is positive definite for a connected graph. Where the eigensolver path is iterative
    (``eigensolver``, ``memory_budget``: :func:`shonan_gtsam.factorization.choose_eigensolver`)
    or the double factorization does not prove G positive definite, the start is
    :func:`spectral_start`'s. ``deadline`` (a :func:`time.perf_counter` value) stops the
    factorization (the start is then :func:`tree_start`) and the iteration (its current
    Ritz vectors), flagged ``stopped``.
    """
    try:
        with factorization.deadline_scope(deadline):
            if time.perf_counter() >= deadline:
                raise factorization.DeadlineExceeded("the chordal start's deadline passed")
            path, analysis = factorization.choose_eigensolver(problem, eigensolver,
                                                              memory_budget)
            start = None if path == "iterative" else _chordal(problem, analysis, deadline)
    except factorization.DeadlineExceeded:
        return SpectralStart(tree_start(problem), None, stopped=True)
    if start is None:
        return spectral_start(problem, eigensolver=path, memory_budget=memory_budget,
                              deadline=deadline)
    return start


def _chordal(problem: Problem, analysis, deadline: float) -> SpectralStart | None:
    """:func:`chordal_start` on the direct path, None where no factor of G serves."""
    n, d = problem.n, problem.d
    L = problem.laplacian()
    i, j = problem.edges[:, 0], problem.edges[:, 1]
    degree = np.bincount(i, problem.weights, n) + np.bincount(j, problem.weights, n)
    anchor = d * int(np.argmax(degree)) + np.arange(d)
    free = np.ones(n * d)
    free[anchor] = 0.0
    G = (sp.diags(free) @ L @ sp.diags(free) + sp.diags(1.0 - free)).tocsc()
    G.sort_indices()
    B = -(L[:, anchor].toarray() * free[:, None])
    B[anchor] = np.eye(d)
    for precision in (START_PRECISION, "double") if _fits_single(G) else ("double",):
        factor = factorization.cholesky(G, analysis=analysis, precision=precision)
        if not factor.positive_definite:
            continue
        X, converged, stopped = _grounded_iteration(L, factor, factor.solve(B), anchor,
                                                    deadline)
        if X is not None and (converged or stopped or precision == "double"):
            R = round_solution(np.swapaxes(X.reshape(n, d, d), 1, 2))
            return SpectralStart(R, factor, stopped=stopped)
    return None


def _grounded_iteration(L, factor, Y: np.ndarray, anchor: np.ndarray, deadline: float):
    """(X, converged, stopped): the d Rayleigh-Ritz vectors of L of smallest values (N x d)
    on the block Krylov space span{E_a, Y, G^-1 Y, G^-2 Y, ...} of ``factor`` (G), grown
    until their residual meets :data:`CHORDAL_TOL` (``converged``, :func:`chordal_start`).

    Each new block is orthogonalized twice against the orthonormal basis V; H = V^T L V and
    M = (L V)^T (L V) grow by its rows, so the residual of a Ritz pair (theta, V w) is
    sqrt(w^T M w - theta^2) without forming it. For d = 2, L and G commute with I (x) J (J
    the rotation by pi/2, :func:`spectral_start`), so the space is J-invariant and one
    column of each block is solved, the other is J times it. X is None where a solve is
    not finite; ``stopped`` when ``deadline`` cut the iteration short."""
    N, d = Y.shape
    tolerance = CHORDAL_TOL * (float(np.abs(L.diagonal()).mean()) or 1.0)
    width = d * (CHORDAL_MAX_SOLVES + 2)
    V, LV = np.zeros((N, width)), np.zeros((N, width))
    H, M = np.zeros((width, width)), np.zeros((width, width))
    V[anchor, :d] = np.eye(d)
    K, block, converged, stopped = 0, V[:, :d].copy(), False, False
    for solves in range(CHORDAL_MAX_SOLVES + 2):
        if not np.all(np.isfinite(block)):
            return None, False, False
        for _ in range(2):
            block = block - V[:, :K] @ (V[:, :K].T @ block)
        block, upper = np.linalg.qr(block)
        block = block[:, np.abs(np.diag(upper)) > 1e-12 * max(np.abs(upper).max(), 1e-300)]
        k = block.shape[1]
        V[:, K:K + k], LV[:, K:K + k] = block, L @ block
        H[:K + k, K:K + k] = V[:, :K + k].T @ LV[:, K:K + k]
        M[:K + k, K:K + k] = LV[:, :K + k].T @ LV[:, K:K + k]
        H[K:K + k, :K], M[K:K + k, :K] = H[:K, K:K + k].T, M[:K, K:K + k].T
        K += k
        theta, W = np.linalg.eigh(0.5 * (H[:K, :K] + H[:K, :K].T))
        W = W[:, :d]
        squares = np.einsum("ki,kl,li->i", W, M[:K, :K], W) - theta[:d] ** 2
        converged = solves > 0 and (np.sqrt(max(squares.max(), 0.0)) <= tolerance or k == 0)
        stopped = not converged and time.perf_counter() >= deadline
        if converged or stopped or solves > CHORDAL_MAX_SOLVES:
            break
        if solves == 0:
            block = Y
        elif d == 2:
            x = factor.solve(block[:, :1]).reshape(-1, 2)
            block = np.column_stack([x.ravel(), (x[:, ::-1] * [-1.0, 1.0]).ravel()])
        else:
            block = factor.solve(block)
    return V[:, :K] @ W, converged, stopped


def tree_start(problem: Problem) -> np.ndarray:
    """Rotations (n, d, d) chained along a breadth-first spanning tree of the measurements
    from the node of largest weighted degree (R_j = R_i R_ij on each tree edge, R_root = I;
    nodes outside its component stay I): O(n log n + m), the fallback start when the spectral
    start's deadline passes before any solve."""
    n, d = problem.n, problem.d
    i, j = problem.edges[:, 0], problem.edges[:, 1]
    degree = np.bincount(i, problem.weights, n) + np.bincount(j, problem.weights, n)
    root = int(np.argmax(degree))
    graph = sp.coo_matrix((np.ones(problem.m), (i, j)), shape=(n, n)).tocsr()
    _, parent = csgraph.breadth_first_order(graph, root, directed=False,
                                            return_predecessors=True)
    # Each node's rotation relative to its parent (R_v = R_parent T_v), by an edge joining them.
    key = np.concatenate([i * n + j, j * n + i])
    relative = np.concatenate([problem.rotations, np.swapaxes(problem.rotations, 1, 2)])
    order = np.argsort(key, kind="stable")
    T = np.broadcast_to(np.eye(d), (n, d, d)).copy()
    up = np.arange(n)
    child = np.flatnonzero(parent >= 0)
    found = order[np.searchsorted(key[order], parent[child] * n + child)]
    T[child] = relative[found]
    up[child] = parent[child]
    while np.any(up != up[up]):   # pointer doubling: R_v = R_up(v) T_v, up(v) -> up(up(v))
        T = T[up] @ T
        up = up[up]
    return so.project_to_rotations(T)


class _Stopped(Exception):
    """The spectral start's deadline passed between two solves."""


class _Recorder:
    """Watches the shift-invert solves of a deadline-bound spectral start: raises
    :class:`_Stopped` before a solve once ``deadline`` has passed, and keeps the last
    ``keep`` results OP x (they span the directions the eigensolver converges to) and the
    last factor, for :meth:`ritz_vectors`."""

    def __init__(self, deadline: float, keep: int):
        self.deadline = deadline
        self.results = collections.deque(maxlen=keep)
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

    def ritz_pairs(self, A, k: int):
        """(values (k,), vectors (N, k)) of :meth:`ritz_vectors`, or None."""
        if not self.has(k):
            return None
        U, s, _ = np.linalg.svd(np.column_stack(list(self.results)), full_matrices=False)
        Q = U[:, s > 1e-10 * s[0]] if s[0] > 0 else U[:, :0]
        if Q.shape[1] < k or not np.all(np.isfinite(Q)):
            return None
        H = Q.T @ (A @ Q)
        values, W = np.linalg.eigh((H + H.T) / 2)
        return values[:k], Q @ W[:, :k]


class _Watched:
    """A factor whose ``solve`` the :class:`_Recorder` watches (the rest is the factor's)."""

    def __init__(self, factor, recorder: _Recorder):
        self._factor, self._recorder = factor, recorder

    def solve(self, b):
        if time.perf_counter() >= self._recorder.deadline:
            raise _Stopped
        x = self._factor.solve(b)
        self._recorder.results.extend(np.asarray(x).T)
        return x

    def __getattr__(self, name):
        return getattr(self._factor, name)
