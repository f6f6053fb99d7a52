"""Compiled candidate scoring for the evasive planner (model/planner.py's hot loop).

A planner candidate is w(t) = cur(t) + S(t) g(t): the plan flown, a hand-over weight S (per
distinct blend) and the gap g to the candidate's target (for a bump g = delta + beta o: the
nominal's gap, beta per distinct timing, the offset o). The numpy path (model/planner.py,
_Family._score) materialises a dozen (K, n, 3) arrays per call to take, per candidate k,
min_t |pos - lead|, max_t |vel|, max_t |acc| and the geofence test. These loops compute the
same numbers from the factors, one sample at a time, without the arrays.

Bit-identical to the numpy path (tests/test_planner_kernels.py checks it on generated inputs):
every sample is formed by the same floating-point operations in the same order as the numpy
expressions (numba compiles without fastmath, so no fused multiply-add), the squared norm is
summed (x0^2 + x1^2) + x2^2 as numpy's add.reduce over a length-3 axis does, and the square
root is taken once per candidate of the extreme squared norm: sqrt is correctly rounded and
monotone, so sqrt(min x) == min sqrt(x) and sqrt(max x) == max sqrt(x) exactly. The offset's
linearity (|X + q o|^2 = |X|^2 + 2q X.o + q^2 |o|^2) would save a third of the operations but
round differently, so it is not used: an outcome must not depend on which path ran.

Without numba these functions are plain Python (far too slow for the planner's sizes), so
model/planner.py uses them only when HAVE_NUMBA and `enabled` is true; `enabled = False`
forces the numpy reference path (bench/bench_planner.py, the tests).
"""

from __future__ import annotations

import hashlib
import inspect
import math

import numpy as np

from ._jit import HAVE_NUMBA, njit, njit_typed, signature
from .smooth_kernels import _integral, _step

__all__ = ["HAVE_NUMBA", "enabled", "active", "score_bumps", "score_targets", "score_offset_targets",
           "score_rejoin", "straight_warp_into", "straight_warp_rows_into", "interval_bounds_into",
           "hermite_basis_into", "warp_sigma", "warp_inverse_bisect"]

enabled = True  # False: model/planner.py takes its numpy reference path

# straight_warp_into mirrors StraightWithStop's arc length and warp_compose (model/trajectory.py):
# sha256 (16 hex digits) of that code when the loop was written. If it changes, the loop is not
# used (the numpy evaluation of the warps is, still right) and tests/test_planner_kernels.py
# says so: re-check straight_warp_into against the new code, then record the new hash.
STRAIGHT_WARP_SOURCE = "871bdd138d8f81f8"


def straight_warp_digest() -> str:
    """The hash of the trajectory code straight_warp_into mirrors ("unavailable": no source)."""
    from . import trajectory as tr

    try:
        objs = (tr.StraightWithStop.__post_init__, tr.StraightWithStop._arc, tr.StraightWithStop._derivative,
                tr.warp_compose, tr.smoothstep, tr.smoothstep_integral, tr._Horner)
        text = "\n".join(inspect.getsource(o) for o in objs)
    except (OSError, TypeError, AttributeError):
        return "unavailable"
    text += "\n" + repr([c.tolist() for c in tr._S_COEF[:2]] + [tr._S_INT_COEF.tolist()])
    return hashlib.sha256(text.encode()).hexdigest()[:16]


_STRAIGHT_OK: list[bool] = []


def straight_warp_current() -> bool:
    """May straight_warp_into stand in for StraightWithStop + warp_compose (code unchanged)?"""
    if not _STRAIGHT_OK:
        _STRAIGHT_OK.append(straight_warp_digest() == STRAIGHT_WARP_SOURCE)
    return _STRAIGHT_OK[0]


def active() -> bool:
    """Do the planner's compiled kernels run (numba installed and not switched off)?"""
    return HAVE_NUMBA and enabled


# one explicit signature: a call site whose `inside` stays True passed a Literal[bool] and compiled a
# second specialisation of its own on first use (the literal converts to b1 here, the same code)
@njit_typed(signature("none", "i8", "f8", "f8", "f8", "b1", "f8", "f8", "f8[::1]", "b1[::1]", "f8[::1]"))
def _finish(k: int, d2min: float, v2max: float, a2max: float, inside: bool, v_lim: float, a_lim: float,
            clear: np.ndarray, ok: np.ndarray, amax: np.ndarray) -> None:
    vmax = math.sqrt(v2max)
    am = math.sqrt(a2max)
    clear[k] = math.sqrt(d2min)
    amax[k] = am
    ok[k] = (vmax <= v_lim) and (am <= a_lim) and inside


@njit
def _below_sq(thr: float) -> float:
    """A y with sqrt(d2) < thr for every d2 < y (-1.0: none, thr <= 0): thr^2 stepped down until its
    square root is below thr (sqrt is correctly rounded and monotone)."""
    if not thr > 0.0:
        return -1.0
    y = thr * thr
    while y > 0.0 and math.sqrt(y) >= thr:
        y = np.nextafter(y, 0.0)
    return y


@njit
def _above_sq(lim: float) -> float:
    """A y with sqrt(x2) > lim for every x2 > y (inf: lim is inf or NaN, never exceeded)."""
    if not lim < np.inf:
        return np.inf
    y = lim * lim if lim > 0.0 else 0.0
    while math.sqrt(y) <= lim:
        y = np.nextafter(y, np.inf)
    return y


