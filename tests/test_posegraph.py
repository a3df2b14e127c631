"""Pose-graph initialization: translations against GTSAM's own cost, exact recovery of
noiseless graphs, priors as anchors, keys, Pose2/Pose3, and GTSAM LM from the result."""

import gtsam
import numpy as np
import pytest

import shonan_gtsam as sg
from conftest import bundled
from shonan_gtsam import datasets, so
from shonan_gtsam.posegraph import initialize_poses, pose_initialization, poses_from_rotations

X = lambda i: gtsam.symbol("x", i)  # noqa: E731


def random_pose(d, rng, scale=3.0):
    if d == 3:
        return gtsam.Pose3(
            gtsam.Rot3(so.random_rotations(1, 3, rng)[0]), scale * rng.standard_normal(3)
        )
    x, y = scale * rng.standard_normal(2)
    return gtsam.Pose2(x, y, rng.uniform(-np.pi, np.pi))


def random_model(d, rng, kind):
    """Isotropic, diagonal, or a full covariance coupling rotation and translation."""
    dim = 6 if d == 3 else 3
    if kind == "isotropic":
        return gtsam.noiseModel.Isotropic.Sigma(dim, 0.1)
    if kind == "diagonal":
        return gtsam.noiseModel.Diagonal.Sigmas(rng.uniform(0.05, 0.3, dim))
    B = 0.1 * rng.standard_normal((dim, dim))
    return gtsam.noiseModel.Gaussian.Covariance(B @ B.T + 0.01 * np.eye(dim))


def pose_graph(d=3, n=8, extra=8, noise=0.0, seed=0, key=X, kinds=("full",)):
    """A connected graph (path plus random chords) of between factors T_i^-1 T_j Exp(noise)
    on random poses; returns (graph, truth as a dict key -> pose)."""
    rng = np.random.default_rng(seed)
    truth = {key(i): random_pose(d, rng) for i in range(n)}
    pairs = [(i, i + 1) for i in range(n - 1)]
    while len(pairs) < n - 1 + extra:
        i, j = sorted(rng.choice(n, 2, replace=False))
        if (i, j) not in pairs:
            pairs.append((int(i), int(j)))
    Between = gtsam.BetweenFactorPose3 if d == 3 else gtsam.BetweenFactorPose2
    Pose = gtsam.Pose3 if d == 3 else gtsam.Pose2
    graph = gtsam.NonlinearFactorGraph()
    for k, (i, j) in enumerate(pairs):
        relative = truth[key(i)].between(truth[key(j)])
        measured = relative.compose(Pose.Expmap(noise * rng.standard_normal(6 if d == 3 else 3)))
        graph.add(Between(key(i), key(j), measured, random_model(d, rng, kinds[k % len(kinds)])))
    return graph, truth


def poses_of(values, keys, d):
    get = values.atPose3 if d == 3 else values.atPose2
    return [get(k) for k in keys]


def assert_poses_equal(a, b, atol=1e-8):
    for pa, pb in zip(a, b):
        np.testing.assert_allclose(pa.matrix(), pb.matrix(), atol=atol)


def whitened_errors(graph, values):
    return np.concatenate([graph.at(k).whitenedError(values) for k in range(graph.size())])


@pytest.mark.parametrize("d", [3, 2])
def test_translations_minimize_gtsams_cost_given_any_rotations(d):
    """Oracle: with rotations fixed, GTSAM's whitened errors are affine in the translations;
    their dense least-squares minimizer (gauge t_first = 0) equals ours."""
    graph, truth = pose_graph(d=d, noise=0.05, seed=1, kinds=("full", "diagonal", "isotropic"))
    rng = np.random.default_rng(2)
    keys = sorted(truth)
    rotations = gtsam.Values()
    for k in keys:  # not the optimal rotations: any rotations will do
        R = truth[k].rotation()
        rotations.insert(k, R.compose(R.Expmap(0.2 * rng.standard_normal(3 if d == 3 else 1))))
    ours = poses_from_rotations(graph, rotations)
    get = rotations.atRot3 if d == 3 else rotations.atRot2
    Pose = gtsam.Pose3 if d == 3 else gtsam.Pose2

    def errors(t):
        values = gtsam.Values()
        for k, tk in zip(keys, t.reshape(len(keys), d)):
            values.insert(k, Pose(get(k), tk) if d == 3 else Pose(get(k), gtsam.Point2(tk)))
        return whitened_errors(graph, values)

    zero = np.zeros(len(keys) * d)
    e0 = errors(zero)
    J = np.array([errors(np.eye(len(zero))[c]) - e0 for c in range(len(zero))]).T
    x = np.zeros_like(zero)
    x[d:] = np.linalg.lstsq(J[:, d:], -e0, rcond=None)[0]
    t = np.array([p.translation() for p in poses_of(ours, keys, d)]).ravel()
    np.testing.assert_allclose(t, x, atol=1e-9)
    assert np.linalg.norm(errors(t)) <= np.linalg.norm(errors(x)) * (1 + 1e-12)


