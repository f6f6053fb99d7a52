"""Closed-form trajectories (ENU, metres, seconds) with exact derivatives.

Every flow in the automaton is one of these objects, so the simulator never
integrates a reference numerically and guards can be evaluated at any instant.
All curves built by the planner are C^4 (the quadrotor is differentially flat
with relative degree 4, so snap must be continuous); they are assembled from the
9th-order smoothstep, whose first four derivatives vanish at both ends.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, replace
from math import comb

import numpy as np
from numpy.polynomial import Polynomial

__all__ = [
    "Trajectory",
    "Hold",
    "Polyline",
    "StraightWithStop",
    "OffsetBump",
    "Blend",
    "Flee",
    "Piecewise",
    "smoothstep",
    "smooth_ramp",
    "prune",
    "Rejoin",
    "TimeWarp",
    "RampBlend",
    "warp_compose",
    "hermite_basis",
    "SMOOTHSTEP_MAX_D1",
    "SMOOTHSTEP_MAX_D2",
]

# 9th-order smoothstep S(s) = 126 s^5 - 420 s^6 + 540 s^7 - 315 s^8 + 70 s^9:
# S(0)=0, S(1)=1, S^(j)(0)=S^(j)(1)=0 for j=1..4.
_S = Polynomial([0, 0, 0, 0, 0, 126, -420, 540, -315, 70])


class _Horner:
    """Plain Horner evaluation: numpy's Polynomial.__call__ costs ~15 us of overhead a call."""

    def __init__(self, poly: Polynomial) -> None:
        self.coef = [float(c) for c in poly.coef[::-1]]

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        out = np.full_like(x, self.coef[0])
        for c in self.coef[1:]:
            out = out * x + c
        return out


_S_DERIVS = [_Horner(_S)] + [_Horner(_S.deriv(k)) for k in range(1, 6)]
_S_INT = _Horner(_S.integ())  # antiderivative with value 0 at s=0; _S_INT(1) == 1/2

SMOOTHSTEP_MAX_D1 = float(_S.deriv(1)(0.5))  # 315/128 ~ 2.4609
_grid = np.linspace(0.0, 1.0, 20001)
SMOOTHSTEP_MAX_D2 = float(np.max(np.abs(_S.deriv(2)(_grid))))  # ~ 7.61


# Horner coefficients (highest power first) for the compiled loops of model/smooth_kernels.py.
_S_COEF = [np.array(h.coef) for h in _S_DERIVS]
_S_INT_COEF = np.array(_S_INT.coef)


def _flat(x: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=float).reshape(-1)


_KERNELS = []  # model/smooth_kernels, loaded at first use: importing numba costs ~0.4 s of CPU


def _kernels():
    if not _KERNELS:
        from . import smooth_kernels

        _KERNELS.append(smooth_kernels)
    return _KERNELS[0]


