"""The Riemannian staircase (Shonan Algorithm 2), with every step public.

``optimize_at`` (line 3: Levenberg-Marquardt on SO(p)^n, natively by default
(:mod:`shonan_gtsam.native`) or over GTSAM's linearization of the Shonan factors
(:mod:`shonan_gtsam.lm`)), ``certify`` (lines 4-5,
:mod:`shonan_gtsam.certificate`), ``escape`` (lines 7-9: eq. 27-28 and a line search on the
true lifted cost) and ``round_solution`` (line 13, Algorithm 1) can be driven by hand;
:func:`run` chains them from p_min to p_max.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gtsam
import numpy as np

from . import factorization, native, progress, so
from .certificate import Certificate, certify, tolerance
from .factors import KarcherMeanPrior, SharedPoint, build_graph, second_order_blocks
from .graph import son_from_values, son_to_values
from .lm import LMSettings, levenberg_marquardt
from .lm import deadline as deadline_after
from .method_registry import METHODS, STAIRCASE_OPTIONS
from .problem import Problem
from .result import (
    IterationRecord,
    LevelRecord,
    Result,
    Timings,
    classify,
    eigenvalue_text,
    meets_tolerance,
)
from .rounding import round_solution

__all__ = [
    "BACKENDS",
    "StaircaseOptions",
    "optimize_at",
    "certify",
    "escape",
    "round_solution",
    "run",
    "tolerance",
]

#: The level solvers behind :func:`optimize_at`.
BACKENDS = ("native", "gtsam")


@dataclass
class StaircaseOptions:
    """Options of :func:`run`.

    rtol, atol : a result is certified when its proven suboptimality is at most
        ``max(rtol * f(R), atol * m * median(kappa))`` (:func:`tolerance`). The floor
        atol = 1e-14 is what double precision can prove: the Laplacian's own entries carry
        a rounding of about u sum(kappa), u = 1.1e-16 (docs/certification.md). It only
        matters when f* is below ~1e-8 m median(kappa); atol = 0 makes the tolerance purely
        relative.
    backend : ``"native"`` (the default: the level's system assembled and factored in C++,
        :mod:`shonan_gtsam.native`) or ``"gtsam"`` (GTSAM's linearization of
        :func:`shonan_gtsam.factors.build_graph`, :mod:`shonan_gtsam.lm`). Both run the same
        LM loop (:func:`shonan_gtsam.lm.damped_minimize`) to the same critical points; a graph
        passed to :func:`optimize_at` always takes the GTSAM path.
    linear_solver : ``"auto"`` (the default), ``"cholesky"``, ``"pcg"`` or ``"woodbury"``.
        For the ``"gtsam"`` backend: ``"cholesky"`` (GTSAM's multifrontal Cholesky; what
        ``"auto"`` means there), ``"pcg"`` (conjugate gradients with a block-Jacobi
        preconditioner, as the paper's SK) or ``"woodbury"`` (the sparse Cholesky of the
        Shonan rows plus a low-rank update for the dense Karcher rows, SK's default, see
        :mod:`shonan_gtsam.lm` and docs/performance.md). For the native backend
        ``"cholesky"`` and ``"woodbury"`` mean the same (sparse Cholesky, Woodbury for the
        Karcher rows), ``"pcg"`` is PCG on
        the same system (preconditioned by the spectral start's Laplacian factor at the first
        level of d = 3 problems, else block-Jacobi), and ``"auto"`` takes PCG only where one
        factorization would cost more than its iteration cap, and factors from its first
        solve that does not converge (:func:`shonan_gtsam.native.pcg_plan`).
    karcher : weight beta of a :class:`KarcherMeanPrior` at every level (the SK variant), or
        None.
    newton : add the second-order term of the Shonan factors to LM's Gauss-Newton system
        (:func:`shonan_gtsam.factors.second_order_blocks`): a damped Newton method with
        quadratic convergence; False gives GTSAM's plain LM model.
    eigenpair : compute the Lanczos eigenpair of C at every level, so that ``lambda_min``
        is reported there. False (the default) computes it only where it is used: at a
        level whose first shift sigma_0 = -slack / (d n) is not proven (C is not PSD within
        the slack), whose eigenvector is the escape direction (Thm 5). Elsewhere
        ``lambda_min`` is NaN and the proven ``lambda_lower`` >= sigma_0 - margin bounds it;
        the proof never uses the eigenpair, so bounds and statuses are the same either way
        (:func:`shonan_gtsam.certificate.certify`).
    lm_relative_tol, refine_relative_tol : LM stops at a relative error decrease below the
        first (cheap, and enough to certify from a good start); when that point is not
        certified, LM continues to the second, which gives the critical point that both the
        certificate and the escape (Thm 5) need, and the level is certified again (a
        certificate costs several LM iterations: docs/performance.md on the choice of
        1e-6).
    eigensolver, memory_budget : the certificate's path
        (:func:`shonan_gtsam.factorization.choose_eigensolver`): ``"auto"`` (the default:
        the sparse Cholesky when its predicted memory fits ``memory_budget`` bytes, by
        default half the available memory, else LOBPCG), ``"direct"`` (always factor:
        proven; MemoryError when it does not fit) or ``"iterative"`` (LOBPCG, no
        factorization: estimated, the best status is ``ESTIMATED_OPTIMAL``).
    """

    p_min: int
    p_max: int
    rtol: float = 1e-6
    atol: float = 1e-14
    time_limit: float | None = None
    linear_solver: str = "auto"
    karcher: float | None = None
    max_iterations: int = 100
    lm_relative_tol: float = 1e-6
    refine_relative_tol: float = 1e-13
    newton: bool = True
    eigenpair: bool = False
    progress: Callable[[LevelRecord], object] | None = None  # after each level
    backend: str = "native"
    on_iteration: Callable[[IterationRecord], object] | None = None  # after each LM step
    eigensolver: str = "auto"
    memory_budget: float | None = None

    @classmethod
    def from_solve_options(
        cls, options, d: int, *, progress=None, on_iteration=None
    ) -> StaircaseOptions:
        """The staircase options of :func:`shonan_gtsam.solve`'s ``options`` (a
        :class:`shonan_gtsam.options.SolveOptions` of a preset method): the preset's values,
        replaced by the options given (not None), levels raised to d, no time limit as inf."""
        preset = METHODS[options.method].preset
        assert preset is not None, "options.method names a preset"
        settings = dict(preset)
        settings.update(
            {
                name: getattr(options, name)
                for name in (*STAIRCASE_OPTIONS, "max_iterations")
                if getattr(options, name) is not None
            }
        )
        settings["p_min"] = max(d if settings["p_min"] is None else settings["p_min"], d)
        settings["p_max"] = max(settings["p_max"], settings["p_min"])
        return cls(
            rtol=options.rtol,
            atol=options.atol,
            progress=progress,
            on_iteration=on_iteration,
            time_limit=options.time_limit,
            **settings,
        )

    def __post_init__(self):
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {self.backend!r}")
        if self.eigensolver not in factorization.EIGENSOLVERS:
            raise ValueError(
                f"eigensolver must be one of {factorization.EIGENSOLVERS}, got {self.eigensolver!r}"
            )


def optimize_at(
    problem: Problem,
    Q: np.ndarray,
    options: StaircaseOptions,
    graph: gtsam.NonlinearFactorGraph | None = None,
    relative_tol: float | None = None,
    laplacian=None,
    deadline: float = math.inf,
):
    """Line 3: Levenberg-Marquardt on the Shonan factors at level p = Q.shape[-1] from Q
    (n, p, p), by ``options.backend`` (the Karcher prior anchored at Q when
    ``options.karcher`` is set).

    ``graph`` (GTSAM backend) defaults to :func:`build_graph` (plus the prior); pass your own
    to add factors (it is then optimized as it is: plain Gauss-Newton LM, errors through
    GTSAM). ``laplacian``: a factor of L - sigma I that may precondition the native
    backend's steps (:func:`shonan_gtsam.native.pcg_plan`). LM stops at ``deadline`` (a
    ``time.perf_counter()`` value). Returns (Q*, iterations).
    """
    if time.perf_counter() >= deadline:  # nothing to set up a level solver for
        return Q, 0
    settings = LMSettings(
        max_iterations=options.max_iterations,
        relative_tol=options.lm_relative_tol if relative_tol is None else relative_tol,
        absolute_tol=1e-15 * problem.weight_scale,
        linear_solver="cholesky"
        if options.linear_solver == "auto" and (graph is not None or options.backend == "gtsam")
        else options.linear_solver,
        deadline=deadline,
        memory_budget=options.memory_budget,
    )
    if graph is None and options.backend == "native":
        return native.optimize(
            problem,
            Q,
            settings,
            karcher=options.karcher,
            newton=options.newton,
            on_iteration=options.on_iteration,
            laplacian=laplacian,
        )
    return _optimize_gtsam(problem, Q, options, settings, graph)


def _optimize_gtsam(
    problem: Problem,
    Q: np.ndarray,
    options: StaircaseOptions,
    settings: LMSettings,
    graph: gtsam.NonlinearFactorGraph | None,
):
    """:func:`optimize_at` by :mod:`shonan_gtsam.lm` over GTSAM's linearization."""
    p = Q.shape[-1]
    error, point = None, None
    order = np.argsort(problem.keys)  # LM works in sorted-key order
    cache: dict[str, Any] = {}  # "values": the last Values seen, "Q": its matrices

    def matrices(values):
        """Q (n, p, p) of values, extracted once per Values object."""
        if cache.get("values") is not values:
            cache.update(values=values, Q=son_from_values(values, problem.keys))
        return cache["Q"]

    def curvature(values):
        return second_order_blocks(problem, matrices(values))[order]

    if graph is None:
        point = SharedPoint()
        graph = build_graph(problem, p, point)
        if options.karcher is not None:
            graph.add(KarcherMeanPrior(problem.keys, Q, options.karcher))
        else:  # GTSAM's error of these factors is half our cost: evaluate it vectorized
            d = problem.d
            error = lambda values: 0.5 * problem.cost(matrices(values)[:, :, :d])  # noqa: E731
    own = point is not None  # our graph: its second-order term and shared point are known
    publish = None if point is None else lambda values: point.publish(values, matrices(values))
    values, iterations, _ = levenberg_marquardt(
        graph,
        son_to_values(problem.keys, Q),
        settings,
        error,
        curvature if own and options.newton else None,
        publish,
        options.on_iteration,
        p,
    )
    return son_from_values(values, problem.keys), iterations


