"""Planner moves besides a detour (re-timing the nominal), horizon independence, geofence.

Liveness over generated cases is a benchmark table (bench/bench_liveness.py), not a test;
here the properties the planner must keep whatever it chooses.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from ebca.model.planner import PlannerLimits, inside_geofence, lookahead_end_s, plan_evasive
from ebca.model.simulator import simulate
from ebca.model.spec import load_spec
from ebca.model.trajectory import Polyline, StraightWithStop, TimeWarp
from ebca.spec import SCENARIOS
from hypothesis import example, given, settings
from hypothesis import strategies as st


def _fd(traj, ts, order, h=1e-5):
    return (traj.derivative(ts + h, order - 1) - traj.derivative(ts - h, order - 1)) / (2 * h)


@given(shift=st.floats(0.0, 3.0), delay=st.floats(-1.5, 3.0), start=st.floats(0.0, 6.0),
       accel=st.floats(0.3, 1.5), cruise=st.floats(0.5, 4.0))
def test_time_warp_is_c4_and_never_backs_up(shift, delay, start, accel, cruise):
    nominal = StraightWithStop(np.zeros(3), np.array([4.0, 2.0, 1.0]), 0.5, 0.5)
    delay = min(delay, cruise)  # the planner's rule: delay <= cruise
    w = TimeWarp(nominal, shift, delay, start, accel, cruise)
    ts = np.linspace(0.0, 20.0, 801)
    for k in range(1, 5):  # position .. snap consistent (C^4 by construction)
        scale = 1.0 + np.max(np.abs(w.derivative(ts, k)))
        np.testing.assert_allclose(w.derivative(ts, k), _fd(w, ts, k), atol=1e-4 * scale * 10 ** k)
    assert np.min(w.sigma(ts, 1)) >= -1e-12  # sigma' >= 0: the follower never backs up
    # it follows the same path: every point lies on the nominal's segment
    p = w.position(ts)
    d = nominal.destination_m / np.linalg.norm(nominal.destination_m)
    perp = p - np.outer(p @ d, d)
    assert np.max(np.linalg.norm(perp, axis=1)) < 1e-9
    np.testing.assert_allclose(w.arrival_time_s, nominal.arrival_time_s + shift + delay)


@given(accel=st.floats(0.3, 2.0), cruise=st.floats(0.5, 8.0), t0=st.floats(0.0, 4.0))
def test_ramp_hand_over_is_c4_and_ends_on_the_new_curve(accel, cruise, t0):
    from ebca.model.trajectory import Flee, RampBlend

    old = Flee(np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0]), np.zeros(3), 0.0, 0.5)
    new = StraightWithStop(np.zeros(3), np.array([6.0, 0.0, 1.0]), 0.5, 0.5)
    rb = RampBlend(old, new, t0, accel, cruise)
    ts = np.linspace(0.0, t0 + accel + cruise + 2.0, 801)
    for k in range(1, 5):
        scale = 1.0 + np.max(np.abs(rb.derivative(ts, k)))
        np.testing.assert_allclose(rb.derivative(ts, k), _fd(rb, ts, k), atol=1e-4 * scale * 10 ** k)
    before, after = ts <= t0, ts >= t0 + accel + cruise
    for k in range(5):  # equal to the old curve before, the new one after (to snap)
        np.testing.assert_allclose(rb.derivative(ts[before], k), old.derivative(ts[before], k), atol=1e-9)
        np.testing.assert_allclose(rb.derivative(ts[after], k), new.derivative(ts[after], k), atol=1e-9)


def test_rejoin_after_an_escape_meets_the_path_where_the_follower_is():
    """3 s of escape at v_F leave the follower 3.6 m off its path: the hand-over (a
    re-timed nominal, a ramp blend) is feasible within v_F and a_F and reaches the
    destination, later by about the escape's length, not never."""
    from ebca.model.trajectory import Flee

    nominal = StraightWithStop(np.array([0.0, 0.0, 1.0]), np.array([6.0, 0.0, 1.0]), 0.5, 5.0)
    lim = _limits(a_max_mps2=12.0)
    d = np.array([-0.5, np.sqrt(0.75), 0.0])
    flee = Flee(nominal.position(2.0), nominal.velocity(2.0), 1.2 * d, 2.0, 0.5)
    far = Polyline(np.array([[20.0, 20.0, 1.0], [21.0, 20.0, 1.0]]), 0.1)
    plan = plan_evasive(5.0, flee, nominal, far, lim)
    assert plan.feasible
    ts = np.linspace(5.0, 40.0, 3501)
    tr = plan.trajectory
    assert np.max(np.linalg.norm(tr.velocity(ts), axis=1)) <= lim.v_max_mps * (1 + 1e-6)
    assert np.max(np.linalg.norm(tr.acceleration(ts), axis=1)) <= lim.a_max_mps2 * (1 + 1e-6)
    at = np.nonzero(np.linalg.norm(tr.position(ts) - nominal.destination_m, axis=1) <= 0.1)[0]
    assert at.size and ts[at[0]] <= nominal.arrival_time_s + 6.0


def _limits(**kw) -> PlannerLimits:
    base = dict(v_max_mps=1.2, a_max_mps2=12.0, a_evasive_mps2=6.0, clearance_required_m=1.6,
                margin_m=0.05, grid_dt_s=0.05, max_offset_m=4.0)
    base.update(kw)
    return PlannerLimits(**base)


@settings(max_examples=25, deadline=None)
@given(cross=st.floats(0.3, 0.8), side=st.sampled_from([-1.0, 1.0]), dist=st.floats(2.0, 4.0),
       lspeed=st.floats(0.2, 0.8), z_min=st.sampled_from([-np.inf, 0.8]))
def test_evasive_plans_keep_the_limits_and_the_geofence(cross, side, dist, lspeed, z_min):
    """Whatever move wins (detour, re-timing), a feasible plan keeps v, a and the fence."""
    nominal = StraightWithStop(np.array([0.0, 0.0, 1.0]), np.array([6.0, 0.0, 1.0]), 0.5, 5.0)
    cx = cross * 6.0
    t_cross = cx / 0.5
    start = np.array([cx, side * dist, 1.0])
    leader = Polyline(np.array([start, start + np.array([0.0, -side * 30.0, 0.0])]), lspeed,
                      t0_s=t_cross - dist / lspeed)
    box = (-1.0, -3.0, 0.5) if z_min > 0 else None
    lim = _limits(z_min_m=z_min, box_min_m=box, box_max_m=(8.0, 3.0, 3.0) if box else None)
    plan = plan_evasive(0.2, nominal, nominal, leader, lim)
    if not plan.feasible:
        return
    ts = np.linspace(0.2, lookahead_end_s(0.2, nominal, lim), 2001)
    tr = plan.trajectory
    assert np.max(np.linalg.norm(tr.velocity(ts), axis=1)) <= lim.v_max_mps * (1 + 1e-6)
    assert np.max(np.linalg.norm(tr.acceleration(ts), axis=1)) <= max(lim.a_evasive_mps2, 5.0) * (1 + 1e-3)
    assert bool(inside_geofence(tr.position(ts), lim, tol_m=1e-6))
    # the reported clearance is what the plan keeps against the leader plan (to the grid)
    clear = np.min(np.linalg.norm(tr.position(ts) - leader.position(ts), axis=1))
    assert clear >= plan.min_clearance_m - 0.05


def test_a_blocked_crossing_is_passed_by_waiting_not_by_missing_the_destination():
    """A leader crossing the follower's path slowly just ahead of it: the follower gets to
    its destination within 3 s of the nominal arrival (re-timing or detour)."""
    nominal = StraightWithStop(np.array([0.0, 0.0, 1.0]), np.array([5.0, 0.0, 1.0]), 0.5, 5.0)
    leader = Polyline(np.array([[2.5, 3.0, 1.0], [2.5, -30.0, 1.0]]), 0.6, t0_s=0.0)
    lim = _limits()
    plan = plan_evasive(0.1, nominal, nominal, leader, lim)
    assert plan.feasible and plan.min_clearance_m >= lim.clearance_required_m
    ts = np.linspace(0.1, nominal.arrival_time_s + 3.0, 3001)
    at = np.linalg.norm(plan.trajectory.position(ts) - nominal.destination_m, axis=1) <= 0.1
    assert at.any()
    assert plan.delay_s <= 3.0


@pytest.mark.parametrize("name", ["paper-3", "paper-1"])
def test_the_horizon_ends_the_run_not_the_look_ahead(name):
    """Same spec, two horizons: the same events (kind and time) up to the shorter one."""
    spec = load_spec(SCENARIOS / f"{name}.toml")
    short = replace(spec, horizon_s=7.0)
    long = replace(spec, horizon_s=14.0)
    pick = lambda run, h: [(e["kind"], round(e["t"], 9)) for e in run.events  # noqa: E731
                           if e["kind"] in ("e0", "e1", "e2", "plan") and e["t"] <= h]
    a, b = pick(simulate(short), 7.0), pick(simulate(long), 7.0)
    assert a == b and any(k == "e1" for k, _ in a)


# --------------------------------------------------------------------------- geofence

def _spec_dict(f_start=(0.0, 0.0, 1.0), f_dest=(5.0, 0.0, 1.0), l_start=(2.5, 3.0, 1.0), **safety):
    return {
        "scenario": {"name": "fence", "method": "proposed", "horizon_s": 14.0},
        "safety": {"s_bar_m": 0.6, "e_bar_m": 0.6, **safety},
        "follower": {"start_m": list(f_start), "destination_m": list(f_dest), "cruise_speed_mps": 0.5,
                     "v_max_mps": 1.2, "a_max_mps2": 14.0},
        "leader": {"start_m": list(l_start), "v_max_mps": 0.8,
                   "plan": {"heading_deg": -90.0, "speed_mps": 0.5},
                   "actual": {"policy": "pursuit", "switch_time_s": 1.0}},
        "network": {"tau_c_s": 0.02, "rate_bps": 1e5, "tau_max_s": 0.1, "delta_max": 1},
    }


def test_the_ground_defaults_to_zero_for_3d_specs_only():
    from ebca.model.spec import SpecError, parse_spec

    assert parse_spec(_spec_dict()).z_min_m is None  # planar: a 2-D problem, no ground
    s3 = parse_spec(_spec_dict(f_dest=(5.0, 0.0, 2.0)))
    assert s3.z_min_m == 0.0 and s3.ground_margin_m == 0.2
    with pytest.raises(SpecError, match="follower.start_m.*z_min_m"):
        parse_spec(_spec_dict(f_start=(0.0, 0.0, 0.4), f_dest=(5.0, 0.0, 2.0)))  # < 0.2 + 0.253
    with pytest.raises(SpecError, match="geofence"):
        parse_spec(_spec_dict(geofence_min_m=[-1.0, -3.0, 0.0], geofence_max_m=[4.0, 3.0, 3.0]))
    with pytest.raises(SpecError, match="geofence_max_m"):
        parse_spec(_spec_dict(geofence_min_m=[-1.0, -3.0, 0.0], geofence_max_m=[8.0, -4.0, 3.0]))


