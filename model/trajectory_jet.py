"""All derivatives p, p', .., p^(kmax) of a planned curve in one pass (the "jet"), fast.

The flatness check of every candidate plan and the quadrotor's reference table need
position..snap at the same instants. `Trajectory.derivative(ts, k)` answers one order at
a time, and a composed plan re-evaluates its parts for each order: a Blend's k-th
derivative needs its sides' orders 0..k (the Leibniz sum), a TimeWarp's needs its base's
orders 0..k (Faa di Bruno), a Rejoin's end state needs five evaluations of its target
for each order, so position..snap of a Blend of a TimeWarp cost O(kmax^2) evaluations of
each part. Here each node of the plan's tree is evaluated once for all orders, and the
smoothstep polynomials of model/trajectory.py (value, integral and four derivatives)
come from one compiled loop instead of about 25 small numpy calls a node.

The numbers are the same as `traj.derivative(ts, k)`: every formula below is the class's
own `_derivative`, written out with the same operations in the same order (tests compare
them bit for bit on generated plans, tests/test_flatness_fast.py). A fast path is used for
a class only while that class's evaluation code is the code it was written against
(`FAST_PATH_SOURCES`: a hash of the methods it mirrors); a class changed later (or one
added later) falls back to the generic per-order evaluation, which is always right, and
the test that every fast path is active fails, so the change is noticed.
"""

from __future__ import annotations

import dataclasses
import hashlib
import inspect
from math import comb

import numpy as np

from . import trajectory as _tr
from ._jit import njit
from .trajectory import (
    Blend,
    Flee,
    Hold,
    OffsetBump,
    Piecewise,
    RampBlend,
    Rejoin,
    StraightWithStop,
    TimeWarp,
    Trajectory,
    warp_compose,
)

__all__ = ["jet", "smoothstep_jet", "FAST_PATH_SOURCES", "fast_path_status"]


def _horner_table() -> tuple[np.ndarray, np.ndarray]:
    """Coefficients (highest power first) of S, S', .., S'''' and of the antiderivative, as
    model/trajectory.py's _Horner evaluates them, left-padded with zeros (0 * x + c = c
    exactly, so the padding changes no result). Without them (trajectory.py reorganised)
    no fast path is used: the table is empty and the shared hash cannot match."""
    derivs, integral = getattr(_tr, "_S_DERIVS", None), getattr(_tr, "_S_INT", None)
    try:
        polys = [np.asarray(h.coef, dtype=float) for h in [*derivs[:5], integral]]
    except (TypeError, AttributeError):
        return np.zeros((6, 1)), np.zeros(6, dtype=np.int64)
    width = max(len(c) for c in polys)
    tab = np.zeros((len(polys), width))
    for i, c in enumerate(polys):
        tab[i, width - len(c):] = c
    return tab, np.array([width - len(c) for c in polys], dtype=np.int64)


_COEF, _FIRST = _horner_table()


@njit
def _smoothstep_jet_kernel(s, coef, first):
    """Rows 0..4: smoothstep(s, j) for j = 0..4; row 5: smoothstep_integral(s) (trajectory.py).

    Outside [0, 1] (most samples: a ramp or blend is short against the grid) the clamp makes
    x = 0.0 or 1.0 exactly, so every row is a constant computed once below by the same
    operations (S at y = 0.0, the integral's Horner at x = 0.0 or 1.0; a derivative is 0.0 there
    whatever Horner's rule gave), plus the integral's excess si - 1.0: the same numbers, without
    six Horner polynomials per sample. NaN and the ends 0, 1 take the full evaluation."""
    n = s.shape[0]
    out = np.empty((6, n))
    v = coef[0, first[0]]  # S at y = 0.0 (x = 0.0; x = 1.0 is mirrored to y = 1.0 - 1.0 = 0.0)
    for c in range(first[0] + 1, coef.shape[1]):
        v = v * 0.0 + coef[0, c]
    s_lo, s_hi = v, 1.0 - v
    i_lo = coef[5, first[5]]
    i_hi = coef[5, first[5]]
    for c in range(first[5] + 1, coef.shape[1]):
        i_lo = i_lo * 0.0 + coef[5, c]
        i_hi = i_hi * 1.0 + coef[5, c]
    for i in range(n):
        si = s[i]
        if si < 0.0 or si > 1.0:
            out[0, i] = s_lo if si < 0.0 else s_hi
            for j in range(1, 5):
                out[j, i] = 0.0
            out[5, i] = i_lo + 0.0 if si < 0.0 else i_hi + (si - 1.0)
            continue
        x = min(max(si, 0.0), 1.0)
        upper = x > 0.5
        y = 1.0 - x if upper else x
        inside = si > 0.0 and si < 1.0
        for j in range(5):
            v = coef[j, first[j]]
            for c in range(first[j] + 1, coef.shape[1]):
                v = v * y + coef[j, c]
            if j == 0:
                out[0, i] = 1.0 - v if upper else v
            else:
                if j % 2 == 0 and upper:
                    v = -v
                out[j, i] = v if inside else 0.0
        v = coef[5, first[5]]
        for c in range(first[5] + 1, coef.shape[1]):
            v = v * x + coef[5, c]
        out[5, i] = v + max(si - 1.0, 0.0)
    return out


