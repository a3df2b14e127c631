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
W e). Its minimizer solves the normal equations of that quadratic, assembled directly
from the measurements: with R_e = R~_ij^T R_i^T R_j, omega = Log(R_e), B = V(omega)^-1
R~_ij^T R_i^T and c = V(omega)^-1 R~_ij^T t~_ij, the translation rows of the error are
B (t_j - t_i) - c, so the edge adds K = B^T Omega_tt B to the blocks (i, i), (j, j), -K to
(i, j), (j, i), and B^T (Omega_tt c - Omega_tR omega) to the right-hand side of j (minus it
to that of i); a prior is the same with R_i = I, t_i = 0 (e = Log(Tbar^-1 T_k)), and Pose2
the same with its Logmap's V(theta)^-1 (GTSAM's expmap charts; the tests check the solution
against GTSAM's own linearization). The system is a block graph Laplacian, dn x dn, on the
rotation problem's node graph: one supernodal Cholesky of :mod:`shonan_gtsam.factorization`
with the rotation solve's own symbolic analysis, so it costs about one of the rotation
solve's factorizations; nothing per edge in Python. Priors
anchor the translations of their component; a component without priors has t_ref = 0.

So the result is exact given the rotations: the rotations are certified for the rotation
averaging problem (chordal cost, kappa weights), not for the full pose-graph cost, which
GTSAM's optimizer then minimizes from this point.

**Certified poses** (``certify="poses"``). Instead of the rotations alone, the whole pose
graph is certified: :func:`shonan_gtsam.poses.solve_poses` returns the proven optimum of
SE-Sync's SE(d) objective sum kappa ||R_j - R_i R~_ij||^2 + tau ||t_j - t_i - R_i t~_ij||^2
(each noise model reduced to the isotropic kappa = d / (2 tr Sigma_rot), tau = d / tr Sigma_t,
:meth:`shonan_gtsam.poses.PoseProblem.from_graph`), rotations and translations together. It
is a different cost from GTSAM's (chordal, isotropic weights against geodesic, full
information), so GTSAM's optimizer still refines it; it is the certified optimum of a
pose-graph problem rather than of its rotations alone. The graph (priors joined through the
world key) must be connected, and its frame is that of the default: the world frame of the
priors, else the smallest key at the identity.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import gtsam
import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike
from scipy.sparse.csgraph import connected_components

from . import factorization, so
from .graph import Factors, check_gaussian, read_factors, unused_key
from .methods import solve
from .problem import Problem, _check_int64
from .result import Result

if TYPE_CHECKING:
    from .poses import PoseResult

#: What :func:`pose_initialization` certifies (``certify=``).
CERTIFY = ("rotations", "poses")

#: Factor classes a pose graph may hold.
_POSE_FACTORS = (
    gtsam.BetweenFactorPose3,
    gtsam.PriorFactorPose3,
    gtsam.BetweenFactorPose2,
    gtsam.PriorFactorPose2,
)
_HINT = (
    "a pose-graph initialization uses only BetweenFactorPose3 / PriorFactorPose3 (or the "
    "Pose2 ones): initialize from a graph of those and optimize your full graph from the "
    "result"
)
#: Translation and rotation entries of each pose type's tangent vector (GTSAM's order:
#: Pose3 [omega, v], Pose2 [x, y, theta]).
_TANGENT = {3: (slice(3, 6), slice(0, 3)), 2: (slice(0, 2), slice(2, 3))}


@dataclass
class PoseInitialization:
    """What :func:`pose_initialization` computed.

    Attributes
    ----------
    values : ``gtsam.Values`` of Pose3 / Pose2 under the graph's keys, in the gauge of the
        module docstring.
    result : the certificate of what was certified (``certify``). With ``"rotations"``, the
        rotation averaging :class:`Result` of ``Problem.from_graph(graph, reduction=...)``.
        When the graph has priors, its problem has one edge per prior from the virtual key
        ``anchor`` (``Problem.world``), which ``result.keys`` then includes and ``values``
        does not, and the rotations are in that world frame (R_anchor = I, as
        :func:`shonan_gtsam.solve` returns a graph's); without priors they are in the
        solver's gauge. With ``"poses"``, the :class:`shonan_gtsam.poses.PoseResult` of
        :func:`shonan_gtsam.poses.solve_poses` (its ``world_key`` is ``anchor``, in its
        ``keys`` as above; ``values`` is its ``values()``). Both have ``status``,
        ``certified``, ``cost``, ``lower_bound`` and ``suboptimality``, each of its own
        objective.
    anchor : that virtual key (an integer the graph does not use), or None without priors.
    timings : seconds of ``"rotations"`` (extraction and solve), ``"translations"`` and
        ``"total"``; with ``"poses"``, of ``"poses"`` (the graph's check and
        :func:`shonan_gtsam.poses.solve_poses`) and ``"total"``.
    certify : ``"rotations"`` or ``"poses"``, the choice that made it.
    """

    values: gtsam.Values
    result: Result | PoseResult
    anchor: int | None = None
    timings: dict = field(default_factory=dict)
    certify: str = "rotations"