def _rank2_exp(w: np.ndarray, t: float) -> np.ndarray:
    """exp(t Omega_i) for Omega_i = [[0, -w_i], [w_i^T, 0]] ((p+1) x (p+1), w_i in R^p).

    Omega_i has rank 2, so exp(t Omega) = I + sin(theta) K + (1 - cos(theta)) K^2 with
    K = Omega / |w| and theta = t |w|.
    """
    n, p = w.shape
    norm = np.linalg.norm(w, axis=1)
    safe = np.where(norm > 0, norm, 1.0)
    K = np.zeros((n, p + 1, p + 1))
    K[:, :p, p] = -w / safe[:, None]
    K[:, p, :p] = w / safe[:, None]
    theta = (t * norm)[:, None, None]
    return np.eye(p + 1) + np.sin(theta) * K + (1 - np.cos(theta)) * (K @ K)


def escape(
    problem: Problem, Q: np.ndarray, certificate: Certificate, max_halvings: int = 40
) -> np.ndarray:
    """Lines 7-9: lift Q (n, p, p) to Q+ = diag(Q, 1) (eq. 27) and step along eq. 28.

    Q_i(t) = Q_i+ exp(t [[0, -v_i], [v_i^T, 0]]) with v the unit eigenvector of lambda_min
    (padded with zeros to R^p). Along it f(t) ~ f(0) + lambda_min t^2, so the step starts at
    the angle bound max_i t |v_i| = 1 and halves until the true lifted cost falls by at least
    half that model decrease. Returns Q(t) of shape (n, p + 1, p + 1).
    """
    n, p, _ = Q.shape
    d = problem.d
    Q_plus = so.embed(Q, p + 1)
    w = np.zeros((n, p))
    w[:, :d] = certificate.eigenvector
    f0 = problem.cost(Q[:, :, :d])
    lam = min(certificate.lambda_min, 0.0)
    t = 1.0 / max(np.linalg.norm(w, axis=1).max(), 1e-300)
    best, best_cost = Q_plus, f0
    for _ in range(max_halvings):
        trial = Q_plus @ _rank2_exp(w, t)
        cost = problem.cost(trial[:, :, :d])
        if cost < best_cost:
            best, best_cost = trial, cost
        if cost <= f0 + 0.5 * lam * t * t:
            return trial
        t *= 0.5
    return best


