"""Certified peak speed and acceleration of a plan between its samples (proofs/README 5.1).

The planner scores candidates on its grid (grid_dt_s, 0.05-0.1 s), so a candidate whose
speed peaks between two samples could pass the grid check and fly faster than v_F,max
(seen: 1.000187 v_F,max on a RampBlend hand-over from an escape, sampled peak 0.99991).
This module bounds |v| and |a| on every interval between samples from the samples'
derivatives, refining only the intervals whose bound reaches the limit.

On an interval [t_i, t_i + h], from the nearer end e (|tau| <= h/2) Taylor's theorem gives
v(t) = v_e + a_e tau + r with |r| <= J tau^2 / 2, and |v_e + a_e tau| is convex in tau, so

    max |v| <= max_e max(|v_e|, |v_e +- a_e h/2|) + J h^2 / 8,
    max |a| <= max_e max(|a_e|, |a_e +- j_e h/2|) + Sn h^2 / 8,

J the largest jerk on the interval (<= the ends' jerk + Sn h / 2) and Sn the largest snap
on it. Sn is the one figure not certified: twice the larger snap of the interval's two
ends (plans are C^4 from smoothsteps, so snap is continuous; between breakpoints it is a
smooth function of t sampled at <= BASE_STEP_S, and twice its end values covers its
variation on such short intervals). Its share of the bound shrinks as h^2 (h^3 through J)
and vanishes where the plan is steady (a cruise at exactly v_F,max, e.g. an escape, stays
certified without refinement). Every breakpoint of the plan (a blend's or a ramp's ends,
an escape's ramp and stop) is a sample, and short pieces between breakpoints get interior
samples, so a hand-over shorter than the grid (a 1 us blend) is seen.
"""

from __future__ import annotations

import numpy as np

from .trajectory import (
    Blend,
    Flee,
    OffsetBump,
    RampBlend,
    Rejoin,
    StraightWithStop,
    TimeWarp,
    Trajectory,
)

__all__ = ["breakpoints", "peak_bounds", "within_limits", "BASE_STEP_S", "MIN_STEP_S", "REL_TOL",
           "MAX_SAMPLES"]

BASE_STEP_S = 0.02  # first sampling step; refined where a bound reaches the limit
MIN_STEP_S = 1e-7  # no interval is refined below this (a bound above the limit there: not flyable)
REL_TOL = 1e-9  # the planner's own tolerance on its limits
MAX_SAMPLES = 200_000  # refinement stops here; a bound still above a limit then rejects the plan
_SHORT_PIECE_SAMPLES = 8  # interior samples between breakpoints closer than BASE_STEP_S


def _ramp_points(start: float, accel: float, cruise: float) -> list[float]:
    """The four joins of a smooth_ramp (where its smoothsteps start and end)."""
    return [start, start + accel, start + cruise, start + accel + cruise]


def breakpoints(traj: Trajectory) -> list[float]:
    """Times where a plan's pieces join (its derivatives above snap may jump there)."""
    if isinstance(traj, Blend):
        return [traj.t0_s, traj.t0_s + traj.duration_s] + breakpoints(traj.old) + breakpoints(traj.new)
    if isinstance(traj, RampBlend):
        return (_ramp_points(traj.t0_s, traj.accel_s, traj.cruise_s)
                + breakpoints(traj.old) + breakpoints(traj.new))
    if isinstance(traj, Rejoin):
        return [traj.t0_s, traj.t0_s + traj.duration_s] + breakpoints(traj.target)
    if isinstance(traj, OffsetBump):
        return (_ramp_points(traj.rise_start_s, traj.accel_s, traj.cruise_s)
                + _ramp_points(traj.fall_start_s, traj.accel_s, traj.cruise_s) + breakpoints(traj.base))
    if isinstance(traj, TimeWarp):
        # the base's joins in warped time lie between tau + shift and tau + shift + delay
        inner = breakpoints(traj.base)
        mapped = [b + traj.shift_s + d for b in inner for d in (0.0, traj.delay_s)]
        return _ramp_points(traj.ramp_start_s, traj.accel_s, traj.cruise_s) + mapped
    if isinstance(traj, Flee):
        pts = [traj.t0_s, traj.t0_s + traj.ramp_s]
        if np.isfinite(traj.stop_s):
            pts += [traj.stop_s, traj.stop_s + traj.stop_ramp_s]
        return pts
    if isinstance(traj, StraightWithStop):
        return [traj._t_brake, traj.arrival_time_s]  # type: ignore[attr-defined]
    return []


