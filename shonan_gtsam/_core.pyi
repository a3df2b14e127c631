"""Compiled kernels of shonan_gtsam (Eigen only; see cpp/)."""

import enum
from typing import Annotated, overload

import numpy
import scipy.sparse
from numpy.typing import NDArray

def l1_residuals(
    edges: Annotated[
        NDArray[numpy.int64], dict(shape=(None, 2), order="C", device="cpu", writable=False)
    ],
    measured: Annotated[
        NDArray[numpy.float64], dict(shape=(None, 4), order="C", device="cpu", writable=False)
    ],
    q: Annotated[
        NDArray[numpy.float64], dict(shape=(None, 4), order="C", device="cpu", writable=False)
    ],
    kappa: Annotated[
        NDArray[numpy.float64], dict(shape=(None,), order="C", device="cpu", writable=False)
    ],
    delta: float,
) -> tuple[
    Annotated[NDArray[numpy.float64], dict(order="C")],
    Annotated[NDArray[numpy.float64], dict(order="C")],
]:
    """
    The residual pass of one tangent-space L1 step (cpp/l1_step.hpp): (w (m,), rhs (n, 3)) with b_e = log(q_i m_e q_j^*), w_e = kappa_e / max(|b_e|, delta), rhs = -A^T diag(w) b; quaternions (x, y, z, w).
    """

class DeadlineExceeded(TimeoutError):
    pass

class LevelSolver:
    """
    The level-p problem of the staircase (Shonan eq. 44-49) on the node graph of edges (m, 2) int64 in 0..n-1, measurements R (m, d, d) and weights kappa (m,): cost, the damped Gauss-Newton / Newton system of GTSAM's error 0.5 f (block-sparse, pattern and symbolic factorization built once) and its solution.
    """

    def __init__(
        self,
        edges: Annotated[
            NDArray[numpy.int64], dict(shape=(None, None), order="C", device="cpu", writable=False)
        ],
        R: Annotated[
            NDArray[numpy.float64],
            dict(shape=(None, None, None), order="C", device="cpu", writable=False),
        ],
        kappa: Annotated[
            NDArray[numpy.float64], dict(shape=(None,), order="C", device="cpu", writable=False)
        ],
        n: int,
        p: int,
        *,
        analysis: CholeskyAnalysis | None = None,
    ) -> None:
        """
        ``analysis``: a shared CholeskyAnalysis of the node graph (the problem's): itself where its blocks are the level's D x D, else its node ordering (no new ordering); its node count must be n.
        """

    @property
    def n(self) -> int: ...
    @property
    def p(self) -> int: ...
    @property
    def d(self) -> int: ...
    @property
    def tangent_dim(self) -> int:
        """D = p(p-1)/2."""

    @property
    def has_prior(self) -> bool: ...
    def set_prior(
        self,
        anchors: Annotated[
            NDArray[numpy.float64],
            dict(shape=(None, None, None), order="C", device="cpu", writable=False),
        ],
        beta: float,
    ) -> None:
        """
        Karcher-mean prior beta ||sum_i c(A_i^T Q_i)||^2 (c: gtsam.SOn's Cayley chart) anchored at A (n, p, p); beta = 0 removes it.
        """

    def cost(
        self,
        Q: Annotated[
            NDArray[numpy.float64],
            dict(shape=(None, None, None), order="C", device="cpu", writable=False),
        ],
    ) -> float:
        """
        f(Q) = sum kappa ||Q_j P - Q_i P R_ij||^2 (+ the prior's beta ||e||^2) for Q (n, p, p).
        """

    def linearize(
        self,
        Q: Annotated[
            NDArray[numpy.float64],
            dict(shape=(None, None, None), order="C", device="cpu", writable=False),
        ],
        newton: bool,
    ) -> None:
        """
        Assemble J^T W J (+ the exact second-order blocks when newton, + the prior's beta J_K^T J_K) and the gradient -J^T W e at Q.
        """

    def solve(self, lam: float) -> object:
        """
        The step delta (n, D) of the damped system (H + lam I) delta = g at the last linearization, or None when H + lam I is not positive definite.
        """

    @overload
    def solve_pcg(
        self,
        lam: float,
        rtol: float,
        max_iterations: int,
        preconditioner: Cholesky | None = None,
        scale: float = 1.0,
    ) -> tuple:
        """
        (status, delta, iterations): preconditioned CG on the system of ``solve`` from 0 until ||r|| <= rtol ||g||, preconditioned block-Jacobi or, given a positive definite Cholesky ``preconditioner`` F (Cholesky or SingleCholesky) of the system's size, by r -> scale F^-1 r; status 'converged', 'indefinite' (delta None: H + lam I is not positive definite) or 'not converged' (the last iterate).
        """

    @overload
    def solve_pcg(
        self,
        lam: float,
        rtol: float,
        max_iterations: int,
        preconditioner: SingleCholesky,
        scale: float = 1.0,
    ) -> tuple: ...
    @property
    def factor_flops(self) -> float:
        """Predicted multiply-adds of one factorization of the damped system."""

    @property
    def system_nonzeros(self) -> int:
        """Stored entries (lower triangle) of the damped system."""

    @property
    def solve_bytes(self) -> float:
        """
        Predicted peak bytes of one solve: the factorization's, from the symbolic analysis, plus Woodbury's dense blocks with a prior.
        """

    def hessian(self) -> scipy.sparse.csc_matrix[float]:
        """
        Lower triangle (n D, n D) of the last linearization's undamped system matrix.
        """

    def gradient(self) -> Annotated[NDArray[numpy.float64], dict(shape=(None,), order="C")]:
        """Right-hand side -J^T W e (n D,)."""

    def prior_factor(
        self,
    ) -> Annotated[NDArray[numpy.float64], dict(shape=(None, None), order="F")]:
        """U = sqrt(beta) J_K^T (n D, D) of the prior at the last linearization."""

