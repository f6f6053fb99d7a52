"""The escape lemma over a parameter box, for every admissible re-aim velocity u0.

The point obligation (induction.escape_lemma) checks the re-aim closure on grids of u0 and
executes the re-aim action on one world. Over a box (proofs/README.md 15) each premise is
a formula over the boxed numbers, decided by z3 through box_z3.decide_formula (so the
same verdict kinds, bisection and witnesses as the other box formulas):

* speeds: V_F >= V_L (after the ramp the gap opens at V_F - V_L >= 0);
* maximiser (no spec number): for all s, sigma in [0, 1]:
  S(sigma)(sigma - s) - (Sigma(sigma) - Sigma(s)) >= 0, Sigma(s) >= 0, s - Sigma(s) >= 0,
  with S the model's smoothstep polynomial (model/trajectory._S) and Sigma its integral:
  the root of (V_F - u0) S(sigma) = V_L - u0 that the planner's closure uses is where the
  ramp's loss of distance T g(u0, s) peaks, so C(u0) is the *true* closure, the max over
  the ramp phase (g(u0, sigma) - g(u0, s) = (V_F - u0) h(s, sigma) at the root);
* re-aim closure is the peak loss, for every u0 in [-V_F, V_F]: with C(u0) the planner's
  root form (an auxiliary sigma with its defining constraint (V_F - u0) S(sigma) = V_L - u0,
  C(u0) = T g(u0, sigma); C(u0) = 0 for u0 >= V_L), T g(u0, s) <= C(u0) at every ramp
  phase s. Decided on terms: the identity g(u0, sigma) - g(u0, s) = (V_F - u0) h(s, sigma)
  at the root is exact (sympy checks the difference is (sigma - s) times the root
  equation), h >= 0 is the maximiser premise, so z3 gets g(u0, s), g(u0, sigma), h as
  reals tied by them (on the degree-10 polynomials themselves nlsat ran out of 20 s);
* re-aim certificate: the planner's test escape_certified(x, s_bar, r, C + eps) (on
  symbols), a leader q <= r in the set and a ramp loss L <= C (the premise above) give
  x - q - L - eps >= s_bar: (p_F - p_L).d >= s_bar through the re-aimed ramp. With the
  one above this is the re-aim rule for every admissible u0 and every ramp phase, not the
  one executed state of the point obligation;
* closure bound: T g(u0, s) <= T g(-V_F, s) for all u0, s (with the maximiser,
  C(u0) <= C: a re-aim never needs more than the first escape's threshold);
* the threshold: box_z3's threshold verdict (e_bar >= C + eps over the box).

T is planner.flee_ramp_time_s on symbols, g(u0, s) = (V_L - u0) s - (V_F - u0) Sigma(s).
Premises that read no spec number (the automaton's entries into the escape, the ramp
flyable for all V_F, A_F > 0, escape_certified => the lemma for all numbers, the
threshold's S being the model's) are decided once and hold or fail on the whole box; the
re-aim action (rules.a_replan_emergency keeps the running escape when the fresh set
certifies no direction) is executed on the world of each of the box's corner specs (lower
and upper): it checks the code path (the action consults the certificate), whose soundness
is the premises above; that per-corner execution is the one sampled part, and the report
says so.
The planner's closure itself (planner.escape_closure_m) is no longer a rounded root: it
brackets the root in exact rational arithmetic (planner.closure_root_bracket: S(lo) <= k <=
S(hi) checked exactly on every call, else [0, 1]) and returns closure_upper_bound over the
bracket, rounded up. Its soundness is decided here, not sampled:

* closure certified (a box formula over V_L, V_F): the model's closure_upper_bound,
  evaluated on symbols with S(lo), Sigma(lo), Sigma(sigma) as reals, is >= T g(u0, sigma)
  at the root sigma, for every u0 in [-V_F, V_L), every ramp time T > 0 and every bracket
  with (V_F - u0) S(lo) <= V_L - u0, lo <= sigma <= hi and
  H2 = Sigma(sigma) - Sigma(lo) - S(lo)(sigma - lo) >= 0;
* the bracket facts (no spec number, decided once): S strictly increasing on [0, 1] (so
  S(lo) <= k = S(sigma) <= S(hi) puts sigma in [lo, hi]) and H2 >= 0 for lo <= sigma (Sigma
  convex);
* what stays code, not proof: closure_root_bracket's exact test itself (run on every call;
  tests/test_boxes.py plants a wrong bracket) and the final round-up to a float.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from functools import cache

import sympy as sp

from .box_z3 import (
    HOLDING,
    BoxVerdict,
    Formula,
    Leaf,
    P,
    _confirm,
    _overall,
    decide_formula,
)

__all__ = ["escape_formulas", "escape_lemma_over_box", "smoothstep_symbolic", "CLOSURE_NOTE",
           "closure_formula", "bracket_findings"]

CLOSURE_NOTE = ("the planner's closure escape_closure_m is certified for every number: "
                "closure_upper_bound (on symbols) >= the root form's C(u0) for every exactly checked "
                "bracket (z3), the bracket facts for the model's S (z3); the bracket test itself runs in "
                "exact arithmetic on every call")


def smoothstep_symbolic(s: sp.Symbol) -> tuple[sp.Expr, sp.Expr]:
    """(S(s), Sigma(s)): the model's smoothstep polynomial (model/trajectory._S, the one its
    numeric smoothstep evaluates) with exact coefficients, and its integral from 0."""
    from ebca.model.trajectory import _S

    S = sum(sp.Rational(repr(float(c))) * s**i for i, c in enumerate(_S.coef))
    return sp.expand(S), sp.expand(sp.integrate(S, (s, 0, s)))


def escape_formulas(spec) -> list[Formula]:
    """The escape lemma's numeric premises as box formulas (see the module docstring)."""
    from ebca.model.planner import escape_certified

    from .obligations import _ramp_time_symbolic

    vl, vf, af, sb = P("V_L"), P("V_F"), P("A_F"), P("s_bar")
    u0, s, sg, x, r, q, c, eps, loss = sp.symbols("u0 s sigma proj r q C eps L")
    S, Sig = smoothstep_symbolic(s)

    def at(e, v):
        return e.subs(s, v)

    T = _ramp_time_symbolic(vf, af)

    def g(u, ph):
        return (vl - u) * ph - (vf - u) * at(Sig, ph)

    h = at(S, sg) * (sg - s) - (at(Sig, sg) - Sig)
    unit = [s >= 0, s <= 1, sg >= 0, sg <= 1]
    speeds = [vl > 0, vf >= vl, af > 0, u0 >= -vf, u0 <= vf]
    cert = sp.sympify(escape_certified(x, sb, r, c + eps))
    # The peak premise, abstracted: with H = h(s, sigma) >= 0 (the maximiser premise, for every
    # s, sigma) and the exact identity g(u0, sigma) - g(u0, s) = (V_F - u0) H at the root (checked
    # here by sympy: the difference is (sigma - s) times the root equation), the loss at phase s
    # is T g(u0, s) = C(u0) - T (V_F - u0) H. nlsat on the degree-10 polynomials themselves ran
    # out of its 20 s on a box where V_F < V_L in part; on these terms it is instant.
    rest = sp.expand(g(u0, sg) - g(u0, s) - (vf - u0) * h - (sg - s) * ((vl - u0) - (vf - u0) * at(S, sg)))
    assert rest == 0, rest
    g_s, g_sg, hv = sp.symbols("g_s g_sigma H")
    root = sp.Or(sp.And(u0 < vl, sp.Eq(g_sg - g_s, (vf - u0) * hv), hv >= 0, sp.Eq(c, T * g_sg)),
                 sp.And(u0 >= vl, sp.Eq(g_s, g(u0, s)), s >= 0, s <= 1, Sig >= 0, sp.Eq(c, 0)))
    out = [
        Formula("escape_lemma", "safety", (sp.true,), vf < vl, (), frozenset({"V_L", "V_F"}),
                "speeds: V_F >= V_L (after the ramp the gap opens at V_F - V_L >= 0)"),
        Formula("escape_lemma", "safety", tuple(unit), sp.Or(h < 0, Sig < 0, s - Sig < 0), (s, sg),
                frozenset(), "maximiser: for all s, sigma in [0,1]: S(sigma)(sigma - s) >= Sigma(sigma) - "
                "Sigma(s), 0 <= Sigma(s) <= s (S = model/trajectory._S): the root form's C(u0) is the "
                "ramp's largest loss"),
        Formula("escape_lemma", "safety", tuple(speeds + [root]),
                T * g_s > c, (u0, s, g_s, g_sg, hv, c), frozenset({"V_L", "V_F", "A_F"}),
                "re-aim closure is the peak loss for every u0 in [-V_F, V_F]: C(u0) = T g(u0, sigma) at the "
                "planner's root (V_F - u0) S(sigma) = V_L - u0, g(u0, sigma) - g(u0, s) = (V_F - u0) H with "
                "H = h(s, sigma) >= 0 (maximiser; the identity exact by sympy); C(u0) = 0 for u0 >= V_L "
                f"=> the loss T g(u0, s) <= C(u0) at every ramp phase s in [0,1]; T = {T}"),
        Formula("escape_lemma", "safety", (cert, q >= 0, q <= r, eps >= 0, loss <= c),
                x - q - loss - eps < sb, (x, r, q, c, eps, loss), frozenset({"s_bar"}),
                f"re-aim certificate: escape_certified(x, s_bar, r, C + eps) = {cert}, a leader q <= r in "
                "the set, a ramp loss L <= C (the premise above, for every u0 and phase) => "
                "x - q - L - eps >= s_bar: (p_F - p_L).d >= s_bar through the re-aimed ramp"),
        Formula("escape_lemma", "safety", tuple(speeds + [s >= 0, s <= 1]),
                sp.expand(T * g(u0, s)) > sp.expand(T * g(-vf, s)), (u0, s),
                frozenset({"V_L", "V_F", "A_F"}),
                "closure bound: T g(u0, s) <= T g(-V_F, s) for all u0 in [-V_F, V_F], s in [0,1] "
                "(with the maximiser: C(u0) <= C)"),
    ]
    return out


