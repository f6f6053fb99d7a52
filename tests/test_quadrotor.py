"""The quadrotor model, its flatness map and its controller (issue 9, item 7)."""

from __future__ import annotations

import numpy as np
import pytest
from ebca.model.controller import (
    accel_residual,
    design_controller,
    fly,
    l1_gain_force_to_position,
    outer_error_l1_gain_s2,
    tracking_error_bound,
)
from ebca.model.flatness import flat_matrix_form, flat_state, flat_state_of, plan_feasible
from ebca.model.planner import PlannerLimits, flee_ramp_time_s, plan_emergency
from ebca.model.prediction import SpeedBall
from ebca.model.quadrotor import (
    G_MPS2,
    QuadrotorParams,
    constants,
    derivative,
    gust_forces_n,
    hover_speed_rps,
    hover_state,
    mixer_matrix,
    quat_to_rotation,
    rotation_to_quat,
)
from ebca.model.trajectory import Flee, OffsetBump, StraightWithStop
from ebca.model.vehicle import QuadrotorSim, QuadrotorVehicle, derived_accel_limits, static_accel_limits
from hypothesis import given, settings
from hypothesis import strategies as st

P = QuadrotorParams()
vec = st.tuples(*[st.floats(-1.0, 1.0)] * 3).map(np.array)


def test_hover_speed_is_78_3_rps_and_hover_is_an_equilibrium():
    n = hover_speed_rps(P)
    assert n == pytest.approx(78.3, abs=0.05)
    assert n == pytest.approx(np.sqrt(P.mass_kg * G_MPS2 / (4 * P.k_thrust)))
    fs = flat_state(np.zeros(3), np.zeros(3), np.zeros(3), P)
    assert np.allclose(fs.rotor_rps, n)
    x = hover_state(P, np.array([1.0, 2.0, 3.0]))
    assert np.max(np.abs(derivative(x, np.full(4, n), constants(P)))) < 1e-12
    # 1 % more on every rotor climbs: the equilibrium is not an artefact of zero thrust
    assert derivative(x, np.full(4, 1.01 * n), constants(P))[5] > 0.19


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0.0, 124.0), min_size=4, max_size=4))
def test_dynamics_apply_the_documented_mixer(n):
    """F, tau from the module's mixer equal what the rigid body feels (at rest, level)."""
    n = np.array(n)
    d = derivative(hover_state(P, np.zeros(3)), n, constants(P))
    F, tx, ty, tz = mixer_matrix(P) @ n**2
    assert d[5] == pytest.approx(F / P.mass_kg - G_MPS2, abs=1e-9)
    J = P.inertia_kgm2
    assert np.allclose(d[10:13], [tx / J[0], ty / J[1], tz / J[2]], atol=1e-9)
    # rotor 1 is at the front (+x_b): more thrust on it pitches the nose up (negative tau_y)
    d1 = derivative(hover_state(P, np.zeros(3)), np.array([80.0, 78.0, 78.0, 78.0]), constants(P))
    assert d1[11] < 0 and abs(d1[10]) < 1e-12


@settings(max_examples=40, deadline=None)
@given(vec, vec, vec)
def test_flatness_kernel_matches_the_matrix_derivation(a, j, s):
    acc, jerk, snap = 6.0 * a, 30.0 * j, 300.0 * s
    fs = flat_state(acc, jerk, snap, P)
    w, wd = flat_matrix_form(acc, jerk, snap)
    assert np.allclose(fs.omega_radps, w, atol=1e-9)
    assert np.allclose(fs.omega_dot_radps2, wd, atol=1e-7)
    R = fs.rotation[0]
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.allclose(R[:, 2], (acc + [0, 0, G_MPS2]) / np.linalg.norm(acc + [0, 0, G_MPS2]))
    assert fs.thrust_n[0] == pytest.approx(P.mass_kg * np.linalg.norm(acc + [0, 0, G_MPS2]))


def test_flatness_rates_are_the_time_derivative_of_the_attitude():
    nom = StraightWithStop(np.zeros(3), np.array([5.0, 3.0, 0.0]), 0.5, 1.0)
    tr = OffsetBump(nom, np.array([0.3, -1.0, 0.2]), 0.5, 1.5, 0.3, 0.5)
    h = 1e-6
    for t in (0.6, 0.75, 1.6, 1.9):
        fs = flat_state_of(tr, np.array([t - h, t, t + h]), P)
        W = fs.rotation[1].T @ (fs.rotation[2] - fs.rotation[0]) / (2 * h)
        assert np.allclose([W[2, 1], W[0, 2], W[1, 0]], fs.omega_radps[1], atol=1e-5)
        wd = (fs.omega_radps[2] - fs.omega_radps[0]) / (2 * h)
        assert np.allclose(wd, fs.omega_dot_radps2[1], atol=1e-3 * (1 + np.abs(wd).max()))


def _plans():
    nom = StraightWithStop(np.array([0.0, 2.2, 1.0]), np.array([2.5, 6.53, 1.0]), 0.5, 1.0)
    bump = OffsetBump(nom, np.array([-0.8, 0.5, 0.0]), 0.3, 1.6, 0.5, 0.8)
    d = np.array([0.6, -0.8, 0.0])
    escape = Flee(np.array([0.0, 0.0, 1.0]), -1.2 * d, 1.2 * d, 0.2, flee_ramp_time_s(1.2, 10.0))
    return [bump, escape]


@pytest.mark.parametrize("k", [0, 1])
def test_feed_forward_alone_inverts_the_model(k):
    """No feedback, no disturbance: the flatness feed-forward flies a C^4 plan to <= 1 mm."""
    fast = QuadrotorParams(controller_rate_hz=2000.0, integration_rate_hz=2000.0)
    tr = _plans()[k]
    ts, X, sat = fly(tr, 0.0, 2.5, fast, feedback=False)
    err = np.linalg.norm(X[:, :3] - tr.position(ts), axis=1)
    assert sat == 0 and err.max() <= 1e-3
    # the same open loop pushed by 0.05 N (not in the feed-forward) drifts away: the test can fail
    ts2, X2, _ = fly(tr, 0.0, 2.5, fast, feedback=False, wind_n=np.array([0.05, 0.0, 0.0]))
    assert np.linalg.norm(X2[:, :3] - tr.position(ts2), axis=1).max() > 0.1


