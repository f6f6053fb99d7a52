"""The per-process caches give what building afresh gives, and rebuild on any other change."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from ebca.model import compiled_crossing as cc
from ebca.model import events as ev
from ebca.model import trajectory as tr
from ebca.model.prediction import AccelBall, SpeedBall
from ebca.model.protocol import build_network
from ebca.model.simulator import network_for
from ebca.model.spec import load_spec
from ebca.proofs.exhaustive import Adversary, spec_with_adversary
from ebca.spec import SCENARIOS
from hypothesis import given, settings
from hypothesis import strategies as st


def _edges(net):
    return [(a.name, e.label, e.source, e.target, str(e.guard), tuple((v, str(x)) for v, x in e.resets),
             tuple(e.actions)) for a in net.automata for e in a.edges]


def test_network_is_shared_across_leader_motions_only():
    spec = load_spec(SCENARIOS / "paper-3.toml")
    net = network_for(spec)
    assert _edges(net) == _edges(build_network(spec)) and net.parameters == build_network(spec).parameters
    assert network_for(spec_with_adversary(spec, Adversary("pursuit", 1.0))) is net
    other = network_for(replace(spec, e_bar_m=spec.e_bar_m / 2))
    assert other is not net and other.parameters["e_bar"] == spec.e_bar_m / 2
    mutated = network_for(spec, {"request_lead_tau": 0.0})
    assert mutated is not net and _edges(mutated) == _edges(build_network(spec, {"request_lead_tau": 0.0}))
    assert network_for(spec.with_method("earlier")).method == "earlier"


# ---------------------------------------------------------------- compiled fast paths (issue 11)

needs_numba = pytest.mark.skipif(not cc.HAVE_NUMBA, reason="numba not installed: the numpy paths run")
_S = st.floats(-0.5, 1.5) | st.sampled_from([0.0, 0.5, 1.0, 1e-300, 1.0 - 1e-16, 0.5 + 1e-16, -1e-300])


@needs_numba
@given(st.lists(_S, min_size=1, max_size=40), st.integers(0, 6))
def test_compiled_smoothstep_equals_numpy_bit_for_bit(xs, order):
    s = np.array(xs)
    assert np.array_equal(tr.smoothstep(s, order), tr._smoothstep_numpy(s, order))
    assert np.array_equal(tr.smoothstep_integral(s), tr._smoothstep_integral_numpy(s))
    m = s.reshape(1, -1)  # 2-D, as the planner calls it
    assert np.array_equal(tr.smoothstep(m, order), tr._smoothstep_numpy(m, order))


@needs_numba
@given(st.lists(st.floats(-2.0, 8.0), min_size=1, max_size=30), st.floats(-1.0, 4.0),
       st.floats(0.05, 2.0), st.floats(0.05, 3.0), st.integers(0, 7))
def test_compiled_smooth_ramp_equals_numpy_bit_for_bit(ts, start, accel, cruise, order):
    t = np.array(ts)[None, :]
    st_, a, c = np.array([[start], [start + 0.5]]), np.array([[accel], [accel * 1.3]]), np.array([[cruise]])
    s1 = (t - st_) / a
    want = tr._smooth_ramp_numpy(s1, s1 - c / a, a / c, a, order)
    assert np.array_equal(tr.smooth_ramp(t, st_, a, c, order), want)


@needs_numba
@given(st.lists(st.floats(-2.0, 8.0) | st.sampled_from([0.0, -0.0, math.inf, -math.inf, math.nan]),
                min_size=1, max_size=30), st.floats(-1.0, 4.0), st.floats(0.05, 2.0),
       st.floats(0.05, 3.0) | st.sampled_from([1e-3, 1e300]), st.integers(0, 7), st.booleans())
def test_smooth_ramp_of_float_parameters_equals_numpy_bit_for_bit(ts, start, accel, cruise, order,
                                                                   np_scalars):
    """A curve's own ramp (float start, accel, cruise; a vector of instants) takes one compiled loop
    (smooth_kernels.ramp_into): the numpy path's numbers, accel**order the same scalar power."""
    t = np.array(ts)
    if np_scalars:
        start, accel, cruise = np.float64(start), np.float64(accel), np.float64(cruise)
    s1 = (t - start) / accel
    with np.errstate(all="ignore"):
        want = tr._smooth_ramp_numpy(s1, s1 - cruise / accel, accel / cruise, accel, order)
        got = tr.smooth_ramp(t, start, accel, cruise, order)
    assert got.shape == want.shape and np.array_equal(got.view(np.int64), want.view(np.int64))


_v = st.floats(-3.0, 3.0)
_vec = st.tuples(_v, _v, _v).map(np.array)


