"""Vehicle models behind one interface: reference in, actual motion out (ENU).

The point mass is a double integrator with flatness feed-forward a = w''(t): from
matching initial conditions it follows any reference exactly, so its tracking
error bound is 0 m. A quadrotor model (later) returns its own motion and a
nonzero bound, which the safety argument adds to s_bar (spec
safety.tracking_error_bound_m).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .trajectory import Trajectory

__all__ = ["Vehicle", "PointMass", "BoundReport", "QuadrotorVehicle", "QuadrotorSim", "SampledMotion",
           "AccelLimits", "derived_accel_limits", "static_accel_limits", "parse_vehicle",
           "check_vehicle_limits", "effective_tracking_error_m", "escape_tracking_error_m", "VEHICLES",
           "family_escape_tracking_error_m", "monitor_tracking_error_m", "flown_escape_tracking_error_m",
           "threshold_tracking_error",
           "log_plan_feasibility",
           "quadrotor_trace_columns", "quadrotor_summary",
           "check_plan", "flyable_check",
           "MotionReference", "FlownLeader", "leader_deviation_bound_m", "fly_leader",
           "LeaderBound", "leader_bound", "leader_turn", "leader_turn_figures", "LEADER_TURNS_DEG",
           "LEADER_ZIGZAG_DWELLS_T", "leader_turn_sequence", "leader_filter_width_s",
           "leader_flown_reference"]


@dataclass(frozen=True)
class BoundReport:
    max_speed_mps: float
    max_accel_mps2: float
    within_bounds: bool


class Vehicle:
    """Interface: the motion the vehicle really performs for a reference."""

    tracking_error_bound_m: float = 0.0

    def track(self, reference: Trajectory) -> Trajectory:
        raise NotImplementedError

    def check(self, motion: Trajectory, t0_s: float, t1_s: float) -> BoundReport:
        raise NotImplementedError


@dataclass(frozen=True)
class PointMass(Vehicle):
    v_max_mps: float
    a_max_mps2: float
    tracking_error_bound_m: float = 0.0

    def track(self, reference: Trajectory) -> Trajectory:
        return reference  # exact tracking with feed-forward a = w''

    def check(self, motion: Trajectory, t0_s: float, t1_s: float, dt_s: float = 1e-3) -> BoundReport:
        ts = np.arange(t0_s, t1_s + dt_s / 2, dt_s)
        v = float(np.max(np.linalg.norm(motion.velocity(ts), axis=1)))
        a = float(np.max(np.linalg.norm(motion.acceleration(ts), axis=1)))
        ok = v <= self.v_max_mps * (1 + 1e-6) and a <= self.a_max_mps2 * (1 + 1e-6)
        return BoundReport(v, a, ok)


# --------------------------------------------------------------------------- quadrotor

@dataclass(frozen=True)
class AccelLimits:
    """What the limits allow (m/s^2); the point-mass a_max of a quadrotor follower is `planner`."""

    horizontal_static_mps2: float  # min(g tan tilt_max, sqrt((F_max/m)^2 - g^2)): level flight
    ball_static_mps2: float  # |a| <= A in every direction (vertical too): much smaller
    planner_mps2: float  # largest a_max whose e2 escapes (C^4 ramps) stay within the limits
    v_max_mps: float

    def report(self) -> str:
        return (f"a_max derived: {self.planner_mps2:.3f} m/s^2 for the planner (escapes at v_max "
                f"{self.v_max_mps:g} m/s feasible by flatness); static limits: horizontal "
                f"{self.horizontal_static_mps2:.3f}, any direction {self.ball_static_mps2:.3f} m/s^2")


def static_accel_limits(p) -> tuple[float, float]:
    """(horizontal, ball) acceleration bounds from tilt and thrust alone (see proofs/README)."""
    from .quadrotor import G_MPS2, thrust_max_n

    g = G_MPS2
    fmax = thrust_max_n(p) / p.mass_kg
    fmin = 4.0 * p.k_thrust * p.n_min_rps**2 / p.mass_kg
    th = np.radians(p.tilt_max_deg)
    horizontal = min(g * np.tan(th), float(np.sqrt(max(fmax**2 - g**2, 0.0))))
    # a + g e_z must lie in the cone of half-angle tilt_max and fmin <= |a + g e_z| <= fmax for
    # every |a| <= A: the largest ball about g e_z inside that set.
    ball = min(g * np.sin(np.pi / 2 - th), fmax - g, g - fmin)
    return float(horizontal), float(max(ball, 0.0))


def derived_accel_limits(p, v_max_mps: float) -> AccelLimits:
    return _derived_cached(p.key(), p, float(v_max_mps))


@lru_cache(maxsize=64)
def _derived_cached(key: tuple, p, v_max_mps: float) -> AccelLimits:
    """The largest planner a_max for which every plan of the escape family is feasible.

    The e2 ramp lasts T = 2 v_max S'_max / a_max, so a larger a_max also means more jerk
    and snap, i.e. more torque: the rotor limits bind before the tilt limit does. Bisection
    (to 0.01 m/s^2, rounded down) on the flatness check of model/flatness.py.
    """
    from .controller import escape_family
    from .flatness import plan_feasible

    horizontal, ball = static_accel_limits(p)

    def ok(a: float) -> bool:
        return all(plan_feasible(tr, 0.3, 0.4 + 2 * v_max_mps * 2.4609375 / a, p, 0.002).feasible
                   for tr in escape_family(v_max_mps, a))

    lo, hi = 0.0, horizontal
    if ok(hi):
        lo = hi
    while hi - lo > 1e-2:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return AccelLimits(horizontal, ball, float(np.floor(lo * 100.0) / 100.0), float(v_max_mps))


class SampledMotion(Trajectory):
    """The flown motion, sampled at the controller ticks (cubic Hermite position, linear v, a)."""

    def __init__(self, ts: np.ndarray, states: np.ndarray, accel: np.ndarray) -> None:
        self.ts, self.states, self.accel = ts, states, accel

    def _derivative(self, t: np.ndarray, order: int) -> np.ndarray:
        ts, X = self.ts, self.states
        if order == 1:
            return np.stack([np.interp(t, ts, X[:, 3 + k]) for k in range(3)], axis=1)
        if order == 2:
            return np.stack([np.interp(t, ts, self.accel[:, k]) for k in range(3)], axis=1)
        if order > 2:
            return np.zeros((len(t), 3))
        i = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, len(ts) - 2)
        h = ts[i + 1] - ts[i]
        s = np.clip((t - ts[i]) / h, 0.0, 1.0)[:, None]
        p0, p1, v0, v1 = X[i, 0:3], X[i + 1, 0:3], X[i, 3:6], X[i + 1, 3:6]
        h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
        return h00 * p0 + h10 * h[:, None] * v0 + h01 * p1 + h11 * h[:, None] * v1

    def column(self, t: np.ndarray, k: int) -> np.ndarray:
        return np.interp(t, self.ts, self.states[:, k])


def _accelerations(p, states: np.ndarray, wind: np.ndarray) -> np.ndarray:
    from .quadrotor import G_MPS2

    q = states[:, 6:10] / np.linalg.norm(states[:, 6:10], axis=1, keepdims=True)
    w, x, y, z = q.T
    zb = np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], axis=1)
    F = p.k_thrust * np.sum(states[:, 13:17] ** 2, axis=1)
    return (zb * F[:, None] + wind) / p.mass_kg - np.array([0.0, 0.0, G_MPS2])


class QuadrotorVehicle(Vehicle):
    """A quadrotor flying a reference that grows while the simulation runs (causal).

    `position(t)` integrates the closed loop forward to t (whole controller periods are
    committed; the rest of a period is integrated on a copy with the period's held
    command), so it may be queried at the current time while plans are still being
    appended to the reference after it.
    """

    def __init__(self, params, reference: Trajectory, t0_s: float = 0.0,
                 wind_n: np.ndarray | None = None) -> None:
        from .controller import design_controller, initial_state, kernel_args

        self.params, self.reference = params, reference
        self.wind = np.asarray(params.wind_force_n if wind_n is None else wind_n, dtype=float)
        self.design = design_controller(params)
        self.args = kernel_args(params, self.design, self.wind)
        self.dt = self.args[0]
        self.t0 = t0_s
        # a gust (spec gust_time_constant_s > 0): one force per controller period, fed to the kernel
        self.gust = None
        if params.gust_time_constant_s > 0.0 and wind_n is None:
            from .quadrotor import GustProcess

            self.gust = GustProcess(params, self.dt)
        x0 = initial_state(reference, t0_s, params)
        self._chunks: list[np.ndarray] = [x0[None]]
        self._x = x0
        self._k = 0  # ticks committed
        self.saturated_periods = 0

    @property
    def t_committed_s(self) -> float:
        return self.t0 + self._k * self.dt

    def advance(self, t_s: float) -> None:
        from .controller import fly_kernel, reference_table

        n = int(np.floor((t_s - self.t0) / self.dt + 1e-9)) - self._k
        if n <= 0:
            return
        ts = self.t0 + self.dt * (self._k + np.arange(n))
        ref = reference_table(self.reference, ts, self.params)
        if self.gust is not None:
            ref = np.hstack([ref, self.gust.rows(self._k, n)])
        states, sat = fly_kernel(self._x, *self.args[:2], ref, *self.args[2:])
        self.saturated_periods += int(sat)
        self._chunks.append(states)
        self._x = states[-1]
        self._k += n

    def position(self, t_s: float) -> np.ndarray:
        return self._state_at(t_s)[0:3].copy()

    def measured_state(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity and acceleration (thrust along the body z axis, weight and
        wind) of the vehicle at t_s: the e2 escape starts there."""
        x = self._state_at(t_s)
        wind = self.wind if self.gust is None else self.gust.rows(self._k, 1)
        acc = _accelerations(self.params, x[None], wind)[0]
        return x[0:3].copy(), x[3:6].copy(), acc

    def _state_at(self, t_s: float) -> np.ndarray:
        from .controller import fly_kernel, reference_table

        self.advance(t_s)
        rest = t_s - self.t_committed_s
        if rest <= 1e-12:
            return self._x
        # the running period: its command is held, so integrate a copy for the remainder
        dt, sub, gains, consts, minv, lo, hi, tt = self.args
        ref = reference_table(self.reference, np.array([self.t_committed_s]), self.params)
        if self.gust is not None:
            ref = np.hstack([ref, self.gust.rows(self._k, 1)])
        frac_sub = max(int(np.ceil(sub * rest / dt)), 1)
        states, _ = fly_kernel(self._x, rest, frac_sub, ref, gains, consts, minv, lo, hi, tt)
        return states[-1]

    def escape_error_m(self, t_s: float, escape: Trajectory, window_s: float) -> float:
        """The tracking error, without wind, of this vehicle flying `escape` from t_s on, from the
        state it is really in (attitude, rates and rotors included): its closed loop integrated on
        a copy over window_s (the ramp and the settling after it), plus a bound on the rest
        (|e| + h* |e'| at the end: the free response of the outer loop, which is overdamped). The
        running period keeps the command of the plan in force; the escape's reference starts at the
        next controller tick at or after t_s. Deterministic: the e2 certificate of this escape
        needs no premise on the vehicle's residual, only the disturbance part added by the caller.
        Returns max(calm error, worst error under the constant winds of controller.wind_forces_n and
        the gusts of controller.gusty_flights less the linear disturbance part L1 x f_bar): the
        caller's calm + that part then covers the windy flights, which in saturated flight exceed
        it (the linear part alone under-counts)."""
        from .controller import fly_kernel, gusty_flights, kernel_args, reference_table, step_response_bound_s

        self.advance(t_s)
        tc, dt = self.t_committed_s, self.dt
        n = max(int(np.ceil(window_s / dt)), 2)
        ts = tc + dt * np.arange(n)
        new = ts >= t_s - 1e-12
        ref = np.empty((n, 15))
        ref[new] = reference_table(escape, ts[new], self.params)
        if (~new).any():
            ref[~new] = reference_table(self.reference, ts[~new], self.params)
        if not hasattr(self, "_calm_args"):
            from .controller import l1_gain_force_to_position, wind_forces_n

            self._calm_args = kernel_args(self.params, self.design, np.zeros(3))
            self._windy_args = [kernel_args(self.params, self.design, f) for f in wind_forces_n(self.params)]
            self._linear_dist_m = l1_gain_force_to_position(self.params) * self.params.disturbance_bound_n
        after = ts + dt
        keep = after >= t_s
        ref_p = escape.position(after[keep])
        ref_v = escape.velocity(np.array([after[-1]]))[0]
        h_peak_s = 0.5 * step_response_bound_s(self.params)

        def error(args: tuple, gust: np.ndarray | None = None) -> tuple[float, np.ndarray]:
            dt_, sub, gains, consts, minv, lo, hi, tt = args
            r = ref if gust is None else np.hstack([ref, gust])
            states, _ = fly_kernel(self._x, dt_, sub, r, gains, consts, minv, lo, hi, tt)
            e = states[keep, 0:3] - ref_p
            tail = float(np.linalg.norm(e[-1])) + h_peak_s * float(np.linalg.norm(states[-1, 3:6] - ref_v))
            # the error at the start of each period (what an error-aligned gust pushes along)
            starts = np.vstack([self._x[None, 0:3], states[:-1, 0:3]]) - ref[:, 0:3]
            return max(float(np.max(np.linalg.norm(e, axis=1))), tail), starts

        calm, calm_e = error(self._calm_args)
        # in saturated flight the wind's effect is not the linear part the caller adds
        # (proofs/README 12): fly the escape under each constant wind of norm f_bar too, and under
        # the gusts of controller.gusty_flights (session 9: a gust can do worse than any constant
        # wind), and return the windy worst less that part where it is larger, so that calm + part
        # covers them all
        windy = max((error(a)[0] for a in self._windy_args), default=0.0)
        gusts = gusty_flights(self.params, lambda W: error(self._calm_args, W), ts, calm_e, 0)
        windy = max([windy, *(g[0] for g in gusts)])
        return max(calm, windy - self._linear_dist_m)

    def samples(self) -> tuple[np.ndarray, np.ndarray]:
        X = np.vstack(self._chunks)
        self._chunks = [X]
        return self.t0 + self.dt * np.arange(len(X)), X

    def motion(self, t_end_s: float) -> SampledMotion:
        self.advance(t_end_s + self.dt)
        ts, X = self.samples()
        wind = self.wind
        if self.gust is not None:  # row k is the state after period k - 1: that period's force
            g = self.gust.rows(0, max(len(X) - 1, 1))
            wind = np.vstack([g[:1], g])[: len(X)]
        return SampledMotion(ts, X, _accelerations(self.params, X, wind))

    def track(self, reference: Trajectory) -> Trajectory:
        raise NotImplementedError("QuadrotorVehicle flies the reference it was built with: use motion()")


