"""Red team VIII (session 13): outsider specs written from spec/README.md alone (tests/data/red8/)
of what earlier rounds left out, and hostile edits of such a file.

* tests/data/red8/*.toml: specs `ebca check --budget 24 --falsify 2` holds and that survived
  bench/redteam.py's attacks (random, a_L-limited, adaptive, and the new shadow leader on its
  deviation tolerance; 0 runs below s_bar): 3-D encounters with the ground (a leader crawling
  under, rising onto, or crossing below a descending follower; the ground lemma 1 mm inside),
  accel_ball in 3-D, tau_max 5-10 ms with delta_max 20-60, the estimator on Rayleigh fading,
  an SNR cliff and a long-bad Gilbert-Elliott chain without a shared clock, a 120 s horizon,
  quadrotor followers in gusts with motor lag and quadrotor leaders pursuing (causal and centred
  smoothing, e_bar just above the least sufficient), a planar geofence, e_bar 1 mm above the
  tau bound, a leader that starts on a line through the follower's start, parks on its path, or
  doubles back; every obligation is decided for all of them here only where the CPU allows
  (OBLIGED), each one loads;
* tests/data/red8/refuted/*.toml: specs check refutes for the reason it named (the ground lemma,
  a leader too close for the first data, e_bar below the quadrotor's tracking error, a scripted
  loss window longer than delta_max), the message naming what to change;
* hand edits of red8 files (the radio, estimator, quadrotor, geofence and switch tables: wrong
  types, units, ranges, missing tables, non-UTF-8, a BOM): exit 2 naming file, field and form."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from ebca.model.spec import load_spec
from hypothesis import given, settings
from hypothesis import strategies as st

from ebca.cli import main

from .red_checks import assert_holds_with_sweep, failing, load_redteam

DATA = Path(__file__).resolve().parent / "data" / "red8"
HOLD = sorted(DATA.glob("*.toml"))
# the obligations `ebca check` named when it refuted each, and a phrase of what it said to change
REFUTED = {
    "r8-3d-underpass": ({"geofence"}, "ground lemma (refuted): the leader may be h_reach = 12.35 m"),
    "r8-follower-starts-on-leader-line": ({"initial_timeliness"}, "start the leader >= 1.308 m from "
                                          "follower.start_m"),
    "r8-quad-follower-gust-lag": ({"escape_lemma", "threshold"}, "least sufficient e_bar 1.7934 m"),
    "r8-tau-5ms-burst-over-delta": ({"channel"}, "network.delta_max"),
}
# decided here (each costs seconds of CPU): the thinnest and the ones with a new premise
OBLIGED = ["r8-3d-underpass-crawler", "r8-ebar-hair-above-tau-bound", "r8-quad-leader-causal-pursuit",
           "r8-tau-10ms-delta-20"]
# separation may rest on a measured premise: the estimator's confidence, a quadrotor's sup|delta|
STATISTICAL_OK = ("estimator", "quad")


def test_the_red8_set_is_at_least_15_specs_with_the_refuted_ones():
    assert len(HOLD) >= 15
    assert {p.stem for p in (DATA / "refuted").glob("*.toml")} == set(REFUTED)


@pytest.mark.parametrize("path", HOLD, ids=[p.stem for p in HOLD])
def test_a_red8_spec_loads_under_its_own_name(path):
    spec = load_spec(path)
    assert spec.name == path.stem and spec.method == "proposed"


@pytest.mark.parametrize("name", [p.stem for p in HOLD])
def test_a_red8_spec_that_survived_the_attacks_still_holds_on_its_obligations(tmp_path, name):
    js = tmp_path / "r.json"
    assert main(["check", str(DATA / f"{name}.toml"), "--no-sweep", "--json", str(js)]) == 0
    rep = json.loads(js.read_text())
    ok = ("proved", "statistical") if any(k in name for k in STATISTICAL_OK) else ("proved",)
    assert rep["holds"] and rep["separation"] in ok and not failing(rep)


def test_the_thinnest_red8_spec_holds_with_the_smallest_budgeted_sweep(tmp_path):
    assert_holds_with_sweep(DATA / "r8-ebar-hair-above-tau-bound.toml", 6, tmp_path)


@pytest.mark.parametrize("name", sorted(REFUTED))
def test_a_red8_spec_check_refutes_is_refuted_for_the_reason_it_named(tmp_path, capsys, name):
    obligations, phrase = REFUTED[name]
    js = tmp_path / "r.json"
    assert main(["check", str(DATA / "refuted" / f"{name}.toml"), "--no-sweep", "--json", str(js)]) == 1
    assert failing(json.loads(js.read_text())) == obligations
    assert phrase in " ".join(capsys.readouterr().out.split())


# ------------------------------------------------------------------ the shadow leader (bench)
_RT = load_redteam()
_SHADOWED = [p for p in HOLD if "quad" not in p.stem]


@given(k=st.integers(0, len(_SHADOWED) - 1), seed=st.integers(0, 2**31), kind=st.sampled_from(
    ["shadow", "shadow-intercept"]))
@settings(max_examples=40, deadline=None)
def test_the_shadow_leader_starts_at_the_spec_start_stays_on_track_and_within_v_l(k, seed, kind):
    """bench/redteam.py's shadow attack is inside Assumption 1 and the on-track rule: it starts where
    the spec says, its every position before the deviation is within deviation_tolerance_m of the
    plan it sends, and its speed (finite differences, 1 ms) never exceeds v_L,max."""
    spec = load_spec(_SHADOWED[k])
    factory, desc = _RT._shadow_leader(spec, np.random.default_rng(seed), kind)
    m = factory(lambda t: np.asarray(spec.follower_start_m, float))
    ts = np.arange(0.0, spec.horizon_s, 1e-3)
    ps = m.positions(ts)
    assert np.allclose(ps[0], spec.leader_start_m)
    before = ts <= m.switch_time_s
    sent = m.communicated(0.0)[1]
    dev = np.linalg.norm(ps[before] - sent.position(ts[before]), axis=1)
    assert dev.max() <= spec.deviation_tolerance_m
    speed = np.linalg.norm(np.diff(ps, axis=0), axis=1) / 1e-3
    assert speed.max() <= spec.leader_v_max_mps * (1 + 1e-6) + 1e-9
    if math.isfinite(m.switch_time_s):
        assert m.communicated(m.switch_time_s + 0.1)[0] >= 1  # after the deviation it says so


# ------------------------------------------------------------------ hostile hand edits
# (file, old text, new text, the field and form the error must name)
_EDITS = [
    ("r8-estimator-snr-cliff", "rician_k = 1.0", 'rician_k = "1"',
     "network.radio.rician_k: expected a number in [0, 10000] (write it without quotes)"),
    ("r8-estimator-snr-cliff", "snr_min_db = 25.0", "snr_min_db = 250.0",
     "network.radio.snr_min_db: expected a number in [-50, 100] dB"),
    ("r8-estimator-snr-cliff", "confidence = 0.999", "confidence = 99.9",  # percent
     "network.estimator.confidence: expected a number in (0.5, 1), found 99.9"),
    ("r8-estimator-snr-cliff", "confidence = 0.999", "confidence = 1.0",
     "network.estimator.confidence: expected a number in (0.5, 1), found 1.0"),
    ("r8-estimator-snr-cliff", "delta_max_cap = 20", "delta_max_cap = 20.0",
     "network.estimator.delta_max_cap: expected an integer in [1, 100]"),
    ("r8-estimator-snr-cliff", "bandwidth_hz = 50000.0", "bandwidth_hz = 5.0e10",
     "network.radio.bandwidth_hz: expected a number in [1, 1e+10] Hz"),
    ("r8-estimator-snr-cliff", "delta_max_cap = 20", 'delta_max_cap = 20\nenabled = "yes"',
     "network.estimator.enabled: expected true or false (no quotes)"),
    ("r8-estimator-snr-cliff", "seed = 73", "seed = -1",
     "network.radio.seed: expected an integer in [0, 4294967295]"),
    ("r8-estimator-snr-cliff", "tau_max_s = 0.3", 'tau_max_s = "300 ms"',
     "network.tau_max_s: expected a number in [0, 10] s"),
    ("r8-quad-follower-gust-lag", 'vehicle = "quadrotor"', 'vehicle = "Quadrotor"',
     "follower.vehicle: expected one of point_mass, quadrotor (did you mean 'quadrotor'?)"),
    ("r8-quad-follower-gust-lag", "gust_seed = 5", "gust_seed = 5\ntilt_max_deg = 90.0",
     "follower.quadrotor.tilt_max_deg: expected a number in (0, 90) degrees"),
    ("r8-quad-follower-gust-lag", "wind_force_n = [0.3, 0.0, 0.0]", "wind_force_n = [3.0, 0.0, 0.0]",
     "follower.quadrotor.wind_force_n: expected a force of norm <= disturbance_bound_n = 0.6 N"),
    ("r8-quad-follower-gust-lag", "gust_seed = 5", 'gust_seed = 5\nreference = "causal"',
     "follower.quadrotor.reference: expected a known key of [follower.quadrotor]"),
    ("r8-quad-follower-gust-lag", "a_max_mps2 = 10.0", "a_max_mps2 = 14.0",
     "follower.a_max_mps2: expected <= 11.51 m/s^2 (derived"),
    ("r8-quad-follower-gust-lag", "motor_time_constant_s = 0.02", "motor_time_constant_s = -0.02",
     "follower.quadrotor.motor_time_constant_s: expected a number in [0,"),
    ("r8-quad-leader-causal-pursuit", 'reference = "causal"', 'reference = "lagging"',
     "leader.quadrotor.reference: expected one of centred, causal"),
    ("r8-quad-leader-causal-pursuit", 'vehicle = "quadrotor"\n', "",
     'leader.quadrotor: expected no table unless vehicle = "quadrotor"'),
    ("r8-geofence-planar-box", "geofence_min_m = [-6.5, -6.5, -6.0]", "geofence_min_m = [10.5, -6.5, -6.0]",
     "safety.geofence_max_m: expected each coordinate > safety.geofence_min_m"),
    ("r8-geofence-planar-box", "geofence_max_m = [10.5, 6.5, 8.0]", "geofence_max_m = [10.5, 6.5]",
     "safety.geofence_max_m: expected [x, y, z] in metres (3 numbers)"),
    ("r8-switch-back-waypoints", 'policy = "switch"', 'policy = "pursuit"',
     'leader.actual.waypoints_m: expected no waypoints_m with policy = "pursuit"'),
    ("r8-switch-back-waypoints", "waypoints_m = [[3.5, -1.5, 1.0], [4.5, 1.5, 1.0], [5.5, -2.0, 1.0]]",
     "waypoints_m = [[3.5, -1.5], [4.5, 1.5]]", "leader.actual.waypoints_m[0]: expected [x, y, z] in metres"),
    ("r8-tau-10ms-delta-20", "delta_max = 20", "delta_max = 200",
     "network.delta_max: expected an integer in [0, 100]"),
    ("r8-horizon-120s-weaver", "horizon_s = 120.0", "horizon_s = 120.5",
     "scenario.horizon_s: expected a number in (0, 120] s"),
    ("r8-leader-parks-on-path", "waypoints_m = [[4.0, 0.0, 1.0]]", "waypoints_m = [[8.0, 0.5, 1.0]]",
     "leader.plan.waypoints_m[0]: expected a last waypoint (where the leader stops"),
    ("r8-ebar-hair-above-tau-bound", "jitter_s = 0.04", "jitter_s = 0.06",
     "network.tau_max_s: expected >= 0.22 s (tau_c + bits/rate + jitter)"),
]


@pytest.mark.parametrize(("name", "old", "new", "named"), _EDITS,
                         ids=[f"{i}-{n.split(':')[0]}" for i, (_, _, _, n) in enumerate(_EDITS)])
def test_a_hand_edited_red8_spec_is_exit_2_naming_file_field_and_form(tmp_path, capsys, name, old, new,
                                                                      named):
    base = (DATA / f"{name}.toml").read_text(encoding="utf-8")
    assert old in base
    p = tmp_path / "edited.toml"
    p.write_text(base.replace(old, new, 1), encoding="utf-8")
    assert main(["check", str(p), "--no-sweep"]) == 2
    err = " ".join(capsys.readouterr().err.split())
    assert f"{p}: {named}" in err and "Traceback" not in err


# Found by red team VIII: a [network.radio] header misspelt or left out is reported as a missing radio
# ("network.estimator: expected a [network.radio] table"), not as the unknown key of [network] the user
# wrote, against spec/README.md ("unknown keys ... are reported before a missing key of the same
# table"): model/spec.py raised the estimator's "needs a radio" before ne.finish() named [network]'s
# unknown keys (fixed: the radio check now runs after it).
@pytest.mark.parametrize(("old", "new", "named"), [
    ("[network.radio]", "[network.radios]", "network.radios: expected a known key of [network]"),
    ("[network.radio]\n", "", "network.bandwidth_hz: expected a known key of [network]"),
], ids=["radios", "no-header"])
def test_a_misspelt_or_missing_radio_header_is_named_as_the_unknown_key(tmp_path, capsys, old, new, named):
    p = tmp_path / "edited.toml"
    p.write_text((DATA / "r8-estimator-snr-cliff.toml").read_text().replace(old, new, 1), encoding="utf-8")
    assert main(["check", str(p), "--no-sweep"]) == 2
    assert f"{p}: {named}" in " ".join(capsys.readouterr().err.split())


_BASE = (DATA / "r8-geofence-planar-box.toml").read_bytes()


@pytest.mark.parametrize(("content", "named"), [
    (_BASE.replace(b"# A planar", "# Düsseldorf: a planar".encode("latin-1")),
     "(file): expected a UTF-8 text file (a TOML spec), found 'byte 0xfc at offset 3 is not UTF-8'"),
    (_BASE.decode().encode("utf-16"), "(file): expected a UTF-8 text file (a TOML spec)"),
    (_BASE.replace(b"[leader]", b"[leader]\x00"), "(syntax): expected valid TOML"),
    (_BASE[: len(_BASE) // 2], "(syntax): expected valid TOML"),
], ids=["latin-1", "utf-16", "nul", "truncated"])
def test_a_non_utf8_or_cut_red8_file_is_exit_2_naming_it(tmp_path, capsys, content, named):
    p = tmp_path / "x.toml"
    p.write_bytes(content)
    assert main(["check", str(p), "--no-sweep"]) == 2
    err = " ".join(capsys.readouterr().err.split())
    assert f"{p}: {named}" in err and "Traceback" not in err


def test_crlf_line_ends_load_as_the_same_spec(tmp_path):
    p = tmp_path / "crlf.toml"
    p.write_bytes(_BASE.replace(b"\n", b"\r\n"))
    a, b = load_spec(p), load_spec(DATA / "r8-geofence-planar-box.toml")
    assert repr(replace(a, source="")) == repr(replace(b, source=""))


def test_a_utf8_byte_order_mark_is_read_as_the_same_spec(tmp_path):
    """Found by red team VIII: a BOM (as Windows Notepad writes) read as 'Invalid statement (line 1,
    col 1)'. It carries no content, so the spec is the same as without it."""
    p = tmp_path / "bom.toml"
    p.write_bytes(b"\xef\xbb\xbf" + _BASE)
    a, b = load_spec(p), load_spec(DATA / "r8-geofence-planar-box.toml")
    assert repr(replace(a, source="")) == repr(replace(b, source=""))