def cayley_retract(
    Q: Annotated[
        NDArray[numpy.float64],
        dict(shape=(None, None, None), order="C", device="cpu", writable=False),
    ],
    xi: Annotated[
        NDArray[numpy.float64], dict(shape=(None, None), order="C", device="cpu", writable=False)
    ],
) -> Annotated[NDArray[numpy.float64], dict(order="C")]:
    """
    Q_k (I + X_k)(I - X_k)^{-1} with X_k = Hat(xi_k / 2): gtsam.SOn.retract per block.
    """

def weighted_backward_bound(
    factor: Cholesky,
    weight: Annotated[
        NDArray[numpy.float64], dict(shape=(None,), order="C", device="cpu", writable=False)
    ],
) -> float:
    """
    An upper bound on sum_ab w_a w_b |E_ab|, E = P A P^T - L L^T the residual of a positive definite Cholesky factor of A and w (N,) >= 0 weights on A's rows: sum_k c_k^2, c_k = sum_a |L_ak| w_perm(a) gamma_{r_a + 1}^(1/2) (cpp/pose_bound.hpp).
    """

class PoseLevelSolver:
    """
    Level p of SE-Sync's translation-explicit relaxation (shonan_gtsam.poses) on edges (m, 2) int64 in 0..n-1 with rotations R (m, d, d), translations t (m, d) and weights kappa, tau (m,): the cost F, the damped Gauss-Newton / Newton system of 0.5 F in blocks of D + p per node (St(d, p) tangent coordinates, then translations; pattern and symbolic factorization built once), its solution and the retraction.
    """

    def __init__(
        self,
        edges: Annotated[
            NDArray[numpy.int64], dict(shape=(None, None), order="C", device="cpu", writable=False)
        ],
        R: Annotated[
            NDArray[numpy.float64],
            dict(shape=(None, None, None), order="C", device="cpu", writable=False),
        ],
        t: Annotated[
            NDArray[numpy.float64],
            dict(shape=(None, None), order="C", device="cpu", writable=False),
        ],
        kappa: Annotated[
            NDArray[numpy.float64], dict(shape=(None,), order="C", device="cpu", writable=False)
        ],
        tau: Annotated[
            NDArray[numpy.float64], dict(shape=(None,), order="C", device="cpu", writable=False)
        ],
        n: int,
        p: int,
        *,
        analysis: CholeskyAnalysis | None = None,
    ) -> None:
        """
        ``analysis``: a shared CholeskyAnalysis of the node graph (the problem's): itself where its blocks are the level's (D + p) x (D + p), else its node ordering (no new ordering); its node count must be n.
        """

    @property
    def n(self) -> int: ...
    @property
    def p(self) -> int: ...
    @property
    def d(self) -> int: ...
    @property
    def tangent_dim(self) -> int:
        """D = d(d-1)/2 + (p-d) d, the St(d, p) coordinates per node."""

    @property
    def width(self) -> int:
        """D + p, the block size."""

    def cost(
        self,
        Q: Annotated[
            NDArray[numpy.float64],
            dict(shape=(None, None, None), order="C", device="cpu", writable=False),
        ],
        t: Annotated[
            NDArray[numpy.float64],
            dict(shape=(None, None), order="C", device="cpu", writable=False),
        ],
    ) -> float:
        """F(Q P, t) for Q (n, p, p) and t (n, p)."""

    def linearize(
        self,
        Q: Annotated[
            NDArray[numpy.float64],
            dict(shape=(None, None, None), order="C", device="cpu", writable=False),
        ],
        t: Annotated[
            NDArray[numpy.float64],
            dict(shape=(None, None), order="C", device="cpu", writable=False),
        ],
        newton: bool,
    ) -> None:
        """
        Assemble J^T W J (+ the exact second-order blocks when newton) and the gradient -J^T W e of 0.5 F at (Q, t).
        """

    def solve(self, lam: float) -> object:
        """
        The step delta (n, D + p) of (H + lam I) delta = g at the last linearization, or None when H + lam I is not positive definite.
        """

    def retract(
        self,
        Q: Annotated[
            NDArray[numpy.float64],
            dict(shape=(None, None, None), order="C", device="cpu", writable=False),
        ],
        t: Annotated[
            NDArray[numpy.float64],
            dict(shape=(None, None), order="C", device="cpu", writable=False),
        ],
        delta: Annotated[
            NDArray[numpy.float64],
            dict(shape=(None, None), order="C", device="cpu", writable=False),
        ],
    ) -> tuple:
        """
        (Q_i cay(sum_k x_ik G_k), t_i + dt_i) for delta (n, D + p) rows [x_i, dt_i].
        """

    @property
    def factor_flops(self) -> float:
        """Predicted multiply-adds of one factorization of the damped system."""

    @property
    def system_nonzeros(self) -> int:
        """Stored entries (lower triangle) of the damped system."""

    @property
    def solve_bytes(self) -> float:
        """Predicted peak bytes of one factorization, from the symbolic analysis."""

    def hessian(self) -> scipy.sparse.csc_matrix[float]:
        """
        Lower triangle (n (D + p), n (D + p)) of the last linearization's undamped system matrix.
        """

    def gradient(self) -> Annotated[NDArray[numpy.float64], dict(shape=(None,), order="C")]:
        """Right-hand side -J^T W e (n (D + p),)."""

