"""The native level solver (shonan_gtsam.native, cpp/level_solver.hpp) against GTSAM.

Oracles: GTSAM's linearization of our ShonanFactor / KarcherMeanPrior graph (its Hessian
(A^T A, A^T b)), factors.second_order_blocks, Problem.cost, gtsam.SOn.retract, dense numpy
solves, and the GTSAM backend's certified optimum.
"""

import gtsam
import numpy as np
import pytest
import scipy.linalg

import shonan_gtsam as sg
from conftest import local, random_problem
from shonan_gtsam import _core, native, so
from shonan_gtsam.factors import KarcherMeanPrior, build_graph, second_order_blocks
from shonan_gtsam.graph import son_to_values
from shonan_gtsam.result import IterationRecord
from shonan_gtsam.staircase import StaircaseOptions

LEVELS = [(d, p) for d in (2, 3) for p in range(d, 7)]


def symmetric(lower) -> np.ndarray:
    """The dense symmetric matrix of a sparse lower triangle."""
    L = lower.toarray()
    return L + L.T - np.diag(np.diag(L))


def level(d: int, p: int, seed: int = 1):
    problem, _ = random_problem(n=12, extra=15, d=d, noise=0.2, seed=seed)
    Q = so.random_rotations(problem.n, p, np.random.default_rng(seed))
    return (
        problem,
        Q,
        _core.LevelSolver(problem.edges, problem.rotations, problem.weights, problem.n, p),
    )


def gtsam_system(graph, keys, Q):
    """GTSAM's (A^T A, A^T b) of the graph linearized at Q (keys sorted = index order)."""
    return graph.linearize(son_to_values(keys, Q)).hessian()


@pytest.mark.parametrize("d, p", LEVELS)
def test_gauss_newton_system_equals_gtsams_linearization(d, p):
    problem, Q, solver = level(d, p)
    H, g = gtsam_system(build_graph(problem, p), problem.keys, Q)
    solver.linearize(Q, False)
    scale = np.abs(H).max()
    assert np.abs(symmetric(solver.hessian()) - H).max() <= 1e-12 * scale
    assert np.abs(solver.gradient() - g).max() <= 1e-12 * np.abs(g).max()


@pytest.mark.parametrize("d, p", LEVELS)
def test_newton_system_adds_the_second_order_blocks(d, p):
    problem, Q, solver = level(d, p, seed=2)
    H, _ = gtsam_system(build_graph(problem, p), problem.keys, Q)
    expected = H + scipy.linalg.block_diag(*second_order_blocks(problem, Q))
    solver.linearize(Q, True)
    assert np.abs(symmetric(solver.hessian()) - expected).max() <= 1e-12 * np.abs(H).max()


def test_system_on_a_shared_graph_equals_gtsams():
    problem = sg.Problem.from_g2o(local("smallGrid3D"))
    p = 4
    Q = so.random_rotations(problem.n, p, np.random.default_rng(3))
    H, g = gtsam_system(build_graph(problem, p), problem.keys, Q)
    solver = native.level_solver(problem, p)
    solver.linearize(Q, False)
    assert np.abs(symmetric(solver.hessian()) - H).max() <= 1e-12 * np.abs(H).max()
    assert np.abs(solver.gradient() - g).max() <= 1e-12 * np.abs(g).max()


@pytest.mark.parametrize("d, p", [(2, 3), (3, 3), (3, 5)])
def test_karcher_prior_system_and_woodbury_step(d, p):
    problem, Q, solver = level(d, p, seed=3)
    beta, lam = 2.0, 1e-2
    solver.set_prior(Q, beta)
    X = _core.cayley_retract(
        Q, 0.1 * np.random.default_rng(4).standard_normal((problem.n, so.dim(p)))
    )
    graph = build_graph(problem, p)
    graph.add(KarcherMeanPrior(problem.keys, Q, beta))
    H, g = gtsam_system(graph, problem.keys, X)
    solver.linearize(X, False)
    U = solver.prior_factor()
    full = symmetric(solver.hessian()) + U @ U.T
    assert np.abs(full - H).max() <= 1e-12 * np.abs(H).max()
    assert np.abs(solver.gradient() - g).max() <= 1e-12 * np.abs(g).max()
    assert solver.cost(X) == pytest.approx(
        2 * graph.error(son_to_values(problem.keys, X)), rel=1e-12
    )
    step = solver.solve(lam)
    expected = np.linalg.solve(H + lam * np.eye(len(H)), g)
    np.testing.assert_allclose(step.ravel(), expected, rtol=0, atol=1e-9 * np.abs(expected).max())


