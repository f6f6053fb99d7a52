"""The bridge's pure parts: frames, setpoint packets and masks, monitor, hold, flown track."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest
from ebca.mavlink_bridge.dynamics import PointMassDynamics, Target
from ebca.mavlink_bridge.flown import FlownTrack
from ebca.mavlink_bridge.frames import LocalFrame, enu_to_ned, ned_to_enu
from ebca.mavlink_bridge.mav import mavlink
from ebca.mavlink_bridge.monitor import Geofence, RuntimeMonitor, parse_geofence, set_in_force
from ebca.mavlink_bridge.setpoint import (
    ARDUPILOT_FRAMES,
    MASK_POS,
    MASK_POS_VEL,
    MASK_POS_VEL_ACC,
    MASK_VEL,
    PX4_FRAMES,
    Setpoint,
    from_message,
    rejection_reason,
    send_setpoint,
)
from ebca.model.prediction import SpeedBall
from ebca.model.spec import SpecError
from hypothesis import example, given, settings
from hypothesis import strategies as st

finite = st.floats(-1e4, 1e4, allow_nan=False)
vec = st.tuples(finite, finite, finite)


@given(vec)
def test_enu_ned_round_trip_and_axes(v):
    n = enu_to_ned(v)
    assert np.allclose(ned_to_enu(n), v)
    assert n[0] == v[1] and n[1] == v[0] and n[2] == -v[2]  # north = y_ENU, east = x_ENU, down = -up


@given(vec, vec)
def test_local_frame_round_trip(offset, p):
    f = LocalFrame(offset)
    assert np.allclose(f.to_model(f.to_local(p)), p, atol=1e-6)


@given(vec, vec)
def test_placing_puts_the_vehicle_at_the_start_horizontally(start, vehicle_ned):
    f = LocalFrame.placing(start, vehicle_ned)
    here = f.to_model(vehicle_ned)
    assert np.allclose(here[:2], start[:2], atol=1e-6)
    assert here[2] == pytest.approx(-vehicle_ned[2])  # height above the vehicle's home, unshifted


def test_the_documented_type_masks():
    assert (MASK_POS, MASK_VEL, MASK_POS_VEL, MASK_POS_VEL_ACC) == (3576, 3527, 3520, 3072)


class _Buf:
    def __init__(self) -> None:
        self.data = b""

    def write(self, b: bytes) -> None:
        self.data += b


@given(vec, vec, vec, st.integers(0, 2**32 - 1))
def test_every_setpoint_packet_parses_back_in_px4s_supported_set(p, v, a, boot_ms):
    buf = _Buf()
    tx = mavlink.MAVLink(buf, srcSystem=1, srcComponent=191)
    sp = Setpoint.full(p, v, a)
    assert rejection_reason(sp, PX4_FRAMES) is None
    send_setpoint(tx, 7, 1, sp, boot_ms)
    rx = mavlink.MAVLink(None)
    msgs = rx.parse_buffer(buf.data)
    assert len(msgs) == 1 and msgs[0].get_type() == "SET_POSITION_TARGET_LOCAL_NED"
    m = msgs[0]
    assert (m.target_system, m.target_component, m.get_srcComponent()) == (7, 1, 191)
    assert buf.data[0] == 0xFD  # MAVLink 2
    back = from_message(m)
    assert back.type_mask == 3072 and back.frame == mavlink.MAV_FRAME_LOCAL_NED
    assert np.allclose(back.position_ned_m, p, rtol=1e-6, atol=1e-3)  # float32 on the wire
    assert np.allclose(back.velocity_ned_mps, v, rtol=1e-6, atol=1e-3)
    assert rejection_reason(back, PX4_FRAMES) is None


@given(st.integers(0, 4095), st.sampled_from(sorted(set(range(0, 22)))))
def test_rejection_matches_px4s_rules(mask, frame):
    sp = Setpoint((1.0, 2.0, 3.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), mask, frame)
    reason = rejection_reason(sp, PX4_FRAMES)
    all_ignored = (mask & 0x1FF) == 0x1FF
    expected_ok = frame in (1, 8) and not all_ignored and not mask & 512
    assert (reason is None) == expected_ok


@given(st.integers(0, 8), st.sampled_from([0, 1, 7, 8, 9, 11]))
def test_nan_only_allowed_in_ignored_fields(k, frame):
    values = [0.0] * 9
    values[k] = math.nan
    for mask in (MASK_POS_VEL_ACC, MASK_POS_VEL_ACC | (1 << k)):
        sp = Setpoint(tuple(values[:3]), tuple(values[3:6]), tuple(values[6:]), mask, frame)
        ok = rejection_reason(sp, ARDUPILOT_FRAMES) is None
        assert ok == (frame in ARDUPILOT_FRAMES and bool(mask & (1 << k)))


@given(vec, st.floats(0.1, 5.0), st.floats(1.0, 20.0), vec, vec, st.floats(0.0, 3.0))
def test_monitor_verdicts(p, v_max, a_max, v, a, r):
    mon = RuntimeMonitor(v_max, a_max, 0.6)
    verdict = mon.check(0.0, p, v, a)
    too_fast = np.linalg.norm(v) > v_max * (1 + 1e-6)
    too_hard = np.linalg.norm(a) > a_max * (1 + 1e-6)
    assert verdict.ok == (not too_fast and not too_hard)
    ball = SpeedBall(np.array([0.0, 0.0, 0.0]), 0.0, r)
    mon2 = RuntimeMonitor(1e9, 1e9, 0.6, lambda t: ball)
    verdict2 = mon2.check(1.0, p, (0, 0, 0), (0, 0, 0))
    d = max(float(np.linalg.norm(p)) - r, 0.0)  # distance to the ball of radius r at t = 1 s
    assert verdict2.clearance_margin_m == pytest.approx(d - 0.6)
    assert verdict2.ok == (d >= 0.6)


def test_geofence_and_its_parser():
    g = parse_geofence("-1,-1,0,1,1,2")
    assert g == Geofence((-1.0, -1.0, 0.0), (1.0, 1.0, 2.0))
    assert g.excess_m(np.array([0.0, 0.0, 1.0])) == 0.0
    assert g.excess_m(np.array([2.0, 0.0, 3.0])) == pytest.approx(math.sqrt(2))
    assert not RuntimeMonitor(9, 9, 0, geofence=g).check(0, (2, 0, 1), (0, 0, 0), (0, 0, 0)).ok
    for bad in ("1,2,3", "0,0,0,0,1,1", "a,b,c,d,e,f"):
        with pytest.raises(SpecError, match="geofence"):
            parse_geofence(bad)


def test_set_in_force_picks_the_last_adopted():
    hist = [(0.0, "a"), (1.0, "b"), (2.5, "c")]
    assert [set_in_force(hist, t) for t in (-1, 0, 0.9, 1.0, 3)] == [None, "a", "a", "b", "c"]


@given(vec, st.floats(0.0, 2.0), st.floats(1.0, 20.0))
def test_hold_brakes_to_rest_within_a_max(v, speed, a_max):
    from ebca.model.trajectory import SMOOTHSTEP_MAX_D1, Flee

    v = np.asarray(v, float)
    v = v / max(np.linalg.norm(v), 1e-9) * speed
    ramp = max(speed * SMOOTHSTEP_MAX_D1 / a_max, 1e-3)
    hold = Flee(np.zeros(3), v, np.zeros(3), 0.0, ramp)  # what SetpointStream.hold builds
    ts = np.linspace(0, ramp * 1.5, 301)
    assert np.max(np.linalg.norm(hold.acceleration(ts), axis=1)) <= a_max * (1 + 1e-6)
    assert np.max(np.linalg.norm(hold.velocity(ts), axis=1)) <= speed * (1 + 1e-9) + 1e-12
    assert np.allclose(hold.velocity(ramp * 1.01), 0.0)
    assert np.allclose(hold.position(ramp * 1.2), hold.position(ramp * 1.5))


def test_flown_track_interpolates_reports():
    ts = np.array([0.0, 0.1, 0.2])
    p = np.array([[0, 0, 1], [0.1, 0, 1], [0.3, 0, 1]], float)
    v = np.array([[1, 0, 0], [2, 0, 0], [2, 0, 0]], float)
    tr = FlownTrack(ts, p, v)
    assert np.allclose(tr.position(0.05), [0.05, 0, 1])
    assert np.allclose(tr.position(5.0), [0.3, 0, 1])  # held after the last report
    assert np.allclose(tr.acceleration(0.05), [10, 0, 0])


def test_point_mass_reaches_a_target_and_respects_limits():
    dyn = PointMassDynamics((0, 0, 0), v_max_mps=2.0, a_max_mps2=5.0)
    peak_v = peak_a = 0.0
    for _ in range(2000):
        s = dyn.step(0.005, Target(np.array([1.0, 2.0, -1.0])))
        peak_v = max(peak_v, np.linalg.norm(s.velocity_ned_mps))
        peak_a = max(peak_a, np.linalg.norm(s.accel_ned_mps2))
    assert np.allclose(s.position_ned_m, [1, 2, -1], atol=0.01)
    assert peak_v <= 2.0 + 1e-9 and peak_a <= 5.0 + 1e-6
    s = dyn.step(0.005, Target(np.array([0.0, 0.0, 5.0])))  # below ground: stops on it
    for _ in range(1000):
        s = dyn.step(0.005, Target(np.array([0.0, 0.0, 5.0])))
    assert s.position_ned_m[2] == 0.0 and s.on_ground


@given(st.lists(st.floats(0.0, 0.6), min_size=1, max_size=8))
def test_the_builtin_vehicle_flies_the_real_elapsed_time(gaps_s):
    """The built-in vehicle's thread may be starved (a loaded machine): a step after a gap
    integrates the whole gap, in steps of at most MAX_DYN_STEP_S, so the vehicle does not fall
    behind the wall clock its reports are stamped on; a gap beyond MAX_CATCH_UP_S (a suspended
    process) is flown up to that and the rest counted as lost."""
    import socket

    from ebca.mavlink_bridge.sitl import MAX_CATCH_UP_S, MAX_DYN_STEP_S, SitlConfig, SitlVehicle

    def port() -> int:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sk:
            sk.bind(("127.0.0.1", 0))
            return sk.getsockname()[1]

    v = SitlVehicle(SitlConfig("px4", api_port=port(), listen_port=port(), dynamics="point_mass"))
    flown: list[float] = []
    real_step = v.dyn.step
    v.dyn.step = lambda dt, target: (flown.append(dt), real_step(dt, target))[1]
    try:
        now, lost = v._last_step, 0.0
        for gap in gaps_s:
            flown.clear()
            now += gap
            v.step(now)
            assert all(0.0 < dt <= MAX_DYN_STEP_S + 1e-12 for dt in flown)
            assert sum(flown) == pytest.approx(min(max(gap, 1e-4), MAX_CATCH_UP_S), abs=1e-9)
            lost += max(gap - MAX_CATCH_UP_S, 0.0)
            assert v.lost_s == pytest.approx(lost, abs=1e-9)
    finally:
        v.link.close()


def _free_udp_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_bad_bridge_input_exits_2_and_writes_nothing(tmp_path, capsys):
    from ebca.cli import main

    out = tmp_path / "out"
    cases = [
        ["stream", "paper-3", "--out", str(out), "--rate-hz", "0"],
        ["stream", "paper-3", "--out", str(out), "--geofence-m", "1,2"],
        ["stream", "paper-3", "--out", str(out), "--signing-key", str(tmp_path / "missing.key")],
        ["stream", "paper-3", "--out", str(out), "--horizon-s", "-1"],
        ["stream", str(tmp_path / "nope.toml"), "--out", str(out)],
        ["sitl", "--drop", "1.5"],
        # a recording into a missing folder: found only after the handshake (exit 6 here, a lost
        # recording against a live vehicle); now exit 2 before connecting
        ["stream", "paper-3", "--out", str(out), "--connect", f"udpin:127.0.0.1:{_free_udp_port()}",
         "--tlog", str(tmp_path / "missing" / "run.tlog")],
        # a recording named as one of the run's own outputs would be overwritten by them
        ["stream", "paper-3", "--out", str(out), "--connect", f"udpin:127.0.0.1:{_free_udp_port()}",
         "--tlog", str(out / "summary.json")],
    ]
    for argv in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert "error" in err
    assert not out.exists()
    blank = tmp_path / "blank.tlog"
    blank.write_bytes(b"")
    assert main(["replay-tlog", str(blank), "--out", str(out)]) == 2
    assert "spec" in capsys.readouterr().err
    assert main(["replay-tlog", str(tmp_path / "none.tlog"), "--out", str(out)]) == 2
    assert not out.exists()


@pytest.mark.parametrize("extra, option", [
    (["--heartbeat-timeout-s", "nan"], "--heartbeat-timeout-s"),  # was: the lost-vehicle fail-safe off
    (["--heartbeat-timeout-s", "0.5"], "--heartbeat-timeout-s"),  # shorter than a 1 Hz HEARTBEAT's period
    (["--lookahead-s", "nan"], "--lookahead-s"),  # was: a planner that never caught up (hung)
    (["--lookahead-s", "inf"], "--lookahead-s"),
    (["--target-system", "0"], "--target-system"),  # MAVLink ids are 1..255
    (["--target-system", "256"], "--target-system"),
    (["--leader-connect", "udpin:127.0.0.1:9", "--leader-target-system", "300"], "--leader-target-system"),
    (["--rate-hz", "1"], "--rate-hz"),  # PX4: OFFBOARD only from >= 2 Hz (was refused after the handshake)
    (["--autopilot", "ardupilot", "--leader-connect", "udpin:127.0.0.1:9", "--rate-hz", "1.5"], "--rate-hz"),
    (["--autopilot", "ardupilot", "--ekf-origin", "91,8,400"], "--ekf-origin"),  # ArduPilot drops it silently
    (["--autopilot", "ardupilot", "--ekf-origin", "47.4,8.5"], "--ekf-origin"),
    (["--autopilot", "ardupilot", "--ekf-origin", "47.4,nan,400"], "--ekf-origin"),
    (["--ekf-origin", "47.4,8.5,400"], "--ekf-origin"),  # PX4 needs none
    (["--autopilot", "ardupilot", "--origin-timeout-s", "nan"], "--origin-timeout-s"),
    (["--autopilot", "ardupilot", "--origin-timeout-s", "0"], "--origin-timeout-s"),
])
def test_stream_numbers_are_checked_before_connecting(tmp_path, capsys, extra, option):
    from ebca.cli import main

    out = tmp_path / "out"
    url = f"udpin:127.0.0.1:{_free_udp_port()}"
    argv = ["stream", "paper-3", "--out", str(out), "--connect", url, *extra]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"ebca: error: {option}:") and "expected" in err, err
    assert not out.exists()


def test_stream_rate_floor_is_px4s_only():
    """ArduPilot's position targets have no rate rule: 1 Hz passes the check there."""
    import argparse

    from ebca.mavlink_bridge.cli import _check_stream_numbers

    ns = argparse.Namespace(autopilot="ardupilot", leader_autopilot="px4", leader_connect=None, rate_hz=1.0,
                            lookahead_s=2.0, heartbeat_timeout_s=3.0, target_system=None,
                            leader_target_system=None, origin_timeout_s=30.0, ekf_origin=None)
    _check_stream_numbers(ns)  # no error
    with pytest.raises(SpecError):
        _check_stream_numbers(argparse.Namespace(**{**vars(ns), "autopilot": "px4"}))


