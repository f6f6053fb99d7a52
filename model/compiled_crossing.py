"""The event-time search (eqn 3 and the simulator's signal guards) as one compiled kernel.

A follower plan is a small tree of closed-form curves (model/trajectory.py). `program`
flattens it once into arrays (node kind, children, parameters; parents before children), and
`crossing` runs model/events.first_crossing's certified search — the same windows, cells,
16-way refinement, probes and 64-way root bracketing, step for step — inside numba, with the
event function f(t) = dist(w_F(t), P_L(t)) - threshold - shift evaluated by the kernel itself
(position of the plan by the node formulas of model/trajectory.py, distance to a SpeedBall or
AccelBall as model/prediction.py computes it). No Python call is made per evaluation, so one
search costs microseconds instead of a dozen vectorised numpy evaluations of the tree.

Only the curve types `_describe` names and the two prediction sets are compiled; anything else
(a new curve class, a sampled quadrotor motion) makes `program` return None and the caller uses
the generic search, as does a flattened plan whose positions differ from Trajectory.position on
a check grid (a class's formula changed here or there without the other). Positions agree with
the numpy evaluation to round-off (the same formulas; a matrix product or a clamp may round
differently, ~1e-15 m), so an event time agrees to far below the 2e-9 s that
tests/test_reference_outcomes.py allows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._jit import HAVE_NUMBA, njit
from .prediction import AccelBall, PredictionSet, SpeedBall
from .smooth_kernels import _integral, _step
from .trajectory import (
    _HERMITE,
    _S_COEF,
    _S_INT_COEF,
    Blend,
    Flee,
    Hold,
    OffsetBump,
    Polyline,
    RampBlend,
    Rejoin,
    StraightWithStop,
    TimeWarp,
    Trajectory,
)

__all__ = ["HAVE_NUMBA", "Program", "program", "pset_params", "crossing", "positions"]

HOLD, SWS, BUMP, BLEND, RAMPBLEND, FLEE, WARP, REJOIN, POLYLINE = range(9)
_NPAR = 12


@dataclass(frozen=True)
class Program:
    """A flattened curve: node i has kind ints[i, 0], children kids[ints[i, 1]:][:ints[i, 2]]
    (indices > i), scalar parameters par[i] and data aux[ints[i, 3]:][:ints[i, 4]]. Few arrays,
    since numba's dispatch costs about a microsecond per array argument."""

    ints: np.ndarray
    kids: np.ndarray
    par: np.ndarray
    aux: np.ndarray


class _Builder:
    def __init__(self) -> None:
        self.kind: list[int] = []
        self.par: list[np.ndarray] = []
        self.kids: list[list[int]] = []
        self.aux: list[np.ndarray] = []

    def add(self, traj: Trajectory) -> int | None:
        i = len(self.kind)
        self.kind.append(-1)
        self.par.append(np.zeros(_NPAR))
        self.kids.append([])
        self.aux.append(np.zeros(0))
        try:
            kind, par, children, aux = _describe(traj)
        except (AttributeError, TypeError, ValueError):  # a class changed its fields: not compiled
            return None
        if kind is None:
            return None
        self.kind[i] = kind
        self.par[i][:len(par)] = par
        self.aux[i] = np.asarray(aux, dtype=float).reshape(-1)
        for child in children:
            j = self.add(child)
            if j is None:
                return None
            self.kids[i].append(j)
        return i

    def build(self) -> Program:
        klen = np.array([len(k) for k in self.kids], dtype=np.int64)
        alen = np.array([len(a) for a in self.aux], dtype=np.int64)
        ints = np.stack([np.array(self.kind, dtype=np.int64),
                         np.concatenate([[0], np.cumsum(klen)[:-1]]).astype(np.int64), klen,
                         np.concatenate([[0], np.cumsum(alen)[:-1]]).astype(np.int64), alen], axis=1)
        flat_kids = [j for k in self.kids for j in k]
        return Program(np.ascontiguousarray(ints), np.array(flat_kids or [0], dtype=np.int64),
                       np.array(self.par), np.concatenate(list(self.aux) + [np.zeros(1)]))


