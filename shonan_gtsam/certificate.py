"""Optimality certificate of a Stiefel point: Lambda, C (Shonan eq. 21), lambda_min, bounds.

For any symmetric block-diagonal Lambda, weak duality gives the lower bound

    f_SDP >= tr(Lambda) + d n min(0, lambda_min(L - Lambda)),

so with Lambda_i = sym(sum_j L_ij S_j^T S_i) (eq. 21; tr(Lambda) = f(S)) the bound holds at
*any* S, critical or not, and a rounded solution R with cost f(R) is at most
``f(R) - bound`` above the optimum.

How lambda_min is bounded here, rigorously: a sparse LDL^T factorization of C - sigma I whose
pivots are all positive proves, by Sylvester's law of inertia, that lambda_min(C) > sigma.
Floating point is accounted for by Demmel's backward error bound for Cholesky: the computed
factor is exact for C - sigma I + E with |E| <= gamma_{k+1} |L| |D| |L|^T (k the longest inner
product), and ||E||_2 <= gamma_{k+1} || |L| |D|^{1/2} ||_1 || |L| |D|^{1/2} ||_inf is computed
from the factor itself, so lambda_min(C) >= sigma - that margin. The bound therefore never rests on
an iterative eigensolver having converged.

The eigenpair itself (reported, and the escape direction at a saddle, Shonan Thm 5) comes from
scipy's ``eigsh`` in shift-invert mode around that proven sigma, with our Cholesky (factorization.py) as
the inverse: on 10^4-node graphs one sparse factorization plus a few Lanczos steps
on (C - sigma I)^-1 converge far faster than Lanczos or LOBPCG on C itself, whose smallest
eigenvalues are clustered near zero (DESIGN.md measures 0.25 s vs 0.7 s vs > 1 s on
sphere2500). The eigenpair's residual ||C v - lambda v|| is always computed and reported.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from . import factorization, so
from .problem import Problem
from .result import LevelRecord, Result, Status

_UNIT_ROUNDOFF = np.finfo(float).eps / 2
#: Factor by which the trial shift grows while C - sigma I is not positive definite.
_SHIFT_GROWTH = 8.0


@dataclass
class Certificate:
    """Dual certificate of a factor S in St(d, p)^n.

    Attributes
    ----------
    trace : tr(Lambda) (= f(S)).
    lambda_min : eigsh's estimate of lambda_min(C).
    eigenvector : (n, d) unit eigenvector blocks v_i of that eigenvalue.
    residual : ||C v - lambda_min v||.
    converged : whether eigsh reported convergence.
    lambda_lower : proven lower bound on lambda_min(C) (LDL^T inertia, rounding included).
    psd_within_slack : C - sigma_0 I was positive definite at the first shift
        sigma_0 = -slack / (d n): no negative curvature beyond the tolerance, so escaping to
        the next level cannot lower the bound.
    seconds : time spent here.
    """

    trace: float
    lambda_min: float
    eigenvector: np.ndarray
    residual: float
    converged: bool
    lambda_lower: float
    psd_within_slack: bool
    seconds: float

    def lower_bound(self, d: int, n: int) -> float:
        """Proven f_SDP >= tr(Lambda) + d n min(0, lambda_lower) (a lower bound on f*)."""
        return self.trace + d * n * min(0.0, self.lambda_lower)


def lambda_blocks(problem: Problem, S: np.ndarray, L: sp.spmatrix | None = None) -> np.ndarray:
    """Lambda_i = sym((L S^T S)_ii) for S given as (n, p, d) blocks S_i (eq. 21)."""
    n, p, d = S.shape
    L = problem.laplacian() if L is None else L
    X = (L @ np.swapaxes(S, 1, 2).reshape(n * d, p)).reshape(n, d, p)  # blocks of L S^T
    M = X @ S
    return 0.5 * (M + np.swapaxes(M, 1, 2))


def certificate_matrix(L: sp.spmatrix, Lambda: np.ndarray) -> sp.csc_matrix:
    """C = L - BlockDiag(Lambda) (eq. 21), sparse CSC."""
    n, d, _ = Lambda.shape
    rows = (d * np.arange(n)[:, None, None] + np.arange(d)[None, :, None]).repeat(d, axis=2)
    cols = np.swapaxes(rows, 1, 2)
    blocks = sp.csr_matrix((Lambda.ravel(), (rows.ravel(), cols.ravel())), shape=L.shape)
    return (L - blocks).tocsc()


def proven_lower_eigenvalue(A: sp.spmatrix, sigma: float):
    """(factorization, margin) if A - sigma I is positive definite, else (None, None).

    A positive factorization proves lambda_min(A) >= sigma - margin (module docstring).
    """
    shifted = (A - sigma * sp.identity(A.shape[0], format="csc")).tocsc()
    factor = factorization.cholesky(shifted)
    if not factor.positive_definite:
        return None, None
    # Backward error of the factorization, plus forming A - sigma I (one rounding per entry).
    margin = factor.error_bound + _UNIT_ROUNDOFF * float(np.abs(shifted.diagonal()).max())
    return factor, margin


def gershgorin_lower(A: sp.spmatrix) -> float:
    """min_i (a_ii - sum_{j != i} |a_ij|) <= lambda_min(A)."""
    A = sp.csr_matrix(A)
    diagonal = A.diagonal()
    off = np.asarray(abs(A).sum(axis=1)).ravel() - np.abs(diagonal)
    return float((diagonal - off).min())


def shift_invert_eigs(A: sp.spmatrix, factor, sigma: float, k: int, *, seed: int = 0):
    """k eigenpairs of A nearest above sigma, with ``factor`` a factorization of A - sigma I.

    Returns (values, vectors, converged); on non-convergence the best available pairs.
    """
    N = A.shape[0]
    inverse = spla.LinearOperator((N, N), matvec=lambda x: factor.solve(x.reshape(-1, 1)).ravel(),
                                  dtype=float)
    v0 = np.random.default_rng(seed).standard_normal(N)
    values, vectors, converged = np.zeros(0), np.zeros((N, 0)), False
    # Few Lanczos vectors suffice: around a proven shift the wanted eigenvalues of
    # (A - sigma I)^-1 are well separated, and each vector costs one sparse solve.
    try:
        values, vectors = spla.eigsh(A, k=k, sigma=sigma, OPinv=inverse, which="LM", v0=v0,
                                     ncv=min(N - 1, 2 * k + 6), tol=1e-10,
                                     maxiter=max(1000, N))
        converged = True
    except spla.ArpackNoConvergence as failure:
        if len(failure.eigenvalues) == k:
            values, vectors = failure.eigenvalues, failure.eigenvectors
    order = np.argsort(values)
    return values[order], vectors[:, order], converged


def proven_shift(A: sp.spmatrix, sigma: float):
    """(sigma', factor, margin, first) with A - sigma' I positive definite (so lambda_min(A)
    >= sigma' - margin), trying ``sigma`` first (``first``: it succeeded), then shifts from
    min(8 sigma, -1e-3 mean(diag A)) growing by 8 down to the Gershgorin bound."""
    factor, margin = proven_lower_eigenvalue(A, sigma)
    if factor is not None:
        return sigma, factor, margin, True
    scale = float(A.diagonal().mean()) or 1.0
    sigma = min(sigma * _SHIFT_GROWTH, -1e-3 * scale)
    floor = gershgorin_lower(A)
    factor, margin = proven_lower_eigenvalue(A, sigma)
    while factor is None:
        if sigma < floor:
            raise FloatingPointError("LDL^T failed below the Gershgorin bound")
        sigma *= _SHIFT_GROWTH
        factor, margin = proven_lower_eigenvalue(A, sigma)
    return sigma, factor, margin, False


def certify(problem: Problem, S: np.ndarray, *, slack: float, L: sp.spmatrix | None = None,
            seed: int = 0) -> Certificate:
    """Certificate of S (n, p, d): Lambda, C, a proven lower bound on lambda_min(C), eigenpair.

    ``slack`` is the part of the suboptimality tolerance that the d n |lambda| term may take:
    the first shift tried is sigma = -slack / (d n); if C - sigma I is not positive definite,
    sigma grows geometrically until it is (then lambda_min(C) lies between two shifts, and
    shift-invert around the proven one converges to it). The proven bound is then tightened
    by one more factorization just below the Ritz value, so that the suboptimality bound of a
    non-optimal point reflects its lambda_min rather than the last trial shift.
    """
    start = time.perf_counter()
    n, p, d = S.shape
    L = problem.laplacian() if L is None else L
    Lambda = lambda_blocks(problem, S, L)
    C = certificate_matrix(L, Lambda)
    scale = float(C.diagonal().mean()) or 1.0
    sigma, factor, margin, psd_within_slack = proven_shift(
        C, -max(slack / (d * n), 1e-14 * scale))
    values, vectors, converged = shift_invert_eigs(C, factor, sigma, 1, seed=seed)
    if len(values):
        v = vectors[:, 0] / np.linalg.norm(vectors[:, 0])
        lam = float(values[0])
        residual = float(np.linalg.norm(C @ v - lam * v))
        if not psd_within_slack:    # tighten the proven bound to just below the Ritz value
            tighter = lam - max(2 * residual, 1e-6 * abs(lam))
            if tighter > sigma:
                tight_factor, tight_margin = proven_lower_eigenvalue(C, tighter)
                if tight_factor is not None:
                    sigma, margin = tighter, tight_margin
    else:   # no Ritz pair at all: nothing to report or escape along
        v, lam, residual = np.full(n * d, np.nan), np.nan, np.nan
    return Certificate(trace=float(np.trace(Lambda, axis1=1, axis2=2).sum()), lambda_min=lam,
                       eigenvector=v.reshape(n, d), residual=residual, converged=converged,
                       lambda_lower=sigma - margin, psd_within_slack=psd_within_slack,
                       seconds=time.perf_counter() - start)


def check_tolerances(rtol: float, atol: float) -> None:
    """Raise ``ValueError`` unless rtol and atol are finite and >= 0."""
    if not (np.isfinite(rtol) and np.isfinite(atol) and rtol >= 0 and atol >= 0):
        raise ValueError(f"rtol and atol must be finite and >= 0, got rtol={rtol}, atol={atol}")


def tolerance(problem: Problem, cost: float, rtol: float, atol: float) -> float:
    """Absolute suboptimality tolerance max(rtol |f|, atol sum(kappa))."""
    check_tolerances(rtol, atol)
    return max(rtol * abs(cost), atol * float(problem.weights.sum()))


def solved_relaxation_status(cost: float, certificate: Certificate, tol: float) -> Status:
    """Why a point whose C is PSD up to the tolerance is not certified: S solves the
    relaxation, so no higher level can lower the bound. Either the rounded cost is far from
    it (NOT_TIGHT), or the floating-point margin of the proof alone exceeds the tolerance."""
    rounding_gap = cost - certificate.trace
    noise = 64 * np.finfo(float).eps * abs(cost)   # f(R) - f(S) at rank d
    return Status.NOT_TIGHT if rounding_gap > max(0.5 * tol, noise) else Status.PRECISION_LIMIT


def certify_rotations(problem: Problem, R: np.ndarray, method: str, *, rtol: float = 1e-6,
                      atol: float = 1e-10, timings: dict | None = None) -> Result:
    """A Result for rotations found by any method, certified exactly as the staircase does:
    the certificate of S = R (level p = d), bound f(R) - [tr(Lambda) + d n min(0, lambda)],
    and the same tolerance, so that every method's result compares side by side."""
    start = time.perf_counter()
    R = so.check_rotations(R, (problem.n, problem.d, problem.d), "rotations")
    cost = problem.cost(R)
    tol = tolerance(problem, cost, rtol, atol)
    certificate = certify(problem, R, slack=0.25 * tol)
    lower = certificate.lower_bound(problem.d, problem.n)
    certified = cost - lower <= tol
    if certified:
        status = Status.CERTIFIED
    elif certificate.psd_within_slack:
        status = solved_relaxation_status(cost, certificate, tol)
    else:
        status = Status.SUBOPTIMAL  # lambda_min(C) < 0 beyond the slack: not the optimum
    record = LevelRecord(problem.d, 0, certificate.trace, certificate.lambda_min,
                         certificate.lambda_lower, certificate.residual, 0.0,
                         certificate.seconds)
    timings = dict(timings or {})
    timings["eig"] = time.perf_counter() - start
    timings["total"] = timings.get("total", 0.0) + timings["eig"]
    return Result(rotations=R, keys=problem.keys, cost=cost, lower_bound=lower,
                  lambda_min=certificate.lambda_min, certified=certified, status=status,
                  p=problem.d, method=method, tolerance=tol, levels=[record], timings=timings)
