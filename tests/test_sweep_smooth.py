"""The sweep's a_L leader (model/leader_smooth.py, proofs/coverage.py "a_L leader" rows): a leader
within the acceleration bound the spec states, as one more leader dimension of the default grid."""

from __future__ import annotations

import math
import tomllib
from dataclasses import replace

import numpy as np
import pytest
from ebca.model.leader import leader_from_spec
from ebca.model.spec import load_spec, parse_spec
from ebca.proofs.coverage import (
    DEFAULT_BUDGET_RUNS,
    SMOOTH_MANOEUVRES,
    Resolution,
    budget_grid,
    grid_for_resolution,
    smooth_leaders,
)
from ebca.proofs.exhaustive import Adversary, leader_motion_of, spec_with_adversary
from ebca.spec import SCENARIOS
from hypothesis import given, settings
from hypothesis import strategies as st

from .test_tree_engine import _assert_tree_equals_lone

DATA = __import__("pathlib").Path(__file__).parent / "data"


def _paper3(a_l: float | None = None, accel_ball: bool = False, horizon_s: float | None = None):
    d = tomllib.loads((SCENARIOS / "paper-3.toml").read_text())
    if a_l is not None:
        d["leader"]["a_max_mps2"] = a_l
    if accel_ball:
        d["scenario"]["prediction_set"] = "accel_ball"
        d["leader"].pop("actual")  # (an instant switch is outside the accel_ball premise)
    spec = parse_spec(d, "paper-3-al")
    return spec if horizon_s is None else replace(spec, horizon_s=horizon_s)


def test_the_a_l_leaders_are_in_the_default_grid_exactly_where_the_spec_states_a_l():
    plain = budget_grid(load_spec(SCENARIOS / "paper-3.toml"), runs=DEFAULT_BUDGET_RUNS)
    assert plain.runs == 648 and not any(a.deviation == "smooth" for a in plain.adversaries)
    rows = {d.name: d for d in plain.dimensions}
    assert rows["a_L leader"].count == 0 and "states no leader.a_max_mps2" in rows["a_L leader"].resolution
    for spec in (_paper3(1.0), _paper3(2.0, accel_ball=True), load_spec(DATA / "paper-3-al.toml")):
        g = budget_grid(spec, runs=DEFAULT_BUDGET_RUNS)
        assert g.runs <= DEFAULT_BUDGET_RUNS
        smooth = [a for a in g.adversaries if a.deviation == "smooth"]
        per_leader = len({(a.delays_s, a.delay_s, a.lost_data, a.lost_requests) for a in g.adversaries})
        assert {(a.manoeuvre, a.heading_deg, a.speed_mps) for a in smooth} == set(SMOOTH_MANOEUVRES)
        assert len(smooth) == len(SMOOTH_MANOEUVRES) * g.resolution.smooth_times * per_leader
        rows = {d.name: d for d in g.dimensions}
        assert rows["a_L manoeuvre"].count == len(SMOOTH_MANOEUVRES)
        assert f"a_L = {spec.leader_a_max_mps2:g} m/s^2" in rows["a_L manoeuvre"].resolution
        assert rows["a_L leader start"].values == [spec.horizon_s * (i + 0.5) / g.resolution.smooth_times
                                                   for i in range(g.resolution.smooth_times)]
        assert rows["a_L leader start"].corner_argument.startswith("none")
        assert rows["leaders"].values["smooth"] == len(SMOOTH_MANOEUVRES) * g.resolution.smooth_times


@pytest.mark.parametrize("n", [1, 3, 9])
def test_the_a_l_leader_starts_are_nested(n):
    spec = _paper3(1.0)

    def starts(k):
        advs = smooth_leaders(spec, Resolution(smooth_times=k))
        return {(a.t_dev_s, a.manoeuvre, a.heading_deg) for a in advs}

    coarse, fine = starts(n), starts(3 * n)
    assert coarse < fine and len(fine) == 3 * len(coarse)
    assert Resolution(smooth_times=n).refined("smooth_times") == Resolution(smooth_times=3 * n)
    assert all(0 < t < spec.horizon_s for t, _, _ in fine)


class _Follower:
    def __call__(self, t):
        return np.array([0.4 * t, 2.2 + 0.3 * t, 1.0])


