import json
import subprocess
import sys

import gtsam
import numpy as np
import pytest

import shonan_gtsam as sg
from conftest import bundled, random_problem
from shonan_gtsam.io import write_measurements_g2o, write_poses_g2o, write_report
from shonan_gtsam.posegraph import solve_translations


@pytest.mark.parametrize("d", [2, 3])
def test_g2o_vertices_read_back_by_gtsam(tmp_path, d):
    problem, _ = random_problem(n=12, extra=10, d=d, noise=0.05, seed=d)
    result = sg.solve(problem)
    path = tmp_path / "out.g2o"
    write_poses_g2o(path, result.keys, result.rotations)
    _, values = gtsam.readG2o(str(path), d == 3)
    for key, R in zip(result.keys, result.rotations):
        pose = values.atPose3(int(key)) if d == 3 else values.atPose2(int(key))
        np.testing.assert_allclose(pose.rotation().matrix(), R, atol=1e-12)
        np.testing.assert_allclose(pose.translation(), np.zeros(d))


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    """Writers write a temporary file beside the target and os.replace it: a failure midway
    (here the second vertex) keeps the previous content, and the new file gets the mode a
    plain open() would give it."""
    from shonan_gtsam import io

    problem, _ = random_problem(n=6, extra=4, d=3, noise=0.05, seed=1)
    result = sg.solve(problem)
    path = tmp_path / "out.g2o"
    path.write_text("previous\n")
    calls = []

    def failing(R):
        calls.append(R)
        if len(calls) == 2:
            raise OSError("disk failed")
        return np.array([0.0, 0.0, 0.0, 1.0])

    monkeypatch.setattr(io, "rotation_to_quaternion", failing)
    with pytest.raises(OSError, match="disk failed"):
        write_poses_g2o(path, result.keys, result.rotations)
    assert path.read_text() == "previous\n"
    assert [p.name for p in tmp_path.iterdir()] == ["out.g2o"]
    monkeypatch.undo()
    write_report(tmp_path / "r.csv", result)
    reference = tmp_path / "plain"
    reference.write_text("")
    assert (tmp_path / "r.csv").stat().st_mode == reference.stat().st_mode


def test_json_and_csv_reports(tmp_path):
    result = sg.solve(sg.Problem.from_g2o(bundled("pose3example-grid")))
    write_report(tmp_path / "r.json", result)
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["certified"] is True and report["status"] == "CERTIFIED"
    assert report["cost"] == pytest.approx(result.cost)
    assert report["suboptimality"] == pytest.approx(result.suboptimality)
    assert len(report["levels"]) == len(result.levels) and report["levels"][0]["p"] == 3
    write_report(tmp_path / "r.csv", result)
    rows = (tmp_path / "r.csv").read_text().splitlines()
    assert rows[0].startswith("key,r11") and len(rows) == result.rotations.shape[0] + 1
    first = np.array(rows[1].split(",")[1:], dtype=float).reshape(3, 3)
    np.testing.assert_allclose(first, result.rotations[0], atol=1e-15)
    with pytest.raises(ValueError, match=".json or .csv"):
        write_report(tmp_path / "r.txt", result)


def test_report_of_disconnected_problem_lists_components(tmp_path):
    a, _ = random_problem(n=6, extra=4, d=3, noise=0.05, seed=1)
    problem = sg.Problem.from_arrays(
        np.vstack([a.edges, a.edges + 10]),
        np.concatenate([a.rotations, a.rotations]),
        keys=np.concatenate([a.keys, a.keys + 10, [99]]),
    )
    result = sg.solve(problem)
    write_report(tmp_path / "r.json", result)
    report = json.loads((tmp_path / "r.json").read_text())
    assert [len(c["keys"]) for c in report["components"]] == [6, 6]
    assert report["isolated_keys"] == [99]
    assert all(c["certified"] for c in report["components"])


def test_staircase_plot(tmp_path):
    from shonan_gtsam.plot import staircase_figure

    problem, _ = random_problem(n=20, extra=25, d=3, noise=0.3, seed=1)
    result = sg.solve(problem, method="SL", init="random", seed=2)
    path = staircase_figure(result, tmp_path / "staircase.png")
    assert path.stat().st_size > 10_000 and path.read_bytes()[:4] == b"\x89PNG"


