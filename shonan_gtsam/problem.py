"""The rotation averaging problem: measurements (i, j, R_ij, kappa_ij) on n rotations of SO(d).

Convention (Shonan eq. 1, GTSAM's ``BetweenFactor``): ``R_ij ~ R_i^T R_j``, and the cost every
solver reports is ``f(R) = sum_ij kappa_ij ||R_j - R_i R_ij||_F^2`` (twice GTSAM's factor error).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field, fields, replace
from functools import cached_property

import gtsam
import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from . import _core, factorization, io, so
from .so import ROTATION_TOLERANCE

#: Weights accepted (from arrays, graphs and files alike): costs, Laplacians and their sums
#: over any number of edges stay finite and far from underflow (1e308 or 5e-324 would
#: overflow or vanish in sum kappa 2d), and so do the squares that the eigensolvers and the
#: certificate's factorization form (the double range is about 1e-154 .. 1e154 for them).
WEIGHT_RANGE = (1e-150, 1e150)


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
    projection : largest ||P(R_ij) - R_ij||_F over the measurements as given, P the nearest
        rotation, which replaced them (:meth:`from_arrays`); 0 for exact rotations.

    What depends on the edges alone (the symbolic analysis, the proof core's graph and its
    analysis) or on the edges and weights (the proof core) is kept in a store that copies made by
    ``dataclasses.replace`` share (``solve`` solves a copy with keys 0..n-1): computed once
    for all of them, checked against the arrays it was derived from.
    """

    edges: np.ndarray
    rotations: np.ndarray
    weights: np.ndarray
    keys: np.ndarray
    world: int | None = None
    projection: float = 0.0
    _shared: dict = field(default_factory=dict, repr=False)

    def __post_init__(self):
        """Hold read-only arrays (copies of writeable ones): every Laplacian, analysis and
        certificate derived from a problem stays true of its data."""
        for name in ("edges", "rotations", "weights", "keys"):
            object.__setattr__(self, name, read_only(getattr(self, name)))

    def __getstate__(self) -> dict:
        """Pickled as its fields alone: what is derived (the Laplacian, the symbolic analysis,
        the proof core, a C++ object that does not pickle) is recomputed where it is needed."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name != "_shared"}

    def __setstate__(self, state: dict) -> None:
        for name, value in state.items():
            object.__setattr__(self, name, value)
        object.__setattr__(self, "_shared", {})
        self.__post_init__()

    @property
    def n(self) -> int:
        return len(self.keys)

    @property
    def m(self) -> int:
        return len(self.edges)

    @property
    def d(self) -> int:
        return self.rotations.shape[-1]

    @cached_property
    def weight_scale(self) -> float:
        """m median(kappa): the total weight of m typical edges, the scale of absolute
        tolerances (:func:`shonan_gtsam.certificate.tolerance`, LM's absolute stop). Unlike
        sum(kappa), no single weight dominates it: a tight prior (kappa = 1e16) leaves it
        where the other edges put it."""
        return self.m * float(np.median(self.weights))

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_arrays(
        cls, edges, rotations, weights=None, *, keys=None, project: bool = False
    ) -> Problem:
        """Build from the user's keys: measurements R_ij ~ R_i^T R_j with weights kappa_ij.

        Parameters
        ----------
        edges : (m, 2) integer keys (i, j); any int64, negative ones included (an unsigned
            key must be below 2^63).
        rotations : (m, d, d) the measured R_ij.
        weights : (m,) kappa_ij in :data:`WEIGHT_RANGE`, or None for kappa = 1.
        keys : every key (isolated ones included), fixing the index order; by default the
            sorted set of keys in ``edges``.
        project : accept any finite matrix of positive determinant (projected to SO(d)).

        Returns
        -------
        Problem : edges as indices into ``keys``.

        Raises ``ValueError`` on NaN/inf, non-rotations, weights outside
        :data:`WEIGHT_RANGE`, self-loops, unknown keys or an empty problem.

        Every measurement farther than :data:`EXACT_TOLERANCE` from SO(d) is replaced by its
        nearest rotation (:func:`so.project_to_rotations`) and the largest Frobenius
        correction is kept in :attr:`projection`: the relaxation's
        bound tr(L Z) equals the cost f only when every R_ij is in SO(d) (for other matrices
        f = tr(L R^T R) + sum kappa (||R_ij||_F^2 - d), docs/conventions.md), so projecting
        is what lets a certificate speak of the cost reported. Without ``project`` only
        matrices within :data:`ROTATION_TOLERANCE` of a rotation (R^T R = I, det R = 1) are
        accepted; ``project=True`` accepts any finite matrix of positive determinant.
        """
        edges = np.asarray(edges)
        rotations = _real_array(rotations, "rotations")
        if edges.ndim != 2 or edges.shape[1] != 2 or len(edges) == 0:
            raise ValueError(f"edges must be a non-empty (m, 2) array, got shape {edges.shape}")
        if not np.issubdtype(edges.dtype, np.integer):
            raise ValueError(f"edges must hold integer keys, got dtype {edges.dtype}")
        m = len(edges)
        if (
            rotations.ndim != 3
            or rotations.shape[0] != m
            or rotations.shape[1] != rotations.shape[2]
        ):
            raise ValueError(f"rotations must be ({m}, d, d), got shape {rotations.shape}")
        if rotations.shape[1] < 2:
            raise ValueError("rotations must be at least 2x2")
        rotations, correction = _measured_rotations(rotations, edges, project)
        weights = _checked_weights(np.ones(m) if weights is None else weights, edges)
        loops = np.flatnonzero(edges[:, 0] == edges[:, 1])
        if len(loops):
            raise ValueError(
                f"edge {int(loops[0])} is a self-loop on key {int(edges[loops[0], 0])}"
            )
        keys = np.unique(edges) if keys is None else np.asarray(keys)
        if keys.ndim != 1 or len(keys) == 0 or not np.issubdtype(keys.dtype, np.integer):
            raise ValueError(
                f"keys must be a non-empty 1-D array of integers, got shape {keys.shape} "
                f"and dtype {keys.dtype}"
            )
        _check_int64(edges, "edge key")
        _check_int64(keys, "key")
        edges, keys = edges.astype(np.int64), keys.astype(np.int64)
        if len(np.unique(keys)) != len(keys):
            raise ValueError("keys must be distinct")
        order = np.argsort(keys, kind="stable")
        pos = np.searchsorted(keys[order], edges)
        pos = np.minimum(pos, len(keys) - 1)
        unknown = keys[order][pos] != edges
        if unknown.any():
            row, col = np.argwhere(unknown)[0]
            raise ValueError(f"edge {int(row)} refers to key {int(edges[row, col])}, not in keys")
        index = order[pos].astype(np.int64)
        return cls(index, rotations, weights, keys, projection=correction)

    @classmethod
    def from_g2o(cls, path, *, weights: str = "information", duplicates: str = "keep") -> Problem:
        """Read a g2o / TORO file (see :mod:`shonan_gtsam.io` and :meth:`from_pose_graph`).

        Parameters
        ----------
        path : the file (``io.read_pose_graph``).
        weights, duplicates : as :meth:`from_pose_graph`.

        Returns
        -------
        Problem : keys = the file's vertex ids.

        Raises :class:`~shonan_gtsam.io.G2oFormatError` (a ``ValueError``) naming the line
        of a malformed edge or weight; ``OSError`` when the file cannot be read."""
        return cls.from_pose_graph(io.read_pose_graph(path), weights=weights, duplicates=duplicates)

    @classmethod
    def from_pose_graph(
        cls, data: io.PoseGraphData, *, weights: str = "information", duplicates: str = "keep"
    ) -> Problem:
        """The rotation measurements of a parsed pose-graph file.

        weights : ``"information"`` gives kappa = r / tr(Omega_rot^{-1}) from the rotation block
            Omega_rot (r x r, r = 1 or 3) of each edge's information, i.e. 1/sigma^2 for an
            isotropic model (SE-Sync's kappa is half this value): the rotation's precision
            given the translation, which :meth:`from_graph` of GTSAM's reading of the file
            (the marginal r / tr(Sigma_rot)) equals only where the information does not
            couple rotation and translation (docs/conventions.md);
            ``"unit"`` gives kappa = 1 (the RAveSS paper and SE-Sync comparisons);
            ``"isotropic"`` gives kappa = 1/sigma^2 where the r rotation variances sigma^2
            (diagonal of the rotation block of the inverse information) are equal, and
            kappa = 1 on the other edges: how the GTSAM code of the Shonan paper read a file
            (its ``ConvertPose3NoiseModel`` fell back to unit noise on anisotropic rotation
            noise; Shonan Table 1, see ``shonan_bench.paper``).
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
        keys = np.union1d(
            np.unique(data.edges),
            np.fromiter(data.vertices, dtype=np.int64, count=len(data.vertices)),
        )
        return cls.from_arrays(data.edges[keep], data.rotations[keep], kappa[keep], keys=keys)

    @classmethod
    def from_graph(
        cls, graph: gtsam.NonlinearFactorGraph, *, reduction: str | None = None
    ) -> Problem:
        """Extract the rotation measurements of a graph's ``BetweenFactor{Rot2,Rot3,Pose2,Pose3}``
        and ``PriorFactor{Rot2,Rot3,Pose2,Pose3}``.

        Parameters
        ----------
        graph : the ``gtsam.NonlinearFactorGraph``.
        reduction : None (isotropic rotation noise required) or ``"trace"``.

        Returns
        -------
        Problem : keys = the graph's keys, with ``world`` set when there are priors.

        kappa = 1/sigma^2 from each factor's noise model, which must be isotropic on the
        rotation part (the translation part of a pose model is ignored). With
        ``reduction="trace"`` an anisotropic rotation covariance Sigma_rot (r x r) is reduced
        to kappa = r / tr(Sigma_rot), the precision of the mean variance: the marginal
        precision of the rotation, below :meth:`from_g2o`'s where a file's information
        couples rotation and translation (docs/conventions.md). A prior with
        rotation Rbar on key k is a world-frame measurement: the edge (w, k) with R_wk = Rbar
        from a virtual key w (an integer the graph does not use, ``Problem.world``), since
        GTSAM's prior error Log(Rbar^T R_k) is the between error of a key fixed at I; solve()
        then returns the rotations in that world frame (R_w = I). Other factors are
        rejected: build the problem from the measurements you want averaged.
        """
        from .graph import read_factors, unused_key

        world = unused_key(np.array(graph.keyVector(), dtype=np.uint64).astype(np.int64))
        return cls.from_factors(read_factors(graph, world), world, reduction=reduction)

    @classmethod
    def from_factors(cls, factors, world: int, *, reduction: str | None = None) -> Problem:
        """:meth:`from_graph` of factors already read (:func:`shonan_gtsam.graph.read_factors`
        with anchor ``world``): edges (i, j) or (world, k) with R_ij the measurements'
        rotation blocks and kappa their noise models' (``reduction`` as in
        :meth:`from_graph`)."""
        d = factors.d
        # gtsam keys are unsigned 64-bit: from_arrays rejects those beyond int64.
        problem = cls.from_arrays(
            factors.keys, factors.measured[:, :d, :d], factors.kappa(reduction)
        )
        has_priors = bool(np.any(factors.keys == np.uint64(world)))
        return replace(problem, world=world) if has_priors else problem

    # ------------------------------------------------------------------ structure
    def laplacian(self) -> sp.csr_matrix:
        """Connection Laplacian L (dn x dn): L_ii = sum kappa I, L_ij = -kappa R_ij, L_ji = L_ij^T.

        Built once per problem and shared by every caller (the staircase, the spectral
        initialization, the certificate): do not modify it in place.
        """
        return self._laplacian

    def cholesky_analysis(self):
        """The ordering and supernodal symbolic analysis
        (:func:`shonan_gtsam.factorization.analyse`, blocks d x d) of the graph's pattern
        (every edge's blocks, whatever their values: the connection Laplacian's nonzeros and
        more where measurements cancel), computed once per problem.

        Every matrix the certificate and the spectral initialization factor (L - sigma I,
        C - sigma I of any level and shift) has this node graph, so all their factorizations
        share it and none recomputes an ordering.
        """
        return self._cholesky_analysis

    @cached_property
    def _cholesky_analysis(self):
        """Of the graph's pattern (:func:`factorization.graph_pattern`), not of L's nonzeros:
        measurements that cancel leave blocks of L zero that other matrices keep."""
        return self._derived("analysis", self._analyse, self.edges)

    def _analyse(self):
        """The analysis itself; past :func:`factorization.current_deadline` it raises
        ``DeadlineExceeded`` before the pattern is built (the C++ analysis polls it)."""
        factorization.check_deadline()
        pattern = factorization.graph_pattern(self.edges, self.n, self.d)
        return factorization.analyse(pattern, block=self.d)

    @property
    def pair_multiplicity(self) -> int:
        """The most measurements on one pair of nodes (either direction): of the edges alone,
        so reweighted copies share it."""
        return self._derived("pair multiplicity", self._pair_multiplicity, self.edges)

    def _pair_multiplicity(self) -> int:
        i, j = np.sort(self.edges, axis=1).T
        pairs = sp.coo_matrix((np.ones(self.m), (i, j)), shape=(self.n, self.n)).tocsr()
        return int(pairs.max())

    def _derived(self, name: str, compute, *sources):
        """``compute()``, kept in the store shared with this problem's copies (class
        docstring) while ``sources`` (arrays of the problem: edges, weights) are the very
        arrays it was computed from."""
        entry = self._shared.get(name)
        if entry is None or any(a is not b for a, b in zip(entry[0], sources)):
            entry = (sources, compute())
            self._shared[name] = entry
        return entry[1]

    @cached_property
    def proof_core(self) -> tuple[np.ndarray, Problem] | None:
        """(indices, subproblem) on which certificates are proven, or None: the whole problem.

        A leaf (a node with one measurement, such as the world key of a single prior) can
        always match its measurement exactly, and so can, leaf by leaf, every tree that
        hangs from the graph: the optimum f* of the problem without those pendant edges is
        f* itself, and any lower bound on it bounds f* (dropping terms of a sum of squares
        only lowers the optimum). A proof loses about u kappa to the rounding of each edge it
        contains; where the heaviest edges hang in such trees (a tight gauge prior,
        kappa = 1e16) the rest is proven instead, at the precision its own edges allow.
        Trees are peeled from their leaves for at most :data:`PEEL_ROUNDS` rounds (what is
        left of a deeper tree stays in the proof: still f* itself).
        """
        indices, core = self._derived("core", self._core, self.edges, self.weights)
        if indices is None:
            return None
        keys = self.keys[indices]  # a copy's core: the same core, under the copy's keys
        world = self.world if self.world is not None and self.world in keys else None
        return indices, replace(core, keys=keys, world=world, projection=self.projection)

    def _core(self):
        """(indices, subproblem) of :attr:`proof_core`, or (None, None): the subproblem of
        :meth:`_core_graph` with this problem's weights, sharing its symbolic analysis."""
        pendant, indices, inner, graph = self._derived("core graph", self._core_graph, self.edges)
        if graph is None or self.weights[pendant].max() <= self.weights[~pendant].max():
            return None, None
        return indices, graph.reweighted(self.weights[inner])

    def _core_graph(self):
        """(pendant, indices, inner, subproblem) of the graph alone: which edges hang in trees
        (:func:`_peel_rounds`), the other edges' nodes, which edges join two of those nodes,
        and the subproblem on them (None where no edge or every edge is pendant). Reweighted
        problems (robust averaging) share it and so its ordering."""
        pendant = _peel_rounds(self.edges, self.n, PEEL_ROUNDS) > 0
        if not pendant.any() or pendant.all():
            return pendant, None, None, None
        indices = np.unique(self.edges[~pendant])
        inside = np.zeros(self.n, bool)
        inside[indices] = True
        return pendant, indices, inside[self.edges].all(axis=1), self.subproblem(indices)

    def from_core(self, R: np.ndarray) -> np.ndarray:
        """Rotations (n, d, d) of every key from those (k, d, d) of :attr:`proof_core`'s keys:
        each pendant key matches its one edge exactly (R_j = R_i R_ij, R_i = R_j R_ij^T),
        round by round from the core outward, so f = the core's f and the problem's optimum
        is reached from the core's."""
        assert self.proof_core is not None  # only a problem with a proof core has core keys
        indices, _ = self.proof_core
        rounds = _peel_rounds(self.edges, self.n, PEEL_ROUNDS)
        full = np.full((self.n, self.d, self.d), np.nan)
        full[indices] = R
        known = np.zeros(self.n, bool)
        known[indices] = True
        for round_ in range(int(rounds.max()), 0, -1):
            k = np.flatnonzero(rounds == round_)
            i, j = self.edges[k].T
            forward = known[i]  # i known: set j
            full[j[forward]] = full[i[forward]] @ self.rotations[k[forward]]
            back = ~forward
            full[i[back]] = full[j[back]] @ np.swapaxes(self.rotations[k[back]], 1, 2)
            known[j[forward]] = known[i[back]] = True
        return full

    def reweighted(self, weights: np.ndarray) -> Problem:
        """The same measurements with weights ``weights`` (m,) (robust reweighting), sharing
        this problem's :meth:`cholesky_analysis` (it depends on the pattern only, so no
        reweighting orders the graph again); its Laplacian is assembled on the same pattern."""
        other = replace(self, weights=_checked_weights(weights, self.edges))
        other.__dict__["_cholesky_analysis"] = self._cholesky_analysis  # the cached slot
        return other

    @cached_property
    def _laplacian(self) -> sp.csr_matrix:
        """On :func:`factorization.graph_pattern` (zeros stored where blocks vanish), so that
        C = L - BlockDiag(Lambda) and L - sigma I change values only
        (:func:`factorization.minus_block_diagonal`). L is symmetric: its CSC arrays are its
        CSR arrays."""
        N = self.n * self.d
        indptr, indices, data = _core.block_laplacian(
            self.edges, self.rotations, self.weights, self.n
        )
        L = sp.csr_matrix((data, indices, indptr), shape=(N, N))
        L.has_sorted_indices = True
        return _read_only_sparse(L)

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

    def subproblem(self, indices: np.ndarray) -> Problem:
        """The problem restricted to ``indices`` (edges with both ends inside)."""
        indices = np.asarray(indices)
        inside = np.zeros(self.n, bool)
        inside[indices] = True
        keep = inside[self.edges].all(axis=1)
        remap = np.full(self.n, -1)
        remap[indices] = np.arange(len(indices))
        keys = self.keys[indices]
        world = self.world if self.world is not None and self.world in keys else None
        return Problem(
            remap[self.edges[keep]],
            self.rotations[keep],
            self.weights[keep],
            keys,
            world=world,
            projection=self.projection,
        )


#: Measurements within this of SO(d) (R^T R = I, det R = 1) are rotations to working
#: precision and kept as given (their c = sum kappa (||R_ij||^2 - d) is ~1e-16 sum kappa).
EXACT_TOLERANCE = 1e-14


def _measured_rotations(rotations: np.ndarray, edges: np.ndarray, project: bool):
    """(nearest rotations, largest Frobenius correction) of measured (m, d, d) matrices,
    which must be rotations within ROTATION_TOLERANCE unless ``project``; those within
    EXACT_TOLERANCE are kept as they are."""
    deviation = so.rotation_deviation(rotations)
    if project:
        finite = np.isfinite(rotations).all(axis=(1, 2))
        with np.errstate(invalid="ignore"):
            positive = so.det(np.where(finite[:, None, None], rotations, 0.0)) > 0
        bad = np.flatnonzero(~finite | ~positive)
        reason = "NaN/inf or det <= 0, so it has no nearest rotation"
    else:
        bad = so.rotation_errors(rotations, ROTATION_TOLERANCE, deviation)
        reason = (
            f"NaN/inf, R^T R != I or det != 1 beyond {ROTATION_TOLERANCE}; pass "
            "project=True, or so.project_to_rotations, to use the nearest rotations"
        )
    if len(bad):
        k = int(bad[0])
        raise ValueError(f"measurement {k} (edge {_pair(edges[k])}) is not a rotation ({reason})")
    inexact = so.rotation_errors(rotations, EXACT_TOLERANCE, deviation)
    if not len(inexact):
        return rotations, 0.0
    projected = rotations.copy()
    projected[inexact] = so.project_to_rotations(rotations[inexact])
    if not np.isfinite(projected).all():
        k = int(np.flatnonzero(~np.isfinite(projected).all(axis=(1, 2)))[0])
        raise ValueError(
            f"measurement {k} (edge {_pair(edges[k])}): its nearest rotation "
            "is not finite (entries too large)"
        )
    correction = float(np.linalg.norm(projected - rotations, axis=(1, 2)).max())
    return projected, correction


#: Rounds of leaf removal in :attr:`Problem.proof_core` (each one costs the edges it removes).
PEEL_ROUNDS = 1000


def _peel_rounds(edges: np.ndarray, n: int, rounds: int) -> np.ndarray:
    """The round (1, 2, ...) in which each edge is removed by ``rounds`` rounds of removing
    every edge that has an end of degree 1, 0 for the edges left (parallel edges count
    apart: two measurements of one pair cannot both be matched exactly). Each round visits
    only the edges of the nodes that became leaves."""
    ends = edges.ravel()
    order = np.argsort(ends, kind="stable")
    incident = order // 2  # edge ids, grouped by node
    start = np.searchsorted(ends[order], np.arange(n + 1))
    degree = np.bincount(ends, minlength=n)
    removed = np.zeros(len(edges), np.int64)
    leaves = np.flatnonzero(degree == 1)
    for round_ in range(1, rounds + 1):
        if not len(leaves):
            break
        count = start[leaves + 1] - start[leaves]
        offset = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
        found = np.unique(incident[np.repeat(start[leaves], count) + offset])
        found = found[removed[found] == 0]  # each leaf's one live edge
        removed[found] = round_
        touched = edges[found].ravel()
        degree -= np.bincount(touched, minlength=n)
        leaves = np.unique(touched[degree[touched] == 1])
    return removed


def read_only(array: np.ndarray) -> np.ndarray:
    """``array`` itself when neither it nor any array it views can be written, else a
    read-only copy: an array a problem holds cannot change under its Laplacian or a proof."""
    array = np.asarray(array)
    base: np.ndarray | None = array
    while isinstance(base, np.ndarray):
        if base.flags.writeable:
            array = array.copy()
            break
        base = base.base
    array.setflags(write=False)
    return array


def _read_only_sparse(matrix: sp.spmatrix) -> sp.spmatrix:
    """A compressed sparse matrix whose data, indices and index pointers are read-only."""
    matrix.has_sorted_indices  # noqa: B018  (computed and cached before freezing)
    for name in ("data", "indices", "indptr"):
        getattr(matrix, name).setflags(write=False)
    return matrix


def _checked_weights(weights, edges: np.ndarray) -> np.ndarray:
    """``weights`` (m,) as floats, each finite, positive and in :data:`WEIGHT_RANGE`;
    ``ValueError`` naming the first edge that is not."""
    weights = _real_array(weights, "weights")
    m = len(edges)
    if weights.shape != (m,):
        raise ValueError(f"weights must have shape ({m},), got {weights.shape}")
    low, high = WEIGHT_RANGE
    invalid = np.flatnonzero(~(weights >= low) | ~(weights <= high))
    if len(invalid):
        k = invalid[0]
        raise ValueError(
            f"weight {float(weights[k])} of edge {_pair(edges[k])} must be "
            f"finite, positive and in [{low:g}, {high:g}] (the solution "
            "does not change when all weights are scaled by one factor)"
        )
    return weights


def _real_array(values, name: str) -> np.ndarray:
    """``values`` as a float array; complex, text or object input raises (numpy would drop
    imaginary parts with only a warning)."""
    array = np.asarray(values)
    if array.dtype.kind not in "iuf":
        raise ValueError(f"{name} must hold real numbers, got dtype {array.dtype}")
    return array.astype(float)


def _pair(edge) -> str:
    """An edge's keys as plain integers, "(a, b)"."""
    return f"({int(edge[0])}, {int(edge[1])})"


def _check_int64(keys: np.ndarray, what: str) -> None:
    """Raise unless keys fit int64 (numpy would wrap unsigned keys >= 2^63 to negative).
    Any int64 key is fine, negative ones included: solve() maps keys to indices."""
    if keys.size and keys.dtype.kind == "u" and keys.max() > np.iinfo(np.int64).max:
        raise ValueError(
            f"{what} {int(keys.max())} exceeds 2^63 - 1: keys are stored as signed 64-bit integers"
        )


#: ``weights="isotropic"`` gives an edge kappa = 1/sigma^2 when the relative spread
#: (max - min) / max of its rotation variances (the diagonal of the rotation block of the
#: inverse of the file's information) is at most this, and kappa = 1 otherwise. Not
#: ``graph.NOISE_ISOTROPY_TOLERANCE`` (1e-9), which tests a gtsam noise model's whole
#: covariance block and raises rather than choosing a weight; both values are kept as they
#: were.
VARIANCE_SPREAD_TOLERANCE = 1e-12
#: The old name of :data:`VARIANCE_SPREAD_TOLERANCE`.
ISOTROPY_TOLERANCE = VARIANCE_SPREAD_TOLERANCE


def _edge_weights(data: io.PoseGraphData, weights: str, keep: np.ndarray) -> np.ndarray:
    """kappa of every edge of ``data`` by the ``weights`` rule of ``Problem.from_pose_graph``,
    checked (with the file's line) on the ``keep`` edges."""
    if weights == "unit":
        return np.ones(len(data.edges))
    if weights not in ("information", "isotropic"):
        raise ValueError(f"weights must be 'information', 'unit' or 'isotropic', got {weights!r}")
    missing = data.missing_information & keep
    if missing.any():
        warnings.warn(
            f"{data.path}: {int(missing.sum())} of {int(keep.sum())} edges have no "
            f"information block (first on line {data.lines[missing][0]}): identity "
            f"information, kappa = 1, for weights={weights!r}",
            UserWarning,
            stacklevel=3,
        )
    if weights == "information":
        kappa = io.rotation_precision(data.rotation_information)
        reason = "rotation information"
    else:
        kappa = _isotropic_weights(data, keep)
        reason = "rotation variances of the inverse information"
    low, high = WEIGHT_RANGE
    bad = np.flatnonzero(keep & ~((kappa >= low) & (kappa <= high)))
    if len(bad):
        raise io.G2oFormatError(
            data.path,
            int(data.lines[bad[0]]),
            (
                f"weights={weights!r}: kappa = {kappa[bad[0]]:.3g} from the {reason} is outside "
                f"[{low:g}, {high:g}], the range the solvers handle"
            ),
        )
    return kappa


def _isotropic_weights(data: io.PoseGraphData, keep: np.ndarray) -> np.ndarray:
    """1/sigma^2 where the rotation variances (diagonal of the rotation block of the inverse
    information) are equal, 1 elsewhere; NaN where they are not finite."""
    info = data.information
    sign, _ = np.linalg.slogdet(info)
    singular = np.flatnonzero(keep & (sign == 0))
    if len(singular):
        raise io.G2oFormatError(
            data.path,
            int(data.lines[singular[0]]),
            ("weights='isotropic' needs the inverse of the information, which is singular"),
        )
    r = data.rotation_information.shape[-1]
    with np.errstate(all="ignore"):
        inverse = np.linalg.inv(np.where((sign == 0)[:, None, None], np.eye(info.shape[-1]), info))
        variances = np.diagonal(inverse[:, :r, :r], axis1=1, axis2=2)
        spread = np.ptp(variances, axis=1) / variances.max(axis=1)
        kappa = np.where(spread <= VARIANCE_SPREAD_TOLERANCE, 1 / variances[:, 0], 1.0)
    return np.where(np.isfinite(variances).all(axis=1), kappa, np.nan)


def duplicate_mask(edges: np.ndarray, duplicates: str) -> np.ndarray:
    """Edges kept: all (``"keep"``) or the first measurement per unordered pair (``"first"``)."""
    if duplicates == "keep":
        return np.ones(len(edges), bool)
    if duplicates == "first":
        _, index = np.unique(edges, return_inverse=True)  # keys -> 0..n-1
        pairs = np.sort(index.reshape(-1, 2), axis=1)
        _, first = np.unique(
            pairs[:, 0] * (int(index.max()) + 1) + pairs[:, 1], return_index=True
        )  # one int64 code per pair
        mask = np.zeros(len(edges), bool)
        mask[first] = True
        return mask
    raise ValueError(f"duplicates must be 'keep' or 'first', got {duplicates!r}")
