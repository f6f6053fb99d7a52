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
  planner, the feasibility checks, the quadrotor's integration, the leader's flight);
* where the CPU of paper-1-quad and paper-3-quad goes without a profiler (each part timed by
  process_time around its entry point): the planner, the flatness checks, the follower's
  stepping and its e2 own-flight checks, the leader's flight, and what a run would cost if
  every quadrotor-specific part were free (the ceiling of quadrotor work on these scenarios);
* the flatness check on the plans a paper-3-quad run really checks: plan_feasible against
  plan_feasible_numpy (the code it replaced) and the per-order reference, interleaved;
* with --first-use: `simulate paper-3` then `simulate paper-3-quad`, each in a fresh process, on
  empty numba and table caches (NUMBA_CACHE_DIR, EBCA_CACHE_DIR new folders) and again on the
  filled caches, wall and CPU seconds of each.
Run: python bench/bench_quadrotor.py [--repeats N] [--profile] [--first-use] [--only-new]
(--only-new prints only the breakdown, the real plans' flatness cost and, with --first-use or --profile,
those.)
Before/after side by side: `--baseline DIR [--rounds N]`, DIR a source tree to compare with (e.g.
`mkdir /tmp/base && git archive main | tar -x -C /tmp/base`): each tree in its own process,
alternating, the least figure of each kept: simulated s per CPU s of paper-1-quad and paper-3-quad
and the flatness check's CPU per plan on the plans paper-3-quad's run checks.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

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
          ("e2 own-flight checks (escape_error_m)", "vehicle.py", "escape_error_m"),
          ("  of which fly_kernel (closed loop; all its callers)", "controller.py", "fly_kernel"),
          ("  of which random gusts drawn (gust_forces_n)", "quadrotor.py", "gust_forces_n"),
          ("  of which L1 force gain (computed, not cached)", "controller.py",
           "compute_l1_gain_force_to_position"),
          ("controller design (computed, not cached)", "controller.py", "compute_controller_design"),
          ("leader integration after the run (fly_leader)", "vehicle.py", "fly_leader"),
          ("event search (next_event_time)", "events.py", "next_event_time"))


def _profile(spec) -> None:
    import cProfile
    import pstats

    simulate(spec)  # warm: per-process caches, numba's cache loaded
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
    ap.add_argument("--first-use", action="store_true", help="simulate paper-3, paper-3-quad on empty caches")
    ap.add_argument("--only-new", action="store_true", help="only the CPU breakdown and the real plans' cost")
    ap.add_argument("--baseline", type=Path, help="source tree to compare with (before/after side by side)")
    ap.add_argument("--rounds", type=int, default=2, help="alternating rounds of --baseline's comparison")
    ap.add_argument("--json", action="store_true", help=argparse.SUPPRESS)  # one tree's figures (internal)
    args = ap.parse_args()
    if args.json:
        print(json.dumps(_tree_figures(args.repeats)))
        return
    if args.baseline is not None:
        _compare(args.baseline, args.rounds, args.repeats)
        return
    if args.only_new:
        _new_figures(args)
        return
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

    for name in ("paper-3", "paper-1-quad", "paper-3-quad"):
        s = load_spec(SCENARIOS / f"{name}.toml")
        simulate(s)
        wall, cpu = _median2(lambda s=s: simulate(s), args.repeats)
        print(f"{name}: simulate {s.horizon_s:g} s in {wall:.3f} s = {s.horizon_s / wall:.1f}x real time "
              f"(CPU {cpu:.3f} s = {s.horizon_s / cpu:.1f}x; median of {args.repeats})")

    _loop_cost(load_spec(SCENARIOS / "paper-3-quad.toml"), args.repeats)

    nom = StraightWithStop(np.array([0.0, 2.2, 1.0]), np.array([2.5, 6.53, 1.0]), 0.5, 1.0)
    bump = Blend(nom, OffsetBump(nom, np.array([-0.8, 0.5, 0.0]), 0.5, 2.0, 0.5, 1.0), 0.3, 1.0)
    from ebca.model.flatness import plan_feasible_numpy

    for label, tr, t1 in (("escape (0.6 s window)", esc, 1.2), ("evasive (3 s window)", bump, 3.3)):
        if not plan_feasible(tr, 0.3, t1, p) == plan_feasible_numpy(tr, 0.3, t1, p) \
                == plan_feasible_reference(tr, 0.3, t1, p):
            raise SystemExit(f"fast and reference feasibility differ on the {label} plan")
        fw, fc = _per_call_ms(lambda tr=tr, t1=t1: plan_feasible(tr, 0.3, t1, p), 300)
        nw, nc = _per_call_ms(lambda tr=tr, t1=t1: plan_feasible_numpy(tr, 0.3, t1, p), 300)
        rw, rc = _per_call_ms(lambda tr=tr, t1=t1: plan_feasible_reference(tr, 0.3, t1, p), 100)
        print(f"feasibility check, {label}: fast {fw:.3f} ms per plan (CPU {fc:.3f}); before (whole "
              f"table reduced) {nw:.3f} ms (CPU {nc:.3f}); per-order reference {rw:.3f} ms (CPU {rc:.3f}); "
              f"same report")
    if args.profile:
        _profile(load_spec(SCENARIOS / "paper-3-quad.toml"))
    _new_figures(args)


