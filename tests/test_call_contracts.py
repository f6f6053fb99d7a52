"""The plan contract (proofs/call_contracts.plan_claim_problems): every plan the real planner
installs passes it, a plan whose claim is falsified fails it, and in the sweep a false claim fails
the run with its case, replayed the same.

The soundness of the clearance tolerance is tested on its own: an honest grid minimum over any
window that covers [t, t + lookahead] with any spacing up to the planner's widest grid passes.
"""

from __future__ import annotations

from dataclasses import replace
from unittest import mock

import numpy as np
import pytest
from ebca.model import rules
from ebca.model.prediction import SpeedBall
from ebca.model.simulator import Simulator, network_for
from ebca.model.spec import load_spec
from ebca.model.trajectory import Polyline, StraightWithStop, TimeWarp
from ebca.proofs.call_contracts import _planner_grid_step_s, plan_claim_problems, watch_plans
from ebca.spec import SCENARIOS
from hypothesis import given, settings
from hypothesis import strategies as st

from .strategies import admissible_specs


def _installed(spec, channel=None):
    """Run the spec (on `channel`, default its own) with the contract on; also return every
    installation's inputs."""
    rec = []
    sim = watch_plans(Simulator(spec, channel, network=network_for(spec)))
    real = sim.world.plan_contract

    def recording(w, t, plan):
        rec.append((t, plan, w.follower.leader_plan, w.follower.pset))
        real(w, t, plan)

    sim.world.plan_contract = recording
    sim.run()
    return sim.world, rec


_PAPER3: list = []


def _paper3():
    if not _PAPER3:
        spec = load_spec(SCENARIOS / "paper-3.toml")
        _PAPER3.append((spec, *_installed(spec)))
    return _PAPER3[0]


def _problems(spec, w, t, plan, lp, ps):
    return plan_claim_problems(t, plan, spec=spec, limits=w.limits, leader_plan=lp, pset=ps,
                               quadrotor=w.quadrotor)


@settings(max_examples=4, deadline=None)
@given(spec=admissible_specs())
def test_every_plan_the_planner_installs_on_generated_cases_keeps_its_claims(spec):
    w, rec = _installed(spec)
    assert w.contract_findings == []
    assert all(_problems(spec, w, *r) == [] for r in rec)


def test_the_shipped_escape_and_return_plans_keep_their_claims():
    spec, w, rec = _paper3()
    kinds = {(p.kind, p.feasible) for _, p, _, _ in rec}
    assert ("emergency", True) in kinds and ("evasive", True) in kinds, kinds
    assert w.contract_findings == []


@settings(max_examples=25, deadline=None)
@given(lie_m=st.floats(1e-3, 5.0), pick=st.integers(0, 100))
def test_a_clearance_reported_above_what_the_plan_keeps_is_refused(lie_m, pick):
    spec, w, rec = _paper3()
    e1 = [r for r in rec if r[1].kind == "evasive" and r[1].feasible]
    t, plan, lp, ps = e1[pick % len(e1)]
    ts = np.linspace(t, t + w.limits.lookahead_s, 20001)
    true_min = float(np.min(np.linalg.norm(plan.trajectory.position(ts) - lp.position(ts), axis=1)))
    lip = spec.follower_v_max_mps + spec.leader_v_max_mps
    tol = lip * _planner_grid_step_s(w.limits) / 2
    assert _problems(spec, w, t, replace(plan, min_clearance_m=true_min), lp, ps) == []
    bad = _problems(spec, w, t, replace(plan, min_clearance_m=true_min + tol + lie_m), lp, ps)
    assert any("reports clearance" in b for b in bad), bad
    assert _problems(spec, w, t, replace(plan, min_clearance_m=float("inf")), lp, ps) != []


@settings(max_examples=40, deadline=None)
@given(extra_s=st.floats(0.0, 6.0), frac=st.floats(0.05, 1.0), pick=st.integers(0, 100))
def test_an_honest_grid_minimum_passes_whatever_its_window_and_spacing(extra_s, frac, pick):
    """The tolerance is sound: the planner's clearance is a minimum over a grid of spacing <= the
    widest family's over a window [t, t_end] with t_end >= t + lookahead_s; any such minimum passes."""
    spec, w, rec = _paper3()
    e1 = [r for r in rec if r[1].kind == "evasive" and r[1].feasible]
    t, plan, lp, ps = e1[pick % len(e1)]
    t_end = t + w.limits.lookahead_s + extra_s
    dt = frac * _planner_grid_step_s(w.limits)
    n = int(np.ceil((t_end - t) / dt)) + 1
    ts = np.linspace(t, t_end, n)  # (the grid starts at t, as the planner's does)
    grid_min = float(np.min(np.linalg.norm(plan.trajectory.position(ts) - lp.position(ts), axis=1)))
    assert _problems(spec, w, t, replace(plan, min_clearance_m=grid_min), lp, ps) == []


