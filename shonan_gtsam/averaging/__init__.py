"""Hartley, Trumpf, Dai and Li, "Rotation Averaging" (IJCV 2013): single (Sec. 5), conjugate
(Sec. 6) and multiple (Sec. 7) rotation averaging on numpy arrays, loops in the compiled core.

>>> from shonan_gtsam import averaging
>>> averaging.mean(R, metric="geodesic", order=1).rotation     # the geodesic median of R (n, 3, 3)
>>> averaging.conjugate(R, L, method="quaternion")             # S with R_i S ~ S L_i
>>> averaging.block_jacobi(problem)       # a Result, as solve(problem, method="block-jacobi")

The multiple-averaging functions take a :class:`~shonan_gtsam.Problem` (R_ij ~ R_i^T R_j) and
convert to the paper's R_ij R_i = R_j internally (see :mod:`.multiple`).
"""

from .conjugate import ConjugateConditions, conjugate, conjugate_conditions, conjugate_cost
from .multiple import (
    align,
    block_jacobi,
    chordal_linear,
    govindu,
    l1_weiszfeld,
    multiple_cost,
    quaternion_system,
)
from .single import ALGORITHMS, MeanResult, distances, mean

__all__ = [
    "mean",
    "MeanResult",
    "ALGORITHMS",
    "distances",
    "conjugate",
    "conjugate_conditions",
    "ConjugateConditions",
    "conjugate_cost",
    "govindu",
    "quaternion_system",
    "chordal_linear",
    "block_jacobi",
    "l1_weiszfeld",
    "multiple_cost",
    "align",
]
