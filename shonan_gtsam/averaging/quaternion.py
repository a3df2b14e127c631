"""Unit quaternions as (..., 4) arrays in scipy's and Eigen's (x, y, z, w) order.

The paper writes quaternions scalar first, (cos(theta/2), sin(theta/2) v); here the scalar is
the last coefficient, and the multiplication matrices of eq. 26 are written in that order.
"""

from __future__ import annotations

import numpy as np

from .. import so

#: Unit quaternions (n, 4) of rotation matrices (n, 3, 3), w >= 0.
from_rotations = so.rotations_to_quaternions
#: Rotation matrices (..., 3, 3) of quaternions (..., 4) (normalized first).
to_rotations = so.quaternions_to_rotations
#: The sign of each quaternion with non-negative real part (rotation angle <= pi).
upper = so.nonnegative_scalar


def conjugate(q: np.ndarray) -> np.ndarray:
    """The inverse rotation: (-v, w)."""
    return q * np.array([-1.0, -1.0, -1.0, 1.0])


def _skew(v: np.ndarray) -> np.ndarray:
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2], S[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    return S - np.swapaxes(S, -1, -2)


def left_matrix(p: np.ndarray) -> np.ndarray:
    """(..., 4, 4) matrices with left_matrix(p) q = p q (eq. 26 in (x, y, z, w) order)."""
    return _multiplication(p, 1.0)


def right_matrix(p: np.ndarray) -> np.ndarray:
    """(..., 4, 4) matrices with right_matrix(p) q = q p."""
    return _multiplication(p, -1.0)


def _multiplication(p: np.ndarray, side: float) -> np.ndarray:
    """[[w I + side [v]x, v], [-v^T, w]] for p = (v, w)."""
    v, w = p[..., :3], p[..., 3]
    M = np.empty(p.shape[:-1] + (4, 4))
    M[..., :3, :3] = w[..., None, None] * np.eye(3) + side * _skew(v)
    M[..., :3, 3] = v
    M[..., 3, :3] = -v
    M[..., 3, 3] = w
    return M
