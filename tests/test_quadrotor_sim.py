"""Quadrotor followers in specs, the simulator, the outputs and the proof (issue 9)."""

from __future__ import annotations

import tomllib
from dataclasses import replace

import numpy as np
import pytest
from ebca.model.outputs import summarize, trace_rows
from ebca.model.protocol import build_network
from ebca.model.simulator import simulate
from ebca.model.spec import SpecError, load_spec, parse_spec
from ebca.model.vehicle import effective_tracking_error_m
from ebca.proofs.obligations import threshold
from ebca.spec import __file__ as _spec_init

from .conftest import SCENARIOS

QUAD = ("paper-1-quad", "paper-2-quad", "paper-3-quad")
BASE = tomllib.loads((SCENARIOS / "paper-3-quad.toml").read_text())


def _with(**quad):
    data = tomllib.loads((SCENARIOS / "paper-3-quad.toml").read_text())
    for k, v in quad.items():
        if k.startswith("follower."):
            data["follower"][k.split(".", 1)[1]] = v
        else:
            data["follower"]["quadrotor"][k] = v
    return data


@pytest.fixture(scope="module")
def runs():
    return {name: simulate(load_spec(SCENARIOS / f"{name}.toml")) for name in QUAD}


@pytest.mark.parametrize("name", QUAD)
def test_limits_respected_on_shipped_quadrotor_scenarios(runs, name):
    run = runs[name]
    s = summarize(run).data
    p = run.spec.follower_quadrotor
    assert p.n_min_rps <= s["follower_min_rotor_rps"] and s["follower_peak_rotor_rps"] <= p.n_max_rps
    assert s["follower_peak_roll_deg"] <= p.tilt_max_deg and s["follower_peak_pitch_deg"] <= p.tilt_max_deg
    assert s["plans_infeasible"] == 0 and s["plans_checked"] >= 2
    # the flown motion stays within the computed tracking error of the reference
    assert s["follower_max_tracking_error_m"] <= s["tracking_error_bound_m"]
    header, rows = trace_rows(run)
    assert header[-7:] == ["follower_roll_deg", "follower_pitch_deg", "follower_yaw_deg",
                           "follower_n1_rps", "follower_n2_rps", "follower_n3_rps", "follower_n4_rps"]
    n = np.array([[float(x) for x in r[-4:]] for r in rows])
    assert n.max() <= p.n_max_rps + 1e-9 and n.min() >= p.n_min_rps - 1e-9


def test_e2_escape_tracked_within_eps_and_separation_from_the_true_position(runs):
    run = runs["paper-3-quad"]
    t_e2 = next(ev["t"] for ev in run.events if ev["kind"] == "e2")
    eps = effective_tracking_error_m(run.spec)
    ts = np.linspace(t_e2, t_e2 + 1.0, 501)
    flown = run.follower_actual.position(ts)
    err = np.linalg.norm(flown - run.world.follower.executed.position(ts), axis=1)
    assert 0.0 < err.max() <= eps
    # the true position is what the separation uses (not the plan)
    lead = run.leader.positions(ts)
    s_true = np.linalg.norm(flown - lead, axis=1)
    s_plan = np.linalg.norm(run.world.follower.executed.position(ts) - lead, axis=1)
    assert not np.allclose(s_true, s_plan, atol=1e-7)
    s = summarize(run).data
    assert s["min_separation_m"] <= float(s_true.min()) + 1e-9
    assert s["follower_peak_rotor_after_e2_rps"] >= 100.0  # the escape works the rotors hard


def test_point_mass_scenarios_are_unchanged():
    spec = load_spec(SCENARIOS / "paper-3.toml")
    assert spec.follower_vehicle == "point_mass" and spec.follower_quadrotor is None
    assert effective_tracking_error_m(spec) == spec.tracking_error_bound_m


