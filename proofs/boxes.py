"""Parameter boxes: decide the obligations for every value of some spec numbers in a box.

`ebca check SPEC --box NAME=LO:HI ...` decides each obligation that has a symbolic form by
z3 over the box variables themselves (proofs/box_z3.py: for all x in the box, premises =>
claim, as unsat of box & premises & not claim; a sat model is a witness inside the box, and
bisection guided by z3 locates the failing sub-boxes); escape_lemma by its parts
(proofs/escape_box.py), geofence by its parts (reach and the ground lemma as z3 formulas,
the floor for every number), loss_recovery per integer delta_max with tau_max a z3 term.
The obligations with no symbolic form (a quadrotor's threshold and escape_lemma over a box
of V_L, V_F or A_F: eps from a simulation) and the assumption checks
are run on points of the box (the spec re-read with those numbers,
so every derived value is recomputed by the loader), by branch and bound: a sub-box whose
corners all hold is settled, one with a failing corner is split along its widest side
(relative to the box) down to `max_depth` halvings.

What a corner check proves (proofs/README.md section 15): a predicate that is monotone in
each box variable separately (in either direction) takes its worst value over a box at
one of its corners, so "true at every corner" is "true on the whole box", and "false at
every corner" is "false on the whole box". `CORNER_COMPLETE` lists, per obligation, the
box variables in which each of its conjuncts is shown monotone (the derivations are in
the README); an obligation whose verdict holds at every corner is *decided* on a sub-box
only if every box variable is in its list, otherwise it is *sampled* (corners and the
refinement points: no proof). Only point-mass specs get the decided form: a quadrotor's
tracking error bound (threshold) comes from a simulation of the vehicle.
"""

from __future__ import annotations

import copy
import itertools
import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from ebca.model.spec import SpecError

__all__ = ["PARAMETERS", "CORNER_COMPLETE", "parse_box", "decide_box", "BoxResult", "SubBox",
           "point_verdict", "symbolic_verdicts"]

# box name -> (TOML table path, key, integer?)
PARAMETERS: dict[str, tuple[tuple[str, ...], str, bool]] = {
    "tau_max_s": (("network",), "tau_max_s", False),
    "delta_max": (("network",), "delta_max", True),
    "e_bar_m": (("safety",), "e_bar_m", False),
    "s_bar_m": (("safety",), "s_bar_m", False),
    "deviation_tolerance_m": (("safety",), "deviation_tolerance_m", False),
    "leader_v_max_mps": (("leader",), "v_max_mps", False),
    "follower_v_max_mps": (("follower",), "v_max_mps", False),
    "follower_a_max_mps2": (("follower",), "a_max_mps2", False),
}
_ALL = frozenset(PARAMETERS)
_SPEEDS = frozenset({"leader_v_max_mps", "follower_v_max_mps"})
# Obligation -> the box variables in which each of its conjuncts is monotone (README 15).
# An obligation that does not read a variable is constant (monotone) in it.
CORNER_COMPLETE: dict[str, frozenset[str]] = {
    # e_bar >= C(V_L, V_F, A_F) + eps: C = T int_0^1 max(0, V_L + V_F - 2 V_F S(u)) du rises
    # with V_L, T = 2 V_F S'max / A_F falls with A_F; not shown monotone in V_F
    "threshold": _ALL - {"follower_v_max_mps"},
    # |v| <= max(V_L, leader speed); age error max(worst delay - tau_max, 0): rises with
    # V_L (the leader's own speed fixed), falls with tau_max
    "set_soundness": _ALL,
    # leads c tau_max (c >= 0) against the channel's fixed worst delay, or against tau_max
    "timeliness": _ALL,
    # (d_0 - s_bar - e_bar)/(V_L + V_F) >= round trip + lead_request: each side monotone
    "initial_timeliness": _ALL,
    # (e_bar - tol)/(V_L + V_F) > lead_send = c tau_max: each side monotone
    "feasibility": _ALL,
    "escape_gain": _ALL,  # V_F - V_L > 0
    "universal_rules": _ALL,  # reads no spec number (all tau_max, v_L, delta_max)
    # V_L <= V_F; the plan's speeds <= V_L; cruise <= V_F; braking <= A_F; d_0 >= s_bar + e_bar
    "leader_speed": _ALL,
    "follower_limits": _ALL,
    "initial_state": _ALL,
    # the channel's fixed worst delay (tau_c + bits/rate + jitter) <= tau_max; its loss-run
    # bound (loss rules, random losses) <= delta_max
    "channel": _ALL,
    "leader_accel": _ALL,  # reads a_L,max, the set's kind, the leader's paths: no box variable
}


