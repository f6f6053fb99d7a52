"""Red team VI (session 10): outsider specs written from spec/README.md's key table (bench/redteam.py
red6_specs) and hostile input a new user produces.

* tests/data/red6/*.toml: the outsider specs `ebca check --budget 48` holds and that survived the red
  team's attacks (random leaders within v_L,max and a_L, delays in [0, tau_max], losses within
  delta_max, adaptive attacks; 0 runs below s_bar): their obligations still hold, two of them with a
  small budgeted sweep too;
* tests/data/red6/refuted/*.toml: outsider specs check refutes, each for the reason it named then
  (a leader too close for the first data, a ground that a leader above can press the follower into,
  a Gilbert-Elliott radio with unbounded bursts, e_bar too small for tau_max);
* malformed specs, counterexample files and measurement files not in test_verification_red5.py or
  test_spec_fuzz.py: exit 2 naming the file, the field and the expected form, no traceback, and
  for `ebca replay` nothing of an earlier run in --out removed."""

from __future__ import annotations

import copy
import json
import math
import tomllib
from pathlib import Path

import pytest
from ebca.model.protocol import METHOD_KNOBS
from hypothesis import given, settings
from hypothesis import strategies as st

from ebca.cli import main

from .red_checks import assert_holds_on_obligations, assert_holds_with_sweep, assert_refuted_for, set_key
from .tomlwrite import dumps

DATA = Path(__file__).resolve().parent / "data" / "red6"
HOLD = sorted(DATA.glob("*.toml"))
# the obligations `ebca check` named when it refuted each (session 10, --budget 48 and in-process)
REFUTED = {"r6-same-way-converge-15": {"initial_timeliness"}, "r6-leader-passes-above": {"geofence"},
           "r6-ge-long-bursts": {"channel"}, "r6-estimator-steep-rayleigh": {"feasibility"},
           "r6-tau-4s-slow": {"initial_timeliness", "feasibility"}}



def test_the_red6_set_is_the_holding_specs_and_at_least_15():
    assert len(HOLD) >= 15
    assert {p.stem for p in (DATA / "refuted").glob("*.toml")} == set(REFUTED)


@pytest.mark.parametrize("path", HOLD, ids=[p.stem for p in HOLD])
def test_a_red6_spec_that_survived_the_attacks_still_holds_on_its_obligations(tmp_path, path):
    assert_holds_on_obligations(path, tmp_path)


@pytest.mark.parametrize("name", ["r6-short-path", "r6-event-spacing-0.5"])
def test_a_red6_spec_holds_with_a_small_budgeted_sweep(tmp_path, name):
    assert_holds_with_sweep(DATA / f"{name}.toml", 8, tmp_path)


@pytest.mark.parametrize("name", sorted(REFUTED))
def test_a_red6_spec_check_refutes_is_refuted_for_the_reason_it_named(tmp_path, name):
    assert_refuted_for(DATA / "refuted" / f"{name}.toml", REFUTED[name], tmp_path)


# ------------------------------------------------------------------ malformed specs
_BASE = tomllib.loads((DATA / "r6-short-path.toml").read_text())

