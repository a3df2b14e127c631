"""Initial rotations: seeded random (the Shonan paper's protocol) and spectral."""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from . import so
from . import certificate, factorization
from .iterative import lowest_eigenpairs as iterative_eigenpairs
from .certificate import proven_shift, shift_invert_eigs
from .problem import Problem
from .rounding import round_solution


def random_init(problem: Problem, p: int, rng: np.random.Generator) -> np.ndarray:
    """n Haar-random rotations of SO(p) (Shonan Sec. 5: "a randomly-sampled point Q in
    SO(p)^n at level p"), shape (n, p, p)."""
    return so.random_rotations(problem.n, p, rng)


#: Relative residual tolerance of the spectral start's eigenvectors (ARPACK's criterion,
#: ||OP x - theta x|| <= tol theta for OP = (L - sigma I)^-1): a start, refined by LM. On a
#: 3e4-node 3D SLAM-like graph 1e-4 takes 14 sparse solves where 1e-10 takes 23, and its
#: rounded cost is 2e-10 relative above.
START_TOL = 1e-4
#: Precision of the spectral start's factor of L - sigma I (:func:`spectral_start`).
START_PRECISION = "single"
#: The range of L's diagonal (the weighted degrees) within which its factor is made in
#: single precision (float's normal range is 1.2e-38 .. 3.4e38, and every entry of a
#: positive semidefinite matrix and of its factor is at most its largest diagonal entry):
#: weights beyond it, which Problem's WEIGHT_RANGE allows, take the double factor.
SINGLE_RANGE = (1e-30, 1e30)
#: Largest relative error of the single-precision start's solves (:func:`_single_error`)
#: kept: 2e-4 to 6e-4 on the graphs of ``shonan bench scale``; weights over 16 decades
#: (tests/test_robustness.py) or a noiseless graph (lambda_1 = 0) exceed it.
SINGLE_ERROR = 1e-2


def spectral_init(problem: Problem, **options) -> np.ndarray:
    """Rotations (n, d, d) from the d eigenvectors of L with the smallest eigenvalues
    (:func:`spectral_start`, which takes ``options``, without its factor)."""
    return spectral_start(problem, **options)[0]


def spectral_start(problem: Problem, *, eigensolver: str = "auto",
                   memory_budget: float | None = None, tol: float | None = None,
                   precision: str | None = None):
    """(R, factor): rotations (n, d, d) from the d eigenvectors of L with the smallest
    eigenvalues, and the positive definite Cholesky factor of L - sigma I (sigma <= 0) that
    the eigensolver used (None on the iterative path), which can precondition LM
    (:func:`shonan_gtsam.native.pcg_plan`). The factor is in single precision
    (:data:`START_PRECISION`; :func:`shonan_gtsam.factorization.cholesky`) where float can
    hold L and solve accurately enough (:data:`SINGLE_RANGE`, :data:`SINGLE_ERROR`; else in
    double): the start needs its eigenvectors to :data:`START_TOL` only, and agrees with the
    double factor's to 1e-5 (tested). On a 3D SLAM-like graph of 10^5 nodes the single factor
    takes half the memory, factors 1.8x and solves 1.5x faster.

    With Y (dn x d) those eigenvectors, Y Y^T is the best rank-d approximation of the
    relaxation's solution in the noiseless limit (L R^T = 0 there), so the blocks
    S_i = Y_i^T form a point of R^{d x d n} that Shonan Algorithm 1 rounds to SO(d)^n. The
    eigenvectors come from :func:`lowest_eigenpairs`, by the path that ``eigensolver`` and
    ``memory_budget`` choose (:func:`shonan_gtsam.factorization.choose_eigensolver`; the
    direct one reuses the problem's :meth:`Problem.cholesky_analysis`).

    For d = 2 every block of L is a multiple of a rotation or of I, so L commutes with
    I_n (x) J (J the rotation by pi/2) and each eigenvalue is double, with eigenspace
    span{v, (I (x) J) v}: one eigenvector v gives both columns of Y. (Lanczos from one start
    vector would otherwise wait for rounding errors to reveal the second copy: 134 instead of
    ~35 sparse solves on a 10^5-node 2D graph.)

    ``tol`` and ``precision`` (default :data:`START_TOL` and :data:`START_PRECISION`, a
    start's) are the eigenvectors' tolerance and the factor's precision: chordal linear
    averaging, whose result these rotations are, asks for 1e-10 in double.
    """
    d, n = problem.d, problem.n
    path, analysis = factorization.choose_eigensolver(problem, eigensolver, memory_budget)
    k = 1 if d == 2 else d
    L = problem.laplacian()
    if path == "iterative":
        vectors, factor = lowest_eigenpairs(L, k, iterative=True)[1], None
    else:
        _, vectors, _, factor = _shift_invert_lowest(
            L, k, 0, analysis, START_TOL if tol is None else tol,
            START_PRECISION if precision is None else precision)
    if d == 2:
        v = vectors.reshape(n, 2)
        Y = np.stack([v, v[:, ::-1] * [-1.0, 1.0]], axis=2)  # columns v_i, J v_i
    else:   # rows d i .. d i + d
        Y = vectors.reshape(n, d, d)
    return round_solution(np.swapaxes(Y, 1, 2)), factor  # S_i = Y_i^T, shape (n, d, d)


