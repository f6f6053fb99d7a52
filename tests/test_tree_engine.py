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
    adversaries,
    load_counterexample,
    replay_simulator,
    result_of,
    save_counterexample,
    spec_with_adversary,
    sweep,
)
from ebca.proofs.tree import run_tree, top_level_groups
from ebca.spec import SCENARIOS
from hypothesis import given, settings
from hypothesis import strategies as st

# A short horizon keeps every run cheap; the prefixes and the forks are those of a long one.
_H_S = 3.0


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
    # every leaf's own segment is simulated once: the tree's time is at least the leaves' tails
    assert 0 < stats.leaf_tail_s <= stats.simulated_s + 1e-9
    # no segment is run and dropped: every one (the roots, every fork) ends as a distinct run, so
    # the prefix a group ran is never simulated again nor thrown away (a hand-over, not a fork,
    # where no case is left to fly the group's leader)
    assert stats.nodes == stats.leaves and stats.fallbacks == 0
    assert stats.sharing_factor <= stats.sharing_bound + 1e-9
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
        # the plain loop's verdict (result_of: summarize's separation part only) is summarize's too
        alone = result_of(i, lone)
        assert (alone.collision_free, alone.first_violation_s, alone.min_separation_m) == \
            (bool(summ["collision_free"]), summ["first_violation_s"], float(summ["min_separation_m"]))
        assert alone.fates == ([] if alone.collision_free else list(lone.world.fates))
    return stats


def test_tree_equals_lone_runs_on_a_small_grid():
    spec = _spec()
    tau = spec.network.tau_max_s
    none, own = Adversary("none"), Adversary("spec", spec.leader_motion.switch_time_s)
    pursuit = Adversary("pursuit", 2.5)
    advs = [replace(none, delay_s=d, lost_data=ld, lost_requests=lr)
            for d in (0.0, tau) for ld, lr in (((), ()), ((1,), ()), ((), (1,)))]
    advs += [replace(own, delay_s=tau, lost_data=ld) for ld in ((), (1,))]
    # a pursuit whose cases fork on a lost message after its start (the fork chases its own follower)
    advs += [replace(pursuit, lost_data=ld) for ld in ((), (5,))]
    advs.append(replace(none, delays_s=(0.0, 0.0, tau)))  # diverges from the plan's at the 3rd message
    stats = _assert_tree_equals_lone(spec, advs)
    # the sharing is real: leaders fork off the plan, losses and delays off each other
    assert stats.forks_leader >= 2 and stats.forks_channel >= 4
    assert stats.saved_share > 0.1, stats


def test_a_group_whose_cases_all_leave_hands_its_simulator_over():
    """Switches only, no plan case: at the last deviation time no case is left to fly the plan; the
    group's simulator goes on with that leader instead of being copied and dropped."""
    spec = _spec()
    advs = [Adversary("switch", 0.5, 90.0), Adversary("switch", 1.5, 270.0),
            Adversary("switch", 1.5, 0.0, speed_mps=spec.leader_v_max_mps / 2)]
    stats = _assert_tree_equals_lone(spec, advs)
    assert stats.nodes == stats.leaves == 3 and stats.forks_leader == 3
    # the simulated time: the plan's prefix to 1.5 s once, the tails after each deviation once
    assert stats.simulated_s == pytest.approx(3 * _H_S - 0.5 - 1.5)
    assert stats.leaf_tail_s == pytest.approx(3 * _H_S - 0.5 - 1.5 - 1.5)


_POOL_TIMES = (0.0, 0.5, 1.5, 2.5)


@st.composite
def _small_grid(draw):
    tau = _spec().network.tau_max_s
    n = draw(st.integers(2, 3))
    out = []
    for _ in range(n):
        kind = draw(st.sampled_from(["none", "switch", "switch", "pursuit"]))
        t = draw(st.sampled_from(_POOL_TIMES[1:] if kind == "pursuit" else _POOL_TIMES))
        if kind == "pursuit":
            t = 2.4 + t / 5  # a late pursuit: cheap, and it still forks off the plan
        adv = Adversary(kind, t if kind != "none" else math.inf,
                        draw(st.sampled_from([0.0, 135.0, 270.0])) if kind == "switch" else 0.0,
                        draw(st.sampled_from([0.0, tau])),
                        tuple(draw(st.sets(st.integers(1, 6), max_size=1))),
                        tuple(draw(st.sets(st.integers(1, 2), max_size=1))),
                        tuple(draw(st.lists(st.sampled_from([0.0, tau / 2, tau]), max_size=3))))
        out.append(adv)
    return out


