"""solve_poses as solve for a user who waits: its phases (on_phase, PhaseRecord), levels and LM
steps as they happen, a time limit that limits (TIME_LIMIT with the best rounded poses and a
proven bound), and ``shonan solve --poses`` printing its levels live."""

import math
import time

import numpy as np
import pytest

from conftest import heartbeat_phases, local, progress_events
from shonan_gtsam import Status, cli, eigen, factorization, poses, so, synthetic
from shonan_gtsam.lm import LMSettings
from shonan_gtsam.poses import PoseProblem, optimize_level, solve_poses, tree_translations
from shonan_gtsam.result import IterationRecord, LevelRecord, PhaseRecord

#: Seconds a limited run may overrun its limit here: the measured overruns are below 0.05 s
#: on this size (docs/api.md, solve_poses), with room for a loaded machine.
OVERRUN = 1.0


def test_phase_records_in_order():
    records = []
    result = solve_poses(
        local("sesync:smallGrid3D"),
        on_phase=records.append,
        on_iteration=records.append,
        progress=records.append,
    )
    assert result.certified and result.p == 3
    seen = progress_events(records)
    lm = [k for k, item in enumerate(seen) if item == "lm"]
    assert lm and seen[: lm[0]] == [
        ("solve", "begin"),
        ("start", "begin"),
        ("start", "end"),
        ("setup", "begin"),
        ("setup", "end"),
        ("optimize", "begin"),
    ]
    assert seen[lm[0] : lm[-1] + 1] == ["lm"] * len(lm) == ["lm"] * result.levels[0].iterations
    assert seen[lm[-1] + 1 :] == [
        ("optimize", "end"),
        ("rounding", "begin"),
        ("rounding", "end"),
        ("certificate", "begin"),
        ("certificate", "end"),
        "level",
        ("solve", "end"),
    ]
    phases = {(r.phase, r.event): r for r in records if isinstance(r, PhaseRecord)}
    assert phases["solve", "begin"].detail == "poses"
    assert phases["optimize", "begin"].detail == phases["certificate", "end"].detail == "p = 3"
    assert phases["certificate", "end"].outcome.startswith("bound ")
    assert "lambda_min >= " in phases["certificate", "end"].outcome
    assert phases["solve", "end"].outcome == "CERTIFIED"
    steps = [r for r in records if isinstance(r, IterationRecord)]
    assert steps[-1].cost == pytest.approx(result.levels[0].cost, rel=1e-9)  # F, not 0.5 F
    assert [r for r in records if isinstance(r, LevelRecord)] == list(result.levels)


def test_escape_is_a_phase_between_levels():
    """A noisy graph that climbs to p = 3: each level's record, and the escape between."""
    graph = synthetic.slam_pose_graph(200, 2, sigma=0.5, sigma_t=0.5, seed=0)[0]
    records = []
    result = solve_poses(graph, on_phase=records.append, progress=records.append)
    assert result.p == 3 and [level.p for level in result.levels] == [2, 3]
    seen = progress_events(records)
    escapes = [r for r in records if isinstance(r, PhaseRecord) and r.phase == "escape"]
    assert [(r.event, r.detail) for r in escapes] == [
        ("begin", "p = 2 -> 3"),
        ("end", "p = 2 -> 3"),
    ]
    first = seen.index(("escape", "begin"))
    assert seen[first - 1] == ("certificate", "end")
    assert seen[first + 1 : first + 4] == [("escape", "end"), "level", ("optimize", "begin")]
    assert seen.count("level") == 2 and result.levels[0].seconds_escape > 0


def test_heartbeats_from_inside_the_start_and_the_certificate(monkeypatch):
    """The helper thread reports the innermost phase while the solver is busy in it
    (conftest.heartbeat_phases), for the pose solver as test_progress.py's for rotations."""
    inside = heartbeat_phases(
        monkeypatch, lambda on_phase: solve_poses(local("sesync:tinyGrid3D"), on_phase=on_phase)
    )
    assert {"start", "certificate"} <= inside


# ---------------------------------------------------------------------------- time limits
@pytest.fixture(scope="module")
def graph():
    """A 3000-pose 3D graph (certified at p = 3 in about 0.5 s) and its certified solve."""
    problem = synthetic.slam_pose_graph(3000, 3, seed=2)[0]
    began = time.perf_counter()
    reference = solve_poses(problem)
    assert reference.certified
    return problem, reference, time.perf_counter() - began


def assert_valid_time_limit_result(result, problem, reference):
    assert result.status is Status.TIME_LIMIT and not result.certified
    R, t = result.rotations, result.translations
    assert np.all(np.isfinite(R)) and np.all(np.isfinite(t))
    np.testing.assert_allclose(
        np.swapaxes(R, 1, 2) @ R, np.broadcast_to(np.eye(3), R.shape), atol=1e-9
    )
    assert np.all(np.linalg.det(R) > 0)
    np.testing.assert_allclose(R[problem.frame], np.eye(3), atol=1e-12)
    assert result.cost == pytest.approx(problem.cost(R, t), rel=1e-9)
    assert 0.0 <= result.lower_bound <= reference.lower_bound * (1 + 1e-12) + 1e-9
    assert result.lower_bound <= reference.cost <= result.cost * (1 + 1e-9)
    assert result.levels and result.levels[0].p == 3


