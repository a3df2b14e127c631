"""shonan_gtsam: certifiably optimal rotation averaging (Shonan averaging) as a GTSAM plugin.

>>> import shonan_gtsam as sg
>>> result = sg.solve(sg.Problem.from_g2o(path), method="SL")
>>> result.certified, result.cost, result.suboptimality
>>> initial = sg.initialize_poses(graph)   # Pose3 Values for gtsam.LevenbergMarquardtOptimizer

Every subpackage the documentation names (``sg.datasets``, ``sg.synthetic``, ``sg.staircase``,
...) is an attribute after ``import shonan_gtsam``, imported on first use. The benchmarks and
the papers' experiments are not part of the package: they live in the repository's
benchmarks/ folder (``shonan bench``, ``python -m shonan_bench``).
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
            "place with `pip install -e .`"
        )


_check_compiled()

#: Subpackages and modules, imported on first access (PEP 562): ``import shonan_gtsam`` loads
#: none of them, so the command line and a user's first import pay only for what they use.
_MODULES = (
    "accuracy",
    "averaging",
    "baselines",
    "certificate",
    "colmap",
    "datasets",
    "eigen",
    "factorization",
    "graph",
    "initialization",
    "io",
    "lm",
    "method_registry",
    "native",
    "options",
    "poses",
    "progress",
    "robust",
    "rounding",
    "so",
    "staircase",
    "synthetic",
    "threads",
    "viewgraph",
)

#: Public names -> the module that defines them, imported on first access.
_NAMES = {
    "KarcherMeanPrior": "factors",
    "ShonanFactor": "factors",
    "build_graph": "factors",
    "BASELINES": "methods",
    "PRESETS": "methods",
    "solve": "methods",
    "PoseInitialization": "posegraph",
    "initialize_poses": "posegraph",
    "pose_initialization": "posegraph",
    "Problem": "problem",
    "SolveOptions": "options",
    "RobustOptions": "options",
    "PoseOptions": "options",
    "IterationRecord": "result",
    "LevelRecord": "result",
    "PhaseRecord": "result",
    "Result": "result",
    "Status": "result",
}

__all__ = [
    "Problem",
    "solve",
    "SolveOptions",
    "RobustOptions",
    "PoseOptions",
    "PRESETS",
    "BASELINES",
    "Result",
    "LevelRecord",
    "IterationRecord",
    "PhaseRecord",
    "Status",
    "ShonanFactor",
    "KarcherMeanPrior",
    "build_graph",
    "initialize_poses",
    "pose_initialization",
    "PoseInitialization",
    *_MODULES,
]


def __getattr__(name: str):
    """The module or public name ``name``, imported now (and kept: the next access is a plain
    attribute lookup)."""
    from importlib import import_module

    if name in _MODULES:
        value = import_module(f".{name}", __name__)
    elif name in _NAMES:
        value = getattr(import_module(f".{_NAMES[name]}", __name__), name)
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
