"""The C++ tokenizer behind :func:`shonan_gtsam.io.read_pose_graph`, files without information
blocks (issue 13 item 4) and the reader holes of issue 17 item 5, each against an oracle
(Python's ``float``, numpy's inverse, the documented formats).

The subprocess fuzzing of the readers is in ``test_io_fuzz.py``.
"""

from __future__ import annotations

import random
import re
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from shonan_gtsam import Problem, _core, io
from shonan_gtsam.io import G2oFormatError, read_pose_graph

INFO_SE3 = " ".join("1" if a == b else "0" for a in range(6) for b in range(a, 6))
INFO_SE2 = "1 0 0 1 0 1"


def write(tmp_path, text, name="graph.g2o"):
    path = tmp_path / name
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    return path


def error_of(path) -> G2oFormatError:
    with pytest.raises(G2oFormatError) as failure:
        read_pose_graph(path)
    return failure.value


# ---------------------------------------------------------------------------- numbers
def random_tokens(count: int, seed: int) -> list:
    """Decimal and scientific spellings of many magnitudes, as files and printf write them."""
    rng = random.Random(seed)
    special = [
        "0",
        "-0",
        "1.",
        "-.5",
        ".5e1",
        "1E5",
        "+1.5",
        "-0.0",
        "00012.5000",
        "1e-22",
        "1e22",
        "1e23",
        "123456789012345e-22",
        "999999999999999e22",
        "1e-310",
        "5e-324",
        "1e-400",
        "0.1",
        "+.5",
        "9007199254740993",
        "2.2250738585072011e-308",
    ]
    tokens = []
    for _ in range(count):
        x = rng.uniform(-1e3, 1e3) * 10.0 ** rng.randint(-30, 30)
        kind = rng.randrange(6)
        tokens.append(
            [
                repr(x),
                f"{x:.{rng.randint(0, 17)}g}",
                f"{x:.{rng.randint(0, 15)}e}",
                f"{x:.{rng.randint(0, 20)}f}",
                str(rng.randint(-(10 ** rng.randint(1, 20)), 10 ** rng.randint(1, 20))),
                rng.choice(special),
            ][kind]
        )
    return tokens


def test_numbers_are_read_exactly_as_python_float():
    """Every token (fast decimal path or std::from_chars) gives the double Python's float()
    gives, bit for bit."""
    tokens = random_tokens(20000, seed=0)
    text = "".join(f"VERTEX_SE2 {k} {t} 0 0\n" for k, t in enumerate(tokens)).encode()
    records = _core.parse_g2o(text)
    assert records["error"] == ""
    got = records["vertex_translation"][:, 0]
    expected = np.array([float(t) for t in tokens])
    np.testing.assert_array_equal(got.view(np.int64), expected.view(np.int64))


@pytest.mark.parametrize(
    "token",
    [
        "1_0",
        "\u0663",
        "\uff11",
        "0x10",
        "1e",
        "1e+",
        "nan(1)",
        "++1",
        "+-1",
        "1,5",
        "1..0",
        "infinite",
        ".",
        "-",
        "\x00",
    ],
)
def test_numbers_python_or_c_would_misread_are_rejected(tmp_path, token):
    """Digit separators, non-ASCII digits, hexadecimal, NaN payloads: not g2o numbers."""
    error = error_of(write(tmp_path, f"VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 {token} 0 0\n"))
    assert error.line == 2 and "non-numeric" in error.reason


@pytest.mark.parametrize(
    "token, reason",
    [
        ("1_0", "not an integer"),
        ("\u0663", "not an integer"),
        ("\u0661\u0660", "not an integer"),
        ("+5", "not an integer"),
        ("5.0", "not an integer"),
        ("-3", "is negative"),
        ("9223372036854775808", "64-bit"),
        ("18446744073709551617", "64-bit"),
        ("1" * 400, "64-bit"),
        ("-" + "9" * 30, "is negative"),
    ],
)
def test_ids_are_ascii_digits(tmp_path, token, reason):
    """g2o ids are ASCII digits: Python's int() would read '1_0' as 10 and '\u0663' as 3."""
    error = error_of(write(tmp_path, f"EDGE_SE2 0 {token} 1 0 0.1 {INFO_SE2}\n"))
    assert error.line == 1 and reason in error.reason
    assert len(error.reason) < 120  # a huge id is cut in the message


