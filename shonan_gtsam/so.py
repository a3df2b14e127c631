"""SO(p) and Stiefel helpers on stacked numpy arrays, in GTSAM's so(p) basis.

GTSAM's ``SOn::Hat`` basis is recursive, not the i<j order (e.g. for p = 4,
``Hat(1..6) = [[0,-6,5,3],[6,0,-4,-2],[-5,4,0,1],[-3,2,-1,0]]``); the compiled core
defines the generators once and everything here takes them from it.
"""

from __future__ import annotations

from functools import cache

import numpy as np

from . import _core

#: Tolerance on R^T R = I and det R = 1 for rotations given by the user.
ROTATION_TOLERANCE = 1e-6


def dim(p: int) -> int:
    """Dimension p(p-1)/2 of SO(p)."""
    return p * (p - 1) // 2


@cache
def basis(p: int) -> np.ndarray:
    """The generators G_k of so(p) in GTSAM's order, shape (p(p-1)/2, p, p)."""
    gens = np.zeros((dim(p), p, p))
    for k, (row, col) in enumerate(_core.so_generators(p)):
        gens[k, row, col] = 1.0
        gens[k, col, row] = -1.0
    gens.setflags(write=False)
    return gens


def hat(xi: np.ndarray, p: int) -> np.ndarray:
    """[xi] = sum_k xi_k G_k for xi of shape (..., p(p-1)/2); returns (..., p, p)."""
    return np.tensordot(np.asarray(xi, dtype=float), basis(p), axes=([-1], [0]))


def vee(X: np.ndarray) -> np.ndarray:
    """Inverse of :func:`hat` on skew-symmetric (..., p, p) matrices."""
    p = X.shape[-1]
    rows, cols = np.array(_core.so_generators(p)).T
    return X[..., rows, cols]


def project_to_rotations(M: np.ndarray) -> np.ndarray:
    """Nearest rotation (Frobenius) to each (..., d, d) block: U diag(1,..,det(UV^T)) V^T.

    For d = 2 in closed form (numpy's batched SVD costs ~1.4 us per block): the rotation by
    theta maximizing tr(R^T M) = a cos(theta) + b sin(theta), a = M_00 + M_11,
    b = M_10 - M_01, is (cos, sin) = (a, b) / hypot(a, b) (the identity where a = b = 0,
    where every rotation is as near). For d = 3, ``_core.polar_rotations3`` (cpp/so.hpp:
    the orthogonal polar factor U V^T by Newton's iteration, which is the nearest rotation
    where det M > 0) with the SVD for the blocks it does not settle."""
    M = np.asarray(M, dtype=float)
    if M.shape[-2:] == (2, 2):
        a, b = M[..., 0, 0] + M[..., 1, 1], M[..., 1, 0] - M[..., 0, 1]
        r = np.hypot(a, b)
        degenerate = r == 0
        c = np.where(degenerate, 1.0, a / np.where(degenerate, 1.0, r))
        s = np.where(degenerate, 0.0, b / np.where(degenerate, 1.0, r))
        return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)
    if M.shape[-2:] == (3, 3) and M.size:
        blocks = np.ascontiguousarray(M.reshape(-1, 3, 3))
        R, settled = _core.polar_rotations3(blocks)
        rest = settled == 0
        if rest.any():
            R[rest] = _svd_projection(blocks[rest])
        return R.reshape(M.shape)
    return _svd_projection(M)


def _svd_projection(M: np.ndarray) -> np.ndarray:
    """U diag(1,..,det(UV^T)) V^T of each block's SVD M = U S V^T."""
    U, _, Vt = np.linalg.svd(M)
    U[..., :, -1] *= det(U @ Vt)[..., None]
    return U @ Vt


