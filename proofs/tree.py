"""The sweep's tree engine: many adversary cases advanced together while their choices agree.

Adversary cases share long prefixes: a leader that deviates at t_dev flies and sends the plan
until t_dev; a loss pattern is "no loss" until its first lost message; a delay pattern is
shared up to the first message whose delay differs. This engine runs one `Simulator` (the
one of `ebca simulate`, nothing re-implemented) per group of cases that have agreed so far,
and forks it (`Simulator.fork`, a deep copy) where they diverge:

* the leader: the group is advanced (`advance_to`) up to the earliest deviation time among
  its cases that do not fly the group's leader yet; there the cases deviating now are
  split off, each leader into a fork that flies it from then on (built by
  `leader_from_spec`, as a lone run builds it). Every query of the leader before or at
  t_dev answers the plan (model/leader.py: `t <= switch_time_s`), so the prefix is the
  lone run's;
* the channel: the group's channel asks the channel of every case (each its own
  `AdversaryChannel`, advanced in lock-step on the same messages, i.e. in the state of its
  lone run) for the fate of each message sent. Where the fates differ, the cases are
  partitioned by fate: the first part continues in this simulator, every other part in a
  fork taken at this instant (inside `draw_fate`, the message just taken from the outbox).
  A fork resumes exactly where the lone run is: the message is put back at the front of
  its outbox with its fate already decided, `draw_fate` finishes the outbox, the message
  being received (if any) is done with, and `advance_to` goes on.

A group that reaches the horizon is a leaf: all its cases had the same leader before the
horizon and the same fate for every message sent, so their lone runs are this one run; it is
summarised once and its result given to each (the distinct-run count is the leaves). A leaf
still simulates its own tail, from the fork it starts at to the horizon: no order of the
dimensions shares that, so lone_s / leaf_tail_s bounds the sharing (TreeStats.sharing_bound;
proofs/README.md section 10, "Scale").
`advance_to(a)` followed by `advance_to(b)` fires the same transitions as `advance_to(b)`
(the real-time bridge relies on this too). tests/test_tree_engine.py compares every case's
fates, events, minimum separation and verdict with its lone run (`exhaustive.run_one`).
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from ebca.model.channel import Channel, Fate, Message
from ebca.model.leader import leader_from_spec
from ebca.model.rules import World, draw_fate
from ebca.model.simulator import SimulationRun, Simulator, network_for
from ebca.model.spec import Spec

from .exhaustive import (
    Adversary,
    AdversaryChannel,
    RunResult,
    leader_motion_of,
    result_of,
    run_one,
    spec_with_adversary,
    watch_plans,
)

__all__ = ["TreeStats", "run_tree", "top_level_groups", "case_cost", "PURSUIT_COST", "GROUP_COST"]

_PLAN = "plan"


@dataclass
class _Case:
    index: int
    adv: Adversary
    spec: Spec  # the spec under this adversary (its leader motion)
    leader_key: Any  # cases with one key fly the same leader before the horizon
    t_dev_s: float  # when its leader leaves the plan (inf: never)
    channel: AdversaryChannel = field(init=False)

    def __post_init__(self) -> None:
        self.channel = AdversaryChannel(self.adv)


@dataclass
class TreeStats:
    """What the sharing saved: simulated time of the tree against that of the lone runs."""

    cases: int = 0
    leaves: int = 0  # distinct runs: groups of cases whose runs are one run
    forks_leader: int = 0
    forks_channel: int = 0
    simulated_s: float = 0.0  # simulated seconds actually advanced, over every node
    lone_s: float = 0.0  # simulated seconds the lone runs would advance (cases x horizon)
    fallbacks: int = 0  # cases run alone because a fork failed (never changes a result)
    nodes: int = 0  # segments run: the root(s) and every fork, each advanced from its start to its end
    # simulated seconds of the leaves' own segments (from the fork a leaf starts at to the horizon):
    # no sharing of prefixes can save them, so lone_s / leaf_tail_s bounds the sharing factor
    leaf_tail_s: float = 0.0
    tasks: int = 0  # top-level groups run (one per worker task; 1 in one process)

    @property
    def saved_share(self) -> float:
        return 1.0 - self.simulated_s / self.lone_s if self.lone_s > 0 else 0.0

    @property
    def sharing_factor(self) -> float:
        """Simulated seconds of the lone runs per simulated second of the tree (1: nothing shared)."""
        return self.lone_s / self.simulated_s if self.simulated_s > 0 else 1.0

    @property
    def sharing_bound(self) -> float:
        """The best sharing factor these cases allow: every leaf still runs its own tail."""
        return self.lone_s / self.leaf_tail_s if self.leaf_tail_s > 0 else 1.0

    def to_json(self) -> dict[str, Any]:
        return {"cases": self.cases, "distinct_runs_simulated": self.leaves,
                "forks_leader": self.forks_leader, "forks_channel": self.forks_channel,
                "nodes": self.nodes, "simulated_s": self.simulated_s, "lone_s": self.lone_s,
                "saved_share": self.saved_share, "sharing_factor": self.sharing_factor,
                "leaf_tail_s": self.leaf_tail_s, "sharing_bound": self.sharing_bound,
                "fallbacks": self.fallbacks, "tasks": self.tasks}

    def add(self, other: TreeStats) -> None:
        for k in ("cases", "leaves", "forks_leader", "forks_channel", "simulated_s", "lone_s", "fallbacks",
                  "nodes", "leaf_tail_s", "tasks"):
            setattr(self, k, getattr(self, k) + getattr(other, k))


class _TreeError(RuntimeError):
    """The engine itself failed (not the simulated run): the cases are run alone instead."""


class _GroupChannel(Channel):
    """The channel of one group: the fate its cases agree on, or a fork per disagreeing part."""

    def __init__(self, engine: _Engine, cases: list[_Case], decided: Fate | None = None) -> None:
        self.engine = engine
        self.cases = cases
        self.sim: Simulator | None = None
        self.decided = decided  # the fate of the message a fork resumes with (already drawn)

    def fate(self, msg: Message) -> Fate:
        if self.decided is not None:
            f, self.decided = self.decided, None
            return f
        parts: dict[Fate, list[_Case]] = {}
        for c in self.cases:
            parts.setdefault(c.channel.fate(msg), []).append(c)
        if len(parts) == 1:
            return next(iter(parts))
        (keep, kept), *others = parts.items()
        for f, cases in others:
            self.engine.fork_at_fate(self, msg, f, cases)
        self.cases = kept
        return keep


@dataclass
class _Node:
    sim: Simulator
    channel: _GroupChannel
    leader_key: Any
    resume: bool  # forked inside draw_fate: finish that draw first
    start_s: float
    split_s: float = -1.0  # its cases' last disagreement with any other case (the start, or a hand-over)

    def __post_init__(self) -> None:
        self.split_s = max(self.split_s, self.start_s)


class _FollowerSource:
    """The follower's true position as build_world hands it to the leader (a pursuit chases it).
    An object, not a closure: a fork's deep copy then chases the fork's own follower."""

    def __init__(self, world: World) -> None:
        self.world = world

    def __call__(self, t: float) -> np.ndarray:
        return self.world.follower_position(t)

    def batch(self, ts: np.ndarray) -> np.ndarray:
        return self.world.follower_positions(ts)


def _fly(sim: Simulator, spec: Spec) -> None:
    """From now on the simulator's leader flies the motion of `spec` (a case's leader), built by
    `leader_from_spec` as a lone run builds it, chasing this simulator's own follower."""
    sim.spec = sim.world.spec = spec
    sim.world.leader.motion = leader_from_spec(spec, _FollowerSource(sim.world))


