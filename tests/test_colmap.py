"""COLMAP databases in, rotations out (shonan_gtsam.colmap), checked against pycolmap itself."""

import math
import sqlite3
import subprocess
import sys
import warnings

import numpy as np
import pytest

import shonan_gtsam as sg
from shonan_gtsam import colmap, robust
from shonan_gtsam.accuracy import accuracy
from shonan_gtsam.datasets import read_view_graph, view_graph_format
from shonan_gtsam.io import FormatError
from shonan_gtsam.methods import as_problem
from shonan_gtsam.synthetic import sfm_graph

pycolmap = pytest.importorskip("pycolmap")
CFG = pycolmap.TwoViewGeometryConfiguration


def synthetic_database(path, frames=10):
    """pycolmap's own synthetic scene: its database (with cam2_from_cam1) and reconstruction."""
    db = pycolmap.Database.open(str(path))
    options = pycolmap.SyntheticDatasetOptions(
        num_rigs=1,
        num_cameras_per_rig=1,
        num_frames_per_rig=frames,
        num_points3D=60,
        two_view_geometry_has_relative_pose=True,
    )
    reconstruction = pycolmap.synthesize_dataset(options, db)
    db.close()
    return reconstruction


def database_of(path, problem, *, transpose=True, extra=()):
    """A database whose image k + 1 is camera k of ``problem``; edge (i, j) stored as
    cam2_from_cam1 = R_ij^T (``transpose=False``: R_ij, the wrong convention), written by
    pycolmap (half of the pairs in reverse order, which pycolmap stores inverted). ``extra``:
    (i, j, TwoViewGeometry) rows added as they are."""
    db = pycolmap.Database.open(str(path))
    camera = db.write_camera(
        pycolmap.Camera.create_from_model_name(1, "SIMPLE_PINHOLE", 500.0, 640, 480)
    )
    for k in range(problem.n):
        db.write_image(
            pycolmap.Image(name=f"im{k}.jpg", camera_id=camera, image_id=k + 1), use_image_id=True
        )
    for e, ((i, j), R) in enumerate(zip(problem.edges.tolist(), problem.rotations)):
        geometry = pycolmap.TwoViewGeometry()
        geometry.config = CFG.CALIBRATED
        pose = pycolmap.Rigid3d(pycolmap.Rotation3d(R.T if transpose else R), np.ones(3))
        geometry.inlier_matches = np.zeros((10 + e % 7, 2), dtype=np.uint32)
        if e % 2:
            geometry.cam2_from_cam1 = pose.inverse()
            db.write_two_view_geometry(j + 1, i + 1, geometry)
        else:
            geometry.cam2_from_cam1 = pose
            db.write_two_view_geometry(i + 1, j + 1, geometry)
    for i, j, geometry in extra:
        db.write_two_view_geometry(i, j, geometry)
    db.close()
    return path


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    path = tmp_path_factory.mktemp("colmap") / "database.db"
    return path, synthetic_database(path)


def test_relative_rotations_are_pycolmaps_cam2_from_cam1_transposed(scene):
    path, reconstruction = scene
    data = colmap.read_colmap_database(path)
    db = pycolmap.Database.open(str(path))
    pair_ids, geometries = db.read_two_view_geometries()
    db.close()
    stored = {p: g for p, g in zip(pair_ids, geometries)}
    assert len(data.edges) == len(stored) == 45 and not data.skipped
    ids, R = colmap.reconstruction_rotations(reconstruction)
    lookup = dict(zip(ids.tolist(), R))
    for (i, j), R_ij, pair, count in zip(
        data.edges.tolist(), data.rotations, data.pair_ids, data.inlier_counts
    ):
        geometry = stored[int(pair)]
        np.testing.assert_allclose(R_ij, geometry.cam2_from_cam1.rotation.matrix().T, atol=1e-12)
        np.testing.assert_allclose(R_ij, lookup[i].T @ lookup[j], atol=1e-9)  # R_i^T R_j
        assert count == len(geometry.inlier_matches)
        assert pair == i * colmap.PAIR_ID_BASE + j and i < j
    names = {image_id: image.name for image_id, image in reconstruction.images.items()}
    assert data.name_of(data.cameras) == [names[k] for k in data.cameras.tolist()]
    # C_i = cam_from_world rotation, R_i = C_i^T
    image = reconstruction.images[int(ids[0])]
    np.testing.assert_allclose(R[0], image.cam_from_world().rotation.matrix().T)


def test_solving_the_database_recovers_the_reconstruction(scene):
    path, reconstruction = scene
    problem = as_problem(path)
    assert problem.n == 10 and problem.m == 45
    result = robust.solve_robust(path)
    assert result.certified and result.inliers.all()
    truth = colmap.reconstruction_rotations(reconstruction, keys=result.keys)[1]
    assert accuracy(result.rotations, truth).max_deg < 1e-6
    plain = sg.solve(colmap.read_colmap_database(path).problem(weights="inliers"))
    assert plain.certified
    assert (
        accuracy(
            plain.rotations, colmap.reconstruction_rotations(reconstruction, keys=plain.keys)[1]
        ).max_deg
        < 1e-6
    )


