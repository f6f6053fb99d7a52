"""ArduPilot Copter's guided rules, both sides (autopilot-facts.md, ArduCopter mode_guided).

* SITL serves MAVLink on TCP 5760 + 10 N; the vehicle's system id is SYSID_THISMAV (1).
* GUIDED is custom mode 4. Arm, then MAV_CMD_NAV_TAKEOFF; position targets are ignored
  outside GUIDED and before the takeoff. Frames LOCAL_NED, LOCAL_OFFSET_NED, BODY_NED and
  BODY_OFFSET_NED are accepted.
* No proof of life for position targets (GUID_TIMEOUT, 3 s, applies to velocity and
  acceleration targets only): a companion that stalls leaves the copter on the last
  target, so the bridge's own hold is what stops it. A position + velocity + acceleration
  target (what the bridge sends) keeps its position after GUID_TIMEOUT and loses its velocity
  and acceleration (ModeGuided::posvelaccel_control_run zeroes them): the copter flies to the
  last position sent and hovers there.
* Type masks (GCS_Mavlink.cpp): a group is ignored when any of its bits is set; a frame or a
  combination GUIDED does not take stops the copter (mode_guided.init: brake to hover) instead
  of being dropped (setpoint.ardupilot_rejection_reason).
* The EKF origin (ardupilot.org/dev "Setting Home and/or EKF origin"; GCS_Common.cpp): without
  one ArduPilot sends no LOCAL_POSITION_NED (send_local_position needs the position relative to
  the origin), refuses the modes that need a position (GUIDED, LOITER, RTL, BRAKE: "requires
  position"), arming in them, and the takeoff. It sets the origin itself at its first good GPS
  fix; without a GPS (indoor, a SITL without one) a ground station or companion sends
  SET_GPS_GLOBAL_ORIGIN (lat/lon degE7, altitude MSL mm): a valid location sets it once (it
  cannot be moved after), an invalid one is dropped silently, and on setting it the vehicle
  sends GPS_GLOBAL_ORIGIN on every link; MAV_CMD_REQUEST_MESSAGE(49) asks for it again (accepted,
  and nothing sent while there is none).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .dynamics import Target
from .mav import mavlink
from .px4 import _result, _target_of, refused
from .setpoint import (
    ACC_BITS,
    ARDUPILOT_FRAMES,
    MASK_VEL,
    POS_BITS,
    VEL_BITS,
    Setpoint,
    ardupilot_rejection_reason,
    from_message,
)

__all__ = ["ARDUPILOT", "ArduPilotBehaviour", "COPTER_MODES", "SITL_HOME", "DEFAULT_ORIGIN_TIMEOUT_S",
           "parse_origin", "valid_origin"]

COPTER_MODES = {0: "STABILIZE", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER", 6: "RTL", 9: "LAND",
                17: "BRAKE"}
GUIDED, LOITER, RTL, LAND, BRAKE, STABILIZE = 4, 5, 6, 9, 17, 0
GUID_TIMEOUT_S = 3.0
TAKEOFF_CLIMB_MPS = 2.5
NEEDS_POSITION = (GUIDED, LOITER, RTL, BRAKE)  # ArduCopter modes whose requires_GPS() is true
SITL_HOME = (-35.363261, 149.165230, 584.0)  # ArduPilot SITL's default home (CMAC): lat, lon deg, alt MSL m
# how long the bridge waits for ArduPilot's EKF origin (a GPS fix after boot takes seconds to
# tens of seconds): our bound, long enough for a SITL's or an outdoor vehicle's first fix
DEFAULT_ORIGIN_TIMEOUT_S = 30.0
ORIGIN_RESEND_S = 1.0  # SET_GPS_GLOBAL_ORIGIN is a message, not a command: resent until confirmed
NO_ORIGIN_FIX = ("give it one with --ekf-origin LAT,LON,ALT_M (the bridge sends SET_GPS_GLOBAL_ORIGIN), "
                 "or let it get a GPS fix first (--origin-timeout-s to wait longer)")


def valid_origin(lat_deg: float, lon_deg: float, alt_m: float) -> bool:
    """ArduPilot's check_latlng (|lat| <= 90, |lon| <= 180), and an altitude MAVLink's int32 mm holds."""
    import math

    return (all(math.isfinite(x) for x in (lat_deg, lon_deg, alt_m)) and abs(lat_deg) <= 90.0
            and abs(lon_deg) <= 180.0 and abs(alt_m) <= 2.0e6)


def parse_origin(text: str) -> tuple[float, float, float]:
    """`LAT,LON,ALT_M` (degrees WGS84, metres above mean sea level) -> a valid origin, else SpecError."""
    from ebca.model.spec import SpecError

    try:
        lat, lon, alt = (float(x) for x in text.split(","))
    except ValueError:
        lat = lon = alt = float("nan")
    if not valid_origin(lat, lon, alt):
        raise SpecError("--ekf-origin", "ekf_origin", "LAT,LON,ALT_M: latitude in [-90, 90] and longitude in "
                        "[-180, 180] degrees, altitude above mean sea level in metres", text)
    return lat, lon, alt


class _ArduPilotBridge:
    name = "ardupilot"
    frames = ARDUPILOT_FRAMES
    stream_before_entry = False  # setpoints before GUIDED and the takeoff are ignored anyway
    offboard_timeout_s = GUID_TIMEOUT_S  # the bridge's reports go stale after this (realtime.StaleReport)
    # what the vehicle does once the bridge falls silent (autopilot-facts.md, GUID_TIMEOUT)
    after_silence = ("ArduCopter stays in GUIDED on the last target, the braked rest point (position "
                     f"targets have no proof-of-life timeout; GUID_TIMEOUT = {GUID_TIMEOUT_S:g} s ends only "
                     "its velocity and acceleration)")

    @staticmethod
    def default_url(instance: int = 0) -> str:
        return f"tcp:127.0.0.1:{5760 + 10 * instance}"

    @staticmethod
    def mode_name(custom_mode: int) -> str:
        return COPTER_MODES.get(custom_mode, f"mode {custom_mode}")

    @staticmethod
    def in_control(custom_mode: int) -> bool:
        return custom_mode == GUIDED

    def enter(self, link, stream, say, takeoff_alt_m: float) -> None:
        """GUIDED (confirmed by HEARTBEAT), arm (confirmed), takeoff to the start height."""
        from .link import LinkError

        res = link.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, GUIDED)
        say(f"DO_SET_MODE GUIDED: {_result(res)}")
        refused(res, "GUIDED")
        link.wait(lambda v: self.in_control(v.custom_mode), 3.0, "HEARTBEAT reporting GUIDED")
        if not link.view.armed:
            res = link.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            say(f"ARM: {_result(res)}")
            refused(res, "arming")
            link.wait(lambda v: v.armed, 3.0, "HEARTBEAT reporting armed")
        res = link.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, takeoff_alt_m)
        say(f"TAKEOFF to {takeoff_alt_m:.2f} m: {_result(res)}")
        if res != mavlink.MAV_RESULT_ACCEPTED:
            raise LinkError(f"takeoff refused ({_result(res)})")
        link.wait(lambda v: v.position_ned_m is not None and -v.position_ned_m[2] >= takeoff_alt_m - 0.1,
                  4.0 + takeoff_alt_m / TAKEOFF_CLIMB_MPS, f"the climb to {takeoff_alt_m:.2f} m")

    def ensure_origin(self, link, origin: tuple[float, float, float] | None, timeout_s: float, say) -> None:
        """Make sure the EKF has an origin before anything needs a position (ArduPilot sends no
        LOCAL_POSITION_NED and refuses GUIDED without one): ask for GPS_GLOBAL_ORIGIN; if there is
        none, send SET_GPS_GLOBAL_ORIGIN when `origin` is given (resent each second until the
        vehicle confirms it), else wait for the vehicle's own (its first GPS fix); both bounded by
        timeout_s, then a LinkError that names the fix."""
        from .link import LinkError

        def known(v) -> bool:  # GPS_GLOBAL_ORIGIN, or positions (they need an origin)
            return v.origin is not None or v.position_ned_m is not None

        if link.view.origin is None:  # (asked also when positions flow: the origin is said)
            try:
                link.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN,
                             timeout_s=1.5)
                link.wait(lambda v: v.origin is not None, 0.5, "GPS_GLOBAL_ORIGIN")
            except LinkError:
                pass  # none yet (or an ArduPilot without REQUEST_MESSAGE): the wait below decides
        if not known(link.view) and origin is None:
            say(f"ArduPilot reports no EKF origin: waiting up to {timeout_s:g} s for one (it sets it at its "
                f"first good GPS fix); without a GPS, {NO_ORIGIN_FIX}")
            try:
                link.wait(known, timeout_s, "the EKF origin")
            except LinkError:
                raise LinkError(f"ArduPilot has no EKF origin after {timeout_s:g} s (no GPS fix: indoor, "
                                "or a vehicle or SITL without a GPS); without one it sends no "
                                f"LOCAL_POSITION_NED and refuses GUIDED: {NO_ORIGIN_FIX}") from None
        elif not known(link.view):
            lat, lon, alt = origin
            say(f"ArduPilot reports no EKF origin: SET_GPS_GLOBAL_ORIGIN {lat:.7f}, {lon:.7f}, {alt:.2f} m")
            deadline = link.clock() + timeout_s
            while not known(link.view):
                with link.lock:
                    link.mav.set_gps_global_origin_send(link.view.system_id or 1, int(round(lat * 1e7)),
                                                        int(round(lon * 1e7)), int(round(alt * 1e3)))
                try:
                    link.wait(known, max(min(ORIGIN_RESEND_S, deadline - link.clock()), 0.0),
                              "GPS_GLOBAL_ORIGIN")
                except LinkError:
                    if link.clock() >= deadline:
                        raise LinkError("ArduPilot did not confirm the EKF origin sent (no "
                                        f"GPS_GLOBAL_ORIGIN within {timeout_s:g} s): it takes "
                                        "SET_GPS_GLOBAL_ORIGIN only from a ground station's system id "
                                        "when SYSID_ENFORCE is set") from None
        o = link.view.origin
        if o is not None:
            mine = origin is not None and np.allclose(o, origin, atol=1e-6)
            say(f"EKF origin {o[0]:.7f}, {o[1]:.7f}, {o[2]:.2f} m (GPS_GLOBAL_ORIGIN)"
                + ("" if origin is None or mine else "; the vehicle already had it, --ekf-origin was not "
                   "used (ArduPilot sets its origin once)"))

    def leave(self, link, how: str) -> str:
        mode = LAND if how == "land" else LOITER
        link.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode,
                     timeout_s=1.5)
        link.wait(lambda v: v.custom_mode == mode, 2.0, f"HEARTBEAT reporting {COPTER_MODES[mode]}")
        return COPTER_MODES[mode]


ARDUPILOT = _ArduPilotBridge()


class ArduPilotBehaviour:
    """What the built-in vehicle does as ArduPilot Copter."""

    autopilot = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    frames = ARDUPILOT_FRAMES

    def __init__(self, home_ned_m=(0.0, 0.0, 0.0),
                 origin: tuple[float, float, float] | None = SITL_HOME) -> None:
        # the EKF origin (lat, lon deg, alt MSL m); None: none yet (no GPS fix, no SET_GPS_GLOBAL_ORIGIN)
        self.origin = None if origin is None else tuple(float(x) for x in origin)
        self.origins_dropped = 0  # invalid or repeated SET_GPS_GLOBAL_ORIGIN
        self.mode_num = STABILIZE
        self.armed = False
        self.home = np.asarray(home_ned_m, float)
        self.airborne = False
        self.takeoff_alt_m: float | None = None
        self.setpoint: Setpoint | None = None
        self.last_sp_s = -np.inf
        self.hold_point: np.ndarray | None = None
        self.dropped = 0
        self.ignored = 0
        self.accepted = 0
        self.events: list[tuple[float, str]] = []

    @property
    def custom_mode(self) -> int:
        return self.mode_num

    @property
    def mode(self) -> str:
        return COPTER_MODES.get(self.mode_num, str(self.mode_num))

    def _set_mode(self, now: float, mode: int, state) -> None:
        if mode != self.mode_num:
            self.mode_num = mode
            self.hold_point = state.position_ned_m.copy()
            self.setpoint = None
            self.events.append((now, self.mode))

    def set_origin(self, now: float, lat_deg: float, lon_deg: float, alt_m: float) -> bool:
        """The EKF origin, once (GCS_MAVLINK::set_ekf_origin): True if it was set now (the vehicle
        then sends GPS_GLOBAL_ORIGIN); an invalid location or a second origin is dropped."""
        if self.origin is not None or not valid_origin(lat_deg, lon_deg, alt_m):
            self.origins_dropped += 1
            return False
        self.origin = (lat_deg, lon_deg, alt_m)
        self.events.append((now, "EKF origin set"))
        return True

    def on_set_origin(self, now: float, msg) -> bool:
        """SET_GPS_GLOBAL_ORIGIN (degE7, degE7, mm)."""
        return self.set_origin(now, msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)

    def on_setpoint(self, now: float, msg, state=None) -> None:
        sp = from_message(msg)
        if self.mode_num != GUIDED or not self.airborne:
            self.ignored += 1  # outside GUIDED, or before the takeoff: ignored
            return
        if ardupilot_rejection_reason(sp) is not None:  # GUIDED stops: zero velocity, a brake to hover
            self.dropped += 1
            self.setpoint, self.last_sp_s = Setpoint((0.0, 0.0, 0.0), type_mask=MASK_VEL), now
            return
        mask = sp.type_mask  # any bit of a group set ignores the whole group (GCS_Mavlink.cpp)
        for bits in (POS_BITS, VEL_BITS, ACC_BITS):
            mask |= bits if mask & bits else 0
        sp = dataclasses.replace(sp, type_mask=mask)
        if sp.frame != mavlink.MAV_FRAME_LOCAL_NED and state is not None:  # offsets from here, yaw 0
            base = state.position_ned_m if sp.type_mask & POS_BITS != POS_BITS else np.zeros(3)
            sp = Setpoint(tuple(np.asarray(sp.position_ned_m) + base), sp.velocity_ned_mps,
                          sp.accel_ned_mps2, sp.type_mask, mavlink.MAV_FRAME_LOCAL_NED)
        self.setpoint, self.last_sp_s = sp, now
        self.accepted += 1

    def on_set_mode(self, now: float, mode: int, state) -> int:
        if mode not in COPTER_MODES:
            return mavlink.MAV_RESULT_UNSUPPORTED
        if mode in NEEDS_POSITION and self.origin is None:
            return mavlink.MAV_RESULT_FAILED  # "Mode change failed: requires position"
        self._set_mode(now, mode, state)
        return mavlink.MAV_RESULT_ACCEPTED

    def on_command(self, now: float, cmd: int, p: list[float], state) -> int:
        m = mavlink
        if cmd == m.MAV_CMD_DO_SET_MODE:
            return self.on_set_mode(now, int(p[1]), state)
        if cmd == m.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] >= 0.5:
                if self.mode_num not in (GUIDED, LOITER, STABILIZE, 2):
                    return m.MAV_RESULT_DENIED
                if self.mode_num in NEEDS_POSITION and self.origin is None:
                    return m.MAV_RESULT_FAILED  # PreArm: need a position estimate
                self.armed = True
                self.events.append((now, "armed"))
                return m.MAV_RESULT_ACCEPTED
            if state.on_ground or int(p[1]) == 21196:
                self.armed, self.airborne = False, False
                self.events.append((now, "disarmed"))
                return m.MAV_RESULT_ACCEPTED
            return m.MAV_RESULT_DENIED
        if cmd == m.MAV_CMD_NAV_TAKEOFF:
            if self.mode_num != GUIDED or not self.armed or not state.on_ground or self.origin is None:
                return m.MAV_RESULT_FAILED  # (without an origin: get_alt_cm(ABOVE_ORIGIN) fails)
            self.takeoff_alt_m = float(p[6])
            self.airborne = True
            self.events.append((now, f"takeoff {self.takeoff_alt_m:.2f} m"))
            return m.MAV_RESULT_ACCEPTED
        if cmd == m.MAV_CMD_NAV_LAND:
            self._set_mode(now, LAND, state)
            return m.MAV_RESULT_ACCEPTED
        return m.MAV_RESULT_UNSUPPORTED

    def tick(self, now: float, state) -> None:
        if self.armed and self.airborne and state.on_ground and self.mode_num in (LAND, RTL):
            self.armed, self.airborne = False, False
            self.events.append((now, "disarmed"))

    def target(self, now: float, state) -> Target | None:
        if not self.armed:
            return None
        p = state.position_ned_m
        hold = self.hold_point if self.hold_point is not None else p
        if self.mode_num == GUIDED:
            if not self.airborne:
                return Target(p.copy())
            if self.setpoint is not None:
                t = _target_of(self.setpoint)
                timed_out = now - self.last_sp_s > GUID_TIMEOUT_S
                if timed_out and (t.velocity_ned_mps is not None or t.accel_ned_mps2 is not None):
                    # velocity and acceleration time out, a position is kept (posvelaccel_control_run)
                    return Target(t.position_ned_m, np.zeros(3) if t.position_ned_m is None else None)
                return t
            if self.takeoff_alt_m is not None:
                return Target(np.array([hold[0], hold[1], -self.takeoff_alt_m]))
            return Target(hold)
        if self.mode_num == LAND:
            return Target(None, np.array([0.0, 0.0, 0.5]))
        if self.mode_num == RTL:
            if np.linalg.norm(p[:2] - self.home[:2]) > 0.3:
                return Target(np.array([self.home[0], self.home[1], min(p[2], -1.0)]))
            return Target(None, np.array([0.0, 0.0, 0.5]))
        return Target(hold)