@dataclass(frozen=True)
class SubBox:
    bounds: dict[str, tuple[float, float]]
    status: str  # "holds" | "fails" | "mixed" (a boundary: both at its corners)
    decided: bool  # holds/fails on the whole sub-box (corner-complete), not just sampled
    point: dict[str, float] | None = None  # a failing point
    failing: tuple[str, ...] = ()  # obligations that fail at it

    def describe(self) -> str:
        box = ", ".join(f"{k} in [{lo:.6g}, {hi:.6g}]" for k, (lo, hi) in self.bounds.items())
        if self.status == "holds":
            return f"{box}: holds ({'decided' if self.decided else 'sampled at its corners'})"
        where = ", ".join(f"{k}={v:.6g}" for k, v in (self.point or {}).items())
        if self.status == "mixed":
            return (f"{box}: boundary, holds at a corner and fails at another "
                    f"({'; '.join(self.failing)} at {where})")
        whole = "on the whole sub-box (decided)" if self.decided else "at a point (sampled)"
        return f"{box}: fails {whole} ({'; '.join(self.failing)} at {where})"


@dataclass
class BoxResult:
    box: dict[str, tuple[float, float]]
    holds: bool  # no evaluated point fails
    decided: bool  # holds on the whole box by corner-completeness (not only sampled)
    sub_boxes: list[SubBox]
    evaluations: int
    max_depth: int
    undecided: dict[str, list[str]] = field(default_factory=dict)  # obligation -> box vars not shown monotone
    symbolic: list = field(default_factory=list)  # box_z3.BoxVerdict per obligation decided by z3
    sampled_only: dict[str, str] = field(default_factory=dict)  # obligation -> why it has no z3 form here

    @property
    def failing(self) -> list[SubBox]:
        return [b for b in self.sub_boxes if b.status != "holds"]

    @property
    def symbolic_holds(self) -> bool:
        """Every z3-decided obligation but the liveness ones holds on the whole box."""
        return all(v.holds for v in self.symbolic if v.kind != "liveness")

    def separation(self) -> str:
        """The separation argument over the box: its premises' box verdicts, conjoined."""
        from .obligations import OPTIONAL_SAFETY_PARTS, SAFETY_PARTS

        by = {v.obligation: v for v in self.symbolic}
        parts = SAFETY_PARTS + tuple(o for o in OPTIONAL_SAFETY_PARTS if o in by)
        bad = [f"{o} ({by[o].verdict}{_where(by[o])})" for o in parts if o in by and not by[o].holds]
        corner_bad = sorted({ob for b in self.failing for ob in b.failing})
        if bad or corner_bad:
            return "not proved on the whole box: " + ", ".join(bad + corner_bad)
        z3_parts = [o for o in SAFETY_PARTS if o in by]
        rest = [o for o in SAFETY_PARTS if o not in by]
        # (timing and liveness verdicts do not enter: late data are covered by the e2 escape)
        if not rest and all(s.status == "holds" and s.decided for s in self.sub_boxes):
            kind = "statistical" if any(by[o].verdict == "statistical" for o in parts) else "proved"
            return (f"{kind} on the whole box (every premise by z3 over the box or for every number, "
                    "assumptions by corners; escape_lemma's planner closure certified by z3 over every "
                    "exact root bracket, proofs/escape_box.py)")
        sampled = sorted(set(rest) | set(self.undecided))
        return (f"{len(z3_parts)} of {len(SAFETY_PARTS)} premises proved on the whole box by z3; "
                f"sampled: {', '.join(sampled) or '-'}")

    def resolution(self) -> dict[str, float]:
        return {k: (hi - lo) / 2 ** self.max_depth for k, (lo, hi) in self.box.items()}

    def summary(self) -> str:
        z3_bad = [v.obligation for v in self.symbolic if not v.holds and v.kind != "liveness"]
        if z3_bad:
            return (f"fails: z3 refutes or cannot decide {', '.join(z3_bad)} on part of the box"
                    + (f"; and {len(self.failing)} failing corner sub-box(es)" if self.failing else ""))
        if self.holds and self.decided:
            return (f"holds on the whole box (decided: {len(self.symbolic)} obligations over the box by z3 "
                    "or a closed form that reads no box number, "
                    f"the rest monotone in each box variable, all {self.evaluations} corner evaluations "
                    "hold)")
        if self.holds:
            return (f"holds at every one of {self.evaluations} sampled points (corners of sub-boxes down "
                    f"to {self.max_depth} halvings); NOT a proof for: "
                    + "; ".join(f"{ob} (not shown monotone in {', '.join(v)})"
                                for ob, v in sorted(self.undecided.items())))
        res = ", ".join(f"{k} {v:.3g}" for k, v in self.resolution().items())
        return (f"fails: {len(self.failing)} failing or boundary sub-box(es) at resolution {res} "
                f"({self.evaluations} evaluations)")

    def to_json(self) -> dict[str, Any]:
        return {"box": {k: list(v) for k, v in self.box.items()}, "holds": self.holds,
                "decided": self.decided, "evaluations": self.evaluations, "max_depth": self.max_depth,
                "undecided": self.undecided, "summary": self.summary(), "separation": self.separation(),
                "symbolic": [v.to_json() for v in self.symbolic], "sampled_only": self.sampled_only,
                "sub_boxes": [{"bounds": {k: list(v) for k, v in b.bounds.items()}, "status": b.status,
                               "decided": b.decided, "point": b.point, "failing": list(b.failing)}
                              for b in self.sub_boxes]}


