"""`ebca check` never says "holds" for a spec that collides (issue 8), and the prover reads the
automaton: delete a rule, lose the verdict; one number, one place."""

from __future__ import annotations

import functools
import json
import math
import tomllib
from dataclasses import replace
from pathlib import Path

import pytest
import sympy as sp
from ebca.model.automaton import Network, sym
from ebca.model.protocol import FOLLOWER, LEADER, build_network
from ebca.model.spec import assumption_violations, load_spec, parse_spec
from ebca.proofs.exhaustive import Grid, adversaries, sweep
from ebca.proofs.obligations import discharge_all, verdict_holds
from ebca.proofs.z3expr import to_z3
from ebca.spec import SCENARIOS
from hypothesis import given, settings
from hypothesis import strategies as st

from ebca.cli import main

PAPER3 = (SCENARIOS / "paper-3.toml").read_text()


def _paper3(**edits) -> dict:
    d = tomllib.loads(PAPER3)
    for path, value in edits.items():
        *keys, last = path.split(".")
        node = d
        for k in keys:
            node = node.setdefault(k, {})
        if value is None:
            node.pop(last, None)
        else:
            node[last] = value
    return d


def _write(tmp_path, name: str, d: dict) -> str:
    """A TOML file from a dict (flat tables, arrays of tables for network.losses)."""
    lines = []

    def emit(prefix, table):
        scalars = {k: v for k, v in table.items() if not isinstance(v, dict | list)
                   or (isinstance(v, list) and v and not isinstance(v[0], dict))}
        if prefix:
            lines.append(f"[{prefix}]")
        for k, v in scalars.items():
            lines.append(f"{k} = {json.dumps(v)}")
        for k, v in table.items():
            if isinstance(v, dict):
                emit(f"{prefix}.{k}" if prefix else k, v)
            elif isinstance(v, list) and v and isinstance(v[0], dict):
                for item in v:
                    lines.append(f"[[{prefix}.{k}]]" if prefix else f"[[{k}]]")
                    lines.extend(f"{a} = {json.dumps(b)}" for a, b in item.items())

    emit("", d)
    path = tmp_path / f"{name}.toml"
    path.write_text("\n".join(lines) + "\n")
    return str(path)


def _certs(spec, net=None):
    return {c.obligation: c for c in discharge_all(spec, net or build_network(spec))}


# ------------------------------------------------------------------ the specs of issue 8
def _fast_pursuer(speed: float) -> dict:
    return _paper3(**{"scenario.allow_assumption_violations": True,
                      "leader.actual": {"policy": "pursuit", "switch_time_s": 1.5, "speed_mps": speed}})


def _close_start() -> dict:
    return _paper3(**{"scenario.allow_assumption_violations": True,
                      "leader.start_m": [0.0, 2.95, 1.0],  # 0.75 m from the follower
                      "leader.actual": {"policy": "pursuit", "switch_time_s": 0.0}})


@pytest.mark.parametrize("speed", [1.6, 1.1])
def test_a_leader_faster_than_declared_is_refuted(speed, tmp_path):
    spec = parse_spec(_fast_pursuer(speed), "fast")
    assert any(k == "leader.actual.speed_mps" for k, *_ in assumption_violations(spec))
    certs = _certs(spec)
    assert certs["leader_speed"].verdict == "refuted"
    assert certs["leader_speed"].counterexample == {"leader.actual.speed_mps": speed}
    assert certs["set_soundness"].verdict == "refuted"  # the leader can leave the ball
    assert certs["separation"].verdict == "refuted"
    assert "leader_speed" in certs["separation"].details["broken_assumptions"]
    path = _write(tmp_path, "fast", _fast_pursuer(speed))
    out = tmp_path / "r.json"
    assert main(["check", path, "--no-sweep", "--json", str(out)]) == 1
    assert json.loads(out.read_text())["holds"] is False


def test_the_sweep_flies_the_specs_own_leader_and_finds_the_fast_pursuer():
    spec = parse_spec(_fast_pursuer(1.6), "fast")
    grid = Grid(deviation_times_s=(), headings=0, pursuit=False, delays=1, max_losses=0,
                loss_window=0, request_losses=0)
    advs = adversaries(spec, grid)
    assert [a.deviation for a in advs] == ["none", "spec"]
    res = sweep(spec, grid, workers=1)
    assert [a.deviation for a, _ in res.violations] == ["spec"]


