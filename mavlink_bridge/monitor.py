"""Runtime monitor on every outgoing setpoint, with a fallback (ModelPlex-style).

The monitor checks what the automaton promises of the follower's reference: speed
<= v_F,max, acceleration <= a_F,max, inside the geofence (if given), and the certified
clearance: the distance from the setpoint to the prediction set in force at least
s_bar + the tracking-error bound (typed for a point mass, computed for a quadrotor; the
leader is in the set, so this is eqn (1) for the reference; the set is the one in force
at the setpoint's time, as the planner may have run ahead). It reports each verdict with
the clearance margin; the stream replaces a failing setpoint by its fallback (the hold:
brake to rest within a_F,max from the last setpoint that passed) and logs why.
"""

from __future__ import annotations

import bisect
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = ["Verdict", "RuntimeMonitor", "Geofence", "parse_geofence", "set_in_force"]

REL_TOL = 1e-6


@dataclass(frozen=True)
class Geofence:
    """An axis-aligned box in the model frame (ENU, m)."""

    low_m: tuple[float, float, float]
    high_m: tuple[float, float, float]

    def excess_m(self, p: np.ndarray) -> float:
        """How far p lies outside the box (0 inside)."""
        out = np.maximum(np.asarray(self.low_m) - p, 0.0) + np.maximum(p - np.asarray(self.high_m), 0.0)
        return float(np.linalg.norm(out))


def parse_geofence(text: str) -> Geofence:
    from ebca.model.spec import SpecError

    try:
        v = [float(x) for x in text.split(",")]
    except ValueError:
        v = []
    if len(v) != 6 or not all(lo < hi for lo, hi in zip(v[:3], v[3:], strict=True)):
        raise SpecError("--geofence-m", "geofence", "XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX (ENU m, min < max)", text)
    return Geofence(tuple(v[:3]), tuple(v[3:]))


def set_in_force(history: list[tuple[float, object]], t_s: float):
    """The prediction set in force at t_s: the last one adopted at or before t_s."""
    i = bisect.bisect_right(history, t_s, key=lambda h: h[0]) - 1
    return history[i][1] if i >= 0 else None


@dataclass(frozen=True)
class Verdict:
    ok: bool
    reasons: tuple[str, ...]
    clearance_margin_m: float | None  # distance to the set minus the required clearance


class RuntimeMonitor:
    def __init__(self, v_max_mps: float, a_max_mps2: float, required_clearance_m: float,
                 prediction_set: Callable[[float], object] | None = None,
                 geofence: Geofence | None = None) -> None:
        self.v_max, self.a_max = v_max_mps, a_max_mps2
        self.required_m = required_clearance_m
        self.prediction_set = prediction_set
        self.geofence = geofence
        self.checked = 0
        self.failed = 0
        self.min_margin_m = np.inf

    @staticmethod
    def for_spec(spec, prediction_set=None, geofence: Geofence | None = None) -> RuntimeMonitor:
        """The spec's monitor: the tracking error is the computed one for quadrotors
        (model/vehicle.py monitor_tracking_error_m), the typed one for point masses."""
        from ebca.model.vehicle import monitor_tracking_error_m

        return RuntimeMonitor(spec.follower_v_max_mps, spec.follower_a_max_mps2,
                              spec.s_bar_m + monitor_tracking_error_m(spec), prediction_set, geofence)

    def check(self, t_s: float, p, v, a) -> Verdict:
        p, v, a = (np.asarray(x, dtype=float) for x in (p, v, a))
        reasons = []
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(v)) and np.all(np.isfinite(a))):
            reasons.append("not finite")
        speed, accel = float(np.linalg.norm(v)), float(np.linalg.norm(a))
        if speed > self.v_max * (1 + REL_TOL):
            reasons.append(f"speed {speed:.3f} > v_F,max {self.v_max:.3f} m/s")
        if accel > self.a_max * (1 + REL_TOL):
            reasons.append(f"acceleration {accel:.3f} > a_F,max {self.a_max:.3f} m/s^2")
        if self.geofence is not None and (x := self.geofence.excess_m(p)) > 0:
            reasons.append(f"{x:.3f} m outside the geofence")
        margin = None
        if self.prediction_set is not None:
            pset = self.prediction_set(t_s)
            if pset is not None:
                d = float(pset.distance(p[None, :], np.array([t_s]))[0])
                margin = d - self.required_m
                self.min_margin_m = min(self.min_margin_m, margin)
                if margin < 0:
                    reasons.append(f"clearance to the prediction set {d:.3f} m < {self.required_m:.3f} m")
        self.checked += 1
        if reasons:
            self.failed += 1
        return Verdict(not reasons, tuple(reasons), margin)
