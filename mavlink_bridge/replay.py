"""`ebca replay-tlog`: the flown run rebuilt from a recording alone.

The recording's annotations name the spec, the method, the frame offset and t = 0;
the vehicle's LOCAL_POSITION_NED reports are the follower's flown track. The automaton
is re-run with that track as the follower's measured position (World.follower_measured),
so the trace's follower columns are the recording itself and the summary's separation
is between the recorded follower and the spec's leader.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from ebca.model.simulator import Simulator

from .flown import FlownTrack, FlownVehicle, cut_at_last_report
from .tlog import read_tlog

__all__ = ["replay_tlog"]


def replay_tlog(path: Path, spec_arg: str | None = None):
    """(SimulationRun with the flown follower, Recording)."""
    from ebca.model.spec import SpecError

    from ebca.cli import _load

    rec = read_tlog(path)
    ref = spec_arg or rec.notes.get("spec")
    if ref is None:
        raise SpecError(str(path), "spec", "an 'ebca spec=' annotation (a bridge recording) or --spec", None)
    if rec.t0_s is None or "ofs" not in rec.notes:
        raise SpecError(str(path), "t0", "the annotations of a recorded mission (t0 and ofs)", rec.notes)
    spec = _load(ref, rec.notes.get("method"))
    if "horizon" in rec.notes:
        try:
            spec = dataclasses.replace(spec, horizon_s=float(rec.notes["horizon"]))
        except ValueError:
            raise SpecError(str(path), "horizon", "a number of seconds", rec.notes["horizon"]) from None
    try:
        offset = tuple(float(x) for x in rec.notes["ofs"].split(","))
    except ValueError:
        raise SpecError(str(path), "ofs", "three numbers", rec.notes["ofs"]) from None
    ts, pos, vel = rec.track(offset)
    track = FlownTrack(ts, pos, vel)
    factory = None
    if rec.leader_reports:  # the leader was a vehicle too: its recorded track is the leader
        from ebca.model.leader import leader_from_spec

        from .realtime import VehicleLeader

        try:
            lofs = tuple(float(x) for x in rec.notes["lofs"].split(","))
        except (KeyError, ValueError):
            raise SpecError(str(path), "lofs", "the leader's frame offset", rec.notes.get("lofs")) from None
        lt, lp, lv = rec.track(lofs, leader=True)
        leader_track = FlownTrack(lt, lp, lv)

        def factory(fpos):
            return VehicleLeader(leader_from_spec(spec, fpos), leader_track.position, leader_track.velocity,
                                  vectorized=True)
    sim = Simulator(spec, leader_factory=factory)
    sim.world.follower_measured = track.position
    # the e2 escape starts from the recorded state (the live run's may have been a prediction
    # over the lookahead: realtime.ReportedState; the recording has the reports only)
    sim.world.follower_measured_state = lambda t: (track.position(t), track.velocity(t),
                                                   track.acceleration(t))
    run = sim.run()
    run = dataclasses.replace(run, vehicle=FlownVehicle(track, spec.tracking_error_bound_m))
    return cut_at_last_report(run, float(track.t[-1])), rec  # (judged only where the vehicle was seen)
