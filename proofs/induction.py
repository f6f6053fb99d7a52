"""The premises of the separation argument (proofs/README.md section 4), each its own
obligation with its own verdict, read from the automaton's edges and the model's formulas.

Invariant: the follower is on a plan with f_k > 0 until its next event t_k, or escaping
inside the certified cone. Induction step, one premise each:

* set_nesting: at a receipt that keeps the schedule, the new set lies inside the set the
  schedule predicted (so f_k > 0 still holds up to t_k): decided symbolically from the
  prediction set's own radius formula (model/prediction.SpeedBall.radius evaluated on
  sympy symbols) and the e0 guard's data test;
* plan_installed: every edge that takes data or installs a plan outside the escape needs
  d_now > s_bar + e_bar (f_k > 0 at that instant), an evasive plan d_best > s_bar + e_bar,
  and its next event is the first crossing of f_k (a scheduling action, or an urgent edge
  watching f_k);
* event_rule: at t >= t_k the first edge to fire either has the fresh data (e0 with
  t_sample >= t_ck) or escapes with plan_emergency, from dist = s_bar + e_bar;
* escape_lemma: the threshold certificate, V_F >= V_L, every edge into the escape starts a
  certified flee, and a re-aim is certified from the present velocity (C(u0) <= C);
* return_plan: the emergency -> evasive guard has t_free >= lead_request + dt_min and the
  plan's clearance, so the data for its first event can arrive in time.
"""

from __future__ import annotations

import math
import time
from functools import cache

import sympy as sp
from ebca.model.automaton import Network, sym
from ebca.model.spec import Spec

from .obligations import Certificate, _escape_on_missing_data, _from_findings
from .rules_read import (
    ESCAPE,
    Finding,
    armed_locations,
    decide_implied,
    edge_name,
    first_enabled,
    follower_and_leader,
    implied,
    reset_terms,
    scheduling_edges,
    spec_env,
)


def _implies(what: str, premise, claim, env, cex: dict) -> Finding:
    """A Finding for premise => claim: holds, refuted (with `cex` as the hint), or unknown."""
    res = decide_implied(premise, claim, env)
    if res is None:
        return Finding(False, f"{what}: z3 could not decide", unknown=True)
    return Finding(res, what + ("" if res else " fails"), None if res else cex)


def _for_all(what: str, premises: list, claim, note: str = "", nonlinear: bool = False) -> Finding:
    """A Finding for: for all reals (>= 0 or > 0 where a symbol says so), premises => claim
    (sympy relations, decided by z3): holds,
    refuted with the z3 model as the counterexample, vacuous premises or unknown reported as
    unknown. nonlinear: decide by nlsat alone (complete for polynomial real arithmetic; z3's
    default solver answered "unknown" on some such queries depending on its state)."""
    import z3

    from .z3expr import to_z3

    env: dict = {}
    prem = [to_z3(p, env) for p in premises]
    goal = to_z3(claim, env)
    names = {x for e in (*premises, claim) for x in sp.sympify(e).free_symbols}
    for x in sorted(names, key=str):  # the symbols' own assumptions (sympy folds `x >= 0` to True)
        if x.is_nonnegative and x.name in env:
            prem.append(env[x.name] > 0 if x.is_positive else env[x.name] >= 0)
    s = z3.Then("simplify", "elim-term-ite", "qfnra-nlsat").solver() if nonlinear else z3.Solver()
    s.set("timeout", 10_000)
    s.add(*prem)
    alone = s.check()
    if alone == z3.unsat:
        return Finding(False, f"{what}: premises unsatisfiable (vacuous){note}", unknown=True)
    s.add(z3.Not(goal))
    res = s.check()
    if res == z3.unsat and alone == z3.sat:
        return Finding(True, what + note)
    if res == z3.sat:
        m = s.model()
        cex = {str(d): float(m[d].as_fraction()) for d in m.decls() if z3.is_rational_value(m[d])}
        return Finding(False, f"{what} fails{note}", cex)
    return Finding(False, f"{what}: z3 could not decide{note}", unknown=True)


def _exact(expr):
    """A model formula evaluated on symbols, its float constants made exact rationals."""
    return sp.nsimplify(sp.sympify(expr), rational=True)


