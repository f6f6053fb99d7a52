"""numba's njit(cache=True) where numba is installed, else the plain Python function.

`njit_typed(*signatures)` compiles the listed signatures only (eagerly, from the cache when it
holds them): for the small helpers that every caller reaches with its own literal or readonly
argument types, which numba would otherwise compile once per caller's types (first use pays each).

Where numba finds no folder it can write a cache to (NUMBA_CACHE_DIR, the source's __pycache__ and
the user's cache folder all unwritable), numba would refuse `cache=True` at import; the kernels are
then compiled without a cache (the same code: every process compiles them again), with one warning.

The quadrotor's inner loops (integration, controller, flatness per sample) are written
on plain floats so that both paths compute the same numbers; numba only makes them fast.
"""

from __future__ import annotations

try:  # pragma: no cover - the import path depends on the installation
    from numba import njit as _njit

    _uncached: list[str] = []  # the kernels numba could not cache (warned about once)

    def _cached_or_not(fn, *sigs):
        try:
            return _njit(*sigs, cache=True, nogil=True)(fn)
        except RuntimeError as e:  # numba: "cannot cache function ...: no locator available ..."
            if "no locator available" not in str(e):
                raise
            if not _uncached:
                import warnings

                warnings.warn(f"ebca: numba can write no cache ({e}); its kernels compile in every process",
                              RuntimeWarning, stacklevel=3)
            _uncached.append(fn.__qualname__)
            return _njit(*sigs, nogil=True)(fn)

    def njit(fn):
        return _cached_or_not(fn)

    def njit_typed(*signatures):
        return lambda fn: _cached_or_not(fn, list(signatures))

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover
    def njit(fn):
        return fn

    def njit_typed(*signatures):
        return njit

    HAVE_NUMBA = False

__all__ = ["njit", "njit_typed", "signature", "HAVE_NUMBA"]



def signature(ret: str, *args: str):
    """A numba signature from short names: "f8", "i8", "b1", "none" (no result), "f8[::1]" (a float64
    vector) and "f8[::1]ro" (readonly: a frozen global array, to which a writable vector converts);
    None without numba (njit_typed then ignores it)."""
    if not HAVE_NUMBA:
        return None
    from numba import types

    def one(name: str):
        scalars = {"f8": types.float64, "i8": types.int64, "b1": types.boolean, "none": types.none}
        if name in scalars:
            return scalars[name]
        if name in ("f8[::1]", "f8[::1]ro"):
            return types.Array(types.float64, 1, "C", readonly=name.endswith("ro"))
        if name == "b1[::1]":
            return types.Array(types.boolean, 1, "C")
        raise ValueError(f"unknown argument type name {name!r}")

    return one(ret)(*(one(a) for a in args))
