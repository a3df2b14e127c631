import os
from pathlib import Path

import gtsam
import numpy as np
import pytest

from shonan_gtsam import Problem, datasets, so

#: The repository's benchmarks/ folder: shonan_bench, not installed with the package.
BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


def lab_env(environ=os.environ) -> dict:
    """``environ`` with :data:`BENCHMARKS` as PYTHONPATH: what a subprocess that runs
    ``shonan bench`` or ``python -m shonan_bench`` needs, from any directory and install."""
    return {**environ, "PYTHONPATH": str(BENCHMARKS)}


def bundled(name: str) -> str:
    return gtsam.findExampleDataFile(name)


def random_problem(
    n: int, extra: int, d: int, noise: float, seed: int
) -> tuple[Problem, np.ndarray]:
    """A connected random graph (a spanning path plus ``extra`` random edges) with noisy
    relative rotations R_ij = R_i^T R_j exp(noise); returns (problem, ground truth)."""
    rng = np.random.default_rng(seed)
    truth = so.random_rotations(n, d, rng)
    pairs = {(i, i + 1) for i in range(n - 1)}
    while len(pairs) < n - 1 + extra:
        i, j = sorted(rng.choice(n, 2, replace=False))
        pairs.add((int(i), int(j)))
    edges = np.array(sorted(pairs))
    D = so.dim(d)
    perturb = np.array([_expm(so.hat(noise * rng.standard_normal(D), d)) for _ in edges])
    R = np.swapaxes(truth[edges[:, 0]], 1, 2) @ truth[edges[:, 1]] @ perturb
    weights = rng.uniform(0.5, 2.0, len(edges))
    return Problem.from_arrays(edges, R, weights), truth


def _expm(X):
    from scipy.linalg import expm

    return expm(X)


@pytest.fixture(scope="session")
def sphere2500():
    return Problem.from_g2o(bundled("sphere2500.txt"))


def local(name: str):
    """The local file of a registry dataset (SHONAN_GTSAM_DATA, the cache), or skip."""
    try:
        return datasets.load(datasets.qualified_name(name), download=False)
    except FileNotFoundError as missing:
        pytest.skip(str(missing))


def progress_events(records):
    """(phase, event) of the phase records, heartbeats left out, "lm" per LM step and "level"
    per level record."""
    from shonan_gtsam.result import IterationRecord, LevelRecord

    out = []
    for record in records:
        if isinstance(record, IterationRecord):
            out.append("lm")
        elif isinstance(record, LevelRecord):
            out.append("level")
        elif record.event != "running":
            out.append((record.phase, record.event))
    return out


def heartbeat_phases(monkeypatch, run):
    """The phases that heartbeats report while every factorization waits until one arrives
    (no timing assumed): ``run(on_phase)`` solves and returns its result, which must be
    certified; afterwards no progress thread is left."""
    import threading

    from shonan_gtsam import factorization, progress

    monkeypatch.setattr(progress, "HEARTBEAT_S", 0.01)
    beat, inside = threading.Event(), set()

    def on_phase(record):
        if record.event == "running":
            inside.add(record.phase)
            beat.set()

    cholesky = factorization.cholesky

    def slow_cholesky(*args, **kwargs):
        beat.clear()
        assert beat.wait(30), "no heartbeat within 30 s"
        return cholesky(*args, **kwargs)

    monkeypatch.setattr(factorization, "cholesky", slow_cholesky)
    assert run(on_phase).certified
    assert not [t for t in threading.enumerate() if t.name == "shonan-progress"]
    return inside