class QuadrotorSim:
    """A stand-alone quadrotor for a real-time driver: `step(dt, setpoint)` (ENU).

    The setpoint is position, velocity and acceleration (jerk and snap zero, as a MAVLink
    position target carries): the controller's feed-forward is then the thrust and
    attitude for that acceleration, with zero rate feed-forward.
    """

    def __init__(self, params, position_m: np.ndarray, velocity_mps: np.ndarray | None = None,
                 wind_n: np.ndarray | None = None) -> None:
        from .controller import design_controller, kernel_args
        from .quadrotor import hover_state

        self.params = params
        self.wind = np.asarray(params.wind_force_n if wind_n is None else wind_n, dtype=float)
        self.args = kernel_args(params, design_controller(params), self.wind)
        self.state = hover_state(params, np.asarray(position_m, dtype=float), velocity_mps)
        self.t_s = 0.0
        self._carry = 0.0

    def step(self, dt_s: float, position_m, velocity_mps=(0.0, 0.0, 0.0),
             accel_mps2=(0.0, 0.0, 0.0)) -> np.ndarray:
        """Advance dt_s (whole controller periods; a remainder carries to the next call)."""
        from .controller import REF_COLUMNS, fly_kernel

        per = self.args[0]
        self._carry += dt_s
        n = int(np.floor(self._carry / per + 1e-9))
        if n > 0:
            ref = np.zeros((n, REF_COLUMNS))
            ref[:, 0:3], ref[:, 3:6], ref[:, 6:9] = position_m, velocity_mps, accel_mps2
            states, _ = fly_kernel(self.state, per, self.args[1], ref, *self.args[2:])
            self.state = states[-1]
            self._carry -= n * per
            self.t_s += n * per
        return self.state.copy()

    @property
    def position_m(self) -> np.ndarray:
        return self.state[0:3].copy()

    @property
    def velocity_mps(self) -> np.ndarray:
        return self.state[3:6].copy()


