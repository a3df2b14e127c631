"""Benchmark pose graphs by name: the registry, local search, the cache and checked downloads.

The registry (``shonan_gtsam/registry.json``, shipped in the wheel) names every public benchmark
with its file name, SHA-256, size, d, n (poses), m (edges), unique pairs, format and source URL.

**Names.** Each entry belongs to a collection: the first folder of its ``path`` (``sesync``,
``ravess``, ...) or ``gtsam`` for gtsam's bundled files (registry names ``gtsam:<name>``). A
name is either qualified, ``collection:name`` (``sesync:sphere2500``, ``gtsam:sphere2500``,
``ravess:cycle20_0.5_SO3``), or bare. A bare name that fits one entry is that entry
(``smallGrid3D``, ``Klaus3``); one that fits several (``sphere2500``: SE-Sync's g2o and gtsam's
bundled TORO file, two different problems) raises :class:`AmbiguousNameError` listing the
qualified names, so the same command never silently changes its answer with the environment.

:func:`load` turns a name (or a path) into a local file, looking in this order:

1. ``name_or_path`` itself, when it is an existing file (returned as is, never checked);
2. the ``data_dir`` argument, then each directory of the environment variable
   ``SHONAN_GTSAM_DATA`` (``os.pathsep``-separated): the entry's ``path`` (e.g.
   ``sesync/sphere2500.g2o``), the file name at the top level, then in each immediate sub-folder;
3. the user cache directory, ``$XDG_CACHE_HOME/shonan_gtsam`` or ``~/.cache/shonan_gtsam``;
4. gtsam's bundled example data (``gtsam.findExampleDataFile``) for ``gtsam:`` entries;
5. a download of the source URL into the cache (``download=True``), refused when the registry
   has no checksum for the file.

A multi-file dataset (``1dsfm:Madrid_Metropolis``: ``EGs.txt`` with ``cc.txt`` and ``list.txt``)
names its main file in ``file`` and the others in ``companions`` (each with its own path, source,
SHA-256 and size); :func:`load` returns the main file once every companion beside it is verified,
and caches such a dataset under its ``path`` (``1dsfm/Madrid_Metropolis/``) so that scenes with
the same file names do not collide.

Every file found by name is checked against the registry's SHA-256 (the result is remembered per
path, size and mtime, so repeated loads hash once); a mismatch raises :class:`ChecksumError`, and
a downloaded file that fails the check is deleted.

**Reading a file.** :data:`FORMATS` is the one table of the formats the package reads (format
-> detector, reader, what it returns); :func:`read` dispatches a path to its reader,
:func:`read_problem` turns the result into a ``Problem``, and a new reader is a new entry.
"""

from __future__ import annotations

import copy
import difflib
import hashlib
import importlib
import json
import os
import tempfile
import urllib.request
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path

#: Environment variable naming the directories (os.pathsep-separated) that hold benchmark files.
ENV_VAR = "SHONAN_GTSAM_DATA"
#: Prefix of the registry names of gtsam's bundled files.
BUNDLED_PREFIX = "gtsam:"
#: Seconds before a download without an answer gives up.
DOWNLOAD_TIMEOUT_S = 15.0

_CHUNK = 1 << 16
_HASHES: dict[tuple[str, int, int], str] = {}


class ChecksumError(ValueError):
    """A file whose SHA-256 is not the one the registry records for it."""


class AmbiguousNameError(ValueError):
    """A bare dataset name that fits several registry entries (module docstring)."""


@lru_cache(maxsize=1)
def _registry() -> dict:
    """The parsed registry.json (shared; callers must not mutate it)."""
    text = resources.files(__package__).joinpath("registry.json").read_text(encoding="utf-8")
    return json.loads(text)


def registry() -> dict:
    """Name -> entry of every known benchmark (a copy of ``shonan_gtsam/registry.json``)."""
    return copy.deepcopy(_registry())


def cache_dir() -> Path:
    """``$XDG_CACHE_HOME/shonan_gtsam`` (if absolute), else ``~/.cache/shonan_gtsam``."""
    base = os.environ.get("XDG_CACHE_HOME", "")
    root = Path(base) if os.path.isabs(base) else Path.home() / ".cache"
    return root / "shonan_gtsam"


