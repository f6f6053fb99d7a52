"""Proof obligations generated from an automaton network and its spec, and their solvers.

Each obligation locates the edges it relies on in the Network (by location, label,
trigger and action: proofs/rules_read.py) and reads their sympy guards and resets, the
same ones the simulator executes; the spec gives the numbers. It states premises and a
claim, decided by z3 on the negated claim: unsat = proved, sat = refuted with the model
as concrete violating numbers; a rule that is missing refutes, naming what is missing.
Every assumption the spec's numbers can be tested against is an obligation too
(proofs/assumptions.py). Closed forms come from sympy (the escape closure C, the least
sufficient e_bar). Derivations and the list: proofs/README.md.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import sympy as sp
from ebca.model.automaton import Network, sym
from ebca.model.spec import Spec, channel_loss_run_bound

from .rules_read import (
    ESCAPE,
    armed_locations,
    edge_name,
    first_enabled,
    follower_and_leader,
    implied,
    initial_scheduling_edges,
    period_terms,
    reset_terms,
    scheduling_edges,
    spec_env,
)
from .z3expr import exact_real, to_z3

__all__ = ["Certificate", "discharge_all", "OBLIGATIONS", "escape_closure_symbolic", "KINDS",
           "verdict_holds", "VERDICTS", "HOLDING", "honest"]

# What a verdict means for `ebca check`: safety and assumption obligations make up the
# separation proof; timing ones (data in time) refute on their own (exit 1) but are
# covered by the escape; liveness ones (regaining d_L) are reported, never exit 1.
KINDS = ("safety", "assumption", "timing", "liveness")
# proved: z3 unsat on the negated claim with satisfiable premises; statistical: proved from a
# premise that holds only at a stated confidence (the estimator's); refuted: a model breaks
# the claim; vacuous: the premises are unsatisfiable, so the unsat says nothing; unknown:
# the solver gave up (timeout) or the verdict contradicts its own margin. Only the first
# two count as holding.
VERDICTS = ("proved", "statistical", "refuted", "vacuous", "unknown")
HOLDING = ("proved", "statistical")


@dataclass(frozen=True)
class Certificate:
    obligation: str
    title: str
    premises: list[str]
    claim: str
    verdict: str  # one of VERDICTS
    solver: str
    time_s: float
    margin: float | None = None  # signed; > 0 means the claim holds with room to spare
    margin_unit: str = ""
    counterexample: dict[str, float] | None = None
    derivation: str = ""
    details: dict[str, Any] = field(default_factory=dict)
    kind: str = "safety"  # one of KINDS

    @property
    def holds(self) -> bool:
        return self.verdict in HOLDING

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def _z3():
    import z3  # imported only when a check runs

    return z3


def Q(x: float):
    """An exact z3 rational for a spec number: the float's own value (no round-off, and no
    decimal string with an exponent that z3 would not parse)."""
    return exact_real(x)


def _model_dict(model, variables) -> dict[str, float]:
    z3 = _z3()
    out = {}
    for v in variables:
        val = model.eval(v, model_completion=True)
        if z3.is_int_value(val):
            out[str(v)] = float(val.as_long())
        elif z3.is_rational_value(val):
            out[str(v)] = float(val.as_fraction())
        else:  # an algebraic number
            out[str(v)] = float(val.approx(15).as_fraction())
    return out


SOLVER_TIMEOUT_MS = 20_000  # a claim z3 cannot settle in this time is "unknown", never "proved"
VACUITY_TIMEOUT_MS = 1_000  # the premises alone; undecided here, a later unsat stays "unknown"


def _decide(title: str, oid: str, premises: list[str], claim: str, solver, variables,
            negated_claim, t0: float, statistical: str | None = None, **kw) -> Certificate:
    """z3 on the negated claim: unsat = proved, sat = refuted with the model's numbers.

    The premises alone are checked first: unsatisfiable premises make every claim "proved",
    so that verdict is "vacuous" instead. `statistical` names a premise that holds only at
    a confidence: a proof from it is "statistical", not "proved"."""
    z3 = _z3()
    details = dict(kw.pop("details", {}))
    premises_only = _z3().Solver()  # (a separate solver: a timed-out check spoils the next one)
    premises_only.set("timeout", VACUITY_TIMEOUT_MS)
    premises_only.add(*solver.assertions())
    alone = premises_only.check()
    if alone == z3.unsat:
        details["vacuous"] = "the premises are unsatisfiable: the claim was not tested"
        return Certificate(oid, title, premises, claim, "vacuous", "z3", time.perf_counter() - t0,
                           details=details, **kw)
    solver.set("timeout", SOLVER_TIMEOUT_MS)
    solver.add(negated_claim)
    res = solver.check()
    if res == z3.unsat and alone != z3.sat:  # (a refutation's model shows them satisfiable)
        verdict, cex = "unknown", None
        details["unknown"] = "unsat, but z3 could not show the premises satisfiable (vacuity undecided)"
    elif res == z3.unsat:
        verdict, cex = ("statistical" if statistical else "proved"), None
        if statistical:
            details["statistical_premise"] = statistical
    elif res == z3.sat:
        verdict, cex = "refuted", _model_dict(solver.model(), variables)
    else:
        verdict, cex = "unknown", None
        details["unknown"] = f"z3 returned {res} ({solver.reason_unknown()})"
    return Certificate(oid, title, premises, claim, verdict, "z3", time.perf_counter() - t0,
                       counterexample=cex, details=details, **kw)


def honest(cert: Certificate) -> Certificate:
    """A holding verdict with a negative margin contradicts itself: the solver and the
    closed form disagree, so neither is trusted ("unknown", both numbers kept)."""
    if cert.holds and cert.margin is not None and cert.margin < 0:
        details = dict(cert.details)
        details["honesty"] = (f"{cert.verdict} by {cert.solver}, but the margin is {cert.margin:g} "
                              f"{cert.margin_unit}: not trusted")
        return replace(cert, verdict="unknown", details=details)
    return cert


def _dating(net: Network) -> tuple[str, list[str]]:
    """How the follower's receipt edges date the data: 'send' (stamp), 'receipt', or
    'none' (no edge takes data: the set keeps growing from the start, sound)."""
    follower, _ = follower_and_leader(net)
    takes = [e for e in follower.edges if e.trigger == "?data"]
    at_receipt = [edge_name(follower, e) for e in takes if "take_data_at_receipt" in e.actions]
    if at_receipt:
        return "receipt", at_receipt
    stamped = [edge_name(follower, e) for e in takes if "take_data" in e.actions]
    return ("send", stamped) if stamped else ("none", [])


def dating_error_s(spec: Spec, at_receipt: bool, delay_bound_s: float, tau_max_s: float) -> tuple[float, str]:
    """How much later than the leader's sample the follower dates data, at worst: the model's
    own rule (rules.data_time_s) evaluated on symbols for a reply (sent after its request)
    and for data sent on the leader's own, with every delay in [0, delay_bound] and tau_max
    the given number. Returns (the largest stamp - send time, >= 0; the stamps read)."""
    from types import SimpleNamespace

    from ebca.model.rules import data_time_s

    t_send = sp.Symbol("t_send")
    delay = sp.Symbol("delay", nonnegative=True)
    ask_gap = sp.Symbol("ask_gap", nonnegative=True)  # a reply leaves after its request did
    worst, texts = 0.0, []
    for reply in (True, False):
        w = SimpleNamespace(spec=SimpleNamespace(network=SimpleNamespace(clock=spec.network.clock)),
                            asked_s={1: t_send - ask_gap} if reply else {},
                            tau_max_s=lambda: sp.Symbol("tau_max"))
        msg = SimpleNamespace(sent_s=t_send, payload={"reply_to": 1 if reply else None})
        stamp = sp.sympify(data_time_s(w, msg, t_send + delay, at_receipt))
        err = sp.expand(stamp - t_send)
        texts.append(f"{'reply' if reply else 'own'}: stamp - t_send = {err}")
        # linear in delay and ask_gap (each rule is): the worst is at a corner of the box
        for d in (0.0, delay_bound_s):
            val = err.subs({delay: sp.Rational(repr(float(d))), ask_gap: 0,
                            sp.Symbol("tau_max"): sp.Rational(repr(float(tau_max_s)))})
            if not val.is_number:
                raise ValueError(f"data_time_s gives {stamp}, not a number of delay, tau_max")
            worst = max(worst, float(val))
        if sp.diff(err, ask_gap).is_positive:
            worst = math.inf  # later the earlier the request: no bound
    return worst, "; ".join(texts)


def _leader_speed_mps(spec: Spec) -> float:
    """The fastest the spec's own leader moves (plan, switch path, pursuit)."""
    speeds = [spec.leader_plan.speed_mps]
    if spec.leader_motion.path is not None:
        speeds.append(spec.leader_motion.path.speed_mps)
    return max(speeds)