class CholeskyAnalysis:
    """
    Symbolic analysis of a pattern (ordering, supernodes), shared by every Cholesky made from it; see cholesky_analysis.
    """

    @property
    def size(self) -> int: ...
    @property
    def block(self) -> int: ...
    @property
    def ordering(self) -> str: ...
    @property
    def nnz_L(self) -> int: ...
    @property
    def nnz_A(self) -> int:
        """Entries of the lower triangle of A."""

    @property
    def fill(self) -> float:
        """nnz(L) / nnz(lower triangle of A)."""

    @property
    def flops(self) -> float:
        """Predicted flops of one factorization."""

    @property
    def supernodes(self) -> int: ...
    @property
    def factor_bytes(self) -> float:
        """Bytes one numeric factor keeps (its dense supernodal panels)."""

    @property
    def factorization_bytes(self) -> float:
        """
        Predicted peak bytes of one factorization: the panels, the update matrices alive at once (postorder) and the permuted copy of A.
        """

def block_pattern(
    edges: Annotated[
        NDArray[numpy.int64], dict(shape=(None, None), order="C", device="cpu", writable=False)
    ],
    n: int,
    d: int,
) -> tuple:
    """
    (indptr, indices, data) of the CSC pattern (ones) of the node graph of ``edges`` (m, 2) on n nodes with full d x d blocks: every edge's (i, j) and (j, i), every node's (c, c); rows sorted within each column.
    """

def block_laplacian(
    edges: Annotated[
        NDArray[numpy.int64], dict(shape=(None, None), order="C", device="cpu", writable=False)
    ],
    rotations: Annotated[
        NDArray[numpy.float64],
        dict(shape=(None, None, None), order="C", device="cpu", writable=False),
    ],
    weights: Annotated[
        NDArray[numpy.float64], dict(shape=(None,), order="C", device="cpu", writable=False)
    ],
    n: int,
) -> tuple:
    """
    (indptr, indices, data) of the connection Laplacian (CSC, symmetric) on the pattern of block_pattern: L_ii = sum kappa I, L_ij = -kappa R_ij, L_ji = L_ij^T, with zeros stored where the blocks vanish.
    """

