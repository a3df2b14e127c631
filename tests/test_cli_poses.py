"""``shonan solve FILE --poses``: certified pose-graph optimization from the command line
(in process, ``cli.main``; one subprocess test)."""

import json
import os
import re
import subprocess
import sys

import numpy as np
import pytest

from conftest import local
from shonan_gtsam import cli
from shonan_gtsam.io import read_pose_graph
from shonan_gtsam.poses import PoseProblem, solve_poses

SUMMARY = re.compile(
    r"poses: certified optimum; F = (\S+), lower bound (\S+), bound (\S+) "
    r"\((\S+) relative\), p = (\d+), \d+\.\d{3} s"
)


def solve(capsys, *args):
    """(exit status, stdout, stderr) of ``shonan solve ... --poses``."""
    status = cli.main(["solve", *map(str, args), "--poses"])
    out, err = capsys.readouterr()
    return status, out, err


def written_poses(out, source, keys):
    """(R, t) under ``keys`` of the g2o vertices in ``out``, read with the measurements of
    ``source`` (read_pose_graph needs edges)."""
    edges = [line for line in open(source) if line.startswith("EDGE")]
    both = out.with_name("with_edges.g2o")
    both.write_text(out.read_text() + "".join(edges))
    vertices = read_pose_graph(both).vertices
    return (
        np.array([vertices[int(k)][0] for k in keys]),
        np.array([vertices[int(k)][1] for k in keys]),
    )


@pytest.mark.parametrize("name, n, m, p", [("tinyGrid3D", 9, 11, 3), ("smallGrid3D", 125, 297, 3)])
def test_summary_line_and_progress(name, n, m, p, capsys):
    path = local(f"sesync:{name}")
    status, out, err = solve(capsys, path)
    assert status == cli.CERTIFIED
    lines = out.splitlines()
    assert len(lines) == 1
    match = SUMMARY.fullmatch(lines[0])
    assert match, lines[0]
    F, lower, bound = (float(match.group(k)) for k in (1, 2, 3))
    assert int(match.group(5)) == p and lower <= F and 0 <= bound <= 1e-6 * F
    assert F == pytest.approx(solve_poses(PoseProblem.from_g2o(path)).cost, rel=1e-8)
    assert f"{path}: n = {n}, m = {m}, d = 3, SE(3) poses" in err
    levels = [line for line in err.splitlines() if line.lstrip().startswith("p=")]
    assert len(levels) == 1 and f"p={p} " in levels[0] and "F(S,t)=" in levels[0]
    assert cli.main(["solve", str(path), "--poses", "--quiet"]) == cli.CERTIFIED
    out, err = capsys.readouterr()
    assert SUMMARY.fullmatch(out.strip()) and err == ""


def test_out_and_summary_json(tmp_path, monkeypatch, capsys):
    """--out: the poses as g2o vertices, whose F re-read is the result's; --summary-json:
    strict JSON of the pose result (no rotation-only fields)."""
    path = local("sesync:smallGrid3D")
    monkeypatch.chdir(tmp_path)
    status, out, _ = solve(capsys, path, "--out", "o.g2o", "--summary-json", "s.json")
    assert status == cli.CERTIFIED

    def reject(constant):
        raise ValueError(f"{constant} is not JSON")

    report = json.loads((tmp_path / "s.json").read_text(), parse_constant=reject)
    assert report["method"] == "poses" and report["status"] == "CERTIFIED"
    assert report["certified"] is True and report["p"] == 3
    assert (report["n"], report["d"], report["world_key"]) == (125, 3, None)
    assert report["suboptimality"] == pytest.approx(report["cost"] - report["lower_bound"])
    assert 0 < report["suboptimality"] <= report["tolerance"]
    assert report["tolerance"] == pytest.approx(1e-6 * report["cost"])
    assert [level["p"] for level in report["levels"]] == [3]
    assert report["levels"][0]["lambda_min"] is None  # not computed: null, not NaN
    assert report["timings"]["total"] > 0
    assert "lambda_min" not in report and "factorization" not in report
    assert f"F = {report['cost']:.9g}," in out

    problem = PoseProblem.from_g2o(path)
    lines = (tmp_path / "o.g2o").read_text().splitlines()
    assert len(lines) == 125 and all(line.startswith("VERTEX_SE3:QUAT ") for line in lines)
    R, t = written_poses(tmp_path / "o.g2o", path, problem.keys)
    assert problem.cost(R, t) == pytest.approx(report["cost"], rel=1e-9)
    np.testing.assert_allclose(R[0], np.eye(3), atol=1e-12)  # the default frame: key 0
    np.testing.assert_array_equal(t[0], 0.0)