@given(a_l=st.floats(0.2, 6.0), t_dev=st.floats(0.0, 4.0), k=st.integers(0, len(SMOOTH_MANOEUVRES) - 1))
@settings(max_examples=25, deadline=None)
def test_every_sweep_manoeuvre_flies_within_a_l_and_v_l_and_keeps_the_plan_before_its_start(a_l, t_dev, k):
    """What the a_L rows claim of their leaders: |a| <= a_L and |v| <= v_L,max at every step, the
    plan up to the start, position continuous, and a turn turns by the angle it names."""
    m, turn, v = SMOOTH_MANOEUVRES[k]
    spec = _paper3(a_l)
    adv = Adversary("smooth", t_dev, turn, manoeuvre=m, speed_mps=v)
    leader = leader_from_spec(spec_with_adversary(spec, adv), _Follower())
    ts = np.linspace(0.0, 12.0, 2401)
    pos, vel = leader.positions(ts), leader.velocities(ts)
    acc = leader.accelerations()
    assert len(acc) > 0
    assert np.linalg.norm(acc, axis=1).max() <= a_l * (1 + 1e-9)
    assert np.linalg.norm(vel, axis=1).max() <= spec.leader_v_max_mps * (1 + 1e-9)
    assert np.abs(np.diff(pos, axis=0)).max() <= spec.leader_v_max_mps * (ts[1] - ts[0]) * (1 + 1e-6)
    plain = leader_from_spec(replace(spec, leader_motion=leader_motion_of(spec, Adversary("none"))))
    before = ts <= t_dev
    assert np.allclose(pos[before], plain.positions(ts[before]))
    if m == "turn":  # the last velocity is the plan's turned by `turn` about +z (a turn at a_L ends by 12 s)
        v0 = plain.velocity(t_dev)
        c, s = math.cos(math.radians(turn)), math.sin(math.radians(turn))
        want = np.array([c * v0[0] - s * v0[1], s * v0[0] + c * v0[1], v0[2]])
        assert np.allclose(vel[-1], want, atol=1e-6)
    if m in ("brake", "brake-go"):  # it stops: some step at rest after the start
        assert np.linalg.norm(leader.node_velocities(), axis=1).min() < 1e-9


def test_a_smooth_adversary_survives_the_counterexample_json():
    adv = Adversary("smooth", 1.5, -90.0, 0.1, (1,), (), (), None, "turn")
    assert Adversary.from_json(adv.to_json()) == adv
    assert Adversary.from_json(Adversary("pursuit", 2.0).to_json()).manoeuvre == ""


def test_the_tree_gives_a_l_leaders_their_lone_runs():
    """The tree engine forks an a_L leader at its start as it forks a switch (nothing of the
    leader's state before the start): every case's fates, events and verdict are its lone run's."""
    spec = _paper3(1.0, accel_ball=True, horizon_s=1.6)
    advs = [Adversary("none")] + [Adversary("smooth", t, turn, delay_s=d, manoeuvre=m, speed_mps=v)
                                  for (m, turn, v), t, d in ((SMOOTH_MANOEUVRES[0], 0.4, 0.15),
                                                             (SMOOTH_MANOEUVRES[4], 0.4, 0.0),
                                                             (SMOOTH_MANOEUVRES[6], 0.8, 0.15))]
    stats = _assert_tree_equals_lone(spec, advs)
    assert stats.forks_leader >= 2


def test_the_grid_costs_a_l_pursuits_as_pursuits():
    from ebca.proofs.tree import PURSUIT_COST, case_cost

    spec = _paper3(1.0)
    g = grid_for_resolution(spec, Resolution(smooth_times=1))
    costs = {a.manoeuvre: case_cost(spec, a) for a in g.adversaries if a.deviation == "smooth"}
    assert costs["pursuit"] == PURSUIT_COST and costs["turn"] == costs["brake"] == 1.0


def test_a_smooth_counterexample_replays_exactly(tmp_path):
    """What `ebca replay` does with a saved a_L case: the same leader, fates and distances."""
    from ebca.model.outputs import summarize
    from ebca.model.simulator import Simulator, network_for
    from ebca.proofs.exhaustive import (
        AdversaryChannel,
        RunResult,
        load_counterexample,
        replay_simulator,
        save_counterexample,
    )

    from .tomlwrite import dumps

    d = tomllib.loads((DATA / "paper-3-al.toml").read_text())
    d["scenario"]["horizon_s"] = 2.5
    p = tmp_path / "short.toml"
    p.write_text(dumps(d), encoding="utf-8")
    spec = load_spec(p)
    adv = Adversary("smooth", 0.5, 0.0, 0.15, (1,), manoeuvre="pursuit")
    s = spec_with_adversary(spec, adv)
    run = Simulator(s, AdversaryChannel(adv), network=network_for(s, {})).run()
    fates = list(run.world.fates)
    out = save_counterexample(tmp_path / "cx.json", spec, adv,
                              RunResult(0, False, 1.0, float(summarize(run)["min_separation_m"]), fates))
    spec2, adv2, fates2, overrides, _ = load_counterexample(out)
    assert adv2 == adv and [(f.delivered, f.delay_s) for f in fates2] == fates
    again = replay_simulator(spec2, adv2, fates2, overrides).run()
    assert list(again.world.fates) == fates
    assert float(summarize(again)["min_separation_m"]) == float(summarize(run)["min_separation_m"])
    assert np.array_equal(again.world.leader.motion.positions(np.linspace(0, 2.5, 51)),
                          run.world.leader.motion.positions(np.linspace(0, 2.5, 51)))