def closure_formula(spec) -> Formula:
    """planner.closure_upper_bound on symbols >= T g(u0, sigma), for every exactly checked
    bracket (see the module docstring): the planner's closure is never below C(u0)."""
    from ebca.model.planner import closure_upper_bound

    vl, vf = P("V_L"), P("V_F")
    u0, lo, hi, sg, T = sp.symbols("u0 lo hi sigma T")
    S_lo, Sig_lo, Sig_sg = sp.symbols("S_lo Sigma_lo Sigma_sigma")
    bound = sp.sympify(closure_upper_bound(vl, vf, T, u0, lo, hi, lambda x: S_lo, lambda x: Sig_lo))
    target = T * ((vl - u0) * sg - (vf - u0) * Sig_sg)
    prem = (vl > 0, vf >= vl, u0 >= -vf, u0 < vl, T > 0, lo >= 0, lo <= sg, sg <= hi, hi <= 1,
            (vf - u0) * S_lo <= vl - u0, Sig_sg - Sig_lo - S_lo * (sg - lo) >= 0)
    return Formula("escape_lemma", "safety", prem, bound < target, (u0, lo, hi, sg, T, S_lo, Sig_lo, Sig_sg),
                   frozenset({"V_L", "V_F"}),
                   f"closure certified: planner.closure_upper_bound on symbols = {bound} >= T g(u0, sigma) "
                   "at the root for every bracket with (V_F - u0) S(lo) <= V_L - u0, lo <= sigma <= hi, "
                   "Sigma(sigma) - Sigma(lo) - S(lo)(sigma - lo) >= 0 (u0 >= V_L: the planner returns "
                   "0 = C(u0))")


