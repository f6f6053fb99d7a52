"""The kernels rewritten for a cheaper first use compute what they computed before, bit for bit.

Session 9 (issue 11 item 7) cut numba's first-use compile time: model/compiled_crossing.py's node
formulas moved from `_position` into `_f`, `_refine` and `_positions` into `_crossing` (numba
re-optimises a callee's code in every caller, so fewer layers compile fewer copies), and
model/trajectory_jet.py's leaf kernels form their smoothstep arguments in element loops instead of
array expressions. Below are the previous kernels, verbatim, run as plain Python (the same IEEE
operations in the same order; they call the same compiled smoothstep helpers), except that the
AccelBall radius's `tau ** 2` is written `tau * tau`: numba lowers a float to a literal integer power
by multiplication, where Python would call pow(). The new compiled kernels must agree exactly.
"""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest
from ebca.model import compiled_crossing as cc
from ebca.model import trajectory_jet as tj
from ebca.model.compiled_crossing import (
    _HERM,
    _IC,
    _SC,
    BLEND,
    BUMP,
    FLEE,
    HOLD,
    POLYLINE,
    RAMPBLEND,
    REJOIN,
    SWS,
    WARP,
)
from ebca.model.prediction import AccelBall, SpeedBall
from ebca.model.smooth_kernels import _integral, _step
from hypothesis import given, settings
from hypothesis import strategies as st

from .test_engine_caches import _plans, _vec

pytestmark = pytest.mark.skipif(not cc.HAVE_NUMBA, reason="numba not installed: nothing compiled to compare")


# ------------------------------------------------------------ the previous event-search kernels
def _ramp0(t, start, accel, cruise):
    """smooth_ramp(t, start, accel, cruise, 0) on floats (the same operations)."""
    s1 = (t - start) / accel
    s2 = s1 - cruise / accel
    k = accel / cruise
    return k * (_integral(s1, _IC) - _integral(s2, _IC))


def _position(ints, kids, par, aux, t, tim, pos):
    """Position of node 0 at time t into pos[0]; tim/pos are scratch (one row per node)."""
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


def _f(prog, ps, thr, shift, t, tim, pos):
    """(dist(w_F(t), P_L(t)) - thr) - shift, as the numpy event functions compute it."""
    ints, kids, par, aux = prog
    _position(ints, kids, par, aux, t, tim, pos)
    dx, dy, dz = pos[0, 0] - ps[1], pos[0, 1] - ps[2], pos[0, 2] - ps[3]
    tau = t - ps[4]
    if tau < 0.0:
        tau = 0.0
    d = math.sqrt(dx * dx + dy * dy + dz * dz) - (ps[6] + ps[5] * tau)
    if ps[0] == 1.0:  # AccelBall: the larger of the two balls' distances
        ex = pos[0, 0] - (ps[1] + tau * ps[7])
        ey = pos[0, 1] - (ps[2] + tau * ps[8])
        ez = pos[0, 2] - (ps[3] + tau * ps[9])
        d2 = math.sqrt(ex * ex + ey * ey + ez * ez) - (ps[6] + 0.5 * ps[10] * tau * tau)
        if d2 > d:
            d = d2
    if d < 0.0:
        d = 0.0
    return (d - thr) - shift


def _crossing(ints, kids, par, aux, ps, thr, shift, lip, t0, t1, grid, resolution):
    """model/events.first_crossing on the compiled f; nan for "no crossing"."""
    prog = (ints, kids, par, aux)
    tim, pos = np.empty(ints.shape[0]), np.empty((ints.shape[0], 3))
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
            return _refine(prog, ps, thr, shift, lo, hi, tim, pos)
        a, fa = b, fs[grid]
        span = min(max(span * 4.0, fa / L * 4.0), 60.0)
    return np.nan


def _refine(prog, ps, thr, shift, lo, hi, tim, pos):
    """model/events._refine_root: 64-way bracketing, then linear interpolation."""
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




