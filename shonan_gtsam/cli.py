"""Command line: ``shonan solve INPUT`` (a g2o/TORO file or a dataset name), ``shonan robust
INPUT`` (a view graph with outliers), ``shonan datasets``, ``shonan bench SUITE``.

The solver's modules (gtsam, scipy) are imported by the commands that use them, so
``shonan --help`` answers at once and ``shonan solve`` says what it reads before they load."""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import os
import re
import signal
import sys
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING

from .method_registry import METHODS

if TYPE_CHECKING:
    from .poses import PoseProblem
    from .problem import Problem

#: Exit codes of ``shonan solve``.
CERTIFIED, NOT_CERTIFIED, BAD_INPUT, OUTPUT_FAILED = 0, 1, 2, 3
#: Exit status after Ctrl-C (128 + SIGINT, as shells report it).
INTERRUPTED = 130

DESCRIPTION = """\
Certifiably optimal rotation averaging (Shonan averaging) of a pose graph's rotations.

  shonan solve INPUT      solve a g2o / TORO file or a dataset name, print the certificate
                          (--poses: the whole pose graph, rotations and translations)
  shonan robust INPUT     robust averaging of a view graph with outliers (1DSfM EGs.txt,
                          relative rotations) or a pose graph, each inner problem certified
  shonan datasets         list the benchmark datasets: local file, source URL, SHA-256
  shonan bench [SUITE]    run a benchmark suite (core, factor, averaging, posegraph, robust,
                          scale, paper)

`shonan COMMAND --help` explains each command's options."""

#: One line per method for ``shonan solve --help`` (from the table of methods).
METHOD_HELP = {name: method.help for name, method in METHODS.items()}

SOLVE_EPILOG = (
    "methods (all certified the same way afterwards):\n"
    + "\n".join(f"  {name:<15} {text}" for name, text in METHOD_HELP.items())
    + """

output files are checked before the solve (an existing directory, a file name, not the
input) and each is written atomically: a failed write leaves no partial file.

exit status: 0 certified optimum, 1 solved but not certified, 2 bad input or option,
3 solved (the summary is printed) but writing --out/--summary-json/--rotations-csv/--plot
failed."""
)

#: Output options of ``shonan solve`` -> the suffix their file must have (None: any).
OUTPUTS = {"out": None, "summary_json": ".json", "rotations_csv": ".csv", "plot": None}

#: Options of ``shonan solve`` that ``--poses`` does not use -> their default; a value other
#: than the default is an error there (the pose solver has its own start, SE-Sync's weights
#: and one certificate path).
NOT_FOR_POSES = {
    "method": "SL",
    "init": None,
    "seed": None,
    "eigensolver": None,
    "memory_budget": None,
    "weights": "information",
    "duplicates": "keep",
    "rotations_csv": None,
}

#: Seconds of silence after which the next progress record is printed; with a heartbeat
#: every progress.HEARTBEAT_S, stderr is never quiet for more than about 2 s.
PROGRESS_INTERVAL_S = 1.5


def _anchor_key(text: str) -> int:
    """``--anchor``: an integer key, or a gtsam Symbol written as GTSAM prints it (``x0``)."""
    try:
        return int(text)
    except ValueError:
        pass
    match = re.fullmatch(r"([!-~])(\d+)", text)
    if match is None or match.group(1).isdigit():
        raise argparse.ArgumentTypeError(
            f"{text!r} is neither an integer key nor a gtsam Symbol such as x0"
        )
    import gtsam

    return gtsam.Symbol(match.group(1), int(match.group(2))).key()


def _cli_words(message: str) -> str:
    """An error of the Python API in the words of the command line: ``eigensolver='x'`` ->
    ``--eigensolver x``, ``memory_budget`` -> ``--memory-budget``."""
    message = re.sub(r"eigensolver='(\w+)' or '(\w+)'", r"--eigensolver \1 or \2", message)
    message = re.sub(r"eigensolver='(\w+)'", r"--eigensolver \1", message)
    return message.replace("memory_budget", "--memory-budget")


