"""``solve(problem, method=...)``: every method of the papers, one :class:`Result` type.

The Shonan presets (App. C.1) run the Riemannian staircase; the baselines (:data:`BASELINES`)
run their own algorithm and are then certified exactly like the staircase's result
(:func:`shonan_gtsam.certificate.certify_rotations`), so any two compare side by side.
"""
from __future__ import annotations

import dataclasses
import inspect
import math
import numbers
import os
import time

import gtsam
import numpy as np

from . import factorization, native, so
from . import progress as _progress
from .averaging import multiple as hartley
from .baselines.bcd import solve_bcd
from .baselines.cycle import solve_cycle
from .baselines.local import solve_lm
from .baselines.primal_dual import solve_primal_dual
from .initialization import chordal_start, random_init, spectral_start
from .lm import deadline as deadline_after
from .threads import one_blas_thread
from .graph import key_text, rotations_from_values
from .problem import Problem
from .result import Result, Status
from .certificate import check_tolerances, tolerance
from .staircase import StaircaseOptions, run

#: method -> staircase options; p_min None means d. SA starts at p = 5, SL at p = d
#: ("starting low"); S3/S4/S5 optimize one level only (no guarantee; the certificate is
#: still reported); SK is SA with the Karcher-mean gauge prior at every level (weight 1),
#: whose dense Hessian term the Woodbury solver keeps out of the sparse factorization
#: (measured faster than PCG and than GTSAM's dense Cholesky: docs/performance.md).
PRESETS = {
    "SA": dict(p_min=5, p_max=30),
    "SL": dict(p_min=None, p_max=30),
    "S3": dict(p_min=3, p_max=3),
    "S4": dict(p_min=4, p_max=4),
    "S5": dict(p_min=5, p_max=5),
    "SK": dict(p_min=5, p_max=30, karcher=1.0, linear_solver="woodbury"),
}

#: Methods outside the staircase, certified the same way (certificate.certify_rotations).
BASELINES = {
    "LM": solve_lm,
    "BD": solve_bcd,
    "RAveSS": solve_primal_dual,
    "C-RAveSS": solve_cycle,
    "govindu": hartley.govindu,
    "chordal-linear": hartley.chordal_linear,
    "block-jacobi": hartley.block_jacobi,
    "l1-weiszfeld": hartley.l1_weiszfeld,
}

#: The named starts (``solve(init=...)``).
INITS = ("spectral", "chordal", "random")

#: Default start of each method that takes one (the others have their own, e.g. BD: Z = I).
_DEFAULT_INIT = {"LM": "spectral"}