def test_design_is_stable_with_margins():
    d = design_controller(P)
    assert np.all(d.poles.real < 0) and np.max(d.poles_sampled_abs) < 1.0
    for m in d.margins:
        assert m.phase_margin_deg > 45.0
    report = d.report()
    assert "500 Hz" in report and "phase margin" in report


def test_l1_bound_covers_a_constant_wind():
    """A wind of the bound's size moves the hovering vehicle by less than the L1 bound says."""
    gain = l1_gain_force_to_position(P)
    f = 0.5
    hover = Flee(np.array([0.0, 0.0, 1.0]), np.zeros(3), np.zeros(3), 0.0, 1.0)
    ts, X, _ = fly(hover, 0.0, 4.0, P, wind_n=np.array([f, 0.0, 0.0]))
    err = np.linalg.norm(X[:, :3] - hover.position(ts), axis=1)
    kp = design_controller(P).gains[0]
    assert err[-1] == pytest.approx(f / (P.mass_kg * kp), rel=0.05)  # steady state: f / (m k_p)
    assert err.max() <= gain * f


def test_tracking_bound_grows_with_the_disturbance_bound():
    """The disturbance part: the linear loop's L1 gain x f_bar where the loop is unsaturated (an e2
    from rest: superposition holds there), at least that and more where the rotors saturate (the
    windy flights, proofs/README 12: the wind in saturated flight)."""
    b0 = tracking_error_bound(QuadrotorParams(disturbance_bound_n=0.0), 1.2, 11.5)
    b1 = tracking_error_bound(QuadrotorParams(disturbance_bound_n=0.5), 1.2, 11.5)
    assert b0.disturbance_m == 0.0 and b0.wind_cases == 0 and b1.wind_cases == 50 * 14
    lin = 0.5 * b1.l1_gain_m_per_n
    assert b1.disturbance_m == pytest.approx(lin, rel=1e-12)
    assert b1.eps_at_state(0.0, 0.0) - b0.eps_at_state(0.0, 0.0) == pytest.approx(lin, rel=1e-9)
    assert b1.eps_m - b0.eps_m > 3.0 * lin  # saturated: the linear part under-counts the wind
    assert b0.residual_m > 0 and b0.eps_m == b0.residual_m
    # the bound over the signal class: at least the same disturbance part, more where saturated
    assert b1.bound_m - b0.bound_m >= lin - 1e-12
    assert b1.bound_at_state(11.5, 85.0) >= b1.outer_l1_gain_s2 * max(b1.accel_residual_wind_by_cut_mps2)
    assert b0.bound_m == pytest.approx(b0.outer_l1_gain_s2 * max(b0.accel_residual_by_cut_mps2), rel=1e-12)
    assert b0.bound_m >= b0.eps_m and b0.bound_at_state(0.0, 0.0) >= b0.eps_at_state(0.0, 0.0)


def test_outer_error_gain_is_the_overdamped_loops_dc_gain():
    """The position loop's error system 1/(s^2 + k_d s + k_p) has real poles (LQR with these
    weights): its impulse response is >= 0, so its L1 norm is its DC gain 1/k_p."""
    kp, kd, kpz, kdz = design_controller(P).gains[:4]
    assert kd**2 > 4 * kp and kdz**2 > 4 * kpz  # overdamped
    assert outer_error_l1_gain_s2(P) == pytest.approx(1.0 / min(kp, kpz), rel=2e-3)


def test_accel_residual_is_zero_for_a_vehicle_that_flies_its_command():
    """delta = a_vehicle - a_cmd: on a hover (no command change, on the plan) it is the hover's
    thrust error only, ~0; a constant wind shows up in it as f/m once the loop has settled."""
    hover = Flee(np.array([0.0, 0.0, 1.0]), np.zeros(3), np.zeros(3), 0.0, 1.0)
    ts, X, _ = fly(hover, 0.0, 1.0, P, wind_n=np.zeros(3))
    assert float(np.max(accel_residual(hover, ts, X, P))) < 1e-6
    f = np.array([0.5, 0.0, 0.0])
    ts, X, _ = fly(hover, 0.0, 4.0, P, wind_n=f)
    assert accel_residual(hover, ts, X, P, wind_n=f)[-1] == pytest.approx(0.5 / P.mass_kg, rel=0.05)


def test_derived_acceleration_limits():
    horizontal, ball = static_accel_limits(P)
    assert horizontal == pytest.approx(G_MPS2 * np.tan(np.radians(60)))  # tilt binds before thrust
    assert ball == pytest.approx(G_MPS2 * 0.5)  # g sin(30 deg): the cone around g e_z
    lim = derived_accel_limits(P, 1.2)
    assert 5.0 < lim.planner_mps2 < horizontal
    ok = Flee(np.zeros(3), np.array([-1.2, 0, 0]), np.array([1.2, 0, 0]), 0.0,
              flee_ramp_time_s(1.2, lim.planner_mps2))
    bad = Flee(np.zeros(3), np.array([-1.2, 0, 0]), np.array([1.2, 0, 0]), 0.0,
               flee_ramp_time_s(1.2, lim.planner_mps2 + 0.2))
    assert plan_feasible(ok, 0.0, 1.0, P, 0.0005).feasible
    rep = plan_feasible(bad, 0.0, 1.0, P)
    assert not rep.feasible and "rotor speed" in rep.reason