def test_reconstruction_from_a_directory_and_missing_keys(scene, tmp_path):
    _, reconstruction = scene
    reconstruction.write(str(tmp_path))
    ids, R = colmap.reconstruction_rotations(tmp_path)
    ids0, R0 = colmap.reconstruction_rotations(reconstruction)
    np.testing.assert_array_equal(ids, ids0)
    np.testing.assert_allclose(R, R0, atol=1e-12)
    with pytest.raises(ValueError, match=r"image_ids \[99\]"):
        colmap.reconstruction_rotations(reconstruction, keys=[int(ids[0]), 99])


def test_rotations_file_is_colmaps_world_to_camera_quaternion(scene, tmp_path):
    path, reconstruction = scene
    data = colmap.read_colmap_database(path)
    ids, R = colmap.reconstruction_rotations(reconstruction)
    R = R.copy()
    R[1] = np.nan  # not estimated: left out
    out = tmp_path / "rotations.txt"
    colmap.write_rotations(out, ids, R, names=data.name_of(ids))
    lines = out.read_text().splitlines()
    assert lines[0] == colmap.ROTATIONS_HEADER.strip() and len(lines) == len(ids)
    for line in lines[1:]:
        image_id, qw, qx, qy, qz, name = line.split()
        image = reconstruction.images[int(image_id)]
        assert name == image.name and float(qw) >= 0
        C = pycolmap.Rotation3d(np.array([qx, qy, qz, qw], dtype=float)).matrix()
        np.testing.assert_allclose(C, image.cam_from_world().rotation.matrix(), atol=1e-12)
    assert str(ids[1]) not in [line.split()[0] for line in lines[1:]]


def test_rows_without_a_pose_are_skipped_and_counted(tmp_path):
    problem, truth = sfm_graph(12, 40, math.radians(1), 0.0, seed=3)

    def geometry(config, pose=None):
        g = pycolmap.TwoViewGeometry()
        g.config = config
        g.F = np.eye(3)
        g.inlier_matches = np.zeros((5, 2), dtype=np.uint32)
        if pose is not None:
            g.cam2_from_cam1 = pose
        return g

    seen = {tuple(sorted(e)) for e in (problem.edges + 1).tolist()}
    free = [(i, j) for i in range(1, 13) for j in range(i + 1, 13) if (i, j) not in seen]
    twisted = pycolmap.Rigid3d(pycolmap.Rotation3d(np.array([0.5, 0.5, 0.5, 0.5])), np.ones(3))
    extra = [
        (*free[0], geometry(CFG.DEGENERATE)),
        (*free[1], geometry(CFG.UNCALIBRATED)),
        (*free[2], geometry(CFG.WATERMARK, twisted)),
        (*free[3], geometry(CFG.MULTIPLE)),
        (*free[4], geometry(CFG.UNDEFINED)),
        (*free[5], geometry(CFG.PLANAR, pycolmap.Rigid3d())),
    ]  # the default pose
    path = database_of(tmp_path / "d.db", problem, extra=extra)
    with pytest.warns(colmap.SkippedPairsWarning, match="6 rows skipped"):
        data = colmap.read_colmap_database(path)
    assert data.skipped == {
        "config UNDEFINED": 1,
        "config DEGENERATE": 1,
        "config WATERMARK": 1,
        "config MULTIPLE": 1,
        colmap.NO_POSE: 2,
    }
    assert len(data.edges) == problem.m and data.images == 12
    np.testing.assert_array_equal(data.edges, np.sort(problem.edges + 1, axis=1))
    order = np.lexsort((problem.edges[:, 1], problem.edges[:, 0]))
    np.testing.assert_allclose(data.rotations, problem.rotations[order], atol=1e-12)
    weighted = data.problem(weights="inliers")
    np.testing.assert_array_equal(weighted.weights, data.inlier_counts)
    assert set(data.inlier_counts.tolist()) <= set(range(10, 17))
    with pytest.raises(ValueError, match="weights must be"):
        data.problem(weights="matches")


def test_largest_component(tmp_path):
    problem, _ = sfm_graph(12, 40, math.radians(1), 0.0, seed=3)
    pose = pycolmap.Rigid3d(pycolmap.Rotation3d(np.array([0.0, 0.0, 0.6, 0.8])), np.ones(3))
    g = pycolmap.TwoViewGeometry()
    g.config, g.cam2_from_cam1 = CFG.CALIBRATED, pose
    db = database_of(tmp_path / "d.db", problem)
    connection = pycolmap.Database.open(str(db))
    camera = connection.read_all_cameras()[0].camera_id
    for k in (13, 14):
        connection.write_image(
            pycolmap.Image(name=f"x{k}.jpg", camera_id=camera, image_id=k), use_image_id=True
        )
    connection.write_two_view_geometry(13, 14, g)
    connection.close()
    with pytest.warns(colmap.SkippedPairsWarning, match="1 edges outside"):
        data = colmap.read_colmap_database(db)
    assert data.outside_component == 1 and 13 not in data.cameras and len(data.cameras) == 12
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        everything = colmap.read_colmap_database(db, component=None)
    assert len(everything.edges) == problem.m + 1 and everything.outside_component == 0


