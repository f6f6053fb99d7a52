"""More of a pilot's moves for the e1 planner (issue 13, liveness): the minimum-time run along
the nominal path and the hurry from a running escape.

Both produce candidates that model/planner.plan_evasive compares with its other families by
the same key (_plan_key: feasible, the on-time tier, the capped clearance, then the arrival),
scored by the same certificates (_Family on the planner grid: clearance against the leader
plan, v_F,max, the evasive acceleration budget, the geofence; then _flyable's certified limits
between samples).
Nothing here weakens a check; it only offers plans that arrive earlier (proofs/README 5,
"Minimum-time run" and "Hurry from the escape").
"""

from __future__ import annotations

import numpy as np

from .planner import (
    _RAMP_ACCEL_S,
    Plan,
    PlannerLimits,
    _arrival_s,
    _Family,
    _hurry_warps,
    _plan_arrive_aside,
    _plan_on_warp,
)
from .trajectory import Blend, RampBlend, StraightWithStop, TimeWarp, Trajectory, prune

__all__ = ["min_time_runs", "hurry_from_escape", "resume_from_escape"]

# The minimum-time run: cruise speeds (fractions of v_F,max), braking (fractions of the
# evasive acceleration budget) and how many of the earliest clear runs are turned into plans.
_RUN_SPEEDS = np.array([0.85, 0.93, 0.985])
_RUN_BRAKES = np.array([0.5, 0.75, 0.95])
_RUN_TRIES = 3
_RUN_HANDOVER_S = 0.5  # the run starts where the follower is, at its speed: a short hand-over
# Quicker hand-overs (catch-up): a follower flying steadily on the path (no acceleration to absorb)
# can start its speed-up almost at once; the 0.5-s plateau at the present speed cost ~0.2 s of
# arrival (seed 13 plan 184: the run kept 1.386 m < s_bar + e_bar + margin before its arrival with
# 0.5 s, 1.455 m with 0.1 s). A hand-over that would need more than a_F,max loses in _flyable.
_RUN_QUICK_HANDOVERS_S = (0.1, 0.25)
_ON_PATH_M = 0.05  # the follower must be this close to the nominal's line (else: the other families)


def _run_target(nominal: StraightWithStop, arc_m: float, v_now_mps: float, t_now_s: float,
                speed_mps: float, brake_mps2: float, a_budget_mps2: float,
                hand_over_s: float = 0.5) -> TimeWarp | None:
    """The rest of the nominal's segment flown from arc length arc_m at t_now, the speed ramping
    monotonically (C^4, smooth_ramp's fall) from v_now to speed_mps, braking at brake_mps2: a
    StraightWithStop at speed_mps time-warped by sigma' = 1 - d R'(t), R the ramp that started
    a before now: its plateau (factor v_now / speed_mps, every higher derivative zero) holds from
    t_now over the hand-over (the target flies on at the follower's speed, so the blend into it
    adds nothing: a blend into a target that draws away overshoots), then the factor rises to 1
    over a (smooth_ramp's fall, C^4). Its along-path acceleration peaks at
    (speed - v_now) S'_max / a, so a = that / (0.9 a_budget). None if the rest of the segment is
    shorter than what the ramp and the braking need."""
    from .trajectory import SMOOTHSTEP_MAX_D1, smooth_ramp

    length = float(np.linalg.norm(nominal.destination_m - nominal.start_m))
    brake_s = speed_mps * SMOOTHSTEP_MAX_D1 / brake_mps2
    dv = speed_mps - v_now_mps
    a = max(abs(dv) * SMOOTHSTEP_MAX_D1 / (0.9 * a_budget_mps2), 0.2)
    if length - arc_m < speed_mps * (brake_s / 2.0 + a + hand_over_s) + 1e-6:
        return None
    run = StraightWithStop(nominal.start_m, nominal.destination_m, float(speed_mps), float(brake_mps2))
    c = hand_over_s + a
    d = c * (1.0 - v_now_mps / speed_mps)
    r_now = float(smooth_ramp(np.array([t_now_s]), t_now_s - a, a, c)[0])
    shift = t_now_s - d * r_now - arc_m / speed_mps
    return TimeWarp(run, float(shift), float(d), float(t_now_s - a), float(a), float(c))


