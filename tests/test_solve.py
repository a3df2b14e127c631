"""End-to-end: certified optima equal GTSAM's, on its bundled data and on synthetic graphs."""

import gtsam
import numpy as np
import pytest
import scipy.linalg

import shonan_gtsam as sg
from conftest import bundled, random_problem
from shonan_gtsam import Status, so

#: GTSAM 4.3.0's ShonanAveraging3.cost at the optimum (its 0.5 sum kappa ||.||^2), measured
#: with run(3, 10) from many seeds; our cost f is twice that (docs/conventions.md).
SPHERE2500_GTSAM_COST = 44.328579
GRID_GTSAM_COST = 41.055584
NOISY_TOY_GTSAM_COST = 0.0008211


def test_sphere2500_certified_at_gtsam_optimum(sphere2500):
    result = sg.solve(sphere2500, method="SL")
    assert result.certified and result.status is Status.CERTIFIED
    assert result.cost == pytest.approx(2 * SPHERE2500_GTSAM_COST, rel=1e-6)
    assert result.relative_suboptimality <= 1e-6
    assert result.lower_bound <= result.cost
    # The oracle in the same process: GTSAM's own cost of our rotations.
    shonan = gtsam.ShonanAveraging3(bundled("sphere2500.txt"))
    assert shonan.cost(result.values()) == pytest.approx(SPHERE2500_GTSAM_COST, rel=1e-6)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_grid_random_inits_reach_gtsam_optimum(seed):
    problem = sg.Problem.from_g2o(bundled("pose3example-grid"))
    for method in ("SL", "SA"):
        result = sg.solve(problem, method=method, init="random", seed=seed)
        assert result.certified
        assert result.cost == pytest.approx(2 * GRID_GTSAM_COST, rel=1e-6)


def test_2d_noisy_toy_graph_certified():
    result = sg.solve(sg.Problem.from_g2o(bundled("noisyToyGraph.txt")))
    assert result.certified and result.d == 2
    assert result.cost / 2 == pytest.approx(NOISY_TOY_GTSAM_COST, rel=1e-4)
    shonan = gtsam.ShonanAveraging2(bundled("noisyToyGraph.txt"))
    values = result.values()
    assert shonan.cost(values) == pytest.approx(result.cost / 2, rel=1e-9)


@pytest.mark.parametrize("seed", range(3))
def test_2d_spectral_init_is_the_rounded_lowest_eigenspace(seed, monkeypatch):
    """d = 2: the spectral start built from one eigenvector v and J v equals the rounding of
    the two lowest eigenvectors of the dense Laplacian (a double eigenvalue), up to one
    global rotation (eigenvectors converged to 1e-10 here, not to the start's START_TOL, by
    solves in double, not in the start's START_PRECISION)."""
    from shonan_gtsam import initialization, rounding

    monkeypatch.setattr(initialization, "START_TOL", 1e-10)
    monkeypatch.setattr(initialization, "START_PRECISION", "double")
    problem, _ = random_problem(n=30, extra=40, d=2, noise=0.2, seed=seed)
    values, vectors = np.linalg.eigh(problem.laplacian().toarray())
    assert values[1] - values[0] <= 1e-12 * values[-1]  # the pair is exact
    dense = rounding.round_solution(np.swapaxes(vectors[:, :2].reshape(-1, 2, 2), 1, 2))
    ours = initialization.spectral_init(problem)
    relative = np.swapaxes(dense, 1, 2) @ ours  # constant if equal up to G
    assert np.abs(relative - relative[0]).max() <= 1e-8


@pytest.mark.parametrize("d", [2, 3])
def test_spectral_start_tolerance_costs_little(d):
    """The start's eigenvectors to START_TOL: its rounded cost within 1e-6 relative of the
    rounding of the exact (dense) lowest eigenvectors, on a 700-node SLAM-like graph."""
    from shonan_gtsam import initialization, rounding, synthetic

    problem, _ = synthetic.slam_graph(700, d, 0.05, seed=d)
    k = 1 if d == 2 else d
    _, vectors = scipy.linalg.eigh(problem.laplacian().toarray(), subset_by_index=[0, k - 1])
    if d == 2:
        v = vectors[:, 0].reshape(-1, 2)
        Y = np.stack([v, v[:, ::-1] * [-1.0, 1.0]], axis=2)
    else:
        Y = vectors[:, :k].reshape(-1, d, d)
    exact = problem.cost(rounding.round_solution(np.swapaxes(Y, 1, 2)))
    ours = problem.cost(initialization.spectral_init(problem))
    assert abs(ours - exact) <= 1e-6 * exact


