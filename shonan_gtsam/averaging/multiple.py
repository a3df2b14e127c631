"""Multiple rotation averaging (Hartley et al. 2013, Sec. 7) on a :class:`Problem`, each method
returning the same certified :class:`Result` as the Shonan solvers (``solve(problem,
method=...)`` with ``"govindu"``, ``"chordal-linear"``, ``"block-jacobi"``, ``"l1-weiszfeld"``).

Convention, converted here at the boundary: the paper's measurements satisfy
R_ij R_i = R_j, i.e. R_ij ~ R_j R_i^T, while a Problem holds R_ij ~ R_i^T R_j. With the paper's
unknowns P_i = R_i^T and measurements M_ij = R_ij^T (quaternions: conjugates), M_ij P_i = P_j
is exactly our R_j = R_i R_ij; the algorithms run on (P, M) as written in the paper and the
results are transposed back. Costs are bi-invariant, so d(M_ij, P_j P_i^T) = d(R_ij, R_i^T R_j)
and the Result's cost is ours, f = sum kappa ||R_j - R_i R_ij||_F^2 (the chordal L2 cost of
Sec. 7.2). Weights kappa weight the equations (Govindu: by sqrt(kappa)) and the means.

The quaternion methods need SO(3) and a connected graph (ValueError otherwise);
``chordal_linear`` takes any d.
"""

from __future__ import annotations

import time
import warnings

import numpy as np
import scipy.sparse as sp

from .. import _core, so
from ..certificate import certify_rotations
from ..initialization import lowest_eigenvectors, spectral_init
from ..problem import Problem
from ..result import Result
from . import inputs, quaternion
from .single import core_algorithm, core_metric, distances

#: The sweeps of :func:`block_jacobi` and :func:`l1_weiszfeld` by default.
MAX_SWEEPS = 5000


def _paper_measurements(problem: Problem, method: str) -> np.ndarray:
    """Quaternions (m, 4) of M_ij = R_ij^T with non-negative real part (Sec. 7.1.2 step 1)."""
    if problem.d != 3:
        raise ValueError(f"{method} averages SO(3) rotations (quaternions), got d = {problem.d}")
    if problem.components()[0] != 1:
        raise ValueError(f"{method} needs a connected graph; solve each component on its own")
    return quaternion.upper(quaternion.conjugate(quaternion.from_rotations(problem.rotations)))


def _ours(p: np.ndarray) -> np.ndarray:
    """Our rotations R_i = P_i^T from the paper's quaternions p_i (n, 4)."""
    return quaternion.to_rotations(quaternion.conjugate(p))


def _paper_start(problem: Problem, init) -> np.ndarray:
    """The paper's P_i = R_i^T as quaternions from our rotations ``init`` (n, 3, 3)."""
    R = inputs.rotations(init, "init")
    if len(R) != problem.n:
        raise ValueError(f"init must hold {problem.n} rotations, got {len(R)}")
    return quaternion.conjugate(quaternion.from_rotations(R))


def _edges(problem: Problem) -> np.ndarray:
    return np.ascontiguousarray(problem.edges, dtype=np.int64)


def _tree(problem: Problem, m: np.ndarray) -> np.ndarray:
    """Spanning-tree propagation P_j = M_ij P_i from the node with most neighbours."""
    return _core.averaging.propagate(problem.n, _edges(problem), m)


def spanning_tree_rotations(
    problem: Problem, method: str = "the spanning-tree start"
) -> np.ndarray:
    """Rotations (n, 3, 3) propagated along a spanning tree from the node with most
    neighbours (Sec. 7.1.2, :func:`_tree`), in our convention; ``method`` names the caller
    in the error for a non-3D or disconnected problem."""
    return _ours(_tree(problem, _paper_measurements(problem, method)))


