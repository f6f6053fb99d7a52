"""Proof obligations generated from an automaton network and its spec, and their solvers.

Each obligation reads the numbers it needs from the Network (its parameters and edges,
the same ones the simulator executes) and the Spec, states premises and a claim, and
is decided by z3 (nonlinear real arithmetic) on the negated claim: unsat = proved,
sat = refuted with the model as concrete violating numbers. Closed forms come from
sympy (the escape closure C, the least sufficient e_bar). Derivations: proofs/README.md.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from typing import Any

import sympy as sp
from ebca.model.automaton import Network
from ebca.model.spec import Spec

__all__ = ["Certificate", "discharge_all", "OBLIGATIONS", "escape_closure_symbolic"]


@dataclass(frozen=True)
class Certificate:
    obligation: str
    title: str
    premises: list[str]
    claim: str
    verdict: str  # "proved" | "refuted" | "unknown"
    solver: str
    time_s: float
    margin: float | None = None  # signed; > 0 means the claim holds with room to spare
    margin_unit: str = ""
    counterexample: dict[str, float] | None = None
    derivation: str = ""
    details: dict[str, Any] = field(default_factory=dict)

    @property
    def holds(self) -> bool:
        return self.verdict == "proved"

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def _z3():
    import z3  # imported only when a check runs

    return z3


def Q(x: float):
    """An exact z3 rational for a spec number (no binary round-off in the claims)."""
    return _z3().RealVal(repr(float(x)))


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


def _decide(title: str, oid: str, premises: list[str], claim: str, solver, variables,
            negated_claim, t0: float, **kw) -> Certificate:
    z3 = _z3()
    solver.set("timeout", SOLVER_TIMEOUT_MS)
    solver.add(negated_claim)
    res = solver.check()
    if res == z3.unsat:
        verdict, cex = "proved", None
    elif res == z3.sat:
        verdict, cex = "refuted", _model_dict(solver.model(), variables)
    else:
        verdict, cex = "unknown", None
    return Certificate(oid, title, premises, claim, verdict, "z3", time.perf_counter() - t0,
                       counterexample=cex, **kw)


# --------------------------------------------------------------------------- O1
def prediction_set_sound(spec: Spec, net: Network) -> Certificate:
    """The leader is inside P_L(t) for every motion with speed <= v_L,max.

    One straight piece suffices (the ball is convex and grows at v_L: pieces chain by
    the triangle inequality). The set is grown from the stamp t_s + delta, where
    delta = 0 if data are stamped at sending and delta = the delay if at receipt.
    """
    z3 = _z3()
    t0 = time.perf_counter()
    vl = spec.leader_v_max_mps
    at_send = net.parameters["stamp_at_send"] > 0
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
    vx, vy, dt, delta = z3.Reals("vx vy dt delta")
    s = z3.Solver()
    s.add(vx * vx + vy * vy <= Q(vl) * Q(vl), dt >= 0, delta >= 0, delta <= Q(d_max), delta <= dt)
    radius = Q(vl) * (dt - delta)
    # claim: |v| dt <= radius  (both sides >= 0, so compare squares)
    neg = (vx * vx + vy * vy) * dt * dt > radius * radius
    return _decide(
        "prediction set contains the leader", "set_soundness",
        [f"Assumption 1: |v_L| <= v_L,max = {vl:g} m/s",
         "set grown from the " + dating,
         f"age error (true age - assumed age) in [0, {d_max:.4g}] s"],
        "|p_L(t) - p_s| <= v_L,max (t - t_stamp) for all t >= t_stamp",
        s, [vx, vy, dt, delta], neg, t0,
        margin=-vl * d_max if d_max > 0 else 0.0, margin_unit="m (worst radius shortfall)",
        derivation="|p_L(t)-p_L(t_send)| <= v_L (t - t_send); dating data later than their "
                   "send time loses v_L * (the error) of radius")


# --------------------------------------------------------------------------- O2
def timeliness(spec: Spec, net: Network) -> Certificate:
    """With (4) and (5) and delays <= tau_max the data for t_k arrive by t_k."""
    z3 = _z3()
    t0 = time.perf_counter()
    p = net.parameters
    proposed = spec.method == "proposed"
    tau = spec.network.tau_max_s
    worst = spec.network.worst_delay_s()
    estimated = proposed and spec.network.estimator is not None
    # with the estimator the leads scale with its tau_max(t), which bounds each delay at
    # its stated confidence: decide the rule with delays <= tau_max (a statistical premise)
    real = tau if estimated else worst
    d_req, d_rep, d_auto, tk = z3.Reals("d_request d_reply d_autonomous t_k")
    s = z3.Solver()
    s.add(d_req >= 0, d_rep >= 0, d_auto >= 0, d_req <= Q(real), d_rep <= Q(real),
          d_auto <= Q(real))
    if proposed:
        lead1 = Q(p["request_lead_tau"]) * Q(tau)
        leadk = Q(p["send_lead_tau"]) * Q(tau)
        late = z3.Or(tk - lead1 + d_req + d_rep > tk, tk - leadk + d_auto > tk)
        premises = [f"request at t_c,1 = t_1 - {p['request_lead_tau']:g} tau_max (4)",
                    f"leader sends at t_c,k = t_k - {p['send_lead_tau']:g} tau_max (5)",
                    (f"every delay <= tau_max(t) with probability >= "
                     f"{spec.network.estimator.confidence:g} (the estimator's bound; the radio's "
                     f"slowest packet takes {worst:.4g} s)") if estimated else
                    f"every delay <= {real:.6g} s (channel), tau_max = {tau:g} s"]
    else:
        late = tk + d_req + d_rep > tk
        premises = ["earlier method: request at t_k, data assumed there at once",
                    f"every delay <= {real:.6g} s (channel)"]
    margin = (min(p["request_lead_tau"] * tau - 2 * real, p["send_lead_tau"] * tau - real)
              if proposed else -2 * real)
    return _decide("data for each event arrive in time", "timeliness", premises,
                   "arrival of the data for t_k <= t_k (no losses)", s,
                   [d_req, d_rep, d_auto, tk], late, t0, margin=margin, margin_unit="s")


def loss_recovery(spec: Spec, net: Network) -> Certificate:
    """With up to delta_max consecutive losses the data arrive by t_k + 2 tau_max delta_max,
    and missing data at t_k start the escape (e2), which keeps s >= s_bar (threshold)."""
    z3 = _z3()
    t0 = time.perf_counter()
    p = net.parameters
    tau = spec.network.tau_max_s
    dm = spec.network.delta_max
    lossy = dm > 0 or spec.network.loss_probability > 0 or bool(spec.network.losses)
    escape = p["escape_on_missing_data"] > 0 and spec.method == "proposed"
    # Assumption 3 for this channel: how many losses in a row can it produce?
    net_spec = spec.network
    run_bound = sum(1 if r.nth is not None else math.inf for r in net_spec.losses)
    if net_spec.loss_probability > 0:
        run_bound += dm if dm > 0 else math.inf
    j, d, tk = z3.Int("losses"), z3.Real("d_last"), z3.Real("t_k")
    s = z3.Solver()
    s.add(j >= 0, d >= 0, d <= Q(tau))
    if math.isfinite(run_bound):
        s.add(j <= int(run_bound))
    # resend i leaves at t_c,k + i * ack_timeout * tau; the last copy is delivered
    arrival = (tk - Q(p["send_lead_tau"]) * Q(tau) + z3.ToReal(j) * Q(p["ack_timeout_tau"]) * Q(tau)
               + d)
    bound = tk + 2 * Q(tau) * dm
    if not lossy:
        neg = z3.BoolVal(False)
    elif not escape:
        # without an escape on missing data the follower relies on data it may not have
        neg = j >= 1
    else:
        # more losses in a row than delta_max (Assumption 3 broken), or data later than
        # the bound the automaton assumes
        neg = z3.Or(j > dm, arrival > bound)
    return _decide(
        "lost packets are recovered and handled", "loss_recovery",
        [f"at most delta_max = {dm} consecutive losses (Assumption 3); this channel: "
         f"{'unbounded' if math.isinf(run_bound) else int(run_bound)}",
         f"resend after {p['ack_timeout_tau']:g} tau_max or on NACK",
         "e2 escape when the data for t_k are missing at t_k" if escape else
         "no e2 on missing data (earlier method or mutation)"],
        "data within t_k + 2 tau_max delta_max, and the follower escapes meanwhile",
        s, [j, d, tk], neg, t0, margin=None,
        details={"d_L_m": spec.leader_v_max_mps * 2 * tau * max(dm, 1), "lossy": lossy,
                 "channel_max_consecutive_losses": None if math.isinf(run_bound) else run_bound})


# --------------------------------------------------------------------------- O3
def escape_closure_symbolic():
    """sympy: the escape's worst loss of distance C(V_L, V_F, A_F) and its pieces."""
    s, vl, vf, af = sp.symbols("s V_L V_F A_F", positive=True)
    S = 126 * s**5 - 420 * s**6 + 540 * s**7 - 315 * s**8 + 70 * s**9
    Smax = sp.Rational(315, 128)  # max of S' at s = 1/2
    assert sp.simplify(sp.diff(S, s).subs(s, sp.Rational(1, 2)) - Smax) == 0
    T = 2 * vf * Smax / af
    Sigma = sp.integrate(S, (s, 0, s))
    closure = T * ((vl + vf) * s - 2 * vf * Sigma)  # at s = s*, S(s*) = (V_L+V_F)/(2V_F)
    return {"s": s, "V_L": vl, "V_F": vf, "A_F": af, "S": S, "T": T, "Sigma": Sigma,
            "closure_at_s": closure}


