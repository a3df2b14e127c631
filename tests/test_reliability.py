"""Issue 27, items 1-3 and 6: a certificate cannot be made false by editing a problem's
arrays, by one heavy edge, by components that each meet their own tolerance but not the
total's, or by a time limit."""

import dataclasses

import gtsam
import numpy as np
import pytest

from conftest import bundled, local
from shonan_gtsam import Problem, so, solve, synthetic
from shonan_gtsam.certificate import certify_rotations
from shonan_gtsam.methods import BASELINES, PRESETS

#: Methods with a time limit, kept short (a run that hits it must still hold its bound).
TIMED = set(PRESETS) | {"BD", "RAveSS"}


def _problem(n=12, m=30, sigma=0.3, seed=0) -> Problem:
    return synthetic.random_graph(n, m, sigma, seed=seed)[0]


# ----------------------------------------------------------------------------- item 1
def test_reweighted_copies_the_callers_weights():
    """Issue 27.1: editing w after reweighted(w) made a CERTIFIED bound 295.90 > f* = 2.3992."""
    problem, _ = synthetic.random_graph(6, 10, 0.5, seed=0)
    w = np.ones(problem.m)
    q = problem.reweighted(w)
    w[0] = 50.0
    assert q.weights[0] == 1.0
    R = solve(q).rotations
    certified = certify_rotations(q, R, "SL")
    optimum = solve(
        Problem.from_arrays(
            problem.edges, problem.rotations, np.ones(problem.m), keys=problem.keys
        ),
        method="SA",
    )
    assert certified.certified
    assert certified.lower_bound <= optimum.cost + 1e-12


@pytest.mark.parametrize("make", ["from_arrays", "reweighted", "subproblem", "replace"])
def test_every_array_of_a_problem_is_read_only(make):
    problem = _problem()
    problem = {
        "from_arrays": lambda: problem,
        "reweighted": lambda: problem.reweighted(np.full(problem.m, 2.0)),
        "subproblem": lambda: problem.subproblem(np.arange(problem.n)),
        "replace": lambda: dataclasses.replace(problem, weights=np.ones(problem.m)),
    }[make]()
    L = problem.laplacian()
    for array in (
        problem.edges,
        problem.rotations,
        problem.weights,
        problem.keys,
        problem.rotations.reshape(-1),
        L.data,
        L.indices,
        L.indptr,
    ):
        with pytest.raises(ValueError, match="read-only"):
            array[0] = array[0]


def test_a_problem_does_not_view_the_callers_arrays():
    edges = np.array([[0, 1], [1, 2], [2, 0]])
    R = so.random_rotations(3, 3, np.random.default_rng(0))
    w = np.ones(3)
    problem = Problem.from_arrays(edges, R, w)
    w[0], R[0] = 7.0, np.eye(3)
    assert problem.weights[0] == 1.0 and not np.array_equal(problem.rotations[0], np.eye(3))


@pytest.mark.parametrize("weight", [0.0, -1.0, np.nan, np.inf, 1e300])
def test_reweighted_rejects_weights_outside_the_range(weight):
    """Issue 27.12: certify_rotations accepted zero or negative weights from reweighted."""
    problem = _problem()
    w = np.ones(problem.m)
    w[3] = weight
    with pytest.raises(ValueError, match="must be finite, positive"):
        problem.reweighted(w)


# ----------------------------------------------------------------------------- item 2
def _with_leaf(problem: Problem, kappa: float, seed=0) -> Problem:
    """``problem`` plus a new key hanging on key 0 by one edge of weight kappa: the new key
    can match it exactly, so the optimum is the problem's own."""
    R = so.random_rotations(1, problem.d, np.random.default_rng(seed))
    return Problem.from_arrays(
        np.concatenate([problem.edges, [[0, problem.n]]]),
        np.concatenate([problem.rotations, R]),
        np.concatenate([problem.weights, [kappa]]),
        keys=np.arange(problem.n + 1),
    )


