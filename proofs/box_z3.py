"""Obligations decided by z3 for every value of some spec numbers in a box.

`ebca check SPEC --box NAME=LO:HI ...` (proofs/boxes.py) asks, per obligation,
for all x in the box: premises(x, y) => claim(x, y) (y the obligation's own variables: a
delay, the ramp's phase s, a velocity), decided as unsat of box(x) & premises & not claim
with the box numbers as z3 reals constrained to [LO, HI] and every other spec number an
exact rational. Two families (proofs/README.md 15):

- *formulas* (threshold, set_soundness, timeliness, initial_timeliness, feasibility,
  escape_gain): built here from the model functions the point obligations read
  (planner.flee_ramp_time_s and the sympy closure C for the threshold, rules.data_time_s
  for the dating, the automaton's lead_request / lead_send resets for (4), (5)), on sympy
  symbols, translated by z3expr.to_z3;
- *escape_lemma* (proofs/escape_box.py): its parts are Formulas decided here too (speeds,
  the maximiser, the re-aim closure's peak and certificate for every u0, the closure
  bound), conjoined with the threshold's verdict;
- *guard readers* (receipt_rule, plan_installed, event_rule, return_plan, set_nesting,
  event_search_sound, guard_coverage, determinism, invariants_implied, universal_rules): the
  point obligations themselves, run under rules_read.over_box, which makes spec_env's
  s_bar, e_bar, tau_max, delta_max z3 terms over the box; they read no other box number.

Verdicts per obligation: proved (unsat on the whole box, premises satisfiable at every
point -- a point where they are not is "vacuous"), statistical (proved from the
estimator's confidence), refuted (z3's model is the witness; the failing sub-boxes are
found by bisection, each split kept only where the negation is still sat), unknown (a
query ran out of time: never counted as holding).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import sympy as sp

from .z3expr import to_z3

__all__ = ["SYMBOL", "FORMULAS", "GUARD_READERS", "SYMBOLIC", "Formula", "BoxVerdict", "Leaf",
           "box_formula", "decide_formula", "decide_reader", "QUERY_TIMEOUT_MS", "NO_FORM"]

# box name -> the symbol the formulas (and the automaton's guards) use for it
SYMBOL: dict[str, str] = {
    "tau_max_s": "tau_max", "delta_max": "delta_max", "e_bar_m": "e_bar", "s_bar_m": "s_bar",
    "deviation_tolerance_m": "tol", "leader_v_max_mps": "V_L", "follower_v_max_mps": "V_F",
    "follower_a_max_mps2": "A_F",
}
INTEGER = frozenset({"delta_max"})
QUERY_TIMEOUT_MS = 20_000  # per z3 query; a query that runs out is "unknown"
WHOLE_TIMEOUT_MS = 4_000  # "no point of the sub-box holds" (quantified): unknown just means split on
SEARCH_BUDGET_S = 90.0  # per obligation: past it no sub-box is split further (leaves stay coarser)
HOLDING = ("proved", "statistical")


def _value_of(spec, name: str) -> float:
    return {"tau_max": spec.network.tau_max_s, "delta_max": float(spec.network.delta_max),
            "e_bar": spec.e_bar_m, "s_bar": spec.s_bar_m, "tol": spec.deviation_tolerance_m,
            "V_L": spec.leader_v_max_mps, "V_F": spec.follower_v_max_mps,
            "A_F": spec.follower_a_max_mps2}[name]


def P(name: str) -> sp.Symbol:
    """The sympy symbol of a spec number (plain real: z3expr reads it by name)."""
    return sp.Symbol(name)


@dataclass(frozen=True)
class Formula:
    """for all parameters in the box and all `inner`: premises => not negated."""

    obligation: str
    kind: str
    premises: tuple[sp.Basic, ...]
    negated: sp.Basic
    inner: tuple[sp.Symbol, ...]
    reads: frozenset[str]  # the parameter symbols the formula contains
    text: str  # the formula in words
    statistical: str | None = None


# --------------------------------------------------------------------------- formulas
def _leads(spec, net, var: str, initial: bool = False) -> list[sp.Basic]:
    from .obligations import _lead_terms

    req, snd = _lead_terms(spec, net, initial)
    return [sp.sympify(x) for _, x in (req if var == "lead_request" else snd)]


def _worst_delay(spec) -> sp.Basic:
    """The bound on each delay that timeliness uses: tau_max itself with the estimator (a
    statistical premise), else the channel's fixed worst delay (no box number)."""
    proposed = spec.method == "proposed"
    if proposed and spec.network.estimator is not None:
        return P("tau_max")
    return sp.Rational(exact_real_fraction(spec.network.worst_delay_s()))


