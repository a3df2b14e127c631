"""Shonan paper (000_…), Table 2 (Sec. 5.2): synthetic cycle graphs, random initialization
(angles uniform in (-pi, pi); SA from a Haar-random point of SO(5)^n).

Success is the paper's criterion (:attr:`shonan_bench.paper.Trial.success`): certified by
lambda_min >= -1e-4, or within 5% of the optimal cost (the optimum being C-RAveSS's certified
closed form). Over the fixed seeds 0..9 of every row, SA succeeds 10 times out of 10 (the
paper: 100%) and LM 3 to 6 times (the paper: 20% to 80%), counts measured here and asserted
exactly. BD is slower than SA for n >= 50 (the paper: "substantially slower"): the ratio of
mean times is measured in the same test; BD stops at a 1 s time limit, so its mean is a lower
bound on its time and the ratio a lower bound on the true ratio.
"""

import numpy as np
import pytest
from cycle_trials import CONFIGS, SEEDS, row_id, trials

from shonan_bench import paper

pytestmark = pytest.mark.regression

#: LM successes out of the 10 seeds, per row (measured here).
LM_SUCCESSES = {
    (20, 0.2): 4,
    (20, 0.5): 3,
    (50, 0.2): 6,
    (50, 0.5): 5,
    (100, 0.2): 3,
    (100, 0.5): 6,
    (200, 0.2): 6,
    (200, 0.5): 6,
}
#: BD's time limit in the timing check (s).
BD_TIME_LIMIT = 1.0
#: Seeds of the timing check.
TIMING_SEEDS = range(3)


@pytest.mark.parametrize(
    "n, sigma", [pytest.param(*c, id=f"shonan-table2-{row_id(c)}") for c in CONFIGS]
)
def test_success_rates(n, sigma):
    """SA 10/10 and LM the measured count, below 10, over seeds 0..9."""
    rows = trials(n, sigma)
    assert sum(t.success for t in rows["SA"]) == len(SEEDS)
    lm = sum(t.success for t in rows["LM"])
    assert lm == LM_SUCCESSES[(n, sigma)] < len(SEEDS)


BD_ROWS = [pytest.param(50, 0.5, id="shonan-table2-n50-sigma0.5")] + [
    pytest.param(n, sigma, id=f"shonan-table2-{row_id((n, sigma))}", marks=pytest.mark.slow)
    for n, sigma in CONFIGS
    if n >= 50 and (n, sigma) != (50, 0.5)
]


@pytest.mark.parametrize("n, sigma", BD_ROWS)
def test_bd_slower_than_sa(n, sigma):
    """mean time(BD) / mean time(SA) > 1 over seeds 0..2, both measured in this process."""
    runs = paper.run_trials(
        [(n, sigma, seed) for seed in TIMING_SEEDS], ["SA", "BD"], time_limit=BD_TIME_LIMIT
    )
    seconds = {m: np.mean([t.seconds for t in runs if t.method == m]) for m in ("SA", "BD")}
    assert seconds["BD"] / seconds["SA"] > 1
