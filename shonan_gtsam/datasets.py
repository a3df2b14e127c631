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
"""
from __future__ import annotations

import copy
import difflib
import hashlib
import json
import os
import tempfile
import urllib.request
import warnings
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
        fits = [key for key in reg if key == name or key.split(":", 1)[-1] == name
                and ":" in key]
        if len(fits) == 1:
            return fits[0], reg[fits[0]]
        if fits:
            options = "; ".join(f"{qualified_name(key)} ({reg[key]['description']})"
                                for key in fits)
            raise AmbiguousNameError(f"dataset name {name!r} is ambiguous, name one of: "
                                     f"{options}")
    names = [qualified_name(key) for key in reg] + list(reg)
    close = difflib.get_close_matches(name, names, n=3)
    hint = f"; did you mean {', '.join(close)}?" if close else ""
    raise FileNotFoundError(f"{name!r} is neither an existing file nor a dataset name "
                            f"(`shonan datasets` lists them){hint}")


def _verified(path: Path, name: str, entry: dict) -> Path:
    """``path`` when its SHA-256 is the registry's (or the registry has none)."""
    expected = entry.get("sha256")
    if expected is not None and sha256(path) != expected:
        raise ChecksumError(
            f"{path}: SHA-256 {sha256(path)} differs from {expected} recorded for dataset "
            f"{name!r}; the file is corrupted or another version: delete or replace it "
            f"(source: {entry.get('source') or 'none known'})")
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
    where = (f"put {entry['file']} in a directory named by the environment variable {ENV_VAR} "
             f"(top level or a sub-folder; now {'=' + env if env else 'unset'}) or in the cache "
             f"directory {cache_dir()}")
    source = f"; it is published at {url}" if url else "; no public source URL is known"
    return FileNotFoundError(f"dataset {name!r} ({entry['file']}) was not found locally and "
                             f"{reason}: {where}{source}")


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
        raise _missing(name, entry, "the registry has no checksum for it, so it is not "
                                    "downloaded (an unverifiable file is never fetched)")
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, part = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".part")
    digest = hashlib.sha256()
    try:
        with os.fdopen(fd, "wb") as out, \
                urllib.request.urlopen(url, timeout=DOWNLOAD_TIMEOUT_S) as response:
            for chunk in iter(lambda: response.read(_CHUNK), b""):
                digest.update(chunk)
                out.write(chunk)
    except (OSError, ValueError) as error:  # URLError, timeouts and HTTP errors are OSErrors
        os.unlink(part)
        raise _missing(name, entry, f"downloading it failed ({error})") from error
    if digest.hexdigest() != expected:
        os.unlink(part)
        raise ChecksumError(f"downloaded {url}: SHA-256 {digest.hexdigest()} differs from "
                            f"{expected} recorded for dataset {name!r}; the file was deleted")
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
#: Bytes read to recognize a view graph (its first measurement line).
_SNIFF_BYTES = 1 << 16


#: The first 16 bytes of every SQLite 3 database file (a COLMAP database's).
SQLITE_MAGIC = b"SQLite format 3\x00"


def view_graph_format(path) -> str | None:
    """``"colmap"`` for a COLMAP database (a file starting with the SQLite 3 header, whatever
    its suffix; ``shonan_gtsam.colmap``); ``"1dsfm"`` (``EGs.txt``: ``i j R(9) t(3)``) or
    ``"relative_rotations"`` (``i j`` and a quaternion or a 3x3) when the first line that is
    neither blank nor a ``#`` comment starts with a camera id (a decimal integer) and has that
    format's field count; None otherwise (a pose graph: g2o and TORO lines start with a tag
    such as ``EDGE_SE3:QUAT``)."""
    with open(path, "rb") as handle:
        head = handle.read(_SNIFF_BYTES)
    if head.startswith(SQLITE_MAGIC):
        return "colmap"
    for line in head.split(b"\n"):
        fields = line.split()
        if not fields or fields[0].startswith(b"#"):
            continue
        if not fields[0].isdigit():
            return None
        return VIEW_GRAPH_FIELDS.get(len(fields))
    return None


def read_view_graph(path):
    """The :class:`shonan_gtsam.viewgraph.ViewGraphData` of a view-graph file
    (:func:`view_graph_format`; a 1DSfM file restricted to the ``cc.txt`` beside it, a COLMAP
    database to its largest connected component: ``colmap.read_colmap_database``)."""
    from . import viewgraph
    kind = view_graph_format(path)
    if kind == "colmap":
        from .colmap import read_colmap_database
        return read_colmap_database(path)
    if kind == "1dsfm":
        return viewgraph.read_1dsfm(path)
    if kind == "relative_rotations":
        return viewgraph.read_relative_rotations(path)
    raise ValueError(f"{path} is not a view graph (1DSfM EGs.txt, relative rotations or a "
                     f"COLMAP database)")
