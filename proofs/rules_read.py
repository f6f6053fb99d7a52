"""Read the method's rules out of the automaton: locate the edges an obligation relies on and
decide, with z3 on their own sympy guards, whether they do what the obligation needs.

The obligations never read a parameter table: delete an edge, weaken a guard or change a
reset, and the facts found here change (DESIGN.md, "delete a rule, lose the verdict").
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass
from typing import Any

import sympy as sp
from ebca.model.automaton import Automaton, Edge, sym
from ebca.model.protocol import FOLLOWER, LEADER, SCHEDULING_ACTIONS
from ebca.model.spec import Spec

from .z3expr import to_z3

__all__ = ["ESCAPE", "Finding", "spec_env", "over_box", "GUARD_CONSTANTS", "edge_name", "armed_locations",
           "first_enabled", "implied", "decide_implied", "reset_terms", "period_terms", "HARMLESS_ACTIONS"]

ESCAPE = "emergency"  # the follower's escape location (flow: full-speed flight from the set)
# Actions that change neither the location nor t_k, t_ck, t_sample: an edge made of only these
# may fire before an escape edge without disabling it (urgent semantics re-evaluates).
HARMLESS_ACTIONS = frozenset({"send_request", "resend_request", "send_check", "poll", "nack", "acknowledge"})
_EVENT_VARS = frozenset({"t_k", "t_ck", "t_sample"})


@dataclass(frozen=True)
class Finding:
    """The result of one check on the automaton: ok, or a z3 model / a missing edge."""

    ok: bool
    what: str
    counterexample: dict[str, float] | None = None
    unknown: bool = False


# The spec's constants that guards name, and whether each is an integer.
GUARD_CONSTANTS = {"s_bar": False, "e_bar": False, "tau_max": False, "dt_min": False, "delta_max": True}
_BOX: ContextVar[dict[str, tuple[float, float]] | None] = ContextVar("rules_read_box", default=None)


@contextmanager
def over_box(bounds: dict[str, tuple[float, float]]) -> Iterator[None]:
    """Within this block spec_env gives each named guard constant (s_bar, e_bar, tau_max,
    dt_min, delta_max) as a z3 term ranging exactly over [lo, hi] instead of the spec's
    number: every obligation that reads guards through spec_env then decides its claim for
    all values in the box (proofs/README.md 15). The term is the clamp
    If(x < lo, lo, If(x > hi, hi, x)) of a free real x: its values are the whole closed
    interval, so no solver needs the bounds as separate constraints."""
    unknown = sorted(set(bounds) - set(GUARD_CONSTANTS))
    if unknown:
        raise ValueError(f"not a guard constant: {', '.join(unknown)} (known: {', '.join(GUARD_CONSTANTS)})")
    token = _BOX.set(dict(bounds))
    try:
        yield
    finally:
        _BOX.reset(token)


def _box_term(name: str, lo: float, hi: float) -> Any:
    import z3

    from .z3expr import exact_real

    lo_z, hi_z = exact_real(lo), exact_real(hi)
    if GUARD_CONSTANTS[name]:
        x = z3.ToReal(z3.Int(f"{name}__box"))
    else:
        x = z3.Real(f"{name}__box")
    return z3.If(x < lo_z, lo_z, z3.If(x > hi_z, hi_z, x))


def spec_env(spec: Spec) -> dict[str, Any]:
    """The spec's constants that guards name (everything else is a free z3 real); inside
    `over_box`, the boxed ones are z3 terms over their interval."""
    env: dict[str, Any] = {"s_bar": spec.s_bar_m, "e_bar": spec.e_bar_m, "tau_max": spec.network.tau_max_s,
                           "dt_min": spec.min_event_spacing_s, "delta_max": float(spec.network.delta_max)}
    for name, (lo, hi) in (_BOX.get() or {}).items():
        env[name] = _box_term(name, lo, hi)
    return env


def edge_name(a: Automaton, e: Edge) -> str:
    trig = f" {e.trigger}" if e.trigger else ""
    return f"{a.name}.{e.source}->{e.target} [{e.label}{trig}, priority {e.priority}]"


def armed_locations(follower: Automaton) -> tuple[str, ...]:
    """Follower locations where a schedule of events can be in force: entered by an edge
    that computes one, and every location reached from there without escaping."""
    armed = {e.target for e in follower.edges
             if any(a in ("schedule", "schedule_if_changed") for a in e.actions) and e.target != ESCAPE}
    grew = True
    while grew:
        grew = False
        for e in follower.edges:
            if e.source in armed and e.target != ESCAPE and e.target not in armed:
                armed.add(e.target)
                grew = True
    return tuple(loc.name for loc in follower.locations if loc.name in armed)


def _model(z3, solver, env: dict[str, Any]) -> dict[str, float]:
    m = solver.model()
    out = {}
    for name, v in env.items():
        if isinstance(v, int | float):
            continue
        val = m.eval(v, model_completion=True)
        try:
            out[name] = float(val.as_fraction()) if z3.is_rational_value(val) else \
                float(val.approx(12).as_fraction())
        except Exception:  # a boolean or an uninterpreted value: leave it out
            continue
    return out


def _harmless(e: Edge, loc: str) -> bool:
    return (e.target == loc and set(e.actions) <= HARMLESS_ACTIONS
            and not any(v in _EVENT_VARS for v, _ in e.resets))


def first_enabled(a: Automaton, loc: str, trigger: str | None, premise: sp.Basic,
                  good: Callable[[Edge], bool], env: dict[str, Any], what: str,
                  timeout_ms: int = 20_000) -> Finding:
    """Whenever `premise` holds in `loc`, the first edge to fire (lowest priority number
    among the enabled ones with this trigger; edges that cannot disable it skipped) is good.
    Refuted with z3 numbers where none fires or a bad one fires first."""
    import z3

    env = dict(env)
    edges = sorted((e for e in a.edges_from(loc) if e.trigger == trigger
                    and not (trigger is None and _harmless(e, loc))), key=lambda e: e.priority)
    guards = [to_z3(e.guard, env) for e in edges]
    fires_good = []
    for i, e in enumerate(edges):
        if good(e):
            fires_good.append(z3.And(guards[i], *[z3.Not(g) for g in guards[:i]]))
    s = z3.Solver()
    s.set("timeout", timeout_ms)
    s.add(to_z3(premise, env), z3.Not(z3.Or(*fires_good)) if fires_good else z3.BoolVal(True))
    res = s.check()
    if res == z3.unsat:
        names = [edge_name(a, e) for e in edges if good(e)]
        return Finding(True, f"{what}: {a.name}.{loc} -> " + "; ".join(names))
    if res == z3.sat:
        cex = _model(z3, s, env)
        fired = next((e for e, g in zip(edges, guards, strict=True)
                      if z3.is_true(s.model().eval(g, model_completion=True))), None)
        how = "no edge fires" if fired is None else f"{edge_name(a, fired)} fires first"
        return Finding(False, f"{what}: in {a.name}.{loc} {how}", cex)
    return Finding(False, f"{what}: z3 could not decide in {a.name}.{loc}", unknown=True)


def implied(premise: sp.Basic, guard: sp.Basic, env: dict[str, Any]) -> bool:
    """premise => guard for every value of the free symbols (z3); undecided counts as not."""
    return decide_implied(premise, guard, env) is True


def decide_implied(premise: sp.Basic, guard: sp.Basic, env: dict[str, Any],
                   timeout_ms: int = 20_000) -> bool | None:
    """premise => guard: True (z3 unsat of the negation), False (a model), None (z3 gave up,
    which an obligation must report as unknown, not as refuted)."""
    import z3

    env = dict(env)
    s = z3.Solver()
    s.set("timeout", timeout_ms)
    s.add(to_z3(premise, env), z3.Not(to_z3(guard, env)))
    res = s.check()
    return True if res == z3.unsat else False if res == z3.sat else None


def reset_terms(a: Automaton, var: str, edges: Iterable[Edge] | None = None
                ) -> list[tuple[Edge, sp.Basic]]:
    """(edge, expression) for every edge (of `edges`, default all) that resets `var`."""
    pick = None if edges is None else {id(e) for e in edges}
    return [(e, x) for e, x in a.resets_of(var) if pick is None or id(e) in pick]


def period_terms(a: Automaton, var: str, edges: Iterable[Edge] | None = None
                 ) -> list[tuple[Edge, sp.Basic]]:
    """A timer reset var := t + X, as (edge, X)."""
    t = sym("t")
    return [(e, sp.simplify(x - t)) for e, x in reset_terms(a, var, edges)]


def follower_and_leader(net) -> tuple[Automaton, Automaton]:
    return net.automaton(FOLLOWER), net.automaton(LEADER)


def scheduling_edges(follower: Automaton) -> list[Edge]:
    return [e for e in follower.edges if any(a in SCHEDULING_ACTIONS for a in e.actions)]


def initial_scheduling_edges(follower: Automaton) -> list[Edge]:
    """The scheduling edges that can compute the first schedule of a run: those leaving the
    initial location (the first data are taken there). A later schedule's lead (a return from
    the escape states a longer one) is bounded by its own guard's t_free (return_plan), not by
    the initial distance (initial_timeliness)."""
    return [e for e in scheduling_edges(follower) if e.source == follower.initial]
