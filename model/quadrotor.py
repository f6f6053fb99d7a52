"""Quadrotor rigid body (Newton-Euler), plus configuration, rotor speeds in rev/s.

Frames: the world is ENU (x east, y north, z up, gravity -g e_z); the body frame is
FLU (x forward, y left, z up along the thrust). The attitude R maps body to world
vectors; roll phi, pitch theta, yaw psi are ZYX angles, R = Rz(psi) Ry(theta) Rx(phi)
(positive pitch tilts the nose down, i.e. the thrust towards +x).

Rotors (plus configuration, arm l from the centre):
  1 front (+x_b), clockwise seen from above;   2 left (+y_b), counter-clockwise;
  3 back (-x_b), clockwise;                   4 right (-y_b), counter-clockwise.
Rotor i gives thrust f_i = k_T n_i^2 along +z_b and a reaction torque about z_b of
+k_D n_i^2 (clockwise rotors 1, 3) or -k_D n_i^2 (rotors 2, 4), so
  F = k_T sum n_i^2,  tau_x = l k_T (n_2^2 - n_4^2),  tau_y = l k_T (n_3^2 - n_1^2),
  tau_z = k_D (n_1^2 - n_2^2 + n_3^2 - n_4^2).
Equations: m v' = R e_z F - m g e_z + f_wind;  J w' = tau - w x J w  (w body rates; rotor
gyroscopic and aerodynamic drag effects are neglected);  q' = q (x) (0, w) / 2 for
the unit quaternion q = (w, x, y, z) of R. Optional first-order motor lag
n_i' = (n_cmd,i - n_i) / T_m. Commanded speeds are saturated to [n_lo, n_hi] (the
paper's 0 <= n_i <= 124 rev/s); a saturation is counted, never hidden.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._jit import njit

__all__ = [
    "QuadrotorParams", "mixer_matrix", "hover_speed_rps", "thrust_max_n",
    "quat_to_rotation", "rotation_to_euler_deg", "derivative", "rk4_step",
    "G_MPS2", "STATE_SIZE",
]

G_MPS2 = 9.81
# state: p(3) v(3) q(4: w x y z) omega(3) n(4)
STATE_SIZE = 17


@dataclass(frozen=True)
class QuadrotorParams:
    """Physical parameters and limits (method-notes section 7 defaults, paper Section 6 limits)."""

    mass_kg: float = 1.0
    k_thrust: float = 4.0e-4  # N s^2 (thrust per (rev/s)^2)
    k_drag: float = 1.0e-5  # N m s^2 (reaction torque per (rev/s)^2)
    arm_m: float = 0.225
    inertia_kgm2: tuple[float, float, float] = (0.0125, 0.0125, 0.0225)  # J = diag
    n_min_rps: float = 0.0
    n_max_rps: float = 124.0
    tilt_max_deg: float = 60.0  # roll and pitch limit
    motor_time_constant_s: float = 0.0  # 0: no motor lag
    wind_force_n: tuple[float, float, float] = (0.0, 0.0, 0.0)  # constant disturbance (ENU)
    disturbance_bound_n: float = 0.0  # |f_wind| <= this is what the tracking error bound covers
    controller_rate_hz: float = 500.0
    integration_rate_hz: float = 1000.0
    # a leader's prefilter (model/reference_filter.py): "centred" (previews 1.5 T of its own motion)
    # or "causal" (reads only the past); spec [leader.quadrotor] reference; unused for a follower
    reference_smoothing: str = "centred"
    # a gust in the simulation (GustProcess): 0 = none (the constant wind_force_n alone); else the
    # Gauss-Markov time constant, around wind_force_n, clipped to |f| <= disturbance_bound_n
    gust_time_constant_s: float = 0.0
    gust_seed: int = 0

    @property
    def inertia(self) -> np.ndarray:
        return np.diag(np.asarray(self.inertia_kgm2, dtype=float))

    def key(self) -> tuple:
        """Hashable identity (for caching designs and bounds)."""
        return (self.mass_kg, self.k_thrust, self.k_drag, self.arm_m, tuple(self.inertia_kgm2),
                self.n_min_rps, self.n_max_rps, self.tilt_max_deg, self.motor_time_constant_s,
                tuple(self.wind_force_n), self.disturbance_bound_n, self.controller_rate_hz,
                self.integration_rate_hz, self.reference_smoothing, self.gust_time_constant_s, self.gust_seed)


def mixer_matrix(p: QuadrotorParams) -> np.ndarray:
    """M with [F, tau_x, tau_y, tau_z] = M [n_1^2, n_2^2, n_3^2, n_4^2] (see module docstring)."""
    kt, kd, L = p.k_thrust, p.k_drag, p.arm_m
    return np.array([
        [kt, kt, kt, kt],
        [0.0, L * kt, 0.0, -L * kt],
        [-L * kt, 0.0, L * kt, 0.0],
        [kd, -kd, kd, -kd],
    ])


def hover_speed_rps(p: QuadrotorParams) -> float:
    """n with 4 k_T n^2 = m g: sqrt(m g / (4 k_T)) (78.3 rev/s for the defaults)."""
    return math.sqrt(p.mass_kg * G_MPS2 / (4.0 * p.k_thrust))


def thrust_max_n(p: QuadrotorParams) -> float:
    return 4.0 * p.k_thrust * p.n_max_rps**2


def quat_to_rotation(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def rotation_to_quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method)."""
    tr = float(np.trace(R))
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2]) * 2
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif R[1, 1] > R[2, 2]:
        s = math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2]) * 2
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1]) * 2
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    q = np.asarray(q)
    return q / np.linalg.norm(q) * (1.0 if q[0] >= 0 else -1.0)