@dataclass
class _Level:
    Q: np.ndarray
    R: np.ndarray
    cost: float
    certificate: Certificate
    record: LevelRecord


def _solve_level(
    problem: Problem,
    Q: np.ndarray,
    options: StaircaseOptions,
    path: str,
    deadline: float,
    relative_tol: float | None = None,
    laplacian=None,
) -> _Level:
    """Lines 3-5 and the rounding of one level, with LM's time and iterations recorded (LM
    and the certificate stop at ``deadline``: past it the bound is what was proven by then,
    at worst 0, :func:`shonan_gtsam.certificate.trivial_certificate`)."""
    t0 = time.perf_counter()
    level = f"p = {Q.shape[-1]}"
    with progress.phase("optimize", level) as outcome:
        Q, iterations = optimize_at(
            problem, Q, options, relative_tol=relative_tol, laplacian=laplacian, deadline=deadline
        )
        outcome.text = f"{iterations} iterations"
    seconds_lm = time.perf_counter() - t0
    d = problem.d
    S = Q[:, :, :d]
    with progress.phase("rounding", level):
        R = round_solution(S)
        cost = problem.cost(R)
    tol = tolerance(problem, cost, options.rtol, options.atol)
    with progress.phase("certificate", level) as outcome:
        # The budget was checked once, when run() chose the path.
        certificate = certify(
            problem,
            S,
            slack=0.25 * tol,
            eigensolver=path,
            memory_budget=math.inf,
            eigenpair=options.eigenpair,
            deadline=deadline,
            upper=cost,
            tolerance=tol,
        )
        outcome.text = _bound_text(problem, cost, certificate)
    record = LevelRecord(
        Q.shape[-1],
        iterations,
        certificate.trace,
        certificate.lambda_min,
        certificate.lambda_lower,
        certificate.residual,
        seconds_lm,
        certificate.seconds,
    )
    return _Level(Q, R, cost, certificate, record)


