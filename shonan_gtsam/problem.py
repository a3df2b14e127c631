"""The rotation averaging problem: measurements (i, j, R_ij, kappa_ij) on n rotations of SO(d).

Convention (Shonan eq. 1, GTSAM's ``BetweenFactor``): ``R_ij ~ R_i^T R_j``, and the cost every
solver reports is ``f(R) = sum_ij kappa_ij ||R_j - R_i R_ij||_F^2`` (twice GTSAM's factor error).
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass, replace
from functools import cached_property

import gtsam
import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from . import io, so

#: Tolerance on R^T R = I and det R = 1 for measured rotations.
ROTATION_TOLERANCE = 1e-6


@dataclass(frozen=True, eq=False)
class Problem:
    """Measurements of a rotation averaging problem, indexed 0..n-1.

    Attributes
    ----------
    edges : (m, 2) int array of 0-based indices (i, j).
    rotations : (m, d, d) measured R_ij ~ R_i^T R_j.
    weights : (m,) positive kappa_ij.
    keys : (n,) the user's key for each index (gtsam keys, g2o ids, ...).
    world : the key that stands for the world frame (R = I) of prior factors, or None
        (:meth:`from_graph`); :func:`shonan_gtsam.solve` anchors the gauge there.
    """

    edges: np.ndarray
    rotations: np.ndarray
    weights: np.ndarray
    keys: np.ndarray
    world: int | None = None

    @property
    def n(self) -> int:
        return len(self.keys)

    @property
    def m(self) -> int:
        return len(self.edges)

    @property
    def d(self) -> int:
        return self.rotations.shape[-1]

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_arrays(cls, edges, rotations, weights=None, *, keys=None) -> "Problem":
        """Build from the user's keys: ``edges`` (m, 2) of keys, ``rotations`` (m, d, d).

        ``keys`` lists every key (isolated ones included) and fixes the index order; by
        default it is the sorted set of keys in ``edges``. Raises ``ValueError`` on NaN/inf,
        non-rotations, non-positive weights, self-loops, unknown keys or an empty problem.
        """
        edges = np.asarray(edges)
        rotations = np.asarray(rotations, dtype=float)
        if edges.ndim != 2 or edges.shape[1] != 2 or len(edges) == 0:
            raise ValueError(f"edges must be a non-empty (m, 2) array, got shape {edges.shape}")
        if not np.issubdtype(edges.dtype, np.integer):
            raise ValueError("edges must hold integer keys")
        m = len(edges)
        if rotations.ndim != 3 or rotations.shape[0] != m or rotations.shape[1] != rotations.shape[2]:
            raise ValueError(f"rotations must be ({m}, d, d), got shape {rotations.shape}")
        if rotations.shape[1] < 2:
            raise ValueError("rotations must be at least 2x2")
        bad = so.rotation_errors(rotations, ROTATION_TOLERANCE)
        if len(bad):
            raise ValueError(f"measurement {bad[0]} (edge {tuple(edges[bad[0]])}) is not a "
                             f"rotation (NaN/inf, R^T R != I or det != 1 beyond "
                             f"{ROTATION_TOLERANCE})")
        weights = np.ones(m) if weights is None else np.asarray(weights, dtype=float)
        if weights.shape != (m,):
            raise ValueError(f"weights must have shape ({m},), got {weights.shape}")
        invalid = np.flatnonzero(~np.isfinite(weights) | (weights <= 0))
        if len(invalid):
            k = invalid[0]
            raise ValueError(f"weight {weights[k]} of edge {tuple(edges[k])} must be finite "
                             "and positive")
        loops = np.flatnonzero(edges[:, 0] == edges[:, 1])
        if len(loops):
            raise ValueError(f"edge {loops[0]} is a self-loop on key {edges[loops[0], 0]}")
        keys = np.unique(edges) if keys is None else np.asarray(keys)
        if len(np.unique(keys)) != len(keys):
            raise ValueError("keys must be distinct")
        order = np.argsort(keys, kind="stable")
        pos = np.searchsorted(keys[order], edges)
        pos = np.minimum(pos, len(keys) - 1)
        unknown = keys[order][pos] != edges
        if unknown.any():
            row, col = np.argwhere(unknown)[0]
            raise ValueError(f"edge {row} refers to key {edges[row, col]}, not in keys")
        index = order[pos].astype(np.int64)
        return cls(index, rotations, weights, keys.astype(np.int64))

    @classmethod
    def from_g2o(cls, path, *, weights: str = "information", duplicates: str = "keep") -> "Problem":
        """Read a g2o / TORO file (see :mod:`shonan_gtsam.io` and :meth:`from_pose_graph`)."""
        return cls.from_pose_graph(io.read_pose_graph(path), weights=weights,
                                   duplicates=duplicates)

    @classmethod
    def from_pose_graph(cls, data: io.PoseGraphData, *, weights: str = "information",
                        duplicates: str = "keep") -> "Problem":
        """The rotation measurements of a parsed pose-graph file.

        weights : ``"information"`` gives kappa = r / tr(Omega_rot^{-1}) from the rotation block
            Omega_rot (r x r, r = 1 or 3) of each edge's information, i.e. 1/sigma^2 for an
            isotropic model as GTSAM reads it (SE-Sync's kappa is half this value);
            ``"unit"`` gives kappa = 1 (the RAveSS paper and SE-Sync comparisons);
            ``"isotropic"`` gives kappa = 1/sigma^2 where the r rotation variances sigma^2
            (diagonal of the rotation block of the inverse information) are equal, and
            kappa = 1 on the other edges: how the GTSAM code of the Shonan paper read a file
            (its ``ConvertPose3NoiseModel`` fell back to unit noise on anisotropic rotation
            noise; Shonan Table 1, see :mod:`shonan_gtsam.experiments.paper`).
        duplicates : ``"keep"`` keeps every measurement of a vertex pair as its own edge;
            ``"first"`` keeps the first measurement per unordered pair (as the RAveSS paper).
        Keys are the file's vertex ids; declared vertices without edges are kept (isolated).
        Edges read without an information block have the identity information: a
        ``UserWarning`` says so when the weights come from the information.

        Raises :class:`~shonan_gtsam.io.G2oFormatError` naming the line of an edge whose
        weight is not finite or lies outside :data:`WEIGHT_RANGE`, or (``"isotropic"``)
        whose information is singular.
        """
        keep = duplicate_mask(data.edges, duplicates)
        kappa = _edge_weights(data, weights, keep)
        keys = np.union1d(np.unique(data.edges),
                          np.fromiter(data.vertices, dtype=np.int64, count=len(data.vertices)))
        return cls.from_arrays(data.edges[keep], data.rotations[keep], kappa[keep], keys=keys)

    @classmethod
    def from_graph(cls, graph: gtsam.NonlinearFactorGraph, *, reduction: str | None = None) -> "Problem":
        """Extract the rotation measurements of a graph's ``BetweenFactor{Rot2,Rot3,Pose2,Pose3}``
        and ``PriorFactor{Rot2,Rot3,Pose2,Pose3}``.

        kappa = 1/sigma^2 from each factor's noise model, which must be isotropic on the
        rotation part (the translation part of a pose model is ignored). With
        ``reduction="trace"`` an anisotropic rotation covariance Sigma_rot (r x r) is reduced
        to kappa = r / tr(Sigma_rot), the precision of the mean variance. A prior with
        rotation Rbar on key k is a world-frame measurement: the edge (w, k) with R_wk = Rbar
        from a virtual key w (an integer the graph does not use, ``Problem.world``), since
        GTSAM's prior error Log(Rbar^T R_k) is the between error of a key fixed at I; solve()
        then returns the rotations in that world frame (R_w = I). Other factors are
        rejected: build the problem from the measurements you want averaged.
        """
        from .graph import between_measurements, unused_key

        world = unused_key(np.array(graph.keyVector(), dtype=np.uint64).astype(np.int64))
        edges, rotations, kappa = between_measurements(graph, reduction, world)
        problem = cls.from_arrays(edges, rotations, kappa)
        has_priors = bool(np.any(edges == world))
        return replace(problem, world=world) if has_priors else problem

    # ------------------------------------------------------------------ structure
    def laplacian(self) -> sp.csr_matrix:
        """Connection Laplacian L (dn x dn): L_ii = sum kappa I, L_ij = -kappa R_ij, L_ji = L_ij^T.

        Built once per problem and shared by every caller (the staircase, the spectral
        initialization, the certificate): do not modify it in place.
        """
        return self._laplacian

    @cached_property
    def _laplacian(self) -> sp.csr_matrix:
        n, d = self.n, self.d
        i, j = self.edges.T
        k = self.weights
        blocks = np.concatenate([-k[:, None, None] * self.rotations,
                                 -k[:, None, None] * np.swapaxes(self.rotations, 1, 2)])
        rows = np.concatenate([i, j])
        cols = np.concatenate([j, i])
        r = (d * rows[:, None, None] + np.arange(d)[None, :, None]).repeat(d, axis=2)
        c = (d * cols[:, None, None] + np.arange(d)[None, None, :]).repeat(d, axis=1)
        degree = np.bincount(self.edges.ravel(), weights=np.repeat(k, 2), minlength=n)
        off = sp.coo_matrix((blocks.ravel(), (r.ravel(), c.ravel())), shape=(d * n, d * n))
        return (off + sp.diags(np.repeat(degree, d))).tocsr()

    def cost(self, X: np.ndarray) -> float:
        """f = sum kappa ||X_j - X_i R_ij||_F^2 for rotations (n, d, d) or Stiefel (n, p, d) X."""
        i, j = self.edges.T
        residual = X[j] - X[i] @ self.rotations
        return float(np.einsum("m,mab,mab->", self.weights, residual, residual))

    @staticmethod
    def gtsam_error_from_cost(cost: float) -> float:
        """GTSAM's error 0.5 sum kappa ||R_j - R_i R_ij||^2 of rotations whose cost in ours is
        ``cost``: ``ShonanAveraging.cost``, the summed errors of ``ShonanFactor`` /
        ``FrobeniusBetweenFactor`` with sigma^2 = 1/kappa. Not the error of
        ``BetweenFactorRot3``, which is geodesic: 0.5 sum kappa theta_ij^2."""
        return 0.5 * cost

    def ravess_objective_from_cost(self, cost: float) -> float:
        """The RAveSS paper's objective -(d n + 2 sum tr(R_ij R_j R_i^T)) (its convention,
        R_ij ~ R_i R_j^T, kappa = 1) of rotations whose cost in ours is ``cost``: since
        ||R_j - R_i R_ij||^2 = 2d - 2 tr(R_j^T R_i R_ij), it equals -(d n + 2 d m - f)."""
        if not np.all(self.weights == 1.0):
            raise ValueError("the RAveSS objective is defined for unit weights")
        return -(self.d * self.n + 2 * self.d * self.m - cost)

    def components(self) -> tuple[int, np.ndarray]:
        """(number of connected components, component label of each index)."""
        i, j = self.edges.T
        adjacency = sp.coo_matrix((np.ones(self.m), (i, j)), shape=(self.n, self.n))
        return connected_components(adjacency, directed=False)

    def subproblem(self, indices: np.ndarray) -> "Problem":
        """The problem restricted to ``indices`` (edges with both ends inside)."""
        indices = np.asarray(indices)
        inside = np.zeros(self.n, bool)
        inside[indices] = True
        keep = inside[self.edges].all(axis=1)
        remap = np.full(self.n, -1)
        remap[indices] = np.arange(len(indices))
        return Problem(remap[self.edges[keep]], self.rotations[keep], self.weights[keep],
                       self.keys[indices])


#: Relative spread below which the rotation variances of an edge count as equal
#: (``weights="isotropic"``).
ISOTROPY_TOLERANCE = 1e-12

#: Weights read from a file must lie in this range: beyond it their squares (which the
#: eigensolvers and the certificate's factorization form) leave the double range (about
#: 1e-154 .. 1e154), and the solvers would fail without saying why.
WEIGHT_RANGE = (1e-150, 1e150)


def _edge_weights(data: io.PoseGraphData, weights: str, keep: np.ndarray) -> np.ndarray:
    """kappa of every edge of ``data`` by the ``weights`` rule of ``Problem.from_pose_graph``,
    checked (with the file's line) on the ``keep`` edges."""
    if weights == "unit":
        return np.ones(len(data.edges))
    if weights not in ("information", "isotropic"):
        raise ValueError(f"weights must be 'information', 'unit' or 'isotropic', got {weights!r}")
    missing = data.missing_information & keep
    if missing.any():
        warnings.warn(f"{data.path}: {int(missing.sum())} of {int(keep.sum())} edges have no "
                      f"information block (first on line {data.lines[missing][0]}): identity "
                      f"information, kappa = 1, for weights={weights!r}", UserWarning,
                      stacklevel=3)
    if weights == "information":
        kappa = io.rotation_precision(data.rotation_information)
        reason = "rotation information"
    else:
        kappa = _isotropic_weights(data, keep)
        reason = "rotation variances of the inverse information"
    low, high = WEIGHT_RANGE
    bad = np.flatnonzero(keep & ~((kappa >= low) & (kappa <= high)))
    if len(bad):
        raise io.G2oFormatError(data.path, int(data.lines[bad[0]]), (
            f"weights={weights!r}: kappa = {kappa[bad[0]]:.3g} from the {reason} is outside "
            f"[{low:g}, {high:g}], the range the solvers handle"))
    return kappa


def _isotropic_weights(data: io.PoseGraphData, keep: np.ndarray) -> np.ndarray:
    """1/sigma^2 where the rotation variances (diagonal of the rotation block of the inverse
    information) are equal, 1 elsewhere; NaN where they are not finite."""
    info = data.information
    sign, _ = np.linalg.slogdet(info)
    singular = np.flatnonzero(keep & (sign == 0))
    if len(singular):
        raise io.G2oFormatError(data.path, int(data.lines[singular[0]]), (
            "weights='isotropic' needs the inverse of the information, which is singular"))
    r = data.rotation_information.shape[-1]
    with np.errstate(all="ignore"):
        inverse = np.linalg.inv(np.where((sign == 0)[:, None, None], np.eye(info.shape[-1]), info))
        variances = np.diagonal(inverse[:, :r, :r], axis1=1, axis2=2)
        spread = np.ptp(variances, axis=1) / variances.max(axis=1)
        kappa = np.where(spread <= ISOTROPY_TOLERANCE, 1 / variances[:, 0], 1.0)
    return np.where(np.isfinite(variances).all(axis=1), kappa, np.nan)


def duplicate_mask(edges: np.ndarray, duplicates: str) -> np.ndarray:
    """Edges kept: all (``"keep"``) or the first measurement per unordered pair (``"first"``)."""
    if duplicates == "keep":
        return np.ones(len(edges), bool)
    if duplicates == "first":
        pairs = np.sort(edges, axis=1)
        _, first = np.unique(pairs, axis=0, return_index=True)
        mask = np.zeros(len(edges), bool)
        mask[first] = True
        return mask
    raise ValueError(f"duplicates must be 'keep' or 'first', got {duplicates!r}")
