"""Fuzz cases for the pose-graph readers, run in a child process by ``test_io_fuzz.py``.

``python fuzz_readers.py SEED COUNT [--huge]`` writes COUNT hostile files (seeded), reads each
with :func:`shonan_gtsam.io.read_pose_graph` and :meth:`shonan_gtsam.Problem.from_g2o` (all
three weightings) and accepts only two outcomes: a parse, or a ``G2oFormatError`` naming the
file and a line of it. Anything else prints the case and exits 1; a crash kills the process
(the parent sees the signal). ``--huge`` adds 100 MB lines. The last line of the output is a
JSON summary: cases, parsed, rejected, and the reasons seen.
"""

from __future__ import annotations

import json
import random
import sys
import tempfile
import traceback
import warnings
from collections import Counter
from pathlib import Path

import numpy as np

from shonan_gtsam import Problem
from shonan_gtsam.io import G2oFormatError, read_pose_graph

INT64_MAX = 2**63 - 1
HUGE_IDS = [
    str(INT64_MAX),
    str(INT64_MAX + 1),
    str(2**64),
    str(2**64 + 1),
    str(10**30),
    "9" * 400,
    "0" * 1000 + "1",
    str(-(2**63)),
    "-1",
    "00",
    "1_0",
    "\u0663",
    "+1",
]
SPECIAL_NUMBERS = [
    "nan",
    "-nan",
    "NaN",
    "inf",
    "-inf",
    "Infinity",
    "1e999",
    "-1e400",
    "1e308",
    "-1e308",
    "1.7976931348623157e308",
    "5e-324",
    "1e-320",
    "1e-400",
    "0",
    "-0",
    "1e-300",
    "1e300",
    "0x1p3",
    "1_0",
    "\u0661",
    "",
    "#",
    "\x00",
]


def valid_text(rng: random.Random) -> str:
    """A small valid file: 2D g2o, 3D g2o (with or without information blocks) or TORO."""
    style = rng.choice(["SE2", "SE3:QUAT", "3"])
    n = rng.randint(2, 6)
    ids = rng.sample(range(0, 50), n) if rng.random() < 0.8 else [INT64_MAX - k for k in range(n)]
    lines = []
    if rng.random() < 0.5:
        for i in ids:
            if style == "SE2":
                lines.append(f"VERTEX_SE2 {i} {rng.gauss(0, 5)!r} {rng.gauss(0, 5)!r} 0.3")
            elif style == "SE3:QUAT":
                lines.append(f"VERTEX_SE3:QUAT {i} 1 2 3 0 0 0 1")
            else:
                lines.append(f"VERTEX3 {i} 1 2 3 0.1 0.2 0.3")
    for _ in range(rng.randint(1, 8)):
        a, b = rng.sample(ids, 2)
        info = rng.random() < 0.8
        if style == "SE2":
            tail = " 4 0 0 4 0 9" if info or rng.random() < 0.5 else ""
            lines.append(f"EDGE_SE2 {a} {b} 1 0 {rng.uniform(-3, 3)!r}{tail}")
        else:
            q = np.array([rng.gauss(0, 1) for _ in range(4)])
            q /= np.linalg.norm(q)
            entries = [
                rng.uniform(1, 100) if r == c else rng.uniform(-0.1, 0.1)
                for r in range(6)
                for c in range(r, 6)
            ]
            block = " " + " ".join(f"{v!r}" for v in entries)
            if style == "SE3:QUAT":
                lines.append(
                    f"EDGE_SE3:QUAT {a} {b} 1 2 3 "
                    + " ".join(repr(float(v)) for v in q)
                    + (block if info else "")
                )
            else:
                lines.append(f"EDGE3 {a} {b} 1 2 3 0.1 -0.2 0.3" + block)
    if rng.random() < 0.2:
        lines.append(f"FIX {ids[0]}")
    rng.shuffle(lines)
    return "\n".join(lines) + ("\n" if rng.random() < 0.8 else "")


def replace_field(rng, text: str, pool) -> str:
    lines = text.split("\n")
    k = rng.randrange(len(lines))
    fields = lines[k].split(" ")
    fields[rng.randrange(len(fields))] = rng.choice(pool)
    lines[k] = " ".join(fields)
    return "\n".join(lines)


