"""Command line: ``shonan solve INPUT`` (a g2o/TORO file or a dataset name), ``shonan datasets``."""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np

from . import datasets as _datasets
from .datasets import resolve
from .methods import BASELINES, PRESETS, solve
from .posegraph import solve_translations
from .io import read_pose_graph, write_poses_g2o, write_report
from .problem import Problem


def _progress(record) -> None:
    print(f"  p={record.p:<3d} LM {record.lm_iterations:3d} it  f(S)={record.cost:.10g}  "
          f"lambda_min={record.lambda_min:+.3e}  LM {record.seconds_lm:.3f} s  "
          f"eig {record.seconds_eig:.3f} s", file=sys.stderr)


def write_out(out, path, problem, result) -> None:
    """Rotations as g2o vertices; with the input's translations (when it has any), poses
    whose translations solve the linear problem the rotations leave."""
    data = read_pose_graph(path)
    translations = None
    if data.has_translations:   # every measured translation, duplicates included
        order = np.argsort(problem.keys)
        edges = order[np.searchsorted(problem.keys[order], data.edges)]
        translations = solve_translations(problem.n, edges, result.rotations,
                                          data.translations, data.translation_precision)
    write_poses_g2o(out, result.keys, result.rotations, translations)


def _count(value) -> str:
    return "?" if value is None else str(value)


def _print_datasets(data_dir) -> int:
    """``shonan datasets``: the registry as a table with each file's local path or "missing"."""
    table = [("name", "d", "n", "m", "local file")]
    for name, entry, path in _datasets.available(data_dir=data_dir):
        where = str(path) if path else "missing"
        if path and path.name != entry["file"]:
            where += f"  (fallback {entry['fallback']})"
        table.append((name, _count(entry["d"]), _count(entry["n"]), _count(entry["m"]), where))
    widths = [max(len(row[k]) for row in table) for k in range(4)]
    for name, d, n, m, where in table:
        print(f"{name:<{widths[0]}}  {d:>{widths[1]}}  {n:>{widths[2]}}  {m:>{widths[3]}}  {where}")
    env = os.environ.get(_datasets.ENV_VAR)
    print(f"searched: {_datasets.ENV_VAR}={env or '(unset)'}, the cache {_datasets.cache_dir()}, "
          "gtsam's bundled data", file=sys.stderr)
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="shonan", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    run = commands.add_parser("solve", help="certified rotation averaging of a pose graph")
    run.add_argument("input", help="g2o / TORO file, or a dataset name such as sphere2500")
    run.add_argument("--method", default="SL", choices=list(PRESETS) + list(BASELINES))
    run.add_argument("--init", default=None, choices=["spectral", "random"],
                     help="start (default: the method's own; spectral for the staircase)")
    run.add_argument("--seed", type=int, default=None)
    run.add_argument("--p-max", type=int, default=None)
    run.add_argument("--weights", default="information",
                     choices=["information", "unit", "isotropic"])
    run.add_argument("--duplicates", default="keep", choices=["keep", "first"])
    run.add_argument("--out", default=None, help="write the rotations as g2o vertices")
    run.add_argument("--report", default=None, help="write a .json or .csv report")
    run.add_argument("--plot", default=None, help="draw the staircase (needs matplotlib)")
    run.add_argument("--quiet", action="store_true", help="no per-level progress lines")
    bench = commands.add_parser("bench", help="run the benchmarks (python -m shonan_gtsam.bench)")
    bench.add_argument("arguments", nargs=argparse.REMAINDER)
    listing = commands.add_parser("datasets", help="list the benchmark registry and local files")
    listing.add_argument("--data-dir", default=None, help="also search this directory first")
    args = parser.parse_args(argv)
    if args.command == "datasets":
        return _print_datasets(args.data_dir)
    if args.command == "bench":
        from .bench import main as bench_main
        bench_main(args.arguments)
        return 0
    if args.report and not args.report.endswith((".json", ".csv")):
        print(f"shonan: error: --report {args.report}: use a .json or .csv file", file=sys.stderr)
        return 2
    try:
        path = resolve(args.input)
        problem = Problem.from_g2o(path, weights=args.weights, duplicates=args.duplicates)
    except (ValueError, FileNotFoundError) as error:
        print(f"shonan: error: {error}", file=sys.stderr)
        return 2
    pairs = len(np.unique(np.sort(problem.edges, axis=1), axis=0))
    repeated = f", {problem.m - pairs} repeated measurements of a pair kept as separate edges" \
        if pairs < problem.m else ""
    print(f"{path}: n = {problem.n}, m = {problem.m}, d = {problem.d}{repeated}", file=sys.stderr)
    staircase = args.method in PRESETS
    try:
        result = solve(problem, method=args.method, init=args.init, seed=args.seed,
                       p_max=args.p_max,
                       progress=_progress if staircase and not args.quiet else None)
    except ValueError as error:       # e.g. C-RAveSS on a graph that is not a cycle
        print(f"shonan: error: {error}", file=sys.stderr)
        return 2
    print(result.summary())
    if args.out:
        write_out(args.out, path, problem, result)
    if args.report:
        write_report(args.report, result)
    if args.plot:
        from .plot import staircase_figure
        staircase_figure(result, args.plot)
    return 0 if result.certified else 1


if __name__ == "__main__":
    sys.exit(main())