def _with_heavy_edge(problem: Problem, kappa: float, k=5) -> Problem:
    """``problem`` with edge k (on a cycle of the graph) weighted kappa."""
    w = problem.weights.copy()
    w[k] = kappa
    return Problem.from_arrays(problem.edges, problem.rotations, w, keys=problem.keys)


def _run(problem: Problem, method: str):
    options = {"time_limit": 2.0} if method in TIMED else {}
    try:
        return solve(problem, method=method, **options)
    except ValueError as error:  # C-RAveSS on unequal weights
        assert "C-RAveSS needs" in str(error)
        return None


KAPPAS = [1.0, 1e4, 1e8, 1e12, 3e15, 1e16]


def _check(result, problem: Problem, optimum: float, method, kappa) -> None:
    """The bound holds, and CERTIFIED means within the default tolerance of the optimum,
    its floor 1e-14 m median(kappa) (the other weights') and not one that follows kappa."""
    where = (method, kappa, result.summary())
    assert result.lower_bound <= optimum * (1 + 1e-12), where
    if result.certified:
        floor = 1e-14 * problem.m * float(np.median(problem.weights))
        assert result.cost - optimum <= max(1e-6 * result.cost, floor), where


@pytest.mark.parametrize("seed", [1])
@pytest.mark.parametrize("kappa", KAPPAS)
def test_a_heavy_leaf_edge_neither_loosens_nor_blocks_the_certificate(kappa, seed):
    """Issue 27.2: a leaf edge of kappa = 3e15 gave SL CERTIFIED 0.3 % above f* (lower bound
    -11.9), 1e16 l1-weiszfeld CERTIFIED 29 % above: the floor atol sum(kappa) and LM's stop
    1e-15 sum(kappa) followed the one heavy weight. f* is the problem's without the leaf."""
    base = _problem(30, 80, 0.1, seed)
    optimum = solve(base, method="SA").cost
    problem = _with_leaf(base, kappa, seed)
    for method in list(PRESETS) + list(BASELINES):
        result = _run(problem, method)
        if result is not None:
            _check(result, problem, optimum, method, kappa)
    sl = solve(problem)
    assert sl.certified and sl.p == problem.d, (kappa, sl.summary())
    assert sl.cost - optimum <= 1e-6 * optimum


@pytest.mark.parametrize("kappa", [1e8, 1e12, 3e15, 1e16])
def test_a_heavy_edge_in_a_cycle_is_never_a_false_certificate(kappa):
    """The heavy edge inside the graph: its rounding (about u kappa) enters every proof, so
    past ~1e8 times the other weights the answer is PRECISION_LIMIT, at rank d, promptly
    (the staircase climbed to p = 22 for minutes)."""
    problem = _with_heavy_edge(_problem(30, 80, 0.1, 1), kappa)
    best = solve(problem, method="SA")
    for method in list(PRESETS) + list(BASELINES):
        result = _run(problem, method)
        if result is not None:
            _check(result, problem, best.cost, method, kappa)
    sl = solve(problem)
    assert sl.p == problem.d and sl.status.name in ("CERTIFIED", "PRECISION_LIMIT")
    assert sl.cost - best.cost <= 1e-9 * best.cost


@pytest.mark.parametrize("sigma", [1e-3, 1e-6, 1e-8])
def test_a_tight_gauge_prior_keeps_the_certificate(sigma):
    """Issue 27.2 on a GTSAM graph: smallGrid3D + PriorFactorPose3(Sigma(6, 1e-8)) was
    "certified" by BD 3.3 % above f*. The prior hangs from the world key alone: f* is the
    graph's without it, and the certificate is proven as tightly as without it."""
    graph, _ = gtsam.readG2o(bundled("pose3example-grid"), True)
    optimum = solve(Problem.from_graph(graph), method="SA")
    graph.add(gtsam.PriorFactorPose3(0, gtsam.Pose3(), gtsam.noiseModel.Isotropic.Sigma(6, sigma)))
    problem = Problem.from_graph(graph)
    for method in ("SL", "SA", "BD", "l1-weiszfeld", "chordal-linear"):
        _check(_run(problem, method), problem, optimum.cost, method, sigma)
    sl = solve(problem)
    assert sl.certified and sl.relative_suboptimality <= 1e-6
    assert sl.p == 3 and np.allclose(sl.values().atRot3(0).matrix(), np.eye(3), atol=1e-12)


