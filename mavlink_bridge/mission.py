"""The closed loop: the follower's automaton in real time against a vehicle.

Sequence: the vehicle's HEARTBEAT -> its local position (the model frame is placed so
the spec's follower start is where the vehicle stands, heights above its home) -> the
autopilot's entry (px4.py / ardupilot.py) -> a climb and approach to the start -> the
mission: t = 0 at that instant, the automaton (model.simulator.Simulator) stepped by a
planner thread with advance_to, the stream (stream.py) sampling the executed C^4 plan
-> the end (horizon, Ctrl-C, a fail-safe) -> AUTO.LOITER/LAND or LOITER/LAND.

Closed loop: World.follower_measured returns where the vehicle reported itself, and
World.follower_measured_state its position, velocity and estimated acceleration, where
the e2 escape starts (realtime.ReportedState). The planner runs lookahead_s ahead of the
wall clock, so a slow planning step (an e1 plan takes tens to hundreds of ms) does not
stall the stream; for a model time the vehicle has not reached yet the follower's state
is predicted as the plan there plus the offset from the plan measured lookahead_s + 0.1 s
before (realtime.ReportedCurve.horizon_s: the same instant of the reports whatever the
planner's progress, so the events do not follow the machine's load; with lookahead 0 a
prediction reaches 0.1 s past a report). The stream holds when the planner has not reached
the present at two consecutive ticks, and when a vehicle's last LOCAL_POSITION_NED is
older than its autopilot's offboard timeout (stale data: the planner's queries raise
StaleReport, and the watch loop holds even when nothing queries).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from ebca.model.simulator import Simulator
from ebca.model.trajectory import SMOOTHSTEP_MAX_D1, StraightWithStop

from .ardupilot import DEFAULT_ORIGIN_TIMEOUT_S
from .frames import LocalFrame
from .link import Link, LinkError
from .mav import mavlink
from .mission_outputs import flown_run, mission_stats, write_mission_outputs
from .monitor import Geofence, RuntimeMonitor, set_in_force
from .realtime import PREDICTION_MARGIN_S, PlannerThread, ReportedCurve, ReportedState, VehicleLeader
from .stream import SetpointStream

__all__ = ["MissionConfig", "MissionResult", "run_mission", "EXIT_CODES", "autopilot_rules",
           "write_mission_outputs"]

EXIT_CODES = {"done": 0, "violation": 1, "bad input": 2, "vehicle lost": 3, "taken over": 4,
              "held": 5, "link": 6, "interrupted": 130}
APPROACH_SPEED_MPS = 1.5  # climb and approach to the start (PX4 MPC_Z_VEL_MAX_UP is 3 m/s)
START_TOL_M = 0.1
# A leader vehicle's data during the warm-up carry its hover offset from the start, read against
# the 0.05 m on-track tolerance (rules.on_track): it settles to half that where it can, waiting at
# most this much longer (proofs/README section 11, the knife edge)
LEADER_SETTLE_FRACTION = 0.5
SETTLE_CLOSER_S = 3.0
GIL_SWITCH_S = 0.0005  # the stream thread waits at most this long for a busy planner
PLANNER_HEAD_START_S = 0.3  # the planner's first steps (an e1 plan) run before t = 0


class Terminated(KeyboardInterrupt):
    """SIGTERM during a mission (a service manager or `kill` stopping the stream): handled as
    Ctrl-C is (brake, then LOITER/LAND) instead of going silent and leaving the vehicle to its
    offboard-loss failsafe."""


def _interrupt_reason(exc: BaseException) -> str:
    return "SIGTERM" if isinstance(exc, Terminated) else "Ctrl-C"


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
    warmup_s: float | None = None       # model time planned before t = 0 (default: lookahead_s)
    on_exit: str = "loiter"
    heartbeat_timeout_s: float = 3.0
    connect_timeout_s: float = 10.0
    geofence: Geofence | None = None
    tlog: Path | None = None
    signing_key: bytes | None = None
    system_id: int | None = None
    stall_at_s: float | None = None     # fault injection: the planner stops at this model time
    stall_for_s: float = 1.0
    realtime: bool = True               # ask for SCHED_FIFO for the stream threads
    leader_url: str | None = None       # a second vehicle flown along the spec's leader path
    leader_autopilot: str = "px4"
    leader_system_id: int | None = None
    # ArduPilot's EKF origin (lat, lon deg, alt MSL m) sent with SET_GPS_GLOBAL_ORIGIN when a vehicle
    # has none (no GPS); the wait for the origin (a GPS fix, or the confirmation) is bounded by
    # origin_timeout_s (ardupilot.py ensure_origin)
    ekf_origin: tuple[float, float, float] | None = None
    origin_timeout_s: float = DEFAULT_ORIGIN_TIMEOUT_S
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


def _approach(stream: SetpointStream, link: Link, frame: LocalFrame, start_enu: np.ndarray, clock,
              say, settle_m: float | None = None, role: str = "vehicle") -> Callable[[], None]:
    """Fly from where the vehicle is to its start; returns the wait for it to settle there (within
    START_TOL_M, then, for up to SETTLE_CLOSER_S more, within settle_m where given)."""
    here = frame.to_model(link.view.position_ned_m)
    dist = float(np.linalg.norm(start_enu - here))
    if dist > 1e-3:
        brake = 3.0
        speed = min(APPROACH_SPEED_MPS, 0.9 * float(np.sqrt(2 * brake * dist / SMOOTHSTEP_MAX_D1)))
        path = StraightWithStop(here, start_enu, speed, brake)
        t0 = clock()
        stream.source = lambda now: (path.position(now - t0), path.velocity(now - t0), np.zeros(3))
        say(f"approach: {dist:.2f} m to the start {np.round(start_enu, 3).tolist()} (ENU)")
    else:
        stream.source = lambda now: (start_enu, np.zeros(3), np.zeros(3))

    def settled(v, tol_m: float = START_TOL_M) -> bool:
        if v.position_ned_m is None:
            return False
        p = frame.to_model(v.position_ned_m)
        return float(np.linalg.norm(p - start_enu)) <= tol_m and \
            float(np.linalg.norm(v.velocity_ned_mps)) <= 0.1

    def wait() -> None:
        link.wait(settled, 10.0 + dist / APPROACH_SPEED_MPS, "the vehicle to settle at the start")
        if settle_m is None or settle_m >= START_TOL_M:
            return
        try:  # closer, where the vehicle can (a leader's data read its offset from the start)
            link.wait(lambda v: settled(v, settle_m), SETTLE_CLOSER_S, "")
        except LinkError:
            off = float(np.linalg.norm(frame.to_model(link.view.position_ned_m) - start_enu))
            say(f"{role}: settled {off:.3f} m from its start (not within {settle_m:g} m after "
                f"{SETTLE_CLOSER_S:g} s more); its first data may read off its plan")

    return wait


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
    # ArduPilot sends no position and takes no GUIDED before its EKF has an origin
    rules.ensure_origin(link, cfg.ekf_origin, cfg.origin_timeout_s, cfg.say)
    link.wait(lambda v: v.position_ned_m is not None, 3.0, "LOCAL_POSITION_NED")
    frame = LocalFrame.placing(start_enu, v.position_ned_m)
    cfg.say(f"{role} frame: model ENU = ned_to_enu(local NED) + ("
            + ", ".join(f"{x:.3f}" for x in frame.offset_enu_m) + ") m")
    stream = SetpointStream(link, rules.frames, frame, cfg.rate_hz, a_max_mps2, clock=clock, say=cfg.say,
                            realtime=cfg.realtime)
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
    planner: PlannerThread | None = None
    leader = None  # (link, rules, frame, stream) of a leader vehicle
    result: MissionResult
    try:
        _compile_before_any_link(cfg)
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
                _abort_bring_up(cfg, opened, f"the leader vehicle failed: {exc}")
                return MissionResult("link", f"leader: {exc}", EXIT_CODES["link"])
        waits = [_approach(stream, link, frame, start, clock, cfg.say)]
        if leader is not None:
            waits.append(_approach(leader[3], leader[0], leader[2], np.asarray(spec.leader_start_m, float),
                                   clock, cfg.say, LEADER_SETTLE_FRACTION * spec.deviation_tolerance_m,
                                   "leader"))
        for wait in waits:
            wait()

        leader_factory = None
        leader_measured: list[ReportedCurve] = []
        # every prediction beyond the reports reads the offset this long before its model time,
        # whatever the planner's progress (realtime.ReportedCurve: the events do not follow the load)
        horizon = cfg.lookahead_s + PREDICTION_MARGIN_S
        if leader is not None:
            from ebca.model.leader import leader_from_spec

            stale_l = leader[1].offboard_timeout_s

            def leader_factory(fpos):
                motion = leader_from_spec(spec, fpos)
                pos = ReportedCurve(leader[0], leader[2], motion.position, clock() + 1e6,
                                    stale_after_s=stale_l, horizon_s=horizon)
                vel = ReportedCurve(leader[0], leader[2], motion.velocity, clock() + 1e6, velocity=True,
                                    stale_after_s=stale_l, horizon_s=horizon)
                leader_measured.extend([pos, vel])
                return VehicleLeader(motion, pos, vel)
        sim = Simulator(spec, leader_factory=leader_factory)
        executed = sim.world.follower.executed
        if spec.follower_quadrotor is not None or spec.leader_quadrotor is not None:
            from ebca.model.vehicle import effective_tracking_error_m

            # the e2 certificate's tracking-error table flies the escape family (seconds of CPU,
            # cached): computed now, not in the planner thread at the first e2 (a stall, a hold)
            effective_tracking_error_m(spec)
        # warm-up: the first lookahead is planned while the vehicle hovers at the start (the
        # first plans cost the most), with the hover's offset from the start as the prediction
        measured = ReportedState(link, frame, executed, clock() + 1e6, stale_after_s=rules.offboard_timeout_s,
                                 horizon_s=horizon)
        # the vehicle's reports replace the simulator's own quadrotor model (a quadrotor spec)
        sim.world.follower_measured = measured.position
        sim.world.follower_measured_state = measured
        sim.quadrotor = None  # nothing reads the simulator's own quadrotor model any more
        warm = time.monotonic()
        warmup = min(cfg.lookahead_s if cfg.warmup_s is None else cfg.warmup_s, spec.horizon_s)
        sim.advance_to(warmup)
        cfg.say(f"planner warm-up: {warmup:g} s planned in "
                f"{time.monotonic() - warm:.2f} s")
        t0 = clock() + PLANNER_HEAD_START_S
        measured.t0 = t0
        curves = {"follower": measured.position, "leader": leader_measured[0] if leader_measured else None}
        for m in (measured.position, measured.velocity, *leader_measured):
            m.predictions = m.fell_back = 0  # the warm-up's (t0 unknown: at the newest) not counted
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
            t0_epoch = t0 + link.epoch_offset_s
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
        planner = PlannerThread(sim, clock, t0, 1.0 / cfg.rate_hz, cfg.lookahead_s, spec.horizon_s,
                                cfg.stall_at_s, cfg.stall_for_s)
        planner.done_model_s = warmup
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
        ended_s = clock() - t0  # (model time: past it the automaton no longer drove the vehicle)
        _leave(cfg, link, rules, stream, result, clock)
        if leader is not None:
            _leave(cfg, leader[0], leader[1], leader[3], dataclasses.replace(result, reason="done"), clock)
        run = flown_run(sim, link, frame, t0, planner, leader, end_s=ended_s)
        result.run = run
        result.stats = mission_stats(stream, planner, link, monitor, frame, t0, rules)
        result.stats["judged_to_s"] = run.spec.horizon_s  # (< horizon_s: the mission or reports ended early)
        result.stats["horizon_s"] = spec.horizon_s
        result.stats["measured_state"] = {"stale_after_s": rules.offboard_timeout_s,
                                          "queries": list(measured.queries)}
        # how each prediction beyond the reports was made (the same instant of the reports whatever
        # the planner's progress, unless that report had not arrived), and how far ahead of the wall
        # clock each event was decided: the flight's own timing, beside its tracking error
        result.stats["prediction"] = {role: c.stats() for role, c in curves.items() if c is not None}
        leads = [x for x in planner.event_leads if x[0] in ("e1", "e2")]
        result.stats["event_lead_s"] = {"min": min((x[2] for x in leads), default=None),
                                        "events": [{"kind": k, "t": t, "lead_s": d} for k, t, d in leads]}
        if leader is not None:
            result.stats["leader"] = {"system_id": leader[0].view.system_id,
                                      "frame_offset_enu_m": list(leader[2].offset_enu_m),
                                      "setpoints_sent": len(leader[3].stats.sent_s)}
        result.stream = stream
        return result
    except LinkError as exc:  # e.g. the climb never settled: hold what flies, then LOITER/LAND
        _abort_bring_up(cfg, opened, f"link error: {exc}")
        return MissionResult("link", str(exc), EXIT_CODES["link"], stream=stream)
    except KeyboardInterrupt as exc:  # before the mission ran: hold what flies, then LOITER/LAND
        _abort_bring_up(cfg, opened, _interrupt_reason(exc))
        return MissionResult("interrupted", "interrupted before the mission", EXIT_CODES["interrupted"],
                             stream=stream)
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


def _compile_before_any_link(cfg: MissionConfig) -> None:
    """The warm-up's model work once on a throwaway simulator before any link thread runs.

    On a fresh install the numba kernels (planner, smooth ramps, quadrotor) compile at their first
    call, and LLVM holds the GIL for seconds: during the real warm-up, while the vehicle hovers in
    offboard/guided, that stalled the setpoint and heartbeat threads by up to ~2.4 s (a CI run on a
    cold cache), past PX4's offboard-loss timeout. Here it costs only time before connecting (and
    almost nothing once the kernels are in numba's cache)."""
    spec = cfg.spec
    t = time.monotonic()
    warmup = min(cfg.lookahead_s if cfg.warmup_s is None else cfg.warmup_s, spec.horizon_s)
    Simulator(spec).advance_to(warmup)
    cfg.say(f"model compiled and warmed in {time.monotonic() - t:.2f} s (before connecting)")


