"""`ebca check --box NAME=LO:HI`: obligations decided over a box of spec numbers, the failing
sub-box located, bad input refused before any work (proofs/boxes.py)."""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import replace
from functools import cache
from pathlib import Path

import pytest
import sympy as sp
from ebca.model import planner
from ebca.model.automaton import sym
from ebca.model.planner import escape_closure_m
from ebca.model.protocol import build_network
from ebca.model.spec import SpecError, load_spec
from ebca.proofs.box_z3 import SYMBOL, box_formula, decide_formula, decide_reader
from ebca.proofs.boxes import (
    CORNER_COMPLETE,
    PARAMETERS,
    _corners,
    _halves,
    decide_box,
    parse_box,
    point_verdict,
)
from ebca.proofs.obligations import HOLDING, receipt_rule
from ebca.proofs.rules_read import ESCAPE, over_box, spec_env
from ebca.proofs.z3expr import exact_real
from ebca.spec import SCENARIOS
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ebca.cli import main

PAPER3 = SCENARIOS / "paper-3.toml"


def test_a_box_that_holds(capsys, tmp_path):
    # e_bar in [0.45, 0.5]: above the closure C = 0.384 m, spacing (e_bar - tol)/(V_L + V_F) > tau_max
    report = tmp_path / "r.json"
    assert main(["check", "paper-3", "--no-sweep", "--box", "e_bar_m=0.45:0.5", "--box-depth", "0",
                 "--json", str(report)]) == 0
    box = json.loads(report.read_text())["box"]
    assert box["holds"] and box["decided"] and box["evaluations"] == 2
    assert box["box"] == {"e_bar_m": [0.45, 0.5]}
    z3_verdicts = {v["obligation"]: v["verdict"] for v in box["symbolic"]}
    # decided over the whole box, not sampled: escape_lemma, geofence, loss_recovery too
    for name in ("threshold", "feasibility", "receipt_rule", "escape_lemma", "geofence", "loss_recovery"):
        assert z3_verdicts[name] == "proved", name
    assert not box["undecided"] and not box["sampled_only"]
    assert box["separation"].startswith("proved on the whole box")
    out = capsys.readouterr().out
    assert "z3 threshold: proved over the box" in out and "z3 escape_lemma: proved over the box" in out
    assert "separation over the box: proved on the whole box" in out
    # no sampled step left: the planner's closure is certified (an exact root bracket, z3 on its bound)
    assert "the one sampled step" not in out and "closure certified: proved" in out
    assert "closure certified by z3" in box["separation"]


def test_the_upper_part_of_a_tau_box_fails_and_the_boundary_is_located():
    spec = load_spec(PAPER3)
    r = decide_box(PAPER3, {"tau_max_s": (0.15, 0.4)}, max_depth=2)
    assert not r.holds and "feasibility" in r.summary()
    # feasibility fails exactly from (e_bar - tol)/(V_L + V_F) on (the automaton's send lead tau_max)
    boundary = (spec.e_bar_m - spec.deviation_tolerance_m) / (spec.leader_v_max_mps + spec.follower_v_max_mps)
    feas = next(v for v in r.symbolic if v.obligation == "feasibility")
    assert feas.verdict == "refuted" and feas.method == "z3 formula"
    holds = [lf for lf in feas.leaves if lf.verdict == "proved"]
    bad = feas.failing
    assert holds and holds[0].bounds["tau_max_s"][0] == 0.15
    assert all(lf.bounds["tau_max_s"][1] <= boundary for lf in holds)
    assert all(lf.bounds["tau_max_s"][1] >= boundary for lf in bad)
    edge = next(lf for lf in bad if lf.bounds["tau_max_s"][0] <= boundary <= lf.bounds["tau_max_s"][1])
    assert edge.bounds["tau_max_s"][1] - edge.bounds["tau_max_s"][0] == pytest.approx(0.25 / 4)
    assert max(lf.bounds["tau_max_s"][1] for lf in bad) == 0.4
    lo, hi = feas.failing_hull()["tau_max_s"]
    assert lo <= boundary and hi == 0.4
    # the witness lies in the failing part, and the point obligation is refuted there
    assert boundary <= feas.witness["tau_max_s"] <= 0.4 and feas.witness_point_verdict == "refuted"
    # feasibility is a timing obligation (late data are covered by the e2 escape): the
    # separation argument still holds on the whole box, escape lemma included
    assert r.separation().startswith("proved on the whole box"), r.separation()


