"""The paper's event rules (3)-(7) as computable problems.

The paper writes "=" in (3), (4), (5) and (7); the intended meaning is the first
crossing, i.e. "<=" (method-notes section 2). Crossings are located by a certified
search: for a function f with |f'| <= L, a cell [a, b] with f(a) + f(b) > L (b - a)
cannot contain a zero, so only cells that fail this test are refined. No crossing
deeper than the final resolution can be skipped, and an unresolvable dip is
reported as a crossing (conservative: an event fires early, never late).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .prediction import PredictionSet, SpeedBall
from .trajectory import Trajectory

__all__ = [
    "first_crossing",
    "event_function",
    "next_event_time",
    "event_lipschitz_mps",
    "schedule_set",
    "event_crossing",
    "Schedule",
    "predict_schedule",
    "min_separation",
    "conflict_e1",
    "imminent_e2",
]

VecFn = Callable[[np.ndarray], np.ndarray]


def first_crossing(
    f: VecFn,
    lipschitz: float,
    t0: float,
    t1: float,
    *,
    grid: int = 64,
    resolution_s: float = 1e-9,
    xtol_s: float = 1e-12,
) -> float | None:
    """First t in [t0, t1] with f(t) <= 0, or None. f takes and returns 1-D arrays."""
    if t1 < t0:
        return None
    v0 = float(f(np.array([t0]))[0])
    if v0 <= 0.0:
        return t0
    L = max(lipschitz, 1e-12)
    a = t0
    fa = v0
    span = min(max(fa / L * 4.0, 2.0), t1 - t0)
    while a < t1:
        b = min(a + span, t1)
        ts = np.linspace(a, b, grid + 1)
        fs = np.asarray(f(ts), dtype=float)
        fs[0] = fa
        hit = _first_in_cells(f, L, ts, fs, resolution_s)
        if hit is not None:
            lo, flo, hi, fhi = hit
            if flo <= 0.0:
                return lo
            if fhi > 0.0:
                # A cell too small to certify: just before a true crossing, or a dip no
                # deeper than L * resolution / 2. Probe ahead for the crossing; else
                # report the cell's start (conservative: early, never late).
                probes = hi + resolution_s * np.arange(1, 9)
                fp = np.asarray(f(probes), dtype=float)
                neg = np.nonzero(fp <= 0.0)[0]
                if not neg.size:
                    return lo
                j = int(neg[0])
                lo, hi = (hi if j == 0 else float(probes[j - 1])), float(probes[j])
            return _refine_root(f, lo, hi, xtol_s)
        a, fa = b, float(fs[-1])
        span = min(max(span * 4.0, fa / L * 4.0), 60.0)
    return None


def _refine_root(f: VecFn, lo: float, hi: float, xtol: float) -> float:
    """First zero in [lo, hi] (f(lo) > 0 >= f(hi)) by vectorised 64-way subdivision.

    Three or four vector evaluations replace a dozen scalar ones of a root finder; the
    last bracket (< 1e-7 s wide) is closed by linear interpolation, whose error for a
    smooth f is of order bracket^2 * |f''| / |f'|, far below xtol in practice; a
    scalar Brent step finishes the job where the bracket is not yet that small.
    """
    for _ in range(6):
        if hi - lo <= 1e-7:
            break
        ts = np.linspace(lo, hi, 65)
        fs = np.asarray(f(ts), dtype=float)
        i = int(np.argmax(fs <= 0.0))
        if i == 0:
            return lo
        lo, hi = float(ts[i - 1]), float(ts[i])
    if hi - lo > 1e-7:
        from scipy.optimize import brentq  # rarely needed: kept off the import path

        return float(brentq(lambda x: float(f(np.array([x]))[0]), lo, hi, xtol=xtol))
    flo, fhi = (float(v) for v in f(np.array([lo, hi])))
    if flo <= 0.0:
        return lo
    return float(min(max(lo + (hi - lo) * flo / (flo - fhi), lo), hi))


def _first_in_cells(
    f: VecFn, L: float, ts: np.ndarray, fs: np.ndarray, resolution: float
) -> tuple[float, float, float, float] | None:
    """Earliest cell that may hold a zero, refined until it brackets one or is tiny."""
    # Cells with both ends positive and certified free are skipped by the loop below without
    # effect; screen them in one vector operation and start at the first other cell.
    skip = (fs[:-1] > 0.0) & (fs[1:] > 0.0) & (fs[:-1] + fs[1:] > L * (ts[1:] - ts[:-1]))
    rest = np.nonzero(~skip)[0]
    if not rest.size:
        return None
    i0 = int(rest[0])
    cells = [(ts[i], fs[i], ts[i + 1], fs[i + 1]) for i in range(i0, len(ts) - 1)]
    stack = cells[::-1]
    while stack:
        lo, flo, hi, fhi = stack.pop()
        if flo <= 0.0:
            return lo, flo, lo, flo
        if fhi <= 0.0:
            return lo, flo, hi, fhi
        if flo + fhi > L * (hi - lo):
            continue  # certified free of zeros
        if hi - lo <= resolution:
            return lo, flo, hi, fhi
        sub = np.linspace(lo, hi, 17)
        fsub = np.asarray(f(sub[1:-1]), dtype=float)
        fvals = np.concatenate([[flo], fsub, [fhi]])
        for i in range(15, -1, -1):
            stack.append((sub[i], fvals[i], sub[i + 1], fvals[i + 1]))
    return None


def event_function(
    plan: Trajectory, pset: PredictionSet, threshold_m: float
) -> VecFn:
    """f_k(t) = dist(w_F(t), P_L(t)) - (s_bar + e_bar); the event (3) is f_k <= 0."""

    def f(t: np.ndarray) -> np.ndarray:
        return pset.distance(plan.position(t), t) - threshold_m

    return f


def event_lipschitz_mps(v_follower_max_mps: float, pset: PredictionSet, t_until_s: float) -> float:
    """The Lipschitz bound the certified search (3) uses for f_k up to t_until:
    |d/dt f_k| <= |w_F'| + |d/dt dist(p, P_L(t))| <= V_F + the set's growth rate. The
    simulator's search and the prover (proofs/induction.event_search_sound) both call this."""
    return v_follower_max_mps + pset.growth_rate_bound(t_until_s)


