"""Property-based tests of the g2o / TORO reader :func:`shonan_gtsam.io.read_pose_graph`.

The example-based tests in ``test_problem.py`` check one hand-written bad line per reason; here
hypothesis generates small valid files (2D g2o, 3D g2o quaternion, TORO ``VERTEX3``/``EDGE3``,
mixed 3D, ``FIX`` lines, comments and blank lines anywhere, CRLF or LF endings, odd but legal
whitespace and number formats), corrupts one line in a way whose effect is unambiguous, and
checks that the reader raises :class:`G2oFormatError` naming the file and the corrupted line's
1-based *physical* number. Random text must either parse (and then satisfy every invariant of
:class:`PoseGraphData`) or raise a ``ValueError``: never another exception.

Expected values are computed by an oracle written from the documented file formats (module
docstring of ``shonan_gtsam.io``) with gtsam's own ``Rot2`` / ``Rot3`` constructors, not from
the reader's tables.
"""

from __future__ import annotations

import io
import itertools
import math
import re
from dataclasses import dataclass, field, replace

import gtsam
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, event, given, note, settings
from hypothesis import strategies as st

from shonan_gtsam import Problem
from shonan_gtsam.io import G2oFormatError, read_pose_graph

SETTINGS = dict(
    deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large]
)
INT64_MAX = 2**63 - 1
#: The specified quaternion tolerance (shonan_gtsam.io.QUATERNION_TOLERANCE), fixed here so that
#: a change of the reader's constant is caught rather than followed.
QUATERNION_TOLERANCE = 1e-3

# ---------------------------------------------------------------------------- file formats
# Documented layout of every tag: number of ids, number of pose values, information size and
# the information's coordinate order in the file, written as GTSAM [rotation, translation]
# tangent indices (g2o SE2: x y theta; g2o SE3: t r; TORO EDGE3: r t).
ID_COUNT = {
    "VERTEX_SE2": 1,
    "VERTEX_SE3:QUAT": 1,
    "VERTEX3": 1,
    "FIX": 1,
    "EDGE_SE2": 2,
    "EDGE_SE3:QUAT": 2,
    "EDGE3": 2,
}
POSE_COUNT = {"SE2": 3, "SE3:QUAT": 7, "3": 6}
FILE_TO_GTSAM = {
    "EDGE_SE2": [1, 2, 0],
    "EDGE_SE3:QUAT": [3, 4, 5, 0, 1, 2],
    "EDGE3": [0, 1, 2, 3, 4, 5],
}
KNOWN_TAGS = set(ID_COUNT)


def _pose_kind(tag: str) -> str:
    return tag.split("_", 1)[1] if "_" in tag else "3"


def _upper_index(a: int, b: int, k: int) -> int:
    """Index of entry (a, b), a <= b, in the row-major upper triangle of a k x k matrix."""
    return a * k - a * (a - 1) // 2 + (b - a)


def parses_as_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def parses_as_int(text: str) -> bool:
    try:
        int(text)
    except ValueError:
        return False
    return True


def is_one_token(text: str) -> bool:
    """``text`` is one whitespace-free field that stays on one line of a text file."""
    return bool(text) and text.split() == [text] and "\r" not in text and "\n" not in text


# ---------------------------------------------------------------------------- file model
@dataclass
class Content:
    """A data line: ``lead + sep.join(tokens) + trail``."""

    tokens: list
    lead: str = ""
    sep: str = " "
    trail: str = ""

    @property
    def tag(self) -> str:
        return self.tokens[0]

    @property
    def kind(self) -> str:
        return "fix" if self.tag == "FIX" else ("edge" if self.tag.startswith("EDGE") else "vertex")

    def render(self) -> str:
        return self.lead + self.sep.join(self.tokens) + self.trail


@dataclass
class Model:
    """A pose-graph file: ``lines`` holds Content or filler strings (comments, blanks)."""

    d: int
    lines: list
    newline: str = "\n"
    final_newline: bool = True
    declared: set = field(default_factory=set)

    def render(self) -> str:
        text = self.newline.join(
            line.render() if isinstance(line, Content) else line for line in self.lines
        )
        return text + (self.newline if self.final_newline else "")

    def content_numbers(self) -> list:
        """1-based physical line numbers of the data lines."""
        return [k + 1 for k, line in enumerate(self.lines) if isinstance(line, Content)]

    def with_line(self, number: int, tokens: list) -> Model:
        lines = list(self.lines)
        lines[number - 1] = replace(lines[number - 1], tokens=list(tokens))
        return replace(self, lines=lines)

    def without_fillers(self) -> Model:
        return replace(self, lines=[line for line in self.lines if isinstance(line, Content)])