def test_pendant_trees_are_matched_exactly_from_the_core():
    """solve() runs on Problem.proof_core and extends it along the pendant trees (a chain
    of 5 keys with a heavy edge hanging from key 0): the cost is the core's, every pendant
    edge's residual is 0, and the staircase never meets the heavy weight (cubicle with a
    Sigma(6, 1e-8) prior climbed to p = 7 for 150 s; now 0.7 s, certified)."""
    base = _problem(30, 80, 0.1, 1)
    R = so.random_rotations(5, 3, np.random.default_rng(0))
    chain = np.array([[0, 30], [30, 31], [32, 31], [32, 33], [33, 34]])
    problem = Problem.from_arrays(
        np.concatenate([base.edges, chain]),
        np.concatenate([base.rotations, R]),
        np.concatenate([base.weights, [1e16, 1, 1, 1, 1]]),
        keys=np.arange(35),
    )
    indices, core = problem.proof_core
    assert indices.max() < 30  # the chain (and any leaf of the graph) left out
    core_result = solve(core)
    full = problem.from_core(core_result.rotations)
    assert np.array_equal(full[indices], core_result.rotations) and np.isfinite(full).all()
    i, j = chain.T
    assert np.abs(full[j] - full[i] @ R).max() < 1e-14
    result = solve(problem)
    assert result.certified and result.p == 3
    assert result.cost == pytest.approx(core_result.cost, rel=1e-12)


@pytest.mark.parametrize("name", ["smallGrid3D", "tinyGrid3D"])
def test_a_heavy_prior_on_a_shared_graph_keeps_its_optimum(name):
    """The shared graphs with a prior of kappa 1 .. 1e16 on their first key: f* is the
    graph's own, and SL certifies it at the default tolerance whatever the prior's weight."""
    base = Problem.from_g2o(local(name))
    optimum = solve(base).cost
    first = int(base.keys[0])
    for kappa in (1.0, 1e8, 1e16):
        problem = Problem.from_arrays(
            np.concatenate([base.keys[base.edges], [[first, -1]]]),
            np.concatenate([base.rotations, so.random_rotations(1, 3, np.random.default_rng(0))]),
            np.concatenate([base.weights, [kappa]]),
            keys=np.append(base.keys, -1),
        )
        result = solve(problem)
        assert result.certified, (name, kappa, result.summary())
        assert abs(result.cost - optimum) <= 1e-6 * optimum
        assert result.lower_bound <= optimum * (1 + 1e-12)


def test_the_absolute_floor_ignores_one_heavy_weight():
    problem = _problem(30, 80, 0.1, 1)
    assert _with_leaf(problem, 1e16).weight_scale == pytest.approx(problem.weight_scale, rel=0.05)


# ----------------------------------------------------------------------------- item 3
def _two_components() -> Problem:
    """A nearly noiseless component of weights 1e4 (certified at its absolute floor
    1e-14 m 1e4) and another of weights 1 (certified at 1e-6 of its f)."""
    a = synthetic.random_graph(20, 60, 1e-7, seed=1)[0]
    b = synthetic.random_graph(50, 200, 1e-4, seed=2)[0]
    return Problem.from_arrays(
        np.concatenate([a.edges, b.edges + a.n]),
        np.concatenate([a.rotations, b.rotations]),
        np.concatenate([np.full(a.m, 1e4), np.ones(b.m)]),
        keys=np.arange(a.n + b.n),
    )


