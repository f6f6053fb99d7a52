"""Structural obligations generated from every automaton of the network: guard coverage,
determinism (or a stated priority) and invariants at the edges' targets.

They read nothing but the automata's locations, triggers, guards, priorities, resets and
invariants, so every edge of a new automaton is checked without writing a new obligation:

* coverage: in every location, for every message kind it has an edge for, every valuation
  of the domain below enables some edge (no message silently ignored); for locations with
  an invariant, every valuation where time cannot pass any more enables an urgent edge
  (no time-lock);
* determinism: two edges of one location and trigger whose guards overlap have different
  priorities (the lowest fires), or the overlap is reported;
* invariants: after an edge (guard and source invariant true, resets applied) the target's
  invariant holds, or an urgent edge of the target is enabled at once (it is left before
  time passes). Variables an edge's plan action writes are free (rules.py `_install` sets
  t_rejoin for every plan action; the automaton does not state the value).

The domain of valuations that can occur is stated once (DOMAIN): distances are >= 0, flags
are 0 or 1, the spec's constants are its numbers, every time and timer is any real (the
simulator's +-inf are beyond every real: a guard t >= inf is false like t >= a large
number). Decided by z3 over the sympy guards (proofs/z3expr.to_z3).
"""

from __future__ import annotations

import time
from typing import Any

import sympy as sp
from ebca.model.automaton import Automaton, Edge, Network, sym
from ebca.model.spec import Spec

from .obligations import Certificate
from .rules_read import Finding, _model, edge_name, spec_env
from .z3expr import to_z3

__all__ = ["DOMAIN", "guard_coverage", "determinism", "invariants_implied", "STRUCTURAL",
           "uncovered_intervals"]

_FLAGS = ("awaiting", "pending", "has_plan", "changed")
# What can occur, per symbol (symbols not named here are any real).
DOMAIN: dict[str, sp.Basic] = {
    "t": sym("t") >= 0,
    "d_now": sym("d_now") >= 0,
    "dt_replan": sym("dt_replan") >= 0,
    "lead": sym("lead") >= 0,
    "lead_request": sym("lead_request") >= 0,
    "lead_send": sym("lead_send") >= 0,
    **{f: sp.Or(sp.Eq(sym(f), 0), sp.Eq(sym(f), 1)) for f in _FLAGS},
}
DOMAIN_TEXT = ("d_now >= 0; awaiting, pending, has_plan, changed in {0, 1}; t >= 0; dt_replan, "
               "leads >= 0; d_plan, d_best, t_free, f_k and every timer any real; s_bar, e_bar, "
               "tau_max, dt_min, delta_max the spec's numbers")
TIMEOUT_MS = 10_000
_PLAN_ACTION_PREFIXES = ("plan_", "replan_")


def _domain(env: dict[str, Any], names: set[str]) -> list:
    return [to_z3(DOMAIN[n], env) for n in sorted(names) if n in DOMAIN]


def _names(*exprs: sp.Basic) -> set[str]:
    return {s.name for e in exprs for s in sp.sympify(e).free_symbols}


def _solver():
    import z3

    s = z3.Solver()
    s.set("timeout", TIMEOUT_MS)
    return s


def _bound(z3, value) -> tuple[float | None, bool]:
    """(number or None for unbounded, open?) of an Optimize bound such as '3/5 + epsilon'."""
    if z3.is_rational_value(value):
        return float(value.as_fraction()), False
    text = value.sexpr()
    if "oo" in text:
        return None, True
    for arg in value.children():
        if z3.is_rational_value(arg):
            return float(arg.as_fraction()), True
    return None, True


def uncovered_intervals(formula, env: dict[str, Any], names: list[str]) -> dict[str, str]:
    """For each named variable, the hull of its values for which `formula` can hold (the
    other variables free), e.g. 'd_now in (0.6, 1.1]' (z3 Optimize, objectives independent)."""
    import z3

    out = {}
    for name in names:
        if name not in env or isinstance(env[name], int | float):
            continue
        v = env[name]
        opt = z3.Optimize()
        opt.set("timeout", TIMEOUT_MS)
        opt.set(priority="box")
        opt.add(formula)
        lo_h, hi_h = opt.minimize(v), opt.maximize(v)
        if opt.check() != z3.sat:
            continue
        (lo, lo_open), (hi, hi_open) = _bound(z3, opt.lower(lo_h)), _bound(z3, opt.upper(hi_h))
        if lo is None and hi is None:
            continue
        out[name] = (f"{name} in {'(' if lo_open else '['}{'-inf' if lo is None else f'{lo:.6g}'}, "
                     f"{'inf' if hi is None else f'{hi:.6g}'}{')' if hi_open else ']'}")
    return out


