"""Exhaustive adversarial simulation: every leader deviation, delay and loss pattern of a grid.

The adversary chooses
* the leader: keep the plan; the spec's own `[leader.actual]` motion (which may break
  Assumption 1 where the spec allows it); switch at t_dev to a heading (grid of times
  from t = 0 up to the horizon x headings, at v_L,max); or pursue the follower at
  v_L,max from t_dev (the same times, and more pursuit starts every `pursuit_step_s`);
* the delay of every message: one value of a grid over [0, tau_max] (both ends in),
  or up to the channel's worst delay where that exceeds a fixed tau_max;
* the losses: none, or any set of up to `max_losses` leader data messages / follower
  requests among the first `loss_window` of each, never more than delta_max in a row.
Each run executes the same automaton as `ebca simulate`. Runs are spread over all
cores (multiprocessing). A violating run is kept with every message's fate, so
`ebca replay` reproduces it exactly.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import tomllib
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from ebca.model.channel import Channel, Fate, Message, ScriptedChannel, SpecChannel
from ebca.model.outputs import atomic_write, separation_verdict
from ebca.model.protocol import build_network
from ebca.model.simulator import SimulationRun, Simulator, network_for
from ebca.model.spec import LeaderMotionSpec, PathSpec, Spec, parse_spec

from .call_contracts import watch_plans

__all__ = ["Grid", "Adversary", "adversaries", "max_adversary_delay_s", "run_one", "sweep", "SweepResult",
           "save_counterexample", "load_counterexample", "spec_with_adversary"]


@dataclass(frozen=True)
class Grid:
    """The adversary's grid. Deviation times: the given ones, or every deviation_step_s from
    t = 0 below the horizon; pursuit also starts every pursuit_step_s (0: no extra starts)."""

    deviation_times_s: tuple[float, ...] | None = None
    headings: int = 8  # directions, evenly spaced
    pursuit: bool = True
    delays: int = 3  # points in [0, tau_max], ends included
    max_losses: int = 1
    loss_window: int = 6
    deviation_step_s: float = 2.0
    pursuit_step_s: float = 0.0
    spec_leader: bool = True  # the spec's own [leader.actual] motion as one more leader
    request_losses: int = 3  # a single lost request among the first this many

    @classmethod
    def quick(cls) -> Grid:
        return cls(deviation_times_s=(0.0, 1.5), headings=4, pursuit=True, delays=2, max_losses=1,
                   loss_window=2, pursuit_step_s=3.0, request_losses=1)

    @classmethod
    def full(cls) -> Grid:
        return cls(deviation_step_s=2.0, pursuit_step_s=1.0)

    def switch_times_s(self, horizon_s: float) -> list[float]:
        if self.deviation_times_s is not None:
            return [t for t in self.deviation_times_s if t < horizon_s]
        n = int(math.ceil(horizon_s / self.deviation_step_s - 1e-9))
        return [round(i * self.deviation_step_s, 9) for i in range(n)]

    def pursuit_times_s(self, horizon_s: float) -> list[float]:
        times = set(self.switch_times_s(horizon_s)) if self.pursuit else set()
        if self.pursuit and self.pursuit_step_s > 0:
            n = int(math.ceil(horizon_s / self.pursuit_step_s - 1e-9))
            times |= {round(i * self.pursuit_step_s, 9) for i in range(n)}
        return sorted(times)

    def describe(self, spec: Spec) -> str:
        h = spec.horizon_s
        return (f"leader: plan{', the spec' + chr(39) + 's own' if self.spec_leader else ''}; "
                f"switch at {self.switch_times_s(h)} s to {self.headings} headings at v_L,max; "
                f"pursuit at v_L,max from {self.pursuit_times_s(h)} s")


@dataclass(frozen=True)
class Adversary:
    deviation: str  # "none" | "spec" (its own leader) | "switch" | "pursuit" | "smooth" (within a_L)
    t_dev_s: float = math.inf
    heading_deg: float = 0.0
    delay_s: float = 0.0
    lost_data: tuple[int, ...] = ()  # 1-based indices of leader data messages
    lost_requests: tuple[int, ...] = ()
    # Per-message delays (the i-th message sent, any kind, gets delays_s[i-1]; later ones
    # delay_s): the falsifier's (proofs/falsify.py) choice; empty on the grid.
    delays_s: tuple[float, ...] = ()
    # The leader's speed after a switch (None: v_L,max): the budgeted grid's speed dimension.
    speed_mps: float | None = None
    # deviation "smooth": the a_L leader's manoeuvre (model/leader_smooth.SWEEP_MANOEUVRES); a turn
    # turns by heading_deg (signed, + left), at the spec's leader.a_max_mps2
    manoeuvre: str = ""

    def to_json(self) -> dict[str, Any]:
        d = {"deviation": self.deviation, "t_dev_s": None if math.isinf(self.t_dev_s)
             else self.t_dev_s, "heading_deg": self.heading_deg, "delay_s": self.delay_s,
             "lost_data": list(self.lost_data), "lost_requests": list(self.lost_requests)}
        if self.delays_s:
            d["delays_s"] = list(self.delays_s)
        if self.speed_mps is not None:
            d["speed_mps"] = self.speed_mps
        if self.manoeuvre:
            d["manoeuvre"] = self.manoeuvre
        return d

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> Adversary:
        return cls(d["deviation"], math.inf if d["t_dev_s"] is None else d["t_dev_s"],
                   d["heading_deg"], d["delay_s"], tuple(d["lost_data"]), tuple(d["lost_requests"]),
                   tuple(d.get("delays_s", ())), d.get("speed_mps"), d.get("manoeuvre", ""))


class AdversaryChannel(Channel):
    """Every message delayed by delay_s; the chosen data messages and requests lost."""

    def __init__(self, adv: Adversary) -> None:
        self.adv = adv
        self.counts = {"data": 0, "request": 0}
        self.sent = 0

    def fate(self, msg: Message) -> Fate:
        lost = False
        if msg.kind in self.counts:
            self.counts[msg.kind] += 1
            n = self.counts[msg.kind]
            lost = n in (self.adv.lost_data if msg.kind == "data" else self.adv.lost_requests)
        self.sent += 1
        delays = self.adv.delays_s
        return Fate(not lost, delays[self.sent - 1] if self.sent <= len(delays) else self.adv.delay_s)


def _loss_sets(n: int, k_max: int, run_max: int) -> Iterator[tuple[int, ...]]:
    for k in range(k_max + 1):
        for combo in itertools.combinations(range(1, n + 1), k):
            run, best, prev = 0, 0, None
            for c in combo:
                run = run + 1 if prev is not None and c == prev + 1 else 1
                best, prev = max(best, run), c
            if best <= max(run_max, 0) or k == 0:
                yield combo


def max_adversary_delay_s(spec: Spec) -> float:
    """The adversary may do whatever the channel can: up to tau_max, or beyond a fixed
    tau_max that the channel's worst delay exceeds (an optimistic bound is a finding)."""
    tau = spec.network.tau_max_s
    if spec.network.estimator is None:
        tau = max(tau, spec.network.worst_delay_s())
    return tau


