"""Checks of the arrays the averaging functions take, with clear ValueErrors."""

from __future__ import annotations

import numpy as np

from .. import so
from ..problem import ROTATION_TOLERANCE


def rotations(R, name: str = "rotations") -> np.ndarray:
    """R as a float (n, 3, 3) array of rotations, n >= 1."""
    R = np.asarray(R, dtype=float)
    if R.ndim != 3 or R.shape[1:] != (3, 3) or len(R) == 0:
        raise ValueError(
            f"{name} must be a non-empty (n, 3, 3) array of SO(3) rotations, got shape {R.shape}"
        )
    bad = so.rotation_errors(R, ROTATION_TOLERANCE)
    if len(bad):
        raise ValueError(
            f"{name}[{bad[0]}] is not a rotation (NaN/inf, R^T R != I or "
            f"det != 1 beyond {ROTATION_TOLERANCE})"
        )
    return R


def rotation(R, name: str) -> np.ndarray:
    """A single (3, 3) rotation."""
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3):
        raise ValueError(f"{name} must be a (3, 3) rotation, got shape {R.shape}")
    return rotations(R[None], name)[0]


def weights(w, n: int) -> np.ndarray:
    """Weights (n,), finite, >= 0 and not all 0; ones when w is None."""
    if w is None:
        return np.ones(n)
    w = np.asarray(w, dtype=float)
    if w.shape != (n,):
        raise ValueError(f"weights must have shape ({n},), got {w.shape}")
    invalid = np.flatnonzero(~np.isfinite(w) | (w < 0))
    if len(invalid):
        raise ValueError(f"weight {w[invalid[0]]} at {invalid[0]} must be finite and >= 0")
    if not w.sum() > 0:
        raise ValueError("weights must not all be zero")
    return np.ascontiguousarray(w)