@pytest.mark.parametrize("d", [3, 2])
def test_noiseless_graph_recovered_exactly_with_symbol_keys(d):
    graph, truth = pose_graph(d=d, seed=3, kinds=("full", "isotropic"))
    values = initialize_poses(graph)
    keys = sorted(truth)
    assert sorted(values.keys()) == keys
    first = truth[keys[0]]  # gauge: the smallest key is the identity
    expected = [first.between(truth[k]) for k in keys]
    assert_poses_equal(poses_of(values, keys, d), expected)


def test_prior_anchors_instead_of_the_default_gauge():
    """Noiseless betweens and a prior at the true pose of a middle key: no gauge left, the
    poses are the truth. With noise, a single prior's pose is still met exactly."""
    graph, truth = pose_graph(seed=4)
    k = X(5)
    graph.add(gtsam.PriorFactorPose3(k, truth[k], gtsam.noiseModel.Isotropic.Sigma(6, 0.1)))
    keys = sorted(truth)
    assert_poses_equal(poses_of(initialize_poses(graph), keys, 3), [truth[j] for j in keys])

    noisy, _ = pose_graph(seed=4, noise=0.1)
    prior = random_pose(3, np.random.default_rng(5))
    noisy.add(gtsam.PriorFactorPose3(k, prior, random_model(3, np.random.default_rng(6), "full")))
    init = pose_initialization(noisy)
    assert init.result.certified and init.anchor not in keys
    assert init.anchor in init.result.keys
    assert_poses_equal([init.values.atPose3(k)], [prior], atol=1e-6)
    # ...and so it is from rotations that are not a critical point (one level, random start)
    rough = pose_initialization(noisy, method="S3", init="random", seed=0, max_iterations=1)
    assert not rough.result.certified
    assert_poses_equal([rough.values.atPose3(k)], [prior], atol=1e-9)


def test_values_init_of_a_graph_with_priors_and_huge_keys():
    """init=Values of the graph's keys only (the virtual anchor is the identity); a key beyond
    2^63 - 1 is the ValueError solve() gives, not an OverflowError."""
    graph, truth = pose_graph(seed=4, noise=0.05, kinds=("isotropic",))
    k = X(5)
    graph.add(gtsam.PriorFactorPose3(k, truth[k], gtsam.noiseModel.Isotropic.Sigma(6, 0.1)))
    start = gtsam.Values()
    for key, pose in truth.items():
        start.insert(key, pose)
    assert pose_initialization(graph, init=start).result.certified
    huge = gtsam.NonlinearFactorGraph(graph)
    huge.add(
        gtsam.BetweenFactorPose3(
            2**63 + 1, k, gtsam.Pose3(), gtsam.noiseModel.Isotropic.Sigma(6, 0.1)
        )
    )
    for run in (sg.solve, pose_initialization):
        with pytest.raises(ValueError, match="9223372036854775809 exceeds 2"):
            run(huge)


def test_disconnected_components_each_get_an_anchor():
    """Two components joined by their priors (through the world frame) and one without a
    prior, gauged at its smallest key (Pose2)."""
    a, truth_a = pose_graph(d=2, n=5, extra=3, seed=7, key=lambda i: X(i))
    b, truth_b = pose_graph(d=2, n=4, extra=2, seed=8, key=lambda i: X(10 + i))
    c, truth_c = pose_graph(d=2, n=4, extra=2, seed=9, key=lambda i: gtsam.symbol("y", i))
    graph = gtsam.NonlinearFactorGraph()
    for part in (a, b, c):
        graph.push_back(part)
    model = gtsam.noiseModel.Diagonal.Sigmas([0.1, 0.2, 0.05])
    graph.add(gtsam.PriorFactorPose2(X(2), truth_a[X(2)], model))
    graph.add(gtsam.PriorFactorPose2(X(13), truth_b[X(13)], model))
    init = pose_initialization(graph)
    assert len(init.result.components) == 2
    truth = truth_a | truth_b
    assert_poses_equal(poses_of(init.values, sorted(truth), 2), [truth[k] for k in sorted(truth)])
    keys_c = sorted(truth_c)
    first = truth_c[keys_c[0]]
    assert_poses_equal(
        poses_of(init.values, keys_c, 2), [first.between(truth_c[k]) for k in keys_c]
    )