def threshold(spec: Spec, net: Network) -> Certificate:
    """e_bar >= C + tracking error: the escape from an event keeps s >= s_bar."""
    z3 = _z3()
    t0 = time.perf_counter()
    sym = escape_closure_symbolic()
    vals = {sym["V_L"]: sp.nsimplify(spec.leader_v_max_mps),
            sym["V_F"]: sp.nsimplify(spec.follower_v_max_mps),
            sym["A_F"]: sp.nsimplify(spec.follower_a_max_mps2)}
    k = (vals[sym["V_L"]] + vals[sym["V_F"]]) / (2 * vals[sym["V_F"]])
    closure = sym["closure_at_s"].subs(vals)
    S = sym["S"]
    # least sufficient e_bar (sympy, numeric root of S(s) = k)
    if k >= 1:
        s_star = sp.Integer(1)
    else:
        s_star = sp.nsolve(S - k, sym["s"], 0.5 + 0.4 * float(k - sp.Rational(1, 2)))
    c_num = float(closure.subs(sym["s"], s_star))
    from ebca.model.vehicle import effective_tracking_error_m  # computed for a quadrotor
    eps = effective_tracking_error_m(spec)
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
    neg = z3.RealVal(str(sp.nsimplify(e_bar))) < to_z3(cl) + z3.RealVal(str(sp.nsimplify(eps)))
    cert = _decide(
        "threshold e_bar is large enough to escape", "threshold",
        [f"v_L,max = {spec.leader_v_max_mps:g} <= v_F,max = {spec.follower_v_max_mps:g} m/s",
         f"escape: C^4 velocity ramp to v_F,max within a_F,max = {spec.follower_a_max_mps2:g} m/s^2",
         f"tracking error <= {eps:g} m", "at an event dist(p_F, P_L) = s_bar + e_bar"],
        "e_bar >= C(v_L, v_F, a_F) + tracking error", solver, [zs], neg, t0,
        margin=e_bar - (c_num + eps), margin_unit="m",
        derivation=f"C = T[(V_L+V_F)s* - 2V_F int_0^s* S], T = {sp.simplify(sym['T'])}, "
                   f"S(s*) = (V_L+V_F)/(2V_F); here C = {c_num:.6f} m, s* = {float(s_star):.6f}",
        details={"closure_m": c_num, "least_sufficient_e_bar_m": c_num + eps,
                 "s_star": float(s_star)})
    if cert.counterexample is not None:
        cert.counterexample.update({"e_bar_m": e_bar, "closure_m": c_num})
    return cert


