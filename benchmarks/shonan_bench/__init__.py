"""Benchmarks (not tests) and the papers' experiments, kept out of the installed package:
``shonan bench SUITE`` from a source checkout (an editable install), or ``PYTHONPATH=benchmarks
python -m shonan_bench SUITE`` from the repository root.

SUITE is one of core (the default), factor, averaging, posegraph, ``robust [...]`` (robust
averaging with outliers against pytheia: :mod:`shonan_bench.robust`, ``robust --help``),
``scale [...]`` (time and peak memory against n, 10^3 ... 10^6 nodes:
:mod:`shonan_bench.scale`, ``scale --help``) and ``paper [...]``: the
papers' tables (both Table 2s, Shonan Table 1 and App. C, RAveSS Table 1) regenerated side by
side with the published values and GTSAM (:mod:`shonan_bench.report`; ``paper --help`` for
its options). ``--quick`` runs each suite on tiny inputs (a smoke test of a few seconds).

``core``: on gtsam's bundled sphere2500 and pose3example-grid, our default solve (SL,
spectral init) with the native and with the GTSAM backend, and a random-init SA solve,
against ``gtsam.ShonanAveraging3`` in the same process: ``run(initial, 3, 10)`` from its
random initialization with default parameters, and ``run(3, 10)`` (4.3's FAST-Sync
initialization) with method CHOLESKY and the Karcher prior off. Wall time is the median of
``--repeats`` runs; costs are given in GTSAM's convention (0.5 sum kappa ||.||^2) and ours (f,
twice that); the time ratios GTSAM / ours are printed for each backend of ours. Then a scaling
run (:func:`core_scaling`, the runner of ``scale``): 2D SLAM-like graphs of 10^4, 10^5 and
10^6 nodes (``--max-n`` caps them, ``--max-n 0`` leaves the run out), read / init / LM /
certificate time and peak memory of each in a fresh process, and the fitted exponents.

``factor``: the per-factor linearize cost of our ShonanFactor, both as a user's GTSAM graph
calls it (two ``Values.atSOn`` look-ups) and as our LM calls it (rotations from a
``SharedPoint``), against gtsam.ShonanFactor3 and against a CustomFactor that returns
constants (the callback floor).

``averaging``: Hartley et al.'s methods (:mod:`shonan_gtsam.averaging`): the time per call of
each single-rotation mean on 10^5 rotations (median of ``--repeats``), and the multiple
averaging methods against SL on sphere2500 (one run each): cost f, proven bound, and the
rotation error after the best common gauge relative to SL's certified rotations.

``posegraph``: on each SE-Sync graph found locally (``SHONAN_GTSAM_DATA``; 3D and 2D), the
whole call ``solve_poses(path)`` (read, start, staircase, certificate) against SE-Sync's C++
(``sesync_rot FILE --threads 1``, default tolerances and ``--tight``, OpenMP/MKL/OpenBLAS at
one thread; its t_total: read + construction + solve, process start excluded) and GTSAM's
``LevenbergMarquardtOptimizer`` from its chordal initialization (``InitializePose3`` in 3D,
``lago`` in 2D; read + init + LM on the file's own information, a prior fixing the first
key). The methods alternate within each of ``--repeats`` repeats; medians. A Markdown table:
times and ratios, F (SE-Sync's objective, ``PoseProblem.cost``) of each result (SE-Sync's
Fxhat, F at GTSAM's poses), GTSAM's own error at its result and after its LM from our
certified poses (one untimed run: where GTSAM's chordal start falls short of GTSAM's own
optimum, or fails), our status and proven relative gap.
``sesync_rot`` is not a dependency: ``--sesync PATH`` or ``$SHONAN_SESYNC`` names it, and
without it the SE-Sync columns are left empty with a note.
"""

from __future__ import annotations

import argparse
import sys

from .averaging import bench_multiple, bench_single_means, print_averaging
from .common import DATASETS, median_time
from .core import (
    CORE_QUICK_SIZES,
    CORE_SCALING_SIZES,
    bench_core,
    bench_factor,
    core_scaling,
    print_core,
)
from .gtsam_peer import gtsam_fast
from .posegraph import POSEGRAPH_DATASETS, bench_posegraph, gtsam_lm

