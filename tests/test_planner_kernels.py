"""The planner's compiled scoring (model/planner_kernels.py) gives the numpy path's numbers.

Not close: equal, bit for bit, on generated geometries (follower lines, crossing leaders,
escapes, grounds and boxes) and candidate sets that include duplicates and capped clearances,
so `_pick` (which breaks ties by index) chooses the same candidate and the planner the same
plan whichever path ran. The numpy path (planner_kernels.enabled = False) is the reference.
"""

from __future__ import annotations

import math
from contextlib import contextmanager

import numpy as np
import pytest
from ebca.model import planner as pl
from ebca.model import planner_kernels as pk
from ebca.model.trajectory import Flee, Polyline, StraightWithStop, TimeWarp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

pytestmark = pytest.mark.skipif(not pk.HAVE_NUMBA, reason="the compiled path needs numba")
SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)


@contextmanager
def compiled(on: bool):
    old = pk.enabled
    pk.enabled = on
    try:
        yield
    finally:
        pk.enabled = old


@st.composite
def geometries(draw, escaping: bool = False):
    """(t_now, current, nominal, leader plan, limits): a follower line crossed by a leader."""
    ang = draw(st.floats(0.0, 2 * math.pi))
    length = draw(st.floats(3.0, 6.0))
    cruise = draw(st.floats(0.3, 0.7))
    start = np.array([0.0, 0.0, 1.0])
    dest = start + length * np.array([math.cos(ang), math.sin(ang), 0.0])
    nominal = StraightWithStop(start, dest, cruise, draw(st.floats(0.5, 2.0)))
    along = draw(st.floats(0.2, 0.9)) * length
    side = draw(st.sampled_from([-1.0, 1.0])) * draw(st.floats(1.0, 4.0))
    normal = np.array([-math.sin(ang), math.cos(ang), 0.0])
    cross = start + along * np.array([math.cos(ang), math.sin(ang), 0.0])
    lead0 = cross + side * normal + np.array([0.0, 0.0, draw(st.floats(-0.3, 0.3))])
    lead1 = cross - side * normal + draw(st.floats(-1.0, 1.0)) * normal[[1, 0, 2]]
    leader = Polyline(np.stack([lead0, lead1]), draw(st.floats(0.2, 0.8)), 0.0)
    t_now = draw(st.floats(0.0, 0.6)) * float(nominal.arrival_time_s)
    current = nominal
    if draw(st.booleans()):  # a re-timed plan flown
        current = TimeWarp(nominal, 0.0, draw(st.floats(0.2, 0.9)), t_now, 0.5, 1.0)
    if escaping:
        p0 = nominal.position(t_now)
        v0 = nominal.velocity(t_now)
        v1 = 1.2 * np.array([math.cos(ang + 2.0), math.sin(ang + 2.0), draw(st.floats(0.0, 0.3))])
        current = Flee(p0, v0, v1, max(t_now - draw(st.floats(0.0, 1.0)), 0.0), 0.3)
    z_min = draw(st.sampled_from([-math.inf, 0.3, 0.95]))
    box = draw(st.booleans())
    limits = pl.PlannerLimits(
        v_max_mps=draw(st.floats(0.8, 1.4)), a_max_mps2=draw(st.floats(6.0, 15.0)),
        a_evasive_mps2=draw(st.floats(2.0, 7.0)), clearance_required_m=draw(st.floats(0.8, 1.8)),
        margin_m=0.05, grid_dt_s=draw(st.sampled_from([0.05, 0.1])), max_offset_m=draw(st.floats(1.0, 3.0)),
        lookahead_s=draw(st.floats(2.0, 8.0)), z_min_m=z_min,
        box_min_m=(-8.0, -8.0, 0.0) if box else None,
        box_max_m=(8.0, 8.0, draw(st.floats(1.0, 4.0))) if box else None)
    return t_now, current, nominal, leader, limits


@st.composite
def candidates(draw, max_offset: float):
    """Offsets, timings and blends; repeated rows make exact ties for _pick."""
    k = draw(st.integers(1, 40))
    mags = np.array(draw(st.lists(st.floats(0.0, max_offset), min_size=k, max_size=k)))
    angs = np.array(draw(st.lists(st.floats(0.0, 2 * math.pi), min_size=k, max_size=k)))
    rows = np.array(draw(st.lists(st.integers(0, len(pl._TIMINGS) - 1), min_size=k, max_size=k)))
    scale = np.array(draw(st.lists(st.sampled_from([0.8, 1.0, 1.25]), min_size=k, max_size=k)))
    blends = np.array(draw(st.lists(st.sampled_from([0.5, 1.0, 2.0, 4.0, 7.0]), min_size=k, max_size=k)))
    offs = mags[:, None] * pl._unit(angs)
    acc, cru = pl._TIMINGS[rows, 0] * scale, pl._TIMINGS[rows, 1] * scale
    dup = draw(st.integers(0, k))  # the first `dup` candidates appear twice
    idx = np.concatenate([np.arange(k), np.arange(dup)])
    return offs[idx], acc[idx], cru[idx], blends[idx]


def _families(geo, dt_s):
    out = []
    for on in (False, True):
        with compiled(on):
            out.append(pl._Family(*geo, dt_s))
    assert out[0]._kern is None and out[1]._kern is not None
    return out


def _same(a, b):
    for x, y in zip(a, b, strict=True):
        assert x.dtype == y.dtype and x.shape == y.shape
        assert np.array_equal(x, y), (x, y)


@settings(max_examples=60, **SETTINGS)
@given(data=st.data())
def test_evaluate_is_bit_identical(data):
    geo = data.draw(geometries(escaping=data.draw(st.booleans())))
    ref, fast = _families(geo, data.draw(st.sampled_from([0.05, 0.1])))
    offs, acc, cru, bl = data.draw(candidates(geo[4].max_offset_m))
    blends = None if data.draw(st.booleans()) else bl
    want = ref.evaluate(offs, acc, cru, blends)
    got = fast.evaluate(offs, acc, cru, blends)
    _same(want, got)
    effort = np.linalg.norm(offs, axis=1) + 0.02 * want[2]
    for req in (ref.req, float(np.median(want[0]))):  # the capped clearance ties every clear one
        assert pl._pick(*want[:2], effort, req) == pl._pick(*got[:2], effort, req)