# --------------------------------------------------------------------------- O1
def prediction_set_sound(spec: Spec, net: Network) -> Certificate:
    """The leader is inside P_L(t) for every motion the spec allows: speed <= v_L,max, and
    the spec's own leader (which may break that where assumption violations are allowed).

    One straight piece suffices (the ball is convex and grows at v_L: pieces chain by
    the triangle inequality). The set is grown from the stamp t_s + delta, where
    delta = 0 if the receipt edges date data at sending and delta = the delay if at
    receipt (the action on the automaton's ?data edges says which).
    """
    z3 = _z3()
    t0 = time.perf_counter()
    vl = spec.leader_v_max_mps
    v_true = max(vl, _leader_speed_mps(spec))  # what the leader may really do
    dating_kind, dating_edges = _dating(net)
    at_send = dating_kind != "receipt"
    unsync = at_send and spec.network.clock == "unsynchronised"
    estimated = spec.network.estimator is not None
    worst = spec.network.worst_delay_s()  # what the channel really does
    if not at_send:
        d_max, dating = worst, "time of receipt"
    elif not unsync:
        d_max, dating = 0.0, "leader's send time"
    elif estimated:
        # dated t - tau_max(t): sound whenever the delay <= tau_max(t), which the estimator
        # promises at its stated confidence per message (a statistical premise, not a proof)
        d_max = 0.0
        dating = (f"receipt - tau_max(t) (unsynchronised clocks; delay <= tau_max(t) with "
                  f"probability >= {spec.network.estimator.confidence:g} per message)")
    else:
        d_max = max(worst - spec.network.tau_max_s, 0.0)
        dating = (f"receipt - tau_max = receipt - {spec.network.tau_max_s:g} s (unsynchronised "
                  f"clocks; the channel's delays reach {worst:.4g} s)")
    # the age error of the dating the edges use, read from the model's rule (rules.data_time_s):
    # the estimator's delays are bounded by its tau_max(t) (the statistical premise)
    d_read, stamps = dating_error_s(spec, not at_send, spec.network.tau_max_s if estimated else worst,
                                    spec.network.tau_max_s)
    if d_read > d_max + 1e-9:
        dating += f" -- but the model's rule dates data up to {d_read:.4g} s late ({stamps})"
    d_max = d_read
    vx, vy, dt, delta = z3.Reals("vx vy dt delta")
    s = z3.Solver()
    s.add(vx * vx + vy * vy <= Q(v_true) * Q(v_true), dt >= 0, delta >= 0, delta <= Q(d_max),
          delta <= dt)
    radius = Q(vl) * (dt - delta)
    # claim: |v| dt <= radius  (both sides >= 0, so compare squares)
    neg = (vx * vx + vy * vy) * dt * dt > radius * radius
    if v_true > vl:  # the spec's own leader outruns the ball: the radius falls behind per second
        margin, unit = -(v_true - vl), "m/s (leader speed above v_L,max)"
    else:
        margin, unit = (-vl * d_max if d_max > 0 else 0.0), "m (worst radius shortfall)"
    return _decide(
        "prediction set contains the leader", "set_soundness",
        [f"Assumption 1: |v_L| <= v_L,max = {vl:g} m/s",
         f"the spec's own leader moves at <= {_leader_speed_mps(spec):g} m/s (plan, "
         f"{spec.leader_motion.policy})",
         "set grown from the " + dating + (f" (edges: {', '.join(dating_edges[:2])}"
                                           f"{', ...' if len(dating_edges) > 2 else ''})"
                                           if dating_edges else " (no edge takes data)"),
         f"age error (true age - assumed age) in [0, {d_max:.4g}] s"],
        "|p_L(t) - p_s| <= v_L,max (t - t_stamp) for all t >= t_stamp",
        s, [vx, vy, dt, delta], neg, t0,
        statistical=(f"delay <= tau_max(t) per message at confidence "
                     f"{spec.network.estimator.confidence:g} (the estimator's bound)")
        if unsync and estimated else None,
        margin=margin, margin_unit=unit,
        derivation="|p_L(t)-p_L(t_send)| <= v_L (t - t_send); dating data later than their "
                   "send time loses v_L * (the error) of radius; a leader faster than v_L,max "
                   "leaves the ball at (v - v_L,max) per second",
        details={"dating": dating_kind, "leader_speed_mps": _leader_speed_mps(spec)})