def data_dirs(data_dir=None) -> list[Path]:
    """The directories searched by name: ``data_dir``, then those of ``$SHONAN_GTSAM_DATA``."""
    dirs = [Path(data_dir)] if data_dir is not None else []
    dirs += [Path(p) for p in os.environ.get(ENV_VAR, "").split(os.pathsep) if p]
    return dirs


def sha256(path) -> str:
    """Hex SHA-256 of a file, remembered per (resolved path, size, mtime) in this process."""
    stat = os.stat(path)
    key = (str(Path(path).resolve()), stat.st_size, stat.st_mtime_ns)
    if key not in _HASHES:
        digest = hashlib.sha256()
        with open(path, "rb") as handle:
            for chunk in iter(lambda: handle.read(_CHUNK), b""):
                digest.update(chunk)
        _HASHES[key] = digest.hexdigest()
    return _HASHES[key]


def collection(entry: dict) -> str | None:
    """The collection of an entry: the first folder of its ``path``, ``gtsam`` when bundled."""
    if entry.get("bundled"):
        return BUNDLED_PREFIX[:-1]
    return entry["path"].split("/")[0] if entry.get("path") else None


def qualified_name(name: str) -> str:
    """``collection:name`` of a registry name, unambiguous for :func:`load` (unchanged when
    it is qualified already, has no collection or is not in the registry)."""
    entry = _registry().get(name)
    group = None if entry is None else collection(entry)
    return name if ":" in name or group is None else f"{group}:{name}"


def short_name(name: str) -> str:
    """The shortest name that :func:`load` resolves to registry entry ``name``: the bare
    name, or the qualified one where the bare name is ambiguous (``sesync:sphere2500``)."""
    bare = name.split(":", 1)[-1]
    try:
        return bare if _entry(bare)[0] == name else qualified_name(name)
    except AmbiguousNameError:
        return qualified_name(name)


def _entry(name: str) -> tuple[str, dict]:
    """(registry name, entry) of a qualified or bare name (module docstring);
    AmbiguousNameError or FileNotFoundError otherwise."""
    reg = _registry()
    if ":" in name:
        group, bare = name.split(":", 1)
        if name in reg:
            return name, reg[name]
        if bare in reg and collection(reg[bare]) == group:
            return bare, reg[bare]
    else:
        fits = [key for key in reg if key == name or key.split(":", 1)[-1] == name and ":" in key]
        if len(fits) == 1:
            return fits[0], reg[fits[0]]
        if fits:
            options = "; ".join(
                f"{qualified_name(key)} ({reg[key]['description']})" for key in fits
            )
            raise AmbiguousNameError(f"dataset name {name!r} is ambiguous, name one of: {options}")
    names = [qualified_name(key) for key in reg] + list(reg)
    close = difflib.get_close_matches(name, names, n=3)
    hint = f"; did you mean {', '.join(close)}?" if close else ""
    raise FileNotFoundError(
        f"{name!r} is neither an existing file nor a dataset name "
        f"(`shonan datasets` lists them){hint}"
    )


def _verified(path: Path, name: str, entry: dict) -> Path:
    """``path`` when its SHA-256 is the registry's (or the registry has none)."""
    expected = entry.get("sha256")
    if expected is not None and sha256(path) != expected:
        raise ChecksumError(
            f"{path}: SHA-256 {sha256(path)} differs from {expected} recorded for dataset "
            f"{name!r}; the file is corrupted or another version: delete or replace it "
            f"(source: {entry.get('source') or 'none known'})"
        )
    return path


def _candidates(folder: Path, entry: dict) -> list[Path]:
    """Where ``entry``'s file may lie under ``folder``: its path, top level, sub-folders."""
    file = entry["file"]
    paths = [folder / entry["path"]] if entry.get("path") else []
    paths.append(folder / file)
    if folder.is_dir():
        paths += sorted(sub / file for sub in folder.iterdir() if sub.is_dir())
    return paths


