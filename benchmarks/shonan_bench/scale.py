"""``shonan bench scale``: time and peak memory against n on synthetic graphs, 10^3 ... 10^6.

Families (:mod:`shonan_gtsam.synthetic`, noise sigma = 0.05 rad, seed 0): ``slam2d`` and
``slam3d`` (``slam_graph``, d = 2 / 3, average degree ~4), ``random`` (``random_graph``, d = 3,
average degree 10) and ``sfm`` (``sfm_graph``, average degree 10, no outliers). Per (family,
n) the graph is written to a temporary g2o file (:func:`shonan_gtsam.io.write_measurements_g2o`)
and each solver runs on that file in a fresh Python process, which reports its own peak
resident set size (``getrusage`` ``ru_maxrss``: C++ allocations included) and its RSS after
the imports:

- ``ours``: ``Problem.from_g2o`` (read) then ``solve(problem, method="SL")``: spectral
  initialization, LM and certificate times from ``result.timings``, status, p, the
  certificate's factorization fill (nnz(L)/nnz(A), ``Result.factorization``), and the unit of
  cost (:func:`shonan_bench.worker.level_unit`: one linearization, factorization and
  solve of the level-d system, in the same process) with every phase's time in units;
- ``gtsam``: ``gtsam.ShonanAveraging{2,3}(file, params)`` (read) then ``run(d, 10)`` in
  GTSAM's fastest configuration (:func:`shonan_bench.gtsam_peer.gtsam_parameters`);
  its lambda_min is an estimate (GTSAM proves nothing).

A solver that fails or passes its time limit (``--gtsam-limit``, default 600 s; ``--limit``
for ours) is not run on the larger graphs of that family, nor where its last time scaled
linearly in n exceeds the limit (no family grows slower than n). The fitted exponent of a
family and solver is the least-squares slope of log(time) against log(n) over its completed
sizes (:func:`fit_exponents`), for the whole call (read + solve) and each phase.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from shonan_gtsam import synthetic
from shonan_gtsam.io import write_measurements_g2o
from shonan_gtsam.problem import Problem

#: Noise of every family's measurements (radians).
SIGMA = 0.05
#: The default sizes.
SIZES = (1_000, 10_000, 100_000, 1_000_000)
#: --quick sizes.
QUICK_SIZES = (300, 1_000, 3_000)
#: Statuses of a case that did not complete.
FAILURES = ("TIMEOUT", "FAILED")
#: The whole call, then the phases, of each solver (keys of a case).
QUANTITIES = {
    "ours": ("total", "read", "init", "lm", "certificate"),
    "gtsam": ("total", "read", "solve"),
}


@dataclass(frozen=True)
class Family:
    """A graph family: its description, rotation dimension, default largest n and generator."""

    text: str
    d: int
    max_n: int
    make: Callable[[int, int], Problem]  # (n, seed) -> the graph


#: The graph families, by name.
FAMILIES = {
    "slam2d": Family(
        "2D SLAM-like (degree ~4)",
        2,
        10**6,
        lambda n, seed: synthetic.slam_graph(n, 2, SIGMA, seed=seed)[0],
    ),
    "slam3d": Family(
        "3D SLAM-like (degree ~4)",
        3,
        10**6,
        lambda n, seed: synthetic.slam_graph(n, 3, SIGMA, seed=seed)[0],
    ),
    # a random graph has no small separators, its factor fills (nnz(L) ~ n^2): 10^5 nodes
    # would need terabytes
    "random": Family(
        "random graph (degree 10)",
        3,
        10**4,
        lambda n, seed: synthetic.random_graph(n, 5 * n, SIGMA, seed=seed)[0],
    ),
    "sfm": Family(
        "SfM-like, no outliers (degree ~10)",
        3,
        10**6,
        lambda n, seed: synthetic.sfm_graph(n, 5 * n, SIGMA, 0.0, seed=seed)[0],
    ),
}


def bench_scale(
    families=tuple(FAMILIES),
    sizes=None,
    *,
    max_n: int | None = None,
    gtsam_limit: float = 600.0,
    limit: float = 3600.0,
    seed: int = 0,
    progress=print,
) -> dict:
    """Run the suite (module docstring); ``sizes`` default to :data:`SIZES` up to each
    family's ``max_n``, ``max_n`` caps them, ``gtsam_limit <= 0`` leaves GTSAM out.
    Returns ``{"cases": [...], "exponents": [...], "families": {...}, "machine": {...}}``."""
    cases, last = [], {}  # (family, solver) -> its last case
    limits = {"ours": limit, "gtsam": gtsam_limit}
    with tempfile.TemporaryDirectory(prefix="shonan-scale-") as folder:
        for name in families:
            family = FAMILIES[name]
            for n in _sizes(family, sizes, max_n):
                solvers = [s for s in limits if _worth_running(last.get((name, s)), n, limits[s])]
                if not solvers:
                    break
                path, m, seconds_write = _write_graph(family, n, seed, folder)
                for solver in solvers:
                    case = dict(
                        family=name,
                        n=n,
                        m=m,
                        d=family.d,
                        solver=solver,
                        write=seconds_write,
                        **run_worker(solver, path, family.d, limits[solver]),
                    )
                    cases.append(case)
                    last[name, solver] = case
                    progress(format_case(case))
                os.remove(path)
    return {
        "cases": cases,
        "exponents": fit_exponents(cases),
        "families": {name: FAMILIES[name].text for name in families},
        "machine": _machine(),
    }


def _worth_running(previous: dict | None, n: int, limit: float) -> bool:
    """Whether a solver runs at n: a positive limit, and its previous (smaller) case of the
    family completed, with its time scaled linearly in n within the limit (no family's time
    grows slower than n)."""
    if limit <= 0:
        return False
    if previous is None:
        return True
    return previous["status"] not in FAILURES and previous["total"] * n / previous["n"] <= limit


def _sizes(family: Family, sizes, max_n) -> list[int]:
    chosen = [n for n in SIZES if n <= family.max_n] if sizes is None else list(sizes)
    return [n for n in chosen if max_n is None or n <= max_n]


def _write_graph(family: Family, n: int, seed: int, folder: str) -> tuple[str, int, float]:
    """(path, m, seconds) of the family's graph of n nodes written as g2o."""
    start = time.perf_counter()
    problem = family.make(n, seed)
    path = os.path.join(folder, f"graph-{n}.g2o")
    write_measurements_g2o(path, problem.edges, problem.rotations, problem.weights)
    return path, problem.m, time.perf_counter() - start


