"""Every method of the papers through solve(): same optimum, same Result, honest statuses."""

import numpy as np
import pytest
import scipy.sparse as sp

import shonan_gtsam as sg
from shonan_bench.paper import run_trials, summarize, table2_problem
from shonan_gtsam import Status, _core, datasets, so, synthetic
from shonan_gtsam.baselines.bcd import block_adjacency, sdp_value, solve_bcd
from shonan_gtsam.baselines.primal_dual import solve_primal_dual

GLOBAL = ["SA", "SL", "SK", "BD", "RAveSS"]


def assert_same_certified_optimum(problem, methods):
    reference = sg.solve(problem, method="SL", rtol=1e-10)
    for method in methods:
        result = sg.solve(problem, method=method)
        assert result.certified and result.status is Status.CERTIFIED, method
        assert result.method == method
        assert result.cost == pytest.approx(reference.cost, rel=1e-6), method
        assert result.lower_bound <= reference.cost * (1 + 1e-12), method
        assert result.rotations.shape == (problem.n, problem.d, problem.d)


@pytest.mark.parametrize("seed", [0, 1])
def test_global_methods_reach_the_same_optimum_on_random_graphs(seed):
    problem, _ = synthetic.random_graph(30, 90, 0.3, seed=seed)
    assert_same_certified_optimum(problem, GLOBAL)


def test_global_methods_reach_the_same_optimum_on_smallgrid3d():
    try:
        path = datasets.load("smallGrid3D", download=False)
    except FileNotFoundError as missing:
        pytest.skip(str(missing))
    assert_same_certified_optimum(sg.Problem.from_g2o(path), GLOBAL)


@pytest.mark.parametrize("n, sigma", [(20, 0.5), (100, 0.2)])
def test_closed_form_equals_every_global_method_on_cycles(n, sigma):
    problem, _ = synthetic.cycle_graph(n, sigma, seed=3)
    closed = sg.solve(problem, method="C-RAveSS")
    assert closed.certified and abs(closed.lambda_min) < 1e-12
    for method in ["SA", "SL", "SK", "BD"]:
        assert sg.solve(problem, method=method).cost == pytest.approx(closed.cost, rel=1e-6)


def test_ravess_is_honest_where_it_fails_on_a_cycle():
    """RAveSS from Lambda^0 reaches a non-optimal fixed point on this cycle (the spectral
    start winds): it must say so, not certify."""
    problem, _ = synthetic.cycle_graph(20, 0.5, seed=3)
    closed = sg.solve(problem, method="C-RAveSS")
    result = sg.solve(problem, method="RAveSS")
    assert result.cost > 8 * closed.cost
    assert result.status is Status.SUBOPTIMAL and not result.certified
    assert result.lower_bound <= closed.cost <= result.cost


def test_table2_staircase_always_succeeds_single_level_methods_do_not():
    """Shonan Table 2 protocol (random starts, the paper's success test) on n = 50 cycles,
    seeds 0..9: SA and SL certify every time; S3 and LM fall into other minima."""
    configs = [(50, sigma, seed) for sigma in (0.2, 0.5) for seed in range(5)]
    trials = run_trials(configs, ["SA", "SL", "S3", "LM"])
    counts = {
        method: sum(t.success for t in trials if t.method == method)
        for method in ("SA", "SL", "S3", "LM")
    }
    certified = {
        method: sum(t.certified for t in trials if t.method == method) for method in ("SA", "SL")
    }
    assert certified == {"SA": 10, "SL": 10} and counts["SA"] == counts["SL"] == 10
    assert counts == {"SA": 10, "SL": 10, "S3": 6, "LM": 5}
    for row in summarize(trials):
        if row["method"] in ("SA", "SL"):
            assert abs(row["error"]) < 1e-4  # percent, over successful runs


