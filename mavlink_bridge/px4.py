"""PX4's offboard rules, both sides: how the bridge enters and leaves OFFBOARD, and what
the built-in vehicle does to behave like PX4 (autopilot-facts.md, PX4 commander).

* Ports: instance N sends to UDP 14540 + N and listens on 14580 + N; system id N + 1.
* OFFBOARD (custom main mode 6) only after >= 1 s of setpoints at >= 2 Hz; the mode is
  confirmed from HEARTBEAT.custom_mode (main mode in bits 16-23, sub mode 24-31), not
  from COMMAND_ACK alone; arming in OFFBOARD without a live stream is rejected.
* COM_OF_LOSS_T = 1 s after the last setpoint PX4 leaves OFFBOARD for its failsafe
  (AUTO.RTL in the SIH default); it re-enters OFFBOARD when the stream resumes.
* Setpoints in frames other than LOCAL_NED / BODY_NED, with every field ignored, or
  with the FORCE bit, are dropped.
"""

from __future__ import annotations

import time

import numpy as np

from .dynamics import Target
from .mav import mavlink
from .setpoint import PX4_FRAMES, Setpoint, from_message, rejection_reason

__all__ = ["PX4", "Px4Behaviour", "px4_custom_mode", "px4_mode_name"]

MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_ACRO, MAIN_OFFBOARD = 1, 2, 3, 4, 5, 6
SUB_TAKEOFF, SUB_LOITER, SUB_MISSION, SUB_RTL, SUB_LAND = 2, 3, 4, 5, 6
COM_OF_LOSS_T_S = 1.0
STREAM_BEFORE_OFFBOARD_S = 1.0
STREAM_GAP_S = 0.5  # a stream at >= 2 Hz has no gap longer than this
_NAMES = {(MAIN_MANUAL, 0): "MANUAL", (MAIN_ALTCTL, 0): "ALTCTL", (MAIN_POSCTL, 0): "POSCTL",
          (MAIN_OFFBOARD, 0): "OFFBOARD", (MAIN_AUTO, SUB_TAKEOFF): "AUTO.TAKEOFF",
          (MAIN_AUTO, SUB_LOITER): "AUTO.LOITER", (MAIN_AUTO, SUB_MISSION): "AUTO.MISSION",
          (MAIN_AUTO, SUB_RTL): "AUTO.RTL", (MAIN_AUTO, SUB_LAND): "AUTO.LAND"}


def px4_custom_mode(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


def px4_mode_name(custom_mode: int) -> str:
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    return _NAMES.get((main, sub if main == MAIN_AUTO else 0), f"main {main} sub {sub}")


class _Px4Bridge:
    """The bridge's rules for PX4."""

    name = "px4"
    frames = PX4_FRAMES
    stream_before_entry = True  # PX4 needs the stream running before OFFBOARD
    offboard_timeout_s = COM_OF_LOSS_T_S  # the bridge's reports go stale after this (realtime.StaleReport)
    # what the vehicle does once the bridge falls silent (autopilot-facts.md, PX4 offboard loss)
    after_silence = (f"PX4 leaves OFFBOARD COM_OF_LOSS_T = {COM_OF_LOSS_T_S:g} s after the last setpoint "
                     "(the braked rest point) for its offboard-loss failsafe (COM_OBL_RC_ACT; AUTO.RTL in "
                     "the default SIH setup)")

    @staticmethod
    def default_url(instance: int = 0) -> str:
        return f"udpin:127.0.0.1:{14540 + instance}"

    @staticmethod
    def ensure_origin(link, origin, timeout_s: float, say) -> None:
        """Nothing to do: PX4 publishes LOCAL_POSITION_NED and takes OFFBOARD position targets with a
        valid local position, without a global origin (ardupilot.py: ArduPilot needs one)."""

    @staticmethod
    def mode_name(custom_mode: int) -> str:
        return px4_mode_name(custom_mode)

    @staticmethod
    def in_control(custom_mode: int) -> bool:
        return (custom_mode >> 16) & 0xFF == MAIN_OFFBOARD

    def enter(self, link, stream, say, takeoff_alt_m: float) -> None:
        """Stream >= 1 s, OFFBOARD (confirmed by HEARTBEAT), arm (confirmed)."""
        from .link import LinkError

        t_end = time.monotonic() + 5.0
        while stream.streaming_for_s() < STREAM_BEFORE_OFFBOARD_S + 0.1:
            if time.monotonic() > t_end:
                raise LinkError("the setpoint stream did not start")
            time.sleep(0.02)
        res = link.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                           MAIN_OFFBOARD)
        say(f"DO_SET_MODE OFFBOARD: {_result(res)}")
        refused(res, "OFFBOARD")
        link.wait(lambda v: self.in_control(v.custom_mode), 3.0, "HEARTBEAT reporting OFFBOARD")
        if not link.view.armed:
            res = link.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            say(f"ARM: {_result(res)}")
            refused(res, "arming")
            link.wait(lambda v: v.armed, 3.0, "HEARTBEAT reporting armed")

    def leave(self, link, how: str) -> str:
        """OFFBOARD -> AUTO.LOITER or AUTO.LAND; the mode reached (from HEARTBEAT)."""
        sub = SUB_LAND if how == "land" else SUB_LOITER
        link.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MAIN_AUTO, sub,
                     timeout_s=1.5)
        link.wait(lambda v: not self.in_control(v.custom_mode), 2.0, "HEARTBEAT leaving OFFBOARD")
        return px4_mode_name(link.view.custom_mode)


