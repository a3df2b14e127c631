"""Your own GTSAM pose graph through shonan_gtsam.initialize_poses, then GTSAM's optimizer.

    python examples/existing_graph.py [--poses 200] [--noise 0.15] [--seed 0]

Builds the kind of graph a SLAM front end produces: poses X(k) on a helix with noisy
odometry and loop closures between turns (``gtsam.symbol`` keys, diagonal noise models) and
a prior on X(0) away from the origin. ``pose_initialization`` returns Pose3 values under
those keys (the prior's pose is met exactly) with the certificate of their rotations;
``gtsam.LevenbergMarquardtOptimizer`` then runs from it, and from GTSAM's own chordal
initialization for comparison (error tolerances 1e-10, so that both runs converge and their
costs compare). With the defaults both reach the same optimum; with ``--noise 0.4 --seed 3``
LM from the chordal initialization stops in a local minimum (cost 280.74 against 151.49
from ours, measured here), while our rotations are reported NOT_TIGHT: at that noise the
relaxation no longer certifies them, which the status says.
"""

import argparse

import gtsam
import numpy as np

import shonan_gtsam as sg

X = gtsam.symbol_shorthand.X


def helix_graph(poses: int, noise: float, seed: int):
    """(graph, true poses): odometry k -> k+1 and loop closures to the pose one turn below."""
    rng = np.random.default_rng(seed)
    per_turn = 20
    truth = []
    for k in range(poses):
        angle = 2 * np.pi * k / per_turn
        position = np.array([10 * np.cos(angle), 10 * np.sin(angle), 0.5 * k / per_turn])
        truth.append(gtsam.Pose3(gtsam.Rot3.Yaw(angle + np.pi / 2), position))
    sigmas = np.array([noise, noise, noise, 0.2, 0.2, 0.2])  # [rotation (rad), translation (m)]
    model = gtsam.noiseModel.Diagonal.Sigmas(sigmas)
    graph = gtsam.NonlinearFactorGraph()
    pairs = [(k, k + 1) for k in range(poses - 1)] + [
        (k, k + per_turn) for k in range(0, poses - per_turn, 3)
    ]
    for i, j in pairs:
        measured = (
            truth[i].between(truth[j]).compose(gtsam.Pose3.Expmap(sigmas * rng.standard_normal(6)))
        )
        graph.add(gtsam.BetweenFactorPose3(X(i), X(j), measured, model))
    graph.add(gtsam.PriorFactorPose3(X(0), truth[0], gtsam.noiseModel.Isotropic.Sigma(6, 1e-3)))
    return graph, truth


def optimize(graph, initial):
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(1e-10)
    params.setAbsoluteErrorTol(1e-10)
    optimizer = gtsam.LevenbergMarquardtOptimizer(graph, initial, params)
    return graph.error(optimizer.optimize()), optimizer.iterations()


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--poses", type=int, default=200)
    parser.add_argument("--noise", type=float, default=0.15, help="rotation sigma (rad)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    graph, truth = helix_graph(args.poses, args.noise, args.seed)
    print(f"graph: {graph.size()} factors on {len(truth)} poses X(0)..X({len(truth) - 1})")

    init = sg.pose_initialization(graph)  # or sg.initialize_poses(graph): Values only
    print(f"rotations: {init.result.brief_report()}")
    print(
        f"initialization: GTSAM cost {graph.error(init.values):.6g} in "
        f"{init.timings['total']:.3f} s; X(0) = prior: "
        f"{init.values.atPose3(X(0)).equals(truth[0], 1e-6)}"
    )

    for label, initial in [
        ("ours", init.values),
        ("chordal", gtsam.InitializePose3.initialize(graph)),
    ]:
        cost, iterations = optimize(graph, initial)
        print(f"LM from {label + ':':<8} cost {cost:.10g} after {iterations} iterations")


if __name__ == "__main__":
    main()
