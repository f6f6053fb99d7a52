"""The bridge against the built-in vehicle (and MAVSDK as an independent peer).

Every socket is on 127.0.0.1 with ports the OS reports free; every wait is bounded.
"""

from __future__ import annotations

import csv
import dataclasses
import socket
import threading
import time

import numpy as np
import pytest
from ebca.mavlink_bridge.ardupilot import SITL_HOME
from ebca.mavlink_bridge.mav import connect, mavlink
from ebca.mavlink_bridge.mission import MissionConfig, run_mission, write_mission_outputs
from ebca.mavlink_bridge.px4 import MAIN_OFFBOARD, px4_mode_name
from ebca.mavlink_bridge.setpoint import MASK_POS_VEL_ACC, Setpoint, send_setpoint
from ebca.mavlink_bridge.sitl import SitlConfig, SitlVehicle
from ebca.model.spec import load_spec
from ebca.spec import SCENARIOS

PAPER3 = load_spec(SCENARIOS / "paper-3.toml")


def free_port(kind=socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


FAST_HEARTBEAT_HZ = 4.0  # the vehicles beat faster than 1 Hz here only to keep the tests short


def px4_vehicle(**kw) -> tuple[SitlVehicle, str]:
    kw.setdefault("heartbeat_hz", FAST_HEARTBEAT_HZ)
    api = free_port()
    v = SitlVehicle(SitlConfig("px4", api_port=api, listen_port=free_port(), **kw)).start()
    return v, f"udpin:127.0.0.1:{api}"


def ardupilot_vehicle(**kw) -> tuple[SitlVehicle, str]:
    kw.setdefault("heartbeat_hz", FAST_HEARTBEAT_HZ)
    port = free_port(socket.SOCK_STREAM)
    v = SitlVehicle(SitlConfig("ardupilot", api_port=port, **kw)).start()
    return v, f"tcp:127.0.0.1:{port}"


def mission(url: str, horizon_s: float, *, spec=PAPER3, messages=None, **kw) -> MissionConfig:
    """A mission; the planner runs 3 s ahead here, since an e1 plan took up to 2 s on a loaded CI box."""
    msgs = [] if messages is None else messages
    kw.setdefault("lookahead_s", 3.0)
    return MissionConfig(spec=dataclasses.replace(spec, horizon_s=horizon_s), url=url, live=None,
                         say=msgs.append, connect_timeout_s=5.0, **kw)


def wait_for(pred, timeout_s: float, what: str) -> None:
    t_end = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > t_end:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.01)


# --------------------------------------------------------------------------- the vehicle's rules

def test_builtin_px4_follows_px4s_offboard_rules():
    v, url = px4_vehicle(instance=3)
    gcs = connect(url, source_system=4, source_component=191)
    try:
        hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=3)
        assert hb is not None and hb.get_srcSystem() == 4  # system id = instance + 1
        assert hb.autopilot == mavlink.MAV_AUTOPILOT_PX4 and px4_mode_name(hb.custom_mode) == "AUTO.LOITER"

        def command(cmd, *p):
            gcs.mav.command_long_send(4, 1, cmd, 0, *(list(p) + [0.0] * (7 - len(p))))
            ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=2)
            assert ack is not None and ack.command == cmd
            return ack.result

        offboard = (mavlink.MAV_CMD_DO_SET_MODE, 1, MAIN_OFFBOARD)
        assert command(*offboard) == mavlink.MAV_RESULT_DENIED  # no stream
        bad = [Setpoint((0, 0, -1), type_mask=0x1FF | MASK_POS_VEL_ACC),                 # every field ignored
               Setpoint((0, 0, -1), frame=mavlink.MAV_FRAME_LOCAL_OFFSET_NED),           # not a PX4 frame
               Setpoint((0, 0, -1), type_mask=MASK_POS_VEL_ACC | 512),                   # FORCE
               Setpoint((float("nan"), 0, -1))]                                          # NaN in a used field
        for sp in bad:
            send_setpoint(gcs.mav, 4, 1, sp, 0)
        wait_for(lambda: v.rules.dropped == len(bad), 2, "the invalid setpoints to be dropped")
        assert v.rules.accepted == 0

        def stream(duration_s):
            t_end = time.monotonic() + duration_s
            while time.monotonic() < t_end:
                send_setpoint(gcs.mav, 4, 1, Setpoint((0.0, 0.0, -1.0)), 0)
                time.sleep(0.05)

        stream(0.5)
        assert command(mavlink.MAV_CMD_DO_SET_MODE, 1, MAIN_OFFBOARD) == mavlink.MAV_RESULT_DENIED  # < 1 s
        stream(0.6)
        assert command(mavlink.MAV_CMD_DO_SET_MODE, 1, MAIN_OFFBOARD) == mavlink.MAV_RESULT_ACCEPTED
        stream(0.1)
        assert command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
        stream(0.3)
        hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=2)
        assert (hb.custom_mode >> 16) & 0xFF == MAIN_OFFBOARD and hb.base_mode & 128  # from the HEARTBEAT
        echo = gcs.recv_match(type="POSITION_TARGET_LOCAL_NED", blocking=True, timeout=2)
        assert echo is not None and echo.type_mask == MASK_POS_VEL_ACC and echo.z == pytest.approx(-1.0)
        assert gcs.recv_match(type="ATTITUDE", blocking=True, timeout=2) is not None
        wait_for(lambda: v.mode == "AUTO.RTL", 2.0, "the loss-of-offboard failsafe")
        t_rtl = next(t for t, e in v.rules.events if e == "AUTO.RTL")
        lost_after = t_rtl - v.rules.last_sp_s
        assert 0.95 <= lost_after <= 1.4, lost_after  # COM_OF_LOSS_T = 1 s
        threading.Thread(target=stream, args=(0.5,), daemon=True).start()
        wait_for(lambda: v.mode == "OFFBOARD", 1.0, "OFFBOARD again once the stream resumes")
    finally:
        gcs.close()
        v.stop()