@pytest.mark.parametrize("change, key, words", [
    ({"mass_kg": -1.0}, "follower.quadrotor.mass_kg", "(0, inf]"),
    ({"n_max_rps": 70.0}, "follower.quadrotor.n_max_rps", "cannot hover"),
    ({"tilt_max_deg": 90.0}, "follower.quadrotor.tilt_max_deg", "(0, 90)"),
    ({"inertia_kgm2": [0.01, 0.0, 0.02]}, "follower.quadrotor.inertia_kgm2", "> 0"),
    ({"integration_rate_hz": 400.0}, "follower.quadrotor.integration_rate_hz", ">= max(1000"),
    ({"wind_force_n": [1.0, 0.0, 0.0]}, "follower.quadrotor.wind_force_n", "disturbance_bound_n"),
    ({"thrust": 1.0}, "follower.quadrotor.thrust", "a known key"),
    ({"follower.a_max_mps2": 14.0}, "follower.a_max_mps2", "derived"),
])
def test_bad_quadrotor_parameters_are_spec_errors(change, key, words):
    with pytest.raises(SpecError) as exc:
        parse_spec(_with(**change), "q.toml")
    assert exc.value.key == key and words in str(exc.value)


def test_quadrotor_table_needs_the_quadrotor_vehicle():
    data = _with()
    data["follower"]["vehicle"] = "point_mass"
    with pytest.raises(SpecError) as exc:
        parse_spec(data, "q.toml")
    assert exc.value.key == "follower.quadrotor"


def test_threshold_obligation_uses_the_computed_tracking_error():
    from ebca.model.vehicle import threshold_tracking_error

    spec = load_spec(SCENARIOS / "paper-3-quad.toml")
    te = threshold_tracking_error(spec)
    eps = te["used_m"]
    # the bound over the signal class is used; the family's worst case is reported beside it
    assert te["family_m"] == effective_tracking_error_m(spec) > 0.0 and spec.tracking_error_bound_m == 0.0
    assert te["source"] == "bound" and eps == te["bound_m"] >= te["family_m"]
    cert = threshold(spec, build_network(spec))
    least = cert.details["least_sufficient_e_bar_m"]
    assert least == pytest.approx(cert.details["closure_m"] + eps)
    assert cert.details["least_sufficient_e_bar_family_m"] == pytest.approx(cert.details["closure_m"]
                                                                            + te["family_m"])
    # the paper's e_bar = 0.5 m: refuted with either eps (no silent flip)
    assert spec.e_bar_m < cert.details["least_sufficient_e_bar_family_m"] < least
    assert (cert.counterexample is None) == (spec.e_bar_m >= least)
    roomy = replace(spec, e_bar_m=round(least + 0.05, 3))
    proof = threshold(roomy, build_network(roomy))
    assert proof.counterexample is None
    # eps rests on measured premises (the sup|delta| tables): a proof from them is statistical
    assert proof.verdict == "statistical" and "measured premise" in proof.details["statistical_premise"]
    assert any(pr.startswith("measured premise: the follower's") for pr in proof.premises)
    tight = replace(spec, e_bar_m=round(least - 0.02, 3))
    assert threshold(tight, build_network(tight)).counterexample is not None


def test_shipped_quadrotor_specs_are_packaged():
    from pathlib import Path

    names = {p.stem for p in (Path(_spec_init).parent / "scenarios").glob("*-quad.toml")}
    assert set(QUAD) <= names


def test_quadrotor_leader_flies_its_motion_within_its_bound(runs):
    from ebca.model.vehicle import leader_deviation_bound_m

    run = runs["paper-3-quad"]
    spec = run.spec
    assert spec.leader_quadrotor is not None
    ts = np.linspace(0.0, spec.horizon_s, 2401)
    sent = run.world.leader.motion.positions(ts)  # what it sends: its reference
    flown = run.leader.positions(ts)  # where it really is
    dev = np.linalg.norm(flown - sent, axis=1)
    bound = leader_deviation_bound_m(spec.leader_quadrotor, spec.leader_v_max_mps)
    assert 0.01 < dev.max() <= bound  # the instant turn at 1.5 s shows; the bound covers it
    assert run.leader.plan is run.world.leader.motion.plan
    s = summarize(run).data
    assert s["leader_max_deviation_m"] == pytest.approx(dev.max(), abs=1e-3)
    # the proof's eps is the sum of both vehicles' bounds
    assert effective_tracking_error_m(spec) == pytest.approx(s["tracking_error_bound_m"] + bound)