def exact_real_fraction(x: float):
    """The spec number as the rational of its shortest decimal (repr: 1.2 -> 6/5, what the
    TOML says and what the point threshold obligation uses; the binary float differs by
    under 1 ulp). Small coefficients keep z3's nlsat fast."""
    return sp.Rational(repr(float(x)))


def _q(x: float):
    f = exact_real_fraction(x)
    return _z3().RealVal(f"{f.p}/{f.q}")


# the box numbers a quadrotor's eps (vehicle.threshold_tracking_error) reads: the follower's
# bound and escape family at V_F, A_F, the leader's deviation bound at V_L
EPS_READS = frozenset({"leader_v_max_mps", "follower_v_max_mps", "follower_a_max_mps2"})
QUAD_EPS_NOTE = ("a quadrotor's eps (vehicle.threshold_tracking_error: the controller's bound and the flown "
                 "escape family at V_F, A_F, the leader's deviation at V_L) is a number computed per spec, "
                 "not a formula: over a box that ranges over V_L, V_F or A_F the threshold and escape_lemma "
                 "are sampled at the box's points (the corner search), never decided")


def _threshold(spec, net, eps_m: float | None = None) -> Formula | str:
    """eps_m: a quadrotor's eps, where the box ranges over none of the numbers it reads
    (boxes.symbolic_verdicts checks that and computes it at the corners): then a constant."""
    quad = getattr(spec, "follower_quadrotor", None) is not None or getattr(spec, "leader_quadrotor", None)
    if quad and eps_m is None:
        return QUAD_EPS_NOTE
    from ebca.model.vehicle import threshold_tracking_error

    from .obligations import escape_closure_symbolic

    sy = escape_closure_symbolic()
    s = sp.Symbol("s")  # (a plain real: sympy's positive s would turn s >= 0 into True)
    ren = {sy["V_L"]: P("V_L"), sy["V_F"]: P("V_F"), sy["A_F"]: P("A_F"), sy["s"]: s}
    closure = sp.expand(sy["closure_at_s"].subs(ren))
    S = sy["S"].subs(ren)
    eps = exact_real_fraction(threshold_tracking_error(spec)["used_m"] if eps_m is None else eps_m)
    vl, vf, af = P("V_L"), P("V_F"), P("A_F")
    del S  # (the root 2 V_F S(s*) = V_L + V_F is not needed: see below)
    # The max form: C = max over the ramp phase s in [0,1] of closure_at_s (the point
    # obligation's root s* is where it peaks -- escape_box's "maximiser" premise, decided for
    # the model's S -- so e_bar >= C + eps iff e_bar >= closure_at_s(s) + eps for every s).
    # Without the degree-9 root equality nlsat decides a V_L x V_F box in seconds, where the
    # root form ran out of its 20 s. V_F >= V_L is the premise under which the point
    # obligation's root exists (it is vacuous where V_L > V_F; so is this).
    return Formula("threshold", "safety",
                   (vl > 0, vf > 0, af > 0, vf >= vl, s >= 0, s <= 1),
                   P("e_bar") < closure + eps, (s,), frozenset({"V_L", "V_F", "A_F", "e_bar"}),
                   f"forall s in [0,1]: V_F >= V_L => e_bar >= C(s) + {float(eps):g} (C = max_s C(s), "
                   f"the root 2 V_F S(s*) = V_L + V_F its peak), C(s) = {closure} "
                   "(T = planner.flee_ramp_time_s on symbols)")


