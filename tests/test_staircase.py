"""Shonan Algorithm 2 driven by hand through shonan_gtsam.staircase, and its options."""

import numpy as np
import pytest

import shonan_gtsam as sg
from conftest import random_problem
from shonan_gtsam import Status, so
from shonan_gtsam.graph import son_to_values
from shonan_gtsam.staircase import (
    StaircaseOptions,
    certify,
    escape,
    optimize_at,
    round_solution,
    tolerance,
)

#: A verified trap: from this Haar-random start, LM at p = 3 converges to a critical point
#: with cost 15.12 while the certified optimum is 8.765 (lambda_min(C) = -0.475 there).
SADDLE_PROBLEM = dict(n=30, extra=15, d=3, noise=0.3, seed=0)
SADDLE_INIT_SEED = 100
TIGHT = 1e-13  # LM's relative tolerance for a critical point to machine precision


def gradient_norm(problem, Q):
    """||J^T e|| of GTSAM's linearization: the Riemannian gradient of 0.5 f at Q."""
    A, b = sg.build_graph(problem, Q.shape[-1]).linearize(son_to_values(problem.keys, Q)).jacobian()
    return float(np.linalg.norm(A.T @ b))


def certificate_of(problem, S):
    tol = tolerance(problem, problem.cost(S), 1e-6, 1e-10)
    return certify(problem, S, slack=0.25 * tol), tol


def is_rotation_stack(Q, atol=1e-12):
    p = Q.shape[-1]
    orthogonal = np.abs(np.swapaxes(Q, 1, 2) @ Q - np.eye(p)).max() <= atol
    return orthogonal and np.allclose(np.linalg.det(Q), 1.0, atol=atol)


@pytest.fixture(scope="module")
def saddle():
    problem, _ = random_problem(**SADDLE_PROBLEM)
    Q0 = so.random_rotations(problem.n, 3, np.random.default_rng(SADDLE_INIT_SEED))
    Q, iterations = optimize_at(problem, Q0, StaircaseOptions(p_min=3, p_max=3), relative_tol=TIGHT)
    optimum = sg.solve(problem, method="SL")
    assert optimum.certified
    return problem, Q, iterations, optimum


def test_single_level_s3_stuck_at_a_saddle_then_escape_reaches_the_optimum(saddle):
    problem, Q, iterations, optimum = saddle
    d = problem.d
    assert Q.shape == (problem.n, 3, 3) and iterations < 100
    # A first-order critical point...
    assert gradient_norm(problem, Q) < 1e-8
    f_saddle = problem.cost(Q[:, :, :d])
    # ...far above the global optimum (not a precision artefact)...
    assert f_saddle > 1.5 * optimum.cost
    # ...with negative curvature: the certificate fails beyond any slack.
    certificate, _ = certificate_of(problem, Q[:, :, :d])
    assert certificate.lambda_min < -0.1
    assert certificate.psd_within_slack is False
    assert certificate.converged
    assert certificate.lambda_lower <= certificate.lambda_min
    assert certificate.trace == pytest.approx(f_saddle, rel=1e-10)
    assert certificate.residual < 1e-6
    assert certificate.lower_bound(d, problem.n) < optimum.cost

    # Lines 7-9: the escape step to p + 1 = 4.
    Q_up = escape(problem, Q, certificate)
    assert Q_up.shape == (problem.n, 4, 4)
    assert is_rotation_stack(Q_up, atol=1e-10)
    f_escaped = problem.cost(Q_up[:, :, :d])
    assert f_escaped < f_saddle
    assert f_escaped < f_saddle - 1e-3  # a real descent step, not a rounding-level change

    # Line 3 at p = 4 from there, then line 4-5: certified at the global optimum.
    Q4, _ = optimize_at(problem, Q_up, StaircaseOptions(p_min=4, p_max=4), relative_tol=TIGHT)
    S4 = Q4[:, :, :d]
    R = round_solution(S4)
    assert R.shape == (problem.n, d, d) and is_rotation_stack(R, atol=1e-10)
    cost = problem.cost(R)
    certificate4, tol = certificate_of(problem, S4)
    assert certificate4.psd_within_slack
    assert cost - certificate4.lower_bound(d, problem.n) <= tol
    assert cost == pytest.approx(optimum.cost, rel=1e-8)