@njit
def _cut(k: int, clear: np.ndarray, ok: np.ndarray, amax: np.ndarray) -> None:
    """A candidate the pruning dropped (it cannot be _pick's choice): marked infeasible, clearance -inf."""
    clear[k] = -np.inf
    ok[k] = False
    amax[k] = np.nan


@njit
def _timing_windows(beta: np.ndarray, n: int, B: int):
    """Per timing u, [first, last + 1) of the samples where beta or a derivative is nonzero (n, n:
    none), and per (blend, timing) the empty reductions of the samples outside that window
    (min distance^2 +inf, max speed^2 and accel^2 -inf, inside the geofence), which score_bumps
    and score_offset_targets fill once per blend."""
    U = beta.shape[1]
    win = np.empty((U, 2), dtype=np.int64)
    for u in range(U):
        win[u, 0] = n
        win[u, 1] = n
        for t in range(n):
            if beta[0, u, t] != 0.0 or beta[1, u, t] != 0.0 or beta[2, u, t] != 0.0:
                if win[u, 1] == n and win[u, 0] == n:
                    win[u, 0] = t
                win[u, 1] = t + 1
    rd = np.full((B, U), np.inf)
    rv = np.full((B, U), -np.inf)
    ra = np.full((B, U), -np.inf)
    ri = np.ones((B, U), dtype=np.bool_)
    return win, rd, rv, ra, ri


@njit
def score_bumps(cur: np.ndarray, delta: np.ndarray, lead: np.ndarray, beta: np.ndarray, t_inv: np.ndarray,
                sb: np.ndarray, b_inv: np.ndarray, offs: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                v_lim: float, a_lim: float, clear: np.ndarray, ok: np.ndarray, amax: np.ndarray,
                pick_req: float = np.nan) -> None:
    """Blend(cur, nominal + o_k beta_u(k)) over blend b(k): _Family.evaluate's numbers.

    pick_req (not NaN): only _pick(clear, ok, effort, pick_req)'s choice is wanted, so a candidate
    is dropped (_cut) once it provably is not chosen: a candidate scored before it is feasible, and
    its running clearance is below that candidate's capped clearance - 1e-3 or it is already over a
    limit or outside the geofence (proofs/README 14, "Pruned scoring"); or once it is over a limit
    or outside the geofence (so infeasible) and its running clearance is below the capped clearance
    - 1e-3 of a candidate scored before it, feasible or not (where a feasible candidate exists,
    _pick masks this one out; where none does, its mask is every candidate and this one is below
    its window; planner._pruned scores candidate 0 first, np.argmin's answer where every effort in
    the window is infinite). The rest are exact. Only
    with a finite a_lim: a feasible candidate's peak acceleration, and so _pick's effort, is finite,
    so _pick's argmin is one of its chosen candidates (an all-infinite effort would return index 0).

    cur, delta (3, n, 3): the current plan's and the gap's position, velocity, acceleration;
    lead (n, 3); beta (3, U, n) per distinct timing, sb (3, B, n) per distinct blend (its
    derivatives already divided by B^k); offs (K, 3); lo, hi (3,): the geofence bounds with
    their tolerance (-inf / inf: none). Writes clear, ok, amax (K,).

    Where beta and its derivatives are 0.0 (before the bump rises and after it has fallen: about
    half the samples), the gap delta + 0 o is delta up to the sign of a zero for every finite
    offset, so the sample's squared norms and geofence test are those of the blend alone: they
    are computed once per blend, reduced per (blend, timing) over the samples outside the timing's
    window, and a candidate loops over that window only. Every number is the full loop's: a zero's
    sign changes no square and no comparison, and a min / max over the same samples in another
    grouping is the same number (numba's min and max, like Python's, keep the first argument unless
    the second is smaller / larger, so a NaN sample is never taken and the result is the least /
    largest of the others whatever their order). A candidate with a non-finite offset (0 o = nan)
    takes the full loop.
    """
    n = lead.shape[0]
    B = sb.shape[1]
    U = beta.shape[1]
    win, rd, rv, ra, ri = _timing_windows(beta, n, B)
    pr = pick_req == pick_req and a_lim < np.inf  # (a feasible candidate's effort is then finite)
    have, best, thr2 = False, -np.inf, -1.0
    have_any, best_any, thr2_any = False, -np.inf, -1.0  # the same over every kept candidate, feasible or not
    v2lim, a2lim = _above_sq(v_lim), _above_sq(a_lim)
    # jobs 0..B-1 score each blend's samples with the gap delta (beta 0.0) into rd.. ; then the
    # candidates (one copy of the sample's code: a second one doubled the kernel's compile time)
    for j in range(B + offs.shape[0]):
        static = j < B
        k = j - B
        if static:
            b, u, t0, t1 = j, 0, 0, n
            o0, o1, o2 = 0.0, 0.0, 0.0
            d2min, v2max, a2max, inside = np.inf, -np.inf, -np.inf, True
        else:
            u = t_inv[k]
            b = b_inv[k]
            o0, o1, o2 = offs[k, 0], offs[k, 1], offs[k, 2]
            t0, t1 = win[u, 0], win[u, 1]
            d2min, v2max, a2max, inside = rd[b, u], rv[b, u], ra[b, u], ri[b, u]
            if not (math.isfinite(o0) and math.isfinite(o1) and math.isfinite(o2)):
                t0, t1 = 0, n
                d2min, v2max, a2max, inside = np.inf, -np.inf, -np.inf, True
        over = v2max > v2lim or a2max > a2lim or not inside
        cut = pr and not static and ((have and (d2min < thr2 or over))
                                     or (have_any and over and d2min < thr2_any))
        if cut:
            t1 = t0
        for t in range(t0, t1):
            s0 = sb[0, b, t]
            s1 = sb[1, b, t]
            s2 = sb[2, b, t]
            b0 = 0.0 if static else beta[0, u, t]
            b1 = 0.0 if static else beta[1, u, t]
            b2 = 0.0 if static else beta[2, u, t]
            d2 = 0.0
            v2 = 0.0
            a2 = 0.0
            here = True
            for c in range(3):
                o = o0 if c == 0 else (o1 if c == 1 else o2)
                g0 = delta[0, t, c] + b0 * o
                g1 = delta[1, t, c] + b1 * o
                g2 = delta[2, t, c] + b2 * o
                p = cur[0, t, c] + s0 * g0
                x = p - lead[t, c]
                v = (cur[1, t, c] + s1 * g0) + s0 * g1
                a = ((cur[2, t, c] + s2 * g0) + (2.0 * s1) * g1) + s0 * g2
                d2 += x * x
                v2 += v * v
                a2 += a * a
                if not (p >= lo[c] and p <= hi[c]):
                    here = False
            if static:
                for w in range(U):
                    if t < win[w, 0] or t >= win[w, 1]:
                        rd[b, w] = min(rd[b, w], d2)
                        rv[b, w] = max(rv[b, w], v2)
                        ra[b, w] = max(ra[b, w], a2)
                        ri[b, w] = ri[b, w] and here
            else:
                d2min = min(d2min, d2)
                v2max = max(v2max, v2)
                a2max = max(a2max, a2)
                inside = inside and here
                over = v2max > v2lim or a2max > a2lim or not inside
                if pr and ((have and (d2min < thr2 or over)) or (have_any and over and d2min < thr2_any)):
                    cut = True
                    break
        if static:
            continue
        if cut:
            _cut(k, clear, ok, amax)
            continue
        _finish(k, d2min, v2max, a2max, inside, v_lim, a_lim, clear, ok, amax)
        if pr and ok[k]:  # _pick's primary min(clear, req) of a feasible candidate: a floor for the max
            prim = clear[k] if clear[k] < pick_req else pick_req
            if not have or prim > best:
                best = prim
                thr2 = _below_sq(best - 1e-3)
            have = True
        if pr:  # any kept candidate's primary: a floor for the max where none is feasible
            prim = clear[k] if clear[k] < pick_req else pick_req
            if not have_any or prim > best_any:
                best_any = prim
                thr2_any = _below_sq(best_any - 1e-3)
            have_any = True


