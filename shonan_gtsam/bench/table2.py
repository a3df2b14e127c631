"""``table2`` suite: both papers' Table 2 and the RAveSS Table 1 graphs.

See :mod:`shonan_gtsam.bench`."""
from __future__ import annotations

import time

import gtsam
import numpy as np

from .. import datasets
from ..gtsam_peer import gtsam_from_problem
from ..methods import solve
from ..paper import (RAVESS_TABLE2, SHONAN_TABLE2, SUCCESS_LAMBDA, SUCCESS_RELATIVE_COST,
                     run_trials, summarize, table2_problem)
from ..problem import Problem

SIZES, NOISE = (20, 50, 100, 200), (0.2, 0.5)
#: SE-Sync graphs of RAveSS Table 1 (unit weights, first measurement per pair).
SESYNC_GRAPHS = ["smallGrid3D", "parking-garage", "sphere2500", "sphere_bignoise_vertex3",
                 "torus3D", "cubicle"]


def gtsam_table2_trial(n: int, sigma: float, seed: int) -> dict:
    """GTSAM's Shonan from its random start at p = 5..30 (the paper's SA protocol)."""
    problem, _ = table2_problem(n, sigma, seed)
    optimum = solve(problem, method="C-RAveSS")
    shonan = gtsam_from_problem(problem, gtsam.ShonanAveragingParameters3())
    initial = shonan.initializeRandomly()
    start = time.perf_counter()
    values, lam = shonan.run(initial, 5, 30)
    seconds = time.perf_counter() - start
    error = 2 * shonan.cost(values) / optimum.cost - 1          # GTSAM's cost is f / 2
    return dict(seconds=seconds, error=error,
                success=lam >= SUCCESS_LAMBDA or error <= SUCCESS_RELATIVE_COST)


def bench_table2(seeds: int, bd_time_limit: float) -> dict:
    """Both Table 2s and the SE-Sync comparison, every method in this process."""
    configs = [(n, sigma, seed) for n in SIZES for sigma in NOISE for seed in range(seeds)]
    trials = run_trials(configs, ["SA", "SL", "LM", "BD", "C-RAveSS"], time_limit=bd_time_limit)
    gtsam_rows = {}
    for n, sigma, seed in configs:
        gtsam_rows.setdefault((n, sigma), []).append(gtsam_table2_trial(n, sigma, seed))
    return dict(shonan=summarize(trials), trials=trials, gtsam=gtsam_rows,
                sesync=bench_sesync_graphs())


def bench_sesync_graphs() -> list[dict]:
    """RAveSS, SL and GTSAM's fastest Shonan (FAST-Sync start) on the graphs found locally."""
    rows = []
    for name in SESYNC_GRAPHS:
        try:
            path = datasets.load(name, download=False, fallback=False)
        except FileNotFoundError:
            continue
        problem = Problem.from_g2o(path, weights="unit", duplicates="first")
        for method in ("RAveSS", "SL"):
            result = solve(problem, method=method)
            rows.append(dict(dataset=name, method=method, seconds=result.timings["total"],
                             value=problem.ravess_value(result.cost),
                             lambda_min=result.lambda_min, certified=result.certified))
        shonan = gtsam_from_problem(problem)
        start = time.perf_counter()
        values, lam = shonan.run(3, 10)
        rows.append(dict(dataset=name, method="gtsam FAST-Sync",
                         seconds=time.perf_counter() - start,
                         value=problem.ravess_value(2 * shonan.cost(values)), lambda_min=lam,
                         certified=None))
    return rows


def _paper(value, fmt: str) -> str:
    return "nan" if value is None else format(value, fmt)


def print_table2(report: dict) -> None:
    print("Shonan Table 2: cycle graphs, random starts; success = lambda_min >= -1e-4 or "
          "within 5% of f* (f* = C-RAveSS); error and time over successful runs; "
          "ours (paper)")
    print(f"{'n':>4} {'sigma':>5} {'method':<7} {'error %':>20} {'time [s]':>18} "
          f"{'success':>12} {'certified':>9}")
    for row in report["shonan"]:
        if row["method"] == "C-RAveSS":
            continue
        paper = row["paper"] or (None, None, None)
        print(f"{row['n']:4d} {row['sigma']:5.1f} {row['method']:<7} "
              f"{row['error']:10.3f} ({_paper(paper[0], '.3f'):>7}) "
              f"{row['seconds']:8.3f} ({_paper(paper[1], '.3f'):>6}) "
              f"{100 * row['success']:5.0f}% ({_paper(paper[2], '.0f'):>3}%) "
              f"{100 * row['certified']:8.0f}%")
        if row["method"] == "SA":
            gtsam_runs = report["gtsam"][(row["n"], row["sigma"])]
            seconds = float(np.mean([g["seconds"] for g in gtsam_runs]))
            success = np.mean([g["success"] for g in gtsam_runs])
            ours = row["seconds_all"]
            print(f"{'':11}gtsam ShonanAveraging3 run(random, 5, 30): {seconds:.3f} s, "
                  f"success {100 * success:.0f}%; ours SA / gtsam time {ours / seconds:.2f}")
    _print_ravess_table2(report["trials"])
    _print_sesync(report["sesync"])


def _print_ravess_table2(trials) -> None:
    print("\nRAveSS Table 2: C-RAveSS vs SA vs BD; delta* = mean f - f(C-RAveSS); "
          "ours (paper)")
    print(f"{'n':>4} {'sigma':>5} {'C-RAveSS |lambda_0|':>24} {'t [s]':>20} "
          f"{'SA delta*':>20} {'t [s]':>16} {'BD delta*':>20} {'t [s]':>16}")
    for n in SIZES:
        for sigma in NOISE:
            cell = {m: [t for t in trials if (t.n, t.sigma, t.method) == (n, sigma, m)]
                    for m in ("C-RAveSS", "SA", "BD")}
            paper = RAVESS_TABLE2[(n, sigma)]
            line = f"{n:4d} {sigma:5.1f}"
            lam = max(abs(t.lambda_min) for t in cell["C-RAveSS"])
            for method in ("C-RAveSS", "SA", "BD"):
                first = lam if method == "C-RAveSS" else np.mean(
                    [t.cost - t.optimum for t in cell[method]])
                seconds = np.mean([t.seconds for t in cell[method]])
                value, paper_seconds = paper[method]
                line += (f" {first:10.1e} ({_paper(value, '.0e'):>6})"
                         f" {seconds:9.5f} ({_paper(paper_seconds, '.5f'):>8})")
            print(line)


def _print_sesync(rows) -> None:
    if not rows:
        print("\nSE-Sync graphs: none found locally (SHONAN_GTSAM_DATA)")
        return
    print("\nRAveSS Table 1 graphs (unit weights, first measurement per pair): "
          "f* = -(3n + 2 sum tr(R_ij R_j R_i^T))")
    print(f"{'dataset':<24} {'method':<16} {'time [s]':>9} {'f*':>16} {'lambda_min':>11} "
          f"{'cert':>5}")
    for row in rows:
        cert = "" if row["certified"] is None else ("yes" if row["certified"] else "no")
        print(f"{row['dataset']:<24} {row['method']:<16} {row['seconds']:9.3f} "
              f"{row['value']:16.4f} {row['lambda_min']:11.1e} {cert:>5}")
