"""The paper's Section 6 results, from the shipped spec files."""

from __future__ import annotations

from dataclasses import replace

from ebca.model.outputs import summarize
from ebca.model.simulator import simulate


def _events(run, kind):
    return [ev for ev in run.events if ev["kind"] == kind]


def test_scenario_1_perfect_network_earlier_method_is_collision_free(scenario_runs):
    spec, run, s = scenario_runs["paper-1"]
    assert spec.method == "earlier" and spec.network.perfect
    assert s["collision_free"] and s["min_separation_m"] > spec.s_bar_m
    e1 = s["e1_times_s"]
    assert e1[0] == 0.0  # (6) holds at t = 0 for the nominal paths
    assert s["reached_destination"] and s["returned_to_path_s"] is not None
    assert s["messages_lost"] == 0


def test_scenario_2_earlier_method_breaks_s_bar_near_2_8_s(scenario_runs):
    spec, run, s = scenario_runs["paper-2"]
    assert not s["collision_free"]
    assert 2.5 <= s["first_violation_s"] <= 3.2
    # the follower kept its evasive plan through the loss: no e2 before the violation
    assert all(t > s["first_violation_s"] for t in s["e2_times_s"])


def test_scenario_3_proposed_method_handles_the_lost_packet(scenario_runs):
    spec, run, s = scenario_runs["paper-3"]
    assert s["collision_free"]
    loss = _events(run, "loss")
    assert len(loss) == 1 and loss[0]["message"] == "data"
    t_loss = loss[0]["t"]
    assert 1.75 <= t_loss <= 1.95  # sent at t_c,2 = t_2 - tau_max
    e2 = s["e2_times_s"]
    assert len(e2) >= 1 and 1.9 <= e2[0] <= 2.05 and e2[0] >= t_loss + spec.network.tau_max_s - 1e-9
    data_after = [ev["t"] for ev in _events(run, "receive") if ev["message"] == "data"
                  and ev["t"] > e2[0]]
    assert 2.1 <= data_after[0] <= 2.2  # the resent data arrive at about 2.15 s
    e1_after = [t for t in s["e1_times_s"] if t >= data_after[0]]
    assert e1_after and abs(e1_after[0] - data_after[0]) < 1e-9
    sched = [ev for ev in _events(run, "schedule") if ev["t"] >= data_after[0]]
    assert sched and sched[0]["event_times_s"]  # new future times predicted...
    req = [ev for ev in _events(run, "send") if ev["message"] == "request" and ev["t"] >= e1_after[0]]
    assert req  # ...and sent to the leader
    assert s["returned_to_path_s"] is not None and s["returned_to_path_s"] < 9.0
    assert s["reached_destination"]
    assert s["follower_max_speed_mps"] <= spec.follower_v_max_mps * (1 + 1e-6)
    assert s["follower_max_accel_mps2"] <= spec.follower_a_max_mps2 * (1 + 1e-6)


def test_proposed_needs_no_more_messages_than_earlier_on_scenario_1(scenario_runs):
    """With NACK recovery no more messages in all; with Fig. 7's ACKs no more requests + data
    (each ACK is a 64-bit confirmation that the earlier method has no counterpart for)."""
    spec, _, s_earlier = scenario_runs["paper-1"]
    s_ack = summarize(simulate(spec.with_method("proposed")))
    nack = replace(spec, network=replace(spec.network, recovery="nack")).with_method("proposed")
    s_nack = summarize(simulate(nack))
    assert s_ack["collision_free"] and s_nack["collision_free"]
    assert s_nack["messages_sent"] <= s_earlier["messages_sent"]
    payload = lambda s: s["messages_by_kind"].get("request", 0) + s["messages_by_kind"]["data"]  # noqa: E731
    assert payload(s_ack) <= payload(s_earlier)
    assert s_nack["messages_by_kind"].get("ack", 0) == 0


def test_nack_recovery_handles_the_scenario_3_loss(scenario_runs):
    spec, _, _ = scenario_runs["paper-3"]
    run = simulate(replace(spec, network=replace(spec.network, recovery="nack")))
    s = summarize(run)
    assert s["collision_free"] and s["messages_lost"] == 1 and s["e2_times_s"]
    assert not [e for e in run.events if e["kind"] == "send" and e["message"] == "ack"]


def test_proposed_method_is_safe_on_scenario_2_network(scenario_runs):
    spec, _, _ = scenario_runs["paper-2"]
    s = summarize(simulate(spec.with_method("proposed")))
    assert s["collision_free"]


def test_point_mass_flies_within_its_bounds_on_every_scenario(scenario_runs):
    for spec, run, _ in scenario_runs.values():
        rep = run.vehicle.check(run.follower_actual, 0.0, spec.horizon_s)
        assert rep.within_bounds, (spec.name, rep)
        assert rep.max_speed_mps <= spec.follower_v_max_mps * (1 + 1e-6)