@njit
def _finished_from(sb: np.ndarray, b: int) -> int:
    """The first sample from which blend b's weight is done to the end of the grid: S = 1.0, S' = S''
    = 0.0 exactly (a zero of either sign) at it and at every later sample (n: not done on the grid)."""
    t = sb.shape[2]
    while t > 0 and sb[0, b, t - 1] == 1.0 and sb[1, b, t - 1] == 0.0 and sb[2, b, t - 1] == 0.0:
        t -= 1
    return t


@njit
def score_targets(cur: np.ndarray, lead: np.ndarray, tgt0: np.ndarray, tgt1: np.ndarray, tgt2: np.ndarray,
                  rows: np.ndarray, sb: np.ndarray, b_inv: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                  v_lim: float, a_lim: float, clear: np.ndarray, ok: np.ndarray, amax: np.ndarray) -> None:
    """Blend(cur, target_r(k)) over blend b(k): _Family.evaluate_targets's numbers.

    tgt0..2 (R, n, 3): the targets' position, velocity, acceleration; g = tgt - cur; rows (K,):
    candidate k's target.

    Once a blend is done (S = 1.0, S' = S'' = 0.0 exactly, from sample e_b on: _finished_from) a
    sample is cur + 1.0 g, its velocity and acceleration the same operations on zeros of either
    sign, so its squared norms and geofence test are the same numbers for every blend that is done
    there (a zero's sign changes no square and no comparison; 0.0 * inf is NaN whatever the sign).
    Candidates that differ only in their blend (the re-timings under 2-3 blends) share one target:
    its done samples are reduced once per target, from the end (suffix minima and maxima), and a
    candidate loops over its blend's first e_b samples only, then takes the suffix at e_b. A min /
    max over the same samples in another grouping is the same number (numba's min and max keep the
    first argument unless the second is smaller / larger: a NaN sample is never taken, as in the
    full loop), and the geofence test is an and: every output is the full loop's bit for bit.
    """
    n = lead.shape[0]
    B = sb.shape[1]
    ends = np.empty(B, dtype=np.int64)
    e_lo = n
    for b in range(B):
        ends[b] = _finished_from(sb, b)
        e_lo = min(e_lo, ends[b])
    m = n - e_lo
    R = tgt0.shape[0]
    # per target (filled on first use): suffix reductions of the done samples e_lo + i .. n - 1
    sd = np.empty((R, m + 1))
    sv = np.empty((R, m + 1))
    sa = np.empty((R, m + 1))
    si = np.empty((R, m + 1), dtype=np.bool_)
    have = np.zeros(R, dtype=np.bool_)
    for k in range(b_inv.shape[0]):
        r = rows[k]
        b = b_inv[k]
        if m > 0 and not have[r]:
            have[r] = True
            sd[r, m] = np.inf
            sv[r, m] = -np.inf
            sa[r, m] = -np.inf
            si[r, m] = True
            for i in range(m - 1, -1, -1):
                t = e_lo + i
                d2 = 0.0
                v2 = 0.0
                a2 = 0.0
                here = True
                for c in range(3):
                    g0 = tgt0[r, t, c] - cur[0, t, c]
                    g1 = tgt1[r, t, c] - cur[1, t, c]
                    g2 = tgt2[r, t, c] - cur[2, t, c]
                    p = cur[0, t, c] + 1.0 * g0
                    x = p - lead[t, c]
                    v = (cur[1, t, c] + 0.0 * g0) + 1.0 * g1
                    a = ((cur[2, t, c] + 0.0 * g0) + (2.0 * 0.0) * g1) + 1.0 * g2
                    d2 += x * x
                    v2 += v * v
                    a2 += a * a
                    if not (p >= lo[c] and p <= hi[c]):
                        here = False
                sd[r, i] = min(sd[r, i + 1], d2)
                sv[r, i] = max(sv[r, i + 1], v2)
                sa[r, i] = max(sa[r, i + 1], a2)
                si[r, i] = si[r, i + 1] and here
        d2min = np.inf
        v2max = -np.inf
        a2max = -np.inf
        inside = True
        for t in range(ends[b]):
            s0 = sb[0, b, t]
            s1 = sb[1, b, t]
            s2 = sb[2, b, t]
            d2 = 0.0
            v2 = 0.0
            a2 = 0.0
            for c in range(3):
                g0 = tgt0[r, t, c] - cur[0, t, c]
                g1 = tgt1[r, t, c] - cur[1, t, c]
                g2 = tgt2[r, t, c] - cur[2, t, c]
                p = cur[0, t, c] + s0 * g0
                x = p - lead[t, c]
                v = (cur[1, t, c] + s1 * g0) + s0 * g1
                a = ((cur[2, t, c] + s2 * g0) + (2.0 * s1) * g1) + s0 * g2
                d2 += x * x
                v2 += v * v
                a2 += a * a
                if not (p >= lo[c] and p <= hi[c]):
                    inside = False
            d2min = min(d2min, d2)
            v2max = max(v2max, v2)
            a2max = max(a2max, a2)
        if ends[b] < n:
            i = ends[b] - e_lo
            d2min = min(d2min, sd[r, i])
            v2max = max(v2max, sv[r, i])
            a2max = max(a2max, sa[r, i])
            inside = inside and si[r, i]
        _finish(k, d2min, v2max, a2max, inside, v_lim, a_lim, clear, ok, amax)


