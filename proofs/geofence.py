"""Obligation: the ground and the geofence box (issue 8, item 4; proofs/README section 3.4).

What is shown (closed forms, no solver needed):

* the nominal path stays above ground + margin and inside the box: its two ends do
  (the loader checks them) and a straight segment between two points of a convex
  region stays in it;
* every evasive plan and hand-over is *constrained* to the fence by the planner (a
  candidate leaving it is infeasible), so the fence can only be left by an escape;
* the escape: without a ground the certified cone is the paper's, and the escape lemma
  closes unchanged (proofs/README section 3). With a ground the planner flies only
  directions with d_z >= 0 (a flee never ends by itself, so a descending one reaches
  every ground). The projection certificate (p_F - c) . d >= s_bar + r + C then needs
  a d with d_z >= 0 near the radial; the best such d gives |o_h| (the horizontal part
  of o = p_F - c) when the follower is below the set's centre. A leader directly above
  the follower (o_h = 0, |o| = s_bar + e_bar + r, allowed by Assumption 1, which bounds
  only the speed) leaves no certified direction: the lemma does NOT close with a ground
  in general, and the verdict is "refuted" with that counterexample. It closes under
  the extra premise that the leader is never above the follower at an e2 (o_z >= 0),
  stated in the certificate.
* a box: an escape at v_F,max leaves every bounded box after extent / v_F,max, and a
  pursuer (Assumption 1 allows one) can keep the follower in the escape for longer, so
  an escape cannot be certified inside a box: "refuted", with the exit time.
"""

from __future__ import annotations

import math
import time

import numpy as np
from ebca.model.automaton import Network
from ebca.model.planner import escape_closure_m
from ebca.model.spec import Spec, is_planar

from .obligations import Certificate

__all__ = ["geofence"]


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


def geofence(spec: Spec, net: Network) -> Certificate:
    """Ground and box: the nominal path inside, every plan inside, the escape lemma with them."""
    del net  # the fence is the spec's; the rules do not depend on it
    t0 = time.perf_counter()
    ground = spec.z_min_m is not None
    box = spec.geofence_min_m is not None or spec.geofence_max_m is not None
    nominal_margin = _nominal_margin_m(spec)
    premises = [
        "the nominal path is a straight segment; the fence (half-space above ground + margin, "
        "box) is convex, so the segment is inside when its ends are",
        "every evasive plan, re-timing and hand-over is checked against the fence on the "
        "planner's grid and infeasible when it leaves it (model/planner.py inside_geofence)",
        "Assumption 1 bounds only the leader's speed: it may come from any direction, above too",
    ]
    details: dict[str, object] = {"planar": is_planar(spec), "ground": ground, "box": box,
                                  "nominal_margin_m": nominal_margin}
    if ground:
        premises.append(f"ground z_min = {spec.z_min_m:g} m, margin {spec.ground_margin_m:g} m: "
                        "escape directions restricted to d_z >= 0")
    claim = "the follower stays inside the fence and the escape lemma closes with the fence"
    if nominal_margin < 0:
        return Certificate("geofence", "ground and geofence", premises, claim, "refuted",
                           "closed form", time.perf_counter() - t0, margin=nominal_margin,
                           margin_unit="m", counterexample={"nominal_margin_m": nominal_margin},
                           derivation="the nominal path's ends are outside the fence",
                           details=details)
    if box:
        lo = np.asarray(spec.geofence_min_m if spec.geofence_min_m is not None else [-math.inf] * 3)
        hi = np.asarray(spec.geofence_max_m if spec.geofence_max_m is not None else [math.inf] * 3)
        p = np.asarray(spec.follower_start_m)
        # the direction with the farthest wall still meets one: exit time <= max wall distance / v_F
        walls = np.concatenate([p - lo, hi - p])
        finite = walls[np.isfinite(walls)]
        extent = float(np.max(finite)) if finite.size else math.inf
        exit_s = extent / spec.follower_v_max_mps
        return Certificate(
            "geofence", "ground and geofence", premises, claim, "refuted", "closed form",
            time.perf_counter() - t0, margin=-exit_s, margin_unit="s (an escape leaves the box within)",
            counterexample={"farthest_wall_m": extent, "escape_leaves_box_by_s": exit_s},
            derivation="an escape flies at v_F,max until the follower has a certified plan; a "
                       "pursuing leader (allowed by Assumption 1) keeps it escaping, and a flight at "
                       f"v_F,max = {spec.follower_v_max_mps:g} m/s leaves a box whose farthest wall is "
                       f"{extent:.3g} m away within {exit_s:.3g} s. The planner keeps every other "
                       "plan inside and prefers escape directions that stay inside longest.",
            details=details)
    if not ground:
        return Certificate(
            "geofence", "ground and geofence", premises, claim, "proved", "closed form",
            time.perf_counter() - t0, margin=None, margin_unit="",
            derivation="no ground and no box declared (a planar spec's default: a 2-D problem); the "
                       "escape cone is unrestricted and the lemma of section 3 applies unchanged",
            details=details)
    # a ground: the cone restricted to d_z >= 0
    r = 0.0
    C = escape_closure_m(spec.leader_v_max_mps, spec.follower_v_max_mps, spec.follower_a_max_mps2)
    D = spec.s_bar_m + spec.e_bar_m + r  # a first e2: dist(p_F, P_L) = s_bar + e_bar
    need = spec.s_bar_m + r + C + spec.tracking_error_bound_m
    best_projection = 0.0  # leader straight above: every d with d_z >= 0 has o . d <= 0
    return Certificate(
        "geofence", "ground and geofence", premises + [
            "holds (section 3.4) if additionally the leader is never above the follower at an e2 "
            "(then the radial direction has d_z >= 0 and the lemma is unchanged)"],
        claim, "refuted", "closed form", time.perf_counter() - t0,
        margin=best_projection - need, margin_unit="m (best certified projection minus the need)",
        counterexample={"leader_above_follower_m": D, "horizontal_offset_m": 0.0,
                        "best_projection_m": best_projection, "needed_m": need},
        derivation="o = p_F - c = (0, 0, -(s_bar + e_bar + r)): max over d_z >= 0 of o . d = 0 < "
                   f"s_bar + r + C = {need:.4g} m, so no direction is certified; descending "
                   "directions reach the ground while a pursuer keeps the follower escaping. With "
                   "o_z >= 0 the radial is allowed and o . d = |o| >= s_bar + e_bar + r >= need.",
        details=details)


