"""The quadrotor's local tracking controller C_F (and C_L): flatness feed-forward + feedback.

Two degrees of freedom. Feed-forward: the flatness map of the plan (model/flatness.py)
gives the thrust, the attitude, the body rates and the angular accelerations that make
the model fly the plan exactly. Feedback: a cascade whose gains are LQR designs
(`control.lqr`) on the hover linearisation, computed here from the model:
  outer  a_cmd = a_r - K_p e_p - K_d e_v (per axis; double integrator, Bryson weights),
  thrust vector t = a_cmd + g e_z (horizontal part limited to the tilt limit), F = m t . R e_z,
  desired attitude R_d = tilt_rotation(t/|t|) (torsion-free, like the feed-forward),
  inner  tau = J(-K_R e_R - K_w e_w + R^T R_d w_r') + w x J w,
         e_R = vee(R_d^T R - R^T R_d)/2, e_w = w - R^T R_d w_r (per axis; J theta'' = tau),
  rotor speeds from the inverse mixer, saturated to [n_lo, n_hi] (counted).
The controller runs at controller_rate_hz (500 Hz: zero-order hold of rotor commands),
the model is integrated with RK4 at integration_rate_hz (1 kHz).

`design_controller` reports the closed-loop poles of the full 12-state hover
linearisation (continuous and sampled at the controller rate) and the gain and phase
margins with the loop broken at each input (thrust, roll, pitch, yaw torque) in turn.
`tracking_error_bound` computes the bound eps on |p - w| that the safety argument uses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ._jit import njit
from .flatness import derivatives_upto, flat_table
from .quadrotor import (
    G_MPS2,
    STATE_SIZE,
    QuadrotorParams,
    constants,
    hover_speed_rps,
    mixer_matrix,
    rk4_step,
)
from .trajectory import Trajectory

__all__ = ["ControllerDesign", "design_controller", "fly_kernel", "reference_table", "fly",
           "TrackingBound", "tracking_error_bound", "l1_gain_force_to_position", "escape_family",
           "initial_state", "REF_COLUMNS", "BRYSON", "CUT_FRACTIONS", "escape_cases",
           "outer_error_l1_gain_s2", "accel_residual", "outer_error_impulse", "step_response_bound_s",
           "residual_convolution_m", "WIND_DIRECTIONS", "wind_forces_n", "GUST_TIME_CONSTANTS_S",
           "GUST_ALIGNED_PASSES", "gust_set_n", "error_aligned_gust_n", "gusty_flights", "cut_in_premise",
           "compute_tracking_bound"]

REF_COLUMNS = 15  # p(3) v(3) a(3) w_r(3) w_r'(3)

# Bryson's rule: the largest acceptable error and effort per loop (the design's only inputs)
BRYSON = {
    "position": (0.1, 0.25, 3.0),  # e_p [m], e_v [m/s], a [m/s^2]
    "altitude": (0.1, 0.25, 3.0),
    "attitude": (0.03, 0.5, 60.0),  # e_R [rad], e_w [rad/s], w' [rad/s^2]
    "yaw": (0.1, 1.0, 5.0),
}


@dataclass(frozen=True)
class LoopMargin:
    loop: str
    gain_margin_db: float
    phase_margin_deg: float
    crossover_radps: float


@dataclass(frozen=True)
class ControllerDesign:
    gains: np.ndarray  # kp_xy, kd_xy, kp_z, kd_z, kR_xy, kw_xy, kR_z, kw_z
    K: np.ndarray  # (4, 12) the linearised law u = -K x (x = p, v, eta, w; u = dF, tau)
    A: np.ndarray
    B: np.ndarray
    poles: np.ndarray  # continuous closed loop
    poles_sampled_abs: np.ndarray  # |z| of the closed loop sampled at the controller rate
    margins: tuple[LoopMargin, ...]
    controller_rate_hz: float
    integration_rate_hz: float

    def report(self) -> str:
        lines = [f"controller {self.controller_rate_hz:g} Hz (ZOH), model RK4 at "
                 f"{self.integration_rate_hz:g} Hz",
                 "gains: " + " ".join(f"{n} {v:.3f}" for n, v in zip(
                     ("kp_xy", "kd_xy", "kp_z", "kd_z", "kR_xy", "kw_xy", "kR_z", "kw_z"), self.gains,
                     strict=True)),
                 "closed-loop poles (rad/s): " + ", ".join(
                     f"{p.real:.2f}{p.imag:+.2f}j" for p in sorted(self.poles, key=lambda z: z.real)),
                 f"sampled at {self.controller_rate_hz:g} Hz: max |z| = "
                 f"{float(np.max(self.poles_sampled_abs)):.6f} (< 1: stable)"]
        for m in self.margins:
            lines.append(f"loop broken at {m.loop:>6}: gain margin {m.gain_margin_db:6.1f} dB, "
                         f"phase margin {m.phase_margin_deg:5.1f} deg at {m.crossover_radps:.2f} rad/s")
        return "\n".join(lines)


def _lqr2(e_x: float, e_v: float, u: float) -> tuple[float, float]:
    import control

    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0], [1.0]])
    K, _, _ = control.lqr(A, B, np.diag([1 / e_x**2, 1 / e_v**2]), np.array([[1 / u**2]]))
    return float(K[0, 0]), float(K[0, 1])


def hover_linearisation(p: QuadrotorParams) -> tuple[np.ndarray, np.ndarray]:
    """x = (p, v, roll/pitch/yaw, body rates), u = (dF, tau): the model at hover (ENU, FLU)."""
    A = np.zeros((12, 12))
    A[0:3, 3:6] = np.eye(3)
    A[3, 7] = G_MPS2  # v_x' = g theta
    A[4, 6] = -G_MPS2  # v_y' = -g phi
    A[6:9, 9:12] = np.eye(3)
    B = np.zeros((12, 4))
    B[5, 0] = 1.0 / p.mass_kg
    J = np.asarray(p.inertia_kgm2, dtype=float)
    B[9, 1], B[10, 2], B[11, 3] = 1 / J[0], 1 / J[1], 1 / J[2]
    return A, B


def _linear_law(p: QuadrotorParams, g: np.ndarray) -> np.ndarray:
    kp, kd, kpz, kdz, kr, kw, krz, kwz = g
    J = np.asarray(p.inertia_kgm2, dtype=float)
    K = np.zeros((4, 12))
    K[0, 2], K[0, 5] = p.mass_kg * kpz, p.mass_kg * kdz  # dF = m a_z,cmd
    # roll: phi_d = -a_y,cmd / g = (kp y + kd v_y)/g ; tau_x = J(-kr (phi - phi_d) - kw w_x)
    K[1, 6], K[1, 9] = J[0] * kr, J[0] * kw
    K[1, 1], K[1, 4] = -J[0] * kr * kp / G_MPS2, -J[0] * kr * kd / G_MPS2
    # pitch: theta_d = a_x,cmd / g = -(kp x + kd v_x)/g
    K[2, 7], K[2, 10] = J[1] * kr, J[1] * kw
    K[2, 0], K[2, 3] = J[1] * kr * kp / G_MPS2, J[1] * kr * kd / G_MPS2
    K[3, 8], K[3, 11] = J[2] * krz, J[2] * kwz
    return K


@lru_cache(maxsize=32)
def _design_cached(key: tuple, p: QuadrotorParams) -> ControllerDesign:
    """The design from the per-user disk cache (model/disk_cache.py, keyed like the tracking tables:
    every parameter, the model's source, the libraries' versions), computed and stored on a miss:
    python-control (about 1.3 s to import) is then imported only on a miss."""
    from .disk_cache import cached, params_args

    return cached("controller_design", {"params": params_args(p)}, lambda: compute_controller_design(p),
                  _encode_design, _decode_design)


def _encode_design(d: ControllerDesign) -> dict:
    from .disk_cache import encode_array

    return {"arrays": {n: encode_array(getattr(d, n)) for n in _DESIGN_ARRAYS},
            "margins": [[m.loop, float(m.gain_margin_db), float(m.phase_margin_deg), float(m.crossover_radps)]
                        for m in d.margins],
            # the rates as the parameters hold them (an int from a spec stays an int)
            "controller_rate_hz": d.controller_rate_hz, "integration_rate_hz": d.integration_rate_hz}


def _decode_design(doc: dict) -> ControllerDesign:
    """_encode_design's inverse, bit for bit; raises on anything malformed (the file is then recomputed)."""
    from .disk_cache import decode_array

    if set(doc) != {"arrays", "margins", "controller_rate_hz", "integration_rate_hz"} \
            or set(doc["arrays"]) != set(_DESIGN_ARRAYS):
        raise ValueError("a controller design expected")
    margins = []
    for m in doc["margins"]:
        if not (isinstance(m, list) and len(m) == 4 and isinstance(m[0], str)
                and all(isinstance(x, float) for x in m[1:])):
            raise ValueError(f"a loop margin expected, got {m!r}")
        margins.append(LoopMargin(*m))
    rates = (doc["controller_rate_hz"], doc["integration_rate_hz"])
    if not all(isinstance(x, int | float) and not isinstance(x, bool) for x in rates):
        raise ValueError("rates: numbers expected")
    return ControllerDesign(*(decode_array(doc["arrays"][n]) for n in _DESIGN_ARRAYS), tuple(margins), *rates)


