"""The quadrotor leader's reference prefilter: what it flies is a smoothed copy of what it sends.

The leader sends its LeaderMotion (Assumption 1: |w'| <= V_L, turns instant, any number of
them, any dwell). A quadrotor cannot fly a step in velocity, and the error it makes after
one depends on the turns' spacing (a leader reversing every 0.2 s was flown 0.325 m from its
reference, beyond the measured premise ebca used before). So its controller C_L flies the
*centred box-spline smoothing* of the sent reference,

    w~(t) = int_0^{3T} B(s) w(t + 1.5T - s) ds,   B = box_T * box_T * box_T (unit mass),

with full flatness feed-forward. For *every* reference with |w'| <= V_L this gives, exactly
(proofs/README 12, "eps_L derived"):
  |w~ - w|   <= V_L int B(s) |s - 1.5T| ds = V_L * LAG_FACTOR * T     (LAG_FACTOR = 13/32)
  |w~''|     <= V_L ||B'||_1   = 1.5 V_L / T  (used: 2 V_L / T, ||b * b||_1 ||delta_0 - delta_T||_1 / T)
  |w~'''|    <= V_L ||B''||_1  = 4 V_L / T^2
  |w~''''|   <= V_L ||B'''||_1 = 8 V_L / T^3   (B''' = third difference of Diracs / T^3)
so the class the leader's loop must fly is bounded by numbers, whatever the leader does, and
`class_rotor_bounds` bounds the flatness feed-forward of that whole class by norms: the width
T is the least for which it stays within the rotor and tilt limits (`smallest_width_s`).
(In code the smoothed curve is that of the piecewise-linear interpolant of w on a grid of
T/32, exact in closed form; that adds V_L T/64 to the lag bound, see BoxSmoothed.)
The centred smoothing previews its own reference 1.5 T ahead: the leader knows its own decisions
that far in advance (what it *sends* is unchanged at every instant; nothing in the automaton reads
the leader's true position). A leader that decides online cannot; it uses the *causal* smoothing
(mode "causal", spec `[leader.quadrotor] reference`), w~(t) = int B(s) w_h(t - h - s) ds, which
reads only the past and lags by |w~ - w| <= V_L (1.5 T + 1.5 h) (the derivative bounds are the
same: a shift in time). Past t_end_s the reference is held (|w'| = 0 there).
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import njit
from .trajectory import Trajectory

__all__ = ["BoxSmoothed", "LAG_FACTOR", "CAUSAL_LAG_FACTOR", "DERIVATIVE_FACTORS", "REFERENCE_MODES",
           "smoothed_bounds", "preview_s"]

def _lag_factor() -> float:
    """int_0^3 f(x) |x - 1.5| dx for the Irwin-Hall density f of three unit boxes (= 13/32): the
    centred smoothing's lag bound per unit T and V_L."""
    # pieces of f: x^2/2 on [0,1], (-2x^2+6x-3)/2 on [1,2], (3-x)^2/2 on [2,3]; by symmetry
    # 2 * [int_0^1 x^2/2 (1.5-x) dx + int_1^1.5 (-2x^2+6x-3)/2 (1.5-x) dx]
    a = 1.5 / 6.0 - 1.0 / 8.0  # int_0^1 x^2/2 (1.5 - x) = 1.5/6 - 1/8
    # int_1^1.5 (-x^2 + 3x - 1.5)(1.5 - x) dx, by antiderivative of the cubic
    def prim(x: float) -> float:
        # (-x^2 + 3x - 1.5)(1.5 - x) = x^3 - 4.5x^2 + 6x - 2.25
        return x**4 / 4 - 1.5 * x**3 + 3 * x**2 - 2.25 * x
    b = prim(1.5) - prim(1.0)
    return 2.0 * (a + b)


LAG_FACTOR = _lag_factor()
# bounds on ||B^(k)||_1 * T^k for k = 1, 2, 3 (exact for k = 2, 3; 1.5 for k = 1, the cruder 2 is
# used): the bounds on w~'', w~''', w~'''' per V_L / T^k
DERIVATIVE_FACTORS = (2.0, 4.0, 8.0)

# grid of the piecewise-linear interpolant that is smoothed, per box width
GRID_PER_BOX = 32

