"""``core`` and ``factor`` suites (see :mod:`shonan_gtsam.bench`)."""
from __future__ import annotations

import statistics
import time

import gtsam
import numpy as np

from .. import so
from ..factors import SharedPoint, ShonanFactor
from ..methods import solve
from ..problem import Problem
from ..experiments.gtsam_peer import gtsam_fast
from .common import DATASETS, median_time


def bench_core(repeats: int, names=tuple(DATASETS)) -> list[dict]:
    """Rows of the core suite on the bundled ``names`` (keys of ``common.DATASETS``)."""
    rows = []
    for name in names:
        filename = DATASETS[name]
        path = gtsam.findExampleDataFile(filename)
        problem = Problem.from_g2o(path)
        oracle = gtsam.ShonanAveraging3(path)   # GTSAM's cost of any rotations we return
        ours = {
            "ours SL spectral": lambda: solve(problem, method="SL"),
            "ours SL spectral, gtsam backend": lambda: solve(problem, method="SL",
                                                             backend="gtsam"),
            "ours SA random": lambda: solve(problem, method="SA", init="random", seed=0),
        }
        for label, run in ours.items():
            seconds, result = median_time(run, repeats)
            rows.append(dict(dataset=name, method=label, seconds=seconds, p=result.p,
                             lambda_min=result.lambda_min, gtsam_cost=oracle.cost(result.values()),
                             f=result.cost, bound=result.relative_suboptimality,
                             certified=result.certified))
        fast, default = gtsam_fast(path), gtsam.ShonanAveraging3(path)
        initial = default.initializeRandomly()
        # Only run() is timed, as only solve() is for us (file reading excluded for both).
        for label, run in {"gtsam run(3,10) FAST-Sync CHOLESKY": lambda: fast.run(3, 10),
                           "gtsam run(initial,3,10) random": lambda: default.run(initial, 3, 10)
                           }.items():
            seconds, (values, lam) = median_time(run, repeats)
            cost = oracle.cost(values)
            rows.append(dict(dataset=name, method=label, seconds=seconds, p=None, lambda_min=lam,
                             gtsam_cost=cost, f=2 * cost, bound=None, certified=None))
    return rows


def print_core(rows) -> None:
    print(f"{'dataset':<18} {'method':<36} {'time [s]':>9} {'p':>3} {'lambda_min':>11} "
          f"{'GTSAM cost':>14} {'f (ours)':>14} {'rel. bound':>10} {'cert':>5}")
    for row in rows:
        p = "" if row["p"] is None else row["p"]
        bound = "" if row["bound"] is None else f"{row['bound']:.2e}"
        cert = "" if row["certified"] is None else ("yes" if row["certified"] else "no")
        print(f"{row['dataset']:<18} {row['method']:<36} {row['seconds']:9.3f} {p:>3} "
              f"{row['lambda_min']:11.2e} {row['gtsam_cost']:14.8f} {row['f']:14.8f} "
              f"{bound:>10} {cert:>5}")
    for dataset in dict.fromkeys(r["dataset"] for r in rows):
        by = {r["method"]: r["seconds"] for r in rows if r["dataset"] == dataset}
        ours = by["ours SL spectral"]
        print(f"{dataset}: GTSAM FAST-Sync / ours = "
              f"{by['gtsam run(3,10) FAST-Sync CHOLESKY'] / ours:.2f}x, GTSAM random / ours = "
              f"{by['gtsam run(initial,3,10) random'] / ours:.1f}x, "
              f"ours random SA / ours default = {by['ours SA random'] / ours:.1f}x, "
              f"ours gtsam backend / native = {by['ours SL spectral, gtsam backend'] / ours:.1f}x")


def bench_factor(calls: int = 20000, p: int = 5) -> dict:
    """Median-of-5 microseconds per linearize() for the three factors at level p (d = 3)."""
    rng = np.random.default_rng(0)
    Q = so.random_rotations(2, p, rng)
    R = so.random_rotations(1, 3, rng)[0]
    values = gtsam.Values()
    for key, M in enumerate(Q):
        values.insert(key, gtsam.SOn.FromMatrix(M))
    noise = gtsam.noiseModel.Isotropic.Precision(3 * p, 2.0)
    e0, H0 = np.zeros((3 * p, 1), order="F"), np.zeros((3 * p, so.dim(p)), order="F")

    def constant(_, __, H):
        if H is not None:
            H[0] = H0
            H[1] = H0
        return e0

    point = SharedPoint()
    point.publish(values, Q)
    factors = {"ours ShonanFactor (Values look-up)": ShonanFactor(0, 1, R, p, 2.0),
               "ours ShonanFactor (in our LM: SharedPoint)":
                   ShonanFactor(0, 1, R, p, 2.0, point=point, indices=(0, 1)),
               "gtsam.ShonanFactor3 (C++)": gtsam.ShonanFactor3(0, 1, gtsam.Rot3(R), p, noise),
               "CustomFactor returning constants": gtsam.CustomFactor(noise, [0, 1], constant)}
    out = {}
    for label, factor in factors.items():
        samples = []
        for _ in range(5):
            start = time.perf_counter()
            for _ in range(calls):
                factor.linearize(values)
            samples.append((time.perf_counter() - start) / calls * 1e6)
        out[label] = statistics.median(samples)
    return out