@one_blas_thread
def solve(problem, *, method: str = "SL", init=None, seed: int | None = None,
          anchor: int | None = None, p_min: int | None = None, p_max: int | None = None,
          rtol: float = 1e-6, atol: float = 1e-14, time_limit: float | None = None,
          linear_solver: str | None = None, karcher: float | None = None,
          max_iterations: int | None = None, progress=None, backend: str | None = None,
          on_iteration=None, on_phase=None, eigensolver: str | None = None,
          memory_budget: float | None = None, reduction: str | None = None,
          eigenpair: bool | None = None) -> Result:
    """Rotation averaging by any method of the papers, certified.

    Parameters
    ----------
    problem : :class:`Problem`; a ``gtsam.NonlinearFactorGraph`` or a list of between
        (and prior) factors, e.g. what ``gtsam.parse3DFactors`` returns (read with
        :meth:`Problem.from_graph`); or the path of a g2o / TORO file or a dataset name
        (read with :meth:`Problem.from_g2o`, information weights), or of a view graph (a 1DSfM
        ``EGs.txt`` or a relative-rotation file, :mod:`shonan_gtsam.viewgraph`, kappa = 1:
        plain least squares; with outliers use :func:`shonan_gtsam.robust.solve_robust`).
    method : a key of :data:`PRESETS` (``"SL"`` by default) or of :data:`BASELINES`.
    init : None (the method's default: spectral for the staircase and LM), ``"spectral"``
        (eigenvectors of the connection Laplacian, rounded), ``"chordal"`` (the anchored
        chordal relaxation refined to those eigenvectors with its one factorization,
        :func:`shonan_gtsam.initialization.chordal_start`), ``"random"`` (Haar-random,
        seeded by ``seed``; at p_min for the staircase), an (n, d, d) array of rotations in
        index order, or ``gtsam.Values`` of Rot2/Rot3 or Pose2/Pose3 (their rotations) under
        the keys. A method without a start (C-RAveSS, RAveSS, govindu, chordal-linear)
        raises if one is given.
    reduction : for a gtsam graph or list of factors (:meth:`Problem.from_graph`): None
        (anisotropic rotation noise is an error) or ``"trace"`` (kappa = r / tr(Sigma_rot)).
    anchor : the gauge (a key, or a ``gtsam.Symbol``). The cost is invariant under
        R_i -> G R_i (one G per connected component), so the optimum is a set of rotations
        up to that global rotation. With
        ``anchor=KEY`` the returned rotations are expressed in the frame of that key:
        R_KEY = I (on its component), as SE-Sync reports them. By default it is the
        problem's world key when it has one (prior factors, :meth:`Problem.from_graph`),
        and otherwise the gauge is left as the solver found it (arbitrary).
    p_min, p_max, linear_solver, karcher, progress, backend, on_iteration : staircase
        options (a preset's values are its defaults); see
        :class:`shonan_gtsam.staircase.StaircaseOptions`. ``backend`` is ``"native"`` (the
        default: each level solved in C++) or ``"gtsam"`` (GTSAM's linearization of the
        Shonan factors); ``on_iteration(IterationRecord)`` is called after each LM step.
    on_phase : ``on_phase(PhaseRecord)`` (:class:`shonan_gtsam.result.PhaseRecord`) as each
        phase of the solve begins and ends (setup, start, optimize, rounding, certificate,
        escape, each connected component), and, from a helper thread, after every
        :data:`shonan_gtsam.progress.HEARTBEAT_S` seconds without a record while one lasts
        (:mod:`shonan_gtsam.progress`); for every method. No two of ``on_phase``,
        ``on_iteration`` and ``progress`` run at once.
    eigenpair : staircase option: True computes the certificate's eigenpair at every level
        (``Result.lambda_min`` reported); by default only where an escape uses it, and
        ``Result.lambda_lower`` (proven) bounds lambda_min where it is not computed. The
        baselines' certificate always computes it.
    eigensolver, memory_budget : staircase options too: the path of the spectral
        initialization and of every certificate, ``"auto"`` (default: the sparse Cholesky,
        proven, when its predicted memory fits ``memory_budget`` bytes, by default half the
        available memory; else LOBPCG), ``"direct"`` or ``"iterative"`` (LOBPCG: estimated,
        status ``ESTIMATED_OPTIMAL`` at best, never certified). ``MemoryError`` names the
        bytes needed when the path cannot fit.
    rtol, atol : the suboptimality tolerance max(rtol f, atol m median(kappa)) of every method;
        atol = 1e-14 is the double-precision floor (docs/certification.md), 0 for a purely
        relative tolerance.
    time_limit : seconds for the whole call, every connected component included: passed to
        the methods that take it (the staircase, BD, RAveSS), an error for the others. The
        staircase's limit counts the spectral start and is checked inside LM: a run past it
        certifies its last point without an eigenpair and ends with TIME_LIMIT unless that
        certifies.
    max_iterations : passed to the methods that take it (the staircase's LM, RAveSS, LM).

    Returns
    -------
    Result
        Rotations under the problem's keys (any int64 keys: negative ones and gtsam
        ``Symbol`` keys included; the solvers see the indices 0..n-1). Disconnected graphs
        are solved per connected component (each with its own gauge and certificate, in
        ``Result.components``); isolated keys get NaN rotations and are listed in
        ``Result.isolated_keys``.
    """
    check_tolerances(rtol, atol)
    reporter = _progress.Reporter(on_phase)
    with _progress.reporting(reporter), _progress.phase("solve", method) as outcome:
        problem = as_problem(problem, reduction=reduction)
        _check_levels(problem.d, method, p_min, p_max)
        R0 = _initial_rotations(problem, init)
        if isinstance(anchor, gtsam.Symbol):
            anchor = anchor.key()
        anchor = problem.world if anchor is None else anchor
        if anchor is not None and anchor not in set(problem.keys.tolist()):
            raise ValueError(f"anchor {key_text(anchor) if _is_int(anchor) else repr(anchor)} "
                             f"is not a key of the problem")
        result = _solve_indexed(
            dataclasses.replace(problem, keys=np.arange(problem.n), world=None),
            method=method, R0=R0, init=init, seed=seed, p_min=p_min, p_max=p_max, rtol=rtol,
            atol=atol, time_limit=time_limit, linear_solver=linear_solver, karcher=karcher,
            max_iterations=max_iterations, progress=reporter.serialized(progress),
            backend=backend, on_iteration=reporter.serialized(on_iteration),
            eigensolver=eigensolver, memory_budget=memory_budget, eigenpair=eigenpair)
        _restore_keys(result, problem.keys)
        result.world_key = problem.world
        if anchor is not None:
            _fix_gauge(result, problem, int(np.flatnonzero(problem.keys == anchor)[0]))
        outcome.text = result.status.name
    return result