def test_a_zigzagging_leader_the_old_premise_excluded_is_within_eps_l():
    """A quadrotor leader that reverses every 0.2 s (the old eps_L, a premise on turns >= 1 s apart,
    was broken by such a leader at 0.325 m), flown the way the simulator flies it after a run
    (fly_leader: its LeaderMotion as the reference, the prefilter, the closed loop), stays within
    the derived eps_L of what it sends, and never saturates a rotor."""
    from ebca.model.leader import LeaderMotion
    from ebca.model.trajectory import Polyline
    from ebca.model.vehicle import fly_leader, leader_deviation_bound_m

    spec = load_spec(SCENARIOS / "paper-3-quad.toml")
    v = spec.leader_v_max_mps
    pts = [np.array([0.0, 0.0, 1.0])]
    for k in range(40):  # 0.2 s legs, reversing with a sideways step: turns of ~180 deg and ~90 deg
        pts.append(pts[-1] + v * 0.2 * np.array([(-1.0) ** k, 0.0, 0.0] if k % 3 else [0.0, 1.0, 0.0]))
    motion = LeaderMotion(Polyline(np.stack(pts), v))
    flown = fly_leader(spec, motion)
    ts = np.arange(0.0, spec.horizon_s, 0.002)
    dev = np.linalg.norm(flown.position(ts) - motion.positions(ts), axis=1)
    bound = leader_deviation_bound_m(spec.leader_quadrotor, v)
    assert 0.05 < dev.max() <= bound, (dev.max(), bound)
    assert flown.states[:, 13:17].max() < spec.leader_quadrotor.n_max_rps
    assert flown.states[:, 13:17].min() > spec.leader_quadrotor.n_min_rps


def test_bad_leader_quadrotor_is_a_spec_error():
    data = _with()
    data["leader"]["quadrotor"]["tilt_max_deg"] = 95.0
    with pytest.raises(SpecError) as exc:
        parse_spec(data, "q.toml")
    assert exc.value.key == "leader.quadrotor.tilt_max_deg"


def test_paper1_quad_escape_is_certified_and_the_follower_returns_and_arrives(runs):
    """paper-1-quad: the leader turns onto the follower's path (heading -105 deg) and the e2 at
    2.157 s finds both quadrotors' tracking errors in the certificate. With eps_L derived for the
    leader's smoothed reference (0.182 m; 0.324 m, the old measured premise, left only directions
    within ~+-35 deg of the radial one and the follower fled ahead of the leader until 3.657 s,
    never arriving), the certified escape is near the radial direction, east of the leader's
    path, the e1 return fires one receipt check later and the follower reaches its destination,
    collision-free."""
    run = runs["paper-1-quad"]
    e2 = [ev for ev in run.events if ev["kind"] == "e2"]
    assert len(e2) == 1 and 2.1 < e2[0]["t"] < 2.2
    esc = next(ev for ev in run.events if ev["kind"] == "plan" and ev.get("plan") == "emergency")
    assert esc["certified"]
    heading = np.degrees(np.arctan2(esc["direction"][1], esc["direction"][0]))
    assert -100.0 < heading < -60.0  # east of the leader's path (-105 deg), near the radial one
    back = [ev for ev in run.events if ev["kind"] == "e1" and ev.get("source") == "emergency"]
    assert back and back[0]["t"] < 2.6, back
    s = summarize(run).data
    assert s["collision_free"] and s["min_separation_m"] > run.spec.s_bar_m + run.spec.e_bar_m
    assert s["reached_destination"]
    assert s["leader_max_deviation_m"] <= s["leader_deviation_bound_m"]