class _Progress:
    """The progress lines of ``shonan solve`` on stderr: one per staircase level, and, after
    PROGRESS_INTERVAL_S without a line, the next record that comes (an LM iteration, or a
    phase beginning, running or ending); a phase with a line prints its end too. A solve
    shorter than PROGRESS_INTERVAL_S prints its levels only. ``clock``: seconds, as
    ``time.perf_counter``; ``cost``: the objective's name in the lines."""

    def __init__(self, clock=time.perf_counter, cost: str = "f(S)"):
        self.clock, self.cost = clock, cost
        self.last = clock()
        self.shown: list[bool] = []  # per open phase: has it printed a line?

    def say(self, text: str) -> None:
        print(text, file=sys.stderr, flush=True)
        self.last = self.clock()

    def due(self) -> bool:
        return self.clock() - self.last >= PROGRESS_INTERVAL_S

    def level(self, record) -> None:
        """``progress``: the level's LM iterations, cost, lambda_min and times."""
        from .result import eigenvalue_text

        self.say(
            f"  p={record.p:<3d} LM {record.iterations:3d} it  "
            f"{self.cost}={record.cost:.10g}  "
            f"{eigenvalue_text(record.lambda_min, record.lambda_lower)}  "
            f"LM {record.seconds_lm:.3f} s  eig {record.seconds_eig:.3f} s"
        )

    def iteration(self, record) -> None:
        """``on_iteration``: an LM step."""
        if self.due():
            self.say(
                f"  p={record.p:<3d} LM it {record.iteration:3d}  "
                f"{self.cost}={record.cost:.10g}  "
                f"gain {record.decrease:.3e}  lambda {record.lam:.1e}  "
                f"{record.seconds:.1f} s"
            )

    def phase(self, record) -> None:
        """``on_phase``: a phase beginning, running or ending."""
        name = f"{record.phase} {record.detail}".rstrip()
        if record.event == "begin":
            self.shown.append(False)
            if self.due():
                self.shown[-1] = True
                self.say(f"  {name} ...")
        elif record.event == "running":
            if self.due():
                self.shown[-1] = True
                self.say(f"  {name} ... {record.seconds:.1f} s")
        elif self.shown.pop() or self.due():
            outcome = f", {record.outcome}" if record.outcome else ""
            self.say(f"  {name}: {record.seconds:.1f} s{outcome}")


def _inner_progress(m: int):
    """``shonan robust``'s line per inner problem (a RobustIteration of a graph of m edges)."""
    count = itertools.count(1)

    def line(record) -> None:
        mu = "" if record.mu is None else f"  mu={record.mu:.3g}"
        print(
            f"  inner {next(count):3d}{mu}  loss={record.loss:.6g}  inliers={record.inliers}/{m}"
            f"  f={record.cost:.6g}  bound {record.suboptimality:.3g}  {record.status.name}  "
            f"{record.seconds:.2f} s",
            file=sys.stderr,
            flush=True,
        )

    return line


def write_out(out, data, problem, result) -> None:
    """Rotations as g2o vertices; with the translations of the input ``data`` (its
    ``io.PoseGraphData``, when it has any), poses whose translations solve the linear problem
    the rotations leave."""
    import numpy as np

    from .io import write_poses_g2o
    from .posegraph import solve_translations

    translations = None
    if data.has_translations:  # every measured translation, duplicates included
        order = np.argsort(problem.keys)
        edges = order[np.searchsorted(problem.keys[order], data.edges)]
        translations = solve_translations(
            problem.n, edges, result.rotations, data.translations, data.translation_precision
        )
    write_poses_g2o(out, result.keys, result.rotations, translations)


def _count(value) -> str:
    return "?" if value is None else str(value)


def _print_datasets(data_dir) -> int:
    """``shonan datasets``: the registry as a table with each file's local path or "missing",
    then each entry's source URL and SHA-256."""
    from . import datasets as _datasets

    rows = _datasets.available(data_dir=data_dir)
    table = [("name", "d", "n", "m", "local file")]
    rows = [(_datasets.short_name(name), entry, path) for name, entry, path in rows]
    for name, entry, path in rows:
        table.append(
            (
                name,
                _count(entry["d"]),
                _count(entry["n"]),
                _count(entry["m"]),
                str(path) if path else "missing",
            )
        )
    widths = [max(len(row[k]) for row in table) for k in range(4)]
    for name, d, n, m, where in table:
        print(f"{name:<{widths[0]}}  {d:>{widths[1]}}  {n:>{widths[2]}}  {m:>{widths[3]}}  {where}")
    print("\nsources (SHA-256 checked on every load):")
    for name, entry, _ in rows:
        source = entry.get("source") or (
            f"gtsam's bundled {entry['bundled']}"
            if entry.get("bundled")
            else "no public source known"
        )
        print(
            f"{name:<{widths[0]}}  {source}\n{'':<{widths[0]}}  sha256 "
            f"{entry.get('sha256') or 'unknown (never downloaded)'}"
        )
    env = os.environ.get(_datasets.ENV_VAR)
    print(
        f"searched: {_datasets.ENV_VAR}={env or '(unset)'}, the cache {_datasets.cache_dir()}, "
        "gtsam's bundled data",
        file=sys.stderr,
    )
    return 0