@pytest.mark.parametrize("extra, option", [
    (["--sysid", "300"], "--sysid"),  # was: struct.error in the telemetry thread, exit 0
    (["--sysid", "0"], "--sysid"),  # was: silently system id 1
    (["--instance", "-1"], "--instance"),  # was: system id 0, MAVLink's broadcast
    (["--instance", "255"], "--instance"),
    (["--gcs-port", "70000"], "--gcs-port"),
    (["--delay-s", "-1"], "--delay-s"),
    (["--delay-s", "nan"], "--delay-s"),
    (["--freeze-after-s", "nan"], "--freeze-after-s"),
    (["--duration-s", "nan"], "--duration-s"),  # was: stopped at once, exit 0
    (["--duration-s", "0"], "--duration-s"),
    (["--no-ekf-origin"], "--no-ekf-origin"),  # the built-in PX4 has no EKF origin to lack
    (["--autopilot", "ardupilot", "--gps-fix-after-s", "-1"], "--gps-fix-after-s"),
    (["--autopilot", "ardupilot", "--no-ekf-origin", "--gps-fix-after-s", "2"], "--gps-fix-after-s"),
])
def test_sitl_numbers_are_checked_before_binding(capsys, extra, option):
    from ebca.cli import main

    argv = ["sitl", "--quiet", "--api-port", str(_free_udp_port()), "--listen-port", str(_free_udp_port()),
            "--duration-s", "0.2", *extra]
    assert main(argv) == 2
    cap = capsys.readouterr()
    assert cap.err.startswith(f"ebca: error: {option}:") and "expected" in cap.err, cap.err
    assert "vehicle" not in cap.out  # (nothing started)