def min_time_runs(t_now_s: float, current: Trajectory, nominal: Trajectory, leader_plan: Trajectory,
                  limits: PlannerLimits, beat_s: float, least_m: float | None = None) -> list[Plan]:
    """Fly the rest of the nominal segment as fast as the limits allow: Blend(current, run), run =
    _run_target: the speed ramped from the follower's to just under v_F,max, braking at up to the
    evasive budget (the nominal's own braking is gentle: the hurry, a re-timing of it, keeps it
    and loses about a second on a bang-bang run, proofs/README 5). The run starts where the
    follower is, at its speed along the path, so the short hand-over only absorbs the
    follower's present acceleration.

    Returned: plans of the runs within the limits and the geofence (scored like every family)
    whose target keeps the capped clearance up to its own arrival and that arrive before beat_s,
    the earliest first (at most _RUN_TRIES), each as the plain run, and where the leader's plan
    crosses the destination after the arrival, also with the step aside laid on it
    (_plan_arrive_aside). Offered only on the nominal's line (a detour or an escape: the other
    families hand over).
    least_m: instead, the runs whose target keeps more than least_m (+ 2 cm) but not the capped
    clearance up to its arrival (_plan_key's on-time tier: race in closer to the leader than the
    full e1 clearance, no closer than the rules install a plan with), as _hurry_warps's least_m."""
    if not isinstance(nominal, StraightWithStop):
        return []
    direction = np.asarray(nominal._dir, dtype=float)  # type: ignore[attr-defined]
    p0 = current.position(t_now_s)
    arc0 = float((p0 - nominal.start_m) @ direction)
    off = p0 - nominal.start_m - arc0 * direction
    if float(np.linalg.norm(off)) > _ON_PATH_M or not np.isfinite(beat_s):
        return []
    v_along = float(np.clip(current.velocity(t_now_s) @ direction, 0.0, limits.v_max_mps))
    runs: list[tuple[TimeWarp, float]] = []
    for T in (_RUN_HANDOVER_S, *_RUN_QUICK_HANDOVERS_S):
        for f in _RUN_SPEEDS:
            v_run = float(f * limits.v_max_mps)
            for b in _RUN_BRAKES:
                run = _run_target(nominal, arc0, v_along, t_now_s, v_run, float(b * limits.a_evasive_mps2),
                                  limits.a_evasive_mps2, T)
                if run is not None and run.arrival_time_s < beat_s:
                    runs.append((run, T))
    if not runs:
        return []
    coarse = _Family(t_now_s, current, nominal, leader_plan, limits, max(limits.grid_dt_s, 0.1))
    tgt = [np.stack([r.derivative(coarse.ts, k) for r, _ in runs]) for k in range(3)]
    bl = np.array([T for _, T in runs])
    _, ok, _ = coarse.evaluate_targets(tgt, bl)
    arrival = np.array([r.arrival_time_s for r, _ in runs])
    before = coarse.ts[None, :] <= arrival[:, None]
    gap = np.linalg.norm(tgt[0] - coarse.lead[None], axis=-1)
    pre_clear = np.min(np.where(before, gap, np.inf), axis=1)
    keep = np.nonzero(ok & (pre_clear >= coarse.req - 1e-3))[0]
    if least_m is not None:
        keep = np.nonzero(ok & (pre_clear > least_m + 0.02) & (pre_clear < coarse.req - 1e-3))[0]
    keep = keep[np.argsort(arrival[keep], kind="stable")][:_RUN_TRIES]
    arrival0 = float(getattr(nominal, "arrival_time_s", np.nan))
    plans = []
    fine = _Family(t_now_s, current, nominal, leader_plan, limits, limits.grid_dt_s)
    for i in keep:
        run, T = runs[int(i)]
        plans.append(_plan_on_run(t_now_s, current, run, T, fine, arrival0))
        aside = _plan_arrive_aside(t_now_s, current, run, leader_plan, limits, np.array([T]))
        if aside is not None:
            plans.append(aside)
    return plans