@overload
def diagonal_block_positions(
    indptr: Annotated[
        NDArray[numpy.int32], dict(shape=(None,), order="C", device="cpu", writable=False)
    ],
    indices: Annotated[
        NDArray[numpy.int32], dict(shape=(None,), order="C", device="cpu", writable=False)
    ],
    n: int,
    d: int,
) -> object: ...
@overload
def diagonal_block_positions(
    indptr: Annotated[
        NDArray[numpy.int64], dict(shape=(None,), order="C", device="cpu", writable=False)
    ],
    indices: Annotated[
        NDArray[numpy.int64], dict(shape=(None,), order="C", device="cpu", writable=False)
    ],
    n: int,
    d: int,
) -> object:
    """
    Positions (n, d, d) in a CSC matrix's data (order n d, rows sorted within each column) of its diagonal blocks' entries, [c, t, s] for (row c d + t, column c d + s); -1 where the pattern lacks one.
    """

def threads() -> int:
    """
    Threads the Cholesky's large fronts use: SHONAN_GTSAM_THREADS if set (an integer >= 1, else ValueError), otherwise the CPUs this process may run on.
    """

def cholesky_analysis(
    A: scipy.sparse.csc_matrix[float],
    *,
    block: int = 0,
    ordering: str = "auto",
    deadline: float = float("inf"),
    like: CholeskyAnalysis | None = None,
) -> CholeskyAnalysis:
    """
    Ordering and supernodal symbolic analysis of A's pattern (lower triangle), blocks of size `block` (0: detected); with ``like`` (an analysis of the same node graph, any block size) in its node ordering, none computed (``ordering`` unused). Signals are checked between its steps (not inside AMD or METIS); at ``deadline`` (time.perf_counter()) DeadlineExceeded is raised.
    """

class Cholesky:
    """
    Supernodal sparse Cholesky P A P^T = L L^T (lower triangle of A read); ordering on the node graph of block size `block` (0: detected), or those of a shared `analysis` (no re-ordering).
    """

    def __init__(
        self,
        A: scipy.sparse.csc_matrix[float],
        *,
        block: int = 0,
        ordering: str = "auto",
        analysis: CholeskyAnalysis | None = None,
        deadline: float = float("inf"),
    ) -> None:
        """
        Analyse (unless ``analysis`` is given) and factor A. Signals are checked every few ms of work (Ctrl-C raises KeyboardInterrupt); at ``deadline`` (a time.perf_counter() value) DeadlineExceeded (a TimeoutError) is raised.
        """

    @property
    def analysis(self) -> CholeskyAnalysis:
        """The shared symbolic analysis of this factor."""

    def factorize(
        self, A: scipy.sparse.csc_matrix[float], *, deadline: float = float("inf")
    ) -> None:
        """
        Refactor with new values; the pattern of A must lie within the analysed one. Interruptible as the constructor (a stopped factor is not positive definite).
        """

    @property
    def positive_definite(self) -> bool:
        """
        All pivots positive and finite (in double: A + E is positive definite, ||E||_2 <= error_bound).
        """

    @property
    def ok(self) -> bool:
        """Same as positive_definite."""

    @property
    def nnz_L(self) -> int: ...
    @property
    def nnz_A(self) -> int:
        """Entries of the lower triangle of A."""

    @property
    def fill(self) -> float:
        """nnz(L) / nnz(lower triangle of A)."""

    @property
    def block(self) -> int: ...
    @property
    def ordering(self) -> str: ...
    @property
    def supernodes(self) -> int: ...
    @property
    def permutation(self) -> Annotated[NDArray[numpy.int32], dict(shape=(None,), order="C")]:
        """perm with (P A P^T) = A[perm][:, perm]."""

    def solve(
        self,
        b: Annotated[
            NDArray[numpy.float64],
            dict(shape=(None, None), order="F", device="cpu", writable=False),
        ],
    ) -> Annotated[NDArray[numpy.float64], dict(order="F")]:
        """Solve A x = b for b of shape (n, k), in the factor's precision."""

    @property
    def error_bound(self) -> float:
        """
        Bound on ||E||_2 with L L^T = P A P^T + E (Demmel), for a proven factor.
        """

    def matrix_L(self) -> scipy.sparse.csc_matrix[float]:
        """L as a scipy CSC matrix."""

    def backward_bound(self) -> tuple[float, float]:
        """
        (s, r) with s >= sum_ab |E_ab| and r >= ||E||_1 for E = P A P^T - L L^T, A the matrix this factor was computed from: Higham's a-priori componentwise bound |E_ab| <= gamma_{min(r_a, r_b)+1} (|L| |L^T|)_ab (Thm 10.3, r_a the entries of row a of L), three passes over L (cpp/margin.hpp).
        """

    def residual_bound(
        self,
        A: scipy.sparse.csc_matrix[float],
        budget: float = 0.0,
        *,
        deadline: float = float("inf"),
    ) -> tuple[float, float]:
        """
        (s, r) with s >= sum_ab |E_ab| and r >= ||E||_1 >= ||E||_2 for E = P A P^T - L L^T (lower triangle of A read), rigorous: evaluated in compensated arithmetic, or in plain double when that bound stays below ``budget`` (cpp/margin.hpp). Interruptible as the factorization: Ctrl-C raises KeyboardInterrupt, ``deadline`` (a time.perf_counter() value) DeadlineExceeded.
        """

