"""Do the simulator's calls of the model functions the prover reads pass what the prover assumed?

The obligations evaluate model functions on symbols (events.event_lipschitz_mps,
events.schedule_set, rules.on_track, rules.data_time_s, planner.escape_closure_m, the
prediction sets' formulas) with the arguments the proof stands on: the follower's v_F,max, the
leader's v_L,max, the spec's on-track tolerance, s_bar + e_bar, the dating the automaton's
edges name. A caller in the simulator that passed other arguments (the cruise speed for v_F,max,
a tolerance of 0, a threshold of s_bar) would leave every obligation proved while the simulation
runs another rule (issue 14: "obligations would miss a caller that passes other arguments").

`watched_run(spec)` runs one simulation with every such function wrapped, in every ebca module
that holds a reference to it (callers import them by name), and returns each call whose
arguments differ from the prover's assumption (CONTRACTS), with the count of calls checked. The
event search's compiled kernel (model/compiled_crossing.py) re-implements the sets' distance;
each watched search also compares it with the Python set's distance at a few times.
Used by tests/test_mutant_kills.py over generated specs and by the mutation harness's sweep
detector (proofs/mutation.py), so a caller mutant is killed by the harness, not only by a test.

The plan contract (`check_installed_plan`, `plan_claim_problems`) checks what an installed plan
*says* about itself: the clearance an e1/return/relax plan reports against the leader plan it was
made for (the guards' d_best reads it), the limits `_flyable` certified (v_F,max, a_F,max, the
geofence, a quadrotor's rotor and tilt limits), and an e2 escape's certificate (the set's own
distance >= s_bar + eps while it flies). Every figure is recomputed from the plan's own trajectory
sampled densely, never from the planner's grid or kernels, and no candidate is compared or chosen:
it checks claims, it does not re-plan. The sweep (proofs/exhaustive.run_one, proofs/tree.py)
turns it on in every run (`watch_plans`); a false claim fails the run like a separation violation,
with its case and a replay command (proofs/README.md section 15, "The plan contract").
"""

from __future__ import annotations

import sys
from collections import Counter
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["Contract", "CONTRACTS", "watched_run", "Watch", "check_installed_plan", "plan_claim_problems",
           "watch_plans", "PLAN_STEP_S"]

REL = 1e-9  # floats equal to this relative tolerance


def _eq(a: float, b: float) -> bool:
    return abs(float(a) - float(b)) <= REL * max(1.0, abs(float(a)), abs(float(b)))


def _ge(a: float, b: float) -> bool:
    return float(a) >= float(b) - REL * max(1.0, abs(float(b)))


@dataclass(frozen=True)
class Contract:
    module: str  # the defining module, e.g. "ebca.model.events"
    name: str
    assumed: str  # what the prover assumed, in words (and which obligation reads it)
    check: Callable[..., str | None]  # (watch, args, kwargs, result) -> a mismatch or None


@dataclass
class Watch:
    spec: Any
    dating: str  # how the automaton's ?data edges date data ('send' / 'receipt' / 'none')
    calls: Counter = field(default_factory=Counter)
    mismatches: list[str] = field(default_factory=list)
    compiled_checked: int = 0


def _arg(args, kwargs, i: int, name: str):
    return kwargs[name] if name in kwargs else args[i]


def _set_args(w: Watch, pset) -> str | None:
    from ebca.model.prediction import AccelBall, SpeedBall

    s = w.spec
    if type(pset) not in (SpeedBall, AccelBall):
        return f"a set of type {type(pset).__name__} (the prover reads SpeedBall and AccelBall only)"
    if not _ge(pset.v_max_mps, s.leader_v_max_mps):
        return f"set grows at {pset.v_max_mps} m/s < v_L,max = {s.leader_v_max_mps}"
    if type(pset) is AccelBall and (s.prediction_set != "accel_ball"
                                    or not _ge(pset.a_max_mps2, s.leader_a_max_mps2)):
        return f"an AccelBall with a_L = {pset.a_max_mps2} (spec: {s.prediction_set}, {s.leader_a_max_mps2})"
    return None


def _lipschitz(w, args, kwargs, result):
    v = _arg(args, kwargs, 0, "v_follower_max_mps")
    if not _ge(v, w.spec.follower_v_max_mps):
        return f"V_F passed {v} < v_F,max = {w.spec.follower_v_max_mps}"
    return _set_args(w, _arg(args, kwargs, 1, "pset"))