@pytest.mark.parametrize("d, p", [(2, 2), (3, 4)])
def test_step_solves_the_damped_system(d, p):
    problem, Q, solver = level(d, p, seed=5)
    solver.linearize(Q, False)
    H, g, lam = symmetric(solver.hessian()), solver.gradient(), 1e-3
    step = solver.solve(lam)
    assert step.shape == (problem.n, so.dim(p))
    np.testing.assert_allclose(
        step.ravel(), np.linalg.solve(H + lam * np.eye(len(H)), g), rtol=1e-8, atol=1e-10
    )


@pytest.mark.parametrize("d, p", [(2, 2), (2, 4), (3, 3), (3, 5)])
@pytest.mark.parametrize("beta", [0.0, 2.0])
def test_pcg_step_equals_the_factored_step(d, p, beta):
    problem, Q, solver = level(d, p, seed=8)
    solver.set_prior(Q, beta)
    X = _core.cayley_retract(
        Q, 0.1 * np.random.default_rng(9).standard_normal((problem.n, so.dim(p)))
    )
    solver.linearize(X, False)
    lam = 1e-3
    factored = solver.solve(lam)
    status, step, iterations = solver.solve_pcg(lam, 1e-12, 500)
    assert status == "converged" and 1 <= iterations <= 500
    np.testing.assert_allclose(step, factored, rtol=0, atol=1e-9 * np.abs(factored).max())
    status, partial, iterations = solver.solve_pcg(lam, 1e-12, 1)
    assert status == "not converged" and iterations == 1 and partial.shape == step.shape


def test_pcg_finds_an_indefinite_newton_system():
    problem, Q, solver = level(3, 5, seed=6)
    solver.linearize(Q, True)
    assert solver.solve(1e-8) is None
    assert solver.solve_pcg(1e-8, 1e-10, 500)[:2] == ("indefinite", None)
    assert solver.solve_pcg(1e6, 1e-10, 500)[0] == "converged"
    with pytest.raises(ValueError):
        solver.solve_pcg(1.0, 0.0, 10)


def test_auto_linear_solver_iterates_on_dense_graphs_only():
    """The policy: PCG where one factorization costs more than PCG's iteration cap (a random
    graph of degree 10), the factorization on SLAM-like graphs; every choice certifies the
    same optimum."""
    from shonan_gtsam import synthetic

    def solver(problem, p=3):
        return _core.LevelSolver(problem.edges, problem.rotations, problem.weights, problem.n, p)

    dense, _ = synthetic.random_graph(1500, 7500, 0.05, seed=1)
    slam, _ = synthetic.slam_graph(30000, 3)
    cap, preconditioner = native.pcg_plan(solver(dense), "auto")
    assert cap >= native.PCG_MIN_ITERATIONS and preconditioner is None
    assert native.pcg_plan(solver(slam), "auto") == (0, None)
    assert native.pcg_plan(solver(dense), "cholesky") == (0, None)
    assert native.pcg_plan(solver(slam), "pcg") == (native.PCG_MAX_ITERATIONS, None)
    reference = sg.solve(dense, linear_solver="cholesky")
    assert reference.certified
    for linear_solver in ("auto", "pcg"):
        result = sg.solve(dense, linear_solver=linear_solver)
        assert result.certified
        assert result.cost == pytest.approx(reference.cost, rel=1e-9)


def test_indefinite_newton_system_gives_no_step():
    """Far from a minimum the second-order blocks make H indefinite: no step, LM raises
    lambda (as GTSAM's Cholesky throws in the other backend)."""
    problem, Q, solver = level(3, 5, seed=6)
    solver.linearize(Q, True)
    H = symmetric(solver.hessian())
    lam = 1e-8
    assert np.linalg.eigvalsh(H + lam * np.eye(len(H)))[0] < 0
    assert solver.solve(lam) is None
    assert solver.solve(1e6) is not None


@pytest.mark.parametrize("d, p", LEVELS)
def test_cost_equals_problem_cost(d, p):
    problem, Q, solver = level(d, p, seed=7)
    assert solver.cost(Q) == pytest.approx(problem.cost(Q[:, :, :d]), rel=1e-13)


@pytest.mark.parametrize("p", [2, 3, 4, 5, 6])
def test_retraction_equals_gtsam_son_retract(p):
    rng = np.random.default_rng(p)
    Q = so.random_rotations(9, p, rng)
    xi = rng.standard_normal((9, so.dim(p)))
    expected = np.array([gtsam.SOn.FromMatrix(Qk).retract(x).matrix() for Qk, x in zip(Q, xi)])
    np.testing.assert_allclose(_core.cayley_retract(Q, xi), expected, rtol=0, atol=1e-14)


