"""Certified SE(d) pose-graph optimization (shonan_gtsam.poses): the objective and its data
matrix, the proven bound against an independent SDP solve and SE-Sync's optima, the level
system's derivatives, and the errors of bad input."""

import gtsam
import numpy as np
import pytest
import scipy.sparse as sp

from conftest import local
from sdp_oracle import SdpSolution
from shonan_gtsam import _core, io, so
from shonan_gtsam.certificate import certificate_matrix
from shonan_gtsam.poses import (
    PoseProblem,
    _PoseLevelModel,
    certify_poses,
    lambda_blocks,
    optimal_translations,
    solve_poses,
    stiefel_generator,
)
from shonan_gtsam.result import Status

#: SE-Sync's certified optima F* (GlobalOpt at rank 5, its g2o reader), issue 23.
SESYNC_OPTIMA = {
    "tinyGrid3D": 18.519386832583,
    "smallGrid3D": 1025.3980207411,
    "parking-garage": 1.2624841351,
    "sphere2500": 1687.0056711263,
    "sphere_bignoise_vertex3": 2961756.5054745,
    "torus3D": 24227.041529069,
    "cubicle": 717.13403923868,
    "MIT": 61.154115524781,
    "intel": 52.348227286002,
    "manhattan": 6431.3913872069,
    "city10000": 638.62461965136,
}


def random_pose_problem(
    n: int, extra: int, d: int, noise: float, seed: int, parallel: int = 0
) -> PoseProblem:
    """A connected random pose graph (a path plus ``extra`` random edges and ``parallel``
    repeated measurements) with noisy relative poses and random weights."""
    rng = np.random.default_rng(seed)
    R = so.random_rotations(n, d, rng)
    t = 3 * rng.standard_normal((n, d))
    pairs = {(i, i + 1) for i in range(n - 1)}
    while len(pairs) < n - 1 + extra:
        i, j = sorted(rng.choice(n, 2, replace=False))
        pairs.add((int(i), int(j)))
    edges = np.array(sorted(pairs))
    edges = np.concatenate([edges, edges[rng.choice(len(edges), parallel)]])
    i, j = edges.T
    perturb = so.project_to_rotations(np.eye(d) + noise * rng.standard_normal((len(edges), d, d)))
    Rij = np.swapaxes(R[i], 1, 2) @ R[j] @ perturb
    tij = np.einsum("mba,mb->ma", R[i], t[j] - t[i]) + noise * rng.standard_normal((len(edges), d))
    return PoseProblem.from_arrays(
        edges, Rij, tij, rng.uniform(0.5, 2, len(edges)), rng.uniform(0.5, 2, len(edges))
    )


def random_point(problem: PoseProblem, p: int, seed: int):
    rng = np.random.default_rng(seed)
    S = so.random_rotations(problem.n, p, rng)[:, :, : problem.d]
    return S, rng.standard_normal((problem.n, p))


# ------------------------------------------------------------------ objective and M
def dense_data_matrix(problem: PoseProblem) -> np.ndarray:
    """M of the module docstring built entry by entry from the measurements, rows
    [t_i; Y_i] per node, the anchor's t row replaced by the identity's."""
    n, d = problem.n, problem.d
    N = (d + 1) * n
    M = np.zeros((N, N))
    T = lambda k: (d + 1) * k  # noqa: E731
    Y = lambda k: slice((d + 1) * k + 1, (d + 1) * k + 1 + d)  # noqa: E731
    for (i, j), R, t, kappa, tau in zip(
        problem.edges, problem.rotations, problem.translations, problem.kappa, problem.tau
    ):
        w = np.zeros(N)
        w[T(j)] += 1
        w[T(i)] -= 1
        w[Y(i)] -= t
        M += tau * np.outer(w, w)
        M[Y(i), Y(i)] += kappa * R @ R.T
        M[Y(j), Y(j)] += kappa * np.eye(d)
        M[Y(i), Y(j)] -= kappa * R
        M[Y(j), Y(i)] -= kappa * R.T
    a = T(problem.anchor)
    M[a, :] = M[:, a] = 0
    M[a, a] = 1
    return M