def _triggers(a: Automaton) -> list[str]:
    return sorted({e.trigger for e in a.edges if e.trigger is not None})


def _coverage_message(a: Automaton, loc: str, trig: str, base: dict[str, Any]) -> Finding:
    import z3

    edges = [e for e in a.edges_from(loc) if e.trigger == trig]
    env = dict(base)
    guards = [to_z3(e.guard, env) for e in edges]
    inv = to_z3(a.location(loc).invariant, env)
    names = _names(*(e.guard for e in edges), a.location(loc).invariant)
    s = _solver()
    uncovered = z3.And(inv, *_domain(env, names), z3.Not(z3.Or(*guards)))
    s.add(uncovered)
    res = s.check()
    what = f"{a.name}.{loc} {trig}: " + " | ".join(f"[{e.label}] {e.guard}" for e in edges)
    if res == z3.unsat:
        return Finding(True, what + " cover the domain")
    if res == z3.sat:
        cex = _model(z3, s, env)
        spans = uncovered_intervals(uncovered, env, sorted(n for n in names if n in cex))
        span_txt = "; ".join(spans.values())
        return Finding(False, f"{a.name}.{loc}: a {trig} message matches no edge (silently ignored)"
                       + (f" where {span_txt}" if span_txt else ""), cex)
    return Finding(False, f"{a.name}.{loc} {trig}: z3 could not decide coverage", unknown=True)


def _time_lock(a: Automaton, loc: str, base: dict[str, Any]) -> Finding | None:
    """Where the invariant stops time, an urgent edge must be enabled."""
    import z3

    inv = a.location(loc).invariant
    if inv == sp.true:
        return None
    env = dict(base)
    urgent = [e for e in a.edges_from(loc) if e.trigger is None]
    guards = [to_z3(e.guard, env) for e in urgent]
    inv_now = to_z3(inv, env)
    eps = z3.Real("__eps")
    env_later = dict(env)
    env_later["t"] = env["t"] + eps if "t" in env else z3.Real("t") + eps
    inv_later = to_z3(inv, env_later)
    names = _names(inv, *(e.guard for e in urgent))
    s = _solver()
    s.add(inv_now, *_domain(env, names), z3.ForAll([eps], z3.Implies(eps > 0, z3.Not(inv_later))),
          z3.Not(z3.Or(*guards)) if guards else z3.BoolVal(True))
    res = s.check()
    what = f"{a.name}.{loc}: invariant {inv}"
    if res == z3.unsat:
        return Finding(True, what + " ends only where an urgent edge is enabled: "
                       + ", ".join(f"[{e.label}]" for e in urgent))
    if res == z3.sat:
        return Finding(False, what + ": time stops with no edge enabled (time-lock)", _model(z3, s, env))
    return Finding(False, what + ": z3 could not decide", unknown=True)


def _findings_cert(oid: str, title: str, claim: str, findings: list[Finding], t0: float,
                   extra: dict | None = None) -> Certificate:
    bad = [f for f in findings if not f.ok]
    if any(f.unknown for f in bad):
        verdict, cex = "unknown", None
    elif bad:
        verdict, cex = "refuted", bad[0].counterexample
    elif not findings:
        verdict, cex = "vacuous", None
    else:
        verdict, cex = "proved", None
    details = {"rules_read": [f.what for f in findings if f.ok], "failing_rules": [f.what for f in bad]}
    details.update(extra or {})
    return Certificate(oid, title, [f"domain: {DOMAIN_TEXT}"], claim, verdict,
                       "z3 (automaton guards)", time.perf_counter() - t0, counterexample=cex,
                       details=details, kind="safety")


def guard_coverage(spec: Spec, net: Network) -> Certificate:
    """Every message a location handles is handled for every valuation; no time-lock."""
    t0 = time.perf_counter()
    base = spec_env(spec)
    findings, ignored = [], []
    for a in net.automata:
        trigs = _triggers(a)
        for loc in a.locations:
            here = {e.trigger for e in a.edges_from(loc.name) if e.trigger is not None}
            ignored += [f"{a.name}.{loc.name} {t}" for t in trigs if t not in here]
            findings += [_coverage_message(a, loc.name, t, base) for t in sorted(here)]
            lock = _time_lock(a, loc.name, base)
            if lock is not None:
                findings.append(lock)
    return _findings_cert(
        "guard_coverage", "every handled message matches an edge; no time-lock",
        "for every automaton, location and trigger it has edges for: domain => some guard; "
        "invariant at its end => some urgent guard", findings, t0,
        {"not_handled_by_design": ignored})


