"""RAveSS paper (001_…), Table 2: random cycle graphs (the Shonan Table 2 generator: poses on
a circle about z, random-axis perturbations with angles ~ N(0, sigma^2)).

The closed form C-RAveSS (Thm 4) certifies at machine precision: |lambda_0| <= 1e-12 (the
paper prints 1e-15, its eigensolver's tolerance; ours measure 1e-16 here) and it is the
certified optimum (the staircase's cost within its tolerance). Shonan's (SA, random start)
delta* = f(SA) - f(C-RAveSS) is within the paper's delta* for SA (1e-4 to 1e-1): it is at most
the certified tolerance max(1e-6 f, 1e-10 sum kappa), 1e-10 or less here. The seeds are 0..9
of the Shonan Table 2 checks (the paper averages 20 simulations); the same checks run on the
RAveSS authors' own cycle files (cycleN_0.5_SO3), where they are present.
"""

import pytest
from cycle_trials import CONFIGS, row_id, trials
from paper_values import RAVESS_TABLE2

import shonan_gtsam as sg
from conftest import local

pytestmark = pytest.mark.regression

#: |lambda_0| at machine precision.
MACHINE_LAMBDA = 1e-12
RTOL, ATOL = 1e-6, 1e-10


def certified_tolerance(optimum: float, m: int) -> float:
    """The default tolerance max(rtol f, atol sum kappa) of a unit-weight problem."""
    return max(RTOL * optimum, ATOL * m)


@pytest.mark.parametrize(
    "n, sigma", [pytest.param(*c, id=f"ravess-table2-{row_id(c)}") for c in CONFIGS]
)
def test_closed_form_certified_and_shonan_within_delta(n, sigma):
    rows = trials(n, sigma)
    assert all(t.certified and t.status == "CERTIFIED" for t in rows["C-RAveSS"])
    assert max(abs(t.lambda_min) for t in rows["C-RAveSS"]) <= MACHINE_LAMBDA
    deltas = [abs(t.cost - t.optimum) for t in rows["SA"]]
    assert max(deltas) <= RAVESS_TABLE2[(n, sigma)]["SA"][0]
    assert all(d <= certified_tolerance(t.optimum, n) for d, t in zip(deltas, rows["SA"]))


@pytest.mark.parametrize(
    "n", [pytest.param(n, id=f"ravess-table2-data-cycle{n}-sigma0.5") for n in (20, 50, 100, 200)]
)
def test_ravess_cycle_files(n):
    problem = sg.Problem.from_g2o(local(f"cycle{n}_0.5_SO3"), weights="unit")
    closed = sg.solve(problem, method="C-RAveSS")
    shonan = sg.solve(problem, method="SA", init="random", seed=0)
    assert closed.certified and abs(closed.lambda_min) <= MACHINE_LAMBDA
    delta = abs(shonan.cost - closed.cost)
    assert delta <= RAVESS_TABLE2[(n, 0.5)]["SA"][0]
    assert delta <= certified_tolerance(closed.cost, problem.m)