def _describe(t: Trajectory) -> tuple[int | None, list[float], list[Trajectory], np.ndarray]:
    """(kind, scalar parameters, children, variable data) of one node; kind None if unknown.
    Exact type checks: a subclass may change the formulas, so it is not compiled."""
    none = np.zeros(0)
    typ = type(t)
    if typ is Hold:
        return HOLD, list(np.asarray(t.point, dtype=float)), [], none
    if typ is StraightWithStop:
        return SWS, [*t.start_m, *t._dir, t.speed_mps, t.t0_s, t._t_brake, t._brake_s,  # type: ignore[attr-defined]
                     t._dist], [], none  # type: ignore[attr-defined]
    if typ is OffsetBump:
        return BUMP, [*np.asarray(t.offset_m, dtype=float), t.rise_start_s, t.fall_start_s, t.accel_s,
                      t.cruise_s], [t.base], none
    if typ is Blend:
        return BLEND, [t.t0_s, t.duration_s], [t.old, t.new], none
    if typ is RampBlend:
        return RAMPBLEND, [t.t0_s, t.accel_s, t.cruise_s, t.duration_s], [t.old, t.new], none
    if typ is Flee and np.isfinite(t.stop_s):  # an escape with its stop (quadrotor braking): generic search
        return None, [], [], none
    if typ is Flee:
        dv = np.asarray(t.v1_mps, dtype=float) - np.asarray(t.v0_mps, dtype=float)
        return FLEE, [*np.asarray(t.p0_m, dtype=float), *np.asarray(t.v0_mps, dtype=float), *dv, t.t0_s,
                      t.ramp_s], [], none
    if typ is TimeWarp:
        return WARP, [t.shift_s, t.delay_s, t.ramp_start_s, t.accel_s, t.cruise_s], [t.base], none
    if typ is Rejoin:
        return REJOIN, [t.t0_s, t.duration_s], [t.target], t._coeff()
    if typ is Polyline:
        pts = np.asarray(t.points, dtype=float)
        times, dirs = t._times, t._dirs  # type: ignore[attr-defined]
        return POLYLINE, [t.speed_mps, len(pts), len(dirs)], [], np.concatenate(
            [pts.ravel(), np.asarray(times, dtype=float), np.asarray(dirs, dtype=float).ravel()])
    # Piecewise grows in place (a flattened copy would go stale); other classes are unknown here
    return None, [], [], none


_CACHE: dict[int, tuple[Trajectory, Program | None]] = {}
_CACHE_MAX = 256


def program(traj: Trajectory) -> Program | None:
    """The flattened form of traj (cached per object: curves are immutable), or None."""
    hit = _CACHE.get(id(traj))
    if hit is not None and hit[0] is traj:
        return hit[1]
    if not HAVE_NUMBA:
        return None
    b = _Builder()
    prog = b.build() if b.add(traj) is not None else None
    if prog is not None and not _agrees(traj, prog):
        prog = None  # a curve class whose formula changed without this module: the generic search
    if len(_CACHE) >= _CACHE_MAX:
        _CACHE.pop(next(iter(_CACHE)))
    _CACHE[id(traj)] = (traj, prog)  # the reference keeps id(traj) from being reused
    return prog


def _agrees(traj: Trajectory, prog: Program) -> bool:
    """A guard against drift between the node formulas here and model/trajectory.py: the
    compiled positions must equal Trajectory.position (to 1e-9 m) on a grid and around every
    parameter value that may be a break time of a node (one vector evaluation per new plan)."""
    cand = prog.par.ravel()
    cand = cand[(cand > -1.0) & (cand < 100.0)]
    ts = np.concatenate([np.linspace(-1.0, 30.0, 63), cand - 1e-3, cand, cand + 1e-3])
    want = traj.position(ts)
    err = np.abs(positions(prog, ts) - want)
    return bool(np.all(err <= 1e-9 * (1.0 + np.abs(want))))


_PSET_CACHE: dict[int, tuple[PredictionSet, np.ndarray | None]] = {}


def pset_params(pset: PredictionSet) -> np.ndarray | None:
    """[kind, centre(3), sample time, v_max, r0, velocity(3), a_max] of a compiled set, or None
    (cached per set object: the sets are frozen)."""
    hit = _PSET_CACHE.get(id(pset))
    if hit is not None and hit[0] is pset:
        return hit[1]
    out = None
    if type(pset) is SpeedBall:
        c = np.asarray(pset.centre_m, dtype=float).reshape(3)
        out = np.array([0.0, *c, pset.sample_time_s, pset.v_max_mps, pset.radius0_m, 0.0, 0.0, 0.0, 0.0])
    elif type(pset) is AccelBall:
        c = np.asarray(pset.centre_m, dtype=float).reshape(3)
        v = np.asarray(pset.velocity_mps, dtype=float).reshape(3)
        out = np.array([1.0, *c, pset.sample_time_s, pset.v_max_mps, pset.radius0_m, *v, pset.a_max_mps2])
    if len(_PSET_CACHE) >= _CACHE_MAX:
        _PSET_CACHE.pop(next(iter(_PSET_CACHE)))
    _PSET_CACHE[id(pset)] = (pset, out)  # the reference keeps id(pset) from being reused
    return out


