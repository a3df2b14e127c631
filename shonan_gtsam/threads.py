"""Threads of a solve: the C++ kernels' own (``SHONAN_GTSAM_THREADS``, cpp/parallel.hpp) and
one BLAS thread.

The dense BLAS work of a solve is small (ARPACK's and Lanczos' bases of a few dozen vectors,
Rayleigh-Ritz matrices): a thread pool gains nothing on it, and OpenBLAS's idle threads
spin after each call, taking the cores the C++ factorizations and assemblies run on
(docs/performance.md, "BLAS threads"). So :func:`one_blas_thread` runs the entry points with
every BLAS library loaded (numpy's and scipy's OpenBLAS) limited to one thread, and restores
the user's setting after.
"""
from __future__ import annotations

import functools
from functools import lru_cache


@lru_cache(maxsize=1)
def _controller():
    """threadpoolctl's view of the BLAS libraries loaded now (built once: a few ms)."""
    import scipy.sparse.linalg  # noqa: F401  (loads scipy's OpenBLAS, ARPACK's)
    from threadpoolctl import ThreadpoolController
    return ThreadpoolController()


def one_blas_thread(function):
    """``function`` run with BLAS limited to one thread (module docstring); its signature and
    docstring are kept (``inspect.signature`` sees the original's)."""
    @functools.wraps(function)
    def limited(*args, **kwargs):
        with _controller().limit(limits=1, user_api="blas"):
            return function(*args, **kwargs)
    return limited