# --------------------------------------------------------------------------- spec keys

VEHICLES = ("point_mass", "quadrotor")


def parse_vehicle(r, source: str):
    """`vehicle = "point_mass" | "quadrotor"` and the `quadrotor` sub-table of a follower/leader.

    r is the spec's table reader (model/spec.py `_Reader`). Returns (kind, QuadrotorParams or
    None). Errors name the key: negative mass, hover thrust above the rotor limit, a tilt
    limit >= 90 deg, ... are SpecErrors.
    """
    from .quadrotor import G_MPS2, QuadrotorParams
    from .reference_filter import REFERENCE_MODES
    from .spec import SpecError

    kind = r.get("vehicle", "str", "point_mass", choices=VEHICLES)
    qt = r.table("quadrotor", required=False)
    if qt is None:
        return kind, (QuadrotorParams() if kind == "quadrotor" else None)
    if kind != "quadrotor":
        raise SpecError(source, qt.prefix.rstrip("."), 'no table unless vehicle = "quadrotor"',
                        "a [quadrotor] table")
    d = QuadrotorParams()
    inertia = qt.get("inertia_kgm2", "vec3", d.inertia_kgm2)
    if not all(j > 0 for j in inertia):
        raise SpecError(source, qt.prefix + "inertia_kgm2", "three numbers > 0 (diagonal of J)",
                        list(inertia))
    params = QuadrotorParams(
        mass_kg=qt.get("mass_kg", "number", d.mass_kg, positive=True),
        k_thrust=qt.get("k_thrust", "number", d.k_thrust, positive=True),
        k_drag=qt.get("k_drag", "number", d.k_drag, positive=True),
        arm_m=qt.get("arm_m", "number", d.arm_m, positive=True),
        inertia_kgm2=tuple(inertia),
        n_min_rps=qt.get("n_min_rps", "number", d.n_min_rps, nonneg=True),
        n_max_rps=qt.get("n_max_rps", "number", d.n_max_rps, positive=True),
        tilt_max_deg=qt.get("tilt_max_deg", "number", d.tilt_max_deg, positive=True),
        motor_time_constant_s=qt.get("motor_time_constant_s", "number", 0.0, nonneg=True),
        wind_force_n=qt.get("wind_force_n", "vec3", d.wind_force_n),
        disturbance_bound_n=qt.get("disturbance_bound_n", "number", DEFAULT_DISTURBANCE_N, nonneg=True),
        controller_rate_hz=qt.get("controller_rate_hz", "number", d.controller_rate_hz, positive=True),
        integration_rate_hz=qt.get("integration_rate_hz", "number", d.integration_rate_hz, positive=True),
        gust_time_constant_s=qt.get("gust_time_constant_s", "number", 0.0, nonneg=True),
        gust_seed=qt.get("gust_seed", "int", 0, nonneg=True),
        # only a leader has a prefilter (for a follower the key is unknown, and named as such)
        **({"reference_smoothing": qt.get("reference", "str", d.reference_smoothing,
                                          choices=REFERENCE_MODES)} if r.prefix == "leader." else {}),
    )
    pre = qt.prefix
    if params.tilt_max_deg >= 90.0:
        raise SpecError(source, pre + "tilt_max_deg", "a number in (0, 90) degrees", params.tilt_max_deg)
    if params.n_min_rps >= params.n_max_rps:
        raise SpecError(source, pre + "n_min_rps", f"a number < n_max_rps = {params.n_max_rps:g}",
                        params.n_min_rps)
    weight = params.mass_kg * G_MPS2
    fmax = 4 * params.k_thrust * params.n_max_rps**2
    if fmax <= weight:
        raise SpecError(source, pre + "n_max_rps", f"a speed whose thrust 4 k_T n_max^2 exceeds the weight "
                        f"m g = {weight:.3f} N (found {fmax:.3f} N: the vehicle cannot hover)",
                        params.n_max_rps)
    if 4 * params.k_thrust * params.n_min_rps**2 >= weight:
        raise SpecError(source, pre + "n_min_rps", f"a speed whose thrust is below the weight {weight:.3f} N "
                        "(else the vehicle cannot hover or descend)", params.n_min_rps)
    if params.integration_rate_hz < params.controller_rate_hz or params.integration_rate_hz < 1000.0:
        raise SpecError(source, pre + "integration_rate_hz",
                        f">= max(1000, controller_rate_hz = {params.controller_rate_hz:g}) Hz",
                        params.integration_rate_hz)
    if params.gust_time_constant_s > 0.0 and params.disturbance_bound_n <= 0.0:
        raise SpecError(source, pre + "gust_time_constant_s", "0 (no gust) unless disturbance_bound_n > 0 "
                        "(the gust is clipped to that bound)", params.gust_time_constant_s)
    if float(np.linalg.norm(params.wind_force_n)) > params.disturbance_bound_n + 1e-12:
        raise SpecError(source, pre + "wind_force_n", f"a force of norm <= disturbance_bound_n = "
                        f"{params.disturbance_bound_n:g} N (the bound the tracking error covers)",
                        list(params.wind_force_n))
    qt.finish()
    return kind, params