def _set_soundness(spec, net) -> Formula | str:
    from types import SimpleNamespace

    from ebca.model.rules import data_time_s

    from .obligations import _dating, _leader_speed_mps

    kind, _ = _dating(net)
    at_receipt = kind == "receipt"
    estimated = spec.network.estimator is not None
    unsync = not at_receipt and spec.network.clock == "unsynchronised"
    bound = P("tau_max") if estimated else exact_real_fraction(spec.network.worst_delay_s())
    t_send, ask_gap = sp.Symbol("t_send"), sp.Symbol("ask_gap")
    delays, errs, prem = [], [], []
    for reply in (True, False):
        d = sp.Symbol("delay_reply" if reply else "delay_own")
        w = SimpleNamespace(spec=SimpleNamespace(network=SimpleNamespace(clock=spec.network.clock)),
                            asked_s={1: t_send - ask_gap} if reply else {}, tau_max_s=lambda: P("tau_max"))
        msg = SimpleNamespace(sent_s=t_send, payload={"reply_to": 1 if reply else None})
        err = sp.expand(sp.sympify(data_time_s(w, msg, t_send + d, at_receipt)) - t_send)
        if sp.diff(err, ask_gap).is_positive:
            return "the dating rule grows with the request's age: no bound (sampled)"
        delays.append(d)
        errs.append(err.subs(ask_gap, 0))
        prem += [d >= 0, d <= bound]
    vx, vy, dt, delta = sp.symbols("vx vy dt delta")
    vl = P("V_L")
    v_true = sp.Max(vl, exact_real_fraction(_leader_speed_mps(spec)))
    prem += [vl > 0, vx**2 + vy**2 <= v_true**2, dt >= 0, delta >= 0, delta <= dt,
             delta <= sp.Max(0, *errs)]
    neg = (vx**2 + vy**2) * dt**2 > (vl * (dt - delta))**2
    reads = {"V_L"} | ({"tau_max"} if any(e.has(P("tau_max")) for e in errs) or estimated else set())
    return Formula("set_soundness", "safety", tuple(prem), neg, (vx, vy, dt, delta, *delays),
                   frozenset(reads),
                   f"|v| <= max(V_L, leader speed), delay in [0, {bound}], age error delta in "
                   f"[0, max(0, {', '.join(map(str, errs))})] (rules.data_time_s) => "
                   "|v| dt <= V_L (dt - delta)",
                   statistical=(f"delay <= tau_max(t) per message at confidence "
                                f"{spec.network.estimator.confidence:g}") if unsync and estimated else None)


def _timeliness(spec, net) -> Formula | str:
    real = _worst_delay(spec)
    d_req, d_rep, d_auto = sp.symbols("d_request d_reply d_autonomous")
    prem = [d >= 0 for d in (d_req, d_rep, d_auto)] + [d <= real for d in (d_req, d_rep, d_auto)]
    if spec.method != "proposed":
        neg, text = d_req + d_rep > 0, "earlier method: request at t_k, data assumed there at once"
    else:
        req, snd = _leads(spec, net, "lead_request"), _leads(spec, net, "lead_send")
        if not req or not snd:
            return "no scheduling edge resets " + ("lead_request" if not req else "lead_send") + \
                " (refuted at every point, structurally)"
        neg = sp.Or(*[d_req + d_rep > x for x in req], *[d_auto > x for x in snd])
        text = (f"delays in [0, {real}] => d_request + d_reply <= lead_request ({' | '.join(map(str, req))}) "
                f"and d_autonomous <= lead_send ({' | '.join(map(str, snd))})")
    estimated = spec.method == "proposed" and spec.network.estimator is not None
    reads = {"tau_max"} & {s.name for s in neg.free_symbols | sp.sympify(real).free_symbols}
    return Formula("timeliness", "timing", tuple(prem), neg, (d_req, d_rep, d_auto), frozenset(reads), text,
                   statistical=(f"delay <= tau_max(t) per message at confidence "
                                f"{spec.network.estimator.confidence:g}") if estimated else None)


def _initial_timeliness(spec, net) -> Formula | str:
    real = _worst_delay(spec)
    d0 = exact_real_fraction(math.dist(spec.follower_start_m, spec.leader_start_m))
    req = _leads(spec, net, "lead_request", initial=True) if spec.method == "proposed" else []
    d1, d2, t1 = sp.symbols("d_request d_reply t_1")
    vl, vf = P("V_L"), P("V_F")
    prem = (vl + vf > 0, d1 >= 0, d2 >= 0, d1 <= real, d2 <= real,
            t1 * (vl + vf) >= d0 - P("s_bar") - P("e_bar"))
    neg = sp.Or(*[t1 - x < d1 + d2 for x in req]) if req else t1 < d1 + d2
    estimated = spec.method == "proposed" and spec.network.estimator is not None
    return Formula("initial_timeliness", "timing", prem, neg, (d1, d2, t1),
                   frozenset({"V_L", "V_F", "s_bar", "e_bar"} | ({"tau_max"} if req or estimated else set())),
                   f"t_1 (V_L + V_F) >= d_0 - s_bar - e_bar, d_0 = {float(d0):.6g} m, delays in [0, {real}] "
                   f"=> t_1 - lead_request ({' | '.join(map(str, req)) or 0}) >= d_request + d_reply",
                   statistical=(f"delay <= tau_max(t) per message at confidence "
                                f"{spec.network.estimator.confidence:g}") if estimated else None)