def test_sitl_port_out_of_range_is_exit_2():
    """`--api-port 70000` ended in OverflowError in the send thread (exit 0)."""
    from ebca.cli import main

    assert main(["sitl", "--quiet", "--api-port", "70000", "--listen-port", str(_free_udp_port()),
                 "--duration-s", "0.2"]) == 2


def test_signing_key_file_forms(tmp_path):
    import hashlib

    from ebca.mavlink_bridge.signing import load_key

    hexkey = tmp_path / "hex.key"
    hexkey.write_text("00" * 31 + "ff\n")
    assert load_key(hexkey) == bytes(31) + b"\xff"
    phrase = tmp_path / "phrase.key"
    phrase.write_text("correct horse\n")
    assert load_key(phrase) == hashlib.sha256(b"correct horse").digest()
    empty = tmp_path / "empty.key"
    empty.write_text("\n")
    with pytest.raises(SpecError):
        load_key(empty)


def test_vehicle_checks_stop_for_lost_heartbeat_takeover_and_disarm():
    from ebca.mavlink_bridge.link import VehicleView
    from ebca.mavlink_bridge.mission import _vehicle_check
    from ebca.mavlink_bridge.px4 import PX4, px4_custom_mode

    offboard = px4_custom_mode(6)
    ok = VehicleView(system_id=1, heartbeat_s=10.0, custom_mode=offboard, base_mode=128 | 1)
    assert _vehicle_check("vehicle", ok, PX4, 12.9, 3.0) is None
    lost = _vehicle_check("vehicle", ok, PX4, 13.1, 3.0)
    assert lost.reason == "vehicle lost" and lost.exit_code == 3
    loiter = VehicleView(system_id=1, heartbeat_s=10.0, custom_mode=px4_custom_mode(4, 3), base_mode=129)
    took = _vehicle_check("leader", loiter, PX4, 10.5, 3.0)
    assert took.exit_code == 4 and "AUTO.LOITER" in took.message and "leader" in took.message
    disarmed = VehicleView(system_id=1, heartbeat_s=10.0, custom_mode=offboard, base_mode=1)
    assert _vehicle_check("vehicle", disarmed, PX4, 10.5, 3.0).exit_code == 4


