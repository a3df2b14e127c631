"""Issue 25 items 4, 7, 8, 10: one way in (solve, solve_robust, the CLI take the same inputs and
the options their messages name), keys as the user wrote them, bad noise input, smaller CLI
and API fixes."""

import dataclasses
import json
import re
import subprocess
import sys
from pathlib import Path

import gtsam
import numpy as np
import pytest

import shonan_gtsam as sg
from conftest import bundled
from shonan_gtsam import robust
from shonan_gtsam.synthetic import sfm_graph

README = Path(__file__).resolve().parents[1] / "README.md"
EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def shonan(*args, cwd):
    return subprocess.run(
        [sys.executable, "-m", "shonan_gtsam", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=cwd,
    )


def x(j: int) -> int:
    return gtsam.Symbol("x", j).key()


def rot3_chain(n=4, keys=x, sigmas=None, prior=False):
    """BetweenFactorRot3 on a cycle of n keys (noise-free-ish measurements)."""
    rng = np.random.default_rng(0)
    R = [gtsam.Rot3.Expmap(rng.standard_normal(3)) for _ in range(n)]
    model = (
        gtsam.noiseModel.Isotropic.Sigma(3, 0.1)
        if sigmas is None
        else gtsam.noiseModel.Diagonal.Sigmas(np.asarray(sigmas, float))
    )
    graph = gtsam.NonlinearFactorGraph()
    for i in range(n):
        j = (i + 1) % n
        graph.add(gtsam.BetweenFactorRot3(keys(i), keys(j), R[i].between(R[j]), model))
    if prior:
        graph.add(gtsam.PriorFactorRot3(keys(0), R[0], gtsam.noiseModel.Isotropic.Sigma(3, 0.1)))
    return graph


def write_egs(path: Path, problem: sg.Problem) -> Path:
    """A 1DSfM EGs.txt of a problem's measurements (R as printed = R_ij, t = 0)."""
    lines = [
        " ".join(
            [str(int(problem.keys[i])), str(int(problem.keys[j]))]
            + [f"{v:.12f}" for v in R.ravel()]
            + ["0", "0", "0"]
        )
        for (i, j), R in zip(problem.edges, problem.rotations)
    ]
    path.write_text("\n".join(lines) + "\n")
    return path


# ---------------------------------------------------------------- item 4: one way in
def test_solve_takes_the_reduction_its_error_names():
    graph = rot3_chain(sigmas=[0.1, 0.2, 0.3])
    with pytest.raises(ValueError, match="reduction='trace'"):
        sg.solve(graph)
    result = sg.solve(graph, reduction="trace")
    assert result.certified
    with pytest.raises(ValueError, match="reduction must be None or 'trace'"):
        sg.solve(graph, reduction="mean")
    with pytest.raises(ValueError, match="reduction applies to gtsam graphs"):
        sg.solve(bundled("pose3example-grid.txt"), reduction="trace")
    factors = [graph.at(k) for k in range(graph.size())]
    assert sg.solve(factors, reduction="trace").cost == pytest.approx(result.cost, rel=1e-9)


def test_solve_robust_takes_what_solve_takes():
    path = bundled("pose3example-grid.txt")
    by_problem = robust.solve_robust(sg.Problem.from_g2o(path))
    by_path = robust.solve_robust(path)
    assert by_path.loss == pytest.approx(by_problem.loss, rel=1e-9)
    by_name = robust.solve_robust("gtsam:pose3example-grid")
    assert by_name.loss == pytest.approx(by_problem.loss, rel=1e-9)
    graph = rot3_chain(n=5)
    from_graph = robust.solve_robust(graph)
    assert from_graph.certified
    from_list = robust.solve_robust([graph.at(k) for k in range(graph.size())])
    assert from_list.loss == pytest.approx(from_graph.loss, rel=1e-9)
    with pytest.raises(ValueError, match="reduction='trace'"):
        robust.solve_robust(rot3_chain(sigmas=[0.1, 0.2, 0.3]))
    assert robust.solve_robust(rot3_chain(sigmas=[0.1, 0.2, 0.3]), reduction="trace").certified
    with pytest.raises(TypeError, match="solve_robust"):
        robust.solve_robust(3.5)


def test_view_graph_file_reads_through_as_problem(tmp_path):
    problem, _ = sfm_graph(30, 120, 0.02, 0.1, seed=1)
    egs = write_egs(tmp_path / "EGs.txt", problem)
    read = sg.methods.as_problem(egs)
    assert (read.n, read.m) == (problem.n, problem.m)
    np.testing.assert_allclose(read.rotations, problem.rotations, atol=1e-9)
    assert robust.solve_robust(str(egs)).certified


@pytest.mark.e2e
def test_shonan_solve_refuses_a_view_graph_naming_shonan_robust(tmp_path):
    problem, _ = sfm_graph(30, 120, 0.02, 0.1, seed=1)
    egs = write_egs(tmp_path / "EGs.txt", problem)
    run = shonan("solve", egs, cwd=tmp_path)
    assert run.returncode == 2 and run.stdout == ""
    assert "view graph" in run.stderr and "shonan robust" in run.stderr
    assert "unknown tag" not in run.stderr


@pytest.mark.e2e
def test_shonan_robust_command(tmp_path):
    problem, _ = sfm_graph(30, 120, 0.02, 0.2, seed=1)
    egs = write_egs(tmp_path / "EGs.txt", problem)
    run = shonan(
        "robust",
        egs,
        "--loss",
        "gm",
        "--scale-deg",
        "5",
        "--inlier-deg",
        "10",
        "--summary-json",
        "s.json",
        "--rotations-csv",
        "R.csv",
        cwd=tmp_path,
    )
    assert run.returncode == 0, run.stderr
    assert re.match(r"irls-gm: \d+/120 inliers", run.stdout)
    assert "EGs.txt: n = 30, m = 120" in run.stderr
    summary = json.loads((tmp_path / "s.json").read_text())
    assert summary["method"] == "irls-gm" and summary["certified"] is True
    assert summary["final"]["status"] == "CERTIFIED" and summary["inliers"] <= 120
    rows = (tmp_path / "R.csv").read_text().splitlines()
    assert rows[0].startswith("key,r11") and len(rows) == 31
    quiet = shonan("robust", egs, "--quiet", cwd=tmp_path)
    assert quiet.returncode == 0 and quiet.stderr == ""
    help_text = shonan("robust", "--help", cwd=tmp_path).stdout
    for option in (
        "--loss",
        "--scheme",
        "--start",
        "--scale-deg",
        "--inlier-deg",
        "--final",
        "--max-iterations",
        "--time-limit",
        "--summary-json",
        "--rotations-csv",
    ):
        assert option in help_text, option
    bad = shonan("robust", egs, "--scale-deg", "0", cwd=tmp_path)
    assert bad.returncode == 2 and "scale_deg" in bad.stderr and "Traceback" not in bad.stderr


# ---------------------------------------------------------------- item 7: keys as written
def test_key_text_prints_symbols_as_gtsam_does():
    from shonan_gtsam.graph import key_text

    assert key_text(x(0)) == "x0" == gtsam.DefaultKeyFormatter(x(0))
    assert key_text(gtsam.Symbol("l", 12345).key()) == "l12345"
    assert key_text(7) == "7" and key_text(-3) == "-3" and key_text(np.int64(5)) == "5"


def test_anchor_takes_a_symbol_and_errors_print_symbols():
    graph = rot3_chain(n=4)
    result = sg.solve(graph, anchor=gtsam.Symbol("x", 2))
    k = int(np.flatnonzero(result.keys == x(2))[0])
    np.testing.assert_array_equal(result.rotations[k], np.eye(3))  # exactly the gauge
    with pytest.raises(ValueError, match=r"anchor y9 is not a key"):
        sg.solve(graph, anchor=gtsam.Symbol("y", 9))
    with pytest.raises(ValueError, match=r"anchor y9 is not a key"):
        sg.solve(graph, anchor=gtsam.Symbol("y", 9).key())
    missing = gtsam.Values()
    missing.insert(x(0), gtsam.Rot3())
    with pytest.raises(ValueError, match=r"x1"):
        sg.solve(graph, init=missing)


def test_summary_prints_symbol_keys():
    graph = rot3_chain(n=3)
    other = rot3_chain(n=3, keys=lambda j: gtsam.Symbol("l", j).key())
    for k in range(other.size()):
        graph.add(other.at(k))
    text = sg.solve(graph).summary()
    assert "[x0, x1, x2]" in text and "[l0, l1, l2]" in text
    assert str(x(0)) not in text


@pytest.mark.e2e
def test_cli_anchor_takes_a_symbol_name(tmp_path):
    path = tmp_path / "symbols.g2o"  # pose3example-grid with keys x0, x1, ...
    lines = []
    for line in Path(bundled("pose3example-grid.txt")).read_text().splitlines():
        fields = line.split()
        count = 1 if fields[0].startswith("VERTEX") else 2
        fields[1 : 1 + count] = [str(x(int(k))) for k in fields[1 : 1 + count]]
        lines.append(" ".join(fields))
    path.write_text("\n".join(lines) + "\n")
    run = shonan("solve", path, "--anchor", "x2", "--rotations-csv", "R.csv", cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    row = next(r for r in (tmp_path / "R.csv").read_text().splitlines() if r.startswith(f"{x(2)},"))
    np.testing.assert_allclose(np.array(row.split(",")[1:], float), np.eye(3).ravel(), atol=1e-12)
    bad = shonan("solve", path, "--anchor", "y9", cwd=tmp_path)
    assert bad.returncode == 2 and "anchor y9 is not a key" in bad.stderr
    word = shonan("solve", path, "--anchor", "xy", cwd=tmp_path)
    assert word.returncode == 2 and "neither an integer key nor a gtsam Symbol" in word.stderr


# ---------------------------------------------------------------- item 8: bad noise input
def test_nan_or_inf_in_a_measured_pose_is_rejected_naming_factor_and_keys():
    model = gtsam.noiseModel.Isotropic.Sigma(6, 0.1)
    for t, R in (
        (np.array([np.nan, 0.0, 0.0]), np.eye(3)),
        (np.zeros(3), np.diag([1.0, 1.0, np.inf])),
    ):
        graph = gtsam.NonlinearFactorGraph()
        graph.add(gtsam.BetweenFactorPose3(x(0), x(1), gtsam.Pose3(), model))
        graph.add(gtsam.BetweenFactorPose3(x(1), x(2), gtsam.Pose3(gtsam.Rot3(R), t), model))
        with pytest.raises(ValueError, match=r"factor 1, keys x1, x2 .*not finite"):
            sg.Problem.from_graph(graph)
    prior = gtsam.NonlinearFactorGraph()
    prior.add(
        gtsam.PriorFactorPose3(x(0), gtsam.Pose3(gtsam.Rot3(), np.array([0, np.inf, 0])), model)
    )
    with pytest.raises(ValueError, match=r"factor 0, keys x0 .*not finite"):
        sg.Problem.from_graph(prior)


def test_constrained_noise_is_refused_with_a_hint():
    graph = rot3_chain(n=3)
    graph.add(gtsam.PriorFactorRot3(x(0), gtsam.Rot3(), gtsam.noiseModel.Constrained.All(3)))
    with pytest.raises(
        ValueError,
        match=r"constrained noise models are not supported "
        r"\(factor 3, keys x0\): use a small sigma",
    ):
        sg.solve(graph)


# ---------------------------------------------------------------- item 10: smaller
def test_levels_below_d_are_rejected():
    problem = sg.Problem.from_g2o(bundled("pose3example-grid.txt"))
    with pytest.raises(ValueError, match=r"p_max = 2 is below d = 3"):
        sg.solve(problem, p_max=2)
    with pytest.raises(ValueError, match=r"p_min = 2 is below d = 3"):
        sg.solve(problem, p_min=2)
    with pytest.raises(ValueError, match=r"p_max = 4 is below p_min = 5"):
        sg.solve(problem, method="SA", p_max=4)
    with pytest.raises(ValueError, match=r"p_max must be an integer"):
        sg.solve(problem, p_max=4.5)
    assert sg.solve(problem, method="S3").p == 3


@pytest.mark.e2e
def test_quiet_prints_nothing_on_stderr(tmp_path):
    run = shonan("solve", "gtsam:pose3example-grid", "--quiet", cwd=tmp_path)
    assert run.returncode == 0 and run.stderr == ""
    assert run.stdout.startswith("SL: certified optimum")


@pytest.mark.e2e
def test_memory_error_names_the_cli_flags(tmp_path):
    run = shonan(
        "solve",
        "gtsam:pose3example-grid",
        "--eigensolver",
        "direct",
        "--memory-budget",
        "1e-9",
        cwd=tmp_path,
    )
    assert run.returncode == 2
    assert "--eigensolver iterative" in run.stderr and "eigensolver='" not in run.stderr


def test_csv_writes_no_negative_zero(tmp_path):
    problem = sg.Problem.from_g2o(bundled("pose3example-grid.txt"))
    solved = sg.solve(problem, anchor=0)
    rotations = solved.rotations.copy()
    rotations[0] = np.where(np.eye(3) == 1, 1.0, -0.0)
    result = dataclasses.replace(solved, rotations=rotations)
    assert np.signbit(result.rotations[0, 0, 1])
    sg.io.write_report(tmp_path / "R.csv", result)
    fields = [
        f for row in (tmp_path / "R.csv").read_text().splitlines()[1:] for f in row.split(",")
    ]
    assert "-0" not in fields and "0" in fields


@pytest.mark.e2e
@pytest.mark.parametrize("command", ["solve", "robust"])
def test_readme_synopsis_lists_every_option(tmp_path, command):
    help_text = shonan(command, "--help", cwd=tmp_path).stdout
    options = sorted(set(re.findall(r"^\s+(--[a-z-]+)", help_text, re.M)) - {"--help"})
    synopsis = re.search(rf"`shonan {command} INPUT\|NAME(.*?)`", README.read_text(), re.S).group(1)
    if command == "solve":
        assert "--eigensolver" in options and "--memory-budget" in options
    missing = [option for option in options if f"[{option}" not in synopsis]
    assert not missing, missing


def test_compare_methods_runs_every_method(tmp_path):
    source = (EXAMPLES / "compare_methods.py").read_text()
    namespace = {}
    exec(compile(source.split("def main")[0], "compare_methods.py", "exec"), namespace)
    assert set(namespace["METHODS"]) == set(sg.PRESETS) | set(sg.BASELINES)
    assert 'set_yscale("log")' in source


def test_single_level_plot_writes_its_values(tmp_path, monkeypatch):
    pytest.importorskip("matplotlib")
    import matplotlib.pyplot as plt

    from shonan_gtsam.plot import staircase_figure

    result = sg.solve(bundled("pose3example-grid.txt"), eigenpair=True)
    assert len(result.levels) == 1
    figures = []
    monkeypatch.setattr(plt, "close", figures.append)
    staircase_figure(result, tmp_path / "one.png")
    texts = " | ".join(t.get_text() for axes in figures[0].axes for t in axes.texts)
    assert "f = 82.11" in texts and "lambda_min = " in texts
    assert "proven lower bound = " in texts and "LM iterations" in texts
    assert (tmp_path / "one.png").stat().st_size > 0


def test_the_readme_rebuild_recipe_installs_the_build_requirements():
    """Issue 25 item 11: the README's rebuild without isolation reuses ``build-dir``; its
    ``pip install`` names every requirement of ``[build-system]`` (so it stays buildable)."""
    pyproject = (README.parent / "pyproject.toml").read_text()  # no tomllib on Python 3.10
    assert re.search(r'^build-dir = "build/', pyproject, re.M)
    requires = re.search(r"^requires = \[(.*)\]$", pyproject, re.M).group(1)
    recipe = re.search(
        r"```bash\n(pip install [^\n]*)\npip install --no-build-isolation "
        r"\"\.\[test\]\"\n```",
        README.read_text(),
    )
    assert recipe, "the README's rebuild recipe"
    named = set(recipe.group(1).split()[2:])
    for requirement in re.findall(r'"([\w-]+)', requires):
        assert requirement in named, requirement


def test_shonan_robust_defaults_are_solve_robusts():
    """One place for the robust options' defaults: the CLI's are ``RobustOptions``' (the
    certificate's tolerance its inner ``SolveOptions``')."""
    import argparse
    import dataclasses

    from shonan_gtsam.cli import _robust_parser
    from shonan_gtsam.options import RobustOptions

    parser = argparse.ArgumentParser()
    args = vars(_robust_parser(parser.add_subparsers()).parse_args(["graph.txt"]))
    defaults = RobustOptions()
    for name, value in {
        **dataclasses.asdict(defaults.inner),
        **dataclasses.asdict(defaults),
    }.items():
        if name in args:
            assert args[name] == value, name
    assert {"loss", "init", "final", "components", "time_limit", "step_tol", "rtol", "atol"} <= set(
        args
    )
    former = vars(
        _robust_parser(argparse.ArgumentParser().add_subparsers()).parse_args(
            ["graph.txt", "--start", "tree", "--tol", "0.01"]
        )
    )
    assert former["init"] == "tree" and former["step_tol"] == 0.01