def _new_figures(args) -> None:
    if args.only_new and args.profile:
        _profile(load_spec(SCENARIOS / "paper-3-quad.toml"))
    for name in ("paper-1-quad", "paper-3-quad"):
        plans = _cpu_breakdown(load_spec(SCENARIOS / f"{name}.toml"), args.repeats)
        if name == "paper-3-quad":
            _real_plans_cost(plans)
    if args.first_use:
        _first_use()
    print("(figures measured on a shared, loaded 2-core machine)")


class _PartTimer:
    """CPU seconds (process_time) spent inside wrapped entry points, per label; a call made while
    another of the same group is running is not counted again (no double counting of nesting)."""

    def __init__(self) -> None:
        self.cpu: dict[str, float] = {}
        self.order: list[str] = []  # labels in the order they were wrapped (the print order)
        self.calls: dict[str, int] = {}
        self._active: set[str] = set()
        self._undo: list[tuple[object, str, object]] = []

    def wrap(self, owner: object, name: str, label: str, group: str | None = None) -> None:
        import functools

        fn = getattr(owner, name)
        group = group or label

        @functools.wraps(fn)
        def timed(*a, **k):
            if group in self._active:
                return fn(*a, **k)
            self._active.add(group)
            c0 = time.process_time()
            try:
                return fn(*a, **k)
            finally:
                self.cpu[label] = self.cpu.get(label, 0.0) + time.process_time() - c0
                self.calls[label] = self.calls.get(label, 0) + 1
                self._active.discard(group)

        if label not in self.order:
            self.order.append(label)
        self._undo.append((owner, name, fn))
        setattr(owner, name, timed)

    def restore(self) -> None:
        for owner, name, fn in reversed(self._undo):
            setattr(owner, name, fn)
        self._undo.clear()


