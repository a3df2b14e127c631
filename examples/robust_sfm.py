"""Robust rotation averaging of an SfM-like view graph with outliers, every inner problem
certified.

    python examples/robust_sfm.py [--cameras 80] [--outliers 0.3]
    python examples/robust_sfm.py --egs path/to/EGs.txt   # a 1DSfM scene (no ground truth)

``robust.solve_robust`` takes what ``solve`` takes: a Problem, a gtsam graph, a path or a
dataset name (``robust.solve_robust("1dsfm:Madrid_Metropolis")``); from the shell,
``shonan robust 1dsfm:Madrid_Metropolis --summary-json s.json --rotations-csv R.csv``.
"""

import argparse
import math

from shonan_gtsam import robust, solve, synthetic, viewgraph
from shonan_gtsam.accuracy import accuracy


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--cameras", type=int, default=80)
    parser.add_argument("--outliers", type=float, default=0.3)
    parser.add_argument("--egs", help="a 1DSfM EGs.txt (cc.txt beside it is used)")
    args = parser.parse_args()
    if args.egs:
        data = viewgraph.read_1dsfm(args.egs)
        print(
            f"{args.egs}: {len(data.edges)} edges, {len(data.cameras)} cameras, largest "
            f"projection to SO(3) {data.max_correction:.2g}"
        )
        problem, truth = data.problem(), None
    else:
        problem, truth = synthetic.sfm_graph(
            args.cameras, 8 * args.cameras, math.radians(2), args.outliers, seed=0
        )
    result = robust.solve_robust(problem, loss="gm", scheme="irls")
    print(result.full_report())  # the line, then one row per inner problem, the timings
    if truth is not None:
        print("robust (IRLS-GM):", accuracy(result.rotations, truth).brief_report())
        print(
            "plain SL:        ",
            accuracy(solve(problem, method="SL").rotations, truth).brief_report(),
        )


if __name__ == "__main__":
    main()