# ---------------------------------------------------------------------------- the oracle
def oracle_pose(tag: str, values: list):
    kind = _pose_kind(tag)
    if kind == "SE2":
        return gtsam.Rot2.fromAngle(values[2]).matrix(), np.array(values[:2])
    if kind == "3":  # TORO: x y z roll pitch yaw, R = Rz(yaw) Ry(pitch) Rx(roll)
        roll, pitch, yaw = values[3:6]
        return gtsam.Rot3.Ypr(yaw, pitch, roll).matrix(), np.array(values[:3])
    q = np.array(values[3:7])
    x, y, z, w = q / np.linalg.norm(q)
    return gtsam.Rot3.Quaternion(w, x, y, z).matrix(), np.array(values[:3])


@dataclass
class Expected:
    d: int
    edges: list = field(default_factory=list)
    rotations: list = field(default_factory=list)
    translations: list = field(default_factory=list)
    information: list = field(default_factory=list)
    lines: list = field(default_factory=list)
    vertices: dict = field(default_factory=dict)
    fixed: list = field(default_factory=list)


def oracle(model: Model) -> Expected:
    """What the reader must return for a valid ``model``."""
    out = Expected(model.d)
    for number, line in zip(
        model.content_numbers(), (entry for entry in model.lines if isinstance(entry, Content))
    ):
        tag, rest = line.tokens[0], line.tokens[1:]
        ids = [int(t) for t in rest[: ID_COUNT[tag]]]
        if tag == "FIX":
            out.fixed.extend(ids)
            continue
        values = [float(t) for t in rest[ID_COUNT[tag] :]]
        R, t = oracle_pose(tag, values)
        if line.kind == "vertex":
            out.vertices[ids[0]] = (R, t)
            continue
        k = 3 if model.d == 2 else 6
        F = np.zeros((k, k))
        F[np.triu_indices(k)] = values[POSE_COUNT[_pose_kind(tag)] :]
        F = F + np.triu(F, 1).T
        g = FILE_TO_GTSAM[tag]
        G = np.zeros((k, k))
        G[np.ix_(g, g)] = F
        out.edges.append(ids)
        out.rotations.append(R)
        out.translations.append(t)
        out.information.append(G)
        out.lines.append(number)
    return out


# ---------------------------------------------------------------------------- generators
FORMATTERS = [repr, "{:.6g}".format, "{:.12e}".format, "{:+.17g}".format, "{:.9f}".format]
SEPARATORS = st.sampled_from([" ", "  ", "\t", " \t ", "\t\t"])
LEADS = st.sampled_from(["", "", "", " ", "\t", "  \t"])
TRAILS = st.sampled_from(["", "", "", " ", "\t", " \t  "])
COMMENT_TEXT = st.text(st.characters(codec="utf-8", exclude_characters="\r\n"), max_size=20)
FILLERS = st.one_of(
    st.sampled_from(
        [
            "",
            " ",
            "\t",
            " \t\f\v ",
            "#",
            "# EDGE_SE2 0 0 nan",
            "#VERTEX_SE2 x",
            "  # indented comment",
            "##",
        ]
    ),
    st.builds(lambda lead, text: lead + "#" + text, LEADS, COMMENT_TEXT),
)
IDS = st.one_of(st.integers(0, 30), st.integers(0, INT64_MAX))


def _unit_quaternion(rng) -> np.ndarray:
    if rng.random() < 0.2:  # axis quaternions, both signs of w
        q = np.zeros(4)
        q[rng.integers(4)] = rng.choice([-1.0, 1.0])
        return q
    q = rng.standard_normal(4)
    return q / np.linalg.norm(q)


def _information(rng, k: int) -> np.ndarray:
    """A well-conditioned positive-definite information in GTSAM order (rounding-proof)."""
    scale = 10 ** rng.uniform(-2, 4)
    if rng.random() < 0.4:
        return np.diag(scale * rng.uniform(1, 10, k))
    B = rng.uniform(-1, 1, (k, k))
    return scale * (B @ B.T / k + np.eye(k))


def _pose_tokens(tag: str, rng, fmt) -> list:
    kind = _pose_kind(tag)
    big = rng.random() < 0.1  # angles far outside [-pi, pi] are legal
    if kind == "SE2":
        values = [
            *(10 * rng.standard_normal(2)),
            rng.uniform(-50, 50) if big else rng.uniform(-math.pi, math.pi),
        ]
    elif kind == "3":
        values = [
            *(10 * rng.standard_normal(3)),
            *(rng.uniform(-50, 50, 3) if big else rng.uniform(-math.pi, math.pi, 3)),
        ]
    else:
        values = [*(10 * rng.standard_normal(3)), *_unit_quaternion(rng)]
    return [fmt(float(v)) for v in values]


def _info_tokens(tag: str, rng, fmt) -> list:
    k = 3 if tag == "EDGE_SE2" else 6
    G = _information(rng, k)
    g = FILE_TO_GTSAM[tag]
    F = G[np.ix_(g, g)]  # file entry (a, b) is GTSAM entry (g[a], g[b])
    return [fmt(float(v)) for v in F[np.triu_indices(k)]]