def _leader_key(spec: Spec, adv: Adversary) -> tuple[Any, float]:
    motion = leader_motion_of(spec, adv)
    if motion.policy == "plan":
        return _PLAN, math.inf
    return repr(motion), float(motion.switch_time_s)


class _Engine:
    def __init__(self, spec: Spec, overrides: dict[str, float],
                 on_result: Callable[[RunResult], bool] | None,
                 on_leaf: Callable[[SimulationRun, list[int]], None] | None = None) -> None:
        self.on_leaf = on_leaf
        self.spec = spec
        self.overrides = overrides
        self.horizon_s = spec.horizon_s
        self.stack: list[_Node] = []
        self.results: list[RunResult] = []
        self.stats = TreeStats()
        self.on_result = on_result  # returns True to stop the exploration
        self.stopped = False
        self.alone: list[_Case] = []  # cases whose fork failed: run alone (never changes a result)

    # ------------------------------------------------------------------ forks
    def _fork(self, sim: Simulator, channel: _GroupChannel, extra: tuple = ()) -> tuple[Simulator, tuple]:
        memo: dict[int, Any] = {id(sim.world.channel): channel}
        try:
            import copy

            child = sim.fork(memo)
            copied = copy.deepcopy(extra, memo)
        except Exception as exc:  # noqa: BLE001 - an engine failure, reported as a fallback
            raise _TreeError(f"fork failed: {type(exc).__name__}: {exc}") from exc
        channel.sim = child
        return child, copied

    def fork_at_fate(self, parent: _GroupChannel, msg: Message, fate: Fate, cases: list[_Case]) -> None:
        assert parent.sim is not None
        child_channel = _GroupChannel(self, cases, decided=fate)
        try:
            child, (msg_copy,) = self._fork(parent.sim, child_channel, (msg,))
        except _TreeError:
            self.alone.extend(cases)
            return
        child.world.outbox.insert(0, msg_copy)
        node = self._current
        self.stack.append(_Node(child, child_channel, node.leader_key, True, child._t))
        self.stats.forks_channel += 1

    def _fork_leader(self, node: _Node, cases: list[_Case]) -> None:
        child_channel = _GroupChannel(self, cases)
        try:
            child, _ = self._fork(node.sim, child_channel)
        except _TreeError:
            self.alone.extend(cases)
            return
        _fly(child, cases[0].spec)
        self.stack.append(_Node(child, child_channel, cases[0].leader_key, False, child._t))
        self.stats.forks_leader += 1

    def _hand_over(self, node: _Node, cases: list[_Case]) -> None:
        """The node's own simulator goes on with the last leader due when no case is left to fly the
        node's leader: what a fork would copy, without the copy, so the segment the node has run is
        this leaf's and no simulated second belongs to no leaf (proofs/README.md section 14)."""
        _fly(node.sim, cases[0].spec)
        node.channel.cases = cases
        node.leader_key = cases[0].leader_key
        node.split_s = node.sim._t
        self.stats.forks_leader += 1

    # ------------------------------------------------------------------ nodes
    def root(self, cases: list[_Case]) -> None:
        s = spec_with_adversary(self.spec, Adversary("none"))
        channel = _GroupChannel(self, cases)
        sim = watch_plans(Simulator(s, channel, network=network_for(s, self.overrides)))  # (forks inherit it)
        channel.sim = sim
        self.stack.append(_Node(sim, channel, _PLAN, False, 0.0))

    def _advance(self, node: _Node, t_s: float) -> None:
        before = node.sim._t
        node.sim.advance_to(t_s)
        self.stats.simulated_s += max(node.sim._t - before, 0.0)

    def _run_node(self, node: _Node) -> None:
        sim, ch = node.sim, node.channel
        if node.resume:  # the rest of the draw_fate this fork was taken in, and of its receipt
            draw_fate(sim.world, sim._t)
            sim.world.current_msg = None
        while True:
            pending = [c for c in ch.cases if c.leader_key != node.leader_key]
            t_stop = min([self.horizon_s] + [c.t_dev_s for c in pending])
            self._advance(node, t_stop)
            pending = [c for c in ch.cases if c.leader_key != node.leader_key]
            at_end = t_stop >= self.horizon_s
            due = [c for c in pending if at_end or c.t_dev_s <= t_stop]
            if due:
                by_leader: dict[Any, list[_Case]] = {}
                for c in due:
                    by_leader.setdefault(c.leader_key, []).append(c)
                gone = {id(c) for c in due}
                staying = [c for c in ch.cases if id(c) not in gone]
                groups = list(by_leader.values())
                last = groups.pop() if not staying else None
                for group in groups:
                    self._fork_leader(node, group)
                ch.cases = staying
                if last is not None:  # nobody stays with this leader: the last group takes the node over
                    self._hand_over(node, last)
                continue
            if at_end:
                self._leaf(node)
                return

    def _leaf(self, node: _Node) -> None:
        run = node.sim.finish()
        if self.on_leaf is not None:
            self.on_leaf(run, [c.index for c in node.channel.cases])
        res = result_of(-1, run)
        self.stats.leaves += 1
        self.stats.leaf_tail_s += self.horizon_s - node.split_s
        for c in node.channel.cases:
            self._emit(replace(res, index=c.index, fates=list(res.fates)))

    def _emit(self, r: RunResult) -> None:
        self.results.append(r)
        if self.on_result is not None and self.on_result(r):
            self.stopped = True

    def run(self) -> None:
        while self.stack and not self.stopped:
            node = self.stack.pop()
            self._current = node
            self.stats.nodes += 1
            try:
                self._run_node(node)
            except Exception as exc:  # a crash is a finding too, never a pass (as run_one)
                for c in node.channel.cases:
                    self._emit(RunResult(c.index, False, None, float("nan"), [],
                                         f"{type(exc).__name__}: {exc}"))
        while self.alone and not self.stopped:  # the engine failed, not the run: run them alone
            c = self.alone.pop()
            self.stats.fallbacks += 1
            self._emit(run_one((c.index, self.spec, c.adv, dict(self.overrides))))