def test_keys_near_two_to_the_63():
    big = 2**63 - 1
    text = f"EDGE_SE2 {big} {big - 1} 1 0 0.1 {INFO_SE2}\n".encode()
    records = _core.parse_g2o(text)
    assert records["edge_ids"].tolist() == [[big, big - 1]]


def test_parse_g2o_checks_its_argument():
    with pytest.raises(TypeError):
        _core.parse_g2o("VERTEX_SE2 0 0 0 0")  # str, not bytes
    with pytest.raises(TypeError):
        _core.parse_g2o(None)


@pytest.mark.skipif(not hasattr(signal, "setitimer"), reason="needs POSIX interval timers")
def test_signal_handlers_run_while_the_reader_parses():
    """The C++ reader checks for signals every kPollLines lines (with the GIL released in
    between): a handler's exception (Ctrl-C's KeyboardInterrupt) stops it within
    milliseconds, not after the whole text."""
    text = b"EDGE_SE2 0 1 1 0 0.1\n" * 3_000_000
    start = time.perf_counter()
    assert len(_core.parse_g2o(text)["edge_line"]) == 3_000_000
    whole = time.perf_counter() - start

    class Stop(Exception):
        pass

    def stop(signum, frame):
        raise Stop

    previous = signal.signal(signal.SIGALRM, stop)
    try:
        signal.setitimer(signal.ITIMER_REAL, whole / 10)
        start = time.perf_counter()
        with pytest.raises(Stop):
            _core.parse_g2o(text)
        assert time.perf_counter() - start < whole / 2
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def test_unreadable_file_is_a_clear_os_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="missing.g2o"):
        read_pose_graph(tmp_path / "missing.g2o")
    with pytest.raises(IsADirectoryError):
        read_pose_graph(tmp_path)