def _cpu_breakdown(spec, repeats: int) -> list[tuple]:
    """Where a warm run's CPU goes (the least total of `repeats` runs is printed), and the
    feasibility checks' arguments of that run (for _real_plans_cost)."""
    from ebca.model import flatness, planner, rules, vehicle

    simulate(spec)  # warm: per-process caches (design, bounds, limits), numba's cache loaded
    best = None
    for _ in range(max(repeats, 1)):
        pt, plans = _PartTimer(), []
        pt.wrap(rules, "plan_evasive", "planner (plan_evasive)")
        pt.wrap(planner, "within_limits", "  of which v/a limits of candidates (within_limits)")
        pt.wrap(vehicle, "check_plan", "flatness checks (check_plan: candidates + installs)")
        for m in ("advance", "_state_at", "measured_state"):
            pt.wrap(vehicle.QuadrotorVehicle, m, "follower stepping (QuadrotorVehicle)", group="qv")
        pt.wrap(vehicle.QuadrotorVehicle, "escape_error_m", "e2 own-flight checks (escape_error_m)",
                group="qv")
        pt.wrap(vehicle, "fly_leader", "leader's flight after the run (fly_leader)")
        orig = flatness.plan_feasible

        def record(traj, t0, t1, params, dt_s=flatness.FEASIBILITY_DT_S, plans=plans, orig=orig):
            plans.append((traj, t0, t1, params, dt_s))
            return orig(traj, t0, t1, params, dt_s)

        flatness.plan_feasible = record
        try:
            c0 = time.process_time()
            simulate(spec)
            total = time.process_time() - c0
        finally:
            flatness.plan_feasible = orig
            pt.restore()
        if best is None or total < best[0]:
            best = (total, pt, plans)
    total, pt, plans = best
    H = spec.horizon_s
    print(f"{spec.name}: CPU of a warm run {total:.3f} s = {H / total:.1f} simulated s per CPU s "
          f"(least of {max(repeats, 1)}), by part (process_time around each entry point):")
    for label in pt.order:
        if label not in pt.cpu:
            continue
        cpu = pt.cpu[label]
        print(f"  {label:<56} {cpu:7.3f} s {100 * cpu / total:5.1f} %  ({pt.calls[label]} calls, "
              f"{cpu / pt.calls[label] * 1e3:.3f} ms each)")
    quad = sum(v for k, v in pt.cpu.items() if not k.startswith(("planner", "  of which")))
    rest = total - pt.cpu.get("planner (plan_evasive)", 0.0) - quad
    label = "everything else (events, automaton, channel, outputs)"
    print(f"  {label:<56} {rest:7.3f} s {100 * rest / total:5.1f} %")
    print(f"  quadrotor-specific parts together {quad:.3f} s ({100 * quad / total:.1f} %): if they cost "
          f"nothing the run would take {total - quad:.3f} s = {H / (total - quad):.1f} simulated s per CPU s")
    return plans


def _real_plans_cost(plans: list[tuple]) -> None:
    """CPU per feasibility check on the plans a run checked: the current path, the code it
    replaced (plan_feasible_numpy) and the per-order reference, interleaved plan by plan (the
    least of 7 calls each: the machine is shared); and whether all three gave the same reports."""
    from ebca.model.flatness import plan_feasible_numpy

    checks = [c for c in plans if c[4] == plans[0][4]]

    def least(fn) -> float:
        out = []
        for _ in range(7):
            c0 = time.process_time()
            fn()
            out.append(time.process_time() - c0)
        return min(out)

    cost = {"plan_feasible": [], "plan_feasible_numpy (before)": [], "plan_feasible_reference": []}
    same = True
    paths = (("plan_feasible", plan_feasible), ("plan_feasible_numpy (before)", plan_feasible_numpy),
             ("plan_feasible_reference", plan_feasible_reference))
    for traj, t0, t1, p, dt in checks:
        for label, fn in paths:
            cost[label].append(least(lambda fn=fn, c=(traj, t0, t1, p, dt): fn(*c)))
        same &= plan_feasible(traj, t0, t1, p, dt) == plan_feasible_numpy(traj, t0, t1, p, dt) \
            == plan_feasible_reference(traj, t0, t1, p, dt)
    print(f"flatness check on the {len(checks)} plans paper-3-quad's run checked (CPU ms per plan, least "
          f"of 7; mean / median / max):")
    for label, xs in cost.items():
        a = np.array(xs) * 1e3
        print(f"  {label:<30} {a.mean():6.3f} / {np.median(a):6.3f} / {a.max():6.3f}")
    print(f"  the same report from all three on every plan: {same}")


