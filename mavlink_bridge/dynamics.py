"""The built-in vehicle's motion: a position-controlled point mass (local NED).

A stand-in for the quadrotor model (model/quadrotor.py, issue 6): the SITL vehicle only
calls ``step(dt_s, target) -> VehicleState``, so a quadrotor with the same two methods
replaces it with a one-line change in ``sitl.make_dynamics``. The controller is PX4's
structure reduced to a double integrator: a = a_ff + k_p (p_sp - p) + k_d (v_sp - v),
the acceleration clipped to a_max and the speed to v_max; the ground is z = 0 (NED).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Target", "VehicleState", "PointMassDynamics", "QuadrotorDynamics"]

GRAVITY_MPS2 = 9.80665


@dataclass(frozen=True)
class Target:
    """What the position controller tracks (NED); None fields are not controlled."""

    position_ned_m: np.ndarray | None
    velocity_ned_mps: np.ndarray | None = None
    accel_ned_mps2: np.ndarray | None = None


@dataclass(frozen=True)
class VehicleState:
    position_ned_m: np.ndarray
    velocity_ned_mps: np.ndarray
    accel_ned_mps2: np.ndarray
    on_ground: bool

    def attitude_rad(self) -> tuple[float, float]:
        """(roll, pitch) of a thrust vector that produces this acceleration, yaw 0."""
        ax, ay, az = self.accel_ned_mps2
        up = GRAVITY_MPS2 - az
        return float(np.arctan2(ay, up)), float(-np.arctan2(ax, up))


class PointMassDynamics:
    """Second-order position-controlled point mass, integrated semi-implicitly."""

    def __init__(self, position_ned_m=(0.0, 0.0, 0.0), *, v_max_mps: float = 12.0,
                 a_max_mps2: float = 20.0, kp_per_s2: float = 16.0, kd_per_s: float = 8.0) -> None:
        self.p = np.asarray(position_ned_m, dtype=float).copy()
        self.v = np.zeros(3)
        self.a = np.zeros(3)
        self.v_max, self.a_max, self.kp, self.kd = v_max_mps, a_max_mps2, kp_per_s2, kd_per_s

    def state(self) -> VehicleState:
        return VehicleState(self.p.copy(), self.v.copy(), self.a.copy(), bool(self.p[2] >= -1e-6))

    def step(self, dt_s: float, target: Target | None) -> VehicleState:
        if target is None:  # motors idle: on the ground nothing moves, in the air it sinks
            a = np.zeros(3) if self.p[2] >= -1e-6 else -self.kd * self.v + np.array([0, 0, 1.0])
        else:
            a = np.zeros(3) if target.accel_ned_mps2 is None else np.asarray(target.accel_ned_mps2, float)
            v_sp = np.zeros(3) if target.velocity_ned_mps is None else np.asarray(target.velocity_ned_mps)
            if target.position_ned_m is not None:
                a = a + self.kp * (np.asarray(target.position_ned_m, float) - self.p)
            a = a + self.kd * (v_sp - self.v)
        n = float(np.linalg.norm(a))
        if n > self.a_max:
            a = a * (self.a_max / n)
        v = self.v + a * dt_s
        s = float(np.linalg.norm(v))
        if s > self.v_max:
            v = v * (self.v_max / s)
        p = self.p + v * dt_s
        if p[2] > 0.0:  # ground contact: stop on it
            p[2], v[2] = 0.0, min(v[2], 0.0)
            if target is None or target.position_ned_m is None or target.position_ned_m[2] >= 0:
                v[:2] = 0.0
        self.a, self.v, self.p = (v - self.v) / dt_s, v, p
        return self.state()


class QuadrotorDynamics:
    """The 6-DOF quadrotor of model/vehicle.py (flatness feed-forward + LQR cascade, rotor
    limits) behind the SITL vehicle's two calls; local NED outside, ENU inside (frames.py).

    The rigid-body model has no ground contact: on the ground with no target (disarmed)
    the vehicle stays where it is; a target starts the flight from hover at that point;
    below z = 0 (NED: z > 0) the ground stops it. With no target in the air it descends
    at 0.5 m/s, as an autopilot's land failsafe would."""

    def __init__(self, position_ned_m=(0.0, 0.0, 0.0), params=None) -> None:
        from ebca.model.quadrotor import QuadrotorParams
        from ebca.model.vehicle import QuadrotorSim

        from .frames import ned_to_enu

        self._sim = QuadrotorSim(params or QuadrotorParams(), ned_to_enu(position_ned_m))
        self._sim.step(1e-2, ned_to_enu(position_ned_m))  # compile the kernels before flying
        self._sim.state[0:3] = ned_to_enu(position_ned_m)
        self._sim.state[3:6] = 0.0
        self.p = np.asarray(position_ned_m, dtype=float).copy()
        self.v = np.zeros(3)
        self.a = np.zeros(3)

    def state(self) -> VehicleState:
        return VehicleState(self.p.copy(), self.v.copy(), self.a.copy(), bool(self.p[2] >= -1e-6))

    def step(self, dt_s: float, target: Target | None) -> VehicleState:
        from .frames import enu_to_ned, ned_to_enu

        grounded = self.p[2] >= -1e-6
        if target is None and grounded:
            self.a = np.zeros(3)
            self.v = np.zeros(3)
            return self.state()
        if target is None:
            p_sp, v_sp, a_sp = self.p + np.array([0.0, 0.0, 0.5 * dt_s]), np.array([0.0, 0.0, 0.5]), None
        else:
            p_sp = self.p + (np.zeros(3) if target.velocity_ned_mps is None
                             else np.asarray(target.velocity_ned_mps, float) * dt_s) \
                if target.position_ned_m is None else np.asarray(target.position_ned_m, float)
            v_sp, a_sp = target.velocity_ned_mps, target.accel_ned_mps2
        state = self._sim.step(dt_s, ned_to_enu(p_sp),
                               ned_to_enu(np.zeros(3) if v_sp is None else v_sp),
                               ned_to_enu(np.zeros(3) if a_sp is None else a_sp))
        p, v = enu_to_ned(state[0:3]), enu_to_ned(state[3:6])
        if p[2] > 0.0:  # the ground stops it
            p[2], v[2] = 0.0, min(float(v[2]), 0.0)
            self._sim.state[0:3], self._sim.state[3:6] = ned_to_enu(p), ned_to_enu(v)
        self.a, self.v, self.p = (v - self.v) / dt_s, v, p
        return self.state()