def _bundled(entry: dict) -> Path | None:
    """gtsam's bundled copy of the entry's file, or None."""
    if not entry.get("bundled"):
        return None
    try:
        import gtsam

        return Path(gtsam.findExampleDataFile(entry["bundled"]))
    except (FileNotFoundError, RuntimeError):
        return None


def _find_local(name: str, entry: dict, data_dir) -> Path | None:
    """The first verified local file of the entry (steps 2-4 of the module docstring)."""
    folders = data_dirs(data_dir)
    for path in [p for folder in folders for p in _candidates(folder, entry)]:
        if path.is_file():
            return _verified(path, name, entry)
    cached = _cache_path(entry)
    if cached.is_file():
        return _verified(cached, name, entry)
    bundled = _bundled(entry)
    if bundled is not None:
        return _verified(bundled, name, entry)
    return None


def _missing(name: str, entry: dict, reason: str) -> FileNotFoundError:
    """The error for a dataset with no local copy: where to put it and where it comes from."""
    env = os.environ.get(ENV_VAR)
    url = entry.get("source")
    where = (
        f"put {entry['file']} in a directory named by the environment variable {ENV_VAR} "
        f"(top level or a sub-folder; now {'=' + env if env else 'unset'}) or in the cache "
        f"directory {cache_dir()}"
    )
    source = f"; it is published at {url}" if url else "; no public source URL is known"
    return FileNotFoundError(
        f"dataset {name!r} ({entry['file']}) was not found locally and {reason}: {where}{source}"
    )


def _cache_path(entry: dict) -> Path:
    """Where the entry's main file lies in the cache (under its path when it has companions)."""
    if entry.get("companions"):
        return cache_dir() / entry["path"]
    return cache_dir() / entry["file"]


def _with_companions(main: Path, name: str, entry: dict, download: bool) -> Path:
    """``main`` once each companion of the entry beside it is verified (downloaded into the
    cache when ``main`` lies there and ``download`` is on)."""
    in_cache = main == _cache_path(entry)
    for companion in entry.get("companions", ()):
        path = main.parent / companion["file"]
        if path.is_file():
            _verified(path, name, companion)
        elif download and in_cache:
            _download(name, companion, path)
        else:
            raise _missing(name, companion, f"it must lie beside {main}")
    return main


def _download(name: str, entry: dict, target: Path) -> Path:
    """Fetch the entry's source URL into ``target`` in the cache, checking its SHA-256."""
    url, expected = entry.get("source"), entry.get("sha256")
    if not url:
        raise _missing(name, entry, "the registry has no source URL to download it from")
    if expected is None:
        raise _missing(
            name,
            entry,
            "the registry has no checksum for it, so it is not "
            "downloaded (an unverifiable file is never fetched)",
        )
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, part = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".part")
    digest = hashlib.sha256()
    try:
        with (
            os.fdopen(fd, "wb") as out,
            urllib.request.urlopen(url, timeout=DOWNLOAD_TIMEOUT_S) as response,
        ):
            for chunk in iter(lambda: response.read(_CHUNK), b""):
                digest.update(chunk)
                out.write(chunk)
    except (OSError, ValueError) as error:  # URLError, timeouts and HTTP errors are OSErrors
        os.unlink(part)
        raise _missing(name, entry, f"downloading it failed ({error})") from error
    if digest.hexdigest() != expected:
        os.unlink(part)
        raise ChecksumError(
            f"downloaded {url}: SHA-256 {digest.hexdigest()} differs from "
            f"{expected} recorded for dataset {name!r}; the file was deleted"
        )
    os.replace(part, target)
    return target