def _schedule_set(w, args, kwargs, result):
    v, tol = _arg(args, kwargs, 3, "v_leader_max_mps"), _arg(args, kwargs, 4, "deviation_tolerance_m")
    if not _ge(v, w.spec.leader_v_max_mps):
        return f"v_L passed {v} < v_L,max = {w.spec.leader_v_max_mps}"
    if not _eq(tol, w.spec.deviation_tolerance_m):
        return f"tolerance passed {tol} != the spec's {w.spec.deviation_tolerance_m} (on_track's)"
    return None


def _on_track(w, args, kwargs, result):
    tol = _arg(args, kwargs, 1, "tolerance_m")
    if not _eq(tol, w.spec.deviation_tolerance_m):
        return f"tolerance passed {tol} != the spec's {w.spec.deviation_tolerance_m} (schedule_set's)"
    return None


def _data_time(w, args, kwargs, result):
    at_receipt = bool(kwargs.get("at_receipt", args[3] if len(args) > 3 else False))
    if at_receipt != (w.dating == "receipt"):
        return f"at_receipt={at_receipt}, but the automaton's ?data edges date at '{w.dating}'"
    return None


def _closure(w, args, kwargs, result):
    s = w.spec
    vl, vf, af = (_arg(args, kwargs, i, n) for i, n in
                  enumerate(("v_leader_max_mps", "v_follower_max_mps", "a_follower_max_mps2")))
    rows = (("v_L", vl, s.leader_v_max_mps, _ge(vl, s.leader_v_max_mps)),
            ("v_F", vf, s.follower_v_max_mps, _eq(vf, s.follower_v_max_mps)),
            ("a_F", af, s.follower_a_max_mps2, _eq(af, s.follower_a_max_mps2)))
    bad = [f"{n} {x} vs {y}" for n, x, y, ok in rows if not ok]
    if bad:
        return "closure with " + ", ".join(bad) + " (the threshold obligation's C reads the spec's)"
    return None


def _emergency(w, args, kwargs, result):
    from ebca.model.vehicle import effective_tracking_error_m

    s = w.spec
    bad = []
    if not _eq(kwargs.get("s_bar_m", np.nan), s.s_bar_m):
        bad.append(f"s_bar {kwargs.get('s_bar_m')} != {s.s_bar_m}")
    if not _ge(kwargs.get("v_leader_max_mps", -1.0), s.leader_v_max_mps):
        bad.append(f"v_L {kwargs.get('v_leader_max_mps')} < {s.leader_v_max_mps}")
    if kwargs.get("tracking_error_at") is None and \
            not _ge(kwargs.get("tracking_error_m", 0.0), effective_tracking_error_m(s)):
        bad.append(f"tracking error {kwargs.get('tracking_error_m', 0.0)} < {effective_tracking_error_m(s)}")
    at = kwargs.get("tracking_error_at")
    quad = getattr(s, "follower_quadrotor", None)
    if at is not None and quad is not None:
        # the escape lemma's certificate adds the controller's bound for the state the escape
        # starts from (proofs/README 3.5, 12): at least TrackingBound.bound_at_state there
        from ebca.model.controller import tracking_error_bound

        tb = tracking_error_bound(quad, s.follower_v_max_mps, s.follower_a_max_mps2)
        for a, j in ((0.0, 0.0), (0.5 * s.follower_a_max_mps2, 0.0), (s.follower_a_max_mps2, 0.0)):
            if not _ge(at(a, j), tb.bound_at_state(a, j)):
                bad.append(f"tracking error at |a| = {a:g} m/s^2: {at(a, j):.4f} < the bound "
                           f"{tb.bound_at_state(a, j):.4f} m")
                break
    lim = _arg(args, kwargs, 3, "limits")
    if not (_eq(lim.v_max_mps, s.follower_v_max_mps) and _eq(lim.a_max_mps2, s.follower_a_max_mps2)):
        bad.append(f"limits v {lim.v_max_mps}, a {lim.a_max_mps2} != the spec's")
    return ("escape certificate with " + "; ".join(bad)) if bad else None


