"""``posegraph`` suite: the whole call ``solve_poses(path)`` against SE-Sync and GTSAM's LM on
the SE-Sync graphs (see :mod:`shonan_bench`)."""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import time
from statistics import median

import gtsam
import numpy as np

from shonan_gtsam import datasets
from shonan_gtsam.poses import PoseProblem, solve_poses

#: The SE-Sync graphs the posegraph suite looks for, 3D then 2D (rim is not in the registry:
#: it runs when a copy is added there).
POSEGRAPH_DATASETS = [
    "tinyGrid3D",
    "smallGrid3D",
    "parking-garage",
    "sphere2500",
    "sphere_bignoise_vertex3",
    "torus3D",
    "cubicle",
    "rim",
    "intel",
    "MIT",
    "manhattan",
    "city10000",
]

#: SE-Sync's construction takes seconds under OpenMP's default threads on a shared machine:
#: one thread each, as ../shared/peers/run.py runs it.
ONE_THREAD = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
SESYNC_TIMEOUT = 600.0
SESYNC_RUNS = {"sesync": [], "sesync_tight": ["--tight"]}


def sesync_binary(option: str | None = None) -> tuple[str | None, str]:
    """(path of the ``sesync_rot`` binary or None, note): ``option`` (``--sesync``), else
    ``$SHONAN_SESYNC``; None with the reason when neither names an executable."""
    given = option or os.environ.get("SHONAN_SESYNC")
    if not given:
        return None, (
            "SE-Sync columns skipped: no sesync_rot binary (--sesync PATH or SHONAN_SESYNC)"
        )
    found = shutil.which(given)
    if found is None:
        return None, f"SE-Sync columns skipped: {given!r} is not an executable file"
    return found, f"SE-Sync: {found} --threads 1 (OMP/MKL/OpenBLAS 1 thread)"


def parse_sesync(stdout: str) -> dict:
    """The key=value pairs of the last ``SESYNC_RESULT`` line (numbers as float, ``status``
    as text); ValueError when there is none."""
    lines = [line for line in stdout.splitlines() if line.startswith("SESYNC_RESULT")]
    if not lines:
        raise ValueError(f"no SESYNC_RESULT line in {stdout[-300:]!r}")
    pairs = dict(token.split("=", 1) for token in lines[-1].split()[1:])
    return {key: value if key == "status" else float(value) for key, value in pairs.items()}


def run_sesync(binary: str, path: str, options=()) -> dict:
    """One ``sesync_rot path --threads 1 [options]`` run: its SESYNC_RESULT, ``seconds`` =
    its t_total (read + construction + solve, process start excluded), ``F`` = Fxhat."""
    command = [binary, path, "--threads", "1", *options]
    run = subprocess.run(
        command,
        capture_output=True,
        text=True,
        timeout=SESYNC_TIMEOUT,
        env=dict(os.environ, **ONE_THREAD),
    )
    if run.returncode != 0:
        raise RuntimeError(f"rc={run.returncode}: {(run.stderr or run.stdout).strip()[-200:]}")
    result = parse_sesync(run.stdout)
    return dict(result, seconds=result["t_total"], F=result["Fxhat"])


def run_ours(path: str) -> dict:
    """The whole call ``solve_poses(path)`` timed: F, proven bound, status."""
    start = time.perf_counter()
    result = solve_poses(path)
    return dict(
        seconds=time.perf_counter() - start,
        F=result.cost,
        status=result.status.name,
        gap=result.relative_suboptimality,
        result=result,
    )


def anchored(graph: gtsam.NonlinearFactorGraph, d: int) -> gtsam.NonlinearFactorGraph:
    """``graph`` plus a prior fixing its smallest key at the identity (sigma 1e-3)."""
    prior = gtsam.PriorFactorPose3 if d == 3 else gtsam.PriorFactorPose2
    identity = gtsam.Pose3() if d == 3 else gtsam.Pose2()
    out = gtsam.NonlinearFactorGraph(graph)
    out.add(prior(min(graph.keys()), identity, gtsam.noiseModel.Isotropic.Sigma(3 * (d - 1), 1e-3)))
    return out


