"""Spec loading: good files load; bad input names file, key, expected and found."""

from __future__ import annotations

import copy
import tomllib

import pytest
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
