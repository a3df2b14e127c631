"""The rigorous rounding margin of the certificate (cpp/margin.hpp, certificate.dual_bound):
exact rational arithmetic for the residual bounds, dense eigvalsh and the independent SDP
oracle (tests/sdp_oracle.py) for the bound on f*, on cases built to make rounding large."""

from fractions import Fraction

import numpy as np
import pytest
import scipy.sparse as sp

from conftest import random_problem
from sdp_oracle import sdp_optimum
from shonan_gtsam import Problem, Status, _core, so, solve
from shonan_gtsam.certificate import certificate_matrix, certify, lambda_blocks, laplacian_rounding


def dense_ldlt(A):
    """Unit lower L and D with A ~ L diag(D) L^T, in floats (no pivoting)."""
    n = len(A)
    L, D = np.eye(n), np.zeros(n)
    for j in range(n):
        D[j] = A[j, j] - np.dot(L[j, :j] ** 2, D[:j])
        for i in range(j + 1, n):
            L[i, j] = (A[i, j] - np.dot(L[i, :j] * L[j, :j], D[:j])) / D[j]
    return L, D


def exact_residual(A, L, D):
    """|A - L diag(D) L^T| in exact rational arithmetic, as an (n, n) array of Fractions."""
    n = len(A)
    F = [[Fraction(float(x)) for x in row] for row in L]
    Dq = [Fraction(float(x)) for x in D]
    E = np.empty((n, n), dtype=object)
    for i in range(n):
        for j in range(n):
            E[i, j] = abs(
                Fraction(float(A[i, j]))
                - sum(F[i][k] * Dq[k] * F[j][k] for k in range(n) if F[i][k] and F[j][k])
            )
    return E


def spread_spd(n, seed, decades=12):
    """An SPD matrix with rows scaled over ``decades`` orders of magnitude (cond ~ 10^24)."""
    rng = np.random.default_rng(seed)
    X = rng.standard_normal((n, n)) * np.logspace(-decades / 2, decades / 2, n)[:, None]
    A = X @ X.T
    return 0.5 * (A + A.T)


@pytest.mark.parametrize("seed", range(3))
def test_residual_bound_encloses_the_exact_residual(seed):
    A = spread_spd(12, seed)
    L, D = dense_ldlt(A)
    E = exact_residual(A, L, D)
    exact_sum, exact_norm1 = float(E.sum()), float(max(E.sum(axis=0)))
    strict = sp.csc_matrix(np.tril(L, -1))
    lower = sp.csc_matrix(np.tril(A))
    total, norm1 = _core.residual_bound(lower, strict, D, True)
    assert exact_sum <= total <= exact_sum * (1 + 1e-12) + 1e-24 * np.abs(A).sum()
    assert exact_norm1 <= norm1
    # The same factor as a Cholesky factor L D^1/2 with D = 1: its own exact residual.
    R = L * np.sqrt(D)
    ER = exact_residual(A, R, np.ones(len(D)))
    total, _ = _core.residual_bound(lower, sp.csc_matrix(R), np.ones(len(D)), False)
    assert float(ER.sum()) <= total <= float(ER.sum()) * (1 + 1e-12) + 1e-24 * np.abs(A).sum()
    # The cheaper plain evaluation, allowed by a large budget, is still a bound.
    cheap, _ = _core.residual_bound(lower, strict, D, True, budget=1e300)
    assert exact_sum <= cheap


