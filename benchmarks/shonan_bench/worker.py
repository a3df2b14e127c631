"""The child process of ``shonan bench scale``: ``python -m shonan_bench.worker SOLVER
FILE D`` reads and solves one g2o file and prints one JSON line (:func:`measure`)."""

from __future__ import annotations

import json
import resource
import sys
import time


def measure(solver: str, path: str, d: int) -> dict:
    """Read and solve ``path`` with ``solver`` (``"ours"`` or ``"gtsam"``) in this process:
    times (s), status, and peak / post-import RSS (MB)."""
    before = _rss_mb()
    report = _ours(path) if solver == "ours" else _gtsam(path, d)
    report.update(
        rss_imports_mb=before, peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    )
    return report


def _ours(path: str) -> dict:
    from shonan_gtsam.methods import solve
    from shonan_gtsam.problem import Problem

    start = time.perf_counter()
    problem = Problem.from_g2o(path)
    read = time.perf_counter() - start
    result = solve(problem, method="SL")
    timings = {k: float(v) for k, v in result.timings.items()}
    report = dict(
        read=read,
        init=timings.get("init"),
        lm=timings.get("iterations"),
        certificate=timings.get("eig"),
        solve=timings["total"],
        total=read + timings["total"],
        status=result.status.name,
        certified=bool(result.certified),
        p=int(result.p),
        lambda_min=float(result.lambda_min),
        f=float(result.cost),
        timings=timings,
    )
    if result.factorization.eigensolver == "direct":  # its factorization (issue 14 item 1)
        report["fill"] = float(result.factorization["fill"])
        report["ordering"] = result.factorization["ordering"]
    report["unit"] = level_unit(problem, result.rotations)
    return report


def level_unit(problem, R, repeats: int = 3) -> float:
    """The unit of cost of a solve: seconds of one linearization, factorization and solve
    of the damped system of level p = d at rotations R (n, d, d) (Gauss-Newton, positive
    definite anywhere; the Newton system has the same pattern and cost), the fastest of
    ``repeats`` (the level's symbolic analysis is built before, once, as in a solve)."""
    from shonan_gtsam.native import level_solver

    solver = level_solver(problem, problem.d)
    seconds = []
    for _ in range(repeats):
        start = time.perf_counter()
        solver.linearize(R, False)
        solver.solve(1e-6)
        seconds.append(time.perf_counter() - start)
    return min(seconds)


def _gtsam(path: str, d: int) -> dict:
    from .gtsam_peer import gtsam_fast

    start = time.perf_counter()
    shonan = gtsam_fast(path, d)
    read = time.perf_counter() - start
    values, lambda_min = shonan.run(d, 10)
    solve = time.perf_counter() - start - read
    return dict(
        read=read,
        solve=solve,
        total=read + solve,
        status="ESTIMATED",
        certified=None,
        lambda_min=float(lambda_min),
        f=2 * shonan.cost(values),
    )


def _rss_mb() -> float:
    """The current resident set size (MB), from /proc/self/status (0 where there is none)."""
    try:
        with open("/proc/self/status") as status:
            line = next(row for row in status if row.startswith("VmRSS:"))
        return int(line.split()[1]) / 1024
    except (OSError, StopIteration):
        return 0.0


if __name__ == "__main__":
    print(json.dumps(measure(sys.argv[1], sys.argv[2], int(sys.argv[3]))))
