"""Levenberg-Marquardt over any ``gtsam.NonlinearFactorGraph``, with GTSAM's linearization.

Why not ``gtsam.LevenbergMarquardtOptimizer``? It works with our factors, but inside it every
``CustomFactor`` callback receives a *copy* of the optimizer's whole ``Values`` (pybind11
copies a ``const Values&`` argument that has no Python wrapper), so one linearization costs
O(n m): 2.2 s instead of 0.03 s on sphere2500 (n = 2500, m = 4949) on the same machine. Here the
iterate is a Python-owned ``Values``, so callbacks see it without a copy, and each step is
GTSAM's: ``graph.linearize``, ``Values.retract`` (SOn's Cayley retraction) and
``graph.error``. The damped normal equations (A^T A + lambda I) delta = A^T b (GTSAM's default
damping) are solved by GTSAM's multifrontal Cholesky or by conjugate gradients with a
block-Jacobi preconditioner; lambda and the stopping rules follow GTSAM's LM.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from functools import lru_cache

import gtsam
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from . import _core


@dataclass
class LMSettings:
    """Stopping rules and damping, with GTSAM's meaning and defaults unless noted."""

    max_iterations: int = 100
    relative_tol: float = 1e-10       # GTSAM: 1e-5; certification needs a tighter critical point
    absolute_tol: float = 0.0
    lambda_initial: float = 1e-5
    lambda_factor: float = 10.0
    lambda_max: float = 1e10
    linear_solver: str = "cholesky"   # or "pcg", "woodbury"
    pcg_tol: float = 1e-10
    newton_switch: float = 1e-3       # use ``curvature`` once a step gains less than this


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
    solve with H = A_s^T A_s + B + lambda I by a sparse LDL^T (AMD) and the
    Sherman-Morrison-Woodbury identity
    (H + A_d^T A_d)^-1 g = H^-1 g - H^-1 A_d^T (I + A_d H^-1 A_d^T)^-1 A_d H^-1 g,
    so the factorization stays as sparse as without the prior.
    """

    def __init__(self, keys, dims, settings: LMSettings):
        if settings.linear_solver not in ("cholesky", "pcg", "woodbury"):
            raise ValueError("linear_solver must be 'cholesky', 'pcg' or 'woodbury', got "
                             f"{settings.linear_solver!r}")
        self.keys, self.dims, self.settings = keys, dims, settings
        self.ordering = None

    @staticmethod
    @lru_cache(maxsize=None)
    def _damping_parts(dim: int):
        return np.eye(dim), np.zeros(dim), gtsam.noiseModel.Unit.Create(dim)

    def linearize(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, blocks=None):
        self.linear = graph.linearize(values)
        self.blocks = blocks
        if self.settings.linear_solver == "cholesky":
            if self.ordering is None:
                self.ordering = gtsam.Ordering.ColamdGaussianFactorGraph(self.linear)
            return
        self.A, b = _jacobian(self.linear, self.dims)
        self.g = self.A.T @ b
        if self.settings.linear_solver == "pcg":
            self.gram = _gram_blocks(self.A, self.dims)
            if blocks is not None:
                self.gram[:, :blocks.shape[1], :blocks.shape[2]] += blocks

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
        else:   # curvature plus damping; indefinite blocks are fine if the sum is not
            for key, dim, block in zip(self.keys, self.dims, self.blocks):
                identity, zero, _ = self._damping_parts(int(dim))
                damped.add(gtsam.HessianFactor(int(key), block + lam * identity, zero, 0.0))
        try:
            return damped.optimize(self.ordering)
        except RuntimeError:   # indeterminant system: let LM raise lambda
            return None

    def _solve_pcg(self, lam: float):
        layout = _BlockLayout(self.dims)
        size = self.gram.shape[1]
        diagonal = self.gram + lam * np.eye(size)
        eigenvalues = np.linalg.eigvalsh(diagonal)
        if eigenvalues[:, 0].min() <= 0:   # B + lambda I too indefinite: raise lambda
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
            operator.shape, dtype=float,
            matvec=lambda x: layout.unpad(np.einsum("kab,kb->ka", inverse, layout.pad(x))))
        delta, info = spla.cg(operator, self.g, rtol=self.settings.pcg_tol, M=preconditioner,
                              maxiter=10 * len(self.g))
        return _vector_values(self.keys, self.dims, delta) if info == 0 else None


    def _solve_woodbury(self, lam: float):
        layout = _BlockLayout(self.dims)
        A = self.A.tocsr()
        per_variable = sp.csr_matrix((np.ones(A.nnz), layout.block[A.indices], A.indptr.copy()),
                                     shape=(A.shape[0], len(self.dims)))
        per_variable.sum_duplicates()                      # in place: hence the copy above
        dense = np.diff(per_variable.indptr) > 2          # rows touching > 2 variables
        A_s, A_d = A[~dense], A[dense].toarray()
        H = A_s.T @ A_s + lam * sp.identity(A.shape[1])
        if self.blocks is not None:
            H = H + _block_diagonal(self.blocks, self.dims)
        factor = _core.SparseLDLT(H.tocsc())
        if not factor.ok or factor.negative_pivots > 0:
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
    A = sp.csc_matrix((entries[~is_b], (rows[~is_b], cols[~is_b])),
                      shape=(int(rows.max()) + 1, total))
    b = np.zeros(A.shape[0])
    b[rows[is_b]] = entries[is_b]
    return A, b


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
        np.add.at(gram[:, k, :], owner, X[:, k:k + 1] * X)
    padding = np.arange(layout.shape[1]) >= dims[:, None]
    gram[:, np.arange(layout.shape[1]), np.arange(layout.shape[1])] += padding
    return gram


def _block_diagonal(blocks: np.ndarray, dims) -> sp.csr_matrix:
    """Sparse block-diagonal matrix of the (identity-padded) per-variable blocks."""
    offsets = np.concatenate([[0], np.cumsum(dims)[:-1]])
    k, a, b = np.nonzero((np.arange(blocks.shape[1]) < dims[:, None])[:, :, None]
                         & (np.arange(blocks.shape[2]) < dims[:, None])[:, None, :])
    size = int(dims.sum())
    return sp.csr_matrix((blocks[k, a, b], (offsets[k] + a, offsets[k] + b)), shape=(size, size))


def _vector_values(keys, dims, delta: np.ndarray) -> gtsam.VectorValues:
    out = gtsam.VectorValues()
    for key, piece in zip(keys, np.split(delta, np.cumsum(dims)[:-1])):
        out.insert(int(key), piece)
    return out


def levenberg_marquardt(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values,
                        settings: LMSettings | None = None, error=None, curvature=None,
                        before_linearize=None, on_iteration=None):
    """Minimize ``graph.error`` from ``values``. Returns (values, iterations, error).

    ``error`` may replace ``graph.error`` by an equal but faster function of the values
    (the staircase evaluates its Shonan cost vectorized instead of through m callbacks).
    ``curvature(values)`` may return per-variable blocks (in sorted-key order) of the
    second-order term that Gauss-Newton omits; they are added to the damped system, which
    turns LM into a damped Newton method (see ``factors.second_order_blocks``). Far from a
    minimum that term is indefinite and slows LM down, so it is used only once a step has
    lowered the error by less than ``newton_switch`` (relative): Gauss-Newton's robust
    global progress, then Newton's quadratic local convergence. ``before_linearize(values)``
    is called before each linearization (the staircase publishes a ``factors.SharedPoint``);
    ``on_iteration(iteration, error, decrease, lam, seconds)`` after each accepted step
    (seconds since the start; lam of the accepted step).

    Each iteration linearizes once and raises lambda by ``lambda_factor`` until a step lowers
    the error (then lowers it by the same factor); it stops when the error decrease is below
    ``relative_tol * error`` or ``absolute_tol``, when lambda exceeds ``lambda_max``, or after
    ``max_iterations``.
    """
    settings = settings or LMSettings()
    start = time.perf_counter()
    keys = sorted(values.keys())
    zero = values.zeroVectors()
    dims = np.array([zero.dim(k) for k in keys])
    evaluate = graph.error if error is None else error
    solver = _DampedSolver(keys, dims, settings)
    error = evaluate(values)
    lam = settings.lambda_initial
    iterations = 0
    newton = False
    while iterations < settings.max_iterations:
        if before_linearize is not None:
            before_linearize(values)
        solver.linearize(graph, values, curvature(values) if newton else None)
        iterations += 1
        accepted = False
        while lam <= settings.lambda_max:
            delta = solver.solve(lam)
            if delta is not None:
                trial = values.retract(delta)
                trial_error = evaluate(trial)
                if trial_error < error:
                    accepted = True
                    break
            lam *= settings.lambda_factor
        if not accepted:
            break
        decrease = error - trial_error
        values, error = trial, trial_error
        if on_iteration is not None:
            on_iteration(iterations, error, decrease, lam, time.perf_counter() - start)
        lam /= settings.lambda_factor
        newton = curvature is not None and decrease <= settings.newton_switch * error
        if decrease <= settings.absolute_tol or decrease <= settings.relative_tol * error:
            break
    return values, iterations, error
