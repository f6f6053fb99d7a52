"""Benchmark and design report for the quadrotor (issue 9). Prints figures; asserts nothing.

* the controller design: gains, closed-loop poles, margins (python-control), rates;
* the derived acceleration limits and the tracking error bound eps, and where the
  paper's e_bar = 0.5 m falls against C + eps;
* the closed loop alone: simulated seconds per wall second (12 s of the e2 escape plan);
* paper-3 end to end, point mass vs quadrotor follower (simulated s per wall s);
* the cost of one flatness feasibility check of a plan.
Run: python bench/bench_quadrotor.py [--repeats N]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from ebca.model.controller import design_controller, fly, tracking_error_bound
from ebca.model.flatness import plan_feasible
from ebca.model.planner import escape_closure_m, flee_ramp_time_s
from ebca.model.quadrotor import QuadrotorParams
from ebca.model.simulator import simulate
from ebca.model.spec import load_spec
from ebca.model.trajectory import Blend, Flee, OffsetBump, StraightWithStop
from ebca.model.vehicle import derived_accel_limits, effective_tracking_error_m, leader_deviation_bound_m
from ebca.spec import SCENARIOS


def _median(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    spec = load_spec(SCENARIOS / "paper-3-quad.toml")
    p = spec.follower_quadrotor
    print(design_controller(p).report())
    print(derived_accel_limits(p, spec.follower_v_max_mps).report())
    b = tracking_error_bound(p, spec.follower_v_max_mps, spec.follower_a_max_mps2)
    print("follower " + b.report())
    eps_l = leader_deviation_bound_m(spec.leader_quadrotor, spec.leader_v_max_mps) \
        if spec.leader_quadrotor is not None else 0.0
    print(f"leader deviation bound eps_L = {eps_l:.4f} m (instant turns at v_L,max)")
    eps = effective_tracking_error_m(spec)
    c = escape_closure_m(spec.leader_v_max_mps, spec.follower_v_max_mps, spec.follower_a_max_mps2)
    smooth = b.disturbance_m + _smooth_residual(p, spec)
    for label, e in (("both quadrotors", eps), ("follower only", b.eps_m),
                     ("follower only, C^2 hand-over into the escape", smooth)):
        print(f"threshold ({label}): C = {c:.4f} m + eps {e:.4f} m = {c + e:.4f} m vs e_bar = "
              f"{spec.e_bar_m:g} m: {'holds' if spec.e_bar_m >= c + e else 'REFUTED'}")

    d = np.array([0.6, -0.8, 0.0])
    esc = Flee(np.array([0.0, 0.0, 1.0]), -1.2 * d, 1.2 * d, 0.5, flee_ramp_time_s(1.2, 11.5))
    fly(esc, 0.0, 1.0, p)  # compile / load the cache
    wall = _median(lambda: fly(esc, 0.0, 12.0, p), args.repeats)
    print(f"closed loop alone ({p.controller_rate_hz:g} Hz control, RK4 {p.integration_rate_hz:g} Hz): "
          f"12 s in {wall * 1e3:.1f} ms = {12.0 / wall:.0f}x real time")

    for name in ("paper-3", "paper-3-quad"):
        s = load_spec(SCENARIOS / f"{name}.toml")
        simulate(s)
        wall = _median(lambda s=s: simulate(s), args.repeats)
        print(f"{name}: simulate {s.horizon_s:g} s in {wall:.3f} s = {s.horizon_s / wall:.1f}x real time "
              f"(median of {args.repeats})")

    nom = StraightWithStop(np.array([0.0, 2.2, 1.0]), np.array([2.5, 6.53, 1.0]), 0.5, 1.0)
    bump = Blend(nom, OffsetBump(nom, np.array([-0.8, 0.5, 0.0]), 0.5, 2.0, 0.5, 1.0), 0.3, 1.0)
    for label, tr, t1 in (("escape (0.6 s window)", esc, 1.2), ("evasive (3 s window)", bump, 3.3)):
        plan_feasible(tr, 0.3, t1, p)
        n = 200
        t0 = time.perf_counter()
        for _ in range(n):
            plan_feasible(tr, 0.3, t1, p)
        print(f"feasibility check, {label}: {(time.perf_counter() - t0) / n * 1e3:.3f} ms per plan")
    print("(figures measured on a shared, loaded 2-core machine)")


def _smooth_residual(p: QuadrotorParams, spec) -> float:
    """The residual over the C^4 escapes only (no cut-in at peak acceleration)."""
    from ebca.model.controller import escape_family

    worst = 0.0
    for tr in escape_family(spec.follower_v_max_mps, spec.follower_a_max_mps2):
        if isinstance(tr, Flee):
            ts, X, _ = fly(tr, 0.0, 2.5, p, wind_n=np.zeros(3))
            worst = max(worst, float(np.max(np.linalg.norm(X[:, :3] - tr.position(ts), axis=1))))
    return worst


if __name__ == "__main__":
    main()