PX4 = _Px4Bridge()


def _result(code: int) -> str:
    from .mav import COMMAND_RESULT_NAMES

    return COMMAND_RESULT_NAMES.get(code, str(code))


REFUSALS = frozenset({mavlink.MAV_RESULT_DENIED, mavlink.MAV_RESULT_UNSUPPORTED, mavlink.MAV_RESULT_FAILED})


def refused(result: int, what: str) -> None:
    """Stop at a COMMAND_ACK that refuses (DENIED, UNSUPPORTED, FAILED): the mode or the arming
    will not come, so waiting for the HEARTBEAT to show it only hides why. Any other result
    (ACCEPTED, IN_PROGRESS, TEMPORARILY_REJECTED) is not proof either way: the HEARTBEAT decides."""
    from .link import LinkError

    if result in REFUSALS:
        raise LinkError(f"{what} refused by the autopilot (COMMAND_ACK {_result(result)})")


class Px4Behaviour:
    """What the built-in vehicle does as PX4: modes, commands, setpoint checks, failsafe."""

    autopilot = mavlink.MAV_AUTOPILOT_PX4
    frames = PX4_FRAMES

    def __init__(self, home_ned_m=(0.0, 0.0, 0.0)) -> None:
        self.main, self.sub = MAIN_AUTO, SUB_LOITER
        self.armed = False
        self.home = np.asarray(home_ned_m, float)
        self.setpoint: Setpoint | None = None
        self.last_sp_s = -np.inf
        self.stream_since_s = np.inf
        self.hold_point: np.ndarray | None = None
        self.offboard_lost = False
        self.dropped = 0
        self.accepted = 0
        self.events: list[tuple[float, str]] = []

    @property
    def custom_mode(self) -> int:
        return px4_custom_mode(self.main, self.sub if self.main == MAIN_AUTO else 0)

    @property
    def mode(self) -> str:
        return px4_mode_name(self.custom_mode)

    def _set_mode(self, now: float, main: int, sub: int, state) -> None:
        if (main, sub) != (self.main, self.sub):
            self.main, self.sub = main, sub
            self.hold_point = state.position_ned_m.copy()
            self.events.append((now, self.mode))

    def stream_live(self, now: float) -> bool:
        return now - self.last_sp_s <= STREAM_GAP_S

    # ------------------------------------------------------------------ inputs
    def on_setpoint(self, now: float, msg) -> None:
        sp = from_message(msg)
        if rejection_reason(sp, self.frames) is not None:
            self.dropped += 1
            return
        if sp.frame == mavlink.MAV_FRAME_BODY_NED:  # yaw 0: body axes are the local axes,
            sp = Setpoint(sp.position_ned_m, sp.velocity_ned_mps, sp.accel_ned_mps2, sp.type_mask,
                          mavlink.MAV_FRAME_LOCAL_NED)  # positions relative to the origin as PX4
        if not self.stream_live(now):
            self.stream_since_s = now
        self.setpoint, self.last_sp_s = sp, now
        self.accepted += 1

    def on_command(self, now: float, cmd: int, p: list[float], state) -> int:
        """COMMAND_LONG -> MAV_RESULT."""
        m = mavlink
        if cmd == m.MAV_CMD_DO_SET_MODE:
            if not int(p[0]) & m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return m.MAV_RESULT_UNSUPPORTED
            main, sub = int(p[1]), int(p[2])
            if main == MAIN_OFFBOARD:
                if not self.stream_live(now) or now - self.stream_since_s < STREAM_BEFORE_OFFBOARD_S:
                    return m.MAV_RESULT_DENIED  # no offboard signal yet
                self.offboard_lost = False
                self._set_mode(now, MAIN_OFFBOARD, 0, state)
                return m.MAV_RESULT_ACCEPTED
            if main == MAIN_AUTO and sub in (SUB_LOITER, SUB_RTL, SUB_LAND, SUB_TAKEOFF):
                self.offboard_lost = False
                self._set_mode(now, main, sub, state)
                return m.MAV_RESULT_ACCEPTED
            if main in (MAIN_POSCTL, MAIN_ALTCTL):
                self._set_mode(now, main, 0, state)
                return m.MAV_RESULT_ACCEPTED
            return m.MAV_RESULT_UNSUPPORTED
        if cmd == m.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] >= 0.5:
                if self.main == MAIN_OFFBOARD and not self.stream_live(now):
                    return m.MAV_RESULT_DENIED
                self.armed = True
                self.hold_point = state.position_ned_m.copy()
                self.events.append((now, "armed"))
                return m.MAV_RESULT_ACCEPTED
            if state.on_ground or int(p[1]) == 21196:
                self.armed = False
                self.events.append((now, "disarmed"))
                return m.MAV_RESULT_ACCEPTED
            return m.MAV_RESULT_DENIED
        if cmd == m.MAV_CMD_NAV_LAND:
            self._set_mode(now, MAIN_AUTO, SUB_LAND, state)
            return m.MAV_RESULT_ACCEPTED
        return m.MAV_RESULT_UNSUPPORTED

    # ------------------------------------------------------------------ the autopilot's loop
    def tick(self, now: float, state) -> None:
        if self.main == MAIN_OFFBOARD and now - self.last_sp_s > COM_OF_LOSS_T_S:
            self._set_mode(now, MAIN_AUTO, SUB_RTL, state)  # the failsafe action of the SIH setup
            self.offboard_lost = True
            self.events.append((now, "offboard lost"))
        elif self.offboard_lost and now - self.last_sp_s < 0.05:
            self.offboard_lost = False
            self._set_mode(now, MAIN_OFFBOARD, 0, state)
        if self.armed and state.on_ground and self.main == MAIN_AUTO and self.sub in (SUB_LAND, SUB_RTL):
            self.armed = False  # auto-disarm on landing
            self.events.append((now, "disarmed"))

    def target(self, now: float, state) -> Target | None:
        if not self.armed:
            return None
        hold = self.hold_point if self.hold_point is not None else state.position_ned_m
        if self.main == MAIN_OFFBOARD and self.setpoint is not None:
            return _target_of(self.setpoint)
        if self.main == MAIN_AUTO and self.sub == SUB_LAND:
            return Target(None, np.array([0.0, 0.0, 0.7]))
        if self.main == MAIN_AUTO and self.sub == SUB_RTL:
            return _rtl_target(state, self.home)
        return Target(hold)


def _target_of(sp: Setpoint) -> Target:
    from .setpoint import ACC_BITS, POS_BITS, VEL_BITS

    def used(bits, values):
        return None if (sp.type_mask & bits) == bits else np.asarray(values, float)

    return Target(used(POS_BITS, sp.position_ned_m), used(VEL_BITS, sp.velocity_ned_mps),
                  used(ACC_BITS, sp.accel_ned_mps2))


def _rtl_target(state, home: np.ndarray) -> Target:
    """RTL, simplified: fly home at the present height, then descend."""
    p = state.position_ned_m
    if np.linalg.norm(p[:2] - home[:2]) > 0.3:
        return Target(np.array([home[0], home[1], min(p[2], -1.0)]))
    return Target(None, np.array([0.0, 0.0, 0.7]))
