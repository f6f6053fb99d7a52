"""The closed loop: the follower's automaton in real time against a vehicle.

Sequence: the vehicle's HEARTBEAT -> its local position (the model frame is placed so
the spec's follower start is where the vehicle stands, heights above its home) -> the
autopilot's entry (px4.py / ardupilot.py) -> a climb and approach to the start -> the
mission: t = 0 at that instant, the automaton (model.simulator.Simulator) stepped by a
planner thread with advance_to, the stream (stream.py) sampling the executed C^4 plan
-> the end (horizon, Ctrl-C, a fail-safe) -> AUTO.LOITER/LAND or LOITER/LAND.

Closed loop: World.follower_measured returns where the vehicle reported itself. The
planner runs lookahead_s ahead of the wall clock, so a slow planning step (an e1 plan
takes tens to hundreds of ms) does not stall the stream; for a model time the vehicle
has not reached yet the follower's position is predicted as the plan there plus the
last measured offset from the plan (with lookahead 0 every query is a report). The
stream holds when the planner has not reached the present at two consecutive ticks.
"""

from __future__ import annotations

import bisect
import dataclasses
import json
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from ebca.model.simulator import Simulator
from ebca.model.trajectory import SMOOTHSTEP_MAX_D1, Hold, StraightWithStop

from .frames import LocalFrame, ned_to_enu
from .link import Link, LinkError
from .mav import mavlink
from .monitor import Geofence, RuntimeMonitor, set_in_force
from .stream import SetpointStream

__all__ = ["MissionConfig", "MissionResult", "run_mission", "EXIT_CODES", "autopilot_rules"]

EXIT_CODES = {"done": 0, "violation": 1, "bad input": 2, "vehicle lost": 3, "taken over": 4,
              "held": 5, "link": 6, "interrupted": 130}
APPROACH_SPEED_MPS = 1.0
START_TOL_M = 0.1
MAX_MODEL_STEP_S = 0.1  # the planner advances at most this much model time a step
GIL_SWITCH_S = 0.0005  # the stream thread waits at most this long for a busy planner
PLANNER_HEAD_START_S = 0.3  # the planner's first steps (an e1 plan) run before t = 0


def autopilot_rules(name: str):
    from .ardupilot import ARDUPILOT
    from .px4 import PX4

    return {"px4": PX4, "ardupilot": ARDUPILOT}[name]


@dataclass
class MissionConfig:
    spec: object
    url: str
    autopilot: str = "px4"
    rate_hz: float = 50.0
    lookahead_s: float = 2.0
    on_exit: str = "loiter"
    heartbeat_timeout_s: float = 3.0
    connect_timeout_s: float = 10.0
    geofence: Geofence | None = None
    tlog: Path | None = None
    signing_key: bytes | None = None
    system_id: int | None = None
    stall_at_s: float | None = None     # fault injection: the planner stops at this model time
    stall_for_s: float = 1.0
    leader_url: str | None = None       # a second vehicle flown along the spec's leader path
    leader_autopilot: str = "px4"
    leader_system_id: int | None = None
    live: Callable[[str], None] | None = print
    say: Callable[[str], None] = print


@dataclass
class MissionResult:
    reason: str
    message: str
    exit_code: int
    run: object | None = None          # SimulationRun with the flown follower track
    stats: dict = field(default_factory=dict)
    stream: object | None = None


class _Planner(threading.Thread):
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
                self.step_s.append(self.clock() - w0)
                self.done_model_s = max(self.done_model_s, target)
        except BaseException as exc:  # noqa: BLE001 - reported by the mission, the stream holds
            self.error = exc

    def stop(self) -> None:
        self._halt.set()
        self.join(timeout=2.0)


