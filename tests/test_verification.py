"""Proof obligations, mutated rules, the adversarial sweep and counterexample replay."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest
from ebca.model.planner import escape_closure_m
from ebca.model.protocol import build_network
from ebca.model.spec import LossRule, load_spec
from ebca.proofs.exhaustive import Grid, load_counterexample, replay_simulator, save_counterexample, sweep
from ebca.proofs.obligations import discharge_all, escape_closure_symbolic, threshold
from ebca.spec import SCENARIOS
from hypothesis import given, settings
from hypothesis import strategies as st

from ebca.cli import main


def _spec(name):
    return load_spec(SCENARIOS / f"{name}.toml")


def _verdicts(spec, overrides=None):
    return {c.obligation: c for c in discharge_all(spec, build_network(spec, overrides))}


@pytest.mark.parametrize("name", ["paper-1", "paper-3"])
def test_obligations_hold_on_safe_scenarios(name):
    certs = _verdicts(_spec(name))
    assert all(c.holds for c in certs.values()), {k: c.verdict for k, c in certs.items()}
    assert certs["threshold"].margin > 0


def test_scenario_2_is_refuted_with_numbers():
    certs = _verdicts(_spec("paper-2"))
    assert certs["separation"].verdict == "refuted"
    cex = certs["set_soundness"].counterexample
    # concrete numbers that violate the claim: |v| dt > v_L (dt - delta)
    v = (cex["vx"] ** 2 + cex["vy"] ** 2) ** 0.5
    assert v <= 0.8 + 1e-12 and v * cex["dt"] > 0.8 * (cex["dt"] - cex["delta"]) + 1e-12
    assert certs["timeliness"].verdict == "refuted"


@settings(max_examples=25)
@given(vl=st.floats(0.2, 1.5), extra=st.floats(0.0, 1.0), af=st.floats(2.0, 20.0))
def test_sympy_closure_matches_numeric_and_z3_threshold_is_tight(vl, extra, af):
    vf = vl + extra
    import sympy as sp

    sym = escape_closure_symbolic()
    assert sp.simplify(sym["Sigma"].subs(sym["s"], 1) - sp.Rational(1, 2)) == 0
    c = escape_closure_m(vl, vf, af)
    spec = _spec("paper-3")
    base = replace(spec, leader_v_max_mps=vl, follower_v_max_mps=vf, follower_a_max_mps2=af)
    above = threshold(replace(base, e_bar_m=c + 1e-3), None)
    below = threshold(replace(base, e_bar_m=max(c - 1e-3, 1e-4)), None)
    assert abs(above.details["closure_m"] - c) < 1e-6
    assert above.verdict == "proved" and below.verdict == "refuted"
    assert below.counterexample["closure_m"] > below.counterexample["e_bar_m"]


MUTATIONS = {
    "set grown from the time of receipt": ({"stamp_at_send": 0.0}, None, "set_soundness"),
    "(4) without the 2 tau_max lead": ({"request_lead_tau": 0.0}, None, "timeliness"),
    "(5) without the tau_max lead": ({"send_lead_tau": 0.0}, None, "timeliness"),
    "e_bar halved": ({}, lambda s: replace(s, e_bar_m=s.e_bar_m / 2), "threshold"),
    "delta_max underestimated": (
        {}, lambda s: replace(s, network=replace(s.network, losses=s.network.losses + (
            LossRule(kind="data", nth=4),))), "channel"),
    "emergency manoeuvre disabled": ({"escape_on_missing_data": 0.0}, None, "event_rule"),
    # a late resend costs progress (liveness) and breaks the universal timing rule, not
    # separation: the follower escapes meanwhile (84 sweep runs: safe)
    "resend after 4 tau_max": ({"ack_timeout_tau": 4.0}, None, "loss_recovery"),
}


@pytest.mark.parametrize("mutation", sorted(MUTATIONS))
def test_check_refutes_every_mutated_rule(mutation, tmp_path, capsys):
    overrides, edit, expected = MUTATIONS[mutation]
    spec = _spec("paper-3")
    if edit:
        spec = edit(spec)
    certs = _verdicts(spec, overrides)
    assert certs[expected].verdict == "refuted", mutation
    assert certs[expected].counterexample is not None
    assert (certs["separation"].verdict == "refuted") == (certs[expected].kind not in ("timing", "liveness"))
    if not edit:  # the CLI refutes it too (exit 1) and says with which numbers
        args = ["check", "paper-3", "--no-sweep", "--json", str(tmp_path / "r.json")]
        for k, v in overrides.items():
            args += ["--set", f"{k}={v}"]
        assert main(args) == 1
        report = json.loads((tmp_path / "r.json").read_text())
        bad = [o for o in report["obligations"] if o["obligation"] == expected][0]
        assert bad["verdict"] == "refuted" and bad["counterexample"]


def test_sweep_finds_the_earlier_method_failing_and_replay_reproduces_it(tmp_path):
    spec = _spec("paper-2")
    grid = Grid(deviation_times_s=(1.5,), headings=4, pursuit=False, delays=1, max_losses=1,
                loss_window=2)
    res = sweep(spec, grid, workers=1, stop_after=1)
    assert res.violations, "the earlier method must fail on some lossy case"
    adv, run = res.violations[0]
    path = save_counterexample(tmp_path / "cex.json", spec, adv, run)
    spec2, adv2, fates, overrides, doc = load_counterexample(path)
    assert adv2 == adv
    replayed = replay_simulator(spec2, adv2, fates, overrides).run()
    from ebca.model.outputs import summarize

    s = summarize(replayed)
    assert abs(s["first_violation_s"] - doc["first_violation_s"]) <= 1e-9
    out = tmp_path / "replay"
    assert main(["replay", str(path), "--out", str(out), "--no-plots"]) == 0
    assert (out / "trace.csv").exists() and (out / "summary.json").exists()


def test_sweep_holds_for_the_proposed_method_on_a_small_grid():
    spec = _spec("paper-3")
    grid = Grid(deviation_times_s=(1.5,), headings=2, pursuit=True, delays=2, max_losses=1,
                loss_window=2, request_losses=1)
    res = sweep(spec, grid, workers=2)
    assert res.runs >= 40 and res.holds, [(a, r.first_violation_s) for a, r in res.violations]
    assert res.min_separation_m >= spec.s_bar_m


def test_replay_rejects_bad_files(tmp_path):
    p = tmp_path / "x.json"
    p.write_text("{not json")
    assert main(["replay", str(p), "--out", str(tmp_path / "o")]) == 2
    p.write_text(json.dumps({"format": "something-else"}))
    assert main(["replay", str(p), "--out", str(tmp_path / "o")]) == 2
    assert not (tmp_path / "o").exists()


def test_sweep_runs_on_a_dask_cluster_with_the_same_verdicts():
    distributed = pytest.importorskip("dask.distributed")
    spec = _spec("paper-2")
    grid = Grid(deviation_times_s=(1.5,), headings=2, pursuit=False, delays=1, max_losses=1,
                loss_window=2)
    local = sweep(spec, grid, workers=1)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        remote = sweep(spec, grid, scheduler=cluster.scheduler_address)
    assert remote.runs == local.runs
    key = lambda res: sorted((a.to_json()["heading_deg"], a.lost_data, a.lost_requests,  # noqa: E731
                              r.first_violation_s) for a, r in res.violations)
    assert key(remote) == key(local)


def test_universal_timing_rules_are_proved_and_mutations_break_them():
    spec = _spec("paper-3")
    assert _verdicts(spec)["universal_rules"].verdict == "proved"
    for ov in ({"request_lead_tau": 1.0}, {"stamp_at_send": 0.0}, {"ack_timeout_tau": 3.0}):
        c = _verdicts(spec, ov)["universal_rules"]
        assert c.verdict == "refuted" and c.counterexample, ov


@pytest.mark.parametrize("name", ["paper-3", "channel-degrading", "channel-degrading-fixed"])
def test_sweep_delays_cover_what_the_channel_can_do(name):
    """An adversary limited to the follower's belief could never show that a fixed tau_max
    is optimistic: its delays reach the channel's worst delay where that is larger."""
    from ebca.proofs.exhaustive import adversaries

    spec = _spec(name)
    top = max(a.delay_s for a in adversaries(spec, Grid.quick()))
    if spec.network.estimator is None and spec.network.worst_delay_s() > spec.network.tau_max_s:
        assert top == pytest.approx(spec.network.worst_delay_s())
    else:
        assert top == pytest.approx(spec.network.tau_max_s)