def chordal(graph: gtsam.NonlinearFactorGraph, d: int, path: str) -> tuple[gtsam.Values, str]:
    """(GTSAM's chordal initialization, note): InitializePose3 in 3D, LAGO in 2D. LAGO takes
    diagonal noise models only: on a file with full information matrices it runs on the
    same edges with unit noise (``gtsam.load2D(path, Unit(3))``), noted."""
    if d == 3:
        return gtsam.InitializePose3.initialize(graph), ""
    try:
        return gtsam.lago.initialize(graph), ""
    except (RuntimeError, ValueError) as error:
        if "noise model" not in str(error):
            raise
    unit, _ = gtsam.load2D(
        path, gtsam.noiseModel.Unit.Create(3), noiseFormat=gtsam.NoiseFormat.NoiseFormatG2O
    )
    return gtsam.lago.initialize(anchored(unit, 2)), "LAGO on unit noise (full information)"


def gtsam_lm(graph: gtsam.NonlinearFactorGraph, initial: gtsam.Values) -> dict:
    """GTSAM's LM (default parameters but error tolerances 1e-10) timed; costs are
    graph.error, GTSAM's 0.5 sum ||whitened error||^2."""
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(1e-10)
    params.setAbsoluteErrorTol(1e-10)
    start = time.perf_counter()
    optimizer = gtsam.LevenbergMarquardtOptimizer(graph, initial, params)
    values = optimizer.optimize()
    return dict(
        values=values,
        cost=graph.error(values),
        iterations=optimizer.iterations(),
        seconds_lm=time.perf_counter() - start,
    )


def run_gtsam(path: str, d: int) -> dict:
    """GTSAM timed as read (``gtsam.readG2o``) + chordal init + LM on the file's own
    information with a prior on the first key; ``error`` is GTSAM's at the result, without
    the prior."""
    start = time.perf_counter()
    graph, _ = gtsam.readG2o(path, d == 3)
    full = anchored(graph, d)
    initial, note = chordal(full, d, path)
    lm = gtsam_lm(full, initial)
    return dict(
        seconds=time.perf_counter() - start,
        values=lm["values"],
        error=graph.error(lm["values"]),
        iterations=lm["iterations"],
        note=note,
    )