def lowest_eigenvectors(A, k: int, **options) -> np.ndarray:
    """The k eigenvectors (columns) of the smallest eigenvalues of a sparse positive
    semidefinite A (see :func:`lowest_eigenpairs`, which takes ``options``)."""
    return lowest_eigenpairs(A, k, **options)[1]


def lowest_eigenpairs(A, k: int, *, seed: int = 0, analysis=None, iterative: bool = False,
                      tol: float = 1e-10):
    """(values, vectors, converged): the k smallest eigenpairs of a sparse symmetric A.

    Shift-invert Lanczos around a shift that the Cholesky of A - sigma I proves is below the
    spectrum (from sigma = -1e-6 mean(diag A)), every factorization reusing ``analysis``
    (:func:`shonan_gtsam.factorization.analyse` of A's pattern) when given; where Lanczos
    does not converge (weights spanning many decades make (A - sigma I)^-1 ill-conditioned)
    a dense ``eigh`` gives the pairs up to order
    :data:`shonan_gtsam.certificate.DENSE_EIGEN_LIMIT`, and beyond it the unconverged pairs
    are returned with ``converged`` False (:func:`shonan_gtsam.certificate.shift_invert_eigs`):
    still a start, whose result the certificate judges; where fewer than k come back,
    ``FloatingPointError`` says why. With ``iterative`` there is no
    factorization: Jacobi-preconditioned LOBPCG to a residual of 1e-4 mean(diag A)
    (:func:`shonan_gtsam.iterative.lowest_eigenpairs`; enough for a start: on a 3000-node
    SLAM graph its rounded cost is 6e-5 above the exact vectors', 7x faster than to 1e-8).
    ``tol``: the shift-invert Lanczos tolerance
    (:func:`shonan_gtsam.certificate.shift_invert_eigs`).
    """
    if iterative:
        scale = float(A.diagonal().mean()) or 1.0
        values, vectors, _, converged = iterative_eigenpairs(A, k, block=1, tol=1e-4 * abs(scale),
                                                             seed=seed)
        return values, vectors, converged
    return _shift_invert_lowest(A, k, seed, analysis, tol)[:3]


def _shift_invert_lowest(A, k: int, seed: int, analysis, tol: float, precision: str = "double"):
    """(values, vectors, converged, factor) of :func:`lowest_eigenpairs`' direct path, with
    the factor of A - sigma I it used, in ``precision``. A ``"single"`` one is made only for
    entries of A within :data:`SINGLE_RANGE`, and the double one replaces it where its
    factorization fails, its Lanczos does not converge, or its solves may be less accurate
    than :data:`SINGLE_ERROR` (:func:`_single_error`)."""
    if precision == "single" and not _fits_single(A):
        precision = "double"
    scale = float(A.diagonal().mean()) or 1.0
    try:
        sigma, factor, _, _ = proven_shift(A, -1e-6 * scale, analysis, precision)
        values, vectors, converged = shift_invert_eigs(A, factor, sigma, k, seed=seed, tol=tol)
    except FloatingPointError:
        if precision == "double":
            raise
        converged = False
    if precision == "single" and not (converged and vectors.shape[1] == k
                                      and _single_error(A, sigma, values) <= SINGLE_ERROR):
        return _shift_invert_lowest(A, k, seed, analysis, tol, "double")
    if vectors.shape[1] == k:
        return values, vectors, converged, factor
    N, diagonal = A.shape[0], A.diagonal()
    raise FloatingPointError(
        f"shift-invert Lanczos returned {vectors.shape[1]} of the {k} lowest eigenvectors of "
        f"a {N} x {N} matrix (diagonal from {diagonal.min():.3g} to {diagonal.max():.3g}: "
        f"weights spanning many decades make it ill-conditioned), and it is above the dense "
        f"fallback's limit {certificate.DENSE_EIGEN_LIMIT}; rescale or drop the weakest "
        "measurements")


def _fits_single(A) -> bool:
    """Whether the diagonal of the positive semidefinite A (the weighted degrees, for a
    Laplacian: every entry of A and of its factor is at most the largest) lies within
    :data:`SINGLE_RANGE`: a smaller off-diagonal entry that float flushes to zero perturbs A
    by less than float's own rounding of the diagonal."""
    diagonal = np.abs(A.diagonal())
    return bool(SINGLE_RANGE[0] <= diagonal.min() and diagonal.max() <= SINGLE_RANGE[1])


def _single_error(A, sigma: float, values: np.ndarray) -> float:
    """u_float kappa(A - sigma I), the relative error bound of a single-precision solve, with
    kappa <= (||A||_inf - sigma) / (lambda_1 - sigma) from the lowest Ritz value."""
    norm = float(abs(A).sum(axis=1).max())
    return float(np.finfo(np.float32).eps / 2 * (norm - sigma) / (values.min() - sigma))