def test_builtin_ardupilot_follows_guided_rules():
    v, url = ardupilot_vehicle()
    gcs = connect(url, source_system=1, source_component=191)
    try:
        hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=3)
        assert hb is not None and hb.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA

        def command(cmd, *p):
            gcs.mav.command_long_send(1, 1, cmd, 0, *(list(p) + [0.0] * (7 - len(p))))
            ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=2)
            assert ack is not None and ack.command == cmd
            return ack.result

        send_setpoint(gcs.mav, 1, 1, Setpoint((0.0, 0.0, -2.0)), 0)
        wait_for(lambda: v.rules.ignored == 1, 2, "a target outside GUIDED to be ignored")
        assert command(mavlink.MAV_CMD_DO_SET_MODE, 1, 4) == mavlink.MAV_RESULT_ACCEPTED
        takeoff = (mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 1.0)
        assert command(*takeoff) == mavlink.MAV_RESULT_FAILED  # disarmed
        assert command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
        send_setpoint(gcs.mav, 1, 1, Setpoint((0.0, 0.0, -2.0)), 0)
        wait_for(lambda: v.rules.ignored == 2, 2, "a target before the takeoff to be ignored")
        assert command(*takeoff) == mavlink.MAV_RESULT_ACCEPTED
        wait_for(lambda: v.state.position_ned_m[2] < -0.95, 4, "the climb")
        send_setpoint(gcs.mav, 1, 1, Setpoint((1.0, 0.0, -1.0)), 0)
        wait_for(lambda: v.rules.accepted == 1, 2, "the target in GUIDED")
        time.sleep(1.5)  # no proof of life for position targets: it stays on the last one
        assert v.mode == "GUIDED" and np.allclose(v.state.position_ned_m, [1.0, 0.0, -1.0], atol=0.05)
    finally:
        gcs.close()
        v.stop()


# --------------------------------------------------------------------------- the bridge

def test_stream_handshake_mission_and_exit(tmp_path):
    autopilot = "px4"  # ArduPilot's: test_ebca_stream_command_against_builtin_ardupilot
    from ebca.mavlink_bridge.transport import Faults

    # PX4's UDP link with faults on the vehicle's side: the handshake must still go through
    faults = Faults(delay_s=0.005, drop=0.05, duplicate=0.05, reorder=0.05, seed=3)
    v, url = px4_vehicle(faults=faults) if autopilot == "px4" else ardupilot_vehicle()
    msgs: list[str] = []
    try:
        res = run_mission(mission(url, 1.0, messages=msgs, autopilot=autopilot))
        assert res.reason == "done" and res.exit_code == 0, (res.message, msgs)
        # the JIT compile (seconds holding the GIL on a fresh install) comes before any link
        assert msgs[0].startswith("model compiled and warmed"), msgs[:3]
        assert v.mode == ("AUTO.LOITER" if autopilot == "px4" else "LOITER")  # left the mode properly
        assert v.rules.dropped == 0  # no packet the autopilot would drop
        hbs = [h for h in v.companion_heartbeats]
        assert hbs and all(h[2] == 191 for h in hbs)
        gaps = np.diff([h[0] for h in hbs])
        # 1 Hz on an absolute schedule; single gaps are measured where the vehicle thread reads
        # them, which a loaded machine delays (a read 1.37 s late gave gaps 2.37 s, ~0 s in a
        # loaded CI run), so: the mean, and none missing - a missing one makes two consecutive
        # gaps sum to ~3 s, a late read (up to a ~1.7-s stall) to ~2 s
        assert 0.9 < gaps.mean() < 1.1
        assert (gaps[:-1] + gaps[1:]).max() < 2.75 if len(gaps) > 1 else gaps.max() < 1.9
        # the heartbeat stops with the planner: the stream thread is gone when run_mission returns,
        # sent nothing after, and every heartbeat it sent (and no other) reached the vehicle
        back_s = time.monotonic()
        assert not res.stream.is_alive()
        sent = res.stream.stats.heartbeat_s
        assert sent and max(sent) < back_s
        time.sleep(1.3)
        assert len(v.companion_heartbeats) == len(sent), (len(v.companion_heartbeats), len(sent))
        s = write_mission_outputs(res, tmp_path, plots=False)
        assert s["collision_free"] and s["bridge"]["setpoints_sent"] >= 40
        assert s["bridge"]["tracking_error_m"]["max"] < 0.25
        assert (tmp_path / "trace.csv").exists() and (tmp_path / "events.json").exists()
    finally:
        v.stop()