def test_anisotropic_rotation_noise_is_reduced_to_kappa_or_rejected():
    """kappa = 3 / tr(Sigma_rot) of each full covariance: the rotations are those of
    Problem.from_graph(graph, reduction="trace"); reduction=None rejects the graph."""
    graph, _ = pose_graph(seed=10, noise=0.02, kinds=("full",))
    init = pose_initialization(graph)
    reference = sg.solve(sg.Problem.from_graph(graph, reduction="trace"))
    assert init.result.certified
    assert init.result.cost == pytest.approx(reference.cost, rel=1e-9)
    with pytest.raises(ValueError, match="anisotropic"):
        initialize_poses(graph, reduction=None)


def lm_cost(graph, initial):
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(1e-12)
    params.setAbsoluteErrorTol(1e-12)
    params.setMaxIterations(200)
    return graph.error(gtsam.LevenbergMarquardtOptimizer(graph, initial, params).optimize())


def anchored(graph, initial):
    """The graph plus a prior at the smallest key's pose in ``initial`` (GTSAM's chordal
    initialization needs one)."""
    out = gtsam.NonlinearFactorGraph(graph)
    key = min(initial.keys())
    out.add(
        gtsam.PriorFactorPose3(key, initial.atPose3(key), gtsam.noiseModel.Isotropic.Sigma(6, 1e-3))
    )
    return out


def sesync_sphere2500():
    try:
        return str(datasets.load("sesync:sphere2500", download=False))
    except FileNotFoundError as missing:
        pytest.skip(str(missing))


@pytest.mark.parametrize(
    "path",
    [lambda: bundled("pose3example-grid.txt"), sesync_sphere2500],
    ids=["pose3example-grid", "sphere2500"],
)
def test_gtsam_lm_from_ours_at_least_as_low_as_from_chordal(path):
    graph, initial = gtsam.readG2o(path(), True)
    graph = anchored(graph, initial)
    ours = lm_cost(graph, initialize_poses(graph))
    chordal = lm_cost(graph, gtsam.InitializePose3.initialize(graph))
    assert ours <= chordal * (1 + 1e-6)


def test_unsupported_graphs_raise_clearly():
    graph, truth = pose_graph(seed=11)
    point = gtsam.NonlinearFactorGraph(graph)
    point.add(gtsam.BetweenFactorPoint3(X(0), X(1), np.zeros(3), gtsam.noiseModel.Unit.Create(3)))
    with pytest.raises(ValueError, match="factor 15 is a BetweenFactorPoint3"):
        initialize_poses(point)
    robust = gtsam.NonlinearFactorGraph()
    huber = gtsam.noiseModel.Robust.Create(
        gtsam.noiseModel.mEstimator.Huber.Create(1.0), gtsam.noiseModel.Isotropic.Sigma(6, 0.1)
    )
    robust.add(gtsam.BetweenFactorPose3(X(0), X(1), gtsam.Pose3(), huber))
    with pytest.raises(ValueError, match="robust"):
        initialize_poses(robust)
    mixed = gtsam.NonlinearFactorGraph(graph)
    mixed.add(gtsam.BetweenFactorPose2(X(0), X(1), gtsam.Pose2(), gtsam.noiseModel.Unit.Create(3)))
    with pytest.raises(ValueError, match="mixes 2D and 3D"):
        initialize_poses(mixed)
    priors_only = gtsam.NonlinearFactorGraph()
    priors_only.add(gtsam.PriorFactorPose3(X(0), gtsam.Pose3(), gtsam.noiseModel.Unit.Create(6)))
    with pytest.raises(ValueError, match="no between factors"):
        initialize_poses(priors_only)
    with pytest.raises(ValueError, match="lack keys"):
        poses_from_rotations(graph, gtsam.Values())