# ------------------------------------------------------------------ kernels
# Constants of the kernels (numba freezes global arrays into the compiled code).
_SC = np.ascontiguousarray(_S_COEF[0])  # smoothstep, Horner order
_IC = np.ascontiguousarray(_S_INT_COEF)  # its integral
_HERM = np.ascontiguousarray(_HERMITE)  # row j: the Hermite basis polynomial j, tau^0 .. tau^9


@njit
def _ramp0(t, start, accel, cruise):
    """smooth_ramp(t, start, accel, cruise, 0) on floats (the same operations)."""
    s1 = (t - start) / accel
    s2 = s1 - cruise / accel
    k = accel / cruise
    return k * (_integral(s1, _IC) - _integral(s2, _IC))


@njit
def _f(prog, ps, thr, shift, t, tim, pos):
    """(dist(w_F(t), P_L(t)) - thr) - shift, as the numpy event functions compute it; the plan's
    position at t is left in pos[0] (tim, pos: scratch, one row per node).

    The node formulas are written here, not in a kernel of their own: numba re-optimises a callee's
    code inside every caller's module, so each compiled layer between the formulas and _crossing
    cost its own copy on a first use."""
    ints, kids, par, aux = prog
    n = ints.shape[0]
    tim[0] = t
    for i in range(n):  # times, top down (a time warp re-times its subtree)
        ti = tim[i]
        if ints[i, 0] == WARP:
            ti = (ti - par[i, 0]) - par[i, 1] * _ramp0(ti, par[i, 2], par[i, 3], par[i, 4])
        for q in range(ints[i, 2]):
            tim[kids[ints[i, 1] + q]] = ti
    for i in range(n - 1, -1, -1):  # positions, bottom up (children have larger indices)
        k = ints[i, 0]
        ti = tim[i]
        if k == HOLD:
            for c in range(3):
                pos[i, c] = par[i, c]
        elif k == SWS:
            v, t0, tb, T, dist = par[i, 6], par[i, 7], par[i, 8], par[i, 9], par[i, 10]
            s = (ti - tb) / T
            if ti < tb:
                arc = v * (ti - t0)
            else:
                arc = v * (tb - t0) + v * T * (s - _integral(s, _IC))
            if arc > dist:
                arc = dist
            for c in range(3):
                pos[i, c] = arc * par[i, 3 + c] + par[i, c]
        elif k == BUMP:
            b = kids[ints[i, 1]]
            beta = _ramp0(ti, par[i, 3], par[i, 5], par[i, 6]) - _ramp0(ti, par[i, 4], par[i, 5], par[i, 6])
            for c in range(3):
                pos[i, c] = pos[b, c] + beta * par[i, c]
        elif k == BLEND or k == RAMPBLEND:
            old, new = kids[ints[i, 1]], kids[ints[i, 1] + 1]
            dur = par[i, 1] if k == BLEND else par[i, 3]
            s = (ti - par[i, 0]) / dur
            if s >= 1.0:
                for c in range(3):
                    pos[i, c] = pos[new, c]
            elif s <= 0.0:
                for c in range(3):
                    pos[i, c] = pos[old, c]
            else:
                w = _step(s, _SC, 0) if k == BLEND else _ramp0(ti, par[i, 0], par[i, 1], par[i, 2])
                for c in range(3):
                    pos[i, c] = pos[old, c] + w * (pos[new, c] - pos[old, c])
        elif k == FLEE:
            dt = ti - par[i, 9]
            g = par[i, 10] * _integral(dt / par[i, 10], _IC)
            for c in range(3):
                pos[i, c] = (par[i, c] + dt * par[i, 3 + c]) + g * par[i, 6 + c]
        elif k == WARP:  # base(sigma(t)): the child was evaluated at sigma(t)
            b = kids[ints[i, 1]]
            for c in range(3):
                pos[i, c] = pos[b, c]
        elif k == REJOIN:
            tau = (ti - par[i, 0]) / par[i, 1]
            if tau >= 1.0:
                tg = kids[ints[i, 1]]
                for c in range(3):
                    pos[i, c] = pos[tg, c]
            else:
                x = tau if tau > 0.0 else 0.0
                o = ints[i, 3]
                for c in range(3):
                    pos[i, c] = 0.0
                for j in range(10):
                    acc = _HERM[j, 9]
                    for m in range(8, -1, -1):
                        acc = _HERM[j, m] + acc * x
                    for c in range(3):
                        pos[i, c] += acc * aux[o + 3 * j + c]
        elif k == POLYLINE:
            o, m, nd = ints[i, 3], int(par[i, 1]), int(par[i, 2])
            if nd == 0:
                for c in range(3):
                    pos[i, c] = aux[o + c]
            else:
                to = o + 3 * m
                do = to + m
                j = 0  # searchsorted(times, t, "right") - 1, clipped to [0, nd - 1]
                while j + 1 < m and aux[to + j + 1] <= ti:
                    j += 1
                if j > nd - 1:
                    j = nd - 1
                if ti >= aux[to + m - 1]:
                    for c in range(3):
                        pos[i, c] = aux[o + 3 * (m - 1) + c]
                else:
                    step = par[i, 0] * (ti - aux[to + j])
                    for c in range(3):
                        pos[i, c] = aux[o + 3 * j + c] + aux[do + 3 * j + c] * step


    dx, dy, dz = pos[0, 0] - ps[1], pos[0, 1] - ps[2], pos[0, 2] - ps[3]
    tau = t - ps[4]
    if tau < 0.0:
        tau = 0.0
    d = math.sqrt(dx * dx + dy * dy + dz * dz) - (ps[6] + ps[5] * tau)
    if ps[0] == 1.0:  # AccelBall: the larger of the two balls' distances
        ex = pos[0, 0] - (ps[1] + tau * ps[7])
        ey = pos[0, 1] - (ps[2] + tau * ps[8])
        ez = pos[0, 2] - (ps[3] + tau * ps[9])
        d2 = math.sqrt(ex * ex + ey * ey + ez * ez) - (ps[6] + 0.5 * ps[10] * tau ** 2)
        if d2 > d:
            d = d2
    if d < 0.0:
        d = 0.0
    return (d - thr) - shift