def as_problem(problem, *, reduction: str | None = None, caller: str = "solve") -> Problem:
    """A :class:`Problem` from what :func:`solve` accepts (see there); TypeError otherwise.

    ``reduction`` (None or ``"trace"``) is :meth:`Problem.from_graph`'s, for a graph or a
    list of factors only; ``caller`` names the entry point in the errors."""
    if reduction not in (None, "trace"):
        raise ValueError(f"reduction must be None or 'trace', got {reduction!r}")
    graph = None
    if isinstance(problem, gtsam.NonlinearFactorGraph):
        graph = problem
    elif isinstance(problem, (list, tuple)) and problem and all(
            isinstance(f, gtsam.NonlinearFactor) for f in problem):
        graph = gtsam.NonlinearFactorGraph()
        for factor in problem:
            graph.add(factor)
    if graph is not None:
        return Problem.from_graph(graph, reduction=reduction)
    if reduction is not None and isinstance(problem, (Problem, str, os.PathLike)):
        raise ValueError("reduction applies to gtsam graphs and lists of factors (it reduces "
                         "their noise models); a file's weights are chosen when it is read "
                         "(Problem.from_g2o(path, weights=...))")
    if isinstance(problem, Problem):
        return problem
    if isinstance(problem, (str, os.PathLike)):
        from .datasets import read_view_graph, resolve, view_graph_format
        path = resolve(problem)
        if view_graph_format(path) is not None:
            return read_view_graph(path).problem()
        return Problem.from_g2o(path)
    raise TypeError(f"{caller}() takes a Problem, a gtsam.NonlinearFactorGraph, a list of "
                    f"gtsam between factors, a g2o/TORO or view-graph path or a dataset name; "
                    f"got {type(problem).__name__}")


def _is_int(value) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _check_levels(d: int, method: str, p_min, p_max) -> None:
    """ValueError for a level below d, a non-integer level, or p_max below the (preset's)
    p_min: the staircase's levels are p >= d (Shonan Sec. 4)."""
    for name, value in (("p_min", p_min), ("p_max", p_max)):
        if value is None:
            continue
        if not _is_int(value):
            raise ValueError(f"{name} must be an integer >= d = {d}, got {value!r}")
        if value < d:
            raise ValueError(f"{name} = {value} is below d = {d}: the staircase's levels are "
                             f"p >= d")
    if method in PRESETS and p_max is not None:
        low = p_min if p_min is not None else max(PRESETS[method]["p_min"] or d, d)
        if p_max < low:
            start = "" if p_min is not None else f" (method {method} starts at p = {low})"
            raise ValueError(f"p_max = {p_max} is below p_min = {low}{start}")