def adversaries(spec: Spec, grid: Grid) -> list[Adversary]:
    tau = max_adversary_delay_s(spec)
    delays = sorted({tau * i / max(grid.delays - 1, 1) for i in range(grid.delays)}) if tau > 0 \
        else [0.0]
    leaders: list[tuple[str, float, float]] = [("none", math.inf, 0.0)]
    if grid.spec_leader and spec.leader_motion.policy != "plan":
        leaders.append(("spec", spec.leader_motion.switch_time_s, 0.0))
    for t in grid.switch_times_s(spec.horizon_s):
        leaders += [("switch", t, 360.0 * i / grid.headings) for i in range(grid.headings)]
    leaders += [("pursuit", t, 0.0) for t in grid.pursuit_times_s(spec.horizon_s)]
    delta = spec.network.delta_max
    net = spec.network
    if delta == 0 and (net.loss_probability > 0 or net.losses):
        delta = 1  # a lossy channel that states no bound: the adversary may lose one
    losses = list(_loss_sets(grid.loss_window, grid.max_losses, delta)) if delta > 0 else [()]
    out = []
    for (dev, t, h), d, ld in itertools.product(leaders, delays, losses):
        out.append(Adversary(dev, t, h, d, ld))
    if delta > 0:  # lost requests too (single losses)
        for (dev, t, h), d in itertools.product(leaders, delays):
            for r in range(1, min(grid.loss_window, grid.request_losses) + 1):
                out.append(Adversary(dev, t, h, d, (), (r,)))
    return out