def test_ebca_stream_command_against_builtin_ardupilot(tmp_path, capsys):
    import json

    from ebca.cli import main

    v, url = ardupilot_vehicle()
    try:
        code = main(["stream", "paper-3", "--autopilot", "ardupilot", "--connect", url, "--out",
                     str(tmp_path), "--horizon-s", "1.5", "--lookahead-s", "3", "--no-plots",
                     "--ekf-origin", "47.4,8.5,400"])
    finally:
        v.stop()
    text = capsys.readouterr().out
    assert code == 0, text
    assert "DO_SET_MODE GUIDED: ACCEPTED" in text and "TAKEOFF to 1.00 m: ACCEPTED" in text
    # its EKF origin (SITL's home) said; an --ekf-origin it does not need is not sent (set once)
    assert ("EKF origin -35.3632610, 149.1652300, 584.00 m (GPS_GLOBAL_ORIGIN); the vehicle already had "
            "it") in text
    assert "SET_GPS_GLOBAL_ORIGIN" not in text
    assert "GUIDED ARMED" in text  # the live line
    assert "left for LOITER" in text and v.mode == "LOITER"
    for name in ("trace.csv", "events.json", "summary.json", "bridge.json", "setpoints.csv"):
        assert (tmp_path / name).is_file(), name
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["bridge"]["autopilot"] == "ardupilot" and summary["bridge"]["exit_reason"] == "done"
    assert summary["horizon_s"] == 1.5
    # the predictions' horizon (lookahead + 0.1 s), said and recorded
    assert "predictions: the reports 3.1 s before their model time" in text
    assert summary["bridge"]["prediction"]["follower"]["horizon_s"] == pytest.approx(3.1)


def test_ardupilot_without_an_ekf_origin_stops_naming_the_fix_then_flies_with_one(tmp_path, capsys):
    """A vehicle without a GPS: ArduPilot sends no LOCAL_POSITION_NED and refuses GUIDED before its
    EKF has an origin. The bridge waits for one (bounded), then stops with exit 6 naming
    --ekf-origin, without touching the vehicle; with --ekf-origin it sends SET_GPS_GLOBAL_ORIGIN,
    the vehicle confirms it (GPS_GLOBAL_ORIGIN) and the mission flies."""
    import json

    from ebca.cli import main

    v, url = ardupilot_vehicle(dynamics="point_mass", gps_fix_after_s=None)
    try:
        msgs: list[str] = []
        t0 = time.monotonic()
        res = run_mission(mission(url, 1.0, messages=msgs, autopilot="ardupilot", origin_timeout_s=1.0))
        waited = time.monotonic() - t0
        assert res.reason == "link" and res.exit_code == 6, res.message
        assert "no EKF origin" in res.message and "--ekf-origin LAT,LON,ALT_M" in res.message, res.message
        assert any("waiting up to 1 s" in m for m in msgs), msgs
        assert waited < 30.0  # (the model's warm-up, the connection, 1.5 s asking and the 1 s bound)
        assert v.rules.origin is None and not v.armed and v.mode == "STABILIZE"
        code = main(["stream", "paper-3", "--autopilot", "ardupilot", "--connect", url, "--out",
                     str(tmp_path), "--horizon-s", "1.0", "--lookahead-s", "3", "--no-plots", "--quiet",
                     "--ekf-origin", "47.397742,8.545594,488"])
        text = capsys.readouterr().out
        assert code == 0, text
        assert "SET_GPS_GLOBAL_ORIGIN 47.3977420, 8.5455940, 488.00 m" in text
        assert "EKF origin 47.3977420, 8.5455940, 488.00 m (GPS_GLOBAL_ORIGIN)" in text
        assert np.allclose(v.rules.origin, (47.397742, 8.545594, 488.0), atol=1e-6)
        assert json.loads((tmp_path / "summary.json").read_text())["bridge"]["exit_reason"] == "done"
    finally:
        v.stop()


def test_an_ekf_origin_the_vehicle_never_confirms_is_resent_then_stops_the_bringup():
    """An ArduPilot that drops the SET_GPS_GLOBAL_ORIGIN (SYSID_ENFORCE against the companion's id):
    the bridge resends it each second, then stops within its bound with exit 6 saying why, and the
    vehicle is left as it was (no GUIDED, disarmed)."""
    v, url = ardupilot_vehicle(dynamics="point_mass", gps_fix_after_s=None)
    got: list[float] = []
    v.rules.on_set_origin = lambda now, msg: got.append(now) and False  # dropped, as with SYSID_ENFORCE
    try:
        res = run_mission(mission(url, 1.0, autopilot="ardupilot", ekf_origin=(47.4, 8.5, 400.0),
                                  origin_timeout_s=2.5))
        assert res.exit_code == 6 and "did not confirm the EKF origin" in res.message, res.message
        assert "SYSID_ENFORCE" in res.message
        assert 2 <= len(got) <= 4  # resent each second over the 2.5 s bound, not flooded
        assert v.rules.origin is None and not v.armed and v.mode == "STABILIZE"
    finally:
        v.stop()


def test_ardupilot_waits_for_its_own_ekf_origin_at_its_gps_fix():
    """An ArduPilot whose GPS fix comes 2 s after the bridge connects: the bridge says it waits,
    and flies once the origin (and with it the positions) arrive."""
    v, url = ardupilot_vehicle(dynamics="point_mass", gps_fix_after_s=None)

    def fix_later() -> None:  # 2 s after the bridge's first packet, the fix (SITL_HOME)
        wait_for(lambda: v.received > 0, 60.0, "the bridge to connect")
        time.sleep(2.0)
        v.cfg.gps_fix_after_s = time.monotonic() - v.t0

    th = threading.Thread(target=fix_later, daemon=True)
    th.start()
    msgs: list[str] = []
    try:
        res = run_mission(mission(url, 1.0, messages=msgs, autopilot="ardupilot", origin_timeout_s=20.0))
        assert res.exit_code == 0, (res.message, msgs)
        assert any("waiting up to 20 s" in m for m in msgs), msgs
        assert any(m.startswith("EKF origin -35.3632610, 149.1652300, 584.00 m") for m in msgs), msgs
        assert v.rules.origin == pytest.approx(SITL_HOME)
    finally:
        th.join(1.0)
        v.stop()