def pose_arrays(values: gtsam.Values, d: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(keys, R (n, d, d), t (n, d)) of the Pose3 / Pose2 values, in key order."""
    keys = np.sort(np.array(values.keys(), dtype=np.uint64)).astype(np.int64)
    if d == 3:
        rows = gtsam.utilities.extractPose3(values)  # [R row-major, t] per pose (GTSAM 4.3)
        return keys, rows[:, :9].reshape(-1, 3, 3), rows[:, 9:]
    x, y, theta = gtsam.utilities.extractPose2(values).T
    c, s = np.cos(theta), np.sin(theta)
    return keys, np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], 1), np.c_[x, y]


def objective(problem: PoseProblem, values: gtsam.Values) -> float:
    """SE-Sync's F (``PoseProblem.cost``) at GTSAM's poses."""
    keys, R, t = pose_arrays(values, problem.d)
    if not np.array_equal(keys, problem.keys):
        raise ValueError("GTSAM's result and the problem have different keys")
    return problem.cost(R, t)


def gtsam_from(path: str, d: int, values: gtsam.Values) -> float:
    """GTSAM's error (no prior) after its LM (:func:`gtsam_lm`) on the file's own information
    from ``values``: where our certified poses lead GTSAM's own objective (nan where LM
    raises)."""
    graph, _ = gtsam.readG2o(path, d == 3)
    try:
        return graph.error(gtsam_lm(anchored(graph, d), values)["values"])
    except (RuntimeError, ValueError):
        return math.nan


def bench_graph(path: str, sesync: str | None, repeats: int) -> dict:
    """name -> list of runs (or the error text) of each method on one file, the methods
    alternating within each repeat; F at GTSAM's last result, GTSAM's error from ours."""
    problem = PoseProblem.from_g2o(path)
    methods = {"ours": lambda: run_ours(path), "gtsam": lambda: run_gtsam(path, problem.d)}
    if sesync is not None:
        methods.update(
            {
                name: (lambda o=options: run_sesync(sesync, path, o))
                for name, options in SESYNC_RUNS.items()
            }
        )
    runs = {name: [] for name in methods}
    for _ in range(repeats):
        for name, method in methods.items():
            if isinstance(runs[name], list):
                try:
                    runs[name].append(method())
                except (RuntimeError, ValueError, subprocess.TimeoutExpired) as error:
                    runs[name] = " ".join(str(error).split())[:200]
    if isinstance(runs["gtsam"], list):
        runs["gtsam"][-1]["F"] = objective(problem, runs["gtsam"][-1]["values"])
    if isinstance(runs["ours"], list):
        ours = runs["ours"][-1]
        ours["gtsam_error"] = gtsam_from(path, problem.d, ours.pop("result").values())
    return dict(n=problem.n, m=problem.m, runs=runs)


def summary(runs) -> dict | str:
    """The last run of a method with ``seconds`` replaced by the median, or the error."""
    if isinstance(runs, str):
        return runs
    return dict(runs[-1], seconds=median(run["seconds"] for run in runs))


def bench_posegraph(
    names=POSEGRAPH_DATASETS, *, repeats: int = 3, sesync: str | None = None
) -> dict:
    """name -> bench_graph's row with the methods summarized, for each dataset found
    locally; prints the table (:func:`print_posegraph`)."""
    binary, note = sesync_binary(sesync)
    rows, notes = {}, [note]
    for name in names:
        try:
            path = str(datasets.load(datasets.qualified_name(name), download=False))
        except FileNotFoundError:
            notes.append(f"{name}: not found locally (SHONAN_GTSAM_DATA), skipped")
            continue
        row = bench_graph(path, binary, repeats)
        rows[name] = dict(row, **{key: summary(runs) for key, runs in row.pop("runs").items()})
    print_posegraph(rows, notes, repeats)
    return rows


COLUMNS = [
    "graph",
    "n",
    "m",
    "ours s",
    "SE-Sync s",
    "SE-Sync --tight s",
    "GTSAM s",
    "ours/SE-Sync",
    "ours/SE-Sync --tight",
    "ours/GTSAM",
    "F ours",
    "F SE-Sync",
    "F SE-Sync --tight",
    "F GTSAM",
    "GTSAM error",
    "GTSAM error from ours",
    "status",
    "proven rel. gap",
]


def _get(row: dict, method: str, key: str, spec: str) -> str:
    value = row.get(method)
    if isinstance(value, str):
        return "failed"
    return "" if value is None else format(value[key], spec)


def _ratio(row: dict, method: str) -> str:
    ours, other = row["ours"], row.get(method)
    both = isinstance(ours, dict) and isinstance(other, dict)
    return f"{ours['seconds'] / other['seconds']:.2f}" if both else ""


def table_row(name: str, row: dict) -> str:
    """One Markdown row of :data:`COLUMNS`."""
    cells = [
        name,
        str(row["n"]),
        str(row["m"]),
        *(
            _get(row, method, "seconds", ".3f")
            for method in ("ours", "sesync", "sesync_tight", "gtsam")
        ),
        *(_ratio(row, method) for method in ("sesync", "sesync_tight", "gtsam")),
        *(_get(row, method, "F", ".10g") for method in ("ours", "sesync", "sesync_tight", "gtsam")),
        _get(row, "gtsam", "error", ".10g"),
        _get(row, "ours", "gtsam_error", ".10g"),
        _get(row, "ours", "status", ""),
        _get(row, "ours", "gap", ".1e"),
    ]
    return "| " + " | ".join(cells) + " |"


def row_notes(name: str, row: dict) -> list[str]:
    """The failures, SE-Sync statuses other than GlobalOpt and GTSAM's LM iterations."""
    notes = [
        f"{name}: {method} failed: {value}"
        for method, value in row.items()
        if isinstance(value, str)
    ]
    notes += [
        f"{name}: SE-Sync{' --tight' if method == 'sesync_tight' else ''} status "
        f"{row[method]['status']}"
        for method in SESYNC_RUNS
        if isinstance(row.get(method), dict) and row[method]["status"] != "GlobalOpt"
    ]
    if isinstance(row.get("gtsam"), dict):
        gtsam_run = row["gtsam"]
        notes.append(
            f"{name}: GTSAM LM iterations {gtsam_run['iterations']}"
            + (f", {gtsam_run['note']}" if gtsam_run["note"] else "")
        )
    return notes


def print_posegraph(rows: dict, notes: list[str], repeats: int) -> None:
    """The Markdown table (times: median of ``repeats``) and the notes."""
    print(
        f"posegraph: whole call, median of {repeats} (methods alternating); F = SE-Sync's "
        "objective; GTSAM = readG2o + chordal init + LM, its error 0.5 sum ||e||^2\n"
    )
    print("| " + " | ".join(COLUMNS) + " |")
    print("|" + "---|" * len(COLUMNS))
    for name, row in rows.items():
        print(table_row(name, row))
    print()
    for line in notes + [line for name, row in rows.items() for line in row_notes(name, row)]:
        print(f"- {line}")