def _tree_figures(repeats: int) -> dict:
    """This tree's figures for --baseline (only public entry points, so an older tree runs it too)."""
    from ebca.model import flatness

    out: dict = {}
    for name in ("paper-1-quad", "paper-3-quad"):
        spec = load_spec(SCENARIOS / f"{name}.toml")
        simulate(spec)
        plans: list[tuple] = []
        orig = flatness.plan_feasible

        def record(traj, t0, t1, params, dt_s=flatness.FEASIBILITY_DT_S, plans=plans, orig=orig):
            plans.append((traj, t0, t1, params, dt_s))
            return orig(traj, t0, t1, params, dt_s)

        cpus = []
        for i in range(max(repeats, 1)):
            flatness.plan_feasible = record if i == 0 else orig
            try:
                c0 = time.process_time()
                simulate(spec)
                cpus.append(time.process_time() - c0)
            finally:
                flatness.plan_feasible = orig
        out[f"{name} simulated s per CPU s"] = spec.horizon_s / min(cpus)
        if name == "paper-3-quad":
            per = []
            for traj, t0, t1, p, dt in plans:
                best = np.inf
                for _ in range(7):
                    c0 = time.process_time()
                    orig(traj, t0, t1, p, dt)
                    best = min(best, time.process_time() - c0)
                per.append(best * 1e3)
            out["flatness check ms per plan, mean"] = float(np.mean(per))
            out["flatness check ms per plan, worst"] = float(np.max(per))
            out["plans checked"] = len(per)
    return out


def _compare(baseline: Path, rounds: int, repeats: int) -> None:
    """Before (baseline tree) and after (this tree), each in its own process, alternating."""
    import os
    import subprocess
    import sys
    import tempfile

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_planner import _shim

    here = Path(__file__).resolve()
    figs: dict[str, list[dict]] = {"before": [], "after": []}
    with tempfile.TemporaryDirectory() as tmp:
        paths = {"before": _shim(baseline.resolve(), Path(tmp) / "before"), "after": None}
        for _ in range(max(rounds, 1)):
            for which in ("before", "after"):
                env = dict(os.environ)
                if paths[which] is not None:
                    env["PYTHONPATH"] = str(paths[which])
                cmd = [sys.executable, str(here), "--json", "--repeats", str(repeats)]
                proc = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
                figs[which].append(json.loads(proc.stdout.strip().splitlines()[-1]))
    print(f"before ({baseline}) / after (this tree), the best of {max(rounds, 1)} alternating rounds, "
          f"CPU of this machine (shared, loaded):")
    for key in figs["after"][0]:
        higher = "per CPU s" in key
        pick = max if higher else min
        b, a = pick(f[key] for f in figs["before"]), pick(f[key] for f in figs["after"])
        print(f"  {key:<40} {b:10.3f} {a:10.3f}")


def _first_use() -> None:
    """A new user's first commands, each in a fresh process: `simulate paper-3`, then
    `simulate paper-3-quad`, on an empty numba cache (NUMBA_CACHE_DIR a new folder) and an empty
    table cache (EBCA_CACHE_DIR a new folder: model/disk_cache.py), then both again on the caches
    the first runs filled; wall and CPU seconds of each child (user + system), imports included."""
    import os
    import resource
    import subprocess
    import sys
    import tempfile

    def child(name: str, env: dict) -> tuple[float, float]:
        code = ("from ebca.model.simulator import simulate; from ebca.model.spec import load_spec; "
                f"from ebca.spec import SCENARIOS; simulate(load_spec(SCENARIOS / '{name}.toml'))")
        r0, t0 = resource.getrusage(resource.RUSAGE_CHILDREN), time.perf_counter()
        subprocess.run([sys.executable, "-c", code], env=env, check=True)
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        return time.perf_counter() - t0, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)

    with tempfile.TemporaryDirectory() as nd, tempfile.TemporaryDirectory() as ed:
        env = {**os.environ, "NUMBA_CACHE_DIR": nd, "EBCA_CACHE_DIR": ed}
        rows = [(f"{when} {name}", *child(name, env)) for when in ("first", "again")
                for name in ("paper-3", "paper-3-quad")]
    print("simulate in a new process (empty numba and table caches, then both filled), wall / CPU s:")
    for label, wall, cpu in rows:
        print(f"  {label:<22} {wall:6.1f} / {cpu:6.1f}")
    print(f"  first use costs {rows[0][2] - rows[2][2]:.1f} s CPU of compiling for paper-3, then "
          f"{rows[1][2] - rows[3][2]:.1f} s more for paper-3-quad (its kernels and tables)")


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
