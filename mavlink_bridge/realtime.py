"""The real-time side of the automaton: the planner thread and the reported curves.

The planner thread steps model.simulator.Simulator with advance_to, running lookahead_s
ahead of the wall clock (see proofs/README section 11); ReportedCurve is a vehicle's
reported position (or velocity) in the model frame, with a prediction beyond the last
report; ReportedState is the follower's measured (position, velocity, acceleration) for
the e2 escape (World.follower_measured_state); VehicleLeader is the automaton's leader when
the leader is a vehicle. A report older than the autopilot's offboard timeout is stale:
querying it raises StaleReport (the planner fails, the stream holds: a fail-safe).
"""

from __future__ import annotations

import bisect
import threading
import time
from collections.abc import Callable

import numpy as np
from ebca.model.simulator import Simulator

from .frames import LocalFrame, ned_to_enu
from .link import Link

__all__ = ["PlannerThread", "ReportedCurve", "ReportedState", "StaleReport", "VehicleLeader",
           "MAX_MODEL_STEP_S", "ACCEL_WINDOW_S", "PREDICTION_MARGIN_S"]

MAX_MODEL_STEP_S = 0.1  # the planner advances at most this much model time a step
# a prediction beyond the reports reads the offset lookahead_s + this before the model time
# (ReportedCurve.horizon_s): 5 report periods at 50 Hz, so the report at that instant has been
# received whatever the planner's progress (receipt delays p99 ~10-40 ms under load here)
PREDICTION_MARGIN_S = 0.1
ACCEL_WINDOW_S = 0.06  # the reported velocities whose slope is the measured acceleration (~3 at 50 Hz)


class StaleReport(RuntimeError):
    """The vehicle's last LOCAL_POSITION_NED is older than the autopilot's offboard timeout."""


class PlannerThread(threading.Thread):
    """Steps the automaton to (wall - T0 + lookahead) at mid-period instants."""

    def __init__(self, sim: Simulator, clock, t0_wall: float, period_s: float, lookahead_s: float,
                 horizon_s: float, stall_at_s: float | None, stall_for_s: float) -> None:
        super().__init__(name="planner", daemon=True)
        self.sim, self.clock, self.t0, self.period = sim, clock, t0_wall, period_s
        self.lookahead, self.horizon = lookahead_s, horizon_s
        self.stall_at, self.stall_for = stall_at_s, stall_for_s
        self.done_model_s = -np.inf   # every transition up to here has fired
        self.step_s: list[float] = []
        self.error: BaseException | None = None
        self.stall_started_wall: float | None = None
        self.stall_done_model_s: float | None = None  # how far the plan was final when it hung
        # each event the thread fired (e0, e1, e2, rejoin): (kind, model t, lead), the lead being how
        # far ahead of the wall clock it was decided (model t - (wall - t0); < 0: decided late)
        self.event_leads: list[tuple[str, float, float]] = []
        self._seen = len(self._events())  # the warm-up's events were decided before t = 0
        self._halt = threading.Event()

    def current(self, wall_now: float) -> bool:
        """Has every transition up to the present fired (so the plan sampled now is final)?"""
        return wall_now < self.t0 or self.done_model_s >= min(wall_now - self.t0, self.horizon)

    def run(self) -> None:
        from .stream import sleep_until

        k = int(np.floor((self.clock() - self.t0) / self.period))
        try:
            while not self._halt.is_set() and self.done_model_s < self.horizon:
                sleep_until(self.t0 + (k + 0.5) * self.period, self.clock, 0.0)
                k = max(k + 1, int((self.clock() - self.t0) / self.period))
                # up to the lookahead, but in small steps: the run-up (and a long step) is spread
                # over several ticks instead of one burst the stream would have to wait for
                target = min(self.clock() - self.t0 + self.lookahead, self.horizon,
                             max(self.done_model_s, 0.0) + MAX_MODEL_STEP_S)
                if self.stall_at is not None and target >= self.stall_at and self.stall_started_wall is None:
                    self.stall_started_wall = self.clock()
                    self.stall_done_model_s = self.done_model_s
                    time.sleep(self.stall_for)  # injected fault: the planner hangs
                w0 = self.clock()
                self.sim.advance_to(target)
                w1 = self.clock()
                self.step_s.append(w1 - w0)
                self.done_model_s = max(self.done_model_s, target)
                self._note_events(w1)
        except BaseException as exc:  # noqa: BLE001 - reported by the mission, the stream holds
            self.error = exc

    def _events(self) -> list[dict]:
        world = getattr(self.sim, "world", None)  # (a stand-in simulator may have none)
        return [] if world is None else world.events

    def _note_events(self, wall: float) -> None:
        events = self._events()
        for e in events[self._seen:]:
            if e["kind"] in ("e0", "e1", "e2", "rejoin"):
                self.event_leads.append((e["kind"], float(e["t"]), float(e["t"] - (wall - self.t0))))
        self._seen = len(events)

    def stop(self) -> None:
        self._halt.set()
        self.join(timeout=2.0)


