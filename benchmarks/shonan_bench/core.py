"""``core`` (with its scaling run) and ``factor`` suites (see :mod:`shonan_bench`)."""

from __future__ import annotations

import statistics
import time
from functools import partial

import gtsam
import numpy as np

from shonan_gtsam import so
from shonan_gtsam.factors import SharedPoint, ShonanFactor
from shonan_gtsam.methods import solve
from shonan_gtsam.problem import Problem

from .common import DATASETS, median_time
from .gtsam_peer import gtsam_fast
from .scale import FAMILIES, HEADER, bench_scale, print_scale

#: The rows of ours per level-solver backend (``solve(..., backend=...)``).
BACKENDS = {"native": "ours SL spectral", "gtsam": "ours SL spectral, gtsam backend"}


def bench_core(repeats: int, names=tuple(DATASETS)) -> list[dict]:
    """Rows of the core suite on the bundled ``names`` (keys of ``common.DATASETS``)."""
    rows = []
    for name in names:
        filename = DATASETS[name]
        path = gtsam.findExampleDataFile(filename)
        problem = Problem.from_g2o(path)
        oracle = gtsam.ShonanAveraging3(path)  # GTSAM's cost of any rotations we return
        ours = {
            BACKENDS["native"]: partial(solve, problem, method="SL"),
            BACKENDS["gtsam"]: partial(solve, problem, method="SL", backend="gtsam"),
            "ours SA random": partial(solve, problem, method="SA", init="random", seed=0),
        }
        for label, run in ours.items():
            seconds, result = median_time(run, repeats)
            rows.append(
                dict(
                    dataset=name,
                    method=label,
                    seconds=seconds,
                    p=result.p,
                    lambda_min=result.lambda_min,
                    gtsam_cost=oracle.cost(result.values()),
                    f=result.cost,
                    bound=result.relative_suboptimality,
                    certified=result.certified,
                )
            )
        fast, default = gtsam_fast(path), gtsam.ShonanAveraging3(path)
        initial = default.initializeRandomly()
        # Only run() is timed, as only solve() is for us (file reading excluded for both).
        for label, run in {
            "gtsam run(3,10) FAST-Sync CHOLESKY": partial(fast.run, 3, 10),
            "gtsam run(initial,3,10) random": partial(default.run, initial, 3, 10),
        }.items():
            seconds, (values, lam) = median_time(run, repeats)
            cost = oracle.cost(values)
            rows.append(
                dict(
                    dataset=name,
                    method=label,
                    seconds=seconds,
                    p=None,
                    lambda_min=lam,
                    gtsam_cost=cost,
                    f=2 * cost,
                    bound=None,
                    certified=None,
                )
            )
    return rows


def print_core(rows) -> None:
    print(
        f"{'dataset':<18} {'method':<36} {'time [s]':>9} {'p':>3} {'lambda_min':>11} "
        f"{'GTSAM cost':>14} {'f (ours)':>14} {'rel. bound':>10} {'cert':>5}"
    )
    for row in rows:
        p = "" if row["p"] is None else row["p"]
        bound = "" if row["bound"] is None else f"{row['bound']:.2e}"
        cert = "" if row["certified"] is None else ("yes" if row["certified"] else "no")
        print(
            f"{row['dataset']:<18} {row['method']:<36} {row['seconds']:9.3f} {p:>3} "
            f"{row['lambda_min']:11.2e} {row['gtsam_cost']:14.8f} {row['f']:14.8f} "
            f"{bound:>10} {cert:>5}"
        )
    print("\nsame-run time ratios, GTSAM / ours (> 1: ours faster), per backend of ours:")
    print(
        f"{'dataset':<18} {'backend':<7} {'ours [s]':>9} {'FAST-Sync / ours':>17} "
        f"{'random / ours':>14}"
    )
    for dataset in dict.fromkeys(r["dataset"] for r in rows):
        by = {r["method"]: r["seconds"] for r in rows if r["dataset"] == dataset}
        for backend, label in BACKENDS.items():
            ours = by[label]
            print(
                f"{dataset:<18} {backend:<7} {ours:9.3f} "
                f"{by['gtsam run(3,10) FAST-Sync CHOLESKY'] / ours:16.2f}x "
                f"{by['gtsam run(initial,3,10) random'] / ours:13.2f}x"
            )
        print(
            f"{dataset:<18} ours random SA / ours default (native) = "
            f"{by['ours SA random'] / by[BACKENDS['native']]:.1f}x"
        )


#: Sizes of core's scaling run (2D SLAM-like graphs, ours only).
CORE_SCALING_SIZES = (10_000, 100_000, 1_000_000)
#: ... with --quick.
CORE_QUICK_SIZES = (1_000, 3_000)


def core_scaling(sizes, max_n=None) -> dict:
    """Core's scaling run: :func:`shonan_bench.scale.bench_scale` on 2D SLAM-like
    graphs of ``sizes`` nodes (at most ``max_n``), ours alone: read, solve and certificate
    time and peak memory per size, and the fitted exponents."""
    print(f"\nscaling run: {FAMILIES['slam2d'].text}, each size in a fresh process")
    print(HEADER)
    report = bench_scale(["slam2d"], sizes, max_n=max_n, gtsam_limit=0)
    print_scale(report)
    return report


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
    factors = {
        "ours ShonanFactor (Values look-up)": ShonanFactor(0, 1, R, p, 2.0),
        "ours ShonanFactor (in our LM: SharedPoint)": ShonanFactor(
            0, 1, R, p, 2.0, point=point, indices=(0, 1)
        ),
        "gtsam.ShonanFactor3 (C++)": gtsam.ShonanFactor3(0, 1, gtsam.Rot3(R), p, noise),
        "CustomFactor returning constants": gtsam.CustomFactor(noise, [0, 1], constant),
    }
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
