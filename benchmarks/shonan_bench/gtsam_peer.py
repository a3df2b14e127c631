"""GTSAM's own ``ShonanAveraging3``, the peer every benchmark compares with."""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from shonan_gtsam.problem import Problem


def gtsam_parameters(d: int = 3):
    """GTSAM's fastest configuration (``ShonanAveragingParameters{d}``): CHOLESKY, Karcher
    prior off, its default lambda_min threshold -1e-4 (run(d, 10) then uses FAST-Sync)."""
    kind = {2: gtsam.ShonanAveragingParameters2, 3: gtsam.ShonanAveragingParameters3}[d]
    params = kind(gtsam.LevenbergMarquardtParams.CeresDefaults(), "CHOLESKY")
    params.setKarcherWeight(0.0)
    return params


def gtsam_fast(path, d: int = 3):
    """``gtsam.ShonanAveraging{d}`` of a file in the configuration of
    :func:`gtsam_parameters`."""
    kind = {2: gtsam.ShonanAveraging2, 3: gtsam.ShonanAveraging3}[d]
    return kind(path, gtsam_parameters(d))


def gtsam_from_problem(problem: Problem) -> gtsam.ShonanAveraging3:
    """``gtsam.ShonanAveraging3`` of a problem's measurements, keys 0..n-1 (GTSAM requires
    them), isotropic noise of precision kappa (d = 3 only), in :func:`gtsam_parameters`."""
    measurements = gtsam.BinaryMeasurementsRot3()
    for (i, j), R, kappa in zip(problem.edges.tolist(), problem.rotations, problem.weights):
        measurements.append(
            gtsam.BinaryMeasurementRot3(
                i, j, gtsam.Rot3(R), gtsam.noiseModel.Isotropic.Precision(3, float(kappa))
            )
        )
    return gtsam.ShonanAveraging3(measurements, gtsam_parameters())


@dataclass
class GtsamRun:
    """The end of GTSAM's staircase: its rounded rotations (``Values`` of Rot3, keys 0..n-1),
    the lambda_min it reports at its last level p, and its point Q there (``Values`` of SOn)."""

    values: gtsam.Values
    lambda_min: float
    p: int
    Q: gtsam.Values

    @property
    def lifted(self) -> np.ndarray:
        """S (n, p, 3) with S_i = Q_i P, the first 3 columns of Q_i (Shonan eq. 44)."""
        return np.array([self.Q.atSOn(k).matrix()[:, :3] for k in range(self.Q.size())])


def lift(rotations: np.ndarray, p: int) -> gtsam.Values:
    """GTSAM's ``LiftTo<Rot3>(p, values)``: each R_i as diag(R_i, I) in SO(p), keys 0..n-1."""
    values = gtsam.Values()
    for key, R in enumerate(rotations):
        Q = np.eye(p)
        Q[:3, :3] = R
        values.insert(key, gtsam.SOn.FromMatrix(Q))
    return values


def gtsam_staircase(
    shonan: gtsam.ShonanAveraging3,
    rotations: np.ndarray,
    p_min: int,
    p_max: int,
    threshold: float = -1e-4,
) -> GtsamRun:
    """``shonan.run(initial, p_min, p_max)`` of GTSAM 4.3, step for step through its own C++
    calls (``tryOptimizingAt``, ``computeMinEigenVector``, ``initializeWithDescent``,
    ``roundSolution``), so that its last lifted point can be checked.

    GTSAM stops at the first level whose reported lambda_min exceeds ``threshold`` (its
    ``optimalityThreshold``, -1e-4 in :func:`gtsam_parameters`) and raises RuntimeError when
    p_max is reached without that; this returns the same lambda_min and rotations as
    ``run`` and raises the same way (tested).
    """
    Q = lift(rotations, p_min)
    for p in range(p_min, p_max + 1):
        Q = shonan.tryOptimizingAt(p, Q)
        lambda_min, vector = shonan.computeMinEigenVector(Q)
        if lambda_min > threshold:
            return GtsamRun(shonan.roundSolution(Q), float(lambda_min), p, Q)
        if p < p_max:
            Q = shonan.initializeWithDescent(p + 1, Q, vector, lambda_min)
    raise RuntimeError(f"GTSAM's staircase did not reach lambda_min > {threshold} by p = {p_max}")