def test_geofence_obligation_says_where_the_escape_lemma_closes():
    from ebca.model.spec import parse_spec
    from ebca.proofs.geofence import geofence

    planar = geofence(parse_spec(_spec_dict()), None)
    assert planar.verdict == "proved"
    ground = geofence(parse_spec(_spec_dict(f_dest=(5.0, 0.0, 2.0))), None)
    assert ground.verdict == "refuted" and ground.counterexample["best_projection_m"] == 0.0
    assert ground.margin < 0
    box = geofence(parse_spec(_spec_dict(geofence_min_m=[-1.0, -3.0, 0.0],
                                         geofence_max_m=[8.0, 4.0, 3.0])), None)
    assert box.verdict == "refuted" and box.counterexample["escape_leaves_box_by_s"] > 0
    for shipped in ("paper-1", "paper-2", "paper-3"):
        assert geofence(load_spec(SCENARIOS / f"{shipped}.toml"), None).verdict == "proved"


@settings(max_examples=60, deadline=None)
@given(off=st.tuples(st.floats(-3, 3), st.floats(-3, 3), st.floats(-3, 3)),
       v=st.tuples(st.floats(-0.8, 0.8), st.floats(-0.8, 0.8), st.floats(-0.6, 0.6)))
def test_escape_above_a_ground_never_descends_and_keeps_its_certificate(off, v):
    from ebca.model.planner import escape_closure_m, plan_emergency
    from ebca.model.prediction import SpeedBall
    from ebca.model.trajectory import Flee

    p0, v0 = np.array([0.0, 0.0, 1.0]), np.array(v)
    centre = p0 - np.array(off)
    ball = SpeedBall(centre, 0.0, 0.8)
    cur = Flee(p0, v0, v0, 0.0, 1.0)  # constant velocity v0 through p0 at t = 0
    lim = _limits(z_min_m=0.2)
    plan = plan_emergency(0.0, cur, ball, lim, s_bar_m=0.6, v_leader_max_mps=0.8)
    d = plan.trajectory.v1_mps / np.linalg.norm(plan.trajectory.v1_mps)
    assert d[2] >= -1e-12  # never towards the ground
    if plan.feasible:  # the certificate: the projection test of plan_emergency, unweakened
        closure = escape_closure_m(0.8, lim.v_max_mps, lim.a_max_mps2, float(v0 @ d))
        assert float((p0 - centre) @ d) >= 0.6 + closure - 1e-9
    # the ramp can carry a descending follower down by at most v_F T / 2, then it climbs or
    # keeps its height: the loader and the planner keep that much above ground + margin
    ts = np.linspace(0.0, 10.0, 1001)
    dip = lim.v_max_mps * plan.trajectory.ramp_s / 2
    assert np.min(plan.trajectory.position(ts)[:, 2]) >= p0[2] - dip - 1e-9


def test_a_3d_escape_stays_above_the_ground():
    """Issue 8: a 3-D escape flew to z = -0.886 m. With the ground at 0 (+0.2 m margin) and a
    pursuer coming from above, the follower's flown path stays above 0.2 m."""
    from ebca.model.spec import parse_spec

    spec = parse_spec(_spec_dict(f_start=(0.0, 0.0, 0.6), f_dest=(5.0, 0.0, 0.8),
                                 l_start=(2.5, 2.5, 2.5)))
    run = simulate(spec)
    ts = np.linspace(0.0, spec.horizon_s, 2801)
    z = run.follower_actual.position(ts)[:, 2]
    assert np.min(z) >= spec.z_min_m + spec.ground_margin_m - 1e-6


# --------------------------------------------------------------------------- relax (issue 13)

def test_relax_edge_installs_only_a_conflict_free_certified_faster_plan():
    """The relax edge's guard (read from the automaton) implies: no e2 (d_now), no conflict
    (6) on the data, the candidate is certified as an e1 plan (d_best > s_bar + e_bar; fully
    clear or no closer than the plan flown: the test below), gains at least dt_gain and
    leaves (4)'s lead before its first event; and it is disjoint from the e1 edge."""
    import sympy as sp
    from ebca.model.automaton import sym
    from ebca.model.protocol import FOLLOWER, build_network
    from ebca.proofs.rules_read import implied, spec_env

    spec = load_spec(SCENARIOS / "paper-3.toml")  # the proposed method (the earlier has none)
    follower = build_network(spec).automaton(FOLLOWER)
    relax = [e for e in follower.edges_from("evasive") if e.label == "relax"]  # nominal's: below
    e1 = [e for e in follower.edges_from("evasive") if e.label == "e1" and e.trigger == "?data"]
    assert len(relax) == 1 and relax[0].source == relax[0].target == "evasive" and len(e1) == 1
    g, env = relax[0].guard, spec_env(spec)
    s_bar, e_bar = sym("s_bar"), sym("e_bar")
    ret = [e.guard for e in follower.edges if e.source == "emergency" and e.label == "e1"][0]
    t_free_atom = [a for a in sp.And.make_args(ret) if sym("t_free") in a.free_symbols][0]
    for claim in (sym("d_now") > s_bar + e_bar, sym("d_best") > s_bar + e_bar,
                  sym("gain") >= sym("dt_gain"), t_free_atom,
                  sp.Or(sym("changed") <= 0, sym("d_plan") > s_bar + 2 * e_bar)):
        assert implied(g, claim, env), claim
    assert implied(g, sp.Not(e1[0].guard), env)  # disjoint from e1
    assert not implied(g, sym("gain") >= sym("dt_gain") + 1, env)  # the test can fail
    assert relax[0].priority < min(e.priority for e in follower.edges_from("evasive")
                                   if e.label == "data")


def _stale_detour(offset_y: float):
    nominal = StraightWithStop(np.array([0.0, 0.0, 1.0]), np.array([6.0, 0.0, 1.0]), 0.5, 5.0)
    from ebca.model.trajectory import Blend, OffsetBump

    bump = OffsetBump(nominal, np.array([0.0, offset_y, 0.0]), 1.0, 20.0, 1.0, 1.0)
    return nominal, Blend(nominal, bump, 0.0, 1.0)


@settings(max_examples=12, deadline=None)
@given(offset_y=st.floats(-1.2, 1.2).filter(lambda y: abs(y) > 0.2), t_now=st.floats(3.0, 8.0),
       far=st.tuples(st.floats(15.0, 30.0), st.floats(-30.0, 30.0)))
def test_a_stale_detour_is_left_for_a_plan_that_arrives_earlier(offset_y, t_now, far):
    """A detour held far past the arrival (the conflict it avoided is gone: the leader is far
    away): the planner offers a feasible plan, within v_F and a_F and with the full e1
    clearance, that reaches the destination earlier than the detour would."""
    from ebca.model.planner import arrival_s

    nominal, detour = _stale_detour(offset_y)
    lim = _limits()
    leader = Polyline(np.array([[far[0], far[1], 1.0], [far[0] + 1.0, far[1], 1.0]]), 0.1)
    plan = plan_evasive(t_now, detour, nominal, leader, lim)
    assert plan.feasible and plan.min_clearance_m >= lim.clearance_required_m
    assert arrival_s(plan.trajectory, t_now) < arrival_s(detour, t_now) - 1.0
    ts = np.linspace(t_now, 40.0, 3001)
    tr = plan.trajectory
    assert np.max(np.linalg.norm(tr.velocity(ts), axis=1)) <= lim.v_max_mps * (1 + 1e-6)
    assert np.max(np.linalg.norm(tr.acceleration(ts), axis=1)) <= lim.a_max_mps2 * (1 + 1e-6)
    at = np.nonzero(np.linalg.norm(tr.position(ts) - nominal.destination_m, axis=1) <= 0.1)[0]
    assert at.size and ts[at[0]] <= arrival_s(plan.trajectory, t_now) + 0.05


def test_a_leader_that_turns_away_releases_the_follower_from_its_detour():
    """A leader crossing ahead turns away after the follower's e1: the periodic check brings
    the news, a relax puts the follower back on a plan that arrives, the data for every event
    still come (the check keeps the leader's send times) and s >= s_bar holds."""
    from ebca.model.outputs import summarize
    from ebca.model.spec import parse_spec

    d = _spec_dict(l_start=(4.5, 1.5, 1.0))  # crawls across the path near the destination
    d["leader"]["plan"] = {"heading_deg": -90.0, "speed_mps": 0.1}
    d["leader"]["actual"] = {"policy": "switch", "switch_time_s": 2.0, "heading_deg": 90.0,
                             "speed_mps": 0.6}
    run = simulate(parse_spec(d))
    s = summarize(run)
    relaxed = [ev for ev in run.events if ev["kind"] == "plan" and ev.get("relax")]
    assert s["collision_free"] and relaxed
    assert all(ev["data_available"] for ev in run.events if ev["kind"] == "e0")
    # on time (5 m at 0.5 m/s); the detour against the crawling plan would hold it off longer
    assert s["reached_destination"] and s["arrival_time_s"] <= 5.0 / 0.5 + 0.5


# --------------------------------------------------------------------------- arrive, then step aside

@settings(max_examples=60, deadline=None)
@given(delay=st.floats(-1.5, 3.0), ramp=st.floats(0.0, 6.0), rise=st.floats(0.0, 20.0),
       hold=st.floats(0.0, 6.0), move=st.floats(0.5, 3.0), blend=st.floats(0.5, 12.0),
       off=st.tuples(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5)))
def test_a_plans_reported_arrival_is_where_it_is_at_the_destination(delay, ramp, rise, hold, move, blend,
                                                                    off):
    """arrival_s (which the relax edge and the choice of plans compare) is a time at which the
    plan is at its destination, for a bump laid on a re-timed nominal and handed over by a
    blend in any order: a bump rising after the base's arrival but while the hand-over still
    runs (hurry there, then step aside) holds the plan off the destination until it is over."""
    from ebca.model.planner import arrival_s
    from ebca.model.trajectory import Blend, OffsetBump

    nominal = StraightWithStop(np.array([0.0, 0.0, 1.0]), np.array([4.0, 2.0, 1.0]), 0.5, 5.0)
    warp = TimeWarp(nominal, 0.0, min(delay, 1.0), ramp, 0.5, 1.0)
    o = np.array([off[0], off[1], 0.0])
    bump = OffsetBump(warp, o, rise, rise + move + hold, 0.4 * move, 0.6 * move)
    plan = Blend(nominal, bump, 1.0, blend)
    t_arr = arrival_s(plan, np.inf)
    assert t_arr >= 1.0 + blend  # never while the hand-over runs
    np.testing.assert_allclose(plan.position(t_arr), nominal.destination_m, atol=1e-6)
    if np.linalg.norm(o) > 0.1 and rise < t_arr < bump.end_s:
        raise AssertionError("reported arrival inside the bump")  # off the destination there


def _crawler(nominal, dest_gap_m: float, speed: float, t_over_s: float, angle: float):
    """A leader plan that passes dest_gap_m from the destination at t_over_s, heading angle."""
    d = np.array([np.cos(angle), np.sin(angle), 0.0])
    closest = nominal.destination_m + dest_gap_m * np.array([-d[1], d[0], 0.0])
    start = closest - speed * t_over_s * d
    return Polyline(np.array([start, start + 60.0 * d]), speed)


@settings(max_examples=10, deadline=None)
@given(lag=st.floats(1.0, 3.0), speed=st.floats(0.1, 0.3), angle=st.floats(0.0, 2 * np.pi),
       gap=st.floats(0.0, 0.4))
