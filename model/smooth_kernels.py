"""Compiled element loops for the smoothstep family (model/trajectory.py's hot path).

Every planner candidate, blend and braking ramp evaluates the 9th-order smoothstep, its
derivatives or its integral; numpy spends ~20 ufunc calls (and temporaries) per call on
Horner's rule, the clamp and the mirror. These loops do the same floating-point operations
in the same order on one element at a time (no fused multiply-add: numba compiles without
fastmath), so they return the numpy path's numbers bit for bit (tests/test_engine_caches.py
checks that on generated inputs); numba only removes the overhead. Without numba they are
plain Python and model/trajectory.py keeps its numpy path.
"""

from __future__ import annotations

import numpy as np

from ._jit import HAVE_NUMBA, njit, njit_typed, signature

__all__ = ["HAVE_NUMBA", "smoothstep_into", "integral_into", "ramp_diff_into", "integral_diff_into",
           "ramp_into"]


# one signature each (a writable coefficient vector converts to the readonly one, a literal order
# to int64): without it every caller's literal or frozen-global argument types were a compile of
# their own on first use (4 of _step, 2 of _integral); LLVM still folds a caller's constant order
@njit_typed(signature("f8", "f8", "f8[::1]ro", "i8"))
def _step(si: float, coef: np.ndarray, order: int) -> float:
    """S^(order)(si) as trajectory.smoothstep computes it: clamp, mirror the upper half, Horner.

    A derivative outside (0, 1) is 0.0 whatever Horner's rule gave (the last line), so it is
    returned before the rule is evaluated: the same number, without the work."""
    if order > 0 and not (si > 0.0 and si < 1.0):
        return 0.0
    x = si
    if x < 0.0:
        x = 0.0
    elif x > 1.0:
        x = 1.0
    upper = x > 0.5
    y = 1.0 - x if upper else x
    acc = coef[0]
    for j in range(1, coef.size):
        acc = acc * y + coef[j]
    if order == 0:
        return 1.0 - acc if upper else acc
    if upper and order % 2 == 0:  # even derivatives are odd about s = 1/2
        acc = -acc
    return acc if (si > 0.0 and si < 1.0) else 0.0


@njit_typed(signature("f8", "f8", "f8[::1]ro"))
def _integral(si: float, coef: np.ndarray) -> float:
    """Int_0^si of the clamped smoothstep, as trajectory.smoothstep_integral computes it."""
    x = si
    if x < 0.0:
        x = 0.0
    elif x > 1.0:
        x = 1.0
    acc = coef[0]
    for j in range(1, coef.size):
        acc = acc * x + coef[j]
    excess = si - 1.0
    if excess < 0.0:
        excess = 0.0
    return acc + excess


@njit
def smoothstep_into(s: np.ndarray, coef: np.ndarray, order: int, out: np.ndarray) -> None:
    for i in range(s.size):
        out[i] = _step(s[i], coef, order)


@njit
def integral_into(s: np.ndarray, coef: np.ndarray, out: np.ndarray) -> None:
    for i in range(s.size):
        out[i] = _integral(s[i], coef)


@njit
def ramp_diff_into(s1: np.ndarray, s2: np.ndarray, coef: np.ndarray, order: int, out: np.ndarray) -> None:
    """out = S^(order)(s1) - S^(order)(s2) (the two edges of a smooth_ramp)."""
    for i in range(s1.size):
        out[i] = _step(s1[i], coef, order) - _step(s2[i], coef, order)


@njit
def integral_diff_into(s1: np.ndarray, s2: np.ndarray, coef: np.ndarray, out: np.ndarray) -> None:
    """out = I(s1) - I(s2), I the clamped smoothstep's integral (a smooth_ramp's value)."""
    for i in range(s1.size):
        out[i] = _integral(s1[i], coef) - _integral(s2[i], coef)


@njit
def ramp_into(t: np.ndarray, start: float, accel: float, q: float, k: float, p: float, order: int,
              int_coef: np.ndarray, step_coef: np.ndarray, out: np.ndarray) -> None:
    """smooth_ramp(t, start, accel, cruise, order) for float start, accel, cruise (a curve's own
    ramp: OffsetBump.beta, TimeWarp.sigma, RampBlend.weight), in one loop: s1 = (t - start) /
    accel, s2 = s1 - q (q = cruise / accel), then k (I(s1) - I(s2)) for order 0, else
    (k (S^(order-1)(s1) - S^(order-1)(s2))) / p (k = accel / cruise, p = accel**order, both
    computed by the caller as smooth_ramp's numpy expressions compute them): the same operations
    in the same order as smooth_ramp's array path, per element, so the same numbers."""
    for i in range(t.size):
        s1 = (t[i] - start) / accel
        s2 = s1 - q
        if order == 0:
            out[i] = k * (_integral(s1, int_coef) - _integral(s2, int_coef))
        else:
            out[i] = (k * (_step(s1, step_coef, order - 1) - _step(s2, step_coef, order - 1))) / p
