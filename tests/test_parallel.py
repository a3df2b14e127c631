"""The supernodal Cholesky's large fronts on several threads (cpp/parallel.hpp, the tiled
path of cpp/cholesky.hpp): the thread count (SHONAN_GTSAM_THREADS), factors bitwise
independent of it, against dense numpy, positive-definiteness decisions and the certificate."""

import numpy as np
import pytest
import scipy.sparse as sp

from shonan_gtsam import Status, _core, solve, synthetic
from shonan_gtsam.factorization import analyse, cholesky

THREADS = ("1", "2", "3")


def two_cliques(m, k, rng):
    """A symmetric positive definite matrix on two cliques of m nodes sharing k: eliminating
    one clique first makes a front of m columns and k rows below (both above the tiled path's
    work threshold and its tile size), the other a front of m + k columns."""
    N = 2 * m + k
    pattern = np.zeros((N, N), bool)
    pattern[: m + k, : m + k] = True
    pattern[m:, m:] = True
    A = np.where(pattern, rng.standard_normal((N, N)), 0.0)
    A = (A + A.T) / 2
    return A + np.diag(np.abs(A).sum(axis=1) + 1.0)


def factor(A, threads, monkeypatch, **kwargs):
    monkeypatch.setenv("SHONAN_GTSAM_THREADS", threads)
    return cholesky(A, **kwargs)


def test_thread_count_from_the_environment(monkeypatch):
    monkeypatch.delenv("SHONAN_GTSAM_THREADS", raising=False)
    assert _core.threads() >= 1
    monkeypatch.setenv("SHONAN_GTSAM_THREADS", "5")
    assert _core.threads() == 5
    for bad in ("0", "-2", "two", "3.5", ""):
        monkeypatch.setenv("SHONAN_GTSAM_THREADS", bad)
        with pytest.raises(ValueError, match="SHONAN_GTSAM_THREADS"):
            _core.threads()


def test_invalid_thread_count_raises_only_where_threads_are_used(monkeypatch):
    A = two_cliques(300, 200, np.random.default_rng(0))
    monkeypatch.setenv("SHONAN_GTSAM_THREADS", "zero")
    with pytest.raises(ValueError, match="SHONAN_GTSAM_THREADS"):
        cholesky(sp.csc_matrix(A))
    assert cholesky(sp.csc_matrix(A[:50, :50])).positive_definite  # small fronts: no threads


def test_factor_bitwise_independent_of_the_thread_count(monkeypatch):
    problem, _ = synthetic.slam_graph(5000, 3, 0.05, seed=0)
    A = (problem.laplacian() + 1e-3 * sp.identity(problem.n * 3)).tocsc()
    analysis = problem.cholesky_analysis()
    b = np.random.default_rng(1).standard_normal((A.shape[0], 2))
    factors = [factor(A, t, monkeypatch, analysis=analysis) for t in THREADS]
    L = [f.matrix_L() for f in factors]
    x = [f.solve(b) for f in factors]
    for Lt, xt in zip(L[1:], x[1:]):
        assert np.array_equal(Lt.indices, L[0].indices) and np.array_equal(Lt.data, L[0].data)
        assert np.array_equal(xt, x[0])
    p = factors[0].permutation
    residual = abs(L[0] @ L[0].T - A[p][:, p]).max()
    assert residual <= 1e-12 * abs(A).max()
    assert np.abs(A @ x[0] - b).max() <= 1e-8 * np.abs(b).max()


@pytest.mark.parametrize("threads", THREADS)
@pytest.mark.parametrize("ordering", ["amd", "metis", "dense"])
def test_tiled_fronts_match_dense_numpy(threads, ordering, monkeypatch):
    rng = np.random.default_rng(2)
    A = two_cliques(300, 300, rng)
    f = factor(sp.csc_matrix(A), threads, monkeypatch, ordering=ordering)
    assert f.positive_definite and f.ordering == ordering
    p = f.permutation
    L = f.matrix_L().toarray()
    assert np.abs(L - np.linalg.cholesky(A[np.ix_(p, p)])).max() <= 1e-12 * np.abs(L).max()
    b = rng.standard_normal((A.shape[0], 3))
    assert np.allclose(f.solve(b), np.linalg.solve(A, b), rtol=1e-10, atol=1e-13)
    s, r = f.backward_bound()
    E = A[np.ix_(p, p)] - L @ L.T
    assert np.abs(E).sum() <= s and np.abs(E).sum(axis=0).max() <= r


@pytest.mark.parametrize("threads", THREADS)
def test_not_positive_definite_through_the_tiled_path(threads, monkeypatch):
    A = two_cliques(300, 300, np.random.default_rng(3))
    lowest = np.linalg.eigvalsh(A)[0]
    for shift, expected in (
        (lowest * (1 - 1e-6), True),
        (lowest * (1 + 1e-6), False),
        (np.abs(A).max() * 10, False),
    ):
        f = factor(sp.csc_matrix(A - shift * np.eye(len(A))), threads, monkeypatch)
        assert f.positive_definite is expected
        if not expected:
            with pytest.raises(RuntimeError):
                f.solve(np.ones((len(A), 1)))
    # a non-positive pivot in the last tile of a front (only its last column is wrong)
    B = A.copy()
    B[-1, -1] = -1.0
    assert not factor(sp.csc_matrix(B), threads, monkeypatch, ordering="dense").positive_definite


@pytest.mark.parametrize("threads", THREADS)
def test_entry_outside_the_pattern_raises_from_the_threads(threads, monkeypatch):
    A = two_cliques(300, 300, np.random.default_rng(4))
    analysis = analyse(sp.csc_matrix(A), ordering="amd")
    B = A.copy()
    B[0, -1] = B[-1, 0] = 0.5  # couples the two cliques' own nodes: outside the pattern
    with pytest.raises(ValueError, match="outside the analysed pattern"):
        factor(sp.csc_matrix(B), threads, monkeypatch, analysis=analysis)
    assert factor(sp.csc_matrix(A), threads, monkeypatch, analysis=analysis).positive_definite


def test_certificate_through_the_tiled_path(monkeypatch):
    monkeypatch.setenv("SHONAN_GTSAM_THREADS", "2")
    problem, _ = synthetic.slam_graph(5000, 3, 0.05, seed=0)
    result = solve(problem)
    assert result.certified and result.status is Status.CERTIFIED


def test_single_precision_tiled_fronts(monkeypatch):
    """The tiled path in single precision: bitwise independent of the thread count, solves
    to float accuracy against dense numpy."""
    rng = np.random.default_rng(5)
    A = sp.csc_matrix(two_cliques(300, 300, rng))
    b = rng.standard_normal((A.shape[0], 2))
    x = [factor(A, t, monkeypatch, ordering="dense", precision="single").solve(b) for t in THREADS]
    assert all(np.array_equal(xt, x[0]) for xt in x[1:])
    exact = np.linalg.solve(A.toarray(), b)
    assert np.abs(x[0] - exact).max() <= 1e-5 * np.abs(exact).max()
