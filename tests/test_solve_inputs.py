"""What solve() accepts: any int64 keys, files, factor lists, Pose Values, rotation priors,
and the gauge (anchor=KEY)."""

import gtsam
import numpy as np
import pytest

import shonan_gtsam as sg
from conftest import bundled, random_problem
from shonan_gtsam import Status

#: Every method that runs on a general (non-cycle) graph.
GENERAL_METHODS = [m for m in list(sg.PRESETS) + list(sg.BASELINES) if m != "C-RAveSS"]


def shifted(problem, keys):
    """The same measurements under other keys (keys[index])."""
    return sg.Problem.from_arrays(
        keys[problem.edges], problem.rotations, problem.weights, keys=keys
    )


@pytest.mark.parametrize("method", GENERAL_METHODS)
def test_negative_and_huge_int64_keys_work_on_every_method(method):
    problem, _ = random_problem(n=12, extra=10, d=3, noise=0.05, seed=4)
    reference = sg.solve(problem, method=method)
    for keys in (np.arange(problem.n) - 5, np.arange(problem.n) * 10**17 - 2**62):
        result = sg.solve(shifted(problem, keys), method=method)
        assert list(result.keys) == list(keys)
        assert result.status is reference.status
        assert result.cost == pytest.approx(reference.cost, rel=1e-6)


def test_negative_keys_per_component_and_isolated():
    a, _ = random_problem(n=8, extra=6, d=3, noise=0.05, seed=1)
    b, _ = random_problem(n=6, extra=4, d=3, noise=0.05, seed=2)
    problem = sg.Problem.from_arrays(
        np.vstack([a.edges - 100, b.edges - 50]),
        np.concatenate([a.rotations, b.rotations]),
        keys=np.concatenate([a.keys - 100, b.keys - 50, [-1]]),
    )
    result = sg.solve(problem)
    assert result.certified and list(result.isolated_keys) == [-1]
    assert [list(part.keys) for part in result.components] == [
        list(a.keys - 100),
        list(b.keys - 50),
    ]
    with pytest.raises(ValueError, match="negative"):
        result.values()


def test_anchor_fixes_the_gauge_at_that_key():
    problem, _ = random_problem(n=12, extra=10, d=3, noise=0.05, seed=4)
    free = sg.solve(problem)
    for key in (0, 7):
        result = sg.solve(problem, anchor=key)
        np.testing.assert_allclose(result.rotations[key], np.eye(3), atol=1e-12)
        # the same solution, in the anchor's frame: R_key^T R_i
        expected = np.swapaxes(free.rotations[key], 0, 1) @ free.rotations
        np.testing.assert_allclose(result.rotations, expected, atol=1e-7)
        assert result.cost == pytest.approx(free.cost, rel=1e-9)
        assert result.certified
    with pytest.raises(ValueError, match="anchor 99 is not a key"):
        sg.solve(problem, anchor=99)


def test_solve_takes_a_path_a_name_and_a_parse3dfactors_list():
    path = bundled("pose3example-grid.txt")
    expected = sg.solve(sg.Problem.from_g2o(path)).cost
    assert sg.solve(path).cost == pytest.approx(expected, rel=1e-9)
    assert sg.solve("gtsam:pose3example-grid").cost == pytest.approx(expected, rel=1e-9)
    factors = gtsam.parse3DFactors(path)
    assert isinstance(factors, list)
    assert sg.solve(factors).cost == pytest.approx(expected, rel=1e-6)
    with pytest.raises(TypeError, match="got int"):
        sg.solve(3)
    with pytest.raises(TypeError, match="got list"):
        sg.solve([1, 2])


def test_pose_values_from_readg2o_are_an_init():
    path = bundled("pose3example-grid.txt")
    _, poses = gtsam.readG2o(path, True)
    result = sg.solve(path, init=poses)
    assert result.certified
    rotations = gtsam.Values()
    rotations.insert(0, gtsam.Rot3())
    with pytest.raises(ValueError, match="lack 26 keys"):
        sg.solve(path, init=rotations)
    points = gtsam.Values()
    for key in range(27):
        points.insert(key, gtsam.Point3(0, 0, 0))
    with pytest.raises(ValueError, match="neither a Rot3 nor a Pose3"):
        sg.solve(path, init=points)


def test_rotation_priors_are_world_frame_measurements():
    """BetweenFactorRot3 + PriorFactorRot3: the prior's rotation is met in the world frame
    and the world key stays out of the Values."""
    rng = np.random.default_rng(0)
    truth = [gtsam.Rot3.Expmap(rng.normal(size=3)) for _ in range(6)]
    noise = gtsam.noiseModel.Isotropic.Sigma(3, 0.1)
    graph = gtsam.NonlinearFactorGraph()
    for k in range(5):
        graph.add(gtsam.BetweenFactorRot3(k, k + 1, truth[k].between(truth[k + 1]), noise))
    graph.add(gtsam.BetweenFactorRot3(0, 5, truth[0].between(truth[5]), noise))
    graph.add(gtsam.PriorFactorRot3(2, truth[2], noise))
    problem = sg.Problem.from_graph(graph)
    assert problem.world == 6 and problem.n == 7
    result = sg.solve(graph)
    assert result.certified and result.cost < 1e-20
    values = result.values()
    assert sorted(values.keys()) == list(range(6))
    for k in range(6):
        assert values.atRot3(k).equals(truth[k], 1e-8)
    # 2D: PriorFactorRot2
    graph2 = gtsam.NonlinearFactorGraph()
    model = gtsam.noiseModel.Isotropic.Sigma(1, 0.1)
    graph2.add(gtsam.BetweenFactorRot2(0, 1, gtsam.Rot2(0.5), model))
    graph2.add(gtsam.PriorFactorRot2(0, gtsam.Rot2(1.0), model))
    values2 = sg.solve(graph2).values()
    assert values2.atRot2(1).theta() == pytest.approx(1.5, abs=1e-8)


