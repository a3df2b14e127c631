"""A small version of the Shonan paper's Table 2: cycle graphs from random starts.

    python examples/reproduce_table2.py [--sizes 20 50] [--seeds 3]

For each size n and noise sigma, each method runs from the paper's random start on the same
seeded problems; a run succeeds when lambda_min >= -1e-4 or its cost is within 5% of the
optimum (the paper's test), here the closed-form C-RAveSS optimum. The time column is the
mean over successful runs (as the paper's); the total time of each method over all its runs
follows the table, and BD (10 s time limit per run, often reached) dominates the wall time.
The full table, with the paper's numbers and GTSAM beside ours, is ``shonan bench paper``.
The protocol is the benchmarks' (``shonan_bench.paper``, in the repository's benchmarks/
folder, which reads the published values from tests/regression/paper_values.py): neither is
installed with the package, so this script runs in a checkout of the repository only, where
it finds them beside itself.
"""

import argparse
import sys
from pathlib import Path

sys.path.append(str(Path(__file__).resolve().parents[1] / "benchmarks"))
from shonan_bench.paper import run_trials, summarize  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--sizes", type=int, nargs="+", default=[20, 50])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--methods", nargs="+", default=["SA", "SL", "LM", "BD"])
    args = parser.parse_args()
    configs = [
        (n, sigma, seed) for n in args.sizes for sigma in (0.2, 0.5) for seed in range(args.seeds)
    ]
    trials = run_trials(configs, args.methods, time_limit=10.0)
    rows = summarize(trials)
    print(
        f"{'n':>4} {'sigma':>5} {'method':<7} {'error %':>9} {'time [s]':>9} {'success':>8} "
        f"{'paper success':>14}"
    )
    for row in rows:
        paper = f"{row['paper'][2]}%" if row["paper"] else "-"
        print(
            f"{row['n']:4d} {row['sigma']:5.1f} {row['method']:<7} {row['error']:9.4f} "
            f"{row['seconds']:9.3f} {100 * row['success']:7.0f}% {paper:>14}"
        )
    totals = {
        method: sum(t.seconds for t in trials if t.method == method) for method in args.methods
    }
    slowest = max(totals, key=totals.get)
    print(
        "\ntotal time over all runs (time [s] above: mean over successful runs only): "
        + ", ".join(f"{method} {seconds:.1f} s" for method, seconds in totals.items())
        + f"; {slowest} dominates ({100 * totals[slowest] / sum(totals.values()):.0f}%)"
    )


if __name__ == "__main__":
    main()