def quats_to_euler_deg(q: np.ndarray) -> np.ndarray:
    """(N, 4) quaternions -> (N, 3) roll, pitch, yaw in degrees (ZYX)."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.degrees(np.stack([roll, pitch, yaw], axis=1))


def rotation_to_euler_deg(R: np.ndarray) -> np.ndarray:
    return quats_to_euler_deg(rotation_to_quat(R)[None])[0]


def tilt_deg_from_quats(q: np.ndarray) -> np.ndarray:
    """Angle between z_b and z_world (the roll/pitch limit bounds it: cos tilt = cos phi cos theta)."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    zz = 1 - 2 * (q[:, 1] ** 2 + q[:, 2] ** 2)
    return np.degrees(np.arccos(np.clip(zz, -1.0, 1.0)))


# --------------------------------------------------------------------------- dynamics
# Plain-float kernels: numba-compiled where available (model/_jit.py), else plain Python.

@njit
def derivative(x: np.ndarray, n_cmd: np.ndarray, c: np.ndarray) -> np.ndarray:
    """State derivative. c = constants vector (see `constants`)."""
    m, kt, kd, L, jx, jy, jz, tm, fwx, fwy, fwz, g = (c[0], c[1], c[2], c[3], c[4], c[5], c[6],
                                                      c[7], c[8], c[9], c[10], c[11])
    dx = np.zeros(17)
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]
    nq = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    qw, qx, qy, qz = qw / nq, qx / nq, qy / nq, qz / nq
    wx, wy, wz = x[10], x[11], x[12]
    if tm > 0.0:
        n1, n2, n3, n4 = x[13], x[14], x[15], x[16]
        dx[13] = (n_cmd[0] - n1) / tm
        dx[14] = (n_cmd[1] - n2) / tm
        dx[15] = (n_cmd[2] - n3) / tm
        dx[16] = (n_cmd[3] - n4) / tm
    else:
        n1, n2, n3, n4 = n_cmd[0], n_cmd[1], n_cmd[2], n_cmd[3]
    s1, s2, s3, s4 = n1 * n1, n2 * n2, n3 * n3, n4 * n4
    F = kt * (s1 + s2 + s3 + s4)
    tx = L * kt * (s2 - s4)
    ty = L * kt * (s3 - s1)
    tz = kd * (s1 - s2 + s3 - s4)
    # third column of R (body z in world)
    zx = 2 * (qx * qz + qw * qy)
    zy = 2 * (qy * qz - qw * qx)
    zzc = 1 - 2 * (qx * qx + qy * qy)
    dx[0], dx[1], dx[2] = x[3], x[4], x[5]
    dx[3] = (zx * F + fwx) / m
    dx[4] = (zy * F + fwy) / m
    dx[5] = (zzc * F + fwz) / m - g
    dx[6] = 0.5 * (-qx * wx - qy * wy - qz * wz)
    dx[7] = 0.5 * (qw * wx + qy * wz - qz * wy)
    dx[8] = 0.5 * (qw * wy - qx * wz + qz * wx)
    dx[9] = 0.5 * (qw * wz + qx * wy - qy * wx)
    dx[10] = (tx - (wy * jz * wz - wz * jy * wy)) / jx
    dx[11] = (ty - (wz * jx * wx - wx * jz * wz)) / jy
    dx[12] = (tz - (wx * jy * wy - wy * jx * wx)) / jz
    return dx