@st.composite
def g2o_files(draw, styles=("SE2", "SE3:QUAT", "3", "mixed"), declare=None) -> Model:
    """A small valid pose-graph file: 2D g2o ("SE2"), 3D g2o ("SE3:QUAT"), TORO ("3") or
    3D g2o and TORO lines mixed."""
    style = draw(st.sampled_from(styles))
    d = 2 if style == "SE2" else 3
    n = draw(st.integers(2, 6))
    ids = draw(st.lists(IDS, min_size=n, max_size=n, unique=True))
    pairs = [
        (a, (a + step) % n)
        for a, step in draw(
            st.lists(
                st.tuples(st.integers(0, n - 1), st.integers(1, n - 1)), min_size=1, max_size=8
            )
        )
    ]
    declare = draw(st.integers(0, 9)) > 0 if declare is None else declare
    fixes = draw(st.lists(st.sampled_from(ids), max_size=1))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    fmt = draw(st.sampled_from(FORMATTERS))

    def kind_of_line() -> str:
        return style if style != "mixed" else ("SE3:QUAT" if rng.random() < 0.5 else "3")

    def tag(prefix: str) -> str:
        kind = kind_of_line()
        return prefix + ("_" + kind if kind != "3" else "3")

    content = []
    if declare:
        for i in ids:
            t = tag("VERTEX")
            content.append([t, str(i), *_pose_tokens(t, rng, fmt)])
    for a, b in pairs:
        t = tag("EDGE")
        content.append(
            [t, str(ids[a]), str(ids[b]), *_pose_tokens(t, rng, fmt), *_info_tokens(t, rng, fmt)]
        )
    content += [["FIX", str(i)] for i in fixes]
    if draw(st.booleans()):  # any order is legal: edges may precede their vertices
        content = draw(st.permutations(content))

    lines = []
    for tokens in content:
        lines += draw(st.lists(FILLERS, max_size=2))
        lines.append(Content(tokens, draw(LEADS), draw(SEPARATORS), draw(TRAILS)))
    lines += draw(st.lists(FILLERS, max_size=2))
    return Model(
        d,
        lines,
        draw(st.sampled_from(["\n", "\r\n"])),
        draw(st.booleans()),
        set(ids) if declare else set(),
    )


# ---------------------------------------------------------------------------- helpers
_counter = itertools.count()


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    return tmp_path_factory.mktemp("io property")  # a space in the path, on purpose


def write(workdir, text: str | bytes):
    path = workdir / f"graph {next(_counter)}.g2o"
    path.write_bytes(text if isinstance(text, bytes) else text.encode("utf-8"))
    return path


def rotation_block(info: np.ndarray) -> np.ndarray:
    r = 1 if info.shape[-1] == 3 else 3
    return info[..., :r, :r]


def assert_matches_oracle(data, expected: Expected, path) -> None:
    m, d = len(expected.edges), expected.d
    assert data.path == str(path)
    assert data.d == d
    assert data.edges.shape == (m, 2) and data.edges.dtype == np.int64
    np.testing.assert_array_equal(data.edges, expected.edges)
    np.testing.assert_array_equal(data.lines, expected.lines)
    assert data.rotations.shape == (m, d, d)
    eye = np.broadcast_to(np.eye(d), data.rotations.shape)
    np.testing.assert_allclose(np.swapaxes(data.rotations, 1, 2) @ data.rotations, eye, atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(data.rotations), 1.0, atol=1e-12)
    np.testing.assert_allclose(data.rotations, expected.rotations, atol=1e-12)
    np.testing.assert_array_equal(data.translations, expected.translations)
    np.testing.assert_array_equal(data.information, expected.information)
    np.testing.assert_array_equal(data.rotation_information, rotation_block(data.information))
    assert set(data.vertices) == set(expected.vertices)
    for key, (R, t) in expected.vertices.items():
        np.testing.assert_allclose(data.vertices[key][0], R, atol=1e-12)
        np.testing.assert_array_equal(data.vertices[key][1], t)
    assert list(data.fixed) == expected.fixed


def assert_clean_error(path, number: int, reason: str) -> G2oFormatError:
    """The file fails with G2oFormatError ``path:number: <reason matching regex>``."""
    with pytest.raises(G2oFormatError) as failure:
        read_pose_graph(path)
    err = failure.value
    assert isinstance(err, ValueError)
    assert err.line == number, (err.line, number, str(err))
    assert err.path == str(path) and str(path) in str(err)
    assert str(err).startswith(f"{path}:{number}: ")
    assert re.search(reason, err.reason), (reason, err.reason)
    with pytest.raises(G2oFormatError) as again:  # Problem.from_g2o reports the same error
        Problem.from_g2o(path)
    assert again.value.line == number
    return err