__all__ = ["set_nesting", "plan_installed", "event_rule", "escape_lemma", "return_plan", "INDUCTION",
           "event_search_sound"]

s_bar, e_bar, d_now = sym("s_bar"), sym("e_bar"), sym("d_now")
CLEAR = d_now > s_bar + e_bar
_PLAN_ACTIONS = ("plan_evasive", "plan_return", "plan_relax")  # every action that installs a non-escape plan


def _radius_formula():
    """The prediction set's radius r(t) = SpeedBall.radius, evaluated on symbols with t >= t_s
    (the model's own code, not a copy): returns (r as a sympy expression, its symbols)."""
    from ebca.model.prediction import SpeedBall

    V, r0, ts = sp.Symbol("V", nonnegative=True), sp.Symbol("r0", nonnegative=True), sp.Symbol("t_s")
    age = sp.Symbol("age", nonnegative=True)

    def radius(centre_time, v, rad0, t_minus_centre):
        ball = SpeedBall(centre_m=None, sample_time_s=centre_time, v_max_mps=v, radius0_m=rad0)
        out = ball.radius(centre_time + t_minus_centre)
        return sp.sympify(out.item() if hasattr(out, "item") else out)

    return radius, (V, r0, ts, age)


class _TimeProbe:
    """A leader plan whose position at time x is x itself: a set built from it names, as
    its centre, the time at which the plan was sampled."""

    def position(self, t):
        return t


def _nesting_finding() -> Finding:
    """Ball inclusion for the sets the model builds, read from its own code on symbols: the
    schedule's set (events.schedule_set: centre time, sample time, radius0), the on-track
    test (rules.on_track), the new set's radius (SpeedBall.radius from the stamp t_s)."""
    from ebca.model.events import schedule_set
    from ebca.model.rules import on_track

    radius, (V, _, _, age) = _radius_formula()
    tol, lag = sp.Symbol("tol", nonnegative=True), sp.Symbol("lag", nonnegative=True)  # lag = t_s - t_ck
    lead, dev = sp.Symbol("lead", nonnegative=True), sp.Symbol("dev", nonnegative=True)
    t_ck = sp.Symbol("t_ck")
    t_k, t_s = t_ck + lead, t_ck + lag  # event after its send time; data sent at t_s >= t_ck
    t = t_s + age  # every time the new set is used (t >= t_s)
    pred = schedule_set(_TimeProbe(), t_ck, t_k, V, tol)
    centre_time, sample = sp.sympify(pred.centre_m), sp.sympify(pred.sample_time_s)
    r_pred = radius(sample, sp.sympify(pred.v_max_mps), sp.sympify(pred.radius0_m), sp.Max(t - sample, 0))
    r_new = radius(t_s, V, 0, age)
    gap = sp.Symbol("gap", nonnegative=True)  # |p_s - w_L(centre_time)|
    accepted = sp.sympify(on_track(dev, tol))  # dev = |p_s - w_L(t_s)|: the sample is kept
    # |p_s - w_L(c)| <= |p_s - w_L(t_s)| + |w_L(t_s) - w_L(c)| <= dev + V |t_s - c|
    prem = [V >= 0, accepted, sp.Le(gap, dev + V * sp.Max(t_s - centre_time, centre_time - t_s))]
    formula = (f"predicted: centre w_L({centre_time}), r_pred = {r_pred}; new: r_new = {r_new}; "
               f"on track: {accepted}")
    return _for_all("ball inclusion gap + r_new(t) <= r_pred(t) for all V_L, tol, t >= t_s",
                    prem, sp.Le(gap + r_new, r_pred), f" ({formula})")