@cache
def _bracket_facts() -> tuple:
    from .induction import _for_all

    a, b = sp.symbols("a b")
    S, Sig = smoothstep_symbolic(a)
    Sb, Sigb = S.subs(a, b), Sig.subs(a, b)
    unit = [a >= 0, b >= 0, a <= 1, b <= 1]
    return (_for_all("S strictly increasing on [0, 1] (a bracket S(lo) <= k <= S(hi) holds the root)",
                     unit + [a < b], Sb > S),
            _for_all("Sigma convex: Sigma(b) - Sigma(a) - S(a)(b - a) >= 0 for 0 <= a <= b <= 1",
                     unit + [a <= b], Sigb - Sig - S * (b - a) >= 0))


def exact_closure_lower_m(vl: float, vf: float, af: float, u0: float):
    """An exact rational lower bound of the root form's C(u0) for the ramp flown
    (T = planner.flee_ramp_time_s(V_F, A_F)): the loss T g(s) at both ends of a 2^-48 exact
    bisection bracket of the root (the peak lies between, within ~1e-28 of both)."""
    from fractions import Fraction

    from ebca.model.planner import _exact_smoothstep, _exact_smoothstep_integral, flee_ramp_time_s

    u0 = max(-vf, min(vf, u0))
    if u0 >= vl:
        return Fraction(0)
    a, b = Fraction(vl) - Fraction(u0), Fraction(vf) - Fraction(u0)
    k = min(a / b, Fraction(1)) if b > 0 else Fraction(1)
    lo, hi = Fraction(0), Fraction(1)
    for _ in range(48):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if _exact_smoothstep(mid) <= k else (lo, mid)
    T = Fraction(flee_ramp_time_s(vf, af))
    return max(T * (a * x - b * _exact_smoothstep_integral(x)) for x in (lo, hi))