@pytest.mark.parametrize("d, p", [(2, 2), (2, 4), (3, 3), (3, 5)])
def test_cost_is_the_trace_of_the_data_matrix(d, p):
    problem = random_pose_problem(12, 10, d, 0.1, seed=d + p, parallel=3)
    S, t = random_point(problem, p, seed=p)
    Z = problem.point(S, t)
    M = problem.data_matrix()
    assert np.allclose(M.toarray(), dense_data_matrix(problem), atol=1e-12)
    F = problem.cost(S, t)
    assert np.isclose(np.einsum("ap,ap->", Z, M @ Z), F, rtol=1e-12)
    # the direct form, edge by edge
    direct = sum(
        k * np.sum((S[j] - S[i] @ R) ** 2) + w * np.sum((t[j] - t[i] - S[i] @ x) ** 2)
        for (i, j), R, x, k, w in zip(
            problem.edges, problem.rotations, problem.translations, problem.kappa, problem.tau
        )
    )
    assert np.isclose(F, direct, rtol=1e-12)


# ------------------------------------------------------------------ the bound
def pose_sdp_optimum(problem: PoseProblem, *, tol: float = 1e-10) -> SdpSolution:
    """min tr(M W) over W >= 0 with W_{Y_i Y_i} = I_d and the anchor's t row 0 (Clarabel),
    M from :func:`dense_data_matrix` without the anchor's row: SE-Sync's relaxation with the
    translations in the PSD matrix."""
    import cvxpy as cp

    n, d = problem.n, problem.d
    keep = np.setdiff1d(np.arange((d + 1) * n), [(d + 1) * problem.anchor])
    M = dense_data_matrix(problem)[np.ix_(keep, keep)]
    index = {row: k for k, row in enumerate(keep)}
    scale = float(np.abs(M).max())
    W = cp.Variable(M.shape, symmetric=True)
    blocks = [[index[(d + 1) * i + 1 + r] for r in range(d)] for i in range(n)]
    constraints = [W >> 0] + [W[b[0] : b[-1] + 1, b[0] : b[-1] + 1] == np.eye(d) for b in blocks]
    sdp = cp.Problem(cp.Minimize(cp.trace((M / scale) @ W)), constraints)
    sdp.solve(solver=cp.CLARABEL, tol_gap_abs=tol, tol_gap_rel=tol, tol_feas=tol, max_iter=500)
    assert sdp.status in ("optimal", "optimal_inaccurate"), sdp.status
    primal = float(np.trace(M @ W.value))
    dual = -scale * float(sum(np.trace(c.dual_value) for c in constraints[1:]))
    # Clarabel's W meets W_ii = I to about 1e-8: a relative 1e-6 of slack
    return SdpSolution(primal, dual, abs(primal - dual) + 1e-6 * (abs(primal) + scale * tol))


@pytest.mark.parametrize("d, noise, seed", [(2, 0.1, 0), (3, 0.1, 1), (3, 0.3, 2)])
def test_bound_against_the_sdp_oracle(d, noise, seed):
    problem = random_pose_problem(7, 6, d, noise, seed, parallel=2)
    result = solve_poses(problem)
    sdp = pose_sdp_optimum(problem)
    assert result.lower_bound <= sdp.primal + sdp.accuracy
    assert sdp.dual - sdp.accuracy <= result.cost
    if result.certified:  # tight: our F is the SDP optimum
        assert result.cost - sdp.primal <= result.tolerance + sdp.accuracy


def test_tiny_grid_against_the_sdp_oracle():
    problem = PoseProblem.from_g2o(local("tinyGrid3D"))
    result = solve_poses(problem)
    sdp = pose_sdp_optimum(problem)
    assert result.certified
    assert result.lower_bound <= sdp.primal + sdp.accuracy <= result.cost + 2 * sdp.accuracy
    assert abs(result.cost - sdp.primal) <= result.tolerance + sdp.accuracy


def test_bound_holds_at_any_point():
    """Certified from random (non-critical) points of several levels, the bound stays
    below the cost of every point, the optimum included."""
    problem = random_pose_problem(15, 12, 3, 0.2, seed=4, parallel=2)
    best = solve_poses(problem)
    assert best.certified
    for p in (3, 4):
        S, t = random_point(problem, p, seed=p)
        upper = problem.cost(S, t)
        proof = certify_poses(problem, S, t, upper=upper, slack=1e-8 * upper)
        assert 0 <= proof.certificate.bound <= best.cost
        assert not proof.certificate.psd_within_slack  # far from critical
        assert proof.certificate.lambda_min < 0
        v = (proof.scale * proof.certificate.eigenvector).ravel()  # negative curvature of K
        Lambda = lambda_blocks(problem, problem.point(S, t))
        padded = np.zeros((problem.n, problem.d + 1, problem.d + 1))
        padded[:, 1:, 1:] = Lambda
        K = certificate_matrix(problem.data_matrix(), padded)
        assert v @ (K @ v) < 0
    S = np.pad(best.rotations, ((0, 0), (0, 1), (0, 0)))
    t = np.pad(best.translations, ((0, 0), (0, 1)))
    proof = certify_poses(problem, S, t, upper=best.cost, slack=0.25 * best.tolerance)
    assert best.cost - best.tolerance <= proof.certificate.bound <= best.cost