def _restore_keys(result: Result, keys: np.ndarray) -> None:
    """Index keys 0..n-1 of a result (and its components) back to the user's keys."""
    result.keys = keys[result.keys]
    result.isolated_keys = keys[result.isolated_keys]
    for part in result.components:
        _restore_keys(part, keys)


def _fix_gauge(result: Result, problem: Problem, a: int) -> None:
    """R_i -> R_a^T R_i on the component of index a (so R_a = I, exactly); cost and
    certificate are invariant under this global rotation (Shonan eq. 1)."""
    key = problem.keys[a]
    if key in set(result.isolated_keys.tolist()):
        raise ValueError(f"anchor {key_text(key)} has no measurements")
    _, labels = problem.components()
    members = labels == labels[a]
    G = result.rotations[a].T.copy()
    result.rotations = result.rotations.copy()
    result.rotations[members] = so.project_to_rotations(G @ result.rotations[members])
    result.rotations[a] = np.eye(problem.d)
    for part in result.components:
        if key in set(part.keys.tolist()):
            part.rotations = so.project_to_rotations(G @ part.rotations)
            part.rotations[np.flatnonzero(part.keys == key)[0]] = np.eye(problem.d)


def _solve_indexed(problem: Problem, *, method, R0, init, seed, p_min, p_max, rtol, atol,
                   time_limit, linear_solver, karcher, max_iterations, progress,
                   backend, on_iteration, eigensolver, memory_budget, eigenpair) -> Result:
    """:func:`solve` on a problem whose keys are its indices 0..n-1 (GTSAM keys). One
    deadline serves every connected component."""
    rng = np.random.default_rng(seed)
    deadline = deadline_after(math.inf if time_limit is None else time_limit)
    if method in PRESETS:
        options = _staircase_options(problem, PRESETS[method], p_min=p_min, p_max=p_max,
                                     rtol=rtol, atol=atol, time_limit=time_limit,
                                     linear_solver=linear_solver, karcher=karcher,
                                     max_iterations=max_iterations, progress=progress,
                                     backend=backend, on_iteration=on_iteration,
                                     eigensolver=eigensolver, memory_budget=memory_budget,
                                     eigenpair=eigenpair)
        init = "spectral" if init is None else init

        def solve_one(sub, R0_sub):
            return _initialize_and_run(sub, R0_sub, init, options, method, rng, deadline)
    elif method in BASELINES:
        staircase_only = dict(p_min=p_min, p_max=p_max, linear_solver=linear_solver,
                              karcher=karcher, progress=progress, backend=backend,
                              on_iteration=on_iteration, eigensolver=eigensolver,
                              memory_budget=memory_budget, eigenpair=eigenpair)
        given = [name for name, value in staircase_only.items() if value is not None]
        if given:
            raise ValueError(f"{', '.join(given)}: options of the staircase presets, not of "
                             f"method {method!r}")
        extra = dict(time_limit=time_limit, max_iterations=max_iterations)
        solve_one = _baseline(method, init, rng, deadline if time_limit is not None else None,
                              rtol=rtol, atol=atol,
                              **{k: v for k, v in extra.items() if v is not None})
    else:
        raise ValueError(f"unknown method {method!r}; choose from "
                         f"{list(PRESETS) + list(BASELINES)}")
    solve_one = _on_the_core(solve_one, rtol, atol)
    count, labels = problem.components()
    if count > 1:
        result = _solve_components(problem, labels, count, R0, solve_one, method, rtol, atol)
    else:
        result = solve_one(problem, R0)
    result.projection = problem.projection
    return result