_DESIGN_ARRAYS = ("gains", "K", "A", "B", "poles", "poles_sampled_abs")  # ControllerDesign's order


def compute_controller_design(p: QuadrotorParams) -> ControllerDesign:
    """design_controller without any cache: the LQR gains (Bryson's rule), poles and margins."""
    import control

    kp, kd = _lqr2(*BRYSON["position"])
    kpz, kdz = _lqr2(*BRYSON["altitude"])
    kr, kw = _lqr2(*BRYSON["attitude"])
    krz, kwz = _lqr2(*BRYSON["yaw"])
    gains = np.array([kp, kd, kpz, kdz, kr, kw, krz, kwz])
    A, B = hover_linearisation(p)
    K = _linear_law(p, gains)
    Acl = A - B @ K
    poles = np.linalg.eigvals(Acl)
    dt = 1.0 / p.controller_rate_hz
    sysd = control.c2d(control.ss(A, B, np.eye(12), np.zeros((12, 4))), dt, method="zoh")
    zabs = np.abs(np.linalg.eigvals(np.asarray(sysd.A) - np.asarray(sysd.B) @ K))
    margins = []
    for i, name in enumerate(("thrust", "roll", "pitch", "yaw")):
        others = [j for j in range(4) if j != i]
        Ai = A - B[:, others] @ K[others]
        L = control.ss(Ai, B[:, [i]], K[[i]], np.zeros((1, 1)))
        gm, pm, _wcg, wcp = control.margin(L)
        margins.append(LoopMargin(name, float(20 * np.log10(gm)) if np.isfinite(gm) and gm > 0 else math.inf,
                                  float(pm), float(wcp)))
    return ControllerDesign(gains, K, A, B, poles, zabs, tuple(margins), p.controller_rate_hz,
                            p.integration_rate_hz)


def design_controller(p: QuadrotorParams) -> ControllerDesign:
    """The controller for these parameters (computed once per parameter set)."""
    return _design_cached(p.key(), p)


# --------------------------------------------------------------------------- closed loop kernel