def set_nesting(spec: Spec, net: Network) -> Certificate:
    """At t_k with data sent at t_s >= t_c,k and on track (|p_s - w_L(t_s)| <= tol), the new
    set B(p_s, r(t; t_s, 0)) lies in the predicted B(w_L(t_c,k), r(t; t_c,k, tol)) for all
    t >= t_s: ball inclusion |p_s - w_L(t_c,k)| + r_new(t) <= r_pred(t), with
    |p_s - w_L(t_c,k)| <= tol + V_L (t_s - t_c,k) (the plan moves at <= V_L). The predicted
    set is events.schedule_set and the on-track test rules.on_track, both evaluated on
    symbols (_nesting_finding)."""
    t0 = time.perf_counter()
    follower, _ = follower_and_leader(net)
    env = spec_env(spec)
    keeps = [e for e in follower.edges if e.trigger is None and "advance_event" in e.actions
             and e.target != ESCAPE]
    findings = []
    for e in keeps:
        findings.append(_implies(f"{edge_name(follower, e)}: guard => t_sample >= t_ck (data no "
                                 "older than the planned sample)", e.guard,
                                 sym("t_sample") >= sym("t_ck"), env, {"t_sample": -1.0, "t_ck": 0.0}))
    tracking_data = [e for e in follower.edges if e.trigger == "?data" and e.target != ESCAPE]
    if keeps:
        for e in tracking_data:
            ok = any(a in ("schedule", "schedule_if_changed") for a in e.actions)
            findings.append(Finding(ok, f"{edge_name(follower, e)}: off-track data reschedule"
                                    + ("" if ok else " missing (the old schedule is kept)"),
                                    None if ok else {"changed": 1.0}))
    findings.append(_nesting_finding())
    cert = _from_findings(
        "the new set lies inside the predicted one at each receipt", "set_nesting",
        ["prediction set radius from model/prediction.SpeedBall.radius; the schedule's sets "
         "from model/events.schedule_set (centre, sample time, radius0), on symbols",
         "a sample counts as on track iff model/rules.on_track (on symbols; else changed: reschedule)",
         "the communicated plan moves at <= v_L,max (leader_speed)"],
        "t_s >= t_c,k and on track => B(p_s, r_new(t)) inside B(w_L(t_c,k), r_pred(t)) for t >= t_s",
        findings, t0)
    if not keeps:
        cert.details["note"] = "no edge keeps a predicted schedule across a receipt (nothing to nest)"
    return cert


def event_search_sound(spec: Spec, net: Network) -> Certificate:
    """The certified search for t_k (eqn 3) skips a cell only where f_k cannot reach zero:
    its Lipschitz constant L (events.event_lipschitz_mps, the simulator's and the
    schedule's) must bound |d/dt f_k| <= V_F + dr/dt, dr/dt the set's growth rate
    (SpeedBall.radius differentiated), for all V_F, V_L >= 0; and the simulator's event
    threshold (World.threshold_m) must be >= s_bar + e_bar (the escape lemma starts there)."""
    from types import SimpleNamespace

    from ebca.model.events import event_lipschitz_mps
    from ebca.model.prediction import SpeedBall
    from ebca.model.rules import World

    t0 = time.perf_counter()
    radius, (V, r0, ts, age) = _radius_formula()
    vf, horizon = sp.Symbol("V_F", nonnegative=True), sp.Symbol("t_until", nonnegative=True)
    growth = sp.diff(radius(ts, V, r0, age), age)  # d/dt r(t) for t > t_s
    ball = SpeedBall(centre_m=None, sample_time_s=ts, v_max_mps=V, radius0_m=r0)
    lip = _exact(event_lipschitz_mps(vf, ball, ts + horizon))
    findings = [_for_all("search Lipschitz bound L >= V_F + dr/dt", [V >= 0, vf >= 0],
                         sp.Ge(lip, vf + sp.Max(growth, -growth)),
                         f" (L = {lip}, dr/dt = {growth})")]
    sb, eb = sp.Symbol("s_bar", nonnegative=True), sp.Symbol("e_bar", nonnegative=True)
    thr = _exact(World.threshold_m(SimpleNamespace(spec=SimpleNamespace(s_bar_m=sb, e_bar_m=eb))))
    findings.append(_for_all("simulator's event threshold >= s_bar + e_bar", [], sp.Ge(thr, sb + eb),
                             f" (threshold_m = {thr})"))
    return _from_findings(
        "the event search finds the first crossing of f_k", "event_search_sound",
        ["a cell [a, b] with f(a) + f(b) > L (b - a) holds no zero if |f'| <= L (model/events.py)",
         "the plan moves at <= v_F,max; the set's radius is SpeedBall.radius",
         "f_k = dist(w_F, P_L) - World.threshold_m"],
        "L = event_lipschitz_mps >= V_F + dr/dt for all V_F, V_L >= 0; threshold_m >= s_bar + e_bar",
        findings, t0)


