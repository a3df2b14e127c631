"""Multiple rotation averaging (Hartley et al. 2013, Sec. 7): the paper's examples, and the
four methods against the certified optimum of ``solve(problem, method="SL")``."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import shonan_gtsam as sg
from conftest import random_problem
from shonan_gtsam import averaging, so, synthetic

METHODS = {
    "govindu": averaging.govindu,
    "chordal-linear": averaging.chordal_linear,
    "block-jacobi": averaging.block_jacobi,
    "l1-weiszfeld": averaging.l1_weiszfeld,
}


def max_error(R, truth):
    """Largest angle between R and truth after the best common gauge."""
    aligned = averaging.align(R, truth)
    return Rotation.from_matrix(np.swapaxes(aligned, 1, 2) @ truth).magnitude().max()


def three_cycle():
    """Sec. 7.1.1: R_12 = R_23 = R_31 = 120 deg about x in the paper's R_ij R_i = R_j, i.e.
    our R_ij ~ R_i^T R_j is its transpose."""
    Rx = Rotation.from_rotvec([2 * np.pi / 3, 0, 0]).as_matrix()
    return sg.Problem.from_arrays(np.array([[0, 1], [1, 2], [2, 0]]), np.stack([Rx.T] * 3))


def test_unsigned_quaternion_system_has_determinant_16():
    problem = three_cycle()
    M = averaging.quaternion_system(problem, signs=False).toarray()
    assert M.shape == (12, 12)
    assert np.linalg.det(M) == pytest.approx(16.0, rel=1e-12)  # no exact solution
    assert np.linalg.svd(M, compute_uv=False).min() > 0.5
    unsigned = averaging.govindu(problem, signs=False)
    assert unsigned.cost > 1.0 and not unsigned.certified


def test_signed_quaternion_system_solves_the_cycle():
    problem = three_cycle()
    M = averaging.quaternion_system(problem).toarray()
    assert np.linalg.svd(M, compute_uv=False).min() < 1e-12  # an exact solution
    result = averaging.govindu(problem)
    assert result.cost < 1e-20 and result.certified


def cycle_minima(n=8):
    """Sec. 7.3: a noiseless cycle of 2 pi / n steps about one axis, its true rotations
    (cost 0) and the identities (sum d_angle^2 = 4 pi^2 / n)."""
    problem, truth = synthetic.cycle_graph(n, 0.0)
    return problem, ((truth, 0.0), (np.tile(np.eye(3), (n, 1, 1)), 4 * np.pi**2 / n))


def test_cycle_minima_have_the_stated_costs_and_are_critical_with_psd_hessian():
    problem, minima = cycle_minima()
    for R, stated in minima:
        assert averaging.multiple_cost(problem, R) == pytest.approx(stated, abs=1e-12)
        gradient, hessian = derivatives(problem, R)
        assert np.abs(gradient).max() < 1e-8
        assert np.linalg.eigvalsh(hessian).min() > -1e-6
    identity = minima[1][0]
    assert problem.cost(identity) == pytest.approx(8 * problem.n * np.sin(np.pi / problem.n) ** 2)


@pytest.mark.parametrize("metric", ["geodesic", "chordal"])
def test_block_jacobi_returns_to_each_cycle_minimum(metric):
    """Both are local minima (the identities one of quartic flatness in two directions): block
    Jacobi from small perturbations of each returns to its cost, not to the other's."""
    problem, minima = cycle_minima()
    rng = np.random.default_rng(0)
    for R, stated in minima:
        perturbed = R @ Rotation.from_rotvec(0.05 * rng.standard_normal((problem.n, 3))).as_matrix()
        result = averaging.block_jacobi(problem, metric=metric, init=perturbed, tol=1e-10)
        assert averaging.multiple_cost(problem, result.rotations) == pytest.approx(stated, abs=1e-9)


def derivatives(problem, R, h=1e-4):
    """Central-difference gradient and Hessian of sum d_angle^2 at R_i exp(x_i)."""
    N = 3 * problem.n
    f = lambda x: averaging.multiple_cost(  # noqa: E731
        problem, R @ Rotation.from_rotvec(x.reshape(-1, 3)).as_matrix()
    )
    E = h * np.eye(N)
    gradient = np.array([(f(e) - f(-e)) / (2 * h) for e in E])
    hessian = np.array(
        [[(f(a + b) - f(a - b) - f(b - a) + f(-a - b)) / (4 * h * h) for b in E] for a in E]
    )
    return gradient, hessian


