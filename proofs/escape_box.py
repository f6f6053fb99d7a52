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
certifies no direction) is executed once, on the box's lower-corner spec: it checks the
code path (the action consults the certificate), whose soundness is the premises above.
The planner's closure itself (planner.escape_closure_m) is a root finder (brentq), with no
symbolic form: it is tied to the root form above by the twin check (induction
._closure_grid_finding: escape_closure_m(u0) >= the closed form) at the box's corners, its
centre and the middles of its sides, 9 u0 each, and by tests/test_boxes.py on generated
inputs. That tie is the one sampled step; the report says so.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable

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

__all__ = ["escape_formulas", "escape_lemma_over_box", "smoothstep_symbolic", "TWIN_NOTE"]

TWIN_NOTE = ("the planner's numeric closure escape_closure_m (a root finder) is tied to the root form z3 "
             "decides by the twin check at {n} point(s) of the box x 9 u0 (and on generated inputs in "
             "tests/test_boxes.py): the one sampled step")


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


def _speed_points(box: dict[str, tuple[float, float]]) -> list[dict[str, float]]:
    """Corners, centre and side middles of the box in V_L, V_F, A_F (3 values per side)."""
    names = [k for k in ("leader_v_max_mps", "follower_v_max_mps", "follower_a_max_mps2") if k in box]
    axes = [sorted({box[k][0], (box[k][0] + box[k][1]) / 2, box[k][1]}) for k in names]
    return [dict(zip(names, p, strict=True)) for p in itertools.product(*axes)]


def _twin_leaves(spec, box) -> tuple[list[Leaf], int]:
    """The planner's closure against the root form at the speed points of the box."""
    from .induction import _closure_grid_finding

    pts = _speed_points(box)
    leaves = []
    for pt in pts:
        vl = pt.get("leader_v_max_mps", spec.leader_v_max_mps)
        vf = pt.get("follower_v_max_mps", spec.follower_v_max_mps)
        af = pt.get("follower_a_max_mps2", spec.follower_a_max_mps2)
        if not (vf >= vl and vf > 0 and af > 0):
            continue  # (the speeds part refutes there)
        f = _closure_grid_finding(vl, vf, af)
        if not f.ok:
            mid = {k: (lo + hi) / 2 for k, (lo, hi) in box.items()}
            w = {**mid, **pt}
            leaves.append(Leaf({k: (w[k], w[k]) for k in box}, "refuted", w,
                               note=f"twin: {f.what}"))
    return leaves, len(pts)


def _fixed_findings(spec, net) -> list:
    """The premises that read no spec number (decided once for the whole box)."""
    from .induction import (
        _certificate_finding,
        _escape_entry_findings,
        _ramp_flyable_finding,
        _reaim_rule_read,
    )
    from .rules_read import follower_and_leader

    follower, _ = follower_and_leader(net)
    out = _escape_entry_findings(follower) + [_ramp_flyable_finding(), _certificate_finding(),
                                              _same_smoothstep_finding()]
    if any("replan_emergency" in e.actions for e in follower.edges):
        out.append(_reaim_rule_read(spec))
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
                          point_verdict: Callable[[dict[str, float]], str] | None = None) -> BoxVerdict:
    """escape_lemma for every value in the box: the conjunction of its parts' box verdicts
    (a point fails iff it fails a part, so the failing sub-boxes are the parts')."""
    parts: list[tuple[str, BoxVerdict | None, list[Leaf]]] = []
    queries = 0
    for f in escape_formulas(spec):
        v = decide_formula(f, spec, box, max_depth=max_depth)
        queries += v.queries
        parts.append((f.text.split(":")[0], v, v.leaves))
    if threshold is None:
        no_thr = Leaf(dict(box), "unknown", note="no threshold verdict over the box")
        parts.append(("threshold", None, [no_thr]))
    else:
        parts.append(("threshold", threshold, threshold.leaves))
    centre = {k: (lo + hi) / 2 for k, (lo, hi) in box.items()}
    for fd in _fixed_findings(spec, net):
        queries += 1
        if not fd.ok:
            kind = "unknown" if fd.unknown else "refuted"
            parts.append((fd.what, None, [Leaf(dict(box), kind, dict(centre), whole=kind == "refuted",
                                               note=fd.what)]))
    twin, n_pts = _twin_leaves(spec, box)
    queries += n_pts
    if twin:
        parts.append(("twin", None, twin))
    leaves = [lf for _, _, lfs in parts for lf in lfs]
    verdict = _overall(leaves)
    out = BoxVerdict("escape_lemma", "safety", verdict, "z3 formulas + automaton + twin", leaves, queries,
                     "; ".join(v.formula for _, v, _ in parts if v is not None))
    for name, v, lfs in parts:
        if v is not None:
            out.notes.append(f"{name}: {v.verdict}" + (f" ({'; '.join(v.notes)})" if v.notes else ""))
        else:
            out.notes.append(f"{name}: {_overall(lfs)}")
    out.notes.append("read from the automaton, for every number: the entries into the escape, the ramp "
                     "flyable, escape_certified => the lemma, the re-aim action keeping an uncertified "
                     "escape: " + ("hold" if not any(n for n, v, _ in parts if v is None and n != "twin")
                                   else "fail (above)"))
    out.notes.append(TWIN_NOTE.format(n=n_pts) + ("" if not twin else f": FAILS at {len(twin)} point(s)"))
    holding = [lf for lf in leaves if lf.verdict in HOLDING]
    if verdict in HOLDING and any(lf.verdict == "statistical" for lf in holding):
        out.verdict = "statistical"
    _confirm(out, point_verdict)
    return out

