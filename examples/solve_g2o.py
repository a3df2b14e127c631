"""Certified rotations of a g2o / TORO pose graph, with the report printed.

    python examples/solve_g2o.py [PATH_OR_NAME] [--method SL] [--time-limit SECONDS] [--phases]

Without an argument it solves gtsam's bundled sphere2500. ``--time-limit`` stops the solve
where it is (inside LM, an eigensolver or a factorization) and reports TIME_LIMIT with the
proven bound of the point reached; ``--phases`` prints each phase (setup, start, optimize,
certificate, ...) as it begins and ends, and a line every half second while one lasts.
"""

import argparse

import shonan_gtsam as sg
from shonan_gtsam.datasets import resolve
from shonan_gtsam.result import eigenvalue_text


def print_phase(record: sg.PhaseRecord) -> None:
    """One line per phase event: "begin", "running" (a heartbeat) or "end" with its outcome."""
    print(
        f"  [{record.seconds:7.3f} s] {record.phase} {record.detail} {record.event} "
        f"{record.outcome}".rstrip()
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("input", nargs="?", default="gtsam:sphere2500")
    parser.add_argument("--method", default="SL", choices=sorted(sg.PRESETS))
    parser.add_argument("--time-limit", type=float, default=None, metavar="SECONDS")
    parser.add_argument("--phases", action="store_true", help="print each phase of the solve")
    args = parser.parse_args()
    problem = sg.Problem.from_g2o(resolve(args.input))
    print(f"n = {problem.n} rotations, m = {problem.m} measurements, d = {problem.d}")
    result = sg.solve(
        problem,
        method=args.method,
        time_limit=args.time_limit,
        on_phase=print_phase if args.phases else None,
    )
    for level in result.levels:
        eigenvalue = eigenvalue_text(level.lambda_min, level.lambda_lower, ".2e", " ")
        print(
            f"  p = {level.p}: f(S) = {level.cost:.9g}, {eigenvalue}, "
            f"LM {level.iterations} iterations ({level.seconds_lm:.3f} s), "
            f"eigensolver {level.seconds_eig:.3f} s"
        )
    print(result.brief_report())
    print(
        f"proven: f(R) - f* <= {result.suboptimality:.3g} "
        f"(lower bound on f*: {result.lower_bound:.9g})"
    )


if __name__ == "__main__":
    main()
