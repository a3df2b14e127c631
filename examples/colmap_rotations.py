"""Rotations of a COLMAP database, averaged robustly and certified, against ground truth.

    python examples/colmap_rotations.py [--images 30] [--outliers 0.2] [--out rotations.txt]
    python examples/colmap_rotations.py --database database.db [--out rotations.txt]

Without ``--database`` it builds a synthetic scene with pycolmap (``synthesize_dataset``, whose
database holds each pair's ``cam2_from_cam1``), perturbs every relative rotation by a small
rotation and replaces a fraction by random ones, then reads the database with
``shonan_gtsam.colmap`` (sqlite3 only), solves it with ``robust.solve_robust`` and compares
with the reconstruction's rotations. From the shell: ``shonan robust database.db``.
"""

import argparse
import tempfile
from pathlib import Path

import numpy as np

from shonan_gtsam import colmap, robust
from shonan_gtsam.accuracy import accuracy


def synthetic_database(path: Path, images: int, outliers: float, sigma_deg: float, seed: int):
    """A pycolmap scene of ``images`` images; its two-view rotations noisy, some random."""
    import pycolmap
    from scipy.spatial.transform import Rotation

    db = pycolmap.Database.open(str(path))
    options = pycolmap.SyntheticDatasetOptions(
        num_rigs=1,
        num_cameras_per_rig=1,
        num_frames_per_rig=images,
        num_points3D=100,
        two_view_geometry_has_relative_pose=True,
    )
    reconstruction = pycolmap.synthesize_dataset(options, db)
    rng = np.random.default_rng(seed)
    pair_ids, geometries = db.read_two_view_geometries()
    for pair_id, geometry in zip(pair_ids, geometries):
        pose = geometry.cam2_from_cam1
        if rng.random() < outliers:
            R = Rotation.random(random_state=rng).as_matrix()
        else:
            axis = rng.standard_normal(3)
            noise = axis / np.linalg.norm(axis) * np.radians(sigma_deg) * rng.standard_normal()
            R = Rotation.from_rotvec(noise).as_matrix() @ pose.rotation.matrix()
        geometry.cam2_from_cam1 = pycolmap.Rigid3d(pycolmap.Rotation3d(R), pose.translation)
        db.update_two_view_geometry(*divmod(pair_id, colmap.PAIR_ID_BASE), geometry)
    db.close()
    return reconstruction


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--database", help="a COLMAP database.db (no ground truth)")
    parser.add_argument("--images", type=int, default=30)
    parser.add_argument("--outliers", type=float, default=0.2)
    parser.add_argument("--sigma-deg", type=float, default=1.0)
    parser.add_argument("--out", help="write IMAGE_ID QW QX QY QZ NAME (cam_from_world)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        reconstruction = None
        path = args.database
        if path is None:
            path = Path(folder) / "database.db"
            reconstruction = synthetic_database(
                path, args.images, args.outliers, args.sigma_deg, seed=0
            )
        data = colmap.read_colmap_database(path)
        print(data.summary())
        result = robust.solve_robust(data.problem())
        print(result.brief_report())
        if reconstruction is not None:
            truth = colmap.reconstruction_rotations(reconstruction, keys=result.keys)[1]
            print(accuracy(result.rotations, truth).brief_report())
    if args.out:
        colmap.write_rotations(
            args.out, result.keys, result.rotations, names=data.name_of(result.keys)
        )
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