# a light gust on a 1 kg vehicle (5 % of its weight): what eps covers unless the spec says otherwise
DEFAULT_DISTURBANCE_N = 0.5


def check_vehicle_limits(spec) -> None:
    """A quadrotor follower's a_max must be flyable: refuse a spec whose a_max exceeds the derived one."""
    from .spec import SpecError

    p = getattr(spec, "follower_quadrotor", None)
    if p is None:
        return
    lim = derived_accel_limits(p, spec.follower_v_max_mps)
    if spec.follower_a_max_mps2 > lim.planner_mps2 + 1e-9:
        raise SpecError(spec.source, "follower.a_max_mps2",
                        f"<= {lim.planner_mps2:.2f} m/s^2 (derived: the largest a_max whose e2 escape the "
                        f"quadrotor can fly within n in [{p.n_min_rps:g}, {p.n_max_rps:g}] rev/s and tilt "
                        f"<= {p.tilt_max_deg:g} deg (static bounds: horizontal "
                        f"{lim.horizontal_static_mps2:.2f}, any direction {lim.ball_static_mps2:.2f} m/s^2))",
                        spec.follower_a_max_mps2)


def effective_tracking_error_m(spec) -> float:
    """The tracking error bound the proof uses: the spec's number for point masses; with
    quadrotors the computed bounds (model/controller.py tracking_error_bound for the
    follower, leader_deviation_bound_m for the leader) summed, if larger."""
    p = getattr(spec, "follower_quadrotor", None)
    pl = getattr(spec, "leader_quadrotor", None)
    typed = float(spec.tracking_error_bound_m)
    if p is None and pl is None:
        return typed
    from .controller import tracking_error_bound

    eps_f = tracking_error_bound(p, spec.follower_v_max_mps, spec.follower_a_max_mps2).eps_m \
        if p is not None else 0.0
    eps_l = leader_deviation_bound_m(pl, spec.leader_v_max_mps) if pl is not None else 0.0
    return max(typed, eps_f + eps_l)


def escape_tracking_error_m(spec, accel_mps2: float, jerk_mps3: float = 0.0) -> float:
    """The tracking error the e2 certificate adds for an escape that starts while the follower
    accelerates at accel_mps2 with jerk jerk_mps3 (the escape's reference starts at zero
    acceleration, so the vehicle's attitude must swing from that acceleration's): the
    follower's *bound* for that state (controller.TrackingBound.bound_at_state: the outer
    loop's L1 gain x the residual bound of the table entry covering the state, plus the
    disturbance part; the flown family's worst case of that entry if it were larger), plus
    the leader's part, as in effective_tracking_error_m. The same standard as the threshold
    obligation's `bound` (threshold_tracking_error), for the state the vehicle is really in."""
    p = getattr(spec, "follower_quadrotor", None)
    if p is None:
        return effective_tracking_error_m(spec)
    from .controller import tracking_error_bound

    pl = getattr(spec, "leader_quadrotor", None)
    bound = tracking_error_bound(p, spec.follower_v_max_mps, spec.follower_a_max_mps2)
    eps_f = max(bound.bound_at_state(accel_mps2, jerk_mps3), bound.eps_at_state(accel_mps2, jerk_mps3))
    eps_l = leader_deviation_bound_m(pl, spec.leader_v_max_mps) if pl is not None else 0.0
    return max(float(spec.tracking_error_bound_m), eps_f + eps_l)


