"""GTSAM interop: rotation measurements out of a factor graph, rotations in and out of Values."""
from __future__ import annotations

import gtsam
import numpy as np

#: Between factors whose rotation part we average: class -> (d, rotation of the measurement).
_BETWEEN = {
    gtsam.BetweenFactorRot3: (3, lambda m: m.matrix()),
    gtsam.BetweenFactorPose3: (3, lambda m: m.rotation().matrix()),
    gtsam.BetweenFactorRot2: (2, lambda m: m.matrix()),
    gtsam.BetweenFactorPose2: (2, lambda m: m.rotation().matrix()),
}

#: Prior factors: a rotation measured from the world frame, i.e. from a key fixed at I.
_PRIOR = {
    gtsam.PriorFactorRot3: (3, lambda m: m.matrix()),
    gtsam.PriorFactorPose3: (3, lambda m: m.rotation().matrix()),
    gtsam.PriorFactorRot2: (2, lambda m: m.matrix()),
    gtsam.PriorFactorPose2: (2, lambda m: m.rotation().matrix()),
}

#: Index range of the rotation in each measurement type's tangent space (GTSAM order).
_ROTATION_SLICE = {
    gtsam.BetweenFactorRot3: slice(0, 3),
    gtsam.BetweenFactorPose3: slice(0, 3),  # Pose3 tangent = [omega, v]
    gtsam.BetweenFactorRot2: slice(0, 1),
    gtsam.BetweenFactorPose2: slice(2, 3),  # Pose2 tangent = [x, y, theta]
    gtsam.PriorFactorRot3: slice(0, 3),
    gtsam.PriorFactorPose3: slice(0, 3),
    gtsam.PriorFactorRot2: slice(0, 1),
    gtsam.PriorFactorPose2: slice(2, 3),
}

ISOTROPY_TOLERANCE = 1e-9

#: The low 56 bits of a gtsam Symbol key hold its index, the high byte its character.
_SYMBOL_INDEX_BITS = 56


def key_text(key) -> str:
    """A key as the user wrote it: ``x0`` for a gtsam ``Symbol`` key (its high byte a
    printable character, as GTSAM's ``DefaultKeyFormatter`` prints it), else the integer."""
    key = int(key.key()) if isinstance(key, gtsam.Symbol) else int(key)
    if 0 <= key < 2**64:
        char = key >> _SYMBOL_INDEX_BITS
        if 32 <= char < 127:
            return f"{chr(char)}{key & ((1 << _SYMBOL_INDEX_BITS) - 1)}"
    return str(key)


def keys_text(keys, shown: int = 4) -> str:
    """``[x0, x1, ...]``: at most ``shown`` keys, each as :func:`key_text` prints it."""
    keys = list(keys)
    listed = ", ".join(key_text(k) for k in keys[:shown])
    return f"[{listed}{', ...' if len(keys) > shown else ''}]"


def rotation_kappa(noise_model, rotation: slice, reduction: str | None, where: str) -> float:
    """kappa = 1/sigma^2 of the rotation block of a Gaussian noise model.

    An anisotropic block raises unless ``reduction="trace"``: kappa = r / tr(Sigma_rot).
    Sigma_rot is the rotation block of the model's *covariance* (as GTSAM's Shonan averaging
    reads it): the marginal covariance of the rotation, (Omega_RR - Omega_Rt Omega_tt^-1
    Omega_tR)^-1 for a full pose information Omega. ``Problem.from_g2o`` reads a file's
    rotation block Omega_RR of the information instead (SE-Sync's convention), which gives a
    larger kappa when Omega couples rotation and translation (docs/conventions.md).
    """
    if isinstance(noise_model, gtsam.noiseModel.Constrained):
        raise ValueError(f"constrained noise models are not supported ({where}): use a small "
                         "sigma, e.g. gtsam.noiseModel.Isotropic.Sigma(dim, 1e-3)")
    if isinstance(noise_model, gtsam.noiseModel.Robust):
        raise ValueError(f"{where}: robust noise models are not supported (the certificate "
                         "is for the least-squares cost); pass the underlying Gaussian model")
    if not hasattr(noise_model, "covariance"):
        raise ValueError(f"{where}: noise model {type(noise_model).__name__} has no covariance")
    cov = np.atleast_2d(noise_model.covariance())[rotation, rotation]
    r = cov.shape[0]
    variance = np.trace(cov) / r
    if not np.isfinite(variance) or variance <= 0:
        raise ValueError(f"{where}: rotation variance {variance} must be finite and positive")
    if reduction is None:
        if np.abs(cov - variance * np.eye(r)).max() > ISOTROPY_TOLERANCE * variance:
            raise ValueError(f"{where}: rotation noise is anisotropic (covariance diagonal "
                             f"{np.diag(cov)}); pass reduction='trace' to use kappa = "
                             "r / tr(Sigma_rot)")
    elif reduction != "trace":
        raise ValueError(f"reduction must be None or 'trace', got {reduction!r}")
    return 1.0 / variance


