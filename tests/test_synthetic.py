import numpy as np
import pytest

import shonan_gtsam as sg
from shonan_gtsam import so, synthetic


def angles_of(R):
    return np.arccos(np.clip((np.trace(R, axis1=1, axis2=2) - 1) / 2, -1, 1))


@pytest.mark.parametrize(
    "make",
    [
        lambda s, seed: synthetic.cycle_graph(30, s, seed=seed),
        lambda s, seed: synthetic.random_graph(40, 100, s, seed=seed),
        lambda s, seed: synthetic.random_graph(40, 100, s, d=2, seed=seed),
        lambda s, seed: synthetic.sfm_graph(40, 200, s, 0.0, seed=seed),
        lambda s, seed: synthetic.slam_graph(50, 2, s, seed=seed),
        lambda s, seed: synthetic.slam_graph(70, 3, s, seed=seed),
    ],
)
def test_noiseless_truth_has_zero_cost_and_seeds_reproduce(make):
    problem, truth = make(0.0, 3)
    assert problem.cost(truth) == pytest.approx(0.0, abs=1e-20)
    assert problem.components()[0] == 1
    again, _ = make(0.1, 5)
    np.testing.assert_array_equal(again.rotations, make(0.1, 5)[0].rotations)


def test_noise_angles_follow_sigma():
    problem, truth = synthetic.random_graph(300, 3000, 0.2, seed=0)
    i, j = problem.edges.T
    errors = np.swapaxes(np.swapaxes(truth[i], 1, 2) @ truth[j], 1, 2) @ problem.rotations
    angles = angles_of(errors)
    # |N(0, sigma^2)| has mean sigma sqrt(2/pi)
    assert angles.mean() == pytest.approx(0.2 * np.sqrt(2 / np.pi), rel=0.05)


def test_cycle_topology_and_circular_trajectory():
    problem, truth = synthetic.cycle_graph(12, 0.0, seed=0)
    assert problem.m == 12 and sorted(np.bincount(problem.edges.ravel())) == [2] * 12
    np.testing.assert_allclose(angles_of(problem.rotations), 2 * np.pi / 12, atol=1e-12)


def test_sfm_outlier_fraction():
    clean, truth = synthetic.sfm_graph(80, 600, 0.0, 0.0, seed=1)
    dirty, _ = synthetic.sfm_graph(80, 600, 0.0, 0.3, seed=1)
    i, j = dirty.edges.T
    expected = np.swapaxes(truth[i], 1, 2) @ truth[j]
    wrong = np.abs(dirty.rotations - expected).max(axis=(1, 2)) > 1e-9
    assert wrong.mean() == pytest.approx(0.3, abs=0.06)


def test_random_initialization_angles_uniform():
    R = synthetic.random_initialization(20000, np.random.default_rng(0))
    assert len(so.rotation_errors(R, 1e-12)) == 0
    # |U(-pi, pi)| is uniform on (0, pi): mean pi / 2
    assert angles_of(R).mean() == pytest.approx(np.pi / 2, rel=0.02)


@pytest.mark.parametrize("d", [2, 3])
def test_slam_graph_is_a_chain_with_local_loop_closures(d):
    problem, _ = synthetic.slam_graph(4000, d, seed=1)
    i, j = problem.edges.T
    assert np.all(i < j) and len(np.unique(problem.edges, axis=0)) == len(i)
    assert np.isin(np.arange(3999), i[j - i == 1]).all()  # odometry chain
    assert 2 * len(i) / 4000 == pytest.approx(4.0, abs=0.3)  # average degree
    w = int(np.ceil(4000 ** (1 / d)))
    assert (j - i).max() <= (w * w if d == 3 else 2 * w)  # closures are local


@pytest.mark.parametrize("d", [2, 3])
def test_slam_pose_graph_measures_the_truth(d):
    """Noiseless: the truth has cost 0 and every measurement is the true relative pose;
    noisy: SE-Sync's weights of the noise, and the certified optimum near the truth."""
    from shonan_gtsam.poses import solve_poses

    problem, R, t = synthetic.slam_pose_graph(300, d, sigma=1e-12, sigma_t=1e-12)
    assert problem.cost(R, t) == pytest.approx(0.0, abs=1e-12 * problem.kappa.sum())
    problem, R, t = synthetic.slam_pose_graph(300, d, sigma=0.05, sigma_t=0.1, seed=2)
    assert problem.tau == pytest.approx(100.0)
    assert problem.kappa == pytest.approx(1 / (0.05**2 if d == 2 else 2 * 0.05**2))
    result = solve_poses(problem)
    assert result.certified
    gauge = R[0] @ result.rotations[0].T  # R_i -> G R_i leaves F unchanged
    assert np.abs(gauge @ result.rotations - R).max() < 0.3
    assert result.cost <= problem.cost(R, t)