def test_e2_certificate_and_monitor_use_the_computed_bound():
    """The e2 certificate adds the follower's *bound* for its state at the switch (L1 gain x the
    residual bound of the table entry, never below the flown family's figure) plus the leader's
    eps_L; the runtime monitor adds the least of these (the bound from unaccelerated flight), so it
    never rejects a certified escape; point masses keep the typed number for both."""
    from ebca.mavlink_bridge.monitor import RuntimeMonitor
    from ebca.model.controller import tracking_error_bound
    from ebca.model.vehicle import (
        escape_tracking_error_m,
        family_escape_tracking_error_m,
        leader_deviation_bound_m,
        monitor_tracking_error_m,
    )

    spec = load_spec(SCENARIOS / "paper-1-quad.toml")
    b = tracking_error_bound(spec.follower_quadrotor, spec.follower_v_max_mps, spec.follower_a_max_mps2)
    eps_l = leader_deviation_bound_m(spec.leader_quadrotor, spec.leader_v_max_mps)
    mon = monitor_tracking_error_m(spec)
    assert mon == pytest.approx(b.bound_at_state(0.0, 0.0) + eps_l, rel=1e-12) and mon > 0.2
    assert RuntimeMonitor.for_spec(spec).required_m == pytest.approx(spec.s_bar_m + mon, rel=1e-12)
    rng = np.random.default_rng(9)
    states = [(0.0, 0.0), (2e-5, 0.0), (11.5, 85.0), (1e3, 1e3)] + \
        [(float(a), float(j)) for a, j in zip(rng.uniform(0, 12, 40), rng.uniform(0, 100, 40), strict=True)]
    prev = None
    for a, j in sorted(states):
        cert = escape_tracking_error_m(spec, a, j)
        assert cert == pytest.approx(max(b.bound_at_state(a, j), b.eps_at_state(a, j)) + eps_l, rel=1e-12)
        assert cert >= family_escape_tracking_error_m(spec, a, j) - 1e-12 and cert >= mon - 1e-12
        assert b.bound_at_state(a, j) >= b.disturbance_m + b.outer_l1_gain_s2 * b.zoh_residual_derived_mps2
        if prev is not None and a >= prev[0] and j >= prev[1]:
            assert cert >= prev[2] - 1e-12  # more acceleration and jerk at the switch: no smaller eps
        prev = (a, j, cert) if prev is None or (a >= prev[0] and j >= prev[1]) else prev
    # a cruise state's measured acceleration is never exactly zero: it gets the smallest entry,
    # within 10 mm of the rest figure (the windy flights' sup|delta| of that entry: 1.25 against 1.00
    # m/s^2 since session 9's gust flights, 1.09 with constant winds only: 3 mm then), far below the
    # a_max/16 entry it fell to before the small entries existed
    assert b.bound_at_state(0.0, 0.0) <= b.bound_at_state(2e-5, 0.0) <= b.bound_at_state(0.0, 0.0) + 0.010
    assert b.bound_at_state(2e-5, 0.0) < 0.5 * b.bound_at_state(0.0625 * 11.5, 0.0)
    pm = load_spec(SCENARIOS / "paper-1.toml")
    assert monitor_tracking_error_m(pm) == escape_tracking_error_m(pm, 5.0) == pm.tracking_error_bound_m


def test_paper3_quad_escape_is_certified_by_its_own_flight(runs):
    """paper-3-quad's e2 at 1.983 s is certified (issue 9), in the direction the score picks by the
    escape flown from the vehicle's true state (its table entry certifies only directions nearer the
    radial one since eps_L is derived, session 8; before, no direction, and a re-aim at 2.135 s
    followed, which the follower no longer needs: it returns by e1 at 2.135 s). The flown
    follower then stays within that flight's error (the model is deterministic: a fresh vehicle on
    the same executed reference predicts each escape from the same state), and the certificate's
    eps is at least that error plus the disturbance and leader parts, and never below the
    monitor's eps."""
    from ebca.model.planner import flee_ramp_time_s
    from ebca.model.vehicle import (
        QuadrotorVehicle,
        escape_tracking_error_m,
        flown_escape_tracking_error_m,
        monitor_tracking_error_m,
    )

    run = runs["paper-3-quad"]
    spec = run.spec
    esc = [ev for ev in run.events if ev["kind"] == "plan" and ev.get("plan") == "emergency"
           and "certified" in ev]
    assert [round(ev["t"], 3) for ev in esc] == [1.983] and all(ev["certified"] for ev in esc)
    executed = run.world.follower.executed
    fresh = QuadrotorVehicle(spec.follower_quadrotor, executed)
    flown = run.follower_actual
    window = flee_ramp_time_s(spec.follower_v_max_mps, spec.follower_a_max_mps2) + 1.5
    for ev in esc:
        t = ev["t"]
        k = next(i for i, s in enumerate(executed.starts) if abs(s - t) < 1e-9)
        piece = executed.pieces[k]
        end = executed.starts[k + 1] if k + 1 < len(executed.starts) else spec.horizon_s
        own = fresh.escape_error_m(t, piece, window)
        ts = np.arange(t, min(t + window, end, spec.horizon_s), 0.002)
        err = float(np.max(np.linalg.norm(flown.position(ts) - piece.position(ts), axis=1)))
        assert err <= own + 1e-6, (t, err, own)
        cert = flown_escape_tracking_error_m(spec, own)
        assert cert >= monitor_tracking_error_m(spec) - 1e-12
        assert cert < escape_tracking_error_m(spec, 0.148, 1.055)  # tighter than the table's entry
    s = summarize(run).data
    assert s["collision_free"] and s["follower_peak_rotor_rps"] <= spec.follower_quadrotor.n_max_rps


