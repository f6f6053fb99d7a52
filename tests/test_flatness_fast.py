"""The fast flatness check equals the exact one (issue 9 item 8).

`plan_feasible` evaluates a plan's position..snap in one pass per part of the plan
(model/trajectory_jet.py, compiled leaves); `plan_feasible_reference` evaluates the same
report from `Trajectory.derivative`, one order at a time. On generated plan trees (every
trajectory class the planner composes, blends down to the planner's 1 us hand-over, the
instants where a blend starts or ends) both must agree: the jet bit for bit, the
feasibility report field for field (so the same accept/reject, the same peak rotor speed
and tilt, well inside the required 1e-6).
"""

from __future__ import annotations

import numpy as np
import pytest
from ebca.model import trajectory_jet
from ebca.model.flatness import plan_feasible, plan_feasible_reference
from ebca.model.planner import flee_ramp_time_s
from ebca.model.quadrotor import QuadrotorParams
from ebca.model.trajectory import (
    Blend,
    Flee,
    Hold,
    OffsetBump,
    Piecewise,
    Polyline,
    RampBlend,
    Rejoin,
    StraightWithStop,
    TimeWarp,
)
from ebca.model.trajectory_jet import jet
from hypothesis import given, settings
from hypothesis import strategies as st

PARAMS = QuadrotorParams()
coord = st.floats(-3.0, 3.0)
vec = st.tuples(coord, coord, coord).map(np.array)
small_vec = st.tuples(st.floats(-1.3, 1.3), st.floats(-1.3, 1.3), st.floats(-0.3, 0.3)).map(np.array)
when = st.floats(0.0, 5.0)
span = st.floats(0.05, 3.0)


@st.composite
def leaves(draw):
    kind = draw(st.sampled_from(["flee", "straight", "hold", "polyline"]))
    if kind == "flee":
        flee = Flee(draw(vec), draw(small_vec), draw(small_vec), draw(when), draw(span))
        if draw(st.booleans()):  # with its stop (Flee.braking smooth=True)
            flee = flee.braking(draw(when), draw(st.floats(1.0, 14.0)), smooth=True)
        return flee
    if kind == "straight":
        speed, brake = draw(st.floats(0.2, 1.2)), draw(st.floats(1.0, 12.0))
        ang = draw(st.floats(0.0, 2 * np.pi))
        dist = speed * speed * 2.4609375 / brake / 2.0 + draw(st.floats(0.01, 5.0))
        start = draw(vec)
        dest = start + dist * np.array([np.cos(ang), np.sin(ang), draw(st.floats(-0.2, 0.2))])
        return StraightWithStop(start, dest, speed, brake, draw(st.floats(-1.0, 2.0)))
    if kind == "hold":
        return Hold(draw(vec))
    return Polyline(np.stack([draw(vec), draw(vec), draw(vec)]), draw(st.floats(0.3, 1.2)), draw(when))


def plans(depth: int = 3):
    if depth == 0:
        return leaves()
    return st.one_of(leaves(), _composite(depth))


@st.composite
def _composite(draw, depth: int):
    sub = plans(depth - 1)
    kind = draw(st.sampled_from(["bump", "blend", "rampblend", "warp", "rejoin", "piecewise"]))
    if kind == "bump":
        rise = draw(when)
        return OffsetBump(draw(sub), draw(small_vec), rise, rise + draw(st.floats(0.0, 3.0)),
                          draw(st.floats(0.1, 1.0)), draw(st.floats(0.1, 3.0)))
    if kind == "blend":
        dur = draw(st.one_of(st.just(1e-6), span))
        return Blend(draw(sub), draw(sub), draw(when), dur)
    if kind == "rampblend":
        return RampBlend(draw(sub), draw(sub), draw(when), draw(st.floats(0.1, 1.0)), draw(span))
    if kind == "warp":
        cruise = draw(st.floats(0.2, 2.0))
        return TimeWarp(draw(sub), draw(st.floats(-1.0, 1.0)), draw(st.floats(-0.5, 1.0)) * cruise,
                        draw(when), draw(st.floats(0.1, 1.0)), cruise)
    if kind == "rejoin":
        src, t0 = draw(sub), draw(when)
        start = np.stack([src.derivative(t0, k) for k in range(5)])
        return Rejoin(start, draw(sub), t0, draw(span))
    pw = Piecewise(draw(sub), draw(st.floats(-1.0, 1.0)))
    t = pw.starts[0]
    for _ in range(draw(st.integers(1, 3))):
        t += draw(st.floats(0.0, 2.0))
        pw.append(t, draw(sub))
    return pw


