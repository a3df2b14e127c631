"""SfM view-graph readers (shonan_gtsam.viewgraph): 1DSfM EGs.txt / cc.txt, plain files."""

import os
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from shonan_gtsam import datasets, viewgraph
from shonan_gtsam.viewgraph import ViewGraphFormatError

R1 = Rotation.from_rotvec([0.1, -0.2, 0.3]).as_matrix()
R2 = Rotation.from_rotvec([-0.5, 0.4, 0.1]).as_matrix()


def _eg_line(i, j, R, digits=6):
    numbers = [f"{v:.{digits}f}" for v in R.ravel()] + ["0.1", "0.2", "0.3"]
    return f"{i} {j} " + " ".join(numbers)


def _write(path: Path, *lines) -> Path:
    path.write_text("\n".join(lines) + "\n")
    return path


def test_1dsfm_reads_rotations_as_printed_and_projects(tmp_path):
    path = _write(tmp_path / "EGs.txt", _eg_line(3, 7, R1), _eg_line(7, 9, R2))
    data = viewgraph.read_1dsfm(path)
    assert data.edges.tolist() == [[3, 7], [7, 9]] and data.lines.tolist() == [1, 2]
    np.testing.assert_allclose(data.rotations, [R1, R2], atol=1e-6)
    assert np.allclose(np.swapaxes(data.rotations, 1, 2) @ data.rotations, np.eye(3), atol=1e-14)
    assert 0 < data.max_correction < 1e-5
    assert data.translations.tolist() == [[0.1, 0.2, 0.3]] * 2
    problem = data.problem()
    assert problem.keys.tolist() == [3, 7, 9] and problem.edges.tolist() == [[0, 1], [1, 2]]


def test_1dsfm_component_restricts_and_counts(tmp_path):
    path = _write(tmp_path / "EGs.txt", _eg_line(3, 7, R1), _eg_line(7, 9, R2), _eg_line(3, 9, R1))
    _write(tmp_path / "cc.txt", "3", "7", "11")
    data = viewgraph.read_1dsfm(path)  # cc.txt beside it, found automatically
    assert data.edges.tolist() == [[3, 7]] and data.outside_component == 2
    assert data.cameras.tolist() == [3, 7, 11]
    assert len(viewgraph.read_1dsfm(path, component=None).edges) == 3
    assert viewgraph.read_1dsfm(path, component=[7, 9]).edges.tolist() == [[7, 9]]


@pytest.mark.parametrize(
    "line,reason",
    [
        (_eg_line(1, 2, R1) + " 5", "expected 14 fields"),
        (_eg_line(1, 2, R1)[:-4] + " x", "'x' is not a number"),
        (_eg_line(1, 2, R1)[:-4] + " nan", "NaN or infinite"),
        (_eg_line(1.5, 2, R1), "integers >= 0"),
        (_eg_line(-1, 2, R1), "integers >= 0"),
        (_eg_line(4, 4, R1), "self-loop on camera 4"),
        (_eg_line(1, 2, -R1), "not a rotation"),
        (_eg_line(1, 2, R1 * 1.01), "not a rotation"),
    ],
)
def test_1dsfm_errors_name_file_and_line(tmp_path, line, reason):
    path = _write(tmp_path / "EGs.txt", _eg_line(0, 1, R1), "", line)
    with pytest.raises(ViewGraphFormatError, match=reason) as error:
        viewgraph.read_1dsfm(path, component=None)
    assert error.value.line == 3 and str(error.value).startswith(f"{path}:3: ")


@pytest.mark.parametrize(
    "ids,reason",
    [
        ("1e19 2", "'1e19' is not a camera id"),
        ("9223372036854775808 2", "'9223372036854775808' is not a camera id"),
        ("\uff11 2", "'\uff11' is not a camera id"),  # full-width digit one
        ("\u0661 2", "'\u0661' is not a camera id"),  # Arabic-Indic digit one
        ("+1 2", "'\\+1' is not a camera id"),
    ],
)
def test_camera_ids_are_ascii_decimal_int64_exactly(tmp_path, ids, reason):
    """Ids are parsed as integers, never through a float: 2^53 + 1 and 2^53 stay distinct,
    2^63 - 1 is the largest; anything else names its file and line."""
    R = " ".join(f"{v:.6f}" for v in R1.ravel())
    exact = _write(
        tmp_path / "exact.txt",
        f"9007199254740993 9007199254740992 {R} 0 0 0",
        f"9223372036854775807 0 {R} 0 0 0",
    )
    assert viewgraph.read_1dsfm(exact, component=None).edges.tolist() == [
        [9007199254740993, 9007199254740992],
        [9223372036854775807, 0],
    ]
    path = _write(tmp_path / "EGs.txt", f"0 1 {R} 0 0 0", f"{ids} {R} 0 0 0")
    with pytest.raises(ViewGraphFormatError, match=reason) as error:
        viewgraph.read_1dsfm(path, component=None)
    assert str(error.value).startswith(f"{path}:2: ")
    cc = tmp_path / "cc.txt"
    cc.write_text(f"0\n{ids.split()[0]}\n", encoding="utf-8")
    with pytest.raises(ViewGraphFormatError, match=f"cc.txt:2: {reason}"):
        viewgraph.read_component(cc)


