"""Our Levenberg-Marquardt (shonan_gtsam.lm) against GTSAM's, and the exact Hessian term."""

import math
import time

import gtsam
import numpy as np
import pytest

import shonan_gtsam as sg
from conftest import bundled, random_problem
from shonan_gtsam import native, so
from shonan_gtsam.factors import second_order_blocks
from shonan_gtsam.graph import son_from_values, son_to_values
from shonan_gtsam.initialization import spectral_init
from shonan_gtsam.lm import LMSettings, deadline, levenberg_marquardt


def gtsam_lm(graph, initial):
    """GTSAM's own LM, run to a tight critical point (default stopping rules are 1e-5)."""
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(1e-12)
    params.setAbsoluteErrorTol(0.0)
    params.setMaxIterations(200)
    return gtsam.LevenbergMarquardtOptimizer(graph, initial, params).optimize()


def small_problem(source: str) -> sg.Problem:
    if source == "grid":
        return sg.Problem.from_g2o(bundled("pose3example-grid"))
    problem, _ = random_problem(n=15, extra=15, d=3, noise=0.1, seed=1)
    return problem


@pytest.mark.parametrize("linear_solver", ["cholesky", "pcg"])
@pytest.mark.parametrize("p", [3, 4])
@pytest.mark.parametrize("source", ["random", "grid"])
def test_lm_reaches_gtsam_lm_error(source, p, linear_solver):
    problem = small_problem(source)
    graph = sg.build_graph(problem, p)
    initial = son_to_values(
        problem.keys, so.random_rotations(problem.n, p, np.random.default_rng(p))
    )
    reference = graph.error(gtsam_lm(graph, initial))
    values, iterations, error = levenberg_marquardt(
        graph, initial, LMSettings(linear_solver=linear_solver, max_iterations=200)
    )
    assert 1 < iterations < 200
    assert error == pytest.approx(graph.error(values), rel=1e-12)  # reported = actual
    assert error == pytest.approx(reference, rel=1e-8)
    assert error < 1e-2 * graph.error(initial)


@pytest.mark.parametrize("linear_solver", ["cholesky", "pcg"])
@pytest.mark.parametrize("p", [3, 4])
def test_lm_with_a_prior_factor_matches_gtsam_lm(p, linear_solver):
    """Other factor types in the graph: a PriorFactorSOn pins the gauge to a random target,
    so the minimizer is unique and the rotations themselves can be compared."""
    problem = small_problem("grid")
    graph = sg.build_graph(problem, p)
    key = int(problem.keys[3])
    target = so.random_rotations(1, p, np.random.default_rng(9))[0]
    graph.add(
        gtsam.PriorFactorSOn(
            key, gtsam.SOn.FromMatrix(target), gtsam.noiseModel.Isotropic.Sigma(so.dim(p), 0.1)
        )
    )
    initial = son_to_values(
        problem.keys, so.random_rotations(problem.n, p, np.random.default_rng(p))
    )
    reference = gtsam_lm(graph, initial)
    values, _, error = levenberg_marquardt(
        graph, initial, LMSettings(linear_solver=linear_solver, max_iterations=200)
    )
    assert error == pytest.approx(graph.error(reference), rel=1e-8)
    # The prior's pull is felt: the key sits near the target (the Shonan part alone is
    # gauge invariant, so without the prior it could be anywhere).
    np.testing.assert_allclose(values.atSOn(key).matrix(), target, atol=1e-4)
    np.testing.assert_allclose(
        son_from_values(values, problem.keys), son_from_values(reference, problem.keys), atol=1e-4
    )


def central_hessian(f, D, eps=1e-4):
    """H[a, b] = d^2 f / dx_a dx_b at 0 by the four-point central difference."""
    H = np.zeros((D, D))
    for a in range(D):
        for b in range(D):

            def at(sa, sb, a=a, b=b):
                x = np.zeros(D)
                x[a] += sa * eps
                x[b] += sb * eps
                return f(x)

            H[a, b] = (at(1, 1) - at(1, -1) - at(-1, 1) + at(-1, -1)) / (4 * eps * eps)
    return H