@njit
def fly_kernel(x0, dt, substeps, ref, gains, consts, minv, n_lo, n_hi, tan_tilt):
    """Fly len(ref) controller periods from x0; ref row k is the reference at tick k.

    A time-varying disturbance (a gust, model/quadrotor.py gust_forces_n): ref rows of
    REF_COLUMNS + 3 columns carry the force (N, ENU) acting over period k, which then replaces
    the constant wind of consts; with REF_COLUMNS columns the wind is consts' (constant).
    Returns the states after each period (len(ref), 17; columns 13..16 hold the rotor
    speeds that acted) and the number of periods with a saturated rotor or tilt command.
    """
    N = ref.shape[0]
    out = np.empty((N, 17))
    x = x0.copy()
    gusty = ref.shape[1] >= 18
    if gusty:
        consts = consts.copy()
    m, kt = consts[0], consts[1]
    jx, jy, jz, tm = consts[4], consts[5], consts[6], consts[7]
    kp, kd, kpz, kdz, kr, kw, krz, kwz = (gains[0], gains[1], gains[2], gains[3], gains[4],
                                          gains[5], gains[6], gains[7])
    g = consts[11]
    ncmd = np.empty(4)
    saturated = 0
    h = dt / substeps
    lo2, hi2 = n_lo * n_lo, n_hi * n_hi
    for k in range(N):
        qw, qx, qy, qz = x[6], x[7], x[8], x[9]
        # R (body -> world) from the quaternion
        R00 = 1 - 2 * (qy * qy + qz * qz)
        R01 = 2 * (qx * qy - qw * qz)
        R02 = 2 * (qx * qz + qw * qy)
        R10 = 2 * (qx * qy + qw * qz)
        R11 = 1 - 2 * (qx * qx + qz * qz)
        R12 = 2 * (qy * qz - qw * qx)
        R20 = 2 * (qx * qz - qw * qy)
        R21 = 2 * (qy * qz + qw * qx)
        R22 = 1 - 2 * (qx * qx + qy * qy)
        ax = ref[k, 6] - kp * (x[0] - ref[k, 0]) - kd * (x[3] - ref[k, 3])
        ay = ref[k, 7] - kp * (x[1] - ref[k, 1]) - kd * (x[4] - ref[k, 4])
        az = ref[k, 8] - kpz * (x[2] - ref[k, 2]) - kdz * (x[5] - ref[k, 5])
        tx, ty, tz = ax, ay, az + g
        sat = False
        if tz < 0.1 * g:
            tz = 0.1 * g
            sat = True
        th = math.sqrt(tx * tx + ty * ty)
        if th > tz * tan_tilt:
            s = tz * tan_tilt / th
            tx, ty = tx * s, ty * s
            sat = True
        F = m * (tx * R02 + ty * R12 + tz * R22)
        if F < 0.0:
            F = 0.0
        tn = math.sqrt(tx * tx + ty * ty + tz * tz)
        z0, z1, z2 = tx / tn, ty / tn, tz / tn
        hh = 1.0 / (1.0 + z2)
        k0, k1 = -z1, z0
        kk = k0 * k0 + k1 * k1
        D00, D01, D02 = 1.0 + hh * (k0 * k0 - kk), hh * k0 * k1, k1
        D10, D11, D12 = hh * k1 * k0, 1.0 + hh * (k1 * k1 - kk), -k0
        D20, D21, D22 = -k1, k0, 1.0 - hh * kk
        # M = R_d^T R
        M00 = D00 * R00 + D10 * R10 + D20 * R20
        M01 = D00 * R01 + D10 * R11 + D20 * R21
        M02 = D00 * R02 + D10 * R12 + D20 * R22
        M10 = D01 * R00 + D11 * R10 + D21 * R20
        M11 = D01 * R01 + D11 * R11 + D21 * R21
        M12 = D01 * R02 + D11 * R12 + D21 * R22
        M20 = D02 * R00 + D12 * R10 + D22 * R20
        M21 = D02 * R01 + D12 * R11 + D22 * R21
        M22 = D02 * R02 + D12 * R12 + D22 * R22
        eR0 = 0.5 * (M21 - M12)
        eR1 = 0.5 * (M02 - M20)
        eR2 = 0.5 * (M10 - M01)
        # R^T R_d = M^T applied to the reference rates and accelerations
        wr0, wr1, wr2 = ref[k, 9], ref[k, 10], ref[k, 11]
        ar0, ar1, ar2 = ref[k, 12], ref[k, 13], ref[k, 14]
        c0 = M00 * wr0 + M10 * wr1 + M20 * wr2
        c1 = M01 * wr0 + M11 * wr1 + M21 * wr2
        c2 = M02 * wr0 + M12 * wr1 + M22 * wr2
        f0 = M00 * ar0 + M10 * ar1 + M20 * ar2
        f1 = M01 * ar0 + M11 * ar1 + M21 * ar2
        f2 = M02 * ar0 + M12 * ar1 + M22 * ar2
        w0, w1, w2 = x[10], x[11], x[12]
        u0 = -kr * eR0 - kw * (w0 - c0) + f0
        u1 = -kr * eR1 - kw * (w1 - c1) + f1
        u2 = -krz * eR2 - kwz * (w2 - c2) + f2
        t0 = jx * u0 + (w1 * jz * w2 - w2 * jy * w1)
        t1 = jy * u1 + (w2 * jx * w0 - w0 * jz * w2)
        t2 = jz * u2 + (w0 * jy * w1 - w1 * jx * w0)
        for i in range(4):
            n2 = minv[i, 0] * F + minv[i, 1] * t0 + minv[i, 2] * t1 + minv[i, 3] * t2
            if n2 < lo2:
                if n2 < lo2 - 1e-9:
                    sat = True
                n2 = lo2
            elif n2 > hi2:
                if n2 > hi2 + 1e-9:
                    sat = True
                n2 = hi2
            ncmd[i] = math.sqrt(n2)
        if sat:
            saturated += 1
        if gusty:
            consts[8], consts[9], consts[10] = ref[k, 15], ref[k, 16], ref[k, 17]
        for _ in range(substeps):
            x = rk4_step(x, ncmd, consts, h)
        # element copies, not slice assignments: those compile numba's shape-mismatch message
        # (string building) into the kernel, about 1 s of a first use's compiling
        if tm <= 0.0:
            for i in range(4):
                x[13 + i] = ncmd[i]
        for i in range(17):
            out[k, i] = x[i]
        _ = kt
    return out, saturated


def reference_table(traj: Trajectory, ts: np.ndarray, p: QuadrotorParams) -> np.ndarray:
    """Rows (p, v, a, w_r, w_r') of the reference at the controller ticks ts."""
    ts = np.asarray(ts, dtype=float)
    d = derivatives_upto(traj, ts, 4)
    tab = flat_table(traj, ts, p, d)
    return np.concatenate([d[0], d[1], d[2], tab[:, 10:13], tab[:, 13:16]], axis=1)


def initial_state(traj: Trajectory, t0_s: float, p: QuadrotorParams) -> np.ndarray:
    """The state that is on the plan at t0: position, velocity, attitude, rates, rotors."""
    from .quadrotor import rotation_to_quat

    tab = flat_table(traj, np.array([t0_s]), p)[0]
    x = np.zeros(STATE_SIZE)
    x[0:3] = traj.position(t0_s)
    x[3:6] = traj.velocity(t0_s)
    x[6:10] = rotation_to_quat(tab[1:10].reshape(3, 3))
    x[10:13] = tab[10:13]
    sq = tab[19:23]
    x[13:17] = np.sqrt(np.clip(sq, p.n_min_rps**2, p.n_max_rps**2)) if np.all(np.isfinite(sq)) \
        else hover_speed_rps(p)
    return x


def kernel_args(p: QuadrotorParams, design: ControllerDesign | None = None,
                wind_n: np.ndarray | None = None, feedback: bool = True) -> tuple:
    """(dt, substeps, gains, consts, minv, n_lo, n_hi, tan_tilt) for fly_kernel."""
    d = design or design_controller(p)
    dt = 1.0 / p.controller_rate_hz
    sub = max(int(round(p.integration_rate_hz / p.controller_rate_hz)), 1)
    gains = d.gains if feedback else np.zeros(8)
    return (dt, sub, np.asarray(gains, dtype=float), constants(p, wind_n),
            np.linalg.inv(mixer_matrix(p)), float(p.n_min_rps), float(p.n_max_rps),
            math.tan(math.radians(p.tilt_max_deg)))


