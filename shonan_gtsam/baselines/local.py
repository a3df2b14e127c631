"""LM: the papers' local baseline, GTSAM's Levenberg-Marquardt on SO(3)^n or SO(2)^n.

The graph is GTSAM's own: one ``BetweenFactorRot3`` (``Rot2``) per measurement with an
isotropic noise model of precision kappa, and a ``PriorFactor`` holding the first rotation at
its initial value (that only fixes the gauge: the optimum set contains a point with R_0 at any
value). GTSAM's between error is the geodesic Log(R_ij^-1 R_i^T R_j), so LM minimizes
sum kappa theta_ij^2 / 2, not the chordal f: even from a good start its result sits a little
above the chordal optimum and is usually not certified (Shonan Table 2 counts success as
lambda_min >= -1e-4 or a cost within 5% of the optimum). No certificate is assumed: the
result is certified like every method's, and says what it is.
"""

from __future__ import annotations

import time

import gtsam
import numpy as np

from ..certificate import certify_rotations
from ..graph import gtsam_rotation, rotations_to_values
from ..problem import Problem

_FACTORS = {
    3: (gtsam.BetweenFactorRot3, gtsam.PriorFactorRot3),
    2: (gtsam.BetweenFactorRot2, gtsam.PriorFactorRot2),
}


def rotation_graph(problem: Problem, first: np.ndarray) -> gtsam.NonlinearFactorGraph:
    """GTSAM's graph of between factors (precision kappa) plus a prior at ``first``."""
    d = problem.d
    if d not in _FACTORS:
        raise ValueError(f"GTSAM has rotation factors for d = 2 or 3, not d = {d}")
    between, prior = _FACTORS[d]
    dim = d * (d - 1) // 2
    keys = problem.keys
    graph = gtsam.NonlinearFactorGraph()
    for (i, j), R, kappa in zip(problem.edges.tolist(), problem.rotations, problem.weights):
        graph.add(
            between(
                int(keys[i]),
                int(keys[j]),
                gtsam_rotation(R),
                gtsam.noiseModel.Isotropic.Precision(dim, float(kappa)),
            )
        )
    graph.add(
        prior(int(keys[0]), gtsam_rotation(first), gtsam.noiseModel.Isotropic.Sigma(dim, 1e-6))
    )
    return graph


def solve_lm(
    problem: Problem,
    *,
    init: np.ndarray,
    max_iterations: int = 100,
    rtol: float = 1e-6,
    atol: float = 1e-14,
):
    """GTSAM LM (default parameters, ``max_iterations``) from rotations ``init`` (n, d, d)."""
    start = time.perf_counter()
    graph = rotation_graph(problem, init[0])
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(max_iterations)
    optimizer = gtsam.LevenbergMarquardtOptimizer(
        graph, rotations_to_values(problem.keys, init), params
    )
    values = optimizer.optimize()
    get = values.atRot3 if problem.d == 3 else values.atRot2
    R = np.array([get(int(k)).matrix() for k in problem.keys])
    return certify_rotations(
        problem,
        R,
        "LM",
        rtol=rtol,
        atol=atol,
        seconds=time.perf_counter() - start,
        iterations=optimizer.iterations(),
    )