def smoothstep_jet(s: np.ndarray) -> np.ndarray:
    """(6, len(s)): smoothstep(s, 0..4) and smoothstep_integral(s), as model/trajectory.py."""
    return _smoothstep_jet_kernel(np.ascontiguousarray(s, dtype=float), _COEF, _FIRST)


def _powers(x: float, kmax: int) -> np.ndarray:
    """x**0 .. x**kmax by Python's float power, as the classes compute their scale factors."""
    return np.array([x**k for k in range(kmax + 1)])


# --------------------------------------------------------------------------- compiled leaves
# Each kernel is the class's _derivative for orders 0..K-1 on floats, same operations, same
# order (numba does not contract a * b + c into a fused multiply-add unless told to).

@njit
def _flee_kernel(t, t0, ramp, p0, v0, dv, pw, K, coef, first):
    n = t.shape[0]
    out = np.empty((K, n, 3))
    s = np.empty(n)  # element loops, not array expressions (those compile numba's broadcasting)
    for i in range(n):
        s[i] = (t[i] - t0) / ramp
    S = _smoothstep_jet_kernel(s, coef, first)
    for i in range(n):
        dt = t[i] - t0
        for c in range(3):
            out[0, i, c] = p0[c] + dt * v0[c] + (ramp * S[5, i]) * dv[c]
            if K > 1:
                out[1, i, c] = v0[c] + S[0, i] * dv[c]
            for o in range(2, K):
                out[o, i, c] = (S[o - 1, i] / pw[o - 1]) * dv[c]
    return out


@njit
def _straight_kernel(t, t0, tb, T, v, dist, direction, start, pw, K, coef, first):
    n = t.shape[0]
    out = np.empty((K, n, 3))
    s = np.empty(n)
    for i in range(n):
        s[i] = (t[i] - tb) / T
    S = _smoothstep_jet_kernel(s, coef, first)
    vt = v * T
    v_tb = v * (tb - t0)
    for i in range(n):
        if t[i] < tb:
            arc = v * (t[i] - t0)
        else:
            arc = v_tb + vt * (s[i] - S[5, i])
        arc = min(arc, dist)
        for c in range(3):
            out[0, i, c] = arc * direction[c] + start[c]
        if K > 1:
            a1 = v * (1.0 - S[0, i])
            for c in range(3):
                out[1, i, c] = a1 * direction[c]
        for o in range(2, K):
            ao = -v * S[o - 1, i] / pw[o - 1]
            for c in range(3):
                out[o, i, c] = ao * direction[c]
    return out


@njit
def _ramp_rows(t, start, accel, cruise, pw, K, coef, first):
    """smooth_ramp(t, start, accel, cruise, k) for k < K: (K, n)."""
    n = t.shape[0]
    s1 = np.empty(n)
    s2 = np.empty(n)
    shift = cruise / accel
    for i in range(n):
        s1[i] = (t[i] - start) / accel
        s2[i] = s1[i] - shift
    kk = accel / cruise
    a = _smoothstep_jet_kernel(s1, coef, first)
    b = _smoothstep_jet_kernel(s2, coef, first)
    out = np.empty((K, n))
    for i in range(n):
        out[0, i] = kk * (a[5, i] - b[5, i])
        for o in range(1, K):
            out[o, i] = kk * (a[o - 1, i] - b[o - 1, i]) / pw[o]
    return out


