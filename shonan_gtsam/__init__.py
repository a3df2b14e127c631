"""shonan_gtsam: certifiably optimal rotation averaging (Shonan averaging) as a GTSAM plugin.

>>> import shonan_gtsam as sg
>>> result = sg.solve(sg.Problem.from_g2o(path), method="SL")
>>> result.certified, result.cost, result.suboptimality
>>> initial = sg.initialize_poses(graph)   # Pose3 Values for gtsam.LevenbergMarquardtOptimizer
"""
from .factors import KarcherMeanPrior, ShonanFactor, build_graph
from .methods import BASELINES, PRESETS, solve
from .posegraph import PoseInitialization, initialize_poses, pose_initialization
from .problem import Problem
from .result import IterationRecord, LevelRecord, Result, Status

__all__ = ["Problem", "solve", "PRESETS", "BASELINES", "Result", "LevelRecord",
           "IterationRecord", "Status", "ShonanFactor", "KarcherMeanPrior", "build_graph",
           "initialize_poses", "pose_initialization", "PoseInitialization"]
__version__ = "0.1.0"
