"""Evasive (e1) and emergency (e2) trajectory planning for the follower.

The paper cites Schwung & Lunze (2019a) for the planner; this is our own,
documented in proofs/README.md ("Planner"):

* Evasive (e1): the nominal path plus a smooth sideways bump,
  w(t) = Blend(w_cur, w_nom + o * beta(t)), beta a C^4 rise / hold / fall around the
  conflict window, blended from the current plan with the 9th-order smoothstep so
  position to snap are continuous at the replanning instant. The offset o (direction
  and size) and the blend time are chosen by a vectorised search: the candidate with
  the best clearance (capped at s_bar + 2 e_bar + margin) against the communicated
  leader plan, then the smallest offset, within v_F,max and the evasive acceleration
  budget. The bump falls back to zero after the conflict, so the follower returns to
  its path and reaches its destination.
* Re-timing (e1 too, and the rejoin after an escape): the nominal path flown later or
  earlier, Blend(w_cur, w_nom(sigma(t))) with a C^4 time warp sigma (slow down, wait,
  speed up within v_F,max; after an escape also shifted in time so the hand-over meets
  the path where the follower is). Among plans with the full capped clearance the
  least arrival delay wins (proofs/README, "A pilot's other moves"); a plan on time with at
  least the clearance the rules install (s_bar + e_bar + margin) beats a late fully clear one
  (_plan_key's tiers, proofs/README 5, "Liveness IV").
* Geofence: every candidate leaving the ground + margin or the box is infeasible; an
  escape above a ground never descends (proofs/README 3.4).
* Emergency (e2): flee straight away from the prediction set's centre, ramping the
  velocity to v_F,max along that direction in the fixed time
  T = 2 v_F,max S'_max / a_F,max. The fixed ramp is what makes the worst-case closing
  distance a closed form (proofs: threshold lemma), whatever the initial velocity.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.polynomial import Polynomial
from numpy.polynomial.polynomial import polyval

from .plan_limits import breakpoints, within_limits
from .prediction import PredictionSet
from .trajectory import (
    _HERMITE,
    _S_COEF,
    _S_INT_COEF,
    SMOOTHSTEP_MAX_D1,
    Blend,
    Flee,
    OffsetBump,
    RampBlend,
    Rejoin,
    StraightWithStop,
    TimeWarp,
    Trajectory,
    hermite_basis,
    prune,
    smooth_ramp,
    smoothstep,
    smoothstep_integral,
    warp_compose,
)

__all__ = [
    "PlannerLimits", "Plan", "plan_evasive", "plan_emergency", "flee_ramp_time_s",
    "escape_closure_m", "escape_certified", "lookahead_end_s", "inside_geofence", "arrival_s",
    "on_time_deadline_s",
]

_DIRECTIONS = 16


@dataclass(frozen=True)
class PlannerLimits:
    v_max_mps: float
    a_max_mps2: float
    a_evasive_mps2: float
    clearance_required_m: float  # s_bar + 2 e_bar, the e1 criterion (6)
    margin_m: float
    grid_dt_s: float
    max_offset_m: float
    # Unused by the planner (kept for callers): the horizon ends the simulation, never the
    # look-ahead, which is lookahead_end_s() (proofs/README, "Planner": horizon independence).
    horizon_s: float = float("inf")
    lookahead_s: float = 8.0  # past the nominal arrival plus max_delay_s
    max_delay_s: float = 3.0  # the latest re-timing of the nominal the planner offers
    # Geofence: lowest allowed altitude (ground + margin; -inf: none) and an optional box.
    z_min_m: float = float("-inf")
    box_min_m: tuple[float, float, float] | None = None
    box_max_m: tuple[float, float, float] | None = None
    # (plan, t_now) -> can the vehicle fly it (rotor and tilt limits; model/vehicle.py)? None: yes
    flyable: Callable[[Plan, float], bool] | None = None
    # The vehicle cannot follow a step in acceleration (a quadrotor: its attitude would have
    # to jump): the escape-to-rest hand-over then stops only where the escape's ramp has
    # ended (Flee.braking smooth=True) instead of a 1 us blend (proofs/README section 12).
    smooth_handovers: bool = False
    # The least clearance the rules install an e1 plan with (s_bar + e_bar, plus the margin;
    # nan: unknown, the clearance-first choice alone). A plan on time (_on_time_s: by the
    # issue's deadline) that keeps it beats a fully clear late one (_plan_key; proofs/README 5,
    # "Liveness IV: on time before fully clear").
    clearance_least_m: float = float("nan")


@dataclass(frozen=True)
class Plan:
    trajectory: Trajectory
    kind: str  # "nominal" | "evasive" | "emergency"
    rejoin_time_s: float  # from this time on the plan equals the nominal path
    min_clearance_m: float  # against the leader plan it was made for
    offset_m: tuple[float, float, float]
    blend_s: float
    feasible: bool
    delay_s: float = 0.0  # arrival at the destination later than the nominal's (< 0: earlier)


def lookahead_end_s(t_now_s: float, nominal: Trajectory, limits: PlannerLimits) -> float:
    """End of the planner's (and the conflict test's) look-ahead from t_now.

    Independent of the simulation horizon: the nominal arrival plus the longest re-timing
    offered plus lookahead_s, and at least lookahead_s ahead of now (a follower that has
    arrived keeps watching). Same spec, two horizons: the same decisions up to the shorter.
    """
    arrival = float(getattr(nominal, "arrival_time_s", t_now_s))
    return max(arrival + limits.max_delay_s, t_now_s) + limits.lookahead_s


def inside_geofence(pos_m: np.ndarray, limits: PlannerLimits, tol_m: float = 1e-9) -> np.ndarray:
    """Per curve (pos_m shape (..., n, 3)): does it stay above z_min and inside the box?"""
    ok = np.all(pos_m[..., 2] >= limits.z_min_m - tol_m, axis=-1)
    if limits.box_min_m is not None:
        ok &= np.all(pos_m >= np.asarray(limits.box_min_m) - tol_m, axis=(-1, -2))
    if limits.box_max_m is not None:
        ok &= np.all(pos_m <= np.asarray(limits.box_max_m) + tol_m, axis=(-1, -2))
    return ok


def flee_ramp_time_s(v_max_mps: float, a_max_mps2: float) -> float:
    """Ramp time that turns any velocity of norm <= v_max into v_max * d within a_max."""
    return 2.0 * v_max_mps * SMOOTHSTEP_MAX_D1 / a_max_mps2


def escape_closure_m(v_leader_max_mps: float, v_follower_max_mps: float,
                     a_follower_max_mps2: float, u0_mps: float | None = None) -> float:
    """Worst-case loss of distance along the flee direction during the escape ramp: a
    certified upper bound (never below the true loss), not a rounded root.

    Along the flee direction d the follower's velocity is u0 + (V_F - u0) S(s) (u0 its
    speed along d when the escape starts; at worst -V_F, heading straight at the
    leader), the leader's at most V_L; the gap shrinks while that is below V_L, i.e.
    until S(s*) = (V_L - u0)/(V_F - u0). C = T [(V_L - u0) s* - (V_F - u0) Int_0^s* S],
    T the ramp time. For u0 = -V_F this is the number the threshold obligation
    derives symbolically (proofs/README section 3); C falls as u0 grows.

    s* is found by brentq, then bracketed in exact rational arithmetic (closure_root_bracket:
    S(lo) <= k <= S(hi), by exact bisection where the float guess is off), and the returned number is
    closure_upper_bound over that bracket (>= C for every s* in it: the loss is concave in s,
    proofs/escape_box.py decides that on symbols) rounded up to the next float.
    """
    from fractions import Fraction

    vl, vf = v_leader_max_mps, v_follower_max_mps
    u0 = -vf if u0_mps is None else float(np.clip(u0_mps, -vf, vf))
    if u0 >= vl:
        return 0.0
    T = flee_ramp_time_s(vf, a_follower_max_mps2)
    k = min((Fraction(vl) - Fraction(u0)) / (Fraction(vf) - Fraction(u0)), Fraction(1)) if vf > u0 \
        else Fraction(1)
    if k >= 1:
        lo = hi = Fraction(1)
    else:
        from scipy.optimize import brentq  # here: scipy.optimize costs ~0.4 s of the CLI's import

        guess = float(brentq(lambda x: float(smoothstep(np.array(x))) - float(k), 0, 1))
        lo, hi = closure_root_bracket(k, guess)
    bound = closure_upper_bound(Fraction(vl), Fraction(vf), Fraction(T), Fraction(u0), lo, hi,
                                _exact_smoothstep, _exact_smoothstep_integral)
    out = float(bound)
    return out if Fraction(out) >= bound else float(np.nextafter(out, np.inf))


def _exact_coefficients(poly: Polynomial) -> tuple:
    from fractions import Fraction

    return tuple(Fraction(float(c)) for c in poly.coef)  # (integers and halves: exact in binary)


_S_EXACT: list = []


def _exact_smoothstep(x):
    """The model's smoothstep polynomial (trajectory._S) in exact arithmetic on [0, 1]."""
    from .trajectory import _S

    if not _S_EXACT:
        _S_EXACT.extend([_exact_coefficients(_S), _exact_coefficients(_S.integ())])
    return _horner(_S_EXACT[0], x)


def _exact_smoothstep_integral(x):
    """Its integral from 0 (trajectory._S.integ()), exact."""
    _exact_smoothstep(0)
    return _horner(_S_EXACT[1], x)


def _horner(coef: tuple, x):
    """sum c_i x^i for an exact rational x = n/d, in integers (coefficients are halves)."""
    from fractions import Fraction

    x = Fraction(x)
    n, d, deg = x.numerator, x.denominator, len(coef) - 1
    num = sum(int(2 * c) * n**i * d ** (deg - i) for i, c in enumerate(coef) if c)
    return Fraction(num, 2 * d**deg)


def closure_root_bracket(k, guess: float):
    """(lo, hi), exact rationals in [0, 1] with S(lo) <= k <= S(hi) checked in exact
    arithmetic (S the model's smoothstep, increasing on [0, 1]: the root s* of S = k lies
    in it); widened around the float guess until the check passes, else by exact bisection
    from (0, 1) (S(0) = 0, S(1) = 1: a bracket for 0 <= k <= 1, kept by every step)."""
    from fractions import Fraction

    g = Fraction(round(guess * 2**44), 2**44)  # (a short dyadic: small exact numbers)
    for eta in (Fraction(1, 2**40), Fraction(1, 2**30), Fraction(1, 2**20)):
        lo, hi = max(g - eta, Fraction(0)), min(g + eta, Fraction(1))
        if _exact_smoothstep(lo) <= k <= _exact_smoothstep(hi):
            return lo, hi
    # the float guess is off (k within float rounding of 1, where S - 1 has a five-fold zero
    # and the float S is flat over ~1e-3): exact bisection from [0, 1]
    lo, hi = Fraction(0), Fraction(1)
    for _ in range(48):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if _exact_smoothstep(mid) <= k else (lo, mid)
    return lo, hi


def closure_upper_bound(vl, vf, ramp_s, u0, lo, hi, S, Sigma):
    """T [g(lo) + g'(lo) (hi - lo)], g(s) = (V_L - u0) s - (V_F - u0) Sigma(s): the tangent
    of the concave loss at lo carried to hi. For lo <= s* <= hi with S(lo) <= k it is >=
    T g(s*) = C(u0) (g' = (V_L - u0) - (V_F - u0) S >= 0 at lo; proofs/escape_box.py
    decides that inequality on symbols, with this very function evaluated on them)."""
    g_lo = (vl - u0) * lo - (vf - u0) * Sigma(lo)
    slope = (vl - u0) - (vf - u0) * S(lo)
    return ramp_s * (g_lo + slope * (hi - lo))


def escape_certified(projection_m: float, s_bar_m: float, radius_m: float, closure_m: float) -> bool:
    """The escape certificate of plan_emergency for a flee direction d: (p_F - c) . d =
    projection_m >= s_bar + r + C(u0) (c, r the set's centre and radius, C the ramp's
    closure plus the tracking error). The prover (proofs/induction.escape_lemma) evaluates
    this on symbols and checks it implies (p_F - p_L) . d - C >= s_bar for every leader in
    the set."""
    return projection_m >= s_bar_m + radius_m + closure_m