def receipt_rule(spec: Spec, net: Network) -> Certificate:
    """Eqn (7): on receipt of data with d_now <= s_bar + e_bar the first edge to fire escapes
    (tracking locations: to the escape with plan_emergency; in the escape: stay there)."""
    t0 = time.perf_counter()
    follower, _ = follower_and_leader(net)
    env = spec_env(spec)
    premise = sym("d_now") <= sym("s_bar") + sym("e_bar")
    findings = []
    for loc in follower.locations:
        if not any(e.trigger == "?data" for e in follower.edges_from(loc.name)):
            continue
        if loc.name == ESCAPE:
            def good(e):
                return e.target == ESCAPE
        else:
            def good(e):
                return e.target == ESCAPE and "plan_emergency" in e.actions
        findings.append(first_enabled(follower, loc.name, "?data", premise, good, env,
                                      "eqn (7) on receipt"))
    return _from_findings(
        "eqn (7): receipt with d_now <= s_bar + e_bar escapes", "receipt_rule",
        [f"s_bar + e_bar = {spec.s_bar_m + spec.e_bar_m:g} m",
         "every other signal (d_plan, d_best, t_free, changed, timers) free"],
        "in every location with a ?data edge, d_now <= s_bar + e_bar => the first enabled "
        "?data edge leads to the escape (with plan_emergency)", findings, t0,
        missing_if_empty="no location receives data")


def _from_findings(title: str, oid: str, premises: list[str], claim: str, findings: list,
                   t0: float, kind: str = "safety", missing_if_empty: str | None = None,
                   **kw) -> Certificate:
    bad = [f for f in findings if not f.ok]
    if not findings and missing_if_empty:
        verdict, cex, why = "refuted", None, [missing_if_empty]
    elif any(not f.unknown for f in bad):  # one false conjunct refutes, whatever else is unknown
        first = next(f for f in bad if not f.unknown)
        verdict, cex, why = "refuted", first.counterexample, [f.what for f in bad]
    elif bad:
        verdict, cex, why = "unknown", None, [f.what for f in bad]
    else:
        verdict, cex, why = "proved", None, []
    details = dict(kw.pop("details", {}))
    details.update({"rules_read": [f.what for f in findings if f.ok], "failing_rules": why})
    return Certificate(oid, title, premises, claim, verdict, "z3 (automaton guards)",
                       time.perf_counter() - t0, counterexample=cex, details=details, kind=kind,
                       **kw)


# --------------------------------------------------------------------------- O2
def _lead_terms(spec: Spec, net: Network, initial: bool = False) -> tuple[list, list]:
    """(edge, lead) of (4) and (5) on every scheduling edge, or (initial) on those that can
    compute a run's first schedule (rules_read.initial_scheduling_edges)."""
    follower, _ = follower_and_leader(net)
    edges = initial_scheduling_edges(follower) if initial else scheduling_edges(follower)
    return (reset_terms(follower, "lead_request", edges), reset_terms(follower, "lead_send", edges))


def _z3_num(expr, env) -> Any:
    return to_z3(expr, dict(env))


def _value(expr, env) -> float:
    import sympy as sp

    return float(sp.sympify(expr).subs({sym(k): v for k, v in env.items()}))


def timeliness(spec: Spec, net: Network) -> Certificate:
    """With (4) and (5) and delays <= tau_max the data for t_k arrive by t_k. The leads are
    the resets lead_request, lead_send on every scheduling edge of the follower."""
    z3 = _z3()
    t0 = time.perf_counter()
    proposed = spec.method == "proposed"
    tau = spec.network.tau_max_s
    worst = spec.network.worst_delay_s()
    estimated = proposed and spec.network.estimator is not None
    # with the estimator the leads scale with its tau_max(t), which bounds each delay at
    # its stated confidence: decide the rule with delays <= tau_max (a statistical premise)
    real = tau if estimated else worst
    env = spec_env(spec)
    d_req, d_rep, d_auto, tk = z3.Reals("d_request d_reply d_autonomous t_k")
    s = z3.Solver()
    s.add(d_req >= 0, d_rep >= 0, d_auto >= 0, d_req <= Q(real), d_rep <= Q(real),
          d_auto <= Q(real))
    details: dict[str, Any] = {}
    if proposed:
        req, snd = _lead_terms(spec, net)
        if not req or not snd:
            return Certificate("timeliness", "data for each event arrive in time",
                               ["the automaton's scheduling edges state the leads of (4), (5)"],
                               "arrival of the data for t_k <= t_k (no losses)", "refuted",
                               "automaton", time.perf_counter() - t0, kind="timing",
                               details={"failing_rules": ["no scheduling edge resets "
                                                          + ("lead_request" if not req else "lead_send")]})
        late = z3.Or(*[tk - _z3_num(x, env) + d_req + d_rep > tk for _, x in req],
                     *[tk - _z3_num(x, env) + d_auto > tk for _, x in snd])
        lead1 = min(_value(x, env) for _, x in req)
        leadk = min(_value(x, env) for _, x in snd)
        exprs1 = sorted({str(x) for _, x in req})
        exprsk = sorted({str(x) for _, x in snd})
        premises = [f"request at t_c,1 = t_1 - lead_request, lead_request := {' | '.join(exprs1)} "
                    f"(resets on {len(req)} scheduling edges) (4)",
                    f"leader sends at t_c,k = t_k - lead_send, lead_send := {' | '.join(exprsk)} (5)",
                    (f"every delay <= tau_max(t) with probability >= "
                     f"{spec.network.estimator.confidence:g} (the estimator's bound; the radio's "
                     f"slowest packet takes {worst:.4g} s)") if estimated else
                    f"every delay <= {real:.6g} s (channel), tau_max = {tau:g} s"]
        margin = min(lead1 - 2 * real, leadk - real)
        details = {"lead_request_s": lead1, "lead_send_s": leadk}
    else:
        late = tk + d_req + d_rep > tk
        premises = ["earlier method: request at t_k, data assumed there at once",
                    f"every delay <= {real:.6g} s (channel)"]
        margin = -2 * real
    return _decide("data for each event arrive in time", "timeliness", premises,
                   "arrival of the data for t_k <= t_k (no losses)", s,
                   [d_req, d_rep, d_auto, tk], late, t0, margin=margin, margin_unit="s",
                   kind="timing", details=details,
                   statistical=(f"delay <= tau_max(t) per message at confidence "
                                f"{spec.network.estimator.confidence:g}") if estimated else None)