def _abort_bring_up(cfg: MissionConfig, opened: list, reason: str) -> None:
    """Hold every vehicle that streams and ask its autopilot for LOITER/LAND (best effort)."""
    pairs = [(opened[i - 1], item) for i, item in enumerate(opened) if isinstance(item, SetpointStream)]
    for _, stream in pairs:
        stream.hold(reason)
    time.sleep(0.3)
    for link, _ in pairs:
        view = link.view
        for rules in (autopilot_rules("px4"), autopilot_rules("ardupilot")):
            expect = mavlink.MAV_AUTOPILOT_PX4 if rules.name == "px4" else mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
            if view.autopilot == expect and view.armed:
                try:
                    cfg.say(f"left for {rules.leave(link, cfg.on_exit)}")
                except (LinkError, KeyboardInterrupt) as exc:
                    cfg.say(f"could not leave the mode: {exc!r}")


def _spec_ref(spec) -> str:
    """The spec's shipped name if it is one, else its path (for the recording)."""
    from ebca.cli import resolve_spec_path

    try:
        if Path(spec.source).resolve() == resolve_spec_path(spec.name).resolve():
            return spec.name
    except OSError:
        pass
    return str(spec.source)


def _watch(cfg: MissionConfig, link: Link, rules, stream: SetpointStream, planner: PlannerThread, t0: float,
           clock, leader=None) -> MissionResult:
    """Watch the vehicle and the planner until the horizon or a fail-safe."""
    from .realtime import StaleReport

    spec = cfg.spec
    next_live = clock()
    stale_at: float | None = None  # a stale-data hold: a vehicle that also stops beating is "lost"
    try:
        while True:
            time.sleep(0.02)
            now = clock()
            watched = [("vehicle", link, rules)] + ([("leader", leader[0], leader[1])] if leader else [])
            for role, lk, rl in watched:
                stop = _vehicle_check(role, lk.view, rl, now, cfg.heartbeat_timeout_s)
                if stop is not None:
                    return stop
                stale = _stale_reports(role, lk.view, rl, now)
                if stale is not None:
                    stream.hold(stale)
                    stale_at = now if stale_at is None else stale_at
            dead = [s for s in (stream, leader[3] if leader else None) if s is not None and not s.is_alive()]
            if dead:  # nothing streams any more: the autopilot's own failsafe acts (px4.py, ardupilot.py)
                return MissionResult("link", f"the setpoint stream stopped ({dead[0].stats.error}): mission "
                                     "stopped", EXIT_CODES["link"])
            if planner.error is not None:
                stream.hold(f"the planner failed: {planner.error!r}")
                if isinstance(planner.error, StaleReport) and stale_at is None:
                    stale_at = now
            if stale_at is not None and now - stale_at < cfg.heartbeat_timeout_s:
                continue  # held on stale data: wait out the HEARTBEAT timeout before ending as "held"
            if stream.held and stream.hold_settled():
                reason = stream.stats.hold["reason"] if stream.stats.hold else "hold"
                return MissionResult("held", f"mission stopped after a hold ({reason})", EXIT_CODES["held"])
            if now - t0 >= spec.horizon_s and not stream.held:
                return MissionResult("done", f"horizon {spec.horizon_s:g} s reached", EXIT_CODES["done"])
            if cfg.live is not None and now >= next_live:
                next_live = now + 0.5
                cfg.live(_live_line(spec, link, rules, stream, planner, now - t0))
    except KeyboardInterrupt as exc:
        stream.hold(_interrupt_reason(exc))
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


