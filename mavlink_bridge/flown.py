"""The track a vehicle really flew, from its LOCAL_POSITION_NED reports, as a Trajectory.

Reports are (model time, position, velocity) in the model frame; position and velocity
are interpolated linearly between reports (held beyond the ends), the acceleration is
the slope of the reported velocity. A ``FlownVehicle`` hands this track to the
simulate outputs in place of the point mass's exact tracking.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from ebca.model.trajectory import Trajectory
from ebca.model.vehicle import BoundReport, Vehicle

__all__ = ["FlownTrack", "FlownVehicle", "cut_at_last_report"]


class FlownTrack(Trajectory):
    def __init__(self, t_s, position_m, velocity_mps) -> None:
        t = np.asarray(t_s, dtype=float)
        order = np.argsort(t, kind="stable")
        t = t[order]
        keep = np.concatenate([[True], np.diff(t) > 0])  # one report per instant
        self.t = t[keep]
        self.p = np.asarray(position_m, dtype=float).reshape(-1, 3)[order][keep]
        self.v = np.asarray(velocity_mps, dtype=float).reshape(-1, 3)[order][keep]
        if len(self.t) == 0:
            raise ValueError("no position reports")
        if len(self.t) > 1:
            dv = np.diff(self.v, axis=0) / np.diff(self.t)[:, None]
            self.a = np.vstack([dv, dv[-1:]])
        else:
            self.a = np.zeros((1, 3))

    def _derivative(self, t: np.ndarray, order: int) -> np.ndarray:
        if order >= 3:
            return np.zeros((len(t), 3))
        if order == 2:
            idx = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, len(self.t) - 1)
            return self.a[idx].copy()
        data = self.p if order == 0 else self.v
        return np.stack([np.interp(t, self.t, data[:, k]) for k in range(3)], axis=1)


@dataclass(frozen=True)
class FlownVehicle(Vehicle):
    track_flown: FlownTrack
    tracking_error_bound_m: float = 0.0
    # the same reports on the vehicle's own clock (time_boot_ms; mission_outputs.vehicle_clock_track)
    track_vehicle_clock: FlownTrack | None = None

    def track(self, reference: Trajectory) -> Trajectory:
        return self.track_flown

    def check(self, motion: Trajectory, t0_s: float, t1_s: float) -> BoundReport:
        raise NotImplementedError("a flown track is measured, not checked")


def cut_at_last_report(run, last_s: float):
    """The flown run judged only where the vehicle was seen: over [0, last_s] when the reports (or
    the mission) end before the horizon. Beyond the last report the track only holds its last
    point, so a vehicle lost at 3 s read as `s(t) < s_bar from 4.4 s` and a 4.7 m tracking
    error against a leader flying on; the planner's events past last_s (decided up to the
    lookahead ahead) never flew and are dropped with it."""
    import dataclasses

    from ebca.model.outputs import TRACE_DT_S

    if not last_s < run.spec.horizon_s:
        return run
    end = max(float(last_s), TRACE_DT_S)
    run.world.events[:] = [e for e in run.world.events if e["t"] <= end]
    return dataclasses.replace(run, spec=dataclasses.replace(run.spec, horizon_s=end))