class _Measured:
    """A vehicle's reported position (or velocity) at model time t; beyond the last report
    the model's own curve there plus the last measured offset from it (a prediction).

    Used as World.follower_measured and for a leader vehicle. t0_wall (the wall time of
    model t = 0) may be set after the planner's warm-up."""

    def __init__(self, link: Link, frame: LocalFrame, model_curve: Callable[[float], np.ndarray],
                 t0_wall: float, velocity: bool = False) -> None:
        self.hist, self.frame, self.plan, self.t0 = link.view.history, frame, model_curve, t0_wall
        self.cols = slice(3, 6) if velocity else slice(0, 3)
        self.convert = ned_to_enu if velocity else frame.to_model

    def __call__(self, t: float) -> np.ndarray:
        hist, n = self.hist, len(self.hist)
        if n == 0:
            return self.plan(t)
        wall = self.t0 + t
        i = bisect.bisect_right(hist, wall, 0, n, key=lambda h: h[0])
        if i >= n:
            w_last, last = hist[n - 1]
            offset = self.convert(last[self.cols]) - self.plan(max(w_last - self.t0, 0.0))
            return self.plan(t) + offset
        if i == 0:
            return self.convert(hist[0][1][self.cols])
        (wa, a), (wb, b) = hist[i - 1], hist[i]
        s = (wall - wa) / (wb - wa) if wb > wa else 1.0
        return self.convert(np.asarray(a[self.cols]) * (1 - s) + np.asarray(b[self.cols]) * s)


class _VehicleLeader:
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


def _approach(stream: SetpointStream, link: Link, frame: LocalFrame, start_enu: np.ndarray, clock,
              say) -> Callable[[], None]:
    """Fly from where the vehicle is to its start; returns the wait for it to settle there."""
    here = frame.to_model(link.view.position_ned_m)
    dist = float(np.linalg.norm(start_enu - here))
    if dist > 1e-3:
        brake = 2.0
        speed = min(APPROACH_SPEED_MPS, 0.9 * float(np.sqrt(2 * brake * dist / SMOOTHSTEP_MAX_D1)))
        path = StraightWithStop(here, start_enu, speed, brake)
        t0 = clock()
        stream.source = lambda now: (path.position(now - t0), path.velocity(now - t0), np.zeros(3))
        say(f"approach: {dist:.2f} m to the start {np.round(start_enu, 3).tolist()} (ENU)")
    else:
        stream.source = lambda now: (start_enu, np.zeros(3), np.zeros(3))

    def settled(v) -> bool:
        if v.position_ned_m is None:
            return False
        p = frame.to_model(v.position_ned_m)
        return float(np.linalg.norm(p - start_enu)) <= START_TOL_M and \
            float(np.linalg.norm(v.velocity_ned_mps)) <= 0.1

    return lambda: link.wait(settled, 10.0 + dist / APPROACH_SPEED_MPS, "the vehicle to settle at the start")


def _bring_up(url: str, autopilot: str, system_id: int | None, start_enu, a_max_mps2: float,
              cfg: MissionConfig, recorder, clock, role: str, opened: list):
    """Connect, identify, place the frame, start the stream and enter the autopilot's mode.

    Returns (link, rules, frame, stream); what it opens goes into `opened` (the caller closes
    it, also on error)."""
    rules = autopilot_rules(autopilot)
    link = Link(url, system_id, signing_key=cfg.signing_key, recorder=recorder, clock=clock)
    opened.append(link)
    link.wait(lambda v: v.heartbeat_s is not None, cfg.connect_timeout_s, f"a HEARTBEAT on {url}")
    v = link.view
    expect = mavlink.MAV_AUTOPILOT_PX4 if autopilot == "px4" else mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    if v.autopilot != expect:
        raise LinkError(f"the {role} reports autopilot {v.autopilot}, not {autopilot} ({expect}): "
                        "pass --autopilot")
    cfg.say(f"{role}: system {v.system_id}, component {v.component_id}, {autopilot}, mode "
            f"{rules.mode_name(v.custom_mode)}, {'armed' if v.armed else 'disarmed'}")
    link.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                 1e6 / max(cfg.rate_hz, 10.0))
    link.wait(lambda v: v.position_ned_m is not None, 3.0, "LOCAL_POSITION_NED")
    frame = LocalFrame.placing(start_enu, v.position_ned_m)
    cfg.say(f"{role} frame: model ENU = ned_to_enu(local NED) + ("
            + ", ".join(f"{x:.3f}" for x in frame.offset_enu_m) + ") m")
    stream = SetpointStream(link, rules.frames, frame, cfg.rate_hz, a_max_mps2, clock=clock, say=cfg.say)
    opened.append(stream)
    here = frame.to_model(v.position_ned_m)
    stream.source = lambda now: (here, np.zeros(3), np.zeros(3))
    if rules.stream_before_entry:
        stream.sending.set()
    stream.start()
    rules.enter(link, stream, cfg.say, takeoff_alt_m=float(start_enu[2]))
    stream.sending.set()
    return link, rules, frame, stream