@njit
def _crossing(ints, kids, par, aux, ps, thr, shift, lip, t0, t1, grid, resolution, pts):
    """model/events.first_crossing on the compiled f; nan for "no crossing".

    With rows in pts (m, 4) it only evaluates: the plan's position at pts[i, 0] into pts[i, 1:4]
    (for `positions`; one kernel instead of a second caller of the node formulas, see _f)."""
    prog = (ints, kids, par, aux)
    tim, pos = np.empty(ints.shape[0]), np.empty((ints.shape[0], 3))
    if pts.shape[0] > 0:
        for i in range(pts.shape[0]):
            _f(prog, ps, thr, shift, pts[i, 0], tim, pos)
            for c in range(3):
                pts[i, 1 + c] = pos[0, c]
        return np.nan
    if t1 < t0:
        return np.nan
    v0 = _f(prog, ps, thr, shift, t0, tim, pos)
    if v0 <= 0.0:
        return t0
    L = lip if lip > 1e-12 else 1e-12
    a = t0
    fa = v0
    span = min(max(fa / L * 4.0, 2.0), t1 - t0)
    ts = np.empty(grid + 1)
    fs = np.empty(grid + 1)
    cap = 64 * (grid + 16)
    slo, sflo, shi, sfhi = np.empty(cap), np.empty(cap), np.empty(cap), np.empty(cap)
    sub, fsub = np.empty(17), np.empty(17)
    found = False
    lo = hi = 0.0
    while a < t1:
        b = min(a + span, t1)
        step = (b - a) / grid
        for i in range(grid + 1):
            ts[i] = i * step + a
        ts[grid] = b
        fs[0] = fa
        for i in range(1, grid + 1):
            fs[i] = _f(prog, ps, thr, shift, ts[i], tim, pos)
        # _first_in_cells: the first cell that is not certified free, then the stack
        found = False
        lo = flo = hi = fhi = 0.0
        i0 = grid
        for i in range(grid):
            if not (fs[i] > 0.0 and fs[i + 1] > 0.0 and fs[i] + fs[i + 1] > L * (ts[i + 1] - ts[i])):
                i0 = i
                break
        top = 0
        for i in range(grid - 1, i0 - 1, -1):  # pushed in reverse: the earliest cell on top
            slo[top], sflo[top], shi[top], sfhi[top] = ts[i], fs[i], ts[i + 1], fs[i + 1]
            top += 1
        while top > 0:
            top -= 1
            clo, cflo, chi, cfhi = slo[top], sflo[top], shi[top], sfhi[top]
            if cflo <= 0.0:
                lo, flo, hi, fhi = clo, cflo, clo, cflo
                found = True
                break
            if cfhi <= 0.0:
                lo, flo, hi, fhi = clo, cflo, chi, cfhi
                found = True
                break
            if cflo + cfhi > L * (chi - clo):
                continue
            if chi - clo <= resolution:
                lo, flo, hi, fhi = clo, cflo, chi, cfhi
                found = True
                break
            if top + 16 > cap:  # cannot happen for resolution >= 1e-12 s; stay conservative
                lo, flo, hi, fhi = clo, cflo, chi, cfhi
                found = True
                break
            st = (chi - clo) / 16
            for q in range(17):
                sub[q] = q * st + clo
            sub[16] = chi
            fsub[0], fsub[16] = cflo, cfhi
            for q in range(1, 16):
                fsub[q] = _f(prog, ps, thr, shift, sub[q], tim, pos)
            for q in range(15, -1, -1):
                slo[top], sflo[top], shi[top], sfhi[top] = sub[q], fsub[q], sub[q + 1], fsub[q + 1]
                top += 1
        if found:
            if flo <= 0.0:
                return lo
            if fhi > 0.0:
                j = -1
                for q in range(1, 9):
                    pq = hi + resolution * q
                    if _f(prog, ps, thr, shift, pq, tim, pos) <= 0.0:
                        j = q
                        break
                if j < 0:
                    return lo
                lo, hi = (hi if j == 1 else hi + resolution * (j - 1)), hi + resolution * j
            break
        a, fa = b, fs[grid]
        span = min(max(span * 4.0, fa / L * 4.0), 60.0)
    if not found:
        return np.nan
    # model/events._refine_root on [lo, hi]: 64-way bracketing, then linear interpolation (here, not
    # in a kernel of its own: one copy of _f's code fewer to compile, see _f)
    for _ in range(6):
        if hi - lo <= 1e-7:
            break
        st = (hi - lo) / 64
        prev = lo
        first = -1
        for q in range(65):
            tq = hi if q == 64 else q * st + lo
            if _f(prog, ps, thr, shift, tq, tim, pos) <= 0.0:
                first = q
                break
            prev = tq
        if first <= 0:
            return lo
        lo, hi = prev, (hi if first == 64 else first * st + lo)
    while hi - lo > 1e-7:  # bisection where events.py falls back to brentq (never in practice)
        mid = 0.5 * (lo + hi)
        if _f(prog, ps, thr, shift, mid, tim, pos) <= 0.0:
            hi = mid
        else:
            lo = mid
    flo = _f(prog, ps, thr, shift, lo, tim, pos)
    fhi = _f(prog, ps, thr, shift, hi, tim, pos)
    if flo <= 0.0:
        return lo
    return min(max(lo + (hi - lo) * flo / (flo - fhi), lo), hi)