@settings(max_examples=60, **SETTINGS)
@given(data=st.data())
def test_warp_targets_and_their_scores_are_bit_identical(data):
    t_now, current, nominal, leader, limits = data.draw(geometries(escaping=data.draw(st.booleans())))
    if data.draw(st.booleans()):  # a re-timed base: its warps by the numpy path, scored by the kernel
        nominal = TimeWarp(nominal, 0.0, 0.5, t_now, 0.5, 1.0)
    ref, fast = _families((t_now, current, nominal, leader, limits), 0.1)
    k = data.draw(st.integers(1, 30))
    row = st.tuples(st.sampled_from([0.0, 0.5, 1.5]), st.sampled_from([-2.0, -0.5, 0.0, 0.5, 1.0]),
                    st.floats(0.0, 3.0), st.sampled_from([0.5, 1.0]), st.sampled_from([1.0, 2.0, 4.0]),
                    st.sampled_from([0.5, 2.0, 4.0, 7.0]), st.booleans())
    R = np.array(data.draw(st.lists(row, min_size=k, max_size=k)), dtype=float)
    R = np.concatenate([R, R[: data.draw(st.integers(0, k))]])
    sh, dl, stt, ac, cr, bl, rp = (R[:, i] for i in range(7))
    stt = t_now + stt
    t_ref = ref.warp_targets(sh, dl, stt, ac, cr)
    t_fast = fast.warp_targets(sh, dl, stt, ac, cr)
    _same(t_ref, t_fast)
    want = ref.evaluate_targets(t_ref, bl, rp > 0)
    got = fast.evaluate_targets(t_fast, bl, rp > 0)
    _same(want, got)
    cost = np.abs(dl) + 0.02 * bl + 0.002 * want[2]
    assert pl._pick(*want[:2], cost, ref.req) == pl._pick(*got[:2], cost, ref.req)


def _plan_fields(plan: pl.Plan, t_now: float) -> tuple:
    ts = t_now + np.linspace(0.0, 12.0, 97)
    return (plan.kind, plan.rejoin_time_s, plan.min_clearance_m, plan.offset_m, plan.blend_s,
            plan.feasible, plan.delay_s, type(plan.trajectory).__name__,
            *(plan.trajectory.derivative(ts, k).tobytes() for k in range(3)))


@settings(max_examples=12, **SETTINGS)
@given(geo=geometries(escaping=True))
def test_rejoin_plan_is_the_same(geo):
    plans = []
    for on in (False, True):
        with compiled(on):
            plans.append(_plan_fields(pl._plan_rejoin(*geo), geo[0]))
    assert plans[0] == plans[1]


@settings(max_examples=8, **SETTINGS)
@given(geo=geometries(escaping=False))
def test_plan_evasive_chooses_the_same_plan(geo):
    plans = []
    for on in (False, True):
        with compiled(on):
            plans.append(_plan_fields(pl.plan_evasive(*geo), geo[0]))
    assert plans[0] == plans[1]


@settings(max_examples=4, **SETTINGS)
@given(geo=geometries(escaping=True))
def test_plan_evasive_from_an_escape_chooses_the_same_plan(geo):
    plans = []
    for on in (False, True):
        with compiled(on):
            plans.append(_plan_fields(pl.plan_evasive(*geo), geo[0]))
    assert plans[0] == plans[1]


def test_an_escape_without_a_return_plans_the_same_on_both_paths(monkeypatch):
    """tests/data/red7/r7-sbar-40m-fast.toml (s_bar 40 m, an 8 m max offset: the escape finds no
    return): its first plan_evasive calls, the e2's and the first timed return try from the escape,
    where the bump family from the escape brought to rest has no feasible candidate (the pruning
    with infeasible witnesses, the shared re-timings and hand-over weights all run), give the numpy
    path's plans field for field."""
    import dataclasses
    from pathlib import Path

    from ebca.model import rules
    from ebca.model.simulator import simulate
    from ebca.model.spec import load_spec

    spec = load_spec(Path(__file__).resolve().parent / "data" / "red7" / "r7-sbar-40m-fast.toml")
    calls = []
    real = rules.plan_evasive

    def record(*a, **k):
        calls.append((a, k))
        return real(*a, **k)

    monkeypatch.setattr(rules, "plan_evasive", record)
    with compiled(True):
        simulate(dataclasses.replace(spec, horizon_s=0.3))
    assert len(calls) >= 2 and calls[1][1].get("interrupted") is not None  # (a try from the escape)
    for a, k in calls[:2]:
        plans = []
        for on in (False, True):
            with compiled(on):
                plans.append(_plan_fields(pl.plan_evasive(*a, **k), a[0]))
        assert plans[0] == plans[1]


def test_kernels_see_the_geofence_and_limits():
    """The compiled path's verdicts move with the limits (a check that the test above compares
    paths that can differ): a ground above the path makes every candidate infeasible."""
    start, dest = np.array([0.0, 0.0, 1.0]), np.array([4.0, 0.0, 1.0])
    nominal = StraightWithStop(start, dest, 0.5, 1.0)
    leader = Polyline(np.array([[2.0, 2.0, 1.0], [2.0, -2.0, 1.0]]), 0.5)
    base = dict(v_max_mps=1.2, a_max_mps2=14.0, a_evasive_mps2=7.0, clearance_required_m=1.6,
                margin_m=0.05, grid_dt_s=0.1, max_offset_m=3.0)
    offs = np.array([[0.0, 0.5, 0.0], [0.0, -1.0, 0.0]])
    acc, cru, bl = np.array([1.0, 1.0]), np.array([3.0, 3.0]), np.array([1.0, 1.0])
    with compiled(True):
        free = pl._Family(0.5, nominal, nominal, leader, pl.PlannerLimits(**base), 0.1)
        ground = pl._Family(0.5, nominal, nominal, leader, pl.PlannerLimits(**base, z_min_m=1.5), 0.1)
        slow = pl._Family(0.5, nominal, nominal, leader, pl.PlannerLimits(**{**base, "v_max_mps": 0.1}), 0.1)
        c1, ok1, _ = free.evaluate(offs, acc, cru, bl)
        _, ok2, _ = ground.evaluate(offs, acc, cru, bl)
        _, ok3, _ = slow.evaluate(offs, acc, cru, bl)
    assert ok1.all() and not ok2.any() and not ok3.any()
    assert c1[1] > c1[0]  # the larger offset passes the leader farther away


@settings(max_examples=50, **SETTINGS)
@given(tau=st.lists(st.floats(0.0, 1.0), max_size=60), order=st.integers(0, 2))
def test_rejoin_hermite_basis_is_trajectory_s(tau, order):
    from ebca.model.trajectory import hermite_basis

    t = np.sort(np.array(tau, dtype=float))
    assert np.array_equal(pl._hermite_basis_fast(t, order), hermite_basis(t, order))


def test_straight_warp_mirror_is_current():
    """straight_warp_into mirrors StraightWithStop and warp_compose: if model/trajectory.py
    changed that code, the loop is off (the numpy warps run) and this names it: re-check the
    loop against the new code, then record planner_kernels.STRAIGHT_WARP_SOURCE."""
    assert pk.straight_warp_digest() == pk.STRAIGHT_WARP_SOURCE
    assert pk.straight_warp_current()