@pytest.mark.parametrize("ordering", ["dense", "amd", "metis"])
@pytest.mark.parametrize("seed", range(3))
def test_cholesky_backward_bound_encloses_the_exact_residual(seed, ordering):
    """Higham's a-priori bound |E_ab| <= gamma_{min(r_a, r_b)+1} (|L||L^T|)_ab of the
    supernodal Cholesky's own factor (Cholesky.backward_bound), against the exact rational
    residual: on dense SPD
    matrices with rows over 12 decades and on a sparse Laplacian-like block pattern."""
    A = spread_spd(12, seed) if ordering == "dense" else None
    if A is None:
        problem, _ = random_problem(6, 4, 2, 0.3, seed)
        A = problem.laplacian().toarray() + 1e-3 * np.eye(12)
    factor = _core.Cholesky(sp.csc_matrix(A), ordering=ordering)
    assert factor.positive_definite
    perm = np.asarray(factor.permutation)
    R = factor.matrix_L().toarray()
    E = exact_residual(A[np.ix_(perm, perm)], R, np.ones(len(A)))
    total, norm1 = factor.backward_bound()
    assert float(E.sum()) <= total and float(max(E.sum(axis=0))) <= norm1
    # It is an a-priori bound: looser than the a-posteriori one, which it never undercuts.
    assert total >= factor.residual_bound(sp.csc_matrix(np.tril(A)), 0.0)[0]


def test_residual_bound_reads_the_lower_triangle_of_any_pattern():
    """A sparse factor whose pattern is not closed under elimination (entries of L D L^T
    outside L's pattern) and an A with an upper triangle that disagrees are still bounded."""
    rng = np.random.default_rng(4)
    n = 8
    L = np.tril(rng.standard_normal((n, n)) * (rng.random((n, n)) < 0.3), -1)
    D = rng.uniform(0.1, 10, n)
    A = L @ np.diag(D) @ L.T + np.diag(rng.uniform(0, 1e-3, n))
    A_lower = np.tril(A) + np.triu(rng.standard_normal((n, n)), 1)  # upper part is ignored
    E = exact_residual(np.tril(A) + np.tril(A, -1).T, L + np.eye(n), D)
    total, _ = _core.residual_bound(sp.csc_matrix(A_lower), sp.csc_matrix(L), D, True)
    assert float(E.sum()) <= total <= float(E.sum()) * (1 + 1e-12) + 1e-25


def test_residual_bound_on_threads_and_its_deadline(monkeypatch):
    """Cholesky.residual_bound of a large factor runs on SHONAN_GTSAM_THREADS threads: the
    same bound as on one up to the order of its float sums (which inflate() covers), the
    same on every run for one thread count; it polls the deadline between columns (one
    already past raises DeadlineExceeded, a TimeoutError, on either)."""
    import time

    from shonan_gtsam import factorization, synthetic

    problem, _ = synthetic.slam_graph(3000, 3, 0.05, seed=8)
    A = (problem.laplacian() + 1e-3 * sp.identity(3 * problem.n)).tocsc()
    factor = _core.Cholesky(A)
    lower = sp.csc_matrix(sp.tril(A))
    bounds = {}
    for threads in ("1", "2"):
        monkeypatch.setenv("SHONAN_GTSAM_THREADS", threads)
        bounds[threads] = factor.residual_bound(lower)
        assert factor.residual_bound(lower) == bounds[threads]
        with pytest.raises(factorization.DeadlineExceeded):
            factor.residual_bound(lower, deadline=time.perf_counter())
    assert np.array(bounds["2"]) == pytest.approx(np.array(bounds["1"]), rel=1e-12)


def test_residual_bound_rejects_malformed_factors():
    A = sp.csc_matrix(np.eye(3))
    upper = sp.csc_matrix(np.triu(np.ones((3, 3)), 1))
    with pytest.raises(ValueError, match="lower triangular"):
        _core.residual_bound(A, upper, np.ones(3), True)
    with pytest.raises(ValueError, match="unit diagonal"):
        _core.residual_bound(A, sp.csc_matrix(np.eye(3)), np.ones(3), True)
    with pytest.raises(ValueError, match="start with its diagonal"):
        _core.residual_bound(A, sp.csc_matrix(np.tril(np.ones((3, 3)), -1)), np.ones(3), False)
    with pytest.raises(ValueError, match="same size"):
        _core.residual_bound(A, sp.csc_matrix((3, 3)), np.ones(2), True)
    total, _ = _core.residual_bound(A, sp.csc_matrix((3, 3)), np.array([1.0, np.nan, 1.0]), True)
    assert total == np.inf


