"""``shonan solve`` end to end, in a subprocess (``python -m shonan_gtsam``)."""
import re
import subprocess
import sys

import pytest


def shonan(*args, cwd):
    return subprocess.run([sys.executable, "-m", "shonan_gtsam", "solve", *map(str, args)],
                          capture_output=True, text=True, timeout=120, cwd=cwd)


def test_solve_bundled_dataset_by_name(tmp_path):
    run = shonan("noisyToyGraph", cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    summary = run.stdout.strip().splitlines()
    assert len(summary) == 1
    assert summary[0].startswith("SL: certified optimum; f = ")
    # f = 2 x GTSAM's ShonanAveraging2 cost at the optimum (0.0008211, see test_solve.py).
    f = float(re.search(r"f = ([0-9.eE+-]+),", summary[0]).group(1))
    assert f == pytest.approx(2 * 0.0008211, rel=1e-3)
    assert "p = 2" in summary[0]
    assert "noisyToyGraph.txt: n = 4, m = 5, d = 2" in run.stderr
    progress = [line for line in run.stderr.splitlines() if "p=" in line]
    assert len(progress) == 1 and progress[0].lstrip().startswith("p=2 ")
    assert "lambda_min=" in progress[0]


def test_quiet_suppresses_progress(tmp_path):
    run = shonan("noisyToyGraph", "--quiet", cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    assert "certified optimum" in run.stdout
    assert "p=" not in run.stderr and "lambda_min=" not in run.stderr


def test_missing_input_exits_2_naming_it(tmp_path):
    missing = tmp_path / "no_such_graph.g2o"
    run = shonan(missing, cwd=tmp_path)
    assert run.returncode == 2
    assert run.stdout == ""
    errors = [line for line in run.stderr.splitlines() if line.startswith("shonan: error:")]
    assert len(errors) == 1 and str(missing) in errors[0]


def test_malformed_file_exits_2_with_path_and_line(tmp_path):
    path = tmp_path / "bad.g2o"
    path.write_text("VERTEX_SE2 0 0 0 0\n"
                    "VERTEX_SE2 1 1 0 0\n"
                    "EDGE_SE2 0 1 1 0 0.1 1 0 0 1 0 1\n"
                    "EDGE_SE2 1 0 1 0 abc 1 0 0 1 0 1\n")
    run = shonan(path, cwd=tmp_path)
    assert run.returncode == 2
    assert run.stdout == ""
    assert f"shonan: error: {path}:4: " in run.stderr
    assert "abc" in run.stderr


def test_truncated_line_exits_2_with_path_and_line(tmp_path):
    path = tmp_path / "short.g2o"
    path.write_text("VERTEX_SE2 0 0 0 0\nEDGE_SE2 0 1 1 0\n")
    run = shonan(path, cwd=tmp_path)
    assert run.returncode == 2
    assert f"{path}:2: " in run.stderr


def test_baseline_methods_from_the_command_line(tmp_path):
    run = shonan("gtsam:pose3example-grid", "--method", "RAveSS", cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    assert run.stdout.startswith("RAveSS: certified optimum; f = 82.111")
    cycle = shonan("gtsam:pose3example-grid", "--method", "C-RAveSS", cwd=tmp_path)
    assert cycle.returncode == 2 and "C-RAveSS needs a cycle graph" in cycle.stderr
    bad = shonan("gtsam:pose3example-grid", "--method", "LM", "--p-max", "5", cwd=tmp_path)
    assert bad.returncode == 2 and "p_max: options of the staircase presets" in bad.stderr
