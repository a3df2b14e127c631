"""Readers for pose-graph files (g2o and the TORO-style 3D format of gtsam's data).

Every malformed line raises :class:`G2oFormatError` (a ``ValueError``) naming the file, the
line number and the reason; nothing is silently dropped. Supported lines:

``VERTEX_SE3:QUAT id x y z qx qy qz qw``
``EDGE_SE3:QUAT i j x y z qx qy qz qw I_11 I_12 .. I_66`` (21 upper-triangular entries of the
6x6 information in g2o's [translation, rotation] order)
``VERTEX_SE2 id x y theta`` and ``EDGE_SE2 i j x y theta I_11 I_12 I_13 I_22 I_23 I_33``
``VERTEX3 id x y z roll pitch yaw`` and ``EDGE3 i j x y z roll pitch yaw I(21)`` (TORO-style,
as gtsam reads ``sphere2500.txt``: R = Rz(yaw) Ry(pitch) Rx(roll), and the information in
GTSAM's [rotation, translation] order)
``FIX id`` (g2o's gauge hint; recorded, since our solvers fix the gauge themselves).

``EDGE_SE3:QUAT`` and ``EDGE_SE2`` lines may stop after the pose (no information block, as
RAveSS's published files): their information is the identity, and
:attr:`PoseGraphData.information_given` says which edges had one.

Vertex ids are non-negative ASCII integers below 2^63; numbers are decimal or scientific
ASCII (as C's ``strtod`` without hexadecimal), finite. Lines end at ``\n``; fields are
separated by ASCII whitespace; a first field starting with ``#`` makes a comment line. The
text is tokenized by the C++ core in one pass (:func:`shonan_gtsam._core.parse_g2o`), and the
rotations and information are built and checked vectorized.

The measured rotation of an edge is R_ij ~ R_i^T R_j (GTSAM's ``BetweenFactor``).
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import _core

#: Quaternions whose norm differs from 1 by more than this are rejected; closer ones are
#: normalized (files print them to ~6 digits).
QUATERNION_TOLERANCE = 1e-3

#: (name, ids, pose values, information entries) of every tag, indexed by the tag codes of
#: the C++ tokenizer's records (cpp/g2o_reader.hpp).
TAGS = _core.G2O_TAGS

# Permutation from a file's information order to GTSAM's [rotation, translation] order.
_TO_GTSAM_ORDER = {
    "EDGE_SE3:QUAT": [3, 4, 5, 0, 1, 2],
    "EDGE_SE2": [2, 0, 1],
    "EDGE3": [0, 1, 2, 3, 4, 5],
}


class G2oFormatError(ValueError):
    """A malformed pose-graph file: ``path:line: reason``."""

    def __init__(self, path, line: int, reason: str):
        self.path, self.line, self.reason = str(path), line, reason
        super().__init__(f"{path}:{line}: {reason}")


class VertexPoses(Mapping):
    """id -> (R_i, t_i) of the VERTEX lines, a read-only mapping over arrays.

    Attributes
    ----------
    ids : (nv,) int64 vertex ids, in file order.
    rotations : (nv, d, d) and translations : (nv, d) of the vertices.
    """

    def __init__(self, ids=(), rotations=None, translations=None):
        self.ids = np.asarray(ids, dtype=np.int64)
        self.rotations, self.translations = rotations, translations
        self._rows = None

    def __len__(self) -> int:
        return len(self.ids)

    def __iter__(self):
        return iter(self.ids.tolist())

    def __getitem__(self, key):
        if self._rows is None:
            self._rows = dict(zip(self.ids.tolist(), range(len(self.ids))))
        row = self._rows[key]
        return self.rotations[row], self.translations[row]


@dataclass
class PoseGraphData:
    """The measurements of a pose-graph file, in file order.

    Attributes
    ----------
    d : rotation dimension (2 or 3).
    edges : (m, 2) int array of the file's vertex ids (i, j).
    rotations : (m, d, d) measured R_ij.
    translations : (m, d) measured t_ij.
    information : (m, k, k) information matrices in GTSAM's tangent order
        [rotation, translation] (k = 3 for d = 2, 6 for d = 3); the identity for edges
        whose line has no information block.
    lines : (m,) 1-based line number of each edge.
    vertices : mapping id -> (R_i, t_i) of the VERTEX lines (a :class:`VertexPoses`).
    fixed : ids named on FIX lines.
    quaternion_norms : (m,) norm of each edge's quaternion as printed (the rotations are
        built from the re-normalized quaternion), or None for formats without quaternions.
    information_given : (m,) bool, False for edges whose line has no information block
        (``EDGE_SE3:QUAT i j x y z qx qy qz qw``, ``EDGE_SE2 i j x y theta``); None means
        every edge has one.
    """

    path: str
    d: int
    edges: np.ndarray
    rotations: np.ndarray
    translations: np.ndarray
    information: np.ndarray
    lines: np.ndarray
    vertices: Mapping = field(default_factory=dict)
    fixed: list = field(default_factory=list)
    quaternion_norms: np.ndarray | None = None
    information_given: np.ndarray | None = None

    @property
    def has_translations(self) -> bool:
        return bool(np.any(self.translations != 0))

    @property
    def translation_precision(self) -> np.ndarray:
        """(m,) tau = d / tr(Omega_t^{-1}) of the translation block Omega_t (isotropic reduction)."""
        r = 1 if self.d == 2 else 3
        block = self.information[:, r:, r:]
        return self.d / np.trace(np.linalg.inv(block), axis1=1, axis2=2)

    @property
    def rotation_information(self) -> np.ndarray:
        """(m, r, r) rotation block of the information (r = d(d-1)/2)."""
        r = 1 if self.d == 2 else 3
        return self.information[:, :r, :r]

    @property
    def missing_information(self) -> np.ndarray:
        """(m,) bool: edges read without an information block (identity information)."""
        if self.information_given is None:
            return np.zeros(len(self.edges), bool)
        return ~np.asarray(self.information_given, bool)


def quaternion_to_rotation(qx, qy, qz, qw) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of unit quaternions (Hamilton convention, as g2o and
    gtsam); the arguments are scalars or arrays of one shape."""
    x, y, z, w = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (qx, qy, qz, qw)))
    entries = [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
               2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
               2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]
    return np.stack(entries, axis=-1).reshape(x.shape + (3, 3))


