"""Figures (matplotlib, the optional ``plot`` extra): the staircase of a solve."""
from __future__ import annotations

from pathlib import Path


def staircase_figure(result, path) -> Path:
    """Cost f(S) and lambda_min per level of ``result`` (one panel each), saved to ``path``."""
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as error:   # pragma: no cover - depends on the environment
        raise ImportError("plots need matplotlib: pip install 'shonan_gtsam[plot]'") from error
    levels = result.levels
    p = [level.p for level in levels]
    figure, (top, bottom) = plt.subplots(2, 1, sharex=True, figsize=(6, 5))
    top.plot(p, [level.cost for level in levels], "o-")
    top.axhline(result.lower_bound, color="gray", linestyle="--", label="proven lower bound")
    top.set_ylabel("f(S)")
    top.legend()
    bottom.plot(p, [level.lambda_min for level in levels], "o-", label="lambda_min(C)")
    bottom.plot(p, [level.lambda_lower for level in levels], "v--", label="proven lower bound")
    bottom.axhline(0.0, color="gray", linewidth=0.5)
    bottom.set_yscale("symlog", linthresh=1e-12)
    bottom.set_xticks(p)
    bottom.set_xlabel("level p")
    bottom.set_ylabel("eigenvalue")
    bottom.legend()
    figure.suptitle(f"{result.method}: {result.status.value}")
    figure.tight_layout()
    path = Path(path)
    figure.savefig(path, dpi=100)
    plt.close(figure)
    return path
