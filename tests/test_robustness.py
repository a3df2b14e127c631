"""Issue 17.2, 17.3, 17.5: inputs that ended in opaque errors or were wrongly accepted."""

import numpy as np
import pytest

from conftest import random_problem
from shonan_gtsam import Problem, eigen, initialization, solve
from shonan_gtsam.certificate import certify_rotations


def _wide_weights(seed=5, n=28, d=3):
    """Weights log-uniform over 1e-8 .. 1e8 on a random graph: seed 5 made the spectral
    initialization's Lanczos return no vector (SL, chordal-linear, govindu, RAveSS)."""
    rng = np.random.default_rng(seed)
    rng.integers(5, 40), rng.integers(2, 4)
    problem, _ = random_problem(
        n, int(rng.integers(0, 2 * n)), d, float(rng.choice([0.01, 0.1, 1.0])), seed
    )
    weights = 10 ** rng.uniform(-8, 8, problem.m)
    return Problem.from_arrays(problem.keys[problem.edges], problem.rotations, weights)


@pytest.mark.parametrize("method", ["SL", "chordal-linear", "govindu", "RAveSS"])
def test_weights_over_16_decades_solve(method):
    problem = _wide_weights()
    result = solve(problem, method=method)
    assert result.lower_bound <= result.cost
    if method == "SL":
        # A tree and one cycle that holds a weight ~1e8: the proof's rounding, about
        # u sum(kappa) = 1e-6, exceeds f = 4e-8 (issue 27.2: no longer CERTIFIED at a floor
        # of 1e-14 sum(kappa)); at that floor, asked for explicitly, it certifies.
        assert result.status.name == "PRECISION_LIMIT"
        floor = 1e-14 * float(problem.weights.sum()) / problem.weight_scale
        assert solve(problem, method=method, atol=floor).certified


def test_eigensolver_failure_above_the_dense_limit_says_why(monkeypatch):
    """At the default 1e-10 the Lanczos of these weights fails (the spectral start's looser
    START_TOL converges, and the start is still returned)."""
    monkeypatch.setattr(eigen, "DENSE_EIGEN_LIMIT", 10)
    problem = _wide_weights()
    with pytest.raises(FloatingPointError, match="weights spanning many decades"):
        eigen.lowest_eigenpairs(problem.laplacian(), 3)
    assert np.isfinite(problem.cost(initialization.spectral_init(problem)))


@pytest.mark.parametrize("weight", [1e308, 5e-324, -1.0, 0.0, np.nan])
def test_extreme_weights_are_rejected(weight):
    problem, _ = random_problem(5, 2, 3, 0.1, 0)
    with pytest.raises(ValueError, match=r"weight .* of edge \(0, 1\) must be finite, positive"):
        Problem.from_arrays(
            problem.keys[problem.edges], problem.rotations, np.full(problem.m, weight)
        )


@pytest.mark.parametrize(
    "rtol, atol", [(np.nan, 1e-10), (-1.0, 1e-10), (1e-6, -1.0), (np.inf, 1e-10)]
)
@pytest.mark.parametrize("method", ["SL", "chordal-linear"])
def test_bad_tolerances_are_rejected(rtol, atol, method):
    problem, _ = random_problem(5, 2, 3, 0.1, 0)
    with pytest.raises(ValueError, match="rtol and atol must be finite and >= 0"):
        solve(problem, method=method, rtol=rtol, atol=atol)


def test_ravess_limits():
    problem, _ = random_problem(8, 4, 3, 0.1, 0)
    with pytest.raises(ValueError, match="max_iterations must be >= 1"):
        solve(problem, method="RAveSS", max_iterations=0)
    with pytest.raises(ValueError, match="max_iterations must be an integer >= 0"):
        solve(problem, method="RAveSS", max_iterations=-1)  # SolveOptions.validate
    result = solve(problem, method="RAveSS", time_limit=0.0)  # one iteration, no crash
    assert result.levels[0].iterations == 1


def test_certify_rotations_rejects_non_rotations():
    """Issue 17.3: scaled rotations were certified with a cost below the optimum."""
    problem, truth = random_problem(10, 8, 3, 0.3, 0)
    with pytest.raises(ValueError, match=r"rotations\[0\] is not a rotation"):
        certify_rotations(problem, 0.5 * truth, "user")
    with pytest.raises(ValueError, match=r"shape \(10, 3, 3\)"):
        certify_rotations(problem, truth[:5], "user")
    assert certify_rotations(problem, truth, "user").cost == pytest.approx(problem.cost(truth))


def test_initial_rotations_are_checked():
    problem, truth = random_problem(6, 3, 3, 0.1, 0)
    with pytest.raises(ValueError, match=r"initial rotations\[0\] is not a rotation"):
        solve(problem, method="SL", init=truth * (1 + 1e-3))


def test_dense_methods_refuse_before_allocating(monkeypatch):
    """Issue 17.9, 27.5: BD's dense Z (dn x dn, 720 GB here) is refused above the memory
    budget with a message; the eigensolvers' dense fallback only runs up to
    DENSE_EIGEN_LIMIT (tested above)."""
    n = 100000
    edges = np.stack([np.arange(n - 1), np.arange(1, n)], axis=1)
    problem = Problem.from_arrays(edges, np.broadcast_to(np.eye(3), (n - 1, 3, 3)))
    with pytest.raises(MemoryError, match=r"BD's dense 300000 x 300000 SDP variable Z needs"):
        solve(problem, method="BD")
