"""A solve runs BLAS on one thread (shonan_gtsam.threads) and gives the user's setting back."""

import pytest
from threadpoolctl import threadpool_info, threadpool_limits

import shonan_gtsam as sg
from shonan_gtsam import synthetic
from shonan_gtsam.robust import solve_robust


def blas_threads():
    return [
        library["num_threads"] for library in threadpool_info() if library["user_api"] == "blas"
    ]


@pytest.mark.parametrize("entry", ["solve", "solve_robust"])
def test_blas_runs_on_one_thread_inside_and_as_the_user_set_it_after(entry):
    problem = synthetic.random_graph(60, 180, 0.1, seed=0)[0]
    seen = []
    with threadpool_limits(limits=2, user_api="blas"):
        before = blas_threads()  # 2, or fewer for a library built for fewer
        if entry == "solve":
            sg.solve(problem, progress=lambda record: seen.append(blas_threads()))
        else:
            solve_robust(problem, progress=lambda record: seen.append(blas_threads()))
        assert seen and all(set(threads) == {1} for threads in seen)
        assert blas_threads() == before and 2 in before


def test_the_limit_keeps_the_signature():
    import inspect

    assert "on_phase" in inspect.signature(sg.solve).parameters
    assert "options" in inspect.signature(sg.solve).parameters
    assert set(inspect.signature(solve_robust).parameters) == {
        "problem",
        "options",
        "progress",
        "keywords",
    }


def test_threads_option_limits_the_kernels_and_keeps_blas_at_one_thread(monkeypatch):
    """``threads=N``: the C++ kernels (SHONAN_GTSAM_THREADS, read at each parallel section)
    run N threads during the call, BLAS one whatever N; the settings are the user's again
    after it."""
    import os

    from shonan_gtsam import _core

    monkeypatch.delenv("SHONAN_GTSAM_THREADS", raising=False)
    problem = synthetic.random_graph(60, 180, 0.1, seed=0)[0]
    default = _core.threads()
    seen = []
    with threadpool_limits(limits=2, user_api="blas"):
        before = blas_threads()
        result = sg.solve(
            problem,
            threads=2,
            progress=lambda record: seen.append((blas_threads(), _core.threads())),
        )
        assert seen and all(set(blas) == {1} and kernels == 2 for blas, kernels in seen)
        assert blas_threads() == before
    assert "SHONAN_GTSAM_THREADS" not in os.environ and _core.threads() == default
    assert result.cost == pytest.approx(sg.solve(problem).cost, rel=1e-12)
    with pytest.raises(ValueError, match="threads must be an integer >= 1"):
        sg.solve(problem, threads=0)
