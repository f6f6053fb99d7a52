"""Benchmark: does the follower get where it is going? (issue 13, item 1)

Generated admissible crossing encounters (the distributions of tests/strategies.py), per
leader policy: the share of cases in which the follower reaches its destination within
length / cruise + 3 s (the deadline), the mean delay of those that arrive (arrival minus
the nominal arrival), the e1 / e2 counts, and violations (s < s_bar; must be 0). Every
miss is classified by cause (proofs/README, "Liveness: which cases count"):

* unreachable: the leader's motion as the case data give it (its plan, or for a switch its
  plan and then its new path; never the follower's run) keeps within s_bar of every point
  within the destination tolerance over the whole arrival window [earliest possible arrival
  (from cruise speed, straight at a_F,max up to v_F,max), deadline]: a follower there would
  be closer than s_bar, which no safe run is (the bench checks s >= s_bar on every case);
* infeasible for any follower (column no-flw, beside unreachable, which it contains): no
  follower within v_F,max and a_F,max that keeps s >= s_bar at every instant (what the safety
  theorem guarantees of every run, whatever its mode) can be at the destination by the deadline:
  any_follower_blocked, a sound reachability test in the plane (at some instant before each
  possible arrival every point the follower could be at, and still arrive, is within s_bar of
  the leader's motion). Such cases are reported in their own column, never dropped, and both the
  raw share and the share of the rest are printed;
* e1-blocked: the same as unreachable with s_bar + e_bar: every plan that arrives in the window keeps at
  most s_bar + e_bar from the leader's plan, and the rules install a plan only with more
  (e1 and the return: d_best > s_bar + e_bar; relax: > s_bar + 2 e_bar), so no plan the rules
  install arrives (for a switch: no plan made with the new leader plan);
* planner miss: the rest, labelled by what the run shows (still escaping at the horizon,
  the destination crowded by the leader for part of the window, or simply late). The
  column clr-blk counts the admissible cases in which the leader keeps within s_bar + 2 e_bar
  of the destination over the window: the planner, which puts the full e1 clearance first,
  then has no on-time plan with it (counted as admissible, never dropped).

A case is drawn from numpy default_rng([seed, k, i]) (k the policy's index in POLICIES, i
the case's index), so any case is reproducible alone, in any order, in any process: the
cases are run in --jobs processes and each result is appended as one JSON line to --out
as it ends; a second run with the same --out skips the cases it holds (resumable), and
the table is computed from the file. Prints a table; asserts nothing.

--set NAME=VALUE (repeatable) runs every case with a method knob changed (protocol.METHOD_KNOBS,
as `ebca simulate --set`), e.g. request_lead_tau=4 for a comparison figure; records carry the
knobs, and an --out file's records of other knobs are run again.

Run: python bench/bench_liveness.py [--cases N] [--seed S] [--policies plan,switch,pursuit]
     [--jobs J] [--out cases.jsonl] [--show-misses] [--index I ...] [--repeat] [--set K=V ...]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import multiprocessing as mp
import sys
import time
from pathlib import Path

import numpy as np
from ebca.model.leader import leader_from_spec
from ebca.model.outputs import DESTINATION_TOL_M, summarize
from ebca.model.planner import arrival_s, escape_closure_m
from ebca.model.simulator import SimulationRun, Simulator, network_for
from ebca.model.spec import Spec, is_planar, parse_spec

POLICIES = ("plan", "switch", "pursuit")
ARRIVAL_SLACK_S = 3.0  # the deadline: length / cruise + this
CRITERIA = 2  # the admissibility criteria a record was classified by (2: the window from a_F,max too)


def generated_case(rng: np.random.Generator, policy: str, lossy: bool = True,
                   vertical: np.random.Generator | None = None) -> Spec:
    """One admissible case; the same distributions as tests/strategies.admissible_specs."""
    u = rng.uniform
    ang = u(0, 2 * math.pi)
    length = u(3.0, 7.0)
    cruise = u(0.3, 0.7)
    vl = u(0.3, 0.9)
    vf = u(max(vl, 0.8), 1.4)
    af = u(8.0, 15.0)
    s_bar = u(0.3, 0.8)
    e_bar = escape_closure_m(vl, vf, af) + u(0.05, 0.4)
    dest = [length * math.cos(ang), length * math.sin(ang), 1.0]
    along = u(0.3, 0.8) * length
    side = float(rng.choice([-1.0, 1.0])) * u(2.5, 5.0)
    nx, ny = -math.sin(ang), math.cos(ang)
    lx = along * math.cos(ang) + side * nx
    ly = along * math.sin(ang) + side * ny
    if math.hypot(lx, ly) < s_bar + e_bar + 1.0:
        lx, ly = lx + 3.0 * nx, ly + 3.0 * ny
    heading = math.degrees(math.atan2(-side * ny, -side * nx)) + u(-50, 50)
    tau_c = u(0.0, 0.09)
    rate = u(2.0e4, 1.0e5)
    jitter = u(0.0, 0.04)
    tau_max = tau_c + 2400 / rate + jitter + u(0.0, 0.05)
    d: dict = {
        "scenario": {"name": f"generated-{policy}", "method": "proposed",
                     "horizon_s": length / cruise + ARRIVAL_SLACK_S},
        "safety": {"s_bar_m": s_bar, "e_bar_m": e_bar},
        "follower": {"start_m": [0.0, 0.0, 1.0], "destination_m": dest, "cruise_speed_mps": cruise,
                     "v_max_mps": vf, "a_max_mps2": af},
        "leader": {"start_m": [lx, ly, 1.0], "v_max_mps": vl,
                   "plan": {"heading_deg": heading, "speed_mps": vl * u(0.3, 1.0)}},
        "network": {"tau_c_s": tau_c, "rate_bps": rate, "tau_max_s": tau_max, "jitter_s": jitter,
                    "delta_max": int(rng.integers(1, 3)),
                    "loss_probability": u(0.0, 0.35) if lossy else 0.0,
                    "seed": int(rng.integers(0, 10_000))},
    }
    if policy == "switch":
        d["leader"]["actual"] = {"policy": "switch", "switch_time_s": u(0.0, 4.0),
                                 "heading_deg": u(0, 360), "speed_mps": vl * u(0.3, 1.0)}
    elif policy == "pursuit":
        d["leader"]["actual"] = {"policy": "pursuit", "switch_time_s": u(0.0, 4.0)}
    if vertical is not None:
        # a 3-D case (the ground at 0 m by default): the destination and the leader's flight
        # height drawn apart, so the planner may also step up or down (a planar spec is 2-D)
        d["follower"]["destination_m"][2] = 1.0 + vertical.uniform(0.5, 2.0)
        d["leader"]["start_m"][2] = 1.0 + vertical.uniform(0.0, 2.5)
    return parse_spec(d, f"generated {policy}")


VERTICAL = False  # --vertical: every case drawn 3-D (the same horizontal draws)
KNOBS: dict[str, float] = {}  # --set: method knobs changed for every case (none: the method as shipped)


def _set_vertical(on: bool, knobs: dict[str, float] | None = None) -> None:
    """Worker initialiser: the workers draw the same kind of cases, with the same knobs, as the parent."""
    global VERTICAL
    VERTICAL = on
    KNOBS.clear()
    KNOBS.update(knobs or {})


def simulate(spec: Spec) -> SimulationRun:
    """One run of the spec's method, with the --set knobs (KNOBS) if any."""
    return Simulator(spec, network=network_for(spec, KNOBS or None)).run()


