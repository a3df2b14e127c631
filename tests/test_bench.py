"""Every benchmark suite runs (``--quick``: tiny inputs, a few seconds each)."""
import subprocess
import sys
from pathlib import Path

import pytest

SHONAN = str(Path(sys.executable).with_name("shonan"))


@pytest.mark.parametrize("suite, expected", [
    ("core", "pose3example-grid: GTSAM FAST-Sync / ours = "),
    ("factor", "per-factor linearize, p = 5, d = 3 (median of 5 x 200 calls)"),
    ("averaging", "multiple rotation averaging on pose3example-grid"),
    ("posegraph", "tinyGrid3D"),
])
def test_bench_suite_runs_quick(suite, expected, tmp_path):
    run = subprocess.run([SHONAN, "bench", suite, "--quick"], capture_output=True, text=True,
                         timeout=120, cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    assert expected in run.stdout


def test_bench_module_entry_point(tmp_path):
    run = subprocess.run([sys.executable, "-m", "shonan_gtsam.bench", "factor", "--quick"],
                         capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    assert "gtsam.ShonanFactor3 (C++)" in run.stdout


def test_bench_robust_rows(tmp_path):
    """The --json schema of ``shonan bench robust``, on a tiny graph; ours certified."""
    import json

    from shonan_gtsam.bench import robust as bench

    rows = bench.bench_robust(quick=True, sizes=(30,), fractions=(0.0, 0.2),
                              progress=lambda line: None)
    keys = {"method", "peer", "outlier_fraction", "n", "median_deg", "mean_deg", "seconds"}
    assert all(keys <= set(row) for row in rows)
    json.dumps(rows)
    ours = [row for row in rows if not row["peer"]]
    assert {row["method"] for row in ours} == {
        "irls-gm", "irls-gm-weighted", "gnc-tls", "irls-huber", "SL", "SL-inliers-only"}
    assert all(row["certified"] for row in ours)
    assert all(row["inner_certified"] == row["inner_problems"] for row in ours
               if "inner_problems" in row)
    clean = [row for row in ours if row["outlier_fraction"] == 0.0]
    assert max(row["median_deg"] for row in clean) < 1.0


@pytest.mark.parametrize("peer", ["pytheia-robust", "pycolmap"])
def test_robust_peers_conventions(peer):
    """Each peer's reading of R_ij and of its output, checked against ground truth."""
    import math

    from shonan_gtsam import synthetic
    from shonan_gtsam.accuracy import accuracy
    from shonan_gtsam.bench import robust as bench

    package, run = bench.PEERS[peer]
    pytest.importorskip(package)
    problem, truth = synthetic.sfm_graph(40, 300, math.radians(1), 0.0, seed=2)
    assert accuracy(run(problem), truth).median_deg < 0.5
