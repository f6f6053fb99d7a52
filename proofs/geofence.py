"""Obligation: the ground and the geofence box (issue 8, item 4; proofs/README section 3.4).

A conjunction of parts, each with its own verdict:

* nominal: the nominal path is a straight segment, the fence convex: its two ends inside
  (closed form; reads no box number);
* floor kept (a ground), for every number: every flee has d_z >= 0 (planner
  _allowed_direction, executed over a sphere of radial directions), so it sinks only
  during its ramp, by max(0, -v_z0) T (s - Sigma(s)) <= max(0, -v_z0) T / 2 (Sigma(1) = 1/2
  and 0 <= s - Sigma(s) <= 1/2 on [0, 1], z3 on the model's smoothstep); the loader's dip
  (spec.escape_dip_m on symbols) is V_F T / 2; the planner certifies a flee only when
  planner.escape_keeps_floor (evaluated on symbols) holds, which implies the sink stays
  above ground + margin, and holds at every first e2 from a plan (z >= the planner's floor,
  |v_z| <= V_F). So no escape and no chain of re-aims goes below ground + margin;
* reach (a box): within the scenario's horizon H every position the follower can have is
  within V_F H + eps of its start (every plan and flee moves at <= V_F; eps the tracking
  error), above ground + margin - eps with a ground (floor kept): that region must lie in
  the box (a box formula over V_F). An escape lasts as long as a pursuer keeps it going
  (Assumption 1 bounds only the speed), so the claim is for the horizon the simulator and
  the sweep run, not for an unbounded escape: the report says so;
* ground lemma (a ground): the certified cone is cut to d_z >= 0. At a first e2
  |o| >= s_bar + e_bar + r, o = p_F - c. If o_z >= 0 the radial is allowed and the lemma of
  section 3 is unchanged. If the set's centre is h = -o_z > 0 above the follower, the best
  allowed direction is horizontal, d = o_h/|o_h| (the planner's first candidate), with
  o . d = |o_h| >= sqrt(|o|^2 - h^2); the certificate needs that >= s_bar + r + C + eps,
  i.e. h^2 <= (e_bar - C - eps)(2 s_bar + 2 r + e_bar + C + eps), weakest at r = 0. h is
  bounded by reachability: the centre (a leader sample, a communicated plan point or an
  extrapolation at <= V_L) is within V_L t of the leader's start, and the follower on a
  plan is at or above the planner's floor, so h <= z_L(0) + V_L H - (z_min + margin + dip)
  + eps =: h_reach. The part holds iff h_reach <= 0 or (e_bar >= C(s) + eps and h_reach^2
  <= (e_bar - C(s) - eps)(2 s_bar + e_bar + C(s) + eps)) for every ramp phase s (C = max_s
  C(s), the threshold's max form), a box formula over V_L, V_F, A_F, s_bar, e_bar.
  Without such a bound (a leader that may stand straight above the follower) it is refuted,
  truly: with the leader h above and r = 0 no allowed direction is certified.
"""

from __future__ import annotations

import math
import time
from functools import cache
from types import SimpleNamespace

import numpy as np
import sympy as sp
from ebca.model.automaton import Network
from ebca.model.spec import Spec, escape_dip_m, is_planar

from .obligations import Certificate

__all__ = ["geofence", "fence_formulas", "fence_case", "geofence_over_box", "floor_findings"]


def _nominal_margin_m(spec: Spec) -> float:
    """How far the nominal path's ends are inside the fence (>= 0 when the fence holds)."""
    ends = np.array([spec.follower_start_m, spec.follower_destination_m])
    margins = [math.inf]
    if spec.z_min_m is not None:
        margins.append(float(np.min(ends[:, 2])) - (spec.z_min_m + spec.ground_margin_m))
    if spec.geofence_min_m is not None:
        margins.append(float(np.min(ends - np.asarray(spec.geofence_min_m))))
    if spec.geofence_max_m is not None:
        margins.append(float(np.min(np.asarray(spec.geofence_max_m) - ends)))
    return min(margins)