@dataclass(frozen=True)
class _PoseGraph:
    """A validated pose graph: its factors (priors as rows (anchor, k)), the anchor key,
    its sorted keys, and each factor's ends as indices into keys (-1: the anchor)."""

    factors: Factors
    anchor: int
    keys: np.ndarray
    ends: np.ndarray

    @property
    def d(self) -> int:
        return self.factors.d

    @property
    def priors(self) -> np.ndarray:
        """Indices (into keys) of the prior factors' keys."""
        return self.ends[self.ends[:, 0] < 0, 1]

    @property
    def edges(self) -> np.ndarray:
        """(m_between, 2) indices of the between factors' keys."""
        return self.ends[self.ends[:, 0] >= 0]


def initialize_poses(
    graph: gtsam.NonlinearFactorGraph,
    *,
    method: str = "SL",
    reduction: str | None = "trace",
    certify: str = "rotations",
    **options,
) -> gtsam.Values:
    """Poses from certified rotations and the translations they leave (module docstring),
    or, with ``certify="poses"``, the certified optimum of the whole pose graph.

    ``graph`` holds ``BetweenFactorPose3`` and ``PriorFactorPose3`` factors (or the Pose2
    ones) with Gaussian noise models (isotropic, diagonal or full); robust models and other
    factors raise ``ValueError``. ``method`` and ``options`` (``rtol``, ``seed``, ...) go to
    :func:`shonan_gtsam.solve`; ``reduction`` to
    :func:`shonan_gtsam.graph.rotation_kappa` (None: reject anisotropic rotation noise).

    ``certify="poses"``: the poses of :func:`shonan_gtsam.poses.solve_poses` (SE-Sync's
    objective, rotations and translations certified together; the graph connected through
    its priors), ``options`` (``rtol``, ``atol``, ``p_max``, ``time_limit``,
    ``max_iterations``, ``seed``) going to it; ``method`` and ``reduction`` belong to the
    rotation solve and must keep their defaults (its reduction of the noise is SE-Sync's).

    Returns ``gtsam.Values`` of Pose3 / Pose2 under the graph's keys; use
    :func:`pose_initialization` for the certificate too.
    """
    return pose_initialization(
        graph, method=method, reduction=reduction, certify=certify, **options
    ).values


def pose_initialization(
    graph: gtsam.NonlinearFactorGraph,
    *,
    method: str = "SL",
    reduction: str | None = "trace",
    certify: str = "rotations",
    **options,
) -> PoseInitialization:
    """:func:`initialize_poses` with its certificate (the rotation :class:`Result`, or with
    ``certify="poses"`` the :class:`shonan_gtsam.poses.PoseResult`) and timings."""
    if certify not in CERTIFY:
        raise ValueError(f"certify must be one of {CERTIFY}, got {certify!r}")
    if certify == "poses":
        return _certified_poses(graph, method, reduction, options)
    start = time.perf_counter()
    structure = _pose_graph(graph)
    problem = Problem.from_factors(structure.factors, structure.anchor, reduction=reduction)
    result = solve(problem, method=method, **options)
    anchor = problem.world
    R = _gauge(problem, result.rotations, anchor)
    own = np.searchsorted(problem.keys, structure.keys)  # the graph's keys in the problem
    seconds_rotations = time.perf_counter() - start
    t = _translations(structure, R[own], problem)
    values = _pose_values(structure.keys, R[own], t)
    total = time.perf_counter() - start
    return PoseInitialization(
        values,
        result,
        anchor,
        {"rotations": seconds_rotations, "translations": total - seconds_rotations, "total": total},
    )


