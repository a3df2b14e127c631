"""Levenberg-Marquardt over any ``gtsam.NonlinearFactorGraph``, with GTSAM's linearization.

The loop itself (:func:`damped_minimize`: damping, stopping rules, Newton switch) is shared
with the native level solver (:mod:`shonan_gtsam.native`), so both backends of the
staircase take the same steps.

Why not ``gtsam.LevenbergMarquardtOptimizer``? It works with our factors, but inside it every
``CustomFactor`` callback receives a *copy* of the optimizer's whole ``Values`` (pybind11
copies a ``const Values&`` argument that has no Python wrapper), so one linearization costs
O(n m) (docs/performance.md, "Our LM driver"). Here the iterate is a Python-owned
``Values``, so callbacks see it without a copy, and each step is GTSAM's: ``graph.linearize``,
``Values.retract`` (SOn's Cayley retraction) and ``graph.error``. The damped normal equations
(A^T A + lambda I) delta = A^T b (GTSAM's default damping) are solved by GTSAM's multifrontal
Cholesky or by conjugate gradients with a block-Jacobi preconditioner; lambda and the
stopping rules follow GTSAM's LM.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from functools import cache

import gtsam
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from . import factorization
from .options import check_time_limit
from .result import IterationRecord


@dataclass
class LMSettings:
    """Stopping rules and damping, with GTSAM's meaning and defaults unless noted."""

    max_iterations: int = 100
    relative_tol: float = 1e-10  # GTSAM: 1e-5; certification needs a tighter critical point
    absolute_tol: float = 0.0
    lambda_initial: float = 1e-5
    lambda_factor: float = 10.0
    lambda_max: float = 1e10
    linear_solver: str = "cholesky"  # or "pcg", "woodbury"
    pcg_tol: float = 1e-10
    newton_switch: float = 1e-3  # use ``curvature`` once a step gains less than this
    memory_budget: float | None = None  # bytes a factorization may take (ours; None: the
    # default of factorization.memory_budget)
    deadline: float = math.inf  # ``time.perf_counter()`` at which the loop stops (ours)


def deadline(time_limit: float | None, start: float | None = None) -> float:
    """The :attr:`LMSettings.deadline` of a run given ``time_limit`` seconds from ``start``
    (a ``time.perf_counter()`` value, default now): start + time_limit. ``time_limit`` is
    None or ``math.inf`` (no limit) or >= 0 (0: stop at the first check); ValueError
    otherwise (:func:`shonan_gtsam.options.check_time_limit`, the one message)."""
    check_time_limit(time_limit)
    if time_limit is None:
        return math.inf
    return (time.perf_counter() if start is None else start) + time_limit


