"""Every method of the papers on one problem, side by side: cost, certificate, time.

    python examples/compare_methods.py [dataset or g2o file] [--plot methods.png]

Without an argument: a random graph (100 rotations, 300 measurements, noise 0.3 rad). Every
method of ``sg.PRESETS`` and ``sg.BASELINES`` runs; each returns the same ``Result`` (cost f in
our convention, the proven lower bound on lambda_min of its certificate, the proven
suboptimality bound, status), so the
table compares like with like. LM (GTSAM's geodesic between factors), the single-level
staircases S3/S4/S5 (no escape) and the single-shot linear and L1 methods carry no guarantee
(the certificate says when they happen to reach the optimum);
C-RAveSS is the closed form of a *cycle* graph and is listed as "not applicable" on any other
graph. The bar chart of the times is on a log scale (BD's sweeps take 10-100x the others).
"""

import argparse

import shonan_gtsam as sg
from shonan_gtsam.synthetic import random_graph

METHODS = list(sg.PRESETS) + list(sg.BASELINES)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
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
    print(
        f"{'method':<15} {'f':>14} {'f/f*-1':>10} {'lambda_min>=':>12} {'rel. bound':>10} "
        f"{'time [s]':>9}  status"
    )
    results, skipped = {}, {}
    for method in METHODS:
        try:
            results[method] = sg.solve(problem, method=method)
        except ValueError as error:  # C-RAveSS on a graph that is not a cycle
            skipped[method] = str(error)
    best = min(r.cost for r in results.values() if r.certified)
    for method in METHODS:
        if method in skipped:
            print(f"{method:<15} not applicable: {skipped[method]}")
            continue
        r = results[method]
        print(
            f"{method:<15} {r.cost:14.8g} {r.cost / best - 1:10.1e} {r.lambda_lower:12.1e} "
            f"{r.relative_suboptimality:10.1e} {r.timings['total']:9.3f}  {r.status.name}"
        )
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        figure, axes = plt.subplots(figsize=(9, 3.8))
        colors = ["tab:green" if r.certified else "tab:gray" for r in results.values()]
        seconds = [max(r.timings["total"], 1e-4) for r in results.values()]
        bars = axes.bar(list(results), seconds, color=colors)
        axes.bar_label(bars, labels=[f"{s:.3g}" for s in seconds], fontsize=7, padding=2)
        axes.set_yscale("log")
        axes.set_ylim(min(seconds) / 2, max(seconds) * 3)
        axes.set_ylabel("time [s] (log scale)")
        axes.set_title(
            f"{name} (n = {problem.n}, m = {problem.m}): time per method\n"
            "green: certified optimum, gray: not certified"
            + (f"; not applicable: {', '.join(skipped)}" if skipped else ""),
            fontsize=10,
        )
        axes.tick_params(axis="x", rotation=45)
        figure.tight_layout()
        figure.savefig(args.plot, dpi=100)
        print(f"wrote {args.plot}")


if __name__ == "__main__":
    main()
