"""Initial rotations: seeded random (the Shonan paper's protocol), spectral and anchored
chordal.

The spectral start takes a ``deadline`` (a :func:`time.perf_counter` value): at it the
factorizations (inside the C++) and the shift-invert eigensolver stop, and the start is the
current Ritz vectors rounded to rotations (or, before any solve, the spanning-tree chaining
of the measurements, :func:`tree_start`), flagged ``stopped``.
"""

from __future__ import annotations

import math
import time

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph

from . import eigen, factorization, so

# Re-exported: their documented spellings before they moved to eigen.py.
from .eigen import (  # noqa: F401
    SINGLE_ERROR,
    SINGLE_RANGE,
    lowest_eigenpairs,
    lowest_eigenvectors,
)
from .problem import Problem
from .rounding import round_solution


def random_init(problem: Problem, p: int, rng: np.random.Generator) -> np.ndarray:
    """n Haar-random rotations of SO(p) (Shonan Sec. 5: "a randomly-sampled point Q in
    SO(p)^n at level p"), shape (n, p, p)."""
    return so.random_rotations(problem.n, p, rng)


#: Relative residual tolerance of the spectral start's eigenvectors (ARPACK's criterion,
#: ||OP x - theta x|| <= tol theta for OP = (L - sigma I)^-1): a start, refined by LM
#: (docs/performance.md: the solves it saves).
START_TOL = 1e-2
#: Precision of the spectral start's factor of L - sigma I (:func:`spectral_start`).
START_PRECISION = "single"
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

    stopped: bool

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


def spectral_start(
    problem: Problem,
    *,
    eigensolver: str = "auto",
    memory_budget: float | None = None,
    tol: float | None = None,
    precision: str | None = None,
    deadline: float = math.inf,
) -> SpectralStart:
    """(R, factor): rotations (n, d, d) from the d eigenvectors of L with the smallest
    eigenvalues, and the positive definite Cholesky factor of L - sigma I (sigma <= 0) that
    the eigensolver used (None on the iterative path), which can precondition LM
    (:func:`shonan_gtsam.native.pcg_plan`). The factor is in single precision
    (:data:`START_PRECISION`; :func:`shonan_gtsam.factorization.cholesky`) where float can
    hold L and solve accurately enough (:data:`shonan_gtsam.eigen.SINGLE_RANGE`,
    :data:`shonan_gtsam.eigen.SINGLE_ERROR`; else in double): the start needs its
    eigenvectors to :data:`START_TOL` only, and agrees with the double factor's to 1e-5
    (tested); the single factor takes half the memory (docs/performance.md: its speed).

    With Y (dn x d) those eigenvectors, Y Y^T is the best rank-d approximation of the
    relaxation's solution in the noiseless limit (L R^T = 0 there), so the blocks
    S_i = Y_i^T form a point of R^{d x d n} that Shonan Algorithm 1 rounds to SO(d)^n. The
    eigenvectors come from :func:`shonan_gtsam.eigen.lowest_eigenpairs`, by the path that
    ``eigensolver`` and ``memory_budget`` choose
    (:func:`shonan_gtsam.factorization.choose_eigensolver`; the direct one reuses the
    problem's :meth:`Problem.cholesky_analysis`).

    For d = 2 every block of L is a multiple of a rotation or of I, so L commutes with
    I_n (x) J (J the rotation by pi/2) and each eigenvalue is double, with eigenspace
    span{v, (I (x) J) v}: one eigenvector v gives both columns of Y. (Lanczos from one start
    vector would otherwise wait for rounding errors to reveal the second copy.)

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
    recorder = eigen.Recorder(deadline, 2 * _k(problem.d) + 6)
    try:
        if time.perf_counter() >= deadline:
            raise eigen.Stopped
        with factorization.deadline_scope(deadline):
            return SpectralStart(
                *_spectral(problem, eigensolver, memory_budget, tol, precision, recorder)
            )
    except (eigen.Stopped, factorization.DeadlineExceeded):
        pass
    k = _k(problem.d)
    vectors = recorder.ritz_vectors(problem.laplacian(), k) if recorder.has(k) else None
    R = tree_start(problem) if vectors is None else _rotations(problem, vectors)
    return SpectralStart(R, recorder.factor, stopped=True)


def _k(d: int) -> int:
    """Eigenvectors the spectral start computes (d = 2: one, see :func:`spectral_start`)."""
    return 1 if d == 2 else d


def _spectral(problem: Problem, eigensolver: str, memory_budget, tol, precision, recorder=None):
    """(R, factor) of :func:`spectral_start`; ``recorder`` (a
    :class:`shonan_gtsam.eigen.Recorder`) watches the shift-invert solves for the deadline."""
    path, analysis = factorization.choose_eigensolver(problem, eigensolver, memory_budget)
    k = _k(problem.d)
    L = problem.laplacian()
    if path == "iterative":
        vectors, factor = eigen.lowest_eigenpairs(L, k, iterative=True)[1], None
    else:
        _, vectors, _, factor = eigen.shift_invert_lowest(
            L,
            k,
            0,
            analysis,
            START_TOL if tol is None else tol,
            START_PRECISION if precision is None else precision,
            recorder,
        )
    return _rotations(problem, vectors), factor


def _rotations(problem: Problem, vectors: np.ndarray) -> np.ndarray:
    """Shonan Algorithm 1's rounding of the blocks of the lowest eigenvectors (dn x k)."""
    d, n = problem.d, problem.n
    if d == 2:
        v = vectors.reshape(n, 2)
        Y = np.stack([v, _quarter_turn(v)], axis=2)  # columns v_i, J v_i
    else:  # rows d i .. d i + d
        Y = vectors.reshape(n, d, d)
    return round_solution(np.swapaxes(Y, 1, 2))  # S_i = Y_i^T, shape (n, d, d)