def _old_positions(prog, ts):
    n = prog.ints.shape[0]
    tim, pos = np.empty(n), np.empty((n, 3))
    out = np.empty((len(ts), 3))
    for i, t in enumerate(ts):
        _position(prog.ints, prog.kids, prog.par, prog.aux, float(t), tim, pos)
        out[i] = pos[0]
    return out


def _same(a, b) -> bool:
    return bool(np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True))


@settings(max_examples=40, deadline=None)
@given(_plans(), st.lists(st.floats(-1.0, 12.0), min_size=1, max_size=30))
def test_compiled_positions_equal_the_previous_kernel_bit_for_bit(plan, ts):
    prog = cc.program(plan)
    assert prog is not None
    t = np.array(ts)
    assert _same(cc.positions(prog, t), _old_positions(prog, t))


@settings(max_examples=30, deadline=None)
@given(_plans(), _vec, st.floats(0.0, 3.0), st.floats(0.2, 2.0), st.floats(0.3, 3.0), st.booleans(),
       st.floats(-0.5, 0.5), st.sampled_from([1e-9, 1e-6]))
def test_compiled_search_equals_the_previous_kernel_bit_for_bit(plan, centre, t_from, v_l, threshold, accel,
                                                                shift, resolution):
    pset = (AccelBall(centre, t_from, v_l, centre * 0.3, 2.0) if accel else SpeedBall(centre, t_from, v_l))
    prog, ps = cc.program(plan), cc.pset_params(pset)
    lip = 6.0 + pset.growth_rate_bound(10.0)
    got = cc.crossing(prog, ps, threshold, shift, lip, t_from, 10.0, resolution_s=resolution)
    want = _crossing(prog.ints, prog.kids, prog.par, prog.aux, ps, threshold, shift, lip, t_from, 10.0, 64,
                     resolution)
    assert (got is None) == math.isnan(want)
    if got is not None:
        assert got == want, (got, want)


# ------------------------------------------------------------ the previous trajectory_jet leaves
def _old_flee(t, t0, ramp, p0, v0, dv, pw, K, coef, first):
    n = t.shape[0]
    out = np.empty((K, n, 3))
    S = tj._smoothstep_jet_kernel((t - t0) / ramp, coef, first)
    for i in range(n):
        dt = t[i] - t0
        for c in range(3):
            out[0, i, c] = p0[c] + dt * v0[c] + (ramp * S[5, i]) * dv[c]
            if K > 1:
                out[1, i, c] = v0[c] + S[0, i] * dv[c]
            for o in range(2, K):
                out[o, i, c] = (S[o - 1, i] / pw[o - 1]) * dv[c]
    return out


def _old_straight(t, t0, tb, T, v, dist, direction, start, pw, K, coef, first):
    n = t.shape[0]
    out = np.empty((K, n, 3))
    s = (t - tb) / T
    S = tj._smoothstep_jet_kernel(s, coef, first)
    vt = v * T
    v_tb = v * (tb - t0)
    for i in range(n):
        if t[i] < tb:
            arc = v * (t[i] - t0)
        else:
            arc = v_tb + vt * (s[i] - S[5, i])
        arc = min(arc, dist)
        for c in range(3):
            out[0, i, c] = arc * direction[c] + start[c]
        if K > 1:
            a1 = v * (1.0 - S[0, i])
            for c in range(3):
                out[1, i, c] = a1 * direction[c]
        for o in range(2, K):
            ao = -v * S[o - 1, i] / pw[o - 1]
            for c in range(3):
                out[o, i, c] = ao * direction[c]
    return out


def _old_ramp_rows(t, start, accel, cruise, pw, K, coef, first):
    s1 = (t - start) / accel
    s2 = s1 - cruise / accel
    kk = accel / cruise
    a = tj._smoothstep_jet_kernel(s1, coef, first)
    b = tj._smoothstep_jet_kernel(s2, coef, first)
    n = t.shape[0]
    out = np.empty((K, n))
    for i in range(n):
        out[0, i] = kk * (a[5, i] - b[5, i])
        for o in range(1, K):
            out[o, i] = kk * (a[o - 1, i] - b[o - 1, i]) / pw[o]
    return out


