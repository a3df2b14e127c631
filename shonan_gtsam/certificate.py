"""Optimality certificate of a Stiefel point: Lambda, C (Shonan eq. 21), lambda_min, bounds.

For any symmetric block-diagonal Lambda, weak duality gives the lower bound

    f_SDP >= tr(Lambda) + d n min(0, lambda_min(L - Lambda)),

so with Lambda_i = sym(sum_j L_ij S_j^T S_i) (eq. 21; tr(Lambda) = f(S)) the bound holds at
*any* S, critical or not, and a rounded solution R with cost f(R) is at most
``f(R) - bound`` above the optimum.

How the bound is proven here (docs/certification.md, "How the bound is proven"): a sparse
Cholesky L L^T of C - sigma I (:mod:`shonan_gtsam.factorization`) that completes with
positive pivots (L L^T is exactly PSD) gives, for every feasible Z of the relaxation
(|Z_ab| <= 1),

    f* >= sum kappa (d + ||R_ij||^2) - sum_a (C - sigma I)_aa - sum |E| - sum |Delta|,

with E the exact residual of the computed factor and Delta the rounding of the Laplacian's
off-diagonal entries (:func:`laplacian_rounding`); the first sum is evaluated in twice the
working precision. sum |E| is bounded by Higham's a-priori componentwise bound
gamma_{K+1} sum_k s_k^2 (one pass over L) when that fits the slack, else by the residual
evaluated a posteriori (cpp/margin.hpp). There is no d n ||E||_2 term.
A proven lambda_min(C) >= sigma - ||E||_1 - u max|diag| is reported beside it. The bound never
rests on an iterative eigensolver having converged.

The eigenpair itself (reported, and the escape direction at a saddle, Shonan Thm 5) comes from
thick-restart Lanczos in shift-invert mode around that proven sigma
(:func:`shonan_gtsam.eigen.shift_invert_eigs`), with our Cholesky (factorization.py) as the
inverse: one sparse factorization plus a few Lanczos steps on (C - sigma I)^-1 converge far
faster than Lanczos or LOBPCG on C itself, whose smallest eigenvalues are clustered near zero.
The eigenpair's residual ||C v - lambda v|| is always computed and reported. The shift search
and the eigensolvers live in :mod:`shonan_gtsam.eigen`; this module keeps the bound.

All these factorizations share one ordering and symbolic analysis per problem
(:meth:`Problem.cholesky_analysis`). When its predicted memory exceeds the budget (or on
request: ``eigensolver="iterative"``), the eigenpair comes from LOBPCG instead
(:func:`shonan_gtsam.eigen.lobpcg_eigenpairs`) and nothing is proven: ``Certificate.proven`` is
False, ``bound`` is -inf and ``estimated_bound`` takes its place (status ``ESTIMATED_OPTIMAL`` at
best).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp

from . import _core, eigen, factorization, so

# Re-exported: their documented spellings before they moved to eigen.py.
from .eigen import (  # noqa: F401
    DENSE_EIGEN_LIMIT,
    eigenvalue_margin,
    factor_shifted,
    gershgorin_lower,
    proven_lower_eigenvalue,
    proven_shift,
    shift_invert_eigs,
)
from .options import tolerance_check
from .problem import Problem
from .result import LevelRecord, Result, Timings, classify

if TYPE_CHECKING:
    from .poses import PoseProblem


@dataclass
class Certificate:
    """Dual certificate of a factor S in St(d, p)^n. Where the bound is proven on
    :attr:`Problem.proof_core`, lambda_min, lambda_lower and the residual are of that core's
    C (the eigenvector zero on the other keys).

    Attributes
    ----------
    trace : tr(Lambda) (= f(S)).
    lambda_min : Lanczos' estimate of lambda_min(C)
        (:func:`shonan_gtsam.eigen.shift_invert_eigs`).
    eigenvector : (n, d) unit eigenvector blocks v_i of that eigenvalue.
    residual : ||C v - lambda_min v||.
    converged : whether Lanczos converged (or the dense fallback was used).
    lambda_lower : proven lower bound on lambda_min(C) (a positive Cholesky of C - sigma I, rounding
        included: :func:`shonan_gtsam.eigen.eigenvalue_margin`).
    bound : proven lower bound on the optimum f*: :func:`dual_bound`, or 0 where that is
        higher (f is a sum of squares; a noiseless problem's f(R) ~ 1e-23 is then proven
        within f(R) of f*, where the dual bound's rounding is about u sum(kappa)).
    margin : the rounding allowance subtracted in ``bound`` (residual of the factorization,
        rounding of the Laplacian and of the trace).
    psd_within_slack : C - sigma_0 I was positive definite at the first shift
        sigma_0 = -slack / (d n): no negative curvature beyond the tolerance, so escaping to
        the next level cannot lower the bound.
    seconds : time spent here.
    proven : whether ``bound`` and ``lambda_lower`` are proven by a factorization (the direct
        path). False on the iterative path: then ``lambda_lower`` is NaN, ``bound`` is -inf,
        and ``psd_within_slack`` is the estimate lambda_min >= sigma_0.
    estimated_bound : the proven ``bound`` on the direct path; on the iterative one the
        estimate tr(Lambda) + d n min(0, lambda_min - residual) (not a proof).
    """

    trace: float
    lambda_min: float
    eigenvector: np.ndarray
    residual: float
    converged: bool
    lambda_lower: float
    bound: float
    margin: float
    psd_within_slack: bool
    seconds: float
    proven: bool = True
    estimated_bound: float = np.nan

    def lower_bound(self, d: int, n: int) -> float:
        """The proven lower bound ``bound`` on f* of this certificate's (n, d) problem."""
        if self.eigenvector.shape != (n, d):
            raise ValueError(f"certificate of {self.eigenvector.shape} blocks, not ({n}, {d})")
        return self.bound


def lambda_blocks(problem: Problem, S: np.ndarray, L: sp.spmatrix | None = None) -> np.ndarray:
    """Lambda_i = sym((L S^T S)_ii) for S given as (n, p, d) blocks S_i (eq. 21)."""
    n, p, d = S.shape
    L = problem.laplacian() if L is None else L
    X = (L @ np.swapaxes(S, 1, 2).reshape(n * d, p)).reshape(n, d, p)  # blocks of L S^T
    M = X @ S
    return 0.5 * (M + np.swapaxes(M, 1, 2))


def certificate_matrix(L: sp.spmatrix, Lambda: np.ndarray) -> sp.csc_matrix:
    """C = L - BlockDiag(Lambda) (eq. 21), sparse CSC."""
    return factorization.minus_block_diagonal(L, Lambda)


def laplacian_rounding(problem: Problem) -> float:
    """Bound on sum_ab |L_ab - fl(L)_ab| over the off-diagonal blocks of the connection
    Laplacian as :meth:`Problem.laplacian` stores it (both triangles). Each stored entry is
    the float sum of the k <= k_max products -kappa r of the edges on its pair of nodes, so
    its error is at most gamma_k sum |kappa r| (Higham, Accuracy and Stability, eq. 3.5)."""
    k = float(problem.pair_multiplicity)
    total = 2 * float(np.einsum("m,mab->", problem.weights, np.abs(problem.rotations)))
    # The factor 2 covers the rounding of ``total`` (m d^2 terms, m d^2 u << 1/2).
    return np.nextafter(2 * total * eigen.gamma(k), np.inf)


def dual_bound(problem: Problem, shifted: sp.spmatrix, residual_sum: float):
    """(bound, margin): a proven f* >= bound, given the positive Cholesky L L^T of ``shifted`` (the
    float matrix C - sigma I that was factored) and ``residual_sum`` >= sum_ab |E_ab| of its
    residual E (cpp/margin.hpp).

    For every Z >= 0 with Z_ii = I_d (so |Z_ab| <= 1) and Lambda' = BlockDiag(L - shifted),
    tr(L Z) = tr(Lambda') + tr(shifted Z) + tr(Delta Z) with Delta the rounding of L's
    off-diagonal blocks (:func:`laplacian_rounding`), and tr(shifted Z) = tr(L L^T Z') +
    tr(E Z') >= -sum |E|. With f(R) = tr(L R^T R) + c, c = sum kappa (||R_ij||^2 - d),

        f* >= tr(Lambda') + c - sum |E| - sum |Delta|,
        tr(Lambda') + c = sum kappa (d + ||R_ij||_F^2) - sum_a shifted_aa,

    the last sum evaluated in twice the working precision with a proven error
    (docs/certification.md, "The bound"). ``margin`` is everything subtracted for rounding.
    """
    d, m = problem.d, problem.m
    kappa, R = problem.weights, problem.rotations.reshape(-1)
    diagonal = shifted.diagonal()
    N = len(diagonal)
    x = np.concatenate([kappa, np.repeat(kappa, d * d), diagonal])
    y = np.concatenate([np.full(m, float(d)), R, np.full(N, -1.0)])
    z = np.concatenate([np.ones(m), R, np.ones(N)])
    value, error = _core.accurate_sum_of_products(x, y, z)
    allowance = np.nextafter(residual_sum + laplacian_rounding(problem), np.inf)
    bound = np.nextafter(np.nextafter(value - error, -np.inf) - allowance, -np.inf)
    return float(bound), float(np.nextafter(error + allowance, np.inf))


def certify(
    problem: Problem,
    S: np.ndarray,
    *,
    slack: float,
    L: sp.spmatrix | None = None,
    seed: int = 0,
    eigensolver: str = "auto",
    memory_budget: float | None = None,
    eigenpair: bool = True,
    deadline: float = math.inf,
    upper: float = math.inf,
    tolerance: float = 0.0,
) -> Certificate:
    """Certificate of S (n, p, d): Lambda, C, a proven lower bound on lambda_min(C), eigenpair.

    ``slack`` is the part of the suboptimality tolerance that the d n |lambda| term may take:
    the first shift tried is sigma = -slack / (d n); if C - sigma I is not positive definite,
    sigma grows geometrically until it is (then lambda_min(C) lies between two shifts, and
    shift-invert around the proven one converges to it). The proven bound is then tightened
    by one more factorization just below the Ritz value, so that the suboptimality bound of a
    non-optimal point reflects its lambda_min rather than the last trial shift. ``L`` must be
    ``problem.laplacian()`` (passed when already built): the bound accounts for its rounding.

    ``eigensolver`` and ``memory_budget`` choose the path
    (:func:`shonan_gtsam.factorization.choose_eigensolver`): "direct" factors with the
    problem's shared :meth:`Problem.cholesky_analysis` (proven), "iterative" estimates by
    LOBPCG (:func:`estimated_certificate`, nothing proven), "auto" the direct path when it
    fits the budget. ``eigenpair=False`` skips the Lanczos eigenpair when the first shift is
    proven (C is then PSD within the slack, no escape is needed, and the proof never uses the
    eigenpair): ``lambda_min`` and ``residual`` are NaN, ``converged`` False; when that shift
    fails the eigenpair is computed as always.

    ``upper`` and ``tolerance``: the factorization's rounding is bounded a priori (one pass
    over the factor) when that bound is below ``slack`` or gives a bound within
    ``tolerance`` of ``upper`` (the cost the caller certifies), else a posteriori from the
    residual (several factorizations' work, a tighter bound).

    ``deadline`` (a ``time.perf_counter()`` value) stops the work: a factorization past it
    (:func:`shonan_gtsam.factorization.deadline_scope`), or a call made past it, gives
    :func:`trivial_certificate` (bound 0); the Lanczos eigenpair stops at it unconverged, and
    the bound of the factorization already done is proven all the same.
    """
    if time.perf_counter() >= deadline:
        return trivial_certificate(problem, S)
    try:
        with factorization.deadline_scope(deadline):
            return _certify(
                problem,
                S,
                slack=slack,
                L=L,
                seed=seed,
                eigensolver=eigensolver,
                memory_budget=memory_budget,
                eigenpair=eigenpair,
                deadline=deadline,
                upper=upper,
                tolerance=tolerance,
            )
    except factorization.DeadlineExceeded:
        return trivial_certificate(problem, S)


def _certify(
    problem: Problem,
    S: np.ndarray,
    *,
    slack: float,
    L,
    seed: int,
    eigensolver: str,
    memory_budget,
    eigenpair: bool,
    deadline: float,
    upper: float,
    tolerance: float,
) -> Certificate:
    """:func:`certify` within its deadline."""
    if problem.proof_core is not None:
        return _certify_core(
            problem,
            S,
            slack=slack,
            seed=seed,
            eigensolver=eigensolver,
            memory_budget=memory_budget,
            eigenpair=eigenpair,
            deadline=deadline,
            upper=upper,
            tolerance=tolerance,
        )
    start = time.perf_counter()
    n, p, d = S.shape
    path, analysis = factorization.choose_eigensolver(problem, eigensolver, memory_budget)
    L = problem.laplacian() if L is None else L
    Lambda = lambda_blocks(problem, S, L)
    C = certificate_matrix(L, Lambda)
    scale = float(C.diagonal().mean()) or 1.0
    # Below ~8 u mean(diag C) the shift would not dominate C's own rounding (its null space
    # C R^T = 0 holds only to about u kappa); it costs d n |sigma| ~ 5e-15 sum(kappa).
    sigma = -max(slack / (d * n), 8 * eigen.UNIT_ROUNDOFF * scale)
    if path == "iterative":
        return estimated_certificate(C, Lambda, sigma, seed=seed, start=start)
    sigma, factor, shifted, psd_within_slack = eigen.proven_shift(C, sigma, analysis)
    if eigenpair or not psd_within_slack:
        values, vectors, converged = eigen.shift_invert_eigs(
            C, factor, sigma, 1, seed=seed, deadline=deadline
        )
    else:
        values, vectors, converged = np.zeros(0), np.zeros((n * d, 0)), False
    if len(values):
        v = vectors[:, 0] / np.linalg.norm(vectors[:, 0])
        lam = float(values[0])
        residual = float(np.linalg.norm(C @ v - lam * v))
        if not psd_within_slack and time.perf_counter() < deadline:  # tighten the bound
            # to just below the Ritz value
            tighter = lam - max(2 * residual, 1e-6 * abs(lam))
            if tighter > sigma:
                tight_shifted, tight_factor = eigen.factor_shifted(C, tighter, analysis=analysis)
                if tight_factor is not None:
                    sigma, factor, shifted = tighter, tight_factor, tight_shifted
    else:  # no Ritz pair (or none asked for): nothing to report or escape along
        v, lam, residual = np.full(n * d, np.nan), np.nan, np.nan
    # Rounding of the factorization: Higham's a-priori componentwise bound (passes over L)
    # when it is below the slack (1/4 of the tolerance, as much as the shift takes) or its
    # bound is within the tolerance of the cost certified, else the residual itself,
    # evaluated a posteriori (cpp/margin.hpp; plain double when that fits the slack,
    # compensated otherwise).
    residual_sum, norm1 = factor.backward_bound()
    bound, margin = dual_bound(problem, shifted, residual_sum)
    if not (residual_sum <= slack or upper - bound <= tolerance):
        try:  # past the deadline, the a-priori bound stands
            residual_sum, norm1 = factor.residual_bound(shifted, slack, deadline=deadline)
            bound, margin = dual_bound(problem, shifted, residual_sum)
        except factorization.DeadlineExceeded:
            pass
    bound = max(bound, 0.0)  # f* >= 0 too: f is a sum of squares
    lambda_lower = np.nextafter(sigma - eigen.eigenvalue_margin(shifted, factor, norm1), -np.inf)
    return Certificate(
        trace=float(np.trace(Lambda, axis1=1, axis2=2).sum()),
        lambda_min=lam,
        eigenvector=v.reshape(n, d),
        residual=residual,
        converged=converged,
        lambda_lower=float(lambda_lower),
        bound=bound,
        margin=margin,
        psd_within_slack=psd_within_slack,
        seconds=time.perf_counter() - start,
        estimated_bound=bound,
    )


def trivial_certificate(problem: Problem, S: np.ndarray) -> Certificate:
    """The certificate of S (n, p, d) that no time was left for: f* >= 0 (f is a sum of
    squares) proves the bound 0; no eigenvalue is known (NaN) and no escape direction.
    ``trace`` is f(S) (= tr(Lambda) + c, c ~ 0), which needs no Laplacian."""
    n, _, d = S.shape
    return Certificate(
        trace=problem.cost(S),
        lambda_min=np.nan,
        eigenvector=np.zeros((n, d)),
        residual=np.nan,
        converged=False,
        lambda_lower=np.nan,
        bound=0.0,
        margin=0.0,
        psd_within_slack=False,
        seconds=0.0,
        estimated_bound=0.0,
    )


def _certify_core(problem: Problem, S: np.ndarray, **options) -> Certificate:
    """:func:`certify` on :attr:`Problem.proof_core`, whose bound bounds the problem's f*;
    the eigenvector is zero on the nodes left out."""
    assert problem.proof_core is not None  # the caller checked that there is a core
    indices, core = problem.proof_core
    certificate = certify(core, S[indices], **options)
    n, d = problem.n, problem.d
    vector = np.zeros((n, d))
    vector[indices] = certificate.eigenvector
    return dataclasses.replace(certificate, eigenvector=vector)


def estimated_certificate(
    C: sp.spmatrix, Lambda: np.ndarray, sigma: float, *, seed: int = 0, start: float | None = None
) -> Certificate:
    """The certificate without a factorization: lambda_min(C) and its eigenvector estimated
    by block-Jacobi LOBPCG (:func:`shonan_gtsam.eigen.lobpcg_eigenpairs`) to a residual
    of |sigma| (floored at 1e-10 mean(diag C)). Nothing is proven (``proven`` False,
    ``bound`` -inf): ``psd_within_slack`` says the converged estimate is >= sigma, and
    ``estimated_bound`` = tr(Lambda) + d n min(0, lambda - residual)."""
    start = time.perf_counter() if start is None else start
    n, d, _ = Lambda.shape
    scale = float(C.diagonal().mean()) or 1.0
    tol = max(abs(sigma), 1e-10 * abs(scale))
    values, vectors, residuals, converged = eigen.lobpcg_eigenpairs(
        C, 1, block=d, tol=tol, seed=seed
    )
    lam, residual, v = float(values[0]), float(residuals[0]), vectors[:, 0]
    trace = float(np.trace(Lambda, axis1=1, axis2=2).sum())
    return Certificate(
        trace=trace,
        lambda_min=lam,
        eigenvector=v.reshape(n, d),
        residual=residual,
        converged=converged,
        lambda_lower=np.nan,
        bound=-np.inf,
        margin=0.0,
        psd_within_slack=converged and lam >= sigma,
        seconds=time.perf_counter() - start,
        proven=False,
        estimated_bound=max(0.0, trace + d * n * min(0.0, lam - residual)),
    )


#: The former name of :func:`shonan_gtsam.options.tolerance_check`.
check_tolerances = tolerance_check


def tolerance(problem: Problem | PoseProblem, cost: float, rtol: float, atol: float) -> float:
    """Absolute suboptimality tolerance max(rtol |f|, atol m median(kappa))
    (:attr:`Problem.weight_scale`). The floor serves problems whose optimum is near 0; a
    heavy edge does not raise it, so where the proof's rounding (about u kappa_max) exceeds
    rtol |f| the status is PRECISION_LIMIT, never CERTIFIED."""
    tolerance_check(rtol, atol)
    return max(rtol * abs(cost), atol * problem.weight_scale)


def certify_rotations(
    problem: Problem,
    R: np.ndarray,
    method: str,
    *,
    rtol: float = 1e-6,
    atol: float = 1e-14,
    seconds: float = 0.0,
    iterations: int = 0,
    out_of_time: bool = False,
    eigensolver: str = "auto",
    memory_budget: float | None = None,
    deadline: float = math.inf,
    timings: dict | None = None,
) -> Result:
    """A Result for rotations found by any method, certified exactly as the staircase does:
    the certificate of S = R (level p = d), bound f(R) - [tr(Lambda) + d n min(0, lambda)],
    the same tolerance and the same :func:`shonan_gtsam.result.classify`, so that every
    method's result compares side by side (``eigensolver``, ``memory_budget``, ``deadline``:
    :func:`certify`). The eigenpair is computed (``lambda_min`` reported): the baselines'
    protocols test it (BD's lambda_min >= -threshold, the papers' tables).

    ``seconds`` and ``iterations`` are the method's own (``Timings.iterations``,
    ``LevelRecord.iterations``; ``timings={"total": seconds}`` is the former spelling);
    ``out_of_time``: the method stopped at its time limit (TIME_LIMIT unless certified)."""
    start = time.perf_counter()
    if timings is not None:
        seconds = timings.get("total", seconds)
    R = so.check_rotations(R, (problem.n, problem.d, problem.d), "rotations")
    cost = problem.cost(R)
    tol = tolerance(problem, cost, rtol, atol)
    path, analysis = factorization.choose_eigensolver(problem, eigensolver, memory_budget)
    certificate = certify(
        problem,
        R,
        slack=0.25 * tol,
        eigensolver=path,
        deadline=deadline,
        memory_budget=np.inf,  # the budget is checked above
        upper=cost,
        tolerance=tol,
    )
    lower = certificate.lower_bound(problem.d, problem.n)
    status = classify(
        certificate,
        cost,
        tol,
        lower=lower,
        estimate=certificate.estimated_bound,
        out_of_time=out_of_time,
    )
    assert status is not None  # classify decides every single point (levels_left=None)
    record = LevelRecord(
        problem.d,
        iterations,
        certificate.trace,
        certificate.lambda_min,
        certificate.lambda_lower,
        certificate.residual,
        seconds,
        certificate.seconds,
    )
    eig = time.perf_counter() - start
    return Result.build(
        R,
        problem.keys,
        cost=cost,
        status=status,
        lower_bound=lower,
        estimated_lower_bound=certificate.estimated_bound,
        lambda_min=certificate.lambda_min,
        lambda_lower=certificate.lambda_lower,
        tolerance=tol,
        method=method,
        levels=[record],
        timings=Timings(total=seconds + eig, iterations=seconds, eig=eig),
        factorization=factorization.summary(analysis, path),
    )