def initial_timeliness(spec: Spec, net: Network) -> Certificate:
    """The first event is late enough for its request: the first data arrive only after a
    round trip (request at t = 0, reply), and t_1 - lead_request must not be earlier.

    Any follower plan and leader motion close the distance at <= v_F + v_L, so
    t_1 >= T_0 = (d_0 - (s_bar + e_bar)) / (v_L + v_F) (d_0 the initial distance)."""
    z3 = _z3()
    t0 = time.perf_counter()
    vl, vf = spec.leader_v_max_mps, spec.follower_v_max_mps
    import math as _m

    d0 = _m.dist(spec.follower_start_m, spec.leader_start_m)
    t_first = (d0 - spec.s_bar_m - spec.e_bar_m) / (vl + vf)
    proposed = spec.method == "proposed"
    real = spec.network.tau_max_s if (proposed and spec.network.estimator is not None) \
        else spec.network.worst_delay_s()
    env = spec_env(spec)
    req, _ = _lead_terms(spec, net, initial=True) if proposed else ([], [])
    lead = max((_value(x, env) for _, x in req), default=0.0)
    d1, d2, t1 = z3.Reals("d_request d_reply t_1")
    s = z3.Solver()
    s.add(d1 >= 0, d2 >= 0, d1 <= Q(real), d2 <= Q(real), t1 >= Q(t_first))
    neg = t1 - Q(lead) < d1 + d2
    return _decide(
        "first event leaves time for the first round trip", "initial_timeliness",
        [f"initial distance d_0 = {d0:.4g} m, s_bar + e_bar = {spec.s_bar_m + spec.e_bar_m:g} m",
         f"closing speed <= v_L,max + v_F,max = {vl + vf:g} m/s: t_1 >= {t_first:.4g} s",
         f"first data after a round trip <= 2 x {real:.4g} s; lead_request = {lead:.4g} s"],
        "t_1 - lead_request >= arrival of the first data", s, [d1, d2, t1], neg, t0,
        statistical=(f"delay <= tau_max(t) per message at confidence "
                     f"{spec.network.estimator.confidence:g}")
        if proposed and spec.network.estimator is not None else None,
        margin=t_first - lead - 2 * real, margin_unit="s", kind="timing",
        details={"t_1_lower_bound_s": t_first, **_initial_fix(spec, d0, lead, real)})


def _initial_fix(spec: Spec, d0: float, lead: float, real: float) -> dict:
    """What check prints when the first event can come before the first round trip: the
    numbers and the keys that fix it (red team VII: the claim alone named neither)."""
    vsum = spec.leader_v_max_mps + spec.follower_v_max_mps
    t_first = (d0 - spec.s_bar_m - spec.e_bar_m) / vsum
    if t_first - lead - 2 * real >= 0:
        return {}
    need = spec.s_bar_m + spec.e_bar_m + vsum * (lead + 2 * real)
    return {"broken": [
        f"the first event may come at t_1 = {t_first:.4g} s (d_0 = {d0:.4g} m closing at v_L,max + v_F,max "
        f"= {vsum:g} m/s from s_bar + e_bar), before lead_request {lead:.4g} s + a round trip "
        f"2 x {real:.4g} s; start the leader >= {need:.4g} m from follower.start_m, or shorten "
        "network.tau_max_s (the channel's delays with it)"]}


def _escape_on_missing_data(spec: Spec, net: Network) -> list:
    """From every location with an armed schedule: at t >= t_k with the data for t_k
    missing (t_sample < t_ck) the first edge to fire escapes with plan_emergency."""
    follower, _ = follower_and_leader(net)
    env = spec_env(spec)
    premise = sym("t") >= sym("t_k")
    premise = premise & (sym("t_sample") < sym("t_ck"))

    def good(e):
        return e.target == ESCAPE and "plan_emergency" in e.actions

    return [first_enabled(follower, loc, None, premise, good, env, "e2 on missing data")
            for loc in armed_locations(follower)]


def _resend_chain(spec: Spec, net: Network):
    """How lost data are sent again, read from the leader's edges. Returns (findings,
    period term or None, chain name)."""
    from .rules_read import Finding

    follower, leader = follower_and_leader(net)
    env = spec_env(spec)
    t = sym("t")
    findings = []
    sends = [e for e in leader.edges if "send_data" in e.actions and e.trigger is None]
    waiting = {e.target for e in sends if e.target != e.source or e.target != "idle"}
    timer_ok, period = False, None
    for loc in sorted(waiting):
        if not any(loc == x.name for x in leader.locations) or loc == "idle":
            continue
        resend = [e for e in leader.edges_from(loc) if e.trigger is None and "resend_data" in e.actions
                  and implied(t >= sym("t_ack"), e.guard, env)]
        armed = [e for e in sends if e.target == loc]
        terms = period_terms(leader, "t_ack", armed + resend)
        if resend and terms and all(any(x is e for x, _ in terms) for e in armed + resend):
            timer_ok = True
            period = terms
            findings.append(Finding(True, "resend on the ACK timer: " + "; ".join(
                f"{edge_name(leader, e)} resets t_ack := t + {x}" for e, x in terms)))
        else:
            what = ("no edge resends the data when t >= t_ack" if not resend else
                    "an edge that sends data does not arm the ACK timer t_ack")
            findings.append(Finding(False, f"leader.{loc}: {what}", {"t": 0.0}))
    nack_sent = all("nack" in e.sends for e in follower.edges
                    if e.target == ESCAPE and e.trigger is None and "advance_event" in e.actions)
    nack_heard = all(any(e.trigger == "?nack" and "resend_data" in e.actions
                         for e in leader.edges_from(loc.name)) for loc in leader.locations)
    nack_ok = nack_sent and nack_heard and any(e.trigger is None and "advance_event" in e.actions
                                               and e.target == ESCAPE for e in follower.edges)
    if timer_ok:
        return findings, period, "ack"
    if not waiting - {"idle"} and nack_ok:
        return [Finding(True, "resend on the follower's NACK (network.recovery = 'nack'): "
                        "e2 edges send !nack, every leader location answers ?nack with resend_data")], \
            None, "nack"
    if not waiting - {"idle"}:
        findings.append(Finding(False, "no ACK timer and no NACK chain: lost data are never sent "
                                "again (the follower's polls only)", {"t": 0.0}))
    return findings, None, "none"


