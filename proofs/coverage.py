"""The budgeted sweep: each adversary dimension's resolution chosen from a budget, and what it covered.

A budgeted grid is the full product of its dimensions (every combination is run):
* leader: the plan; the spec's own `[leader.actual]`; a switch at each of `deviation_times`
  times i*H/n in [0, H) to each of `headings` directions at each of `speeds` speeds
  v_L,max*k/n (k = 1..n); a pursuit at v_L,max from each of `pursuit_times` times i*H/n;
* where the spec states the leader's acceleration bound a_L (leader.a_max_mps2): a leader within
  a_L (model/leader_smooth.py) leaving the plan at each of `smooth_times` times (i + 1/2)*H/n
  (n = 1, 3, 9, ...: nested by tripling; the first is H/2, mid-encounter on most geometries),
  with each manoeuvre of SMOOTH_MANOEUVRES (turns of +-90 and 180 deg at constant speed, a brake
  to a stop, a stop-and-go towards the follower, a speed-up to v_L,max, a pursuit), every one
  at |a| <= a_L and |v| <= v_L,max: the adversary an accel_ball premise allows, which the instant
  switches and pursuits are not;
* delays: the first `per_message_delays` messages each get any of the delay levels, every
  later message any one level. Levels: `delay_levels` points evenly spaced in [0, tau_max]
  (both ends in), plus the channel's worst delay where it exceeds a fixed tau_max;
* losses: every set of the first `data_loss_window` leader data messages and (jointly) every
  set of the first `request_loss_window` follower requests with no run longer than delta_max
  (1 for a lossy channel that states none; nothing for a lossless one).
Every level sequence is nested (the points at n are among those at 2n), so a grid that is
at least as fine in every dimension runs every case of the coarser one. Cases that are
provably the same run are run once: a deviation at t >= H (no position before the horizon
changes: the same run as the plan), the spec's own leader when it equals a grid leader. The
budget is a number of runs, or seconds (a cost model timed on one plan run and one pursuit
run of the spec).

No continuous dimension has an argument that its grid corners are the worst cases (the
closed loop is not monotone in any of them; see proofs/README.md section 10): the grid is a
sample of them, and the obligations carry the proof for the continuum.
"""

from __future__ import annotations

import functools
import itertools
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from typing import Any

from ebca.model.spec import Spec, SpecError

from .exhaustive import Adversary, _loss_sets, leader_motion_of, run_one

__all__ = ["Resolution", "BudgetGrid", "budget_grid", "grid_for_resolution", "time_per_run_s",
           "DEFAULT_BUDGET_RUNS", "CORNER_ARGUMENTS", "pursuit_share", "pursuits_held_back"]

# The default `ebca check` budget: 648 distinct runs on paper-3 (4 deviation times x 4 headings at
# v_L,max/2 and v_L,max, 2 pursuit starts = 36 pursuits, delays 0, tau_max/2, tau_max, the first 2 data
# messages and the first request), 75 s wall on this project's 2-core machine near idle (merged main,
# s7). The next grid (--budget 1000: 972 runs, 54 pursuits) is estimated at >= 115 s; see
# proofs/README.md section 10, "Scale V".
DEFAULT_BUDGET_RUNS = 650

# Each continuous dimension: is there an argument that its grid's corners are worst cases?
CORNER_ARGUMENTS: dict[str, str] = {
    "deviation time": "none: the closed loop is not monotone in t_dev (it decides which messages still "
                      "carry the old plan and where the follower is when the plan changes); sampled",
    "heading": "none: no symmetry of the geometry is known to the sweep; sampled",
    "speed": "none: a slower leader is not provably safer for the closed loop (it meets other plans of the "
             "follower); sampled. The obligations cover every speed <= v_L,max",
    "pursuit start": "none: the closed loop is not monotone in the pursuit's start; sampled",
    "a_L leader start": "none: as the deviation time (the closed loop is not monotone in it); sampled. "
                        "The manoeuvres are seven named ones, not the continuum of paths within a_L",
    "delay": "none: a shorter delay moves receipts and so events, not monotonically; sampled. The range's "
             "ends are the channel's: no delivery is later than its top level. The obligations "
             "(set_soundness, timeliness) are proved for every delay in [0, tau_max]",
}

_CAPS = {"smooth_times": 81,
         "deviation_times": 256, "headings": 64, "speeds": 8, "pursuit_times": 256, "delay_levels": 17,
         "per_message_delays": 12, "data_loss_window": 16, "request_loss_window": 16}
