"""Properties that kill two safety mutants no other test noticed (proofs/mutation.py).

event_threshold: the simulator's event threshold is eqn (3)'s s_bar + e_bar, read at every
schedule the follower computes: dist(w_F(t), P_L(t)) stays above s_bar + e_bar before the
first predicted event t_1 and equals it at t_1 (or t_1 is the schedule's own time when the
plan is already inside). A threshold of s_bar + e_bar / 2 puts t_1 e_bar / 2 deeper.

velocity (restored): every flown piece of generated runs keeps |v| <= v_F,max and |a| <=
a_F,max, sampled finely (a speed peak between the planner's grid samples once broke it).

escape_ramp_time: every escape plan_emergency builds, from any |v0| <= v_F,max, stays within
a_F,max and v_F,max (derivatives from the sampled positions, not only the analytic ones).
"""

from __future__ import annotations

from dataclasses import replace
from unittest import mock

import numpy as np
from ebca.model import rules
from ebca.model.planner import PlannerLimits, plan_emergency, plan_evasive
from ebca.model.prediction import SpeedBall
from ebca.model.simulator import simulate
from ebca.model.spec import parse_spec
from ebca.model.trajectory import Hold
from hypothesis import example, given, settings
from hypothesis import strategies as st

from .strategies import admissible_specs

THRESHOLD_TOL_M = 1e-6  # the crossing search refines its root to 1e-12 s
LIMIT_REL_TOL = 1e-9


def _scheduled_runs(spec):
    """Simulate, recording every call of the event prediction: (plan, first set, t_now, t_until,
    the Schedule returned)."""
    calls = []
    real = rules.predict_schedule

    def recording(plan, leader_plan, first_set, **kw):
        sched = real(plan, leader_plan, first_set, **kw)
        calls.append((plan, first_set, kw["t_now_s"], kw["t_until_s"], sched))
        return sched

    with mock.patch.object(rules, "predict_schedule", recording):
        run = simulate(spec)
    return run, calls


@settings(max_examples=4, deadline=None)
@given(spec=admissible_specs())
def test_first_event_is_where_the_plan_reaches_s_bar_plus_e_bar(spec):
    _, calls = _scheduled_runs(spec)
    assert calls, "no schedule computed"
    threshold = spec.s_bar_m + spec.e_bar_m  # eqn (3), from the spec, not from the simulator
    for plan, pset, t_now, t_until, sched in calls:
        def dist(ts, plan=plan, pset=pset):
            ts = np.asarray(ts, dtype=float)
            return pset.distance(plan.position(ts), ts)

        d_now = float(dist([t_now])[0])
        t_end = sched.event_times_s[0] if len(sched) else t_until
        if len(sched) and d_now <= threshold:
            assert sched.event_times_s[0] == t_now, (t_now, d_now, threshold, sched.event_times_s[0])
            continue
        ts = np.linspace(t_now, t_end, 4001)[:-1] if t_end > t_now else np.array([t_now])
        before = dist(ts)
        assert before.min() >= threshold - THRESHOLD_TOL_M, (
            f"schedule at {t_now:.4f} s: plan within {before.min():.4f} m < s_bar + e_bar = "
            f"{threshold:.4f} m at {ts[before.argmin()]:.4f} s, before t_1 = {t_end:.4f} s")
        if len(sched):
            d_k = float(dist([t_end])[0])
            assert abs(d_k - threshold) <= THRESHOLD_TOL_M, (
                f"schedule at {t_now:.4f} s: dist at t_1 = {t_end:.4f} s is {d_k:.6f} m, "
                f"not s_bar + e_bar = {threshold:.6f} m")


def _limits(v_max, a_max):
    return PlannerLimits(v_max_mps=v_max, a_max_mps2=a_max, a_evasive_mps2=0.5 * a_max,
                         clearance_required_m=2.0, margin_m=0.1, grid_dt_s=0.05, max_offset_m=3.0)


