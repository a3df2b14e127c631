"""Issues 17 and 27: no false certificate, checked against an independent oracle
(tests/sdp_oracle.py, the SDP relaxation by Clarabel) over graph shapes, noise, weights,
measurements and variants (:data:`VARIANTS`: a heavy leaf edge, a heavy edge on a cycle,
measurements that cancel, a problem whose caller edits its arrays, a second component of
another weight scale), for every method of ``solve``.

The bound is proven for every result, certified or not: lower_bound <= f_SDP (hence
cost - f_SDP <= suboptimality) and lower_bound <= cost; a CERTIFIED result is within the
default tolerance max(1e-6 f, 1e-14 m median(kappa)) of f_SDP. A fast slice runs by default; the
long one is ``-m slow``. SHONAN_ORACLE_EXAMPLES and SHONAN_ORACLE_MAX_N override the long
run's number of graphs and largest n (30; Clarabel takes ~45 s at n = 20 with weights over
16 decades), and SHONAN_ORACLE_LOG names a file that gets one JSON line per (graph, method).
"""

import json
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sdp_oracle import sdp_optimum
from shonan_gtsam import Problem, so, solve
from shonan_gtsam.methods import BASELINES, PRESETS

METHODS = list(PRESETS) + list(BASELINES)
SHAPES = ["tree", "cycle", "complete", "random", "disconnected", "duplicates"]
NOISE = {"none": 0.0, "small": 0.02, "large": 0.5, "pure": None}
WEIGHTS = ["uniform", "log-uniform"]
MEASUREMENTS = ["exact", "almost", "projected"]
#: Issue 27's cases, applied to a problem of the other regimes (:func:`apply_variant`).
VARIANTS = ["none", "heavy-leaf", "heavy-edge", "cancelling", "mutated", "two-scale"]
#: Messages of methods that do not apply to a graph (any other exception fails the test).
NOT_APPLICABLE = ("averages SO(3)", "C-RAveSS needs", "C-RAveSS is derived")
#: Methods with a time limit: kept short, a run that hits it must still hold its bound.
TIMED = set(PRESETS) | {"BD", "RAveSS"}