def case_spec(policy: str, seed: int, index: int, vertical: bool | None = None) -> Spec:
    """Case `index` of `policy` under `seed`, independent of every other case; 3-D with
    heights from their own stream default_rng([seed, k, index, 1]) if vertical (default
    VERTICAL), so the horizontal draws are those of the planar case."""
    vertical = VERTICAL if vertical is None else vertical
    k = POLICIES.index(policy)
    return generated_case(np.random.default_rng([seed, k, index]), policy,
                          vertical=np.random.default_rng([seed, k, index, 1]) if vertical else None)


def earliest_arrival_s(spec: Spec) -> float:
    """The earliest time any follower within v_F,max and a_F,max can be within the destination
    tolerance: it starts at cruise speed towards the destination (the nominal's start) and at
    best accelerates straight at a_F,max up to v_F,max (along the line to the destination the
    speed and acceleration bounds hold for the component too, so no path is faster)."""
    gap = np.asarray(spec.follower_destination_m) - np.asarray(spec.follower_start_m)
    dist = max(float(np.linalg.norm(gap)) - DESTINATION_TOL_M, 0.0)
    v0, vf, af = min(spec.follower_cruise_mps, spec.follower_v_max_mps), spec.follower_v_max_mps, \
        spec.follower_a_max_mps2
    d_acc = (vf**2 - v0**2) / (2.0 * af)
    if dist >= d_acc:
        return (vf - v0) / af + (dist - d_acc) / vf
    return (-v0 + math.sqrt(v0**2 + 2.0 * af * dist)) / af


def arrival_window_s(spec: Spec) -> tuple[float, float]:
    """[earliest possible arrival (earliest_arrival_s), deadline (length / cruise + 3 s)]."""
    gap = np.asarray(spec.follower_destination_m) - np.asarray(spec.follower_start_m)
    length = float(np.linalg.norm(gap))
    return earliest_arrival_s(spec), length / spec.follower_cruise_mps + ARRIVAL_SLACK_S