@pytest.mark.parametrize("unit", [False, True])
def test_entry_rounding_bounds_the_stored_translation_entries(unit):
    """rho_T against M's translation entries in exact rational arithmetic, with random
    weights tau and with tau = 1 (every t-t entry an exact integer sum)."""
    from fractions import Fraction

    problem = random_pose_problem(8, 8, 3, 0.1, seed=3, parallel=3)
    if unit:
        problem = PoseProblem.from_arrays(
            problem.edges,
            problem.rotations,
            problem.translations,
            problem.kappa,
            np.ones(problem.m),
        )
    n, d = problem.n, problem.d
    exact = {}
    for (i, j), t, tau in zip(problem.edges, problem.translations, problem.tau):
        w = {(d + 1) * j: Fraction(1), (d + 1) * i: Fraction(-1)}
        for r in range(d):
            w[(d + 1) * i + 1 + r] = -Fraction(float(t[r]))
        for a, wa in w.items():
            for b, wb in w.items():
                if a % (d + 1) == 0 or b % (d + 1) == 0:
                    exact[a, b] = exact.get((a, b), 0) + Fraction(float(tau)) * wa * wb
    M = problem.data_matrix().toarray()
    anchor = (d + 1) * problem.anchor
    scale = np.random.default_rng(0).uniform(0, 300, (d + 1) * n)
    error = sum(
        Fraction(float(scale[a])) * Fraction(float(scale[b])) * abs(Fraction(M[a, b]) - v)
        for (a, b), v in exact.items()
        if anchor not in (a, b)
    )
    bound = problem.entry_rounding(scale)
    assert error <= Fraction(bound)
    t_only = np.where(np.arange(len(scale)) % (d + 1) == 0, scale, 0.0)
    if unit:  # integer sums of +-1: the t-t entries are exact
        assert problem.entry_rounding(t_only) <= 1e-300
    else:
        assert problem.entry_rounding(t_only) > 0


def test_lowest_bit():
    from shonan_gtsam.poses import _lowest_bit

    x = np.array([1.0, 3.0, 0.75, -6.0, 0.1, 2.0**-1000])
    bits = _lowest_bit(x)
    assert list(bits[:4]) == [0, 0, -2, 1] and bits[5] == -1000
    assert np.all(np.ldexp(x, -bits) % 2 == 1)


@pytest.mark.parametrize("seed", [0, 1])
def test_weighted_backward_bound(seed):
    """Above the factor's weighted residual (in extended precision), and at most the
    factor's own a-priori bound for weights <= 1."""
    from shonan_gtsam import factorization

    weighted_backward_bound = _core.weighted_backward_bound
    rng = np.random.default_rng(seed)
    B = sp.random(120, 120, density=0.05, random_state=seed)
    A = (B @ B.T + sp.diags(rng.uniform(1, 1e3, 120))).tocsc()
    factor = factorization.cholesky(A)
    L = factor.matrix_L().toarray().astype(np.longdouble)
    perm = np.asarray(factor.permutation)
    E = np.abs(L @ L.T - A.toarray()[np.ix_(perm, perm)].astype(np.longdouble))
    for w in (np.ones(120), rng.uniform(0, 1, 120), np.where(np.arange(120) == 7, 1.0, 0.0)):
        bound = weighted_backward_bound(factor, w)
        assert float((E * np.outer(w[perm], w[perm])).sum()) <= bound
        assert bound <= factor.backward_bound()[0]
    with pytest.raises(ValueError, match="shape"):
        weighted_backward_bound(factor, np.ones(119))
    with pytest.raises(ValueError, match="finite"):
        weighted_backward_bound(factor, -np.ones(120))


def eigen_quaternion_matrices(q: np.ndarray) -> np.ndarray:
    """Eigen's ``Quaternion::toRotationMatrix`` of quaternions (m, 4) as x y z w, without
    normalizing them: what SE-Sync's reader stores as R~ for the file's printed quaternion
    (not a rotation where |q| != 1)."""
    x, y, z, w = q.T
    return np.stack(
        [
            1 - 2 * (y * y + z * z),
            2 * (x * y - z * w),
            2 * (x * z + y * w),
            2 * (x * y + z * w),
            1 - 2 * (x * x + z * z),
            2 * (y * z - x * w),
            2 * (x * z - y * w),
            2 * (y * z + x * w),
            1 - 2 * (x * x + y * y),
        ],
        1,
    ).reshape(-1, 3, 3)


