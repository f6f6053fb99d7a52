"""Red team (bench/redteam.py): specs an outsider writes, hostile specs, and the regressions of
what the red team found. Hostile input is exit 2 with file, key and expected form, never a
traceback; a spec `ebca check` accepts must not collide under an adversary within its
assumptions."""

from __future__ import annotations

import copy
import math
import tomllib

import pytest
from ebca.model.spec import SpecError, load_spec, parse_spec
from ebca.spec import SCENARIOS
from hypothesis import given, settings
from hypothesis import strategies as st

from ebca.cli import main

from .tomlwrite import dumps

BASE = tomllib.loads((SCENARIOS / "paper-3.toml").read_text())


def _parking(last_waypoint, where: str = "plan") -> dict:
    """paper-3 with a leader whose waypoint path ends at `last_waypoint` (m, ENU)."""
    d = copy.deepcopy(BASE)
    path = {"speed_mps": 0.6, "waypoints_m": [[1.0, 5.0, 1.0], list(last_waypoint)]}
    if where == "plan":
        d["leader"]["plan"] = path
        d["leader"].pop("actual", None)
    else:
        d["leader"]["actual"] = {"policy": "switch", "switch_time_s": 1.5, **path}
    return d


@pytest.mark.parametrize("where", ["plan", "actual"])
def test_a_leader_parked_on_the_destination_is_exit_2_naming_the_waypoint(tmp_path, capsys, where):
    dest = BASE["follower"]["destination_m"]
    p = tmp_path / "park.toml"
    p.write_text(dumps(_parking([dest[0], dest[1] - 0.3, 1.0], where)))
    assert main(["check", str(p), "--no-sweep"]) == 2
    err = capsys.readouterr().err
    key = f"leader.{where}.waypoints_m[1]"
    assert str(p) in err and key in err and "s_bar + e_bar = 1.1 m" in err and "Traceback" not in err


@given(st.floats(0.0, 2 * math.pi), st.floats(0.0, 3.0))
@settings(max_examples=40, deadline=None)
def test_the_parking_rule_refuses_exactly_a_stop_within_s_bar_plus_e_bar(angle, dist):
    dest = BASE["follower"]["destination_m"]
    last = [dest[0] + dist * math.cos(angle), dest[1] + dist * math.sin(angle), 1.0]
    d = _parking(last)
    if dist < 1.1 - 1e-9:
        with pytest.raises(SpecError) as exc:
            parse_spec(d, "gen")
        assert exc.value.key == "leader.plan.waypoints_m[1]"
    elif dist > 1.1 + 1e-9:
        parse_spec(d, "gen")  # a stop farther away is a legal spec


def test_a_leader_that_stops_after_the_horizon_is_not_parked():
    dest = BASE["follower"]["destination_m"]
    d = _parking([dest[0], dest[1] - 0.3, 1.0])
    d["leader"]["plan"]["speed_mps"] = 0.1  # 1 m + ~3.6 m at 0.1 m/s: beyond the 12 s horizon
    parse_spec(d, "gen")


_HOSTILE = [
    ("safety.s_bar_m", "nan", "safety.s_bar_m"),
    ("network.tau_max_s", "inf", "network.tau_max_s"),
    ("scenario.horizon_s", "-3.0", "scenario.horizon_s"),
    ("leader.actual.switch_time_s", "-1.5", "leader.actual.switch_time_s"),
    ("leader.start_m", "[0.0, 2.5, 1.0]", "leader.start_m"),  # the follower inside s_bar + e_bar
    ("follower.start_m", "[0.0, 2.2]", "follower.start_m"),
    ("network.delta_max", "1.0", "network.delta_max"),
    ("safety.s_bar_m", '"0.6"', "safety.s_bar_m"),
]