def plan_emergency(
    t_now_s: float,
    current: Trajectory,
    pset: PredictionSet,
    limits: PlannerLimits,
    *,
    s_bar_m: float,
    v_leader_max_mps: float,
    tracking_error_m: float = 0.0,
    leader_plan: Trajectory | None = None,
    nominal: Trajectory | None = None,
    start_state: tuple[np.ndarray, np.ndarray] | None = None,
    tracking_error_at: Callable[[float, float], float] | None = None,
    start_accel_mps2: np.ndarray | None = None,
    tracking_error_of: Callable[[Trajectory], float] | None = None,
    tracking_error_floor_m: float = 0.0,
    margins: list | None = None,
) -> Plan:
    """Flee at full speed in a direction that provably keeps s >= s_bar.

    For a flee direction d, (p_F - p_L) . d >= (p_F - c) . d - r - C(u0) while
    escaping (c, r the set's centre and radius now, C(u0) the closure of the ramp from
    the present speed u0 along d), so any d with (p_F - c) . d >= s_bar + r + C(u0)
    keeps s >= s_bar: such a plan is marked feasible (certified). Among certified
    directions we keep farthest from the communicated leader plan over the next 4 s, prefer
    one from which the follower could stop beside the leader's path (_stop_aside_clearance_m:
    sideways out of its path rather than ahead of it) and end near the nominal path. With
    none certified the plan is
    straight away from c and not feasible: the caller decides (a first e2 from
    dist >= s_bar + e_bar always has a certified direction, proofs/README section 3).

    start_state = (position, velocity) measured on the vehicle (a quadrotor): the escape
    starts there, not on the plan, so the certificate projects where the vehicle is and
    the tracking error it adds covers only the escape's own transient (proofs/README 12).
    The measured speed is capped at v_F,max (the ramp's closure assumes |v0| <= v_F,max).
    tracking_error_at(|a0|, |j0|): the tracking error for an escape that starts while the
    vehicle accelerates at a0 (the larger of start_accel_mps2, measured, and the plan's) with
    the plan's jerk j0; it replaces tracking_error_m, which is its worst case (the escape
    starts at zero acceleration: a quadrotor lags it).
    tracking_error_of(escape): the tracking error of that very escape flown from the vehicle's
    true state (a quadrotor in the simulator: its calm flight integrated, plus the disturbance
    and leader parts; never below tracking_error_floor_m). Asked only for a direction the
    state's table figure does not certify but the floor would: it replaces the table figure
    where smaller (both are bounds; proofs/README 12, "the escape's own flight").
    margins: if a list, one row per candidate direction is appended (a diagnostic, the
    certificate's own numbers: bench/escape_margins.py): angle, direction, projection, ramp
    closure C(u0), the table's eps, the own flight's eps (nan where not flown), and the margin
    projection - (s_bar + r + C + eps) with the eps the certificate used.
    """
    if start_state is None:
        p0 = current.position(t_now_s)
        v0 = current.velocity(t_now_s)
    else:
        p0 = np.asarray(start_state[0], dtype=float).copy()
        v0 = np.asarray(start_state[1], dtype=float).copy()
        speed = float(np.linalg.norm(v0))
        if speed > limits.v_max_mps:
            v0 *= limits.v_max_mps / speed
    c = np.asarray(pset.centre_m, dtype=float)
    radius = pset.certificate_radius_m(p0, t_now_s)  # the set's support about c, any direction
    offset = p0 - c  # the certificate projects this, never the fallback heading below
    d = p0 - pset.nearest_centre_m(p0, t_now_s)  # the cone's axis (c itself for a ball)
    dist = float(np.linalg.norm(d))
    if dist < 1e-9:  # on top of the centre: keep the current heading, else +x
        d = v0 if np.linalg.norm(v0) > 1e-9 else np.array([1.0, 0.0, 0.0])
        dist = float(np.linalg.norm(d))
    radial = d / dist
    ramp = flee_ramp_time_s(limits.v_max_mps, limits.a_max_mps2)
    if tracking_error_at is not None:
        a0 = float(np.linalg.norm(current.acceleration(t_now_s)))
        if start_accel_mps2 is not None:
            a0 = max(a0, float(np.linalg.norm(start_accel_mps2)))
        j0 = float(np.linalg.norm(current.derivative(t_now_s, 3)))
        tracking_error_m = float(tracking_error_at(a0, j0))
    ts = t_now_s + np.linspace(0.0, 4.0, 41)
    lead = leader_plan.position(ts) if leader_plan is not None else None
    best, best_score, certified = _allowed_direction(radial, v0, limits), -np.inf, False
    for th, cand in _escape_directions(radial, v0, limits):
        ramp_loss = escape_closure_m(v_leader_max_mps, limits.v_max_mps, limits.a_max_mps2, float(v0 @ cand))
        proj = float(offset @ cand)
        if pset.directional_support:  # the set's support along cand (a ball: the same r)
            radius = pset.certificate_radius_m(p0, t_now_s, cand)
        eps_used, own = tracking_error_m, np.nan
        ok = escape_certified(proj, s_bar_m, radius, ramp_loss + tracking_error_m)
        if not ok and tracking_error_of is not None and escape_certified(proj, s_bar_m, radius,
                                                                        ramp_loss + tracking_error_floor_m):
            own = max(float(tracking_error_of(Flee(p0, v0, limits.v_max_mps * cand, t_now_s, ramp))),
                      tracking_error_floor_m)
            eps_used = min(own, tracking_error_m)
            ok = escape_certified(proj, s_bar_m, radius, ramp_loss + eps_used)
        if margins is not None:
            margins.append((th, cand.copy(), proj, ramp_loss, tracking_error_m, own,
                            proj - (s_bar_m + radius + ramp_loss + eps_used)))
        if not ok:
            continue
        score = -1e-3 * abs(th)
        if limits.box_min_m is not None or limits.box_max_m is not None:
            # a box cannot hold an escape for ever (proofs/geofence.py): prefer the
            # directions that stay inside it longest
            pos = Flee(p0, v0, limits.v_max_mps * cand, t_now_s, ramp).position(ts)
            inside = np.array([bool(inside_geofence(pos[: k + 1], limits)) for k in range(len(ts))])
            score -= 10.0 * float(np.mean(~inside))
        if lead is not None:
            flee = Flee(p0, v0, limits.v_max_mps * cand, t_now_s, ramp)
            pos = flee.position(ts)
            clear = float(np.min(np.linalg.norm(pos - lead, axis=1)))
            score += min(clear, limits.clearance_required_m + limits.margin_m)
            score += _stop_aside_clearance_m(flee, leader_plan, t_now_s, limits)
            if nominal is not None:
                score -= _NOMINAL_WEIGHT * float(np.linalg.norm(pos[-1] - nominal.position(ts[-1])))
        if score > best_score:
            best, best_score, certified = cand, score, True
    if certified and not escape_keeps_floor(float(p0[2]), float(v0[2]), ramp, limits):
        certified = False  # (a re-aim: the running escape goes on, rules.a_replan_emergency)
    traj = Flee(p0_m=p0, v0_mps=v0, v1_mps=limits.v_max_mps * best, t0_s=t_now_s, ramp_s=ramp)
    return Plan(traj, "emergency", np.inf, np.nan, (0.0, 0.0, 0.0), 0.0, certified)


def escape_keeps_floor(z0_m, vz0_mps, ramp_s, limits: PlannerLimits):
    """Can a flee (d_z >= 0) from height z0 and vertical speed vz0 not sink below the ground +
    margin? Its vertical speed is vz0 (1 - S) + V_F d_z S >= vz0 (1 - S), so it sinks by at
    most max(0, -vz0) T (s - Sigma(s)) <= max(0, -vz0) T / 2; the ground + margin is the
    planner's floor (limits.z_min_m) minus the dip V_F T / 2 it keeps for a first e2.
    A first e2 from a plan (z0 >= the floor, |vz0| <= V_F) always passes; a chain of re-aims
    each restarting the ramp while still sinking did not (it sank 2.4 m below the floor at
    one re-aim per 0.06 s): such a re-aim is refused (proofs/geofence.py, README 3.4)."""
    floor = limits.z_min_m - limits.v_max_mps * ramp_s / 2
    try:
        sinking = max(0.0, -vz0_mps)
    except TypeError:  # (sympy symbols: the prover reads this very test on them)
        import sympy

        sinking = sympy.Max(0, -vz0_mps)
    return z0_m - sinking * ramp_s / 2 >= floor - 1e-9


# when the escape could stop (seconds after its ramp) and the window the stopped follower is judged over
_STOP_AFTER_RAMP_S = (0.0, 0.5, 1.0, 2.0)
_STOP_WINDOW_S = 8.0
# metres from the nominal path (at the 4-s point) against metres of clearance, one for one: at
# 0.05 the stop-aside term above would send paper-1's point mass away from its destination
# (west instead of east of the leader's path) and it lost its rejoin
_NOMINAL_WEIGHT = 1.0


def _stop_aside_clearance_m(flee: Flee, leader_plan: Trajectory, t_now_s: float,
                            limits: PlannerLimits) -> float:
    """How well an escape direction lets the follower get out of the leader's way: the best,
    over a few stop times after the ramp, of the closest approach of the communicated leader
    plan to the escape brought to rest there (Flee.braking, smooth), over 8 s, capped at the
    e1 clearance s_bar + 2 e_bar + margin.

    Only a score among certified directions (the certificate alone decides safety). The
    4-s clearance above is nearly the same for every direction of the cone (its minimum is
    at the start), so without this term the choice fell to the angle and the nominal terms
    and fled along the leader's new path, ahead of it: no return plan ever cleared the
    leader again (paper-1-quad, proofs/README 12). A direction from which the follower can
    stop beside the leader's path lets the leader pass, and the e1 return can follow."""
    cap = limits.clearance_required_m + limits.margin_m
    ts = t_now_s + np.linspace(0.0, _STOP_WINDOW_S, 81)
    lead = leader_plan.position(ts)
    # flee.braking(t_stop, a_max, smooth=True) in closed form for all stop times at once: the
    # running escape minus the stop ramp R S_int((t - t_stop)/R) v1 (Flee._derivative's stop term)
    v1 = np.asarray(flee.v1_mps, dtype=float)
    R = max(float(np.linalg.norm(v1)) * SMOOTHSTEP_MAX_D1 / limits.a_max_mps2, 1e-3)
    pos = flee.position(ts)
    best = 0.0
    for wait in _STOP_AFTER_RAMP_S:
        q = (ts - (t_now_s + flee.ramp_s + wait)) / R
        stop = pos - np.outer(R * smoothstep_integral(q), v1)
        best = max(best, float(np.min(np.linalg.norm(stop - lead, axis=1))))
        if best >= cap:
            break
    return min(best, cap)


def _allowed_direction(d: np.ndarray, v0: np.ndarray, limits: PlannerLimits) -> np.ndarray:
    """d restricted to the geofence's directions, unit length: d_z >= 0 above a ground (a
    flee never ends by itself, so a descending one reaches any ground); any d without one."""
    d = np.asarray(d, dtype=float).copy()
    if np.isfinite(limits.z_min_m):
        d[2] = max(d[2], 0.0)
    n = float(np.linalg.norm(d))
    if n < 1e-9:  # straight below the set's centre: the current heading, else +x
        h = np.array([v0[0], v0[1], 0.0])
        return h / np.linalg.norm(h) if np.linalg.norm(h) > 1e-9 else np.array([1.0, 0.0, 0.0])
    return d / n


def _escape_directions(radial: np.ndarray, v0: np.ndarray, limits: PlannerLimits):
    """(angle, unit direction) candidates: the radial turned about the vertical by up to
    +-90 deg, restricted to the geofence's directions, and above a ground also tilted up
    (a leader below the follower is escaped upwards)."""
    base = _allowed_direction(radial, v0, limits)
    for th in np.linspace(-np.pi / 2, np.pi / 2, 25):
        cth, sth = np.cos(th), np.sin(th)
        cand = np.array([cth * base[0] - sth * base[1], sth * base[0] + cth * base[1], base[2]])
        yield float(th), _allowed_direction(cand, v0, limits)
    if np.isfinite(limits.z_min_m):
        h = np.hypot(base[0], base[1])
        for elev in np.radians([20.0, 45.0, 70.0, 90.0]):
            horiz = base[:2] / h if h > 1e-9 else np.zeros(2)
            cand = np.array([np.cos(elev) * horiz[0], np.cos(elev) * horiz[1], np.sin(elev)])
            yield float(elev), _allowed_direction(cand, v0, limits)


def _unit(angles: np.ndarray) -> np.ndarray:
    """Unit offset directions in the horizontal plane (constant flight height)."""
    return np.stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)], axis=-1)


_KERNELS: list = []  # model/planner_kernels, loaded at the first plan (importing numba costs ~0.4 s)


def _planner_kernels():
    """model/planner_kernels if its compiled scoring is to run, else None (the numpy path)."""
    if not _KERNELS:
        from . import planner_kernels

        _KERNELS.append(planner_kernels)
    return _KERNELS[0] if _KERNELS[0].active() else None