class ReportedCurve:
    """A vehicle's reported position (or velocity) at model time t; beyond the last report
    the model's own curve there plus a measured offset from it (a prediction).

    The offset is the one measured horizon_s before t (interpolated between the two reports
    received around wall time t0 + t - horizon_s; the newest report's where that is later).
    Why a fixed horizon and not simply the newest report: the planner runs up to lookahead_s
    ahead, but how far ahead it is when it reaches a model time depends on the CPU it got, so
    "the newest report" made each prediction (the leader's data, the follower's d_now) depend on
    the machine's load; during a transient of the vehicle's lag (the leader's start and its
    heading switch on paper-3: ~0.5 m/s of offset change) that moved the data by centimetres,
    across the on-track tolerance, and changed the flight's events. With horizon_s >= the
    lookahead plus a report's delivery, every prediction reads the same instant of the reports
    whatever the planner's progress (PREDICTION_MARGIN_S). None: the newest report (as before).

    Used as World.follower_measured and for a leader vehicle. t0_wall (the wall time of
    model t = 0) may be set after the planner's warm-up."""

    def __init__(self, link: Link, frame: LocalFrame, model_curve: Callable[[float], np.ndarray],
                 t0_wall: float, velocity: bool = False, stale_after_s: float | None = None,
                 horizon_s: float | None = None) -> None:
        self.hist, self.frame, self.plan, self.t0 = link.view.history, frame, model_curve, t0_wall
        self.cols = slice(3, 6) if velocity else slice(0, 3)
        self.convert = ned_to_enu if velocity else frame.to_model
        self.clock, self.stale_after_s = link.clock, stale_after_s
        self.horizon_s = horizon_s
        self.predictions = 0  # queries beyond the newest report
        self.fell_back = 0    # of them, read at the newest report: the reference not yet received

    def check_fresh(self) -> None:
        """Raise StaleReport when the newest report is older than stale_after_s (wall clock now)."""
        if self.stale_after_s is None or not self.hist:
            return
        age = self.clock() - self.hist[-1][0]
        if age > self.stale_after_s:
            raise StaleReport(f"no LOCAL_POSITION_NED for {age:.2f} s (> {self.stale_after_s:g} s, the "
                              "autopilot's offboard timeout): the measured state is stale")

    def reference_wall_s(self, t: float, n: int | None = None) -> float:
        """The wall time whose measured offset predicts model time t beyond the reports."""
        n = len(self.hist) if n is None else n
        w_last = self.hist[n - 1][0]
        return w_last if self.horizon_s is None else min(self.t0 + t - self.horizon_s, w_last)

    def stats(self) -> dict:
        """How the predictions were made (for the mission's summary)."""
        return {"horizon_s": self.horizon_s, "predictions": self.predictions,
                "at_newest_report": self.fell_back}

    def __call__(self, t: float) -> np.ndarray:
        hist, n = self.hist, len(self.hist)
        if n == 0:
            return self.plan(t)
        self.check_fresh()
        wall = self.t0 + t
        i = bisect.bisect_right(hist, wall, 0, n, key=lambda h: h[0])
        if i >= n:
            w_ref = self.reference_wall_s(t, n)
            self.predictions += 1
            self.fell_back += self.horizon_s is not None and w_ref < wall - self.horizon_s
            offset = self._reported(w_ref, n) - self.plan(max(w_ref - self.t0, 0.0))
            return self.plan(t) + offset
        return self._reported(wall, n, i)

    def _reported(self, wall: float, n: int, i: int | None = None) -> np.ndarray:
        """The reports interpolated at a wall time (the first report before it, the last after)."""
        hist = self.hist
        if i is None:
            i = bisect.bisect_right(hist, wall, 0, n, key=lambda h: h[0])
        if i >= n:
            return self.convert(hist[n - 1][1][self.cols])
        if i == 0:
            return self.convert(hist[0][1][self.cols])
        (wa, a), (wb, b) = hist[i - 1], hist[i]
        s = (wall - wa) / (wb - wa) if wb > wa else 1.0
        return self.convert(np.asarray(a[self.cols]) * (1 - s) + np.asarray(b[self.cols]) * s)


