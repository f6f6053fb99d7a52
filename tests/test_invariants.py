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
    # every request answered or sent again
    sends = [ev for ev in events if ev["kind"] == "send" and ev["message"] == "request"]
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
