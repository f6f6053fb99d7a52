"""Event rules (3)-(5) against closed forms, and the certified crossing search."""

from __future__ import annotations

import numpy as np
from ebca.model.events import first_crossing, next_event_time, predict_schedule
from ebca.model.prediction import SpeedBall
from ebca.model.trajectory import Hold, Polyline
from hypothesis import given
from hypothesis import strategies as st


@given(d0=st.floats(2.0, 10.0), thr=st.floats(0.3, 1.5), vl=st.floats(0.1, 2.0),
       ts=st.floats(-1.0, 1.0))
def test_stationary_follower_event_time_closed_form(d0, thr, vl, ts):
    """dist(p_F, B(c, v_L (t - t_s))) = thr at t = t_s + (d0 - thr) / v_L."""
    p = np.array([0.0, 0.0, 1.0])
    c = p + np.array([d0, 0.0, 0.0])
    ball = SpeedBall(c, ts, vl)
    t_event = next_event_time(Hold(p), ball, thr, max(ts, 0.0), 100.0, 1.0)
    expect = ts + (d0 - thr) / vl
    assert t_event is not None
    assert abs(t_event - max(expect, max(ts, 0.0))) < 1e-9


@given(d0=st.floats(3.0, 10.0), thr=st.floats(0.3, 1.5), vl=st.floats(0.1, 1.0),
       vf=st.floats(0.1, 1.5), angle=st.floats(0, 2 * np.pi))
def test_follower_heading_at_centre_closed_form(d0, thr, vl, vf, angle):
    """Follower closing on the set's centre at v_F: (d0 - thr) / (v_F + v_L)."""
    u = np.array([np.cos(angle), np.sin(angle), 0.0])
    c = np.array([0.0, 0.0, 1.0])
    start = c + d0 * u
    fol = Polyline(np.stack([start, c]), vf, 0.0)
    t_event = next_event_time(fol, SpeedBall(c, 0.0, vl), thr, 0.0, 100.0, vf)
    assert t_event is not None
    assert abs(t_event - (d0 - thr) / (vf + vl)) < 1e-9


@given(depth=st.floats(1e-5, 0.1), t_dip=st.floats(0.5, 9.0))
def test_certified_search_finds_narrow_dips(depth, t_dip):
    """min(L|t - t_dip| - depth, 1): below zero only for 2 depth / L seconds, still found."""
    L = 10.0

    def f(ts):
        return np.minimum(L * np.abs(ts - t_dip) - depth, 1.0)

    t = first_crossing(f, L, 0.0, 10.0)
    assert t is not None
    assert abs(t - (t_dip - depth / L)) < 1e-7


def test_no_crossing_returns_none():
    assert first_crossing(lambda ts: 1.0 + 0 * ts, 1.0, 0.0, 50.0) is None


@given(tau=st.floats(0.0, 0.2), vl=st.floats(0.5, 1.0))
def test_schedule_communication_times(tau, vl):
    """(4): t_c,1 = t_1 - 2 tau_max; (5): t_c,k = t_k - tau_max; t_c,k < t_k, increasing."""
    fol = Hold(np.array([10.0, 0, 1.0]))
    leader = Polyline(np.array([[0, 3, 1.0], [40, 3, 1.0]]), 0.5, 0.0)
    first = SpeedBall(np.array([0, 3, 1.0]), 0.0, vl)
    sch = predict_schedule(fol, leader, first, threshold_m=1.1, t_now_s=0.0, t_until_s=40.0,
                           v_leader_max_mps=vl, v_follower_max_mps=0.0, tau_max_s=tau)
    assert len(sch) >= 3
    ev, tc = np.array(sch.event_times_s), np.array(sch.send_times_s)
    assert abs(tc[0] - (ev[0] - 2 * tau)) < 1e-12 or 0 in sch.infeasible
    feas = [k for k in range(1, len(ev)) if k not in sch.infeasible]
    np.testing.assert_allclose(tc[feas], ev[feas] - tau, atol=1e-12)
    assert np.all(tc <= ev) and np.all(np.diff(ev) > 0) and np.all(np.diff(tc) > 0)
    # Each t_{k+1} is the crossing of the set grown from w_L at the send time t_c,k:
    for k in range(len(ev) - 1):
        if k + 1 in sch.infeasible:
            continue
        ball = SpeedBall(leader.position(tc[k]), tc[k], vl, 0.0)
        d = ball.distance(fol.position(ev[k + 1])[None], np.array([ev[k + 1]]))[0]
        assert abs(d - 1.1) < 1e-6