def _geofence_bounds(limits: PlannerLimits, tol_m: float = 1e-9) -> tuple[np.ndarray, np.ndarray]:
    """Per axis, the lowest and highest position inside_geofence accepts (its tolerance included)."""
    lo = np.array([-np.inf, -np.inf, limits.z_min_m - tol_m])
    hi = np.full(3, np.inf)
    if limits.box_min_m is not None:
        lo = np.maximum(lo, np.asarray(limits.box_min_m) - tol_m)
    if limits.box_max_m is not None:
        hi = np.asarray(limits.box_max_m) + tol_m
    return lo.astype(float), np.asarray(hi, dtype=float)


_GRID_CACHE: dict[tuple, tuple] = {}  # the last few families' samples (plan_evasive builds several alike)
_GRID_CACHE_SIZE = 8


_IMMUTABLE: dict[int, tuple[Trajectory, bool]] = {}  # id -> (curve, answer): the answer cannot change
_IMMUTABLE_SIZE = 256


def _immutable(traj: Trajectory) -> bool:
    """A frozen dataclass curve all of whose curve fields are too: its samples cannot change
    (a Piecewise grows in place, so a curve holding one is not cached). Remembered per curve
    (held, so an id is never reused): a frozen curve's fields never change, nor the answer."""
    hit = _IMMUTABLE.get(id(traj))
    if hit is not None and hit[0] is traj:
        return hit[1]
    if not dataclasses.is_dataclass(traj) or not type(traj).__dataclass_params__.frozen:  # type: ignore
        return False
    ok = all(_immutable(v) for f in dataclasses.fields(traj)
             if isinstance(v := getattr(traj, f.name), Trajectory))
    if len(_IMMUTABLE) >= _IMMUTABLE_SIZE:
        _IMMUTABLE.pop(next(iter(_IMMUTABLE)))
    _IMMUTABLE[id(traj)] = (traj, ok)
    return ok


_CURVE_CACHE: dict[tuple, tuple] = {}  # one curve's samples on one grid (families share a current plan)
_CURVE_CACHE_SIZE = 24


def _curve_samples(traj: Trajectory, ts: np.ndarray, grid: tuple, kmax: int) -> list[np.ndarray]:
    """[p, .., p^(kmax)] of traj at ts = linspace(*grid), kmax <= 2: the numbers of
    traj.derivative(ts, k) (trajectory_jet.jet, each node evaluated once for all orders: equal
    bit for bit, tests/test_flatness_fast.py), cached while traj is immutable (held with it, so
    an id is never reused) and handed out read-only. The families of one plan_evasive share the
    current plan on several grids' worth of bases, so it is evaluated once per grid, not once
    per family."""
    key = (*grid, id(traj), kmax)
    hit = _CURVE_CACHE.get(key)
    if hit is not None and hit[0] is traj:
        return hit[1]
    from .trajectory_jet import jet

    out = jet(traj, ts, kmax) if kmax else [traj.derivative(ts, 0)]
    if _immutable(traj):
        for a in out:
            a.flags.writeable = False
        if len(_CURVE_CACHE) >= _CURVE_CACHE_SIZE:
            _CURVE_CACHE.pop(next(iter(_CURVE_CACHE)))
        _CURVE_CACHE[key] = (traj, out)
    return out


def _grid_samples(t_now: float, t_end: float, n: int, current: Trajectory, nominal: Trajectory,
                  leader_plan: Trajectory) -> tuple:
    """(ts, current's p/v/a, nominal's p/v/a, their gaps, the leader's positions) on the grid.

    plan_evasive builds the same coarse and fine families several times (the bump search and
    the re-timing search from one state, the limits differing only in the evasive acceleration);
    the samples depend only on the grid and the three curves, so they are computed once per
    (grid, curves) while those are immutable, held with the curves (so an id is never reused)
    and handed out read-only. The same numbers: the same calls on the same arrays."""
    objs = (current, nominal, leader_plan)
    key = (t_now, t_end, n, *map(id, objs))
    hit = _GRID_CACHE.get(key)
    if hit is not None and all(a is b for a, b in zip(hit[0], objs, strict=True)):
        return hit[1]
    ts = np.linspace(t_now, t_end, n)
    grid = (t_now, t_end, n)
    cur = _curve_samples(current, ts, grid, 2)
    nom = _curve_samples(nominal, ts, grid, 2)
    delta = [nom[k] - cur[k] for k in range(3)]
    lead = _curve_samples(leader_plan, ts, grid, 0)[0]
    out = (ts, cur, nom, delta, lead)
    if all(_immutable(o) for o in objs):
        for a in (ts, lead, *cur, *nom, *delta):
            a.flags.writeable = False
        if len(_GRID_CACHE) >= _GRID_CACHE_SIZE:
            _GRID_CACHE.pop(next(iter(_GRID_CACHE)))
        _GRID_CACHE[key] = (objs, out)
    return out