class ReportedState:
    """The follower's measured (position, velocity, acceleration) at model time t (ENU):
    World.follower_measured_state, where the e2 escape starts (model/rules.py).

    Position and velocity are the vehicle's LOCAL_POSITION_NED reports (ReportedCurve:
    interpolated where reported; for a model time beyond the last report, the plan there
    plus the last measured offset from the plan). LOCAL_POSITION_NED has no acceleration,
    so it is *estimated*: the least-squares slope of the reported velocities over the last
    ACCEL_WINDOW_S before the instant, on the vehicle's own time stamps (time_boot_ms: the
    receive times jitter by milliseconds, which a 20 ms difference would turn into m/s^2);
    beyond the last report, by the same rule as position and velocity (the plan's
    acceleration plus the last estimated offset from it). Why estimated and not the plan's:
    the acceleration picks the e2 certificate's tracking error entry (a quadrotor lags an
    acceleration step, proofs/README 12), and plan_emergency takes the larger of this and
    the plan's, so the plan's alone would hide a vehicle that accelerates more than planned.
    Every query is recorded (model time, wall age of the newest report, how far ahead of
    it the state is predicted) for the mission's statistics."""

    def __init__(self, link: Link, frame: LocalFrame, plan, t0_wall: float,
                 stale_after_s: float | None = None, horizon_s: float | None = None) -> None:
        self.view, self.plan = link.view, plan
        self.position = ReportedCurve(link, frame, plan.position, t0_wall, stale_after_s=stale_after_s,
                                      horizon_s=horizon_s)
        self.velocity = ReportedCurve(link, frame, plan.velocity, t0_wall, velocity=True,
                                      stale_after_s=stale_after_s, horizon_s=horizon_s)
        self.queries: list[dict] = []

    @property
    def t0(self) -> float:
        return self.position.t0

    @t0.setter
    def t0(self, value: float) -> None:
        self.position.t0 = self.velocity.t0 = value

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        p, v = self.position(t), self.velocity(t)
        a = self.acceleration(t)
        hist = self.view.history
        last = hist[-1][0] - self.t0 if hist else -np.inf
        beyond = bool(hist) and self.t0 + t >= hist[-1][0]
        ref = self.position.reference_wall_s(t) - self.t0 if beyond else t
        self.queries.append({"t": float(t), "report_age_s": float(self.position.clock() - hist[-1][0])
                             if hist else None, "predicted_ahead_s": float(max(t - last, 0.0)),
                             "offset_age_s": float(t - ref),
                             "position_m": p.tolist(), "velocity_mps": v.tolist(),
                             "accel_mps2": a.tolist()})
        return p, v, a

    def acceleration(self, t: float) -> np.ndarray:
        hist, boot = self.view.history, self.view.boot_ms
        n = min(len(hist), len(boot))
        plan_a = np.asarray(self.plan.acceleration(t), dtype=float)
        if n < 2:
            return plan_a
        wall = self.t0 + t
        i = bisect.bisect_right(hist, wall, 0, n, key=lambda h: h[0])
        if i == 0:
            return plan_a
        if i < n:
            est = _velocity_slope(hist, boot, i, ACCEL_WINDOW_S)
            return plan_a if est is None else est
        # beyond the newest report: the offset measured at the prediction's reference instant (the
        # slope of the reports up to it), as for position and velocity (ReportedCurve)
        w_ref = self.position.reference_wall_s(t, n)
        i_ref = max(bisect.bisect_right(hist, w_ref, 0, n, key=lambda h: h[0]), 1)
        est = _velocity_slope(hist, boot, i_ref, ACCEL_WINDOW_S)
        if est is None:
            return plan_a
        w_est = hist[i_ref - 1][0]
        return plan_a + est - np.asarray(self.plan.acceleration(max(w_est - self.t0, 0.0)), dtype=float)


def _velocity_slope(hist, boot, i: int, window_s: float) -> np.ndarray | None:
    """Least-squares slope (ENU, m/s^2) of the reported velocities hist[j], j < i, received
    within window_s before hist[i-1], on the vehicle's time stamps; None if fewer than 2."""
    w_end = hist[i - 1][0]
    j = i - 1
    while j > 0 and w_end - hist[j - 1][0] <= window_s + 1e-9:
        j -= 1
    if i - j < 2:
        return None
    ts = np.array(boot[j:i], dtype=float) * 1e-3
    if ts[-1] - ts[0] <= 0.0:
        return None
    vs = ned_to_enu(np.array([h[1][3:6] for h in hist[j:i]], dtype=float))
    tc = ts - ts.mean()
    return (tc @ (vs - vs.mean(axis=0))) / float(tc @ tc)


class VehicleLeader:
    """The leader when it is a vehicle: where it reported itself (ENU), the plan it
    communicates from the spec's leader (which the bridge also flies it along)."""

    def __init__(self, spec_motion, position: Callable[[float], np.ndarray],
                 velocity: Callable[[float], np.ndarray], vectorized: bool = False) -> None:
        self.spec_motion, self._position, self._velocity = spec_motion, position, velocity
        self.vectorized = vectorized
        self.pursuing = spec_motion.pursuing

    def position(self, t: float) -> np.ndarray:
        return np.asarray(self._position(t), dtype=float)

    def positions(self, ts) -> np.ndarray:
        if self.vectorized:
            return np.asarray(self._position(np.atleast_1d(np.asarray(ts, dtype=float))), dtype=float)
        return np.array([self.position(float(t)) for t in np.atleast_1d(ts)]).reshape(-1, 3)

    def velocity(self, t: float) -> np.ndarray:
        return np.asarray(self._velocity(t), dtype=float)

    def communicated(self, t: float):
        return self.spec_motion.communicated(t)

    @property
    def plan(self):
        """The plan it first communicates (the spec's leader plan; the plots draw it)."""
        return self.spec_motion.plan