# how far the smoothing looks ahead in the reference it smooths (proofs/README 12, "causal or centred"):
# "centred" previews 1.5 T (the leader knows its own motion that far ahead: lag (13/32) V_L T);
# "causal" reads only the past: the window ends one grid cell h before t, so that the interpolant's
# last cell is already known (its end point t_i+1 <= t), and the lag is V_L (1.5 T + h) + V_L h / 2
REFERENCE_MODES = ("centred", "causal")
# int_0^3 f(x) x dx = 1.5: the causal smoothing's mean delay per unit T (the grid cell h comes on top)
CAUSAL_LAG_FACTOR = 1.5


def preview_s(width_s: float, mode: str = "centred") -> float:
    """c in w~(t) = int B(s) w_h(t + c - s) ds: +1.5 T (centred) or -h (causal: only the past)."""
    if mode == "centred":
        return 1.5 * width_s
    if mode == "causal":
        return -width_s / GRID_PER_BOX
    raise ValueError(f"reference smoothing must be one of {REFERENCE_MODES}, got {mode!r}")


class BoxSmoothed(Trajectory):
    """w~ = the three-box smoothing (width T each) of w_h, the piecewise-linear interpolant of
    base on the grid t_i = i h, h = T / GRID_PER_BOX (base held past t_end_s); centred
    (w~(t) = int B(s) w_h(t + 1.5T - s) ds) or causal (w_h(t - h - s): only base up to t is read,
    tested), `mode`.

    Exact and consistent in every order: closed forms in the interpolant's velocity steps dv_i
    at t_i, with x_i = (t + 1.5T - t_i)/T: the k-th derivative (k = 2, 3, 4) is
    sum dv_i f^(k-2)(x_i) / T^(k-1), the position and velocity come from the antiderivatives.
    |w_h'| <= V_L whenever |w'| <= V_L, and |w_h - w| <= V_L h / 2, so the bounds of
    smoothed_bounds hold for w~ exactly."""

    def __init__(self, base: Trajectory, width_s: float, t_end_s: float = math.inf,
                 mode: str = "centred") -> None:
        if not width_s > 0.0:
            raise ValueError(f"box width must be > 0 s, got {width_s}")
        self.base, self.width_s, self.t_end_s = base, float(width_s), float(t_end_s)
        self.grid_s = self.width_s / GRID_PER_BOX
        self.mode, self.preview_s = mode, preview_s(self.width_s, mode)

    def _derivative(self, t: np.ndarray, order: int) -> np.ndarray:
        T, h = self.width_s, self.grid_s
        if order >= 5 or len(t) == 0:
            return np.zeros((len(t), 3))
        c = self.preview_s
        i0 = np.floor((t + c - 3.0 * T) / h).astype(np.int64)  # a grid point at or before the window
        span = 3 * GRID_PER_BOX + 2
        lo, hi = int(i0.min()), int(i0.max()) + span + 1
        tg = h * np.arange(lo, hi + 1)
        if self.mode == "causal":
            # a velocity step at t_i+1 >= t + c has weight 0, and the steps before it need base up to
            # t + c + h = t: read nothing later (hold the last value read for the zero-weight rest)
            read = tg <= float(t.max()) + c + h * (1.0 + 1e-9)
            read[:2] = True
            wg = self.base.position(np.minimum(tg[read], self.t_end_s))
            wg = np.vstack([wg, np.repeat(wg[-1:], len(tg) - len(wg), axis=0)])
        else:
            wg = self.base.position(np.minimum(tg, self.t_end_s))
        vg = np.diff(wg, axis=0) / h  # velocity on cell [t_i, t_i+1]
        dv = np.diff(vg, axis=0)  # dv[m] is the step at tg[m + 1]
        out = np.empty((len(t), 3))
        _window_sums(t, tg, wg, vg, dv, i0 - lo, span, c, T, order, out)
        return out