@settings(max_examples=40, **SETTINGS)
@given(data=st.data())
def test_offset_targets_and_their_scores_are_bit_identical(data):
    """_plan_arrive_aside's targets base + beta o: materialised by the numpy expression and scored
    by score_targets (the reference), or held as factors and scored by score_offset_targets."""
    geo = data.draw(geometries(escaping=data.draw(st.booleans())))
    ref, fast = _families(geo, data.draw(st.sampled_from([0.05, 0.1])))
    offs, acc, cru, bl = data.draw(candidates(geo[4].max_offset_m))
    t_now = geo[0]
    r = t_now + np.array(data.draw(st.lists(st.sampled_from([0.0, 0.25, 0.75, 2.0]), min_size=len(acc),
                                            max_size=len(acc))))
    f = np.maximum(t_now + data.draw(st.floats(0.0, 6.0)), r + acc + cru)
    base = [geo[2].derivative(ref.ts, k) for k in range(3)]
    t = ref.ts[None, :]
    beta = [pl.smooth_ramp(t, r[:, None], acc[:, None], cru[:, None], k)
            - pl.smooth_ramp(t, f[:, None], acc[:, None], cru[:, None], k) for k in range(3)]
    want_tgt = [base[k][None] + beta[k][:, :, None] * offs[:, None, :] for k in range(3)]
    rows, inv = np.unique(np.stack([r, f, acc, cru], axis=1), axis=0, return_inverse=True)
    ur, uf, ua, uc = (rows[:, j:j + 1] for j in range(4))
    beta_u = np.stack([pl.smooth_ramp(t, ur, ua, uc, k) - pl.smooth_ramp(t, uf, ua, uc, k) for k in range(3)])
    got_tgt = pl._OffsetTargets(base, beta_u, inv.ravel(), offs)
    blends = np.full(len(acc), float(bl[0]))
    want = ref.evaluate_targets(want_tgt, blends)
    got = fast.evaluate_targets(got_tgt, blends)
    _same(want, got)
    _same(want_tgt, got_tgt)  # indexing it makes the reference's arrays
    cost = np.linalg.norm(offs, axis=1) + 0.02 * want[2]
    assert pl._pick(*want[:2], cost, ref.req) == pl._pick(*got[:2], cost, ref.req)


@st.composite
def aside_geometries(draw):
    """A follower that arrives, and a leader that crawls over its destination afterwards."""
    t_now, _, nominal, _, limits = draw(geometries())
    dest = nominal.position(float(nominal.arrival_time_s) + 1.0)
    ang = draw(st.floats(0.0, 2 * math.pi))
    d = np.array([math.cos(ang), math.sin(ang), 0.0])
    speed = draw(st.floats(0.1, 0.4))
    late = draw(st.floats(0.5, 4.0))  # the leader is over the destination this long after the arrival
    reach = speed * (float(nominal.arrival_time_s) + late)
    leader = Polyline(np.stack([dest - reach * d, dest + 3.0 * d]), speed, 0.0)
    t_now = min(t_now, 0.5 * float(nominal.arrival_time_s))
    return t_now, nominal, nominal, leader, limits


@settings(max_examples=10, **SETTINGS)
@given(geo=aside_geometries())
def test_arrive_aside_plan_is_the_same(geo):
    plans = []
    for on in (False, True):
        with compiled(on):
            p = pl._plan_arrive_aside(*geo)
            plans.append(None if p is None else _plan_fields(p, geo[0]))
    assert plans[0] == plans[1]


def test_arrive_aside_is_reached():
    """The geometry above makes the aside search run (so the test above compares two plans)."""
    nominal = StraightWithStop(np.array([0.0, 0.0, 1.0]), np.array([4.0, 0.0, 1.0]), 0.5, 1.0)
    dest = nominal.position(float(nominal.arrival_time_s) + 1.0)
    leader = Polyline(np.stack([dest - 0.3 * (float(nominal.arrival_time_s) + 2.0) * np.array([0, 1.0, 0]),
                                dest + np.array([0.0, 3.0, 0.0])]), 0.3)
    lim = pl.PlannerLimits(1.2, 14.0, 7.0, 1.6, 0.05, 0.1, 3.0)
    plans = []
    for on in (False, True):
        with compiled(on):
            plans.append(pl._plan_arrive_aside(1.0, nominal, nominal, leader, lim))
    assert plans[0] is not None and plans[0].feasible
    assert _plan_fields(plans[0], 1.0) == _plan_fields(plans[1], 1.0)


@settings(max_examples=30, **SETTINGS)
@given(geo=geometries(escaping=False), esc=geometries(escaping=True), dt=st.sampled_from([0.05, 0.1]))
def test_family_samples_are_the_curves_derivatives(geo, esc, dt):
    """The families' grid samples (one jet per curve and grid, cached and shared) are the numbers
    of Trajectory.derivative, order by order, also when a second family reuses them."""
    for t_now, current, nominal, leader, limits in (geo, esc):
        for _ in range(2):  # the second family takes the cached samples
            fam = pl._Family(t_now, current, nominal, leader, limits, dt)
            for k in range(3):
                assert np.array_equal(fam.cur[k], current.derivative(fam.ts, k))
                assert np.array_equal(fam.nom[k], nominal.derivative(fam.ts, k))
                gap = nominal.derivative(fam.ts, k) - current.derivative(fam.ts, k)
                assert np.array_equal(fam.delta[k], gap)
            assert np.array_equal(fam.lead, leader.position(fam.ts))


@settings(max_examples=80, **SETTINGS)
@given(vals=st.lists(st.sampled_from([0.0, -0.0, 0.5, 1.0, 1.0 + 2**-52, -2.0, 3.25, math.inf]), min_size=0,
                     max_size=60), m=st.integers(1, 5))
def test_distinct_rows_groups_rows_by_their_bits(vals, m):
    """The compiled paths' dedupe: every row is its representative bit for bit, no two
    representatives are the same bits, and without signed zeros the groups are np.unique's."""
    k = len(vals) // m
    rows = np.array(vals[: k * m], dtype=float).reshape(k, m)
    uniq, inv = pl._distinct_rows(rows)
    assert inv.dtype == np.int64 and inv.shape == (k,)
    assert np.array_equal(uniq[inv].view(np.int64), rows.view(np.int64))
    assert len({r.tobytes() for r in uniq}) == len(uniq)
    if not np.any((rows == 0.0) & np.signbit(rows)):
        ref, ref_inv = np.unique(rows.reshape(k, m), axis=0, return_inverse=True)
        assert len(ref) == len(uniq)
        assert np.array_equal(ref[ref_inv.ravel()], uniq[inv])


_ROW = st.tuples(*[st.floats(-50.0, 50.0, allow_subnormal=False)] * 3)