# (field set, value or None: deleted, the field the error must name)
_SPECS = [
    ("leader.plan", {"speed_mps": 0.5, "heading_deg": 0.0, "waypoints_m": [[1, 1, 1]]}, "leader.plan"),
    ("leader.actual", {"policy": "plan", "heading_deg": 10.0}, "leader.actual.heading_deg"),
    ("leader.actual", {"policy": "pursuit", "waypoints_m": [[1, 1, 1]]}, "leader.actual.waypoints_m"),
    ("leader.actual", {"policy": "switch", "switch_time_s": 1.0, "speed_mps": 0.5, "heading_deg": 10.0,
                       "waypoints_m": [[1, 1, 1]]}, "leader.actual"),
    ("network.losses", [{"kind": "data", "direction": "XY"}], "network.losses[0].direction"),
    ("network.losses", [{"kind": "data", "sent_after_s": 2.0, "sent_before_s": 1.0}],
     "network.losses[0].sent_before_s"),
    ("network.losses", [{"kind": "data"}] * 1001, "network.losses"),
    ("network.losses", [{"kind": "data", "nth": 0}], "network.losses[0].nth"),
    ("network.losses", [{"knd": "data"}], "network.losses[0].knd"),
    ("network.bits.data", 0, "network.bits.data"),
    ("network.bits.request", 2.5, "network.bits.request"),
    ("network.bits.ack", 10**8, "network.bits.ack"),
    ("network.estimator", {"confidence": 0.99}, "network.estimator"),
    ("network.radio", {"efficiency": 0.0}, "network.radio.efficiency"),
    ("network.radio", {"p_bad_to_good": 0.0}, "network.radio.p_bad_to_good"),
    ("network.radio", {"txpower_dbm": 0.0}, "network.radio.txpower_dbm"),
    ("safety.geofence_max_m", [5, "5", 5], "safety.geofence_max_m[1]"),
    ("follower.destination_m", [0.01, 0, 1], "follower.destination_m"),
    ("follower.brake_accel_mps2", 20.0, "follower.brake_accel_mps2"),
    ("follower.vehicle", "helicopter", "follower.vehicle"),
    ("follower.quadrotor", {"mass_kg": 1.0}, "follower.quadrotor"),
    ("scenario.name", "a\x07b", "scenario.name"),
    ("scenario.name", "x" * 81, "scenario.name"),
    ("scenario.description", "y" * 2001, "scenario.description"),
    ("planner.grid_dt_s", 0.0001, "planner.grid_dt_s"),
    ("planner.max_offset_m", 0.1, "planner.max_offset_m"),
    ("network.seed", 2**32, "network.seed"),
    ("leader.plan.waypoints_m", [[0.4, 2.5 - 0.001 * i, 1] for i in range(1001)], "leader.plan.waypoints_m"),
    ("scenario.horizon_s", 121.0, "scenario.horizon_s"),
    ("network.loss_probability", 1.0, "network.loss_probability"),
    ("network.rate_bps", "inf", "network.rate_bps"),
    ("leader.start_m", [0, 0, 10001], "leader.start_m[2]"),
    ("extra", {"x": 1}, "extra"),
    ("safety.min_event_spacing_s", 0.0005, "safety.min_event_spacing_s"),
    ("leader.start_m", [0.3, 0.2, 1], "leader.start_m"),
    ("leader.plan.speed_mps", 0.9, "leader.plan.speed_mps"),
    ("scenario.allow_assumption_violations", "yes", "scenario.allow_assumption_violations"),
]


@pytest.mark.parametrize(("key", "value", "named"), _SPECS,
                         ids=[f"{k}-{i}" for i, (k, _, _) in enumerate(_SPECS)])
def test_a_malformed_outsider_spec_is_exit_2_naming_file_field_and_form(tmp_path, capsys, key, value, named):
    d = copy.deepcopy(_BASE)
    set_key(d, key, value)
    p = tmp_path / "hostile.toml"
    p.write_text(dumps(d), encoding="utf-8")
    assert main(["check", str(p), "--no-sweep"]) == 2
    err = capsys.readouterr().err
    assert f"{p}: {named}: expected" in err and "Traceback" not in err


# ------------------------------------------------------------------ malformed counterexample files
def _counterexample() -> dict:
    from ebca.proofs.exhaustive import Adversary

    return {"format": "ebca-counterexample/1", "spec_source": str(DATA / "r6-short-path.toml"),
            "spec_toml": (DATA / "r6-short-path.toml").read_text(encoding="utf-8"), "method": "proposed",
            "method_overrides": {}, "adversary": Adversary("switch", 1.0, -90.0, 0.05, (), ()).to_json(),
            "fates": [[True, 0.05]] * 5, "first_violation_s": None, "min_separation_m": 1.0, "error": None}


# (the field made malformed as a path into the JSON, its value, the field the error must name)
_CEX = [
    (("adversary", "deviation"), "teleport", "adversary.deviation"),
    (("adversary", "delay_s"), -1.0, "adversary.delay_s"),
    (("adversary", "delay_s"), math.nan, "adversary.delay_s"),
    (("adversary", "t_dev_s"), "soon", "adversary.t_dev_s"),
    (("adversary", "t_dev_s"), -2.0, "adversary.t_dev_s"),
    (("adversary", "heading_deg"), math.inf, "adversary.heading_deg"),
    (("adversary", "lost_data"), [0, -1], "adversary.lost_data[0]"),
    (("adversary", "lost_requests"), [1.5], "adversary.lost_requests[0]"),
    (("adversary", "speed_mps"), -0.3, "adversary.speed_mps"),
    (("adversary", "delays_s"), [0.1, math.nan], "adversary.delays_s[1]"),
    (("fates",), [[True, -5.0]], "fates[0][1]"),
    (("fates",), [[False, math.inf], [True, math.inf]], "fates[1][1]"),
    (("first_violation_s",), "late", "first_violation_s"),
    (("method_overrides",), {"no_such_param": 1.0}, "method_overrides.no_such_param"),
    (("spec_toml",), "[scenario]\nname = 3\n", "spec_toml (the embedded spec of"),
]