def quaternion_system(problem: Problem, *, signs: bool = True) -> sp.csr_matrix:
    """Govindu's system M r = 0 (4m x 4n, eq. 25-27): the rows of edge e = (i, j) are
    sqrt(kappa_e) (M_ij^x r_i - eps_ij r_j), M_ij^x the left multiplication by M_ij's quaternion
    (eq. 26). ``signs``: eps from the spanning tree of Sec. 7.1.2 (steps 2-4); False gives
    eps = +1 on every edge, the unsigned system the paper refutes (Sec. 7.1.1 example)."""
    m = _paper_measurements(problem, "Govindu's method")
    i, j = problem.edges.T
    eps = np.ones(problem.m)
    if signs:
        p = _tree(problem, m)
        predicted = np.einsum("eab,eb->ea", quaternion.left_matrix(m), p[i])
        eps = np.where(np.einsum("ea,ea->e", predicted, p[j]) >= 0, 1.0, -1.0)
    root = np.sqrt(problem.weights)
    blocks = np.concatenate(
        [root[:, None, None] * quaternion.left_matrix(m), -(root * eps)[:, None, None] * np.eye(4)]
    )
    rows = np.tile(np.arange(problem.m), 2)
    cols = np.concatenate([i, j])
    r = (4 * rows[:, None, None] + np.arange(4)[None, :, None]).repeat(4, axis=2)
    c = (4 * cols[:, None, None] + np.arange(4)[None, None, :]).repeat(4, axis=1)
    return sp.csr_matrix(
        (blocks.ravel(), (r.ravel(), c.ravel())), shape=(4 * problem.m, 4 * problem.n)
    )


def govindu(
    problem: Problem, *, signs: bool = True, rtol: float = 1e-6, atol: float = 1e-14
) -> Result:
    """Govindu's quaternion method (Sec. 7.1.2): the least-squares null vector of
    :func:`quaternion_system` (the eigenvector of the smallest eigenvalue of M^T M), each
    4-block normalized. ``signs=False`` solves the unsigned equations (24) instead.
    Not optimal under any metric (Sec. 7.1, point 2): the norm is fixed on the whole vector."""
    start = time.perf_counter()
    M = quaternion_system(problem, signs=signs)
    p = lowest_eigenvectors((M.T @ M).tocsc(), 1)[:, 0].reshape(problem.n, 4)
    R = _ours(p / np.linalg.norm(p, axis=1, keepdims=True))
    return certify_rotations(
        problem,
        R,
        "govindu" if signs else "govindu (unsigned)",
        rtol=rtol,
        atol=atol,
        seconds=time.perf_counter() - start,
    )


def chordal_linear(problem: Problem, *, rtol: float = 1e-6, atol: float = 1e-14) -> Result:
    """Chordal linear averaging (Martinec and Pajdla, Sec. 7.2): minimize
    sum kappa ||R_i R_ij - R_j||_F^2 over unconstrained d x d blocks by SVD, then project each
    block to SO(d). The least-squares solution is spanned by the d eigenvectors of the
    connection Laplacian with the smallest eigenvalues, which is this package's spectral
    initialization (:func:`shonan_gtsam.initialization.spectral_init`; here converged to
    1e-10 in double, not to a start's accuracy): any d."""
    start = time.perf_counter()
    R = spectral_init(problem, tol=1e-10, precision="double")
    return certify_rotations(
        problem, R, "chordal-linear", rtol=rtol, atol=atol, seconds=time.perf_counter() - start
    )


def block_jacobi(
    problem: Problem,
    *,
    metric: str = "chordal",
    order: int = 2,
    algorithm: str | None = None,
    init=None,
    tol: float = 1e-7,
    max_iterations: int | None = None,
    inner_tol: float = 1e-12,
    inner_max_iterations: int = 100,
    rtol: float = 1e-6,
    atol: float = 1e-14,
    max_sweeps: int | None = None,
) -> Result:
    """Alg. 5: sweeps setting each R_j in turn to the ``metric`` L``order`` mean
    (:func:`shonan_gtsam.averaging.mean` with ``algorithm``, warm-started at R_j, to
    ``inner_tol``) of its neighbours' estimates R_i R_ij (weights kappa), until no rotation
    moves by ``tol`` radians in a sweep or ``max_iterations`` sweeps (None: :data:`MAX_SWEEPS`;
    ``max_sweeps``, its former name, is still accepted with a DeprecationWarning).
    The default chordal L2 mean makes each step the exact minimization of our cost f over
    R_j (block coordinate descent).
    ``init``: rotations (n, 3, 3) in our convention, or None for the spanning-tree propagation
    from the node with most neighbours. Each step lowers the inner cost; no convergence to a
    global (or even local) minimum is claimed (Sec. 7.4). ``levels[0].iterations`` counts
    the sweeps."""
    start = time.perf_counter()
    m = _paper_measurements(problem, "block-Jacobi averaging")
    _, algo = core_algorithm(metric, order, algorithm)
    p0 = _tree(problem, m) if init is None else _paper_start(problem, init)
    p, sweeps, _ = _core.averaging.block_jacobi(
        problem.n,
        _edges(problem),
        m,
        problem.weights,
        p0,
        core_metric(metric),
        order,
        algo,
        inner_tol,
        inner_max_iterations,
        tol,
        _sweeps(max_iterations, max_sweeps),
    )
    return certify_rotations(
        problem,
        _ours(p),
        "block-jacobi",
        rtol=rtol,
        atol=atol,
        seconds=time.perf_counter() - start,
        iterations=int(sweeps),
    )