def _request_retry(spec: Spec, net: Network) -> list:
    """A lost request is sent again: wherever the follower may wait for a reply (a location
    with an edge that sends a request and arms t_retry), an urgent edge resends it once
    t >= t_retry while awaiting a reply."""
    from .rules_read import Finding

    follower, _ = follower_and_leader(net)
    env = spec_env(spec)
    armed = {e.source for e, _ in follower.resets_of("t_retry")}
    if not armed:
        return [Finding(False, "no follower edge arms the request retry t_retry", {"t": 0.0})]
    waiting = {e.target for e in follower.edges if e.source in armed} | armed
    out = []
    cond = (sym("awaiting") > 0) & (sym("t") >= sym("t_retry"))
    for loc in sorted(waiting):
        ok = [e for e in follower.edges_from(loc) if e.trigger is None and "resend_request" in e.actions
              and implied(cond, e.guard, env)]
        out.append(Finding(bool(ok), f"request retry in follower.{loc}: " + (
            edge_name(follower, ok[0]) if ok else "no edge resends the request at t >= t_retry"),
            None if ok else {"awaiting": 1.0, "t": 0.0, "t_retry": 0.0}))
    return out


def loss_recovery(spec: Spec, net: Network) -> Certificate:
    """With up to delta_max consecutive losses the data arrive by t_k + 2 tau_max delta_max,
    and missing data at t_k start the escape (e2), which keeps s >= s_bar (threshold).

    Read from the automaton: the e2 edges on missing data (from every armed location,
    not preempted), the leader's resend chain and its period (reset of t_ack), the
    follower's request retry (reset of t_retry) and the leads of (4), (5)."""
    z3 = _z3()
    t0 = time.perf_counter()
    tau = spec.network.tau_max_s
    dm = spec.network.delta_max
    net_spec = spec.network
    lossy = dm > 0 or net_spec.loss_probability > 0 or bool(net_spec.losses) or \
        (net_spec.radio is not None and net_spec.radio.p_good_to_bad > 0)
    proposed = spec.method == "proposed"
    run_bound = max(channel_loss_run_bound(net_spec, "LF"), channel_loss_run_bound(net_spec, "FL"))
    env = spec_env(spec)
    if not lossy:
        return Certificate("loss_recovery", "lost packets are recovered (liveness)",
                           ["the channel loses nothing (no loss rule, probability 0, delta_max 0)"],
                           "nothing to recover", "proved", "z3", time.perf_counter() - t0,
                           details={"lossy": False}, kind="liveness")
    # (the escape on missing data, which is what keeps s >= s_bar meanwhile, is the safety
    # premise event_rule; this obligation is the arrival bound only: liveness)
    findings = []
    from .rules_read import Finding

    if not proposed:
        findings.append(Finding(False, "no resend of lost data and no request retry "
                                "(earlier method)", {"losses": 1.0}))
    chain_findings, period, chain = _resend_chain(spec, net) if proposed else ([], None, "none")
    findings += chain_findings + (_request_retry(spec, net) if proposed else [])
    follower, _ = follower_and_leader(net)
    retry = period_terms(follower, "t_retry")
    req, snd = _lead_terms(spec, net) if proposed else ([], [])
    # the arrival bound (z3): j <= delta_max losses in a row, the last copy delivered
    j, d, d2, tk = z3.Int("losses"), z3.Real("d_last"), z3.Real("d_reply"), z3.Real("t_k")
    s = z3.Solver()
    s.set("timeout", SOLVER_TIMEOUT_MS)
    # tau_max: the spec's number, or inside rules_read.over_box the z3 term over its box
    # (delta_max stays the spec's integer: a box decides per integer value, proofs/README 15)
    tau_z = env["tau_max"] if not isinstance(env["tau_max"], int | float) else Q(tau)
    s.add(j >= 0, d >= 0, d <= tau_z, d2 >= 0, d2 <= tau_z)
    if math.isfinite(run_bound):
        s.add(j <= int(run_bound))
    bound = tk + 2 * tau_z * dm
    late = [j > dm]  # more losses in a row than delta_max: Assumption 3 broken
    jr = z3.ToReal(j)
    if chain == "ack" and period and snd:
        for _, b in period:
            for _, a in snd:
                late.append(tk - _z3_num(a, env) + jr * _z3_num(b, env) + d > bound)
    elif chain == "nack":
        poll = Q(spec.planner.emergency_poll_s)
        for _, x in retry:  # (a z3 max: the retry period is a z3 term over a box)
            r_z = _z3_num(x, env)
            poll = z3.If(r_z > poll, r_z, poll)
        late.append(z3.And(j >= 1, tk + poll * (jr - 1) + d + d2 > bound))
    for _, r in retry if proposed else []:  # a lost request is sent again after the retry
        for _, a in req:
            late.append(tk - _z3_num(a, env) + jr * _z3_num(r, env) + d + d2 > bound)
    structural = [f for f in findings if not f.ok]
    if structural:
        cert = _from_findings("lost packets are recovered (liveness)", "loss_recovery", [], "",
                              findings, t0, kind="liveness")
        verdict, cex = cert.verdict, cert.counterexample
    else:
        s.add(z3.Or(*late))
        res = s.check()
        verdict = "proved" if res == z3.unsat else "refuted" if res == z3.sat else "unknown"
        cex = _model_dict(s.model(), [j, d, d2, tk]) if res == z3.sat else None
        if cex is not None and not isinstance(env["tau_max"], int | float):  # the box's witness
            cex["tau_max"] = _model_dict(s.model(), [env["tau_max"]])[str(env["tau_max"])]
    period_txt = " | ".join(sorted({str(b) for _, b in period})) if period else chain
    return Certificate(
        "loss_recovery", "lost packets are recovered (liveness)",
        [f"at most delta_max = {dm} consecutive losses (Assumption 3); this channel: "
         f"{'unbounded' if math.isinf(run_bound) else int(run_bound)}",
         f"data resent after t_ack := t + {period_txt} (leader edges) or on NACK",
         f"request resent after t_retry := t + {' | '.join(sorted({str(r) for _, r in retry})) or '-'}",
         "e2 escape when the data for t_k are missing at t_k, from "
         + ", ".join(armed_locations(follower))],
        "data within t_k + 2 tau_max delta_max (the escape keeps s >= s_bar meanwhile: event_rule)",
        verdict, "z3 (automaton guards and resets)", time.perf_counter() - t0,
        counterexample=cex, kind="liveness",
        details={"d_L_m": spec.leader_v_max_mps * 2 * tau * max(dm, 1), "lossy": lossy,
                 "resend_chain": chain,
                 "channel_max_consecutive_losses": None if math.isinf(run_bound) else run_bound,
                 "rules_read": [f.what for f in findings if f.ok],
                 "failing_rules": [f.what for f in findings if not f.ok]})