@pytest.mark.e2e
def test_long_line_is_rejected_without_splitting(tmp_path):
    """A 20 MB line is rejected by its field count; the reader's peak memory stays near the
    file's size (the old reader split the line first: 11 bytes per byte)."""
    path = tmp_path / "long.g2o"
    size = 20_000_000
    path.write_bytes(b"VERTEX_SE2 0 0 0 0\nEDGE_SE2 0 1" + b" 1" * (size // 2) + b"\n")
    code = (
        "import resource, sys\n"
        "from shonan_gtsam.io import G2oFormatError, read_pose_graph\n"
        "before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss\n"
        "try:\n"
        f"    read_pose_graph({str(path)!r})\n"
        "except G2oFormatError as error:\n"
        "    print(error.line, error.reason)\n"
        "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=tmp_path
    )  # not the source tree
    first, grown = out.stdout.strip().splitlines()
    assert first.startswith("2 EDGE_SE2 needs 11 fields, found 10000002")
    assert int(grown) * 1024 < 3 * size


# ---------------------------------------------------------------------------- no information
def test_edges_without_information_have_identity_information(tmp_path):
    """RAveSS's files: EDGE_SE3:QUAT i j x y z qx qy qz qw (and EDGE_SE2 i j x y theta)."""
    path = write(
        tmp_path,
        "EDGE_SE3:QUAT 0 1 1 2 3 0 0 0.6 0.8\n"
        f"EDGE_SE3:QUAT 1 2 0 0 0 0 0 0 1 {INFO_SE3.replace('1', '4')}\n"
        "EDGE_SE3:QUAT 2 0 0 0 0 0.6 0 0 0.8\n",
    )
    data = read_pose_graph(path)
    np.testing.assert_array_equal(data.information_given, [False, True, False])
    np.testing.assert_array_equal(data.missing_information, [True, False, True])
    np.testing.assert_array_equal(data.information[0], np.eye(6))
    np.testing.assert_array_equal(data.information[1], 4 * np.eye(6))
    np.testing.assert_allclose(
        data.rotations[0], [[0.28, -0.96, 0], [0.96, 0.28, 0], [0, 0, 1]], atol=1e-15
    )
    np.testing.assert_array_equal(data.translations[0], [1, 2, 3])
    for weights, kappa in [("information", [1, 4, 1]), ("isotropic", [1, 4, 1])]:
        with pytest.warns(
            UserWarning,
            match=r"2 of 3 edges have no information block "
            r"\(first on line 1\)",
        ):
            problem = Problem.from_g2o(path, weights=weights)
        np.testing.assert_allclose(problem.weights, kappa)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert np.all(Problem.from_g2o(path, weights="unit").weights == 1)


def test_2d_edges_without_information(tmp_path):
    path = write(
        tmp_path,
        f"VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 0 1 1 0 0.5\n"
        f"EDGE_SE2 1 0 -1 0 -0.5 {INFO_SE2.replace('1', '9')}\n",
    )
    data = read_pose_graph(path)
    np.testing.assert_array_equal(data.information_given, [False, True])
    np.testing.assert_array_equal(data.information[0], np.eye(3))
    np.testing.assert_allclose(
        data.rotations[0], [[np.cos(0.5), -np.sin(0.5)], [np.sin(0.5), np.cos(0.5)]], atol=1e-15
    )
    with pytest.warns(UserWarning, match="1 of 2 edges"):
        np.testing.assert_allclose(Problem.from_g2o(path).weights, [1, 9])


def test_files_with_information_everywhere_say_so(tmp_path):
    data = read_pose_graph(write(tmp_path, f"EDGE_SE2 0 1 1 0 0.5 {INFO_SE2}\n"))
    assert data.information_given is None and not data.missing_information.any()


@pytest.mark.parametrize(
    "line, reason",
    [
        ("EDGE_SE3:QUAT 0 1 1 2 3 0 0 0 1 1", r"needs 30 fields, found 10 \(or 9 without"),
        ("EDGE_SE2 0 1 1 0", r"needs 11 fields, found 4 \(or 5 without"),
        ("EDGE3 0 1 1 2 3 0 0 0", "needs 29 fields, found 8$"),  # TORO lines keep their block
    ],
)
def test_partial_information_is_rejected(tmp_path, line, reason):
    error = error_of(write(tmp_path, line + "\n"))
    assert error.line == 1 and re.search(reason, error.reason), error.reason


# ---------------------------------------------------------------------------- reader holes
def se3_line(i, j, info) -> str:
    return f"EDGE_SE3:QUAT {i} {j} 0 0 0 0 0 0 1 " + " ".join(repr(float(v)) for v in info)


def diagonal_information(translation, rotation):
    """The 21 file entries of a diagonal information (g2o order: translation first)."""
    return np.diag(np.concatenate([translation, rotation]))[np.triu_indices(6)]


@pytest.mark.parametrize("value", [1e308, 1e200])
def test_huge_information_is_named_by_line(tmp_path, value):
    """kappa = 1e308 would overflow the solvers (a raw ArpackError before): the file's line."""
    path = write(
        tmp_path,
        se3_line(0, 1, diagonal_information([1] * 3, [1] * 3))
        + "\n"
        + se3_line(1, 2, diagonal_information([1] * 3, [value] * 3))
        + "\n",
    )
    read_pose_graph(path)  # a valid file
    with pytest.raises(G2oFormatError, match=r"kappa = .* outside \[1e-150, 1e\+150\]") as failure:
        Problem.from_g2o(path)
    assert failure.value.line == 2 and str(path) in str(failure.value)
    assert Problem.from_g2o(path, weights="unit").m == 2  # the information is unused


@pytest.mark.parametrize("value, where", [(5e-324, "reader"), (1e-300, "weights")])
def test_tiny_information_is_named_by_line(tmp_path, value, where):
    path = write(tmp_path, se3_line(0, 1, diagonal_information([1] * 3, [value] * 3)) + "\n")
    if where == "reader":  # its inverse overflows: not invertible in floating point
        assert error_of(path).line == 1 and "invertible" in error_of(path).reason
    else:
        with pytest.raises(G2oFormatError, match="outside") as failure:
            Problem.from_g2o(path)
        assert failure.value.line == 1


def test_isotropic_weights_on_singular_information(tmp_path):
    """A singular translation block makes the full information singular: weights="isotropic"
    (which inverts it) names the line instead of a bare LinAlgError."""
    path = write(
        tmp_path,
        se3_line(0, 1, diagonal_information([1] * 3, [4] * 3))
        + "\n"
        + se3_line(1, 2, diagonal_information([0, 1, 1], [4] * 3))
        + "\n",
    )
    assert Problem.from_g2o(path).m == 2  # the rotation block alone is fine
    with pytest.raises(G2oFormatError, match="singular") as failure:
        Problem.from_g2o(path, weights="isotropic")
    assert failure.value.line == 2
    # dropped duplicates are not checked: the weights of the kept edges are
    dup = write(
        tmp_path,
        se3_line(0, 1, diagonal_information([1] * 3, [4] * 3))
        + "\n"
        + se3_line(1, 0, diagonal_information([0, 1, 1], [4] * 3))
        + "\n",
        "dup.g2o",
    )
    kept = Problem.from_g2o(dup, weights="isotropic", duplicates="first")
    np.testing.assert_allclose(kept.weights, [4.0])


def test_isotropic_weights_match_numpy_inverse(tmp_path):
    """1/sigma^2 where the rotation variances diag(inv(Omega))[:3] are equal, else 1."""
    rng = np.random.default_rng(3)
    lines, expected = [], []
    for k in range(20):
        B = rng.standard_normal((6, 6))
        info = B @ B.T + 6 * np.eye(6)  # GTSAM order: [rotation, translation]
        if k % 2:
            info[:3, 3:] = info[3:, :3] = 0
            info[:3, :3] = (k + 1) * np.eye(3)  # isotropic rotation variance 1 / (k + 1)
        variances = np.diag(np.linalg.inv(info))[:3]
        expected.append(1 / variances[0] if np.ptp(variances) <= 1e-12 * variances.max() else 1.0)
        perm = [3, 4, 5, 0, 1, 2]  # g2o order: [translation, rotation]
        lines.append(se3_line(k, k + 1, info[np.ix_(perm, perm)][np.triu_indices(6)]))
    path = write(tmp_path, "\n".join(lines) + "\n")
    problem = Problem.from_g2o(path, weights="isotropic")
    np.testing.assert_allclose(problem.weights, expected, rtol=1e-12)
    assert sorted(set(expected))[:2] == [1.0, 2.0]


def test_rotation_precision_against_inverse():
    """The closed form agrees with r / tr(inv) to the inverse's own accuracy, and rejects
    exactly the blocks that are not positive definite."""
    rng = np.random.default_rng(0)
    B = rng.standard_normal((2000, 3, 3))
    scale = 10.0 ** rng.uniform(-100, 100, (2000, 1, 1))  # condition numbers up to ~1e6
    spd = scale * (
        B @ np.swapaxes(B, 1, 2) + 1e-6 * np.eye(3) * (B**2).sum(axis=(1, 2))[:, None, None]
    )
    kappa = io.rotation_precision(spd)
    expected = 3 / np.trace(np.linalg.inv(spd), axis1=1, axis2=2)
    np.testing.assert_allclose(kappa, expected, rtol=1e-8)
    indefinite = spd.copy()
    indefinite[:, 2, 2] = -indefinite[:, 2, 2]
    assert np.isnan(io.rotation_precision(indefinite)).all()
    assert np.isnan(io.rotation_precision(np.zeros((1, 3, 3)))).all()
    assert np.isnan(io.rotation_precision(np.diag([1e-310, 1, 1])[None])).all()
    np.testing.assert_allclose(io.rotation_precision(np.diag([1e308] * 3)[None]), [1e308])
    np.testing.assert_array_equal(io.rotation_precision(np.array([[[4.0]], [[0.0]]])), [4, np.nan])


@pytest.mark.parametrize(
    "blocks, message",
    [
        (np.full((1, 3, 3), np.nan), "finite"),
        (np.ones((2, 2, 2)), r"\(m, 3, 3\)"),
        (np.ones((1, 3, 4)), r"\(m, 3, 3\)"),
        (np.triu(np.ones((3, 3)))[None], "symmetric"),
    ],
)
def test_rotation_precision_checks_its_argument(blocks, message):
    with pytest.raises(ValueError, match=message):
        io.rotation_precision(blocks)
    with pytest.raises(TypeError):
        _core.rotation_precision(np.ones((3, 3)))  # not a stack


@pytest.mark.e2e
def test_cli_names_the_line_of_huge_information(tmp_path):
    """The CLI on a file with 1e308 information: exit 2 and file:line, no traceback."""
    path = write(tmp_path, se3_line(0, 1, diagonal_information([1] * 3, [1e308] * 3)) + "\n")
    shonan = str(Path(sys.executable).with_name("shonan"))
    out = subprocess.run([shonan, "solve", str(path)], capture_output=True, text=True, cwd=tmp_path)
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert f"{path}:1: weights='information': kappa = 1e+308" in out.stderr