def test_a_leader_crawling_over_the_destination_after_the_arrival_is_met_there_then_avoided(
        lag, speed, angle, gap):
    """A leader plan that passes over the destination `lag` s after the nominal arrival, too
    slowly for a detour to wait it out within 3 s: the chosen plan keeps the full clearance
    and the limits and arrives no later than the step-aside plan laid on the nominal whenever
    that one is feasible and fully clear (the choice by arrival among fully clear plans)."""
    from ebca.model.planner import _plan_arrive_aside, arrival_s

    nominal = StraightWithStop(np.array([0.0, 0.0, 1.0]), np.array([4.0, 0.0, 1.0]), 0.5, 5.0)
    leader = _crawler(nominal, gap, speed, nominal.arrival_time_s + lag + 1.6 / speed, angle)
    lim = _limits()
    req = lim.clearance_required_m + lim.margin_m
    plan = plan_evasive(0.1, nominal, nominal, leader, lim)
    aside = _plan_arrive_aside(0.1, nominal, nominal, leader, lim)
    assert aside is None or arrival_s(aside.trajectory, np.inf) == pytest.approx(nominal.arrival_time_s)
    if aside is not None and aside.feasible and aside.min_clearance_m >= req - 1e-3:
        assert plan.feasible and plan.min_clearance_m >= req - 1e-3
        assert arrival_s(plan.trajectory, np.inf) <= arrival_s(aside.trajectory, np.inf) + 1e-6
    if plan.feasible:
        ts = np.linspace(0.1, lookahead_end_s(0.1, nominal, lim), 2001)
        tr = plan.trajectory
        assert np.max(np.linalg.norm(tr.velocity(ts), axis=1)) <= lim.v_max_mps * (1 + 1e-6)
        clear = np.min(np.linalg.norm(tr.position(ts) - leader.position(ts), axis=1))
        assert clear >= plan.min_clearance_m - 0.05
        t_arr = arrival_s(tr, np.inf)
        np.testing.assert_allclose(tr.position(t_arr), nominal.destination_m, atol=1e-6)


def test_the_step_aside_is_found_where_the_old_families_miss():
    """The crawling leader of the bench's plan case 24 in miniature: it reaches the follower's
    destination 1.5 s after the nominal arrival and stays near it for long. Before the step
    aside, every plan kept the follower off its destination until the leader had passed."""
    from ebca.model.planner import arrival_s

    nominal = StraightWithStop(np.array([0.0, 0.0, 1.0]), np.array([4.0, 0.0, 1.0]), 0.5, 5.0)
    leader = _crawler(nominal, 0.0, 0.15, nominal.arrival_time_s + 1.5 + 1.6 / 0.15, np.pi / 2)
    lim = _limits()
    plan = plan_evasive(0.1, nominal, nominal, leader, lim)
    assert plan.feasible and plan.min_clearance_m >= lim.clearance_required_m
    assert arrival_s(plan.trajectory, np.inf) <= nominal.arrival_time_s + 1e-6


# --------------------------------------------------------------------------- hurry in, then step aside

def _onto(nominal, speed: float, t_over_s: float, angle: float):
    """A leader plan that crosses the destination itself at t_over_s, heading angle."""
    d = np.array([np.cos(angle), np.sin(angle), 0.0])
    start = nominal.destination_m - speed * t_over_s * d
    return Polyline(np.array([start, start + 60.0 * d]), speed)


@settings(max_examples=8, deadline=None)
@given(speed=st.floats(0.15, 0.4), early=st.floats(1.0, 5.0), angle=st.floats(0.0, 2 * np.pi),
       vmax=st.floats(0.9, 1.4), t_now=st.floats(0.0, 1.5))
def test_a_hurry_keeps_the_path_never_slows_and_arrives_when_it_says(speed, early, angle, vmax, t_now):
    """Every hurry the planner offers (_hurry_warps) flies the nominal's own path (no point off
    its segment: the corridor is the path itself), never slower than the base (sigma' >= 1),
    within v_F,max, is at the destination at its reported arrival and earlier than the base
    by more than the warp family's deepest speed-up."""
    from ebca.model.planner import _WARP_DELAYS_S, _hurry_warps, arrival_s
    from ebca.model.trajectory import Blend

    nominal = StraightWithStop(np.array([0.0, 0.0, 1.0]), np.array([4.0, 1.0, 1.0]), 0.4, 2.0)
    arr0 = nominal.arrival_time_s
    leader = _onto(nominal, speed, arr0 - early + 1.7 / speed, angle)
    lim = _limits(v_max_mps=vmax)
    hurries = _hurry_warps(t_now, nominal, nominal, leader, lim, 0.5)
    ts = np.linspace(t_now, arr0 + 2.0, 1201)
    axis = nominal.destination_m - nominal.start_m
    axis = axis / np.linalg.norm(axis)
    for w in hurries:
        p = w.position(ts) - nominal.start_m
        assert np.max(np.linalg.norm(p - np.outer(p @ axis, axis), axis=1)) < 1e-9
        assert np.min(w.sigma(ts, 1)) >= 1.0 - 1e-12
        plan = Blend(nominal, w, t_now, 0.5)
        assert np.max(np.linalg.norm(plan.velocity(ts), axis=1)) <= vmax * (1 + 1e-3)
        t_arr = arrival_s(plan, np.inf)
        np.testing.assert_allclose(plan.position(t_arr), nominal.destination_m, atol=1e-6)
        assert t_arr < arr0 + float(np.min(_WARP_DELAYS_S)) - 0.2


@settings(max_examples=6, deadline=None)
@given(speed=st.floats(0.2, 0.35), early=st.floats(2.0, 4.0), angle=st.floats(0.0, 2 * np.pi))
def test_the_chosen_plan_is_never_later_than_a_fully_clear_hurry(speed, early, angle):
    """A leader plan onto the destination before the nominal arrival: whenever some hurry (or
    hurry then step aside) is feasible and keeps the full capped clearance, the plan chosen
    keeps it too and arrives no later than that one (or than the nominal)."""
    from ebca.model.planner import _flyable, _hurry_warps, _plan_arrive_aside, _plan_on_warp, arrival_s

    nominal = StraightWithStop(np.array([0.0, 0.0, 1.0]), np.array([4.0, 0.0, 1.0]), 0.5, 5.0)
    arr0 = nominal.arrival_time_s
    leader = _onto(nominal, speed, arr0 - early + 1.7 / speed, angle)
    lim = _limits()
    req = lim.clearance_required_m + lim.margin_m
    plan = plan_evasive(0.1, nominal, nominal, leader, lim)
    for w in _hurry_warps(0.1, nominal, nominal, leader, lim, 0.5):
        for c in (_plan_on_warp(0.1, nominal, w, leader, lim, 0.5),
                  _plan_arrive_aside(0.1, nominal, w, leader, lim, np.array([0.5]))):
            if c is None:
                continue
            c = _flyable(c, lim, 0.1)
            if c.feasible and c.min_clearance_m >= req - 1e-3:
                assert plan.feasible and plan.min_clearance_m >= req - 1e-3
                assert arrival_s(plan.trajectory, np.inf) <= max(arrival_s(c.trajectory, np.inf), arr0) + 1e-6


def test_a_leader_onto_the_destination_before_the_arrival_is_beaten_there():
    """The bench's "crowded" misses in miniature: the leader's plan comes within the clearance of
    the destination 2.5 s before the nominal arrival and crawls over it, staying within it until
    after the deadline. Waiting cannot arrive; the follower hurries in, then steps aside, with the full
    clearance."""
    from ebca.model.planner import arrival_s

    nominal = StraightWithStop(np.array([0.0, 0.0, 1.0]), np.array([4.0, 0.0, 1.0]), 0.5, 5.0)
    leader = _onto(nominal, 0.25, 12.0, np.pi / 2)
    lim = _limits()
    ts = np.linspace(nominal.arrival_time_s - 2.5, nominal.arrival_time_s + 3.0, 56)
    assert np.all(np.linalg.norm(leader.position(ts) - nominal.destination_m, axis=1) < 1.65)
    plan = plan_evasive(0.1, nominal, nominal, leader, lim)
    assert plan.feasible and plan.min_clearance_m >= lim.clearance_required_m + lim.margin_m - 1e-3
    assert arrival_s(plan.trajectory, np.inf) <= nominal.arrival_time_s - 2.5


# --------------------------------------------------------------------------- admissibility (bench)

