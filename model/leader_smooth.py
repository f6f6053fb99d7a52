"""A leader within an acceleration bound a_L (ENU, metres, seconds): the adversary of the
accel_ball premise, a sweep leader (proofs/coverage.py, the "a_L leader" dimension) and the red
team's (bench/redteam.py).

The instant turns of model/leader.py (switch, pursuit) are outside a premise that bounds the
leader's acceleration; these manoeuvres respect |a| <= a_L and |v| <= v_L,max everywhere.
A sweep names one by a LeaderMotionSpec whose policy is "smooth-<manoeuvre>" (SWEEP_MANOEUVRES),
its path's speed_mps the speed it flies at and heading_deg, for a turn, the signed angle turned
(positive: to the left, about +z); `smooth_from_spec` builds it, as leader_from_spec builds the
others.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from .leader import LeaderMotion
from .spec import LeaderMotionSpec, Spec
from .trajectory import Trajectory

__all__ = ["SmoothLeader", "SWEEP_MANOEUVRES", "smooth_from_spec", "is_smooth", "SMOOTH_STEP_S"]

# The grid step of a sweep's a_L leader: piecewise-constant acceleration per 5 ms (exact between
# nodes), the red team's step.
SMOOTH_STEP_S = 5e-3
# What each sweep manoeuvre is (SmoothLeader kind; see its _next_v):
SWEEP_MANOEUVRES: dict[str, str] = {
    "turn": "a-turn",          # rotate the velocity at |a| = a_L (constant speed) by heading_deg
    "brake": "a-brake",        # brake at a_L to a stop, stay there
    "brake-go": "a-brake-go",  # brake at a_L to a stop, then at a_L towards where the follower is then
    "speed-up": "a-speed-up",  # speed up (or slow down) at a_L along the plan's line to speed_mps
    "pursuit": "a-pursuit",    # steer at a_L towards the follower's current position at speed_mps
}


def is_smooth(motion: LeaderMotionSpec) -> bool:
    return motion.policy.startswith("smooth-")


class SmoothLeader(LeaderMotion):
    """A leader that respects an acceleration bound a_max (and v_max): its plan until t_dev, then
    a manoeuvre flown with piecewise-constant acceleration on a step_s grid, |a_j| <= a_max and
    |v_j| <= v_max at every node, exact between nodes (p = p_j + v_j dt + a_j dt^2 / 2, v = v_j +
    a_j dt), so position and velocity are continuous and |a| <= a_max everywhere (no jerk bound:
    the specs state none). Each step asks a desired velocity v_des of the manoeuvre and moves v
    towards it by at most a_max step_s, then into the speed ball (both convex: the projection
    never lengthens the step). A turn rotates v at the rate a_max / |v| instead (constant speed,
    the chord |dv| <= a_max step_s). It communicates its current tangent line, as the pursuing
    leader does (a straight plan: what the accel_ball set assumes of the plan).
    The grid grows lazily, as LeaderMotion's pursuit grid does: a node at t_j reads the follower
    at t_j only, so no later position of the follower is asked than the simulator has flown."""

    def __init__(self, plan, t_dev_s: float, kind: str, a_max_mps2: float, v_max_mps: float,
                 follower_position=None, *, speed_mps: float | None = None, turn_rad: float = math.pi,
                 axis=(0.0, 0.0, 1.0), aim_m=None, lead_s: float = 0.0, target_speed_mps: float = 0.0,
                 step_s: float = 5e-3) -> None:
        super().__init__(plan, t_dev_s, pursuit_speed_mps=v_max_mps, follower_position=follower_position,
                         step_s=step_s)
        self.kind, self.a_max, self.v_max = kind, float(a_max_mps2), float(v_max_mps)
        self.speed = float(v_max_mps if speed_mps is None else min(speed_mps, v_max_mps))
        self.turn_left, self.axis = float(turn_rad), np.asarray(axis, float)
        self.aim = None if aim_m is None else np.asarray(aim_m, float)
        self.lead_s, self.target_speed = float(lead_s), float(target_speed_mps)
        p0 = np.asarray(plan.position(t_dev_s), float)
        v0 = np.asarray(plan.velocity(t_dev_s), float)
        self._t, self._p, self._v, self._a = [float(t_dev_s)], [p0], [v0], []
        self._stopped = False  # a-brake-go: the stop reached, the go phase on

    def _target(self, t: float) -> np.ndarray:
        f = self.follower_position
        p = np.asarray(f(t), float)
        if self.lead_s > 0:
            back = max(t - 0.05, 0.0)
            p = p + (p - np.asarray(f(back), float)) / max(t - back, 1e-9) * self.lead_s
        return p

    def _toward(self, p: np.ndarray, q: np.ndarray, speed: float) -> np.ndarray:
        d = q - p
        n = float(np.linalg.norm(d))
        return d / n * speed if n > 1e-9 else np.zeros(3)

    def _next_v(self, t: float, p: np.ndarray, v: np.ndarray) -> np.ndarray:
        h, k = self.step_s, self.kind
        speed = float(np.linalg.norm(v))
        if k == "a-turn" and self.turn_left > 0 and speed > 1e-9:
            w = min(self.a_max / speed * h, self.turn_left)  # rotation angle this step
            self.turn_left -= w
            ax = self.axis - (self.axis @ v) / speed**2 * v  # the axis made normal to v
            ax = ax / max(float(np.linalg.norm(ax)), 1e-12)
            return v * math.cos(w) + np.cross(ax, v) * math.sin(w)
        if k in ("a-pursuit", "a-lead-pursuit"):
            want = self._toward(p, self._target(t), self.speed)
        elif k == "a-intercept":
            want = self._toward(p, self.aim, self.speed)
        elif k == "a-brake":
            want = v / speed * min(self.target_speed, speed) if speed > 1e-9 else np.zeros(3)
        elif k == "a-speed-up":
            want = v / speed * self.speed if speed > 1e-9 or self.aim is None else \
                self._toward(p, self.aim, self.speed)
        elif k == "a-brake-go":
            if not self._stopped and speed < 1e-6:
                self._stopped = True
                if self.aim is None:  # go for where the follower is when the leader has stopped
                    self.aim = np.asarray(self.follower_position(t), float)
            want = self._toward(p, self.aim, self.speed) if self._stopped else np.zeros(3)
        else:
            want = v
        dv = want - v
        n = float(np.linalg.norm(dv))
        if n > self.a_max * h:
            dv = dv * (self.a_max * h / n)
        out = v + dv
        s = float(np.linalg.norm(out))
        return out * (self.v_max / s) if s > self.v_max else out

    def _grow(self, t: float) -> None:
        h = self.step_s
        while self._t[-1] < t:
            tj, pj, vj = self._t[-1], self._p[-1], self._v[-1]
            vn = self._next_v(tj, pj, vj)
            a = (vn - vj) / h
            self._a.append(a)
            self._t.append(tj + h)
            self._p.append(pj + vj * h + 0.5 * a * h * h)
            self._v.append(vn)

    def _state(self, ts: np.ndarray, order: int) -> np.ndarray:
        self._grow(float(ts.max()))
        t = np.asarray(self._t)
        j = np.clip(np.searchsorted(t, ts, side="right") - 1, 0, len(self._a) - 1)
        dt = (ts - t[j])[:, None]
        a, v = np.asarray(self._a)[j], np.asarray(self._v)[j]
        return v + a * dt if order == 1 else np.asarray(self._p)[j] + v * dt + 0.5 * a * dt * dt

    def positions(self, ts: np.ndarray) -> np.ndarray:
        ts = np.asarray(ts, dtype=float)
        out = self.plan.position(ts)
        after = ts > self.switch_time_s
        if after.any():
            out[after] = self._state(ts[after], 0)
        return out

    def velocity(self, t: float) -> np.ndarray:
        if t <= self.switch_time_s:
            return self.plan.velocity(t)
        return self._state(np.array([float(t)]), 1)[0]

    def velocities(self, ts: np.ndarray) -> np.ndarray:
        ts = np.asarray(ts, dtype=float)
        out = np.asarray(self.plan.velocity(ts), dtype=float).reshape(-1, 3).copy()
        after = ts > self.switch_time_s
        if after.any():
            out[after] = self._state(ts[after], 1)
        return out

    def node_velocities(self) -> np.ndarray:
        """The velocity at every grid node flown so far (for tests: a brake reaches rest)."""
        return np.asarray(self._v).reshape(-1, 3)

    def accelerations(self) -> np.ndarray:
        """The acceleration of every grid step flown so far (for tests: |a| <= a_max)."""
        return np.asarray(self._a).reshape(-1, 3)


def smooth_from_spec(spec: Spec, plan: Trajectory, motion: LeaderMotionSpec,
                     follower_position: Callable[[float], np.ndarray] | None = None) -> SmoothLeader:
    """The a_L leader a sweep names (policy "smooth-<manoeuvre>"), at the spec's a_L and v_L,max."""
    name = motion.policy.removeprefix("smooth-")
    if name not in SWEEP_MANOEUVRES:
        raise ValueError(f"leader policy {motion.policy!r}: expected smooth- and one of "
                         f"{sorted(SWEEP_MANOEUVRES)}")
    if spec.leader_a_max_mps2 is None:
        raise ValueError(f"leader policy {motion.policy!r} needs the spec's leader.a_max_mps2")
    path = motion.path
    speed = spec.leader_v_max_mps if path is None else path.speed_mps
    turn = math.radians(path.heading_deg or 0.0) if path is not None else 0.0
    return SmoothLeader(plan, motion.switch_time_s, SWEEP_MANOEUVRES[name], spec.leader_a_max_mps2,
                        spec.leader_v_max_mps, follower_position, speed_mps=speed, turn_rad=abs(turn),
                        axis=(0.0, 0.0, 1.0 if turn >= 0 else -1.0), step_s=SMOOTH_STEP_S)
