"""Red team VII (session 12): hand-written outsider specs (tests/data/red7/) of geometries and
networks the project was never tuned on, and hostile edits of such a file.

* tests/data/red7/*.toml: specs `ebca check --budget 24` holds and that survived bench/redteam.py's
  attacks (random leaders within v_L,max and a_L, delays in [0, tau_max], losses within delta_max,
  adaptive attacks; 0 runs below s_bar): their obligations still hold, four of them with the
  smallest budgeted sweep too (min s >= s_bar); r7-sbar-40m-fast (s_bar 40 m at 15-20 m/s) only on
  its obligations: none of its runs finished within the attacks' time limit (minutes a run);
* tests/data/red7/refuted/*.toml: specs check refutes, each for the reason it named (a geofence and
  ground an escape leaves within the horizon, a leader too close for the first data, the earlier
  method on a lossy channel), and the message names the failing part and the keys that fix it;
* hand edits of a red7 file (wrong types, units off by 1000, NaN / inf, missing and unknown keys,
  empty and binary files): exit 2 naming the file, the field and the expected form, no traceback."""

from __future__ import annotations

from pathlib import Path

import pytest

from ebca.cli import main

from .red_checks import assert_holds_on_obligations, assert_holds_with_sweep, assert_refuted_for

DATA = Path(__file__).resolve().parent / "data" / "red7"
HOLD = sorted(DATA.glob("*.toml"))
# the obligations `ebca check` named when it refuted each (session 12, --budget 24)
REFUTED = {"r7-3d-floor-ceiling": {"geofence"}, "r7-horizon-1s": {"initial_timeliness"},
           "r7-parallel-offset-1.12": {"initial_timeliness"},
           "r7-earlier-lossy": {"set_soundness", "timeliness", "event_rule"}}



def test_the_red7_set_is_at_least_12_specs_with_the_refuted_ones():
    assert len(HOLD) + len(REFUTED) >= 12
    assert {p.stem for p in (DATA / "refuted").glob("*.toml")} == set(REFUTED)


@pytest.mark.parametrize("path", HOLD, ids=[p.stem for p in HOLD])
def test_a_red7_spec_that_survived_the_attacks_still_holds_on_its_obligations(tmp_path, path):
    assert_holds_on_obligations(path, tmp_path)


# the closest of the attacked specs whose runs are short (the 90-s and the 40-m ones take minutes)
SWEPT = ["r7-sbar-1cm", "r7-rear-same-line-lossy", "r7-tau-at-feasibility-limit", "r7-vf-barely-above-vl"]


@pytest.mark.parametrize("name", SWEPT)
def test_a_red7_spec_holds_with_the_smallest_budgeted_sweep(tmp_path, name):
    assert_holds_with_sweep(DATA / f"{name}.toml", 6, tmp_path)


@pytest.mark.parametrize("name", sorted(REFUTED))
def test_a_red7_spec_check_refutes_is_refuted_for_the_reason_it_named(tmp_path, name):
    assert_refuted_for(DATA / "refuted" / f"{name}.toml", REFUTED[name], tmp_path)


def test_a_refuted_geofence_names_the_failing_parts_their_numbers_and_the_keys_to_change(capsys):
    """Found by red team VII: a geofence refutation printed only its claim ("the follower stays
    inside the fence and the escape lemma closes with the fence"), neither the part that failed
    (reach, ground lemma) nor what to change."""
    assert main(["check", str(DATA / "refuted" / "r7-3d-floor-ceiling.toml"), "--no-sweep"]) == 1
    out = " ".join(capsys.readouterr().out.split())
    assert "geofence: reach (refuted): an escape can carry the follower V_F H + eps = 12 m" in out
    assert "nearest wall is 2 m" in out and "scenario.horizon_s to <= 1.667 s" in out
    assert "ground lemma (refuted): the leader may be h_reach = 10.35 m" in out
    assert "raise safety.e_bar_m" in out


# ------------------------------------------------------------------ hostile hand edits
_BASE = (DATA / "r7-dest-on-leader-path.toml").read_text(encoding="utf-8")

