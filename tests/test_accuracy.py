"""Accuracy against ground truth (shonan_gtsam.accuracy)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from shonan_gtsam import accuracy as acc
from shonan_gtsam.synthetic import random_initialization


def test_errors_after_alignment_are_the_planted_angles():
    rng = np.random.default_rng(0)
    truth = random_initialization(9, rng)
    G = Rotation.from_rotvec([0.3, -1.0, 2.0]).as_matrix()
    planted = np.array([0, 0, 0, 0, 0, 0, 0.5, 3.0, 90.0])  # degrees
    E = Rotation.from_rotvec(np.radians(planted)[:, None] * [[0, 0, 1]]).as_matrix()
    estimate = G @ truth @ E  # gauge G, errors E
    result = acc.accuracy(estimate, truth)
    np.testing.assert_allclose(result.errors_deg, planted, atol=1e-6)
    np.testing.assert_allclose(result.alignment, G.T, atol=1e-8)  # the L1 mean ignores 90 deg
    assert result.median_deg == pytest.approx(0, abs=1e-6)
    assert result.max_deg == pytest.approx(90) and result.mean_deg == pytest.approx(93.5 / 9)
    assert result.within == pytest.approx({1.0: 7 / 9, 2.0: 7 / 9, 5.0: 8 / 9})
    assert result.missing == 0 and "median" in result.summary()


def test_missing_estimates_and_bad_input():
    truth = random_initialization(4, np.random.default_rng(1))
    estimate = truth.copy()
    estimate[2] = np.nan
    result = acc.accuracy(estimate, truth)
    assert result.missing == 1 and np.isnan(result.errors_deg[2]) and result.max_deg < 1e-6
    with pytest.raises(ValueError, match="both be"):
        acc.accuracy(estimate[:3], truth)
    with pytest.raises(ValueError, match="no camera"):
        acc.accuracy(np.full_like(truth, np.nan), truth)


def test_angles_deg():
    A = Rotation.from_rotvec([[0, 0, 0], [0, np.pi / 2, 0], [np.pi, 0, 0]]).as_matrix()
    np.testing.assert_allclose(acc.angles_deg(A), [0, 90, 180], atol=1e-6)