__all__ = [
    "main",
    "bench_core",
    "bench_factor",
    "bench_single_means",
    "bench_multiple",
    "bench_posegraph",
    "gtsam_fast",
    "gtsam_lm",
    "median_time",
    "SUITES",
]

#: The suites, in ``--help`` order.
SUITES = ["core", "factor", "averaging", "posegraph", "robust", "scale", "paper"]

DESCRIPTION = """\
Benchmarks (not tests). SUITE is one of:

  core       our SL (native and GTSAM backends) and SA against gtsam.ShonanAveraging3 on
             gtsam's bundled sphere2500 and pose3example-grid (median time of --repeats runs,
             cost, bound), then a scaling run on 2D SLAM-like graphs of 10^4..10^6 nodes
             (--max-n caps it, 0 leaves it out)  [default]
  factor     per-factor linearize cost of our ShonanFactor against gtsam.ShonanFactor3
  averaging  Hartley et al.'s single and multiple rotation averaging methods against SL
  posegraph  our certified solve_poses(path) against SE-Sync's sesync_rot (--sesync PATH or
             $SHONAN_SESYNC; default and --tight) and GTSAM's LM from its chordal init on
             the SE-Sync 3D and 2D graphs, whole calls, median of --repeats (needs the files:
             `shonan datasets` says which are missing and where to get them)
  robust     robust averaging with outliers against pytheia
             (`shonan bench robust --help` for its options)
  scale      time and peak memory vs n (10^3 .. 10^6) on synthetic SLAM-, random and
             SfM-like graphs, ours and GTSAM, fitted exponents, a log-log plot
             (`shonan bench scale --help` for its options)
  paper      the papers' tables beside the published values and GTSAM
             (`shonan bench paper --help` for its options)

--quick runs a suite on tiny inputs (a smoke test of a few seconds)."""


def main(argv=None) -> None:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["paper"]:
        from .report import main as report_main

        report_main(argv[1:])
        return
    if argv[:1] == ["robust"]:
        from .robust import main as robust_main

        robust_main(argv[1:])
        return
    if argv[:1] == ["scale"]:
        from .scale import main as scale_main

        scale_main(argv[1:])
        return
    parser = argparse.ArgumentParser(
        prog="shonan bench",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("suite", nargs="?", default="core", choices=SUITES)
    parser.add_argument("--repeats", type=int, default=3, help="runs per timing (median)")
    parser.add_argument("--quick", action="store_true", help="tiny inputs (smoke test)")
    parser.add_argument(
        "--max-n",
        type=int,
        default=None,
        help="core: the largest graph of the scaling run (default "
        f"{CORE_SCALING_SIZES[-1]}; 0 leaves the scaling run out)",
    )
    parser.add_argument(
        "--sesync",
        metavar="PATH",
        default=None,
        help="posegraph: SE-Sync's sesync_rot binary (default $SHONAN_SESYNC; "
        "without either the SE-Sync columns are skipped)",
    )
    args = parser.parse_args(argv)
    repeats = 1 if args.quick else args.repeats
    if args.suite == "averaging":
        n = 1000 if args.quick else 100_000
        name = "pose3example-grid" if args.quick else "sphere2500"
        print_averaging(bench_single_means(n, repeats), bench_multiple(name), n, repeats, name)
        return
    if args.suite == "posegraph":
        bench_posegraph(
            ["tinyGrid3D"] if args.quick else POSEGRAPH_DATASETS,
            repeats=repeats,
            sesync=args.sesync,
        )
        return
    if args.suite == "core":
        print_core(bench_core(repeats, ["pose3example-grid"] if args.quick else DATASETS))
        if args.max_n != 0:
            core_scaling(CORE_QUICK_SIZES if args.quick else CORE_SCALING_SIZES, args.max_n)
    micro = bench_factor(calls=200 if args.quick else 20000)
    floor = micro["CustomFactor returning constants"]
    calls = 200 if args.quick else 20000
    print(f"\nper-factor linearize, p = 5, d = 3 (median of 5 x {calls} calls)")
    for label, us in micro.items():
        print(f"  {label:<44} {us:6.2f} us  ({us / floor:.2f}x the constant CustomFactor)")
