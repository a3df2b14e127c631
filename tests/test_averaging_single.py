"""Single rotation averaging (Hartley et al. 2013, Sec. 5): the paper's statements, checked
numerically against scipy (Rotation, optimize) and brute-force multi-start minimization."""

import numpy as np
import pytest
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

from shonan_gtsam import averaging, so

COMBINATIONS = [
    (metric, order, algorithm)
    for (metric, order), algorithms in averaging.ALGORITHMS.items()
    for algorithm in algorithms
]


def ball(n, radius, seed):
    """(center, n rotations at angles < radius from it about random axes)."""
    rng = np.random.default_rng(seed)
    center = so.random_rotations(1, 3, rng)[0]
    axes = rng.standard_normal((n, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = radius * rng.uniform(0.2, 1.0, n)
    R = center @ Rotation.from_rotvec(axes * angles[:, None]).as_matrix()
    return center, R, rng.uniform(0.5, 2.0, n)


def cost(R, w, S, metric, order):
    return float(w @ averaging.distances(R, S, metric=metric) ** order)


def quaternion_cost(q, w, s, metric, order):
    """sum w d(R_i, S)^order from quaternions (x, y, z, w) q_i and s (Table 2), fast enough
    for the brute-force searches."""
    v = s[3] * q[:, :3] - q[:, 3:] * s[:3] - np.cross(s[:3], q[:, :3])  # vector part of s* q_i
    theta = 2 * np.arctan2(np.linalg.norm(v, axis=1), np.abs(q @ s))
    d = {
        "geodesic": theta,
        "chordal": 2 * np.sqrt(2) * np.sin(theta / 2),
        "quaternion": 2 * np.sin(theta / 4),
    }[metric]
    return float(w @ d**order)


def brute_force(R, w, metric, order, starts=6, seed=0):
    """The lowest cost found by Nelder-Mead on S exp(x) from the samples and random rotations."""
    rng = np.random.default_rng(seed)
    q = Rotation.from_matrix(R).as_quat()
    best = (np.inf, None)

    def cost(x, S0):
        """The cost at S0 exp(x)."""
        return quaternion_cost(q, w, (S0 * Rotation.from_rotvec(x)).as_quat(), metric, order)

    for S0 in Rotation.concatenate([Rotation.from_matrix(R), Rotation.random(starts, rng)]):
        out = minimize(
            cost,
            np.zeros(3),
            args=(S0,),
            method="Nelder-Mead",
            options=dict(
                xatol=1e-10,
                fatol=1e-13,
                maxiter=4000,
                initial_simplex=0.3 * np.vstack([np.zeros(3), np.eye(3)]),
            ),
        )
        if out.fun < best[0]:
            best = (out.fun, (S0 * Rotation.from_rotvec(out.x)).as_matrix())
    return best


def angle(A, B):
    return Rotation.from_matrix(A.T @ B).magnitude()


@pytest.mark.parametrize("metric, order, algorithm", COMBINATIONS)
def test_global_minimum_lies_in_the_ball_of_the_data(metric, order, algorithm):
    """Thm 5: with all R_i in a convex ball B(c, r) (r < pi/4 here, inside every method's
    guarantee), the global minimum lies in B; our mean is that minimum."""
    radius = 0.7
    center, R, w = ball(9, radius, seed=3)
    result = averaging.mean(R, metric=metric, order=order, weights=w, algorithm=algorithm)
    best, S = brute_force(R, w, metric, order)
    assert angle(S, center) < radius
    assert result.converged
    assert angle(result.rotation, center) < radius
    assert result.cost == pytest.approx(cost(R, w, result.rotation, metric, order), rel=1e-12)
    assert result.cost <= best + 1e-10
    assert angle(result.rotation, S) < 1e-4


def test_quaternion_closed_form_is_the_chordal_mean():
    """Sec. 5.5: the top eigenvector of sum w r r^T minimizes the chordal cost and equals the
    SVD closed form (nearest rotation to sum w R_i), even for widely spread rotations."""
    rng = np.random.default_rng(1)
    R, w = so.random_rotations(15, 3, rng), rng.uniform(0.1, 3.0, 15)
    svd = averaging.mean(R, metric="chordal", weights=w)
    eig = averaging.mean(R, metric="chordal", weights=w, algorithm="eigenvector")
    assert angle(svd.rotation, eig.rotation) < 1e-9
    assert np.allclose(svd.rotation, so.project_to_rotations(np.einsum("i,iab->ab", w, R)))
    assert svd.cost <= brute_force(R, w, "chordal", 2)[0] + 1e-10
    assert (svd.iterations, svd.converged) == (0, True)


def test_quaternion_l2_mean_is_the_normalized_signed_sum():
    """Thm 9: inside B(S, pi/2) the quaternion L2 mean is sum r_i / |sum r_i| with the r_i
    signed towards S, and it is not the chordal mean."""
    _, R, w = ball(12, 1.4, seed=5)
    q = Rotation.from_matrix(R).as_quat()
    q *= np.sign(q @ q[0])[:, None]
    expected = Rotation.from_quat(w @ q).as_matrix()
    result = averaging.mean(R, metric="quaternion", weights=w)
    assert angle(result.rotation, expected) < 1e-12
    assert angle(result.rotation, averaging.mean(R, metric="chordal", weights=w).rotation) > 1e-4


def test_signed_sum_resigns_outside_the_ball():
    """Far-apart rotations: the signs are re-chosen towards the estimate until they settle,
    giving a local minimum of the quaternion cost (no step of Nelder-Mead improves it)."""
    rng = np.random.default_rng(2)
    R = so.random_rotations(20, 3, rng)
    result = averaging.mean(R, metric="quaternion", init=R[7])
    assert result.converged and result.iterations >= 1

    def f(x):
        return cost(
            R, np.ones(20), result.rotation @ Rotation.from_rotvec(x).as_matrix(), "quaternion", 2
        )

    assert minimize(f, np.zeros(3), method="Nelder-Mead").fun >= result.cost - 1e-12


def test_karcher_mean_satisfies_eq_15():
    """Alg. 1 stops where the weighted mean of log(R^T R_i) vanishes (eq. 15)."""
    _, R, w = ball(200, 1.5, seed=7)
    result = averaging.mean(R, metric="geodesic", order=2, weights=w, tol=1e-13)
    logs = Rotation.from_matrix(result.rotation.T @ R).as_rotvec()
    assert result.converged and np.linalg.norm(w @ logs) / w.sum() < 1e-12


@pytest.mark.parametrize("algorithm", ["weiszfeld", "gradient"])
def test_geodesic_median_satisfies_lemma_3(algorithm):
    """Lemma 3: at the geodesic median S the origin is the geometric median of the points
    log_S(R_i) in R^3 (computed here by scipy on sum w ||v_i - y||)."""
    _, R, w = ball(25, 0.7, seed=11)
    S = averaging.mean(R, metric="geodesic", order=1, weights=w, algorithm=algorithm).rotation
    v = Rotation.from_matrix(S.T @ R).as_rotvec()
    median = minimize(
        lambda y: w @ np.linalg.norm(v - y, axis=1),
        v.mean(axis=0),
        method="Nelder-Mead",
        options=dict(xatol=1e-12, fatol=1e-14),
    ).x
    assert np.linalg.norm(median) < 1e-8


def test_median_at_a_sample_eq_18():
    """A dominant weight makes a sample the median: eq. 18 (|r| <= its weight) recognizes it
    at the start of Alg. 2, and Weiszfeld's iteration converges to it (linearly: 1/theta_4
    grows as it approaches, so it reaches the sample only in the limit)."""
    _, R, w = ball(10, 0.5, seed=13)
    w[4] = w.sum()  # |r| <= sum of the other weights < w_4
    gradient = averaging.mean(
        R, metric="geodesic", order=1, weights=w, algorithm="gradient", init="best-sample"
    )
    assert gradient.iterations == 0 and np.allclose(gradient.rotation, R[4], atol=1e-12)
    weiszfeld = averaging.mean(R, metric="geodesic", order=1, weights=w)
    assert weiszfeld.converged and angle(weiszfeld.rotation, R[4]) < 1e-8


def test_gradient_leaves_a_sample_that_is_not_the_median():
    """Started at a sample that is not the median, Alg. 2 steps along eq. 18's direction and
    reaches the Weiszfeld median."""
    _, R, w = ball(10, 0.5, seed=17)
    from_sample = averaging.mean(
        R, metric="geodesic", order=1, weights=w, algorithm="gradient", init=R[0]
    )
    weiszfeld = averaging.mean(R, metric="geodesic", order=1, weights=w)
    assert from_sample.iterations > 0
    assert angle(from_sample.rotation, weiszfeld.rotation) < 1e-6
    assert from_sample.cost == pytest.approx(weiszfeld.cost, rel=1e-12)


@pytest.mark.parametrize("metric, order, algorithm", COMBINATIONS)
def test_integer_weights_repeat_samples(metric, order, algorithm):
    _, R, _ = ball(6, 1.0, seed=19)
    counts = np.array([1, 3, 2, 1, 4, 2])
    weighted = averaging.mean(
        R, metric=metric, order=order, weights=counts.astype(float), algorithm=algorithm
    )
    repeated = averaging.mean(
        np.repeat(R, counts, axis=0),
        metric=metric,
        order=order,
        algorithm=algorithm,
        init=None if algorithm in ("svd", "eigenvector") else weighted.rotation,
    )
    assert angle(weighted.rotation, repeated.rotation) < 1e-8
    assert weighted.cost == pytest.approx(repeated.cost, rel=1e-9)


def test_distances_follow_table_2():
    rng = np.random.default_rng(23)
    R, S = so.random_rotations(50, 3, rng), so.random_rotations(1, 3, rng)[0]
    theta = averaging.distances(R, S)
    chordal = np.linalg.norm(R - S, axis=(1, 2))
    assert np.allclose(averaging.distances(R, S, metric="chordal"), chordal)
    assert np.allclose(chordal, 2 * np.sqrt(2) * np.sin(theta / 2))
    q, s = Rotation.from_matrix(R).as_quat(), Rotation.from_matrix(S).as_quat()
    quat = np.minimum(np.linalg.norm(q - s, axis=1), np.linalg.norm(q + s, axis=1))
    assert np.allclose(averaging.distances(R, S, metric="quaternion"), quat)


@pytest.mark.parametrize(
    "bad, kwargs, match",
    [
        (np.zeros((0, 3, 3)), {}, "non-empty"),
        (np.ones((4, 3, 3)), {}, "not a rotation"),
        (np.full((2, 3, 3), np.nan), {}, "not a rotation"),
        (np.eye(3), {}, r"\(n, 3, 3\)"),
        (np.tile(np.eye(2), (3, 1, 1)), {}, r"\(n, 3, 3\)"),
        (np.tile(np.eye(3), (3, 1, 1)), {"weights": [1.0, -1.0, 1.0]}, "finite and >= 0"),
        (np.tile(np.eye(3), (3, 1, 1)), {"weights": [1.0, np.nan, 1.0]}, "finite and >= 0"),
        (np.tile(np.eye(3), (3, 1, 1)), {"weights": [1.0, 1.0]}, "shape"),
        (np.tile(np.eye(3), (3, 1, 1)), {"weights": [0.0, 0.0, 0.0]}, "all be zero"),
        (np.tile(np.eye(3), (3, 1, 1)), {"metric": "log"}, "metric"),
        (np.tile(np.eye(3), (3, 1, 1)), {"order": 3}, "order"),
        (np.tile(np.eye(3), (3, 1, 1)), {"algorithm": "weiszfeld"}, "computed by"),
        (np.tile(np.eye(3), (3, 1, 1)), {"metric": "chordal", "init": np.eye(3)}, "no init"),
        (np.tile(np.eye(3), (3, 1, 1)), {"init": "median"}, "init must be"),
        (np.tile(np.eye(3), (3, 1, 1)), {"init": 2 * np.eye(3)}, "init"),
    ],
)
def test_bad_inputs_raise(bad, kwargs, match):
    with pytest.raises(ValueError, match=match):
        averaging.mean(bad, **kwargs)