@pytest.mark.parametrize("method", METHODS)
def test_noiseless_measurements_give_the_truth(method):
    problem, truth = random_problem(n=20, extra=25, d=3, noise=0.0, seed=1)
    result = sg.solve(problem, method=method)
    assert result.method == method and result.certified
    assert max_error(result.rotations, truth) < 1e-7


def test_methods_against_the_certified_optimum():
    """Every cost is above SL's proven lower bound; on low noise the L2 methods are near the
    optimum, block-Jacobi (exact minimization over each R_j of our cost) reaches it, and the
    L1 method has the lowest L1 cost."""
    problem, _ = random_problem(n=30, extra=40, d=3, noise=0.1, seed=7)
    sl = sg.solve(problem, method="SL")
    results = {name: sg.solve(problem, method=name) for name in METHODS}
    for result in results.values():
        assert result.cost >= sl.lower_bound
    for name in ("govindu", "chordal-linear"):
        assert results[name].cost <= 1.001 * sl.cost
    assert results["block-jacobi"].cost == pytest.approx(sl.cost, rel=1e-7)
    assert results["block-jacobi"].certified
    l1 = {
        name: averaging.multiple_cost(problem, r.rotations, order=1) for name, r in results.items()
    }
    assert l1["l1-weiszfeld"] < min(v for k, v in l1.items() if k != "l1-weiszfeld")
    assert l1["l1-weiszfeld"] < averaging.multiple_cost(problem, sl.rotations, order=1)


@pytest.mark.parametrize(
    "metric, order, algorithm",
    [
        ("geodesic", 2, None),
        ("geodesic", 1, "weiszfeld"),
        ("quaternion", 2, None),
        ("chordal", 2, "eigenvector"),
        ("chordal", 1, None),
    ],
)
def test_block_jacobi_takes_any_single_mean(metric, order, algorithm):
    """With the metric's mean as the inner step, Alg. 5 lowers that metric's cost below the
    value at the optimum of ours (f, the chordal L2 cost)."""
    problem, truth = random_problem(n=15, extra=20, d=3, noise=0.02, seed=3)
    result = averaging.block_jacobi(problem, metric=metric, order=order, algorithm=algorithm)
    own = lambda R: averaging.multiple_cost(problem, R, metric=metric, order=order)  # noqa: E731
    assert own(result.rotations) <= own(sg.solve(problem).rotations) * (1 + 1e-9)
    assert max_error(result.rotations, truth) < 0.1


def test_unsigned_govindu_is_worse_on_noisy_graphs():
    problem, _ = random_problem(n=30, extra=40, d=3, noise=0.1, seed=7)
    assert averaging.govindu(problem, signs=False).cost > averaging.govindu(problem).cost


def test_planar_and_disconnected_problems():
    planar, _ = random_problem(n=12, extra=10, d=2, noise=0.0, seed=2)
    result = sg.solve(planar, method="chordal-linear")
    assert result.certified and result.cost < 1e-20
    for name in ("govindu", "block-jacobi", "l1-weiszfeld"):
        with pytest.raises(ValueError, match="SO\\(3\\)"):
            sg.solve(planar, method=name)
    three, _ = random_problem(n=6, extra=2, d=3, noise=0.0, seed=2)
    apart = sg.Problem.from_arrays(
        np.vstack([three.edges, three.edges + 6]),
        np.concatenate([three.rotations, three.rotations]),
    )
    for name in ("govindu", "block-jacobi", "l1-weiszfeld"):
        with pytest.raises(ValueError, match="connected"):
            getattr(averaging, name.replace("-", "_"))(apart)
        # solve() runs each connected component on its own, with its own gauge.
        result = sg.solve(apart, method=name)
        assert len(result.components) == 2 and result.certified and result.cost < 1e-12
    with pytest.raises(ValueError, match="init must hold"):
        averaging.block_jacobi(three, init=so.random_rotations(5, 3, np.random.default_rng(0)))


@pytest.mark.parametrize("sweep", [averaging.block_jacobi, averaging.l1_weiszfeld])
def test_max_sweeps_is_the_former_max_iterations(sweep):
    """``max_sweeps`` still limits the sweeps, with a DeprecationWarning on the caller's
    line; with ``max_iterations`` as well it is a TypeError."""
    problem = three_cycle()
    new = sweep(problem, max_iterations=2)
    with pytest.warns(DeprecationWarning, match="max_sweeps=... is now max_iterations") as caught:
        old = sweep(problem, max_sweeps=2)
    assert {warning.filename for warning in caught} == {__file__}
    assert np.array_equal(old.rotations, new.rotations) and old.levels[0].iterations <= 2
    with pytest.raises(TypeError, match="not both"):
        sweep(problem, max_iterations=2, max_sweeps=2)