@settings(max_examples=3)
@given(advs=_small_grid())
def test_tree_equals_lone_runs_on_generated_grids(advs):
    _assert_tree_equals_lone(_spec(), advs)


@st.composite
def _budget_dimensions(draw):
    """Cases over the budgeted grid's dimensions (proofs/coverage.py): switch speeds, the delay
    levels (both ends of [0, tau_max] and the channel's worst where it exceeds a fixed tau_max) per
    message, and loss patterns within delta_max of data and requests jointly; one leader per draw
    plus the plan, so that the cases part on the channel at several messages."""
    from ebca.proofs.coverage import delay_levels_s

    spec = _spec()
    levels = delay_levels_s(spec, 3)
    vmax = spec.leader_v_max_mps
    t = draw(st.sampled_from(_POOL_TIMES))
    leader = Adversary("switch", t, draw(st.sampled_from([0.0, 90.0, 225.0])),
                       speed_mps=draw(st.sampled_from([None, vmax / 2])))
    loss = st.lists(st.integers(1, 6), max_size=2, unique=True).map(sorted).filter(
        lambda xs: all(b - a > spec.network.delta_max for a, b in zip(xs, xs[1:], strict=False)))
    out = []
    for base in (Adversary("none"), leader):
        for _ in range(draw(st.integers(1, 2))):
            out.append(replace(base, delay_s=draw(st.sampled_from(levels)),
                               delays_s=tuple(draw(st.lists(st.sampled_from(levels), max_size=4))),
                               lost_data=tuple(draw(loss)),
                               lost_requests=tuple(draw(st.sets(st.integers(1, 3), max_size=1)))))
    return out


@settings(max_examples=3, deadline=None)
@given(advs=_budget_dimensions())
def test_tree_equals_lone_runs_over_the_budget_dimensions(advs):
    _assert_tree_equals_lone(_spec(), advs)


def _fates(adv, n_messages: int):
    """The fate a case's channel gives each message of a stream of every kind (as AdversaryChannel
    counts them: data and requests by kind, per-message delays by the order of sending)."""
    from ebca.model.channel import Message

    ch = AdversaryChannel(adv)
    kinds = ("request", "data", "ack", "nack")
    return tuple(ch.fate(Message(kinds[k % 4], "FL" if k % 4 in (0, 2) else "LF", 0.0, k, False))
                 for k in range(n_messages))


@pytest.mark.parametrize("name,budget", [("paper-3", 240), ("paper-3", 2400), ("paper-3", 10_000),
                                         ("paper-1", 240)])
def test_every_case_of_a_budget_grid_is_a_distinct_adversary(name, budget):
    """The distinct cases counted are distinct adversaries: no two give the same leader and the same
    fate to every message of a stream longer than every window (so the count has no duplicates)."""
    from ebca.proofs.coverage import budget_grid

    spec = load_spec(SCENARIOS / f"{name}.toml")
    from ebca.proofs.coverage import _leader_key

    g = budget_grid(spec, runs=budget)
    assert g.runs == len(g.adversaries) <= budget
    r = g.resolution
    # longer than every window: each kind is sent at least window + 1 times, every message counted
    n = 4 * (max(r.data_loss_window, r.request_loss_window, r.per_message_delays) + 2)
    keys: dict = {}
    sigs = set()
    for a in g.adversaries:
        leader = (a.deviation, a.t_dev_s, a.heading_deg, a.speed_mps)
        if leader not in keys:
            keys[leader] = _leader_key(spec, a)  # the leader it flies before the horizon
        sigs.add((keys[leader], _fates(a, n)))
    assert len(sigs) == g.runs