def run_worker(solver: str, path: str, d: int, timeout: float) -> dict:
    """One solver on one file in a fresh process (:func:`shonan_bench.worker.measure`):
    its report, or status ``TIMEOUT`` / ``FAILED`` (with the error's last line; a process
    killed for memory reports its negative exit status)."""
    command = [sys.executable, "-m", "shonan_bench.worker", solver, path, str(d)]
    lab = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # benchmarks/
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join(filter(None, [lab, os.environ.get("PYTHONPATH")])),
    }
    try:
        run = subprocess.run(
            command,
            capture_output=True,
            text=True,
            timeout=timeout,
            env=env,
            cwd=os.path.dirname(os.path.abspath(path)),
        )  # not a source tree
    except subprocess.TimeoutExpired:
        return {"status": "TIMEOUT", "limit": timeout}
    lines = run.stdout.strip().splitlines()
    if run.returncode != 0 or not lines:
        text = (run.stderr.strip() or f"exit status {run.returncode}, no report").splitlines()
        return {"status": "FAILED", "error": text[-1]}
    return json.loads(lines[-1])


def fit_exponents(cases: list[dict]) -> list[dict]:
    """Per family, solver and quantity (:data:`QUANTITIES`): the least-squares slope of
    log(time) against log(n) over the cases that completed (two sizes at least)."""
    out = []
    for family, solver in dict.fromkeys((c["family"], c["solver"]) for c in cases):
        done = [
            c
            for c in cases
            if (c["family"], c["solver"]) == (family, solver) and c["status"] not in FAILURES
        ]
        for quantity in QUANTITIES[solver]:
            points = [(c["n"], c[quantity]) for c in done if (c.get(quantity) or 0) > 0]
            if len({n for n, _ in points}) < 2:
                continue
            x, y = np.log([n for n, _ in points]), np.log([t for _, t in points])
            out.append(
                dict(
                    family=family,
                    solver=solver,
                    quantity=quantity,
                    exponent=float(np.polyfit(x, y, 1)[0]),
                    sizes=[n for n, _ in points],
                )
            )
    return out


def _machine() -> dict:
    import gtsam

    return {
        "cpus": os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "gtsam": getattr(gtsam, "__version__", None),
        "date": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()),
    }


HEADER = (
    f"{'family':<7} {'n':>8} {'m':>8} {'solver':<6} {'read':>7} {'init':>7} {'lm':>7} "
    f"{'cert':>7} {'solve':>7} {'total':>8} {'peak MB':>8} {'p':>2} {'units':>22}  status"
)


