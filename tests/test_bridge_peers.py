"""The bridge against the documented autopilot rules and independent MAVLink peers.

Three kinds of test: the built-in vehicle's PX4 and ArduPilot rules on a synthetic clock
(no sockets: every claim of autopilot-facts.md checked over many generated cases), the
bridge's own fail-safes with injected faults, and MAVSDK's C++ MAVLink stack (libmav) as
an independent peer on loopback UDP, every wait bounded.
"""

from __future__ import annotations

import json
import math
import socket
import threading
import time

import numpy as np
import pytest
from ebca.mavlink_bridge.ardupilot import ARDUPILOT, GUID_TIMEOUT_S, GUIDED, ArduPilotBehaviour
from ebca.mavlink_bridge.frames import LocalFrame, enu_to_ned, enu_yaw_to_ned, ned_to_enu, ned_yaw_to_enu
from ebca.mavlink_bridge.link import LinkError, VehicleView
from ebca.mavlink_bridge.mav import mavlink
from ebca.mavlink_bridge.px4 import (
    COM_OF_LOSS_T_S,
    MAIN_AUTO,
    MAIN_OFFBOARD,
    PX4,
    SUB_LOITER,
    Px4Behaviour,
    px4_custom_mode,
    px4_mode_name,
)
from ebca.mavlink_bridge.setpoint import (
    ACC_BITS,
    MASK_POS_VEL_ACC,
    POS_BITS,
    PX4_FRAMES,
    VEL_BITS,
    YAW,
    Setpoint,
    from_message,
    send_setpoint,
)
from ebca.mavlink_bridge.stream import SetpointStream
from hypothesis import assume, given, settings
from hypothesis import strategies as st

finite = st.floats(-1e4, 1e4, allow_nan=False)
vec = st.tuples(finite, finite, finite)
ACCEPTED, DENIED = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED


class _Buf:
    def __init__(self) -> None:
        self.data = b""

    def write(self, b: bytes) -> None:
        self.data += b


class _State:
    """What the autopilot rules read of the vehicle's state."""

    def __init__(self, p=(0.0, 0.0, -2.0), on_ground=False) -> None:
        self.position_ned_m, self.on_ground = np.asarray(p, float), on_ground


def _sp_msg(mask=MASK_POS_VEL_ACC, frame=1, p=(1.0, 2.0, -3.0), v=(0.5, -0.5, 0.1), a=(0.2, 0.1, 0.0)):
    return mavlink.MAVLink_set_position_target_local_ned_message(0, 1, 1, frame, mask, *p, *v, *a, 0.0, 0.0)


# --------------------------------------------------------------------------- ports and identities

@given(st.integers(0, 50))
def test_documented_ports_and_urls(i):
    from ebca.mavlink_bridge.sitl import ardupilot_port, px4_ports

    assert px4_ports(i) == (14540 + i, 14580 + i)  # sends to 14540 + i, listens on 14580 + i
    assert PX4.default_url(i) == f"udpin:127.0.0.1:{14540 + i}"
    assert ardupilot_port(i) == 5760 + 10 * i and ARDUPILOT.default_url(i) == f"tcp:127.0.0.1:{5760 + 10 * i}"


@given(st.integers(0, 255), st.integers(0, 255), st.integers(0, 0xFFFF))
def test_px4_custom_mode_bits(main, sub, low):
    """Main mode in bits 16-23, sub mode in 24-31; only the main mode says OFFBOARD."""
    mode = px4_custom_mode(main, sub) | low  # the low 16 bits are reserved: never read
    assert (mode >> 16) & 0xFF == main and (mode >> 24) & 0xFF == sub
    assert PX4.in_control(mode) == (main == MAIN_OFFBOARD)
    if main == MAIN_AUTO and sub in (3, 5, 6):
        assert px4_mode_name(mode) == {3: "AUTO.LOITER", 5: "AUTO.RTL", 6: "AUTO.LAND"}[sub]


# --------------------------------------------------------------------------- PX4's offboard rules

def _stream(rules: Px4Behaviour, t_from: float, t_to: float, period_s: float) -> float:
    """Setpoints from t_from every period_s up to t_to; the time of the last one."""
    t = t_from
    last = t
    while t <= t_to + 1e-12:
        rules.on_setpoint(t, _sp_msg())
        last, t = t, t + period_s
    return last


@given(st.floats(0.5, 40.0), st.floats(0.0, 3.0), st.floats(0.0, 0.2))
def test_px4_offboard_needs_a_2hz_stream_for_1s_before_the_switch(rate_hz, duration_s, after_s):
    """DO_SET_MODE(OFFBOARD) is accepted only after >= 1 s of setpoints at >= 2 Hz (no gap > 0.5 s)
    and while they still come; arming in OFFBOARD needs the stream live too."""
    period = 1.0 / rate_hz
    assume(abs(period - 0.5) > 1e-6)
    r, s = Px4Behaviour(), _State(on_ground=True)
    last = _stream(r, 0.0, duration_s, period)
    t_cmd = last + min(after_s, 0.45 * period)  # before the next setpoint is due
    assume(abs(t_cmd - 1.0) > 1e-6)
    res = r.on_command(t_cmd, mavlink.MAV_CMD_DO_SET_MODE, [1, MAIN_OFFBOARD, 0, 0, 0, 0, 0], s)
    assert (res == ACCEPTED) == (period < 0.5 and t_cmd >= 1.0), (period, t_cmd)
    assert (r.mode == "OFFBOARD") == (res == ACCEPTED)
    if res == ACCEPTED:
        arm = [1, 0, 0, 0, 0, 0, 0]
        assert r.on_command(last + 0.6, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, arm, s) == DENIED  # stream gone
        assert not r.armed
        last = _stream(r, last + 0.7, last + 0.8, 0.05)
        assert r.on_command(last, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, arm, s) == ACCEPTED and r.armed


@given(st.floats(0.0, 2.0), st.floats(0.01, 0.3))
def test_px4_offboard_loss_after_com_of_loss_t_and_return(gap_s, resume_after_s):
    """OFFBOARD holds while the gap is <= COM_OF_LOSS_T (1 s); beyond it PX4 goes to its failsafe
    (AUTO.RTL in the SIH default); a resumed stream brings OFFBOARD back."""
    r, s = Px4Behaviour(), _State((5.0, 5.0, -2.0))
    last = _stream(r, 0.0, 1.2, 0.02)
    assert r.on_command(last, mavlink.MAV_CMD_DO_SET_MODE, [1, MAIN_OFFBOARD, 0, 0, 0, 0, 0], s) == ACCEPTED
    assert r.on_command(last, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, [1, 0, 0, 0, 0, 0, 0], s) == ACCEPTED
    assume(abs(gap_s - COM_OF_LOSS_T_S) > 1e-6)
    r.tick(last + gap_s, s)
    lost = gap_s > COM_OF_LOSS_T_S
    assert r.mode == ("AUTO.RTL" if lost else "OFFBOARD")
    if lost:
        home = r.target(last + gap_s, s).position_ned_m  # RTL flies home at its height, not to the setpoint
        assert np.allclose(home, [0.0, 0.0, -2.0])
        t = last + gap_s + resume_after_s
        r.on_setpoint(t, _sp_msg())
        r.tick(t + 0.01, s)
        assert r.mode == "OFFBOARD"


