"""``posegraph`` suite: GTSAM's LM from our initialization (see :mod:`shonan_gtsam.bench`)."""
from __future__ import annotations

import time

import gtsam

from .. import datasets
from ..posegraph import pose_initialization
from ..sesync import SESyncModel


#: The SE-Sync 3D graphs the posegraph suite looks for (rim is not in the registry: it
#: runs when a copy is added there).
POSEGRAPH_DATASETS = ["smallGrid3D", "parking-garage", "sphere2500", "sphere_bignoise_vertex3",
                      "torus3D", "cubicle", "rim"]


def odometry(graph: gtsam.NonlinearFactorGraph) -> gtsam.Values:
    """Pose3 values composing the between measurements along a spanning tree grown in factor
    order from the smallest key (at the identity): dead reckoning along the file's edges."""
    between = [graph.at(k) for k in range(graph.size())
               if isinstance(graph.at(k), gtsam.BetweenFactorPose3)]
    values = gtsam.Values()
    values.insert(min(k for f in between for k in f.keys()), gtsam.Pose3())
    placed = True
    while placed:
        placed = False
        for factor in between:
            i, j = factor.keys()
            if values.exists(i) and not values.exists(j):
                values.insert(j, values.atPose3(i).compose(factor.measured()))
            elif values.exists(j) and not values.exists(i):
                values.insert(i, values.atPose3(j).compose(factor.measured().inverse()))
            else:
                continue
            placed = True
    return values


def gtsam_lm(graph: gtsam.NonlinearFactorGraph, initial: gtsam.Values) -> dict:
    """GTSAM's LM (default parameters but error tolerances 1e-10) timed; costs are
    graph.error, GTSAM's 0.5 sum ||whitened error||^2."""
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(1e-10)
    params.setAbsoluteErrorTol(1e-10)
    start = time.perf_counter()
    optimizer = gtsam.LevenbergMarquardtOptimizer(graph, initial, params)
    values = optimizer.optimize()
    return dict(values=values, cost=graph.error(values), iterations=optimizer.iterations(),
                seconds_lm=time.perf_counter() - start)


def _initializations(graph: gtsam.NonlinearFactorGraph) -> dict:
    """name -> (callable returning (Values, note), ...) of the three initializations."""
    def ours():
        init = pose_initialization(graph)
        return init.values, (f"rotations {init.timings['rotations']:.2f} s + translations "
                             f"{init.timings['translations']:.2f} s, {init.result.status.name}")
    return {"ours (SL)": ours,
            "chordal": lambda: (gtsam.InitializePose3.initialize(graph), ""),
            "odometry": lambda: (odometry(graph), "")}


def bench_posegraph_model(graph: gtsam.NonlinearFactorGraph,
                          sesync: SESyncModel | None) -> list[dict]:
    """Each initialization then GTSAM's LM on ``graph`` (plus a prior at the smallest key);
    with ``sesync``, F at the final poses too."""
    anchored = gtsam.NonlinearFactorGraph(graph)
    first = min(graph.keys())
    anchored.add(gtsam.PriorFactorPose3(first, gtsam.Pose3(),
                                        gtsam.noiseModel.Isotropic.Sigma(6, 1e-3)))
    rows = []
    for label, initialize in _initializations(anchored).items():
        start = time.perf_counter()
        try:
            initial, note = initialize()
            row = dict(init=label, seconds_init=time.perf_counter() - start, note=note,
                       initial_cost=anchored.error(initial), **gtsam_lm(anchored, initial))
        except (RuntimeError, ValueError) as error:
            row = dict(init=label, failed=str(error).strip().splitlines()[0])
        if sesync is not None and "values" in row:
            row["F"] = sesync.objective(row["values"])
        rows.append(row)
    return rows


def sesync_optimum(sesync: SESyncModel, rows: list[dict]) -> dict:
    """F* bracketed: LM on F from the lowest-F final poses, then SE-Sync's certificate."""
    best = min((r for r in rows if "F" in r), key=lambda r: r["F"])
    start = time.perf_counter()
    refined = sesync.refine(best["values"])
    seconds_refine = time.perf_counter() - start
    certificate = sesync.certificate(refined)
    return dict(F=sesync.objective(refined), lower_bound=certificate.lower_bound,
                lambda_min=certificate.lambda_min, converged=certificate.converged,
                seconds_refine=seconds_refine,
                seconds_certificate=time.perf_counter() - start - seconds_refine)


def bench_posegraph(names=POSEGRAPH_DATASETS) -> None:
    """Print the posegraph suite (module docstring) for each dataset found locally."""
    for name in names:
        try:
            path = str(datasets.load(datasets.qualified_name(name), download=False))
        except FileNotFoundError:
            print(f"{name}: not found locally (SHONAN_GTSAM_DATA), skipped\n")
            continue
        graph, _ = gtsam.readG2o(path, True)
        sesync = SESyncModel.from_g2o(path)
        print(f"{name}: n = {sesync.n}, m = {len(sesync.edges)}")
        own = bench_posegraph_model(graph, None)
        print_posegraph("own information (gtsam.readG2o)", own)
        isotropic = bench_posegraph_model(sesync.graph(), sesync)
        optimum = sesync_optimum(sesync, isotropic)
        print_posegraph("SE-Sync isotropic model", isotropic, optimum)
        print(f"  SE-Sync optimum: F* in [{optimum['lower_bound']:.10g}, {optimum['F']:.10g}] "
              f"(LM on F {optimum['seconds_refine']:.2f} s, certificate "
              f"{optimum['seconds_certificate']:.2f} s, lambda_min {optimum['lambda_min']:.2e}"
              f"{'' if optimum['converged'] else ', Lanczos not converged'})\n")


def print_posegraph(title: str, rows: list[dict], optimum: dict | None = None) -> None:
    print(f"  {title}")
    header = (f"    {'init':<10} {'init [s]':>8} {'LM [s]':>7} {'it':>3} {'initial cost':>13} "
              f"{'final GTSAM cost':>17}")
    print(header + ("  F (SE-Sync)     F - F*_upper" if optimum else ""))
    for row in rows:
        if "failed" in row:
            print(f"    {row['init']:<10} failed: {row['failed']}")
            continue
        line = (f"    {row['init']:<10} {row['seconds_init']:8.2f} {row['seconds_lm']:7.2f} "
                f"{row['iterations']:3d} {row['initial_cost']:13.6g} {row['cost']:17.10g}")
        if optimum:
            line += f"  {row['F']:.10g}  {row['F'] - optimum['F']:.3g}"
        print(line + (f"   ({row['note']})" if row["note"] else ""))
