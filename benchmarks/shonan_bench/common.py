"""Shared helpers of the benchmarks: timing and the bundled datasets."""

from __future__ import annotations

import statistics
import time

#: gtsam's bundled datasets the core suite uses.
DATASETS = {"sphere2500": "sphere2500.txt", "pose3example-grid": "pose3example-grid.txt"}


def median_time(run, repeats: int):
    """(median seconds, last output) of ``repeats`` calls of run()."""
    times, out = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        out = run()
        times.append(time.perf_counter() - start)
    return statistics.median(times), out