def run_mission(cfg: MissionConfig) -> MissionResult:
    import sys

    spec = cfg.spec
    sys.setswitchinterval(GIL_SWITCH_S)
    rules = autopilot_rules(cfg.autopilot)
    clock = time.monotonic
    recorder = None
    if cfg.tlog is not None:
        from .tlog import TlogWriter

        recorder = TlogWriter(cfg.tlog)
    opened: list = []
    stream: SetpointStream | None = None
    planner: _Planner | None = None
    leader = None  # (link, rules, frame, stream) of a leader vehicle
    result: MissionResult
    try:
        start = np.asarray(spec.follower_start_m, dtype=float)
        try:
            link, rules, frame, stream = _bring_up(cfg.url, cfg.autopilot, cfg.system_id, start,
                                                   spec.follower_a_max_mps2, cfg, recorder, clock, "vehicle",
                                                   opened)
        except LinkError as exc:
            return MissionResult("link", str(exc), EXIT_CODES["link"])
        v = link.view
        if cfg.leader_url is not None:
            try:
                leader = _bring_up(cfg.leader_url, cfg.leader_autopilot, cfg.leader_system_id,
                                   np.asarray(spec.leader_start_m, dtype=float), 2 * spec.follower_a_max_mps2,
                                   cfg, recorder, clock, "leader", opened)
            except LinkError as exc:
                stream.hold(f"the leader vehicle failed: {exc}")
                time.sleep(0.3)
                rules.leave(link, cfg.on_exit)
                return MissionResult("link", f"leader: {exc}", EXIT_CODES["link"])
        waits = [_approach(stream, link, frame, start, clock, cfg.say)]
        if leader is not None:
            waits.append(_approach(leader[3], leader[0], leader[2], np.asarray(spec.leader_start_m, float),
                                   clock, cfg.say))
        for wait in waits:
            wait()

        leader_factory = None
        leader_measured: list[_Measured] = []
        if leader is not None:
            from ebca.model.leader import leader_from_spec

            def leader_factory(fpos):
                motion = leader_from_spec(spec, fpos)
                pos = _Measured(leader[0], leader[2], motion.position, clock() + 1e6)
                vel = _Measured(leader[0], leader[2], motion.velocity, clock() + 1e6, velocity=True)
                leader_measured.extend([pos, vel])
                return _VehicleLeader(motion, pos, vel)
        sim = Simulator(spec, leader_factory=leader_factory)
        executed = sim.world.follower.executed
        # warm-up: the first lookahead is planned while the vehicle hovers at the start (the
        # first plans cost the most), with the hover's offset from the start as the prediction
        measured = _Measured(link, frame, executed.position, clock() + 1e6)
        sim.world.follower_measured = measured
        warm = time.monotonic()
        sim.advance_to(min(cfg.lookahead_s, spec.horizon_s))
        cfg.say(f"planner warm-up: {min(cfg.lookahead_s, spec.horizon_s):g} s planned in "
                f"{time.monotonic() - warm:.2f} s")
        t0 = clock() + PLANNER_HEAD_START_S
        measured.t0 = t0
        for m in leader_measured:
            m.t0 = t0
        stream.model_time = lambda now: now - t0
        if leader is not None:
            spec_leader = sim.world.leader.motion.spec_motion

            def leader_sample(now: float):
                t = max(now - t0, 0.0)
                return spec_leader.position(t), spec_leader.velocity(t), np.zeros(3)

            leader[3].model_time = stream.model_time
            leader[3].source = leader_sample
        if recorder is not None:
            t0_epoch = time.time() - (clock() - t0)
            recorder.annotate(f"spec={_spec_ref(spec)}", v.system_id, t0_epoch)
            ofs = ",".join(f"{x:.6f}" for x in frame.offset_enu_m)
            recorder.annotate(f"ofs={ofs}", v.system_id, t0_epoch)
            recorder.annotate(f"method={spec.method}", v.system_id, t0_epoch)
            recorder.annotate(f"horizon={spec.horizon_s!r}", v.system_id, t0_epoch)
            if leader is not None:
                lofs = ",".join(f"{x:.6f}" for x in leader[2].offset_enu_m)
                recorder.annotate(f"lofs={lofs}", v.system_id, t0_epoch)
                recorder.annotate(f"leader={leader[0].view.system_id}", v.system_id, t0_epoch)
            recorder.annotate(f"t0={v.system_id}", v.system_id, t0_epoch)
        planner = _Planner(sim, clock, t0, 1.0 / cfg.rate_hz, cfg.lookahead_s, spec.horizon_s,
                           cfg.stall_at_s, cfg.stall_for_s)
        planner.done_model_s = min(cfg.lookahead_s, spec.horizon_s)
        history = sim.world.follower.pset_history
        monitor = RuntimeMonitor.for_spec(spec, lambda t: set_in_force(history, t), cfg.geofence)

        def plan_sample(now: float):
            t = max(now - t0, 0.0)
            return executed.position(t), executed.velocity(t), executed.acceleration(t)

        stream.planner_current = planner.current
        stream.monitor = monitor
        stream.source = plan_sample
        planner.start()
        cfg.say(f"mission: {spec.name} ({spec.method}), {spec.horizon_s:g} s at {cfg.rate_hz:g} Hz")
        result = _watch(cfg, link, rules, stream, planner, t0, clock, leader)
        _leave(cfg, link, rules, stream, result, clock)
        if leader is not None:
            _leave(cfg, leader[0], leader[1], leader[3], dataclasses.replace(result, reason="done"), clock)
        run = _flown_run(sim, link, frame, t0, planner, leader)
        result.run = run
        result.stats = _stats(stream, planner, link, monitor, frame, t0, rules)
        if leader is not None:
            result.stats["leader"] = {"system_id": leader[0].view.system_id,
                                      "frame_offset_enu_m": list(leader[2].offset_enu_m),
                                      "setpoints_sent": len(leader[3].stats.sent_s)}
        result.stream = stream
        return result
    except LinkError as exc:
        for item in opened:
            if isinstance(item, SetpointStream):
                item.hold(f"link error: {exc}")
        return MissionResult("link", str(exc), EXIT_CODES["link"], stream=stream)
    finally:
        if planner is not None and planner.is_alive():
            planner.stop()
        for item in reversed(opened):  # streams first (their heartbeats stop with them), then links
            if isinstance(item, SetpointStream):
                if item.is_alive():
                    item.stop()
            else:
                item.close()
        if recorder is not None:
            recorder.close()