def _crossing(w, args, kwargs, result):
    from ebca.model import compiled_crossing as cc
    from ebca.model.events import event_function, event_lipschitz_mps

    s = w.spec
    plan, pset, thr = args[0], args[1], args[2]
    shift, lip, t0, t1 = args[3], args[4], args[5], args[6]
    if not _ge(thr + shift, s.s_bar_m + s.e_bar_m):
        return f"threshold + shift {thr + shift} < s_bar + e_bar = {s.s_bar_m + s.e_bar_m}"
    bad = _set_args(w, pset)
    if bad:
        return bad
    need = event_lipschitz_mps(s.follower_v_max_mps, pset, t1)
    if not _ge(lip, need):
        return f"Lipschitz bound {lip} < V_F,max + growth = {need} (event_search_sound's)"
    prog = cc.program(plan)
    ps = cc.pset_params(pset) if prog is not None else None
    if ps is not None and t1 > t0 and w.compiled_checked < 200:
        w.compiled_checked += 1
        ts = np.linspace(t0, min(t1, t0 + 10.0), 7)
        want = np.asarray(event_function(plan, pset, thr)(ts), dtype=float)
        n = prog.ints.shape[0]
        tim, pos = np.empty(n), np.empty((n, 3))
        tup = (prog.ints, prog.kids, prog.par, prog.aux)
        got = np.array([cc._f(tup, ps, float(thr), 0.0, float(t), tim, pos) for t in ts])
        if not np.allclose(got, want, rtol=1e-9, atol=1e-9):
            i = int(np.argmax(np.abs(got - want)))
            return (f"the compiled event function differs from the set's distance at t = {ts[i]:.3f} s: "
                    f"{got[i]:.6f} vs {want[i]:.6f} m")
    return None


CONTRACTS: tuple[Contract, ...] = (
    Contract("ebca.model.events", "event_lipschitz_mps",
             "V_F >= v_F,max and a set of the spec's kind growing at >= v_L,max (event_search_sound)",
             _lipschitz),
    Contract("ebca.model.events", "schedule_set",
             "v_L >= v_L,max and the spec's on-track tolerance (set_nesting)", _schedule_set),
    Contract("ebca.model.rules", "on_track", "the spec's on-track tolerance (set_nesting)", _on_track),
    Contract("ebca.model.rules", "data_time_s",
             "the dating the automaton's ?data edges name (set_soundness, accel_ball)", _data_time),
    Contract("ebca.model.planner", "escape_closure_m",
             "the spec's v_L,max (or more), v_F,max, a_F,max (threshold, escape_lemma)", _closure),
    Contract("ebca.model.planner", "plan_emergency",
             "s_bar, v_L,max, the tracking error and the follower's limits of the spec (escape_lemma)",
             _emergency),
    Contract("ebca.model.events", "event_crossing",
             "threshold >= s_bar + e_bar, L >= V_F,max + the set's growth, the compiled f = the set's "
             "distance (event_search_sound)", _crossing),
)


@contextmanager
def _wrapped(watch: Watch):
    """Every contract's function wrapped in every loaded ebca module that refers to it."""
    import importlib

    undo = []
    for c in CONTRACTS:
        mod = importlib.import_module(c.module)
        orig = getattr(mod, c.name)

        def wrapper(*args, __orig=orig, __c=c, **kwargs):
            result = __orig(*args, **kwargs)
            watch.calls[__c.name] += 1
            bad = __c.check(watch, args, kwargs, result)
            if bad and len(watch.mismatches) < 50:
                caller = sys._getframe(1).f_code
                where = "/".join(caller.co_filename.rsplit("/", 2)[-2:])
                watch.mismatches.append(f"{__c.name} called from {caller.co_name} ({where}): {bad}")
            return result

        for name, m in list(sys.modules.items()):
            ours = name == "ebca" or name.startswith("ebca.")
            if ours and m is not None and getattr(m, c.name, None) is orig:
                setattr(m, c.name, wrapper)
                undo.append((m, c.name, orig))
    try:
        yield
    finally:
        for m, name, orig in undo:
            setattr(m, name, orig)


def watched_run(spec, run: Callable[[Any], Any] | None = None) -> Watch:
    """One simulation of the spec (or `run(spec)`) with the contracts watched, the plan contract
    on every installed plan included (its findings are mismatches too)."""
    from ebca.model import planner, rules, simulator  # noqa: F401  (loaded: their references are wrapped)
    from ebca.model.protocol import build_network

    from .obligations import _dating

    watch = Watch(spec, _dating(build_network(spec))[0])

    def contracted(s):
        sim = simulator.Simulator(s, network=simulator.network_for(s))
        watch_plans(sim)
        out = sim.run()
        watch.calls["installed plan"] += sum(1 for e in sim.world.events if e["kind"] == "plan")
        watch.mismatches.extend(f"plan contract: {x}" for x in sim.world.contract_findings[:10])
        return out

    with _wrapped(watch):
        (run or contracted)(spec)
    return watch


