"""Translations given rotations: the linear least-squares problem the rotations leave.

With rotations R_i fixed, each relative pose measurement (R_ij, t_ij) of a BetweenFactor
(t_ij in the frame of i: t_j = t_i + R_i t_ij) gives the linear residual
t_j - t_i - R_i t_ij, weighted by its translation precision tau_ij. The minimizer of
sum tau_ij ||t_j - t_i - R_i t_ij||^2 with the gauge t_anchor = 0 solves a sparse graph
Laplacian system (per connected component, each anchored at its first index).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.sparse.csgraph import connected_components


def solve_translations(n: int, edges: np.ndarray, rotations: np.ndarray,
                       relative_translations: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Translations (n, d) minimizing sum w ||t_j - t_i - R_i t_ij||^2, one anchor per component.

    edges (m, 2) 0-based, rotations (n, d, d) absolute R_i, relative_translations (m, d),
    weights (m,) positive. Indices with NaN rotations (unsolved) get NaN translations.
    """
    d = rotations.shape[-1]
    i, j = edges.T
    rhs_edges = np.einsum("mab,mb->ma", rotations[i], relative_translations)  # R_i t_ij
    w = np.asarray(weights, dtype=float)
    incidence = sp.coo_matrix((np.concatenate([-np.sqrt(w), np.sqrt(w)]),
                               (np.tile(np.arange(len(w)), 2), np.concatenate([i, j]))),
                              shape=(len(w), n)).tocsr()
    _, labels = connected_components(incidence.T @ incidence, directed=False)
    anchors = np.unique(labels, return_index=True)[1]
    free = np.setdiff1d(np.arange(n), anchors)
    A = incidence[:, free]
    normal = (A.T @ A).tocsc()
    t = np.zeros((n, d))
    if len(free):
        t[free] = spla.splu(normal).solve(A.T @ (np.sqrt(w)[:, None] * rhs_edges))
    t[~np.isfinite(rotations).all(axis=(1, 2))] = np.nan
    return t