def test_feasibility_grid_sees_the_peaks():
    for tr in _plans():
        coarse, fine = plan_feasible(tr, 0.0, 3.0, P), plan_feasible(tr, 0.0, 3.0, P, 0.001)
        assert coarse.n_peak_rps == pytest.approx(fine.n_peak_rps, rel=1e-3)
        assert coarse.n_min_rps == pytest.approx(fine.n_min_rps, abs=0.05)
        assert coarse.tilt_peak_deg == pytest.approx(fine.tilt_peak_deg, rel=1e-3)


_LIM = derived_accel_limits(P, 1.2).planner_mps2


@settings(max_examples=40, deadline=None)
@given(st.floats(0, 2 * np.pi), st.floats(0.0, 1.2), st.floats(0, 2 * np.pi),
       st.floats(0.3, 1.0), st.floats(0.5, 1.0))
def test_escapes_within_the_derived_a_max_are_flyable(heading, speed, side, frac_r, frac_a):
    """Any e2 plan the planner makes with a_max <= the derived one is within the rotor/tilt limits."""
    a_max = frac_a * _LIM
    v0 = speed * np.array([np.cos(heading), np.sin(heading), 0.0])
    p0 = np.array([0.0, 0.0, 1.0])
    centre = p0 + 1.5 * np.array([np.cos(side), np.sin(side), 0.0])
    current = Flee(p0, v0, v0, -1.0, 1.0)
    limits = PlannerLimits(1.2, a_max, 0.5 * a_max, 1.6, 0.05, 0.05, 4.0, 10.0)
    plan = plan_emergency(0.0, current, SpeedBall(centre, 0.0, 0.8), limits, s_bar_m=0.6 * frac_r,
                          v_leader_max_mps=0.8)
    rep = plan_feasible(plan.trajectory, 0.0, plan.trajectory.ramp_s + 0.1, P, 0.005)
    assert rep.feasible, rep.reason


def test_quaternion_round_trip():
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        q *= np.sign(q[0])
        assert np.allclose(rotation_to_quat(quat_to_rotation(q)), q, atol=1e-12)


def test_vehicle_integration_is_causal_and_consistent():
    """Querying position step by step (while the run goes on) gives the motion found after it."""
    tr = _plans()[0]
    live = QuadrotorVehicle(P, tr)
    ts = np.sort(np.random.default_rng(1).uniform(0.0, 3.0, 40))
    got = np.array([live.position(t) for t in ts])
    after = QuadrotorVehicle(P, tr).motion(3.0)
    assert np.allclose(got, after.position(ts), atol=2e-6)
    assert np.linalg.norm(got - tr.position(ts), axis=1).max() < 0.01


def test_sim_step_api_reaches_a_position_setpoint():
    sim = QuadrotorSim(P, np.array([0.0, 0.0, 1.0]))
    for _ in range(300):  # 6 s in 20 ms steps
        sim.step(0.02, (1.0, -0.5, 1.5))
    assert np.linalg.norm(sim.position_m - [1.0, -0.5, 1.5]) < 0.02
    assert np.all(sim.state[13:17] <= P.n_max_rps) and np.all(sim.state[13:17] >= P.n_min_rps)


@settings(max_examples=25, deadline=None)
@given(st.floats(0.1, 3.0), st.floats(0.2, 2.0), vec, st.floats(0.0, 2.0))
def test_one_pass_derivatives_equal_the_per_order_ones(t0, dur, off, t_cut):
    """derivatives_upto (the controller's reference) gives exactly Trajectory.derivative."""
    from ebca.model.flatness import derivatives_upto
    from ebca.model.trajectory import Blend, Piecewise

    nom = StraightWithStop(np.zeros(3), np.array([5.0, 3.0, 1.0]), 0.5, 1.0)
    inner = Blend(nom, OffsetBump(nom, off, t0, t0 + 1.0, 0.3, 0.5), t0, dur)
    pw = Piecewise(nom, 0.0)
    pw.append(t_cut, Blend(inner, Flee(np.zeros(3), np.zeros(3), off, t_cut, 0.4), t_cut + 0.1, dur))
    ts = np.linspace(0.0, 6.0, 301)
    for k, d in enumerate(derivatives_upto(pw, ts, 4)):
        assert np.allclose(d, pw.derivative(ts, k), rtol=1e-12, atol=1e-9)


_esc_state = st.tuples(st.floats(0, 2 * np.pi), st.floats(0.0, 1.2), st.floats(0, 2 * np.pi),
                       st.floats(-0.2, 1.5))


def _escape(heading: float, speed: float, aim: float) -> Flee:
    v0 = speed * np.array([np.cos(heading), np.sin(heading), 0.0])
    v1 = 1.2 * np.array([np.cos(aim), np.sin(aim), 0.0])
    return Flee(np.array([0.0, 0.0, 1.0]), v0, v1, 0.0, flee_ramp_time_s(1.2, 11.5))


@settings(max_examples=30, deadline=None)
@given(_esc_state)
def test_smooth_braking_is_c4_within_the_bounds_and_stops(case):
    """Flee.braking(smooth=True) (the escape-to-rest hand-over for a quadrotor): position to snap
    continuous everywhere, speed and acceleration within the escape's bounds, at rest at the end."""
    heading, speed, aim, frac = case
    esc = _escape(heading, speed, aim)
    t_s = frac * esc.ramp_s
    br = esc.braking(t_s, 0.5 * 11.5, smooth=True)
    assert br.stop_s >= max(t_s, esc.ramp_s) - 1e-12  # never inside the ramp
    ts = np.linspace(t_s, br.stop_s + br.stop_ramp_s + 0.5, 4001)
    for k in range(5):  # identical to the escape until the stop, and no jump at it
        before = np.linspace(t_s, br.stop_s, 50)
        assert np.allclose(br.derivative(before, k), esc.derivative(before, k), atol=1e-9)
        left, right = br.derivative(br.stop_s - 1e-7, k), br.derivative(br.stop_s + 1e-7, k)
        assert np.linalg.norm(left - right) < 1e-5
    assert np.max(np.linalg.norm(br.velocity(ts), axis=1)) <= 1.2 + 1e-9
    assert np.max(np.linalg.norm(br.acceleration(ts), axis=1)) <= 11.5 * (1 + 1e-6)
    assert np.linalg.norm(br.velocity(ts[-1])) < 1e-12


