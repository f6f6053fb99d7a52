"""Spec loading: good files load; bad input names file, key, expected and found."""

from __future__ import annotations

import copy
import math
import tomllib

import pytest
from ebca.model import spec as S
from ebca.model.spec import SpecError, load_spec, parse_spec
from ebca.spec import SCENARIOS
from hypothesis import given
from hypothesis import strategies as st

from ebca.cli import main

BASE = tomllib.loads((SCENARIOS / "paper-3.toml").read_text())


def _with(path: str, value):
    d = copy.deepcopy(BASE)
    keys = path.split(".")
    node = d
    for k in keys[:-1]:
        node = node[k]
    if value is _DELETE:
        del node[keys[-1]]
    else:
        node[keys[-1]] = value
    return d


_DELETE = object()


@pytest.mark.parametrize("name", ["paper-1", "paper-2", "paper-3"])
def test_shipped_scenarios_load(name):
    spec = load_spec(SCENARIOS / f"{name}.toml")
    assert spec.name == name and spec.s_bar_m == 0.6 and spec.e_bar_m == 0.5


@pytest.mark.parametrize(
    ("path", "value", "key", "expected"),
    [
        ("safety.s_bar_m", -1.0, "safety.s_bar_m", "(0, 100] m"),
        ("safety.s_bar_m", "0.6", "safety.s_bar_m", "a number"),
        ("safety.e_bar_m", _DELETE, "safety.e_bar_m", "a number"),
        ("scenario.method", "magic", "scenario.method", "one of earlier, proposed"),
        ("follower.start_m", [0, 1], "follower.start_m", "[x, y, z]"),
        ("leader.v_max_mps", 2.0, "leader.v_max_mps", "Assumption 1"),
        ("network.tau_max_s", 0.05, "network.tau_max_s", "Assumption 2"),
        ("network.delta_max", 1.5, "network.delta_max", "an integer"),
        ("safety.s_bar", 0.6, "safety.s_bar", "a known key"),
        ("leader.plan.waypoints_m", [[1, 2, 3]], "leader.plan", "exactly one of"),
        ("network.loss_probability", 1.0, "network.loss_probability", "[0, 1)"),
        ("network.clock", "gps", "network.clock", "one of synchronised, unsynchronised"),
    ],
)
def test_bad_values_are_named(path, value, key, expected):
    with pytest.raises(SpecError) as exc:
        parse_spec(_with(path, value), "case.toml")
    assert exc.value.key == key
    assert expected in exc.value.expected
    assert str(exc.value).startswith("case.toml: ")


def test_assumption_violations_can_be_allowed_explicitly():
    d = _with("leader.v_max_mps", 2.0)
    d["scenario"]["allow_assumption_violations"] = True
    assert parse_spec(d, "x").leader_v_max_mps == 2.0


@given(st.text(min_size=1, max_size=40))
def test_garbage_toml_is_a_spec_error(tmp_path_factory, text):
    p = tmp_path_factory.mktemp("s") / "bad.toml"
    p.write_text("[scenario\n" + text)
    with pytest.raises(SpecError) as exc:
        load_spec(p)
    assert str(p) in str(exc.value)


