"""Threads of a solve: the C++ kernels' own (``SHONAN_GTSAM_THREADS``, cpp/parallel.hpp, or
``threads`` of the entry point: :func:`limited`) and one BLAS thread, whatever ``threads``.

The dense BLAS work of a solve is small (ARPACK's and Lanczos' bases of a few dozen vectors,
Rayleigh-Ritz matrices): a thread pool gains nothing on it, and OpenBLAS's idle threads
spin after each call, taking the cores the C++ factorizations and assemblies run on
(docs/performance.md, "BLAS threads"). So :func:`limited` runs the entry points with
every BLAS library loaded (numpy's and scipy's OpenBLAS) limited to one thread, and restores
the user's setting after.
"""

from __future__ import annotations

import contextlib
import os
from functools import lru_cache

#: The C++ kernels' thread count (cpp/parallel.hpp).
_VARIABLE = "SHONAN_GTSAM_THREADS"


@lru_cache(maxsize=1)
def _controller():
    """threadpoolctl's view of the BLAS libraries loaded now (built once: a few ms)."""
    import scipy.sparse.linalg  # noqa: F401  (loads scipy's OpenBLAS, ARPACK's)
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


@contextlib.contextmanager
def limited(threads: int | None = None):
    """A block run with BLAS limited to one thread (whatever ``threads``: module docstring)
    and the C++ kernels to ``threads`` (``SHONAN_GTSAM_THREADS`` set for the block, read by
    cpp/parallel.hpp at each parallel section; None: left as it is). The user's settings
    are restored after."""
    with _controller().limit(limits=1, user_api="blas"):
        if threads is None:
            yield
            return
        previous = os.environ.get(_VARIABLE)
        os.environ[_VARIABLE] = str(threads)
        try:
            yield
        finally:
            if previous is None:
                del os.environ[_VARIABLE]
            else:
                os.environ[_VARIABLE] = previous