class SingleCholesky:
    """
    The supernodal Cholesky in single precision (float panels: half the memory and bandwidth) of the same double A and analysis, for preconditioners and shift-invert starts: no error bounds, it proves nothing.
    """

    def __init__(
        self,
        A: scipy.sparse.csc_matrix[float],
        *,
        block: int = 0,
        ordering: str = "auto",
        analysis: CholeskyAnalysis | None = None,
        deadline: float = float("inf"),
    ) -> None:
        """
        Analyse (unless ``analysis`` is given) and factor A. Signals are checked every few ms of work (Ctrl-C raises KeyboardInterrupt); at ``deadline`` (a time.perf_counter() value) DeadlineExceeded (a TimeoutError) is raised.
        """

    @property
    def analysis(self) -> CholeskyAnalysis:
        """The shared symbolic analysis of this factor."""

    def factorize(
        self, A: scipy.sparse.csc_matrix[float], *, deadline: float = float("inf")
    ) -> None:
        """
        Refactor with new values; the pattern of A must lie within the analysed one. Interruptible as the constructor (a stopped factor is not positive definite).
        """

    @property
    def positive_definite(self) -> bool:
        """
        All pivots positive and finite (in double: A + E is positive definite, ||E||_2 <= error_bound).
        """

    @property
    def ok(self) -> bool:
        """Same as positive_definite."""

    @property
    def nnz_L(self) -> int: ...
    @property
    def nnz_A(self) -> int:
        """Entries of the lower triangle of A."""

    @property
    def fill(self) -> float:
        """nnz(L) / nnz(lower triangle of A)."""

    @property
    def block(self) -> int: ...
    @property
    def ordering(self) -> str: ...
    @property
    def supernodes(self) -> int: ...
    @property
    def permutation(self) -> Annotated[NDArray[numpy.int32], dict(shape=(None,), order="C")]:
        """perm with (P A P^T) = A[perm][:, perm]."""

    def solve(
        self,
        b: Annotated[
            NDArray[numpy.float64],
            dict(shape=(None, None), order="F", device="cpu", writable=False),
        ],
    ) -> Annotated[NDArray[numpy.float64], dict(order="F")]:
        """Solve A x = b for b of shape (n, k), in the factor's precision."""

G2O_QUATERNION_TOLERANCE: float = 0.001

def parse_g2o(text: bytes) -> dict:
    """
    Read pose-graph text (bytes) into a dict: d, error_line and error ('' when every line
    parsed; the records before the malformed line are kept) and numpy arrays: edge_ids
    (m, 2), edge_line, edge_rotation (m, d, d), edge_translation (m, d), edge_information
    (m, k, k) in GTSAM order, edge_quaternion_norm (NaN without a quaternion),
    edge_has_information, vertex_id, vertex_line, vertex_rotation, vertex_translation,
    fix_id, fix_line. Signals are checked every 65536 lines: Ctrl-C raises
    KeyboardInterrupt within milliseconds.
    """

def quaternion_rotations(
    q: Annotated[
        NDArray[numpy.float64], dict(shape=(None, 4), order="C", device="cpu", writable=False)
    ],
) -> Annotated[NDArray[numpy.float64], dict(order="C")]:
    """
    Rotation matrices (n, 3, 3) of quaternions (n, 4) (x, y, z, w), each normalized first
    (the g2o reader's conversion); ValueError for a zero or non-finite quaternion.
    """