def between_measurements(graph: gtsam.NonlinearFactorGraph, reduction: str | None = None,
                         anchor: int | None = None):
    """(edges of gtsam keys (m, 2), R_ij (m, d, d), kappa (m,)) of a graph's between factors.

    With an ``anchor`` key (one the graph does not use), each ``PriorFactor{Rot2,Rot3,Pose2,
    Pose3}`` on key k with prior rotation Rbar becomes the edge (anchor, k) with R_ij = Rbar:
    GTSAM's prior error Log(Rbar^T R_k) is the between error of a key fixed at R_anchor = I.
    Without one, priors are rejected like every other non-between factor.
    """
    edges, rotations, kappa, dims = [], [], [], set()
    for index in range(graph.size()):
        factor = graph.at(index)
        if factor is None:
            continue  # an empty slot left by graph.remove()
        kind = type(factor)
        if kind in _BETWEEN:
            d, rotation_of = _BETWEEN[kind]
            keys, measured = factor.keys(), factor.measured()
        elif kind in _PRIOR and anchor is not None:
            d, rotation_of = _PRIOR[kind]
            keys, measured = [anchor, factor.keys()[0]], factor.prior()
        else:
            raise ValueError(f"factor {index} is a {kind.__name__}; only BetweenFactor"
                             "{Rot2,Rot3,Pose2,Pose3} and PriorFactor{Rot2,Rot3,Pose2,Pose3} "
                             "carry rotation measurements")
        dims.add(d)
        if len(dims) > 1:
            raise ValueError(f"factor {index}: the graph mixes 2D and 3D measurements")
        shown = factor.keys() if kind in _BETWEEN else keys[1:]
        where = f"factor {index}, keys {', '.join(key_text(k) for k in shown)}"
        if not np.isfinite(measured.matrix()).all():
            raise ValueError(f"{where} ({kind.__name__}): the measured "
                             f"{type(measured).__name__} is not finite (NaN or inf in its "
                             f"rotation or translation):\n{measured.matrix()}")
        edges.append(keys)
        rotations.append(rotation_of(measured))
        kappa.append(rotation_kappa(factor.noiseModel(), _ROTATION_SLICE[kind], reduction,
                                    where))
    if not edges:
        raise ValueError("the graph has no between factors")
    # gtsam keys are unsigned 64-bit: Problem.from_arrays rejects those beyond int64.
    return np.array(edges, dtype=np.uint64), np.array(rotations), np.array(kappa)


def unused_key(keys) -> int:
    """A non-negative int64 key outside ``keys`` (for the virtual world key of priors)."""
    keys = np.asarray(keys, dtype=np.int64)
    top = int(keys.max()) if len(keys) else -1
    if top + 1 < 2**63:
        return max(top + 1, 0)
    free = np.setdiff1d(np.arange(len(keys) + 1), keys)   # some key in 0..len(keys) is free
    return int(free[0])


def rotations_from_values(values: gtsam.Values, keys: np.ndarray, d: int,
                          world: int | None = None) -> np.ndarray:
    """(n, d, d) rotations of the Rot2/Rot3 or Pose2/Pose3 values under ``keys``; the
    ``world`` key (the virtual key of priors, ``Problem.world``) is the identity by definition
    and is never read from ``values``."""
    kinds = ((values.atRot3, lambda x: x.matrix()),
             (values.atPose3, lambda x: x.rotation().matrix())) if d == 3 else \
        ((values.atRot2, lambda x: x.matrix()), (values.atPose2, lambda x: x.rotation().matrix()))
    rotations = []
    for key in keys.tolist():
        if key == world:
            rotations.append(np.eye(d))
            continue
        if not values.exists(key):
            missing = [k for k in keys.tolist() if k != world and not values.exists(k)]
            raise ValueError(f"initial Values lack {len(missing)} keys, e.g. "
                             f"{keys_text(missing, 5)}")
        for get, rotation in kinds:
            try:
                rotations.append(rotation(get(key)))
                break
            except RuntimeError:
                continue
        else:
            raise ValueError(f"initial value of key {key_text(key)} is neither a Rot{d} nor a "
                             f"Pose{d}")
    return np.array(rotations)


def gtsam_rotation(R: np.ndarray):
    """``gtsam.Rot3`` (3 x 3) or ``gtsam.Rot2`` (2 x 2) of a rotation matrix."""
    if R.shape == (3, 3):
        return gtsam.Rot3(R)
    if R.shape == (2, 2):
        return gtsam.Rot2.fromCosSin(R[0, 0], R[1, 0])
    raise ValueError(f"gtsam has no rotation type for a {R.shape} matrix")


def rotations_to_values(keys: np.ndarray, rotations: np.ndarray) -> gtsam.Values:
    """``gtsam.Values`` of Rot3 (d = 3) or Rot2 (d = 2) under the given keys."""
    if len(keys) and np.min(keys) < 0:
        raise ValueError(f"key {int(np.min(keys))} is negative: gtsam keys are unsigned; use "
                         "the rotations array with its keys instead of gtsam.Values")
    values = gtsam.Values()
    for key, R in zip(keys, rotations):
        values.insert(int(key), gtsam_rotation(R))
    return values


def son_to_values(keys: np.ndarray, Q: np.ndarray) -> gtsam.Values:
    """``gtsam.Values`` of SOn (n, p, p) under the given keys."""
    values = gtsam.Values()
    for key, M in zip(keys, Q):
        values.insert(int(key), gtsam.SOn.FromMatrix(M))
    return values


def son_from_values(values: gtsam.Values, keys: np.ndarray) -> np.ndarray:
    """(n, p, p) matrices of the SOn values under the given keys."""
    return np.array([values.atSOn(int(key)).matrix() for key in keys])
