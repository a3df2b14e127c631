"""COLMAP in and out: a database's two-view geometries as a view graph, a reconstruction's
rotations as ground truth, and rotations written back in COLMAP's convention.

**Conventions.** COLMAP stores, per image, the world-to-camera pose ``cam_from_world``; write
its rotation C_i. Our rotations map camera i to the world (docs/conventions.md), so
R_i = C_iᵀ. A database row of ``two_view_geometries`` holds, for the pair (image_id1,
image_id2) decoded from ``pair_id = image_id1 * 2147483647 + image_id2``, the relative pose
``cam2_from_cam1``; its rotation (``qvec``, a unit quaternion in COLMAP's w-first order
(qw, qx, qy, qz)) is R_21 = C_2 C_1ᵀ, so that C_2 = R_21 C_1. Our measurement of the edge
(image_id1, image_id2) is R_12 ≈ R_1ᵀ R_2 = C_1 C_2ᵀ = R_21ᵀ: the stored rotation transposed.
Given untransposed, a noiseless graph becomes a consistent-looking problem whose certified
optimum is far from the truth (:class:`shonan_gtsam.robust.LowInlierWarning`).

**Which rows carry a pose.** COLMAP estimates ``cam2_from_cam1`` only for the configurations
of :data:`POSE_CONFIGS` (``EstimateTwoViewGeometryPose``: CALIBRATED, UNCALIBRATED, PLANAR,
PANORAMIC, PLANAR_OR_PANORAMIC; CALIBRATED_RIG from the rig's calibration), and only when the
matcher ran with ``TwoViewGeometry.compute_relative_pose`` (pycolmap's
``TwoViewGeometryOptions.compute_relative_pose``). Every other row is skipped and counted in
:attr:`ColmapViewGraph.skipped`, never turned into a measurement: a configuration without a pose
(UNDEFINED, DEGENERATE, WATERMARK, MULTIPLE, or a code this module does not know), and a row of
a pose configuration whose ``qvec`` is NULL, all zeros, or the default pose (qvec = (1, 0, 0,
0) with tvec zero or NULL: what COLMAP writes when no pose was estimated; an estimated pose is
practically never exactly that). A row whose ``qvec`` is malformed (not four doubles, not
finite, norm not 1 within ``QUATERNION_TOLERANCE``) raises :class:`ColmapDatabaseError`, as do
a ``pair_id`` naming an image absent from ``images``, and a database with no usable row.

The database is opened read-only with the standard library's ``sqlite3``; pycolmap is needed
only for :func:`reconstruction_rotations` (imported there).
"""

from __future__ import annotations

import sqlite3
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import so
from .datasets import SQLITE_MAGIC
from .io import QUATERNION_TOLERANCE, FormatError, write_text
from .problem import Problem
from .viewgraph import ViewGraphData

#: COLMAP's ``kMaxNumImages``: pair_id = image_id1 * PAIR_ID_BASE + image_id2.
PAIR_ID_BASE = 2147483647
#: COLMAP's TwoViewGeometry::ConfigurationType codes.
CONFIGS = {
    0: "UNDEFINED",
    1: "DEGENERATE",
    2: "CALIBRATED",
    3: "UNCALIBRATED",
    4: "PLANAR",
    5: "PANORAMIC",
    6: "PLANAR_OR_PANORAMIC",
    7: "WATERMARK",
    8: "MULTIPLE",
    9: "CALIBRATED_RIG",
}
#: The configurations for which COLMAP estimates ``cam2_from_cam1`` (module docstring).
POSE_CONFIGS = (2, 3, 4, 5, 6, 9)
#: The skip reason of a pose configuration's row without a pose.
NO_POSE = "no relative pose (qvec NULL, zero or the default pose)"
#: Header of :func:`write_rotations`' files.
ROTATIONS_HEADER = (
    "# IMAGE_ID QW QX QY QZ NAME: cam_from_world rotations (COLMAP's "
    "world-to-camera convention, Hamilton, w first)\n"
)


