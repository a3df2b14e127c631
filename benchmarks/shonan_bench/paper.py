"""The papers' experiments: problems, protocols and success criteria, and the published values
(:data:`PUBLISHED`) the report prints beside them.

Shonan paper (Dellaert, Rosen, Wu, Mahony, Carlone, "Shonan Rotation Averaging: Global
Optimality by Surfing SO(p)^n", ECCV 2020):

- Table 1 (Sec. 5.1): SA from a Haar-random point of SO(5)^n on the SLAM benchmarks,
  terminal level p, lambda_min at termination (>= -1e-4 required) and f_SDP.
  :func:`table1_problem` reads a file as the paper's GTSAM code did (every measurement kept,
  kappa = 1/sigma^2 on isotropic rotation noise and kappa = 1 elsewhere, see
  :meth:`Problem.from_pose_graph`), and f_SDP is GTSAM's cost 0.5 sum kappa ||.||^2, i.e.
  ``Problem.gtsam_error_from_cost`` of ours: smallGrid3D (the only graph whose published f_SDP is a
  certified optimum) gives 484.976, printed 4.850e2.
- Table 2 (Sec. 5.2): cycle graphs, n poses on a circular trajectory, measurements perturbed
  by random-axis rotations with angles ~ N(0, sigma^2)
  (:func:`shonan_gtsam.synthetic.cycle_graph`), random initial rotations with angles uniform
  in (-pi, pi) (:func:`shonan_gtsam.synthetic.random_initialization`). A run is a success when
  it is "certified by the minimum eigenvalue lambda_min >= -1e-4, or within 5% of the optimal
  cost" (:attr:`Trial.success`); error and time are averaged over 5 runs.
- Tables 3-7 (Sec. 5.3, App. C): YFCC structure-from-motion graphs (not distributed with the
  paper); App. C runs SA, SL, S3, S4, S5 and SK from 10 random initializations per graph and
  claims that SL is on par with or faster than SA (C.1). :func:`dataset_trials` runs that
  protocol on any graph at hand.

RAveSS paper (Moreira, Marques, Costeira, "Rotation Averaging in a Split Second: A Primal-Dual
Method and a Closed-Form for Cycle Graphs", ICCV 2021):

- Table 1: f* = -(3n + 2 sum tr(R~_ij R_j R_i^T)) at the optimum, kappa = 1, the first
  measurement per pair (:func:`ravess_problem`, :func:`ravess_objective`). The paper's
  garage and cubicle values come out when the measurements are built from the file's
  quaternions as printed, without re-normalizing them.
- Table 2: the closed-form C-RAveSS on cycle graphs (the Table 2 generator above), |lambda_0|
  at machine precision, and delta* = f(SA) - f(C-RAveSS) (orders of magnitude).
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shonan_gtsam import io
from shonan_gtsam.certificate import certificate_matrix, certify, certify_rotations, lambda_blocks
from shonan_gtsam.methods import PRESETS, solve
from shonan_gtsam.problem import Problem, duplicate_mask
from shonan_gtsam.result import Result
from shonan_gtsam.synthetic import cycle_graph, random_initialization

from .gtsam_peer import gtsam_from_problem, gtsam_staircase

#: The published values live with the regression tests that check them, in this repository's
#: tests/regression/paper_values.py; the lab reads them from there (and the report as
#: ``paper.SHONAN_TABLE1``, ...).
PUBLISHED = Path(__file__).resolve().parents[2] / "tests" / "regression"
if str(PUBLISHED) not in sys.path:
    sys.path.append(str(PUBLISHED))
from paper_values import RAVESS_TABLE1, RAVESS_TABLE2, SHONAN_TABLE1, SHONAN_TABLE2, SHONAN_YFCC  # noqa: E402,F401

#: The Shonan paper's success test (Sec. 5.2).
SUCCESS_LAMBDA, SUCCESS_RELATIVE_COST = -1e-4, 0.05

#: The pseudo-method name of GTSAM 4.3's ``gtsam.ShonanAveraging3`` in trials.
GTSAM = "GTSAM"
#: Level at which SA and GTSAM start (Shonan Sec. 5: "at level p = 5").
P_MIN = PRESETS["SA"]["p_min"]


@dataclass
class Trial:
    """One method from one seeded start, measured against the certified optimum.

    ``dataset`` is None for the synthetic cycles (then ``sigma`` is their noise level) and
    the registry name of a graph otherwise (then ``sigma`` is None). ``lambda_min`` is the
    method's own estimate at its last level (GTSAM's for GTSAM); ``certified`` is our proven
    bound's verdict on the returned rotations; ``p`` the terminal level; ``levels`` the
    staircase trace, (p, f(S), lambda_min) per level (a baseline's single certificate at
    p = d; empty for GTSAM); ``lambda_checked`` (GTSAM only) :func:`lifted_lambda` of its
    last lifted point, below -1e-4 where GTSAM's own lambda_min test passed wrongly.
    """

    n: int
    sigma: float | None
    seed: int
    method: str
    cost: float
    optimum: float
    lambda_min: float
    certified: bool
    status: str
    seconds: float
    p: int | None = None
    dataset: str | None = None
    levels: tuple = ()
    lambda_checked: float | None = None

    @property
    def false_certificate(self) -> bool:
        """The method's lambda_min passed the paper's test, but lambda_checked proves its
        lifted point has an eigenvalue below -1e-4 (GTSAM only)."""
        return (
            self.lambda_checked is not None
            and self.lambda_min >= SUCCESS_LAMBDA
            and self.lambda_checked < SUCCESS_LAMBDA
        )

    @property
    def error(self) -> float:
        """Relative cost error (f - f*) / f* (the tables' "error", as a fraction)."""
        return (self.cost - self.optimum) / self.optimum

    @property
    def success(self) -> bool:
        """lambda_min >= -1e-4 or within 5% of the optimal cost (Shonan Sec. 5.2)."""
        return self.lambda_min >= SUCCESS_LAMBDA or self.error <= SUCCESS_RELATIVE_COST


# ---------------------------------------------------------------------------- problems
def table1_problem(path) -> Problem:
    """A SLAM benchmark as the Shonan paper's Table 1 read it: every measurement, kappa =
    1/sigma^2 on edges with isotropic rotation noise and 1 elsewhere (``weights="isotropic"``
    of :meth:`Problem.from_pose_graph`)."""
    return Problem.from_g2o(path, weights="isotropic")


def table2_problem(n: int, sigma: float, seed: int):
    """(problem, random initial rotations) of one trial: the cycle graph and the paper's
    random start, both seeded by ``seed``."""
    problem, _ = cycle_graph(n, sigma, seed=seed)
    return problem, random_start(n, seed)


def random_start(n: int, seed: int) -> np.ndarray:
    """The papers' random initial rotations for trial ``seed`` (angles uniform in (-pi, pi))."""
    return random_initialization(n, np.random.default_rng([seed, 1]))


def ravess_problem(path) -> tuple[Problem, np.ndarray]:
    """(problem, quaternion norms) of RAveSS Table 1: kappa = 1, the first measurement per
    pair; the norms (one per kept edge) are those of the file's quaternions as printed."""
    data = io.read_pose_graph(path)
    problem = Problem.from_pose_graph(data, weights="unit", duplicates="first")
    return problem, data.quaternion_norms[duplicate_mask(data.edges, "first")]


def ravess_objective(problem: Problem, R: np.ndarray, norms: np.ndarray | None = None) -> float:
    """RAveSS Table 1's f = -(d n + 2 sum tr(R~_ij R_j R_i^T)) at rotations R (its convention;
    in ours the trace is tr(R_j^T R_i R_ij)).

    With ``norms`` the measurement of each edge is the matrix the quaternion formula gives for
    the quaternion as printed, q = s q^ with s = |q|: M = (1 - s^2) I + s^2 R(q^) (each entry
    of the formula is quadratic in q and equals the identity's at q = 0); without, the
    re-normalized rotation R(q^), where f equals
    ``problem.ravess_objective_from_cost(problem.cost(R))``.
    """
    i, j = problem.edges.T
    measured = problem.rotations
    if norms is not None:
        s2 = (norms**2)[:, None, None]
        measured = (1 - s2) * np.eye(problem.d) + s2 * measured
    traces = np.einsum("mba,mbc,mca->m", R[j], R[i], measured)
    return -(problem.d * problem.n + 2 * float(traces.sum()))


# ---------------------------------------------------------------------------- solvers
def run_gtsam(
    problem: Problem,
    init: np.ndarray,
    *,
    p_min: int = P_MIN,
    p_max: int = 30,
    rtol: float = 1e-6,
    atol: float = 1e-14,
) -> tuple[Result, float, float, int, float]:
    """GTSAM 4.3's ``ShonanAveraging3.run(initial, p_min, p_max)`` from rotations ``init``
    (GTSAM lifts them to SO(p_min)), in :func:`shonan_bench.gtsam_peer.gtsam_parameters`,
    through :func:`~shonan_bench.gtsam_peer.gtsam_staircase` (the same calls as ``run``).

    Returns (result, lambda_min, seconds, p, lambda_checked): the rotations certified as every
    method's are (:func:`certify_rotations`), the lambda_min GTSAM reports at its last level
    p, the time of its staircase alone (its own eigenvalue test included; building the object
    excluded, as reading the problem is for ours), and :func:`lifted_lambda` of its last
    lifted point.
    """
    shonan = gtsam_from_problem(problem)
    start = time.perf_counter()
    run = gtsam_staircase(shonan, init, p_min, p_max)
    seconds = time.perf_counter() - start
    R = np.array([run.values.atRot3(k).matrix() for k in range(problem.n)])
    return (
        certify_rotations(problem, R, GTSAM, rtol=rtol, atol=atol),
        run.lambda_min,
        seconds,
        run.p,
        lifted_lambda(problem, run.lifted),
    )


def lifted_lambda(problem: Problem, S: np.ndarray) -> float:
    """An upper bound on lambda_min(C(S)) of a lifted point S (n, p, d) (Shonan eq. 21): the
    Rayleigh quotient v^T C v / v^T v of our certificate's eigenvector. A value below -1e-4
    proves that an eigenvalue test passing S at that threshold was wrong."""
    L = problem.laplacian()
    C = certificate_matrix(L, lambda_blocks(problem, S, L))
    v = certify(problem, S, slack=-SUCCESS_LAMBDA * problem.d * problem.n, L=L).eigenvector
    v = v.ravel()
    return float(v @ (C @ v) / (v @ v))


def _start(method: str, start: np.ndarray, seed: int) -> dict:
    """solve() arguments of the paper's protocol for each method: its random start, and for
    the staircase the eigenpair at every level (lambda_min is reported)."""
    if method in PRESETS:  # Haar-random at p_min (Shonan Sec. 5)
        return dict(init="random", seed=seed, eigenpair=True)
    if method in ("LM", "BD"):
        return dict(init=start)  # angles uniform in (-pi, pi)
    return {}


def run_method(
    problem: Problem,
    method: str,
    start: np.ndarray,
    seed: int,
    optimum: float,
    *,
    time_limit: float = 60.0,
    **ids,
) -> Trial:
    """One method (a solve() method or :data:`GTSAM`) from the trial's start, as a Trial
    against the optimal cost ``optimum``; ``ids`` are the Trial's n, sigma and dataset."""
    if method == GTSAM:
        result, lambda_min, seconds, p, lambda_checked = run_gtsam(problem, start)
        levels = ()
    else:
        lambda_checked = None
        options = _start(method, start, seed)
        if method in ("BD", "RAveSS"):  # the protocol caps their time
            options["time_limit"] = time_limit
        result = solve(problem, method=method, **options)
        lambda_min, seconds, p = result.lambda_min, result.timings["total"], result.p
        levels = tuple((r.p, r.cost, r.lambda_min) for r in result.levels)
    return Trial(
        seed=seed,
        method=method,
        cost=result.cost,
        optimum=optimum,
        lambda_min=lambda_min,
        certified=result.certified,
        status=result.status.name,
        seconds=seconds,
        p=p,
        levels=levels,
        lambda_checked=lambda_checked,
        **ids,
    )


# ---------------------------------------------------------------------------- protocols
def run_trial(
    n: int,
    sigma: float,
    seed: int,
    methods,
    *,
    time_limit: float = 60.0,
    optimum: Result | None = None,
) -> list[Trial]:
    """Each method on the seeded Table 2 trial, against C-RAveSS's certified closed-form
    optimum (``"C-RAveSS"`` may itself be one of the methods)."""
    problem, start = table2_problem(n, sigma, seed)
    optimum = solve(problem, method="C-RAveSS") if optimum is None else optimum
    return [
        run_method(
            problem, method, start, seed, optimum.cost, time_limit=time_limit, n=n, sigma=sigma
        )
        for method in methods
    ]


def run_trials(configs, methods, *, time_limit: float = 60.0, map=map) -> list[Trial]:
    """All trials of ``configs`` (iterable of (n, sigma, seed)); ``map`` may be a parallel
    map (e.g. a Dask client's), each call being independent and seeded."""

    def table2_trials(config):
        n, sigma, seed = config
        return run_trial(n, sigma, seed, methods, time_limit=time_limit)

    return [trial for trials in map(table2_trials, list(configs)) for trial in trials]


def dataset_trials(
    name: str,
    problem: Problem,
    seeds,
    methods,
    *,
    optimum: float,
    time_limit: float = 60.0,
    map=map,
) -> list[Trial]:
    """App. C's protocol on one graph: each method from each seeded random start (Haar at
    p_min for the staircase presets, :func:`random_start` for LM, BD and GTSAM), against
    the certified optimal cost ``optimum``; ``map`` as in :func:`run_trials`."""

    def appendix_c_trials(seed):
        start = random_start(problem.n, seed)
        return [
            run_method(
                problem,
                method,
                start,
                seed,
                optimum,
                time_limit=time_limit,
                n=problem.n,
                sigma=None,
                dataset=name,
            )
            for method in methods
        ]

    return [trial for trials in map(appendix_c_trials, list(seeds)) for trial in trials]


def summarize(trials: list[Trial]) -> list[dict]:
    """Per (dataset, n, sigma, method): relative error (%) and time averaged over the
    successful runs (the paper prints nan for both at 0% success, so it averaged over
    successes), the min and max time over successes (App. C), the time over all runs,
    success, certified and false-certificate fractions, runs, and the Shonan paper's Table 2
    (error %, time, success %) where it has the row."""
    groups: dict = {}
    for trial in trials:
        groups.setdefault((trial.dataset, trial.n, trial.sigma, trial.method), []).append(trial)
    rows = []
    for (dataset, n, sigma, method), group in groups.items():
        good = [t for t in group if t.success]
        times = [t.seconds for t in good]
        rows.append(
            dict(
                dataset=dataset,
                n=n,
                sigma=sigma,
                method=method,
                runs=len(group),
                error=100 * float(np.mean([t.error for t in good])) if good else np.nan,
                seconds=float(np.mean(times)) if good else np.nan,
                seconds_min=min(times, default=np.nan),
                seconds_max=max(times, default=np.nan),
                seconds_all=float(np.mean([t.seconds for t in group])),
                success=len(good) / len(group),
                certified=float(np.mean([t.certified for t in group])),
                false_certificates=float(np.mean([t.false_certificate for t in group])),
                paper=None if dataset else SHONAN_TABLE2.get((n, sigma), {}).get(method),
            )
        )
    return rows
