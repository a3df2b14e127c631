"""Certifiably optimal pose-graph optimization on SE(d): SE-Sync's problem with a proven bound.

**Problem** (Rosen, Carlone, Bandeira, Leonard, IJRR 2019, eq. 10). Measurements
(R~_ij, t~_ij) of edges (i, j), with ``BetweenFactor``'s convention R~_ij ~ R_i^T R_j,
t~_ij ~ R_i^T (t_j - t_i), and the objective

    F(R, t) = sum kappa_ij ||R_j - R_i R~_ij||_F^2 + tau_ij ||t_j - t_i - R_i t~_ij||^2,

kappa = d / (2 tr Sigma_rot), tau = d / tr Sigma_t (SE-Sync's isotropic reduction of each
edge's covariance: :meth:`PoseProblem.from_g2o`, :meth:`PoseProblem.from_graph`).

**Data matrix.** Per node i the rows [t_i^T; Y_i] with Y_i = S_i^T (d x p), S_i in St(d, p)
(S_i = R_i at p = d), so a point is Z ((d + 1) n x p) and F = tr(Z^T M Z) (+ c, zero for exact
rotations: c = sum kappa (||R~_ij||^2 - d)). M is the sum over edges of
tau w w^T (w = e_{t_j} - e_{t_i} - sum_r t~_r e_{Y_i, r}) and of the connection Laplacian on
the Y rows (:meth:`shonan_gtsam.Problem.laplacian`). The gauge t_a = 0 of the anchor a
(the world key of priors, else index 0 or the graph's centre: :attr:`PoseProblem.anchor`)
is fixed by replacing the anchor's t row and column by the identity's: a decoupled row that
every point holds at 0.

**Certificate** (docs/certification.md, "The pose-graph bound"). With
Lambda_i = sym((M Z)_{Y_i} Y_i^T) and K = M - BlockDiag_Y(Lambda), a positive Cholesky of
D K D - sigma I (D diagonal: powers of two s_a >= l_a on the t rows, 1 on the Y rows; l_a a
proven bound on ||t_a|| over every SDP point whose cost is at most an upper value) proves

    F* >= min(upper, sum kappa (d + ||R~||^2) + tau ||t~||^2 - sum_{a in Y} A_aa
              - (n - 1) |sigma| - u sum_{a in T} A_aa - sum |E| - rho_L - rho_T),

A the matrix factored, E its factor's residual, rho_L and rho_T the rounding of the stored
Laplacian and translation entries weighted by D. Every term is evaluated rigorously
(outward rounding, twice the working precision for the first difference).

**Solver.** A Riemannian staircase on the translation-explicit relaxation: damped Newton
(:func:`shonan_gtsam.lm.damped_minimize`) on (Q_i in SO(p), S_i = Q_i P, t_i in R^p) in a
basis of St(d, p)'s tangent space plus R^p, its system assembled and factored in C++
(:class:`_PoseLevelModel`), started from the spectral estimate of the rotation measurements
(:func:`start_rotations`) and the optimal translations (one factor of the translation
Laplacian per problem: :func:`optimal_translations`); at each level the certificate above,
SE-Sync's rounding (Shonan Algorithm 1, optimal translations), and at a saddle the escape
along the eigenvector of the scaled K of a negative eigenvalue into the new column of level
p + 1.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, replace
from functools import cached_property
from typing import ClassVar

import gtsam
import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import breadth_first_order, connected_components, dijkstra

from . import _core, certificate, eigen, factorization, initialization, io, rounding, so
from . import progress as _progress
from .certificate import Certificate, laplacian_rounding
from .eigen import UNIT_ROUNDOFF, eigenvalue_margin, gamma, proven_shift
from .graph import key_text, read_factors, rotation_kappa, unused_key
from .lm import LMSettings, damped_minimize
from .lm import deadline as lm_deadline
from .options import PoseOptions, check_level, with_keywords
from .posegraph import _pose_values
from .problem import Problem, _checked_weights, read_only
from .result import (
    LevelRecord,
    Report,
    Status,
    Timings,
    bound_text,
    classify,
    eigenvalue_text,
    freeze_arrays,
    levels_table,
    projection_text,
    relative_suboptimality,
    timings_text,
)
from .threads import limited

#: LM stops at a relative decrease of F below LM_RELATIVE_TOL; where that point's bound is not
#: within the tolerance, it goes on to REFINE_RELATIVE_TOL (the critical point that the
#: certificate and the escape need) and the level is certified again, as the rotation
#: staircase does (:class:`shonan_gtsam.staircase.StaircaseOptions`). 1e-5 certifies every
#: SE-Sync graph the first time with one Newton step fewer than 1e-6 on most; 1e-4 needs the
#: refinement on some (docs/performance.md, "Pose graphs").
LM_RELATIVE_TOL = 1e-5
REFINE_RELATIVE_TOL = 1e-13

#: Seconds per predicted multiply-add (``PoseLevelSolver.factor_flops``) of a level's damped
#: solve that LM assumes before it has timed one: the solve runs in C++ without a deadline,
#: so LM starts none it predicts to end past its deadline (:class:`_PoseLevelModel`). It
#: bounds the first level's narrow blocks (measured: docs/performance.md, "Numbers behind
#: ..."); every later prediction is the timed one (docs/api.md, ``solve_poses``).
SOLVE_SECONDS_PER_FLOP = 1e-10

#: The pose factors :meth:`PoseProblem.from_graph` reads (priors: edges from a world key).
_BETWEEN_POSE = (gtsam.BetweenFactorPose2, gtsam.BetweenFactorPose3)
_PRIOR_POSE = (gtsam.PriorFactorPose2, gtsam.PriorFactorPose3)
#: (rotation, translation) index ranges of a pose's tangent space in GTSAM's order:
#: Pose3 [omega, v], Pose2 [x, y, theta].
_TANGENT = {3: (slice(0, 3), slice(3, 6)), 2: (slice(2, 3), slice(0, 2))}


def _lowest_bit(x: np.ndarray) -> np.ndarray:
    """e with 2^e the lowest set bit of each float (x a multiple of 2^e; a large e for 0)."""
    fraction, exponent = np.frexp(x)
    mantissa = np.ldexp(np.abs(fraction), 53).astype(np.int64)  # exact: 53 bits
    lowest = mantissa & -mantissa
    bit = exponent.astype(np.int64) - 53 + (np.frexp(lowest.astype(float))[1] - 1)
    return np.where(x == 0, np.iinfo(np.int32).max, bit)


def _is_power_of_two(x: np.ndarray) -> np.ndarray:
    """Whether each positive float is a power of two (multiplying by it is exact)."""
    return np.frexp(x)[0] == 0.5


def _upper_sum(values: np.ndarray) -> float:
    """An upper bound on the exact sum of nonnegative floats: fl(sum) (1 + 2 gamma_N)."""
    values = np.asarray(values, dtype=float).ravel()
    total = float(values.sum())
    return float(np.nextafter(total * (1 + 2 * gamma(len(values) + 1)), np.inf))


@dataclass(frozen=True, eq=False)
class PoseProblem:
    """Measurements of an SE(d) pose graph, indexed 0..n-1 (read-only arrays).

    Attributes
    ----------
    edges : (m, 2) int64 indices (i, j); repeated measurements are separate edges.
    rotations : (m, d, d) R~_ij ~ R_i^T R_j (projected to SO(d) where they entered).
    translations : (m, d) t~_ij ~ R_i^T (t_j - t_i).
    kappa, tau : (m,) positive rotation and translation weights of F (module docstring).
    keys : (n,) int64, the user's key of each index.
    world : the world key of prior factors (R = I, t = 0 there), or None.
    projection : largest ||P(R~) - R~||_F of the projection to SO(d) (``Problem.projection``).
    """

    edges: np.ndarray
    rotations: np.ndarray
    translations: np.ndarray
    kappa: np.ndarray
    tau: np.ndarray
    keys: np.ndarray
    world: int | None = None
    projection: float = 0.0

    def __post_init__(self):
        for name in ("edges", "rotations", "translations", "kappa", "tau", "keys"):
            object.__setattr__(self, name, read_only(getattr(self, name)))

    @property
    def n(self) -> int:
        return len(self.keys)

    @property
    def m(self) -> int:
        return len(self.edges)

    @property
    def d(self) -> int:
        return self.rotations.shape[-1]

    @property
    def frame(self) -> int:
        """Index whose pose is the identity in the output: the world key's when there is
        one, else 0."""
        if self.world is None:
            return 0
        return int(np.flatnonzero(self.keys == self.world)[0])

    @cached_property
    def anchor(self) -> int:
        """Index whose translation is the gauge t = 0 of M and of the proof: the world key's
        when there is one; else, of index 0 and the centre c of the translation graph
        (edge lengths ||t~||; c minimizes max(dist(u, c), dist(v, c)) for the ends u, v of
        a double sweep), the one with the smaller sum over nodes of the squared powers of
        two above dist(anchor, a): the proof's rounding terms grow with those squares
        (docs/certification.md, "The pose-graph bound"). F* does not depend on it."""
        if self.world is not None:
            return self.frame
        graph = self._tree_graph(np.linalg.norm(self.translations, axis=1))[0]
        from_zero = dijkstra(graph, directed=False, indices=0)
        u = int(np.argmax(from_zero))
        from_u = dijkstra(graph, directed=False, indices=u)
        from_v = dijkstra(graph, directed=False, indices=int(np.argmax(from_u)))
        centre = int(np.argmin(np.maximum(from_u, from_v)))
        from_centre = dijkstra(graph, directed=False, indices=centre)
        score = [
            float(np.sum(np.ldexp(1.0, 2 * np.frexp(distance)[1])))
            for distance in (from_zero, from_centre)
        ]
        return 0 if score[0] <= score[1] else centre

    @cached_property
    def weight_scale(self) -> float:
        """m median(kappa + tau), the scale of the absolute tolerance
        (:func:`shonan_gtsam.certificate.tolerance`)."""
        return self.m * float(np.median(self.kappa + self.tau))

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_arrays(
        cls,
        edges,
        rotations,
        translations,
        kappa,
        tau,
        *,
        keys=None,
        project: bool = False,
        world: int | None = None,
    ) -> PoseProblem:
        """Build from the user's keys: ``edges`` (m, 2) of keys, ``rotations`` (m, d, d),
        ``translations`` (m, d), ``kappa`` and ``tau`` (m,).

        Edges, keys, rotations and kappa are checked (and rotations projected) as
        :meth:`shonan_gtsam.Problem.from_arrays` does; translations must be finite, tau
        in :data:`shonan_gtsam.problem.WEIGHT_RANGE`, and the graph connected (one gauge).
        ``world``: the key of the world frame (the anchor). Raises ``ValueError``.
        """
        rotation = Problem.from_arrays(edges, rotations, kappa, keys=keys, project=project)
        m, d = rotation.m, rotation.d
        translations = np.asarray(translations)
        if translations.dtype.kind not in "iuf" or translations.shape != (m, d):
            raise ValueError(
                f"translations must be real, of shape ({m}, {d}), got "
                f"{translations.shape} of dtype {translations.dtype}"
            )
        translations = translations.astype(float)
        bad = np.flatnonzero(~np.isfinite(translations).all(axis=1))
        if len(bad):
            raise ValueError(
                f"translation of edge {int(bad[0])} is not finite: {translations[bad[0]]}"
            )
        tau = _checked_weights(tau, rotation.edges)
        count, _ = connected_components(_adjacency(rotation.edges, rotation.n), directed=False)
        if count != 1:
            raise ValueError(
                f"the pose graph has {count} connected components; solve each "
                "on its own (one gauge per component)"
            )
        if world is not None and world not in set(rotation.keys.tolist()):
            raise ValueError(f"world key {world} is not a key of the problem")
        return cls(
            rotation.edges,
            rotation.rotations,
            translations,
            rotation.weights,
            tau,
            rotation.keys,
            world,
            rotation.projection,
        )

    @classmethod
    def from_g2o(cls, path) -> PoseProblem:
        """Every edge of a g2o / TORO file (repeated measurements kept, as SE-Sync reads
        them) with SE-Sync's weights: kappa = d / (2 tr(Omega_RR^-1)), tau =
        d / tr(Omega_tt^-1) of the rotation and translation blocks of each edge's
        information (:func:`shonan_gtsam.io.rotation_precision`,
        :attr:`shonan_gtsam.io.PoseGraphData.translation_precision`). Raises
        :class:`~shonan_gtsam.io.G2oFormatError` naming the line of a singular block."""
        data = io.read_pose_graph(path)
        d = data.d
        r = so.dim(d)
        kappa = d / (2 * r) * io.rotation_precision(data.rotation_information)
        sign, _ = np.linalg.slogdet(data.information[:, r:, r:])
        tau = data.translation_precision if np.all(sign > 0) else np.where(sign > 0, 1.0, np.nan)
        for name, weight in (("rotation", kappa), ("translation", tau)):
            bad = np.flatnonzero(~(weight > 0) | ~np.isfinite(weight))
            if len(bad):
                raise io.G2oFormatError(
                    data.path,
                    int(data.lines[bad[0]]),
                    f"the {name} block of the information is not positive definite",
                )
        keys = np.union1d(
            np.unique(data.edges),
            np.fromiter(data.vertices, dtype=np.int64, count=len(data.vertices)),
        )
        return cls.from_arrays(data.edges, data.rotations, data.translations, kappa, tau, keys=keys)

    @classmethod
    def from_graph(cls, graph: gtsam.NonlinearFactorGraph) -> PoseProblem:
        """The ``BetweenFactorPose2/3`` and ``PriorFactorPose2/3`` of a graph (any other
        factor raises). A prior on key k is the edge (w, k) from a world key w the graph does
        not use (:attr:`world`, the anchor: R_w = I, t_w = 0), as GTSAM's prior error is the
        between error of a key fixed at the identity.

        Each Gaussian noise model (covariance Sigma, GTSAM's tangent order) is reduced to
        SE-Sync's isotropic weights kappa = d / (2 tr Sigma_rot) and tau = d / tr Sigma_t,
        Sigma_rot and Sigma_t its rotation and translation blocks: the marginal
        covariances, as :func:`shonan_gtsam.graph.rotation_kappa` reads the rotation part
        (for an isotropic rotation sigma, kappa = 1 / (2 sigma^2) in 3D and 1 / sigma^2 in
        2D, SE-Sync's own reading). Raises ``ValueError`` naming the factor for a robust or
        constrained model, a singular information and a translation block without
        information (tau = 0).
        """
        keys = np.array(graph.keyVector(), dtype=np.uint64).astype(np.int64)
        world = unused_key(keys)
        factors = read_factors(
            graph,
            world,
            kinds=_BETWEEN_POSE + _PRIOR_POSE,
            hint="a pose graph holds BetweenFactorPose2/Pose3 and PriorFactorPose2/Pose3 only",
        )
        d = factors.d
        rotation, translation = _TANGENT[d]
        pairs, first, inverse = np.unique(factors.model, return_index=True, return_inverse=True)
        weights = np.array(
            [
                _pose_weights(factors.models[model], rotation, translation, d, factors.where(k))
                for model, k in zip(pairs, first)
            ]
        )
        kappa, tau = weights[inverse.reshape(-1)].T
        has_priors = bool(np.any(factors.keys[:, 0] == np.uint64(world)))
        return cls.from_arrays(
            factors.keys.astype(np.int64),
            factors.measured[:, :d, :d].copy(),
            factors.measured[:, :d, d].copy(),
            kappa,
            tau,
            world=world if has_priors else None,
        )

    # ------------------------------------------------------------------ the objective
    @cached_property
    def rotation_problem(self) -> Problem:
        """The rotation measurements with weights kappa (index keys): the start's problem,
        and the Laplacian of M's Y rows."""
        return Problem(self.edges, self.rotations, self.kappa, np.arange(self.n))

    def residuals(self, S: np.ndarray, t: np.ndarray):
        """(sqrt(kappa) (S_j - S_i R~) (m, p, d), sqrt(tau) (t_j - t_i - S_i t~) (m, p)) for
        S (n, p, d) (rotations at p = d) and t (n, p)."""
        i, j = self.edges.T
        rotation = S[j] - S[i] @ self.rotations
        translation = t[j] - t[i] - np.einsum("mab,mb->ma", S[i], self.translations)
        return (
            np.sqrt(self.kappa)[:, None, None] * rotation,
            np.sqrt(self.tau)[:, None] * translation,
        )

    def cost(self, S: np.ndarray, t: np.ndarray) -> float:
        """F(S, t) (module docstring), for rotations S (n, d, d) or a lifted S (n, p, d)
        with t (n, p)."""
        rotation, translation = self.residuals(S, t)
        return float(
            np.einsum("mab,mab->", rotation, rotation)
            + np.einsum("ma,ma->", translation, translation)
        )

    def point(self, S: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Z ((d + 1) n, p): rows [t_i - t_anchor; S_i^T] per node (the anchor's t row 0)."""
        n, p, d = S.shape
        Z = np.empty((n, d + 1, p))
        Z[:, 0] = t - t[self.anchor]
        Z[:, 1:] = np.swapaxes(S, 1, 2)
        return Z.reshape(n * (d + 1), p)

    @cached_property
    def _assembly(self):
        """(M, terms): the data matrix (CSC, read-only) and the translation entries that lie
        off the Y diagonal blocks, as (rows, cols, value, rounded) of each float term summed
        into them, ``rounded`` where the term is a product that rounds (their rounding:
        :meth:`entry_rounding`)."""
        n, m, d = self.n, self.m, self.d
        i, j = self.edges.T
        t_row = (d + 1) * np.arange(n)
        y_row = t_row[:, None] + 1 + np.arange(d)  # (n, d)
        tau = self.tau
        scaled = tau[:, None] * self.translations  # one rounding each
        ones = np.ones(d, dtype=np.int64)
        rows = np.concatenate(
            [
                t_row[i],
                t_row[j],
                t_row[i],
                t_row[j],
                np.outer(t_row[j], ones).ravel(),
                y_row[i].ravel(),
                np.outer(t_row[i], ones).ravel(),
                y_row[i].ravel(),
            ]
        )
        cols = np.concatenate(
            [
                t_row[i],
                t_row[j],
                t_row[j],
                t_row[i],
                y_row[i].ravel(),
                np.outer(t_row[j], ones).ravel(),
                y_row[i].ravel(),
                np.outer(t_row[i], ones).ravel(),
            ]
        )
        values = np.concatenate(
            [
                tau,
                tau,
                -tau,
                -tau,
                -scaled.ravel(),
                -scaled.ravel(),
                scaled.ravel(),
                scaled.ravel(),
            ]
        )
        anchor = t_row[self.anchor]
        keep = (rows != anchor) & (cols != anchor)
        rows, cols, values = rows[keep], cols[keep], values[keep]
        # Y diagonal blocks: tau t~ t~^T (absorbed by the certificate's Lambda', any value)
        block_rows = np.broadcast_to(y_row[i][:, :, None], (m, d, d)).ravel()
        block_cols = np.broadcast_to(y_row[i][:, None, :], (m, d, d)).ravel()
        block_values = (scaled[:, :, None] * self.translations[:, None, :]).ravel()
        L = self.rotation_problem.laplacian().tocoo()
        remap = y_row.ravel()  # Laplacian row -> M row
        M = sp.coo_matrix(
            (
                np.concatenate([values, block_values, L.data, [1.0]]),
                (
                    np.concatenate([rows, block_rows, remap[L.row], [anchor]]),
                    np.concatenate([cols, block_cols, remap[L.col], [anchor]]),
                ),
            ),
            shape=((d + 1) * n,) * 2,
        ).tocsc()
        M.sort_indices()
        for name in ("data", "indices", "indptr"):
            getattr(M, name).setflags(write=False)
        rounded = np.concatenate([np.zeros(4 * m, bool), np.ones(4 * d * m, bool)])
        rounded = (
            rounded[keep]
            & ~_is_power_of_two(np.concatenate([tau] * 4 + [np.repeat(tau, d)] * 4))[keep]
        )
        return M, (rows, cols, values, rounded)

    @cached_property
    def _trace_terms(self):
        """(x, y, z): sum x y z = sum_e kappa (d + ||R~||^2) + tau ||t~||^2, the constant of
        the bound (:func:`_pose_dual_bound`)."""
        d, m = self.d, self.m
        R, t = self.rotations.reshape(-1), self.translations.reshape(-1)
        return (
            np.concatenate([self.kappa, np.repeat(self.kappa, d * d), np.repeat(self.tau, d)]),
            np.concatenate([np.full(m, float(d)), R, t]),
            np.concatenate([np.ones(m), R, t]),
        )

    @cached_property
    def _laplacian_rounding(self) -> float:
        """:func:`shonan_gtsam.certificate.laplacian_rounding` of the Y rows' blocks."""
        return laplacian_rounding(self.rotation_problem)

    def data_matrix(self) -> sp.csc_matrix:
        """M ((d + 1) n square, module docstring): F(S, t) = tr(Z^T M Z) + c for
        Z = :meth:`point`."""
        return self._assembly[0]

    def entry_rounding(self, scale: np.ndarray) -> float:
        """rho_T >= sum_ab scale_a scale_b |M_ab - fl(M)_ab| over M's translation entries
        (t-t and t-Y, both triangles), scale >= 0 per row. Entry (a, b) is the float sum of
        its k_ab terms, each a float (+-tau) or a product tau t~ rounded once (exact where
        tau is a power of two). Where the k_ab floats are multiples of 2^e (the lowest set
        bit of the finest) with sum |term| <= 2^(e + 53), every partial sum is a multiple of
        2^e below 2^(e + 53), hence a float, and only the products
        round: error <= u sum |rounded products| (1 + u); elsewhere gamma_{k_ab + 1}
        sum |term| (Higham, Accuracy and Stability, eq. 3.5). The Y rows' off-diagonal
        blocks are the Laplacian's (:func:`shonan_gtsam.certificate.laplacian_rounding`)."""
        rows, cols, error = self._entry_errors
        return float(
            np.nextafter(
                _upper_sum(error * scale[rows] * scale[cols]) * (1 + 4 * UNIT_ROUNDOFF), np.inf
            )
        )

    @cached_property
    def _entry_errors(self):
        """(rows, cols, error): each translation entry of M and the bound on its rounding
        of :meth:`entry_rounding`."""
        rows, cols, values, rounded = self._assembly[1]
        code = rows * ((self.d + 1) * self.n) + cols
        order = np.argsort(code, kind="stable")
        code, values, rounded = code[order], values[order], rounded[order]
        start = np.flatnonzero(np.concatenate([[True], code[1:] != code[:-1]]))
        absolute = np.abs(values)
        count = np.diff(np.append(start, len(code)))
        total = np.add.reduceat(absolute, start)
        finest = np.minimum.reduceat(_lowest_bit(values), start)
        exact = (finest >= -1021) & (
            np.nextafter(total * (1 + 2 * gamma(count + 1)), np.inf)
            <= np.ldexp(1.0, np.minimum(finest + 53, 1023))
        )
        products = np.add.reduceat(np.where(rounded, absolute, 0.0), start)
        # (+ 2^-1074 per term: a product's absolute error where it underflows)
        error = np.where(
            exact, 2 * UNIT_ROUNDOFF * products, gamma(count + 1) * total
        ) + count * np.ldexp(1.0, -1074)
        size = (self.d + 1) * self.n
        return code[start] // size, code[start] % size, error

    @cached_property
    def analysis(self):
        """Symbolic analysis of the node graph with (d + 1) x (d + 1) blocks, shared by every
        certificate factorization of the problem (M's pattern lies within it), in the node
        ordering of the rotation problem's analysis (that of the spectral start's
        factorization): one ordering of the graph for the whole solve."""
        return factorization.analyse(
            factorization.graph_pattern(self.edges, self.n, self.d + 1),
            block=self.d + 1,
            like=self.rotation_problem.cholesky_analysis(),
        )

    def level_solver(self, p: int) -> _core.PoseLevelSolver:
        """The native level-p system (:class:`_PoseLevelModel`), built once per (problem, p):
        its pattern and symbolic analysis (blocks D + p) are kept while the staircase stays
        at p; it only climbs, so an older level's is released. It shares :attr:`analysis`
        where the blocks are the certificate's, (d + 1) x (d + 1) (d = p = 2), else that
        analysis' node ordering."""
        cached = self.__dict__.get("_level")
        if cached is None or cached.p != p:
            cached = _core.PoseLevelSolver(
                self.edges,
                self.rotations,
                self.translations,
                self.kappa,
                self.tau,
                self.n,
                p,
                analysis=self.analysis,
            )
            self.__dict__["_level"] = cached
        return cached

    @cached_property
    def translation_factor(self):
        """The Cholesky factor of L_tau = B^T diag(tau) B (B the (m, n) edge-node incidence,
        +1 at j, -1 at i) without the anchor's row and column, the other nodes in their order
        (positive definite: the graph is connected); :func:`optimal_translations` solves with
        it. L_tau is assembled in C++ (``_core.block_laplacian`` with 1 x 1 blocks) with the
        anchor numbered last, whose row and column are then dropped."""
        n, a = self.n, self.anchor
        order = np.arange(n)
        order[a + 1 :] -= 1
        order[a] = n - 1  # the others keep their order
        indptr, indices, data = _core.block_laplacian(
            order[self.edges], np.ones((self.m, 1, 1)), self.tau, n
        )
        keep = indices[: indptr[n - 1]] != n - 1  # the first n - 1 columns, without row n - 1
        counts = np.add.reduceat(keep, indptr[: n - 1])  # every column holds its diagonal
        L = sp.csc_matrix(
            (
                data[: indptr[n - 1]][keep],
                indices[: indptr[n - 1]][keep],
                np.concatenate([[0], np.cumsum(counts)]),
            ),
            shape=(n - 1, n - 1),
        )
        factor = factorization.cholesky(L)
        if not factor.positive_definite:
            raise FloatingPointError("the translation Laplacian is not positive definite")
        return factor

    def translation_radius(self, upper: float) -> np.ndarray:
        """(n,) l with ||z_{t_a}|| <= l_a for every point W = Z Z^T of the relaxation whose
        cost is <= ``upper`` and whose anchor translation is 0 (docs/certification.md, "The
        pose-graph bound"): along the anchor's shortest-path tree (edge lengths
        ||t~|| + sqrt(upper / tau)), l_a = sum ||t~_e|| + sqrt(upper sum 1 / tau_e) over
        the tree path to a, rounded up."""
        n = self.n
        norms = np.linalg.norm(self.translations, axis=1)
        graph, unique, best = self._tree_graph(norms + np.sqrt(upper / self.tau))
        _, parent = dijkstra(graph, directed=False, indices=self.anchor, return_predecessors=True)
        child = np.flatnonzero(parent >= 0)
        if len(child) != n - 1:
            raise ValueError("the pose graph is not connected")
        edge = best[
            np.searchsorted(
                unique, np.minimum(child, parent[child]) * n + np.maximum(child, parent[child])
            )
        ]
        a, b = np.zeros(n), np.zeros(n)
        a[child], b[child] = norms[edge], 1.0 / self.tau[edge]
        up = np.arange(n)
        up[child] = parent[child]
        for _ in range(max(1, int(np.ceil(np.log2(n))))):  # pointer jumping to the anchor
            a, b, up = a + a[up], b + b[up], up[up]  # a, b are 0 at the anchor
        radius = a + np.sqrt(upper * b)
        # every operation above rounds by at most u relative, at most n + 8 of them
        return np.nextafter(radius * (1 + 2 * gamma(n + 8)), np.inf)

    def _tree_graph(self, length: np.ndarray):
        """(graph, pairs, edges): the node graph (CSR) whose weight on each adjacent pair is
        the smallest ``length`` of its edges (floored at the smallest positive float:
        csgraph drops explicit zeros; any tree will do), the sorted pair codes
        min n + max and the edge chosen for each."""
        n = self.n
        i, j = self.edges.T
        length = np.maximum(length, np.finfo(float).tiny)
        pair = np.minimum(i, j) * n + np.maximum(i, j)
        order = np.lexsort((length, pair))
        unique, first = np.unique(pair[order], return_index=True)
        best = order[first]
        graph = sp.coo_matrix((length[best], (i[best], j[best])), shape=(n, n)).tocsr()
        return graph, unique, best


def _adjacency(edges: np.ndarray, n: int) -> sp.csr_matrix:
    return sp.coo_matrix((np.ones(len(edges)), tuple(np.asarray(edges).T)), shape=(n, n)).tocsr()


def _pose_weights(noise, rotation: slice, translation: slice, d: int, where: str):
    """(kappa, tau) = (d / (2 tr Sigma_rot), d / tr Sigma_t) of a Gaussian noise model
    (:meth:`PoseProblem.from_graph`)."""
    if not isinstance(noise, (gtsam.noiseModel.Robust, gtsam.noiseModel.Constrained)) and hasattr(
        noise, "covariance"
    ):
        if not np.isfinite(noise.covariance()).all():
            raise ValueError(
                f"{where}: the noise model's information is singular (its covariance is not finite)"
            )
    r = so.dim(d)
    kappa = d / (2 * r) * rotation_kappa(noise, rotation, "trace", where)
    variance = float(np.trace(np.atleast_2d(noise.covariance())[translation, translation]))
    if not (np.isfinite(variance) and variance > 0):
        raise ValueError(
            f"{where}: no translation information (translation covariance trace {variance})"
        )
    return kappa, d / variance


def as_pose_problem(problem) -> PoseProblem:
    """A :class:`PoseProblem` from a PoseProblem, a ``gtsam.NonlinearFactorGraph``, or the
    path of a g2o / TORO file or a dataset name (:func:`shonan_gtsam.datasets.resolve`)."""
    if isinstance(problem, PoseProblem):
        return problem
    if isinstance(problem, gtsam.NonlinearFactorGraph):
        return PoseProblem.from_graph(problem)
    if isinstance(problem, (str, os.PathLike)):
        from .datasets import resolve

        return PoseProblem.from_g2o(resolve(problem))
    raise TypeError(
        "solve_poses() takes a PoseProblem, a gtsam.NonlinearFactorGraph, a "
        f"g2o/TORO path or a dataset name; got {type(problem).__name__}"
    )


# ---------------------------------------------------------------------------- certificate
@dataclass
class PoseCertificate:
    """The proven bound at a point (S, t) of level p.

    ``certificate`` holds what :class:`shonan_gtsam.certificate.Certificate` does, for the
    scaled K~ = D K D (same inertia as K): trace tr(Lambda), lambda_min and the unit
    eigenvector ((n, d + 1) blocks [t_i, Y_i]) of K~ (when computed), the proven lower
    bound ``lambda_lower`` on lambda_min(K~), ``bound`` (proven F* >= bound), ``margin``
    (all that is subtracted for rounding), ``psd_within_slack`` (the first shift was
    positive definite). ``scale`` is D's diagonal ((n, d + 1) blocks); ``scale *
    eigenvector`` is a direction of negative curvature of K when lambda_min < 0.
    """

    certificate: Certificate
    scale: np.ndarray


def lambda_blocks(problem: PoseProblem, Z: np.ndarray) -> np.ndarray:
    """Lambda_i = sym((M Z)_{Y_i} Y_i^T) (n, d, d) at a point Z (:meth:`PoseProblem.point`)."""
    n, d = problem.n, problem.d
    G = (problem.data_matrix() @ Z).reshape(n, d + 1, -1)[:, 1:]
    Y = Z.reshape(n, d + 1, -1)[:, 1:]
    blocks = G @ np.swapaxes(Y, 1, 2)
    return 0.5 * (blocks + np.swapaxes(blocks, 1, 2))


def certify_poses(
    problem: PoseProblem,
    S: np.ndarray,
    t: np.ndarray,
    *,
    upper: float,
    slack: float,
    tolerance: float = 0.0,
    seed: int = 0,
    eigenpair: bool = True,
) -> PoseCertificate:
    """A proven lower bound on F* from the point (S (n, p, d), t (n, p)).

    ``upper`` is any number (the cost of the best rounded poses): the bound holds for the
    points of the relaxation whose cost is <= upper, and F* >= min(upper, that bound)
    (docs/certification.md, "The pose-graph bound"). ``slack``: the shift sigma =
    -slack / ((d + 1) n - 1) costs at most ``slack``, and the a-priori residual bound is
    used when below it or when the bound it gives is within ``tolerance`` of ``upper``
    (``_core.weighted_backward_bound``, cpp/pose_bound.hpp: Higham's entrywise bound
    with weights w_a >= |W'_ab| / w_b; else the residual a posteriori, cpp/margin.hpp).
    ``eigenpair``: compute the eigenpair even when the first shift is proven (it is
    computed whenever that shift fails).
    """
    start = time.perf_counter()
    n, d = problem.n, problem.d
    Z = problem.point(S, t)
    Lambda = lambda_blocks(problem, Z)
    padded = np.zeros((n, d + 1, d + 1))
    padded[:, 1:, 1:] = Lambda
    K = certificate.certificate_matrix(problem.data_matrix(), padded)
    radius = problem.translation_radius(max(float(upper), 0.0))
    bounded = bool(np.all(np.isfinite(radius)))  # else only F* >= 0 is proven
    scale: np.ndarray = np.ones((n, d + 1))  # (n, d + 1), then raveled
    scale[:, 0] = np.ldexp(1.0, np.maximum(np.frexp(np.where(bounded, radius, 0.0))[1], 0))
    # 2^e > radius (frexp: radius = f 2^e, f < 1), and >= 1
    scale = scale.ravel()
    K = K.tocsc()
    column = np.repeat(np.arange(K.shape[1]), np.diff(K.indptr))
    C = sp.csc_matrix(
        (K.data * scale[K.indices] * scale[column], K.indices, K.indptr), shape=K.shape
    )  # exact: powers of two
    is_y: np.ndarray = np.ones((n, d + 1), bool)  # (n, d + 1), then raveled
    is_y[:, 0] = False
    is_y = is_y.ravel()
    mean_y = float(np.abs(C.diagonal()[is_y]).mean()) or 1.0
    sigma = -max(slack / ((d + 1) * n - 1), 8 * UNIT_ROUNDOFF * mean_y)
    sigma, factor, shifted, first = proven_shift(C, sigma, problem.analysis)
    lam, v, residual, converged = np.nan, np.full(C.shape[0], np.nan), np.nan, False
    if eigenpair or not first:
        values, vectors, converged = eigen.shift_invert_eigs(C, factor, sigma, 1, seed=seed)
        if len(values):
            v = vectors[:, 0] / np.linalg.norm(vectors[:, 0])
            lam = float(values[0])
            residual = float(np.linalg.norm(C @ v - lam * v))
    # |W'_ab| <= w_a w_b: w = l / s on the t rows (0 at the anchor), 1 on the Y rows
    weight: np.ndarray = np.ones((n, d + 1))  # (n, d + 1), then raveled
    if bounded:
        weight[:, 0] = radius / scale.reshape(n, d + 1)[:, 0]
    weight[problem.anchor, 0] = 0.0
    residual_sum = _core.weighted_backward_bound(factor, weight.ravel())
    _, norm1 = factor.backward_bound()
    weight = weight.ravel()
    bound, margin = _pose_dual_bound(problem, shifted, sigma, scale, weight, is_y, residual_sum)
    if not (residual_sum <= slack or upper - bound <= tolerance):
        try:  # past the deadline (factorization.deadline_scope), the a-priori bound stands
            residual_sum, norm1 = factor.residual_bound(
                shifted, slack, deadline=factorization.current_deadline()
            )
            bound, margin = _pose_dual_bound(
                problem, shifted, sigma, scale, weight, is_y, residual_sum
            )
        except factorization.DeadlineExceeded:
            pass
    bound = max(0.0, min(float(upper), bound)) if bounded else 0.0
    lambda_lower = np.nextafter(sigma - eigenvalue_margin(shifted, factor, norm1), -np.inf)
    record = Certificate(
        trace=float(np.trace(Lambda, axis1=1, axis2=2).sum()),
        lambda_min=lam,
        eigenvector=v.reshape(n, d + 1),
        residual=residual,
        converged=converged,
        lambda_lower=float(lambda_lower),
        bound=bound,
        margin=margin,
        psd_within_slack=first,
        seconds=time.perf_counter() - start,
        estimated_bound=bound,
    )
    return PoseCertificate(record, scale.reshape(n, d + 1))


def _pose_dual_bound(
    problem: PoseProblem,
    shifted: sp.spmatrix,
    sigma: float,
    scale: np.ndarray,
    weight: np.ndarray,
    is_y: np.ndarray,
    residual_sum: float,
):
    """(B, margin): the bound of docs/certification.md, "The pose-graph bound", given the
    factored A = ``shifted`` (= fl(D K D - sigma I)), the scale D, the weights w
    (|W'_ab| <= w_a w_b), which rows are Y rows, and ``residual_sum`` >= sum w_a w_b |E_ab|
    of A's factor."""
    d = problem.d
    diagonal = shifted.diagonal()
    y_diagonal = diagonal[is_y]
    x, y, z = (
        np.concatenate([terms, extra])
        for terms, extra in zip(
            problem._trace_terms,
            (y_diagonal, np.full(len(y_diagonal), -1.0), np.ones(len(y_diagonal))),
        )
    )
    value, error = _core.accurate_sum_of_products(x, y, z)
    t_rows = np.flatnonzero(~is_y)
    t_rows = t_rows[t_rows != (d + 1) * problem.anchor]
    shift = float(np.nextafter(abs(sigma) * len(t_rows) * (1 + 2 * gamma(2)), np.inf))
    t_diagonal = UNIT_ROUNDOFF * _upper_sum(np.abs(diagonal[t_rows]) * weight[t_rows] ** 2)
    parts = np.array(
        [
            residual_sum,
            problem._laplacian_rounding,
            problem.entry_rounding(scale * weight),
            shift,
            t_diagonal,
        ]
    )
    allowance = _upper_sum(parts)
    bound = np.nextafter(np.nextafter(value - error, -np.inf) - allowance, -np.inf)
    return float(bound), float(np.nextafter(error + allowance, np.inf))


# ---------------------------------------------------------------------------- level solver
def stiefel_generator(p: int, d: int, a: int, b: int) -> int:
    """Index of E = e_a e_b^T - e_b e_a^T (b < d, a > b) among level p's St(d, p) tangent
    coordinates, ordered b = 0..d-1, a = b+1..p-1 (``cpp/pose_level.hpp``)."""
    return sum(p - 1 - c for c in range(b)) + a - b - 1


class _OutOfTime(Exception):
    """A damped solve or linearization that LM would end past its deadline
    (:class:`_PoseLevelModel`): LM stops before it, at the last accepted point."""


class _Pace:
    """Seconds per predicted multiply-add of the damped solves timed so far in one solve
    (:data:`SOLVE_SECONDS_PER_FLOP` until one is timed): a new level's first prediction."""

    def __init__(self):
        self.per_flop = SOLVE_SECONDS_PER_FLOP


#: A point of :class:`_PoseLevelModel`: (Q (n, p, p), t (n, p)).
_LevelPoint = tuple[np.ndarray, np.ndarray]


class _PoseLevelModel:
    """Level p of the translation-explicit relaxation as a model of
    :func:`shonan_gtsam.lm.damped_minimize` on x = (Q (n, p, p), t (n, p)), S_i = Q_i P,
    assembled and factored in C++ (:class:`shonan_gtsam._core.PoseLevelSolver`,
    ``cpp/pose_level.hpp``).

    Coordinates per node: x_i in R^D for Q_i cay(sum x_k E_k) (:func:`stiefel_generator`,
    D = d(d - 1)/2 + (p - d) d) and dt_i in R^p. The error is GTSAM's, 0.5 F; the residuals
    (:meth:`PoseProblem.residuals`) are linear in (S, t), so the Gauss-Newton matrix is
    J^T J with J their Jacobian (d S_i / d x_k = Q_i E_k P), and the Newton term of the
    retraction's second order, 0.5 <G_i, Q_i xi^2 P> with G_i the Euclidean gradient, gives
    per-node blocks B_kl = sym <Q_i^T G_i, E_k E_l P>. Steps solve (J^T J [+ B] + lambda I)
    delta = -J^T r by the shared supernodal Cholesky, one symbolic analysis per (problem, p)
    (blocks D + p per node).

    ``deadline``: the C++ linearization and solve take none, so each raises
    :class:`_OutOfTime` instead of starting when it would end past it, predicted by the
    longest one timed at this level (a solve before any: ``pace``'s seconds per flop times
    ``factor_flops``; a linearization that would leave no time for the solve after it counts
    that solve too). ``x`` is the last point linearized (LM's last accepted one) and
    ``linearizations`` their count.
    """

    has_curvature = True

    def __init__(
        self, problem: PoseProblem, p: int, deadline: float = math.inf, pace: _Pace | None = None
    ):
        self.problem, self.p = problem, p
        self.solver = problem.level_solver(p)
        self.deadline = deadline
        self.pace = _Pace() if pace is None else pace
        self.x: _LevelPoint | None = None
        self.linearizations = 0
        self._seconds_solve: float | None = None  # longest timed here
        self._seconds_linearize = 0.0  # longest timed here

    def _predicted_solve(self) -> float:
        if self._seconds_solve is not None:
            return self._seconds_solve
        return self.pace.per_flop * self.solver.factor_flops

    def error(self, x: _LevelPoint) -> float:
        return 0.5 * self.solver.cost(*x)

    def linearize(self, x: _LevelPoint, newton: bool) -> None:
        self.x = x
        began = time.perf_counter()
        if began + self._seconds_linearize + self._predicted_solve() > self.deadline:
            raise _OutOfTime
        self.solver.linearize(*x, newton)
        self._seconds_linearize = max(self._seconds_linearize, time.perf_counter() - began)
        self.linearizations += 1

    def solve(self, lam: float):
        began = time.perf_counter()
        if began + self._predicted_solve() > self.deadline:
            raise _OutOfTime
        delta = self.solver.solve(lam)
        self._seconds_solve = max(self._seconds_solve or 0.0, time.perf_counter() - began)
        self.pace.per_flop = self._seconds_solve / max(self.solver.factor_flops, 1.0)
        return delta

    def retract(self, x: _LevelPoint, delta: np.ndarray) -> _LevelPoint:
        return self.solver.retract(*x, delta)


def optimize_level(
    problem: PoseProblem,
    Q: np.ndarray,
    t: np.ndarray,
    settings: LMSettings,
    on_iteration=None,
    pace: _Pace | None = None,
):
    """Damped Newton at level p = Q.shape[-1] from (Q, t) (:class:`_PoseLevelModel`) until
    ``settings.deadline``: none is started past it, and no linearization or damped solve
    predicted to end past it (``pace``: the solve's seconds per flop so far).
    ``on_iteration(IterationRecord)`` after each accepted step (``cost`` F).
    Returns ((Q, t), iterations, stopped), ``stopped`` True when the deadline ended LM."""
    x = (np.ascontiguousarray(Q, dtype=float), np.ascontiguousarray(t, dtype=float))
    if time.perf_counter() >= settings.deadline:  # no level system to build for it
        return x, 0, True
    model = _PoseLevelModel(problem, Q.shape[-1], settings.deadline, pace)
    try:
        x, iterations, _ = damped_minimize(model, x, settings, on_iteration, p=Q.shape[-1])
    except _OutOfTime:
        return model.x, model.linearizations, True
    return x, iterations, time.perf_counter() >= settings.deadline


def optimal_translations(problem: PoseProblem, S: np.ndarray) -> np.ndarray:
    """argmin_t F(S, t) (n, p) for S (n, p, d), with t_anchor = 0: the normal equations
    L_tau t = B^T (tau S_i t~) (B the edge-node incidence, L_tau = B^T diag(tau) B) without
    the anchor's row, by the problem's one factor of that L_tau
    (:meth:`PoseProblem.translation_factor`)."""
    i, j = problem.edges.T
    flow = problem.tau[:, None] * np.einsum("mab,mb->ma", S[i], problem.translations)
    n, p = problem.n, flow.shape[1]
    rhs = np.stack(
        [np.bincount(j, flow[:, c], n) - np.bincount(i, flow[:, c], n) for c in range(p)], axis=1
    )  # B^T flow
    free = np.arange(n) != problem.anchor
    t = np.zeros_like(rhs)
    t[free] = np.asarray(problem.translation_factor.solve(np.ascontiguousarray(rhs[free])))
    return t


def tree_translations(problem: PoseProblem, R: np.ndarray) -> np.ndarray:
    """Translations (n, d) for rotations R (n, d, d) chained along a breadth-first spanning
    tree of the graph from index 0 (t_0 = 0; t_j - t_i = R_i t~_ij on each tree edge
    (i, j)): O(n log n + m), with no factorization. The start's and the rounding's
    translations when the deadline passes before the translation Laplacian is factored
    (:func:`optimal_translations` needs that factor); F is finite, far from optimal."""
    n, d = problem.n, problem.d
    i, j = problem.edges[:, 0], problem.edges[:, 1]
    graph = sp.coo_matrix((np.ones(problem.m), (i, j)), shape=(n, n)).tocsr()
    _, parent = breadth_first_order(graph, 0, directed=False, return_predecessors=True)
    offset = np.einsum("mab,mb->ma", R[i], problem.translations)  # t_j - t_i
    key = np.concatenate([i * n + j, j * n + i])  # (parent, child) codes
    value = np.concatenate([offset, -offset])  # t_child - t_parent
    order = np.argsort(key, kind="stable")
    child = np.flatnonzero(parent >= 0)
    found = order[np.searchsorted(key[order], parent[child] * n + child)]
    t = np.zeros((n, d))
    t[child] = value[found]
    up = np.arange(n)
    up[child] = parent[child]
    while np.any(up != up[up]):  # pointer doubling: t_v = (t_v - t_up(v)) + t_up(v)
        t, up = t + t[up], up[up]
    return t


def start_rotations(problem: PoseProblem, deadline: float = math.inf) -> np.ndarray:
    """The staircase's start (n, d, d): the rotation measurements' spectral estimate
    (:func:`shonan_gtsam.initialization.spectral_start`; SE-Sync starts from the chordal
    one), with the optimal translations the first level's LM then refines rotations and
    translations together (as many pose LM iterations on the SE-Sync graphs as from the
    rotation optimum). At ``deadline`` the spectral start's current estimate, rounded, or
    its spanning-tree chaining (:func:`shonan_gtsam.initialization.tree_start`)."""
    return initialization.spectral_start(problem.rotation_problem, deadline=deadline).rotations


def round_poses(problem: PoseProblem, S: np.ndarray, translations=None):
    """SE-Sync's rounding of a level's S (n, p, d): rotations by Shonan Algorithm 1
    (:func:`shonan_gtsam.rounding.round_solution`), then their optimal translations (or
    ``translations(problem, R)``, e.g. :func:`tree_translations`)."""
    R = rounding.round_solution(S)
    return R, (optimal_translations if translations is None else translations)(problem, R)


def escape(
    problem: PoseProblem,
    Q: np.ndarray,
    t: np.ndarray,
    pose_certificate,
    max_halvings: int = 40,
    deadline: float = math.inf,
):
    """The start of level p + 1 from a saddle (Q, t) of level p (Shonan Thm 5): the lift
    (diag(Q_i, 1), [t_i, 0]) moved along the direction whose new column is
    v = scale * eigenvector (negative curvature of K): in Q coordinates x_(p, b) = v_{Y_i, b},
    dt_i = v_{t_i} e_p, by the largest step 2^-k max|v_Y|^-1 that lowers F. Returns
    (Q+, t+) or None when no step lowers F, or when ``deadline`` (a ``time.perf_counter()``
    value) passes first (the line search checks it before each trial)."""
    n, p, _ = Q.shape
    d = problem.d
    v = pose_certificate.scale * pose_certificate.certificate.eigenvector
    if not np.all(np.isfinite(v)) or time.perf_counter() >= deadline:
        return None
    lifted = np.zeros((n, p + 1, p + 1))
    lifted[:, :p, :p] = Q
    lifted[:, p, p] = 1.0
    t_lifted = np.concatenate([t, np.zeros((n, 1))], axis=1)
    model = _PoseLevelModel(problem, p + 1)
    D = model.solver.tangent_dim
    direction = np.zeros((n, model.solver.width))
    new = [stiefel_generator(p + 1, d, p, b) for b in range(d)]  # generators (p, b), b < d
    direction[:, new] = v[:, 1:]
    direction[:, D + p] = v[:, 0]
    base = model.error((lifted, t_lifted))
    step = 1.0 / max(float(np.abs(v[:, 1:]).max()), 1e-300)
    for _ in range(max_halvings):
        if time.perf_counter() >= deadline:
            return None
        trial = model.retract((lifted, t_lifted), step * direction)
        if model.error(trial) < base:
            return trial
        step *= 0.5
    return None


# ---------------------------------------------------------------------------- solve
@dataclass(frozen=True)
class PoseTimings(Timings):
    """:class:`~shonan_gtsam.result.Timings` of :func:`solve_poses`: ``init`` the start
    (spectral rotations, optimal translations; ``timings["start"]``, its former key),
    ``setup`` the translation Laplacian's factor and the certificate's ordering,
    ``iterations``, ``eig`` and ``escape`` the levels' LM, certificates and escapes (their
    :class:`LevelRecord` seconds summed), ``total`` the whole call."""

    _aliases: ClassVar[dict[str, str]] = {"lm": "iterations", "start": "init"}

    setup: float = 0.0


@dataclass(frozen=True, repr=False)
class PoseResult(Report):
    """Poses, proven bound and timings of :func:`solve_poses`; immutable (derive a changed
    one with ``dataclasses.replace``, as :meth:`in_frame` does).

    Attributes
    ----------
    rotations, translations : (n, d, d) and (n, d) under ``keys``, in the frame of
        :attr:`PoseProblem.frame` (the world key of priors, else the first index: R = I,
        t = 0 there).
    keys : (n,) int64 keys.
    cost : F at the poses (module docstring).
    lower_bound : a proven lower bound on F* (docs/certification.md, "The pose-graph
        bound"); ``suboptimality = cost - lower_bound`` bounds F - F*.
    status : how the solve ended; ``certified`` is ``status.certified``.
    p : the last level of the staircase.
    tolerance : max(rtol F, atol m median(kappa + tau)).
    levels : one :class:`~shonan_gtsam.result.LevelRecord` per level.
    timings : :class:`PoseTimings` (also read as a mapping: ``timings["total"]``).
    world_key : the world key of priors (the frame), or None.
    projection : the largest Frobenius correction of a measurement projected to SO(d).
    """

    rotations: np.ndarray
    translations: np.ndarray
    keys: np.ndarray
    cost: float
    lower_bound: float
    status: Status
    p: int
    tolerance: float
    levels: tuple[LevelRecord, ...] = ()
    timings: PoseTimings = PoseTimings()
    world_key: int | None = None
    projection: float = 0.0

    def __post_init__(self):
        freeze_arrays(self)

    @property
    def certified(self) -> bool:
        """Whether the proven bound meets the tolerance (:attr:`Status.certified`)."""
        return self.status.certified

    @property
    def suboptimality(self) -> float:
        """Proven upper bound on cost - F*."""
        return max(0.0, self.cost - self.lower_bound)

    @property
    def relative_suboptimality(self) -> float:
        """suboptimality / |cost| (inf when the cost is 0 and the bound is not)."""
        return relative_suboptimality(self.suboptimality, self.cost)

    def values(self) -> gtsam.Values:
        """``gtsam.Values`` of Pose3 / Pose2 under the user's keys (the world key omitted)."""
        solved = (
            self.keys != self.world_key
            if self.world_key is not None
            else np.ones(len(self.keys), bool)
        )
        return _pose_values(self.keys[solved], self.rotations[solved], self.translations[solved])

    def in_frame(self, key) -> PoseResult:
        """The same solution in the frame of vertex ``key`` (an integer or a
        ``gtsam.Symbol``): poses (R_k^T R_i, R_k^T (t_i - t_k)), so R = I, t = 0 at ``key``;
        F, the bound and the status are unchanged (F is invariant under a common rigid
        motion; R_k is set to I exactly). Raises ``ValueError`` for a key that is not the
        result's, and for one other than the world key when the problem has priors (they
        fix the frame)."""
        key = int(key.key()) if isinstance(key, gtsam.Symbol) else int(key)
        where = np.flatnonzero(self.keys == key)
        if len(where) == 0:
            raise ValueError(f"anchor {key_text(key)} is not a key of the problem")
        if self.world_key is not None and key != self.world_key:
            raise ValueError(
                f"anchor {key_text(key)}: the problem's priors fix the frame "
                f"(the world key {key_text(self.world_key)})"
            )
        a = int(where[0])
        R, t = _in_frame(self.rotations, self.translations, a)
        R[a] = np.eye(R.shape[-1])  # R_k^T R_k, exactly
        return replace(self, rotations=R, translations=t, keys=self.keys.copy())

    def brief_report(self) -> str:
        """One line (``shonan solve --poses`` prints it): status, F, the proven lower bound
        and suboptimality, p and time, as :meth:`shonan_gtsam.Result.brief_report` for
        rotations."""
        return (
            f"{io.POSE_METHOD}: {self.status.value}; F = {self.cost:.9g}, lower bound "
            f"{self.lower_bound:.9g}, {bound_text(self.suboptimality, self.cost, 'F')}, "
            f"p = {self.p}, {self.timings.total:.3f} s{projection_text(self.projection)}"
        )

    def full_report(self) -> str:
        """:meth:`brief_report`, then one row per level (p, LM iterations, F(S, t),
        lambda_min or its proven lower bound, seconds of LM, of the certificate and of the
        escape) and the timings."""
        rows = levels_table(self.levels, "F(S,t)")
        timings = timings_text(self.timings)
        return "\n".join([self.brief_report(), "levels:", *rows, f"seconds: {timings}"])

    def __repr__(self) -> str:
        return (
            f"PoseResult(status={self.status.name}, cost={self.cost:.12g}, "
            f"suboptimality={self.suboptimality:.3g}, p={self.p}, n={len(self.keys)}, "
            f"d={self.rotations.shape[-1]}, levels={len(self.levels)})"
        )


def _pose_result(
    problem: PoseProblem,
    best: tuple,
    lower: float,
    status: Status,
    levels: list,
    tolerance: float,
    *,
    init: float,
    setup: float,
    total: float,
) -> PoseResult:
    """The :class:`PoseResult` of the staircase's ``best`` (F, R, t) rounded poses, in the
    problem's frame, its timings from the phases' seconds and the ``levels``'."""
    cost, R, t = best
    R, t = _in_frame(R, t, problem.frame)
    timings = PoseTimings(
        total=total,
        init=init,
        setup=setup,
        iterations=sum(level.seconds_lm for level in levels),
        eig=sum(level.seconds_eig for level in levels),
        escape=sum(level.seconds_escape for level in levels),
    )
    return PoseResult(
        R,
        t,
        problem.keys.copy(),
        cost,
        lower,
        status,
        levels[-1].p,
        tolerance,
        tuple(levels),
        timings,
        problem.world,
        problem.projection,
    )


def solve_poses(
    problem,
    options: PoseOptions | None = None,
    *,
    progress=None,
    on_iteration=None,
    on_phase=None,
    **keywords,
) -> PoseResult:
    """Certifiably optimal SE(d) pose-graph optimization (module docstring).

    Parameters
    ----------
    problem : :class:`PoseProblem`, ``gtsam.NonlinearFactorGraph`` of pose factors, or the
        path of a g2o / TORO file or a dataset name (:func:`as_pose_problem`).
    options : :class:`~shonan_gtsam.options.PoseOptions`, or None for its defaults.
    progress : ``progress(LevelRecord)`` after each level, as :func:`shonan_gtsam.solve`'s.
    on_iteration : ``on_iteration(IterationRecord)`` after each LM step (``cost`` is F).
    on_phase : ``on_phase(PhaseRecord)`` (:class:`shonan_gtsam.result.PhaseRecord`) as
        each phase begins and ends: "solve" (detail "poses"), "setup" (the translation
        Laplacian's factor and the ordering), "start", and per level "optimize",
        "rounding", "certificate" (detail "p = 3"), "escape" ("p = 3 -> 4"); and from a
        helper thread after every :data:`shonan_gtsam.progress.HEARTBEAT_S` seconds without
        a record while one lasts (:mod:`shonan_gtsam.progress`), as
        :func:`shonan_gtsam.solve`'s. No two of ``on_phase``, ``on_iteration`` and
        ``progress`` run at once.
    **keywords : fields of :class:`~shonan_gtsam.options.PoseOptions`, replacing those of
        ``options`` (the names of :func:`shonan_gtsam.solve`'s):

        rtol, atol : certified means F - lower_bound <= max(rtol F, atol m median(kappa +
            tau)).
        p_max : the highest level of the staircase (from p = d; default 10; below d a
            ValueError).
        time_limit : seconds for the whole call, reading the problem included. The setup's
            factorizations and the certificate's (its Lanczos eigenpair too) stop inside at
            the deadline (:func:`shonan_gtsam.factorization.deadline_scope`), the spectral
            start returns its current estimate, and LM starts no linearization or damped
            solve that it predicts to end past it (:class:`_PoseLevelModel`: those run in
            C++ without a deadline); a level whose LM the deadline stopped is rounded but not
            certified. The result is then TIME_LIMIT: the best rounded poses so far (the
            start's, where no level ran: the spanning-tree chaining of rotations and
            translations when even the spectral start and the translation factor had no
            time) and the best proven bound (0 where none was proven).
        max_iterations : LM iterations per level (default 100).
        seed : seed of the certificate's eigensolver (its eigenvector is the escape's
            direction; default 0).
        threads : threads of the C++ kernels (BLAS runs on one), or None.

    Returns
    -------
    PoseResult
        ``status`` CERTIFIED, NOT_TIGHT / PRECISION_LIMIT (the relaxation is solved but the
        bound is not within the tolerance), MAX_RANK, EIG_IMPRECISE (no escape step lowers
        F) or TIME_LIMIT.
    """
    options = with_keywords(options, PoseOptions, keywords, "solve_poses")
    with limited(options.threads):
        return _solve_poses(problem, options, progress, on_iteration, on_phase)


def _solve_poses(problem, options: PoseOptions, progress, on_iteration, on_phase) -> PoseResult:
    """:func:`solve_poses` with its options checked, under its thread limits."""
    start = time.perf_counter()
    deadline = lm_deadline(options.time_limit, start)
    reporter = _progress.Reporter(on_phase)
    with _progress.reporting(reporter), _progress.phase("solve", "poses") as outcome:
        problem = as_pose_problem(problem)
        check_level("p_max", options.p_max, problem.d)
        result = _staircase(
            problem,
            options.rtol,
            options.atol,
            options.p_max,
            options.max_iterations,
            options.seed,
            start,
            deadline,
            reporter.serialized(progress),
            reporter.serialized(on_iteration),
        )
        outcome.text = result.status.name
    return result


def _start_translations(problem: PoseProblem, R: np.ndarray, deadline: float):
    """(t, factored): the start's translations for rotations R, optimal (the anchor and the
    translation Laplacian's factor made and cached on ``problem`` first,
    :func:`optimal_translations`) until ``deadline``, else :func:`tree_translations`;
    ``factored`` whether the factor was made."""
    try:
        with factorization.deadline_scope(deadline):
            factorization.check_deadline()
            _ = problem.anchor  # computed and cached on first access
            factorization.check_deadline()
            return optimal_translations(problem, R), True
    except factorization.DeadlineExceeded:
        return tree_translations(problem, R), False


def _setup(problem: PoseProblem, deadline: float) -> None:
    """The ordering and symbolic analysis of the certificate's matrix (and of a 2D
    problem's first level), cached on ``problem``, until ``deadline``: past it, LM and
    the certificate do not start."""
    try:
        with factorization.deadline_scope(deadline):
            factorization.check_deadline()
            _ = problem.analysis  # computed and cached on first access
    except factorization.DeadlineExceeded:
        pass


def _certify_within(
    problem: PoseProblem, S: np.ndarray, t: np.ndarray, deadline: float, **options
) -> PoseCertificate | None:
    """:func:`certify_poses` of (S, t) within ``deadline``'s
    :func:`~shonan_gtsam.factorization.deadline_scope` (its factorizations and Lanczos stop
    there), or None when the deadline passes before its bound is proven. M is built first
    (once per problem; it cannot poll the deadline)."""
    try:
        with factorization.deadline_scope(deadline):
            factorization.check_deadline()
            problem.data_matrix()
            factorization.check_deadline()
            return certify_poses(problem, S, t, **options)
    except factorization.DeadlineExceeded:
        return None


def _staircase(
    problem: PoseProblem,
    rtol: float,
    atol: float,
    p_max: int,
    max_iterations: int,
    seed: int,
    start: float,
    deadline: float,
    progress,
    on_iteration,
) -> PoseResult:
    """:func:`solve_poses` on a :class:`PoseProblem`, its phases reported."""
    d = problem.d
    timings = {"setup": time.perf_counter() - start}
    mark = time.perf_counter()
    with _progress.phase("start", "spectral") as outcome:
        R0 = start_rotations(problem, deadline)
        t0, factored = _start_translations(problem, R0, deadline)
        start_cost = problem.cost(R0, t0)
        best = (start_cost, R0, t0)  # (cost, R, t) of the best rounded poses
        outcome.text = f"F = {start_cost:.10g}"
    timings["start"] = time.perf_counter() - mark
    mark = time.perf_counter()
    with _progress.phase("setup", "ordering"):
        _setup(problem, deadline)
    timings["setup"] += time.perf_counter() - mark
    translations = optimal_translations if factored else tree_translations
    Q, t = so.embed(R0, d), t0
    # the rounding (cost, R, t) of the current point Q, while LM has not moved it
    rounded: tuple[float, np.ndarray, np.ndarray] | None = best
    pace = _Pace()
    lower, levels, status, p = 0.0, [], None, d
    while status is None:
        level = f"p = {p}"
        iterations, seconds_lm, seconds_proof = 0, 0.0, 0.0
        proof, record = None, None
        for relative_tol in (LM_RELATIVE_TOL, REFINE_RELATIVE_TOL):
            mark = time.perf_counter()
            settings = LMSettings(
                max_iterations=max_iterations,
                deadline=deadline,
                relative_tol=relative_tol,
                absolute_tol=1e-15 * problem.weight_scale,
            )
            with _progress.phase("optimize", level) as outcome:
                (Q, t), more, stopped = optimize_level(problem, Q, t, settings, on_iteration, pace)
                outcome.text = f"{more} iterations"
            iterations += more
            seconds_lm += time.perf_counter() - mark
            mark = time.perf_counter()
            S = Q[:, :, :d]
            if more or rounded is None:  # (no linearization: Q and its rounding unchanged)
                with _progress.phase("rounding", level):
                    R, tr = round_poses(problem, S, translations)
                    rounded = (problem.cost(R, tr), R, tr)
            if rounded[0] < best[0]:
                best = rounded
            tol = certificate.tolerance(problem, best[0], rtol, atol)
            stopped = stopped or time.perf_counter() >= deadline
            if stopped:  # no certificate: it could not end by the deadline
                seconds_proof += time.perf_counter() - mark
                break
            t = optimal_translations(problem, S)
            with _progress.phase("certificate", level) as outcome:
                proof = _certify_within(
                    problem,
                    S,
                    t,
                    deadline,
                    upper=best[0],
                    slack=0.25 * tol,
                    tolerance=tol,
                    seed=seed,
                    eigenpair=False,
                )
                if proof is not None:
                    record = proof.certificate
                    lower = max(lower, record.bound)
                    outcome.text = f"bound {max(0.0, best[0] - lower):.3g}, " + eigenvalue_text(
                        record.lambda_min, record.lambda_lower, space=" "
                    )
                else:
                    outcome.text = "stopped at the deadline"
            seconds_proof += time.perf_counter() - mark
            stopped = proof is None or time.perf_counter() >= deadline
            if best[0] - lower <= tol or stopped:
                break
        levels.append(
            LevelRecord(
                p,
                iterations,
                start_cost if t is t0 else problem.cost(S, t),
                math.nan if record is None else record.lambda_min,
                math.nan if record is None else record.lambda_lower,
                math.nan if record is None else record.residual,
                seconds_lm,
                seconds_proof,
            )
        )
        status = classify(
            record, best[0], tol, lower=lower, levels_left=p < p_max, out_of_time=stopped
        )
        if status is None:
            mark = time.perf_counter()
            with _progress.phase("escape", f"p = {p} -> {p + 1}"):
                lifted = escape(problem, Q, t, proof, deadline=deadline)
            levels[-1].seconds_escape = time.perf_counter() - mark
            if lifted is not None:
                (Q, t), rounded = lifted, None
                p += 1
            else:
                status = classify(
                    record,
                    best[0],
                    tol,
                    lower=lower,
                    levels_left=True,
                    can_escape=False,
                    out_of_time=time.perf_counter() >= deadline,
                )
        if progress is not None:
            progress(levels[-1])
    return _pose_result(
        problem,
        best,
        lower,
        status,
        levels,
        certificate.tolerance(problem, best[0], rtol, atol),
        init=timings["start"],
        setup=timings["setup"],
        total=time.perf_counter() - start,
    )


def _in_frame(R: np.ndarray, t: np.ndarray, a: int):
    """Poses (R_a^T R_i, R_a^T (t_i - t_a)): the same F, index a at the identity."""
    Ra = R[a]
    return Ra.T @ R, (t - t[a]) @ Ra