class ColmapDatabaseError(FormatError):
    """A file that is not a usable COLMAP database: ``path: [pair_id P (images i, j): ]reason``
    (a :class:`~shonan_gtsam.io.FormatError`, as every reader's error; ``line`` is None,
    ``pair_id`` the row's pair_id or None)."""

    def __init__(self, path, reason: str, pair_id: int | None = None):
        where = ""
        if pair_id is not None:
            i, j = divmod(int(pair_id), PAIR_ID_BASE)
            where = f"two_view_geometries pair_id {pair_id} (images {i}, {j}): "
        super().__init__(path, None, where + reason)
        self.reason, self.pair_id = reason, pair_id


@dataclass
class ColmapViewGraph(ViewGraphData):
    """The relative rotations of a COLMAP database (module docstring), as
    :class:`~shonan_gtsam.viewgraph.ViewGraphData` with camera ids = COLMAP image_ids.

    Attributes (besides ViewGraphData's; ``lines`` holds each edge's ``pair_id``,
    ``translations`` the ``tvec`` of ``cam2_from_cam1``, ``corrections`` |1 - ||qvec|||)
    ----------
    inlier_counts : (m,) the row's ``rows``, the number of inlier matches.
    names : (n,) the image name of each of ``cameras``.
    configs : (m,) the COLMAP configuration code of each edge (:data:`CONFIGS`).
    skipped : reason -> number of rows left out (:data:`NO_POSE`, ``"config NAME"``).
    images : number of rows of the ``images`` table.
    """

    # (defaults only because ViewGraphData's last field has one: the reader passes them all)
    inlier_counts: np.ndarray = field(default_factory=lambda: np.empty(0, np.int64))
    names: np.ndarray = field(default_factory=lambda: np.empty(0, object))
    configs: np.ndarray = field(default_factory=lambda: np.empty(0, np.int64))
    skipped: dict = field(default_factory=dict)
    images: int = 0

    @property
    def pair_ids(self) -> np.ndarray:
        """(m,) the ``pair_id`` of each edge."""
        return self.lines

    def problem(self, weights=None) -> Problem:
        """The :class:`Problem` (keys = image_ids): kappa = 1 (None), the inlier counts
        (``"inliers"``), or an (m,) array."""
        if isinstance(weights, str):
            if weights != "inliers":
                raise ValueError(f"weights must be None, 'inliers' or an array, got {weights!r}")
            weights = self.inlier_counts.astype(float)
        return super().problem(weights)

    def name_of(self, keys) -> list[str]:
        """The image names of image_ids ``keys`` (KeyError for an id not in ``cameras``)."""
        lookup = dict(zip(self.cameras.tolist(), self.names.tolist()))
        return [lookup[int(k)] for k in np.asarray(keys).tolist()]

    def summary(self) -> str:
        skipped = sum(self.skipped.values())
        why = ", ".join(f"{count} {reason}" for reason, count in self.skipped.items())
        outside = (
            f"; {self.outside_component} edges outside the largest connected component left out"
            if self.outside_component
            else ""
        )
        return (
            f"{self.path}: {len(self.cameras)} of {self.images} images, {len(self.edges)} "
            f"relative rotations; {skipped} rows skipped" + (f" ({why})" if why else "") + outside
        )


class SkippedPairsWarning(UserWarning):
    """Rows of ``two_view_geometries`` left out of the view graph (no relative pose)."""


def is_colmap_database(path) -> bool:
    """Whether ``path`` starts with the SQLite 3 magic (the content, not the suffix, says)."""
    with open(path, "rb") as handle:
        return handle.read(len(SQLITE_MAGIC)) == SQLITE_MAGIC


def _connect(path) -> sqlite3.Connection:
    """A read-only connection (never creates or modifies the file)."""
    if not Path(path).is_file():
        raise FileNotFoundError(f"{path}: no such file")
    if not is_colmap_database(path):
        raise ColmapDatabaseError(
            path, "not a SQLite database (no 'SQLite format 3' header), so not a COLMAP database"
        )
    return sqlite3.connect(f"{Path(path).resolve().as_uri()}?mode=ro", uri=True)


