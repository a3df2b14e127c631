"""Shared helpers of the benchmarks: timing and GTSAM's fastest Shonan configuration."""
from __future__ import annotations

import statistics
import time

import gtsam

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


def gtsam_fast(path) -> gtsam.ShonanAveraging3:
    """GTSAM's fastest configuration: CHOLESKY, Karcher prior off (run(3, 10) uses FAST-Sync)."""
    params = gtsam.ShonanAveragingParameters3(gtsam.LevenbergMarquardtParams.CeresDefaults(),
                                              "CHOLESKY")
    params.setKarcherWeight(0.0)
    return gtsam.ShonanAveraging3(path, params)