def next_event_time(
    plan: Trajectory,
    pset: PredictionSet,
    threshold_m: float,
    t_from_s: float,
    t_until_s: float,
    v_follower_max_mps: float,
) -> float | None:
    """Eqn (3): t_{k+1} = min{t > t_k : dist(w_F(t), P_L(t)) <= s_bar + e_bar}."""
    lip = event_lipschitz_mps(v_follower_max_mps, pset, t_until_s)
    return event_crossing(plan, pset, threshold_m, 0.0, lip, t_from_s, t_until_s)


_COMPILED = []  # model/compiled_crossing, loaded at the first search (it imports numba)


def _compiled():
    if not _COMPILED:
        from . import compiled_crossing

        _COMPILED.append(compiled_crossing)
    return _COMPILED[0]


def event_crossing(plan: Trajectory, pset: PredictionSet, threshold_m: float, shift_m: float,
                   lipschitz: float, t_from_s: float, t_until_s: float) -> float | None:
    """First t in [t_from, t_until] with (dist(w_F(t), P_L(t)) - threshold) - shift <= 0.

    The search of first_crossing, compiled with the event function where the plan and the set
    are of the compiled kinds (model/compiled_crossing.py), else first_crossing itself."""
    cc = _compiled()
    prog = cc.program(plan)
    ps = cc.pset_params(pset) if prog is not None else None
    if ps is not None:
        return cc.crossing(prog, ps, threshold_m, shift_m, lipschitz, t_from_s, t_until_s)
    f = event_function(plan, pset, threshold_m)
    return first_crossing((lambda ts: f(ts) - shift_m) if shift_m else f, lipschitz, t_from_s, t_until_s)


@dataclass(frozen=True)
class Schedule:
    """Predicted event times t_k and communication times t_c,k, eqns (2), (4), (5).

    send_times_s[0] is the follower's request time (4); the others are the times at
    which the leader sends on its own (5). sample_times_s[k] is the time the data for
    event k describe (the leader samples when it sends).
    """

    event_times_s: tuple[float, ...]
    send_times_s: tuple[float, ...]
    infeasible: tuple[int, ...] = ()

    def __len__(self) -> int:
        return len(self.event_times_s)