def test_a_box_below_the_threshold_names_the_failing_premises_with_witnesses():
    r = decide_box(PAPER3, {"e_bar_m": (0.3, 0.35)}, max_depth=0)
    sep = r.separation()
    assert sep.startswith("not proved on the whole box")
    for name in ("threshold (refuted within e_bar_m in [0.3, 0.35]", "escape_lemma (refuted within e_bar_m"):
        assert name in sep, sep
    assert sep.count("point obligation there: refuted") >= 2


@pytest.mark.parametrize("item, what", [
    ("tau_max_s", "NAME=LO:HI"), ("tau_max_s=0.1", "NAME=LO:HI"), ("speed=0:1", "a box parameter"),
    ("tau_max_s=0.3:0.1", "LO <= HI"), ("tau_max_s=a:0.2", "LO and HI numbers"),
    ("delta_max=0.5:2", "integer"), ("e_bar_m=0:inf", "finite"),
])
def test_bad_box_input_is_exit_2_naming_the_item(item, what, capsys):
    assert main(["check", "paper-3", "--no-sweep", "--box", item]) == 2
    err = capsys.readouterr().err
    assert "--box" in err and what in err


def test_a_name_given_twice_is_refused():
    with pytest.raises(SpecError, match="given twice"):
        parse_box(["e_bar_m=0.4:0.5", "e_bar_m=0.45:0.5"])


@given(st.sampled_from(sorted(PARAMETERS)), st.integers(0, 50), st.integers(0, 50))
def test_parse_box_accepts_ordered_bounds_and_refuses_reversed(name, a, b):
    lo, hi = sorted((a, b))
    assert parse_box([f"{name}={lo}:{hi}"]) == {name: (float(lo), float(hi))}
    if lo < hi:
        with pytest.raises(SpecError):
            parse_box([f"{name}={hi}:{lo}"])


@given(st.integers(0, 6), st.integers(0, 6))
def test_integer_sides_split_at_integers_and_cover_the_box(a, b):
    lo, hi = sorted((a, b))
    box = {"delta_max": (float(lo), float(hi)), "e_bar_m": (0.4, 0.5)}
    integer = {"delta_max": True, "e_bar_m": False}
    width = {k: v[1] - v[0] for k, v in box.items()}
    halves = _halves(box, width, integer)
    cover = set()
    for h in halves:
        dlo, dhi = h["delta_max"]
        assert dlo == int(dlo) and dhi == int(dhi) and dlo <= dhi
        cover |= set(range(int(dlo), int(dhi) + 1))
        assert all(c["delta_max"] == int(c["delta_max"]) for c in _corners(h, integer))
    if hi > lo:
        assert cover == set(range(lo, hi + 1))


@given(st.floats(0.2, 2.0), st.floats(0.05, 0.95), st.floats(1.0, 30.0), st.floats(1.01, 2.0))
def test_the_closure_is_monotone_where_the_threshold_is_declared_corner_complete(vf, share, af, k):
    """threshold: e_bar >= C + eps is claimed monotone in V_L (C rises) and A_F (C falls)."""
    vl = share * vf
    assert {"leader_v_max_mps", "follower_a_max_mps2"} <= CORNER_COMPLETE["threshold"]
    c = escape_closure_m(vl, vf, af)
    assert escape_closure_m(min(vl * k, vf), vf, af) >= c - 1e-12
    assert escape_closure_m(vl, vf, af * k) <= c + 1e-12
    assert math.isfinite(c)


# --------------------------------------------------------------------------- z3 over the box
_DATA = tomllib.loads(PAPER3.read_text())
_BOXES = settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


@cache
def _paper3():
    spec = load_spec(PAPER3)
    return spec, build_network(spec)


def _point(name, pt, net=None):
    if net is None:
        return point_verdict(_DATA, str(PAPER3), None, {}, name, pt)
    from ebca.proofs.boxes import _point_functions, _spec_at

    return _point_functions()[name](_spec_at(_DATA, str(PAPER3), None, pt), net).verdict


def _inside(pt, box):
    return set(pt) == set(box) and all(lo <= pt[k] <= hi for k, (lo, hi) in box.items())


def _interval(lo, hi):
    return st.tuples(st.floats(lo, hi), st.floats(lo, hi)).map(lambda t: tuple(sorted(t)))