@given(st.integers(0, 4095), st.sampled_from([0, 1, 7, 8, 9, 11, 21]))
def test_px4_drops_what_px4_drops(mask, frame):
    r = Px4Behaviour()
    r.on_setpoint(0.0, _sp_msg(mask, frame))
    ok = frame in (1, 8) and (mask & 0x1FF) != 0x1FF and not mask & 512
    assert (r.accepted, r.dropped) == ((1, 0) if ok else (0, 1))
    assert (r.setpoint is not None) == ok


# --------------------------------------------------------------------------- ArduPilot's guided rules

# (position used, velocity used, acceleration used) combinations ArduCopter 4.1+ takes
# (GCS_Mavlink.cpp: posvelaccel, velaccel, accel, position; a group is ignored if any of its bits is set)
_ARDUCOPTER_TAKES = {(1, 1, 1), (1, 1, 0), (0, 1, 1), (0, 1, 0), (0, 0, 1), (1, 0, 0)}


def _guided(home=(0.0, 0.0, -2.0)) -> tuple[ArduPilotBehaviour, _State]:
    r, s = ArduPilotBehaviour(), _State(home, on_ground=False)
    r.mode_num, r.armed, r.airborne = GUIDED, True, True
    return r, s


@given(st.integers(0, 4095), st.sampled_from([0, 1, 7, 8, 9, 11, 21]))
def test_ardupilot_type_masks_and_frames_as_arducopter(mask, frame):
    """A target GUIDED takes is tracked; anything else stops the copter (zero velocity), as
    mode_guided.init() does, instead of being silently dropped."""
    r, s = _guided()
    r.on_setpoint(0.0, _sp_msg(mask, frame), s)
    used = tuple(int(not mask & bits) for bits in (POS_BITS, VEL_BITS, ACC_BITS))
    ok = frame in (1, 7, 8, 9) and used in _ARDUCOPTER_TAKES
    assert (r.accepted, r.dropped) == ((1, 0) if ok else (0, 1)), (used, frame)
    t = r.target(0.01, s)
    if ok:
        assert (t.position_ned_m is not None) == bool(used[0])
        assert (t.velocity_ned_mps is not None) == bool(used[1])
    else:
        assert t.position_ned_m is None and np.allclose(t.velocity_ned_mps, 0.0)  # stop


@given(st.sampled_from(sorted(_ARDUCOPTER_TAKES)), st.floats(0.0, 100.0))
def test_ardupilot_guid_timeout_ends_velocity_and_acceleration_not_position(used, after_s):
    """GUID_TIMEOUT (3 s) zeroes velocity and acceleration targets; a position is kept for ever
    (posvelaccel_control_run): a stalled companion leaves the copter at the last position sent."""
    assume(abs(after_s - GUID_TIMEOUT_S) > 1e-6)
    mask = MASK_POS_VEL_ACC | sum(bits for u, bits in zip(used, (POS_BITS, VEL_BITS, ACC_BITS), strict=True)
                                  if not u)
    r, s = _guided()
    p, v, a = (1.0, 2.0, -3.0), (0.5, -0.5, 0.1), (0.2, 0.1, 0.0)
    r.on_setpoint(5.0, _sp_msg(mask, 1, p, v, a), s)
    t = r.target(5.0 + after_s, s)
    if used[0]:
        assert np.allclose(t.position_ned_m, p)
    else:
        assert t.position_ned_m is None
    if after_s < GUID_TIMEOUT_S:
        assert (t.velocity_ned_mps is not None) == bool(used[1])
        assert (t.accel_ned_mps2 is not None) == bool(used[2])
    else:
        assert t.accel_ned_mps2 is None
        assert (t.velocity_ned_mps is None) if used[0] else np.allclose(t.velocity_ned_mps, 0.0)


def test_ardupilot_ignores_targets_outside_guided_and_before_takeoff():
    r, s = ArduPilotBehaviour(), _State((0, 0, 0), on_ground=True)
    r.on_setpoint(0.0, _sp_msg(), s)
    assert r.ignored == 1 and r.setpoint is None
    takeoff, failed = [0, 0, 0, 0, 0, 0, 1.0], mavlink.MAV_RESULT_FAILED
    assert r.on_command(0.1, mavlink.MAV_CMD_NAV_TAKEOFF, takeoff, s) == failed  # not GUIDED
    assert r.on_command(0.2, mavlink.MAV_CMD_DO_SET_MODE, [1, GUIDED, 0, 0, 0, 0, 0], s) == ACCEPTED
    assert r.on_command(0.3, mavlink.MAV_CMD_NAV_TAKEOFF, takeoff, s) == failed  # disarmed
    assert r.on_command(0.4, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, [1, 0, 0, 0, 0, 0, 0], s) == ACCEPTED
    r.on_setpoint(0.5, _sp_msg(), s)
    assert r.ignored == 2  # armed in GUIDED, but before the takeoff
    assert r.on_command(0.6, mavlink.MAV_CMD_NAV_TAKEOFF, takeoff, s) == ACCEPTED
    r.on_setpoint(0.7, _sp_msg(), s)
    assert r.accepted == 1 and r.custom_mode == 4


class _OriginMsg:
    """What SET_GPS_GLOBAL_ORIGIN carries (degE7, degE7, mm)."""

    def __init__(self, lat_deg: float, lon_deg: float, alt_m: float) -> None:
        self.latitude, self.longitude = int(round(lat_deg * 1e7)), int(round(lon_deg * 1e7))
        self.altitude = int(round(alt_m * 1e3))


_lat, _lon = st.floats(-100.0, 100.0), st.floats(-200.0, 200.0)


@given(st.lists(st.tuples(_lat, _lon, st.floats(-500.0, 9000.0)), min_size=1, max_size=4))
def test_ardupilot_without_an_ekf_origin_needs_one_set_once(origins):
    """Without an EKF origin ArduCopter refuses what needs a position (GUIDED, LOITER, arming in
    them, the takeoff); a SET_GPS_GLOBAL_ORIGIN with a valid location (|lat| <= 90, |lon| <= 180)
    sets it, once: invalid ones are dropped silently and a later one does not move it."""
    r, s = ArduPilotBehaviour(origin=None), _State((0, 0, 0), on_ground=True)
    failed, guided = mavlink.MAV_RESULT_FAILED, [1, GUIDED, 0, 0, 0, 0, 0]
    for mode in (GUIDED, 5, 6, 17):  # GUIDED, LOITER, RTL, BRAKE
        assert r.on_command(0.0, mavlink.MAV_CMD_DO_SET_MODE, [1, mode, 0, 0, 0, 0, 0], s) == failed
    assert r.on_command(0.0, mavlink.MAV_CMD_DO_SET_MODE, [1, 0, 0, 0, 0, 0, 0], s) == ACCEPTED  # STABILIZE
    first = None
    for k, (lat, lon, alt) in enumerate(origins):
        msg = _OriginMsg(lat, lon, alt)
        valid = abs(msg.latitude) <= 900_000_000 and abs(msg.longitude) <= 1_800_000_000  # (on the wire)
        was = r.origin
        assert r.on_set_origin(float(k), msg) == (valid and was is None)
        if valid and first is None:
            first = (lat, lon, alt)
        if first is None:
            assert r.origin is None and r.on_command(0.0, mavlink.MAV_CMD_DO_SET_MODE, guided, s) == failed
    if first is None:
        return
    assert np.allclose(r.origin[:2], first[:2], atol=1e-7) and abs(r.origin[2] - first[2]) <= 5e-4  # E7, mm
    assert r.on_command(1.0, mavlink.MAV_CMD_DO_SET_MODE, guided, s) == ACCEPTED
    assert r.on_command(1.1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, [1, 0, 0, 0, 0, 0, 0], s) == ACCEPTED
    assert r.on_command(1.2, mavlink.MAV_CMD_NAV_TAKEOFF, [0, 0, 0, 0, 0, 0, 1.0], s) == ACCEPTED


