"""Scenario specification: TOML in, frozen dataclasses out, every field validated.

Errors name the file, the key path, what was expected and what was found
(`SpecError`); the CLI turns them into exit code 2 before anything is written.
Unknown keys are errors too, so a typo never silently falls back to a default.
The format is documented in spec/README.md. Units are in the key names; ENU frame.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

__all__ = [
    "SpecError",
    "PathSpec",
    "LeaderMotionSpec",
    "LossRule",
    "NetworkSpec",
    "PlannerSpec",
    "Spec",
    "load_spec",
    "parse_spec",
    "METHODS",
]

METHODS = ("earlier", "proposed")
POLICIES = ("plan", "switch", "pursuit")
MESSAGE_KINDS = ("request", "data", "ack", "nack")
SETS = ("speed_ball", "accel_ball")


class SpecError(ValueError):
    """A spec that cannot be used: says where, what was expected and what was found."""

    def __init__(self, source: str, key: str, expected: str, found: Any) -> None:
        self.source, self.key, self.expected, self.found = source, key, expected, found
        super().__init__(f"{source}: {key}: expected {expected}, found {found!r}")


@dataclass(frozen=True)
class PathSpec:
    """A leader path: straight from the start at a heading, or through waypoints."""

    speed_mps: float
    heading_deg: float | None = None
    waypoints_m: tuple[tuple[float, float, float], ...] = ()


@dataclass(frozen=True)
class LeaderMotionSpec:
    """What the leader really does: keep its plan, switch to another, or pursue."""

    policy: str = "plan"
    switch_time_s: float = math.inf
    path: PathSpec | None = None


@dataclass(frozen=True)
class LossRule:
    """Messages matching every given field are lost (nth counts matching messages from 1)."""

    kind: str | None = None
    direction: str | None = None  # "FL" (follower to leader) or "LF"
    nth: int | None = None
    sent_after_s: float = -math.inf
    sent_before_s: float = math.inf


@dataclass(frozen=True)
class NetworkSpec:
    """Delays tau = tau_c + bits / rate (tau_c only where a channel estimate is due)."""

    tau_c_s: float = 0.0
    rate_bps: float = math.inf
    tau_max_s: float = 0.0
    delta_max: int = 0
    jitter_s: float = 0.0
    loss_probability: float = 0.0
    seed: int = 0
    bits: dict[str, int] = field(
        default_factory=lambda: {"request": 64, "data": 2400, "ack": 64, "nack": 64}
    )
    losses: tuple[LossRule, ...] = ()
    recovery: str = "ack"  # "ack": Fig. 7 with acknowledgements; "nack": resend on request
    # "synchronised": the follower reads the leader's send stamp (age of data known);
    # "unsynchronised": it cannot, and bounds the age by the round trip (a reply) or by
    # tau_max(t) (data the leader sends on its own): then safety rests on tau_max.
    clock: str = "synchronised"
    radio: Any = None  # model.radio.RadioSpec: delays and losses from the distance
    estimator: Any = None  # model.estimator.EstimatorSettings: tau_max(t), delta_max(t) online

    def nominal_delay_s(self, kind: str, estimate: bool) -> float:
        return (self.tau_c_s if estimate else 0.0) + self.bits[kind] / self.rate_bps

    def worst_delay_s(self) -> float:
        """The largest one-way delay this channel can produce (what it really does, not
        what the follower believes): with a radio, the slowest decodable packet is sent at
        the rate of the SNR threshold, so the delay is bounded by tau_c + bits/R(snr_min)."""
        if self.radio is not None:
            from .radio import rate_bps

            return self.tau_c_s + max(self.bits.values()) / float(
                rate_bps(self.radio, self.radio.snr_min_db)) + self.radio.jitter_s
        return max(self.nominal_delay_s(k, True) for k in self.bits) + self.jitter_s

    @property
    def perfect(self) -> bool:
        return (
            self.tau_c_s == 0.0
            and math.isinf(self.rate_bps)
            and self.jitter_s == 0.0
            and self.loss_probability == 0.0
            and not self.losses
        )


@dataclass(frozen=True)
class PlannerSpec:
    evasive_accel_fraction: float = 0.5
    clearance_margin_m: float = 0.05
    emergency_poll_s: float = 0.3
    grid_dt_s: float = 0.05
    max_offset_m: float = 4.0
    min_replan_interval_s: float = 0.2


@dataclass(frozen=True)
class Spec:
    name: str
    source: str
    method: str
    horizon_s: float
    s_bar_m: float
    e_bar_m: float
    follower_start_m: tuple[float, float, float]
    follower_destination_m: tuple[float, float, float]
    follower_cruise_mps: float
    follower_v_max_mps: float
    follower_a_max_mps2: float
    follower_brake_mps2: float
    leader_start_m: tuple[float, float, float]
    leader_v_max_mps: float
    leader_plan: PathSpec
    leader_motion: LeaderMotionSpec
    network: NetworkSpec
    planner: PlannerSpec = PlannerSpec()
    description: str = ""
    deviation_tolerance_m: float = 0.05
    tracking_error_bound_m: float = 0.0
    min_event_spacing_s: float = 0.01
    prediction_set: str = "speed_ball"
    leader_a_max_mps2: float | None = None
    allow_assumption_violations: bool = False
    # Geofence (ENU, m): the ground the follower never goes below (None: no ground, the
    # default of a planar spec, a 2-D problem), its margin, an optional box.
    z_min_m: float | None = None
    ground_margin_m: float = 0.2
    geofence_min_m: tuple[float, float, float] | None = None
    geofence_max_m: tuple[float, float, float] | None = None

    def with_method(self, method: str) -> Spec:
        if method not in METHODS:
            raise SpecError(self.source, "scenario.method", f"one of {METHODS}", method)
        return replace(self, method=method)


class _Reader:
    """Typed access to a TOML table that records which keys were consumed."""

    def __init__(self, source: str, data: dict[str, Any], prefix: str = "") -> None:
        self.source, self.data, self.prefix = source, data, prefix
        self.used: set[str] = set()

    def _path(self, key: str) -> str:
        return f"{self.prefix}{key}"

    def table(self, key: str, required: bool = True) -> _Reader | None:
        self.used.add(key)
        if key not in self.data:
            if required:
                raise SpecError(self.source, self._path(key), "a table", "nothing")
            return None
        value = self.data[key]
        if not isinstance(value, dict):
            raise SpecError(self.source, self._path(key), "a table", value)
        return _Reader(self.source, value, self._path(key) + ".")

    def tables(self, key: str) -> list[_Reader]:
        self.used.add(key)
        value = self.data.get(key, [])
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            raise SpecError(self.source, self._path(key), "an array of tables", value)
        return [_Reader(self.source, v, f"{self._path(key)}[{i}].") for i, v in enumerate(value)]

    def get(self, key: str, kind: str, default: Any = ..., *, positive: bool = False,
            nonneg: bool = False, choices: tuple[str, ...] | None = None) -> Any:
        self.used.add(key)
        path = self._path(key)
        if key not in self.data:
            if default is ...:
                raise SpecError(self.source, path, _describe(kind, positive, nonneg, choices), "nothing")
            return default
        value = self.data[key]
        if kind == "number":
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise SpecError(self.source, path, "a number", value)
            value = float(value)
            if math.isnan(value):
                raise SpecError(self.source, path, "a number", value)
            if positive and not value > 0:
                raise SpecError(self.source, path, "a number > 0", value)
            if nonneg and not value >= 0:
                raise SpecError(self.source, path, "a number >= 0", value)
        elif kind == "int":
            if isinstance(value, bool) or not isinstance(value, int):
                raise SpecError(self.source, path, "an integer", value)
            if nonneg and value < 0:
                raise SpecError(self.source, path, "an integer >= 0", value)
            if positive and value <= 0:
                raise SpecError(self.source, path, "an integer > 0", value)
        elif kind == "str":
            if not isinstance(value, str):
                raise SpecError(self.source, path, "a string", value)
            if choices and value not in choices:
                raise SpecError(self.source, path, f"one of {', '.join(choices)}", value)
        elif kind == "bool":
            if not isinstance(value, bool):
                raise SpecError(self.source, path, "true or false", value)
        elif kind == "vec3":
            if (not isinstance(value, list) or len(value) != 3 or
                    not all(isinstance(x, int | float) and not isinstance(x, bool) for x in value)):
                raise SpecError(self.source, path, "[x, y, z] in metres (3 numbers)", value)
            value = tuple(float(x) for x in value)
        elif kind == "vec3list":
            if not isinstance(value, list) or len(value) < 1:
                raise SpecError(self.source, path, "a list of [x, y, z] points", value)
            pts = []
            for i, p in enumerate(value):
                if (not isinstance(p, list) or len(p) != 3 or
                        not all(isinstance(x, int | float) and not isinstance(x, bool) for x in p)):
                    raise SpecError(self.source, f"{path}[{i}]", "[x, y, z] in metres", p)
                pts.append(tuple(float(x) for x in p))
            value = tuple(pts)
        return value

    def finish(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            raise SpecError(
                self.source, self._path(unknown[0]), f"a known key (known: {', '.join(sorted(self.used))})",
                unknown[0],
            )


def _describe(kind: str, positive: bool, nonneg: bool, choices: tuple[str, ...] | None) -> str:
    if choices:
        return f"one of {', '.join(choices)}"
    base = {"number": "a number", "int": "an integer", "str": "a string", "bool": "true or false",
            "vec3": "[x, y, z] in metres", "vec3list": "a list of [x, y, z] points"}[kind]
    return base + (" > 0" if positive else " >= 0" if nonneg else "")


def _path_spec(r: _Reader) -> PathSpec:
    speed = r.get("speed_mps", "number", positive=True)
    heading = r.get("heading_deg", "number", None)
    waypoints = r.get("waypoints_m", "vec3list", ())
    if (heading is None) == (not waypoints):
        raise SpecError(r.source, r.prefix.rstrip("."), "exactly one of heading_deg or waypoints_m",
                        {k: r.data[k] for k in ("heading_deg", "waypoints_m") if k in r.data} or "neither")
    r.finish()
    return PathSpec(speed_mps=speed, heading_deg=heading, waypoints_m=waypoints)


def parse_spec(data: dict[str, Any], source: str = "<spec>") -> Spec:
    """Validate a parsed TOML document and build the Spec."""
    root = _Reader(source, data)
    sc = root.table("scenario")
    name = sc.get("name", "str")
    method = sc.get("method", "str", choices=METHODS)
    horizon = sc.get("horizon_s", "number", positive=True)
    description = sc.get("description", "str", "")
    allow = sc.get("allow_assumption_violations", "bool", False)
    pset = sc.get("prediction_set", "str", "speed_ball", choices=SETS)
    sc.finish()

    sa = root.table("safety")
    s_bar = sa.get("s_bar_m", "number", positive=True)
    e_bar = sa.get("e_bar_m", "number", positive=True)
    tol = sa.get("deviation_tolerance_m", "number", 0.05, nonneg=True)
    track = sa.get("tracking_error_bound_m", "number", 0.0, nonneg=True)
    spacing = sa.get("min_event_spacing_s", "number", 0.01, positive=True)
    z_min = sa.get("z_min_m", "number", None)
    ground_margin = sa.get("ground_margin_m", "number", 0.2, nonneg=True)
    fence_lo = sa.get("geofence_min_m", "vec3", None)
    fence_hi = sa.get("geofence_max_m", "vec3", None)
    sa.finish()

    fo = root.table("follower")
    f_start = fo.get("start_m", "vec3")
    f_dest = fo.get("destination_m", "vec3")
    f_cruise = fo.get("cruise_speed_mps", "number", positive=True)
    f_vmax = fo.get("v_max_mps", "number", positive=True)
    f_amax = fo.get("a_max_mps2", "number", positive=True)
    f_brake = fo.get("brake_accel_mps2", "number", min(1.0, f_amax), positive=True)
    fo.finish()

    le = root.table("leader")
    l_start = le.get("start_m", "vec3")
    l_vmax = le.get("v_max_mps", "number", positive=True)
    l_amax = le.get("a_max_mps2", "number", None, positive=True)
    plan = _path_spec(le.table("plan"))
    act = le.table("actual", required=False)
    if act is None:
        motion = LeaderMotionSpec()
    else:
        policy = act.get("policy", "str", choices=POLICIES)
        t_switch = act.get("switch_time_s", "number", 0.0 if policy == "pursuit" else ..., nonneg=True) \
            if policy != "plan" else math.inf
        path = None
        if policy == "switch":
            sub = {k: act.data[k] for k in ("speed_mps", "heading_deg", "waypoints_m") if k in act.data}
            act.used.update(sub)
            path = _path_spec(_Reader(source, sub, act.prefix))
        elif policy == "pursuit":
            path = PathSpec(speed_mps=act.get("speed_mps", "number", l_vmax, positive=True),
                            heading_deg=0.0)
        act.finish()
        motion = LeaderMotionSpec(policy=policy, switch_time_s=t_switch, path=path)
    le.finish()

    ne = root.table("network", required=False) or _Reader(source, {}, "network.")
    bits_r = ne.table("bits", required=False)
    bits = {"request": 64, "data": 2400, "ack": 64, "nack": 64}
    if bits_r is not None:
        for k in MESSAGE_KINDS:
            bits[k] = bits_r.get(k, "int", bits[k], positive=True)
        bits_r.finish()
    rules = []
    for lr in ne.tables("losses"):
        rules.append(LossRule(
            kind=lr.get("kind", "str", None, choices=MESSAGE_KINDS),
            direction=lr.get("direction", "str", None, choices=("FL", "LF")),
            nth=lr.get("nth", "int", None, positive=True),
            sent_after_s=lr.get("sent_after_s", "number", -math.inf),
            sent_before_s=lr.get("sent_before_s", "number", math.inf),
        ))
        lr.finish()
    radio = estimator = None
    ra = ne.table("radio", required=False)
    if ra is not None:
        from .radio import RadioSpec

        radio = RadioSpec(
            tx_power_dbm=ra.get("tx_power_dbm", "number", 0.0),
            path_loss_1m_db=ra.get("path_loss_1m_db", "number", 40.0),
            path_loss_exponent=ra.get("path_loss_exponent", "number", 2.5, positive=True),
            noise_dbm=ra.get("noise_dbm", "number", -90.0),
            bandwidth_hz=ra.get("bandwidth_hz", "number", 20e3, positive=True),
            efficiency=ra.get("efficiency", "number", 0.5, positive=True),
            rician_k=ra.get("rician_k", "number", 4.0, nonneg=True),
            snr_min_db=ra.get("snr_min_db", "number", 3.0),
            p_good_to_bad=ra.get("p_good_to_bad", "number", 0.02, nonneg=True),
            p_bad_to_good=ra.get("p_bad_to_good", "number", 0.6, positive=True),
            jitter_s=ra.get("jitter_s", "number", 0.0, nonneg=True),
            seed=ra.get("seed", "int", 0),
        )
        for key in ("p_good_to_bad", "p_bad_to_good", "efficiency"):
            if getattr(radio, key) > 1.0:
                raise SpecError(source, f"network.radio.{key}", "a number in [0, 1]",
                                getattr(radio, key))
        ra.finish()
    es = ne.table("estimator", required=False)
    if es is not None:
        from .estimator import EstimatorSettings

        if radio is None:
            raise SpecError(source, "network.estimator", "a [network.radio] table to measure",
                            "no radio model")
        conf = es.get("confidence", "number", 0.999, positive=True)
        if not 0.5 < conf < 1.0:
            raise SpecError(source, "network.estimator.confidence", "a number in (0.5, 1)", conf)
        enabled = es.get("enabled", "bool", True)
        estimator = EstimatorSettings(
            confidence=conf,
            lookahead_s=es.get("lookahead_s", "number", 1.0, nonneg=True),
            delta_max_cap=es.get("delta_max_cap", "int", 10, positive=True),
        ) if enabled else None
        es.finish()
    network = NetworkSpec(
        radio=radio,
        estimator=estimator,
        tau_c_s=ne.get("tau_c_s", "number", 0.0, nonneg=True),
        rate_bps=ne.get("rate_bps", "number", math.inf, positive=True),
        tau_max_s=ne.get("tau_max_s", "number", 0.0, nonneg=True),
        delta_max=ne.get("delta_max", "int", 0, nonneg=True),
        jitter_s=ne.get("jitter_s", "number", 0.0, nonneg=True),
        loss_probability=ne.get("loss_probability", "number", 0.0, nonneg=True),
        seed=ne.get("seed", "int", 0),
        bits=bits,
        losses=tuple(rules),
        recovery=ne.get("recovery", "str", "ack", choices=("ack", "nack")),
        clock=ne.get("clock", "str", "synchronised", choices=("synchronised", "unsynchronised")),
    )
    if network.loss_probability >= 1.0:
        raise SpecError(source, "network.loss_probability", "a probability in [0, 1)",
                        network.loss_probability)
    ne.finish()

    pl = root.table("planner", required=False)
    planner = PlannerSpec()
    if pl is not None:
        planner = PlannerSpec(
            evasive_accel_fraction=pl.get("evasive_accel_fraction", "number", 0.5, positive=True),
            clearance_margin_m=pl.get("clearance_margin_m", "number", 0.05, nonneg=True),
            emergency_poll_s=pl.get("emergency_poll_s", "number", 0.3, positive=True),
            grid_dt_s=pl.get("grid_dt_s", "number", 0.05, positive=True),
            max_offset_m=pl.get("max_offset_m", "number", 4.0, positive=True),
            min_replan_interval_s=pl.get("min_replan_interval_s", "number", 0.2, nonneg=True),
        )
        if planner.evasive_accel_fraction > 1.0:
            raise SpecError(source, "planner.evasive_accel_fraction", "a number in (0, 1]",
                            planner.evasive_accel_fraction)
        pl.finish()
    root.finish()

    spec = Spec(
        name=name, source=source, method=method, horizon_s=horizon, description=description,
        s_bar_m=s_bar, e_bar_m=e_bar, deviation_tolerance_m=tol, tracking_error_bound_m=track,
        min_event_spacing_s=spacing, prediction_set=pset,
        follower_start_m=f_start, follower_destination_m=f_dest, follower_cruise_mps=f_cruise,
        follower_v_max_mps=f_vmax, follower_a_max_mps2=f_amax, follower_brake_mps2=f_brake,
        leader_start_m=l_start, leader_v_max_mps=l_vmax, leader_a_max_mps2=l_amax,
        leader_plan=plan, leader_motion=motion, network=network, planner=planner,
        allow_assumption_violations=allow,
    )
    spec = _with_geofence(spec, z_min, ground_margin, fence_lo, fence_hi)
    import numpy as _np

    from .trajectory import SMOOTHSTEP_MAX_D1

    d = float(_np.linalg.norm(_np.subtract(f_dest, f_start)))
    need = f_cruise**2 * SMOOTHSTEP_MAX_D1 / (2 * f_brake)
    if d < need:
        raise SpecError(source, "follower.destination_m",
                        f"a point at least {need:.3f} m from follower.start_m (the braking "
                        f"distance at cruise_speed_mps with brake_accel_mps2)", list(f_dest))
    if not allow:
        check_assumptions(spec)
    return spec


def path_heights_m(spec: Spec) -> set[float]:
    """Every height a path of the spec names (starts, destination, waypoints)."""
    pts = [spec.follower_start_m, spec.follower_destination_m, spec.leader_start_m,
           *spec.leader_plan.waypoints_m]
    if spec.leader_motion.path is not None:
        pts += list(spec.leader_motion.path.waypoints_m)
    return {float(p[2]) for p in pts}


def is_planar(spec: Spec) -> bool:
    """All paths at one height: a 2-D problem (headings are horizontal; pursuit stays in it)."""
    return len(path_heights_m(spec)) == 1


def _with_geofence(spec: Spec, z_min: float | None, margin: float,
                   lo: tuple[float, float, float] | None, hi: tuple[float, float, float] | None) -> Spec:
    """Default the ground (0 m for a 3-D spec, none for a planar one) and check that the
    follower's start and destination lie inside the geofence, above ground + margin."""
    from dataclasses import replace as _replace

    from .trajectory import SMOOTHSTEP_MAX_D1

    src = spec.source
    # an escape's velocity ramp can still carry a descending follower down by at most
    # v_F T / 2 = v_F^2 S'_max / a_F (T the ramp time): plans keep that much more height
    dip = spec.follower_v_max_mps**2 * SMOOTHSTEP_MAX_D1 / spec.follower_a_max_mps2
    if z_min is not None and not math.isfinite(z_min):
        raise SpecError(src, "safety.z_min_m", "a finite number (m, ENU up)", z_min)
    if z_min is None and not is_planar(spec):
        z_min = 0.0
    for key, p in (("follower.start_m", spec.follower_start_m),
                   ("follower.destination_m", spec.follower_destination_m)):
        if z_min is not None and p[2] < z_min + margin + dip:
            raise SpecError(src, key, f"a point with z >= safety.z_min_m + safety.ground_margin_m + "
                            f"v_F,max^2 S'max / a_F,max (an escape's dip) = {z_min + margin + dip:.4g} m",
                            list(p))
        if lo is not None and any(a < b for a, b in zip(p, lo, strict=True)):
            raise SpecError(src, key, f"a point inside the geofence (>= safety.geofence_min_m {list(lo)})",
                            list(p))
        if hi is not None and any(a > b for a, b in zip(p, hi, strict=True)):
            raise SpecError(src, key, f"a point inside the geofence (<= safety.geofence_max_m {list(hi)})",
                            list(p))
    if lo is not None and hi is not None and not all(a < b for a, b in zip(lo, hi, strict=True)):
        raise SpecError(src, "safety.geofence_max_m", f"each coordinate > safety.geofence_min_m {list(lo)}",
                        list(hi))
    return _replace(spec, z_min_m=z_min, ground_margin_m=margin, geofence_min_m=lo, geofence_max_m=hi)


