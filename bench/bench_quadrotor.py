"""Benchmark and design report for the quadrotor (issue 9). Prints figures; asserts nothing.

* the controller design: gains, closed-loop poles, margins (python-control), rates;
* the derived acceleration limits and the tracking error bound eps, and where the
  paper's e_bar = 0.5 m falls against C + eps;
* the closed loop alone: simulated seconds per wall second (12 s of the e2 escape plan);
* paper-3 end to end, point mass vs quadrotor follower (simulated s per wall s, and per
  CPU second of this process: on a shared machine the CPU figure is the steadier one);
* the cost of one flatness feasibility check of a plan, fast (plan_feasible) and the
  per-order definition it must equal (plan_feasible_reference), side by side;
* with --profile: where paper-3-quad's time goes (cProfile, cumulative seconds of the
  planner, the feasibility checks, the quadrotor's integration, the leader's flight).
Run: python bench/bench_quadrotor.py [--repeats N] [--profile]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from ebca.model.controller import design_controller, fly, tracking_error_bound
from ebca.model.flatness import plan_feasible, plan_feasible_reference
from ebca.model.planner import escape_closure_m, flee_ramp_time_s
from ebca.model.quadrotor import QuadrotorParams
from ebca.model.simulator import simulate
from ebca.model.spec import load_spec
from ebca.model.trajectory import Blend, Flee, OffsetBump, StraightWithStop
from ebca.model.vehicle import (
    QuadrotorVehicle,
    derived_accel_limits,
    effective_tracking_error_m,
    leader_bound,
    leader_deviation_bound_m,
    threshold_tracking_error,
)
from ebca.spec import SCENARIOS


def _median(fn, repeats: int) -> float:
    return _median2(fn, repeats)[0]


def _median2(fn, repeats: int) -> tuple[float, float]:
    """Median wall and CPU (this process) seconds of fn over repeats calls."""
    walls, cpus = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return statistics.median(walls), statistics.median(cpus)


def _per_call_ms(fn, n: int) -> tuple[float, float]:
    """(wall, CPU) milliseconds per call of fn, over n calls."""
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n * 1e3, (time.process_time() - c0) / n * 1e3


# the parts of a quadrotor run that the profile reports (function name as cProfile keys it)
_PARTS = (("planner (plan_evasive, incl. its flyable checks)", "planner.py", "plan_evasive"),
          ("  of which flatness checks of candidates (_flyable)", "planner.py", "_flyable"),
          ("feasibility checks, all (plan_feasible)", "flatness.py", "plan_feasible"),
          ("follower integration (QuadrotorVehicle.advance)", "vehicle.py", "advance"),
          ("leader integration after the run (fly_leader)", "vehicle.py", "fly_leader"),
          ("event search (next_event_time)", "events.py", "next_event_time"))


def _profile(spec) -> None:
    import cProfile
    import pstats

    prof = cProfile.Profile()
    prof.enable()
    simulate(spec)
    prof.disable()
    stats = pstats.Stats(prof).stats  # type: ignore[attr-defined]
    total = max(v[3] for v in stats.values())
    print(f"profile of {spec.name} (cProfile, cumulative s; total {total:.2f} s):")
    for label, fname, func in _PARTS:
        cum = sum(v[3] for k, v in stats.items() if k[0].endswith(fname) and k[2] == func)
        calls = sum(v[1] for k, v in stats.items() if k[0].endswith(fname) and k[2] == func)
        print(f"  {label:<52} {cum:7.2f} s  {100 * cum / total:5.1f} %  ({calls} calls)")


def _own_flight_cost(spec, repeats: int) -> None:
    """CPU of one e2 certificate's own-flight check (QuadrotorVehicle.escape_error_m: the closed loop
    flown from the vehicle's state along one candidate escape, ramp + 1.5 s), from cruise."""
    p = spec.follower_quadrotor
    nom = StraightWithStop(np.array([0.0, 2.2, 1.0]), np.array([2.5, 6.53, 1.0]), 0.5, 1.0)
    veh = QuadrotorVehicle(p, nom)
    ramp = flee_ramp_time_s(spec.follower_v_max_mps, spec.follower_a_max_mps2)
    t = 2.0
    esc = Flee(nom.position(t), nom.velocity(t), np.array([0.0, -1.2, 0.0]), t, ramp)
    err = veh.escape_error_m(t, esc, ramp + 1.5)
    wall, cpu = _per_call_ms(lambda: veh.escape_error_m(t, esc, ramp + 1.5), max(repeats, 1) * 20)
    print(f"own-flight check of one escape candidate (ramp + 1.5 s at {p.controller_rate_hz:g} Hz): "
          f"{wall:.2f} ms wall, {cpu:.2f} ms CPU per candidate (calm error {err:.4f} m from cruise)")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--profile", action="store_true", help="cProfile breakdown of paper-3-quad")
    args = ap.parse_args()
    spec = load_spec(SCENARIOS / "paper-3-quad.toml")
    p = spec.follower_quadrotor
    print(design_controller(p).report())
    print(derived_accel_limits(p, spec.follower_v_max_mps).report())
    b = tracking_error_bound(p, spec.follower_v_max_mps, spec.follower_a_max_mps2)
    print("follower " + b.report())
    print("follower " + b.bound_report())
    te = threshold_tracking_error(spec)
    c0 = escape_closure_m(spec.leader_v_max_mps, spec.follower_v_max_mps, spec.follower_a_max_mps2)
    print(f"ebca check's threshold uses eps = {te['used_m']:.4f} m ({te['source']}); family "
          f"{te['family_m']:.4f} m: least sufficient e_bar {c0 + te['used_m']:.4f} m (family "
          f"{c0 + te['family_m']:.4f} m); from unaccelerated flight {c0 + te['used_rest_m']:.4f} m "
          f"(family {c0 + te['family_rest_m']:.4f} m)")
    eps_l = leader_deviation_bound_m(spec.leader_quadrotor, spec.leader_v_max_mps) \
        if spec.leader_quadrotor is not None else 0.0
    print(f"leader deviation bound eps_L = {eps_l:.4f} m (instant turns at v_L,max)")
    if spec.leader_quadrotor is not None:
        print("leader " + leader_bound(spec.leader_quadrotor, spec.leader_v_max_mps).report())
    _own_flight_cost(spec, args.repeats)
    eps = effective_tracking_error_m(spec)
    c = escape_closure_m(spec.leader_v_max_mps, spec.follower_v_max_mps, spec.follower_a_max_mps2)
    smooth = b.disturbance_m + _smooth_residual(p, spec)
    for label, e in (("both quadrotors, family worst case", eps), ("both quadrotors, bound", te["used_m"]),
                     ("follower only, family worst case", b.eps_m), ("follower only, bound", b.bound_m),
                     ("follower only, e2 from unaccelerated flight, bound", b.bound_at_state(0.0, 0.0)),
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
        wall, cpu = _median2(lambda s=s: simulate(s), args.repeats)
        print(f"{name}: simulate {s.horizon_s:g} s in {wall:.3f} s = {s.horizon_s / wall:.1f}x real time "
              f"(CPU {cpu:.3f} s = {s.horizon_s / cpu:.1f}x; median of {args.repeats})")

    _loop_cost(load_spec(SCENARIOS / "paper-3-quad.toml"), args.repeats)

    nom = StraightWithStop(np.array([0.0, 2.2, 1.0]), np.array([2.5, 6.53, 1.0]), 0.5, 1.0)
    bump = Blend(nom, OffsetBump(nom, np.array([-0.8, 0.5, 0.0]), 0.5, 2.0, 0.5, 1.0), 0.3, 1.0)
    for label, tr, t1 in (("escape (0.6 s window)", esc, 1.2), ("evasive (3 s window)", bump, 3.3)):
        if plan_feasible(tr, 0.3, t1, p) != plan_feasible_reference(tr, 0.3, t1, p):
            raise SystemExit(f"fast and reference feasibility differ on the {label} plan")
        fw, fc = _per_call_ms(lambda tr=tr, t1=t1: plan_feasible(tr, 0.3, t1, p), 300)
        rw, rc = _per_call_ms(lambda tr=tr, t1=t1: plan_feasible_reference(tr, 0.3, t1, p), 100)
        print(f"feasibility check, {label}: fast {fw:.3f} ms per plan (CPU {fc:.3f}); per-order "
              f"reference {rw:.3f} ms (CPU {rc:.3f}); same report")
    if args.profile:
        _profile(load_spec(SCENARIOS / "paper-3-quad.toml"))
    print("(figures measured on a shared, loaded 2-core machine)")


def _loop_cost(spec, repeats: int) -> None:
    """CPU per simulated second of the vehicle loop alone, on paper-3-quad's executed reference:
    the flatness reference table, the compiled controller + RK4 kernel, the follower's
    QuadrotorVehicle in one pass and as the simulator uses it (a position query every 50 ms,
    each integrating the running period on a copy), and the leader's flight after the run."""
    from ebca.model.controller import fly_kernel, kernel_args, reference_table
    from ebca.model.vehicle import QuadrotorVehicle, fly_leader

    run = simulate(spec)
    p, ex, H = spec.follower_quadrotor, run.world.follower.executed, spec.horizon_s
    args = kernel_args(p)
    ts = np.arange(0.0, H, args[0])
    ref = reference_table(ex, ts, p)
    x0 = run.quadrotor.samples()[1][0]

    def causal() -> None:
        v = QuadrotorVehicle(p, ex)
        for t in np.arange(0.05, H, 0.05):
            v.position(float(t) + 0.0123)

    parts = (("reference table (flatness, numpy)", lambda: reference_table(ex, ts, p)),
             ("controller + RK4 kernel (numba)", lambda: fly_kernel(x0, args[0], args[1], ref, *args[2:])),
             ("follower, one pass", lambda: QuadrotorVehicle(p, ex).motion(H)),
             ("follower, causal (query every 50 ms)", causal),
             ("leader, after the run", lambda: fly_leader(spec, run.world.leader.motion)))
    print(f"vehicle loop on {spec.name} ({p.controller_rate_hz:g} Hz control, RK4 "
          f"{p.integration_rate_hz:g} Hz), CPU per simulated second (median of {repeats}):")
    for label, fn in parts:
        _, cpu = _median2(fn, repeats)
        print(f"  {label:<40} {cpu / H * 1e3:7.3f} ms  ({H / cpu:7.0f}x real time)")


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