# The order in which the budget refines the dimensions (one step of each in turn).
_ORDER = ("data_loss_window", "deviation_times", "headings", "delay_levels", "pursuit_times",
          "request_loss_window", "per_message_delays", "speeds", "smooth_times")
# Cheap cases first, pursuits last (issue 11 item 2). A pursuit case costs ~PURSUIT_COST other cases
# (proofs/tree.py, measured), and every leader, pursuits included, gets every channel pattern: a
# step of a channel dimension multiplies the pursuits too, a step of a switch dimension adds only
# switch cases (the cheapest on average: ~0.05 CPU-s each on paper-3, with a heavy tail of single
# slow-leader cases: proofs/README.md 10, "Scale IV"). So past FLOOR (the former default's
# resolution of the dimensions in _LAST) the dimensions in _LAST are refined only in a pass where no
# other dimension could be, one step at a time in _LAST's order, and the pursuit starts only while
# the pursuits' estimated share of the grid's cost stays within PURSUIT_SHARE.
_LAST = ("data_loss_window", "delay_levels", "request_loss_window", "per_message_delays", "pursuit_times",
         "smooth_times")
FLOOR = {"pursuit_times": 2, "delay_levels": 3, "data_loss_window": 2, "request_loss_window": 1,
         "per_message_delays": 0, "smooth_times": 1}
PURSUIT_FLOOR = FLOOR["pursuit_times"]
PURSUIT_SHARE = 0.5


@dataclass(frozen=True)
class Resolution:
    """Points per dimension (see the module docstring)."""

    deviation_times: int = 1
    headings: int = 1
    speeds: int = 1
    pursuit_times: int = 1
    delay_levels: int = 2
    per_message_delays: int = 0
    data_loss_window: int = 0
    request_loss_window: int = 0
    smooth_times: int = 1  # starts of the a_L leaders (none where the spec states no a_L)

    def refined(self, name: str) -> Resolution | None:
        """The next nested level of one dimension (None at its cap)."""
        n = getattr(self, name)
        if name in ("per_message_delays", "data_loss_window", "request_loss_window"):
            nxt = n + 1
        elif name == "delay_levels":
            nxt = 2 * n - 1  # 2, 3, 5, 9, 17: the old points stay
        elif name == "smooth_times":
            nxt = 3 * n  # midpoints (i + 1/2) H / n: 1, 3, 9, 27, 81 keep the old points
        else:
            nxt = 2 * n
        return None if nxt > _CAPS[name] else replace(self, **{name: nxt})


def _nested(n: int, top: float) -> list[float]:
    return [round(top * i / n, 9) for i in range(n)]


def _midpoints(n: int, top: float) -> list[float]:
    """(i + 1/2) top / n: nested when n triples."""
    return [round(top * (i + 0.5) / n, 9) for i in range(n)]


@dataclass
class Dimension:
    name: str
    kind: str  # "continuous" | "discrete"
    resolution: str
    values: list[Any]
    count: int
    corner_argument: str | None  # continuous dimensions only
    # where the tree engine (proofs/tree.py) parts the cases that differ in this dimension: the
    # later, the more of their runs is shared (each still simulates its own rest to the horizon)
    forks_at: str = ""

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class BudgetGrid:
    """A budgeted grid: its resolution, its distinct adversaries and what they cover."""

    resolution: Resolution
    budget: str  # "240 runs", "150 s (estimated ...)"
    adversaries: list[Adversary]
    dimensions: list[Dimension]
    generated: int  # combinations before deduplication
    deduplicated: dict[str, int]  # reason -> combinations removed as the same run

    @property
    def runs(self) -> int:
        return len(self.adversaries)

    def to_json(self) -> dict[str, Any]:
        return {"budget": self.budget, "resolution": asdict(self.resolution),
                "distinct_runs": self.runs, "generated": self.generated,
                "deduplicated": dict(self.deduplicated),
                "dimensions": [d.to_json() for d in self.dimensions]}


def _loss_run_cap(spec: Spec) -> int:
    net = spec.network
    delta = net.delta_max
    if delta == 0 and (net.loss_probability > 0 or net.losses):
        delta = 1  # a lossy channel that states no bound: the adversary may lose one
    return delta


def delay_levels_s(spec: Spec, n: int) -> list[float]:
    """n points of [0, tau_max] (ends in), and the channel's worst delay where a fixed tau_max is below it."""
    net = spec.network
    tau = net.tau_max_s
    levels = {0.0} if tau <= 0 else {tau * i / (n - 1) for i in range(n)}
    if net.estimator is None and net.worst_delay_s() > tau:
        levels.add(net.worst_delay_s())
    return sorted(levels)