def test_planner_stall_holds_within_two_periods():
    v, url = px4_vehicle()
    try:
        # the e1 at 0.24 s is planned in the warm-up: on a loaded machine planning it live alone
        # missed 2 periods before the injected stall
        res = run_mission(mission(url, 3.0, lookahead_s=0.1, warmup_s=0.3, stall_at_s=0.4, stall_for_s=2.5))
        assert res.reason == "held" and res.exit_code == 5, res.message
        hold = res.stats["hold"]
        assert "planner missed 2 periods" in hold["reason"]
        log = [r for r in res.stream.stats.log if "p" in r]
        first_held = next(i for i, r in enumerate(log) if r["held"])
        done = res.stats["injected_stall"]["plan_final_to_s"]  # the plan was final up to here
        assert 0.2 < done < 0.4
        beyond = [r for r in log[:first_held] if r["t"] > done]
        assert len(beyond) <= 1  # at most one tick on an unfinished plan: the second is the hold
        speeds = [np.linalg.norm(r["v"]) for r in log[first_held:]]
        assert speeds[-1] < 1e-6  # braked to rest
        assert v.mode == "AUTO.LOITER"
    finally:
        v.stop()


def test_frozen_vehicle_stops_the_mission_cleanly():
    v, url = px4_vehicle()
    try:
        msgs: list[str] = []
        frozen: list[float] = []

        def freeze() -> None:
            frozen.append(time.monotonic())
            v.freeze()

        def say(m: str) -> None:
            msgs.append(m)
            if m.startswith("mission:"):
                threading.Timer(0.2, freeze).start()

        cfg = mission(url, 12.0)
        cfg.say = say
        res = run_mission(cfg)
        assert res.reason == "vehicle lost" and res.exit_code == 3, res.message
        assert "no HEARTBEAT" in res.message
        # stopped by the lost HEARTBEAT (3 s) and the brake (<= 3 s), long before the 12-s horizon (timed
        # from the freeze: the bring-up before it took 13 s in all on a loaded machine)
        assert time.monotonic() - frozen[0] < 9.0
        assert any("streaming stops after the brake: PX4 leaves OFFBOARD" in m for m in msgs), msgs[-3:]
    finally:
        v.stop()


def test_a_pilot_mode_change_stops_streaming():
    v, url = px4_vehicle()
    try:
        switched: list[float] = []

        def say(m: str) -> None:
            if m.startswith("mission:"):
                def take_over():
                    switched.append(time.monotonic())
                    v.pilot_mode("POSCTL")
                threading.Timer(0.3, take_over).start()

        cfg = mission(url, 12.0)
        cfg.say = say
        res = run_mission(cfg)
        assert res.reason == "taken over" and res.exit_code == 4, res.message
        assert "POSCTL" in res.message and v.mode == "POSCTL"  # the bridge does not fight the pilot
        assert max(v.setpoint_times) < switched[0] + 1.2  # streaming stopped (HEARTBEAT at 1 Hz)
    finally:
        v.stop()


@pytest.fixture
def sigint_handled():
    """Ctrl-C as at a terminal: a process started in the background by a non-interactive shell
    (a CI runner's `cmd &`) inherits SIGINT ignored, and then _thread.interrupt_main does nothing."""
    import signal

    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


def test_ctrl_c_brakes_and_loiters(sigint_handled):
    import _thread

    v, url = ardupilot_vehicle()
    try:
        def say(m: str) -> None:
            if m.startswith("mission:"):
                threading.Timer(0.5, _thread.interrupt_main).start()  # what SIGINT does

        cfg = mission(url, 12.0, autopilot="ardupilot")
        cfg.say = say
        res = run_mission(cfg)
        assert res.reason == "interrupted" and res.exit_code == 130, res.message
        assert res.stats["hold"]["reason"] == "Ctrl-C"
        assert v.mode == "LOITER" and v.armed  # left GUIDED for LOITER, still flying
        time.sleep(0.5)
        assert np.linalg.norm(v.state.velocity_ned_mps) < 0.1  # hovering
    finally:
        v.stop()


def test_ctrl_c_during_the_climb_holds_and_loiters(sigint_handled):
    import _thread

    v, url = px4_vehicle()
    try:
        def say(m: str) -> None:
            if m.startswith("ARM:"):
                threading.Timer(0.3, _thread.interrupt_main).start()

        cfg = mission(url, 12.0)
        cfg.say = say
        res = run_mission(cfg)
        assert res.reason == "interrupted" and res.exit_code == 130, res.message
        assert v.mode == "AUTO.LOITER"  # not left in OFFBOARD without a stream
    finally:
        v.stop()


