"""Robust rotation averaging (shonan_gtsam.robust): losses, schedules, planted outliers."""

import math
import warnings

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from shonan_gtsam import robust, solve, synthetic
from shonan_gtsam.accuracy import accuracy
from shonan_gtsam.options import RobustOptions, SolveOptions
from shonan_gtsam.problem import Problem
from shonan_gtsam.result import Status

VARIANTS = [
    ("gm", "irls"),
    ("huber", "irls"),
    ("cauchy", "irls"),
    ("l1/2", "irls"),
    ("tls", "gnc"),
    ("gm", "gnc"),
]


# --- losses and schedules, hand-computed ---------------------------------------------------


def test_irls_weights_by_hand():
    r = np.array([0.5, 2.0])
    assert robust.irls_weights("huber", r, 1.0) == pytest.approx([1.0, 0.5])
    assert robust.irls_weights("cauchy", np.array([1.0, 3.0]), 1.0) == pytest.approx([0.5, 0.1])
    assert robust.irls_weights("gm", np.array([1.0, 0.0]), 1.0) == pytest.approx([0.25, 1.0])
    assert robust.irls_weights("l1/2", np.array([4.0, 0.0]), 1.0) == pytest.approx([1 / 8, 1e3])


@pytest.mark.parametrize("loss", robust.IRLS_LOSSES)
def test_irls_weights_are_derivative_over_r(loss):
    """w(r) = rho'(r) / r, the derivative by central differences of loss_values."""
    r, c, h = np.array([0.05, 0.3, 0.9, 2.5]), 0.7, 1e-6
    derivative = (robust.loss_values(loss, r + h, c) - robust.loss_values(loss, r - h, c)) / (2 * h)
    assert robust.irls_weights(loss, r, c) == pytest.approx(derivative / r, rel=1e-6)


def test_losses_by_hand():
    assert robust.loss_values("huber", np.array([0.5, 2.0]), 1.0) == pytest.approx([0.125, 1.5])
    assert robust.loss_values("tls", np.array([0.5, 2.0]), 1.0) == pytest.approx([0.25, 1.0])
    assert robust.loss_values("gm", np.array([1.0]), 1.0) == pytest.approx([0.25])
    assert robust.loss_values("cauchy", np.array([1.0]), 2.0) == pytest.approx([2 * math.log(1.25)])
    assert robust.loss_values("l1/2", np.array([4.0]), 1.0) == pytest.approx([4.0])


def test_gnc_weights_by_hand():
    # TLS at mu = 1, c = 1: inner band r^2 <= 1/2, outer r^2 >= 2, sqrt(2)/r - 1 between
    r = np.sqrt([0.25, 1.0, 3.0])
    assert robust.gnc_weights("tls", r, 1.0, 1.0) == pytest.approx([1.0, math.sqrt(2) - 1, 0.0])
    assert robust.gnc_weights("gm", np.array([1.0]), 1.0, 2.0) == pytest.approx([4 / 9])
    # GM's surrogate at mu = 1 is GM: the GNC and IRLS weights agree
    r = np.linspace(0, 3, 7)
    assert robust.gnc_weights("gm", r, 0.8, 1.0) == pytest.approx(robust.irls_weights("gm", r, 0.8))


def test_gnc_schedules_by_hand():
    assert robust.gnc_initial_mu("gm", 2.0, 1.0) == 8.0
    assert robust.gnc_initial_mu("gm", 0.1, 1.0) == 1.0
    assert robust.gnc_next_mu("gm", 8.0) == pytest.approx(8 / 1.4)
    assert robust.gnc_next_mu("gm", 1.2) == 1.0
    assert robust.gnc_initial_mu("tls", 1.0, 1.0) == 1.0
    assert robust.gnc_initial_mu("tls", 0.5, 1.0) == math.inf
    assert robust.gnc_next_mu("tls", 1.0) == pytest.approx(1.4)