# --------------------------------------------------------------------------- O4
def feasibility(spec: Spec, net: Network) -> Certificate:
    """Consecutive events are far enough apart for (5): tau_max below the event spacing."""
    z3 = _z3()
    t0 = time.perf_counter()
    p = net.parameters
    vl, vf = spec.leader_v_max_mps, spec.follower_v_max_mps
    tol = spec.deviation_tolerance_m
    spacing = (spec.e_bar_m - tol) / (vl + vf)
    lead = p["send_lead_tau"] * spec.network.tau_max_s if spec.method == "proposed" else 0.0
    gap = z3.Real("t_next_minus_t_c")
    s = z3.Solver()
    s.add(gap >= Q(spacing))
    neg = z3.Or(gap - Q(lead) <= 0, z3.BoolVal(spacing <= 0))
    return _decide(
        "events are spaced and (5) is realisable (no Zeno)", "feasibility",
        ["plan clearance >= s_bar + 2 e_bar (the e1 criterion)",
         f"on-track tolerance {tol:g} m", "|d/dt f_k| <= v_L,max + v_F,max"],
        "t_{k+1} - t_c,k >= (e_bar - tol)/(v_L + v_F) > send lead", s, [gap], neg, t0,
        margin=spacing - lead, margin_unit="s",
        details={"min_event_spacing_s": spacing})