def test_signing_rejects_foreign_and_unsigned_packets(tmp_path):
    key = bytes(range(32))
    v, url = px4_vehicle(signing_key=key)
    port = int(url.rsplit(":", 1)[1])
    intruder = connect(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
    signed_stranger = connect(f"udpout:127.0.0.1:{port}", source_system=99, source_component=1)
    signed_stranger.setup_signing(key, sign_outgoing=True)
    stop = threading.Event()

    def pester() -> None:
        while not stop.is_set():
            intruder.mav.heartbeat_send(2, 12, 0, 0, 0)          # unsigned, posing as the vehicle
            signed_stranger.mav.heartbeat_send(2, 12, 0, 0, 0)   # signed, but another system
            time.sleep(0.05)

    th = threading.Thread(target=pester, daemon=True)
    try:
        th.start()
        res = run_mission(mission(url, 0.5, signing_key=key, system_id=1))  # the stranger beats too
        assert res.exit_code == 0, res.message
        sig = res.stats["signing"]
        assert sig["good"] > 50 and sig["rejected"] > 5
        assert res.stats["foreign_rejected"] > 5
    finally:
        stop.set()
        th.join(1)
        intruder.close()
        signed_stranger.close()
        v.stop()
    v2, url2 = px4_vehicle(signing_key=bytes(32))  # the vehicle has another key: nothing gets through
    try:
        cfg = mission(url2, 0.5, signing_key=key)
        cfg.connect_timeout_s = 1.5
        res = run_mission(cfg)
        assert res.exit_code == 6 and "HEARTBEAT" in res.message
        assert v2.rules.accepted == 0
    finally:
        v2.stop()


# --------------------------------------------------------------------------- the measured state

@pytest.mark.parametrize("vehicle,plan_off_m,plan_off_mps", [
    ({"dynamics": "point_mass", "v_max_mps": 0.3}, 0.12, 0.06),  # capped below the plan's speed
    ({"wind_force_ned_n": (0.0, -3.0, 0.0)}, 0.08, 0.0),  # the 6-DOF quadrotor in a 3 N wind (west)
])
def test_e2_starts_from_the_lagging_vehicles_measured_state(vehicle, plan_off_m, plan_off_mps):
    """A vehicle that lags its plan: capped at 0.3 m/s while the plan cruises at 0.38-0.5 m/s
    (0.18 m and 0.09 m/s behind it at the paper-3 e2), or a quadrotor pushed 0.1 m off it by a
    wind. The escape starts where the vehicle is and as fast as it moves (its reports,
    predicted over the 0.1 s lookahead), not on the plan."""
    v, url = px4_vehicle(**vehicle)
    try:
        res = run_mission(mission(url, 2.1, lookahead_s=0.1, warmup_s=0.4))  # e1 at 0.24 s in the warm-up
    finally:
        v.stop()
    assert res.exit_code == 0, res.message
    run = res.run
    e2 = [e["t"] for e in run.events if e["kind"] == "e2"]
    assert e2 and 1.9 < e2[0] < 2.1
    t = e2[0]
    ex, truth = run.world.follower.executed, run.follower_actual  # truth: the reports, after the fact
    p0, v0 = ex.position(t), ex.velocity(t)  # the escape's start
    p_plan, v_plan = ex.position(t - 1e-6), ex.velocity(t - 1e-6)  # the plan it was flying
    p_true, v_true = truth.position(t), truth.velocity(t)
    assert np.linalg.norm(p_plan - p_true) > plan_off_m and np.linalg.norm(v_plan - v_true) >= plan_off_mps
    assert np.linalg.norm(p0 - p_true) < 0.04 and np.linalg.norm(v0 - v_true) < 0.04
    q = next(q for q in res.stats["measured_state"]["queries"] if q["t"] == t)
    assert np.allclose(q["position_m"], p0, atol=1e-9) and np.allclose(q["velocity_mps"], v0, atol=1e-9)
    assert q["report_age_s"] < 0.1 and q["predicted_ahead_s"] < 0.25
    assert res.stats["measured_state"]["stale_after_s"] == 1.0  # PX4's COM_OF_LOSS_T


def test_stale_position_reports_hold_the_mission():
    """The vehicle keeps beating but stops reporting its position: after the offboard timeout
    (PX4 1 s) the measured state is stale, the stream holds and the vehicle loiters."""
    v, url = px4_vehicle(dynamics="point_mass")
    stopped: list[float] = []
    try:
        def say(m: str) -> None:
            if m.startswith("mission:"):
                def silence():
                    stopped.append(time.monotonic())
                    v.intervals_s["LOCAL_POSITION_NED"] = 1e9
                threading.Timer(0.3, silence).start()

        cfg = mission(url, 12.0, lookahead_s=0.5)
        cfg.say, cfg.heartbeat_timeout_s = say, 1.5
        t0 = time.monotonic()
        res = run_mission(cfg)
        assert res.reason == "held" and res.exit_code == 5, res.message
        hold = res.stats["hold"]
        assert "LOCAL_POSITION_NED" in hold["reason"] and "stale" in hold["reason"], hold
        assert 0.95 < hold["wall_s"] - stopped[0] < 1.5
        assert v.mode == "AUTO.LOITER" and time.monotonic() - t0 < 12.0  # (after the HEARTBEAT timeout)
    finally:
        v.stop()


# --------------------------------------------------------------------------- paper 3, closed loop

@pytest.fixture(scope="module")
def paper3_flown(tmp_path_factory):
    """Paper 3 flown closed loop against two built-in vehicles (follower and leader)."""
    out = tmp_path_factory.mktemp("paper3")
    v, url = px4_vehicle()
    lv, lurl = px4_vehicle(instance=1)
    truth: list[tuple[np.ndarray, np.ndarray]] = []  # the vehicles' own states, sampled aside
    stop = threading.Event()

    def sample() -> None:
        while not stop.is_set():
            truth.append((v.state.position_ned_m.copy(), lv.state.position_ned_m.copy()))
            time.sleep(0.005)

    th = threading.Thread(target=sample, daemon=True)
    th.start()
    try:
        res = run_mission(mission(url, PAPER3.horizon_s, tlog=out / "run.tlog", leader_url=lurl))
    finally:
        stop.set()
        th.join(1)
        v.stop()
        lv.stop()
    summary = write_mission_outputs(res, out / "live", plots=False)
    return res, summary, out, truth


def test_paper3_flown_closed_loop_is_collision_free(paper3_flown):
    from ebca.mavlink_bridge.frames import ned_to_enu

    res, s, out, truth = paper3_flown
    assert res.exit_code == 0, res.message
    assert s["collision_free"] and s["min_separation_m"] > PAPER3.s_bar_m + 0.5
    # The sequence after the paper's e2 is not pinned: it turns on whether the leader vehicle's data
    # are within the 0.05 m on-track tolerance of its plan, and a flight read 0.037-0.039 m at its
    # 3.711 s receipt (session 12). Offline (test_bridge_units: a leader lagging its path) the
    # sequence flips exactly where the deviation crosses 0.05 m, from e1 e2 e1 to more e1s (and an
    # e2 at ~4.9 s from 0.09 m), with the same safety and the same offline tracking error
    # (0.056 m). What holds either way: the paper's e2 (the data for the 2.0 s event lost; 1.98 s,
    # 2.04-2.05 s past the flip), the e1 before it and the return e1 after it, every e1/e2
    # decided ahead of its time (event_lead_s below), the separation.
    assert s["event_counts"]["e2"] >= 1 and s["event_counts"]["e1"] >= 2  # the paper's e2, resend, e1
    assert 1.9 < s["e2_times_s"][0] < 2.1
    assert s["e1_times_s"][0] < s["e2_times_s"][0] < s["e1_times_s"][1]
    # the path judgement is the commanded plan's: it leaves the nominal for the e1 detour, decided
    # at the first e1 (before: "left its path at 0.00 s", the vehicle's tracking error read as a
    # departure); the tracking error is reported beside it
    assert s["e1_times_s"][0] < s["left_path_s"] < s["e2_times_s"][0]
    assert 0.0 < s["tracking_error_m"]["p95"] <= s["tracking_error_m"]["max"]
    # the separation is between the two vehicles: their own states, sampled beside the bridge,
    # placed by the frame offsets the bridge chose, give the same minimum
    fo, lo = np.array(res.stats["frame_offset_enu_m"]), np.array(res.stats["leader"]["frame_offset_enu_m"])
    seps = [np.linalg.norm((ned_to_enu(f) + fo) - (ned_to_enu(q) + lo)) for f, q in truth]
    airborne = [d for d, (f, _) in zip(seps, truth, strict=True) if f[2] < -0.9]
    assert min(airborne) == pytest.approx(s["min_separation_m"], abs=0.05)
    # the leader vehicle lags its path at the heading switch, and its data ahead of the wall clock
    # are predicted (lookahead): the set may miss it by that lag, well inside e_bar
    assert s["leader_outside_set_m"] < 0.25
    run = res.run
    H = PAPER3.horizon_s  # the vehicle ends where the automaton's plan ends
    assert np.linalg.norm(run.follower_actual.position(H) - run.world.follower.executed.position(H)) < 0.15
    assert s["bridge"]["monitor"]["failed"] == 0 and s["bridge"]["monitor"]["min_clearance_margin_m"] > 0
    # the vehicle's tracking error, judged on its own clock (time_boot_ms): the receipt time of a
    # report adds the link thread's latency, which a loaded machine makes large (ci6 read 0.429 m
    # on the receipt clock); the two figures may differ by at most that latency at the speed flown
    vc, rx = s["bridge"]["tracking_error_vehicle_clock_m"], s["bridge"]["tracking_error_m"]
    print("tracking error max: vehicle clock", vc["max"], "receipt clock", rx["max"],
          "receipt delay ms", s["bridge"]["report_receipt_delay_ms"])
    # The error is the vehicle's controller on this plan, plus what the bridge's delivery adds: the
    # same plan flown offline by the same vehicle model with every setpoint on time is the first
    # part; the flight may exceed it by little (late setpoints, a starved vehicle thread). Session
    # 11's 0.33 m was neither: the predictions beyond the reports took the newest report's offset,
    # so the events (and the plan) followed the planner's progress under load (realtime.py
    # ReportedCurve.horizon_s); measured since, with one core busy at load 12-17: 0.07-0.10 m,
    # within 0.01 m of the offline flight, the largest at t = 0 (the start tolerance, 0.1 m).
    ideal = _flown_offline(run.world.follower.executed, np.array(res.stats["frame_offset_enu_m"]),
                           run.vehicle.track_vehicle_clock.position(0.0), PAPER3.horizon_s)
    print("offline (setpoints on time):", ideal, "prediction:", s["bridge"]["prediction"],
          "least event lead s:", s["bridge"]["event_lead_s"]["min"])
    assert vc["max"] <= ideal + 0.05
    assert vc["max"] < 0.15
    assert s["bridge"]["event_lead_s"]["min"] > 0  # every e1 and e2 decided ahead of its time
    pred = s["bridge"]["prediction"]["follower"]
    assert pred["horizon_s"] == pytest.approx(3.1) and pred["at_newest_report"] <= pred["predictions"] // 10
    lag_s = s["bridge"]["report_receipt_delay_ms"]["max"] * 1e-3 + 0.02  # + one report period
    assert rx["max"] <= vc["max"] + PAPER3.follower_v_max_mps * lag_s + 1e-6
    # the separation is the vehicle's: the trace's follower is the reported track, not the plan
    rows = list(csv.DictReader(open(out / "live" / "trace.csv")))
    run = res.run
    ts = np.array([float(r["t"]) for r in rows])
    fol = np.array([[float(r[k]) for k in ("follower_x", "follower_y", "follower_z")] for r in rows])
    assert np.allclose(fol, run.follower_actual.position(ts), atol=1e-5)
    plan = run.world.follower.executed.position(ts)
    assert np.max(np.linalg.norm(fol - plan, axis=1)) > 1e-3  # it is not the plan


def test_a_flown_paper1_run_reads_its_plans_departure_not_its_tracking_error(tmp_path):
    """Paper 1 flown on the built-in quadrotor: the vehicle tracks its plan some centimetres off
    from the first report; the outputs say when the plan left the nominal (the e1 detour planned
    at 0 s leaves it at ~0.97 s), never "left at 0.00 s", and give the tracking error beside it."""
    from ebca.model.outputs import ON_PATH_TOL_M

    from ebca.cli import _back_on_path

    paper1 = load_spec(SCENARIOS / "paper-1.toml")
    v, url = px4_vehicle()
    try:
        res = run_mission(mission(url, 2.5, spec=paper1))
    finally:
        v.stop()
    assert res.exit_code == 0, res.message
    s = write_mission_outputs(res, tmp_path, plots=False)
    run = res.run
    ts = np.linspace(0.0, run.spec.horizon_s, int(round(run.spec.horizon_s / 1e-3)) + 1)
    plan_off = np.linalg.norm(run.world.follower.executed.position(ts)
                              - run.world.follower.nominal.position(ts), axis=1) > ON_PATH_TOL_M
    assert s["e1_times_s"][0] == 0.0 and plan_off.any()
    assert s["left_path_s"] == pytest.approx(ts[np.argmax(plan_off)]) and 0.5 < s["left_path_s"] < 1.5
    assert "left at 0.00" not in _back_on_path(s)
    tracking = s["tracking_error_m"]
    assert 0.0 < tracking["p95"] <= tracking["max"] < 0.25
    assert tracking["max"] == pytest.approx(s["bridge"]["tracking_error_m"]["max"], abs=0.02)  # 1/10 ms


def _flown_offline(plan, frame_offset_enu_m: np.ndarray, start_enu_m: np.ndarray, horizon_s: float) -> float:
    """The largest distance (m) from the plan of the built-in vehicle's model (sitl.make_dynamics)
    flying it from start_enu_m with every setpoint on time: a 50 Hz stream sampled at its tick,
    physics steps of PHYSICS_DT_S; the plan's own tracking error, with no delivery in it."""
    from ebca.mavlink_bridge.dynamics import Target
    from ebca.mavlink_bridge.frames import enu_to_ned, ned_to_enu
    from ebca.mavlink_bridge.sitl import PHYSICS_DT_S, make_dynamics

    home = enu_to_ned(np.asarray(start_enu_m) - frame_offset_enu_m)
    dyn = make_dynamics(SitlConfig(home_ned_m=tuple(float(x) for x in home)))
    n_steps = int(round(horizon_s / PHYSICS_DT_S))
    per_tick = int(round(0.02 / PHYSICS_DT_S))
    worst, target = 0.0, None
    for k in range(n_steps):
        t = k * PHYSICS_DT_S
        if k % per_tick == 0:
            target = Target(enu_to_ned(plan.position(t) - frame_offset_enu_m), enu_to_ned(plan.velocity(t)),
                            enu_to_ned(plan.acceleration(t)))
        state = dyn.step(PHYSICS_DT_S, target)
        p = ned_to_enu(state.position_ned_m) + frame_offset_enu_m
        worst = max(worst, float(np.linalg.norm(p - plan.position(t + PHYSICS_DT_S))))
    return worst


def test_tlog_replay_reproduces_the_flown_trace(paper3_flown, tmp_path):
    import shutil
    import subprocess

    from ebca.cli import main

    res, s, out, _ = paper3_flown
    assert main(["replay-tlog", str(out / "run.tlog"), "--out", str(tmp_path), "--no-plots"]) == 0
    live = list(csv.DictReader(open(out / "live" / "trace.csv")))
    again = list(csv.DictReader(open(tmp_path / "trace.csv")))
    cols = ("follower_x", "follower_y", "follower_z")
    grid = np.arange(0.0, PAPER3.horizon_s, 0.01)

    def on_grid(rows):
        t = np.array([float(r["t"]) for r in rows])
        return np.stack([np.interp(grid, t, [float(r[c]) for r in rows]) for c in cols], axis=1)

    assert np.max(np.abs(on_grid(live) - on_grid(again))) < 1e-4
    import json

    replayed = json.loads((tmp_path / "summary.json").read_text())
    assert replayed["min_separation_m"] == pytest.approx(s["min_separation_m"], abs=1e-4)
    tool = shutil.which("mavlogdump.py")
    if tool:  # the recording reads with pymavlink's own tool
        dump = subprocess.run([tool, "--types", "SET_POSITION_TARGET_LOCAL_NED,LOCAL_POSITION_NED",
                               str(out / "run.tlog")], capture_output=True, text=True, timeout=60)
        assert "SET_POSITION_TARGET_LOCAL_NED" in dump.stdout and "LOCAL_POSITION_NED" in dump.stdout


def test_every_setpoint_flown_is_one_px4_accepts(paper3_flown):
    from ebca.mavlink_bridge.mav import mavutil
    from ebca.mavlink_bridge.setpoint import PX4_FRAMES, from_message, rejection_reason

    _, _, out, _ = paper3_flown
    log = mavutil.mavlink_connection(str(out / "run.tlog"))
    n = 0
    while (msg := log.recv_match(type="SET_POSITION_TARGET_LOCAL_NED")) is not None:
        if msg.get_srcComponent() != 191:
            continue
        n += 1
        sp = from_message(msg)
        assert rejection_reason(sp, PX4_FRAMES) is None and sp.type_mask == MASK_POS_VEL_ACC
        assert msg.target_system in (1, 2) and msg.target_component == 1
    log.close()
    assert n > 1000  # both vehicles, 12 s at 50 Hz and the approach


def test_a_truncated_recording_still_replays(paper3_flown, tmp_path):
    from ebca.mavlink_bridge.tlog import read_tlog

    _, _, out, _ = paper3_flown
    data = (out / "run.tlog").read_bytes()
    cut = tmp_path / "cut.tlog"
    cut.write_bytes(data[: len(data) - 7])  # a crash in the middle of the last record
    rec = read_tlog(cut)
    full = read_tlog(out / "run.tlog")
    assert len(full.reports) - len(rec.reports) <= 1 and len(full.setpoints) - len(rec.setpoints) <= 1


# --------------------------------------------------------------------------- an independent peer

def test_mavsdk_offboard_client_flies_the_builtin_px4():
    mavsdk = pytest.importorskip("mavsdk")
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.offboard import Offboard, PositionNedYaw

    v, url = px4_vehicle()
    port = int(url.rsplit(":", 1)[1])
    try:
        try:
            config = mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
            m = mavsdk.Mavsdk(config)
        except (OSError, RuntimeError) as exc:
            pytest.skip(f"MAVSDK cannot start here: {exc}")
        try:
            assert m.add_any_connection(f"udpin://127.0.0.1:{port}") == 0
            wait_for(lambda: m.system_count() > 0, 5, "MAVSDK to discover the vehicle")
            system = m.get_systems()[0]
            assert system.has_autopilot()
            off, act = Offboard(system), Action(system)
            off.set_position_ned(PositionNedYaw(1.0, 0.5, -1.0, 0.0))  # MAVSDK resends it at 20 Hz
            time.sleep(1.2)
            act.arm()
            off.start()  # MAVSDK's own DO_SET_MODE OFFBOARD, confirmed by its reading of the HEARTBEAT
            wait_for(lambda: np.linalg.norm(v.state.position_ned_m - [1.0, 0.5, -1.0]) < 0.1, 6,
                     "the vehicle to reach MAVSDK's target")
            assert v.mode == "OFFBOARD" and v.armed and v.rules.dropped == 0
        finally:
            m.destroy()
    finally:
        v.stop()


def test_through_mavproxy_as_a_router(tmp_path):
    """vehicle <-> MAVProxy <-> bridge, a usual topology; MAVProxy decodes the modes itself."""
    import shutil
    import subprocess

    tool = shutil.which("mavproxy.py")
    if tool is None:
        pytest.skip("MAVProxy not installed (pip install mavproxy)")
    from ebca.mavlink_bridge.tlog import read_tlog

    a, b = free_port(), free_port()
    v = SitlVehicle(SitlConfig("px4", api_port=a, listen_port=free_port(), heartbeat_hz=FAST_HEARTBEAT_HZ))
    v.start()
    proxy = subprocess.Popen([tool, f"--master=udpin:127.0.0.1:{a}", f"--out=udpout:127.0.0.1:{b}",
                              "--daemon", "--non-interactive", f"--state-basedir={tmp_path}", "--logfile",
                              str(tmp_path / "proxy.tlog")],
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        res = run_mission(mission(f"udpin:127.0.0.1:{b}", 1.0))
        assert res.exit_code == 0, res.message
        assert v.mode == "AUTO.LOITER" and v.rules.dropped == 0
    finally:
        proxy.terminate()
        try:
            out, _ = proxy.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            proxy.kill()
            out, _ = proxy.communicate()
        v.stop()
    assert "Mode OFFBOARD" in out and "ARMED" in out  # MAVProxy's own reading of the HEARTBEAT
    assert len(read_tlog(tmp_path / "proxy.tlog").setpoints) > 40  # our packets, in MAVProxy's recording


def test_sigterm_during_a_stream_holds_loiters_and_exits_130(tmp_path, capsys):
    """A service manager's `kill` (SIGTERM) stops `ebca stream` as Ctrl-C does: the stream
    brakes and the vehicle is left in LOITER, still flying, instead of losing its setpoints."""
    import json
    import os
    import signal

    from ebca.cli import main

    v, url = ardupilot_vehicle()
    sent = threading.Event()

    def kill_when_streaming() -> None:
        t_end = time.monotonic() + 30.0
        while time.monotonic() < t_end and not sent.is_set():
            if v.mode == "GUIDED" and v.armed and len(v.setpoint_times) > 50:
                sent.set()
                os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.05)

    previous = signal.getsignal(signal.SIGTERM)
    threading.Thread(target=kill_when_streaming, daemon=True).start()
    try:
        code = main(["stream", "paper-3", "--autopilot", "ardupilot", "--connect", url, "--out",
                     str(tmp_path), "--horizon-s", "12", "--lookahead-s", "3", "--no-plots"])
        text = capsys.readouterr().out
        assert sent.is_set()
        assert code == 130, text
        assert "HOLD: SIGTERM" in text and v.mode == "LOITER" and v.armed
        if (tmp_path / "summary.json").is_file():  # the signal came after the bring-up
            summary = json.loads((tmp_path / "summary.json").read_text())
            assert summary["bridge"]["exit_reason"] == "interrupted"
            assert summary["bridge"]["hold"]["reason"] == "SIGTERM"
        assert signal.getsignal(signal.SIGTERM) == previous  # the handler is the stream's only
    finally:
        sent.set()
        v.stop()
