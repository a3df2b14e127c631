"""Rounding a Stiefel point to rotations: Shonan Algorithm 1."""

from __future__ import annotations

import numpy as np

from . import so


def round_solution(S: np.ndarray) -> np.ndarray:
    """Shonan Algorithm 1: rotations (n, d, d) from a factor S in St(d, p)^n given as (n, p, d).

    Rank-d truncated SVD S ~ U_d Xi_d V_d^T (via the p x p matrix S S^T = sum_i S_i S_i^T)
    and R = Xi_d V_d^T = U_d^T S (line 2); flip by Diag(1, .., 1, -1) if fewer than ceil(n/2)
    blocks have det > 0 (lines 3-6); nearest rotation per block (lines 7-9).
    """
    n, p, d = S.shape
    gram = np.einsum("iak,ibk->ab", S, S)
    _, vectors = np.linalg.eigh(gram)
    U_d = vectors[:, ::-1][:, :d]  # top-d left singular vectors
    R = np.einsum("ak,iab->ikb", U_d, S)  # blocks of U_d^T S
    if np.count_nonzero(so.det(R) > 0) < -(-n // 2):
        R[:, -1, :] *= -1.0
    return so.project_to_rotations(R)