def _q(x: float) -> sp.Rational:
    return sp.Rational(repr(float(x)))


def _eps(spec: Spec) -> float:
    from ebca.model.vehicle import threshold_tracking_error

    return float(threshold_tracking_error(spec)["used_m"])


def _has_box(spec: Spec) -> bool:
    return spec.geofence_min_m is not None or spec.geofence_max_m is not None


def fence_formulas(spec: Spec) -> list:
    """The parts of geofence that read box numbers, as box_z3 Formulas (for all box values
    and all inner variables: premises => not negated): reach (a box) and the ground lemma
    (a ground). Decided by z3 at a point (no box) and over a box alike."""
    from .box_z3 import Formula, P
    from .obligations import escape_closure_symbolic

    out = []
    vl, vf, af, sb, eb = P("V_L"), P("V_F"), P("A_F"), P("s_bar"), P("e_bar")
    H, eps = _q(spec.horizon_s), _q(_eps(spec))
    ground = spec.z_min_m is not None
    floor = (_q(spec.z_min_m) + _q(spec.ground_margin_m)) if ground else None
    if _has_box(spec):
        reach = vf * H + eps
        p0 = [_q(x) for x in spec.follower_start_m]
        outside = []
        for i in range(3):
            if spec.geofence_min_m is not None:
                lowest = p0[i] - reach
                if i == 2 and ground:  # (floor kept: nothing goes below ground + margin - eps)
                    lowest = sp.Max(lowest, floor - eps)
                outside.append(lowest < _q(spec.geofence_min_m[i]))
            if spec.geofence_max_m is not None:
                outside.append(p0[i] + reach > _q(spec.geofence_max_m[i]))
        out.append(Formula("geofence", "safety", (vf > 0,), sp.Or(*outside), (), frozenset({"V_F"}),
                           f"reach: the follower's start +- (V_F H + eps), H = {float(H):g} s, eps = "
                           f"{float(eps):g} m" + (", above ground + margin - eps," if ground else "")
                           + " lies inside the box"))
    if ground:
        sy = escape_closure_symbolic()
        s = sp.Symbol("s")
        ren = {sy["V_L"]: vl, sy["V_F"]: vf, sy["A_F"]: af, sy["s"]: s}
        closure = sp.expand(sy["closure_at_s"].subs(ren))
        dip = sp.nsimplify(sp.sympify(escape_dip_m(SimpleNamespace(follower_v_max_mps=vf,
                                                                   follower_a_max_mps2=af))), rational=True)
        h = _q(spec.leader_start_m[2]) + vl * H - (floor + dip) + eps
        room = eb - closure - eps
        holds = sp.Or(h <= 0, sp.And(room >= 0, h**2 <= room * (2 * sb + eb + closure + eps)))
        out.append(Formula("geofence", "safety", (vl > 0, vf > 0, af > 0, vf >= vl, sb > 0, s >= 0, s <= 1),
                           sp.Not(holds), (s,), frozenset({"V_L", "V_F", "A_F", "s_bar", "e_bar"}),
                           f"ground lemma: h_reach = z_L(0) + V_L H - (z_min + margin + dip) + eps = {h} "
                           "(the set's centre above the follower at a first e2) => h_reach <= 0 or for all s "
                           "in [0,1]: h_reach^2 <= (e_bar - C(s) - eps)(2 s_bar + e_bar + C(s) + eps), "
                           f"e_bar >= C(s) + eps; C(s) = {closure}"))
    return out


def floor_findings(spec: Spec) -> list:
    """The floor kept by every escape and re-aim chain (reads no spec number: see the module
    docstring; decided once per process). Findings of rules_read."""
    del spec
    return list(_floor_findings())


