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

from dataclasses import dataclass
from functools import lru_cache

import gtsam
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla


@dataclass
class LMSettings:
    """Stopping rules and damping, with GTSAM's meaning and defaults unless noted."""

    max_iterations: int = 100
    relative_tol: float = 1e-10       # GTSAM: 1e-5; certification needs a tighter critical point
    absolute_tol: float = 0.0
    lambda_initial: float = 1e-5
    lambda_factor: float = 10.0
    lambda_max: float = 1e10
    linear_solver: str = "cholesky"   # or "pcg"
    pcg_tol: float = 1e-10
    newton_switch: float = 1e-3       # use ``curvature`` once a step gains less than this


class _DampedSolver:
    """Solves min ||A delta - b||^2 + lambda ||delta||^2 for a linearized graph.

    ``cholesky``: GTSAM's multifrontal Cholesky on the linear graph plus one damping factor
    sqrt(lambda) I per variable (as GTSAM's LM builds it), with a COLAMD ordering computed
    once. ``pcg``: scipy's conjugate gradients on the normal equations with a block-Jacobi
    preconditioner (A from ``sparseJacobian_``, columns in sorted-key order).
    """

    def __init__(self, keys, dims, settings: LMSettings):
        if settings.linear_solver not in ("cholesky", "pcg"):
            raise ValueError("linear_solver must be 'cholesky' or 'pcg', got "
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
        else:
            self.H, self.g = _normal_equations(self.linear, self.dims)

    def solve(self, lam: float) -> gtsam.VectorValues | None:
        if self.settings.linear_solver == "cholesky":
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
        damped = (self.H + lam * sp.identity(self.H.shape[0], format="csr")).tocsr()
        if self.blocks is not None:
            damped = (damped + sp.block_diag(self.blocks, format="csr")).tocsr()
        delta, info = spla.cg(damped, self.g, rtol=self.settings.pcg_tol,
                              M=_block_jacobi(damped, self.dims), maxiter=10 * len(self.g))
        return _vector_values(self.keys, self.dims, delta) if info == 0 else None


def _normal_equations(linear: gtsam.GaussianFactorGraph, dims):
    """(A^T A, A^T b) of a whitened linear graph, columns in sorted-key order."""
    rows, cols, entries = linear.sparseJacobian_()
    rows, cols = rows.astype(np.int64) - 1, cols.astype(np.int64) - 1
    total = int(dims.sum())
    is_b = cols == total
    A = sp.csr_matrix((entries[~is_b], (rows[~is_b], cols[~is_b])),
                      shape=(int(rows.max()) + 1, total))
    b = np.zeros(A.shape[0])
    b[rows[is_b]] = entries[is_b]
    return (A.T @ A).tocsr(), A.T @ b


def _block_jacobi(H: sp.csc_matrix, dims) -> spla.LinearOperator:
    """Inverse of the block diagonal of H (one block per variable), as an operator."""
    offsets = np.concatenate([[0], np.cumsum(dims)])
    size = int(dims.max())
    block_of = np.repeat(np.arange(len(dims)), dims)
    H = H.tocoo()
    keep = block_of[H.row] == block_of[H.col]
    blocks = np.broadcast_to(np.eye(size), (len(dims), size, size)).copy()
    blocks[:, :, :] *= (np.arange(size) >= dims[:, None])[:, :, None]  # identity padding only
    k = block_of[H.row[keep]]
    blocks[k, H.row[keep] - offsets[k], H.col[keep] - offsets[k]] = H.data[keep]
    inverse = np.linalg.inv(blocks)
    local = np.arange(int(offsets[-1])) - offsets[block_of]
    padded = np.zeros((len(dims), size))

    def apply(x):
        padded[block_of, local] = x
        return np.einsum("kab,kb->ka", inverse, padded)[block_of, local]

    return spla.LinearOperator(H.shape, dtype=float, matvec=apply)


def _vector_values(keys, dims, delta: np.ndarray) -> gtsam.VectorValues:
    out = gtsam.VectorValues()
    for key, piece in zip(keys, np.split(delta, np.cumsum(dims)[:-1])):
        out.insert(int(key), piece)
    return out


def levenberg_marquardt(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values,
                        settings: LMSettings | None = None, error=None, curvature=None):
    """Minimize ``graph.error`` from ``values``. Returns (values, iterations, error).

    ``error`` may replace ``graph.error`` by an equal but faster function of the values
    (the staircase evaluates its Shonan cost vectorized instead of through m callbacks).
    ``curvature(values)`` may return per-variable blocks (in sorted-key order) of the
    second-order term that Gauss-Newton omits; they are added to the damped system, which
    turns LM into a damped Newton method (see ``factors.second_order_blocks``). Far from a
    minimum that term is indefinite and slows LM down, so it is used only once a step has
    lowered the error by less than ``newton_switch`` (relative): Gauss-Newton's robust
    global progress, then Newton's quadratic local convergence.

    Each iteration linearizes once and raises lambda by ``lambda_factor`` until a step lowers
    the error (then lowers it by the same factor); it stops when the error decrease is below
    ``relative_tol * error`` or ``absolute_tol``, when lambda exceeds ``lambda_max``, or after
    ``max_iterations``.
    """
    settings = settings or LMSettings()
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
        lam /= settings.lambda_factor
        newton = curvature is not None and decrease <= settings.newton_switch * error
        if decrease <= settings.absolute_tol or decrease <= settings.relative_tol * error:
            break
    return values, iterations, error