@njit
def _f1(x: float, order: int) -> float:
    """The Irwin-Hall density f of three unit boxes on [0, 3] at x, its antiderivatives (order -1:
    F = int_0^x f, -2: F2 = int_0^x F) or derivatives (1, 2); f = 0 for x <= 0, F = 1 and
    F2 = x - 1.5 for x >= 3."""
    if x <= 0.0:
        return 0.0
    if x >= 3.0:
        if order == -2:
            return x - 1.5
        return 1.0 if order == -1 else 0.0
    y = 3.0 - x
    if x < 1.0:
        if order == -2:
            return x**4 / 24
        if order == -1:
            return x**3 / 6
        if order == 0:
            return x * x / 2
        return x if order == 1 else 1.0
    if x < 2.0:
        u = x - 1.0
        if order == -2:
            return 1 / 24 + u / 6 + u * u / 4 + u**3 / 6 - u**4 / 12
        if order == -1:
            return 1 / 6 + u / 2 + u * u / 2 - u**3 / 3
        if order == 0:
            return (-2 * x * x + 6 * x - 3) / 2
        return -2 * x + 3 if order == 1 else -2.0
    if order == -2:
        return x - 1.5 + y**4 / 24
    if order == -1:
        return 1.0 - y**3 / 6
    if order == 0:
        return y * y / 2
    return -y if order == 1 else 1.0


@njit
def _window_sums(t, tg, wg, vg, dv, j0, span, c, T, order, out):
    """BoxSmoothed's closed forms at each t: the velocity steps dv[m] at tg[m + 1] after the grid
    point j0[n], weighted by f's antiderivative (order 0, 1) or derivative (2, 3, 4)."""
    scale = T if order == 0 else (1.0 if order == 1 else 1.0 / T ** (order - 1))
    fo = order - 2
    for n in range(len(t)):
        j = j0[n]
        s0 = 0.0
        s1 = 0.0
        s2 = 0.0
        for m in range(j, j + span):
            x = (t[n] + c - tg[m + 1]) / T
            wgt = _f1(x, fo)
            if wgt != 0.0:
                s0 += wgt * dv[m, 0]
                s1 += wgt * dv[m, 1]
                s2 += wgt * dv[m, 2]
        if order == 0:
            lin = t[n] + c - 1.5 * T - tg[j]
            out[n, 0] = wg[j, 0] + vg[j, 0] * lin + scale * s0
            out[n, 1] = wg[j, 1] + vg[j, 1] * lin + scale * s1
            out[n, 2] = wg[j, 2] + vg[j, 2] * lin + scale * s2
        elif order == 1:
            out[n, 0] = vg[j, 0] + s0
            out[n, 1] = vg[j, 1] + s1
            out[n, 2] = vg[j, 2] + s2
        else:
            out[n, 0] = scale * s0
            out[n, 1] = scale * s1
            out[n, 2] = scale * s2


def smoothed_bounds(v_mps: float, width_s: float, mode: str = "centred") -> dict[str, float]:
    """The derived bounds of the smoothing (centred or causal) of any reference with |w'| <= v_mps.

    |w~(t) - w(t)| <= int B(s) (|w_h - w|(t + c - s) + |w(t + c - s) - w(t)|) ds
                   <= v (h / 2 + int B(s) |s - c| ds):  (13/32) T for c = 1.5 T, 1.5 T + h for c = -h.
    The derivative bounds do not depend on c (a shift in time)."""
    a, j, s = (f * v_mps / width_s**k for k, f in enumerate(DERIVATIVE_FACTORS, start=1))
    h = width_s / GRID_PER_BOX
    preview_s(width_s, mode)  # validates mode
    if mode == "centred":  # (the arithmetic of session 8, so that its figures stay bit-identical)
        lag = LAG_FACTOR * v_mps * width_s + 0.5 * v_mps * width_s / GRID_PER_BOX  # + the interpolant's
    else:
        lag = v_mps * (CAUSAL_LAG_FACTOR * width_s + h) + 0.5 * v_mps * h
    return {"lag_m": lag, "accel_mps2": a, "jerk_mps3": j, "snap_mps4": s}