@cache
def _floor_findings() -> tuple:
    from ebca.model.planner import PlannerLimits, _escape_directions, escape_keeps_floor

    from .escape_box import smoothstep_symbolic
    from .induction import _for_all
    from .obligations import _ramp_time_symbolic
    from .rules_read import Finding

    s = sp.Symbol("s")
    S, Sig = smoothstep_symbolic(s)
    out = [Finding(Sig.subs(s, 1) == sp.Rational(1, 2), f"Sigma(1) = {Sig.subs(s, 1)} (= 1/2)"),
           _for_all("a ramp sinks by at most T/2 per unit of sinking speed: 0 <= s - Sigma(s) <= 1/2 "
                    "and 0 <= S(s) <= 1 on [0, 1]", [s >= 0, s <= 1],
                    sp.And(s - Sig >= 0, s - Sig <= sp.Rational(1, 2), S >= 0, S <= 1))]
    V, A = sp.Symbol("V_F", positive=True), sp.Symbol("A_F", positive=True)
    T = _ramp_time_symbolic(V, A)
    dip = sp.nsimplify(sp.sympify(escape_dip_m(SimpleNamespace(follower_v_max_mps=V, follower_a_max_mps2=A))),
                       rational=True)
    out.append(Finding(sp.simplify(dip - V * T / 2) == 0,
                       f"the loader's escape dip spec.escape_dip_m = {dip} = V_F T / 2 (T = {T})"))
    z0, vz, zf, sink = sp.symbols("z0 v_z0 z_floor sink", real=True)
    lim = SimpleNamespace(z_min_m=zf + V * T / 2, v_max_mps=V)  # the planner's floor: ground + margin + dip
    keeps = sp.sympify(escape_keeps_floor(z0, vz, T, lim))
    # the sink of a flee with d_z >= 0 is at most max(0, -v_z0) T (s - Sigma(s)) <= max(0, -v_z0) T/2
    out.append(_for_all("planner.escape_keeps_floor (on symbols) => the ramp's sink stays above ground + "
                        "margin (1e-9 m tolerance)",
                        [keeps, vz >= -V, vz <= V, sink >= 0, sink <= sp.Max(0, -vz) * T / 2],
                        z0 - sink >= zf - sp.Rational(1, 10**9) * 2, f" (test: {keeps})"))
    out.append(_for_all("a first e2 from a plan (z0 >= the planner's floor, |v_z0| <= V_F) passes "
                        "escape_keeps_floor", [z0 >= lim.z_min_m, vz >= -V, vz <= V], keeps))
    # d_z >= 0 for every direction the planner flies above a ground (executed: the code clips)
    lim_num = PlannerLimits(v_max_mps=1.0, a_max_mps2=10.0, a_evasive_mps2=5.0, clearance_required_m=1.0,
                            margin_m=0.1, grid_dt_s=0.05, max_offset_m=1.0, z_min_m=0.0)
    rng = np.random.default_rng(0)
    worst = 0.0
    for radial in rng.normal(size=(200, 3)):
        radial /= np.linalg.norm(radial)
        for _, d in _escape_directions(radial, rng.normal(size=3), lim_num):
            worst = min(worst, float(d[2]))
    out.append(Finding(worst >= 0.0, f"every flee direction above a ground has d_z >= 0 (planner "
                       f"_escape_directions executed on 200 radials x 29 candidates; lowest d_z {worst:g})",
                       None if worst >= 0 else {"d_z": worst}))
    return tuple(out)


def _decide_formulas(spec: Spec, box: dict | None = None, max_depth: int = 4, point_verdict=None):
    from .box_z3 import decide_formula

    return [decide_formula(f, spec, box or {}, max_depth=max_depth, point_verdict=point_verdict)
            for f in fence_formulas(spec)]