def test_lm_is_gtsams_geodesic_optimum_and_says_so():
    problem, _ = synthetic.random_graph(25, 60, 0.2, seed=4)
    result = sg.solve(problem, method="LM")
    optimum = sg.solve(problem)
    # GTSAM's Rot3 between factor is geodesic: its optimum is near, not at, the chordal one.
    assert 0 <= result.cost / optimum.cost - 1 < 1e-3
    assert result.status in (Status.CERTIFIED, Status.SUBOPTIMAL)
    assert result.certified == (result.suboptimality <= result.tolerance)


def dense_sweep(Z, W, d):
    """Eriksson et al.'s Alg. 1 sweep in dense numpy: y = B W_k (W_k^T B W_k)^{-1/2}."""
    Z = Z.copy()
    N = Z.shape[0]
    for k in range(N // d):
        block, rest = np.r_[k * d : (k + 1) * d], np.r_[0 : k * d, (k + 1) * d : N]
        B, Wk = Z[np.ix_(rest, rest)], W[np.ix_(rest, block)]
        values, vectors = np.linalg.eigh(Wk.T @ B @ Wk)
        y = B @ Wk @ vectors @ np.diag(values**-0.5) @ vectors.T
        Z[np.ix_(rest, block)], Z[np.ix_(block, rest)] = y, y.T
    return Z


def test_bcd_sweep_matches_the_dense_closed_form_update():
    """A C++ sweep equals the dense update, and sweeps never lower tr(W Z) (block coordinate
    ascent on the SDP) while keeping Z feasible."""
    problem, _ = synthetic.random_graph(8, 14, 0.4, seed=5)
    n, d = problem.n, problem.d
    L = problem.laplacian()
    W = (sp.diags(L.diagonal()) - L).toarray()  # W_ij = kappa_ij R_ij (L = D - W)
    X = np.swapaxes(so.random_rotations(n, d, np.random.default_rng(0)), 1, 2).reshape(-1, d)
    Z0 = 0.5 * X @ X.T + 0.5 * np.eye(n * d)  # feasible, full rank
    Z = np.asfortranarray(Z0.copy())
    adjacency = block_adjacency(problem)
    value = _core.bcd_sweeps(Z, *adjacency, 1)
    assert np.allclose(Z, dense_sweep(Z0, W, d), atol=1e-12)
    previous = value
    for _ in range(5):
        value = _core.bcd_sweeps(Z, *adjacency, 1)
        assert value == pytest.approx(np.trace(W @ Z), rel=1e-12)
        assert value >= previous - 1e-12
        previous = value
    assert np.allclose(Z, Z.T) and np.linalg.eigvalsh(Z).min() > -1e-10
    assert np.allclose([Z[k * d : (k + 1) * d, k * d : (k + 1) * d] for k in range(n)], np.eye(d))
    assert sdp_value(problem, value) == pytest.approx(np.trace(L @ Z))


def test_bcd_rank_d_start_keeps_rank_d():
    problem, _ = synthetic.random_graph(12, 30, 0.3, seed=6)
    start = so.random_rotations(12, 3, np.random.default_rng(1))
    X = np.swapaxes(start, 1, 2).reshape(36, 3)
    Z = np.asfortranarray(X @ X.T)
    _core.bcd_sweeps(Z, *block_adjacency(problem), 20)
    assert np.sum(np.linalg.eigvalsh(Z) > 1e-8) == 3


def test_bcd_reports_the_time_limit_as_a_status():
    problem, start = table2_problem(50, 0.5, seed=1)
    result = solve_bcd(problem, init=start, time_limit=0.0)
    assert result.status is Status.TIME_LIMIT and not result.certified
    assert result.levels[0].iterations == 0  # no time for a sweep
    assert result.cost == pytest.approx(problem.cost(start), rel=1e-12)  # the start


def test_ravess_first_step_is_the_spectral_start_and_noiseless_recovery():
    problem, truth = synthetic.random_graph(20, 50, 0.0, seed=7)
    result = solve_primal_dual(problem)
    assert result.certified and result.cost < 1e-20
    aligned = truth[0] @ result.rotations[0].T @ result.rotations  # same gauge as the truth
    assert np.abs(aligned - truth).max() < 1e-9
    assert result.levels[0].iterations == 1  # Lambda^0 is already optimal


def test_sk_solvers_agree():
    problem, _ = synthetic.random_graph(20, 40, 0.2, seed=8)
    costs = [
        sg.solve(problem, method="SK", linear_solver=s, backend="gtsam").cost
        for s in ("woodbury", "pcg", "cholesky")
    ]
    costs.append(sg.solve(problem, method="SK").cost)  # native: Cholesky + Woodbury
    assert costs == pytest.approx([costs[0]] * 4, rel=1e-7)


def test_methods_reject_what_they_cannot_do():
    tree, _ = synthetic.random_graph(10, 9, 0.1, seed=0)
    with pytest.raises(ValueError, match="cycle graph"):
        sg.solve(tree, method="C-RAveSS")
    with pytest.raises(ValueError, match="takes no initialization"):
        sg.solve(tree, method="RAveSS", init="random")
    with pytest.raises(ValueError, match="takes no time_limit"):
        sg.solve(tree, method="LM", time_limit=1.0)
    with pytest.raises(ValueError, match="unknown method"):
        sg.solve(tree, method="SDP")
    big = sg.Problem.from_arrays(
        np.stack([np.arange(100000), np.arange(1, 100001)], 1),
        np.repeat(np.eye(3)[None], 100000, 0),
    )
    with pytest.raises(MemoryError, match="dense"):
        sg.solve(big, method="BD")
    planar, _ = synthetic.random_graph(10, 20, 0.1, d=2, seed=0)
    assert sg.solve(planar, method="LM").rotations.shape == (10, 2, 2)


def test_every_method_returns_a_frozen_result_with_the_same_timings():
    """One Result type: frozen, ``certified`` read from ``status``, a Timings with the same
    fields for every method (the method's iterations under ``iterations``, ``lm`` its
    former key) and a FactorizationInfo; the method table derives PRESETS and BASELINES."""
    import dataclasses

    from shonan_gtsam.method_registry import METHODS
    from shonan_gtsam.result import FactorizationInfo, Timings

    assert set(sg.PRESETS) | set(sg.BASELINES) == set(METHODS)
    problem, _ = synthetic.random_graph(12, 30, 0.1, seed=2)
    for method in ("SL", "LM", "BD", "RAveSS", "block-jacobi"):
        result = sg.solve(problem, method=method)
        assert (
            isinstance(result.timings, Timings)
            and result.timings["lm"] == result.timings.iterations
            and list(result.timings) == ["total", "init", "iterations", "eig", "escape"]
        )
        assert isinstance(result.factorization, FactorizationInfo)
        assert result.certified is result.status.certified is True, method
        assert result.levels[0].iterations == result.levels[0].lm_iterations
        with pytest.raises(dataclasses.FrozenInstanceError):
            result.cost = 0.0
    assert sg.solve(problem, method="BD").levels[0].iterations >= 1


def test_result_arrays_cannot_be_edited_after_the_proof():
    """Every array of a Result, PoseResult and RobustResult is read-only (a copy where the
    solver's or the caller's array could still be written), so the rotations cannot drift
    from the cost and the bound proven for them; ``dataclasses.replace`` gives an edited
    result."""
    from shonan_gtsam import poses, robust

    problem, _ = synthetic.random_graph(12, 30, 0.1, seed=2)
    given = so.random_rotations(12, 3, np.random.default_rng(0))
    results = [
        sg.solve(problem),
        sg.solve(problem, method="LM", init=given),
        robust.solve_robust(problem, time_limit=None),
        poses.solve_poses(synthetic.slam_pose_graph(20, d=2, seed=0)[0]),
    ]
    for result in results:
        for name in ("rotations", "keys"):
            with pytest.raises(ValueError, match="read-only"):
                getattr(result, name)[0] = 0
    assert given.flags.writeable and not results[1].rotations.flags.writeable