def load(name_or_path, *, data_dir=None, download=True) -> Path:
    """The local path of a pose-graph file given by path or by registry name.

    Parameters
    ----------
    name_or_path : an existing file (returned unchanged), or a dataset name such as
        ``"smallGrid3D"``, ``"sesync:sphere2500"``, ``"gtsam:Klaus3"`` or
        ``"1dsfm:Madrid_Metropolis"`` (a multi-file dataset: its main file is returned;
        module docstring).
    data_dir : a directory searched before those of ``$SHONAN_GTSAM_DATA``.
    download : fetch a file found nowhere locally from its source URL into the cache.

    Raises
    ------
    AmbiguousNameError : a bare name of several entries (``"sphere2500"``).
    FileNotFoundError : unknown name, or no local copy and no (permitted, working) download;
        the message names ``SHONAN_GTSAM_DATA``, the cache directory and the source URL.
    ChecksumError : a file found or downloaded whose SHA-256 is not the registry's.
    """
    path = Path(name_or_path)
    if path.is_file():
        return path
    name, entry = _entry(str(name_or_path))
    local = _find_local(name, entry, data_dir)
    if local is None:
        if not download:
            raise _missing(name, entry, "downloading is disabled (download=False)")
        local = _download(name, entry, _cache_path(entry))
    return _with_companions(local, name, entry, download)


def resolve(name_or_path) -> Path:
    """An existing file path, or the local file of a dataset name (:func:`load` defaults)."""
    return load(name_or_path)


def available(*, data_dir=None) -> list[tuple[str, dict, Path | None]]:
    """(name, entry, verified local path or None) of every registry entry; downloads nothing.

    A local file that fails its checksum is reported as None, with a warning naming it.
    """
    rows = []
    for name, entry in registry().items():
        try:
            path = load(qualified_name(name), data_dir=data_dir, download=False)
        except FileNotFoundError:
            path = None
        except ChecksumError as error:
            warnings.warn(str(error), stacklevel=2)
            path = None
        rows.append((name, entry, path))
    return rows


#: View-graph formats by the field count of a measurement line (``shonan_gtsam.viewgraph``).
VIEW_GRAPH_FIELDS = {14: "1dsfm", 6: "relative_rotations", 11: "relative_rotations"}
#: Bytes read to recognize a file's format (its first measurement line).
_SNIFF_BYTES = 1 << 16


#: The first 16 bytes of every SQLite 3 database file (a COLMAP database's).
SQLITE_MAGIC = b"SQLite format 3\x00"

#: What :func:`read` returns for a pose graph (``io.PoseGraphData``) and for a view graph
#: (``viewgraph.ViewGraphData``).
POSE_GRAPH, VIEW_GRAPH = "pose graph", "view graph"


@dataclass(frozen=True)
class Format:
    """A file format :func:`read` knows.

    Attributes
    ----------
    description : its name in messages.
    returns : :data:`POSE_GRAPH` or :data:`VIEW_GRAPH`, what its reader returns.
    reader : ``"module.function"`` of its reader in this package (imported when used).
    detect : whether a file is of this format, from its first bytes and the fields of its
        first line that is neither blank nor a ``#`` comment (None: no such line).
    """

    description: str
    returns: str
    reader: str
    detect: Callable[[bytes, list | None], bool]

    def read(self, path):
        """The reader's data of ``path``."""
        module, function = self.reader.rsplit(".", 1)
        return getattr(importlib.import_module(f".{module}", __package__), function)(path)


def _view_graph_fields(name: str) -> Callable[[bytes, list | None], bool]:
    """A first line starting with a camera id (a decimal integer), with ``name``'s field
    count (:data:`VIEW_GRAPH_FIELDS`)."""
    return lambda head, fields: bool(
        fields and fields[0].isdigit() and VIEW_GRAPH_FIELDS.get(len(fields)) == name
    )


#: format -> :class:`Format`, in the order :func:`detect_format` tries them: a COLMAP
#: database by its SQLite header (whatever its suffix; ``shonan_gtsam.colmap``), the view
#: graphs of ``shonan_gtsam.viewgraph`` by their first line, a TORO file by its first tag
#: (``VERTEX3`` / ``EDGE3``), and g2o for every other file (its lines start with a tag such as
#: ``EDGE_SE3:QUAT``). The g2o reader reads TORO lines too, so both name ``io.read_pose_graph``.
FORMATS = {
    "colmap": Format(
        "COLMAP database",
        VIEW_GRAPH,
        "colmap.read_colmap_database",
        lambda head, fields: head.startswith(SQLITE_MAGIC),
    ),
    "1dsfm": Format(
        "1DSfM EGs.txt", VIEW_GRAPH, "viewgraph.read_1dsfm", _view_graph_fields("1dsfm")
    ),
    "relative_rotations": Format(
        "relative-rotation file",
        VIEW_GRAPH,
        "viewgraph.read_relative_rotations",
        _view_graph_fields("relative_rotations"),
    ),
    "toro": Format(
        "TORO pose graph",
        POSE_GRAPH,
        "io.read_pose_graph",
        lambda head, fields: bool(fields and fields[0] in (b"VERTEX3", b"EDGE3")),
    ),
    "g2o": Format("g2o pose graph", POSE_GRAPH, "io.read_pose_graph", lambda head, fields: True),
}


