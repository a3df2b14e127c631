"""Pose-graph initialization: certified rotations, then the translations they leave.

:func:`initialize_poses` takes a ``gtsam.NonlinearFactorGraph`` of ``BetweenFactorPose3`` and
``PriorFactorPose3`` (or the Pose2 ones) and returns ``gtsam.Values`` of poses under the
graph's keys, for ``gtsam.LevenbergMarquardtOptimizer(graph, initial)``.

**Rotations.** Each between factor's rotation R_ij ~ R_i^T R_j is a measurement of the rotation
averaging problem, with kappa = 1/sigma^2 of the rotation block of its noise model (an
anisotropic block Sigma_rot is reduced to kappa = r / tr(Sigma_rot), ``reduction="trace"``,
:func:`shonan_gtsam.graph.rotation_kappa`). A prior with rotation Rbar on key k is the edge
(anchor, k) with R_ij = Rbar from a virtual key, the world frame: GTSAM's prior error
Log(Rbar^T R_k) is the between error of a key fixed at the identity. :func:`solve` returns
the certified optimum of that problem (``Result``: cost, proven bound, status).

**Gauge.** The rotation cost is invariant under R_i -> G R_i on each connected component. In
the component of the anchor (all the graph's components with priors, joined through it),
G = R_a^T with R_a = Proj_SO(d)(sum kappa_k R_k Rbar_k^T), the anchor's best rotation given
the others (a Procrustes step; at a critical point it is the solver's own R_anchor), so a
single prior's rotation is met exactly even when the rotations are not certified. A
component without priors gets G = R_ref^T, ref its smallest key, whose pose becomes the
identity (rotation I, translation 0).

**Translations** (:func:`poses_from_rotations`). GTSAM's error of a ``BetweenFactorPose3`` is
e = Log(T~_ij^-1 T_i^-1 T_j) = [omega, V(omega)^-1 u] in the tangent frame of the measurement
(pose i's frame rotated by R~_ij), with omega = Log(R~_ij^T R_i^T R_j),
u = R~_ij^T (R_i^T (t_j - t_i) - t~_ij) and V the left Jacobian of SO(3); its cost is
0.5 ||W e||^2 with W^T W = Omega the full 6x6 information of the noise model. With the
rotations fixed, omega and V are constants, so e is *affine* in the translations: the cost
is an exact quadratic in t, including the translation block of Omega in full (anisotropic,
in that frame) and its rotation-translation coupling (through the constant omega rows of
W e). Its minimizer is therefore one Gauss-Newton step from t = 0: we linearize the graph
with GTSAM at (R_i, 0), keep the translation columns of the whitened Jacobian (GTSAM's
retract moves t_i by R_i dv_i, so the columns are mapped by R_i^T to world translations) and
solve the sparse linear least-squares problem min_t sum_k ||A_k t - b_k||^2 by its normal
equations (a block graph Laplacian, dn x dn, on the rotation problem's node graph: one
supernodal Cholesky of :mod:`shonan_gtsam.factorization` with the problem's own ordering, so
it costs about one of the rotation solve's factorizations; the assembly is GTSAM's
linearization in C++ and sparse products, nothing per edge in Python). The same holds for ``PriorFactorPose3``
(e = Log(Tbar^-1 T_k)), for Pose2 and for a non-exponential Pose3 chart (V = I). Priors
anchor the translations of their component; a component without priors has t_ref = 0.

So the result is exact given the rotations: the rotations are certified for the rotation
averaging problem (chordal cost, kappa weights), not for the full pose-graph cost, which
GTSAM's optimizer then minimizes from this point.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import gtsam
import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from . import _core, factorization, so
from .lm import _jacobian
from .methods import solve
from .problem import Problem, _check_int64
from .result import Result

#: Factor classes a pose graph may hold -> (d, is a prior).
_POSE_FACTORS = {
    gtsam.BetweenFactorPose3: (3, False),
    gtsam.PriorFactorPose3: (3, True),
    gtsam.BetweenFactorPose2: (2, False),
    gtsam.PriorFactorPose2: (2, True),
}
#: Tangent dimension and translation columns of each pose type (Pose3 [omega, v], Pose2
#: [x, y, theta]).
_TANGENT = {3: (6, slice(3, 6)), 2: (3, slice(0, 2))}


@dataclass
class PoseInitialization:
    """What :func:`pose_initialization` computed.

    Attributes
    ----------
    values : ``gtsam.Values`` of Pose3 / Pose2 under the graph's keys, in the gauge of the
        module docstring.
    result : the certified rotation averaging :class:`Result` of
        ``Problem.from_graph(graph, reduction=...)``. When the graph has priors, its problem
        has one edge per prior from the virtual key ``anchor`` (``Problem.world``), which
        ``result.keys`` then includes and ``values`` does not, and the rotations are in that
        world frame (R_anchor = I, as :func:`shonan_gtsam.solve` returns a graph's); without
        priors they are in the solver's gauge.
    anchor : that virtual key (an integer the graph does not use), or None without priors.
    timings : seconds of ``"rotations"`` (extraction and solve), ``"translations"`` and
        ``"total"``.
    """

    values: gtsam.Values
    result: Result
    anchor: int | None = None
    timings: dict = field(default_factory=dict)


@dataclass(frozen=True)
class _PoseGraph:
    """Structure of a validated pose graph: d, sorted keys, between edges and prior keys
    (both as indices into keys)."""

    d: int
    keys: np.ndarray
    edges: np.ndarray
    priors: np.ndarray


def initialize_poses(graph: gtsam.NonlinearFactorGraph, *, method: str = "SL",
                     reduction: str | None = "trace", **options) -> gtsam.Values:
    """Poses from certified rotations and the translations they leave (module docstring).

    ``graph`` holds ``BetweenFactorPose3`` and ``PriorFactorPose3`` factors (or the Pose2
    ones) with Gaussian noise models (isotropic, diagonal or full); robust models and other
    factors raise ``ValueError``. ``method`` and ``options`` (``rtol``, ``seed``, ...) go to
    :func:`shonan_gtsam.solve`; ``reduction`` to
    :func:`shonan_gtsam.graph.rotation_kappa` (None: reject anisotropic rotation noise).
    Returns ``gtsam.Values`` of Pose3 / Pose2 under the graph's keys; use
    :func:`pose_initialization` for the rotation certificate too.
    """
    return pose_initialization(graph, method=method, reduction=reduction, **options).values


def pose_initialization(graph: gtsam.NonlinearFactorGraph, *, method: str = "SL",
                        reduction: str | None = "trace", **options) -> PoseInitialization:
    """:func:`initialize_poses` with the rotation :class:`Result` and timings."""
    start = time.perf_counter()
    structure = _pose_graph(graph)
    problem = Problem.from_graph(graph, reduction=reduction)
    result = solve(problem, method=method, **options)
    anchor = problem.world
    R = _gauge(problem, result.rotations, anchor)
    own = np.searchsorted(problem.keys, structure.keys)   # the graph's keys in the problem
    seconds_rotations = time.perf_counter() - start
    t = _translations(graph, structure, R[own], problem)
    values = _pose_values(structure.keys, R[own], t)
    total = time.perf_counter() - start
    return PoseInitialization(values, result, anchor,
                              {"rotations": seconds_rotations,
                               "translations": total - seconds_rotations, "total": total})


def poses_from_rotations(graph: gtsam.NonlinearFactorGraph,
                         rotations: gtsam.Values) -> gtsam.Values:
    """Poses with the given rotations and the translations minimizing the graph's cost.

    ``rotations``: ``gtsam.Values`` of Rot3 / Rot2 (any gauge) under every key of ``graph``
    (a pose graph as in :func:`initialize_poses`). The translations are the exact minimizer
    of GTSAM's cost with these rotations fixed (module docstring); a connected component
    without priors has its smallest key at t = 0.
    """
    structure = _pose_graph(graph)
    get = rotations.atRot3 if structure.d == 3 else rotations.atRot2
    missing = [int(k) for k in structure.keys if not rotations.exists(int(k))]
    if missing:
        raise ValueError(f"rotations lack keys {missing[:5]} of the graph")
    R = np.array([get(int(k)).matrix() for k in structure.keys])
    return _pose_values(structure.keys, R, _translations(graph, structure, R))


def solve_translations(n: int, edges: np.ndarray, rotations: np.ndarray,
                       relative_translations: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Translations (n, d) minimizing sum w ||t_j - t_i - R_i t_ij||^2, one anchor per component.

    The isotropic form of the translation problem, for files read without a GTSAM graph
    (``shonan solve --out``): edges (m, 2) 0-based, rotations (n, d, d) absolute R_i,
    relative_translations (m, d) t_ij in the frame of i, weights (m,) positive tau_ij. The
    first index of each connected component is at t = 0; indices with NaN rotations
    (unsolved) get NaN translations.
    """
    i, j = edges.T
    m = len(edges)
    root = np.sqrt(np.asarray(weights, dtype=float))
    incidence = sp.coo_matrix((np.concatenate([-root, root]),
                               (np.tile(np.arange(m), 2), np.concatenate([i, j]))),
                              shape=(m, n)).tocsc()
    rhs = root[:, None] * np.einsum("mab,mb->ma", rotations[i], relative_translations)
    free = np.ones(n, bool)
    free[_references(n, edges)] = False
    t = _least_squares(incidence, rhs, free)
    t[~np.isfinite(rotations).all(axis=(1, 2))] = np.nan
    return t


# ---------------------------------------------------------------------- helpers
def _pose_graph(graph: gtsam.NonlinearFactorGraph) -> _PoseGraph:
    """Validate the factor types (pose between factors and priors, one d) and index them."""
    dims, pairs, prior_keys = set(), [], []
    for index in range(graph.size()):
        factor = graph.at(index)
        if factor is None:
            continue
        kind = type(factor)
        if kind not in _POSE_FACTORS:
            raise ValueError(
                f"factor {index} is a {kind.__name__}; a pose-graph initialization uses only "
                "BetweenFactorPose3 / PriorFactorPose3 (or the Pose2 ones): initialize from "
                "a graph of those and optimize your full graph from the result")
        d, prior = _POSE_FACTORS[kind]
        dims.add(d)
        if len(dims) > 1:
            raise ValueError(f"factor {index}: the graph mixes Pose2 and Pose3 factors")
        (prior_keys if prior else pairs).append(factor.keys())
    if not pairs:
        raise ValueError("the graph has no between factors")
    pairs = _signed_keys(pairs)
    prior_keys = _signed_keys(prior_keys).reshape(-1)
    keys = np.unique(np.concatenate([pairs.ravel(), prior_keys]))
    return _PoseGraph(dims.pop(), keys, np.searchsorted(keys, pairs),
                      np.searchsorted(keys, prior_keys))


def _signed_keys(keys: list) -> np.ndarray:
    """gtsam keys (unsigned 64-bit) as int64; ValueError beyond 2^63 - 1, as Problem's."""
    keys = np.array(keys, dtype=np.uint64)
    _check_int64(keys, "key")
    return keys.astype(np.int64)


def _references(n: int, edges: np.ndarray, anchored=()) -> np.ndarray:
    """The first index of each connected component of (n, edges) that holds no index of
    ``anchored``: where the gauge is fixed."""
    adjacency = sp.coo_matrix((np.ones(len(edges)), tuple(np.asarray(edges).T)), shape=(n, n))
    _, labels = connected_components(adjacency, directed=False)
    first = np.unique(labels, return_index=True)[1]
    return first[~np.isin(labels[first], labels[np.asarray(anchored, dtype=np.int64)])]


def _gauge(problem: Problem, R: np.ndarray, anchor: int | None) -> np.ndarray:
    """R_i -> G R_i per component: G = R_ref^T with ref its first index, or, in the component
    of the anchor, G = R_a^T with R_a the anchor's best rotation given the others."""
    _, labels = problem.components()
    first = np.unique(labels, return_index=True)[1]
    G = np.swapaxes(R[first[labels]], 1, 2)
    if anchor is not None:
        a = int(np.searchsorted(problem.keys, anchor))
        G[labels == labels[a]] = _anchor_rotation(problem, R, a).T
    return G @ R


def _anchor_rotation(problem: Problem, R: np.ndarray, a: int) -> np.ndarray:
    """argmin_{R_a} sum kappa ||R_k - R_a Rbar_k||^2 over the prior edges (a, k):
    R_a = Proj_SO(d)(sum kappa R_k Rbar_k^T) (Procrustes). At a critical point of the
    rotation problem this is the solver's R_a; otherwise it still meets a single prior
    exactly."""
    prior = problem.edges[:, 0] == a
    k = problem.edges[prior, 1]
    B = np.einsum("m,mab,mcb->ac", problem.weights[prior], R[k], problem.rotations[prior])
    return so.project_to_rotations(B[None])[0]


def _least_squares(A: sp.spmatrix, b: np.ndarray, free: np.ndarray, *, block: int = 0,
                   analysis=None) -> np.ndarray:
    """argmin ||A x - b|| over the ``free`` entries of x (the others are 0); b may have
    several columns.

    The normal equations H x = A^T b, with the fixed entries' rows and columns of H replaced
    by the identity (so x there is 0 and the free part is the restricted minimizer), are
    factored by the package's supernodal Cholesky (:func:`shonan_gtsam.factorization.cholesky`,
    ordered on its ``block`` x ``block`` graph, or with a shared ``analysis`` whose pattern
    contains H's): the translation system is a block graph Laplacian, whose factorization
    costs what one of the rotation problem's does. Should that factorization not complete
    (H only semidefinite), Eigen's simplicial LDL^T solves the restricted system instead.
    """
    x = np.zeros((A.shape[1],) + b.shape[1:])
    if not free.any():
        return x
    A = sp.csc_matrix(A)
    keep = free.astype(float)
    rhs = keep[:, None] * np.asarray(A.T @ b).reshape(A.shape[1], -1)
    gram = (A.T @ A).tocsr()
    H = (sp.diags(keep) @ gram @ sp.diags(keep) + sp.diags(1.0 - keep)).tocsc()
    factor = factorization.cholesky(H, block=0 if analysis is not None else block,
                                    analysis=analysis)
    if factor.positive_definite:
        solution = np.asarray(factor.solve(rhs))
    else:
        index = np.flatnonzero(free)
        restricted = H[index][:, index].tocsc()
        solution = np.zeros_like(rhs)
        solution[index] = _core.SparseLDLT(restricted).solve(rhs[index])
    solution[~free] = 0.0
    return solution.reshape(x.shape)


def _translations(graph: gtsam.NonlinearFactorGraph, structure: _PoseGraph, R: np.ndarray,
                  problem: Problem | None = None) -> np.ndarray:
    """World translations (n, d) minimizing the graph's cost at rotations R (module docstring).

    With the rotation ``problem`` of the graph (``Problem.from_graph``), the system is laid
    out on its nodes (the graph's keys and the virtual anchor, held at 0), whose node graph
    contains the translations' (the between edges; a prior only adds to its key's diagonal
    block), so it is factored with the problem's cached ``cholesky_analysis()``: no second
    ordering."""
    n, d = len(structure.keys), structure.d
    dim, translation = _TANGENT[d]
    A, b = _jacobian(graph.linearize(_pose_values(structure.keys, R, np.zeros((n, d)))),
                     np.full(n, dim))
    columns = (dim * np.arange(n)[:, None] + np.arange(dim)[translation]).ravel()
    # dv_k = R_k^T dt_k: right-multiply the translation columns by blockdiag(R_k^T).
    rows = (d * np.arange(n)[:, None, None] + np.arange(d)[None, :, None]).repeat(d, axis=2)
    to_world = sp.csc_matrix((np.swapaxes(R, 1, 2).ravel(),
                              (rows.ravel(), np.swapaxes(rows, 1, 2).ravel())), shape=(n * d,) * 2)
    A = (A[:, columns] @ to_world).tocoo()
    free = np.ones(n, bool)
    free[_references(n, structure.edges, structure.priors)] = False
    if problem is None:
        return _least_squares(A, b, np.repeat(free, d), block=d).reshape(n, d)
    own = np.searchsorted(problem.keys, structure.keys)    # graph index -> problem index
    place = own[:, None] * d + np.arange(d)                # (n, d) columns in the problem's
    A = sp.csc_matrix((A.data, (A.row, place.ravel()[A.col])), shape=(A.shape[0], problem.n * d))
    on_problem = np.zeros(problem.n, bool)
    on_problem[own] = free
    t = _least_squares(A, b, np.repeat(on_problem, d), analysis=problem.cholesky_analysis())
    return t.reshape(problem.n, d)[own]


def _pose_values(keys: np.ndarray, R: np.ndarray, t: np.ndarray) -> gtsam.Values:
    """``gtsam.Values`` of Pose3 (d = 3) or Pose2 (d = 2) under the keys."""
    values = gtsam.Values()
    if R.shape[-1] == 3:
        for key, Ri, ti in zip(keys, R, t):
            values.insert(int(key), gtsam.Pose3(gtsam.Rot3(Ri), ti))
    else:
        for key, Ri, ti in zip(keys, R, t):
            values.insert(int(key), gtsam.Pose2(ti[0], ti[1], np.arctan2(Ri[1, 0], Ri[0, 0])))
    return values
