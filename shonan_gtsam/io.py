"""Readers for pose-graph files (g2o and the TORO-style 3D format of gtsam's data).

Every malformed line raises :class:`G2oFormatError` (a :class:`FormatError`, every reader's
``ValueError``) naming the file, the line number and the reason; nothing is silently
dropped. Supported lines:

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
C++ core reads the text in one pass (``_core.parse_g2o``): tokens, rotations and information
with their checks, stopping at the first malformed line.

The measured rotation of an edge is R_ij ~ R_i^T R_j (GTSAM's ``BetweenFactor``).
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import _core, so

#: Quaternions whose norm differs from 1 by more than this are rejected; closer ones are
#: normalized (files print them to ~6 digits). Set in the C++ reader (cpp/g2o_reader.hpp).
QUATERNION_TOLERANCE = _core.G2O_QUATERNION_TOLERANCE


class FormatError(ValueError):
    """A malformed input file: ``path:line: reason``, or ``path: reason`` where no line
    applies (``line`` None). The base of every reader's error (:class:`G2oFormatError`,
    :class:`~shonan_gtsam.viewgraph.ViewGraphFormatError`,
    :class:`~shonan_gtsam.colmap.ColmapDatabaseError`): ``except FormatError`` catches a bad
    file of any format, and a bad file is a ``ValueError``."""

    def __init__(self, path, line: int | None, reason: str):
        self.path, self.line, self.reason = str(path), line, reason
        super().__init__(f"{path}: {reason}" if line is None else f"{path}:{line}: {reason}")


class G2oFormatError(FormatError):
    """A malformed pose-graph file (g2o or TORO): ``path:line: reason``."""


class VertexPoses(Mapping):
    """id -> (R_i, t_i) of the VERTEX lines, a read-only mapping over arrays.

    Attributes
    ----------
    ids : (nv,) int64 vertex ids, in file order.
    rotations : (nv, d, d) and translations : (nv, d) of the vertices.
    """

    def __init__(self, ids: np.ndarray, rotations: np.ndarray, translations: np.ndarray):
        self.ids = np.asarray(ids, dtype=np.int64)
        self.rotations, self.translations = rotations, translations
        self._rows: dict[int, int] | None = None  # id -> row, made on first lookup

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
        """(m,) tau = d / tr(Omega_t^{-1}) of the translation block Omega_t (isotropic
        reduction)."""
        r = 1 if self.d == 2 else 3
        block = self.information[:, r:, r:]
        return self.d / np.trace(np.linalg.inv(block), axis1=1, axis2=2)

    @property
    def rotation_information(self) -> np.ndarray:
        """(m, r, r) rotation block Omega_RR of the information (r = d(d-1)/2): the rotation's
        precision conditional on the translation residual, not the inverse of the rotation
        block of the covariance (which is the marginal one, Omega_RR - Omega_Rt Omega_tt^-1
        Omega_tR; the two differ when Omega couples rotation and translation,
        docs/conventions.md)."""
        r = 1 if self.d == 2 else 3
        return self.information[:, :r, :r]

    @property
    def missing_information(self) -> np.ndarray:
        """(m,) bool: edges read without an information block (identity information)."""
        if self.information_given is None:
            return np.zeros(len(self.edges), bool)
        return ~np.asarray(self.information_given, bool)


def rotation_precision(blocks: np.ndarray) -> np.ndarray:
    """kappa = r / tr(Omega^{-1}) of symmetric blocks Omega (m, r, r), r = 1 or 3: the
    precision of the mean rotation variance (1/sigma^2 for an isotropic model), NaN where a
    block is not numerically positive definite; the reader's own test of the rotation
    information (closed form from the LDL^T pivots, cpp/g2o_reader.hpp). Applied to
    :attr:`PoseGraphData.rotation_information` (as ``Problem.from_g2o`` and SE-Sync do) it is
    the conditional precision; GTSAM's reading of the same file gives the marginal one, which
    is smaller when rotation and translation are correlated (docs/conventions.md)."""
    return _core.rotation_precision(np.ascontiguousarray(blocks, dtype=float))


def read_pose_graph(path) -> PoseGraphData:
    """Parse a g2o / TORO pose-graph file (see the module docstring for the lines read).

    Raises :class:`G2oFormatError` naming the first malformed line, ``OSError`` when the file
    cannot be read.
    """
    path = Path(path)
    records = _core.parse_g2o(path.read_bytes())
    if records["error"]:
        raise G2oFormatError(path, records["error_line"], records["error"])
    edges, lines = records["edge_ids"], records["edge_line"]
    if len(edges) == 0:
        raise G2oFormatError(path, 0, "no edges in file")
    vertex_ids, fixed = records["vertex_id"], records["fix_id"]
    if len(vertex_ids):
        unknown = np.flatnonzero(~np.isin(fixed, vertex_ids))
        if len(unknown):
            raise G2oFormatError(
                path,
                int(records["fix_line"][unknown[0]]),
                f"FIX names vertex {fixed[unknown[0]]}, which has no VERTEX line",
            )
        missing = ~np.isin(edges, vertex_ids)
        if missing.any():
            row, col = np.argwhere(missing)[0]
            raise G2oFormatError(
                path, int(lines[row]), f"edge to vertex {edges[row, col]}, which has no VERTEX line"
            )
    norms, given = records["edge_quaternion_norm"], records["edge_has_information"].astype(bool)
    return PoseGraphData(
        str(path),
        records["d"],
        edges,
        records["edge_rotation"],
        records["edge_translation"],
        records["edge_information"],
        lines,
        VertexPoses(vertex_ids, records["vertex_rotation"], records["vertex_translation"]),
        fixed.tolist(),
        None if np.isnan(norms).any() else norms,
        None if given.all() else given,
    )


# ---------------------------------------------------------------------------- writers
@contextmanager
def atomic_output(path, suffix: str | None = None):
    """A temporary path to write ``path``'s content to, moved onto ``path`` (``os.replace``
    from the same directory) when the block succeeds and removed when it fails, so ``path``
    never holds a partial file. The temporary name ends with ``suffix`` (default: ``path``'s
    own, from which writers such as matplotlib take the format). A symbolic link is followed;
    a ``path`` that exists and is not a regular file (a device, a pipe) receives the bytes
    in place."""
    target = Path(os.path.realpath(path))
    in_place = target.exists() and not target.is_file()
    handle, temp = tempfile.mkstemp(
        prefix=f".{target.name}.",
        suffix=target.suffix if suffix is None else suffix,
        dir=None if in_place else target.parent,
    )
    os.close(handle)
    try:
        yield Path(temp)
        if in_place:
            with target.open("wb") as out:  # a write error (ENOSPC) raises here
                out.write(Path(temp).read_bytes())
        else:
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(temp, 0o666 & ~umask)  # a new file's mode, not mkstemp's 0600
            os.replace(temp, target)
    finally:
        if os.path.lexists(temp):
            os.unlink(temp)


def write_text(path, text: str) -> None:
    """``text`` as the content of ``path``, atomically (:func:`atomic_output`)."""
    with atomic_output(path) as temp:
        temp.write_text(text)


def rotation_to_quaternion(R: np.ndarray) -> np.ndarray:
    """(qx, qy, qz, qw) of a rotation matrix, qw >= 0, g2o's order
    (:func:`shonan_gtsam.so.rotations_to_quaternions`)."""
    return so.rotations_to_quaternions(R)


def write_poses_g2o(path, keys, rotations: np.ndarray, translations=None) -> None:
    """Poses as g2o vertices: ``VERTEX_SE3:QUAT`` in 3D, ``VERTEX_SE2`` in 2D. Without
    ``translations`` they are zero (the rotation-only convention of the RAveSS ``*_SO3.g2o``
    files). Keys with NaN rotations (isolated, unsolved) are skipped. Written atomically."""
    d = rotations.shape[-1]
    if d not in (2, 3):
        raise ValueError(f"g2o has no vertex type for d = {d}")
    translations = np.zeros((len(keys), d)) if translations is None else translations
    lines = []
    for key, R, t in zip(keys, rotations, translations):
        if not np.all(np.isfinite(R)):
            continue
        position = " ".join(f"{x:.17g}" for x in t)
        if d == 3:
            q = " ".join(f"{x:.17g}" for x in rotation_to_quaternion(R))
            lines.append(f"VERTEX_SE3:QUAT {int(key)} {position} {q}\n")
        else:
            lines.append(f"VERTEX_SE2 {int(key)} {position} {math.atan2(R[1, 0], R[0, 0]):.17g}\n")
    write_text(path, "".join(lines))


def write_measurements_g2o(
    path, edges: np.ndarray, rotations: np.ndarray, weights: np.ndarray
) -> None:
    """Rotation measurements as g2o edges with zero translations, read back by
    :func:`read_pose_graph` (and GTSAM) as the same graph: ``EDGE_SE3:QUAT`` (quaternion with
    qw >= 0, information diag(I_3, kappa I_3) in g2o's [translation, rotation] order) in 3D,
    ``EDGE_SE2`` (information diag(1, 1, kappa)) in 2D; kappa = r / tr(Omega_rot^{-1}) as
    :meth:`Problem.from_g2o` reads it. Numbers to 17 significant digits; written atomically."""
    d = rotations.shape[-1]
    if d == 3:
        quaternions = so.rotations_to_quaternions(rotations)
        columns = np.column_stack([edges, quaternions, weights, weights, weights])
        fmt = (
            "EDGE_SE3:QUAT %d %d 0 0 0 %.17g %.17g %.17g %.17g "
            "1 0 0 0 0 0 1 0 0 0 0 1 0 0 0 %.17g 0 0 %.17g 0 %.17g"
        )
    elif d == 2:
        columns = np.column_stack(
            [edges, np.arctan2(rotations[:, 1, 0], rotations[:, 0, 0]), weights]
        )
        fmt = "EDGE_SE2 %d %d 0 0 %.17g 1 0 0 1 0 %.17g"
    else:
        raise ValueError(f"g2o has no edge type for d = {d}")
    with atomic_output(path) as temp:
        np.savetxt(temp, columns, fmt=fmt)


#: The ``method`` of a :class:`~shonan_gtsam.poses.PoseResult` in reports and summary lines.
POSE_METHOD = "poses"


def result_report(result) -> dict:
    """A dict of a Result (summary, bound, levels, timings and components) or of a
    :class:`~shonan_gtsam.poses.PoseResult` (``method`` :data:`POSE_METHOD`; status, cost F,
    bound, levels, timings, the world key and the projection of the measurements) of Python
    floats, ints, strings, lists and dicts; its floats may be non-finite (an estimated
    lambda_min of -inf, a NaN bound, a lambda_min not computed), which :func:`write_report`
    writes as null."""
    from .poses import PoseResult

    def level(record):
        return {
            k: float(v) if isinstance(v, (float, np.floating)) else v
            for k, v in vars(record).items()
        }

    poses = isinstance(result, PoseResult)
    report = {
        "method": POSE_METHOD if poses else result.method,
        "status": result.status.name,
        "status_text": result.status.value,
        "certified": bool(result.certified),
        "cost": float(result.cost),
        "lower_bound": float(result.lower_bound),
        "suboptimality": float(result.suboptimality),
        "relative_suboptimality": float(result.relative_suboptimality),
        "tolerance": float(result.tolerance),
    }
    if not poses:
        report.update(lambda_min=float(result.lambda_min), lambda_lower=float(result.lambda_lower))
    report.update(
        {
            "p": int(result.p),
            "n": int(len(result.keys)),
            "d": int(result.rotations.shape[-1]),
            "levels": [level(r) for r in result.levels],
            "timings": {k: float(v) for k, v in result.timings.items()},
        }
    )
    if poses:
        report.update(
            world_key=None if result.world_key is None else int(result.world_key),
            projection=float(result.projection),
        )
        return report
    report.update(
        {
            "estimated_lower_bound": float(result.estimated_lower_bound),
            "factorization": dict(result.factorization),
            "isolated_keys": [int(k) for k in result.isolated_keys],
        }
    )
    if result.components:
        report["components"] = [
            dict(result_report(c), keys=[int(k) for k in c.keys]) for c in result.components
        ]
    return report


def _finite_or_none(value):
    """``value`` with every non-finite float replaced by None (JSON's null), recursively."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite_or_none(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite_or_none(v) for v in value]
    return value


def write_report(path, result) -> None:
    """``.json``: :func:`result_report` (of a Result or a PoseResult) as RFC 8259 JSON,
    non-finite numbers (NaN, +-inf) written as null; ``.csv`` (a Result's): one row per key
    (key, then the row-major rotation matrix), NaN for isolated keys. Written atomically
    (:func:`atomic_output`)."""
    path = Path(path)
    if path.suffix == ".json":
        report = _finite_or_none(result_report(result))
        write_text(path, json.dumps(report, indent=2, allow_nan=False) + "\n")
    elif path.suffix == ".csv":
        d = result.d
        header = ["key"] + [f"r{a + 1}{b + 1}" for a in range(d) for b in range(d)]
        rows = [",".join(header)]
        for key, R in zip(result.keys, result.rotations):
            # + 0.0 turns -0.0 into 0.0: the CSV never holds "-0"
            rows.append(",".join([str(int(key))] + [f"{x + 0.0:.17g}" for x in R.ravel()]))
        write_text(path, "\n".join(rows) + "\n")
    else:
        raise ValueError(f"{path}: report format must be .json or .csv")
