import numpy as np
import pytest

import shonan_gtsam as sg
from shonan_gtsam import so, synthetic


def angles_of(R):
    return np.arccos(np.clip((np.trace(R, axis1=1, axis2=2) - 1) / 2, -1, 1))


@pytest.mark.parametrize("make", [
    lambda s, seed: synthetic.cycle_graph(30, s, seed=seed),
    lambda s, seed: synthetic.random_graph(40, 100, s, seed=seed),
    lambda s, seed: synthetic.random_graph(40, 100, s, d=2, seed=seed),
    lambda s, seed: synthetic.sfm_graph(40, 200, s, 0.0, seed=seed),
])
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


def test_generators_reject_bad_sizes():
    with pytest.raises(ValueError, match="at least 3"):
        synthetic.cycle_graph(2, 0.1)
    with pytest.raises(ValueError, match="m must be"):
        synthetic.random_graph(10, 5, 0.1)
    with pytest.raises(ValueError, match="outlier_fraction"):
        synthetic.sfm_graph(10, 20, 0.1, 1.5)


def test_solve_certifies_synthetic_problems():
    for problem, _ in (synthetic.cycle_graph(50, 0.5, seed=2),
                       synthetic.sfm_graph(50, 300, 0.1, 0.0, seed=2)):
        assert sg.solve(problem).certified


def test_sfm_graph_outlier_kinds():
    from shonan_gtsam.robust import residual_angles_deg, residuals

    plain, _ = synthetic.sfm_graph(60, 400, 0.01, 0.3, seed=4)
    uniform, truth, bad = synthetic.sfm_graph(60, 400, 0.01, 0.3, seed=4, return_outliers=True)
    np.testing.assert_array_equal(plain.rotations, uniform.rotations)   # same stream as before
    mirrored, truth_m, bad_m = synthetic.sfm_graph(60, 400, 0.01, 0.3, seed=4,
                                                   outliers="structured", return_outliers=True)
    np.testing.assert_array_equal(bad, bad_m)
    np.testing.assert_array_equal(truth, truth_m)
    angles = residual_angles_deg(residuals(mirrored, truth))
    assert (angles[bad] > 175).all() and (angles[~bad] < 5).all()   # pi about z, plus noise
    with pytest.raises(ValueError, match="outliers must be"):
        synthetic.sfm_graph(10, 20, 0.1, 0.1, outliers="gaussian")