def _plan_on_run(t_now_s: float, current: Trajectory, run: TimeWarp, blend_s: float,
                 fine: _Family, arrival0_s: float) -> Plan:
    """Blend(current, run) as a plan, scored on the planner grid (fine: a family on it)."""
    tgt = [run.derivative(fine.ts, k)[None] for k in range(3)]
    c1, ok1, _ = fine.evaluate_targets(tgt, np.array([blend_s]))
    return Plan(Blend(current, run, t_now_s, blend_s), "evasive", t_now_s + blend_s, float(c1[0]),
                (0.0, 0.0, 0.0), blend_s, bool(ok1[0]), float(run.arrival_time_s - arrival0_s))


def hurry_from_escape(t_now_s: float, hand_overs: list[Plan], leader_plan: Trajectory,
                      limits: PlannerLimits, arrival0_s: float) -> list[Plan]:
    """From a running escape: the hurry (_hurry_warps) laid on the re-timed nominal that a
    feasible hand-over of the warp family meets (Blend(escape, TimeWarp(base, shift, ..)): the
    hurry's ramp starts once that hand-over is over, with the same hand-over time, so the
    follower is on the path at the shifted time, then flies it faster up to just under v_F,max).
    The most hurried first (from an escape the follower is late: the earliest arrival is what
    counts); each with the step aside laid on it where the leader's plan crosses the destination
    later, else the plain hurry. Per hand-over, the list ends at the first plan that is feasible
    with the full capped clearance (the rest on it arrive later)."""
    req = limits.clearance_required_m + limits.margin_m
    out: list[Plan] = []
    for ho in hand_overs:
        tr = ho.trajectory
        if not (ho.feasible and isinstance(tr, Blend | RampBlend) and isinstance(tr.new, TimeWarp)):
            continue
        ramp = isinstance(tr, RampBlend)
        if ramp and abs(tr.accel_s - _RAMP_ACCEL_S) > 1e-12:
            continue  # the families score ramp hand-overs with this accel time only
        T = float(tr.duration_s)
        for hw in _hurry_warps(t_now_s, tr.old, tr.new, leader_plan, limits, T, ramp)[::-1]:
            if ramp:  # the step aside hands over by a Blend only: the plain hurry
                cand = _plan_on_ramp(t_now_s, tr, hw, leader_plan, limits)
            else:
                cand = (_plan_arrive_aside(t_now_s, tr.old, hw, leader_plan, limits, np.array([T]))
                        or _plan_on_warp(t_now_s, tr.old, hw, leader_plan, limits, T))
            if cand.delay_s == 0.0:
                cand = Plan(cand.trajectory, cand.kind, cand.rejoin_time_s, cand.min_clearance_m,
                            cand.offset_m, cand.blend_s, cand.feasible,
                            _arrival_s(cand.trajectory, arrival0_s) - arrival0_s)
            out.append(cand)
            if cand.feasible and cand.min_clearance_m >= req - 1e-3:
                break  # the rest on this hand-over arrive later; the next hand-over may be earlier
    return out


def _plan_on_ramp(t_now_s: float, hand_over: RampBlend, warp: TimeWarp, leader_plan: Trajectory,
                  limits: PlannerLimits) -> Plan:
    """RampBlend(escape, warp) with hand_over's timing as a plan, scored on the planner grid."""
    fine = _Family(t_now_s, hand_over.old, warp.base, leader_plan, limits, limits.grid_dt_s)
    one = [np.array([x]) for x in (warp.shift_s, warp.delay_s, warp.ramp_start_s, warp.accel_s,
                                   warp.cruise_s)]
    T = float(hand_over.duration_s)
    c1, ok1, _ = fine.evaluate_targets(fine.warp_targets(*one), np.array([T]), np.array([True]))
    traj = RampBlend(hand_over.old, warp, t_now_s, hand_over.accel_s, hand_over.cruise_s)
    return Plan(traj, "evasive", max(t_now_s + T, warp.ramp_start_s + warp.accel_s + warp.cruise_s),
                float(c1[0]), (0.0, 0.0, 0.0), T, bool(ok1[0]))