def test_top_level_groups_partition_the_cases_and_keep_what_shares():
    spec = load_spec(SCENARIOS / "paper-3.toml")
    from ebca.proofs.coverage import budget_grid
    from ebca.proofs.tree import first_split

    jobs = list(enumerate(budget_grid(spec, runs=240).adversaries))
    parts = first_split(spec, jobs)
    assert len(parts) == 6  # 3 delay levels x the first request (the first message) lost or not
    part_of = {i: k for k, p in enumerate(parts) for i, _ in p}
    for n in (1, 2, 4):
        groups = top_level_groups(spec, jobs, n)
        assert len(groups) <= n and sorted(i for g in groups for i, _ in g) == [i for i, _ in jobs]
        for g in groups:  # a group holds whole leaders of one part, or whole parts
            keys = {(part_of[i], a.deviation, a.t_dev_s, a.heading_deg, a.speed_mps) for i, a in g}
            for i, a in jobs:
                if (part_of[i], a.deviation, a.t_dev_s, a.heading_deg, a.speed_mps) in keys:
                    assert (i, a) in g
    assert len(top_level_groups(spec, jobs, 1)) == 1


def test_tree_sweep_on_two_workers_finds_what_the_plain_loop_finds_and_replays(tmp_path):
    spec = _spec("paper-2")  # the earlier method: lossy cases violate (at 2.73 s)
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
    assert len(res.violations) == 1 and res.runs < len(adversaries(spec, grid))


def test_unknown_engine_is_refused():
    with pytest.raises(ValueError, match="engine"):
        sweep(_spec(), Grid.quick(), engine="fast", advs=[])
    from ebca.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["check", "paper-3", "--engine", "fast"])
    assert exc.value.code == 2


def test_the_coverage_states_where_the_tree_parts_each_dimension():
    from ebca.proofs.coverage import Resolution, grid_for_resolution

    spec = load_spec(SCENARIOS / "paper-3.toml")
    for m in (0, 2):
        dims = {d.name: d for d in grid_for_resolution(spec, Resolution(per_message_delays=m)).dimensions}
        assert all(d.forks_at and d.to_json()["forks_at"] == d.forks_at for d in dims.values())
        assert dims["deviation time"].forks_at == "at t_dev"
        assert dims["delay"].forks_at == ("at t = 0 (the first message)" if m == 0 else "at message 3 sent")


# ------------------------------------------------------------------ scale IV: progress, groups, order


def test_groups_of_bounded_cost_partition_a_large_grid():
    """With a group cost bound the sweep's tasks are many and small (whole leaders where they fit,
    a leader's cases in halves where not): every case in exactly one group, no group above the bound
    unless it is one case, and at least total cost / bound groups (issue 11: progress that never stalls)."""
    from ebca.proofs.coverage import budget_grid
    from ebca.proofs.tree import GROUP_COST, case_cost

    spec = _spec()  # the short horizon: the same grid, a cheaper first_split probe
    jobs = list(enumerate(budget_grid(spec, runs=2400).adversaries))
    total = sum(case_cost(spec, a) for _, a in jobs)
    for bound in (GROUP_COST, 7.0):
        groups = top_level_groups(spec, jobs, 4, max_group_cost=bound)
        assert sorted(i for g in groups for i, _ in g) == [i for i, _ in jobs]
        costs = [sum(case_cost(spec, a) for _, a in g) for g in groups]
        assert len(groups) >= math.ceil(total / bound) > 4
        # packing puts pieces of at most `bound` into the lightest group: none exceeds twice the bound
        assert all(c <= 2 * bound or len(g) == 1 for c, g in zip(costs, groups, strict=True))
        assert costs == sorted(costs, reverse=True)  # costliest first: no long task left to the end