@pytest.mark.parametrize("d", [2, 3])
def test_spectral_start_in_single_precision(d, monkeypatch):
    """The start's factor is a SingleCholesky; its rotations are the double factor's (up to
    the global rotation that the eigenbasis leaves free) to float accuracy (the gap above the
    d lowest eigenvalues dwarfs float rounding), and the solve from it reaches the same
    certified optimum."""
    from shonan_gtsam import _core, initialization, synthetic

    problem, _ = synthetic.slam_graph(2000, d, 0.05, seed=d)
    R, factor = initialization.spectral_start(problem)
    assert isinstance(factor, _core.SingleCholesky)
    single = sg.solve(problem)
    monkeypatch.setattr(initialization, "START_PRECISION", "double")
    R_double, factor_double = initialization.spectral_start(problem)
    assert isinstance(factor_double, _core.Cholesky)
    relative = R @ np.swapaxes(R_double, 1, 2)  # one global rotation G: R = G R_double
    assert np.abs(relative - relative[0]).max() <= 1e-5
    double = sg.solve(problem)
    assert single.certified and double.certified
    assert single.cost == pytest.approx(double.cost, rel=1e-10)


@pytest.mark.parametrize("scale", [1e-40, 1e40])
def test_spectral_start_outside_the_single_range_takes_double(scale):
    """Weights whose Laplacian float cannot hold (underflow or overflow; Problem accepts
    1e-150 .. 1e150) get the double factor, and the same start up to a global rotation."""
    from shonan_gtsam import _core, initialization

    problem, _ = random_problem(n=40, extra=60, d=3, noise=0.1, seed=0)
    R, factor = initialization.spectral_start(problem)
    scaled = sg.Problem(problem.edges, problem.rotations, scale * problem.weights, problem.keys)
    R_scaled, factor_scaled = initialization.spectral_start(scaled)
    assert isinstance(factor, _core.SingleCholesky)
    assert isinstance(factor_scaled, _core.Cholesky)
    relative = R @ np.swapaxes(R_scaled, 1, 2)
    assert np.abs(relative - relative[0]).max() <= 1e-5


def test_spectral_start_of_a_noiseless_graph_checks_its_float_pairs_in_double(monkeypatch):
    """lambda_1 = 0: L - sigma I is too ill-conditioned for float solves to meet
    SINGLE_ERROR, so their Lanczos pairs are checked in double (residual <= START_TOL
    ||L||_inf, what the double factor's Lanczos guarantees): they pass, the float factor
    serves the start, which is the truth to 1e-6. Where the check fails, the double factor
    serves, and the start is the truth to 1e-8."""
    from shonan_gtsam import _core, eigen, initialization

    problem, truth = random_problem(n=40, extra=60, d=3, noise=0.0, seed=0)
    R, factor = initialization.spectral_start(problem)
    assert isinstance(factor, _core.SingleCholesky)
    relative = R @ np.swapaxes(truth, 1, 2)
    assert np.abs(relative - relative[0]).max() <= 1e-6
    monkeypatch.setattr(
        eigen, "_ritz_in_double", lambda A, vectors, tol: (np.zeros(0), vectors, False)
    )
    R, factor = initialization.spectral_start(problem)
    assert isinstance(factor, _core.Cholesky)
    relative = R @ np.swapaxes(truth, 1, 2)
    assert np.abs(relative - relative[0]).max() <= 1e-8


def test_ritz_in_double_accepts_what_double_lanczos_would():
    """The check of float-solve pairs: exact eigenvectors (any basis of their span) pass
    with their eigenvalues; vectors 1e-2 off do not pass at tol 1e-4."""
    from shonan_gtsam import eigen

    problem, _ = random_problem(n=30, extra=40, d=3, noise=0.1, seed=1)
    A = problem.laplacian()
    values, vectors = np.linalg.eigh(A.toarray())
    mixed = vectors[:, :3] @ so.random_rotations(1, 3, np.random.default_rng(0))[0]
    found, _, converged = eigen._ritz_in_double(A, mixed, 1e-4)
    assert converged and found == pytest.approx(values[:3], abs=1e-10 * values[-1])
    noisy = mixed + 1e-2 * np.random.default_rng(1).standard_normal(mixed.shape)
    assert not eigen._ritz_in_double(A, noisy, 1e-4)[2]