def _leaders(spec: Spec, r: Resolution) -> tuple[list[Adversary], dict[str, int]]:
    """The distinct leaders (delays and losses left empty), and the duplicates removed."""
    h, vmax = spec.horizon_s, spec.leader_v_max_mps
    cands = [Adversary("none")]
    if spec.leader_motion.policy != "plan":
        cands.append(Adversary("spec", spec.leader_motion.switch_time_s))
    speeds = [round(vmax * k / r.speeds, 9) for k in range(1, r.speeds + 1)]
    for t, i, v in itertools.product(_nested(r.deviation_times, h), range(r.headings), speeds):
        cands.append(Adversary("switch", t, 360.0 * i / r.headings, speed_mps=None if v == vmax else v))
    cands += [Adversary("pursuit", t) for t in _nested(r.pursuit_times, h)]
    cands += smooth_leaders(spec, r)
    seen: dict[Any, Adversary] = {}
    dup: dict[str, int] = {}
    for a in cands:
        key = _leader_key(spec, a)
        if key in seen:
            reason = ("a deviation at or after the horizon is the plan" if key == "plan"
                      else "the spec's own leader is a grid leader")
            dup[reason] = dup.get(reason, 0) + 1
            continue
        seen[key] = a
    return list(seen.values()), dup


# The a_L leader's manoeuvres at each start: (manoeuvre, signed turn in deg, speed: None = v_L,max)
SMOOTH_MANOEUVRES: tuple[tuple[str, float, float | None], ...] = (
    ("turn", 90.0, None), ("turn", -90.0, None), ("turn", 180.0, None), ("brake", 0.0, None),
    ("brake-go", 0.0, None), ("speed-up", 0.0, None), ("pursuit", 0.0, None))


def smooth_leaders(spec: Spec, r: Resolution) -> list[Adversary]:
    """The a_L leaders of the grid: none unless the spec states leader.a_max_mps2. A turn keeps the
    speed the plan has at the start (the SmoothLeader turn), the others fly to v_L,max."""
    if spec.leader_a_max_mps2 is None:
        return []
    return [Adversary("smooth", t, turn, manoeuvre=m, speed_mps=v)
            for t in _midpoints(r.smooth_times, spec.horizon_s) for m, turn, v in SMOOTH_MANOEUVRES]


def _leader_key(spec: Spec, a: Adversary) -> Any:
    """Two leaders with one key fly the same positions and send the same plans before the horizon."""
    motion = leader_motion_of(spec, a)
    if motion.policy == "plan" or motion.switch_time_s >= spec.horizon_s:
        return "plan"
    return motion


def _delay_patterns(spec: Spec, r: Resolution) -> list[tuple[tuple[float, ...], float]]:
    """(per-message delays of the first messages, delay of every later one); the per-message
    tuple is canonical: trailing entries equal to the later delay are dropped."""
    levels = delay_levels_s(spec, r.delay_levels)
    out = []
    for combo in itertools.product(levels, repeat=r.per_message_delays + 1):
        first, rest = list(combo[:-1]), combo[-1]
        while first and first[-1] == rest:
            first.pop()
        out.append((tuple(first), rest))
    return out


def _loss_patterns(spec: Spec, r: Resolution) -> list[tuple[tuple[int, ...], tuple[int, ...]]]:
    cap = _loss_run_cap(spec)
    if cap <= 0:
        return [((), ())]
    data = list(_loss_sets(r.data_loss_window, r.data_loss_window, cap))
    reqs = list(_loss_sets(r.request_loss_window, r.request_loss_window, cap))
    return list(itertools.product(data, reqs))


def _counts(spec: Spec, r: Resolution) -> tuple[int, int, int]:
    """(leaders, of them pursuits) x delay patterns x loss patterns, without building the product."""
    leaders, _ = _leaders(spec, r)
    n_l = len(leaders)
    n_p = sum(a.deviation == "pursuit" or (a.deviation == "spec" and spec.leader_motion.policy == "pursuit")
              or (a.deviation == "smooth" and a.manoeuvre == "pursuit") for a in leaders)
    per = len(_delay_patterns(spec, r)) * len(_loss_patterns(spec, r))
    return n_l * per, n_p * per, per


def grid_for_resolution(spec: Spec, r: Resolution, budget: str = "") -> BudgetGrid:
    leaders, dup = _leaders(spec, r)
    delays = _delay_patterns(spec, r)
    losses = _loss_patterns(spec, r)
    advs = [replace(a, delay_s=rest, delays_s=first, lost_data=ld, lost_requests=lr)
            for a, (first, rest), (ld, lr) in itertools.product(leaders, delays, losses)]
    per = len(delays) * len(losses)
    return BudgetGrid(r, budget, advs, _dimensions(spec, r, leaders, len(delays), losses),
                      len(advs) + sum(dup.values()) * per, {k: v * per for k, v in dup.items()})


