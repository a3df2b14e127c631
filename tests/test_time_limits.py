"""Issue 27.6: a time limit limits. BD (sweeps and initialization), RAveSS (iterations) and the
staircase (inside LM) stop near it with Status.TIME_LIMIT, the best point so far and its
proven bound; time_limit=0 returns the start, rounded and certified."""

import math
import time

import numpy as np
import pytest

import shonan_gtsam as sg
from shonan_gtsam import Status, _core, so, synthetic
from shonan_gtsam.baselines import primal_dual
from shonan_gtsam.baselines.bcd import block_adjacency, rank_d_factor
from shonan_gtsam.rounding import round_solution

#: Seconds a run may overrun its limit: one rounding and certificate of the problem below
#: (~0.1 s unloaded on 2 cores), with room for a loaded machine. Before the fix BD's dense
#: eigendecomposition of its 3000 x 3000 Z alone took 3-15 s here.
OVERRUN = 1.0


@pytest.fixture(scope="module")
def problem():
    return synthetic.random_graph(1000, 3000, 0.3, seed=0)[0]


@pytest.fixture(scope="module")
def optimum(problem):
    reference = sg.solve(problem, method="SL")
    assert reference.certified
    return reference.cost


def assert_stopped_with_a_valid_bound(result, optimum):
    assert result.status is Status.TIME_LIMIT and not result.certified
    assert -math.inf < result.lower_bound <= optimum * (1 + 1e-12) <= result.cost * (1 + 1e-12)


@pytest.mark.parametrize("method, init", [("BD", None), ("RAveSS", None), ("SL", "random")])
@pytest.mark.parametrize("time_limit", [0.0, 0.3])
def test_a_run_ends_within_its_time_limit(problem, optimum, method, init, time_limit):
    began = time.perf_counter()
    result = sg.solve(problem, method=method, init=init, time_limit=time_limit)
    assert time.perf_counter() - began <= time_limit + OVERRUN
    assert result.lower_bound <= optimum * (1 + 1e-12) <= result.cost * (1 + 1e-12)
    if time_limit == 0 or method == "BD":  # RAveSS and SL may finish within 0.3 s
        assert_stopped_with_a_valid_bound(result, optimum)


def test_bd_without_time_for_a_sweep_returns_its_start(problem, optimum):
    start = so.random_rotations(problem.n, 3, np.random.default_rng(0))
    result = sg.solve(problem, method="BD", init=start, time_limit=0.0)
    assert_stopped_with_a_valid_bound(result, optimum)
    assert result.levels[0].iterations == 0
    assert result.cost == pytest.approx(problem.cost(start), rel=1e-12)


def test_ravess_starts_no_iteration_it_cannot_finish(monkeypatch):
    """Iterations of 0.3 s under a 0.5 s limit: after the first, the second and the
    certificate would end past the limit, so RAveSS stops there (before: at 0.6 s)."""
    problem, _ = synthetic.random_graph(30, 90, 0.3, seed=1)
    step = primal_dual.primal_step

    def slow_step(*args, **kwargs):
        time.sleep(0.3)
        return step(*args, **kwargs)

    monkeypatch.setattr(primal_dual, "primal_step", slow_step)
    began = time.perf_counter()
    result = primal_dual.solve_primal_dual(problem, time_limit=0.5)
    assert time.perf_counter() - began <= 0.5
    assert result.status is Status.TIME_LIMIT and result.levels[0].iterations == 1


def test_ravess_returns_its_lowest_cost_iterate(monkeypatch):
    """The iterates' costs are not monotone in general; the certified point is the best."""
    problem, _ = synthetic.random_graph(30, 90, 0.3, seed=1)
    step, costs = primal_dual.primal_step, []

    def worse_second_step(*args, **kwargs):
        R, values, ok = step(*args, **kwargs)
        if costs:  # turn the second iterate into a bad one
            R = so.random_rotations(problem.n, 3, np.random.default_rng(5))
        costs.append(problem.cost(R))
        return R, values, False

    monkeypatch.setattr(primal_dual, "primal_step", worse_second_step)
    result = primal_dual.solve_primal_dual(problem, max_iterations=2)
    assert costs[1] > costs[0] and result.cost == pytest.approx(costs[0], rel=1e-12)


@pytest.mark.parametrize("method", ["BD", "RAveSS", "SL"])
@pytest.mark.parametrize("time_limit", [-1.0, math.nan])
def test_a_time_limit_must_be_nonnegative(method, time_limit):
    problem, _ = synthetic.random_graph(10, 20, 0.1, seed=0)
    with pytest.raises(ValueError, match=r"time_limit must be None or >= 0 seconds"):
        sg.solve(problem, method=method, time_limit=time_limit)