def test_a_multi_group_sweep_reports_progress_before_it_ends(monkeypatch):
    """Results are taken as each group completes, with the estimated share of the work done: the
    first report comes long before the end, the share grows to 1, and the cases are all there."""
    import ebca.proofs.tree as tree_mod

    monkeypatch.setattr(tree_mod, "GROUP_COST", 3.0)
    spec = _spec()
    tau = spec.network.tau_max_s
    advs = [Adversary(kind, t, h, d) for kind, t, h in (("none", math.inf, 0.0), ("switch", 0.5, 90.0),
                                                        ("switch", 1.5, 180.0), ("pursuit", 2.6, 0.0))
            for d in (0.0, tau)]
    seen = []
    res = sweep(spec, None, workers=2, engine="tree", advs=advs,
                progress=lambda done, total, share: seen.append((done, total, share)))
    assert res.runs == len(advs) and res.tree.cases == len(advs)
    assert len(seen) >= 4 and seen[0][0] < len(advs) and seen[-1][:2] == (len(advs), len(advs))
    shares = [s for _, _, s in seen]
    assert shares == sorted(shares) and shares[0] < 1.0 and shares[-1] == pytest.approx(1.0)


def test_check_progress_prints_a_line_while_no_result_comes(monkeypatch, capsys):
    """Off a terminal the sweep prints a line at least every HEARTBEAT_S even between results (a long
    tree group), with an ETA from the estimated share of the work done."""
    import io
    import time

    from rich.console import Console

    from ebca import cli

    monkeypatch.setattr(cli._sweep_progress, "HEARTBEAT_S", 0.2)
    with cli._sweep_progress(Console(file=io.StringIO()), 10) as progress:
        progress(1, 10, 0.25)
        time.sleep(1.0)
        progress(10, 10, 1.0)
    lines = capsys.readouterr().err.splitlines()
    beats = [x for x in lines if x.startswith("ebca check: 1/10 runs")]
    assert len(beats) >= 3, lines  # the report of the result, then heartbeats with no new result
    assert all("25 % of the estimated work, ETA ~" in x for x in beats)
    assert lines[-1].startswith("ebca check: 10/10 runs") and "ETA" not in lines[-1]


@pytest.mark.parametrize("budget", [240, 1250, "default", 10_000])
def test_the_budget_refines_pursuit_starts_last(budget):
    """Cheap cases first: past the former default's resolution the dimensions that multiply the
    pursuits (channel dimensions, pursuit starts) wait for the switch dimensions, the pursuit starts
    only while their estimated cost share stays within PURSUIT_SHARE; every grid of a larger budget
    runs every case of the old default's (nested resolutions), and the next one adds no pursuit to it."""
    from ebca.proofs.coverage import (
        DEFAULT_BUDGET_RUNS,
        FLOOR,
        PURSUIT_FLOOR,
        PURSUIT_SHARE,
        Resolution,
        budget_grid,
        grid_for_resolution,
        pursuit_share,
    )
    from ebca.proofs.coverage import _leader_key as key

    spec = load_spec(SCENARIOS / "paper-3.toml")
    g = budget_grid(spec, runs=DEFAULT_BUDGET_RUNS if budget == "default" else budget)
    r = g.resolution
    assert r.pursuit_times >= PURSUIT_FLOOR
    assert r.pursuit_times == PURSUIT_FLOOR or pursuit_share(spec, r) <= PURSUIT_SHARE
    old_default = Resolution(deviation_times=2, headings=2, speeds=2, **FLOOR)
    if budget == 240:
        assert r == old_default  # the default of before is unchanged at its budget

    def cases(grid, only=None):
        return {(key(spec, a), a.delays_s, a.delay_s, a.lost_data, a.lost_requests) for a in grid.adversaries
                if only is None or a.deviation == only}

    old = grid_for_resolution(spec, old_default)
    assert cases(old) <= cases(g)
    if budget == 1250:  # more cases, all of them switches: the same pursuits as before
        assert cases(g, "pursuit") == cases(old, "pursuit") and g.runs >= 5 * old.runs
    # the old order (every dimension in turn) spends the same budget on more pursuits
    before = budget_grid(spec, runs=g.runs, pursuits_last=False)
    assert sum(a.deviation == "pursuit" for a in before.adversaries) >= \
        sum(a.deviation == "pursuit" for a in g.adversaries)