def leader_keeps_destination(spec: Spec, radius_m: float, n: int = 801) -> bool | None:
    """From the case data alone: is the leader's motion (not a pursuit: that depends on the
    follower; None) within radius_m of every point within the destination tolerance at
    every instant of the arrival window? The leader's distance to the destination is then
    below radius_m - DESTINATION_TOL_M throughout (the farthest point of the tolerance ball
    from the leader is that much farther). Sampled on n instants, with the margin
    v_L,max dt / 2 the leader can move between two samples dt apart, so it holds between them."""
    if spec.leader_motion.policy == "pursuit":
        return None
    leader = leader_from_spec(spec)
    t0, t1 = arrival_window_s(spec)
    ts = np.linspace(t0, t1, n)
    between = spec.leader_v_max_mps * (t1 - t0) / (n - 1) / 2.0
    near = np.linalg.norm(leader.positions(ts) - np.asarray(spec.follower_destination_m), axis=1)
    return bool(np.all(near < radius_m - DESTINATION_TOL_M - between))


def lens_max_distance_m(c1: np.ndarray, r1: np.ndarray, c2: np.ndarray, r2: np.ndarray,
                        p: np.ndarray) -> np.ndarray:
    """The largest distance from p to a point of the disk intersection B(c1, r1) ∩ B(c2, r2) in
    the plane (vectorised over rows; -inf where the intersection is empty). The farthest point of
    a convex set from p lies on its boundary, which is an arc of each circle inside the other disk;
    along a circle the distance from p rises monotonically from the nearest to the farthest point,
    so on an arc it is largest at the circle's farthest point if that lies on the arc, else at an
    end of the arc (a crossing point of the two circles)."""
    c1, c2, p = (np.atleast_2d(np.asarray(x, float)) for x in (c1, c2, p))
    r1, r2 = np.broadcast_to(np.asarray(r1, float), c1.shape[:1]), np.broadcast_to(np.asarray(r2, float),
                                                                                     c1.shape[:1])
    gap = np.linalg.norm(c2 - c1, axis=1)
    tol = 1e-12 * (1.0 + r1 + r2)

    def farthest(c: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d = c - p
        n = np.linalg.norm(d, axis=1)
        u = np.where(n[:, None] > 0, d / np.where(n > 0, n, 1.0)[:, None], np.array([1.0, 0.0]))
        return c + r[:, None] * u, n + r

    q1, m1 = farthest(c1, r1)
    q2, m2 = farthest(c2, r2)
    best = np.full(len(c1), -np.inf)
    best = np.where(np.linalg.norm(q1 - c2, axis=1) <= r2 + tol, np.maximum(best, m1), best)
    best = np.where(np.linalg.norm(q2 - c1, axis=1) <= r1 + tol, np.maximum(best, m2), best)
    # the crossing points of the two circles (where they cross)
    cross = (gap > 0) & (gap <= r1 + r2) & (gap >= np.abs(r1 - r2))
    g = np.where(gap > 0, gap, 1.0)
    along = (g**2 + r1**2 - r2**2) / (2.0 * g)
    h = np.sqrt(np.maximum(r1**2 - along**2, 0.0))
    e = (c2 - c1) / g[:, None]
    mid = c1 + along[:, None] * e
    perp = np.stack([-e[:, 1], e[:, 0]], axis=1)
    for sign in (1.0, -1.0):
        x = mid + sign * h[:, None] * perp
        best = np.where(cross, np.maximum(best, np.linalg.norm(x - p, axis=1)), best)
    # one disk inside the other: the intersection is the smaller disk (its farthest point was
    # taken above, since it lies in the larger); disjoint disks: empty
    empty = gap > r1 + r2 + tol
    return np.where(empty, -np.inf, best)


def any_follower_blocked(spec: Spec, n_arrive: int = 60, n_t: int = 300,
                         max_halvings: int = 12, radius_m: float | None = None,
                         witness: list[tuple[float, float, float, float]] | None = None) -> bool | None:
    """Is the case infeasible for ANY follower that is safe (s >= s_bar, the safety theorem, at
    every instant) and within v_F,max, a_F,max, from the case data alone? A follower arriving
    (within the destination tolerance) at t_a is at every t <= t_a in
    F(t) = B(start, v_F t) ∩ B(start + v_0 t, a_F t²/2) ∩ B(dest, tol + v_F (t_a - t)), v_0 the
    cruise velocity towards the destination (the nominal's start); if at one such t every point
    of F(t) is within s_bar of the leader, no safe follower arrives at t_a. F(t) grows with t_a,
    so a t_a-grid cell [a, b] is blocked if F(t) for t_a = b is, at some sampled t <= a (a cell
    that is not is halved, up to max_halvings times); a case is blocked if every cell of
    [earliest arrival, deadline] is. Sound (one blocking instant is a
    real one; every bound on F is an outer bound, the three-disk set taken within each pairwise
    intersection), not tight. None: a pursuit (the leader depends on the follower) or a 3-D case
    (the follower may pass over or under). radius_m: the radius instead of s_bar (a diagnostic,
    e.g. s_bar + e_bar). witness: if a list, each blocked cell of arrival times is appended as
    (a, b, the blocking instant t, the farthest point of F(t) from the leader, m) — the argument,
    meaningful where the answer is True (then it lists exactly the cells that cover the window)."""
    if spec.leader_motion.policy == "pursuit":
        return None
    start, dest = np.asarray(spec.follower_start_m, float), np.asarray(spec.follower_destination_m, float)
    if not is_planar(spec):
        return None
    t0, t1 = arrival_window_s(spec)
    vf, af = spec.follower_v_max_mps, spec.follower_a_max_mps2
    gap = dest - start
    v0 = (min(spec.follower_cruise_mps, vf) * gap / np.linalg.norm(gap))[:2]
    leader = leader_from_spec(spec)
    ts = np.linspace(0.0, t1, n_t + 1)
    if np.any(np.abs(leader.positions(ts)[:, 2] - start[2]) > 1e-9):
        return None  # the leader flies at another height: the planar test does not apply
    limit = (spec.s_bar_m if radius_m is None else radius_m) * (1.0 - 1e-9)

    def reach_m(tt: np.ndarray, arrive_s: float) -> np.ndarray:
        """The farthest point of F(tt) for an arrival at arrive_s from the leader at tt."""
        lead = leader.positions(tt)[:, :2]
        a_c, b_c = np.repeat(start[None, :2], len(tt), axis=0), start[:2] + tt[:, None] * v0
        d_c = np.repeat(dest[None, :2], len(tt), axis=0)
        ra, rb = vf * tt, 0.5 * af * tt**2
        rd = DESTINATION_TOL_M + vf * np.maximum(arrive_s - tt, 0.0)
        return np.minimum(np.minimum(lens_max_distance_m(a_c, ra, b_c, rb, lead),
                                     lens_max_distance_m(a_c, ra, d_c, rd, lead)),
                          lens_max_distance_m(b_c, rb, d_c, rd, lead))

    def cell_blocked(a: float, b: float, depth: int) -> bool:
        """No arrival in [a, b]: some sampled t <= a (a itself included) blocks F for arrive_s = b;
        a cell that is not is halved (a finer cell has smaller sets) down to `depth` times."""
        tt = np.append(ts[ts < a], a)
        reach = reach_m(tt, b)
        hit = np.nonzero(reach < limit)[0]
        if hit.size:
            if witness is not None:
                j = int(hit[np.argmin(reach[hit])])
                witness.append((float(a), float(b), float(tt[j]), float(reach[j])))
            return True
        if depth == 0:
            return False
        m = 0.5 * (a + b)
        return cell_blocked(a, m, depth - 1) and cell_blocked(m, b, depth - 1)

    edges = np.linspace(t0, t1, n_arrive + 1)
    return all(cell_blocked(a, b, max_halvings) for a, b in zip(edges[:-1], edges[1:], strict=True))


def blocking_argument(spec: Spec, radius_m: float | None = None) -> str | None:
    """The argument any_follower_blocked found, printable: None if the case is not blocked (or
    the test does not apply: a pursuit, a 3-D case)."""
    cells: list[tuple[float, float, float, float]] = []
    if not any_follower_blocked(spec, radius_m=radius_m, witness=cells):
        return None
    r = spec.s_bar_m if radius_m is None else radius_m
    a, b, t, far = max(cells, key=lambda c: c[3])  # the tightest cell
    t0, t1 = arrival_window_s(spec)
    return (f"blocked by the leader at {r:.3f} m: the arrivals in [{t0:.2f}, {t1:.2f}] s fall in "
            f"{len(cells)} cells, each with an instant at which every point a follower within v_F,max "
            f"and a_F,max could be at (and still arrive in the cell) is within {r:.3f} m of the leader; the "
            f"tightest: arrivals in [{a:.2f}, {b:.2f}] s, at t = {t:.2f} s the farthest such point is "
            f"{far:.3f} m from the leader")


def straight_run_witness(spec: Spec, radius_m: float, dt_s: float = 0.01, n_speeds: int = 24,
                         a_mps2: float | None = None) -> tuple[float, float, float] | None:
    """A follower that does arrive by the deadline keeping more than radius_m from the leader's
    motion up to its arrival, if one of a simple family does: straight to the destination from
    cruise speed, at a_F,max to a speed v (faster or slower than cruise; slow: let the leader pass
    first), on at v, braking at a_F,max to stop on it; v over n_speeds values in
    (0, v_F,max]. Sampled every dt_s with the margin (v_F,max + v_L,max) dt_s / 2 the two can close
    between samples, so the clearance holds between them too. Returns (v, arrival, least distance)
    of the earliest such run, None if none of the family does (which proves nothing: sound the
    other way round to any_follower_blocked, a constructive reachability test for the miss list).
    a_mps2: accelerate and brake at this instead of a_F,max (e.g. the e1 plans' budget)."""
    if spec.leader_motion.policy == "pursuit" or not is_planar(spec):
        return None
    start, dest = np.asarray(spec.follower_start_m, float), np.asarray(spec.follower_destination_m, float)
    gap = dest - start
    length = float(np.linalg.norm(gap))
    u = gap / length
    v0, vf = min(spec.follower_cruise_mps, spec.follower_v_max_mps), spec.follower_v_max_mps
    af = spec.follower_a_max_mps2 if a_mps2 is None else a_mps2
    _, deadline = arrival_window_s(spec)
    ts = np.arange(0.0, deadline + dt_s / 2, dt_s)
    lead = leader_from_spec(spec).positions(ts)
    margin = (vf + spec.leader_v_max_mps) * dt_s / 2.0
    best = None
    for v in np.linspace(vf, vf / n_speeds, n_speeds):
        t_v = abs(v - v0) / af  # reach v (up or down) at a_F,max
        d_v = (v + v0) / 2.0 * t_v
        d_brake = v * v / (2.0 * af)
        if d_v + d_brake > length:
            continue  # too short a segment for this speed
        t_brake = t_v + (length - d_v - d_brake) / v
        acc = np.where(ts < t_v, np.sign(v - v0) * af, 0.0)
        s = np.where(ts < t_v, v0 * ts + 0.5 * acc * ts**2,
                     np.where(ts < t_brake, d_v + v * (ts - t_v),
                              length - 0.5 * np.maximum(v - af * (ts - t_brake), 0.0) ** 2 / af))
        pos = start[None, :] + s[:, None] * u[None, :]
        there = np.nonzero(np.linalg.norm(pos - dest, axis=1) <= DESTINATION_TOL_M)[0]
        if not there.size:
            continue
        k = int(there[0])
        least = float(np.min(np.linalg.norm(pos[:k + 1] - lead[:k + 1], axis=1)))
        if least > radius_m + margin and (best is None or ts[k] < best[1]):
            best = (float(v), float(ts[k]), least)
    return best


def reachability_text(spec: Spec) -> str:
    """For the miss list: is the destination reachable in time by a follower that keeps s_bar
    (the safety theorem's radius) or s_bar + e_bar (what the rules install plans with) up to its
    arrival? A proof of the contrary where any_follower_blocked finds one (its argument), a
    witness run where straight_run_witness finds one, else undecided; at s_bar + e_bar also
    whether such a run exists within the e1 plans' acceleration budget (planner
    evasive_accel_fraction x a_F,max; the escape alone may use all of a_F,max)."""
    out = []
    budget = spec.planner.evasive_accel_fraction * spec.follower_a_max_mps2
    r1 = spec.s_bar_m + spec.e_bar_m
    for name, r, a in (("s_bar", spec.s_bar_m, None), ("s_bar + e_bar", r1, None),
                       (f"s_bar + e_bar within the e1 budget {budget:.2f} m/s^2", r1, budget)):
        why = blocking_argument(spec, r) if a is None else None
        if why is not None:
            out.append(f"at {name}: {why}")
            continue
        w = straight_run_witness(spec, r, a_mps2=a)
        out.append(f"at {name}: reachable (a straight run at {w[0]:.2f} m/s arrives {w[1]:.2f} s keeping "
                   f"{w[2]:.3f} m > {r:.3f} m up to its arrival)" if w is not None
                   else f"at {name}: undecided (not blocked; no straight-run witness)")
    return "; ".join(out)


def clear_slack_s(spec: Spec, n: int = 801, e_bars: float = 2.0) -> float | None:
    """How long after the earliest possible arrival the destination is last clear of the
    leader's motion (from the case data; farther than s_bar + 2 e_bar from every point within the
    tolerance) before the deadline: the time a follower has to spare over a minimum-time run
    (-inf: never clear in the window; None: a pursuit). A diagnosis for the miss list, never a
    classification: small slack means only a near minimum-time run gets there. e_bars: the
    radius s_bar + e_bars e_bar (2: the full e1 clearance; 1: the least the rules install a plan
    with, which the planner's on-time tier accepts, proofs/README 5 "On time before fully clear")."""
    if spec.leader_motion.policy == "pursuit":
        return None
    t0, t1 = arrival_window_s(spec)
    ts = np.linspace(t0, t1, n)
    dest = np.asarray(spec.follower_destination_m)
    near = np.linalg.norm(leader_from_spec(spec).positions(ts) - dest, axis=1)
    clear = np.nonzero(near > spec.s_bar_m + e_bars * spec.e_bar_m + DESTINATION_TOL_M)[0]
    return float(ts[clear[-1]] - t0) if clear.size else -math.inf


def _slack_text(rec: dict) -> str:
    spec = case_spec(rec["policy"], rec["seed"], rec["index"])
    x, y = clear_slack_s(spec), clear_slack_s(spec, e_bars=1.0)
    return "n/a (pursuit)" if x is None else f"{x:.2f} s (at s_bar + e_bar: {y:.2f} s)"


def first_arrival_s(run: SimulationRun, dt_s: float = 0.01) -> float | None:
    """First time the follower is within the destination tolerance (None: never).

    The first arrival, not the last: a leader whose plan later crosses the destination
    makes a safe follower step aside from it, which is not a failure to get there.
    """
    spec = run.spec
    ts = np.arange(0.0, spec.horizon_s + dt_s / 2, dt_s)
    dist = np.linalg.norm(run.follower_actual.position(ts) - np.asarray(spec.follower_destination_m), axis=1)
    hit = np.nonzero(dist <= DESTINATION_TOL_M)[0]
    return float(ts[hit[0]]) if hit.size else None


def _crowded(run: SimulationRun) -> bool:
    """Did the true leader come within s_bar + 2 e_bar of the destination at some instant of
    the arrival window (the e1 criterion then forbids arriving at that instant)?"""
    spec = run.spec
    t0, t1 = arrival_window_s(spec)
    ts = np.linspace(t0, min(t1, spec.horizon_s), 401)
    near = np.linalg.norm(run.leader.positions(ts) - np.asarray(spec.follower_destination_m), axis=1)
    return bool(np.min(near) < spec.s_bar_m + 2 * spec.e_bar_m)


def _events_digest(run: SimulationRun) -> str:
    """A hash of the events' kinds and times (to 1 us): equal digests, same decisions."""
    keys = [(e["kind"], round(float(e["t"]), 6)) for e in run.events]
    return hashlib.sha1(repr(keys).encode()).hexdigest()[:12]


def run_case(task: tuple[str, int, int]) -> dict:
    """Simulate one case; everything the table and the miss list need, JSON-able."""
    policy, seed, index = task
    t_cpu = time.process_time()
    spec = case_spec(policy, seed, index)
    run = simulate(spec)
    s = summarize(run)
    t_arr = first_arrival_s(run)
    t0, deadline = arrival_window_s(spec)
    nominal = deadline - ARRIVAL_SLACK_S
    arrived = t_arr is not None and t_arr <= deadline + 1e-9
    rec = {
        "policy": policy, "seed": seed, "index": index, "criteria": CRITERIA, "vertical": VERTICAL,
        "knobs": dict(sorted(KNOBS.items())),
        "nominal_arrival_s": nominal, "deadline_s": deadline, "first_arrival_s": t_arr,
        "arrived": arrived, "delay_s": (t_arr - nominal) if arrived else None,
        "there_at_end": bool(s["reached_destination"]),
        "collision_free": bool(s["collision_free"]), "min_separation_m": s["min_separation_m"],
        "s_bar_m": spec.s_bar_m, "e_bar_m": spec.e_bar_m,
        "e1": s["event_counts"].get("e1", 0), "e2": s["event_counts"].get("e2", 0),
        "final_mode": s["final_follower_mode"],
        "unreachable": leader_keeps_destination(spec, spec.s_bar_m),
        "e1_blocked": leader_keeps_destination(spec, spec.s_bar_m + spec.e_bar_m),
        "clearance_blocked": leader_keeps_destination(spec, spec.s_bar_m + 2 * spec.e_bar_m),
        "any_blocked": any_follower_blocked(spec),
        "digest": _events_digest(run),
    }
    f = run.world.follower
    rec["last_plan_arrival_s"] = float(arrival_s(f.plan.trajectory, math.inf))
    if policy == "pursuit":
        ts = np.linspace(0.0, spec.horizon_s, 2001)
        sep = np.linalg.norm(run.follower_actual.position(ts) - run.leader.positions(ts), axis=1)
        e2_times = [float(e["t"]) for e in run.events if e["kind"] == "e2"]
        rec["final_separation_m"] = float(sep[-1])
        rec["last_e2_s"] = e2_times[-1] if e2_times else None
        rec["emergency_share"] = float(np.mean([m == "emergency" for m in _modes(run, ts)]))
    rec["cause"] = miss_cause(rec, run) if not arrived else None
    rec["cpu_s"] = time.process_time() - t_cpu
    return rec


def _modes(run: SimulationRun, ts: np.ndarray) -> list[str]:
    starts = np.array([h[0] for h in run.mode_history])
    idx = np.searchsorted(starts, ts, side="right") - 1
    return [run.mode_history[max(i, 0)][1] for i in idx]


def miss_cause(rec: dict, run: SimulationRun) -> str:
    """unreachable / e1-blocked (from the case data alone), else a planner miss labelled by
    what the run shows."""
    if rec["unreachable"]:
        return "unreachable"
    if rec.get("any_blocked"):
        return "infeasible for any follower"
    if rec["e1_blocked"]:
        return "e1-blocked"
    if rec["final_mode"] == "emergency":
        return "planner: escaping at the horizon"
    if _crowded(run):
        return "planner: destination crowded for part of the window"
    return "planner: late"


def _load(path: Path | None) -> dict[tuple[str, int, int], dict]:
    done: dict[tuple[str, int, int], dict] = {}
    if path is None or not path.exists():
        return done
    for line in path.read_text().splitlines():
        if line.strip():
            r = json.loads(line)
            if (r.get("criteria") == CRITERIA and bool(r.get("vertical")) == VERTICAL
                    and r.get("knobs", {}) == dict(sorted(KNOBS.items()))):
                # a record of other admissibility criteria (or the other dimension) is run again
                done[(r["policy"], r["seed"], r["index"])] = r
    return done


def table(records: list[dict], policies: list[str]) -> list[str]:
    """The table lines: per policy the shares, the delay, the causes of the misses."""
    out = [f"{'policy':8} {'cases':>5} {'arrived':>7} {'share':>6} {'unreach.':>8} {'no-flw':>6} "
           f"{'e1-blk':>6} "
           f"{'admissible':>10} {'arr. adm.':>9} {'share adm.':>10} {'clr-blk':>7} {'mean delay s':>12} "
           f"{'violations':>10} {'e1':>5} {'e2':>5} {'planner':>7} {'cpu s/case':>10}"]
    classes = []
    for p in policies:
        rs = [r for r in records if r["policy"] == p]
        if not rs:
            continue
        n = len(rs)
        arrived = [r for r in rs if r["arrived"]]
        unreach = sum(1 for r in rs if r["unreachable"])
        for r in rs:  # a record of before this column: decided from the case data now
            if "any_blocked" not in r:
                r["any_blocked"] = any_follower_blocked(case_spec(r["policy"], r["seed"], r["index"]))
        nofol = sum(1 for r in rs if r["any_blocked"] and not r["unreachable"])
        blocked = sum(1 for r in rs if r["e1_blocked"] and not (r["unreachable"] or r["any_blocked"]))
        adm = [r for r in rs if not (r["unreachable"] or r["e1_blocked"] or r["any_blocked"])]
        adm_arr = sum(1 for r in adm if r["arrived"])
        clr = sum(1 for r in adm if r.get("clearance_blocked"))
        misses = [r for r in adm if not r["arrived"]]
        cpu = float(np.mean([r["cpu_s"] for r in rs]))
        delay = float(np.mean([r["delay_s"] for r in arrived])) if arrived else math.nan
        share_adm = 100 * adm_arr / len(adm) if adm else math.nan
        out.append(f"{p:8} {n:5d} {len(arrived):7d} {100 * len(arrived) / n:5.1f}% {unreach:8d} {nofol:6d} "
                   f"{blocked:6d} "
                   f"{len(adm):10d} {adm_arr:9d} {share_adm:9.1f}% {clr:7d} {delay:12.2f} "
                   f"{sum(not r['collision_free'] for r in rs):10d} {sum(r['e1'] for r in rs):5d} "
                   f"{sum(r['e2'] for r in rs):5d} {len(misses):7d} {cpu:10.1f}")
        by: dict[str, int] = {}
        for r in misses:
            by[r["cause"]] = by.get(r["cause"], 0) + 1
        slack = [clear_slack_s(case_spec(r["policy"], r["seed"], r["index"])) for r in misses]
        tight = sum(1 for x in slack if x is not None and x < 1.0)
        least = [clear_slack_s(case_spec(r["policy"], r["seed"], r["index"]), e_bars=1.0) for r in misses]
        tight1 = sum(1 for x in least if x is not None and x < 1.0)
        classes.append(f"  {p}: planner misses by class {dict(sorted(by.items()))}, {tight} of them with the "
                       f"destination never clear (s_bar + 2 e_bar) in the window or last clear less than 1 s "
                       f"after the earliest possible arrival (clear slack), {tight1} at s_bar + e_bar; "
                       f"arrived among "
                       f"unreachable / infeasible for any follower / e1-blocked: "
                       f"{sum(r['arrived'] for r in rs if r['unreachable'])} / "
                       f"{sum(r['arrived'] for r in rs if r['any_blocked'] and not r['unreachable'])} / "
                       f"{sum(r['arrived'] for r in rs if r['e1_blocked'] and not r['unreachable'])}")
    return out + classes


def pursuit_lines(records: list[dict]) -> list[str]:
    """How the pursuit cases end: the pursuer never gives up (it chases the follower's
    position at its speed until the horizon), so a case ends at the horizon; what differs is
    where the follower is then."""
    rs = [r for r in records if r["policy"] == "pursuit"]
    if not rs:
        return []
    modes: dict[str, int] = {}
    for r in rs:
        modes[r["final_mode"]] = modes.get(r["final_mode"], 0) + 1
    arrived = [r for r in rs if r["arrived"]]
    stay = sum(r["there_at_end"] for r in rs)
    return [f"pursuit: {len(arrived)}/{len(rs)} arrived by the deadline, {stay} still there at the horizon "
            f"(the pursuer never gives up: every case ends at the horizon); final follower modes "
            f"{dict(sorted(modes.items()))}; final separation median "
            f"{np.median([r['final_separation_m'] for r in rs]):.2f} m (min "
            f"{min(r['final_separation_m'] for r in rs):.2f} m); time in emergency mean "
            f"{100 * np.mean([r['emergency_share'] for r in rs]):.0f}%; min separation over all "
            f"{min(r['min_separation_m'] for r in rs):.3f} m"]


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", type=int, default=40, help="cases per policy (indices 0 .. N-1)")
    ap.add_argument("--seed", type=int, default=13)
    ap.add_argument("--policies", default="plan,switch,pursuit")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes")
    ap.add_argument("--out", type=Path, default=None,
                    help="JSON lines, one per case, appended as cases end; cases already in it are skipped")
    ap.add_argument("--index", type=int, action="append", default=None,
                    help="run only these indices (repeatable), e.g. to re-run misses")
    ap.add_argument("--repeat", action="store_true",
                    help="re-run the selected cases even if --out holds them and report digests that differ")
    ap.add_argument("--show-misses", action="store_true")
    ap.add_argument("--progress", action="store_true", help="a line per case (flushed)")
    ap.add_argument("--vertical", action="store_true",
                    help="3-D cases (destination and leader heights drawn apart; the ground at 0 m)")
    ap.add_argument("--set", dest="knobs", action="append", default=[], metavar="NAME=VALUE",
                    help="a method knob for every case (protocol.METHOD_KNOBS), e.g. request_lead_tau=4")
    args = ap.parse_args(argv)
    global VERTICAL
    VERTICAL = bool(args.vertical)
    from ebca.model.protocol import METHOD_KNOBS

    KNOBS.clear()
    for kv in args.knobs:
        name, _, value = kv.partition("=")
        if name not in METHOD_KNOBS or not value:
            ap.error(f"--set {kv!r}: expected NAME=VALUE with NAME one of {', '.join(METHOD_KNOBS)}")
        KNOBS[name] = float(value)
    policies = args.policies.split(",")
    for p in policies:
        if p not in POLICIES:
            ap.error(f"--policies: unknown policy {p!r} (expected a comma list of {', '.join(POLICIES)})")
    indices = args.index if args.index is not None else list(range(args.cases))
    wanted = [(p, args.seed, i) for p in policies for i in indices]
    done = _load(args.out)
    todo = wanted if args.repeat else [k for k in wanted if k not in done]
    t_all = time.perf_counter()
    fresh: dict[tuple[str, int, int], dict] = {}
    sink = args.out.open("a") if args.out is not None else None
    pool = mp.Pool(args.jobs, _set_vertical, (VERTICAL, dict(KNOBS))) if args.jobs > 1 and len(todo) > 1 \
        else None
    try:
        results = pool.imap_unordered(run_case, todo) if pool else map(run_case, todo)
        for r in results:
            key = (r["policy"], r["seed"], r["index"])
            fresh[key] = r
            if sink is not None and not (args.repeat and key in done):
                sink.write(json.dumps(r) + "\n")
                sink.flush()
            if args.progress:
                print(f"case {key[0]} #{key[2]}: arrival {r['first_arrival_s']}, deadline "
                      f"{r['deadline_s']:.2f}, cause {r['cause']}, collision free {r['collision_free']}, "
                      f"e1 {r['e1']} e2 {r['e2']}, cpu {r['cpu_s']:.1f} s", flush=True)
    finally:
        if pool:
            pool.close()
            pool.join()
        if sink is not None:
            sink.close()
    if args.repeat:
        differ = [k for k in fresh if k in done and done[k]["digest"] != fresh[k]["digest"]]
        print(f"repeat: {len(differ)} of {sum(k in done for k in fresh)} re-run cases changed their events"
              + (f": {sorted(differ)}" if differ else ""))
    records = [{**done, **fresh}[k] for k in wanted]
    print(f"{'3-D' if VERTICAL else 'planar'} cases, "
          + (f"method knobs {dict(sorted(KNOBS.items()))}, " if KNOBS else "")
          + f"seed {args.seed}, cases {len(indices)} per policy (case i of policy k: numpy "
          f"default_rng([seed, k, i]), k the index in {POLICIES}); {len(todo)} run now, "
          f"{len(wanted) - len(todo)} read from {args.out}")
    print("\n".join(table(records, policies)))
    print("\n".join(pursuit_lines(records)))
    if args.show_misses:
        for r in records:
            if not r["arrived"]:
                print(f"  miss {r['policy']} #{r['index']}: {r['cause']}; e1 {r['e1']} e2 {r['e2']}, "
                      f"final mode {r['final_mode']}, first arrival {r['first_arrival_s']}, deadline "
                      f"{r['deadline_s']:.2f} s, last plan arrives {r['last_plan_arrival_s']:.2f} s, "
                      f"min s {r['min_separation_m']:.3f} m, clear slack "
                      f"{_slack_text(r)}")
                if r["policy"] != "pursuit":
                    spec = case_spec(r["policy"], r["seed"], r["index"])
                    print(f"    reachability: {reachability_text(spec)}")
    print(f"(arrived: first within {DESTINATION_TOL_M} m of the destination by length/cruise + "
          f"{ARRIVAL_SLACK_S:g} s; share adm.: among the cases neither unreachable, nor infeasible "
          f"for any follower (no-flw), nor e1-blocked, all "
          f"decided from the case data alone (see the module docstring); delay: that arrival minus "
          f"length/cruise; cpu s/case: process time of a case, its simulation and classification; "
          f"wall time {time.perf_counter() - t_all:.0f} s with {args.jobs} job(s))")
    sys.stdout.flush()


if __name__ == "__main__":
    main()