def wiring_finding(vl: float, vf: float, af: float, points: int = 9):
    """escape_closure_m(V_L, V_F, A_F, u0) >= exact_closure_lower_m in exact arithmetic on
    `points` u0 of [-V_F, V_F]: the certified bound is fed the ramp flown and the clipped u0
    (what closure_formula leaves free: T is any positive symbol there)."""
    from fractions import Fraction

    from ebca.model.planner import escape_closure_m

    from .rules_read import Finding

    worst, at = Fraction(0), None
    for i in range(points):
        u0 = -vf + 2 * vf * i / (points - 1)
        short = exact_closure_lower_m(vl, vf, af, u0) - Fraction(escape_closure_m(vl, vf, af, u0))
        if short > worst:
            worst, at = short, u0
    short = "" if worst <= 0 else f": short by {float(worst):.3g} m"
    return Finding(worst <= 0, f"wiring: escape_closure_m(u0) >= the exact loss of the ramp flown (T = "
                   f"flee_ramp_time_s) on {points} u0, exact arithmetic{short}",
                   None if worst <= 0 else {"u0_mps": at, "closure_shortfall_m": float(worst)})


def _wiring_leaves(spec, box) -> tuple[list[Leaf], int]:
    """The wiring check at the box's corners, centre and side middles in V_L, V_F, A_F."""
    names = [k for k in ("leader_v_max_mps", "follower_v_max_mps", "follower_a_max_mps2") if k in box]
    axes = [sorted({box[k][0], (box[k][0] + box[k][1]) / 2, box[k][1]}) for k in names]
    pts = [dict(zip(names, p, strict=True)) for p in itertools.product(*axes)]
    leaves = []
    for pt in pts:
        vl = pt.get("leader_v_max_mps", spec.leader_v_max_mps)
        vf = pt.get("follower_v_max_mps", spec.follower_v_max_mps)
        af = pt.get("follower_a_max_mps2", spec.follower_a_max_mps2)
        if not (vf >= vl and vf > 0 and af > 0):
            continue  # (the speeds part refutes there)
        f = wiring_finding(vl, vf, af)
        if not f.ok:
            w = {**{k: (lo + hi) / 2 for k, (lo, hi) in box.items()}, **pt}
            leaves.append(Leaf({k: (w[k], w[k]) for k in box}, "refuted", w, note=f.what))
    return leaves, len(pts)


def bracket_findings() -> list:
    """The bracket facts for the model's smoothstep (no spec number: decided once), and the
    planner's bracket routine's output on guesses far off the root (it must still return a
    true bracket: exact test, widening, then [0, 1])."""
    from fractions import Fraction

    from ebca.model.planner import _exact_smoothstep, closure_root_bracket

    from .rules_read import Finding

    bad = []
    for k in (Fraction(1, 10**6), Fraction(1, 3), Fraction(1, 2), Fraction(999_999, 10**6)):
        for guess in (0.0, 0.25, 0.5, 0.75, 1.0):
            lo, hi = closure_root_bracket(k, guess)
            if not (0 <= lo <= hi <= 1 and _exact_smoothstep(lo) <= k <= _exact_smoothstep(hi)):
                bad.append((float(k), guess))
    run = Finding(not bad, "planner.closure_root_bracket returns S(lo) <= k <= S(hi) (exact) from far-off "
                  "guesses (executed: 4 k x 5 guesses)" + (f" fails at {bad[0]}" if bad else ""),
                  None if not bad else {"k": bad[0][0], "guess": bad[0][1]})
    return [*_bracket_facts(), run]


def _fixed_findings(spec, net, corner_specs=None) -> list:
    """The premises that read no spec number (decided once for the whole box); the re-aim
    action executed on the world of every corner spec given (else of `spec`)."""
    from .induction import (
        _certificate_finding,
        _escape_entry_findings,
        _ramp_flyable_finding,
        _reaim_rule_read,
    )
    from .rules_read import follower_and_leader

    follower, _ = follower_and_leader(net)
    out = _escape_entry_findings(follower) + [_ramp_flyable_finding(), _certificate_finding(),
                                              _same_smoothstep_finding()] + bracket_findings()
    if any("replan_emergency" in e.actions for e in follower.edges):
        out += [_reaim_rule_read(c) for c in (corner_specs or [spec])]
    return out