def sesync_convention_cost(path, problem: PoseProblem, R: np.ndarray, t: np.ndarray) -> float:
    """F as SE-Sync's arithmetic evaluates it: tr(X M X^T) with the connection Laplacian's
    diagonal blocks kappa I (which assumes R~^T R~ = I), so each rotation term is
    kappa (2d - 2 <R_j, R_i R~_ij>), R~ the unnormalized quaternion's matrix in 3D (2D
    measurements are angles: exact rotations, the same F as ours)."""
    i, j = problem.edges.T
    if problem.d == 3:
        lines = [line.split() for line in open(path) if line.startswith("EDGE_SE3:QUAT")]
        measured = eigen_quaternion_matrices(np.array([row[6:10] for row in lines], float))
    else:
        measured = problem.rotations
    inner = np.einsum("mab,mab->m", R[j], R[i] @ measured)
    translation = t[j] - t[i] - np.einsum("mab,mb->ma", R[i], problem.translations)
    return float(
        problem.kappa @ (2 * problem.d - 2 * inner)
        + problem.tau @ np.einsum("ma,ma->m", translation, translation)
    )


#: The SE-Sync graphs that take over a second: in the slow run.
LARGE = {"cubicle", "sphere_bignoise_vertex3", "torus3D", "city10000"}


@pytest.mark.parametrize(
    "name",
    [
        pytest.param(name, marks=pytest.mark.slow) if name in LARGE else name
        for name in sorted(SESYNC_OPTIMA)
    ],
)
def test_sesync_optima(name):
    """Certified on every SE-Sync graph, and SE-Sync's F* reproduced: our optimum evaluated
    as SE-Sync evaluates F (:func:`sesync_convention_cost`) is within 1e-6 of F*. Our own
    F differs from F* by the data, not the optimum: the files print quaternions to ~6
    digits, which we normalize and SE-Sync does not (3.2e-5 of F on parking-garage, whose
    F is small against the weights; 2D files give angles, where the two coincide)."""
    path = local(name)
    problem = PoseProblem.from_g2o(path)
    result = solve_poses(problem)
    F_star = SESYNC_OPTIMA[name]
    assert result.status is Status.CERTIFIED
    assert result.relative_suboptimality <= 1e-6
    assert problem.cost(result.rotations, result.translations) == pytest.approx(
        result.cost, rel=1e-12
    )
    F_sesync = sesync_convention_cost(path, problem, result.rotations, result.translations)
    assert abs(F_sesync - F_star) <= 1e-6 * F_star
    if problem.d == 2:
        assert F_sesync == pytest.approx(result.cost, rel=1e-9)  # cancellation in 2d - 2<,>


# ------------------------------------------------------------------ the level system
def stiefel_basis(p: int, d: int):
    """(E (D, p, p), EP (D, p, d), EEP (D, D, p, d)): the generators E_k = e_a e_b^T -
    e_b e_a^T, b < d, a > b, in the order of :func:`stiefel_generator`, and the products
    E_k P and E_k E_l P of the retraction's second-order term."""
    pairs = [(a, b) for b in range(d) for a in range(b + 1, p)]
    assert [stiefel_generator(p, d, a, b) for a, b in pairs] == list(range(len(pairs)))
    E = np.zeros((len(pairs), p, p))
    for k, (a, b) in enumerate(pairs):
        E[k, a, b], E[k, b, a] = 1.0, -1.0
    EP = E[:, :, :d]
    return E, EP, np.einsum("kab,lbc->klac", E, EP)