@settings(max_examples=80, **SETTINGS)
@given(data=st.data())
def test_interval_bounds_kernel_is_bit_identical(data):
    """plan_limits' certified bounds between samples: the compiled loop gives the numpy
    reference's numbers (sample rows with zeros, repeated rows, a NaN or an inf)."""
    from ebca.model import plan_limits as plm

    n = data.draw(st.integers(2, 40))
    ts = np.cumsum(np.array(data.draw(st.lists(st.sampled_from([1e-7, 1e-3, 0.01, 0.02, 0.5]),
                                               min_size=n, max_size=n))))
    special = st.sampled_from([(0.0, 0.0, 0.0), (1.0, -2.0, 0.5), (math.nan, 0.0, 0.0), (math.inf, 1.0, 0.0)])
    rows = st.one_of(_ROW, _ROW, _ROW, special)
    d = [np.array(data.draw(st.lists(rows, min_size=n, max_size=n)), dtype=float) for _ in range(4)]
    with np.errstate(all="ignore"):  # inf - inf in the reference
        want = plm._interval_bounds_numpy(ts, d)
    with compiled(True):
        got = plm._interval_bounds(ts, d)
    for x, y in zip(want, got, strict=True):
        assert x.shape == y.shape and np.array_equal(x, y, equal_nan=True), (x, y)
    with compiled(False), np.errstate(all="ignore"):
        ref = plm._interval_bounds(ts, d)
    assert all(np.array_equal(x, y, equal_nan=True) for x, y in zip(want, ref, strict=True))


# ---- Speed III: generated factor arrays for the kernel tests below.
_VAL = st.floats(-3.0, 3.0, allow_nan=False, width=64)


def _factor(data, shape) -> np.ndarray:
    size = int(np.prod(shape))
    vals = _VAL
    return np.array(data.draw(st.lists(vals, min_size=size, max_size=size)), dtype=float).reshape(shape)


@settings(max_examples=50, **SETTINGS)
@given(data=st.data())
def test_straight_warp_kernel_short_cuts_are_exact(data):
    """straight_warp_into skips Horner's rule where the smoothstep's argument is outside [0, 1]:
    the numbers of StraightWithStop + warp_compose (the numpy evaluation) stay the same, also
    on both sides of the braking and past the arrival, and exactly at s = 0 and 1."""
    from ebca.model.trajectory import _S_COEF, _S_INT_COEF, warp_compose

    sw = StraightWithStop(np.array([0.5, -1.0, 1.0]), np.array([data.draw(st.floats(1.0, 6.0)), 2.0, 1.0]),
                          data.draw(st.floats(0.3, 1.2)), data.draw(st.floats(1.0, 4.0)))
    tb, brake = float(sw._t_brake), float(sw._brake_s)
    special = st.sampled_from([tb, tb + brake, tb - 1e-12, tb + brake + 1e-12, -1.0, 50.0])
    tau = np.array(data.draw(st.lists(st.one_of(st.floats(-2.0, tb + brake + 3.0), special),
                                      min_size=1, max_size=30)))
    sig = [tau[None], _factor(data, (1, len(tau))), _factor(data, (1, len(tau)))]
    base = [sw.derivative(tau, j)[None] for j in range(3)]
    want = [warp_compose(base, sig, j) for j in range(3)]
    got = [np.empty((1, len(tau), 3)) for _ in range(3)]
    pk.straight_warp_into(*sig, np.asarray(sw.start_m, dtype=float), np.asarray(sw._dir, dtype=float),
                          float(sw.speed_mps), float(sw.t0_s), tb, brake, float(sw._dist), _S_INT_COEF,
                          _S_COEF[0], _S_COEF[1], *got)
    for x, y in zip(want, got, strict=True):
        assert np.array_equal(x, y), (x, y)



def _warp_rows_loop(t_now_s, shifts, blend_set, escaping, retime, has_conflict, t_a):
    """_plan_warp_from's row loops as they were before _warp_rows (the reference)."""
    rows = []
    for sh in shifts:
        for bl in blend_set:
            rows.append((sh, 0.0, t_now_s, 0.5, 1.0, bl, 0.0))
        if escaping:
            for bl in pl._RAMP_HANDOVERS_S:
                rows.append((sh, 0.0, t_now_s, 0.5, 1.0, bl, 1.0))
    if retime:
        for d in pl._WARP_DELAYS_S if has_conflict else pl._WARP_DELAYS_S[pl._WARP_DELAYS_S < 0]:
            for a, c in pl._WARP_TIMINGS:
                if d > c:
                    continue
                starts = {t_now_s, max(t_now_s, t_a - a - c)}
                for st_ in starts:
                    for sh in shifts:
                        for bl in (blend_set if escaping else blend_set[:1]):
                            rows.append((sh, d, st_, a, c, bl, 0.0))
    return np.array(rows)


@settings(max_examples=60, **SETTINGS)
@given(t_now=st.floats(0.0, 20.0),
       shifts=st.lists(st.floats(0.0, 10.0), min_size=1, max_size=11, unique=True),
       blends=st.sampled_from([(0.5, 1.0, 2.0), (2.0, 4.0, 7.0)]), escaping=st.booleans(),
       retime=st.booleans(), conflict=st.booleans(), t_a=st.floats(0.0, 25.0), as_numpy=st.booleans())
def test_warp_rows_are_the_loops_rows(t_now, shifts, blends, escaping, retime, conflict, t_a, as_numpy):
    """The warp family's candidate rows built as array blocks: the loops' rows, in their order."""
    t_a = np.float64(t_a) if as_numpy else t_a
    args = (t_now, sorted(shifts), np.array(blends), escaping, retime, conflict, t_a)
    want, got = _warp_rows_loop(*args), pl._warp_rows(*args)
    assert want.dtype == got.dtype and want.shape == got.shape
    assert np.array_equal(want.view(np.int64), got.view(np.int64))


@settings(max_examples=60, **SETTINGS)
@given(t_now=st.floats(0.0, 20.0), blends=st.lists(st.sampled_from([0.5, 1.0, 2.0, 2.5, 3.5, 7.0, 9.0]),
                                                   min_size=1, max_size=8),
       kinds=st.lists(st.booleans(), min_size=8, max_size=8), order=st.integers(0, 2))
def test_blend_weights_are_the_where_of_both_branches(t_now, blends, kinds, order):
    """evaluate_targets's hand-over weights leave out the branch no row takes: the numbers of
    np.where(R, ramp, smoothstep) computed on both, bit for bit, for one kind or mixed kinds."""
    from ebca.model.trajectory import smooth_ramp, smoothstep

    ts = (t_now + np.linspace(0.0, 12.0, 121))[None, :]
    B = np.array(blends, dtype=float)[:, None]
    R = np.array(kinds[: len(blends)])[:, None]
    A = np.full_like(B, pl._RAMP_ACCEL_S)
    want = np.where(R, smooth_ramp(ts, t_now, A, np.maximum(B - A, 1e-3), order),
                    smoothstep((ts - t_now) / B, order) / B**order)
    got = pl._blend_weights(ts, t_now, A, B, R, order)
    assert got.shape == want.shape and got.dtype == want.dtype
    assert np.array_equal(want.view(np.int64), np.ascontiguousarray(got).view(np.int64))


