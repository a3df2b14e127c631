"""``shonan bench robust``: robust rotation averaging on synthetic SfM graphs with outliers.

Per graph (``synthetic.sfm_graph``: n cameras, 10 n edges, noise sigma = 2 degrees, uniform
outliers at each fraction) and method, one run: median and mean angular error after the
robust alignment (:func:`shonan_gtsam.accuracy.accuracy`) and wall time. Methods: each robust
variant (:func:`shonan_gtsam.robust.solve_robust`), the plain certified SL solve, SL on the
inlier edges alone (the oracle the 50 % target refers to), and pytheia's
``RobustRotationEstimator`` (Chatterjee-Govindu L1 then IRLS; its ``rotation_2`` is our
R_ij^T and it returns world-to-camera rotations, both checked against ground truth).
pytheia 1.2.1's ``HybridRotationEstimator.EstimateRotations`` returns None and leaves its
argument unchanged from Python, so it is not compared; pycolmap's ``run_rotation_averaging``
needs a ``Reconstruction`` (cameras, rigs, frames), not driven here.
"""
from __future__ import annotations

import json
import math
import time

import numpy as np

from .. import robust, solve, synthetic
from ..accuracy import accuracy
from ..problem import Problem

#: (loss, scheme) of every robust variant; --quick runs the first three.
VARIANTS = [("gm", "irls"), ("tls", "gnc"), ("huber", "irls"), ("cauchy", "irls"),
            ("l1/2", "irls"), ("gm", "gnc")]
FRACTIONS = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8)


def pytheia_robust(problem: Problem) -> np.ndarray:
    """Rotations (ours: camera-to-world) from pytheia's RobustRotationEstimator."""
    import pytheia as pt
    from scipy.spatial.transform import Rotation

    rotvecs = Rotation.from_matrix(np.swapaxes(problem.rotations, 1, 2)).as_rotvec()
    infos = {}
    for (i, j), rotvec in zip(problem.edges.tolist(), rotvecs):
        info = pt.sfm.TwoViewInfo()
        info.rotation_2 = rotvec
        infos[(i, j)] = info
    estimator = pt.sfm.RobustRotationEstimator(pt.sfm.RobustRotationEstimatorOptions())
    out = estimator.EstimateRotations(infos, {k: np.zeros(3) for k in range(problem.n)})
    R = Rotation.from_rotvec(np.stack([out[k] for k in range(problem.n)])).as_matrix()
    return np.swapaxes(R, 1, 2)


def _methods(quick: bool, bad: np.ndarray):
    """name -> (peer, callable problem -> rotations)."""
    methods = {f"{scheme}-{loss}": (False, lambda p, l=loss, s=scheme:
                                    robust.solve_robust(p, loss=l, scheme=s).rotations)
               for loss, scheme in (VARIANTS[:3] if quick else VARIANTS)}
    methods["SL"] = (False, lambda p: solve(p, method="SL").rotations)
    methods["SL-inliers-only"] = (False, lambda p: _inliers_only(p, bad))
    methods["pytheia-robust"] = (True, pytheia_robust)
    return methods


def _inliers_only(problem: Problem, bad: np.ndarray) -> np.ndarray:
    keep = ~bad
    sub = Problem(problem.edges[keep], problem.rotations[keep], problem.weights[keep],
                  problem.keys)
    return solve(sub, method="SL").rotations


def bench_robust(*, quick: bool = False, sizes=None, sigma_deg: float = 2.0,
                 seed: int = 0, progress=print) -> list[dict]:
    """The rows of the module docstring."""
    sizes = sizes or ((100, 1000) if quick else (100, 1000, 5000))
    rows = []
    for n in sizes:
        for fraction in FRACTIONS:
            problem, truth, bad = synthetic.sfm_graph(n, 10 * n, math.radians(sigma_deg),
                                                      fraction, seed=seed,
                                                      return_outliers=True)
            for name, (peer, run) in _methods(quick, bad).items():
                start = time.perf_counter()
                R = run(problem)
                seconds = time.perf_counter() - start
                a = accuracy(R, truth)
                rows.append({"method": name, "peer": peer, "outlier_fraction": fraction,
                             "n": n, "median_deg": a.median_deg, "mean_deg": a.mean_deg,
                             "seconds": seconds})
                progress(f"n={n} outliers={fraction:.0%} {name:16s} median "
                         f"{a.median_deg:8.3f} deg mean {a.mean_deg:8.3f} {seconds:7.2f} s")
    return rows


def plot_rows(rows: list[dict], path, n: int) -> None:
    """Median error vs outlier fraction, one line per method, for graphs of n cameras."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for method in dict.fromkeys(r["method"] for r in rows):
        mine = [r for r in rows if r["method"] == method and r["n"] == n]
        ax.plot([100 * r["outlier_fraction"] for r in mine], [r["median_deg"] for r in mine],
                marker="o", linestyle="--" if mine[0]["peer"] else "-", label=method)
    ax.set_yscale("log")
    ax.set_xlabel("outlier fraction (%)")
    ax.set_ylabel("median angular error (deg)")
    ax.set_title(f"synthetic SfM graph, n = {n}, m = {10 * n}, noise 2 deg, uniform outliers")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main(argv) -> None:
    import argparse

    parser = argparse.ArgumentParser(prog="shonan bench robust", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="graphs of <= 1000 cameras")
    parser.add_argument("--sizes", type=int, nargs="+", help="override the graph sizes")
    parser.add_argument("--json", help="write the rows to this file")
    parser.add_argument("--plot", help="write the figure (error vs outlier fraction) here")
    args = parser.parse_args(argv)
    rows = bench_robust(quick=args.quick, sizes=args.sizes)
    if args.json:
        with open(args.json, "w") as out:
            json.dump(rows, out, indent=1)
    if args.plot:
        plot_rows(rows, args.plot, rows[0]["n"])
