import gtsam
import numpy as np
import pytest

from conftest import bundled, random_problem
from shonan_gtsam import Problem, so
from shonan_gtsam.io import G2oFormatError, read_pose_graph


def test_laplacian_gives_the_cost():
    problem, _ = random_problem(n=15, extra=20, d=3, noise=0.2, seed=0)
    rng = np.random.default_rng(1)
    for p in (3, 5):
        S = rng.standard_normal((problem.n, p, 3))
        St = np.swapaxes(S, 1, 2).reshape(-1, p)
        assert problem.cost(S) == pytest.approx(np.trace(St.T @ problem.laplacian() @ St))
    assert np.linalg.eigvalsh(problem.laplacian().toarray())[0] > -1e-10


def test_keys_are_remapped_and_kept():
    keys = [gtsam.symbol("x", k) for k in (7, 3, 11)]
    edges = np.array([[keys[0], keys[1]], [keys[1], keys[2]]])
    R = so.random_rotations(2, 3, np.random.default_rng(0))
    problem = Problem.from_arrays(edges, R)
    assert problem.n == 3
    assert set(problem.keys[problem.edges].ravel()) == set(keys)
    np.testing.assert_array_equal(problem.keys[problem.edges], edges)


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda e, R, w: (e, R * np.nan, w), "not a rotation"),
        (lambda e, R, w: (e, R * 1.1, w), "not a rotation"),
        (lambda e, R, w: (e, -R, w), "not a rotation"),
        (lambda e, R, w: (e, R, -w), "positive"),
        (lambda e, R, w: (e, R, w * 0), "positive"),
        (lambda e, R, w: (e, R, w * np.inf), "positive"),
        (lambda e, R, w: (np.array([[1, 1], [1, 2]]), R, w), "self-loop"),
        (lambda e, R, w: (e[:0], R[:0], w[:0]), "non-empty"),
    ],
)
def test_from_arrays_rejects_bad_input(mutate, message):
    edges = np.array([[1, 2], [2, 3]])
    R = so.random_rotations(2, 3, np.random.default_rng(0))
    with pytest.raises(ValueError, match=message):
        Problem.from_arrays(*mutate(edges, R, np.ones(2)))


def test_from_arrays_rejects_unknown_keys():
    R = so.random_rotations(1, 3, np.random.default_rng(0))
    with pytest.raises(ValueError, match="not in keys"):
        Problem.from_arrays([[1, 5]], R, keys=[1, 2])


