"""GTSAM interop: rotation measurements out of a factor graph, rotations in and out of Values."""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

#: Between factors whose rotation part we average: class -> d.
_BETWEEN = {
    gtsam.BetweenFactorRot3: 3,
    gtsam.BetweenFactorPose3: 3,
    gtsam.BetweenFactorRot2: 2,
    gtsam.BetweenFactorPose2: 2,
}

#: Prior factors: a rotation measured from the world frame, i.e. from a key fixed at I.
_PRIOR = {
    gtsam.PriorFactorRot3: 3,
    gtsam.PriorFactorPose3: 3,
    gtsam.PriorFactorRot2: 2,
    gtsam.PriorFactorPose2: 2,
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

#: The factor codes :func:`read_factors` reads, between factors first.
KINDS = (*_BETWEEN, *_PRIOR)

#: Rotation dimension of each factor class.
_DIMENSION = {**_BETWEEN, **_PRIOR}

#: The gtsam type a factor class measures (for error messages).
_MEASURED_NAME = {
    kind: kind.__name__.replace("BetweenFactor", "").replace("PriorFactor", "")
    for kind in (*_BETWEEN, *_PRIOR)
}

#: A gtsam noise model's rotation covariance Sigma_rot counts as isotropic (``from_graph``
#: without ``reduction``) when max |Sigma_rot - sigma^2 I| <= this * sigma^2, sigma^2 =
#: tr(Sigma_rot) / r: a test of the whole block, off-diagonal entries included, of the
#: covariance gtsam computes from the model's square-root information. Not
#: ``problem.VARIANCE_SPREAD_TOLERANCE`` (1e-12), which compares only the diagonal of a
#: file's inverted information and decides a weight rather than an error; both values are
#: kept as they were.
NOISE_ISOTROPY_TOLERANCE = 1e-9
#: The old name of :data:`NOISE_ISOTROPY_TOLERANCE`.
ISOTROPY_TOLERANCE = NOISE_ISOTROPY_TOLERANCE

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


def check_gaussian(noise_model, where: str) -> None:
    """``ValueError`` unless the noise model is Gaussian with a finite covariance (not
    constrained, not robust: the certificate is for the least-squares cost)."""
    if isinstance(noise_model, gtsam.noiseModel.Constrained):
        raise ValueError(
            f"constrained noise models are not supported ({where}): use a small "
            "sigma, e.g. gtsam.noiseModel.Isotropic.Sigma(dim, 1e-3)"
        )
    if isinstance(noise_model, gtsam.noiseModel.Robust):
        raise ValueError(
            f"{where}: robust noise models are not supported (the certificate "
            "is for the least-squares cost); pass the underlying Gaussian model"
        )
    if not hasattr(noise_model, "covariance"):
        raise ValueError(f"{where}: noise model {type(noise_model).__name__} has no covariance")


def rotation_kappa(noise_model, rotation: slice, reduction: str | None, where: str) -> float:
    """kappa = 1/sigma^2 of the rotation block of a Gaussian noise model.

    An anisotropic block raises unless ``reduction="trace"``: kappa = r / tr(Sigma_rot).
    Sigma_rot is the rotation block of the model's *covariance* (as GTSAM's Shonan averaging
    reads it): the marginal covariance of the rotation, (Omega_RR - Omega_Rt Omega_tt^-1
    Omega_tR)^-1 for a full pose information Omega. ``Problem.from_g2o`` reads a file's
    rotation block Omega_RR of the information instead (SE-Sync's convention), which gives a
    larger kappa when Omega couples rotation and translation (docs/conventions.md).
    """
    check_gaussian(noise_model, where)
    cov = np.atleast_2d(noise_model.covariance())[rotation, rotation]
    r = cov.shape[0]
    variance = np.trace(cov) / r
    if not np.isfinite(variance) or variance <= 0:
        raise ValueError(f"{where}: rotation variance {variance} must be finite and positive")
    if reduction is None:
        if np.abs(cov - variance * np.eye(r)).max() > NOISE_ISOTROPY_TOLERANCE * variance:
            raise ValueError(
                f"{where}: rotation noise is anisotropic (covariance diagonal "
                f"{np.diag(cov)}); pass reduction='trace' to use kappa = "
                "r / tr(Sigma_rot)"
            )
    elif reduction != "trace":
        raise ValueError(f"reduction must be None or 'trace', got {reduction!r}")
    return 1.0 / variance


@dataclass(frozen=True)
class Factors:
    """The rotation-carrying factors of a graph, read in one pass (:func:`read_factors`).

    Attributes
    ----------
    d : the rotation dimension (2 or 3).
    positions : (m,) index of each factor in the graph.
    kinds : (m,) each factor's class as an index into :data:`KINDS`.
    keys : (m, 2) uint64: (i, j) of a between factor, (anchor, k) of a prior.
    measured : (m, d + 1, d + 1) the measurement as a homogeneous matrix (a Rot2 / Rot3 with
        translation 0): the rotation R_ij is ``measured[:, :d, :d]``, the translation
        ``measured[:, :d, d]``.
    models : the distinct noise models (gtsam returns one Python object per C++ model).
    model : (m,) index into ``models`` of each factor's.
    """

    d: int
    positions: np.ndarray
    kinds: np.ndarray
    keys: np.ndarray
    measured: np.ndarray
    models: list
    model: np.ndarray

    @property
    def prior(self) -> np.ndarray:
        """(m,) True for the prior factors (rows (anchor, k))."""
        return self.kinds >= len(_BETWEEN)

    def where(self, k: int) -> str:
        """``factor <position>, keys <keys>`` of row k, for error messages."""
        shown = self.keys[k, 1:] if self.prior[k] else self.keys[k]
        return f"factor {self.positions[k]}, keys {', '.join(key_text(int(x)) for x in shown)}"

    def kappa(self, reduction: str | None) -> np.ndarray:
        """(m,) kappa = 1/sigma^2 of each factor's rotation block (:func:`rotation_kappa`),
        computed once per distinct (noise model, rotation block)."""
        starts = np.array([_ROTATION_SLICE[kind].start for kind in KINDS])[self.kinds]
        pairs, first, inverse = np.unique(
            np.stack([self.model, starts], 1), axis=0, return_index=True, return_inverse=True
        )
        values = [
            rotation_kappa(
                self.models[model], _ROTATION_SLICE[KINDS[self.kinds[k]]], reduction, self.where(k)
            )
            for (model, _), k in zip(pairs, first)
        ]
        return np.array(values)[inverse.reshape(-1)]


def between_measurements(graph, reduction: str | None = None, anchor: int | None = None):
    """(edges of gtsam keys (m, 2) uint64, R_ij (m, d, d), kappa (m,)) of a graph's between
    factors, and with an ``anchor`` key its priors as edges (anchor, k): :func:`read_factors`'
    table as the arrays this function returned before that one existed."""
    factors = read_factors(graph, anchor)
    return factors.keys, factors.measured[:, : factors.d, : factors.d], factors.kappa(reduction)


def read_factors(graph, anchor: int | None = None, kinds=None, hint: str | None = None) -> Factors:
    """The between factors (and, with an ``anchor`` key the graph does not use, the prior
    factors as edges (anchor, k)) of ``graph`` in one pass: one loop of a few gtsam calls per
    factor, everything else on the stacked arrays.

    ``kinds``: the factor codes accepted (default: every BetweenFactor / PriorFactor of
    Rot2, Rot3, Pose2, Pose3); any other factor raises ``ValueError`` (with ``hint``, the
    caller's explanation, after its position and class), as do a graph that mixes 2D and 3D
    measurements, one without between factors and a non-finite measurement. A graph's
    ``gtsam.NonlinearFactorGraph`` or any sequence of factors (``size()``, ``at(k)``).
    """
    accepted = {
        kind: code
        for code, kind in enumerate(KINDS)
        if (kind in _BETWEEN or anchor is not None) and (kinds is None or kind in kinds)
    }
    positions: list[int] = []
    kind_codes: list[int] = []
    keys: list[list[int]] = []
    matrices: list[np.ndarray] = []
    model: list[int] = []
    models: dict[int, tuple[int, gtsam.noiseModel.Base]] = {}  # id(noise) -> (index, noise)
    for index in range(graph.size()):
        factor = graph.at(index)
        if factor is None:
            continue  # an empty slot left by graph.remove()
        kind = type(factor)
        code = accepted.get(kind)
        if code is None:
            raise _unaccepted(index, kind, hint)
        if code < len(_BETWEEN):
            keys.append(factor.keys())
            matrices.append(factor.measured().matrix())
        else:
            assert anchor is not None  # a prior is accepted only with an anchor
            keys.append([anchor, factor.keys()[0]])
            matrices.append(factor.prior().matrix())
        noise = factor.noiseModel()
        model.append(models.setdefault(id(noise), (len(models), noise))[0])
        positions.append(index)
        kind_codes.append(code)
    codes = np.array(kind_codes, dtype=np.int64)
    dims = np.array([_DIMENSION[kind] for kind in KINDS])[codes]
    if len(dims) and (dims != dims[0]).any():
        mixed = int(np.flatnonzero(dims != dims[0])[0])
        raise ValueError(f"factor {positions[mixed]}: the graph mixes 2D and 3D measurements")
    d = int(dims[0]) if len(dims) else 3
    measured = np.zeros((len(codes), d + 1, d + 1))
    measured[:, d, d] = 1.0
    shapes = np.array([np.shape(M)[0] for M in matrices], dtype=np.int64)
    for size in np.unique(shapes):  # Rot matrices (d x d) and Pose ones (homogeneous)
        rows = np.flatnonzero(shapes == size)
        measured[rows, :size, :size] = np.array([matrices[k] for k in rows])
    factors = Factors(
        d,
        np.array(positions, dtype=np.int64),
        codes,
        np.array(keys, dtype=np.uint64).reshape(-1, 2),
        measured,
        [noise for _, noise in sorted(models.values(), key=lambda x: x[0])],
        np.array(model, dtype=np.int64),
    )
    bad = np.flatnonzero(~np.isfinite(measured).all(axis=(1, 2)))
    if len(bad):
        k = int(bad[0])
        kind = KINDS[codes[k]]
        raise ValueError(
            f"{factors.where(k)} ({kind.__name__}): the measured "
            f"{_MEASURED_NAME[kind]} is not finite (NaN or inf in its "
            f"rotation or translation):\n{matrices[k]}"
        )
    if factors.prior.all():
        raise ValueError("the graph has no between factors")
    return factors


def _unaccepted(index: int, kind, hint: str | None) -> ValueError:
    """The error for a factor of a class :func:`read_factors` does not take."""
    hint = hint or (
        "only BetweenFactor{Rot2,Rot3,Pose2,Pose3} and "
        "PriorFactor{Rot2,Rot3,Pose2,Pose3} carry rotation measurements"
    )
    return ValueError(f"factor {index} is a {kind.__name__}; {hint}")


def unused_key(keys) -> int:
    """A non-negative int64 key outside ``keys`` (for the virtual world key of priors)."""
    keys = np.asarray(keys, dtype=np.int64)
    top = int(keys.max()) if len(keys) else -1
    if top + 1 < 2**63:
        return max(top + 1, 0)
    free = np.setdiff1d(np.arange(len(keys) + 1), keys)  # some key in 0..len(keys) is free
    return int(free[0])


def rotations_from_values(
    values: gtsam.Values, keys: np.ndarray, d: int, world: int | None = None
) -> np.ndarray:
    """(n, d, d) rotations of the Rot2/Rot3 or Pose2/Pose3 values under ``keys``; the
    ``world`` key (the virtual key of priors, ``Problem.world``) is the identity by definition
    and is never read from ``values``."""
    kinds = (
        ((values.atRot3, lambda x: x.matrix()), (values.atPose3, lambda x: x.rotation().matrix()))
        if d == 3
        else (
            (values.atRot2, lambda x: x.matrix()),
            (values.atPose2, lambda x: x.rotation().matrix()),
        )
    )
    rotations = []
    for key in keys.tolist():
        if key == world:
            rotations.append(np.eye(d))
            continue
        if not values.exists(key):
            missing = [k for k in keys.tolist() if k != world and not values.exists(k)]
            raise ValueError(
                f"initial Values lack {len(missing)} keys, e.g. {keys_text(missing, 5)}"
            )
        for get, rotation in kinds:
            try:
                rotations.append(rotation(get(key)))
                break
            except RuntimeError:
                continue
        else:
            raise ValueError(
                f"initial value of key {key_text(key)} is neither a Rot{d} nor a Pose{d}"
            )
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
        raise ValueError(
            f"key {int(np.min(keys))} is negative: gtsam keys are unsigned; use "
            "the rotations array with its keys instead of gtsam.Values"
        )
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
