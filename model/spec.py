"""Scenario specification: TOML in, frozen dataclasses out, every field validated.

Errors name the file, the key path, what was expected and what was found
(`SpecError`); the CLI turns them into exit code 2 before anything is written.
Unknown keys are errors too, so a typo never silently falls back to a default.
The format is documented in spec/README.md. Units are in the key names; ENU frame.
"""

from __future__ import annotations

import difflib
import json
import math
import re
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

__all__ = [
    "SpecError",
    "AssumptionCheck",
    "assumption_checks",
    "assumption_violations",
    "channel_loss_run_bound",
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
        super().__init__(f"{source}: {key}: expected {expected}, found {_show(found)}")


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
    follower_vehicle: str = "point_mass"  # or "quadrotor" (model/vehicle.py parse_vehicle)
    follower_quadrotor: Any = None  # model.quadrotor.QuadrotorParams
    leader_vehicle: str = "point_mass"
    leader_quadrotor: Any = None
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


# ----------------------------------------------------------------- ranges (spec/README.md)
# Every number must be finite and inside a physical range that a drone engineer finds generous
# but sane; the error names the range. The horizon, the planner's grid step and its largest
# offset also bound memory and run time: the planner evaluates its candidate family on a
# grid that reaches the horizon (measured: about 7 MB and 0.14 s per simulated second at the
# default grid, so 120 s is about 1 GB), so the horizon has a maximum and the grid step a
# minimum such that horizon / grid_dt_s stays below MAX_PLAN_GRID_POINTS.


@dataclass(frozen=True)
class Range:
    """A closed or half-open interval with its unit, printed the way the error shows it."""

    lo: float
    hi: float
    unit: str = ""
    lo_open: bool = False
    hi_open: bool = False

    def __contains__(self, x: float) -> bool:
        above = x > self.lo if self.lo_open else x >= self.lo
        below = x < self.hi if self.hi_open else x <= self.hi
        return above and below

    def __str__(self) -> str:
        text = f"{'(' if self.lo_open else '['}{self.lo:g}, {self.hi:g}{')' if self.hi_open else ']'}"
        return f"{text} {self.unit}".rstrip()

    def inside(self) -> float:
        """A value inside the range (stands in for a missing key until its table is closed)."""
        lo, hi = max(self.lo, -1e3), min(self.hi, 1e3)
        return (lo + hi) / 2.0


MAX_HORIZON_S = 120.0
MAX_PLAN_GRID_POINTS = 6000  # horizon_s / grid_dt_s
MAX_COORD_M = 10_000.0
MAX_WAYPOINTS = 1000
MAX_NAME_CHARS = 80
MAX_DESCRIPTION_CHARS = 2000
MAX_FILE_BYTES = 1_000_000
SEED_RANGE = (0, 2**32 - 1)  # numpy's seed range

HORIZON = Range(0.0, MAX_HORIZON_S, "s", lo_open=True)
TIME_S = Range(0.0, MAX_HORIZON_S, "s")  # a time within the longest horizon
COORD = Range(-MAX_COORD_M, MAX_COORD_M, "m")
DISTANCE = Range(0.0, 100.0, "m", lo_open=True)  # s_bar, e_bar
SMALL_DISTANCE = Range(0.0, 10.0, "m")  # tolerances and margins
SPEED = Range(0.0, 50.0, "m/s", lo_open=True)  # a racing quadrotor reaches ~40 m/s
ACCEL = Range(0.0, 100.0, "m/s^2", lo_open=True)  # ~10 g
HEADING = Range(-360.0, 360.0, "deg")
SPACING = Range(0.001, 10.0, "s")
POLL = Range(0.01, 10.0, "s")
REPLAN = Range(0.0, 10.0, "s")
GRID_DT = Range(0.001, 1.0, "s")
MAX_OFFSET = Range(0.3, 8.0, "m")  # the planner's offsets step by 0.3 m up to this
FRACTION = Range(0.0, 1.0, "", lo_open=True)
DELAY = Range(0.0, 10.0, "s")  # tau_c, tau_max, jitter
RATE = Range(1.0, 1e12, "bit/s")  # or inf: no transmission delay
PROBABILITY = Range(0.0, 1.0)
LOSS_PROBABILITY = Range(0.0, 1.0, hi_open=True)
DELTA_MAX = (0, 100)
NTH = (1, 1_000_000)
BITS = (1, 10_000_000)
LOOKAHEAD = Range(0.0, 60.0, "s")
CONFIDENCE = Range(0.5, 1.0, lo_open=True, hi_open=True)
RADIO = {
    "tx_power_dbm": Range(-60.0, 60.0, "dBm"),
    "path_loss_1m_db": Range(0.0, 200.0, "dB"),
    "path_loss_exponent": Range(0.5, 10.0),
    "noise_dbm": Range(-200.0, 0.0, "dBm"),
    "bandwidth_hz": Range(1.0, 1e10, "Hz"),
    "efficiency": FRACTION,
    "rician_k": Range(0.0, 1e4),
    "snr_min_db": Range(-50.0, 100.0, "dB"),
    "p_good_to_bad": PROBABILITY,
    "p_bad_to_good": Range(0.0, 1.0, lo_open=True),
    "jitter_s": DELAY,
}


def _show(value: Any) -> str:
    """repr of a found value, cut so that a huge table or string cannot flood the terminal."""
    text = repr(value)
    return text if len(text) <= 120 else text[:117] + "..."


def _key_text(key: str) -> str:
    """A key as the error shows it: bare if TOML allows it bare, else quoted and escaped."""
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else json.dumps(key)


def _close(word: str, known: set[str] | list[str]) -> str:
    match = difflib.get_close_matches(word, sorted(known), n=1, cutoff=0.6)
    return f"did you mean '{match[0]}'? " if match else ""


class _Reader:
    """Typed access to a TOML table that records which keys were consumed.

    A missing required key is recorded, not raised at once: `finish()` reports the table's
    unknown keys first (a typo such as `ebar_m` is named as unknown, with the close known
    key suggested) and only then the first missing key.
    """

    def __init__(self, source: str, data: dict[str, Any], prefix: str = "",
                 parent: _Reader | None = None, absent: SpecError | None = None) -> None:
        self.source, self.data, self.prefix = source, data, prefix
        self.used: set[str] = set()
        self.missing: list[SpecError] = []
        self.parent, self.absent = parent, absent

    def _path(self, key: str) -> str:
        return f"{self.prefix}{_key_text(key)}"

    def table(self, key: str, required: bool = True) -> _Reader | None:
        self.used.add(key)
        if key not in self.data:
            if required:
                return _Reader(self.source, {}, self._path(key) + ".", self,
                               SpecError(self.source, self._path(key), "a table", "nothing"))
            return None
        value = self.data[key]
        if not isinstance(value, dict):
            raise SpecError(self.source, self._path(key), f"a table [{self._path(key)}]", value)
        return _Reader(self.source, value, self._path(key) + ".", self)

    def tables(self, key: str, max_count: int = 1000) -> list[_Reader]:
        self.used.add(key)
        value = self.data.get(key, [])
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            raise SpecError(self.source, self._path(key), f"an array of tables [[{self._path(key)}]]",
                            value)
        if len(value) > max_count:
            raise SpecError(self.source, self._path(key), f"at most {max_count} tables",
                            f"{len(value)} tables")
        return [_Reader(self.source, v, f"{self._path(key)}[{i}].", self) for i, v in enumerate(value)]

    def get(self, key: str, kind: str, default: Any = ..., *, positive: bool = False,
            nonneg: bool = False, choices: tuple[str, ...] | None = None,
            rng: Range | tuple[int, int] | None = None, allow_inf: bool = False,
            max_len: int = MAX_NAME_CHARS, multiline: bool = False) -> Any:
        """The value of `key`, of `kind` ("number", "int", "str", "bool", "vec3", "vec3list"),
        checked against `rng` (numbers, ints, vector entries) or `choices`; numbers are always
        finite unless `allow_inf` (then +inf only, e.g. an infinite rate)."""
        self.used.add(key)
        path = self._path(key)
        if rng is None and kind in ("number", "vec3", "vec3list"):
            rng = (COORD if kind != "number" else
                   Range(0.0, math.inf, lo_open=True) if positive else
                   Range(0.0, math.inf) if nonneg else Range(-math.inf, math.inf))
        if rng is None and kind == "int":
            rng = (1, 2**63 - 1) if positive else (0, 2**63 - 1) if nonneg else (-(2**63), 2**63 - 1)
        if key not in self.data:
            if default is ...:
                self.missing.append(SpecError(self.source, path, _describe(kind, rng, choices), "nothing"))
                return _placeholder(kind, rng, choices)
            return default
        value = self.data[key]
        if kind == "number":
            value = self._number(path, value, rng, allow_inf)  # type: ignore[arg-type]
        elif kind == "int":
            lo, hi = rng  # type: ignore[misc]
            if isinstance(value, bool) or not isinstance(value, int):
                raise SpecError(self.source, path, f"an integer in [{lo}, {hi}]", value)
            if not lo <= value <= hi:
                raise SpecError(self.source, path, f"an integer in [{lo}, {hi}]", value)
        elif kind == "str":
            if not isinstance(value, str):
                raise SpecError(self.source, path, _describe(kind, rng, choices), value)
            if choices and value not in choices:
                hint = _close(value, list(choices)).rstrip()
                raise SpecError(self.source, path, f"one of {', '.join(choices)}"
                                + (f" ({hint})" if hint else ""), value)
            if not choices:
                _check_text(self.source, path, value, max_len, multiline)
        elif kind == "bool":
            if not isinstance(value, bool):
                raise SpecError(self.source, path, "true or false (no quotes)", value)
        elif kind == "vec3":
            value = self._vec3(path, value, rng)  # type: ignore[arg-type]
        elif kind == "vec3list":
            if not isinstance(value, list) or len(value) < 1:
                raise SpecError(self.source, path, "a non-empty list of [x, y, z] points", value)
            if len(value) > MAX_WAYPOINTS:
                raise SpecError(self.source, path, f"at most {MAX_WAYPOINTS} points", f"{len(value)} points")
            value = tuple(self._vec3(f"{path}[{i}]", p, rng) for i, p in enumerate(value))  # type: ignore
        return value

    def _number(self, path: str, value: Any, rng: Range, allow_inf: bool) -> float:
        want = f"a number in {rng}" + (" or inf" if allow_inf else "")
        if isinstance(value, str):
            try:
                float(value)
                want += " (write it without quotes)"
            except ValueError:
                pass
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise SpecError(self.source, path, want, value)
        try:
            x = float(value)
        except OverflowError:
            raise SpecError(self.source, path, want, value) from None
        if math.isnan(x) or (math.isinf(x) and not (allow_inf and x > 0)):
            raise SpecError(self.source, path, want.replace("a number", "a finite number", 1), value)
        if not math.isinf(x) and x not in rng:
            raise SpecError(self.source, path, want, value)
        return x

    def _vec3(self, path: str, value: Any, rng: Range) -> tuple[float, float, float]:
        if not isinstance(value, list) or len(value) != 3:
            raise SpecError(self.source, path, "[x, y, z] in metres (3 numbers)", value)
        return tuple(self._number(f"{path}[{i}]", x, rng, False) for i, x in enumerate(value))  # type: ignore

    def finish(self) -> None:
        """Close the table: unknown keys first (with a suggestion), then a missing table, then
        the first missing key."""
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            key = unknown[0]
            known = sorted(self.used)
            where = f"[{self.prefix.rstrip('.')}]" if self.prefix else "the top level"
            raise SpecError(
                self.source, self._path(key),
                f"a known key of {where}; {_key_text(key)} is unknown: {_close(key, known)}"
                f"(known: {', '.join(known)})", self.data[key] if not isinstance(self.data[key], dict)
                else "a table")
        if self.absent is not None:
            parent = self.parent
            name = self.prefix.rstrip(".").rsplit(".", 1)[-1]
            if parent is not None:  # a misspelt table? (never suggest another table of the schema)
                spare = sorted(set(parent.data) - parent.used - _TABLE_NAMES)
                hint = difflib.get_close_matches(name, spare, n=1, cutoff=0.6)
                if hint:
                    raise SpecError(self.source, parent._path(hint[0]),
                                    f"a known key; {_key_text(hint[0])} is unknown: did you mean '{name}'?",
                                    "a table" if isinstance(parent.data[hint[0]], dict)
                                    else parent.data[hint[0]])
            raise self.absent
        if self.missing:
            raise self.missing[0]


def _check_text(source: str, path: str, value: str, max_len: int, multiline: bool) -> None:
    """Names and descriptions: printable (no control characters), bounded, names non-empty."""
    want = (f"printable text of at most {max_len} characters" if multiline
            else f"a non-empty printable name of at most {max_len} characters")
    if not multiline and not value.strip():
        raise SpecError(source, path, want, value)
    if len(value) > max_len:
        raise SpecError(source, path, want, f"{len(value)} characters")
    allowed = "\n\t" if multiline else ""
    bad = [c for c in value if not c.isprintable() and c not in allowed]
    if bad:
        raise SpecError(source, path, want + f" (found the control character {bad[0]!r})", value)


def _describe(kind: str, rng: Range | tuple[int, int] | None, choices: tuple[str, ...] | None) -> str:
    if choices:
        return f"one of {', '.join(choices)}"
    if kind == "number":
        return f"a number in {rng}"
    if kind == "int":
        return f"an integer in [{rng[0]}, {rng[1]}]"  # type: ignore[index]
    return {"str": "a string", "bool": "true or false", "vec3": "[x, y, z] in metres",
            "vec3list": "a list of [x, y, z] points"}[kind]


def _placeholder(kind: str, rng: Any, choices: tuple[str, ...] | None) -> Any:
    """A well-typed stand-in for a missing key (never used: its table's finish() raises)."""
    if kind == "number":
        return rng.inside()
    if kind == "int":
        return max(rng[0], min(rng[1], 1))
    if kind == "str":
        return choices[0] if choices else "missing"
    if kind == "vec3":
        return (0.0, 0.0, 0.0)
    if kind == "vec3list":
        return ((1.0, 0.0, 0.0),)
    return False


_TABLE_NAMES = {"scenario", "safety", "follower", "leader", "network", "planner", "plan", "actual",
                "bits", "radio", "estimator", "losses"}
_PATH_KEYS = ("speed_mps", "heading_deg", "waypoints_m")


def _path_spec(r: _Reader, start_m: tuple[float, float, float] | None = None) -> PathSpec:
    """A heading or a waypoint list at a speed. `start_m`: where the path begins, when known
    at load time, so that a path of zero length (a leader that never moves) is refused."""
    speed = r.get("speed_mps", "number", rng=SPEED)
    heading = r.get("heading_deg", "number", None, rng=HEADING)
    waypoints = r.get("waypoints_m", "vec3list", ())
    r.finish()
    if (heading is None) == (not waypoints):
        raise SpecError(r.source, r.prefix.rstrip("."), "exactly one of heading_deg or waypoints_m",
                        {k: r.data[k] for k in ("heading_deg", "waypoints_m") if k in r.data} or "neither")
    if waypoints:
        pts = ([start_m] if start_m is not None else []) + list(waypoints)
        length = sum(math.dist(a, b) for a, b in zip(pts, pts[1:], strict=False))
        if len(pts) > 1 and not length > 1e-3:
            same = " as leader.start_m" if start_m is not None else ""
            raise SpecError(r.source, r.prefix + "waypoints_m", "a path of non-zero length "
                            f"(points that are not all the same{same})", [list(p) for p in pts])
    return PathSpec(speed_mps=speed, heading_deg=heading, waypoints_m=waypoints)


def parse_spec(data: dict[str, Any], source: str = "<spec>") -> Spec:
    """Validate a parsed TOML document and build the Spec."""
    if not isinstance(data, dict):
        raise SpecError(source, "(document)", "a TOML document (tables of keys)", type(data).__name__)
    root = _Reader(source, data)
    sc = root.table("scenario")
    name = sc.get("name", "str")
    method = sc.get("method", "str", choices=METHODS)
    horizon = sc.get("horizon_s", "number", rng=HORIZON)
    description = sc.get("description", "str", "", max_len=MAX_DESCRIPTION_CHARS, multiline=True)
    allow = sc.get("allow_assumption_violations", "bool", False)
    pset = sc.get("prediction_set", "str", "speed_ball", choices=SETS)
    sc.finish()

    sa = root.table("safety")
    s_bar = sa.get("s_bar_m", "number", rng=DISTANCE)
    e_bar = sa.get("e_bar_m", "number", rng=DISTANCE)
    tol = sa.get("deviation_tolerance_m", "number", 0.05, rng=SMALL_DISTANCE)
    track = sa.get("tracking_error_bound_m", "number", 0.0, rng=SMALL_DISTANCE)
    spacing = sa.get("min_event_spacing_s", "number", 0.01, rng=SPACING)
    z_min = sa.get("z_min_m", "number", None, rng=COORD)
    ground_margin = sa.get("ground_margin_m", "number", 0.2, rng=SMALL_DISTANCE)
    fence_lo = sa.get("geofence_min_m", "vec3", None)
    fence_hi = sa.get("geofence_max_m", "vec3", None)
    sa.finish()

    fo = root.table("follower")
    f_start = fo.get("start_m", "vec3")
    f_dest = fo.get("destination_m", "vec3")
    f_cruise = fo.get("cruise_speed_mps", "number", rng=SPEED)
    f_vmax = fo.get("v_max_mps", "number", rng=SPEED)
    f_amax = fo.get("a_max_mps2", "number", rng=ACCEL)
    f_brake = fo.get("brake_accel_mps2", "number", min(1.0, f_amax), rng=ACCEL)
    from .vehicle import parse_vehicle

    f_vehicle, f_quad = parse_vehicle(fo, source)
    fo.finish()
    if f_brake > f_amax:
        raise SpecError(source, "follower.brake_accel_mps2",
                        f"a number <= follower.a_max_mps2 = {f_amax:g} m/s^2", f_brake)

    le = root.table("leader")
    l_start = le.get("start_m", "vec3")
    l_vmax = le.get("v_max_mps", "number", rng=SPEED)
    l_amax = le.get("a_max_mps2", "number", None, rng=ACCEL)
    plan_r = le.table("plan")
    act = le.table("actual", required=False)
    l_vehicle, l_quad = parse_vehicle(le, source)
    le.finish()
    plan = _path_spec(plan_r, l_start)
    if act is None:
        motion = LeaderMotionSpec()
    else:
        policy = act.get("policy", "str", choices=POLICIES)
        if act.missing:  # no policy: say so (or name an unknown key), not "no ... with policy = plan"
            act.used.update(("switch_time_s",) + _PATH_KEYS)
            act.finish()
        allowed = {"plan": ("policy",), "switch": ("policy", "switch_time_s") + _PATH_KEYS,
                   "pursuit": ("policy", "switch_time_s", "speed_mps")}[policy]
        for k in sorted(set(act.data) - set(allowed)):
            if k in ("switch_time_s",) + _PATH_KEYS:
                raise SpecError(source, act._path(k), f"no {k} with policy = \"{policy}\" "
                                f"(it takes: {', '.join(allowed)})", act.data[k])
        t_switch = act.get("switch_time_s", "number", 0.0 if policy == "pursuit" else ..., rng=TIME_S) \
            if policy != "plan" else math.inf
        path = None
        if policy == "switch":
            sub = {k: act.data[k] for k in _PATH_KEYS if k in act.data}
            act.used.update(sub)
            act.finish()
            path = _path_spec(_Reader(source, sub, act.prefix))
        elif policy == "pursuit":
            path = PathSpec(speed_mps=act.get("speed_mps", "number", l_vmax, rng=SPEED),
                            heading_deg=0.0)
        act.finish()
        motion = LeaderMotionSpec(policy=policy, switch_time_s=t_switch, path=path)

    ne = root.table("network", required=False) or _Reader(source, {}, "network.")
    bits_r = ne.table("bits", required=False)
    bits = {"request": 64, "data": 2400, "ack": 64, "nack": 64}
    if bits_r is not None:
        for k in MESSAGE_KINDS:
            bits[k] = bits_r.get(k, "int", bits[k], rng=BITS)
        bits_r.finish()
    rules = []
    for lr in ne.tables("losses"):
        rule = LossRule(
            kind=lr.get("kind", "str", None, choices=MESSAGE_KINDS),
            direction=lr.get("direction", "str", None, choices=("FL", "LF")),
            nth=lr.get("nth", "int", None, rng=NTH),
            sent_after_s=lr.get("sent_after_s", "number", -math.inf, rng=TIME_S),
            sent_before_s=lr.get("sent_before_s", "number", math.inf, rng=TIME_S),
        )
        lr.finish()
        if rule.sent_after_s > rule.sent_before_s:
            raise SpecError(source, lr._path("sent_before_s"),
                            f"a time >= {lr._path('sent_after_s')} = {rule.sent_after_s:g} s "
                            "(the window is sent_after_s <= t <= sent_before_s)", rule.sent_before_s)
        rules.append(rule)
    radio = estimator = None
    ra = ne.table("radio", required=False)
    if ra is not None:
        from .radio import RadioSpec

        defaults = RadioSpec()
        values = {k: ra.get(k, "number", getattr(defaults, k), rng=r) for k, r in RADIO.items()}
        radio = RadioSpec(**values, seed=ra.get("seed", "int", 0, rng=SEED_RANGE))
        ra.finish()
    es = ne.table("estimator", required=False)
    if es is not None:
        from .estimator import EstimatorSettings

        conf = es.get("confidence", "number", 0.999, rng=CONFIDENCE)
        enabled = es.get("enabled", "bool", True)
        settings = EstimatorSettings(
            confidence=conf,
            lookahead_s=es.get("lookahead_s", "number", 1.0, rng=LOOKAHEAD),
            delta_max_cap=es.get("delta_max_cap", "int", 10, rng=(1, DELTA_MAX[1])),
        )
        es.finish()
        estimator = settings if enabled else None
    network = NetworkSpec(
        radio=radio,
        estimator=estimator,
        tau_c_s=ne.get("tau_c_s", "number", 0.0, rng=DELAY),
        rate_bps=ne.get("rate_bps", "number", math.inf, rng=RATE, allow_inf=True),
        tau_max_s=ne.get("tau_max_s", "number", 0.0, rng=DELAY),
        delta_max=ne.get("delta_max", "int", 0, rng=DELTA_MAX),
        jitter_s=ne.get("jitter_s", "number", 0.0, rng=DELAY),
        loss_probability=ne.get("loss_probability", "number", 0.0, rng=LOSS_PROBABILITY),
        seed=ne.get("seed", "int", 0, rng=SEED_RANGE),
        bits=bits,
        losses=tuple(rules),
        recovery=ne.get("recovery", "str", "ack", choices=("ack", "nack")),
        clock=ne.get("clock", "str", "synchronised", choices=("synchronised", "unsynchronised")),
    )
    ne.finish()  # unknown keys first: a misspelt [network.radio] is named as what was written
    if es is not None and radio is None:
        raise SpecError(source, "network.estimator", "a [network.radio] table to measure",
                        "no radio model")

    pl = root.table("planner", required=False)
    planner = PlannerSpec()
    if pl is not None:
        planner = PlannerSpec(
            evasive_accel_fraction=pl.get("evasive_accel_fraction", "number", 0.5, rng=FRACTION),
            clearance_margin_m=pl.get("clearance_margin_m", "number", 0.05, rng=SMALL_DISTANCE),
            emergency_poll_s=pl.get("emergency_poll_s", "number", 0.3, rng=POLL),
            grid_dt_s=pl.get("grid_dt_s", "number", 0.05, rng=GRID_DT),
            max_offset_m=pl.get("max_offset_m", "number", 4.0, rng=MAX_OFFSET),
            min_replan_interval_s=pl.get("min_replan_interval_s", "number", 0.2, rng=REPLAN),
        )
        pl.finish()
    root.finish()
    if horizon / planner.grid_dt_s > MAX_PLAN_GRID_POINTS:
        raise SpecError(source, "planner.grid_dt_s",
                        f"a step >= scenario.horizon_s / {MAX_PLAN_GRID_POINTS} = "
                        f"{horizon / MAX_PLAN_GRID_POINTS:.4g} s (the planner's grid reaches the "
                        "horizon; this bounds its memory)", planner.grid_dt_s)

    spec = Spec(
        name=name, source=source, method=method, horizon_s=horizon, description=description,
        s_bar_m=s_bar, e_bar_m=e_bar, deviation_tolerance_m=tol, tracking_error_bound_m=track,
        min_event_spacing_s=spacing, prediction_set=pset,
        follower_start_m=f_start, follower_destination_m=f_dest, follower_cruise_mps=f_cruise,
        follower_v_max_mps=f_vmax, follower_a_max_mps2=f_amax, follower_brake_mps2=f_brake,
        leader_start_m=l_start, leader_v_max_mps=l_vmax, leader_a_max_mps2=l_amax,
        leader_plan=plan, leader_motion=motion, network=network, planner=planner,
        allow_assumption_violations=allow, follower_vehicle=f_vehicle, follower_quadrotor=f_quad,
        leader_vehicle=l_vehicle, leader_quadrotor=l_quad,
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
    _check_leader_parking(spec)
    from .vehicle import check_vehicle_limits

    check_vehicle_limits(spec)
    if not allow:
        check_assumptions(spec)
    return spec


def _check_leader_parking(spec: Spec) -> None:
    """A leader whose waypoint path (its plan, or the spec's own [leader.actual] switch path)
    stops within s_bar + e_bar of the follower's destination before the horizon makes the
    mission impossible: arriving there breaks eqn (1) or keeps the follower in its event band
    (dist <= s_bar + e_bar: e2) for ever. That is a mistake in the spec, not a case to study."""
    from .leader import path_trajectory

    need = spec.s_bar_m + spec.e_bar_m
    plan = path_trajectory(spec.leader_plan, spec.leader_start_m, 0.0)
    paths = [("leader.plan.waypoints_m", spec.leader_plan, spec.leader_start_m, 0.0)]
    m = spec.leader_motion
    if m.policy == "switch" and m.path is not None and m.switch_time_s < spec.horizon_s:
        paths.append(("leader.actual.waypoints_m", m.path,
                      tuple(float(x) for x in plan.position(m.switch_time_s)), m.switch_time_s))
    for key, path, start, t0 in paths:
        if not path.waypoints_m:
            continue
        pts = [start, *path.waypoints_m]
        length = sum(math.dist(a, b) for a, b in zip(pts, pts[1:], strict=False))
        stop_s = t0 + length / path.speed_mps
        last = path.waypoints_m[-1]
        gap = math.dist(last, spec.follower_destination_m)
        if stop_s < spec.horizon_s and gap < need:
            raise SpecError(spec.source, f"{key}[{len(path.waypoints_m) - 1}]",
                            f"a last waypoint (where the leader stops, at {stop_s:.3g} s) at least "
                            f"s_bar + e_bar = {need:g} m from follower.destination_m "
                            f"{list(spec.follower_destination_m)} (the follower could never arrive "
                            f"without entering s_bar + e_bar of the parked leader)",
                            f"{list(last)}, {gap:.3g} m from it")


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


def escape_dip_m(spec: Spec) -> float:
    """How far an escape's velocity ramp can still carry a descending follower down:
    v_F T / 2 = v_F^2 S'_max / a_F (T the ramp time); plans keep that much more height."""
    from .trajectory import SMOOTHSTEP_MAX_D1

    return spec.follower_v_max_mps**2 * SMOOTHSTEP_MAX_D1 / spec.follower_a_max_mps2


def _with_geofence(spec: Spec, z_min: float | None, margin: float,
                   lo: tuple[float, float, float] | None, hi: tuple[float, float, float] | None) -> Spec:
    """Default the ground (0 m for a 3-D spec, none for a planar one) and check that the
    follower's start and destination lie inside the geofence, above ground + margin."""
    from dataclasses import replace as _replace


    src = spec.source
    dip = escape_dip_m(spec)
    if z_min is not None and not math.isfinite(z_min):
        raise SpecError(src, "safety.z_min_m", "a finite number (m, ENU up)", z_min)
    if z_min is None and not is_planar(spec):
        z_min = 0.0
    if lo is not None and hi is not None and not all(a < b for a, b in zip(lo, hi, strict=True)):
        raise SpecError(src, "safety.geofence_max_m", f"each coordinate > safety.geofence_min_m {list(lo)}",
                        list(hi))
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
    return _replace(spec, z_min_m=z_min, ground_margin_m=margin, geofence_min_m=lo, geofence_max_m=hi)


@dataclass(frozen=True)
class AssumptionCheck:
    """One assumption of the method tested on the spec's numbers, with a signed margin
    (> 0: holds with room; the unit is the margin's). `group` names the obligation of
    `ebca check` that reports it."""

    group: str  # leader_speed | leader_accel | follower_limits | initial_state | channel
    key: str
    assumption: str
    expected: str
    found: Any
    margin: float
    unit: str

    @property
    def holds(self) -> bool:
        return self.margin >= 0


def _leader_paths(spec: Spec) -> list[tuple[str, PathSpec]]:
    out = [("leader.plan", spec.leader_plan)]
    if spec.leader_motion.path is not None:
        out.append(("leader.actual", spec.leader_motion.path))
    return out


def _corners(path: PathSpec, start: tuple[float, float, float]) -> tuple[int, float]:
    """(number of corners, length) of a waypoint path; a corner is a change of direction."""
    pts = [start, *path.waypoints_m]
    dirs, length = [], 0.0
    for a, b in zip(pts, pts[1:], strict=False):
        d = [b[i] - a[i] for i in range(3)]
        n = math.sqrt(sum(x * x for x in d))
        length += n
        if n > 1e-12:
            dirs.append([x / n for x in d])
    corners = sum(1 for u, v in zip(dirs, dirs[1:], strict=False)
                  if sum(x * y for x, y in zip(u, v, strict=True)) < 1.0 - 1e-9)
    return corners, length


def channel_loss_run_bound(net: NetworkSpec, direction: str) -> float:
    """The longest run of consecutive losses in one direction the spec's channel can make.

    Each loss rule with `nth` loses one message. When all of them match the same messages
    (one kind, direction and window), a run is a run of consecutive `nth`; otherwise rules
    with different filters can hit consecutive messages, and only their number bounds the
    run. Random losses add delta_max (the channel caps their runs); a rule without `nth`,
    random losses with no cap, or a radio without the estimator (Rician fading can push
    any packet below the decoding threshold, Gilbert-Elliott bursts are uncapped) make the
    run unbounded."""
    kinds = ("data",) if direction == "LF" else ("request", "ack", "nack")
    rules = [r for r in net.losses
             if r.direction in (None, direction) and (r.kind is None or r.kind in kinds)]
    unbounded = any(r.nth is None for r in rules)
    if net.radio is not None and net.estimator is None:
        unbounded = True  # (with the estimator: delta_max(t) at its stated confidence, a
        # statistical premise that check states)
    nths = sorted({r.nth for r in rules if r.nth is not None})
    filters = {(r.kind, r.direction, r.sent_after_s, r.sent_before_s) for r in rules}
    if len(filters) <= 1:
        run, best = 0, 0
        for i, n in enumerate(nths):
            run = run + 1 if i and n - 1 == nths[i - 1] else 1
            best = max(best, run)
    else:
        best = sum(1 for r in rules if r.nth is not None)
    if net.loss_probability > 0:
        if net.delta_max == 0:
            unbounded = True
        best += net.delta_max
    return math.inf if unbounded else float(best)


def assumption_checks(spec: Spec) -> list[AssumptionCheck]:
    """Every assumption of the method the spec's numbers can be tested against (the loader
    refuses a failed one unless allowed; `ebca check` reports each as an obligation)."""
    out: list[AssumptionCheck] = []
    add = out.append
    vl, vf = spec.leader_v_max_mps, spec.follower_v_max_mps
    add(AssumptionCheck("leader_speed", "leader.v_max_mps", "Assumption 1 (v_L,max <= v_F,max)",
                        f"<= follower.v_max_mps = {vf}", vl, vf - vl, "m/s"))
    for key, path in _leader_paths(spec):
        add(AssumptionCheck("leader_speed", f"{key}.speed_mps", "Assumption 1 (leader speed <= v_L,max)",
                            f"<= leader.v_max_mps = {vl}", path.speed_mps, vl - path.speed_mps, "m/s"))
    if spec.prediction_set == "accel_ball":
        al = spec.leader_a_max_mps2
        add(AssumptionCheck("leader_accel", "leader.a_max_mps2",
                            "the leader acceleration bound that the accel_ball prediction set needs",
                            "a number > 0", al, 0.0 if al is not None else -math.inf, "m/s^2"))
        if spec.network.clock != "synchronised" and spec.method == "proposed":
            # a sample dated earlier than its send time (a reply by its request, own data by
            # t - tau_max) moves the ball's centre along v_s: not conservative, unlike the speed
            # ball's (proofs/accel_ball.py refutes it; README 7)
            add(AssumptionCheck("leader_accel", "network.clock",
                                "accel_ball needs exact sample times (synchronised clocks): its "
                                "centre is extrapolated along the sample's velocity",
                                "synchronised", spec.network.clock, -math.inf, ""))
        if spec.leader_motion.policy != "plan":
            add(AssumptionCheck("leader_accel", "scenario.prediction_set",
                                "accel_ball needs a leader that respects a_max "
                                "(switch and pursuit turn instantly)", "speed_ball", "accel_ball",
                                -math.inf, "m/s^2"))
        for key, path in _leader_paths(spec):
            if not path.waypoints_m:
                continue
            start = spec.leader_start_m  # (a switch path starts elsewhere: corners counted alike)
            corners, length = _corners(path, start)
            stops = key == "leader.plan" and length / path.speed_mps < spec.horizon_s
            if corners or stops:
                add(AssumptionCheck("leader_accel", f"{key}.waypoints_m",
                                    "accel_ball needs a leader that respects a_max (a waypoint "
                                    "corner or the stop at the last waypoint is an infinite "
                                    "acceleration)", "a straight path not ending before the horizon",
                                    f"{corners} corner(s)" + (", stops before the horizon"
                                                              if stops else ""), -math.inf, "m/s^2"))
    add(AssumptionCheck("follower_limits", "follower.cruise_speed_mps",
                        "Assumption 1 (follower speed <= v_F,max)", f"<= follower.v_max_mps = {vf}",
                        spec.follower_cruise_mps, vf - spec.follower_cruise_mps, "m/s"))
    af = spec.follower_a_max_mps2
    add(AssumptionCheck("follower_limits", "follower.brake_accel_mps2",
                        "the nominal path's braking within the follower's a_max",
                        f"<= follower.a_max_mps2 = {af}", spec.follower_brake_mps2,
                        af - spec.follower_brake_mps2, "m/s^2"))
    d0 = math.dist(spec.follower_start_m, spec.leader_start_m)
    need = spec.s_bar_m + spec.e_bar_m
    add(AssumptionCheck("initial_state", "leader.start_m",
                        "initial state: the follower starts outside s_bar + e_bar of the leader (the "
                        "escape lemma needs dist >= s_bar + e_bar at the first event)",
                        f"a start at least s_bar + e_bar = {need:g} m from follower.start_m",
                        round(d0, 6), d0 - need, "m"))
    net = spec.network
    if spec.method == "proposed" and net.radio is None:
        worst = max(net.nominal_delay_s(k, estimate=True) for k in MESSAGE_KINDS) + net.jitter_s
        kind = max(MESSAGE_KINDS, key=lambda k: net.nominal_delay_s(k, estimate=True))
        add(AssumptionCheck("channel", "network.tau_max_s", f"Assumption 2 (delay of '{kind}' <= tau_max)",
                            f">= {worst:.6g} s (tau_c + bits/rate + jitter)", net.tau_max_s,
                            net.tau_max_s - worst + 1e-12, "s"))
    if spec.method == "proposed" and net.radio is not None and net.estimator is None:
        worst = net.worst_delay_s()
        add(AssumptionCheck("channel", "network.tau_max_s", "Assumption 2 (the radio's slowest decodable "
                            "delay <= tau_max; enable [network.estimator] for a bound from measurements)",
                            f">= {worst:.6g} s", net.tau_max_s, net.tau_max_s - worst + 1e-12, "s"))
    return out


def assumption_violations(spec: Spec) -> list[tuple[str, str, str, Any]]:
    """The paper's assumptions that the spec's numbers break, as (key, assumption, expected, found)."""
    return [(c.key, c.assumption, c.expected, c.found) for c in assumption_checks(spec) if not c.holds]


def check_assumptions(spec: Spec) -> None:
    problems = assumption_violations(spec)
    if problems:
        key, what, expected, found = problems[0]
        raise SpecError(spec.source, key, f"{expected} ({what} is violated; set "
                        "scenario.allow_assumption_violations = true to study it anyway)", found)


def load_spec(path: str | Path) -> Spec:
    """Read and validate a TOML spec file; every failure is a SpecError naming the file."""
    p = Path(path)
    source = str(p)
    try:
        is_dir = p.is_dir()
        if not is_dir:
            with p.open("rb") as fh:  # read at most one byte more than the cap (/dev/zero ends)
                raw = fh.read(MAX_FILE_BYTES + 1)
    except FileNotFoundError:
        raise SpecError(source, "(file)", "an existing TOML file", "no such file") from None
    except (OSError, ValueError) as exc:  # ValueError: a NUL byte in the path
        raise SpecError(source, "(file)", "a readable TOML file", str(exc)) from None
    if is_dir:
        raise SpecError(source, "(file)", "a TOML file", "a directory")
    if len(raw) > MAX_FILE_BYTES:
        raise SpecError(source, "(file)", f"a TOML spec of at most {MAX_FILE_BYTES} bytes",
                        f"more than {MAX_FILE_BYTES} bytes")
    try:
        text = raw.removeprefix(b"\xef\xbb\xbf").decode("utf-8")  # a BOM (Notepad) carries nothing
    except UnicodeDecodeError as exc:
        raise SpecError(source, "(file)", "a UTF-8 text file (a TOML spec)",
                        f"byte {raw[exc.start]:#04x} at offset {exc.start} is not UTF-8") from None
    if not text.strip():
        raise SpecError(source, "(file)", "a TOML spec with [scenario], [safety], [follower], [leader]",
                        "an empty file")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(source, "(syntax)", "valid TOML", str(exc)) from None
    except RecursionError:
        raise SpecError(source, "(syntax)", "valid TOML", "arrays or tables nested too deeply") from None
    return parse_spec(data, source)