def _certified_poses(
    graph: gtsam.NonlinearFactorGraph, method: str, reduction: str | None, options: dict
) -> PoseInitialization:
    """``certify="poses"``: :func:`shonan_gtsam.poses.solve_poses` on the graph's pose
    factors (validated as the rotation path does, so errors name the factor the same way)."""
    from .poses import solve_poses  # poses imports this module

    if method != "SL" or reduction != "trace":
        raise ValueError(
            'certify="poses" solves SE-Sync\'s pose-graph problem, with its own '
            f"solver and noise reduction: method={method!r} and "
            f'reduction={reduction!r} apply to certify="rotations" only'
        )
    start = time.perf_counter()
    _pose_graph(graph)
    result = solve_poses(graph, **options)
    mark = time.perf_counter()
    values = result.values()
    total = time.perf_counter() - start
    return PoseInitialization(
        values, result, result.world_key, {"poses": mark - start, "total": total}, certify="poses"
    )


def poses_from_rotations(
    graph: gtsam.NonlinearFactorGraph, rotations: gtsam.Values
) -> gtsam.Values:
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
    return _pose_values(structure.keys, R, _translations(structure, R))


def solve_translations(
    n: int,
    edges: np.ndarray,
    rotations: np.ndarray,
    relative_translations: np.ndarray,
    weights: np.ndarray,
) -> np.ndarray:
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
    incidence = sp.coo_matrix(
        (np.concatenate([-root, root]), (np.tile(np.arange(m), 2), np.concatenate([i, j]))),
        shape=(m, n),
    ).tocsc()
    rhs = root[:, None] * np.einsum("mab,mb->ma", rotations[i], relative_translations)
    free = np.ones(n, bool)
    free[_references(n, edges)] = False
    t = _least_squares(incidence, rhs, free)
    t[~np.isfinite(rotations).all(axis=(1, 2))] = np.nan
    return t


# ---------------------------------------------------------------------- helpers
def _pose_graph(graph: gtsam.NonlinearFactorGraph) -> _PoseGraph:
    """Read the factors (pose between factors and priors, one d, Gaussian noise) and index
    their keys."""
    anchor = unused_key(_signed_keys(graph.keyVector()))
    factors = read_factors(graph, anchor, kinds=_POSE_FACTORS, hint=_HINT)
    for model, k in zip(factors.models, np.unique(factors.model, return_index=True)[1]):
        check_gaussian(model, factors.where(int(k)))
    keys = _signed_keys(factors.keys)
    prior = factors.prior
    own = np.unique(np.concatenate([keys[~prior].ravel(), keys[prior, 1]]))
    ends = np.searchsorted(own, keys)
    ends[prior, 0] = -1
    return _PoseGraph(factors, anchor, own, ends)


def _signed_keys(keys: ArrayLike) -> np.ndarray:
    """gtsam keys (unsigned 64-bit) as int64; ValueError beyond 2^63 - 1, as Problem's."""
    unsigned = np.array(keys, dtype=np.uint64)
    _check_int64(unsigned, "key")
    return unsigned.astype(np.int64)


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


def _least_squares(
    A: sp.spmatrix, b: np.ndarray, free: np.ndarray, *, block: int = 0, analysis=None
) -> np.ndarray:
    """argmin ||A x - b|| over the ``free`` entries of x (the others are 0); b may have
    several columns: :func:`_solve_normal` of H = A^T A, A^T b."""
    A = sp.csc_matrix(A)
    rhs = np.asarray(A.T @ b).reshape(A.shape[1], *np.shape(b)[1:])
    return _solve_normal((A.T @ A).tocsc(), rhs, free, block=block, analysis=analysis)


def _solve_normal(
    H: sp.spmatrix, rhs: np.ndarray, free: np.ndarray, *, block: int = 0, analysis=None
) -> np.ndarray:
    """argmin 0.5 x^T H x - rhs^T x over the ``free`` entries of x (the others are 0), H
    symmetric positive semidefinite; rhs may have several columns.

    H's fixed rows and columns are replaced by the identity (so x there is 0 and the free
    part is the restricted minimizer), and the system is factored by the package's
    supernodal Cholesky (:func:`shonan_gtsam.factorization.cholesky`, ordered on its
    ``block`` x ``block`` graph, or with a shared ``analysis`` whose pattern contains H's):
    the translation system is a block graph Laplacian, whose factorization costs what one of
    the rotation problem's does. Should that factorization not complete (H only
    semidefinite), Eigen's simplicial LDL^T (:func:`shonan_gtsam.factorization.ldlt`) solves
    the restricted system instead.
    """
    x = np.zeros(rhs.shape)
    if not free.any():
        return x
    keep = free.astype(float)
    rhs = keep[:, None] * rhs.reshape(len(keep), -1)
    H = (sp.diags(keep) @ sp.csc_matrix(H) @ sp.diags(keep) + sp.diags(1.0 - keep)).tocsc()
    factor = factorization.cholesky(
        H, block=0 if analysis is not None else block, analysis=analysis
    )
    if factor.positive_definite:
        solution = np.asarray(factor.solve(rhs))
    else:
        index = np.flatnonzero(free)
        restricted = H[index][:, index].tocsc()
        solution = np.zeros_like(rhs)
        solution[index] = factorization.ldlt(restricted).solve(rhs[index])
    solution[~free] = 0.0
    return solution.reshape(x.shape)


