"""The reader registry (``datasets.FORMATS``, ``read``, ``detect_format``), the readers' one
error base (``io.FormatError``) and the CLI reading its input once."""

from pathlib import Path

import numpy as np
import pytest

from conftest import bundled, random_problem
from shonan_gtsam import cli, datasets, io, so, viewgraph
from shonan_gtsam.problem import Problem

QUATERNION_LINE = "0 1 0 0 0.7071067811865476 0.7071067811865476\n"


@pytest.fixture
def files(tmp_path):
    """One small file of each text format: name -> path."""
    problem, _ = random_problem(n=5, extra=3, d=3, noise=0.05, seed=0)
    g2o = tmp_path / "graph.g2o"
    io.write_measurements_g2o(g2o, problem.edges, problem.rotations, problem.weights)
    rotations = tmp_path / "rotations.txt"
    rotations.write_text("# i j qx qy qz qw\n" + QUATERNION_LINE)
    egs = tmp_path / "EGs.txt"
    egs.write_text("0 1 1 0 0 0 1 0 0 0 1 0 0 1\n")
    return {
        "g2o": g2o,
        "toro": Path(bundled("sphere2500.txt")),
        "relative_rotations": rotations,
        "1dsfm": egs,
    }


def test_each_format_is_detected_and_read_by_its_reader(files):
    for name, path in files.items():
        assert datasets.detect_format(path) == name
        data = datasets.read(path)
        expected = (
            io.PoseGraphData
            if datasets.FORMATS[name].returns == datasets.POSE_GRAPH
            else viewgraph.ViewGraphData
        )
        assert isinstance(data, expected), name
        assert datasets.view_graph_format(path) == (None if expected is io.PoseGraphData else name)
    data = datasets.read(files["relative_rotations"], "relative_rotations")
    np.testing.assert_allclose(
        data.rotations[0],
        so.quaternions_to_rotations(np.array([0, 0, 0.7071067811865476, 0.7071067811865476])),
    )


def test_read_problem_is_the_problem_of_each_reader(files):
    g2o = datasets.read_problem(files["g2o"])
    expected = Problem.from_g2o(files["g2o"])
    np.testing.assert_array_equal(g2o.edges, expected.edges)
    np.testing.assert_array_equal(g2o.weights, expected.weights)
    view = datasets.read_problem(files["relative_rotations"])
    assert view.m == 1 and np.all(view.weights == 1)


def test_an_unknown_format_is_a_value_error(files):
    with pytest.raises(ValueError, match="format must be one of 'colmap'"):
        datasets.read(files["g2o"], "ply")


def test_every_reader_error_is_a_format_error_and_view_graphs_not_g2o(tmp_path):
    bad = tmp_path / "rotations.txt"
    bad.write_text("0 1 0 0 0 2\n")
    with pytest.raises(
        viewgraph.ViewGraphFormatError, match="rotations.txt:1: quaternion norm"
    ) as error:
        datasets.read(bad)
    assert isinstance(error.value, io.FormatError) and isinstance(error.value, ValueError)
    assert not isinstance(error.value, io.G2oFormatError)
    assert (error.value.path, error.value.line) == (str(bad), 1)
    graph = tmp_path / "bad.g2o"
    graph.write_text("EDGE_SE2 0 1 1 0 abc\n")
    with pytest.raises(io.G2oFormatError) as error:
        datasets.read(graph)
    assert isinstance(error.value, io.FormatError) and error.value.line == 1


def test_format_error_without_a_line_names_the_file_only():
    error = io.FormatError("a.db", None, "no table 'images'")
    assert str(error) == "a.db: no table 'images'" and error.line is None


def _count_reads(monkeypatch, path) -> list:
    """The calls of Path.read_bytes on ``path`` (each reader's one read of the input)."""
    reads, original = [], Path.read_bytes

    def counting(self):
        if self.resolve() == Path(path).resolve():
            reads.append(self)
        return original(self)

    monkeypatch.setattr(Path, "read_bytes", counting)
    return reads


def test_shonan_solve_reads_its_input_once(files, tmp_path, monkeypatch, capsys):
    """--out used to parse the file a second time for its translations."""
    reads = _count_reads(monkeypatch, files["g2o"])
    out = tmp_path / "out.g2o"
    assert cli.main(["solve", str(files["g2o"]), "--quiet", "--out", str(out)]) == cli.CERTIFIED
    assert len(reads) == 1 and out.exists()


def test_shonan_robust_reads_its_input_once(files, monkeypatch, capsys):
    for path in (files["g2o"], files["relative_rotations"]):
        reads = _count_reads(monkeypatch, path)
        assert cli.main(["robust", str(path), "--quiet"]) in (cli.CERTIFIED, cli.NOT_CERTIFIED)
        assert len(reads) == 1, path