# ---------------------------------------------------------------------------- 1. valid files
@settings(max_examples=150, **SETTINGS)
@given(model=g2o_files())
def test_valid_files_parse_as_written(workdir, model):
    text = model.render()
    note(text)
    path = write(workdir, text)
    expected = oracle(model)
    data = read_pose_graph(path)
    assert_matches_oracle(data, expected, path)

    problem = Problem.from_g2o(path)
    keys = set(np.unique(expected.edges).tolist()) | set(expected.vertices)
    assert problem.m == len(expected.edges) and problem.d == model.d
    assert sorted(problem.keys.tolist()) == sorted(keys)
    np.testing.assert_array_equal(problem.keys[problem.edges], expected.edges)
    r = 1 if model.d == 2 else 3
    kappa = [r / np.trace(np.linalg.inv(rotation_block(G))) for G in expected.information]
    np.testing.assert_allclose(problem.weights, kappa, rtol=1e-12)
    assert np.all(Problem.from_g2o(path, weights="unit").weights == 1.0)


# ---------------------------------------------------------------------------- 2. corruptions
NON_NUMERIC = st.one_of(
    st.sampled_from(
        [
            "x",
            "abc",
            "1.2.3",
            "--1",
            "0x10",
            "1e",
            "e5",
            "1,5",
            "1..0",
            "++1",
            "nanx",
            "infinite",
            "1+2",
            "\u00bd",
            "true",
            "None",
            "1e+",
            ".",
            "-",
            "1_",
            "_1",
            "1__0",
            "#",
            "1#",
            "\x00",
        ]
    ),
    st.text(st.characters(codec="utf-8"), min_size=1, max_size=8),
).filter(lambda t: is_one_token(t) and not parses_as_float(t) and not parses_as_int(t))
NON_FINITE = st.sampled_from(
    [
        "nan",
        "NaN",
        "-nan",
        "+nan",
        "inf",
        "-inf",
        "+inf",
        "Inf",
        "INF",
        "infinity",
        "-Infinity",
        "1e999",
        "-1e400",
        "1e309",
    ]
)
NON_INTEGER = st.one_of(
    st.sampled_from(["1.5", "2.0", "0.0", "1e3", "3.", "-.5", ".5", "1e-3", "7.000", "1E2"]),
    st.floats(allow_nan=False, allow_infinity=False).map(repr),  # always has '.' or 'e'
)
NEAR_MISS_TAGS = [
    "EDGE_SE2:QUAT",
    "edge_se2",
    "Edge_SE2",
    "VERTEX_SE3",
    "EDGE_SE3",
    "VERTEX_SE3:QUAT:",
    "EDGE2",
    "VERTEX2",
    "FIX1",
    "FIXED",
    "EDGE_SE3:QUAT\x00",
    "VERTEX_SE2,",
    "EDGE_SE3:EXPMAP",
    "EDGE_SE2_XY",
]
UNKNOWN_TAGS = st.one_of(
    st.sampled_from(NEAR_MISS_TAGS), st.text(st.characters(codec="utf-8"), min_size=1, max_size=12)
).filter(lambda t: is_one_token(t) and t not in KNOWN_TAGS and not t.startswith("#"))
ZERO_OR_NEGATIVE = st.one_of(
    st.sampled_from(["0", "-0", "0.0", "-0.0", "0e0", "-0e5"]),
    st.floats(1e-300, 1e300).map(lambda v: repr(-v)),
)
SCALES = st.one_of(
    st.floats(-10, 10),
    st.floats(1 - 3e-3, 1 + 3e-3),
    st.floats(1 - 9e-4, 1 + 9e-4),
    st.floats(-1 - 9e-4, -1 + 9e-4),
    st.sampled_from([0.0, 2.0, 1e10, 1e-10, -1.0, 1.0005, 0.998]),
)


def _id_positions(c: Content) -> list:
    return list(range(1, 1 + ID_COUNT[c.tag]))


def _quaternion_positions(c: Content) -> list:
    start = 1 + ID_COUNT[c.tag] + 3
    return list(range(start, start + 4))


def _rotation_diagonal_positions(c: Content) -> list:
    """Token positions of the rotation-information diagonal, from the documented orders."""
    g = FILE_TO_GTSAM[c.tag]
    k, r = len(g), (1 if len(g) == 3 else 3)
    start = 1 + ID_COUNT[c.tag] + POSE_COUNT[_pose_kind(c.tag)]
    return [start + _upper_index(a, a, k) for a in range(k) if g[a] < r]


# Each corruption: (applies to this line?, draw -> (new tokens, reason regex or None)).
# A reason of None means the corruption provably leaves the line valid.
def drop_field(draw, model, c):
    """Remove one field after the tag: the field count no longer matches the tag."""
    k = draw(st.integers(1, len(c.tokens) - 1))
    return c.tokens[:k] + c.tokens[k + 1 :], r"needs \d+ fields, found \d+"


def add_field(draw, model, c):
    """Insert one extra numeric field anywhere after the tag: wrong field count."""
    k = draw(st.integers(1, len(c.tokens)))
    extra = draw(st.sampled_from(["0", "1", "1.5", "-2e3", "nan"]))
    return c.tokens[:k] + [extra] + c.tokens[k:], r"needs \d+ fields, found \d+"


