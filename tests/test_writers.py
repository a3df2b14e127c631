import json

import gtsam
import numpy as np
import pytest

import shonan_gtsam as sg
from shonan_gtsam.io import write_report, write_rotations_g2o
from conftest import bundled, random_problem


@pytest.mark.parametrize("d", [2, 3])
def test_g2o_vertices_read_back_by_gtsam(tmp_path, d):
    problem, _ = random_problem(n=12, extra=10, d=d, noise=0.05, seed=d)
    result = sg.solve(problem)
    path = tmp_path / "out.g2o"
    write_rotations_g2o(path, result.keys, result.rotations)
    _, values = gtsam.readG2o(str(path), d == 3)
    for key, R in zip(result.keys, result.rotations):
        pose = values.atPose3(int(key)) if d == 3 else values.atPose2(int(key))
        np.testing.assert_allclose(pose.rotation().matrix(), R, atol=1e-12)
        np.testing.assert_allclose(pose.translation(), np.zeros(d))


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
    problem = sg.Problem.from_arrays(np.vstack([a.edges, a.edges + 10]),
                                     np.concatenate([a.rotations, a.rotations]),
                                     keys=np.concatenate([a.keys, a.keys + 10, [99]]))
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