def _agree(v, box, data, name, net=None):
    """proved => the point obligation holds at drawn points of the box; refuted (or vacuous
    somewhere) => a witness inside the box at which the point obligation does not hold."""
    assert v.verdict != "unknown", v.describe()
    if v.holds:
        for _ in range(3):
            pt = {k: data.draw(st.integers(int(lo), int(hi)).map(float) if PARAMETERS[k][2] else
                               st.floats(lo, hi), label=k) for k, (lo, hi) in box.items()}
            assert _point(name, pt, net) in HOLDING, (pt, v.describe())
    else:
        assert v.witness is not None and _inside(v.witness, box), v.describe()
        assert v.witness_point_verdict not in HOLDING, v.describe()
        assert _point(name, v.witness, net) == v.witness_point_verdict
        for lf in v.failing:  # each z3 model lies in its own sub-box
            if lf.witness:
                assert _inside(lf.witness, lf.bounds)


@_BOXES
@given(name=st.sampled_from(["feasibility", "timeliness", "initial_timeliness", "set_soundness",
                             "escape_gain"]),
       e_bar=_interval(0.2, 0.9), tau=_interval(0.02, 0.3), v_l=_interval(0.3, 1.4),
       losses=st.tuples(st.integers(0, 3), st.integers(0, 3)).map(sorted), data=st.data())
def test_z3_box_verdicts_agree_with_the_point_obligation(name, e_bar, tau, v_l, losses, data):
    spec, net = _paper3()
    # (delta_max: an integer none of these reads; it must not turn the query into integer arithmetic)
    box = {"e_bar_m": e_bar, "tau_max_s": tau, "leader_v_max_mps": v_l,
           "delta_max": (float(losses[0]), float(losses[1]))}
    v = decide_formula(box_formula(name, spec, net), spec, box, max_depth=2,
                       point_verdict=lambda pt: _point(name, pt))
    _agree(v, box, data, name)


def _weaken_eqn7(net, cap_m):
    """(7) escapes only while d_now <= s_bar + Min(e_bar, cap): a bug that shows only for
    e_bar above cap (a point check at a small e_bar misses it; the box must not)."""
    out = []
    for a in net.automata:
        edges = tuple(replace(e, guard=e.guard.subs(sym("e_bar"), sp.Min(sym("e_bar"), cap_m)))
                      if e.trigger == "?data" and e.target == ESCAPE else e for e in a.edges)
        out.append(replace(a, edges=edges))
    return replace(net, automata=tuple(out))


@_BOXES
@given(e_bar=_interval(0.2, 0.9), s_bar=_interval(0.3, 0.9), cap=st.sampled_from([0.35, 0.5, 0.7]),
       data=st.data())
def test_a_guard_mutant_flips_the_box_verdict_exactly_where_the_box_reaches_it(e_bar, s_bar, cap, data):
    spec, net = _paper3()
    box = {"e_bar_m": e_bar, "s_bar_m": s_bar}
    bad_net = _weaken_eqn7(net, cap)

    def run(b, n):
        with over_box({SYMBOL[k]: v for k, v in b.items()}):
            return receipt_rule(spec, n)

    real = decide_reader("receipt_rule", "safety", lambda b: run(b, net), box, max_depth=2)
    assert real.verdict == "proved"
    mutant = decide_reader("receipt_rule", "safety", lambda b: run(b, bad_net), box, max_depth=2,
                           point_verdict=lambda pt: _point("receipt_rule", pt, bad_net))
    assert mutant.verdict == ("refuted" if e_bar[1] > cap else "proved"), mutant.describe()
    _agree(mutant, box, data, "receipt_rule", bad_net)
    if mutant.verdict == "refuted":  # the failing part is above the cap only
        assert all(lf.bounds["e_bar_m"][1] > cap for lf in mutant.failing)
        assert all(lf.bounds["e_bar_m"][1] <= cap for lf in mutant.leaves if lf.verdict == "proved")


def test_a_ramp_time_mutant_flips_the_threshold_box_verdict(monkeypatch):
    """planner.flee_ramp_time_s is what the threshold formula reads (on symbols): 1.5x the
    ramp makes C = 0.576 m > e_bar on all of [0.45, 0.5]; the real one proves the box."""
    spec, net = _paper3()
    box = {"e_bar_m": (0.45, 0.5)}
    real = decide_formula(box_formula("threshold", spec, net), spec, box, max_depth=0)
    assert real.verdict == "proved"
    ramp = planner.flee_ramp_time_s
    monkeypatch.setattr(planner, "flee_ramp_time_s", lambda v, a: 1.5 * ramp(v, a))
    bad = decide_formula(box_formula("threshold", spec, net), spec, box, max_depth=0,
                         point_verdict=lambda pt: _point("threshold", pt))
    assert bad.verdict == "refuted" and _inside(bad.witness, box)
    assert bad.witness_point_verdict == "refuted"


