"""The papers' synthetic experiments: protocols, success criteria and published values.

Shonan Table 2 (Sec. 5.2) and RAveSS Table 2 (Sec. 6.2) both use cycle graphs: n poses on a
circular trajectory, measurements perturbed by random-axis rotations with angles ~ N(0,
sigma^2) (:func:`shonan_gtsam.synthetic.cycle_graph`), and random initial rotations with
angles uniform in (-pi, pi) (:func:`shonan_gtsam.synthetic.random_initialization`). The
Shonan paper counts a run as a success when it is "certified by the minimum eigenvalue
lambda_min >= -1e-4, or within 5% of the optimal cost", and reports the relative error of the
cost against the optimum, averaged over 5 runs.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .methods import solve
from .result import Result
from .synthetic import cycle_graph, random_initialization

#: Shonan paper, Table 2: (n, sigma) -> method -> (error %, time s, success %); None = nan.
SHONAN_TABLE2 = {
    (20, 0.2): {"SA": (0.000, 0.030, 100), "BD": (1.397, 0.374, 60), "LM": (-0.001, 0.003, 80)},
    (20, 0.5): {"SA": (0.000, 0.037, 100), "BD": (0.014, 0.446, 40), "LM": (-0.001, 0.004, 20)},
    (50, 0.2): {"SA": (0.000, 0.141, 100), "BD": (0.291, 6.261, 60), "LM": (-0.039, 0.011, 20)},
    (50, 0.5): {"SA": (0.000, 0.194, 100), "BD": (-7.472, 6.823, 60), "LM": (-0.008, 0.014, 40)},
    (100, 0.2): {"SA": (0.000, 0.403, 100), "BD": (None, None, 0), "LM": (-0.014, 0.016, 20)},
    (100, 0.5): {"SA": (0.000, 0.373, 100), "BD": (3.912, 32.982, 20), "LM": (-0.142, 0.023, 60)},
    (200, 0.2): {"SA": (0.000, 1.275, 100), "BD": (None, None, 0), "LM": (-0.102, 0.049, 60)},
    (200, 0.5): {"SA": (0.000, 1.845, 100), "BD": (None, None, 0), "LM": (-0.293, 0.046, 40)},
}

#: RAveSS paper, Table 2: (n, sigma) -> method -> (|lambda_0| or mean delta*, mean time s);
#: None where the extracted table has no number. delta* = f(method) - f(C-RAveSS) (orders
#: of magnitude, as printed).
RAVESS_TABLE2 = {
    (20, 0.2): {"C-RAveSS": (1e-15, None), "SA": (1e-4, None), "BD": (1e-3, None)},
    (20, 0.5): {"C-RAveSS": (1e-15, 0.00007), "SA": (1e-4, 0.12), "BD": (1e-3, 0.23)},
    (50, 0.2): {"C-RAveSS": (1e-15, 0.00008), "SA": (1e-3, None), "BD": (1e-3, 4.48)},
    (50, 0.5): {"C-RAveSS": (1e-15, None), "SA": (1e-2, 0.32), "BD": (1e-3, 6.80)},
    (100, 0.2): {"C-RAveSS": (1e-15, 0.00009), "SA": (1e-2, 0.42), "BD": (1e-3, 51.75)},
    (100, 0.5): {"C-RAveSS": (1e-15, 0.00009), "SA": (1e-2, 0.50), "BD": (1e-3, 96.19)},
    (200, 0.2): {"C-RAveSS": (1e-15, None), "SA": (1e-2, 0.74), "BD": (1e-3, None)},
    (200, 0.5): {"C-RAveSS": (1e-15, 0.00010), "SA": (1e-1, 1.10), "BD": (1e-3, None)},
}

#: The Shonan paper's success test (Sec. 5.2).
SUCCESS_LAMBDA, SUCCESS_RELATIVE_COST = -1e-4, 0.05


@dataclass
class Trial:
    """One method on one seeded cycle problem, measured against the certified optimum."""

    n: int
    sigma: float
    seed: int
    method: str
    cost: float
    optimum: float
    lambda_min: float
    certified: bool
    status: str
    seconds: float

    @property
    def error(self) -> float:
        """Relative cost error (f - f*) / f* (the tables' "error", as a fraction)."""
        return (self.cost - self.optimum) / self.optimum

    @property
    def success(self) -> bool:
        """lambda_min >= -1e-4 or within 5% of the optimal cost (Shonan Sec. 5.2)."""
        return self.lambda_min >= SUCCESS_LAMBDA or self.error <= SUCCESS_RELATIVE_COST


def table2_problem(n: int, sigma: float, seed: int):
    """(problem, random initial rotations) of one trial: the cycle graph and the paper's
    random start, both seeded by ``seed``."""
    problem, _ = cycle_graph(n, sigma, seed=seed)
    start = random_initialization(n, np.random.default_rng([seed, 1]))
    return problem, start


def _start(method: str, problem, start, seed: int) -> dict:
    """solve() arguments for the paper's random initialization of each method."""
    if method in ("SA", "SL", "SK", "S3", "S4", "S5"):
        return dict(init="random", seed=seed)     # Haar-random at p_min (Shonan Sec. 5)
    if method in ("LM", "BD"):
        return dict(init=start)                   # angles uniform in (-pi, pi)
    return {}


def run_trial(n: int, sigma: float, seed: int, methods, *, time_limit: float = 60.0,
              optimum: Result | None = None) -> list[Trial]:
    """Each method on the seeded trial, against C-RAveSS's certified closed-form optimum."""
    problem, start = table2_problem(n, sigma, seed)
    optimum = solve(problem, method="C-RAveSS") if optimum is None else optimum
    trials = []
    for method in methods:
        options = _start(method, problem, start, seed)
        if method == "BD":
            options["time_limit"] = time_limit
        result = solve(problem, method=method, **options)
        trials.append(Trial(n, sigma, seed, method, result.cost, optimum.cost,
                            result.lambda_min, result.certified, result.status.name,
                            result.timings["total"]))
    return trials


def run_trials(configs, methods, *, time_limit: float = 60.0, map=map) -> list[Trial]:
    """All trials of ``configs`` (iterable of (n, sigma, seed)); ``map`` may be a parallel
    map (e.g. a Dask client's), each call being independent and seeded."""
    def one(config):
        n, sigma, seed = config
        return run_trial(n, sigma, seed, methods, time_limit=time_limit)
    return [trial for trials in map(one, list(configs)) for trial in trials]


def summarize(trials: list[Trial]) -> list[dict]:
    """Per (n, sigma, method): relative error (%) and time averaged over the successful runs
    (the paper prints nan for both at 0% success, so it averaged over successes), the time
    over all runs, success and certified fractions, runs, and the Shonan paper's (error %,
    time, success %)."""
    groups: dict = {}
    for trial in trials:
        groups.setdefault((trial.n, trial.sigma, trial.method), []).append(trial)
    rows = []
    for (n, sigma, method), group in groups.items():
        good = [t for t in group if t.success]
        rows.append(dict(n=n, sigma=sigma, method=method, runs=len(group),
                         error=100 * float(np.mean([t.error for t in good])) if good else np.nan,
                         seconds=float(np.mean([t.seconds for t in good])) if good else np.nan,
                         seconds_all=float(np.mean([t.seconds for t in group])),
                         success=len(good) / len(group),
                         certified=float(np.mean([t.certified for t in group])),
                         paper=SHONAN_TABLE2.get((n, sigma), {}).get(method)))
    return rows