def non_numeric(draw, model, c):
    """Replace an id or a number by a token that neither int() nor float() accepts."""
    k = draw(st.integers(1, len(c.tokens) - 1))
    tokens = list(c.tokens)
    tokens[k] = draw(NON_NUMERIC)
    return tokens, ("not an integer" if k in _id_positions(c) else "non-numeric")


def non_finite(draw, model, c):
    """Replace a field by nan / inf (or a literal that overflows to inf)."""
    k = draw(st.integers(1, len(c.tokens) - 1))
    tokens = list(c.tokens)
    tokens[k] = draw(NON_FINITE)
    return tokens, ("not an integer" if k in _id_positions(c) else "NaN or infinite")


def negative_id(draw, model, c):
    """Make a vertex id (of a VERTEX, EDGE or FIX line) a negative integer, -1 or below."""
    k = draw(st.sampled_from(_id_positions(c)))
    tokens = list(c.tokens)
    tokens[k] = str(-draw(st.integers(1, 2**70)))
    return tokens, "is negative"


def non_integer_id(draw, model, c):
    """Make a vertex id a float literal ('2.0', '1e3', repr of any float)."""
    k = draw(st.sampled_from(_id_positions(c)))
    tokens = list(c.tokens)
    tokens[k] = draw(NON_INTEGER)
    return tokens, "not an integer"


def self_loop(draw, model, c):
    """Set one endpoint of an edge to the other one."""
    tokens = list(c.tokens)
    if draw(st.booleans()):
        tokens[2] = tokens[1]
    else:
        tokens[1] = tokens[2]
    return tokens, "self-loop"


def undeclared_vertex(draw, model, c):
    """Point one endpoint of an edge to an id no VERTEX line declares (file has VERTEX
    lines, every other edge is fine, so this edge is the first, and only, offender)."""
    tokens = list(c.tokens)
    new = draw(
        st.one_of(st.integers(0, 40), st.integers(0, INT64_MAX)).filter(
            lambda i: i not in model.declared
        )
    )
    tokens[draw(st.sampled_from([1, 2]))] = str(new)
    return tokens, "no VERTEX line"


def unknown_tag(draw, model, c):
    """Replace the tag by one the reader does not know (never a '#' comment marker)."""
    return [draw(UNKNOWN_TAGS)] + c.tokens[1:], "unknown tag"


def scale_quaternion(draw, model, c):
    """Multiply the quaternion by s. |norm - 1| > tolerance (with a margin) must be
    rejected; within tolerance (again with a margin, s = -1 included) the line stays valid.
    The band within 1% of the tolerance is skipped as ambiguous."""
    s = draw(SCALES)
    tokens = list(c.tokens)
    positions = _quaternion_positions(c)
    for k in positions:
        tokens[k] = repr(float(tokens[k]) * s)
    off = abs(np.linalg.norm([float(tokens[k]) for k in positions]) - 1)
    assume(not 0.99 * QUATERNION_TOLERANCE <= off <= 1.01 * QUATERNION_TOLERANCE)
    return tokens, ("quaternion norm" if off > QUATERNION_TOLERANCE else None)


def rotation_information_nonpositive(draw, model, c):
    """Set a diagonal entry of the rotation block of the information to 0 or a negative
    number: a matrix with a diagonal entry <= 0 is not positive definite (for the dense
    blocks generated here the off-diagonal entries make it strictly indefinite; for diagonal
    blocks eigvalsh returns the diagonal exactly)."""
    tokens = list(c.tokens)
    tokens[draw(st.sampled_from(_rotation_diagonal_positions(c)))] = draw(ZERO_OR_NEGATIVE)
    return tokens, "positive definite"


CORRUPTIONS = {
    drop_field: lambda m, c: True,
    add_field: lambda m, c: True,
    non_numeric: lambda m, c: True,
    non_finite: lambda m, c: True,
    negative_id: lambda m, c: True,
    non_integer_id: lambda m, c: True,
    self_loop: lambda m, c: c.kind == "edge",
    undeclared_vertex: lambda m, c: c.kind == "edge" and bool(m.declared),
    unknown_tag: lambda m, c: True,
    scale_quaternion: lambda m, c: c.tag.endswith("SE3:QUAT"),
    rotation_information_nonpositive: lambda m, c: c.kind == "edge",
}


def test_corruption_tokens_are_what_they_claim():
    """Sanity of the strategies' fixed lists (the drawn ones are filtered)."""
    for t in [
        "nan",
        "NaN",
        "-nan",
        "+nan",
        "inf",
        "-inf",
        "+inf",
        "Inf",
        "INF",
        "infinity",
        "-Infinity",
        "1e999",
        "-1e400",
        "1e309",
    ]:
        assert not math.isfinite(float(t)) and not parses_as_int(t)
    for t in ["1.5", "2.0", "0.0", "1e3", "3.", "-.5", ".5", "1e-3", "7.000", "1E2"]:
        assert parses_as_float(t) and not parses_as_int(t)
    for t in ["0", "-0", "0.0", "-0.0", "0e0", "-0e5"]:
        assert float(t) == 0