def _cases(spec: Spec, jobs: list[tuple[int, Adversary]]) -> list[_Case]:
    out = []
    for i, adv in jobs:
        key, t_dev = _leader_key(spec, adv)
        out.append(_Case(i, adv, spec_with_adversary(spec, adv), key, t_dev))
    return out


def run_tree(spec: Spec, jobs: list[tuple[int, Adversary]], overrides: dict[str, float] | None = None,
             on_result: Callable[[RunResult], bool] | None = None,
             on_leaf: Callable[[SimulationRun, list[int]], None] | None = None,
             ) -> tuple[list[RunResult], TreeStats]:
    """Run the cases (index, adversary) as one tree; a RunResult per case, as run_one gives it.

    on_result is called with each result as it is found; returning True stops the
    exploration (the results found so far are returned). on_leaf sees each distinct run
    and the indices of the cases it is the run of (the tests compare it with lone runs)."""
    eng = _Engine(spec, dict(overrides or {}), on_result, on_leaf)
    cases = _cases(spec, jobs)
    eng.stats.cases = len(cases)
    eng.stats.tasks = 1
    eng.stats.lone_s = len(cases) * spec.horizon_s
    if cases:
        eng.root(cases)
        eng.run()
    return eng.results, eng.stats


def run_tree_task(args: tuple[Spec, list[tuple[int, Adversary]], dict[str, float]]
                  ) -> tuple[list[RunResult], TreeStats]:
    """One top-level group, in a worker process or on a dask worker."""
    spec, jobs, overrides = args
    return run_tree(spec, jobs, overrides)