def flown_escape_tracking_error_m(spec, flown_no_wind_m: float) -> float:
    """The e2 certificate's tracking error for one planned escape whose calm flight from the
    vehicle's true state was integrated (QuadrotorVehicle.escape_error_m = flown_no_wind_m): that
    error plus the disturbance part (L1 gain x f_bar, the premise every eps figure shares), never
    below the bound from unaccelerated flight (so the runtime monitor, which adds that, never
    rejects a certified escape), plus the leader's eps_L (proofs/README 12, "the escape's own
    flight"). No table entry and no premise on the residual: the state and the escape are known.
    escape_error_m returns the calm error or, if larger, the worst error under the constant winds
    of norm f_bar and the 5 gusts of controller.gusty_flights less the linear part, so the sum
    covers the windy flights (saturated flight): a worst case over those, not a bound over every
    gust (proofs/README 12, "gusts")."""
    p = getattr(spec, "follower_quadrotor", None)
    if p is None:
        return effective_tracking_error_m(spec)
    from .controller import tracking_error_bound

    pl = getattr(spec, "leader_quadrotor", None)
    b = tracking_error_bound(p, spec.follower_v_max_mps, spec.follower_a_max_mps2)
    eps_f = max(b.disturbance_m + float(flown_no_wind_m), b.bound_at_state(0.0, 0.0))
    eps_l = leader_deviation_bound_m(pl, spec.leader_v_max_mps) if pl is not None else 0.0
    return max(float(spec.tracking_error_bound_m), eps_f + eps_l)


def family_escape_tracking_error_m(spec, accel_mps2: float, jerk_mps3: float = 0.0) -> float:
    """The flown escape family's worst case for that state (TrackingBound.eps_at_state), plus
    the leader's part: the figure the certificate used before it took the bound; reported
    beside the bound (threshold_tracking_error's `family_rest_m`)."""
    p = getattr(spec, "follower_quadrotor", None)
    if p is None:
        return effective_tracking_error_m(spec)
    from .controller import tracking_error_bound

    pl = getattr(spec, "leader_quadrotor", None)
    bound = tracking_error_bound(p, spec.follower_v_max_mps, spec.follower_a_max_mps2)
    eps_l = leader_deviation_bound_m(pl, spec.leader_v_max_mps) if pl is not None else 0.0
    return max(float(spec.tracking_error_bound_m), bound.eps_at_state(accel_mps2, jerk_mps3) + eps_l)


def monitor_tracking_error_m(spec) -> float:
    """The tracking error the runtime monitor (mavlink_bridge/monitor.py) adds to s_bar when it
    checks a setpoint's clearance from the prediction set: the typed number for a point mass;
    for a quadrotor the computed bound for an e2 from unaccelerated flight
    (TrackingBound.bound_at_state(0, 0)) plus the leader's part. Every e2 certificate adds at
    least this (escape_tracking_error_m is increasing in the state), and a plan in force
    between events keeps s_bar + e_bar >= s_bar + this, so the monitor checks a condition the
    automaton promises and never rejects a certified escape; a larger, state-blind figure (the
    threshold's worst case) would reject escapes certified for the state they start from."""
    typed = float(spec.tracking_error_bound_m)
    p = getattr(spec, "follower_quadrotor", None)
    pl = getattr(spec, "leader_quadrotor", None)
    if p is None and pl is None:
        return typed
    eps_f = 0.0
    if p is not None:
        from .controller import tracking_error_bound

        b = tracking_error_bound(p, spec.follower_v_max_mps, spec.follower_a_max_mps2)
        eps_f = b.bound_at_state(0.0, 0.0)
    eps_l = leader_deviation_bound_m(pl, spec.leader_v_max_mps) if pl is not None else 0.0
    return max(typed, eps_f + eps_l)


def threshold_tracking_error(spec) -> dict:
    """The tracking error the threshold obligation uses (ebar >= C + eps), with both figures:

    family_m: the worst flown error over the escape family (effective_tracking_error_m);
    bound_m: the bound over the signal class (TrackingBound.bound_m: the outer loop's L1 gain
    x the acceleration-residual bound, plus the disturbance part), plus the leader's part.
    The obligation uses the larger (the bound for every shipped quadrotor spec), `used_m`;
    the `_rest_m` figures are for an e2 from unaccelerated flight. Point masses: the typed
    number for all."""
    typed = float(spec.tracking_error_bound_m)
    p = getattr(spec, "follower_quadrotor", None)
    family, family_rest = effective_tracking_error_m(spec), family_escape_tracking_error_m(spec, 0.0)
    if p is None:
        bound, bound_rest, source = family, family_rest, "typed (spec safety.tracking_error_bound_m)"
    else:
        from .controller import tracking_error_bound

        pl = getattr(spec, "leader_quadrotor", None)
        b = tracking_error_bound(p, spec.follower_v_max_mps, spec.follower_a_max_mps2)
        eps_l = leader_deviation_bound_m(pl, spec.leader_v_max_mps) if pl is not None else 0.0
        bound = max(typed, b.bound_m + eps_l)
        bound_rest = max(typed, b.bound_at_state(0.0, 0.0) + eps_l)
        source = "bound" if bound >= family else "family"
    return {"used_m": max(bound, family), "family_m": family, "bound_m": bound,
            "used_rest_m": max(bound_rest, family_rest), "family_rest_m": family_rest,
            "bound_rest_m": bound_rest, "source": source}