def _bench():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "bench" / "bench_liveness.py"
    spec = importlib.util.spec_from_file_location("bench_liveness", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@settings(max_examples=40, deadline=None)
@given(v0=st.floats(0.2, 0.7), vf=st.floats(0.8, 1.4), af=st.floats(0.5, 15.0), dist=st.floats(1.0, 8.0))
def test_the_earliest_arrival_is_the_fastest_straight_run(v0, vf, af, dist):
    """earliest_arrival_s (the start of the window the admissibility test uses) is the time of
    the fastest run within v_F,max and a_F,max from cruise speed: a bang-bang run integrated
    finely (its speed raised before each step, so it is ahead of the exact run) gets there at
    most a step earlier and within 2 ms of it: the window misses no arrival."""
    from ebca.model.outputs import DESTINATION_TOL_M
    from ebca.model.spec import parse_spec

    b = _bench()
    spec = parse_spec({
        "scenario": {"name": "t", "method": "proposed", "horizon_s": 30.0},
        "safety": {"s_bar_m": 0.5, "e_bar_m": 0.5},
        "follower": {"start_m": [0.0, 0.0, 1.0], "destination_m": [dist + 0.3, 0.0, 1.0],
                     "cruise_speed_mps": v0, "v_max_mps": vf, "a_max_mps2": af},
        "leader": {"start_m": [0.0, 5.0, 1.0], "v_max_mps": 0.5,
                   "plan": {"heading_deg": 90, "speed_mps": 0.3}}}, "t")
    t_min = b.earliest_arrival_s(spec)
    dt, x, v, t = 1e-4, 0.0, v0, 0.0
    while x < dist + 0.3 - DESTINATION_TOL_M:
        v = min(v + af * dt, vf)
        x += v * dt
        t += dt
    assert t_min <= t + dt + 1e-9 and abs(t - t_min) < 2e-3


def _near_case(b, dx: float, dy: float, heading: float, speed: float, switch: float | None):
    from ebca.model.spec import parse_spec

    leader = {"start_m": [4.0 + dx, 1.0 + dy, 1.0], "v_max_mps": 0.5,
              "plan": {"heading_deg": heading, "speed_mps": speed}}
    if switch is not None:
        leader["actual"] = {"policy": "switch", "switch_time_s": switch,
                            "heading_deg": (heading + 90.0) % 360.0, "speed_mps": speed}
    return parse_spec({
        "scenario": {"name": "t", "method": "proposed", "horizon_s": 20.0},
        "safety": {"s_bar_m": 0.6, "e_bar_m": 0.5},
        "follower": {"start_m": [0.0, 0.0, 1.0], "destination_m": [4.0, 1.0, 1.0], "cruise_speed_mps": 0.5,
                     "v_max_mps": 1.2, "a_max_mps2": 10.0},
        "leader": leader}, "t")


@settings(max_examples=40, deadline=None)
@given(dx=st.floats(-1.5, 1.5), dy=st.floats(-1.5, 1.5), heading=st.floats(0.0, 360.0),
       speed=st.floats(0.005, 0.12), switch=st.one_of(st.none(), st.floats(0.0, 10.0)))
def test_a_case_marked_unreachable_has_the_leader_near_the_destination_all_window(dx, dy, heading, speed,
                                                                                 switch):
    """Soundness of the bench's admissibility test, from the case data alone: a case marked
    unreachable (e1-blocked) has the leader within s_bar (s_bar + e_bar) of every point of the
    destination tolerance at every instant of [earliest possible arrival, deadline], checked on
    a grid 8x finer than the test's; the marks nest (unreachable implies e1-blocked)."""
    from ebca.model.leader import leader_from_spec
    from ebca.model.outputs import DESTINATION_TOL_M

    b = _bench()
    spec = _near_case(b, dx, dy, heading, speed, switch)
    dest = np.asarray(spec.follower_destination_m)
    marks = {}
    for radius in (spec.s_bar_m, spec.s_bar_m + spec.e_bar_m):
        marks[radius] = b.leader_keeps_destination(spec, radius)
        if marks[radius]:
            t0, t1 = b.arrival_window_s(spec)
            ts = np.linspace(t0, t1, 6401)
            near = np.linalg.norm(leader_from_spec(spec).positions(ts) - dest, axis=1)
            assert np.all(near + DESTINATION_TOL_M < radius)
    if marks[spec.s_bar_m]:
        assert marks[spec.s_bar_m + spec.e_bar_m]


@settings(max_examples=20, deadline=None)
@given(index=st.integers(0, 100_000), policy=st.sampled_from(["plan", "switch", "pursuit"]))
def test_the_bench_draws_3d_cases_with_the_planar_cases_horizontal_draws(index, policy):
    """bench_liveness --vertical: every case is a valid 3-D spec (a ground, so the planner may
    also step up or down), its horizontal geometry that of the planar case of the same index."""
    b = _bench()
    flat, up = b.case_spec(policy, 13, index, vertical=False), b.case_spec(policy, 13, index, vertical=True)
    assert flat.z_min_m is None and up.z_min_m == 0.0
    dest_up, dest_flat = np.asarray(up.follower_destination_m), np.asarray(flat.follower_destination_m)
    np.testing.assert_allclose(dest_up[:2], dest_flat[:2])
    assert dest_up[2] > dest_flat[2]
    assert up.s_bar_m == flat.s_bar_m and up.e_bar_m == flat.e_bar_m


# --------------------------------------------------------------------------- liveness III (issue 13)

@settings(max_examples=8, deadline=None)
@given(length=st.floats(3.0, 7.0), cruise=st.floats(0.3, 0.7), vmax=st.floats(0.8, 1.4),
       a_max=st.floats(8.0, 15.0), frac=st.floats(0.0, 0.5), angle=st.floats(0.0, 2 * np.pi))
def test_a_minimum_time_run_keeps_the_path_and_the_limits_and_arrives_when_it_says(
        length, cruise, vmax, a_max, frac, angle):
    """Every minimum-time run offered (planner_moves.min_time_runs) flies the nominal's own segment
    (never off it, never back up), within v_F,max and the evasive acceleration budget on a fine grid
    (not only the planner's), is at the destination at its reported arrival, and arrives earlier
    than the plan it is asked to beat."""
    from ebca.model.planner import arrival_s
    from ebca.model.planner_moves import min_time_runs

    d = np.array([np.cos(angle), np.sin(angle), 0.0])
    start = np.array([0.0, 0.0, 1.0])
    nominal = StraightWithStop(start, start + length * d, cruise, 0.5)
    lim = _limits(v_max_mps=vmax, a_max_mps2=a_max, a_evasive_mps2=0.5 * a_max)
    t_now = frac * nominal.arrival_time_s
    far = Polyline(np.array([[40.0, 40.0, 1.0], [41.0, 40.0, 1.0]]), 0.1)
    beat = nominal.arrival_time_s
    plans = min_time_runs(t_now, nominal, nominal, far, lim, beat)
    assert plans  # far from the leader, v_F,max > cruise: a faster run always exists
    ts = np.linspace(t_now, beat + 2.0, 4001)
    for plan in plans:
        if not plan.feasible:
            continue
        tr = plan.trajectory
        p = tr.position(ts) - start
        assert np.max(np.linalg.norm(p - np.outer(p @ d, d), axis=1)) < 1e-6  # on the segment
        assert np.min(tr.velocity(ts) @ d) >= -1e-9  # never backs up
        assert np.max(np.linalg.norm(tr.velocity(ts), axis=1)) <= vmax * (1 + 1e-6)
        assert np.max(np.linalg.norm(tr.acceleration(ts), axis=1)) <= lim.a_evasive_mps2 * (1 + 1e-3)
        t_arr = arrival_s(tr, np.inf)
        assert t_arr < beat
        np.testing.assert_allclose(tr.position(t_arr), nominal.destination_m, atol=1e-6)


def test_a_minimum_time_run_beats_the_hurry_where_the_destination_is_clear_only_early():
    """A leader plan onto the destination shortly after the earliest a hurry can get there: the
    planner's choice arrives before the leader is near (full clearance) and earlier than every
    hurry it offers, by braking harder than the nominal (the run family, not the re-timing)."""
    from ebca.model.planner import _hurry_warps, arrival_s

    nominal = StraightWithStop(np.array([0.0, 0.0, 1.0]), np.array([5.0, 0.0, 1.0]), 0.4, 0.5)
    lim = _limits(v_max_mps=1.0)
    hurries = _hurry_warps(0.1, nominal, nominal, Polyline(np.array([[40.0, 40, 1], [41, 40, 1]]), 0.1),
                           lim, 0.5)
    best_hurry = min(w.arrival_time_s for w in hurries)
    # the leader is within the clearance radius of the destination before the best hurry arrives
    leader = _onto(nominal, 0.25, best_hurry - 0.3 + 1.7 / 0.25, np.pi / 2)
    plan = plan_evasive(0.1, nominal, nominal, leader, lim)
    assert plan.feasible and plan.min_clearance_m >= lim.clearance_required_m + lim.margin_m - 1e-3
    assert arrival_s(plan.trajectory, np.inf) < best_hurry


@settings(max_examples=6, deadline=None)
@given(t_esc=st.floats(1.0, 3.0), dur=st.floats(0.8, 2.0), angle=st.floats(-0.6, 0.6))
def test_hurries_from_an_escape_keep_the_limits_and_arrive_when_they_say(t_esc, dur, angle):
    """From a running escape the hurries laid on the warp family's hand-overs
    (planner_moves.hurry_from_escape) are within v_F,max and a_F,max on a fine grid, reach the
    destination at their reported arrival, earlier than the hand-over they hurry, and the chosen
    plan from the escape arrives no later than any of them that is feasible with the full capped
    clearance (or than the nominal)."""
    from ebca.model.planner import _flyable, _plan_warp_from, arrival_s
    from ebca.model.planner_moves import hurry_from_escape
    from ebca.model.trajectory import Flee

    nominal = StraightWithStop(np.array([0.0, 0.0, 1.0]), np.array([8.0, 0.0, 1.0]), 0.4, 2.0)
    lim = _limits(a_max_mps2=12.0)
    full = replace(lim, a_evasive_mps2=lim.a_max_mps2)
    d = np.array([np.sin(angle), np.cos(angle), 0.0])
    flee = Flee(nominal.position(t_esc), nominal.velocity(t_esc), 1.2 * d, t_esc, 0.3)
    t_now = t_esc + dur
    far = Polyline(np.array([[30.0, 30.0, 1.0], [31.0, 30.0, 1.0]]), 0.1)
    warp = _plan_warp_from(t_now, flee, nominal, nominal, far, full, np.array([2.0, 4.0, 7.0]), True)[0]
    plans = hurry_from_escape(t_now, [warp], far, full, nominal.arrival_time_s)
    assert plans or not warp.feasible  # a feasible hand-over, the leader far: a hurry exists
    ts = np.linspace(t_now, 60.0, 6001)
    req = lim.clearance_required_m + lim.margin_m
    chosen = plan_evasive(t_now, flee, nominal, far, lim)
    for p in plans:
        p = _flyable(p, full, t_now)
        if not p.feasible:
            continue
        tr = p.trajectory
        assert np.max(np.linalg.norm(tr.velocity(ts), axis=1)) <= lim.v_max_mps * (1 + 1e-6)
        assert np.max(np.linalg.norm(tr.acceleration(ts), axis=1)) <= lim.a_max_mps2 * (1 + 1e-6)
        t_arr = arrival_s(tr, np.inf)
        np.testing.assert_allclose(tr.position(t_arr), nominal.destination_m, atol=1e-6)
        assert t_arr < arrival_s(warp.trajectory, np.inf)  # earlier than the hand-over it hurries
        if p.min_clearance_m >= req - 1e-3:  # (being early is not preferred to being on time)
            assert arrival_s(chosen.trajectory, np.inf) <= max(t_arr, nominal.arrival_time_s) + 1e-6


def test_relax_edges_for_a_late_plan_on_the_path_and_in_the_earlier_method():
    """The relax is offered where a late plan can run: in `evasive` and in `nominal` (a late
    re-timing that took the rejoin edge), for both methods. Each guard implies what an e1 plan
    needs (no e2, d_best > s_bar + e_bar), no conflict on the data, a gain >= dt_gain, and a
    candidate either fully clear or no closer than the plan flown (within the stated tolerance);
    each is disjoint from its location's e1 and goes to `evasive` (a new plan, its rejoin ahead).
    The on-time tier (a candidate by the deadline t_due replacing a plan flown past it) is the
    third way to the clearance condition, and a real one: without it the guard implies less."""
    import sympy as sp
    from ebca.model.automaton import sym
    from ebca.model.protocol import FOLLOWER, RELAX_CLEARANCE_TOL_M, build_network
    from ebca.proofs.rules_read import implied, spec_env

    s_bar, e_bar, d_best, d_plan = sym("s_bar"), sym("e_bar"), sym("d_best"), sym("d_plan")
    for name in ("paper-3", "paper-1"):  # the proposed and the earlier method
        spec = load_spec(SCENARIOS / f"{name}.toml")
        follower = build_network(spec).automaton(FOLLOWER)
        env = spec_env(spec)
        relax = [e for e in follower.edges if e.label == "relax"]
        assert sorted(e.source for e in relax) == ["evasive", "nominal"]
        for e in relax:
            assert e.target == "evasive" and e.trigger == "?data"
            e1 = [x for x in follower.edges_from(e.source) if x.label == "e1" and x.trigger == "?data"]
            on_time = sp.And(sym("a_best") <= sym("t_due"), sym("a_plan") > sym("t_due"))
            clear_or_no_closer = sp.Or(d_best > s_bar + 2 * e_bar, d_best >= d_plan - RELAX_CLEARANCE_TOL_M)
            for claim in (sym("d_now") > s_bar + e_bar, d_best > s_bar + e_bar, sym("gain") >= sym("dt_gain"),
                          sp.Or(clear_or_no_closer, on_time),
                          sp.Or(sym("changed") <= 0, d_plan > s_bar + 2 * e_bar)):
                assert implied(e.guard, claim, env), (name, e.source, claim)
            assert implied(e.guard, sp.Not(e1[0].guard), env)
            assert not implied(e.guard, sp.Or(d_best >= d_plan, on_time), env)  # the tolerance is real
            assert not implied(e.guard, clear_or_no_closer, env)  # the on-time tier is real
        checks = [e for e in follower.edges if e.label == "check"]
        expected = ["evasive", "nominal"] if spec.method == "proposed" else []
        assert sorted(e.source for e in checks) == expected


# --- relax back-off (proofs/README 5, "Relax attempts") ---

def _relax_and_data_edges(method: str):
    from ebca.model.protocol import FOLLOWER, build_network
    spec = load_spec(SCENARIOS / "paper-3.toml")
    spec = spec.with_method(method)
    follower = build_network(spec).automaton(FOLLOWER)
    return ([e for e in follower.edges if e.label == "relax"],
            [e for e in follower.edges if e.label == "data" and e.trigger == "?data"
             and e.source in ("nominal", "evasive")])


@pytest.mark.parametrize("method", ["proposed", "earlier"])
def test_every_relax_edge_waits_for_the_back_off_and_every_data_edge_sets_it(method):
    """The back-off is the automaton's: a relax guard without `t >= t_relax`, or a data edge that
    forgets the attempt, would plan a candidate at every receipt again."""
    import sympy as sp
    from ebca.model.protocol import RELAX_BACKOFF
    relax, data = _relax_and_data_edges(method)
    assert relax and data
    t, t_relax = sp.Symbol("t", real=True), sp.Symbol("t_relax", real=True)
    for e in relax:
        assert (t >= t_relax) in sp.And.make_args(e.guard), e
    for e in data:
        assert dict(e.resets).get("t_relax") == dict(RELAX_BACKOFF)["t_relax"], e


def test_relax_attempts_are_spaced_by_the_back_off_and_change_no_plan():
    """A leader crawling beside the path keeps the follower in a chain of events (one receipt
    every ~0.07 s): each receipt planned a relax candidate before. The attempts are now at least
    dt_relax apart, and the plans installed and the separation are those of attempting at every
    receipt (the reference outcomes pin the same on every shipped scenario)."""
    from ebca.model.rules import RELAX_RETRY_S
    from ebca.proofs.exhaustive import Adversary, run_one
    spec = load_spec(SCENARIOS / "paper-3.toml")
    adv = Adversary("switch", 3.0, 90.0, 0.0, (), (), (), 0.2)
    from ebca.model.simulator import Simulator
    from ebca.proofs.exhaustive import AdversaryChannel, network_for, spec_with_adversary
    s = spec_with_adversary(spec, adv)
    run = Simulator(s, AdversaryChannel(adv), network=network_for(s, {})).run()
    tries = [e["t"] for e in run.events if e["kind"] == "check" and e.get("tried")]
    receipts = [e["t"] for e in run.events if e["kind"] == "check"]
    assert len(tries) >= 5 and len(receipts) > 3 * len(tries)
    assert min(np.diff(tries)) >= RELAX_RETRY_S - 1e-9
    assert run_one((0, spec, adv, {})).collision_free


# --------------------------------------------------------------------------- liveness IV (session 8)

@settings(max_examples=5, deadline=None)
@given(speed=st.floats(0.15, 0.4), early=st.floats(0.0, 5.0), angle=st.floats(0.0, 2 * np.pi),
       t_now=st.floats(0.0, 1.0))
@example(speed=0.25, early=0.0, angle=0.0, t_now=0.0)  # where hurry_pre_clear's mutant fails
def test_every_offered_hurry_keeps_the_full_clearance_up_to_its_own_arrival(speed, early, angle, t_now):
    """_hurry_warps offers only re-timings whose plan (the hand-over's weight on the gap to the
    warp) keeps the capped clearance from the leader plan on the planner's coarse grid up to the
    warp's own arrival: what comes after is the step aside's business, what comes before is not
    (kills proofs/mutation.py's hurry_pre_clear, which keeps every feasible re-timing)."""
    from ebca.model.planner import _Family, _hurry_warps, arrival_s
    from ebca.model.trajectory import Blend

    nominal = StraightWithStop(np.array([0.0, 0.0, 1.0]), np.array([4.0, 0.0, 1.0]), 0.5, 5.0)
    leader = _onto(nominal, speed, nominal.arrival_time_s - early + 1.7 / speed, angle)
    lim = _limits()
    req = lim.clearance_required_m + lim.margin_m
    coarse = _Family(t_now, nominal, nominal, leader, lim, max(lim.grid_dt_s, 0.1))
    for w in _hurry_warps(t_now, nominal, nominal, leader, lim, 0.5):
        plan = Blend(nominal, w, t_now, 0.5)
        ts = coarse.ts[coarse.ts <= arrival_s(plan, np.inf)]
        gap = np.linalg.norm(plan.position(ts) - leader.position(ts), axis=1)
        assert np.min(gap) >= req - 1e-3 - 1e-9


def _plan_of(delay_s: float, clear_m: float, feasible: bool = True, blend_s: float = 1.0):
    from ebca.model.planner import Plan

    return Plan(StraightWithStop(np.zeros(3), np.array([1.0, 0.0, 0.0]), 0.5, 1.0), "evasive", 0.0,
                clear_m, (0.0, 0.0, 0.0), blend_s, feasible, delay_s)


_DELAY = st.floats(-3.0, 8.0)
_CLEAR = st.floats(0.0, 3.0)


@settings(max_examples=100, deadline=None)
@given(d1=_DELAY, c1=_CLEAR, d2=_DELAY, c2=_CLEAR, least=st.floats(0.5, 1.5), on_time=st.floats(0.5, 3.0))
def test_an_on_time_plan_with_the_rules_clearance_beats_a_late_fully_clear_one(d1, c1, d2, c2, least,
                                                                                on_time):
    """_plan_key's tiers: among feasible plans, fully clear and on time first; then on time with
    more than the least clearance the rules install (s_bar + e_bar + margin) over any late plan,
    however clear; within a tier the capped clearance, then the delay. Without a least clearance
    (nan) the order is clearance first, as before: a fully clear plan beats every less clear one."""
    from ebca.model.planner import _plan_key

    req = 1.65
    p, q = _plan_of(d1, c1), _plan_of(d2, c2)
    k = lambda x, lst=least: _plan_key(x, req, lst, on_time)  # noqa: E731
    if d1 <= on_time and c1 > least and d2 > on_time:
        assert k(p) > k(q)
    if d1 <= on_time and c1 >= req and not (d2 <= on_time and c2 >= req - 1e-3):
        assert k(p) > k(q)
    if d1 <= on_time and d2 <= on_time and c1 >= req and c2 >= req and d1 < d2 - 1e-9 and d2 > 0:
        assert k(p) > k(q)
    old = lambda x: _plan_key(x, req, float("nan"), on_time)  # noqa: E731
    if c1 >= req and c2 < req - 1e-3:
        assert old(p) > old(q)
    if min(c1, req) > min(c2, req) + 1e-3:
        assert old(p) > old(q)
    assert _plan_key(_plan_of(d1, c1, False), req, least, on_time) < k(_plan_of(d2, c2, True))


@settings(max_examples=3, deadline=None)
@given(angle=st.floats(0.0, 2 * np.pi), frac=st.floats(0.2, 0.8))
def test_a_leader_parked_near_the_destination_is_passed_on_time_with_the_rules_clearance(angle, frac):
    """A leader parked beside the destination, closer than the full e1 clearance (s_bar + 2 e_bar)
    but farther than what the rules install a plan with (s_bar + e_bar): the clearance-first choice
    has no fully clear plan that arrives (the conflict never ends) and keeps the follower off its
    destination; with clearance_least_m set, the planner arrives on time, its plan feasible within
    the limits and keeping more than clearance_least_m from the leader on a fine grid."""
    from ebca.model.planner import _on_time_s, arrival_s

    nominal = StraightWithStop(np.array([0.0, 0.0, 1.0]), np.array([4.0, 0.0, 1.0]), 0.5, 1.0)
    least, req = 1.15, 1.6 + 0.05
    r = least + 0.1 + frac * (req - least - 0.2)
    park = nominal.destination_m + r * np.array([np.cos(angle), np.sin(angle), 0.0])
    if park[0] < 4.0 + 0.2:  # beside or beyond the destination, not on the path before it
        park = nominal.destination_m + r * np.array([abs(np.cos(angle)) + 0.3, np.sin(angle), 0.0]) / \
            np.hypot(abs(np.cos(angle)) + 0.3, np.sin(angle))
    leader = Polyline(np.array([park, park + np.array([1e-3, 0.0, 0.0])]), 1e-6)
    lim = replace(_limits(), clearance_least_m=least)
    old = plan_evasive(0.2, nominal, nominal, leader, replace(lim, clearance_least_m=float("nan")))
    new = plan_evasive(0.2, nominal, nominal, leader, lim)
    late = nominal.arrival_time_s + _on_time_s(nominal, lim)
    assert arrival_s(old.trajectory, np.inf) > late
    assert new.feasible and arrival_s(new.trajectory, np.inf) <= late + 1e-6
    ts = np.linspace(0.2, nominal.arrival_time_s + 12.0, 4001)
    gap = np.linalg.norm(new.trajectory.position(ts) - leader.position(ts), axis=1)
    assert np.min(gap) > least - 0.01  # the planner's grid is 0.05 s; the leader does not move


# --------------------------------------------------------------------------- liveness V (session 9)

def _relax_world(late_s: float):
    """A world of paper-3 whose follower flies the nominal re-timed late_s later (a late plan)."""
    from ebca.model.planner import Plan
    from ebca.model.simulator import Simulator

    w = Simulator(load_spec(SCENARIOS / "paper-3.toml")).world
    nom = w.follower.nominal
    late = TimeWarp(nom, late_s, 0.0, 0.0, 1.0, 1.0)
    w.follower.plan = Plan(late, "evasive", np.inf, 2.0, (0.0, 0.0, 0.0), 1.0, True)
    return w


_SIG = st.floats(-5.0, 5.0)


@settings(max_examples=200, deadline=None)
@given(late=st.floats(0.0, 4.0), d_now=_SIG, d_plan=_SIG, changed=st.sampled_from([0.0, 1.0]),
       t=st.floats(0.0, 10.0), t_relax=st.floats(0.0, 10.0), t_e1=st.floats(-1.0, 10.0),
       d_best=_SIG, t_free=st.floats(-1.0, 5.0), a_best=st.floats(0.0, 40.0), share=st.floats(0.0, 1.0),
       location=st.sampled_from(["evasive", "nominal", "emergency", "init"]))
def test_the_relax_pre_filter_is_the_automatons_guard(late, d_now, d_plan, changed, t, t_relax, t_e1,
                                                       d_best, t_free, a_best, share, location):
    """rules.receipt_signals plans a relax candidate only where the location's relax guard (read
    from the automaton) can hold: whenever the guard holds for some candidate (any clearance,
    first event, arrival, and a gain up to how late the plan flown is), the pre-filter holds; and
    where the pre-filter holds, the best conceivable candidate passes the guard (so it repeats no
    atom of its own: removing t >= t_relax from the guard removes it from the pre-filter too)."""
    from ebca.model.planner import arrival_s
    from ebca.model.rules import _relax_may_hold

    w = _relax_world(late)
    w.vars.update(t_relax=t_relax, t_e1=t_e1)
    sig = {"d_now": d_now, "d_plan": d_plan, "changed": changed}
    guard = w.relax_guards.get(location)
    pre = _relax_may_hold(w, t, location, dict(sig))
    if guard is None:
        assert location in ("emergency", "init") and not pre
        return
    fn, names = guard
    a_plan = arrival_s(w.follower.plan.trajectory, t)
    bound = a_plan - arrival_s(w.follower.nominal, t)
    cand = {"d_best": d_best, "t_free": t_free, "a_best": a_best, "a_plan": a_plan, "gain": share * bound}
    vals = {**w.vars, "t": t, **sig, **cand}
    if fn(*(vals[n] for n in names)):
        assert pre
    best = {**vals, "d_best": 1e9, "t_free": 1e9, "a_best": -1e9, "gain": bound}
    assert pre == bool(fn(*(best[n] for n in names)))
    if t < t_relax:  # the back-off is the guard's own atom, and the pre-filter reads it
        assert not pre


@settings(max_examples=100, deadline=None)
@given(d_best_frac=st.floats(0.01, 0.99), a_best_off=st.floats(-3.0, 3.0), a_plan_off=st.floats(-3.0, 6.0),
       below_plan=st.floats(0.02, 1.0))
def test_a_relax_to_an_on_time_plan_may_replace_a_late_one_with_the_rules_clearance(
        d_best_frac, a_best_off, a_plan_off, below_plan):
    """The relax guard's on-time tier (switch 119 of seed 13): a candidate closer than the full e1
    clearance and than the plan flown, but above s_bar + e_bar, is installed iff it arrives by the
    deadline t_due and the plan flown does not; the deadline is the planner's own (on_time_deadline_s,
    where _plan_key's tiers end), and below s_bar + e_bar nothing is installed."""
    from ebca.model.planner import _on_time_s, _plan_key, on_time_deadline_s
    from ebca.model.protocol import RELAX_CLEARANCE_TOL_M
    from ebca.model.rules import RELAX_MIN_GAIN_S

    w = _relax_world(0.0)
    s_bar, e_bar = w.spec.s_bar_m, w.spec.e_bar_m
    t_due = w.vars["t_due"]
    assert t_due == on_time_deadline_s(w.follower.nominal, w.limits)
    fn, names = w.relax_guards["evasive"]
    d_best = s_bar + e_bar + d_best_frac * e_bar
    a_best, a_plan = t_due + a_best_off, t_due + a_plan_off
    vals = {**w.vars, "t": 5.0, "t_relax": 0.0, "t_e1": -10.0, "d_now": 5.0, "changed": 0.0, "t_free": 10.0,
            "d_plan": d_best + RELAX_CLEARANCE_TOL_M + below_plan, "d_best": d_best, "a_best": a_best,
            "a_plan": a_plan, "gain": a_plan - a_best}
    holds = bool(fn(*(vals[n] for n in names)))
    assert holds == (a_best <= t_due and a_plan > t_due and a_plan - a_best >= RELAX_MIN_GAIN_S)
    vals["d_best"] = s_bar + e_bar - 1e-6
    assert not fn(*(vals[n] for n in names))
    # the deadline is where _plan_key's on-time tiers end
    arrival0 = w.follower.nominal.arrival_time_s
    p = _plan_of(a_best - arrival0, d_best)
    tier = _plan_key(p, w.limits.clearance_required_m + w.limits.margin_m, s_bar + e_bar,
                     _on_time_s(w.follower.nominal, w.limits))[1]
    if abs(a_best_off) > 1e-6:  # (at the deadline itself rounding decides)
        assert (tier >= 2) == (a_best <= t_due)


def _interrupted(kind: str, nominal):
    """A plan an e2 interrupts: the nominal itself, or a detour laid on it."""
    from ebca.model.planner import Plan
    from ebca.model.trajectory import Blend, OffsetBump

    if kind == "nominal":
        return Plan(nominal, "nominal", 0.0, np.nan, (0.0, 0.0, 0.0), 0.0, True)
    bump = OffsetBump(nominal, np.array([0.0, 0.8, 0.0]), 2.0, 6.0, 1.0, 1.5)
    return Plan(Blend(nominal, bump, 0.5, 1.0), "evasive", bump.end_s, 2.0, (0.0, 0.8, 0.0), 1.0, True)


def _escape_from_interrupted(kind: str, cruise_mps: float, t_esc_s: float, angle: float):
    """An e2 at t_esc_s on a 6-m nominal (or a detour on it): full-speed escape along angle, the
    leader far away. Returns (nominal, limits, the limits at full evasive acceleration, interrupted
    plan, escape, its ramp time s, leader)."""
    from ebca.model.trajectory import SMOOTHSTEP_MAX_D1, Flee

    nominal = StraightWithStop(np.array([0.0, 0.0, 1.0]), np.array([6.0, 0.0, 1.0]), cruise_mps, 2.0)
    lim = replace(_limits(a_max_mps2=12.0), clearance_least_m=1.0)
    full = replace(lim, a_evasive_mps2=lim.a_max_mps2)
    before = _interrupted(kind, nominal)
    p0, v0 = before.trajectory.position(t_esc_s), before.trajectory.velocity(t_esc_s)
    d = np.array([np.sin(angle), np.cos(angle), 0.0])
    ramp = float(np.linalg.norm(lim.v_max_mps * d - v0)) * SMOOTHSTEP_MAX_D1 / 12.0
    flee = Flee(p0, v0, lim.v_max_mps * d, t_esc_s, ramp)
    far = Polyline(np.array([[30.0, 30.0, 1.0], [31.0, 30.0, 1.0]]), 0.1)
    return nominal, lim, full, before, flee, ramp, far


@settings(max_examples=5, deadline=None)
@given(t_esc=st.floats(1.0, 4.0), dur=st.floats(0.0, 0.2), angle=st.floats(0.0, 2 * np.pi),
       kind=st.sampled_from(["nominal", "detour"]))
def test_a_return_onto_the_interrupted_plan_keeps_the_limits_and_arrives_when_it_says(t_esc, dur, angle,
                                                                                       kind):
    """After an e2 (an escape past its ramp by dur, the leader far away: data were lost, nothing
    else changed)
    every hand-over back onto the interrupted plan that _flyable passes is within v_F,max and
    a_F,max on a fine grid, starts at the escape's state (position to acceleration), is the
    interrupted plan delayed by its shift once the hand-over is over, and is at the destination at
    its reported arrival; the chosen return arrives no later than the earliest of them."""
    from ebca.model.planner import _flyable, arrival_s
    from ebca.model.planner_moves import resume_from_escape
    from ebca.model.trajectory import Blend

    nominal, lim, full, before, flee, ramp, far = _escape_from_interrupted(kind, 0.5, t_esc, angle)
    t_now = t_esc + ramp + dur  # (within the ramp a hand-over adds to a_F,max: none may be feasible)
    plans = [_flyable(p, full, t_now) for p in resume_from_escape(t_now, flee, before, nominal, far, full)]
    ok = [p for p in plans if p.feasible]
    assert ok  # a short escape, the leader far: the interrupted plan can be met again
    ts = np.linspace(t_now, 40.0, 8001)
    for p in ok:
        tr = p.trajectory
        assert isinstance(tr, Blend)
        assert np.max(np.linalg.norm(tr.velocity(ts), axis=1)) <= lim.v_max_mps * (1 + 1e-6)
        assert np.max(np.linalg.norm(tr.acceleration(ts), axis=1)) <= lim.a_max_mps2 * (1 + 1e-6)
        for k in range(3):
            np.testing.assert_allclose(tr.derivative(t_now, k), flee.derivative(t_now, k), atol=1e-9)
        after = ts[ts >= tr.t0_s + tr.duration_s]
        # the interrupted plan re-timed: delayed by a shift, or (a catch-up) also faster after it
        sig = tr.new.sigma(after) if isinstance(tr.new, TimeWarp) else after
        np.testing.assert_allclose(tr.position(after), before.trajectory.position(sig), atol=1e-9)
        t_arr = arrival_s(tr, np.inf)
        np.testing.assert_allclose(tr.position(t_arr), nominal.destination_m, atol=1e-6)
    chosen = plan_evasive(t_now, flee, nominal, far, lim, interrupted=before)
    assert chosen.feasible
    assert arrival_s(chosen.trajectory, np.inf) <= min(arrival_s(p.trajectory, np.inf) for p in ok) + 1e-6
    # a replan from a return delayed as a whole (seed 57 crashed here: a hurry read the
    # arrival_time_s of a TimeWarp of a blend): its base is a re-timing with an arrival, or the nominal
    from ebca.model.planner import _retimed_base

    shifted = next((p for p in ok if getattr(p.trajectory.new, "shift_s", 0.0) > 0), ok[0])
    base = _retimed_base(shifted.trajectory, nominal)
    assert base is nominal or np.isfinite(base.arrival_time_s)
    crawl = Polyline(np.array([[6.0, 2.5, 1.0], [6.0, -2.5, 1.0]]), 0.2)  # over the destination
    again = plan_evasive(t_now + 0.5, shifted.trajectory, nominal, crawl, lim)
    assert np.isfinite(again.min_clearance_m)



@settings(max_examples=60, deadline=None)
@given(delay=st.floats(-3.0, 3.0), start=st.floats(-2.0, 14.0), accel=st.floats(0.3, 2.0),
       cruise=st.floats(0.5, 6.0), shift=st.floats(0.0, 2.0), whole=st.floats(0.0, 1.5))
def test_a_retimed_plan_is_reported_to_arrive_when_it_gets_there(delay, start, accel, cruise, shift,
                                                                 whole):
    """arrival_s of a re-timing whose ramp still runs when it reaches the destination (seed 13
    plan 83: a speed-up reported at 6.87 s that got there at 19.99 s, so the planner took a late
    plan for an on-time one): the plan is at the destination at the reported time and was not
    there 0.2 s before; also for a plan delayed as a whole on top (resume_from_escape's form)."""
    from ebca.model.planner import arrival_s

    nominal = StraightWithStop(np.array([0.0, 0.0, 1.0]), np.array([5.0, 0.0, 1.0]), 0.5, 2.0)
    delay = min(delay, cruise)  # sigma' >= 0 (TimeWarp's own condition)
    warp = TimeWarp(nominal, shift, delay, start, accel, cruise)
    for tr in (warp, TimeWarp(warp, whole, 0.0, 0.0, 1.0, 1.0)):
        t_arr = arrival_s(tr, np.inf)
        assert np.isfinite(t_arr)
        assert np.linalg.norm(tr.position(t_arr) - nominal.destination_m) <= 1e-6
        assert np.linalg.norm(tr.position(t_arr - 0.2) - nominal.destination_m) > 1e-9  # (a smooth stop)


@settings(max_examples=30, deadline=None)
@given(cross=st.floats(0.2, 0.9), t_cross_frac=st.floats(0.1, 1.2), lspeed=st.floats(0.2, 0.8),
       side=st.sampled_from([-1.0, 1.0]), frac=st.floats(0.0, 0.5))
@example(cross=0.6, t_cross_frac=0.55, lspeed=0.5, side=1.0, frac=0.1)
def test_every_minimum_time_run_offered_keeps_the_clearance_up_to_its_own_arrival(
        cross, t_cross_frac, lspeed, side, frac):
    """A leader plan that crosses the nominal's segment: every minimum-time run offered
    (planner_moves.min_time_runs) stays at least the required clearance (s_bar + 2 e_bar + the
    margin) from the leader's plan from its hand-over to its own arrival, up to what the
    planner's coarse grid can see between its samples (both speeds times half its step)."""
    from ebca.model.planner import arrival_s
    from ebca.model.planner_moves import min_time_runs

    start, length, cruise = np.array([0.0, 0.0, 1.0]), 6.0, 0.5
    nominal = StraightWithStop(start, start + np.array([length, 0.0, 0.0]), cruise, 0.5)
    lim = _limits()
    t_now = frac * nominal.arrival_time_s
    x = cross * length
    t_cross = t_now + t_cross_frac * (nominal.arrival_time_s - t_now)
    reach = lspeed * 40.0  # the leader crosses the segment at x at t_cross, perpendicular to it
    p0 = np.array([x, -side * lspeed * t_cross, 1.0])
    leader = Polyline(np.array([p0, p0 + np.array([0.0, side * reach, 0.0])]), lspeed)
    plans = min_time_runs(t_now, nominal, nominal, leader, lim, nominal.arrival_time_s)
    req = lim.clearance_required_m + lim.margin_m
    slack = (lim.v_max_mps + lspeed) * 0.5 * max(lim.grid_dt_s, 0.1) + 1e-3
    for plan in plans:
        tr = plan.trajectory
        t_arr = arrival_s(tr, np.inf)
        ts = np.linspace(t_now + plan.blend_s, t_arr, 800)
        gap = np.linalg.norm(tr.position(ts) - leader.position(ts), axis=1)
        assert gap.min() >= req - slack, (gap.min(), req, plan)


# --------------------------------------------------------------------------- liveness VI

@settings(max_examples=60, deadline=None)
@given(c1=st.tuples(st.floats(-3, 3), st.floats(-3, 3)), r1=st.floats(0.05, 3.0),
       c2=st.tuples(st.floats(-3, 3), st.floats(-3, 3)), r2=st.floats(0.05, 3.0),
       p=st.tuples(st.floats(-5, 5), st.floats(-5, 5)), seed=st.integers(0, 2**31))
def test_the_lens_bound_is_the_farthest_point_of_the_disk_intersection(c1, r1, c2, r2, p, seed):
    """bench_liveness.lens_max_distance_m, which any_follower_blocked's soundness rests on: no point
    of B(c1, r1) ∩ B(c2, r2) is farther from p than it says (so a case is never marked blocked
    while a point of the reachable set lies outside s_bar), it is attained up to the sampling
    (a dense sampling of the intersection comes within 2 % of the larger radius), and it is
    -inf exactly where the intersection is empty."""
    b = _bench()
    c1, c2, p = np.array(c1), np.array(c2), np.array(p)
    got = float(b.lens_max_distance_m(c1, r1, c2, r2, p)[0])
    rng = np.random.default_rng(seed)
    small_c, small_r = (c1, r1) if r1 <= r2 else (c2, r2)
    ang = rng.uniform(0, 2 * np.pi, 20000)
    rad = small_r * np.sqrt(rng.uniform(0, 1, 20000))
    pts = small_c + np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=1)
    ring = small_c + small_r * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    pts = np.vstack([pts, ring])
    inside = pts[(np.linalg.norm(pts - c1, axis=1) <= r1 + 1e-12)
                 & (np.linalg.norm(pts - c2, axis=1) <= r2 + 1e-12)]
    if got == -np.inf:
        assert len(inside) == 0
        return
    if len(inside) == 0:
        return  # a sliver too thin to sample: only the upper bound can be checked, and it holds
    far = float(np.max(np.linalg.norm(inside - p, axis=1)))
    assert far <= got + 1e-9
    assert got <= far + 0.02 * max(r1, r2) + 1e-9 or len(inside) < 50