@pytest.mark.parametrize("tight", [False, True], ids=["problem", "core"])
def test_translations_use_the_supernodal_factorization_with_the_rotation_problems_ordering(
    monkeypatch, tight
):
    """Why the translations scale like the rotation solve (issue 25): the system is factored
    by factorization.cholesky (supernodal, no simplicial LDL^T) with the symbolic analysis
    the rotation solve made (the problem's, the anchor held at 0, or, with a tight prior, its
    proof core's, which holds every key once the prior's pendant anchor is left out: one
    ordering in all), and its solution is the dense least-squares one."""
    import shonan_gtsam.posegraph as posegraph
    from shonan_gtsam import factorization

    graph, truth = pose_graph(seed=12, noise=0.05, kinds=("full", "diagonal"))
    graph.add(
        gtsam.BetweenFactorPose3(
            X(7),
            X(0),
            truth[X(7)].between(truth[X(0)]),
            random_model(3, np.random.default_rng(17), "full"),
        )
    )
    prior = (
        gtsam.noiseModel.Isotropic.Sigma(6, 1e-4)
        if tight  # no leaves but the anchor
        else random_model(3, np.random.default_rng(13), "full")
    )
    graph.add(gtsam.PriorFactorPose3(X(3), truth[X(3)], prior))
    calls, analyses = [], []
    real, real_analyse = factorization.cholesky, factorization.analyse

    def recording(A, **options):
        factor = real(A, **options)
        calls.append((A.shape, options.get("analysis"), factor))
        return factor

    def analyse(A, **options):
        analyses.append(A.shape)
        return real_analyse(A, **options)

    def forbidden(*args, **kwargs):
        raise AssertionError("the simplicial LDL^T is only a fallback")

    monkeypatch.setattr(factorization, "cholesky", recording)
    monkeypatch.setattr(factorization, "analyse", analyse)
    monkeypatch.setattr(factorization, "ldlt", forbidden)
    during = []
    real_translations = posegraph._translations

    def translations(*args):
        before = len(calls)
        t = real_translations(*args)
        during.extend(calls[before:])
        return t

    monkeypatch.setattr(posegraph, "_translations", translations)
    problem = sg.Problem.from_graph(graph, reduction="trace")
    monkeypatch.setattr(sg.Problem, "from_factors", classmethod(lambda cls, *a, **kw: problem))
    init = pose_initialization(graph)
    assert len(analyses) == 1
    if tight:
        indices, core = problem.proof_core
        assert len(indices) == len(truth)
        analysis, size = core.cholesky_analysis(), len(truth)
    else:
        assert problem.proof_core is None
        analysis, size = problem.cholesky_analysis(), problem.n  # the anchor included, at 0
    assert len(during) == 1 and during[0][1] is analysis and during[0][0] == (3 * size,) * 2
    translation_calls = during
    assert translation_calls[0][2].positive_definite

    # dense oracle: GTSAM's whitened errors are affine in t given these rotations
    keys = sorted(truth)
    R = [init.values.atPose3(k).rotation() for k in keys]

    def errors(t):
        values = gtsam.Values()
        for k, Rk, tk in zip(keys, R, t.reshape(-1, 3)):
            values.insert(k, gtsam.Pose3(Rk, tk))
        return whitened_errors(graph, values)

    zero = np.zeros(3 * len(keys))
    e0 = errors(zero)
    J = np.array([errors(np.eye(len(zero))[c]) - e0 for c in range(len(zero))]).T
    dense = np.linalg.solve(J.T @ J, -J.T @ e0)  # the prior fixes the gauge: J has full rank
    ours = np.array([init.values.atPose3(k).translation() for k in keys]).ravel()
    np.testing.assert_allclose(ours, dense, rtol=0, atol=1e-9 * np.abs(dense).max())


def test_least_squares_fixes_entries_and_rejects_an_undetermined_system():
    """The fixed entries are 0 and the free ones the restricted minimizer; a free entry no
    row constrains is a RuntimeError (as with the former LDL^T), not a silent answer."""
    import scipy.sparse as sparse

    from shonan_gtsam.posegraph import _least_squares

    rng = np.random.default_rng(14)
    A = sparse.random(30, 8, density=0.4, random_state=15, format="csc") + sparse.eye(30, 8)
    b = rng.standard_normal((30, 2))
    free = np.array([True] * 3 + [False] + [True] * 4)
    x = _least_squares(A, b, free, block=1)
    expected = np.zeros((8, 2))
    expected[free] = np.linalg.lstsq(A.toarray()[:, free], b, rcond=None)[0]
    np.testing.assert_allclose(x, expected, atol=1e-12)
    undetermined = sparse.hstack([A, sparse.csc_matrix((30, 1))]).tocsc()
    with pytest.raises(RuntimeError, match="pivot"):
        _least_squares(undetermined, b, np.ones(9, bool), block=1)