def spec_with_adversary(spec: Spec, adv: Adversary) -> Spec:
    if adv.deviation == "spec":
        return spec
    return replace(spec, leader_motion=leader_motion_of(spec, adv))


def leader_motion_of(spec: Spec, adv: Adversary) -> LeaderMotionSpec:
    """The leader's real motion under this adversary."""
    if adv.deviation == "spec":
        return spec.leader_motion
    if adv.deviation == "switch":
        speed = spec.leader_v_max_mps if adv.speed_mps is None else adv.speed_mps
        return LeaderMotionSpec("switch", adv.t_dev_s, PathSpec(speed_mps=speed, heading_deg=adv.heading_deg))
    if adv.deviation == "pursuit":
        return LeaderMotionSpec("pursuit", adv.t_dev_s,
                                PathSpec(speed_mps=spec.leader_v_max_mps, heading_deg=0.0))
    if adv.deviation == "smooth":  # built by model/leader_smooth.smooth_from_spec
        speed = spec.leader_v_max_mps if adv.speed_mps is None else adv.speed_mps
        return LeaderMotionSpec(f"smooth-{adv.manoeuvre}", adv.t_dev_s,
                                PathSpec(speed_mps=speed, heading_deg=adv.heading_deg))
    return LeaderMotionSpec()


@dataclass
class RunResult:
    index: int
    collision_free: bool
    first_violation_s: float | None
    min_separation_m: float
    fates: list[tuple[bool, float]] = field(default_factory=list)
    error: str | None = None


def run_one(args: tuple[int, Spec, Adversary, dict[str, float]]) -> RunResult:
    index, spec, adv, overrides = args
    s = spec_with_adversary(spec, adv)
    try:
        run = watch_plans(Simulator(s, AdversaryChannel(adv), network=network_for(s, overrides))).run()
        return result_of(index, run)
    except Exception as exc:  # a crash is a finding too, never a pass
        return RunResult(index, False, None, float("nan"), [], f"{type(exc).__name__}: {exc}")


def result_of(index: int, run: SimulationRun) -> RunResult:
    """A case's result from its run: the verdict part of `summarize` only (its min separation,
    first violation and collision_free by the same code, `separation_verdict`); the rest of the
    summary (deviation, arrival, set excess: ~80 % of its cost) no verdict reads."""
    s_min, _, first_violation, _, _ = separation_verdict(run)
    # a false claim of an installed plan (the plan contract, proofs/call_contracts.py) fails the run too
    found = run.world.contract_findings
    ok = first_violation is None and not found
    error = f"plan contract: {found[0]}" + (f" (+{len(found) - 1} more)" if len(found) > 1 else "") \
        if found else None
    return RunResult(index, ok, first_violation, float(s_min), [] if ok else list(run.world.fates), error)


@dataclass
class SweepResult:
    runs: int
    violations: list[tuple[Adversary, RunResult]]
    min_separation_m: float
    elapsed_s: float
    grid: Any  # a Grid, or a coverage.BudgetGrid
    workers: int
    engine: str = "plain"  # "plain": every case alone; "tree": proofs/tree.py (prefixes shared)
    tree: Any = None  # the tree engine's tree.TreeStats (distinct runs, simulated time saved)

    @property
    def holds(self) -> bool:
        return not self.violations


# The sweep's engine unless told otherwise (`ebca check --engine`); see proofs/README.md section 10.
DEFAULT_ENGINE = "tree"
ENGINES = ("plain", "tree")