def numpy_level_system(problem: PoseProblem, Q: np.ndarray, t: np.ndarray):
    """The oracle of the native level system (cpp/pose_level.hpp), from the residuals'
    Jacobian J as a sparse matrix: (J^T J, B, J^T r, retract) at (Q, t), for 0.5 F with
    coordinates per node [x (D), dt (p)] (:class:`shonan_gtsam.poses._PoseLevelModel`)."""
    n, m, d, p = problem.n, problem.m, problem.d, Q.shape[-1]
    E, EP, EEP = stiefel_basis(p, d)
    D = len(E)
    width = D + p
    S = Q[:, :, :d]
    i, j = problem.edges.T
    k, s = np.sqrt(problem.kappa), np.sqrt(problem.tau)
    A = np.einsum("nab,kbc->nkac", Q, EP)  # (n, D, p, d)
    blocks = [  # (row offset, values (m, rows, cols), column node, column offset)
        (0, (k[:, None, None, None] * A[j]).reshape(m, D, p * d).swapaxes(1, 2), j, 0),
        (
            0,
            -(k[:, None, None, None] * (A[i] @ problem.rotations[:, None]))
            .reshape(m, D, p * d)
            .swapaxes(1, 2),
            i,
            0,
        ),
        (p * d, -s[:, None, None] * np.einsum("mkac,mc->mak", A[i], problem.translations), i, 0),
        (p * d, -s[:, None, None] * np.eye(p), i, D),
        (p * d, s[:, None, None] * np.eye(p), j, D),
    ]
    rows_per_edge = p * d + p
    rows, cols, data = [], [], []
    for row0, value, node, col0 in blocks:
        value = np.broadcast_to(value, (m,) + value.shape[1:])
        r_, c_ = value.shape[1:]
        rows.append(
            np.broadcast_to(
                (rows_per_edge * np.arange(m) + row0)[:, None, None] + np.arange(r_)[None, :, None],
                value.shape,
            ).ravel()
        )
        cols.append(
            np.broadcast_to(
                (width * node + col0)[:, None, None] + np.arange(c_)[None, None, :], value.shape
            ).ravel()
        )
        data.append(value.ravel())
    J = sp.csc_matrix(
        (np.concatenate(data), (np.concatenate(rows), np.concatenate(cols))),
        shape=(rows_per_edge * m, width * n),
    )
    rotation, translation = problem.residuals(S, t)
    r = np.concatenate([rotation.reshape(m, p * d), translation], axis=1).ravel()
    G = np.zeros((n, p, d))  # Euclidean gradient of 0.5 F in S
    np.add.at(G, j, k[:, None, None] * rotation)
    np.add.at(G, i, -(k[:, None, None] * rotation) @ np.swapaxes(problem.rotations, 1, 2))
    np.add.at(G, i, -s[:, None, None] * translation[:, :, None] * problem.translations[:, None, :])
    B = np.einsum("nac,klac->nkl", np.swapaxes(Q, 1, 2) @ G, EEP)
    curvature = np.zeros((n * width, n * width))
    for node in range(n):
        curvature[width * node : width * node + D, width * node : width * node + D] = 0.5 * (
            B[node] + B[node].T
        )

    def retract(delta):
        delta = delta.reshape(n, width)
        xi = np.einsum("nk,kab->nab", delta[:, :D], E)
        identity = np.eye(p)
        return Q @ np.linalg.solve(identity - 0.5 * xi, identity + 0.5 * xi), t + delta[:, D:]

    return (J.T @ J).toarray(), curvature, J.T @ r, retract


def native_hessian(solver) -> np.ndarray:
    lower = solver.hessian().toarray()
    return lower + np.tril(lower, -1).T


@pytest.mark.parametrize("d, p", [(2, 2), (2, 3), (3, 3), (3, 5)])
def test_native_level_system_equals_the_numpy_oracle(d, p):
    problem = random_pose_problem(9, 7, d, 0.2, seed=p, parallel=2)
    rng = np.random.default_rng(d + p)
    Q = so.random_rotations(problem.n, p, rng)
    t = rng.standard_normal((problem.n, p))
    gauss_newton, curvature, gradient, retract = numpy_level_system(problem, Q, t)
    solver = problem.level_solver(p)
    assert solver.width == solver.tangent_dim + p == so.dim(d) + (p - d) * d + p
    scale = np.abs(gauss_newton).max()
    for newton in (False, True):
        solver.linearize(Q, t, newton)
        expected = gauss_newton + curvature if newton else gauss_newton
        assert np.abs(native_hessian(solver) - expected).max() <= 1e-12 * scale
        assert np.abs(solver.gradient() + gradient).max() <= 1e-12 * np.abs(gradient).max()
    assert np.isclose(solver.cost(Q, t), problem.cost(Q[:, :, :d], t), rtol=1e-12)
    delta = 0.1 * rng.standard_normal((problem.n, solver.width))
    for native, oracle in zip(solver.retract(Q, t, delta), retract(delta)):
        assert np.abs(native - oracle).max() <= 1e-12
    solver.linearize(Q, t, False)  # J^T J + lam I: positive definite
    lam = 1e-3 * scale
    step = solver.solve(lam)
    H = native_hessian(solver) + lam * np.eye(len(gradient))
    assert np.allclose(H @ step.ravel(), solver.gradient(), atol=1e-10 * np.abs(gradient).max())


