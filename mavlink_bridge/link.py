"""The bridge's side of one vehicle link: a receive thread, the vehicle as last reported,
commands with COMMAND_ACK, and a lock so the stream and the handshake can both send.

Only packets from the expected system id (once known) and its autopilot component are
used; the others are counted as foreign. With signing on, pymavlink rejects unsigned
and wrongly signed packets before they get here (counted in ``signing_counts``).

TIMESYNC (MAVLink's time synchronisation protocol v2) goes both ways on this link, and
the two are kept apart by tc1: a TIMESYNC with tc1 == 0 is a *request*; the vehicle's
(PX4 sends them and filters its clock offset to the companion from the answers) is
answered at once with tc1 = the link's clock as epoch nanoseconds (the clock of the
bridge's own requests and of its recording) and ts1 = the request's ts1. A TIMESYNC with
tc1 != 0 is an *answer*: a round trip only where its ts1 is one of the bridge's own
pending requests (``timesync_request``); any other answer (to a ground station's request
seen through a router, or a second answer to the same request) is counted, never taken
as a round trip, and a request is never taken as an answer.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .mav import BRIDGE_COMPONENT_ID, connect, mavlink

__all__ = ["Link", "VehicleView", "LinkError", "TIMESYNC_PENDING_MAX"]

TIMESYNC_PENDING_MAX = 64  # the bridge's own unanswered requests kept (1 Hz: the last minute or so)


class LinkError(RuntimeError):
    """The vehicle did not answer as an autopilot must (the message says what failed)."""


@dataclass
class VehicleView:
    """The vehicle as it last reported itself (local NED, wall-clock receive times)."""

    system_id: int | None = None
    component_id: int = 1
    autopilot: int | None = None
    heartbeat_s: float | None = None
    custom_mode: int = 0
    base_mode: int = 0
    position_ned_m: np.ndarray | None = None
    velocity_ned_mps: np.ndarray | None = None
    position_s: float | None = None
    time_boot_ms: int = 0
    target_echo: object | None = None  # last POSITION_TARGET_LOCAL_NED
    history: list[tuple[float, tuple[float, ...]]] = field(default_factory=list)
    boot_ms: list[int] = field(default_factory=list)  # each history entry's time_boot_ms (vehicle clock)
    acks: dict[int, tuple[int, float]] = field(default_factory=dict)
    statustext: list[str] = field(default_factory=list)
    origin: tuple[float, float, float] | None = None  # GPS_GLOBAL_ORIGIN: lat, lon deg, alt MSL m

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)


class Link:
    def __init__(self, url: str, expected_system: int | None = None, *, signing_key: bytes | None = None,
                 recorder=None, clock: Callable[[], float] = time.monotonic) -> None:
        self.conn = connect(url, source_system=expected_system or 1, source_component=BRIDGE_COMPONENT_ID)
        self.mav = self.conn.mav
        self.clock = clock
        # epoch = clock + this: the recording's stamps are the receive instants the bridge used
        self.epoch_offset_s = time.time() - clock()
        self.lock = threading.Lock()
        self.view = VehicleView(system_id=expected_system)
        self.changed = threading.Condition()
        self.foreign = 0
        self.received = 0
        self.acks_for_others = 0
        # TIMESYNC: the vehicle's requests answered (and answers that failed to send), the round
        # trips of the bridge's own requests (wall time sent, seconds), answers not to them
        self.timesync_answered = 0
        self.timesync_answer_errors = 0
        self.timesync_rtt: list[tuple[float, float]] = []
        self.timesync_unmatched = 0
        self._timesync_pending: dict[int, float] = {}  # ts1 (epoch ns) -> wall time sent
        self.recorder = recorder
        self._halt = threading.Event()
        if signing_key is not None:
            from .signing import enable_signing

            enable_signing(self.conn, signing_key)
        if recorder is not None:
            self.mav.set_send_callback(
                lambda m: recorder.write(m.get_msgbuf(), clock() + self.epoch_offset_s))
        self._thread = threading.Thread(target=self._run, name="mavlink-rx", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ receiving
    def _run(self) -> None:
        while not self._halt.is_set():
            try:
                msg = self.conn.recv_match(blocking=True, timeout=0.05)
            except (OSError, ValueError):
                if self._halt.is_set():
                    return
                time.sleep(0.01)
                continue
            if msg is None:
                continue
            self._take(msg)

    def _take(self, msg) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            return
        v, now = self.view, self.clock()
        src = msg.get_srcSystem()
        if kind == "HEARTBEAT" and v.heartbeat_s is None and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID \
                and v.system_id in (None, src) and msg.get_srcComponent() == mavlink.MAV_COMP_ID_AUTOPILOT1:
            v.system_id, v.component_id = src, msg.get_srcComponent()  # the first autopilot, or the expected
            self.mav.srcSystem = src  # a companion takes its vehicle's system id
        if self.recorder is not None:
            self.recorder.write(msg.get_msgbuf(), now + self.epoch_offset_s)
        if v.system_id is None:
            return  # nothing is known about the vehicle before its first HEARTBEAT
        if src != v.system_id or msg.get_srcComponent() != v.component_id:
            self.foreign += 1
            return
        self.received += 1
        if kind == "HEARTBEAT":
            v.heartbeat_s, v.custom_mode, v.base_mode, v.autopilot = now, msg.custom_mode, msg.base_mode, \
                msg.autopilot
        elif kind == "LOCAL_POSITION_NED":
            v.position_ned_m = np.array([msg.x, msg.y, msg.z])
            v.velocity_ned_mps = np.array([msg.vx, msg.vy, msg.vz])
            v.position_s, v.time_boot_ms = now, msg.time_boot_ms
            v.history.append((now, (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz)))
            v.boot_ms.append(int(msg.time_boot_ms))
        elif kind == "POSITION_TARGET_LOCAL_NED":
            v.target_echo = msg
        elif kind == "COMMAND_ACK":
            # an ACK addressed to another sender (a ground station's command, seen through a router)
            # is not the answer to ours: MAVLink 2 names its target (0 = not said, MAVLink 1)
            mine = (getattr(msg, "target_system", 0) in (0, self.mav.srcSystem)
                    and getattr(msg, "target_component", 0) in (0, BRIDGE_COMPONENT_ID))
            if mine:
                v.acks[msg.command] = (msg.result, now)
            else:
                self.acks_for_others += 1
        elif kind == "STATUSTEXT":
            v.statustext.append(msg.text)
        elif kind == "TIMESYNC":
            self._timesync_in(msg, now)
        elif kind == "GPS_GLOBAL_ORIGIN":
            v.origin = (msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
        with self.changed:
            self.changed.notify_all()

    def _timesync_in(self, msg, now: float) -> None:
        """The vehicle's TIMESYNC: a request (tc1 == 0) answered, or an answer matched to ours."""
        if msg.tc1 == 0:
            try:
                self.send(self.mav.timesync_send, self.timesync_now_ns(now), msg.ts1)
                self.timesync_answered += 1
            except OSError:
                self.timesync_answer_errors += 1
            return
        with self.lock:
            sent = self._timesync_pending.pop(msg.ts1, None)
        if sent is None:
            self.timesync_unmatched += 1  # not an answer to a request of ours (or answered already)
        else:
            self.timesync_rtt.append((sent, now - sent))

    def timesync_now_ns(self, now: float | None = None) -> int:
        """The link's clock as epoch nanoseconds: TIMESYNC's timestamps and the recording's."""
        return int(((self.clock() if now is None else now) + self.epoch_offset_s) * 1e9)

    def timesync_request(self) -> float:
        """Send a TIMESYNC request (tc1 = 0, ts1 = now as epoch ns) and keep it pending until
        its answer; the wall time it was sent. OSError (the socket gone) as ``send``."""
        t = self.clock()
        ts1 = self.timesync_now_ns(t)
        with self.lock:
            # registered before it leaves: the answer may come before this thread runs again
            self._timesync_pending[ts1] = t
            while len(self._timesync_pending) > TIMESYNC_PENDING_MAX:
                self._timesync_pending.pop(next(iter(self._timesync_pending)))
            try:
                self.mav.timesync_send(0, ts1)
            except OSError:
                self._timesync_pending.pop(ts1, None)
                raise
        return t

    def wait(self, predicate: Callable[[VehicleView], bool], timeout_s: float, what: str) -> None:
        deadline = self.clock() + timeout_s
        with self.changed:
            while not predicate(self.view):
                left = deadline - self.clock()
                if left <= 0:
                    raise LinkError(f"timed out after {timeout_s:.1f} s waiting for {what}")
                self.changed.wait(min(left, 0.05))

    # ------------------------------------------------------------------ sending
    def command(self, command: int, *params: float, timeout_s: float = 2.0, retries: int = 3) -> int:
        """COMMAND_LONG to the vehicle; the COMMAND_ACK result (retried on silence)."""
        p = list(params) + [0.0] * (7 - len(params))
        for attempt in range(retries):
            sent = self.clock()
            with self.lock:
                self.mav.command_long_send(self.view.system_id or 1, self.view.component_id, command,
                                           attempt, *p)
            try:
                self.wait(lambda v, sent=sent: command in v.acks and v.acks[command][1] >= sent,
                          timeout_s / retries, f"COMMAND_ACK for command {command}")
                return self.view.acks[command][0]
            except LinkError:
                continue
        raise LinkError(f"no COMMAND_ACK for command {command} within {timeout_s:.1f} s")

    def send(self, fn: Callable[..., None], *args) -> None:
        with self.lock:
            fn(*args)

    def close(self) -> None:
        self._halt.set()
        self._thread.join(timeout=1.0)
        try:
            self.conn.close()
        except OSError:
            pass
