"""The package as a user first imports it: its subpackages, the source tree, and the type stub
of the compiled core."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import lab_env

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.e2e
def test_documented_subpackages_are_attributes_after_import(tmp_path):
    code = (
        "import shonan_gtsam as sg; "
        "print(sg.datasets.resolve, sg.synthetic.random_graph, sg.staircase.optimize_at, "
        "sg.so.basis, "
        "sg.averaging.mean, sg.baselines.cycle.solve_cycle, sg.certificate.certify, "
        "sg.io.read_pose_graph, sg.graph.rotation_kappa, "
        "sg.initialization.spectral_init)"
    )
    run = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=tmp_path
    )
    assert run.returncode == 0, run.stderr


@pytest.mark.e2e
def test_import_is_lazy_and_a_solve_loads_no_lab(tmp_path):
    """``import shonan_gtsam`` imports no submodule (PEP 562 ``__getattr__``) and no argparse;
    a solve loads neither scipy.spatial, matplotlib, Dask, the command line nor the benchmarks
    and experiments (shonan_bench, importable here). (argparse itself comes with scipy.sparse,
    through numpy.testing's unittest.)"""
    code = (
        "import sys, shonan_gtsam as sg; "
        "print(sorted(m for m in sys.modules if m.startswith(('shonan_gtsam.', 'scipy', "
        "'gtsam', 'argparse')))); sg.solve('gtsam:toyExample'); "
        "print(sorted(m for m in sys.modules if m.startswith(('scipy.spatial', 'matplotlib', "
        "'dask', 'shonan_bench', 'shonan_gtsam.cli')))); "
        "from shonan_gtsam import Problem, solve; print(sg.Problem is Problem, "
        "'solve' in dir(sg))"
    )
    run = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
        env=lab_env(),
    )
    assert run.returncode == 0, run.stderr
    assert run.stdout.splitlines() == ["[]", "[]", "True True"]


def test_an_unknown_attribute_is_an_attribute_error():
    import shonan_gtsam

    with pytest.raises(AttributeError, match="no attribute 'solver'"):
        _ = shonan_gtsam.solver  # the module's __getattr__ must raise


@pytest.mark.e2e
def test_import_from_the_repository_root_says_what_to_do():
    """From the root, ``import shonan_gtsam`` finds the source tree first: without the
    compiled extension there, the error says so (an editable install imports fine)."""
    run = subprocess.run(
        [sys.executable, "-c", "import shonan_gtsam"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    if run.returncode == 0:  # the source tree has its extension (pip install -e .)
        return
    last = run.stderr.strip().splitlines()[-1]
    assert last.startswith("ImportError: shonan_gtsam was imported from ")
    assert "without its compiled extension" in last and "pip install -e ." in last
    assert "circular import" not in run.stderr


@pytest.mark.e2e
@pytest.mark.slow
def test_editable_install_imports_from_the_repository_root(tmp_path):
    """``pip install -e .`` (scikit-build-core's editable mode) into a fresh environment: the
    package then imports from the repository root too (minutes: a full C++ build)."""
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    python = str(venv / "bin" / "python")
    install = subprocess.run(
        [
            python,
            "-m",
            "pip",
            "install",
            "-q",
            "-e",
            str(ROOT),
            f"--config-settings=build-dir={tmp_path / 'build'}",
        ],
        capture_output=True,
        text=True,
        timeout=1800,
    )
    assert install.returncode == 0, install.stderr[-3000:]
    run = subprocess.run(
        [python, "-c", "import shonan_gtsam as sg; print(sg.solve('gtsam:toyExample').summary())"],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
    )
    assert run.returncode == 0, run.stderr
    assert run.stdout.startswith("SL: certified optimum")


@pytest.mark.e2e
def test_shonan_help_imports_neither_gtsam_nor_scipy(tmp_path):
    """``shonan --help`` and ``shonan solve --help`` answer without the solver's imports."""
    code = (
        "import sys\nfrom shonan_gtsam import cli\n"
        "for argv in (['--help'], ['solve', '--help']):\n"
        "    try:\n        cli.main(argv)\n    except SystemExit:\n        pass\n"
        "print([m for m in ('gtsam', 'scipy') if m in sys.modules])"
    )
    run = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=tmp_path
    )
    assert run.returncode == 0, run.stderr
    assert run.stdout.splitlines()[-1] == "[]"


def stub_names(body: list) -> dict:
    """The public names a stub's module or class body declares, each with its node."""
    nodes = {}
    for node in body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            nodes[node.name] = node
        elif isinstance(node, ast.Assign):
            nodes.update((target.id, node) for target in node.targets)
        elif isinstance(node, ast.AnnAssign):
            nodes[node.target.id] = node
    return {name: node for name, node in nodes.items() if not name.startswith("_")}


def test_core_stub_names_what_the_extension_defines():
    """``_core.pyi`` (regenerated by ``.ci/stubgen.py``) declares every public function, class
    and member of ``_core`` and nothing else, at every level of classes (``averaging`` is the
    submodule, declared as a class)."""
    from shonan_gtsam import _core

    def compare(runtime, body, where):
        declared = stub_names(body)
        public = {name for name in vars(runtime) if not name.startswith("_")}
        missing_or_extra = sorted(public ^ set(declared))
        assert not missing_or_extra, f"{where}: {missing_or_extra}: run python .ci/stubgen.py"
        for name, node in declared.items():
            if isinstance(node, ast.ClassDef):
                compare(getattr(runtime, name), node.body, f"{where}.{name}")

    stub = ROOT / "shonan_gtsam" / "_core.pyi"
    compare(_core, ast.parse(stub.read_text(encoding="utf-8")).body, "_core")
