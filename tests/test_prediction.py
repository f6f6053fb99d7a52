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