class _Diverged(Exception):
    def __init__(self, parts: list[list[_Case]]) -> None:
        self.parts = parts


class _ProbeChannel(Channel):
    """The root's channel until the cases first disagree on a fate (then: stop, with the parts)."""

    def __init__(self, cases: list[_Case]) -> None:
        self.cases = cases

    def fate(self, msg: Message) -> Fate:
        parts: dict[Fate, list[_Case]] = {}
        for c in self.cases:
            parts.setdefault(c.channel.fate(msg), []).append(c)
        if len(parts) > 1:
            raise _Diverged(list(parts.values()))
        return next(iter(parts))


def first_split(spec: Spec, jobs: list[tuple[int, Adversary]], overrides: dict[str, float] | None = None
                ) -> list[list[tuple[int, Adversary]]]:
    """The cases partitioned by the first message fate they disagree on, found by running the
    root (the plan leader) until then or until the first deviation of a leader (one part)."""
    cases = _cases(spec, jobs)
    s = spec_with_adversary(spec, Adversary("none"))
    t_stop = min([spec.horizon_s] + [c.t_dev_s for c in cases if c.leader_key != _PLAN])
    try:
        Simulator(s, _ProbeChannel(cases), network=network_for(s, dict(overrides or {}))).advance_to(t_stop)
    except _Diverged as d:
        return [[(c.index, c.adv) for c in p] for p in d.parts]
    except Exception:  # noqa: BLE001 - the runs will meet it again and report it
        pass
    return [list(jobs)]


# The cost model of a case, in units of a non-pursuit case: a pursuit costs about PURSUIT_COST of
# them (its planner replans against a leader that closes in all the time). Measured on the default
# grid of paper-3 with the tree engine, one process, per leader kind (loaded machine): plan 0.16,
# the spec's own leader 0.17, switch 0.048, pursuit 1.15 CPU-s per case, i.e. a pursuit ~16 times
# the non-pursuit mean (0.071). Used to balance the top-level groups, to weight the sweep's
# progress and ETA, and to hold pursuits back in the budgeted grid (proofs/coverage.py); it
# changes no result of a run.
PURSUIT_COST = 16.0
# The estimated cost of one top-level group (a task) when the sweep asks for groups of bounded
# cost: ~60 non-pursuit cases (a few CPU-s on paper-3), so that results arrive every few seconds
# on every worker and a progress line never waits for a quarter of the sweep (proofs/README.md 10).
GROUP_COST = 60.0
# The leaders that chase the follower (cost PURSUIT_COST): the instant one and the a_L one.
PURSUIT_POLICIES = ("pursuit", "smooth-pursuit")


