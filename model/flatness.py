"""Differential flatness of the quadrotor: a planned curve -> thrust, attitude, rates, rotors.

Flat outputs: position p(t) (ENU) and the heading, fixed here by "no torsion": the
attitude is the shortest rotation from e_z to the thrust direction (`tilt_rotation`),
so a straight manoeuvre needs no yaw torque (the rotors' yaw authority k_D/k_T =
2.5 cm is 9x smaller than the arm; a constant-yaw attitude made diagonal escapes need
n > 140 rev/s). From the acceleration a, jerk j and snap s of the plan:
  specific thrust t = a + g e_z, F = m |t|, z_b = t / |t|, R = tilt_rotation(z_b);
  body rates [w]_x = R^T R' (R' from j), angular accelerations from
  d/dt(R^T R') = R'^T R' + R^T R'' (needs s), torques tau = J w' + w x J w, and the
  rotor speeds n_i = sqrt(M^-1 [F, tau]) (the mixer of model/quadrotor.py). Used as the
  controller's feed-forward and to check every plan.

A plan is feasible when along it n_lo <= n_i <= n_hi and |roll|, |pitch| <= tilt_max.
A rotor speed that would need n_i^2 < 0 is reported as -sqrt(-n_i^2) (so "min n < 0"
reads as "needs negative thrust").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._jit import njit
from .quadrotor import QuadrotorParams, mixer_matrix
from .trajectory import Trajectory
from .trajectory_jet import jet

__all__ = ["FlatState", "flat_state", "flat_state_of", "FeasibilityReport", "plan_feasible",
           "FEASIBILITY_DT_S", "flat_table", "flat_kernel", "tilt_rotation", "FLAT_COLUMNS",
           "flat_matrix_form", "derivatives_upto", "plan_feasible_reference", "plan_feasible_numpy"]

FEASIBILITY_DT_S = 0.02
# flat_kernel's output columns: F, R (9, row-major), w (3), w' (3), tau (3), n^2 (4)
FLAT_COLUMNS = 23


@njit
def _skew(k0, k1, k2):
    return np.array([[0.0, -k2, k1], [k2, 0.0, -k0], [-k1, k0, 0.0]])


@njit
def _unit3(u0, u1, u2, d0, d1, d2, e0, e1, e2):
    """u/|u| and its first two time derivatives (u = n u_hat differentiated twice)."""
    n = np.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
    h0, h1, h2 = u0 / n, u1 / n, u2 / n
    nd = h0 * d0 + h1 * d1 + h2 * d2
    dh0, dh1, dh2 = (d0 - h0 * nd) / n, (d1 - h1 * nd) / n, (d2 - h2 * nd) / n
    ndd = (d0 * d0 + d1 * d1 + d2 * d2 + u0 * e0 + u1 * e1 + u2 * e2 - nd * nd) / n
    ddh0 = (e0 - h0 * ndd - 2.0 * dh0 * nd) / n
    ddh1 = (e1 - h1 * ndd - 2.0 * dh1 * nd) / n
    ddh2 = (e2 - h2 * ndd - 2.0 * dh2 * nd) / n
    return h0, h1, h2, dh0, dh1, dh2, ddh0, ddh1, ddh2, n


@njit
def tilt_rotation(z0, z1, z2):
    """The shortest rotation taking e_z to the unit vector z (no torsion about the thrust).

    R = I + K + K^2 / (1 + c), K = [e_z x z]_x, c = z . e_z. A motion in one vertical
    plane then rotates the body about one fixed horizontal axis (no yaw rate); singular
    only for z = -e_z (upside down), far outside the 60 deg tilt limit.
    """
    K = _skew(-z1, z0, 0.0)
    return np.eye(3) + K + (K @ K) / (1.0 + z2)


@njit
def _no_attitude(out, i):
    """Row i has no attitude (zero or inverted thrust): NaN, which plan_feasible refuses."""
    for k in range(out.shape[1]):
        out[i, k] = np.nan


@njit
def flat_kernel(acc, jerk, snap, inertia, mass, minv):
    """The flatness map, one sample at a time on plain floats (numba: well under 1 us a sample).

    For the torsion-free attitude the world angular velocity is w_W = z x z' + lam z with
    lam = -(z x z')_z / (1 + z_z) (the body z rate is then zero), and w_W' follows by one
    more derivative; body rates w = R^T w_W, w' = R^T w_W' (R^T' w_W = 0). The matrix
    form R^T R' agrees to round-off (tests/test_quadrotor_flatness.py).
    """
    N = acc.shape[0]
    out = np.empty((N, 23))
    jx, jy, jz = inertia[0], inertia[1], inertia[2]
    for i in range(N):
        f0, f1, f2 = acc[i, 0], acc[i, 1], acc[i, 2] + 9.81
        if f0 * f0 + f1 * f1 + f2 * f2 == 0.0:
            _no_attitude(out, i)  # free fall: no thrust direction
            continue
        z0, z1, z2, d0, d1, d2, e0, e1, e2, c = _unit3(
            f0, f1, f2, jerk[i, 0], jerk[i, 1], jerk[i, 2], snap[i, 0], snap[i, 1], snap[i, 2])
        if 1.0 + z2 == 0.0:
            _no_attitude(out, i)  # thrust straight down (to rounding): the attitude is singular
            continue
        u0, u1, u2 = z1 * d2 - z2 * d1, z2 * d0 - z0 * d2, z0 * d1 - z1 * d0  # z x z'
        v0, v1, v2 = z1 * e2 - z2 * e1, z2 * e0 - z0 * e2, z0 * e1 - z1 * e0  # z x z''
        den = 1.0 + z2
        lam = -u2 / den
        lamd = -v2 / den + u2 * d2 / (den * den)
        ww0, ww1, ww2 = u0 + lam * z0, u1 + lam * z1, u2 + lam * z2
        wd0, wd1, wd2 = v0 + lamd * z0 + lam * d0, v1 + lamd * z1 + lam * d1, v2 + lamd * z2 + lam * d2
        # R = I + K + h (k k^T - |k|^2 I), k = e_z x z = (-z1, z0, 0)
        k0, k1 = -z1, z0
        h = 1.0 / den
        kk = k0 * k0 + k1 * k1
        r00, r01, r02 = 1.0 + h * (k0 * k0 - kk), h * k0 * k1, k1
        r10, r11, r12 = h * k1 * k0, 1.0 + h * (k1 * k1 - kk), -k0
        r20, r21, r22 = -k1, k0, 1.0 - h * kk
        w0 = r00 * ww0 + r10 * ww1 + r20 * ww2
        w1 = r01 * ww0 + r11 * ww1 + r21 * ww2
        w2 = r02 * ww0 + r12 * ww1 + r22 * ww2
        a0 = r00 * wd0 + r10 * wd1 + r20 * wd2
        a1 = r01 * wd0 + r11 * wd1 + r21 * wd2
        a2 = r02 * wd0 + r12 * wd1 + r22 * wd2
        t0 = jx * a0 + (w1 * jz * w2 - w2 * jy * w1)
        t1 = jy * a1 + (w2 * jx * w0 - w0 * jz * w2)
        t2 = jz * a2 + (w0 * jy * w1 - w1 * jx * w0)
        F = mass * c
        out[i, 0] = F
        out[i, 1], out[i, 2], out[i, 3] = r00, r01, r02
        out[i, 4], out[i, 5], out[i, 6] = r10, r11, r12
        out[i, 7], out[i, 8], out[i, 9] = r20, r21, r22
        out[i, 10], out[i, 11], out[i, 12] = w0, w1, w2
        out[i, 13], out[i, 14], out[i, 15] = a0, a1, a2
        out[i, 16], out[i, 17], out[i, 18] = t0, t1, t2
        for k in range(4):
            out[i, 19 + k] = minv[k, 0] * F + minv[k, 1] * t0 + minv[k, 2] * t1 + minv[k, 3] * t2
    return out


def flat_matrix_form(acc: np.ndarray, jerk: np.ndarray, snap: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Body rates and accelerations from R^T R' and its derivative (R' by the product rule):
    an independent derivation the kernel is tested against. Returns (w, w'), each (N, 3)."""
    ws, wds = [], []
    for a, j, s in zip(np.atleast_2d(acc), np.atleast_2d(jerk), np.atleast_2d(snap), strict=True):
        z0, z1, z2, d0, d1, d2, e0, e1, e2, _c = _unit3(a[0], a[1], a[2] + 9.81, j[0], j[1], j[2],
                                                        s[0], s[1], s[2])
        K, Kd, Kdd = _skew(-z1, z0, 0.0), _skew(-d1, d0, 0.0), _skew(-e1, e0, 0.0)
        h = 1.0 / (1.0 + z2)
        hd = -d2 * h * h
        hdd = -e2 * h * h + 2.0 * d2 * d2 * h**3
        KK, S1 = K @ K, Kd @ K + K @ Kd
        R = np.eye(3) + K + KK * h
        Rd = Kd + S1 * h + KK * hd
        Rdd = Kdd + (Kdd @ K + 2.0 * (Kd @ Kd) + K @ Kdd) * h + 2.0 * S1 * hd + KK * hdd
        W, Wd = R.T @ Rd, Rd.T @ Rd + R.T @ Rdd
        ws.append([W[2, 1], W[0, 2], W[1, 0]])
        wds.append([Wd[2, 1], Wd[0, 2], Wd[1, 0]])
    return np.array(ws), np.array(wds)


def _args(params: QuadrotorParams) -> tuple:
    """(inertia, mass, inverse mixer) for flat_kernel, computed once per parameter set."""
    key = params.key()
    args = _ARGS_CACHE.get(key)
    if args is None:
        args = (np.asarray(params.inertia_kgm2, dtype=float), float(params.mass_kg),
                np.linalg.inv(mixer_matrix(params)))
        for a in args[::2]:
            a.setflags(write=False)
        _ARGS_CACHE[key] = args
    return args


_ARGS_CACHE: dict[tuple, tuple] = {}


def derivatives_upto(traj: Trajectory, ts: np.ndarray, kmax: int = 4) -> list[np.ndarray]:
    """[p, p', .., p^(kmax)] at ts in one pass: the same numbers as traj.derivative(ts, k) for
    each k, but each part of a composed plan is evaluated once for all orders instead of once
    per order (model/trajectory_jet.py)."""
    return jet(traj, ts, kmax)


def flat_table(traj: Trajectory, ts: np.ndarray, params: QuadrotorParams,
               derivs: list[np.ndarray] | None = None) -> np.ndarray:
    """flat_kernel on a trajectory's samples: (len(ts), FLAT_COLUMNS)."""
    d = derivs if derivs is not None else derivatives_upto(traj, ts, 4)
    return flat_kernel(d[2], d[3], d[4], *_args(params))


@dataclass(frozen=True)
class FlatState:
    thrust_n: np.ndarray  # (N,)
    rotation: np.ndarray  # (N, 3, 3) body -> world
    omega_radps: np.ndarray  # (N, 3) body rates
    omega_dot_radps2: np.ndarray  # (N, 3)
    torque_nm: np.ndarray  # (N, 3)
    rotor_sq: np.ndarray  # (N, 4) n_i^2 (may be < 0 where the plan is infeasible)

    @property
    def rotor_rps(self) -> np.ndarray:
        return np.sign(self.rotor_sq) * np.sqrt(np.abs(self.rotor_sq))

    @property
    def roll_pitch_deg(self) -> np.ndarray:
        return _roll_pitch_deg(self.rotation.reshape(-1, 9))


def _roll_pitch_deg(R9: np.ndarray) -> np.ndarray:
    """ZYX roll = atan2(R32, R33), pitch = -asin(R31) from row-major rotations."""
    roll = np.arctan2(R9[:, 7], R9[:, 8])
    pitch = -np.arcsin(np.clip(R9[:, 6], -1.0, 1.0))
    return np.degrees(np.stack([roll, pitch], axis=1))


def flat_state(acc: np.ndarray, jerk: np.ndarray, snap: np.ndarray, params: QuadrotorParams) -> FlatState:
    """The inputs and attitude that make the model fly p with p'' = acc, p''' = jerk, p'''' = snap."""
    acc, jerk, snap = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (acc, jerk, snap))
    tab = flat_kernel(acc, jerk, snap, *_args(params))
    return FlatState(tab[:, 0], tab[:, 1:10].reshape(-1, 3, 3), tab[:, 10:13], tab[:, 13:16],
                     tab[:, 16:19], tab[:, 19:23])


def flat_state_of(traj: Trajectory, ts: np.ndarray, params: QuadrotorParams) -> FlatState:
    ts = np.asarray(ts, dtype=float)
    return flat_state(traj.derivative(ts, 2), traj.derivative(ts, 3), traj.derivative(ts, 4), params)


@dataclass(frozen=True)
class FeasibilityReport:
    feasible: bool
    n_peak_rps: float
    n_min_rps: float
    tilt_peak_deg: float  # max(|roll|, |pitch|)
    t_worst_s: float  # where the worst limit is closest / most exceeded
    reason: str

    def as_dict(self) -> dict:
        return {"feasible": self.feasible, "n_peak_rps": self.n_peak_rps, "n_min_rps": self.n_min_rps,
                "tilt_peak_deg": self.tilt_peak_deg, "t_worst_s": self.t_worst_s, "reason": self.reason}


def _limits_from_table(tab: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Signed rotor speeds (N, 4) and max(|roll|, |pitch|) (N,) from flat_kernel rows."""
    sq = tab[:, 19:23]
    return np.sign(sq) * np.sqrt(np.abs(sq)), np.abs(_roll_pitch_deg(tab[:, 1:10])).max(axis=1)


def _limits_at(traj: Trajectory, ts: np.ndarray, params: QuadrotorParams) -> tuple[np.ndarray, np.ndarray]:
    """Signed rotor speeds and peak tilt along traj at ts: the plan's jet in one pass."""
    d = jet(traj, ts, 4)
    return _limits_from_table(flat_kernel(d[2], d[3], d[4], *_args(params)))


def _limits_at_reference(traj: Trajectory, ts: np.ndarray,
                         params: QuadrotorParams) -> tuple[np.ndarray, np.ndarray]:
    """The same from traj.derivative one order at a time (the definition _limits_at must equal)."""
    args = (np.asarray(params.inertia_kgm2, dtype=float), float(params.mass_kg),
            np.linalg.inv(mixer_matrix(params)))
    tab = flat_kernel(traj.derivative(ts, 2), traj.derivative(ts, 3), traj.derivative(ts, 4), *args)
    return _limits_from_table(tab)


def plan_feasible_reference(traj: Trajectory, t0_s: float, t1_s: float, params: QuadrotorParams,
                            dt_s: float = FEASIBILITY_DT_S) -> FeasibilityReport:
    """plan_feasible evaluated the slow, obvious way (per-order derivatives): what the fast
    check is tested against (tests/test_flatness_fast.py)."""
    return _feasibility(_limits_at_reference, traj, t0_s, t1_s, params, dt_s)


def plan_feasible(traj: Trajectory, t0_s: float, t1_s: float, params: QuadrotorParams,
                  dt_s: float = FEASIBILITY_DT_S) -> FeasibilityReport:
    """Rotor-speed and roll/pitch limits along traj on [t0, t1] (grid dt_s, ends included).

    The extremes found on the grid are refined on a 10x finer grid around them, so the
    peaks of these smooth (C^4 polynomial) plans are found to well under 0.1 %
    (tests/test_quadrotor.py compares with a 1 ms grid). Cost: two evaluations of the
    plan's jet (grid, refinement) and of the compiled flatness map; the same report as
    plan_feasible_reference, bit for bit.
    """
    return _feasibility_rows(traj, t0_s, t1_s, params, dt_s)


def plan_feasible_numpy(traj: Trajectory, t0_s: float, t1_s: float, params: QuadrotorParams,
                        dt_s: float = FEASIBILITY_DT_S) -> FeasibilityReport:
    """plan_feasible before its reductions were taken per sample (session 8): the jet, and the
    whole (N, 4) signed rotor-speed table reduced; kept for the side-by-side benchmark and the
    bit-identity test (tests/test_flatness_fast.py)."""
    return _feasibility(_limits_at, traj, t0_s, t1_s, params, dt_s)


def _signed_sqrt(x: np.ndarray) -> np.ndarray:
    return np.sign(x) * np.sqrt(np.abs(x))


def _row_limits(traj: Trajectory, ts: np.ndarray, params: QuadrotorParams) -> tuple[np.ndarray, ...]:
    """(fastest rotor, slowest rotor, tilt) per sample of traj at ts, signed rev/s and degrees.

    The same numbers as _limits_at's rows reduced: n -> sign(n) sqrt|n| is monotone and each
    step is correctly rounded (sqrt, a sign), so the largest (smallest) signed speed of a row
    is the signed speed of its largest (smallest) n^2, bit for bit; NaN propagates through
    both. Half the square roots and no (N, 4) table. The tilt is _roll_pitch_deg on the
    same strided view of the flatness table as before (numpy's SIMD arctan2/arcsin differ from
    libm's in the last bit, so the tilt is not compiled; and the layout is kept in case a numpy
    build picks its loop by it)."""
    d = jet(traj, ts, 4)
    tab = flat_kernel(d[2], d[3], d[4], *_args(params))
    # the row's largest and smallest n^2 by pairwise maximum / minimum of the four columns: the
    # same elements as sq.max(axis=1) / sq.min(axis=1) (a NaN propagates through both), without
    # numpy's slow reduction over a 4-wide inner axis
    c = [tab[:, 19 + i] for i in range(4)]
    top = np.maximum(np.maximum(c[0], c[1]), np.maximum(c[2], c[3]))
    bottom = np.minimum(np.minimum(c[0], c[1]), np.minimum(c[2], c[3]))
    return _signed_sqrt(top), _signed_sqrt(bottom), _tilt_deg(tab[:, 1:10])


def _tilt_deg(R9: np.ndarray) -> np.ndarray:
    """max(|roll|, |pitch|) in degrees per row: |_roll_pitch_deg(R9)|.max(axis=1) bit for bit, with
    the same arctan2 / arcsin calls on the same views, reduced before the conversion. degrees is
    one correctly rounded multiplication by 180/pi > 0, so it is monotone and odd: it commutes
    with abs and with max exactly (and a NaN propagates through np.maximum as through max)."""
    roll = np.arctan2(R9[:, 7], R9[:, 8])
    pitch = -np.arcsin(np.clip(R9[:, 6], -1.0, 1.0))
    return np.degrees(np.maximum(np.abs(roll), np.abs(pitch)))


def _feasibility_rows(traj: Trajectory, t0_s: float, t1_s: float, params: QuadrotorParams,
                      dt_s: float) -> FeasibilityReport:
    """_feasibility on per-sample extremes (_row_limits): the same grid, the same refinement
    windows in the same order, the same reductions of the same numbers, so the same report
    field for field (tests/test_flatness_fast.py)."""
    n = max(int(np.ceil((t1_s - t0_s) / dt_s)) + 1, 2)
    ts = np.linspace(t0_s, t1_s, n)
    hi, lo, tilt = _row_limits(traj, ts, params)
    h = (t1_s - t0_s) / (n - 1)
    idx = {int(np.argmax(hi)), int(np.argmin(lo)), int(np.argmax(tilt))}
    extra = np.concatenate([np.linspace(max(ts[i] - h, t0_s), min(ts[i] + h, t1_s), 21) for i in idx])
    hi2, lo2, tilt2 = _row_limits(traj, extra, params)
    ts, hi, lo, tilt = (np.concatenate([ts, extra]), np.concatenate([hi, hi2]), np.concatenate([lo, lo2]),
                        np.concatenate([tilt, tilt2]))
    return _report(params, ts, hi, lo, tilt)


def _report(params: QuadrotorParams, ts: np.ndarray, hi: np.ndarray, lo: np.ndarray,
            tilt: np.ndarray) -> FeasibilityReport:
    """The report from the per-sample fastest and slowest rotor and tilt (both checks)."""
    bad = ~(np.isfinite(hi) & np.isfinite(lo) & np.isfinite(tilt))
    if bad.any():  # NaN compares false with every limit: never let it pass as feasible
        k, ok = int(np.argmax(bad)), ~bad
        return FeasibilityReport(False, float(hi[ok].max(initial=0.0)), float(lo[ok].min(initial=0.0)),
                                 float(tilt[ok].max(initial=0.0)), float(ts[k]),
                                 f"no attitude flies the plan at t = {ts[k]:.3f} s "
                                 "(thrust zero or straight down)")
    peak, low, tpk = float(hi.max()), float(lo.min()), float(tilt.max())
    # the margin to each limit, normalised; the worst instant is where it is smallest
    margin = np.minimum.reduce([(params.n_max_rps - hi) / params.n_max_rps,
                                (lo - params.n_min_rps) / max(params.n_max_rps, 1e-9),
                                (params.tilt_max_deg - tilt) / params.tilt_max_deg])
    k = int(np.argmin(margin))
    reasons = []
    if peak > params.n_max_rps:
        reasons.append(f"rotor speed {peak:.1f} rev/s > n_max {params.n_max_rps:g}")
    if low < params.n_min_rps:
        reasons.append(f"rotor speed {low:.1f} rev/s < n_min {params.n_min_rps:g}")
    if tpk > params.tilt_max_deg:
        reasons.append(f"roll/pitch {tpk:.1f} deg > {params.tilt_max_deg:g} deg")
    return FeasibilityReport(not reasons, peak, low, tpk, float(ts[k]), "; ".join(reasons) or "within limits")


def _feasibility(limits_at, traj: Trajectory, t0_s: float, t1_s: float, params: QuadrotorParams,
                 dt_s: float) -> FeasibilityReport:
    n = max(int(np.ceil((t1_s - t0_s) / dt_s)) + 1, 2)
    ts = np.linspace(t0_s, t1_s, n)
    nr, tilt = limits_at(traj, ts, params)
    # refine around the extremes (largest n, smallest n, largest tilt) on a 10x finer grid
    h = (t1_s - t0_s) / (n - 1)
    idx = {int(np.argmax(nr.max(axis=1))), int(np.argmin(nr.min(axis=1))), int(np.argmax(tilt))}
    extra = np.concatenate([np.linspace(max(ts[i] - h, t0_s), min(ts[i] + h, t1_s), 21) for i in idx])
    nr2, tilt2 = limits_at(traj, extra, params)
    ts, nr, tilt = np.concatenate([ts, extra]), np.vstack([nr, nr2]), np.concatenate([tilt, tilt2])
    return _report(params, ts, nr.max(axis=1), nr.min(axis=1), tilt)
