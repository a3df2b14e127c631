"""``shonan bench paper``: the papers' tables regenerated, side by side with the published values
and GTSAM 4.3's ``ShonanAveraging3``, as Markdown (and CSV) with figures.

Usage: ``shonan bench paper [--out report.md] [--csv DIR] [--figures DIR] [--workers N |
--scheduler ADDR] [--seeds K] [--quick] [--bd-time-limit S]``.

What runs (the protocols of :mod:`shonan_bench.paper`):

- Shonan Table 1: SA from a Haar-random point of SO(5)^n (seed 0) on each SLAM graph found
  locally (``SHONAN_GTSAM_DATA``), read as the paper did (:func:`paper.table1_problem`), and
  GTSAM's ``run(initial, 5, 30)`` from a random start.
- Shonan Table 2 and RAveSS Table 2: SA, LM, BD (``--bd-time-limit``), C-RAveSS and GTSAM on
  the seeded cycle graphs (5 seeds per row by default, as the Shonan paper averaged).
- Shonan App. C (Tables 4-7) protocol: SA, SL, S3, S4, S5, SK and GTSAM from 10 random starts
  on smallGrid3D and parking-garage (SK on smallGrid3D only: on parking-garage one SK run
  did not converge at p = 5 within 200 LM iterations, 118 s).
- RAveSS Table 1: our default solve (SL, spectral) and GTSAM's ``run(3, 30)`` (FAST-Sync) on
  the unit-weight graphs, f* in both readings of the quaternions.

Every trial is independent and seeded; ``--workers N`` runs them on a Dask ``LocalCluster`` of N
processes and ``--scheduler ADDR`` on an existing cluster (the ``dask`` extra), with results
identical to the serial run (timings aside). Our time and GTSAM's are measured in the same
process, one after the other, so their ratio is meaningful even when the absolute times are
not; ours is ``solve()`` (our certificate included), GTSAM's its ``run()`` (its own eigenvalue
test included), both after the problem is built. ``--quick`` runs a small subset (smoke test).
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import datetime
import logging
import math
import os
import platform
import subprocess
import sys
import time
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path

import numpy as np
import scipy

from shonan_gtsam import __version__, datasets
from shonan_gtsam.certificate import certify_rotations
from shonan_gtsam.methods import PRESETS, solve
from shonan_gtsam.problem import Problem

from . import paper
from .gtsam_peer import gtsam_from_problem

#: Table 1's graphs, in the paper's row order.
TABLE1_DATASETS = ["smallGrid3D", "sphere2500", "torus3D", "parking-garage", "cubicle"]
#: App. C protocol: graph -> methods (module docstring for SK).
APPENDIX_C = {
    "smallGrid3D": ["SA", "SL", "S3", "S4", "S5", "SK", paper.GTSAM],
    "parking-garage": ["SA", "SL", "S3", "S4", "S5", paper.GTSAM],
}
TABLE2_METHODS = ["SA", "LM", "BD", "C-RAveSS", paper.GTSAM]
#: "On par" in App. C's claim "SL is always either on par or much faster than SA": SL's
#: mean time at most this many times SA's.
ON_PAR = 1.25
#: |lambda_0| "at machine precision" (RAveSS Table 2 prints 1e-15, its solver's tolerance).
MACHINE_LAMBDA = 1e-12
#: How GTSAM's lambda_min is checked (report notes).
CHECKED = (
    "the Rayleigh quotient of our certificate's eigenvector there, "
    "`paper.lifted_lambda`; below −1e-4 it proves that GTSAM's own eigenvalue test "
    "passed a point that is not optimal"
)
#: Half a unit of the last printed digit: Shonan Table 1 prints 4 significant digits,
#: RAveSS Table 1 three decimals.
SHONAN_DIGITS, RAVESS_DECIMALS = 4, 3


@dataclass
class Settings:
    """What to run: rows, seeds and BD's time limit (full run or ``--quick``)."""

    table1: list = field(default_factory=lambda: list(TABLE1_DATASETS))
    table2: list = field(default_factory=lambda: list(paper.SHONAN_TABLE2))
    table2_seeds: int = 5
    appendix_c: dict = field(default_factory=lambda: dict(APPENDIX_C))
    appendix_c_seeds: int = 10
    ravess1: list = field(default_factory=lambda: list(paper.RAVESS_TABLE1))
    bd_time_limit: float = 10.0

    @classmethod
    def quick(cls) -> Settings:
        return cls(
            table1=["smallGrid3D"],
            table2=[(20, 0.2), (20, 0.5), (50, 0.5)],
            table2_seeds=2,
            appendix_c={"smallGrid3D": ["SA", "SL", "S3", paper.GTSAM]},
            appendix_c_seeds=3,
            ravess1=["smallGrid3D"],
            bd_time_limit=0.5,
        )