# ----------------------------------------------------------------- the scoring kernels' short cuts
# score_bumps scores the samples where a bump's beta is 0.0 once per blend and timing, for all the
# candidates they are the same for (proofs/README 14, "Planner speed V"); score_targets and
# score_rejoin are held to the same reference, so a short cut added to them later is checked too.
# The reference is the full loop, every sample of every candidate in order, written here in Python
# (numba's min and max are Python's: the first argument is kept unless the second is smaller or
# larger, so a NaN sample is never taken), on raw arrays that include exact zeros of both signs,
# NaN and infinities, repeated targets, hand-overs that settle and non-finite offsets (drawn from a
# seeded generator: hypothesis draws the sizes, the seed and how often a special value appears).

_SPECIAL = np.array([0.0, -0.0, 1.0, math.inf, -math.inf, math.nan])


def _arr(rng, shape, p_special):
    out = rng.uniform(-20.0, 20.0, shape)
    pick = rng.random(shape) < p_special
    out[pick] = rng.choice(_SPECIAL, size=int(pick.sum()))
    return out


def _windowed(rng, shape, p_special):
    """(3, U, n) factors that are 0.0 or -0.0 outside a window per row (and sometimes inside)."""
    out = _arr(rng, shape, p_special)
    n = shape[2]
    for u in range(shape[1]):
        a = int(rng.integers(0, n + 1))
        b = int(rng.integers(a, n + 1))
        zero = rng.choice([0.0, -0.0], size=(3, n))
        out[:, u, :a] = zero[:, :a]
        out[:, u, b:] = zero[:, b:]
    return out


def _settling(rng, B, n, p_special):
    """(3, B, n) hand-over weights, exactly (1.0, +-0.0, +-0.0) from a settling sample on."""
    sb = _arr(rng, (3, B, n), p_special) / 10.0
    for b in range(B):
        e = int(rng.integers(0, n + 1))
        sb[0, b, e:] = 1.0
        sb[1:, b, e:] = rng.choice([0.0, -0.0], size=(2, n - e))
        if e < n and rng.random() < 0.3:  # one weight off (1, 0, 0) in the tail: it settles later
            sb[rng.integers(0, 3), b, rng.integers(e, n)] = rng.choice([0.5, 1e-300, -1.0])
    return sb


def _raw_bounds(rng):
    lo = rng.choice([-math.inf, -5.0, 0.0], size=3)
    hi = rng.choice([math.inf, 5.0, 10.0], size=3)
    return lo, hi, float(rng.choice([math.inf, 5.0, 20.0])), float(rng.choice([math.inf, 30.0]))


def _sqrt(x: float) -> float:
    return float(np.sqrt(np.float64(x)))  # numba's math.sqrt: nan below zero, no error


def _full_loop(p, v, a, lead, lo, hi, v_lim, a_lim):
    """One candidate's (clear, ok, amax) from its samples (n, 3), reduced in sample order."""
    x = p - lead
    d2 = (0.0 + x[:, 0] * x[:, 0] + x[:, 1] * x[:, 1]) + x[:, 2] * x[:, 2]
    v2 = (0.0 + v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1]) + v[:, 2] * v[:, 2]
    a2 = (0.0 + a[:, 0] * a[:, 0] + a[:, 1] * a[:, 1]) + a[:, 2] * a[:, 2]
    d2min, v2max, a2max = math.inf, -math.inf, -math.inf
    for t in range(len(p)):
        d2min, v2max, a2max = min(d2min, d2[t]), max(v2max, v2[t]), max(a2max, a2[t])
    inside = bool(np.all((p >= lo) & (p <= hi)))
    am = _sqrt(a2max)
    return _sqrt(d2min), (_sqrt(v2max) <= v_lim) and (am <= a_lim) and inside, am


def _blend(cur, g, s):
    """cur + S g and its two derivatives (the kernels' operations in their order)."""
    s0, s1, s2 = (x[:, None] for x in s)
    return (cur[0] + s0 * g[0], (cur[1] + s1 * g[0]) + s0 * g[1],
            ((cur[2] + s2 * g[0]) + (2.0 * s1) * g[1]) + s0 * g[2])


def _check(kernel_out, want):
    for got, ref in zip(kernel_out, (np.array(x) for x in zip(*want, strict=True)), strict=True):
        ref = ref.astype(got.dtype)
        assert np.array_equal(got, ref, equal_nan=True), (got, ref)
        if got.dtype == float:
            assert np.array_equal(np.signbit(got), np.signbit(ref)) or np.isnan(got).any()


def _outs(k):
    return np.empty(k), np.empty(k, dtype=bool), np.empty(k)


_RAW_CASE = dict(seed=st.integers(0, 2**32 - 1), p_special=st.sampled_from([0.0, 0.02, 0.2]),
                 n=st.integers(1, 30), K=st.integers(1, 14), U=st.integers(1, 4))


@settings(max_examples=200, **SETTINGS)
@given(**_RAW_CASE, B=st.integers(1, 3))
def test_score_bumps_short_cut_is_the_full_loop(seed, p_special, n, K, U, B):
    rng = np.random.default_rng(seed)
    cur, delta, lead = (_arr(rng, shape, p_special) for shape in ((3, n, 3), (3, n, 3), (n, 3)))
    beta, sb = _windowed(rng, (3, U, n), p_special), _settling(rng, B, n, p_special)
    t_inv, b_inv = rng.integers(0, U, K), rng.integers(0, B, K)
    offs = _arr(rng, (K, 3), p_special)
    lims = _raw_bounds(rng)
    out = _outs(K)
    pk.score_bumps(cur, delta, lead, beta, t_inv, sb, b_inv, offs, *lims, *out)
    want = []
    with np.errstate(all="ignore"):
        for k in range(K):
            g = [delta[d] + beta[d, t_inv[k]][:, None] * offs[k][None, :] for d in range(3)]
            want.append(_full_loop(*_blend(cur, g, sb[:, b_inv[k]]), lead, *lims))
    _check(out, want)


@settings(max_examples=200, **SETTINGS)
@given(**_RAW_CASE, B=st.integers(1, 3))
def test_score_targets_short_cut_is_the_full_loop(seed, p_special, n, K, U, B):
    rng = np.random.default_rng(seed)
    R = U  # targets, fewer than the candidates as a rule: repeated rows share a target
    cur, lead = _arr(rng, (3, n, 3), p_special), _arr(rng, (n, 3), p_special)
    tgt = [_arr(rng, (R, n, 3), p_special) for _ in range(3)]
    sb = _settling(rng, B, n, p_special)
    rows, b_inv = rng.integers(0, R, K), rng.integers(0, B, K)
    lims = _raw_bounds(rng)
    out = _outs(K)
    pk.score_targets(cur, lead, *tgt, rows, sb, b_inv, *lims, *out)
    want = []
    with np.errstate(all="ignore"):
        for k in range(K):
            g = [tgt[d][rows[k]] - cur[d] for d in range(3)]
            want.append(_full_loop(*_blend(cur, g, sb[:, b_inv[k]]), lead, *lims))
    _check(out, want)