@njit
def score_offset_targets(cur: np.ndarray, lead: np.ndarray, base: np.ndarray, beta: np.ndarray,
                         t_inv: np.ndarray, offs: np.ndarray, sb: np.ndarray, b_inv: np.ndarray,
                         lo: np.ndarray, hi: np.ndarray, v_lim: float, a_lim: float, clear: np.ndarray,
                         ok: np.ndarray, amax: np.ndarray, pick_req: float = np.nan) -> None:
    """Blend(cur, base + o_k beta_u(k)) over blend b(k), the target formed first and the gap
    to it second, g = (base + beta o) - cur: _plan_arrive_aside's targets scored by
    _Family.evaluate_targets (score_bumps forms (base - cur) + beta o, which rounds differently).

    base (3, n, 3): the base's position, velocity, acceleration; beta (3, U, n) per distinct
    timing; offs (K, 3); sb (3, B, n) per distinct blend. pick_req: as score_bumps's.

    Where beta and its derivatives are 0.0 (outside the timing's window: about 60 % of the
    samples), base + 0 o is base up to the sign of a zero for every finite offset, and so is the
    gap and every later operation: the sample's squared norms and geofence test are those of
    o = 0. They are reduced once per (blend, timing) over the samples outside the window, and a
    candidate loops over the window only, as score_bumps does (its docstring: the same numbers;
    a non-finite offset takes the full loop). The pruning is unchanged: its running minima and
    maxima are monotone, so a candidate is cut if and only if its reductions over all samples
    cross the threshold, whatever order the samples come in, and the threshold moves only between
    candidates.
    """
    n = lead.shape[0]
    B = sb.shape[1]
    U = beta.shape[1]
    win, rd, rv, ra, ri = _timing_windows(beta, n, B)
    pr = pick_req == pick_req and a_lim < np.inf  # (a feasible candidate's effort is then finite)
    have, best, thr2 = False, -np.inf, -1.0
    have_any, best_any, thr2_any = False, -np.inf, -1.0  # the same over every kept candidate, feasible or not
    v2lim, a2lim = _above_sq(v_lim), _above_sq(a_lim)
    # jobs 0..B-1 score each blend's samples with o = 0 into rd.. ; then the candidates (one copy
    # of the sample's code, as in score_bumps)
    for j in range(B + offs.shape[0]):
        static = j < B
        k = j - B
        if static:
            b, u, t0, t1 = j, 0, 0, n
            o0, o1, o2 = 0.0, 0.0, 0.0
            d2min, v2max, a2max, inside = np.inf, -np.inf, -np.inf, True
        else:
            u = t_inv[k]
            b = b_inv[k]
            o0, o1, o2 = offs[k, 0], offs[k, 1], offs[k, 2]
            t0, t1 = win[u, 0], win[u, 1]
            d2min, v2max, a2max, inside = rd[b, u], rv[b, u], ra[b, u], ri[b, u]
            if not (math.isfinite(o0) and math.isfinite(o1) and math.isfinite(o2)):
                t0, t1 = 0, n
                d2min, v2max, a2max, inside = np.inf, -np.inf, -np.inf, True
        over = v2max > v2lim or a2max > a2lim or not inside
        cut = pr and not static and ((have and (d2min < thr2 or over))
                                     or (have_any and over and d2min < thr2_any))
        if cut:
            t1 = t0
        for t in range(t0, t1):
            s0 = sb[0, b, t]
            s1 = sb[1, b, t]
            s2 = sb[2, b, t]
            b0 = 0.0 if static else beta[0, u, t]
            b1 = 0.0 if static else beta[1, u, t]
            b2 = 0.0 if static else beta[2, u, t]
            d2 = 0.0
            v2 = 0.0
            a2 = 0.0
            here = True
            for c in range(3):
                o = o0 if c == 0 else (o1 if c == 1 else o2)
                g0 = (base[0, t, c] + b0 * o) - cur[0, t, c]
                g1 = (base[1, t, c] + b1 * o) - cur[1, t, c]
                g2 = (base[2, t, c] + b2 * o) - cur[2, t, c]
                p = cur[0, t, c] + s0 * g0
                x = p - lead[t, c]
                v = (cur[1, t, c] + s1 * g0) + s0 * g1
                a = ((cur[2, t, c] + s2 * g0) + (2.0 * s1) * g1) + s0 * g2
                d2 += x * x
                v2 += v * v
                a2 += a * a
                if not (p >= lo[c] and p <= hi[c]):
                    here = False
            if static:
                for w in range(U):
                    if t < win[w, 0] or t >= win[w, 1]:
                        rd[b, w] = min(rd[b, w], d2)
                        rv[b, w] = max(rv[b, w], v2)
                        ra[b, w] = max(ra[b, w], a2)
                        ri[b, w] = ri[b, w] and here
            else:
                d2min = min(d2min, d2)
                v2max = max(v2max, v2)
                a2max = max(a2max, a2)
                inside = inside and here
                over = v2max > v2lim or a2max > a2lim or not inside
                if pr and ((have and (d2min < thr2 or over)) or (have_any and over and d2min < thr2_any)):
                    cut = True
                    break
        if static:
            continue
        if cut:
            _cut(k, clear, ok, amax)
            continue
        _finish(k, d2min, v2max, a2max, inside, v_lim, a_lim, clear, ok, amax)
        if pr and ok[k]:
            prim = clear[k] if clear[k] < pick_req else pick_req
            if not have or prim > best:
                best = prim
                thr2 = _below_sq(best - 1e-3)
            have = True
        if pr:  # any kept candidate's primary: a floor for the max where none is feasible
            prim = clear[k] if clear[k] < pick_req else pick_req
            if not have_any or prim > best_any:
                best_any = prim
                thr2_any = _below_sq(best_any - 1e-3)
            have_any = True