def _where(v) -> str:
    """A failing premise's failing sub-box hull and witness (with the point obligation's verdict)."""
    from .box_z3 import _fmt_box

    hull = v.failing_hull()
    out = f" within {_fmt_box(hull)}" if hull else ""
    if v.witness:
        out += "; witness " + ", ".join(f"{k}={x:.6g}" for k, x in v.witness.items())
        if v.witness_point_verdict:
            out += f", point obligation there: {v.witness_point_verdict}"
    return out


def parse_box(items: list[str]) -> dict[str, tuple[float, float]]:
    """NAME=LO:HI items; SpecError naming the item for bad syntax, an unknown NAME, a NAME
    given twice, LO > HI, a non-finite number or a non-integer bound of an integer NAME."""
    out: dict[str, tuple[float, float]] = {}
    known = ", ".join(PARAMETERS)
    for item in items:
        name, eq, rng = item.partition("=")
        name = name.strip()
        lo_s, colon, hi_s = rng.partition(":")
        if not eq or not colon:
            raise SpecError("--box", item, "NAME=LO:HI (e.g. tau_max_s=0.1:0.2)", item)
        if name not in PARAMETERS:
            raise SpecError("--box", name or item, f"a box parameter (known: {known})", name or item)
        if name in out:
            raise SpecError("--box", name, "each NAME in one --box only", "given twice")
        try:
            lo, hi = float(lo_s), float(hi_s)
        except ValueError:
            raise SpecError("--box", name, "LO and HI numbers (NAME=LO:HI)", rng) from None
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise SpecError("--box", name, "finite LO and HI", rng)
        if lo > hi:
            raise SpecError("--box", name, "LO <= HI", rng)
        if PARAMETERS[name][2] and (lo != int(lo) or hi != int(hi)):
            raise SpecError("--box", name, "integer LO and HI", rng)
        out[name] = (lo, hi)
    return out


def _spec_at(data: dict[str, Any], source: str, method: str | None, point: dict[str, float]):
    from ebca.model.spec import parse_spec

    d = copy.deepcopy(data)
    d.setdefault("scenario", {})["allow_assumption_violations"] = True  # check, not the loader, judges
    for name, value in point.items():
        tables, key, integer = PARAMETERS[name]
        node = d
        for t in tables:
            node = node.setdefault(t, {})
        node[key] = int(round(value)) if integer else float(value)
    spec = parse_spec(d, f"{source} with " + ", ".join(f"{k}={v:g}" for k, v in point.items()))
    return spec.with_method(method) if method else spec


# point obligation functions by the obligation they certify (their names, where they differ)
_RENAMED = {"prediction_set_sound": "set_soundness", "escape_outruns": "escape_gain"}