def _solve_parser(commands) -> argparse.ArgumentParser:
    run = commands.add_parser(
        "solve",
        help="certified rotation averaging of a pose graph",
        description="Average the rotations of a pose graph (g2o EDGE_SE3:QUAT / EDGE_SE2, "
        "TORO EDGE3 / EDGE2) and certify the result: print one summary line "
        "(status, f = sum kappa ||R_j - R_i R_ij||^2, proven suboptimality bound, "
        "lambda_min of the certificate) and per-level progress on stderr. With "
        "--poses, optimize and certify the whole pose graph instead (SE-Sync's "
        "problem: F = sum kappa ||R_j - R_i R_ij||^2 + tau ||t_j - t_i - R_i "
        "t_ij||^2, shonan_gtsam.poses.solve_poses).",
        epilog=SOLVE_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    run.add_argument(
        "input",
        help="g2o / TORO file, or a dataset name (`shonan datasets`), e.g. gtsam:sphere2500",
    )
    run.add_argument(
        "--poses",
        action="store_true",
        help="solve the full pose graph, rotations and translations (certified "
        "SE(d) pose-graph optimization); the summary gives F, the proven "
        "lower bound and the suboptimality. Options that apply: --p-max "
        "(default 10), --rtol, --atol, --time-limit, --anchor, --out, "
        "--summary-json, --plot, --quiet; any other is an error",
    )
    run.add_argument(
        "--method",
        default="SL",
        choices=list(METHOD_HELP),
        metavar="METHOD",
        help="the algorithm, listed below (default SL)",
    )
    run.add_argument(
        "--init",
        default=None,
        choices=["spectral", "chordal", "random"],
        help="start (default: the method's own; spectral for the staircase)",
    )
    run.add_argument(
        "--seed",
        type=int,
        default=None,
        help="seed of the Haar-random start (with --init random only)",
    )
    run.add_argument(
        "--p-max",
        type=int,
        default=None,
        help="highest staircase level p (>= d; default 30, 10 with --poses; Shonan methods only)",
    )
    run.add_argument(
        "--rtol",
        type=float,
        default=1e-6,
        help="certify when the proven bound <= max(rtol f, atol m median(kappa)) "
        "(with --poses: F and kappa + tau; default 1e-6)",
    )
    run.add_argument("--atol", type=float, default=1e-14, help="see --rtol (default 1e-14)")
    run.add_argument(
        "--time-limit",
        type=float,
        default=None,
        metavar="SECONDS",
        help="stop after this time, checked inside LM and the certificate "
        "(status TIME_LIMIT; methods with a time limit only)",
    )
    run.add_argument(
        "--eigensolver",
        default=None,
        choices=["auto", "direct", "iterative"],
        help="spectral initialization and certificate: direct = sparse Cholesky "
        "(proven), iterative = LOBPCG (estimated: ESTIMATED_OPTIMAL at best, "
        "never certified), auto = direct when it fits --memory-budget "
        "(default; Shonan methods only)",
    )
    run.add_argument(
        "--memory-budget",
        type=float,
        default=None,
        metavar="GB",
        help="memory the factorization may take (default: half the available "
        "memory); a path that cannot fit stops with an error naming its size",
    )
    _add_threads(run)
    run.add_argument(
        "--weights",
        default="information",
        choices=["information", "unit", "isotropic"],
        help="kappa per edge: information = r / tr(Omega_rot^-1) from the file's "
        "information matrix (1/sigma^2, as GTSAM reads it), unit = 1 (the "
        "RAveSS paper), isotropic = 1/sigma^2 where the rotation noise is "
        "isotropic and 1 elsewhere (the Shonan paper's GTSAM code)",
    )
    run.add_argument(
        "--duplicates",
        default="keep",
        choices=["keep", "first"],
        help="repeated measurements of a vertex pair: keep each as its own edge "
        "(default), or keep the first only (the RAveSS paper)",
    )
    run.add_argument(
        "--anchor",
        type=_anchor_key,
        default=None,
        metavar="KEY",
        help="gauge: return the rotations in the frame of vertex KEY (R_KEY = I; "
        "an integer, or a gtsam Symbol such as x0); by default each connected "
        "component's smallest key, or the world frame of priors. With "
        "--poses the poses (R = I, t = 0 there)",
    )
    run.add_argument(
        "--out",
        default=None,
        metavar="FILE.g2o",
        help="write the solution as g2o vertices (with translations when the "
        "input has any; with --poses the solved poses)",
    )
    run.add_argument(
        "--summary-json",
        default=None,
        metavar="FILE.json",
        help="write the summary (status, cost, bound, levels, timings) as JSON "
        "(RFC 8259: a non-finite number, e.g. an estimated lambda_min, is "
        "null)",
    )
    run.add_argument(
        "--rotations-csv",
        default=None,
        metavar="FILE.csv",
        help="write one row per key: key, then the row-major rotation matrix",
    )
    run.add_argument(
        "--plot",
        default=None,
        metavar="FILE.png",
        help="draw the staircase (cost and lambda_min per level), with --poses "
        "the trajectory (the positions, and each edge as a line); needs "
        "matplotlib; the format from the suffix, PNG without one",
    )
    run.add_argument(
        "--quiet",
        action="store_true",
        help="nothing on stderr but errors (no header, no progress); the summary "
        "line stays on stdout",
    )
    run.add_argument(
        "--report",
        default="brief",
        choices=["brief", "full"],
        help="what stdout gets: the summary line (brief, the default), or that "
        "line, the table of levels, the timings and the factorization "
        "(full: Result.full_report, PoseResult.full_report with --poses)",
    )
    return run


def _add_threads(run: argparse.ArgumentParser) -> None:
    """``--threads N``: the C++ kernels' threads (the options' ``threads``)."""
    run.add_argument(
        "--threads",
        type=int,
        default=None,
        metavar="N",
        help="threads of the C++ kernels (default: SHONAN_GTSAM_THREADS or every CPU; "
        "BLAS runs on one thread)",
    )


def _robust_parser(commands, options: bool = True) -> argparse.ArgumentParser:
    """``shonan robust``: its options are :class:`shonan_gtsam.options.RobustOptions`' (the
    certificate's tolerance its ``inner`` one's), with their defaults (one place for them).
    Without ``options`` only the command's help line and description: what the other
    commands need, without importing the solver."""
    run = commands.add_parser(
        "robust",
        help="robust rotation averaging of a view graph with outliers",
        description="Robust rotation averaging (IRLS or GNC, shonan_gtsam.robust): a sequence "
        "of weighted least-squares problems, each solved and certified by the "
        "staircase, then a final problem on the inliers. Prints one summary line "
        "(inliers, robust loss, the final problem's certificate).",
        epilog="inputs: a 1DSfM EGs.txt (restricted to the cc.txt beside it), a relative-\n"
        "rotation file (i j qx qy qz qw, or i j R(9)), a COLMAP database (its\n"
        "two_view_geometries, docs/colmap.md), a g2o / TORO pose graph, or a dataset\n"
        "name such as 1dsfm:Madrid_Metropolis (`shonan datasets`).\n\n"
        "exit status: 0 the final problem certified (with at least one inlier), 1 not\n"
        "certified, 2 bad input or option, 3 solved but writing an output failed.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    if not options:
        return run
    from .options import RobustOptions
    from .robust import COMPONENTS, FINALS, SCHEMES, STARTS

    defaults = RobustOptions()
    default = {**dataclasses.asdict(defaults.inner), **dataclasses.asdict(defaults)}
    run.add_argument("input", help="view-graph or pose-graph file, or a dataset name")
    run.add_argument(
        "--loss",
        default=default["loss"],
        choices=list(SCHEMES),
        help=f"robust loss: huber, cauchy, gm (Geman-McClure), l1/2, tls "
        f"(default {default['loss']})",
    )
    run.add_argument(
        "--scheme",
        default=default["scheme"],
        choices=["irls", "gnc"],
        help="IRLS or GNC (default: the loss's first; tls needs gnc)",
    )
    run.add_argument(
        "--init",
        "--start",
        dest="init",
        default=default["init"],
        choices=list(STARTS),
        help="start (default: l1 for IRLS, sl for GNC; --start is its former name)",
    )
    run.add_argument(
        "--scale-deg",
        type=float,
        default=default["scale_deg"],
        metavar="DEG",
        help=f"loss scale c in degrees (default {default['scale_deg']:g})",
    )
    run.add_argument(
        "--inlier-deg",
        type=float,
        default=default["inlier_deg"],
        metavar="DEG",
        help=f"inlier threshold in degrees, also TLS's truncation (default "
        f"{default['inlier_deg']:g})",
    )
    run.add_argument(
        "--final",
        default=default["final"],
        choices=list(FINALS),
        help=f"final problem: the loss's weights on the inliers (weighted: the "
        f"M-estimate) or kappa on them (inliers); default {default['final']}",
    )
    run.add_argument(
        "--components",
        default=default["components"],
        choices=list(COMPONENTS),
        help=f"solve each connected component or the largest only (default "
        f"{default['components']})",
    )
    run.add_argument(
        "--max-iterations",
        type=int,
        default=default["max_iterations"],
        metavar="N",
        help=f"inner problems of the scheme at most (default {default['max_iterations']})",
    )
    run.add_argument(
        "--step-tol",
        "--tol",
        dest="step_tol",
        type=float,
        default=default["step_tol"],
        help=f"stopping tolerance of the scheme (default {default['step_tol']:g}; "
        f"--tol is its former name)",
    )
    run.add_argument(
        "--rtol",
        type=float,
        default=default["rtol"],
        help=f"certificate tolerance of every inner problem (default {default['rtol']:g})",
    )
    run.add_argument(
        "--atol",
        type=float,
        default=default["atol"],
        help=f"see --rtol (default {default['atol']:g})",
    )
    run.add_argument(
        "--time-limit",
        type=float,
        default=default["time_limit"],
        metavar="SECONDS",
        help=f"seconds for the whole call (default {default['time_limit']:g})",
    )
    _add_threads(run)
    run.add_argument(
        "--summary-json",
        default=None,
        metavar="FILE.json",
        help="write the summary (inliers, loss, iterations, the final problem's "
        "certificate, outlier edges) as JSON",
    )
    run.add_argument(
        "--rotations-csv",
        default=None,
        metavar="FILE.csv",
        help="write one row per key: key, then the row-major rotation matrix",
    )
    run.add_argument(
        "--quiet",
        action="store_true",
        help="nothing on stderr but errors and warnings; the summary line stays on stdout",
    )
    return run


def _option_errors(args, problem) -> list[str]:
    """Options that would be ignored or are invalid for this problem."""
    errors = []
    if args.seed is not None and args.init != "random":
        errors.append("--seed seeds the random start only: add --init random")
    if args.p_max is not None and args.p_max < problem.d:
        errors.append(
            f"--p-max {args.p_max} is below d = {problem.d}: the staircase starts at p >= d"
        )
    if args.memory_budget is not None and not args.memory_budget > 0:
        errors.append(f"--memory-budget {args.memory_budget} must be > 0 GB")
    return errors


def _pose_option_error(args) -> str | None:
    """The options given with ``--poses`` that it would ignore (:data:`NOT_FOR_POSES`), as
    one message, or None."""
    given = [
        f"--{name.replace('_', '-')}"
        for name, default in NOT_FOR_POSES.items()
        if getattr(args, name) != default
    ]
    if not given:
        return None
    return (
        f"{', '.join(given)}: not applicable with --poses (the pose solver has its own "
        f"start, SE-Sync's weights and one certificate path); drop "
        f"{'it' if len(given) == 1 else 'them'}"
    )


def _identity(path) -> tuple | str:
    """What names one file: (device, inode) of an existing path (hard and symbolic links
    alike), else its real path."""
    if os.path.exists(path):
        status = os.stat(path)
        return status.st_dev, status.st_ino
    return os.path.realpath(path)


def _path_error(value: str, suffix: str | None, label: str, written: dict) -> str | None:
    """Why the output ``label`` (its option and path ``value``) cannot be written, checked
    before the solve, or None. ``written`` maps the :func:`_identity` of the input and of the
    outputs checked so far to their labels."""
    path = Path(value)
    if not value or value.endswith(("/", os.sep)) or path.is_dir():
        return "not a file name (empty or a directory)"
    if suffix is not None and path.suffix != suffix:
        return f"use a {suffix} file, e.g. result{suffix}"
    if path.exists() and not path.is_file():  # a device or a pipe: written in place
        return None if os.access(path, os.W_OK) else "not writable"
    same = written.setdefault(_identity(path), label)
    if same != label:
        return f"the same file as {same}: it would be overwritten"
    folder = Path(os.path.realpath(path)).parent  # where atomic_output writes
    if not folder.is_dir():
        return f"directory {folder} does not exist"
    if not os.access(folder, os.W_OK | os.X_OK):
        return f"directory {folder} is not writable"
    return None


def _output_errors(args, source) -> list[str]:
    """Output paths that cannot be written (:func:`_path_error`), the input ``source``
    included among the files they must not overwrite."""
    written = {_identity(source): f"the input {source}"}
    errors = []
    for option, suffix in OUTPUTS.items():
        value = getattr(args, option, None)  # `shonan robust` has no --out or --plot
        flag = "--" + option.replace("_", "-")
        label = f"{flag} {value}" if value else f"{flag} ''"
        reason = None if value is None else _path_error(value, suffix, label, written)
        if reason:
            errors.append(f"{label}: {reason}")
    return errors


def _write_outputs(args, path, problem, result, data=None) -> str | None:
    """Write the requested outputs, each atomically; the first failure as one line, or None.
    ``data``: the input's ``io.PoseGraphData`` (read once), for --out without --poses."""
    from .io import atomic_output, write_poses_g2o, write_report

    try:
        if args.out is not None and args.poses:
            write_poses_g2o(args.out, result.keys, result.rotations, result.translations)
        elif args.out is not None:
            write_out(args.out, data, problem, result)
        if args.summary_json is not None:
            write_report(args.summary_json, result)
        if args.rotations_csv is not None:
            write_report(args.rotations_csv, result)
        if args.plot is not None:
            from .plot import staircase_figure, trajectory_figure

            dataset = os.path.basename(str(path))
            with atomic_output(args.plot, suffix=Path(args.plot).suffix or ".png") as temp:
                if args.poses:
                    trajectory_figure(result, problem.edges, temp, dataset=dataset)
                else:
                    staircase_figure(result, temp, dataset=dataset)
    except (OSError, ImportError, ValueError) as error:
        return str(error)
    return None


def _solve_rotations(args, problem, report):
    """``shonan solve``: :func:`shonan_gtsam.solve` with the options, progress to ``report``
    (a :class:`_Progress`, or None with --quiet)."""
    from .methods import PRESETS, solve

    staircase = report is not None and args.method in PRESETS
    result = solve(
        problem,
        method=args.method,
        init=args.init,
        seed=args.seed,
        p_max=args.p_max,
        rtol=args.rtol,
        atol=args.atol,
        time_limit=args.time_limit,
        anchor=args.anchor,
        threads=args.threads,
        progress=report.level if staircase else None,
        on_iteration=report.iteration if staircase else None,
        on_phase=None if report is None else report.phase,
        eigensolver=args.eigensolver,
        memory_budget=None if args.memory_budget is None else args.memory_budget * 1e9,
    )
    if args.anchor is None and problem.world is None:
        result = _smallest_keys_at_identity(problem, result)
    return result


def _smallest_keys_at_identity(problem, result):
    """The CLI's default gauge: each connected component in the frame of its smallest key
    (R = I there), so that written rotations and poses start GTSAM's optimizer near a prior
    at the identity; the cost and the certificate do not depend on it."""
    import numpy as np

    from .methods import _fix_gauge

    _, labels = problem.components()
    isolated = set(result.isolated_keys.tolist())
    for label in np.unique(labels):
        members = np.flatnonzero(labels == label)
        a = members[np.argmin(problem.keys[members])]
        if problem.keys[a] not in isolated:
            result = _fix_gauge(result, problem, int(a))
    return result


def _solve_poses(args, problem, report):
    """``shonan solve --poses``: :func:`shonan_gtsam.poses.solve_poses` with the options,
    progress to ``report`` (a :class:`_Progress`, or None with --quiet) as the rotation
    path's: a line per level as it ends, LM steps and phases after a silence; in the frame
    of --anchor, by default of the smallest key unless priors fix the frame
    (:meth:`~shonan_gtsam.poses.PoseResult.in_frame`: R = I and t = 0 there, exactly)."""
    from .options import PoseOptions
    from .poses import solve_poses

    given = {"p_max": args.p_max} if args.p_max is not None else {}
    options = PoseOptions(
        rtol=args.rtol, atol=args.atol, time_limit=args.time_limit, threads=args.threads, **given
    )
    result = solve_poses(
        problem,
        options,
        progress=None if report is None else report.level,
        on_iteration=None if report is None else report.iteration,
        on_phase=None if report is None else report.phase,
    )
    if args.anchor is not None:
        return result.in_frame(args.anchor)
    return result if result.world_key is not None else result.in_frame(result.keys.min())


def _run_solve(args) -> int:
    import numpy as np

    from .datasets import FORMATS, VIEW_GRAPH, detect_format, read, resolve

    data = None
    try:
        path = resolve(args.input)
        errors = _output_errors(args, path)
        kind = detect_format(path)
        if FORMATS[kind].returns == VIEW_GRAPH:
            errors.append(
                f"{path} is a view graph ({FORMATS[kind].description}: relative "
                f"rotations, typically with outliers), not a pose graph; average it "
                f"robustly with `shonan robust {args.input}`"
            )
        if errors:
            print(f"shonan: error: {'; '.join(errors)}", file=sys.stderr)
            return BAD_INPUT
        if not args.quiet:
            print(f"reading {path} ...", file=sys.stderr, flush=True)
        problem: Problem | PoseProblem
        if args.poses:  # the solver's imports, after the first line
            from .poses import PoseProblem

            problem = PoseProblem.from_g2o(path)
        else:
            from .problem import Problem

            data = read(path, kind)
            problem = Problem.from_pose_graph(
                data, weights=args.weights, duplicates=args.duplicates
            )
    except (ValueError, FileNotFoundError) as error:
        print(f"shonan: error: {error}", file=sys.stderr)
        return BAD_INPUT
    errors = _option_errors(args, problem)
    if args.poses and args.anchor is not None and args.anchor not in set(problem.keys.tolist()):
        from .graph import key_text

        errors.append(f"--anchor {key_text(args.anchor)} is not a key of the graph")
    if errors:
        print(f"shonan: error: {'; '.join(errors)}", file=sys.stderr)
        return BAD_INPUT
    pairs = len(np.unique(np.sort(problem.edges, axis=1), axis=0))
    repeated = (
        f", {problem.m - pairs} repeated measurements of a pair kept as separate edges"
        if pairs < problem.m
        else ""
    )
    report = None if args.quiet else _Progress(cost="F(S,t)" if args.poses else "f(S)")
    if report is not None:
        what = f", SE({problem.d}) poses" if args.poses else ""
        report.say(f"{path}: n = {problem.n}, m = {problem.m}, d = {problem.d}{what}{repeated}")
    try:
        result = (_solve_poses if args.poses else _solve_rotations)(args, problem, report)
    except (ValueError, MemoryError) as error:  # e.g. C-RAveSS on a graph that is not a cycle
        print(f"shonan: error: {_cli_words(str(error))}", file=sys.stderr)
        return BAD_INPUT
    print(result.full_report() if args.report == "full" else result.brief_report(), flush=True)
    failure = _write_outputs(args, path, problem, result, data)
    if failure is not None:
        print(
            f"shonan: error: the solve finished, but writing its output failed: {failure}",
            file=sys.stderr,
        )
        return OUTPUT_FAILED
    return CERTIFIED if result.certified else NOT_CERTIFIED


def robust_report(result, problem) -> dict:
    """``shonan robust --summary-json``: the robust solve's summary, its inner problems, the
    final problem's :func:`shonan_gtsam.io.result_report` and the outlier edges (key pairs)."""
    from .graph import key_text
    from .io import result_report

    outliers = problem.keys[problem.edges[~result.inliers]]
    return {
        "method": result.method,
        "certified": bool(result.certified),
        "inliers": int(result.inliers.sum()),
        "m": int(len(result.inliers)),
        "n": int(len(result.keys)),
        "loss": float(result.loss),
        "summary": result.brief_report(),
        "iterations": [
            {
                **{
                    k: (v.name if hasattr(v, "name") else v)
                    for k, v in dataclasses.asdict(record).items()
                },
                "certified": record.certified,
            }
            for record in result.iterations
        ],
        "timings": {k: float(v) for k, v in result.timings.items()},
        "final": result_report(result.final),
        "outlier_edges": [[key_text(i), key_text(j)] for i, j in outliers.tolist()],
    }


def _run_robust(args) -> int:
    from .datasets import FORMATS, VIEW_GRAPH, detect_format, read_problem, resolve
    from .io import _finite_or_none, write_report, write_text
    from .options import RobustOptions, SolveOptions
    from .robust import solve_robust

    try:
        path = resolve(args.input)
        errors = _output_errors(args, path)
        if errors:
            print(f"shonan: error: {'; '.join(errors)}", file=sys.stderr)
            return BAD_INPUT
        kind = detect_format(path)
        problem = read_problem(path, kind)
    except (ValueError, FileNotFoundError) as error:
        print(f"shonan: error: {error}", file=sys.stderr)
        return BAD_INPUT
    if not args.quiet:
        what = (
            f"view graph ({FORMATS[kind].description}), kappa = 1"
            if FORMATS[kind].returns == VIEW_GRAPH
            else "pose graph"
        )
        print(f"{path}: n = {problem.n}, m = {problem.m}, d = {problem.d}, {what}", file=sys.stderr)
    try:
        options = RobustOptions(
            loss=args.loss,
            scheme=args.scheme,
            init=args.init,
            scale_deg=args.scale_deg,
            inlier_deg=args.inlier_deg,
            final=args.final,
            max_iterations=args.max_iterations,
            step_tol=args.step_tol,
            time_limit=args.time_limit,
            components=args.components,
            inner=SolveOptions(rtol=args.rtol, atol=args.atol, threads=args.threads),
        )
        result = solve_robust(
            problem, options, progress=None if args.quiet else _inner_progress(problem.m)
        )
    except (ValueError, MemoryError) as error:
        print(f"shonan: error: {_cli_words(str(error))}", file=sys.stderr)
        return BAD_INPUT
    print(result.brief_report(), flush=True)
    try:
        if args.summary_json is not None:
            report = _finite_or_none(robust_report(result, problem))
            write_text(args.summary_json, json.dumps(report, indent=2, allow_nan=False) + "\n")
        if args.rotations_csv is not None:
            write_report(
                args.rotations_csv,
                dataclasses.replace(result.final, keys=result.keys, rotations=result.rotations),
            )
    except (OSError, ValueError) as error:
        print(
            f"shonan: error: the solve finished, but writing its output failed: {error}",
            file=sys.stderr,
        )
        return OUTPUT_FAILED
    return CERTIFIED if result.certified else NOT_CERTIFIED


def _benchmarks(source_tree: Path):
    """The benchmarks' ``main`` (``shonan_bench``, kept out of the installed package): where
    it is importable (``PYTHONPATH=benchmarks``), else from the ``benchmarks/`` folder of
    ``source_tree`` (the repository of an editable install); None where neither has it."""
    try:
        from shonan_bench import main as bench_main

        return bench_main
    except ModuleNotFoundError as error:
        if error.name != "shonan_bench":
            raise
    folder = source_tree / "benchmarks"
    if not (folder / "shonan_bench" / "__init__.py").is_file():
        return None
    sys.path.append(str(folder))
    from shonan_bench import main as bench_main

    return bench_main


def _run_bench(argv: list, source_tree: Path) -> int:
    """``shonan bench ARGS``: the suite runner of :func:`_benchmarks`, or exit status 2 with
    one line saying where the benchmarks are."""
    bench_main = _benchmarks(source_tree)
    if bench_main is None:
        print(
            "shonan bench: the benchmarks are not installed with the package; they live in "
            "the repository's benchmarks/ folder: run `PYTHONPATH=benchmarks shonan bench "
            "SUITE` from the repository root (or install it with `pip install -e .`)",
            file=sys.stderr,
        )
        return 2
    bench_main(argv)
    return 0


def main(argv=None) -> int:
    """The ``shonan`` command. Ctrl-C prints one line, ``shonan: interrupted``, and returns
    :data:`INTERRUPTED` (130, the shell's 128 + SIGINT); outputs are written atomically
    (:func:`shonan_gtsam.io.atomic_output`), so an interrupted solve leaves none. An error
    raised after a SIGINT counts as the interruption: a signal that lands while a binding
    converts its arguments surfaces as that binding's TypeError, not KeyboardInterrupt."""
    interrupted = []

    def on_sigint(signum, frame):
        interrupted.append(signum)
        signal.default_int_handler(signum, frame)

    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, on_sigint) if main_thread else None
    try:
        argv = sys.argv[1:] if argv is None else list(argv)
        if argv[:1] == ["bench"]:  # its own parser: `shonan bench --help` lists the suites
            return _run_bench(argv[1:], Path(__file__).resolve().parents[1])
        parser = argparse.ArgumentParser(
            prog="shonan",
            description=DESCRIPTION,
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
        solve = _solve_parser(commands)
        _robust_parser(commands, options=argv[:1] == ["robust"])
        commands.add_parser(
            "bench", help="run a benchmark suite; `shonan bench --help` lists and describes them"
        )
        listing = commands.add_parser(
            "datasets", help="list the benchmark datasets: local file, source URL and SHA-256"
        )
        listing.add_argument("--data-dir", default=None, help="also search this directory first")
        args = parser.parse_args(argv)
        inapplicable = args.command == "solve" and args.poses and _pose_option_error(args)
        if inapplicable:
            solve.error(inapplicable)  # argparse's usage line, exit 2
        if args.command == "datasets":
            return _print_datasets(args.data_dir)
        if args.command == "robust":
            return _run_robust(args)
        return _run_solve(args)
    except Exception:
        if not interrupted:
            raise
        print("shonan: interrupted", file=sys.stderr, flush=True)
        return INTERRUPTED
    except KeyboardInterrupt:
        print("shonan: interrupted", file=sys.stderr, flush=True)
        return INTERRUPTED
    finally:
        if main_thread:
            signal.signal(signal.SIGINT, previous)


if __name__ == "__main__":
    sys.exit(main())
