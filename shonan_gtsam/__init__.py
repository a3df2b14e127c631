"""shonan_gtsam: certifiably optimal rotation averaging (Shonan averaging) as a GTSAM plugin.

>>> import shonan_gtsam as sg
>>> result = sg.solve(sg.Problem.from_g2o(path), method="SL")
>>> result.certified, result.cost, result.suboptimality
>>> initial = sg.initialize_poses(graph)   # Pose3 Values for gtsam.LevenbergMarquardtOptimizer

Every subpackage the documentation names (``sg.datasets``, ``sg.synthetic``, ``sg.staircase``,
``sg.experiments``, ...) is importable as an attribute after ``import shonan_gtsam``.
"""
__version__ = "0.1.0"


def _check_compiled() -> None:
    """An ImportError that says what to do when the compiled extension is missing: typically
    ``import shonan_gtsam`` from the repository root, which finds the source tree first."""
    from importlib.util import find_spec
    from pathlib import Path
    if find_spec(__name__ + "._core") is None:
        raise ImportError(
            f"shonan_gtsam was imported from {Path(__file__).parent}, a source tree without "
            "its compiled extension (_core). Install it (`pip install .`) and run Python from "
            "another directory than the repository root (or `python -P`), or install it in "
            "place with `pip install -e .`")


_check_compiled()

from . import (accuracy, averaging, baselines, certificate, datasets, experiments,  # noqa: E402
               factorization, graph, initialization, io, lm, native, robust, rounding, sesync,
               so, staircase,
               synthetic, viewgraph)
from .factors import KarcherMeanPrior, ShonanFactor, build_graph  # noqa: E402
from .methods import BASELINES, PRESETS, solve  # noqa: E402
from .posegraph import PoseInitialization, initialize_poses, pose_initialization  # noqa: E402
from .problem import Problem  # noqa: E402
from .result import IterationRecord, LevelRecord, Result, Status  # noqa: E402

__all__ = ["Problem", "solve", "PRESETS", "BASELINES", "Result", "LevelRecord",
           "IterationRecord", "Status", "ShonanFactor", "KarcherMeanPrior", "build_graph",
           "initialize_poses", "pose_initialization", "PoseInitialization", "accuracy",
           "averaging", "baselines", "certificate", "datasets", "experiments", "graph",
           "initialization", "io", "lm", "robust", "rounding", "sesync", "so", "staircase",
           "synthetic", "viewgraph"]
