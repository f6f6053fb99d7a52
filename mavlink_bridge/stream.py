"""The real-time setpoint loop: absolute deadlines, a 1 Hz heartbeat, the hold.

Tick k is due at t_start + k * period (never sleep(period): the error would add up);
the thread sleeps to just before the deadline and spins the rest. A tick that comes
more than a period late is skipped, not replayed in a burst. Each tick samples the
setpoint source (the follower's C^4 plan at the present time), passes it through the
runtime monitor and sends it in the vehicle's frame. If the planner has missed 2
periods (the source says it is not current at two consecutive ticks), or the monitor
rejects a setpoint, or the setpoint source or the monitor raises (a planner that fails
mid-plan), or the mission asks, the stream latches a hold: from the last setpoint sent
it brakes to rest within a_F,max (model.trajectory.Flee.braking's profile) and keeps
sending that point, so the vehicle never flies a stale target. A failing send (the
socket gone) is counted and the loop goes on; nothing the loop calls can end the thread
silently: an error it cannot hold on is kept in ``StreamStats.error`` and the mission's
watch stops on a dead stream.
Once a second (TIMESYNC_PERIOD_S) it sends a TIMESYNC request (tc1 = 0, ts1 = the link's
clock as epoch nanoseconds, the stamp its recording writes), as MAVROS/MAVSDK companions do;
PX4 and ArduPilot answer with tc1 = their clock and ts1 echoed, so a --tlog of the stream
holds round trips for `ebca estimate` (an unanswered request: a loss); the link matches the
answers to its pending requests live (``link.timesync_rtt``) and answers PX4's own requests.
The thread asks for SCHED_FIFO (as on a companion computer) and runs without it where
the OS refuses; the stats say which.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from ebca.model.trajectory import SMOOTHSTEP_MAX_D1, Flee

from .frames import LocalFrame, enu_to_ned
from .mav import send_heartbeat
from .setpoint import ARDUPILOT_FRAMES, Setpoint, ardupilot_rejection_reason, rejection_reason, send_setpoint

__all__ = ["SetpointStream", "StreamStats", "sleep_until", "HOLD_AFTER_MISSED"]

HOLD_AFTER_MISSED = 2
HEARTBEAT_PERIOD_S = 1.0
TIMESYNC_PERIOD_S = 1.0  # a round-trip probe a second: the estimator's delays, at a negligible load
DEFAULT_SPIN_S = 0.0012
REALTIME_PRIORITY = 10  # SCHED_FIFO, low among real-time threads: above every ordinary one

Sample = tuple[np.ndarray, np.ndarray, np.ndarray]  # position, velocity, acceleration (ENU)


def sleep_until(deadline_s: float, clock: Callable[[], float] = time.monotonic,
                spin_s: float = DEFAULT_SPIN_S) -> None:
    """Sleep to spin_s before an absolute deadline, then spin (the kernel's wake-up is late)."""
    left = deadline_s - clock()
    if left > spin_s:
        time.sleep(left - spin_s)
    while clock() < deadline_s:
        pass


@dataclass
class StreamStats:
    sent_s: list[float] = field(default_factory=list)         # wall time of each setpoint sent
    heartbeat_s: list[float] = field(default_factory=list)    # wall time of each heartbeat sent
    timesync_s: list[float] = field(default_factory=list)     # wall time of each TIMESYNC request sent
    latency_s: list[float] = field(default_factory=list)      # decision -> after sendto
    decide_s: list[float] = field(default_factory=list)       # sampling the plan + the monitor
    lateness_s: list[float] = field(default_factory=list)     # after sendto minus the tick's deadline
    scheduler: str = "SCHED_OTHER"
    skipped_ticks: int = 0
    not_sent_invalid: int = 0
    monitor_fallbacks: int = 0
    hold: dict | None = None
    send_errors: int = 0                                      # sends that raised OSError (counted, not fatal)
    error: str | None = None                                  # what ended the loop, if anything did
    log: list[dict] = field(default_factory=list)             # model t, p, v, a, held (ENU)


class SetpointStream(threading.Thread):
    def __init__(self, link, frames: frozenset[int], frame: LocalFrame, rate_hz: float, a_max_mps2: float,
                 *, clock: Callable[[], float] = time.monotonic, say: Callable[[str], None] = print,
                 spin_s: float = DEFAULT_SPIN_S, realtime: bool = True,
                 timesync_period_s: float | None = TIMESYNC_PERIOD_S) -> None:
        super().__init__(name="setpoint-stream", daemon=True)
        self.link, self.frames, self.frame = link, frames, frame
        self.period_s = 1.0 / rate_hz
        self.a_max = a_max_mps2
        self.clock, self.say, self.spin_s, self.realtime = clock, say, spin_s, realtime
        self.timesync_period_s = timesync_period_s  # None: no TIMESYNC requests
        self.source: Callable[[float], Sample] | None = None  # wall time -> setpoint (ENU)
        self.planner_current: Callable[[float], bool] | None = None
        self.monitor = None
        self.model_time: Callable[[float], float] = lambda now: float("nan")  # wall -> model time
        self.sending = threading.Event()  # off: heartbeat only (e.g. ArduPilot before takeoff)
        self.stats = StreamStats()
        self._halt = threading.Event()
        self._held: Flee | None = None
        self._misses = 0
        self._last: Sample | None = None
        self._first_sent_s: float | None = None
        self._t_boot = clock()

    # ------------------------------------------------------------------ control
    def streaming_for_s(self) -> float:
        return 0.0 if self._first_sent_s is None else self.clock() - self._first_sent_s

    @property
    def held(self) -> bool:
        return self._held is not None

    def hold(self, reason: str, now: float | None = None) -> None:
        """Latch the hold: brake to rest from the last setpoint sent, within a_F,max."""
        if self._held is not None:
            return
        now = self.clock() if now is None else now
        p, v = (self._last[0], self._last[1]) if self._last is not None else (None, np.zeros(3))
        unknown = False
        if p is None:  # nothing sent yet: hold where the vehicle reports itself
            ned = self.link.view.position_ned_m
            unknown = ned is None  # and where it is not known: a NaN point, which is never sent
            p = np.full(3, np.nan) if unknown else self.frame.to_model(ned)
        ramp = max(float(np.linalg.norm(v)) * SMOOTHSTEP_MAX_D1 / self.a_max, 1e-3)
        self._held = Flee(np.asarray(p, float), np.asarray(v, float), np.zeros(3), now, ramp)
        self.stats.hold = {"reason": reason, "wall_s": now, "model_t_s": self.model_time(now),
                           "brake_s": ramp, "tick": len(self.stats.sent_s)}
        if unknown:
            self.say(f"HOLD: {reason}; the vehicle's position is not known: nothing is sent (its "
                     "autopilot's own failsafe acts)")
            return
        self.say(f"HOLD: {reason}; braking to rest within a_F,max = {self.a_max:g} m/s^2 "
                 f"({ramp:.2f} s) and holding")

    def hold_settled(self) -> bool:
        return self._held is not None and self.clock() >= self._held.t0_s + self._held.ramp_s

    def stop(self, timeout_s: float = 5.0) -> bool:
        """Halt the loop; False (and said) if the thread is still running after timeout_s."""
        self._halt.set()
        self.join(timeout=timeout_s)
        if self.is_alive():
            self.say(f"setpoint stream did not stop within {timeout_s:g} s")
            return False
        return True

    # ------------------------------------------------------------------ the loop
    def _choose(self, now: float) -> tuple[Sample, bool]:
        if self._held is None and self.planner_current is not None:
            self._misses = 0 if self.planner_current(now) else self._misses + 1
            if self._misses >= HOLD_AFTER_MISSED:
                self.hold(f"the planner missed {self._misses} periods", now)
        if self._held is None and self.source is not None:
            try:
                sample = self.source(now)
                verdict = None if self.monitor is None else self.monitor.check(self.model_time(now), *sample)
            except Exception as exc:  # noqa: BLE001 - a planner failing mid-plan: hold, say why
                self.hold(f"the setpoint source failed: {exc!r}", now)
                verdict = None
            if verdict is not None:
                if not verdict.ok:
                    self.stats.monitor_fallbacks += 1
                    self.stats.log.append({"monitor": list(verdict.reasons), "t": self.model_time(now),
                                           "margin_m": verdict.clearance_margin_m})
                    self.hold("runtime monitor: " + "; ".join(verdict.reasons), now)
            if self._held is None:
                return sample, False
        if self._held is None:  # no source yet: hold where the vehicle is
            self.hold("no setpoint source", now)
        h = self._held
        return (h.position(now), h.velocity(now), h.acceleration(now)), True

    def _go_realtime(self) -> None:
        """SCHED_FIFO for this thread where the OS allows it (a companion computer's setting)."""
        import os

        if not self.realtime or not hasattr(os, "sched_setscheduler"):
            return
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(REALTIME_PRIORITY))
            self.stats.scheduler = f"SCHED_FIFO {REALTIME_PRIORITY}"
        except (OSError, PermissionError):
            pass  # not permitted: the ordinary scheduler, said so in the stats

    def run(self) -> None:
        try:
            self._loop()
        except BaseException as exc:  # noqa: BLE001 - kept for the mission's watch, which stops on it
            self.stats.error = repr(exc)
            self.say(f"setpoint stream stopped by an error: {exc!r}")

    def _send(self, fn, *args) -> bool:
        """One packet out; False (counted) when the socket refuses it: the next tick tries again."""
        try:
            self.link.send(fn, *args)
            return True
        except OSError:
            self.stats.send_errors += 1
            return False

    def _loop(self) -> None:
        self._go_realtime()
        t_start = self.clock()
        k, next_hb, next_ts = 0, t_start, t_start
        while not self._halt.is_set():
            k += 1
            deadline = t_start + k * self.period_s
            sleep_until(deadline, self.clock, self.spin_s)
            if self._halt.is_set():  # stopped while asleep: nothing more leaves after stop()
                break
            now = self.clock()
            if now - deadline > self.period_s:  # far late: skip the missed ticks, no burst
                missed = int((now - deadline) / self.period_s)
                self.stats.skipped_ticks += missed
                k += missed
            if now >= next_hb:
                if self._send(send_heartbeat, self.link.mav):
                    self.stats.heartbeat_s.append(self.clock())
                next_hb += HEARTBEAT_PERIOD_S
            if self.timesync_period_s is not None and now >= next_ts:
                self._timesync()
                next_ts = max(next_ts + self.timesync_period_s, now)
            if not self.sending.is_set():
                continue
            self._tick(now, deadline)

    def _timesync(self) -> None:
        """A TIMESYNC request: ts1 = now as epoch ns on the link's clock (the recording's stamps);
        the link keeps it pending and matches its answer (link.py: a request of the vehicle's
        is answered there, never taken for an answer to ours)."""
        request = getattr(self.link, "timesync_request", None)
        if request is not None:
            try:
                self.stats.timesync_s.append(request())
            except OSError:
                self.stats.send_errors += 1
            return
        t = self.clock()  # a link without the pending bookkeeping (a test's stand-in)
        ts1_ns = int((t + getattr(self.link, "epoch_offset_s", 0.0)) * 1e9)
        if self._send(self.link.mav.timesync_send, 0, ts1_ns):
            self.stats.timesync_s.append(t)

    def _tick(self, now: float, deadline: float) -> None:
        t_sample = self.clock()
        (p, v, a), held = self._choose(now)  # the decision: the plan sampled, the monitor passed
        t_decide = self.clock()
        sp = Setpoint.full(self.frame.to_local(p), enu_to_ned(v), enu_to_ned(a))
        ardupilot = self.frames == ARDUPILOT_FRAMES  # never send what the autopilot drops or stops on
        if rejection_reason(sp, self.frames) is not None or (ardupilot and ardupilot_rejection_reason(sp)):
            self.stats.not_sent_invalid += 1
            return
        view = self.link.view
        if not self._send(send_setpoint, self.link.mav, view.system_id or 1, view.component_id, sp,
                          int((now - self._t_boot) * 1000)):
            return
        t_wire = self.clock()
        if self._first_sent_s is None:
            self._first_sent_s = t_wire
        self._last = (np.asarray(p, float), np.asarray(v, float), np.asarray(a, float))
        self.stats.sent_s.append(t_wire)
        self.stats.latency_s.append(t_wire - t_decide)
        self.stats.decide_s.append(t_decide - t_sample)
        self.stats.lateness_s.append(t_wire - deadline)
        self.stats.log.append({"t": self.model_time(now), "p": [float(x) for x in p],
                               "v": [float(x) for x in v], "held": held})