def _first_fields(head: bytes) -> list | None:
    """The fields of the first line of ``head`` that is neither blank nor a ``#`` comment."""
    for line in head.split(b"\n"):
        fields = line.split()
        if fields and not fields[0].startswith(b"#"):
            return fields
    return None


def detect_format(path) -> str:
    """The key of :data:`FORMATS` of the file ``path``: the first format whose ``detect``
    accepts the file's first 64 KiB (``"g2o"`` when no other does)."""
    with open(path, "rb") as handle:
        head = handle.read(_SNIFF_BYTES)
    fields = None if head.startswith(SQLITE_MAGIC) else _first_fields(head)
    return next(name for name, spec in FORMATS.items() if spec.detect(head, fields))


def view_graph_format(path) -> str | None:
    """The :func:`detect_format` of a view graph (``"colmap"``, ``"1dsfm"``: ``EGs.txt``
    ``i j R(9) t(3)``, or ``"relative_rotations"``: ``i j`` and a quaternion or a 3x3); None
    for a pose graph."""
    name = detect_format(path)
    return name if FORMATS[name].returns == VIEW_GRAPH else None


def read(path, format: str | None = None):
    """The measurements of a file, read by its format's reader (:data:`FORMATS`).

    Parameters
    ----------
    path : the file (a path, not a dataset name: :func:`resolve` turns one into a path).
    format : a key of :data:`FORMATS`, or None for :func:`detect_format`'s.

    Returns
    -------
    :class:`shonan_gtsam.io.PoseGraphData` for a pose graph (``"g2o"``, ``"toro"``), a
    :class:`shonan_gtsam.viewgraph.ViewGraphData` for a view graph (a 1DSfM file restricted
    to the ``cc.txt`` beside it, a COLMAP database to its largest connected component).

    Raises
    ------
    ValueError : an unknown ``format``; a :class:`shonan_gtsam.io.FormatError` naming the file
        (and line) for a malformed file.
    OSError : the file cannot be read.
    """
    name = detect_format(path) if format is None else format
    if name not in FORMATS:
        raise ValueError(
            f"format must be one of {', '.join(map(repr, FORMATS))} or None, got {format!r}"
        )
    return FORMATS[name].read(path)


def read_problem(path, format: str | None = None):
    """The :class:`shonan_gtsam.problem.Problem` of a file read by :func:`read`: a pose
    graph's by ``Problem.from_pose_graph`` (its default weights, κ from the information), a
    view graph's by ``ViewGraphData.problem()`` (κ = 1)."""
    from .problem import Problem

    name = detect_format(path) if format is None else format
    data = read(path, name)
    return Problem.from_pose_graph(data) if FORMATS[name].returns == POSE_GRAPH else data.problem()


def read_view_graph(path):
    """The :class:`shonan_gtsam.viewgraph.ViewGraphData` of a view-graph file (:func:`read`
    of its :func:`view_graph_format`); ValueError for a pose graph.

    Parameters
    ----------
    path : a 1DSfM ``EGs.txt`` (restricted to the ``cc.txt`` beside it), a relative-rotation
        file or a COLMAP database (restricted to its largest connected component:
        ``colmap.read_colmap_database``).

    Returns
    -------
    :class:`shonan_gtsam.viewgraph.ViewGraphData` (a ``colmap.ColmapViewGraph`` for a
    database).
    """
    name = view_graph_format(path)
    if name is None:
        raise ValueError(
            f"{path} is not a view graph (1DSfM EGs.txt, relative rotations or a COLMAP database)"
        )
    return read(path, name)