@given(lo=st.floats(-5, 5), width=st.floats(0, 3), x=st.floats(-10, 10))
def test_over_box_terms_range_exactly_over_the_interval(lo, width, x):
    import z3

    hi = lo + width
    with over_box({"e_bar": (lo, hi)}):
        term = spec_env(_paper3()[0])["e_bar"]
    s = z3.Solver()
    s.add(term == exact_real(x))
    assert (s.check() == z3.sat) == (lo <= x <= hi)


def test_a_box_where_the_premises_cannot_hold_is_vacuous_not_proved():
    """V_L > V_F: no ramp phase s solves 2 V_F S(s) = V_L + V_F, so the threshold's unsat says
    nothing; the box verdict is vacuous with a point inside, as the point obligation is."""
    spec, net = _paper3()
    box = {"leader_v_max_mps": (1.25, 1.4)}
    v = decide_formula(box_formula("threshold", spec, net), spec, box, max_depth=1,
                       point_verdict=lambda pt: _point("threshold", pt))
    assert v.verdict == "vacuous" and not v.holds
    assert _inside(v.witness, box) and v.witness_point_verdict == "vacuous"


def test_a_solver_timeout_is_unknown_never_proved(monkeypatch):
    from ebca.proofs import box_z3

    spec, net = _paper3()
    monkeypatch.setattr(box_z3, "QUERY_TIMEOUT_MS", 1)
    v = decide_formula(box_formula("threshold", spec, net), spec, {"e_bar_m": (0.3, 0.8)}, max_depth=2)
    assert v.verdict == "unknown" and not v.holds and v.witness is None
    assert "ran out of time" in v.describe()


# --------------------------------------------------------------------- escape lemma, geofence, loss recovery
def _box_specs(box, data=_DATA):
    from ebca.proofs.boxes import _corner_specs

    return _corner_specs(data, str(PAPER3), None, box)


@given(st.floats(0.0, 1.0))
def test_the_symbolic_smoothstep_is_the_models(x):
    import numpy as np
    from ebca.model.trajectory import smoothstep, smoothstep_integral
    from ebca.proofs.escape_box import smoothstep_symbolic

    S, Sig = _smooth_numeric(smoothstep_symbolic)
    assert S(x) == pytest.approx(float(smoothstep(np.array(x))), abs=1e-12)
    assert Sig(x) == pytest.approx(float(smoothstep_integral(np.array(x))), abs=1e-12)


@cache
def _smooth_numeric(smoothstep_symbolic):
    s = sp.Symbol("s")
    return tuple(sp.lambdify(s, e) for e in smoothstep_symbolic(s))


@given(vf=st.floats(0.2, 3.0), share=st.floats(0.0, 1.0), af=st.floats(0.5, 30.0), w=st.floats(-1.0, 1.0))
def test_the_closure_twin_is_the_planners_closure_and_the_peak_of_the_ramp_loss(vf, share, af, w):
    """The twin z3 decides (the root form, induction._true_closure_m) equals the planner's
    root-finder closure, and is the largest loss over the ramp phase (the maximiser premise)."""
    import numpy as np
    from ebca.model.trajectory import smoothstep_integral
    from ebca.proofs.induction import _true_closure_m

    vl, u0 = share * vf, w * vf
    twin = _true_closure_m(vl, vf, af, u0)
    assert twin == pytest.approx(escape_closure_m(vl, vf, af, u0), rel=1e-7, abs=1e-12)
    s = np.linspace(0.0, 1.0, 4001)
    loss = planner.flee_ramp_time_s(vf, af) * ((vl - u0) * s - (vf - u0) * smoothstep_integral(s))
    scale = vf * vf / af
    assert float(np.max(loss)) <= twin + 1e-9 * scale
    assert float(np.max(loss)) >= twin - 1e-5 * scale


def _escape_box(box, threshold_depth=0, max_depth=1, confirm=True):
    from ebca.proofs.escape_box import escape_lemma_over_box

    spec, net = _paper3()
    thr = decide_formula(box_formula("threshold", spec, net), spec, box, max_depth=threshold_depth)
    return escape_lemma_over_box(spec, net, box, thr, max_depth=max_depth,
                                 point_verdict=(lambda pt: _point_escape(pt)) if confirm else None)