@njit
def _bump_kernel(base, t, rise, fall, accel, cruise, offset, pw, coef, first):
    K, n = base.shape[0], base.shape[1]
    up = _ramp_rows(t, rise, accel, cruise, pw, K, coef, first)
    down = _ramp_rows(t, fall, accel, cruise, pw, K, coef, first)
    out = np.empty((K, n, 3))
    for o in range(K):
        for i in range(n):
            beta = up[o, i] - down[o, i]
            for c in range(3):
                out[o, i, c] = base[o, i, c] + beta * offset[c]
    return out


@njit
def _leibniz_kernel(olds, news, w, scale, binom):
    """out[k] = olds[k] + sum_j C(k, j) (w[j] / scale[j]) (news[k-j] - olds[k-j]), per element and
    in Blend._derivative's order of operations (the hand-over's product rule)."""
    K, m = olds.shape[0], olds.shape[1]
    out = np.empty((K, m, 3))
    for i in range(m):
        for k in range(K):
            for c in range(3):
                acc = olds[k, i, c]
                for j in range(k + 1):
                    sig = w[j, i] / scale[j]
                    acc += binom[k, j] * sig * (news[k - j, i, c] - olds[k - j, i, c])
                out[k, i, c] = acc
    return out


_BINOM = np.array([[float(comb(k, j)) for j in range(5)] for k in range(5)])


def _vec(x) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=float).reshape(3)


# --------------------------------------------------------------------------- per class
# Each returns an array (kmax + 1, len(t), 3).

def _jet_flee(tr: Flee, t: np.ndarray, kmax: int) -> np.ndarray:
    dv = np.asarray(tr.v1_mps) - np.asarray(tr.v0_mps)
    out = _flee_kernel(t, float(tr.t0_s), float(tr.ramp_s), _vec(tr.p0_m), _vec(tr.v0_mps), _vec(dv),
                       _powers(float(tr.ramp_s), kmax), kmax + 1, _COEF, _FIRST)
    if np.isfinite(tr.stop_s):  # the stop, subtracted as Flee._derivative does
        R = tr.stop_ramp_s
        S = smoothstep_jet((t - tr.stop_s) / R)
        v1 = np.asarray(tr.v1_mps)
        out[0] = out[0] - np.outer(R * S[5], v1)
        for o in range(1, kmax + 1):
            out[o] = out[o] - np.outer(S[o - 1] / R ** (o - 1), v1)
    return out


def _jet_straight(tr: StraightWithStop, t: np.ndarray, kmax: int) -> np.ndarray:
    T = float(tr._brake_s)  # type: ignore[attr-defined]
    return _straight_kernel(t, float(tr.t0_s), float(tr._t_brake), T,  # type: ignore[attr-defined]
                            float(tr.speed_mps), float(tr._dist), _vec(tr._dir),  # type: ignore[attr-defined]
                            _vec(tr.start_m), _powers(T, kmax), kmax + 1, _COEF, _FIRST)


def _jet_bump(tr: OffsetBump, t: np.ndarray, kmax: int) -> np.ndarray:
    return _bump_kernel(_jet(tr.base, t, kmax), t, float(tr.rise_start_s), float(tr.fall_start_s),
                        float(tr.accel_s), float(tr.cruise_s), _vec(tr.offset_m),
                        _powers(float(tr.accel_s), kmax), _COEF, _FIRST)