def _on_the_core(solve_one, rtol: float, atol: float):
    """solve_one for a connected problem, on its :attr:`Problem.proof_core` where it has
    one: the pendant trees that hold its heaviest edges (a tight prior) are then matched
    exactly (:meth:`Problem.from_core`), the optimum is the core's, and neither the solver
    nor the proof meets their weights. The result is the whole problem's (its cost, its
    tolerance: CERTIFIED only where the core's bound meets it)."""
    def solve(problem: Problem, R0):
        if problem.proof_core is None:
            return solve_one(problem, R0)
        indices, core = problem.proof_core
        part = solve_one(core, None if R0 is None else R0[indices])
        rotations = problem.from_core(part.rotations)
        cost = problem.cost(rotations)
        tol = tolerance(problem, cost, rtol, atol)
        status = part.status
        if status is Status.CERTIFIED and cost - part.lower_bound > tol:
            status = Status.PRECISION_LIMIT
        return dataclasses.replace(part, rotations=rotations, keys=problem.keys, cost=cost,
                                   tolerance=tol, status=status,
                                   certified=status is Status.CERTIFIED)
    return solve


def _staircase_options(problem: Problem, preset: dict, *, rtol, atol, time_limit,
                       progress, on_iteration, **overrides) -> StaircaseOptions:
    """A preset's staircase options, with the caller's non-None overrides."""
    settings = dict(preset)
    settings.update({k: v for k, v in overrides.items() if v is not None})
    low = problem.d if settings["p_min"] is None else settings["p_min"]
    settings["p_min"] = max(low, problem.d)
    settings["p_max"] = max(settings["p_max"], settings["p_min"])
    return StaircaseOptions(rtol=rtol, atol=atol, progress=progress, on_iteration=on_iteration,
                            time_limit=math.inf if time_limit is None else time_limit,
                            **settings)


def _baseline(method: str, init, rng, deadline: float | None, **options):
    """solve_one(problem, R0) for a baseline, passing only the options it takes (a time
    limit as the time left until ``deadline``)."""
    function = BASELINES[method]
    accepted = inspect.signature(function).parameters
    unknown = [name for name in options if name not in accepted]
    if unknown:
        raise ValueError(f"method {method!r} takes no {', '.join(unknown)}")
    takes_init = "init" in accepted
    if init is not None and not takes_init:
        raise ValueError(f"method {method!r} takes no initialization")
    init = _DEFAULT_INIT.get(method) if init is None else init

    def solve_one(problem, R0):
        if deadline is not None:
            options["time_limit"] = max(0.0, deadline - time.perf_counter())
        if takes_init and init is not None:
            start = R0 if R0 is not None else _initial_point(problem, None, init, problem.d,
                                                             rng)[0]
            return function(problem, init=start, **options)
        return function(problem, **options)
    return solve_one


def _initialize_and_run(problem, R0, init, options, method, rng, deadline) -> Result:
    """The staircase from the initial point until ``deadline``, its initialization timed in
    the result."""
    start = time.perf_counter()
    with _progress.phase("setup", "Laplacian and ordering"):
        _prepare(problem, options, deadline)
    with _progress.phase("start", init if isinstance(init, str) else "given"):
        Q0, laplacian = _initial_point(problem, R0, init, options.p_min, rng,
                                       options.eigensolver, options.memory_budget, deadline)
    if options.backend != "native" or not native.blocks_are_d_by_d(problem.d, options.p_min):
        laplacian = None   # it cannot precondition the first level: not kept
    seconds_init = time.perf_counter() - start
    result = run(problem, Q0, options, method, laplacian=laplacian, deadline=deadline)
    result.timings["init"] = seconds_init
    result.timings["total"] += seconds_init
    return result


def _prepare(problem: Problem, options, deadline: float) -> None:
    """The Laplacian and the ordering and symbolic analysis, cached on ``problem``, that the
    start and every certificate share (:func:`shonan_gtsam.factorization.choose_eigensolver`),
    until ``deadline``: past it the start and the staircase meet it themselves."""
    try:
        with factorization.deadline_scope(deadline):
            factorization.check_deadline()
            factorization.choose_eigensolver(problem, options.eigensolver,
                                             options.memory_budget)
    except factorization.DeadlineExceeded:
        pass