@njit
def rk4_step(x: np.ndarray, n_cmd: np.ndarray, c: np.ndarray, h: float) -> np.ndarray:
    """One RK4 step. Element loops rather than array expressions: the same operations in the same
    order (x + (0.5 h) k1, ..., x + (h/6) (((k1 + 2 k2) + 2 k3) + k4)), but numba compiles no
    broadcasting machinery for them (about 1 s of a first use's compiling)."""
    n = x.shape[0]
    half = 0.5 * h
    y = np.empty(n)
    k1 = derivative(x, n_cmd, c)
    for i in range(n):
        y[i] = x[i] + half * k1[i]
    k2 = derivative(y, n_cmd, c)
    for i in range(n):
        y[i] = x[i] + half * k2[i]
    k3 = derivative(y, n_cmd, c)
    for i in range(n):
        y[i] = x[i] + h * k3[i]
    k4 = derivative(y, n_cmd, c)
    sixth = h / 6.0
    out = np.empty(n)
    for i in range(n):
        out[i] = x[i] + sixth * (((k1[i] + 2.0 * k2[i]) + 2.0 * k3[i]) + k4[i])
    nq = math.sqrt(out[6] ** 2 + out[7] ** 2 + out[8] ** 2 + out[9] ** 2)
    for i in range(6, 10):
        out[i] = out[i] / nq
    return out


def constants(p: QuadrotorParams, wind_n: np.ndarray | None = None) -> np.ndarray:
    w = np.asarray(p.wind_force_n if wind_n is None else wind_n, dtype=float)
    jx, jy, jz = p.inertia_kgm2
    return np.array([p.mass_kg, p.k_thrust, p.k_drag, p.arm_m, jx, jy, jz,
                     p.motor_time_constant_s, w[0], w[1], w[2], G_MPS2], dtype=float)


def hover_state(p: QuadrotorParams, position_m: np.ndarray, velocity_mps: np.ndarray | None = None,
                quat: np.ndarray | None = None, omega: np.ndarray | None = None,
                rotor_rps: np.ndarray | None = None) -> np.ndarray:
    x = np.zeros(STATE_SIZE)
    x[0:3] = position_m
    if velocity_mps is not None:
        x[3:6] = velocity_mps
    x[6:10] = (1.0, 0.0, 0.0, 0.0) if quat is None else quat
    if omega is not None:
        x[10:13] = omega
    x[13:17] = hover_speed_rps(p) if rotor_rps is None else rotor_rps
    return x


# --------------------------------------------------------------------------- disturbance input