def _columns(connection, path, table: str, needed: tuple[str, ...]) -> None:
    """ColmapDatabaseError unless ``table`` exists with the ``needed`` columns."""
    try:
        have = {row[1] for row in connection.execute(f"PRAGMA table_info({table})")}
    except sqlite3.DatabaseError as error:
        raise ColmapDatabaseError(path, f"unreadable SQLite database ({error})") from None
    if not have:
        raise ColmapDatabaseError(path, f"no table {table!r}: not a COLMAP database")
    missing = [c for c in needed if c not in have]
    if missing:
        hint = (
            " (an old COLMAP's database, which stores no relative poses)"
            if "qvec" in missing
            else ""
        )
        raise ColmapDatabaseError(
            path, f"table {table!r} has no column {', '.join(map(repr, missing))}{hint}"
        )


def _blobs(values, width: int) -> tuple[np.ndarray, np.ndarray]:
    """((k, width) float64 array, (k,) bool ok) of blobs of ``width`` doubles; rows whose blob
    is NULL or of another length are NaN and not ok."""
    size = 8 * width
    ok = np.array([isinstance(v, bytes) and len(v) == size for v in values], dtype=bool)
    out = np.full((len(values), width), np.nan)
    if ok.any():
        joined = b"".join(v for v, good in zip(values, ok) if good)
        out[ok] = np.frombuffer(joined, dtype="<f8").reshape(-1, width)
    return out, ok


