"""The former home of the LOBPCG path (now :mod:`shonan_gtsam.eigen`), kept so old imports
work (``lowest_eigenpairs`` here is :func:`shonan_gtsam.eigen.lobpcg_eigenpairs`)."""

from .eigen import MAX_ITERATIONS, block_jacobi  # noqa: F401
from .eigen import lobpcg_eigenpairs as lowest_eigenpairs  # noqa: F401
