"""Issue 27.5: the factorizations of the levels (native and GTSAM backends, Woodbury) and
BD's dense Z stay within ``memory_budget``, predicted by the symbolic analyses."""

from dataclasses import replace

import numpy as np
import pytest

from shonan_gtsam import build_graph, factorization, native, so, solve, synthetic
from shonan_gtsam.baselines.bcd import solve_bcd
from shonan_gtsam.factors import KarcherMeanPrior
from shonan_gtsam.graph import son_to_values
from shonan_gtsam.lm import LMSettings, levenberg_marquardt


def _slam(p: int = 5):
    """A SLAM-like graph whose levels the native "auto" factors (pcg_plan), and a start."""
    problem, _ = synthetic.slam_graph(300, 3, seed=1)
    return problem, so.random_rotations(problem.n, p, np.random.default_rng(2))


def test_the_level_system_outgrows_the_certificate():
    """Blocks of p(p-1)/2 per node: at p = d = 3 the level shares the certificate's
    analysis; from p = 4 on it needs more than the whole direct path."""
    problem, _ = _slam()
    analysis = problem.cholesky_analysis()
    sizes = [native.level_solver(problem, p).solve_bytes for p in (3, 4, 5)]
    assert sizes[0] == analysis.factorization_bytes
    assert factorization.direct_bytes(analysis) < sizes[1] < sizes[2]


@pytest.mark.parametrize("linear_solver, karcher", [("cholesky", None), ("woodbury", 1.0)])
def test_an_explicit_factorization_over_the_budget_raises(linear_solver, karcher):
    problem, Q = _slam()
    solver = native.level_solver(problem, 5)
    solver.set_prior(Q, karcher or 0.0)
    needed = int(solver.solve_bytes)
    settings = LMSettings(linear_solver=linear_solver, memory_budget=needed - 1)
    with pytest.raises(
        MemoryError,
        match=rf"level-5 system .*{needed} bytes.*"
        rf"{needed - 1} bytes.*linear_solver='pcg'",
    ):
        native.optimize(problem, Q, settings, karcher=karcher)
    Q_opt, _ = native.optimize(problem, Q, replace(settings, memory_budget=needed), karcher=karcher)
    assert problem.cost(Q_opt[:, :, :3]) < problem.cost(Q[:, :, :3])


def test_woodbury_counts_its_dense_blocks():
    problem, Q = _slam()
    solver = native.level_solver(problem, 5)
    solver.set_prior(Q, 0.0)
    plain = solver.solve_bytes
    solver.set_prior(Q, 1.0)
    assert solver.solve_bytes == plain + 6 * 8 * problem.n * 10 * 11


def test_auto_steps_by_pcg_where_the_factorization_does_not_fit():
    problem, Q = _slam()
    solver = native.level_solver(problem, 5)
    needed = solver.solve_bytes
    assert native.pcg_plan(solver, "auto") == (0, None)  # within the budget: factors
    assert native.within_budget(solver, "auto", needed) == "auto"
    assert native.within_budget(solver, "auto", needed - 1) == "pcg"
    assert native.within_budget(solver, "pcg", 1.0) == "pcg"
    tight, _ = native.optimize(
        problem, Q, LMSettings(linear_solver="auto", memory_budget=needed - 1)
    )
    pcg, _ = native.optimize(problem, Q, LMSettings(linear_solver="pcg"))
    np.testing.assert_array_equal(tight, pcg)


def test_a_default_solve_is_unchanged_by_the_guards(monkeypatch):
    problem, _ = _slam()
    guarded = solve(problem, method="SA")
    monkeypatch.setattr(
        native, "within_budget", lambda solver, linear_solver, budget: linear_solver
    )
    unguarded = solve(problem, method="SA")
    assert guarded.certified and guarded.cost == unguarded.cost
    np.testing.assert_array_equal(guarded.rotations, unguarded.rotations)


def test_solve_holds_the_levels_to_its_memory_budget():
    problem, _ = _slam()
    needed = int(native.level_solver(problem, 5).solve_bytes)
    with pytest.raises(MemoryError, match="level-5 system"):
        solve(problem, method="S5", linear_solver="cholesky", memory_budget=needed - 1)


@pytest.mark.parametrize(
    "linear_solver, what",
    [("cholesky", "GTSAM's multifrontal Cholesky"), ("woodbury", "Woodbury's sparse part")],
)
def test_the_gtsam_backends_factorizations_respect_the_budget(linear_solver, what):
    problem, Q = _slam(p=4)
    graph = build_graph(problem, 4)
    graph.add(KarcherMeanPrior(problem.keys, Q, 1.0))
    initial = son_to_values(problem.keys, Q)
    with pytest.raises(MemoryError, match=rf"{what}.*memory budget of 100 kB"):
        levenberg_marquardt(
            graph,
            initial,
            LMSettings(linear_solver=linear_solver, memory_budget=1e5, max_iterations=2),
        )
    _, iterations, _ = levenberg_marquardt(
        graph, initial, LMSettings(linear_solver=linear_solver, max_iterations=2)
    )
    assert iterations == 2


def test_bd_refuses_a_dense_Z_over_the_budget():
    problem, _ = synthetic.random_graph(30, 60, 0.1, seed=3)
    Z = 8 * 90**2
    with pytest.raises(MemoryError, match=rf"BD's dense 90 x 90 SDP variable .*{Z} bytes"):
        solve_bcd(problem, memory_budget=Z - 1)
    assert solve_bcd(problem, memory_budget=1e9).certified