def _translations(
    structure: _PoseGraph, R: np.ndarray, problem: Problem | None = None
) -> np.ndarray:
    """World translations (n, d) minimizing the graph's cost at rotations R (n, d, d) of its
    keys (module docstring).

    With the rotation ``problem`` of the graph (:meth:`Problem.from_factors`), the system is
    factored with the symbolic analysis the rotation solve used: its proof core's where that
    core holds every key of the graph (the pendant anchor of a prior left out), else the
    problem's own, the system laid out on the problem's nodes (the anchor held at 0). Both
    node graphs contain the translations' (the between edges; a prior adds to its key's
    diagonal block only): no second ordering."""
    n, d = len(structure.keys), structure.d
    K, h = _edge_systems(structure, R)
    free = np.ones(n, bool)
    free[_references(n, structure.edges, structure.priors)] = False
    if problem is None:
        return _solve_normal(
            *_assemble(structure.ends, K, h, np.arange(n), n), np.repeat(free, d), block=d
        ).reshape(n, d)
    own = np.searchsorted(problem.keys, structure.keys)  # graph index -> problem index
    core = problem.proof_core
    if core is not None and np.array_equal(core[0], own):
        place, size, analysis = np.arange(n), n, core[1].cholesky_analysis()
    else:
        place, size, analysis = own, problem.n, problem.cholesky_analysis()
    on_system = np.zeros(size, bool)
    on_system[place] = free
    t = _solve_normal(
        *_assemble(structure.ends, K, h, place, size), np.repeat(on_system, d), analysis=analysis
    )
    return t.reshape(size, d)[place]


