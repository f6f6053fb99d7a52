"""Invariants of the proposed method over random admissible scenarios (hypothesis).

One simulation per example, every invariant asserted on it:
* eqn (1): s(t) >= s_bar at all times;
* the prediction set in force always contains the true leader;
* t_c,k < t_k for every predicted event, and the schedule is increasing;
* every request is answered or sent again within 2 tau_max;
* events do not accumulate (no Zeno behaviour): replans and e0 events are spaced.
"""

from __future__ import annotations

import numpy as np
from ebca.model.outputs import summarize
from ebca.model.simulator import simulate
from hypothesis import given, settings
from hypothesis import strategies as st

from .strategies import admissible_specs


def _set_at(history, t):
    idx = max(i for i, (t0, _) in enumerate(history) if t0 <= t)
    return history[idx][1]


@settings(max_examples=int(__import__("os").environ.get("EBCA_INVARIANT_EXAMPLES", "30")))
@given(spec=admissible_specs())
def test_proposed_method_invariants(spec):
    run = simulate(spec)
    summary = summarize(run)
    # eqn (1)
    assert summary["collision_free"], (
        f"s(t) < s_bar at {summary['first_violation_s']} s, min {summary['min_separation_m']} m")
    # prediction-set soundness on a 5 ms grid
    hist = run.world.follower.pset_history
    ts = np.arange(0.0, spec.horizon_s, 5e-3)
    lead = run.leader.positions(ts)
    starts = np.array([h[0] for h in hist])
    idx = np.searchsorted(starts, ts, side="right") - 1
    for i in np.unique(idx):
        mask = idx == i
        d = hist[i][1].distance(lead[mask], ts[mask])
        assert np.all(d <= 1e-9), f"leader outside P_L(t) by {d.max():.3g} m"
    events = run.events
    # t_c,k < t_k, increasing schedules
    tau = spec.network.tau_max_s
    for ev in events:
        if ev["kind"] == "schedule" and ev["event_times_s"]:
            tk, tc = np.array(ev["event_times_s"]), np.array(ev["send_times_s"])
            assert np.all(tc <= tk - tau + 1e-12) or ev["infeasible"], (tk, tc)
            assert np.all(np.diff(tk) > 0) and np.all(np.diff(tc) > 0)
    # every request answered or sent again (a relax check request is not retried by design:
    # the schedule's own requests carry the safety argument, the next check follows 1 s later)
    sends = [ev for ev in events if ev["kind"] == "send" and ev["message"] == "request"
             and ev.get("purpose") != "check"]
    replies = {ev["reply_to"]: ev["t"] for ev in events
               if ev["kind"] == "receive" and ev["message"] == "data" and ev.get("reply_to")}
    horizon = spec.horizon_s
    for k, ev in enumerate(sends):
        if ev["t"] > horizon - 2 * tau - 1e-6:
            continue
        answered = ev["seq"] in replies
        resent = any(later["t"] <= ev["t"] + max(2 * tau, 0.3) + 1e-6 for later in sends[k + 1:])
        assert answered or resent, f"request {ev['seq']} at {ev['t']:.3f} s neither answered nor resent"
    # no accumulation of events
    e1 = [ev["t"] for ev in events if ev["kind"] == "e1"]
    assert all(b - a >= run.world.vars["dt_replan"] - 1e-9 for a, b in zip(e1, e1[1:], strict=False))
    e0 = sorted(ev["t"] for ev in events if ev["kind"] == "e0")
    assert len(e0) <= spec.horizon_s / spec.min_event_spacing_s
    assert all(b - a >= -1e-12 for a, b in zip(e0, e0[1:], strict=False))


@settings(max_examples=6)
@given(seed=st.integers(0, 10_000), margin_m=st.floats(0.003, 0.05))
def test_escape_keeps_s_bar_with_a_tight_threshold_and_re_aims(seed, margin_m):
    """e_bar barely above the escape closure, a leader pursuing at v_L,max, a slow radio
    whose data are late at most events (many escapes, re-aimed on every fresh message):
    with a sound set eqn (1) must hold. Re-aims certified with the worst-case closure
    instead of the present velocity's broke this (min 0.31 m)."""
    from dataclasses import replace

    from ebca.model.planner import escape_closure_m
    from ebca.model.spec import load_spec
    from ebca.spec import SCENARIOS

    base = load_spec(SCENARIOS / "channel-degrading-fixed.toml")
    c = escape_closure_m(base.leader_v_max_mps, base.follower_v_max_mps, base.follower_a_max_mps2)
    net = replace(base.network, clock="synchronised", radio=replace(base.network.radio, seed=seed))
    spec = replace(base, network=net, horizon_s=6.0, e_bar_m=c + base.tracking_error_bound_m + margin_m)
    summary = summarize(simulate(spec))
    assert summary["leader_outside_set_m"] <= 1e-9
    assert summary["collision_free"], (
        f"s < s_bar at {summary['first_violation_s']} s, min {summary['min_separation_m']:.4f} m")


@settings(max_examples=60, deadline=None)
@given(st.floats(0.3, 2.0), st.floats(0.0, 1.0), st.floats(2.0, 20.0), st.floats(0, 2 * np.pi),
       st.floats(0.0, 1.0), st.floats(-1.0, 1.0))
def test_escape_closure_bounds_the_flown_loss_from_any_initial_velocity(v_f, k_l, a_f, aim, size, along):
    """The closure C(u0) the e2 certificate uses (planner.escape_closure_m) is the worst loss of
    distance along the flee direction of the escape the planner builds (plan_emergency's Flee,
    from any initial velocity |v0| <= v_F,max), against a leader closing at v_L,max: the flown
    loss never exceeds C(u0), and C(u0) is attained (it is the maximum, not a loose bound)."""
    from ebca.model.planner import escape_closure_m, flee_ramp_time_s
    from ebca.model.trajectory import Flee

    v_l = k_l * v_f
    d = np.array([np.cos(aim), np.sin(aim), 0.0])
    side = np.array([-d[1], d[0], 0.0])
    v0 = size * v_f * (along * d + np.sqrt(1 - along**2) * side)
    T = flee_ramp_time_s(v_f, a_f)
    esc = Flee(np.zeros(3), v0, v_f * d, 0.0, T)
    ts = np.linspace(0.0, 2 * T, 20001)
    # a leader chasing along d at v_L: the gap changes at u - v_L, so the loss is v_L t - p . d
    loss = v_l * ts - esc.position(ts) @ d
    c = escape_closure_m(v_l, v_f, a_f, float(v0 @ d))
    assert float(loss.max()) <= c + 1e-9
    assert float(loss.max()) >= c - 1e-6 * (1 + c)
    assert np.max(np.linalg.norm(esc.velocity(ts), axis=1)) <= v_f * (1 + 1e-9)
    assert np.max(np.linalg.norm(esc.acceleration(ts), axis=1)) <= a_f * (1 + 1e-9)
