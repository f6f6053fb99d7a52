"""The per-process caches give what building afresh gives, and rebuild on any other change."""

from __future__ import annotations

from dataclasses import replace

from ebca.model.protocol import build_network
from ebca.model.simulator import network_for
from ebca.model.spec import load_spec
from ebca.proofs.exhaustive import Adversary, spec_with_adversary
from ebca.spec import SCENARIOS


def _edges(net):
    return [(a.name, e.label, e.source, e.target, str(e.guard), tuple((v, str(x)) for v, x in e.resets),
             tuple(e.actions)) for a in net.automata for e in a.edges]


def test_network_is_shared_across_leader_motions_only():
    spec = load_spec(SCENARIOS / "paper-3.toml")
    net = network_for(spec)
    assert _edges(net) == _edges(build_network(spec)) and net.parameters == build_network(spec).parameters
    assert network_for(spec_with_adversary(spec, Adversary("pursuit", 1.0))) is net
    other = network_for(replace(spec, e_bar_m=spec.e_bar_m / 2))
    assert other is not net and other.parameters["e_bar"] == spec.e_bar_m / 2
    mutated = network_for(spec, {"request_lead_tau": 0.0})
    assert mutated is not net and _edges(mutated) == _edges(build_network(spec, {"request_lead_tau": 0.0}))
    assert network_for(spec.with_method("earlier")).method == "earlier"