def _feasibility(spec, net) -> Formula | str:
    snd = _leads(spec, net, "lead_send") if spec.method == "proposed" else []
    gap = sp.Symbol("t_next_minus_t_c")
    vl, vf = P("V_L"), P("V_F")
    spacing_num = P("e_bar") - P("tol")
    prem = (vl + vf > 0, gap * (vl + vf) >= spacing_num)
    neg = sp.Or(spacing_num <= 0, *[gap - x <= 0 for x in snd]) if snd else sp.Or(spacing_num <= 0, gap <= 0)
    return Formula("feasibility", "timing", prem, neg, (gap,),
                   frozenset({"V_L", "V_F", "e_bar", "tol"} | ({"tau_max"} if snd else set())),
                   f"gap >= (e_bar - tol)/(V_L + V_F) => e_bar > tol and gap > lead_send "
                   f"({' | '.join(map(str, snd)) or 0})")


def _escape_gain(spec, net) -> Formula | str:
    rate = sp.Symbol("gain_rate")
    return Formula("escape_gain", "liveness", (sp.Eq(rate, P("V_F") - P("V_L")),), rate <= 0, (rate,),
                   frozenset({"V_L", "V_F"}), "V_F - V_L > 0")


FORMULAS: dict[str, Callable] = {"threshold": _threshold, "set_soundness": _set_soundness,
                                 "timeliness": _timeliness, "initial_timeliness": _initial_timeliness,
                                 "feasibility": _feasibility, "escape_gain": _escape_gain}


def box_formula(name: str, spec, net) -> Formula | str:
    """The obligation's formula over the spec's numbers as symbols, or why there is none."""
    return FORMULAS[name](spec, net)


# --------------------------------------------------------------------------- deciding
@dataclass(frozen=True)
class Leaf:
    bounds: dict[str, tuple[float, float]]
    verdict: str  # proved | statistical | refuted | vacuous | unknown
    witness: dict[str, float] | None = None  # box name -> value (inside bounds)
    whole: bool = False  # refuted at every point of the sub-box (z3: no point holds)
    note: str = ""


@dataclass
class BoxVerdict:
    obligation: str
    kind: str
    verdict: str  # proved | statistical | refuted | vacuous | unknown
    method: str  # "z3 formula" | "z3 guards (over_box)"
    leaves: list[Leaf]
    queries: int
    formula: str = ""
    witness: dict[str, float] | None = None
    witness_point_verdict: str | None = None  # the point obligation's verdict at the witness
    notes: list[str] = field(default_factory=list)

    @property
    def holds(self) -> bool:
        return self.verdict in HOLDING

    @property
    def failing(self) -> list[Leaf]:
        return [lf for lf in self.leaves if lf.verdict not in HOLDING]

    def failing_hull(self) -> dict[str, tuple[float, float]] | None:
        """The smallest box holding every failing sub-box."""
        bad = self.failing
        if not bad:
            return None
        return {k: (min(lf.bounds[k][0] for lf in bad), max(lf.bounds[k][1] for lf in bad))
                for k in bad[0].bounds}

    def describe(self) -> str:
        head = f"{self.obligation}: {self.verdict} over the box ({self.method}, {self.queries} queries)"
        hull = self.failing_hull()
        if hull is not None and self.verdict != "unknown":
            whole = sum(lf.whole for lf in self.failing)
            head += (f"; fails within {_fmt_box(hull)} ({len(self.failing)} sub-box(es), "
                     f"{whole} shown failing at every point)")
        elif self.verdict == "unknown":
            head += "; a z3 query ran out of time (not a proof, not a refutation)"
        if self.witness is not None:
            where = ", ".join(f"{k}={v:.6g}" for k, v in self.witness.items())
            head += f"; witness {where}"
            if self.witness_point_verdict:
                head += f" (point obligation there: {self.witness_point_verdict})"
        return head

    def to_json(self) -> dict[str, Any]:
        return {"obligation": self.obligation, "kind": self.kind, "verdict": self.verdict,
                "method": self.method, "queries": self.queries, "formula": self.formula,
                "witness": self.witness, "witness_point_verdict": self.witness_point_verdict,
                "notes": self.notes,
                "leaves": [{"bounds": {k: list(v) for k, v in lf.bounds.items()}, "verdict": lf.verdict,
                            "witness": lf.witness, "whole": lf.whole, "note": lf.note}
                           for lf in self.leaves]}