def case(rng: random.Random, huge: bool) -> tuple[str, bytes]:
    """(kind, file content) of one hostile case."""
    kind = rng.choice(
        [
            "huge id",
            "special number",
            "binary garbage",
            "garbage inside",
            "truncated",
            "empty",
            "near 2^63",
            "long line",
            "valid",
        ]
        + (["100 MB line"] if huge else [])
    )
    if kind == "huge id":
        return kind, replace_field(rng, valid_text(rng), HUGE_IDS).encode()
    if kind == "special number":
        text = valid_text(rng)
        for _ in range(rng.randint(1, 3)):
            text = replace_field(rng, text, SPECIAL_NUMBERS)
        return kind, text.encode()
    if kind == "binary garbage":
        return kind, bytes(rng.randrange(256) for _ in range(rng.randint(0, 3000)))
    if kind == "garbage inside":
        raw = valid_text(rng).encode()
        at = rng.randint(0, len(raw))
        return kind, raw[:at] + bytes(rng.randrange(256) for _ in range(rng.randint(1, 20))) + raw[
            at:
        ]
    if kind == "truncated":
        raw = valid_text(rng).encode()
        return kind, raw[: rng.randint(0, len(raw))]
    if kind == "empty":
        return kind, rng.choice(
            [
                b"",
                b"\n",
                b"\n\n\n",
                b"   \t\n",
                b"# comment\n",
                b"\xef\xbb\xbf",
                b"VERTEX_SE2 0 0 0 0\n",
                b"FIX 0\n",
                b"\r\n\r\n",
            ]
        )
    if kind == "near 2^63":
        keys = [INT64_MAX - rng.randint(0, 3) for _ in range(2)]
        if keys[0] == keys[1]:
            keys[1] -= 4
        return kind, f"EDGE_SE2 {keys[0]} {keys[1]} 1 0 0.1 1 0 0 1 0 1\n".encode()
    if kind == "long line":  # 1 MB: one token, or a million fields
        body = rng.choice([b"1" * 1_000_000, b" 1" * 500_000, b"x" * 1_000_000])
        return kind, b"VERTEX_SE2 0 0 0 0\nEDGE_SE2 0 1 " + body + b"\n"
    if kind == "100 MB line":
        body = rng.choice([b"1" * 100_000_000, b" 1" * 50_000_000])
        return kind, b"EDGE_SE3:QUAT 0 1 " + body + b"\n"
    return kind, valid_text(rng).encode()


def check(path: Path, content: bytes) -> str:
    """'parsed' or the rejection's reason (first words); raises on anything unclear."""
    try:
        data = read_pose_graph(path)
    except G2oFormatError as error:
        assert error.path == str(path) and str(error).startswith(f"{path}:{error.line}: ")
        assert 0 <= error.line <= content.count(b"\n") + 1, error.line
        assert len(str(error)) < 400 + len(str(path)), "message too long"
        return " ".join(error.reason.split()[:3])
    assert len(data.edges) > 0 and np.all(data.edges >= 0)
    for weights in ("information", "unit", "isotropic"):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)
                Problem.from_g2o(path, weights=weights)
        except G2oFormatError as error:
            assert error.path == str(path) and 1 <= error.line <= content.count(b"\n") + 1
    return "parsed"


def main() -> int:
    seed, count = int(sys.argv[1]), int(sys.argv[2])
    huge = "--huge" in sys.argv
    rng = random.Random(seed)
    outcomes = Counter()
    with tempfile.TemporaryDirectory() as folder:
        for index in range(count):
            kind, content = case(rng, huge)
            path = Path(folder) / f"case {index}.g2o"
            path.write_bytes(content)
            try:
                outcomes[check(path, content)] += 1
            except Exception:  # noqa: BLE001 - every other exception is a finding
                print(f"case {index} ({kind}), {len(content)} bytes: {content[:300]!r}")
                traceback.print_exc()
                return 1
            path.unlink()
    parsed = outcomes.pop("parsed", 0)
    print(
        json.dumps(
            {
                "cases": count,
                "parsed": parsed,
                "rejected": sum(outcomes.values()),
                "reasons": dict(outcomes.most_common(12)),
            }
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
