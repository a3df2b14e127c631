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
