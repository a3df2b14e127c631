"""BD: block coordinate descent on the SDP relaxation (Eriksson, Olsson, Kahl, Chin 2018).

The relaxation of f(R) = sum kappa ||R_j - R_i R_ij||^2 (the "dual of the dual", Shonan
eq. 16) is

    max tr(W Z)   s.t.  Z >= 0, Z_kk = I_d,     f_SDP = 2 d sum(kappa) - max tr(W Z),

with Z_ij ~ R_i^T R_j and W the symmetric block matrix W_ij = kappa_ij R_ij (so that the
connection Laplacian is L = D - W). Eriksson et al.'s Alg. 1 updates one block column at a
time in closed form (``cpp/bcd.hpp``: y = B W_k (W_k^T B W_k)^{-1/2}); the sweep loop runs
in C++. Z is dense: memory 8 (dn)^2 bytes, so BD is for the small problems the papers use.

Termination follows the Shonan paper (Sec. 5.2): the rank-d factor of Z is rounded
(Algorithm 1) and certified; BD stops once lambda_min(C) >= -``lambda_threshold`` (1e-5 in the
paper; by default, once certified like every method here) or at ``time_limit``, which is
reported as ``Status.TIME_LIMIT`` (unless the bound meets the tolerance), never as a solution;
without a limit it also ends when the sweeps stall, and after ``max_iterations`` sweeps.
The start is rounded and certified first; then the limit is checked before Z is built and
before every block update (``cpp/bcd.hpp``), keeping the last rounding and certificate's
time in reserve for the one after the sweeps. The rank-d factor is a subspace-iteration
step (two products Z X, no dense eigendecomposition: that alone took minutes at dn = 7500).
So a run overruns its limit by the jitter of that reserve, by building Z (a pass over
8 (dn)^2 bytes) when that crosses the limit, or at time_limit=0 by the start's certificate.

Initialization: ``"identity"`` (Z = I, Eriksson et al.'s Alg. 1) or rotations R0 (Z =
X X^T with X_i = R0_i^T, the Shonan paper's random initialization). Note that the update keeps
y in range(B) with a zero Schur complement, so rank(Z) never grows: from a rank-d start BD is
a local method on O(d)^n, and only the identity start searches the full relaxation.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from .. import _core, factorization
from ..certificate import certify_rotations
from ..lm import deadline as deadline_after
from ..problem import Problem
from ..result import Status, Timings, interrupted
from ..rounding import round_solution

#: The sweeps of a BD run without a time limit by default (``max_iterations`` None): what
#: ends one whose rounding never certifies nor stalls.
MAX_SWEEPS = 10_000


def block_adjacency(problem: Problem) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(start, neighbour, blocks) of W in CSR form: for node k, its entries e give the
    neighbour j and blocks[e] = W_jk^T (row-major, i.e. W_jk column-major for the kernel)."""
    i, j = problem.edges.T
    kappa_R = problem.weights[:, None, None] * problem.rotations  # W_ij
    # Entry of node k = i lists j with W_ji = W_ij^T; entry of node k = j lists i with W_ij.
    owner = np.concatenate([i, j])
    neighbour = np.concatenate([j, i])
    W_jk = np.concatenate([np.swapaxes(kappa_R, 1, 2), kappa_R])
    order = np.argsort(owner, kind="stable")
    start = np.searchsorted(owner[order], np.arange(problem.n + 1)).astype(np.int64)
    blocks = np.ascontiguousarray(np.swapaxes(W_jk[order], 1, 2))
    return start, np.ascontiguousarray(neighbour[order], dtype=np.int64), blocks


def sdp_value(problem: Problem, trace_WZ: float) -> float:
    """f_SDP(Z) = tr(L Z) = 2 d sum(kappa) - tr(W Z) (Z_kk = I)."""
    return 2 * problem.d * float(problem.weights.sum()) - trace_WZ


def rank_d_factor(Z: np.ndarray, X: np.ndarray):
    """(S (n, d, d), Y (dn, d)): Z ~ S^T S on the top-d eigenspace estimated from X (dn, d).

    One step of subspace iteration with Rayleigh-Ritz: V = orth(Z X), V^T Z V = U diag(t) U^T,
    Ritz vectors Y = V U, S = diag(sqrt(max(t, 0))) Y^T (blocks S_i of S). Exact when
    rank(Z) = d and X spans range(Z) (a rank-d start) or Z X does (BD's converged Z); Y is
    the next call's X, so the calls of one run form a subspace iteration on the moving Z.
    """
    V = np.linalg.qr(Z @ X)[0]
    values, U = np.linalg.eigh(V.T @ (Z @ V))
    Y = V @ U
    return _blocks(np.sqrt(np.maximum(values, 0.0))[:, None] * Y.T), Y