def fly(traj: Trajectory, t0_s: float, t1_s: float, p: QuadrotorParams, *, feedback: bool = True,
        wind_n: np.ndarray | None = None, x0: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, int]:
    """Fly traj from t0 to t1 (closed loop, or feed-forward alone): (tick times, states, saturated)."""
    dt, sub, gains, consts, minv, lo, hi, tt = kernel_args(p, wind_n=wind_n, feedback=feedback)
    n = int(round((t1_s - t0_s) / dt))
    ts = t0_s + dt * np.arange(n + 1)
    x = initial_state(traj, t0_s, p) if x0 is None else np.asarray(x0, dtype=float)
    states, sat = fly_kernel(x, dt, sub, reference_table(traj, ts[:-1], p), gains, consts, minv, lo, hi, tt)
    return ts, np.vstack([x[None], states]), int(sat)


# --------------------------------------------------------------------------- tracking error bound

@dataclass(frozen=True)
class TrackingBound:
    """eps = eps_disturbance + eps_residual: the bound on |p - w| the proof adds to C."""

    eps_m: float
    disturbance_m: float  # L1 (peak-to-peak) gain of the linear closed loop x disturbance bound
    l1_gain_m_per_n: float
    residual_m: float  # worst error of the nonlinear sampled loop on the escape family, no wind
    cases: int
    saturated_periods: int
    # the residual split by the acceleration the vehicle has when the escape starts (the
    # reference's acceleration steps from it to zero): zero, and each tabulated value
    residual_at_rest_m: float = 0.0
    cut_accels_mps2: tuple[float, ...] = ()
    cut_jerks_mps3: tuple[float, ...] = ()  # the largest jerk among the cut-ins up to each entry
    residual_by_cut_m: tuple[float, ...] = ()

    # the bound over a signal class (proofs/README 12, "eps as a bound"): e'' + K_d e' + K_p e = delta
    # holds exactly for the flown motion (delta = a_vehicle - a_cmd), so |e| <= outer_l1 |delta|_inf
    outer_l1_gain_s2: float = 0.0  # int ||h(t)|| dt of the outer error system (python-control)
    accel_residual_at_rest_mps2: float = 0.0  # sup |delta| flown from a state at rest (measured)
    accel_residual_by_cut_mps2: tuple[float, ...] = ()  # sup |delta| per table entry (measured)
    zoh_residual_derived_mps2: float = 0.0  # J_max dt: the held feed-forward's part, derived
    # the same flights under constant winds of norm f_bar (WIND_DIRECTIONS; proofs/README 12, "the
    # disturbance in saturated flight"): where the rotors saturate, the linear loop's disturbance
    # part under-counts the wind, so each entry takes the worst windy flight if it is larger
    family_wind_at_rest_m: float = 0.0  # worst |e| flown with wind, escapes without a cut-in
    family_wind_by_cut_m: tuple[float, ...] = ()  # per table entry
    accel_residual_wind_at_rest_mps2: float = 0.0  # sup |delta| flown with wind (wind inside delta)
    accel_residual_wind_by_cut_mps2: tuple[float, ...] = ()
    wind_increment_m: float = 0.0  # worst (windy - calm) error over the family: cf. disturbance_m
    wind_cases: int = 0  # flights under the constant winds
    gust_cases: int = 0  # flights under gusts (gusty_flights), also in the windy figures above

    def _entry(self, accel_mps2: float, jerk_mps3: float) -> int | None:
        """Index of the table entry covering (|a0|, |j0|); -1 at rest; None beyond the table."""
        a, j = max(float(accel_mps2), 0.0), max(float(jerk_mps3), 0.0)
        if a <= 1e-9 and j <= 1e-9:
            return -1
        for k, (a_k, j_k) in enumerate(zip(self.cut_accels_mps2, self.cut_jerks_mps3, strict=True)):
            if a <= a_k + 1e-9 and j <= j_k + 1e-9:
                return k
        return None

    def bound_at_state(self, accel_mps2: float, jerk_mps3: float) -> float:
        """eps as a bound: outer_l1 x the residual bound of the entry covering the state at the
        switch (beyond the table: the largest), plus the disturbance part (L1 x f_bar)."""
        k = self._entry(accel_mps2, jerk_mps3) if self.accel_residual_by_cut_mps2 else None
        res, res_w = self._pick(k, self.accel_residual_at_rest_mps2, self.accel_residual_by_cut_mps2), \
            self._pick(k, self.accel_residual_wind_at_rest_mps2, self.accel_residual_wind_by_cut_mps2)
        # the held feed-forward's residual (derived) is there from every state, not only at rest
        zoh = self.zoh_residual_derived_mps2
        # calm delta + the linear disturbance part, or the windy flights' delta (the wind is in it:
        # e'' + K_d e' + K_p e = delta holds for each windy flight too), whichever is larger
        return max(self.disturbance_m + self.outer_l1_gain_s2 * max(res, zoh),
                   self.outer_l1_gain_s2 * max(res_w, zoh))

    @staticmethod
    def _pick(k: int | None, rest: float, by_cut: tuple[float, ...]) -> float:
        """The figure of table entry k (-1: at rest; None: beyond the table, the largest)."""
        if k == -1 or not by_cut:
            return rest
        return max(by_cut) if k is None else by_cut[k]

    @property
    def bound_m(self) -> float:
        """The bound at the worst state (any acceleration and jerk at the switch)."""
        return self.bound_at_state(np.inf, np.inf)

    def eps_at_state(self, accel_mps2: float, jerk_mps3: float) -> float:
        """eps for an escape that starts while the vehicle accelerates at accel_mps2 with jerk
        jerk_mps3 (the reference's acceleration steps to zero; the jerk is the attitude still
        turning): the residual of the first table entry whose cut-ins had at least that
        acceleration and jerk, plus the disturbance part; a state beyond the table (more
        acceleration or jerk than any cut-in flown) gets the worst case eps_m."""
        if not self.cut_accels_mps2:
            return self.eps_m
        k = self._entry(accel_mps2, jerk_mps3)
        if k is None:
            return self.eps_m
        calm = self.residual_at_rest_m if k == -1 else self.residual_by_cut_m[k]
        windy = self.family_wind_at_rest_m if k == -1 else \
            (self.family_wind_by_cut_m[k] if self.family_wind_by_cut_m else 0.0)
        return max(self.disturbance_m + calm, windy)

    def bound_report(self) -> str:
        """The bound over the signal class beside the family's worst case, entry by entry."""
        rest = max(self.accel_residual_at_rest_mps2, self.zoh_residual_derived_mps2)
        rows = [f"eps as a bound = disturbance {self.disturbance_m:.4f} m + outer L1 gain "
                f"{self.outer_l1_gain_s2:.5f} s^2 x sup|delta| (delta = a_vehicle - a_cmd); at rest: "
                f"sup|delta| = max(measured {self.accel_residual_at_rest_mps2:.3f}, derived J_max dt "
                f"{self.zoh_residual_derived_mps2:.3f}) m/s^2 -> {self.bound_at_state(0.0, 0.0):.4f} m "
                f"(family {self.eps_at_state(0.0, 0.0):.4f} m)"]
        for a, j, d in zip(self.cut_accels_mps2, self.cut_jerks_mps3, self.accel_residual_by_cut_mps2,
                           strict=True):
            rows.append(f"  up to {a:5.2f} m/s^2 & {j:3.0f} m/s^3: sup|delta| {d:6.2f} m/s^2 -> bound "
                        f"{self.bound_at_state(a, j):.4f} m (family {self.eps_at_state(a, j):.4f} m)")
        if self.wind_cases:
            w = ", ".join(f"{d:.2f}" for d in self.accel_residual_wind_by_cut_mps2)
            rows.append(f"  with wind (|f| = f_bar, {self.wind_cases} flights; gusts {self.gust_cases}): "
                        f"sup|delta| at rest "
                        f"{self.accel_residual_wind_at_rest_mps2:.3f}, per entry {w} m/s^2")
        rows.append(f"worst: bound {self.bound_m:.4f} m, family {self.eps_m:.4f} m (rest entry {rest:.3f})")
        return "\n".join(rows)

    def report(self) -> str:
        cuts = ", ".join(f"{a:.2f} m/s^2 & {j:.0f} m/s^3: {r:.4f} m" for a, j, r in zip(
            self.cut_accels_mps2, self.cut_jerks_mps3, self.residual_by_cut_m, strict=True))
        return (f"eps = {self.eps_m:.4f} m = disturbance {self.disturbance_m:.4f} m (L1 gain "
                f"{self.l1_gain_m_per_n:.4f} m/N x bound) + residual {self.residual_m:.4f} m (worst of "
                f"{self.cases} escapes flown, {self.saturated_periods} saturated periods); residual by "
                f"the acceleration and jerk at the e2 switch: 0: {self.residual_at_rest_m:.4f} m, {cuts}"
                + (f"; wind in saturated flight: worst windy - calm error {self.wind_increment_m:.4f} m "
                   f"({self.wind_cases} flights at |f| = f_bar and {self.gust_cases} under gusts; the "
                   f"linear part is "
                   f"{self.disturbance_m:.4f} m), "
                   f"windy family at rest {self.family_wind_at_rest_m:.4f} m, per entry "
                   + ", ".join(f"{x:.4f}" for x in self.family_wind_by_cut_m) + " m"
                   if self.wind_cases else ""))