class _Sink:
    def __init__(self) -> None:
        self.sent: list[bytes] = []

    def send(self, buf: bytes) -> None:
        self.sent.append(buf)


@given(st.floats(0.0, 0.6), st.floats(0.0, 0.6), st.integers(0, 10_000))
def test_faulty_outbox_drops_duplicates_and_delays(drop, dup, seed):
    from ebca.mavlink_bridge.transport import Faults, FaultyOutbox

    sink = _Sink()
    box = FaultyOutbox(sink, Faults(delay_s=0.05, drop=drop, duplicate=dup, seed=seed))
    n = 400
    for i in range(n):
        box.write(i.to_bytes(2, "big"), now_s=0.0)
    box.flush(0.049)
    assert sink.sent == []  # nothing before the delay
    box.flush(0.05)
    kept = [int.from_bytes(b, "big") for b in sink.sent]
    assert len(set(kept)) == n - box.dropped
    assert abs(box.dropped / n - drop) < 0.12
    assert kept == sorted(kept)  # without reorder the order is kept
    assert len(kept) - len(set(kept)) <= n  # duplicates are extra copies of kept packets


def test_faulty_outbox_reorders():
    from ebca.mavlink_bridge.transport import Faults, FaultyOutbox

    sink = _Sink()
    box = FaultyOutbox(sink, Faults(reorder=0.3, seed=1))
    for i in range(200):
        box.write(i.to_bytes(2, "big"), now_s=i * 0.001)
        box.flush(i * 0.001)
    box.flush(10.0)
    got = [int.from_bytes(b, "big") for b in sink.sent]
    assert sorted(got) == list(range(200)) and got != list(range(200))