# ---------------------------------------------------------------------------- parallel map
@contextlib.contextmanager
def parallel_map(workers: int | None = None, scheduler: str | None = None):
    """``map`` for the trials: the builtin, or a Dask client's map (``LocalCluster`` of
    ``workers`` single-threaded processes, or the cluster at ``scheduler``) that returns the
    results in input order. Either prints its progress on stderr (:class:`_Progress`). Dask's
    own logging is silenced: a failing trial raises from ``gather`` with its traceback, and
    what Dask alone would log are shutdown races (a worker's heartbeat reaching a scheduler
    that has just closed, seen under load) that say nothing about the results."""
    if workers is None and scheduler is None:

        def serial(function, items):
            progress = _Progress(function, items := list(items))
            return [progress.done(function(item)) for item in items]

        yield serial
        return
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError as error:  # pragma: no cover - depends on the environment
        raise ImportError(
            "--workers/--scheduler need Dask: pip install 'dask[distributed]' "
            "(or `pip install '.[dask]'` in a clone)"
        ) from error
    with contextlib.ExitStack() as stack:
        if scheduler is not None:
            client = stack.enter_context(Client(scheduler))
        else:
            cluster = stack.enter_context(
                LocalCluster(
                    n_workers=workers,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=None,
                    silence_logs=logging.CRITICAL,
                )
            )
            client = stack.enter_context(Client(cluster))

        def distributed(function, items):
            items = list(items)
            progress = _Progress(function, items)
            futures = client.map(function, items, pure=False)
            for future in as_completed(futures):
                progress.done(future)
            return client.gather(futures)

        yield distributed


class _Progress:
    """'shonan bench paper: <function> k/N done, t s' on stderr, at most every
    PROGRESS_INTERVAL_S seconds and when the last item is done."""

    def __init__(self, function, items):
        self.label = getattr(function, "__name__", "trials")
        self.total, self.count = len(items), 0
        self.start = self.last = time.perf_counter()

    def done(self, value):
        self.count += 1
        now = time.perf_counter()
        if self.count == self.total or now - self.last >= PROGRESS_INTERVAL_S:
            self.last = now
            print(
                f"shonan bench paper: {self.label} {self.count}/{self.total} done, "
                f"{now - self.start:.0f} s",
                file=sys.stderr,
                flush=True,
            )
        return value


#: Seconds between two progress lines.
PROGRESS_INTERVAL_S = 10.0


def report_missing(names) -> None:
    """Say on stderr, before any run, which datasets are not found and where to get them."""
    if not names:
        return
    lines = [
        f"shonan bench paper: {len(names)} datasets not found locally; their rows are "
        f"skipped (put them in a directory named by {datasets.ENV_VAR}; "
        "`shonan datasets` lists every file):"
    ]
    registry = datasets.registry()
    for name in names:
        lines.append(f"  {name}: {registry[name].get('source') or 'no public source known'}")
    print("\n".join(lines), file=sys.stderr, flush=True)


# ---------------------------------------------------------------------------- runs
def local_file(name: str):
    """The local file of a dataset, or None (nothing is downloaded)."""
    try:
        return datasets.load(datasets.qualified_name(name), download=False)
    except FileNotFoundError:
        return None


def table1_run(name: str) -> dict:
    """Shonan Table 1 on one graph: ours (SA, random, seed 0) and GTSAM from random_start(0)."""
    problem = paper.table1_problem(local_file(name))
    ours = solve(problem, method="SA", init="random", seed=0, eigenpair=True)
    gtsam_result, gtsam_lambda, gtsam_seconds, _, gtsam_checked = paper.run_gtsam(
        problem, paper.random_start(problem.n, 0)
    )
    return dict(
        name=name,
        n=problem.n,
        m=problem.m,
        d=problem.d,
        ours=ours,
        gtsam=gtsam_result,
        gtsam_lambda=gtsam_lambda,
        gtsam_checked=gtsam_checked,
        gtsam_seconds=gtsam_seconds,
    )