# (old text, new text, the field and form the error must name)
_EDITS = [
    ("s_bar_m = 0.6", 's_bar_m = "0.6"', "safety.s_bar_m: expected a number in (0, 100] m (write it without"),
    ("s_bar_m = 0.6", "s_bar_m = 600.0", "safety.s_bar_m: expected a number in (0, 100] m"),  # mm
    ("tau_max_s = 0.11", "tau_max_s = 110.0", "network.tau_max_s: expected a number in [0, 10] s"),  # ms
    ("rate_bps = 40000.0", "rate_bps = 40.0", "network.tau_max_s: expected >= 60.05 s"),  # kbit/s
    ("horizon_s = 18.0", "horizon_s = 18000.0", "scenario.horizon_s: expected a number in (0, 120] s"),
    ("e_bar_m = 0.5", "e_bar_m = nan", "safety.e_bar_m: expected a finite number"),
    ("start_m = [0.0, 0.0, 1.0]", "start_m = [0.0, inf, 1.0]", "follower.start_m[1]: expected a finite"),
    ("tau_max_s = 0.11", "tau_max_s = -inf", "network.tau_max_s: expected a finite number"),
    ('name = "r7-dest-on-leader-path"', "", "scenario.name: expected a string"),
    ("v_max_mps = 0.8", "", "leader.v_max_mps: expected a number"),
    ("e_bar_m = 0.5", "e_bar_m = 0.5\nebar = 0.4", "safety.ebar: expected a known key of [safety]"),
    ("[network]", "[netwrok]", "netwrok: expected a known key of the top level"),
    ("cruise_speed_mps = 0.6", "cruise_speed_mps = true", "follower.cruise_speed_mps: expected a number"),
    ("destination_m = [4.0, 0.0, 1.0]", "destination_m = [4.0, 0.0]",
     "follower.destination_m: expected [x, y, z] in metres (3 numbers)"),
    ("destination_m = [4.0, 0.0, 1.0]", 'destination_m = "4,0,1"',
     "follower.destination_m: expected [x, y, z]"),
    ("delta_max = 1", "delta_max = 1.5", "network.delta_max: expected an integer in [0, 100]"),
    ("delta_max = 1", "delta_max = 99999999999999999999", "network.delta_max: expected an integer"),
    ("e_bar_m = 0.5", "e_bar_m = 0.5\ne_bar_m = 0.6", "(syntax): expected valid TOML"),
    ("[scenario]", "[[scenario]]", "scenario: expected a table [scenario]"),
    ("horizon_s = 18.0", "horizon_s = 1979-05-27", "scenario.horizon_s: expected a number"),
    ('method = "proposed"', 'method = "Proposed"', "scenario.method: expected one of earlier, proposed"),
    ("heading_deg = -90.0", "waypoints_m = [4.0, 0.0, 1.0]",
     "leader.plan.waypoints_m[0]: expected [x, y, z]"),
    ("start_m = [4.0, 6.5, 1.0]", "start_m = [0.5, 0.0, 1.0]",
     "leader.start_m: expected a start at least s_bar + e_bar = 1.1 m from follower.start_m"),
]


@pytest.mark.parametrize(("old", "new", "named"), _EDITS, ids=[f"{i}-{n.split(':')[0]}" for i, (_, _, n)
                                                             in enumerate(_EDITS)])
def test_a_hand_edited_red7_spec_is_exit_2_naming_file_field_and_form(tmp_path, capsys, old, new, named):
    assert old in _BASE
    p = tmp_path / "edited.toml"
    p.write_text(_BASE.replace(old, new, 1), encoding="utf-8")
    assert main(["check", str(p), "--no-sweep"]) == 2
    err = " ".join(capsys.readouterr().err.split())
    assert f"{p}: {named}" in err and "Traceback" not in err


@pytest.mark.parametrize(("content", "named"), [
    (b"", "(file): expected a TOML spec with [scenario], [safety], [follower], [leader], "
          "found 'an empty file'"),
    (b"\xff\xfe\x00garbage", "(file): expected a UTF-8 text file (a TOML spec)"),
    (b"   \n# only a comment\n", "scenario: expected a table"),
    (b"[scenario\nname=", "(syntax): expected valid TOML"),
], ids=["empty", "binary", "comment-only", "syntax"])
def test_an_empty_binary_or_broken_file_is_exit_2_naming_it(tmp_path, capsys, content, named):
    p = tmp_path / "x.toml"
    p.write_bytes(content)
    assert main(["check", str(p), "--no-sweep"]) == 2
    err = " ".join(capsys.readouterr().err.split())
    assert f"{p}: {named}" in err and "Traceback" not in err
