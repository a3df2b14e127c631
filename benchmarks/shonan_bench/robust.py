"""``shonan bench robust``: robust rotation averaging on SfM view graphs with outliers.

Synthetic graphs (:func:`bench_robust`): per size n (``synthetic.sfm_graph``: n cameras,
10 n edges), inlier noise model and sigma (degrees), outlier kind and fraction, each method
runs once on the same graph: median and mean angular error after the robust alignment and
the AUC@1/5/10 degrees of the relative rotation errors
(:func:`shonan_gtsam.accuracy.accuracy`), wall time and this process's CPU time
(``time.process_time``; run with ``OMP_NUM_THREADS=1 SHONAN_GTSAM_THREADS=1`` for one thread
everywhere). Methods: each robust variant (:func:`shonan_gtsam.robust.solve_robust`;
``-weighted``: ``final="weighted"``; :data:`DEFAULT_VARIANT` is the default configuration),
the plain certified SL solve (its staircase stops climbing after :data:`TIME_LIMIT`
seconds), SL on the inlier edges alone (the oracle the 50 % target refers to), and the peers
below:

- pytheia's ``RobustRotationEstimator`` (Chatterjee-Govindu L1 then IRLS with Geman-McClure
  at 5 degrees): its ``TwoViewInfo.rotation_2`` is our R_ij^T (angle-axis) and it returns
  world-to-camera rotations, both checked against ground truth; started from identity
  (``pytheia-robust``) and, as Theia's global pipeline starts it, from the rotations of a
  maximum spanning tree by weight (``pytheia-tree``: Theia's
  ``OrientationsFromMaximumSpanningTree`` by verified matches; ours,
  ``robust._maximum_spanning_tree``, by kappa);
- pycolmap's ``run_rotation_averaging`` (GLOMAP's rotation averaging: spanning tree, L1,
  IRLS with Geman-McClure at 5 degrees, edges above 10 degrees marked invalid), driven from
  relative rotations alone: a ``Reconstruction`` with one pinhole camera (a trivial rig) and
  one image per camera (a trivial frame), a ``PoseGraph`` with one edge per measurement whose
  ``cam2_from_cam1`` is R_ij^T (zero translation); the result is ``cam_from_world``, our
  R_i^T. Cameras it leaves unregistered count as missing. Given inlier counts (a COLMAP
  database), each edge's ``num_matches`` is its count and the reweighting
  ``INLIER_MATCH_COUNT``.

pytheia 1.2.1's ``HybridRotationEstimator`` is not driven: its binding
``EstimateRotationsWrapper(view_pairs, std::unordered_map<ViewId, Vector3d>& orientations)``
returns void and writes into its map argument, which pybind11 converts from a Python dict
into a temporary copy, so the estimate is discarded (it returns None and the dict is left
unchanged; no other entry point takes relative rotations).

On a view graph (:func:`bench_view_graph`: a 1DSfM ``EGs.txt``, e.g. Madrid_Metropolis, or a
COLMAP database, whose inlier counts are kappa for ours and the peers' weights; no ground
truth): per method the wall and CPU time, the inlier count (edges within ``inlier_deg`` at its
rotations), the robust loss sum rho_GM(r) at 5 degrees of its rotations (one yardstick for
every method), for ours the final inner problem's cost and certificate, and the median angular
distance between each pair of methods' rotations after alignment.
"""

from __future__ import annotations

import itertools
import json
import math
import time

import numpy as np

from shonan_gtsam import robust, solve, synthetic
from shonan_gtsam.accuracy import accuracy
from shonan_gtsam.problem import Problem

#: (loss, scheme, final) of every robust variant; --quick runs the first five.
VARIANTS = [
    ("gm", "irls", "inliers"),
    ("gm", "irls", "weighted"),
    ("tls", "gnc", "inliers"),
    ("huber", "irls", "inliers"),
    ("l1/2", "irls", "weighted"),
    ("cauchy", "irls", "inliers"),
    ("l1/2", "irls", "inliers"),
    ("gm", "gnc", "inliers"),
]
QUICK_VARIANTS = 5
FRACTIONS = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8)
SIZES, QUICK_SIZES = (100, 1000, 5000), (100, 1000)
SIGMAS_DEG, QUICK_SIGMAS_DEG = (1.0, 2.0, 5.0), (2.0,)
#: Seconds after which the plain SL baseline stops climbing the staircase (ours runs with
#: its own default time budget, ``robust.TIME_LIMIT``).
TIME_LIMIT = 10.0
#: The variant that is solve_robust's default configuration.
DEFAULT_VARIANT = "irls-gm-weighted"
OUTLIERS, NOISES = ("uniform",), ("axis-angle",)


