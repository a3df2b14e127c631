"""The cost converters, and the wrong-direction pitfall of gtsam#1627: measurements fed as
R_j R_i^T instead of R_i^T R_j give a certified, low-cost optimum of the wrong problem."""

import gtsam
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import shonan_gtsam as sg
from conftest import random_problem
from shonan_gtsam import so
from shonan_gtsam.synthetic import noise_rotations


def test_gtsam_cost_is_the_frobenius_between_error():
    problem, _ = random_problem(n=10, extra=10, d=3, noise=0.2, seed=0)
    R = so.random_rotations(problem.n, 3, np.random.default_rng(1))
    graph = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    for (i, j), Rij, kappa in zip(problem.edges, problem.rotations, problem.weights):
        graph.add(
            gtsam.FrobeniusBetweenFactorRot3(
                int(i), int(j), gtsam.Rot3(Rij), gtsam.noiseModel.Isotropic.Precision(3, kappa)
            )
        )
    for k, Rk in enumerate(R):
        values.insert(k, gtsam.Rot3(Rk))
    assert sg.Problem.gtsam_error_from_cost(problem.cost(R)) == pytest.approx(
        graph.error(values), rel=1e-12
    )


def test_ravess_value_in_the_ravess_convention():
    """RAveSS's absolute rotations are our R_i^T (so R_ij = R'_i R'_j^T is the same matrix):
    its objective -(d n + 2 sum tr(R_ij R'_j R'_i^T)) is ravess_objective_from_cost of our cost."""
    problem, _ = random_problem(n=12, extra=8, d=3, noise=0.3, seed=2)
    problem = sg.Problem.from_arrays(problem.keys[problem.edges], problem.rotations)  # kappa = 1
    R = so.random_rotations(problem.n, 3, np.random.default_rng(3))
    theirs = np.swapaxes(R, 1, 2)
    i, j = problem.edges.T
    traces = np.trace(
        problem.rotations @ theirs[j] @ np.swapaxes(theirs[i], 1, 2), axis1=1, axis2=2
    )
    value = -(3 * problem.n + 2 * traces.sum())
    assert problem.ravess_objective_from_cost(problem.cost(R)) == pytest.approx(value, rel=1e-12)


def test_wrong_measurement_direction_gives_a_certified_low_cost_and_wrong_rotations():
    """A ground robot (yaw, plus about a degree of roll and pitch) on a loop with chords,
    noiseless: the right direction gives f* = 0 and the truth. Feeding R_j R_i^T gives a
    certified optimum whose cost is below the optimum of the right data with 0.05 rad (3
    degrees) of noise, with rotations more than 5 degrees off: the certificate proves
    optimality for the data given, not the convention."""
    rng = np.random.default_rng(4)
    n = 40
    angles = np.column_stack([np.linspace(0, 4 * np.pi, n), rng.normal(0, 0.02, (n, 2))])
    truth = Rotation.from_euler("zyx", angles).as_matrix()
    edges = np.array([(k, k + 1) for k in range(n - 1)] + [(k, k + 5) for k in range(0, n - 5, 2)])
    i, j = edges.T
    right = sg.Problem.from_arrays(edges, np.swapaxes(truth[i], 1, 2) @ truth[j])
    wrong = sg.Problem.from_arrays(edges, truth[j] @ np.swapaxes(truth[i], 1, 2))
    ok, bad = sg.solve(right), sg.solve(wrong)
    assert ok.certified and bad.certified
    assert ok.cost < 1e-12

    def worst_error_degrees(R):
        G = truth[0] @ R[0].T  # align the gauge at index 0
        relative = np.swapaxes(G @ R, 1, 2) @ truth
        return np.degrees(np.linalg.norm(Rotation.from_matrix(relative).as_rotvec(), axis=1).max())

    assert worst_error_degrees(ok.rotations) < 1e-5
    noise = noise_rotations(len(edges), 0.05, 3, rng)
    noisy = sg.Problem.from_arrays(edges, right.rotations @ noise)
    assert bad.cost < sg.solve(noisy).cost
    assert worst_error_degrees(bad.rotations) > 5


def _correlated_g2o(path, information):
    """Two EDGE_SE3:QUAT lines with the 6x6 ``information`` (g2o order [t, R])."""
    upper = " ".join(f"{information[a, b]:.17g}" for a in range(6) for b in range(a, 6))
    path.write_text(
        "".join(f"VERTEX_SE3:QUAT {k} {k} 0 0 0 0 0 1\n" for k in range(3))
        + f"EDGE_SE3:QUAT 0 1 1 0 0 0 0 0 1 {upper}\n"
        + f"EDGE_SE3:QUAT 1 2 1 0 0 0 0 0 1 {upper}\n"
    )
    return path


def test_file_kappa_is_conditional_and_gtsam_kappa_marginal(tmp_path):
    """With information Omega = [[O_tt, O_tR], [O_Rt, O_RR]] (g2o order), Problem.from_g2o
    gives kappa = 3 / tr(O_RR^-1) (SE-Sync's reading: the rotation block of the
    information) and gtsam.readG2o + from_graph(reduction="trace") gives 3 / tr(Sigma_RR)
    with Sigma = Omega^-1, i.e. 3 / tr(S^-1) for the Schur complement
    S = O_RR - O_Rt O_tt^-1 O_tR (the marginal information of the rotation). S <= O_RR, so
    the graph's kappa is the smaller one, equal only without rotation-translation coupling."""
    eye = np.eye(3)
    example = np.block([[eye, eye], [eye, 10 * eye]])  # kappa 10 against 9
    B = np.random.default_rng(3).standard_normal((6, 6))
    random = B @ B.T + np.eye(6)
    uncoupled = random.copy()
    uncoupled[:3, 3:] = uncoupled[3:, :3] = 0
    for name, omega in [("example", example), ("random", random), ("uncoupled", uncoupled)]:
        path = _correlated_g2o(tmp_path / f"{name}.g2o", omega)
        file_kappa = sg.Problem.from_g2o(path).weights
        graph, _ = gtsam.readG2o(str(path), True)
        graph_kappa = sg.Problem.from_graph(graph, reduction="trace").weights
        O_tt, O_tR, O_RR = omega[:3, :3], omega[:3, 3:], omega[3:, 3:]
        schur = O_RR - O_tR.T @ np.linalg.solve(O_tt, O_tR)
        np.testing.assert_allclose(file_kappa, 3 / np.trace(np.linalg.inv(O_RR)), rtol=1e-12)
        np.testing.assert_allclose(graph_kappa, 3 / np.trace(np.linalg.inv(schur)), rtol=1e-9)
        if name == "uncoupled":
            np.testing.assert_allclose(graph_kappa, file_kappa, rtol=1e-9)
        else:
            assert np.all(graph_kappa < file_kappa)
    np.testing.assert_allclose(sg.Problem.from_g2o(tmp_path / "example.g2o").weights, 10)
    graph, _ = gtsam.readG2o(str(tmp_path / "example.g2o"), True)
    np.testing.assert_allclose(sg.Problem.from_graph(graph, reduction="trace").weights, 9)