def _bound_text(problem: Problem, cost: float, certificate: Certificate) -> str:
    """The certificate's bound on cost - f* (proven, or estimated) and lambda_min (the
    estimate, or its proven lower bound: :func:`shonan_gtsam.result.eigenvalue_text`), as text."""
    if certificate.proven:
        bound = f"bound {max(0.0, cost - certificate.lower_bound(problem.d, problem.n)):.3g}"
    else:
        bound = f"estimated bound {max(0.0, cost - certificate.estimated_bound):.3g}"
    return (
        f"{bound}, {eigenvalue_text(certificate.lambda_min, certificate.lambda_lower, space=' ')}"
    )


def run(
    problem: Problem,
    Q0: np.ndarray,
    options: StaircaseOptions,
    method: str = "",
    *,
    laplacian=None,
    deadline: float | None = None,
) -> Result:
    """Shonan Algorithm 2 from Q0 (n, p_min, p_min).

    Every level is certified; the result keeps the lowest-cost rounded rotations seen and the
    highest proven lower bound (each level's bound is valid for the same optimum f*), and
    its status is :func:`shonan_gtsam.result.classify`'s at the last level.

    Parameters
    ----------
    problem : the :class:`Problem`.
    Q0 : (n, p_min, p_min) the start, each block in SO(p_min).
    options : :class:`StaircaseOptions` (on the iterative eigensolver path the bounds are
        estimates and the best status is ``ESTIMATED_OPTIMAL``).
    method : the name the result reports.
    laplacian : the spectral start's factor of L - sigma I
        (:func:`shonan_gtsam.initialization.spectral_start`), offered to the first level's LM
        (:func:`shonan_gtsam.native.pcg_plan`) and released after it.
    deadline : a ``time.perf_counter()`` value (or an object that compares and subtracts as
        one) at which LM and the certificate stop; by default ``options.time_limit`` from
        this call. A level that ends past it uncertified ends the run with TIME_LIMIT (with
        STOPPED where ``deadline.stopped``: a callback's stop request, :func:`shonan_gtsam.solve`),
        its point's bound still proven.

    Returns
    -------
    Result
        The best rounded rotations, the highest bound, one :class:`LevelRecord` per level.
        Each level's phases (optimize, rounding, certificate, escape) are reported to the
        enclosing :func:`shonan_gtsam.progress.reporting` scope (:func:`shonan_gtsam.solve`'s
        ``on_phase``).
    """
    start = time.perf_counter()
    deadline = deadline_after(options.time_limit, start) if deadline is None else deadline
    n, d = problem.n, problem.d
    try:
        with factorization.deadline_scope(deadline):
            factorization.check_deadline()
            path, analysis = factorization.choose_eigensolver(
                problem, options.eigensolver, options.memory_budget
            )
    except factorization.DeadlineExceeded:  # no time to order: every certificate trivial
        path, analysis = "direct", None
    Q, levels, best_R, best_cost, lower, status = Q0, [], None, math.inf, -math.inf, None
    estimate = -math.inf

    def absorb(level: _Level) -> bool:
        """Keep the best rotations and (proven or estimated) bounds; True when the tolerance
        is met by the proven bound, or on the iterative path by the estimated one."""
        nonlocal best_R, best_cost, lower, estimate
        if level.cost < best_cost:
            best_R, best_cost = level.R, level.cost
        lower = max(lower, level.certificate.lower_bound(d, n))
        estimate = max(estimate, level.certificate.estimated_bound)
        return meets_tolerance(
            level.certificate, best_cost, tolerance_of(best_cost), lower, estimate
        )

    def tolerance_of(cost: float) -> float:
        return tolerance(problem, cost, options.rtol, options.atol)

    while status is None:
        level = _solve_level(problem, Q, options, path, deadline, laplacian=laplacian)
        if not absorb(level) and time.perf_counter() < deadline:
            # Not certified at LM's coarse tolerance: converge to a critical point (needed
            # both for the certificate and for the escape, Thm 5) and certify again.
            first = level.record
            level = _solve_level(
                problem,
                level.Q,
                options,
                path,
                deadline,
                options.refine_relative_tol,
                laplacian=laplacian,
            )
            _add_attempt(level.record, first)
            absorb(level)
        record, certificate, Q = level.record, level.certificate, level.Q
        laplacian = None
        levels.append(record)
        status = classify(
            certificate,
            best_cost,
            tolerance_of(best_cost),
            lower=lower,
            estimate=estimate,
            rounded_cost=level.cost,
            levels_left=Q.shape[-1] < options.p_max,
            can_escape=certificate.converged,
            out_of_time=time.perf_counter() >= deadline,
            stopped=getattr(deadline, "stopped", False),
        )
        if status is None:
            t0 = time.perf_counter()
            with progress.phase("escape", f"p = {Q.shape[-1]} -> {Q.shape[-1] + 1}"):
                Q = escape(problem, Q, certificate)
            record.seconds_escape = time.perf_counter() - t0
        if options.progress is not None:
            options.progress(record)
    timings = Timings(
        total=time.perf_counter() - start,
        iterations=sum(r.seconds_lm for r in levels),
        eig=sum(r.seconds_eig for r in levels),
        escape=sum(r.seconds_escape for r in levels),
    )
    assert best_R is not None  # the first level's finite cost is below inf
    return Result.build(
        best_R,
        problem.keys,
        cost=best_cost,
        status=status,
        lower_bound=lower,
        estimated_lower_bound=estimate,
        lambda_min=certificate.lambda_min,
        lambda_lower=certificate.lambda_lower,
        tolerance=tolerance_of(best_cost),
        method=method,
        levels=levels,
        timings=timings,
        factorization=factorization.summary(analysis, path),
    )


def _add_attempt(record: LevelRecord, first: LevelRecord) -> None:
    """The level's record counts its first (coarse) attempt's iterations and seconds too."""
    record.iterations += first.iterations
    record.seconds_lm += first.seconds_lm
    record.seconds_eig += first.seconds_eig
