"""The mission's outputs: the flown run (vehicle reports as the follower and leader tracks),
the stream's statistics, and the files (simulate's, plus bridge.json and setpoints.csv).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
from ebca.model.simulator import Simulator

from .frames import LocalFrame, ned_to_enu
from .link import Link
from .monitor import RuntimeMonitor
from .realtime import PlannerThread, VehicleLeader
from .stream import SetpointStream

__all__ = ["flown_run", "mission_stats", "write_mission_outputs", "vehicle_clock_track"]


def _track_of(link: Link, frame: LocalFrame, t0: float):
    from .flown import FlownTrack

    hist = [h for h in link.view.history if h[0] >= t0 - 0.2]
    if not hist:
        return None
    ts = np.array([h[0] - t0 for h in hist])
    data = np.array([h[1] for h in hist])
    return FlownTrack(ts, frame.to_model(data[:, :3]), ned_to_enu(data[:, 3:]))


def vehicle_clock_track(link: Link, frame: LocalFrame, t0: float):
    """The follower's reports placed on the vehicle's own clock (LOCAL_POSITION_NED's
    time_boot_ms), not on when the bridge's link thread received them.

    The receipt time is the vehicle's instant plus the link latency, which on a loaded machine
    (a starved receive thread) reaches 0.1-0.2 s: at 1.2 m/s that alone reads as 0.1-0.25 m of
    "tracking error". The boot clock is mapped to the bridge's clock by the smallest receipt
    delay seen (wall - boot over all reports: the least-delayed report bounds the offset to
    within its own latency), so a report's model time is when the vehicle was there."""
    from .flown import FlownTrack

    hist, boot = link.view.history, link.view.boot_ms
    n = min(len(hist), len(boot))
    if n == 0:
        return None
    wall = np.array([h[0] for h in hist[:n]], dtype=float)
    boot_s = np.array(boot[:n], dtype=float) * 1e-3
    ts = boot_s + float(np.min(wall - boot_s)) - t0
    keep = ts >= -0.2
    if not keep.any():
        return None
    data = np.array([h[1] for h in hist[:n]], dtype=float)[keep]
    return FlownTrack(ts[keep], frame.to_model(data[:, :3]), ned_to_enu(data[:, 3:]))


def _receipt_delay_ms(link: Link) -> dict | None:
    """How much later than the least-delayed one each position report was received (bridge
    clock minus the vehicle's time_boot_ms, less its minimum): the link's latency jitter."""
    hist, boot = link.view.history, link.view.boot_ms
    n = min(len(hist), len(boot))
    if n == 0:
        return None
    d = np.array([h[0] for h in hist[:n]]) - np.array(boot[:n], dtype=float) * 1e-3
    d = (d - d.min()) * 1e3
    return {"p50": float(np.percentile(d, 50)), "p99": float(np.percentile(d, 99)), "max": float(d.max())}


def flown_run(sim: Simulator, link: Link, frame: LocalFrame, t0: float, planner: PlannerThread, leader=None,
              end_s: float | None = None):
    """The run with the vehicles' reports as its tracks; end_s (model time the mission stopped,
    None: the horizon) and the last report bound the span it is judged over (cut_at_last_report)."""
    from .flown import FlownVehicle, cut_at_last_report

    planner.stop()
    run = sim.finish()
    if leader is not None:
        track = _track_of(leader[0], leader[2], t0)
        if track is not None:  # the separation in the outputs is between the two vehicles' reports
            m = run.world.leader.motion
            run.world.leader.motion = VehicleLeader(m.spec_motion, track.position, track.velocity,
                                                     vectorized=True)
            run = dataclasses.replace(run, leader_flown=None)  # not the simulator's leader model
    track = _track_of(link, frame, t0)
    if track is None:
        return run
    # a quadrotor spec's own model of the follower (and its rotor summary) is not the vehicle:
    # the outputs are the reports
    run = dataclasses.replace(run, vehicle=FlownVehicle(track, run.spec.tracking_error_bound_m,
                                                        vehicle_clock_track(link, frame, t0)),
                              quadrotor=None)
    return cut_at_last_report(run, min(float(track.t[-1]), np.inf if end_s is None else end_s))


def mission_stats(stream: SetpointStream, planner: PlannerThread, link: Link, monitor: RuntimeMonitor,
                  frame: LocalFrame, t0: float, rules) -> dict:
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
        "report_receipt_delay_ms": _receipt_delay_ms(link),
        "signing": signing_counts(link.mav) if link.mav.signing.secret_key is not None else None,
    }


def _error_stats(err: np.ndarray, ts: np.ndarray) -> dict:
    """The flown tracking error (m) over the judged span: max (and when), p95, rms, mean. It is
    reported beside the path judgement (left_path_s: the commanded plan's departures), never
    read as one (model/outputs.path_judgement)."""
    return {"max": float(err.max()), "p95": float(np.percentile(err, 95)),
            "rms": float(np.sqrt(np.mean(err ** 2))), "mean": float(err.mean()),
            "t_max_s": float(ts[int(np.argmax(err))])}


def write_mission_outputs(result, out: Path, plots: bool = True) -> dict:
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
        extra["tracking_error_m"] = _error_stats(err, ts)
        vc = getattr(run.vehicle, "track_vehicle_clock", None)
        if vc is not None:  # the same on the vehicle's clock: the link's receipt latency taken out
            err_vc = np.linalg.norm(vc.position(ts) - plan, axis=1)
            extra["tracking_error_vehicle_clock_m"] = _error_stats(err_vc, ts)
        summary = {**s.data, "bridge": extra}
        atomic_write(out / "summary.json", json.dumps(to_jsonable(summary), indent=2) + "\n")
    log = result.stream.stats.log if result.stream is not None else []
    lines = ["t,x,y,z,vx,vy,vz,held"] + [
        f"{r['t']:.4f},{r['p'][0]:.5f},{r['p'][1]:.5f},{r['p'][2]:.5f},{r['v'][0]:.5f},{r['v'][1]:.5f},"
        f"{r['v'][2]:.5f},{int(r['held'])}" for r in log if "p" in r]
    atomic_write(out / "setpoints.csv", "\n".join(lines) + "\n")
    atomic_write(out / "bridge.json", json.dumps(to_jsonable(extra), indent=2) + "\n")
    return summary or extra