# --------------------------------------------------------------------------- ENU model, NED wire

@given(vec, vec, vec, vec, st.floats(-math.pi, math.pi, exclude_max=True))
def test_enu_ned_round_trip_through_pymavlinks_encoder(p, v, a, offset, yaw_enu):
    """Model ENU -> the bridge's local NED packet -> bytes -> decoded -> model ENU: equal up to the
    wire's float32; the heading's NED yaw points the same way (north = ENU y, east = ENU x)."""
    frame = LocalFrame(offset)
    sp = Setpoint(tuple(frame.to_local(p)), tuple(enu_to_ned(v)), tuple(enu_to_ned(a)),
                  MASK_POS_VEL_ACC & ~YAW, mavlink.MAV_FRAME_LOCAL_NED, enu_yaw_to_ned(yaw_enu))
    buf = _Buf()
    send_setpoint(mavlink.MAVLink(buf, srcSystem=1, srcComponent=191), 1, 1, sp, 0)
    (msg,) = mavlink.MAVLink(None).parse_buffer(buf.data)
    back = from_message(msg)
    f32 = np.float32
    assert back.position_ned_m == tuple(float(f32(x)) for x in sp.position_ned_m)  # exactly the float32
    eps = float(np.finfo(np.float32).eps)
    scale = np.abs(np.asarray(p)) + np.abs(np.asarray(offset)) + 1e-30
    assert np.all(np.abs(frame.to_model(back.position_ned_m) - np.asarray(p)) <= 2 * eps * scale)
    assert np.allclose(ned_to_enu(back.velocity_ned_mps), v, rtol=2 * eps, atol=1e-37)
    assert np.allclose(ned_to_enu(back.accel_ned_mps2), a, rtol=2 * eps, atol=1e-37)
    d = (ned_yaw_to_enu(back.yaw_ned_rad) - yaw_enu + math.pi) % (2 * math.pi) - math.pi
    assert abs(d) < 1e-6
    heading_ned = enu_to_ned([math.cos(yaw_enu), math.sin(yaw_enu), 0.0])
    assert np.allclose(heading_ned[:2], [math.cos(sp.yaw_ned_rad), math.sin(sp.yaw_ned_rad)], atol=1e-9)


@given(vec, vec, vec)
def test_vehicle_reports_decode_to_the_model_frame(p_ned, v_ned, offset):
    """LOCAL_POSITION_NED as a vehicle encodes it -> the model's ENU (LocalFrame.to_model, as the
    link and the planner read it)."""
    buf = _Buf()
    mavlink.MAVLink(buf, srcSystem=1, srcComponent=1).local_position_ned_send(123, *p_ned, *v_ned)
    (msg,) = mavlink.MAVLink(None).parse_buffer(buf.data)
    frame = LocalFrame(offset)
    got = frame.to_model([msg.x, msg.y, msg.z])
    want = np.array([p_ned[1], p_ned[0], -p_ned[2]]) + np.asarray(offset)
    eps = float(np.finfo(np.float32).eps)
    assert np.all(np.abs(got - want) <= 2 * eps * (np.abs(p_ned)[[1, 0, 2]] + np.abs(offset)) + 1e-30)
    assert np.allclose(ned_to_enu([msg.vx, msg.vy, msg.vz]), np.array(v_ned)[[1, 0, 2]] * [1, 1, -1],
                       rtol=2 * eps, atol=1e-37)


# --------------------------------------------------------------------------- COMMAND_ACK handling

class _AckLink:
    """The part of Link that enter() uses: command -> the given COMMAND_ACK result, wait -> the view."""

    def __init__(self, results: dict[int, int], view: VehicleView) -> None:
        self.results, self.view, self.sent = results, view, []

    def command(self, cmd, *p, timeout_s=2.0, retries=3):
        self.sent.append(cmd)
        return self.results[cmd]

    def wait(self, predicate, timeout_s, what):
        if not predicate(self.view):
            raise LinkError(f"timed out after {timeout_s:.1f} s waiting for {what}")


class _Streaming:
    def streaming_for_s(self) -> float:
        return 5.0


@pytest.mark.parametrize("rules,mode_result,arm_result,shown,expect", [
    (PX4, DENIED, ACCEPTED, None, "OFFBOARD refused by the autopilot (COMMAND_ACK DENIED)"),
    (PX4, mavlink.MAV_RESULT_UNSUPPORTED, ACCEPTED, None, "COMMAND_ACK UNSUPPORTED"),
    (PX4, ACCEPTED, ACCEPTED, px4_custom_mode(MAIN_AUTO, SUB_LOITER), "HEARTBEAT reporting OFFBOARD"),
    (PX4, ACCEPTED, DENIED, px4_custom_mode(MAIN_OFFBOARD), "arming refused"),
    (ARDUPILOT, ACCEPTED, ACCEPTED, 5, "HEARTBEAT reporting GUIDED"),
    (ARDUPILOT, ACCEPTED, mavlink.MAV_RESULT_FAILED, GUIDED, "arming refused"),
])
def test_entry_stops_at_a_refusal_and_trusts_only_the_heartbeat(rules, mode_result, arm_result, shown,
                                                                 expect):
    """A refusing COMMAND_ACK ends the entry at once, naming the result; an ACCEPTED one is not
    proof: the HEARTBEAT must show the mode (autopilot-facts.md)."""
    view = VehicleView(system_id=1, custom_mode=shown if shown is not None else 0, base_mode=0)
    link = _AckLink({mavlink.MAV_CMD_DO_SET_MODE: mode_result,
                     mavlink.MAV_CMD_COMPONENT_ARM_DISARM: arm_result, mavlink.MAV_CMD_NAV_TAKEOFF: ACCEPTED},
                    view)
    said: list[str] = []
    with pytest.raises(LinkError, match=expect.replace("(", r"\(").replace(")", r"\)")):
        rules.enter(link, _Streaming(), said.append, 1.0)
    if mode_result != ACCEPTED:
        assert link.sent == [mavlink.MAV_CMD_DO_SET_MODE]  # no arming after a refused mode