def variant_name(loss: str, scheme: str, final: str) -> str:
    return f"{scheme}-{loss}" + ("-weighted" if final == "weighted" else "")


def chosen_variants(names=None, quick: bool = False) -> list[tuple]:
    """The (loss, scheme, final) of the variants named (:func:`variant_name`), in the order
    of :data:`VARIANTS`; by default all of them, or the first :data:`QUICK_VARIANTS` with
    ``quick``. ValueError for an unknown name."""
    if names is None:
        return VARIANTS[:QUICK_VARIANTS] if quick else list(VARIANTS)
    known = {variant_name(*v): v for v in VARIANTS}
    unknown = sorted(set(names) - set(known))
    if unknown:
        raise ValueError(f"unknown robust variants {unknown}; choose from {list(known)}")
    return [v for name, v in known.items() if name in set(names)]


def pytheia_robust(problem: Problem, counts=None, *, tree: bool = False) -> np.ndarray:
    """Rotations (ours: camera-to-world) from pytheia's RobustRotationEstimator, from
    identity, or with ``tree`` from a maximum spanning tree by kappa (module docstring;
    ``counts`` only as kappa already carries them)."""
    import pytheia as pt
    from scipy.spatial.transform import Rotation

    rotvecs = Rotation.from_matrix(np.swapaxes(problem.rotations, 1, 2)).as_rotvec()
    infos = {}
    for (i, j), rotvec in zip(problem.edges.tolist(), rotvecs):
        info = pt.sfm.TwoViewInfo()
        info.rotation_2 = rotvec
        infos[(i, j)] = info
    start = np.zeros((problem.n, 3))
    if tree:
        start = Rotation.from_matrix(
            np.swapaxes(robust._maximum_spanning_tree(problem), 1, 2)
        ).as_rotvec()
    estimator = pt.sfm.RobustRotationEstimator(pt.sfm.RobustRotationEstimatorOptions())
    out = estimator.EstimateRotations(infos, {k: start[k] for k in range(problem.n)})
    R = Rotation.from_rotvec(np.stack([out[k] for k in range(problem.n)])).as_matrix()
    return np.swapaxes(R, 1, 2)


def pycolmap_rotation_averaging(problem: Problem, counts=None) -> np.ndarray:
    """Rotations (ours; NaN for cameras it does not register) from pycolmap's
    ``run_rotation_averaging`` with default ``RotationEstimatorOptions``, or with
    ``counts`` (m,) inlier counts as ``num_matches`` and the ``INLIER_MATCH_COUNT``
    reweighting (module docstring)."""
    import pycolmap

    reconstruction = pycolmap.Reconstruction()
    reconstruction.add_camera_with_trivial_rig(
        pycolmap.Camera(
            model="SIMPLE_PINHOLE", width=640, height=480, params=[500.0, 320.0, 240.0], camera_id=1
        )
    )
    for k in range(problem.n):
        reconstruction.add_image_with_trivial_frame(
            pycolmap.Image(name=str(k), camera_id=1, image_id=k + 1)
        )
    graph = pycolmap.PoseGraph()
    for e, ((i, j), R) in enumerate(zip(problem.edges.tolist(), problem.rotations)):
        edge = pycolmap.PoseGraphEdge(pycolmap.Rigid3d(pycolmap.Rotation3d(R.T), np.zeros(3)))
        if counts is not None:
            edge.num_matches = int(counts[e])
        graph.add_edge(i + 1, j + 1, edge)
    options = pycolmap.RotationEstimatorOptions()
    if counts is not None:
        options.reweighting = pycolmap.RotationAveragingReweighting.INLIER_MATCH_COUNT
    rotations = np.full((problem.n, 3, 3), np.nan)
    if pycolmap.run_rotation_averaging(options, graph, reconstruction, []):
        for image_id in reconstruction.reg_image_ids():
            world = reconstruction.image(image_id).cam_from_world().rotation.matrix()
            rotations[image_id - 1] = world.T
    return rotations