@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("seed", range(3))
def test_random_graphs_all_inits_agree(d, seed):
    problem, truth = random_problem(n=40, extra=60, d=d, noise=0.1, seed=seed)
    results = [
        sg.solve(problem, method=m, init=i, seed=seed)
        for m in ("SL", "SA")
        for i in ("spectral", "random")
    ]
    assert all(r.certified for r in results)
    costs = [r.cost for r in results]
    assert max(costs) - min(costs) <= 1e-6 * min(costs)


def test_symbol_keys_round_trip_through_values():
    problem, truth = random_problem(n=12, extra=10, d=3, noise=0.05, seed=4)
    keys = np.array([gtsam.symbol("x", 100 + k) for k in range(problem.n)])
    graph = gtsam.NonlinearFactorGraph()
    for (i, j), R, kappa in zip(problem.edges, problem.rotations, problem.weights):
        graph.add(
            gtsam.BetweenFactorRot3(
                int(keys[i]),
                int(keys[j]),
                gtsam.Rot3(R),
                gtsam.noiseModel.Isotropic.Precision(3, kappa),
            )
        )
    result = sg.solve(graph)
    assert result.certified
    values = result.values()
    assert sorted(values.keys()) == sorted(int(k) for k in keys)
    reference = sg.solve(problem)
    assert result.cost == pytest.approx(reference.cost, rel=1e-9)
    # Rotations agree up to the global gauge: compare relative rotations.
    a = values.atRot3(int(keys[0])).matrix()
    for k in range(problem.n):
        b = values.atRot3(int(keys[k])).matrix()
        expected = reference.rotations[0].T @ reference.rotations[k]
        np.testing.assert_allclose(a.T @ b, expected, atol=1e-6)


def test_single_level_reports_honestly():
    problem, _ = random_problem(n=30, extra=40, d=3, noise=0.1, seed=7)
    result = sg.solve(problem, method="S5", init="random", seed=1)
    assert result.p == 5 and len(result.levels) == 1
    assert result.status in (Status.CERTIFIED, Status.MAX_RANK)
    assert result.certified == (result.status is Status.CERTIFIED)


def test_disconnected_graph_solved_per_component():
    a, _ = random_problem(n=10, extra=8, d=3, noise=0.05, seed=1)
    b, _ = random_problem(n=8, extra=6, d=3, noise=0.05, seed=2)
    edges = np.vstack([a.edges, b.edges + 100])
    problem = sg.Problem.from_arrays(
        edges,
        np.concatenate([a.rotations, b.rotations]),
        np.concatenate([a.weights, b.weights]),
        keys=np.concatenate([a.keys, b.keys + 100, [500]]),
    )
    result = sg.solve(problem)
    assert len(result.components) == 2 and result.certified
    assert list(result.isolated_keys) == [500]
    assert np.isnan(result.rotations[-1]).all()
    assert result.cost == pytest.approx(sg.solve(a).cost + sg.solve(b).cost, rel=1e-9)
    assert 500 not in result.values().keys()
    # C is block diagonal over the components: its proven bound is their smallest, and its
    # lambda_min is known only where every component's eigenpair was computed.
    assert result.lambda_lower == min(part.lambda_lower for part in result.components)
    assert np.isnan(result.lambda_min)
    full = sg.solve(problem, eigenpair=True)
    assert full.lambda_min == min(part.lambda_min for part in full.components)
    with pytest.raises(ValueError, match="eigenpair"):
        sg.solve(problem, method="C-RAveSS", eigenpair=True)  # a staircase option


def test_initial_values_and_bad_method():
    problem, truth = random_problem(n=10, extra=8, d=3, noise=0.05, seed=3)
    result = sg.solve(problem, init=truth)
    assert result.certified
    with pytest.raises(ValueError, match="unknown method"):
        sg.solve(problem, method="XX")
    with pytest.raises(ValueError, match="shape"):
        sg.solve(problem, init=truth[:3])