@st.composite
def _plans(draw, depth=0):
    """Follower-like plans: nominal, bumps, blends, ramp blends, flights, warps, rejoins."""
    start = draw(_vec)
    dest = start + np.array([draw(st.floats(8.0, 20.0)), draw(_v), 0.0])
    nominal = tr.StraightWithStop(start, dest, draw(st.floats(0.5, 2.0)), draw(st.floats(2.0, 8.0)),
                                  draw(st.floats(0.0, 1.0)))
    kind = draw(st.sampled_from(["sws", "bump", "blend", "ramp", "flee", "warp", "rejoin", "hold", "poly"]))
    if kind == "sws" or depth > 1:
        return nominal
    t0 = draw(st.floats(0.0, 5.0))
    if kind == "hold":
        return tr.Hold(draw(_vec))
    if kind == "poly":
        pts = np.stack([start, start + draw(_vec), start + draw(_vec)])
        return tr.Polyline(pts, draw(st.floats(0.3, 2.0)), t0)
    if kind == "bump":
        return tr.OffsetBump(nominal, draw(_vec), t0, t0 + draw(st.floats(0.0, 3.0)),
                             draw(st.floats(0.1, 1.0)), draw(st.floats(0.2, 2.0)))
    if kind == "flee":
        return tr.Flee(draw(_vec), draw(_vec), draw(_vec), t0, draw(st.floats(0.01, 2.0)))
    if kind == "warp":
        return tr.TimeWarp(nominal, draw(st.floats(-1.0, 1.0)), draw(st.floats(-0.5, 0.9)), t0,
                           draw(st.floats(0.1, 1.0)), draw(st.floats(1.0, 2.0)))
    old, new = draw(_plans(depth=depth + 1)), draw(_plans(depth=depth + 1))
    if kind == "blend":
        return tr.Blend(old, new, t0, draw(st.floats(0.2, 3.0)))
    if kind == "ramp":
        return tr.RampBlend(old, new, t0, draw(st.floats(0.1, 1.0)), draw(st.floats(0.2, 3.0)))
    state = np.stack([old.derivative(t0, k) for k in range(5)])
    return tr.Rejoin(state, new, t0, draw(st.floats(0.5, 4.0)))


@needs_numba
@settings(max_examples=60)
@given(_plans(), st.lists(st.floats(-1.0, 12.0), min_size=1, max_size=50))
def test_compiled_positions_equal_the_curves(plan, ts):
    prog = cc.program(plan)
    assert prog is not None
    t = np.array(ts)
    want = plan.position(t)
    np.testing.assert_allclose(cc.positions(prog, t), want, rtol=0, atol=1e-12 * (1 + np.abs(want).max()))


@needs_numba
@settings(max_examples=40)
@given(_plans(), _vec, st.floats(0.0, 3.0), st.floats(0.2, 2.0), st.floats(0.3, 3.0), st.booleans(),
       st.floats(-0.5, 0.5))
def test_compiled_event_search_equals_first_crossing(plan, centre, t_from, v_l, threshold, accel, shift):
    """The compiled search finds what first_crossing finds on the numpy event function."""
    pset = (AccelBall(centre, t_from, v_l, centre * 0.3, 2.0) if accel else SpeedBall(centre, t_from, v_l))
    lip = 6.0 + pset.growth_rate_bound(10.0)  # the generated curves stay below 6 m/s
    f = ev.event_function(plan, pset, threshold)
    want = ev.first_crossing(lambda ts: f(ts) - shift, lip, t_from, 10.0)
    got = cc.crossing(cc.program(plan), cc.pset_params(pset), threshold, shift, lip, t_from, 10.0)
    assert (got is None) == (want is None)
    if want is not None:
        assert abs(got - want) <= 1e-9, (got, want)


def test_unknown_curves_take_the_generic_search():
    class Shifted(tr.Hold):  # a subclass may change the formulas: never compiled
        pass

    assert cc.program(Shifted(np.zeros(3))) is None
    assert cc.program(tr.Piecewise(tr.Hold(np.zeros(3)))) is None
    ball = SpeedBall(np.array([5.0, 0, 0]), 0.0, 1.0)
    t = ev.event_crossing(Shifted(np.zeros(3)), ball, 1.0, 0.0, 1.0, 0.0, 10.0)
    assert t is not None and abs(t - 4.0) < 1e-9


@needs_numba
def test_a_curve_formula_changed_without_the_kernel_takes_the_generic_search(monkeypatch):
    """The flattening checks itself against Trajectory.position, so a formula edited in
    model/trajectory.py alone cannot make the compiled search use a stale one."""
    flee = tr.Flee(np.zeros(3), np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]), 0.5, 1.0)
    assert cc.program(flee) is not None
    plain = tr.Flee._derivative
    monkeypatch.setattr(tr.Flee, "_derivative", lambda self, t, order: plain(self, t, order) * 1.001)
    drifted = tr.Flee(np.zeros(3), np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]), 0.5, 1.0)
    assert cc.program(drifted) is None



def test_a_curve_with_renamed_fields_takes_the_generic_search():
    """A field the flattening reads that a class no longer has: not compiled, no crash."""
    sws = tr.StraightWithStop(np.zeros(3), np.array([10.0, 0.0, 0.0]), 1.0, 2.0)
    object.__delattr__(sws, "_dir")  # as if the class had renamed it
    assert cc.program(sws) is None
    ball = SpeedBall(np.array([20.0, 0, 0]), 0.0, 0.0)
    fresh = tr.StraightWithStop(np.zeros(3), np.array([10.0, 0.0, 0.0]), 1.0, 2.0)
    assert cc.program(fresh) is not None
    assert ev.event_crossing(fresh, ball, 9.5, 0.0, 1.0, 0.0, 20.0) is None  # stops 10 m short
    assert abs(ev.event_crossing(fresh, ball, 11.0, 0.0, 1.0, 0.0, 20.0) - 9.0) < 1e-9  # at 1 m/s