def l1_gain_force_to_position(p: QuadrotorParams) -> float:
    """int_0^inf ||C e^{A_cl t} B_d||_2 dt: |e_p|_inf <= this x |f|_inf for any force |f(t)| <= bound.

    From the closed-loop hover linearisation (python-control impulse responses, 3 force
    inputs to 3 position outputs; the spectral norm of the 3x3 kernel at each instant).
    Once per parameter set and process, from the per-user disk cache where it is there (every e2
    own-flight check of a run reads it; 8001 norms cost more than the run's other e2 work).
    """
    return _l1_gain_cached(p.key(), p)


@lru_cache(maxsize=32)
def _l1_gain_cached(key: tuple, p: QuadrotorParams) -> float:
    from .disk_cache import cached, float_codec, params_args

    return cached("l1_gain_force", {"params": params_args(p)}, lambda: compute_l1_gain_force_to_position(p),
                  *float_codec())


def compute_l1_gain_force_to_position(p: QuadrotorParams) -> float:
    """l1_gain_force_to_position without any cache."""
    import control

    d = design_controller(p)
    Acl = d.A - d.B @ d.K
    Bd = np.zeros((12, 3))
    Bd[3:6, :] = np.eye(3) / p.mass_kg
    C = np.zeros((3, 12))
    C[:, 0:3] = np.eye(3)
    slow = float(np.min(-np.real(d.poles)))
    T = np.linspace(0.0, 40.0 / slow, 8001)
    resp = control.impulse_response(control.ss(Acl, Bd, C, np.zeros((3, 3))), T)
    y = np.asarray(resp.outputs)  # (3 outputs, 3 inputs, len(T))
    norms = np.array([np.linalg.norm(y[:, :, k], 2) for k in range(len(T))])
    return float(np.trapezoid(norms, T))


def outer_error_l1_gain_s2(p: QuadrotorParams) -> float:
    """int_0^inf ||h(t)||_2 dt of the outer loop's error system e'' + K_d e' + K_p e = delta (3 axes,
    the position loop's LQR gains): |e|_inf <= this x |delta|_inf for any delta, from e = e' = 0.

    delta = a_vehicle - a_cmd, a_cmd = a_r - K_p e - K_d e' the position loop's (unclipped) law:
    whatever the attitude loop, the rotors, their limits and the sampling make of it, the
    position error obeys this linear equation exactly (it is the definition of delta), so
    the gain needs no linearisation; python-control impulse responses, as for the force gain.
    """
    import control

    kp, kd, kpz, kdz = (float(x) for x in design_controller(p).gains[:4])
    Kp, Kd = np.diag([kp, kp, kpz]), np.diag([kd, kd, kdz])
    A = np.block([[np.zeros((3, 3)), np.eye(3)], [-Kp, -Kd]])
    B = np.vstack([np.zeros((3, 3)), np.eye(3)])
    C = np.hstack([np.eye(3), np.zeros((3, 3))])
    slow = float(np.min(-np.real(np.linalg.eigvals(A))))
    T = np.linspace(0.0, 40.0 / slow, 8001)
    y = np.asarray(control.impulse_response(control.ss(A, B, C, np.zeros((3, 3))), T).outputs)
    norms = np.array([np.linalg.norm(y[:, :, k], 2) for k in range(len(T))])
    return float(np.trapezoid(norms, T))