def _fmt_box(b: dict[str, tuple[float, float]]) -> str:
    return ", ".join(f"{k} in [{lo:.6g}, {hi:.6g}]" for k, (lo, hi) in b.items())


def _z3():
    import z3

    return z3


def _model_value(val) -> float:
    z3 = _z3()
    if z3.is_int_value(val):
        return float(val.as_long())
    if z3.is_rational_value(val):
        return float(val.as_fraction())
    return float(val.approx(15).as_fraction())


class _Query:
    """z3 terms of one formula for one sub-box: box variables constrained, others exact."""

    def __init__(self, f: Formula, spec, bounds: dict[str, tuple[float, float]]) -> None:
        z3 = _z3()
        self.vars: dict[str, Any] = {}
        env: dict[str, Any] = {}
        self.box = []
        by_symbol = {SYMBOL[k]: (k, b) for k, b in bounds.items()}
        # only the variables the formula reads: an unread integer (delta_max) would turn the
        # query into nonlinear integer arithmetic, where z3 is incomplete
        self.unread = {k: b for k, b in bounds.items() if SYMBOL[k] not in f.reads}
        for name in f.reads:
            if name in by_symbol:
                box_name, (lo, hi) = by_symbol[name]
                if box_name in INTEGER:
                    iv = z3.Int(name)
                    self.vars[box_name] = iv
                    env[name] = z3.ToReal(iv)
                    self.box += [iv >= math.ceil(lo), iv <= math.floor(hi)]
                else:
                    x = z3.Real(name)
                    self.vars[box_name] = x
                    env[name] = x
                    self.box += [x >= _q(lo), x <= _q(hi)]
            else:
                env[name] = _q(_value_of(spec, name))
        self.inner = [z3.Real(s.name) for s in f.inner]
        for s, v in zip(f.inner, self.inner, strict=True):
            env[s.name] = v
        self.premises = [to_z3(p, env) for p in f.premises]
        self.negated = to_z3(f.negated, env)

    def solver(self, timeout_ms: int | None = None):
        z3 = _z3()
        s = z3.Solver()
        s.set("timeout", QUERY_TIMEOUT_MS if timeout_ms is None else timeout_ms)
        s.add(*self.box)
        return s

    def witness(self, model) -> dict[str, float]:
        """z3's values of the box variables read; the unread ones (any value is a witness
        too) at the middle of their side."""
        w = {k: _model_value(model.eval(v, model_completion=True)) for k, v in self.vars.items()}
        for k, (lo, hi) in self.unread.items():
            w[k] = float(math.floor((lo + hi) / 2)) if k in INTEGER else (lo + hi) / 2
        return w

    def for_all_inner(self, body):
        z3 = _z3()
        return z3.ForAll(self.inner, body) if self.inner else body


_SOME_ONLY = "premises shown satisfiable somewhere in the sub-box; at every point: z3 undecided"


def _check_formula(f: Formula, spec, bounds, bottom: bool = False,
                   state: dict | None = None) -> tuple[Leaf, int, bool]:
    """One sub-box: (leaf, queries, split?) -- split when refuted or vacuous somewhere but
    not at every point (a boundary inside). At the bottom of the search (no split left) the
    whole-sub-box query is skipped: the leaf then only "contains failing points"."""
    z3 = _z3()
    q = _Query(f, spec, bounds)
    s = q.solver()
    s.add(*q.premises, q.negated)
    res = s.check()
    if res == z3.unknown:
        return Leaf(bounds, "unknown"), 1, False
    if res == z3.sat:
        w = q.witness(s.model())
        state = {} if state is None else state
        if bottom or state.get("whole_unknown"):  # (z3 gave up on it once: just split)
            return Leaf(bounds, "refuted", w), 1, not bottom
        # does any point of the sub-box hold?  (exists x: forall y: not(premises and not claim))
        h = q.solver(WHOLE_TIMEOUT_MS)
        h.add(q.for_all_inner(z3.Not(z3.And(*q.premises, q.negated))))
        r_whole = h.check()
        state["whole_unknown"] = r_whole == z3.unknown
        whole = r_whole == z3.unsat
        return Leaf(bounds, "refuted", w, whole), 2, not whole
    # unsat: vacuity -- premises satisfiable somewhere, then at every point
    some = q.solver()
    some.add(*q.premises)
    r_some = some.check()
    if r_some == z3.unsat:
        return Leaf(bounds, "vacuous", None, True), 2, False
    every = q.solver()
    every.add(q.for_all_inner(z3.Not(z3.And(*q.premises))))
    r_every = every.check()
    if r_every == z3.sat:
        return Leaf(bounds, "vacuous", q.witness(every.model())), 3, True
    if r_some != z3.sat:
        return Leaf(bounds, "unknown"), 3, False
    verdict = "statistical" if f.statistical else "proved"
    if r_every == z3.unknown:  # satisfiable somewhere, not shown at every point
        return Leaf(bounds, verdict, note=_SOME_ONLY), 3, False
    return Leaf(bounds, verdict), 3, False


