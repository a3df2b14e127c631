"""Every method of the papers on one problem, side by side: cost, certificate, time.

    python examples/compare_methods.py [dataset or g2o file] [--plot methods.png]

Without an argument: a random graph (100 rotations, 300 measurements, noise 0.3 rad). Each
method returns the same ``Result`` (cost f in our convention, lambda_min of its certificate,
the proven suboptimality bound, status), so the table compares like with like; LM (GTSAM's
geodesic between factors) and the single-shot linear methods are not expected to certify.
"""
import argparse

import shonan_gtsam as sg
from shonan_gtsam.synthetic import random_graph

METHODS = ["SA", "SL", "SK", "S3", "LM", "BD", "RAveSS", "govindu", "chordal-linear",
           "block-jacobi"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("data", nargs="?", help="registry name or g2o file")
    parser.add_argument("--plot", help="write a bar chart of the times to this file")
    args = parser.parse_args()
    if args.data:
        problem = sg.Problem.from_g2o(sg.datasets.resolve(args.data))
        name = args.data
    else:
        problem, _ = random_graph(100, 300, 0.3, seed=0)
        name = "random graph (noise 0.3 rad)"
    print(f"{name}: n = {problem.n}, m = {problem.m}")
    print(f"{'method':<15} {'f':>14} {'f/f*-1':>10} {'lambda_min':>11} {'rel. bound':>10} "
          f"{'time [s]':>9}  status")
    results = {method: sg.solve(problem, method=method) for method in METHODS}
    best = min(r.cost for r in results.values() if r.certified)
    for method, r in results.items():
        print(f"{method:<15} {r.cost:14.8g} {r.cost / best - 1:10.1e} {r.lambda_min:11.1e} "
              f"{r.relative_suboptimality:10.1e} {r.timings['total']:9.3f}  {r.status.name}")
    if args.plot:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        figure, axes = plt.subplots(figsize=(8, 3.5))
        colors = ["tab:green" if r.certified else "tab:gray" for r in results.values()]
        axes.bar(list(results), [r.timings["total"] for r in results.values()], color=colors)
        axes.set_ylabel("time [s]")
        axes.set_title(f"{name} (n = {problem.n}, m = {problem.m}): time per method\n"
                       "green: certified optimum, gray: not certified", fontsize=10)
        axes.tick_params(axis="x", rotation=45)
        figure.tight_layout()
        figure.savefig(args.plot)
        print(f"wrote {args.plot}")


if __name__ == "__main__":
    main()