def sweep(spec: Spec, grid: Grid, *, overrides: dict[str, float] | None = None,
          workers: int | None = None, progress: Callable[..., None] | None = None,
          stop_after: int | None = None, scheduler: str | None = None,
          advs: list[Adversary] | None = None, engine: str | None = None) -> SweepResult:
    """Run every adversary of the grid (or the given ones: a budgeted grid of
    proofs/coverage.py); on this machine's cores, or on a dask.distributed cluster when
    `scheduler` is its address ("tcp://host:8786"). engine "plain" runs every case alone,
    "tree" shares the cases' common prefixes (proofs/tree.py; the same results)."""
    import time

    engine = engine or DEFAULT_ENGINE
    if engine not in ENGINES:
        raise ValueError(f"engine: expected one of {ENGINES}, got {engine!r}")
    advs = adversaries(spec, grid) if advs is None else list(advs)
    jobs = [(i, spec, a, dict(overrides or {})) for i, a in enumerate(advs)]
    workers = workers or os.cpu_count() or 1
    t0 = time.perf_counter()
    results: list[RunResult] = []
    stats = None
    if engine == "tree":
        results, stats = _sweep_tree(spec, advs, dict(overrides or {}), workers, progress, stop_after,
                                     scheduler)
        workers = -1 if scheduler is not None else workers
    elif scheduler is not None:
        results = _sweep_dask(scheduler, jobs, progress)
        workers = -1
    elif workers == 1:
        report = _plain_reporter(spec, advs, progress)
        for j in jobs:
            results.append(run_one(j))
            if report:
                report([j[0]])
            if stop_after and sum(not r.collision_free for r in results) >= stop_after:
                break
    else:
        # One run per task, pursuits (the longest runs, up to ~10x a plan run) first: a chunk
        # of several, or a pursuit left to the end, would leave the other workers idle at the
        # tail. Results are keyed by their index, so the order changes no outcome.
        ordered = sorted(jobs, key=lambda j: j[2].deviation != "pursuit")
        report = _plain_reporter(spec, advs, progress)
        with ProcessPoolExecutor(max_workers=workers) as pool:
            for r in pool.map(run_one, ordered, chunksize=1):
                results.append(r)
                if report:
                    report([r.index])
    bad = [(advs[r.index], r) for r in results if not r.collision_free]
    bad.sort(key=lambda x: (x[1].first_violation_s is None, x[1].first_violation_s or 0.0, x[1].index))
    mins = [r.min_separation_m for r in results if not math.isnan(r.min_separation_m)]
    return SweepResult(len(results), bad, min(mins) if mins else float("nan"),
                       time.perf_counter() - t0, grid, workers, engine, stats)


def _plain_reporter(spec: Spec, advs: list[Adversary], progress: Callable[..., None] | None
                    ) -> Callable[[list[int]], None] | None:
    from .tree import case_cost

    return _reporter(progress, [case_cost(spec, a) for a in advs])


def _reporter(progress: Callable[..., None] | None, costs: list[float]
              ) -> Callable[[list[int]], None] | None:
    """progress(done, total) called as results come in; a callback that takes a third argument
    also gets the estimated share of the sweep's work done (by `tree.case_cost`: a pursuit
    counts as `tree.PURSUIT_COST` other cases), which an ETA must use: the runs done are not the work done."""
    if progress is None:
        return None
    import inspect

    try:
        params = inspect.signature(progress).parameters.values()
        takes_share = sum(p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD) for p in params) >= 3 or \
            any(p.kind == p.VAR_POSITIONAL for p in params)
    except (TypeError, ValueError):
        takes_share = False
    total, total_cost = len(costs), sum(costs) or 1.0
    state = {"done": 0, "cost": 0.0}

    def report(indices: list[int]) -> None:
        state["done"] += len(indices)
        state["cost"] += sum(costs[i] for i in indices)
        if takes_share:
            progress(state["done"], total, min(state["cost"] / total_cost, 1.0))
        else:
            progress(state["done"], total)

    return report


def _sweep_tree(spec: Spec, advs: list[Adversary], overrides: dict[str, float], workers: int,
                progress: Callable[..., None] | None, stop_after: int | None,
                scheduler: str | None) -> tuple[list[RunResult], Any]:
    """The tree engine: in-process on one worker; else the cases split into many small top-level
    groups (whole leaders, bounded estimated cost: proofs/tree.py `GROUP_COST`), the costliest
    first, run as tasks of the process pool or of the dask cluster and taken as they complete."""
    from .tree import GROUP_COST, TreeStats, case_cost, run_tree, run_tree_task, top_level_groups

    indexed = list(enumerate(advs))
    total = len(indexed)
    report = _reporter(progress, [case_cost(spec, a) for a in advs])
    if scheduler is None and workers == 1:
        found: list[RunResult] = []
        bad = [0]

        def on_result(r: RunResult) -> bool:
            found.append(r)
            bad[0] += not r.collision_free
            if report:
                report([r.index])
            return bool(stop_after) and bad[0] >= stop_after

        return run_tree(spec, indexed, overrides, on_result)
    groups = top_level_groups(spec, indexed, 2 * max(workers, 1), overrides, max_group_cost=GROUP_COST)
    tasks = [(spec, g, overrides) for g in groups]
    results: list[RunResult] = []
    stats = TreeStats()

    def take(out: tuple[list[RunResult], Any]) -> None:
        results.extend(out[0])
        stats.add(out[1])
        if report:
            report([r.index for r in out[0]])

    if scheduler is not None:
        from dask.distributed import Client, as_completed

        with Client(scheduler, timeout="30s") as client:
            for fut in as_completed(client.map(run_tree_task, tasks, pure=False)):
                take(fut.result())
    else:
        from concurrent.futures import as_completed as completed

        with ProcessPoolExecutor(max_workers=workers) as pool:  # tasks costliest first (tree.py)
            for fut in completed([pool.submit(run_tree_task, t) for t in tasks]):
                take(fut.result())
    assert len(results) == total, (len(results), total)
    return results, stats