_t = st.floats(-2.0, 10.0) | st.sampled_from([0.0, 1.0, 2.5, 1e-300, -1e-300])


@settings(max_examples=60, deadline=None)
@given(st.lists(_t, min_size=1, max_size=30), st.floats(-1.0, 4.0), st.floats(0.01, 2.0),
       st.floats(0.05, 3.0), st.floats(0.0, 20.0), _vec, _vec, _vec, st.integers(1, 5))
def test_jet_leaves_equal_the_previous_kernels_bit_for_bit(ts, t0, T, cruise, dist, a, b, c, K):
    t = np.array(ts)
    pw = np.array([T**k for k in range(K)])
    co, fi = tj._COEF, tj._FIRST
    args = (t, t0, T, a, b, c, pw, K, co, fi)
    assert _same(tj._flee_kernel(*args), _old_flee(*args))
    args = (t, t0, t0 + cruise, T, 1.3, dist, a, b, pw, K, co, fi)
    assert _same(tj._straight_kernel(*args), _old_straight(*args))
    args = (t, t0, T, cruise, pw, K, co, fi)
    assert _same(tj._ramp_rows(*args), _old_ramp_rows(*args))


# ------------------------------------------------ the parallel warm-up of a cold cache (jit_warm)
def _python(code: str, env: dict | None = None) -> str:
    import os
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600,
                          env=dict(os.environ, **(env or {})))
    assert done.returncode == 0, done.stderr
    return done.stdout.strip().splitlines()[-1]


_RUN_PAPER_3 = """
import json
from ebca.model import jit_warm
from ebca.model.simulator import simulate
from ebca.model.spec import load_spec
from ebca.spec import SCENARIOS
from numba.core.dispatcher import Dispatcher
jit_warm._dispatchers_ok(), jit_warm.cold_groups()  # imports every kernel module
import importlib
mods = ("compiled_crossing", "trajectory_jet", "planner_kernels", "smooth_kernels", "controller", "flatness",
        "quadrotor", "reference_filter")
disp = {f"{m}.{n}": d for m in mods for n, d in vars(importlib.import_module("ebca.model." + m)).items()
        if isinstance(d, Dispatcher)}
def snapshot():
    return {k: sorted(map(str, d.overloads)) for k, d in disp.items()}
"""


@pytest.mark.parametrize("name", ["paper-3", "paper-3-quad"])
def test_the_warm_list_is_what_a_run_dispatches(name):
    """Every listed (kernel, types) is dispatched by `simulate NAME` (a fresh process that
    compiles lazily then holds it), and after compiling the list a run dispatches nothing new: a
    kernel whose call types changed, or a new kernel, fails here, not silently on a first use."""
    quad = name.endswith("quad")
    lazy = _python(_RUN_PAPER_3 + f"""
simulate(load_spec(SCENARIOS / "{name}.toml"))
print(json.dumps([f"{{m}}.{{n}}" for g in jit_warm.groups({quad}) for m, n, t in g
                  if jit_warm.argtypes(t) not in jit_warm._dispatcher(m, n).overloads]))
""")
    assert json.loads(lazy) == [], "listed but not dispatched by the run with these types"
    listed = _python(_RUN_PAPER_3 + f"""
for i in range(len(jit_warm.groups({quad}))):
    jit_warm.compile_group(i, {quad})
before = snapshot()
simulate(load_spec(SCENARIOS / "{name}.toml"))
after = snapshot()
print(json.dumps({{"new": {{k: v for k, v in after.items() if v != before[k]}},
                  "cold": jit_warm.cold_groups({quad}), "start": repr(jit_warm.start({quad}))}}))
""", env={"EBCA_JIT_WARM": "always"})
    got = json.loads(listed)
    assert got["new"] == {}, "dispatched by the run but missing from jit_warm's groups"
    assert got["cold"] == [] and got["start"] == "None"  # warm: no child
    assert jit_warm_uses_quadrotor(name) == quad


_SWEEP_24 = """
from ebca.proofs.coverage import budget_grid
from ebca.proofs.exhaustive import sweep
spec = load_spec(SCENARIOS / "paper-3.toml")
b = budget_grid(spec, runs=24)
def run_sweep():
    sweep(spec, b, workers=1, advs=b.adversaries)  # `ebca check paper-3 --budget 24`'s cases, in-process
"""


