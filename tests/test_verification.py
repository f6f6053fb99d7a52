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


# ------------------------------------------------------------------ the budgeted sweep (issue 11 item 3)

SWEEP_SPECS = ["paper-1", "paper-3", "channel-degrading", "channel-degrading-fixed", "paper-3-quad"]


def _run_key(spec, adv):
    """What a run depends on: the leader's motion before the horizon, every delay, every loss."""
    from ebca.proofs.coverage import _leader_key

    return (_leader_key(spec, adv), adv.delays_s, adv.delay_s, adv.lost_data, adv.lost_requests)


def _product_of_dimensions(g):
    counts = {d.name: d.count for d in g.dimensions}
    return counts["leaders"] * counts["per-message delays"] * counts["data losses"] * counts["request losses"]


@settings(max_examples=12)
@given(name=st.sampled_from(SWEEP_SPECS), budget=st.integers(8, 1500))
def test_budget_grid_is_distinct_within_its_budget_and_as_fine_as_it_allows(name, budget):
    from ebca.proofs.coverage import _ORDER, _counts, budget_grid, pursuits_held_back

    spec = _spec(name)
    g = budget_grid(spec, runs=budget)
    assert g.runs <= budget
    assert len({_run_key(spec, a) for a in g.adversaries}) == g.runs  # distinct runs, each once
    assert g.runs == _product_of_dimensions(g) == g.generated - sum(g.deduplicated.values())
    for dim in _ORDER:  # no single dimension could have been refined within the budget
        finer = g.resolution.refined(dim)
        assert finer is None or _counts(spec, finer)[0] in (g.runs,) or _counts(spec, finer)[0] > budget \
            or (dim == "pursuit_times" and pursuits_held_back(spec, g.resolution))  # pursuits last


@settings(max_examples=10)
@given(name=st.sampled_from(SWEEP_SPECS), steps=st.lists(st.sampled_from(
    ["deviation_times", "headings", "speeds", "pursuit_times", "delay_levels", "per_message_delays",
     "data_loss_window", "request_loss_window"]), max_size=5), extra=st.sampled_from(
    ["deviation_times", "headings", "speeds", "pursuit_times", "delay_levels", "per_message_delays",
     "data_loss_window", "request_loss_window"]))
def test_a_finer_grid_runs_every_case_of_the_coarser_one(name, steps, extra):
    from ebca.proofs.coverage import Resolution, grid_for_resolution

    spec = _spec(name)
    r = Resolution()
    for s in steps:
        r = r.refined(s) or r
    finer = r.refined(extra) or r
    coarse = {_run_key(spec, a) for a in grid_for_resolution(spec, r).adversaries}
    fine = {_run_key(spec, a) for a in grid_for_resolution(spec, finer).adversaries}
    assert coarse <= fine


@pytest.mark.parametrize("name", SWEEP_SPECS + ["paper-2"])
def test_budget_grid_delays_hold_both_ends_and_the_channels_worst(name):
    from ebca.proofs.coverage import Resolution, delay_levels_s, grid_for_resolution

    spec = _spec(name)
    net = spec.network
    r = Resolution(delay_levels=3, per_message_delays=2)
    levels = delay_levels_s(spec, r.delay_levels)
    assert levels[0] == 0.0 and net.tau_max_s in levels
    worst_beyond = net.estimator is None and net.worst_delay_s() > net.tau_max_s
    top = net.worst_delay_s() if worst_beyond else net.tau_max_s
    assert max(levels) == pytest.approx(top)
    advs = grid_for_resolution(spec, r).adversaries
    used = {d for a in advs for d in (*a.delays_s, a.delay_s)}
    assert used == set(levels)
    patterns = {(a.delays_s, a.delay_s) for a in advs}
    assert len(patterns) == len(levels) ** 3  # the first two messages and every later one, independently


@pytest.mark.parametrize("delta", [1, 2, 3])
def test_budget_grid_loses_every_pattern_within_delta_max(delta):
    import itertools

    from ebca.proofs.coverage import Resolution, grid_for_resolution

    base = _spec("paper-3")
    spec = replace(base, network=replace(base.network, delta_max=delta))
    for n in range(0, 7):
        g = grid_for_resolution(spec, Resolution(data_loss_window=n, request_loss_window=min(n, 2)))
        data = {a.lost_data for a in g.adversaries}
        reqs = {a.lost_requests for a in g.adversaries}

        def within(pattern, window):
            bits = "".join("1" if i in pattern else "0" for i in range(1, window + 1))
            return "1" * (delta + 1) not in bits

        brute = {c for k in range(n + 1) for c in itertools.combinations(range(1, n + 1), k) if within(c, n)}
        assert data == brute
        assert all(within(r, min(n, 2)) for r in reqs)
        assert len(reqs) == 2 ** min(n, 2) - (delta == 1 and n >= 2)
        assert {(a.lost_data, a.lost_requests) for a in g.adversaries} == set(itertools.product(data, reqs))