def class_rotor_bounds(p, accel_mps2: float, jerk_mps3: float, snap_mps4: float) -> dict[str, float]:
    """Bounds on the feed-forward of *every* reference with |a| <= A, |j| <= J, |s| <= S (any
    direction), from the flatness map (model/flatness.py: torsion-free attitude), by norms only:
      f = |a + g e_z| in [g - A, g + A], tilt <= asin(A / g), z_z >= c = cos(asin(A / g)),
      |z'| <= J / f_lo, |z''| <= S / f_lo + 3 J^2 / f_lo^2   (z'' = (P s - 2 z'(z.j) - z(z'.j)) / f),
      omega = z x z' + lambda z, lambda = -(z x z')_z / (1 + z_z), q = 1 / (1 + c): in the body
      frame the tilting rates |omega_xy| = |z'|, the body z rate lambda, |lambda| <= sig q |z'|
      (sig = A / g >= |z_h|, as |(z x z')_z| <= |z_h| |z'|); omega' = z x z'' + lambda' z + lambda z':
      |omega'_xy| <= |z''| + sig q |z'|^2, the body z part lambda' (|(z x z'')_z| <= |z_h| |z''|,
      |z_z'| <= sig |z'| / c): |lambda'| <= sig q (|z''| + sig q |z'|^2 / c);
      |tau_x,y| <= J_x,y |omega'_xy| + |J_z - J_y,x| |omega_xy| |omega_z|,
      |tau_z| <= J_z |lambda'| + |J_y - J_x| |omega_xy|^2 / 2,
      n_i^2 within sum_j M^-1_ij u_j over F in [m f_lo, m f_hi] and |tau_j| <= its bound.
    Returns the rotor speeds' range (rev/s; n_min_sq < 0 means infeasible) and the tilt bound."""
    from .quadrotor import G_MPS2, mixer_matrix

    g = G_MPS2
    A, J, S = float(accel_mps2), float(jerk_mps3), float(snap_mps4)
    if A >= g:
        return {"n_min_sq": -math.inf, "n_max_sq": math.inf, "tilt_deg": 90.0}
    f_lo, f_hi = g - A, g + A
    cz = math.sqrt(1.0 - (A / g) ** 2)
    q = 1.0 / (1.0 + cz)
    z1 = J / f_lo
    z2 = S / f_lo + 3.0 * J**2 / f_lo**2
    # body rates: the tilting part |z x z'| = |z'|, the body z part lambda (z . (z x z') = 0);
    # |(z x z')_z| <= |z_h| |z'| with |z_h| = sin(tilt) <= sig
    sig = A / g
    wz = sig * q * z1
    # body accelerations: the body z part is lambda' (omega_W'.z = lambda', omega_W.z' = 0), the
    # rest |z x z'' + lambda z'| (omega_W' = z x z'' + lambda' z + lambda z'); |z_z'| <= sig |z'| / c
    dz = sig * q * (z2 + sig * q * z1**2 / cz)
    dxy = z2 + sig * q * z1**2
    jx, jy, jz = (float(v) for v in p.inertia_kgm2)
    tau = np.array([jx * dxy + abs(jz - jy) * z1 * wz, jy * dxy + abs(jx - jz) * z1 * wz,
                    jz * dz + abs(jy - jx) * z1**2 / 2])
    minv = np.linalg.inv(mixer_matrix(p))
    spread = np.abs(minv[:, 1:]) @ tau
    lo = np.minimum(minv[:, 0] * p.mass_kg * f_lo, minv[:, 0] * p.mass_kg * f_hi) - spread
    hi = np.maximum(minv[:, 0] * p.mass_kg * f_lo, minv[:, 0] * p.mass_kg * f_hi) + spread
    return {"n_min_sq": float(lo.min()), "n_max_sq": float(hi.max()),
            "tilt_deg": math.degrees(math.asin(A / g))}


def class_feasible(p, v_mps: float, width_s: float) -> bool:
    """Every smoothing of width width_s of every reference with |w'| <= v_mps is within the rotor
    and tilt limits by class_rotor_bounds (a sufficient condition, derived)."""
    b = smoothed_bounds(v_mps, width_s)
    r = class_rotor_bounds(p, b["accel_mps2"], b["jerk_mps3"], b["snap_mps4"])
    return (r["n_min_sq"] >= p.n_min_rps**2 and r["n_max_sq"] <= p.n_max_rps**2
            and r["tilt_deg"] <= p.tilt_max_deg)


def smallest_width_s(p, v_mps: float, resolution_s: float = 1e-3) -> float:
    """The least box width (rounded up to resolution_s) whose smoothings class_feasible proves
    flyable: the leader's prefilter. Bisection (the bounds decrease in T)."""
    if v_mps <= 0.0:
        return resolution_s
    lo, hi = 0.0, 0.05
    while not class_feasible(p, v_mps, hi):
        lo, hi = hi, 2.0 * hi
        if hi > 100.0:
            raise ValueError("no box width makes the leader's references flyable")
    while hi - lo > resolution_s / 4:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if class_feasible(p, v_mps, mid) else (mid, hi)
    return math.ceil(hi / resolution_s) * resolution_s