@pytest.mark.parametrize("d, p", [(2, 3), (3, 3), (3, 5)])
def test_level_gradient_and_hessian_by_finite_differences(d, p):
    problem = random_pose_problem(6, 4, d, 0.2, seed=p, parallel=1)
    rng = np.random.default_rng(d + p)
    Q = so.random_rotations(problem.n, p, rng)
    t = rng.standard_normal((problem.n, p))
    model = _PoseLevelModel(problem, p)
    model.linearize((Q, t), newton=True)
    H, g = native_hessian(model.solver), -model.solver.gradient()
    size = H.shape[0]
    h = 1e-5
    f = lambda delta: model.error(model.retract((Q, t), delta.reshape(problem.n, -1)))  # noqa: E731
    basis = np.eye(size)
    gradient = np.array([(f(h * e) - f(-h * e)) / (2 * h) for e in basis])
    assert np.allclose(gradient, g, atol=1e-6 * (1 + np.abs(g).max()))
    u, v = rng.standard_normal(size), rng.standard_normal(size)
    mixed = (f(h * (u + v)) - f(h * (u - v)) - f(h * (v - u)) + f(-h * (u + v))) / (4 * h * h)
    assert np.isclose(mixed, u @ H @ v, rtol=1e-4, atol=1e-5 * np.abs(H).max())


def test_level_solver_rejects_bad_input():
    problem = random_pose_problem(5, 3, 3, 0.1, seed=0)
    args = [problem.edges, problem.rotations, problem.translations, problem.kappa, problem.tau]
    errors = (ValueError, IndexError, TypeError)

    def build(index, value, n=problem.n, p=3):
        changed = list(args)
        changed[index] = value
        return _core.PoseLevelSolver(*changed, n, p)

    for index, value, message in [
        (0, problem.edges + problem.n, "outside"),
        (0, problem.edges[:, :1].copy(), "shape"),
        (1, problem.rotations[:-1].copy(), "shape"),
        (2, problem.translations[:, :2].copy(), "shape"),
        (2, np.where(np.eye(problem.m, 3, dtype=bool), np.nan, problem.translations), "not finite"),
        (3, -problem.kappa, "positive"),
        (4, 0 * problem.tau, "positive"),
        (4, problem.tau[:-1].copy(), "shape"),
    ]:
        with pytest.raises(errors, match=message):
            build(index, value)
    with pytest.raises(errors, match="at least d"):
        _core.PoseLevelSolver(*args, problem.n, 2)
    solver = _core.PoseLevelSolver(*args, problem.n, 4)
    Q, t = np.broadcast_to(np.eye(4), (problem.n, 4, 4)).copy(), np.zeros((problem.n, 4))
    with pytest.raises(RuntimeError, match="before linearize"):
        solver.solve(1.0)
    with pytest.raises(errors, match="shape"):
        solver.cost(Q[:, :3, :3].copy(), t)
    with pytest.raises(errors, match="shape"):
        solver.linearize(Q, t[:, :3].copy(), True)
    with pytest.raises(errors, match="not finite"):
        solver.cost(Q, np.full_like(t, np.inf))
    with pytest.raises(errors, match="shape"):
        solver.retract(Q, t, np.zeros((problem.n, 3)))
    solver.linearize(Q, t, False)
    with pytest.raises(errors, match="lambda"):
        solver.solve(-1.0)


def test_level_solver_reaches_the_translation_optimum():
    """At a fixed S, LM's translations are the exact least-squares ones."""
    problem = random_pose_problem(10, 8, 3, 0.1, seed=9)
    result = solve_poses(problem)
    S = result.rotations
    t = optimal_translations(problem, S)
    assert problem.cost(S, t) <= result.cost * (1 + 1e-12)
    Z = problem.point(S, t)
    gradient = (problem.data_matrix() @ Z).reshape(problem.n, problem.d + 1, -1)[:, 0]
    gradient[problem.anchor] = 0
    assert np.abs(gradient).max() <= 1e-9 * np.abs(problem.data_matrix()).max() * max(
        1.0, np.abs(t).max()
    )


def test_anchor_at_the_centre_and_output_in_the_first_frame():
    """On a long path the gauge moves to the centre (smaller proven radii); the result is
    still expressed in index 0's frame, and certified with the same cost."""
    problem = random_pose_problem(21, 0, 2, 0.05, seed=2)
    assert 8 <= problem.anchor <= 12 and problem.frame == 0
    result = solve_poses(problem)
    assert result.certified
    assert np.allclose(result.rotations[0], np.eye(2)) and np.allclose(result.translations[0], 0)
    assert np.isclose(problem.cost(result.rotations, result.translations), result.cost, rtol=1e-12)