def _point_functions() -> dict[str, Any]:
    from .induction import INDUCTION
    from .obligations import OBLIGATIONS, universal_rules
    from .structure import STRUCTURAL

    return {_RENAMED.get(f.__name__, f.__name__): f
            for f in (*OBLIGATIONS, *STRUCTURAL, *INDUCTION, universal_rules)}


def _point_certificates(spec, net, skip: frozenset[str]) -> list:
    """discharge_all's certificates except those in `skip` (decided by z3 over the box), not
    computed at all; escape_lemma reads the point threshold certificate."""
    from .assumptions import assumption_certificates
    from .geofence import geofence
    from .induction import escape_lemma
    from .obligations import honest, threshold

    certs = assumption_certificates(spec) + ([geofence(spec, net)] if "geofence" not in skip else [])
    for name, f in _point_functions().items():
        if name not in skip and not (name == "universal_rules" and spec.method != "proposed"):
            certs.append(f(spec, net))
    if "escape_lemma" not in skip:
        thr = next((c for c in certs if c.obligation == "threshold"), None) or threshold(spec, net)
        certs.append(escape_lemma(spec, net, thr))
    return [honest(c) for c in certs]


class _Evaluator:
    """The obligations not decided by z3 at a point, cached; a point the loader refuses
    fails with its reason."""

    def __init__(self, data, source, method, overrides, skip: frozenset[str] = frozenset()) -> None:
        self.data, self.source, self.method, self.overrides = data, source, method, overrides
        self.skip = skip
        self.cache: dict[tuple, tuple[str, ...]] = {}
        self.point_mass = True
        # a quadrotor's eps is one number on a box over none of box_z3.EPS_READS: the corner
        # argument then holds as for a point mass (set by decide_box)
        self.eps_constant = False

    def failing(self, point: dict[str, float]) -> tuple[str, ...]:
        key = tuple(sorted(point.items()))
        if key not in self.cache:
            from ebca.model.protocol import build_network

            try:
                spec = _spec_at(self.data, self.source, self.method, point)
            except SpecError as exc:
                self.cache[key] = (f"spec refused: {exc}",)
                return self.cache[key]
            if (getattr(spec, "follower_quadrotor", None) is not None or
                    getattr(spec, "leader_quadrotor", None) is not None) and not self.eps_constant:
                self.point_mass = False  # (a quadrotor's eps comes from a simulation: sampled only)
            certs = _point_certificates(spec, build_network(spec, self.overrides), self.skip)
            self.cache[key] = tuple(c.obligation for c in certs if c.kind != "liveness" and not c.holds)
            self.names = [c.obligation for c in certs if c.kind != "liveness"]
        return self.cache[key]


def point_verdict(data: dict[str, Any], source: str, method: str | None, overrides: dict[str, float],
                  obligation: str, point: dict[str, float]) -> str:
    """The point obligation's verdict on the spec re-read at `point` ("spec refused" if the
    loader refuses it)."""
    from ebca.model.protocol import build_network

    try:
        spec = _spec_at(data, source, method, point)
    except SpecError:
        return "spec refused"
    net = build_network(spec, overrides)
    if obligation == "escape_lemma":  # (it reads the threshold's point certificate)
        from .induction import escape_lemma
        from .obligations import threshold

        return escape_lemma(spec, net, threshold(spec, net)).verdict
    if obligation == "geofence":
        from .geofence import geofence

        return geofence(spec, net).verdict
    return _point_functions()[obligation](spec, net).verdict


def _corner_specs(data, source, method, box):
    """The spec at the box's lower and upper corner (the numbers a z3 box check does not
    read are the same at both; the guard readers' one numeric read, event_rule's
    `delta_max > 0`, is monotone in delta_max: both ends cover it)."""
    lo = {k: v[0] for k, v in box.items()}
    hi = {k: v[1] for k, v in box.items()}
    specs = [_spec_at(data, source, method, lo)]
    if hi != lo:
        specs.append(_spec_at(data, source, method, hi))
    return specs