def _reach_numbers(spec: Spec) -> dict[str, float]:
    """The figures the report shows (floats; the verdicts come from the exact formulas)."""
    from ebca.model.planner import escape_closure_m

    eps = _eps(spec)
    out: dict[str, float] = {"horizon_s": spec.horizon_s,
                             "reach_m": spec.follower_v_max_mps * spec.horizon_s + eps}
    if spec.z_min_m is not None:
        floor = spec.z_min_m + spec.ground_margin_m + escape_dip_m(spec)
        h = spec.leader_start_m[2] + spec.leader_v_max_mps * spec.horizon_s - floor + eps
        C = escape_closure_m(spec.leader_v_max_mps, spec.follower_v_max_mps, spec.follower_a_max_mps2)
        room = spec.e_bar_m - C - eps
        h_max = math.sqrt(room * (2 * spec.s_bar_m + spec.e_bar_m + C + eps)) if room >= 0 else 0.0
        D = spec.s_bar_m + spec.e_bar_m
        out.update(h_reach_m=h, h_allowed_m=h_max, closure_m=C,
                   best_projection_m=math.sqrt(max(D * D - max(h, 0.0) ** 2, 0.0)),
                   needed_m=spec.s_bar_m + C + eps)
    if _has_box(spec):
        p = np.asarray(spec.follower_start_m, dtype=float)
        lo = np.asarray(spec.geofence_min_m if spec.geofence_min_m is not None else [-math.inf] * 3)
        hi = np.asarray(spec.geofence_max_m if spec.geofence_max_m is not None else [math.inf] * 3)
        walls = np.concatenate([p - lo, hi - p])
        if spec.z_min_m is not None and spec.geofence_min_m is not None:
            walls[2] = math.inf if lo[2] <= spec.z_min_m + spec.ground_margin_m - eps else walls[2]
        nearest = float(np.min(walls))
        out.update(nearest_wall_m=nearest,
                   escape_leaves_box_by_s=max(nearest - eps, 0.0) / spec.follower_v_max_mps)
    return out


