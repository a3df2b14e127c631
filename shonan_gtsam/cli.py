"""Command line: ``shonan solve INPUT`` (a g2o/TORO file or the name of a bundled dataset)."""
from __future__ import annotations

import argparse
import sys

from .datasets import resolve
from .methods import PRESETS, solve
from .problem import Problem


def _progress(record) -> None:
    print(f"  p={record.p:<3d} LM {record.lm_iterations:3d} it  f(S)={record.cost:.10g}  "
          f"lambda_min={record.lambda_min:+.3e}  LM {record.seconds_lm:.3f} s  "
          f"eig {record.seconds_eig:.3f} s", file=sys.stderr)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="shonan", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    run = commands.add_parser("solve", help="certified rotation averaging of a pose graph")
    run.add_argument("input", help="g2o / TORO file, or a dataset name such as sphere2500")
    run.add_argument("--method", default="SL", choices=sorted(PRESETS))
    run.add_argument("--init", default="spectral", choices=["spectral", "random"])
    run.add_argument("--seed", type=int, default=None)
    run.add_argument("--p-max", type=int, default=None)
    run.add_argument("--weights", default="information", choices=["information", "unit"])
    run.add_argument("--duplicates", default="keep", choices=["keep", "first"])
    run.add_argument("--quiet", action="store_true", help="no per-level progress lines")
    args = parser.parse_args(argv)
    try:
        path = resolve(args.input)
        problem = Problem.from_g2o(path, weights=args.weights, duplicates=args.duplicates)
    except (ValueError, FileNotFoundError) as error:
        print(f"shonan: error: {error}", file=sys.stderr)
        return 2
    print(f"{path}: n = {problem.n}, m = {problem.m}, d = {problem.d}", file=sys.stderr)
    result = solve(problem, method=args.method, init=args.init, seed=args.seed,
                   p_max=args.p_max, progress=None if args.quiet else _progress)
    print(result.summary())
    return 0 if result.certified else 1


if __name__ == "__main__":
    sys.exit(main())