class _DampedSolver:
    """Solves (A^T A + B + lambda I) delta = A^T b for a linearized graph (B: curvature).

    ``cholesky``: GTSAM's multifrontal Cholesky on the linear graph plus one damping factor
    per variable (``JacobianFactor`` sqrt(lambda) I as GTSAM's LM builds it, or
    ``HessianFactor`` B_i + lambda I with curvature), with a COLAMD ordering computed once.
    ``pcg``: scipy's conjugate gradients with x -> A^T (A x) + (B + lambda I) x as an operator,
    never forming A^T A (a Karcher prior makes it dense), preconditioned by the inverse of its
    block diagonal (block Jacobi). A comes from ``sparseJacobian_`` in sorted-key order.
    ``woodbury``: for graphs with a few dense rows (a Karcher prior touches every variable),
    split A into its sparse rows A_s (touching at most two variables) and dense rows A_d and
    solve with H = A_s^T A_s + B + lambda I by the sparse Cholesky of factorization.py and the
    Sherman-Morrison-Woodbury identity
    (H + A_d^T A_d)^-1 g = H^-1 g - H^-1 A_d^T (I + A_d H^-1 A_d^T)^-1 A_d H^-1 g,
    so the factorization stays as sparse as without the prior.
    These solve a GTSAM-linearized graph of any factors and variable dimensions; the native
    backend's PCG, block-Jacobi and Woodbury (``cpp/level_solver.hpp``) solve the level
    system its C++ assembles (Jacobians of its own, SO(p) blocks fixed at compile time),
    which such a graph does not have. Block-Jacobi here inverts the damped Gram blocks
    (PCG needs them positive definite); :func:`shonan_gtsam.eigen.block_jacobi` inverts
    blocks shifted below their spectra, for LOBPCG on an indefinite matrix.
    Both factorizations raise ``MemoryError`` where their predicted peak exceeds
    ``settings.memory_budget`` (:meth:`_analyse_within_budget`): Cholesky's from the
    symbolic analysis of the first linearization's pattern (:func:`_hessian_pattern`; an
    estimate: GTSAM orders by COLAMD, its fronts differ), Woodbury's from the analysis that
    factors H.
    """

    def __init__(self, keys, dims, settings: LMSettings):
        if settings.linear_solver not in ("cholesky", "pcg", "woodbury"):
            raise ValueError(
                "linear_solver must be 'cholesky', 'pcg' or 'woodbury', got "
                f"{settings.linear_solver!r}"
            )
        self.keys, self.dims, self.settings = keys, dims, settings
        self.ordering: gtsam.Ordering | None = None  # chosen by the first Cholesky linearize

    @staticmethod
    @cache
    def _damping_parts(dim: int):
        return np.eye(dim), np.zeros(dim), gtsam.noiseModel.Unit.Create(dim)

    def linearize(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, blocks=None):
        self.linear = graph.linearize(values)
        self.blocks = blocks
        if self.settings.linear_solver == "cholesky":
            if self.ordering is None:
                pattern = _hessian_pattern(self.linear, self.keys, self.dims)
                self._analyse_within_budget(
                    pattern,
                    0,
                    "GTSAM's multifrontal Cholesky (predicted by our analysis of its pattern)",
                )
                self.ordering = gtsam.Ordering.ColamdGaussianFactorGraph(self.linear)
            return
        self.A, b = _jacobian(self.linear, self.dims)
        self.g = self.A.T @ b
        if self.settings.linear_solver == "pcg":
            self.gram = _gram_blocks(self.A, self.dims)
            if blocks is not None:
                self.gram[:, : blocks.shape[1], : blocks.shape[2]] += blocks

    def solve(self, lam: float) -> gtsam.VectorValues | None:
        if self.settings.linear_solver == "cholesky":
            return self._solve_cholesky(lam)
        if self.settings.linear_solver == "woodbury":
            return self._solve_woodbury(lam)
        return self._solve_pcg(lam)

    def _solve_cholesky(self, lam: float):
        damped = self.linear.clone()
        if self.blocks is None:
            for key, dim in zip(self.keys, self.dims):
                identity, zero, unit = self._damping_parts(int(dim))
                damped.add(gtsam.JacobianFactor(int(key), np.sqrt(lam) * identity, zero, unit))
        else:  # curvature plus damping; indefinite blocks are fine if the sum is not
            for key, dim, block in zip(self.keys, self.dims, self.blocks):
                identity, zero, _ = self._damping_parts(int(dim))
                damped.add(gtsam.HessianFactor(int(key), block + lam * identity, zero, 0.0))
        assert self.ordering is not None, "linearize runs before solve"
        try:
            return damped.optimize(self.ordering)
        except RuntimeError:  # indeterminant system: let LM raise lambda
            return None

    def _analyse_within_budget(self, H, dense: float, what: str):
        """The symbolic analysis of H (blocks of the variables' one dimension, if one);
        ``MemoryError`` when its factorization plus ``dense`` bytes exceed the budget."""
        dims = np.asarray(self.dims)
        block = int(dims[0]) if np.ptp(dims) == 0 else 0  # one block size: order its graph
        analysis = factorization.analyse(H, block=block)
        error = factorization.memory_error(
            analysis.factorization_bytes + dense,
            self.settings.memory_budget,
            what,
            "use linear_solver='pcg' or a larger memory_budget",
        )
        if error is not None:
            raise error
        return analysis

    def _solve_pcg(self, lam: float):
        layout = _BlockLayout(self.dims)
        size = self.gram.shape[1]
        diagonal = self.gram + lam * np.eye(size)
        eigenvalues = np.linalg.eigvalsh(diagonal)
        if eigenvalues[:, 0].min() <= 0:  # B + lambda I too indefinite: raise lambda
            return None
        inverse = np.linalg.inv(diagonal)
        A, blocks = self.A, self.blocks

        def apply(x):
            y = A.T @ (A @ x) + lam * x
            if blocks is not None:
                y += layout.unpad(np.einsum("kab,kb->ka", blocks, layout.pad(x)))
            return y

        operator = spla.LinearOperator((len(self.g),) * 2, dtype=float, matvec=apply)
        preconditioner = spla.LinearOperator(
            operator.shape,
            dtype=float,
            matvec=lambda x: layout.unpad(np.einsum("kab,kb->ka", inverse, layout.pad(x))),
        )
        delta, info = spla.cg(
            operator, self.g, rtol=self.settings.pcg_tol, M=preconditioner, maxiter=10 * len(self.g)
        )
        return _vector_values(self.keys, self.dims, delta) if info == 0 else None

    def _solve_woodbury(self, lam: float):
        layout = _BlockLayout(self.dims)
        A = self.A.tocsr()
        per_variable = sp.csr_matrix(
            (np.ones(A.nnz), layout.block[A.indices], A.indptr.copy()),
            shape=(A.shape[0], len(self.dims)),
        )
        per_variable.sum_duplicates()  # in place: hence the copy above
        dense = np.diff(per_variable.indptr) > 2  # rows touching > 2 variables
        A_s, A_d = A[~dense], A[dense].toarray()
        H = A_s.T @ A_s + lam * sp.identity(A.shape[1])
        if self.blocks is not None:
            H = H + _block_diagonal(self.blocks, self.dims)
        analysis = self._analyse_within_budget(
            H, 6 * 8 * H.shape[0] * (1 + len(A_d)), "the sparse Cholesky of Woodbury's sparse part"
        )
        factor = factorization.cholesky(H, analysis=analysis)
        if not factor.positive_definite:
            return None
        solved = factor.solve(np.column_stack([self.g, A_d.T]))
        Hg, HU = solved[:, 0], solved[:, 1:]
        capacitance = np.eye(A_d.shape[0]) + A_d @ HU
        delta = Hg - HU @ np.linalg.solve(capacitance, A_d @ Hg)
        return _vector_values(self.keys, self.dims, delta)


