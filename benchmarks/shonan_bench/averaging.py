"""``averaging`` suite: Hartley et al.'s methods (see :mod:`shonan_bench`)."""

from __future__ import annotations

import time
from functools import partial

import gtsam
import numpy as np
from scipy.spatial.transform import Rotation

from shonan_gtsam import _core, averaging, so
from shonan_gtsam.averaging import quaternion, single
from shonan_gtsam.methods import solve
from shonan_gtsam.problem import Problem

from .common import DATASETS, median_time


def bench_single_means(n: int, repeats: int) -> list[dict]:
    """Each single-rotation mean on n rotations about a random centre (rotation vectors
    ~ N(0, 0.2^2) per axis), with random weights."""
    rng = np.random.default_rng(0)
    center = so.random_rotations(1, 3, rng)[0]
    R = center @ Rotation.from_rotvec(0.2 * rng.standard_normal((n, 3))).as_matrix()
    w = rng.uniform(0.5, 2.0, n)
    q = quaternion.from_rotations(R)
    rows = []
    for (metric, order), algorithms in averaging.ALGORITHMS.items():
        for algorithm in algorithms:
            seconds, out = median_time(
                partial(
                    averaging.mean, R, metric=metric, order=order, weights=w, algorithm=algorithm
                ),
                repeats,
            )
            core = (
                single.core_metric(metric),
                order,
                single.core_algorithm(metric, order, algorithm)[1],
            )
            core_seconds, _ = median_time(
                partial(_core.averaging.mean, q, w, *core, None, 1e-10, 1000), repeats
            )
            error = np.degrees(averaging.distances(out.rotation[None], center)[0])
            rows.append(
                dict(
                    mean=f"{metric} L{order} ({algorithm})",
                    seconds=seconds,
                    core_seconds=core_seconds,
                    iterations=out.iterations,
                    converged=out.converged,
                    cost=out.cost,
                    error=error,
                )
            )
    return rows


def bench_multiple(name: str = "sphere2500") -> list[dict]:
    """SL and the multiple-averaging baselines on a bundled dataset, one run each."""
    problem = Problem.from_g2o(gtsam.findExampleDataFile(DATASETS[name]))
    start = time.perf_counter()
    sl = solve(problem, method="SL")
    rows = [_multiple_row("SL", time.perf_counter() - start, sl, sl)]
    runs = {
        "govindu": lambda: solve(problem, method="govindu"),
        "govindu (unsigned)": lambda: averaging.govindu(problem, signs=False),
        "chordal-linear": lambda: solve(problem, method="chordal-linear"),
        "block-jacobi": lambda: solve(problem, method="block-jacobi"),
        "l1-weiszfeld": lambda: solve(problem, method="l1-weiszfeld"),
    }
    for label, run in runs.items():
        start = time.perf_counter()
        result = run()
        rows.append(_multiple_row(label, time.perf_counter() - start, result, sl))
    start = time.perf_counter()
    init = averaging.chordal_linear(problem).rotations
    result = averaging.l1_weiszfeld(problem, init=init)
    rows.append(
        _multiple_row("l1-weiszfeld from chordal-linear", time.perf_counter() - start, result, sl)
    )
    for row in rows:
        row["l1"] = averaging.multiple_cost(problem, row.pop("rotations"), order=1)
    return rows


def _multiple_row(label, seconds, result, sl) -> dict:
    aligned = averaging.align(result.rotations, sl.rotations)
    error = np.degrees(averaging.distances(np.swapaxes(aligned, 1, 2) @ sl.rotations, np.eye(3)))
    return dict(
        method=label,
        seconds=seconds,
        f=result.cost,
        excess=result.cost / sl.cost - 1,
        bound=result.relative_suboptimality,
        certified=result.certified,
        error_mean=error.mean(),
        error_max=error.max(),
        rotations=result.rotations,
    )


def print_averaging(means, multiple, n: int, repeats: int, name: str = "sphere2500") -> None:
    print(
        f"single rotation averaging, n = {n} rotations (median of {repeats} calls; 'core' is "
        "the compiled iteration alone, without input checks and conversion)"
    )
    print(
        f"  {'mean':<36} {'call [ms]':>10} {'core [ms]':>10} {'iter':>5} {'conv':>5} "
        f"{'cost':>14} {'err [deg]':>10}"
    )
    for r in means:
        print(
            f"  {r['mean']:<36} {1e3 * r['seconds']:10.2f} {1e3 * r['core_seconds']:10.2f} "
            f"{r['iterations']:5d} "
            f"{'yes' if r['converged'] else 'no':>5} {r['cost']:14.6f} {r['error']:10.4f}"
        )
    print(
        f"\nmultiple rotation averaging on {name} (one run each; errors after the best "
        "gauge, vs SL)"
    )
    print(
        f"  {'method':<34} {'time [s]':>9} {'f (ours)':>14} {'f/f_SL-1':>10} "
        f"{'rel. bound':>10} {'cert':>5} {'err mean':>9} {'err max':>8} {'L1 cost':>10}"
    )
    for r in multiple:
        print(
            f"  {r['method']:<34} {r['seconds']:9.3f} {r['f']:14.6f} {r['excess']:10.2e} "
            f"{r['bound']:10.2e} {'yes' if r['certified'] else 'no':>5} "
            f"{r['error_mean']:9.4f} {r['error_max']:8.4f} {r['l1']:10.3f}"
        )


#: The SE-Sync 3D graphs the posegraph suite looks for (rim is not in the registry: it
#: runs when a copy is added there).