def test_chordal_and_residual_angles():
    for angle in (0.0, 3.0, 45.0, 179.0):
        A = Rotation.from_rotvec([0, 0, math.radians(angle)]).as_matrix()
        assert robust.chordal(angle) == pytest.approx(np.linalg.norm(A - np.eye(3)), abs=1e-12)
        assert robust.residual_angles_deg(np.array([robust.chordal(angle)])) == pytest.approx(
            [angle], abs=1e-9
        )


# --- solves --------------------------------------------------------------------------------


@pytest.mark.parametrize("loss,scheme", [("gm", "irls"), ("tls", "gnc")])
def test_no_outliers_gives_the_plain_sl_optimum(loss, scheme):
    problem, _ = synthetic.sfm_graph(40, 240, math.radians(2), 0.0, seed=3)
    plain = solve(problem, method="SL")
    result = robust.solve_robust(problem, loss=loss, scheme=scheme, final="inliers")
    assert result.inliers.all() and result.certified and plain.certified
    assert result.final.cost == pytest.approx(plain.cost, rel=1e-6)
    assert accuracy(result.rotations, plain.rotations).max_deg < 1e-6


def test_no_outliers_tls_weighted_final_is_the_plain_sl_optimum():
    """TLS's fixed-point weights are binary: final="weighted" is then the SL problem too."""
    problem, _ = synthetic.sfm_graph(40, 240, math.radians(2), 0.0, seed=3)
    plain = solve(problem, method="SL")
    result = robust.solve_robust(problem, loss="tls", final="weighted")
    assert result.final.cost == pytest.approx(plain.cost, rel=1e-6)
    assert accuracy(result.rotations, plain.rotations).max_deg < 1e-6


def test_fixed_point_weights_by_hand():
    r = np.array([0.5, 2.0])
    assert robust.fixed_point_weights("tls", r, 1.0) == pytest.approx([1.0, 0.0])
    assert robust.fixed_point_weights("gm", r, 1.0) == pytest.approx([1 / 1.5625, 1 / 25])


def test_weighted_final_is_a_fixed_point_of_the_loss():
    """final="weighted" returns rotations that solve the weighted problem with the loss's
    weights of their own residuals (on the inliers): a stationary point of the robust loss,
    up to the scheme's stopping rule. Re-solving with the weights of the returned rotations
    moves them by < 0.01 degree (Geman-McClure; Cauchy's slower IRLS stops on the loss
    change 0.012 degree away on this graph), and the outliers are still found."""
    loss = "gm"
    problem, truth, bad = synthetic.sfm_graph(
        50, 400, math.radians(2), 0.3, seed=5, return_outliers=True
    )
    result = robust.solve_robust(problem, loss=loss, final="weighted", step_tol=1e-8)
    assert np.array_equal(result.inliers, ~bad) and result.certified
    c = robust.chordal(5.0)
    w = robust.fixed_point_weights(loss, robust.residuals(problem, result.rotations), c)
    again = robust._Inner(problem, robust.LOSSES[loss], c, robust.chordal(10.0), SolveOptions())(
        np.where(result.inliers, w, 0.0), result.rotations
    )
    assert again.certified
    assert accuracy(again.rotations, result.rotations).max_deg < 1e-2
    # its final cost is that weighted problem's (the inliers' weights are not 1)
    plain = robust.solve_robust(problem, loss=loss, final="inliers")
    assert result.final.cost < plain.final.cost


