"""The built-in SITL-style vehicle: PX4 or ArduPilot rules over a real MAVLink link.

It speaks to the bridge exactly where the real autopilot would (PX4: UDP, sends to
14540 + N and listens on 14580 + N, system id N + 1; ArduPilot: TCP server 5760 + 10 N),
runs the autopilot's mode and command rules (px4.py / ardupilot.py), flies its dynamics
(dynamics.py: a position-controlled point mass until the quadrotor model lands) and
publishes HEARTBEAT (1 Hz), LOCAL_POSITION_NED, ATTITUDE, POSITION_TARGET_LOCAL_NED
(what it tracks), COMMAND_ACK and TIMESYNC answers (ArduPilot: GPS_GLOBAL_ORIGIN, and no
LOCAL_POSITION_NED until its EKF has an origin: `gps_fix_after_s`, SET_GPS_GLOBAL_ORIGIN),
and (PX4) its own TIMESYNC requests (tc1 = 0, ts1 = its boot time in ns, 1 Hz: the rate is
this model's, not measured on PX4), whose answers it matches by ts1 for a round trip and a
clock offset, as PX4's timesync does (an answer it did not ask for is counted, not used);
optionally on a second UDP link too, as PX4's GCS link (`gcs_port`: a ground station watching
while the bridge flies). Faults on its (API) link: delay, drop, duplicate, reorder, freeze.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

import numpy as np

from .ardupilot import SITL_HOME, ArduPilotBehaviour
from .dynamics import PointMassDynamics, QuadrotorDynamics, VehicleState
from .mav import mavlink
from .px4 import Px4Behaviour
from .transport import Faults, FaultyOutbox, TcpServerLink, UdpLink

__all__ = ["SitlConfig", "SitlVehicle", "make_dynamics", "px4_ports", "ardupilot_port"]

PHYSICS_DT_S = 0.005
MAX_DYN_STEP_S = 0.05  # the longest single integration step of the dynamics
MAX_CATCH_UP_S = 0.25  # a longer gap between steps (a suspended process) is not flown


def px4_ports(instance: int) -> tuple[int, int]:
    """(the API port it sends to, the port it listens on)."""
    return 14540 + instance, 14580 + instance


def ardupilot_port(instance: int) -> int:
    return 5760 + 10 * instance


@dataclass
class SitlConfig:
    autopilot: str = "px4"
    instance: int = 0
    system_id: int | None = None  # default: PX4 N + 1, ArduPilot 1 + N
    host: str = "127.0.0.1"
    api_port: int | None = None  # PX4: where it sends; ArduPilot: the TCP port it serves
    listen_port: int | None = None  # PX4 only
    home_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    position_rate_hz: float = 50.0
    heartbeat_hz: float = 1.0  # PX4 and ArduPilot: 1 Hz
    faults: Faults = field(default_factory=Faults)
    signing_key: bytes | None = None
    dynamics: str = "quadrotor"  # or "point_mass"
    # a vehicle that lags its setpoints: a constant force on the quadrotor (local NED, N; its
    # position settles off the setpoint by about f / (m k_p)), a speed cap on the point mass
    wind_force_ned_n: tuple[float, float, float] = (0.0, 0.0, 0.0)
    v_max_mps: float = 12.0
    # a second link as PX4's GCS link (PX4 SITL: listens on 18570 + N, sends to 14550): the same
    # telemetry, commands answered there, no faults; None: no such link
    gcs_port: int | None = None
    gcs_listen_port: int | None = None
    # its own TIMESYNC requests on every link, this often; None: PX4 1 s, ArduPilot none (0: none)
    timesync_period_s: float | None = None
    # ArduPilot: when its EKF origin sets itself (its first good GPS fix, at SITL_HOME), seconds after
    # start; None: never (no GPS: only a SET_GPS_GLOBAL_ORIGIN gives it one)
    gps_fix_after_s: float | None = 0.0


def make_dynamics(cfg: SitlConfig):
    """The vehicle's motion model: the 6-DOF quadrotor (model/vehicle.py), or the
    position-controlled point mass (`dynamics = "point_mass"`, cheaper)."""
    if cfg.dynamics == "point_mass":
        return PointMassDynamics(cfg.home_ned_m, v_max_mps=cfg.v_max_mps)
    params = None
    if any(cfg.wind_force_ned_n):
        from ebca.model.quadrotor import QuadrotorParams

        from .frames import ned_to_enu

        wind = ned_to_enu(cfg.wind_force_ned_n)  # the model is ENU
        params = QuadrotorParams(wind_force_n=tuple(float(x) for x in wind),
                                 disturbance_bound_n=float(np.linalg.norm(wind)))
    return QuadrotorDynamics(cfg.home_ned_m, params)


class _Direct:
    """pymavlink's file object for the GCS link: straight out, no faults."""

    def __init__(self, link) -> None:
        self.link = link

    def write(self, buf: bytes) -> None:
        self.link.send(buf)