def _same_smoothstep_finding():
    """The prover's S (obligations.escape_closure_symbolic, which the threshold formulas use)
    is the model's smoothstep polynomial, which the maximiser premise is decided for."""
    from .obligations import escape_closure_symbolic
    from .rules_read import Finding

    sy = escape_closure_symbolic()
    mine, _ = smoothstep_symbolic(sy["s"])
    diff = sp.expand(sy["S"] - mine)
    return Finding(diff == 0, "the threshold's S is model/trajectory._S" + ("" if diff == 0 else
                   f" fails (difference {diff})"), None if diff == 0 else {"smoothstep_differs": 1.0})


def escape_lemma_over_box(spec, net, box: dict[str, tuple[float, float]], threshold: BoxVerdict | None,
                          *, max_depth: int = 4,
                          point_verdict: Callable[[dict[str, float]], str] | None = None,
                          corner_specs: list | None = None) -> BoxVerdict:
    """escape_lemma for every value in the box: the conjunction of its parts' box verdicts
    (a point fails iff it fails a part, so the failing sub-boxes are the parts')."""
    parts: list[tuple[str, BoxVerdict | None, list[Leaf]]] = []
    queries = 0
    for f in escape_formulas(spec) + [closure_formula(spec)]:
        v = decide_formula(f, spec, box, max_depth=max_depth)
        queries += v.queries
        parts.append((f.text.split(":")[0], v, v.leaves))
    if threshold is None:
        no_thr = Leaf(dict(box), "unknown", note="no threshold verdict over the box")
        parts.append(("threshold", None, [no_thr]))
    else:
        parts.append(("threshold", threshold, threshold.leaves))
    wiring, n_pts = _wiring_leaves(spec, box)
    queries += n_pts
    if wiring:
        parts.append(("wiring", None, wiring))
    centre = {k: (lo + hi) / 2 for k, (lo, hi) in box.items()}
    for fd in _fixed_findings(spec, net, corner_specs):
        queries += 1
        if not fd.ok:
            kind = "unknown" if fd.unknown else "refuted"
            parts.append((fd.what, None, [Leaf(dict(box), kind, dict(centre), whole=kind == "refuted",
                                               note=fd.what)]))
    leaves = [lf for _, _, lfs in parts for lf in lfs]
    verdict = _overall(leaves)
    out = BoxVerdict("escape_lemma", "safety", verdict, "z3 formulas + automaton", leaves, queries,
                     "; ".join(v.formula for _, v, _ in parts if v is not None))
    for name, v, lfs in parts:
        if v is not None:
            out.notes.append(f"{name}: {v.verdict}" + (f" ({'; '.join(v.notes)})" if v.notes else ""))
        else:
            out.notes.append(f"{name}: {_overall(lfs)}")
    out.notes.append("read from the automaton, for every number: the entries into the escape, the ramp "
                     "flyable, escape_certified => the lemma, the bracket facts, the re-aim action "
                     "keeping an uncertified escape: "
                     + ("hold" if not any(n for n, v, _ in parts if v is None and n != "wiring")
                        else "fail (above)"))
    out.notes.append(CLOSURE_NOTE)
    out.notes.append(f"wiring (the certified bound fed the ramp flown, T = flee_ramp_time_s, and the clipped "
                     f"u0): checked in exact arithmetic at {n_pts} speed point(s) x 9 u0"
                     + ("" if not wiring else f": FAILS at {len(wiring)} point(s)"))
    n_worlds = len(corner_specs or [spec])
    out.notes.append(f"the re-aim action (rules.a_replan_emergency) executed on {n_worlds} "
                     "corner world(s): what that checks is the code path (an uncertified re-aim keeps the "
                     "running escape, a certified one installs); whether a re-aim is certified is "
                     "escape_certified with C(u0), quantified above for every u0, ramp phase and number "
                     "of the box. Sampled: only that the action calls the certificate, per corner")
    holding = [lf for lf in leaves if lf.verdict in HOLDING]
    if verdict in HOLDING and any(lf.verdict == "statistical" for lf in holding):
        out.verdict = "statistical"
    _confirm(out, point_verdict)
    return out