@pytest.mark.parametrize("d, p", [(2, 3), (3, 3), (3, 5)])
def test_second_order_blocks_complete_the_exact_hessian(d, p):
    """J^T J + BlockDiag(B) is the Hessian of graph.error in SOn.retract coordinates.

    The keys are a shuffled, non-contiguous set, so the problem's index order differs from
    the sorted-key column order of the linearization.
    """
    base, _ = random_problem(n=8, extra=8, d=d, noise=0.3, seed=d + p)
    rng = np.random.default_rng(p)
    keys = rng.permutation(np.arange(100, 100 + 7 * base.n, 7))
    problem = sg.Problem.from_arrays(keys[base.edges], base.rotations, base.weights, keys=keys)
    assert list(problem.keys) != sorted(problem.keys)
    Q = so.random_rotations(problem.n, p, rng)  # not a critical point: B is far from 0
    graph = sg.build_graph(problem, p)
    values = son_to_values(problem.keys, Q)
    gauss_newton, _ = graph.linearize(values).hessian()
    A, _ = graph.linearize(values).jacobian()
    np.testing.assert_allclose(gauss_newton, A.T @ A, atol=1e-10)
    D = so.dim(p)
    B = second_order_blocks(problem, Q)
    assert B.shape == (problem.n, D, D)
    np.testing.assert_allclose(B, np.swapaxes(B, 1, 2), atol=1e-14)
    position = np.empty(problem.n, int)
    position[np.argsort(problem.keys)] = np.arange(problem.n)  # index -> sorted-key slot
    exact = gauss_newton.copy()
    for i in range(problem.n):
        block = slice(D * position[i], D * position[i] + D)
        exact[block, block] += B[i]

    def error_after(steps):
        """graph.error with node index -> tangent step applied through SOn.retract."""
        moved = gtsam.Values()
        for index, (key, M) in enumerate(zip(problem.keys, Q)):
            point = gtsam.SOn.FromMatrix(M)
            moved.insert(int(key), point.retract(steps[index]) if index in steps else point)
        return graph.error(moved)

    i, j = (int(k) for k in problem.edges[0])
    for a_node, b_node in [(i, i), (j, j), (i, j)]:

        def f(x, a_node=a_node, b_node=b_node):
            if a_node == b_node:
                return error_after({a_node: x[:D] + x[D:]})
            return error_after({a_node: x[:D], b_node: x[D:]})

        numeric = central_hessian(f, 2 * D)[:D, D:]  # d^2 / dx_a dx_b, x_a at a, x_b at b
        rows = slice(D * position[a_node], D * position[a_node] + D)
        cols = slice(D * position[b_node], D * position[b_node] + D)
        np.testing.assert_allclose(numeric, exact[rows, cols], atol=1e-5)
        if a_node == b_node:  # Gauss-Newton alone misses the curvature term by O(1)
            assert np.abs(numeric - gauss_newton[rows, cols]).max() > 0.1
        else:  # and between nodes there is none
            np.testing.assert_allclose(numeric, gauss_newton[rows, cols], atol=1e-5)


@pytest.mark.parametrize("linear_solver", ["cholesky", "pcg"])
@pytest.mark.parametrize("relative_tol", [1e-10, 1e-13])
def test_curvature_converges_in_no_more_iterations(relative_tol, linear_solver):
    problem, _ = random_problem(n=40, extra=60, d=3, noise=0.3, seed=0)
    p = 3
    graph = sg.build_graph(problem, p)
    initial = son_to_values(problem.keys, so.embed(spectral_init(problem), p))
    order = np.argsort(problem.keys)
    calls = []

    def curvature(values):
        calls.append(1)
        return second_order_blocks(problem, son_from_values(values, problem.keys))[order]

    settings = LMSettings(
        linear_solver=linear_solver, relative_tol=relative_tol, max_iterations=200
    )
    _, plain_iterations, plain_error = levenberg_marquardt(graph, initial, settings)
    values, newton_iterations, newton_error = levenberg_marquardt(
        graph, initial, settings, curvature=curvature
    )
    assert len(calls) >= 1  # the Newton model was actually used
    assert newton_iterations <= plain_iterations < 200
    assert newton_error == pytest.approx(plain_error, rel=1e-10)
    assert newton_error == pytest.approx(graph.error(values), rel=1e-12)
    # Both sit at the certified optimum of this problem (GTSAM's error is half our cost).
    assert 2 * newton_error == pytest.approx(sg.solve(problem, rtol=1e-10).cost, rel=1e-8)


# --- the deadline (issue 27.6) ---------------------------------------------------------------


def _minimizer(backend):
    """(Q0, minimize(settings, on_iteration) -> (Q, iterations)): LM at p = 4 from a random
    start through ``backend`` (both run lm.damped_minimize)."""
    problem = small_problem("random")
    Q0 = so.random_rotations(problem.n, 4, np.random.default_rng(4))
    graph = sg.build_graph(problem, 4)

    def minimize(settings, on_iteration=None):
        if backend == "native":
            return native.optimize(problem, Q0, settings, on_iteration=on_iteration)
        values, iterations, _ = levenberg_marquardt(
            graph, son_to_values(problem.keys, Q0), settings, on_iteration=on_iteration
        )
        return son_from_values(values, problem.keys), iterations

    return Q0, minimize


@pytest.mark.parametrize("backend", ["native", "gtsam"])
def test_lm_past_its_deadline_returns_the_start(backend):
    Q0, minimize = _minimizer(backend)
    Q, iterations = minimize(LMSettings(deadline=time.perf_counter()))
    assert iterations == 0
    np.testing.assert_array_equal(Q, Q0)
    assert minimize(LMSettings())[1] > 1  # without it the same run iterates


@pytest.mark.parametrize("backend", ["native", "gtsam"])
def test_lm_stops_at_the_first_check_past_its_deadline(backend):
    """A deadline that passes during the first step: that step is kept, no other taken."""
    _, minimize = _minimizer(backend)
    settings = LMSettings()

    def expire(record):
        settings.deadline = -math.inf

    assert minimize(settings, expire)[1] == 1


def test_deadline_validates_the_time_limit():
    assert deadline(2.0, start=10.0) == 12.0
    assert deadline(math.inf) == math.inf
    assert deadline(None) == math.inf
    for bad in (-1.0, math.nan):
        with pytest.raises(ValueError, match=r"time_limit must be None or >= 0 seconds.*got"):
            deadline(bad)