def test_own_flight_check_only_while_the_model_is_the_vehicle():
    """The bridge (mavlink_bridge/mission.py, replay.py) puts a real vehicle's reports in place of
    the simulator's quadrotor: the own-flight check then declines (inf: the table decides), as it
    would otherwise certify an escape for a model the real vehicle is not in."""
    from ebca.model.simulator import Simulator
    from ebca.model.trajectory import Flee

    sim = Simulator(load_spec(SCENARIOS / "paper-3-quad.toml"))
    w = sim.world
    p0, v0, _ = w.follower_measured_state(0.5)
    esc = Flee(p0, v0, np.array([0.0, -1.2, 0.0]), 0.5, 0.5)
    assert 0.0 <= w.follower_escape_error(0.5, esc, 2.0) < 0.05
    w.follower_measured = lambda t: np.zeros(3)
    assert w.follower_escape_error(0.6, esc, 2.0) == np.inf


def test_leader_reference_smoothing_is_a_leader_key_with_a_clear_error():
    """[leader.quadrotor] reference = "centred" (default) | "causal" selects the leader's prefilter,
    and with it eps_L (the causal one lags by v_L (1.5 T + 1.5 h)); a wrong value, or the key on a
    follower (which has no prefilter), is a SpecError naming the key."""
    from ebca.model.vehicle import leader_bound

    assert parse_spec(_with(), "q.toml").leader_quadrotor.reference_smoothing == "centred"
    data = _with()
    data["leader"]["quadrotor"]["reference"] = "causal"
    spec = parse_spec(data, "q.toml")
    assert spec.leader_quadrotor.reference_smoothing == "causal"
    b = leader_bound(spec.leader_quadrotor, spec.leader_v_max_mps)
    assert b.lag_m == pytest.approx(0.8 * (1.5 * b.width_s + 1.5 * b.width_s / 32))
    assert effective_tracking_error_m(spec) > effective_tracking_error_m(parse_spec(_with(), "q.toml")) + 0.4
    data["leader"]["quadrotor"]["reference"] = "ahead"
    with pytest.raises(SpecError) as exc:
        parse_spec(data, "q.toml")
    assert exc.value.key == "leader.quadrotor.reference"
    with pytest.raises(SpecError) as exc:
        parse_spec(_with(reference="causal"), "q.toml")
    assert exc.value.key.startswith("follower.quadrotor")


def test_threshold_states_the_cut_in_sample_among_its_measured_premises():
    """The follower's eps after a cut-in is measured (issue 9 item 4): the threshold's premise list says
    so with the sample it rests on, counted from the escape family (44 switches of 50 escapes, flown
    calm, under 14 constant winds and 5 gusts), and a point-mass spec has no such premise."""
    spec = load_spec(SCENARIOS / "paper-3-quad.toml")
    cert = threshold(spec, build_network(spec))
    cut = [pr for pr in cert.premises if "after a cut-in" in pr]
    assert len(cut) == 1 and cut[0].startswith("measured premise: ")
    assert "44 switches of 50 escapes" in cut[0] and "14 constant winds and 5 gusts" in cut[0]
    assert "3/4" in cut[0] and "(1000 flights)" in cut[0]
    plain = load_spec(SCENARIOS / "paper-3.toml")
    assert not any("cut-in" in pr for pr in threshold(plain, build_network(plain)).premises)