def rpy_to_rotation(roll, pitch, yaw) -> np.ndarray:
    """Rz(yaw) Ry(pitch) Rx(roll) (gtsam ``Rot3.Ypr``), (..., 3, 3) for scalars or arrays."""
    r, p, y = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (roll, pitch, yaw)))
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    entries = [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr,
               sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr,
               -sp, cp * sr, cp * cr]
    return np.stack(entries, axis=-1).reshape(r.shape + (3, 3))


def angle_to_rotation(theta) -> np.ndarray:
    """[[cos, -sin], [sin, cos]] of angles, (..., 2, 2)."""
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([c, -s, s, c], axis=-1).reshape(np.shape(theta) + (2, 2))


def rotation_precision(blocks: np.ndarray) -> np.ndarray:
    """kappa = r / tr(Omega^{-1}) of symmetric blocks Omega (m, r, r), r = 1 or 3 (the
    precision of the mean rotation variance, 1/sigma^2 for an isotropic model); NaN where a
    block is not numerically positive definite or its inverse's trace overflows.

    Closed form from the LDL^T pivots of Omega / s, s = max_a |Omega_aa| (no inverse, no
    overflow): tr(Omega^{-1}) = sum_j ||row_j(L^{-1})||^2 / d_j, a sum of positive terms. A
    pivot is at most its diagonal entry, so no overflow or NaN makes a pivot positive.
    """
    r = blocks.shape[-1]
    if r == 1:
        kappa = blocks[:, 0, 0]
        with np.errstate(divide="ignore", over="ignore"):
            return np.where((kappa > 0) & np.isfinite(1 / kappa), kappa, np.nan)
    # the six distinct entries, each a contiguous (m,) array
    a00, a01, a02, a11, a12, a22 = blocks.reshape(-1, 9)[:, [0, 1, 2, 4, 5, 8]].T.copy()
    with np.errstate(all="ignore"):
        s = np.maximum(np.maximum(np.abs(a00), np.abs(a11)), np.abs(a22))
        a00, a01, a02, a11, a12, a22 = (x / s for x in (a00, a01, a02, a11, a12, a22))
        l10, l20 = a01 / a00, a02 / a00
        d1 = a11 - l10 * a01
        l21 = (a12 - l20 * a01) / d1
        d2 = a22 - l20 * a02 - l21 * l21 * d1
        trace = 1 / a00 + (1 + l10 * l10) / d1 + (1 + l21 * l21 + (l10 * l21 - l20) ** 2) / d2
        kappa = s * (3 / trace)
        positive = ((a00 > 0) & (d1 > 0) & (d2 > 0) & (kappa > 0) & np.isfinite(kappa)
                    & np.isfinite(3 / kappa))
    return np.where(positive, kappa, np.nan)


