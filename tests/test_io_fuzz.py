"""Fuzzing of the pose-graph readers in child processes (issue 17): huge ids, int64 overflow,
long and 100 MB lines, binary garbage, truncated files, NaN/inf anywhere, empty files, keys
near 2^63. A crash (the child killed by a signal) or any exception but ``G2oFormatError``
fails. The cases are in ``fuzz_readers.py``; a fast slice runs by default, more under
``-m slow``.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.e2e  # every test here runs a subprocess

CHILD = Path(__file__).with_name("fuzz_readers.py")


def run_fuzz(tmp_path, seed: int, count: int, flags=()) -> dict:
    out = subprocess.run(
        [sys.executable, str(CHILD), str(seed), str(count), *flags],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=3000,
    )
    assert out.returncode >= 0, f"the reader crashed (signal {-out.returncode}):\n{out.stdout}"
    assert out.returncode == 0, out.stdout + out.stderr
    summary = json.loads(out.stdout.strip().splitlines()[-1])
    assert summary["cases"] == count and summary["parsed"] + summary["rejected"] == count
    return summary


def test_fuzz_readers_fast_slice(tmp_path):
    summary = run_fuzz(tmp_path, seed=0, count=300)
    assert summary["parsed"] > 0 and summary["rejected"] > 0


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_fuzz_readers_wide(tmp_path, seed):
    run_fuzz(tmp_path, seed=seed, count=3000)


@pytest.mark.slow
def test_fuzz_readers_100_mb_lines(tmp_path):
    run_fuzz(tmp_path, seed=4, count=40, flags=["--huge"])