def test_the_sweep_list_is_what_a_check_sweep_dispatches():
    """`ebca check`'s warm-up (groups(sweep=True)) covers its sweep: SWEEP_GROUPS's kernels are
    dispatched by the cases of `check paper-3 --budget 24` with the listed types (lazily, in a fresh
    process), and after compiling the list the same sweep dispatches nothing new."""
    lazy = _python(_RUN_PAPER_3 + _SWEEP_24 + """
run_sweep()
print(json.dumps([f"{m}.{n}" for g in jit_warm.SWEEP_GROUPS for m, n, t in g
                  if jit_warm.argtypes(t) not in jit_warm._dispatcher(m, n).overloads]))
""")
    assert json.loads(lazy) == [], "listed for the sweep but not dispatched by it with these types"
    listed = _python(_RUN_PAPER_3 + _SWEEP_24 + """
for i in range(len(jit_warm.groups(False, True))):
    jit_warm.compile_group(i, False, True)
before = snapshot()
run_sweep()
after = snapshot()
print(json.dumps({k: v for k, v in after.items() if v != before[k]}))
""")
    assert json.loads(listed) == {}, "dispatched by the sweep but missing from jit_warm's groups"


def jit_warm_uses_quadrotor(name: str) -> bool:
    from ebca.model import jit_warm
    from ebca.spec import SCENARIOS

    return jit_warm.uses_quadrotor(SCENARIOS / f"{name}.toml")


def test_child_order_puts_the_tables_and_their_kernels_first():
    """With TABLES to do, the child takes the kernels the tables fly, then the tables, then the rest
    in the main process's order (each once); without, the main's order unchanged."""
    from ebca.model import jit_warm

    n = len(jit_warm.groups(True))
    todo = list(range(n)) + [jit_warm.TABLES]
    order = jit_warm.child_order(todo, True)
    assert sorted(map(str, order)) == sorted(map(str, todo))
    k = order.index(jit_warm.TABLES)
    assert {jit_warm.groups(True)[i][0][1] for i in order[:k]} == set(jit_warm._TABLE_KERNELS)
    assert order[k + 1:] == [i for i in todo if i not in order[:k + 1]]
    assert jit_warm.child_order(list(range(n)), True) == list(range(n))
    assert jit_warm.groups(True)[: len(jit_warm.GROUPS)] == jit_warm.GROUPS  # the main's order: quad last


def test_warm_tables_compute_every_table_a_quadrotor_run_reads(tmp_path):
    """warm_tables on an empty disk cache writes the tables; a run after it (the same process)
    writes no new one, and tables_wanted then says no (yes before; never for a point mass or
    without a disk cache)."""
    got = json.loads(_python("""
import json, os
from ebca.model import jit_warm
from ebca.model.simulator import simulate
from ebca.model.spec import load_spec
from ebca.spec import SCENARIOS
quad, point = SCENARIOS / "paper-3-quad.toml", SCENARIOS / "paper-3.toml"
folder = os.environ["EBCA_CACHE_DIR"]
before = jit_warm.tables_wanted(quad), jit_warm.tables_wanted(point)
jit_warm.warm_tables(quad)
warmed = sorted(os.listdir(folder))
after = jit_warm.tables_wanted(quad)
simulate(load_spec(quad))
print(json.dumps({"before": before, "warmed": warmed, "after": after, "ran": sorted(os.listdir(folder))}))
""", env={"EBCA_CACHE_DIR": str(tmp_path / "tables")}))
    assert got["before"] == [True, False] and got["after"] is False
    assert {n.split("-")[0] for n in got["warmed"]} >= {"controller_design", "tracking_bound", "leader_bound"}
    assert got["ran"] == got["warmed"], "the run read a table warm_tables did not compute"
    off = _python("from ebca.model import jit_warm; from ebca.spec import SCENARIOS; "
                  "print(jit_warm.tables_wanted(SCENARIOS / 'paper-3-quad.toml'))",
                  env={"EBCA_CACHE_DIR": "off"})
    assert off == "False"


