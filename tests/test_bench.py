"""Every benchmark suite runs (``--quick``: tiny inputs, a few seconds each); the scale
suite's report, exponent fit and limits."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import BENCHMARKS, lab_env

SHONAN = str(Path(sys.executable).with_name("shonan"))


@pytest.mark.e2e
@pytest.mark.parametrize(
    "suite, expected",
    [
        (
            "core",
            [
                "pose3example-grid  native ",
                "pose3example-grid  gtsam ",
                "scaling run: 2D SLAM-like",
                "slam2d      3000 ",
            ],
        ),
        ("factor", ["per-factor linearize, p = 5, d = 3 (median of 5 x 200 calls)"]),
        ("averaging", ["multiple rotation averaging on pose3example-grid"]),
    ],
)
def test_bench_suite_runs_quick(suite, expected, tmp_path):
    run = subprocess.run(
        [SHONAN, "bench", suite, "--quick"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
        env=lab_env(),
    )
    assert run.returncode == 0, run.stderr
    for line in expected:
        assert line in run.stdout


SESYNC_LINE = (
    "SESYNC_RESULT status=GlobalOpt n=9 m=11 d=3 r=5 Fxhat=18.51938687307435 "
    "SDPval=18.519386873074389 trLambda=18.519386873074392 "
    "subopt=-4.2632564145606011e-14 gradnorm=0.00295666 t_read=0.000253 "
    "t_construct=0.000609 t_sesync=0.001000 t_init=0.000000 t_solve_wall=0.001467 "
    "t_total=0.002328 levels=1 escape_curv_last=0"
)


def fake_sesync(folder: Path) -> Path:
    """A stand-in for sesync_rot: logs its arguments, prints a SESYNC_RESULT line with
    t_total 2 (4 with --tight) and Fxhat 17 (16 with --tight)."""
    script = folder / "sesync_rot"
    script.write_text(f"""#!/bin/sh