@pytest.mark.parametrize("method", ["S3", "LM"])
def test_values_init_on_a_graph_with_priors_needs_no_world_key(method):
    """The world key of priors (Problem.world) is the identity by definition: a Values of the
    graph's own keys is a complete start (with no iteration the result is that start)."""
    rng = np.random.default_rng(1)
    truth = [gtsam.Rot3.Expmap(rng.normal(size=3)) for _ in range(6)]
    noise = gtsam.noiseModel.Isotropic.Sigma(3, 0.1)
    graph = gtsam.NonlinearFactorGraph()
    for k in range(5):
        measured = (
            truth[k].between(truth[k + 1]).compose(gtsam.Rot3.Expmap(0.1 * rng.normal(size=3)))
        )
        graph.add(gtsam.BetweenFactorRot3(k, k + 1, measured, noise))
    graph.add(gtsam.PriorFactorRot3(2, truth[2], noise))
    start = gtsam.Values()
    for k in range(6):
        start.insert(k, truth[k])
    assert sg.solve(graph, init=start, method=method).certified
    unmoved = sg.solve(graph, init=start, method=method, max_iterations=0).values()
    for k in range(6):
        assert unmoved.atRot3(k).equals(truth[k], 1e-12)


def test_summary_of_a_disconnected_noiseless_graph():
    """f ~ 0: no absurd relative bound; the components and isolated keys are named."""
    a, _ = random_problem(n=5, extra=3, d=3, noise=0.0, seed=1)
    b, _ = random_problem(n=4, extra=2, d=3, noise=0.0, seed=2)
    problem = sg.Problem.from_arrays(
        np.vstack([a.edges, b.edges + 10]),
        np.concatenate([a.rotations, b.rotations]),
        keys=np.concatenate([a.keys, b.keys + 10, [99]]),
    )
    result = sg.solve(problem)
    summary = result.summary()
    assert "e+" not in summary.split("bound")[1].split(")")[0]
    assert "absolute; f is within it of 0" in summary
    assert (
        "2 connected components solved apart: 5 keys [0, 1, 2, 3, ...] (CERTIFIED), "
        "4 keys [10, 11, 12, 13] (CERTIFIED)"
    ) in summary
    assert "1 isolated keys without measurements [99]" in summary


def test_result_repr_is_short_and_plain():
    result = sg.solve(bundled("pose3example-grid.txt"))
    text = repr(result)
    assert len(text) < 300 and "array" not in text and "np.float64" not in text
    assert text.startswith("Result(method='SL', status=CERTIFIED, cost=82.1111")
    assert result.status is Status.CERTIFIED


def test_solve_takes_solve_options_and_keywords_that_replace_their_fields():
    """``solve(problem, SolveOptions(...), **fields)``: the keywords replace the options'
    fields; an unknown keyword is a TypeError naming the options, a bad value a ValueError
    from SolveOptions.validate, before any work."""
    problem = sg.Problem.from_g2o(bundled("pose3example-grid.txt"))
    options = sg.SolveOptions(method="SA", p_max=6)
    by_options = sg.solve(problem, options)
    assert by_options.method == "SA" and by_options.levels[0].p == 5
    assert sg.solve(problem, options, method="SL").levels[0].p == 3
    assert sg.solve(problem, method="SA", p_max=6).cost == by_options.cost
    with pytest.raises(TypeError, match="unexpected keyword argument.*max_sweeps"):
        sg.solve(problem, max_sweeps=3)
    with pytest.raises(TypeError, match="takes a SolveOptions"):
        sg.solve(problem, {"method": "SA"})
    with pytest.raises(ValueError, match="rtol and atol must be finite"):
        sg.SolveOptions(rtol=-1.0).validate()


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("eigensolver", "x", r"eigensolver must be one of \['auto', 'direct', 'iterative'\]"),
        ("linear_solver", "y", r"linear_solver must be one of \['auto', 'cholesky'"),
        ("backend", "z", r"backend must be one of \['native', 'gtsam'\], got 'z'"),
        ("karcher", -1, r"karcher must be None or a finite weight >= 0, got -1"),
        ("init", "bogus", r"init must be one of \('spectral', 'chordal', 'random'\)"),
        ("eigenpair", "yes", r"eigenpair must be None, True or False, got 'yes'"),
        ("seed", "a", r"seed must be an integer >= 0, got 'a'"),
    ],
)
def test_solve_options_check_every_choice(field, value, message):
    """SolveOptions.validate refuses a value outside a field's choices (each imported from
    the module that defines it), and RobustOptions.validate the same in ``inner``."""
    with pytest.raises(ValueError, match=message):
        sg.SolveOptions(**{field: value}).validate()
    if field not in ("init", "seed", "eigenpair"):  # not inner options (NOT_INNER)
        with pytest.raises(ValueError, match=message):
            sg.RobustOptions(inner=sg.SolveOptions(**{field: value})).validate()