@settings(max_examples=8, deadline=None)
@given(_esc_state)
def test_smooth_braking_from_any_escape_state_is_flyable(case):
    """The 1 us braking blend needed up to 175 rev/s; the smooth stop is within the rotor limits
    from any instant of an escape at the shipped a_max (11.5 m/s^2)."""
    heading, speed, aim, frac = case
    esc = _escape(heading, speed, aim)
    t_s = frac * esc.ramp_s
    br = esc.braking(t_s, 0.5 * 11.5, smooth=True)
    rep = plan_feasible(br, t_s, br.stop_s + br.stop_ramp_s + 0.1, P, 0.005)
    assert rep.feasible, rep.reason


def test_emergency_starts_at_the_measured_state_and_certifies_it():
    """For a quadrotor the e2 escape starts where the vehicle is (start_state), and the
    certificate projects that position: a vehicle lagging towards the set is not certified
    where its plan would have been; its measured speed above v_F,max is capped."""
    limits = PlannerLimits(1.2, 11.5, 5.75, 1.6, 0.05, 0.05, 4.0, 10.0)
    pset = SpeedBall(np.array([0.0, 0.0, 1.0]), 0.0, 0.8)
    plan_pos = np.array([1.1, 0.0, 1.0])  # s_bar + e_bar from the set's centre (radius 0)
    current = Flee(plan_pos, np.zeros(3), np.zeros(3), -1.0, 1.0)  # hovering there
    kw = dict(s_bar_m=0.6, v_leader_max_mps=0.8)
    on_plan = plan_emergency(0.0, current, pset, limits, **kw)
    assert on_plan.feasible  # e_bar = 0.5 >= C = 0.467 from rest... and from the plan's state
    lagging = (plan_pos - np.array([0.1, 0.0, 0.0]), np.array([-1.5, 0.0, 0.0]))
    meas = plan_emergency(0.0, current, pset, limits, start_state=lagging, **kw)
    assert np.allclose(meas.trajectory.position(0.0), lagging[0])
    assert np.allclose(meas.trajectory.velocity(0.0), [-1.2, 0.0, 0.0])  # capped at v_F,max
    assert not meas.feasible  # 0.1 m nearer and heading in: no direction certified


CUT_A_MAX, CUT_V_MAX = 11.5, 1.2  # the cut-in tests' follower limits (m/s^2, m/s)


def _cut_in_escape(pre_dir: float, pre_size: float, phase: float, aim: float, speed: float):
    """An escape cut in mid-manoeuvre: a flee ramp of pre_size * v_max along pre_dir from 0.3 s,
    switched at `phase` of its ramp to a flee toward `aim` at `speed`. Returns (reference, end of
    the flight to check (s), |a| and |jerk| at the switch)."""
    from ebca.model.trajectory import Piecewise

    ramp = flee_ramp_time_s(CUT_V_MAX, CUT_A_MAX)
    u = np.array([np.cos(pre_dir), np.sin(pre_dir), 0.0])
    pre = Flee(np.array([0.0, 0.0, 1.0]), -pre_size * CUT_V_MAX * u, pre_size * CUT_V_MAX * u, 0.3, ramp)
    t_cut = 0.3 + phase * ramp
    d = np.array([np.cos(aim), np.sin(aim), 0.0])
    ref = Piecewise(pre, -1.0)
    ref.append(t_cut, Flee(pre.position(t_cut), pre.velocity(t_cut), speed * d, t_cut, ramp))
    a0 = float(np.linalg.norm(pre.acceleration(t_cut)))
    j0 = float(np.linalg.norm(pre.derivative(t_cut, 3)))
    return ref, t_cut + ramp + 1.5, a0, j0


@settings(max_examples=15, deadline=None)
@given(st.floats(0, 2 * np.pi), st.floats(0.0, 1.0), st.floats(0.0, 1.0), st.floats(0, 2 * np.pi),
       st.floats(0.0, 1.2))
def test_escapes_cut_in_mid_manoeuvre_are_tracked_within_the_computed_eps(pre_dir, pre_size, phase, aim,
                                                                          speed):
    """The e2 certificate's eps for an escape that starts while the vehicle accelerates at a0 with
    jerk j0 (TrackingBound.eps_at_state, tabulated on a few cut-ins) bounds the flown error of cut-ins
    the table never saw: any direction, phase and size of the manoeuvre being flown, from the
    vehicle's own state (as the planner now starts it), any escape direction."""
    bound = tracking_error_bound(P, CUT_V_MAX, CUT_A_MAX)
    ref, t_end, a0, j0 = _cut_in_escape(pre_dir, pre_size, phase, aim, speed)
    ts, X, _ = fly(ref, 0.3, t_end, P, wind_n=np.zeros(3), x0=None)
    err = float(np.max(np.linalg.norm(X[:, :3] - ref.position(ts), axis=1)))
    eps = bound.eps_at_state(a0, j0)
    assert err <= eps + 1e-4, (err, a0, j0, eps)
    # eps as a bound (proofs/README 12): e'' + K_d e' + K_p e = delta holds for the flown motion, so
    # its error is within the outer loop's L1 gain x sup |delta| (a theorem: sampling aside) ...
    delta = float(np.max(accel_residual(ref, ts, X, P)))
    assert err <= bound.outer_l1_gain_s2 * delta + 1e-4, (err, delta)
    # ... and sup |delta| within the table's entry for the state at the switch (the statistical
    # premise, here on cut-ins the table never flew), so within the bound
    k = bound._entry(a0, j0)
    entry = bound._pick(k, bound.accel_residual_at_rest_mps2, bound.accel_residual_by_cut_mps2)
    entry = max(entry, bound.zoh_residual_derived_mps2)  # the held feed-forward's part, from any state
    assert delta <= entry, (delta, entry, a0, j0)
    assert err <= bound.bound_at_state(a0, j0) and bound.bound_at_state(a0, j0) >= eps - 1e-12