def symbolic_verdicts(data: dict[str, Any], source: str, method: str | None, overrides: dict[str, float],
                      box: dict[str, tuple[float, float]], max_depth: int = 4) -> tuple[list, dict[str, str]]:
    """Every obligation with a symbolic form decided by z3 over the box (proofs/box_z3.py);
    and, for those without one on this spec, why."""
    from ebca.model.protocol import build_network

    from . import box_z3
    from .rules_read import over_box

    try:
        specs = _corner_specs(data, source, method, box)
    except SpecError as exc:
        return [], {"*": f"a corner of the box is refused by the loader: {exc}"}
    spec = specs[0]
    net = build_network(spec, overrides)
    funcs = _point_functions()
    out, none = [], {}

    def confirm(name):
        return lambda pt: point_verdict(data, source, method, overrides, name, {**pt})

    eps_fixed = _constant_quadrotor_eps(specs, box)
    for name in box_z3.FORMULAS:
        f = box_z3.box_formula(name, spec, net) if not (name == "threshold" and eps_fixed is not None) \
            else box_z3._threshold(spec, net, eps_m=eps_fixed)
        if isinstance(f, str):
            none[name] = f
            continue
        out.append(box_z3.decide_formula(f, spec, box, max_depth=max_depth, point_verdict=confirm(name)))
        if name == "threshold" and eps_fixed is not None:
            out[-1].notes.append(f"quadrotor eps = {eps_fixed:.6g} m, one number on the whole box: it "
                                 "reads only V_L, V_F, A_F and the vehicle, none of which the box ranges "
                                 "over (the corners agree)")
    guard_box = {box_z3.SYMBOL[k]: v for k, v in box.items() if box_z3.SYMBOL[k] in
                 ("s_bar", "e_bar", "tau_max", "delta_max")}
    nets = [(sp_, build_network(sp_, overrides)) for sp_ in specs]
    for name in box_z3.GUARD_READERS:
        if name == "universal_rules" and spec.method != "proposed":
            continue
        f = funcs[name]
        probe = f(spec, net)

        def run(b, f=f):
            sub = {box_z3.SYMBOL[k]: v for k, v in b.items() if box_z3.SYMBOL[k] in guard_box}
            with over_box(sub):
                certs = [f(s_, n_) for s_, n_ in nets]
            return next((c for c in certs if not c.holds), certs[0])

        out.append(box_z3.decide_reader(name, probe.kind, run, box, max_depth=max_depth,
                                        point_verdict=confirm(name)))
    out += _fence_and_escape(data, source, method, overrides, box, specs, net, out, none, confirm, max_depth)
    out.append(_loss_recovery_over_box(data, source, method, overrides, box, spec, confirm, max_depth))
    none.update(box_z3.NO_FORM)
    return out, none


def _constant_quadrotor_eps(specs, box) -> float | None:
    """A quadrotor spec's eps where the box ranges over none of the numbers it reads
    (box_z3.EPS_READS): then it is one number on the whole box (the corner specs must agree);
    None for a point mass (its eps is the typed number: the usual path) or a box over them."""
    from ebca.model.vehicle import threshold_tracking_error

    from .box_z3 import EPS_READS

    quad = any(getattr(s, "follower_quadrotor", None) is not None or getattr(s, "leader_quadrotor", None)
               is not None for s in specs)
    if not quad or set(box) & EPS_READS:
        return None
    eps = {float(threshold_tracking_error(s)["used_m"]) for s in specs}
    return eps.pop() if len(eps) == 1 else None


def _fence_and_escape(data, source, method, overrides, box, specs, net, decided, none, confirm, max_depth):
    """escape_lemma (proofs/escape_box.py; needs the threshold's z3 form) and geofence
    (proofs/geofence.geofence_over_box) over the box."""
    from .escape_box import escape_lemma_over_box
    from .geofence import geofence_over_box

    out = [geofence_over_box(specs, net, box, point_verdict=confirm("geofence"), max_depth=max_depth)]
    thr = next((v for v in decided if v.obligation == "threshold"), None)
    if thr is None:
        none["escape_lemma"] = "its threshold premise has no symbolic form here (" + \
            none.get("threshold", "no threshold verdict") + ")"
        return out
    out.append(escape_lemma_over_box(specs[0], net, box, thr, max_depth=max_depth,
                                     point_verdict=confirm("escape_lemma"), corner_specs=specs))
    return out


MAX_INTEGER_VALUES = 64  # delta_max values loss_recovery decides one by one in one sub-box