def test_a_causal_leader_flies_its_switch_through_the_causal_filter():
    """fly_leader takes the filter from the leader's spec: paper-3-quad's leader (a switch at 1.5 s)
    with reference = "causal" is flown further from what it sends than the centred eps_L allows (it
    lags in straight flight, and it does not start turning before it has turned), within its own
    causal eps_L, and it starts turning only after the switch (the centred one turns 0.72 s early)."""
    from ebca.model.leader import leader_from_spec
    from ebca.model.vehicle import fly_leader, leader_deviation_bound_m

    data = _with()
    data["leader"]["quadrotor"]["reference"] = "causal"
    causal, centred = parse_spec(data, "q.toml"), parse_spec(_with(), "q.toml")
    out = {}
    for name, spec in (("causal", causal), ("centred", centred)):
        motion = leader_from_spec(spec)
        flown = fly_leader(spec, motion)
        ts = flown.ts[flown.ts <= spec.horizon_s]
        dev = np.linalg.norm(flown.position(ts) - motion.positions(ts), axis=1)
        # the heading of the flown velocity leaves the plan's (-20 deg) at the turn
        v = flown.states[: len(ts), 3:5]
        head = np.degrees(np.arctan2(v[:, 1], v[:, 0]))
        moving = np.linalg.norm(v, axis=1) > 0.3
        t_turn = float(ts[np.argmax(moving & (np.abs(head + 20.0) > 1.0) & (ts > 0.5))])
        out[name] = (float(dev.max()), leader_deviation_bound_m(spec.leader_quadrotor, spec.leader_v_max_mps),
                     t_turn)
    (d_c, b_c, t_c), (d_m, b_m, t_m) = out["causal"], out["centred"]
    assert d_m <= b_m < d_c <= b_c
    switch = causal.leader_motion.switch_time_s
    assert t_m < switch - 0.3 and switch <= t_c, (t_m, t_c)


def test_a_gust_in_the_simulation_is_one_bounded_force_per_period_whatever_the_queries():
    """[*.quadrotor] gust_time_constant_s > 0: the simulated vehicle meets a gust (GustProcess, around
    wind_force_n, |f| <= disturbance_bound_n). The force of each period is drawn once, so a vehicle
    queried at odd instants (the simulator integrates the running period on copies) flies exactly the
    flight of one pass of the kernel with that gust column; the gust differs from the constant wind's
    flight; the leader under a gust stays within eps_L (its loop is unsaturated: the linear part
    covers any time course); a gust without a disturbance bound is a SpecError naming the key."""
    from ebca.model.controller import fly_kernel, reference_table
    from ebca.model.leader import leader_from_spec
    from ebca.model.quadrotor import GustProcess
    from ebca.model.trajectory import Flee
    from ebca.model.vehicle import QuadrotorVehicle, fly_leader, leader_deviation_bound_m

    data = _with(gust_time_constant_s=0.3, gust_seed=3)
    data["leader"]["quadrotor"].update(gust_time_constant_s=0.1, gust_seed=5)
    spec = parse_spec(data, "q.toml")
    p = spec.follower_quadrotor
    assert p.gust_time_constant_s == 0.3 and spec.leader_quadrotor.gust_seed == 5
    ref = Flee(np.array([0.0, 0.0, 1.0]), np.array([0.5, 0.0, 0.0]), np.array([0.0, 1.2, 0.0]), 0.4, 0.5)
    veh = QuadrotorVehicle(p, ref)
    for t in (0.0031, 0.2, 0.2017, 0.5, 0.777, 1.2):
        veh.position(t)
        veh.measured_state(t)
    veh.advance(1.5)
    ts, X = veh.samples()
    n = len(X) - 1
    W = GustProcess(p, veh.dt).rows(0, n)
    assert np.max(np.linalg.norm(W, axis=1)) <= p.disturbance_bound_n * (1 + 1e-12) and np.ptp(W) > 0.1
    one, _ = fly_kernel(X[0], veh.dt, veh.args[1], np.hstack([reference_table(ref, ts[:-1], p), W]),
                        *veh.args[2:])
    assert np.array_equal(one, X[1:])
    calm = QuadrotorVehicle(replace(p, gust_time_constant_s=0.0), ref)
    calm.advance(1.5)
    assert np.max(np.abs(calm.samples()[1][:, :3] - X[:, :3])) > 1e-4
    motion = leader_from_spec(spec)
    flown = fly_leader(spec, motion)
    tl = flown.ts[flown.ts <= spec.horizon_s]
    dev = float(np.max(np.linalg.norm(flown.position(tl) - motion.positions(tl), axis=1)))
    assert dev <= leader_deviation_bound_m(spec.leader_quadrotor, spec.leader_v_max_mps)
    bad = _with(gust_time_constant_s=0.3, disturbance_bound_n=0.0)
    with pytest.raises(SpecError) as exc:
        parse_spec(bad, "q.toml")
    assert exc.value.key == "follower.quadrotor.gust_time_constant_s"
