"""Ctrl-C and deadlines inside the C++ kernels (issue 27 item 12, issue 25 items 2-3).

The supernodal Cholesky's analysis and factorization poll Python's signal handlers every few
milliseconds of work (cpp/interrupt.hpp, cpp/bindings_interrupt.hpp): SIGINT raises
KeyboardInterrupt within ~1 s (measured: 10-80 ms) where it used to wait for the whole
factorization; a deadline raises DeadlineExceeded (a TimeoutError). The spectral start and
Lanczos stop at a deadline with a valid estimate; ``shonan solve`` exits 130 on Ctrl-C with one
line on stderr and no output file.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import scipy.sparse as sp

from shonan_gtsam import eigen, factorization, initialization, synthetic
from shonan_gtsam.io import write_measurements_g2o

#: Most seconds from SIGINT (or a deadline) to the exception (measured 10-80 ms on 2 loaded
#: cores; the factorizations below take 10+ s).
LATENCY_S = 1.0


def _dense_fill(N: int = 12000, seed: int = 0) -> sp.csc_matrix:
    """A random sparse SPD matrix (N x N, ~12 entries a column) whose factor has large tiled
    fronts: 1e11 multiply-adds (5-20 s on 2 cores)."""
    rng = np.random.default_rng(seed)
    i, j = rng.integers(0, N, (2, 6 * N))
    M = sp.coo_matrix((rng.standard_normal(6 * N), (i, j)), shape=(N, N))
    M = M + M.T
    return (M + sp.diags(abs(M).sum(axis=1).A1 + 1.0)).tocsc()


def _random_graph(n: int, degree: int, seed: int = 0) -> sp.csc_matrix:
    """The pattern of a random graph of n nodes, ~degree neighbours each, and its diagonal:
    its analysis (AMD, then METIS: > 1 s) is the slow part."""
    rng = np.random.default_rng(seed)
    i = np.repeat(np.arange(n), degree // 2)
    j = (i + rng.integers(1, n, len(i))) % n
    M = sp.coo_matrix((np.ones(len(i)), (i, j)), shape=(n, n))
    return (M + M.T + sp.identity(n)).tocsc()


def _interrupt_after(delay: float) -> list:
    """SIGINT to this process after ``delay`` s from a timer thread; the list gets the time."""
    fired = []

    def fire():
        fired.append(time.perf_counter())
        signal.raise_signal(signal.SIGINT)

    timer = threading.Timer(delay, fire)
    timer.daemon = True
    timer.start()
    return fired


def test_ctrl_c_stops_a_long_factorization():
    A = _dense_fill()
    analysis = factorization.analyse(A, block=1)
    assert analysis.flops > 5e10
    fired = _interrupt_after(0.5)
    with pytest.raises(KeyboardInterrupt):
        factorization.cholesky(A, analysis=analysis)
    assert fired and time.perf_counter() - fired[0] < LATENCY_S


def test_ctrl_c_stops_the_analysis_inside_the_ordering():
    A = _random_graph(150_000, 8)
    fired = _interrupt_after(0.3)  # inside AMD or METIS, which run on a helper thread
    start = time.perf_counter()
    with pytest.raises(KeyboardInterrupt):
        factorization.analyse(A, block=1, ordering="metis")
    assert fired and time.perf_counter() - fired[0] < LATENCY_S, time.perf_counter() - start


def test_deadline_stops_the_factorization_and_the_factor_is_unchanged_without_one():
    A = _dense_fill()
    analysis = factorization.analyse(A, block=1)
    deadline = time.perf_counter() + 0.3
    with pytest.raises(factorization.DeadlineExceeded) as raised:
        factorization.cholesky(A, analysis=analysis, deadline=deadline)
    assert isinstance(raised.value, TimeoutError)
    assert time.perf_counter() - deadline < LATENCY_S
    with factorization.deadline_scope(time.perf_counter() + 0.3):  # a scope's deadline
        with pytest.raises(TimeoutError):
            factorization.cholesky(A, analysis=analysis)
    # Polling reads nothing the kernels compute: a factor with a far deadline is bitwise
    # the one without, across several fronts of a sparse factorization.
    problem, _ = synthetic.slam_graph(3000, 3)
    L = (problem.laplacian() + 1e-3 * sp.identity(3 * problem.n)).tocsc()
    plain = factorization.cholesky(L, block=3)
    timed = factorization.cholesky(L, block=3, deadline=time.perf_counter() + 1e6)
    assert plain.supernodes > 100
    assert np.array_equal(plain.matrix_L().data, timed.matrix_L().data)
    refactored = factorization.cholesky(L, analysis=plain.analysis)
    refactored.factorize(L, deadline=time.perf_counter() + 1e6)
    assert np.array_equal(plain.matrix_L().data, refactored.matrix_L().data)


def test_lanczos_stops_at_its_deadline_with_ritz_pairs():
    rng = np.random.default_rng(1)
    values = np.linspace(1.0, 2.0, 400)
    apply = lambda x: values * x  # noqa: E731
    v0 = rng.standard_normal(400)
    done = eigen.largest_eigenpairs(apply, 400, 2, v0, tol=1e-12)
    assert done[2] and not done.stopped
    stopped = eigen.largest_eigenpairs(apply, 400, 2, v0, tol=1e-12, deadline=time.perf_counter())
    theta, X, converged = stopped
    assert stopped.stopped and not converged and X.shape == (400, 2)
    assert np.allclose(X.T @ X, np.eye(2))
    assert np.all((1.0 <= theta) & (theta <= 2.0))


def _cost(problem, R: np.ndarray) -> float:
    """f(R) = tr(L S^T S), S = [R_1 ... R_n] (docs/conventions.md)."""
    Y = np.swapaxes(R, 1, 2).reshape(-1, R.shape[1])
    return float(np.trace(Y.T @ (problem.laplacian() @ Y)))


def _valid_rotations(R: np.ndarray, n: int, d: int) -> bool:
    return (
        R.shape == (n, d, d)
        and np.allclose(R @ np.swapaxes(R, 1, 2), np.eye(d))
        and np.allclose(np.linalg.det(R), 1.0)
    )


@pytest.mark.parametrize("d", [2, 3])
def test_spectral_start_with_a_passed_deadline_returns_a_valid_start_at_once(d):
    problem, _ = synthetic.slam_graph(20_000, d)
    start = time.perf_counter()
    out = initialization.spectral_start(problem, deadline=start)
    assert time.perf_counter() - start < 1.0
    R, factor = out
    assert out.stopped and factor is None and _valid_rotations(R, problem.n, d)
    default = initialization.spectral_start(problem)
    assert not default.stopped


@pytest.mark.parametrize("d, solves", [(2, 3), (3, 8)])
def test_spectral_start_stopped_inside_the_eigensolver_rounds_its_ritz_vectors(
    d, solves, monkeypatch
):
    problem, _ = synthetic.slam_graph(2000, d)
    full, factor = initialization.spectral_start(problem)
    solve = eigen._Watched.solve
    calls = []

    def stop_after(self, b):  # the deadline, deterministically, after `solves` solves
        calls.append(1)
        if len(calls) > solves:
            raise eigen.Stopped
        return solve(self, b)

    monkeypatch.setattr(eigen._Watched, "solve", stop_after)
    out = initialization.spectral_start(problem, deadline=time.perf_counter() + 1e6)
    R, stopped_factor = out
    assert out.stopped and stopped_factor is not None and _valid_rotations(R, problem.n, d)
    # Rayleigh-Ritz on the last solves' results: measured 2e-4 (d = 2, 3 of the ~8 solves
    # Lanczos takes) and 6e-11 (d = 3, 8 of eigsh's ~16) relative above the converged start;
    # the spanning-tree start is 15x above.
    assert _cost(problem, R) <= 1.01 * _cost(problem, full)
    monkeypatch.undo()
    same = initialization.spectral_start(problem, deadline=time.perf_counter() + 1e6)
    assert not same.stopped and np.array_equal(same[0], full)


@pytest.mark.e2e
def test_shonan_solve_exits_130_on_ctrl_c_without_output(tmp_path):
    problem, _ = synthetic.slam_graph(40_000, 3, seed=3)  # a 6 s solve
    graph = tmp_path / "big.g2o"
    write_measurements_g2o(graph, problem.edges, problem.rotations, problem.weights)
    out = tmp_path / "out.g2o"
    report = tmp_path / "summary.json"
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "shonan_gtsam",
            "solve",
            str(graph),
            "--out",
            str(out),
            "--summary-json",
            str(report),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )  # not the source tree's package
    assert process.stderr.readline().startswith("reading ")
    first = process.stderr.readline()  # "<path>: n = ..., m = ..., d = 3" once read
    assert "n = 40000" in first, first
    time.sleep(0.5)  # into the spectral start's analysis/factor
    sent = time.perf_counter()
    process.send_signal(signal.SIGINT)
    try:
        _, rest = process.communicate(timeout=10)
    finally:
        process.kill()
    elapsed = time.perf_counter() - sent
    assert process.returncode == 130, rest
    lines = rest.splitlines()  # progress lines, if any, then one line for the interruption
    assert lines[-1] == "shonan: interrupted" and "Traceback" not in rest, rest
    assert sum("interrupt" in line for line in lines) == 1, rest
    assert elapsed < 1.0 + LATENCY_S
    assert not out.exists() and not report.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["big.g2o"]