# --------------------------------------------------------------------------- O3
def _exact(x: float) -> sp.Rational:
    """The spec number as an exact rational (nsimplify may return a radical z3 cannot read)."""
    return sp.Rational(repr(float(x)))


def _ramp_time_symbolic(vf, af):
    """model/planner.flee_ramp_time_s evaluated on sympy symbols (floats made exact)."""
    from ebca.model.planner import flee_ramp_time_s

    return sp.nsimplify(sp.sympify(flee_ramp_time_s(vf, af)), rational=True)


def escape_closure_symbolic():
    """sympy: the escape's worst loss of distance C(V_L, V_F, A_F) and its pieces."""
    s, vl, vf, af = sp.symbols("s V_L V_F A_F", positive=True)
    S = 126 * s**5 - 420 * s**6 + 540 * s**7 - 315 * s**8 + 70 * s**9
    Smax = sp.Rational(315, 128)  # max of S' at s = 1/2
    assert sp.simplify(sp.diff(S, s).subs(s, sp.Rational(1, 2)) - Smax) == 0
    # the ramp time plan_emergency flies (the planner's own formula, on symbols); the escape
    # lemma checks it is flyable (T >= 2 V_F S'max / A_F)
    T = _ramp_time_symbolic(vf, af)
    Sigma = sp.integrate(S, (s, 0, s))
    closure = T * ((vl + vf) * s - 2 * vf * Sigma)  # at s = s*, S(s*) = (V_L+V_F)/(2V_F)
    return {"s": s, "V_L": vl, "V_F": vf, "A_F": af, "S": S, "T": T, "Sigma": Sigma,
            "closure_at_s": closure}


def threshold(spec: Spec, net: Network) -> Certificate:
    """e_bar >= C + tracking error: the escape from an event keeps s >= s_bar."""
    z3 = _z3()
    t0 = time.perf_counter()
    sym = escape_closure_symbolic()
    vals = {sym["V_L"]: _exact(spec.leader_v_max_mps),
            sym["V_F"]: _exact(spec.follower_v_max_mps),
            sym["A_F"]: _exact(spec.follower_a_max_mps2)}
    k = (vals[sym["V_L"]] + vals[sym["V_F"]]) / (2 * vals[sym["V_F"]])
    closure = sym["closure_at_s"].subs(vals)
    S = sym["S"]
    # least sufficient e_bar (sympy, numeric root of S(s) = k)
    if k >= 1:
        s_star = sp.Integer(1)
    else:
        s_star = sp.nsolve(S - k, sym["s"], 0.5 + 0.4 * float(k - sp.Rational(1, 2)))
    c_num = float(closure.subs(sym["s"], s_star))
    from ebca.model.vehicle import threshold_tracking_error
    # a quadrotor's eps: the larger of the bound over the signal class and the family's worst case
    # (proofs/README 12, "eps as a bound"), at the worst acceleration at the e2 switch
    te = threshold_tracking_error(spec)
    eps = te["used_m"]
    # informative (a quadrotor's eps grows with the acceleration it has at the e2 switch,
    # proofs/README 3.5 and 12): the line for an e2 from unaccelerated flight
    eps_rest = te["used_rest_m"]
    e_bar = spec.e_bar_m
    # z3: exists s in [0,1] with S(s) = k and e_bar < C(s) + eps ?
    zs = z3.Real("s")
    poly = sp.Poly(S, sym["s"])
    cl = sp.Poly(sp.expand(closure), sym["s"])

    def to_z3(p: sp.Poly):
        expr = 0
        for (deg,), coef in p.terms():
            expr = expr + z3.RealVal(str(sp.Rational(coef))) * zs**deg
        return expr

    solver = z3.Solver()
    solver.add(zs >= 0, zs <= 1, to_z3(poly) == z3.RealVal(str(sp.Rational(k))))
    neg = z3.RealVal(str(_exact(e_bar))) < to_z3(cl) + z3.RealVal(str(_exact(eps)))
    # a quadrotor's eps rests on measured premises (proofs/README 12): a proof from it is statistical
    measured = [s for s, q in (("the follower's sup|delta| per table entry, calm and under 14 constant "
                                "winds and 5 gusts of norm <= f_bar (the escape family)",
                                "follower_quadrotor"),
                               ("the leader's sup|delta| on its smoothed references (below the derived "
                                "J dt, which is used)", "leader_quadrotor"))
                if getattr(spec, q, None) is not None]
    if getattr(spec, "follower_quadrotor", None) is not None:  # its sample, counted from the family
        from ebca.model.controller import cut_in_premise

        measured.append(cut_in_premise(spec.follower_v_max_mps, spec.follower_a_max_mps2,
                                       spec.follower_quadrotor))
    cert = _decide(
        "threshold e_bar is large enough to escape", "threshold",
        [f"v_L,max = {spec.leader_v_max_mps:g} <= v_F,max = {spec.follower_v_max_mps:g} m/s",
         f"escape: C^4 velocity ramp to v_F,max within a_F,max = {spec.follower_a_max_mps2:g} m/s^2",
         f"tracking error <= {eps:g} m ({te['source']}; family worst case {te['family_m']:g} m, "
         f"bound {te['bound_m']:g} m)", "at an event dist(p_F, P_L) = s_bar + e_bar",
         *(f"measured premise: {m}" for m in measured)],
        "e_bar >= C(v_L, v_F, a_F) + tracking error", solver, [zs], neg, t0,
        statistical=("measured premise: " + "; ".join(measured)) if measured else None,
        margin=e_bar - (c_num + eps), margin_unit="m",
        derivation=f"C = T[(V_L+V_F)s* - 2V_F int_0^s* S], T = {sp.simplify(sym['T'])}, "
                   f"S(s*) = (V_L+V_F)/(2V_F); here C = {c_num:.6f} m, s* = {float(s_star):.6f}",
        details={"closure_m": c_num, "least_sufficient_e_bar_m": c_num + eps,
                 "s_star": float(s_star), "tracking_error_m": eps,
                 "tracking_error_from_rest_m": eps_rest,
                 "least_sufficient_e_bar_from_rest_m": c_num + eps_rest,
                 "tracking_error_source": te["source"], "tracking_error_family_m": te["family_m"],
                 "tracking_error_bound_m": te["bound_m"],
                 "tracking_error_family_from_rest_m": te["family_rest_m"],
                 "tracking_error_bound_from_rest_m": te["bound_rest_m"],
                 "least_sufficient_e_bar_family_m": c_num + te["family_m"]})
    if cert.counterexample is not None:
        cert.counterexample.update({"e_bar_m": e_bar, "closure_m": c_num})
    return cert