def test_a_close_start_is_refused_by_the_loader_and_refuted_by_check(tmp_path):
    d = _close_start()
    d["scenario"]["allow_assumption_violations"] = False
    with pytest.raises(ValueError, match="leader.start_m"):
        parse_spec(d, "close")
    spec = parse_spec(_close_start(), "close")
    certs = _certs(spec)
    assert certs["initial_state"].verdict == "refuted"
    assert certs["initial_state"].margin == pytest.approx(0.75 - 1.1)
    assert certs["separation"].verdict == "refuted"
    assert main(["check", _write(tmp_path, "close", _close_start()), "--no-sweep"]) == 1


def test_the_sweep_deviates_from_t0_and_up_to_the_horizon():
    spec = load_spec(SCENARIOS / "paper-3.toml")
    for grid in (Grid.quick(), Grid.full()):
        pursuits = sorted({a.t_dev_s for a in adversaries(spec, grid) if a.deviation == "pursuit"})
        assert pursuits[0] == 0.0 and pursuits[-1] >= spec.horizon_s - 3.0
    switches = {a.t_dev_s for a in adversaries(spec, Grid.full()) if a.deviation == "switch"}
    assert min(switches) == 0.0 and max(switches) >= spec.horizon_s - 2.0


def test_accel_ball_with_a_cornering_waypoint_plan_is_an_assumption_violation():
    d = _paper3(**{"scenario.prediction_set": "accel_ball", "leader.a_max_mps2": 2.0,
                   "leader.plan.heading_deg": None,
                   "leader.plan.waypoints_m": [[2.0, 4.0, 1.0], [2.0, 0.0, 1.0], [3.0, -20.0, 1.0]],
                   "leader.actual": None})
    with pytest.raises(ValueError, match="waypoints_m"):
        parse_spec(d, "corner")
    d["scenario"]["allow_assumption_violations"] = True
    certs = _certs(parse_spec(d, "corner"))
    assert certs["leader_accel"].verdict == "refuted"
    assert certs["separation"].verdict == "refuted"


# ------------------------------------------------------------------ a geometry of our own
def _head_on(e_bar: float) -> dict:
    """Not from the shipped specs: a head-on crossing at 2 m altitude along x."""
    return {
        "scenario": {"name": "head-on", "method": "proposed", "horizon_s": 9.0},
        "safety": {"s_bar_m": 0.5, "e_bar_m": e_bar},
        "follower": {"start_m": [0.0, 0.0, 2.0], "destination_m": [8.0, 0.0, 2.0],
                     "cruise_speed_mps": 1.0, "v_max_mps": 1.5, "a_max_mps2": 10.0},
        "leader": {"start_m": [9.0, 0.4, 2.0], "v_max_mps": 1.0,
                   "plan": {"heading_deg": 180.0, "speed_mps": 0.7}},
        "network": {"tau_c_s": 0.02, "rate_bps": 48000.0, "tau_max_s": 0.08, "delta_max": 1,
                    "losses": [{"kind": "data", "nth": 2}]},
    }


def test_own_geometry_refuted_with_too_small_a_threshold_and_proved_with_enough(tmp_path):
    from ebca.model.planner import escape_closure_m

    closure = escape_closure_m(1.0, 1.5, 10.0)
    bad, good = _head_on(round(closure * 0.6, 3)), _head_on(round(closure + 0.15, 3))
    assert main(["check", _write(tmp_path, "bad", bad), "--no-sweep"]) == 1
    assert _certs(parse_spec(bad, "bad"))["threshold"].verdict == "refuted"
    assert main(["check", _write(tmp_path, "good", good), "--no-sweep"]) == 0