def _samples(traj: Trajectory, t0_s: float, t1_s: float) -> np.ndarray:
    n = max(int(np.ceil((t1_s - t0_s) / BASE_STEP_S)), 1) + 1
    grid = np.linspace(t0_s, t1_s, n)
    bps = np.array([b for b in breakpoints(traj) if t0_s < b < t1_s and np.isfinite(b)])
    pts = np.unique(np.concatenate([grid, bps]))
    gaps = np.diff(pts)
    short = np.nonzero(gaps < BASE_STEP_S * 0.999)[0]
    if short.size:
        frac = np.arange(1, _SHORT_PIECE_SAMPLES) / _SHORT_PIECE_SAMPLES
        extra = (pts[short, None] + gaps[short, None] * frac[None, :]).ravel()
        pts = np.unique(np.concatenate([pts, extra]))
    return pts


def _norms(traj: Trajectory, ts: np.ndarray) -> list[np.ndarray]:
    """Velocity .. snap at ts, (n, 3) each, every node of the plan evaluated once (jet)."""
    from .trajectory_jet import jet  # (here, not at import: it imports numba, ~0.4 s of CPU)

    return jet(traj, ts, 4)[1:]


def _interval_bounds(ts: np.ndarray, d: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Upper bounds of |v| and |a| on each interval [ts[i], ts[i+1]] (module docstring)."""
    v, a, j, sn = d
    ns = np.linalg.norm(sn, axis=1)
    snap_bound = 2.0 * np.maximum(ns[:-1], ns[1:])
    h = np.diff(ts)[:, None]
    nv, na, nj = (np.linalg.norm(x, axis=1) for x in (v, a, j))
    ext_v = np.maximum.reduce([nv[:-1], nv[1:], np.linalg.norm(v[:-1] + a[:-1] * h / 2, axis=1),
                               np.linalg.norm(v[1:] - a[1:] * h / 2, axis=1)])
    ext_a = np.maximum.reduce([na[:-1], na[1:], np.linalg.norm(a[:-1] + j[:-1] * h / 2, axis=1),
                               np.linalg.norm(a[1:] - j[1:] * h / 2, axis=1)])
    h = h[:, 0]
    jerk = np.maximum(nj[:-1], nj[1:]) + snap_bound * h / 2
    return ext_v + jerk * h**2 / 8, ext_a + snap_bound * h**2 / 8


def peak_bounds(traj: Trajectory, t0_s: float, t1_s: float, v_max_mps: float = np.inf,
                a_max_mps2: float = np.inf, max_levels: int = 20) -> tuple[float, float]:
    """Upper bounds of max |v| and max |a| of traj on [t0_s, t1_s].

    Intervals whose bound exceeds the given limits are halved (down to MIN_STEP_S), so the
    bounds are tight where they matter; elsewhere they may be loose but stay below the limits.
    """
    if not t1_s > t0_s:
        d = _norms(traj, np.array([t0_s]))
        return float(np.linalg.norm(d[0])), float(np.linalg.norm(d[1]))
    ts = _samples(traj, t0_s, t1_s)
    d = _norms(traj, ts)
    vlim, alim = v_max_mps * (1 + REL_TOL), a_max_mps2 * (1 + REL_TOL)
    for _ in range(max_levels + 1):
        bv, ba = _interval_bounds(ts, d)
        if (np.linalg.norm(d[0], axis=1).max() > vlim or np.linalg.norm(d[1], axis=1).max() > alim):
            break  # a sample beyond a limit: no refinement can certify it
        flagged = np.nonzero(((bv > vlim) | (ba > alim)) & (np.diff(ts) > MIN_STEP_S))[0]
        if not flagged.size or len(ts) > MAX_SAMPLES:
            break  # certified, or refined as far as affordable (the bounds then stand as they are)
        mids = 0.5 * (ts[flagged] + ts[flagged + 1])
        dm = _norms(traj, mids)
        order = np.argsort(np.concatenate([ts, mids]), kind="stable")
        ts = np.concatenate([ts, mids])[order]
        d = [np.concatenate([x, y])[order] for x, y in zip(d, dm, strict=True)]
    return float(np.max(bv)), float(np.max(ba))


def within_limits(traj: Trajectory, t0_s: float, t1_s: float, v_max_mps: float, a_max_mps2: float) -> bool:
    """Certified (module docstring): |v| <= v_max and |a| <= a_max on all of [t0_s, t1_s]."""
    bv, ba = peak_bounds(traj, t0_s, t1_s, v_max_mps, a_max_mps2)
    return bv <= v_max_mps * (1 + REL_TOL) and ba <= a_max_mps2 * (1 + REL_TOL)