def _loss_recovery_over_box(data, source, method, overrides, box, spec, confirm, max_depth):
    """loss_recovery for every value in the box: per integer delta_max of the box (its
    counts are integers: exact, one z3 query each, on the spec re-read at that value),
    with tau_max a z3 term over its side (rules_read.over_box; the arrival bound is linear
    in it once delta_max is fixed). It reads no other box number."""
    from ebca.model.protocol import build_network

    from . import box_z3
    from .obligations import Certificate, loss_recovery
    from .rules_read import over_box

    low = {k: lo for k, (lo, _) in box.items()}
    nets: dict[int, tuple] = {}

    def at(dm: int):
        if dm not in nets:
            pt = {k: v for k, v in low.items() if k != "delta_max"}
            pt["delta_max"] = float(dm)
            try:
                sp_ = _spec_at(data, source, method, pt)
            except SpecError as exc:
                nets[dm] = (None, str(exc))
            else:
                nets[dm] = (sp_, build_network(sp_, overrides))
        return nets[dm]

    def decide(dm: int, tau: dict):
        sp_, net_ = at(dm)
        if sp_ is None:
            return None
        with over_box(tau):
            return loss_recovery(sp_, net_)

    def run(b):
        """Every integer delta_max of the sub-box, tau_max over its side; returns the first
        failing certificate and the box names its failure depends on: delta_max when some
        values of the sub-box hold and some fail, tau_max when a failing value's verdict
        differs between the two ends of the tau side (the arrival bound is linear in tau
        once delta_max is fixed, so equal ends mean the whole side)."""
        dlo, dhi = b.get("delta_max", (float(spec.network.delta_max),) * 2)
        values = range(math.ceil(dlo), math.floor(dhi) + 1)
        tau = {"tau_max": b["tau_max_s"]} if "tau_max_s" in b else {}
        fill = {box_z3.SYMBOL[k]: lo for k, (lo, _) in b.items()}
        if len(values) > MAX_INTEGER_VALUES:  # too many to decide one by one: split delta_max first
            return (Certificate("loss_recovery", "", [], "", "unknown", "box", 0.0, kind="liveness",
                                derivation=f"more than {MAX_INTEGER_VALUES} delta_max values in one sub-box"),
                    {"delta_max"}, 0)
        first_bad, good, n, failing = None, 0, 0, []
        for dm in values:
            n += 1
            cert = decide(dm, tau)
            if cert is None:
                cert = Certificate("loss_recovery", "", [], "", "refuted", "loader", 0.0, kind="liveness",
                                   counterexample={**fill, "delta_max": float(dm)})
            if cert.holds:
                good += 1
                last = cert
                continue
            failing.append(dm)
            if first_bad is None:
                first_bad = replace(cert, counterexample={**fill, **(cert.counterexample or {}),
                                                          "delta_max": float(dm)})
        if first_bad is None:
            return last, set(), n
        along = {"delta_max"} if good else set()
        if tau and b["tau_max_s"][0] < b["tau_max_s"][1]:
            for dm in failing:
                ends = [decide(dm, {"tau_max": (x, x)}) for x in b["tau_max_s"]]
                n += 2
                if any(c is not None and c.holds for c in ends):
                    along.add("tau_max_s")
                    break
        return first_bad, along, n

    v = box_z3.decide_reader("loss_recovery", "liveness", run, box, max_depth=max_depth,
                             point_verdict=confirm("loss_recovery"),
                             reads=frozenset({"tau_max", "delta_max"}))
    v.method = "z3 per integer delta_max, tau_max over the box (over_box)"
    v.formula = ("the point obligation's arrival bound with tau_max a z3 term over the box, per "
                 "delta_max value")
    return v


def _corners(bounds: dict[str, tuple[float, float]], integer: dict[str, bool]) -> list[dict[str, float]]:
    axes = []
    for k, (lo, hi) in bounds.items():
        if integer[k]:
            lo, hi = math.floor(lo), math.ceil(hi)
        axes.append([(k, v) for v in sorted({lo, hi})])
    return [dict(c) for c in itertools.product(*axes)]


