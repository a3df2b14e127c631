"""GTSAM factors of the lifted problem on SO(p): the Shonan factor and the Karcher-mean prior.

Both are ``gtsam.CustomFactor`` subclasses whose callbacks call the compiled kernels, so
they work with GTSAM's own optimizers, noise models and any other factors in the graph.
"""

from __future__ import annotations

import gc
from contextlib import contextmanager
from functools import cache, lru_cache

import gtsam
import numpy as np

from . import _core, so
from .graph import son_from_values
from .problem import Problem


@lru_cache(maxsize=4096)
def _isotropic(dim: int, precision: float):
    """Noise models are immutable: factors with the same weight share one."""
    return gtsam.noiseModel.Isotropic.Precision(dim, precision)


@cache
def _level_buffers(p: int, d: int):
    """The error and Jacobian buffers shared by the factors of a level, with numpy views.

    Sharing is safe: callbacks run one at a time under the GIL, and GTSAM copies the
    returned error and the assigned Jacobians before the next callback starts.
    """
    D = so.dim(p)
    e, Hi, Hj = (np.zeros(shape, order="F") for shape in [(p * d, 1), (p * d, D), (p * d, D)])
    return _core.NumpyLevelBuffers(p, d, e, Hi, Hj), e, Hi, Hj


class SharedPoint:
    """The rotations at one ``gtsam.Values``, shared with the factors of a graph.

    A driver that knows the point it is about to linearize at (our LM does) publishes the
    stacked matrices once; a :class:`ShonanFactor` built with this point and its edge's
    indices then reads Q_i, Q_j from the stack (one array argument to the kernel) instead of
    two ``Values.atSOn(..).matrix()`` look-ups per callback. The factor checks that the
    ``Values`` it is called with is the very object published (identity, not equality), and
    otherwise looks the rotations up as usual.
    """

    def __init__(self):
        self.values: gtsam.Values | None = None
        self.QT: np.ndarray | None = None

    def publish(self, values: gtsam.Values, Q: np.ndarray) -> None:
        """Q (n, p, p) in the graph's index order, the matrices of ``values``."""
        self.values = values
        self.QT = np.ascontiguousarray(np.swapaxes(Q, 1, 2))  # block k: Q_k column-major


class ShonanFactor(gtsam.CustomFactor):
    """kappa ||Q_j P - Q_i P R_ij||_F^2 on two ``gtsam.SOn`` keys at level p >= d.

    The unwhitened error is ``vec(Q_j P - Q_i P R_ij)`` (Shonan eq. 44, P = [I_d; 0]) and the
    Jacobians are eq. 47-48 with respect to GTSAM's right perturbation Q exp([xi]) in its
    ``SOn.Hat`` basis; the isotropic noise model has precision kappa, so GTSAM's error is
    half our cost. Equal to ``gtsam.ShonanFactor3`` for d = 3, and valid for any d <= p.
    ``point`` and ``indices`` (i, j) opt into a :class:`SharedPoint` (see there).
    """

    def __init__(
        self,
        key_i: int,
        key_j: int,
        R_ij: np.ndarray,
        p: int,
        kappa: float = 1.0,
        *,
        point: SharedPoint | None = None,
        indices: tuple[int, int] | None = None,
    ):
        R_ij = np.array(R_ij, dtype=float)
        d = R_ij.shape[0]
        if not d <= p:
            raise ValueError(f"ShonanFactor needs d <= p, got d = {d}, p = {p}")
        if (point is None) != (indices is None):
            raise ValueError("point and indices go together")
        key_i, key_j = int(key_i), int(key_j)
        buffers, e, Hi, Hj = _level_buffers(p, d)
        kernel = _core.ShonanEdgeKernel(R_ij, buffers)
        error, linearize, linearize_at = kernel.error, kernel.linearize, kernel.linearize_at
        i, j = indices if indices is not None else (0, 0)
        shared = point if point is not None else SharedPoint()

        def evaluate(_, values, H):
            if H is not None and values is shared.values:
                assert shared.QT is not None  # published with shared.values
                linearize_at(shared.QT, i, j)
            else:
                Qi = values.atSOn(key_i).matrix()
                Qj = values.atSOn(key_j).matrix()
                if H is None:
                    error(Qi, Qj)
                    return e
                linearize(Qi, Qj)
            H[0] = Hi
            H[1] = Hj
            return e

        super().__init__(_isotropic(p * d, float(kappa)), [key_i, key_j], evaluate)
        self.measured, self.p, self.kappa = R_ij, p, kappa


