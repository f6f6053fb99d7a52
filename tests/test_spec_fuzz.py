"""Loader fuzzing (issue 8): malformed specs give exit 2 naming the key, or a run; never a
traceback, never a hang.

The fuzz starts from the shipped specs' dicts and applies 1-3 random mutations: a key
deleted, a value replaced by a random one (wrong types, NaN/inf, extremes, 64-bit
integers, strings with control characters, vectors of the wrong length), a table replaced
by a scalar, an unknown key (random, or a typo of a known one). Each variant is written to
a file with a tiny TOML writer and run through `ebca simulate` in-process. Accepted
variants are simulated with the horizon cut to HORIZON_CAP_S so the test stays fast (the
horizon's own range is tested by rejection: tests/test_spec.py and the concrete cases
below); a per-example alarm fails the test with the spec that hung.
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import math
import os
import re
import signal
import tomllib
from pathlib import Path
from typing import Any

import pytest
from ebca.spec import SCENARIOS
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st

from ebca.cli import main

from .tomlwrite import dumps

HORIZON_CAP_S = 2.0
HANG_S = 30  # a 2 s horizon runs in at most a few seconds; 30 s means a hang, even under load

_BASES = {n: tomllib.loads((SCENARIOS / f"{n}.toml").read_text())
          for n in ("paper-3", "paper-1", "channel-degrading")}
# a waypoint plan, an explicit loss window and a planner table, so that those keys get fuzzed too
_WAY = copy.deepcopy(_BASES["paper-3"])
_WAY["leader"]["plan"] = {"speed_mps": 0.6, "waypoints_m": [[1.5, 4.5, 1.0], [3.0, 3.0, 1.0]]}
_WAY["network"]["losses"] = [{"kind": "data", "direction": "LF", "sent_after_s": 0.5,
                              "sent_before_s": 1.0}]
_WAY["planner"] = {"evasive_accel_fraction": 0.5, "clearance_margin_m": 0.05, "emergency_poll_s": 0.3,
                   "grid_dt_s": 0.05, "max_offset_m": 4.0, "min_replan_interval_s": 0.2}
_WAY["safety"].update(tracking_error_bound_m=0.0, min_event_spacing_s=0.01)
_BASES["waypoints"] = _WAY

# keys a spec may have that the bases do not all carry: mutations may add them
_OPTIONAL = [("scenario", "prediction_set"), ("scenario", "allow_assumption_violations"),
             ("follower", "brake_accel_mps2"), ("leader", "a_max_mps2"), ("network", "jitter_s"),
             ("network", "loss_probability"), ("network", "seed"), ("network", "recovery"),
             ("network", "clock"), ("planner", "grid_dt_s"), ("planner", "max_offset_m"),
             ("planner", "emergency_poll_s"), ("network", "estimator", "delta_max_cap")]

_EXTREMES = [0, -1, 1, 2**63 - 1, -(2**63), 2**32, 1e-9, 5e-324, 1e308, -1e308, 1e6, -1e6,
             math.inf, -math.inf, math.nan, 0.5, 1.0, 10.0, 120.0, 121.0, "", "12", "\x00", "a\nb",
             [], [0, 0], [0, 0, 0], [math.nan, 0, 0], [0, math.inf, 0], [[0, 0, 0]], {}, {"x": 1}, True]

_values = st.one_of(
    st.sampled_from(_EXTREMES),
    st.integers(-(2**63), 2**63 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
    st.booleans(),
    st.lists(st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-5, 5)), max_size=4),
    st.lists(st.lists(st.floats(-1e4, 1e4), min_size=3, max_size=3), max_size=4),
    st.dictionaries(st.text(max_size=4), st.integers(-3, 3), max_size=2),
)


def _paths(node: Any, prefix: tuple = ()) -> list[tuple]:
    out = []
    if isinstance(node, dict):
        for k, v in node.items():
            out.append((*prefix, k))
            out.extend(_paths(v, (*prefix, k)))
    elif isinstance(node, list) and node and all(isinstance(x, dict) for x in node):
        for i, v in enumerate(node):
            out.extend(_paths(v, (*prefix, i)))
    return out


def _parent(doc: Any, path: tuple) -> Any:
    node = doc
    for k in path[:-1]:
        if isinstance(node, dict) and isinstance(k, str) and k in node:
            node = node[k]
        elif isinstance(node, list) and isinstance(k, int) and k < len(node):
            node = node[k]
        else:
            return None
    return node


@st.composite
def _variants(draw) -> tuple[dict, dict, list[tuple]]:
    """(base doc, mutated doc, the mutated key paths)."""
    base = _BASES[draw(st.sampled_from(sorted(_BASES)))]
    doc = copy.deepcopy(base)
    touched: list[tuple] = []
    for _ in range(draw(st.integers(1, 3))):
        paths = _paths(doc) + _OPTIONAL
        path = draw(st.sampled_from(paths))
        parent = _parent(doc, path)
        key = path[-1]
        if not (isinstance(parent, dict) and isinstance(key, str)
                or isinstance(parent, list) and isinstance(key, int) and key < len(parent)):
            continue  # an earlier mutation replaced the table on the way
        op = draw(st.sampled_from(["set", "set", "scale", "nudge", "nudge", "delete", "unknown", "typo"]))
        if isinstance(parent, list):
            op = "set"
        old = parent.get(key) if isinstance(parent, dict) else parent[key]
        if op == "delete" and isinstance(parent, dict):
            parent.pop(key, None)
        elif op == "scale" and isinstance(old, int | float) and not isinstance(old, bool):
            parent[key] = old * draw(st.sampled_from([-1.0, 0.0, 1e-6, 0.5, 2.0, 10.0, 1e6, 1e300]))
        elif op == "nudge" and isinstance(old, int | float) and not isinstance(old, bool):
            # a plausible edit (most are accepted, so the simulation runs on them)
            new = old * draw(st.floats(0.25, 4.0))
            parent[key] = round(new) if isinstance(old, int) else new
        elif op == "nudge" and isinstance(old, list) and all(isinstance(x, float) for x in old):
            parent[key] = [x + draw(st.floats(-3.0, 3.0)) for x in old]
        elif op == "unknown" and isinstance(parent, dict):
            key = draw(st.text(min_size=1, max_size=8))
            parent[key] = draw(_values)
        elif op == "typo" and isinstance(parent, dict) and isinstance(key, str) and len(key) > 2:
            i = draw(st.integers(0, len(key) - 1))
            parent[key[:i] + key[i + 1:]] = parent.pop(key, 0.5)
            key = key[:i] + key[i + 1:]
        else:
            parent[key] = draw(_values)
        touched.append((*path[:-1], key))
    return base, doc, touched


def _display(path: tuple) -> str:
    """A key path as the loader's errors print it (spec/README.md): dotted, quoted where TOML
    needs quotes, list positions as [i]."""
    out = ""
    for p in path:
        if isinstance(p, int):
            out += f"[{p}]"
        else:
            out += ("." if out else "") + (p if re.fullmatch(r"[A-Za-z0-9_-]+", p) else json.dumps(p))
    return out


def _names_a_real_key(key: str, base: dict, doc: dict, touched: list[tuple]) -> bool:
    """The error's key is one the user can find: in the file, or one the mutation removed
    (a missing key: in the base spec), possibly with the index of a vector element."""
    known = {_display(p) for p in _paths(doc) + _paths(base)}
    known |= {_display(t[:i]) for t in touched for i in range(1, len(t) + 1)}
    return key in known or re.sub(r"(\[\d+\])+$", "", key) in known


class _Hang(Exception):
    pass


@contextlib.contextmanager
def _alarm(seconds: int, text: str):
    def on_alarm(signum, frame):
        raise _Hang(f"ebca simulate ran more than {seconds} s on this spec:\n{text}")

    previous = signal.signal(signal.SIGALRM, on_alarm)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return type(a) is type(b) and a == b


def _run(path: Path, text: str) -> tuple[int, str]:
    err = io.StringIO()
    with _alarm(HANG_S, text), contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(["simulate", str(path), "--quiet"])
    return code, err.getvalue()


@settings(max_examples=int(os.environ.get("EBCA_FUZZ_EXAMPLES", "110")), deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(variant=_variants())
def test_fuzzed_spec_is_exit_2_naming_the_key_or_a_run(tmp_path, variant):
    base, doc, touched = variant
    sc = doc.get("scenario")
    if isinstance(sc, dict) and isinstance(sc.get("horizon_s"), int | float) \
            and not isinstance(sc.get("horizon_s"), bool) and sc["horizon_s"] > HORIZON_CAP_S:
        sc["horizon_s"] = HORIZON_CAP_S  # keep accepted runs short (see the module docstring)
    text = dumps(doc)
    assert _same(tomllib.loads(text), doc), "the test's TOML writer changed the document"
    path = tmp_path / "fuzz.toml"
    path.write_text(text, encoding="utf-8")
    code, err = _run(path, text)
    assert code in (0, 1, 2), text
    event(f"exit {code}")
    if code == 2:
        m = re.match(rf"ebca: error: {re.escape(str(path))}: (.+?): expected .+, found ", err)
        assert m, f"unclear message {err!r} for\n{text}"
        assert _names_a_real_key(m.group(1), base, doc, touched), f"{err!r} names no key of\n{text}"
        assert "Traceback" not in err


def _with(base: str, path: str, value: Any) -> dict:
    doc = copy.deepcopy(_BASES[base])
    node: Any = doc
    parts = path.split(".")
    for p in parts[:-1]:
        node = node[int(p)] if isinstance(node, list) else node.setdefault(p, {})
    node[parts[-1]] = value
    return doc


# The concrete failing values of issue 8 ("Loader fuzzing"): each must be exit 2 naming the key.
ISSUE_8_CASES = [
    ("paper-3", "scenario.horizon_s", math.inf, "scenario.horizon_s"),
    ("paper-3", "scenario.horizon_s", 1e308, "scenario.horizon_s"),
    ("paper-3", "scenario.horizon_s", 1e6, "scenario.horizon_s"),
    ("paper-3", "planner.grid_dt_s", 1e-6, "planner.grid_dt_s"),
    ("paper-3", "follower.cruise_speed_mps", 1e308, "follower.cruise_speed_mps"),
    ("paper-3", "leader.plan.speed_mps", 1e308, "leader.plan.speed_mps"),
    ("paper-3", "network.seed", -1, "network.seed"),
    ("channel-degrading", "network.radio.seed", -1, "network.radio.seed"),
    ("paper-3", "follower.start_m", [0.0, math.nan, 1.0], "follower.start_m[1]"),
    ("paper-3", "follower.destination_m", [math.inf, 6.5, 1.0], "follower.destination_m[0]"),
    ("paper-3", "leader.start_m", [0.0, 5.0, -math.inf], "leader.start_m[2]"),
    ("waypoints", "leader.plan.waypoints_m", [[1.5, 4.5, 1.0], [3.0, math.nan, 1.0]],
     "leader.plan.waypoints_m[1][1]"),
    ("paper-3", "follower.v_max_mps", math.inf, "follower.v_max_mps"),
    ("paper-3", "follower.a_max_mps2", math.inf, "follower.a_max_mps2"),
    ("paper-3", "leader.v_max_mps", math.inf, "leader.v_max_mps"),
    ("paper-3", "safety.s_bar_m", math.inf, "safety.s_bar_m"),
    ("paper-3", "safety.e_bar_m", math.inf, "safety.e_bar_m"),
    ("paper-3", "network.tau_max_s", 1e6, "network.tau_max_s"),
    ("paper-3", "leader.plan.heading_deg", math.inf, "leader.plan.heading_deg"),
    ("paper-3", "leader.actual.heading_deg", -math.inf, "leader.actual.heading_deg"),
    ("paper-3", "network.delta_max", 2**63 - 1, "network.delta_max"),
    ("waypoints", "network.losses.0.sent_after_s", 1.5, "network.losses[0].sent_before_s"),
    ("paper-3", "scenario.name", "", "scenario.name"),
    ("paper-3", "scenario.name", "paper\x1b[2J3", "scenario.name"),
    ("paper-3", "scenario.name", "   ", "scenario.name"),
    ("channel-degrading", "network.estimator.lookahead_s", math.inf, "network.estimator.lookahead_s"),
    ("paper-3", "network.bits.data", 2**63 - 1, "network.bits.data"),
    ("paper-3", "network.losses.0.nth", 2**63 - 1, "network.losses[0].nth"),
]


@pytest.mark.parametrize(("base", "path", "value", "key"), ISSUE_8_CASES,
                         ids=[f"{c[1]}={c[2]!r}" for c in ISSUE_8_CASES])
def test_issue_8_values_are_exit_2_naming_the_key(tmp_path, capsys, base, path, value, key):
    p = tmp_path / "case.toml"
    p.write_text(dumps(_with(base, path, value)), encoding="utf-8")
    out = tmp_path / "out"
    with _alarm(HANG_S, path):
        assert main(["simulate", str(p), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"ebca: error: {p}: {key}: expected "), err
    assert not out.exists()


def _ranged_keys() -> list[tuple[str, Any]]:
    from ebca.model import spec as S

    keys = [
        ("safety.s_bar_m", S.DISTANCE), ("safety.e_bar_m", S.DISTANCE),
        ("safety.deviation_tolerance_m", S.SMALL_DISTANCE),
        ("safety.tracking_error_bound_m", S.SMALL_DISTANCE),
        ("safety.min_event_spacing_s", S.SPACING), ("follower.cruise_speed_mps", S.SPEED),
        ("follower.v_max_mps", S.SPEED), ("follower.a_max_mps2", S.ACCEL),
        ("leader.v_max_mps", S.SPEED), ("leader.plan.heading_deg", S.HEADING),
        ("leader.plan.speed_mps", S.SPEED), ("leader.actual.switch_time_s", S.TIME_S),
        ("leader.actual.heading_deg", S.HEADING), ("leader.actual.speed_mps", S.SPEED),
        ("network.tau_c_s", S.DELAY), ("network.tau_max_s", S.DELAY), ("network.jitter_s", S.DELAY),
        ("network.rate_bps", S.RATE), ("network.loss_probability", S.LOSS_PROBABILITY),
        ("planner.grid_dt_s", S.GRID_DT), ("planner.max_offset_m", S.MAX_OFFSET),
        ("planner.emergency_poll_s", S.POLL), ("planner.min_replan_interval_s", S.REPLAN),
        ("planner.evasive_accel_fraction", S.FRACTION), ("planner.clearance_margin_m", S.SMALL_DISTANCE),
        ("network.delta_max", S.DELTA_MAX), ("network.seed", S.SEED_RANGE),
    ]
    return keys


@st.composite
def _inside(draw, r: Any) -> Any:
    """A value the loader accepts for this range: an end, or anywhere inside."""
    if isinstance(r, tuple):
        return draw(st.sampled_from([r[0], r[1], min(r[0] + 1, r[1])]) | st.integers(*r))
    ends = [x for x, is_open in ((r.lo, r.lo_open), (r.hi, r.hi_open)) if not is_open]
    inner = st.floats(r.lo, r.hi, exclude_min=r.lo_open, exclude_max=r.hi_open)
    return draw(st.sampled_from(ends) | inner if ends else inner)


@settings(max_examples=int(os.environ.get("EBCA_FUZZ_EXAMPLES", "25")), deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_any_accepted_in_range_spec_runs_without_a_traceback(tmp_path, data):
    """Values inside the documented ranges (ends included), with or without the assumption
    checks: the simulator finishes (exit 0) or the loader names a cross-key rule (exit 2)."""
    base = data.draw(st.sampled_from(["paper-3", "waypoints", "channel-degrading"]))
    doc = copy.deepcopy(_BASES[base])
    doc["scenario"]["horizon_s"] = HORIZON_CAP_S
    doc["scenario"]["allow_assumption_violations"] = data.draw(st.booleans())
    keys = data.draw(st.lists(st.sampled_from(_ranged_keys()), min_size=1, max_size=6,
                              unique_by=lambda k: k[0]))
    for path, r in keys:
        if base == "waypoints" and path.startswith("leader.plan.heading"):
            continue
        if base == "channel-degrading" and path.startswith("leader.actual.heading"):
            continue
        parts = path.split(".")
        node = doc
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = data.draw(_inside(r), label=path)
    net = doc["network"]
    if doc["scenario"]["allow_assumption_violations"] and net.get("tau_max_s", 0.0) < 0.05 \
            and (net.get("tau_c_s", 0.0) > 0 or net.get("jitter_s", 0.0) > 0 or "radio" in net
                 or net.get("rate_bps", math.inf) < math.inf):
        # Known slow case, left to the simulator (reported in issue 8's note): with tau_max far
        # below the real delay the follower retransmits every min_event_spacing_s and replans
        # on each receipt, ~15 s of wall time per simulated second. Finite, but not a fuzz case.
        assume(False)
    text = dumps(doc)
    path = tmp_path / "inrange.toml"
    path.write_text(text, encoding="utf-8")
    code, err = _run(path, text)
    event(f"exit {code}")
    assert code in (0, 2), f"{err}\n{text}"
    if code == 2:
        assert re.match(rf"ebca: error: {re.escape(str(path))}: (.+?): expected .+, found ", err), err
