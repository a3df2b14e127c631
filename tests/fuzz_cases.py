"""Fuzz corpus of Problem.from_arrays / from_graph (issue 17.7), run in a child process by
tests/test_fuzz.py so that a crash fails the test instead of killing pytest.

``python tests/fuzz_cases.py COUNT SEED`` prints one JSON line per case: its name and the
outcome, "ok" (accepted; SL and chordal-linear then solved it) or the exception's type.
"""

from __future__ import annotations

import json
import sys

import gtsam
import numpy as np

from shonan_gtsam import Problem, so, solve

BIG = [2**63 - 1, 2**63, 2**64 - 1, -(2**63), 10**30, -1]
BAD_NUMBERS = [np.nan, np.inf, -np.inf, 1e308, 5e-324, -0.0, 0.0]


def _base(rng, m=4, d=3):
    edges = np.array([(k, k + 1) for k in range(m)])
    return edges, so.random_rotations(m, d, rng), np.ones(m)


def corpus(rng):
    """(name, thunk building a Problem) of fixed adversarial inputs."""
    e, R, w = _base(rng)
    cases = []
    for key in BIG:
        cases.append((f"key {key}", lambda k=key: Problem.from_arrays([[0, k]], R[:1])))
        cases.append(
            (
                f"uint64 key {key}",
                lambda k=key: Problem.from_arrays(
                    np.array([[1, k]], dtype=object).astype(np.uint64)
                    if 0 <= k < 2**64
                    else [[1, k]],
                    R[:1],
                ),
            )
        )
        cases.append(
            (f"keys= {key}", lambda k=key: Problem.from_arrays([[1, 2]], R[:1], keys=[1, 2, k]))
        )
    for x in BAD_NUMBERS:
        for where in range(9):
            bad = R.copy()
            bad[1].flat[where] = x
            cases.append((f"rotation entry {where} = {x}", lambda b=bad: Problem.from_arrays(e, b)))
            cases.append(
                (
                    f"projected rotation entry {where} = {x}",
                    lambda b=bad: Problem.from_arrays(e, b, project=True),
                )
            )
        bad = w.copy()
        bad[2] = x
        cases.append((f"weight {x}", lambda b=bad: Problem.from_arrays(e, R, b)))
    shapes = [
        (e[:0], R[:0]),
        (np.zeros((0,)), R[:0]),
        (e[:, :1], R),
        (e[None], R),
        (e, R[:, :2]),
        (e, R[:, :2, :2][:, :1]),
        (e, R[..., None]),
        (e, R[:2]),
        (e, np.zeros((4, 1, 1))),
        (e, np.zeros((4, 0, 0))),
        (e, R.tolist()),
    ]
    cases += [
        (
            f"shapes {a.shape if hasattr(a, 'shape') else a} {np.shape(b)}",
            lambda a=a, b=b: Problem.from_arrays(a, b),
        )
        for a, b in shapes
    ]
    dtypes = [
        e.astype(float),
        e.astype(bool),
        e.astype(str),
        e.astype(object),
        e.astype(np.int8),
        e.astype(np.uint8) + 250,
    ]
    cases += [(f"edges dtype {a.dtype}", lambda a=a: Problem.from_arrays(a, R)) for a in dtypes]
    cases += [
        ("complex rotations", lambda: Problem.from_arrays(e, R + 0j)),
        ("text rotations", lambda: Problem.from_arrays(e, R.astype(str))),
        ("complex weights", lambda: Problem.from_arrays(e, R, w + 1j)),
        ("weights 2-D", lambda: Problem.from_arrays(e, R, w[None])),
        ("keys 2-D", lambda: Problem.from_arrays(e, R, keys=np.arange(5)[None])),
        ("keys empty", lambda: Problem.from_arrays(e, R, keys=[])),
        ("keys float", lambda: Problem.from_arrays(e, R, keys=np.arange(5.0))),
        ("keys repeated", lambda: Problem.from_arrays(e, R, keys=[0, 1, 2, 3, 4, 4])),
        ("2x2 in 3x3 stack", lambda: Problem.from_arrays(e, np.eye(2)[None].repeat(4, 0))),
    ]
    cases += _graph_cases(R)
    return cases


def _graph_cases(R):
    """from_graph: empty, other factors, NaN rotations, bad noise, keys near 2^64."""

    def graph(*factors):
        g = gtsam.NonlinearFactorGraph()
        for f in factors:
            g.add(f)
        return g

    unit = gtsam.noiseModel.Isotropic.Sigma(3, 1.0)
    between = gtsam.BetweenFactorRot3
    cases = [("graph empty", lambda: Problem.from_graph(graph()))]
    for key in (2**63 - 1, 2**63, 2**64 - 1, gtsam.symbol("x", 0), gtsam.symbol("\xff", 1)):
        cases.append(
            (
                f"graph key {key}",
                lambda k=key: Problem.from_graph(graph(between(0, k, gtsam.Rot3(R[0]), unit))),
            )
        )
    for sigma in (0.0, 1e-200, 1e200, np.inf, np.nan):
        cases.append(
            (
                f"graph sigma {sigma}",
                lambda s=sigma: Problem.from_graph(
                    graph(between(0, 1, gtsam.Rot3(R[0]), gtsam.noiseModel.Isotropic.Sigma(3, s)))
                ),
            )
        )
    for x in (np.nan, np.inf, 1e308):
        bad = R[0].copy()
        bad[0, 0] = x
        cases.append(
            (
                f"graph Rot3 entry {x}",
                lambda b=bad: Problem.from_graph(graph(between(0, 1, gtsam.Rot3(b), unit))),
            )
        )
    cases.append(
        (
            "graph prior",
            lambda: Problem.from_graph(graph(gtsam.PriorFactorRot3(0, gtsam.Rot3(), unit))),
        )
    )
    cases.append(
        (
            "graph self-loop",
            lambda: Problem.from_graph(graph(between(3, 3, gtsam.Rot3(R[0]), unit))),
        )
    )
    return cases


def random_cases(rng, count: int):
    """Random mutations: keys, entries, weights and shapes drawn from the values above."""
    cases = []
    for index in range(count):
        m, d = int(rng.integers(1, 6)), int(rng.integers(2, 4))
        e = rng.integers(-3, 8, (m, 2))
        if rng.random() < 0.3:
            e[rng.integers(m), rng.integers(2)] = rng.choice([2**63 - 1, -(2**63), -1, 2**62])
        R = so.random_rotations(m, d, rng) * (1 + rng.choice([0, 1e-7, 1e-3]))
        if rng.random() < 0.3:
            R.flat[rng.integers(R.size)] = rng.choice(BAD_NUMBERS)
        w = 10 ** rng.uniform(-200, 200, m) if rng.random() < 0.3 else rng.random(m)
        project = bool(rng.random() < 0.5)
        cases.append(
            (
                f"random {index}",
                lambda e=e, R=R, w=w, project=project: Problem.from_arrays(
                    e, R, w, project=project
                ),
            )
        )
    return cases


def main(count: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    for name, build in corpus(rng) + random_cases(rng, count):
        try:
            problem = build()
            for method in ("SL", "chordal-linear"):
                solve(problem, method=method)
            outcome = "ok"
        except Exception as error:  # noqa: BLE001 - the parent judges the type
            outcome = type(error).__name__
        print(json.dumps({"case": name, "outcome": outcome}), flush=True)


if __name__ == "__main__":
    main(int(sys.argv[1]), int(sys.argv[2]))