@pytest.mark.parametrize("kind,fraction", [("uniform", 0.3), ("structured", 0.15)])
@pytest.mark.parametrize("loss,scheme", VARIANTS)
def test_planted_outliers_are_all_found(loss, scheme, kind, fraction):
    """Uniform outliers at 30 %, mirrored ones (a symmetric scene) at 15 %: above that the
    mirrored edges of a camera can outvote its true ones (at 20 % IRLS flips one camera by
    180 degrees on this graph while GNC does not)."""
    problem, truth, bad = synthetic.sfm_graph(
        50, 400, math.radians(1), fraction, seed=5, outliers=kind, return_outliers=True
    )
    result = robust.solve_robust(problem, loss=loss, scheme=scheme)
    assert np.array_equal(result.inliers, ~bad)
    assert result.method == f"{scheme}-{loss}" and result.certified
    assert accuracy(result.rotations, truth).median_deg < 1.0
    assert result.weights.shape == (problem.m,) and result.residuals_deg.shape == (problem.m,)
    records = result.iterations
    assert len(records) >= 2 and records[-1].inliers == (~bad).sum()
    assert all(record.certified for record in records)
    # GNC: the start (plain SL) and the final problem have no mu, the schedule's problems do
    scheduled = [record.mu is not None for record in records]
    assert scheduled == [False] + [scheme == "gnc"] * (len(records) - 2) + [False]


def test_time_limit_stops_every_inner_staircase_and_says_so():
    """time_limit is the whole call's: with 0 the first inner staircase stops at once (LM's
    deadline), the scheme stops after it, the final problem too; each is recorded
    TIME_LIMIT and not certified, and so is the result."""
    problem, _ = synthetic.sfm_graph(50, 400, math.radians(2), 0.5, seed=5)
    assert solve(problem, method="SL").p > 3
    result = robust.solve_robust(problem, loss="tls", time_limit=0.0)
    assert all(
        record.status is Status.TIME_LIMIT and not record.certified for record in result.iterations
    )
    assert not result.certified and result.final.status is Status.TIME_LIMIT


def test_inner_problems_do_not_climb():
    """At 50 % outliers the plain problem is not tight (SL climbs); GNC's inner problems stop
    at rank d + INNER_LIFT, those not certified there are reported MAX_RANK, and the final
    problem (on the inliers) is certified."""
    problem, _ = synthetic.sfm_graph(50, 400, math.radians(2), 0.5, seed=5)
    assert solve(problem, method="SL").p > 3
    result = robust.solve_robust(problem, loss="tls")
    scheme = result.iterations[:-1]
    assert all(record.rank <= 3 + robust.INNER_LIFT for record in scheme)
    assert any(record.status is Status.MAX_RANK and not record.certified for record in scheme)
    assert all(record.certified or record.status is Status.MAX_RANK for record in scheme)
    assert result.final.certified


def test_noiseless_data_stops_at_the_fixed_point():
    """Exact measurements: the loss is ~1e-29 after the first inner problem and the solution a
    fixed point; the absolute loss floor (or the gauge-free rotation change) stops IRLS at
    once instead of running all max_iterations."""
    problem, truth = synthetic.sfm_graph(40, 240, 0.0, 0.0, seed=3)
    for loss in ("gm", "l1/2"):
        result = robust.solve_robust(problem, loss=loss)
        assert len(result.iterations) <= 3 and result.certified
        assert accuracy(result.rotations, truth).max_deg < 1e-6


def test_rotation_change_ignores_the_gauge():
    rng = np.random.default_rng(0)
    R = synthetic.random_initialization(6, rng)
    G = synthetic.random_initialization(1, rng)[0]
    assert robust.rotation_change(G @ R, R) < 1e-12
    moved = R.copy()
    moved[2] = R[2] @ Rotation.from_rotvec([0, 0, 0.1]).as_matrix()
    assert robust.rotation_change(moved, R) > 0.05


def test_l1_start_escapes_the_mirror_minimum():
    """20 % mirrored outliers (a symmetric scene): from the least-squares spectral estimate
    IRLS-GM keeps one camera turned by 180 degrees; from the tangent-space L1 estimate (the
    default start) every outlier is found and every camera is within 1 degree."""
    problem, truth, bad = synthetic.sfm_graph(
        50, 400, math.radians(1), 0.2, seed=5, outliers="structured", return_outliers=True
    )
    assert accuracy(robust.solve_robust(problem, init="spectral").rotations, truth).max_deg > 170
    result = robust.solve_robust(problem)
    assert np.array_equal(result.inliers, ~bad) and result.certified
    assert accuracy(result.rotations, truth).max_deg < 1.0