def _spec_ref(spec) -> str:
    """The spec's shipped name if it is one, else its path (for the recording)."""
    from ebca.cli import resolve_spec_path

    try:
        if Path(spec.source).resolve() == resolve_spec_path(spec.name).resolve():
            return spec.name
    except OSError:
        pass
    return str(spec.source)


def _watch(cfg: MissionConfig, link: Link, rules, stream: SetpointStream, planner: _Planner, t0: float,
           clock, leader=None) -> MissionResult:
    """Watch the vehicle and the planner until the horizon or a fail-safe."""
    spec = cfg.spec
    next_live = clock()
    try:
        while True:
            time.sleep(0.02)
            now = clock()
            watched = [("vehicle", link, rules)] + ([("leader", leader[0], leader[1])] if leader else [])
            for role, lk, rl in watched:
                stop = _vehicle_check(role, lk.view, rl, now, cfg.heartbeat_timeout_s)
                if stop is not None:
                    return stop
            if planner.error is not None:
                stream.hold(f"the planner failed: {planner.error!r}")
            if stream.held and stream.hold_settled():
                reason = stream.stats.hold["reason"] if stream.stats.hold else "hold"
                return MissionResult("held", f"mission stopped after a hold ({reason})", EXIT_CODES["held"])
            if now - t0 >= spec.horizon_s and not stream.held:
                return MissionResult("done", f"horizon {spec.horizon_s:g} s reached", EXIT_CODES["done"])
            if cfg.live is not None and now >= next_live:
                next_live = now + 0.5
                cfg.live(_live_line(spec, link, rules, stream, planner, now - t0))
    except KeyboardInterrupt:
        stream.hold("Ctrl-C")
        return MissionResult("interrupted", f"interrupted: leaving for {cfg.on_exit.upper()}",
                             EXIT_CODES["interrupted"])