def _assert_within(traj, t0, t1, v_max, a_max, what):
    ts = np.linspace(t0, t1, 20001)
    dt = ts[1] - ts[0]
    pos = traj.position(ts)
    vel_fd = np.gradient(pos, dt, axis=0, edge_order=2)
    acc_fd = np.gradient(vel_fd, dt, axis=0, edge_order=2)
    speed = max(np.linalg.norm(traj.velocity(ts), axis=1).max(), np.linalg.norm(vel_fd, axis=1).max())
    acc_an = np.linalg.norm(traj.acceleration(ts), axis=1).max()
    acc_num = np.linalg.norm(acc_fd[2:-2], axis=1).max()
    assert speed <= v_max * (1 + 1e-6), f"{what}: speed {speed:.6f} > v_F,max {v_max}"
    assert acc_an <= a_max * (1 + LIMIT_REL_TOL), f"{what}: |a| {acc_an:.6f} > a_F,max {a_max}"
    # the finite-difference acceleration agrees with the analytic one (not a trusted derivative)
    assert acc_num <= a_max * (1 + 1e-3), f"{what}: sampled |a| {acc_num:.6f} > a_F,max {a_max}"


@settings(max_examples=60, deadline=None)
@given(v_max=st.floats(0.3, 2.0), a_max=st.floats(2.0, 20.0), size=st.floats(0.0, 1.0),
       v_az=st.floats(0, 2 * np.pi), v_el=st.floats(-1.0, 1.0), away=st.floats(0, 2 * np.pi),
       gap=st.floats(0.5, 3.0))
def test_every_escape_plan_stays_within_the_follower_limits(v_max, a_max, size, v_az, v_el, away, gap):
    """From any initial velocity |v0| <= v_F,max and any side of the set, plan_emergency's
    escape (ramp and cruise) keeps |v| <= v_F,max and |a| <= a_F,max."""
    horiz = np.sqrt(1 - v_el**2)
    v0 = size * v_max * np.array([horiz * np.cos(v_az), horiz * np.sin(v_az), v_el])
    p0 = np.array([0.0, 0.0, 5.0])
    centre = p0 - gap * np.array([np.cos(away), np.sin(away), 0.0])
    pset = SpeedBall(centre, 0.0, 0.5 * v_max, radius0_m=0.1)
    plan = plan_emergency(0.0, Hold(p0), pset, _limits(v_max, a_max), s_bar_m=0.2,
                          v_leader_max_mps=0.5 * v_max, start_state=(p0, v0))
    assert plan.kind == "emergency"
    ramp = plan.trajectory.ramp_s
    _assert_within(plan.trajectory, 0.0, 2.0 * ramp, v_max, a_max, f"escape from v0 = {v0}")


def _assert_flown_within(run, spec, need_emergency=False):
    """Peak |v| and |a| of every piece of the executed reference over the time it was flown,
    sampled every 0.5 ms (10-100 times finer than the planner's grid, on which a speed peak
    between samples once flew 1.000187 v_F,max: the @example below)."""
    ex = run.world.follower.executed
    starts = list(ex.starts) + [spec.horizon_s]
    for i, piece in enumerate(ex.pieces):
        t0, t1 = starts[i], max(starts[i + 1], starts[i])
        if t1 > t0:
            ts = np.linspace(t0, t1, max(int((t1 - t0) / 5e-4), 4000) + 1)
            v = float(np.linalg.norm(piece.velocity(ts), axis=1).max())
            a = float(np.linalg.norm(piece.acceleration(ts), axis=1).max())
            assert v <= spec.follower_v_max_mps * (1 + LIMIT_REL_TOL), (
                f"flown piece {i} ({type(piece).__name__}) from {t0:.3f} s: |v| {v:.7f} > "
                f"v_F,max {spec.follower_v_max_mps}")
            assert a <= spec.follower_a_max_mps2 * (1 + LIMIT_REL_TOL), (
                f"flown piece {i} ({type(piece).__name__}) from {t0:.3f} s: |a| {a:.4f} > "
                f"a_F,max {spec.follower_a_max_mps2}")
    if need_emergency:
        flown = [ev for ev in run.events if ev["kind"] == "plan" and ev.get("plan") == "emergency"]
        assert flown, "no escape flown: the check would be vacuous"