def case_cost(spec: Spec, adv: Adversary) -> float:
    """The estimated cost of one case (see PURSUIT_COST): what the groups are balanced by."""
    return PURSUIT_COST if leader_motion_of(spec, adv).policy in PURSUIT_POLICIES else 1.0


def top_level_groups(spec: Spec, jobs: list[tuple[int, Adversary]], n: int,
                     overrides: dict[str, float] | None = None,
                     max_group_cost: float | None = None) -> list[list[tuple[int, Adversary]]]:
    """Split the cases into at most n groups (tasks for workers), costliest first, losing as
    little sharing as possible: first by the first message fate they disagree on (those parts
    share nothing after it, `first_split`); where that gives fewer than n parts, each part by
    whole leaders (a leader's cases share the most: its delays and losses). The pieces are
    balanced by an estimated cost (`case_cost`), costliest first into the lightest group.

    With max_group_cost, pieces are split further until none costs more (a single leader's
    cases in two contiguous halves as the last resort: they still share their prefix up to
    their first disagreeing fate inside each half), and there are at least total / max_group_cost
    groups: many small tasks, so that results come back all the time and no worker idles at
    the end while another runs a quarter of the sweep."""
    costs = {i: case_cost(spec, a) for i, a in jobs}
    keys = {i: _leader_key(spec, a) for i, a in jobs}

    def cost(piece: list[tuple[int, Adversary]]) -> float:
        return sum(costs[i] for i, _ in piece)

    def halves(piece: list[tuple[int, Adversary]], by_case: bool) -> list[list[tuple[int, Adversary]]] | None:
        by_leader: dict[Any, list[tuple[int, Adversary]]] = {}
        t_of: dict[Any, float] = {}
        for i, adv in piece:
            key, t_of[key] = keys[i]
            by_leader.setdefault(key, []).append((i, adv))
        if len(by_leader) < 2:
            if not by_case or len(piece) < 2:
                return None
            ordered = sorted(piece, key=lambda x: x[0])
            return [ordered[:len(ordered) // 2], ordered[len(ordered) // 2:]]
        # contiguous in t_dev, of about equal cost: leaders that deviate late stay together, so the
        # plan's prefix up to their deviation is run in few groups, not in every one
        ordered_keys = sorted(by_leader, key=lambda k: (t_of[k], str(k)))
        half, acc, cut = cost(piece) / 2.0, 0.0, 1
        for j, key in enumerate(ordered_keys[:-1]):
            acc += cost(by_leader[key])
            cut = j + 1
            if acc >= half:
                break
        return [[c for k in ordered_keys[:cut] for c in by_leader[k]],
                [c for k in ordered_keys[cut:] for c in by_leader[k]]]

    parts = first_split(spec, jobs, overrides) if n > 1 or max_group_cost is not None else [list(jobs)]
    pieces = [(cost(p), p) for p in parts]
    while True:  # halve the costliest piece until there are enough, and none too big
        pieces.sort(key=lambda cp: cp[0])
        few = len(pieces) < n
        split = None
        for k in range(len(pieces) - 1, -1, -1):
            big = max_group_cost is not None and pieces[k][0] > max_group_cost
            if not (few or big):
                break  # sorted by cost: no piece before this one is too big either
            if (h := halves(pieces[k][1], big)) is not None:
                split = (k, h)
                break
        if split is None:
            break
        pieces[split[0]:split[0] + 1] = [(cost(h), h) for h in split[1]]
    if max_group_cost is not None:
        n = max(n, math.ceil(sum(c for c, _ in pieces) / max_group_cost))
    n = max(1, min(n, len(pieces)))
    groups: list[list[tuple[int, Adversary]]] = [[] for _ in range(n)]
    lightest = [(0.0, j) for j in range(n)]  # a heap of (load, group): costliest piece into the lightest
    for c, piece in sorted(pieces, key=lambda cp: (-cp[0], cp[1][0][0])):
        load, j = heapq.heappop(lightest)
        groups[j].extend(piece)
        heapq.heappush(lightest, (load + c, j))
    order = [j for _, j in sorted(lightest, key=lambda lj: (-lj[0], lj[1]))]
    return [sorted(groups[j], key=lambda x: x[0]) for j in order if groups[j]]