def decide_box(path: str | Path, box: dict[str, tuple[float, float]], *, method: str | None = None,
               overrides: dict[str, float] | None = None, max_depth: int = 4,
               max_evaluations: int = 200, sample_depth: int = 2) -> BoxResult:
    """z3 over the box for the obligations with a symbolic form, branch and bound on corners
    for the rest (see the module docstring). A sub-box where only sampled obligations hold
    is refined to at most `sample_depth` halvings (more points, still no proof)."""
    p = Path(path)
    data = tomllib.loads(p.read_text())
    symbolic, no_form = symbolic_verdicts(data, str(p), method, dict(overrides or {}), box, max_depth)
    decided_by_z3 = frozenset(v.obligation for v in symbolic)
    ev = _Evaluator(data, str(p), method, dict(overrides or {}), decided_by_z3)
    from .box_z3 import EPS_READS

    ev.eps_constant = not (set(box) & EPS_READS)
    integer = {k: PARAMETERS[k][2] for k in box}
    width = {k: (hi - lo) for k, (lo, hi) in box.items()}
    out: list[SubBox] = []
    stack = [(dict(box), 0)]
    undecided: dict[str, set[str]] = {}
    while stack:
        b, depth = stack.pop()
        corners = _corners(b, integer)
        fails = [(c, ev.failing(c)) for c in corners]
        bad = [(c, f) for c, f in fails if f]
        names = getattr(ev, "names", [])
        if not bad:
            lacking = {ob: sorted(set(b) - CORNER_COMPLETE.get(ob, frozenset())) for ob in names}
            lacking = {ob: v for ob, v in lacking.items() if v and ob != "separation"}
            if not ev.point_mass:
                lacking = {ob: sorted(b) for ob in names if ob != "separation"}
            can_split = depth < min(max_depth, sample_depth) and len(ev.cache) < max_evaluations
            if lacking and can_split:  # sampled only: refine (more points, still no proof)
                stack += [(h, depth + 1) for h in _halves(b, width, integer)]
                continue
            for ob, v in lacking.items():
                undecided.setdefault(ob, set()).update(v)
            out.append(SubBox(b, "holds", decided=not lacking))
            continue
        whole = [ob for ob in set.intersection(*(set(f) for _, f in fails))
                 if ob != "separation" and ev.point_mass and set(b) <= CORNER_COMPLETE.get(ob, frozenset())]
        splittable = depth < max_depth and len(ev.cache) < max_evaluations and any(
            hi - lo > (0.5 if integer[k] else 0.0) for k, (lo, hi) in b.items())
        if whole or not splittable:
            c, f = bad[0]
            out.append(SubBox(b, "fails" if whole or len(bad) == len(fails) else "mixed",
                              decided=bool(whole), point=c, failing=tuple(whole or f)))
            continue
        stack += [(h, depth + 1) for h in _halves(b, width, integer)]
    out.sort(key=lambda s: tuple(s.bounds[k][0] for k in box))
    corners_hold = all(s.status == "holds" for s in out)
    z3_hold = all(v.holds for v in symbolic if v.kind != "liveness")
    z3_decided = all(v.holds for v in symbolic)
    return BoxResult(dict(box), corners_hold and z3_hold,
                     corners_hold and z3_hold and z3_decided and all(s.decided for s in out),
                     _merge(out, box), len(ev.cache), max_depth, {k: sorted(v) for k, v in undecided.items()},
                     symbolic, no_form)


def _halves(b: dict[str, tuple[float, float]], width: dict[str, float], integer: dict[str, bool]):
    """Split along the side widest relative to the box (an integer side at an integer)."""
    k = max(b, key=lambda n: (b[n][1] - b[n][0]) / width[n] if width[n] > 0 else -1.0)
    lo, hi = b[k]
    mid = (lo + hi) / 2
    if integer[k]:
        mid = math.floor(mid)
        left, right = (lo, mid), (mid + 1, hi)
    else:
        left, right = (lo, mid), (mid, hi)
    return [{**b, k: right}, {**b, k: left}]


def _merge(boxes: list[SubBox], box: dict[str, tuple[float, float]]) -> list[SubBox]:
    """Neighbouring holding sub-boxes of a one-variable box joined (shorter reports)."""
    if len(box) != 1:
        return boxes
    (k,) = box
    out: list[SubBox] = []
    for s in boxes:
        prev = out[-1] if out else None
        gap = 1 if PARAMETERS[k][2] else 0  # integer sides abut at the next integer
        if prev and prev.status == s.status == "holds" and prev.decided == s.decided \
                and prev.bounds[k][1] + gap == s.bounds[k][0]:
            out[-1] = SubBox({k: (prev.bounds[k][0], s.bounds[k][1])}, "holds", prev.decided)
            continue
        out.append(s)
    return out