def test_only_acks_addressed_to_the_bridge_answer_its_commands():
    """Through a router the link also sees the vehicle's COMMAND_ACKs to a ground station: an ACK
    whose MAVLink 2 target is another system or component is not the answer to the bridge's own
    command; one addressed to the bridge (or to nobody, MAVLink 1) is."""
    from ebca.mavlink_bridge.link import Link

    link = Link(f"udpin:127.0.0.1:{_free_udp_port()}", 1)
    try:
        link.view.heartbeat_s = 0.0  # identified: system 1, component 1
        cmd = mavlink.MAV_CMD_DO_SET_MODE

        def ack(result: int, target_system: int, target_component: int):
            buf = _Buf()
            vehicle = mavlink.MAVLink(buf, srcSystem=1, srcComponent=1)
            vehicle.command_ack_send(cmd, result, 0, 0, target_system, target_component)
            (back,) = mavlink.MAVLink(None).parse_buffer(buf.data)
            return back

        link._take(ack(DENIED, 255, 190))  # to a ground station
        link._take(ack(DENIED, 1, 100))  # to another component of this system
        assert cmd not in link.view.acks and link.acks_for_others == 2
        link._take(ack(ACCEPTED, 1, 191))
        assert link.view.acks[cmd][0] == ACCEPTED
        link._take(ack(DENIED, 0, 0))  # no target named
        assert link.view.acks[cmd][0] == DENIED and link.acks_for_others == 2
    finally:
        link.close()


# --------------------------------------------------------------------------- the stream's fail-safes

class _SinkLink:
    """The part of Link the stream uses; what it sends is decoded back."""

    def __init__(self) -> None:
        self.view = VehicleView(system_id=1)
        self.view.position_ned_m = np.zeros(3)
        self.buf = _Buf()
        self.mav = mavlink.MAVLink(self.buf, srcSystem=1, srcComponent=191)
        self.fail: BaseException | None = None

    def send(self, fn, *args) -> None:
        if self.fail is not None:
            raise self.fail
        fn(*args)

    def packets(self, kind: str):
        return [m for m in mavlink.MAVLink(None).parse_buffer(self.buf.data) or [] if m.get_type() == kind]


def _clocked_stream(a_max: float) -> tuple[SetpointStream, _SinkLink, list, list[str]]:
    link, now, said = _SinkLink(), [0.0], []
    stream = SetpointStream(link, PX4_FRAMES, LocalFrame((1.0, -2.0, 0.0)), 50.0, a_max, clock=lambda: now[0],
                            say=said.append, realtime=False)
    stream.model_time = lambda t: t
    stream.sending.set()
    return stream, link, now, said


@settings(max_examples=15, deadline=None)
@given(st.sampled_from(["source", "monitor"]), st.integers(1, 40), vec, st.floats(0.0, 2.0),
       st.floats(4.0, 20.0))
def test_a_failing_planner_holds_brakes_within_a_max_and_says_so(what, fail_tick, direction, speed, a_max):
    """The setpoint source (the planner's plan) or the monitor raises at some tick: the stream
    latches the hold from the last setpoint sent, brakes to rest within a_F,max, keeps sending,
    and says why; nothing raises out of the loop."""
    u = np.asarray(direction, float)
    u = u / max(float(np.linalg.norm(u)), 1e-9) * speed
    stream, link, now, said = _clocked_stream(a_max)
    calls = [0]

    def source(t):
        calls[0] += 1
        if what == "source" and calls[0] > fail_tick:
            raise RuntimeError("injected planner failure")
        return np.array([0.0, 0.0, 2.0]) + u * t, u.copy(), np.zeros(3)

    class _Monitor:
        def check(self, t, p, v, a):
            if calls[0] > fail_tick:
                raise ValueError("injected monitor failure")
            from ebca.mavlink_bridge.monitor import Verdict

            return Verdict(True, (), None)

    stream.source = source
    stream.monitor = _Monitor() if what == "monitor" else None
    for k in range(1, fail_tick + 61):  # the brake lasts <= 2 m/s x 1.875 / 4 m/s^2 < 1 s: 50 ticks
        now[0] = 0.02 * k
        stream._tick(now[0], now[0])
    reason = stream.stats.hold["reason"]
    assert stream.held and "failed: " in reason and "injected" in reason
    assert any(m.startswith("HOLD: the setpoint source failed") for m in said)
    log = [r for r in stream.stats.log if "p" in r]
    assert len(log) == fail_tick + 60  # a setpoint every tick, before and after the failure
    held = [r for r in log if r["held"]]
    assert len(held) == 60 and not any(r["held"] for r in log[:fail_tick])
    last = log[fail_tick - 1]
    p_h, v_h = np.array([r["p"] for r in held]), np.array([r["v"] for r in held])
    assert np.linalg.norm(p_h[0] - last["p"]) <= speed * 0.02 + 1e-9  # continuous from the last sent
    dv = np.linalg.norm(np.diff(v_h, axis=0), axis=1) / 0.02
    assert np.all(dv <= a_max * (1 + 1e-6) + 1e-9)  # braking within a_F,max
    assert np.all(np.diff(np.linalg.norm(v_h, axis=1)) <= 1e-9) and np.linalg.norm(v_h[-1]) < 1e-9  # at rest
    sent = link.packets("SET_POSITION_TARGET_LOCAL_NED")
    assert len(sent) == len(log)
    assert np.allclose([sent[-1].vx, sent[-1].vy, sent[-1].vz], 0.0)


def test_a_failing_send_is_counted_and_the_stream_goes_on():
    stream, link, now, _ = _clocked_stream(10.0)
    stream.source = lambda t: (np.zeros(3), np.zeros(3), np.zeros(3))
    for k in range(1, 31):
        now[0] = 0.02 * k
        link.fail = OSError("network is unreachable") if 10 <= k < 20 else None
        stream._tick(now[0], now[0])
    assert stream.stats.send_errors == 10 and len(stream.stats.sent_s) == 20
    assert len(link.packets("SET_POSITION_TARGET_LOCAL_NED")) == 20


def test_a_hold_before_anything_is_known_sends_nothing():
    """A hold with no setpoint sent yet and no reported position must not invent a point (the
    local origin is the home, on the ground): nothing is sent, and the stream says so."""
    stream, link, now, said = _clocked_stream(10.0)
    link.view.position_ned_m = None
    for k in range(1, 6):
        now[0] = 0.02 * k
        stream._tick(now[0], now[0])  # no source: the hold
    assert stream.held and stream.stats.hold["reason"] == "no setpoint source"
    assert link.packets("SET_POSITION_TARGET_LOCAL_NED") == [] and stream.stats.not_sent_invalid == 5
    assert any("position is not known: nothing is sent" in m for m in said)
    stream2, link2, now2, _ = _clocked_stream(10.0)  # a reported position: held there
    link2.view.position_ned_m = np.array([1.0, 2.0, -3.0])
    now2[0] = 0.02
    stream2._tick(0.02, 0.02)
    (sp,) = link2.packets("SET_POSITION_TARGET_LOCAL_NED")
    assert np.allclose([sp.x, sp.y, sp.z], [1.0, 2.0, -3.0]) and np.allclose([sp.vx, sp.vy, sp.vz], 0.0)