def chordal_start(
    problem: Problem,
    *,
    eigensolver: str = "auto",
    memory_budget: float | None = None,
    deadline: float = math.inf,
) -> SpectralStart:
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
    G^-1 E_a = E_a). :func:`shonan_gtsam.eigen.block_krylov_lowest` grows that space one block
    solve at a time and takes the Rayleigh-Ritz vectors of L of the d smallest values (for
    d = 2 on the J-invariant space, :func:`spectral_start`), until their residual
    ||L x - theta x|| is below :data:`CHORDAL_TOL` mean(diag L) (or after
    :data:`CHORDAL_MAX_SOLVES` solves); they are rounded as the spectral start's
    (Shonan Algorithm 1). The residual is L's own, in double, so the factor may be in
    single precision (:data:`START_PRECISION`, where G's diagonal lies within
    :data:`shonan_gtsam.eigen.SINGLE_RANGE`): its solves only span the space. Where the
    single factor is not positive definite or its iteration does not converge, the double
    one replaces it.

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
            path, analysis = factorization.choose_eigensolver(problem, eigensolver, memory_budget)
            start = None if path == "iterative" else _chordal(problem, analysis, deadline)
    except factorization.DeadlineExceeded:
        return SpectralStart(tree_start(problem), None, stopped=True)
    if start is None:
        return spectral_start(
            problem, eigensolver=path, memory_budget=memory_budget, deadline=deadline
        )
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
    E = np.zeros((n * d, d))  # the anchor's unit vectors: G^-1 E = E
    E[anchor] = np.eye(d)
    tolerance = CHORDAL_TOL * (float(np.abs(L.diagonal()).mean()) or 1.0)
    for precision in (START_PRECISION, "double") if eigen.fits_single(G) else ("double",):
        factor = factorization.cholesky(G, analysis=analysis, precision=precision)
        if not factor.positive_definite:
            continue
        pairs = eigen.block_krylov_lowest(
            L,
            factor.solve,
            [E, factor.solve(B)],
            d,
            tol=tolerance,
            max_solves=CHORDAL_MAX_SOLVES,
            deadline=deadline,
            twin=_quarter_turn if d == 2 else None,
        )
        if pairs is not None and (pairs[2] or pairs.stopped or precision == "double"):
            R = round_solution(np.swapaxes(pairs[1].reshape(n, d, d), 1, 2))
            return SpectralStart(R, factor, stopped=pairs.stopped)
    return None


def _quarter_turn(v: np.ndarray) -> np.ndarray:
    """(I_n (x) J) v, J the rotation by pi/2: each consecutive pair (a, b) of the entries of
    v (shape (2n,) or (n, 2)) becomes (-b, a)."""
    pairs = v.reshape(-1, 2)
    return (pairs[:, ::-1] * [-1.0, 1.0]).reshape(v.shape)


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
    _, parent = csgraph.breadth_first_order(graph, root, directed=False, return_predecessors=True)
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
    while np.any(up != up[up]):  # pointer doubling: R_v = R_up(v) T_v, up(v) -> up(up(v))
        T = T[up] @ T
        up = up[up]
    return so.project_to_rotations(T)