def _edge_systems(structure: _PoseGraph, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per factor, (K (m, d, d), h (m, d)): its translation cost is
    0.5 (t_j - t_i)^T K (t_j - t_i) - h^T (t_j - t_i) + const (module docstring), with
    t_i = 0 and R_i = I for a prior."""
    factors, d = structure.factors, structure.d
    translation, rotation = _TANGENT[d]
    i, j = structure.ends.T
    Ri = np.where((i < 0)[:, None, None], np.eye(d), R[np.maximum(i, 0)])
    Rm, tm = factors.measured[:, :d, :d], factors.measured[:, :d, d]
    RmT_RiT = np.einsum("mba,mcb->mac", Rm, Ri)  # R~^T R_i^T
    omega, V_inv = _log_and_inverse_jacobian(RmT_RiT @ R[j])
    B = V_inv @ RmT_RiT
    c = np.einsum("mab,mcb,mc->ma", V_inv, Rm, tm)  # V^-1 R~^T t~
    information = np.array([model.information() for model in factors.models])
    Ott = information[:, translation, translation][factors.model]
    OtR = information[:, translation, rotation][factors.model]
    K = np.einsum("mba,mbc,mcd->mad", B, Ott, B)
    K = 0.5 * (K + np.swapaxes(K, 1, 2))
    g = np.einsum("mab,mb->ma", Ott, c) - np.einsum("mab,mb->ma", OtR, omega)
    return K, np.einsum("mba,mb->ma", B, g)


def _log_and_inverse_jacobian(E: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(omega, V(omega)^-1) of GTSAM's Pose Logmap for rotations E (m, d, d): the
    translation part of Logmap((E, u)) is V^-1 u.

    d = 3: omega = Log(E) (m, 3), V the left Jacobian of SO(3):
    V^-1 = I - [omega]/2 + (1 - (theta/2) cot(theta/2)) / theta^2 [omega]^2.
    d = 2: omega = (theta,), V = (sin theta / theta) I + ((1 - cos theta) / theta) J with J
    the rotation by pi/2, so V^-1 = (theta/2) cot(theta/2) I - (theta/2) J (GTSAM's
    Pose2::Logmap computes the same from cos theta - 1, to about 1e-8 near 0).
    """
    d = E.shape[-1]
    if d == 2:
        theta = np.arctan2(E[:, 1, 0], E[:, 0, 0])
        return theta[:, None], (
            _half_cot(theta)[:, None, None] * np.eye(2)
            - 0.5 * theta[:, None, None] * np.array([[0.0, -1.0], [1.0, 0.0]])
        )
    omega = _so3_log(E)
    theta = np.linalg.norm(omega, axis=1)
    W = _skew(omega)
    small = theta < 1e-4
    coefficient = np.where(
        small,
        1.0 / 12.0 + theta**2 / 720.0,
        (1.0 - _half_cot(theta)) / np.where(small, 1.0, theta) ** 2,
    )
    return omega, np.eye(3) - 0.5 * W + coefficient[:, None, None] * (W @ W)


def _half_cot(theta: np.ndarray) -> np.ndarray:
    """(theta/2) cot(theta/2), 1 at theta = 0 (series below 1e-4)."""
    half = 0.5 * theta
    small = np.abs(theta) < 1e-4
    safe = np.where(small, 1.0, half)
    return np.where(small, 1.0 - theta**2 / 12.0, safe * np.cos(safe) / np.sin(safe))


def _skew(omega: np.ndarray) -> np.ndarray:
    """[omega] (m, 3, 3), [omega] v = omega x v."""
    x, y, z = omega.T
    zero = np.zeros_like(x)
    return np.stack(
        [np.stack([zero, -z, y], -1), np.stack([z, zero, -x], -1), np.stack([-y, x, zero], -1)], -2
    )


def _so3_log(E: np.ndarray) -> np.ndarray:
    """Log of rotations E (m, 3, 3) as vectors omega (m, 3), theta = |omega| in [0, pi].

    With v = vee(E - E^T) / 2 = sin(theta) a and cos(theta) = (tr E - 1) / 2: omega =
    (theta / sin theta) v for theta <= pi/2; beyond, the axis a is the normalised largest
    column of sym(E) - cos(theta) I = (1 - cos theta) a a^T, signed to agree with v
    (accurate near pi, where v vanishes).
    """
    v = 0.5 * np.stack(
        [E[:, 2, 1] - E[:, 1, 2], E[:, 0, 2] - E[:, 2, 0], E[:, 1, 0] - E[:, 0, 1]], -1
    )
    s = np.linalg.norm(v, axis=1)
    c = np.clip(0.5 * (np.trace(E, axis1=1, axis2=2) - 1.0), -1.0, 1.0)
    theta = np.arctan2(s, c)
    tiny = s < 1e-8
    ratio = np.where(tiny, 1.0 + s**2 / 6.0, theta / np.where(tiny, 1.0, s))
    omega = ratio[:, None] * v
    wide = c < 0.0
    if wide.any():
        S = 0.5 * (E[wide] + np.swapaxes(E[wide], 1, 2)) - c[wide, None, None] * np.eye(3)
        column = np.argmax(np.diagonal(S, axis1=1, axis2=2), axis=1)
        a = S[np.arange(len(S)), :, column]
        a /= np.linalg.norm(a, axis=1)[:, None]
        sign = np.where(np.einsum("ma,ma->m", a, v[wide]) < 0.0, -1.0, 1.0)
        omega[wide] = (sign * theta[wide])[:, None] * a
    return omega


def _assemble(
    ends: np.ndarray, K: np.ndarray, h: np.ndarray, place: np.ndarray, size: int
) -> tuple[sp.csc_matrix, np.ndarray]:
    """(H (size d x size d), rhs (size d,)) of the summed factor systems: K at the blocks
    (i, i) and (j, j), -K at (i, j) and (j, i), h at j and -h at i, with the graph's node k
    at system node place[k]; a prior's i (-1) is the fixed anchor (t = 0) and adds nothing."""
    d = K.shape[-1]
    i, j = ends.T
    between = i >= 0
    pi, pj = place[np.maximum(i, 0)], place[j]
    a = np.arange(d)

    def block(u, v, values):
        rows = (d * u[:, None, None] + a[None, :, None]).repeat(d, axis=2)
        cols = (d * v[:, None, None] + a[None, None, :]).repeat(d, axis=1)
        return rows.ravel(), cols.ravel(), values.ravel()

    parts = [
        block(pj, pj, K),
        block(pi[between], pi[between], K[between]),
        block(pi[between], pj[between], -K[between]),
        block(pj[between], pi[between], -np.swapaxes(K[between], 1, 2)),
    ]
    rows, cols, values = (np.concatenate(x) for x in zip(*parts))
    H = sp.coo_matrix((values, (rows, cols)), shape=(size * d,) * 2).tocsc()
    rhs = np.zeros((size, d))
    np.add.at(rhs, pj, h)
    np.add.at(rhs, pi[between], -h[between])
    return H, rhs.ravel()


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