def test_cli_bad_input_exit_2_and_nothing_written(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text((SCENARIOS / "paper-3.toml").read_text().replace("s_bar_m = 0.6", "s_bar_m = -2"))
    out = tmp_path / "out"
    assert main(["simulate", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "bad.toml" in err and "safety.s_bar_m" in err and "(0, 100] m" in err
    assert not out.exists()
    assert main(["simulate", str(tmp_path / "missing.toml")]) == 2


def test_unwritable_output_is_a_clear_error(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["simulate", "paper-3", "--out", str(blocker / "out"), "--quiet"]) == 2
    assert "ebca: error:" in capsys.readouterr().err


# ------------------------------------------------------------------ ranges, unknown keys, files
CHANNEL = tomllib.loads((SCENARIOS / "channel-degrading.toml").read_text())

RANGED = [
    ("scenario.horizon_s", S.HORIZON), ("safety.s_bar_m", S.DISTANCE), ("safety.e_bar_m", S.DISTANCE),
    ("safety.deviation_tolerance_m", S.SMALL_DISTANCE), ("safety.tracking_error_bound_m", S.SMALL_DISTANCE),
    ("safety.min_event_spacing_s", S.SPACING), ("follower.cruise_speed_mps", S.SPEED),
    ("follower.v_max_mps", S.SPEED), ("follower.a_max_mps2", S.ACCEL), ("follower.brake_accel_mps2", S.ACCEL),
    ("leader.v_max_mps", S.SPEED), ("leader.a_max_mps2", S.ACCEL), ("leader.plan.heading_deg", S.HEADING),
    ("leader.plan.speed_mps", S.SPEED), ("leader.actual.switch_time_s", S.TIME_S),
    ("leader.actual.heading_deg", S.HEADING), ("leader.actual.speed_mps", S.SPEED),
    ("network.tau_c_s", S.DELAY), ("network.tau_max_s", S.DELAY), ("network.jitter_s", S.DELAY),
    ("network.rate_bps", S.RATE), ("network.loss_probability", S.LOSS_PROBABILITY),
    ("planner.grid_dt_s", S.GRID_DT), ("planner.max_offset_m", S.MAX_OFFSET),
    ("planner.emergency_poll_s", S.POLL), ("planner.min_replan_interval_s", S.REPLAN),
    ("planner.evasive_accel_fraction", S.FRACTION), ("planner.clearance_margin_m", S.SMALL_DISTANCE),
] + [(f"network.radio.{k}", r) for k, r in S.RADIO.items()] + [
    ("network.estimator.lookahead_s", S.LOOKAHEAD), ("network.estimator.confidence", S.CONFIDENCE)]


def _set(doc: dict, path: str, value) -> dict:
    d = copy.deepcopy(doc)
    node = d
    keys = path.split(".")
    for k in keys[:-1]:
        node = node.setdefault(k, {})
    node[keys[-1]] = value
    return d


@st.composite
def _outside(draw, r: S.Range):
    """A value a range must refuse: beyond either end, at an open end, NaN or an infinity."""
    options = [math.nan, -math.inf] + ([] if r is S.RATE else [math.inf])
    if math.isfinite(r.hi):
        options.append(draw(st.floats(r.hi, 1e300, exclude_min=True)))
        if r.hi_open:
            options.append(r.hi)
    if math.isfinite(r.lo):
        options.append(draw(st.floats(-1e300, r.lo, exclude_max=True)))
        if r.lo_open:
            options.append(r.lo)
    return draw(st.sampled_from(options))


@given(st.data())
def test_every_ranged_number_refuses_what_is_outside_and_names_the_range(data):
    path, r = data.draw(st.sampled_from(RANGED))
    value = data.draw(_outside(r))
    base = CHANNEL if path.startswith("network.radio") or path.startswith("network.estimator") else BASE
    with pytest.raises(SpecError) as exc:
        parse_spec(_set(base, path, value), "case.toml")
    assert exc.value.key == path
    assert str(r) in exc.value.expected


@given(st.data())
def test_ranges_accept_their_ends(data):
    """The closed ends are usable values: the loader's range is what the README documents."""
    path, r = data.draw(st.sampled_from([(p, r) for p, r in RANGED if p.startswith("network.radio")]))
    value = r.hi if not r.hi_open else r.lo if not r.lo_open else (r.lo + r.hi) / 2
    d = _set(CHANNEL, path, value)
    d["scenario"]["allow_assumption_violations"] = True
    spec = parse_spec(d, "case.toml")
    assert getattr(spec.network.radio, path.rsplit(".", 1)[1]) == value


_REQUIRED = [("scenario", k) for k in ("name", "method", "horizon_s")] + \
    [("safety", k) for k in ("s_bar_m", "e_bar_m")] + \
    [("follower", k) for k in ("start_m", "destination_m", "cruise_speed_mps", "v_max_mps", "a_max_mps2")] + \
    [("leader", k) for k in ("start_m", "v_max_mps")]


@given(st.sampled_from(_REQUIRED), st.integers(0, 20))
def test_a_misspelt_required_key_is_named_unknown_with_the_right_key_suggested(table_key, i):
    table, key = table_key
    i %= len(key)
    typo = key[:i] + key[i + 1:]  # one character dropped, e.g. e_bar_m -> ebar_m
    d = copy.deepcopy(BASE)
    d[table][typo] = d[table].pop(key)
    with pytest.raises(SpecError) as exc:
        parse_spec(d, "case.toml")
    assert exc.value.key == f"{table}.{typo}"
    assert f"did you mean '{key}'" in str(exc.value)


def test_ebar_m_is_unknown_not_a_missing_e_bar_m(tmp_path, capsys):
    p = tmp_path / "s.toml"
    p.write_text((SCENARIOS / "paper-3.toml").read_text().replace("e_bar_m = 0.5", "ebar_m = 0.5"))
    assert main(["simulate", str(p), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "safety.ebar_m" in err and "unknown" in err and "did you mean 'e_bar_m'" in err


def test_a_misspelt_required_table_is_named_unknown():
    d = copy.deepcopy(BASE)
    d["saftey"] = d.pop("safety")
    with pytest.raises(SpecError) as exc:
        parse_spec(d, "case.toml")
    assert exc.value.key == "saftey" and "did you mean 'safety'" in str(exc.value)
    del d["saftey"]
    with pytest.raises(SpecError) as exc:
        parse_spec(d, "case.toml")
    assert exc.value.key == "safety" and exc.value.expected == "a table"


@pytest.mark.parametrize(
    ("edit", "key", "expected"),
    [
        # what a user might type
        (("scenario.horizon_s", "12"), "scenario.horizon_s", "without quotes"),
        (("follower.start_m", [0, 0]), "follower.start_m", "3 numbers"),
        (("follower.start_m", [0, "1", 2]), "follower.start_m[1]", "a number in [-10000, 10000] m"),
        (("leader.plan.waypoints_m", [[1, 2, 1]]), "leader.plan", "exactly one of"),
        (("leader.plan.heading_deg", {"deg": 3}), "leader.plan.heading_deg", "[-360, 360] deg"),
        (("scenario.allow_assumption_violations", "yes"), "scenario.allow_assumption_violations",
         "true or false"),
        (("scenario.method", "Proposed"), "scenario.method", "did you mean 'proposed'"),
        (("network.bits", 2400), "network.bits", "a table"),
        (("network.losses", {"kind": "data"}), "network.losses", "an array of tables"),
        (("network.delta_max", 101), "network.delta_max", "an integer in [0, 100]"),
        (("network.seed", 2**32), "network.seed", "an integer in [0, 4294967295]"),
        (("network.bits.data", 0), "network.bits.data", "an integer in [1, 10000000]"),
        (("follower.brake_accel_mps2", 20.0), "follower.brake_accel_mps2", "<= follower.a_max_mps2"),
        (("scenario.name", "x" * 81), "scenario.name", "at most 80 characters"),
        (("scenario.name", "tab\there"), "scenario.name", "control character"),
        (("scenario.description", "bell\x07"), "scenario.description", "control character"),
        (("leader.actual.policy", "plan"), "leader.actual.heading_deg", "with policy = \"plan\""),
        (("planner.grid_dt_s", 0.001), "planner.grid_dt_s", "scenario.horizon_s / 6000"),
    ],
)
def test_what_a_user_might_type_gets_a_clear_error(edit, key, expected):
    with pytest.raises(SpecError) as exc:
        parse_spec(_set(BASE, *edit), "case.toml")
    assert exc.value.key == key
    assert expected in str(exc.value)


def test_waypoints_bounded_and_not_of_zero_length():
    d = _set(BASE, "leader.plan", {"speed_mps": 0.6, "waypoints_m": [[0.0, 5.0, 1.0]] * 3})
    with pytest.raises(SpecError) as exc:
        parse_spec(d, "case.toml")
    assert exc.value.key == "leader.plan.waypoints_m" and "non-zero length" in exc.value.expected
    d = _set(BASE, "leader.plan", {"speed_mps": 0.6, "waypoints_m": [[1.0, 1.0, 1.0]] * 1001})
    with pytest.raises(SpecError) as exc:
        parse_spec(d, "case.toml")
    assert "at most 1000 points" in exc.value.expected
    d = _set(BASE, "leader.plan", {"speed_mps": 0.6, "waypoints_m": [[1.0, 1.0, 1.0], [2.0, 1.0, 1e5]]})
    with pytest.raises(SpecError) as exc:
        parse_spec(d, "case.toml")
    assert exc.value.key == "leader.plan.waypoints_m[1][2]"


def test_huge_integer_where_a_number_is_expected_is_a_spec_error():
    with pytest.raises(SpecError) as exc:
        parse_spec(_set(BASE, "safety.s_bar_m", 10**400), "case.toml")  # beyond any float
    assert exc.value.key == "safety.s_bar_m"
    assert len(str(exc.value)) < 300  # the found value is shortened


@pytest.mark.parametrize(
    ("content", "expected"),
    [
        (b"", "an empty file"),
        (b"\xff\xfe\x00\x01binary", "not UTF-8"),
        (b"a = " + b"[" * 5000 + b"]" * 5000, "nested too deeply"),
        (b"x" * (S.MAX_FILE_BYTES + 10), "at most 1000000 bytes"),
        (b"[scenario]\nname = 1\n[scenario]\n", "valid TOML"),
    ],
)
def test_unreadable_files_are_spec_errors(tmp_path, content, expected):
    p = tmp_path / "s.toml"
    p.write_bytes(content)
    with pytest.raises(SpecError) as exc:
        load_spec(p)
    assert expected in str(exc.value) and str(p) in str(exc.value)


def test_a_directory_is_a_spec_error(tmp_path, capsys):
    with pytest.raises(SpecError, match="a directory"):
        load_spec(tmp_path)
    assert main(["simulate", str(tmp_path), "--quiet"]) == 2
    assert str(tmp_path) in capsys.readouterr().err


@pytest.mark.parametrize("name", ["channel-degrading", "channel-degrading-fixed"])
def test_shipped_channel_scenarios_load(name):
    spec = load_spec(SCENARIOS / f"{name}.toml")
    assert spec.name == name and spec.network.radio is not None


def test_a_missing_table_is_not_blamed_on_a_similar_table():
    d = copy.deepcopy(BASE)
    del d["leader"]
    d["planner"] = {"grid_dt_s": 0.05}  # "planner" is close to "leader" but a table of its own
    with pytest.raises(SpecError) as exc:
        parse_spec(d, "case.toml")
    assert exc.value.key == "leader" and exc.value.expected == "a table"


def test_a_missing_policy_is_named_as_missing():
    d = copy.deepcopy(BASE)
    del d["leader"]["actual"]["policy"]
    with pytest.raises(SpecError) as exc:
        parse_spec(d, "case.toml")
    assert exc.value.key == "leader.actual.policy" and exc.value.found == "nothing"


def test_horizon_and_grid_step_bound_the_planner_grid():
    """At most MAX_PLAN_GRID_POINTS planner grid points: 120 s at 0.02 s loads, finer does not."""
    d = _set(_set(BASE, "scenario.horizon_s", S.MAX_HORIZON_S), "planner.grid_dt_s", 0.02)
    assert parse_spec(d, "case.toml").planner.grid_dt_s == 0.02
    with pytest.raises(SpecError) as exc:
        parse_spec(_set(d, "planner.grid_dt_s", 0.019), "case.toml")
    assert exc.value.key == "planner.grid_dt_s" and "0.02 s" in exc.value.expected
    with pytest.raises(SpecError) as exc:
        parse_spec(_set(d, "scenario.horizon_s", 120.5), "case.toml")
    assert exc.value.key == "scenario.horizon_s" and "(0, 120] s" in exc.value.expected
