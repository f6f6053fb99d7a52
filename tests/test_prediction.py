"""Prediction sets contain every admissible leader motion (Assumption 1, and a_L for the option)."""

from __future__ import annotations

import numpy as np
from ebca.model.prediction import AccelBall, SpeedBall
from hypothesis import given
from hypothesis import strategies as st

headings = st.lists(st.floats(0, 2 * np.pi), min_size=1, max_size=6)


@given(hs=headings, vl=st.floats(0.1, 2.0), frac=st.floats(0.0, 1.0), ts=st.floats(0.0, 5.0))
def test_speed_ball_contains_any_speed_bounded_motion(hs, vl, frac, ts):
    """Piecewise straight motion at speed <= v_L from the sample stays inside the ball."""
    dt = 0.5
    p = np.zeros(3)
    centre = p.copy()
    ball = SpeedBall(centre, ts, vl)
    t = ts
    for h in hs:
        p = p + vl * frac * dt * np.array([np.cos(h), np.sin(h), 0.0])
        t += dt
        assert ball.distance(p[None], np.array([t]))[0] <= 1e-12


@given(a=st.floats(0.1, 3.0), v0=st.floats(0.0, 1.0), h0=st.floats(0, 2 * np.pi),
       ha=st.floats(0, 2 * np.pi), tau=st.floats(0.0, 2.0))
def test_accel_ball_contains_accel_bounded_motion(a, v0, h0, ha, tau):
    vl = v0 + a * 2.0 + 0.1
    vel = v0 * np.array([np.cos(h0), np.sin(h0), 0.0])
    acc = a * np.array([np.cos(ha), np.sin(ha), 0.0])
    p = vel * tau + 0.5 * acc * tau**2
    s = AccelBall(np.zeros(3), 0.0, vl, vel, a)
    assert s.distance(p[None], np.array([tau]))[0] <= 1e-9
    # and the max-of-distances is a lower bound: never farther than the speed ball says
    sb = SpeedBall(np.zeros(3), 0.0, vl)
    far = np.array([[5.0, 5.0, 0.0]])
    assert s.distance(far, np.array([tau]))[0] >= sb.distance(far, np.array([tau]))[0] - 1e-12


@given(vl=st.floats(0.2, 2.0), a=st.floats(0.05, 3.0), v_frac=st.floats(0.0, 1.0),
       h0=st.floats(0, 2 * np.pi), hp=st.floats(0, 2 * np.pi), dist=st.floats(0.0, 6.0),
       age0=st.floats(0.0, 4.0), later=st.floats(0.0, 4.0),
       u=st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)))
def test_certificate_ball_holds_the_set_from_then_on(vl, a, v_frac, h0, hp, dist, age0, later, u):
    """plan_emergency certifies an escape against B(c, r + v_L,max (t - t0)), r =
    certificate_radius_m(p0, t0): every point of the set at any later t must lie in that ball.
    For an AccelBall, |p0 - c| - dist(p0, set) is too small where the acceleration ball binds
    (its near side moves at |v_s| + a_L tau > v_L): the red team's r3-accel-ball-head-on."""
    vel = v_frac * vl * np.array([np.cos(h0), np.sin(h0), 0.0])
    sets = [AccelBall(np.zeros(3), 0.0, vl, vel, a), SpeedBall(np.zeros(3), 0.0, vl)]
    p0 = dist * np.array([np.cos(hp), np.sin(hp), 0.0])
    t0, t = age0, age0 + later
    for s in sets:
        if s.distance(p0[None], np.array([t0]))[0] <= 0.0:
            continue  # inside the set: no escape certifies (the projection is at most |p0 - c|)
        r = s.certificate_radius_m(p0, t0)
        if isinstance(s, AccelBall):
            # a point of the set at t: inside the acceleration ball, and inside the speed ball
            q = s.centre_m + s.acc_centre_offset(np.array([t]))[0] + s.acc_radius(t) * np.asarray(u) / max(
                1.0, float(np.linalg.norm(u)))
            if np.linalg.norm(q - s.centre_m) > s.speed_radius(t):
                q = s.centre_m + (q - s.centre_m) * s.speed_radius(t) / np.linalg.norm(q - s.centre_m)
            if s.distance(q[None], np.array([t]))[0] > 1e-12:
                continue
        else:
            q = s.radius(t) * np.asarray(u) / max(1.0, float(np.linalg.norm(u)))
        assert np.linalg.norm(q - s.centre_m) <= r + vl * (t - t0) + 1e-9
