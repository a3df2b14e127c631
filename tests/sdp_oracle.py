"""An independent oracle for the tests: the SDP relaxation solved by an interior-point SDP
solver (Clarabel through cvxpy), never by this package's code.

The relaxation of min_R f(R), f(R) = sum kappa ||R_j - R_i R_ij||_F^2 (Shonan eq. 10-13), is

    f_SDP = min tr(L Z) + c   s.t.  Z >= 0 (dn x dn),  Z_ii = I_d,

with L the connection Laplacian (built here from the measurements, not by
``Problem.laplacian``) and c = sum kappa (||R_ij||_F^2 - d), which is 0 for exact rotations
and is what makes tr(L Z) + c equal f(R) at Z = R^T R for measurements that are only almost
rotations. f_SDP <= f* <= f(R) for any rotations R.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class SdpSolution:
    """primal: tr(L Z) + c at the solver's Z; dual: the dual objective (a lower bound on f_SDP
    up to the solver's dual infeasibility); accuracy: |primal - dual| plus the residuals'
    scale, the slack a test must allow when comparing with f_SDP."""

    primal: float
    dual: float
    accuracy: float


def dense_laplacian(edges, rotations, weights, n: int) -> np.ndarray:
    """L (dn x dn): L_ii = sum kappa I, L_ij = -kappa R_ij, L_ji = -kappa R_ij^T."""
    d = rotations.shape[-1]
    L = np.zeros((d * n, d * n))
    for (i, j), R, k in zip(edges, rotations, weights):
        a, b = slice(d * i, d * i + d), slice(d * j, d * j + d)
        L[a, a] += k * np.eye(d)
        L[b, b] += k * np.eye(d)
        L[a, b] -= k * R
        L[b, a] -= k * R.T
    return L


def sdp_optimum(problem, *, tol: float = 1e-10) -> SdpSolution:
    """f_SDP of a small problem (n d <= ~100) by Clarabel, with its primal and dual values."""
    import cvxpy as cp

    n, d = problem.n, problem.d
    L = dense_laplacian(problem.edges, problem.rotations, problem.weights, n)
    c = float(
        np.sum(
            problem.weights * (np.einsum("mab,mab->m", problem.rotations, problem.rotations) - d)
        )
    )
    scale = max(float(np.abs(L).max()), 1e-300)
    Z = cp.Variable((d * n, d * n), symmetric=True)
    constraints = [Z >> 0] + [
        Z[d * i : d * i + d, d * i : d * i + d] == np.eye(d) for i in range(n)
    ]
    sdp = cp.Problem(cp.Minimize(cp.trace((L / scale) @ Z)), constraints)
    sdp.solve(solver=cp.CLARABEL, tol_gap_abs=tol, tol_gap_rel=tol, tol_feas=tol, max_iter=500)
    if sdp.status not in ("optimal", "optimal_inaccurate"):
        raise RuntimeError(f"the SDP oracle failed: {sdp.status}")
    primal = float(np.trace(L @ Z.value)) + c
    # Dual objective: sum_i tr(Y_i) over the equality multipliers Y_i (cvxpy's sign
    # convention for equality constraints is -Y_i), scaled back.
    dual = -scale * float(sum(np.trace(con.dual_value) for con in constraints[1:])) + c
    accuracy = abs(primal - dual) + 1e-7 * (abs(primal) + scale * d * n * tol)
    return SdpSolution(primal, dual, accuracy)