def test_the_stream_thread_survives_a_failing_planner_and_reports_a_fatal_error():
    """In its own thread: a raising source holds (heartbeats and setpoints go on); an error the
    loop cannot hold on ends it with the error kept for the mission's watch."""
    link, said = _SinkLink(), []
    stream = SetpointStream(link, PX4_FRAMES, LocalFrame(), 50.0, 10.0, say=said.append, realtime=False)
    t0 = time.monotonic()

    def source(now: float):
        if now - t0 > 0.1:
            raise RuntimeError("boom")
        return np.zeros(3), np.zeros(3), np.zeros(3)

    stream.source = source
    stream.sending.set()
    stream.start()
    try:
        t_end = time.monotonic() + 5.0
        while (not stream.held or len(stream.stats.sent_s) < 20) and time.monotonic() < t_end:
            time.sleep(0.02)
        assert stream.is_alive() and stream.held and "boom" in stream.stats.hold["reason"]
        n = len(stream.stats.sent_s)
        assert n >= 20 and stream.stats.heartbeat_s  # still sending after the failure
        link.fail = RuntimeError("a bug in the send path")
        stream.join(timeout=5.0)
        assert not stream.is_alive() and "a bug in the send path" in stream.stats.error
        assert any("setpoint stream stopped by an error" in m for m in said)
    finally:
        stream.stop()


def test_a_raising_planner_thread_stops_being_current_and_the_stream_holds_in_two_ticks():
    """The automaton's step raises (a planner bug, a stale report): the planner thread keeps the
    error (the mission's watch holds on it and says it) and the plan stops being final beyond
    the last step done, so the stream holds at the second tick past it, whatever the watch does."""
    from ebca.mavlink_bridge.realtime import PlannerThread

    class _Sim:
        def advance_to(self, t: float) -> None:
            if t > 0.3:
                raise RuntimeError("injected automaton failure")

    t0 = time.monotonic() + 0.05
    planner = PlannerThread(_Sim(), time.monotonic, t0, 0.02, 0.1, 5.0, None, 0.0)
    planner.done_model_s = 0.0
    planner.start()
    planner.join(timeout=5.0)
    assert not planner.is_alive() and "injected automaton failure" in repr(planner.error)
    done = planner.done_model_s
    assert 0.2 < done <= 0.3
    stream, _, now, said = _clocked_stream(10.0)
    stream.planner_current = lambda wall: planner.current(wall + t0)  # the stream's clock is model time
    stream.source = lambda t: (np.zeros(3), np.zeros(3), np.zeros(3))
    ticks = [done - 0.05 + 0.02 * k for k in range(7)]  # half a period off the boundary
    for t in ticks:
        now[0] = t
        stream._tick(t, t)
    first_late = next(i for i, t in enumerate(ticks) if t > done)
    held = [r["held"] for r in stream.stats.log if "p" in r]
    assert held.index(True) == first_late + 1 and "planner missed 2 periods" in stream.stats.hold["reason"]


# --------------------------------------------------------------------------- MAVLink 2 signing

def test_a_replayed_signed_packet_is_rejected():
    """A signed packet captured and sent again (the same timestamp) is rejected by the receiver,
    as are packets signed with another key; fresh packets from the same sender still pass."""
    from ebca.mavlink_bridge.signing import sign_mav, signing_counts

    key = bytes(range(32))
    buf = _Buf()
    tx = mavlink.MAVLink(buf, srcSystem=1, srcComponent=1)
    sign_mav(tx, key)
    packets = []
    for _ in range(3):
        tx.heartbeat_send(2, 12, 0, 0, 0)
        packets.append(buf.data)
        buf.data = b""
    rx = mavlink.MAVLink(None)
    rx.robust_parsing = True
    sign_mav(rx, key)
    kinds = [[m.get_type() for m in rx.parse_buffer(p) or []] for p in (packets[0], packets[1], packets[0],
                                                                           packets[1], packets[2])]
    assert kinds == [["HEARTBEAT"], ["HEARTBEAT"], ["BAD_DATA"], ["BAD_DATA"], ["HEARTBEAT"]]
    other = mavlink.MAVLink(_Buf(), srcSystem=1, srcComponent=1)
    sign_mav(other, bytes(32))
    other.heartbeat_send(2, 12, 0, 0, 0)
    assert [m.get_type() for m in rx.parse_buffer(other.file.data) or []] == ["BAD_DATA"]
    c = signing_counts(rx)
    assert c["good"] == 3 and c["bad"] == 3 and c["unsigned_accepted"] == 0


# --------------------------------------------------------------------------- MAVSDK as an independent peer

def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _mavsdk_peer(kind: str, system_id: int, port: int):
    """A MAVSDK instance (its own C++ MAVLink stack) sending to the bridge's UDP port on loopback."""
    mavsdk = pytest.importorskip("mavsdk")
    from mavsdk.plugins.mavlink_direct_server import MavlinkDirectServer

    try:
        cfg = mavsdk.Configuration.create_with_component_type(getattr(mavsdk.ComponentType, kind))
        cfg.system_id = system_id
        m = mavsdk.Mavsdk(cfg)
    except (OSError, RuntimeError) as exc:
        pytest.skip(f"MAVSDK cannot start here: {exc}")
    assert m.add_any_connection(f"udpout://127.0.0.1:{port}") == 0
    return m, MavlinkDirectServer(m.server_component())


def _wait(pred, timeout_s: float, what: str) -> None:
    t_end = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > t_end:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.01)