def _edges(traj) -> list[float]:
    """The instants where a part of the plan starts or ends (s = 0 or 1 exactly)."""
    out: list[float] = []
    for name in ("t0_s", "rise_start_s", "fall_start_s", "ramp_start_s"):
        if hasattr(traj, name):
            out.append(float(getattr(traj, name)))
    if hasattr(traj, "duration_s") and hasattr(traj, "t0_s"):
        out.append(float(traj.t0_s + traj.duration_s))
    if isinstance(traj, Flee):
        out.append(float(traj.t0_s + traj.ramp_s))
        if np.isfinite(traj.stop_s):
            out += [float(traj.stop_s), float(traj.stop_s + traj.stop_ramp_s)]
    for child in ("old", "new", "base", "target"):
        if hasattr(traj, child):
            out += _edges(getattr(traj, child))
    if isinstance(traj, Piecewise):
        out += list(traj.starts)
        for p in traj.pieces:
            out += _edges(p)
    return out


@settings(max_examples=150, deadline=None)
@given(plans(), st.lists(st.floats(-1.0, 9.0), min_size=1, max_size=40))
def test_jet_equals_per_order_derivatives_bit_for_bit(traj, times):
    ts = np.array(sorted(times + _edges(traj)))
    got = jet(traj, ts, 4)
    for k in range(5):
        want = traj.derivative(ts, k)
        assert np.array_equal(got[k], want), (k, float(np.max(np.abs(got[k] - want))))


@settings(max_examples=60, deadline=None)
@given(plans(2), when, st.floats(0.05, 3.5))
def test_fast_feasibility_equals_reference(traj, t0, length):
    fast = plan_feasible(traj, t0, t0 + length, PARAMS)
    ref = plan_feasible_reference(traj, t0, t0 + length, PARAMS)
    assert fast.feasible == ref.feasible
    assert abs(fast.n_peak_rps - ref.n_peak_rps) <= 1e-6
    assert abs(fast.n_min_rps - ref.n_min_rps) <= 1e-6
    assert abs(fast.tilt_peak_deg - ref.tilt_peak_deg) <= 1e-6
    assert fast == ref  # in fact identical, field for field


@settings(max_examples=40, deadline=None)
@given(st.floats(0.0, 2 * np.pi), st.floats(9.0, 14.0), st.floats(-1.2, 1.2), st.floats(0.0, 1.0))
def test_fast_feasibility_equals_reference_at_the_limits(ang, a_max, v0_along, blend_s):
    """Escapes around the derived a_max (11.51 m/s^2), handed over from an evasive plan: both
    sides of the rotor limit, where a wrong fast path would flip the decision."""
    d = np.array([np.cos(ang), np.sin(ang), 0.0])
    nom = StraightWithStop(np.zeros(3) + [0, 0, 1.0], d * 6.0 + [0, 0, 1.0], 0.5, 1.0)
    esc = Flee(nom.position(1.0), v0_along * d, -1.2 * d, 1.0, flee_ramp_time_s(1.2, a_max))
    plan = Blend(nom, esc, 1.0, max(blend_s, 1e-6))
    fast = plan_feasible(plan, 1.0, 2.5, PARAMS)
    assert fast == plan_feasible_reference(plan, 1.0, 2.5, PARAMS)


def test_both_decisions_are_exercised():
    """The limit sweep above sees accepted and rejected plans (else it would test one side)."""
    seen = set()
    for a_max in (9.0, 11.0, 12.5, 14.0):
        d = np.array([1.0, 0.0, 0.0])
        esc = Flee(np.array([0.0, 0.0, 1.0]), -1.2 * d, 1.2 * d, 1.0, flee_ramp_time_s(1.2, a_max))
        seen.add(plan_feasible(esc, 1.0, 2.5, PARAMS).feasible)
    assert seen == {True, False}


def test_every_fast_path_is_active():
    """A fast path mirrors its class's evaluation code; if that code changed (trajectory.py
    edited), the fast path is off (the generic per-order evaluation is used, still right) and
    this test says which: re-check model/trajectory_jet.py against the new code, then record
    the new hash in FAST_PATH_SOURCES."""
    stale = {k: v for k, v in trajectory_jet.fast_path_status().items() if v[0] != v[1]}
    assert not stale, f"trajectory code changed under these fast paths (recorded, now): {stale}"


