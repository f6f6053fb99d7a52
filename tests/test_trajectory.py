"""Trajectories: exact derivatives, C^4 hand-overs, bounds of the escape."""

from __future__ import annotations

import numpy as np
from ebca.model.trajectory import (
    SMOOTHSTEP_MAX_D1,
    Blend,
    Flee,
    OffsetBump,
    Polyline,
    StraightWithStop,
    smooth_ramp,
    smoothstep,
)
from hypothesis import assume, given
from hypothesis import strategies as st

coord = st.floats(-5, 5)
vec = st.tuples(coord, coord, st.just(1.0)).map(np.array)


def _fd_check(traj, ts, order, h=1e-5, rtol=1e-4, atol=1e-6):
    """derivative(order) agrees with a central difference of derivative(order-1)."""
    num = (traj.derivative(ts + h, order - 1) - traj.derivative(ts - h, order - 1)) / (2 * h)
    np.testing.assert_allclose(traj.derivative(ts, order), num, rtol=rtol, atol=atol)


def test_smoothstep_boundary_conditions():
    s = np.array([0.0, 1.0])
    assert smoothstep(s, 0).tolist() == [0.0, 1.0]
    for k in range(1, 5):
        np.testing.assert_allclose(smoothstep(np.array([1e-12, 1 - 1e-12]), k), 0.0, atol=1e-6)
    grid = np.linspace(0, 1, 10001)
    assert abs(np.max(smoothstep(grid, 1)) - SMOOTHSTEP_MAX_D1) < 1e-6
    assert np.all(np.diff(smoothstep(grid, 0)) >= -1e-16)


@given(start=st.floats(-2, 2), accel=st.floats(0.2, 2), cruise=st.floats(0.2, 3))
def test_smooth_ramp_rises_to_one_with_bounded_rate(start, accel, cruise):
    ts = np.linspace(start - 1, start + accel + cruise + 1, 4001)
    r = smooth_ramp(ts, start, accel, cruise)
    assert abs(r[0]) < 1e-12 and abs(r[-1] - 1.0) < 1e-9
    rate = smooth_ramp(ts, start, accel, cruise, 1)
    assert np.all(rate >= -1e-12) and np.max(rate) <= 1.0 / cruise + 1e-9
    num = np.gradient(r, ts)
    np.testing.assert_allclose(rate[1:-1], num[1:-1], atol=1e-3 / cruise)


@given(p0=vec, p1=vec, speed=st.floats(0.2, 2), brake=st.floats(0.5, 5))
def test_straight_with_stop_reaches_destination_within_bounds(p0, p1, speed, brake):
    assume(np.linalg.norm(p1 - p0) >= speed**2 * SMOOTHSTEP_MAX_D1 / (2 * brake))
    tr = StraightWithStop(p0, p1, speed, brake)
    ts = np.linspace(0, tr.arrival_time_s + 1, 3001)
    np.testing.assert_allclose(tr.position(ts[-1]), p1, atol=1e-9)
    assert np.max(np.linalg.norm(tr.velocity(ts), axis=1)) <= speed + 1e-9
    assert np.max(np.linalg.norm(tr.acceleration(ts), axis=1)) <= brake * (1 + 1e-6)
    _fd_check(tr, ts[5:-5], 1)
    _fd_check(tr, ts[5:-5], 2, atol=1e-4)


@given(off=vec, t0=st.floats(0, 3), dur=st.floats(0.3, 3), accel=st.floats(0.3, 1.5),
       cruise=st.floats(0.3, 2))
def test_blend_matches_old_plan_to_fourth_order_and_new_after(off, t0, dur, accel, cruise):
    base = StraightWithStop(np.zeros(3), np.array([10.0, 0, 0]), 0.5, 1.0)
    new = OffsetBump(base, off - np.array([0, 0, 1.0]), t0, t0 + 4, accel, cruise)
    b = Blend(base, new, t0, dur)
    for k in range(5):
        np.testing.assert_allclose(b.derivative(t0, k), base.derivative(t0, k), atol=1e-9)
        later = t0 + dur + 0.01
        np.testing.assert_allclose(b.derivative(later, k), new.derivative(later, k), atol=1e-9)
    ts = np.linspace(t0 + 0.01, t0 + dur - 0.01, 301)
    _fd_check(b, ts, 1)
    _fd_check(b, ts, 2, atol=1e-3)


@given(v0=st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.just(0.0)).map(np.array),
       ang=st.floats(0, 2 * np.pi), vmax=st.floats(0.5, 2), amax=st.floats(2, 20))
def test_flee_keeps_speed_and_accel_bounds(v0, ang, vmax, amax):
    if np.linalg.norm(v0) > vmax:
        v0 = v0 / np.linalg.norm(v0) * vmax
    v1 = vmax * np.array([np.cos(ang), np.sin(ang), 0.0])
    ramp = 2 * vmax * SMOOTHSTEP_MAX_D1 / amax
    f = Flee(np.zeros(3), v0, v1, 0.0, ramp)
    ts = np.linspace(0, 2 * ramp, 2001)
    assert np.max(np.linalg.norm(f.velocity(ts), axis=1)) <= vmax * (1 + 1e-9)
    assert np.max(np.linalg.norm(f.acceleration(ts), axis=1)) <= amax * (1 + 1e-6)
    np.testing.assert_allclose(f.velocity(ts[-1]), v1, atol=1e-12)
    _fd_check(f, ts[3:-3], 1)


def test_polyline_constant_speed_and_hold():
    pl = Polyline(np.array([[0, 0, 0], [3, 0, 0], [3, 4, 0]], float), 1.0)
    np.testing.assert_allclose(pl.position(5.0), [3, 2, 0])
    np.testing.assert_allclose(pl.position(100.0), [3, 4, 0])
    assert np.linalg.norm(pl.velocity(1.0)) == 1.0 and np.linalg.norm(pl.velocity(8.0)) == 0.0


@given(v0=st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.just(0.0)).map(np.array),
       T=st.floats(0.5, 6.0), off=st.floats(-2, 2))
def test_rejoin_is_c4_at_both_joins(v0, T, off):
    """The Hermite hand-over matches the escape (to snap) at t0 and the target at t0 + T."""
    from ebca.model.trajectory import Rejoin

    nom = StraightWithStop(np.zeros(3), np.array([10.0, 0, 1]), 0.5, 1.0)
    tgt = OffsetBump(nom, np.array([0.0, off, 0.0]), 2.0, 6.0, 0.5, 1.0)
    fl = Flee(np.array([1.0, -1, 1]), v0, np.array([0.0, -1.2, 0]), 0.0, 0.4)
    t0 = 0.2
    start = np.stack([fl.derivative(t0, k) for k in range(5)])
    r = Rejoin(start, tgt, t0, T)
    for k in range(5):
        np.testing.assert_allclose(r.derivative(t0, k), fl.derivative(t0, k), atol=1e-7)
        np.testing.assert_allclose(r.derivative(t0 + T - 1e-10, k), tgt.derivative(t0 + T, k),
                                   atol=1e-4 * max(1.0, T ** -k))
    _fd_check(r, np.linspace(t0 + 0.01, t0 + T - 0.01, 200), 1, atol=1e-5)
