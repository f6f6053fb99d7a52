"""The leader's real motion and the plan it communicates (ENU, metres, seconds).

ebca does not control the leader; it is the adversary. Three behaviours:
* ``plan``: follows the communicated plan;
* ``switch``: from switch_time_s on follows another path and communicates it
  (the paper's Section 6: a new heading at t = 1.5 s);
* ``pursuit``: from switch_time_s on heads for the follower's current position at
  its speed (worst case of Assumption 1), communicating its current straight line.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from .spec import PathSpec, Spec
from .trajectory import Polyline, Trajectory

__all__ = ["LeaderMotion", "path_trajectory", "leader_from_spec"]

_FAR_S = 1.0e4  # a heading path is a straight line this long (in seconds of travel)


def path_trajectory(path: PathSpec, start_m: np.ndarray, t0_s: float) -> Polyline:
    start = np.asarray(start_m, dtype=float)
    if path.heading_deg is not None:
        h = np.radians(path.heading_deg)
        end = start + path.speed_mps * _FAR_S * np.array([np.cos(h), np.sin(h), 0.0])
        pts = np.stack([start, end])
    else:
        pts = np.vstack([start, np.asarray(path.waypoints_m, dtype=float)])
    return Polyline(pts, path.speed_mps, t0_s)


class LeaderMotion:
    """Position of the real leader and the plan (id, curve) it would send at time t."""

    def __init__(self, plan: Trajectory, switch_time_s: float = np.inf,
                 new_plan: Trajectory | None = None, pursuit_speed_mps: float | None = None,
                 follower_position: Callable[[float], np.ndarray] | None = None,
                 step_s: float = 1e-3) -> None:
        self.plan = plan
        self.switch_time_s = switch_time_s
        self.new_plan = new_plan
        self.pursuit_speed_mps = pursuit_speed_mps
        self.follower_position = follower_position
        self.step_s = step_s
        # The pursuit grid (times, positions), grown in place (capacity doubles).
        self._gt = np.empty(0)
        self._gp = np.empty((0, 3))
        self._n = 0
        self._sends = 0

    @property
    def pursuing(self) -> bool:
        return self.pursuit_speed_mps is not None

    def _append(self, ts: np.ndarray, ps: np.ndarray) -> None:
        need = self._n + len(ts)
        if need > len(self._gt):
            cap = max(need, 2 * len(self._gt), 1024)
            gt, gp = np.empty(cap), np.empty((cap, 3))
            gt[:self._n], gp[:self._n] = self._gt[:self._n], self._gp[:self._n]
            self._gt, self._gp = gt, gp
        self._gt[self._n:need], self._gp[self._n:need] = ts, ps
        self._n = need

    def _targets(self, ts: np.ndarray) -> np.ndarray:
        """The follower's position at each of ts: one vectorised query where the source offers
        it (attribute `batch`), else one call per time."""
        batch = getattr(self.follower_position, "batch", None)
        if batch is not None:
            return np.asarray(batch(ts), dtype=float).reshape(len(ts), 3)
        return np.array([self.follower_position(float(x)) for x in ts], dtype=float).reshape(len(ts), 3)

    def _pursuit_to(self, t: float) -> None:
        """Extend the pursuit grid (step step_s) until it reaches t.

        The same recursion as one step at a time: p_{j+1} = p_j + (d/|d|) min(v h, |d|) with
        d the follower's position at t_j minus p_j, and t_{j+1} = t_j + h accumulated in the
        same order; only the follower's positions are fetched in one batch and the steps run
        on floats (|d| by math.sqrt instead of np.linalg.norm: equal up to one rounding).
        The grid ends where the step-by-step loop ended, so no position is queried later
        than before (the follower's future may still change)."""
        if self._n == 0:
            self._append(np.array([self.switch_time_s]), self.plan.position(self.switch_time_s)[None, :])
        last = float(self._gt[self._n - 1])
        if not last < t:
            return
        h = self.step_s
        times: list[float] = []
        tk = last
        while tk < t:
            tk = tk + h
            times.append(tk)
        targets = self._targets(np.array([last] + times[:-1]))
        px, py, pz = (float(v) for v in self._gp[self._n - 1])
        step = self.pursuit_speed_mps * h
        out: list[tuple[float, float, float]] = []
        sqrt = math.sqrt
        for tx, ty, tz in targets.tolist():
            dx, dy, dz = tx - px, ty - py, tz - pz
            n = sqrt(dx * dx + dy * dy + dz * dz)
            if n > 1e-12:
                m = min(step, n)
                px, py, pz = px + (dx / n) * m, py + (dy / n) * m, pz + (dz / n) * m
            out.append((px, py, pz))
        self._append(np.array(times), np.array(out))

    def positions(self, ts: np.ndarray) -> np.ndarray:
        ts = np.asarray(ts, dtype=float)
        out = self.plan.position(ts)
        after = ts > self.switch_time_s
        if not after.any():
            return out
        if self.pursuing:
            self._pursuit_to(float(ts.max()))
            gt, gp = self._gt[:self._n], self._gp[:self._n]
            for k in range(3):
                out[after, k] = np.interp(ts[after], gt, gp[:, k])
        else:
            out[after] = self.new_plan.position(ts[after])
        return out

    def position(self, t: float) -> np.ndarray:
        return self.positions(np.array([t]))[0]

    def velocity(self, t: float) -> np.ndarray:
        if t <= self.switch_time_s:
            return self.plan.velocity(t)
        if self.pursuing:
            h = self.step_s
            return (self.position(t) - self.position(max(t - h, self.switch_time_s))) / h
        return self.new_plan.velocity(t)

    def communicated(self, t: float) -> tuple[int, Trajectory]:
        """(plan id, plan) the leader sends at time t."""
        if t <= self.switch_time_s:
            return 0, self.plan
        if not self.pursuing:
            return 1, self.new_plan
        self._sends += 1
        p, v = self.position(t), self.velocity(t)
        speed = float(np.linalg.norm(v))
        if speed < 1e-9:
            return 1 + self._sends, Polyline(np.stack([p, p]), 1.0, t)
        line = Polyline(np.stack([p, p + v * _FAR_S]), speed, t)
        return 1 + self._sends, line


def leader_from_spec(spec: Spec, follower_position: Callable[[float], np.ndarray] | None = None,
                     ) -> LeaderMotion:
    start = np.asarray(spec.leader_start_m, dtype=float)
    plan = path_trajectory(spec.leader_plan, start, 0.0)
    m = spec.leader_motion
    if m.policy == "plan":
        return LeaderMotion(plan)
    if m.policy.startswith("smooth-"):  # an a_L leader of the sweep (model/leader_smooth.py)
        from .leader_smooth import smooth_from_spec

        return smooth_from_spec(spec, plan, m, follower_position)
    if m.policy == "switch":
        p_sw = plan.position(m.switch_time_s)
        return LeaderMotion(plan, m.switch_time_s, path_trajectory(m.path, p_sw, m.switch_time_s))
    return LeaderMotion(plan, m.switch_time_s, pursuit_speed_mps=m.path.speed_mps,
                        follower_position=follower_position)