def read_colmap_database(path, *, component: str | None = "largest") -> ColmapViewGraph:
    """The relative rotations of a COLMAP database's ``two_view_geometries`` (module
    docstring): edge (image_id1, image_id2) with R_12 = R_21ᵀ, R_21 the rotation of the stored
    ``cam2_from_cam1``, so R_12 ≈ R_1ᵀ R_2 for camera-to-world R_i = C_iᵀ.

    Parameters
    ----------
    path : the ``database.db`` (recognized by its SQLite header, opened read-only).
    component : ``"largest"`` keeps the largest connected component of the edges (the others
        counted in ``outside_component``), None every edge.

    Returns
    -------
    ColmapViewGraph : keys = image_ids, ``lines`` the rows' pair_ids.

    Rows without a pose are skipped, counted in :attr:`ColmapViewGraph.skipped`, and named in a
    :class:`SkippedPairsWarning`. Raises :class:`ColmapDatabaseError` naming the file, the
    reason and, for a bad row, its pair_id.
    """
    if component not in ("largest", None):
        raise ValueError(f"component must be 'largest' or None, got {component!r}")
    connection = _connect(path)
    try:
        _columns(connection, path, "images", ("image_id", "name"))
        _columns(
            connection, path, "two_view_geometries", ("pair_id", "rows", "config", "qvec", "tvec")
        )
        try:
            image_rows = connection.execute("SELECT image_id, name FROM images").fetchall()
            rows = connection.execute(
                "SELECT pair_id, rows, config, qvec, tvec FROM two_view_geometries ORDER BY pair_id"
            ).fetchall()
        except sqlite3.DatabaseError as error:
            raise ColmapDatabaseError(path, f"unreadable SQLite database ({error})") from None
    finally:
        connection.close()
    if not rows:
        raise ColmapDatabaseError(
            path,
            "table 'two_view_geometries' has no rows (run a "
            "matcher, e.g. `colmap exhaustive_matcher`, first)",
        )
    image_ids = np.array([row[0] for row in image_rows], dtype=np.int64)
    image_names = np.array([row[1] for row in image_rows], dtype=object)
    pair_id_column, inliers_column, config_column, qvec, tvec = zip(*rows)
    pair_id = np.array(pair_id_column, dtype=np.int64)
    inliers = np.array(inliers_column, dtype=np.int64)
    config = np.array(config_column, dtype=np.int64)
    q, q_ok = _blobs(qvec, 4)
    t, t_ok = _blobs(tvec, 3)

    bad = np.flatnonzero(pair_id < 0)
    if len(bad):
        raise ColmapDatabaseError(path, "negative pair_id", int(pair_id[bad[0]]))
    edges = np.stack(np.divmod(pair_id, PAIR_ID_BASE), 1)
    bad = np.flatnonzero(edges[:, 0] == edges[:, 1])
    if len(bad):
        raise ColmapDatabaseError(path, "a pair of an image with itself", int(pair_id[bad[0]]))
    known = np.isin(edges, image_ids)
    bad = np.flatnonzero(~known.all(axis=1))
    if len(bad):
        k = bad[0]
        absent = edges[k][~known[k]][0]
        raise ColmapDatabaseError(
            path, f"image_id {absent} is not in table 'images'", int(pair_id[k])
        )

    skipped = {}
    pose_config = np.isin(config, POSE_CONFIGS)
    for code in np.unique(config[~pose_config]).tolist():
        skipped[f"config {CONFIGS.get(code, f'{code} (unknown)')}"] = int((config == code).sum())
    norms = np.linalg.norm(q, axis=1)
    default = (q == [1.0, 0.0, 0.0, 0.0]).all(axis=1) & (~t_ok | (t == 0).all(axis=1))
    null = np.array([v is None for v in qvec], dtype=bool)
    no_pose = pose_config & (null | (q_ok & ((norms == 0) | default)))
    if no_pose.any():
        skipped[NO_POSE] = int(no_pose.sum())
    keep = pose_config & ~no_pose
    bad = np.flatnonzero(keep & ~q_ok)
    if len(bad):
        value = qvec[bad[0]]
        got = f"{len(value)} bytes" if isinstance(value, bytes) else type(value).__name__
        raise ColmapDatabaseError(
            path, f"qvec is not a blob of 4 doubles (32 bytes), got {got}", int(pair_id[bad[0]])
        )
    bad = np.flatnonzero(
        keep & ~(np.isfinite(q).all(axis=1) & (np.abs(norms - 1) <= QUATERNION_TOLERANCE))
    )
    if len(bad):
        raise ColmapDatabaseError(
            path,
            f"qvec {q[bad[0]].tolist()} is not a unit quaternion "
            f"(norm {norms[bad[0]]:.6g}, tolerance "
            f"{QUATERNION_TOLERANCE})",
            int(pair_id[bad[0]]),
        )
    if not keep.any():
        raise ColmapDatabaseError(
            path,
            f"none of the {len(rows)} two-view geometries has a "
            f"relative pose ({_reasons(skipped)}); re-run the matcher "
            "with TwoViewGeometry.compute_relative_pose enabled",
        )
    # R_21 from (qw, qx, qy, qz); our measurement is its transpose
    R21 = so.quaternions_to_rotations(q[keep], scalar_first=True)
    cameras = np.unique(edges[keep])
    order = np.argsort(image_ids)
    data = ColmapViewGraph(
        str(path),
        edges[keep],
        np.swapaxes(R21, 1, 2),
        pair_id[keep],
        np.abs(norms[keep] - 1),
        np.where(t_ok[keep, None], t[keep], np.nan),
        cameras,
        0,
        inliers[keep],
        image_names[order][np.searchsorted(image_ids[order], cameras)],
        config[keep],
        skipped,
        len(image_ids),
    )
    if component == "largest":
        data = _largest_component(data)
    if skipped or data.outside_component:
        warnings.warn(SkippedPairsWarning(data.summary()), stacklevel=2)
    return data


def _reasons(skipped: dict) -> str:
    return ", ".join(f"{count} {reason}" for reason, count in skipped.items())