echo "$@ OMP=$OMP_NUM_THREADS" >> {folder / "calls.txt"}
case "$*" in *--tight*) t=4; f=16;; *) t=2; f=17;; esac
echo "some SE-Sync output"
echo "SESYNC_RESULT status=GlobalOpt n=9 m=11 d=3 Fxhat=$f t_read=0.1 t_total=$t"
""")
    script.chmod(0o755)
    return script


@pytest.mark.e2e
def test_bench_posegraph_quick_with_a_fake_sesync(tmp_path):
    """``posegraph --quick --sesync FAKE``: the fake runs on the original file with
    --threads 1 (and --tight) under one OpenMP thread; its t_total and Fxhat fill the row."""
    from shonan_gtsam import datasets

    fake = fake_sesync(tmp_path)
    env = lab_env({key: value for key, value in os.environ.items() if key != "SHONAN_SESYNC"})
    run = subprocess.run(
        [SHONAN, "bench", "posegraph", "--quick", "--sesync", str(fake)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
        env=env,
    )
    assert run.returncode == 0, run.stderr
    assert f"- SE-Sync: {fake} --threads 1" in run.stdout
    try:
        path = datasets.load("sesync:tinyGrid3D", download=False)
    except FileNotFoundError:
        assert "tinyGrid3D: not found locally" in run.stdout
        return
    cells = next(
        line for line in run.stdout.splitlines() if line.startswith("| tinyGrid3D |")
    ).split(" | ")
    assert cells[1:3] == ["9", "11"] and cells[4:6] == ["2.000", "4.000"]
    assert cells[11:13] == ["17", "16"] and cells[-2] == "CERTIFIED"
    calls = (tmp_path / "calls.txt").read_text().splitlines()
    assert calls == [f"{path} --threads 1 OMP=1", f"{path} --threads 1 --tight OMP=1"]


def test_bench_posegraph_without_sesync_skips_its_columns(monkeypatch, capsys):
    from shonan_bench.posegraph import bench_posegraph, sesync_binary

    monkeypatch.delenv("SHONAN_SESYNC", raising=False)
    rows = bench_posegraph(["tinyGrid3D"], repeats=1)
    out = capsys.readouterr().out
    assert "SE-Sync columns skipped: no sesync_rot binary (--sesync PATH or SHONAN_SESYNC)" in out
    assert all("sesync" not in row for row in rows.values())
    monkeypatch.setenv("SHONAN_SESYNC", "/nonexistent/sesync_rot")
    assert sesync_binary() == (
        None,
        "SE-Sync columns skipped: '/nonexistent/sesync_rot' is not an executable file",
    )


def test_parse_sesync_result_line():
    from shonan_bench.posegraph import parse_sesync

    earlier = "SESYNC_RESULT status=SaddlePoint t_total=9"
    result = parse_sesync(f"Solving...\n{earlier}\n{SESYNC_LINE}\n")
    assert result["status"] == "GlobalOpt"
    assert result["Fxhat"] == 18.51938687307435 and result["t_total"] == 0.002328
    assert result["n"] == 9.0 and result["subopt"] == -4.2632564145606011e-14
    with pytest.raises(ValueError, match="no SESYNC_RESULT line"):
        parse_sesync("Segmentation fault\n")


@pytest.mark.parametrize("name", ["pose3example-grid.txt", "noisyToyGraph.txt"])
def test_bench_posegraph_objective_at_gtsam_values_is_F(name):
    """F at a Values (GTSAM's result in the bench) is PoseProblem.cost: our certified poses
    as gtsam.Values give back our F (the Pose3 / Pose2 layout of extractPose3 / 2)."""
    import gtsam

    from shonan_bench.posegraph import objective
    from shonan_gtsam.poses import PoseProblem, solve_poses

    path = gtsam.findExampleDataFile(name)
    result = solve_poses(path)
    assert objective(PoseProblem.from_g2o(path), result.values()) == pytest.approx(
        result.cost, rel=1e-10
    )


@pytest.mark.e2e
def test_bench_module_entry_point(tmp_path):
    run = subprocess.run(
        [sys.executable, "-m", "shonan_bench", "factor", "--quick"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
        env=lab_env(),
    )
    assert run.returncode == 0, run.stderr
    assert "gtsam.ShonanFactor3 (C++)" in run.stdout


def test_shonan_bench_finds_the_benchmarks_or_says_where_they_are(tmp_path, monkeypatch, capsys):
    """``shonan bench`` runs shonan_bench where it is importable (PYTHONPATH=benchmarks), else
    from benchmarks/ in the package's source tree (an editable install), else exits 2 with
    one line saying where the benchmarks live."""
    importable = subprocess.run(
        [SHONAN, "bench", "--help"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
        env=lab_env(),
    )
    assert importable.returncode == 0 and "  posegraph " in importable.stdout
    code = (
        "import sys; from pathlib import Path; from shonan_gtsam import cli; "
        "print(cli._benchmarks(Path(sys.argv[1])), "
        "cli._benchmarks(Path(sys.argv[2])).__module__)"
    )
    env = {key: value for key, value in os.environ.items() if key != "PYTHONPATH"}
    source_tree = subprocess.run(
        [sys.executable, "-c", code, tmp_path, BENCHMARKS.parent],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
        env=env,
    )
    assert source_tree.returncode == 0, source_tree.stderr
    assert source_tree.stdout.split() == ["None", "shonan_bench"]
    from shonan_gtsam import cli

    monkeypatch.setitem(sys.modules, "shonan_bench", None)  # importable nowhere
    assert cli._run_bench(["core"], tmp_path) == 2
    message = capsys.readouterr().err
    assert message.count("\n") == 1 and "repository's benchmarks/" in message
    assert "PYTHONPATH=benchmarks shonan bench SUITE` from the repository root" in message


def test_bench_robust_rows(tmp_path):
    """The --json schema of ``shonan bench robust``, on a tiny graph; ours certified."""
    import json

    from shonan_bench import robust as bench

    rows = bench.bench_robust(
        quick=True, sizes=(30,), fractions=(0.0, 0.2), progress=lambda line: None
    )
    keys = {"method", "peer", "outlier_fraction", "n", "median_deg", "mean_deg", "seconds"}
    assert all(keys <= set(row) for row in rows)
    json.dumps(rows)
    ours = [row for row in rows if not row["peer"]]
    assert {row["method"] for row in ours} == {
        "irls-gm",
        "irls-gm-weighted",
        "gnc-tls",
        "irls-huber",
        "irls-l1/2-weighted",
        "SL",
        "SL-inliers-only",
    }
    assert all(row["certified"] for row in ours)
    assert all(
        row["inner_certified"] == row["inner_problems"] for row in ours if "inner_problems" in row
    )
    clean = [row for row in ours if row["outlier_fraction"] == 0.0]
    assert max(row["median_deg"] for row in clean) < 1.0


def test_bench_robust_variants_option(tmp_path, capsys):
    """--variants runs only the named robust variants (besides SL, SL on the inliers and the
    peers); an unknown name is a usage error naming the known ones."""
    from shonan_bench import robust as bench

    out = tmp_path / "rows.json"
    bench.main(
        [
            "--sizes",
            "30",
            "--sigmas",
            "1",
            "--fractions",
            "0.1",
            "--variants",
            "irls-l1/2-weighted",
            "--json",
            str(out),
        ]
    )
    ours = {row["method"] for row in json.loads(out.read_text()) if not row["peer"]}
    assert ours == {"irls-l1/2-weighted", "SL", "SL-inliers-only"}
    with pytest.raises(SystemExit) as error:
        bench.main(["--variants", "irls-l1/2-weighted", "irls-gm5"])
    assert error.value.code == 2
    assert "unknown robust variants ['irls-gm5']" in capsys.readouterr().err
    assert bench.chosen_variants(["gnc-tls", "irls-gm"]) == [
        ("gm", "irls", "inliers"),
        ("tls", "gnc", "inliers"),
    ]


@pytest.mark.parametrize("peer", ["pytheia-robust", "pycolmap"])
def test_robust_peers_conventions(peer):
    """Each peer's reading of R_ij and of its output, checked against ground truth."""
    import math

    from shonan_bench import robust as bench
    from shonan_gtsam import synthetic
    from shonan_gtsam.accuracy import accuracy

    package, run = bench.PEERS[peer]
    pytest.importorskip(package)
    problem, truth = synthetic.sfm_graph(40, 300, math.radians(1), 0.0, seed=2)
    assert accuracy(run(problem), truth).median_deg < 0.5


def test_scale_suite_writes_json_and_plot(tmp_path):
    from shonan_bench import scale

    out, figure = tmp_path / "scale.json", tmp_path / "scale.png"
    scale.main(
        ["--families", "slam2d", "--sizes", "40", "80", "--json", str(out), "--plot", str(figure)]
    )
    report = json.loads(out.read_text())
    assert set(report) == {"cases", "exponents", "families", "machine"}
    assert [(c["n"], c["solver"]) for c in report["cases"]] == [
        (40, "ours"),
        (40, "gtsam"),
        (80, "ours"),
        (80, "gtsam"),
    ]
    for case in report["cases"]:
        assert case["family"] == "slam2d" and case["d"] == 2 and case["m"] >= case["n"] - 1
        assert case["peak_rss_mb"] >= case["rss_imports_mb"] > 0
        assert case["total"] == pytest.approx(case["read"] + case["solve"])
        if case["solver"] == "ours":
            assert case["status"] == "CERTIFIED" and case["certified"] and case["p"] >= 2
            assert min(case[k] for k in ("init", "lm", "certificate")) >= 0
            cost = scale.units(case)
            assert case["unit"] > 0 and set(cost) == {"init", "lm", "certificate", "solve"}
            assert cost["solve"] == pytest.approx(case["solve"] / case["unit"])
        else:
            assert "unit" not in case and scale.units(case) == {}
            assert case["status"] == "ESTIMATED" and case["certified"] is None
    exponents = {(e["family"], e["solver"], e["quantity"]): e for e in report["exponents"]}
    assert {("slam2d", "ours", "total"), ("slam2d", "gtsam", "total")} <= set(exponents)
    assert exponents["slam2d", "ours", "total"]["sizes"] == [40, 80]
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_unit_of_cost_is_one_damped_step_of_the_level_system():
    """``level_unit`` times what a damped step at level d does: linearize, factor,
    solve; the same step by hand takes as long, within a wide margin."""
    import time

    from shonan_bench.worker import level_unit
    from shonan_gtsam import synthetic
    from shonan_gtsam.native import level_solver

    problem, truth = synthetic.slam_graph(2000, 3, 0.05, seed=0)
    unit = level_unit(problem, truth)
    solver = level_solver(problem, 3)
    start = time.perf_counter()
    solver.linearize(truth, False)
    assert solver.solve(1e-6).shape == (problem.n, 3)
    assert 0 < unit < 10 * (time.perf_counter() - start) + 0.05


def test_scale_fitted_exponent_is_the_log_log_slope():
    from shonan_bench.scale import fit_exponents, format_exponents

    sizes = [1_000, 10_000, 100_000]
    cases = [
        dict(
            family="sfm",
            solver="gtsam",
            n=n,
            status="ESTIMATED",
            total=2e-6 * n**1.5,
            read=1e-7 * n,
            solve=2e-6 * n**1.5 - 1e-7 * n,
        )
        for n in sizes
    ]
    cases.append(dict(family="sfm", solver="gtsam", n=10**6, status="TIMEOUT"))  # left out
    cases += [
        dict(
            family="random",
            solver="ours",
            n=n,
            status="CERTIFIED",
            total=t,
            read=t,
            init=t,
            lm=t,
            certificate=t,
        )
        for n, t in ((10, 1.0), (100, 100.0))
    ]
    cases.append(dict(family="random", solver="ours", n=1000, status="FAILED"))
    fits = {(e["family"], e["solver"], e["quantity"]): e for e in fit_exponents(cases)}
    assert fits["sfm", "gtsam", "total"]["exponent"] == pytest.approx(1.5, abs=1e-12)
    assert fits["sfm", "gtsam", "read"]["exponent"] == pytest.approx(1.0, abs=1e-12)
    assert fits["sfm", "gtsam", "total"]["sizes"] == sizes
    assert fits["random", "ours", "lm"]["exponent"] == pytest.approx(2.0, abs=1e-12)
    assert "sfm     gtsam  time ~ n^1.50" in format_exponents(list(fits.values()))[0]
    noisy = [dict(c, total=c["total"] * f) for c, f in zip(cases[:3], (1.1, 0.9, 1.1))]
    x, y = np.log(sizes), np.log([c["total"] for c in noisy])
    assert fit_exponents(noisy)[0]["exponent"] == pytest.approx(np.polyfit(x, y, 1)[0])


def test_scale_stops_a_solver_at_its_time_limit():
    from shonan_bench.scale import bench_scale

    lines = []
    report = bench_scale(["sfm"], [30, 60], gtsam_limit=0.001, limit=0.001, progress=lines.append)
    assert [(c["n"], c["solver"], c["status"]) for c in report["cases"]] == [
        (30, "ours", "TIMEOUT"),
        (30, "gtsam", "TIMEOUT"),
    ]  # not run at n = 60
    assert report["exponents"] == [] and "TIMEOUT after 0 s" in lines[0]


def test_scale_skips_a_size_whose_linear_extrapolation_passes_the_limit():
    from shonan_bench.scale import _worth_running

    done = dict(status="CERTIFIED", n=1_000, total=5.0)
    assert _worth_running(None, 1_000, 600) and not _worth_running(None, 1_000, 0)
    assert _worth_running(done, 100_000, 600)  # >= 500 s: still tried
    assert not _worth_running(dict(done, total=10.0), 100_000, 600)  # >= 1000 s: never
    assert not _worth_running(dict(status="TIMEOUT", n=1_000), 10_000, 600)