def test_twisted_pairs_are_found():
    problem, truth, bad = synthetic.sfm_graph(
        50, 400, math.radians(1), 0.25, seed=5, outliers="twisted", return_outliers=True
    )
    result = robust.solve_robust(problem)
    assert np.array_equal(result.inliers, ~bad)
    assert accuracy(result.rotations, truth).max_deg < 1.0


def test_l1_rotations_recover_exact_rotations_through_consistent_outliers():
    """Tangent-space L1 from a start 10 degrees off, 30 % outliers that agree with another
    scene: with a stop at 1e-4 rad the median camera lands within 0.01 degree of the truth,
    every camera within 1 degree."""
    problem, truth = synthetic.sfm_graph(60, 480, 0.0, 0.3, seed=2, outliers="consistent")
    rng = np.random.default_rng(0)
    start = truth @ synthetic.axis_angle_rotations(np.full(60, math.radians(10)), rng)
    found = accuracy(robust.l1_rotations(problem, start, tol=1e-4, steps=100), truth)
    assert found.median_deg < 0.01 and found.max_deg < 1.0


def test_l1_rotations_stop_at_their_deadline():
    """l1_rotations(deadline=): past it no further step starts (one step, as steps=1)."""
    problem, truth = synthetic.sfm_graph(60, 480, 0.0, 0.3, seed=2, outliers="consistent")
    rng = np.random.default_rng(0)
    start = truth @ synthetic.axis_angle_rotations(np.full(60, math.radians(10)), rng)
    one = robust.l1_rotations(problem, start, steps=1)
    assert np.array_equal(robust.l1_rotations(problem, start, deadline=0.0), one)
    assert not np.array_equal(robust.l1_rotations(problem, start), one)


def test_quaternion_helpers_match_scipy():
    rng = np.random.default_rng(1)
    x = rng.standard_normal((50, 3))
    x[:2] *= 1e-12
    a, b = Rotation.from_rotvec(x), Rotation.random(50, random_state=2)
    product = Rotation.from_quat(robust._qmul(a.as_quat().T, b.as_quat().T).T)
    assert product.as_matrix() == pytest.approx((a * b).as_matrix(), abs=1e-14)
    assert Rotation.from_quat(robust._qexp(x).T).as_matrix() == pytest.approx(
        a.as_matrix(), abs=1e-14
    )


def test_l1_residuals_against_scipy():
    """_core.l1_residuals (cpp/l1_step.hpp): b_e = log(R_i R_ij R_j^T) as a rotation vector,
    whatever the signs of the quaternions, w_e = kappa_e / max(|b_e|, delta) and
    rhs = -A^T diag(w) b, against scipy and a loop over the edges; a bad index is an error."""
    from shonan_gtsam import _core

    rng = np.random.default_rng(4)
    n, m, delta = 12, 40, 1e-4
    edges = rng.integers(0, n, (m, 2))
    nodes, measured = Rotation.random(n, random_state=5), Rotation.random(m, random_state=6)
    kappa = rng.uniform(0.5, 2.0, m)
    sign = np.where(rng.random(n) < 0.5, -1.0, 1.0)[:, None]
    w, rhs = _core.l1_residuals(edges, measured.as_quat(), sign * nodes.as_quat(), kappa, delta)
    i, j = edges.T
    b = (nodes[i] * measured * nodes[j].inv()).as_rotvec()
    theta = np.linalg.norm(b, axis=1)
    assert w == pytest.approx(kappa / np.maximum(theta, delta), rel=1e-12)
    expected = np.zeros((n, 3))
    for e in range(m):
        expected[i[e]] -= w[e] * b[e]
        expected[j[e]] += w[e] * b[e]
    assert rhs == pytest.approx(expected, abs=1e-12)
    with pytest.raises(IndexError, match="edge index"):
        _core.l1_residuals(edges + n, measured.as_quat(), nodes.as_quat(), kappa, delta)


