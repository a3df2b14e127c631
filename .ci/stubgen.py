"""Regenerate shonan_gtsam/_core.pyi from the built extension: ``python .ci/stubgen.py``.

nanobind's stub generator writes one stub per module; ``_core.averaging`` is a submodule of the
extension, and a stub module cannot have submodules (a ``_core/`` stub package would also shadow
the missing extension in a source tree), so its stub is folded into ``_core.pyi`` as a class of
the same enums and static functions. ruff then formats the result.
"""

import re
import subprocess
import sys
import tempfile
from pathlib import Path

STUB = Path(__file__).resolve().parents[1] / "shonan_gtsam" / "_core.pyi"


def generate(module: str, folder: Path) -> str:
    out = folder / (module.rsplit(".", 1)[-1] + ".pyi")
    subprocess.run(
        [sys.executable, "-m", "nanobind.stubgen", "-q", "-m", module, "-o", str(out)], check=True
    )
    return out.read_text()


def as_class(stub: str) -> str:
    """The body of a module stub as the class ``averaging``, functions as static methods."""
    doc, body = re.match(r'"""(.*?)"""\n(.*)', stub, re.S).groups()
    body = re.sub(r"^(import|from) .*\n", "", body, flags=re.M).strip("\n")
    body = re.sub(r"^def ", "@staticmethod\ndef ", body, flags=re.M)
    body = "\n".join("    " + line if line else line for line in body.splitlines())
    note = (
        "At run time the submodule ``_core.averaging``, declared as a class because a stub "
        "module cannot have submodules."
    )
    return f'class averaging:\n    """{doc}\n\n    {note}\n    """\n\n{body}\n'


def main() -> None:
    with tempfile.TemporaryDirectory() as folder:
        core = generate("shonan_gtsam._core", Path(folder))
        averaging = generate("shonan_gtsam._core.averaging", Path(folder))
    core = core.replace("from shonan_gtsam._core import averaging as averaging\n", "")
    core = core.replace("from typing import", "import enum\nfrom typing import", 1)
    STUB.write_text(core.rstrip("\n") + "\n\n" + as_class(averaging))
    subprocess.run([sys.executable, "-m", "ruff", "check", "-q", "--fix", str(STUB)], check=True)
    subprocess.run([sys.executable, "-m", "ruff", "format", "-q", str(STUB)], check=True)


if __name__ == "__main__":
    main()
