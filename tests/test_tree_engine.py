"""The tree engine (proofs/tree.py) gives every case exactly its lone run's results."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from ebca.model.outputs import summarize
from ebca.model.simulator import Simulator, network_for
from ebca.model.spec import load_spec
from ebca.proofs.exhaustive import (
    Adversary,
    AdversaryChannel,
    Grid,
    load_counterexample,
    replay_simulator,
    save_counterexample,
    spec_with_adversary,
    sweep,
)
from ebca.proofs.tree import run_tree, top_level_groups
from ebca.spec import SCENARIOS
from hypothesis import given, settings
from hypothesis import strategies as st

# A short horizon keeps every run cheap; the prefixes and the forks are those of a long one.
_H_S = 4.0


def _spec(name: str = "paper-3"):
    return replace(load_spec(SCENARIOS / f"{name}.toml"), horizon_s=_H_S)


def _lone(spec, adv):
    """The case run alone from t = 0, as exhaustive.run_one runs it (the run kept)."""
    s = spec_with_adversary(spec, adv)
    return Simulator(s, AdversaryChannel(adv), network=network_for(s, {})).run()


def _assert_tree_equals_lone(spec, advs):
    leaves: dict[int, tuple[str, list]] = {}

    def on_leaf(run, indices):
        for i in indices:
            leaves[i] = (repr(run.world.events), list(run.world.fates))

    results, stats = run_tree(spec, list(enumerate(advs)), on_leaf=on_leaf)
    assert sorted(r.index for r in results) == list(range(len(advs)))
    assert stats.leaves <= len(advs) and stats.simulated_s <= stats.lone_s + 1e-9
    by_index = {r.index: r for r in results}
    for i, adv in enumerate(advs):
        lone = _lone(spec, adv)
        summ = summarize(lone)
        events, fates = leaves[i]
        assert fates == list(lone.world.fates), adv
        assert events == repr(lone.world.events), adv
        r = by_index[i]
        assert r.error is None, r.error
        assert r.collision_free == bool(summ["collision_free"]), adv
        assert r.first_violation_s == summ["first_violation_s"], adv
        assert r.min_separation_m == float(summ["min_separation_m"]), adv
    return stats


def test_tree_equals_lone_runs_on_a_small_grid():
    spec = _spec()
    tau = spec.network.tau_max_s
    leaders = [Adversary("none"), Adversary("spec", spec.leader_motion.switch_time_s),
               Adversary("switch", 1.0, 90.0), Adversary("pursuit", 3.5)]
    advs = [replace(a, delay_s=d, lost_data=ld, lost_requests=lr)
            for a in leaders for d in (0.0, tau) for ld, lr in (((), ()), ((1,), ()), ((), (1,)))]
    advs.append(replace(leaders[0], delay_s=0.0, delays_s=(0.0, 0.0, tau)))  # diverges at the 3rd
    stats = _assert_tree_equals_lone(spec, advs)
    # the sharing is real: leaders fork off the plan, losses and delays off each other
    assert stats.forks_leader >= 3 and stats.forks_channel >= 3
    assert stats.saved_share > 0.1, stats


_POOL_TIMES = (0.0, 0.5, 1.5, 2.5)


@st.composite
def _small_grid(draw):
    tau = _spec().network.tau_max_s
    n = draw(st.integers(2, 4))
    out = []
    for _ in range(n):
        kind = draw(st.sampled_from(["none", "switch", "switch", "pursuit"]))
        t = draw(st.sampled_from(_POOL_TIMES[1:] if kind == "pursuit" else _POOL_TIMES))
        if kind == "pursuit":
            t = 3.0 + t / 5  # a late pursuit: cheap, and it still forks off the plan
        adv = Adversary(kind, t if kind != "none" else math.inf,
                        draw(st.sampled_from([0.0, 135.0, 270.0])) if kind == "switch" else 0.0,
                        draw(st.sampled_from([0.0, tau])),
                        tuple(draw(st.sets(st.integers(1, 3), max_size=1))),
                        tuple(draw(st.sets(st.integers(1, 2), max_size=1))),
                        tuple(draw(st.lists(st.sampled_from([0.0, tau / 2, tau]), max_size=3))))
        out.append(adv)
    return out


@settings(max_examples=4)
@given(advs=_small_grid())
def test_tree_equals_lone_runs_on_generated_grids(advs):
    _assert_tree_equals_lone(_spec(), advs)


def test_top_level_groups_partition_whole_leaders():
    spec = load_spec(SCENARIOS / "paper-3.toml")
    from ebca.proofs.coverage import budget_grid

    jobs = list(enumerate(budget_grid(spec, runs=240).adversaries))
    groups = top_level_groups(spec, jobs, 8)
    assert sorted(i for g in groups for i, _ in g) == [i for i, _ in jobs]
    leader = {}
    for k, g in enumerate(groups):
        for _, adv in g:
            key = (adv.deviation, adv.t_dev_s, adv.heading_deg, adv.speed_mps)
            assert leader.setdefault(key, k) == k  # a leader's cases stay together


def test_tree_sweep_on_two_workers_finds_what_the_plain_loop_finds_and_replays(tmp_path):
    spec = load_spec(SCENARIOS / "paper-2.toml")
    grid = Grid(deviation_times_s=(1.5,), headings=2, pursuit=False, delays=1, max_losses=1,
                loss_window=2)
    plain = sweep(spec, grid, workers=1, engine="plain")
    seen = []
    tree = sweep(spec, grid, workers=2, engine="tree", progress=lambda d, n: seen.append((d, n)))
    assert tree.engine == "tree" and tree.tree.cases == tree.runs == plain.runs
    assert seen[-1] == (plain.runs, plain.runs)

    def key(res):
        return sorted((a.to_json()["heading_deg"], a.lost_data, a.lost_requests, r.first_violation_s,
                       r.min_separation_m, tuple(r.fates)) for a, r in res.violations)

    assert plain.violations and key(tree) == key(plain)
    assert tree.min_separation_m == plain.min_separation_m
    adv, res = tree.violations[0]
    spec2, adv2, fates, overrides, doc = load_counterexample(save_counterexample(tmp_path / "c.json", spec,
                                                                                 adv, res))
    replayed = summarize(replay_simulator(spec2, adv2, fates, overrides).run())
    assert abs(replayed["first_violation_s"] - doc["first_violation_s"]) <= 1e-9


def test_tree_sweep_stops_after_the_first_violation():
    spec = _spec("paper-2")
    grid = Grid(deviation_times_s=(1.5,), headings=2, pursuit=False, delays=1, max_losses=1,
                loss_window=2)
    res = sweep(spec, grid, workers=1, engine="tree", stop_after=1)
    assert len(res.violations) == 1 and res.runs < len(__import__("ebca.proofs.exhaustive", fromlist=["x"])
                                                        .adversaries(spec, grid))


def test_unknown_engine_is_refused():
    with pytest.raises(ValueError, match="engine"):
        sweep(_spec(), Grid.quick(), engine="fast", advs=[])