def _halves(b: dict[str, tuple[float, float]], width: dict[str, float], reads: set[str]):
    """Split along the side widest relative to the box (an integer side at an integer),
    among the variables the obligation reads (splitting another never separates anything)."""
    cands = [k for k in b if k in reads and (b[k][1] - b[k][0]) > (0.5 if k in INTEGER else 0.0)]
    if not cands:
        return None
    k = max(cands, key=lambda n: (b[n][1] - b[n][0]) / width[n] if width[n] > 0 else -1.0)
    lo, hi = b[k]
    mid = (lo + hi) / 2
    if k in INTEGER:
        mid = math.floor(mid)
        return [{**b, k: (lo, mid)}, {**b, k: (mid + 1, hi)}]
    return [{**b, k: (lo, mid)}, {**b, k: (mid, hi)}]


def _search(check: Callable, box: dict[str, tuple[float, float]], max_depth: int, budget: int,
            reads: set[str]):
    """Bisection guided by z3: a sub-box is split only while its negation is sat somewhere
    and not everywhere (the boundary is inside), down to max_depth halvings, within a query
    budget and SEARCH_BUDGET_S seconds."""
    import time

    t0 = time.perf_counter()
    width = {k: hi - lo for k, (lo, hi) in box.items()}
    leaves, queries, stack = [], 0, [(dict(box), 0)]
    while stack:
        b, depth = stack.pop()
        in_time = queries < budget and time.perf_counter() - t0 < SEARCH_BUDGET_S
        leaf, n, split = check(b, depth >= max_depth or not in_time)
        queries += n
        # (split: True, or the set of variables the failure depends on: split only those)
        along = reads if split is True else set(split) & reads if split else set()
        halves = _halves(b, width, along) if along and depth < max_depth and in_time else None
        if halves is None:
            leaves.append(leaf)
            continue
        stack += [(h, depth + 1) for h in reversed(halves)]
    leaves.sort(key=lambda lf: tuple(lf.bounds[k][0] for k in box))
    return leaves, queries


def _overall(leaves: list[Leaf]) -> str:
    kinds = {lf.verdict for lf in leaves}
    for v in ("refuted", "vacuous", "unknown"):
        if v in kinds:
            return v
    return "statistical" if "statistical" in kinds else "proved"


def _corners_and_centre(b: dict[str, tuple[float, float]]) -> list[dict[str, float]]:
    axes = [[(k, lo), (k, hi)] for k, (lo, hi) in b.items()]
    pts = [dict(c) for c in itertools.product(*axes)]
    centre = {k: (lo + hi) / 2 for k, (lo, hi) in b.items()}
    return [{k: (round(v) if k in INTEGER else v) for k, v in p.items()} for p in [centre] + pts]


def _confirm(v: BoxVerdict, point_verdict: Callable[[dict[str, float]], str] | None) -> None:
    """The witness checked by the point obligation on the spec re-read at it; where float
    rounding puts z3's exact model on the holding side of a boundary, the failing
    sub-box's centre and corners are tried too (the first the point obligation refutes)."""
    bad = [lf for lf in v.leaves if lf.verdict not in HOLDING and lf.verdict != "unknown"]
    if not bad:
        return
    first = bad[0]
    cands = [first.witness] if first.witness else []
    cands += _corners_and_centre(first.bounds)
    v.witness = cands[0]
    if point_verdict is None:
        return
    for c in cands:
        pv = point_verdict(c)
        if pv not in HOLDING:
            v.witness, v.witness_point_verdict = c, pv
            return
    v.witness_point_verdict = point_verdict(cands[0])
    v.notes.append("the point obligation holds at every candidate witness (a boundary within float "
                   "rounding of the sub-box)")