def gust_forces_n(ts_s: np.ndarray, f_bar_n: float, seed: int, time_constant_s: float = 0.3,
                  mean_n: np.ndarray | None = None) -> np.ndarray:
    """A gust: a bounded time-varying force (N, ENU) at ts_s (the controller ticks; the kernel
    holds each over its period), |f(t)| <= f_bar_n at every tick.

    Dryden-like: per axis a first-order Gauss-Markov process (time constant time_constant_s, unit
    stationary variance, exact discretisation) around mean_n, scaled so that 2 sigma is f_bar, then
    projected radially onto the ball |f| <= f_bar (the clip makes the bound hard: with sigma = f_bar/2
    per axis a gust spends about a quarter of its time at |f| = f_bar, in changing directions). The
    tracking bounds cover any time course within |f| <= f_bar (proofs/README 12, "gusts"); this only
    draws members of the class."""
    ts = np.asarray(ts_s, dtype=float)
    rng = np.random.default_rng(seed)
    x = np.empty((len(ts), 3))
    if len(ts) == 0:
        return x
    # the draws at once (the generator's stream is the same as one 3-vector per tick), the factors
    # by math.exp / math.sqrt per tick, the recursion in a compiled loop on the same float operations:
    # bit for bit the per-tick loop it replaced (tests/test_quadrotor.py), 10x faster (an e2 own-flight
    # check draws three gusts of a thousand ticks)
    z = rng.standard_normal((len(ts), 3))
    phi = np.array([0.0] + [math.exp(-max(d, 0.0) / time_constant_s) for d in np.diff(ts).tolist()])
    c = np.array([0.0] + [math.sqrt(1.0 - v * v) for v in phi[1:].tolist()])
    _gauss_markov(z, phi, c, x)
    f = (np.zeros(3) if mean_n is None else np.asarray(mean_n, dtype=float)) + 0.5 * f_bar_n * x
    norm = np.linalg.norm(f, axis=1, keepdims=True)
    return f * np.minimum(1.0, f_bar_n / np.maximum(norm, 1e-300))


@njit
def _gauss_markov(z, phi, c, out):
    """out[0] = z[0]; out[k] = phi[k] out[k - 1] + c[k] z[k] (per axis, no fused multiply-add)."""
    for j in range(3):
        out[0, j] = z[0, j]
    for k in range(1, z.shape[0]):
        for j in range(3):
            out[k, j] = phi[k] * out[k - 1, j] + c[k] * z[k, j]


class GustProcess:
    """The gust a simulated vehicle meets: gust_forces_n's process on the controller's tick grid
    (period dt_s, row k = period k of the vehicle), drawn as far as asked and never redrawn, so a
    vehicle that integrates ahead on a copy and later commits sees the same force in each period.
    Around p.wind_force_n, |f| <= p.disturbance_bound_n at every tick."""

    def __init__(self, p: QuadrotorParams, dt_s: float) -> None:
        self.f_bar, self.tau = float(p.disturbance_bound_n), float(p.gust_time_constant_s)
        self.dt = float(dt_s)
        self.mean = np.asarray(p.wind_force_n, dtype=float)
        self._rng = np.random.default_rng(int(p.gust_seed))
        self._x = np.empty((0, 3))

    def rows(self, k0: int, n: int) -> np.ndarray:
        """The forces (N, ENU) of periods k0 .. k0 + n - 1."""
        need = k0 + n
        if need > len(self._x):
            phi = math.exp(-self.dt / self.tau)
            add = np.empty((need - len(self._x), 3))
            prev = self._x[-1] if len(self._x) else None
            for i in range(len(add)):
                z = self._rng.standard_normal(3)
                prev = z if prev is None else phi * prev + math.sqrt(1.0 - phi * phi) * z
                add[i] = prev
            self._x = np.vstack([self._x, add])
        f = self.mean + 0.5 * self.f_bar * self._x[k0:need]
        norm = np.linalg.norm(f, axis=1, keepdims=True)
        return f * np.minimum(1.0, self.f_bar / np.maximum(norm, 1e-300))
