"""``solve(problem, method=...)``: every method of the papers, one :class:`Result` type.

The Shonan presets (App. C.1) run the Riemannian staircase; the baselines (:data:`BASELINES`)
run their own algorithm and are then certified exactly like the staircase's result
(:func:`shonan_gtsam.certificate.certify_rotations`), so any two compare side by side. Every
method is an entry of :data:`shonan_gtsam.method_registry.METHODS`.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections.abc import Mapping

import gtsam
import numpy as np

from . import factorization, native, so, threads
from . import progress as _progress
from .certificate import tolerance
from .graph import key_text, rotations_from_values
from .initialization import chordal_start, random_init, spectral_start
from .lm import deadline as deadline_after
from .method_registry import CALLBACKS, METHODS, Method
from .options import (
    SolveOptions,
    _is_int,
    check_levels,
    check_reduction,
    staircase_only_error,
    with_keywords,
)
from .problem import Problem
from .result import Result, Timings, combine_statuses
from .staircase import StaircaseOptions, run

#: method -> its staircase preset (p_min None means d): a view of :data:`METHODS`.
PRESETS = {name: method.preset for name, method in METHODS.items() if method.preset is not None}


class _Baselines(Mapping):
    """name -> function of the methods of :data:`METHODS` outside the staircase, each
    function imported when it is looked up (:meth:`Method.solver`), as the registry says."""

    def __init__(self):
        self._names = tuple(name for name, method in METHODS.items() if method.function)

    def __getitem__(self, name: str):
        if name not in self._names:
            raise KeyError(name)
        return METHODS[name].solver()

    def __iter__(self):
        return iter(self._names)

    def __len__(self) -> int:
        return len(self._names)


#: Methods outside the staircase, certified the same way (certificate.certify_rotations):
#: a view of :data:`METHODS`, name -> function (imported on lookup).
BASELINES: Mapping = _Baselines()

#: The named starts (``solve(init=...)``).
INITS = ("spectral", "chordal", "random")


def solve(
    problem,
    options: SolveOptions | None = None,
    *,
    progress=None,
    on_iteration=None,
    on_phase=None,
    **keywords,
) -> Result:
    """Rotation averaging by any method of the papers, certified.

    Parameters
    ----------
    problem : :class:`Problem`; a ``gtsam.NonlinearFactorGraph`` or a list of between
        (and prior) factors, e.g. what ``gtsam.parse3DFactors`` returns (read with
        :meth:`Problem.from_graph`); or the path of a g2o / TORO file or a dataset name
        (read with :meth:`Problem.from_g2o`, information weights), or of a view graph (a 1DSfM
        ``EGs.txt`` or a relative-rotation file, :mod:`shonan_gtsam.viewgraph`, kappa = 1:
        plain least squares; with outliers use :func:`shonan_gtsam.robust.solve_robust`).
    options : :class:`shonan_gtsam.options.SolveOptions` (None: its defaults); ``keywords``
        are its fields and replace those of ``options``: ``solve(problem, method="SA")`` is
        ``solve(problem, SolveOptions(method="SA"))``; ``SolveOptions`` documents each.
        An option the method does not take (its entry of
        :data:`shonan_gtsam.method_registry.METHODS`) is a ValueError, an unknown keyword a
        TypeError.
    progress : ``progress(LevelRecord)`` after each staircase level (presets only).
    on_iteration : ``on_iteration(IterationRecord)`` after each LM step (presets only).
        A callback (of the three) that returns ``True`` (exactly ``True``; None, False or
        anything else goes on) asks the staircase to stop: its deadline becomes now, so the
        solve ends as at a time limit, with the best point and its proven bound, status
        ``Status.STOPPED`` unless that point is certified. The baselines run to their end.
    on_phase : ``on_phase(PhaseRecord)`` (:class:`shonan_gtsam.result.PhaseRecord`) as each
        phase of the solve begins and ends (setup, start, optimize, rounding, certificate,
        escape, each connected component), and, from a helper thread, after every
        :data:`shonan_gtsam.progress.HEARTBEAT_S` seconds without a record while one lasts
        (:mod:`shonan_gtsam.progress`); for every method. No two of ``on_phase``,
        ``on_iteration`` and ``progress`` run at once.

    Returns
    -------
    Result
        Rotations under the problem's keys (any int64 keys: negative ones and gtsam
        ``Symbol`` keys included; the solvers see the indices 0..n-1), with the proven
        bound and :class:`shonan_gtsam.result.Status`. Disconnected graphs are solved per
        connected component (each with its own gauge and certificate, in
        ``Result.components``; one deadline serves them all); isolated keys get NaN
        rotations and are listed in ``Result.isolated_keys``. With ``anchor`` the
        rotations are in that key's frame (R = I there, on its component); by default in
        the problem's world key's (priors), else as the solver found them.
    """
    options = with_keywords(options, SolveOptions, keywords, "solve")
    method = METHODS[options.method]
    given = [name for name, value in zip(CALLBACKS, (progress, on_iteration)) if value is not None]
    if given and method.preset is None:
        raise staircase_only_error(given, options.method)
    with threads.limited(options.threads):
        return _solve(problem, options, method, progress, on_iteration, on_phase)


def _solve(
    problem, options: SolveOptions, method: Method, progress, on_iteration, on_phase
) -> Result:
    """:func:`solve` with its options checked, under its thread limits."""
    deadline = _Deadline()
    reporter = _progress.Reporter(_stopping(on_phase, deadline))
    with _progress.reporting(reporter), _progress.phase("solve", options.method) as outcome:
        problem = as_problem(problem, reduction=options.reduction)
        check_levels(options, problem.d)
        R0 = _initial_rotations(problem, options.init)
        anchor = _anchor_index(problem, options.anchor)
        result = _solve_indexed(
            dataclasses.replace(problem, keys=np.arange(problem.n), world=None),
            options,
            method,
            R0,
            deadline,
            reporter.serialized(_stopping(progress, deadline)),
            reporter.serialized(_stopping(on_iteration, deadline)),
        )
        result = dataclasses.replace(_restore_keys(result, problem.keys), world_key=problem.world)
        if anchor is not None:
            result = _fix_gauge(result, problem, anchor)
        outcome.text = result.status.name
    return result


class _Deadline:
    """The deadline of a solve: a ``time.perf_counter()`` value (it compares and subtracts
    as that float) that every check reads when it checks (LM's loop, the staircase's, the
    certificate's :func:`shonan_gtsam.factorization.deadline_scope`). :meth:`start` sets it
    and ``limit`` ``time_limit`` seconds from now; :meth:`stop` (a callback's stop request)
    moves it (not ``limit``, the time limit alone, which the baselines take) to now and sets
    ``stopped``, which makes the staircase's status STOPPED
    (:func:`shonan_gtsam.result.classify`). A stop takes effect at the next check of LM or
    of the staircase: a start or a certificate in progress, which read the deadline as a
    float when they began, finishes first."""

    def __init__(self):
        self.at, self.limit, self.stopped = math.inf, math.inf, False

    def start(self, time_limit: float | None) -> None:
        self.limit = deadline_after(time_limit)
        if not self.stopped:
            self.at = self.limit

    def stop(self) -> None:
        self.at, self.stopped = min(self.at, time.perf_counter()), True

    def __float__(self) -> float:
        return self.at

    def __lt__(self, other) -> bool:
        return self.at < other

    def __le__(self, other) -> bool:
        return self.at <= other

    def __gt__(self, other) -> bool:
        return self.at > other

    def __ge__(self, other) -> bool:
        return self.at >= other

    def __sub__(self, other) -> float:
        return self.at - other

    def __rsub__(self, other) -> float:
        return other - self.at


def _stopping(callback, deadline: _Deadline):
    """``callback`` whose return value ``True`` stops the solve (``deadline.stop()``)."""
    if callback is None:
        return None

    def call(record) -> None:
        if callback(record) is True:
            deadline.stop()

    return call


def _anchor_index(problem: Problem, anchor) -> int | None:
    """The index of the gauge's key: ``anchor`` (a key or a ``gtsam.Symbol``), by default
    the problem's world key (None where it has none); ValueError for a key not in it."""
    if isinstance(anchor, gtsam.Symbol):
        anchor = anchor.key()
    anchor = problem.world if anchor is None else anchor
    if anchor is None:
        return None
    if anchor not in set(problem.keys.tolist()):
        raise ValueError(
            f"anchor {key_text(anchor) if _is_int(anchor) else repr(anchor)} "
            f"is not a key of the problem"
        )
    return int(np.flatnonzero(problem.keys == anchor)[0])


def as_problem(problem, *, reduction: str | None = None, caller: str = "solve") -> Problem:
    """A :class:`Problem` from what :func:`solve` accepts (see there); TypeError otherwise.

    ``reduction`` (None or ``"trace"``) is :meth:`Problem.from_graph`'s, for a graph or a
    list of factors only; ``caller`` names the entry point in the errors."""
    check_reduction(reduction)
    graph = None
    if isinstance(problem, gtsam.NonlinearFactorGraph):
        graph = problem
    elif (
        isinstance(problem, (list, tuple))
        and problem
        and all(isinstance(f, gtsam.NonlinearFactor) for f in problem)
    ):
        graph = gtsam.NonlinearFactorGraph()
        for factor in problem:
            graph.add(factor)
    if graph is not None:
        return Problem.from_graph(graph, reduction=reduction)
    if reduction is not None and isinstance(problem, (Problem, str, os.PathLike)):
        raise ValueError(
            "reduction applies to gtsam graphs and lists of factors (it reduces "
            "their noise models); a file's weights are chosen when it is read "
            "(Problem.from_g2o(path, weights=...))"
        )
    if isinstance(problem, Problem):
        return problem
    if isinstance(problem, (str, os.PathLike)):
        from .datasets import read_problem, resolve

        return read_problem(resolve(problem))
    raise TypeError(
        f"{caller}() takes a Problem, a gtsam.NonlinearFactorGraph, a list of "
        f"gtsam between factors, a g2o/TORO or view-graph path or a dataset name; "
        f"got {type(problem).__name__}"
    )


def _restore_keys(result: Result, keys: np.ndarray) -> Result:
    """The result (and its components) with index keys 0..n-1 back to the user's keys."""
    return dataclasses.replace(
        result,
        keys=keys[result.keys],
        isolated_keys=keys[result.isolated_keys],
        components=tuple(_restore_keys(part, keys) for part in result.components),
    )


def _fix_gauge(result: Result, problem: Problem, a: int) -> Result:
    """The result with R_i -> R_a^T R_i on the component of index a (so R_a = I, exactly);
    cost and certificate are invariant under this global rotation (Shonan eq. 1)."""
    key = problem.keys[a]
    if key in set(result.isolated_keys.tolist()):
        raise ValueError(f"anchor {key_text(key)} has no measurements")
    _, labels = problem.components()
    G = result.rotations[a].T.copy()

    def rotated(rotations: np.ndarray, members: np.ndarray | slice, at: int) -> np.ndarray:
        rotations = rotations.copy()
        rotations[members] = so.project_to_rotations(G @ rotations[members])
        rotations[at] = np.eye(problem.d)
        return rotations

    components = tuple(
        dataclasses.replace(
            part,
            rotations=rotated(
                part.rotations, slice(None), int(np.flatnonzero(part.keys == key)[0])
            ),
        )
        if key in set(part.keys.tolist())
        else part
        for part in result.components
    )
    return dataclasses.replace(
        result, rotations=rotated(result.rotations, labels == labels[a], a), components=components
    )


def _solve_indexed(
    problem: Problem,
    options: SolveOptions,
    method: Method,
    R0,
    deadline: _Deadline,
    progress,
    on_iteration,
) -> Result:
    """:func:`solve` on a problem whose keys are its indices 0..n-1 (GTSAM keys). One
    deadline, started here, serves every connected component."""
    rng = np.random.default_rng(options.seed)
    deadline.start(options.time_limit)
    if method.preset is not None:
        staircase = StaircaseOptions.from_solve_options(
            options, problem.d, progress=progress, on_iteration=on_iteration
        )
        init = method.init if options.init is None else options.init

        def solve_one(sub, R0_sub):
            return _initialize_and_run(sub, R0_sub, init, staircase, options.method, rng, deadline)
    else:
        solve_one = _baseline(method, options, rng, deadline)
    solve_one = _on_the_core(solve_one, options.rtol, options.atol)
    count, labels = problem.components()
    if count > 1:
        result = _solve_components(
            problem, labels, count, R0, solve_one, options.method, options.rtol, options.atol
        )
    else:
        result = solve_one(problem, R0)
    return dataclasses.replace(result, projection=problem.projection)


def _on_the_core(solve_one, rtol: float, atol: float):
    """solve_one for a connected problem, on its :attr:`Problem.proof_core` where it has
    one: the pendant trees that hold its heaviest edges (a tight prior) are then matched
    exactly (:meth:`Problem.from_core`), the optimum is the core's, and neither the solver
    nor the proof meets their weights. The result is the whole problem's (its cost, its
    tolerance: CERTIFIED only where the core's bound meets it, :func:`combine_statuses`)."""

    def solve(problem: Problem, R0):
        if problem.proof_core is None:
            return solve_one(problem, R0)
        indices, core = problem.proof_core
        part = solve_one(core, None if R0 is None else R0[indices])
        rotations = problem.from_core(part.rotations)
        cost = problem.cost(rotations)
        tol = tolerance(problem, cost, rtol, atol)
        status = combine_statuses([part.status], cost - part.lower_bound <= tol)
        return dataclasses.replace(
            part, rotations=rotations, keys=problem.keys, cost=cost, tolerance=tol, status=status
        )

    return solve


def _baseline(method: Method, options: SolveOptions, rng, deadline: _Deadline):
    """solve_one(problem, R0) for a baseline, passing the options it takes (a time limit as
    the time left until ``deadline.limit``: a baseline ignores a stop request and runs to
    its own end; :meth:`SolveOptions.validate` refused the others). The start it is given
    is timed into ``timings.init`` and ``total``."""
    init = method.init if options.init is None else options.init
    max_iterations = (
        {} if options.max_iterations is None else dict(max_iterations=options.max_iterations)
    )

    def solve_one(problem, R0):
        start = time.perf_counter()
        taken = dict(max_iterations, rtol=options.rtol, atol=options.atol)
        if "init" in method.options and init is not None:
            taken["init"] = (
                R0 if R0 is not None else _initial_point(problem, None, init, problem.d, rng)[0]
            )
        seconds_init = time.perf_counter() - start
        if options.time_limit is not None:
            taken["time_limit"] = max(0.0, deadline.limit - time.perf_counter())
        return _with_init_time(method.solver()(problem, **taken), seconds_init)

    return solve_one


def _with_init_time(result: Result, seconds_init: float) -> Result:
    """``result`` with its start's ``seconds_init`` in ``timings.init`` and ``total``."""
    return dataclasses.replace(
        result,
        timings=dataclasses.replace(
            result.timings, init=seconds_init, total=result.timings.total + seconds_init
        ),
    )


def _initialize_and_run(problem, R0, init, options, method, rng, deadline) -> Result:
    """The staircase from the initial point until ``deadline``, its initialization timed in
    the result."""
    start = time.perf_counter()
    with _progress.phase("setup", "Laplacian and ordering"):
        _prepare(problem, options, deadline)
    with _progress.phase("start", init if isinstance(init, str) else "given"):
        Q0, laplacian = _initial_point(
            problem,
            R0,
            init,
            options.p_min,
            rng,
            options.eigensolver,
            options.memory_budget,
            deadline,
        )
    if options.backend != "native" or not native.blocks_are_d_by_d(problem.d, options.p_min):
        laplacian = None  # it cannot precondition the first level: not kept
    seconds_init = time.perf_counter() - start
    return _with_init_time(
        run(problem, Q0, options, method, laplacian=laplacian, deadline=deadline), seconds_init
    )


def _prepare(problem: Problem, options, deadline: float) -> None:
    """The Laplacian and the ordering and symbolic analysis, cached on ``problem``, that the
    start and every certificate share (:func:`shonan_gtsam.factorization.choose_eigensolver`),
    until ``deadline``: past it the start and the staircase meet it themselves."""
    try:
        with factorization.deadline_scope(deadline):
            factorization.check_deadline()
            factorization.choose_eigensolver(problem, options.eigensolver, options.memory_budget)
    except factorization.DeadlineExceeded:
        pass


def _initial_rotations(problem: Problem, init):
    """Rotations (n, d, d) of an explicit init, or None for the named ones (and None)."""
    if init is None:
        return None
    if isinstance(init, str):  # a named start (SolveOptions.validate checked the name)
        return None
    if isinstance(init, gtsam.Values):
        return rotations_from_values(init, problem.keys, problem.d, problem.world)
    return so.check_rotations(init, (problem.n, problem.d, problem.d), "initial rotations")


def _initial_point(
    problem: Problem,
    R0,
    init,
    p: int,
    rng,
    eigensolver: str = "auto",
    memory_budget: float | None = None,
    deadline: float = math.inf,
):
    """(Q0 (n, p, p), the spectral or chordal start's Laplacian factor or None); those
    starts stop at ``deadline`` with their current estimate, rounded."""
    if R0 is not None:
        return so.embed(R0, p), None
    if init == "random":
        return random_init(problem, p, rng), None
    if init == "chordal":
        R, factor = chordal_start(
            problem, eigensolver=eigensolver, memory_budget=memory_budget, deadline=deadline
        )
        return so.embed(R, p), factor
    R, factor = spectral_start(
        problem, eigensolver=eigensolver, memory_budget=memory_budget, deadline=deadline
    )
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
        with _progress.phase(
            "component", f"{k + 1} of {len(solved)}, n = {len(indices)}"
        ) as outcome:
            result = solve_one(problem.subproblem(indices), None if R0 is None else R0[indices])
            outcome.text = result.status.name
        rotations[indices] = result.rotations
        components.append(result)
    cost = sum(r.cost for r in components)
    lower = sum(r.lower_bound for r in components)
    tol = tolerance(problem, cost, rtol, atol)
    return Result.build(
        rotations,
        problem.keys,
        cost=cost,
        status=combine_statuses([r.status for r in components], cost - lower <= tol),
        lower_bound=lower,
        estimated_lower_bound=sum(r.estimated_lower_bound for r in components),
        lambda_min=_smallest([r.lambda_min for r in components]),
        lambda_lower=_smallest([r.lambda_lower for r in components]),
        tolerance=tol,
        method=method,
        levels=[level for r in components for level in r.levels],
        timings=Timings(total=time.perf_counter() - start),
        components=components,
        isolated_keys=isolated,
    )


def _smallest(values: list[float]) -> float:
    """The smallest of the components' eigenvalues (C is block diagonal over them), NaN
    where one of them is unknown."""
    return float(np.min(values))  # NaN propagates