def assumption_violations(spec: Spec) -> list[tuple[str, str, str, Any]]:
    """The paper's assumptions that the spec's numbers break, as (key, assumption, expected, found)."""
    out: list[tuple[str, str, str, Any]] = []
    if spec.leader_v_max_mps > spec.follower_v_max_mps:
        out.append(("leader.v_max_mps", "Assumption 1 (v_L,max <= v_F,max)",
                    f"<= follower.v_max_mps = {spec.follower_v_max_mps}", spec.leader_v_max_mps))
    if spec.leader_plan.speed_mps > spec.leader_v_max_mps:
        out.append(("leader.plan.speed_mps", "Assumption 1 (leader speed <= v_L,max)",
                    f"<= leader.v_max_mps = {spec.leader_v_max_mps}", spec.leader_plan.speed_mps))
    mpath = spec.leader_motion.path
    if mpath is not None and mpath.speed_mps > spec.leader_v_max_mps:
        out.append(("leader.actual.speed_mps", "Assumption 1 (leader speed <= v_L,max)",
                    f"<= leader.v_max_mps = {spec.leader_v_max_mps}", mpath.speed_mps))
    if spec.follower_cruise_mps > spec.follower_v_max_mps:
        out.append(("follower.cruise_speed_mps", "Assumption 1 (follower speed <= v_F,max)",
                    f"<= follower.v_max_mps = {spec.follower_v_max_mps}", spec.follower_cruise_mps))
    net = spec.network
    if spec.method == "proposed" and net.radio is None:
        for kind in MESSAGE_KINDS:
            worst = net.nominal_delay_s(kind, estimate=True) + net.jitter_s
            if worst > net.tau_max_s + 1e-12:
                out.append(("network.tau_max_s", f"Assumption 2 (delay of '{kind}' <= tau_max)",
                            f">= {worst:.6g} s (tau_c + bits/rate + jitter)", net.tau_max_s))
                break
    if spec.method == "proposed" and net.radio is not None and net.estimator is None:
        worst = net.worst_delay_s()
        if worst > net.tau_max_s + 1e-12:
            out.append(("network.tau_max_s", "Assumption 2 (the radio's slowest decodable delay "
                        "<= tau_max; enable [network.estimator] for a bound from measurements)",
                        f">= {worst:.6g} s", net.tau_max_s))
    if spec.prediction_set == "accel_ball" and spec.leader_a_max_mps2 is None:
        out.append(("leader.a_max_mps2", "the accel_ball prediction set needs a leader acceleration bound",
                    "a number > 0", None))
    if spec.prediction_set == "accel_ball" and spec.leader_motion.policy != "plan":
        out.append(("scenario.prediction_set", "accel_ball needs a leader that respects a_max "
                    "(switch and pursuit turn instantly)", "speed_ball", "accel_ball"))
    return out


def check_assumptions(spec: Spec) -> None:
    problems = assumption_violations(spec)
    if problems:
        key, what, expected, found = problems[0]
        raise SpecError(spec.source, key, f"{expected} ({what} is violated; set "
                        "scenario.allow_assumption_violations = true to study it anyway)", found)


def load_spec(path: str | Path) -> Spec:
    """Read and validate a TOML spec file."""
    p = Path(path)
    source = str(p)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SpecError(source, "(file)", "an existing TOML file", "no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SpecError(source, "(file)", "a readable UTF-8 TOML file", str(exc)) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(source, "(syntax)", "valid TOML", str(exc)) from None
    return parse_spec(data, source)
