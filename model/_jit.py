"""numba's njit(cache=True) where numba is installed, else the plain Python function.

The quadrotor's inner loops (integration, controller, flatness per sample) are written
on plain floats so that both paths compute the same numbers; numba only makes them fast.
"""

from __future__ import annotations

try:  # pragma: no cover - the import path depends on the installation
    from numba import njit as _njit

    def njit(fn):
        return _njit(cache=True, nogil=True)(fn)

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover
    def njit(fn):
        return fn

    HAVE_NUMBA = False

__all__ = ["njit", "HAVE_NUMBA"]