@settings(max_examples=15, deadline=None)
@given(speed_up=st.floats(1.05, 3.0), pick=st.integers(0, 100))
def test_a_feasible_plan_flown_faster_than_v_f_max_is_refused(speed_up, pick):
    """A plan re-timed to fly speed_up times faster (same path) but still marked feasible."""
    spec, w, rec = _paper3()
    t, _, lp, ps = rec[pick % len(rec)]
    v = spec.follower_v_max_mps
    fast = StraightWithStop(np.zeros(3), np.array([30.0, 0.0, 1.0]), speed_up * v,
                            0.5 * spec.follower_a_max_mps2)
    from ebca.model.planner import Plan

    plan = Plan(fast, "evasive", t + 1.0, 10.0, (0.0, 0.0, 0.0), 1.0, True)
    bad = _problems(spec, w, t, plan, lp, ps)
    assert any("speed" in b for b in bad), bad


@settings(max_examples=20, deadline=None)
@given(hurry_s=st.floats(0.05, 0.95), accel_s=st.floats(0.2, 1.5), pick=st.integers(0, 100))
def test_a_warp_beyond_a_f_max_is_refused_and_one_within_passes(hurry_s, accel_s, pick):
    """A straight path sped up by a TimeWarp ramp (delay -hurry x cruise), marked feasible: refused
    exactly when its acceleration (sampled 20 times finer than the contract does) exceeds a_F,max."""
    spec, w, rec = _paper3()
    t = rec[pick % len(rec)][0]
    a_max, v = spec.follower_a_max_mps2, 0.4 * spec.follower_v_max_mps
    base = StraightWithStop(np.zeros(3), np.array([30.0, 0.0, 1.0]), v, 0.5 * a_max)
    cruise = 1.0
    warp = TimeWarp(base, t, -hurry_s * cruise, t + 0.2, accel_s * 0.1, cruise)
    ts = np.linspace(t, t + 3.0, 60001)
    peak = float(np.max(np.linalg.norm(warp.acceleration(ts), axis=1)))
    speed = float(np.max(np.linalg.norm(warp.velocity(ts), axis=1)))
    from ebca.model.planner import Plan

    plan = Plan(warp, "evasive", t + 3.0, 0.0, (0.0, 0.0, 0.0), 0.0, True)
    bad = [b for b in _problems(spec, w, t, plan, None, rec[0][3]) if "acceleration" in b]
    if peak > 1.02 * a_max:
        assert bad, (peak, a_max)
    if peak <= a_max and speed <= spec.follower_v_max_mps:
        assert not bad, (peak, bad)


@settings(max_examples=20, deadline=None)
@given(grow_s=st.floats(0.05, 5.0))
def test_an_escape_certified_on_another_set_is_refused(grow_s):
    """A certified escape checked against a set sampled grow_s earlier (so larger): refused exactly
    when that set comes within s_bar + eps of it (found by sampling 8 times finer)."""
    spec, w, rec = _paper3()
    t, plan, lp, ps = next(r for r in rec if r[1].kind == "emergency" and r[1].feasible)
    assert _problems(spec, w, t, plan, lp, ps) == []
    big = SpeedBall(ps.centre_m, ps.sample_time_s - grow_s, ps.v_max_mps)
    ts = np.linspace(t, t + plan.trajectory.ramp_s + 2.0, 20001)
    need = spec.s_bar_m + spec.tracking_error_bound_m
    closest = float(np.min(big.distance(plan.trajectory.position(ts), ts)))
    bad = [b for b in _problems(spec, w, t, plan, lp, big) if "certified" in b]
    if closest < need - 1e-3:
        assert bad, closest
    if closest >= need:
        assert not bad, (closest, bad)