def test_mavsdk_as_the_autopilot_decodes_our_stream_and_we_decode_its_reports():
    """MAVSDK as the vehicle (system 7, component 1): the bridge identifies it from its HEARTBEAT,
    takes its id, and streams; libmav's decoding of every SET_POSITION_TARGET_LOCAL_NED is the
    model's ENU plan in the vehicle's local NED (frame 1, mask 3072, addressed to 7/1, from 7/191),
    the stream has no gap PX4 would call a loss (> 0.5 s), and the companion HEARTBEAT is type 18,
    autopilot 8. The other way: LOCAL_POSITION_NED encoded by MAVSDK reaches the link's view."""
    from ebca.mavlink_bridge.link import Link
    from mavsdk.plugins.mavlink_direct_server import MavlinkMessage

    port = _free_udp_port()
    link = Link(f"udpin:127.0.0.1:{port}")
    m, direct = _mavsdk_peer("AUTOPILOT", 7, port)
    got: list = []
    lock = threading.Lock()

    def take(msg, _ud) -> None:
        with lock:
            got.append((time.monotonic(), msg.message_name, msg.system_id, msg.component_id, msg.fields_json))

    stream = None
    try:
        direct.subscribe_message("", take)
        link.wait(lambda v: v.heartbeat_s is not None, 5.0, "MAVSDK's HEARTBEAT")
        assert (link.view.system_id, link.view.component_id, link.mav.srcSystem) == (7, 1, 7)
        frame = LocalFrame((3.0, -2.0, 0.5))
        p0, u, acc = np.array([1.0, 2.0, 3.0]), np.array([0.4, -0.3, 0.2]), np.array([0.5, 0.25, -0.1])
        stream = SetpointStream(link, PX4_FRAMES, frame, 50.0, 14.0, say=lambda s: None, realtime=False)
        t0 = time.monotonic()
        stream.model_time = lambda now: now - t0
        stream.source = lambda now: (p0 + u * (now - t0) + 0.5 * acc * (now - t0) ** 2, u + acc * (now - t0),
                                     acc)
        stream.sending.set()
        stream.start()
        _wait(lambda: len(stream.stats.sent_s) >= 50, 10.0, "50 setpoints")
        stream.stop()

        def received():
            with lock:
                return [(t, json.loads(f)) for t, n, s, c, f in got if n == "SET_POSITION_TARGET_LOCAL_NED"
                        and (s, c) == (7, 191)]

        _wait(lambda: len(received()) >= len(stream.stats.sent_s), 5.0, "MAVSDK to decode every setpoint")
        rx = received()
        assert len(rx) == len(stream.stats.sent_s)  # loopback: every one arrives, once
        for _, f in rx:
            assert (f["coordinate_frame"], f["type_mask"], f["target_system"], f["target_component"]) == \
                (1, MASK_POS_VEL_ACC, 7, 1)
            t = (stream._t_boot + f["time_boot_ms"] * 1e-3) - t0  # its model time, to the ms
            p, v = p0 + u * t + 0.5 * acc * t**2, u + acc * t
            tol = 1.2e-3 * float(np.linalg.norm(v)) + 1e-5  # ms truncation of the stamp, float32
            assert np.linalg.norm(np.array([f["x"], f["y"], f["z"]]) - frame.to_local(p)) < tol
            assert np.allclose([f["vx"], f["vy"], f["vz"]], enu_to_ned(v), atol=1e-3)
            assert np.allclose([f["afx"], f["afy"], f["afz"]], enu_to_ned(acc), atol=1e-6)
        arrivals = np.array([t for t, _ in rx])
        assert np.max(np.diff(arrivals)) < 0.5  # >= 2 Hz all along
        hbs = [json.loads(f) for _, n, s, c, f in got if n == "HEARTBEAT" and (s, c) == (7, 191)]
        assert hbs and all((h["type"], h["autopilot"]) == (18, 8) for h in hbs)
        rng = np.random.default_rng(5)
        for k in range(5):  # the other way: MAVSDK encodes, the link decodes
            p_ned, v_ned = rng.uniform(-50, 50, 3).round(3), rng.uniform(-5, 5, 3).round(3)
            fields = dict(zip(("x", "y", "z", "vx", "vy", "vz"), map(float, (*p_ned, *v_ned)), strict=True))
            direct.send_message(MavlinkMessage("LOCAL_POSITION_NED", 7, 1, 0, 0,
                                               json.dumps({"time_boot_ms": 1000 + k, **fields})))
            link.wait(lambda v, k=k: v.time_boot_ms == 1000 + k, 3.0, "LOCAL_POSITION_NED from MAVSDK")
            assert np.allclose(link.view.position_ned_m, p_ned, atol=1e-5)
            assert np.allclose(link.view.velocity_ned_mps, v_ned, atol=1e-6)
    finally:
        if stream is not None and stream.is_alive():
            stream.stop()
        m.destroy()
        link.close()


class _Heard:
    """A recorder for Link: which systems' HEARTBEATs reached the link (before its own filter)."""

    def __init__(self) -> None:
        self.rx = mavlink.MAVLink(None)
        self.rx.robust_parsing = True
        self.beats: set[int] = set()

    def write(self, buf: bytes, _t: float) -> None:
        for msg in self.rx.parse_buffer(bytes(buf)) or []:
            if msg.get_type() == "HEARTBEAT":
                self.beats.add(msg.get_srcSystem())


@pytest.mark.parametrize("expected,chosen,other", [(None, 3, 9), (9, 9, 3)])
def test_identity_among_several_mavsdk_systems(expected, chosen, other):
    """A ground station beats first (not a vehicle), then two autopilots (systems 3 and 9): without
    an expected id the link takes the first autopilot; with --system-id 9 it takes 9 although 3
    beats first; the other system's reports are counted as foreign and never enter the view."""
    from ebca.mavlink_bridge.link import Link
    from mavsdk.plugins.mavlink_direct_server import MavlinkMessage

    def report(direct, sysid: int, x: float) -> None:
        direct.send_message(MavlinkMessage("LOCAL_POSITION_NED", sysid, 1, 0, 0, json.dumps(
            {"time_boot_ms": int(x * 10), "x": x, "y": 0.0, "z": 0.0, "vx": 0.0, "vy": 0.0, "vz": 0.0})))

    port = _free_udp_port()
    heard = _Heard()
    link = Link(f"udpin:127.0.0.1:{port}", expected, recorder=heard)
    peers = []
    try:
        peers.append(_mavsdk_peer("GROUND_STATION", 245, port))
        _wait(lambda: 245 in heard.beats, 5.0, "the ground station's HEARTBEAT")
        time.sleep(0.05)
        assert link.view.heartbeat_s is None  # a ground station is not the vehicle
        a3 = _mavsdk_peer("AUTOPILOT", 3, port)
        peers.append(a3)
        if expected is not None:
            _wait(lambda: 3 in heard.beats, 5.0, "system 3's HEARTBEAT")
            time.sleep(0.05)
            assert link.view.heartbeat_s is None  # not the expected system
        else:
            link.wait(lambda v: v.heartbeat_s is not None, 5.0, "the first autopilot's HEARTBEAT")
        a9 = _mavsdk_peer("AUTOPILOT", 9, port)
        peers.append(a9)
        link.wait(lambda v: v.heartbeat_s is not None, 5.0, "the autopilot's HEARTBEAT")
        _wait(lambda: 9 in heard.beats, 5.0, "system 9's HEARTBEAT")
        assert (link.view.system_id, link.mav.srcSystem) == (chosen, chosen)
        direct = {3: a3[1], 9: a9[1]}
        foreign = link.foreign
        report(direct[other], other, 66.0)
        _wait(lambda: link.foreign > foreign, 3.0, "the other system's report counted as foreign")
        report(direct[chosen], chosen, 11.0)
        link.wait(lambda v: v.position_ned_m is not None, 3.0, "the chosen system's report")
        assert link.view.position_ned_m[0] == 11.0
    finally:
        for m, _ in peers:
            m.destroy()
        link.close()


# --------------------------------------------------------------------------- the built-in vehicle on the wire