def test_gtsam_lm_from_ours_converges_to_the_optimum_from_the_truth():
    """A small noisy graph with a prior: GTSAM's LM from our initialization reaches the cost
    it reaches from the ground truth, in a few iterations (as it did with the former
    translation solver: the initialization is the same to ~1e-12)."""
    graph, truth = pose_graph(
        n=30, extra=40, seed=16, noise=0.05, kinds=("full", "diagonal", "isotropic")
    )
    graph.add(gtsam.PriorFactorPose3(X(0), truth[X(0)], gtsam.noiseModel.Isotropic.Sigma(6, 0.01)))
    true_values = gtsam.Values()
    for key, pose in truth.items():
        true_values.insert(key, pose)
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(1e-12)
    params.setAbsoluteErrorTol(1e-12)
    optimizer = gtsam.LevenbergMarquardtOptimizer(graph, initialize_poses(graph), params)
    ours = graph.error(optimizer.optimize())
    from_truth = lm_cost(graph, true_values)
    assert ours == pytest.approx(from_truth, rel=1e-9)
    assert optimizer.iterations() <= 10


@pytest.mark.parametrize("d", [3, 2])
def test_logmap_of_the_direct_assembly_is_gtsams(d):
    """The translation system is assembled from omega = Log(E) and V(omega)^-1 in numpy: they
    are GTSAM's Pose Logmap [omega, V^-1 u] (Pose2: [V^-1 u, theta]) at small, generic and
    near-pi angles (to 1e-7, GTSAM's own rounding near 0 and pi), and V^-1 is the inverse of
    the forward V(omega) to rounding."""
    from shonan_gtsam.posegraph import _log_and_inverse_jacobian, _skew

    rng = np.random.default_rng(18)
    angles = [0.0, 1e-12, 1e-9, 1e-6, 1e-4, 0.3, 1.5, 2.5, np.pi - 1e-3, np.pi - 1e-7]
    poses = []
    for angle in angles:
        u = rng.standard_normal(d)
        if d == 3:
            axis = rng.standard_normal(3)
            poses.append(gtsam.Pose3(gtsam.Rot3.AxisAngle(axis / np.linalg.norm(axis), angle), u))
        else:
            poses.append(gtsam.Pose2(u[0], u[1], angle * rng.choice([-1, 1])))
    E = np.array([p.rotation().matrix() for p in poses])
    omega, V_inv = _log_and_inverse_jacobian(E)
    for pose, w, inverse in zip(poses, omega, V_inv):
        u = pose.translation()
        expected = (gtsam.Pose3 if d == 3 else gtsam.Pose2).Logmap(pose)
        ours = np.concatenate([w, inverse @ u]) if d == 3 else np.concatenate([inverse @ u, w])
        np.testing.assert_allclose(ours, expected, rtol=0, atol=1e-7)
        theta = np.linalg.norm(w)
        sine = np.sinc(theta / np.pi)  # sin(theta) / theta
        versine = 2 * np.sin(theta / 2) ** 2 / theta if theta else 0.0  # (1 - cos) / theta
        if d == 3:
            W = _skew(w[None])[0]
            third = (
                1 / 6 - theta**2 / 120 + theta**4 / 5040
                if theta < 1e-2
                else (theta - np.sin(theta)) / theta**3
            )
            V = np.eye(3) + (versine / theta if theta else 0.5) * W + third * W @ W
        else:
            V = sine * np.eye(2) + np.sign(w[0]) * versine * np.array([[0.0, -1.0], [1.0, 0.0]])
        np.testing.assert_allclose(V @ (inverse @ u), u, rtol=0, atol=1e-13)