def test_invalid_arguments_raise():
    problem, Q, solver = level(3, 4)
    edges, R, kappa, n = problem.edges, problem.rotations, problem.weights, problem.n
    bad_edges = edges.copy()
    bad_edges[3, 1] = n
    with pytest.raises(IndexError, match="outside 0..n-1"):
        _core.LevelSolver(bad_edges, R, kappa, n, 4)
    bad_edges[3] = [2, 2]
    with pytest.raises(ValueError, match="self-loop"):
        _core.LevelSolver(bad_edges, R, kappa, n, 4)
    bad_R = R.copy()
    bad_R[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="not finite"):
        _core.LevelSolver(edges, bad_R, kappa, n, 4)
    with pytest.raises(ValueError, match="finite and positive"):
        _core.LevelSolver(edges, R, -kappa, n, 4)
    with pytest.raises(ValueError, match="at least d"):
        _core.LevelSolver(edges, R, kappa, n, 2)
    with pytest.raises(ValueError, match="2 <= p"):
        _core.LevelSolver(edges, R[:, :1, :1].copy(), kappa, n, 1)
    with pytest.raises(ValueError, match="n >= 1"):
        _core.LevelSolver(edges, R, kappa, 0, 4)
    with pytest.raises(ValueError, match="shape"):
        _core.LevelSolver(edges, R[1:], kappa, n, 4)
    with pytest.raises(ValueError, match="shape"):
        _core.LevelSolver(edges[:, :1].copy(), R, kappa, n, 4)
    with pytest.raises(RuntimeError, match="before linearize"):
        solver.solve(1.0)
    with pytest.raises(ValueError, match="shape"):
        solver.linearize(Q[:, :3, :3], False)
    with pytest.raises(ValueError, match="shape"):
        solver.cost(Q[1:])
    bad_Q = Q.copy()
    bad_Q[0, 1, 1] = np.inf
    with pytest.raises(ValueError, match="not finite"):
        solver.linearize(bad_Q, False)
    solver.linearize(Q, False)
    with pytest.raises(ValueError, match="lambda"):
        solver.solve(np.nan)
    with pytest.raises(ValueError, match="beta"):
        solver.set_prior(Q, -1.0)
    with pytest.raises(ValueError, match="shape"):
        _core.cayley_retract(Q, np.zeros((n, 5)))
    with pytest.raises(ValueError, match="not finite"):
        _core.cayley_retract(Q, np.full((n, so.dim(4)), np.nan))


def test_backend_option_is_checked():
    with pytest.raises(ValueError, match="backend"):
        StaircaseOptions(p_min=3, p_max=3, backend="eigen")
    problem, _ = random_problem(n=10, extra=5, d=3, noise=0.1, seed=0)
    for backend in ("native", "gtsam"):
        with pytest.raises(ValueError, match="linear_solver must be"):
            sg.solve(problem, linear_solver="qr", backend=backend)
    with pytest.raises(ValueError, match="backend"):
        sg.solve(problem, method="BD", backend="native")


def same_certified_optimum(problem, **options):
    results = {b: sg.solve(problem, backend=b, **options) for b in ("native", "gtsam")}
    for result in results.values():
        assert result.certified, result.summary()
    assert results["native"].cost == pytest.approx(results["gtsam"].cost, rel=1e-9)
    return results


@pytest.mark.parametrize("d, p", LEVELS)
def test_backends_reach_the_same_certified_optimum(d, p):
    problem, _ = random_problem(n=40, extra=60, d=d, noise=0.3, seed=10 * d + p)
    same_certified_optimum(problem, p_min=p, init="random", seed=p)


@pytest.mark.parametrize("name", ["smallGrid3D", "intel", "sphere2500"])
def test_backends_agree_on_shared_graphs(name):
    same_certified_optimum(sg.Problem.from_g2o(local(name)))


@pytest.mark.parametrize("seed", [0, 1])
def test_karcher_sk_on_both_backends(seed):
    problem, _ = random_problem(n=25, extra=30, d=3, noise=0.15, seed=seed)
    results = same_certified_optimum(problem, method="SK")
    plain = sg.solve(problem, method="SA")
    assert results["native"].cost == pytest.approx(plain.cost, rel=1e-6)