def test_equal_speeds_prove_safety_and_report_liveness_apart(tmp_path):
    d = _paper3(**{"follower.v_max_mps": 0.8, "safety.e_bar_m": 0.5})
    spec = parse_spec(d, "equal")
    certs = discharge_all(spec, build_network(spec))
    by = {c.obligation: c for c in certs}
    assert by["escape_gain"].verdict == "refuted" and by["escape_gain"].kind == "liveness"
    assert math.isfinite(by["threshold"].details["closure_m"])
    assert by["separation"].verdict == "proved" and verdict_holds(certs)
    out = tmp_path / "r.json"
    assert main(["check", _write(tmp_path, "equal", d), "--no-sweep", "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["liveness"]["escape_gain"] == "refuted" and report["premises"]
    assert set(report["liveness"]) == {"escape_gain", "loss_recovery"}


def test_unknown_set_name_is_an_error(capsys):
    assert main(["check", "paper-3", "--no-sweep", "--set", "request_lead_tua=0"]) == 2
    err = capsys.readouterr().err
    assert "request_lead_tua" in err and "request_lead_tau" in err


# ------------------------------------------------------------------ delete a rule, lose the verdict
def _mutate(net: Network, automaton: str, edit) -> Network:
    autos = []
    for a in net.automata:
        if a.name != automaton:
            autos.append(a)
            continue
        edges = tuple(x for x in (edit(e) for e in a.edges) if x is not None)
        autos.append(replace(a, edges=edges))
    return Network(net.method, tuple(autos), net.parameters)


def _drop_e2(e):
    return None if e.label == "e2" else e


def _weaken_7(e):
    if e.label == "e2" and e.trigger == "?data":
        return replace(e, guard=e.guard.subs(sym("e_bar"), sym("e_bar") / 2))
    return e


def _ack_3tau(e):
    return replace(e, resets=tuple((v, sym("t") + 3 * sym("tau_max")) if v == "t_ack" else (v, x)
                                   for v, x in e.resets))


def _drop_leader_retransmit(e):
    return None if e.label == "retransmit" and e.trigger is None else e


def _drop_follower_retransmit(e):
    return None if e.label == "retransmit" else e


def _request_lead_1_5(e):
    return replace(e, resets=tuple((v, sp.Rational(3, 2) * sym("tau_max")) if v == "lead_request"
                                   else (v, x) for v, x in e.resets))


def _e0_preempts(e):
    """e0 without its data test, and before e2: the event passes with the data missing."""
    return replace(e, priority=0, guard=sym("t") >= sym("t_k")) if e.label == "e0" else e


def _seven_without_e_bar(e):
    """Eqn (7) with s_bar instead of s_bar + e_bar (issue 14): data with s_bar < d_now <=
    s_bar + e_bar then match no ?data edge."""
    if e.label == "e2" and e.trigger == "?data":
        d, sb, eb = sym("d_now"), sym("s_bar"), sym("e_bar")
        return replace(e, guard=e.guard.xreplace({sp.Le(d, sb + eb): sp.Le(d, sb)}))
    return e


def _return_without_lead(e):
    """The return plan's t_free >= 2 tau_max + dt_min weakened to t_free >= dt_min."""
    if e.source == "emergency" and e.target == "evasive":
        return replace(e, guard=e.guard.xreplace({
            sym("t_free") >= 2 * sym("tau_max") + sym("dt_min"): sym("t_free") >= sym("dt_min")}))
    return e


def _drop_rejoin(e):
    return None if e.label == "rejoin" else e


def _e1_same_priority_as_data(e):
    return replace(e, priority=3) if e.label == "e1" and e.source != "emergency" else e


def _e0_without_data_test(e):
    """e0 fires at t_k whatever the data (priority kept: e2 on missing data comes first)."""
    return replace(e, guard=sym("t") >= sym("t_k")) if e.label == "e0" else e


def _overlapping_e1_data(e):
    """The data edge's guard loses its no-conflict test, at e1's priority: both enabled."""
    if e.label == "data" and e.trigger == "?data" and e.source != "emergency":
        return replace(e, guard=sym("d_now") > sym("s_bar") + sym("e_bar"), priority=2)
    return e


AUTOMATON_MUTATIONS = {
    "delete every e2 edge": (FOLLOWER, _drop_e2, {"receipt_rule", "event_rule", "guard_coverage"}),
    "weaken the (7) guard to e_bar/2": (FOLLOWER, _weaken_7, {"receipt_rule"}),
    "ACK timeout reset 3 tau_max": (LEADER, _ack_3tau, {"loss_recovery", "universal_rules"}),
    # (await_ack's invariant t <= t_ack then ends with no edge enabled: a time-lock)
    "drop the leader's retransmit edge": (LEADER, _drop_leader_retransmit,
                                          {"loss_recovery", "guard_coverage"}),
    "drop the follower's retransmit edges": (FOLLOWER, _drop_follower_retransmit, {"loss_recovery"}),
    "(4) lead reset 1.5 tau_max": (FOLLOWER, _request_lead_1_5, {"timeliness", "universal_rules"}),
    "e0 without the data test, before e2": (FOLLOWER, _e0_preempts, {"event_rule", "set_nesting"}),
    "(7) guard s_bar instead of s_bar + e_bar": (FOLLOWER, _seven_without_e_bar, {"guard_coverage"}),
    "return plan without the request lead": (FOLLOWER, _return_without_lead, {"return_plan"}),
    "drop the rejoin edge": (FOLLOWER, _drop_rejoin, {"guard_coverage", "invariants_implied"}),
    "data and e1 overlap at one priority": (FOLLOWER, _overlapping_e1_data, {"determinism"}),
    "e0 without the data test": (FOLLOWER, _e0_without_data_test, {"set_nesting", "event_rule"}),
}


@functools.cache
def _paper3_unmutated() -> dict:
    return _certs(load_spec(SCENARIOS / "paper-3.toml"))


@pytest.mark.parametrize("name", sorted(AUTOMATON_MUTATIONS))
def test_mutating_the_automaton_flips_a_verdict(name):
    spec = load_spec(SCENARIOS / "paper-3.toml")
    automaton, edit, expect = AUTOMATON_MUTATIONS[name]
    before = _paper3_unmutated()
    after = _certs(spec, _mutate(build_network(spec), automaton, edit))
    assert all(before[o].verdict == "proved" for o in expect)
    flipped = {o for o in expect if after[o].verdict == "refuted"}
    assert flipped == expect, {o: after[o].verdict for o in expect}
    # a safety premise refuted refutes the separation; a timing or liveness one does not
    safety = {o for o in expect if after[o].kind == "safety"}
    assert (after["separation"].verdict == "refuted") == bool(safety), after["separation"].details
    # exit 1 unless only liveness is lost (then it is reported, and safety rests on the escape)
    assert verdict_holds(list(after.values())) == all(after[o].kind == "liveness" for o in expect)


def test_refutations_name_the_edge_and_give_numbers():
    spec = load_spec(SCENARIOS / "paper-3.toml")
    c = _certs(spec, _mutate(build_network(spec), FOLLOWER, _weaken_7))["receipt_rule"]
    assert any("follower.nominal" in w for w in c.details["failing_rules"])
    cex = c.counterexample
    # the numbers really break (7): d_now within s_bar + e_bar but above the weakened guard
    assert spec.s_bar_m + spec.e_bar_m / 2 < cex["d_now"] <= spec.s_bar_m + spec.e_bar_m


# ------------------------------------------------------------------ one number, one place
def test_the_simulator_reads_the_factors_from_the_automaton():
    """Change the (5) lead only in the automaton's resets: the schedule the simulator
    computes follows it (nothing else holds a copy of the factor)."""
    from ebca.model.simulator import Simulator

    spec = load_spec(SCENARIOS / "paper-3.toml")
    net = build_network(spec)
    lead = sp.Rational(1, 2) * sym("tau_max")
    mutated = _mutate(net, FOLLOWER, lambda e: replace(e, resets=tuple(
        (v, lead) if v == "lead_send" else (v, x) for v, x in e.resets)))

    def gaps(network):
        run = Simulator(spec, network=network).run()
        sched = next(e for e in run.events if e["kind"] == "schedule" and len(e["event_times_s"]) > 1)
        return [tk - tc for tk, tc in zip(sched["event_times_s"][1:], sched["send_times_s"][1:],
                                          strict=True)]

    assert all(g == pytest.approx(spec.network.tau_max_s) for g in gaps(net))
    assert all(g == pytest.approx(spec.network.tau_max_s / 2) for g in gaps(mutated))


# ------------------------------------------------------------------ sympy -> z3
_x, _y = sp.symbols("x y", real=True)
_exprs = st.recursive(
    st.sampled_from([_x, _y, sp.Integer(2), sp.Rational(1, 3), sp.Float(0.25)]),
    lambda inner: st.one_of(
        st.builds(lambda a, b: a + b, inner, inner), st.builds(lambda a, b: a * b, inner, inner),
        st.builds(lambda a: a**2, inner), st.builds(sp.Max, inner, inner),
        st.builds(sp.Min, inner, inner)),
    max_leaves=6)


@settings(max_examples=60, deadline=None)
@given(e=_exprs, f=_exprs, xv=st.fractions(-3, 3, max_denominator=7),
       yv=st.fractions(-3, 3, max_denominator=7))
def test_sympy_to_z3_agrees_with_sympy(e, f, xv, yv):
    import z3

    vals = {_x: sp.Rational(xv.numerator, xv.denominator), _y: sp.Rational(yv.numerator, yv.denominator)}
    env = {"x": z3.RealVal(f"{xv.numerator}/{xv.denominator}"),
           "y": z3.RealVal(f"{yv.numerator}/{yv.denominator}")}
    term = z3.simplify(to_z3(e, dict(env)))
    assert sp.Rational(term.as_fraction()) == sp.nsimplify(e.subs(vals))
    for rel in (sp.Le(e, f), sp.Gt(e, f), sp.And(e <= f, sp.Not(f > 1)), sp.Or(sp.Eq(e, f), e < 0)):
        want = bool(rel.subs(vals))
        assert z3.is_true(z3.simplify(to_z3(rel, dict(env)))) == want


_P3_BASE = """
[scenario]
name = "x"
method = "proposed"
horizon_s = 10.0
allow_assumption_violations = true
[safety]
s_bar_m = 0.6
e_bar_m = 0.5
[follower]
start_m = [0.0, 2.2, 1.0]
destination_m = [2.5, 6.530127, 1.0]
cruise_speed_mps = 0.5
v_max_mps = 1.2
a_max_mps2 = 14.0
[leader]
start_m = [0.0, 5.0, 1.0]
v_max_mps = 0.8
[leader.plan]
heading_deg = -20.0
speed_mps = 0.6
"""


@pytest.mark.parametrize("network", [
    # three windowed rules, each the first data message of its window: they can hit three
    # data messages in a row (seen in a simulation), not "a run of 1"
    """[network]
tau_c_s = 0.09
rate_bps = 40000.0
tau_max_s = 0.15
delta_max = 1
[[network.losses]]
kind = "data"
nth = 1
sent_after_s = 1.2
[[network.losses]]
kind = "data"
nth = 1
sent_after_s = 1.3
[[network.losses]]
kind = "data"
nth = 1
sent_after_s = 1.5
""",
    # a radio without bursts still loses packets to fading below the decoding threshold
    """[network]
tau_c_s = 0.02
tau_max_s = 0.2
delta_max = 0
clock = "unsynchronised"
[network.radio]
tx_power_dbm = -30.0
path_loss_exponent = 3.0
bandwidth_hz = 20000.0
rician_k = 0.5
snr_min_db = 3.0
p_good_to_bad = 0.0
seed = 5
""",
], ids=["windowed-nth-rules", "radio-fading-without-bursts"])
def test_channels_that_lose_more_in_a_row_than_delta_max_are_refuted(network):
    """Found by red-teaming: both specs were 'holds' with a loss premise the channel breaks."""
    spec = parse_spec(tomllib.loads(_P3_BASE + network), "redteam.toml")
    certs = {c.obligation: c for c in discharge_all(spec, build_network(spec))}
    assert certs["channel"].verdict == "refuted"
    assert not verdict_holds(list(certs.values()))


# ------------------------------------------------------------------ generated structural obligations
def _seven_at(c):
    """The (7) guard's threshold moved to s_bar + c."""
    def edit(e):
        if e.label == "e2" and e.trigger == "?data":
            d, sb, eb = sym("d_now"), sym("s_bar"), sym("e_bar")
            return replace(e, guard=e.guard.xreplace({sp.Le(d, sb + eb): sp.Le(d, sb + c)}))
        return e
    return edit


@settings(max_examples=4, deadline=None)
@given(share=st.floats(0.0, 0.95))
def test_coverage_refutes_a_lowered_eqn_7_with_the_uncovered_d_now_interval(share):
    from ebca.proofs.structure import guard_coverage

    spec = load_spec(SCENARIOS / "paper-3.toml")
    c = round(share * spec.e_bar_m, 3)
    cert = guard_coverage(spec, _mutate(build_network(spec), FOLLOWER, _seven_at(sp.Rational(repr(c)))))
    assert cert.verdict == "refuted"
    lo, hi = spec.s_bar_m + c, spec.s_bar_m + spec.e_bar_m
    want = f"d_now in ({lo:.6g}, {hi:.6g}]"
    nominal = [w for w in cert.details["failing_rules"] if w.startswith("follower.nominal")]
    assert nominal and want in nominal[0], (want, nominal)
    assert lo < cert.counterexample["d_now"] <= hi  # z3's numbers are inside it


def test_the_shipped_automata_pass_the_structural_obligations():
    from ebca.proofs.structure import STRUCTURAL

    spec = load_spec(SCENARIOS / "paper-3.toml")
    net = build_network(spec)
    for ob in STRUCTURAL:
        cert = ob(spec, net)
        assert cert.verdict == "proved", (cert.obligation, cert.details["failing_rules"])
    cov = STRUCTURAL[0](spec, net)
    # a late duplicate ACK in idle is the one message kind a location does not handle
    assert cov.details["not_handled_by_design"] == ["leader.idle ?ack"]


# ------------------------------------------------------------------ vacuity and honesty
def test_a_leader_faster_than_the_follower_makes_the_threshold_vacuous_not_proved():
    """Issue 14: V_L = 1.3 > V_F, e_bar = 0.05 gave "proved" with margin -0.498 m (its premise
    S(s) = (V_L + V_F)/(2 V_F) > 1 has no solution in [0, 1])."""
    from ebca.proofs.obligations import threshold

    spec = replace(load_spec(SCENARIOS / "paper-3.toml"), leader_v_max_mps=1.3, e_bar_m=0.05)
    cert = threshold(spec, None)
    assert cert.verdict == "vacuous" and not cert.holds
    certs = _certs(spec)
    assert certs["threshold"].verdict == "vacuous"
    assert certs["escape_lemma"].verdict == "refuted"  # (V_F >= V_L fails too)
    assert certs["separation"].verdict != "proved" and not verdict_holds(list(certs.values()))


@settings(max_examples=15, deadline=None)
@given(e_bar=st.floats(0.01, 1.0), vl=st.floats(0.2, 1.6))
def test_nothing_holds_with_a_negative_margin(e_bar, vl):
    from ebca.proofs.obligations import honest, threshold

    spec = replace(load_spec(SCENARIOS / "paper-3.toml"), e_bar_m=e_bar, leader_v_max_mps=vl)
    cert = honest(threshold(spec, None))
    if cert.holds:
        assert cert.margin is not None and cert.margin >= 0
    forged = replace(cert, verdict="proved", margin=-abs(cert.margin or 0.0) - 1e-9)
    assert honest(forged).verdict == "unknown" and "honesty" in honest(forged).details


def test_a_solver_timeout_is_unknown_never_proved_or_refuted():
    """A solver that gives up (as z3 does at its timeout) yields "unknown", not a verdict."""
    import time

    import z3
    from ebca.proofs import obligations

    class GivesUp:
        def __init__(self):
            self.timeouts = []

        def set(self, key, value):
            self.timeouts.append(value)

        def add(self, *_):
            pass

        def assertions(self):
            return [z3.Real("x") > 0]

        def check(self):
            return z3.unknown

        def reason_unknown(self):
            return "timeout"

    solver = GivesUp()
    x = z3.Real("x")
    cert = obligations._decide("hard", "hard", [], "x > 0", solver, [x], x <= 0, time.perf_counter())
    assert cert.verdict == "unknown" and not cert.holds and cert.counterexample is None
    assert "timeout" in cert.details["unknown"] and solver.timeouts == [obligations.SOLVER_TIMEOUT_MS]


def test_statistical_premises_are_their_own_verdict_and_shown(tmp_path, capsys):
    out = tmp_path / "r.json"
    assert main(["check", "channel-degrading", "--no-sweep", "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    by = {o["obligation"]: o for o in report["obligations"]}
    assert by["set_soundness"]["verdict"] == "statistical"
    assert "confidence" in by["set_soundness"]["details"]["statistical_premise"]
    assert report["separation"] == "statistical"
    assert "statistical" in capsys.readouterr().out
    for o in report["obligations"]:  # no holding verdict with a negative margin
        assert o["verdict"] not in ("proved", "statistical") or o["margin"] is None or o["margin"] >= 0, o


# ------------------------------------------------------------------ exact rationals for every float
_SPECIAL_FLOATS = [0.7071067811865476, 1e-300, 1e300, 5e-324, 2.2250738585072014e-308, -0.0, 0.1,
                   1.7976931348623157e308]


@settings(max_examples=80, deadline=None)
@given(x=st.one_of(st.sampled_from(_SPECIAL_FLOATS), st.floats(allow_nan=False, allow_infinity=False)))
def test_every_float_becomes_the_exact_rational_z3_reads(x):
    from fractions import Fraction

    import z3
    from ebca.proofs.obligations import Q
    from ebca.proofs.z3expr import exact_real

    for term in (exact_real(x), Q(x), z3.simplify(to_z3(sym("s_bar"), {"s_bar": x}))):
        assert Fraction(term.as_fraction()) == Fraction(x)
    solver = z3.Solver()
    solver.add(to_z3(sym("d_now") <= sym("s_bar"), {"s_bar": x}), z3.Real("d_now") == exact_real(x))
    assert solver.check() == z3.sat


def test_non_finite_numbers_are_an_error_not_a_guess():
    from ebca.proofs.z3expr import Z3ConversionError, exact_real

    for bad in (math.inf, -math.inf, math.nan):
        with pytest.raises(Z3ConversionError, match="non-finite"):
            exact_real(bad)


def test_float_factors_and_thresholds_do_not_crash_the_prover():
    """Issue 14: e_bar = 0.7071067811865476 crashed the threshold (nsimplify made it sqrt(2)/2)."""
    from ebca.proofs.obligations import threshold, timeliness, universal_rules

    spec = replace(load_spec(SCENARIOS / "paper-3.toml"), e_bar_m=0.7071067811865476)
    net = build_network(spec, {"request_lead_tau": 0.7071067811865476, "ack_timeout_tau": 1e300})
    assert threshold(spec, net).verdict == "proved"
    assert timeliness(spec, net).verdict == "refuted"  # a lead of 0.707 tau_max < one round trip
    assert universal_rules(spec, net).verdict == "refuted"


@pytest.mark.parametrize("growth", [0.5, 1.0])
def test_set_nesting_reads_the_prediction_sets_own_radius(monkeypatch, growth):
    """Plant a bug in model/prediction.py (the ball grows at half v_L): the nesting premise,
    decided from SpeedBall.radius itself, is refuted; the unplanted code proves it."""
    import numpy as np
    from ebca.model.prediction import SpeedBall
    from ebca.proofs.induction import set_nesting

    def radius(self, t_s):
        age = np.maximum(np.asarray(t_s) - self.sample_time_s, 0.0)
        return self.radius0_m + growth * self.v_max_mps * age

    monkeypatch.setattr(SpeedBall, "radius", radius)
    spec = load_spec(SCENARIOS / "paper-3.toml")
    cert = set_nesting(spec, build_network(spec))
    assert cert.verdict == ("proved" if growth == 1.0 else "refuted"), cert.details["failing_rules"]


# --------------------------------------------------------------------------- 3-D fence (issue 14)
OUTSIDER_3D = Path(__file__).resolve().parent / "data" / "outsider-3d-floor-box.toml"


def _lim3d(**kw):
    from ebca.model.planner import PlannerLimits

    base = dict(v_max_mps=1.2, a_max_mps2=14.0, a_evasive_mps2=7.0, clearance_required_m=1.6,
                margin_m=0.1, grid_dt_s=0.05, max_offset_m=3.0, z_min_m=0.2 + 1.2**2 * 315 / 128 / 14.0)
    return PlannerLimits(**{**base, **kw})


@settings(max_examples=6, deadline=None)
@given(vz=st.floats(-1.2, -0.6), dt=st.floats(0.03, 0.09), side=st.floats(-1.0, 1.0))
def test_a_chain_of_reaims_never_sinks_below_ground_and_margin(vz, dt, side):
    """A follower descending at an e2 that re-aims on every fresh datum restarted its ramp while
    still sinking: each certified re-aim kept most of the downward speed, and the chain went
    2.4 m below the ground. The planner now refuses (uncertifies) a re-aim whose ramp could sink
    below ground + margin (planner.escape_keeps_floor), so the running escape goes on."""
    import numpy as np
    from ebca.model.planner import flee_ramp_time_s, plan_emergency
    from ebca.model.prediction import SpeedBall
    from ebca.model.trajectory import Flee

    lim = _lim3d()
    ground_margin = lim.z_min_m - lim.v_max_mps * flee_ramp_time_s(1.2, 14.0) / 2
    p0 = np.array([0.0, 0.0, lim.z_min_m])
    v0 = np.array([float(np.sqrt(1.44 - vz * vz)), 0.0, vz])
    cur = Flee(p0, v0, np.array([1.2, 0.0, 0.0]), 0.0, flee_ramp_time_s(1.2, 14.0))
    t, lowest = 0.0, np.inf
    for _ in range(14):
        ts = np.linspace(t, t + dt, 8)
        lowest = min(lowest, float(np.min(cur.position(ts)[:, 2])))
        t += dt
        p = cur.position(t)
        behind = np.array([-3.0, 3.0 * side, 0.0])  # a fresh set far behind: certifies a re-aim
        plan = plan_emergency(t, cur, SpeedBall(p + behind, t, 0.4), lim, s_bar_m=0.5, v_leader_max_mps=0.4)
        if plan.feasible:
            cur = plan.trajectory
    ts = np.linspace(t, t + 2.0, 41)
    lowest = min(lowest, float(np.min(cur.position(ts)[:, 2])))
    assert lowest >= ground_margin - 1e-9, (lowest, ground_margin)


def test_the_outsider_3d_spec_with_a_ground_and_a_box_is_proved_by_geofence():
    """Every 3-D spec was refuted by geofence. The outsider spec (a follower at 0.5 m, a slow low
    leader, a lost datum, an e2 near the floor, a box): the floor is kept, the box is out of
    reach within the horizon, and the leader cannot get more than h_allowed above the follower
    within it: proved. One number past each bound flips the part that reads it."""
    from ebca.proofs.geofence import geofence

    d = tomllib.loads(OUTSIDER_3D.read_text())
    spec = parse_spec(d, "outsider")
    g = geofence(spec, None)
    assert g.verdict == "proved", g.derivation
    assert g.details["parts"] == {"floor kept": "proved", "reach": "proved", "ground lemma": "proved"}
    assert 0 < g.details["h_reach_m"] < g.details["h_allowed_m"] and g.margin > 0
    longer = geofence(replace(spec, horizon_s=8.0), None)  # the leader may climb 0.25 m more
    assert longer.verdict == "refuted" and longer.details["parts"]["ground lemma"] == "refuted"
    assert longer.details["h_reach_m"] > longer.details["h_allowed_m"]
    small = geofence(replace(spec, geofence_max_m=(8.0, 12.0, 12.0)), None)  # reach 8.4 m > 8 m
    assert small.verdict == "refuted" and small.details["parts"]["reach"] == "refuted"
    assert small.details["parts"]["ground lemma"] == "proved"


@settings(max_examples=8, deadline=None)
@given(s_bar=st.floats(0.3, 1.0), e_bar=st.floats(0.5, 1.5), vl=st.floats(0.2, 0.8),
       above=st.floats(0.05, 0.95), v_dir=st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)),
       v_share=st.floats(0.0, 1.0))
def test_the_ground_bound_is_the_planners_own_certificate(s_bar, e_bar, vl, above, v_dir, v_share):
    """The derivation behind the ground lemma, checked against plan_emergency itself: with the
    set's centre h above the follower at a first e2 (|o| = s_bar + e_bar, r = 0) and
    h^2 <= (e_bar - C)(2 s_bar + e_bar + C), the planner certifies an allowed (d_z >= 0)
    direction whatever the follower's velocity (|v0| <= V_F); with h above that bound and the
    worst velocity (V_F horizontally at the leader) its horizontal candidate is not certified,
    so the bound is tight for the direction the proof uses."""
    import numpy as np
    from ebca.model.planner import escape_closure_m, plan_emergency
    from ebca.model.prediction import SpeedBall
    from ebca.model.trajectory import Flee

    lim = _lim3d(z_min_m=0.0)
    C = escape_closure_m(vl, 1.2, 14.0)
    room = e_bar - C
    if room <= 0.02:
        return
    D = s_bar + e_bar
    h_max = math.sqrt(room * (2 * s_bar + e_bar + C))
    p0 = np.array([0.0, 0.0, 1.0])

    def plan_at(h, v0, margins=None):
        centre = p0 + np.array([-math.sqrt(D * D - h * h), 0.0, h])
        still = Flee(p0, v0, v0, 0.0, 1.0)
        return plan_emergency(0.0, still, SpeedBall(centre, 0.0, vl), lim, s_bar_m=s_bar,
                              v_leader_max_mps=vl, margins=margins)

    n = float(np.linalg.norm(v_dir))
    v0 = np.asarray(v_dir) / n * 1.2 * v_share if n > 1e-6 else np.zeros(3)
    below = plan_at(min(h_max * above, D - 1e-3), v0)
    assert below.feasible and below.trajectory.v1_mps[2] >= -1e-12
    h_hi = h_max + (D - h_max) * above
    if h_hi < D - 1e-3 and h_hi - h_max > 1e-3:
        rows: list = []
        plan_at(h_hi, np.array([-1.2, 0.0, 0.0]), rows)
        horizontal = [r for r in rows if r[0] == 0.0 and abs(r[1][2]) < 1e-12]
        assert horizontal and all(r[-1] < 0 for r in horizontal), horizontal