def rotation_precision(
    blocks: Annotated[
        NDArray[numpy.float64],
        dict(shape=(None, None, None), order="C", device="cpu", writable=False),
    ],
) -> Annotated[NDArray[numpy.float64], dict(order="C")]:
    """
    kappa = r / tr(A^-1) of each symmetric block A of (m, r, r), r = 1 or 3; NaN where A is
    not numerically positive definite (the reader's test of rotation information).
    """

def accurate_sum_of_products(
    x: Annotated[NDArray[numpy.float64], dict(shape=(None,), order="C")],
    y: Annotated[NDArray[numpy.float64], dict(shape=(None,), order="C")],
    z: Annotated[NDArray[numpy.float64], dict(shape=(None,), order="C")],
) -> tuple[float, float]:
    """
    (value, error): sum(x * y * z) in twice the working precision and a rigorous bound on |sum - value| (cpp/margin.hpp); error is inf when anything overflows.
    """

def residual_bound(
    A: scipy.sparse.csc_matrix[float],
    L: scipy.sparse.csc_matrix[float],
    D: Annotated[NDArray[numpy.float64], dict(shape=(None,), order="C")],
    unit_diagonal: bool,
    budget: float = 0.0,
) -> tuple[float, float]:
    """
    (s, r) with s >= sum_ab |E_ab| and r >= ||E||_1 for E = A - L D L^T (A symmetric by its lower triangle, L lower triangular CSC; unit_diagonal: L stores no diagonal).
    """

def so_generators(p: int) -> list[tuple[int, int]]:
    """
    (row, col) of the +1 entry of each so(p) generator, in GTSAM's Hat order.
    """

def polar_rotations3(
    M: Annotated[
        NDArray[numpy.float64],
        dict(shape=(None, None, None), order="C", device="cpu", writable=False),
    ],
) -> tuple:
    """
    (R (k, 3, 3), settled (k,) uint8): the Newton polar factor of each block where it settles (cpp/so.hpp: the nearest rotation for det M > 0), zeros where it does not.
    """

def so_hat(
    xi: Annotated[NDArray[numpy.float64], dict(shape=(None,), order="C")], p: int
) -> Annotated[NDArray[numpy.float64], dict(shape=(None, None), order="F")]:
    """Hat map of so(p) in GTSAM's basis."""

class LevelBuffers:
    """Error and Jacobian buffers shared by the Shonan factors of a level."""

class NumpyLevelBuffers(LevelBuffers):
    def __init__(
        self,
        p: int,
        d: int,
        e: Annotated[NDArray[numpy.float64], dict(shape=(None, None), order="F", device="cpu")],
        Hi: Annotated[NDArray[numpy.float64], dict(shape=(None, None), order="F", device="cpu")],
        Hj: Annotated[NDArray[numpy.float64], dict(shape=(None, None), order="F", device="cpu")],
    ) -> None:
        """
        Wrap Fortran-ordered float64 arrays e (p*d, 1), Hi and Hj (p*d, p(p-1)/2).
        """

class ShonanEdgeKernel:
    """Residual vec(Q_j P - Q_i P R_ij) of one edge and its Jacobians."""

    def __init__(
        self,
        Rij: Annotated[NDArray[numpy.float64], dict(shape=(None, None), order="F")],
        buffers: LevelBuffers,
    ) -> None: ...
    def error(
        self,
        Qi: Annotated[
            NDArray[numpy.float64],
            dict(shape=(None, None), order="F", device="cpu", writable=False),
        ],
        Qj: Annotated[
            NDArray[numpy.float64],
            dict(shape=(None, None), order="F", device="cpu", writable=False),
        ],
    ) -> None:
        """Write the error (Shonan eq. 44) into buffers.e."""

    def linearize(
        self,
        Qi: Annotated[
            NDArray[numpy.float64],
            dict(shape=(None, None), order="F", device="cpu", writable=False),
        ],
        Qj: Annotated[
            NDArray[numpy.float64],
            dict(shape=(None, None), order="F", device="cpu", writable=False),
        ],
    ) -> None:
        """Write the error and H_i, H_j (eq. 47-48) into buffers.e, .Hi, .Hj."""

    def linearize_at(
        self,
        QT: Annotated[
            NDArray[numpy.float64],
            dict(shape=(None, None, None), order="C", device="cpu", writable=False),
        ],
        i: int,
        j: int,
    ) -> None:
        """
        As linearize, with Q_i, Q_j taken from a stack QT (n, p, p) of transposed rotations (QT[k] row-major is Q_k column-major): one array argument instead of two.
        """