def test_on_iteration_reports_every_step_alike_on_both_backends():
    problem, _ = random_problem(n=30, extra=40, d=3, noise=0.3, seed=2)
    records = {}
    for backend in ("native", "gtsam"):
        records[backend] = []
        result = sg.solve(
            problem, backend=backend, init="random", seed=1, on_iteration=records[backend].append
        )
    native_records, gtsam_records = records["native"], records["gtsam"]
    assert (
        len(native_records)
        == len(gtsam_records)
        >= sum(r.iterations for r in result.levels) - len(result.levels)
    )
    for mine, theirs in zip(native_records, gtsam_records):
        assert isinstance(mine, IterationRecord)
        assert mine.cost == pytest.approx(theirs.cost, rel=1e-9)
        assert mine.decrease > 0 and mine.seconds >= 0
        # Steps that gain more than rounding noise are taken alike; at the floor of
        # double precision (decrease ~ 1e-15 f) whether a trial step "lowers" the error is
        # decided by the last bits of two different factorizations, so lambda may differ.
        if theirs.decrease > 1e-10 * theirs.cost:
            assert (mine.p, mine.iteration, mine.lam) == (theirs.p, theirs.iteration, theirs.lam)
    first = [r for r in native_records if r.p == result.levels[0].p]
    for before, after in zip(first, first[1:]):
        assert after.cost == pytest.approx(before.cost - after.decrease, rel=1e-12)


def test_native_path_builds_no_gtsam_objects(monkeypatch):
    import shonan_gtsam.staircase as staircase

    def forbidden(*args, **kwargs):
        raise AssertionError("the native path must not build gtsam factors or Values")

    for name in ("build_graph", "son_to_values", "son_from_values"):
        monkeypatch.setattr(staircase, name, forbidden)
    problem, _ = random_problem(n=30, extra=40, d=3, noise=0.3, seed=3)
    assert sg.solve(problem, method="SA").certified
    assert sg.solve(problem, method="SK").certified


def test_level_solver_is_built_once_per_problem_and_level():
    problem, _ = random_problem(n=10, extra=5, d=3, noise=0.1, seed=0)
    other, _ = random_problem(n=10, extra=5, d=3, noise=0.1, seed=1)
    at_4 = native.level_solver(problem, 4)
    assert native.level_solver(other, 4) is not at_4
    assert native.level_solver(problem, 4) is at_4
    at_5 = native.level_solver(problem, 5)
    assert at_5.p == 5 and native.level_solver(problem, 5) is at_5


def laplacian_factor(problem):
    """The spectral start's factor of L - sigma I (sigma = -1e-6 mean(diag L))."""
    from shonan_gtsam.eigen import proven_shift

    L = problem.laplacian()
    return proven_shift(L, -1e-6 * L.diagonal().mean(), problem.cholesky_analysis())[1]


def test_gauss_newton_system_is_twice_the_laplacian_at_a_consistent_point():
    """At p = d = 3 and Q_j = Q_i R_ij on every edge (noiseless, at the truth), H = J^T W J
    of GTSAM's error 0.5 f is exactly 2 L in GTSAM's so(3) basis (what makes L's factor the
    preconditioner of native.pcg_plan), and the gradient vanishes."""
    from shonan_gtsam import synthetic

    problem, truth = synthetic.slam_graph(300, 3, 0.0, seed=3)
    solver = _core.LevelSolver(problem.edges, problem.rotations, problem.weights, problem.n, 3)
    solver.linearize(np.ascontiguousarray(truth), False)
    L = problem.laplacian().toarray()
    assert np.abs(symmetric(solver.hessian()) - 2 * L).max() <= 1e-12 * np.abs(L).max()
    assert np.abs(solver.gradient()).max() <= 1e-12


def test_pcg_preconditioned_by_the_laplacian_equals_the_factorization():
    from shonan_gtsam import synthetic
    from shonan_gtsam.initialization import spectral_init

    problem, _ = synthetic.slam_graph(2000, 3, 0.05, seed=4)
    Q = np.ascontiguousarray(spectral_init(problem))
    solver = native.level_solver(problem, 3)
    solver.linearize(Q, True)
    exact = solver.solve(1e-5)
    status, delta, iterations = solver.solve_pcg(1e-5, 1e-12, 100, laplacian_factor(problem), 0.5)
    assert status == "converged" and iterations <= 30
    assert np.abs(delta - exact).max() <= 1e-9 * np.abs(exact).max()
    # the same system with block-Jacobi needs several times more iterations
    assert solver.solve_pcg(1e-5, 1e-12, 2000)[2] > 3 * iterations