def test_parallel_warm_up_fills_an_empty_cache_and_leaves_no_process(tmp_path):
    """On an empty NUMBA_CACHE_DIR: every group is cold; the child, run alone, caches the group it
    is given; start/finish cache the others (whoever claims them) and the child has exited; cancel
    stops a child in the middle of a compile; claims are removed."""
    got = json.loads(_python("""
import json, os, subprocess, sys, tempfile
from ebca.model import jit_warm
n = len(jit_warm.GROUPS)
cold0 = jit_warm.cold_groups()
herm = next(i for i, g in enumerate(jit_warm.GROUPS) if g[0][1] == "hermite_basis_into")
smooth = next(i for i, g in enumerate(jit_warm.GROUPS) if g[0][0] == "smooth_kernels")
folder = tempfile.mkdtemp()
rc = subprocess.run([sys.executable, "-m", "ebca.model.jit_warm", folder, str(os.getpid()),
                     jit_warm.__file__, str(herm), "point"]).returncode
child_cached = herm not in jit_warm.cold_groups()
warm = jit_warm.start(only=[smooth, herm])
todo = warm.todo
jit_warm.finish(warm)
stopped = jit_warm.start(only=[0])
jit_warm.cancel(stopped)
print(json.dumps({"cold0": cold0, "n": n, "rc": rc, "child_cached": child_cached, "todo": todo,
                  "smooth": smooth, "rc2": warm.child.returncode, "gone": not os.path.exists(warm.folder),
                  "cold": jit_warm.cold_groups(), "killed": stopped.child.returncode is not None,
                  "gone2": not os.path.exists(stopped.folder)}))
""", env={"NUMBA_CACHE_DIR": str(tmp_path), "EBCA_JIT_WARM": "always"}))
    assert got["cold0"] == list(range(got["n"]))
    assert got["rc"] == 0 and got["child_cached"]
    assert got["todo"] == [got["smooth"]] and got["rc2"] == 0 and got["gone"]
    assert got["smooth"] not in got["cold"] and got["cold"] and 0 in got["cold"]
    assert got["killed"] and got["gone2"]


def test_a_first_use_spawns_the_child_before_the_check_and_a_stamp_stops_that(tmp_path):
    """No stamp (a first use): the child is spawned before the main process's check, with "auto"
    (it checks the cache itself), and the warm-up fills the cache; finish writes the stamp, after
    which a start checks first and spawns nothing. Stamp removed on a warm cache: the early child is
    stopped and its claims removed, start returns None and writes the stamp again."""
    got = json.loads(_python("""
import json, os
from ebca.model import jit_warm
spawned = []
spawn = jit_warm._spawn
def spy(order, *a):
    w = spawn(order, *a)
    spawned.append((order, w))
    return w
jit_warm._spawn = spy
cold = jit_warm._probably_cold(False, False)
warm = jit_warm.start()
first = spawned[0][0] if spawned else None
jit_warm.finish(warm)
stamped = not jit_warm._probably_cold(False, False)
again = jit_warm.start()
n_after = len(spawned)
jit_warm._stamp(False, False).unlink()
lost = jit_warm.start()
early = spawned[-1][1] if len(spawned) > n_after else None
print(json.dumps({"cold": cold, "first": first, "rc": warm.child.returncode, "left": jit_warm.cold_groups(),
                  "stamped": stamped, "again": repr(again), "n_after": n_after, "lost": repr(lost),
                  "early_stopped": early is not None and early.child.poll() is not None,
                  "early_gone": early is not None and not os.path.exists(early.folder),
                  "restamped": not jit_warm._probably_cold(False, False)}))
""", env={"NUMBA_CACHE_DIR": str(tmp_path / "numba"), "EBCA_CACHE_DIR": str(tmp_path / "tables"),
          "EBCA_JIT_WARM": "always"}))
    assert got["cold"] and got["first"] == "auto" and got["rc"] == 0 and got["left"] == []
    assert got["stamped"] and got["again"] == "None" and got["n_after"] == 1
    assert got["lost"] == "None" and got["early_stopped"] and got["early_gone"] and got["restamped"]


