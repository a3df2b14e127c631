"""Conjugate rotation averaging (Hartley et al. 2013, Sec. 6): R_i S = S L_i."""

import warnings

import numpy as np
import pytest
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

from shonan_gtsam import averaging, so
from shonan_gtsam.averaging.conjugate import METHODS


def pairs(n, noise, seed, angles=(0.3, 2.0)):
    """(S, R_i with angles uniform in ``angles``, L_i = S^T R_i S perturbed by ~ noise)."""
    rng = np.random.default_rng(seed)
    S = so.random_rotations(1, 3, rng)[0]
    axes = rng.standard_normal((n, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    R = Rotation.from_rotvec(axes * rng.uniform(*angles, n)[:, None]).as_matrix()
    L = S.T @ R @ S @ Rotation.from_rotvec(noise * rng.standard_normal((n, 3))).as_matrix()
    return S, R, L, rng.uniform(0.5, 2.0, n)


def angle(A, B):
    return Rotation.from_matrix(A.T @ B).magnitude()


def local_minimum(f, S):
    """The lowest f(S exp(x)) Nelder-Mead finds near S."""
    return minimize(
        lambda x: f(S @ Rotation.from_rotvec(x).as_matrix()),
        np.zeros(3),
        method="Nelder-Mead",
        options=dict(
            xatol=1e-10,
            fatol=1e-14,
            maxiter=3000,
            initial_simplex=0.05 * np.vstack([np.zeros(3), np.eye(3)]),
        ),
    ).fun


@pytest.mark.parametrize("method", METHODS)
def test_recovers_S_from_noiseless_pairs(method):
    S, R, L, w = pairs(8, 0.0, seed=1)
    assert angle(averaging.conjugate(R, L, method=method, weights=w), S) < 1e-9


@pytest.mark.parametrize("method", METHODS)
def test_degrades_gracefully_with_noise(method):
    errors = []
    for noise in (1e-3, 1e-2, 1e-1):
        S, R, L, _ = pairs(40, noise, seed=2)
        errors.append(angle(averaging.conjugate(R, L, method=method), S))
    assert errors[0] < errors[1] < errors[2]
    assert all(e < 3 * noise for e, noise in zip(errors, (1e-3, 1e-2, 1e-1)))


def test_linear_quaternion_solution_minimizes_the_squared_quaternion_distance():
    """Sec. 6.1 under conditions 1-3: the linear solution is the minimum of
    sum w d_quat(S^-1 R_i S, L_i)^2, and the weighted axis alignment gives the same S."""
    S, R, L, w = pairs(12, 0.1, seed=3)
    quat = averaging.conjugate(R, L, method="quaternion", weights=w)
    assert averaging.conjugate_conditions(R, L, quat).satisfied

    def f(X):
        return averaging.conjugate_cost(R, L, X, metric="quaternion", order=2, weights=w)

    assert f(quat) <= local_minimum(f, quat) + 1e-13
    assert angle(averaging.conjugate(R, L, method="axis", weights=w), quat) < 1e-9


def test_park_martin_minimizes_the_log_distance():
    """Sec. 6.2: S minimizes sum w ||log R_i - S log L_i||^2, a slightly different S."""
    S, R, L, w = pairs(12, 0.1, seed=4)
    pm = averaging.conjugate(R, L, method="park-martin", weights=w)
    a, b = Rotation.from_matrix(R).as_rotvec(), Rotation.from_matrix(L).as_rotvec()
    g = lambda X: float(w @ np.sum((a - b @ X.T) ** 2, axis=1))  # noqa: E731
    assert g(pm) <= local_minimum(g, pm) + 1e-12
    assert angle(pm, averaging.conjugate(R, L, weights=w)) > 1e-6


def test_geodesic_l1_is_a_minimum_of_the_l1_cost():
    """Alg. 4: a (local) minimum of sum w d_angle(R_i S, S L_i), below the L2 solutions."""
    S, R, L, w = pairs(15, 0.05, seed=5)
    L[0] = L[0] @ Rotation.from_rotvec([0.0, 0.0, 1.0]).as_matrix()  # an outlier
    l1 = averaging.conjugate(R, L, method="geodesic-l1", weights=w)
    f = lambda X: averaging.conjugate_cost(R, L, X, weights=w)  # noqa: E731
    assert f(l1) <= local_minimum(f, l1) + 1e-9
    assert f(l1) < f(averaging.conjugate(R, L, weights=w))
    assert angle(l1, S) < angle(averaging.conjugate(R, L, weights=w), S)  # robust to it


def test_conditions_fail_near_pi_and_the_linear_methods_say_so():
    S, R, L, _ = pairs(10, 0.05, seed=6, angles=(np.pi - 0.02, np.pi - 0.001))
    with pytest.warns(RuntimeWarning, match="conditions 1-3 of Sec. 6 fail"):
        S_hat = averaging.conjugate(R, L, method="quaternion")
    conditions = averaging.conjugate_conditions(R, L, S_hat)
    assert not conditions.satisfied and "fail" in conditions.message
    assert conditions.theta_max + conditions.delta_max / 2 > np.pi
    S, R, L, _ = pairs(10, 0.05, seed=6)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        S_hat = averaging.conjugate(R, L, method="axis")
    conditions = averaging.conjugate_conditions(R, L, S_hat)
    assert conditions.satisfied and conditions.theta_max < 2.0 and conditions.delta_max < 0.5


def test_bad_inputs_raise():
    _, R, L, _ = pairs(4, 0.0, seed=7)
    with pytest.raises(ValueError, match="pair up"):
        averaging.conjugate(R, L[:3])
    with pytest.raises(ValueError, match="method"):
        averaging.conjugate(R, L, method="chordal")
    with pytest.raises(ValueError, match=r"L\[1\] is not a rotation"):
        averaging.conjugate(R, np.concatenate([L[:1], 2 * L[1:]]))
    with pytest.raises(ValueError, match="finite and >= 0"):
        averaging.conjugate(R, L, weights=[1.0, -1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="non-empty"):
        averaging.conjugate(np.zeros((0, 3, 3)), np.zeros((0, 3, 3)))