def _raw(path, sql, *args):
    connection = sqlite3.connect(path)
    connection.execute(sql, args)
    connection.commit()
    connection.close()


def test_bad_databases_name_the_file_and_the_row(tmp_path):
    problem, _ = sfm_graph(8, 20, math.radians(1), 0.0, seed=2)
    base = database_of(tmp_path / "base.db", problem).read_bytes()
    first = (
        sqlite3.connect(tmp_path / "base.db")
        .execute("SELECT min(pair_id) FROM two_view_geometries")
        .fetchone()[0]
    )

    def case(name, sql=None, *args):
        path = tmp_path / name
        path.write_bytes(base)
        if sql:
            _raw(path, sql, *args)
        return path

    text = tmp_path / "text.db"
    text.write_text("1 2 0 0 0 1\n")
    cases = [
        (text, "not a SQLite database"),
        (
            case(
                "unknown.db",
                "UPDATE two_view_geometries SET pair_id = ? WHERE pair_id = ?",
                3 * colmap.PAIR_ID_BASE + 99,
                first,
            ),
            rf"pair_id {3 * colmap.PAIR_ID_BASE + 99} \(images 3, 99\): image_id 99 is not",
        ),
        (
            case(
                "short.db",
                "UPDATE two_view_geometries SET qvec = ? WHERE pair_id = ?",
                np.ones(3).tobytes(),
                first,
            ),
            rf"pair_id {first} .*not a blob of 4 doubles",
        ),
        (
            case(
                "nan.db",
                "UPDATE two_view_geometries SET qvec = ? WHERE pair_id = ?",
                np.array([np.nan, 0, 0, 1.0]).tobytes(),
                first,
            ),
            "not a unit quaternion",
        ),
        (
            case(
                "long.db",
                "UPDATE two_view_geometries SET qvec = ? WHERE pair_id = ?",
                np.array([2.0, 0, 0, 0]).tobytes(),
                first,
            ),
            r"\(norm 2, tolerance",
        ),
        (
            case(
                "self.db",
                "UPDATE two_view_geometries SET pair_id = ? WHERE pair_id = ?",
                3 * colmap.PAIR_ID_BASE + 3,
                first,
            ),
            "an image with itself",
        ),
        (case("empty.db", "DELETE FROM two_view_geometries"), "has no rows"),
        (
            case("nopose.db", "UPDATE two_view_geometries SET qvec = NULL"),
            "none of the 20 .*compute_relative_pose",
        ),
        (case("old.db", "ALTER TABLE two_view_geometries DROP COLUMN qvec"), "no column 'qvec'"),
        (case("other.db", "DROP TABLE images"), "no table 'images'"),
    ]
    for path, message in cases:
        with pytest.raises(colmap.ColmapDatabaseError, match=message) as error:
            colmap.read_colmap_database(path)
        assert isinstance(error.value, FormatError) and isinstance(error.value, ValueError)
        assert str(error.value).startswith(f"{path}: ")
    with pytest.raises(FileNotFoundError):
        colmap.read_colmap_database(tmp_path / "absent.db")


def test_dispatch_by_content(tmp_path, scene):
    path, _ = scene
    copy = tmp_path / "scene.sqlite"
    copy.write_bytes(path.read_bytes())
    assert view_graph_format(path) == view_graph_format(copy) == "colmap"
    assert len(read_view_graph(copy).edges) == 45
    egs = tmp_path / "EGs.db"  # a .db suffix is not enough
    egs.write_text("1 2 0 0 0 1\n")
    assert view_graph_format(egs) == "relative_rotations"


def test_untransposed_relative_rotations_warn_of_few_inliers():
    """The issue's reproduction: measurements transposed (COLMAP's cam2_from_cam1 given as
    R_ij) make a certified optimum with ~10 % inliers and ~100 degrees of error."""
    problem, truth = sfm_graph(40, 400, math.radians(2), 0.0, seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        right = robust.solve_robust(problem)
    assert right.inliers.all() and "warning" not in right.summary()
    wrong = sg.Problem.from_arrays(
        problem.edges, np.swapaxes(problem.rotations, 1, 2), None, keys=problem.keys
    )
    with pytest.warns(robust.LowInlierWarning, match=r"only \d+ of 400 edges .*convention"):
        result = robust.solve_robust(wrong)
    assert result.certified and result.inliers.mean() < robust.LOW_INLIER_FRACTION
    assert accuracy(result.rotations, truth).median_deg > 45
    assert "warning: only" in result.summary()


@pytest.mark.e2e
def test_shonan_robust_on_a_database_warns_once(tmp_path):
    problem, _ = sfm_graph(40, 400, math.radians(2), 0.0, seed=0)
    path = database_of(tmp_path / "wrong.db", problem, transpose=False)
    run = subprocess.run(
        [sys.executable, "-m", "shonan_gtsam", "robust", str(path), "--rotations-csv", "R.csv"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert run.returncode == 0, run.stderr
    assert "COLMAP database" in run.stderr and run.stderr.count("LowInlierWarning") == 1
    assert "warning: only" in run.stdout