@njit
def score_rejoin(h0: np.ndarray, bb: np.ndarray, ce: np.ndarray, td: np.ndarray, nom: np.ndarray,
                 beta: np.ndarray, t_inv: np.ndarray, offs: np.ndarray, lead: np.ndarray, lo: np.ndarray,
                 hi: np.ndarray, v_lim: float, a_lim: float, clear: np.ndarray, ok: np.ndarray,
                 amax: np.ndarray, pick_req: float = np.nan) -> None:
    """A Hermite hand-over of duration T, then nominal + o_k beta_u(k): _plan_rejoin's numbers.

    On the first n_in samples (h0.shape[1]) the d-th derivative is (h0[d] + sum_j bb[d, :, j]
    ce[k, j]) / td[d]: the start's part h0 (3, n_in, 3) is the same for every candidate, the
    end's coefficients ce (K, 5, 3) are summed over j in order as numpy's einsum does; td the
    T^d. After them nom (3, n, 3) + beta (3, U, n) o_k. pick_req: as score_bumps's.

    After the hand-over, where beta and its derivatives are 0.0 (outside the timing's window),
    nom + 0 o is nom up to the sign of a zero for every finite offset: those samples' squared
    norms and geofence test are reduced once per timing, and a candidate loops over the hand-over
    and the window only, starting from them (score_bumps's short cut: the same numbers; a
    non-finite offset takes the full loop; the pruning's cut is the full loop's, as in
    score_offset_targets).
    """
    n = lead.shape[0]
    n_in = h0.shape[1]
    U = beta.shape[1]
    win = np.empty((U, 2), dtype=np.int64)  # per timing, [first, last + 1) of its nonzero samples after n_in
    rd = np.empty(U)  # per timing: the samples after the hand-over outside its window
    rv = np.empty(U)
    ra = np.empty(U)
    ri = np.empty(U, dtype=np.bool_)
    for u in range(U):
        win[u, 0] = n
        win[u, 1] = n
        for t in range(n_in, n):
            if beta[0, u, t] != 0.0 or beta[1, u, t] != 0.0 or beta[2, u, t] != 0.0:
                if win[u, 1] == n and win[u, 0] == n:
                    win[u, 0] = t
                win[u, 1] = t + 1
        rd[u] = np.inf
        rv[u] = -np.inf
        ra[u] = -np.inf
        ri[u] = True
        for t in range(n_in, n):
            if t >= win[u, 0] and t < win[u, 1]:
                continue
            d2 = 0.0
            v2 = 0.0
            a2 = 0.0
            for c in range(3):
                p = nom[0, t, c]
                v = nom[1, t, c]
                a = nom[2, t, c]
                x = p - lead[t, c]
                d2 += x * x
                v2 += v * v
                a2 += a * a
                if not (p >= lo[c] and p <= hi[c]):
                    ri[u] = False
            rd[u] = min(rd[u], d2)
            rv[u] = max(rv[u], v2)
            ra[u] = max(ra[u], a2)
    pr = pick_req == pick_req and a_lim < np.inf  # (a feasible candidate's effort is then finite)
    have, best, thr2 = False, -np.inf, -1.0
    have_any, best_any, thr2_any = False, -np.inf, -1.0  # the same over every kept candidate, feasible or not
    v2lim, a2lim = _above_sq(v_lim), _above_sq(a_lim)
    for k in range(offs.shape[0]):
        u = t_inv[k]
        o0, o1, o2 = offs[k, 0], offs[k, 1], offs[k, 2]
        if math.isfinite(o0) and math.isfinite(o1) and math.isfinite(o2):
            w0, w1 = win[u, 0], win[u, 1]
            d2min, v2max, a2max, inside = rd[u], rv[u], ra[u], ri[u]
        else:
            w0, w1 = n_in, n
            d2min, v2max, a2max, inside = np.inf, -np.inf, -np.inf, True
        over = v2max > v2lim or a2max > a2lim or not inside
        cut = pr and ((have and (d2min < thr2 or over)) or (have_any and over and d2min < thr2_any))
        # the hand-over's samples, then the window's
        m = 0 if cut else n_in + (w1 - w0)
        for i in range(m):
            t = i if i < n_in else w0 + (i - n_in)
            d2 = 0.0
            v2 = 0.0
            a2 = 0.0
            for c in range(3):
                if t < n_in:
                    e0 = 0.0
                    e1 = 0.0
                    e2 = 0.0
                    for j in range(5):
                        cj = ce[k, j, c]
                        e0 += bb[0, t, j] * cj
                        e1 += bb[1, t, j] * cj
                        e2 += bb[2, t, j] * cj
                    p = (h0[0, t, c] + e0) / td[0]
                    v = (h0[1, t, c] + e1) / td[1]
                    a = (h0[2, t, c] + e2) / td[2]
                else:
                    o = o0 if c == 0 else (o1 if c == 1 else o2)
                    p = nom[0, t, c] + beta[0, u, t] * o
                    v = nom[1, t, c] + beta[1, u, t] * o
                    a = nom[2, t, c] + beta[2, u, t] * o
                x = p - lead[t, c]
                d2 += x * x
                v2 += v * v
                a2 += a * a
                if not (p >= lo[c] and p <= hi[c]):
                    inside = False
            d2min = min(d2min, d2)
            v2max = max(v2max, v2)
            a2max = max(a2max, a2)
            over = v2max > v2lim or a2max > a2lim or not inside
            if pr and ((have and (d2min < thr2 or over)) or (have_any and over and d2min < thr2_any)):
                cut = True
                break
        if cut:
            _cut(k, clear, ok, amax)
            continue
        _finish(k, d2min, v2max, a2max, inside, v_lim, a_lim, clear, ok, amax)
        if pr and ok[k]:
            prim = clear[k] if clear[k] < pick_req else pick_req
            if not have or prim > best:
                best = prim
                thr2 = _below_sq(best - 1e-3)
            have = True
        if pr:  # any kept candidate's primary: a floor for the max where none is feasible
            prim = clear[k] if clear[k] < pick_req else pick_req
            if not have_any or prim > best_any:
                best_any = prim
                thr2_any = _below_sq(best_any - 1e-3)
            have_any = True