def predict_schedule(
    plan: Trajectory,
    leader_plan: Trajectory,
    first_set: PredictionSet,
    *,
    threshold_m: float,
    t_now_s: float,
    t_until_s: float,
    v_leader_max_mps: float,
    v_follower_max_mps: float,
    tau_max_s: float,
    request_lead_factor: float = 2.0,
    send_lead_factor: float = 1.0,
    deviation_tolerance_m: float = 0.0,
    min_spacing_s: float = 1e-3,
    max_events: int = 200,
) -> Schedule:
    """All future event times from the communicated leader plan (Section 5.2).

    t_1 comes from the current set; for k >= 2 the set is grown from w_L at the
    planned sample time of event k-1, i.e. its send time t_c,k-1 (not t_{k-1}, which
    would be optimistic by v_L,max * tau_max), inflated by the deviation tolerance
    under which the follower accepts a sample as "on track".
    """
    events: list[float] = []
    sends: list[float] = []
    infeasible: list[int] = []
    pset = first_set
    t_from = t_now_s
    for k in range(max_events):
        tk = next_event_time(plan, pset, threshold_m, t_from, t_until_s, v_follower_max_mps)
        if tk is None:
            break
        lead = (request_lead_factor if k == 0 else send_lead_factor) * tau_max_s
        tc = tk - lead
        floor = max(t_now_s, sends[-1] + min_spacing_s) if sends else t_now_s
        if tc < floor:
            infeasible.append(k)
            tc = floor
        events.append(tk)
        sends.append(tc)
        pset = schedule_set(leader_plan, tc, tk, v_leader_max_mps, deviation_tolerance_m)
        t_from = max(tk + min_spacing_s, tc)
    return Schedule(tuple(events), tuple(sends), tuple(infeasible))


def schedule_set(leader_plan: Trajectory, t_send_s: float, t_event_s: float, v_leader_max_mps: float,
                 deviation_tolerance_m: float) -> SpeedBall:
    """The set the schedule assumes after the data for event k (send time t_c,k, event
    t_k): grown from w_L at the planned sample time t_c,k (the leader samples when it
    sends; not t_k, which would be optimistic by v_L,max (t_k - t_c,k)), inflated by the
    on-track tolerance. predict_schedule and the prover (proofs/induction.set_nesting,
    which evaluates it on symbols) both call this."""
    return SpeedBall(
        centre_m=leader_plan.position(t_send_s),
        sample_time_s=t_send_s,
        v_max_mps=v_leader_max_mps,
        radius0_m=deviation_tolerance_m,
    )


def min_separation(
    a: Trajectory, b: Trajectory, t0_s: float, t1_s: float, dt_s: float = 1e-3
) -> tuple[float, float]:
    """(min_t |a(t) - b(t)|, argmin) on a grid of step dt over [t0, t1]. A window of more than
    _CHUNK samples (a path flown at micrometres per second) is scanned in pieces of the same
    grid, so memory stays bounded (a fuzzed spec once asked for 23 GB here)."""
    n = max(int(np.ceil((t1_s - t0_s) / dt_s)) + 1, 2)
    if n <= _CHUNK:
        ts = np.linspace(t0_s, t1_s, n)
        d = np.linalg.norm(a.position(ts) - b.position(ts), axis=1)
        i = int(np.argmin(d))
        return float(d[i]), float(ts[i])
    step = (t1_s - t0_s) / (n - 1)
    best, at = np.inf, t0_s
    for lo in range(0, n, _CHUNK):
        ts = t0_s + np.arange(lo, min(lo + _CHUNK, n)) * step
        d = np.linalg.norm(a.position(ts) - b.position(ts), axis=1)
        i = int(np.argmin(d))
        if d[i] < best:
            best, at = float(d[i]), float(ts[i])
    return best, at


_CHUNK = 1 << 20  # samples of min_separation's grid per piece (~25 MB of positions)


def conflict_e1(
    follower_plan: Trajectory,
    leader_plan: Trajectory,
    s_bar_m: float,
    e_bar_m: float,
    t_now_s: float,
    t_until_s: float,
) -> tuple[bool, float]:
    """Eqn (6): a future conflict exists if min_t |w_F(t) - w_L(t)| <= s_bar + 2 e_bar."""
    d, _ = min_separation(follower_plan, leader_plan, t_now_s, t_until_s, dt_s=5e-3)
    return d <= s_bar_m + 2.0 * e_bar_m, d


def imminent_e2(
    p_follower_m: np.ndarray, pset: PredictionSet, t_s: float, s_bar_m: float, e_bar_m: float
) -> tuple[bool, float]:
    """Eqn (7): a collision threatens now if dist(p_F, P_L) <= s_bar + e_bar."""
    d = float(pset.distance(np.atleast_2d(p_follower_m), np.array([t_s]))[0])
    return d <= s_bar_m + e_bar_m, d
