"""Benchmark: does the follower get where it is going? (issue 13, item 1)

Generated admissible crossing encounters (the generator of tests/strategies.py, drawn
with a seeded numpy generator so a case is reproducible from its index), per leader
policy: the share of cases in which the follower reaches its destination within
length / cruise + 3 s (the horizon), the mean delay of those that arrive (arrival minus
the nominal arrival), the e1 / e2 counts, and violations (s < s_bar; must be 0).
Prints a table; asserts nothing.

Run: python bench/bench_liveness.py [--cases N] [--seed S] [--policies plan,switch,pursuit]
     [--show-misses]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
from ebca.model.outputs import DESTINATION_TOL_M, summarize
from ebca.model.planner import escape_closure_m
from ebca.model.simulator import SimulationRun, simulate
from ebca.model.spec import Spec, parse_spec

POLICIES = ("plan", "switch", "pursuit")


def generated_case(rng: np.random.Generator, policy: str, lossy: bool = True) -> Spec:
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
                     "horizon_s": length / cruise + 3.0},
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
    return parse_spec(d, f"generated {policy}")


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


def leader_near_destination_m(run: SimulationRun, nominal_arrival_s: float) -> float:
    """Closest the true leader came to the destination in [nominal arrival, + 3 s]."""
    ts = np.linspace(nominal_arrival_s, min(nominal_arrival_s + 3.0, run.spec.horizon_s), 301)
    dest = np.asarray(run.spec.follower_destination_m)
    return float(np.min(np.linalg.norm(run.leader.positions(ts) - dest, axis=1)))


def destination_blocked(run: SimulationRun) -> bool:
    """Was the destination within s_bar + 2 e_bar of the true leader at every instant from the
    earliest possible arrival (length / v_F,max) to the horizon? Then no plan that keeps the
    e1 clearance (6) can be there in time (exact for a leader that follows its plan, whose
    communicated plan is its motion): the miss is the leader's, not the planner's."""
    spec = run.spec
    dest = np.asarray(spec.follower_destination_m)
    earliest = float(np.linalg.norm(dest - np.asarray(spec.follower_start_m))) / spec.follower_v_max_mps
    ts = np.linspace(earliest, spec.horizon_s, 401)
    near = np.linalg.norm(run.leader.positions(ts) - dest, axis=1)
    return bool(np.all(near < spec.s_bar_m + 2 * spec.e_bar_m))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cases", type=int, default=40, help="cases per policy")
    ap.add_argument("--seed", type=int, default=13)
    ap.add_argument("--policies", default="plan,switch,pursuit")
    ap.add_argument("--show-misses", action="store_true")
    ap.add_argument("--progress", action="store_true", help="a line per case (flushed)")
    args = ap.parse_args()
    rows = []
    t_all = time.perf_counter()
    for policy in args.policies.split(","):
        # the stream of a policy depends on its name only: one policy run alone (e.g. one
        # per process) draws the same cases as in the full run
        rng = np.random.default_rng([args.seed, POLICIES.index(policy)])
        arrived, stays, delays, viol, e1, e2, misses, crowded = 0, 0, [], 0, 0, 0, [], 0
        blocked, final_modes = 0, {}
        for i in range(args.cases):
            spec = generated_case(rng, policy)
            run = simulate(spec)
            s = summarize(run)
            length = float(np.linalg.norm(np.asarray(spec.follower_destination_m)))
            nominal_arrival = length / spec.follower_cruise_mps
            viol += 0 if s["collision_free"] else 1
            e1 += s["event_counts"]["e1"]
            e2 += s["event_counts"]["e2"]
            t_arr = first_arrival_s(run)
            final_modes[s["final_follower_mode"]] = final_modes.get(s["final_follower_mode"], 0) + 1
            stays += 1 if s["reached_destination"] else 0
            if args.progress:
                print(f"case {policy} #{i}: arrival {t_arr}, nominal {nominal_arrival:.3f}, "
                      f"collision free {s['collision_free']}, events {s['event_counts']}", flush=True)
            if t_arr is not None and t_arr <= nominal_arrival + 3.0 + 1e-9:
                arrived += 1
                delays.append(t_arr - nominal_arrival)
            else:
                near = leader_near_destination_m(run, nominal_arrival)
                crowded += near < spec.s_bar_m + 2 * spec.e_bar_m
                blk = destination_blocked(run)
                blocked += blk
                misses.append((i, s["event_counts"], s["final_follower_mode"], s["min_separation_m"], near,
                               blk))
        rows.append((policy, args.cases, arrived, float(np.mean(delays)) if delays else math.nan,
                     viol, e1, e2, stays, crowded, blocked))
        print(f"{policy}: final follower modes at the horizon {dict(sorted(final_modes.items()))}",
              flush=True)
        if args.show_misses:
            for m in misses:
                print(f"  miss {policy} #{m[0]}: events {m[1]}, final mode {m[2]}, min s {m[3]:.3f} m, "
                      f"leader {m[4]:.2f} m from the destination in the arrival window"
                      f"{', destination blocked' if m[5] else ''}")
    print(f"seed {args.seed} (a policy's cases: numpy default_rng([seed, k]), k its index in {POLICIES})")
    print(f"{'policy':8} {'cases':>5} {'arrived':>8} {'share':>7} {'not blocked':>11} {'mean delay s':>12} "
          f"{'violations':>10} {'e1':>5} {'e2':>5} {'there at end':>12} {'misses, crowded, blocked':>24}")
    for policy, n, a, dl, v, n1, n2, st, cr, bl in rows:
        free = 100 * a / (n - bl) if n > bl else math.nan
        print(f"{policy:8} {n:5d} {a:8d} {100 * a / n:6.1f}% {free:10.1f}% {dl:12.2f} {v:10d} {n1:5d} "
              f"{n2:5d} {100 * st / n:11.1f}% {n - a:9d}, {cr:d}, {bl:d}")
    print(f"(arrived: first within the destination tolerance by length/cruise + 3 s; delay: "
          f"that arrival minus length/cruise; there at end: still there at the horizon; "
          f"dest crowded: misses in which the true "
          f"leader came within s_bar + 2 e_bar of the destination between the nominal arrival and "
          f"3 s later (the e1 criterion then forbids arriving in that window); blocked: misses in which "
          f"the true leader was within s_bar + 2 e_bar of the destination from length/v_F,max to the "
          f"horizon (no plan with the e1 clearance can arrive; 'not blocked' is the share of the other "
          f"cases that arrived); "
          f"wall time {time.perf_counter() - t_all:.0f} s)")


if __name__ == "__main__":
    main()
