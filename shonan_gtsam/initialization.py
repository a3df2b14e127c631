"""Initial rotations: seeded random (the Shonan paper's protocol) and spectral."""
from __future__ import annotations

import numpy as np

from . import so
from .certificate import factor_shifted, shift_invert_eigs
from .problem import Problem
from .rounding import round_solution


def random_init(problem: Problem, p: int, rng: np.random.Generator) -> np.ndarray:
    """n Haar-random rotations of SO(p) (Shonan Sec. 5: "a randomly-sampled point Q in
    SO(p)^n at level p"), shape (n, p, p)."""
    return so.random_rotations(problem.n, p, rng)


def spectral_init(problem: Problem) -> np.ndarray:
    """Rotations (n, d, d) from the d eigenvectors of L with the smallest eigenvalues.

    With Y (dn x d) those eigenvectors, Y Y^T is the best rank-d approximation of the
    relaxation's solution in the noiseless limit (L R^T = 0 there), so the blocks
    S_i = Y_i^T form a point of R^{d x d n} that Shonan Algorithm 1 rounds to SO(d)^n. The
    eigenvectors come from shift-invert Lanczos around a small negative shift that the
    LDL^T of L - sigma I proves is below the spectrum.
    """
    d, n = problem.d, problem.n
    Y = lowest_eigenvectors(problem.laplacian(), d).reshape(n, d, d)  # rows d i .. d i + d
    return round_solution(np.swapaxes(Y, 1, 2))  # S_i = Y_i^T, shape (n, d, d)


def lowest_eigenvectors(A, k: int) -> np.ndarray:
    """The k eigenvectors (columns) of the smallest eigenvalues of a sparse positive
    semidefinite A, by shift-invert Lanczos around a small negative shift that the LDL^T of
    A - sigma I proves is below the spectrum."""
    sigma = -1e-6 * float(A.diagonal().mean())
    _, factor = factor_shifted(A, sigma)
    if factor is None:  # unreachable for a PSD matrix; kept as a clear error
        raise FloatingPointError("matrix is not positive semidefinite")
    _, vectors, _ = shift_invert_eigs(A, factor, sigma, k)
    return vectors
