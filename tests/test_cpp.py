"""The C++ unit tests (cpp/tests): configured with ``-DSHONAN_BUILD_TESTS=ON``, built and run by
ctest, where cmake and the build requirements are installed (the test extra has them)."""

import importlib.util
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

pytestmark = [
    pytest.mark.e2e,
    pytest.mark.skipif(
        shutil.which("cmake") is None or importlib.util.find_spec("nanobind") is None,
        reason="needs cmake and nanobind (the test extra)",
    ),
]


def run(*command: str) -> subprocess.CompletedProcess:
    return subprocess.run(command, capture_output=True, text=True, timeout=600)


def test_cpp_unit_tests_pass(tmp_path):
    build = str(tmp_path / "build")
    steps = [
        (
            "cmake",
            "-S",
            str(ROOT),
            "-B",
            build,
            f"-DPython_EXECUTABLE={sys.executable}",
            "-DSHONAN_BUILD_TESTS=ON",
        ),
        ("cmake", "--build", build, "--target", "test_core"),
        ("ctest", "--test-dir", build, "--output-on-failure"),
    ]
    for step in steps:
        result = run(*step)
        assert result.returncode == 0, f"{' '.join(step)}:\n{result.stdout}\n{result.stderr}"