def units(case: dict) -> dict:
    """Each phase of ``case`` (init, lm, certificate, the whole solve) in units of its
    ``unit`` (:func:`shonan_bench.worker.level_unit`); empty where it has none."""
    unit = case.get("unit")
    if not unit:
        return {}
    return {
        phase: case[phase] / unit
        for phase in ("init", "lm", "certificate", "solve")
        if isinstance(case.get(phase), (int, float))
    }


def _seconds(value) -> str:
    return f"{value:7.2f}" if isinstance(value, (int, float)) else f"{'':>7}"


def format_case(case: dict) -> str:
    """One line of the table (:data:`HEADER`); ``-`` for what a solver does not report."""
    total = f"{case['total']:8.2f}" if "total" in case else f"{'-':>8}"
    peak = f"{case['peak_rss_mb']:8.0f}" if "peak_rss_mb" in case else f"{'-':>8}"
    status = case["status"] + (f" (fill {case['fill']:.2f})" if "fill" in case else "")
    if case["status"] == "ESTIMATED":
        status += f": GTSAM's lambda_min {case['lambda_min']:.2e}"
    if "error" in case:
        status += f": {case['error']}"
    if "limit" in case:
        status += f" after {case['limit']:.0f} s"
    cost = units(case)
    in_units = (
        (
            "/".join(f"{cost.get(phase, 0):.1f}" for phase in ("init", "lm", "certificate"))
            + f" = {cost['solve']:.1f}"
        )
        if cost
        else "-"
    )
    return (
        f"{case['family']:<7} {case['n']:>8} {case['m']:>8} {case['solver']:<6} "
        f"{_seconds(case.get('read'))} {_seconds(case.get('init'))} "
        f"{_seconds(case.get('lm'))} {_seconds(case.get('certificate'))} "
        f"{_seconds(case.get('solve'))} {total} {peak} "
        f"{case.get('p') or '':>2} {in_units:>22}  {status}"
    )


def format_exponents(exponents: list[dict]) -> list[str]:
    """One line per family and solver: the exponent of the whole call, then the phases."""
    lines = []
    for family, solver in dict.fromkeys((e["family"], e["solver"]) for e in exponents):
        mine = {
            e["quantity"]: e for e in exponents if (e["family"], e["solver"]) == (family, solver)
        }
        phases = ", ".join(f"{q} {e['exponent']:.2f}" for q, e in mine.items() if q != "total")
        total = mine.get("total")
        head = f"{total['exponent']:.2f}" if total else "-"
        sizes = total["sizes"] if total else next(iter(mine.values()))["sizes"]
        lines.append(
            f"{family:<7} {solver:<6} time ~ n^{head}  ({phases}; n = {sizes[0]}..{sizes[-1]})"
        )
    return lines


def print_scale(report: dict) -> None:
    """The fitted exponents (the cases were printed as they ran)."""
    print("\nfitted exponents, least squares of log(time) on log(n):")
    for line in format_exponents(report["exponents"]):
        print("  " + line)


def main(argv) -> None:
    import argparse

    parser = argparse.ArgumentParser(
        prog="shonan bench scale",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--families",
        nargs="+",
        choices=list(FAMILIES),
        default=list(FAMILIES),
        help="graph families (default: all)",
    )
    parser.add_argument(
        "--sizes",
        type=int,
        nargs="+",
        help=f"graph sizes n (default {', '.join(map(str, SIZES))}; random up "
        f"to {FAMILIES['random'].max_n})",
    )
    parser.add_argument("--max-n", type=int, help="leave out the sizes above this")
    parser.add_argument(
        "--quick",
        action="store_true",
        help=f"sizes {', '.join(map(str, QUICK_SIZES))} (about a minute)",
    )
    parser.add_argument(
        "--gtsam-limit",
        type=float,
        default=600.0,
        help="seconds per GTSAM run; GTSAM stops growing in a family after a "
        "run that reaches it (default 600; 0 leaves GTSAM out)",
    )
    parser.add_argument(
        "--limit", type=float, default=3600.0, help="the same for ours (default 3600)"
    )
    parser.add_argument("--json", help="write the report (cases, exponents) to this file")
    parser.add_argument("--plot", help="write the log-log figure of time vs n here (PNG)")
    args = parser.parse_args(argv)
    print(HEADER)
    report = bench_scale(
        args.families,
        QUICK_SIZES if args.quick else args.sizes,
        max_n=args.max_n,
        gtsam_limit=args.gtsam_limit,
        limit=args.limit,
    )
    print_scale(report)
    if args.json:
        with open(args.json, "w") as out:
            json.dump(report, out, indent=1)
    if args.plot:
        from shonan_gtsam.plot import scaling_figure

        scaling_figure(report, args.plot)
