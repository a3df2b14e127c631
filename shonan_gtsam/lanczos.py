"""Deprecated spelling: thick-restart Lanczos lives in :mod:`shonan_gtsam.eigen`."""

from .eigen import Eigenpairs, largest_eigenpairs  # noqa: F401