def test_time_limit_zero_returns_the_chained_start_at_once(graph):
    """Nothing that cannot poll the deadline is built: no translation factor, no ordering,
    no M; the start is the spanning-tree chaining of rotations and translations."""
    problem, reference, _ = graph
    fresh = PoseProblem.from_arrays(
        problem.edges, problem.rotations, problem.translations, problem.kappa, problem.tau
    )
    began = time.perf_counter()
    result = solve_poses(fresh, time_limit=0)
    assert time.perf_counter() - began <= OVERRUN
    assert_valid_time_limit_result(result, fresh, reference)
    assert result.lower_bound == 0.0 and result.levels[0].iterations == 0
    assert math.isnan(result.levels[0].lambda_lower)
    for built in ("translation_factor", "analysis", "_assembly", "_level"):
        assert built not in fresh.__dict__, built


def test_a_small_time_limit_stops_with_the_best_poses_so_far(graph):
    problem, reference, seconds = graph
    limit = min(0.1, 0.2 * seconds)
    began = time.perf_counter()
    result = solve_poses(problem, time_limit=limit)
    assert time.perf_counter() - began <= limit + OVERRUN
    assert_valid_time_limit_result(result, problem, reference)
    assert result.cost < solve_poses(problem, time_limit=0).cost  # better than the chaining


def test_the_cli_reports_a_time_limit(capsys):
    status = cli.main(["solve", str(local("sesync:smallGrid3D")), "--poses", "--time-limit", "0"])
    out, err = capsys.readouterr()
    assert status == cli.NOT_CERTIFIED
    assert out.startswith("poses: time limit reached; F = ")
    assert " p=3 " in err and " LM   0 it " in err


def test_lm_starts_no_step_it_predicts_past_its_deadline(graph):
    """The level's linearization and solve run in C++ without a deadline: LM does not start
    one that its prediction (here a pace of 1 s per flop) ends past the deadline."""
    problem, _, _ = graph
    R = poses.start_rotations(problem)
    Q, t = so.embed(R, 3), poses.optimal_translations(problem, R)
    settings = LMSettings(deadline=time.perf_counter() + 60.0, relative_tol=1e-5)
    pace = poses._Pace()
    pace.per_flop = 1.0
    began = time.perf_counter()
    (Q1, t1), iterations, stopped = optimize_level(problem, Q, t, settings, pace=pace)
    assert time.perf_counter() - began < 1.0
    assert stopped and iterations == 0
    np.testing.assert_array_equal(Q1, Q)
    np.testing.assert_array_equal(t1, t)
    settings.deadline = math.inf
    (Q2, t2), iterations, stopped = optimize_level(problem, Q, t, settings, pace=pace)
    assert not stopped and iterations > 0
    assert problem.cost(Q2[:, :, :3], t2) < problem.cost(R, t)


def test_the_certificate_eigenpair_stops_at_the_deadline_scope():
    """eigen.shift_invert_eigs: the certificate's Lanczos ends with the enclosing
    deadline scope, as its factorizations do; outside one it runs to convergence."""
    problem = synthetic.slam_pose_graph(300, 2, seed=1)[0]
    L = problem.rotation_problem.laplacian()
    sigma = -1e-3
    shifted, factor = eigen.factor_shifted(L, sigma)
    values, _, converged = eigen.shift_invert_eigs(L, factor, sigma, 1)
    assert converged
    with factorization.deadline_scope(time.perf_counter()):
        _, _, converged = eigen.shift_invert_eigs(L, factor, sigma, 1)
    assert not converged


def test_tree_translations_are_exact_for_exact_measurements():
    rng = np.random.default_rng(4)
    n, d = 60, 3
    R = so.random_rotations(n, d, rng)
    t = rng.standard_normal((n, d))
    edges = np.array([(k, k + 1) for k in range(n - 1)] + [(0, 30), (12, 45), (59, 7)])
    i, j = edges.T
    problem = PoseProblem.from_arrays(
        edges,
        np.swapaxes(R[i], 1, 2) @ R[j],
        np.einsum("mba,mb->ma", R[i], t[j] - t[i]),
        np.ones(len(edges)),
        np.ones(len(edges)),
    )
    chained = tree_translations(problem, R)
    np.testing.assert_allclose(chained, t - t[0], atol=1e-10)
    assert problem.cost(R, chained) == pytest.approx(0.0, abs=1e-18)


# ---------------------------------------------------------------------------- the CLI
def test_cli_poses_prints_each_level_while_it_runs(monkeypatch, capsys):
    """The level lines reach stderr before solve_poses returns (not after it, as before)."""
    lines, running = [], [False]
    say = cli._Progress.say

    def recording_say(self, text):
        lines.append((text, running[0]))
        say(self, text)

    real = poses.solve_poses

    def watched(*args, **kwargs):
        running[0] = True
        try:
            return real(*args, **kwargs)
        finally:
            running[0] = False

    monkeypatch.setattr(cli._Progress, "say", recording_say)
    monkeypatch.setattr(poses, "solve_poses", watched)
    status = cli.main(["solve", str(local("sesync:smallGrid3D")), "--poses"])
    _, err = capsys.readouterr()
    assert status == cli.CERTIFIED
    levels = [(text, live) for text, live in lines if text.lstrip().startswith("p=")]
    assert levels and all(live for _, live in levels)
    assert "p=3 " in levels[0][0] and "F(S,t)=" in levels[0][0] and levels[0][0] in err
