import gtsam
import numpy as np
import pytest

import shonan_gtsam as sg
from shonan_gtsam import so
from shonan_gtsam.factors import KarcherMeanPrior, ShonanFactor


def values_of(Qs, keys=(0, 1)):
    values = gtsam.Values()
    for key, Q in zip(keys, Qs):
        values.insert(key, gtsam.SOn.FromMatrix(Q))
    return values


def numerical_jacobians(factor, Qs, keys, eps=1e-6):
    """Central differences of the unwhitened error through gtsam.SOn.retract."""

    def error(values):
        return factor.unwhitenedError(values)

    out = []
    for index, _key in enumerate(keys):
        p = Qs[index].shape[0]
        J = np.zeros((len(error(values_of(Qs, keys))), so.dim(p)))
        for k in range(so.dim(p)):
            step = np.zeros(so.dim(p))
            step[k] = eps
            plus, minus = list(Qs), list(Qs)
            plus[index] = gtsam.SOn.FromMatrix(Qs[index]).retract(step).matrix()
            minus[index] = gtsam.SOn.FromMatrix(Qs[index]).retract(-step).matrix()
            J[:, k] = (error(values_of(plus, keys)) - error(values_of(minus, keys))) / (2 * eps)
        out.append(J)
    return out


@pytest.mark.parametrize("d, p", [(d, p) for d in (2, 3) for p in range(d, 7)])
def test_shonan_factor_jacobians_match_finite_differences(d, p):
    rng = np.random.default_rng(10 * d + p)
    Qs = list(so.random_rotations(2, p, rng))
    R = so.random_rotations(1, d, rng)[0]
    factor = ShonanFactor(0, 1, R, p, kappa=3.0)
    linear = factor.linearize(values_of(Qs))
    A, _ = linear.jacobian()
    whitening = np.sqrt(3.0)
    numeric = numerical_jacobians(factor, Qs, (0, 1))
    D = so.dim(p)
    np.testing.assert_allclose(A[:, :D] / whitening, numeric[0], atol=1e-8)
    np.testing.assert_allclose(A[:, D:] / whitening, numeric[1], atol=1e-8)
    expected = (Qs[1][:, :d] - Qs[0][:, :d] @ R).ravel(order="F")
    np.testing.assert_allclose(factor.unwhitenedError(values_of(Qs)), expected, atol=1e-14)


@pytest.mark.parametrize("p", range(3, 7))
def test_shonan_factor_equals_gtsam_shonan_factor3(p):
    rng = np.random.default_rng(p)
    Qs = list(so.random_rotations(2, p, rng))
    R = so.random_rotations(1, 3, rng)[0]
    values = values_of(Qs)
    ours = ShonanFactor(0, 1, R, p, kappa=2.5)
    ref = gtsam.ShonanFactor3(
        0, 1, gtsam.Rot3(R), p, gtsam.noiseModel.Isotropic.Precision(3 * p, 2.5)
    )
    assert abs(ours.error(values) - ref.error(values)) <= 1e-10
    A, b = ours.linearize(values).jacobian()
    A_ref, b_ref = ref.linearize(values).jacobian()
    np.testing.assert_allclose(A, A_ref, atol=1e-10)
    np.testing.assert_allclose(b, b_ref, atol=1e-10)


def test_shonan_factor_rejects_d_above_p():
    with pytest.raises(ValueError, match="d <= p"):
        ShonanFactor(0, 1, np.eye(3), 2)


@pytest.mark.parametrize("p", [3, 5])
def test_karcher_prior_jacobians_match_finite_differences(p):
    rng = np.random.default_rng(p)
    anchors = so.random_rotations(3, p, rng)
    Qs = [
        gtsam.SOn.FromMatrix(A).retract(0.3 * rng.standard_normal(so.dim(p))).matrix()
        for A in anchors
    ]
    factor = KarcherMeanPrior([0, 1, 2], anchors, beta=1.0)
    A, _ = factor.linearize(values_of(Qs, (0, 1, 2))).jacobian()
    numeric = numerical_jacobians(factor, Qs, (0, 1, 2))
    np.testing.assert_allclose(A, np.hstack(numeric), atol=1e-7)
    # At the anchors the error vanishes and every block is the identity (GTSAM's form).
    A0, b0 = factor.linearize(values_of(list(anchors), (0, 1, 2))).jacobian()
    np.testing.assert_allclose(b0, 0, atol=1e-12)
    np.testing.assert_allclose(A0, np.hstack([np.eye(so.dim(p))] * 3), atol=1e-12)


def test_build_graph_accepts_user_factors_and_gtsam_lm():
    """A user's graph (our factors plus a prior) optimizes with gtsam's own LM."""
    f = gtsam.findExampleDataFile("pose3example-grid")
    problem = sg.Problem.from_g2o(f)
    graph = sg.build_graph(problem, 4)
    key0 = int(problem.keys[0])
    graph.add(gtsam.PriorFactorSOn(key0, gtsam.SOn(4), gtsam.noiseModel.Isotropic.Sigma(6, 1e-3)))
    rng = np.random.default_rng(0)
    initial = gtsam.Values()
    for key, Q in zip(problem.keys, so.random_rotations(problem.n, 4, rng)):
        initial.insert(int(key), gtsam.SOn.FromMatrix(Q))
    result = gtsam.LevenbergMarquardtOptimizer(graph, initial).optimize()
    assert graph.error(result) < 1e-3 * graph.error(initial)
    np.testing.assert_allclose(result.atSOn(key0).matrix(), np.eye(4), atol=1e-2)


def test_shared_point_gives_the_same_linearization():
    f = gtsam.findExampleDataFile("pose3example-grid")
    problem = sg.Problem.from_g2o(f)
    rng = np.random.default_rng(3)
    Q = so.random_rotations(problem.n, 5, rng)
    values = gtsam.Values()
    for key, M in zip(problem.keys, Q):
        values.insert(int(key), gtsam.SOn.FromMatrix(M))
    point = sg.factors.SharedPoint()
    shared, plain = sg.build_graph(problem, 5, point), sg.build_graph(problem, 5)
    point.publish(values, Q)
    A, b = shared.linearize(values).jacobian()
    A_ref, b_ref = plain.linearize(values).jacobian()
    np.testing.assert_array_equal(A, A_ref)
    np.testing.assert_array_equal(b, b_ref)
    # Another Values object (equal or not) is looked up, never read from the stale point.
    other = gtsam.Values()
    for key, M in zip(problem.keys, so.random_rotations(problem.n, 5, rng)):
        other.insert(int(key), gtsam.SOn.FromMatrix(M))
    np.testing.assert_array_equal(
        shared.linearize(other).jacobian()[0], plain.linearize(other).jacobian()[0]
    )
    with pytest.raises(ValueError, match="together"):
        ShonanFactor(0, 1, np.eye(3), 3, point=point)