# --------------------------------------------------------------------------- O4
def feasibility(spec: Spec, net: Network) -> Certificate:
    """Consecutive events are far enough apart for (5): the send lead (the automaton's
    lead_send) below the event spacing."""
    z3 = _z3()
    t0 = time.perf_counter()
    vl, vf = spec.leader_v_max_mps, spec.follower_v_max_mps
    tol = spec.deviation_tolerance_m
    spacing = (spec.e_bar_m - tol) / (vl + vf)
    env = spec_env(spec)
    _, snd = _lead_terms(spec, net) if spec.method == "proposed" else ([], [])
    lead = max((_value(x, env) for _, x in snd), default=0.0)
    gap = z3.Real("t_next_minus_t_c")
    s = z3.Solver()
    s.add(gap >= Q(spacing))
    neg = z3.Or(gap - Q(lead) <= 0, z3.BoolVal(spacing <= 0))
    return _decide(
        "events are spaced and (5) is realisable (no Zeno)", "feasibility",
        ["plan clearance >= s_bar + 2 e_bar (the e1 criterion)",
         f"on-track tolerance {tol:g} m", "|d/dt f_k| <= v_L,max + v_F,max",
         f"send lead (5) = {lead:.4g} s (automaton)"],
        "t_{k+1} - t_c,k >= (e_bar - tol)/(v_L + v_F) > send lead", s, [gap], neg, t0,
        margin=spacing - lead, margin_unit="s", kind="timing",
        details={"min_event_spacing_s": spacing})


def escape_outruns(spec: Spec, net: Network) -> Certificate:
    """eqn (8): the escape regains d_L = v_L 2 tau_max delta_max (needs v_F > v_L).

    A liveness property: with v_F = v_L (allowed by Assumption 1) the gap stops shrinking
    after the ramp (so s >= s_bar still holds, see threshold) but never grows back: the
    follower keeps fleeing. It never decides the safety verdict."""
    z3 = _z3()
    t0 = time.perf_counter()
    vl, vf = spec.leader_v_max_mps, spec.follower_v_max_mps
    tau, dm = spec.network.tau_max_s, max(spec.network.delta_max, 1)
    d_l = vl * 2 * tau * dm
    from ebca.model.planner import escape_closure_m, flee_ramp_time_s

    C = escape_closure_m(vl, vf, spec.follower_a_max_mps2)
    T = flee_ramp_time_s(vf, spec.follower_a_max_mps2)
    t_gain = T + (d_l + C) / (vf - vl) if vf > vl else math.inf
    rate = z3.Real("gain_rate")
    s = z3.Solver()
    s.add(rate == Q(vf) - Q(vl))
    neg = rate <= 0
    return _decide(
        "the escape regains d_L (eqn 8; liveness)", "escape_gain",
        [f"d_L = v_L,max * 2 tau_max * delta_max = {d_l:.4f} m",
         "a liveness property: its refutation costs progress, not separation"],
        "after its ramp the escape opens the gap at v_F - v_L > 0", s, [rate], neg, t0,
        margin=vf - vl, margin_unit="m/s", kind="liveness",
        details={"d_L_m": d_l, "time_to_regain_d_L_s": t_gain})


def _tau_multiple(expr) -> Any:
    """c if expr == c * tau_max for a number c, else None (the homogeneous form)."""
    import sympy as sp

    c = sp.simplify(expr / sym("tau_max"))
    return c if c.is_number else None


def universal_rules(spec: Spec, net: Network) -> Certificate:
    """The method's timing rules hold for every parameter value, not only the spec's.

    With the automaton's leads (lead_request = a1 tau_max, lead_send = a tau_max, the ACK
    timer's period b tau_max; each must be a constant multiple of tau_max) and v_L > 0,
    tau_max >= 0, delta_max >= 0 free: the set grown from the send time contains the
    leader; (4)/(5) data arrive by t_k; after j <= delta_max losses by t_k + 2 tau_max
    delta_max. The timing claims are homogeneous in tau_max (every delay is a share u in
    [0, 1] of it, t_k cancels), so tau_max > 0 scales out and each claim becomes linear
    over the integers and reals, which z3 decides outright; tau_max = 0 makes them
    trivial. The set claim scales v_L to 1. Each claim gets its own solver.
    """
    z3 = _z3()
    t0 = time.perf_counter()
    _, leader = follower_and_leader(net)
    req, snd = _lead_terms(spec, net)
    acks = period_terms(leader, "t_ack")
    found = {"lead_request": [_tau_multiple(x) for _, x in req],
             "lead_send": [_tau_multiple(x) for _, x in snd],
             "ack timer": [_tau_multiple(x) for _, x in acks]}
    missing = [k for k, v in found.items() if (not v and k != "ack timer") or any(c is None for c in v)]
    if missing:
        return Certificate(
            "universal_rules", "timing rules hold for all parameters",
            ["the leads and timers are constant multiples of tau_max"],
            "set soundness, (4), (5) and loss recovery for all v_L, tau_max, delta_max",
            "unknown", "automaton", time.perf_counter() - t0, kind="timing",
            details={"failing_claim": f"{', '.join(missing)} missing or not c * tau_max"})
    a1 = min(Q(float(c)) for c in found["lead_request"]) if len(found["lead_request"]) == 1 else None
    a1s = [Q(float(c)) for c in found["lead_request"]]
    as_ = [Q(float(c)) for c in found["lead_send"]]
    bs = [Q(float(c)) for c in found["ack timer"]]
    del a1
    vx, vy, dt, w = z3.Reals("vx vy dt w")  # velocity / v_L, time since the stamp, delay / v_L
    u1, u2, u3 = z3.Reals("u_request u_reply u_autonomous")
    j, dm = z3.Ints("j delta_max")
    unit = [z3.And(u >= 0, u <= 1) for u in (u1, u2, u3)]
    stamp_ok = _dating(net)[0] != "receipt"
    # receipt dating: the set starts a delay w later; |v| (dt + w) <= dt must hold
    lag = 0 if stamp_ok else w
    claims = [
        ("set soundness", [vx * vx + vy * vy <= 1, dt >= 0, w >= 0],
         (vx * vx + vy * vy) * (dt + lag) * (dt + lag) > dt * dt, [vx, vy, dt, w]),
        ("(4) request and reply in time", unit, z3.Or(*[u1 + u2 > a for a in a1s]), [u1, u2]),
        ("(5) autonomous data in time", unit, z3.Or(*[u3 > a for a in as_]), [u3]),
    ]
    if bs:
        claims.append(("resends within 2 tau_max delta_max", unit + [dm >= 0, j >= 0, j <= dm],
                       z3.Or(*[-a + z3.ToReal(j) * b + u3 > 2 * z3.ToReal(dm) for a in as_ for b in bs]),
                       [j, dm, u3]))
    verdict, cex, failed = "proved", None, None
    for name, premises, negated, variables in claims:
        sol = z3.Solver()
        sol.set("timeout", SOLVER_TIMEOUT_MS)
        sol.add(*premises, negated)
        res = sol.check()
        if res == z3.sat:
            verdict, cex, failed = "refuted", _model_dict(sol.model(), variables), name
            break
        if res != z3.unsat:
            verdict, failed = "unknown", name
    return Certificate(
        "universal_rules", "timing rules hold for all parameters",
        ["v_L > 0, tau_max >= 0, delta_max >= 0 free (not the spec's numbers)",
         "every delay in [0, tau_max]",
         "leads and timers as the automaton states them: " + "; ".join(
             f"{k} = {' | '.join(sorted({str(c) for c in v}))} tau_max" for k, v in found.items() if v)],
        "set soundness, (4), (5) and loss recovery for all v_L, tau_max, delta_max",
        verdict, "z3", time.perf_counter() - t0, counterexample=cex, kind="timing",
        derivation="homogeneous in tau_max: delays u tau_max, u in [0, 1]; v_L scaled to 1",
        details={"failing_claim": failed} if failed else {})