def plan_installed(spec: Spec, net: Network) -> Certificate:
    """f_k > 0 when data are taken or a plan is installed, and until the next event."""
    t0 = time.perf_counter()
    follower, _ = follower_and_leader(net)
    env = spec_env(spec)
    findings = []
    for e in follower.edges:
        if e.target == ESCAPE:
            continue
        installs = any(a in _PLAN_ACTIONS for a in e.actions)
        if e.trigger == "?data" or installs:
            findings.append(_implies(f"{edge_name(follower, e)}: guard => d_now > s_bar + e_bar",
                                     e.guard, CLEAR, env, {"d_now": 0.0}))
        if installs:
            findings.append(_implies(f"{edge_name(follower, e)}: guard => d_best > s_bar + e_bar",
                                     e.guard, sym("d_best") > s_bar + e_bar, env, {"d_best": 0.0}))
            watched = any(a in ("schedule", "schedule_if_changed") for a in e.actions) or any(
                x.trigger is None and "f_k" in {s.name for s in x.guard.free_symbols}
                for x in follower.edges_from(e.target))
            findings.append(Finding(watched, f"{edge_name(follower, e)}: next event = first crossing of "
                                    "f_k (" + ("scheduled or watched" if watched else "neither scheduled "
                                                                                      "nor watched") + ")",
                                    None if watched else {"f_k": -1.0}))
    return _from_findings(
        "f_k > 0 when a plan is installed and until its next event", "plan_installed",
        ["f_k = dist(w_F, P_L) - (s_bar + e_bar); the plan starts at the follower's position",
         "the schedule's t_k is the first crossing of f_k (model/events.py, certified cells)"],
        "every non-escape edge taking data or installing a plan: guard => d_now > s_bar + e_bar "
        "(and d_best > s_bar + e_bar for a plan), next event scheduled or watched", findings, t0,
        missing_if_empty="no edge takes data outside the escape")


def event_rule(spec: Spec, net: Network) -> Certificate:
    """At t_k fresh data are there (e0 with t_sample >= t_ck), or e2 escapes."""
    t0 = time.perf_counter()
    follower, _ = follower_and_leader(net)
    env = spec_env(spec)
    armed = armed_locations(follower)
    findings = []
    if armed:
        def good(e):
            return (e.target == ESCAPE and "plan_emergency" in e.actions) or (
                "advance_event" in e.actions and implied(e.guard, sym("t_sample") >= sym("t_ck"), env))

        findings += [first_enabled(follower, loc, None, sym("t") >= sym("t_k"), good, env,
                                   "at t_k: fresh data or e2") for loc in armed]
        findings += _escape_on_missing_data(spec, net)
    else:
        net_spec = spec.network
        lossy = net_spec.delta_max > 0 or net_spec.loss_probability > 0 or bool(net_spec.losses) or \
            (net_spec.radio is not None and net_spec.radio.p_good_to_bad > 0)
        instant = not lossy and spec.network.worst_delay_s() == 0.0
        findings.append(Finding(instant, "no schedule: data are assumed at hand at each event, "
                                + ("true here (no delay, no loss)" if instant else
                                   "false here (delays or losses), and no e2 on missing data"),
                                None if instant else {"delay_s": spec.network.worst_delay_s()}))
    return _from_findings(
        "at t_k fresh data are there or e2 escapes", "event_rule",
        ["t_k is a crossing: dist(p_F, P_L) = s_bar + e_bar at t_k (the escape lemma's premise)"],
        "in every location with a schedule: t >= t_k => the first edge to fire is e0 with "
        "t_sample >= t_ck, or escapes with plan_emergency; t_sample < t_ck => it escapes",
        findings, t0)


