"""The e2 escape certificate on an AccelBall (issue 14, red team of commit 114c9c4).

114c9c4 made plan_emergency certify against the speed ball's radius for an AccelBall: sound (the
set lies in the speed ball, which grows at v_L,max about its centre), but the e2 threshold (eqn
3 / 7) reads the distance to the intersection, larger where the acceleration ball binds: at a
first e2 the follower could be s_bar + e_bar from the set yet nearer the speed ball than
s_bar + C, and no direction certified (the red team met it: r5-accel-ball-cross-60, smooth attack
seed 1000000505, an e2 at t = 3.6357 s with dist(set) = 0.9938 m, dist(speed ball) = 0.6776 m,
flown uncertified). Now the certificate reads the intersection's support along each direction,
min(speed radius, tau v_s . d + acc radius), and aims the cone along the binding ball's radial,
so the escape lemma's premise at a first e2 holds for an AccelBall as for a ball.
"""

from __future__ import annotations

import numpy as np
import pytest
from ebca.model.planner import PlannerLimits, escape_closure_m, plan_emergency
from ebca.model.prediction import AccelBall, SpeedBall
from ebca.model.trajectory import Hold
from hypothesis import given, settings
from hypothesis import strategies as st

V_L, V_F, A_F, S_BAR = 0.8, 1.2, 14.0, 0.6


def _limits() -> PlannerLimits:
    return PlannerLimits(v_max_mps=V_F, a_max_mps2=A_F, a_evasive_mps2=0.5 * A_F,
                         clearance_required_m=2.0, margin_m=0.1, grid_dt_s=0.05, max_offset_m=3.0)


def _at_set_distance(pset, bearing: np.ndarray, t_s: float, dist_m: float) -> np.ndarray:
    """The point along bearing (from the set's centre) at distance dist_m from the set at t_s
    (bisection: the distance grows monotonically along a ray from the centre)."""
    lo, hi = 0.0, 50.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if pset.distance((pset.centre_m + mid * bearing)[None], np.array([t_s]))[0] < dist_m:
            lo = mid
        else:
            hi = mid
    return pset.centre_m + hi * bearing


@settings(max_examples=60, deadline=None)
@given(vl=st.floats(0.2, 2.0), a=st.floats(0.05, 3.0), v_frac=st.floats(0.0, 1.0),
       h0=st.floats(0, 2 * np.pi), hp=st.floats(0, 2 * np.pi), dist=st.floats(0.0, 8.0),
       r0=st.floats(0.0, 0.5), age=st.floats(0.0, 4.0))
def test_the_accel_ball_certificate_is_the_speed_balls(vl, a, v_frac, h0, hp, dist, r0, age):
    """Outside the speed ball, AccelBall.certificate_radius_m equals the SpeedBall's of the same
    sample (centre, time, v_L, r_0): the acceleration ball never eases an e2 certificate, while
    its distance (what the e2 threshold reads) is never smaller than the speed ball's."""
    vel = v_frac * vl * np.array([np.cos(h0), np.sin(h0), 0.0])
    acc = AccelBall(np.zeros(3), 0.0, vl, vel, a, radius0_m=r0)
    spd = SpeedBall(np.zeros(3), 0.0, vl, radius0_m=r0)
    p = dist * np.array([np.cos(hp), np.sin(hp), 0.0])
    t = np.array([age])
    assert acc.distance(p[None], t)[0] >= spd.distance(p[None], t)[0] - 1e-12
    if spd.distance(p[None], t)[0] > 0.0:
        assert acc.certificate_radius_m(p, age) == pytest.approx(spd.certificate_radius_m(p, age), abs=1e-12)


def _first_e2_certified(pset, bearing: np.ndarray, age_s: float) -> tuple[bool, float, float]:
    """plan_emergency from rest at a first e2 (dist(p0, set) = s_bar + e_bar, e_bar = C + 0.01 m,
    no tracking error): certified?, and the distances to the set and to the speed ball."""
    e_bar = escape_closure_m(V_L, V_F, A_F) + 0.01
    p0 = _at_set_distance(pset, bearing, age_s, S_BAR + e_bar)
    plan = plan_emergency(age_s, Hold(p0), pset, _limits(), s_bar_m=S_BAR, v_leader_max_mps=V_L,
                          start_state=(p0, np.zeros(3)))
    d_set = float(pset.distance(p0[None], np.array([age_s]))[0])
    d_speed = float(np.linalg.norm(p0 - pset.centre_m)) - pset.certificate_radius_m(p0, age_s)  # any d
    return bool(plan.feasible), d_set, d_speed