class _BlockLayout:
    """Maps a vector of concatenated variable blocks to (variables, max dim) and back."""

    def __init__(self, dims):
        offsets = np.concatenate([[0], np.cumsum(dims)])
        self.block = np.repeat(np.arange(len(dims)), dims)
        self.local = np.arange(int(offsets[-1])) - offsets[self.block]
        self.shape = (len(dims), int(dims.max()))

    def pad(self, x):
        out = np.zeros(self.shape)
        out[self.block, self.local] = x
        return out

    def unpad(self, X):
        return X[self.block, self.local]


def _jacobian(linear: gtsam.GaussianFactorGraph, dims):
    """(A, b) of a whitened linear graph as scipy CSC, columns in sorted-key order."""
    rows, cols, entries = linear.sparseJacobian_()
    rows, cols = rows.astype(np.int64) - 1, cols.astype(np.int64) - 1
    total = int(dims.sum())
    is_b = cols == total
    A = sp.csc_matrix(
        (entries[~is_b], (rows[~is_b], cols[~is_b])), shape=(int(rows.max()) + 1, total)
    )
    b = np.zeros(A.shape[0])
    b[rows[is_b]] = entries[is_b]
    return A, b


def _hessian_pattern(linear: gtsam.GaussianFactorGraph, keys, dims) -> sp.csc_matrix:
    """The pattern of a linear graph's damped system A^T A + B + lambda I (variables in
    ``keys`` order): E (F^T F + I) E^T, F the factors' incidence of the variables (so F^T F
    links every two variables of one factor) and E the map of each scalar to its variable."""
    position = {key: k for k, key in enumerate(keys)}
    factors = [linear.at(f) for f in range(linear.size())]
    touched = [[position[key] for key in factor.keys()] for factor in factors if factor is not None]
    F = sp.csr_matrix(
        (
            np.ones(sum(map(len, touched))),
            (np.repeat(np.arange(len(touched)), list(map(len, touched))), np.concatenate(touched)),
        ),
        shape=(len(touched), len(keys)),
    )
    E = sp.csr_matrix(
        (
            np.ones(int(np.sum(dims))),
            (np.arange(int(np.sum(dims))), np.repeat(np.arange(len(keys)), dims)),
        )
    )
    return (E @ (F.T @ F + sp.identity(len(keys))) @ E.T).tocsc()