def _true_closure_m(vl: float, vf: float, af: float, u0: float) -> float:
    """The ramp's loss of distance from the closed form (obligations.escape_closure_symbolic:
    the flee's own smoothstep S and the ramp time plan_emergency flies), from speed u0 along
    the flee direction: T [(V_L - u0) s* - (V_F - u0) Sigma(s*)], S(s*) = (V_L - u0)/(V_F - u0).
    s* by bisection on the increasing S (np.roots lost the root near s = 1, where S - 1 has a
    five-fold zero, and crashed for V_L just below V_F)."""
    from ebca.model.planner import flee_ramp_time_s

    S, Sigma = _smooth_polys()
    if u0 >= vl:
        return 0.0
    k = min((vl - u0) / (vf - u0), 1.0) if vf > u0 else 1.0
    if k >= 1.0:
        s_star = 1.0
    else:
        lo, hi = 0.0, 1.0
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            if mid in (lo, hi):
                break
            lo, hi = (mid, hi) if S(mid) < k else (lo, mid)
        s_star = 0.5 * (lo + hi)
    T = flee_ramp_time_s(vf, af)  # (the function escape_closure_symbolic's T reads on symbols)
    return T * ((vl - u0) * s_star - (vf - u0) * Sigma(s_star))


@cache
def _smooth_polys():
    """escape_closure_symbolic's S and Sigma as float polynomials (exact integer-ratio
    coefficients; no spec number, so cached)."""
    from numpy.polynomial import Polynomial

    from .obligations import escape_closure_symbolic

    sy = escape_closure_symbolic()
    return tuple(Polynomial([float(c) for c in reversed(sp.Poly(sy[n], sy["s"]).all_coeffs())])
                 for n in ("S", "Sigma"))


def _escape_rules_read(spec: Spec) -> list[Finding]:
    """The planner's escape numbers, read from its own functions: the ramp it flies is
    flyable (flee_ramp_time_s on symbols >= 2 V_F S'max / A_F: a velocity change of up to
    2 V_F along the smoothstep S), the closure its certificate uses (escape_closure_m) is
    no smaller than the closed form's for the ramp flown, and its certificate test
    (escape_certified on symbols) implies the lemma's (p_F - p_L).d - C >= s_bar for every
    leader in the set."""
    out = [_ramp_flyable_finding()]
    vl, vf, af = spec.leader_v_max_mps, spec.follower_v_max_mps, spec.follower_a_max_mps2
    if vf >= vl and vf > 0 and af > 0:
        out.append(_closure_certified_finding(spec))
    out.append(_certificate_finding())
    return out


def _closure_certified_finding(spec: Spec) -> Finding:
    """The planner's closure is >= the root form's C(u0) for every u0 (escape_box.closure_formula
    decided by z3 at the spec's numbers, with the bracket facts for the model's S): exact, not
    sampled. (_closure_grid_finding, the old sampled twin, stays for the tests.)"""
    from .box_z3 import decide_formula
    from .escape_box import bracket_findings, closure_formula, wiring_finding

    v = decide_formula(closure_formula(spec), spec, {})
    facts = bracket_findings() + [wiring_finding(spec.leader_v_max_mps, spec.follower_v_max_mps,
                                                 spec.follower_a_max_mps2)]
    bad = [f for f in facts if not f.ok]
    ok = v.holds and not bad
    what = ("escape_closure_m(u0) >= the closed form's C(u0) for every u0 in [-V_F, V_F] (z3: "
            "closure_upper_bound on symbols over every exact bracket; the bracket facts; its wiring "
            "to the ramp flown in exact arithmetic on 9 u0) "
            + ("proved" if ok else f"fails: {v.verdict}; " + "; ".join(f.what for f in bad)))
    return Finding(ok, what, None if ok else {"closure_certified": 0.0},
                   unknown=not ok and (v.verdict == "unknown" or any(f.unknown for f in bad)))


def _ramp_flyable_finding() -> Finding:
    """flee_ramp_time_s on symbols: T A_F >= 2 V_F S'max for all V_F, A_F > 0 (no spec number:
    the same verdict on every parameter box)."""
    from .obligations import _ramp_time_symbolic, escape_closure_symbolic

    sy = escape_closure_symbolic()
    V, A, s_ = sp.Symbol("V_F", positive=True), sp.Symbol("A_F", positive=True), sy["s"]
    s_max = sp.diff(sy["S"], s_).subs(s_, sp.Rational(1, 2))
    T = _ramp_time_symbolic(V, A)
    return _for_all("flee ramp flyable: flee_ramp_time_s(V_F, A_F) * A_F >= 2 V_F S'max",
                    [V > 0, A > 0], sp.Ge(sp.expand(T * A), 2 * V * s_max), f" (T = {T})")


