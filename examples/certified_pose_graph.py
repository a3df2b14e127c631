"""Your own GTSAM pose graph, certified by solve_poses, then refined by GTSAM's optimizer.

    python examples/certified_pose_graph.py [--poses 400] [--noise 1.0] [--seed 0] [--2d]
    python examples/certified_pose_graph.py --g2o FILE [--2d]

Builds the graph a SLAM front end would hand you: poses x0, x1, ... (``gtsam.symbol('x', i)``
keys) on a helix of several turns (``--2d``: a planar spiral), odometry between consecutive
poses and loop closures to the pose one turn away, each a ``BetweenFactorPose3`` (Pose2) with
an *anisotropic* diagonal noise model (per-axis sigmas: roll/pitch tighter than yaw, forward
tighter than lateral and vertical; loop closures noisier), and one ``PriorFactorPose3`` on x0.
``--noise`` scales every sigma. With ``--g2o FILE`` the graph is ``gtsam.readG2o(FILE, is3D)``
instead, with a prior added at the first key's pose in the file when it has none.

Two costs are at play. GTSAM minimizes its own, geodesic one,

    E(T) = 1/2 sum ||Log(T~_ij^-1 T_i^-1 T_j)||^2_Sigma_ij   (+ the prior's),

with each factor's full (here anisotropic) covariance. ``solve_poses(graph)`` solves SE-Sync's
problem on the same measurements,

    F(R, t) = sum kappa_ij ||R_j - R_i R~_ij||_F^2 + tau_ij ||t_j - t_i - R_i t~_ij||^2,

chordal, with each covariance reduced to isotropic weights kappa = d / (2 tr Sigma_rot),
tau = d / tr Sigma_t, and returns its global optimum with a *proven* lower bound on F*
(status CERTIFIED when F - bound is within the tolerance): no initial guess, no local
minimum. That optimum is not E's (the isotropic weights drop the anisotropy; on the default
helix E is higher at it than at GTSAM's start), but it is close to E's when the noise is
moderate, so ``gtsam.LevenbergMarquardtOptimizer`` from it converges in a few iterations.
The table compares that with GTSAM's own start (``gtsam.InitializePose3.initialize``:
chordal rotations, then translations; in 2D ``gtsam.lago.initialize``, given diagonal
models): E at each start, and after LM from each (iterations, seconds). Equal final errors
mean both reached the same minimum of E. They need not: on SE-Sync's MIT.g2o (``--2d --g2o
MIT.g2o``) LM from LAGO stops at E = 385.12, from ours at 20.60 (measured here).
"""

import argparse
import time

import gtsam
import numpy as np

from shonan_gtsam.poses import solve_poses

X = lambda i: gtsam.symbol("x", i)  # noqa: E731


def helix_graph(poses: int, noise: float, seed: int, planar: bool):
    """A helix (``planar``: a spiral) of ``poses`` poses, 25 a turn: odometry k -> k+1 and a
    loop closure from every third pose to the pose one turn later, anisotropic noise."""
    rng = np.random.default_rng(seed)
    per_turn = 25
    graph = gtsam.NonlinearFactorGraph()
    truth = []
    for k in range(poses):
        angle = 2 * np.pi * k / per_turn
        radius = 10.0 + (0.5 * k / per_turn if planar else 0.0)
        position = radius * np.array([np.cos(angle), np.sin(angle)])
        heading = angle + np.pi / 2
        truth.append(
            gtsam.Pose2(*position, heading)
            if planar
            else gtsam.Pose3(gtsam.Rot3.Yaw(heading), [*position, 0.8 * k / per_turn])
        )
    if planar:  # Pose2 tangent order [x, y, theta]
        odometry = noise * np.array([0.05, 0.15, 0.01])
        closure = noise * np.array([0.2, 0.3, 0.03])
        Between, Prior, dim = gtsam.BetweenFactorPose2, gtsam.PriorFactorPose2, 3
    else:  # Pose3 tangent order [roll, pitch, yaw, x, y, z]
        odometry = noise * np.array([0.005, 0.005, 0.02, 0.05, 0.15, 0.1])
        closure = noise * np.array([0.02, 0.02, 0.05, 0.2, 0.3, 0.3])
        Between, Prior, dim = gtsam.BetweenFactorPose3, gtsam.PriorFactorPose3, 6
    Pose = type(truth[0])
    pairs = [(k, k + 1, odometry) for k in range(poses - 1)]
    pairs += [(k, k + per_turn, closure) for k in range(0, poses - per_turn, 3)]
    for i, j, sigmas in pairs:
        measured = (
            truth[i].between(truth[j]).compose(Pose.Expmap(sigmas * rng.standard_normal(dim)))
        )
        graph.add(Between(X(i), X(j), measured, gtsam.noiseModel.Diagonal.Sigmas(sigmas)))
    graph.add(Prior(X(0), truth[0], gtsam.noiseModel.Diagonal.Sigmas(np.full(dim, 1e-3))))
    return graph, f"{'spiral' if planar else 'helix'} of {poses} poses x0..x{poses - 1}"