def test_relative_auc_by_brute_force():
    """AUC@t of all pairs' relative rotation errors, against a loop over the pairs; a missing
    camera's pairs count, never within."""
    rng = np.random.default_rng(3)
    truth = synthetic.random_initialization(25, rng)
    estimate = (
        Rotation.random(random_state=4).as_matrix()
        @ truth
        @ synthetic.axis_angle_rotations(rng.normal(0, math.radians(3), 25), rng)
    )
    estimate[7] = np.nan
    errors = []
    for i in range(25):
        for j in range(i + 1, 25):
            E = (estimate[i].T @ estimate[j]) @ (truth[i].T @ truth[j]).T
            errors.append(
                np.degrees(np.arccos(np.clip((np.trace(E) - 1) / 2, -1, 1)))
                if np.isfinite(E).all()
                else np.inf
            )
    errors = np.array(errors)
    auc = accuracy(estimate, truth).auc
    for t in (1.0, 5.0, 10.0):
        assert auc[t] == pytest.approx(np.sum(1 - errors[errors <= t] / t) / len(errors), abs=1e-12)
    assert accuracy(truth, truth).auc == {1.0: 1.0, 5.0: 1.0, 10.0: 1.0}


def test_plain_sl_fails_where_robust_succeeds():
    problem, truth, bad = synthetic.sfm_graph(
        50, 400, math.radians(1), 0.3, seed=5, return_outliers=True
    )
    assert accuracy(solve(problem, method="SL").rotations, truth).median_deg > 3.0


def test_spanning_tree_start():
    """A tree through outliers is a bad start: the convex Huber loss recovers from it (the
    redescending ones keep the wrong subtrees: their documented start is L1)."""
    problem, truth, bad = synthetic.sfm_graph(
        50, 400, math.radians(1), 0.2, seed=6, return_outliers=True
    )
    result = robust.solve_robust(problem, loss="huber", init="tree")
    assert np.array_equal(result.inliers, ~bad)


def test_maximum_spanning_tree_follows_the_heaviest_edges():
    """On a triangle with one wrong, light edge the tree keeps the two heavy exact ones."""
    truth = synthetic.random_initialization(3, np.random.default_rng(0))
    edges = np.array([[0, 1], [1, 2], [0, 2]])
    R = np.swapaxes(truth[edges[:, 0]], 1, 2) @ truth[edges[:, 1]]
    R[2] = np.eye(3)
    problem = Problem(edges, R, np.array([5.0, 4.0, 1.0]), np.arange(3))
    start = robust._maximum_spanning_tree(problem)
    assert accuracy(start, truth).max_deg < 1e-9


def test_bad_arguments():
    problem, _ = synthetic.sfm_graph(20, 60, 0.01, 0.0, seed=1)
    with pytest.raises(ValueError, match="unknown loss"):
        robust.solve_robust(problem, loss="l2")
    with pytest.raises(ValueError, match="not 'irls'"):
        robust.solve_robust(problem, loss="tls", scheme="irls")
    with pytest.raises(ValueError, match="init must be one of"):
        robust.solve_robust(problem, init="median")
    with pytest.raises(ValueError, match="final must be one of"):
        robust.solve_robust(problem, final="all")
    with pytest.raises(ValueError, match="components must be one of"):
        robust.solve_robust(problem, components="all")