def _jet_blend(tr: Blend, t: np.ndarray, kmax: int) -> np.ndarray:
    s = (t - tr.t0_s) / tr.duration_s
    use_old, use_new = s < 1.0, s > 0.0
    if not use_new.any():
        return _jet(tr.old, t, kmax)
    if not use_old.any():
        return _jet(tr.new, t, kmax)
    i_new, i_old = int(np.argmax(use_new)), int(np.count_nonzero(use_old))
    if i_new <= i_old and use_new[i_new:].all() and use_old[:i_old].all():
        # t ascending (the planner's and plan_limits' grids): the old side is a prefix, the new
        # one a suffix, so slices stand for the masks (every formula is elementwise: the same
        # numbers, without the masks' gathers and scatters). The kernels get what the masks gave
        # them, writable C-contiguous arrays (no new numba signature to compile).
        if not t.flags.writeable:
            t = t.copy()
        out = np.empty((kmax + 1, len(t), 3))
        olds = _jet(tr.old, t[:i_old], kmax)
        news = _jet(tr.new, t[i_new:], kmax)
        out[:, :i_old] = olds
        out[:, i_old:] = news[:, i_old - i_new:]
        if i_new < i_old:
            out[:, i_new:i_old] = _leibniz_kernel(
                np.ascontiguousarray(olds[:, i_new:]), np.ascontiguousarray(news[:, :i_old - i_new]),
                smoothstep_jet(s[i_new:i_old]), _powers(tr.duration_s, kmax), _BINOM[: kmax + 1, : kmax + 1])
        return out
    olds = _jet(tr.old, t[use_old], kmax)
    news = _jet(tr.new, t[use_new], kmax)
    mid = use_old & use_new
    m_old, m_new = mid[use_old], mid[use_new]
    out = np.empty((kmax + 1, len(t), 3))
    out[:, use_old] = olds
    out[:, ~use_old] = news[:, ~m_new]
    if mid.any():
        # contiguous copies: a masked view's layout would be a compile of its own on first use
        c = np.ascontiguousarray
        out[:, mid] = _leibniz_kernel(c(olds[:, m_old]), c(news[:, m_new]), smoothstep_jet(s[mid]),
                                      _powers(tr.duration_s, kmax), c(_BINOM[: kmax + 1, : kmax + 1]))
    return out


def _jet_ramp_blend(tr: RampBlend, t: np.ndarray, kmax: int) -> np.ndarray:
    s = (t - tr.t0_s) / tr.duration_s
    if not (s > 0.0).any():
        return _jet(tr.old, t, kmax)
    if not (s < 1.0).any():
        return _jet(tr.new, t, kmax)
    w = _ramp_rows(t, float(tr.t0_s), float(tr.accel_s), float(tr.cruise_s), _powers(float(tr.accel_s), kmax),
                   kmax + 1, _COEF, _FIRST)
    c = np.ascontiguousarray  # one layout: a view's would be a compile of its own on first use
    return _leibniz_kernel(c(_jet(tr.old, t, kmax)), c(_jet(tr.new, t, kmax)), w, np.ones(kmax + 1),
                           c(_BINOM[: kmax + 1, : kmax + 1]))


def _jet_warp(tr: TimeWarp, t: np.ndarray, kmax: int) -> np.ndarray:
    ramp = _ramp_rows(t, float(tr.ramp_start_s), float(tr.accel_s), float(tr.cruise_s),
                      _powers(float(tr.accel_s), kmax), kmax + 1, _COEF, _FIRST)
    sig = [t - tr.shift_s - tr.delay_s * ramp[0]]
    if kmax >= 1:
        sig.append(1.0 - tr.delay_s * ramp[1])
    sig += [-tr.delay_s * ramp[k] for k in range(2, kmax + 1)]
    base = list(_jet(tr.base, sig[0], kmax))
    return np.stack([warp_compose(base, sig, k) for k in range(kmax + 1)])


def _jet_rejoin(tr: Rejoin, t: np.ndarray, kmax: int) -> np.ndarray:
    T = tr.duration_s
    tau = (t - tr.t0_s) / T
    inside = tau < 1.0
    out = np.empty((kmax + 1, len(t), 3))
    if (~inside).any():
        out[:, ~inside] = _jet(tr.target, t[~inside], kmax)
    if inside.any():
        # planner._hermite_basis_fast: hermite_basis's coefficients made once and evaluated by
        # polyval's operations (no 10 Polynomial objects per order and call): the same numbers,
        # tests/test_planner_kernels.py; a lazy import, the planner imports this module
        from .planner import _hermite_basis_fast

        coeff = tr._coeff()
        tin = np.maximum(tau[inside], 0.0)
        for k in range(kmax + 1):
            out[k][inside] = _hermite_basis_fast(tin, k) @ coeff / T**k
    return out


def _jet_hold(tr: Hold, t: np.ndarray, kmax: int) -> np.ndarray:
    out = np.zeros((kmax + 1, len(t), 3))
    out[0] = tr._derivative(t, 0)
    return out