def _distinct_rows(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(distinct rows, each row's index into them) of a (K, m) float array, for the compiled
    paths: np.unique(rows, axis=0, return_inverse=True) without its sort of a structured dtype
    (~0.7 ms a call). Rows are grouped by their bits, so each row's representative is the row
    itself bit for bit (np.unique would merge 0.0 and -0.0); the distinct rows come in another
    order than np.unique's, which no caller depends on (each indexes by the inverse)."""
    r = np.ascontiguousarray(rows, dtype=float)
    bits = r.view(np.int64)
    order = np.lexsort(bits.T[::-1])
    srt = bits[order]
    new = np.ones(len(srt), dtype=bool)
    new[1:] = np.any(srt[1:] != srt[:-1], axis=1)
    inv = np.empty(len(srt), dtype=np.int64)
    inv[order] = np.cumsum(new) - 1
    return r[order[new]], inv


class _WarpTargets(Sequence):
    """What warp_targets returns on the compiled path: a sequence of the three (K, n, 3) arrays
    (position, velocity, acceleration; made on first indexing), held as the distinct
    re-timings' arrays and each row's index into them, which evaluate_targets scores directly
    (rows that differ only by their blend share one target)."""

    def __init__(self, unique: list[np.ndarray], inv: np.ndarray) -> None:
        self.unique, self.inv = unique, inv
        self._full: list[np.ndarray] | None = None

    def __len__(self) -> int:
        return 3

    def __getitem__(self, k):  # type: ignore[override]
        if self._full is None:
            self._full = [x[self.inv] for x in self.unique]
        return self._full[k]


class _OffsetTargets(Sequence):
    """The compiled path's targets base + beta o of many offsets (_plan_arrive_aside): a
    sequence of the three (K, n, 3) arrays (made on first indexing, by the numpy path's
    expression), held as the base's samples, beta once per distinct timing with each row's
    index into it, and the offsets, which evaluate_targets scores directly."""

    def __init__(self, base: list[np.ndarray], beta: np.ndarray, inv: np.ndarray, offs: np.ndarray) -> None:
        self.base = np.ascontiguousarray(np.stack(base), dtype=float)
        self.beta, self.inv = np.ascontiguousarray(beta, dtype=float), inv.astype(np.int64)
        self.offs = np.ascontiguousarray(offs, dtype=float).reshape(-1, 3)
        self._full: list[np.ndarray] | None = None

    def __len__(self) -> int:
        return 3

    def __getitem__(self, k):  # type: ignore[override]
        if self._full is None:
            self._full = [self.base[j][None] + self.beta[j][self.inv][:, :, None] * self.offs[:, None, :]
                          for j in range(3)]
        return self._full[k]


class _Family:
    """Vectorised evaluation of evasive candidates Blend(w_cur, w_nom + o * beta).

    A candidate is (offset vector o, accel time, cruise time); beta rises before the
    conflict window of the nominal path against the leader plan and falls after it.
    """

    def __init__(self, t_now: float, current: Trajectory, nominal: Trajectory,
                 leader_plan: Trajectory, limits: PlannerLimits, dt_s: float) -> None:
        t_end = max(lookahead_end_s(t_now, nominal, limits), t_now + 1.0)
        self.nominal = nominal
        n = max(int(np.ceil((t_end - t_now) / dt_s)) + 1, 3)
        self.t_now, self.limits = t_now, limits
        self.ts, self.cur, nom, self.delta, self.lead = _grid_samples(t_now, t_end, n, current, nominal,
                                                                      leader_plan)
        self.nom = nom  # the nominal's p, v, a on the grid (read-only where cached)
        self.req = limits.clearance_required_m + limits.margin_m
        conflict = np.nonzero(np.linalg.norm(nom[0] - self.lead, axis=1) < self.req)[0]
        self.has_conflict = bool(conflict.size)
        self.t_a = self.ts[conflict[0]] if conflict.size else t_now
        self.t_b = self.ts[conflict[-1]] if conflict.size else t_now
        a_cur = float(np.max(np.linalg.norm(self.cur[2], axis=1)))
        self.a_allow = max(limits.a_evasive_mps2, a_cur)
        self._kern = _planner_kernels()
        if self._kern is not None:  # the compiled scoring's inputs, contiguous
            self._cur_arr = np.ascontiguousarray(np.stack(self.cur))
            self._delta_arr = np.ascontiguousarray(np.stack(self.delta))
            self.lead = np.ascontiguousarray(self.lead, dtype=float)

    def _bounds(self) -> tuple[np.ndarray, np.ndarray, float, float]:
        """(lo, hi, v limit, a limit) as _score and inside_geofence compare them: the same
        thresholds, so a sample inside one is inside the other (pos >= max(a, b) is
        pos >= a and pos >= b)."""
        return _geofence_bounds(self.limits) + (self.limits.v_max_mps * (1 + 1e-9),
                                                self.a_allow * (1 + 1e-9))

    @staticmethod
    def _outputs(k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return np.empty(k), np.empty(k, dtype=bool), np.empty(k)

    def timing(self, accel: np.ndarray, cruise: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        move = accel + cruise
        rise_start = np.maximum(self.t_now, self.t_a - move)
        fall_start = np.maximum(self.t_b, rise_start + move)
        return rise_start, fall_start

    @staticmethod
    def blend_time(accel: np.ndarray, cruise: np.ndarray) -> np.ndarray:
        return np.clip(accel + cruise, 0.5, 2.0)

    def evaluate(self, offsets: np.ndarray, accel: np.ndarray, cruise: np.ndarray,
                 blends: np.ndarray | None = None, pick_req: float | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(min clearance, feasible, peak accel) for K candidates. pick_req: only _pick(.., pick_req)'s
        choice is used, so the compiled path may drop candidates that cannot be it (_pruned)."""
        if self._kern is not None:
            return self._evaluate_compiled(offsets, accel, cruise, blends, self._kern, pick_req)
        ts = self.ts[None, :]
        # beta depends only on the timing and the blend only on its duration: evaluate
        # them once per distinct value and index, not once per candidate.
        timing, t_inv = np.unique(np.stack([accel, cruise], axis=1), axis=0, return_inverse=True)
        t_inv = t_inv.ravel()
        ua, uc = timing[:, 0], timing[:, 1]
        r0, f0 = self.timing(ua, uc)
        A, C = ua[:, None], uc[:, None]
        beta = [(smooth_ramp(ts, r0[:, None], A, C, k) - smooth_ramp(ts, f0[:, None], A, C, k))[t_inv]
                for k in range(3)]
        bl = self.blend_time(accel, cruise) if blends is None else blends
        ub, b_inv = np.unique(bl, return_inverse=True)
        B = ub[:, None]
        sb = [(smoothstep((ts - self.t_now) / B, k) / B**k)[b_inv.ravel()][:, :, None] for k in range(3)]
        o = offsets[:, None, :]
        g = [self.delta[k][None] + beta[k][:, :, None] * o for k in range(3)]
        return self._score(sb, g)

    def _evaluate_compiled(self, offsets: np.ndarray, accel: np.ndarray, cruise: np.ndarray,
                           blends: np.ndarray | None, kern, pick_req: float | None = None
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """evaluate's numbers by model/planner_kernels.score_bumps: beta per distinct timing
        and the blend weight per distinct blend go in as factors, no (K, n, 3) array is made."""
        ts = self.ts[None, :]
        timing, t_inv = _distinct_rows(np.stack([accel, cruise], axis=1))
        ua, uc = timing[:, 0], timing[:, 1]
        r0, f0 = self.timing(ua, uc)
        A, C = ua[:, None], uc[:, None]
        beta = np.stack([smooth_ramp(ts, r0[:, None], A, C, k) - smooth_ramp(ts, f0[:, None], A, C, k)
                         for k in range(3)])
        bl = self.blend_time(accel, cruise) if blends is None else blends
        ub, b_inv = np.unique(bl, return_inverse=True)
        B = ub[:, None]
        sb = np.stack([smoothstep((ts - self.t_now) / B, k) / B**k for k in range(3)])
        offs = np.ascontiguousarray(offsets, dtype=float).reshape(-1, 3)
        out = self._outputs(len(offs))
        t_inv, b_inv = t_inv.ravel().astype(np.int64), b_inv.ravel().astype(np.int64)
        if pick_req is not None:
            return _pruned(lambda perm, res: kern.score_bumps(
                self._cur_arr, self._delta_arr, self.lead, beta, t_inv[perm], sb, b_inv[perm],
                np.ascontiguousarray(offs[perm]), *self._bounds(), *res, float(pick_req)), _score_order(offs))
        kern.score_bumps(self._cur_arr, self._delta_arr, self.lead, beta, t_inv, sb, b_inv, offs,
                         *self._bounds(), *out, np.nan)  # (pick_req always passed: one compile)
        return out

    def _score(self, sb: list[np.ndarray], g: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(min clearance, feasible, peak accel) of cur + S(t) g(t) (a hand-over weight S and
        the gap g to the target, with their first two derivatives): the blend's product rule."""
        pos = self.cur[0] + sb[0] * g[0]
        clear = np.min(np.linalg.norm(pos - self.lead, axis=-1), axis=-1)
        vel = self.cur[1] + sb[1] * g[0] + sb[0] * g[1]
        acc = self.cur[2] + sb[2] * g[0] + 2.0 * sb[1] * g[1] + sb[0] * g[2]
        vmax = np.max(np.linalg.norm(vel, axis=-1), axis=-1)
        amax = np.max(np.linalg.norm(acc, axis=-1), axis=-1)
        ok = (vmax <= self.limits.v_max_mps * (1 + 1e-9)) & (amax <= self.a_allow * (1 + 1e-9))
        ok &= inside_geofence(pos, self.limits)
        return clear, ok, amax

    def warp_targets(self, shift: np.ndarray, delay: np.ndarray, start: np.ndarray,
                     accel: np.ndarray, cruise: np.ndarray) -> list[np.ndarray]:
        """Position, velocity, acceleration (K, n, 3) of K re-timed nominals (TimeWarp)."""
        if self._kern is not None and len(shift):
            return self._warp_targets_compiled(shift, delay, start, accel, cruise)
        ts = self.ts[None, :]
        ramp = [smooth_ramp(ts, start[:, None], accel[:, None], cruise[:, None], k) for k in range(3)]
        sig = [ts - shift[:, None] - delay[:, None] * ramp[0], 1.0 - delay[:, None] * ramp[1],
               -delay[:, None] * ramp[2]]
        flat = sig[0].ravel()
        base = [self.nominal.derivative(flat, k).reshape(*sig[0].shape, 3) for k in range(3)]
        return [warp_compose(base, sig, k) for k in range(3)]

    def _warp_targets_compiled(self, shift: np.ndarray, delay: np.ndarray, start: np.ndarray,
                               accel: np.ndarray, cruise: np.ndarray) -> list[np.ndarray]:
        """warp_targets's numbers with less work: every formula is elementwise, so a re-timing
        repeated in the rows (the same warp under several blends) is evaluated once and its
        ramp once per distinct (start, accel, cruise); a straight nominal (most re-timings) is
        evaluated and composed by a compiled loop (planner_kernels.straight_warp_rows_into)."""
        rows = np.stack([shift, delay, start, accel, cruise], axis=1).astype(float)
        uniq, inv = _distinct_rows(rows)
        timing, t_inv = _distinct_rows(uniq[:, 2:])
        sh, dl = uniq[:, 0], uniq[:, 1]
        ts = self.ts[None, :]
        ramp_u = [smooth_ramp(ts, timing[:, :1], timing[:, 1:2], timing[:, 2:3], k) for k in range(3)]
        if type(self.nominal) is StraightWithStop and self._kern.straight_warp_current():
            # sigma formed inside the loop from the ramps per distinct timing (the numpy
            # expressions' operations, planner_kernels.straight_warp_rows_into): no (K, n) sigma
            sw = self.nominal
            out = [np.empty((len(sh), len(self.ts), 3)) for _ in range(3)]
            self._kern.straight_warp_rows_into(
                np.ascontiguousarray(self.ts, dtype=float), np.ascontiguousarray(sh),
                np.ascontiguousarray(dl),
                np.ascontiguousarray(np.stack(ramp_u)), t_inv.ravel().astype(np.int64),
                np.asarray(sw.start_m, dtype=float), np.asarray(sw._dir, dtype=float),  # type: ignore[attr-defined]
                float(sw.speed_mps), float(sw.t0_s), float(sw._t_brake), float(sw._brake_s),  # type: ignore[attr-defined]
                float(sw._dist), _S_INT_COEF, _S_COEF[0], _S_COEF[1], *out)  # type: ignore[attr-defined]
        else:  # the base's p, v, a in one pass (trajectory_jet.jet: derivative's numbers, bit for bit)
            from .trajectory_jet import jet

            ramp = [r[t_inv.ravel()] for r in ramp_u]
            sig = [ts - sh[:, None] - dl[:, None] * ramp[0], 1.0 - dl[:, None] * ramp[1],
                   -dl[:, None] * ramp[2]]
            flat = sig[0].ravel()
            base = [x.reshape(*sig[0].shape, 3) for x in jet(self.nominal, flat, 2)]
            out = [warp_compose(base, sig, k) for k in range(3)]
        return _WarpTargets(out, inv.ravel().astype(np.int64))  # type: ignore[return-value]

    def evaluate_targets(self, tgt: list[np.ndarray], blends: np.ndarray,
                         ramp: np.ndarray | None = None, pick_req: float | None = None
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(min clearance, feasible, peak accel) of Blend(current, target_k, now, blend_k), or
        of RampBlend(current, target_k, now, _RAMP_ACCEL_S, blend_k - _RAMP_ACCEL_S) where
        ramp_k is true. pick_req: as evaluate's (used for offset targets, _plan_arrive_aside)."""
        ts = self.ts[None, :]
        kind = np.zeros(len(blends)) if ramp is None else ramp.astype(float)
        pairs = np.stack([blends, kind], axis=1)
        ub, b_inv = (_distinct_rows(pairs) if self._kern is not None
                     else np.unique(pairs, axis=0, return_inverse=True))
        b_inv = b_inv.ravel()
        B, R = ub[:, :1], ub[:, 1:] > 0
        A = np.full_like(B, _RAMP_ACCEL_S)
        sbu = np.stack([_blend_weights(ts, self.t_now, A, B, R, k) for k in range(3)])
        if self._kern is not None:  # the same numbers without the (K, n, 3) gaps and sums
            out = self._outputs(len(blends))
            if isinstance(tgt, _OffsetTargets):  # base + beta o from its factors
                b_inv = b_inv.astype(np.int64)
                if pick_req is not None:
                    return _pruned(lambda perm, res: self._kern.score_offset_targets(
                        self._cur_arr, self.lead, tgt.base, tgt.beta, tgt.inv[perm],
                        np.ascontiguousarray(tgt.offs[perm]), sbu, b_inv[perm], *self._bounds(), *res,
                        float(pick_req)), _score_order(tgt.offs))
                self._kern.score_offset_targets(self._cur_arr, self.lead, tgt.base, tgt.beta, tgt.inv,
                                                tgt.offs, sbu, b_inv, *self._bounds(), *out, np.nan)
                return out
            if isinstance(tgt, _WarpTargets):  # the distinct re-timings, each row's index
                tg, rows = tgt.unique, tgt.inv
            else:
                tg = [np.ascontiguousarray(x, dtype=float) for x in tgt]
                rows = np.arange(len(blends), dtype=np.int64)
            self._kern.score_targets(self._cur_arr, self.lead, *tg, rows, sbu, b_inv.astype(np.int64),
                                     *self._bounds(), *out)
            return out
        sb = [sbu[k][b_inv][:, :, None] for k in range(3)]
        g = [tgt[k] - self.cur[k][None] for k in range(3)]
        return self._score(sb, g)


def _score_order(offs: np.ndarray) -> np.ndarray:
    """The order _pruned scores candidates in: the largest offset first (a wide step aside is the
    likeliest to keep the full clearance, whose cap then drops every candidate that dips below it)."""
    return np.argsort(-np.linalg.norm(offs, axis=1), kind="stable")


def _pruned(score: Callable[[np.ndarray, tuple], None], perm: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(clear, ok, amax) of a kernel run with pruning (planner_kernels.score_bumps's pick_req) on the
    candidates in the order perm, handed back in their own order: a dropped candidate has ok False,
    clear -inf (it was provably not _pick's choice, and with a feasible candidate kept _pick's mask
    is the feasible ones, so its choice is the unpruned one's: proofs/README 14, "Pruned scoring")."""
    k = len(perm)
    res = (np.empty(k), np.empty(k, dtype=bool), np.empty(k))
    score(perm, res)
    out = (np.empty(k), np.empty(k, dtype=bool), np.empty(k))
    for a, b in zip(out, res, strict=True):
        a[perm] = b
    return out


def _blend_weights(ts: np.ndarray, t_now: float, A: np.ndarray, B: np.ndarray, R: np.ndarray,
                   k: int) -> np.ndarray:
    """k-th derivative of each distinct hand-over's weight on the grid (B its duration, R: a
    RampBlend with accel A, else a Blend): np.where(R, ramp, smoothstep) with the branch no row
    takes left out (every formula is elementwise, so the rows taken are the same numbers; the
    planner's hand-overs are mostly of one kind per call: proofs/README 14)."""
    if not R.any():
        return np.broadcast_to(smoothstep((ts - t_now) / B, k) / B**k, (B.shape[0], ts.shape[-1]))
    if R.all():
        return np.broadcast_to(smooth_ramp(ts, t_now, A, np.maximum(B - A, 1e-3), k),
                               (B.shape[0], ts.shape[-1]))
    return np.where(R, smooth_ramp(ts, t_now, A, np.maximum(B - A, 1e-3), k),
                    smoothstep((ts - t_now) / B, k) / B**k)


_TIMINGS = np.array([(0.3, 0.5), (0.5, 1.0), (0.5, 2.0), (1.0, 1.0), (1.0, 3.0)])


def _pick(clear: np.ndarray, ok: np.ndarray, effort: np.ndarray, req: float) -> int:
    mask = ok if ok.any() else np.ones_like(ok)
    primary = np.where(mask, np.minimum(clear, req), -np.inf)
    choose = mask & (primary >= primary.max() - 1e-3)
    return int(np.argmin(np.where(choose, effort, np.inf)))


def _bump_delay_s(fam: _Family, accel: np.ndarray, cruise: np.ndarray, arrival_s: float) -> np.ndarray:
    """How long each bump keeps the follower from its destination past the base's arrival
    (a bump still out at the arrival ends it only when it has fallen back)."""
    rise, fall = fam.timing(accel, cruise)
    end = fall + accel + cruise
    return np.where(rise < arrival_s, np.maximum(end - arrival_s, 0.0), 0.0)


def _plan_evasive_from(
    t_now_s: float,
    current: Trajectory,
    nominal: Trajectory,
    leader_plan: Trajectory,
    limits: PlannerLimits,
    long_blends: bool = False,
) -> Plan:
    """Best smooth evasive plan from the current state (see module docstring).

    Coarse-to-fine search: offsets on a polar grid (12 directions, 0.3 m steps) and
    five (accel, cruise) timings on a 0.1 s grid, then a refinement around the best
    (5 deg, 0.05 m, timings x0.8-1.25) on the planner grid. Among feasible candidates
    the best capped clearance wins, then the least effort (offset and peak accel).
    """
    if isinstance(current, Flee) or (isinstance(current, Blend | RampBlend)
                                     and isinstance(current.old, Flee)):
        # Leaving an escape is still part of the emergency: the full bound applies.
        limits = replace(limits, a_evasive_mps2=limits.a_max_mps2)
    coarse = _Family(t_now_s, current, nominal, leader_plan, limits, max(limits.grid_dt_s, 0.1))
    # Far from the nominal path (e.g. escaping) the hand-over needs time, since the
    # blend's speed grows with S'_max * gap / T: offer longer blends there.
    near = coarse.ts <= t_now_s + 2.0
    gap = float(np.max(np.linalg.norm(coarse.delta[0][near], axis=1)))
    t_blend_min = 0.0 if gap < 0.05 else 2.0
    blend_set = np.array([0.5, 1.0, 2.0]) if t_blend_min == 0.0 else np.array([2.0, 4.0, 7.0])
    if long_blends and t_blend_min > 0.0:
        # from rest far from the path: the hand-over speed S'_max * gap / T needs long T
        blend_set = np.array([4.0, 7.0, 11.0, 16.0])
    if not coarse.has_conflict:
        acc, cru = np.full(len(blend_set), 0.5), np.full(len(blend_set), 0.5)
        offs = np.zeros((len(blend_set), 3))
        clear, ok, amax = coarse.evaluate(offs, acc, cru, blend_set)
        i = _pick(clear, ok, blend_set + 0.02 * amax, coarse.req)
        return _make_plan(t_now_s, current, nominal, coarse, offs[i], 0.5, 0.5, float(blend_set[i]),
                          clear[i], ok[i])
    mags = np.arange(0.3, limits.max_offset_m + 1e-9, 0.3)
    angs = np.arange(12) * (np.pi / 6)
    blends = blend_set
    n_blends = len(blends) if t_blend_min > 0.0 else 1
    M, Aa, T, Bi = (x.ravel() for x in np.meshgrid(mags, angs, np.arange(len(_TIMINGS)),
                                                    np.arange(n_blends), indexing="ij"))
    acc, cru = _TIMINGS[T, 0], _TIMINGS[T, 1]
    bl = blends[Bi] if t_blend_min > 0.0 else coarse.blend_time(acc, cru)
    clear, ok, amax = coarse.evaluate(M[:, None] * _unit(Aa), acc, cru, bl, pick_req=coarse.req)
    arrival = _arrival_s(nominal, t_now_s)
    i = _pick(clear, ok, M + 0.02 * amax + 0.05 * bl + _bump_delay_s(coarse, acc, cru, arrival), coarse.req)
    fine = _Family(t_now_s, current, nominal, leader_plan, limits, limits.grid_dt_s)
    m2 = np.clip(M[i] + np.arange(-0.3, 0.3001, 0.05), 0.05, limits.max_offset_m)
    a2 = Aa[i] + np.radians(np.arange(-15, 16, 5))
    s2 = np.array([0.8, 1.0, 1.25])
    M2, A2, S2 = (x.ravel() for x in np.meshgrid(m2, a2, s2, indexing="ij"))
    acc2, cru2 = acc[i] * S2, cru[i] * S2
    bl2 = np.full(len(M2), bl[i])
    offs2 = M2[:, None] * _unit(A2)
    c2, ok2, am2 = fine.evaluate(offs2, acc2, cru2, bl2, pick_req=fine.req)
    j = _pick(c2, ok2, M2 + 0.02 * am2 + _bump_delay_s(fine, acc2, cru2, arrival), fine.req)
    return _make_plan(t_now_s, current, nominal, fine, offs2[j], float(acc2[j]), float(cru2[j]),
                      float(bl2[j]), c2[j], ok2[j])


_REJOIN_TIMES_S = np.array([1.5, 2.5, 4.0, 6.0])
_HERMITE_COEF: dict = {}  # order -> the 10 basis polynomials' coefficients; (order, "packed") -> 2-D, lengths


def _hermite_basis_fast(tau: np.ndarray, order: int) -> np.ndarray:
    """trajectory.hermite_basis without building 10 Polynomial objects per call: the same
    coefficients (Polynomial(...).deriv(order), made once) evaluated by the same polyval
    (Polynomial.__call__ maps its default domain to itself, x -> 0 + 1 x = x: the same numbers)."""
    if order not in _HERMITE_COEF:
        polys = [Polynomial(_HERMITE[j]) for j in range(10)]
        _HERMITE_COEF[order] = [(p.deriv(order) if order else p).coef for p in polys]
    tau = np.asarray(tau, dtype=float)
    out = np.zeros((len(tau), 10))
    kern = _planner_kernels()
    if kern is not None:  # polyval's operations in one compiled loop (planner_kernels.hermite_basis_into)
        if (order, "packed") not in _HERMITE_COEF:
            coefs = _HERMITE_COEF[order]
            packed = np.zeros((10, max(len(c) for c in coefs)))
            for j, c in enumerate(coefs):
                packed[j, :len(c)] = c
            _HERMITE_COEF[(order, "packed")] = [packed, np.array([len(c) for c in coefs], dtype=np.int64)]
        packed, lens = _HERMITE_COEF[(order, "packed")]
        kern.hermite_basis_into(np.ascontiguousarray(tau), packed, lens, out)
        return out
    for j, coef in enumerate(_HERMITE_COEF[order]):
        out[:, j] = polyval(tau, coef)
    return out


def _plan_rejoin(t_now_s: float, current: Trajectory, nominal: Trajectory,
                 leader_plan: Trajectory, limits: PlannerLimits) -> Plan:
    """From an escape: a 9th-order Hermite hand-over from the present state (position to
    snap) to the nominal path plus an evasive bump, searched like the evasive family."""
    fam = _Family(t_now_s, current, nominal, leader_plan, limits, max(limits.grid_dt_s, 0.1))
    ts = fam.ts
    if fam._kern is not None:  # position..snap in one pass (jet: derivative's numbers, bit for bit)
        from .trajectory_jet import jet

        start = np.stack([x[0] for x in jet(current, np.array([t_now_s]), 4)])
    else:
        start = np.stack([current.derivative(t_now_s, k) for k in range(5)])
    if fam.has_conflict:
        mags = np.concatenate([[0.0], np.arange(0.3, limits.max_offset_m + 1e-9, 0.3)])
    else:
        mags = np.array([0.0])
    angs = np.arange(12) * (np.pi / 6)
    M, Aa, Ti = (x.ravel() for x in np.meshgrid(mags, angs, np.arange(len(_TIMINGS)), indexing="ij"))
    keep = (M > 0) | ((Aa == 0) & (Ti == 0))  # one zero-offset candidate
    M, Aa, Ti = M[keep], Aa[keep], Ti[keep]
    acc_t, cru_t = _TIMINGS[Ti, 0], _TIMINGS[Ti, 1]
    offs = M[:, None] * _unit(Aa)
    r0, f0 = fam.timing(acc_t, cru_t)
    nom_ts = fam.nom if fam._kern is not None else [nominal.derivative(ts, k) for k in range(3)]

    def beta(t: np.ndarray, k: int) -> np.ndarray:  # (K, len(t))
        tt = t[None, :]
        return (smooth_ramp(tt, r0[:, None], acc_t[:, None], cru_t[:, None], k)
                - smooth_ramp(tt, f0[:, None], acc_t[:, None], cru_t[:, None], k))

    kern = fam._kern
    if kern is None:
        beta_ts = [beta(ts, k) for k in range(3)]
    else:  # beta depends on the timing only: once per timing row (the same numbers), indexed by Ti
        uta, utc = _TIMINGS[:, 0], _TIMINGS[:, 1]
        ur0, uf0 = fam.timing(uta, utc)
        tt = ts[None, :]
        beta_u = np.stack([smooth_ramp(tt, ur0[:, None], uta[:, None], utc[:, None], k)
                           - smooth_ramp(tt, uf0[:, None], uta[:, None], utc[:, None], k) for k in range(3)])
        nom_arr = np.ascontiguousarray(np.stack(nom_ts))
        bounds = _geofence_bounds(limits) + (limits.v_max_mps * (1 + 1e-9), limits.a_max_mps2 * (1 + 1e-9))
    best: tuple | None = None
    for T in _REJOIN_TIMES_S:
        tj = t_now_s + T
        inside = ts < tj
        tau = (ts[inside] - t_now_s) / T
        scale = T ** np.arange(5)[:, None]
        if kern is not None:  # the nominal's position..snap at tj in one pass (jet), as below
            nom_end = [x[0] for x in jet(nominal, np.array([tj]), 4)]
        else:
            nom_end = [nominal.derivative(tj, k) for k in range(5)]
        if kern is not None:  # beta at tj once per timing row (elementwise: the same numbers), by Ti
            t1 = np.array([tj])[None, :]
            beta_end = [(smooth_ramp(t1, ur0[:, None], uta[:, None], utc[:, None], k)
                         - smooth_ramp(t1, uf0[:, None], uta[:, None], utc[:, None], k))[Ti]
                        for k in range(5)]
        else:
            beta_end = [beta(np.array([tj]), k) for k in range(5)]
        end = np.stack([nom_end[k][None, :] + beta_end[k][:, :1] * offs
                        for k in range(5)], axis=1)  # (K, 5, 3)
        coeff_end = end * scale[None]
        if kern is not None:  # model/planner_kernels.score_rejoin: the numbers of the numpy branch
            bases = [_hermite_basis_fast(tau, d) for d in range(3)]
            h0 = np.stack([b[:, :5] @ (start * scale) for b in bases])
            bb = np.ascontiguousarray(np.stack([b[:, 5:] for b in bases]))
            td, ce = np.array([T**d for d in range(3)]), coeff_end
            clear, ok, amax = _pruned(  # pruned to _pick's choice below (its only reader, with i)
                lambda perm, res, h0=h0, bb=bb, td=td, ce=ce: kern.score_rejoin(
                    h0, bb, np.ascontiguousarray(ce[perm]), td, nom_arr, beta_u, Ti[perm].astype(np.int64),
                    np.ascontiguousarray(offs[perm]), fam.lead, *bounds, *res, float(fam.req)),
                _score_order(offs))
        else:
            out = []
            for d in range(3):
                b = hermite_basis(tau, d)
                herm = (b[:, :5] @ (start * scale))[None] + np.einsum("nj,kjc->knc", b[:, 5:], coeff_end)
                after = nom_ts[d][None, ~inside] + beta_ts[d][:, ~inside, None] * offs[:, None, :]
                full = np.empty((len(M), len(ts), 3))
                full[:, inside] = herm / T**d
                full[:, ~inside] = after
                out.append(full)
            clear = np.min(np.linalg.norm(out[0] - fam.lead, axis=-1), axis=-1)
            vmax = np.max(np.linalg.norm(out[1], axis=-1), axis=-1)
            amax = np.max(np.linalg.norm(out[2], axis=-1), axis=-1)
            ok = (vmax <= limits.v_max_mps * (1 + 1e-9)) & (amax <= limits.a_max_mps2 * (1 + 1e-9))
            ok &= inside_geofence(out[0], limits)
        i = _pick(clear, ok, M + 0.02 * amax, fam.req)
        cand = (bool(ok[i]), min(float(clear[i]), fam.req), -T, i, T, float(clear[i]))
        if best is None or cand[:3] > best[:3]:
            best = cand
        if best[0] and best[1] >= fam.req:
            break  # the shortest hand-over that is feasible with full clearance
    ok_i, _, _, i, T, clear_i = best
    if M[i] > 0:
        bump = OffsetBump(nominal, offs[i], float(r0[i]), float(f0[i]),
                          float(acc_t[i]), float(cru_t[i]))
        target: Trajectory = bump
        rejoin = max(t_now_s + T, bump.end_s)
    else:
        target, rejoin = nominal, t_now_s + T
    traj = Rejoin(start, target, t_now_s, float(T))
    return Plan(traj, "evasive", rejoin, clear_i, tuple(float(x) for x in offs[i]), float(T), ok_i)


# Re-timings the planner offers (s; > 0 slows down / waits, < 0 speeds up) and the
# (accel, cruise) times of the C^4 warp ramp; a delay is used only with cruise >= delay,
# so sigma' >= 0 and the follower never backs up along its path.
_WARP_DELAYS_S = np.array([-3.0, -2.0, -1.5, -1.0, -0.5, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0])
_WARP_TIMINGS = np.array([(0.5, 1.0), (0.5, 2.0), (1.0, 3.0), (1.0, 4.0)])
# Ramp hand-overs (RampBlend) from an escape: accel time and total durations (s).
_RAMP_ACCEL_S = 1.0
_RAMP_HANDOVERS_S = np.array([2.5, 3.5, 5.0, 7.0, 9.0])


_ARRIVALS: dict[tuple, tuple] = {}  # (curve id, fallback, after, their zeros' signs) -> (curve, arrival)
_ARRIVALS_SIZE = 1024


def _arrival_s(traj: Trajectory, fallback: float, after_s: float = -np.inf) -> float:
    """_arrival_s_of's number, remembered per immutable curve (held with it, so an id is never
    reused) and arguments: plan_evasive asks it of the same candidates many times (their delays,
    the on-time tests of every family, the choice), and each re-timing's costs a bisection."""
    key = (id(traj), fallback, after_s, math.copysign(1.0, fallback), math.copysign(1.0, after_s))
    hit = _ARRIVALS.get(key)
    if hit is not None and hit[0] is traj:
        return hit[1]
    out = _arrival_s_of(traj, fallback, after_s)
    if _ARRIVALS_SIZE and _immutable(traj):  # (size 0: no memo, the tests' reference)
        if len(_ARRIVALS) >= _ARRIVALS_SIZE:
            _ARRIVALS.pop(next(iter(_ARRIVALS)))
        _ARRIVALS[key] = (traj, out)
    return out


def _arrival_s_of(traj: Trajectory, fallback: float, after_s: float = -np.inf) -> float:
    """When a plan (bump, warp, blend or hand-over of them) first is at the destination at or
    after after_s (a blend or hand-over: after it has ended; the base curves stay there once
    arrived).

    A bump is off the destination strictly between its rise start and its end: a base that
    is there from a (>= after_s) on makes the bump there at a if a <= rise start, else at
    max(a, end). after_s matters for a bump laid on a base that arrived before the hand-over
    into it ended (hurry there, then step aside): the plan is there only once the bump is
    over, not at the base's arrival (which the hand-over hid).
    """
    if isinstance(traj, Blend | RampBlend):
        return _arrival_s(traj.new, fallback, max(after_s, traj.t0_s + traj.duration_s))
    if isinstance(traj, Rejoin):
        return _arrival_s(traj.target, fallback, max(after_s, traj.t0_s + traj.duration_s))
    if isinstance(traj, TimeWarp):
        # the base's first arrival at or after sigma(after_s), mapped back through sigma (C^4 and
        # non-decreasing): where the ramp is over by then, shift + delay later; else the root
        # (TimeWarp.arrival_time_s assumes the first: a hurry whose ramp still ran at the arrival
        # was reported seconds early, seed 13 plan 83: 6.87 s for 19.99 s)
        after_sig = float(traj.sigma(np.array([after_s]))[0]) if np.isfinite(after_s) else after_s
        a = _arrival_s(traj.base, np.inf, after_sig)
        if not np.isfinite(a):
            return max(fallback, after_s)
        return max(_warp_inverse_s(traj, a), after_s)
    if isinstance(traj, OffsetBump):
        base = _arrival_s(traj.base, fallback, after_s)
        return base if base <= traj.rise_start_s else max(base, traj.end_s)
    return max(float(getattr(traj, "arrival_time_s", fallback)), after_s)


def _warp_inverse_s(warp: TimeWarp, tau_s: float) -> float:
    """The first t with warp.sigma(t) >= tau_s (sigma non-decreasing, t - shift - delay R(t))."""
    kern = _planner_kernels()
    if kern is not None and type(warp) is TimeWarp:  # the loop below in one compiled call, the same numbers
        return float(kern.warp_inverse_bisect(float(tau_s), float(warp.shift_s), float(warp.delay_s),
                                              float(warp.ramp_start_s), float(warp.accel_s),
                                              float(warp.cruise_s), _S_INT_COEF))
    end = warp.ramp_start_s + warp.accel_s + warp.cruise_s
    if float(warp.sigma(np.array([end]))[0]) <= tau_s:
        return tau_s + warp.shift_s + warp.delay_s  # the ramp is over: sigma = t - shift - delay
    if float(warp.sigma(np.array([warp.ramp_start_s]))[0]) >= tau_s:
        return tau_s + warp.shift_s  # before the ramp: sigma = t - shift
    lo, hi = warp.ramp_start_s, end
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if float(warp.sigma(np.array([mid]))[0]) >= tau_s:
            hi = mid
        else:
            lo = mid
    return hi


def arrival_s(traj: Trajectory, fallback_s: float) -> float:
    """When a plan first reaches the destination (fallback_s for one that never does by
    itself, e.g. an escape): the rules compare plans by it (protocol._relax_edges)."""
    return _arrival_s(traj, fallback_s)


def _retimed_base(current: Trajectory, nominal: Trajectory) -> Trajectory:
    """The re-timed nominal the follower is flying (or the nominal): new plans start from it,
    so a second conflict does not undo the first one's delay."""
    tr = current
    while isinstance(tr, Blend | RampBlend | Rejoin | OffsetBump):
        tr = tr.new if isinstance(tr, Blend | RampBlend) else tr.target if isinstance(tr, Rejoin) else tr.base
    if isinstance(tr, TimeWarp) and hasattr(tr, "arrival_time_s"):
        return tr  # a re-timing (also a minimum-time run: planner_moves, a warped straight run)
    # (not a plan delayed as a whole, planner_moves.resume_from_escape: a TimeWarp of a blend or
    # a bump has no arrival_time_s of its own, which the families read off their base)
    return nominal


def _plan_warp_from(t_now_s: float, current: Trajectory, base: Trajectory, nominal: Trajectory,
                    leader_plan: Trajectory, limits: PlannerLimits, blend_set: np.ndarray,
                    escaping: bool, on_time: list[Plan] | None = None) -> tuple[Plan, list[TimeWarp]]:
    """Slow down, wait or speed up along the path: Blend(current, TimeWarp(base, ...)).

    Along the conflict, each re-timing (_WARP_DELAYS_S x _WARP_TIMINGS, the ramp starting
    now or ending at the conflict) is scored like the bumps; from an escape (or off the
    base's path, `escaping` true: a detour flown), the base is
    also shifted in time (0.5 s steps, around the point of the path nearest to the
    follower) so the hand-over meets the path where the follower is, not where the
    nominal has gone meanwhile. The best capped clearance wins, then the least delay.
    Also returned: the feasible speed-ups (the least costly per re-timing, the most hurried
    first; empty if none is earlier than the base), bases on which a detour or a step aside
    after the arrival can be laid.
    on_time: if a list, and the pick arrives after the deadline (_on_time_s), the best
    re-timing that is on time and keeps more than limits.clearance_least_m (hold short, or pass
    the leader closer than the full e1 clearance but no closer than the rules install a plan
    with) is appended to it as a plan (the best capped clearance among those, then the cost).
    """
    coarse = _Family(t_now_s, current, base, leader_plan, limits, max(limits.grid_dt_s, 0.1))
    arrival0 = float(nominal.arrival_time_s)  # type: ignore[attr-defined]
    shifts = [0.0]
    if escaping:
        p0 = current.position(t_now_s)
        taus = np.linspace(0.0, max(arrival0, 1e-3), 200)
        tau_star = float(taus[np.argmin(np.linalg.norm(base.position(taus) - p0, axis=1))])
        s0 = t_now_s - tau_star
        shifts = sorted({float(x) for x in np.clip(s0 + np.arange(-1.0, 4.01, 0.5), 0.0, None)} | {0.0})
    base_late = _arrival_s(base, arrival0) > arrival0 + 1e-6
    late_s = _on_time_s(nominal, limits)
    hold = None
    if on_time is not None and np.isfinite(limits.clearance_least_m):
        hold = round(late_s - (_arrival_s(base, arrival0) - arrival0), 3)  # delays are on the base
    R = _warp_rows(t_now_s, shifts, blend_set, escaping, coarse.has_conflict or base_late or escaping,
                   coarse.has_conflict, coarse.t_a, hold)
    sh, dl, st, ac, cr, bl, rp = (R[:, k] for k in range(7))
    tgt = coarse.warp_targets(sh, dl, st, ac, cr)
    clear, ok, amax = coarse.evaluate_targets(tgt, bl, rp > 0)
    base_delay = _arrival_s(base, arrival0) - arrival0
    delay = base_delay + sh + dl + np.maximum(t_now_s + bl - (arrival0 + base_delay + sh + dl), 0.0)
    cost = np.maximum(delay, 0.0) + 0.1 * np.abs(dl) + 0.02 * bl + 0.002 * amax
    i = _pick(clear, ok, cost, coarse.req)
    fine = _Family(t_now_s, current, base, leader_plan, limits, limits.grid_dt_s)

    def row_plan(i: int) -> Plan:
        one = [np.array([x[i]]) for x in (sh, dl, st, ac, cr)]
        c1, ok1, _ = fine.evaluate_targets(fine.warp_targets(*one), np.array([bl[i]]), np.array([rp[i] > 0]))
        warp = TimeWarp(base, float(sh[i]), float(dl[i]), float(st[i]), float(ac[i]), float(cr[i]))
        traj = (RampBlend(current, warp, t_now_s, _RAMP_ACCEL_S, max(float(bl[i]) - _RAMP_ACCEL_S, 1e-3))
                if rp[i] > 0 else Blend(current, warp, t_now_s, float(bl[i])))
        rejoin = max(t_now_s + float(bl[i]), float(st[i] + ac[i] + cr[i]) if dl[i] != 0 else t_now_s)
        return Plan(traj, "evasive", rejoin, float(c1[0]), (0.0, 0.0, 0.0), float(bl[i]), bool(ok1[0]),
                    float(delay[i]))

    plan = row_plan(i)
    if on_time is not None and delay[i] > late_s:
        # the clearance-first pick is late: the best on-time re-timing that keeps what the rules
        # install a plan with competes (_plan_key's tier 2), scored again on the fine grid
        near = ok & (delay <= late_s) & (clear > limits.clearance_least_m + 0.02)
        if near.any():
            on_time.append(row_plan(_pick(clear, near, cost, coarse.req)))
    earlies = []
    for d in np.unique(dl[ok & (dl < 0)]):  # the most hurried first
        fast = np.nonzero(ok & (dl == d))[0]
        k = int(fast[np.argmin(cost[fast])])
        earlies.append(TimeWarp(base, float(sh[k]), float(dl[k]), float(st[k]), float(ac[k]), float(cr[k])))
    return plan, earlies


def _warp_rows(t_now_s: float, shifts: list[float], blend_set: np.ndarray, escaping: bool, retime: bool,
               has_conflict: bool, t_a: float, hold_s: float | None = None) -> np.ndarray:
    """_plan_warp_from's candidate rows (shift, delay, start, accel, cruise, blend, ramp kind), in
    the order of its nested loops (the order matters: _pick breaks ties by index): per shift the
    plain hand-overs (the blends, then from an escape the ramp hand-overs), then, if `retime`, per
    delay, warp timing and ramp start (the set {now, conflict start - move}, iterated as a set) every
    shift and blend. Built as blocks of arrays, not 10^3 tuples: the same numbers (each is the
    float the loop appended). hold_s: along a conflict, one more delay after the others (holding
    short for as long as the deadline allows, _on_time_s)."""
    S = np.asarray(shifts, dtype=float)
    pre = [(bl, 0.0) for bl in blend_set] + ([(bl, 1.0) for bl in _RAMP_HANDOVERS_S] if escaping else [])
    P = np.array(pre, dtype=float)
    head = np.empty((len(S), len(P), 7))
    head[..., 0] = S[:, None]
    head[..., 1:5] = (0.0, t_now_s, 0.5, 1.0)
    head[..., 5] = P[None, :, 0]
    head[..., 6] = P[None, :, 1]
    blocks = [head.reshape(-1, 7)]
    if retime:
        # along a conflict every re-timing; without one (a delay no longer needed, or the
        # time lost off the path) the speed-ups that win it back
        combos = []
        delays = _WARP_DELAYS_S if has_conflict else _WARP_DELAYS_S[_WARP_DELAYS_S < 0]
        if has_conflict and hold_s is not None and 0.0 < hold_s and hold_s not in _WARP_DELAYS_S:
            delays = np.append(delays, hold_s)
        for d in delays:
            for a, c in _WARP_TIMINGS:
                if d > c:
                    continue
                for st in {t_now_s, max(t_now_s, t_a - a - c)}:
                    combos.append((d, st, a, c))
        if combos:
            C = np.array(combos, dtype=float)
            bls = np.asarray(blend_set if escaping else blend_set[:1], dtype=float)
            body = np.empty((len(C), len(S), len(bls), 7))
            body[..., 0] = S[None, :, None]
            for j in range(4):
                body[..., 1 + j] = C[:, j, None, None]
            body[..., 5] = bls[None, None, :]
            body[..., 6] = 0.0
            blocks.append(body.reshape(-1, 7))
    return np.concatenate(blocks)


# Hurry in before the leader (issue 13): fractions of the deepest speed-up v_F,max allows, the
# ramp's accel times (s), and how many of the re-timings clear before their arrival are tried.
_HURRY_FRACTIONS = np.array([0.5, 0.7, 0.85, 0.97, 0.99])
_HURRY_ACCEL_S = np.array([0.5, 1.0])
_HURRY_TRIES = 4


def _hurry_warps(t_now_s: float, current: Trajectory, base: Trajectory, leader_plan: Trajectory,
                 limits: PlannerLimits, blend_s: float, ramp: bool = False,
                 least_m: float | None = None) -> list[TimeWarp]:
    """Speed-ups deeper than _WARP_DELAYS_S offers, the least hurry first: TimeWarp(base, 0, -d,
    now + blend, a, c) with its ramp ending where the base starts braking or where it arrives
    (a + c = T - d, T the time from the ramp's start to that point; the ramp is over by the
    arrival, so the warp arrives d earlier exactly) and its plateau speed v_base (1 + d / c) below v_F,max, so
    d <= k (T - a) / (1 + k), k = v_F,max / v_base - 1.

    A leader that heads onto the destination before the nominal arrival leaves it clear only
    early (bench_liveness: most "crowded" misses): a pilot hurries in and then steps aside
    (_plan_arrive_aside is laid on these). Returned: the re-timings the limits and the geofence
    allow (scored like every warp) whose target keeps the capped clearance up to its arrival
    (the step aside changes only what follows), at most _HURRY_TRIES of them. ramp: the hand-over
    is a RampBlend (accel _RAMP_ACCEL_S, total blend_s: from an escape, planner_moves), not a Blend.
    least_m: instead, the re-timings that keep more than least_m (+ 2 cm) but not the capped
    clearance up to their arrival (the on-time tier of _plan_key: hurry in closer to the leader
    than the full e1 clearance, no closer than the rules install a plan with), and from 0.25 s
    on (the warp family's fixed speed-up timings may all exceed the limits where these do not).
    """
    arrival = _arrival_s(base, np.inf)
    if not np.isfinite(arrival) or arrival - t_now_s - blend_s <= 2.0 * float(np.max(_HURRY_ACCEL_S)):
        return []
    ts = np.linspace(t_now_s, arrival, 200)
    speed = np.linalg.norm(base.velocity(ts), axis=1)
    v_base = float(np.max(speed))
    k = limits.v_max_mps / max(v_base, 1e-9) - 1.0
    # the ramp ends where the base starts braking (its last sample at cruise) or at its arrival
    # it starts once the hand-over into it is over: the follower on the base then meets a warp
    # still equal to the base (a hand-over into a curve drawing away overshoots v_F,max)
    t_start = t_now_s + blend_s
    ends = {float(ts[np.nonzero(speed >= 0.999 * v_base)[0][-1]]) - t_start, arrival - t_start}
    deepest = -float(np.min(_WARP_DELAYS_S))
    rows = []
    for t_left in sorted(ends):
        for a in _HURRY_ACCEL_S:
            d_max = k * (t_left - a) / (1.0 + k)
            for f in _HURRY_FRACTIONS:
                d = float(f * d_max)
                if d > (deepest if least_m is None else 0.0) + 0.25 and t_left - d - a >= 0.5:
                    rows.append((d, float(a), t_left - d - a))
    if not rows:
        return []
    R = np.array(rows)
    d, ac, cr = R[:, 0], R[:, 1], R[:, 2]
    n = len(d)
    coarse = _Family(t_now_s, current, base, leader_plan, limits, max(limits.grid_dt_s, 0.1))
    tgt = coarse.warp_targets(np.zeros(n), -d, np.full(n, t_start), ac, cr)
    _, ok, _ = coarse.evaluate_targets(tgt, np.full(n, blend_s), np.full(n, ramp) if ramp else None)
    new_arrival = arrival - d
    before = coarse.ts[None, :] <= new_arrival[:, None]
    # the plan's positions (the hand-over's weight S on the gap to the target), not the target's:
    # from an escape the target runs on the path while the follower is still handed over to it
    w = (smooth_ramp(coarse.ts, t_now_s, _RAMP_ACCEL_S, max(blend_s - _RAMP_ACCEL_S, 1e-3)) if ramp
         else smoothstep(np.clip((coarse.ts - t_now_s) / blend_s, 0.0, 1.0)))[None, :, None]
    pos = coarse.cur[0][None] + w * (tgt[0] - coarse.cur[0][None])
    gap = np.linalg.norm(pos - coarse.lead[None], axis=-1)
    pre_clear = np.min(np.where(before, gap, np.inf), axis=1)
    keep = np.nonzero(ok & (pre_clear >= coarse.req - 1e-3))[0]
    if least_m is not None:
        keep = np.nonzero(ok & (pre_clear > least_m + 0.02) & (pre_clear < coarse.req - 1e-3))[0]
    keep = keep[np.argsort(-new_arrival[keep], kind="stable")][:_HURRY_TRIES]  # the least hurry first
    return [TimeWarp(base, 0.0, -float(d[i]), t_start, float(ac[i]), float(cr[i])) for i in keep]


def _plan_on_warp(t_now_s: float, current: Trajectory, warp: TimeWarp, leader_plan: Trajectory,
                  limits: PlannerLimits, blend_s: float) -> Plan:
    """Blend(current, warp) as a plan, scored on the planner grid like the warp family's pick."""
    fine = _Family(t_now_s, current, warp.base, leader_plan, limits, limits.grid_dt_s)
    one = [np.array([x]) for x in (warp.shift_s, warp.delay_s, warp.ramp_start_s, warp.accel_s,
                                   warp.cruise_s)]
    c1, ok1, _ = fine.evaluate_targets(fine.warp_targets(*one), np.array([blend_s]))
    delay = warp.arrival_time_s - float(getattr(warp.base, "arrival_time_s", np.nan))
    return Plan(Blend(current, warp, t_now_s, blend_s), "evasive",
                max(t_now_s + blend_s, warp.ramp_start_s + warp.accel_s + warp.cruise_s),
                float(c1[0]), (0.0, 0.0, 0.0), blend_s, bool(ok1[0]), float(delay))


# Arrive, then step aside: how long after the base's arrival the bump may start rising (s).
_ASIDE_DWELL_S = np.array([0.0, 0.25, 0.75])


def _plan_arrive_aside(t_now_s: float, current: Trajectory, base: Trajectory,
                       leader_plan: Trajectory, limits: PlannerLimits,
                       blends: np.ndarray | None = None) -> Plan | None:
    """Arrive, then step aside: Blend(current, base + o beta), beta rising only once the base
    has reached the destination (a dwell of _ASIDE_DWELL_S after its arrival) and falling
    after the conflict window (t_b), so the plan reaches the destination when the base does.

    The bumps of _plan_evasive_from end their rise where the conflict starts; a leader that
    crawls over the destination after the arrival makes that conflict start while the
    follower waits there, so those bumps rise before the arrival and keep the follower off
    its destination until the leader has passed (bench_liveness: the "crowded" misses).
    Offsets: 12 horizontal directions (0.3 m steps to max_offset_m), and straight up or down
    where the spec is 3-D (a ground, z_min finite: the geofence check keeps them above it).
    None when the base has no conflict or has arrived already (the usual bumps cover that).
    blends: the hand-over times to try (default: short ones when the follower is on the base
    now and over the next 2 s, else long ones); a hurry starts on the follower's plan and
    draws away from it, so its hand-over must be short (_hurry_warps).
    """
    arrival = _arrival_s(base, t_now_s)
    if not np.isfinite(arrival) or arrival <= t_now_s:
        return None
    coarse = _Family(t_now_s, current, base, leader_plan, limits, max(limits.grid_dt_s, 0.1))
    if not coarse.has_conflict or coarse.t_b <= arrival:
        return None
    ts = coarse.ts
    mags = np.arange(0.3, limits.max_offset_m + 1e-9, 0.3)
    dirs = _unit(np.arange(12) * (np.pi / 6))
    if np.isfinite(limits.z_min_m):
        dirs = np.vstack([dirs, [[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]])
    Mi, Di, Ti, Wi = (x.ravel() for x in np.meshgrid(np.arange(len(mags)), np.arange(len(dirs)),
                                                     np.arange(len(_TIMINGS)), np.arange(len(_ASIDE_DWELL_S)),
                                                     indexing="ij"))
    offs = mags[Mi][:, None] * dirs[Di]
    acc, cru = _TIMINGS[Ti, 0], _TIMINGS[Ti, 1]
    r0 = arrival + _ASIDE_DWELL_S[Wi]
    f0 = np.maximum(coarse.t_b, r0 + acc + cru)
    base_k = coarse.nom  # base.derivative(ts, k), k = 0..2 (the family's samples of it)

    def targets(fam: _Family, o: np.ndarray, r: np.ndarray, f: np.ndarray, a: np.ndarray,
                c: np.ndarray, base_d: list[np.ndarray]) -> list[np.ndarray]:
        t = fam.ts[None, :]
        if fam._kern is not None:
            # the compiled path: beta once per distinct timing (every formula is elementwise, so
            # the same numbers), the targets scored from their factors (score_offset_targets)
            rows, inv = _distinct_rows(np.stack([r, f, a, c], axis=1))
            ur, uf, ua, uc = (rows[:, j:j + 1] for j in range(4))
            beta_u = np.stack([smooth_ramp(t, ur, ua, uc, k) - smooth_ramp(t, uf, ua, uc, k)
                               for k in range(3)])
            return _OffsetTargets(base_d, beta_u, inv.ravel(), o)  # type: ignore[return-value]
        beta = [smooth_ramp(t, r[:, None], a[:, None], c[:, None], k)
                - smooth_ramp(t, f[:, None], a[:, None], c[:, None], k) for k in range(3)]
        return [base_d[k][None] + beta[k][:, :, None] * o[:, None, :] for k in range(3)]

    gap = float(np.max(np.linalg.norm(coarse.delta[0][ts <= t_now_s + 2.0], axis=1)))
    blend_set = np.array([0.5, 1.0, 2.0]) if gap < 0.05 else np.array([2.0, 4.0, 7.0])
    if blends is not None:
        blend_set = blends
    tgt = targets(coarse, offs, r0, f0, acc, cru, base_k)
    best = None
    for bl in blend_set:
        if t_now_s + bl > arrival:  # a hand-over still running at the arrival would delay it
            continue
        clear, ok, amax = coarse.evaluate_targets(tgt, np.full(len(offs), bl), pick_req=coarse.req)
        i = _pick(clear, ok, mags[Mi] + 0.02 * amax + 0.05 * bl, coarse.req)
        key = (bool(ok[i]), min(float(clear[i]), coarse.req), -float(mags[Mi[i]]))
        if best is None or key > best[0]:
            best = (key, i, float(bl))
    if best is None:
        return None
    _, i, bl = best
    fine = _Family(t_now_s, current, base, leader_plan, limits, limits.grid_dt_s)
    one = (offs[i:i + 1], r0[i:i + 1], f0[i:i + 1], acc[i:i + 1], cru[i:i + 1])
    tgt1 = targets(fine, *one, fine.nom)
    c1, ok1, _ = fine.evaluate_targets(tgt1, np.array([bl]))
    bump = OffsetBump(base, offs[i], float(r0[i]), float(f0[i]), float(acc[i]), float(cru[i]))
    traj = Blend(current, bump, t_now_s, bl)
    return Plan(traj, "evasive", max(bump.end_s, t_now_s + bl), float(c1[0]),
                tuple(float(x) for x in offs[i]), bl, bool(ok1[0]))


def _gap_m(t_now_s: float, current: Trajectory, base: Trajectory) -> float:
    """How far the plan flown is from the base over the next 2 s (0: on it)."""
    ts = t_now_s + np.linspace(0.0, 2.0, 21)
    return float(np.max(np.linalg.norm(current.position(ts) - base.position(ts), axis=1)))


def _handover_left_s(current: Trajectory, t_now_s: float) -> float:
    """How long the hand-over the follower is in (a blend, ramp blend or rejoin) still runs."""
    if isinstance(current, Blend | RampBlend | Rejoin):
        return max(current.t0_s + current.duration_s - t_now_s, 0.0)
    return 0.0


def _on_time_and_clear(plan: Plan, arrival0_s: float, req: float) -> bool:
    """A feasible plan with the full capped clearance that arrives no later than the nominal:
    nothing to gain from a further family."""
    return (plan.feasible and plan.min_clearance_m >= req - 1e-3
            and _arrival_s(plan.trajectory, arrival0_s) <= arrival0_s + 1e-6)


def _on_time_near(plan: Plan, arrival0_s: float, nominal: Trajectory, limits: PlannerLimits) -> bool:
    """A feasible plan on time (_on_time_s) with more than the clearance the rules install a plan
    with (limits.clearance_least_m; never where that is nan): _plan_key's tier 2 or 3."""
    return (plan.feasible and plan.min_clearance_m > limits.clearance_least_m
            and _arrival_s(plan.trajectory, arrival0_s) <= arrival0_s + _on_time_s(nominal, limits) + 1e-6)


def _on_time_s(nominal: Trajectory, limits: PlannerLimits) -> float:
    """How much later than the nominal's arrival a plan may arrive and still be on time: by
    length / cruise + max_delay_s (issue 13's deadline, 3 s; the nominal's smooth stop arrives
    half its braking time after length / cruise), less 0.05 s for the bench's 0.01-s sampling."""
    brake = float(getattr(nominal, "_brake_s", 1.0))
    return limits.max_delay_s - brake / 2.0 - 0.05


def on_time_deadline_s(nominal: Trajectory, limits: PlannerLimits) -> float:
    """The latest arrival _plan_key counts as on time (its tiers 2 and 3): the nominal's arrival
    plus _on_time_s. The relax guard's t_due (protocol._relax_clear) is this number, so the rules
    and the planner share one deadline."""
    return float(getattr(nominal, "arrival_time_s", np.inf)) + _on_time_s(nominal, limits)


def _plan_key(plan: Plan, req: float, least: float = float("nan"), on_time_s: float = np.inf) -> tuple:
    """Feasible first; then a tier: fully clear and on time (3), on time with at least the
    clearance the rules install a plan with, `least` (2; never where least is nan), the rest (0);
    then clearance (capped at the e1 criterion plus margin), then the arrival delay (a pilot's
    choice: get there as planned), then the shorter hand-over. With least nan the order is the
    clearance-first one of before (a fully clear plan on time beats every other either way)."""
    clear = min(plan.min_clearance_m, req)
    clear = req if clear >= req - 1e-3 else clear
    on_time = plan.delay_s <= on_time_s
    tier = 3 if on_time and clear >= req else 2 if on_time and clear > least else 0
    return (plan.feasible, tier, clear, -max(plan.delay_s, 0.0), -plan.blend_s)


def plan_evasive(
    t_now_s: float,
    current: Trajectory,
    nominal: Trajectory,
    leader_plan: Trajectory,
    limits: PlannerLimits,
    interrupted: Plan | None = None,
) -> Plan:
    """Best smooth evasive plan from the current state (see module docstring).

    From an escape, two hand-overs are tried: from the escape as it runs on, and
    from the escape brought to rest (a long escape leaves the nominal path so far
    behind that only the second can rejoin it within v_F,max); the better wins.
    interrupted: from an escape, the plan the e2 interrupted; hand-overs back onto it
    compete (planner_moves.resume_from_escape).
    """
    current = prune(current, t_now_s)
    base = _retimed_base(current, nominal)
    arrival0 = float(getattr(nominal, "arrival_time_s", t_now_s))
    escaping = isinstance(current, Flee)
    full = replace(limits, a_evasive_mps2=limits.a_max_mps2) if escaping else limits
    plans = [_plan_evasive_from(t_now_s, current, base, leader_plan, limits)]
    if base is not nominal and not escaping:
        # the delay flown may no longer be needed (the leader went elsewhere): back to the
        # nominal itself competes (the least delay wins among the fully clear plans)
        plans.append(_plan_evasive_from(t_now_s, current, nominal, leader_plan, limits))
    req = limits.clearance_required_m + limits.margin_m
    if hasattr(nominal, "arrival_time_s"):
        # off the base's path (a detour flown, an escape): long hand-overs that meet the path
        # where the follower is (shifted in time) compete, also without a conflict
        # (a hand-over still running for more than 0.5 s cannot be cut short either: the short
        # blends then leave no feasible plan, so the long ones are offered)
        far = escaping or _gap_m(t_now_s, current, base) > 0.05 or _handover_left_s(current, t_now_s) > 0.5
        blends = np.array([2.0, 4.0, 7.0]) if far else np.array([0.5, 1.0, 2.0])
        warp, earlies = _plan_warp_from(t_now_s, current, base, nominal, leader_plan, full, blends, far,
                                        on_time=plans)
        plans.append(warp)
        late = all(_arrival_s(p.trajectory, arrival0) > arrival0 + 1e-6 for p in plans)
        if earlies and late:
            # hurry there, then step aside: a detour laid on the earliest re-timing
            plans.append(_plan_evasive_from(t_now_s, current, earlies[0], leader_plan, limits))
        if not any(_on_time_and_clear(p, arrival0, req) for p in plans):
            # arrive (on the base, or hurried there by a feasible speed-up, the least hurry
            # first), then step aside from a leader that crosses the destination after the
            # arrival; the first such plan on time with the full clearance ends the search
            for b in [base, *earlies[::-1]]:
                aside = _plan_arrive_aside(t_now_s, current, b, leader_plan, limits)
                plans.append(aside)
                if aside is not None and _on_time_and_clear(aside, arrival0, req):
                    break
        if not escaping and not any(p is not None and _on_time_and_clear(p, arrival0, req) for p in plans):
            # hurry in before the leader gets there (deeper than the warp family's speed-ups),
            # then step aside if its plan crosses the destination later: the least hurry first
            for hw in _hurry_warps(t_now_s, current, base, leader_plan, full, float(blends[0])):
                cand = (_plan_arrive_aside(t_now_s, current, hw, leader_plan, limits, blends[:1])
                        or _plan_on_warp(t_now_s, current, hw, leader_plan, full, float(blends[0])))
                plans.append(cand)
                if _on_time_and_clear(cand, arrival0, req):
                    break
        if not escaping and not any(p is not None and _on_time_and_clear(p, arrival0, req) for p in plans):
            # still late or not clear: the minimum-time run along the path (planner_moves), for
            # an arrival earlier than every plan so far
            from .planner_moves import min_time_runs

            beat = min((_arrival_s(p.trajectory, np.inf) for p in plans
                        if p is not None and p.feasible and p.min_clearance_m >= req - 1e-3), default=np.inf)
            beat = min(beat, _arrival_s(base, np.inf) + 30.0)
            plans += min_time_runs(t_now_s, current, nominal, leader_plan, full, beat)
        if not escaping and not any(p is not None and _on_time_near(p, arrival0, nominal, limits)
                                    for p in plans):
            # nothing on time even with the clearance the rules install a plan with: hurry in
            # keeping only that (then step aside), the least hurry first (_plan_key's tier 2)
            for hw in _hurry_warps(t_now_s, current, base, leader_plan, full, float(blends[0]),
                                   least_m=limits.clearance_least_m):
                cand = (_plan_arrive_aside(t_now_s, current, hw, leader_plan, limits, blends[:1])
                        or _plan_on_warp(t_now_s, current, hw, leader_plan, full, float(blends[0])))
                plans.append(cand)
                if _on_time_near(cand, arrival0, nominal, limits):
                    break
        if not escaping and not any(p is not None and _on_time_near(p, arrival0, nominal, limits)
                                    for p in plans):
            # the hurry keeps the nominal's gentle braking: the minimum-time run (then step
            # aside) with only the rules' clearance up to its arrival, by the deadline
            from .planner_moves import min_time_runs

            plans += min_time_runs(t_now_s, current, nominal, leader_plan, full,
                                   on_time_deadline_s(nominal, limits), least_m=limits.clearance_least_m)
    if escaping:
        # brake at half the bound: the hand-over needs the rest of the acceleration budget
        braked = (current.braking(t_now_s, 0.5 * limits.a_max_mps2, smooth=True) if limits.smooth_handovers
                  else Blend(current, current.braking(t_now_s, 0.5 * limits.a_max_mps2), t_now_s, 1e-6))
        plans.append(_plan_evasive_from(t_now_s, braked, base, leader_plan, full, long_blends=True))
        plans.append(_plan_rejoin(t_now_s, current, base, leader_plan, limits))
        if interrupted is not None and interrupted.kind != "emergency":
            from .planner_moves import resume_from_escape

            plans += resume_from_escape(t_now_s, current, interrupted, nominal, leader_plan, full)
        if hasattr(nominal, "arrival_time_s"):
            plans.append(_plan_warp_from(t_now_s, braked, base, nominal, leader_plan, full,
                                         np.array([2.0, 4.0, 7.0]), True, on_time=plans)[0])
            if not any(p is not None and _on_time_and_clear(p, arrival0, req) for p in plans):
                # from the escape: hurry along the path the warp family's hand-overs meet
                # (planner_moves.hurry_from_escape), for the earliest certified arrival
                from .planner_moves import hurry_from_escape

                plans += hurry_from_escape(t_now_s, [plans[-1], warp], leader_plan, full, arrival0)
    tier = (limits.clearance_least_m, _on_time_s(nominal, limits))
    return _best_plan(plans, limits, t_now_s, arrival0, req, tier)


def _best_plan_sequential(plans: list[Plan | None], limits: PlannerLimits, t_now_s: float, arrival0: float,
                          req: float, tier: tuple[float, float]) -> Plan:
    """plan_evasive's choice, the reference: every candidate through _flyable (a plan the vehicle
    cannot fly is marked infeasible and loses to the next), its arrival delay filled in, and the
    first with the greatest _plan_key wins."""
    best = None
    for p in plans:
        if p is None:
            continue
        p = _flyable(p, limits, t_now_s)  # candidates the rotors cannot fly lose to the next
        if p.delay_s == 0.0:
            p = replace(p, delay_s=_arrival_s(p.trajectory, arrival0) - arrival0)
        if best is None or _plan_key(p, req, *tier) > _plan_key(best, req, *tier):
            best = p
    assert best is not None
    return best


def _best_plan(plans: list[Plan | None], limits: PlannerLimits, t_now_s: float, arrival0: float,
               req: float, tier: tuple[float, float]) -> Plan:
    """_best_plan_sequential's plan, checking _flyable only where it can decide (proofs/README 14,
    "Lazy flyability"): _flyable only ever turns feasible into infeasible and changes no other field,
    so the candidates are visited in the order of their _plan_key as offered (greatest first, ties by
    their index: a stable sort), and the first feasible one _flyable passes is the reference's
    choice (every candidate before it has a greater key, or an equal one and a smaller index, and
    failed; every passing one after it has at most its key and a larger index). If none passes, all
    were checked and the reference runs on the checked plans. A key holding a NaN (no total order)
    takes the reference loop. _flyable (plan_limits.within_limits, the flatness hook) has no side
    effect, so skipping a call changes nothing else."""
    cands = []
    for p in plans:
        if p is None:
            continue
        if p.delay_s == 0.0:  # (the arrival depends on the trajectory only, not on feasibility)
            p = replace(p, delay_s=_arrival_s(p.trajectory, arrival0) - arrival0)
        cands.append(p)
    keys = [_plan_key(p, req, *tier) for p in cands]
    if any(x != x for k in keys for x in k):
        return _best_plan_sequential(cands, limits, t_now_s, arrival0, req, tier)
    for i in sorted(range(len(cands)), key=keys.__getitem__, reverse=True):
        if not cands[i].feasible:
            break  # (every feasible candidate, all sorted before this one, failed _flyable)
        q = _flyable(cands[i], limits, t_now_s)
        if q.feasible:
            return q
        cands[i] = q
    return _best_plan_sequential(cands, limits, t_now_s, arrival0, req, tier)


def _flyable(plan: Plan, limits: PlannerLimits, t_now_s: float) -> Plan:
    """A candidate the vehicle cannot fly is marked infeasible, so the next wins: one whose
    speed or acceleration exceeds v_F,max or a_F,max anywhere, also between the planner's
    grid samples (certified bound, model/plan_limits.py), or that limits.flyable rejects."""
    if not plan.feasible:
        return plan
    if not within_limits(plan.trajectory, t_now_s, _limits_check_end_s(plan, t_now_s),
                         limits.v_max_mps, limits.a_max_mps2):
        return replace(plan, feasible=False)
    if limits.flyable is None or limits.flyable(plan, t_now_s):
        return plan
    return replace(plan, feasible=False)


def _limits_check_end_s(plan: Plan, t_now_s: float) -> float:
    """Past the plan's last join (blend, ramp, bump, warp, brake) every piece of it flies a
    steady state (constant velocity or rest), so checking up to there covers all of it."""
    joins = [b for b in breakpoints(plan.trajectory) if np.isfinite(b)]
    if np.isfinite(plan.rejoin_time_s):
        joins.append(plan.rejoin_time_s)
    return min(max([t_now_s, *joins]) + 0.5, t_now_s + 120.0)


def _make_plan(t_now: float, current: Trajectory, nominal: Trajectory, fam: _Family,
               offset: np.ndarray, accel: float, cruise: float, blend: float, clear: float,
               ok: bool) -> Plan:
    if np.linalg.norm(offset) > 0.0:
        r0, f0 = (float(x[0]) for x in fam.timing(np.array([accel]), np.array([cruise])))
        bump = OffsetBump(nominal, offset, r0, f0, accel, cruise)
        target: Trajectory = bump
        rejoin = max(bump.end_s, t_now + blend)
    else:
        target = nominal
        rejoin = t_now + blend
    traj = Blend(current, target, t_now, blend)
    return Plan(traj, "evasive", rejoin, float(clear), tuple(float(x) for x in offset), blend,
                bool(ok))