def _vehicle_check(role: str, v, rules, now: float, timeout_s: float) -> MissionResult | None:
    """A reason to stop: the HEARTBEAT lost, the mode changed by someone else, disarmed."""
    if now - (v.heartbeat_s or 0.0) > timeout_s:
        return MissionResult("vehicle lost", f"no HEARTBEAT from the {role} for {now - v.heartbeat_s:.1f} s "
                             f"(> {timeout_s:g} s): mission stopped", EXIT_CODES["vehicle lost"])
    if not rules.in_control(v.custom_mode):
        mode = rules.mode_name(v.custom_mode)
        return MissionResult("taken over", f"the {role} switched to {mode} (pilot or failsafe): "
                             "streaming stopped", EXIT_CODES["taken over"])
    if not v.armed:
        return MissionResult("taken over", f"the {role} disarmed: streaming stopped",
                             EXIT_CODES["taken over"])
    return None


def _live_line(spec, link: Link, rules, stream: SetpointStream, planner: _Planner, t: float) -> str:
    v = link.view
    w = planner.sim.world
    mode = planner.sim.loc.get("follower", "?")
    last = [e for e in w.events if e["kind"] in ("e0", "e1", "e2", "rejoin")]
    sp = stream._last[0] if stream._last is not None else np.full(3, np.nan)
    pos = stream.frame.to_model(v.position_ned_m) if v.position_ned_m is not None else np.full(3, np.nan)
    sep = float(np.linalg.norm(pos - w.leader.motion.position(max(t, 0.0))))
    ev = f"{last[-1]['kind']}@{last[-1]['t']:.2f}" if last else "-"
    return (f"t={t:6.2f}s {rules.mode_name(v.custom_mode):>11} {'ARMED' if v.armed else 'disarmed'} "
            f"follower={mode:<9} event={ev:<9} sp={np.round(sp, 2).tolist()} "
            f"at={np.round(pos, 2).tolist()} err={float(np.linalg.norm(sp - pos)):.3f}m sep={sep:.2f}m")


def _leave(cfg: MissionConfig, link: Link, rules, stream: SetpointStream, result: MissionResult,
           clock) -> None:
    """End the mission the way a pilot expects: hold, then the autopilot's loiter or land."""
    if result.reason == "taken over":
        stream.sending.clear()  # do not fight the pilot or the failsafe
        cfg.say(result.message)
        return
    if result.reason == "done":
        stream.source = _hold_at(stream)
    else:
        stream.hold(result.message)
    deadline = clock() + 3.0
    while stream.held and not stream.hold_settled() and clock() < deadline:
        time.sleep(0.02)
    cfg.say(result.message)
    if result.reason == "vehicle lost":
        return  # nobody to command; the autopilot's own failsafe acts
    try:
        mode = rules.leave(link, cfg.on_exit)
        cfg.say(f"left for {mode}")
    except LinkError as exc:
        cfg.say(f"could not leave the mode: {exc}")
    stream.sending.clear()


def _hold_at(stream: SetpointStream):
    p = stream._last[0] if stream._last is not None else np.zeros(3)
    hold = Hold(np.asarray(p, float))
    return lambda now: (hold.position(0.0), np.zeros(3), np.zeros(3))


def _track_of(link: Link, frame: LocalFrame, t0: float):
    from .flown import FlownTrack

    hist = [h for h in link.view.history if h[0] >= t0 - 0.2]
    if not hist:
        return None
    ts = np.array([h[0] - t0 for h in hist])
    data = np.array([h[1] for h in hist])
    return FlownTrack(ts, frame.to_model(data[:, :3]), ned_to_enu(data[:, 3:]))


def _flown_run(sim: Simulator, link: Link, frame: LocalFrame, t0: float, planner: _Planner, leader=None):
    from .flown import FlownVehicle

    planner.stop()
    run = sim.finish()
    if leader is not None:
        track = _track_of(leader[0], leader[2], t0)
        if track is not None:  # the separation in the outputs is between the two vehicles' reports
            m = run.world.leader.motion
            run.world.leader.motion = _VehicleLeader(m.spec_motion, track.position, track.velocity,
                                                     vectorized=True)
    track = _track_of(link, frame, t0)
    if track is None:
        return run
    return dataclasses.replace(run, vehicle=FlownVehicle(track, run.spec.tracking_error_bound_m))