@settings(max_examples=200, **SETTINGS)
@given(**_RAW_CASE, B=st.integers(1, 3))
def test_score_offset_targets_short_cut_is_the_full_loop(seed, p_special, n, K, U, B):
    """score_offset_targets scores the samples outside a timing's beta window once per (blend,
    timing), as score_bumps does; its reference forms the target first, (base + beta o) - cur."""
    rng = np.random.default_rng(seed)
    cur, base, lead = (_arr(rng, shape, p_special) for shape in ((3, n, 3), (3, n, 3), (n, 3)))
    beta, sb = _windowed(rng, (3, U, n), p_special), _settling(rng, B, n, p_special)
    t_inv, b_inv = rng.integers(0, U, K), rng.integers(0, B, K)
    offs = _arr(rng, (K, 3), p_special)
    lims = _raw_bounds(rng)
    out = _outs(K)
    pk.score_offset_targets(cur, lead, base, beta, t_inv, offs, sb, b_inv, *lims, *out)
    want = []
    with np.errstate(all="ignore"):
        for k in range(K):
            g = [(base[d] + beta[d, t_inv[k]][:, None] * offs[k][None, :]) - cur[d] for d in range(3)]
            want.append(_full_loop(*_blend(cur, g, sb[:, b_inv[k]]), lead, *lims))
    _check(out, want)


@settings(max_examples=200, **SETTINGS)
@given(**_RAW_CASE, cut=st.floats(0.0, 1.0))
def test_score_rejoin_short_cut_is_the_full_loop(seed, p_special, n, K, U, cut):
    rng = np.random.default_rng(seed)
    n_in = int(cut * n)
    h0, bb, ce = (_arr(rng, shape, p_special) for shape in ((3, n_in, 3), (3, n_in, 5), (K, 5, 3)))
    td = rng.choice([1.0, 2.5, 6.25, 0.5], size=3)  # T^d (numba raises on a division by 0.0, as Python)
    nom, lead = _arr(rng, (3, n, 3), p_special), _arr(rng, (n, 3), p_special)
    beta = _windowed(rng, (3, U, n), p_special)
    t_inv = rng.integers(0, U, K)
    offs = _arr(rng, (K, 3), p_special)
    lims = _raw_bounds(rng)
    out = _outs(K)
    with np.errstate(all="ignore"):
        pk.score_rejoin(h0, bb, ce, td, nom, beta, t_inv, offs, lead, *lims, *out)
        want = []
        for k in range(K):
            pva = []
            for d in range(3):
                e = np.zeros((n_in, 3))
                for j in range(5):
                    e = e + bb[d, :, j][:, None] * ce[k, j][None, :]
                after = nom[d, n_in:] + beta[d, t_inv[k], n_in:][:, None] * offs[k][None, :]
                pva.append(np.concatenate([(h0[d] + e) / td[d], after]))
            want.append(_full_loop(*pva, lead, *lims))
    _check(out, want)


@settings(max_examples=120, **SETTINGS)
@given(s=st.lists(st.one_of(st.floats(-3.0, 4.0), st.sampled_from([0.0, -0.0, 1.0, 0.5, 1e-300, -1e-300,
                                                                   1.0 + 2**-52, 1.0 - 2**-53, math.inf,
                                                                   -math.inf, math.nan, 1e300])),
                  min_size=1, max_size=40))
def test_smoothstep_jet_short_cut_outside_the_step_is_exact(s):
    """trajectory_jet's smoothstep rows take constants outside [0, 1]: the numbers (bits) of the numpy
    reference, S and its four derivatives and the integral, on both sides, at the ends and at NaN."""
    from ebca.model.trajectory import _smoothstep_integral_numpy, _smoothstep_numpy
    from ebca.model.trajectory_jet import smoothstep_jet

    x = np.array(s, dtype=float)
    got = smoothstep_jet(x)
    with np.errstate(all="ignore"):
        want = [_smoothstep_numpy(x, j) for j in range(5)] + [_smoothstep_integral_numpy(x)]
    for j in range(6):
        assert got[j].tobytes() == np.asarray(want[j], dtype=float).tobytes(), (j, got[j], want[j])


# --- lazy flyability (plan_evasive's choice, planner._best_plan; proofs/README 14) -------------------

class _Curve:
    """A stand-in trajectory: its id decides whether _flyable passes it and its arrival."""

    def __init__(self, ident: int, flies: bool, arrival_s: float) -> None:
        self.ident, self.flies, self.arrival_s = ident, flies, arrival_s


@st.composite
def offered_plans(draw):
    """Candidate lists as plan_evasive offers them: None entries, ties of every key field (the capped
    clearance, the tiers, equal delays and blends), candidates _flyable rejects, unknown delays (0.0:
    filled in from the arrival), and now and then a NaN clearance."""
    req = 1.25
    clears = [req, req + 0.3, req - 5e-4, req - 0.2, 0.9, 0.9, 0.4, math.nan]
    n = draw(st.integers(1, 14))
    out = []
    for i in range(n):
        if draw(st.integers(0, 9)) == 0:
            out.append(None)
            continue
        clear = draw(st.sampled_from(clears if draw(st.integers(0, 19)) == 0 else clears[:-1]))
        curve = _Curve(i, draw(st.booleans()), 10.0 + draw(st.sampled_from([0.0, 0.5, 2.0, 2.9, 4.0])))
        delay = draw(st.sampled_from([0.0, 0.0, -0.5, 0.5, 2.0, 3.5]))
        out.append(pl.Plan(curve, "evasive", 12.0, clear, (0.0, 0.0, 0.0),  # type: ignore[arg-type]
                           draw(st.sampled_from([0.5, 1.0, 2.0])), draw(st.booleans()), delay))
    least = draw(st.sampled_from([math.nan, 0.9, 1.0]))
    return out, req, (least, draw(st.sampled_from([2.45, math.inf])))


