"""``solve(problem, method=...)``: the Shonan presets of the paper (App. C.1) on any input."""
from __future__ import annotations

import math
import time

import gtsam
import numpy as np

from . import so
from .averaging import multiple as hartley
from .baselines.cycle import solve_cycle
from .initialization import random_init, spectral_init
from .problem import Problem
from .result import Result, Status
from .staircase import StaircaseOptions, run, tolerance

#: method -> (p_min, p_max); None means d. SA starts at p = 5, SL at p = d ("starting low");
#: S3/S4/S5 optimize one level only (no guarantee; the certificate is still reported).
PRESETS = {
    "SA": (5, 30),
    "SL": (None, 30),
    "S3": (3, 3),
    "S4": (4, 4),
    "S5": (5, 5),
}

#: Methods outside the staircase, certified the same way (staircase.certify_rotations).
BASELINES = {
    "C-RAveSS": solve_cycle,
    "govindu": hartley.govindu,
    "chordal-linear": hartley.chordal_linear,
    "block-jacobi": hartley.block_jacobi,
    "l1-weiszfeld": hartley.l1_weiszfeld,
}


def solve(problem, *, method: str = "SL", init="spectral", seed: int | None = None,
          p_min: int | None = None, p_max: int | None = None, rtol: float = 1e-6,
          atol: float = 1e-10, time_limit: float | None = None,
          linear_solver: str = "cholesky", karcher: float | None = None,
          max_iterations: int = 100, progress=None) -> Result:
    """Certifiably optimal rotation averaging.

    Parameters
    ----------
    problem : :class:`Problem`, or a ``gtsam.NonlinearFactorGraph`` of between factors
        (read with :meth:`Problem.from_graph`).
    method : a key of :data:`PRESETS` (``"SL"`` by default) or of :data:`BASELINES`
        (``"C-RAveSS"``: closed form for cycle graphs).
    init : ``"spectral"`` (eigenvectors of the connection Laplacian, rounded; embedded at
        p_min), ``"random"`` (Haar-random SO(p_min)^n, seeded by ``seed``), an (n, d, d)
        array of rotations in index order, or ``gtsam.Values`` of Rot2/Rot3 under the keys.
    rtol, atol, time_limit, linear_solver, karcher, max_iterations, progress : see
        :class:`shonan_gtsam.staircase.StaircaseOptions`.

    Returns
    -------
    Result
        Disconnected graphs are solved per connected component (each with its own gauge
        and certificate, in ``Result.components``); isolated keys get NaN rotations and are
        listed in ``Result.isolated_keys``.
    """
    if isinstance(problem, gtsam.NonlinearFactorGraph):
        problem = Problem.from_graph(problem)
    if method in BASELINES:
        return BASELINES[method](problem, rtol=rtol, atol=atol)
    if method not in PRESETS:
        raise ValueError(f"unknown method {method!r}; choose from "
                         f"{sorted(PRESETS) + sorted(BASELINES)}")
    low, high = PRESETS[method]
    low = problem.d if low is None else low
    p_min = max(low if p_min is None else p_min, problem.d)
    p_max = max(high if p_max is None else p_max, p_min)
    options = StaircaseOptions(p_min=p_min, p_max=p_max, rtol=rtol, atol=atol,
                               time_limit=math.inf if time_limit is None else time_limit,
                               linear_solver=linear_solver, karcher=karcher,
                               max_iterations=max_iterations, progress=progress)
    R0 = _initial_rotations(problem, init)
    rng = np.random.default_rng(seed)
    count, labels = problem.components()
    if count > 1:
        return _solve_components(problem, labels, count, R0, init, options, method, rng)
    return _initialize_and_run(problem, R0, init, options, method, rng)


def _initialize_and_run(problem, R0, init, options, method, rng) -> Result:
    """The staircase from the initial point, its initialization timed in the result."""
    start = time.perf_counter()
    Q0 = _initial_point(problem, R0, init, options.p_min, rng)
    seconds_init = time.perf_counter() - start
    result = run(problem, Q0, options, method)
    result.timings["init"] = seconds_init
    result.timings["total"] += seconds_init
    return result


def _initial_rotations(problem: Problem, init):
    """Rotations (n, d, d) of an explicit init, or None for the named ones."""
    if isinstance(init, str):
        if init not in ("spectral", "random"):
            raise ValueError(f"init must be 'spectral', 'random', rotations or Values; got {init!r}")
        return None
    if isinstance(init, gtsam.Values):
        get = init.atRot3 if problem.d == 3 else init.atRot2
        missing = [int(k) for k in problem.keys if not init.exists(int(k))]
        if missing:
            raise ValueError(f"initial Values lack keys {missing[:5]}")
        return np.array([get(int(k)).matrix() for k in problem.keys])
    R0 = np.asarray(init, dtype=float)
    if R0.shape != (problem.n, problem.d, problem.d):
        raise ValueError(f"initial rotations must have shape {(problem.n, problem.d, problem.d)}")
    if len(so.rotation_errors(R0, 1e-6)):
        raise ValueError("initial rotations must be rotation matrices")
    return R0


def _initial_point(problem: Problem, R0, init, p: int, rng) -> np.ndarray:
    if R0 is not None:
        return so.embed(R0, p)
    if init == "random":
        return random_init(problem, p, rng)
    return so.embed(spectral_init(problem), p)


def _solve_components(problem, labels, count, R0, init, options, method, rng) -> Result:
    """Solve each connected component with edges on its own and assemble the result."""
    start = time.perf_counter()
    n, d = problem.n, problem.d
    rotations = np.full((n, d, d), np.nan)
    sizes = np.bincount(labels, minlength=count)
    components, isolated = [], problem.keys[sizes[labels] == 1]
    for label in np.flatnonzero(sizes > 1):
        indices = np.flatnonzero(labels == label)
        sub = problem.subproblem(indices)
        result = _initialize_and_run(sub, None if R0 is None else R0[indices], init, options,
                                     method, rng)
        rotations[indices] = result.rotations
        components.append(result)
    cost = sum(r.cost for r in components)
    lower = sum(r.lower_bound for r in components)
    certified = all(r.certified for r in components)
    status = Status.CERTIFIED if certified else next(r.status for r in components
                                                     if not r.certified)
    result = Result(rotations=rotations, keys=problem.keys, cost=cost, lower_bound=lower,
                    lambda_min=min(r.lambda_min for r in components), certified=certified,
                    status=status, p=max(r.p for r in components), method=method,
                    tolerance=tolerance(problem, cost, options.rtol, options.atol),
                    levels=[level for r in components for level in r.levels],
                    timings={"total": time.perf_counter() - start})
    result.components, result.isolated_keys = components, isolated
    return result