@settings(max_examples=25, deadline=None)
@given(hp=st.floats(0, 2 * np.pi), age=st.floats(0.0, 3.0))
def test_a_first_e2_on_a_speed_ball_is_certified(hp, age):
    """The escape lemma's premise for a SpeedBall: at the e2 threshold the radial certifies."""
    bearing = np.array([np.cos(hp), np.sin(hp), 0.0])
    ok, d_set, d_speed = _first_e2_certified(SpeedBall(np.zeros(3), 0.0, V_L), bearing, age)
    assert ok, (d_set, d_speed)


@pytest.mark.parametrize("age_s", [0.5, 1.23])
def test_a_first_e2_on_an_accel_ball_is_certified(age_s):
    """The same premise for an AccelBall (v_L = 0.8 m/s, a_L = 1 m/s^2, the leader sampled at
    v_L heading +x), the follower at rest abeam of the sample: the acceleration ball binds
    there, the speed ball is dist(set) - dist(speed ball) = 0.35 m (age 0.5 s) / 0.53 m
    (age 1.23 s) nearer than the threshold assumes, more than the 0.25 m the threshold leaves
    from rest (e_bar - C(0) = 0.394 - 0.140 m), so no direction certifies."""
    ball = AccelBall(np.zeros(3), 0.0, V_L, np.array([V_L, 0.0, 0.0]), 1.0)
    ok, d_set, d_speed = _first_e2_certified(ball, np.array([0.0, 1.0, 0.0]), age_s)
    assert d_set - d_speed > 0.3  # (the acceleration ball binds: the case is the one meant)
    assert ok, f"uncertified first e2: dist(set) = {d_set:.4f} m, dist(speed ball) = {d_speed:.4f} m"


@settings(max_examples=40, deadline=None)
@given(hp=st.floats(0, 2 * np.pi), age=st.floats(0.05, 3.0), v_frac=st.floats(0.0, 1.0),
       h0=st.floats(0, 2 * np.pi), a=st.floats(0.2, 3.0))
def test_a_first_e2_on_any_accel_ball_is_certified(hp, age, v_frac, h0, a):
    """The escape lemma's premise for an AccelBall, on generated samples and bearings: at the e2
    threshold (s_bar + e_bar from the intersection) some direction certifies, whichever ball
    binds: the certificate reads the intersection's support along each direction."""
    vel = v_frac * V_L * np.array([np.cos(h0), np.sin(h0), 0.0])
    ball = AccelBall(np.zeros(3), 0.0, V_L, vel, a)
    ok, d_set, d_speed = _first_e2_certified(ball, np.array([np.cos(hp), np.sin(hp), 0.0]), age)
    assert ok, (d_set, d_speed)


@settings(max_examples=60, deadline=None)
@given(vl=st.floats(0.2, 2.0), a=st.floats(0.05, 3.0), v_frac=st.floats(0.0, 1.0),
       h0=st.floats(0, 2 * np.pi), hd=st.floats(0, 2 * np.pi), age=st.floats(0.0, 4.0),
       r0=st.floats(0.0, 0.5), u=st.tuples(st.floats(-1, 1), st.floats(-1, 1)))
def test_the_support_along_a_direction_bounds_every_point_of_the_set(vl, a, v_frac, h0, hd, age, r0, u):
    """certificate_radius_m(p, t, d) >= (q - c) . d for q in the intersection (here: a point of
    the acceleration ball pulled into the speed ball), and <= the direction-free value."""
    vel = v_frac * vl * np.array([np.cos(h0), np.sin(h0), 0.0])
    ball = AccelBall(np.zeros(3), 0.0, vl, vel, a, radius0_m=r0)
    d = np.array([np.cos(hd), np.sin(hd), 0.0])
    q = ball.acc_centre_offset(np.array([age]))[0] + ball.acc_radius(age) * np.array([*u, 0.0]) / max(
        1.0, float(np.hypot(*u)))
    if np.linalg.norm(q) > ball.speed_radius(age):
        return  # outside the speed ball: not a point of the set
    r_d = ball.certificate_radius_m(np.zeros(3), age, d)
    assert float(q @ d) <= r_d + 1e-9
    assert r_d <= ball.certificate_radius_m(np.zeros(3), age) + 1e-12