def test_statuses_when_the_bound_cannot_meet_the_tolerance():
    """Honest outcomes: a non-tight relaxation is NOT_TIGHT, and a zero tolerance, which the
    floating-point margin of the proof cannot meet, is PRECISION_LIMIT; neither is certified
    and neither escapes further (one level)."""
    loose, _ = random_problem(n=20, extra=10, d=3, noise=0.5, seed=0)
    result = sg.solve(loose, method="SA", init="random", seed=1)
    assert result.status is Status.NOT_TIGHT and not result.certified
    assert result.lower_bound < result.cost - 1e-3
    problem = sg.Problem.from_g2o(bundled("pose3example-grid"))
    exact = sg.solve(problem, rtol=0.0, atol=0.0)
    assert exact.status is Status.PRECISION_LIMIT and not exact.certified
    assert len(exact.levels) == 1
    assert exact.cost == pytest.approx(2 * GRID_GTSAM_COST, rel=1e-6)
    assert 0 < exact.suboptimality < 1e-4


@pytest.mark.parametrize("d", [2, 3])
def test_chordal_start_matches_the_spectral_start(d):
    """The chordal start's iteration converges to the spectral start's eigenspace: on a
    700-node SLAM-like graph its rounded cost is within 1e-5 relative of the spectral
    start's, from one factorization (in single precision) of the anchored Laplacian, whose
    solves are few; the solve from it certifies the same optimum."""
    from shonan_gtsam import _core, initialization, synthetic

    problem, _ = synthetic.slam_graph(700, d, 0.05, seed=d)
    R, factor = initialization.chordal_start(problem)
    assert isinstance(factor, _core.SingleCholesky)
    spectral = problem.cost(initialization.spectral_init(problem))
    assert abs(problem.cost(R) - spectral) <= 1e-5 * spectral
    chordal, default = sg.solve(problem, init="chordal"), sg.solve(problem)
    assert chordal.certified and default.certified
    assert chordal.cost == pytest.approx(default.cost, rel=1e-9)


def test_chordal_start_of_a_noiseless_graph_is_the_truth():
    """Noiseless measurements: the anchored least squares is solved by the true rotations
    (up to the gauge), whatever the precision of the factor."""
    from shonan_gtsam import initialization

    problem, truth = random_problem(n=40, extra=60, d=3, noise=0.0, seed=0)
    R, _ = initialization.chordal_start(problem)
    relative = R @ np.swapaxes(truth, 1, 2)
    assert np.abs(relative - relative[0]).max() <= 1e-6


@pytest.mark.parametrize("scale", [1e-40, 1e40])
def test_chordal_start_outside_the_single_range_takes_double(scale):
    """Weights float cannot hold get the double factor, and the same start up to a global
    rotation."""
    from shonan_gtsam import _core, initialization

    problem, _ = random_problem(n=40, extra=60, d=3, noise=0.1, seed=0)
    R, _ = initialization.chordal_start(problem)
    scaled = sg.Problem(problem.edges, problem.rotations, scale * problem.weights, problem.keys)
    R_scaled, factor_scaled = initialization.chordal_start(scaled)
    assert isinstance(factor_scaled, _core.Cholesky)
    relative = R @ np.swapaxes(R_scaled, 1, 2)
    assert np.abs(relative - relative[0]).max() <= 1e-5


def test_chordal_start_without_a_factorization_or_time_is_another_start():
    """The iterative path takes the spectral start's LOBPCG; a deadline already passed
    gives the spanning-tree start, flagged stopped."""
    import time

    from shonan_gtsam import initialization

    problem, _ = random_problem(n=40, extra=60, d=3, noise=0.1, seed=0)
    R, factor = initialization.chordal_start(problem, eigensolver="iterative")
    assert factor is None
    assert np.array_equal(R, initialization.spectral_init(problem, eigensolver="iterative"))
    stopped = initialization.chordal_start(problem, deadline=time.perf_counter())
    assert stopped.stopped and stopped.factor is None
    assert np.array_equal(stopped.rotations, initialization.tree_start(problem))


@pytest.mark.parametrize("name", ["smallGrid3D", "parking-garage", "MIT", "intel"])
def test_chordal_start_certifies_the_same_optimum_on_the_shared_graphs(name):
    from conftest import local

    problem = sg.Problem.from_g2o(local(name))
    chordal, spectral = sg.solve(problem, init="chordal"), sg.solve(problem)
    assert chordal.certified and spectral.certified and chordal.p == spectral.p
    assert chordal.cost == pytest.approx(spectral.cost, rel=1e-9)