def slam_graph(d):
    """A small SLAM-like graph with Symbol keys: a loop of 12 poses, odometry and two loop
    closures with anisotropic diagonal noise, and one prior (also anisotropic)."""
    rng = np.random.default_rng(19 + d)
    n = 12
    if d == 3:
        truth = [
            gtsam.Pose3(
                gtsam.Rot3.Yaw(2 * np.pi * k / n),
                [5 * np.cos(2 * np.pi * k / n), 5 * np.sin(2 * np.pi * k / n), 0.1 * k],
            )
            for k in range(n)
        ]
        sigmas = np.array([0.01, 0.02, 0.05, 0.05, 0.1, 0.2])
        Between, Prior, Pose = gtsam.BetweenFactorPose3, gtsam.PriorFactorPose3, gtsam.Pose3
    else:
        truth = [
            gtsam.Pose2(
                5 * np.cos(2 * np.pi * k / n),
                5 * np.sin(2 * np.pi * k / n),
                2 * np.pi * k / n + np.pi / 2,
            )
            for k in range(n)
        ]
        sigmas = np.array([0.05, 0.2, 0.03])
        Between, Prior, Pose = gtsam.BetweenFactorPose2, gtsam.PriorFactorPose2, gtsam.Pose2
    graph = gtsam.NonlinearFactorGraph()
    for i, j in [(k, (k + 1) % n) for k in range(n)] + [(0, 6), (3, 9)]:
        measured = (
            truth[i]
            .between(truth[j])
            .compose(Pose.Expmap(sigmas * rng.standard_normal(len(sigmas))))
        )
        graph.add(Between(X(i), X(j), measured, gtsam.noiseModel.Diagonal.Sigmas(sigmas)))
    graph.add(Prior(X(4), truth[4], gtsam.noiseModel.Diagonal.Sigmas(0.1 * sigmas)))
    return graph


@pytest.mark.parametrize("d", [3, 2])
def test_certify_poses_gives_the_certified_pose_graph_optimum(d):
    """certify="poses": the Values are solve_poses' optimum (its SE-Sync cost, from
    PoseProblem.from_graph, evaluated at them; its certificate carried in ``result``), and
    GTSAM's LM from them reaches what it reaches from the default initialization."""
    from shonan_gtsam.poses import PoseProblem, PoseResult, solve_poses

    graph = slam_graph(d)
    init = pose_initialization(graph, certify="poses")
    reference = solve_poses(graph)
    assert isinstance(init.result, PoseResult) and init.certify == "poses"
    assert init.result.certified and init.result.cost == pytest.approx(reference.cost, rel=1e-9)
    assert set(init.timings) == {"poses", "total"}

    problem = PoseProblem.from_graph(graph)
    assert init.anchor is not None and init.anchor == problem.world == init.result.world_key
    keys = [int(k) for k in problem.keys]
    assert sorted(init.values.keys()) == sorted(k for k in keys if k != init.anchor)
    R, t = np.empty((len(keys), d, d)), np.zeros((len(keys), d))
    for index, key in enumerate(keys):
        if key == init.anchor:
            R[index] = np.eye(d)
            continue
        pose = init.values.atPose3(key) if d == 3 else init.values.atPose2(key)
        R[index], t[index] = pose.rotation().matrix(), pose.translation()
    assert problem.cost(R, t) == pytest.approx(reference.cost, rel=1e-9)

    values = initialize_poses(graph, certify="poses")
    own = sorted(values.keys())
    assert_poses_equal(poses_of(values, own, d), poses_of(init.values, own, d), atol=1e-12)
    from_default = lm_cost(graph, initialize_poses(graph))
    assert lm_cost(graph, values) == pytest.approx(from_default, rel=1e-6)
    assert pose_initialization(graph).certify == "rotations"

    # without priors, the default's gauge too: the smallest key at the identity
    free, _ = pose_graph(d=d, noise=0.05, seed=2, kinds=("diagonal",))
    init = pose_initialization(free, certify="poses")
    assert init.anchor is None and init.result.certified
    first = min(init.values.keys())
    np.testing.assert_allclose(
        poses_of(init.values, [first], d)[0].matrix(), np.eye(d + 1), atol=1e-12
    )


def test_certify_poses_rejects_rotation_options_and_unknown_choices():
    graph = slam_graph(3)
    with pytest.raises(ValueError, match="certify must be one of"):
        initialize_poses(graph, certify="translations")
    for options in ({"method": "SA"}, {"reduction": None}):
        with pytest.raises(ValueError, match='certify="rotations" only'):
            initialize_poses(graph, certify="poses", **options)
    with pytest.raises(TypeError):
        initialize_poses(graph, certify="poses", init="random")  # not a solve_poses option