def test_generators_reject_bad_sizes():
    with pytest.raises(ValueError, match="at least 3"):
        synthetic.cycle_graph(2, 0.1)
    with pytest.raises(ValueError, match="m must be"):
        synthetic.random_graph(10, 5, 0.1)
    with pytest.raises(ValueError, match="outlier_fraction"):
        synthetic.sfm_graph(10, 20, 0.1, 1.5)
    with pytest.raises(ValueError, match="closures"):
        synthetic.slam_graph(10, 3, closures=3.0)


def test_solve_certifies_synthetic_problems():
    for problem, _ in (
        synthetic.cycle_graph(50, 0.5, seed=2),
        synthetic.sfm_graph(50, 300, 0.1, 0.0, seed=2),
    ):
        assert sg.solve(problem).certified


def test_sfm_graph_outlier_kinds():
    from shonan_gtsam.robust import residual_angles_deg, residuals

    plain, _ = synthetic.sfm_graph(60, 400, 0.01, 0.3, seed=4)
    uniform, truth, bad = synthetic.sfm_graph(60, 400, 0.01, 0.3, seed=4, return_outliers=True)
    np.testing.assert_array_equal(plain.rotations, uniform.rotations)  # same stream as before
    mirrored, truth_m, bad_m = synthetic.sfm_graph(
        60, 400, 0.01, 0.3, seed=4, outliers="structured", return_outliers=True
    )
    np.testing.assert_array_equal(bad, bad_m)
    np.testing.assert_array_equal(truth, truth_m)
    angles = residual_angles_deg(residuals(mirrored, truth))
    assert (angles[bad] > 175).all() and (angles[~bad] < 5).all()  # pi about z, plus noise
    with pytest.raises(ValueError, match="outliers must be"):
        synthetic.sfm_graph(10, 20, 0.1, 0.1, outliers="gaussian")


def dense_view_graph(axes, m):
    """The former O(n^2) sfm_graph edges (the oracle): the dense MST of the viewing angles,
    then the nearest pairs in (angle, i, j) order until there are m distinct edges."""
    from scipy.sparse.csgraph import minimum_spanning_tree

    angle = np.arccos(np.clip(axes @ axes.T, -1, 1))
    i, j = np.triu_indices(len(axes), 1)
    tree = minimum_spanning_tree(angle + 1e-9).tocoo()
    pairs = {tuple(sorted((int(a), int(b)))) for a, b in zip(tree.row, tree.col)}
    for k in np.argsort(angle[i, j], kind="stable"):
        if len(pairs) >= m:
            break
        pairs.add((int(i[k]), int(j[k])))
    return np.array(sorted(pairs))


def unit_axes(n, seed):
    axes = np.random.default_rng(seed).standard_normal((n, 3))
    return axes / np.linalg.norm(axes, axis=1, keepdims=True)


@pytest.mark.parametrize(
    "n, m",
    [
        (2, 1),
        (3, 2),
        (4, 8),
        (5, 10),
        (6, 18),
        (20, 60),
        (40, 10),
        (50, 400),
        (80, 600),
        (30, 10_000),
        (300, 1500),
        (1500, 15000),
    ],
)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_view_graph_equals_the_dense_construction(n, m, seed):
    axes = unit_axes(n, seed)
    np.testing.assert_array_equal(synthetic.view_graph(axes, m), dense_view_graph(axes, m))


def test_sfm_graph_of_1e5_cameras_builds_in_seconds():
    import time

    start = time.perf_counter()
    problem, truth = synthetic.sfm_graph(100_000, 500_000, 0.05, 0.0, seed=0)
    assert time.perf_counter() - start < 60  # ~6 s here; the n x n version needed 80 GB
    assert problem.m == 500_000 and problem.components()[0] == 1
    assert truth.shape == (100_000, 3, 3)


def test_view_graph_rejects_a_single_camera():
    with pytest.raises(ValueError, match="at least 2 cameras"):
        synthetic.view_graph(unit_axes(1, 0), 3)