def _sweep_dask(address: str, jobs: list, progress: Callable[[int, int], None] | None
                ) -> list[RunResult]:
    """The same runs on a dask.distributed cluster (dask is needed only here)."""
    from dask.distributed import Client, as_completed

    results: list[RunResult] = []
    with Client(address, timeout="30s") as client:
        futures = client.map(run_one, jobs, pure=False)
        for fut in as_completed(futures):
            results.append(fut.result())
            if progress:
                progress(len(results), len(jobs))
    return results


def save_counterexample(path: Path, spec: Spec, adv: Adversary, result: RunResult,
                        overrides: dict[str, float] | None = None) -> Path:
    """Everything needed to replay the run: the spec text, the adversary, every fate."""
    try:
        spec_text = Path(spec.source).read_text(encoding="utf-8")
    except OSError:
        spec_text = None
    doc = {
        "format": "ebca-counterexample/1",
        "spec_source": spec.source,
        "spec_toml": spec_text,
        "method": spec.method,
        "method_overrides": dict(overrides or {}),
        "adversary": adv.to_json(),
        "fates": [[bool(d), float(x)] for d, x in result.fates],
        "first_violation_s": result.first_violation_s,
        "min_separation_m": result.min_separation_m,
        "error": result.error,
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, json.dumps(doc, indent=1) + "\n")
    return path


def load_counterexample(path: Path) -> tuple[Spec, Adversary, list[Fate], dict[str, float], dict]:
    from ebca.model.spec import SpecError

    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise SpecError(str(path), "(file)", "an existing counterexample JSON", "no such file") \
            from None
    except json.JSONDecodeError as exc:
        raise SpecError(str(path), "(syntax)", "valid JSON", str(exc)) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SpecError(str(path), "(file)", "a readable counterexample JSON", str(exc)) from None
    if not isinstance(doc, dict) or doc.get("format") != "ebca-counterexample/1":
        raise SpecError(str(path), "format", "'ebca-counterexample/1'",
                        doc.get("format") if isinstance(doc, dict) else type(doc).__name__)
    if not doc.get("spec_toml"):
        raise SpecError(str(path), "spec_toml", "the embedded spec text", None)
    try:
        data = tomllib.loads(doc["spec_toml"])
    except (tomllib.TOMLDecodeError, TypeError) as exc:
        raise SpecError(str(path), "spec_toml", "the embedded spec as TOML text", str(exc)) from None
    spec = parse_spec(data, doc.get("spec_source", str(path)))
    key = "method"
    try:  # (a hand-edited file: a missing or malformed field is named, not a traceback)
        spec = spec.with_method(doc["method"])
        key = "adversary"
        adv = Adversary.from_json(doc["adversary"])
        key = "fates"
        fates = [Fate(bool(d), float(x)) for d, x in doc["fates"]]
        key = "method_overrides"
        overrides = {str(k): float(v) for k, v in dict(doc.get("method_overrides", {})).items()}
    except SpecError:
        raise
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise SpecError(str(path), key, "the field as `ebca check` writes it", repr(exc)) from None
    return spec, adv, fates, overrides, doc


def replay_simulator(spec: Spec, adv: Adversary, fates: list[Fate],
                     overrides: dict[str, float]) -> Simulator:
    s = spec_with_adversary(spec, adv)
    return watch_plans(Simulator(s, ScriptedChannel(fates, SpecChannel(s.network)),
                                 network=build_network(s, overrides)))