def _two_scenes():
    """Two disjoint SfM graphs (30 and 20 cameras, 20 % outliers) and an isolated key."""
    a, truth_a, bad_a = synthetic.sfm_graph(
        30, 240, math.radians(1), 0.2, seed=1, return_outliers=True
    )
    b, truth_b, bad_b = synthetic.sfm_graph(
        20, 160, math.radians(1), 0.2, seed=2, return_outliers=True
    )
    problem = Problem(
        np.concatenate([a.edges, b.edges + 30]),
        np.concatenate([a.rotations, b.rotations]),
        np.concatenate([a.weights, b.weights]),
        np.arange(51),
    )
    return problem, (truth_a, truth_b), np.concatenate([bad_a, bad_b])


def test_every_component_or_the_largest():
    """components="each" solves both scenes (each its own gauge), "largest" the 30 cameras
    and leaves the others NaN; the isolated key is NaN either way."""
    problem, (truth_a, truth_b), bad = _two_scenes()
    each = robust.solve_robust(problem)
    assert len(each.components) == 2 and each.certified
    assert np.array_equal(each.inliers, ~bad)
    assert accuracy(each.rotations[:30], truth_a).max_deg < 1.0
    assert accuracy(each.rotations[30:50], truth_b).max_deg < 1.0
    assert np.isnan(each.rotations[50]).all()
    assert len(each.iterations) == sum(len(p.iterations) for p in each.components)
    with warnings.catch_warnings():
        warnings.simplefilter("error", robust.LowInlierWarning)  # counted on solved edges
        largest = robust.solve_robust(problem, components="largest")
    assert len(largest.components) == 1 and np.isnan(largest.rotations[30:]).all()
    assert accuracy(largest.rotations[:30], truth_a).max_deg < 1.0
    assert np.isnan(largest.residuals_deg[240:]).all()  # the second scene's edges


def test_priors_keep_the_world_frame():
    """A prior on every camera (edges from the world key 99, R_w,k = R_k): the rotations come
    back in the world frame, R_world = I, without an alignment."""
    problem, truth = synthetic.sfm_graph(30, 240, math.radians(1), 0.2, seed=4)
    priors = np.stack([np.full(30, 30), np.arange(30)], 1)
    world = Problem(
        np.concatenate([problem.edges, priors]),
        np.concatenate([problem.rotations, truth]),
        np.concatenate([problem.weights, np.ones(30)]),
        np.r_[np.arange(30), 99],
        world=99,
    )
    result = robust.solve_robust(world)
    assert result.rotations[30] == pytest.approx(np.eye(3), abs=1e-12)
    angles = robust.residual_angles_deg(np.linalg.norm(result.rotations[:30] - truth, axis=(1, 2)))
    assert angles.max() < 1.0


# --- option checks (issue 27.11) ---------------------------------------------------------


@pytest.mark.parametrize(
    "options, message",
    [
        (dict(loss="cauchy", scale_deg=0.0), r"scale_deg must be an angle in \(0, 180\].*got 0\.0"),
        (dict(loss="gm", scheme="gnc", scale_deg=0.0), r"scale_deg .* got 0\.0"),
        (dict(loss="tls", inlier_deg=0.0), r"inlier_deg .* got 0\.0"),
        (dict(loss="l1/2", scale_deg=math.nan), r"scale_deg .* got nan"),
        (dict(loss="l1/2", scale_deg=1e6), r"scale_deg .* got 1000000\.0"),
        (dict(loss="huber", scale_deg=-1.0), r"scale_deg .* got -1\.0"),
        (dict(loss="huber", scale_deg=math.inf), r"scale_deg .* got inf"),
        (dict(loss="huber", inlier_deg=-5.0), r"inlier_deg .* got -5\.0"),
        (dict(loss="huber", inlier_deg=181.0), r"inlier_deg .* got 181\.0"),
        (dict(scale_deg="5"), r"scale_deg .* got '5'"),
        (dict(step_tol=-1e-4), r"step_tol must be finite and >= 0, got -0\.0001"),
        (dict(step_tol=math.nan), r"step_tol must be finite and >= 0, got nan"),
        (dict(step_tol=math.inf), r"step_tol must be finite and >= 0, got inf"),
        (dict(max_iterations=0), r"max_iterations must be an integer >= 1, got 0"),
        (dict(max_iterations=2.5), r"max_iterations .* got 2\.5"),
        (dict(max_iterations=True), r"max_iterations .* got True"),
        (dict(time_limit=-1.0), r"time_limit must be None or >= 0 seconds, got -1\.0"),
        (dict(time_limit=math.nan), r"time_limit .* got nan"),
        (dict(rtol=-1.0), r"rtol and atol must be finite and >= 0"),
        (dict(atol=math.nan), r"rtol and atol must be finite and >= 0"),
        (
            dict(loss="L2"),
            r"unknown loss 'L2'; choose from \['huber', 'cauchy', 'gm', 'l1/2', 'tls'\]",
        ),
    ],
)
def test_every_option_is_checked_up_front(options, message):
    problem, _ = synthetic.sfm_graph(20, 60, 0.01, 0.0, seed=1)
    with pytest.raises(ValueError, match=message):
        robust.solve_robust(problem, **options)