def _gram_blocks(A: sp.csc_matrix, dims) -> np.ndarray:
    """Diagonal blocks of A^T A, (variables, max dim, max dim), identity-padded.

    Each row of A is split into its per-variable pieces x_u; block b is sum x_u^T x_u over
    the pieces of b, accumulated one local column at a time (memory O(nnz))."""
    layout = _BlockLayout(dims)
    A = A.tocoo()
    block, local = layout.block[A.col], layout.local[A.col]
    pieces, piece_of = np.unique(A.row * len(dims) + block, return_inverse=True)
    X = np.zeros((len(pieces), layout.shape[1]))
    X[piece_of, local] = A.data
    owner = pieces % len(dims)
    gram = np.zeros((len(dims), layout.shape[1], layout.shape[1]))
    for k in range(layout.shape[1]):
        np.add.at(gram[:, k, :], owner, X[:, k : k + 1] * X)
    padding = np.arange(layout.shape[1]) >= dims[:, None]
    gram[:, np.arange(layout.shape[1]), np.arange(layout.shape[1])] += padding
    return gram


def _block_diagonal(blocks: np.ndarray, dims) -> sp.csr_matrix:
    """Sparse block-diagonal matrix of the (identity-padded) per-variable blocks."""
    offsets = np.concatenate([[0], np.cumsum(dims)[:-1]])
    k, a, b = np.nonzero(
        (np.arange(blocks.shape[1]) < dims[:, None])[:, :, None]
        & (np.arange(blocks.shape[2]) < dims[:, None])[:, None, :]
    )
    size = int(dims.sum())
    return sp.csr_matrix((blocks[k, a, b], (offsets[k] + a, offsets[k] + b)), shape=(size, size))


def _vector_values(keys, dims, delta: np.ndarray) -> gtsam.VectorValues:
    out = gtsam.VectorValues()
    for key, piece in zip(keys, np.split(delta, np.cumsum(dims)[:-1])):
        out.insert(int(key), piece)
    return out


class _GraphModel:
    """A ``gtsam.NonlinearFactorGraph`` as a model of :func:`damped_minimize`."""

    def __init__(self, graph, values, settings, error, curvature, before_linearize):
        keys = sorted(values.keys())
        zero = values.zeroVectors()
        dims = np.array([zero.dim(k) for k in keys])
        self.graph, self.curvature, self.before_linearize = graph, curvature, before_linearize
        self.error = graph.error if error is None else error
        self.solver = _DampedSolver(keys, dims, settings)
        self.has_curvature = curvature is not None

    def linearize(self, values: gtsam.Values, newton: bool) -> None:
        if self.before_linearize is not None:
            self.before_linearize(values)
        self.solver.linearize(self.graph, values, self.curvature(values) if newton else None)

    def solve(self, lam: float):
        return self.solver.solve(lam)

    @staticmethod
    def retract(values: gtsam.Values, delta: gtsam.VectorValues) -> gtsam.Values:
        return values.retract(delta)