def test_bytes_that_are_not_text_name_their_line(tmp_path):
    """A latin-1 byte in a field is a format error naming file and line; in a comment it is
    ignored (comments may hold any bytes)."""
    R = " ".join(f"{v:.6f}" for v in R1.ravel()).encode()
    path = tmp_path / "EGs.txt"
    path.write_bytes(b"0 1 " + R + b" 0 0 0 # caf\xe9\n1 2 " + R + b" 0 0 \xe9\n")
    with pytest.raises(ViewGraphFormatError, match=r":2: '\\xe9' is not a number"):
        viewgraph.read_1dsfm(path, component=None)
    path.write_bytes(b"0 1 0 0 0 1 # \xe9\n1 2 0 0 0 \xd9\xa1\n")
    with pytest.raises(ViewGraphFormatError, match=r":2: '\u0661' is not a number"):
        viewgraph.read_relative_rotations(path)


def test_component_errors(tmp_path):
    _write(tmp_path / "EGs.txt", _eg_line(0, 1, R1))
    with pytest.raises(ViewGraphFormatError, match=r"cc.txt:2: 'a' is not a camera id"):
        viewgraph.read_1dsfm(tmp_path / "EGs.txt", component=_write(tmp_path / "cc.txt", "0", "a"))
    with pytest.raises(ViewGraphFormatError, match=r"cc.txt:3: camera 0 listed twice"):
        viewgraph.read_component(_write(tmp_path / "cc.txt", "0", "1", "0"))
    with pytest.raises(ViewGraphFormatError, match="no camera ids"):
        viewgraph.read_component(_write(tmp_path / "cc.txt", ""))
    with pytest.raises(ViewGraphFormatError, match=":1: no measurements"):
        viewgraph.read_1dsfm(_write(tmp_path / "empty.txt", "# nothing"))


def test_plain_file_quaternions_and_matrices(tmp_path):
    x, y, z, w = Rotation.from_matrix(R2).as_quat().tolist()
    path = _write(
        tmp_path / "rel.txt",
        "# i j then a quaternion or a 3x3",
        "0 1 " + " ".join(f"{v:.17g}" for v in R1.ravel()),
        f"1 2 {x!r} {y!r} {z!r} {w!r}  # comment",
    )
    data = viewgraph.read_relative_rotations(path)
    assert data.edges.tolist() == [[0, 1], [1, 2]] and data.lines.tolist() == [2, 3]
    np.testing.assert_allclose(data.rotations, [R1, R2], atol=1e-14)
    assert data.translations is None and data.max_correction < 1e-14


@pytest.mark.parametrize(
    "line,reason",
    [
        ("0 1 0 0 0", "expected 6 fields"),
        ("0 1 0 0 0 0.9", "quaternion norm 0.9"),
        ("0 1 0 0 0 1e", "'1e' is not a number"),
        ("2 2 0 0 0 1", "self-loop"),
        ("0 1 " + " ".join(["0"] * 9), "not a rotation"),
    ],
)
def test_plain_file_errors(tmp_path, line, reason):
    path = _write(tmp_path / "rel.txt", "0 1 0 0 0 1", line)
    with pytest.raises(ViewGraphFormatError, match=reason) as error:
        viewgraph.read_relative_rotations(path)
    assert error.value.line == 2


def test_madrid_metropolis():
    if not os.environ.get(datasets.ENV_VAR):
        pytest.skip("set SHONAN_GTSAM_DATA to the shared benchmark copies")
    data = viewgraph.read_1dsfm(datasets.load("1dsfm:Madrid_Metropolis", download=False))
    entry = datasets.registry()["1dsfm:Madrid_Metropolis"]
    assert len(data.cameras) == entry["n"] and len(data.edges) == entry["m"]
    assert data.outside_component == 0
    assert 1e-7 < data.max_correction < 1e-5  # printed to 6 decimals, projected
    assert data.problem().components()[0] == 1
