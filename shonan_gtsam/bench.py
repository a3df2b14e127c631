"""Benchmarks (not tests): ``python -m shonan_gtsam.bench [core|factor|averaging|posegraph]
[--repeats N]``, and ``python -m shonan_gtsam.bench paper [...]``, the papers' tables
regenerated side by side with GTSAM (:mod:`shonan_gtsam.report`; ``--help`` for its options).

``core``: on gtsam's bundled sphere2500 and pose3example-grid, our default solve (SL,
spectral init) and a random-init SA solve against ``gtsam.ShonanAveraging3`` in the same
process: ``run(initial, 3, 10)`` from its random initialization with default parameters, and
``run(3, 10)`` (4.3's FAST-Sync initialization) with method CHOLESKY and the Karcher prior
off. Wall time is the median of ``--repeats`` runs; costs are given in GTSAM's convention
(0.5 sum kappa ||.||^2) and ours (f, twice that).

``factor``: the per-factor linearize cost of our ShonanFactor, both as a user's GTSAM graph
calls it (two ``Values.atSOn`` look-ups) and as our LM calls it (rotations from a
``SharedPoint``), against gtsam.ShonanFactor3 and against a CustomFactor that returns
constants (the callback floor).

``averaging``: Hartley et al.'s methods (:mod:`shonan_gtsam.averaging`): the time per call of
each single-rotation mean on 10^5 rotations (median of ``--repeats``), and the multiple
averaging methods against SL on sphere2500 (one run each): cost f, proven bound, and the
rotation error after the best common gauge relative to SL's certified rotations.

``posegraph``: on each SE-Sync 3D graph found locally (``SHONAN_GTSAM_DATA``), GTSAM's
``LevenbergMarquardtOptimizer`` from three initializations: ours (:func:`initialize_poses`),
``gtsam.InitializePose3.initialize`` (chordal) and odometry (the measurements composed along a
spanning tree grown in the file's edge order), each graph with a prior fixing the smallest
key at the identity. Two models of each file: its own information matrices
(``gtsam.readG2o``), and SE-Sync's isotropic model (:class:`shonan_gtsam.sesync.SESyncModel`),
where the final poses are also evaluated in SE-Sync's objective F and compared with SE-Sync's
optimum F*, bracketed by minimizing F itself from the best final poses (``refine``) and
certifying the result (SE-Sync's certificate, Lanczos lambda_min). One run per cell.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time

import gtsam
import numpy as np
from scipy.spatial.transform import Rotation

from . import _core, averaging, datasets, so
from .averaging import quaternion, single
from .factors import SharedPoint, ShonanFactor
from .methods import solve
from .posegraph import pose_initialization
from .problem import Problem
from .sesync import SESyncModel

DATASETS = {"sphere2500": "sphere2500.txt", "pose3example-grid": "pose3example-grid.txt"}


def median_time(run, repeats: int):
    """(median seconds, last output) of ``repeats`` calls of run()."""
    times, out = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        out = run()
        times.append(time.perf_counter() - start)
    return statistics.median(times), out


def gtsam_parameters() -> gtsam.ShonanAveragingParameters3:
    """GTSAM's fastest configuration: CHOLESKY, Karcher prior off, its default lambda_min
    threshold -1e-4 (run(3, 10) then uses FAST-Sync)."""
    params = gtsam.ShonanAveragingParameters3(gtsam.LevenbergMarquardtParams.CeresDefaults(),
                                              "CHOLESKY")
    params.setKarcherWeight(0.0)
    return params


def gtsam_fast(path) -> gtsam.ShonanAveraging3:
    """``gtsam.ShonanAveraging3`` of a file in the configuration of :func:`gtsam_parameters`."""
    return gtsam.ShonanAveraging3(path, gtsam_parameters())


def gtsam_from_problem(problem: Problem) -> gtsam.ShonanAveraging3:
    """``gtsam.ShonanAveraging3`` (:func:`gtsam_parameters`) of a problem's measurements, keys
    0..n-1 (GTSAM requires them), isotropic noise of precision kappa (d = 3 only)."""
    measurements = gtsam.BinaryMeasurementsRot3()
    for (i, j), R, kappa in zip(problem.edges.tolist(), problem.rotations, problem.weights):
        measurements.append(gtsam.BinaryMeasurementRot3(
            i, j, gtsam.Rot3(R), gtsam.noiseModel.Isotropic.Precision(3, float(kappa))))
    return gtsam.ShonanAveraging3(measurements, gtsam_parameters())


def bench_core(repeats: int) -> list[dict]:
    rows = []
    for name, filename in DATASETS.items():
        path = gtsam.findExampleDataFile(filename)
        problem = Problem.from_g2o(path)
        oracle = gtsam.ShonanAveraging3(path)   # GTSAM's cost of any rotations we return
        ours = {
            "ours SL spectral": lambda: solve(problem, method="SL"),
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
    for dataset in DATASETS:
        by = {r["method"]: r["seconds"] for r in rows if r["dataset"] == dataset}
        ours = by["ours SL spectral"]
        print(f"{dataset}: GTSAM FAST-Sync / ours = "
              f"{by['gtsam run(3,10) FAST-Sync CHOLESKY'] / ours:.2f}x, GTSAM random / ours = "
              f"{by['gtsam run(initial,3,10) random'] / ours:.1f}x, "
              f"ours random SA / ours default = {by['ours SA random'] / ours:.1f}x")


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
            seconds, out = median_time(lambda: averaging.mean(
                R, metric=metric, order=order, weights=w, algorithm=algorithm), repeats)
            core = (single.core_metric(metric), order,
                    single.core_algorithm(metric, order, algorithm)[1])
            core_seconds, _ = median_time(lambda: _core.averaging.mean(
                q, w, *core, None, 1e-10, 1000), repeats)
            error = np.degrees(averaging.distances(out.rotation[None], center)[0])
            rows.append(dict(mean=f"{metric} L{order} ({algorithm})", seconds=seconds,
                             core_seconds=core_seconds, iterations=out.iterations,
                             converged=out.converged, cost=out.cost, error=error))
    return rows


def bench_multiple(name: str = "sphere2500") -> list[dict]:
    """SL and the multiple-averaging baselines on a bundled dataset, one run each."""
    problem = Problem.from_g2o(gtsam.findExampleDataFile(DATASETS[name]))
    start = time.perf_counter()
    sl = solve(problem, method="SL")
    rows = [_multiple_row("SL", time.perf_counter() - start, sl, sl)]
    runs = {"govindu": lambda: solve(problem, method="govindu"),
            "govindu (unsigned)": lambda: averaging.govindu(problem, signs=False),
            "chordal-linear": lambda: solve(problem, method="chordal-linear"),
            "block-jacobi": lambda: solve(problem, method="block-jacobi"),
            "l1-weiszfeld": lambda: solve(problem, method="l1-weiszfeld")}
    for label, run in runs.items():
        start = time.perf_counter()
        result = run()
        rows.append(_multiple_row(label, time.perf_counter() - start, result, sl))
    start = time.perf_counter()
    init = averaging.chordal_linear(problem).rotations
    result = averaging.l1_weiszfeld(problem, init=init)
    rows.append(_multiple_row("l1-weiszfeld from chordal-linear", time.perf_counter() - start,
                              result, sl))
    for row in rows:
        row["l1"] = averaging.multiple_cost(problem, row.pop("rotations"), order=1)
    return rows


def _multiple_row(label, seconds, result, sl) -> dict:
    aligned = averaging.align(result.rotations, sl.rotations)
    error = np.degrees(averaging.distances(np.swapaxes(aligned, 1, 2) @ sl.rotations, np.eye(3)))
    return dict(method=label, seconds=seconds, f=result.cost, excess=result.cost / sl.cost - 1,
                bound=result.relative_suboptimality, certified=result.certified,
                error_mean=error.mean(), error_max=error.max(), rotations=result.rotations)


def print_averaging(means, multiple, n: int, repeats: int) -> None:
    print(f"single rotation averaging, n = {n} rotations (median of {repeats} calls; 'core' is "
          "the compiled iteration alone, without input checks and conversion)")
    print(f"  {'mean':<36} {'call [ms]':>10} {'core [ms]':>10} {'iter':>5} {'conv':>5} "
          f"{'cost':>14} {'err [deg]':>10}")
    for r in means:
        print(f"  {r['mean']:<36} {1e3 * r['seconds']:10.2f} {1e3 * r['core_seconds']:10.2f} "
              f"{r['iterations']:5d} "
              f"{'yes' if r['converged'] else 'no':>5} {r['cost']:14.6f} {r['error']:10.4f}")
    print("\nmultiple rotation averaging on sphere2500 (one run each; errors after the best "
          "gauge, vs SL)")
    print(f"  {'method':<34} {'time [s]':>9} {'f (ours)':>14} {'f/f_SL-1':>10} "
          f"{'rel. bound':>10} {'cert':>5} {'err mean':>9} {'err max':>8} {'L1 cost':>10}")
    for r in multiple:
        print(f"  {r['method']:<34} {r['seconds']:9.3f} {r['f']:14.6f} {r['excess']:10.2e} "
              f"{r['bound']:10.2e} {'yes' if r['certified'] else 'no':>5} "
              f"{r['error_mean']:9.4f} {r['error_max']:8.4f} {r['l1']:10.3f}")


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
            path = str(datasets.load(name, download=False, fallback=False))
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


def main(argv=None) -> None:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["paper"]:
        from .report import main as report_main
        report_main(argv[1:])
        return
    parser = argparse.ArgumentParser(prog="python -m shonan_gtsam.bench", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("suite", nargs="?", default="core",
                        choices=["core", "factor", "averaging", "posegraph", "paper"])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    if args.suite == "averaging":
        n = 100_000
        print_averaging(bench_single_means(n, args.repeats), bench_multiple(), n, args.repeats)
        return
    if args.suite == "posegraph":
        bench_posegraph()
        return
    if args.suite in ("core",):
        print_core(bench_core(args.repeats))
    micro = bench_factor()
    floor = micro["CustomFactor returning constants"]
    print("\nper-factor linearize, p = 5, d = 3 (median of 5 x 20000 calls)")
    for label, us in micro.items():
        print(f"  {label:<44} {us:6.2f} us  ({us / floor:.2f}x the constant CustomFactor)")


if __name__ == "__main__":
    main()