# From a running escape back onto the plan it interrupted (resume_from_escape): the escape braked
# at these fractions of a_F,max (smoothly, from the end of its ramp), the interrupted plan delayed
# by these shifts (the follower meets it where it is) and these hand-over times; per escape and
# shift the first _RESUME_TRIES feasible hand-overs (the shortest first) are offered.
_RESUME_BRAKES = (0.5, 1.0)
_RESUME_SHIFTS_S = np.array([0.0, 0.25, 0.5, 1.0, 1.5])
_RESUME_BLENDS_S = np.array([0.75, 1.0, 1.5, 2.0, 3.0])
_RESUME_TRIES = 2
_SOFT_STOPS_S = (0.4, 0.8)  # blends from the escape into a stop that starts now (point mass only)


def _escapes_braked(escape: Trajectory, t_now_s: float, a_mps2: float,
                    limits: PlannerLimits) -> list[Trajectory]:
    """The escape brought to rest within a_mps2, as the hand-overs back onto the interrupted plan
    start from it: where the escape's ramp ends (Flee.braking(smooth=True), C^4: a quadrotor cannot
    follow a step in acceleration, limits.smooth_handovers), and for a vehicle that can (a point
    mass) also from now, the escape blended over each of _SOFT_STOPS_S into the stop that starts
    now (Flee.braking(smooth=False)). Stopping now matters after a short escape: the ramp still
    runs ~0.4 s at up to a_F,max away from the path, and every hand-over back onto the interrupted
    plan then needed its largest shift (bench seed 13 switch 194: a 0.09-s escape cost 1.5 s of
    arrival). The short blend suits an escape caught early in its ramp, the longer one an escape
    further in (its acceleration is larger, and a short blend into the stop then exceeds a_F,max:
    seed 13 plan 274, 0.23 s into the ramp, has only the 0.8-s one flyable). Each is only a start:
    every hand-over from it is scored and checked like any other candidate (_flyable refuses one
    beyond v_F,max or a_F,max anywhere)."""
    out = [escape.braking(t_now_s, a_mps2, smooth=True)]  # type: ignore[attr-defined]
    if not limits.smooth_handovers:
        stop = escape.braking(t_now_s, a_mps2)  # type: ignore[attr-defined]
        out += [Blend(escape, stop, t_now_s, tb) for tb in _SOFT_STOPS_S]
    return out


def resume_from_escape(t_now_s: float, escape: Trajectory, interrupted: Plan, nominal: Trajectory,
                       leader_plan: Trajectory, limits: PlannerLimits) -> list[Plan]:
    """From a running escape, back onto the plan the e2 interrupted, shifted in time:
    Blend(escape braked, TimeWarp(that plan, shift)).

    An e2 on lost data (5.3: the data for t_k missing at t_k) brings no news of the leader; the
    plan it interrupted was on its way (often on time), and an escape of a few tenths of a second
    has taken the follower only a little way off it. Handing over onto it again, delayed by the
    time the escape cost, costs the arrival only that delay, where a return onto the nominal
    (re-timed to where the follower is) loses seconds per escape (bench seed 13 plan 98: five e2s,
    each return later than the last). The escape is braked first (_escapes_braked: smoothly where
    its ramp ends, C^4, and for a point mass also from now through a short blend): a blend out of
    an escape still at v_F,max adds the growing gap's rate to its speed. Every candidate is scored
    on the planner grid against the *present* leader plan like every family (clearance, v_F,max,
    a_F,max, the geofence), so a plan made for a leader plan that no longer holds loses; the
    caller's _flyable (certified limits between samples) and the return guard (d_best > s_bar +
    e_bar, t_free) decide as for any candidate, and _plan_key chooses (on time first)."""
    from .trajectory import Flee

    if not isinstance(escape, Flee):
        return []
    from .trajectory_jet import jet

    target = prune(interrupted.trajectory, t_now_s)
    out = []
    rows: dict[tuple, list[np.ndarray]] = {}  # the target's samples per grid and shift (both brakes')
    for esc in (e for frac in _RESUME_BRAKES
                for e in _escapes_braked(escape, t_now_s, frac * limits.a_max_mps2, limits)):
        fam = _Family(t_now_s, esc, nominal, leader_plan, limits, limits.grid_dt_s)
        for shift in _RESUME_SHIFTS_S:
            key = (fam.ts.tobytes(), float(shift))
            if key not in rows:  # p, v, a in one pass (jet: derivative's numbers, bit for bit)
                rows[key] = [x[None] for x in jet(target, fam.ts - shift, 2)]
            row = rows[key]
            tgt = [np.repeat(x, len(_RESUME_BLENDS_S), axis=0) for x in row]
            clear, ok, _ = fam.evaluate_targets(tgt, _RESUME_BLENDS_S)
            shifted = TimeWarp(target, float(shift), 0.0, t_now_s, 1.0, 1.0) if shift > 0 else target
            for i in np.nonzero(ok)[0][:_RESUME_TRIES]:
                T = float(_RESUME_BLENDS_S[i])
                rejoin = max(t_now_s + T, interrupted.rejoin_time_s + float(shift))
                out.append(Plan(Blend(esc, shifted, t_now_s, T), "evasive", rejoin, float(clear[i]),
                                interrupted.offset_m, T, True))
                if shift > 0:
                    out += _catch_ups(t_now_s, esc, target, float(shift), T, row, fam, interrupted, limits)
    return out