def test_angles_at_the_ends_of_their_range_are_accepted():
    problem, _ = synthetic.sfm_graph(20, 60, 0.01, 0.0, seed=1)
    low, high = robust.ANGLE_RANGE_DEG
    assert robust.solve_robust(
        problem, loss="huber", scale_deg=high, inlier_deg=high, max_iterations=np.int64(3)
    ).certified
    assert robust.solve_robust(problem, loss="cauchy", scale_deg=low).loss > 0


@pytest.mark.parametrize("loss", ["huber", "tls"])
def test_no_inliers_is_never_certified(loss):
    """With an inlier threshold below every residual the final problem keeps no edge at full
    weight (all at WEIGHT_FLOOR): its optimum certifies nothing about the robust problem."""
    problem, _ = synthetic.sfm_graph(20, 60, 0.01, 0.0, seed=1)
    result = robust.solve_robust(
        problem, loss=loss, inlier_deg=robust.ANGLE_RANGE_DEG[0], max_iterations=5
    )
    assert not result.inliers.any()
    assert not result.certified
    assert "no inliers, not certified" in result.summary()


@pytest.mark.parametrize("peer", ["pytheia-tree", "pycolmap"])
def test_peer_from_its_tree_and_with_counts(peer):
    """Theia from its maximum spanning tree, GLOMAP with inlier counts (num_matches and the
    INLIER_MATCH_COUNT reweighting): both read our convention (accurate on a clean graph)."""
    from shonan_bench import robust as bench

    package, run = bench.PEERS[peer]
    pytest.importorskip(package)
    problem, truth = synthetic.sfm_graph(40, 300, math.radians(1), 0.0, seed=2)
    counts = np.random.default_rng(0).integers(15, 500, problem.m)
    assert accuracy(run(problem, counts), truth).median_deg < 0.5


def test_bench_rows_name_the_outliers_noise_and_auc():
    from shonan_bench import robust as bench

    rows = bench.bench_robust(
        sizes=(30,),
        sigmas_deg=(1.0,),
        fractions=(0.2,),
        variants=[bench.DEFAULT_VARIANT],
        outliers=("twisted",),
        noises=("isotropic",),
        baselines=False,
        progress=lambda _: None,
    )
    assert {row["method"] for row in rows} <= {bench.DEFAULT_VARIANT, *bench.PEERS}
    ours = next(row for row in rows if row["method"] == bench.DEFAULT_VARIANT)
    assert ours["outliers"] == "twisted" and ours["noise"] == "isotropic"
    assert set(ours["auc"]) == {1.0, 5.0, 10.0} and ours["auc"][10.0] > 0.9
    assert ours["cpu_seconds"] > 0 and ours["inner_certified"] == ours["inner_problems"]


# --- options, result and loss registry (issue 26) -----------------------------------------