def escape_outruns(spec: Spec, net: Network) -> Certificate:
    """eqn (8): the escape regains d_L = v_L 2 tau_max delta_max (needs v_F > v_L)."""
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
        "the escape regains d_L (eqn 8)", "escape_gain",
        [f"d_L = v_L,max * 2 tau_max * delta_max = {d_l:.4f} m"],
        "after its ramp the escape opens the gap at v_F - v_L > 0", s, [rate], neg, t0,
        margin=vf - vl, margin_unit="m/s",
        details={"d_L_m": d_l, "time_to_regain_d_L_s": t_gain})


def universal_rules(spec: Spec, net: Network) -> Certificate:
    """The method's timing rules hold for every parameter value, not only the spec's.

    With the network's leads (request_lead_tau a1, send_lead_tau a, ack_timeout_tau b)
    and v_L > 0, tau_max >= 0, delta_max >= 0 free: the set grown from the send time
    contains the leader; (4)/(5) data arrive by t_k; after j <= delta_max losses by
    t_k + 2 tau_max delta_max. The timing claims are homogeneous in tau_max (every delay
    is a share u in [0, 1] of it, t_k cancels), so tau_max > 0 scales out and each claim
    becomes linear over the integers and reals, which z3 decides outright; tau_max = 0
    makes them trivial. The set claim scales v_L to 1. Each claim gets its own solver.
    """
    z3 = _z3()
    t0 = time.perf_counter()
    p = net.parameters
    a1, a, b = Q(p["request_lead_tau"]), Q(p["send_lead_tau"]), Q(p["ack_timeout_tau"])
    vx, vy, dt, w = z3.Reals("vx vy dt w")  # velocity / v_L, time since the stamp, delay / v_L
    u1, u2, u3 = z3.Reals("u_request u_reply u_autonomous")
    j, dm = z3.Ints("j delta_max")
    unit = [z3.And(u >= 0, u <= 1) for u in (u1, u2, u3)]
    stamp_ok = p["stamp_at_send"] > 0
    # receipt dating: the set starts a delay w later; |v| (dt + w) <= dt must hold
    lag = 0 if stamp_ok else w
    claims = [
        ("set soundness", [vx * vx + vy * vy <= 1, dt >= 0, w >= 0],
         (vx * vx + vy * vy) * (dt + lag) * (dt + lag) > dt * dt, [vx, vy, dt, w]),
        ("(4) request and reply in time", unit, u1 + u2 > a1, [u1, u2]),
        ("(5) autonomous data in time", unit, u3 > a, [u3]),
        ("resends within 2 tau_max delta_max", unit + [dm >= 0, j >= 0, j <= dm],
         -a + z3.ToReal(j) * b + u3 > 2 * z3.ToReal(dm), [j, dm, u3]),
    ]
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
         "every delay in [0, tau_max]"],
        "set soundness, (4), (5) and loss recovery for all v_L, tau_max, delta_max",
        verdict, "z3", time.perf_counter() - t0, counterexample=cex,
        derivation="homogeneous in tau_max: delays u tau_max, u in [0, 1]; v_L scaled to 1",
        details={"failing_claim": failed} if failed else {})


OBLIGATIONS = (prediction_set_sound, timeliness, loss_recovery, threshold, feasibility,
               escape_outruns)


def separation(parts: list[Certificate]) -> Certificate:
    """s(t) >= s_bar: the composition of the obligations above (proofs/README.md section 4)."""
    need = {"set_soundness", "loss_recovery", "threshold"}
    failing = [c for c in parts if c.obligation in need and not c.holds]
    late = [c for c in parts if c.obligation == "timeliness" and not c.holds]
    verdict = "refuted" if failing else "proved"
    cex = failing[0].counterexample if failing else None
    return Certificate(
        "separation", "s(t) >= s_bar at all times (eqn 1)",
        ["set_soundness", "loss_recovery", "threshold",
         "timeliness (or, if late, the e2 escape at t_k)"],
        "between events f_k > 0 keeps the leader >= s_bar + e_bar away; at events fresh data "
        "or the escape", verdict, "composition", sum(c.time_s for c in parts),
        margin=None if failing else min((c.margin for c in parts if c.obligation == "threshold"),
                                        default=None),
        margin_unit="m", counterexample=cex,
        details={"failing": [c.obligation for c in failing],
                 "late_data_handled_by_escape": bool(late) and not failing})


def discharge_all(spec: Spec, net: Network) -> list[Certificate]:
    """Every obligation for the spec's numbers, and, for the proposed method (whose rules
    are meant to hold on any network), its timing rules for all parameter values."""
    parts = [ob(spec, net) for ob in OBLIGATIONS]
    if spec.method == "proposed":
        parts.append(universal_rules(spec, net))
    return parts + [separation(parts)]