def _stats(stream: SetpointStream, planner: _Planner, link: Link, monitor: RuntimeMonitor, frame: LocalFrame,
           t0: float, rules) -> dict:
    from .signing import signing_counts

    sent = np.array([s for s in stream.stats.sent_s if s >= t0])  # the mission's ticks only
    periods = np.diff(sent) * 1e3 if len(sent) > 2 else np.zeros(1)
    lat = np.array(stream.stats.latency_s or [0.0]) * 1e3
    dec = np.array(stream.stats.decide_s or [0.0]) * 1e3
    late = np.array([x for s, x in zip(stream.stats.sent_s, stream.stats.lateness_s, strict=True) if s >= t0]
                    or [0.0]) * 1e3
    steps = np.array(planner.step_s or [0.0]) * 1e3
    return {
        "autopilot": rules.name, "frame_offset_enu_m": list(frame.offset_enu_m),
        "setpoints_sent": int(len(sent)), "skipped_ticks": stream.stats.skipped_ticks,
        "scheduler": stream.stats.scheduler,
        "past_deadline_ms": {"p50": float(np.percentile(late, 50)), "p99": float(np.percentile(late, 99)),
                             "max": float(late.max())},
        "period_ms": {"mean": float(periods.mean()), "sd": float(periods.std()),
                      "p99": float(np.percentile(periods, 99)), "max": float(periods.max())},
        "decision_to_wire_ms": {"p50": float(np.percentile(lat, 50)), "p99": float(np.percentile(lat, 99)),
                                "max": float(lat.max())},
        "deciding_ms": {"p50": float(np.percentile(dec, 50)), "p99": float(np.percentile(dec, 99))},
        "planner_step_ms": {"p50": float(np.percentile(steps, 50)), "max": float(steps.max())},
        "injected_stall": None if planner.stall_started_wall is None else {
            "wall_s": planner.stall_started_wall, "plan_final_to_s": planner.stall_done_model_s},
        "hold": stream.stats.hold, "monitor": {"checked": monitor.checked, "failed": monitor.failed,
                                               "min_clearance_margin_m": monitor.min_margin_m},
        "not_sent_invalid": stream.stats.not_sent_invalid,
        "received": link.received, "foreign_rejected": link.foreign,
        "signing": signing_counts(link.mav) if link.mav.signing.secret_key is not None else None,
    }


def write_mission_outputs(result: MissionResult, out: Path, plots: bool = True) -> dict:
    """The simulate outputs with the flown follower, plus bridge.json and setpoints.csv."""
    from ebca.model.outputs import atomic_write, to_jsonable, write_outputs

    out.mkdir(parents=True, exist_ok=True)
    extra = {"exit_reason": result.reason, "exit_message": result.message, **result.stats}
    summary = None
    if result.run is not None:
        s = write_outputs(result.run, out, plots=plots)
        run = result.run
        ts = np.linspace(0.0, run.spec.horizon_s, int(run.spec.horizon_s / 0.01) + 1)
        flown, plan = run.follower_actual.position(ts), run.world.follower.executed.position(ts)
        err = np.linalg.norm(flown - plan, axis=1)
        extra["tracking_error_m"] = {"max": float(err.max()), "rms": float(np.sqrt(np.mean(err ** 2))),
                                     "mean": float(err.mean())}
        summary = {**s.data, "bridge": extra}
        atomic_write(out / "summary.json", json.dumps(to_jsonable(summary), indent=2) + "\n")
    log = result.stream.stats.log if result.stream is not None else []
    lines = ["t,x,y,z,vx,vy,vz,held"] + [
        f"{r['t']:.4f},{r['p'][0]:.5f},{r['p'][1]:.5f},{r['p'][2]:.5f},{r['v'][0]:.5f},{r['v'][1]:.5f},"
        f"{r['v'][2]:.5f},{int(r['held'])}" for r in log if "p" in r]
    atomic_write(out / "setpoints.csv", "\n".join(lines) + "\n")
    atomic_write(out / "bridge.json", json.dumps(to_jsonable(extra), indent=2) + "\n")
    return summary or extra