def _initial_rotations(problem: Problem, init):
    """Rotations (n, d, d) of an explicit init, or None for the named ones (and None)."""
    if init is None:
        return None
    if isinstance(init, str):
        if init not in INITS:
            raise ValueError(f"init must be one of {INITS}, rotations or Values; got {init!r}")
        return None
    if isinstance(init, gtsam.Values):
        return rotations_from_values(init, problem.keys, problem.d, problem.world)
    return so.check_rotations(init, (problem.n, problem.d, problem.d), "initial rotations")


def _initial_point(problem: Problem, R0, init, p: int, rng, eigensolver: str = "auto",
                   memory_budget: float | None = None, deadline: float = math.inf):
    """(Q0 (n, p, p), the spectral or chordal start's Laplacian factor or None); those
    starts stop at ``deadline`` with their current estimate, rounded."""
    if R0 is not None:
        return so.embed(R0, p), None
    if init == "random":
        return random_init(problem, p, rng), None
    if init == "chordal":
        R, factor = chordal_start(problem, eigensolver=eigensolver, memory_budget=memory_budget,
                                  deadline=deadline)
        return so.embed(R, p), factor
    R, factor = spectral_start(problem, eigensolver=eigensolver, memory_budget=memory_budget,
                               deadline=deadline)
    return so.embed(R, p), factor


def _solve_components(problem, labels, count, R0, solve_one, method, rtol, atol) -> Result:
    """Solve each connected component with edges on its own and assemble the result."""
    start = time.perf_counter()
    n, d = problem.n, problem.d
    rotations = np.full((n, d, d), np.nan)
    sizes = np.bincount(labels, minlength=count)
    components, isolated = [], problem.keys[sizes[labels] == 1]
    solved = np.flatnonzero(sizes > 1)
    for k, label in enumerate(solved):
        indices = np.flatnonzero(labels == label)
        with _progress.phase("component", f"{k + 1} of {len(solved)}, n = {len(indices)}") \
                as outcome:
            result = solve_one(problem.subproblem(indices),
                               None if R0 is None else R0[indices])
            outcome.text = result.status.name
        rotations[indices] = result.rotations
        components.append(result)
    cost = sum(r.cost for r in components)
    lower = sum(r.lower_bound for r in components)
    tol = tolerance(problem, cost, rtol, atol)
    status = _combined_status([r.status for r in components], cost - lower <= tol)
    result = Result(rotations=rotations, keys=problem.keys, cost=cost, lower_bound=lower,
                    lambda_min=_smallest([r.lambda_min for r in components]),
                    lambda_lower=_smallest([r.lambda_lower for r in components]),
                    certified=status is Status.CERTIFIED,
                    status=status, p=max(r.p for r in components), method=method,
                    tolerance=tol,
                    levels=[level for r in components for level in r.levels],
                    timings={"total": time.perf_counter() - start},
                    estimated_lower_bound=sum(r.estimated_lower_bound for r in components))
    result.components, result.isolated_keys = components, isolated
    return result


def _smallest(values: list[float]) -> float:
    """The smallest of the components' eigenvalues (C is block diagonal over them), NaN
    where one of them is unknown."""
    return float(np.min(values))   # NaN propagates


def _combined_status(statuses: list[Status], within: bool) -> Status:
    """The status of components solved apart, judged on the total: f* is the sum of their
    optima and the bound the sum of their bounds, so the problem is CERTIFIED only when every
    bound is proven and their sum is ``within`` the whole problem's tolerance. Otherwise the
    first component's status that is not CERTIFIED, or PRECISION_LIMIT when each component
    met its own tolerance but not their sum the total's (a component near f = 0 certified
    at its absolute floor)."""
    if all(status is Status.CERTIFIED for status in statuses):
        return Status.CERTIFIED if within else Status.PRECISION_LIMIT
    return next(status for status in statuses if status is not Status.CERTIFIED)