def log_plan_feasibility(world, t_s: float, plan) -> None:
    """Check a plan being installed for the rotor and tilt limits (flatness) and log it.

    The window is the manoeuvre: an escape's ramp, an evasive plan until it rejoins the
    nominal path (at least 3 s). An infeasible plan is logged (kind "feasibility",
    feasible = false) and counted; it is still flown, with the controller saturating,
    because the automaton has no other candidate at that instant.
    """
    rep = check_plan(world.quadrotor, plan, t_s, world.spec.horizon_s)
    world.log(t_s, "feasibility", plan=plan.kind, **rep.as_dict())


def check_plan(params, plan, t_s: float, horizon_s: float):
    """plan_feasible over the manoeuvre's window: an escape's ramp, an evasive plan until it
    rejoins the nominal path (at least 3 s), within the horizon."""
    from .flatness import plan_feasible

    if plan.kind == "emergency":
        t1 = t_s + float(getattr(plan.trajectory, "ramp_s", 1.0)) + 0.2
    else:
        rejoin = plan.rejoin_time_s if np.isfinite(plan.rejoin_time_s) else t_s + 3.0
        t1 = max(rejoin, t_s + 3.0)
    return plan_feasible(plan.trajectory, t_s, max(min(t1, horizon_s), t_s + 0.05), params)


def flyable_check(params, horizon_s: float):
    """The planner's hook (PlannerLimits.flyable): reject candidates the rotors cannot fly."""
    return lambda plan, t_s: check_plan(params, plan, t_s, horizon_s).feasible


# --------------------------------------------------------------------------- outputs

def quadrotor_trace_columns(run, ts: np.ndarray) -> tuple[list[str], list[list[str]]]:
    """roll, pitch, yaw (deg, ZYX) and n_1..n_4 (rev/s) of a quadrotor follower at ts."""
    from .quadrotor import quats_to_euler_deg

    q = run.quadrotor
    if q is None:
        return [], [[] for _ in ts]
    m = q.motion(run.spec.horizon_s)
    quat = np.stack([m.column(ts, k) for k in range(6, 10)], axis=1)
    eul = quats_to_euler_deg(quat)
    rot = np.stack([m.column(ts, k) for k in range(13, 17)], axis=1)
    header = ["follower_roll_deg", "follower_pitch_deg", "follower_yaw_deg",
              "follower_n1_rps", "follower_n2_rps", "follower_n3_rps", "follower_n4_rps"]
    rows = [[*(f"{x:.4f}" for x in eul[k]), *(f"{x:.3f}" for x in rot[k])] for k in range(len(ts))]
    return header, rows


def quadrotor_summary(run) -> dict:
    """Peak rotor speeds, tilt and tracking error of a quadrotor follower (empty otherwise)."""
    from .controller import tracking_error_bound
    from .quadrotor import quats_to_euler_deg

    out = _leader_summary(run)
    q = run.quadrotor
    if q is None:
        return out
    spec, p = run.spec, q.params
    m = q.motion(spec.horizon_s)
    keep = m.ts <= spec.horizon_s + 1e-9
    X = m.states[keep]
    eul = quats_to_euler_deg(X[:, 6:10])
    ref = run.world.follower.executed.position(m.ts[keep])
    err = np.linalg.norm(X[:, 0:3] - ref, axis=1)
    bound = tracking_error_bound(p, spec.follower_v_max_mps, spec.follower_a_max_mps2)
    lim = derived_accel_limits(p, spec.follower_v_max_mps)
    checks = [ev for ev in run.events if ev["kind"] == "feasibility"]
    e2 = [ev["t"] for ev in run.events if ev["kind"] == "e2"]
    after = m.ts[keep] >= (e2[0] if e2 else np.inf)
    return {
        "follower_vehicle": "quadrotor",
        "follower_peak_rotor_rps": float(X[:, 13:17].max()),
        "follower_min_rotor_rps": float(X[:, 13:17].min()),
        "rotor_limits_rps": [p.n_min_rps, p.n_max_rps],
        "follower_peak_roll_deg": float(np.abs(eul[:, 0]).max()),
        "follower_peak_pitch_deg": float(np.abs(eul[:, 1]).max()),
        "tilt_limit_deg": p.tilt_max_deg,
        "follower_peak_rotor_after_e2_rps": float(X[after, 13:17].max()) if after.any() else None,
        "follower_peak_tilt_after_e2_deg": float(np.abs(eul[after, :2]).max()) if after.any() else None,
        "saturated_controller_periods": int(q.saturated_periods),
        "follower_max_tracking_error_m": float(err.max()),
        "tracking_error_bound_m": bound.eps_m,
        "tracking_error_bound_parts_m": {"disturbance": bound.disturbance_m, "residual": bound.residual_m,
                                         "windy_family": max(bound.family_wind_by_cut_m, default=0.0)},
        "derived_a_max_mps2": lim.planner_mps2,
        "plans_checked": len(checks),
        "plans_infeasible": sum(1 for ev in checks if not ev["feasible"]),
        "controller_rate_hz": p.controller_rate_hz,
        "integration_rate_hz": p.integration_rate_hz,
        **out,
    }


def _leader_summary(run) -> dict:
    flown = getattr(run, "leader_flown", None)
    if flown is None:
        return {}
    spec = run.spec
    ts = flown.ts[flown.ts <= spec.horizon_s + 1e-9]
    dev = np.linalg.norm(flown.position(ts) - run.world.leader.motion.positions(ts), axis=1)
    X = flown.states[: len(ts)]
    return {"leader_vehicle": "quadrotor",
            "leader_max_deviation_m": float(dev.max()),
            "leader_deviation_bound_m": leader_deviation_bound_m(spec.leader_quadrotor,
                                                                 spec.leader_v_max_mps),
            "leader_peak_rotor_rps": float(X[:, 13:17].max()),
            "leader_min_rotor_rps": float(X[:, 13:17].min())}


# --------------------------------------------------------------------------- quadrotor leader

