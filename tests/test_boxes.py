"""`ebca check --box NAME=LO:HI`: obligations decided over a box of spec numbers, the failing
sub-box located, bad input refused before any work (proofs/boxes.py)."""

from __future__ import annotations

import json
import math

import pytest
from ebca.model.planner import escape_closure_m
from ebca.model.spec import SpecError, load_spec
from ebca.proofs.boxes import CORNER_COMPLETE, PARAMETERS, _corners, _halves, decide_box, parse_box
from ebca.spec import SCENARIOS
from hypothesis import given
from hypothesis import strategies as st

from ebca.cli import main

PAPER3 = SCENARIOS / "paper-3.toml"


def test_a_box_that_holds(capsys, tmp_path):
    # e_bar in [0.45, 0.5]: above the closure C = 0.384 m, spacing (e_bar - tol)/(V_L + V_F) > tau_max
    report = tmp_path / "r.json"
    assert main(["check", "paper-3", "--no-sweep", "--box", "e_bar_m=0.45:0.5", "--box-depth", "0",
                 "--json", str(report)]) == 0
    box = json.loads(report.read_text())["box"]
    assert box["holds"] and not box["decided"] and box["evaluations"] == 2
    assert box["box"] == {"e_bar_m": [0.45, 0.5]}
    z3_verdicts = {v["obligation"]: v["verdict"] for v in box["symbolic"]}
    # decided by z3 over the whole box, not sampled
    assert z3_verdicts["threshold"] == z3_verdicts["feasibility"] == z3_verdicts["receipt_rule"] == "proved"
    assert "receipt_rule" not in box["undecided"] and "escape_lemma" in box["undecided"]
    out = capsys.readouterr().out
    assert "z3 threshold: proved over the box" in out
    # the obligations with no z3 form are named: a sampled check is not called a proof
    assert "holds at every one of 2 sampled points" in out and "NOT a proof for" in out and "escape_lemma" in out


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