@settings(max_examples=300, **SETTINGS)
@given(case=offered_plans())
def test_lazy_flyability_chooses_the_reference_plan(case):
    plans, req, tier = case
    calls = {"lazy": 0, "ref": 0}
    which = ["ref"]

    def flyable(plan, limits, t_now_s):  # counts the checks that cost (an infeasible plan is returned)
        calls[which[0]] += plan.feasible
        return plan if not plan.feasible or plan.trajectory.flies else pl.replace(plan, feasible=False)

    old = pl._flyable, pl._arrival_s
    pl._flyable = flyable
    pl._arrival_s = lambda traj, fallback, after_s=-math.inf: traj.arrival_s
    try:
        if all(p is None for p in plans):
            return
        want = pl._best_plan_sequential(plans, None, 0.0, 10.0, req, tier)  # type: ignore[arg-type]
        which[0] = "lazy"
        got = pl._best_plan(plans, None, 0.0, 10.0, req, tier)  # type: ignore[arg-type]
    finally:
        pl._flyable, pl._arrival_s = old
    assert got.trajectory is want.trajectory
    assert (got.feasible, got.delay_s, got.blend_s) == (want.feasible, want.delay_s, want.blend_s)
    assert repr(got.min_clearance_m) == repr(want.min_clearance_m)
    assert calls["lazy"] <= calls["ref"]
    # the pruning is real: where the best feasible candidate flies, it is the only one checked
    offered = [p for p in plans if p is not None]
    keys = [pl._plan_key(pl.replace(p, delay_s=p.delay_s or p.trajectory.arrival_s - 10.0), req, *tier)
            for p in offered]
    if not any(x != x for k in keys for x in k):
        feas = [i for i, p in enumerate(offered) if p.feasible]
        if feas:
            top = max(feas, key=lambda i: (keys[i], -i))
            if offered[top].trajectory.flies:
                assert calls["lazy"] == 1


@settings(max_examples=4, **SETTINGS)
@given(geo=geometries(escaping=False), escaping=st.booleans())
def test_plan_evasive_lazy_flyability_is_the_reference(geo, escaping):
    """On real candidates (generated geometries, from a plan and from an escape), plan_evasive with
    the lazy choice returns the reference loop's plan, bit for bit."""
    if escaping:
        t_now, current, nominal, leader, limits = geo
        p0, v0 = nominal.position(t_now), nominal.velocity(t_now)
        geo = (t_now, Flee(p0, v0, 1.2 * np.array([0.0, 1.0, 0.0]), t_now, 0.3), nominal, leader, limits)
    lazy = _plan_fields(pl.plan_evasive(*geo), geo[0])
    old = pl._best_plan
    pl._best_plan = pl._best_plan_sequential
    try:
        ref = _plan_fields(pl.plan_evasive(*geo), geo[0])
    finally:
        pl._best_plan = old
    assert lazy == ref


@settings(max_examples=300, **SETTINGS)
@given(shift=st.sampled_from([0.0, 0.5, 1.3, 2.75]), delay=st.floats(-3.0, 3.0), start=st.floats(0.0, 6.0),
       accel=st.sampled_from([0.25, 0.5, 1.0]), cruise=st.floats(0.3, 4.0), tau=st.floats(-2.0, 16.0),
       inside=st.booleans())
def test_warp_inverse_kernel_is_the_bisection(shift, delay, start, accel, cruise, tau, inside):
    """planner_kernels.warp_inverse_bisect gives _warp_inverse_s's numpy bisection bit for bit, also
    where it halves (tau within the ramp's image: `inside`)."""
    warp = TimeWarp(StraightWithStop(np.zeros(3), np.array([4.0, 0.0, 0.0]), 0.5, 1.0), shift, delay, start,
                    accel, cruise)
    if inside:  # a tau the ramp reaches: between sigma at its start and at its end
        lo, hi = (float(warp.sigma(np.array([x]))[0]) for x in (start, start + accel + cruise))
        tau = lo + (hi - lo) * (tau + 2.0) / 18.0
    got = pl._warp_inverse_s(warp, tau)
    with compiled(False):
        want = pl._warp_inverse_s(warp, tau)
    assert got.hex() == want.hex()


@settings(max_examples=5, **SETTINGS)
@given(geo=geometries(escaping=False))
def test_plan_evasive_with_the_arrival_memo_is_the_reference(geo):
    """The arrival memo (planner._ARRIVALS) changes no plan: plan_evasive with it and without it."""
    fields = []
    for size in (0, pl._ARRIVALS_SIZE):
        old = pl._ARRIVALS_SIZE
        pl._ARRIVALS_SIZE = size
        pl._ARRIVALS.clear()
        try:
            fields.append(_plan_fields(pl.plan_evasive(*geo), geo[0]))
        finally:
            pl._ARRIVALS_SIZE = old
    assert fields[0] == fields[1]


def test_arrival_memo_skips_a_growing_curve():
    """A Piecewise (the executed path grows in place) is never remembered: its arrival may change."""
    from ebca.model.trajectory import Piecewise

    pw = Piecewise(StraightWithStop(np.zeros(3), np.array([2.0, 0.0, 0.0]), 0.5, 1.0))
    pl._arrival_s(pw, 3.0)
    assert not any(v[0] is pw for v in pl._ARRIVALS.values())
    nominal = StraightWithStop(np.zeros(3), np.array([2.0, 0.0, 0.0]), 0.5, 1.0)
    warp = TimeWarp(nominal, 0.0, 1.0, 0.5, 0.5, 2.0)
    assert pl._arrival_s(warp, 3.0) == pl._arrival_s_of(warp, 3.0)
    assert any(v[0] is warp for v in pl._ARRIVALS.values())


# --- pruned scoring (planner_kernels pick_req; proofs/README 14) ------------------------------------

@settings(max_examples=80, **SETTINGS)
@given(data=st.data())
def test_pruned_bump_scoring_gives_picks_choice(data):
    """score_bumps with pick_req drops only candidates _pick cannot choose: the index _pick returns
    and the chosen candidate's clearance, feasibility and peak acceleration are the unpruned ones,
    with the planner's effort and with the capped clearance tying many candidates; every candidate
    kept is scored exactly."""
    geo = data.draw(geometries(escaping=data.draw(st.booleans())))
    fam = pl._Family(*geo, data.draw(st.sampled_from([0.05, 0.1])))
    offs, acc, cru, bl = data.draw(candidates(geo[4].max_offset_m))
    for req in (fam.req, float(data.draw(st.floats(0.2, 3.0)))):
        full = fam.evaluate(offs, acc, cru, bl)
        cut = fam.evaluate(offs, acc, cru, bl, pick_req=req)
        kept = cut[0] > -np.inf
        for x, y in zip(full, cut, strict=True):
            assert np.array_equal(x[kept], y[kept])
        assert not cut[1][~kept].any()
        for effort in (np.linalg.norm(offs, axis=1) + 0.02 * full[2] + 0.05 * bl,
                       np.zeros(len(offs)), bl.astype(float)):
            eff_cut = np.where(kept, effort, np.nan)  # (a dropped candidate's amax is NaN)
            i = pl._pick(full[0], full[1], effort, req)
            assert pl._pick(cut[0], cut[1], eff_cut, req) == i
            assert kept[i]