class _Errors:
    """The malformed lines found by the vectorized checks and the tokenizer: the first line
    of the file is reported (and, on one line, the first check in reading order)."""

    def __init__(self, path, records: dict):
        self.path, self.found = path, []
        if records["error"]:
            self.found.append((records["error_line"], 0, records["error"]))

    def add(self, bad: np.ndarray, lines: np.ndarray, order: int, reason) -> None:
        """Rows where ``bad``; ``reason(row)`` says why (rows are in file order)."""
        rows = np.flatnonzero(bad)
        if len(rows):
            self.found.append((int(lines[rows[0]]), order, reason(rows[0])))

    def raise_first(self) -> None:
        if self.found:
            line, _, reason = min(self.found)
            raise G2oFormatError(self.path, line, reason)


def _groups(tags: np.ndarray, mask=None):
    """(tag code, rows) of each tag among the records (``mask``: only those); rows is a
    slice when one tag covers every record. A loop over the (at most two) tags of a kind."""
    codes = np.flatnonzero(np.bincount(tags if mask is None else tags[mask], minlength=len(TAGS)))
    if len(codes) == 1 and (mask is None or mask.all()):
        return [(codes[0], slice(None))]
    keep = np.ones(len(tags), bool) if mask is None else mask
    return [(code, np.flatnonzero(keep & (tags == code))) for code in codes]


def _poses(tags, values, lines, d: int, errors: _Errors):
    """(R, t, quaternion norms (NaN where the tag has none)) of records, vectorized per tag."""
    R = np.empty((len(tags), d, d))
    norms = np.full(len(tags), np.nan)
    for code, rows in _groups(tags):
        name, v = TAGS[code][0], values[rows]
        if name.endswith("SE2"):
            R[rows] = angle_to_rotation(v[:, 2])
        elif name.endswith("3"):  # TORO EDGE3 / VERTEX3
            R[rows] = rpy_to_rotation(v[:, 3], v[:, 4], v[:, 5])
        else:
            q = v[:, 3:7]
            with np.errstate(over="ignore"):
                norm = np.sqrt(np.einsum("ij,ij->i", q, q))
            errors.add(~(np.abs(norm - 1.0) <= QUATERNION_TOLERANCE), lines[rows], 1,
                       lambda k: f"{name}: quaternion norm {norm[k]:.6g} is not 1 "
                                 f"(tolerance {QUATERNION_TOLERANCE})")
            with np.errstate(all="ignore"):
                R[rows] = quaternion_to_rotation(*(q / norm[:, None]).T)
            norms[rows] = norm
    return R, values[:, :d].copy(), norms