def _overspeed_case():
    """A generated case (hypothesis seed 2 of a dense probe) whose RampBlend hand-over from an
    escape at 7.138 s peaked at 0.9080242 m/s > v_F,max = 0.9078541 m/s between two samples of
    the planner's 0.05 s grid (sampled peak 0.9077738): caught now by model/plan_limits.py."""
    return parse_spec({
        "scenario": {"name": "generated", "method": "proposed", "horizon_s": 12.647649340797376},
        "safety": {"s_bar_m": 0.7263166600912141, "e_bar_m": 0.7537736027587434},
        "follower": {"start_m": [0.0, 0.0, 1.0],
                     "destination_m": [2.0116509499270756, -3.1329607287258012, 1.0],
                     "cruise_speed_mps": 0.3859173426700308, "v_max_mps": 0.9078541458211491,
                     "a_max_mps2": 8.735408179632577},
        "leader": {"start_m": [-2.653624355352851, -3.270487801364788, 1.0],
                   "v_max_mps": 0.7672079109644117,
                   "plan": {"heading_deg": 30.33998674990137, "speed_mps": 0.6362831192013543}},
        "network": {"tau_c_s": 0.007968952101742388, "rate_bps": 33821.29860416654,
                    "tau_max_s": 0.13033812061820474, "jitter_s": 0.019447648428930077,
                    "delta_max": 1, "loss_probability": 0.2537291927743306, "seed": 5324},
    }, "generated")


@settings(max_examples=3, deadline=None)
@given(spec=admissible_specs())
@example(spec=_overspeed_case())
def test_every_flown_plan_of_generated_runs_stays_within_the_follower_limits(spec):
    _assert_flown_within(simulate(spec), spec)