#: The peers: name -> (package, (problem, counts=None) -> rotations).
PEERS = {
    "pytheia-robust": ("pytheia", pytheia_robust),
    "pytheia-tree": (
        "pytheia",
        lambda problem, counts=None: pytheia_robust(problem, counts, tree=True),
    ),
    "pycolmap": ("pycolmap", pycolmap_rotation_averaging),
}


def installed_peers(progress=print) -> dict:
    """name -> callable of the peers whose package is installed (the extra ``peers``); the
    others are named through ``progress``."""
    from importlib.util import find_spec

    found = {name: run for name, (package, run) in PEERS.items() if find_spec(package)}
    missing = sorted(set(PEERS) - set(found))
    if missing:
        progress(
            f"not installed, left out: {', '.join(missing)} (pip install 'shonan_gtsam[peers]')"
        )
    return found


def _ours(loss: str, scheme: str, final: str):
    """problem -> (rotations, extra row fields) of one robust variant."""

    def run(problem):
        result = robust.solve_robust(problem, loss=loss, scheme=scheme, final=final)
        return result.rotations, {
            "certified": result.certified,
            "inner_certified": result.inner_certified,
            "inner_problems": len(result.iterations),
            "robust_loss": result.loss,
            "result": result,
        }

    return run


def _sl(problem):
    result = solve(problem, method="SL", time_limit=TIME_LIMIT)
    return result.rotations, {
        "certified": result.certified,
        "status": result.status.name,
        "result": result,
    }


def _methods(variants: list[tuple], bad: np.ndarray | None, peers: dict, counts=None):
    """name -> (peer, callable problem -> (rotations, extra row fields)); the peers get the
    inlier ``counts`` when there are some."""
    methods = {variant_name(*v): (False, _ours(*v)) for v in variants}
    methods["SL"] = (False, _sl)
    if bad is not None:
        methods["SL-inliers-only"] = (False, lambda p: _sl(_inliers_only(p, bad)))
    for name, peer in peers.items():
        methods[name] = (True, lambda p, peer=peer: (peer(p, counts), {}))
    return methods


def _inliers_only(problem: Problem, bad: np.ndarray) -> Problem:
    keep = ~bad
    return Problem(
        problem.edges[keep], problem.rotations[keep], problem.weights[keep], problem.keys
    )


def _timed(run, problem):
    """(rotations, extra fields with ``cpu_seconds``, wall seconds) of one method."""
    start, cpu = time.perf_counter(), time.process_time()
    R, extra = run(problem)
    extra["cpu_seconds"] = time.process_time() - cpu
    return R, extra, time.perf_counter() - start