def test_warm_up_stands_aside(monkeypatch, tmp_path):
    """No child when disabled, on an unwritable cache, or with nothing cold; a child whose parent
    is gone, or that finds another copy of ebca, claims nothing (the former removes the claims)."""
    from ebca.model import jit_warm

    assert not jit_warm._writable(str(tmp_path / "missing")) and jit_warm._writable(str(tmp_path))
    monkeypatch.setenv("EBCA_JIT_WARM", "0")
    assert jit_warm.start() is None
    monkeypatch.setenv("EBCA_JIT_WARM", "1")
    monkeypatch.setattr(jit_warm, "cold_groups", lambda *a: pytest.fail("no spare core: no cache read"))
    monkeypatch.setattr(jit_warm, "spare_cores", lambda: 0.0)
    assert jit_warm.start() is None
    monkeypatch.setenv("EBCA_JIT_WARM", "always")
    monkeypatch.setattr(jit_warm, "cold_groups", lambda *a: [0])
    monkeypatch.setattr(jit_warm, "_writable", lambda path: False)
    assert jit_warm.start() is None
    monkeypatch.setattr(jit_warm, "cold_groups", lambda *a: [])
    monkeypatch.setattr(jit_warm, "_writable", lambda path: True)
    assert jit_warm.start() is None
    claims = tmp_path / "claims"
    claims.mkdir()
    assert jit_warm._child([str(claims), "1", jit_warm.__file__, "0", "point"]) == 0  # not our parent:
    assert not claims.exists()  # it claims nothing and removes the orphaned claims folder
    claims.mkdir()
    assert jit_warm._child([str(claims), str(os.getppid()), str(tmp_path / "x.py"), "0", "quad"]) == 3
    assert list(claims.iterdir()) == []
    with pytest.raises(ValueError, match="unknown argument type"):
        jit_warm.argtypes(("f8[:,::2]",))
    import argparse

    from ebca import cli

    monkeypatch.setattr(jit_warm, "start", lambda **kw: pytest.fail("no warm-up without a local sweep"))
    for no_sweep, scheduler in ((True, None), (False, "tcp://127.0.0.1:1")):
        args = argparse.Namespace(no_sweep=no_sweep, scheduler=scheduler, spec="paper-3")
        assert cli._start_check_warm_up(args) is None
    monkeypatch.setattr(jit_warm, "start", lambda **kw: kw)  # a local sweep: spare core or not
    assert cli._start_check_warm_up(argparse.Namespace(no_sweep=False, scheduler=None, spec="paper-3")) == {
        "quad": False, "spare_only": False, "sweep": True}
    assert jit_warm.uses_quadrotor(tmp_path / "missing.toml") is False
    (tmp_path / "bad.toml").write_text("[follower\n")
    assert jit_warm.uses_quadrotor(tmp_path / "bad.toml") is False


# ------------------------------------ the warm-up's robustness: kills, Ctrl-C, no cache, same numbers
def _gone(pid: int) -> bool:
    """No such process, or a zombie (reaped by whoever adopted it)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] == "Z"
    except FileNotFoundError:
        return True


def _children(pid: int) -> list[int]:
    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    if int(f.read().rsplit(")", 1)[1].split()[1]) == pid:
                        out.append(int(entry))
            except (FileNotFoundError, ProcessLookupError):
                pass
    return out


def _wait_for(cond, timeout_s: float = 120.0) -> bool:
    import time

    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.05)
    return cond()


_linux = pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="reads /proc")


@_linux
def test_a_killed_child_claims_nothing_later_and_a_killed_run_leaves_nothing(tmp_path):
    """A child killed in the middle of its group: the run finishes without it, the folder is removed,
    and the next run (a new folder) takes the group again and caches it. A run killed by SIGKILL
    while its child compiles: the child dies too (PR_SET_PDEATHSIG) and removes the claims."""
    import signal
    import subprocess
    import sys

    tmp = tmp_path / "tmp"
    tmp.mkdir()
    env = {"NUMBA_CACHE_DIR": str(tmp_path / "numba"), "TMPDIR": str(tmp), "EBCA_JIT_WARM": "always"}
    got = json.loads(_python("""