def outer_error_impulse(p: QuadrotorParams, dt_s: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    return _impulse_cached(p.key(), p, dt_s)


@lru_cache(maxsize=32)
def _impulse_cached(key: tuple, p: QuadrotorParams, dt_s: float | None) -> tuple[np.ndarray, np.ndarray]:
    """(u, H) with H[k] = the per-axis impulse responses (x, y, z) of the outer loop's error system
    e'' + K_d e' + K_p e = input at u[k] (python-control; u on the controller's tick grid unless
    dt_s is given, long enough for 40 time constants of the slowest pole)."""
    import control

    kp, kd, kpz, kdz = (float(x) for x in design_controller(p).gains[:4])
    dt = 1.0 / p.controller_rate_hz if dt_s is None else float(dt_s)
    out = []
    slow = min(float(np.min(-np.real(np.roots([1.0, kd, kp])))), float(np.min(-np.real(np.roots([1.0, kdz,
                                                                                                  kpz])))))
    u = np.arange(0.0, 40.0 / slow, dt)
    for k_p, k_d in ((kp, kd), (kp, kd), (kpz, kdz)):
        A = np.array([[0.0, 1.0], [-k_p, -k_d]])
        sys = control.ss(A, np.array([[0.0], [1.0]]), np.array([[1.0, 0.0]]), np.zeros((1, 1)))
        out.append(np.asarray(control.impulse_response(sys, u).outputs).reshape(-1))
    return u, np.stack(out, axis=1)


def step_response_bound_s(p: QuadrotorParams) -> float:
    return _step_bound_cached(p.key(), p)


@lru_cache(maxsize=32)
def _step_bound_cached(key: tuple, p: QuadrotorParams) -> float:
    """step_response_bound_s from the per-user disk cache (python-control imported only on a miss)."""
    from .disk_cache import cached, float_codec, params_args

    return cached("step_response_bound", {"params": params_args(p)}, lambda: compute_step_response_bound_s(p),
                  *float_codec())


def compute_step_response_bound_s(p: QuadrotorParams) -> float:
    """sup_tau [ ||H(tau)|| + int_0^tau ||H'(u)|| du ]: the position error of the ideal outer loop
    (the vehicle realises its command, delta = 0) that flies a reference whose velocity, steps
    included, stays in the ball |v_r| <= 1 m/s, is at most this x 1 m/s (proofs/README 12, eps_L):
    e(t) = -int H(t - s) dv_r(s) = -H(t - t0) v_r(t0) - int H'(t - s) v_r(s) ds by parts (H(0) = 0).
    For an overdamped loop H >= 0 rises to its peak h* and decays, so this is 2 h*."""
    u, H = outer_error_impulse(p, 1e-4)
    norm = np.max(np.abs(H), axis=1)
    dnorm = np.max(np.abs(np.diff(H, axis=0)), axis=1)
    return float(np.max(norm[1:] + np.cumsum(dnorm)))


def residual_convolution_m(p: QuadrotorParams, delta_mps2: np.ndarray) -> float:
    """sup_t int_0^t ||H(t - s)|| |delta(s)| ds for |delta| sampled at the controller ticks: a bound on
    the part of the position error that the unrealised acceleration delta causes (from e = e' = 0)."""
    u, H = outer_error_impulse(p)
    h = np.max(np.abs(H), axis=1)
    conv = np.convolve(np.asarray(delta_mps2, dtype=float), h)[: len(delta_mps2)] * (u[1] - u[0])
    return float(np.max(conv)) if len(conv) else 0.0


def accel_residual(traj: Trajectory, ts: np.ndarray, X: np.ndarray, p: QuadrotorParams,
                   wind_n: np.ndarray | None = None) -> np.ndarray:
    """|delta| at the controller ticks of a flight (fly's ts, X): delta = a_vehicle - a_r + K_p e
    + K_d e', the acceleration the vehicle fails to realise of the position loop's command.
    At each tick both sides of the rotor switch (the thrust of the period before and after,
    at the attitude of the tick) are taken, the larger counted."""
    return _residual_of(derivatives_upto(traj, ts, 2), X, p, wind_n)


def _residual_of(d: list[np.ndarray], X: np.ndarray, p: QuadrotorParams,
                 wind_n: np.ndarray | None = None) -> np.ndarray:
    """accel_residual from the reference's (p, v, a) at the ticks, d (computed once per plan)."""
    from .vehicle import _accelerations

    gains = design_controller(p).gains
    Kp = np.array([gains[0], gains[0], gains[2]])
    Kd = np.array([gains[1], gains[1], gains[3]])
    wind = np.zeros(3) if wind_n is None else np.asarray(wind_n, dtype=float)
    # a gust: one force per controller period (len(X) - 1 rows), the period before a tick acting
    # on its "before" side, the period after it on its "after" side
    w_before, w_after = (np.vstack([wind[:1], wind]), wind) if wind.ndim == 2 else (wind, wind)
    fb = Kp * (X[:, 0:3] - d[0]) + Kd * (X[:, 3:6] - d[1]) - d[2]
    before = _accelerations(p, X, w_before) + fb
    after_x = X[:-1].copy()
    after_x[:, 13:17] = X[1:, 13:17]
    after = _accelerations(p, after_x, w_after) + fb[:-1]
    out = np.linalg.norm(before, axis=1)
    out[:-1] = np.maximum(out[:-1], np.linalg.norm(after, axis=1))
    return out


def escape_family(v_max_mps: float, a_max_mps2: float, height_m: float = 1.0,
                  t0_s: float = 0.3, cut_fractions: tuple[float, ...] = (1.0,)) -> list[Trajectory]:
    """The planner's most demanding plans: the e2 escape (a full C^4 velocity ramp at a_max)
    from -v_max, from rest and from a 90 deg turn, along an axis and a diagonal; and the
    escape cut in while the previous plan accelerates at f * a_max (f in cut_fractions): the
    Flee starts with zero acceleration, so the reference's acceleration steps by f * a_max
    at the switch (escape_cases says where the cuts are)."""
    return [tr for tr, _ in escape_cases(v_max_mps, a_max_mps2, height_m, t0_s, cut_fractions)]


def escape_cases(v_max_mps: float, a_max_mps2: float, height_m: float = 1.0, t0_s: float = 0.3,
                 cut_fractions: tuple[float, ...] = (1.0,)) -> list[tuple[Trajectory, float]]:
    """(plan, f): the escape family with the acceleration fraction f of each cut-in (0: none).

    For each f the cut is at the middle of an earlier ramp scaled to peak f * a_max (zero
    jerk), and, for f < 1, on a full earlier ramp where its acceleration rises through, and
    falls through, f * a_max: for a given acceleration that is the largest jerk (body rate)
    a ramp of the planner has there, and the jerk matters too (a cut while the attitude is
    still turning is tracked worse than one at the same acceleration and rest)."""
    from scipy.optimize import brentq

    from .planner import flee_ramp_time_s
    from .trajectory import SMOOTHSTEP_MAX_D1, Flee, Piecewise, smoothstep

    ramp = flee_ramp_time_s(v_max_mps, a_max_mps2)
    out: list[tuple[Trajectory, float]] = []
    p0 = np.array([0.0, 0.0, height_m])
    for ang in (0.0, math.pi / 4):
        d = np.array([math.cos(ang), math.sin(ang), 0.0])
        side = np.array([-d[1], d[0], 0.0])
        for v0 in (-v_max_mps * d, np.zeros(3), v_max_mps * side):
            out.append((Flee(p0, v0, v_max_mps * d, t0_s, ramp), 0.0))
        for f in cut_fractions:
            cuts = [(f, 0.5)]  # (size of the earlier ramp, phase of the cut in it)
            if f < 1.0:
                rise = float(brentq(lambda x, f=f: float(smoothstep(np.array(x), 1)) / SMOOTHSTEP_MAX_D1 - f,
                                    0.0, 0.5))
                cuts += [(1.0, rise), (1.0, 1.0 - rise)]
            for size, phase in cuts:
                pre = Flee(p0, -size * v_max_mps * side, size * v_max_mps * side, t0_s - phase * ramp, ramp)
                cut = Piecewise(pre, -1.0)
                cut.append(t0_s, Flee(pre.position(t0_s), pre.velocity(t0_s), v_max_mps * d, t0_s, ramp))
                out.append((cut, f))
    return out


# The initial accelerations (fractions of a_max) at which the escape's tracking error is
# tabulated: the e2 certificate uses the entry at or above the vehicle's acceleration. The
# two small entries (1/256, 1/64) are for a vehicle in cruise: its measured acceleration is
# never exactly zero (paper-1-quad's e2: 2e-5 m/s^2), and without them such a state fell to
# the 1/16 entry (bound 0.164 m instead of 0.025 m).
CUT_FRACTIONS = (1.0 / 256.0, 1.0 / 64.0, 0.0625, 0.125, 0.25, 0.5, 0.75, 1.0)


# constant wind forces of norm f_bar the family is also flown with (the six axes, the eight
# diagonals): in saturated flight the wind's effect is not the linear loop's (proofs/README 12)
WIND_DIRECTIONS = tuple(np.array(v, dtype=float) / np.linalg.norm(v) for v in (
    (1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1),
    *((sx, sy, sz) for sx in (1, -1) for sy in (1, -1) for sz in (1, -1))))


def wind_forces_n(p: QuadrotorParams) -> list[np.ndarray]:
    """The constant winds (N, ENU) the windy flights use: f_bar along each of WIND_DIRECTIONS."""
    if p.disturbance_bound_n <= 0.0:
        return []
    return [p.disturbance_bound_n * d for d in WIND_DIRECTIONS]


# gusts the family is also flown with (proofs/README 12, "gusts"): in saturated flight a wind that
# varies in time does worse than any constant one (session 9: up to 0.51 m where the constant winds'
# worst was 0.415 m), so each flight also meets GUST_TIME_CONSTANTS_S random gusts (gust_forces_n,
# clipped to f_bar) and GUST_ALIGNED_PASSES gusts that push along the error of the flight before
GUST_TIME_CONSTANTS_S = (0.05, 0.3, 1.0)
GUST_ALIGNED_PASSES = 2


def gust_set_n(p: QuadrotorParams, ts_s: np.ndarray, seed: int) -> list[np.ndarray]:
    """The random gusts (one force per controller period at ts_s, |f| <= f_bar) of one flight.

    The e2 own-flight checks of one event fly every candidate escape over the same ticks with the
    same seed, so the last few sets are kept (read-only arrays: nobody can change a kept set)."""
    from .quadrotor import gust_forces_n

    if p.disturbance_bound_n <= 0.0:
        return []
    ts = np.asarray(ts_s, dtype=float)
    key = (p.key(), int(seed), ts.shape, ts.tobytes())
    hit = _GUST_SETS.get(key)
    if hit is None:
        hit = [gust_forces_n(ts, p.disturbance_bound_n, seed * 31 + k, tc)
               for k, tc in enumerate(GUST_TIME_CONSTANTS_S)]
        for a in hit:
            a.flags.writeable = False
        if len(_GUST_SETS) >= _GUST_SETS_KEPT:
            _GUST_SETS.pop(next(iter(_GUST_SETS)))
        _GUST_SETS[key] = hit
    return list(hit)


_GUST_SETS: dict[tuple, list[np.ndarray]] = {}
_GUST_SETS_KEPT = 8  # a run's event checks one tick grid at a time; a sweep worker runs one spec at a time


def error_aligned_gust_n(p: QuadrotorParams, error_m: np.ndarray) -> np.ndarray:
    """f_bar along the position error at each tick (rows = periods): a gust that pushes the vehicle
    further from its reference wherever it already is off (an adversary that knows the flight)."""
    e = np.asarray(error_m, dtype=float)
    n = np.linalg.norm(e, axis=1, keepdims=True)
    return np.where(n > 1e-9, p.disturbance_bound_n * e / np.maximum(n, 1e-12), 0.0)


def gusty_flights(p: QuadrotorParams, fly_with, ts_s: np.ndarray, calm_error_m: np.ndarray,
                  seed: int) -> list:
    """fly_with(W) for each gust of the set: the random ones, then GUST_ALIGNED_PASSES passes of the
    error-aligned one, each aligned with the error of the flight before (the calm one first).
    fly_with returns (anything, error per tick); the list holds what it returned."""
    out = [fly_with(W) for W in gust_set_n(p, ts_s, seed)]
    if p.disturbance_bound_n <= 0.0:
        return out
    e = calm_error_m
    for _ in range(GUST_ALIGNED_PASSES):
        r = fly_with(error_aligned_gust_n(p, e[: len(ts_s)]))
        out.append(r)
        e = r[1]
    return out


@lru_cache(maxsize=64)
def _bound_cached(key: tuple, p: QuadrotorParams, v_max: float, a_max: float) -> TrackingBound:
    """The bound from the per-user disk cache (model/disk_cache.py: keyed by every parameter, the
    limits, the model's source and the libraries' versions), computed and stored on a miss."""
    from .disk_cache import cached, dataclass_codec, params_args

    encode, decode = dataclass_codec(TrackingBound)
    return cached("tracking_bound", {"params": params_args(p), "v_max_mps": v_max, "a_max_mps2": a_max},
                  lambda: compute_tracking_bound(p, v_max, a_max), encode, decode)


def compute_tracking_bound(p: QuadrotorParams, v_max: float, a_max: float) -> TrackingBound:
    """tracking_error_bound without any cache: the escape family flown calm and under each wind."""
    gain = l1_gain_force_to_position(p)
    cases = escape_cases(v_max, a_max, cut_fractions=CUT_FRACTIONS)
    errs, resid, sat = [], [], 0
    errs_w, resid_w = [], []
    winds = wind_forces_n(p)
    jmax = 0.0
    for tr, _ in cases:
        t1 = 0.3 + 2 * v_max * 2.4609375 / a_max + 1.5
        ts, X, s = fly(tr, 0.0, t1, p, wind_n=np.zeros(3))
        ref_p = tr.position(ts)
        errs.append(float(np.max(np.linalg.norm(X[:, :3] - ref_p, axis=1))))
        resid.append(float(np.max(accel_residual(tr, ts, X, p))))
        jmax = max(jmax, float(np.max(np.linalg.norm(tr.derivative(ts, 3), axis=1))))
        sat += s
        e_w, r_w = 0.0, 0.0
        if winds:  # the same flight as fly(tr, 0, t1, p, wind_n=f), its reference tabulated once
            table, d = reference_table(tr, ts[:-1], p), derivatives_upto(tr, ts, 2)
        for f in winds:
            dt, sub, gains, consts, minv, lo, hi, tt = kernel_args(p, wind_n=f)
            states, _ = fly_kernel(X[0], dt, sub, table, gains, consts, minv, lo, hi, tt)
            Xw = np.vstack([X[0][None], states])
            e_w = max(e_w, float(np.max(np.linalg.norm(Xw[:, :3] - ref_p, axis=1))))
            r_w = max(r_w, float(np.max(_residual_of(d, Xw, p, f))))
        if winds:  # the gusts (time-varying, |f| <= f_bar): the wind column of the kernel
            args0 = kernel_args(p, wind_n=np.zeros(3))

            def fly_with(W, table=table, d=d, ref_p=ref_p, x0=X[0], args0=args0):
                dt, sub, gains, consts, minv, lo, hi, tt = args0
                states, _ = fly_kernel(x0, dt, sub, np.hstack([table, W]), gains, consts, minv, lo, hi, tt)
                Xg = np.vstack([x0[None], states])
                e = Xg[:, :3] - ref_p
                return (float(np.max(np.linalg.norm(e, axis=1))), e,
                        float(np.max(_residual_of(d, Xg, p, W))))

            for e_g, _, r_g in gusty_flights(p, fly_with, ts[:-1], X[:, :3] - ref_p, len(errs)):
                e_w, r_w = max(e_w, e_g), max(r_w, r_g)
        errs_w.append(e_w)
        resid_w.append(r_w)
    fracs = [f for _, f in cases]
    # the jerk the previous plan had at each cut (0 for the escapes without one)
    jerks = [float(np.linalg.norm(tr.derivative(0.3 - 1e-9, 3))) if f > 0.0 else 0.0 for tr, f in cases]
    rest_idx = [i for i, f in enumerate(fracs) if f == 0.0]
    # the cases of each entry: the worst cut-in at or below f (and the jerks it covers), and the
    # escapes without a cut-in
    below = [rest_idx + [i for i, g in enumerate(fracs) if 0.0 < g <= f + 1e-12] for f in CUT_FRACTIONS]

    def entry(values: list[float]) -> tuple[float, tuple[float, ...]]:
        return max(values[i] for i in rest_idx), tuple(max(values[i] for i in idx) for idx in below)

    smooth, by_cut = entry(errs)
    jerk_cut = tuple(max(jerks[i] for i in idx) for idx in below)
    dist = gain * p.disturbance_bound_n
    smooth_d, d_cut = entry(resid)
    wind_rest, wind_cut = entry(errs_w)
    dw_rest, dw_cut = entry(resid_w)
    inc = max((w - c for w, c in zip(errs_w, errs, strict=True)), default=0.0) if winds else 0.0
    return TrackingBound(max(dist + max(errs), max(errs_w)), dist, gain, max(errs), len(cases), sat,
                         smooth, tuple(f * a_max for f in CUT_FRACTIONS), jerk_cut, by_cut,
                         outer_error_l1_gain_s2(p), smooth_d, d_cut, jmax / p.controller_rate_hz,
                         wind_rest, wind_cut if winds else (), dw_rest, dw_cut if winds else (), inc,
                         len(cases) * len(winds),
                         len(cases) * (len(GUST_TIME_CONSTANTS_S) + GUST_ALIGNED_PASSES) if winds else 0)


def cut_in_premise(v_max_mps: float, a_max_mps2: float, p: QuadrotorParams) -> str:
    """The sample the follower's eps after a cut-in (an e2 switch mid-manoeuvre) rests on, counted
    from escape_cases itself: the tables' per-entry residuals and errors are measured on these
    flights, not derived (proofs/README 12, "the follower's eps after a cut-in")."""
    from fractions import Fraction

    cases = escape_cases(v_max_mps, a_max_mps2, cut_fractions=CUT_FRACTIONS)
    cuts = sum(1 for _, f in cases if f > 0.0)
    gusts = len(GUST_TIME_CONSTANTS_S) + GUST_ALIGNED_PASSES if p.disturbance_bound_n > 0.0 else 0
    winds = len(wind_forces_n(p))
    levels = ", ".join(str(Fraction(f).limit_denominator(1024)) for f in CUT_FRACTIONS)
    return (f"the follower's eps after a cut-in (a plan switch mid-manoeuvre) is measured, not derived: "
            f"{cuts} switches of {len(cases)} escapes (2 escape directions, an axis and a diagonal; "
            f"3 escapes without a switch each; the previous plan a C^4 velocity reversal across the "
            f"escape direction, cut at {len(CUT_FRACTIONS)} acceleration levels ({levels}) x a_max = "
            f"{a_max_mps2:g} m/s^2, at mid-ramp and, below a_max, where its acceleration rises and "
            f"falls through that level), each flown calm, under {winds} constant winds and {gusts} "
            f"gusts of norm <= f_bar ({len(cases) * (1 + winds + gusts)} flights); random unseen "
            f"cut-ins and gusts are checked against it by hypothesis (tests/test_quadrotor.py)")


def tracking_error_bound(p: QuadrotorParams, v_max_mps: float, a_max_mps2: float) -> TrackingBound:
    """eps for plans within (v_max, a_max): computed from the model and the controller.

    Disturbance part: the L1 gain from a force to the position error of the linear closed
    loop times the spec's disturbance bound (a bound, for the linearised loop). Residual
    part: the largest error of the nonlinear, sampled closed loop flying the escape
    family without disturbance (ZOH at the controller rate, saturation, the cascade's
    nonlinearity): a worst case over the plans the planner makes at a_max, not a bound
    over all signals; it is small (sub-millimetre for the defaults) next to the first.
    In saturated flight the linear part under-counts the wind (up to 14x for the defaults), so the
    family is flown again under constant winds of norm f_bar (WIND_DIRECTIONS) and every entry is
    the larger of calm + linear part and the windy flights' figure (proofs/README 12).
    """
    return _bound_cached((p.key(), v_max_mps, a_max_mps2), p, float(v_max_mps), float(a_max_mps2))