# ------------------------------------------------------------------ input and output
def pose_graph(d: int, sigma_rot: float = 0.1, sigma_t: float = 0.2, prior: bool = True):
    """A square loop of Pose2 / Pose3 between factors (Diagonal sigmas) and a prior."""
    graph = gtsam.NonlinearFactorGraph()
    if d == 3:
        model = gtsam.noiseModel.Diagonal.Sigmas(np.array([sigma_rot] * 3 + [sigma_t] * 3))
        step = gtsam.Pose3(gtsam.Rot3.Yaw(np.pi / 2 + 0.05), np.array([1.0, 0.02, 0.0]))
        factor, prior_factor, origin = (
            gtsam.BetweenFactorPose3,
            gtsam.PriorFactorPose3,
            gtsam.Pose3(),
        )
    else:
        model = gtsam.noiseModel.Diagonal.Sigmas(np.array([sigma_t, sigma_t, sigma_rot]))
        step = gtsam.Pose2(1.0, 0.02, np.pi / 2 + 0.05)
        factor, prior_factor, origin = (
            gtsam.BetweenFactorPose2,
            gtsam.PriorFactorPose2,
            gtsam.Pose2(),
        )
    for k in range(4):
        graph.add(factor(k, (k + 1) % 4, step, model))
    graph.add(factor(0, 1, step, model))  # a repeated measurement
    if prior:
        graph.add(prior_factor(0, origin, model))
    return graph, model


@pytest.mark.parametrize("d", [2, 3])
def test_from_graph_weights_priors_and_values(d):
    sigma_rot, sigma_t = 0.1, 0.2
    graph, _ = pose_graph(d, sigma_rot, sigma_t)
    problem = PoseProblem.from_graph(graph)
    assert problem.m == 6 and problem.n == 5 and problem.world is not None
    assert np.allclose(problem.kappa, d / (2 * so.dim(d) * sigma_rot**2))  # SE-Sync's
    assert np.allclose(problem.tau, 1 / sigma_t**2)
    result = solve_poses(graph)
    assert result.certified
    values = result.values()
    assert values.size() == 4  # the world key left out
    pose = values.atPose3(0) if d == 3 else values.atPose2(0)
    assert np.allclose(pose.matrix(), np.eye(d + 1), atol=0.2)  # near its prior
    # F of the returned values equals the result's cost
    get = values.atPose3 if d == 3 else values.atPose2
    R = np.array([get(k).rotation().matrix() for k in range(4)] + [np.eye(d)])
    t = np.array([get(k).translation() for k in range(4)] + [np.zeros(d)])
    index = np.searchsorted(problem.keys, np.append(np.arange(4), problem.world))
    order = np.argsort(index)
    assert np.isclose(problem.cost(R[order], t[order]), result.cost, rtol=1e-12)


def test_from_g2o_uses_sesync_weights():
    data = io.read_pose_graph(local("smallGrid3D"))
    problem = PoseProblem.from_g2o(local("smallGrid3D"))
    covariance = np.linalg.inv
    assert np.allclose(
        problem.kappa, 3 / (2 * np.trace(covariance(data.information[:, :3, :3]), axis1=1, axis2=2))
    )
    assert np.allclose(
        problem.tau, 3 / np.trace(covariance(data.information[:, 3:, 3:]), axis1=1, axis2=2)
    )
    assert problem.m == len(data.edges) == 297


def test_from_arrays_errors():
    edges = np.array([[0, 1], [1, 2], [2, 0]])
    R = np.broadcast_to(np.eye(3), (3, 3, 3))
    t, w = np.ones((3, 3)), np.ones(3)
    PoseProblem.from_arrays(edges, R, t, w, w)
    with pytest.raises(ValueError, match="translations must be"):
        PoseProblem.from_arrays(edges, R, np.ones((3, 2)), w, w)
    with pytest.raises(ValueError, match="not finite"):
        PoseProblem.from_arrays(edges, R, np.where(np.eye(3, dtype=bool), np.nan, 0), w, w)
    with pytest.raises(ValueError, match="weight"):
        PoseProblem.from_arrays(edges, R, t, w, np.array([1, 0, 1.0]))
    with pytest.raises(ValueError, match="rotation"):
        PoseProblem.from_arrays(edges, 2 * R, t, w, w)
    with pytest.raises(ValueError, match="connected components"):
        PoseProblem.from_arrays(np.array([[0, 1], [2, 3]]), R[:2], t[:2], w[:2], w[:2])