@pytest.mark.parametrize("name", ["sphere2500.txt", "pose3example-grid", "Klaus3.g2o"])
def test_g2o_reader_matches_gtsam(name):
    """Rotations and kappa = 1/sigma^2 exactly as gtsam's parser reads the file."""
    path = bundled(name)
    problem = Problem.from_g2o(path)
    factors = gtsam.parse3DFactors(path)
    assert problem.m == len(factors)
    for index in (0, len(factors) // 2, len(factors) - 1):
        factor = factors[index]
        np.testing.assert_allclose(
            problem.rotations[index], factor.measured().rotation().matrix(), atol=1e-9
        )
        sigma = factor.noiseModel().sigmas()[0]
        assert problem.weights[index] == pytest.approx(1 / sigma**2)
        assert tuple(problem.keys[problem.edges[index]]) == tuple(factor.keys())


def test_sphere2500_kappa_is_ten():
    assert np.all(Problem.from_g2o(bundled("sphere2500.txt")).weights == pytest.approx(10.0))


def test_2d_reader_matches_gtsam():
    path = bundled("noisyToyGraph.txt")
    problem = Problem.from_g2o(path)
    graph, _ = gtsam.readG2o(path, False)
    assert problem.d == 2 and problem.m == graph.size()
    for index in range(graph.size()):
        np.testing.assert_allclose(
            problem.rotations[index], graph.at(index).measured().rotation().matrix(), atol=1e-12
        )


def test_duplicates_and_unit_weights(tmp_path):
    lines = [
        "VERTEX_SE2 0 0 0 0",
        "VERTEX_SE2 1 1 0 0",
        "VERTEX_SE2 2 1 1 0",
        "EDGE_SE2 0 1 1 0 0.1 1 0 0 1 0 4",
        "EDGE_SE2 1 0 -1 0 -0.1 1 0 0 1 0 9",
        "EDGE_SE2 1 2 0 1 0.2 1 0 0 1 0 4",
    ]
    path = tmp_path / "dup.g2o"
    path.write_text("\n".join(lines) + "\n")
    keep = Problem.from_g2o(path)
    assert keep.m == 3 and list(keep.weights) == [4.0, 9.0, 4.0]
    first = Problem.from_g2o(path, weights="unit", duplicates="first")
    assert first.m == 2 and list(first.weights) == [1.0, 1.0]
    np.testing.assert_array_equal(first.edges, [[0, 1], [1, 2]])


@pytest.mark.parametrize(
    "line, reason",
    [
        ("EDGE_SE2 0 1 1 0 0.1 1 0 0 1 0", "needs 11 fields"),
        ("EDGE_SE2 0 1 1 0 x 1 0 0 1 0 1", "non-numeric"),
        ("EDGE_SE2 0 1 1 0 nan 1 0 0 1 0 1", "NaN"),
        ("EDGE_SE2 0 0 1 0 0.1 1 0 0 1 0 1", "self-loop"),
        ("EDGE_SE2 0 1 1 0 0.1 1 0 0 1 0 -1", "positive"),
        ("EDGE_SE2 0 7 1 0 0.1 1 0 0 1 0 1", "no VERTEX line"),
        ("EDGE_FOO 0 1", "unknown tag"),
        (
            "EDGE_SE3:QUAT 0 1 0 0 0 0 0 0 2 " + " ".join(["1"] * 21),
            "is 3D but earlier lines are 2D",
        ),
    ],
)
def test_malformed_lines_name_file_and_line(tmp_path, line, reason):
    path = tmp_path / "bad.g2o"
    path.write_text(f"VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\n{line}\n")
    with pytest.raises(G2oFormatError, match=reason) as failure:
        read_pose_graph(path)
    assert failure.value.line == 3 and str(path) in str(failure.value)


def test_non_unit_quaternion(tmp_path):
    path = tmp_path / "bad.g2o"
    info = " ".join(
        [
            "1",
            "0",
            "0",
            "0",
            "0",
            "0",
            "1",
            "0",
            "0",
            "0",
            "0",
            "1",
            "0",
            "0",
            "0",
            "1",
            "0",
            "0",
            "1",
            "0",
            "1",
        ]
    )
    path.write_text(
        f"EDGE_SE3:QUAT 0 1 0 0 0 0 0 0 1.0001 {info}\nEDGE_SE3:QUAT 1 2 0 0 0 0 0 0 1.1 {info}\n"
    )
    with pytest.raises(G2oFormatError, match="quaternion norm") as failure:
        read_pose_graph(path)
    assert failure.value.line == 2


def se3_information(translation, rotation) -> str:
    """The 21 upper-triangular entries of a g2o EDGE_SE3:QUAT information (translation first)
    with diagonal translation and rotation blocks."""
    info = np.diag(np.concatenate([translation, rotation]))
    return " ".join(map(str, info[np.triu_indices(6)]))


def test_isotropic_weights_and_quaternion_norms(tmp_path):
    """weights="isotropic": 1/sigma^2 where the rotation variances are equal, else 1 (the
    Shonan paper's GTSAM reading); the norms of the quaternions as printed are kept."""
    path = tmp_path / "mixed.g2o"
    path.write_text(
        f"EDGE_SE3:QUAT 0 1 0 0 0 0 0 0 1.0000002 {se3_information([1, 2, 3], [25, 25, 25])}\n"
        f"EDGE_SE3:QUAT 1 2 0 0 0 0 0 0.6 0.8 {se3_information([4, 4, 4], [10, 20, 20])}\n"
    )
    problem = Problem.from_g2o(path, weights="isotropic")
    np.testing.assert_allclose(problem.weights, [25.0, 1.0], rtol=1e-12)
    np.testing.assert_allclose(read_pose_graph(path).quaternion_norms, [1.0000002, 1.0])
    with pytest.raises(ValueError, match="isotropic"):
        Problem.from_g2o(path, weights="trace")


def test_from_graph_between_factors_and_noise_models():
    graph = gtsam.NonlinearFactorGraph()
    R = gtsam.Rot3.Rz(0.3)
    graph.add(
        gtsam.BetweenFactorPose3(
            1,
            2,
            gtsam.Pose3(R, np.zeros(3)),
            gtsam.noiseModel.Diagonal.Sigmas([0.1, 0.1, 0.1, 1, 2, 3]),
        )
    )
    graph.add(gtsam.BetweenFactorRot3(2, 3, R, gtsam.noiseModel.Isotropic.Sigma(3, 0.5)))
    problem = Problem.from_graph(graph)
    np.testing.assert_allclose(problem.weights, [100.0, 4.0])
    np.testing.assert_allclose(problem.rotations[0], R.matrix())
    graph.add(gtsam.BetweenFactorRot3(3, 4, R, gtsam.noiseModel.Diagonal.Sigmas([0.1, 0.2, 0.3])))
    with pytest.raises(ValueError, match="anisotropic"):
        Problem.from_graph(graph)
    reduced = Problem.from_graph(graph, reduction="trace")
    assert reduced.weights[2] == pytest.approx(3 / (0.01 + 0.04 + 0.09))
    # a rotation prior is a world-frame measurement: an edge from the virtual world key
    graph.add(gtsam.PriorFactorRot3(1, R, gtsam.noiseModel.Isotropic.Sigma(3, 0.1)))
    anchored = Problem.from_graph(graph, reduction="trace")
    assert anchored.world == 5 and anchored.m == 4 and list(anchored.keys) == [1, 2, 3, 4, 5]
    world, key = anchored.keys[anchored.edges[3]]
    assert (world, key) == (5, 1) and anchored.weights[3] == pytest.approx(100.0)
    np.testing.assert_allclose(anchored.rotations[3], R.matrix())
    graph.add(gtsam.PriorFactorPoint3(1, np.zeros(3), gtsam.noiseModel.Isotropic.Sigma(3, 0.1)))
    with pytest.raises(ValueError, match="PriorFactorPoint3"):
        Problem.from_graph(graph, reduction="trace")


def test_from_graph_2d_and_robust_rejected():
    graph = gtsam.NonlinearFactorGraph()
    graph.add(
        gtsam.BetweenFactorPose2(
            0, 1, gtsam.Pose2(1, 0, 0.2), gtsam.noiseModel.Diagonal.Sigmas([1, 1, 0.1])
        )
    )
    graph.add(
        gtsam.BetweenFactorRot2(1, 2, gtsam.Rot2(0.1), gtsam.noiseModel.Isotropic.Sigma(1, 0.2))
    )
    problem = Problem.from_graph(graph)
    np.testing.assert_allclose(problem.weights, [100.0, 25.0])
    robust = gtsam.noiseModel.Robust.Create(
        gtsam.noiseModel.mEstimator.Huber.Create(1.0), gtsam.noiseModel.Isotropic.Sigma(1, 0.2)
    )
    graph.add(gtsam.BetweenFactorRot2(2, 3, gtsam.Rot2(0.1), robust))
    with pytest.raises(ValueError, match="robust"):
        Problem.from_graph(graph)


def test_components_and_subproblem():
    R = so.random_rotations(3, 3, np.random.default_rng(0))
    problem = Problem.from_arrays([[0, 1], [1, 2], [5, 6]], R, keys=[0, 1, 2, 5, 6, 9])
    count, labels = problem.components()
    assert count == 3
    sub = problem.subproblem(np.flatnonzero(labels == labels[0]))
    assert sub.n == 3 and sub.m == 2 and list(sub.keys) == [0, 1, 2]


@pytest.mark.parametrize(
    "content, line, reason",
    [
        (b"EDGE_SE2 0 9223372036854775808 1 0 0.1 1 0 0 1 0 1\n", 1, "64-bit"),
        (b"VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 0 0 0 \xff\n", 2, "not UTF-8"),
        (b"EDGE_SE2 0 1 1 0 0.1 1 0 0 1 0 1e-310\n", 1, "invertible"),
        (
            b"VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 0 0 0\nEDGE_SE2 0 1 1 0 0.1 1 0 0 1 0 1\nFIX 7\n",
            4,
            "FIX names vertex 7",
        ),
    ],
)
def test_reader_edge_cases_name_the_line(tmp_path, content, line, reason):
    path = tmp_path / "edge.g2o"
    path.write_bytes(content)
    with pytest.raises(G2oFormatError, match=reason) as failure:
        read_pose_graph(path)
    assert failure.value.line == line and str(path) in str(failure.value)


def test_reader_accepts_utf8_bom(tmp_path):
    path = tmp_path / "bom.g2o"
    path.write_bytes(
        b"\xef\xbb\xbfVERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 0 1 1 0 0.1 1 0 0 1 0 1\n"
    )
    assert read_pose_graph(path).edges.tolist() == [[0, 1]]


def test_laplacian_is_built_once_per_problem():
    problem, _ = random_problem(n=10, extra=5, d=3, noise=0.1, seed=0)
    assert problem.laplacian() is problem.laplacian()


def _almost_rotations(n=12, d=3, scale=1 - 3e-7, seed=0):
    """A complete graph whose measurements are exact rotations scaled by ``scale`` (within
    ROTATION_TOLERANCE of SO(d)), and the truth."""
    rng = np.random.default_rng(seed)
    truth = so.random_rotations(n, d, rng)
    i, j = np.triu_indices(n, 1)
    R = np.swapaxes(truth[i], 1, 2) @ truth[j] * scale
    return np.stack([i, j], axis=1), R, truth


@pytest.mark.parametrize("method", ["SL", "LM", "chordal-linear", "BD"])
def test_almost_rotations_are_projected_and_the_bound_holds(method):
    """Issue 17.1: measurements (1 - 3e-7) R gave lower bounds 3.4e-4 above an attained cost
    5e-11. They are projected at the boundary, the correction is reported, and the bound
    and cost agree with the SDP oracle (which includes c = sum kappa (||R_ij||^2 - d))."""
    from sdp_oracle import sdp_optimum
    from shonan_gtsam import solve

    edges, R, truth = _almost_rotations()
    problem = Problem.from_arrays(edges, R)
    assert problem.projection == pytest.approx(3e-7 * np.sqrt(3), rel=1e-3)
    assert len(so.rotation_errors(problem.rotations, 1e-14)) == 0
    result = solve(problem, method=method)
    assert result.projection == problem.projection
    assert "largest correction 5.2e-07" in result.summary()
    assert result.lower_bound <= problem.cost(truth) + 1e-12
    oracle = sdp_optimum(problem)
    assert result.lower_bound <= oracle.primal + oracle.accuracy
    assert result.cost - oracle.dual <= result.suboptimality + oracle.accuracy


def test_from_graph_projects_scaled_rot3():
    """Issue 17.1 through from_graph: a Rot3 built from a scaled matrix."""
    edges, R, truth = _almost_rotations(n=6)
    graph = gtsam.NonlinearFactorGraph()
    model = gtsam.noiseModel.Isotropic.Sigma(3, 1.0)
    for (i, j), Rij in zip(edges, R):
        graph.add(gtsam.BetweenFactorRot3(int(i), int(j), gtsam.Rot3(Rij), model))
    problem = Problem.from_graph(graph)
    assert problem.projection > 1e-7
    assert len(so.rotation_errors(problem.rotations, 1e-14)) == 0
    assert problem.cost(truth) < 1e-25


def test_project_option_and_plain_messages():
    """Issue 13.13: no numpy reprs in messages; they say how to project, and project=True
    takes any finite matrix of positive determinant."""
    edges, R, truth = _almost_rotations(n=4, scale=1 + 1e-3)
    with pytest.raises(ValueError, match=r"edge \(0, 1\)\) .*project=True") as error:
        Problem.from_arrays(edges, R)
    assert "np." not in str(error.value)
    problem = Problem.from_arrays(edges, R, project=True)
    assert problem.projection == pytest.approx(1e-3 * np.sqrt(3), rel=1e-3)
    np.testing.assert_allclose(problem.rotations, R / (1 + 1e-3), atol=1e-12)
    flipped = R.copy()
    flipped[2] *= -1
    with pytest.raises(ValueError, match=r"measurement 2 \(edge \(0, 3\)\).*det <= 0"):
        Problem.from_arrays(edges, flipped, project=True)
    with pytest.raises(ValueError, match=r"weight -1.0 of edge \(0, 1\)"):
        Problem.from_arrays(edges, R, -np.ones(len(edges)), project=True)


def test_unsigned_keys_beyond_int64_are_rejected():
    """Issue 17.5: uint64 keys >= 2^63 wrapped to negative int64 silently."""
    R = so.random_rotations(1, 3, np.random.default_rng(0))
    big = np.array([[1, 2**63 + 5]], dtype=np.uint64)
    with pytest.raises(ValueError, match="9223372036854775813 exceeds 2\\^63 - 1"):
        Problem.from_arrays(big, R)
    fits = np.array([[1, 2**63 - 1]], dtype=np.uint64)
    assert Problem.from_arrays(fits, R).keys[1] == 2**63 - 1


def test_reweighted_shares_the_cholesky_analysis():
    """Problem.reweighted: other weights, the same measurements and keys, and the pattern's
    analysis shared (not recomputed); its Laplacian is that of the new weights."""
    problem, _ = random_problem(20, 15, 3, 0.1, 0)
    weights = np.linspace(0.5, 2.0, problem.m)
    other = problem.reweighted(weights)
    assert other.cholesky_analysis() is problem.cholesky_analysis()
    fresh = Problem(problem.edges, problem.rotations, weights, problem.keys)
    assert np.array_equal(other.weights, weights) and other.keys is problem.keys
    assert abs(other.laplacian() - fresh.laplacian()).max() == 0.0


def test_pair_multiplicity_counts_both_directions_and_is_shared():
    """Problem.pair_multiplicity: the most measurements on one node pair, (i, j) and (j, i)
    alike (the laplacian_rounding's k), computed once for a problem and its reweightings."""
    base, _ = random_problem(20, 30, 3, 0.1, 0)
    assert base.pair_multiplicity == 1
    e = np.concatenate([base.edges, base.edges[:2, ::-1], base.edges[:1]])
    R = np.concatenate([base.rotations, np.swapaxes(base.rotations[:2], 1, 2), base.rotations[:1]])
    problem = Problem.from_arrays(e, R, keys=base.keys)
    assert problem.pair_multiplicity == 3
    other = problem.reweighted(np.linspace(1.0, 2.0, problem.m))
    assert other.pair_multiplicity == 3
    assert other._shared["pair multiplicity"] is problem._shared["pair multiplicity"]


def test_reweighted_proof_cores_share_their_analysis():
    """A reweighted problem's proof core has the new weights on its edges and the symbolic
    analysis of the first core (the pendant trees depend on the graph alone): robust
    averaging's inner problems order their core once; a reweighting that makes no pendant
    edge the heaviest has no core."""
    base, _ = random_problem(20, 30, 3, 0.1, 0)
    R = so.random_rotations(2, 3, np.random.default_rng(1))
    problem = Problem.from_arrays(
        np.concatenate([base.edges, [[0, 20], [20, 21]]]),
        np.concatenate([base.rotations, R]),
        np.concatenate([base.weights, [1e8, 1.0]]),
        keys=np.arange(22),
    )
    indices, core = problem.proof_core
    weights = np.linspace(0.5, 2.0, problem.m)
    weights[-2] = 1e9
    other_indices, other = problem.reweighted(weights).proof_core
    assert np.array_equal(indices, other_indices)
    assert other.cholesky_analysis() is core.cholesky_analysis()
    fresh = problem.subproblem(indices)
    inner = np.isin(problem.edges, indices).all(axis=1)
    assert np.array_equal(other.weights, weights[inner]) and other.m == fresh.m
    assert np.array_equal(other.edges, fresh.edges)
    assert problem.reweighted(np.ones(problem.m)).proof_core is None


def test_between_measurements_is_read_factors_as_arrays():
    """The spelling before ``graph.read_factors`` keeps working: edges, rotations, kappa."""
    import gtsam

    from shonan_gtsam.graph import between_measurements, read_factors

    graph = gtsam.NonlinearFactorGraph()
    noise = gtsam.noiseModel.Isotropic.Sigma(3, 0.1)
    graph.add(gtsam.BetweenFactorRot3(0, 1, gtsam.Rot3.Rz(0.1), noise))
    graph.add(gtsam.PriorFactorRot3(0, gtsam.Rot3.Rx(0.2), noise))
    edges, rotations, kappa = between_measurements(graph, anchor=99)
    factors = read_factors(graph, 99)
    assert edges.tolist() == [[0, 1], [99, 0]] and np.allclose(kappa, [100.0, 100.0])
    assert np.array_equal(rotations, factors.measured[:, :3, :3])
    assert np.allclose(rotations[1], gtsam.Rot3.Rx(0.2).matrix())


def test_a_problem_pickles_without_what_is_derived():
    """A problem whose analysis and Laplacian are cached pickles as its fields (the C++
    analysis does not pickle: Dask sends problems to its workers), read-only again."""
    import pickle

    from shonan_gtsam import synthetic

    problem = synthetic.random_graph(30, 60, 0.1, seed=0)[0]
    problem.cholesky_analysis(), problem.laplacian(), problem.proof_core
    copy = pickle.loads(pickle.dumps(problem))
    for name in ("edges", "rotations", "weights", "keys"):
        assert np.array_equal(getattr(copy, name), getattr(problem, name))
        assert not getattr(copy, name).flags.writeable
    assert (copy.laplacian() != problem.laplacian()).nnz == 0
    assert copy.cholesky_analysis().nnz_L == problem.cholesky_analysis().nnz_L