def test_solve_s3_from_the_same_start_reports_max_rank(saddle):
    """solve's single-level preset from the same Haar-random start (same generator) is
    stuck too, and says so instead of claiming optimality."""
    problem, _, _, optimum = saddle
    result = sg.solve(problem, method="S3", init="random", seed=SADDLE_INIT_SEED)
    assert result.status is Status.MAX_RANK and not result.certified
    assert len(result.levels) == 1 and result.p == 3
    assert result.levels[0].lambda_min < -0.1
    assert result.cost > 1.5 * optimum.cost
    assert result.lower_bound < optimum.cost


@pytest.mark.parametrize("which", ["saddle", "optimum"])
def test_embedding_a_critical_point_keeps_cost_and_criticality(saddle, which):
    """Shonan Thm 5 (i): Q+ = diag(Q, 1) is a critical point at p + 1 with f(Q+) = f(Q),
    and its certificate (a function of S = Q P only) is unchanged."""
    problem, Q, _, _ = saddle
    d = problem.d
    if which == "optimum":
        Q, _ = optimize_at(
            problem,
            so.embed(sg.solve(problem).rotations, 4),
            StaircaseOptions(p_min=4, p_max=4),
            relative_tol=TIGHT,
        )
    p = Q.shape[-1]
    Q_plus = so.embed(Q, p + 1)
    assert Q_plus.shape == (problem.n, p + 1, p + 1) and is_rotation_stack(Q_plus)
    np.testing.assert_array_equal(Q_plus[:, :p, :p], Q)
    np.testing.assert_array_equal(Q_plus[:, p, p], 1.0)
    assert problem.cost(Q_plus[:, :, :d]) == pytest.approx(problem.cost(Q[:, :, :d]), rel=1e-14)
    graph_p, graph_up = sg.build_graph(problem, p), sg.build_graph(problem, p + 1)
    assert graph_up.error(son_to_values(problem.keys, Q_plus)) == pytest.approx(
        graph_p.error(son_to_values(problem.keys, Q)), rel=1e-12
    )
    assert gradient_norm(problem, Q) < 1e-8
    assert gradient_norm(problem, Q_plus) < 1e-8
    before, _ = certificate_of(problem, Q[:, :, :d])
    after, _ = certificate_of(problem, Q_plus[:, :, :d])
    assert after.lambda_min == pytest.approx(before.lambda_min, rel=1e-8, abs=1e-12)
    assert after.trace == pytest.approx(before.trace, rel=1e-12)


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("d, p", [(2, 2), (2, 3), (2, 5), (3, 3), (3, 4), (3, 6)])
def test_round_solution_recovers_a_rank_d_factor_up_to_gauge(d, p, seed):
    rng = np.random.default_rng(100 * d + 10 * p + seed)
    n = 12
    R = so.random_rotations(n, d, rng)
    U, _ = np.linalg.qr(rng.standard_normal((p, d)))  # p x d, orthonormal columns
    S = U @ R  # S_i = U R_i, shape (n, p, d)
    rounded = round_solution(S)
    assert rounded.shape == (n, d, d) and is_rotation_stack(rounded, atol=1e-12)
    G = rounded[0] @ R[0].T
    assert is_rotation_stack(G[None], atol=1e-12)  # one global rotation, not a reflection
    np.testing.assert_allclose(rounded, G @ R, atol=1e-12)
    # In 9 of these 18 cases eigh's basis U_d of span(U) has det(U_d^T U) = -1, so both
    # branches of Algorithm 1's sign flip (lines 3-6) are exercised.


