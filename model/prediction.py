"""Prediction set P_L(t): every position the leader can occupy given its last sample.

The paper cites Schwung & Lunze (2019b) for the set; that work is not available,
so we use sets that are sound from the stated assumptions alone (proofs/README.md):

* SpeedBall (default, Assumption 1 only): P_L(t) = B(p_s, v_L,max (t - t_s) + r_0).
* AccelBall (option, needs a leader acceleration bound a_L): the speed ball intersected
  with B(p_s + v_s (t - t_s), a_L (t - t_s)^2 / 2 + r_0).

t_s is the leader's time of *sending* the sample (method-notes section 1): data sent
at t_s cannot describe the leader at the later time of receipt. r_0 is the sample's
own uncertainty (zero for an exact position fix).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["PredictionSet", "SpeedBall", "AccelBall"]


class PredictionSet:
    """Interface: distance from points to the set, and a Lipschitz bound in time."""

    centre_m: np.ndarray
    sample_time_s: float

    def distance(self, points_m: np.ndarray, t_s: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def contains(self, point_m: np.ndarray, t_s: float, tol_m: float = 1e-9) -> bool:
        return bool(self.distance(np.atleast_2d(point_m), np.atleast_1d(t_s))[0] <= tol_m)

    def growth_rate_bound(self, t_end_s: float) -> float:
        """Upper bound on |d/dt dist(p, P_L(t))| for a fixed point p, up to t_end."""
        raise NotImplementedError

    def certificate_radius_m(self, point_m: np.ndarray, t_s: float) -> float:
        """Radius r of the ball B(centre_m, r + v_L,max (t - t_s)) the e2 escape certificate
        assumes holds the set at every t >= t_s (planner.plan_emergency). For a ball that
        grows at v_L,max about centre_m this is |p - c| - dist(p, set) for p outside it."""
        p = np.asarray(point_m, dtype=float)
        d = float(self.distance(p[None], np.array([t_s]))[0])
        return max(float(np.linalg.norm(p - np.asarray(self.centre_m, dtype=float))) - d, 0.0)


@dataclass(frozen=True)
class SpeedBall(PredictionSet):
    centre_m: np.ndarray
    sample_time_s: float
    v_max_mps: float
    radius0_m: float = 0.0

    def radius(self, t_s: np.ndarray) -> np.ndarray:
        return self.radius0_m + self.v_max_mps * np.maximum(np.asarray(t_s) - self.sample_time_s, 0.0)

    def distance(self, points_m: np.ndarray, t_s: np.ndarray) -> np.ndarray:
        d = np.linalg.norm(np.atleast_2d(points_m) - self.centre_m, axis=-1)
        return np.maximum(d - self.radius(t_s), 0.0)

    def growth_rate_bound(self, t_end_s: float) -> float:
        return self.v_max_mps


@dataclass(frozen=True)
class AccelBall(PredictionSet):
    centre_m: np.ndarray
    sample_time_s: float
    v_max_mps: float
    velocity_mps: np.ndarray
    a_max_mps2: float
    radius0_m: float = 0.0

    # The two balls as functions of the age tau = t - t_s >= 0: the prover reads these on
    # sympy symbols (proofs/accel_ball.py: the set contains a leader with |a| <= a_L for the
    # dating the edges use, and the event search's Lipschitz bound covers their growth).
    def speed_radius(self, tau):
        return self.radius0_m + self.v_max_mps * tau

    def acc_centre_offset(self, tau):
        """The acceleration ball's centre minus the sample's position, per axis."""
        return np.outer(tau, self.velocity_mps)

    def acc_radius(self, tau):
        return self.radius0_m + 0.5 * self.a_max_mps2 * tau**2

    def distance(self, points_m: np.ndarray, t_s: np.ndarray) -> np.ndarray:
        # dist(p, A ∩ B) >= max(dist(p, A), dist(p, B)): the max is a lower bound of
        # the true distance, so events fire no later than they would with the exact set.
        pts = np.atleast_2d(points_m)
        tau = np.maximum(np.asarray(t_s, dtype=float) - self.sample_time_s, 0.0)
        d_speed = np.linalg.norm(pts - self.centre_m, axis=-1) - self.speed_radius(tau)
        centre = self.centre_m + self.acc_centre_offset(tau)
        d_acc = np.linalg.norm(pts - centre, axis=-1) - self.acc_radius(tau)
        return np.maximum(np.maximum(d_speed, d_acc), 0.0)

    def certificate_radius_m(self, point_m: np.ndarray, t_s: float) -> float:
        """The speed ball's radius, not |p - c| - dist(p, set): where the acceleration ball
        binds, the intersection's near side moves at |v_s| + a_L tau, faster than the
        v_L,max the escape certificate grows its ball at (red team: r3-accel-ball-head-on, a
        certified escape came 0.135 m from the set 0.44 s later, s_bar + eps 0.6 m). The
        speed ball holds the intersection and grows at exactly v_L,max about centre_m."""
        return float(self.speed_radius(max(float(t_s) - self.sample_time_s, 0.0)))

    def growth_rate_bound(self, t_end_s: float) -> float:
        """max(v_L,max, |v_s| + a_L tau_end): the speed ball's radius grows at v_L,max; the
        acceleration ball's centre moves at |v_s| and its radius grows at a_L tau <= a_L
        tau_end. On sympy numbers (the prover's reading) the same formula, symbolically."""
        tau = _max(t_end_s - self.sample_time_s, 0.0)
        return _max(self.v_max_mps, _norm(self.velocity_mps) + self.a_max_mps2 * tau)


def _is_symbolic(*xs) -> bool:
    return any(type(x).__module__.startswith("sympy") for x in xs)


def _max(a, b):
    """max() for floats, sympy.Max for the prover's symbols."""
    if _is_symbolic(a, b):
        import sympy as sp

        return sp.Max(a, b)
    return max(a, b)


def _norm(v):
    """|v| as a float, or as a sympy expression when v holds symbols."""
    xs = list(np.asarray(v, dtype=object).ravel())
    if _is_symbolic(*xs):
        import sympy as sp

        return sp.sqrt(sum(x * x for x in xs))
    return float(np.linalg.norm(np.asarray(v, dtype=float)))
