"""Each example runs end to end on a small input."""
import subprocess
import sys
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_solve_g2o_example(tmp_path):
    run = subprocess.run([sys.executable, str(EXAMPLES / "solve_g2o.py"), "pose3example-grid"],
                         capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    assert "certified optimum" in run.stdout and "n = 27" in run.stdout