# Models each corruption needs (quaternion lines; VERTEX lines to be undeclared).
MODELS = {
    scale_quaternion: g2o_files(styles=("SE3:QUAT", "mixed")),
    undeclared_vertex: g2o_files(declare=True),
}


@pytest.mark.parametrize("corruption", list(CORRUPTIONS), ids=lambda f: f.__name__)
@settings(max_examples=50, **SETTINGS)
@given(data=st.data())
def test_corrupted_line_is_reported(workdir, corruption, data):
    model = data.draw(MODELS.get(corruption, g2o_files()), label="model")
    numbers = [
        k for k in model.content_numbers() if CORRUPTIONS[corruption](model, model.lines[k - 1])
    ]
    assume(numbers)
    number = data.draw(st.sampled_from(numbers), label="line")
    tokens, reason = corruption(data.draw, model, model.lines[number - 1])
    event("error" if reason else "still valid")
    corrupted = model.with_line(number, tokens)
    text = corrupted.render()
    note(f"{corruption.__name__} on line {number}:\n{text}")
    path = write(workdir, text)
    if reason is None:  # still valid: same edges, and the same rotations
        parsed = read_pose_graph(path)
        assert_matches_oracle(parsed, oracle(corrupted), path)
        original = oracle(model)
        np.testing.assert_array_equal(parsed.edges, original.edges)
        np.testing.assert_allclose(parsed.rotations, original.rotations, atol=1e-12)
        Problem.from_g2o(path)
    else:
        assert_clean_error(path, number, reason)


# ---------------------------------------------------------------------------- 3. normalization
UNIT_QUATERNIONS = (
    st.lists(st.floats(-1, 1), min_size=4, max_size=4)
    .filter(lambda q: np.linalg.norm(q) > 0.1)
    .map(lambda q: np.array(q) / np.linalg.norm(q))
)
WITHIN_TOLERANCE = st.floats(1 - 0.999 * QUATERNION_TOLERANCE, 1 + 0.999 * QUATERNION_TOLERANCE)


@settings(max_examples=100, **SETTINGS)
@given(
    q_vertex=UNIT_QUATERNIONS,
    q_edge=UNIT_QUATERNIONS,
    s_vertex=WITHIN_TOLERANCE,
    s_edge=WITHIN_TOLERANCE,
    flip=st.booleans(),
)
def test_quaternions_within_tolerance_are_normalized(
    workdir, q_vertex, q_edge, s_vertex, s_edge, flip
):
    sign = -1.0 if flip else 1.0
    qv = [repr(float(v)) for v in sign * s_vertex * q_vertex]
    qe = [repr(float(v)) for v in s_edge * q_edge]
    assume(abs(np.linalg.norm([float(v) for v in qv]) - 1) < 0.9995 * QUATERNION_TOLERANCE)
    assume(abs(np.linalg.norm([float(v) for v in qe]) - 1) < 0.9995 * QUATERNION_TOLERANCE)
    info = " ".join("1" if a == b else "0" for a in range(6) for b in range(a, 6))
    text = (
        f"VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\nVERTEX_SE3:QUAT 1 1 2 3 {' '.join(qv)}\n"
        f"EDGE_SE3:QUAT 0 1 1 2 3 {' '.join(qe)} {info}\n"
    )
    path = write(workdir, text)
    data = read_pose_graph(path)

    def rotation(tokens):
        x, y, z, w = np.array([float(v) for v in tokens]) / np.linalg.norm(
            [float(v) for v in tokens]
        )
        return gtsam.Rot3.Quaternion(w, x, y, z).matrix()

    np.testing.assert_allclose(data.rotations[0], rotation(qe), atol=1e-12, rtol=0)
    np.testing.assert_allclose(data.vertices[1][0], rotation(qv), atol=1e-12, rtol=0)
    for R in (data.rotations[0], data.vertices[1][0]):
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
    assert Problem.from_g2o(path).m == 1  # would fail the 1e-6 rotation check unnormalized


# ---------------------------------------------------------------------------- 4. comments
@settings(max_examples=100, **SETTINGS)
@given(model=g2o_files())
def test_comments_and_blank_lines_are_ignored(workdir, model):
    """Fillers change nothing but the line numbers, which stay physical."""
    bare = model.without_fillers()
    with_fillers = read_pose_graph(write(workdir, model.render()))
    without = read_pose_graph(write(workdir, bare.render()))
    for name in ("edges", "rotations", "translations", "information"):
        np.testing.assert_array_equal(getattr(with_fillers, name), getattr(without, name))
    assert set(with_fillers.vertices) == set(without.vertices)
    assert with_fillers.fixed == without.fixed
    edge_numbers = [k for k in model.content_numbers() if model.lines[k - 1].kind == "edge"]
    np.testing.assert_array_equal(with_fillers.lines, edge_numbers)
    np.testing.assert_array_equal(
        without.lines, [k for k in bare.content_numbers() if bare.lines[k - 1].kind == "edge"]
    )


