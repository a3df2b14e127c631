"""The Table 2 cycle trials shared by the Shonan and RAveSS Table 2 checks: one run each of SA,
LM and C-RAveSS on the seeded problem (n, sigma, seed) for every seed of SEEDS, computed once
per (n, sigma) in a test session."""

import functools

from paper_values import SHONAN_TABLE2

from shonan_bench import paper

#: The fixed seed list of the Table 2 checks.
SEEDS = range(10)
#: The paper's table rows (n, sigma).
CONFIGS = list(SHONAN_TABLE2)


def row_id(config) -> str:
    n, sigma = config
    return f"n{n}-sigma{sigma}"


@functools.cache
def trials(n: int, sigma: float) -> dict:
    """method -> [Trial per seed] for SA, LM and C-RAveSS on the (n, sigma) row."""
    out = {}
    for trial in paper.run_trials([(n, sigma, seed) for seed in SEEDS], ["SA", "LM", "C-RAveSS"]):
        out.setdefault(trial.method, []).append(trial)
    return out