class KarcherMeanPrior(gtsam.CustomFactor):
    """Gauge prior keeping the Karcher mean of the rotations at its value at ``anchors``.

    Error ``e(Q) = sum_i c(A_i^T Q_i)`` with c the Cayley chart of ``gtsam.SOn`` at I and
    A_i the anchor (initial) rotations, with precision beta. At Q = A its Jacobian is the
    identity for every key, which is GTSAM's ``KarcherMeanFactor`` (the "SK" variant, Shonan
    App. B.2 and C.1); here it is a consistent nonlinear factor with exact Jacobians
    (dc/dxi_k = 4 vee((A+I)^-1 A G_k (A+I)^-1)). It touches every key, so its Hessian block is
    dense: use it with an iterative linear solver (PCG) on large graphs.
    """

    def __init__(self, keys, anchors: np.ndarray, beta: float = 1.0):
        keys = [int(k) for k in keys]
        anchors_T = np.ascontiguousarray(np.swapaxes(np.asarray(anchors, dtype=float), 1, 2))
        p = anchors_T.shape[-1]
        if len(keys) != len(anchors_T):
            raise ValueError("one anchor rotation per key is needed")
        local = _core.cayley_local

        def evaluate(_, values, H):
            Q = son_from_values(values, keys)
            total = np.zeros(so.dim(p))
            for index, (At, Qi) in enumerate(zip(anchors_T, Q)):
                c, J = local(At @ Qi, H is not None)
                total += c
                if H is not None:
                    H[index] = J
            return total

        super().__init__(gtsam.noiseModel.Isotropic.Precision(so.dim(p), beta), keys, evaluate)
        self.p, self.beta = p, beta


def build_graph(
    problem: Problem, p: int, point: SharedPoint | None = None
) -> gtsam.NonlinearFactorGraph:
    """One :class:`ShonanFactor` per measurement at level p, on the problem's keys.

    The returned graph is an ordinary ``gtsam.NonlinearFactorGraph``: add priors, a
    :class:`KarcherMeanPrior` or your own factors, and optimize it with any GTSAM optimizer
    over ``gtsam.SOn`` values (see :func:`shonan_gtsam.staircase.optimize_at`). With ``point``
    the factors read the rotations a driver publishes there (problem index order).
    """
    with without_gc():
        return _build(problem, p, point)


@contextmanager
def without_gc():
    """Pause Python's cyclic garbage collector while creating many objects that live on
    (thousands of factors with their closures): collections would rescan the whole heap
    repeatedly and find nothing to free."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


def _build(problem: Problem, p: int, point: SharedPoint | None) -> gtsam.NonlinearFactorGraph:
    graph = gtsam.NonlinearFactorGraph()
    # Python lists iterate several times faster than numpy rows.
    keys = problem.keys[problem.edges].tolist()
    indices = problem.edges.tolist() if point is not None else [None] * problem.m
    for (key_i, key_j), R, kappa, ij in zip(
        keys, list(problem.rotations), problem.weights.tolist(), indices
    ):
        graph.add(
            ShonanFactor(
                key_i, key_j, R, p, kappa, point=point, indices=None if ij is None else tuple(ij)
            )
        )
    return graph


def second_order_blocks(problem: Problem, Q: np.ndarray) -> np.ndarray:
    """Per-node blocks B_i (n, D, D) with JᵀJ + BlockDiag(B) the exact Hessian of GTSAM's
    error (0.5 f) of the Shonan factors at Q, in the coordinates of ``SOn.retract``.

    GTSAM linearizes to Gauss-Newton (JᵀJ); the missing term sum_r e_r grad^2 e_r comes only
    from the second-order part of the retraction, Q (I + X + X^2/2 + O(X^3)) for both the
    exponential and the Cayley map, and is block diagonal: with E_ij = S_j - S_i R_ij and
    W_i = sum_{edges (k, i)} kappa Q_i^T E_ki - sum_{edges (i, j)} kappa Q_i^T E_ij R_ij^T
    (p x d), node i contributes 0.5 tr([W_i, 0]^T X_i^2), so
    B_i[k, l] = 0.5 tr([W_i, 0]^T (G_k G_l + G_l G_k)). Adding it makes LM a Newton method
    (quadratic instead of linear convergence on large-residual problems).
    """
    n, p, _ = Q.shape
    d = problem.d
    i, j = problem.edges.T
    kappa = problem.weights[:, None, None]
    E = Q[j, :, :d] - Q[i, :, :d] @ problem.rotations  # (m, p, d)
    W = np.zeros((n, p, d))
    np.add.at(W, j, kappa * np.swapaxes(Q[j], 1, 2) @ E)
    np.add.at(W, i, -kappa * np.swapaxes(Q[i], 1, 2) @ E @ np.swapaxes(problem.rotations, 1, 2))
    products = _generator_products(p)[:, :, :, :d]  # (D, D, p, d)
    B = 0.5 * np.einsum("iac,klac->ikl", W, products)
    return B + np.swapaxes(B, 1, 2)


@cache
def _generator_products(p: int) -> np.ndarray:
    """G_k G_l for all pairs of so(p) generators, shape (D, D, p, p)."""
    G = so.basis(p)
    return np.einsum("kab,lbc->klac", G, G)
