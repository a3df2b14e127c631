"""GTSAM's own ``ShonanAveraging3``, the peer every benchmark compares with."""
from __future__ import annotations

import gtsam

from .problem import Problem


def gtsam_parameters() -> gtsam.ShonanAveragingParameters3:
    """GTSAM's fastest configuration: CHOLESKY, Karcher prior off, its default lambda_min
    threshold -1e-4 (run(3, 10) then uses FAST-Sync)."""
    params = gtsam.ShonanAveragingParameters3(gtsam.LevenbergMarquardtParams.CeresDefaults(),
                                              "CHOLESKY")
    params.setKarcherWeight(0.0)
    return params


def gtsam_fast(path) -> gtsam.ShonanAveraging3:
    """``gtsam.ShonanAveraging3`` of a file in the configuration of :func:`gtsam_parameters`."""
    return gtsam.ShonanAveraging3(path, gtsam_parameters())


def gtsam_from_problem(problem: Problem, parameters=None) -> gtsam.ShonanAveraging3:
    """``gtsam.ShonanAveraging3`` of a problem's measurements, keys 0..n-1 (GTSAM requires
    them), isotropic noise of precision kappa (d = 3 only); ``parameters`` default to
    :func:`gtsam_parameters` (pass ``gtsam.ShonanAveragingParameters3()`` for GTSAM's)."""
    measurements = gtsam.BinaryMeasurementsRot3()
    for (i, j), R, kappa in zip(problem.edges.tolist(), problem.rotations, problem.weights):
        measurements.append(gtsam.BinaryMeasurementRot3(
            i, j, gtsam.Rot3(R), gtsam.noiseModel.Isotropic.Precision(3, float(kappa))))
    return gtsam.ShonanAveraging3(measurements,
                                  gtsam_parameters() if parameters is None else parameters)