def _gtsam_order_index(name: str, k: int) -> np.ndarray:
    """(k, k) positions in a file's upper-triangular information of GTSAM's entries."""
    perm = np.array(_TO_GTSAM_ORDER[name])
    a, b = np.minimum.outer(perm, perm), np.maximum.outer(perm, perm)
    return a * k - a * (a - 1) // 2 + (b - a)


def _information(records: dict, d: int, errors: _Errors) -> np.ndarray:
    """(m, k, k) information in GTSAM order (identity where the line has none). The rotation
    block must be positive definite; the full matrix is not checked: rotation averaging
    uses only that block, and public files have indefinite translation-rotation blocks
    (cubicle.g2o line 5753)."""
    tags, values, lines = records["edge_tag"], records["edge_values"], records["edge_line"]
    given = records["edge_has_information"].astype(bool)
    k, r = (3, 1) if d == 2 else (6, 3)
    info = np.empty((len(tags), k, k))
    info[~given] = np.eye(k)
    for code, rows in _groups(tags, given):
        name, pose = TAGS[code][0], TAGS[code][2]
        info[rows] = values[rows, pose:pose + k * (k + 1) // 2][:, _gtsam_order_index(name, k)]
    block = info[:, :r, :r]
    kappa = rotation_precision(block)
    bad = np.isnan(kappa)
    # lambda_min >= kappa / r: only nearly singular blocks need the eigenvalues themselves.
    scale = np.diagonal(block, axis1=1, axis2=2).max(axis=1)  # max |entry| when positive
    close = np.flatnonzero(~bad & (kappa < 1e-8 * r * scale))
    if len(close):
        bad[close] = np.linalg.eigvalsh(block[close])[:, 0] <= 0
    errors.add(bad, lines, 3, lambda row: (
        f"{TAGS[tags[row]][0]}: rotation information must be positive definite and "
        f"invertible (eigenvalue {np.linalg.eigvalsh(block[row])[0]:.3g})"))
    return info


def read_pose_graph(path) -> PoseGraphData:
    """Parse a g2o / TORO pose-graph file (see the module docstring for the lines read).

    The text is tokenized in C++ (``_core.parse_g2o``); the geometry is vectorized here.
    Raises :class:`G2oFormatError` naming the first malformed line, ``OSError`` when the file
    cannot be read.
    """
    path = Path(path)
    records = _core.parse_g2o(path.read_bytes())
    return _pose_graph(path, records)


def _pose_graph(path: Path, records: dict) -> PoseGraphData:
    errors, d = _Errors(path, records), records["d"]
    edges, lines = records["edge_ids"], records["edge_line"]
    vertex_ids, vertex_lines = records["vertex_id"], records["vertex_line"]
    if d == 0:  # no vertex or edge line was read
        errors.raise_first()
        raise G2oFormatError(path, 0, "no edges in file")
    vertex_R, vertex_t, _ = _poses(records["vertex_tag"], records["vertex_values"],
                                   vertex_lines, d, errors)
    rotations, translations, norms = _poses(records["edge_tag"], records["edge_values"],
                                            lines, d, errors)
    order = np.argsort(vertex_ids, kind="stable")
    repeated = np.zeros(len(vertex_ids), bool)
    repeated[order[1:]] = vertex_ids[order[1:]] == vertex_ids[order[:-1]]
    errors.add(repeated, vertex_lines, 2, lambda k: f"vertex {vertex_ids[k]} is declared twice")
    errors.add(edges[:, 0] == edges[:, 1], lines, 2,
               lambda k: f"self-loop on vertex {edges[k, 0]}")
    information = _information(records, d, errors)
    errors.raise_first()
    if len(edges) == 0:
        raise G2oFormatError(path, 0, "no edges in file")
    fixed, fix_lines = records["fix_id"], records["fix_line"]
    if len(vertex_ids):
        errors.add(~np.isin(fixed, vertex_ids), fix_lines, 0, lambda k: (
            f"FIX names vertex {fixed[k]}, which has no VERTEX line"))
        errors.raise_first()
        missing = ~np.isin(edges, vertex_ids)
        if missing.any():
            row, col = np.argwhere(missing)[0]
            raise G2oFormatError(path, int(lines[row]), f"edge to vertex {edges[row, col]}, "
                                 "which has no VERTEX line")
    given = records["edge_has_information"].astype(bool)
    return PoseGraphData(
        str(path), d, edges, rotations, translations, information, lines,
        VertexPoses(vertex_ids, vertex_R, vertex_t), fixed.tolist(),
        None if np.isnan(norms).any() else norms, None if given.all() else given)


# ---------------------------------------------------------------------------- writers
def rotation_to_quaternion(R: np.ndarray) -> np.ndarray:
    """(qx, qy, qz, qw) of a rotation matrix, qw >= 0 (gtsam's Rot3.toQuaternion, as g2o)."""
    import gtsam

    q = gtsam.Rot3(R).toQuaternion()
    out = np.array([q.x(), q.y(), q.z(), q.w()])
    return -out if out[3] < 0 else out


def write_poses_g2o(path, keys, rotations: np.ndarray, translations=None) -> None:
    """Poses as g2o vertices: ``VERTEX_SE3:QUAT`` in 3D, ``VERTEX_SE2`` in 2D. Without
    ``translations`` they are zero (the rotation-only convention of the RAveSS ``*_SO3.g2o``
    files). Keys with NaN rotations (isolated, unsolved) are skipped."""
    d = rotations.shape[-1]
    translations = np.zeros((len(keys), d)) if translations is None else translations
    with Path(path).open("w") as handle:
        for key, R, t in zip(keys, rotations, translations):
            if not np.all(np.isfinite(R)):
                continue
            position = " ".join(f"{x:.17g}" for x in t)
            if d == 3:
                q = " ".join(f"{x:.17g}" for x in rotation_to_quaternion(R))
                handle.write(f"VERTEX_SE3:QUAT {int(key)} {position} {q}\n")
            elif d == 2:
                handle.write(f"VERTEX_SE2 {int(key)} {position} "
                             f"{math.atan2(R[1, 0], R[0, 0]):.17g}\n")
            else:
                raise ValueError(f"g2o has no vertex type for d = {d}")


def result_report(result) -> dict:
    """A JSON-ready dict of a Result: summary, bound, levels, timings and components."""
    def level(record):
        return {k: float(v) if isinstance(v, (float, np.floating)) else v
                for k, v in vars(record).items()}

    report = {
        "method": result.method, "status": result.status.name,
        "status_text": result.status.value, "certified": bool(result.certified),
        "cost": float(result.cost), "lower_bound": float(result.lower_bound),
        "suboptimality": float(result.suboptimality),
        "relative_suboptimality": float(result.relative_suboptimality),
        "tolerance": float(result.tolerance), "lambda_min": float(result.lambda_min),
        "p": int(result.p), "n": int(len(result.keys)), "d": int(result.d),
        "levels": [level(r) for r in result.levels],
        "timings": {k: float(v) for k, v in result.timings.items()},
        "isolated_keys": [int(k) for k in result.isolated_keys],
    }
    if result.components:
        report["components"] = [dict(result_report(c), keys=[int(k) for k in c.keys])
                                for c in result.components]
    return report


def write_report(path, result) -> None:
    """``.json``: :func:`result_report`; ``.csv``: one row per key (key, then the row-major
    rotation matrix), NaN for isolated keys."""
    path = Path(path)
    if path.suffix == ".json":
        import json

        path.write_text(json.dumps(result_report(result), indent=2) + "\n")
    elif path.suffix == ".csv":
        d = result.d
        header = ["key"] + [f"r{a + 1}{b + 1}" for a in range(d) for b in range(d)]
        rows = [",".join(header)]
        for key, R in zip(result.keys, result.rotations):
            rows.append(",".join([str(int(key))] + [f"{x:.17g}" for x in R.ravel()]))
        path.write_text("\n".join(rows) + "\n")
    else:
        raise ValueError(f"{path}: report format must be .json or .csv")