@settings(max_examples=100, **SETTINGS)
@given(data=st.data())
def test_comments_do_not_shift_error_lines(workdir, data):
    """The same corruption, with and without fillers, is reported on its physical line."""
    model = data.draw(g2o_files(), label="model")
    number = data.draw(st.sampled_from(model.content_numbers()), label="line")
    tokens = list(model.lines[number - 1].tokens)
    tokens[1] = "-1"  # a negative id: invalid on every kind of line
    corrupted = model.with_line(number, tokens)
    bare = corrupted.without_fillers()
    bare_number = [
        k for k, line in enumerate(corrupted.lines, 1) if isinstance(line, Content)
    ].index(number) + 1
    assert_clean_error(write(workdir, corrupted.render()), number, "negative")
    assert_clean_error(write(workdir, bare.render()), bare_number, "negative")


# ---------------------------------------------------------------------------- 5. garbage
def count_lines(text: str) -> int:
    """Lines as Python's universal-newline reader (the reader's ``open``) counts them."""
    return len(io.StringIO(text, newline=None).readlines())


def assert_parses_or_clean_error(workdir, text: str) -> None:
    """Valid UTF-8 text parses or raises G2oFormatError (the module's promise, stricter than
    "some ValueError"); anything else (OverflowError, IndexError, ...) fails the test."""
    path = write(workdir, text)
    try:
        data = read_pose_graph(path)
    except G2oFormatError as err:
        assert str(path) in str(err) and err.path == str(path)
        assert 0 <= err.line <= count_lines(text)
        assert err.line >= 1 or err.reason == "no edges in file"
        event("G2oFormatError: " + re.sub(r"[0-9'(].*", "", err.reason)[:30])
        return
    # parsed: every invariant of PoseGraphData holds
    m = len(data.edges)
    assert data.d in (2, 3) and m >= 1
    d, k = data.d, (3 if data.d == 2 else 6)
    assert data.edges.shape == (m, 2) and np.all(data.edges >= 0)
    assert np.all(data.edges[:, 0] != data.edges[:, 1])
    assert data.rotations.shape == (m, d, d) and data.translations.shape == (m, d)
    assert data.information.shape == (m, k, k)
    for array in (data.rotations, data.translations, data.information):
        assert np.all(np.isfinite(array))
    np.testing.assert_allclose(
        np.swapaxes(data.rotations, 1, 2) @ data.rotations,
        np.broadcast_to(np.eye(d), data.rotations.shape),
        atol=1e-9,
    )
    np.testing.assert_allclose(np.linalg.det(data.rotations), 1.0, atol=1e-9)
    np.testing.assert_array_equal(data.information, np.swapaxes(data.information, 1, 2))
    # Positive definite, judged after symmetric diagonal scaling (unit diagonal): eigvalsh's
    # absolute error u ||A|| would call [[20, .5, 3], [.5, 27, -1], [3, -1, 9e18]] indefinite.
    blocks = data.rotation_information
    scale = 1 / np.sqrt(np.einsum("kii->ki", blocks))
    assert np.all(np.linalg.eigvalsh(scale[:, :, None] * blocks * scale[:, None, :])[:, 0] > 0)
    assert np.all(np.diff(data.lines) > 0) and 1 <= data.lines[0]
    assert data.lines[-1] <= count_lines(text)
    if data.vertices:
        assert set(data.edges.ravel().tolist()) <= set(data.vertices)
    event("parsed")
    try:
        Problem.from_g2o(path)
    except ValueError:  # e.g. a kappa that under/overflows: rejected, not crashed
        pass


@settings(max_examples=200, **SETTINGS)
@given(text=st.text(st.characters(codec="utf-8")))
def test_arbitrary_text_parses_or_fails_cleanly(workdir, text):
    assert_parses_or_clean_error(workdir, text)


# Fields the reader must cope with, ids at and beyond 2**63 included.
SOUP_TOKENS = st.one_of(
    st.integers(-3, 12).map(str),
    st.integers(0, INT64_MAX).map(str),
    st.integers(INT64_MAX - 2, 2**70).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.floats(-1e3, 1e3).map("{:.3g}".format),
    st.sampled_from(
        [
            "nan",
            "inf",
            "-inf",
            "1e308",
            "-1e308",
            "1e-320",
            "0",
            "-0",
            "1",
            "0.5",
            "1_0",
            "\u0661",
            "\uff11",
            "+1",
            "00",
            "1e999",
            "x",
            "#",
            "",
            "\x00",
            "\u00a0",
            "\u2028",
        ]
    ),
    st.text(st.characters(codec="utf-8", exclude_characters="\r\n"), max_size=4),
)