class SitlVehicle:
    """Run with ``start()`` (a thread) or ``run_forever()``; ``stop()`` ends it."""

    def __init__(self, cfg: SitlConfig) -> None:
        self.cfg = cfg
        n = cfg.instance
        if cfg.autopilot == "px4":
            api, listen = px4_ports(n)
            self.link = UdpLink(cfg.host, cfg.listen_port or listen, cfg.api_port or api)
            self.rules = Px4Behaviour(cfg.home_ned_m)
            self.system_id = cfg.system_id or n + 1
            self.mav_type = mavlink.MAV_TYPE_QUADROTOR
        elif cfg.autopilot == "ardupilot":
            self.link = TcpServerLink(cfg.host, cfg.api_port or ardupilot_port(n))
            self.rules = ArduPilotBehaviour(cfg.home_ned_m, SITL_HOME if cfg.gps_fix_after_s == 0.0 else None)
            self.system_id = cfg.system_id or n + 1
            self.mav_type = mavlink.MAV_TYPE_QUADROTOR
        else:
            raise ValueError(f"autopilot must be px4 or ardupilot, not {cfg.autopilot!r}")
        self.dyn = make_dynamics(cfg)
        self.state: VehicleState = self.dyn.state()
        self.out = FaultyOutbox(self.link, cfg.faults)
        self.mav = mavlink.MAVLink(self, srcSystem=self.system_id, srcComponent=1)
        self.mav.robust_parsing = True
        self.gcs_link = self.gcs = None
        if cfg.gcs_port is not None:
            self.gcs_link = UdpLink(cfg.host, cfg.gcs_listen_port or 18570 + n, cfg.gcs_port)
            self.gcs = mavlink.MAVLink(_Direct(self.gcs_link), srcSystem=self.system_id, srcComponent=1)
            self.gcs.robust_parsing = True
        if cfg.signing_key is not None:
            from .signing import sign_mav

            sign_mav(self.mav, cfg.signing_key)
        self.t0 = time.monotonic()
        self._now = self._last_step = self.t0
        self.intervals_s = {"LOCAL_POSITION_NED": 1.0 / cfg.position_rate_hz, "ATTITUDE": 0.1,
                            "POSITION_TARGET_LOCAL_NED": 1.0 / cfg.position_rate_hz,
                            "HEARTBEAT": 1.0 / cfg.heartbeat_hz}
        self._default_intervals_s = dict(self.intervals_s)
        self._next = dict.fromkeys(self.intervals_s, self.t0)
        self.gcs_intervals_s = dict(self.intervals_s)  # rates are per link, as in PX4
        self._gcs_next = dict(self._next)
        self.frozen = False
        self.lost_s = 0.0  # flight time not integrated (gaps between steps beyond MAX_CATCH_UP_S)
        self.foreign = 0
        self.received = 0
        self._halt = threading.Event()
        self._thread: threading.Thread | None = None
        self.last_target = None
        self.companion_heartbeats: list[tuple[float, int, int]] = []
        self.setpoint_times: list[float] = []
        period = cfg.timesync_period_s
        self.timesync_period_s = (1.0 if cfg.autopilot == "px4" else 0.0) if period is None else period
        self._ts_next = self.t0
        self._ts_pending: dict[int, float] = {}  # ts1 (boot ns) of its requests -> the time sent
        self.timesync_rtt_s: list[float] = []  # round trips of its requests, answered
        self.timesync_offset_ns: int | None = None  # the answerer's clock minus this one's (last)
        self.timesync_unmatched = 0  # answers to no request of its own

    # pymavlink writes packed messages through its file object: this vehicle
    def write(self, buf: bytes) -> None:
        self.out.write(buf, self._now)

    @property
    def mode(self) -> str:
        return self.rules.mode

    @property
    def armed(self) -> bool:
        return self.rules.armed

    def pilot_mode(self, name: str) -> None:
        """A pilot (RC switch) or the autopilot's own failsafe changes the mode."""
        from .ardupilot import COPTER_MODES
        from .px4 import _NAMES

        if isinstance(self.rules, ArduPilotBehaviour):
            num = {v: k for k, v in COPTER_MODES.items()}[name]
            self.rules._set_mode(self._now, num, self.state)
        else:
            main, sub = {v: k for k, v in _NAMES.items()}[name]
            self.rules._set_mode(self._now, main, sub, self.state)

    def pilot_disarm(self) -> None:
        self.rules.armed = False
        self.rules.events.append((self._now, "disarmed by the pilot"))

    def freeze(self) -> None:
        """Stop answering: nothing is read or sent from now on (a hung autopilot link)."""
        self.frozen = True

    # ------------------------------------------------------------------ inputs
    def _handle(self, msg, now: float, reply=None) -> None:
        """One message from a link; commands are answered on the link they came by (reply)."""
        reply = self.mav if reply is None else reply
        kind = msg.get_type()
        if kind == "BAD_DATA":
            return
        self.received += 1
        target = getattr(msg, "target_system", None)
        if target not in (None, 0, self.system_id):
            self.foreign += 1
            return
        r, s = self.rules, self.state
        if kind == "HEARTBEAT" and msg.type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER:
            self.companion_heartbeats.append((now, msg.get_srcSystem(), msg.get_srcComponent()))
        if kind == "SET_POSITION_TARGET_LOCAL_NED":
            self.setpoint_times.append(now)
            if isinstance(r, ArduPilotBehaviour):
                r.on_setpoint(now, msg, s)
            else:
                r.on_setpoint(now, msg)
        elif kind == "COMMAND_LONG":
            params = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
            origin_asked = False
            if msg.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
                rates = self.gcs_intervals_s if reply is self.gcs else self.intervals_s
                result = self._set_interval(int(msg.param1), msg.param2, rates)
            elif msg.command == mavlink.MAV_CMD_REQUEST_MESSAGE and isinstance(r, ArduPilotBehaviour):
                origin_asked = int(msg.param1) == mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN
                result = mavlink.MAV_RESULT_ACCEPTED if origin_asked else mavlink.MAV_RESULT_UNSUPPORTED
            else:
                result = r.on_command(now, msg.command, params, s)
            reply.command_ack_send(msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
            if origin_asked and r.origin is not None:  # (nothing while there is none, as ArduPilot)
                self._send_origin([reply])
        elif kind == "SET_GPS_GLOBAL_ORIGIN" and isinstance(r, ArduPilotBehaviour):
            if r.on_set_origin(now, msg):
                self._send_origin()
        elif kind == "SET_MODE" and isinstance(r, ArduPilotBehaviour):
            r.on_set_mode(now, msg.custom_mode, s)
        elif kind == "TIMESYNC" and msg.tc1 == 0:  # a request: PX4 and ArduPilot answer with their clock
            reply.timesync_send(int((now - self.t0) * 1e9), msg.ts1)
        elif kind == "TIMESYNC":  # an answer: a round trip where it answers one of its own requests
            sent = self._ts_pending.pop(msg.ts1, None)
            if sent is None:
                self.timesync_unmatched += 1
            else:
                self.timesync_rtt_s.append(now - sent)
                # PX4's estimate: the answerer's time at the midpoint of the round trip
                self.timesync_offset_ns = int(msg.tc1 - (msg.ts1 + (now - self.t0) * 1e9) / 2)

    def _send_origin(self, links=None) -> None:
        """GPS_GLOBAL_ORIGIN (degE7, degE7, mm) on the given links (default: every link, as ArduPilot
        does when its origin is set)."""
        lat, lon, alt = self.rules.origin
        for out in links or [m for m in (self.mav, self.gcs) if m is not None]:
            out.gps_global_origin_send(int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1e3)))

    def _set_interval(self, msg_id: int, interval_us: float, rates: dict[str, float]) -> int:
        names = {mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: "LOCAL_POSITION_NED",
                 mavlink.MAVLINK_MSG_ID_ATTITUDE: "ATTITUDE",
                 mavlink.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: "POSITION_TARGET_LOCAL_NED"}
        if msg_id not in names:
            return mavlink.MAV_RESULT_UNSUPPORTED
        name = names[msg_id]  # MAVLink: -1 stops the message, 0 restores its default rate
        default = self._default_intervals_s[name]
        rates[name] = 1e9 if interval_us < 0 else default if interval_us == 0 else \
            max(interval_us * 1e-6, 0.005)
        return mavlink.MAV_RESULT_ACCEPTED

    # ------------------------------------------------------------------ outputs
    def _telemetry(self, now: float) -> None:
        boot_ms = int((now - self.t0) * 1000) & 0xFFFFFFFF
        links = [(self.mav, self.intervals_s, self._next)]
        if self.gcs is not None:
            links.append((self.gcs, self.gcs_intervals_s, self._gcs_next))
        for out, rates, due in links:
            for name, interval in rates.items():
                if now < due[name]:
                    continue
                due[name] = max(due[name] + interval, now - interval)
                self._emit(out, name, boot_ms)
        if self.timesync_period_s > 0 and now >= self._ts_next:
            self._ts_next = max(self._ts_next + self.timesync_period_s, now)
            ts1 = int((now - self.t0) * 1e9)
            self._ts_pending[ts1] = now
            while len(self._ts_pending) > 64:
                self._ts_pending.pop(next(iter(self._ts_pending)))
            for out, _, _ in links:
                out.timesync_send(0, ts1)

    def _emit(self, out, name: str, boot_ms: int) -> None:
        """One telemetry message on one link."""
        s, r = self.state, self.rules
        if name == "HEARTBEAT":
            base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
                mavlink.MAV_MODE_FLAG_SAFETY_ARMED if r.armed else 0)
            status = mavlink.MAV_STATE_ACTIVE if r.armed else mavlink.MAV_STATE_STANDBY
            out.heartbeat_send(self.mav_type, r.autopilot, base, r.custom_mode, status)
        elif name == "LOCAL_POSITION_NED":
            if getattr(r, "origin", True) is None:
                return  # ArduPilot without an EKF origin knows no position relative to it: none sent
            p, v = s.position_ned_m, s.velocity_ned_mps
            out.local_position_ned_send(boot_ms, *map(float, p), *map(float, v))
        elif name == "ATTITUDE":
            roll, pitch = s.attitude_rad()
            out.attitude_send(boot_ms, roll, pitch, 0.0, 0.0, 0.0, 0.0)
        elif name == "POSITION_TARGET_LOCAL_NED" and r.setpoint is not None:
            sp = r.setpoint
            out.position_target_local_ned_send(boot_ms, sp.frame, sp.type_mask, *sp.position_ned_m,
                                           *sp.velocity_ned_mps, *sp.accel_ned_mps2, sp.yaw_ned_rad, 0.0)

    # ------------------------------------------------------------------ the loop
    def step(self, now: float) -> None:
        self._now = now
        f = self.cfg.faults
        if f.freeze_after_s is not None and now - self.t0 >= f.freeze_after_s:
            self.frozen = True
        if self.frozen:
            return
        data = self.link.recv()
        if data:
            try:
                msgs = self.mav.parse_buffer(data) or []
            except mavlink.MAVError:
                msgs = []
            for msg in msgs:
                self._handle(msg, now)
        if self.gcs_link is not None and (data := self.gcs_link.recv()):
            try:
                msgs = self.gcs.parse_buffer(data) or []
            except mavlink.MAVError:
                msgs = []
            for msg in msgs:
                self._handle(msg, now, reply=self.gcs)
        fix = self.cfg.gps_fix_after_s
        if fix is not None and getattr(self.rules, "origin", True) is None and now - self.t0 >= fix:
            if self.rules.set_origin(now, *SITL_HOME):  # the first good GPS fix sets the EKF origin
                self._send_origin()
        self.rules.tick(now, self.state)
        self.last_target = self.rules.target(now, self.state)
        # the real elapsed time, in steps of at most MAX_DYN_STEP_S: a starved thread (a loaded
        # machine) must not slow the vehicle down against the wall clock its reports are stamped
        # on (a real vehicle's physics never waits; before, a 113 ms gap lost 63 ms of flight and read
        # as 4 cm of tracking error); beyond MAX_CATCH_UP_S (a suspended process) the rest is dropped
        elapsed = max(now - self._last_step, 1e-4)
        self._last_step = now
        if elapsed > MAX_CATCH_UP_S:
            self.lost_s += elapsed - MAX_CATCH_UP_S
            elapsed = MAX_CATCH_UP_S
        while elapsed > 1e-12:
            dt = min(elapsed, MAX_DYN_STEP_S)
            self.state = self.dyn.step(dt, self.last_target)
            elapsed -= dt
        self._telemetry(now)
        self.out.flush(now)

    def run_forever(self) -> None:
        deadline = time.monotonic()
        while not self._halt.is_set():
            deadline += PHYSICS_DT_S
            delay = deadline - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -0.1:  # far behind (a suspended process): do not replay the backlog
                deadline = time.monotonic()
            self.step(time.monotonic())
        self.link.close()
        if self.gcs_link is not None:
            self.gcs_link.close()

    def start(self) -> SitlVehicle:
        self._thread = threading.Thread(target=self.run_forever, name=f"sitl-{self.cfg.autopilot}",
                                        daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._halt.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def position_enu_m(self) -> np.ndarray:
        from .frames import ned_to_enu

        return ned_to_enu(self.state.position_ned_m)