import json, os, signal, time
from ebca.model import jit_warm
herm = next(i for i, g in enumerate(jit_warm.GROUPS) if g[0][1] == "hermite_basis_into")
warm = jit_warm.start(only=[herm])
while not os.path.exists(os.path.join(warm.folder, f"group-{herm}")):
    time.sleep(0.001)
os.kill(warm.child.pid, signal.SIGKILL)
jit_warm.finish(warm)  # main skips the claimed group; the dead child is waited for at once
again = jit_warm.start(only=[herm])
todo_again = again.todo if again else None
jit_warm.finish(again)
print(json.dumps({"rc": warm.child.returncode, "gone": not os.path.exists(warm.folder),
                  "new_folder": again is not None and again.folder != warm.folder,
                  "todo_again": todo_again, "herm": herm, "cold": jit_warm.cold_groups(),
                  "left": os.listdir(os.environ["TMPDIR"])}))
""", env=env))
    assert got["rc"] == -signal.SIGKILL and got["gone"] and got["left"] == []
    if got["todo_again"] is not None:  # (None: the killed child had cached the group already)
        assert got["new_folder"] and got["todo_again"] == [got["herm"]]
    assert got["herm"] not in got["cold"]

    # the run killed: its child (compiling the largest group, the event search) goes too
    code = """
