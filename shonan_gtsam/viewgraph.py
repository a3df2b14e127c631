"""Readers for SfM view graphs: 1DSfM ``EGs.txt`` (+ ``cc.txt``) and plain relative rotations.

Every malformed line raises :class:`ViewGraphFormatError` (a
:class:`shonan_gtsam.io.FormatError`, so a ``ValueError``) ``path:line: reason``; nothing is
silently dropped. Parsing is vectorized: the lines are split once, the numbers converted in
one array, the checks run on arrays.

1DSfM (Wilson & Snavely, ECCV 2014) ``EGs.txt``: one line ``i j R(9, row-major) t(3)`` per
epipolar geometry. Theia's reader (``read_1dsfm.cc``) reads R as the rotation from camera 2 to
camera 1 (Bundler's camera frame), i.e. ``R = R_i^T R_j`` for camera-to-world rotations R_i: our
convention (docs/conventions.md, Shonan eq. 1) as printed, so R is used without transposition.
The file prints R to 6 decimals (||R^T R - I|| up to ~3e-6): each R is projected to SO(3) and
the Frobenius norm of each correction is kept (:attr:`ViewGraphData.corrections`). ``cc.txt``
lists the camera ids of the largest connected component; with it, the edges with an endpoint
outside are left out and counted (:attr:`ViewGraphData.outside_component`).

Plain relative-rotation files: one measurement per line, ``i j qx qy qz qw`` (unit quaternion,
Hamilton, g2o's order) or ``i j r11 r12 r13 r21 r22 r23 r31 r32 r33`` (row-major 3x3), both
meaning R_ij ~ R_i^T R_j; blank lines and ``#`` comments are skipped.

All three formats are read as bytes: lines end at ``\n``, fields are separated by ASCII
whitespace, and a comment may hold any bytes. Camera ids are ASCII decimal integers in
[0, 2^63), converted exactly (never through a float); numbers are ASCII decimal or scientific
(no hexadecimal, digit separators or non-ASCII digits, which Python's ``float`` would take),
finite.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import so
from .io import QUATERNION_TOLERANCE, FormatError
from .problem import Problem

#: A printed 3x3 whose projection to SO(3) moves it by more than this (Frobenius) is rejected.
#: Looser than ``so.ROTATION_TOLERANCE`` (1e-6, rotations given as arrays, kept as given):
#: a file prints R to a few decimals (1DSfM: 6, ||R^T R - I|| up to ~3e-6) and the reader
#: projects it, so the tolerance only has to tell a rounded rotation from a non-rotation.
PRINTED_ROTATION_TOLERANCE = 1e-3
#: The old name of :data:`PRINTED_ROTATION_TOLERANCE`.
ROTATION_TOLERANCE = PRINTED_ROTATION_TOLERANCE


class ViewGraphFormatError(FormatError):
    """A malformed view-graph file (1DSfM ``EGs.txt``, ``cc.txt``, relative rotations):
    ``path:line: reason``."""


#: A byte no number may hold: with these excluded, what ``float`` accepts is ASCII decimal or
#: scientific notation, or a spelling of NaN / infinity (rejected as not finite).
_NOT_NUMBER = re.compile(rb"[^0-9eE+\-.nNaAiIfFtTyY ]")

_INT64_MAX = 2**63 - 1


@dataclass
class ViewGraphData:
    """Relative rotations of a view-graph file, in file order.

    Attributes
    ----------
    path : the file read.
    edges : (m, 2) int array of the file's camera ids (i, j).
    rotations : (m, 3, 3) measured R_ij ~ R_i^T R_j, projected to SO(3).
    lines : (m,) 1-based line number of each edge.
    corrections : (m,) ||R_projected - R_printed||_F of each measurement.
    translations : (m, 3) relative translations (1DSfM) or None.
    cameras : (n,) the camera ids (cc.txt's when given, else those in the edges, sorted).
    outside_component : number of lines left out for an endpoint outside ``cameras``.
    """

    path: str
    edges: np.ndarray
    rotations: np.ndarray
    lines: np.ndarray
    corrections: np.ndarray
    translations: np.ndarray | None
    cameras: np.ndarray
    outside_component: int = 0

    @property
    def max_correction(self) -> float:
        """The largest projection correction (0 for an empty graph)."""
        return float(self.corrections.max(initial=0.0))

    def problem(self, weights=None) -> Problem:
        """The :class:`Problem` of these measurements (keys = camera ids, kappa = 1 default)."""
        return Problem.from_arrays(self.edges, self.rotations, weights, keys=self.cameras)


def _table(path) -> tuple[np.ndarray, np.ndarray, list[list[bytes]]]:
    """(1-based line numbers, token counts, tokens) of the file's non-blank, non-comment lines."""
    rows = [line.split(b"#", 1)[0].split() for line in Path(path).read_bytes().split(b"\n")]
    numbers = np.array([k + 1 for k, row in enumerate(rows) if row], dtype=np.int64)
    rows = [row for row in rows if row]
    counts = np.array([len(row) for row in rows], dtype=np.int64)
    return numbers, counts, rows


def _text(token: bytes) -> str:
    """A token quoted for a message: its text when it is UTF-8, else its bytes escaped."""
    try:
        return repr(token.decode())
    except UnicodeDecodeError:
        return repr(token)[1:]


def _is_number(token: bytes) -> bool:
    """Whether ``float`` takes the token and it holds no byte of :data:`_NOT_NUMBER`."""
    try:
        float(token)
    except ValueError:
        return False
    return _NOT_NUMBER.search(token) is None


def _numbers(path, numbers: np.ndarray, rows: list[list[bytes]], width: int) -> np.ndarray:
    """The (len(rows), width) float array of the rows' fields; a bad number names its line."""
    flat = [token for row in rows for token in row]
    try:
        if _NOT_NUMBER.search(b" ".join(flat)):
            raise ValueError("a byte outside numbers")
        values = np.array(flat, dtype=float)
    except ValueError:
        line, token = next(
            (line, token)
            for line, row in zip(numbers, rows)
            for token in row
            if not _is_number(token)
        )
        raise ViewGraphFormatError(path, int(line), f"{_text(token)} is not a number") from None
    values = values.reshape(len(rows), width)
    bad = np.flatnonzero(~np.isfinite(values).all(axis=1))
    if len(bad):
        raise ViewGraphFormatError(path, int(numbers[bad[0]]), "NaN or infinite value")
    return values


def _camera_ids(path, lines, tokens: list[bytes]) -> np.ndarray:
    """int64 ids of tokens that must be ASCII decimal integers in [0, 2^63), converted
    exactly; a bad one names its line."""
    ids = []
    for line, token in zip(lines, tokens):
        value = int(token) if token.isdigit() else -1  # bytes.isdigit: ASCII digits only
        if not 0 <= value <= _INT64_MAX:
            raise ViewGraphFormatError(
                path,
                int(line),
                f"{_text(token)} is not a camera id: "
                "camera ids must be integers >= 0 and below 2^63, in "
                "ASCII decimal",
            )
        ids.append(value)
    return np.array(ids, dtype=np.int64)


def _ids(path, numbers: np.ndarray, rows: list[list[bytes]]) -> np.ndarray:
    """The (m, 2) camera ids of the rows' first two fields (:func:`_camera_ids`), i != j."""
    tokens = [token for row in rows for token in row[:2]]
    ids = _camera_ids(path, np.repeat(numbers, 2), tokens).reshape(-1, 2)
    loops = np.flatnonzero(ids[:, 0] == ids[:, 1])
    if len(loops):
        raise ViewGraphFormatError(
            path, int(numbers[loops[0]]), f"self-loop on camera {ids[loops[0], 0]}"
        )
    return ids


def _projected(path, numbers: np.ndarray, M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rotations, corrections) of printed 3x3 matrices; det <= 0 or a large correction names
    its line."""
    R = so.project_to_rotations(M)
    corrections = np.linalg.norm(R - M, axis=(1, 2))
    bad = np.flatnonzero((np.linalg.det(M) <= 0) | (corrections > PRINTED_ROTATION_TOLERANCE))
    if len(bad):
        k = bad[0]
        raise ViewGraphFormatError(
            path,
            int(numbers[k]),
            f"not a rotation (det {np.linalg.det(M[k]):.6g}, distance "
            f"{corrections[k]:.3g} to SO(3) > {PRINTED_ROTATION_TOLERANCE})",
        )
    return R, corrections


def _quaternions(path, numbers: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rotations, |1 - norm|) of (m, 4) quaternions (x, y, z, w), normalized."""
    norms = np.linalg.norm(q, axis=1)
    bad = np.flatnonzero(np.abs(norms - 1) > QUATERNION_TOLERANCE)
    if len(bad):
        raise ViewGraphFormatError(
            path,
            int(numbers[bad[0]]),
            f"quaternion norm {norms[bad[0]]:.6g} is not 1 (tolerance {QUATERNION_TOLERANCE})",
        )
    return so.quaternions_to_rotations(q), np.abs(norms - 1)


def read_component(path) -> np.ndarray:
    """The camera ids of a 1DSfM ``cc.txt`` (integers >= 0, one or more per line, distinct)."""
    numbers, counts, rows = _table(path)
    if not rows:
        raise ViewGraphFormatError(path, 1, "no camera ids")
    lines = np.repeat(numbers, counts)
    values = _camera_ids(path, lines, [token for row in rows for token in row])
    unique, repeats = np.unique(values, return_counts=True)
    if (repeats > 1).any():
        k = np.flatnonzero(values == unique[repeats > 1][0])[1]
        raise ViewGraphFormatError(path, int(lines[k]), f"camera {values[k]} listed twice")
    return unique


def _restrict(data: ViewGraphData, cameras: np.ndarray) -> ViewGraphData:
    """``data`` without the edges that leave ``cameras`` (counted in outside_component)."""
    keep = np.isin(data.edges, cameras).all(axis=1)
    return ViewGraphData(
        data.path,
        data.edges[keep],
        data.rotations[keep],
        data.lines[keep],
        data.corrections[keep],
        None if data.translations is None else data.translations[keep],
        cameras,
        int((~keep).sum()),
    )


def read_1dsfm(path, component="auto") -> ViewGraphData:
    """A 1DSfM ``EGs.txt`` (module docstring), restricted to a component.

    Parameters
    ----------
    path : the ``EGs.txt`` file.
    component : ``"auto"`` (``cc.txt`` beside ``path`` when it exists), a path to a
        ``cc.txt``, an array of camera ids, or None (every camera of the file).

    Returns
    -------
    ViewGraphData : with the file's translations; raises :class:`ViewGraphFormatError`
        naming the first malformed line.
    """
    numbers, counts, rows = _table(path)
    if not rows:
        raise ViewGraphFormatError(path, 1, "no measurements")
    bad = np.flatnonzero(counts != 14)
    if len(bad):
        raise ViewGraphFormatError(
            path, int(numbers[bad[0]]), f"expected 14 fields (i j R(9) t(3)), got {counts[bad[0]]}"
        )
    edges = _ids(path, numbers, rows)
    values = _numbers(path, numbers, [row[2:] for row in rows], 12)
    R, corrections = _projected(path, numbers, values[:, :9].reshape(-1, 3, 3))
    data = ViewGraphData(str(path), edges, R, numbers, corrections, values[:, 9:], np.unique(edges))
    if isinstance(component, str) and component == "auto":
        beside = Path(path).with_name("cc.txt")
        component = beside if beside.is_file() else None
    if component is None:
        return data
    if isinstance(component, (str, Path)):
        component = read_component(component)
    return _restrict(data, np.unique(np.asarray(component, dtype=np.int64)))


def read_relative_rotations(path) -> ViewGraphData:
    """A plain relative-rotation file (module docstring): per line ``i j`` and a quaternion
    (x, y, z, w) or a row-major 3x3; the two may be mixed.

    Parameters
    ----------
    path : the file.

    Returns
    -------
    ViewGraphData : without translations; ``corrections`` holds, per line, |1 - norm| of a
        quaternion or the projection correction of a 3x3. Raises
        :class:`ViewGraphFormatError` naming the first malformed line.
    """
    numbers, counts, rows = _table(path)
    if not rows:
        raise ViewGraphFormatError(path, 1, "no measurements")
    bad = np.flatnonzero((counts != 6) & (counts != 11))
    if len(bad):
        raise ViewGraphFormatError(
            path,
            int(numbers[bad[0]]),
            f"expected 6 fields (i j qx qy qz qw) or 11 (i j R(9)), got {counts[bad[0]]}",
        )
    R = np.empty((len(rows), 3, 3))
    corrections = np.empty(len(rows))
    edges = np.empty((len(rows), 2), dtype=np.int64)
    for width in (6, 11):
        rows_k = np.flatnonzero(counts == width)
        if not len(rows_k):
            continue
        edges[rows_k] = _ids(path, numbers[rows_k], [rows[k] for k in rows_k])
        values = _numbers(path, numbers[rows_k], [rows[k][2:] for k in rows_k], width - 2)
        convert = _quaternions if width == 6 else _projected
        blocks = values if width == 6 else values.reshape(-1, 3, 3)
        R[rows_k], corrections[rows_k] = convert(path, numbers[rows_k], blocks)
    return ViewGraphData(str(path), edges, R, numbers, corrections, None, np.unique(edges))