def test_translations_given_optimal_rotations_are_a_good_pose_initialization():
    """Exactly the minimizer of the linear problem, and GTSAM's LM from it reaches the same
    pose-graph optimum as from the file's own initial estimate."""
    from shonan_gtsam.io import read_pose_graph

    path = bundled("pose3example-grid")
    data = read_pose_graph(path)
    problem = sg.Problem.from_g2o(path)
    result = sg.solve(problem)
    tau = data.translation_precision
    t = solve_translations(problem.n, problem.edges, result.rotations, data.translations, tau)
    i, j = problem.edges.T
    residual = t[j] - t[i] - np.einsum("mab,mb->ma", result.rotations[i], data.translations)
    gradient = np.zeros_like(t)
    np.add.at(gradient, j, tau[:, None] * residual)
    np.add.at(gradient, i, -tau[:, None] * residual)
    np.testing.assert_allclose(gradient[1:], 0, atol=1e-9)  # index 0 is the anchor
    graph, initial = gtsam.readG2o(path, True)
    ours = gtsam.Values()
    for key, R, position in zip(problem.keys, result.rotations, t):
        ours.insert(int(key), gtsam.Pose3(gtsam.Rot3(R), position))
    graph.add(gtsam.PriorFactorPose3(0, ours.atPose3(0), gtsam.noiseModel.Isotropic.Sigma(6, 1e-6)))
    from_ours = graph.error(gtsam.LevenbergMarquardtOptimizer(graph, ours).optimize())
    from_file = graph.error(gtsam.LevenbergMarquardtOptimizer(graph, initial).optimize())
    assert from_ours == pytest.approx(from_file, rel=1e-6)


@pytest.mark.e2e
def test_cli_out_writes_poses_and_summary_json(tmp_path):
    out, report = tmp_path / "poses.g2o", tmp_path / "report.json"
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "shonan_gtsam",
            "solve",
            "pose3example-grid",
            "--out",
            str(out),
            "--summary-json",
            str(report),
            "--quiet",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert run.returncode == 0, run.stderr
    _, values = gtsam.readG2o(str(out), True)
    assert values.size() == 27
    assert np.abs(values.atPose3(5).translation()).max() > 0.1  # real translations
    assert json.loads(report.read_text())["certified"] is True


@pytest.mark.e2e
def test_cli_says_when_repeated_measurements_are_kept(tmp_path):
    path = tmp_path / "dup.g2o"
    path.write_text(
        "EDGE_SE2 0 1 1 0 0.1 1 0 0 1 0 4\nEDGE_SE2 1 0 -1 0 -0.1 1 0 0 1 0 9\n"
        "EDGE_SE2 1 2 0 1 0.2 1 0 0 1 0 4\n"
    )
    command = [sys.executable, "-m", "shonan_gtsam", "solve", str(path)]  # the header says it
    kept = subprocess.run(command, capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert kept.returncode == 0 and "1 repeated measurements of a pair kept" in kept.stderr
    first = subprocess.run(
        command + ["--duplicates", "first"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert first.returncode == 0 and "repeated measurements" not in first.stderr


@pytest.mark.parametrize("d", [2, 3])
def test_measurements_g2o_read_back_as_the_same_problem(tmp_path, d):
    problem, _ = random_problem(30, 40, d, 0.3, seed=d)
    path = tmp_path / "graph.g2o"
    write_measurements_g2o(path, problem.edges, problem.rotations, problem.weights)
    again = sg.Problem.from_g2o(path)
    np.testing.assert_array_equal(again.edges, problem.edges)
    np.testing.assert_allclose(again.rotations, problem.rotations, atol=1e-15)
    np.testing.assert_allclose(again.weights, problem.weights, rtol=1e-15)
    kind = gtsam.ShonanAveraging2 if d == 2 else gtsam.ShonanAveraging3
    assert kind(str(path)).numberMeasurements() == problem.m
    with pytest.raises(ValueError, match="d = 4"):
        write_measurements_g2o(
            path, problem.edges, np.tile(np.eye(4), (problem.m, 1, 1)), problem.weights
        )


@pytest.mark.e2e
def test_cli_out_is_in_the_frame_of_each_components_smallest_vertex(tmp_path):
    """Without --anchor the written poses start GTSAM's optimizer at a prior's identity: the
    smallest vertex of each component at R = I, t = 0 (the solver's own frame is arbitrary)."""
    path = tmp_path / "two.g2o"
    lines = [f"EDGE_SE2 {i} {i + 1} 1 0 0.3 10 0 0 10 0 10" for i in (3, 4, 7)]
    lines.append("EDGE_SE2 5 3 -1.5 0.5 -0.55 10 0 0 10 0 10")
    path.write_text("\n".join(lines) + "\n")
    out = tmp_path / "poses.g2o"
    run = subprocess.run(
        [sys.executable, "-m", "shonan_gtsam", "solve", str(path), "--out", str(out), "--quiet"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert run.returncode == 0, run.stderr
    _, values = gtsam.readG2o(str(out), False)
    for key in (3, 7):  # components {3, 4, 5} and {7, 8}
        pose = values.atPose2(key)
        assert abs(pose.theta()) < 1e-12 and np.abs(pose.translation()).max() < 1e-12
    assert abs(values.atPose2(4).theta() - 0.3) < 0.1