def test_builtin_vehicle_answers_timesync_and_honours_message_intervals():
    """TIMESYNC requests are answered with the vehicle's clock (the estimator's round trips);
    SET_MESSAGE_INTERVAL sets a rate (judged on the vehicle's own time stamps, which a loaded
    machine does not disturb), 0 restores the default, -1 stops the message."""
    from ebca.mavlink_bridge.mav import connect

    from tests.test_bridge_sitl import px4_vehicle

    v, url = px4_vehicle(dynamics="point_mass")
    gcs = connect(url, source_system=1, source_component=191)
    try:
        assert gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=3) is not None
        gcs.mav.timesync_send(0, 123456789)
        ts, t_end = None, time.monotonic() + 2
        while ts is None and time.monotonic() < t_end:  # (the vehicle's own requests: tc1 = 0)
            ts = gcs.recv_match(type="TIMESYNC", blocking=True, timeout=0.1)
            ts = ts if ts is not None and ts.tc1 != 0 else None
        assert ts is not None and ts.ts1 == 123456789 and ts.tc1 > 0

        def set_interval(us: float) -> None:
            gcs.mav.command_long_send(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                      mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, us, 0, 0, 0, 0, 0)
            ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=2)
            assert ack is not None and ack.result == ACCEPTED
            time.sleep(0.1)
            while gcs.recv_match(type="LOCAL_POSITION_NED", blocking=False) is not None:
                pass  # what came at the old rate

        def stamps_ms(window_s: float) -> np.ndarray:
            t_end, got = time.monotonic() + window_s, []
            while time.monotonic() < t_end:
                m = gcs.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.05)
                if m is not None:
                    got.append(m.time_boot_ms)
            return np.diff(np.array(got, dtype=float))

        set_interval(100_000)  # 10 Hz
        gaps = stamps_ms(0.7)
        assert len(gaps) >= 3 and 90 <= np.median(gaps) <= 110, gaps
        set_interval(0)  # the default, 50 Hz
        gaps = stamps_ms(0.3)
        assert len(gaps) >= 5 and 15 <= np.median(gaps) <= 30, gaps
        set_interval(-1)  # stopped
        assert len(stamps_ms(0.3)) == 0
    finally:
        gcs.close()
        v.stop()


def test_builtin_ardupilot_without_a_gps_answers_for_its_ekf_origin_as_arducopter():
    """A pymavlink ground station against the built-in ArduPilot started without an EKF origin:
    no LOCAL_POSITION_NED, GUIDED refused, MAV_CMD_REQUEST_MESSAGE(GPS_GLOBAL_ORIGIN) accepted with
    nothing sent; an invalid SET_GPS_GLOBAL_ORIGIN dropped; a valid one answered by GPS_GLOBAL_ORIGIN
    (the same degE7 and mm) and the positions start; a second one does not move it, as a request
    of the message shows."""
    from ebca.mavlink_bridge.mav import connect

    from tests.test_bridge_sitl import ardupilot_vehicle

    v, url = ardupilot_vehicle(dynamics="point_mass", gps_fix_after_s=None)
    gcs = connect(url, source_system=1, source_component=191)

    def command(cmd, *p):
        gcs.mav.command_long_send(1, 1, cmd, 0, *(list(p) + [0.0] * (7 - len(p))))
        ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=2)
        assert ack is not None and ack.command == cmd
        return ack.result

    def origin_within(timeout_s: float):
        return gcs.recv_match(type="GPS_GLOBAL_ORIGIN", blocking=True, timeout=timeout_s)

    try:
        assert gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=3) is not None
        assert gcs.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.5) is None
        assert command(mavlink.MAV_CMD_DO_SET_MODE, 1, GUIDED) == mavlink.MAV_RESULT_FAILED
        assert command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN) == ACCEPTED
        assert origin_within(0.5) is None
        gcs.mav.set_gps_global_origin_send(1, 910_000_000, 80_000_000, 400_000)  # lat 91 deg: dropped
        assert origin_within(0.5) is None and v.rules.origins_dropped == 1
        gcs.mav.set_gps_global_origin_send(1, 473_977_420, 85_455_940, 488_000)
        o = origin_within(2.0)
        assert o is not None and (o.latitude, o.longitude, o.altitude) == (473_977_420, 85_455_940, 488_000)
        assert gcs.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=1.0) is not None
        gcs.mav.set_gps_global_origin_send(1, 100_000_000, 100_000_000, 0)  # once set it is not moved
        assert origin_within(0.5) is None
        assert command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN) == ACCEPTED
        o = origin_within(2.0)
        assert o is not None and o.latitude == 473_977_420 and v.rules.origins_dropped == 2
        assert command(mavlink.MAV_CMD_DO_SET_MODE, 1, GUIDED) == ACCEPTED
    finally:
        gcs.close()
        v.stop()


def test_a_lost_downlink_brakes_then_leaves_px4_to_its_failsafe():
    """The vehicle still hears the bridge but nothing of it comes back to the bridge (no HEARTBEAT,
    no reports): the bridge stops the mission as 'vehicle lost', says what the autopilot will do,
    and what it sent last is the braked rest point; PX4 then leaves OFFBOARD COM_OF_LOSS_T after
    that last setpoint for its failsafe (AUTO.RTL), as the bridge said. A MAVSDK ground station
    on the vehicle's second (GCS) link, untouched by the fault, watches it all with its own
    decoding of PX4's modes: HOLD (AUTO.LOITER), OFFBOARD and armed, RETURN_TO_LAUNCH."""
    mavsdk = pytest.importorskip("mavsdk")
    from ebca.mavlink_bridge.mission import run_mission
    from ebca.mavlink_bridge.sitl import SitlConfig, SitlVehicle
    from mavsdk.plugins.telemetry import FlightMode, Telemetry

    from tests.test_bridge_sitl import FAST_HEARTBEAT_HZ, mission, wait_for

    api, gcs_port = _free_udp_port(), _free_udp_port()
    v = SitlVehicle(SitlConfig("px4", api_port=api, listen_port=_free_udp_port(), gcs_port=gcs_port,
                               gcs_listen_port=_free_udp_port(), heartbeat_hz=FAST_HEARTBEAT_HZ,
                               dynamics="point_mass")).start()
    msgs: list[str] = []
    cut: list[float] = []

    def silence() -> None:
        cut.append(time.monotonic())
        v.out.faults.drop = 1.0  # every packet the vehicle sends the bridge is lost from now on

    def say(m: str) -> None:
        msgs.append(m)
        if m.startswith("mission:"):
            threading.Timer(0.3, silence).start()

    gcs = None
    try:
        try:
            config = mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
            gcs = mavsdk.Mavsdk(config)
        except (OSError, RuntimeError) as exc:
            pytest.skip(f"MAVSDK cannot start here: {exc}")
        assert gcs.add_any_connection(f"udpin://127.0.0.1:{gcs_port}") == 0
        _wait(lambda: gcs.system_count() > 0, 5.0, "MAVSDK to discover the vehicle")
        tel = Telemetry(gcs.get_systems()[0])
        seen: list[tuple[FlightMode, bool]] = []
        tel.subscribe_flight_mode(lambda mode, _ud: seen.append((mode, v.armed)))
        _wait(lambda: seen, 5.0, "MAVSDK's first flight mode")
        cfg = mission(f"udpin:127.0.0.1:{api}", 12.0, lookahead_s=0.5)
        cfg.say, cfg.heartbeat_timeout_s = say, 1.0
        res = run_mission(cfg)
        assert res.reason == "vehicle lost" and res.exit_code == 3, res.message
        assert any(m.startswith("streaming stops after the brake: PX4 leaves OFFBOARD COM_OF_LOSS_T = 1 s")
                   for m in msgs), msgs[-4:]
        assert not res.stream.is_alive()
        sp, last_s = v.rules.setpoint, v.rules.last_sp_s
        # streamed on through the HEARTBEAT timeout (1 s after the last HEARTBEAT, which came at most
        # 1 / 4 Hz before the cut) and the brake
        assert last_s - cut[0] >= 0.75 - 0.02
        assert np.allclose(sp.velocity_ned_mps, 0.0, atol=1e-9)  # the rest point of the brake
        assert np.allclose(sp.accel_ned_mps2, 0.0, atol=1e-9)
        wait_for(lambda: v.mode == "AUTO.RTL", 3.0, "PX4's offboard-loss failsafe")
        t_rtl = next(t for t, e in v.rules.events if e == "AUTO.RTL")
        assert 0.95 <= t_rtl - last_s <= 1.4
        _wait(lambda: seen[-1][0] == FlightMode.RETURN_TO_LAUNCH, 3.0, "MAVSDK to see the failsafe")
        modes = [mode for k, (mode, _) in enumerate(seen) if k == 0 or seen[k - 1][0] != mode]
        assert modes == [FlightMode.HOLD, FlightMode.OFFBOARD, FlightMode.RETURN_TO_LAUNCH], modes
        assert any(mode == FlightMode.OFFBOARD and armed for mode, armed in seen)

        def gap_m() -> float:  # MAVSDK's reading of LOCAL_POSITION_NED vs the vehicle (it lands: at rest)
            pv = tel.position_velocity_ned().position
            seen_m = np.array([pv.north_m, pv.east_m, pv.down_m])
            return float(np.linalg.norm(seen_m - v.state.position_ned_m))

        _wait(lambda: gap_m() < 0.05, 5.0, "MAVSDK's position to be the vehicle's")
    finally:
        if gcs is not None:
            gcs.destroy()
        v.stop()