def _dimensions(spec: Spec, r: Resolution, leaders: list[Adversary], n_delay_patterns: int,
                losses: list[tuple[tuple[int, ...], tuple[int, ...]]]) -> list[Dimension]:
    h, vmax = spec.horizon_s, spec.leader_v_max_mps
    levels = delay_levels_s(spec, r.delay_levels)
    worst = " and the channel's worst delay" if levels[-1] > spec.network.tau_max_s else ""
    cap = _loss_run_cap(spec)
    speeds = [round(vmax * k / r.speeds, 9) for k in range(1, r.speeds + 1)]
    headings = [360.0 * i / r.headings for i in range(r.headings)]
    kinds = [a.deviation for a in leaders]

    def lossy(text: str) -> str:
        return text if cap > 0 else "none (the channel loses nothing)"

    dims = [
        Dimension("deviation time", "continuous", f"every {h / r.deviation_times:g} s in [0, {h:g}) s",
                  _nested(r.deviation_times, h), r.deviation_times, CORNER_ARGUMENTS["deviation time"]),
        Dimension("heading", "continuous", f"every {360.0 / r.headings:g} deg", headings, r.headings,
                  CORNER_ARGUMENTS["heading"]),
        Dimension("speed", "continuous", f"v_L,max*k/{r.speeds}, k = 1..{r.speeds}", speeds, r.speeds,
                  CORNER_ARGUMENTS["speed"]),
        Dimension("pursuit start", "continuous",
                  f"every {h / r.pursuit_times:g} s in [0, {h:g}) s at v_L,max",
                  _nested(r.pursuit_times, h), r.pursuit_times, CORNER_ARGUMENTS["pursuit start"]),
        Dimension("delay", "continuous", f"{r.delay_levels} levels evenly in [0, tau_max]{worst}", levels,
                  len(levels), CORNER_ARGUMENTS["delay"]),
        Dimension("per-message delays", "discrete", f"the first {r.per_message_delays} messages each any "
                  "delay level, every later one any one level", [r.per_message_delays], n_delay_patterns,
                  None),
        Dimension("data losses", "discrete", lossy(f"every set of the first {r.data_loss_window} data "
                  f"messages, runs <= {cap}"), [r.data_loss_window], len({ld for ld, _ in losses}), None),
        Dimension("request losses", "discrete", lossy(f"every set of the first {r.request_loss_window} "
                  f"requests, runs <= {cap}"), [r.request_loss_window], len({lr for _, lr in losses}), None),
        Dimension("leaders", "discrete", "the plan, the spec's own, the switches, the pursuits, the a_L "
                  "leaders (distinct)",
                  {k: kinds.count(k) for k in ("none", "spec", "switch", "pursuit", "smooth")}, len(leaders),
                  None),
    ] + _smooth_dimensions(spec, r)
    first_later = "at t = 0 (the first message)" if r.per_message_delays == 0 else \
        f"at message {r.per_message_delays + 1} sent"
    for d in dims:
        d.forks_at = _FORKS_AT.get(d.name, "") or first_later
    return dims


def _smooth_dimensions(spec: Spec, r: Resolution) -> list[Dimension]:
    """The a_L leader's rows of the coverage report (one saying why there is none without a_L)."""
    h, al = spec.horizon_s, spec.leader_a_max_mps2
    if al is None:
        return [Dimension("a_L leader", "discrete", "none: the spec states no leader.a_max_mps2 (its leaders "
                          "are the switches and pursuits, which turn instantly)", [], 0, None)]
    names = [f"{m}{f' {t:+g} deg' if m == 'turn' else ''}" for m, t, _ in SMOOTH_MANOEUVRES]
    return [Dimension("a_L leader start", "continuous",
                      f"(i + 1/2) * {h / r.smooth_times:g} s in (0, {h:g}) s",
                      _midpoints(r.smooth_times, h), r.smooth_times, CORNER_ARGUMENTS["a_L leader start"]),
            Dimension("a_L manoeuvre", "discrete", f"each at |a| <= a_L = {al:g} m/s^2, |v| <= v_L,max "
                      "(model/leader_smooth.py)", names, len(names), None)]