def test_sparse_ldlt_rejects_non_finite_and_non_square_input():
    with pytest.raises(ValueError, match="non-finite"):
        _core.SparseLDLT(sp.csc_matrix(np.array([[1.0, 0.0], [0.0, np.nan]])))
    with pytest.raises(ValueError, match="square"):
        _core.SparseLDLT(sp.csc_matrix(np.ones((2, 3))))
    factor = _core.SparseLDLT(sp.csc_matrix(np.eye(3)))
    with pytest.raises(ValueError, match="wrong size"):
        factor.residual_bound(sp.csc_matrix(np.eye(2)))


def test_accurate_sum_of_products_encloses_the_exact_sum():
    rng = np.random.default_rng(1)
    x = rng.standard_normal(500) * np.logspace(-8, 8, 500)
    y, z = rng.standard_normal(500), rng.standard_normal(500)
    x = np.concatenate([x, -x])  # exact cancellation of the large part
    y, z = np.concatenate([y, y]), np.concatenate([z, z * (1 + 2**-40)])
    exact = sum(Fraction(a) * Fraction(b) * Fraction(c) for a, b, c in zip(x, y, z))
    value, error = _core.accurate_sum_of_products(x, y, z)
    assert abs(Fraction(value) - exact) <= Fraction(error)
    # Plain summation loses everything here (u sum|terms| ~ 1e-8 >> |sum| ~ 6e-5); Sum2's
    # bound is u |sum| + gamma_N^2 sum|terms|.
    assert error <= 1e-10 * abs(float(exact))
    assert (
        _core.accurate_sum_of_products(np.array([1e308, 1e308]), np.ones(2), np.ones(2))[1]
        == np.inf
    )


def test_laplacian_rounding_bounds_the_stored_laplacian():
    """Parallel edges in both directions make entries sums of several products."""
    problem, _ = random_problem(n=6, extra=4, d=3, noise=0.3, seed=2)
    edges = np.concatenate([problem.edges, problem.edges[:, ::-1], problem.edges[:2]])
    R = np.concatenate(
        [problem.rotations, np.swapaxes(problem.rotations, 1, 2), problem.rotations[:2]]
    )
    w = np.concatenate([problem.weights, 1e6 * problem.weights, 1e-6 * problem.weights[:2]])
    doubled = Problem.from_arrays(edges, R, w)
    stored = doubled.laplacian().toarray()
    exact = np.zeros(stored.shape, dtype=object)
    exact[:] = Fraction(0)
    d = 3
    for (i, j), Rij, k in zip(edges, R, w):
        for a in range(d):
            for b in range(d):
                exact[d * i + a, d * j + b] -= Fraction(k) * Fraction(Rij[a, b])
                exact[d * j + b, d * i + a] -= Fraction(k) * Fraction(Rij[a, b])
    off = np.kron(1 - np.eye(doubled.n), np.ones((d, d))).astype(bool)
    error = sum(abs(Fraction(float(s)) - e) for s, e in zip(stored[off], exact[off]))
    assert 0 < error <= laplacian_rounding(doubled)


def log_uniform_problem(n, d, seed, *, noise=0.05, chain=False):
    """Weights log-uniform over 1e-6 ... 1e6; ``chain``: a long path plus one closing edge
    (long elimination chains)."""
    problem, _ = random_problem(n=n, extra=1 if chain else n, d=d, noise=noise, seed=seed)
    rng = np.random.default_rng(seed + 100)
    weights = 10.0 ** rng.uniform(-6, 6, problem.m)
    return Problem.from_arrays(problem.edges, problem.rotations, weights)


def check_against_oracles(problem, result):
    """The bound is below f_SDP (Clarabel) at the solution and at random points; lambda_lower
    is below dense eigvalsh."""
    oracle = sdp_optimum(problem)
    assert result.lower_bound <= oracle.primal + oracle.accuracy
    assert result.lower_bound <= result.cost
    rng = np.random.default_rng(0)
    for p in (problem.d, problem.d + 2):
        S = so.random_rotations(problem.n, p, rng)[:, :, : problem.d]
        cert = certify(problem, S, slack=1e-9)
        assert cert.bound <= oracle.primal + oracle.accuracy
        proven, T = problem, S  # lambda_lower is of the C the bound is proven on
        if problem.proof_core is not None:
            indices, proven = problem.proof_core
            T = S[indices]
        C = certificate_matrix(proven.laplacian(), lambda_blocks(proven, T)).toarray()
        assert cert.lambda_lower <= np.linalg.eigvalsh(C)[0]
    return oracle


