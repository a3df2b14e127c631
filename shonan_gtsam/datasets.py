"""Finding pose-graph files by path or by name (gtsam's bundled example data)."""
from __future__ import annotations

from pathlib import Path

import gtsam

#: Names of gtsam's bundled files that need no download.
BUNDLED = {
    "sphere2500": "sphere2500.txt",
    "pose3example-grid": "pose3example-grid.txt",
    "noisyToyGraph": "noisyToyGraph.txt",
    "toyExample": "toyExample.g2o",
    "Klaus3": "Klaus3.g2o",
}


def resolve(name_or_path) -> Path:
    """An existing file path, or the path of a bundled gtsam dataset by name."""
    path = Path(name_or_path)
    if path.is_file():
        return path
    if str(name_or_path) in BUNDLED:
        return Path(gtsam.findExampleDataFile(BUNDLED[str(name_or_path)]))
    raise FileNotFoundError(f"{name_or_path!r} is neither a file nor a bundled dataset "
                            f"({', '.join(sorted(BUNDLED))})")
