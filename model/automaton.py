"""The hybrid-automaton data model: locations, flows, invariants, edges, a network.

Guards and invariants are sympy expressions over named symbols, so the prover can
read them and the simulator can compile them (lambdify). Resets are explicit
assignments (sympy expressions) plus named actions whose implementations live in
model/rules.py; the automaton lists them by name, so what an edge does is data.
Objects are frozen and reject unknown attributes, so a typo fails loudly.
"""

from __future__ import annotations

import textwrap
from dataclasses import dataclass, field

import sympy as sp

__all__ = ["Location", "Edge", "Automaton", "Network", "SYMBOLS", "sym"]

# Every symbol a guard, invariant or reset may name. Units in the names' docs.
_SYMBOL_DOCS: dict[str, str] = {
    "t": "global time, s",
    "f_k": "event function dist(w_F(t), P_L(t)) - (s_bar + e_bar), m (a continuous signal)",
    "s_bar": "safety distance, m",
    "e_bar": "event threshold, m",
    "tau_max": "delay bound used by the follower (the estimator's tau_max(t) where enabled), s",
    "delta_max": "bound on consecutive losses in force (the estimator's delta_max(t) where enabled)",
    "t_k": "next predicted event time, s",
    "t_ck": "send time of the data for the next event, s",
    "t_req": "time of the pending follower request (eqn 4), s",
    "t_sample": ("time the newest data held describe, s: the leader's send stamp (synchronised "
                 "clocks); unsynchronised: a reply's request send time, else receipt - tau_max"),
    "t_retry": "deadline after which an unanswered request is sent again, s",
    "t_poll": "next data request while fleeing, s",
    "t_rejoin": "time the evasive plan is back on the nominal path, s",
    "t_send": "leader's next autonomous send time t_c,k, s",
    "t_ack": "leader's deadline for the acknowledgement, s",
    "awaiting": "1 while the follower waits for a reply to its request",
    "pending": "1 while the leader waits for an acknowledgement",
    "has_plan": "1 once the follower holds the leader's communicated plan",
    "d_now": "dist(p_F(t), P_L(t)) right after new data, m (eqn 7)",
    "d_plan": "min over the future of |w_F - w_L| right after new data, m (eqn 6)",
    "changed": "1 if new data show a deviation or a new leader or follower plan",
    "d_best": "min clearance of the best evasive plan against the new leader plan, m",
    "t_free": "first crossing of the candidate return plan minus t, s",
    "lead": "time the data need to arrive before an event (2 tau_max, or the spacing), s",
    "lead_request": "eqn (4): the request for t_1 goes at t_c,1 = t_1 - lead_request, s",
    "lead_send": "eqn (5): the leader sends the data for t_k at t_c,k = t_k - lead_send, s",
    "t_deliver": "next delivery time of a message in the channel, s",
    "t_e0": "time of the last e0 event, s",
    "dt_min": "minimum spacing of events (no Zeno behaviour), s",
    "t_e1": "time of the last replanning (e1), s",
    "dt_replan": "minimum spacing of replannings, s",
    "gain": "arrival at the destination brought forward by the candidate plan over the plan flown, s",
    "dt_gain": "least arrival gain worth a replanning without a conflict (relax), s",
    "t_check": "next request for fresh data while an evasive plan is flown, s",
    "dt_check": "period of those requests (the follower learns that a conflict is gone), s",
    "t_relax": "earliest time of the next relax attempt (a candidate planned without a conflict), s",
    "dt_relax": "least spacing of relax attempts (liveness only: bounds the planner's work), s",
    "tried": "1 when this receipt planned a relax candidate, else 0",
    "a_best": "arrival at the destination of the candidate plan, s (inf: none planned)",
    "a_plan": "arrival at the destination of the plan flown, s",
    "t_due": "the arrival deadline (nominal arrival + the planner's on-time allowance), s",
    "t_resume": "next time-triggered return try while escaping (between receipts), s",
    "dt_resume": "period of those tries, s",
    "t_resume_end": "last time of those tries (dt_resume_window after the e2 or the last receipt), s",
    "dt_resume_window": "how long after the e2 or the last receipt while escaping the tries go on, s",
}
SYMBOLS: dict[str, sp.Symbol] = {name: sp.Symbol(name, real=True) for name in _SYMBOL_DOCS}


def sym(name: str) -> sp.Symbol:
    """The named symbol; unknown names are an error, not a fresh symbol."""
    try:
        return SYMBOLS[name]
    except KeyError:
        raise KeyError(f"unknown automaton symbol {name!r}; known: {sorted(SYMBOLS)}") from None


def symbol_doc(name: str) -> str:
    """What a symbol means, with its unit (printed by `ebca automaton`)."""
    return _SYMBOL_DOCS[name]


@dataclass(frozen=True, slots=True)
class Location:
    name: str
    flow: str  # human-readable flow, e.g. "p_F' = w_F'(t) (track plan)"
    invariant: sp.Basic = sp.true
    description: str = ""


@dataclass(frozen=True, slots=True)
class Edge:
    """source --[trigger; guard]--> target, with resets and named actions.

    trigger: None for a time/state-triggered (urgent) edge, or "?kind" for the receipt
    of a message of that kind. sends: message kinds this edge emits ("!kind").
    priority: among edges enabled at the same instant, the lowest number fires first.
    """

    source: str
    target: str
    label: str
    guard: sp.Basic = sp.true
    trigger: str | None = None
    resets: tuple[tuple[str, sp.Basic], ...] = ()
    actions: tuple[str, ...] = ()
    sends: tuple[str, ...] = ()
    priority: int = 10
    paper: str = ""  # which equation / section of the paper this edge implements

    def free_symbols(self) -> set[str]:
        names = {s.name for s in self.guard.free_symbols}
        for var, expr in self.resets:
            names.add(var)
            names |= {s.name for s in expr.free_symbols}
        return names


