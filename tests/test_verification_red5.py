"""Red team V's hostile specs (session 9): each of the red team's outsider specs
(bench/redteam.py red5_specs) with one field made malformed (a wrong type, a missing key or
table, NaN or inf, a negative or zero time, a list of the wrong length, a misspelt choice) is
exit 2 of `ebca check`, naming the file, the field and the expected form, never a traceback."""

from __future__ import annotations

import copy
import importlib.util
import math
from pathlib import Path

import pytest

from ebca.cli import main

from .red_checks import set_key
from .tomlwrite import dumps


def _red5() -> dict[str, dict]:
    path = Path(__file__).resolve().parent.parent / "bench" / "redteam.py"
    spec = importlib.util.spec_from_file_location("redteam_red5", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return dict(mod.red5_specs())


RED5 = _red5()

# (spec, field, malformed value or None: the key deleted, the field the error must name)
_CASES = [
    ("r5-accel-ball-cross-60", "leader.a_max_mps2", "fast"),
    ("r5-accel-ball-cross-60", "leader.a_max_mps2", math.nan),
    ("r5-accel-ball-cross-60", "leader.a_max_mps2", -1.0),
    ("r5-accel-ball-cross-60", "leader.a_max_mps2", None),   # deleted
    ("r5-delta-3-burst", "network.losses", "data"),
    ("r5-delta-3-burst", "network.losses", [{"kind": "data", "nth": -2}]),
    ("r5-delta-3-burst", "network.losses", [{"kind": "dta", "nth": 2}]),
    ("r5-delta-3-burst", "network.losses", [{"kind": "data", "sent_after_s": math.nan}]),
    ("r5-delta-3-burst", "network.delta_max", -3),
    ("r5-delta-3-burst", "network.delta_max", 2.5),
    ("r5-radio-bursts-delta4", "network.radio.p_good_to_bad", 1.5),
    ("r5-radio-bursts-delta4", "network.radio.seed", "x"),
    ("r5-radio-bursts-delta4", "network.radio", 3),
    ("r5-long-60s", "leader.plan.waypoints_m", []),
    ("r5-long-60s", "leader.plan.waypoints_m", [[1, 2]]),
    ("r5-long-60s", "leader.plan.waypoints_m", [[1, 2, math.inf]]),
    ("r5-long-60s", "scenario.horizon_s", -60.0),
    ("r5-long-60s", "scenario.horizon_s", 0.0),
    ("r5-long-60s", "scenario.horizon_s", None),
    ("r5-tau-large", "network.tau_max_s", -0.45),
    ("r5-tau-large", "network.tau_c_s", math.nan),
    ("r5-tau-large", "network.jitter_s", -0.1),
    ("r5-tau-large", "network.rate_bps", 0.0),
    ("r5-cross-45", "follower", None),
    ("r5-cross-45", "follower.v_max_mps", "1.2"),
    ("r5-cross-45", "follower.a_max_mps2", True),
    ("r5-cross-45", "follower.cruise_speed_mps", 0.0),
    ("r5-cross-45", "safety.e_bar_m", -0.1),
    ("r5-cross-45", "safety.s_bar_m", None),
    ("r5-cross-45", "leader.plan.heading_deg", math.nan),
    ("r5-cross-45", "leader.plan.speed_mps", -0.6),
    ("r5-cross-45", "scenario.prediction_set", "accel_box"),
    ("r5-cross-45", "scenario.method", 3),
    ("r5-cross-45", "network.clock", "gps"),
    ("r5-cross-45", "network.recovery", "nak"),
    ("r5-3d-floor-low-follower", "safety.z_min_m", 0.7),
    ("r5-3d-floor-low-follower", "safety.ground_margin_m", -0.2),
    ("r5-3d-floor-low-follower", "safety.geofence_min_m", [0, 0]),
    ("r5-head-on-exact", "leader.actual", {"policy": "pursuit", "switch_time_s": -1.0}),
    ("r5-head-on-exact", "leader.actual", {"policy": "dash", "switch_time_s": 1.0}),
    ("r5-head-on-exact", "leader.actual", {"policy": "switch", "switch_time_s": 1.0}),
    ("r5-head-on-exact", "planner.max_offset_m", math.nan),
    ("r5-head-on-exact", "planner.emergency_poll_s", -1.0)
]


# where the field the loader names is not the one made malformed (what it is checked against)
_NAMED = {("safety.z_min_m", 0.7): "follower.start_m", ("leader.actual", "switch"): "leader.actual.speed_mps"}


@pytest.mark.parametrize(("name", "key", "value"), _CASES)
def test_a_malformed_red_team_spec_is_exit_2_naming_file_field_and_form(tmp_path, capsys, name, key, value):
    d = copy.deepcopy(RED5[name])
    set_key(d, key, value)
    p = tmp_path / "hostile.toml"
    p.write_text(dumps(d), encoding="utf-8")
    assert main(["check", str(p), "--no-sweep"]) == 2
    err = capsys.readouterr().err
    tag = value.get("policy") if isinstance(value, dict) else \
        value if isinstance(value, (str, float)) else None
    named = _NAMED.get((key, tag), key)
    assert str(p) in err and named in err and "expected" in err and "Traceback" not in err


def test_the_red_team_v_specs_load_and_there_are_at_least_20():
    from ebca.model.spec import parse_spec

    assert len(RED5) >= 20
    for name, d in RED5.items():
        assert parse_spec(copy.deepcopy(d), name).name == name
