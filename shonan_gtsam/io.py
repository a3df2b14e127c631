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

The measured rotation of an edge is R_ij ~ R_i^T R_j (GTSAM's ``BetweenFactor``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

#: Quaternions whose norm differs from 1 by more than this are rejected; closer ones are
#: normalized (files print them to ~6 digits).
QUATERNION_TOLERANCE = 1e-3


class G2oFormatError(ValueError):
    """A malformed pose-graph file: ``path:line: reason``."""

    def __init__(self, path, line: int, reason: str):
        self.path, self.line, self.reason = str(path), line, reason
        super().__init__(f"{path}:{line}: {reason}")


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
        [rotation, translation] (k = 3 for d = 2, 6 for d = 3).
    lines : (m,) 1-based line number of each edge.
    vertices : dict id -> (R_i, t_i) of the VERTEX lines.
    fixed : ids named on FIX lines.
    quaternion_norms : (m,) norm of each edge's quaternion as printed (the rotations are
        built from the re-normalized quaternion), or None for formats without quaternions.
    """

    path: str
    d: int
    edges: np.ndarray
    rotations: np.ndarray
    translations: np.ndarray
    information: np.ndarray
    lines: np.ndarray
    vertices: dict = field(default_factory=dict)
    fixed: list = field(default_factory=list)
    quaternion_norms: np.ndarray | None = None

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


def quaternion_to_rotation(qx, qy, qz, qw) -> np.ndarray:
    """Rotation matrix of a unit quaternion (Hamilton convention, as g2o and gtsam)."""
    x, y, z, w = qx, qy, qz, qw
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def rpy_to_rotation(roll, pitch, yaw) -> np.ndarray:
    """Rz(yaw) Ry(pitch) Rx(roll) (gtsam ``Rot3.Ypr``)."""
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch),
                              math.sin(pitch), math.cos(yaw), math.sin(yaw))
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return Rz @ Ry @ Rx


def angle_to_rotation(theta) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


def _upper_to_symmetric(values, k: int) -> np.ndarray:
    M = np.zeros((k, k))
    M[np.triu_indices(k)] = values
    return M + np.triu(M, 1).T


# tag -> (number of fields after the tag, d, kind)
_FORMATS = {
    "VERTEX_SE3:QUAT": (8, 3, "vertex"),
    "VERTEX_SE2": (4, 2, "vertex"),
    "VERTEX3": (7, 3, "vertex"),
    "EDGE_SE3:QUAT": (30, 3, "edge"),
    "EDGE_SE2": (11, 2, "edge"),
    "EDGE3": (29, 3, "edge"),
    "FIX": (1, None, "fix"),
}

# Permutation from a file's information order to GTSAM's [rotation, translation] order.
_TO_GTSAM_ORDER = {
    "EDGE_SE3:QUAT": [3, 4, 5, 0, 1, 2],
    "EDGE_SE2": [2, 0, 1],
    "EDGE3": [0, 1, 2, 3, 4, 5],
}


class _LineParser:
    def __init__(self, path, number: int, tag: str, fields: list[str]):
        self.path, self.number, self.tag, self.fields = path, number, tag, fields

    def fail(self, reason: str):
        raise G2oFormatError(self.path, self.number, reason)

    def ints(self, count: int) -> list[int]:
        out = []
        for text in self.fields[:count]:
            try:
                value = int(text)
            except ValueError:
                self.fail(f"{self.tag}: vertex id {text!r} is not an integer")
            if value < 0:
                self.fail(f"{self.tag}: vertex id {value} is negative")
            if value >= 2**63:
                self.fail(f"{self.tag}: vertex id {value} does not fit a 64-bit signed key")
            out.append(value)
        return out

    def floats(self, start: int) -> np.ndarray:
        try:
            values = np.array([float(t) for t in self.fields[start:]])
        except ValueError as exc:
            self.fail(f"{self.tag}: non-numeric value ({exc})")
        if not np.all(np.isfinite(values)):
            self.fail(f"{self.tag}: NaN or infinite value")
        return values

    def pose(self, values: np.ndarray, d: int):
        """(R, t, number of values used, quaternion norm or None) of a pose in this tag's
        parameterization."""
        if self.tag.endswith("SE2"):
            return angle_to_rotation(values[2]), values[:2], 3, None
        if self.tag.endswith("3"):  # TORO EDGE3 / VERTEX3
            return rpy_to_rotation(*values[3:6]), values[:3], 6, None
        q = values[3:7]
        with np.errstate(over="ignore"):
            norm = float(np.linalg.norm(q))
        if abs(norm - 1.0) > QUATERNION_TOLERANCE:
            self.fail(f"{self.tag}: quaternion norm {norm:.6g} is not 1 "
                      f"(tolerance {QUATERNION_TOLERANCE})")
        return quaternion_to_rotation(*(q / norm)), values[:3], 7, norm

    def information(self, values: np.ndarray, k: int) -> np.ndarray:
        """The information in GTSAM's order; its rotation block must be positive definite.

        The full matrix is not checked for definiteness: rotation averaging uses only the
        rotation block, and public files have indefinite translation-rotation blocks
        (cubicle.g2o line 5753).
        """
        info = _upper_to_symmetric(values, k)
        perm = _TO_GTSAM_ORDER[self.tag]
        info = info[np.ix_(perm, perm)]
        r = 1 if k == 3 else 3
        lowest = np.linalg.eigvalsh(info[:r, :r])[0]
        with np.errstate(all="ignore"):
            kappa = r / np.trace(np.linalg.inv(info[:r, :r])) if lowest > 0 else 0.0
        if lowest <= 0 or not np.isfinite(kappa) or kappa <= 0:
            self.fail(f"{self.tag}: rotation information must be positive definite and "
                      f"invertible (eigenvalue {lowest:.3g})")
        return info


def read_pose_graph(path) -> PoseGraphData:
    """Parse a g2o / TORO pose-graph file (see the module docstring for the lines read)."""
    path = Path(path)
    edges, rotations, translations, infos, lines, norms = [], [], [], [], [], []
    vertices, fixed, fix_lines, dims = {}, [], [], set()
    with path.open("rb") as handle:
        for number, binary in enumerate(handle, start=1):
            try:
                raw = binary.decode("utf-8-sig" if number == 1 else "utf-8")
            except UnicodeDecodeError as error:
                raise G2oFormatError(path, number, f"not UTF-8 text ({error.reason})") from None
            fields = raw.split()
            if not fields or fields[0].startswith("#"):
                continue
            tag, rest = fields[0], fields[1:]
            if tag not in _FORMATS:
                raise G2oFormatError(path, number, f"unknown tag {tag!r}")
            count, d, kind = _FORMATS[tag]
            line = _LineParser(path, number, tag, rest)
            if len(rest) != count:
                line.fail(f"{tag} needs {count} fields, found {len(rest)}")
            if kind == "fix":
                fixed.extend(line.ints(1))
                fix_lines.append(number)
                continue
            if dims and d not in dims:
                line.fail(f"{tag} is {d}D but earlier lines are {dims.pop()}D")
            dims.add(d)
            ids = line.ints(1 if kind == "vertex" else 2)
            values = line.floats(len(ids))
            R, t, used, norm = line.pose(values, d)
            if kind == "vertex":
                if ids[0] in vertices:
                    line.fail(f"vertex {ids[0]} is declared twice")
                vertices[ids[0]] = (R, t)
                continue
            if ids[0] == ids[1]:
                line.fail(f"self-loop on vertex {ids[0]}")
            k = 3 if d == 2 else 6
            infos.append(line.information(values[used:], k))
            edges.append(ids)
            rotations.append(R)
            translations.append(t)
            lines.append(number)
            norms.append(norm)
    if not edges:
        raise G2oFormatError(path, 0, "no edges in file")
    d = dims.pop()
    edges = np.array(edges, dtype=np.int64)
    for key, number in zip(fixed, fix_lines):
        if vertices and key not in vertices:
            raise G2oFormatError(path, number, f"FIX names vertex {key}, which has no VERTEX line")
    if vertices:
        missing = ~np.isin(edges, np.fromiter(vertices, dtype=np.int64))
        if missing.any():
            row, col = np.argwhere(missing)[0]
            raise G2oFormatError(path, lines[row], f"edge to vertex {edges[row, col]}, "
                                 "which has no VERTEX line")
    quaternion_norms = None if None in norms else np.array(norms)
    return PoseGraphData(str(path), d, edges, np.array(rotations), np.array(translations),
                         np.array(infos), np.array(lines), vertices, fixed, quaternion_norms)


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