@njit
def _straight_arc(tau: float, v: float, t0: float, tb: float, brake: float, int_coef: np.ndarray,
                  coef0: np.ndarray, coef1: np.ndarray, st0_lo: float, st0_hi: float, arc2_lo: float,
                  int_at_1: float, fast_lo: bool) -> tuple[float, float, float]:
    """(arc length, S(s), the arc's second derivative) of StraightWithStop at tau by the
    operations of StraightWithStop._arc (before the min with the length)."""
    if tau < tb and fast_lo:  # before the braking: s < 0 (or -0.0), S(s) = S(0), S'(s) = 0
        return v * (tau - t0), st0_lo, arc2_lo
    s = (tau - tb) / brake
    if tau < tb:
        arc0 = v * (tau - t0)
    else:
        ival = int_at_1 + (s - 1.0) if s > 1.0 else _integral(s, int_coef)
        arc0 = v * (tb - t0) + v * brake * (s - ival)
    st0 = st0_lo if s < 0.0 else (st0_hi if s > 1.0 else _step(s, coef0, 0))
    arc2 = -v * _step(s, coef1, 1) / brake
    return arc0, st0, arc2


@njit
def straight_warp_into(sig0: np.ndarray, sig1: np.ndarray, sig2: np.ndarray, start: np.ndarray,
                       direction: np.ndarray, v: float, t0: float, tb: float, brake: float, dist: float,
                       int_coef: np.ndarray, coef0: np.ndarray, coef1: np.ndarray, out0: np.ndarray,
                       out1: np.ndarray, out2: np.ndarray) -> None:
    """Position, velocity, acceleration of StraightWithStop(sigma(t)) (Faa di Bruno, as
    trajectory.warp_compose): _Family.warp_targets's numbers for a straight nominal.

    sig0..2 (K, n): sigma and its two derivatives; the straight line's parameters as
    StraightWithStop stores them (start, unit direction, speed, t0, braking start, braking
    time, length); the smoothstep's Horner coefficients (its integral, S, S'). The arc length
    is formed by the operations of StraightWithStop._arc, so the numbers are the same.
    """
    st0_lo = _step(-1.0, coef0, 0)
    st0_hi = _step(2.0, coef0, 0)
    arc2_lo = -v * _step(-1.0, coef1, 1) / brake
    int_at_1 = _horner_at_1(int_coef)
    fast_lo = brake > 0.0
    for k in range(sig0.shape[0]):
        for t in range(sig0.shape[1]):
            tau = sig0[k, t]
            q1 = sig1[k, t]
            q2 = sig2[k, t]
            # the sample, written here: a call per sample that passes arrays pays numba's reference
            # counting on each (~120 ns a sample, 20x the arithmetic); only a sample inside the
            # braking calls out (Horner's rule), the two short cuts are _straight_arc's branches
            if tau < tb and fast_lo:  # before the braking
                arc0 = v * (tau - t0)
                st0 = st0_lo
                arc2 = arc2_lo
            elif fast_lo and tau >= tb and (tau - tb) / brake > 1.0:  # past it: S(s) = 1, S'(s) = 0
                s = (tau - tb) / brake
                arc0 = v * (tb - t0) + v * brake * (s - (int_at_1 + (s - 1.0)))
                st0 = st0_hi
                arc2 = -v * 0.0 / brake
            else:
                arc0, st0, arc2 = _straight_arc(tau, v, t0, tb, brake, int_coef, coef0, coef1, st0_lo,
                                                st0_hi, arc2_lo, int_at_1, fast_lo)
            arc0 = min(arc0, dist)
            arc1 = v * (1.0 - st0)
            for c in range(3):
                n1 = arc1 * direction[c]
                out0[k, t, c] = arc0 * direction[c] + start[c]
                out1[k, t, c] = n1 * q1
                out2[k, t, c] = (arc2 * direction[c]) * (q1 * q1) + n1 * q2