def _stale_reports(role: str, v, rules, now: float) -> str | None:
    """A reason to hold: the vehicle beats but its last LOCAL_POSITION_NED is older than the
    autopilot's offboard timeout (the automaton would plan on a state it no longer knows)."""
    if v.position_s is not None and now - v.position_s > rules.offboard_timeout_s:
        return (f"no LOCAL_POSITION_NED from the {role} for {now - v.position_s:.2f} s (> "
                f"{rules.offboard_timeout_s:g} s, the offboard timeout): the measured state is stale")
    return None


def _live_line(spec, link: Link, rules, stream: SetpointStream, planner: PlannerThread, t: float) -> str:
    """The flight now (model time t): the follower's location and last event in force at t, not
    the planner's, which runs --lookahead-s ahead (the line read `follower=emergency event=e2@1.98`
    at t = -0.27 s while the vehicle flew its nominal path); how far the plan is final is shown."""
    v = link.view
    w = planner.sim.world
    history = list(w.follower.mode_history)  # (a copy: the planner thread appends)
    now_modes = [m for tm, m in history if tm <= t]
    mode = now_modes[-1] if now_modes else (history[0][1] if history else "?")
    last = [e for e in list(w.events) if e["kind"] in ("e0", "e1", "e2", "rejoin") and e["t"] <= t]
    sp = stream._last[0] if stream._last is not None else np.full(3, np.nan)
    pos = stream.frame.to_model(v.position_ned_m) if v.position_ned_m is not None else np.full(3, np.nan)
    sep = float(np.linalg.norm(pos - w.leader.motion.position(max(t, 0.0))))
    ev = f"{last[-1]['kind']}@{last[-1]['t']:.2f}" if last else "-"
    return (f"t={t:6.2f}s {rules.mode_name(v.custom_mode):>11} {'ARMED' if v.armed else 'disarmed'} "
            f"follower={mode:<9} event={ev:<9} sp={np.round(sp, 2).tolist()} "
            f"at={np.round(pos, 2).tolist()} err={float(np.linalg.norm(sp - pos)):.3f}m sep={sep:.2f}m "
            f"planned to {planner.done_model_s:.2f}s")


def _leave(cfg: MissionConfig, link: Link, rules, stream: SetpointStream, result: MissionResult,
           clock) -> None:
    """End the mission the way a pilot expects: hold, then the autopilot's loiter or land."""
    if result.reason == "taken over":
        stream.sending.clear()  # do not fight the pilot or the failsafe
        cfg.say(result.message)
        return
    stream.hold(result.message)  # also at the horizon: brake within a_F,max, then LOITER
    deadline = clock() + 3.0
    while stream.held and not stream.hold_settled() and clock() < deadline:
        time.sleep(0.02)
    if stream.held and stream.hold_settled():
        time.sleep(2 * stream.period_s)  # the rest point itself goes out: the last target the vehicle keeps
    cfg.say(result.message)
    if result.reason == "vehicle lost":  # nobody to command; the autopilot's own failsafe acts
        cfg.say(f"streaming stops after the brake: {rules.after_silence}")
        return
    try:
        mode = rules.leave(link, cfg.on_exit)
        cfg.say(f"left for {mode}")
    except LinkError as exc:
        cfg.say(f"could not leave the mode: {exc}")
    stream.sending.clear()