def cayley_local(
    A: Annotated[NDArray[numpy.float64], dict(shape=(None, None), order="F")], jacobian: bool = True
) -> tuple[
    Annotated[NDArray[numpy.float64], dict(shape=(None,), order="C")],
    Annotated[NDArray[numpy.float64], dict(shape=(None, None), order="F")],
]:
    """
    Cayley chart of SO(p) at I (as gtsam.SOn.Local) and its right-perturbation Jacobian.
    """

class SparseLDLT:
    """
    Sparse LDL^T of a symmetric matrix (lower triangle used), with inertia.
    """

    def __init__(self, A: scipy.sparse.csc_matrix[float]) -> None: ...
    @property
    def ok(self) -> bool:
        """False when a zero or non-finite pivot stopped the factorization."""

    @property
    def negative_pivots(self) -> int:
        """Number of non-positive pivots = number of eigenvalues <= 0."""

    @property
    def min_pivot(self) -> float: ...
    @property
    def error_bound(self) -> float:
        """
        Bound on ||E||_2 with L D L^T = P A P^T + E (Demmel), for positive pivots.
        """

    def residual_bound(
        self, A: scipy.sparse.csc_matrix[float], budget: float = 0.0
    ) -> tuple[float, float]:
        """
        (s, r) with s >= sum_ab |E_ab| and r >= ||E||_1 >= ||E||_2 for E = P A P^T - L D L^T (lower triangle of A read), rigorous: evaluated in compensated arithmetic, or in plain double when that bound stays below ``budget`` (cpp/margin.hpp).
        """

    def solve(
        self,
        b: Annotated[
            NDArray[numpy.float64],
            dict(shape=(None, None), order="F", device="cpu", writable=False),
        ],
    ) -> Annotated[NDArray[numpy.float64], dict(order="F")]:
        """Solve A x = b for b of shape (n, k)."""

def bcd_sweeps(
    Z: Annotated[NDArray[numpy.float64], dict(shape=(None, None), order="F", device="cpu")],
    start: Annotated[
        NDArray[numpy.int64], dict(shape=(None,), order="C", device="cpu", writable=False)
    ],
    neighbour: Annotated[
        NDArray[numpy.int64], dict(shape=(None,), order="C", device="cpu", writable=False)
    ],
    blocks: Annotated[
        NDArray[numpy.float64],
        dict(shape=(None, None, None), order="C", device="cpu", writable=False),
    ],
    sweeps: int,
    seconds: float = float("inf"),
) -> float:
    """
    Sweeps of the BCD block update on Z (dn, dn) Fortran-ordered, in place; returns tr(W Z). W in CSR blocks: node k's entries start[k]:start[k+1], neighbour j and the block W_jk (blocks[e] is W_jk^T row-major, i.e. W_jk column-major). No update starts once `seconds` have passed (<= 0: none; Z stays feasible).
    """