class MotionReference(Trajectory):
    """A LeaderMotion (polyline legs, instant turns) as a reference: position and velocity;
    no acceleration feed-forward (the legs are straight, the turns are steps in velocity)."""

    def __init__(self, motion) -> None:
        self.motion = motion

    def _derivative(self, t: np.ndarray, order: int) -> np.ndarray:
        if order == 0:
            return self.motion.positions(t)
        if order == 1:
            return self._velocities(t)
        return np.zeros((len(t), 3))

    def _velocities(self, t: np.ndarray) -> np.ndarray:
        """LeaderMotion.velocity at each of t in one vectorised query (the same cases and the
        same arithmetic as the per-instant method: its plan's velocity up to the switch, then
        the new plan's, or the pursuit's backward difference over one grid step)."""
        m = self.motion
        t = np.asarray(t, dtype=float)
        out = np.asarray(m.plan.velocity(t), dtype=float).reshape(-1, 3).copy()
        after = t > m.switch_time_s
        if not after.any():
            return out
        ta = t[after]
        if m.pursuing:
            h = m.step_s
            back = np.maximum(ta - h, m.switch_time_s)
            out[after] = (m.positions(ta) - m.positions(back)) / h
        else:
            out[after] = m.new_plan.velocity(ta)
        return out


class FlownLeader:
    """The leader as flown by its quadrotor: positions() are the true ones; what it sends
    (position(), velocity(), communicated(), plan) is its reference, the LeaderMotion."""

    def __init__(self, motion, flown: SampledMotion) -> None:
        self._motion, self.flown = motion, flown

    def positions(self, ts: np.ndarray) -> np.ndarray:
        return self.flown.position(np.asarray(ts, dtype=float))

    def __getattr__(self, name: str):
        return getattr(self._motion, name)


# the leader's turns the premise of its bound is measured on (degrees; 0: a start from rest, -1: a stop)
LEADER_TURNS_DEG = (-1.0, 0.0, 45.0, 90.0, 135.0, 180.0)


def leader_turn(v_mps: float, turn_deg: float, heading_deg: float = 0.0, height_m: float = 1.0,
                t_turn_s: float = 1.0, v_after_mps: float | None = None) -> Trajectory:
    """A leader reference with one instant turn at t_turn_s: by turn_deg at speed v_mps (then
    v_after_mps), or a stop (turn_deg = -1), or a start from rest (turn_deg = 0)."""
    from .trajectory import Hold, Piecewise, Polyline

    h = math.radians(heading_deg)
    e = np.array([math.cos(h), math.sin(h), 0.0])
    p0 = np.array([0.0, 0.0, height_m])
    v1 = v_mps if v_after_mps is None else float(v_after_mps)
    if turn_deg == 0.0:
        pw = Piecewise(Hold(p0), -1.0)
        pw.append(t_turn_s, Polyline(np.stack([p0, p0 + e * 10.0 * v1]), v1, t_turn_s))
        return pw
    corner = p0 + e * v_mps * t_turn_s
    if turn_deg < 0.0:
        return Polyline(np.stack([p0, corner]), v_mps)
    a = h + math.radians(turn_deg)
    out = np.array([math.cos(a), math.sin(a), 0.0])
    first = Polyline(np.stack([p0, corner]), v_mps)
    pw = Piecewise(first, -1.0)
    pw.append(t_turn_s, Polyline(np.stack([corner, corner + out * 10.0 * v1]), v1, t_turn_s))
    return pw


def leader_turn_sequence(v_mps: float, turns_deg: tuple[float, ...], gaps_s: tuple[float, ...],
                         heading_deg: float = 0.0, height_m: float = 1.0) -> Trajectory:
    """A polyline at v_mps that turns by turns_deg[k] (signed, to the left) after gaps_s[k]."""
    from .trajectory import Polyline

    pts, h = [np.array([0.0, 0.0, height_m])], math.radians(heading_deg)
    for th, gap in zip((0.0, *turns_deg), (*gaps_s, 10.0), strict=True):
        h += math.radians(th)
        pts.append(pts[-1] + v_mps * gap * np.array([math.cos(h), math.sin(h), 0.0]))
    return Polyline(np.stack(pts), v_mps)


# the dwells (in box widths T) of the zig-zags the residual premise is measured on: around the
# smoothing's support 3T, where successive turns' smoothings overlap most (reversals every T were
# the worst flown at a width that saturates)
LEADER_ZIGZAG_DWELLS_T = (0.5, 1.0, 2.0, 3.0)


def leader_cases(v_mps: float, width_s: float, height_m: float = 1.0) -> list[tuple[Trajectory, float]]:
    """The sent references the premise of eps_L (the smoothed loop's residual) is measured on: one
    instant turn of each of LEADER_TURNS_DEG at v_mps, and six alternating turns of 90, 180 deg
    every d x T for d in LEADER_ZIGZAG_DWELLS_T (T = the prefilter's box width); with the time of
    each one's last turn."""
    out = [(leader_turn(v_mps, th, height_m=height_m), 1.0) for th in LEADER_TURNS_DEG]
    for th in (90.0, 180.0):
        for d in LEADER_ZIGZAG_DWELLS_T:
            gaps = (1.0,) + (d * width_s,) * 5
            out.append((leader_turn_sequence(v_mps, tuple(th * (-1) ** k for k in range(6)), gaps,
                                             height_m=height_m), sum(gaps)))
    return out


def leader_filter_width_s(p, v_max_mps: float) -> float:
    """The box width T of the leader's prefilter: the least one whose smoothings of every
    reference with |w'| <= v_L,max are within the rotor and tilt limits by the derived bound
    (model/reference_filter.py class_feasible; proofs/README 12, eps_L derived)."""
    return _width_cached((p.key(), float(v_max_mps)), p, float(v_max_mps))


@lru_cache(maxsize=32)
def _width_cached(key: tuple, p, v_max_mps: float) -> float:
    from .reference_filter import smallest_width_s

    return smallest_width_s(p, v_max_mps)


def leader_flown_reference(p, v_max_mps: float, sent: Trajectory, t_end_s: float = math.inf) -> Trajectory:
    """What the quadrotor leader's controller flies for the reference it sends: the three-box
    smoothing of width leader_filter_width_s (held past t_end_s), centred or causal as
    p.reference_smoothing says."""
    from .reference_filter import BoxSmoothed

    return BoxSmoothed(sent, leader_filter_width_s(p, v_max_mps), t_end_s, p.reference_smoothing)