def ravess1_run(name: str) -> dict:
    """RAveSS Table 1 on one graph: our default solve, our RAveSS (primal-dual) and GTSAM's
    run(3, 30) (FAST-Sync)."""
    problem, norms = paper.ravess_problem(local_file(name))
    ours = solve(problem)
    ravess = solve(problem, method="RAveSS", time_limit=60.0)  # the protocol's cap
    shonan = gtsam_from_problem(problem)
    start = time.perf_counter()
    values, gtsam_lambda = shonan.run(problem.d, 30)
    gtsam_seconds = time.perf_counter() - start
    R = np.array([values.atRot3(k).matrix() for k in range(problem.n)])
    return dict(
        name=name,
        n=problem.n,
        m=problem.m,
        ours=ours,
        ravess=ravess,
        ravess_delta=paper.ravess_objective(problem, ours.rotations)
        - paper.ravess_objective(problem, ravess.rotations),
        printed=paper.ravess_objective(problem, ours.rotations, norms),
        renormalized=paper.ravess_objective(problem, ours.rotations),
        gtsam=paper.ravess_objective(problem, R),
        gtsam_lambda=float(gtsam_lambda),
        gtsam_certified=certify_rotations(problem, R, paper.GTSAM).certified,
        gtsam_seconds=gtsam_seconds,
    )


def appendix_c_run(name: str, methods, seeds: int, map) -> list:
    """App. C's protocol on one graph, against the certified optimum of our default solve."""
    problem = paper.table1_problem(local_file(name))
    optimum = solve(problem).cost
    return paper.dataset_trials(name, problem, range(seeds), methods, optimum=optimum, map=map)


def run_all(settings: Settings, map) -> dict:
    """Every table's runs (datasets not found locally are listed as missing)."""
    present = {
        name
        for name in {*settings.table1, *settings.appendix_c, *settings.ravess1}
        if local_file(name) is not None
    }
    report_missing(sorted({*settings.table1, *settings.appendix_c, *settings.ravess1} - present))
    table1 = [n for n in settings.table1 if n in present]
    ravess1 = [n for n in settings.ravess1 if n in present]
    configs = [
        (n, sigma, seed) for n, sigma in settings.table2 for seed in range(settings.table2_seeds)
    ]
    return dict(
        table1=list(map(table1_run, table1)),
        table2=paper.run_trials(
            configs, TABLE2_METHODS, time_limit=settings.bd_time_limit, map=map
        ),
        appendix_c={
            name: appendix_c_run(name, methods, settings.appendix_c_seeds, map)
            for name, methods in settings.appendix_c.items()
            if name in present
        },
        ravess1=list(map(ravess1_run, ravess1)),
        missing=sorted({*settings.table1, *settings.appendix_c, *settings.ravess1} - present),
    )