# --------------------------------------------------------------------------- TIMESYNC both ways (session 13)

def test_link_answers_a_pymavlink_vehicles_timesync_requests_and_keeps_its_own_round_trips_apart():
    """A pymavlink peer as the vehicle on loopback UDP. Its request (tc1 = 0) is answered with
    tc1 = the link's clock as epoch ns and ts1 echoed, from the companion's component; a request
    whose ts1 equals one of the bridge's own pending requests is answered, not taken for the answer
    to it; an answer to nobody's request is counted, not a round trip; the answer to the bridge's
    own request is its round trip."""
    from ebca.mavlink_bridge.link import Link
    from ebca.mavlink_bridge.mav import connect

    port = _free_udp_port()
    link = Link(f"udpin:127.0.0.1:{port}", None)
    peer = connect(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)

    def until(pred, timeout_s: float = 2.0) -> bool:
        """pred() within timeout_s (the link's thread counts after the packet has left)."""
        t_end = time.monotonic() + timeout_s
        while not pred() and time.monotonic() < t_end:
            time.sleep(0.01)
        return pred()

    def next_timesync(timeout_s: float = 2.0):
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            m = peer.recv_match(type="TIMESYNC", blocking=True, timeout=0.1)
            if m is not None:
                return m
        return None

    try:
        t_end = time.monotonic() + 3.0
        while link.view.heartbeat_s is None and time.monotonic() < t_end:
            peer.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 0)
            time.sleep(0.05)
        assert link.view.system_id == 1
        before_ns = link.timesync_now_ns()
        peer.mav.timesync_send(0, 4242)
        ans = next_timesync()
        assert ans is not None and ans.tc1 != 0 and ans.ts1 == 4242
        assert ans.get_srcComponent() == 191 and before_ns <= ans.tc1 <= link.timesync_now_ns()
        assert until(lambda: link.timesync_answered == 1) and not link.timesync_rtt
        # the bridge's own request; the peer first sends a *request* carrying the same ts1
        link.timesync_request()
        req = next_timesync()
        assert req is not None and req.tc1 == 0
        peer.mav.timesync_send(0, req.ts1)  # a request, not an answer
        echoed = next_timesync()
        assert echoed is not None and echoed.ts1 == req.ts1 and echoed.tc1 != 0
        assert until(lambda: link.timesync_answered == 2) and not link.timesync_rtt
        peer.mav.timesync_send(777, req.ts1 + 1)  # an answer to a request nobody here sent
        peer.mav.timesync_send(777, req.ts1)  # the answer to the bridge's request
        assert until(lambda: link.timesync_rtt and link.timesync_unmatched == 1)
        assert len(link.timesync_rtt) == 1 and 0.0 <= link.timesync_rtt[0][1] < 2.0
        peer.mav.timesync_send(777, req.ts1)  # a second answer to it: counted, no second trip
        assert until(lambda: link.timesync_unmatched == 2) and len(link.timesync_rtt) == 1
    finally:
        peer.close()
        link.close()


def test_builtin_px4_vehicles_timesync_requests_are_answered_and_both_round_trips_measured():
    """The built-in PX4 vehicle sends its own TIMESYNC requests (here every 0.1 s), as PX4 does:
    the link answers each, the vehicle matches the answers to its requests (a round trip and the
    clock offset PX4 filters: the bridge's epoch clock minus the vehicle's boot clock), and the
    bridge's own requests, answered by the vehicle, are its round trips, never confused with them."""
    from ebca.mavlink_bridge.link import Link

    from tests.test_bridge_sitl import px4_vehicle

    v, url = px4_vehicle(dynamics="point_mass", timesync_period_s=0.1)
    link = Link(url, 1)
    try:
        link.wait(lambda view: view.heartbeat_s is not None, 5.0, "HEARTBEAT")
        sent = []
        for _ in range(5):
            sent.append(link.timesync_request())
            time.sleep(0.1)
        t_end = time.monotonic() + 3.0
        while (len(v.timesync_rtt_s) < 5 or len(link.timesync_rtt) < 5) and time.monotonic() < t_end:
            time.sleep(0.05)
        assert link.timesync_answered >= 5 and len(v.timesync_rtt_s) >= 5
        assert v.timesync_unmatched == 0 and link.timesync_unmatched == 0
        assert len(link.timesync_rtt) == 5 and [s for s, _ in link.timesync_rtt] == sent
        assert max(r for _, r in link.timesync_rtt) < 1.0 and max(v.timesync_rtt_s) < 1.0
        # PX4's offset: the answerer's time at the round trip's midpoint minus its own
        want_s = v.t0 + link.epoch_offset_s  # epoch = monotonic + offset; boot = monotonic - t0
        assert abs(v.timesync_offset_ns * 1e-9 - want_s) < 0.5
    finally:
        link.close()
        v.stop()