# Where the tree parts the cases of each dimension (the delay level of the later messages: at the
# first of them, filled in per grid).
_FORKS_AT = {"deviation time": "at t_dev", "heading": "at t_dev", "speed": "at t_dev",
             "pursuit start": "at the pursuit's start", "delay": "",
             "per-message delays": "at the first message whose delay differs (message i <= m)",
             "data losses": "at the first lost data message's sending",
             "request losses": "at the first lost request's sending", "leaders": "at t_dev",
             "a_L leader start": "at its start", "a_L manoeuvre": "at its start", "a_L leader": "-"}


def time_per_run_s(spec: Spec, overrides: dict[str, float] | None = None) -> tuple[float, float]:
    """Seconds of one plan run and of one pursuit run of this spec (the --budget-s cost model)."""
    out = []
    for adv in (Adversary("none"), Adversary("pursuit", 0.0)):
        t0 = time.perf_counter()
        run_one((0, spec, adv, dict(overrides or {})))
        out.append(time.perf_counter() - t0)
    return out[0], out[1]


def budget_grid(spec: Spec, *, runs: int | None = None, seconds: float | None = None,
                workers: int | None = None, overrides: dict[str, float] | None = None,
                run_costs_s: tuple[float, float] | None = None,
                timer: Callable[..., tuple[float, float]] = time_per_run_s,
                pursuits_last: bool = True) -> BudgetGrid:
    """The finest grid within the budget: each dimension refined in turn (`_ORDER`) while the
    grid's cost (distinct runs, or estimated seconds on `workers`) stays within it; past FLOOR
    the dimensions that multiply the pursuits (`_LAST`) last, the pursuit starts only while
    their cost share stays within PURSUIT_SHARE (pursuits_last=False: every dimension in turn,
    the order before; for the benchmark)."""
    if (runs is None) == (seconds is None):
        raise ValueError("give exactly one of runs, seconds")
    workers = workers or os.cpu_count() or 1
    counts = functools.lru_cache(maxsize=None)(lambda r: _counts(spec, r))
    if runs is not None:
        if runs < 1:
            raise SpecError("--budget", "RUNS", "a positive number of runs", runs)
        limit, label = float(runs), f"{runs} runs"

        def cost(r: Resolution) -> float:
            return float(counts(r)[0])
    else:
        if not seconds > 0:
            raise SpecError("--budget-s", "SECONDS", "a positive number of seconds", seconds)
        t_plan, t_pursuit = run_costs_s or timer(spec, overrides)
        limit = float(seconds)
        label = (f"{seconds:g} s on {workers} worker(s) (estimated from one plan run {t_plan:.2f} s and "
                 f"one pursuit run {t_pursuit:.2f} s)")

        def cost(r: Resolution) -> float:
            n, n_p, _ = counts(r)
            return ((n - n_p) * t_plan + n_p * t_pursuit) / workers

    r = Resolution()
    if cost(r) > limit:
        option = "--budget" if runs is not None else "--budget-s"
        need = f"{cost(r):.0f} runs" if runs is not None else f"about {cost(r):.0f} s"
        raise SpecError(option, "budget", f"at least the coarsest grid of {spec.name} ({need})", label)

    def fits(old: Resolution, nxt: Resolution | None) -> bool:
        return nxt is not None and counts(nxt)[0] != counts(old)[0] and cost(nxt) <= limit

    changed = True
    while changed:
        changed = False
        for name in _ORDER:
            if pursuits_last and name in _LAST and getattr(r, name) >= FLOOR[name]:
                continue  # refined last, below
            nxt = r.refined(name)
            if fits(r, nxt):
                r, changed = nxt, True
        if changed or not pursuits_last:
            continue
        for name in _LAST:  # nothing else fits: one step of the first of these that does
            nxt = r.refined(name)
            if fits(r, nxt) and (name not in ("pursuit_times", "smooth_times")
                                 or pursuit_share(spec, nxt) <= PURSUIT_SHARE):
                r, changed = nxt, True
                break
    return grid_for_resolution(spec, r, label)


def pursuits_held_back(spec: Spec, r: Resolution) -> bool:
    """True when the budget would not refine r's pursuit starts whatever it allows: past the
    floor, their cost share after one more refinement would exceed PURSUIT_SHARE."""
    nxt = r.refined("pursuit_times")
    return r.pursuit_times >= PURSUIT_FLOOR and nxt is not None and pursuit_share(spec, nxt) > PURSUIT_SHARE


def pursuit_share(spec: Spec, r: Resolution) -> float:
    """The pursuits' estimated share of the grid's cost (proofs/tree.py `PURSUIT_COST`)."""
    from .tree import PURSUIT_COST

    n, n_p, _ = _counts(spec, r)
    return n_p * PURSUIT_COST / max((n - n_p) + n_p * PURSUIT_COST, 1e-9)