# --------------------------------------------------------------------------- the plan contract
# The installed plan is sampled every PLAN_STEP_S on its own trajectory (Trajectory.derivative, not the
# planner's grid, jet or compiled kernels), at most PLAN_MAX_SAMPLES times per window (a longer window
# is sampled more coarsely: the checks below stay sound, only less sharp).
PLAN_STEP_S = 0.01
PLAN_MAX_SAMPLES = 4000
_ESCAPE_AFTER_RAMP_S = 2.0  # an escape's certificate is checked over its ramp and this long after
_FLOAT_TOL_M = 1e-9  # rounding of the certificate's sums (metres of order 1e2, a few dozen operations)


def _times(t0: float, t1: float) -> np.ndarray:
    n = min(max(int(np.ceil((t1 - t0) / PLAN_STEP_S)), 1), PLAN_MAX_SAMPLES) + 1
    return np.linspace(t0, t1, n)


def _planner_grid_step_s(limits) -> float:
    """The widest grid a reported clearance can come from: the planner's coarse families score on
    max(grid_dt, 0.1) s (planner._Family, spacing <= dt), the fine ones on grid_dt."""
    return max(float(limits.grid_dt_s), 0.1)


def _limits_end_s(plan, t_s: float) -> float:
    """Up to where `_flyable` certified the limits: the plan's last join plus 0.5 s (past it every
    piece flies a steady state), as planner._limits_check_end_s states its claim."""
    from ebca.model.plan_limits import breakpoints

    joins = [b for b in breakpoints(plan.trajectory) if np.isfinite(b)]
    if np.isfinite(plan.rejoin_time_s):
        joins.append(plan.rejoin_time_s)
    return min(max([t_s, *joins]) + 0.5, t_s + 120.0)


