"""The former home of thick-restart Lanczos (now :mod:`shonan_gtsam.eigen`), kept so old
imports work."""

from .eigen import Eigenpairs, largest_eigenpairs  # noqa: F401