def test_components_are_judged_on_the_total():
    """Issue 27.3: each component met its own tolerance, their sum not the problem's: it
    said CERTIFIED."""
    result = solve(_two_components())
    assert all(part.certified for part in result.components)
    assert result.suboptimality > result.tolerance
    assert not result.certified and result.status.name == "PRECISION_LIMIT"


@pytest.mark.parametrize("method", ["SL", "BD", "chordal-linear"])
def test_a_certified_disconnected_result_meets_its_tolerance(method):
    problem = _two_components()
    result = solve(dataclasses.replace(problem, weights=np.ones(problem.m)), method=method)
    assert len(result.components) == 2
    assert result.certified == (result.suboptimality <= result.tolerance)


# ----------------------------------------------------------------------------- item 6
def test_the_staircase_stops_inside_lm_at_its_time_limit():
    """Issue 27.6: SL from a random start with time_limit=1 ran 13.8 s (the limit was
    checked only between levels). LM now stops at the deadline, the last point's bound is
    still proven (at the Gershgorin shift: no eigenpair, no escape follows), and the status
    says TIME_LIMIT."""
    problem = synthetic.random_graph(300, 3000, 0.3, seed=0)[0]
    result = solve(problem, init="random", time_limit=0.0, seed=0)
    assert result.status.name == "TIME_LIMIT" and not result.certified
    assert result.lower_bound <= result.cost
    assert len(result.levels) == 1 and result.levels[0].iterations == 0
    assert np.isnan(result.lambda_min)
    assert solve(problem, init="random", seed=0, time_limit=60).certified


def test_one_time_limit_serves_every_component(monkeypatch):
    """Each connected component got the whole time limit afresh (k components: k times the
    limit); now every component's staircase runs to the one deadline of the call, and a
    timed baseline gets the time left."""
    from shonan_gtsam import methods
    from shonan_gtsam.baselines import bcd

    a = synthetic.random_graph(30, 90, 0.1, seed=0)[0]
    b = synthetic.random_graph(20, 60, 0.1, seed=1)[0]
    problem = Problem.from_arrays(
        np.concatenate([a.edges, b.edges + a.n]),
        np.concatenate([a.rotations, b.rotations]),
        keys=np.arange(a.n + b.n),
    )
    deadlines, run = [], methods._initialize_and_run

    def recording(*args):
        deadlines.append(args[-1])
        return run(*args)

    monkeypatch.setattr(methods, "_initialize_and_run", recording)
    result = solve(problem, time_limit=30.0)
    assert len(result.components) == 2 and len(set(deadlines)) == 1
    limits, bd = [], bcd.solve_bcd

    def timed(problem, **options):
        limits.append(options["time_limit"])
        return bd(problem, **options)

    monkeypatch.setattr(bcd, "solve_bcd", timed)  # METHODS["BD"] names it, imported per call
    solve(problem, method="BD", time_limit=30.0)
    assert len(limits) == 2 and limits[1] < limits[0] <= 30.0


def test_past_its_deadline_a_certificate_is_the_trivial_one():
    """No ordering, factorization or eigenpair once the deadline has passed: f* >= 0 is the
    bound proven (a time limit of 0 on 10^5 poses took 9 s in two factorizations)."""
    import time

    from shonan_gtsam.certificate import certify

    problem = synthetic.random_graph(300, 3000, 0.3, seed=0)[0]
    R = so.random_rotations(problem.n, 3, np.random.default_rng(0))
    certificate = certify(problem, R, slack=1e-6, deadline=time.perf_counter())
    assert certificate.bound == 0.0 and np.isnan(certificate.lambda_min)
    assert certificate.trace == pytest.approx(problem.cost(R))
    result = solve(problem, time_limit=0.0)
    assert result.status.name == "TIME_LIMIT" and result.lower_bound == 0.0