def test_leader_turn_part_is_twice_the_peak_of_the_overdamped_impulse_response():
    """The derived part of eps_L: the ideal outer loop flying any reference with |v| <= 1 m/s is
    within 2 h* (h* the peak of e'' + k_d e' + k_p e = impulse), the closed form of the roots."""
    from ebca.model.controller import step_response_bound_s

    kp, kd = (float(x) for x in design_controller(P).gains[:2])
    r1, r2 = sorted(-np.real(np.roots([1.0, kd, kp])))
    t_peak = np.log(r2 / r1) / (r2 - r1)
    h_peak = (np.exp(-r1 * t_peak) - np.exp(-r2 * t_peak)) / (r2 - r1)
    assert step_response_bound_s(P) == pytest.approx(2.0 * h_peak, rel=2e-3)


# any turn angle, any dwell (down to one controller tick): Assumption 1 (|v| <= v_L) and nothing more
_turns = st.lists(st.tuples(st.floats(-180.0, 180.0), st.floats(0.002, 1.2)), min_size=1, max_size=6)


@settings(max_examples=40, deadline=None)
@given(_turns, st.floats(0.05, 0.8), st.floats(0.0, 360.0), st.floats(0.1, 0.6))
def test_leader_prefilter_bounds_hold_for_any_turn_sequence(turns, speed, heading, width):
    """The derived parts of eps_L (model/reference_filter.py): for a sent polyline with any turns
    and dwells at |v| <= v_L, the centred three-box smoothing stays within the lag bound of it,
    and its acceleration, jerk and snap within 2 v/T, 4 v/T^2, 8 v/T^3 (pure geometry: would
    fail for a wrong kernel, a wrong centring or a wrong factor). Its derivatives are those of
    its position (the feed-forward is consistent)."""
    from ebca.model.reference_filter import BoxSmoothed, smoothed_bounds
    from ebca.model.vehicle import leader_turn_sequence

    gaps = (0.5,) + tuple(g for _, g in turns[:-1])
    ref = leader_turn_sequence(speed, tuple(a for a, _ in turns), gaps, heading_deg=heading)
    sm = BoxSmoothed(ref, width)
    b = smoothed_bounds(0.8, width)
    ts = np.linspace(-0.5, sum(gaps) + 3.0 * width + 0.5, 1501)
    d = [sm.derivative(ts, k) for k in range(5)]
    assert np.max(np.linalg.norm(d[0] - ref.position(ts), axis=1)) <= b["lag_m"] + 1e-9
    for k, key in ((2, "accel_mps2"), (3, "jerk_mps3"), (4, "snap_mps4")):
        assert np.max(np.linalg.norm(d[k], axis=1)) <= b[key] * (1 + 1e-9), key
    assert np.max(np.linalg.norm(d[1], axis=1)) <= speed * (1 + 1e-9)
    # consistency: each order is the derivative of the one before (central differences, away
    # from the jumps of the snap, which is only piecewise continuous)
    h = 1e-5
    t_mid = ts[::50]
    for k in range(3):
        fd = (sm.derivative(t_mid + h, k) - sm.derivative(t_mid - h, k)) / (2 * h)
        assert np.max(np.abs(fd - sm.derivative(t_mid, k + 1))) <= 1e-3 * (1 + b["snap_mps4"] * h), k