def damped_minimize(model, x, settings: LMSettings, on_iteration=None, p: int = 0):
    """The Levenberg-Marquardt loop of both level backends. Returns (x, iterations, error).

    ``model`` has ``error(x)`` (GTSAM's error), ``linearize(x, newton)``, ``solve(lam)`` (the
    damped step at the last linearization, or None when that system cannot be solved),
    ``retract(x, step)`` and ``has_curvature`` (whether ``linearize`` can add the exact
    second-order term, see :func:`levenberg_marquardt`). ``on_iteration`` is called with an
    :class:`~shonan_gtsam.result.IterationRecord` (level ``p``) after each accepted step.

    A damped system that is not positive definite (Newton's, away from a minimum, misses a
    shift of unknown size) raises lambda by ``lambda_factor`` squared, a rejected step by
    ``lambda_factor``; an accepted one lowers it by ``lambda_factor``.

    ``settings.deadline`` is checked before each linearization and before each damped solve:
    past it the loop returns the last accepted point (x itself when the deadline has already
    passed), so it overruns by at most one linearization or one solve. A caller tells a
    stop at the deadline by ``time.perf_counter() >= settings.deadline`` after the call.
    """
    start = time.perf_counter()
    error = model.error(x)
    lam = settings.lambda_initial
    iterations = 0
    newton = False
    while iterations < settings.max_iterations and time.perf_counter() < settings.deadline:
        model.linearize(x, newton)
        iterations += 1
        accepted = False
        while lam <= settings.lambda_max and time.perf_counter() < settings.deadline:
            delta = model.solve(lam)
            if delta is None:  # not positive definite: a shift of unknown size is missing
                lam *= settings.lambda_factor**2
                continue
            trial = model.retract(x, delta)
            trial_error = model.error(trial)
            if trial_error < error:
                accepted = True
                break
            lam *= settings.lambda_factor
        if not accepted:
            break
        decrease = error - trial_error
        x, error = trial, trial_error
        if on_iteration is not None:
            on_iteration(
                IterationRecord(
                    p, iterations, 2.0 * error, 2.0 * decrease, lam, time.perf_counter() - start
                )
            )
        lam /= settings.lambda_factor
        newton = model.has_curvature and decrease <= settings.newton_switch * error
        if decrease <= settings.absolute_tol or decrease <= settings.relative_tol * error:
            break
    return x, iterations, error


def levenberg_marquardt(
    graph: gtsam.NonlinearFactorGraph,
    values: gtsam.Values,
    settings: LMSettings | None = None,
    error=None,
    curvature=None,
    before_linearize=None,
    on_iteration=None,
    p: int = 0,
):
    """Minimize ``graph.error`` from ``values``. Returns (values, iterations, error).

    ``error`` may replace ``graph.error`` by an equal but faster function of the values
    (the staircase evaluates its Shonan cost vectorized instead of through m callbacks).
    ``curvature(values)`` may return per-variable blocks (in sorted-key order) of the
    second-order term that Gauss-Newton omits; they are added to the damped system, which
    turns LM into a damped Newton method (see ``factors.second_order_blocks``). Far from a
    minimum that term is indefinite and slows LM down, so it is used only once a step has
    lowered the error by less than ``newton_switch`` (relative): Gauss-Newton's robust
    global progress, then Newton's quadratic local convergence. ``before_linearize(values)``
    is called before each linearization (the staircase publishes a ``factors.SharedPoint``).
    ``on_iteration`` and ``p``: see :func:`damped_minimize`.

    Each iteration linearizes once and raises lambda by ``lambda_factor`` until a step lowers
    the error (then lowers it by the same factor); it stops when the error decrease is below
    ``relative_tol * error`` or ``absolute_tol``, when lambda exceeds ``lambda_max``, after
    ``max_iterations``, or at ``deadline``.
    """
    settings = settings or LMSettings()
    model = _GraphModel(graph, values, settings, error, curvature, before_linearize)
    return damped_minimize(model, values, settings, on_iteration, p)
