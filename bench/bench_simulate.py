"""Benchmark: scenario 3 end to end, and the event-time search (eqn 3) per event.

Prints figures; asserts nothing (timings belong in notes, not in tests).
Run: python bench/bench_simulate.py [--repeats N]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from ebca.model.events import event_function, first_crossing, next_event_time, predict_schedule
from ebca.model.outputs import summarize
from ebca.model.prediction import SpeedBall
from ebca.model.simulator import simulate
from ebca.model.spec import load_spec
from ebca.spec import SCENARIOS


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    for name in ("paper-1", "paper-2", "paper-3"):
        spec = load_spec(SCENARIOS / f"{name}.toml")
        times = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            run = simulate(spec)
            times.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        summarize(run)
        t_sum = time.perf_counter() - t0
        n_events = sum(1 for e in run.events if e["kind"] in ("e0", "e1", "e2"))
        print(f"{name}: simulate {spec.horizon_s:.0f} s horizon: median {statistics.median(times):.3f} s "
              f"(min {min(times):.3f}, max {max(times):.3f}) over {args.repeats} runs; "
              f"{n_events} e0/e1/e2 events; summary {t_sum:.3f} s")

    # event-time search on the executed plan of scenario 3
    spec = load_spec(SCENARIOS / "paper-3.toml")
    run = simulate(spec)
    # the plan the follower holds at the end (the evasive plan made at the 2.135 s data)
    plan = run.world.follower.plan.trajectory
    t_plan = run.world.follower.executed.starts[-1]
    leader_plan = run.leader.plan
    thr = spec.s_bar_m + spec.e_bar_m
    starts = np.linspace(t_plan, 9.0, 200)
    balls = [SpeedBall(leader_plan.position(ts), ts, spec.leader_v_max_mps) for ts in starts]
    lip = spec.follower_v_max_mps + spec.leader_v_max_mps
    searches = {
        "compiled (next_event_time)": lambda ts, ball: next_event_time(
            plan, ball, thr, ts, spec.horizon_s, spec.follower_v_max_mps),
        "numpy first_crossing": lambda ts, ball: first_crossing(
            event_function(plan, ball, thr), lip, ts, spec.horizon_s),
    }
    found: dict[str, list] = {}
    for name, search in searches.items():
        search(starts[0], balls[0])  # a first call loads the compiled kernel
        t0, c0 = time.perf_counter(), time.process_time()
        found[name] = [search(ts, ball) for ts, ball in zip(starts, balls, strict=True)]
        per, cpu = (time.perf_counter() - t0) / len(starts), (time.process_time() - c0) / len(starts)
        n = sum(x is not None for x in found[name])
        print(f"event-time search (3), {name}: {per * 1e6:.0f} us per event time wall, {cpu * 1e6:.0f} us "
              f"CPU ({n}/{len(starts)} crossings found, last plan of paper-3)")
    a, b = found.values()
    pairs = [(x, y) for x, y in zip(a, b, strict=True) if x is not None and y is not None]
    worst = max((abs(x - y) for x, y in pairs), default=0.0)
    print(f"  the two searches agree: {[x is None for x in a] == [y is None for y in b]}, "
          f"largest difference {worst:.1e} s")
    first = SpeedBall(leader_plan.position(t_plan), t_plan, spec.leader_v_max_mps)
    t0 = time.perf_counter()
    sched = predict_schedule(plan, leader_plan, first, threshold_m=thr, t_now_s=t_plan,
                             t_until_s=spec.horizon_s, v_leader_max_mps=spec.leader_v_max_mps,
                             v_follower_max_mps=spec.follower_v_max_mps,
                             tau_max_s=spec.network.tau_max_s, max_events=1000)
    el = time.perf_counter() - t0
    print(f"full schedule (2),(4),(5): {len(sched)} event times in {el * 1e3:.1f} ms "
          f"({el / max(len(sched), 1) * 1e3:.3f} ms per event)")


if __name__ == "__main__":
    main()