OBLIGATIONS = (prediction_set_sound, receipt_rule, timeliness, initial_timeliness, loss_recovery,
               threshold, feasibility, escape_outruns)
# The separation argument's premises, in the order of the induction (proofs/README.md 4, 8):
# the set contains the leader, new sets nest, f_k > 0 on a plan, (7) at receipt, at t_k data
# or e2, the escape lemma (with the threshold), the return plan; and the automaton's
# structure (every message handled, edges ordered, invariants entered).
SAFETY_PARTS = ("set_soundness", "set_nesting", "plan_installed", "receipt_rule", "event_rule",
                "threshold", "escape_lemma", "return_plan", "guard_coverage", "determinism",
                "invariants_implied", "event_search_sound")
# Premises that discharge_all always adds but a hand-made list may leave out: the escape
# lemma with a ground or a box (proofs/geofence.py; refuted for every 3-D spec, section 3.4).
# Without it here a 3-D spec printed "separation: proved" beside "geofence: refuted".
# The accel_ball set's own soundness (proofs/accel_ball.py) is added for accel_ball specs only.
OPTIONAL_SAFETY_PARTS = ("geofence", "accel_ball")


def separation(parts: list[Certificate]) -> Certificate:
    """s(t) >= s_bar by induction over events (proofs/README.md section 4): every premise is
    its own certificate, listed with its verdict; assumptions too. It is proved only if each
    premise is proved (statistical if one holds only at a confidence); a vacuous or unknown
    premise leaves it unknown; liveness premises are reported apart, not in the conjunction."""
    by = {c.obligation: c for c in parts}
    missing = [o for o in SAFETY_PARTS if o not in by]
    need = [by[o] for o in SAFETY_PARTS + OPTIONAL_SAFETY_PARTS if o in by] + \
        [c for c in parts if c.kind == "assumption"]
    failing = [c for c in need if not c.holds]
    late = [c for c in parts if c.kind == "timing" and not c.holds]
    if any(c.verdict == "refuted" for c in failing):
        verdict = "refuted"
    elif failing or missing:
        verdict = "unknown"
    elif any(c.verdict == "statistical" for c in need):
        verdict = "statistical"
    else:
        verdict = "proved"
    cex = next((c.counterexample for c in failing if c.counterexample), None)
    premises = [f"{c.obligation} ({c.verdict})" for c in need]
    premises += [f"{o} (missing)" for o in missing]
    premises.append("timeliness (or, if late, the e2 escape at t_k: event_rule)")
    for c in need:
        premises += [f"  {c.obligation}: {p}" for p in c.premises]
    thr = by.get("threshold")
    return Certificate(
        "separation", "s(t) >= s_bar at all times (eqn 1)", premises,
        "between events f_k > 0 keeps the leader >= s_bar + e_bar away; at events fresh data "
        "or the escape", verdict, "induction over events", sum(c.time_s for c in parts),
        margin=None if failing or thr is None else thr.margin,
        margin_unit="m", counterexample=cex,
        details={"failing": [c.obligation for c in failing] + missing,
                 "premise_verdicts": {c.obligation: c.verdict for c in need},
                 "liveness_premises": {c.obligation: c.verdict for c in parts if c.kind == "liveness"},
                 "broken_assumptions": [c.obligation for c in failing if c.kind == "assumption"],
                 "late_data_handled_by_escape": bool(late) and not failing})


def discharge_all(spec: Spec, net: Network) -> list[Certificate]:
    """Every obligation for the spec's numbers and the network's rules, every assumption of
    the spec, the structural obligations of every automaton, the premises of the separation
    induction, and, for the proposed method (whose rules are meant to hold on any network),
    its timing rules for all parameter values. No verdict holds with a negative margin."""
    from .assumptions import assumption_certificates
    from .geofence import geofence  # (imports Certificate from here: imported late)
    from .induction import INDUCTION, escape_lemma
    from .structure import STRUCTURAL

    parts = assumption_certificates(spec) + [ob(spec, net) for ob in OBLIGATIONS] + [geofence(spec, net)]
    parts += [ob(spec, net) for ob in STRUCTURAL + INDUCTION]
    parts.append(escape_lemma(spec, net, next(c for c in parts if c.obligation == "threshold")))
    if spec.prediction_set == "accel_ball":
        from .accel_ball import accel_ball_sound

        parts.append(accel_ball_sound(spec, net))
    if spec.method == "proposed":
        parts.append(universal_rules(spec, net))
    parts = [honest(c) for c in parts]
    return parts + [separation(parts)]


def verdict_holds(certs: list[Certificate]) -> bool:
    """What `ebca check` reports as holding: every obligation except the liveness ones
    (proved, or statistical: proved from a premise that holds at a stated confidence)."""
    return all(c.holds for c in certs if c.kind != "liveness")