@pytest.mark.parametrize(("path", "value", "named"), _CEX, ids=[".".join(p) + f"-{i}" for i, (p, _, _)
                                                                in enumerate(_CEX)])
def test_a_hand_edited_counterexample_is_exit_2_before_out_is_touched(tmp_path, capsys, path, value, named):
    doc = _counterexample()
    node = doc
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    f = tmp_path / "cx.json"
    f.write_text(json.dumps(doc), encoding="utf-8")  # (NaN / Infinity as Python's json writes them)
    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.json").write_text("{}")  # an earlier run's file: must stay for a bad input
    assert main(["replay", str(f), "--out", str(out), "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert f"{f}: {named}" in err and "expected" in err and "Traceback" not in err
    assert (out / "summary.json").read_text() == "{}"


def test_the_counterexample_of_the_malformed_cases_replays_when_left_intact(tmp_path, capsys):
    f = tmp_path / "cx.json"
    f.write_text(json.dumps(_counterexample()), encoding="utf-8")
    assert main(["replay", str(f), "--out", str(tmp_path / "out"), "--no-plots"]) == 0
    assert "identical" in capsys.readouterr().out


# ------------------------------------------------------------------ malformed measurement files
_MEAS = [
    ("semi.csv", b"t;distance_m;rtt_s;delivered\n0;1;0.1;1\n", "column t: expected"),
    ("u16.csv", "t,distance_m,rtt_s,delivered\n0,1,0.1,1\n".encode("utf-16"), "(byte 0): expected"),
    ("empty.tlog", b"", "(file): expected"),
    ("nocols.csv", b"t,distance_m,delivered\n0,1,1\n", "column rtt_s: expected"),
]


@pytest.mark.parametrize(("name", "content", "named"), _MEAS, ids=[m[0] for m in _MEAS])
def test_a_malformed_measurement_file_is_exit_2_naming_it(tmp_path, capsys, name, content, named):
    src = tmp_path / name
    src.write_bytes(content)
    assert main(["estimate", str(src), "--out", str(tmp_path / "o.csv")]) == 2
    err = capsys.readouterr().err
    assert f"{src}: {named}" in err and "Traceback" not in err and not (tmp_path / "o.csv").exists()


def test_a_measurement_folder_is_exit_2_naming_it(tmp_path, capsys):
    src = tmp_path / "m.csv"
    src.mkdir()
    assert main(["estimate", str(src), "--out", str(tmp_path / "o.csv")]) == 2
    assert f"{src}: (file): expected a CSV or .tlog file" in capsys.readouterr().err


# ------------------------------------------------------------------ red team VI, second pass (session 11)
# A new user's trials of the CLI: an output path that is one of the run's inputs, a --plot that is
# no image, --set typos and repeats, counterexample files of another version. Each is exit 2 with
# the option or file, the field and the expected form, before any work and with nothing written.

def _forbid(monkeypatch, module: str, name: str) -> None:
    import importlib

    def boom(*a, **k):
        raise AssertionError(f"{module}.{name} ran although the input was bad")

    monkeypatch.setattr(importlib.import_module(module), name, boom)


_MEASUREMENTS = "t,distance_m,rtt_s,delivered\n0,1,0.1,1\n0.1,1,0.1,1\n"


def _inputs(tmp_path: Path) -> tuple[Path, Path]:
    spec = tmp_path / "s.toml"
    spec.write_text((DATA / "r6-short-path.toml").read_text(encoding="utf-8"), encoding="utf-8")
    csv = tmp_path / "m.csv"
    csv.write_text(_MEASUREMENTS, encoding="utf-8")
    return spec, csv


# (argv with {spec} / {csv} / {link} for the paths, the option named, the input named)
_OVERWRITES = [
    (["check", "{spec}", "--no-sweep", "--json", "{spec}"], "--json", "spec file"),
    (["check", "{spec}", "--no-sweep", "--json", "{link}"], "--json", "spec file"),  # (a link to it)
    (["automaton", "{spec}", "--dot", "{spec}"], "--dot", "spec file"),
    (["estimate", "{csv}", "--out", "{csv}"], "--out", "measurement file"),
    (["estimate", "{csv}", "--out", "{dir}/o.csv", "--plot", "{dir}/o.csv"], "--plot", "--out file"),
    (["estimate", "{csv}", "--spec", "{spec}", "--out", "{spec}"], "--out", "spec file"),
    (["check", "{spec}", "--budget", "6", "--json", "{dir}/same", "--out", "{dir}/same"], "--json",
     "--out folder"),
]


@pytest.mark.parametrize(("argv", "option", "what"), _OVERWRITES, ids=[f"{a[0]}-{i}" for i, (a, _, _)
                                                                      in enumerate(_OVERWRITES)])
def test_an_output_path_that_is_an_input_of_the_run_is_exit_2_and_the_input_stays(tmp_path, monkeypatch,
                                                                                   capsys, argv, option,
                                                                                   what):
    """Found as a new user (session 11): `check SPEC --json SPEC`, `automaton SPEC --dot SPEC` and
    `estimate M.csv --out M.csv` overwrote the input with the output and exited 0."""
    spec, csv = _inputs(tmp_path)
    (tmp_path / "link.toml").symlink_to(spec)
    before = {p: p.read_bytes() for p in (spec, csv)}
    _forbid(monkeypatch, "ebca.proofs.obligations", "discharge_all")
    _forbid(monkeypatch, "ebca.model.estimate_offline", "estimate_file")
    args = [a.format(spec=spec, csv=csv, link=tmp_path / "link.toml", dir=tmp_path) for a in argv]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert f"ebca: error: {option} " in err and f"is the {what}" in err and "expected" in err
    assert "Traceback" not in err
    assert {p: p.read_bytes() for p in (spec, csv)} == before and not (tmp_path / "o.csv").exists()


@pytest.mark.parametrize("plot", ["tau.csv", "tau", "tau.png.txt"])
def test_an_estimate_plot_that_is_no_image_file_is_exit_2_before_out_is_written(tmp_path, capsys, plot):
    """Found as a new user: `estimate M.csv --out o.csv --plot x.csv` wrote o.csv, then ended in
    matplotlib's traceback (exit 1)."""
    _, csv = _inputs(tmp_path)
    assert main(["estimate", str(csv), "--out", str(tmp_path / "o.csv"), "--plot", str(tmp_path / plot)]) == 2
    err = capsys.readouterr().err
    assert f"--plot {tmp_path / plot}: expected an image file name ending in one of" in err and ".png" in err
    assert not (tmp_path / "o.csv").exists() and not (tmp_path / plot).exists()


def test_an_estimate_plot_with_an_image_suffix_is_drawn(tmp_path):
    _, csv = _inputs(tmp_path)
    png = tmp_path / "t.PNG"
    assert main(["estimate", str(csv), "--out", str(tmp_path / "o.csv"), "--plot", str(png)]) == 0
    assert (tmp_path / "o.csv").exists() and (tmp_path / "t.PNG").stat().st_size > 0


def _one_edit(draw_name: str, pos: int, char: str, op: int) -> str:
    pos = pos % (len(draw_name) + 1)
    if op == 0:
        return draw_name[:pos] + char + draw_name[pos:]
    pos = min(pos, len(draw_name) - 1)
    return draw_name[:pos] + draw_name[pos + 1:] if op == 1 else draw_name[:pos] + char + draw_name[pos + 1:]


def test_a_misspelt_set_name_is_exit_2_naming_the_closest_before_out_is_touched(tmp_path, monkeypatch):
    """Any one-letter typo of a method parameter (generated): exit 2 naming the typed name and
    a suggestion; before the fix the name was refused only after check had removed the
    counterexample files of an earlier check from --out."""
    _forbid(monkeypatch, "ebca.proofs.obligations", "discharge_all")
    out = tmp_path / "cx"
    out.mkdir()
    old = out / "counterexample-1.json"

    @settings(max_examples=40, deadline=None)
    @given(st.sampled_from(METHOD_KNOBS), st.integers(0, 40), st.sampled_from("aeiou_stx1"),
           st.integers(0, 2), st.sampled_from(["0", "1.5", "-2"]))
    def check(knob, pos, char, op, value):
        typo = _one_edit(knob, pos, char, op)
        if typo in METHOD_KNOBS:
            return
        old.write_text("{}")
        import contextlib
        import io

        err = io.StringIO()
        with contextlib.redirect_stderr(err):
            code = main(["check", str(DATA / "r6-short-path.toml"), "--budget", "6", "--out", str(out),
                         "--set", f"{typo}={value}"])
        text = err.getvalue()
        assert code == 2 and f"ebca: error: --set: {typo}: expected a known method parameter" in text
        assert "did you mean " in text and "Traceback" not in text
        assert old.read_text() == "{}"

    check()


@pytest.mark.parametrize(("sets", "named"), [
    (["request_lead_tau=1", "request_lead_tau=2"],
     "--set: request_lead_tau: expected each parameter set once"),
    (["=2"], "--set: =2: expected NAME=NUMBER"),
    (["request_lead_tau"], "--set: request_lead_tau: expected NAME=NUMBER"),
    (["request_lead_tau=two"], "--set: request_lead_tau: expected NAME=NUMBER"),
])
def test_a_set_given_twice_or_without_a_number_is_exit_2(monkeypatch, capsys, sets, named):
    """A repeated --set with two values took the last one without a word."""
    _forbid(monkeypatch, "ebca.proofs.obligations", "discharge_all")
    argv = ["check", str(DATA / "r6-short-path.toml"), "--no-sweep"]
    for s in sets:
        argv += ["--set", s]
    assert main(argv) == 2
    assert f"ebca: error: {named}" in capsys.readouterr().err


def test_a_set_given_twice_with_one_value_is_taken_once(tmp_path):
    js = tmp_path / "r.json"
    assert main(["check", str(DATA / "r6-short-path.toml"), "--no-sweep", "--json", str(js),
                 "--set", "retry_timeout_tau=2", "--set", "retry_timeout_tau=2.0"]) == 0
    assert json.loads(js.read_text())["overrides"] == {"retry_timeout_tau": 2.0}


def _cex_with(edit) -> dict:
    doc = _counterexample()
    doc["adversary"] = dict(doc["adversary"])
    edit(doc)
    return doc


# counterexample files of another version, or edited into another shape: (edit, field named, form)
_SHAPES = [
    (lambda d: d.update(format="ebca-counterexample/0"), "format", "a file of another ebca version"),
    (lambda d: d.update(format="ebca-counterexample/2"), "format", "a file of another ebca version"),
    (lambda d: d["adversary"].update(jerk_mps3=1.0), "adversary.jerk_mps3", "only the adversary fields"),
    (lambda d: d.update(method="newer"), "method", "'earlier' or 'proposed'"),
    (lambda d: d.pop("method"), "method", "'earlier' or 'proposed'"),
    (lambda d: d.update(method_overrides=[1]), "method_overrides", "a table NAME = NUMBER"),
    (lambda d: d.update(adversary=[1]), "adversary", "a table of the adversary's fields"),
    (lambda d: d["adversary"].update(lost_data=3), "adversary.lost_data", "a list"),
    (lambda d: d.update(fates={"0": [True, 0.1]}), "fates", "a list of [delivered, delay_s]"),
    (lambda d: d.update(fates=[[True, 0.1], [True]]), "fates[1]", "[delivered (true or false), delay_s"),
    (lambda d: d.update(fates=[[1, 0.1]]), "fates[0]", "[delivered (true or false), delay_s"),
    (lambda d: d.update(fates=[[True, "0.1"]]), "fates[0]", "[delivered (true or false), delay_s"),
] + [(lambda d, k=k: d["adversary"].pop(k), f"adversary.{k}", "the key")
     for k in ("deviation", "t_dev_s", "heading_deg", "delay_s", "lost_data", "lost_requests")]


@pytest.mark.parametrize(("edit", "named", "form"), _SHAPES, ids=[f"{n}-{i}" for i, (_, n, _) in
                                                                  enumerate(_SHAPES)])
def test_a_counterexample_of_another_shape_is_exit_2_naming_the_field(tmp_path, capsys, edit, named, form):
    """An adversary key this version does not know was ignored (the run replayed without it); a
    missing key or a short fate was named only as the whole table; a bad `method` as the
    embedded spec's scenario.method."""
    f = tmp_path / "cx.json"
    f.write_text(json.dumps(_cex_with(edit)), encoding="utf-8")
    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.json").write_text("{}")
    assert main(["replay", str(f), "--out", str(out), "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert f"ebca: error: {f}: {named}: expected" in err and form in err and "Traceback" not in err
    assert (out / "summary.json").read_text() == "{}"


def test_a_counterexample_with_a_top_level_field_of_another_version_replays_and_says_so(tmp_path, capsys):
    f = tmp_path / "cx.json"
    f.write_text(json.dumps(_cex_with(lambda d: d.update(ebca_version="9.9"))), encoding="utf-8")
    assert main(["replay", str(f), "--out", str(tmp_path / "out"), "--no-plots"]) == 0
    cap = capsys.readouterr()
    assert f"ebca: {f}: ignored field(s) 'ebca_version'" in cap.err and "identical" in cap.out