def _jet_piecewise(tr: Piecewise, t: np.ndarray, kmax: int) -> np.ndarray:
    idx = np.clip(np.searchsorted(tr.starts, t, side="right") - 1, 0, len(tr.pieces) - 1)
    first, last = idx[0], idx[-1] if len(idx) else 0
    if len(idx) and first == last and (idx == first).all():
        return _jet(tr.pieces[first], t, kmax)
    out = np.empty((kmax + 1, len(t), 3))
    for i in np.unique(idx):
        mask = idx == i
        out[:, mask] = _jet(tr.pieces[i], t[mask], kmax)
    return out


# The code each fast path mirrors: if any of it changes, the fast path is switched off.
_MIRRORS = {
    Flee: (Flee._derivative,),
    StraightWithStop: (StraightWithStop.__post_init__, StraightWithStop._arc, StraightWithStop._derivative),
    OffsetBump: (OffsetBump.beta, OffsetBump._derivative),
    Blend: (Blend._derivative,),
    RampBlend: (RampBlend.weight, RampBlend._derivative, RampBlend.duration_s.fget),
    TimeWarp: (TimeWarp.sigma, TimeWarp._derivative),
    Rejoin: (Rejoin._derivative,),
    Hold: (Hold._derivative,),
    Piecewise: (Piecewise._derivative,),
}
_SHARED = tuple(getattr(_tr, name, None) for name in ("smoothstep", "smoothstep_integral", "smooth_ramp",
                                                       "_Horner"))
_FAST = {Flee: _jet_flee, StraightWithStop: _jet_straight, OffsetBump: _jet_bump, Blend: _jet_blend,
         RampBlend: _jet_ramp_blend, TimeWarp: _jet_warp, Rejoin: _jet_rejoin, Hold: _jet_hold,
         Piecewise: _jet_piecewise}

# sha256 (first 16 hex digits) of the mirrored code, recorded when the fast paths were written
FAST_PATH_SOURCES = {
    "shared": "6aec3e17f39dd511",
    "Flee": "ad43a28d4639bf82",
    "StraightWithStop": "920f935144d12f75",
    "OffsetBump": "0c59a3fde2c5850e",
    "Blend": "041805457c099d8f",
    "RampBlend": "d8dfe8557863f370",
    "TimeWarp": "a5f1aee18fb034be",
    "Rejoin": "1590d0d1113e8ccf",
    "Hold": "38d2befbbd0d0330",
    "Piecewise": "6eb2fa535892d6a7",
}


def _digest(objs, cls: type | None = None) -> str:
    try:
        text = "\n".join(inspect.getsource(o) for o in objs)
    except (OSError, TypeError):  # no source (frozen install, a name gone): never trust the fast path
        return "unavailable"
    if cls is None:  # the shared part: the smoothstep polynomials themselves, as the kernels use them
        text += "\n" + repr(_COEF.tolist())
    if cls is not None and dataclasses.is_dataclass(cls):  # a new field changes the curve too
        text += "\n" + ",".join(f.name for f in dataclasses.fields(cls))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def fast_path_status() -> dict[str, tuple[str, str]]:
    """{name: (recorded hash, current hash)} of the code behind each fast path."""
    status = {"shared": (FAST_PATH_SOURCES["shared"], _digest(_SHARED))}
    for cls, objs in _MIRRORS.items():
        status[cls.__name__] = (FAST_PATH_SOURCES[cls.__name__], _digest(objs, cls))
    return status


def _active() -> dict[type, object]:
    status = fast_path_status()
    if status["shared"][0] != status["shared"][1]:
        return {}
    return {cls: fn for cls, fn in _FAST.items() if status[cls.__name__][0] == status[cls.__name__][1]}


_ACTIVE = _active()


def _jet(traj: Trajectory, ts: np.ndarray, kmax: int) -> np.ndarray:
    fn = _ACTIVE.get(type(traj))
    if fn is None or kmax > 4 or len(ts) == 0:
        return np.stack([traj._derivative(ts, k) for k in range(kmax + 1)]).reshape(kmax + 1, len(ts), 3)
    return fn(traj, ts, kmax)  # type: ignore[operator]


def jet(traj: Trajectory, ts: np.ndarray, kmax: int = 4) -> list[np.ndarray]:
    """[p, p', .., p^(kmax)] of traj at ts (each (len(ts), 3)): equal to traj.derivative(ts, k)."""
    return list(_jet(traj, np.ascontiguousarray(ts, dtype=float).reshape(-1), kmax))