@settings(max_examples=25, deadline=None)
@given(dx=st.floats(-1.5, 1.5), dy=st.floats(-1.5, 1.5), heading=st.floats(0.0, 360.0),
       speed=st.floats(0.005, 0.12), switch=st.one_of(st.none(), st.floats(0.0, 10.0)))
def test_infeasible_for_any_follower_contains_unreachable_and_spares_a_free_nominal(dx, dy, heading, speed,
                                                                                   switch):
    """The bench's column no-flw (any_follower_blocked): every case marked unreachable is marked
    (a destination within s_bar of the leader all window blocks every arrival), and a case whose
    nominal run keeps more than s_bar from the leader at every instant (a follower that is safe
    and arrives exists) is never marked."""
    from ebca.model.leader import leader_from_spec

    b = _bench()
    spec = _near_case(b, dx, dy, heading, speed, switch)
    blocked = b.any_follower_blocked(spec)
    if b.leader_keeps_destination(spec, spec.s_bar_m):
        assert blocked
    nominal = StraightWithStop(np.array(spec.follower_start_m), np.array(spec.follower_destination_m),
                               spec.follower_cruise_mps, spec.follower_brake_mps2)
    ts = np.linspace(0.0, b.arrival_window_s(spec)[1], 4001)
    sep = np.linalg.norm(nominal.position(ts) - leader_from_spec(spec).positions(ts), axis=1)
    if np.min(sep) > spec.s_bar_m + 0.01:
        assert not blocked