@dataclass(frozen=True, slots=True)
class Automaton:
    name: str
    locations: tuple[Location, ...]
    edges: tuple[Edge, ...]
    initial: str
    variables: tuple[str, ...] = ()
    description: str = ""

    def __post_init__(self) -> None:
        names = {loc.name for loc in self.locations}
        if self.initial not in names:
            raise ValueError(f"{self.name}: initial location {self.initial!r} not in {sorted(names)}")
        for e in self.edges:
            for end in (e.source, e.target):
                if end not in names:
                    raise ValueError(f"{self.name}: edge {e.label!r} names unknown location {end!r}")
            for s in e.free_symbols():
                sym(s)  # raises on unknown symbols

    def location(self, name: str) -> Location:
        for loc in self.locations:
            if loc.name == name:
                return loc
        raise KeyError(name)

    def edges_from(self, location: str) -> tuple[Edge, ...]:
        return tuple(e for e in self.edges if e.source == location)

    def resets_of(self, var: str) -> tuple[tuple[Edge, sp.Basic], ...]:
        """Every edge that resets `var`, with the expression it assigns (the rules and the
        proofs read the method's timing factors from here, not from a parameter table)."""
        return tuple((e, expr) for e in self.edges for v, expr in e.resets if v == var)


@dataclass(frozen=True, slots=True)
class Network:
    """A network of automata that synchronise through the channel's messages."""

    method: str
    automata: tuple[Automaton, ...]
    parameters: dict[str, float] = field(default_factory=dict)

    def automaton(self, name: str) -> Automaton:
        for a in self.automata:
            if a.name == name:
                return a
        raise KeyError(name)

    def describe(self) -> str:
        lines = [f"network ({self.method} method)"]
        if self.parameters:
            lines.append("  parameters: " + ", ".join(f"{k}={v:g}" for k, v in self.parameters.items()))
        used = sorted({n for a in self.automata for e in a.edges for n in e.free_symbols()}
                      | {s.name for a in self.automata for loc in a.locations
                         for s in loc.invariant.free_symbols})
        lines.append("  symbols: " + "; ".join(f"{n} = {symbol_doc(n)}" for n in used))
        for a in self.automata:
            lines.append(f"automaton {a.name}: {a.description}")
            lines.append(f"  variables: {', '.join(a.variables) or '-'}")
            for loc in a.locations:
                init = " (initial)" if loc.name == a.initial else ""
                lines.append(f"  location {loc.name}{init}: flow {loc.flow}; invariant {loc.invariant}")
            for e in a.edges:
                trig = f"{e.trigger} " if e.trigger else ""
                lines.append(f"  edge {e.source} -> {e.target} [{e.label}] {trig}when {e.guard}")
                if e.resets:
                    lines.append("      reset " + "; ".join(f"{v} := {x}" for v, x in e.resets))
                if e.actions:
                    lines.append("      do " + ", ".join(e.actions))
                if e.sends:
                    lines.append("      send " + ", ".join("!" + s for s in e.sends))
                if e.paper:
                    lines.append(f"      ({e.paper})")
        return "\n".join(lines)

    def to_dot(self, guard_chars: int = 28) -> str:
        """Graphviz DOT, readable at normal size: the edges between the same two locations
        (self-loops included) share one arrow with a line per edge, and every guard or
        invariant longer than `guard_chars` is named (G1, G2, ...) and written out once in
        a legend instead of on every edge it labels."""
        names: dict[str, str] = {}

        def short(expr: sp.Basic) -> str:
            text = str(expr)
            if len(text) <= guard_chars:
                return text
            return names.setdefault(text, f"G{len(names) + 1}")

        out = ["digraph ebca {",
               '  rankdir=LR; node [shape=box, style=rounded, fontname="Helvetica", fontsize=11];',
               '  graph [fontname="Helvetica"]; edge [fontname="Helvetica", fontsize=9];']
        for a in self.automata:
            out.append(f'  subgraph "cluster_{a.name}" {{ label="{a.name}";')
            for loc in a.locations:
                shape = ', peripheries=2' if loc.name == a.initial else ""
                text = f"{loc.name}\\n{_esc(loc.flow)}"
                if loc.invariant != sp.true:
                    text += f"\\ninv: {_esc(short(loc.invariant))}"
                out.append(f'    "{a.name}.{loc.name}" [label="{text}"{shape}];')
            out.append("  }")
            grouped: dict[tuple[str, str], list[str]] = {}
            for e in a.edges:
                parts = [e.label + (f" {e.trigger}" if e.trigger else "")]
                if e.guard != sp.true:
                    parts.append(f"[{short(e.guard)}]")
                if e.sends:
                    parts.append(" ".join("!" + s for s in e.sends))
                grouped.setdefault((e.source, e.target), []).append(" ".join(parts))
            for (src, dst), lines in grouped.items():
                label = "".join(_esc(line) + "\\l" for line in lines)
                out.append(f'  "{a.name}.{src}" -> "{a.name}.{dst}" [label="{label}"];')
        if names:
            legend = "guards and invariants\\l" + "".join(
                "\\l      ".join(_esc(part) for part in textwrap.wrap(f"{n} := {text}", 90)) + "\\l"
                for text, n in names.items())
            out.append(f'  legend [shape=note, fontsize=9, label="{legend}"];')
        out.append("}")
        return "\n".join(out) + "\n"


def _esc(text: str) -> str:
    return text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