@njit
def _horner_at_1(coef: np.ndarray) -> float:
    """Horner's rule at x = 1.0 by _integral's operations (its value for every s >= 1)."""
    acc = coef[0]
    for j in range(1, coef.size):
        acc = acc * 1.0 + coef[j]
    return acc


@njit
def straight_warp_rows_into(ts: np.ndarray, shift: np.ndarray, delay: np.ndarray, ramp: np.ndarray,
                            t_inv: np.ndarray, start: np.ndarray, direction: np.ndarray, v: float, t0: float,
                            tb: float, brake: float, dist: float, int_coef: np.ndarray, coef0: np.ndarray,
                            coef1: np.ndarray, out0: np.ndarray, out1: np.ndarray, out2: np.ndarray) -> None:
    """straight_warp_into on the warps' factors: row k's sigma formed here, as
    _Family.warp_targets's numpy expressions form it ((ts - shift) - delay ramp0, 1 - delay ramp1,
    (-delay) ramp2, ramp (3, T, n) once per distinct timing, t_inv (K,) each row's timing), so no
    (K, n) sigma array is made. The loop body is straight_warp_into's."""
    st0_lo = _step(-1.0, coef0, 0)
    st0_hi = _step(2.0, coef0, 0)
    arc2_lo = -v * _step(-1.0, coef1, 1) / brake
    int_at_1 = _horner_at_1(int_coef)
    fast_lo = brake > 0.0
    for k in range(shift.shape[0]):
        u = t_inv[k]
        sh = shift[k]
        dl = delay[k]
        ndl = -dl
        for t in range(ts.shape[0]):
            tau = (ts[t] - sh) - dl * ramp[0, u, t]
            q1 = 1.0 - dl * ramp[1, u, t]
            q2 = ndl * ramp[2, u, t]
            # the sample, written here: a call per sample that passes arrays pays numba's reference
            # counting on each (~120 ns a sample, 20x the arithmetic); only a sample inside the
            # braking calls out (Horner's rule), the two short cuts are _straight_arc's branches
            if tau < tb and fast_lo:  # before the braking
                arc0 = v * (tau - t0)
                st0 = st0_lo
                arc2 = arc2_lo
            elif fast_lo and tau >= tb and (tau - tb) / brake > 1.0:  # past it: S(s) = 1, S'(s) = 0
                s = (tau - tb) / brake
                arc0 = v * (tb - t0) + v * brake * (s - (int_at_1 + (s - 1.0)))
                st0 = st0_hi
                arc2 = -v * 0.0 / brake
            else:
                arc0, st0, arc2 = _straight_arc(tau, v, t0, tb, brake, int_coef, coef0, coef1, st0_lo,
                                                st0_hi, arc2_lo, int_at_1, fast_lo)
            arc0 = min(arc0, dist)
            arc1 = v * (1.0 - st0)
            for c in range(3):
                n1 = arc1 * direction[c]
                out0[k, t, c] = arc0 * direction[c] + start[c]
                out1[k, t, c] = n1 * q1
                out2[k, t, c] = (arc2 * direction[c]) * (q1 * q1) + n1 * q2