def _overlaps(a: Automaton, loc: str, trig: str | None, base: dict[str, Any]
              ) -> tuple[list[Finding], list[str]]:
    import z3

    edges = [e for e in a.edges_from(loc) if e.trigger == trig]
    bad, ordered = [], []
    for i, e in enumerate(edges):
        for f in edges[i + 1:]:
            if e.priority != f.priority:  # the stated order decides any overlap: no solver needed
                ordered.append(f"{edge_name(a, e)} and {edge_name(a, f)}: ordered by priority")
                continue
            env = dict(base)
            s = _solver()
            s.add(to_z3(e.guard, env), to_z3(f.guard, env), to_z3(a.location(loc).invariant, env))
            s.add(*_domain(env, _names(e.guard, f.guard)))
            res = s.check()
            if res == z3.unsat:
                continue
            pair = f"{edge_name(a, e)} and {edge_name(a, f)}"
            if res != z3.sat:
                bad.append(Finding(False, f"{pair}: z3 could not decide the overlap", unknown=True))
            else:
                bad.append(Finding(False, f"{pair} are both enabled with the same priority "
                                   "(no stated order)", _model(z3, s, env)))
    return bad, ordered


def determinism(spec: Spec, net: Network) -> Certificate:
    """Overlapping guards of one location and trigger need different priorities."""
    t0 = time.perf_counter()
    base = spec_env(spec)
    findings, ordered = [], []
    for a in net.automata:
        for loc in a.locations:
            for trig in sorted({e.trigger for e in a.edges_from(loc.name)}, key=str):
                bad, ok = _overlaps(a, loc.name, trig, base)
                findings += bad
                ordered += ok
            findings.append(Finding(True, f"{a.name}.{loc.name}: checked"))
    return _findings_cert(
        "determinism", "overlapping edges are ordered by priority",
        "for every two edges of a location and trigger: guards disjoint or priorities differ",
        findings, t0, {"ordered_by_priority": ordered})


def _writes_free(e: Edge) -> bool:
    return any(act.startswith(_PLAN_ACTION_PREFIXES) for act in e.actions)


def _entry(a: Automaton, e: Edge, base: dict[str, Any]) -> Finding:
    import z3

    target = a.location(e.target)
    if target.invariant == sp.true:
        return Finding(True, f"{edge_name(a, e)}: target has no invariant")
    env = dict(base)
    pre = [to_z3(e.guard, env), to_z3(a.location(e.source).invariant, env)]
    post_env = dict(env)
    for var, expr in e.resets:
        post_env[var] = to_z3(expr, env)
    if _writes_free(e):  # a plan action sets t_rejoin (and the plan): its value is free here
        for s_ in target.invariant.free_symbols:
            if s_.name not in dict(e.resets):
                post_env[s_.name] = z3.Real(f"{s_.name}__after")
    inv_after = to_z3(target.invariant, post_env)
    names = _names(e.guard, a.location(e.source).invariant, target.invariant, *(x for _, x in e.resets))
    dom = _domain(env, names)
    s = _solver()
    s.add(*pre, *dom, z3.Not(inv_after))
    res = s.check()
    if res == z3.unsat:
        return Finding(True, f"{edge_name(a, e)}: {target.invariant} holds after the resets")
    if res != z3.sat:
        return Finding(False, f"{edge_name(a, e)}: z3 could not decide", unknown=True)
    urgent = [to_z3(x.guard, post_env) for x in a.edges_from(e.target) if x.trigger is None]
    s2 = _solver()
    s2.add(*pre, *dom, z3.Not(inv_after), z3.Not(z3.Or(*urgent)) if urgent else z3.BoolVal(True))
    res2 = s2.check()
    if res2 == z3.unsat:
        return Finding(True, f"{edge_name(a, e)}: {target.invariant} may fail at entry (free after "
                       "its actions), but then an urgent edge of the target is enabled at once")
    if res2 == z3.sat:
        return Finding(False, f"{edge_name(a, e)}: enters {e.target} with {target.invariant} false and "
                       "no urgent edge enabled", _model(z3, s2, post_env))
    return Finding(False, f"{edge_name(a, e)}: z3 could not decide", unknown=True)


def invariants_implied(spec: Spec, net: Network) -> Certificate:
    """Every edge enters a state its target's invariant allows (or leaves it at once)."""
    t0 = time.perf_counter()
    base = spec_env(spec)
    findings = [_entry(a, e, base) for a in net.automata for e in a.edges]
    return _findings_cert(
        "invariants_implied", "every edge enters its target's invariant",
        "source invariant and guard, resets applied => target invariant (or an urgent edge of "
        "the target enabled)", findings, t0)


STRUCTURAL = (guard_coverage, determinism, invariants_implied)
