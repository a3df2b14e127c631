"""Hartley, Trumpf, Dai and Li, "Rotation Averaging" (IJCV 2013): single (Sec. 5), conjugate
(Sec. 6) and multiple (Sec. 7) rotation averaging on numpy arrays, loops in the compiled core.

>>> from shonan_gtsam import averaging
>>> averaging.mean(R, metric="geodesic", order=1).rotation     # the geodesic median of R (n, 3, 3)
"""
from .single import ALGORITHMS, MeanResult, distances, mean

__all__ = ["mean", "MeanResult", "ALGORITHMS", "distances"]