import os, sys, time
from ebca.model import jit_warm
warm = jit_warm.start(only=[0])
print(warm.child.pid, warm.folder, flush=True)
time.sleep(600)
"""
    parent = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True,
                              env=dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba2"), TMPDIR=str(tmp),
                                       EBCA_JIT_WARM="always"))
    try:
        pid_s, folder = parent.stdout.readline().split()
        child = int(pid_s)
        assert _wait_for(lambda: os.path.exists(os.path.join(folder, "group-0")))  # compiling
        parent.kill()
        parent.wait()
        assert _wait_for(lambda: _gone(child)), "the child outlived its parent"
        assert _wait_for(lambda: not os.path.exists(folder)), "the claims were left behind"
    finally:
        parent.kill()
        parent.wait()


@_linux
def test_ctrl_c_during_a_cold_simulate_stops_the_child_and_removes_the_claims(tmp_path):
    """SIGINT to the foreground process group (what a terminal's Ctrl-C sends) while both processes
    compile: `ebca simulate` exits, its child is gone, no claims folder is left."""
    import signal
    import subprocess
    import sys

    tmp = tmp_path / "tmp"
    tmp.mkdir()
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"), EBCA_CACHE_DIR=str(tmp_path / "tables"),
               TMPDIR=str(tmp), EBCA_JIT_WARM="always")
    run = subprocess.Popen([sys.executable, "-m", "ebca", "simulate", "paper-3", "--quiet", "--out",
                            str(tmp_path / "out")], env=env, start_new_session=True,
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                           # as from a terminal: a suite started in the background by a
                           # non-interactive shell inherits SIGINT ignored, and Python keeps it so
                           preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        assert _wait_for(lambda: any(os.listdir(tmp / d) for d in os.listdir(tmp)), 300), "no claim made"
        kids = _children(run.pid)
        assert kids, "no warm-up child"
        os.killpg(run.pid, signal.SIGINT)
        _, err = run.communicate(timeout=300)
        assert run.returncode != 0, err  # interrupted (a traceback, or exit 130 if the CLI catches it)
        assert all(_wait_for(lambda k=k: _gone(k), 60) for k in kids)
        assert _wait_for(lambda: os.listdir(tmp) == [], 60), os.listdir(tmp)
    finally:
        if run.poll() is None:
            os.killpg(run.pid, signal.SIGKILL)
            run.wait()


def test_no_writable_cache_or_no_jit_means_no_child_and_one_warning(tmp_path):
    """numba with no folder it can cache into (here: only the NUMBA_CACHE_DIR locator, which is a
    file's child) compiles without a cache after one warning, and the warm-up stands aside; so it
    does under NUMBA_DISABLE_JIT."""
    import subprocess
    import sys

    (tmp_path / "file").write_text("")
    code = """
import json, warnings
warnings.simplefilter("always")
with warnings.catch_warnings(record=True) as caught:
    from ebca.model import jit_warm, _jit
    ok = jit_warm._dispatchers_ok(), jit_warm.cold_groups()  # imports every kernel module
    import numpy as np
    from ebca.model.smooth_kernels import smoothstep_into
    out = np.empty(3)
    smoothstep_into(np.array([0.0, 0.5, 1.0]), np.zeros(8) + 1.0, 0, out)
print(json.dumps({"start": repr(jit_warm.start()), "uncached": len(getattr(_jit, "_uncached", [])),
                  "warnings": [str(w.message) for w in caught if "no cache" in str(w.message)]}))
"""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "file" / "sub"),
               NUMBA_CACHE_LOCATOR_CLASSES="UserProvidedCacheLocator", EBCA_JIT_WARM="always")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=600)
    assert done.returncode == 0, done.stderr
    got = json.loads(done.stdout.strip().splitlines()[-1])
    assert got["start"] == "None" and got["uncached"] > 10 and len(got["warnings"]) == 1
    assert "compile in every process" in got["warnings"][0]
    nojit = _python("from ebca.model import jit_warm; print(repr(jit_warm.start()))",
                    env={"NUMBA_DISABLE_JIT": "1", "NUMBA_CACHE_DIR": str(tmp_path / "n"),
                         "EBCA_JIT_WARM": "always"})
    assert nojit == "None" and not (tmp_path / "n").exists()


_COLD_RUN = """
import json, sys
from ebca.model import jit_warm
import ebca.cli
seen, mine = [], []
start, compile_group = jit_warm.start, jit_warm.compile_group
def spy_start(*a, **k):
    warm = start(*a, **k)
    seen.append(None if warm is None else len(warm.todo))
    return warm
def spy_compile(i, quad=False, sweep=False):
    mine.append(i)
    compile_group(i, quad, sweep)
jit_warm.start, jit_warm.compile_group = spy_start, spy_compile
rc = ebca.cli.main(["simulate", sys.argv[1], "--quiet", "--out", sys.argv[2]])
print(json.dumps({"rc": rc, "todo": seen[0], "main_groups": mine}))
"""


@pytest.mark.parametrize("name", ["paper-3", "paper-3-quad"])
def test_outputs_are_byte_identical_with_and_without_the_child(tmp_path, name):
    """A cold `simulate` compiled by both processes, the same compiled by one, and a warm run: every
    output file (trace, events, summary, figures) byte for byte the same. For paper-3-quad the child
    also computes the tables (model/jit_warm.py TABLES) that the serial run computes itself."""
    import subprocess
    import sys

    def run(tag: str, cache: str, serial: bool) -> dict:
        env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / f"numba-{cache}"),
                   EBCA_CACHE_DIR=str(tmp_path / f"tables-{cache}"),
                   EBCA_JIT_WARM="0" if serial else "always")
        done = subprocess.run([sys.executable, "-c", _COLD_RUN, name, str(tmp_path / tag)], env=env,
                              capture_output=True, text=True, timeout=900)
        assert done.returncode == 0, done.stderr
        return json.loads(done.stdout.strip().splitlines()[-1])

    par, ser, warm = run("parallel", "a", False), run("serial", "b", True), run("warm", "a", False)
    assert par["rc"] == ser["rc"] == warm["rc"] == 0
    assert par["todo"] and len(par["main_groups"]) < par["todo"], "the child compiled nothing"
    assert ser["todo"] is None and warm["todo"] is None
    files = sorted(p.name for p in (tmp_path / "parallel").iterdir())
    assert files and files == sorted(p.name for p in (tmp_path / "serial").iterdir())
    for tag in ("serial", "warm"):
        for f in files:
            assert (tmp_path / "parallel" / f).read_bytes() == (tmp_path / tag / f).read_bytes(), (tag, f)