def _blocks(S: np.ndarray) -> np.ndarray:
    """The blocks (n, d, d) of a d x dn factor S."""
    d = S.shape[0]
    return S.reshape(d, S.shape[1] // d, d).transpose(1, 0, 2)


def solve_bcd(
    problem: Problem,
    *,
    init="identity",
    lambda_threshold: float | None = None,
    time_limit: float | None = None,
    max_iterations: int | None = None,
    rtol: float = 1e-6,
    atol: float = 1e-14,
    memory_budget: float | None = None,
):
    """BD from ``init`` until its rounded factor is certified (or, with ``lambda_threshold``,
    the paper's test lambda_min >= -lambda_threshold: 1e-5 in Shonan Sec. 5.2, Table 2),
    estimated optimal (the iterative certificate), or the relaxation is solved; or at
    ``time_limit``, or after ``max_iterations`` sweeps. Without a time limit (None) a run
    ends by itself: ``max_iterations`` None is then :data:`MAX_SWEEPS` (with a limit, no
    cap: the papers' protocol), and it also ends when the sweeps stall (a batch lowers
    f_SDP by no more than the certificate's tolerance).
    ``MemoryError`` before any allocation where the dense Z (8 (dn)^2 bytes) exceeds
    ``memory_budget`` (bytes; None: :func:`shonan_gtsam.factorization.memory_budget`'s
    default, half the available memory).

    Returns the shared :class:`Result` (certificate and bound as for every method) of the
    lowest-cost rounding seen, the start's included (with no time for a sweep, the start's);
    a run stopped by ``time_limit`` has status ``TIME_LIMIT`` unless that rounding's proven
    bound meets the tolerance (None: no limit); one that stalls or reaches
    ``max_iterations`` keeps its rounding's status (SUBOPTIMAL at best uncertified).
    ``levels[0].iterations`` counts the sweeps begun, ``timings.iterations`` their seconds.
    """
    start_time = time.perf_counter()
    deadline = deadline_after(time_limit, start_time)
    n, d = problem.n, problem.d
    error = factorization.memory_error(
        8 * (n * d) ** 2,
        memory_budget,
        f"BD's dense {n * d} x {n * d} SDP variable Z",
        f"use SL or RAveSS for n = {n}, or a larger memory_budget",
    )
    if error is not None:
        raise error
    X, rank_d = _initial_factor(problem, init)
    adjacency = block_adjacency(problem)
    began = time.perf_counter()
    best = certify_rotations(problem, round_solution(_blocks(X.T)), "BD", rtol=rtol, atol=atol)
    check = time.perf_counter() - began  # the last rounding's seconds, kept in reserve
    seconds = {"sweeps": 0.0, "eig": check}
    converged = _converged(best, lambda_threshold)
    Z = None if converged or deadline - time.perf_counter() <= check else _initial_Z(X, rank_d)
    unlimited = time_limit is None
    cap = max_iterations if max_iterations is not None else MAX_SWEEPS if unlimited else math.inf
    sweeps, batch, trace_WZ, stalled = 0, 1, -np.inf, False
    while Z is not None and sweeps < cap and deadline - time.perf_counter() > check:
        t0 = time.perf_counter()
        batch = int(min(batch, cap - sweeps))
        previous, trace_WZ = trace_WZ, _core.bcd_sweeps(Z, *adjacency, batch, deadline - t0 - check)
        sweeps += batch
        t1 = time.perf_counter()
        S, X = rank_d_factor(Z, X)
        result = certify_rotations(problem, round_solution(S), "BD", rtol=rtol, atol=atol)
        t2 = time.perf_counter()
        # f_SDP fell by tr(W Z) - previous in the batch
        stalled = unlimited and trace_WZ - previous <= result.tolerance
        seconds["sweeps"] += t1 - t0
        seconds["eig"] += t2 - t1
        check = t2 - t1
        converged = _converged(result, lambda_threshold)
        if result.cost < best.cost or converged:
            best = result
        if converged or stalled:
            break
        if t1 - t0 < check:  # keep certification under half the time
            batch *= 2
    timings = Timings(
        total=time.perf_counter() - start_time, iterations=seconds["sweeps"], eig=seconds["eig"]
    )
    status = interrupted(best.status, out_of_time=not (converged or stalled or sweeps >= cap))
    assert status is not None  # interrupted keeps or replaces a status, never drops it
    return dataclasses.replace(
        best,
        status=status,
        timings=timings,
        levels=(
            dataclasses.replace(best.levels[0], iterations=sweeps, seconds_lm=seconds["sweeps"]),
        ),
    )


def _converged(result, lambda_threshold: float | None) -> bool:
    """The paper's test lambda_min >= -threshold, or (threshold None) the shared one: the
    bound is within the tolerance (or estimated so: ESTIMATED_OPTIMAL, the iterative path's
    best), or the relaxation is solved (NOT_TIGHT, PRECISION_LIMIT)."""
    if lambda_threshold is not None:
        return result.lambda_min >= -lambda_threshold
    return result.status in (
        Status.CERTIFIED,
        Status.ESTIMATED_OPTIMAL,
        Status.NOT_TIGHT,
        Status.PRECISION_LIMIT,
    )


def _initial_factor(problem: Problem, init):
    """(X (dn, d), rank_d): Z0 = X X^T for rotations R0 (X_i = R0_i^T, rank_d True), or for
    ``"identity"`` Z0 = I and X an orthonormal (seeded) random start of the subspace
    iteration (:func:`rank_d_factor`). Either way :func:`rank_d_factor` of Z0 from X is X^T
    up to a left d x d orthogonal factor (to which rounding is invariant)."""
    n, d = problem.n, problem.d
    if isinstance(init, str):
        if init != "identity":
            raise ValueError(f"BD init must be 'identity' or rotations (n, d, d); got {init!r}")
        return np.linalg.qr(np.random.default_rng(0).standard_normal((n * d, d)))[0], False
    R0 = np.asarray(init, dtype=float)
    if R0.shape != (n, d, d):
        raise ValueError(f"BD initial rotations must have shape {(n, d, d)}")
    return np.swapaxes(R0, 1, 2).reshape(n * d, d), True


def _initial_Z(X: np.ndarray, rank_d: bool) -> np.ndarray:
    """Z0 (dn, dn), Fortran-ordered: X X^T (symmetric, so its transpose is that order) or I."""
    if rank_d:
        return (X @ X.T).T
    Z = np.zeros((X.shape[0],) * 2, order="F")
    np.fill_diagonal(Z, 1.0)
    return Z