@cache
def _fixed_once():
    from ebca.proofs.escape_box import _fixed_findings

    return _fixed_findings(*_paper3())


def _point_escape(pt):
    return point_verdict(_DATA, str(PAPER3), None, {}, "escape_lemma", pt)


@settings(max_examples=3, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(v_l=_interval(0.3, 1.4), v_f=_interval(0.6, 1.6), e_bar=_interval(0.3, 0.9), data=st.data())
def test_escape_lemma_box_verdicts_agree_with_the_point_obligation(v_l, v_f, e_bar, data):
    from ebca.proofs import escape_box

    box = {"leader_v_max_mps": v_l, "follower_v_max_mps": v_f, "e_bar_m": e_bar}
    fixed = _fixed_once()  # (they read no box number: one evaluation serves every box)
    real = escape_box._fixed_findings
    escape_box._fixed_findings = lambda spec, net, corner_specs=None: fixed
    try:
        v = _escape_box(box)
    finally:
        escape_box._fixed_findings = real
    assert v.verdict != "unknown", v.describe()
    if v.holds:
        for _ in range(2):
            pt = {k: data.draw(st.floats(lo, hi), label=k) for k, (lo, hi) in box.items()}
            assert _point_escape(pt) in HOLDING, (pt, v.describe())
    else:
        assert v.witness is not None and _inside(v.witness, box), v.describe()
        assert v.witness_point_verdict not in HOLDING, v.describe()


def test_the_escape_lemma_is_proved_on_a_whole_speed_box_for_every_reaim_velocity():
    box = {"leader_v_max_mps": (0.5, 0.8), "follower_v_max_mps": (1.1, 1.3), "e_bar_m": (0.45, 0.5)}
    v = _escape_box(box, confirm=False)
    assert v.verdict == "proved", v.describe()
    parts = " ".join(v.notes)
    for part in ("speeds: proved", "maximiser: proved", "re-aim closure is the peak loss for every u0",
                 "re-aim certificate: proved", "closure bound: proved", "threshold: proved",
                 "closure certified: proved"):
        assert part in parts, part
    assert "the one sampled step" not in parts and "certified for every number" in parts
    assert "corner world(s)" in parts and "Sampled: only that the action calls the certificate" in parts


def test_an_escape_certificate_without_the_set_radius_flips_the_box_verdict(monkeypatch):
    box = {"e_bar_m": (0.45, 0.5)}
    assert _escape_box(box, confirm=False).verdict == "proved"
    monkeypatch.setattr(planner, "escape_certified", lambda x, sb, r, c: x >= sb + c)
    bad = _escape_box(box)
    assert bad.verdict == "refuted" and _inside(bad.witness, box), bad.describe()
    assert bad.witness_point_verdict == "refuted"
    assert "re-aim certificate: refuted" in " ".join(bad.notes)  # the z3 formula reads it too


def test_a_closure_with_half_the_ramp_time_flips_the_box_verdict(monkeypatch):
    """planner.escape_closure_m computed with 2 A_F (the closure_ramp_time mutant of
    proofs/mutation.py): the certificate is optimistic by C/2 everywhere in the box."""
    real = planner.escape_closure_m
    box = {"leader_v_max_mps": (0.5, 1.0)}
    monkeypatch.setattr(planner, "escape_closure_m", lambda vl, vf, af, u0=None: real(vl, vf, 2 * af, u0))
    bad = _escape_box(box)
    assert bad.verdict == "refuted" and _inside(bad.witness, box), bad.describe()
    assert bad.witness_point_verdict == "refuted"


def test_a_capped_closure_is_refuted_only_where_the_cap_bites(monkeypatch):
    real = planner.escape_closure_m
    spec, _ = _paper3()
    vf, af = spec.follower_v_max_mps, spec.follower_a_max_mps2
    cap = real(0.6, vf, af)  # C at V_L = 0.6: below it the capped closure is the real one
    monkeypatch.setattr(planner, "escape_closure_m",
                        lambda vl, vf, af, u0=None: min(real(vl, vf, af, u0), cap))
    bad = _escape_box({"leader_v_max_mps": (0.5, 1.0)})
    assert bad.verdict == "refuted", bad.describe()
    lo, hi = bad.failing_hull()["leader_v_max_mps"]
    assert 0.6 < lo and hi == 1.0  # V_L = 0.5 holds; the witness lies where the cap bites
    assert bad.witness["leader_v_max_mps"] > 0.6 and bad.witness_point_verdict == "refuted"


def test_geofence_over_a_box_is_the_verdict_of_its_case():
    from ebca.proofs.geofence import geofence_over_box

    spec, net = _paper3()
    box = {"follower_v_max_mps": (1.0, 1.5), "s_bar_m": (0.5, 0.7)}
    v = geofence_over_box(_box_specs(box), net, box)
    assert v.verdict == "proved" and v.leaves[0].whole
    grounded = copy_with(_DATA, ("safety", "z_min_m"), -10.0)
    specs = _box_specs(box, grounded)
    bad = geofence_over_box(specs, build_network(specs[0]), box,
                            point_verdict=lambda pt: point_verdict(grounded, "g", None, {}, "geofence", pt))
    assert bad.verdict == "refuted" and _inside(bad.witness, box) and bad.witness_point_verdict == "refuted"


def copy_with(data, path, value):
    import copy

    d = copy.deepcopy(data)
    node = d
    for k in path[:-1]:
        node = node.setdefault(k, {})
    node[path[-1]] = value
    return d


_DEGRADING = SCENARIOS / "channel-degrading-fixed.toml"


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(which=st.sampled_from([PAPER3, _DEGRADING]), tau=_interval(0.05, 0.4),
       losses=st.tuples(st.integers(0, 4), st.integers(0, 4)).map(sorted), data=st.data())
def test_loss_recovery_box_verdicts_agree_with_the_point_obligation_per_integer_delta_max(which, tau, losses,
                                                                                          data):
    from ebca.proofs.boxes import _loss_recovery_over_box

    raw = tomllib.loads(which.read_text())
    box = {"tau_max_s": tau, "delta_max": (float(losses[0]), float(losses[1]))}
    spec = load_spec(which)

    def confirm(name):
        return lambda pt: point_verdict(raw, str(which), None, {}, name, pt)

    v = _loss_recovery_over_box(raw, str(which), None, {}, box, spec, confirm, 1)
    assert v.verdict != "unknown", v.describe()
    if v.holds:
        for _ in range(2):
            pt = {"tau_max_s": data.draw(st.floats(*tau)),
                  "delta_max": float(data.draw(st.integers(losses[0], losses[1])))}
            assert confirm("loss_recovery")(pt) in HOLDING, (pt, v.describe())
    else:
        assert v.witness is not None and _inside(v.witness, box), v.describe()
        assert v.witness["delta_max"] == int(v.witness["delta_max"])
        assert v.witness_point_verdict not in HOLDING, v.describe()


def test_an_escape_entry_without_the_certified_flee_refutes_the_escape_lemma_on_the_whole_box():
    """The automaton's premise (every edge into the escape starts plan_emergency) reads no
    spec number: deleting the action from e2 refutes the lemma on every point of the box."""
    from ebca.proofs.escape_box import escape_lemma_over_box

    spec, net = _paper3()
    out = []
    for a in net.automata:
        edges = tuple(replace(e, actions=tuple(x for x in e.actions if x != "plan_emergency"))
                      if e.target == ESCAPE and e.source != ESCAPE and e.label == "e2" else e
                      for e in a.edges)
        out.append(replace(a, edges=edges))
    bad_net = replace(net, automata=tuple(out))
    box = {"e_bar_m": (0.45, 0.5), "leader_v_max_mps": (0.6, 0.8)}
    thr = decide_formula(box_formula("threshold", spec, net), spec, box, max_depth=0)
    v = escape_lemma_over_box(spec, bad_net, box, thr, max_depth=0)
    assert v.verdict == "refuted" and _inside(v.witness, box), v.describe()
    whole = [lf for lf in v.failing if lf.whole]
    assert whole and whole[0].bounds == box and "starts the certified flee missing" in whole[0].note


def test_a_non_monotone_smoothstep_refutes_the_maximiser_premise(monkeypatch):
    """S(s) = 5s - 12s^2 + 8s^3 (S(0) = 0, S(1) = 1, but S' < 0 around s = 1/2): the root of
    S = k is then not where the ramp's loss peaks, and the z3 maximiser part says so."""
    from ebca.model import trajectory
    from ebca.proofs.escape_box import escape_formulas
    from numpy.polynomial import Polynomial

    spec, _ = _paper3()
    box = {"e_bar_m": (0.45, 0.5)}
    real = next(f for f in escape_formulas(spec) if f.text.startswith("maximiser"))
    assert decide_formula(real, spec, box, max_depth=0).verdict == "proved"
    monkeypatch.setattr(trajectory, "_S", Polynomial([0.0, 5.0, -12.0, 8.0]))
    bad = next(f for f in escape_formulas(spec) if f.text.startswith("maximiser"))
    assert decide_formula(bad, spec, box, max_depth=0).verdict == "refuted"


# --------------------------------------------------------------------- issue 14 items 2-4 (session 8)
def test_loss_recovery_splits_along_delta_max_where_only_it_matters():
    """paper-3 loses one datum in a row: delta_max = 0 fails for every tau_max, delta_max >= 1
    holds. The old search split along tau_max too (the widest relative side first: a tie,
    tau_max listed first); now a sub-box is split only along the names its failure depends on,
    and the failing one is shown failing at every point."""
    from ebca.proofs.boxes import _loss_recovery_over_box

    raw = tomllib.loads(PAPER3.read_text())
    box = {"tau_max_s": (0.15, 0.3), "delta_max": (0.0, 3.0)}
    spec, _ = _paper3()

    def confirm(name):
        return lambda pt: point_verdict(raw, str(PAPER3), None, {}, name, pt)

    v = _loss_recovery_over_box(raw, str(PAPER3), None, {}, box, spec, confirm, 3)
    assert v.verdict == "refuted", v.describe()
    assert all(lf.bounds["tau_max_s"] == (0.15, 0.3) for lf in v.leaves), [lf.bounds for lf in v.leaves]
    assert v.failing_hull()["delta_max"] == (0.0, 0.0) and all(lf.whole for lf in v.failing)
    assert v.witness_point_verdict not in HOLDING


def test_loss_recovery_over_many_delta_max_values_splits_instead_of_giving_up():
    """More than MAX_INTEGER_VALUES delta_max values in one sub-box: the old search returned
    "unknown" for the whole box and never split; now it splits delta_max until a sub-box is
    small enough to decide value by value."""
    from ebca.proofs import boxes

    raw = tomllib.loads(PAPER3.read_text())
    box = {"delta_max": (1.0, 12.0)}
    spec, _ = _paper3()
    real = boxes.MAX_INTEGER_VALUES
    boxes.MAX_INTEGER_VALUES = 4  # (12 values, so the same path as 65+ at a test's cost)
    try:
        v = boxes._loss_recovery_over_box(raw, str(PAPER3), None, {}, box, spec,
                                          lambda name: lambda pt: "proved", 3)
    finally:
        boxes.MAX_INTEGER_VALUES = real
    assert v.verdict == "proved", v.describe()
    assert len(v.leaves) > 1 and all(lf.bounds["delta_max"][1] - lf.bounds["delta_max"][0] <= 3
                                     for lf in v.leaves)


def _closure_verdict(box):
    from ebca.proofs.escape_box import closure_formula

    spec, _ = _paper3()
    return decide_formula(closure_formula(spec), spec, box, max_depth=1)


def test_the_planners_closure_is_certified_and_a_planted_bound_without_its_slope_is_refuted(monkeypatch):
    """escape_closure_m returns closure_upper_bound over an exact root bracket; z3 decides on
    that very function (on symbols) that it is >= the root form's C(u0) for every u0 and
    bracket. A bound that drops the tangent's slope term (g(lo) alone: below the peak when lo
    < s*) is refuted; so is a bracket routine that returns the float guess unchecked."""
    from fractions import Fraction

    from ebca.proofs import escape_box

    box = {"leader_v_max_mps": (0.5, 0.9), "follower_v_max_mps": (1.0, 1.4)}
    assert _closure_verdict(box).verdict == "proved"

    def no_slope(vl, vf, ramp_s, u0, lo, hi, S, Sigma):
        return ramp_s * ((vl - u0) * lo - (vf - u0) * Sigma(lo))

    monkeypatch.setattr(planner, "closure_upper_bound", no_slope)
    bad = _closure_verdict(box)
    assert bad.verdict == "refuted" and _inside(bad.witness, box)
    monkeypatch.undo()
    monkeypatch.setattr(planner, "closure_root_bracket",
                        lambda k, guess: (Fraction(guess), Fraction(guess)))
    assert not all(f.ok for f in escape_box.bracket_findings())


@settings(max_examples=40, deadline=None)
@given(vf=st.floats(0.2, 3.0), share=st.floats(0.0, 1.0), af=st.floats(0.5, 30.0), w=st.floats(-1.0, 1.0))
def test_the_planners_closure_is_never_below_the_exact_loss_and_barely_above(vf, share, af, w):
    """Exact arithmetic: the loss T g(s) at the exact root's bracket ends (48 exact bisection
    steps) never exceeds escape_closure_m, which is within 1e-9 (relative) of it. (The old
    float root could fall an ulp short of the exact loss.)"""
    from fractions import Fraction

    from ebca.model.planner import _exact_smoothstep, _exact_smoothstep_integral, flee_ramp_time_s

    vl, u0 = share * vf, w * vf
    c = escape_closure_m(vl, vf, af, u0)
    if u0 >= vl:
        assert c == 0.0
        return
    k = (Fraction(vl) - Fraction(u0)) / (Fraction(vf) - Fraction(u0))
    lo, hi = Fraction(0), Fraction(1)
    for _ in range(48):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if _exact_smoothstep(mid) <= k else (lo, mid)
    T = Fraction(flee_ramp_time_s(vf, af))

    a, b = Fraction(vl) - Fraction(u0), Fraction(vf) - Fraction(u0)

    def loss(s):
        return T * (a * s - b * _exact_smoothstep_integral(s))

    peak = max(loss(lo), loss(hi))  # (the true peak lies between, within ~1e-28 of both)
    assert Fraction(c) >= peak
    assert float(c) <= float(peak) * (1 + 1e-9) + 1e-12


def test_a_quadrotors_eps_is_one_number_on_a_box_over_none_of_the_numbers_it_reads(monkeypatch):
    """A quadrotor's eps (vehicle.threshold_tracking_error) reads V_L, V_F, A_F and the vehicle:
    over a box of other numbers it is a constant and the threshold gets its z3 form; over a
    box of V_F it stays sampled, and so does a box whose corners disagree."""
    from types import SimpleNamespace

    from ebca.model import vehicle
    from ebca.proofs.boxes import _constant_quadrotor_eps

    quad = [SimpleNamespace(follower_quadrotor=object(), leader_quadrotor=None, v=0.3),
            SimpleNamespace(follower_quadrotor=object(), leader_quadrotor=None, v=0.3)]
    monkeypatch.setattr(vehicle, "threshold_tracking_error", lambda s: {"used_m": s.v})
    assert _constant_quadrotor_eps(quad, {"e_bar_m": (0.5, 0.9), "tau_max_s": (0.1, 0.2)}) == 0.3
    assert _constant_quadrotor_eps(quad, {"follower_v_max_mps": (1.0, 1.2)}) is None
    quad[1].v = 0.31
    assert _constant_quadrotor_eps(quad, {"e_bar_m": (0.5, 0.9)}) is None
    mass = [SimpleNamespace(follower_quadrotor=None, leader_quadrotor=None, v=0.0)]
    assert _constant_quadrotor_eps(mass, {"e_bar_m": (0.5, 0.9)}) is None


def test_geofence_over_a_box_decides_reach_and_the_ground_lemma_by_z3():
    """The outsider 3-D spec over a box of V_L: the ground lemma holds for V_L up to about 0.258
    (h_reach = z_L(0) + V_L H - floor <= h_allowed) and fails above; the failing sub-box, its
    witness and the point obligation's verdict there agree."""
    from ebca.proofs.boxes import _corner_specs
    from ebca.proofs.geofence import geofence_over_box

    path = Path(__file__).resolve().parent / "data" / "outsider-3d-floor-box.toml"
    raw = tomllib.loads(path.read_text())
    ok_box = {"leader_v_max_mps": (0.2, 0.25)}
    specs = _corner_specs(raw, str(path), None, ok_box)
    v = geofence_over_box(specs, build_network(specs[0]), ok_box)
    assert v.verdict == "proved", v.describe()
    box = {"leader_v_max_mps": (0.2, 0.4)}
    specs = _corner_specs(raw, str(path), None, box)
    bad = geofence_over_box(specs, build_network(specs[0]), box, max_depth=3,
                            point_verdict=lambda pt: point_verdict(raw, str(path), None, {}, "geofence", pt))
    assert bad.verdict == "refuted" and _inside(bad.witness, box)
    lo, hi = bad.failing_hull()["leader_v_max_mps"]
    assert 0.25 <= lo <= 0.275 and hi == 0.4
    assert bad.witness_point_verdict == "refuted"