def _closure_grid_finding(vl: float, vf: float, af: float, points: int = 9) -> Finding:
    """planner.escape_closure_m(u0) >= the closed form's C(u0) on `points` u0 of [-V_F, V_F]
    (the planner's closure is a root-finder: numeric)."""
    from ebca.model.planner import escape_closure_m

    worst, at = 0.0, None
    for u0 in [-vf + 2 * vf * i / (points - 1) for i in range(points)]:
        model_c = escape_closure_m(vl, vf, af, None if u0 == -vf else u0)
        short = _true_closure_m(vl, vf, af, u0) - model_c
        if short > worst:
            worst, at = short, u0
    ok = bool(worst <= 1e-9 * max(1.0, vf * vf / af))
    return Finding(ok, "escape_closure_m(u0) >= the closed form's C(u0) for the ramp flown "
                   f"(u0 on {points} points of [-V_F, V_F]; largest shortfall {worst:.3g} m)",
                   None if ok else {"u0_mps": at, "closure_shortfall_m": worst})


def _certificate_finding() -> Finding:
    """planner.escape_certified on symbols implies the lemma's claim for every leader in the
    set, for all x, s_bar, r, C, q >= 0 (no spec number)."""
    from ebca.model.planner import escape_certified

    x, sb, r, c, q = (sp.Symbol(n, nonnegative=True) for n in ("proj", "s_bar", "r", "C", "q"))
    cert = sp.sympify(escape_certified(x, sb, r, c))
    # a leader in the set is at c + q u, |u| = 1, q <= r: (p_F - p_L).d >= (p_F - c).d - q
    return _for_all("escape_certified => (p_F - p_L).d - C >= s_bar for every leader in the set",
                    [cert, sp.Le(q, r)], sp.Ge(x - q - c, sb), f" (certificate: {cert})")


def _reaim_rule_read(spec: Spec) -> Finding:
    """The re-aim action itself (rules.a_replan_emergency), run on a world built by
    rules.build_world for the spec: fresh data whose set certifies no direction (centred on
    the follower) must leave the running escape in place; a set that certifies one re-aims."""
    import numpy as np
    from ebca.model.leader import leader_from_spec
    from ebca.model.prediction import SpeedBall
    from ebca.model.rules import a_replan_emergency, build_world

    w = build_world(spec, None, lambda follower_at: leader_from_spec(spec, follower_at))
    f, t = w.follower, 0.0
    p0 = f.plan.trajectory.position(t)
    f.set_pset(t, SpeedBall(np.asarray(p0, dtype=float), t, spec.leader_v_max_mps))
    f.last_changed = True
    before = f.plan
    a_replan_emergency(w, t)
    kept = f.plan is before
    far = np.asarray(p0, dtype=float) - np.array([10.0 * (spec.s_bar_m + spec.e_bar_m) + 100.0, 0.0, 0.0])
    f.set_pset(t, SpeedBall(far, t, spec.leader_v_max_mps))
    a_replan_emergency(w, t)
    reaimed = f.plan is not before and f.plan.kind == "emergency" and f.plan.feasible
    # (never re-aiming is safe, only the certified re-aim is checked; `reaimed` says the
    # world was one where the action does install a plan, so `kept` is not vacuous)
    return Finding(kept, "rules.a_replan_emergency: " + (
        "keeps the running escape when the fresh set certifies no direction" if kept else
        "re-aims to a direction the fresh set does not certify") + (
        ", re-aims when it certifies one" if reaimed else ", and never re-aims (the check saw no install)"),
        None if kept else {"uncertified_reaim_installed": 1.0})


def _escape_entry_findings(follower) -> list[Finding]:
    """Every edge into the escape starts the certified flee; a self-loop only keeps or re-aims
    it (read from the automaton: no spec number)."""
    findings = []
    for e in follower.edges:
        if e.target != ESCAPE:
            continue
        if e.source != ESCAPE:
            ok = "plan_emergency" in e.actions
            findings.append(Finding(ok, f"{edge_name(follower, e)}: starts the certified flee"
                                    + ("" if ok else " missing (plan_emergency)"), None if ok else {}))
        else:
            bad = [a for a in e.actions if a.startswith("plan_")]
            findings.append(Finding(not bad, f"{edge_name(follower, e)}: "
                                    + ("keeps or re-aims the flee (replan_emergency: certified from "
                                       "the present velocity)" if not bad else
                                       f"restarts the flee without the re-aim rule ({', '.join(bad)})"),
                                    None if not bad else {}))
    return findings