@njit
def _norm3(x0: float, x1: float, x2: float) -> float:
    """np.linalg.norm of one row: sqrt of the squares summed (x0^2 + x1^2) + x2^2."""
    return math.sqrt((x0 * x0 + x1 * x1) + x2 * x2)


@njit
def _maximum(a: float, b: float) -> float:
    """np.maximum of two floats (a NaN propagates)."""
    if a != a:
        return a
    if b != b:
        return b
    return a if a >= b else b


@njit
def _ext_bound(x0: float, x1: float, x2: float, y0: float, y1: float, y2: float, dx0: float, dx1: float,
               dx2: float, dy0: float, dy1: float, dy2: float, h: float) -> float:
    """max(|x|, |y|, |x + dx h/2|, |y - dy h/2|) (x, y the interval's ends), np.maximum.reduce's
    number. On floats, not the arrays: a call passing arrays pays numba's reference counting."""
    m = _maximum(_norm3(x0, x1, x2), _norm3(y0, y1, y2))
    m = _maximum(m, _norm3(x0 + dx0 * h / 2.0, x1 + dx1 * h / 2.0, x2 + dx2 * h / 2.0))
    return _maximum(m, _norm3(y0 - dy0 * h / 2.0, y1 - dy1 * h / 2.0, y2 - dy2 * h / 2.0))


@njit
def interval_bounds_into(ts: np.ndarray, v: np.ndarray, a: np.ndarray, j: np.ndarray, sn: np.ndarray,
                         bv: np.ndarray, ba: np.ndarray) -> None:
    """plan_limits._interval_bounds's numbers, one interval at a time (no temporaries): the
    bounds of |v| and |a| on [ts[i], ts[i+1]] from the ends' velocity .. snap (n, 3), written to
    bv, ba (n - 1,). Each expression is the numpy one's operations in its order."""
    for i in range(ts.shape[0] - 1):
        h = ts[i + 1] - ts[i]
        snap_bound = 2.0 * _maximum(_norm3(sn[i, 0], sn[i, 1], sn[i, 2]),
                                    _norm3(sn[i + 1, 0], sn[i + 1, 1], sn[i + 1, 2]))
        jerk = _maximum(_norm3(j[i, 0], j[i, 1], j[i, 2]), _norm3(j[i + 1, 0], j[i + 1, 1], j[i + 1, 2])) \
            + snap_bound * h / 2.0
        h2 = h * h
        bv[i] = _ext_bound(v[i, 0], v[i, 1], v[i, 2], v[i + 1, 0], v[i + 1, 1], v[i + 1, 2], a[i, 0], a[i, 1],
                           a[i, 2], a[i + 1, 0], a[i + 1, 1], a[i + 1, 2], h) + jerk * h2 / 8.0
        ba[i] = _ext_bound(a[i, 0], a[i, 1], a[i, 2], a[i + 1, 0], a[i + 1, 1], a[i + 1, 2], j[i, 0], j[i, 1],
                           j[i, 2], j[i + 1, 0], j[i + 1, 1], j[i + 1, 2], h) + snap_bound * h2 / 8.0



@njit
def hermite_basis_into(tau: np.ndarray, coef: np.ndarray, lens: np.ndarray, out: np.ndarray) -> None:
    """out[i, j] = numpy.polynomial.polynomial.polyval(tau[i], coef[j, :lens[j]]) by polyval's
    operations (c0 = c[-1] + x 0, then c0 = c[-i] + c0 x): the rejoin's Hermite basis polynomials
    (planner._hermite_basis_fast) without 10 numpy Horner loops per call."""
    for j in range(coef.shape[0]):
        m = lens[j]
        for i in range(tau.shape[0]):
            x = tau[i]
            c0 = coef[j, m - 1] + x * 0.0
            for q in range(2, m + 1):
                c0 = coef[j, m - q] + c0 * x
            out[i, j] = c0


@njit
def warp_sigma(t: float, shift: float, delay: float, start: float, accel: float, cruise: float,
               int_coef: np.ndarray) -> float:
    """TimeWarp.sigma(np.array([t]))[0] by its operations: smooth_ramp's s1 = (t - start) / accel,
    s2 = s1 - cruise / accel, the ramp k (I(s1) - I(s2)) with k = accel / cruise
    (smooth_kernels.integral_diff_into, the loop smooth_ramp calls), then (t - shift) - delay ramp."""
    s1 = (t - start) / accel
    s2 = s1 - cruise / accel
    k = accel / cruise
    ramp = k * (_integral(s1, int_coef) - _integral(s2, int_coef))
    return (t - shift) - delay * ramp


@njit
def warp_inverse_bisect(tau: float, shift: float, delay: float, start: float, accel: float, cruise: float,
                        int_coef: np.ndarray) -> float:
    """planner._warp_inverse_s's number (the first t with sigma(t) >= tau): its two short cuts,
    then its 60 halvings of [start, start + accel + cruise] with warp_sigma, one compiled call
    instead of 62 numpy ones (proofs/README 14, "The arrival of a re-timing")."""
    end = start + accel + cruise
    if warp_sigma(end, shift, delay, start, accel, cruise, int_coef) <= tau:
        return tau + shift + delay
    if warp_sigma(start, shift, delay, start, accel, cruise, int_coef) >= tau:
        return tau + shift
    lo = start
    hi = end
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if warp_sigma(mid, shift, delay, start, accel, cruise, int_coef) >= tau:
            hi = mid
        else:
            lo = mid
    return hi