def geofence(spec: Spec, net: Network) -> Certificate:
    """Ground and box: the nominal path inside, the floor kept by every escape, the box
    out of reach within the horizon, the escape lemma with the ground (module docstring)."""
    del net  # the fence is the spec's; the rules do not depend on it
    t0 = time.perf_counter()
    ground = spec.z_min_m is not None
    box = _has_box(spec)
    nominal_margin = _nominal_margin_m(spec)
    premises = [
        "the nominal path is a straight segment; the fence (half-space above ground + margin, "
        "box) is convex, so the segment is inside when its ends are",
        "every evasive plan, re-timing and hand-over is checked against the fence on the "
        "planner's grid and infeasible when it leaves it (model/planner.py inside_geofence)",
        "Assumption 1 bounds only the leader's speed: it may come from any direction, above too; "
        "every communicated plan and set centre moves at <= V_L from the leader's start",
    ]
    details: dict[str, object] = {"planar": is_planar(spec), "ground": ground, "box": box,
                                  "nominal_margin_m": nominal_margin}
    claim = "the follower stays inside the fence and the escape lemma closes with the fence"
    if nominal_margin < 0:
        return Certificate("geofence", "ground and geofence", premises, claim, "refuted",
                           "closed form", time.perf_counter() - t0, margin=nominal_margin,
                           margin_unit="m", counterexample={"nominal_margin_m": nominal_margin},
                           derivation="the nominal path's ends are outside the fence",
                           details=details)
    if not ground and not box:
        return Certificate(
            "geofence", "ground and geofence", premises, claim, "proved", "closed form",
            time.perf_counter() - t0, margin=None, margin_unit="",
            derivation="no ground and no box declared (a planar spec's default: a 2-D problem); the "
                       "escape cone is unrestricted and the lemma of section 3 applies unchanged",
            details=details)
    parts: list[tuple[str, str]] = []  # (part, verdict)
    why: list[str] = []
    if ground:
        premises.append(f"ground z_min = {spec.z_min_m:g} m, margin {spec.ground_margin_m:g} m: "
                        "escape directions restricted to d_z >= 0; a re-aim that could sink below is refused")
        fl = floor_findings(spec)
        bad = [f for f in fl if not f.ok]
        kind = "unknown" if any(f.unknown for f in bad) else "refuted" if bad else "proved"
        parts.append(("floor kept", kind))
        why += [f.what for f in bad]
        details["floor_rules_read"] = [f.what for f in fl if f.ok]
    numbers = _reach_numbers(spec)
    details.update(numbers)
    for v in _decide_formulas(spec):
        name = v.formula.split(":")[0]
        parts.append((name, v.verdict))
        if not v.holds:
            why.append(f"{name}: {v.verdict} ({v.formula})")
    details["parts"] = dict(parts)
    verdicts = {v for _, v in parts}
    verdict = next((k for k in ("refuted", "unknown", "vacuous") if k in verdicts), "proved")
    margin, unit, cex = None, "", None
    if ground and "h_reach_m" in numbers:
        margin = numbers["h_allowed_m"] - numbers["h_reach_m"] if numbers["h_reach_m"] > 0 else None
        unit = "m (h_allowed, how far the set's centre may be above the follower, minus h_reach)" \
            if margin is not None else ""
    if verdict != "proved":
        keys = ("h_reach_m", "h_allowed_m", "best_projection_m", "needed_m", "escape_leaves_box_by_s",
                "reach_m", "nearest_wall_m")
        cex = {k: numbers[k] for k in keys if k in numbers}
        if margin is None and box and dict(parts).get("reach") not in (None, "proved"):
            margin, unit = -numbers["escape_leaves_box_by_s"], "s (an escape may reach the box's wall within)"
    if verdict != "proved":
        details["broken"] = _broken_parts(spec, dict(parts), numbers, why)
    derivation = ("; ".join(f"{n}: {v}" for n, v in parts) + ". The box claim is for the scenario's horizon "
                  f"H = {spec.horizon_s:g} s (an escape lasts as long as a pursuer keeps it going)."
                  + (" Failing: " + "; ".join(why) if why else ""))
    return Certificate("geofence", "ground and geofence", premises, claim, verdict,
                       "z3 (closed forms, smoothstep, planner on symbols)", time.perf_counter() - t0,
                       margin=margin, margin_unit=unit, counterexample=cex, derivation=derivation,
                       details=details)


def _broken_parts(spec: Spec, parts: dict[str, str], numbers: dict[str, float], why: list[str]) -> list[str]:
    """What `ebca check` prints for a geofence that does not hold: each failing part with its
    numbers and the spec keys that would fix it (red team VII: the bare claim named neither)."""
    out = []
    if parts.get("floor kept") not in (None, "proved"):
        out += [w for w in why if not w.startswith(("reach", "ground lemma"))]
    if parts.get("reach") not in (None, "proved"):
        eps = _eps(spec)
        h_ok = max(numbers["nearest_wall_m"] - eps, 0.0) / spec.follower_v_max_mps
        out.append(f"reach ({parts['reach']}): an escape can carry the follower V_F H + eps = "
                   f"{numbers['reach_m']:.4g} m within the horizon, but the nearest wall is "
                   f"{numbers['nearest_wall_m']:.4g} m from follower.start_m; widen "
                   f"safety.geofence_min_m / geofence_max_m to the start +- {numbers['reach_m']:.4g} m, or "
                   f"shorten scenario.horizon_s to <= {h_ok:.4g} s (or lower follower.v_max_mps)")
    if parts.get("ground lemma") not in (None, "proved"):
        out.append(f"ground lemma ({parts['ground lemma']}): the leader may be h_reach = "
                   f"{numbers['h_reach_m']:.4g} m above the follower's lowest escape height within the "
                   f"horizon (leader.start_m z + V_L H - ground - margin - dip), the escape above a ground "
                   f"covers {numbers['h_allowed_m']:.4g} m; raise safety.e_bar_m, shorten "
                   f"scenario.horizon_s, start the leader lower or lower leader.v_max_mps (a lower "
                   f"safety.z_min_m makes h_reach larger, not smaller)")
    return out or list(why)