def escape_lemma(spec: Spec, net: Network, threshold_cert: Certificate | None) -> Certificate:
    """The escape keeps s >= s_bar: ē >= C + ε (the threshold certificate), V_F >= V_L, every
    edge into the escape flies a certified flee, a re-aim is certified from its present
    velocity, and the re-aim closure C(u0) of the planner never exceeds C."""
    t0 = time.perf_counter()
    follower, _ = follower_and_leader(net)
    findings = []
    if threshold_cert is None:
        findings.append(Finding(False, "no threshold certificate", {}))
    else:
        ok = threshold_cert.holds
        findings.append(Finding(ok, f"threshold: {threshold_cert.verdict}", threshold_cert.counterexample,
                                unknown=threshold_cert.verdict in ("unknown",)))
    vl, vf, af = spec.leader_v_max_mps, spec.follower_v_max_mps, spec.follower_a_max_mps2
    findings.append(Finding(vf >= vl, f"V_F = {vf:g} >= V_L = {vl:g} m/s", None if vf >= vl else
                            {"v_F_max": vf, "v_L_max": vl}))
    findings += _escape_entry_findings(follower)
    if vf >= vl and vf > 0 and af > 0:
        from ebca.model.planner import escape_closure_m

        c_full = escape_closure_m(vl, vf, af)
        worst = max(escape_closure_m(vl, vf, af, u0) for u0 in [-vf + 2 * vf * i / 40 for i in range(41)])
        ok = worst <= c_full * (1 + 1e-12) + 1e-15 and math.isfinite(worst)
        findings.append(Finding(ok, f"re-aim closure C(u0) <= C = {c_full:.6g} m on u0 in [-V_F, V_F] "
                                f"(max {worst:.6g} m, 41 points)",
                                None if ok else {"closure_reaim_m": worst}))
    findings += _escape_rules_read(spec)
    if any("replan_emergency" in e.actions for e in follower.edges):
        findings.append(_reaim_rule_read(spec))
    cert = _from_findings(
        "the escape keeps s >= s_bar (lemma of section 3)", "escape_lemma",
        ["threshold: e_bar >= C + tracking error (its own certificate)",
         "re-aim accepted only if the fresh set certifies it with C(u0) (model/rules.a_replan_emergency)"],
        "threshold holds, V_F >= V_L, every entry to the escape flies plan_emergency, re-aims certified",
        findings, t0)
    return cert


def return_plan(spec: Spec, net: Network) -> Certificate:
    """emergency -> tracking: guard => t_free >= lead_request + dt_min, d_now and d_best clear."""
    t0 = time.perf_counter()
    follower, _ = follower_and_leader(net)
    env = spec_env(spec)
    leads = [x for _, x in reset_terms(follower, "lead_request", scheduling_edges(follower))]
    findings = []
    for e in follower.edges_from(ESCAPE):
        if e.target == ESCAPE:
            continue
        own = [x for v, x in e.resets if v == "lead_request"] or leads or [sp.Integer(0)]
        need = sp.And(*[sym("t_free") >= x + sym("dt_min") for x in own])
        for what, claim in (("t_free >= lead_request + dt_min", need), ("d_now > s_bar + e_bar", CLEAR),
                            ("d_best > s_bar + e_bar", sym("d_best") > s_bar + e_bar)):
            findings.append(_implies(f"{edge_name(follower, e)}: guard => {what} (lead_request := "
                                     f"{' | '.join(map(str, own))})", e.guard, claim, env,
                                     {"t_free": float(env["dt_min"])}))
    return _from_findings(
        "a return plan leaves time for its first data", "return_plan",
        ["lead_request read from the scheduling edges' resets (eqn 4)"],
        "every edge leaving the escape: guard => t_free >= lead_request + dt_min, d_now and d_best "
        "> s_bar + e_bar", findings, t0, missing_if_empty=None)


INDUCTION = (set_nesting, plan_installed, event_rule, return_plan, event_search_sound)
