"""docs/api.md stays true: every name it lists exists where it says."""

import dataclasses
import importlib
import re
from pathlib import Path

import pytest

API = Path(__file__).resolve().parents[1] / "docs" / "api.md"


def bullets(text):
    """The reference's lines with each bullet's continuation lines joined to it."""
    out = []
    for line in text.splitlines():
        if line.startswith("  ") and out and out[-1].startswith("- "):
            out[-1] += " " + line.strip()
        else:
            out.append(line)
    return out


#: A backticked name: `name`, `name(...)` or `name[...]` (not `module.name` prefixes).
NAME = r"`(\w+)(?=[`(\[])"


def documented_names():
    """(module, dotted name) for each backticked identifier in the reference's bullets
    (continuation lines included); for a class, also each attribute listed after it."""
    module, out = None, []
    for line in bullets(API.read_text()):
        header = re.match(r"## `([\w.]+)`", line)
        if header:
            module = header.group(1)
            continue
        if line.startswith("## "):
            module = None
        bullet = re.match(r"- `([\w.]+)[^`]*`(: )?(.*)", line)
        if not bullet:
            continue
        head, rest = bullet.group(1), bullet.group(3)
        if module is None:  # "- `shonan_gtsam.mod`: `a(...)`, `b`"
            for name in re.findall(NAME, rest):
                out.append((head, name))
            continue
        else:
            out.append((module, head))
            target = getattr(importlib.import_module(module), head.split(".")[0], None)
            if isinstance(target, type) and "." not in head:  # its attributes and methods
                for name in re.findall(NAME, rest):
                    out.append((module, f"{head}.{name}"))
    return out


def has(obj, name):
    if hasattr(obj, name):
        return True
    return dataclasses.is_dataclass(obj) and name in {f.name for f in dataclasses.fields(obj)}


@pytest.mark.parametrize("module, dotted", documented_names())
def test_documented_name_exists(module, dotted):
    obj = importlib.import_module(module)
    for part in dotted.split("."):
        if isinstance(obj, type) and not has(obj, part):
            pytest.fail(f"{module}.{dotted}: {obj.__name__} has no {part!r}")
        assert has(obj, part), f"{module} has no {dotted}"
        obj = getattr(obj, part, None)


def test_reference_lists_many_names():
    assert len(documented_names()) >= 40  # the parser did not silently miss the lists


def test_no_source_cites_a_design_file_the_repository_lacks():
    """The project's design document is docs/design.md: no module, C++ file, example or test
    cites the workspace's upper-case design file, which is not part of the repository."""
    root = Path(__file__).resolve().parents[1]
    files = [
        p
        for folder in ("shonan_gtsam", "cpp", "examples", "tests")
        for p in (root / folder).rglob("*")
        if p.suffix in (".py", ".hpp", ".cpp")
    ]
    citing = [
        str(p.relative_to(root)) for p in files if "DESIGN" + ".md" in p.read_text(encoding="utf-8")
    ]
    assert files and not citing


#: A number, optionally followed by " s" (a time, which no run repeats).
NUMBER = re.compile(r"-?\d+(?:\.\d+)?(?:e[+-]?\d+)?( s\b)?")


@pytest.mark.e2e
def test_getting_started_sample_output_is_what_the_command_prints(tmp_path):
    """The README's first command prints getting-started's sample, up to its times and to the
    last digit of the proven bounds (the a-posteriori residual's sum depends on the thread
    count): words, counts and f exactly."""
    import subprocess
    import sys

    text = (API.parent / "getting-started.md").read_text()
    sample = text.split("The first one prints", 1)[1].split("```\n", 2)[1].splitlines()
    run = subprocess.run(
        [sys.executable, "-m", "shonan_gtsam", "solve", "gtsam:sphere2500"],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert run.returncode == 0, run.stderr
    printed = [
        re.sub(r"\S+(?=/gtsam/Data/)", "...", line)
        for line in (run.stderr + run.stdout).splitlines()
    ]
    assert len(printed) == len(sample), printed
    for documented, actual in zip(sample, printed):
        assert NUMBER.sub("#", documented) == NUMBER.sub("#", actual), (documented, actual)
        for a, b in zip(NUMBER.finditer(documented), NUMBER.finditer(actual)):
            if a.group(1):
                continue
            if "e" in a.group(0):
                assert float(a.group(0)) == pytest.approx(float(b.group(0)), rel=0.05), actual
            else:
                assert a.group(0) == b.group(0), (documented, actual)