def plan_claim_problems(t_s: float, plan, *, spec, limits, leader_plan, pset,
                        quadrotor: Any = None) -> list[str]:
    """What the plan installed at t_s claims and is not true (empty: every claim holds).

    * limits (every plan `_flyable` passed, and every escape: plan_emergency's ramp is within
      a_F,max by its ramp time): the sampled |v| <= v_F,max and |a| <= a_F,max (relative 1e-9, the
      planner's own); a sample above is a true violation, so no tolerance is due. Feasible e1
      plans also inside the geofence up to v_F,max * dt_grid / 2 (the planner checks it on its grid
      only, and between two samples a plan within v_F,max moves at most that far), and, with a
      quadrotor, within its rotor and tilt limits (vehicle.check_plan, the check `limits.flyable` ran).
    * clearance (feasible e1 plans, which the guards' d_best reads): the reported min_clearance_m is
      a minimum over the planner's grid (spacing <= dt_grid) of |p_F - p_L| against `leader_plan`,
      over a window starting now that always covers [t_s, t_s + lookahead_s]. |p_F - p_L| is
      Lipschitz with L = v_F,max + v_L (v_L the leader plan's speed, at least v_L,max), so the grid
      minimum exceeds the true minimum by at most L dt_grid / 2, and the true minimum over the whole
      window is at most the sampled minimum over [t_s, t_s + lookahead_s]: a report above the sampled
      minimum + L dt_grid / 2 is false whatever the window and the grid were.
    * escape certificate (a certified e2): the escape lemma's conclusion, max(pset.distance(p_F(t),
      t), pset.distance(p_F(t), t_s) - v_L,max (t - t_s)) >= s_bar + eps (both bound the distance to
      the leader from below) over its ramp and, where v_F,max >= v_L,max, 2 s after (eps the least tracking
      error any certificate adds,
      vehicle.monitor_tracking_error_m), from the set's own distance function: sampled, so a sample
      below is a true violation.
    """
    from ebca.model.vehicle import monitor_tracking_error_m

    out: list[str] = []
    traj, v_max, a_max = plan.trajectory, float(limits.v_max_mps), float(limits.a_max_mps2)
    name = f"{plan.kind} plan ({type(traj).__name__})"
    escape = plan.kind == "emergency"
    if escape or plan.feasible:
        t1 = t_s + float(getattr(traj, "ramp_s", 0.0)) + 0.5 if escape else _limits_end_s(plan, t_s)
        ts = _times(t_s, max(t1, t_s + PLAN_STEP_S))
        v = np.linalg.norm(traj.derivative(ts, 1), axis=-1)
        a = np.linalg.norm(traj.derivative(ts, 2), axis=-1)
        for what, x, lim, unit in (("speed", v, v_max, "m/s"), ("acceleration", a, a_max, "m/s^2")):
            i = int(np.argmax(x))
            if not x[i] <= lim * (1 + 1e-9):
                out.append(f"{name}: {what} {x[i]:.4f} {unit} at t = {ts[i]:.3f} s > the limit {lim:g} "
                           f"(claimed within it by {'plan_emergency' if escape else '_flyable'})")
    if escape:
        if plan.feasible:
            # past the ramp the lemma holds only while the flight at v_F,max outruns the set's
            # growth (v_F,max >= v_L,max); with a faster leader it claims the ramp alone
            after = _ESCAPE_AFTER_RAMP_S if spec.follower_v_max_mps >= spec.leader_v_max_mps else 0.0
            ts = _times(t_s, t_s + float(getattr(traj, "ramp_s", 0.0)) + after)
            pos = traj.position(ts)
            # the leader is in the set at t_s and no faster than v_L,max after, and in the set at
            # t: either distance bounds its distance from below (an AccelBall's set at t grows
            # sideways faster than v_L, so the first alone would flag a sound escape)
            d = np.maximum(np.asarray(pset.distance(pos, ts), dtype=float),
                           np.asarray(pset.distance(pos, np.full_like(ts, t_s)), dtype=float)
                           - float(getattr(pset, "v_max_mps", spec.leader_v_max_mps)) * (ts - t_s))
            need = float(spec.s_bar_m) + monitor_tracking_error_m(spec)
            i = int(np.argmin(d))
            if not d[i] >= need - _FLOAT_TOL_M:
                out.append(f"{name}: certified, but at t = {ts[i]:.3f} s it is {d[i]:.4f} m from the "
                           f"prediction set it was certified on (< s_bar + eps = {need:.4f} m)")
        return out
    if not plan.feasible or plan.kind != "evasive" or leader_plan is None:
        return out
    dt = _planner_grid_step_s(limits)
    ts = _times(t_s, t_s + float(limits.lookahead_s))
    pos = traj.position(ts)
    lead_v = float(np.max(np.linalg.norm(leader_plan.derivative(ts, 1), axis=-1)))
    lip = v_max + max(float(spec.leader_v_max_mps), lead_v)
    gap = np.linalg.norm(pos - leader_plan.position(ts), axis=-1)
    i = int(np.argmin(gap))
    tol = lip * dt / 2 + _FLOAT_TOL_M
    r = float(plan.min_clearance_m)
    if not r <= float(gap[i]) + tol:
        out.append(f"{name}: reports clearance {r:.4f} m from the leader plan, but is {gap[i]:.4f} m from "
                   f"it at t = {ts[i]:.3f} s (tolerance (v_F,max + v_L) x {dt:g} s / 2 = {tol:.4f} m)")
    fence = v_max * dt / 2 + _FLOAT_TOL_M
    low = float(np.min(pos[:, 2]))
    if low < limits.z_min_m - fence:
        out.append(f"{name}: feasible, but at z = {low:.4f} m below the planner's floor "
                   f"{limits.z_min_m:.4f} m (tolerance v_F,max x {dt:g} s / 2 = {fence:.4f} m)")
    for bound, sign, side in ((limits.box_min_m, -1.0, "below"), (limits.box_max_m, 1.0, "above")):
        if bound is not None:
            excess = float(np.max(sign * (pos - np.asarray(bound, dtype=float))))
            if excess > fence:
                out.append(f"{name}: feasible, but {excess:.4f} m {side} the geofence box "
                           f"(tolerance {fence:.4f} m)")
    if quadrotor is not None and limits.flyable is not None:
        from ebca.model.vehicle import check_plan

        rep = check_plan(quadrotor, plan, t_s, spec.horizon_s)
        if not rep.feasible:
            out.append(f"{name}: feasible, but beyond the quadrotor's rotor or tilt limits "
                       f"(vehicle.check_plan: {rep.as_dict()})")
    return out


def _installer() -> str:
    """The action that installs the plan (rules.a_plan_*), for the finding's text."""
    f = sys._getframe(2)
    while f is not None and not f.f_code.co_name.startswith("a_"):
        f = f.f_back
    return f.f_code.co_name if f is not None else "?"


def check_installed_plan(w, t_s: float, plan) -> None:
    """rules.World.plan_contract: the plan about to be installed at t_s, checked against the leader
    plan and the set in force (what it was made and certified for); findings go to
    w.contract_findings (the sweep's result_of fails the run on any)."""
    f = w.follower
    bad = plan_claim_problems(t_s, plan, spec=w.spec, limits=w.limits, leader_plan=f.leader_plan,
                              pset=f.pset, quadrotor=w.quadrotor)
    if bad and len(w.contract_findings) < 20:
        who = _installer()
        w.contract_findings.extend(f"t = {t_s:.3f} s, {who}: {b}" for b in bad)


def watch_plans(sim):
    """Turn the plan contract on in a Simulator (before it runs); returns it."""
    sim.world.plan_contract = check_installed_plan
    return sim