_NO_SET = np.zeros(11)  # a SpeedBall at the origin: positions ignore the set's distance
_NO_PTS = np.zeros((0, 4))  # no rows: _crossing searches


def positions(prog: Program, ts: np.ndarray) -> np.ndarray:
    """The compiled positions at ts (for tests against Trajectory.position)."""
    ts = np.ascontiguousarray(ts, dtype=float).reshape(-1)
    pts = np.zeros((len(ts), 4))
    pts[:, 0] = ts
    if len(ts):
        _crossing(prog.ints, prog.kids, prog.par, prog.aux, _NO_SET, 0.0, 0.0, 1.0, 0.0, 0.0, 1, 1e-9, pts)
    return np.ascontiguousarray(pts[:, 1:])


def crossing(prog: Program, pset: np.ndarray, threshold_m: float, shift_m: float, lipschitz: float,
             t0_s: float, t1_s: float, *, grid: int = 64, resolution_s: float = 1e-9) -> float | None:
    """First t in [t0, t1] with (dist(w_F(t), P_L(t)) - threshold) - shift <= 0, or None."""
    res = _crossing(prog.ints, prog.kids, prog.par, prog.aux, pset, float(threshold_m), float(shift_m),
                    float(lipschitz), float(t0_s), float(t1_s), int(grid), float(resolution_s), _NO_PTS)
    return None if math.isnan(res) else float(res)