# ---------------------------------------------------------------------------- formatting
@dataclass
class Table:
    """A report table: its CSV name, Markdown title, header and rows of cells."""

    name: str
    title: str
    header: list
    rows: list
    notes: list = field(default_factory=list)
    checks: list = field(default_factory=list)  # columns holding reproduced yes/no
    ratios: list = field(default_factory=list)  # columns holding our time / GTSAM's
    keys: int = 1  # leading columns that name a row

    def label(self, row) -> str:
        return " ".join(cell(v) for v in row[: self.keys])

    def column(self, name: str) -> list:
        index = self.header.index(name)
        return [(self.label(row), row[index]) for row in self.rows]

    def markdown(self) -> str:
        def line(cells):
            return "| " + " | ".join(text.replace("|", "\\|") for text in cells) + " |"

        lines = [f"### {self.title}", "", line(self.header), "|" + "---|" * len(self.header)]
        lines += [line(cell(v) for v in row) for row in self.rows]
        return "\n".join(lines + [""] + [f"- {note}" for note in self.notes])

    def write_csv(self, folder: Path) -> Path:
        path = folder / f"{self.name}.csv"
        with path.open("w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow(self.header)
            writer.writerows([[cell(v) for v in row] for row in self.rows])
        return path


def cell(value) -> str:
    """A table cell: None as an em dash, floats in 4 significant digits, booleans yes/no."""
    if value is None:
        return "—"
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "**no**"
    if isinstance(value, (float, np.floating)):
        return "nan" if math.isnan(value) else f"{value:.4g}"
    return str(value)


def digits(value, significant: int = 8):
    """``value`` as a cell with ``significant`` digits (costs, where 4 hide the differences)."""
    return None if value is None else f"{value:#.{significant}g}"


def decimals(value, places: int = 4):
    """``value`` as a cell with ``places`` decimals (RAveSS's f*, printed to 3)."""
    return None if value is None else f"{value:.{places}f}"


def half_unit_digits(value: float, digits: int) -> float:
    """Half a unit in the last digit of ``value`` printed with ``digits`` significant digits."""
    return 0.5 * 10.0 ** (math.floor(math.log10(abs(value))) - digits + 1)


def ratio(ours: float, theirs: float) -> float:
    return ours / theirs if theirs else math.nan


# ---------------------------------------------------------------------------- tables
def table1_table(runs: list) -> Table:
    """Shonan Table 1: p, lambda_min, f_SDP (GTSAM's 0.5 sum kappa ||.||^2) and times."""
    rows = []
    for run in runs:
        published = paper.SHONAN_TABLE1[run["name"]]
        ours, theirs = run["ours"], run["gtsam"]
        f_ours = Problem.gtsam_error_from_cost(ours.cost)
        f_paper = published["f_sdp"]
        same_f = (
            None
            if f_paper is None
            else (abs(f_ours - f_paper) <= half_unit_digits(f_paper, SHONAN_DIGITS))
        )
        slack = (
            None if f_paper is None else (0.5 * run["d"] * run["n"] * abs(published["lambda_min"]))
        )
        rows.append(
            [
                run["name"],
                run["n"],
                run["m"],
                published["p"],
                ours.p,
                None if published["p"] is None else published["p"] == ours.p,
                published["lambda_min"],
                ours.lambda_min,
                run["gtsam_lambda"],
                run["gtsam_checked"],
                digits(f_paper, SHONAN_DIGITS),
                digits(f_ours),
                digits(Problem.gtsam_error_from_cost(ours.lower_bound)),
                digits(Problem.gtsam_error_from_cost(theirs.cost)),
                theirs.certified,
                same_f,
                slack,
                published["seconds_eig"],
                ours.timings["total"],
                run["gtsam_seconds"],
                ratio(ours.timings["total"], run["gtsam_seconds"]),
            ]
        )
    return Table(
        "shonan_table1",
        "Shonan Table 1: SLAM benchmarks, SA from a random point of SO(5)^n",
        [
            "graph",
            "n",
            "m",
            "p paper",
            "p ours",
            "p same",
            "λ_min paper",
            "λ_min ours",
            "λ_min GTSAM",
            "λ_min GTSAM checked",
            "f_SDP paper",
            "f ours",
            "lower bound ours",
            "f GTSAM",
            "GTSAM certified",
            "f same",
            "½dn|λ_paper|",
            "time paper [s]",
            "time ours [s]",
            "time GTSAM [s]",
            "ours/GTSAM",
        ],
        rows,
        [
            "Weights as the paper's GTSAM code read the files: κ = 1/σ² on edges with isotropic "
            'rotation noise, κ = 1 elsewhere, every measurement kept (`weights="isotropic"`); '
            "f is GTSAM's cost ½Σκ‖R_j − R_i R_ij‖² (smallGrid3D, σ = 0.2 everywhere, "
            "reproduces "
            "4.850e2 only in this convention).",
            "A printed f_SDP above our certified optimum is not the SDP optimum: it is a point the "
            "paper's λ_min ≥ −1e-4 test accepted, up to ½dn|λ_min| above the optimum.",
            "GTSAM: `ShonanAveraging3.run(initial, 5, 30)` from a random start (CHOLESKY, no "
            "Karcher prior); its f is our cost of its rotations, `GTSAM certified` our bound's "
            "verdict on them, `λ_min GTSAM checked` an upper bound on the true λ_min at its last "
            "lifted point (" + CHECKED + '). Paper time: the last printed column ("min. eig. '
            "time\"). The paper's torus row was lost in its text.",
        ],
        checks=["p same", "f same"],
        ratios=["ours/GTSAM"],
    )


def table2_rows(trials) -> dict:
    """(n, sigma, method) -> summary row of :func:`paper.summarize`."""
    return {(r["n"], r["sigma"], r["method"]): r for r in paper.summarize(trials)}


def table2_table(trials) -> Table:
    """Shonan Table 2: error, time and success per row and method, with GTSAM's SA."""
    summary = table2_rows(trials)
    rows = []
    for (n, sigma), methods in paper.SHONAN_TABLE2.items():
        if (n, sigma, "SA") not in summary:
            continue
        gtsam_time = summary[(n, sigma, paper.GTSAM)]["seconds_all"]
        for method in [*methods, paper.GTSAM]:
            r = summary[(n, sigma, method)]
            error, seconds, success = methods.get(method, (None, None, None))
            rows.append(
                [
                    n,
                    sigma,
                    method,
                    error,
                    seconds,
                    success,
                    r["error"],
                    r["seconds"],
                    r["seconds_all"],
                    100 * r["success"],
                    100 * r["certified"],
                    100 * r["false_certificates"] if method == paper.GTSAM else None,
                    r["runs"],
                    ratio(r["seconds_all"], gtsam_time) if method == "SA" else None,
                ]
            )
    return Table(
        "shonan_table2",
        "Shonan Table 2: cycle graphs, random initialization",
        [
            "n",
            "σ",
            "method",
            "error % paper",
            "time paper [s]",
            "success % paper",
            "error % ours",
            "time ours (successes) [s]",
            "time ours (all) [s]",
            "success % ours",
            "certified % ours",
            "false λ test %",
            "runs",
            "SA/GTSAM time",
        ],
        rows,
        [
            "Success: λ_min ≥ −1e-4 or within 5% of the optimum (Sec. 5.2; the optimum is "
            "C-RAveSS's certified closed form); error and time averaged over the successful runs, "
            "as the paper (nan at 0%). GTSAM's λ_min is its own; `certified` is our bound's "
            "verdict on each method's rotations.",
            "GTSAM passes the paper's test on runs whose rotations cost many times the optimum "
            "(its error column): there its eigenvalue solver missed the negative eigenvalue. "
            "`false λ test %` counts the runs where it reported λ_min ≥ −1e-4 at a lifted point "
            "whose λ_min is proven below −1e-4 (" + CHECKED + ").",
            "BD stops at the time limit (a lower bound on its time then).",
        ],
        ratios=["SA/GTSAM time"],
        keys=3,
    )


def table2_claims(trials) -> Table:
    """The Table 2 claims: SA 100%, LM < 100%, BD slower than SA for n >= 50 (time ratio)."""
    summary = table2_rows(trials)
    rows = []
    for n, sigma in paper.SHONAN_TABLE2:
        if (n, sigma, "SA") not in summary:
            continue
        sa, lm, bd = (summary[(n, sigma, m)] for m in ("SA", "LM", "BD"))
        bd_ratio = ratio(bd["seconds_all"], sa["seconds_all"])
        rows.append(
            [
                n,
                sigma,
                100 * sa["success"],
                sa["success"] == 1.0,
                100 * lm["success"],
                lm["success"] < 1.0,
                bd_ratio,
                bd_ratio > 1 if n >= 50 else None,
            ]
        )
    return Table(
        "shonan_table2_claims",
        "Shonan Table 2: the claims",
        [
            "n",
            "σ",
            "SA success %",
            "SA = 100%",
            "LM success %",
            "LM < 100%",
            "BD/SA time",
            "BD slower (n ≥ 50)",
        ],
        rows,
        checks=["SA = 100%", "LM < 100%", "BD slower (n ≥ 50)"],
        keys=2,
    )


def appendix_c_table(results: dict) -> Table:
    """App. C protocol on the graphs at hand: success, min/avg/max time per method, SL/SA."""
    rows = []
    for name, trials in results.items():
        summary = {r["method"]: r for r in paper.summarize(trials)}
        sl_sa = ratio(summary["SL"]["seconds_all"], summary["SA"]["seconds_all"])
        gtsam_time = summary[paper.GTSAM]["seconds_all"]
        for method, r in summary.items():
            rows.append(
                [
                    name,
                    method,
                    r["runs"],
                    r["error"],
                    r["seconds_min"],
                    r["seconds"],
                    r["seconds_max"],
                    100 * r["success"],
                    100 * r["certified"],
                    100 * r["false_certificates"] if method == paper.GTSAM else None,
                    ratio(r["seconds_all"], gtsam_time) if method == "SA" else None,
                    sl_sa if method == "SL" else None,
                    sl_sa <= ON_PAR if method == "SL" else None,
                ]
            )
    return Table(
        "shonan_appendix_c",
        "Shonan App. C protocol (Tables 4-7) on the SLAM graphs at hand",
        [
            "graph",
            "method",
            "runs",
            "error %",
            "min [s]",
            "avg [s]",
            "max [s]",
            "success %",
            "certified %",
            "false λ test %",
            "SA/GTSAM time",
            "SL/SA time",
            f"SL on par (≤ {ON_PAR})",
        ],
        rows,
        [
            *yfcc_notes(),
            "Starts: Haar-random at p_min for the presets (SL and S3 at "
            "p = 3), random rotations lifted by GTSAM for GTSAM; times over successful runs "
            "(min/avg/max), the ratios over all runs.",
        ],
        checks=[f"SL on par (≤ {ON_PAR})"],
        ratios=["SA/GTSAM time"],
        keys=2,
    )


def yfcc_notes() -> list:
    """The paper's own App. C numbers (YFCC, not at hand): SL/SA average time and success."""
    ratios, successes = [], {}
    for table in paper.SHONAN_YFCC.values():
        for _, _, methods in table.values():
            sa, sl = methods["SA"][2], methods["SL"][2]
            if sa is not None and sl is not None:
                ratios.append(sl / sa)
            for method, values in methods.items():
                if values[4] is not None:
                    successes.setdefault(method, []).append(values[4])
    low = ", ".join(f"{m} {min(v):.0f}%" for m, v in successes.items())
    return [
        f"The paper (Tables 4-7, {sum(map(len, paper.SHONAN_YFCC.values()))} YFCC graphs, "
        f"not distributed): SL/SA average time {min(ratios):.2f} to {max(ratios):.2f} "
        f"(median {np.median(ratios):.2f}) over the {len(ratios)} graphs printing both; "
        f"lowest success: {low}."
    ]


def ravess1_table(runs: list) -> Table:
    """RAveSS Table 1: f* in both readings, delta* and times, ours and GTSAM's."""
    rows = []
    for run in runs:
        published = paper.RAVESS_TABLE1[run["name"]]
        half = 0.5 * 10.0**-RAVESS_DECIMALS
        rows.append(
            [
                published["label"],
                run["n"],
                run["m"],
                decimals(published["f_star"], RAVESS_DECIMALS),
                decimals(run["printed"]),
                abs(run["printed"] - published["f_star"]) <= half,
                decimals(run["renormalized"]),
                abs(run["renormalized"] - published["f_star"]) <= half,
                published["sa"][0],
                run["gtsam_lambda"],
                published["sa"][1],
                run["renormalized"] - run["gtsam"],
                run["gtsam_certified"],
                run["ours"].certified,
                run["ravess_delta"],
                run["ravess"].certified,
                published["seconds"],
                run["ours"].timings["total"],
                run["ravess"].timings["total"],
                run["gtsam_seconds"],
                ratio(run["ours"].timings["total"], run["gtsam_seconds"]),
                ratio(run["ravess"].timings["total"], run["gtsam_seconds"]),
            ]
        )
    return Table(
        "ravess_table1",
        "RAveSS Table 1: f* = −(3n + 2Σtr(R̃_ij R_j R_iᵀ)), κ = 1, first measurement per pair",
        [
            "graph",
            "n",
            "m",
            "f* paper",
            "f* ours (as printed)",
            "same (as printed)",
            "f* ours (re-normalized)",
            "same (re-normalized)",
            "|λ0| Shonan paper",
            "λ_min GTSAM",
            "δ* Shonan paper",
            "δ* GTSAM",
            "GTSAM certified",
            "certified ours",
            "δ* RAveSS ours",
            "RAveSS ours certified",
            "time RAveSS paper [s]",
            "time ours [s]",
            "time RAveSS ours [s]",
            "time GTSAM [s]",
            "ours/GTSAM",
            "RAveSS ours/GTSAM",
        ],
        rows,
        [
            '"As printed": measurements built from the file\'s quaternions without '
            "re-normalizing them, the reading that reproduces the paper's garage and cubicle "
            "values; re-normalized is how this package and GTSAM read a file.",
            'Ours: the default solve (SL, spectral start); RAveSS ours: `method="RAveSS"` '
            "(Alg. 1, primal-dual, certified by the same bound); GTSAM: `run(3, 30)` (FAST-Sync "
            "start). δ* = f*(ours) − f(their rotations), re-normalized reading (the paper's "
            "δ* for Shonan is an order of magnitude).",
        ],
        checks=["same (as printed)", "same (re-normalized)"],
        ratios=["ours/GTSAM", "RAveSS ours/GTSAM"],
    )


def ravess2_table(trials) -> Table:
    """RAveSS Table 2: C-RAveSS |lambda_0|, mean delta* of SA, GTSAM and BD, times."""
    summary = table2_rows(trials)
    groups: dict = {}
    for t in trials:
        groups.setdefault((t.n, t.sigma, t.method), []).append(t)
    rows = []
    for (n, sigma), published in paper.RAVESS_TABLE2.items():
        if (n, sigma, "C-RAveSS") not in groups:
            continue
        delta = {
            m: float(np.mean([t.cost - t.optimum for t in groups[(n, sigma, m)]]))
            for m in ("SA", paper.GTSAM, "BD")
        }
        lambda0 = max(abs(t.lambda_min) for t in groups[(n, sigma, "C-RAveSS")])
        rows.append(
            [
                n,
                sigma,
                published["C-RAveSS"][0],
                lambda0,
                lambda0 <= MACHINE_LAMBDA,
                published["C-RAveSS"][1],
                summary[(n, sigma, "C-RAveSS")]["seconds_all"],
                published["SA"][0],
                delta["SA"],
                delta["SA"] <= published["SA"][0],
                summary[(n, sigma, "SA")]["seconds_all"],
                delta[paper.GTSAM],
                summary[(n, sigma, paper.GTSAM)]["seconds_all"],
                published["BD"][0],
                delta["BD"],
            ]
        )
    return Table(
        "ravess_table2",
        "RAveSS Table 2: closed form on cycle graphs",
        [
            "n",
            "σ",
            "|λ0| paper",
            "|λ0| ours (max)",
            "|λ0| machine precision",
            "time C-RAveSS paper [s]",
            "time C-RAveSS ours [s]",
            "δ* SA paper",
            "δ* SA ours (mean)",
            "SA within δ*",
            "time SA ours [s]",
            "δ* GTSAM (mean)",
            "time GTSAM [s]",
            "δ* BD paper",
            "δ* BD ours (mean)",
        ],
        rows,
        [
            "Our C-RAveSS time includes certifying it (the sparse LDLᵀ bound); the paper's "
            "is the closed form alone. Same trials as Shonan Table 2 (the paper: 20 "
            "simulations). BD's δ* averages every run, those stopped at the time limit "
            "included."
        ],
        checks=["SA within δ*", "|λ0| machine precision"],
        keys=2,
    )


# ---------------------------------------------------------------------------- figures
def figures(results: dict, folder: Path) -> list[Path]:
    """Staircases of the Table 1 runs (with the proven bounds) and of the App. C runs of the
    staircase presets (one line per start), and Table 2's time-vs-n curves (PNG)."""
    from shonan_gtsam.plot import staircase_figure, staircase_traces_figure, table2_time_figure

    folder.mkdir(parents=True, exist_ok=True)
    paths = [
        staircase_figure(
            run["ours"], folder / f"table1_{run['name']}.png", title=f"Table 1, {run['name']}, SA"
        )
        for run in results["table1"]
    ]
    paths += [
        staircase_traces_figure(
            [t for t in trials if t.method in PRESETS],
            folder / f"appendix_c_{name}.png",
            title=f"App. C protocol on {name}: every start",
        )
        for name, trials in results["appendix_c"].items()
    ]
    paths.append(
        table2_time_figure(
            paper.summarize(results["table2"]), folder / "table2_time_vs_n.png", paper.SHONAN_TABLE2
        )
    )
    return paths


# ---------------------------------------------------------------------------- report
def environment(command: str, workers: str) -> list[str]:
    """Date, machine, versions and the command of this run."""
    try:
        lscpu = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
        cpu = dict(line.split(":", 1) for line in lscpu.splitlines() if ":" in line)
        machine = f"{cpu.get('Model name', '?').strip()}, {cpu.get('CPU(s)', '?').strip()} CPUs"
    except (OSError, subprocess.CalledProcessError):
        machine = platform.processor() or platform.machine()
    return [
        f"- Date: {datetime.datetime.now().astimezone():%Y-%m-%d %H:%M %Z}",
        f"- Machine: {machine} ({platform.system()} {platform.release()})",
        f"- Python {platform.python_version()}, shonan_gtsam {__version__}, gtsam "
        f"{metadata.version('gtsam')}, numpy {np.__version__}, scipy {scipy.__version__}",
        f"- Command: `{command}` ({workers}), with {datasets.ENV_VAR}="
        f"{os.environ.get(datasets.ENV_VAR, '(unset)')}",
    ]


def headline(tables: dict) -> list[str]:
    """Per table: how many of its reproduction checks hold (and which do not), and the median
    of our time over GTSAM's."""
    lines = []
    for table in tables.values():
        flags = [
            (label, bool(ok))
            for name in table.checks
            for label, ok in table.column(name)
            if ok is not None
        ]
        failed = [
            f"{label} ({name})"
            for name in table.checks
            for label, ok in table.column(name)
            if ok is not None and not ok
        ]
        line = f"- {table.title}"
        if flags:
            line += f": {sum(ok for _, ok in flags)} of {len(flags)} checks reproduce"
            line += f"; not: {', '.join(failed)}" if failed else ""
        for name in table.ratios:
            values = [v for _, v in table.column(name) if v is not None and not math.isnan(v)]
            if values:
                line += (
                    f"; {name} median {np.median(values):.2f} ({min(values):.2f}-{max(values):.2f})"
                )
        lines.append(line)
    return lines


def build_tables(results: dict) -> dict:
    """The report's tables in the papers' order (those with runs)."""
    tables = {
        "table1": table1_table(results["table1"]) if results["table1"] else None,
        "table2_claims": table2_claims(results["table2"]),
        "table2": table2_table(results["table2"]),
        "appendix_c": appendix_c_table(results["appendix_c"]) if results["appendix_c"] else None,
        "ravess1": ravess1_table(results["ravess1"]) if results["ravess1"] else None,
        "ravess2": ravess2_table(results["table2"]),
    }
    return {name: table for name, table in tables.items() if table is not None}


def render(
    tables: dict, results: dict, environment_lines: list, seconds: float, figure_links: list
) -> str:
    """The whole Markdown report."""
    parts = [
        "# Reproduction of the Shonan and RAveSS papers' results",
        "",
        *environment_lines,
        f"- Wall time: {seconds:.0f} s",
        "",
        "## Headline",
        "",
        "Each yes/**no** cell is a reproduction check of a published number or claim; the "
        "notes under each table say why a row does not reproduce. Time ratios are ours "
        "over GTSAM's, measured one after the other in the same process.",
        "",
        *headline(tables),
        "",
    ]
    if results["missing"]:
        parts += [f"Not found locally (skipped): {', '.join(results['missing'])}.", ""]
    parts += [table.markdown() + "\n" for table in tables.values()]
    if figure_links:
        parts += ["## Figures", ""] + [f"![{Path(link).stem}]({link})" for link in figure_links]
    return "\n".join(parts) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="shonan bench paper",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--out", default=None, help="write the Markdown report here (default: print it)"
    )
    parser.add_argument("--csv", default=None, help="write one CSV per table into this folder")
    parser.add_argument("--figures", default=None, help="write the PNG figures here")
    where = parser.add_mutually_exclusive_group()
    where.add_argument(
        "--workers",
        type=int,
        default=None,
        help="run the trials on a Dask LocalCluster of N processes",
    )
    where.add_argument("--scheduler", default=None, help="run them on this Dask scheduler")
    parser.add_argument(
        "--seeds",
        type=int,
        default=None,
        help="seeds per Table 2 row and per App. C graph (default 5 and 10, as the paper)",
    )
    parser.add_argument(
        "--bd-time-limit", type=float, default=None, help="BD's time limit per run (default 10 s)"
    )
    parser.add_argument("--quick", action="store_true", help="a small subset (smoke test)")
    args = parser.parse_args(argv)
    settings = Settings.quick() if args.quick else Settings()
    if args.seeds is not None:
        settings.table2_seeds = settings.appendix_c_seeds = args.seeds
    if args.bd_time_limit is not None:
        settings.bd_time_limit = args.bd_time_limit
    start = time.perf_counter()
    with parallel_map(args.workers, args.scheduler) as mapper:
        results = run_all(settings, mapper)
    seconds = time.perf_counter() - start
    tables = build_tables(results)
    figure_paths = figures(results, Path(args.figures)) if args.figures else []
    if args.csv:
        Path(args.csv).mkdir(parents=True, exist_ok=True)
        for table in tables.values():
            table.write_csv(Path(args.csv))
    workers = (
        f"{args.workers} Dask workers"
        if args.workers
        else f"Dask scheduler {args.scheduler}"
        if args.scheduler
        else "serial"
    )
    command = " ".join(["shonan bench paper", *(sys.argv[1:] if argv is None else argv)])
    base = Path(args.out).parent if args.out else Path.cwd()
    links = [Path(os.path.relpath(path, base)).as_posix() for path in figure_paths]
    text = render(tables, results, environment(command, workers), seconds, links)
    if args.out:
        Path(args.out).write_text(text)
        print("\n".join(headline(tables)))
    else:
        print(text)
    return 0