def test_the_loss_registry_gives_the_schemes():
    assert robust.SCHEMES == {name: loss.schemes for name, loss in robust.LOSSES.items()}
    assert robust.IRLS_LOSSES == ("huber", "cauchy", "gm", "l1/2")
    assert robust.GNC_LOSSES == ("gm", "tls")
    with pytest.raises(ValueError, match=r"IRLS takes the losses .*, not 'tls'"):
        robust.irls_weights("tls", np.array([1.0]), 1.0)
    with pytest.raises(ValueError, match="unknown loss 'l2'"):
        robust.loss_values("l2", np.array([1.0]), 1.0)


def test_former_keywords_start_and_tol_still_work():
    problem, _ = synthetic.sfm_graph(20, 60, 0.01, 0.1, seed=1)
    new = robust.solve_robust(problem, loss="huber", init="spectral", step_tol=1e-4)
    with pytest.warns(DeprecationWarning, match=r"(start|tol)=\.\.\.\) is now") as caught:
        old = robust.solve_robust(problem, loss="huber", start="spectral", tol=1e-4)
    assert np.array_equal(old.rotations, new.rotations)
    assert {warning.filename for warning in caught} == {__file__}  # the caller's line
    for both in (dict(tol=1e-4, step_tol=1e-4), dict(start="l1", init="l1")):
        with pytest.raises(TypeError, match="former name"):
            robust.solve_robust(problem, loss="huber", **both)


def test_options_object_and_keywords_are_the_same_call():
    problem, _ = synthetic.sfm_graph(20, 60, 0.01, 0.1, seed=1)
    options = RobustOptions(loss="huber", inner=SolveOptions(rtol=1e-8))
    by_object = robust.solve_robust(problem, options)
    by_keywords = robust.solve_robust(problem, loss="huber", rtol=1e-8)
    assert np.array_equal(by_object.rotations, by_keywords.rotations)
    assert by_object.final.tolerance == by_keywords.final.tolerance
    with pytest.raises(TypeError, match="unexpected keyword argument"):
        robust.solve_robust(problem, lose="huber")
    with pytest.raises(ValueError, match="inner init, seed: not options of the inner"):
        robust.solve_robust(problem, inner=SolveOptions(init="random", seed=3))


def test_inner_problems_use_the_inner_eigensolver():
    """eigensolver="iterative" reaches every inner staircase (and the spectral starts): no
    factorization, so nothing is proven and the best status is ESTIMATED_OPTIMAL."""
    problem, _ = synthetic.sfm_graph(20, 60, 0.01, 0.1, seed=1)
    result = robust.solve_robust(problem, max_iterations=3, eigensolver="iterative", rtol=1e-4)
    assert {record.status for record in result.iterations} == {Status.ESTIMATED_OPTIMAL}
    assert result.final.factorization["eigensolver"] == "iterative"
    assert not result.certified and result.status is Status.ESTIMATED_OPTIMAL
    gtsam_backend = robust.solve_robust(problem, max_iterations=3, backend="gtsam")
    assert gtsam_backend.certified


def test_robust_result_is_immutable_with_two_reports():
    problem, _ = synthetic.sfm_graph(20, 60, 0.01, 0.1, seed=1)
    result = robust.solve_robust(problem)
    with pytest.raises(AttributeError):
        result.rotations = None
    assert result.summary() == result.brief_report()
    full = result.full_report().splitlines()
    assert full[0] == result.brief_report() and "status" in full[1]
    assert len(full) == len(result.iterations) + 3 and full[-1].startswith("seconds: total")
    assert result.timings["total"] == result.timings.total >= result.timings.final > 0
    # the inner problems' certificates, summed (escapes: 0 where every one certified at p = d)
    assert result.timings.total > result.timings.eig >= result.final.timings.eig > 0
    assert result.timings.escape >= result.final.timings.escape >= 0
    assert result.certified == result.iterations[-1].certified == result.status.certified