# Catch-up after the return (issue 13: make up the time the escape cost): the share of the
# return's shift won back, and the time the speed-up ramps in (s).
_CATCH_UP_FRACTIONS = (1.0, 0.5)
_CATCH_UP_ACCEL_S = 0.5
_CATCH_UP_SPEED = 0.97  # the fastest point of the speed-up, as a fraction of v_F,max


def _catch_ups(t_now_s: float, esc: Trajectory, target: Trajectory, shift_s: float, blend_s: float,
               row: list[np.ndarray], fam: _Family, interrupted: Plan, limits: PlannerLimits) -> list[Plan]:
    """Back onto the interrupted plan delayed by shift_s, then faster than it until some of the
    delay is won back: Blend(esc, TimeWarp(target, shift, -d, now + blend, a, c)), d a share of the
    shift (_CATCH_UP_FRACTIONS). The ramp starts once the hand-over is over (the follower meets
    the shifted plan as resume_from_escape's plain return does) and its plateau, the speed factor
    1 + d / c, keeps the plan's fastest point (row: its samples on fam's grid) at
    _CATCH_UP_SPEED v_F,max: c = d / (k - 1), k = that speed / the plan's; only catch-ups whose
    ramp is over by their arrival are offered (a plan already near v_F,max would win back a
    fraction of a second over a minute: seed 13 plan 142, c = 51 s). The path is the
    interrupted plan's; only its timing changes (sigma' >= 1, never backing up). Each is scored on
    the planner grid like every family (clearance against the present leader plan, v_F,max, the
    evasive budget, the geofence); _flyable and the return guard decide as for any candidate."""
    v_peak = float(np.max(np.linalg.norm(row[1][0], axis=-1)))
    k = _CATCH_UP_SPEED * limits.v_max_mps / max(v_peak, 1e-9)
    arrival = _arrival_s(target, np.inf) + shift_s  # the plain return's (the ramp must be over by then)
    if k <= 1.0 + 1e-3 or not np.isfinite(arrival):
        return []
    warps = []
    for f in _CATCH_UP_FRACTIONS:
        d = f * shift_s
        c = max(d / (k - 1.0), _CATCH_UP_ACCEL_S)
        if t_now_s + blend_s + _CATCH_UP_ACCEL_S + c <= arrival - d:
            warps.append(TimeWarp(target, shift_s, -d, t_now_s + blend_s, _CATCH_UP_ACCEL_S, float(c)))
    if not warps:
        return []
    tgt = [np.stack([w.derivative(fam.ts, j) for w in warps]) for j in range(3)]
    clear, ok, _ = fam.evaluate_targets(tgt, np.full(len(warps), blend_s))
    out = []
    for w, c1, ok1 in zip(warps, clear, ok, strict=True):
        if ok1:
            end = w.ramp_start_s + w.accel_s + w.cruise_s
            rejoin = max(end, interrupted.rejoin_time_s + w.total_delay_s)
            out.append(Plan(Blend(esc, w, t_now_s, blend_s), "evasive", rejoin, float(c1),
                            interrupted.offset_m, blend_s, True))
    return out