def fence_case(spec: Spec) -> tuple[str, float]:
    """Which branch geofence's verdict takes, and the nominal margin it compares: "outside"
    (the nominal path's ends are outside the fence: refuted), "box" (refuted), "none"
    (proved), "ground" (refuted). Both read only the fence's geometry, the start and the
    destination: no number a parameter box ranges over (proofs/boxes.PARAMETERS)."""
    margin = _nominal_margin_m(spec)
    if margin < 0:
        return "outside", margin
    if spec.geofence_min_m is not None or spec.geofence_max_m is not None:
        return "box", margin
    return ("ground" if spec.z_min_m is not None else "none"), margin


def geofence_over_box(specs: list[Spec], net: Network, box: dict[str, tuple[float, float]],
                      point_verdict=None):
    """geofence for every value in the box: its verdict is fixed by fence_case, which reads
    no box number, so the verdict at the box's corner specs (they must agree) is the
    verdict on the whole box; the margins (which do read V_F, s_bar, e_bar, the closure)
    are reported at both corners."""
    from .box_z3 import BoxVerdict, Leaf, _confirm

    cases = [fence_case(s) for s in specs]
    certs = [geofence(s, net) for s in specs]
    centre = {k: (lo + hi) / 2 for k, (lo, hi) in box.items()}
    if len({c for c, _ in cases}) != 1 or len({c.verdict for c in certs}) != 1:
        leaf = Leaf(dict(box), "unknown", note="the fence's case differs between the box's corners")
    else:
        v = certs[0].verdict
        leaf = Leaf(dict(box), v, None if v in ("proved", "statistical") else dict(centre), whole=True)
    out = BoxVerdict("geofence", "safety", leaf.verdict, "closed form (reads no box number)", [leaf],
                     len(specs), f"case {cases[0][0]!r} of geofence (nominal margin {cases[0][1]:.4g} m): "
                     + certs[0].derivation)
    margins = [c.margin for c in certs if c.margin is not None]
    if margins:
        at = ", ".join(f"{m:.4g}" for m in margins)
        out.notes.append(f"margin at the box's lower and upper corner: {at} {certs[0].margin_unit}")
    _confirm(out, point_verdict)
    return out
