"""``shonan solve`` end to end, in a subprocess (``python -m shonan_gtsam``)."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import bundled, lab_env


def shonan(*args, cwd):
    return subprocess.run(
        [sys.executable, "-m", "shonan_gtsam", "solve", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=cwd,
    )


@pytest.mark.e2e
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
    assert "lambda_min>=" in progress[0]  # proven; no eigenpair where no escape needs it


@pytest.mark.e2e
def test_quiet_suppresses_progress(tmp_path):
    run = shonan("noisyToyGraph", "--quiet", cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    assert "certified optimum" in run.stdout
    assert "p=" not in run.stderr and "lambda_min" not in run.stderr


@pytest.mark.e2e
def test_missing_input_exits_2_naming_it(tmp_path):
    missing = tmp_path / "no_such_graph.g2o"
    run = shonan(missing, cwd=tmp_path)
    assert run.returncode == 2
    assert run.stdout == ""
    errors = [line for line in run.stderr.splitlines() if line.startswith("shonan: error:")]
    assert len(errors) == 1 and str(missing) in errors[0]


@pytest.mark.e2e
def test_malformed_file_exits_2_with_path_and_line(tmp_path):
    path = tmp_path / "bad.g2o"
    path.write_text(
        "VERTEX_SE2 0 0 0 0\n"
        "VERTEX_SE2 1 1 0 0\n"
        "EDGE_SE2 0 1 1 0 0.1 1 0 0 1 0 1\n"
        "EDGE_SE2 1 0 1 0 abc 1 0 0 1 0 1\n"
    )
    run = shonan(path, cwd=tmp_path)
    assert run.returncode == 2
    assert run.stdout == ""
    assert f"shonan: error: {path}:4: " in run.stderr
    assert "abc" in run.stderr


@pytest.mark.e2e
def test_truncated_line_exits_2_with_path_and_line(tmp_path):
    path = tmp_path / "short.g2o"
    path.write_text("VERTEX_SE2 0 0 0 0\nEDGE_SE2 0 1 1 0\n")
    run = shonan(path, cwd=tmp_path)
    assert run.returncode == 2
    assert f"{path}:2: " in run.stderr


@pytest.mark.e2e
def test_baseline_methods_from_the_command_line(tmp_path):
    run = shonan("gtsam:pose3example-grid", "--method", "RAveSS", cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    assert run.stdout.startswith("RAveSS: certified optimum; f = 82.111")
    cycle = shonan("gtsam:pose3example-grid", "--method", "C-RAveSS", cwd=tmp_path)
    assert cycle.returncode == 2 and "C-RAveSS needs a cycle graph" in cycle.stderr
    bad = shonan("gtsam:pose3example-grid", "--method", "LM", "--p-max", "5", cwd=tmp_path)
    assert bad.returncode == 2 and "p_max: options of the staircase presets" in bad.stderr


# ---------------------------------------------------------------- the installed `shonan` command
SHONAN = str(Path(sys.executable).with_name("shonan"))


def installed(*args, cwd, env=None):
    return subprocess.run(
        [SHONAN, *map(str, args)], capture_output=True, text=True, timeout=120, cwd=cwd, env=env
    )


@pytest.mark.e2e
def test_help_explains_methods_and_options_without_rest_markup(tmp_path):
    top = installed("--help", cwd=tmp_path)
    assert top.returncode == 0 and "``" not in top.stdout and ":func:" not in top.stdout
    assert "shonan solve INPUT" in top.stdout and "shonan datasets" in top.stdout
    solve = installed("solve", "--help", cwd=tmp_path).stdout
    for text in (
        "SL ",
        "starting low",
        "SA ",
        "S3 ",
        "SK ",
        "Karcher",
        "BD ",
        "RAveSS",
        "--seed",
        "random start",
        "--p-max",
        "highest staircase level",
        "--weights",
        "information matrix",
        "--duplicates",
        "first only",
        "--rtol",
        "--atol",
        "--time-limit",
        "--anchor",
        "--summary-json",
        "--rotations-csv",
        "exit status: 0 certified",
    ):
        assert text in solve, text
    bench = installed("bench", "--help", cwd=tmp_path, env=lab_env())
    assert bench.returncode == 0
    for suite in ("core", "factor", "averaging", "posegraph", "paper"):
        assert f"  {suite} " in bench.stdout, suite


@pytest.mark.e2e
def test_tolerances_time_limit_and_anchor_from_the_command_line(tmp_path):
    run = installed(
        "solve",
        "gtsam:pose3example-grid",
        "--rtol",
        "1e-3",
        "--atol",
        "1e-6",
        "--time-limit",
        "60",
        "--anchor",
        "3",
        "--rotations-csv",
        "R.csv",
        "--summary-json",
        "summary.json",
        "--quiet",
        cwd=tmp_path,
    )
    assert run.returncode == 0, run.stderr
    import json

    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["tolerance"] == pytest.approx(1e-3 * summary["cost"], rel=1e-6)
    rows = (tmp_path / "R.csv").read_text().splitlines()
    assert rows[0].startswith("key,r11") and rows[4].split(",")[0] == "3"
    R3 = np.array(rows[4].split(",")[1:], dtype=float).reshape(3, 3)
    np.testing.assert_allclose(R3, np.eye(3), atol=1e-12)
    strict = installed(
        "solve", "gtsam:pose3example-grid", "--rtol", "0", "--atol", "0", "--quiet", cwd=tmp_path
    )
    assert strict.returncode == 1 and "certified optimum" not in strict.stdout


@pytest.mark.e2e
def test_ignored_options_are_errors(tmp_path):
    seed = installed("solve", "gtsam:pose3example-grid", "--seed", "3", cwd=tmp_path)
    assert seed.returncode == 2 and "--seed seeds the random start only" in seed.stderr
    low = installed("solve", "gtsam:pose3example-grid", "--p-max", "2", cwd=tmp_path)
    assert low.returncode == 2 and "--p-max 2 is below d = 3" in low.stderr
    suffix = installed("solve", "gtsam:pose3example-grid", "--summary-json", "x.csv", cwd=tmp_path)
    assert suffix.returncode == 2 and "use a .json file" in suffix.stderr
    ambiguous = installed("solve", "sphere2500", cwd=tmp_path)
    assert ambiguous.returncode == 2 and "sesync:sphere2500" in ambiguous.stderr
    assert "gtsam:sphere2500" in ambiguous.stderr and "Traceback" not in ambiguous.stderr


@pytest.mark.e2e
@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs Linux's /dev/full")
def test_output_failure_after_the_solve_exits_3_in_one_line(tmp_path):
    for option in ("--out", "--plot"):
        run = installed(
            "solve", "gtsam:pose3example-grid", option, "/dev/full", "--quiet", cwd=tmp_path
        )
        assert run.returncode == 3, (option, run.stderr)
        assert run.stdout.startswith("SL: certified optimum")
        assert run.stderr.count("\n") == 1 and "Traceback" not in run.stderr  # the error only
        assert "writing its output failed" in run.stderr and "No space left" in run.stderr
    fake = tmp_path / "fake"
    (fake / "matplotlib").mkdir(parents=True)
    (fake / "matplotlib" / "__init__.py").write_text("raise ImportError('no matplotlib')\n")
    env = {**os.environ, "PYTHONPATH": str(fake)}
    plot = installed(
        "solve", "gtsam:pose3example-grid", "--plot", "s.png", "--quiet", cwd=tmp_path, env=env
    )
    assert plot.returncode == 3 and "Traceback" not in plot.stderr
    assert "pip install matplotlib" in plot.stderr and "'.[plot]'" in plot.stderr
    assert "shonan_gtsam[plot]" not in plot.stderr


def test_output_paths_are_checked_before_the_solve(tmp_path, monkeypatch, capsys):
    """Exit 2 before solving (nothing on stdout) for an output that is the input (by any
    name) or another output, in a missing directory, a directory, or a name without stem."""
    source = tmp_path / "X.g2o"
    source.write_bytes(Path(bundled("pose3example-grid.txt")).read_bytes())
    (tmp_path / "hard.g2o").hardlink_to(source)
    (tmp_path / "soft.g2o").symlink_to(source)
    (tmp_path / "d").mkdir()
    cases = {
        ("--out", "X.g2o"): "the same file as the input",
        ("--out", "./hard.g2o"): "the same file as the input",
        ("--out", "soft.g2o"): "the same file as the input",
        ("--out", "no/x.g2o"): "does not exist",
        ("--out", "d"): "not a file name",
        ("--plot", ""): "not a file name",
        ("--rotations-csv", "d/.csv"): "use a .csv file",
        ("--out", "s.json", "--summary-json", "s.json"): "the same file as --out s.json",
    }
    from shonan_gtsam import cli

    monkeypatch.chdir(tmp_path)
    for args, reason in cases.items():
        assert cli.main(["solve", str(source), *args]) == 2, args
        out, err = capsys.readouterr()
        assert out == "" and f"shonan: error: {args[-2]} {args[-1] or chr(39) * 2}: " in err
        assert reason in err, (args, err)
    assert source.read_bytes() == Path(bundled("pose3example-grid.txt")).read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["X.g2o", "d", "hard.g2o", "soft.g2o"]


@pytest.mark.e2e
def test_summary_json_is_strict_json_with_null_for_non_finite_numbers(tmp_path):
    """--eigensolver iterative leaves the bound unproven (NaN) and lambda bounds infinite:
    RFC 8259 has no NaN/Infinity, so they are null."""
    run = shonan(
        "gtsam:pose3example-grid",
        "--eigensolver",
        "iterative",
        "--quiet",
        "--summary-json",
        tmp_path / "s.json",
        cwd=tmp_path,
    )
    assert run.returncode == 1, run.stderr

    def reject(constant):
        raise ValueError(f"{constant} is not JSON")

    report = json.loads((tmp_path / "s.json").read_text(), parse_constant=reject)
    assert report["lower_bound"] is None and report["suboptimality"] is None
    assert isinstance(report["cost"], float)


@pytest.mark.e2e
def test_plot_names_the_dataset(tmp_path):
    run = installed("solve", "gtsam:pose3example-grid", "--plot", "s.png", "--quiet", cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    assert (tmp_path / "s.png").stat().st_size > 0


def test_progress_inside_a_level(monkeypatch, capsys):
    """One line per LM iteration (throttled to PROGRESS_INTERVAL_S; 0 here)."""
    from shonan_gtsam import cli

    monkeypatch.setattr(cli, "PROGRESS_INTERVAL_S", 0.0)
    assert cli.main(["solve", "gtsam:pose3example-grid", "--init", "random", "--seed", "1"]) == 0
    lines = [line for line in capsys.readouterr().err.splitlines() if " LM it " in line]
    assert len(lines) >= 3
    assert re.match(r"  p=3 +LM it +1  f\(S\)=\S+  gain \S+  lambda \S+  \d+\.\d s", lines[0])
    assert cli.main(["solve", "gtsam:pose3example-grid", "--quiet"]) == 0
    assert " LM it " not in capsys.readouterr().err


@pytest.mark.e2e
def test_eigensolver_and_memory_budget_from_the_command_line(tmp_path):
    """--eigensolver iterative: estimated, never certified; a budget too small for either
    path exits 2 naming the size it would need."""
    run = shonan(
        "gtsam:pose3example-grid",
        "--eigensolver",
        "iterative",
        "--quiet",
        "--summary-json",
        tmp_path / "s.json",
        cwd=tmp_path,
    )
    assert run.returncode == 1, run.stderr  # solved, not certified
    assert run.stdout.startswith("SL: lambda_min(C) estimated") and "not proven" in run.stdout
    import json

    report = json.loads((tmp_path / "s.json").read_text())
    assert report["status"] == "ESTIMATED_OPTIMAL" and report["certified"] is False
    assert report["factorization"]["eigensolver"] == "iterative"
    assert report["factorization"]["nnz_L"] == 0 and report["factorization"]["ordering"] == ""
    run = shonan("gtsam:pose3example-grid", "--memory-budget", "1e-6", cwd=tmp_path)
    assert run.returncode == 2 and "needs about" in run.stderr and "bytes" in run.stderr
    run = shonan("gtsam:pose3example-grid", "--summary-json", tmp_path / "d.json", cwd=tmp_path)
    report = json.loads((tmp_path / "d.json").read_text())
    assert report["factorization"]["eigensolver"] == "direct"
    assert report["factorization"]["fill"] >= 1.0


def test_report_full_prints_the_levels_timings_and_factorization(tmp_path):
    """``--report full``: the summary line first (as the brief report), then the table of
    levels, the timings and the certificate's factorization."""
    brief = shonan("gtsam:pose3example-grid", "--quiet", cwd=tmp_path)
    full = shonan("gtsam:pose3example-grid", "--quiet", "--report", "full", cwd=tmp_path)
    assert full.returncode == brief.returncode == 0, full.stderr
    lines = full.stdout.splitlines()
    assert len(brief.stdout.splitlines()) == 1
    assert lines[0].startswith("SL: certified optimum") and lines[1] == "levels:"
    assert lines[2].split()[:2] == ["p", "iterations"] and lines[3].split()[0] == "3"
    assert lines[4].startswith("seconds: total ") and "iterations " in lines[4]
    assert lines[5].startswith("certificate's eigensolver: direct, ordering ")
    poses = shonan("gtsam:pose3example-grid", "--poses", "--report", "full", cwd=tmp_path)
    assert poses.returncode == 0, poses.stderr  # PoseResult.full_report
    assert poses.stdout.startswith("poses: certified optimum") and "levels:" in poses.stdout