@st.composite
def token_soup(draw) -> str:
    """Lines with a real tag and roughly the right number of arbitrary fields, so parsing
    gets past the tag and count checks."""
    lines = []
    for _ in range(draw(st.integers(1, 8))):
        tag = draw(st.sampled_from(sorted(KNOWN_TAGS) + ["#", "BOGUS"]))
        count = (
            1
            if tag in ("#", "BOGUS")
            else ID_COUNT[tag]
            + (
                0
                if tag == "FIX"
                else POSE_COUNT[_pose_kind(tag)]
                + ({"EDGE_SE2": 6, "EDGE_SE3:QUAT": 21, "EDGE3": 21}.get(tag, 0))
            )
        )
        count = max(0, count + draw(st.sampled_from([0, 0, 0, 0, -1, 1])))
        fields = draw(st.lists(SOUP_TOKENS, min_size=count, max_size=count))
        lines.append(" ".join([tag, *fields]))
    return draw(st.sampled_from(["\n", "\r\n", "\r"])).join(lines)


# Quaternions like (1e200, 1e200, 0, 0) overflow np.linalg.norm (a RuntimeWarning) before being
# rightly rejected.
@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")
@settings(max_examples=150, **SETTINGS)
@given(text=token_soup())
def test_token_soup_parses_or_fails_cleanly(workdir, text):
    assert_parses_or_clean_error(workdir, text)


@st.composite
def field_mutated_files(draw) -> str:
    """A valid file with a few fields (tag included) replaced by arbitrary tokens."""
    model = draw(g2o_files())
    for _ in range(draw(st.integers(1, 3))):
        number = draw(st.sampled_from(model.content_numbers()))
        tokens = list(model.lines[number - 1].tokens)
        tokens[draw(st.integers(0, len(tokens) - 1))] = draw(SOUP_TOKENS)
        model = model.with_line(number, tokens)
    return model.render()


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")
@settings(max_examples=150, **SETTINGS)
@given(text=field_mutated_files())
def test_field_mutated_files_parse_or_fail_cleanly(workdir, text):
    assert_parses_or_clean_error(workdir, text)


@st.composite
def mutated_files(draw) -> str:
    """A valid file with a few random character-level edits."""
    text = draw(g2o_files()).render()
    for _ in range(draw(st.integers(1, 3))):
        a = draw(st.integers(0, len(text)))
        b = draw(st.integers(a, min(len(text), a + 10)))
        edit = draw(st.sampled_from(["insert", "delete", "replace", "duplicate", "truncate"]))
        junk = draw(st.text(st.characters(codec="utf-8"), min_size=1, max_size=5))
        text = {
            "insert": text[:a] + junk + text[a:],
            "delete": text[:a] + text[b:],
            "replace": text[:a] + junk + text[b:],
            "duplicate": text[:b] + text[a:b] + text[b:],
            "truncate": text[:a],
        }[edit]
    return text


@settings(max_examples=200, **SETTINGS)
@given(text=mutated_files())
def test_mutated_files_parse_or_fail_cleanly(workdir, text):
    assert_parses_or_clean_error(workdir, text)


@pytest.mark.parametrize(
    "raw",
    [
        b"VERTEX_SE2 0 0 0 0\n\xff\xfe 1 0 0 0\n",  # invalid start bytes
        b"VERTEX_SE2 0 0 0 0\n# caf\xe9 (latin-1 comment)\n",  # valid latin-1, invalid UTF-8
        b"EDGE_SE2 0 1 1 0 0.1 1 0 0 1 0 1\n\xc3",  # truncated 2-byte sequence at EOF
    ],
)
def test_invalid_utf8_is_a_value_error(workdir, raw):
    """Invalid UTF-8 gives a G2oFormatError naming the file and line 2."""
    path = write(workdir, raw)
    with pytest.raises(G2oFormatError, match="not UTF-8 text") as failure:
        read_pose_graph(path)
    assert str(path) in str(failure.value) and failure.value.line == 2


def test_a_rotation_block_of_widely_scaled_entries_is_positive_definite(tmp_path):
    """The case hypothesis found: a positive definite rotation information with one diagonal
    entry 9.3e18 is read (eigvalsh alone calls it indefinite: its error is u ||A||)."""
    line = (
        "EDGE3 0 1 1 2 3 0.1 0.2 0.3 "
        + " ".join(
            [
                "19.93",
                "0.47",
                "3.09",
                "0",
                "0",
                "0",
                "27.09",
                "-1.33",
                "0",
                "0",
                "0",
                "9270148515310629889",
                "0",
                "0",
                "0",
                "20",
                "0",
                "0",
                "22",
                "0",
                "22",
            ]
        )
        + "\n"
    )
    path = tmp_path / "scaled.g2o"
    path.write_text(line)
    from shonan_gtsam.io import read_pose_graph

    block = read_pose_graph(path).rotation_information[0]
    assert np.all(np.linalg.eigvalsh(block / np.sqrt(np.outer(np.diag(block), np.diag(block)))) > 0)
    assert np.linalg.cholesky(block)[2, 2] > 0
