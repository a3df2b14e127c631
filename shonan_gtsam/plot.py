"""Figures (matplotlib, the optional ``plot`` extra): the staircase of a solve, the
trajectory of a pose-graph solve, the time-vs-n curves of the Shonan paper's Table 2, and the
scaling benchmark's time vs n."""

from __future__ import annotations

from pathlib import Path


def _pyplot():
    """matplotlib.pyplot on the Agg backend, or an ImportError naming the extra."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as error:  # pragma: no cover - depends on the environment
        raise ImportError(
            "plots need matplotlib: `pip install matplotlib`, or "
            "`pip install '.[plot]'` in a clone of shonan_gtsam"
        ) from error
    return plt


def staircase_figure(result, path, title: str | None = None, dataset: str | None = None) -> Path:
    """Cost f(S) and lambda_min per level of ``result`` (one panel each), saved to ``path``.

    The title names ``dataset`` (when given), ``title`` (default: the method), the status, n
    and the final level. lambda_min (where its eigenpair was computed) and its proven lower
    bound are drawn on a symmetric log axis whose linear range and limits follow the data (a
    decade of margin either side), with one labelled tick per decade at most, so no label
    overlaps and no value sits on an edge.
    A single-level solve (one point per panel) has its values written beside the points:
    f, the proven lower bound and their gap, lambda_min and its proven lower bound, and the
    level's LM iterations and times.
    """
    plt = _pyplot()
    levels = result.levels
    p = [level.p for level in levels]
    figure, (top, bottom) = plt.subplots(2, 1, sharex=True, figsize=(6.4, 5.2))
    single = len(levels) == 1
    style = dict(marker="o") if not single else dict(marker="o", markersize=9)
    top.plot(p, [level.cost for level in levels], **style, label="f(S) at the level")
    top.axhline(result.lower_bound, color="gray", linestyle="--", label="proven lower bound")
    top.set_ylabel("f(S)")
    top.legend(fontsize=8)
    lam = [level.lambda_min for level in levels]
    low = [float(level.lambda_lower) for level in levels]
    if any(value == value for value in lam):  # NaN where no eigenpair was computed
        bottom.plot(p, lam, **style, label="lambda_min(C)")
    bottom.plot(p, low, linestyle="--", marker="v", label="proven lower bound")
    bottom.axhline(0.0, color="gray", linewidth=0.5)
    _symlog_axis(bottom, lam + low)
    bottom.set_xticks(p)
    bottom.set_xlim(min(p) - 0.5, max(p) + 0.5)
    bottom.set_xlabel("level p")
    bottom.set_ylabel("eigenvalue")
    bottom.legend(fontsize=8)
    if single:
        top.annotate(
            f"f = {levels[0].cost:.6g}",
            (p[0], levels[0].cost),
            textcoords="offset points",
            xytext=(10, 8),
            va="bottom",
            fontsize=8,
        )
        if lam[0] == lam[0]:  # NaN where no eigenpair was computed
            bottom.annotate(
                f"lambda_min = {lam[0]:.2e}",
                (p[0], lam[0]),
                textcoords="offset points",
                xytext=(10, 0),
                va="center",
                fontsize=8,
            )
        if low[0] == low[0]:  # NaN on the iterative path: nothing proven
            bottom.annotate(
                f"proven lower bound = {low[0]:.2e}",
                (p[0], low[0]),
                textcoords="offset points",
                xytext=(10, 0),
                va="center",
                fontsize=8,
            )
        level = levels[0]
        top.text(
            0.02,
            0.04,
            f"one level, p = {level.p}: {level.iterations} LM iterations "
            f"({level.seconds_lm:.3g} s), certificate {level.seconds_eig:.3g} s\n"
            f"f - proven lower bound = {result.suboptimality:.3g} "
            f"({result.relative_suboptimality:.2g} relative)",
            transform=top.transAxes,
            fontsize=8,
            va="bottom",
            bbox=dict(boxstyle="round", facecolor="white", alpha=0.8),
        )
    name = f"{dataset}: " if dataset else ""
    figure.suptitle(
        f"{name}{title or result.method}, n = {len(result.keys)}\n{result.status.value}", fontsize=9
    )
    return _save(figure, path)


def trajectory_figure(result, edges, path, dataset: str | None = None) -> Path:
    """The positions t_i of a :class:`~shonan_gtsam.poses.PoseResult` as points, and each
    measurement as a thin line between its poses: odometry (edges between consecutive keys)
    blue, the other edges (loop closures) orange; x-y in 2D, a 3D view in 3D, equal
    scales on every axis. ``edges`` (m, 2) are indices into the result's poses
    (:attr:`PoseProblem.edges`). The title names ``dataset`` (when given), the status, n, m,
    F and the proven bound on F - F*. Saved to ``path``."""
    import numpy as np

    plt = _pyplot()
    t = np.asarray(result.translations, dtype=float)
    edges = np.asarray(edges)
    d = t.shape[-1]
    keys = np.asarray(result.keys)
    odometry = np.abs(keys[edges[:, 0]] - keys[edges[:, 1]]) == 1
    segments = t[edges]  # (m, 2, d)
    figure = plt.figure(figsize=(7, 6.4))
    if d == 3:
        from mpl_toolkits.mplot3d.art3d import Line3DCollection

        axis = figure.add_subplot(projection="3d")
        lines = Line3DCollection
    else:
        from matplotlib.collections import LineCollection

        axis = figure.add_subplot()
        lines = LineCollection
    for chosen, color, width, label in (
        (odometry, "C0", 0.6, "odometry"),
        (~odometry, "C1", 0.4, "loop closures"),
    ):
        if chosen.any():
            axis.add_collection(
                lines(
                    segments[chosen],
                    colors=color,
                    linewidths=width,
                    label=f"{label} ({int(chosen.sum())})",
                )
            )
    axis.scatter(
        *t.T,
        s=0.6,
        color="k",
        label=f"poses ({len(t)})",
        **(dict(depthshade=False) if d == 3 else dict(zorder=3)),
    )
    low, high = t.min(axis=0), t.max(axis=0)
    centre, half = (low + high) / 2, max(float((high - low).max()) / 2, 1e-9) * 1.05
    for k, name in enumerate("xyz"[:d]):
        getattr(axis, f"set_{name}lim")(centre[k] - half, centre[k] + half)
        getattr(axis, f"set_{name}label")(name)
    if d == 3:
        axis.set_box_aspect((1, 1, 1))
    else:
        axis.set_aspect("equal")
    axis.legend(fontsize=8, loc="upper right", markerscale=6)
    name = f"{dataset}: " if dataset else ""
    figure.suptitle(
        f"{name}SE({d}) poses, n = {len(t)}, m = {len(edges)}: "
        f"{result.status.value}\nF = {result.cost:.9g}, F - F* <= "
        f"{result.suboptimality:.3g}, p = {result.p}",
        fontsize=9,
    )
    return _save(figure, path)


def _symlog_axis(axis, values) -> None:
    """A symlog y axis fitted to the finite ``values`` (NaN: not computed): linear within a
    tenth of the smallest nonzero magnitude, limits a decade beyond the extremes, ticks at 0
    and at most 5 decades a side."""
    import math

    from matplotlib.ticker import FixedLocator

    values = [v for v in values if math.isfinite(v)] or [0.0]
    magnitudes = [abs(v) for v in values if v != 0 and math.isfinite(v)]
    threshold = max(min(magnitudes, default=1e-12), 1e-300) / 10
    axis.set_yscale("symlog", linthresh=threshold)
    top, bottom = max(max(values), 0.0), min(min(values), 0.0)
    axis.set_ylim(
        -10 * abs(bottom) - threshold if bottom < 0 else -threshold,
        10 * top + threshold if top > 0 else threshold,
    )
    first = math.ceil(math.log10(threshold)) + 1
    last = math.floor(math.log10(max(magnitudes, default=1.0))) + 1
    step = max(1, math.ceil((last - first + 1) / 5))
    decades = [10.0**k for k in range(last, first - 1, -step)]
    ticks = ([-x for x in decades] if bottom < 0 else []) + [0.0] + (decades if top > 0 else [])
    axis.yaxis.set_major_locator(FixedLocator(sorted(ticks)))
    axis.yaxis.set_minor_locator(FixedLocator([]))


def table2_time_figure(rows, path, published) -> Path:
    """Mean time over all runs against n, one panel per sigma and one curve per method, from
    summary rows of the Table 2 trials (``shonan_bench.paper.summarize``: n, sigma, method,
    seconds_all); the published times dashed, ``published`` being (n, sigma) -> method ->
    (error %, time s, success %) as the Shonan paper's Table 2 (averaged over its successful
    runs; None where it has no time). Saved to ``path``."""
    plt = _pyplot()
    sigmas = sorted({r["sigma"] for r in rows})
    methods = list(dict.fromkeys(r["method"] for r in rows))
    figure, axes = plt.subplots(
        1, len(sigmas), sharey=True, figsize=(5 * len(sigmas), 4), squeeze=False
    )
    for axis, sigma in zip(axes[0], sigmas):
        for k, method in enumerate(methods):
            ours = sorted(
                (r["n"], r["seconds_all"])
                for r in rows
                if r["sigma"] == sigma and r["method"] == method
            )
            (line,) = axis.plot(*zip(*ours), "o-", color=f"C{k}", label=f"{method} (this run)")
            paper = sorted(
                (n, row[method][1])
                for (n, s), row in published.items()
                if s == sigma and method in row and row[method][1] is not None
            )
            if paper:
                axis.plot(
                    *zip(*paper),
                    "s--",
                    color=line.get_color(),
                    alpha=0.6,
                    label=f"{method} (paper)",
                )
        axis.set_xscale("log")
        axis.set_yscale("log")
        sizes = sorted({n for n, _ in published})
        axis.set_xticks(sizes, [str(n) for n in sizes], minor=False)
        axis.xaxis.set_minor_locator(plt.NullLocator())
        axis.set_xlabel("n")
        axis.set_title(f"sigma = {sigma}")
    axes[0][0].set_ylabel("mean time [s]")
    axes[0][-1].legend(fontsize=7)
    figure.suptitle(
        "Shonan Table 2: cycle graphs from random starts, mean time over all runs", fontsize=9
    )
    return _save(figure, path)


def staircase_traces_figure(trials, path, title: str = "") -> Path:
    """The staircase of each trial (``shonan_bench.paper.Trial`` with ``levels``), one
    line per run and one colour per method: relative excess (f(S) - f*) / f* and
    lambda_min per level p. Saved to ``path``."""
    plt = _pyplot()
    figure, (top, bottom) = plt.subplots(2, 1, sharex=True, figsize=(6, 5))
    methods = list(dict.fromkeys(t.method for t in trials if t.levels))
    for k, method in enumerate(methods):
        for n, trial in enumerate(t for t in trials if t.method == method and t.levels):
            p, cost, lam = zip(*trial.levels)
            label = method if n == 0 else None
            excess = [(c - trial.optimum) / abs(trial.optimum) for c in cost]
            top.plot(p, excess, "o-", color=f"C{k}", alpha=0.5, label=label)
            bottom.plot(p, lam, "o-", color=f"C{k}", alpha=0.5, label=label)
    from matplotlib.ticker import MaxNLocator

    for axis in (top, bottom):
        _symlog_axis(axis, [y for line in axis.get_lines() for y in line.get_ydata()])
        axis.axhline(0.0, color="gray", linewidth=0.5)
    top.set_ylabel("(f(S) - f*) / f*")
    top.legend(
        fontsize=7, ncol=len(methods), loc="lower center", bbox_to_anchor=(0.5, 1.0), frameon=False
    )
    bottom.xaxis.set_major_locator(MaxNLocator(integer=True))
    bottom.set_xlabel("level p")
    bottom.set_ylabel("lambda_min(C)")
    figure.suptitle(title)
    return _save(figure, path)


def scaling_figure(report: dict, path) -> Path:
    """Time of the whole call (read + solve) against n, log-log, of a
    ``shonan_bench.scale.bench_scale`` report: one colour per family, ours solid and
    GTSAM dashed, the fitted exponent in each label. Saved to ``path``."""
    plt = _pyplot()
    exponents = {
        (e["family"], e["solver"]): e["exponent"]
        for e in report["exponents"]
        if e["quantity"] == "total"
    }
    figure, axis = plt.subplots(figsize=(7, 4.8))
    families = list(dict.fromkeys(c["family"] for c in report["cases"]))
    for k, family in enumerate(families):
        for solver, style in (("ours", "o-"), ("gtsam", "s--")):
            done = sorted(
                (c["n"], c["total"])
                for c in report["cases"]
                if (c["family"], c["solver"]) == (family, solver) and "total" in c
            )
            if not done:
                continue
            slope = exponents.get((family, solver))
            label = f"{report['families'].get(family, family)}, {solver}" + (
                f" (n^{slope:.2f})" if slope is not None else ""
            )
            axis.plot(*zip(*done), style, color=f"C{k}", label=label)
    axis.set_xscale("log")
    axis.set_yscale("log")
    sizes = sorted({c["n"] for c in report["cases"]})
    axis.set_xticks(sizes, [f"{n:,}" for n in sizes], minor=False)
    axis.xaxis.set_minor_locator(plt.NullLocator())
    axis.set_xlabel("n (nodes)")
    axis.set_ylabel("time, read + solve [s]")
    axis.set_title("shonan bench scale: time vs n", fontsize=10)
    axis.grid(True, which="both", alpha=0.3)
    axis.legend(fontsize=7)
    return _save(figure, path)


def _save(figure, path) -> Path:
    """``figure`` laid out, written to ``path`` (100 dpi) and closed; the path."""
    figure.tight_layout()
    path = Path(path)
    figure.savefig(path, dpi=100)
    _pyplot().close(figure)
    return path
