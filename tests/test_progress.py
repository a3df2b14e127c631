"""Progress records: phases in order, heartbeats from inside long phases, the CLI's lines."""

import re
import subprocess
import sys
import threading

import numpy as np
import pytest

import shonan_gtsam as sg
from conftest import heartbeat_phases, progress_events
from shonan_gtsam import Status, cli, so, synthetic
from shonan_gtsam.result import PhaseRecord


def test_phase_records_in_order():
    records = []
    result = sg.solve(
        "gtsam:pose3example-grid",
        on_phase=records.append,
        on_iteration=records.append,
        progress=records.append,
    )
    assert result.certified
    seen = progress_events(records)
    lm = [k for k, item in enumerate(seen) if item == "lm"]
    assert lm and seen[: lm[0]] == [
        ("solve", "begin"),
        ("setup", "begin"),
        ("setup", "end"),
        ("start", "begin"),
        ("start", "end"),
        ("optimize", "begin"),
    ]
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
    assert phases["optimize", "begin"].detail == "p = 3"
    assert re.match(r"bound \S+, lambda_min >?= \S+$", phases["certificate", "end"].outcome)
    assert phases["solve", "end"].outcome == "CERTIFIED"
    assert phases["solve", "end"].seconds >= phases["certificate", "end"].seconds > 0


def test_components_are_phases():
    rng = np.random.default_rng(0)
    edges = np.array([[0, 1], [1, 2], [2, 0], [3, 4], [4, 5], [5, 3]])
    problem = sg.Problem.from_arrays(edges, so.random_rotations(6, 3, rng))
    records = []
    sg.solve(problem, on_phase=records.append)
    parts = [r.detail for r in records if r.phase == "component" and r.event == "begin"]
    assert parts == ["1 of 2, n = 3", "2 of 2, n = 3"]


def test_heartbeats_from_inside_the_start_and_the_certificate(monkeypatch):
    """The helper thread reports the innermost phase while the solver is busy inside it
    (conftest.heartbeat_phases)."""
    inside = heartbeat_phases(
        monkeypatch, lambda on_phase: sg.solve("gtsam:pose3example-grid", on_phase=on_phase)
    )
    assert {"start", "certificate"} <= inside


def test_an_exception_ends_the_phases_silently():
    records = []
    with pytest.raises(ValueError, match="anchor"):
        sg.solve("gtsam:pose3example-grid", anchor=10**9, on_phase=records.append)
    assert progress_events(records) == [("solve", "begin")]
    assert not [t for t in threading.enumerate() if t.name == "shonan-progress"]


def test_cli_lines_after_a_silence_only():
    """A phase shorter than PROGRESS_INTERVAL_S prints nothing; a longer one prints its
    heartbeat and then its end with the outcome."""
    now = [0.0]
    report = cli._Progress(clock=lambda: now[0])
    printed = []
    report.say = lambda text: (printed.append(text), setattr(report, "last", now[0]))

    def at(t, *fields):
        now[0] = t
        report.phase(PhaseRecord(*fields))

    at(0.1, "rounding", "begin", 0.0, "p = 3")
    at(0.2, "rounding", "end", 0.1, "p = 3")
    at(0.2, "certificate", "begin", 0.0, "p = 3")
    at(0.7, "certificate", "running", 0.5, "p = 3")
    at(1.7, "certificate", "running", 1.5, "p = 3")
    at(1.9, "certificate", "end", 1.7, "p = 3", "bound 1e-07")
    assert printed == ["  certificate p = 3 ... 1.5 s", "  certificate p = 3: 1.7 s, bound 1e-07"]


def test_cli_prints_the_phases_in_order(monkeypatch, capsys):
    """Every record printed (PROGRESS_INTERVAL_S = 0): the phases nest in solve's order."""
    monkeypatch.setattr(cli, "PROGRESS_INTERVAL_S", 0.0)
    assert cli.main(["solve", "gtsam:pose3example-grid"]) == 0
    lines = capsys.readouterr().err.splitlines()
    assert lines[0].startswith("reading ") and lines[0].endswith("pose3example-grid.txt ...")
    assert lines[1].endswith("pose3example-grid.txt: n = 27, m = 44, d = 3")
    shown = [
        line
        for line in lines[2:]
        if not re.search(r" \.\.\. \S+ s$", line) and " LM it " not in line
    ]  # heartbeats and LM steps left out
    expected = [
        "solve SL ...",
        "setup Laplacian and ordering ...",
        "setup Laplacian and ordering: ",
        "start spectral ...",
        "start spectral: ",
        "optimize p = 3 ...",
        "optimize p = 3: ",
        "rounding p = 3 ...",
        "rounding p = 3: ",
        "certificate p = 3 ...",
        "certificate p = 3: ",
        "p=3   LM",
        "solve SL: ",
    ]
    assert len(shown) == len(expected)
    assert all(line.startswith("  " + text) for line, text in zip(shown, expected))
    assert re.search(r"s, bound \S+, lambda_min >?= \S+$", shown[10])
    assert shown[-1].endswith(" s, CERTIFIED")


@pytest.mark.e2e
def test_cli_small_solve_prints_as_before(tmp_path):
    """Below PROGRESS_INTERVAL_S: the reading line, the problem, one line per level."""
    run = subprocess.run(
        [sys.executable, "-m", "shonan_gtsam", "solve", "gtsam:pose3example-grid"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert run.returncode == 0, run.stderr
    lines = run.stderr.splitlines()
    assert lines[0].startswith("reading ") and lines[0].endswith("pose3example-grid.txt ...")
    assert lines[1].endswith("pose3example-grid.txt: n = 27, m = 44, d = 3")
    assert [line.split()[0] for line in lines[2:]] == ["p=3"]


def test_robust_progress_per_inner_problem():
    records = []
    result = sg.robust.solve_robust(
        "gtsam:pose3example-grid", max_iterations=3, progress=records.append
    )
    assert records == list(result.iterations) and len(records) >= 2


def test_a_callback_returning_true_stops_the_solve_with_its_proven_bound():
    """``on_iteration`` returning True after the first LM step: the deadline becomes now,
    the solve ends STOPPED with the best point and a proven bound <= its cost; callbacks
    returning False or None change nothing on a certified problem."""
    problem, _ = synthetic.random_graph(200, 800, 0.2, seed=3)
    steps = []

    def first_only(record):
        steps.append(record)
        return True

    stopped = sg.solve(problem, init="random", seed=1, on_iteration=first_only)
    assert stopped.status is Status.STOPPED and not stopped.certified and len(steps) == 1
    assert stopped.lower_bound <= stopped.cost and np.isfinite(stopped.cost)
    assert stopped.levels[-1].iterations == 1
    plain = sg.solve(problem)
    assert plain.status is Status.CERTIFIED
    quiet = sg.solve(
        problem,
        on_iteration=lambda record: False,
        progress=lambda record: None,
        on_phase=lambda record: None,
    )
    assert quiet.status is Status.CERTIFIED and quiet.cost == plain.cost
    assert (
        sg.solve(problem, on_phase=lambda record: record.phase == "start").status is Status.STOPPED
    )