class averaging:
    """Hartley et al.'s rotation averaging on unit quaternions (x, y, z, w).

    At run time the submodule ``_core.averaging``, declared as a class because a stub module cannot have submodules.
    """

    class Metric(enum.Enum):
        geodesic = 0

        chordal = 1

        quaternion = 2

    class Algorithm(enum.Enum):
        manton = 0

        weiszfeld = 1

        gradient = 2

        svd = 3

        eigenvector = 4

        signed_sum = 5

    @staticmethod
    def quaternions(
        R: Annotated[
            NDArray[numpy.float64],
            dict(shape=(None, 3, 3), order="C", device="cpu", writable=False),
        ],
    ) -> Annotated[NDArray[numpy.float64], dict(shape=(None, 4), order="C")]:
        """Unit quaternions (n, 4) of rotation matrices (n, 3, 3)."""

    @staticmethod
    def mean(
        q: Annotated[
            NDArray[numpy.float64], dict(shape=(None, 4), order="C", device="cpu", writable=False)
        ],
        w: Annotated[
            NDArray[numpy.float64], dict(shape=(None,), order="C", device="cpu", writable=False)
        ],
        metric: Metric,
        order: int,
        algorithm: Algorithm,
        start: Annotated[NDArray[numpy.float64], dict(shape=(4), order="C")] | None,
        tol: float,
        max_iterations: int,
    ) -> tuple[Annotated[NDArray[numpy.float64], dict(shape=(4), order="C")], float, int, bool]:
        """
        Single rotation mean: (quaternion, cost sum w d^order, iterations, converged).
        """

    @staticmethod
    def cost(
        q: Annotated[
            NDArray[numpy.float64], dict(shape=(None, 4), order="C", device="cpu", writable=False)
        ],
        w: Annotated[
            NDArray[numpy.float64], dict(shape=(None,), order="C", device="cpu", writable=False)
        ],
        metric: Metric,
        order: int,
        s: Annotated[NDArray[numpy.float64], dict(shape=(4), order="C")],
    ) -> float:
        """sum_i w_i d(R_i, S)^order."""

    @staticmethod
    def best_sample(
        q: Annotated[
            NDArray[numpy.float64], dict(shape=(None, 4), order="C", device="cpu", writable=False)
        ],
        w: Annotated[
            NDArray[numpy.float64], dict(shape=(None,), order="C", device="cpu", writable=False)
        ],
        metric: Metric,
        order: int,
    ) -> int:
        """Index of the sample of least cost (Alg. 2 line 2; n^2 work)."""

    @staticmethod
    def conjugate_l1(
        r: Annotated[
            NDArray[numpy.float64], dict(shape=(None, 4), order="C", device="cpu", writable=False)
        ],
        l: Annotated[
            NDArray[numpy.float64], dict(shape=(None, 4), order="C", device="cpu", writable=False)
        ],
        w: Annotated[
            NDArray[numpy.float64], dict(shape=(None,), order="C", device="cpu", writable=False)
        ],
        s0: Annotated[NDArray[numpy.float64], dict(shape=(4), order="C")],
        tol: float,
        max_iterations: int,
    ) -> tuple[Annotated[NDArray[numpy.float64], dict(shape=(4), order="C")], int, bool]:
        """
        Alg. 4: S minimizing sum w d_angle(R_i S, S L_i): (quaternion, iterations, converged).
        """

    @staticmethod
    def propagate(
        n: int,
        edges: Annotated[
            NDArray[numpy.int64], dict(shape=(None, 2), order="C", device="cpu", writable=False)
        ],
        m: Annotated[
            NDArray[numpy.float64], dict(shape=(None, 4), order="C", device="cpu", writable=False)
        ],
    ) -> Annotated[NDArray[numpy.float64], dict(shape=(None, 4), order="C")]:
        """
        Spanning-tree propagation r_j = m_e r_i from the node with most neighbours.
        """

    @staticmethod
    def block_jacobi(
        n: int,
        edges: Annotated[
            NDArray[numpy.int64], dict(shape=(None, 2), order="C", device="cpu", writable=False)
        ],
        m: Annotated[
            NDArray[numpy.float64], dict(shape=(None, 4), order="C", device="cpu", writable=False)
        ],
        kappa: Annotated[
            NDArray[numpy.float64], dict(shape=(None,), order="C", device="cpu", writable=False)
        ],
        start: Annotated[
            NDArray[numpy.float64], dict(shape=(None, 4), order="C", device="cpu", writable=False)
        ],
        metric: Metric,
        order: int,
        algorithm: Algorithm,
        inner_tol: float,
        inner_max_iterations: int,
        tol: float,
        max_sweeps: int,
    ) -> tuple[Annotated[NDArray[numpy.float64], dict(shape=(None, 4), order="C")], int, bool]:
        """
        Alg. 5 sweeps, each node set to the mean of its neighbours' estimates: (r, sweeps, converged).
        """

    @staticmethod
    def weiszfeld_sweeps(
        n: int,
        edges: Annotated[
            NDArray[numpy.int64], dict(shape=(None, 2), order="C", device="cpu", writable=False)
        ],
        m: Annotated[
            NDArray[numpy.float64], dict(shape=(None, 4), order="C", device="cpu", writable=False)
        ],
        kappa: Annotated[
            NDArray[numpy.float64], dict(shape=(None,), order="C", device="cpu", writable=False)
        ],
        start: Annotated[
            NDArray[numpy.float64], dict(shape=(None, 4), order="C", device="cpu", writable=False)
        ],
        tol: float,
        max_sweeps: int,
    ) -> tuple[Annotated[NDArray[numpy.float64], dict(shape=(None, 4), order="C")], int, bool]:
        """
        Sec. 7.5 sweeps of one Weiszfeld step per node: (r, sweeps, converged).
        """
