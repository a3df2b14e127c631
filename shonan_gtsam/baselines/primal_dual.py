"""RAveSS: the primal-dual method of Moreira, Marques and Costeira (ICCV 2021, Alg. 1).

In the paper's convention (R'_i R'_j^T ~ R~_ij, unit weights, R~_ii = I) it alternates

- primal (eq. 12-13): X = the d eigenvectors of the d smallest eigenvalues of Lambda - R~,
  gauge-anchored as X X_1^{-1}, then R'_i = the nearest rotation to each block X_i;
- dual (eq. 14): Lambda_i = R'_i R'_i^T + Psi(sum_j R~_ij R'_j R'_i^T), Psi(A) = (A + A^T)/2;

from Lambda^0 = (D + I) (x) I (eq. 16), until the eigenvalues are ~ 0. Alg. 1 tests
min(|lambda_1|, |lambda_2|, |lambda_3|) < eps; we require all d of them below eps, as at the
optimum (C(R*) R*^T = 0 has d zero eigenvalues): one alone is not enough, e.g. on a cycle
graph L itself has an exact null vector along the axis of the cycle error.

In ours (R_ij ~ R_i^T R_j, weights kappa) R'_i = R_i^T and R~_ij = kappa_ij R_ij, and
Lambda - R~ is exactly our certificate matrix C(R) = L - BlockDiag(Lambda(R)) (Shonan eq. 21):
the dual update *is* the certificate of the primal iterate, and Lambda^0 - R~ is the connection
Laplacian L (D the weighted degree). So each iteration is one certificate-style eigensolve with
d eigenvectors (shift-invert around a proven shift, as in :mod:`shonan_gtsam.certificate`).
"""

from __future__ import annotations

import time

import numpy as np

from .. import so
from ..certificate import certificate_matrix, certify_rotations, lambda_blocks
from ..eigen import lowest_eigenpairs
from ..lm import deadline as deadline_after
from ..problem import Problem


def primal_step(M, d: int, n: int, seed: int = 0):
    """Eq. 12-13: (rotations (n, d, d) in our convention, the d lowest eigenvalues,
    converged)."""
    values, vectors, converged = lowest_eigenpairs(M, d, seed=seed)  # the paper's sigma = -1e-6
    X = vectors.reshape(n, d, d)  # blocks X_i = R'_i
    X = X @ np.linalg.inv(X[_anchor(X)])  # anchor: X X_1^{-1}
    return so.project_to_rotations(np.swapaxes(X, 1, 2)), values, converged


def _anchor(X: np.ndarray) -> int:
    """The block of the gauge anchor: X_1 as in the paper, unless it is (numerically)
    singular, as small-weight nodes' blocks can be; then the best-conditioned block."""
    condition = np.linalg.cond(X)
    return 0 if condition[0] < 1e12 else int(np.argmin(condition))


def solve_primal_dual(
    problem: Problem,
    *,
    eps: float = 1e-12,
    max_iterations: int = 100,
    time_limit: float | None = None,
    rtol: float = 1e-6,
    atol: float = 1e-14,
):
    """RAveSS (Alg. 1) until the d lowest |eigenvalues| of Lambda - R~ are below
    eps mean(diag L) (the paper: 1e-15 with unit weights), ``max_iterations`` or
    ``time_limit`` (seconds, None: no limit; an iteration starts only where it and the
    certificate, each taking about the last iteration's time, end before the limit; the
    first one, the spectral estimate, always runs); then the lowest-cost iterate is
    certified like every method:
    running out of time is ``Status.TIME_LIMIT`` unless its proven bound meets the
    tolerance; RAveSS has no optimality guarantee, and a fixed point that is not optimal
    (seen on cycle graphs, where the spectral start sits in the basin of a non-optimal
    "winding" solution) comes back ``SUBOPTIMAL``."""
    if max_iterations < 1:
        raise ValueError(f"max_iterations must be >= 1, got {max_iterations}")
    start = time.perf_counter()
    deadline = deadline_after(time_limit, start)
    n, d = problem.n, problem.d
    L = problem.laplacian()
    threshold = eps * float(L.diagonal().mean())
    M, iterations, converged, best, best_cost = L, 0, False, None, np.inf
    while not converged:  # at least one iteration, whatever the limits
        began = time.perf_counter()
        R, values, ok = primal_step(M, d, n)
        iterations += 1
        cost = problem.cost(R)
        if cost < best_cost:
            best, best_cost = R, cost
        M = certificate_matrix(L, lambda_blocks(problem, R, L))  # dual update, eq. 14
        converged = ok and np.abs(values).max() < threshold
        now = time.perf_counter()  # the next iteration and the certificate: ~ this one each
        if iterations >= max_iterations or now + 2 * (now - began) >= deadline:
            break
    assert best is not None  # at least one iteration ran, and its finite cost is below inf
    return certify_rotations(
        problem,
        best,
        "RAveSS",
        rtol=rtol,
        atol=atol,
        seconds=time.perf_counter() - start,
        iterations=iterations,
        out_of_time=not converged and iterations < max_iterations,
    )
