"""Conjugate rotation averaging (Hartley et al. 2013, Sec. 6): the rotation S with
R_i S ~ S L_i for pairs (R_i, L_i) (hand-eye and rig calibration: L_i = S^-1 R_i S are the
motions R_i seen in the other frame), minimizing sum_i w_i d(S^-1 R_i S, L_i)^p (eq. 22).

Methods:

- ``"quaternion"`` (Sec. 6.1, linear): s minimizing sum_i w_i ||r_i s - s l_i||^2 over unit
  quaternions, the smallest eigenvector of a 4x4 matrix, with r_i, l_i chosen with
  non-negative real part. Under conditions 1-3 of Sec. 6 (all rotation angles at most
  theta_max < pi, residuals at most delta_max, theta_max + delta_max / 2 <= pi) this is the
  global minimum of the squared quaternion distance (Lemma 4).
- ``"axis"`` (Sec. 6.1): the same cost written as the alignment of the weighted axes
  sin(theta_i/2) r_i and sin(phi_i/2) l_i, solved by Procrustes (SVD); the same S as
  ``"quaternion"``, under the same conditions.
- ``"park-martin"`` (Sec. 6.2): Procrustes on the angle-weighted axes log R_i, log L_i,
  minimizing sum ||log R_i - S log L_i||^2 (Park and Martin's (M^T M)^(-1/2) M^T, here with
  the det = +1 projection).
- ``"geodesic-l1"`` (Alg. 4): gradient descent with geodesic line search on
  sum_i w_i d_angle(R_i S, S L_i). The paper's line 2 starts from the quaternion L2 mean of all
  R_i and L_i, which is not an estimate of S; here it starts from the ``"quaternion"``
  solution. Terms with R_i S = S L_i exactly are left out of the direction (their
  subgradients do not form a ball, so eq. 18's test does not apply); the descent then stops
  where no step lowers the cost.

All need two pairs whose rotation axes are not parallel (Sec. 6, minimal configurations).
:func:`conjugate_conditions` checks conditions 1-3 at a solution and says when they fail
(rotation angles near pi, where the axis sign is ambiguous); ``"quaternion"`` and ``"axis"``
warn when they fail at their solution.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from .. import _core, so
from . import inputs, quaternion

METHODS = ("quaternion", "axis", "park-martin", "geodesic-l1")


@dataclass(frozen=True)
class ConjugateConditions:
    """Conditions 1-3 of Sec. 6 at a solution S.

    theta_max : the largest rotation angle among the R_i and L_i (condition 1 needs < pi).
    delta_max : the largest residual d_angle(S^-1 R_i S, L_i) (condition 2).
    satisfied : theta_max < pi and theta_max + delta_max / 2 <= pi (condition 3).
    message : what holds or fails, in words.
    """

    theta_max: float
    delta_max: float
    satisfied: bool
    message: str


def conjugate_conditions(R, L, S) -> ConjugateConditions:
    """Check conditions 1-3 of Sec. 6 for pairs (R_i, L_i) at the rotation S."""
    from scipy.spatial.transform import Rotation

    R, L = _pairs(R, L)
    S = inputs.rotation(S, "S")
    theta_max = float(
        max(Rotation.from_matrix(R).magnitude().max(), Rotation.from_matrix(L).magnitude().max())
    )
    delta_max = float(_residual_angles(R, L, S).max())
    satisfied = theta_max < np.pi and theta_max + delta_max / 2 <= np.pi
    if satisfied:
        message = (
            f"conditions 1-3 hold: theta_max = {theta_max:.4g} < pi and theta_max + "
            f"delta_max/2 = {theta_max + delta_max / 2:.4g} <= pi"
        )
    else:
        message = (
            f"conditions 1-3 of Sec. 6 fail: theta_max = {theta_max:.4g} rad, delta_max "
            f"= {delta_max:.4g} rad, theta_max + delta_max/2 = "
            f"{theta_max + delta_max / 2:.4g} (must be <= pi with theta_max < pi); "
            "rotation angles near pi make the axis signs ambiguous, so the quaternion "
            "and axis solutions may not minimize the quaternion distance"
        )
    return ConjugateConditions(theta_max, delta_max, bool(satisfied), message)


def conjugate(
    R,
    L,
    *,
    method: str = "quaternion",
    weights=None,
    tol: float = 1e-10,
    max_iterations: int = 1000,
) -> np.ndarray:
    """The rotation S (3, 3) with R_i S ~ S L_i for R, L of shape (n, 3, 3) (module docstring).

    weights : (n,) w_i >= 0; ones by default. ``tol`` and ``max_iterations`` bound the
    iterations of ``"geodesic-l1"`` (step length in radians).
    """
    from scipy.spatial.transform import Rotation

    R, L = _pairs(R, L)
    w = inputs.weights(weights, len(R))
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if method == "park-martin":
        a, b = Rotation.from_matrix(R).as_rotvec(), Rotation.from_matrix(L).as_rotvec()
        return so.project_to_rotations(np.einsum("i,ia,ib->ab", w, a, b))
    r = quaternion.upper(quaternion.from_rotations(R))
    l_ = quaternion.upper(quaternion.from_rotations(L))
    if method == "axis":
        S = so.project_to_rotations(np.einsum("i,ia,ib->ab", w, r[:, :3], l_[:, :3]))
    else:
        S = quaternion.to_rotations(_linear_quaternion(r, l_, w))
    if method == "geodesic-l1":
        s0 = quaternion.from_rotations(S[None])[0]
        s, _, _ = _core.averaging.conjugate_l1(r, l_, w, s0, tol, max_iterations)
        return quaternion.to_rotations(s)
    conditions = conjugate_conditions(R, L, S)
    if not conditions.satisfied:
        warnings.warn(conditions.message, RuntimeWarning, stacklevel=2)
    return S


def conjugate_cost(R, L, S, *, metric: str = "geodesic", order: int = 1, weights=None) -> float:
    """sum_i w_i d(S^-1 R_i S, L_i)^order (eq. 22; d(R_i S, S L_i) is the same distance)."""
    R, L = _pairs(R, L)
    w = inputs.weights(weights, len(R))
    theta = _residual_angles(R, L, inputs.rotation(S, "S"))
    d = {
        "geodesic": theta,
        "chordal": 2 * np.sqrt(2) * np.sin(theta / 2),
        "quaternion": 2 * np.sin(theta / 4),
    }.get(metric)
    if d is None:
        raise ValueError(f"metric must be 'geodesic', 'chordal' or 'quaternion', got {metric!r}")
    return float(w @ d**order)


def _pairs(R, L):
    R, L = inputs.rotations(R, "R"), inputs.rotations(L, "L")
    if len(R) != len(L):
        raise ValueError(f"R and L must pair up, got {len(R)} and {len(L)} rotations")
    return R, L


def _residual_angles(R, L, S) -> np.ndarray:
    """d_angle(R_i S, S L_i): the angle of (R_i S)^T S L_i."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(np.swapaxes(R @ S, 1, 2) @ S @ L).magnitude()


def _linear_quaternion(r, l_, w) -> np.ndarray:
    """Unit s minimizing sum_i w_i ||r_i s - s l_i||^2: the eigenvector of the smallest
    eigenvalue of sum_i w_i B_i^T B_i with B_i = left(r_i) - right(l_i) (Sec. 6.1)."""
    B = quaternion.left_matrix(r) - quaternion.right_matrix(l_)
    _, vectors = np.linalg.eigh(np.einsum("i,iba,ibc->ac", w, B, B))
    return vectors[:, 0]
