"""Issue 17.7: Problem.from_arrays / from_graph on adversarial input, in a child process
(tests/fuzz_cases.py): it must exit normally, and every rejected case must raise ValueError
(huge ids, int64 overflow, NaN/inf anywhere, empty graphs, keys near 2^63, wrong dtypes
and shapes)."""

import collections
import json
import pathlib
import subprocess
import sys

import pytest

pytestmark = pytest.mark.e2e  # every test here runs a subprocess

HERE = pathlib.Path(__file__).parent


def _fuzz(count: int, seed: int):
    run = subprocess.run(
        [sys.executable, str(HERE / "fuzz_cases.py"), str(count), str(seed)],
        capture_output=True,
        text=True,
        timeout=1800,
        cwd=HERE,
    )
    lines = [json.loads(line) for line in run.stdout.splitlines()]
    last = lines[-1]["case"] if lines else None
    assert run.returncode == 0, f"crashed after case {last!r}: {run.stderr[-2000:]}"
    outcomes = collections.Counter(line["outcome"] for line in lines)
    unclear = [line for line in lines if line["outcome"] not in ("ok", "ValueError")]
    assert not unclear, unclear[:10]
    return outcomes


def test_fuzz_from_arrays_and_from_graph():
    outcomes = _fuzz(count=50, seed=0)
    assert outcomes["ValueError"] > 100 and outcomes["ok"] > 10


@pytest.mark.slow
def test_fuzz_wide():
    _fuzz(count=3000, seed=1)
