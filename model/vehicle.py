"""Vehicle models behind one interface: reference in, actual motion out (ENU).

The point mass is a double integrator with flatness feed-forward a = w''(t): from
matching initial conditions it follows any reference exactly, so its tracking
error bound is 0 m. A quadrotor model (later) returns its own motion and a
nonzero bound, which the safety argument adds to s_bar (spec
safety.tracking_error_bound_m).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .trajectory import Trajectory

__all__ = ["Vehicle", "PointMass", "BoundReport"]


@dataclass(frozen=True)
class BoundReport:
    max_speed_mps: float
    max_accel_mps2: float
    within_bounds: bool


class Vehicle:
    """Interface: the motion the vehicle really performs for a reference."""

    tracking_error_bound_m: float = 0.0

    def track(self, reference: Trajectory) -> Trajectory:
        raise NotImplementedError

    def check(self, motion: Trajectory, t0_s: float, t1_s: float) -> BoundReport:
        raise NotImplementedError


@dataclass(frozen=True)
class PointMass(Vehicle):
    v_max_mps: float
    a_max_mps2: float
    tracking_error_bound_m: float = 0.0

    def track(self, reference: Trajectory) -> Trajectory:
        return reference  # exact tracking with feed-forward a = w''

    def check(self, motion: Trajectory, t0_s: float, t1_s: float, dt_s: float = 1e-3) -> BoundReport:
        ts = np.arange(t0_s, t1_s + dt_s / 2, dt_s)
        v = float(np.max(np.linalg.norm(motion.velocity(ts), axis=1)))
        a = float(np.max(np.linalg.norm(motion.acceleration(ts), axis=1)))
        ok = v <= self.v_max_mps * (1 + 1e-6) and a <= self.a_max_mps2 * (1 + 1e-6)
        return BoundReport(v, a, ok)