def test_sitl_command_runs_and_stops(tmp_path, capsys):
    import socket

    from ebca.cli import main

    ports = []
    for _ in range(2):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            ports.append(s.getsockname()[1])
    argv = ["sitl", "--api-port", str(ports[0]), "--listen-port", str(ports[1]), "--duration-s", "0.3"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "px4 vehicle, system id 1" in out and "AUTO.LOITER" in out


def test_vehicle_leader_serves_the_outputs_and_plots(tmp_path):
    """A run whose leader is a vehicle's track writes every simulate output, plots too."""
    import dataclasses

    from ebca.mavlink_bridge.realtime import VehicleLeader
    from ebca.model.leader import leader_from_spec
    from ebca.model.outputs import write_outputs
    from ebca.model.simulator import Simulator
    from ebca.model.spec import load_spec
    from ebca.spec import SCENARIOS

    spec = dataclasses.replace(load_spec(SCENARIOS / "paper-1.toml"), horizon_s=2.0)
    motion = leader_from_spec(spec)
    ts = np.linspace(0.0, 2.0, 201)
    vel = np.array([motion.velocity(t) for t in ts])
    track = FlownTrack(ts, motion.positions(ts) + [0.01, 0.0, 0.0], vel)
    sim = Simulator(spec, leader_factory=lambda fpos: VehicleLeader(motion, track.position, track.velocity,
                                                                    vectorized=True))
    s = write_outputs(sim.run(), tmp_path, plots=True)
    assert (tmp_path / "paths.png").is_file() and s["collision_free"]


class _FakeLink:
    """What ReportedCurve/ReportedState read of a Link: its view (history, time stamps) and clock."""

    def __init__(self, now: float) -> None:
        from ebca.mavlink_bridge.link import VehicleView

        self.view, self.now = VehicleView(), now

    def clock(self) -> float:
        return self.now


@given(st.tuples(*[st.floats(-5.0, 5.0)] * 3), st.floats(0.0, 0.004), st.integers(0, 2**16))
def test_reported_state_is_the_vehicles_and_predicts_with_the_last_offset(accel, jitter_s, seed):
    """A vehicle accelerating at a (ENU) reports at 50 Hz (receive times jittered by up to 4 ms):
    within the reports the state is theirs (the acceleration from the velocities' slope on the
    vehicle's clock, not on the jittered receive times); beyond the newest one it is the plan
    plus the last offset, for all three; older than the offboard timeout it is stale."""
    from ebca.mavlink_bridge.realtime import ReportedState, StaleReport
    from ebca.model.trajectory import Flee

    a = np.array(accel)
    rng = np.random.default_rng(seed)
    frame = LocalFrame((1.0, -2.0, 0.0))
    t0 = 100.0
    link = _FakeLink(t0 + 1.0)
    for k in range(51):  # reports over model times 0 .. 1 s
        t = 0.02 * k
        p_enu, v_enu = 0.5 * a * t**2, a * t
        local = frame.to_local(p_enu)
        link.view.history.append((t0 + t + float(rng.uniform(0.0, jitter_s)),
                                  (*local, *enu_to_ned(v_enu))))
        link.view.boot_ms.append(int(round(1000 * (5.0 + t))))
    plan = Flee(np.zeros(3), np.zeros(3), np.array([1.0, 0.0, 0.0]), 0.0, 2.0)  # some other motion
    state = ReportedState(link, frame, plan, t0, stale_after_s=1.0)
    p, v, acc = state(0.5)
    assert np.linalg.norm(p - 0.5 * a * 0.25) < np.linalg.norm(a) * 0.02 * 0.5 + 1e-6  # within a report step
    assert np.linalg.norm(v - a * 0.5) < np.linalg.norm(a) * 0.005 + 1e-6
    assert np.allclose(acc, a, atol=1e-6)  # exact slope: the vehicle's stamps
    # beyond the newest report (model 1 s, received at ~t0 + 1): the plan plus the last offset
    last_t = link.view.history[-1][0] - t0
    p2, v2, a2 = state(1.6)
    assert np.allclose(p2 - plan.position(1.6), frame.to_model(link.view.history[-1][1][:3])
                       - plan.position(last_t), atol=1e-9)
    assert np.allclose(v2 - plan.velocity(1.6), a * 1.0 - plan.velocity(last_t), atol=1e-9)
    assert np.allclose(a2 - plan.acceleration(1.6), a - plan.acceleration(last_t), atol=1e-6)
    q = state.queries[-1]
    assert q["predicted_ahead_s"] == pytest.approx(1.6 - last_t) and q["report_age_s"] <= 1.0
    link.now = link.view.history[-1][0] + 1.01  # no report for longer than the offboard timeout
    with pytest.raises(StaleReport, match="offboard timeout"):
        state(1.6)


@given(st.floats(0.4, 2.5), st.floats(0.05, 2.0), st.floats(0.1, 3.0), st.floats(0.0, 0.004),
       st.integers(0, 2**16))
def test_a_prediction_reads_the_reports_at_its_horizon_whatever_the_planners_progress(
        t_ref, ahead_s, horizon_s, jitter_s, seed):
    """A vehicle whose offset from its plan keeps changing (a lag transient) reports at 50 Hz. A
    prediction for a model time beyond the reports is the plan there plus the offset measured
    horizon_s before it (interpolated), the same however many newer reports the link has
    received by the time the planner asks (its progress depends on the machine's load); where
    that instant has not been reported yet, the newest report's offset (counted); without a
    horizon, the newest report's offset (the rule before)."""
    from ebca.mavlink_bridge.realtime import ReportedState
    from ebca.model.trajectory import Flee

    rng = np.random.default_rng(seed)
    frame, t0 = LocalFrame((0.3, 1.0, 0.0)), 200.0
    plan = Flee(np.zeros(3), np.array([0.5, 0.0, 0.0]), np.zeros(3), 0.0, 1.0)

    def truth(t):  # the plan plus an offset that turns and grows (0.1-0.3 m/s of change)
        return plan.position(t) + np.array([0.1 * np.sin(2.0 * t), 0.3 * t, 0.0])

    reports = []
    for k in range(300):  # model times 0 .. 6 s
        t = 0.02 * k
        vel = plan.velocity(t) + np.array([0.2 * np.cos(2.0 * t), 0.3, 0.0])
        row = (*frame.to_local(truth(t)), *enu_to_ned(vel))
        reports.append((t0 + t + float(rng.uniform(0.0, jitter_s)), row, int(round(1000 * (3.0 + t)))))
    t_query = t_ref + horizon_s  # its reference instant: model t_ref

    def predict(received_until_s, horizon):
        link = _FakeLink(t0 + received_until_s)
        for w, row, boot in reports:
            if w - t0 <= received_until_s:
                link.view.history.append((w, row))
                link.view.boot_ms.append(boot)
        state = ReportedState(link, frame, plan, t0, horizon_s=horizon)
        return state(t_query), state

    last = min(t_query, t_ref + ahead_s)  # the planner asks when reports up to here have come
    (p1, v1, a1), s1 = predict(t_ref + 0.05, horizon_s)
    (p2, v2, a2), s2 = predict(last, horizon_s)
    for x, y in ((p1, p2), (v1, v2), (a1, a2)):
        assert np.allclose(x, y, atol=1e-12)
    assert s1.position.fell_back == s2.position.fell_back == 0
    assert s2.queries[-1]["offset_age_s"] == pytest.approx(horizon_s)
    # the offset is the one at the reference instant: the prediction is off the truth by the
    # offset's change over the horizon, not by the (jittered) report the planner happened to see
    off_ref = truth(t_ref) - plan.position(t_ref)
    # (within a report step of it, and the jitter)
    assert np.linalg.norm(p1 - (plan.position(t_query) + off_ref)) <= (0.02 + jitter_s) * 0.35 + 1e-9
    # the reference instant not yet reported: the newest report, counted
    (p3, _, _), s3 = predict(max(t_ref - 0.3, 0.0), horizon_s)
    assert s3.position.fell_back == 1
    newest = s3.view.history[-1]
    off_new = frame.to_model(newest[1][:3]) - plan.position(newest[0] - t0)
    assert np.allclose(p3, plan.position(t_query) + off_new, atol=1e-12)
    # no horizon: the newest report's offset, as before
    (p4, _, _), s4 = predict(last, None)
    newest = s4.view.history[-1]
    off_new = frame.to_model(newest[1][:3]) - plan.position(newest[0] - t0)
    assert np.allclose(p4, plan.position(t_query) + off_new, atol=1e-12)


@given(st.floats(0.1, 1.5), st.floats(0.0, 0.25), st.floats(0.0, 0.003), st.integers(0, 2**16))
def test_vehicle_clock_track_takes_the_receipt_latency_out(speed, stall_s, base_s, seed):
    """A vehicle flying at constant speed reports at 50 Hz; the bridge receives each report after a
    latency (a base of up to 3 ms, jitter, and a stall of up to 0.25 s for a burst of reports, as a
    starved receive thread has). On the receipt clock the track lags by that latency (up to
    speed x stall); on the vehicle's clock (time_boot_ms mapped by the least delay) it is where the
    vehicle was, to within the least delay x speed; the receipt delays are reported."""
    from ebca.mavlink_bridge.mission_outputs import _receipt_delay_ms, _track_of, vehicle_clock_track

    rng = np.random.default_rng(seed)
    frame, t0 = LocalFrame((0.5, 0.0, 0.0)), 50.0
    link = _FakeLink(t0 + 2.0)
    u = np.array([speed, 0.0, 0.0])
    delays = base_s + rng.uniform(0.0, 0.002, 101)
    delays[40:50] += stall_s * np.linspace(1.0, 0.1, 10)  # a burst received late
    for k in range(101):
        t = 0.02 * k
        link.view.history.append((t0 + t + float(delays[k]), (*frame.to_local(u * t), *enu_to_ned(u))))
        link.view.boot_ms.append(int(round(1000 * (7.0 + t))))
    ts = np.linspace(0.1, 1.9, 181)
    truth = u[None, :] * ts[:, None]
    vc = vehicle_clock_track(link, frame, t0)
    rx = _track_of(link, frame, t0)
    err_vc = float(np.max(np.linalg.norm(vc.position(ts) - truth, axis=1)))
    err_rx = float(np.max(np.linalg.norm(rx.position(ts) - truth, axis=1)))
    assert err_vc <= speed * (float(delays.min()) + 1e-3) + 1e-9  # the least delay, and ms rounding
    if stall_s >= 0.02:  # the stall shows on the receipt clock (reports stamped late, out of order)
        assert err_rx >= 0.3 * speed * stall_s
    rd = _receipt_delay_ms(link)
    assert rd["max"] == pytest.approx((delays.max() - delays.min()) * 1e3, abs=1.0)
    assert err_rx <= err_vc + speed * rd["max"] * 1e-3 + speed * 1e-3 + 1e-9


def _recorded_hover(path, spec: str = "paper-1", horizon_s: float = 1.0,
                    reports_s: float | None = None) -> None:
    """A .tlog as the bridge writes it (annotations, then LOCAL_POSITION_NED at 50 Hz) of a
    vehicle holding the spec's follower start: enough for replay-tlog, no flight needed."""
    from ebca.mavlink_bridge.tlog import TlogWriter
    from ebca.model.spec import load_spec
    from ebca.spec import SCENARIOS

    start = np.asarray(load_spec(SCENARIOS / f"{spec}.toml").follower_start_m, float)
    rec = TlogWriter(path)
    veh = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    t0 = 1.7e9
    for note in (f"spec={spec}", "ofs=" + ",".join(f"{x:.6f}" for x in start), "method=earlier",
                 f"horizon={horizon_s!r}", "t0=1"):
        rec.annotate(note, 1, t0)
    for k in range(int((horizon_s if reports_s is None else reports_s) * 50) + 5):
        msg = mavlink.MAVLink_local_position_ned_message(k * 20, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        rec.write(msg.pack(veh), t0 + k * 0.02)
    rec.close()


def _wall_time_row(text: str) -> float:
    import re

    m = re.search(r"wall time\s*\S\s*([0-9.]+) s", text)
    assert m, text
    return float(m.group(1))


def test_replay_tlog_checks_out_first_clears_a_reused_folder_and_times_itself(tmp_path, capsys):
    """replay-tlog wrote into --out without the simulate rules: a file as --out gave
    `out/afile: File exists` after the replay, a reused folder was cleared silently, and the
    table said `wall time 0.000 s` (a constant)."""
    from ebca.cli import main

    tlog = tmp_path / "hover.tlog"
    _recorded_hover(tlog)
    afile = tmp_path / "afile"
    afile.write_text("mine")
    assert main(["replay-tlog", str(tlog), "--out", str(afile), "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert f"--out {afile}: is a file; expected a folder" in err and afile.read_text() == "mine"
    out = tmp_path / "out"
    out.mkdir()
    (out / "channel.png").write_bytes(b"old")
    (out / "notes.txt").write_text("kept")
    assert main(["replay-tlog", str(tlog), "--out", str(out), "--no-plots"]) == 0
    cap = capsys.readouterr()
    assert "removed channel.png" in cap.err and not (out / "channel.png").exists()
    assert (out / "notes.txt").read_text() == "kept" and (out / "summary.json").is_file()
    assert _wall_time_row(cap.out) > 0.0


def test_stream_says_what_it_clears_before_the_flight_and_times_the_mission(tmp_path, capsys):
    """`ebca stream` printed `wall time 0.000 s` (a constant) under a flight of many seconds, and
    cleared a reused --out silently after it; the recording may go into the --out it creates."""
    from ebca.mavlink_bridge.sitl import SitlConfig, SitlVehicle

    from ebca.cli import main

    api = _free_udp_port()
    v = SitlVehicle(SitlConfig("px4", api_port=api, listen_port=_free_udp_port(), heartbeat_hz=4.0,
                               dynamics="point_mass")).start()
    out = tmp_path / "out"
    try:
        assert main(["stream", "paper-1", "--connect", f"udpin:127.0.0.1:{api}", "--out", str(out),
                     "--tlog", str(out / "run.tlog"), "--horizon-s", "0.5", "--no-plots", "--quiet",
                     "--no-realtime"]) == 0
        first = capsys.readouterr()
        assert (out / "run.tlog").stat().st_size > 0 and "removed" not in first.err
        wall = _wall_time_row(first.out)
        assert wall >= 0.5  # (the mission alone flies 0.5 s of wall clock)
        (out / "channel.png").write_bytes(b"an earlier run's")
        assert main(["stream", "paper-1", "--connect", f"udpin:127.0.0.1:{api}", "--out", str(out),
                     "--horizon-s", "0.5", "--no-plots", "--quiet", "--no-realtime"]) == 0
        again = capsys.readouterr()
        assert "removed" in again.err and "channel.png" in again.err and not (out / "channel.png").exists()
        assert (out / "run.tlog").is_file()  # (not a file ebca owns: kept)
    finally:
        v.stop()


@given(modes=st.lists(st.tuples(st.floats(0.0, 10.0), st.sampled_from(["nominal", "evasive", "emergency"])),
                      min_size=1, max_size=6),
       events=st.lists(st.tuples(st.floats(0.0, 10.0), st.sampled_from(["e0", "e1", "e2", "rejoin"])),
                       max_size=6),
       t=st.floats(-1.0, 10.0), ahead_s=st.floats(0.0, 3.0))
def test_the_live_line_shows_the_flight_now_not_the_planners_lookahead(modes, events, t, ahead_s):
    """The live line's follower location and event are those in force at the wall clock's model
    time t; the planner's progress (up to --lookahead-s ahead) is shown as `planned to`."""
    from types import SimpleNamespace

    from ebca.mavlink_bridge.mission import _live_line
    from ebca.mavlink_bridge.px4 import MAIN_OFFBOARD, PX4, px4_custom_mode

    history = [(0.0, "nominal")] + sorted(modes)
    evs = [{"t": te, "kind": k} for te, k in sorted(events)]
    world = SimpleNamespace(follower=SimpleNamespace(mode_history=history), events=evs,
                            leader=SimpleNamespace(motion=SimpleNamespace(position=lambda _t: np.zeros(3))))
    planner = SimpleNamespace(sim=SimpleNamespace(world=world, loc={"follower": history[-1][1]}),
                              done_model_s=max(t, 0.0) + ahead_s)
    view = SimpleNamespace(custom_mode=px4_custom_mode(MAIN_OFFBOARD), armed=True,
                           position_ned_m=np.zeros(3))
    stream = SimpleNamespace(_last=(np.zeros(3),), frame=LocalFrame((0.0, 0.0, 0.0)))
    line = _live_line(None, SimpleNamespace(view=view), PX4, stream, planner, t)
    in_force = [m for tm, m in history if tm <= t] or [history[0][1]]
    assert f"follower={in_force[-1]} " in line
    shown = [e for e in evs if e["t"] <= t]
    assert (f"event={shown[-1]['kind']}@{shown[-1]['t']:.2f}" if shown else "event=- ") in line
    assert f"planned to {max(t, 0.0) + ahead_s:.2f}s" in line


def test_a_recording_that_ends_early_is_judged_only_where_the_vehicle_was_seen(tmp_path, capsys):
    """A vehicle lost at 3 s of a 10 s mission was judged over all 10 s with its last report held:
    `s(t) < s_bar from 4.414 s`, min s 0.096 m, a 4.7 m tracking error, all past the last report.
    The flown run (stream and replay-tlog alike) is judged over [0, last report] only."""
    import json

    from ebca.cli import main

    tlog = tmp_path / "lost.tlog"
    _recorded_hover(tlog, horizon_s=6.0, reports_s=1.0)  # reports for 1.08 s of a 6 s mission
    out = tmp_path / "out"
    assert main(["replay-tlog", str(tlog), "--out", str(out), "--no-plots"]) == 0
    text = capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    assert summary["horizon_s"] == pytest.approx(1.08, abs=1e-6)
    assert all(ev["t"] <= 1.08 + 1e-9 for ev in json.loads((out / "events.json").read_text()))
    last_t = float((out / "trace.csv").read_text().splitlines()[-1].split(",")[0])
    assert last_t <= 1.08 + 1e-9
    assert "judged over the recorded 0-1.08 s of the 6 s horizon" in text
    # a recording that covers its horizon is judged over all of it
    full = tmp_path / "full.tlog"
    _recorded_hover(full, horizon_s=1.0)
    assert main(["replay-tlog", str(full), "--out", str(tmp_path / "o2"), "--no-plots"]) == 0
    assert "judged over" not in capsys.readouterr().out
    assert json.loads((tmp_path / "o2" / "summary.json").read_text())["horizon_s"] == 1.0


def test_a_streams_own_tlog_feeds_estimate(tmp_path, capsys):
    """`ebca stream --tlog` against the built-in PX4 vehicle, then `ebca estimate` on that
    recording (h9's walkthrough: it exited 2, "found 'none found'"): the stream's TIMESYNC
    requests and the vehicle's answers are round trips (its link delays what it sends by
    20 ms: every round trip at least that). Session 13: the vehicle's own TIMESYNC requests
    (PX4's, 1 Hz) are answered by the bridge (in the recording: tc1 != 0 from component 191, ts1
    the vehicle's) and make no rows; the link measured runs from the onboard computer to its own
    autopilot, so the distance is 0 m (delay-only), said as a warning, not LOCAL_POSITION_NED's."""
    from ebca.mavlink_bridge.sitl import SitlConfig, SitlVehicle
    from ebca.mavlink_bridge.transport import Faults

    from ebca.cli import main

    api = _free_udp_port()
    v = SitlVehicle(SitlConfig("px4", api_port=api, listen_port=_free_udp_port(), heartbeat_hz=4.0,
                               dynamics="point_mass", faults=Faults(delay_s=0.02))).start()
    out, tlog = tmp_path / "out", tmp_path / "run.tlog"
    try:
        assert main(["stream", "paper-1", "--connect", f"udpin:127.0.0.1:{api}", "--out", str(out),
                     "--tlog", str(tlog), "--horizon-s", "2", "--no-plots", "--quiet", "--no-realtime"]) == 0
    finally:
        v.stop()
    capsys.readouterr()
    est = tmp_path / "est.csv"
    assert main(["estimate", str(tlog), "--out", str(est)]) == 0
    said = capsys.readouterr().out
    assert "TIMESYNC round trips" in said and "delay model: distance" in said
    assert "warning (" in said and "onboard computer" in said
    from ebca.mavlink_bridge.mav import mavutil

    log, asked, answers = mavutil.mavlink_connection(str(tlog)), set(), []
    while (m := log.recv_match(type="TIMESYNC")) is not None:
        if m.get_srcComponent() == 1 and m.tc1 == 0:
            asked.add(m.ts1)  # the vehicle's request
        elif m.get_srcComponent() == 191 and m.tc1 != 0:
            answers.append(m.ts1)  # the bridge's answer
    log.close()
    assert len(asked) >= 1 and answers and set(answers) <= asked
    rows = list(csv.DictReader(est.open()))
    assert len(rows) >= 4 and all(r["delivered"] == "1" and r["rejected_reason"] == "" for r in rows)
    assert all(0.02 <= float(r["rtt_s"]) < 0.5 for r in rows)  # loopback plus the 20 ms
    assert all(float(r["distance_m"]) == 0.0 for r in rows)
    tau = [float(r["tau_max_s"]) for r in rows]
    assert math.isfinite(tau[-1]) and tau[-1] > 0.0


# ------------------------------------------------------------------ the flown run's path judgement

_PATH_RUNS: dict[str, object] = {}


def _simulated(name: str):
    """paper-3 over 4 s (its e1 detour leaves the nominal at ~1.2 s) and the same with the leader
    far away (the plan never leaves the nominal), each simulated once."""
    if name not in _PATH_RUNS:
        import tomllib

        from ebca.model.simulator import simulate
        from ebca.model.spec import parse_spec
        from ebca.spec import SCENARIOS

        data = tomllib.loads((SCENARIOS / "paper-3.toml").read_text())
        data["scenario"]["horizon_s"] = 4.0
        if name == "far":
            data["leader"]["start_m"] = [40.0, -40.0, 1.0]
            data["leader"].pop("actual")
            data["network"].pop("losses")
        spec = parse_spec(data, name)
        _PATH_RUNS[name] = simulate(spec)
    return _PATH_RUNS[name]


@pytest.mark.parametrize("name", ["paper-3", "far"])
@given(offset=st.tuples(*[st.floats(-0.2, 0.2)] * 3).filter(lambda c: 0.06 <= np.linalg.norm(c) <= 0.3),
       lag_s=st.floats(0.0, 0.1))
def test_a_flown_tracking_error_is_not_read_as_leaving_the_path(name, offset, lag_s):
    """A vehicle that flies its commanded plan some centimetres off (a constant offset above the
    0.05 m on-path tolerance, and a lag) leaves and rejoins its path exactly when the plan does;
    the error is reported beside it, as tracking_error_m. Before, a flown run read "left its
    path at 0.00 s" (the vehicle's own deviation from the nominal)."""
    import dataclasses

    from ebca.mavlink_bridge.flown import FlownVehicle
    from ebca.model.outputs import summarize

    from ebca.cli import _back_on_path

    run = _simulated(name)
    plan = run.world.follower.executed
    ts = np.arange(-0.2, run.spec.horizon_s + 0.2, 0.02)  # reports at 50 Hz
    track = FlownTrack(ts, plan.position(np.maximum(ts - lag_s, 0.0)) + np.asarray(offset),
                       plan.velocity(np.maximum(ts - lag_s, 0.0)))
    flown = dataclasses.replace(run, vehicle=FlownVehicle(track))
    simulated, s = summarize(run), summarize(flown)
    # the vehicle is off its nominal from t = 0: the old rule read "left at 0.00 s"
    assert np.linalg.norm(track.position(0.0) - run.world.follower.nominal.position(0.0)) > 0.05
    assert (s["left_path_s"], s["returned_to_path_s"]) == (simulated["left_path_s"],
                                                           simulated["returned_to_path_s"])
    if name == "far":
        assert s["left_path_s"] is None and _back_on_path(s.data) == "never left"
    else:  # the e1 detour (its plan decided at 0.24 s) leaves the nominal, not t = 0
        assert s["e1_times_s"][0] < s["left_path_s"] < 2.0
    assert simulated["tracking_error_m"] == {"max": 0.0, "p95": 0.0}  # the point mass: exact
    assert np.linalg.norm(offset) - 1e-9 <= s["tracking_error_m"]["max"]
    assert s["tracking_error_m"]["p95"] <= s["tracking_error_m"]["max"]


def _lagging_leader_run(lag_s: float):
    """Paper 3 with the leader as a vehicle (realtime.VehicleLeader) that flies the spec's leader
    lag_s behind (50 Hz reports), and the largest deviation |p_s - w_L(t_s)| its data showed."""
    from ebca.mavlink_bridge.realtime import VehicleLeader
    from ebca.model import rules
    from ebca.model.leader import leader_from_spec
    from ebca.model.outputs import summarize
    from ebca.model.simulator import Simulator
    from ebca.model.spec import load_spec
    from ebca.spec import SCENARIOS

    spec = load_spec(SCENARIOS / "paper-3.toml")
    motion = leader_from_spec(spec)
    ts = np.arange(-0.2, spec.horizon_s + 0.2, 0.02)
    tl = np.maximum(ts - lag_s, 0.0)
    vel = (motion.positions(tl + 1e-4) - motion.positions(tl)) / 1e-4
    track = FlownTrack(ts, motion.positions(tl), vel)
    devs: list[float] = []
    on_track = rules.on_track
    rules.on_track = lambda d, tol: devs.append(d) or on_track(d, tol)
    try:
        leader = VehicleLeader(motion, track.position, track.velocity, vectorized=True)
        run = Simulator(spec, leader_factory=lambda fpos: leader).run()
    finally:
        rules.on_track = on_track
    return spec, summarize(run), max(devs)


@settings(max_examples=6, deadline=None)
@given(st.floats(0.0, 0.25))
@example(0.06).via("the flown margin: 0.036 m")
@example(0.083).via("0.0498 m")
@example(0.084).via("0.0504 m")
def test_the_flown_sequence_turns_on_the_on_track_tolerance_and_stays_safe_either_side(lag_s):
    """The knife edge of a flown paper-3 run (its 3.711 s receipt read 0.037-0.039 m against the
    0.05 m tolerance): with the leader vehicle lagging its path, the event sequence is the
    simulated one while its data stay within the tolerance and changes where they leave it
    (more e1s, an e2 at ~4.9 s at 0.09 m): so the flown tests assert what holds either side,
    which is checked here: safety, the leader inside the set, the paper's e2 between two e1s."""
    spec, s, dev = _lagging_leader_run(lag_s)
    if "ref" not in _PATH_RUNS:
        _PATH_RUNS["ref"] = _lagging_leader_run(0.0)[1]
    ref = _PATH_RUNS["ref"]
    assert s["collision_free"] and s["min_separation_m"] > spec.s_bar_m + 0.5
    assert s["leader_outside_set_m"] <= 1e-9
    assert 1.9 < s["e2_times_s"][0] < 2.1 and s["e1_times_s"][0] < s["e2_times_s"][0] < s["e1_times_s"][1]
    assert s["reached_destination"] and s["returned_to_path_s"] is not None
    assert dev == pytest.approx(0.6 * lag_s, abs=2e-3)  # (the leader flies at 0.6 m/s)
    if dev <= spec.deviation_tolerance_m:
        assert s["event_counts"] == ref["event_counts"]
        times = s["e1_times_s"] + s["e2_times_s"]
        assert np.allclose(times, ref["e1_times_s"] + ref["e2_times_s"], atol=0.02)
    else:
        assert s["event_counts"]["e1"] > ref["event_counts"]["e1"]