def _largest_component(data: ColmapViewGraph) -> ColmapViewGraph:
    """``data`` restricted to its largest connected component (ties: the smallest image_id)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    cameras = data.cameras
    i, j = np.searchsorted(cameras, data.edges).T
    graph = coo_matrix((np.ones(len(i)), (i, j)), shape=(len(cameras), len(cameras)))
    count, labels = connected_components(graph, directed=False)
    if count == 1:
        return data
    largest = np.argmax(np.bincount(labels))
    keep = labels[i] == largest
    in_largest = labels == largest
    assert data.translations is not None  # the reader's: NaN rows where tvec is missing
    return ColmapViewGraph(
        data.path,
        data.edges[keep],
        data.rotations[keep],
        data.lines[keep],
        data.corrections[keep],
        data.translations[keep],
        cameras[in_largest],
        int((~keep).sum()),
        data.inlier_counts[keep],
        data.names[in_largest],
        data.configs[keep],
        data.skipped,
        data.images,
    )


def reconstruction_rotations(reconstruction, keys=None) -> tuple[np.ndarray, np.ndarray]:
    """(image_ids, rotations R_i = C_iᵀ) of the registered images of a COLMAP reconstruction,
    in our camera-to-world convention (C_i the rotation of ``cam_from_world``), sorted by
    image_id; with ``keys``, the rotations of those image_ids in that order (ValueError naming
    the ids without a registered image), e.g. ``keys=result.keys`` as the ``truth`` of
    :func:`shonan_gtsam.accuracy.accuracy`.

    ``reconstruction`` is a ``pycolmap.Reconstruction`` or the path of a reconstruction
    directory (``cameras``/``images``/... ``.bin`` or ``.txt``), read by pycolmap.
    """
    try:
        import pycolmap
    except ImportError:
        raise ImportError(
            "reconstruction_rotations needs pycolmap (pip install pycolmap) to "
            "read a COLMAP reconstruction"
        ) from None
    if not isinstance(reconstruction, pycolmap.Reconstruction):
        reconstruction = pycolmap.Reconstruction(str(reconstruction))
    images = [
        (image_id, image) for image_id, image in reconstruction.images.items() if image.has_pose
    ]
    ids = np.array([image_id for image_id, _ in images], dtype=np.int64)
    C = np.array([image.cam_from_world().rotation.matrix() for _, image in images]).reshape(
        -1, 3, 3
    )
    order = np.argsort(ids)
    ids, R = ids[order], np.swapaxes(C[order], 1, 2)
    if keys is None:
        return ids, R
    keys = np.asarray(keys, dtype=np.int64)
    where = np.searchsorted(ids, keys).clip(max=max(len(ids) - 1, 0))
    found = (ids[where] == keys) if len(ids) else np.zeros(len(keys), dtype=bool)
    if not found.all():
        raise ValueError(
            f"no registered image in the reconstruction for image_ids {keys[~found][:10].tolist()}"
        )
    return keys, R[where]


def rotation_quaternions_wxyz(R: np.ndarray) -> np.ndarray:
    """(k, 4) unit quaternions (qw, qx, qy, qz), qw >= 0, of rotations R (k, 3, 3)
    (:func:`shonan_gtsam.so.rotations_to_quaternions` in COLMAP's order)."""
    return so.rotations_to_quaternions(np.reshape(R, (-1, 3, 3)), scalar_first=True)


def write_rotations(path, keys, rotations, names=None) -> None:
    """Write camera-to-world rotations R_i (ours) as COLMAP's world-to-camera quaternions of
    C_i = R_iᵀ: after the :data:`ROTATIONS_HEADER` comment, one line
    ``IMAGE_ID QW QX QY QZ NAME`` per image (the first fields of a COLMAP ``images.txt`` pose
    line, without the translation; NAME is omitted without ``names``). Keys whose rotation
    holds NaN (not estimated) are left out. The rotations are in the solver's gauge (one
    global rotation away from any other solution). Written atomically."""
    keys = np.asarray(keys, dtype=np.int64)
    rotations = np.asarray(rotations, dtype=float)
    if rotations.shape != (len(keys), 3, 3):
        raise ValueError(f"rotations must be ({len(keys)}, 3, 3), got {rotations.shape}")
    if names is not None and len(names) != len(keys):
        raise ValueError(f"{len(names)} names for {len(keys)} keys")
    ok = np.isfinite(rotations).all(axis=(1, 2))
    q = rotation_quaternions_wxyz(np.swapaxes(rotations[ok], 1, 2))
    tail = (
        [""] * int(ok.sum())
        if names is None
        else [f" {name}" for name, good in zip(names, ok) if good]
    )
    lines = [
        f"{key} {w!r} {x!r} {y!r} {z!r}{end}\n"
        for key, (w, x, y, z), end in zip(keys[ok].tolist(), q.tolist(), tail)
    ]
    write_text(path, ROTATIONS_HEADER + "".join(lines))