@pytest.mark.parametrize("d, seed, chain", [(2, 0, False), (3, 1, True)])
def test_bound_below_sdp_oracle_with_weights_over_twelve_decades(d, seed, chain):
    problem = log_uniform_problem(20, d, seed, chain=chain)
    result = solve(problem, atol=0.0, seed=seed)
    oracle = check_against_oracles(problem, result)
    floor = 1e-14 * problem.weights.sum()
    if result.cost > 1e3 * floor:  # the margin fits in rtol = 1e-6 without a floor
        assert result.certified
    else:  # f* at the floor of what double precision proves
        assert result.status is Status.PRECISION_LIMIT
        # That floor is 1e-14 sum(kappa), the heaviest weights' (issue 27: the default one,
        # 1e-14 m median(kappa), follows no single weight); asked for, it certifies.
        at_floor = 1e-14 * problem.weights.sum() / problem.weight_scale
        assert solve(problem, seed=seed, atol=at_floor).certified
    assert result.cost - oracle.primal <= max(1e-6 * result.cost, floor) + oracle.accuracy


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("chain", [False, True])
def test_bound_below_sdp_oracle_many(d, seed, chain):
    problem = log_uniform_problem(
        30 if d == 2 else 25, d, seed, chain=chain, noise=[0.0, 1e-6, 0.05, 0.3, 1.0, 2.0][seed]
    )
    # Random starts: the spectral start's shift-invert Lanczos does not converge on some of
    # these chains (weights over 12 decades), and the bound is what is tested here.
    result = solve(problem, atol=0.0, seed=seed, init="random")
    check_against_oracles(problem, result)


def test_nearly_noiseless_graph_certified_at_the_honest_floor():
    """f* ~ 1e-20 sum(kappa): only the double-precision floor atol = 1e-14 sum(kappa) can be
    met, and the default tolerance meets it."""
    problem = log_uniform_problem(25, 3, 3, noise=1e-12)
    result = solve(problem, seed=0)
    assert result.certified
    assert result.tolerance <= 1e-14 * problem.weights.sum()


def test_backward_bound_reads_every_entry_of_the_supernodal_panels():
    """Cholesky.backward_bound reads L in the panels: it equals sum_k c_k^2 and
    max_b g_b sum_k |L_bk| c_k (c_k = sum_a |L_ak| g_a, g_a = gamma_{r_a+1}^(1/2), r_a the
    entries of row a) of the assembled L (matrix_L) up to its own inflation of the float
    sums, on a METIS-ordered graph with thousands of supernodes; it is tighter than
    gamma_{K+1} sum_k s_k^2 with the longest row's K."""
    from shonan_gtsam import synthetic

    problem, _ = synthetic.slam_graph(4000, 3, 0.05, seed=8)
    A = (problem.laplacian() + 1e-3 * sp.identity(3 * problem.n)).tocsc()
    factor = _core.Cholesky(A, ordering="metis")
    assert factor.positive_definite and factor.supernodes > 1000
    L = abs(factor.matrix_L().tocsc())
    rows = np.bincount(L.indices, minlength=L.shape[0]).astype(float)
    u = 2.0**-53
    g = np.sqrt((rows + 1) * u / (1 - (rows + 1) * u))
    c = L.T @ g
    total, norm1 = factor.backward_bound()
    assert c @ c <= total <= (c @ c) * (1 + 1e-9)
    weighted = g * (L @ c)
    assert weighted.max() <= norm1 <= weighted.max() * (1 + 1e-9)
    s = np.asarray(L.sum(axis=0)).ravel()
    K = rows.max()
    assert total < (K + 1) * u / (1 - (K + 1) * u) * (s @ s)
    # the weighted form (the pose certificate's) with unit weights is the same bound
    assert _core.weighted_backward_bound(factor, np.ones(L.shape[0])) == total