def test_with_a_faster_leader_the_escape_is_held_to_its_ramp_only():
    """v_L,max > v_F,max: past its ramp an escape loses ground at up to v_L - v_F, which the lemma
    does not claim. The red team's r4-leader-faster-than-vf (v_L 1.4 > v_F 1.2 m/s), a switch at
    0 s with 0.11-s delays and data no. 2 lost, installs a certified e2 that comes within s_bar +
    eps of its set 2.4 s later and stays safe: checked over ramp + 2 s that was a false alarm
    (session 11); over the ramp alone it passes, and the run passes the sweep."""
    import importlib.util
    from pathlib import Path

    from ebca.model.spec import parse_spec
    from ebca.proofs.exhaustive import Adversary, AdversaryChannel, run_one, spec_with_adversary

    path = Path(__file__).resolve().parents[1] / "bench" / "redteam.py"
    mod_spec = importlib.util.spec_from_file_location("redteam", path)
    rt = importlib.util.module_from_spec(mod_spec)
    mod_spec.loader.exec_module(rt)
    spec = parse_spec(dict(rt.red4_specs())["r4-leader-faster-than-vf"], "r4-leader-faster-than-vf")
    assert spec.leader_v_max_mps > spec.follower_v_max_mps
    adv = Adversary("switch", t_dev_s=0.0, heading_deg=0.0, delay_s=0.11, lost_data=(2,))
    r = run_one((0, spec, adv, {}))
    assert r.collision_free and r.error is None, r.error
    s = spec_with_adversary(spec, adv)
    w, rec = _installed(s, AdversaryChannel(adv))
    assert not w.contract_findings
    esc = [(t, p, ps) for t, p, _, ps in rec if p.kind == "emergency" and p.feasible]
    assert esc
    t, plan, ps = esc[0]
    need = spec.s_bar_m + spec.tracking_error_bound_m
    after = np.linspace(t, t + plan.trajectory.ramp_s + 2.0, 4001)
    assert np.min(ps.distance(plan.trajectory.position(after), after)) < need  # (what ramp + 2 s saw)
    as_if_slower = replace(spec, leader_v_max_mps=spec.follower_v_max_mps)  # the lemma claims past it
    assert any("certified" in b for b in _problems(as_if_slower, w, t, plan, None, ps))


def test_a_false_claim_fails_the_sweep_run_and_the_replay_shows_it(tmp_path):
    """In the sweep a lying planner (every e1 plan's clearance reported 1 m higher) fails the run
    like a separation violation: error 'plan contract', the fates kept; the saved case replays the
    same finding."""
    from ebca.proofs.exhaustive import (
        Adversary,
        load_counterexample,
        replay_simulator,
        run_one,
        save_counterexample,
    )

    spec = load_spec(SCENARIOS / "paper-3.toml")
    real = rules.plan_evasive

    def lying(*a, **k):
        p = real(*a, **k)
        return replace(p, min_clearance_m=p.min_clearance_m + 1.0)

    adv = Adversary("none")
    assert run_one((0, spec, adv, {})).collision_free
    with mock.patch.object(rules, "plan_evasive", lying):
        r = run_one((0, spec, adv, {}))
        assert not r.collision_free and r.first_violation_s is None
        assert r.error is not None and r.error.startswith("plan contract:") and "reports clearance" in r.error
        assert r.fates
        path = save_counterexample(tmp_path / "cex.json", spec, adv, r)
        s2, a2, fates, ov, doc = load_counterexample(path)
        run = replay_simulator(s2, a2, fates, ov).run()
    assert run.world.contract_findings and doc["error"] == r.error
    assert run.world.contract_findings[0] in r.error


@pytest.mark.parametrize("engine", ["tree"])
def test_the_tree_engine_checks_the_plans_too(engine):
    """The default engine (forks share prefixes) reports the same contract failure as run_one."""
    from ebca.proofs.exhaustive import Adversary, sweep

    spec = load_spec(SCENARIOS / "paper-3.toml")
    real = rules.plan_evasive

    def lying(*a, **k):
        p = real(*a, **k)
        return replace(p, min_clearance_m=p.min_clearance_m + 1.0)

    advs = [Adversary("none"), Adversary("none", delay_s=0.15)]
    with mock.patch.object(rules, "plan_evasive", lying):
        res = sweep(spec, None, advs=advs, workers=1, engine=engine)
    assert len(res.violations) == 2
    assert all(r.error.startswith("plan contract:") for _, r in res.violations)


def test_the_leader_plan_speed_enters_the_tolerance():
    """A leader plan faster than v_L,max widens the Lipschitz tolerance rather than raising a false
    alarm: an honest grid minimum against it passes."""
    spec, w, rec = _paper3()
    t, plan, _, ps = next(r for r in rec if r[1].kind == "evasive" and r[1].feasible)
    fast = Polyline(np.array([[0.0, 5.0, 1.0], [40.0, 5.0, 1.0]]), 3.0 * spec.leader_v_max_mps, 0.0)
    ts = np.linspace(t, t + w.limits.lookahead_s, int(np.ceil(w.limits.lookahead_s / 0.1)) + 1)
    r = float(np.min(np.linalg.norm(plan.trajectory.position(ts) - fast.position(ts), axis=1)))
    assert _problems(spec, w, t, replace(plan, min_clearance_m=r), fast, ps) == []