def test_a_leader_parked_on_the_way_blocks_every_follower_and_one_beside_it_does_not():
    """any_follower_blocked is not vacuous: a leader resting 1 m before the destination with
    s_bar = 2 m walls it off (every point the follower could be at while still arriving in time
    is within s_bar, at the deadline already); moved 3.5 m aside it leaves the nominal free."""
    from ebca.model.spec import parse_spec

    b = _bench()

    def case(side_m: float):
        return parse_spec({
            "scenario": {"name": "t", "method": "proposed", "horizon_s": 20.0},
            "safety": {"s_bar_m": 2.0, "e_bar_m": 0.5},
            "follower": {"start_m": [0.0, 0.0, 1.0], "destination_m": [4.0, 0.0, 1.0],
                         "cruise_speed_mps": 0.5, "v_max_mps": 1.2, "a_max_mps2": 10.0},
            "leader": {"start_m": [3.0, side_m, 1.0], "v_max_mps": 0.5,
                       "plan": {"heading_deg": 90, "speed_mps": 0.0001}}}, "t")

    assert b.any_follower_blocked(case(0.0)) is True
    assert b.any_follower_blocked(case(3.5)) is False


def _timed_tries_decide_as_the_return_guard(run) -> int:
    """Every timed try (a `check` logged with timed=True, protocol._resume_edges) happens while
    escaping with no receipt at that instant, returns (an e1 at that instant) exactly when the
    return's guard holds on its logged signals (d_now, d_best > s_bar + e_bar and t_free >= the
    request lead + spacing), and comes dt_resume after a receipt or the previous try, the retry
    period after an e2 (it sent a NACK: its reply may still come), within dt_resume_window.
    Returns how many tries returned."""
    from ebca.model.rules import RESUME_RETRY_S, RESUME_WINDOW_S

    spec, ev = run.spec, run.events
    thr = spec.s_bar_m + spec.e_bar_m
    tau = run.world.vars["tau_max"]
    returns = 0
    for i, e in enumerate(ev):
        if not (e["kind"] == "check" and e.get("timed")):
            continue
        t = e["t"]
        assert e["location"] == "emergency"
        assert not any(x["kind"] == "receive" and x["t"] == t for x in ev)
        returned = any(x["kind"] == "e1" and x["t"] == t for x in ev[i + 1:])
        ok = (e["d_now"] is not None and e["d_now"] > thr and e["d_best"] is not None and e["d_best"] > thr
              and e["t_free"] is not None and e["t_free"] >= 2 * tau + spec.min_event_spacing_s - 1e-9)
        assert returned == ok
        returns += returned
        arm = [x for x in ev[:i] if x["kind"] == "e2" or (x["kind"] == "receive" and x["direction"] == "LF")]
        tried = [x for x in ev[:i] if x["kind"] == "check" and x.get("timed")]
        last = max(arm + tried, key=lambda x: x["t"])
        nack = last["kind"] == "e2" and any(x["kind"] == "send" and x.get("message") == "nack"
                                            and x["t"] == last["t"] for x in ev)
        gap = max(RESUME_RETRY_S, run.world.retry_period_s()) if nack else RESUME_RETRY_S
        assert abs(t - last["t"] - gap) < 1e-6
        assert t - arm[-1]["t"] <= gap + RESUME_WINDOW_S + 1e-9
    return returns


