"""The radio channel and the filterpy network estimator: honest bounds, robust input."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from ebca.model.channel import Message
from ebca.model.estimator import EstimatorSettings, NetworkEstimator
from ebca.model.radio import RadioChannel, RadioSpec, rate_bps
from hypothesis import given, settings
from hypothesis import strategies as st

from ebca.cli import main

BITS = {"request": 64, "data": 2400, "ack": 64, "nack": 64}


def _run(radio, conf, n=1500, seed=0, warmup=100):
    ch = RadioChannel(radio, 0.09, BITS)
    est = NetworkEstimator(radio, 0.09, 2400, 2.0, EstimatorSettings(confidence=conf))
    rng = np.random.default_rng(seed)
    d, t = 3.0, 0.0
    covered, runs, run, bounds = [], [], 0, []
    for i in range(n):
        t += 0.2
        d = float(np.clip(d + rng.normal(0, 0.2), 1, 30))
        b = est.bounds(d)
        m = Message("data", "LF", t, i, True)
        m.distance_m = d
        f = ch.fate(m)
        if f.delivered:
            if i > warmup:
                covered.append(f.delay_s <= b.tau_max_s)
                bounds.append(b.delta_max)
            est.delivered(t, d, m.payload["snr_db"])
            if run:
                runs.append(run)
            run = 0
        else:
            est.lost(t)
            run += 1
    return est, np.array(covered), runs, bounds


@settings(max_examples=8)
@given(seed=st.integers(0, 10_000), k=st.floats(2.0, 12.0), n_exp=st.floats(2.0, 3.5),
       p_gb=st.floats(0.0, 0.1))
def test_delay_bound_covers_at_least_the_stated_confidence(seed, k, n_exp, p_gb):
    radio = RadioSpec(seed=seed, rician_k=k, path_loss_exponent=n_exp, p_good_to_bad=p_gb)
    est, covered, runs, bounds = _run(radio, 0.99, seed=seed)
    assert covered.mean() >= 0.99 - 0.01, covered.mean()  # 1 % sampling slack on ~1,400 draws
    if runs:
        # the loss-run bound in force is exceeded by at most a few runs
        assert np.mean([r > bounds[-1] for r in runs]) <= 0.02


def test_estimate_converges_to_the_true_path_loss():
    radio = RadioSpec(seed=5, path_loss_exponent=3.1, tx_power_dbm=4.0)
    est, *_ = _run(radio, 0.999, n=3000, seed=5)
    s = est.state()
    assert abs(s["c1"] - 3.1) < 0.3 and s["sd_c1"] < 0.3
    assert abs(s["c0_db"] - (4.0 - 40.0 + 90.0)) < 4.0


def test_no_data_gives_the_conservative_prior_bound():
    radio = RadioSpec()
    est = NetworkEstimator(radio, 0.09, 2400, 2.0)
    slowest = 0.09 + 2400 / float(rate_bps(radio, radio.snr_min_db)) + radio.jitter_s
    b = est.bounds(20.0)
    assert b.tau_max_s <= slowest + 1e-12 and b.tau_max_s >= 0.09
    far = est.bounds(1e4)
    assert abs(far.tau_max_s - slowest) < 1e-12  # never optimistic where nothing is known
    assert b.delta_max >= 1


@pytest.mark.parametrize("bad", [math.nan, math.inf, -1e9, 1e9, None])
def test_degenerate_measurements_are_rejected_not_used(bad):
    est = NetworkEstimator(RadioSpec(), 0.09, 2400, 2.0)
    before = est.bounds(5.0)
    assert not est.delivered(1.0, 5.0, bad)
    assert not est.delivered(1.0, -3.0, 20.0)
    assert not est.delivered(1.0, math.nan, 20.0)
    after = est.bounds(5.0)
    assert after.tau_max_s == pytest.approx(before.tau_max_s) and est.rejected >= 3


def test_outliers_do_not_make_bounds_optimistic():
    radio = RadioSpec(seed=2)
    est, *_ = _run(radio, 0.99, n=400, seed=2)
    ref = est.bounds(5.0).tau_max_s
    for _ in range(20):
        est.delivered(100.0, 5.0, 150.0)  # absurdly good SNR, repeated
    assert est.bounds(5.0).tau_max_s >= ref * 0.9


def test_estimate_cli(tmp_path):
    src = tmp_path / "m.csv"
    src.write_text("t,distance_m,rtt_s,delivered,snr_db\n0,3,0.3,1,25\n0.3,3.2,,0,\n"
                   "0.6,3.1,0.31,1,\n0.9,nan,0.3,1,20\n1.2,3.3,0.29,1,24\n")
    out = tmp_path / "o.csv"
    assert main(["estimate", str(src), "--out", str(out), "--confidence", "0.99"]) == 0
    lines = out.read_text().splitlines()
    assert lines[0].startswith("t,tau_max_s,delta_max")
    assert len(lines) == 6
    assert lines[4].endswith(",0")  # the nan row is not used
    bad = tmp_path / "bad.csv"
    bad.write_text("time,distance_m\n0,1\n")
    assert main(["estimate", str(bad), "--out", str(tmp_path / "x.csv")]) == 2
    assert not (tmp_path / "x.csv").exists()


def test_simulation_uses_the_estimators_bounds():
    from ebca.model.outputs import summarize
    from ebca.model.simulator import simulate
    from ebca.model.spec import load_spec
    from ebca.spec import SCENARIOS

    spec = load_spec(SCENARIOS / "channel-degrading.toml")
    run = simulate(spec)
    est = [e for e in run.events if e["kind"] == "estimate"]
    assert len(est) >= 5
    taus = [e["tau_max_s"] for e in est]
    assert min(taus) < max(taus)  # the bound moves with the measurements
    assert summarize(run)["collision_free"]


def _constant_delay_run(spec, delay_s, clock):
    """paper-3's geometry, the leader pursuing at v_L,max from 1.5 s, every delay = delay_s."""
    from ebca.model.outputs import summarize
    from ebca.model.protocol import build_network
    from ebca.model.simulator import Simulator
    from ebca.proofs.exhaustive import Adversary, AdversaryChannel, spec_with_adversary

    adv = Adversary("pursuit", 1.5, 0.0, delay_s)
    s = spec_with_adversary(replace(spec, network=replace(spec.network, clock=clock)), adv)
    return summarize(Simulator(s, AdversaryChannel(adv), network=build_network(s)).run())