def test_budget_grid_runs_provably_identical_cases_once():
    from ebca.model.spec import LeaderMotionSpec, PathSpec
    from ebca.proofs.coverage import Resolution, grid_for_resolution

    base = _spec("paper-3")
    r = Resolution(deviation_times=2, headings=2)
    n_base = grid_for_resolution(base, r)
    assert not n_base.deduplicated
    # the spec's own leader is the grid's switch at t = 0 to heading 0 at v_L,max
    same = replace(base, leader_motion=LeaderMotionSpec("switch", 0.0, PathSpec(base.leader_v_max_mps, 0.0)))
    g = grid_for_resolution(same, r)
    per = g.runs // sum(d.count for d in g.dimensions if d.name == "leaders")
    assert g.runs == n_base.runs - per and g.generated == n_base.runs
    assert list(g.deduplicated.values()) == [per] and "grid leader" in next(iter(g.deduplicated))
    assert not any(a.deviation == "switch" and a.t_dev_s == 0.0 and a.heading_deg == 0.0
                   and a.speed_mps is None for a in g.adversaries)  # run once, as the spec's own leader
    # the spec's own leader deviates only after the horizon: the plan's run
    late = replace(base, leader_motion=LeaderMotionSpec("switch", base.horizon_s + 1.0,
                                                        PathSpec(0.3, 90.0)))
    g = grid_for_resolution(late, r)
    assert "horizon" in next(iter(g.deduplicated)) and g.runs == n_base.runs - per


def test_budget_in_seconds_follows_the_cost_model():
    from ebca.proofs.coverage import _ORDER, _counts, budget_grid, pursuits_held_back

    spec = _spec("paper-3")
    t_plan, t_pursuit = 0.1, 1.0

    def cost(r):
        n, n_p, _ = _counts(spec, r)
        return ((n - n_p) * t_plan + n_p * t_pursuit) / 2

    g = budget_grid(spec, seconds=60.0, workers=2, run_costs_s=(t_plan, t_pursuit))
    assert cost(g.resolution) <= 60.0 and "60 s on 2 worker(s)" in g.budget
    for dim in _ORDER:
        finer = g.resolution.refined(dim)
        assert finer is None or _counts(spec, finer)[0] == g.runs or cost(finer) > 60.0 \
            or (dim == "pursuit_times" and pursuits_held_back(spec, g.resolution))  # pursuits last
    cheap = budget_grid(spec, seconds=60.0, workers=2, run_costs_s=(t_plan, t_plan))
    assert cheap.runs > g.runs  # cheaper pursuits buy a finer grid


def test_switch_speed_reaches_the_leader_and_the_counterexample_file():
    from ebca.proofs.exhaustive import Adversary, spec_with_adversary

    spec = _spec("paper-3")
    adv = Adversary("switch", 1.0, 90.0, 0.1, speed_mps=0.4)
    assert spec_with_adversary(spec, adv).leader_motion.path.speed_mps == 0.4
    assert spec_with_adversary(spec, replace(adv, speed_mps=None)).leader_motion.path.speed_mps == \
        spec.leader_v_max_mps
    assert Adversary.from_json(json.loads(json.dumps(adv.to_json()))) == adv


def test_check_reports_what_its_sweep_covered(tmp_path, monkeypatch, capsys):
    """The report states every dimension, its resolution, the distinct runs and, for each
    continuous dimension, the corner argument (here: that none exists)."""
    import ebca.proofs.exhaustive as ex
    from ebca.proofs.coverage import DEFAULT_BUDGET_RUNS

    from ebca.cli import build_parser

    seen = []

    def fake_run(job):  # the sweep's plumbing, not the simulator (tested elsewhere)
        seen.append(job[2])
        return ex.RunResult(job[0], True, None, 2.0)

    monkeypatch.setattr(ex, "run_one", fake_run)
    out = tmp_path / "r.json"
    assert main(["check", "paper-3", "--budget", "40", "--workers", "1", "--engine", "plain",  # per case
                 "--json", str(out), "--out", str(tmp_path / "cx")]) == 0
    sweep_doc = json.loads(out.read_text())["sweep"]
    grid = sweep_doc["grid"]
    assert sweep_doc["runs"] == grid["distinct_runs"] == len(seen) == len(set(seen)) <= 40
    dims = {d["name"]: d for d in grid["dimensions"]}
    assert {"deviation time", "heading", "speed", "pursuit start", "delay", "data losses",
            "request losses", "per-message delays"} <= set(dims)
    no_al = dims["a_L leader"]
    assert no_al["count"] == 0 and "states no leader.a_max_mps2" in no_al["resolution"]
    for d in dims.values():
        assert d["resolution"] and (d["count"] >= 1 or d["name"] == "a_L leader")  # (paper-3 states no a_L)
        assert (d["corner_argument"] or "").startswith("none") if d["kind"] == "continuous" \
            else d["corner_argument"] is None
    text = capsys.readouterr().out
    assert "sweep coverage (40 runs)" in text and f"{len(seen)} distinct runs" in text
    assert f"(default: {DEFAULT_BUDGET_RUNS})" in build_parser()._subparsers._group_actions[0] \
        .choices["check"].format_help().replace("\n", " ").replace("  ", " ")


def test_check_refuses_a_budget_below_the_coarsest_grid_before_any_work(tmp_path, capsys):
    out = tmp_path / "cx"
    assert main(["check", "paper-3", "--budget", "3", "--out", str(out)]) == 2
    assert "--budget" in capsys.readouterr().err and not out.exists()
