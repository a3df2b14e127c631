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