def test_plot_writes_a_png(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    status, _, _ = solve(
        capsys, local("sesync:tinyGrid3D"), "--plot", tmp_path / "t.png", "--quiet"
    )
    assert status == cli.CERTIFIED
    data = (tmp_path / "t.png").read_bytes()
    assert data.startswith(b"\x89PNG\r\n\x1a\n") and len(data) > 10_000


def test_2d_graph(tmp_path, capsys):
    """MIT (SE(2)): VERTEX_SE2 output with the same F, an x-y trajectory plot."""
    pytest.importorskip("matplotlib")
    path = local("sesync:MIT")
    status, out, err = solve(
        capsys, path, "--out", tmp_path / "o.g2o", "--plot", tmp_path / "t.png"
    )
    assert status == cli.CERTIFIED
    match = SUMMARY.fullmatch(out.strip())
    assert match and match.group(5) == "2"
    assert "n = 808, m = 827, d = 2, SE(2) poses" in err
    problem = PoseProblem.from_g2o(path)
    lines = (tmp_path / "o.g2o").read_text().splitlines()
    assert len(lines) == 808 and all(line.startswith("VERTEX_SE2 ") for line in lines)
    R, t = written_poses(tmp_path / "o.g2o", path, problem.keys)
    F = solve_poses(problem).cost
    assert problem.cost(R, t) == pytest.approx(F, rel=1e-9)
    assert (tmp_path / "t.png").stat().st_size > 10_000


def test_anchor_gives_that_pose_the_identity(tmp_path, capsys):
    path = local("sesync:tinyGrid3D")
    problem = PoseProblem.from_g2o(path)
    key = int(problem.keys[5])
    status, out, _ = solve(
        capsys,
        path,
        "--anchor",
        key,
        "--out",
        tmp_path / "a.g2o",
        "--summary-json",
        tmp_path / "a.json",
        "--quiet",
    )
    assert status == cli.CERTIFIED
    R, t = written_poses(tmp_path / "a.g2o", path, problem.keys)
    np.testing.assert_allclose(R[5], np.eye(3), atol=1e-15)
    np.testing.assert_array_equal(t[5], 0.0)
    F = json.loads((tmp_path / "a.json").read_text())["cost"]
    assert problem.cost(R, t) == pytest.approx(F, rel=1e-9)  # the same F in any frame
    status, out, err = solve(capsys, path, "--anchor", 99)
    assert status == cli.BAD_INPUT and out == ""
    assert "shonan: error: --anchor 99 is not a key of the graph" in err


def test_in_frame():
    """PoseResult.in_frame: R = I and t = 0 at the key, F unchanged; unknown keys raise."""
    problem = PoseProblem.from_g2o(local("sesync:tinyGrid3D"))
    result = solve_poses(problem)
    moved = result.in_frame(problem.keys[3])
    assert np.array_equal(moved.rotations[3], np.eye(3))
    assert np.array_equal(moved.translations[3], np.zeros(3))
    assert problem.cost(moved.rotations, moved.translations) == pytest.approx(
        result.cost, rel=1e-12
    )
    assert (moved.cost, moved.status, moved.p) == (result.cost, result.status, result.p)
    back = moved.in_frame(problem.keys[0])
    np.testing.assert_allclose(back.translations, result.translations, atol=1e-12)
    with pytest.raises(ValueError, match="anchor 99 is not a key"):
        result.in_frame(99)


@pytest.mark.parametrize(
    "option",
    [
        ["--method", "SA"],
        ["--init", "spectral"],
        ["--seed", "1"],
        ["--eigensolver", "direct"],
        ["--memory-budget", "1"],
        ["--weights", "unit"],
        ["--duplicates", "first"],
        ["--rotations-csv", "r.csv"],
    ],
)
def test_options_that_do_not_apply_are_errors(option, capsys):
    with pytest.raises(SystemExit) as stop:
        cli.main(["solve", str(local("sesync:tinyGrid3D")), "--poses", *option])
    assert stop.value.code == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert f"shonan solve: error: {option[0]}: not applicable with --poses" in err


def test_several_inapplicable_options_in_one_message(capsys):
    with pytest.raises(SystemExit) as stop:
        cli.main(["solve", "x.g2o", "--poses", "--method", "LM", "--weights", "unit"])
    assert stop.value.code == 2
    assert "error: --method, --weights: not applicable with --poses" in capsys.readouterr().err


def test_default_valued_options_are_accepted(capsys):
    status, out, _ = solve(capsys, local("sesync:tinyGrid3D"), "--method", "SL", "--quiet")
    assert status == cli.CERTIFIED and out.startswith("poses: certified optimum")


def test_bad_input_exits_2(tmp_path, capsys):
    singular = tmp_path / "singular.g2o"
    singular.write_text(
        "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\n"
        "EDGE_SE2 0 1 1 0 0.1 1 0 0 1 0 1\n"
        "EDGE_SE2 1 0 -1 0 -0.1 1 1 0 1 0 1\n"
    )  # translation block [[1,1],[1,1]]
    status, out, err = solve(capsys, singular)
    assert status == cli.BAD_INPUT and out == ""
    assert (
        f"shonan: error: {singular}:4: the translation block of the information is not "
        "positive definite"
    ) in err
    malformed = tmp_path / "bad.g2o"
    malformed.write_text("VERTEX_SE2 0 0 0 0\nEDGE_SE2 0 1 1 0 abc 1 0 0 1 0 1\n")
    status, out, err = solve(capsys, malformed)
    assert status == cli.BAD_INPUT and out == "" and f"{malformed}:2: " in err
    status, _, err = solve(capsys, local("sesync:tinyGrid3D"), "--p-max", 2)
    assert status == cli.BAD_INPUT and "--p-max 2 is below d = 3" in err
    status, _, err = solve(capsys, local("sesync:tinyGrid3D"), "--rtol", -1)
    assert status == cli.BAD_INPUT and "rtol and atol must be finite and >= 0" in err


def test_not_certified_exits_1(capsys):
    status, out, _ = solve(capsys, local("sesync:tinyGrid3D"), "--rtol", 0, "--atol", 0, "--quiet")
    assert status == cli.NOT_CERTIFIED and "certified optimum" not in out
    assert out.startswith("poses: ") and "F = " in out


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs Linux's /dev/full")
def test_output_failure_exits_3(capsys):
    status, out, err = solve(capsys, local("sesync:tinyGrid3D"), "--out", "/dev/full", "--quiet")
    assert status == cli.OUTPUT_FAILED and out.startswith("poses: certified optimum")
    assert "writing its output failed" in err and "No space left" in err


@pytest.mark.e2e
def test_python_m_shonan_gtsam(tmp_path):
    """The command as a user runs it, in a subprocess."""
    run = subprocess.run(
        [sys.executable, "-m", "shonan_gtsam", "solve", str(local("sesync:tinyGrid3D")), "--poses"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert run.returncode == 0, run.stderr
    assert SUMMARY.fullmatch(run.stdout.strip()), run.stdout
    assert "reading " in run.stderr and "SE(3) poses" in run.stderr


@pytest.mark.parametrize("command", ["poses", "robust"])
def test_threads_reach_the_options(command, monkeypatch, capsys):
    """``--threads N`` with ``--poses`` is PoseOptions.threads, with ``shonan robust`` the
    inner problems' (RobustOptions.inner.threads)."""
    import shonan_gtsam.poses
    import shonan_gtsam.robust

    module = shonan_gtsam.poses if command == "poses" else shonan_gtsam.robust
    entry = solve_poses if command == "poses" else shonan_gtsam.robust.solve_robust
    seen = []

    def recorded(problem, options, **callbacks):
        seen.append(options.threads if command == "poses" else options.inner.threads)
        return entry(problem, options, **callbacks)

    monkeypatch.setattr(module, entry.__name__, recorded)
    path = str(local("sesync:tinyGrid3D"))
    arguments = ["solve", path, "--poses"] if command == "poses" else ["robust", path]
    cli.main([*arguments, "--threads", "1", "--quiet"])
    capsys.readouterr()
    assert seen == [1]