def g2o_graph(path: str, planar: bool):
    """``gtsam.readG2o`` (its between factors and their noise), a prior on the first key
    added where the file has none."""
    graph, initial = gtsam.readG2o(path, not planar)
    Prior = gtsam.PriorFactorPose2 if planar else gtsam.PriorFactorPose3
    if not any(isinstance(graph.at(k), Prior) for k in range(graph.size())):
        key = min(initial.keys())
        pose = initial.atPose2(key) if planar else initial.atPose3(key)
        graph.add(Prior(key, pose, gtsam.noiseModel.Isotropic.Sigma(3 if planar else 6, 1e-3)))
    return graph, f"{path} ({initial.size()} poses)"


def gtsam_initialization(graph, planar: bool) -> gtsam.Values:
    """GTSAM's own start. LAGO takes diagonal noise models only: it is given the graph with
    each full model's marginal variances (for its start only; LM runs on ``graph``)."""
    if not planar:
        return gtsam.InitializePose3.initialize(graph)
    diagonal = gtsam.NonlinearFactorGraph()
    for k in range(graph.size()):
        factor = graph.at(k)
        model = factor.noiseModel()
        if isinstance(model, gtsam.noiseModel.Diagonal):
            diagonal.add(factor)
            continue
        variances = gtsam.noiseModel.Diagonal.Variances(np.diag(model.covariance()))
        if isinstance(factor, gtsam.BetweenFactorPose2):
            diagonal.add(gtsam.BetweenFactorPose2(*factor.keys(), factor.measured(), variances))
        else:
            diagonal.add(gtsam.PriorFactorPose2(factor.keys()[0], factor.prior(), variances))
    return gtsam.lago.initialize(diagonal)


def refine(graph, initial):
    """GTSAM's LM to convergence (error tolerances 1e-10): (values, iterations, seconds)."""
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(1e-10)
    params.setAbsoluteErrorTol(1e-10)
    params.setMaxIterations(200)
    start = time.perf_counter()
    optimizer = gtsam.LevenbergMarquardtOptimizer(graph, initial, params)
    values = optimizer.optimize()
    return values, optimizer.iterations(), time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--poses", type=int, default=400, help="poses of the synthetic graph")
    parser.add_argument("--noise", type=float, default=1.0, help="scale of every sigma")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--2d",
        dest="planar",
        action="store_true",
        help="Pose2 (a planar spiral; a 2D file with --g2o)",
    )
    parser.add_argument("--g2o", metavar="FILE", help="a g2o file instead")
    args = parser.parse_args()
    if args.g2o:
        graph, what = g2o_graph(args.g2o, args.planar)
    else:
        graph, what = helix_graph(args.poses, args.noise, args.seed, args.planar)
    print(f"graph: {what}, {graph.size()} factors")

    start = time.perf_counter()
    theirs = gtsam_initialization(graph, args.planar)
    seconds_theirs = time.perf_counter() - start
    start = time.perf_counter()
    result = solve_poses(graph)  # or shonan_gtsam.initialize_poses(graph, certify="poses")
    ours = result.values()  # Pose3 / Pose2 under the graph's own keys
    seconds_ours = time.perf_counter() - start
    print(
        f"solve_poses: {result.status.name}, F = {result.cost:.10g} >= proven bound "
        f"{result.lower_bound:.10g} (F - F* <= {result.suboptimality:.3g}, relative "
        f"{result.relative_suboptimality:.1e}), p = {result.p}, {seconds_ours:.3f} s"
    )

    label = "lago.initialize" if args.planar else "InitializePose3"
    print(
        f"\n{'start':<22}{'init s':>8}{'GTSAM error at start':>22}{'LM iters':>10}"
        f"{'LM s':>8}{'GTSAM error after LM':>22}"
    )
    finals = {}
    for name, initial, seconds in [
        (label, theirs, seconds_theirs),
        ("solve_poses (ours)", ours, seconds_ours),
    ]:
        values, iterations, seconds_lm = refine(graph, initial)
        finals[name] = graph.error(values)
        print(
            f"{name:<22}{seconds:>8.3f}{graph.error(initial):>22.10g}{iterations:>10d}"
            f"{seconds_lm:>8.3f}{finals[name]:>22.10g}"
        )
    a, b = finals.values()
    print(f"\nfinal errors differ by {abs(a - b) / max(abs(a), abs(b), 1e-300):.1e} (relative)")


if __name__ == "__main__":
    main()