def _outer(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """np.outer(a, b) without its dispatch: the same multiply on the same raveled operands (its
    own body), so the same numbers bit for bit; ~3 us less a call on the planner's short grids."""
    return np.multiply(np.asarray(a).ravel()[:, None], np.asarray(b).ravel()[None, :])


def smoothstep(s: np.ndarray, order: int = 0) -> np.ndarray:
    """C^4 step from 0 to 1 on s in [0, 1] (clamped outside), or its derivative."""
    s = np.asarray(s, dtype=float)
    if order >= len(_S_DERIVS):
        return np.zeros_like(s)
    k = _KERNELS[0] if _KERNELS else _kernels()
    if k.HAVE_NUMBA:  # the same numbers as the numpy path below, without its overhead
        out = np.empty(s.size)
        k.smoothstep_into(_flat(s), _S_COEF[order], order, out)
        return out.reshape(s.shape)
    return _smoothstep_numpy(s, order)


def _smoothstep_numpy(s: np.ndarray, order: int = 0) -> np.ndarray:
    """smoothstep on numpy ufuncs (the reference the compiled loop reproduces bit for bit)."""
    s = np.asarray(s, dtype=float)
    if order >= len(_S_DERIVS):
        return np.zeros_like(s)
    # S(s) = 1 - S(1 - s): the upper half is evaluated mirrored, so values near 1 are
    # as accurate as values near 0 (no round-off wiggle at the end of a move).
    x = np.clip(s, 0.0, 1.0)
    upper = x > 0.5
    val = _S_DERIVS[order](np.where(upper, 1.0 - x, x))
    if order == 0:
        return np.where(upper, 1.0 - val, val)
    if order % 2 == 0:  # even derivatives are odd about s = 1/2
        val = np.where(upper, -val, val)
    return np.where((s > 0.0) & (s < 1.0), val, 0.0)


def smoothstep_integral(s: np.ndarray) -> np.ndarray:
    """Integral of the clamped smoothstep from 0 to s (s - 1/2 beyond 1)."""
    s = np.asarray(s, dtype=float)
    k = _KERNELS[0] if _KERNELS else _kernels()
    if k.HAVE_NUMBA:
        out = np.empty(s.size)
        k.integral_into(_flat(s), _S_INT_COEF, out)
        return out.reshape(s.shape)
    return _smoothstep_integral_numpy(s)


def _smoothstep_integral_numpy(s: np.ndarray) -> np.ndarray:
    s = np.asarray(s, dtype=float)
    # Int_0^1 S = 1/2 and S = 1 beyond 1, so the clamped integral plus the excess is exact.
    return _S_INT(np.clip(s, 0.0, 1.0)) + np.maximum(s - 1.0, 0.0)


class Trajectory(ABC):
    """A reference curve p(t) in ENU metres; derivative(t, k) is d^k p / dt^k."""

    @abstractmethod
    def _derivative(self, t: np.ndarray, order: int) -> np.ndarray:
        """t is a 1-D array; return shape (len(t), 3)."""

    def derivative(self, t: float | np.ndarray, order: int = 0) -> np.ndarray:
        if type(t) is float:  # (the common single instant: the same array as below, built directly)
            return self._derivative(np.array([t]), order)[0]
        arr = np.atleast_1d(np.asarray(t, dtype=float))
        out = self._derivative(arr, order)
        return out[0] if np.ndim(t) == 0 else out

    def position(self, t: float | np.ndarray) -> np.ndarray:
        return self.derivative(t, 0)

    def velocity(self, t: float | np.ndarray) -> np.ndarray:
        return self.derivative(t, 1)

    def acceleration(self, t: float | np.ndarray) -> np.ndarray:
        return self.derivative(t, 2)


@dataclass(frozen=True, eq=False)
class Hold(Trajectory):
    """Stand still at a point (a destination reached)."""

    point: np.ndarray

    def _derivative(self, t: np.ndarray, order: int) -> np.ndarray:
        base = np.asarray(self.point, dtype=float) if order == 0 else np.zeros(3)
        return np.broadcast_to(base, (len(t), 3)).copy()


@dataclass(frozen=True, eq=False)
class Polyline(Trajectory):
    """Constant speed along straight segments from t0, holding at the last point.

    Used for the leader, whose only modelled property is its speed bound
    (Assumption 1); corners are therefore allowed. Before t0 the first segment is
    extrapolated backwards, which keeps the curve defined for the prediction set.
    """

    points: np.ndarray  # (m, 3)
    speed_mps: float
    t0_s: float = 0.0

    def __post_init__(self) -> None:
        pts = np.asarray(self.points, dtype=float).reshape(-1, 3)
        object.__setattr__(self, "points", pts)
        seg = np.diff(pts, axis=0)
        lengths = np.linalg.norm(seg, axis=1)
        times = np.concatenate([[0.0], np.cumsum(lengths)]) / max(self.speed_mps, 1e-12)
        object.__setattr__(self, "_times", self.t0_s + times)
        dirs = np.divide(seg, lengths[:, None], out=np.zeros_like(seg), where=lengths[:, None] > 0)
        object.__setattr__(self, "_dirs", dirs)

    def _derivative(self, t: np.ndarray, order: int) -> np.ndarray:
        times = self._times  # type: ignore[attr-defined]
        dirs = self._dirs  # type: ignore[attr-defined]
        if len(dirs) == 0:
            return Hold(self.points[0])._derivative(t, order)
        idx = np.minimum(np.maximum(np.searchsorted(times, t, side="right") - 1, 0), len(dirs) - 1)
        done = t >= times[-1]
        if order == 0:
            pos = self.points[idx] + dirs[idx] * (self.speed_mps * (t - times[idx]))[:, None]
            pos[done] = self.points[-1]
            return pos
        if order == 1:
            vel = dirs[idx] * self.speed_mps
            vel[done] = 0.0
            return vel
        return np.zeros((len(t), 3))


@dataclass(frozen=True, eq=False)
class StraightWithStop(Trajectory):
    """Cruise from start towards destination and stop there with a C^4 braking ramp.

    The vehicle is moving at cruise speed at t0 (as in the paper's Section 6).
    The braking ramp lasts T = v * S'_max / a_brake so that |accel| <= a_brake.
    """

    start_m: np.ndarray
    destination_m: np.ndarray
    speed_mps: float
    brake_accel_mps2: float
    t0_s: float = 0.0

    def __post_init__(self) -> None:
        start = np.asarray(self.start_m, dtype=float)
        dest = np.asarray(self.destination_m, dtype=float)
        object.__setattr__(self, "start_m", start)
        object.__setattr__(self, "destination_m", dest)
        delta = dest - start
        dist = float(np.linalg.norm(delta))
        direction = delta / dist if dist > 0 else np.zeros(3)
        brake = self.speed_mps * SMOOTHSTEP_MAX_D1 / self.brake_accel_mps2
        # Distance covered while braking is v*T/2; start braking so we stop at dest.
        if dist < self.speed_mps * brake / 2.0 - 1e-12:
            raise ValueError(f"destination {dist:.3f} m away is closer than the braking distance "
                             f"{self.speed_mps * brake / 2.0:.3f} m at {self.speed_mps} m/s")
        t_brake = self.t0_s + dist / self.speed_mps - brake / 2.0
        object.__setattr__(self, "_dir", direction)
        object.__setattr__(self, "_brake_s", brake)
        object.__setattr__(self, "_t_brake", t_brake)
        object.__setattr__(self, "_dist", dist)

    @property
    def arrival_time_s(self) -> float:
        return self._t_brake + self._brake_s  # type: ignore[attr-defined]

    def _arc(self, t: np.ndarray, order: int) -> np.ndarray:
        """Arc length along the line and its time derivatives."""
        tb, T, v = self._t_brake, self._brake_s, self.speed_mps  # type: ignore[attr-defined]
        s = (t - tb) / T
        if order == 0:
            before = v * (t - self.t0_s)
            after = v * (tb - self.t0_s) + v * T * (s - smoothstep_integral(s))
            arc = np.where(t < tb, before, after)
            return np.minimum(arc, self._dist)  # type: ignore[attr-defined]
        if order == 1:
            return v * (1.0 - smoothstep(s, 0))
        return -v * smoothstep(s, order - 1) / T ** (order - 1)

    def _derivative(self, t: np.ndarray, order: int) -> np.ndarray:
        arc = self._arc(t, order)
        out = _outer(arc, self._dir)  # type: ignore[attr-defined]
        if order == 0:
            out += self.start_m
        return out


def smooth_ramp(t: np.ndarray, start: np.ndarray, accel_s: np.ndarray, cruise_s: np.ndarray,
                order: int = 0) -> np.ndarray:
    """C^4 rise from 0 to 1 on [start, start + accel + cruise] with a speed plateau.

    Its rate is (S(s1) - S(s2)) / cruise with s1 = (t - start)/accel and
    s2 = s1 - cruise/accel: a smoothed trapezoid, so the average speed of the move is
    close to its peak 1/cruise (a bare smoothstep averages only 41 % of its peak).
    Peak rate 1/cruise; peak second derivative S'_max / (accel * cruise).
    """
    kern = _KERNELS[0] if _KERNELS else _kernels()
    if (kern.HAVE_NUMBA and order <= len(_S_DERIVS) and isinstance(start, float)
            and isinstance(accel_s, float) and isinstance(cruise_s, float) and type(t) is np.ndarray
            and t.ndim == 1 and t.dtype == np.float64 and t.flags.c_contiguous):
        # a curve's own ramp (float parameters, a vector of instants): one compiled loop, the same
        # operations as the lines below (smooth_kernels.ramp_into)
        out = np.empty(t.size)
        p = accel_s**order if order else 1.0
        kern.ramp_into(t, start, accel_s, cruise_s / accel_s, accel_s / cruise_s, p, order, _S_INT_COEF,
                       _S_COEF[order - 1 if order else 0], out)
        return out
    s1 = (t - start) / accel_s
    s2 = s1 - cruise_s / accel_s
    k = accel_s / cruise_s
    if kern.HAVE_NUMBA and order <= len(_S_DERIVS):
        if np.shape(s1) != np.shape(s2):  # (equal shapes, the usual case: no broadcast views needed)
            s1, s2 = np.broadcast_arrays(s1, s2)
        diff = np.empty(np.size(s1))
        if order == 0:
            kern.integral_diff_into(_flat(s1), _flat(s2), _S_INT_COEF, diff)
            return k * diff.reshape(np.shape(s1))
        kern.ramp_diff_into(_flat(s1), _flat(s2), _S_COEF[order - 1], order - 1, diff)
        return k * diff.reshape(np.shape(s1)) / accel_s**order
    return _smooth_ramp_numpy(s1, s2, k, accel_s, order)


def _smooth_ramp_numpy(s1: np.ndarray, s2: np.ndarray, k: np.ndarray, accel_s: np.ndarray,
                       order: int) -> np.ndarray:
    if order == 0:
        return k * (_smoothstep_integral_numpy(s1) - _smoothstep_integral_numpy(s2))
    return k * (_smoothstep_numpy(s1, order - 1) - _smoothstep_numpy(s2, order - 1)) / accel_s**order


@dataclass(frozen=True, eq=False)
class OffsetBump(Trajectory):
    """base(t) + offset * beta(t): beta rises 0->1 from rise_start, falls 1->0 from fall_start.

    The evasive manoeuvre: a temporary, smooth sideways shift of the nominal path
    that ends back on it, so the follower returns to its path when the conflict is over.
    Both edges are smooth_ramp moves with the given acceleration and cruise times.
    """

    base: Trajectory
    offset_m: np.ndarray
    rise_start_s: float
    fall_start_s: float
    accel_s: float
    cruise_s: float

    @property
    def move_s(self) -> float:
        return self.accel_s + self.cruise_s

    @property
    def end_s(self) -> float:
        return self.fall_start_s + self.move_s

    def beta(self, t: np.ndarray, order: int = 0) -> np.ndarray:
        up = smooth_ramp(t, self.rise_start_s, self.accel_s, self.cruise_s, order)
        down = smooth_ramp(t, self.fall_start_s, self.accel_s, self.cruise_s, order)
        return up - down

    def _derivative(self, t: np.ndarray, order: int) -> np.ndarray:
        return self.base._derivative(t, order) + _outer(self.beta(t, order), self.offset_m)


@dataclass(frozen=True, eq=False)
class Blend(Trajectory):
    """old(t) + S((t - t0)/T) * (new(t) - old(t)): a C^4 hand-over from the current plan.

    Matching the old curve to fourth order at t0 is what lets a replanned
    trajectory start from the vehicle's present state without a jump in snap.
    """

    old: Trajectory
    new: Trajectory
    t0_s: float
    duration_s: float

    def _derivative(self, t: np.ndarray, order: int) -> np.ndarray:
        # Evaluate each side only where it matters, so chains of replans stay cheap.
        s = (t - self.t0_s) / self.duration_s
        use_old, use_new = s < 1.0, s > 0.0
        out = np.empty((len(t), 3))
        if not use_new.any():
            return self.old._derivative(t, order)
        if not use_old.any():
            return self.new._derivative(t, order)
        mid = use_old & use_new
        t_old, t_new = t[use_old], t[use_new]
        olds = [self.old._derivative(t_old, k) for k in range(order + 1)]
        news = [self.new._derivative(t_new, k) for k in range(order + 1)]
        out[use_old] = olds[order]
        out[~use_old] = news[order][~mid[use_new]]
        if mid.any():
            m_old, m_new = mid[use_old], mid[use_new]
            sm = s[mid]
            acc = olds[order][m_old].copy()
            for j in range(order + 1):
                sig = smoothstep(sm, j) / self.duration_s**j
                diff = news[order - j][m_new] - olds[order - j][m_old]
                acc += comb(order, j) * sig[:, None] * diff
            out[mid] = acc
        return out


@dataclass(frozen=True, eq=False)
class RampBlend(Trajectory):
    """old(t) + R(t) * (new(t) - old(t)), R the C^4 smooth_ramp over accel + cruise.

    The hand-over from far off the path (after an escape): R has a rate plateau 1/cruise,
    so the hand-over's speed is about gap / cruise, where a smoothstep Blend peaks at
    S'_max gap / T = 2.46 gap / T; the same gap is closed in about 40 % of the time.
    C^4 at both ends, like Blend.
    """

    old: Trajectory
    new: Trajectory
    t0_s: float
    accel_s: float
    cruise_s: float

    @property
    def duration_s(self) -> float:
        return self.accel_s + self.cruise_s

    def weight(self, t: np.ndarray, order: int = 0) -> np.ndarray:
        return smooth_ramp(t, self.t0_s, self.accel_s, self.cruise_s, order)

    def _derivative(self, t: np.ndarray, order: int) -> np.ndarray:
        s = (t - self.t0_s) / self.duration_s
        if not (s > 0.0).any():
            return self.old._derivative(t, order)
        if not (s < 1.0).any():
            return self.new._derivative(t, order)
        olds = [self.old._derivative(t, k) for k in range(order + 1)]
        news = [self.new._derivative(t, k) for k in range(order + 1)]
        out = olds[order].copy()
        for j in range(order + 1):
            out += comb(order, j) * self.weight(t, j)[:, None] * (news[order - j] - olds[order - j])
        return out


def _hermite_basis() -> np.ndarray:
    """Coefficients (monomials tau^0..tau^9) of the 10 two-point Hermite basis polynomials.

    Row 5*e + k is the polynomial whose k-th derivative is 1 at end e (0: tau = 0,
    1: tau = 1) and whose other derivatives up to order 4 vanish at both ends.
    """
    from math import factorial

    A = np.zeros((10, 10))
    for e, tau in enumerate((0.0, 1.0)):
        for k in range(5):
            for i in range(k, 10):
                A[5 * e + k, i] = factorial(i) / factorial(i - k) * tau ** (i - k)
    return np.linalg.inv(A).T  # basis b solves A b_j = e_j


_HERMITE = _hermite_basis()


def hermite_basis(tau: np.ndarray, order: int = 0) -> np.ndarray:
    """The 10 basis polynomials (or their order-th derivatives in tau) at tau: (len, 10)."""
    tau = np.asarray(tau, dtype=float)
    out = np.zeros((len(tau), 10))
    for j in range(10):
        poly = Polynomial(_HERMITE[j]).deriv(order) if order else Polynomial(_HERMITE[j])
        out[:, j] = poly(tau)
    return out


@dataclass(frozen=True, eq=False)
class Rejoin(Trajectory):
    """A 9th-order polynomial from a state (p..snap at t0) to the target at t0 + T, then
    the target: C^4 at both joins. The journal's Bezier hand-over, in Hermite form."""

    start: np.ndarray  # (5, 3): position .. snap at t0
    target: Trajectory
    t0_s: float
    duration_s: float

    def _coeff(self) -> np.ndarray:
        T = self.duration_s
        end = np.stack([self.target.derivative(self.t0_s + T, k) for k in range(5)])
        scale = T ** np.arange(5)[:, None]
        return np.concatenate([self.start * scale, end * scale])  # (10, 3)

    def _derivative(self, t: np.ndarray, order: int) -> np.ndarray:
        T = self.duration_s
        tau = (t - self.t0_s) / T
        out = np.empty((len(t), 3))
        inside = tau < 1.0
        if (~inside).any():
            out[~inside] = self.target._derivative(t[~inside], order)
        if inside.any():
            basis = hermite_basis(np.maximum(tau[inside], 0.0), order)
            out[inside] = basis @ self._coeff() / T**order
        return out


def warp_compose(base_derivs: list[np.ndarray], sigma_derivs: list[np.ndarray], order: int) -> np.ndarray:
    """d^order/dt^order of base(sigma(t)) by Faa di Bruno, order <= 4.

    base_derivs[k] is base^(k) evaluated at sigma(t) (shape (..., 3)); sigma_derivs[k] is
    sigma^(k)(t) (shape (...)). Both lists start at k = 0.
    """
    n = [base_derivs[k] for k in range(order + 1)]
    s = [sigma_derivs[k][..., None] for k in range(order + 1)]
    if order == 0:
        return n[0]
    if order == 1:
        return n[1] * s[1]
    if order == 2:
        return n[2] * s[1] ** 2 + n[1] * s[2]
    if order == 3:
        return n[3] * s[1] ** 3 + 3.0 * n[2] * s[1] * s[2] + n[1] * s[3]
    if order == 4:
        return (n[4] * s[1] ** 4 + 6.0 * n[3] * s[1] ** 2 * s[2]
                + n[2] * (3.0 * s[2] ** 2 + 4.0 * s[1] * s[3]) + n[1] * s[4])
    raise ValueError(f"time warps are differentiated up to order 4 (snap), not {order}")


@dataclass(frozen=True, eq=False)
class TimeWarp(Trajectory):
    """base(sigma(t)), sigma(t) = t - shift - delay * R(t): the same path, re-timed.

    A pilot's slow-down (delay > 0: wait along the path), speed-up (delay < 0) or a late
    re-entry (a constant shift after an escape). R is the C^4 smooth_ramp from 0 to 1 on
    [ramp_start, ramp_start + accel + cruise], so sigma is C^4 and the path's speed is
    multiplied by sigma' = 1 - delay * R' in [1 - delay / cruise, 1]: delay <= cruise keeps
    sigma' >= 0 (the follower never backs up; delay = cruise is a full stop).
    """

    base: Trajectory
    shift_s: float = 0.0
    delay_s: float = 0.0
    ramp_start_s: float = 0.0
    accel_s: float = 0.5
    cruise_s: float = 1.0

    def sigma(self, t: np.ndarray, order: int = 0) -> np.ndarray:
        ramp = smooth_ramp(t, self.ramp_start_s, self.accel_s, self.cruise_s, order)
        if order == 0:
            return t - self.shift_s - self.delay_s * ramp
        if order == 1:
            return 1.0 - self.delay_s * ramp
        return -self.delay_s * ramp

    @property
    def total_delay_s(self) -> float:
        return self.shift_s + self.delay_s

    @property
    def arrival_time_s(self) -> float:
        """The base's arrival, re-timed (base must have one; sigma is increasing)."""
        return float(self.base.arrival_time_s) + self.total_delay_s  # type: ignore[attr-defined]

    def _derivative(self, t: np.ndarray, order: int) -> np.ndarray:
        sig = [self.sigma(t, k) for k in range(order + 1)]
        base = [self.base._derivative(sig[0], k) for k in range(order + 1)]
        return warp_compose(base, sig, order)


def prune(traj: Trajectory, t_s: float) -> Trajectory:
    """The same curve from t_s on, without blends that finished before t_s.

    Replanning wraps the current plan in a new Blend; pruning keeps the chain as
    short as the blends still in progress, so evaluation cost does not grow with
    the number of replans.
    """
    while isinstance(traj, Blend | RampBlend) and t_s >= traj.t0_s + traj.duration_s:
        traj = traj.new
    if isinstance(traj, RampBlend):
        old = prune(traj.old, t_s)
        if old is not traj.old:
            traj = RampBlend(old, traj.new, traj.t0_s, traj.accel_s, traj.cruise_s)
    elif isinstance(traj, Blend):
        old = prune(traj.old, t_s)
        if old is not traj.old:
            traj = Blend(old, traj.new, traj.t0_s, traj.duration_s)
    return traj


@dataclass(frozen=True, eq=False)
class Flee(Trajectory):
    """Emergency escape: velocity ramps C^4 from v0 to v1 over T, then stays v1.

    With T = |v1 - v0| * S'_max / a the acceleration never exceeds a, and the
    speed never exceeds max(|v0|, |v1|) because the velocity is a convex mix.
    A stop (stop_s finite, set by `braking`): from stop_s the velocity falls C^4 from v1
    to rest over stop_ramp_s; stop_s is never inside the ramp, so the stop starts where
    the acceleration, jerk and snap are zero (no hand-over step).
    """

    p0_m: np.ndarray
    v0_mps: np.ndarray
    v1_mps: np.ndarray
    t0_s: float
    ramp_s: float
    stop_s: float = float("inf")
    stop_ramp_s: float = 1.0

    def _derivative(self, t: np.ndarray, order: int) -> np.ndarray:
        dt = t - self.t0_s
        s = dt / self.ramp_s
        dv = np.asarray(self.v1_mps) - np.asarray(self.v0_mps)
        if order == 0:
            out = (
                self.p0_m
                + _outer(dt, self.v0_mps)
                + _outer(self.ramp_s * smoothstep_integral(s), dv)
            )
        elif order == 1:
            out = np.asarray(self.v0_mps) + _outer(smoothstep(s, 0), dv)
        else:
            out = _outer(smoothstep(s, order - 1) / self.ramp_s ** (order - 1), dv)
        if np.isfinite(self.stop_s):
            R = self.stop_ramp_s
            q = (t - self.stop_s) / R
            v1 = np.asarray(self.v1_mps)
            if order == 0:
                out = out - _outer(R * smoothstep_integral(q), v1)
            else:
                out = out - _outer(smoothstep(q, order - 1) / R ** (order - 1), v1)
        return out

    def braking(self, t_s: float, a_max_mps2: float, smooth: bool = False) -> Flee:
        """The same motion from t_s on, but brought to rest within a_max (C^4 once ramped).

        smooth = False: a new escape from t_s's position and velocity with zero
        acceleration (a step in acceleration mid-ramp: a point mass flies it, the caller
        blends it in). smooth = True (a quadrotor): this escape with a stop that starts
        at t_s, or where its ramp ends if t_s is inside the ramp, so the stop starts at
        zero acceleration, jerk and snap: C^4, speed and acceleration within the bounds.
        """
        if not smooth:
            p, v = self.position(t_s), self.velocity(t_s)
            ramp = max(float(np.linalg.norm(v)) * SMOOTHSTEP_MAX_D1 / a_max_mps2, 1e-3)
            return Flee(p, v, np.zeros(3), t_s, ramp)
        if self.stop_s <= max(t_s, self.t0_s + self.ramp_s):
            return self  # already stopping (or stopped)
        ramp = max(float(np.linalg.norm(self.v1_mps)) * SMOOTHSTEP_MAX_D1 / a_max_mps2, 1e-3)
        return replace(self, stop_s=max(t_s, self.t0_s + self.ramp_s), stop_ramp_s=ramp)


class Piecewise(Trajectory):
    """The executed reference: a sequence of plans, each valid from its start time."""

    def __init__(self, first: Trajectory, t0_s: float = 0.0) -> None:
        self.starts: list[float] = [t0_s]
        self.pieces: list[Trajectory] = [first]

    def append(self, t_start_s: float, piece: Trajectory) -> None:
        if t_start_s < self.starts[-1]:
            raise ValueError("pieces must be appended in time order")
        if t_start_s == self.starts[-1]:
            self.pieces[-1] = piece
        else:
            self.starts.append(t_start_s)
            self.pieces.append(piece)

    def _derivative(self, t: np.ndarray, order: int) -> np.ndarray:
        idx = np.searchsorted(self.starts, t, side="right") - 1
        idx = np.minimum(np.maximum(idx, 0), len(self.pieces) - 1)
        if len(idx) and idx.min() == idx.max():  # one piece (a single instant, mostly): its numbers, copied
            return np.array(self.pieces[int(idx[0])]._derivative(t, order), dtype=float)
        out = np.empty((len(t), 3))
        for i in np.unique(idx):
            mask = idx == i
            out[mask] = self.pieces[i]._derivative(t[mask], order)
        return out