def test_a_changed_class_falls_back(monkeypatch):
    monkeypatch.setitem(trajectory_jet.FAST_PATH_SOURCES, "Flee", "0" * 16)
    active = trajectory_jet._active()
    assert Flee not in active and Blend in active
    monkeypatch.setitem(trajectory_jet.FAST_PATH_SOURCES, "shared", "0" * 16)
    assert trajectory_jet._active() == {}


@pytest.mark.parametrize("kmax", [0, 2, 4])
def test_lower_orders(kmax):
    nom = StraightWithStop(np.array([0.0, 2.2, 1.0]), np.array([2.5, 6.53, 1.0]), 0.5, 1.0)
    tr = Blend(nom, OffsetBump(nom, np.array([-0.8, 0.5, 0.0]), 0.5, 2.0, 0.5, 1.0), 0.3, 1.0)
    ts = np.linspace(0.0, 6.0, 301)
    got = jet(tr, ts, kmax)
    assert len(got) == kmax + 1
    for k in range(kmax + 1):
        assert np.array_equal(got[k], tr.derivative(ts, k))


# --------------------------------------------------------------------------- per-sample extremes

specials = st.sampled_from([0.0, -0.0, np.nan, np.inf, -np.inf, 5e-324, -5e-324, 1.0, -1.0])
sq_value = st.one_of(st.floats(-2.0e4, 2.0e4), specials)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(sq_value, sq_value, sq_value, sq_value), min_size=1, max_size=30))
def test_row_extremes_equal_the_reduced_signed_table(rows):
    """_row_limits takes sign(n^2) sqrt|n^2| of each row's largest and smallest n^2 instead of the
    whole table's signed speeds: the same numbers (monotone, correctly rounded), zeros, NaN and
    infinities included."""
    from ebca.model.flatness import _signed_sqrt

    sq = np.array(rows, dtype=float)
    full = _signed_sqrt(sq)
    assert np.array_equal(_signed_sqrt(sq.max(axis=1)), full.max(axis=1), equal_nan=True)
    assert np.array_equal(_signed_sqrt(sq.min(axis=1)), full.min(axis=1), equal_nan=True)


@settings(max_examples=40, deadline=None)
@given(plans(2), when, st.floats(0.05, 3.5))
def test_fast_feasibility_equals_the_table_reduction(traj, t0, length):
    """plan_feasible (per-sample extremes) against plan_feasible_numpy (the whole signed table
    reduced, the code it replaced): the same report, field for field."""
    from ebca.model.flatness import plan_feasible_numpy

    assert plan_feasible(traj, t0, t0 + length, PARAMS) == plan_feasible_numpy(traj, t0, t0 + length, PARAMS)



@settings(max_examples=25, deadline=None)
@given(st.floats(0.0, 20.0), st.integers(0, 30), st.floats(-3.0, 3.0),
       st.sampled_from([0.0, 1e-293, -1e-200]))
def test_free_fall_or_inverted_thrust_is_refused_not_passed(below_g, k, a_x, a_y_tiny):
    """Where a plan's acceleration is exactly -g (no thrust direction) or straight down below -g
    (the torsion-free attitude is singular), the flatness map has no attitude: its row is NaN
    (compiled and Python alike, never a ZeroDivisionError) and the report refuses the plan with
    that reason. Before, the kernel raised, and a NaN row compared false with every limit, which
    read as 'within limits'."""
    from ebca.model import flatness

    n = 31
    acc, jerk, snap = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
    acc[:, 0] = a_x
    acc[k] = (0.0, a_y_tiny if below_g > 0.0 else 0.0, -9.81 - below_g)  # tiny: 1 + z_z rounds to 0
    tab = flatness.flat_kernel(acc, jerk, snap, *flatness._args(QuadrotorParams()))
    assert np.isnan(tab[k]).all() and np.isfinite(np.delete(tab, k, axis=0)).all()
    ts = np.linspace(0.0, 3.0, n)
    sq = tab[:, 19:23]
    hi, lo = np.sign(sq.max(axis=1)) * np.sqrt(np.abs(sq.max(axis=1))), np.zeros(n) + 50.0
    rep = flatness._report(QuadrotorParams(), ts, hi, lo, np.zeros(n))
    assert not rep.feasible and "no attitude" in rep.reason and rep.t_worst_s == ts[k]
    assert np.isfinite([rep.n_peak_rps, rep.n_min_rps, rep.tilt_peak_deg]).all()