def fence_case(spec: Spec) -> tuple[str, float]:
    """Which parts geofence has, and the nominal margin it compares: "outside" (the nominal
    path's ends are outside the fence: refuted), "none" (proved), else "ground", "box" or
    "ground+box". Both read only the fence's geometry, the start and the destination: no
    number a parameter box ranges over (proofs/boxes.PARAMETERS)."""
    margin = _nominal_margin_m(spec)
    if margin < 0:
        return "outside", margin
    parts = [n for n, on in (("ground", spec.z_min_m is not None), ("box", _has_box(spec))) if on]
    return ("+".join(parts) or "none"), margin


def geofence_over_box(specs: list[Spec], net: Network, box: dict[str, tuple[float, float]],
                      point_verdict=None, max_depth: int = 4):
    """geofence for every value in the box: the case and the nominal margin read no box
    number (the corner specs must agree); the floor findings read no spec number (decided
    once); reach and the ground lemma are box formulas decided by z3 over the box."""
    from .box_z3 import BoxVerdict, Leaf, _confirm, _overall

    cases = [fence_case(s) for s in specs]
    centre = {k: (lo + hi) / 2 for k, (lo, hi) in box.items()}
    case, margin = cases[0]
    if len({c for c, _ in cases}) != 1:
        leaf = Leaf(dict(box), "unknown", note="the fence's case differs between the box's corners")
        out = BoxVerdict("geofence", "safety", "unknown", "closed form", [leaf], len(specs), "")
        return out
    if case in ("outside", "none"):
        v = "refuted" if case == "outside" else "proved"
        leaf = Leaf(dict(box), v, None if v == "proved" else dict(centre), whole=True)
        out = BoxVerdict("geofence", "safety", v, "closed form (reads no box number)", [leaf], len(specs),
                         f"case {case!r} of geofence (nominal margin {margin:.4g} m)")
        _confirm(out, point_verdict)
        return out
    leaves, queries, notes, texts = [], 0, [], []
    if specs[0].z_min_m is not None:
        fl = floor_findings(specs[0])
        queries += len(fl)
        bad = [f for f in fl if not f.ok]
        kind = "unknown" if any(f.unknown for f in bad) else "refuted"
        if bad:
            leaves.append(Leaf(dict(box), kind, dict(centre), whole=kind == "refuted", note="; ".join(
                f.what for f in bad)))
        notes.append("floor kept (for every number): " + ("holds" if not bad else "fails: " +
                                                           "; ".join(f.what for f in bad)))
    from .box_z3 import EPS_READS, QUAD_EPS_NOTE

    quad = any(getattr(s, "follower_quadrotor", None) is not None or
               getattr(s, "leader_quadrotor", None) is not None for s in specs)
    if quad and set(box) & EPS_READS:  # (eps differs across the box: no constant to decide with)
        leaves.append(Leaf(dict(box), "unknown", note=QUAD_EPS_NOTE))
        notes.append("reach and ground lemma: " + QUAD_EPS_NOTE)
    for v in ([] if quad and set(box) & EPS_READS else _decide_formulas(specs[0], box, max_depth)):
        queries += v.queries
        leaves += v.leaves
        texts.append(v.formula)
        extra = f" ({'; '.join(v.notes)})" if v.notes else ""
        notes.append(f"{v.formula.split(':')[0]}: {v.verdict}{extra}")
    notes.append(f"the box claim is for the horizon H = {specs[0].horizon_s:g} s")
    out = BoxVerdict("geofence", "safety", _overall(leaves), "z3 formulas + floor rules", leaves, queries,
                     f"case {case!r}: " + "; ".join(texts))
    out.notes += notes
    _confirm(out, point_verdict)
    return out