def bench_robust(
    *,
    quick: bool = False,
    sizes=None,
    sigmas_deg=None,
    fractions=FRACTIONS,
    variants=None,
    seeds=(0,),
    outliers=OUTLIERS,
    noises=NOISES,
    baselines: bool = True,
    progress=print,
) -> list[dict]:
    """The synthetic rows of the module docstring (``variants``: names for
    :func:`chosen_variants`; the peers always run, SL and SL-inliers-only with
    ``baselines``), one graph per seed of ``seeds``, outlier kind of ``outliers``
    (``synthetic.OUTLIER_KINDS``), noise model of ``noises`` (``synthetic.NOISE_MODELS``)
    and setting: ``method``, ``peer``, ``outliers``, ``noise``, ``outlier_fraction``, ``n``,
    ``sigma_deg``, ``seed``, ``median_deg``, ``mean_deg``, ``auc`` ({threshold: AUC}),
    ``seconds``, ``cpu_seconds``, ``missing`` (cameras without an estimate) and, for ours
    and SL, ``certified`` (the final inner problem's) and ``inner_certified`` /
    ``inner_problems``, ``robust_loss``."""
    sizes = sizes or (QUICK_SIZES if quick else SIZES)
    sigmas_deg = sigmas_deg or (QUICK_SIGMAS_DEG if quick else SIGMAS_DEG)
    variants = chosen_variants(variants, quick)
    rows, peers = [], installed_peers(progress)
    for n, noise, sigma, kind in itertools.product(sizes, noises, sigmas_deg, outliers):
        for fraction, seed in itertools.product(fractions, seeds):
            problem, truth, bad = synthetic.sfm_graph(
                n,
                10 * n,
                math.radians(sigma),
                fraction,
                seed=seed,
                outliers=kind,
                noise=noise,
                return_outliers=True,
            )
            methods = _methods(variants, bad, peers)
            if not baselines:
                methods.pop("SL"), methods.pop("SL-inliers-only")
            for name, (peer, run) in methods.items():
                R, extra, seconds = _timed(run, problem)
                extra.pop("result", None)
                a = accuracy(R, truth)
                rows.append(
                    {
                        "method": name,
                        "peer": peer,
                        "outliers": kind,
                        "noise": noise,
                        "outlier_fraction": fraction,
                        "n": n,
                        "sigma_deg": sigma,
                        "seed": seed,
                        "median_deg": a.median_deg,
                        "mean_deg": a.mean_deg,
                        "auc": a.auc,
                        "seconds": seconds,
                        "missing": a.missing,
                        **extra,
                    }
                )
                progress(
                    f"n={n} {noise} sigma={sigma:g} {kind} {fraction:.0%} seed={seed} "
                    f"{name:20s} median {a.median_deg:8.3f} deg mean {a.mean_deg:8.3f} "
                    f"AUC@1/5/10 {' / '.join(f'{100 * v:5.1f}' for v in a.auc.values())}"
                    f" {extra['cpu_seconds']:7.2f} s cpu {seconds:7.2f} s"
                )
    return rows


def bench_view_graph(
    path, *, inlier_deg: float = 10.0, variants=None, progress=print
) -> list[dict]:
    """The view-graph rows of the module docstring for a 1DSfM ``EGs.txt`` (its largest
    component, ``cc.txt``) or a COLMAP database (its largest component), ``variants`` as
    :func:`chosen_variants` (default ``--quick``'s): ``dataset``, ``method``, ``peer``,
    ``n``, ``m``, ``seconds``, ``cpu_seconds``, ``inliers``, ``loss``, ``missing``,
    ``distance_deg`` (method -> median angular distance), and for ours and SL ``cost``,
    ``suboptimality``, ``certified``, ``inner_certified``."""
    from pathlib import Path

    from shonan_gtsam.colmap import is_colmap_database, read_colmap_database
    from shonan_gtsam.viewgraph import read_1dsfm

    counts = None
    if is_colmap_database(path):
        data = read_colmap_database(path)
        problem, counts, dataset = data.problem("inliers"), data.inlier_counts, Path(path).stem
    else:
        problem, dataset = read_1dsfm(path).problem(), Path(path).parent.name
    threshold, scale = robust.chordal(inlier_deg), robust.chordal(5.0)
    rows, estimates = [], {}
    methods = _methods(
        chosen_variants(variants, quick=True), None, installed_peers(progress), counts
    )
    for name, (peer, run) in methods.items():
        R, extra, seconds = _timed(run, problem)
        result = extra.pop("result", None)
        found = ~np.isnan(R[:, 0, 0])
        r = robust.residuals(problem, np.where(found[:, None, None], R, np.eye(3)))
        counted = found[problem.edges].all(axis=1)
        row = {
            "dataset": dataset,
            "method": name,
            "peer": peer,
            "n": problem.n,
            "m": problem.m,
            "seconds": seconds,
            "inliers": int((r[counted] <= threshold).sum()),
            "loss": float(problem.weights[counted] @ robust.loss_values("gm", r[counted], scale)),
            "missing": int((~found).sum()),
            **extra,
        }
        if result is not None:
            final = getattr(result, "final", result)
            row.update(cost=final.cost, suboptimality=final.suboptimality)
        rows.append(row)
        estimates[name] = R
        progress(
            f"{dataset} {name:20s} {extra['cpu_seconds']:7.2f} s cpu {seconds:7.2f} s, "
            f"{row['inliers']} of {problem.m} edges within {inlier_deg:g} deg, GM loss "
            f"{row['loss']:.6g}"
        )
    for row in rows:
        row["distance_deg"] = {
            other: accuracy(estimates[row["method"]], R).median_deg
            for other, R in estimates.items()
            if other != row["method"]
        }
    return rows