def test_an_escape_returns_between_receipts_through_the_return_guard():
    """The time-triggered return (protocol._resume_edges): bench case plan #284 of seed 13 missed
    the data for an event at 5.77 s and the reply to its NACK was lost too; before, the follower
    escaped until the next receipt and returned 0.44 s after the e2, when no hand-over onto the
    interrupted plan was feasible any more. Now a timed try returns it with no receipt at that
    instant, every timed try decides as the return's guard and is spaced as armed
    (_timed_tries_decide_as_the_return_guard), and the run stays collision-free. Plan #294 has a
    timed try at 4.06 s whose d_now and d_best pass and whose first event is too near (t_free
    0.19 s < 2 tau_max + spacing 0.37 s): it waits (a return guard without t_free fails here)."""
    from ebca.model.outputs import summarize

    b = _bench()
    run = simulate(b.case_spec("plan", 13, 284))
    assert any(e["kind"] == "check" and e.get("timed") for e in run.events)
    assert _timed_tries_decide_as_the_return_guard(run) >= 1
    assert summarize(run)["collision_free"]
    run = simulate(b.case_spec("plan", 13, 294))
    _timed_tries_decide_as_the_return_guard(run)
    thr = run.spec.s_bar_m + run.spec.e_bar_m
    need = 2 * run.world.vars["tau_max"] + run.spec.min_event_spacing_s
    assert any(e["kind"] == "check" and e.get("timed") and e["d_now"] > thr and (e["d_best"] or 0) > thr
               and e["t_free"] is not None and e["t_free"] < need for e in run.events)
    assert summarize(run)["collision_free"]


@settings(max_examples=6, deadline=None)
@given(index=st.integers(0, 100_000), policy=st.sampled_from(["plan", "switch", "pursuit"]))
def test_timed_returns_of_generated_cases_decide_as_the_return_guard(index, policy):
    """Over generated bench cases (lossy channel, so most have an e2): every timed return try
    decides as the return's guard on its signals, only while escaping and within its window, and
    the run keeps s >= s_bar."""
    from ebca.model.outputs import summarize

    spec = _bench().case_spec(policy, 13, index)
    run = simulate(spec)
    _timed_tries_decide_as_the_return_guard(run)
    s = summarize(run)
    assert s["collision_free"] and s["min_separation_m"] >= spec.s_bar_m


@settings(max_examples=8, deadline=None)
@given(t_esc=st.floats(1.0, 4.0), age=st.floats(0.02, 0.04), angle=st.floats(0.0, 2 * np.pi),
       cruise=st.floats(0.5, 0.75), kind=st.sampled_from(["nominal", "detour"]))
def test_an_escape_caught_early_in_its_ramp_returns_with_a_small_shift(t_esc, age, angle, cruise, kind):
    """An e2 on lost data whose return comes early in the escape's ramp (age s after the e2; seed
    13 switch 194: 0.09 s): for a point mass the escape may stop now (_escapes_braked: a short blend
    into the stop), so a hand-over back onto the interrupted plan delayed by at most 0.5 s is
    flyable, where waiting for the ramp's end (the only start before) often left none (an escape
    against the direction of flight, or a plan at 0.7 m/s or more). Every offered hand-over that
    _flyable passes keeps v_F,max and a_F,max on a fine grid and starts at the escape's state; a
    vehicle that cannot follow a step in acceleration (smooth_handovers) is offered only hand-overs
    from the escape stopped where its ramp ends (C^4)."""
    from ebca.model.planner import _flyable
    from ebca.model.planner_moves import resume_from_escape
    from ebca.model.trajectory import Blend, Flee

    nominal, lim, full, before, flee, ramp, far = _escape_from_interrupted(kind, cruise, t_esc, angle)
    t_now = t_esc + min(age, 0.5 * ramp)
    plans = [_flyable(p, full, t_now) for p in resume_from_escape(t_now, flee, before, nominal, far, full)]
    ok = [p for p in plans if p.feasible]
    assert ok and min(getattr(p.trajectory.new, "shift_s", 0.0) for p in ok) <= 0.5
    ts = np.linspace(t_now, 40.0, 8001)
    for p in ok:
        tr = p.trajectory
        assert np.max(np.linalg.norm(tr.velocity(ts), axis=1)) <= lim.v_max_mps * (1 + 1e-6)
        assert np.max(np.linalg.norm(tr.acceleration(ts), axis=1)) <= lim.a_max_mps2 * (1 + 1e-6)
        for k in range(3):
            np.testing.assert_allclose(tr.derivative(t_now, k), flee.derivative(t_now, k), atol=1e-9)
    smooth = replace(full, smooth_handovers=True)
    for p in resume_from_escape(t_now, flee, before, nominal, far, smooth):
        assert isinstance(p.trajectory, Blend) and isinstance(p.trajectory.old, Flee)


