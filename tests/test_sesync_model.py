"""SE-Sync's pose-graph objective, data matrix and certificate (shonan_gtsam.sesync)."""
import gtsam
import numpy as np
import pytest

from shonan_gtsam import so
from shonan_gtsam.posegraph import solve_translations
from shonan_gtsam.sesync import SESyncModel


def random_model(n=7, extra=6, noise=0.1, seed=0, equal_weights=False):
    """Random poses, a path plus chords, noisy relative poses; (model, true Values)."""
    rng = np.random.default_rng(seed)
    R = so.random_rotations(n, 3, rng)
    t = 2 * rng.standard_normal((n, 3))
    pairs = [(i, i + 1) for i in range(n - 1)]
    while len(pairs) < n - 1 + extra:
        i, j = sorted(rng.choice(n, 2, replace=False))
        if (i, j) not in pairs:
            pairs.append((int(i), int(j)))
    edges = np.array(pairs)
    i, j = edges.T
    noise_R = so.project_to_rotations(np.eye(3) + noise * rng.standard_normal((len(edges), 3, 3)))
    rotations = np.swapaxes(R[i], 1, 2) @ R[j] @ noise_R
    translations = (np.einsum("mba,mb->ma", R[i], t[j] - t[i])
                    + noise * rng.standard_normal((len(edges), 3)))
    kappa = rng.uniform(1, 5, len(edges))
    tau = kappa if equal_weights else rng.uniform(0.5, 3, len(edges))
    truth = gtsam.Values()
    for k in range(n):
        truth.insert(k, gtsam.Pose3(gtsam.Rot3(R[k]), t[k]))
    return SESyncModel(np.arange(n), edges, rotations, translations, kappa, tau), truth


def test_objective_is_gtsams_frobenius_between_error():
    """With kappa = tau = 1/(2 sigma^2), F is exactly the error of GTSAM's
    FrobeniusBetweenFactorPose3 (0.5 ||T_j - T_i T~_ij||_F^2 / sigma^2)."""
    model, truth = random_model(equal_weights=True, noise=0.3)
    graph = gtsam.NonlinearFactorGraph()
    for (i, j), R, t, k in zip(model.edges, model.rotations, model.translations, model.kappa):
        noise = gtsam.noiseModel.Isotropic.Sigma(6, np.sqrt(1 / (2 * k)))
        graph.add(gtsam.FrobeniusBetweenFactorPose3(int(i), int(j),
                                                    gtsam.Pose3(gtsam.Rot3(R), t), noise))
    assert model.objective(truth) == pytest.approx(graph.error(truth), rel=1e-12)


def test_data_matrix_and_certificate_against_dense_algebra():
    model, truth = random_model(noise=0.2, seed=1)
    n = model.n
    R, t = model.poses(truth)
    Z = np.vstack([(t[1:] - t[0]), np.swapaxes(R, 1, 2).reshape(3 * n, 3)])
    M = model.data_matrix()
    assert np.trace(Z.T @ M @ Z) == pytest.approx(model.objective(truth), rel=1e-12)

    certificate = model.certificate(truth)
    # F(R) = min_t F(R, t): the isotropic translation problem solved independently
    t_star = solve_translations(n, model.edges, R, model.translations, model.tau)
    best = gtsam.Values()
    for k in range(n):
        best.insert(k, gtsam.Pose3(gtsam.Rot3(R[k]), t_star[k]))
    assert certificate.cost == pytest.approx(model.objective(best), rel=1e-10)
    # lambda_min(C) of the dense Schur complement
    D = M.toarray()
    k = n - 1
    Q = D[k:, k:] - D[k:, :k] @ np.linalg.solve(D[:k, :k], D[:k, k:])
    Y = Z[k:]
    blocks = (Q @ Y).reshape(n, 3, 3) @ R
    Lambda = np.zeros_like(Q)
    for b in range(n):
        Lambda[3 * b:3 * b + 3, 3 * b:3 * b + 3] = 0.5 * (blocks[b] + blocks[b].T)
    assert certificate.converged
    assert certificate.lambda_min == pytest.approx(np.linalg.eigvalsh(Q - Lambda)[0], abs=1e-8)
    assert certificate.lower_bound == pytest.approx(
        certificate.cost + 3 * n * min(0.0, certificate.lambda_min))


def test_refined_optimum_is_certified_and_below_the_gtsam_optimum():
    model, truth = random_model(n=10, extra=10, noise=0.1, seed=2)
    graph = model.graph()
    graph.add(gtsam.PriorFactorPose3(0, truth.atPose3(0),
                                     gtsam.noiseModel.Isotropic.Sigma(6, 1e-3)))
    gtsam_optimum = gtsam.LevenbergMarquardtOptimizer(graph, truth).optimize()
    # twice GTSAM's error is F up to O(theta^2) per edge
    assert 2 * graph.error(gtsam_optimum) == pytest.approx(model.objective(gtsam_optimum), rel=0.05)
    refined = model.refine(gtsam_optimum)
    certificate = model.certificate(refined)
    assert certificate.lambda_min > -1e-9
    assert certificate.lower_bound == pytest.approx(model.objective(refined), rel=1e-9)
    assert model.objective(refined) <= model.objective(gtsam_optimum)


def test_from_g2o_weights_and_2d_rejected(tmp_path):
    info = np.diag([4.0, 4.0, 4.0, 1.0, 2.0, 5.0])   # g2o order: translation, then rotation
    upper = " ".join(f"{v:g}" for v in info[np.triu_indices(6)])
    path = tmp_path / "two.g2o"
    path.write_text(f"EDGE_SE3:QUAT 0 1 1 0 0 0 0 0 1 {upper}\n")
    model = SESyncModel.from_g2o(path)
    assert model.tau[0] == pytest.approx(3 / 0.75)
    assert model.kappa[0] == pytest.approx(3 / (2 * (1 + 0.5 + 0.2)))
    path2 = tmp_path / "plane.g2o"
    path2.write_text("EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n")
    with pytest.raises(ValueError, match="3D"):
        SESyncModel.from_g2o(path2)