def test_pruned_scoring_drops_candidates():
    """The pruning is real: on a crossing with many wide offsets that keep the full clearance,
    most candidates are dropped."""
    nominal = StraightWithStop(np.array([0.0, 0.0, 1.0]), np.array([6.0, 0.0, 1.0]), 0.5, 1.0)
    leader = Polyline(np.array([[3.0, 3.0, 1.0], [3.0, -3.0, 1.0]]), 0.5, 0.0)
    limits = pl.PlannerLimits(1.2, 10.0, 5.0, 1.2, 0.05, 0.1, 3.0)
    fam = pl._Family(0.0, nominal, nominal, leader, limits, 0.1)
    mags, angs, T = (x.ravel() for x in np.meshgrid(np.arange(0.3, 3.01, 0.3), np.arange(12) * np.pi / 6,
                                                   np.arange(len(pl._TIMINGS)), indexing="ij"))
    offs = mags[:, None] * pl._unit(angs)
    acc, cru = pl._TIMINGS[T, 0], pl._TIMINGS[T, 1]
    cut = fam.evaluate(offs, acc, cru, fam.blend_time(acc, cru), pick_req=fam.req)
    assert np.mean(cut[0] == -np.inf) > 0.3


def test_pruned_scoring_drops_candidates_where_none_is_feasible():
    """The pruning bites where every candidate is over a limit too (an escape's long encounters,
    tests/data/red7/r7-sbar-40m-fast.toml): an infeasible candidate below an earlier one's window
    is dropped, and _pick's choice (over all candidates then) is the full run's."""
    nominal = StraightWithStop(np.array([0.0, 0.0, 1.0]), np.array([6.0, 0.0, 1.0]), 0.5, 1.0)
    leader = Polyline(np.array([[3.0, 3.0, 1.0], [3.0, -3.0, 1.0]]), 0.5, 0.0)
    limits = pl.PlannerLimits(0.45, 10.0, 5.0, 1.2, 0.05, 0.1, 3.0)  # v_max below the nominal speed
    fam = pl._Family(0.0, nominal, nominal, leader, limits, 0.1)
    mags, angs, T = (x.ravel() for x in np.meshgrid(np.arange(0.3, 3.01, 0.3), np.arange(12) * np.pi / 6,
                                                   np.arange(len(pl._TIMINGS)), indexing="ij"))
    offs = mags[:, None] * pl._unit(angs)
    acc, cru = pl._TIMINGS[T, 0], pl._TIMINGS[T, 1]
    bl = fam.blend_time(acc, cru)
    full = fam.evaluate(offs, acc, cru, bl)
    cut = fam.evaluate(offs, acc, cru, bl, pick_req=fam.req)
    assert not full[1].any() and np.mean(cut[0] == -np.inf) > 0.3
    kept = cut[0] > -np.inf
    for x, y in zip(full, cut, strict=True):
        assert np.array_equal(x[kept], y[kept])
    i = pl._pick(full[0], full[1], mags + 0.02 * full[2] + 0.05 * bl, fam.req)
    assert kept[i] and pl._pick(cut[0], cut[1], mags + 0.02 * cut[2] + 0.05 * bl, fam.req) == i


def _pruned_matches(full, cut, req, rng):
    """The pruned run's kept candidates are the full run's bit for bit, a dropped one is infeasible
    with clearance -inf, and _pick chooses the same candidate for efforts with ties and with amax."""
    kept = cut[0] != -np.inf
    for x, y in zip(full, cut, strict=True):
        assert np.array_equal(x[kept], y[kept], equal_nan=True)
    assert not cut[1][~kept].any()
    if not kept.all() and not cut[1].any():
        # with no feasible candidate kept, only infeasible ones were dropped (below the best kept
        # one's window): _pick's mask is all candidates in both runs
        assert kept.any() and not full[1][~kept].any()
    K = len(full[0])
    with np.errstate(all="ignore"):
        for effort in (np.zeros(K), rng.integers(0, 3, K).astype(float), 0.02 * full[2] + rng.random(K)):
            i = pl._pick(full[0], full[1], effort, req)
            assert pl._pick(cut[0], cut[1], np.where(kept, effort, np.nan), req) == i
            assert kept[i]


_REQ = st.sampled_from([0.5, 3.0, 10.0, 25.0, math.inf])


@settings(max_examples=200, **SETTINGS)
@given(**_RAW_CASE, B=st.integers(1, 3), req=_REQ, pfeas=st.booleans())
def test_pruned_kernels_keep_picks_choice(seed, p_special, n, K, U, B, req, pfeas):
    """score_bumps, score_offset_targets and score_rejoin with pick_req, on raw inputs (zeros of both
    signs, NaN, infinities, non-finite offsets) in a random order (planner._pruned), against their
    full runs. pfeas: loose limits, so that many candidates are feasible and the pruning bites."""
    rng = np.random.default_rng(seed)
    lims = _raw_bounds(rng)
    if pfeas:
        lims = (np.full(3, -math.inf), np.full(3, math.inf), 1e300, 1e300)
    if not lims[3] < math.inf:  # (no pruning without a finite a_lim: see score_bumps)
        lims = (*lims[:3], 30.0)
    K2 = 2 * K  # (duplicates: exact ties)
    cur, delta, lead = (_arr(rng, shape, p_special) for shape in ((3, n, 3), (3, n, 3), (n, 3)))
    beta, sb = _windowed(rng, (3, U, n), p_special), _settling(rng, B, n, p_special)
    t_inv, b_inv = np.tile(rng.integers(0, U, K), 2), np.tile(rng.integers(0, B, K), 2)
    offs = np.tile(_arr(rng, (K, 3), p_special), (2, 1))
    perm = rng.permutation(K2)
    with np.errstate(all="ignore"):
        full = _outs(K2)
        pk.score_bumps(cur, delta, lead, beta, t_inv, sb, b_inv, offs, *lims, *full)
        cut = pl._pruned(lambda p, res: pk.score_bumps(cur, delta, lead, beta, t_inv[p], sb, b_inv[p],
                                                       np.ascontiguousarray(offs[p]), *lims, *res, req), perm)
        _pruned_matches(full, cut, req, rng)
        full = _outs(K2)
        pk.score_offset_targets(cur, lead, delta, beta, t_inv, offs, sb, b_inv, *lims, *full)
        cut = pl._pruned(lambda p, res: pk.score_offset_targets(
            cur, lead, delta, beta, t_inv[p], np.ascontiguousarray(offs[p]), sb, b_inv[p], *lims, *res, req),
            perm)
        _pruned_matches(full, cut, req, rng)
        n_in = int(rng.integers(0, n + 1))
        h0, bb = _arr(rng, (3, n_in, 3), p_special), _arr(rng, (3, n_in, 5), p_special)
        ce = np.tile(_arr(rng, (K, 5, 3), p_special), (2, 1, 1))
        td = rng.choice([1.0, 2.5, 6.25, 0.5], size=3)
        full = _outs(K2)
        pk.score_rejoin(h0, bb, ce, td, delta, beta, t_inv, offs, lead, *lims, *full)
        cut = pl._pruned(lambda p, res: pk.score_rejoin(
            h0, bb, np.ascontiguousarray(ce[p]), td, delta, beta, t_inv[p], np.ascontiguousarray(offs[p]),
            lead, *lims, *res, req), perm)
        _pruned_matches(full, cut, req, rng)