def quaternions_to_rotations(q, *, scalar_first: bool = False) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of quaternions (..., 4), each normalized first:
    R = (w^2 - v.v) I + 2 v v^T + 2 w [v]x for q = (v, w), v = (x, y, z) (Hamilton). The
    order is (x, y, z, w), as g2o, gtsam, Eigen and scipy store it, or with ``scalar_first``
    (w, x, y, z), as COLMAP does. The compiled g2o reader's own conversion
    (``_core.quaternion_rotations``, cpp/g2o_reader.hpp); ValueError for a zero or non-finite
    quaternion."""
    q = np.asarray(q, dtype=float)
    if scalar_first:
        q = q[..., [1, 2, 3, 0]]
    R = _core.quaternion_rotations(np.ascontiguousarray(q.reshape(-1, 4)))
    return R.reshape(q.shape[:-1] + (3, 3))


def rotations_to_quaternions(R, *, scalar_first: bool = False) -> np.ndarray:
    """Unit quaternions (..., 4) of rotation matrices (..., 3, 3), of the sign with w >= 0
    (:func:`nonnegative_scalar`), in the order of :func:`quaternions_to_rotations`, which
    inverts it. Eigen's conversion (Shepperd's: from the trace or the largest diagonal
    entry, accurate at every angle), as gtsam's ``Rot3.toQuaternion``."""
    R = np.asarray(R, dtype=float)
    q = nonnegative_scalar(_core.averaging.quaternions(np.ascontiguousarray(R.reshape(-1, 3, 3))))
    if scalar_first:
        q = q[:, [3, 0, 1, 2]]
    return q.reshape(R.shape[:-2] + (4,))


def nonnegative_scalar(q: np.ndarray) -> np.ndarray:
    """The sign of each quaternion (..., 4) (x, y, z, w) with w >= 0 (rotation angle <= pi)."""
    return np.where(q[..., 3:] < 0, -q, q)


def random_rotations(n: int, p: int, rng: np.random.Generator) -> np.ndarray:
    """n Haar-distributed rotations of SO(p): QR of Gaussian matrices with sign fix."""
    Q, R = np.linalg.qr(rng.standard_normal((n, p, p)))
    Q = Q * np.sign(np.diagonal(R, axis1=1, axis2=2))[:, None, :]
    flip = det(Q) < 0
    Q[flip, :, 0] *= -1.0
    return Q


def embed(R: np.ndarray, p: int) -> np.ndarray:
    """Lift (n, d, d) rotations to SO(p) as diag(R_i, I_{p-d}) (GTSAM's ``SOn.Lift``)."""
    n, d, _ = R.shape
    Q = np.broadcast_to(np.eye(p), (n, p, p)).copy()
    Q[:, :d, :d] = R
    return Q


def det(R: np.ndarray) -> np.ndarray:
    """Determinants of (..., d, d) blocks: the explicit formula for d = 2, 3 (numpy's batched
    LU costs ~2 us per block, 30x more), ``np.linalg.det`` otherwise."""
    d = R.shape[-1]
    if d == 2:
        return R[..., 0, 0] * R[..., 1, 1] - R[..., 0, 1] * R[..., 1, 0]
    if d == 3:
        r = [[R[..., i, j] for j in range(3)] for i in range(3)]
        return (
            r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1])
            - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
            + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0])
        )
    return np.linalg.det(R)


def rotation_deviation(R: np.ndarray) -> np.ndarray:
    """(n,) max(|R^T R - I|_max, |det R - 1|) of (n, d, d) blocks (NaN/inf where an entry is)."""
    d = R.shape[-1]
    with np.errstate(invalid="ignore"):
        ortho = np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(d)).max(axis=(-1, -2))
        deviation = np.maximum(ortho, np.abs(det(R) - 1.0))
    return np.where(np.isfinite(ortho), deviation, np.inf)


def rotation_errors(R: np.ndarray, tol: float, deviation: np.ndarray | None = None) -> np.ndarray:
    """Indices of (n, d, d) blocks that are not rotations within ``tol`` (orthogonality, det),
    from their :func:`rotation_deviation` when given."""
    deviation = rotation_deviation(R) if deviation is None else deviation
    return np.flatnonzero(~(deviation <= tol))


def check_rotations(R, shape: tuple, name: str) -> np.ndarray:
    """R as a float array of the given shape whose blocks are rotations within
    ROTATION_TOLERANCE, else ``ValueError`` naming the first bad block."""
    R = np.asarray(R, dtype=float)
    if R.shape != tuple(shape):
        raise ValueError(f"{name} must have shape {tuple(shape)}, got {R.shape}")
    bad = rotation_errors(R, ROTATION_TOLERANCE)
    if len(bad):
        raise ValueError(
            f"{name}[{int(bad[0])}] is not a rotation (NaN/inf, R^T R != I or "
            f"det != 1 beyond {ROTATION_TOLERANCE}); so.project_to_rotations "
            "gives the nearest rotations"
        )
    return R