@pytest.mark.parametrize("backend, linear_solver", [("gtsam", "pcg"), ("native", "cholesky")])
@pytest.mark.parametrize("seed", [0, 1])
def test_karcher_sk_variant_certified_at_the_sa_cost(seed, backend, linear_solver):
    problem, _ = random_problem(n=25, extra=30, d=3, noise=0.15, seed=seed)
    plain = sg.solve(problem, method="SA")
    karcher = sg.solve(
        problem, method="SA", karcher=1.0, linear_solver=linear_solver, backend=backend
    )
    assert plain.certified and karcher.certified
    assert karcher.status is Status.CERTIFIED
    assert karcher.cost == pytest.approx(plain.cost, rel=1e-6)
    assert karcher.relative_suboptimality <= 1e-6


def test_time_limit_stops_inside_the_first_level():
    """At p = 5 from this random start LM ends at a saddle (lambda_min ~ -0.06), so SA
    needs more than one level; with time_limit = 0 LM stops before its first step and the
    run ends there (issue 27.6: the limit was checked only between levels), the start's
    bound proven and no eigenpair computed (no escape follows)."""
    problem, _ = random_problem(n=50, extra=25, d=3, noise=0.6, seed=0)
    unlimited = sg.solve(problem, method="SA", init="random", seed=0)
    assert len(unlimited.levels) > 1
    assert unlimited.levels[0].p == 5 and unlimited.levels[0].lambda_min < -1e-2
    limited = sg.solve(problem, method="SA", init="random", seed=0, time_limit=0.0)
    assert limited.status is Status.TIME_LIMIT
    assert limited.certified is False
    assert len(limited.levels) == 1 and limited.p == 5
    assert limited.levels[0].iterations == 0 and np.isnan(limited.levels[0].lambda_min)
    assert limited.lower_bound < limited.cost
    assert limited.suboptimality > limited.tolerance
    assert limited.cost > unlimited.cost


def test_on_iteration_reports_every_lm_iteration():
    """IterationRecord(p, iteration, cost, decrease, lam, seconds) after each accepted step:
    the cost falls by ``decrease`` and the last one is the level's f(S)."""
    import shonan_gtsam as sg
    from conftest import bundled

    records = []
    result = sg.solve(
        bundled("pose3example-grid.txt"),
        method="SA",
        init="random",
        seed=2,
        on_iteration=records.append,
    )
    assert records and all(isinstance(r, sg.IterationRecord) for r in records)
    assert {r.p for r in records} == {level.p for level in result.levels}
    first_level = [r for r in records if r.p == result.levels[0].p]
    for before, after in zip(first_level, first_level[1:]):
        if after.iteration == before.iteration + 1:
            assert after.cost == pytest.approx(before.cost - after.decrease, rel=1e-9)
            assert after.seconds >= before.seconds
    assert records[-1].cost == pytest.approx(result.levels[-1].cost, rel=1e-6)
    assert all(r.decrease > 0 and r.lam > 0 for r in records)


def _escaping_problem():
    """SADDLE_PROBLEM from its trap start: SL escapes from p = 3 before it certifies."""
    return random_problem(**SADDLE_PROBLEM)[0], dict(
        method="SL", init="random", seed=SADDLE_INIT_SEED
    )