def test_the_ground_lemma_advice_does_not_send_the_user_to_a_lower_ground(tmp_path, capsys):
    """Found by red team VIII: the advice said "lower safety.z_min_m", but a lower ground makes
    h_reach (leader z + V_L H - ground - ...) larger: the underpass with its ground 100 m lower is
    still refuted by the ground lemma."""
    src = (DATA / "refuted" / "r8-3d-underpass.toml").read_text(encoding="utf-8")
    assert main(["check", str(DATA / "refuted" / "r8-3d-underpass.toml"), "--no-sweep"]) == 1
    said = " ".join(capsys.readouterr().out.split())
    assert "lower safety.z_min_m where" not in said and "makes h_reach larger" in said
    assert "z_min_m" not in src  # its ground is the default z_min_m = 0 m
    p = tmp_path / "lower-ground.toml"
    p.write_text(src.replace("[safety]\n", "[safety]\nz_min_m = -100.0\n", 1), encoding="utf-8")
    js = tmp_path / "r.json"
    assert main(["check", str(p), "--no-sweep", "--json", str(js)]) == 1
    assert "geofence" in failing(json.loads(js.read_text()))


@pytest.mark.parametrize(("name", "noted"), [("r8-quad-leader-centred-pursuit", True),
                                            ("r8-quad-leader-causal-pursuit", False),
                                            ("r8-ebar-hair-above-tau-bound", False)])
def test_check_notes_a_quadrotor_leader_whose_holds_rests_on_previewing_its_motion(capsys, name, noted):
    """Found by red team VIII: a pursuing quadrotor leader with the default centred reference held
    with eps_L = 0.182 m, a premise (the leader previews 1.5 T of its own motion) that spec/README.md
    says an online pursuer cannot meet. check now says so; a causal or point-mass leader gets no note."""
    main(["check", str(DATA / f"{name}.toml"), "--no-sweep"])
    assert ("reference = \"centred\"" in capsys.readouterr().err) is noted