def plot_rows(rows: list[dict], path, n: int, sigma_deg: float) -> None:
    """Median error vs outlier fraction, one line per method, for the graphs of n cameras
    and noise sigma_deg (the mean over seeds; each method in the same colour in every
    figure)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    chosen = [r for r in rows if r["n"] == n and r["sigma_deg"] == sigma_deg]
    every = [variant_name(*v) for v in VARIANTS] + ["SL", "SL-inliers-only", *PEERS]
    for method in dict.fromkeys(r["method"] for r in chosen):
        mine = [r for r in chosen if r["method"] == method]
        fractions = sorted({r["outlier_fraction"] for r in mine})
        medians = [
            np.mean([r["median_deg"] for r in mine if r["outlier_fraction"] == f])
            for f in fractions
        ]
        ax.plot(
            [100 * f for f in fractions],
            medians,
            marker="o",
            linestyle="--" if mine[0]["peer"] else "-",
            label=method,
            color=plt.cm.tab20(every.index(method) % 20),
        )  # one colour per method
    ax.set_yscale("log")
    ax.set_xlabel("outlier fraction (%)")
    ax.set_ylabel("median angular error (deg)")
    graphs = len({r.get("seed", 0) for r in chosen})
    ax.set_title(
        f"synthetic SfM graph, n = {n}, m = {10 * n}, noise {sigma_deg:g} deg, "
        "uniform outliers" + (f" (mean of {graphs} graphs)" if graphs > 1 else ""),
        fontsize=10,
    )
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main(argv) -> None:
    import argparse

    parser = argparse.ArgumentParser(
        prog="shonan bench robust",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help="graphs of <= 1000 cameras, noise 2 deg, five robust variants",
    )
    parser.add_argument("--sizes", type=int, nargs="+", help="override the graph sizes")
    parser.add_argument("--sigmas", type=float, nargs="+", help="override the noise (deg)")
    parser.add_argument("--fractions", type=float, nargs="+", help="override the outlier fractions")
    parser.add_argument(
        "--outliers",
        nargs="+",
        default=list(OUTLIERS),
        choices=synthetic.OUTLIER_KINDS,
        help="outlier kinds (default uniform)",
    )
    parser.add_argument(
        "--noise",
        nargs="+",
        default=list(NOISES),
        choices=synthetic.NOISE_MODELS,
        help="inlier noise models (default axis-angle: random axis, Gaussian angle)",
    )
    parser.add_argument(
        "--no-baselines", action="store_true", help="leave out SL and SL on the inliers"
    )
    parser.add_argument(
        "--seeds",
        type=int,
        default=1,
        help="graphs per setting (seeds 0 .. "
        "K-1; the figure shows the mean of their median errors)",
    )
    parser.add_argument(
        "--variants",
        nargs="+",
        help="only these robust variants (e.g. "
        "irls-gm-weighted irls-l1/2-weighted; default: all, or --quick's)",
    )
    parser.add_argument(
        "--view-graph",
        help="also run a 1DSfM EGs.txt (e.g. "
        "$SHONAN_GTSAM_DATA/1dsfm/Madrid_Metropolis/EGs.txt) or a COLMAP "
        "database (its inlier counts as weights)",
    )
    parser.add_argument("--json", help="write the rows to this file")
    parser.add_argument(
        "--plot",
        help="write the figure (error vs outlier fraction of the first size and noise) here",
    )
    args = parser.parse_args(argv)
    try:
        chosen_variants(args.variants)
    except ValueError as error:
        parser.error(str(error))
    rows = bench_robust(
        quick=args.quick,
        sizes=args.sizes,
        sigmas_deg=args.sigmas,
        fractions=tuple(args.fractions or FRACTIONS),
        variants=args.variants,
        seeds=range(args.seeds),
        outliers=tuple(args.outliers),
        noises=tuple(args.noise),
        baselines=not args.no_baselines,
    )
    if args.plot:
        plot_rows(rows, args.plot, rows[0]["n"], rows[0]["sigma_deg"])
    if args.view_graph:
        rows += bench_view_graph(args.view_graph, variants=args.variants)
    if args.json:
        with open(args.json, "w") as out:
            json.dump(rows, out, indent=1)