@pytest.mark.parametrize("graph", ["smallGrid3D", "parking-garage", "escape"])
def test_eigenpair_changes_no_bound_or_status(graph):
    """The proof never uses the eigenpair: with it at every level (eigenpair=True) or only
    at escapes (the default), every level's proven lambda_lower, the bound, the status, the
    rotations and the levels are bit-identical. Without it lambda_min is NaN at the level
    proven PSD within the slack (whose lambda_lower is that shift less its rounding), and
    the summary gives the proven lambda_min >= ...; an escape's level has its eigenpair."""
    from conftest import local

    if graph == "escape":
        problem, options = _escaping_problem()
    else:
        problem, options = sg.Problem.from_g2o(local(graph)), dict(method="SL")
    lazy = sg.solve(problem, **options)
    full = sg.solve(problem, **options, eigenpair=True)
    assert lazy.status is full.status and lazy.certified
    assert (lazy.lower_bound, lazy.cost, lazy.p, lazy.lambda_lower) == (
        full.lower_bound,
        full.cost,
        full.p,
        full.lambda_lower,
    )
    assert np.array_equal(lazy.rotations, full.rotations)
    assert [(r.p, r.iterations, r.cost, r.lambda_lower) for r in lazy.levels] == [
        (r.p, r.iterations, r.cost, r.lambda_lower) for r in full.levels
    ]
    assert np.isnan(lazy.lambda_min) and full.lambda_lower <= full.lambda_min
    sigma_0 = -0.25 * lazy.tolerance / (problem.d * problem.n)
    # lambda_lower = sigma_0 less the factorization's rounding (||E||_1, a priori where that
    # certifies: a few u ||C|| over sigma_0 on parking-garage)
    scale = float(problem.laplacian().diagonal().mean())
    assert sigma_0 - 1e-11 * scale <= lazy.lambda_lower < sigma_0
    assert f"lambda_min >= {lazy.lambda_lower:.3g}" in lazy.summary()
    assert len(lazy.levels) > 1 or graph != "escape"
    assert all(r.lambda_min < 0 for r in lazy.levels[:-1])


def test_classify_decides_every_status_in_one_order():
    """classify (result.py): CERTIFIED first (a proven bound within the tolerance survives a
    stop and the time limit), then STOPPED, TIME_LIMIT, ESTIMATED_OPTIMAL, the solved
    relaxation (NOT_TIGHT / PRECISION_LIMIT), and with negative curvature SUBOPTIMAL at a
    single point, MAX_RANK at p_max, EIG_IMPRECISE without an escape, None to escape."""
    from types import SimpleNamespace

    from shonan_gtsam.result import classify, combine_statuses, interrupted

    def cert(**fields):
        return SimpleNamespace(
            **{
                **dict(proven=True, psd_within_slack=False, converged=True, trace=1.0, margin=0.0),
                **fields,
            }
        )

    assert classify(cert(), 1.0, 1e-6, lower=1.0, stopped=True) is Status.CERTIFIED
    assert classify(cert(), 1.0, 1e-6, lower=0.0, stopped=True, out_of_time=True) is Status.STOPPED
    assert classify(cert(), 1.0, 1e-6, lower=0.0, out_of_time=True) is Status.TIME_LIMIT
    assert (
        classify(cert(proven=False), 1.0, 1e-6, lower=1.0, estimate=1.0) is Status.ESTIMATED_OPTIMAL
    )
    psd = cert(psd_within_slack=True)
    assert classify(psd, 1.0, 1e-6, lower=0.0) is Status.PRECISION_LIMIT
    assert classify(psd, 1.0, 1e-6, lower=0.0, rounded_cost=2.0) is Status.NOT_TIGHT
    assert classify(cert(), 1.0, 1e-6, lower=0.0) is Status.SUBOPTIMAL
    assert (
        classify(cert(proven=False, converged=False), 1.0, 1e-6, lower=-np.inf)
        is Status.EIG_IMPRECISE
    )
    assert classify(cert(), 1.0, 1e-6, lower=0.0, levels_left=False) is Status.MAX_RANK
    assert (
        classify(cert(), 1.0, 1e-6, lower=0.0, levels_left=True, can_escape=False)
        is Status.EIG_IMPRECISE
    )
    assert classify(cert(), 1.0, 1e-6, lower=0.0, levels_left=True) is None
    assert interrupted(Status.NOT_TIGHT, out_of_time=True) is Status.TIME_LIMIT
    assert combine_statuses([Status.CERTIFIED] * 2, False) is Status.PRECISION_LIMIT