def l1_weiszfeld(
    problem: Problem,
    *,
    init=None,
    tol: float = 1e-7,
    max_iterations: int | None = None,
    rtol: float = 1e-6,
    atol: float = 1e-14,
    max_sweeps: int | None = None,
) -> Result:
    """L1 averaging by Weiszfeld sweeps (Sec. 7.5): spanning-tree initialization from the node
    with most neighbours (or ``init``, our convention), then sweeps of one weighted Weiszfeld
    step (Sec. 5.4.1) per node on its neighbours' estimates, new values used at once, until no
    rotation moves by ``tol`` radians in a sweep or ``max_iterations`` sweeps
    (None: :data:`MAX_SWEEPS`; ``max_sweeps``, its former name, is still accepted with a
    DeprecationWarning). It lowers
    sum kappa d_angle(R_ij, R_i^T R_j) (:func:`multiple_cost` with order 1), not f."""
    start = time.perf_counter()
    m = _paper_measurements(problem, "L1 Weiszfeld averaging")
    p0 = _tree(problem, m) if init is None else _paper_start(problem, init)
    p, sweeps, _ = _core.averaging.weiszfeld_sweeps(
        problem.n, _edges(problem), m, problem.weights, p0, tol, _sweeps(max_iterations, max_sweeps)
    )
    return certify_rotations(
        problem,
        _ours(p),
        "l1-weiszfeld",
        rtol=rtol,
        atol=atol,
        seconds=time.perf_counter() - start,
        iterations=int(sweeps),
    )


def _sweeps(max_iterations: int | None, max_sweeps: int | None) -> int:
    """The sweep limit: ``max_iterations``, else ``max_sweeps`` (the former keyword, with a
    DeprecationWarning blamed on the sweeping function's caller), else :data:`MAX_SWEEPS`;
    TypeError when both are given."""
    if max_sweeps is None:
        return MAX_SWEEPS if max_iterations is None else max_iterations
    if max_iterations is not None:
        raise TypeError("give max_iterations or its former name max_sweeps, not both")
    warnings.warn("max_sweeps=... is now max_iterations=...", DeprecationWarning, stacklevel=3)
    return max_sweeps


def multiple_cost(problem: Problem, R, *, metric: str = "geodesic", order: int = 2) -> float:
    """sum kappa d(R_ij, R_i^T R_j)^order (eq. 28, weighted) of rotations R (n, 3, 3)."""
    R = inputs.rotations(R)
    i, j = problem.edges.T
    relative = np.swapaxes(R[i], 1, 2) @ R[j] @ np.swapaxes(problem.rotations, 1, 2)
    d = distances(relative, np.eye(3), metric=metric)
    return float(problem.weights @ d**order)


def align(R, reference) -> np.ndarray:
    """R (n, d, d) moved by the gauge G R_i that best matches ``reference`` (chordally): G is
    the nearest rotation to sum_i reference_i R_i^T."""
    R, reference = np.asarray(R, dtype=float), np.asarray(reference, dtype=float)
    G = so.project_to_rotations(np.einsum("iab,icb->ac", reference, R))
    return G @ R