def decide_formula(f: Formula, spec, box: dict[str, tuple[float, float]], *, max_depth: int = 4,
                   budget: int = 120, point_verdict: Callable | None = None) -> BoxVerdict:
    """z3 over the box for one formula, the failing sub-boxes by bisection."""
    state: dict = {}

    def check(b, bottom):
        return _check_formula(f, spec, b, bottom, state)

    leaves, queries = _search(check, box, max_depth, budget, {k for k in box if SYMBOL[k] in f.reads})
    v = BoxVerdict(f.obligation, f.kind, _overall(leaves), "z3 formula", leaves, queries, f.text)
    if any(lf.note == _SOME_ONLY for lf in leaves):
        v.notes.append(_SOME_ONLY.replace("sub-box", "box"))
    unread = sorted(k for k in box if SYMBOL[k] not in f.reads)
    if unread:
        v.notes.append(f"reads no {', '.join(unread)} (constant in it)")
    if f.statistical and v.holds:
        v.notes.append(f"statistical premise: {f.statistical}")
    _confirm(v, point_verdict)
    return v


def decide_reader(name: str, kind: str, run: Callable[[dict[str, tuple[float, float]]], Any],
                  box: dict[str, tuple[float, float]], *, max_depth: int = 4, budget: int = 60,
                  point_verdict: Callable | None = None, reads: frozenset[str] | None = None) -> BoxVerdict:
    """A guard-reading obligation over the box: `run(sub_box)` is its certificate computed
    under rules_read.over_box (z3 decides the guards for every boxed constant at once).
    `reads`: the symbols it reads, if fewer than all guard constants (split only on those)."""
    guard_names = {k for k in box if SYMBOL[k] in ("s_bar", "e_bar", "tau_max", "delta_max")
                   and (reads is None or SYMBOL[k] in reads)}

    def check(b, bottom):
        got = run(b)
        # run may return (certificate, the box names the verdict depends on, queries): split
        # only along those (e.g. loss_recovery: delta_max where the failing values are some
        # of the sub-box's, tau_max only where its two ends differ)
        cert, along, n = got if isinstance(got, tuple) else (got, None, 1)
        split_names = True if along is None else {k for k in along if k in guard_names}
        if cert.verdict in HOLDING:
            return Leaf(b, cert.verdict), n, False
        if cert.verdict == "unknown":
            return Leaf(b, "unknown", note=cert.derivation), n, split_names if along is not None else False
        cex = cert.counterexample or {}
        w = {k: float(cex[SYMBOL[k]]) for k in b if SYMBOL[k] in cex}
        whole = along is not None and not split_names
        return Leaf(b, cert.verdict, w or None, whole=whole), n, bool(guard_names) and split_names

    leaves, queries = _search(check, box, max_depth, budget, guard_names)
    v = BoxVerdict(name, kind, _overall(leaves), "z3 guards (over_box)", leaves, queries,
                   "the point obligation's guard formulas with " +
                   (", ".join(SYMBOL[k] for k in sorted(guard_names)) or "no boxed constant") +
                   " ranging over the box")
    unread = sorted(set(box) - guard_names)
    if unread:
        v.notes.append(f"reads no {', '.join(unread)} (constant in it)")
    _confirm(v, point_verdict)
    return v


# obligations run as they are under over_box: they read the box only through spec_env
GUARD_READERS = ("receipt_rule", "plan_installed", "event_rule", "return_plan", "set_nesting",
                 "event_search_sound", "guard_coverage", "determinism", "invariants_implied",
                 "universal_rules")
SYMBOLIC = frozenset(FORMULAS) | frozenset(GUARD_READERS)
# the obligations with no symbolic form over a box, and why (sampled at corners): none since
# escape_lemma (proofs/escape_box.py), geofence (geofence.geofence_over_box) and loss_recovery
# (boxes._loss_recovery_over_box) have theirs; a quadrotor's threshold and escape_lemma over a
# box of EPS_READS say why (QUAD_EPS_NOTE)
NO_FORM: dict[str, str] = {}