def test_bcd_sweeps_stop_once_their_seconds_have_passed():
    problem, _ = synthetic.random_graph(12, 30, 0.3, seed=6)
    Z = np.asfortranarray(np.eye(36))
    adjacency = block_adjacency(problem)
    _core.bcd_sweeps(Z, *adjacency, 5, 0.0)
    np.testing.assert_array_equal(Z, np.eye(36))  # no update started
    _core.bcd_sweeps(Z, *adjacency, 1, math.inf)
    assert not np.array_equal(Z, np.eye(36))
    with pytest.raises(ValueError, match="NaN"):
        _core.bcd_sweeps(Z, *adjacency, 1, math.nan)


def test_rank_d_factor_is_exact_on_a_rank_d_Z():
    """One subspace-iteration step recovers a rank-d Z = X X^T (X_i = R_i^T) from any start,
    and its rounding the rotations up to the gauge."""
    R = so.random_rotations(20, 3, np.random.default_rng(2))
    X = np.swapaxes(R, 1, 2).reshape(60, 3)
    S, Y = rank_d_factor(X @ X.T, np.random.default_rng(3).standard_normal((60, 3)))
    factor = S.transpose(1, 0, 2).reshape(3, 60)
    np.testing.assert_allclose(factor.T @ factor, X @ X.T, atol=1e-12)
    rounded = round_solution(S)
    np.testing.assert_allclose(R[0] @ rounded[0].T @ rounded, R, atol=1e-12)


def test_past_its_deadline_a_solve_builds_no_pattern_laplacian_or_analysis(monkeypatch):
    """time_limit=0: the tree start, rounded, with the trivial bound; nothing that cannot
    poll the deadline (the graph's pattern, the Laplacian, the ordering) is started."""
    from shonan_gtsam import factorization
    from shonan_gtsam.problem import Problem

    def refused(*args, **kwargs):
        raise AssertionError("built past the deadline")

    problem = synthetic.slam_graph(300, 3, 0.05, seed=1)[0]
    monkeypatch.setattr(factorization, "graph_pattern", refused)
    monkeypatch.setattr(Problem, "_laplacian", property(refused))
    result = sg.solve(problem, time_limit=0)
    assert result.status is Status.TIME_LIMIT and result.lower_bound == 0.0
    assert result.cost == pytest.approx(problem.cost(result.rotations))
    assert np.isfinite(result.cost) and result.cost < problem.cost(
        np.broadcast_to(np.eye(3), (problem.n, 3, 3))
    )


def test_bd_without_a_limit_ends_by_itself(monkeypatch):
    """time_limit None: BD ends where its certificate is only estimated (the iterative path:
    ESTIMATED_OPTIMAL at best, never CERTIFIED) and at its sweep cap ``max_iterations``."""
    import functools

    from shonan_gtsam.baselines import bcd
    from shonan_gtsam.certificate import certify_rotations

    problem = synthetic.random_graph(80, 200, 0.1, seed=0)[0]
    capped = sg.solve(problem, method="BD", max_iterations=3)
    assert capped.levels[0].iterations <= 3 and capped.status is not Status.TIME_LIMIT
    estimated = functools.partial(certify_rotations, eigensolver="iterative")
    monkeypatch.setattr(bcd, "certify_rotations", estimated)
    result = sg.solve(problem, method="BD")
    assert result.status is Status.ESTIMATED_OPTIMAL
    assert result.levels[0].iterations < bcd.MAX_SWEEPS


def test_a_stop_request_leaves_a_baseline_running_to_its_end():
    """A callback returning True stops the staircase only: BD under a time limit ignores it
    (not STOPPED, not cut short: the same sweeps as without the callback)."""
    problem = synthetic.random_graph(40, 120, 0.1, seed=1)[0]
    plain = sg.solve(problem, method="BD", time_limit=30.0)
    asked = sg.solve(problem, method="BD", time_limit=30.0, on_phase=lambda record: True)
    assert asked.status is plain.status is Status.CERTIFIED
    assert asked.levels[0].iterations == plain.levels[0].iterations >= 1
    assert asked.cost == plain.cost


@pytest.mark.parametrize("method", ["BD", "LM", "block-jacobi"])
def test_a_baselines_start_is_timed_into_init_and_total(method):
    problem = synthetic.random_graph(40, 120, 0.1, seed=1)[0]
    timings = sg.solve(problem, method=method, init="spectral").timings
    assert timings.init > 0
    assert timings.total >= timings.init + timings.iterations