@pytest.mark.parametrize(("key", "text", "named"), _HOSTILE)
def test_hostile_values_are_exit_2_naming_file_and_key(tmp_path, capsys, key, text, named):
    table, _, leaf = key.rpartition(".")
    lines, section = [], None
    for line in (SCENARIOS / "paper-3.toml").read_text().splitlines():
        s = line.strip()
        if s.startswith("["):
            section = s.split("]")[0].strip("[ ")
        elif section == table and s.split("=")[0].strip() == leaf:
            line = f"{leaf} = {text}"
        lines.append(line)
    p = tmp_path / "hostile.toml"
    p.write_text("\n".join(lines) + "\n")
    assert main(["check", str(p), "--no-sweep"]) == 2
    err = capsys.readouterr().err
    assert str(p) in err and named in err and "expected" in err and "Traceback" not in err


@pytest.mark.parametrize("raw", [b"\xff\xfe[scenario]\n", b"", b"[scenario]\nname = 'x'\n[scenario]\n"])
def test_binary_empty_or_broken_files_are_exit_2(tmp_path, capsys, raw):
    p = tmp_path / "raw.toml"
    p.write_bytes(raw)
    assert main(["simulate", str(p), "--no-plots", "--quiet", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert str(p) in err and "Traceback" not in err
    with pytest.raises(SpecError):
        load_spec(p)


def test_a_3d_spec_is_not_separation_proved_while_its_geofence_is_refuted():
    """Found by the red team: a 3-D spec (a ground at z = 0, the escape cone cut to d_z >= 0)
    printed "separation: proved" beside "geofence: refuted"; the exit code was 1, but the
    verdict of the separation itself (and the JSON's "separation") said the opposite."""
    from ebca.model.protocol import build_network
    from ebca.proofs.obligations import discharge_all, verdict_holds

    d = copy.deepcopy(BASE)
    d["follower"]["start_m"] = [0.0, 2.2, 2.0]
    d["follower"]["destination_m"] = [2.5, 6.530127, 2.0]
    spec = parse_spec(d, "3d")
    certs = {c.obligation: c for c in discharge_all(spec, build_network(spec))}
    assert certs["geofence"].verdict == "refuted"
    assert certs["separation"].verdict == "refuted" and "geofence" in certs["separation"].details["failing"]
    assert not verdict_holds(list(certs.values()))


def _redteam():
    from .red_checks import load_redteam
    return load_redteam()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_spec_whose_obligations_hold_survives_the_red_team_adversary(tmp_path, seed):
    """The red team's own adversary (bench/redteam.py: per-message random delays in
    [0, tau_max], losses of any kind within delta_max, a switch / zig-zag / intercepting
    leader) on its tightest spec (s_bar = 5 cm, e_bar = C + 5 mm, tau_max = 3 ms)."""
    from ebca.model.protocol import build_network
    from ebca.proofs.obligations import discharge_all, verdict_holds

    rt = _redteam()
    (name, path), = rt.write_specs(tmp_path, ["tiny-sbar-ebar"])
    spec = load_spec(path)
    if seed == 0:
        assert verdict_holds(discharge_all(spec, build_network(spec)))
    r = rt.attack_one((str(path), seed))
    assert r["error"] is None and r["min_s_m"] >= spec.s_bar_m, r


def test_a_timing_only_refutation_says_the_separation_still_holds(tmp_path, capsys):
    """Found by the red team: a leader 1.3 m abreast (parallel paths) refutes only
    initial_timeliness (the first data can come after the first event); check printed
    "refuted" with no word that s(t) >= s_bar is proved, which reads as "this spec collides"."""
    rt = _redteam()
    (name, path), = rt.write_specs(tmp_path, ["parallel-same-way"])
    assert main(["check", str(path), "--no-sweep"]) == 1
    out = capsys.readouterr().out
    assert "refuted: initial_timeliness" in out
    assert "timing only: the separation s(t) >= s_bar is proved" in out


@given(seed=st.integers(0, 2**31), delta=st.integers(1, 4),
       law=st.sampled_from(["max", "uniform", "bimodal"]),
       p=st.sampled_from([0.0, 0.3, 0.6]), lose=st.sets(st.integers(0, 59), max_size=12),
       kinds=st.lists(st.sampled_from([("data", "LF"), ("request", "FL"), ("ack", "FL")]), min_size=60,
                      max_size=60))
@settings(max_examples=60, deadline=None)
def test_the_adaptive_channel_keeps_the_prefix_and_assumption_3(seed, delta, law, p, lose, kinds):
    """The adaptive attacks (bench/redteam.py _adaptive) rest on two properties of ForcedChannel:
    before the first forced message every fate is the unforced run's (so what the adversary
    reacts to really happened), and forcing never loses more than delta_max in a row per
    direction nor delays beyond d_max (the adversary stays within Assumptions 2 and 3)."""
    import numpy as np
    from ebca.model.channel import Message

    rt = _redteam()
    msgs = [Message(k, d, 0.1 * i, i, False) for i, (k, d) in enumerate(kinds)]
    plain = rt.ForcedChannel(np.random.default_rng(seed), 0.2, delta, law, p)
    forced = rt.ForcedChannel(np.random.default_rng(seed), 0.2, delta, law, p, lose=lose,
                              delay={i: 5.0 for i in lose})
    a, b = [plain.fate(m) for m in msgs], [forced.fate(m) for m in msgs]
    first = min(lose, default=len(msgs))
    assert a[:first] == b[:first]
    run = {"LF": 0, "FL": 0}
    for i, (m, f) in enumerate(zip(msgs, b, strict=True)):
        if i in lose:  # forced: lost unless that would make delta_max + 1 in a row
            assert f.delivered == (run[m.direction] >= delta)
        run[m.direction] = run[m.direction] + 1 if not f.delivered else 0
        assert run[m.direction] <= delta
    assert all(0.0 <= f.delay_s <= 0.2 for f in b)
    assert all(b[i].delay_s == 0.2 for i in lose)  # (asked 5 s: clipped to d_max)


def _accel_unsync(clock: str, allow: bool) -> dict:
    """Red team III's `r3-accel-ball-unsync`: paper-3's geometry with the accel_ball set, a straight
    leader within a_L = 0.2 m/s^2, jittery delays (0.18-0.3 s), and the given clock."""
    d = copy.deepcopy(BASE)
    d["scenario"].update(prediction_set="accel_ball", allow_assumption_violations=allow, horizon_s=8.0)
    d["leader"].update(a_max_mps2=0.2)
    d["leader"].pop("actual", None)
    d["leader"]["plan"] = {"heading_deg": -90.0, "speed_mps": 0.8}
    d["leader"]["start_m"] = [1.5, 6.0, 1.0]
    d["safety"]["e_bar_m"] = 0.7
    d["network"].update(tau_max_s=0.3, jitter_s=0.12, clock=clock)
    d["network"].pop("losses", None)
    return d


@pytest.mark.parametrize("clock", ["unsynchronised", "synchronised"])
def test_the_accel_ball_set_holds_the_leader_only_with_synchronised_clocks(clock):
    """Red team III found `ebca check` exit 0 on an accel_ball spec with unsynchronised clocks
    although the follower's set misses the simulated leader by up to ~0.15 m: a sample dated
    earlier than its send time shifts the acceleration ball's centre along v_s. Now the loader
    refuses the combination, and with assumption violations allowed the accel_ball obligation
    refutes it; with synchronised clocks the leader stays inside every set and it is proved."""
    from unittest import mock

    import numpy as np
    from ebca.model import rules
    from ebca.model.protocol import build_network
    from ebca.model.simulator import simulate
    from ebca.proofs.obligations import discharge_all

    if clock == "unsynchronised":
        with pytest.raises(SpecError, match="network.clock"):
            parse_spec(_accel_unsync(clock, allow=False), "x")
    spec = parse_spec(_accel_unsync(clock, allow=True), "x")
    sets, real = [], rules._new_set

    def recording(*args):
        sets.append(real(*args))
        return sets[-1]

    with mock.patch.object(rules, "_new_set", recording):
        run = simulate(spec)
    motion = run.world.leader.motion
    outside = 0.0
    for s in sets[1:]:  # (the first is the leader's start, exact)
        ts = np.linspace(s.sample_time_s, s.sample_time_s + 1.0, 51)
        outside = max(outside, float(s.distance(np.array([motion.position(float(t)) for t in ts]), ts).max()))
    certs = {c.obligation: c for c in discharge_all(spec, build_network(spec))}
    if clock == "unsynchronised":
        assert outside > 0.05 and certs["accel_ball"].verdict == "refuted"
        assert certs["separation"].verdict == "refuted"
    else:
        assert outside <= 1e-9 and certs["accel_ball"].verdict == "proved", certs["accel_ball"].details


@given(kind=st.sampled_from(["a-turn", "a-brake", "a-speed-up", "a-intercept", "a-pursuit", "a-lead-pursuit",
                             "a-brake-go"]),
       a_l=st.floats(0.2, 6.0), v0=st.floats(0.05, 1.0), vl=st.floats(1.0, 1.5), t_dev=st.floats(0.0, 2.0),
       heading=st.floats(-math.pi, math.pi), turn=st.floats(0.1, 7.0), side=st.sampled_from([-1.0, 1.0]),
       t_s=st.floats(0.0, 3.5), age=st.floats(0.0, 1.5))
@settings(max_examples=20, deadline=None)
def test_the_smooth_leader_respects_a_l_and_stays_in_every_acceleration_ball(
        kind, a_l, v0, vl, t_dev, heading, turn, side, t_s, age):
    """The red team's a_L-respecting leader (bench/redteam.py SmoothLeader): |a| <= a_L and
    |v| <= v_L at every step, position and velocity continuous (velocity the derivative of the
    position), and so, from any sample (p_s, v_s) at t_s, the leader stays in the accel_ball
    premise's ball B(p_s + v_s tau, a_L tau^2 / 2), what model/prediction.AccelBall assumes."""
    import numpy as np
    from ebca.model.trajectory import Polyline

    rt = _redteam()
    d = np.array([math.cos(heading), math.sin(heading), 0.0])
    plan = Polyline(np.stack([np.zeros(3), d * v0 * 1e4]), v0, 0.0)
    follower = lambda t: np.array([2.0 + 0.3 * t, 1.0, 0.0])  # noqa: E731
    leader = rt.SmoothLeader(plan, t_dev, kind, a_l, vl, follower, speed_mps=vl, turn_rad=turn,
                             axis=(0.0, 0.0, side), aim_m=(3.0, -2.0, 0.0), lead_s=0.5, target_speed_mps=0.0)
    ts = np.linspace(0.0, 5.0, 1001)
    pos = leader.positions(ts)
    vel = leader.velocities(ts)
    acc = leader.accelerations()
    assert len(acc) > 100
    assert np.linalg.norm(acc, axis=1).max() <= a_l * (1 + 1e-9)
    assert np.linalg.norm(vel, axis=1).max() <= vl * (1 + 1e-9)
    h = 1e-6  # continuity and velocity = d position / dt, across t_dev and the grid nodes
    for t in (t_dev, t_dev + 0.0123, 3.3):
        fd = (leader.positions(np.array([t + h]))[0] - leader.positions(np.array([t - h]))[0]) / (2 * h)
        assert np.allclose(fd, leader.velocity(t), atol=1e-4)
    ps, vs = leader.positions(np.array([t_s]))[0], leader.velocity(t_s)
    tau = np.linspace(0.0, age, 61)
    off = leader.positions(t_s + tau) - (ps + vs * tau[:, None])
    assert (np.linalg.norm(off, axis=1) <= 0.5 * a_l * tau**2 + 1e-9).all()
    assert np.allclose(pos[ts <= t_dev], plan.position(ts[ts <= t_dev]))
