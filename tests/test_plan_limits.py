"""model/plan_limits.py: the bound of |v| and |a| between samples is sound and not loose.

Generated hand-overs of the kinds the planner builds (Blend and RampBlend from an escape or
a cruise into a bumped or re-timed nominal): the certified bounds are never below the
maximum on a grid 50-500 times finer than the planner's; a plan is certified within limits
set 0.1 % above its dense maximum and refused for limits 0.1 % below it.
"""

from __future__ import annotations

import numpy as np
from ebca.model.plan_limits import breakpoints, peak_bounds, within_limits
from ebca.model.trajectory import (
    SMOOTHSTEP_MAX_D1,
    Blend,
    Flee,
    OffsetBump,
    RampBlend,
    StraightWithStop,
    TimeWarp,
)
from hypothesis import given, settings
from hypothesis import strategies as st

DENSE = 100_001


def _dense_max(traj, t0, t1):
    ts = np.linspace(t0, t1, DENSE)
    return (float(np.linalg.norm(traj.velocity(ts), axis=1).max()),
            float(np.linalg.norm(traj.acceleration(ts), axis=1).max()))


@st.composite
def hand_overs(draw):
    ang = draw(st.floats(0, 2 * np.pi))
    d = np.array([np.cos(ang), np.sin(ang), 0.0])
    cruise = draw(st.floats(0.3, 0.8))
    nominal = StraightWithStop(np.zeros(3), 8.0 * d, cruise, draw(st.floats(0.5, 2.0)))
    target = nominal
    if draw(st.booleans()):
        target = TimeWarp(nominal, 0.0, -draw(st.floats(0.2, 1.5)), draw(st.floats(0.0, 2.0)),
                          draw(st.floats(0.3, 1.0)), 1.5)
    if draw(st.booleans()):
        off = draw(st.floats(0.3, 2.0)) * np.array([-d[1], d[0], 0.0])
        target = OffsetBump(target, off, draw(st.floats(0.0, 2.0)), draw(st.floats(3.0, 5.0)),
                            draw(st.floats(0.2, 1.0)), draw(st.floats(0.3, 2.0)))
    t0 = draw(st.floats(0.0, 1.0))
    if draw(st.booleans()):  # from an escape (possibly mid-ramp)
        v_max, a_max = 1.2, draw(st.floats(6.0, 14.0))
        flee_dir = np.array([np.cos(ang + 2.0), np.sin(ang + 2.0), 0.0])
        start = t0 - draw(st.floats(0.0, 1.0))
        old = Flee(np.zeros(3), cruise * d, v_max * flee_dir, start,
                   2 * v_max * SMOOTHSTEP_MAX_D1 / a_max)
    else:
        old = nominal
    if draw(st.booleans()):
        traj = RampBlend(old, target, t0, draw(st.floats(0.3, 1.5)), draw(st.floats(0.5, 5.0)))
    else:
        traj = Blend(old, target, t0, draw(st.floats(0.3, 7.0)))
    return traj, t0, t0 + 12.0


@settings(max_examples=25, deadline=None)
@given(case=hand_overs())
def test_bounds_are_sound_and_tight_on_generated_hand_overs(case):
    traj, t0, t1 = case
    v, a = _dense_max(traj, t0, t1)
    bv, ba = peak_bounds(traj, t0, t1)  # no limits: the base grid's bounds, never refined
    assert bv >= v * (1 - 1e-9) and ba >= a * (1 - 1e-9), (bv, v, ba, a)
    assert within_limits(traj, t0, t1, v * 1.001, a * 1.001)
    assert not within_limits(traj, t0, t1, v * 0.999, a * 1.001)
    if a > 1e-6:  # (a plan without acceleration cannot be over an acceleration limit)
        assert not within_limits(traj, t0, t1, v * 1.001, a * 0.999)


def test_an_escape_ramp_at_exactly_its_limits_is_certified():
    """plan_emergency's ramp reaches a_F,max exactly (mid-ramp) and starts at |v| = v_F,max:
    the refinement certifies it (it must, or no hand-over from an escape could be flown)."""
    v_max, a_max = 1.0, 8.0
    ramp = 2 * v_max * SMOOTHSTEP_MAX_D1 / a_max
    f = Flee(np.zeros(3), np.array([-v_max, 0.0, 0.0]), np.array([v_max, 0.0, 0.0]), 0.0, ramp)
    assert within_limits(f, 0.0, 3.0, v_max, a_max)
    assert not within_limits(f, 0.0, 3.0, v_max, a_max * (1 - 1e-4))


def test_a_microsecond_hand_over_between_samples_is_seen():
    """Blend(escape, the escape braked from mid-ramp, 1 us) (planner.plan_evasive's point-mass
    braking): inside that microsecond |a| reaches about 1.96 times the escape's; the blend's
    ends are breakpoints, so the check samples inside it."""
    ramp = 2 * 1.0 * SMOOTHSTEP_MAX_D1 / 8.0
    f = Flee(np.zeros(3), np.array([-1.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]), 0.0, ramp)
    t = 0.4 * ramp
    b = Blend(f, f.braking(t, 4.0), t, 1e-6)
    assert t in breakpoints(b) and t + 1e-6 in breakpoints(b)
    a_old = float(np.linalg.norm(f.acceleration(t)))
    _, ba = peak_bounds(b, t, t + 2.0)
    assert ba > 1.5 * a_old
    assert not within_limits(b, t, t + 2.0, 1.0, 8.0)
