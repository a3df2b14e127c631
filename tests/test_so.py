import gtsam
import numpy as np
import pytest

from shonan_gtsam import _core, so


@pytest.mark.parametrize("p", range(2, 8))
def test_basis_is_gtsam_hat(p):
    for k in range(so.dim(p)):
        e = np.zeros(so.dim(p))
        e[k] = 1.0
        np.testing.assert_array_equal(so.basis(p)[k], gtsam.SOn.Hat(e))
        np.testing.assert_array_equal(_core.so_hat(e, p), gtsam.SOn.Hat(e))


@pytest.mark.parametrize("p", range(2, 8))
def test_hat_vee_roundtrip(p):
    xi = np.random.default_rng(p).standard_normal((4, so.dim(p)))
    X = so.hat(xi, p)
    np.testing.assert_allclose(X, -np.swapaxes(X, 1, 2))
    np.testing.assert_allclose(so.vee(X), xi)


def test_random_rotations_and_projection():
    rng = np.random.default_rng(0)
    Q = so.random_rotations(50, 5, rng)
    assert len(so.rotation_errors(Q, 1e-12)) == 0
    noisy = Q + 1e-3 * rng.standard_normal(Q.shape)
    P = so.project_to_rotations(noisy)
    assert len(so.rotation_errors(P, 1e-12)) == 0
    assert np.abs(P - Q).max() < 1e-2


def test_embed_matches_gtsam_lift():
    R = so.random_rotations(1, 3, np.random.default_rng(1))[0]
    np.testing.assert_array_equal(so.embed(R[None], 5)[0], gtsam.SOn.Lift(5, R).matrix())


@pytest.mark.parametrize("d", [2, 3, 4])
def test_det_equals_numpys(d):
    M = np.random.default_rng(d).standard_normal((7, 5, d, d))
    np.testing.assert_allclose(so.det(M), np.linalg.det(M), rtol=1e-12, atol=1e-12)


def test_2d_projection_in_closed_form_equals_the_svd():
    M = np.random.default_rng(3).standard_normal((50, 2, 2))
    U, _, Vt = np.linalg.svd(M)
    U[..., :, -1] *= np.linalg.det(U @ Vt)[..., None]
    np.testing.assert_allclose(so.project_to_rotations(M), U @ Vt, atol=1e-13)
    np.testing.assert_array_equal(so.project_to_rotations(np.zeros((1, 2, 2))), [np.eye(2)])


def test_polar_projection_of_3x3_blocks_is_the_svds():
    """project_to_rotations's Newton polar factor (cpp/so.hpp) equals the SVD's nearest
    rotation to rounding on near-rotations, noisy and far blocks; reflections, singular and
    zero blocks go to the SVD (the polar factor of det < 0 is no rotation)."""
    from shonan_gtsam import _core
    from shonan_gtsam.so import _svd_projection

    rng = np.random.default_rng(5)
    R = so.random_rotations(300, 3, rng)
    M = np.concatenate(
        [
            R + 1e-9 * rng.standard_normal(R.shape),
            R + 0.3 * rng.standard_normal(R.shape),
            5.0 * rng.standard_normal((300, 3, 3)),
            -R,
            np.zeros((2, 3, 3)),
            np.ones((2, 3, 3)),
        ]
    )
    ours = so.project_to_rotations(M)
    np.testing.assert_allclose(ours, _svd_projection(M), rtol=0, atol=1e-13)
    assert so.rotation_errors(ours, 1e-13).size == 0
    _, settled = _core.polar_rotations3(M)
    settled = settled.astype(bool)
    assert settled[:600].all() and not settled[900:].any()


def test_quaternion_conversions_invert_each_other_in_both_orders():
    """so.quaternions_to_rotations / rotations_to_quaternions: Hamilton, (x, y, z, w) or
    scalar first, w >= 0, as scipy's; the g2o reader's matrices are the same conversion."""
    from scipy.spatial.transform import Rotation

    R = so.random_rotations(50, 3, np.random.default_rng(4))
    R[0] = np.diag([1.0, -1.0, -1.0])  # angle pi: w = 0
    q = so.rotations_to_quaternions(R)
    assert np.all(q[:, 3] >= 0)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1, atol=1e-15)
    np.testing.assert_allclose(so.quaternions_to_rotations(q), R, atol=1e-14)
    np.testing.assert_allclose(so.quaternions_to_rotations(3 * q), R, atol=1e-14)
    np.testing.assert_allclose(Rotation.from_quat(q).as_matrix(), R, atol=1e-14)
    wxyz = so.rotations_to_quaternions(R, scalar_first=True)
    np.testing.assert_array_equal(wxyz, q[:, [3, 0, 1, 2]])
    np.testing.assert_array_equal(
        so.quaternions_to_rotations(wxyz, scalar_first=True), so.quaternions_to_rotations(q)
    )
    assert so.quaternions_to_rotations(q.reshape(5, 10, 4)).shape == (5, 10, 3, 3)
    with pytest.raises(ValueError, match="finite and non-zero"):
        so.quaternions_to_rotations(np.zeros(4))


def test_the_g2o_reader_uses_the_same_quaternion_conversion(tmp_path):
    from shonan_gtsam.io import read_pose_graph

    q = np.array([0.1, -0.2, 0.3, 0.9])
    q /= np.linalg.norm(q)
    path = tmp_path / "one.g2o"
    path.write_text("EDGE_SE3:QUAT 0 1 0 0 0 " + " ".join(map(repr, q.tolist())) + "\n")
    np.testing.assert_array_equal(
        read_pose_graph(path).rotations[0], so.quaternions_to_rotations(q)
    )