@settings(max_examples=6)
@given(factor=st.floats(0.0, 3.0))
def test_unsynchronised_clocks_make_the_set_rest_on_tau_max(factor):
    """With stamps the set holds the leader whatever the delay; without a shared clock
    data are dated receipt - tau_max, so the leader can leave the set, but never by more
    than v_L,max * (delay - tau_max) (proofs/README section 7)."""
    from ebca.model.spec import load_spec
    from ebca.spec import SCENARIOS

    spec = replace(load_spec(SCENARIOS / "paper-3.toml"), allow_assumption_violations=True,
                   horizon_s=6.0)
    tau, vl = spec.network.tau_max_s, spec.leader_v_max_mps
    delay = factor * tau
    synced = _constant_delay_run(spec, delay, "synchronised")
    unsynced = _constant_delay_run(spec, delay, "unsynchronised")
    assert synced["leader_outside_set_m"] <= 1e-9
    assert unsynced["leader_outside_set_m"] <= vl * max(delay - tau, 0.0) + 1e-9
    assert (unsynced["deliveries_later_than_tau_max"] > 0) == (delay > tau + 1e-12)


def test_shipped_channel_pair_shows_why_the_estimate_matters():
    """A pursuing leader, a slow radio, no shared clock, e_bar just above the closure: with
    a fixed optimistic tau_max Assumption 2 breaks at run time, the leader leaves the
    prediction set and s(t) drops below s_bar; with the estimator none of it happens."""
    from ebca.model.outputs import summarize
    from ebca.model.simulator import simulate
    from ebca.model.spec import load_spec
    from ebca.spec import SCENARIOS

    est = summarize(simulate(load_spec(SCENARIOS / "channel-degrading.toml")))
    fixed = summarize(simulate(load_spec(SCENARIOS / "channel-degrading-fixed.toml")))
    assert est["collision_free"] and est["leader_outside_set_m"] <= 1e-9
    assert est["deliveries_later_than_tau_max"] <= 2
    assert not fixed["collision_free"]
    assert fixed["leader_outside_set_m"] > 1e-3
    assert fixed["deliveries_later_than_tau_max"] > 10
    # the collision is the set's shortfall: s_bar minus the minimum is at most its size
    assert fixed["s_bar_m"] - fixed["min_separation_m"] <= fixed["leader_outside_set_m"] + 1e-6


def test_check_refutes_set_soundness_for_a_fixed_bound_without_clocks():
    from ebca.model.protocol import build_network
    from ebca.model.spec import load_spec
    from ebca.proofs.obligations import discharge_all
    from ebca.spec import SCENARIOS

    def verdicts(spec):
        return {c.obligation: c for c in discharge_all(spec, build_network(spec))}

    fixed = load_spec(SCENARIOS / "channel-degrading-fixed.toml")
    v = verdicts(fixed)
    assert v["set_soundness"].verdict == "refuted" and v["separation"].verdict == "refuted"
    worst = fixed.network.worst_delay_s()
    shortfall = fixed.leader_v_max_mps * (worst - fixed.network.tau_max_s)
    assert v["set_soundness"].margin == pytest.approx(-shortfall, rel=1e-9)
    cex = v["set_soundness"].counterexample
    assert cex["delta"] <= worst - fixed.network.tau_max_s + 1e-9 and cex["delta"] > 0
    synced = replace(fixed, network=replace(fixed.network, clock="synchronised"))
    assert verdicts(synced)["set_soundness"].holds
    est = verdicts(load_spec(SCENARIOS / "channel-degrading.toml"))
    assert est["set_soundness"].holds and est["timeliness"].holds and est["separation"].holds