def test_pcg_rejects_a_preconditioner_of_another_size_or_scale():
    from shonan_gtsam import synthetic

    problem, _ = synthetic.slam_graph(200, 3, 0.05, seed=5)
    other, _ = synthetic.slam_graph(201, 3, 0.05, seed=5)
    solver = native.level_solver(problem, 3)
    solver.linearize(
        np.ascontiguousarray(so.random_rotations(200, 3, np.random.default_rng(0))), False
    )
    with pytest.raises(ValueError, match="size"):
        solver.solve_pcg(1.0, 1e-8, 10, laplacian_factor(other), 0.5)
    for scale in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="scale"):
            solver.solve_pcg(1.0, 1e-8, 10, laplacian_factor(problem), scale)


def test_level_solver_shares_the_problems_analysis_where_blocks_are_d_by_d():
    """p = d = 3: the problem's Cholesky analysis (no second ordering), the same steps as a
    solver with its own; at other levels (blocks D != d) its node ordering, the same steps
    again; an analysis of another node count is refused."""
    from shonan_gtsam import synthetic

    problem, _ = synthetic.slam_graph(500, 3, 0.05, seed=6)
    for p in (3, 4, 5):
        Q = np.ascontiguousarray(so.random_rotations(500, p, np.random.default_rng(1)))
        shared = _core.LevelSolver(
            problem.edges,
            problem.rotations,
            problem.weights,
            500,
            p,
            analysis=problem.cholesky_analysis(),
        )
        own = _core.LevelSolver(problem.edges, problem.rotations, problem.weights, 500, p)
        for solver in (shared, own):
            solver.linearize(Q, False)
        step = own.solve(1.0)
        assert np.abs(shared.solve(1.0) - step).max() <= 1e-10 * np.abs(step).max()
        if p == 3:
            assert shared.factor_flops == problem.cholesky_analysis().flops
    with pytest.raises(ValueError, match="shared analysis is of 500 nodes"):
        _core.LevelSolver(
            problem.edges[:-1] % 400,
            problem.rotations[:-1],
            problem.weights[:-1],
            400,
            4,
            analysis=problem.cholesky_analysis(),
        )
    plane, _ = synthetic.slam_graph(500, 2, 0.05, seed=6)
    assert native.level_solver(plane, 2).tangent_dim == 1  # D != d: its node ordering


def test_an_analysis_in_another_analysis_node_ordering():
    """factorization.analyse(like=): the pattern's own supernodes in the node ordering of an
    analysis with other blocks (nnz(L) = the same node structure with b x b blocks), no
    ordering computed; a node count that differs is an error."""
    from shonan_gtsam import factorization, synthetic

    problem, _ = synthetic.slam_graph(3000, 3, 0.05, seed=2)
    three = problem.cholesky_analysis()
    n = problem.n
    node_entries = (three.nnz_L - 6 * n) // 9  # strictly lower node blocks of L
    for b in (1, 4, 6):
        pattern = factorization.graph_pattern(problem.edges, n, b)
        alike = factorization.analyse(pattern, block=b, like=three)
        assert alike.ordering == three.ordering
        assert alike.nnz_L == b * b * node_entries + b * (b + 1) // 2 * n
    with pytest.raises(ValueError, match="shared ordering is of 3000 nodes"):
        factorization.analyse(
            factorization.graph_pattern(problem.edges % 2000, 2000, 3), block=3, like=three
        )


def test_the_laplacian_preconditions_only_levels_of_its_size():
    from shonan_gtsam import synthetic

    problem, _ = synthetic.slam_graph(30000, 3, 0.05, seed=0)
    factor = laplacian_factor(problem)
    cap, preconditioner = native.pcg_plan(native.level_solver(problem, 3), "auto", factor)
    assert cap >= native.LAPLACIAN_MIN_ITERATIONS and preconditioner is factor
    four = _core.LevelSolver(problem.edges, problem.rotations, problem.weights, problem.n, 4)
    assert native.pcg_plan(four, "auto", factor) == native.pcg_plan(four, "auto")  # D = 6
    assert native.pcg_plan(four, "pcg", factor) == (native.PCG_MAX_ITERATIONS, None)
    assert native.pcg_plan(native.level_solver(problem, 3), "cholesky", factor) == (0, None)


def test_first_level_preconditioned_by_the_spectral_factor_certifies_the_same_optimum():
    """The whole solve with the spectral start's factor handed to LM (forced by "pcg") and
    with factorizations only: the same certified optimum."""
    from shonan_gtsam import synthetic

    problem, _ = synthetic.slam_graph(3000, 3, 0.05, seed=7)
    reference = sg.solve(problem, linear_solver="cholesky")
    result = sg.solve(problem, linear_solver="pcg")
    assert reference.certified and result.certified
    assert result.cost == pytest.approx(reference.cost, rel=1e-9)