@dataclass(frozen=True)
class LeaderBound:
    """eps_L = disturbance + lag + residual (proofs/README 12): the bound on the distance of a
    quadrotor leader from the reference it sends, for every reference with |w'| <= v_L,max (any
    turns, any dwell: Assumption 1 and nothing more)."""

    eps_m: float
    disturbance_m: float  # L1 gain force -> position of the linear closed loop x f_bar
    lag_m: float  # |w~ - w| <= v_L (13/32 T + h/2) centred, v_L (1.5 T + 1.5 h) causal (derived)
    residual_m: float  # ||h||_1 x delta_bar: the smoothed loop's unrealised acceleration
    width_s: float  # the prefilter's box width T (derived from the rotor and tilt limits)
    accel_mps2: float  # the smoothings' derived bounds (any sent reference)
    jerk_mps3: float
    snap_mps4: float
    rotor_range_rps: tuple[float, float]  # the derived feed-forward rotor range over that class
    delta_bar_mps2: float  # max(measured, derived J dt): the premise on delta
    delta_measured_mps2: float  # sup |delta| flown over the cases (the measured premise)
    delta_zoh_mps2: float  # J_max dt: the held feed-forward's part (derived)
    flown_m: float  # the worst distance from the sent reference flown over the cases (no wind)
    cases: int
    saturated_periods: int  # over the cases (0: the derived feasibility shows in flight)
    mode: str = "centred"  # the prefilter: "centred" (previews 1.5 T) or "causal" (the past only)

    def report(self) -> str:
        lo, hi = self.rotor_range_rps
        return (f"eps_L = {self.eps_m:.4f} m = disturbance {self.disturbance_m:.4f} + lag {self.lag_m:.4f} "
                f"(derived: the {self.mode} prefilter, T = {self.width_s:.3f} s, for every sent reference "
                f"with |v| <= v_L,max, any turns and dwell) + residual {self.residual_m:.4f} (||h||_1 x "
                f"delta_bar {self.delta_bar_mps2:.4f} m/s^2 = max(measured {self.delta_measured_mps2:.4f} "
                f"over {self.cases} turn cases: the measured premise, derived J dt "
                f"{self.delta_zoh_mps2:.4f})); "
                f"the smoothings: |a| <= {self.accel_mps2:.3f} m/s^2, |j| <= {self.jerk_mps3:.2f} m/s^3, "
                f"|s| <= {self.snap_mps4:.2f} m/s^4, feed-forward rotors within [{lo:.1f}, {hi:.1f}] rev/s "
                f"(derived); worst flown {self.flown_m:.4f} m, {self.saturated_periods} saturated periods")


def leader_turn_figures(p, ref: Trajectory, v_max_mps: float, t1_s: float = 4.0) -> tuple[float, float, int]:
    """(worst distance from the sent ref, sup |delta|, saturated periods) of the leader's closed loop
    flying the smoothing of ref from 0 to t1 without wind."""
    from .controller import accel_residual, fly

    flown = leader_flown_reference(p, v_max_mps, ref)
    ts, X, sat = fly(flown, 0.0, t1_s, p, wind_n=np.zeros(3))
    err = float(np.max(np.linalg.norm(X[:, :3] - ref.position(ts), axis=1)))
    return err, float(np.max(accel_residual(flown, ts, X, p))), int(sat)


@lru_cache(maxsize=32)
def _leader_bound_cached(key: tuple, p, v_mps: float) -> LeaderBound:
    from .controller import l1_gain_force_to_position, outer_error_l1_gain_s2
    from .reference_filter import class_rotor_bounds, smoothed_bounds

    T = leader_filter_width_s(p, v_mps)
    sb = smoothed_bounds(v_mps, T, p.reference_smoothing)
    rb = class_rotor_bounds(p, sb["accel_mps2"], sb["jerk_mps3"], sb["snap_mps4"])
    # each case until its last turn's smoothing (support 3T) has settled for 1 s
    figs = [leader_turn_figures(p, ref, v_mps, t_last + 3.0 * T + 1.0)
            for ref, t_last in leader_cases(v_mps, T)]
    dist = l1_gain_force_to_position(p) * p.disturbance_bound_n
    measured = max(d for _, d, _ in figs)
    zoh = sb["jerk_mps3"] / p.controller_rate_hz
    delta_bar = max(measured, zoh)
    res = outer_error_l1_gain_s2(p) * delta_bar
    rng = (math.sqrt(max(rb["n_min_sq"], 0.0)), math.sqrt(max(rb["n_max_sq"], 0.0)))
    return LeaderBound(dist + sb["lag_m"] + res, dist, sb["lag_m"], res, T, sb["accel_mps2"],
                       sb["jerk_mps3"], sb["snap_mps4"], rng, delta_bar, measured, zoh,
                       max(e for e, _, _ in figs), len(figs), sum(s for _, _, s in figs),
                       p.reference_smoothing)


def leader_bound(p, v_max_mps: float) -> LeaderBound:
    """The parts of eps_L for a quadrotor leader (parameters p) at v_L,max (cached)."""
    return _leader_bound_cached((p.key(), float(v_max_mps)), p, float(v_max_mps))


def leader_deviation_bound_m(p, v_max_mps: float) -> float:
    """How far a quadrotor leader is from what it sends, w (|w'| <= v_L,max, turns instant): it
    flies w~, the prefilter's smoothing of w, with full feed-forward, so p - w = (p - w~) + (w~ - w):
    |w~ - w| <= the derived lag, and e = p - w~ obeys e'' + K_d e' + K_p e = delta exactly, so
    |e| <= ||h||_1 sup |delta| (delta_bar: the measured premise on the smoothed class, at least the
    derived J dt) + the disturbance part (L1 gain of the linear loop x f_bar). Enters the threshold
    like the follower's eps."""
    return leader_bound(p, v_max_mps).eps_m


def fly_leader(spec, motion) -> SampledMotion:
    """Integrate the leader's quadrotor along its real motion to the horizon (after the run:
    nothing in the automaton reads the leader's true position)."""
    p = spec.leader_quadrotor
    ref = leader_flown_reference(p, spec.leader_v_max_mps, MotionReference(motion), spec.horizon_s)
    veh = QuadrotorVehicle(p, ref)
    return veh.motion(spec.horizon_s)
