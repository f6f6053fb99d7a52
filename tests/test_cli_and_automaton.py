"""The CLI's outputs and the automaton as inspectable data."""

from __future__ import annotations

import csv
import json

import pytest
import sympy as sp
from ebca.model.automaton import Automaton, Edge, Location, sym
from ebca.model.protocol import build_network
from ebca.model.spec import load_spec
from ebca.spec import SCENARIOS

from ebca.cli import main


def test_simulate_writes_trace_events_summary_and_plots(tmp_path):
    out = tmp_path / "run"
    assert main(["simulate", "paper-3", "--out", str(out), "--quiet"]) == 0
    with open(out / "trace.csv") as fh:
        rows = list(csv.DictReader(fh))
    cols = ["t", "leader_x", "leader_y", "leader_z", "follower_x", "follower_y", "follower_z",
            "follower_mode"]
    assert all(c in rows[0] for c in cols)
    ts = [float(r["t"]) for r in rows]
    assert max(b - a for a, b in zip(ts, ts[1:], strict=False)) <= 0.01 + 1e-9
    assert {r["follower_mode"] for r in rows} >= {"evasive", "emergency"}
    events = json.loads((out / "events.json").read_text())
    kinds = {e["kind"] for e in events}
    assert {"e0", "e1", "e2", "send", "receive", "loss", "retransmit"} <= kinds
    ev_times = {round(e["t"], 9) for e in events if e["t"] <= 12.0}
    assert ev_times <= {round(t, 9) for t in ts}  # sampled at every event
    summary = json.loads((out / "summary.json").read_text())
    for key in ("min_separation_m", "t_min_separation_s", "first_violation_s", "messages_sent",
                "reached_destination", "method"):
        assert key in summary
    assert summary["first_violation_s"] is None
    for png in ("paths.png", "events.png", "separation.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_fail_on_violation_exit_code(tmp_path):
    assert main(["simulate", "paper-2", "--quiet", "--fail-on-violation"]) == 1
    assert main(["simulate", "paper-3", "--quiet", "--fail-on-violation"]) == 0


def test_automaton_command_writes_dot(tmp_path, capsys):
    dot = tmp_path / "a.dot"
    assert main(["automaton", "paper-3", "--dot", str(dot)]) == 0
    text = dot.read_text()
    assert text.startswith("digraph") and "follower.emergency" in text and "->" in text
    assert "eqn (4)" in capsys.readouterr().out


def test_methods_are_different_edge_sets():
    spec = load_spec(SCENARIOS / "paper-3.toml")
    prop = build_network(spec)
    early = build_network(spec.with_method("earlier"))
    labels = lambda net, a: {(e.source, e.label, e.trigger) for e in net.automaton(a).edges}  # noqa: E731
    assert labels(prop, "follower") != labels(early, "follower")
    # the proposed leader retransmits on a missing ACK; the earlier one never does
    assert any(e.label == "retransmit" for e in prop.automaton("leader").edges)
    assert not any(e.label == "retransmit" for e in early.automaton("leader").edges)
    # guards are sympy expressions over declared symbols, e.g. eqn (7)
    e2 = [e for e in prop.automaton("follower").edges if e.label == "e2" and e.trigger == "?data"]
    assert e2 and sym("d_now") in e2[0].guard.free_symbols


def test_automaton_rejects_unknown_symbols_and_locations():
    with pytest.raises(KeyError):
        sym("s_barr")
    loc = (Location("a", "flow"),)
    with pytest.raises(ValueError):
        Automaton("x", loc, (Edge("a", "b", "go"),), "a")
    with pytest.raises(KeyError):
        Automaton("x", loc, (Edge("a", "a", "go", sp.Symbol("bogus", real=True) > 0),), "a")