def test_from_graph_errors():
    graph, model = pose_graph(3)
    robust = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(1.0), model)
    graph.add(gtsam.BetweenFactorPose3(1, 3, gtsam.Pose3(), robust))
    with pytest.raises(ValueError, match="factor 6.*robust"):
        PoseProblem.from_graph(graph)
    graph, _ = pose_graph(3)
    graph.add(
        gtsam.BetweenFactorPose3(
            1, 3, gtsam.Pose3(), gtsam.noiseModel.Gaussian.Information(np.diag([1.0] * 3 + [0] * 3))
        )
    )
    with pytest.raises(ValueError, match="factor 6.*singular"):
        PoseProblem.from_graph(graph)
    graph, _ = pose_graph(3)
    graph.add(gtsam.BetweenFactorRot3(1, 3, gtsam.Rot3(), gtsam.noiseModel.Unit.Create(3)))
    with pytest.raises(ValueError, match="factor 6 is a BetweenFactorRot3; a pose graph holds"):
        PoseProblem.from_graph(graph)


def test_from_g2o_singular_translation_information(tmp_path):
    path = tmp_path / "singular.g2o"
    path.write_text("EDGE_SE2 0 1 1 0 0 0 0 0 0 0 1\nEDGE_SE2 1 2 1 0 0 1 0 0 1 0 1\n")
    with pytest.raises(io.G2oFormatError, match=":1: the translation block"):
        PoseProblem.from_g2o(path)


def test_disconnected_file_is_an_error(tmp_path):
    """Two components have no common gauge: an error naming the count, from the file's
    path through solve_poses."""
    path = tmp_path / "two.g2o"
    path.write_text("EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\nEDGE_SE2 2 3 1 0 0 1 0 0 1 0 1\n")
    with pytest.raises(ValueError, match="2 connected components"):
        solve_poses(path)


def test_time_limit():
    problem = random_pose_problem(10, 8, 2, 0.1, seed=3)
    result = solve_poses(problem, time_limit=0.0)
    assert result.status in (Status.TIME_LIMIT, Status.CERTIFIED)
    assert 0 <= result.lower_bound <= result.cost


def test_escape_lowers_the_cost_one_level_up():
    """From a point with negative curvature at p = 3, the escape's lift to p = 4 along
    scale * eigenvector lowers F."""
    from shonan_gtsam.poses import escape

    problem = random_pose_problem(12, 10, 3, 0.3, seed=5)
    rng = np.random.default_rng(0)
    Q = so.random_rotations(problem.n, 3, rng)
    t = optimal_translations(problem, Q)
    F = problem.cost(Q, t)
    proof = certify_poses(problem, Q, t, upper=F, slack=1e-8 * F)
    assert proof.certificate.lambda_min < 0
    Q4, t4 = escape(problem, Q, t, proof)
    assert Q4.shape == (problem.n, 4, 4) and t4.shape == (problem.n, 4)
    assert np.allclose(np.swapaxes(Q4, 1, 2) @ Q4, np.eye(4), atol=1e-12)
    assert problem.cost(Q4[:, :, :3], t4) < F


# --- options and result (issue 26) -------------------------------------------------------


def test_options_object_and_keywords_are_the_same_call():
    from shonan_gtsam.options import PoseOptions

    problem = random_pose_problem(7, 6, 3, 0.1, 1)
    by_object = solve_poses(problem, PoseOptions(rtol=1e-8, max_iterations=50))
    by_keywords = solve_poses(problem, rtol=1e-8, max_iterations=50)
    assert by_object.cost == by_keywords.cost and by_object.tolerance == by_keywords.tolerance
    with pytest.raises(TypeError, match="unexpected keyword argument"):
        solve_poses(problem, pmax=4)
    with pytest.raises(ValueError, match="rtol and atol"):
        solve_poses(problem, PoseOptions(rtol=-1.0))


def test_pose_result_is_immutable_with_two_reports():
    problem = random_pose_problem(7, 6, 3, 0.1, 1)
    result = solve_poses(problem)
    with pytest.raises(AttributeError):
        result.cost = 0.0
    assert result.summary() == result.brief_report()
    assert result.brief_report().startswith(f"{io.POSE_METHOD}: {result.status.value}; F = ")
    full = result.full_report().splitlines()
    assert full[0] == result.brief_report() and full[1] == "levels:"
    assert len(full) == len(result.levels) + 4 and full[-1].startswith("seconds: total")
    timings = result.timings
    assert timings["start"] == timings.init and timings["total"] == timings.total > 0
    assert timings.iterations == sum(level.seconds_lm for level in result.levels)
    assert result.certified == result.status.certified
    moved = result.in_frame(result.keys[1])
    assert moved.timings == result.timings and moved.levels == result.levels


def test_p_max_below_d_is_an_error():
    """solve_poses(p_max=2) on a 3-D graph: a ValueError as solve's levels below d, not a
    silent run at p = 3."""
    with pytest.raises(ValueError, match=r"p_max = 2 is below d = 3: the staircase's levels"):
        solve_poses(local("sesync:tinyGrid3D"), p_max=2)