@settings(max_examples=25, deadline=None)
@given(st.floats(0.5, 14.0), st.floats(0.0, 200.0), st.floats(0.0, 3000.0), st.integers(0, 10**6))
def test_class_rotor_bounds_contain_the_flatness_map_of_every_member(a_max, j_max, s_max, seed):
    """class_rotor_bounds: the feed-forward rotor speeds and tilt of any (a, j, s) with |a| <= A,
    |j| <= J, |s| <= S lie within the derived range (random points of the class, any direction,
    on the boundary too, through the flatness kernel itself)."""
    from ebca.model.flatness import _args, flat_kernel
    from ebca.model.reference_filter import class_rotor_bounds

    if a_max >= G_MPS2:
        a_max = 0.95 * G_MPS2
    rng = np.random.default_rng(seed)

    def ball(r: float, n: int) -> np.ndarray:
        u = rng.normal(size=(n, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        return u * (r * rng.choice([1.0, rng.uniform()], size=n))[:, None]

    n = 400
    tab = flat_kernel(ball(a_max, n), ball(j_max, n), ball(s_max, n), *_args(P))
    r = class_rotor_bounds(P, a_max, j_max, s_max)
    sq = tab[:, 19:23]
    assert sq.min() >= r["n_min_sq"] - 1e-6 and sq.max() <= r["n_max_sq"] + 1e-6
    cos_tilt = tab[:, 9]  # R[2, 2] = z_b . e_z
    assert np.degrees(np.arccos(np.clip(cos_tilt.min(), -1, 1))) <= r["tilt_deg"] + 1e-9


_any_turns = st.lists(st.tuples(st.floats(-180.0, 180.0), st.floats(0.002, 1.0)), min_size=1, max_size=5)


_wind = st.tuples(st.floats(0.0, 2 * np.pi), st.floats(-1.0, 1.0), st.floats(0.0, 1.0))


def _wind_n(w: tuple[float, float, float], f_bar: float) -> np.ndarray:
    """A constant force of norm <= f_bar from (azimuth, sin elevation, fraction of f_bar)."""
    az, sz, frac = w
    c = np.sqrt(max(1.0 - sz * sz, 0.0))
    return frac * f_bar * np.array([c * np.cos(az), c * np.sin(az), sz])


@settings(max_examples=6, deadline=None)
@given(_any_turns, st.floats(0.2, 0.8), st.floats(0.0, 360.0), _wind)
def test_leader_flies_any_turn_sequence_within_eps_l(turns, speed, heading, wind):
    """eps_L = disturbance + lag (derived) + ||h||_1 delta_bar: on sent references with any turn
    angles and any dwell (reversals every few ms included: the old premise needed 1 s), speeds <=
    v_L and any heading, the leader's loop flies the prefilter's smoothing without a saturated
    period (the derived feasibility), e = p - w~ obeys |e| <= ||h||_1 sup|delta| on each flight
    (the theorem), sup|delta| <= delta_bar (the premise, on flights the cases never flew), so the
    flown leader is within eps_L of what it sends."""
    from dataclasses import replace

    from ebca.model.vehicle import leader_bound, leader_flown_reference, leader_turn_sequence

    p = replace(P, disturbance_bound_n=0.5)
    v_l = 0.8
    b = leader_bound(p, v_l)
    gaps = (0.5,) + tuple(g for _, g in turns[:-1])
    ref = leader_turn_sequence(speed, tuple(a for a, _ in turns), gaps, heading_deg=heading)
    flown = leader_flown_reference(p, v_l, ref)
    ts, X, sat = fly(flown, 0.0, sum(gaps) + 3.0 * b.width_s + 0.5, p, wind_n=np.zeros(3))
    assert sat == 0
    e = float(np.max(np.linalg.norm(X[:, :3] - flown.position(ts), axis=1)))
    delta = float(np.max(accel_residual(flown, ts, X, p)))
    assert e <= outer_error_l1_gain_s2(p) * delta + 1e-5, (e, delta)
    assert delta <= b.delta_bar_mps2, (delta, b.delta_bar_mps2, turns)
    err = float(np.max(np.linalg.norm(X[:, :3] - ref.position(ts), axis=1)))
    assert err + b.disturbance_m <= b.eps_m
    assert b.eps_m == pytest.approx(b.disturbance_m + b.lag_m + b.residual_m)
    assert b.saturated_periods == 0 and b.rotor_range_rps[1] <= p.n_max_rps
    # with a wind within the bound: the loop stays unsaturated, so the linear disturbance part holds
    f = _wind_n(wind, p.disturbance_bound_n)
    ts, Xw, sat_w = fly(flown, 0.0, ts[-1], p, wind_n=f)
    assert sat_w == 0
    err_w = float(np.max(np.linalg.norm(Xw[:, :3] - ref.position(ts), axis=1)))
    assert err_w <= b.eps_m, (err_w, b.eps_m, f)
    assert float(np.max(np.linalg.norm(Xw[:, :3] - X[:, :3], axis=1))) <= b.disturbance_m


@settings(max_examples=10, deadline=None)
@given(st.floats(0, 2 * np.pi), st.floats(0.0, 1.0), st.floats(0.0, 1.0), st.floats(0, 2 * np.pi),
       st.floats(0.0, 1.2), _wind)
def test_saturated_escapes_under_wind_stay_within_the_windy_entries(pre_dir, pre_size, phase, aim, speed,
                                                                     wind):
    """The disturbance in saturated flight (proofs/README 12): an escape cut in mid-manoeuvre (the
    rotors saturate) under a constant wind of any direction and norm <= f_bar is tracked within
    the table's entry for its state, now the larger of calm + the linear part and the windy
    family; the error equation's bound ||h||_1 sup|delta| holds for the windy flight (a theorem),
    and its sup|delta| within the windy entry (the premise, on flights the table never flew)."""
    from dataclasses import replace

    from ebca.model.controller import accel_residual as resid

    p = replace(P, disturbance_bound_n=0.5)
    bound = tracking_error_bound(p, CUT_V_MAX, CUT_A_MAX)
    # the finding: where the rotors saturate, the wind's effect exceeds the linear loop's part
    assert bound.wind_increment_m > 3.0 * bound.disturbance_m and bound.wind_cases == 50 * 14
    ref, t_end, a0, j0 = _cut_in_escape(pre_dir, pre_size, phase, aim, speed)
    f = _wind_n(wind, p.disturbance_bound_n)
    ts, X, _ = fly(ref, 0.3, t_end, p, wind_n=f)
    err = float(np.max(np.linalg.norm(X[:, :3] - ref.position(ts), axis=1)))
    assert err <= bound.eps_at_state(a0, j0) + 1e-4, (err, a0, j0, bound.eps_at_state(a0, j0))
    delta = float(np.max(resid(ref, ts, X, p, wind_n=f)))
    assert err <= bound.outer_l1_gain_s2 * delta + 1e-4
    k = bound._entry(a0, j0)
    entry = bound._pick(k, bound.accel_residual_wind_at_rest_mps2, bound.accel_residual_wind_by_cut_mps2)
    assert delta <= max(entry, bound.zoh_residual_derived_mps2), (delta, entry, a0, j0)
    assert err <= bound.bound_at_state(a0, j0)


# --------------------------------------------------------------------------- session 9: causal leader

class _Recording:
    """A sent reference that records the latest instant it was read at (causality)."""

    def __init__(self, ref) -> None:
        self.ref, self.latest_s = ref, -np.inf

    def position(self, t):
        t_arr = np.atleast_1d(np.asarray(t, dtype=float))
        self.latest_s = max(self.latest_s, float(t_arr.max()))
        return self.ref.position(t)


@settings(max_examples=40, deadline=None)
@given(_turns, st.floats(0.05, 0.8), st.floats(0.0, 360.0), st.floats(0.1, 0.6), st.floats(0.0, 1.0))
def test_causal_prefilter_reads_only_the_past_and_keeps_the_derived_bounds(turns, speed, heading, width,
                                                                          frac):
    """The causal smoothing (proofs/README 12, "causal or centred"): at each instant t it reads the
    sent reference at no instant after t (a leader that decides online can compute it), it equals
    the smoothing of any other reference that agrees up to t, and it stays within the causal lag
    bound v (1.5 T + 1.5 h) and the same derivative bounds as the centred one; the lag bound is
    nearly attained in straight flight (a wrong shift would break the first or the last check)."""
    from ebca.model.reference_filter import BoxSmoothed, smoothed_bounds
    from ebca.model.trajectory import Polyline
    from ebca.model.vehicle import leader_turn_sequence

    gaps = (0.5,) + tuple(g for _, g in turns[:-1])
    ref = leader_turn_sequence(speed, tuple(a for a, _ in turns), gaps, heading_deg=heading)
    b = smoothed_bounds(0.8, width, "causal")
    t_end = sum(gaps) + 3.0 * width + 0.5
    t_now = frac * t_end
    rec = _Recording(ref)
    sm = BoxSmoothed(rec, width, mode="causal")
    for k in range(5):
        sm.derivative(np.array([t_now]), k)
    assert rec.latest_s <= t_now + 1e-9, (rec.latest_s, t_now)
    # a reference that agrees up to t_now and then turns away: the same smoothing up to t_now
    p_now = ref.position(t_now)
    other = Piecewise_after(ref, t_now, Polyline(np.stack([p_now, p_now + np.array([0.0, 0.0, 5.0])]),
                                                 speed, t_now))
    ts_past = np.linspace(-0.5, t_now, 40)
    alt = BoxSmoothed(other, width, mode="causal")
    for k in range(5):
        assert np.max(np.abs(alt.derivative(ts_past, k) - sm.derivative(ts_past, k))) <= 1e-9, k
    ts = np.linspace(-0.5, t_end, 1501)
    d = [sm.derivative(ts, k) for k in range(5)]
    lag = np.linalg.norm(d[0] - ref.position(ts), axis=1)
    assert np.max(lag) <= b["lag_m"] + 1e-9
    for k, key in ((2, "accel_mps2"), (3, "jerk_mps3"), (4, "snap_mps4")):
        assert np.max(np.linalg.norm(d[k], axis=1)) <= b[key] * (1 + 1e-9), key
    assert np.max(np.linalg.norm(d[1], axis=1)) <= speed * (1 + 1e-9)
    # straight flight (the sent polyline extends its first leg backwards), the window before the first
    # turn at 0.5 s: the lag is exactly the mean delay 1.5 T + h (the bound adds only h / 2)
    t_straight = np.array([0.5 - 1e-3])
    straight = float(np.linalg.norm(sm.position(t_straight) - ref.position(t_straight)))
    assert straight == pytest.approx(speed * (1.5 * width + width / 32), rel=1e-6)


def Piecewise_after(first, t_s: float, then):
    """first up to t_s, then `then` (a helper for the causality check)."""
    from ebca.model.trajectory import Piecewise

    pw = Piecewise(first, -1.0)
    pw.append(t_s, then)
    return pw


@settings(max_examples=6, deadline=None)
@given(st.lists(st.tuples(st.floats(-3.0, 3.0), st.floats(-3.0, 3.0)), min_size=2, max_size=6),
       st.floats(0.3, 1.5), st.floats(0.2, 0.8), st.floats(0.0, 1.0), _wind)
def test_causal_leader_pursuing_online_flies_within_its_eps_l(targets, target_speed, speed, t_switch, wind):
    """A leader that decides online (it pursues a target that jumps among random points, the
    sweep's pursuit policy: each step heads for where the target is now) flies the causal smoothing
    of what it sends within the causal eps_L, calm and under a constant wind <= f_bar, without a
    saturated period; the residual stays within the premise's delta_bar."""
    from dataclasses import replace

    from ebca.model.leader import LeaderMotion
    from ebca.model.trajectory import Polyline
    from ebca.model.vehicle import MotionReference, leader_bound, leader_flown_reference

    p = replace(P, disturbance_bound_n=0.5, reference_smoothing="causal")
    v_l = 0.8
    b = leader_bound(p, v_l)
    assert b.mode == "causal" and b.lag_m > 3.0 * leader_bound(replace(p, reference_smoothing="centred"),
                                                                v_l).lag_m
    pts = np.array([[x, y, 1.0] for x, y in targets])
    target = Polyline(pts, target_speed)
    plan = Polyline(np.array([[0.0, 0.0, 1.0], [10.0, 0.0, 1.0]]), speed)
    motion = LeaderMotion(plan, t_switch, pursuit_speed_mps=speed,
                          follower_position=lambda t: target.position(t), step_s=2e-3)
    t1 = 5.0
    ref = MotionReference(motion)
    flown = leader_flown_reference(p, v_l, ref, t1)
    for f in (np.zeros(3), _wind_n(wind, p.disturbance_bound_n)):
        ts, X, sat = fly(flown, 0.0, t1, p, wind_n=f)
        assert sat == 0
        err = float(np.max(np.linalg.norm(X[:, :3] - ref.position(np.minimum(ts, t1)), axis=1)))
        assert err <= b.eps_m, (err, b.eps_m)
        if not f.any():
            assert err + b.disturbance_m <= b.eps_m
            assert float(np.max(accel_residual(flown, ts, X, p))) <= b.delta_bar_mps2


# --------------------------------------------------------------------------- session 9: gusts

@settings(max_examples=20, deadline=None)
@given(st.integers(0, 10**6), st.floats(0.01, 3.0), st.floats(0.0, 1.0), vec)
def test_gusts_are_bounded_and_a_constant_gust_column_is_the_constant_wind(seed, tau, frac, mean):
    """gust_forces_n never exceeds f_bar at any tick, whatever its mean and time constant; the kernel's
    per-period wind column with a constant force flies exactly the flight of that constant wind."""
    from ebca.model.controller import REF_COLUMNS, fly_kernel, kernel_args, reference_table
    from ebca.model.quadrotor import gust_forces_n

    ts = 0.002 * np.arange(600)
    f_bar = 0.5
    W = gust_forces_n(ts, f_bar, seed, tau, mean_n=mean * frac)
    assert W.shape == (600, 3) and np.max(np.linalg.norm(W, axis=1)) <= f_bar * (1 + 1e-12)
    assert np.ptp(W, axis=0).max() > 0.0  # it varies in time
    f = f_bar * frac * np.array([0.6, -0.8, 0.0])
    tr = Flee(np.array([0.0, 0.0, 1.0]), np.zeros(3), np.array([1.2, 0.0, 0.0]), 0.1, 0.5)
    x0 = hover_state(P, np.array([0.0, 0.0, 1.0]))
    tab = reference_table(tr, ts[:200], P)
    args_const = kernel_args(P, wind_n=f)
    a, _ = fly_kernel(x0, args_const[0], args_const[1], tab, *args_const[2:])
    args0 = kernel_args(P, wind_n=np.zeros(3))
    col = np.hstack([tab, np.tile(f, (200, 1))])
    assert col.shape[1] == REF_COLUMNS + 3
    b, _ = fly_kernel(x0, args0[0], args0[1], col, *args0[2:])
    assert np.array_equal(a, b)


@settings(max_examples=8, deadline=None)
@given(st.floats(0, 2 * np.pi), st.floats(0.0, 1.0), st.floats(0.0, 1.0), st.floats(0, 2 * np.pi),
       st.floats(0.0, 1.2), st.integers(0, 10**6), st.floats(0.02, 2.0))
def test_cut_in_escapes_under_random_gusts_stay_within_the_bound(pre_dir, pre_size, phase, aim, speed,
                                                                 seed, tau):
    """Gusts (proofs/README 12, "gusts"): an escape cut in mid-manoeuvre, flown under a random gust
    |f(t)| <= f_bar the tables never flew (any seed, time constant), is tracked within the bound the
    threshold and the e2 certificate use for its state (bound_at_state, with the gust flights in its
    windy premise), and the error equation's theorem |e| <= ||h||_1 sup|delta| holds for it (delta
    with the gust inside). The family's entry alone is not asserted: unseen gusts exceed it now and
    then by a few per cent (bench/bench_gusts.py), which is why the threshold takes the bound."""
    from dataclasses import replace

    from ebca.model.controller import accel_residual as resid
    from ebca.model.controller import fly_kernel, gusty_flights, initial_state, kernel_args, reference_table
    from ebca.model.quadrotor import gust_forces_n

    p = replace(P, disturbance_bound_n=0.5)
    bound = tracking_error_bound(p, CUT_V_MAX, CUT_A_MAX)
    assert bound.gust_cases == 50 * 5
    ref, t_end, a0, j0 = _cut_in_escape(pre_dir, pre_size, phase, aim, speed)
    dt, sub, gains, consts, minv, lo, hi, tt = kernel_args(p, wind_n=np.zeros(3))
    n = int(round((t_end - 0.3) / dt))
    ts = 0.3 + dt * np.arange(n + 1)
    x0 = initial_state(ref, 0.3, p)
    tab = reference_table(ref, ts[:-1], p)
    ref_p = ref.position(ts)

    def flight(W):
        st_, _ = fly_kernel(x0, dt, sub, np.hstack([tab, W]), gains, consts, minv, lo, hi, tt)
        X = np.vstack([x0[None], st_])
        return X, X[:, :3] - ref_p

    W = gust_forces_n(ts[:-1], p.disturbance_bound_n, seed, tau)
    X, e = flight(W)
    err = float(np.max(np.linalg.norm(e, axis=1)))
    assert err <= bound.bound_at_state(a0, j0), (err, a0, j0, bound.bound_at_state(a0, j0))
    delta = float(np.max(resid(ref, ts, X, p, wind_n=W)))
    assert err <= bound.outer_l1_gain_s2 * delta + 1e-4
    # the error-aligned gusts of the tables, on this flight: within the bound too
    for _, e_a in gusty_flights(p, flight, ts[:-1], e[:n], seed)[-2:]:
        assert float(np.max(np.linalg.norm(e_a, axis=1))) <= bound.bound_at_state(a0, j0)


def _gust_forces_per_tick(ts_s, f_bar_n, seed, time_constant_s, mean_n=None) -> np.ndarray:
    """gust_forces_n as it was written before session 9 (one draw and one row per tick, in Python)."""
    import math

    ts = np.asarray(ts_s, dtype=float)
    rng = np.random.default_rng(seed)
    x = np.empty((len(ts), 3))
    if len(ts) == 0:
        return x
    x[0] = rng.standard_normal(3)
    for k in range(1, len(ts)):
        phi = math.exp(-max(ts[k] - ts[k - 1], 0.0) / time_constant_s)
        x[k] = phi * x[k - 1] + math.sqrt(1.0 - phi * phi) * rng.standard_normal(3)
    f = (np.zeros(3) if mean_n is None else np.asarray(mean_n, dtype=float)) + 0.5 * f_bar_n * x
    norm = np.linalg.norm(f, axis=1, keepdims=True)
    return f * np.minimum(1.0, f_bar_n / np.maximum(norm, 1e-300))


@settings(max_examples=60, deadline=None)
@given(n=st.integers(0, 600), t0=st.floats(0.0, 50.0), dt=st.sampled_from([0.002, 0.001, 1 / 300, 0.01]),
       shuffle=st.booleans(), seed=st.integers(0, 2**31), tc=st.floats(0.01, 3.0), f_bar=st.floats(0.0, 2.0),
       mean=st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3) | st.none())
def test_gust_forces_equal_the_per_tick_loop_bit_for_bit(n, t0, dt, shuffle, seed, tc, f_bar, mean) -> None:
    """The gust drawn at once with the compiled recursion is the per-tick loop's, bit for bit (on the
    tick grid, and on unordered times, where the step clips at zero)."""
    ts = t0 + dt * np.arange(n)
    if shuffle:
        ts = np.random.default_rng(seed).permutation(ts)
    got = gust_forces_n(ts, f_bar, seed, tc, None if mean is None else np.array(mean))
    want = _gust_forces_per_tick(ts, f_bar, seed, tc, None if mean is None else np.array(mean))
    assert got.shape == want.shape and got.tobytes() == want.tobytes()
