"""Shonan paper (000_…), App. C (Tables 4-7) protocol on the SLAM graphs at hand: SA, SL, S3,
S4, S5 and SK from 10 random initializations (seeds 0..9; Haar-random at each preset's p_min),
success fractions, and App. C.1's claim that SL is "always either on par or much faster than
SA", as the ratio of mean times measured in this process.

The paper's graphs (YFCC) are not distributed; its graphs read as in Table 1
(:func:`shonan_bench.paper.table1_problem`) stand in. Success is the paper's criterion
(:attr:`shonan_bench.paper.Trial.success`); every run counted a success here is also certified
by our proven bound. "On par" is SL's mean time at most 1.25 times SA's
(:data:`shonan_bench.report.ON_PAR`). On smallGrid3D every variant succeeds from every start
and SL is on par. On parking-garage the claim does not reproduce: S3 and S4 never reach the
global minimum from a random start (the paper's YFCC graphs mostly do, which is what makes
SL fast there), so SL climbs p = 3, 4, 5 with a full local solve at each level, while SA
starts at p = 5, where S5 succeeds every time: SL is about ten times slower. SK runs on
smallGrid3D only: on parking-garage one SK run did not converge at p = 5 within 200 LM
iterations (118 s).
"""

import functools

import numpy as np
import pytest

import shonan_gtsam as sg
from conftest import local
from shonan_bench import paper, report

pytestmark = pytest.mark.regression

SEEDS = range(10)
#: Successes out of the 10 starts (measured here): graph -> method -> count.
SUCCESSES = {
    "smallGrid3D": {"SA": 10, "SL": 10, "S3": 10, "S4": 10, "S5": 10, "SK": 10},
    "parking-garage": {"SA": 10, "SL": 10, "S3": 0, "S4": 0, "S5": 10},
}
#: Whether App. C.1's SL-vs-SA claim holds on the graph (module docstring).
SL_ON_PAR = {"smallGrid3D": True, "parking-garage": False}
SLOW = {("smallGrid3D", "SK"), *(("parking-garage", m) for m in SUCCESSES["parking-garage"])}
SHORT = {"smallGrid3D": "smallGrid", "parking-garage": "garage"}


def row(name, method=None):
    label = f"shonan-appC-{SHORT[name]}" + (f"-{method}" if method else "")
    slow = (name, method) in SLOW or (method is None and name == "parking-garage")
    args = (name,) if method is None else (name, method)
    return pytest.param(*args, id=label, marks=[pytest.mark.slow] if slow else [])


@functools.cache
def problem_and_optimum(name):
    problem = paper.table1_problem(local(name))
    return problem, sg.solve(problem).cost


def trials(name, method):
    """The 10 runs of ``method``; SA to S5 run interleaved, one start at a time, so that
    their times share the machine's conditions (SK, slow, runs apart)."""
    group = ("SK",) if method == "SK" else tuple(m for m in SUCCESSES[name] if m != "SK")
    return [t for t in group_trials(name, group) if t.method == method]


@functools.cache
def group_trials(name, methods):
    problem, optimum = problem_and_optimum(name)
    return paper.dataset_trials(name, problem, SEEDS, list(methods), optimum=optimum)


@pytest.mark.parametrize(
    "name, method", [row(name, method) for name, counts in SUCCESSES.items() for method in counts]
)
def test_success_fraction(name, method):
    runs = trials(name, method)
    assert sum(t.success for t in runs) == SUCCESSES[name][method]
    assert all(t.certified for t in runs if t.success)


@pytest.mark.parametrize("name", [row(name) for name in SL_ON_PAR])
def test_sl_on_par_with_sa(name):
    """mean time(SL) / mean time(SA) <= 1.25 where the claim holds, above it where not."""
    seconds = {m: np.mean([t.seconds for t in trials(name, m)]) for m in ("SA", "SL")}
    assert (seconds["SL"] / seconds["SA"] <= report.ON_PAR) == SL_ON_PAR[name]
