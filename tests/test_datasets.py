"""The dataset registry, local lookup, cache, checksums and (file://, offline) downloads."""

import hashlib
import json
import os
import subprocess
import sys
from importlib import resources
from pathlib import Path

import gtsam
import numpy as np
import pytest

from shonan_gtsam import datasets
from shonan_gtsam.io import read_pose_graph

SHARED = os.environ.get(datasets.ENV_VAR)
SKIP_SHARED = (
    "set SHONAN_GTSAM_DATA to the benchmark copies (../shared/datasets, as CI does) "
    "to check the registry against INVENTORY.jsonl and the files"
)
REQUIRED = {
    "file",
    "source",
    "sha256",
    "size",
    "d",
    "n",
    "m",
    "unique_pairs",
    "format",
    "description",
}
#: The keys of each companion file of a multi-file dataset.
COMPANION = {"file", "path", "source", "sha256", "size"}


def _shared() -> Path:
    """The benchmark folder of SHONAN_GTSAM_DATA with its INVENTORY.jsonl, or skip."""
    if not SHARED or not (Path(SHARED) / "INVENTORY.jsonl").is_file():
        pytest.skip(SKIP_SHARED)
    return Path(SHARED)


@pytest.fixture
def isolated(monkeypatch, tmp_path):
    """No SHONAN_GTSAM_DATA, an empty cache under tmp_path; returns the cache directory."""
    monkeypatch.delenv(datasets.ENV_VAR, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    return tmp_path / "xdg" / "shonan_gtsam"


@pytest.fixture
def toy(monkeypatch, tmp_path):
    """A registry of one entry 'toy' (gtsam's toyExample.g2o content, true checksum, file://
    source under tmp_path/src); returns (entry, content)."""
    content = Path(gtsam.findExampleDataFile("toyExample.g2o")).read_bytes()
    source = tmp_path / "src" / "toy.g2o"
    source.parent.mkdir()
    source.write_bytes(content)
    entry = {
        "file": "toy.g2o",
        "path": None,
        "source": source.as_uri(),
        "sha256": hashlib.sha256(content).hexdigest(),
        "size": len(content),
        "d": 3,
        "n": 5,
        "m": 6,
        "unique_pairs": 6,
        "format": "g2o",
        "description": "test entry",
    }
    monkeypatch.setattr(datasets, "_registry", lambda: {"toy": entry})
    return entry, content


# --- the registry --------------------------------------------------------------------------


def test_registry_ships_as_package_data():
    path = resources.files("shonan_gtsam").joinpath("registry.json")
    assert path.is_file()
    assert json.loads(path.read_text(encoding="utf-8")) == datasets.registry()


def test_registry_entries_are_complete():
    reg = datasets.registry()
    for name, entry in reg.items():
        assert REQUIRED <= set(entry), name
        assert entry["format"] in ("g2o", "toro", "1dsfm") and entry["d"] in (2, 3), name
        for companion in entry.get("companions", ()):
            assert set(companion) == COMPANION and companion["size"] > 0, name
            assert len(companion["sha256"]) == 64 and entry["sha256"], name
        assert entry["description"] and "\n" not in entry["description"], name
        if entry["sha256"] is None:
            assert "checksum" in entry["description"], name
        else:
            assert len(entry["sha256"]) == 64 and entry["size"] > 0, name
            assert (entry.get("bundled") is not None) != (entry["source"] is not None), name
        if entry.get("bundled"):
            assert name.startswith(datasets.BUNDLED_PREFIX), name
    for name in ("CSAIL", "ais2klinik", "kitti_00", "kitti_02", "kitti_05"):
        assert reg[name]["sha256"] is None and reg[name]["d"] == 2


def _registry_files(reg) -> dict:
    """INVENTORY path -> (name, dataset entry, file record) of every downloadable file: the
    main file of each entry and the companions of the multi-file ones."""
    files = {}
    for name, entry in reg.items():
        if entry["sha256"] and entry["source"]:
            for record in [entry, *entry.get("companions", ())]:
                files[record["path"] or record["file"]] = (name, entry, record)
    return files


def test_registry_matches_inventory():
    shared = _shared()
    files = _registry_files(datasets.registry())
    lines = (shared / "INVENTORY.jsonl").read_text().splitlines()
    for record in map(json.loads, lines):
        name, entry, file = files[record["path"]]
        assert (file["file"], file["source"]) == (record["file"], record["source"])
        assert (file["sha256"], file["size"]) == (record["sha256"], record["size"])
        if entry.get("companions"):  # a multi-file dataset: "<collection>:<folder>"
            folder = Path(record["path"]).parent
            assert name == f"{folder.parent.name}:{folder.name}"
            assert entry["path"] == str(folder / entry["file"])
        else:
            assert name == record["file"].rsplit(".", 1)[0]
        if "edges" in record:  # a file of measurements (pose graph or view graph)
            assert (entry["n"], entry["m"]) == (record["nodes_in_edges"], record["edges"])
            assert entry["unique_pairs"] == record["unique_pairs"]
            assert entry["d"] == (2 if "SE2" in record.get("edge_tags", ()) else 3)
        if "nodes" in record:  # a list of the nodes of the graph (1DSfM cc.txt)
            assert record["nodes"] == entry["n"]
    assert len(lines) == len(files)


def _counts(path) -> tuple[int, int, int, int]:
    data = read_pose_graph(path)
    pairs = {tuple(sorted(edge)) for edge in data.edges.tolist()}
    return data.d, len(np.unique(data.edges)), len(data.edges), len(pairs)


@pytest.mark.parametrize("name", ["tinyGrid3D", "smallGrid3D", "intel", "cycle20_0.5_SO3"])
def test_registry_counts_match_the_files(name):
    _shared()
    entry = datasets.registry()[name]
    path = datasets.load(name, download=False)
    assert _counts(path) == (entry["d"], entry["n"], entry["m"], entry["unique_pairs"])


def test_gtsam_bundled_names():
    for name, entry in datasets.registry().items():
        if entry.get("bundled"):
            path = datasets.load(name, download=False)
            assert path == Path(gtsam.findExampleDataFile(entry["bundled"]))
            assert _counts(path) == (entry["d"], entry["n"], entry["m"], entry["unique_pairs"])
    # the names the first resolver knew, without the prefix
    assert datasets.resolve("Klaus3") == Path(gtsam.findExampleDataFile("Klaus3.g2o"))


# --- local lookup --------------------------------------------------------------------------


def test_explicit_path_is_returned(tmp_path):
    path = tmp_path / "any.g2o"
    path.write_text("garbage is not checked")
    assert datasets.load(path) == path and datasets.load(str(path)) == path


def test_load_by_name_through_env(monkeypatch, isolated):
    shared = _shared()
    monkeypatch.setenv(datasets.ENV_VAR, str(shared))
    assert datasets.load("smallGrid3D", download=False) == shared / "sesync" / "smallGrid3D.g2o"
    assert datasets.load("smallGrid3D_SO3", download=False) == (
        shared / "ravess" / "smallGrid3D_SO3.g2o"
    )
    assert datasets.resolve("sesync:sphere2500") == shared / "sesync" / "sphere2500.g2o"
    assert datasets.load("ravess:smallGrid3D_SO3", download=False) == (
        shared / "ravess" / "smallGrid3D_SO3.g2o"
    )


def test_multi_file_dataset_through_env(monkeypatch, isolated):
    shared = _shared()
    monkeypatch.setenv(datasets.ENV_VAR, str(shared))
    path = datasets.load("1dsfm:Madrid_Metropolis", download=False)
    assert path == shared / "1dsfm" / "Madrid_Metropolis" / "EGs.txt"


@pytest.fixture
def scene(monkeypatch, tmp_path):
    """A registry of one multi-file entry 'set:scene' (main.txt + side.txt, file:// sources
    under tmp_path/src); returns the source folder."""
    source = tmp_path / "src"
    source.mkdir()
    files = {}
    for file, text in (("main.txt", b"main\n"), ("side.txt", b"side\n")):
        (source / file).write_bytes(text)
        files[file] = {
            "file": file,
            "path": f"set/scene/{file}",
            "source": (source / file).as_uri(),
            "sha256": hashlib.sha256(text).hexdigest(),
            "size": len(text),
        }
    entry = dict(
        files["main.txt"],
        d=3,
        n=2,
        m=1,
        unique_pairs=1,
        format="1dsfm",
        description="test entry",
        companions=[files["side.txt"]],
    )
    monkeypatch.setattr(datasets, "_registry", lambda: {"set:scene": entry})
    return source


def test_multi_file_dataset_download_and_companion_checks(isolated, scene, tmp_path, monkeypatch):
    path = datasets.load("set:scene")
    assert path == isolated / "set" / "scene" / "main.txt"
    assert (path.parent / "side.txt").read_bytes() == b"side\n"
    (path.parent / "side.txt").write_bytes(b"changed\n")
    with pytest.raises(datasets.ChecksumError, match="side.txt"):
        datasets.load("set:scene", download=False)
    local = tmp_path / "data"
    local.mkdir()
    (local / "main.txt").write_bytes(b"main\n")
    monkeypatch.setenv(datasets.ENV_VAR, str(local))
    with pytest.raises(FileNotFoundError, match="side.txt.*beside"):
        datasets.load("set:scene")  # never downloaded into the user's data folder
    (local / "side.txt").write_bytes(b"side\n")
    assert datasets.load("set:scene", download=False) == local / "main.txt"


def test_env_dir_searched_top_level_and_subfolders(monkeypatch, isolated, toy, tmp_path):
    _, content = toy
    root = tmp_path / "data"
    (root / "some" / "where").mkdir(parents=True)
    (root / "some" / "toy.g2o").write_bytes(content)
    monkeypatch.setenv(datasets.ENV_VAR, str(root))
    assert datasets.load("toy", download=False) == root / "some" / "toy.g2o"
    (root / "toy.g2o").write_bytes(content)
    assert datasets.load("toy", download=False) == root / "toy.g2o"
    other = tmp_path / "other"
    other.mkdir()
    (other / "toy.g2o").write_bytes(content)
    assert datasets.load("toy", data_dir=other, download=False) == other / "toy.g2o"


def test_bare_sphere2500_is_ambiguous_and_qualified_names_are_not(monkeypatch, isolated):
    """SE-Sync's sphere2500.g2o and gtsam's sphere2500.txt are different problems (f 1770.7 vs
    88.66): the bare name must not pick one depending on the environment."""
    with pytest.raises(datasets.AmbiguousNameError, match="sesync:sphere2500.*gtsam:sphere2500"):
        datasets.load("sphere2500", download=False)
    monkeypatch.setenv(datasets.ENV_VAR, str(_shared()))
    with pytest.raises(datasets.AmbiguousNameError):
        datasets.load("sphere2500", download=False)
    bundled = Path(gtsam.findExampleDataFile("sphere2500.txt"))
    assert datasets.resolve("gtsam:sphere2500") == bundled
    assert datasets.resolve("sesync:sphere2500").name == "sphere2500.g2o"
    assert datasets.qualified_name("sphere2500") == "sesync:sphere2500"
    assert datasets.qualified_name("gtsam:Klaus3") == "gtsam:Klaus3"
    assert datasets.qualified_name("rim") == "rim"  # not in the registry: load says so
    with pytest.raises(FileNotFoundError, match="neither an existing file nor a dataset"):
        datasets.load(datasets.qualified_name("rim"), download=False)
    assert datasets.resolve("Klaus3") == Path(gtsam.findExampleDataFile("Klaus3.g2o"))
    with pytest.raises(FileNotFoundError, match="did you mean"):
        datasets.load("sesync:sphere2050", download=False)


def test_cache_dir_lookup(isolated, toy):
    _, content = toy
    assert datasets.cache_dir() == isolated
    isolated.mkdir(parents=True)
    (isolated / "toy.g2o").write_bytes(content)
    assert datasets.load("toy", download=False) == isolated / "toy.g2o"


def test_default_cache_dir(monkeypatch, tmp_path):
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    assert datasets.cache_dir() == tmp_path / ".cache" / "shonan_gtsam"


def test_checksum_mismatch_is_an_error(isolated, toy):
    entry, content = toy
    isolated.mkdir(parents=True)
    (isolated / "toy.g2o").write_bytes(content.replace(b"VERTEX", b"VERTEZ", 1))
    with pytest.raises(datasets.ChecksumError, match=entry["sha256"]):
        datasets.load("toy")


def test_checksum_mismatch_of_a_real_entry(isolated):
    isolated.mkdir(parents=True)
    (isolated / "tinyGrid3D.g2o").write_text("VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\n")
    with pytest.raises(datasets.ChecksumError, match="tinyGrid3D"):
        datasets.load("tinyGrid3D", download=False)


def test_verification_is_cached(monkeypatch, isolated, toy):
    _, content = toy
    isolated.mkdir(parents=True)
    path = isolated / "toy.g2o"
    path.write_bytes(content)
    calls = []
    real = hashlib.sha256
    monkeypatch.setattr(datasets.hashlib, "sha256", lambda *a: calls.append(1) or real(*a))
    for _ in range(3):
        datasets.load("toy", download=False)
    assert len(calls) == 1
    os.utime(path, ns=(0, 12345))  # a changed mtime means hashing again
    datasets.load("toy", download=False)
    assert len(calls) == 2


# --- missing files and downloads -----------------------------------------------------------


def test_missing_without_download_says_where_to_put_it(isolated):
    with pytest.raises(FileNotFoundError) as error:
        datasets.load("torus3D", download=False)
    message = str(error.value)
    assert datasets.ENV_VAR in message and str(isolated) in message
    assert datasets.registry()["torus3D"]["source"] in message and "torus3D.g2o" in message


def test_null_checksum_is_never_downloaded(isolated):
    with pytest.raises(FileNotFoundError, match="no checksum"):
        datasets.load("CSAIL")  # refused before any network access
    with pytest.raises(FileNotFoundError, match="no source URL"):
        datasets.load("kitti_02")


def test_unknown_name(isolated):
    with pytest.raises(FileNotFoundError, match="smallGrid3D"):
        datasets.load("smallgrid3d")


def test_download_from_file_url(isolated, toy, tmp_path):
    entry, content = toy
    path = datasets.load("toy")
    assert path == isolated / "toy.g2o" and path.read_bytes() == content
    (tmp_path / "src" / "toy.g2o").unlink()
    assert datasets.load("toy", download=False) == path  # now from the cache
    assert [p.name for p in isolated.iterdir()] == ["toy.g2o"]


def test_download_checksum_mismatch_deletes_the_file(isolated, toy):
    entry, _ = toy
    entry["sha256"] = "0" * 64
    with pytest.raises(datasets.ChecksumError, match="deleted"):
        datasets.load("toy")
    assert list(isolated.iterdir()) == []


def test_download_failure_names_the_url(isolated, toy, tmp_path):
    entry, _ = toy
    entry["source"] = (tmp_path / "nowhere.g2o").as_uri()
    with pytest.raises(FileNotFoundError, match="nowhere.g2o") as error:
        datasets.load("toy")
    assert datasets.ENV_VAR in str(error.value)
    assert list(isolated.iterdir()) == []


# --- available() and the CLI ---------------------------------------------------------------


def test_available(isolated):
    rows = {name: path for name, _, path in datasets.available()}
    assert set(rows) == set(datasets.registry())
    assert rows["torus3D"] is None
    assert rows["gtsam:Klaus3"] == Path(gtsam.findExampleDataFile("Klaus3.g2o"))


def test_available_reports_bad_checksum_as_missing(isolated):
    isolated.mkdir(parents=True)
    (isolated / "tinyGrid3D.g2o").write_text("not the file\n")
    with pytest.warns(UserWarning, match="tinyGrid3D"):
        rows = {name: path for name, _, path in datasets.available()}
    assert rows["tinyGrid3D"] is None


@pytest.mark.e2e
def test_cli_datasets_lists_the_registry(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "shonan_gtsam", "datasets"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert lines[0].split()[:4] == ["name", "d", "n", "m"]
    small = next(line for line in lines if line.split()[0] == "smallGrid3D")
    assert small.split()[1:4] == ["3", "125", "297"]
    table = lines[: lines.index("")]
    assert len(table) == 1 + len(datasets.registry())
    # the README promises each dataset's source URL and SHA-256
    entry = datasets.registry()["smallGrid3D"]
    sources = "\n".join(lines[len(table) :])
    assert entry["source"] in sources and entry["sha256"] in sources
    assert "gtsam's bundled sphere2500.txt" in sources
    names = [line.split()[0] for line in table[1:]]  # names that `shonan solve` accepts
    assert "sesync:sphere2500" in names and "gtsam:sphere2500" in names
    assert "sphere2500" not in names and "Klaus3" in names