@settings(max_examples=1, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_every_flown_escape_stays_within_the_follower_limits(seed):
    """A tight threshold and a slow radio (test_invariants' escape case): many escapes flown."""
    from ebca.model.planner import escape_closure_m
    from ebca.model.spec import load_spec
    from ebca.spec import SCENARIOS

    base = load_spec(SCENARIOS / "channel-degrading-fixed.toml")
    c = escape_closure_m(base.leader_v_max_mps, base.follower_v_max_mps, base.follower_a_max_mps2)
    net = replace(base.network, clock="synchronised", radio=replace(base.network.radio, seed=seed))
    spec = replace(base, network=net, horizon_s=6.0, e_bar_m=c + base.tracking_error_bound_m + 0.01)
    _assert_flown_within(simulate(spec), spec, need_emergency=True)


# ---------------------------------------------------------------- the accel_ball set (proofs/accel_ball.py)
def _accel_spec(clock: str, a_l: float, v_l: float, jitter: float = 0.0, allow: bool = True):
    from ebca.model.spec import parse_spec

    return parse_spec({
        "scenario": {"name": "accel", "method": "proposed", "horizon_s": 8.0, "prediction_set": "accel_ball",
                     "allow_assumption_violations": allow},
        "safety": {"s_bar_m": 0.6, "e_bar_m": 0.75},
        "follower": {"start_m": [0.0, 0.0, 1.0], "destination_m": [5.0, 0.0, 1.0], "cruise_speed_mps": 0.5,
                     "v_max_mps": 1.2, "a_max_mps2": 14.0},
        "leader": {"start_m": [2.5, 4.0, 1.0], "v_max_mps": v_l, "a_max_mps2": a_l,
                   "plan": {"heading_deg": -90.0, "speed_mps": 0.5 * v_l}},
        "network": {"tau_c_s": 0.05, "rate_bps": 40000.0, "tau_max_s": 0.11 + jitter, "jitter_s": jitter,
                    "delta_max": 1, "clock": clock}}, "accel")


@settings(max_examples=6, deadline=None)
@given(a_l=st.floats(0.1, 5.0), v_l=st.floats(0.3, 1.1), jitter=st.floats(0.0, 0.1),
       clock=st.sampled_from(["synchronised", "unsynchronised"]))
def test_the_accel_ball_is_proved_exactly_when_its_samples_are_dated_exactly(a_l, v_l, jitter, clock):
    """The acceleration ball's centre is extrapolated along the sample's velocity, so a stamp
    earlier than the send time (unsynchronised clocks: a reply dated by its request) is not
    conservative: refuted there with a counterexample, proved with synchronised clocks."""
    from ebca.model.protocol import build_network
    from ebca.proofs.accel_ball import accel_ball_sound

    spec = _accel_spec(clock, a_l, v_l, jitter)
    cert = accel_ball_sound(spec, build_network(spec))
    if clock == "synchronised":
        assert cert.verdict == "proved", cert.details
    else:
        assert cert.verdict == "refuted" and cert.counterexample, cert.details
        e = cert.counterexample.get("e", 0.0)
        assert e < 0  # the stamp is earlier than the true send time


def test_the_accel_ball_certificate_reads_the_balls_radius_and_growth():
    """Planted in AccelBall's own formulas, each mutant refutes the certificate on a synchronised
    spec that is proved unmutated: a radius of a_L tau^2 / 4 (too small) and a growth bound that
    leaves out a_L tau (the event search could skip a crossing)."""
    from ebca.model import prediction
    from ebca.model.protocol import build_network
    from ebca.proofs.accel_ball import accel_ball_sound
    from ebca.proofs.obligations import discharge_all

    spec = _accel_spec("synchronised", 1.0, 0.8, allow=False)
    net = build_network(spec)
    certs = {c.obligation: c for c in discharge_all(spec, net)}
    assert certs["accel_ball"].verdict == "proved" and certs["separation"].holds
    def small(self, tau):
        return 0.25 * self.a_max_mps2 * tau**2

    def slow(self, t_end_s):
        return prediction._max(self.v_max_mps, prediction._norm(self.velocity_mps))

    with mock.patch.object(prediction.AccelBall, "acc_radius", small):
        assert accel_ball_sound(spec, net).verdict == "refuted"
    with mock.patch.object(prediction.AccelBall, "growth_rate_bound", slow):
        assert accel_ball_sound(spec, net).verdict == "refuted"


def test_the_loader_refuses_accel_ball_with_unsynchronised_clocks():
    import pytest
    from ebca.model.spec import SpecError

    with pytest.raises(SpecError, match="network.clock"):
        _accel_spec("unsynchronised", 1.0, 0.8, allow=False)


# ---------------------------------------------------------------- callers of what the prover reads
@settings(max_examples=2, deadline=None)
@given(spec=admissible_specs())
def test_the_simulator_calls_what_the_prover_read_with_the_arguments_it_assumed(spec):
    """Every call of the model functions the obligations evaluate on symbols (event_lipschitz_mps,
    schedule_set, on_track, data_time_s, escape_closure_m, plan_emergency, event_crossing with the
    compiled kernel) passes the spec's numbers the prover assumed (proofs/call_contracts.py)."""
    from ebca.proofs.call_contracts import watched_run

    w = watched_run(spec)
    assert w.calls["event_crossing"] > 0 and w.calls["event_lipschitz_mps"] > 0, dict(w.calls)
    assert w.mismatches == []


def test_a_caller_passing_other_arguments_is_caught():
    """Callers planted with other arguments than the prover assumed, one at a time: the
    schedule's tolerance 0, an event threshold of s_bar alone, an escape certified with half
    v_L,max (seen in the closure plan_emergency computes). Each is named by the watch, in a run
    of paper-3."""
    from ebca.model import planner
    from ebca.model.spec import load_spec
    from ebca.proofs.call_contracts import watched_run
    from ebca.spec import SCENARIOS

    spec = load_spec(SCENARIOS / "paper-3.toml")
    real_schedule, real_emergency = rules.predict_schedule, planner.plan_emergency

    def no_tolerance(*a, **k):
        return real_schedule(*a, **{**k, "deviation_tolerance_m": 0.0})

    def half_vl(*a, **k):
        return real_emergency(*a, **{**k, "v_leader_max_mps": 0.5 * k["v_leader_max_mps"]})

    cases = [(mock.patch.object(rules, "predict_schedule", no_tolerance), "schedule_set"),
             (mock.patch.object(rules.World, "threshold_m", lambda w: w.spec.s_bar_m), "event_crossing"),
             (mock.patch.object(rules, "plan_emergency", half_vl), "plan_emergency")]
    for patch, name in cases:
        with patch:
            w = watched_run(spec)
        assert any(name in m for m in w.mismatches), (name, w.mismatches[:3])


def test_plan_installed_reads_every_action_that_installs_a_plan_and_the_relax_certificate(monkeypatch):
    """The relax_clear_floor mutant (proofs/mutation.py: the relax edge without e1's certificate
    d_best > s_bar + e_bar) survived every obligation: plan_installed listed plan_evasive and
    plan_return as the actions that install a plan, not session 7's plan_relax. Every action named
    plan_* on a follower edge except the escape's is now read, and the mutant refutes it."""
    import sympy as sp
    from ebca.model import protocol as P
    from ebca.model.spec import load_spec
    from ebca.proofs.induction import _PLAN_ACTIONS, plan_installed
    from ebca.spec import SCENARIOS

    spec = load_spec(SCENARIOS / "paper-3.toml")
    for method in ("proposed", "earlier"):
        net = P.build_network(spec.with_method(method))
        acts = {a for e in net.automaton(P.FOLLOWER).edges for a in e.actions if a.startswith("plan_")}
        assert "plan_relax" in acts and acts - {"plan_emergency"} <= set(_PLAN_ACTIONS), acts
    assert plan_installed(spec, P.build_network(spec)).verdict == "proved"
    monkeypatch.setattr(P, "_relax_clear", lambda: sp.And(sp.true, sp.Or(
        P.d_best > P.s_bar + 2 * P.e_bar, P.d_best + P.RELAX_CLEARANCE_TOL_M >= P.d_plan)))
    assert plan_installed(spec, P.build_network(spec)).verdict == "refuted"


@settings(max_examples=30, deadline=None)
@given(p=st.floats(0.3, 0.95), delta=st.integers(1, 4), seed=st.integers(0, 2**31),
       dirs=st.lists(st.sampled_from(["FL", "LF"]), min_size=200, max_size=200))
def test_the_spec_channel_never_loses_more_than_delta_max_in_a_row(p, delta, seed, dirs):
    """Assumption 3 in the spec's random channel (model/channel.SpecChannel): random draws lose at
    most delta_max consecutive messages per direction, and do lose some (the cap is reached). The
    delta_max_channel mutant (a cap of delta_max + 1) survived the obligations, the sweep (its own
    channel) and test_invariants."""
    from ebca.model.channel import Message, SpecChannel
    from ebca.model.spec import NetworkSpec

    net = replace(NetworkSpec(), delta_max=delta, loss_probability=p, seed=seed)
    ch = SpecChannel(net)
    run, worst = {"FL": 0, "LF": 0}, 0
    for i, d in enumerate(dirs):
        f = ch.fate(Message("data" if d == "LF" else "request", d, 0.01 * i, i, False))
        run[d] = 0 if f.delivered else run[d] + 1
        worst = max(worst, run[d])
    assert worst <= delta
    if p >= 0.8:
        assert worst == delta  # (200 draws at p >= 0.8: the cap is met, so the test can fail)


@settings(max_examples=8, deadline=None)
@given(t_esc=st.floats(1.0, 3.5), angle=st.floats(0.0, 2 * np.pi), lx=st.floats(2.0, 6.0),
       ly=st.floats(1.5, 4.0), dur=st.floats(0.0, 0.3), lspeed=st.floats(0.1, 0.6))
def test_a_return_onto_the_interrupted_plan_reports_the_clearance_it_keeps(t_esc, angle, lx, ly, dur,
                                                                             lspeed):
    """Every hand-over back onto the interrupted plan (planner_moves.resume_from_escape) reports as
    its min_clearance_m the least distance it keeps from the leader plan over the planner's
    look-ahead (to the grid's resolution): the return guard's d_best > s_bar + e_bar reads that
    number, so one reported too high installs a return without e1's certificate. The
    resume_claims_clearance mutant (unbounded clearance reported) survived the obligations (they
    read the automaton, not the planner's moves)."""
    from ebca.model.planner import Plan, lookahead_end_s
    from ebca.model.planner_moves import resume_from_escape
    from ebca.model.trajectory import SMOOTHSTEP_MAX_D1, Flee, Polyline, StraightWithStop

    nominal = StraightWithStop(np.array([0.0, 0.0, 1.0]), np.array([6.0, 0.0, 1.0]), 0.5, 2.0)
    lim = PlannerLimits(v_max_mps=1.2, a_max_mps2=12.0, a_evasive_mps2=12.0, clearance_required_m=1.0,
                        margin_m=0.05, grid_dt_s=0.05, max_offset_m=4.0)
    before = Plan(nominal, "nominal", 0.0, np.nan, (0.0, 0.0, 0.0), 0.0, True)
    p0, v0 = nominal.position(t_esc), nominal.velocity(t_esc)
    d = np.array([np.sin(angle), np.cos(angle), 0.0])
    ramp = float(np.linalg.norm(lim.v_max_mps * d - v0)) * SMOOTHSTEP_MAX_D1 / lim.a_max_mps2
    flee = Flee(p0, v0, lim.v_max_mps * d, t_esc, ramp)
    t_now = t_esc + ramp + dur
    leader = Polyline(np.array([[lx, ly, 1.0], [lx, -ly, 1.0]]), lspeed)
    plans = resume_from_escape(t_now, flee, before, nominal, leader, lim)
    assert plans  # a short escape: hand-overs onto the interrupted plan are offered
    t_end = max(lookahead_end_s(t_now, nominal, lim), t_now + 1.0)
    ts = np.linspace(t_now, t_end, 4001)
    slack = (lim.v_max_mps + lspeed) * lim.grid_dt_s  # a grid minimum vs the continuous one
    for p in plans:
        dist = np.linalg.norm(p.trajectory.position(ts) - leader.position(ts), axis=1)
        assert p.min_clearance_m <= dist.min() + slack, (p.min_clearance_m, dist.min())


@settings(max_examples=10, deadline=None)
@given(t_esc=st.floats(1.0, 4.0), angle=st.floats(0.0, 2 * np.pi), frac=st.floats(0.0, 1.2))
@example(t_esc=2.53546487410077, angle=5.971939531762716, frac=0.17299153526356048)  # mutant: 12.54 m/s^2
@example(t_esc=1.8412262739581198, angle=3.048544801724996, frac=1.1768846397614863)  # mutant: 12.14
def test_the_plan_chosen_from_an_escape_with_an_interrupted_plan_keeps_the_limits(t_esc, angle, frac):
    """From an escape (at any point of its ramp or after it) with the plan the e2 interrupted at
    hand, the plan plan_evasive chooses, when feasible, keeps v_F,max and a_F,max on a fine grid:
    many hand-overs back onto the interrupted plan exceed a_F,max between the planner's samples
    and only _flyable marks them. The resume_not_flyable mutant (no _flyable while an interrupted
    plan is at hand) survived the obligations, paper-3's quick sweep and the return test (which
    calls _flyable itself)."""
    from ebca.model.planner import Plan
    from ebca.model.trajectory import SMOOTHSTEP_MAX_D1, Flee, Polyline, StraightWithStop

    nominal = StraightWithStop(np.array([0.0, 0.0, 1.0]), np.array([6.0, 0.0, 1.0]), 0.5, 2.0)
    lim = PlannerLimits(v_max_mps=1.2, a_max_mps2=12.0, a_evasive_mps2=6.0, clearance_required_m=1.0,
                        margin_m=0.05, grid_dt_s=0.05, max_offset_m=4.0)
    before = Plan(nominal, "nominal", 0.0, np.nan, (0.0, 0.0, 0.0), 0.0, True)
    far = Polyline(np.array([[30.0, 30.0, 1.0], [31.0, 30.0, 1.0]]), 0.1)
    p0, v0 = nominal.position(t_esc), nominal.velocity(t_esc)
    d = np.array([np.sin(angle), np.cos(angle), 0.0])
    ramp = float(np.linalg.norm(lim.v_max_mps * d - v0)) * SMOOTHSTEP_MAX_D1 / lim.a_max_mps2
    t_now = t_esc + frac * ramp
    chosen = plan_evasive(t_now, Flee(p0, v0, lim.v_max_mps * d, t_esc, ramp), nominal, far, lim,
                          interrupted=before)
    if not chosen.feasible:  # (the escape goes on; nothing is installed from it)
        return
    ts = np.linspace(t_now, t_now + 20.0, 8001)
    tr = chosen.trajectory
    assert np.max(np.linalg.norm(tr.velocity(ts), axis=1)) <= lim.v_max_mps * (1 + 1e-6)
    assert np.max(np.linalg.norm(tr.acceleration(ts), axis=1)) <= lim.a_max_mps2 * (1 + 1e-6)


@settings(max_examples=20, deadline=None)
@given(kinds=st.lists(st.sampled_from(["emergency", "evasive", "nominal"]), min_size=1, max_size=12))
def test_the_interrupted_plan_is_the_one_the_running_escape_interrupted(kinds):
    """FollowerState.interrupted over any sequence of installs: while an escape runs (re-aimed
    or not) it is the last plan installed before the escape began, else None, so a return hands
    back only onto the plan its own e2 interrupted (planner_moves.resume_from_escape). The
    interrupted_kept mutant (the plan outlives its escape) survived the obligations, paper-3's
    quick sweep and the tests."""
    from ebca.model.planner import Plan
    from ebca.model.simulator import Simulator
    from ebca.model.spec import load_spec
    from ebca.spec import SCENARIOS

    w = Simulator(load_spec(SCENARIOS / "paper-3.toml")).world
    f = w.follower
    assert f.plan.kind != "emergency"
    history = [f.plan]  # every plan flown, the initial one first
    for i, kind in enumerate(kinds):
        rules._install(w, 0.1 * (i + 1), Plan(f.nominal, kind, np.inf, 2.0, (0.0, 0.0, 0.0), 1.0, True))
        history.append(f.plan)
        if kind != "emergency":
            assert f.interrupted is None
            continue
        start = len(history) - 1  # the first plan of the escape now running
        while history[start - 1].kind == "emergency":
            start -= 1
        assert f.interrupted is history[start - 1]


def test_the_return_lead_is_read_by_timeliness_and_return_plan():
    """A return from the escape (and a relax) whose first event leaves room schedules with a
    longer request lead, (4)'s 2 tau_max + one retry period (protocol._return_split; proofs/README
    5, "Liveness IX"). The provers read it from the edges' own resets: timeliness takes every
    scheduling edge's lead, return_plan asks each edge leaving the escape for t_free >= its own
    lead + dt_min, initial_timeliness only the leads of the edges leaving `init` (the longer lead
    is never the first request's). The mutants return_lead_room_guard (the longer lead with only
    (4)'s room) and return_lead_short (a lead below 2 tau_max) refute them; so do the same edits
    made on the automaton's edges."""
    from dataclasses import replace

    import sympy as sp
    from ebca.model import protocol as P
    from ebca.model.automaton import Network, sym
    from ebca.model.spec import load_spec
    from ebca.proofs.induction import return_plan
    from ebca.proofs.obligations import initial_timeliness, timeliness, universal_rules
    from ebca.spec import SCENARIOS

    spec = load_spec(SCENARIOS / "paper-3.toml")
    room_on = {"retry_room_tau": 2.0}  # (off by default: (4)'s lead everywhere)
    net = P.build_network(spec, room_on)
    follower = net.automaton(P.FOLLOWER)
    tau = sym("tau_max")
    leads = [(e.source, e.label, dict(e.resets)["lead_request"]) for e in follower.edges
             if "lead_request" in dict(e.resets)]
    longer = [(src, label) for src, label, x in leads if x == 4 * tau]
    assert sorted(longer) == [("emergency", "e1")] * 2 + [("evasive", "relax"), ("nominal", "relax")], leads
    assert {x for src, _, x in leads if src == "init"} == {2 * tau}
    assert {x for _, _, x in leads} == {2 * tau, 4 * tau}
    for ob in (timeliness, initial_timeliness, return_plan, universal_rules):
        assert ob(spec, net).verdict == "proved", ob.__name__
    # the paper's lead everywhere with retry_room_tau = 0 (the default): one edge per return
    flat = P.build_network(spec).automaton(P.FOLLOWER)
    assert {x for e in flat.edges for v, x in e.resets if v == "lead_request"} == {2 * tau}
    assert len(follower.edges) - len(flat.edges) == 4  # a receipt's and a timed return, two relaxes

    def edited(edit) -> Network:
        autos = tuple(replace(a, edges=tuple(edit(e) for e in a.edges)) if a.name == P.FOLLOWER else a
                      for a in net.automata)
        return Network(net.method, autos, net.parameters)

    room = 4 * tau + sym("dt_min")

    def no_room(e):  # the longer lead with only (4)'s room before the first event
        if dict(e.resets).get("lead_request") == 4 * tau:
            return replace(e, guard=e.guard.xreplace({sym("t_free") >= room:
                                                      sym("t_free") >= 2 * tau + sym("dt_min")}))
        return e

    def short(e):  # the longer lead replaced by tau_max
        return replace(e, resets=tuple((v, tau if x == 4 * tau else x) if v == "lead_request" else (v, x)
                                       for v, x in e.resets))

    assert return_plan(spec, edited(no_room)).verdict == "refuted"
    assert timeliness(spec, edited(short)).verdict == "refuted"
    assert sp.simplify(room - (P.Factors.from_parameters({**P.method_parameters(spec), **room_on}).return_lead
                               + sym("dt_min"))) == 0
