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

    # does certificate_radius_m depend on the escape's direction (else plan_emergency asks once)
    directional_support = False

    centre_m: np.ndarray
    sample_time_s: float

    def distance(self, points_m: np.ndarray, t_s: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def contains(self, point_m: np.ndarray, t_s: float, tol_m: float = 1e-9) -> bool:
        return bool(self.distance(np.atleast_2d(point_m), np.atleast_1d(t_s))[0] <= tol_m)

    def growth_rate_bound(self, t_end_s: float) -> float:
        """Upper bound on |d/dt dist(p, P_L(t))| for a fixed point p, up to t_end."""
        raise NotImplementedError

    def certificate_radius_m(self, point_m: np.ndarray, t_s: float, direction=None) -> float:
        """r with (q - centre_m) . d <= r for every q in the set at t_s (d the escape's unit
        direction; None: any direction): the e2 certificate (planner.plan_emergency) bounds the
        leader's progress along d by r + v_L,max (t - t_s), the leader being in the set at t_s
        and no faster than v_L,max after. For a ball about centre_m this is its radius,
        |p - c| - dist(p, set) for p outside it, whatever d."""
        p = np.asarray(point_m, dtype=float)
        d = float(self.distance(p[None], np.array([t_s]))[0])
        return max(float(np.linalg.norm(p - np.asarray(self.centre_m, dtype=float))) - d, 0.0)

    def nearest_centre_m(self, point_m: np.ndarray, t_s: float) -> np.ndarray:
        """The centre whose radial the escape cone is aimed along: the ball's own centre."""
        return np.asarray(self.centre_m, dtype=float)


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
    directional_support = True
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
        d_speed, d_acc, _ = self._ball_distances(points_m, t_s)
        return np.maximum(np.maximum(d_speed, d_acc), 0.0)

    def _ball_distances(self, points_m, t_s):
        """(signed distance to the speed ball, to the acceleration ball, that ball's centre)."""
        pts = np.atleast_2d(points_m)
        tau = np.maximum(np.asarray(t_s, dtype=float) - self.sample_time_s, 0.0)
        d_speed = np.linalg.norm(pts - self.centre_m, axis=-1) - self.speed_radius(tau)
        centre = self.centre_m + self.acc_centre_offset(tau)
        d_acc = np.linalg.norm(pts - centre, axis=-1) - self.acc_radius(tau)
        return d_speed, d_acc, centre

    def certificate_radius_m(self, point_m: np.ndarray, t_s: float, direction=None) -> float:
        """The intersection's support along d about c: min(speed radius, tau v_s . d + acc radius)
        (each ball bounds (q - c) . d for q in it, so the smaller bounds the intersection), and
        the speed ball's radius for any direction. Not |p - c| - dist(p, set): where the
        acceleration ball binds, that is smaller than the set's support away from p (red team:
        r3-accel-ball-head-on, a certified escape came 0.135 m from the set 0.44 s later,
        s_bar + eps 0.6 m). With the support, a first e2 fired at s_bar + e_bar from the
        acceleration ball certifies along that ball's radial exactly as from a speed ball."""
        # (on symbols too: proofs/accel_ball.py reads it)
        tau = _max(t_s - self.sample_time_s, 0.0)
        r_speed = self.speed_radius(tau)
        if direction is None:
            return r_speed
        along = sum(v * u for v, u in zip(self.velocity_mps, direction, strict=True))
        return _min(r_speed, tau * along + self.acc_radius(tau))

    def nearest_centre_m(self, point_m: np.ndarray, t_s: float) -> np.ndarray:
        """The centre of the ball that binds at p (the one whose distance the set reports):
        the escape cone is aimed along its radial, where the support certifies at a first e2."""
        d_speed, d_acc, centre = self._ball_distances(np.asarray(point_m, dtype=float)[None],
                                                      np.array([float(t_s)]))
        return centre[0] if d_acc[0] > d_speed[0] else np.asarray(self.centre_m, dtype=float)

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


def _min(a, b):
    """min() for floats, sympy.Min for the prover's symbols."""
    if _is_symbolic(a, b):
        import sympy as sp

        return sp.Min(a, b)
    return min(a, b)


def _norm(v):
    """|v| as a float, or as a sympy expression when v holds symbols."""
    xs = list(np.asarray(v, dtype=object).ravel())
    if _is_symbolic(*xs):
        import sympy as sp

        return sp.sqrt(sum(x * x for x in xs))
    return float(np.linalg.norm(np.asarray(v, dtype=float)))