# --------------------------------------------------------------------------- liveness VIII (session 13)

@settings(max_examples=5, deadline=None)
@given(t_esc=st.floats(1.0, 4.0), dur=st.floats(0.0, 0.2), angle=st.floats(0.0, 2 * np.pi),
       kind=st.sampled_from(["nominal", "detour"]), cruise=st.floats(0.35, 0.6))
def test_a_catch_up_after_a_return_wins_back_time_on_the_interrupted_path(t_esc, dur, angle, kind, cruise):
    """After an e2 on lost data the return onto the interrupted plan is delayed by the time the
    escape cost; the catch-ups (planner_moves._catch_ups) fly that plan's own path faster once the
    hand-over is over (sigma' >= 1, never backing up) and so arrive earlier than the plain return
    with the same shift and hand-over, by exactly the share won back (the speed-up is over by the
    arrival, so at most that shift); every one _flyable passes keeps
    v_F,max and a_F,max on a fine grid; and with the leader far away the planner's choice arrives no
    later than every catch-up (a faster return onto the same plan is never refused for a slower one)."""
    from ebca.model.planner import _flyable, arrival_s
    from ebca.model.planner_moves import resume_from_escape
    from ebca.model.trajectory import Blend

    nominal, lim, full, before, flee, ramp, far = _escape_from_interrupted(kind, cruise, t_esc, angle)
    t_now = t_esc + ramp + dur
    offered = resume_from_escape(t_now, flee, before, nominal, far, full)
    plain = {(p.trajectory.new.shift_s, p.blend_s): arrival_s(p.trajectory, np.inf) for p in offered
             if isinstance(p.trajectory.new, TimeWarp) and p.trajectory.new.delay_s == 0.0}
    ups = [p for p in offered if isinstance(p.trajectory.new, TimeWarp) and p.trajectory.new.delay_s < 0.0]
    assert ups  # v_F,max = 1.2 m/s > the plan's speed: a faster replay of it is always offered
    ts = np.linspace(t_now, 40.0, 8001)
    for p in ups:
        tr, w = p.trajectory, p.trajectory.new
        assert isinstance(tr, Blend) and w.ramp_start_s >= t_now + p.blend_s - 1e-12
        after = ts[ts >= tr.t0_s + tr.duration_s]
        assert np.min(w.sigma(after, 1)) >= 1.0 - 1e-12
        np.testing.assert_allclose(tr.position(after), before.trajectory.position(w.sigma(after)), atol=1e-9)
        gain = plain[(w.shift_s, p.blend_s)] - arrival_s(tr, np.inf)
        assert -1e-6 <= gain <= w.shift_s + 1e-6
        # offered only where the speed-up is over by the arrival: it wins back its whole d
        assert w.ramp_start_s + w.accel_s + w.cruise_s <= arrival_s(tr, np.inf) + 1e-9
        assert gain == pytest.approx(-w.delay_s, abs=1e-6)
        np.testing.assert_allclose(tr.position(arrival_s(tr, np.inf)), nominal.destination_m, atol=1e-6)
        q = _flyable(p, full, t_now)
        if q.feasible:
            assert np.max(np.linalg.norm(tr.velocity(ts), axis=1)) <= lim.v_max_mps * (1 + 1e-6)
            assert np.max(np.linalg.norm(tr.acceleration(ts), axis=1)) <= lim.a_max_mps2 * (1 + 1e-6)
    flown = [p for p in (_flyable(p, full, t_now) for p in ups) if p.feasible]
    if flown:
        chosen = plan_evasive(t_now, flee, nominal, far, lim, interrupted=before)
        earliest = min(arrival_s(p.trajectory, np.inf) for p in flown)
        assert arrival_s(chosen.trajectory, np.inf) <= earliest + 1e-6


@settings(max_examples=20, deadline=None)
@given(cross=st.floats(0.3, 0.9), t_cross_frac=st.floats(0.3, 1.2), lspeed=st.floats(0.2, 0.8),
       side=st.sampled_from([-1.0, 1.0]), frac=st.floats(0.0, 0.4), least=st.floats(0.9, 1.5))
@example(cross=0.8, t_cross_frac=0.6, lspeed=0.5, side=1.0, frac=0.05, least=1.2)
def test_a_minimum_time_run_with_the_rules_clearance_keeps_it_up_to_its_arrival(
        cross, t_cross_frac, lspeed, side, frac, least):
    """The on-time tier of the minimum-time run (min_time_runs with least_m, the quick hand-overs
    included): every run offered keeps more than least_m (+ 2 cm) from the leader's plan from its
    hand-over to its own arrival, up to what the coarse grid can see between samples; each plain
    run flies the nominal's segment within v_F,max and the evasive budget where it is feasible;
    every one arrives before the plan to beat."""
    from ebca.model.planner import arrival_s
    from ebca.model.planner_moves import min_time_runs

    start, length, cruise = np.array([0.0, 0.0, 1.0]), 6.0, 0.5
    nominal = StraightWithStop(start, start + np.array([length, 0.0, 0.0]), cruise, 0.5)
    lim = replace(_limits(), clearance_least_m=least)
    t_now = frac * nominal.arrival_time_s
    t_cross = t_now + t_cross_frac * (nominal.arrival_time_s - t_now)
    p0 = np.array([cross * length, -side * lspeed * t_cross, 1.0])
    leader = Polyline(np.array([p0, p0 + np.array([0.0, side * lspeed * 40.0, 0.0])]), lspeed)
    beat = nominal.arrival_time_s + 2.0
    plans = min_time_runs(t_now, nominal, nominal, leader, lim, beat, least_m=least)
    slack = (lim.v_max_mps + lspeed) * 0.5 * max(lim.grid_dt_s, 0.1) + 1e-3
    ts_all = np.linspace(t_now, beat + 2.0, 4001)
    for plan in plans:
        tr = plan.trajectory
        t_arr = arrival_s(tr, np.inf)
        assert t_arr < beat
        ts = np.linspace(t_now + plan.blend_s, t_arr, 800)
        gap = np.linalg.norm(tr.position(ts) - leader.position(ts), axis=1)
        assert gap.min() > least + 0.02 - slack, (gap.min(), least, plan)
        if plan.feasible and plan.offset_m == (0.0, 0.0, 0.0):  # the plain run (not a step aside)
            p = tr.position(ts_all) - start
            assert np.max(np.abs(p[:, 1:])) < 1e-6  # on the segment
            assert np.min(tr.velocity(ts_all)[:, 0]) >= -1e-9
            assert np.max(np.linalg.norm(tr.velocity(ts_all), axis=1)) <= lim.v_max_mps * (1 + 1e-6)
            assert np.max(np.linalg.norm(tr.acceleration(ts_all), axis=1)) <= lim.a_evasive_mps2 * (1 + 1e-3)


def _case_with(b, dx: float, dy: float, heading: float, speed: float, s_bar: float):
    """_near_case with another s_bar (a wide one walls the destination off more often)."""
    spec = _near_case(b, dx, dy, heading, speed, None)
    return replace(spec, s_bar_m=s_bar)


def _run_positions(b, spec, v: float, ts: np.ndarray) -> np.ndarray:
    """The straight run straight_run_witness flies at speed v (a_F,max to v, on, a_F,max to rest)."""
    start, dest = np.asarray(spec.follower_start_m), np.asarray(spec.follower_destination_m)
    length = float(np.linalg.norm(dest - start))
    u = (dest - start) / length
    v0, af = spec.follower_cruise_mps, spec.follower_a_max_mps2
    t_v = abs(v - v0) / af
    d_v = (v + v0) / 2.0 * t_v
    t_b = t_v + (length - d_v - v * v / (2 * af)) / v
    s = np.where(ts < t_v, v0 * ts + 0.5 * np.sign(v - v0) * af * ts**2,
                 np.where(ts < t_b, d_v + v * (ts - t_v),
                          length - 0.5 * np.maximum(v - af * (ts - t_b), 0.0) ** 2 / af))
    return start + s[:, None] * u


@settings(max_examples=40, deadline=None)
@given(dx=st.floats(-1.5, 1.5), dy=st.floats(-1.5, 1.5), heading=st.floats(0.0, 360.0),
       speed=st.floats(0.005, 0.3), s_bar=st.floats(0.4, 2.5))
@example(dx=0.0, dy=0.0, heading=90.0, speed=0.01, s_bar=2.0)
def test_a_case_blocked_by_the_leader_has_no_safe_arrival_and_a_witness_run_is_one(dx, dy, heading, speed,
                                                                                  s_bar):
    """The miss list's reachability (bench_liveness.reachability_text): a case any_follower_blocked
    marks (blocked by the leader at s_bar) has no safe arrival among 200 straight runs within
    v_F,max and a_F,max (from cruise speed to a speed v, on, to rest on the destination; slow ones let
    the leader pass first) — every one comes within s_bar of the leader before it arrives, or arrives
    after the deadline; a witness run straight_run_witness reports is one: on a grid 10x finer it
    keeps more than s_bar up to its arrival, at its reported time, by the deadline (so a witnessed
    case is never marked blocked); and a blocked case's printed argument names cells that cover the
    whole arrival window, each blocked at an instant no later than the cell's start."""
    from ebca.model.leader import leader_from_spec
    from ebca.model.outputs import DESTINATION_TOL_M

    b = _bench()
    spec = _case_with(b, dx, dy, heading, speed, s_bar)
    cells: list = []
    blocked = b.any_follower_blocked(spec, witness=cells)
    t0, t1 = b.arrival_window_s(spec)
    ts = np.arange(0.0, t1 + 5e-4, 1e-3)
    lead = leader_from_spec(spec).positions(ts)
    dest = np.asarray(spec.follower_destination_m)

    def safe_arrival(v: float) -> tuple[bool, float]:
        pos = _run_positions(b, spec, v, ts)
        there = np.nonzero(np.linalg.norm(pos - dest, axis=1) <= DESTINATION_TOL_M)[0]
        if not there.size:
            return False, np.inf
        k = int(there[0])
        return bool(np.min(np.linalg.norm(pos[:k + 1] - lead[:k + 1], axis=1)) > s_bar), float(ts[k])

    length = float(np.linalg.norm(dest - np.asarray(spec.follower_start_m)))
    af = spec.follower_a_max_mps2
    if blocked:
        for v in np.linspace(spec.follower_v_max_mps, 0.02, 200):
            if (abs(v - spec.follower_cruise_mps) / af * (v + spec.follower_cruise_mps) / 2
                    + v * v / (2 * af) > length):
                continue
            assert not safe_arrival(float(v))[0], v
        edges = sorted((a, bb) for a, bb, _, _ in cells)
        assert edges[0][0] == pytest.approx(t0) and edges[-1][1] == pytest.approx(t1)
        assert all(abs(x[1] - y[0]) < 1e-9 for x, y in zip(edges[:-1], edges[1:], strict=True))
        assert all(t <= a + 1e-12 and far < s_bar for a, _, t, far in cells)
        assert "blocked by the leader" in b.blocking_argument(spec)
    w = b.straight_run_witness(spec, s_bar)
    if w is not None:
        assert not blocked
        ok, t_arr = safe_arrival(w[0])
        assert ok and t_arr <= t1 + 1e-9 and abs(t_arr - w[1]) <= 0.011