def _pairs(shape: str, n: int, rng) -> np.ndarray:
    if shape == "tree":
        return np.array([(int(rng.integers(0, k)), k) for k in range(1, n)])
    if shape == "cycle":
        return np.array([(k, (k + 1) % n) for k in range(n)])
    if shape == "complete":
        return np.stack(np.triu_indices(n, 1), axis=1)
    path = [(k, k + 1) for k in range(n - 1)]
    extra = [tuple(rng.choice(n, 2, replace=False)) for _ in range(n)]
    if shape == "random":
        return np.array(path + extra)
    if shape == "disconnected":  # two components and an isolated key (n >= 5)
        half = n // 2
        return np.array(
            [e for e in path + extra if (e[0] < half) == (e[1] < half) and n - 1 not in e]
        )
    return np.array(path + extra + [(j, i) for i, j in path[: n // 2]])  # duplicates


def make_problem(shape, n, d, noise, weights, measurements, seed) -> Problem:
    """A small problem of the given regime; keys 0..n-1 are all kept (isolated ones too)."""
    rng = np.random.default_rng(seed)
    n = max(n, 5) if shape == "disconnected" else n
    edges = _pairs(shape, n, rng)
    truth = so.random_rotations(n, d, rng)
    if NOISE[noise] is None:
        R = so.random_rotations(len(edges), d, rng)
    else:
        xi = NOISE[noise] * rng.standard_normal((len(edges), so.dim(d)))
        from scipy.linalg import expm

        R = (
            np.swapaxes(truth[edges[:, 0]], 1, 2)
            @ truth[edges[:, 1]]
            @ np.array([expm(so.hat(x, d)) for x in xi])
        )
    kappa = np.ones(len(edges)) if weights == "uniform" else 10 ** rng.uniform(-8, 8, len(edges))
    if measurements == "almost":
        R = R * (1 - 3e-7)
    elif measurements == "projected":
        R = R + 1e-2 * rng.standard_normal(R.shape)
    return Problem.from_arrays(
        edges, R, kappa, keys=np.arange(n), project=measurements == "projected"
    )


def apply_variant(problem: Problem, variant: str, seed: int) -> tuple[Problem, Problem]:
    """(problem to solve, problem with the same optimum for the oracle) for a variant:
    ``heavy-leaf`` hangs a new key on key 0 by one edge of kappa 1e4 .. 1e16 (the new key
    matches it exactly: the oracle is the problem without it); ``heavy-edge`` weights the
    first edge of a cycle (the closing edge of the path) 1e4 .. 1e12; ``cancelling`` adds
    parallel measurements between keys 0 and 1 whose Laplacian block sums to exactly 0
    (I and diag(1, -1, -1) and its sign changes in 3D, I and -I in 2D); ``mutated`` is a
    reweighted problem whose caller then edits the weights it passed and the measurements
    it was built from; ``two-scale`` adds a noiseless 5-cycle of weights 1e4 as another
    component."""
    rng = np.random.default_rng(seed)
    n, d, m = problem.n, problem.d, problem.m
    edges, R, w = problem.edges, problem.rotations, problem.weights
    if variant == "heavy-leaf":
        heavy = Problem.from_arrays(
            np.concatenate([edges, [[0, n]]]),
            np.concatenate([R, so.random_rotations(1, d, rng)]),
            np.concatenate([w, [10 ** rng.uniform(4, 16)]]),
            keys=np.arange(n + 1),
        )
        return heavy, problem
    if variant == "heavy-edge":
        w = w.copy()
        w[-1] = 10 ** rng.uniform(4, 12)
        heavy = Problem.from_arrays(edges, R, w, keys=np.arange(n))
        return heavy, heavy
    if variant == "cancelling":
        signs = (
            [np.eye(2), -np.eye(2)]
            if d == 2
            else [np.diag(s) for s in ([1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1])]
        )
        k = len(signs)
        extra = Problem.from_arrays(
            np.concatenate([edges, np.tile([[0, 1]], (k, 1))]),
            np.concatenate([R, signs]),
            np.concatenate([w, np.ones(k)]),
            keys=np.arange(n),
        )
        return extra, extra
    if variant == "mutated":
        weights = w.copy()
        mutated = problem.reweighted(weights)
        weights *= rng.uniform(0, 100, m)
        for array in (mutated.weights, mutated.rotations):
            with pytest.raises(ValueError, match="read-only"):
                array[0] = 2 * array[0]
        return mutated, problem
    if variant == "two-scale":
        cycle = np.array([(k, (k + 1) % 5) for k in range(5)]) + n
        truth = so.random_rotations(5, d, rng)
        Rc = np.swapaxes(truth[cycle[:, 0] - n], 1, 2) @ truth[cycle[:, 1] - n]
        both = Problem.from_arrays(
            np.concatenate([edges, cycle]),
            np.concatenate([R, Rc]),
            np.concatenate([w, np.full(5, 1e4)]),
            keys=np.arange(n + 5),
        )
        return both, both
    return problem, problem


def check_methods(
    problem: Problem, regime: dict, oracle_problem: Problem | None = None
) -> list[dict]:
    """Run every method, check its bound against the oracle (of ``oracle_problem``, a problem
    with the same optimum, by default ``problem``); one record per method run."""
    oracle = sdp_optimum(problem if oracle_problem is None else oracle_problem)
    floor = 1e-14 * problem.m * float(np.median(problem.weights))
    # Clarabel meets Z_ii = I to its feasibility tolerance 1e-10 on L / max|L|: tr(L Z) may
    # be off by that times max|L| d n (weights over 16 decades made f_SDP come out < 0).
    feasibility = 1e-10 * float(problem.laplacian().diagonal().max()) * problem.d * problem.n
    slack = (
        oracle.accuracy
        + feasibility
        + 1e-9 * abs(oracle.primal)
        + 1e-12 * float(problem.weights.sum())
    )
    records = []
    for method in METHODS:
        options = {"time_limit": 5.0} if method in TIMED else {}
        try:
            result = solve(problem, method=method, **options)
        except ValueError as error:
            assert any(text in str(error) for text in NOT_APPLICABLE), (method, error)
            continue
        where = (method, regime, result.summary())
        assert result.lower_bound <= result.cost + slack, where
        assert result.lower_bound <= oracle.primal + slack, where
        assert result.cost - oracle.primal <= result.suboptimality + slack, where
        if result.certified:
            assert result.cost - oracle.primal <= max(1e-6 * result.cost, floor) + slack, where
        records.append(
            dict(regime, method=method, certified=bool(result.certified), status=result.status.name)
        )
    return records


regimes = st.fixed_dictionaries(
    {
        "shape": st.sampled_from(SHAPES),
        "d": st.sampled_from([2, 3]),
        "noise": st.sampled_from(list(NOISE)),
        "weights": st.sampled_from(WEIGHTS),
        "measurements": st.sampled_from(MEASUREMENTS),
        "variant": st.sampled_from(VARIANTS),
        "seed": st.integers(0, 2**31),
    }
)


def _run(regime: dict, n: int) -> None:
    variant = regime["variant"]
    base = make_problem(n=n, **{k: v for k, v in regime.items() if k != "variant"})
    problem, oracle_problem = apply_variant(base, variant, regime["seed"])
    records = check_methods(problem, dict(regime, n=n), oracle_problem)
    log = os.environ.get("SHONAN_ORACLE_LOG")
    if log:
        with open(log, "a") as out:
            out.writelines(json.dumps(r) + "\n" for r in records)


@settings(max_examples=3, deadline=None, suppress_health_check=list(HealthCheck))
@given(regime=regimes, n=st.integers(4, 7))
def test_no_false_certificate_fast(regime, n):
    _run(regime, n)


@pytest.mark.slow
@settings(
    max_examples=int(os.environ.get("SHONAN_ORACLE_EXAMPLES", 100)),
    deadline=None,
    suppress_health_check=list(HealthCheck),
)
@given(regime=regimes, n=st.integers(3, int(os.environ.get("SHONAN_ORACLE_MAX_N", 30))))
def test_no_false_certificate_wide(regime, n):
    _run(regime, n)


@pytest.mark.parametrize("variant", VARIANTS[1:])
def test_every_variant_holds(variant):
    """Issue 27's cases, one each, in the default run."""
    _run(
        dict(
            shape="random",
            d=3,
            noise="small",
            weights="uniform",
            measurements="exact",
            variant=variant,
            seed=3,
        ),
        6,
    )


@pytest.mark.parametrize("shape", SHAPES)
def test_every_shape_builds(shape):
    problem = make_problem(shape, 8, 3, "small", "uniform", "exact", 0)
    assert problem.n == 8 and problem.m > 0


#: Cases the wide slice found, kept: RAveSS's dual matrix had a negative mean diagonal, and
#: the shift search grew a positive shift until it overflowed ("non-finite entry in A").
FOUND = [
    (
        dict(
            shape="random",
            d=3,
            noise="pure",
            weights="log-uniform",
            measurements="exact",
            variant="cancelling",
            seed=19540469,
        ),
        3,
    )
]


@pytest.mark.parametrize("regime, n", FOUND)
def test_cases_the_wide_slice_found(regime, n):
    _run(regime, n)
