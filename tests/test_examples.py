"""Each example runs end to end on a small input."""

import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.e2e  # every test here runs a subprocess

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_solve_g2o_example(tmp_path):
    run = subprocess.run(
        [sys.executable, str(EXAMPLES / "solve_g2o.py"), "pose3example-grid"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert run.returncode == 0, run.stderr
    assert "certified optimum" in run.stdout and "n = 27" in run.stdout


def test_existing_graph_example(tmp_path):
    run = subprocess.run(
        [sys.executable, str(EXAMPLES / "existing_graph.py"), "--poses", "60"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert run.returncode == 0, run.stderr
    assert "rotations: SL: certified optimum" in run.stdout
    assert "X(0) = prior: True" in run.stdout
    costs = [
        float(line.split("cost ")[1].split()[0])
        for line in run.stdout.splitlines()
        if line.startswith("LM from")
    ]
    assert len(costs) == 2 and costs[0] <= costs[1] * (1 + 1e-6)


def test_certified_pose_graph_example(tmp_path):
    """Both its graphs (Pose3 helix, --2d Pose2 spiral), small: solve_poses certifies, and
    GTSAM's LM from our poses and from GTSAM's own start reach the same error."""
    for extra, label in [([], "InitializePose3"), (["--2d"], "lago.initialize")]:
        run = subprocess.run(
            [
                sys.executable,
                str(EXAMPLES / "certified_pose_graph.py"),
                "--poses",
                "80",
                "--seed",
                "1",
                *extra,
            ],
            capture_output=True,
            text=True,
            timeout=120,
            cwd=tmp_path,
        )
        assert run.returncode == 0, run.stderr
        assert "graph: " in run.stdout and "of 80 poses x0..x79" in run.stdout
        assert "solve_poses: CERTIFIED" in run.stdout
        rows = {
            line[:22].strip(): line[22:].split()
            for line in run.stdout.splitlines()
            if line.startswith((label, "solve_poses (ours)"))
        }
        assert set(rows) == {label, "solve_poses (ours)"}
        finals = [float(row[-1]) for row in rows.values()]
        assert abs(finals[1] - finals[0]) <= 1e-6 * abs(finals[0])
        assert all(float(row[1]) >= float(row[-1]) for row in rows.values())  # LM lowered E


def test_certified_pose_graph_example_on_a_g2o_file(tmp_path):
    """--g2o FILE (3D, and 2D with --2d: LAGO given the file's full models as diagonal ones):
    gtsam.readG2o's graph, a prior added on its first key."""
    import gtsam

    for name, extra, poses in [
        ("pose3example-grid.txt", [], 27),
        ("noisyToyGraph.txt", ["--2d"], 4),
    ]:
        run = subprocess.run(
            [
                sys.executable,
                str(EXAMPLES / "certified_pose_graph.py"),
                "--g2o",
                gtsam.findExampleDataFile(name),
                *extra,
            ],
            capture_output=True,
            text=True,
            timeout=120,
            cwd=tmp_path,
        )
        assert run.returncode == 0, run.stderr
        assert f"({poses} poses)" in run.stdout and "solve_poses: CERTIFIED" in run.stdout
        assert "final errors differ by" in run.stdout


def test_staircase_by_hand_example(tmp_path):
    run = subprocess.run(
        [sys.executable, str(EXAMPLES / "staircase_by_hand.py")],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert run.returncode == 0, run.stderr
    lines = run.stdout.splitlines()
    assert lines[0].startswith("p = 3:") and any("escape to p = 4" in line for line in lines)
    assert any(line.startswith("p = 4:") for line in lines) and "  certified: " in run.stdout


def test_compare_methods_example(tmp_path):
    run = subprocess.run(
        [sys.executable, str(EXAMPLES / "compare_methods.py"), "--plot", "methods.png"],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert run.returncode == 0, run.stderr
    status = {
        line.split()[0]: line.split()[-1]
        for line in run.stdout.splitlines()[2:]
        if line and not line.startswith("wrote")
    }
    assert all(status[m] == "CERTIFIED" for m in ("SA", "SL", "SK", "BD", "RAveSS"))
    assert (tmp_path / "methods.png").stat().st_size > 0


def test_reproduce_table2_example(tmp_path):
    run = subprocess.run(
        [
            sys.executable,
            str(EXAMPLES / "reproduce_table2.py"),
            "--sizes",
            "20",
            "--seeds",
            "2",
            "--methods",
            "SA",
            "LM",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert run.returncode == 0, run.stderr
    lines = run.stdout.splitlines()
    rows = [line.split() for line in lines[1 : lines.index("")]]
    assert {(r[0], r[1], r[2]) for r in rows} == {
        ("20", s, m) for s in ("0.2", "0.5") for m in ("SA", "LM")
    }
    assert all(r[5] == "100%" for r in rows if r[2] == "SA")
    total = lines[-1]
    assert total.startswith("total time over all runs") and "SA " in total and "LM " in total
    assert "dominates" in total


def test_compare_methods_example_on_a_dataset_name_and_a_path(tmp_path):
    """The arguments its docstring advertises: a registry name or a g2o file."""
    import gtsam

    for data in ("gtsam:toyExample", gtsam.findExampleDataFile("toyExample.g2o")):
        run = subprocess.run(
            [sys.executable, str(EXAMPLES / "compare_methods.py"), data],
            capture_output=True,
            text=True,
            timeout=300,
            cwd=tmp_path,
        )
        assert run.returncode == 0, run.stderr
        assert run.stdout.startswith(f"{data}: n = 5, m = 6")


def test_solve_g2o_example_on_a_path_with_a_method(tmp_path):
    import gtsam

    path = gtsam.findExampleDataFile("pose3example-grid.txt")
    run = subprocess.run(
        [sys.executable, str(EXAMPLES / "solve_g2o.py"), path, "--method", "SA"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert run.returncode == 0, run.stderr
    assert "SA: certified optimum" in run.stdout and "n = 27" in run.stdout


def test_solve_g2o_example_with_phases_and_a_time_limit(tmp_path):
    run = subprocess.run(
        [sys.executable, str(EXAMPLES / "solve_g2o.py"), "pose3example-grid", "--phases"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert run.returncode == 0, run.stderr
    events = [line.split("] ", 1)[1] for line in run.stdout.splitlines() if "] " in line]
    assert events[0] == "solve SL begin" and events[-1] == "solve SL end CERTIFIED"
    assert any(e.startswith("certificate p = 3 end bound") for e in events)
    run = subprocess.run(
        [sys.executable, str(EXAMPLES / "solve_g2o.py"), "pose3example-grid", "--time-limit", "0"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert run.returncode == 0, run.stderr
    assert "SL: time limit reached" in run.stdout


def test_staircase_by_hand_example_with_its_seed_option(tmp_path):
    run = subprocess.run(
        [sys.executable, str(EXAMPLES / "staircase_by_hand.py"), "--seed", "5"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert run.returncode == 0, run.stderr
    assert run.stdout.startswith("p = 3:") and "  certified: " in run.stdout


def test_robust_sfm_example(tmp_path):
    run = subprocess.run(
        [sys.executable, str(EXAMPLES / "robust_sfm.py"), "--cameras", "40"],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert run.returncode == 0, run.stderr
    assert "irls-gm:" in run.stdout and "final inner problem: SL: certified optimum" in run.stdout
    robust_line = next(line for line in run.stdout.splitlines() if line.startswith("robust"))
    assert float(robust_line.split("median ")[1].split()[0]) < 1.0


def test_colmap_rotations_example(tmp_path):
    import pytest

    pytest.importorskip("pycolmap")
    run = subprocess.run(
        [sys.executable, str(EXAMPLES / "colmap_rotations.py"), "--images", "20", "--out", "R.txt"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert run.returncode == 0, run.stderr
    assert "20 of 20 images, 190 relative rotations; 0 rows skipped" in run.stdout
    assert "certified optimum" in run.stdout and "100.0 % <= 2 deg" in run.stdout
    lines = (tmp_path / "R.txt").read_text().splitlines()
    assert lines[0].startswith("# IMAGE_ID QW QX QY QZ NAME") and len(lines) == 21
