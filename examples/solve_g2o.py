"""Certified rotations of a g2o / TORO pose graph, with the report printed.

    python examples/solve_g2o.py [PATH_OR_NAME] [--method SL]

Without an argument it solves gtsam's bundled sphere2500.
"""
import argparse

import shonan_gtsam as sg
from shonan_gtsam.result import eigenvalue_text
from shonan_gtsam.datasets import resolve


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("input", nargs="?", default="gtsam:sphere2500")
    parser.add_argument("--method", default="SL", choices=sorted(sg.PRESETS))
    args = parser.parse_args()
    problem = sg.Problem.from_g2o(resolve(args.input))
    print(f"n = {problem.n} rotations, m = {problem.m} measurements, d = {problem.d}")
    result = sg.solve(problem, method=args.method)
    for level in result.levels:
        eigenvalue = eigenvalue_text(level.lambda_min, level.lambda_lower, ".2e", " ")
        print(f"  p = {level.p}: f(S) = {level.cost:.9g}, {eigenvalue}, "
              f"LM {level.lm_iterations} iterations ({level.seconds_lm:.3f} s), "
              f"eigensolver {level.seconds_eig:.3f} s")
    print(result.summary())
    print(f"proven: f(R) - f* <= {result.suboptimality:.3g} "
          f"(lower bound on f*: {result.lower_bound:.9g})")


if __name__ == "__main__":
    main()
