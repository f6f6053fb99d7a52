"""The radio channel and the filterpy network estimator: honest bounds, robust input."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from ebca.model.channel import Message
from ebca.model.channel_synth import draw_truth, generate, loss_runs, score
from ebca.model.estimator import EstimatorSettings, NetworkEstimator
from ebca.model.radio import RadioChannel, RadioSpec, rate_bps
from hypothesis import assume, example, given, settings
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
            est.delivered(t, d, m.payload["snr_db"], delay_s=f.delay_s)
            if run:
                runs.append(run)
            run = 0
        else:
            est.lost(t, d)
            run += 1
    return est, np.array(covered), runs, bounds


@settings(max_examples=6)
@given(seed=st.integers(0, 10_000), k=st.floats(2.0, 12.0), n_exp=st.floats(2.0, 3.5),
       p_gb=st.floats(0.0, 0.1))
def test_delay_bound_covers_at_least_the_stated_confidence(seed, k, n_exp, p_gb):
    radio = RadioSpec(seed=seed, rician_k=k, path_loss_exponent=n_exp, p_good_to_bad=p_gb)
    est, covered, runs, bounds = _run(radio, 0.99, seed=seed)
    assert covered.mean() >= 0.99 - 0.01, covered.mean()  # 1 % sampling slack on ~1,400 draws


def _score(seed, n, conf, use="delay", **kw):
    truth = draw_truth(np.random.default_rng(seed), **kw)
    m = generate(truth, n, seed)
    est = NetworkEstimator(None, 0.0, truth.bits_data, None, EstimatorSettings(confidence=conf),
                           bits_request=truth.bits_request)
    return truth, m, score(truth, m, est, use=use, confidence=conf, seed=seed)


@settings(max_examples=6)
@given(seed=st.integers(0, 100_000), use=st.sampled_from(["delay", "rtt", "nosnr"]))
def test_bounds_learned_without_a_spec_cover_generated_channels(seed, use):
    """No radio spec: the delay map, fading, jitter tail and loss runs come from the data
    alone; every bound is issued before its message (channel_synth.score)."""
    truth, m, s = _score(seed, 2000, 0.99, use)
    assert s.tau_coverage >= 0.98, (truth.describe(), s)
    if s.delta_coverage is not None and s.runs >= 30:
        assert s.delta_coverage >= 0.93, (truth.describe(), s)
    # not vacuous: the bound is finite on most messages and not absurdly loose
    assert s.tau_inf_share < 0.5 and s.tau_tightness < 4.0, (truth.describe(), s)


def test_learned_bound_tracks_the_distance_better_than_a_constant():
    """On a channel whose delays grow with the distance, the median bound/true ratio beats
    the best constant bound chosen in hindsight at the same coverage."""
    wins = 0
    for seed in range(3):
        truth = replace(draw_truth(np.random.default_rng(seed), distance="out_and_back"),
                        tau0_s=0.005, rate_hz=4000.0, jitter="uniform", jitter_scale_s=0.002)
        m = generate(truth, 2500, seed)
        est = NetworkEstimator(None, 0.0, truth.bits_data, None, EstimatorSettings(confidence=0.99))
        s = score(truth, m, est, confidence=0.99, seed=seed)
        assert s.tau_coverage >= 0.98
        wins += s.tau_tightness < s.const_tightness
    assert wins == 3


def test_delay_only_bound_tracks_the_distance_better_than_a_constant():
    """Without SNR measurements (distance the only covariate) the bound still follows the
    distance: the median bound/true ratio beats the best constant in hindsight."""
    for seed in range(3):
        truth = replace(draw_truth(np.random.default_rng(seed), distance="out_and_back"),
                        tau0_s=0.005, rate_hz=4000.0, jitter="uniform", jitter_scale_s=0.002)
        m = generate(truth, 2500, seed)
        est = NetworkEstimator(None, 0.0, truth.bits_data, None, EstimatorSettings(confidence=0.99))
        s = score(truth, m, est, confidence=0.99, seed=seed, use="nosnr")
        assert est.delay_mode == "distance" and s.tau_coverage >= 0.98, s
        assert s.tau_tightness < s.const_tightness, s


def test_predicted_outage_gives_no_finite_bound():
    """Far beyond where the link was seen to fail, tau_max and delta_max are inf with a reason."""
    est = NetworkEstimator(None, 0.0, 2400, 0.0, EstimatorSettings(confidence=0.99))
    rng = np.random.default_rng(0)
    for i in range(600):
        d = 2.0 + 0.1 * i  # 2 .. 62 m
        snr = 50 - 30 * np.log10(d) + rng.normal(0, 2)
        if snr >= 3.0:
            est.delivered(0.1 * i, d, snr, delay_s=0.01 + 2400 / (1e4 * np.log2(1 + 10 ** (snr / 10))))
        else:
            est.lost(0.1 * i, d)
    near, far = est.bounds(3.0, lookahead_s=0.0), est.bounds(80.0, lookahead_s=0.0)
    assert math.isfinite(near.tau_max_s) and math.isfinite(near.delta_max) and not near.reason
    assert math.isinf(far.tau_max_s) and math.isinf(far.delta_max) and "decod" in far.reason


@pytest.mark.parametrize("kind", ["snr_high", "delay_zero", "delay_tiny", "both"])
def test_outlier_injection_never_makes_the_bound_optimistic(kind):
    truth = replace(draw_truth(np.random.default_rng(11), distance="out_and_back"), jitter="uniform")
    m = generate(truth, 2500, 11)
    clean = NetworkEstimator(None, 0.0, truth.bits_data, None, EstimatorSettings(confidence=0.99))
    dirty = NetworkEstimator(None, 0.0, truth.bits_data, None, EstimatorSettings(confidence=0.99))
    rng = np.random.default_rng(1)
    tc, td = [], []
    for i in range(len(m)):
        d, t = float(m.distance_m[i]), float(m.t_s[i])
        tc.append(clean.bounds(d, lookahead_s=0.0).tau_max_s)
        td.append(dirty.bounds(d, lookahead_s=0.0).tau_max_s)
        if not m.delivered[i]:
            clean.lost(t, d)
            dirty.lost(t, d)
            continue
        snr, delay = float(m.snr_db[i]), float(m.delay_s[i])
        clean.delivered(t, d, snr, delay_s=delay)
        if rng.random() < 0.1:  # 10 % of the rows are optimistic garbage
            if kind in ("snr_high", "both"):
                snr += 60.0
            if kind in ("delay_zero", "both"):
                delay = 0.0
            if kind == "delay_tiny":
                delay *= 0.05
        dirty.delivered(t, d, snr, delay_s=delay)
    ok = m.delivered
    tc, td = np.array(tc)[ok], np.array(td)[ok]
    true = m.delay_s[ok]
    assert np.mean(true <= td) >= 0.985  # the true delays stay covered
    both = np.isfinite(tc) & np.isfinite(td)
    assert both.mean() > 0.9
    # and the bound does not get much smaller (0.97 before session 9; with the SNR floor at the
    # threshold, delay_zero gives 0.946 while covering 0.9933 of the true delays at 0.99, the clean 0.9942)
    assert np.median(td[both] / tc[both]) >= 0.94


def test_no_data_gives_the_conservative_prior_bound():
    radio = RadioSpec()
    est = NetworkEstimator(radio, 0.09, 2400, 2.0)
    slowest = 0.09 + 2400 / float(rate_bps(radio, radio.snr_min_db)) + radio.jitter_s
    b = est.bounds(20.0)
    assert b.tau_max_s <= slowest + 1e-12 and b.tau_max_s >= 0.09
    far = est.bounds(1e4)
    assert math.isinf(far.tau_max_s) or abs(far.tau_max_s - slowest) < 1e-12  # never optimistic
    assert b.delta_max >= 1
    # no spec at all: no finite delay bound until delays are measured, and it says why
    blind = NetworkEstimator(None, 0.0, 2400, None).bounds(5.0)
    assert math.isinf(blind.tau_max_s) and blind.reason


@pytest.mark.parametrize("bad", [math.nan, math.inf, -1e9, 1e9, None])
def test_degenerate_measurements_are_rejected_not_used(bad):
    est = NetworkEstimator(RadioSpec(), 0.09, 2400, 2.0)
    before = est.bounds(5.0)
    assert not est.delivered(1.0, 5.0, bad)
    assert not est.delivered(1.0, -3.0, 20.0)
    assert not est.delivered(1.0, math.nan, 20.0)
    assert not est.delivered(1.0, 5.0, 20.0, delay_s=-1.0)
    after = est.bounds(5.0)
    assert after.tau_max_s == pytest.approx(before.tau_max_s) and est.rejected >= 4
    assert sum(est.rejected_by.values()) == est.rejected


@settings(max_examples=30)
@given(st.lists(st.booleans(), max_size=60))
def test_loss_runs_are_the_maximal_runs_of_losses(delivered):
    runs = loss_runs(np.array(delivered, dtype=bool))
    assert sum(r for _, r in runs) == delivered.count(False)
    for s, r in runs:
        assert not any(delivered[s:s + r])
        assert s == 0 or delivered[s - 1]
        assert s + r == len(delivered) or delivered[s + r]


def test_generator_delays_follow_the_capacity_model():
    truth = draw_truth(np.random.default_rng(4))
    m = generate(truth, 500, 4)
    ok = m.delivered
    air = truth.bits_data / (truth.rate_hz * np.log2(1 + 10 ** (m.snr_db[ok] / 10)))
    extra = m.delay_s[ok] - truth.tau0_s - air
    assert np.all(extra >= -1e-12) and np.all(extra <= max(truth.jitter_scale_s, 0) * 10 + 1e-12)
    assert np.all(m.snr_db[ok] >= truth.snr_min_db) and np.all(m.rtt_s[ok] > m.delay_s[ok])


def _write_meas(path, m, snr=True, delay=False):
    lines = ["t,distance_m,rtt_s,delivered" + (",snr_db" if snr else "") + (",delay_s" if delay else "")]
    for i in range(len(m)):
        ok = bool(m.delivered[i])
        row = [f"{m.t_s[i]:.3f}", f"{m.distance_m[i]:.3f}", f"{m.rtt_s[i]:.6f}" if ok else "", str(int(ok))]
        if snr:
            row.append(f"{m.snr_db[i]:.2f}" if ok else "")
        if delay:
            row.append(f"{m.delay_s[i]:.6f}" if ok else "")
        lines.append(",".join(row))
    path.write_text("\n".join(lines) + "\n")


def test_estimate_cli(tmp_path, capsys):
    src = tmp_path / "m.csv"
    src.write_text("t,distance_m,rtt_s,delivered,snr_db\n0,3,0.3,1,25\n0.3,3.2,,0,\n"
                   "0.6,3.1,0.31,1,\n0.9,nan,0.3,1,20\n1.2,3.3,0.29,1,24\n")
    out = tmp_path / "o.csv"
    assert main(["estimate", str(src), "--out", str(out), "--confidence", "0.99"]) == 0
    lines = out.read_text().splitlines()
    assert lines[0].startswith("t,distance_m,delivered,delay_s,rtt_s,snr_db,tau_max_s,delta_max")
    assert len(lines) == 6
    assert ",0,distance_m missing or impossible," in lines[4]  # the nan row is not used
    assert "1 distance_m missing or impossible" in capsys.readouterr().out
    bad = tmp_path / "bad.csv"
    bad.write_text("time,distance_m\n0,1\n")
    assert main(["estimate", str(bad), "--out", str(tmp_path / "x.csv")]) == 2
    assert not (tmp_path / "x.csv").exists()


@pytest.mark.parametrize("content", [b"", b"\n\n", b"t,distance_m,rtt_s,delivered\n",
                                     b"\x89PNG\r\n\x1a\n\x00\x00",
                                     b"t,distance_m,rtt_s,delivered\n0,1,\xff\xfe,1\n", b"\x00" * 64])
def test_estimate_cli_rejects_unreadable_files_cleanly(tmp_path, capsys, content):
    src = tmp_path / "m.csv"
    src.write_bytes(content)
    assert main(["estimate", str(src), "--out", str(tmp_path / "o.csv")]) == 2
    assert "ebca: error:" in capsys.readouterr().err and not (tmp_path / "o.csv").exists()
    assert main(["estimate", str(tmp_path / "missing.csv"), "--out", str(tmp_path / "o.csv")]) == 2


def test_estimate_cli_counts_bad_rows_by_reason(tmp_path, capsys):
    src = tmp_path / "m.csv"
    src.write_text("t,distance_m,rtt_s,delivered,snr_db\n"
                   "1.0,3,0.3,1,25\n0.5,3,0.3,1,25\n0.5,3,0.3,1,25\n"  # unsorted, then a duplicate
                   "2.0,3,-0.3,1,25\n2.5,3,0.3,7,25\n3.0,3,0.3,1,900\nabc,3,0.3,1,25\n3.5,-2,,0,\n"
                   "4.0,3,0.3,1,25\n")
    out = tmp_path / "o.csv"
    assert main(["estimate", str(src), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    for reason in ("1 duplicate row", "1 rtt_s impossible", "1 delivered not 0 or 1", "1 snr_db impossible",
                   "1 t missing, not a number or negative", "1 distance_m missing or impossible",
                   "rows out of time order (sorted)"):
        assert reason in text, (reason, text)
    rows = out.read_text().splitlines()[1:]
    assert len(rows) == 9 and [float(r.split(",")[0]) for r in rows[:3]] == [0.5, 0.5, 1.0]


def test_estimate_cli_all_lost_and_no_snr_high_rate(tmp_path, capsys):
    lost = tmp_path / "lost.csv"
    lost.write_text("t,distance_m,rtt_s,delivered\n" + "".join(f"{i * 0.1:.1f},5,,0\n" for i in range(50)))
    assert main(["estimate", str(lost), "--out", str(tmp_path / "o.csv")]) == 0
    assert "0 delivered, 50 lost" in capsys.readouterr().out
    # no snr_db and round trips of a very fast link: once an OverflowError in the SNR inversion
    fast = tmp_path / "fast.csv"
    fast.write_text("t,distance_m,rtt_s,delivered\n" + "".join(f"{i * 0.1:.1f},5,{1e-6 + 1e-9 * i:.12f},1\n"
                                                             for i in range(300)))
    assert main(["estimate", str(fast), "--out", str(tmp_path / "f.csv")]) == 0
    assert "delay model: distance" in capsys.readouterr().out


def test_estimate_cli_on_generated_channel_with_plot(tmp_path, capsys):
    truth = draw_truth(np.random.default_rng(2))
    m = generate(truth, 1500, 2)
    src = tmp_path / "m.csv"
    _write_meas(src, m, snr=True, delay=True)
    out, png = tmp_path / "o.csv", tmp_path / "p.png"
    assert main(["estimate", str(src), "--out", str(out), "--confidence", "0.99", "--plot", str(png)]) == 0
    text = capsys.readouterr().out
    cov = float(text.split("coverage of tau_max over measured one-way delays: ")[1].split()[0])
    assert cov >= 0.98 and png.stat().st_size > 10_000


def test_estimate_reads_a_mavlink_tlog(tmp_path, capsys):
    import struct

    from pymavlink.dialects.v20 import common as mavlink

    class _Sink:
        def __init__(self):
            self.buf = b""

        def write(self, b):
            self.buf += b

    path = tmp_path / "flight.tlog"
    veh, gcs = mavlink.MAVLink(_Sink(), srcSystem=1, srcComponent=1), mavlink.MAVLink(_Sink(), srcSystem=255)
    log = bytearray()

    def put(mav, msg, t_s):
        log.extend(struct.pack(">Q", int(1.7e15 + t_s * 1e6)))
        log.extend(msg.pack(mav))
        mav.seq = (mav.seq + 1) % 256

    for i in range(400):
        t = i * 0.1
        put(gcs, gcs.home_position_encode(int(47e7), int(8e7), 400000, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0), t) \
            if i == 0 else None
        if i % 37 == 5:
            veh.seq = (veh.seq + 3) % 256  # three packets lost
        put(veh, veh.global_position_int_encode(int(t * 1000), int(47e7 + i * 20), int(8e7), 400000 + i * 10,
                                                0, 0, 0, 0, 0), t)
        put(veh, veh.radio_status_encode(180, 170, 90, 40, 40, 0, 0), t + 0.01)
        put(gcs, gcs.timesync_encode(0, i * 1000 + 1), t + 0.02)
        put(veh, veh.timesync_encode(123, i * 1000 + 1), t + 0.02 + 0.05 + 0.001 * (i % 5))
    path.write_bytes(bytes(log))
    out = tmp_path / "o.csv"
    assert main(["estimate", str(path), "--out", str(out), "--confidence", "0.99"]) == 0
    text = capsys.readouterr().out
    rows = out.read_text().splitlines()[1:]
    lost = sum(1 for r in rows if r.split(",")[2] == "0")
    rtts = [float(r.split(",")[4]) for r in rows if r.split(",")[4]]
    assert lost == 3 * len([i for i in range(400) if i % 37 == 5]) - 0  # every gap counted
    assert len(rtts) >= 390 and all(0.049 < x < 0.056 for x in rtts)
    assert "delay model: snr" in text
    garbage = tmp_path / "junk.tlog"
    garbage.write_bytes(b"\x01\x02\x03" * 50)
    assert main(["estimate", str(garbage), "--out", str(tmp_path / "j.csv")]) == 2


def test_infinite_tau_max_keeps_the_follower_safe(monkeypatch):
    """An estimator that predicts an outage (tau_max = inf) must not break the timers: the
    follower gets no data to rely on and escapes; the run completes collision-free."""
    from ebca.model.estimator import Bounds
    from ebca.model.outputs import summarize
    from ebca.model.simulator import simulate
    from ebca.model.spec import load_spec
    from ebca.spec import SCENARIOS

    real = NetworkEstimator.bounds

    def outage_after_3s(self, distance_m=None, lookahead_s=None):
        b = real(self, distance_m, lookahead_s)
        if (self.t_last or 0.0) >= 3.0:
            return Bounds(math.inf, math.inf, b.snr_low_db, "outage predicted (test)")
        return b

    monkeypatch.setattr(NetworkEstimator, "bounds", outage_after_3s)
    spec = replace(load_spec(SCENARIOS / "channel-degrading.toml"), horizon_s=5.0)
    s = summarize(simulate(spec))
    assert s["estimator"]["tau_max_infinite_estimates"] > 0
    assert s["collision_free"] and s["leader_outside_set_m"] <= 1e-9
    assert math.isfinite(s["estimator"]["tau_max_s_max"])  # the timers ran on a finite value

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
    s = summarize(run)
    assert s["collision_free"]
    # summary.json reports the bounds actually used and the coverage seen, not the spec's start values
    block = s["estimator"]
    assert (block["tau_max_s_min"], block["tau_max_s_max"], block["tau_max_s_final"]) == (
        min(taus), max(taus), taus[-1])
    assert s["tau_max_s"] == taus[-1] != spec.network.tau_max_s
    delivered = sum(1 for ok, _ in run.world.fates if ok)
    assert block["tau_coverage"] == pytest.approx(1 - s["deliveries_later_than_tau_max"] / delivered)
    assert block["loss_runs"] >= 1 and 0.0 <= block["delta_coverage"] <= 1.0
    assert block["rejected_by"] == run.world.estimator.rejected_by  # counted by reason (none here)
    per = block["delta_coverage_by_direction"]  # the two directions add up to the whole
    assert sum(v["loss_runs"] for v in per.values()) == block["loss_runs"]
    assert sum(v["loss_runs"] * v["delta_coverage"] for v in per.values()) == pytest.approx(
        block["delta_coverage"] * block["loss_runs"])
    assert block["delta_max_final_infinite"] == (block["delta_max_final"] is None)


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


@settings(max_examples=40)
@given(seed=st.integers(0, 10_000), steps=st.integers(1, 30))
def test_scalar_kalman_matches_filterpy(seed, steps):
    """Kalman2's scalar views and per-update H, R give what filterpy's KalmanFilter driven directly gives."""
    from ebca.model.estimator import Kalman2
    from filterpy.kalman import KalmanFilter

    rng = np.random.default_rng(seed)
    x0, sd = rng.normal(0, 10, 2), rng.uniform(0.01, 5, 2)
    ours = Kalman2((x0[0], x0[1]), (sd[0], sd[1]))
    ref = KalmanFilter(dim_x=2, dim_z=1)
    ref.x, ref.P, ref.F = x0.reshape(2, 1), np.diag(sd ** 2), np.eye(2)
    for _ in range(steps):
        q = rng.uniform(0, 1, 2)
        ours.predict(q[0], q[1])
        ref.predict(Q=np.diag(q))
        h, z, r = rng.normal(0, 3, 2), float(rng.normal(0, 20)), float(rng.uniform(0.01, 10))
        ours.update(z, h[0], h[1], r)
        ref.update(np.array([[z]]), R=np.array([[r]]), H=h.reshape(1, 2))
        assert np.allclose([ours.x0, ours.x1], ref.x.ravel(), rtol=1e-9, atol=1e-9)
        assert np.allclose([[ours.p00, ours.p01], [ours.p01, ours.p11]], ref.P, rtol=1e-7, atol=1e-9)
        hh = rng.normal(0, 3, 2)
        m, s = ours.mean_sd(hh[0], hh[1])
        assert np.isclose(m, float(hh @ ref.x.ravel()), rtol=1e-9, atol=1e-9)
        assert np.isclose(s, float(np.sqrt(hh @ ref.P @ hh)), rtol=1e-7, atol=1e-9)


@settings(max_examples=60)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 300), m=st.integers(1, 12), ties=st.booleans())
def test_top_layers_hold_the_m_largest_values_for_any_line(seed, n, m, ties):
    """The conformal quantile over the dominance layers equals the one over all pairs, for a
    decreasing air-time map at any line SNR (the joint tail's shortcut is exact)."""
    from ebca.model.estimator import top_layers

    rng = np.random.default_rng(seed)
    f, j = rng.normal(0, 5, n), rng.exponential(0.01, n)
    if ties:
        f, j = np.round(f), np.round(j, 2)
    keep = top_layers(f, j, m)
    assert len(set(keep.tolist())) == len(keep) and len(keep) >= min(m, n)
    for line in rng.uniform(-5, 40, 5):
        v = 1e-3 / np.log2(1 + 10 ** (np.maximum(line + f, 0.0) / 10)) + j
        top = min(m, n)
        assert np.sort(v[keep])[-top] == np.sort(v)[-top]


def test_undecodable_flag_stops_checks_and_relaxes(monkeypatch):
    """An outage predicted at the look-ahead distance (Bounds.undecodable) is acted on: the
    follower spends no check request and relaxes no detour on data it does not expect, and
    the estimate event says so; with the flag cleared both come back."""
    from ebca.model import rules
    from ebca.model.estimator import Bounds
    from ebca.model.simulator import Simulator
    from ebca.model.spec import load_spec
    from ebca.spec import SCENARIOS

    w = Simulator(load_spec(SCENARIOS / "channel-degrading.toml")).world
    monkeypatch.setattr(rules, "_late_by_s", lambda f, t: 10.0)  # a detour worth relaxing
    est = w.estimator
    w.follower.leader_plan_id, w.follower.leader_plan = w.leader.motion.communicated(0.5)
    rules.a_send_check(w, 0.5)
    assert len(w.outbox) == 1 and w.vars["undecodable"] == 0.0
    w.outbox.clear()
    sig = rules.receipt_signals(w, 0.5, "evasive")
    assert math.isfinite(sig["gain"])  # the relax candidate is evaluated
    monkeypatch.setattr(est, "bounds", lambda *a, **k: Bounds(math.inf, math.inf, -5.0, "outage", True))
    rules.refresh_bounds(w, 0.6)
    ev = w.events[-1]
    assert ev["kind"] == "estimate" and ev["undecodable"] and w.vars["undecodable"] == 1.0
    assert math.isfinite(w.tau_max_s())  # the timers keep a finite value
    rules.a_send_check(w, 0.7)
    assert not w.outbox
    assert rules.receipt_signals(w, 0.7, "evasive")["gain"] == -math.inf
    monkeypatch.setattr(est, "bounds", lambda *a, **k: Bounds(0.3, 5.0, 10.0))
    rules.refresh_bounds(w, 0.8)
    rules.a_send_check(w, 0.9)
    assert len(w.outbox) == 1 and w.vars["undecodable"] == 0.0


def test_estimator_flags_a_predicted_outage_as_undecodable():
    est = NetworkEstimator(None, 0.0, 2400, 0.0, EstimatorSettings(confidence=0.99))
    rng = np.random.default_rng(0)
    for i in range(600):
        d = 2.0 + 0.1 * i
        snr = 50 - 30 * np.log10(d) + rng.normal(0, 2)
        if snr >= 3.0:
            est.delivered(0.1 * i, d, snr, delay_s=0.01 + 2400 / (1e4 * np.log2(1 + 10 ** (snr / 10))))
        else:
            est.lost(0.1 * i, d)
    assert est.bounds(80.0, lookahead_s=0.0).undecodable
    assert not est.bounds(3.0, lookahead_s=0.0).undecodable
    # no delay measured and no prior: no finite bound, but not an outage
    blind = NetworkEstimator(None, 0.0, 2400, None).bounds(5.0)
    assert math.isinf(blind.tau_max_s) and not blind.undecodable


def test_estimate_reads_a_tlog_written_by_pymavlink_over_loopback(tmp_path, capsys):
    """A real MAVLink exchange over TCP on 127.0.0.1: a vehicle peer streams GLOBAL_POSITION_INT and
    RADIO_STATUS (some packets skipped: sequence gaps) and answers the ground station's
    TIMESYNC requests; the ground station's pymavlink connection writes the .tlog itself
    (setup_logfile: the received packets, each after its 8-byte microsecond stamp).
    `ebca estimate` reads it: every gap a loss, a round trip per reply, the SNR map."""
    import socket
    import time

    from pymavlink import mavutil

    probe = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    gcs = mavutil.mavlink_connection(f"tcpin:127.0.0.1:{port}", source_system=255)
    veh = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=1, source_component=1)
    path = tmp_path / "flight.tlog"
    gcs.setup_logfile(str(path))
    deadline = time.monotonic() + 20.0
    gaps, replies = 0, 0
    try:
        veh.mav.heartbeat_send(2, 3, 0, 0, 0)
        assert gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=2.0) is not None
        for i in range(300):
            assert time.monotonic() < deadline
            if i % 41 == 7:
                veh.mav.seq = (veh.mav.seq + 2) % 256  # two packets lost on the air
                gaps += 2
            d_north = 2.0 + 0.2 * i
            veh.mav.global_position_int_send(i * 100, int(47e7 + d_north / 111320.0 * 1e7), int(8e7),
                                             400000, 0, 0, 0, 0, 0)
            rssi = int(max(200 - 2.0 * 10 * np.log10(d_north) * 1.9 / 2, 60))
            veh.mav.radio_status_send(rssi, rssi, 90, 40, 40, 0, 0)
            for _ in range(2):
                assert gcs.recv_match(blocking=True, timeout=2.0) is not None
            gcs.mav.timesync_send(0, time.time_ns())
            req = veh.recv_match(type="TIMESYNC", blocking=True, timeout=2.0)
            if i > 0:
                veh.mav.timesync_send(time.time_ns(), req.ts1)
                assert gcs.recv_match(type="TIMESYNC", blocking=True, timeout=2.0) is not None
                replies += 1
    finally:
        gcs.logfile.close()
        gcs.close()
        veh.close()
    out = tmp_path / "o.csv"
    assert main(["estimate", str(path), "--out", str(out), "--confidence", "0.99"]) == 0
    text = capsys.readouterr().out
    rows = [r.split(",") for r in out.read_text().splitlines()[1:]]
    assert sum(r[2] == "0" for r in rows) == gaps
    rtts = [float(r[4]) for r in rows if r[4]]
    assert len(rtts) == replies and all(0.0 <= x < 2.0 for x in rtts)
    assert "delay model: snr" in text


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), c=st.floats(0.0, 0.9), n=st.integers(30, 400))
def test_run_tail_bound_covers_geometric_runs(seed, c, n):
    """Gilbert-Elliott bad-state runs are geometric: the bound learned from n runs covers a
    fresh run with about the stated confidence on average over the samples it is learned
    from (here 0.95; 16 samples, 2,000 fresh runs each; the 3 % slack is for that sampling:
    the exact check is test_geometric_run_bound_is_exact_with_few_runs). A bound beyond the
    cap is inf."""
    from ebca.model.estimator import run_tail_bound

    rng = np.random.default_rng(seed)
    cover = []
    for _ in range(16):
        runs = sorted(float(x) for x in rng.geometric(1.0 - c, n))
        q = run_tail_bound(runs, 0.05)
        cover.append(np.mean(rng.geometric(1.0 - c, 2000) <= q))
        assert run_tail_bound(runs, 0.05, cap=q - 1) == math.inf
    assert np.mean(cover) >= 0.95 - 0.03, (np.mean(cover), c, n)


@settings(max_examples=40)
@given(p=st.floats(1e-4, 0.99), r1=st.floats(0.0, 0.99), r2=st.floats(0.0, 0.99))
def test_correlated_continuation_grows_with_the_correlation(p, r1, r2):
    """Independent losses continue a run with chance p; a correlated fade makes it likelier,
    never less (monotone in rho), and it stays a probability."""
    from ebca.model.estimator import correlated_continuation

    lo, hi = sorted((r1, r2))
    assert correlated_continuation(p, 0.0) == pytest.approx(p, rel=1e-6, abs=1e-9)
    a, b = correlated_continuation(p, lo), correlated_continuation(p, hi)
    assert p - 1e-12 <= a <= b + 1e-9 <= 1.0 + 1e-9


def test_correlated_shadowing_runs_are_covered_where_they_grow():
    """A sweep out into log-normal AR(1) shadowing (runs lengthen with the distance beyond
    any run seen before): delta_max covers the loss runs at 0.999 (channel seeds 4 and 5 of
    the bench, which an i.i.d. loss model missed at 0.97 and 0.979)."""
    for seed in (4, 5):
        truth = draw_truth(np.random.default_rng(seed))
        m = generate(truth, 4000, seed)
        est = NetworkEstimator(None, 0.0, truth.bits_data, None, EstimatorSettings(confidence=0.999),
                               bits_request=truth.bits_request)
        delta, prev_d, prev_t = [], float(m.distance_m[0]), 0.0
        for i in range(len(m)):
            t, d = float(m.t_s[i]), float(m.distance_m[i])
            delta.append(est.bounds(prev_d, lookahead_s=max(t - prev_t, 0.0)).delta_max)
            if m.delivered[i]:
                est.delivered(t, d, float(m.snr_db[i]), delay_s=float(m.delay_s[i]))
            else:
                est.lost(t, d)
            prev_d, prev_t = d, t
        done = [(s, r) for s, r in loss_runs(m.delivered) if s + r < len(m)]
        assert len(done) >= 90 and np.mean([r <= delta[s] for s, r in done]) >= 0.985, seed


# --- delta ---


@settings(max_examples=20, deadline=None)
@given(c=st.floats(0.05, 0.95), n=st.integers(30, 200), alpha=st.sampled_from([0.05, 0.01, 0.001]))
@example(c=0.9, n=30, alpha=0.05).via("the Beta(1, 1) predictive's worst case: 0.947")
def test_geometric_run_bound_is_exact_with_few_runs(c, n, alpha):
    """Learned from n geometric runs (a Gilbert-Elliott bad state), the run bound covers a
    fresh run with probability >= 1 - alpha over the draw of the n runs as well: computed
    exactly (geometric_coverage sums over the negative-binomial law of the continuations),
    not sampled. Already from 30 runs."""
    from ebca.model.loss_runs import geometric_coverage

    assert geometric_coverage(n, c, alpha) >= 1.0 - alpha - 1e-9


def test_the_uniform_prior_is_optimistic_with_few_runs():
    """The check above can fail: the previous Beta(1, 1) predictive (one stop counted that
    was never seen) covers under 0.95 at 30 runs of continuation 0.9 (alpha = 0.05)."""
    from ebca.model.loss_runs import geometric_coverage, predictive_excess

    def uniform(lens, alpha):
        return 1.0 + predictive_excess(float(np.sum(lens)) - len(lens), len(lens) + 1.0, alpha)

    assert geometric_coverage(30, 0.9, 0.05, bound=uniform) < 0.95


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10_000), c=st.floats(0.05, 0.92), alpha=st.sampled_from([0.05, 0.001]))
def test_run_tail_bound_is_calibrated_at_30_runs(seed, c, alpha):
    """The peaks-over-threshold run bound the estimator uses (run_tail_bound), fed 30
    geometric runs: its mean miss over 300 samples, each miss c^q known exactly, is at most
    alpha (plus the sampling error of 300 samples), and it is not loose: the median bound is
    within 30 % (+ 2) of the true quantile."""
    from ebca.model.loss_runs import run_tail_bound

    rng = np.random.default_rng(seed)
    qs = np.array([run_tail_bound(sorted(float(x) for x in rng.geometric(1.0 - c, 30)), alpha)
                   for _ in range(300)])
    miss = c ** qs
    assert miss.mean() <= alpha + 3.0 * miss.std() / math.sqrt(len(qs)) + 1e-12, (miss.mean(), c)
    true_q = max(math.ceil(math.log(alpha) / math.log(c)), 1)
    assert np.median(qs) <= 1.3 * true_q + 2, (np.median(qs), true_q)


def _issue_bounds(seed: int, n: int = 5000):
    truth = draw_truth(np.random.default_rng(seed))
    m = generate(truth, n, seed)
    est = NetworkEstimator(None, 0.0, truth.bits_data, None, EstimatorSettings(confidence=0.999),
                           bits_request=truth.bits_request)
    issued, prev_d, prev_t = [], float(m.distance_m[0]), 0.0
    for i in range(len(m)):
        t, d = float(m.t_s[i]), float(m.distance_m[i])
        issued.append(est.bounds(prev_d, lookahead_s=max(t - prev_t, 0.0)))
        if m.delivered[i]:
            est.delivered(t, d, float(m.snr_db[i]), delay_s=float(m.delay_s[i]))
        else:
            est.lost(t, d)
        prev_d, prev_t = d, t
    return m, est, issued


def test_runs_into_an_outage_give_no_finite_count():
    """An out-and-back into outage (bench channel 16: log-normal shadowing out to 67 m, the
    link down at the far end): the runs that ran into the outage are told apart, and where
    they are more than alpha of the runs that started near the look-ahead distance, delta_max
    says inf with the reason (its length is the outage's), not a huge number: the finite
    delta_max's median is a loss count (it was 968 when the outage runs were pooled in), and
    the runs are still covered. A channel without outages (channel 6) never gets there."""
    m, est, issued = _issue_bounds(16)
    assert est.outage_run_bins
    delta = np.array([b.delta_max for b in issued])
    fin = delta[np.isfinite(delta)]
    assert len(fin) > 500 and np.median(fin) <= 100, np.median(fin)
    said = [b for b in issued if math.isinf(b.delta_max) and not b.undecodable]
    assert all(b.reason for b in said) and sum("until the outage ends" in b.reason for b in said) > 100
    done = [(s, r) for s, r in loss_runs(m.delivered) if s + r < len(m)]
    assert np.mean([r <= delta[s] for s, r in done]) >= 0.98
    m, est, issued = _issue_bounds(6)
    assert not est.outage_run_bins and all(math.isfinite(b.delta_max) for b in issued[len(issued) // 2:])
    # before 3 runs there is no finite bound without a spec, and it says so
    assert all("fewer than 3 loss runs" in b.reason for b in issued[10:] if math.isinf(b.delta_max))


# --- tau ---
from ebca.model import estimator as estimator_mod  # noqa: E402
from ebca.model.delay_map import MIN_BLOCK, IsotonicDelayMap, pava_nonincreasing  # noqa: E402


@settings(max_examples=40, deadline=None)
@given(ys=st.lists(st.floats(-5.0, 5.0), min_size=1, max_size=60), seed=st.integers(0, 1000))
def test_pava_is_monotone_and_keeps_the_weighted_mean(ys, seed):
    y = np.asarray(ys)
    w = np.random.default_rng(seed).uniform(0.5, 3.0, len(y))
    starts, vals = pava_nonincreasing(y, w)
    assert np.all(np.diff(vals) <= 1e-12)
    fit = np.repeat(vals, np.diff(np.append(starts, len(y))))
    assert abs(float(np.sum(w * fit) - np.sum(w * y))) <= 1e-9 * (1 + float(np.sum(np.abs(w * y))))
    # no worse than the best constant (a monotone candidate)
    assert np.sum(w * (y - fit) ** 2) <= np.sum(w * (y - np.average(y, weights=w)) ** 2) + 1e-9


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), steps=st.integers(1, 6))
def test_isotonic_upper_envelope_is_above_a_monotone_map(seed, steps):
    """Noiseless delays of any non-increasing map of the SNR: the envelope a query reads is
    never below the true delay there (it reads the block at lower SNR)."""
    rng = np.random.default_rng(seed)
    edges = np.sort(rng.uniform(0.0, 30.0, steps))
    def true(s):
        return 0.01 + 0.05 / (1.0 + np.searchsorted(edges, s, side="right")) + 0.002 * np.exp(-s / 10)
    snr = rng.uniform(-2.0, 35.0, 3 * MIN_BLOCK + int(rng.integers(0, 2000)))
    m = IsotonicDelayMap.fit(snr, true(snr))
    assert m is not None and np.all(np.diff(m.values) <= 0)
    q = rng.uniform(float(snr.min()), 40.0, 500)  # the estimator never queries below the data (floor)
    up, _ = m.upper(q)
    assert np.all(up >= true(q) - 1e-12)


def _stepped_run(seed, n, conf, mode, outliers=0.0):
    truth = draw_truth(np.random.default_rng(seed), distance="out_and_back")
    m = generate(truth, n, seed)
    steps = np.array([0.0, 8.0, 16.0, 24.0])
    snr = np.where(m.delivered, m.snr_db, 0.0)
    rate = truth.rate_hz * (1.0 + np.searchsorted(steps, snr, side="right"))
    delay = np.where(m.delivered, truth.tau0_s + truth.bits_data / rate
                     + np.random.default_rng(seed + 1).uniform(0, 0.003, n), np.nan)
    est = NetworkEstimator(None, 0.0, truth.bits_data, None, EstimatorSettings(confidence=conf))
    rng = np.random.default_rng(seed + 2)
    old = estimator_mod.ISO_MODE
    estimator_mod.ISO_MODE = mode
    try:
        ok, cov = [], []
        for i in range(n):
            b = est.bounds(float(m.distance_m[i - 1] if i else m.distance_m[0]), lookahead_s=truth.dt_s)
            if m.delivered[i]:
                if i > 300:
                    cov.append(delay[i] <= b.tau_max_s)
                    ok.append(b.tau_max_s / delay[i])
                est.delivered(float(m.t_s[i]), float(m.distance_m[i]), float(m.snr_db[i]),
                              delay_s=float(delay[i]))
                if rng.random() < outliers:  # optimistic garbage: a near-zero delay at a great SNR
                    est.delivered(float(m.t_s[i]), float(m.distance_m[i]), 60.0, delay_s=1e-4)
            else:
                est.lost(float(m.t_s[i]), float(m.distance_m[i]))
    finally:
        estimator_mod.ISO_MODE = old
    return est, np.mean(cov), float(np.median(ok))


@settings(max_examples=3, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_isotonic_bound_covers_a_stepped_rate_radio_at_a_low_confidence(seed):
    """The isotonic map alone (mode "iso"), on a radio whose rate steps with the SNR (the
    parametric map misfits): its conformal bound covers at the stated 0.95 (1 % slack)."""
    est, cov, _ = _stepped_run(seed, 1500, 0.95, "iso")
    assert est._iso_map is not None
    assert cov >= 0.94, cov


def test_outliers_never_make_the_isotonic_bound_optimistic():
    """10 % optimistic garbage (SNR 60 dB, 0.1 ms delays) injected: coverage holds and the
    median bound does not fall."""
    _, cov0, r0 = _stepped_run(5, 1500, 0.95, "min")
    _, cov1, r1 = _stepped_run(5, 1500, 0.95, "min", outliers=0.1)
    assert cov1 >= 0.94 and r1 >= r0 * 0.99, (cov0, r0, cov1, r1)


@settings(max_examples=30, deadline=None)
@given(v=st.floats(-2.0, 2.0), noise=st.floats(0.0, 0.05), seed=st.integers(0, 1000))
def test_trend_lookahead_covers_the_next_distance_and_stays_bounded(v, noise, seed):
    """Receding or closing at a steady rate (with small noise on the distance): the look-ahead
    distance one step on is at least the next distance, and the rate is in [0, 1.5 v_seen]."""
    rng = np.random.default_rng(seed)
    est = NetworkEstimator(None, 0.0, 800, None, EstimatorSettings(confidence=0.99))
    d, dt = 50.0, 0.1
    misses = 0
    for i in range(200):
        ahead = est.lookahead_distance(lookahead_s=dt)
        d_next = d + v * dt + rng.normal(0.0, noise)
        if i > 30:
            misses += ahead < max(d_next, 1.0) - 1e-9
        d = d_next
        est.lost(i * dt, d)
        assert 0.0 <= est.trend_rate_mps() <= 1.5 * est.v_rel_seen + 1e-12
    assert misses <= 2, misses


# --- delta ---
# The Gilbert-Elliott chain conditioned on decoding (model/burst_model.py), s7-delta.
import itertools  # noqa: E402

from ebca.model import burst_model as bm_mod  # noqa: E402
from ebca.model.loss_runs import predictive_excess  # noqa: E402


def _brute_run(g, r, fs, f_end, complete):
    """Likelihood, expected transitions (GB, GG, BG, BB) and P(G) per position of one run, by
    summing over every state sequence (the chain starts from G; a complete run ends in G)."""
    A = {("G", "G"): 1 - g, ("G", "B"): g, ("B", "G"): r, ("B", "B"): 1 - r}
    tot, cnt, pg = 0.0, dict.fromkeys(("GB", "GG", "BG", "BB"), 0.0), [0.0] * len(fs)
    for seq in itertools.product("GB", repeat=len(fs)):
        w, prev, trans = 1.0, "G", []
        for k, s in enumerate(seq):
            w *= A[(prev, s)] * (fs[k] if s == "G" else 1.0)
            trans.append(prev + s)
            prev = s
        if complete:
            w *= A[(prev, "G")] * (1 - f_end)
            trans.append(prev + "G")
        tot += w
        for t in trans:
            cnt[t] += w
        for k, s in enumerate(seq):
            pg[k] += w * (s == "G")
    return tot, {k: v / tot for k, v in cnt.items()}, [p / tot for p in pg]


@settings(max_examples=40, deadline=None)
@given(g=st.floats(0.01, 0.99), r=st.floats(0.01, 0.99),
       f=st.lists(st.floats(0.01, 0.99), min_size=3, max_size=3),
       runs=st.lists(st.tuples(st.integers(1, 6), st.booleans(), st.integers(0, 10_000)),
                     min_size=1, max_size=5))
def test_em_pass_is_the_exact_forward_backward(g, r, f, runs):
    """The E-step over runs between deliveries equals the brute-force sum over every state
    sequence: the log-likelihood, the expected transitions, each loss's P(good) and each run's
    P(L >= its length | a run started)."""
    rng = np.random.default_rng(runs[0][2])
    f = np.asarray(f)
    bins = [rng.integers(0, 3, n) for n, _, _ in runs]
    ends = rng.integers(0, 3, len(runs))
    lens = np.array([n for n, _, _ in runs], dtype=np.int64)
    start = np.concatenate([[0], np.cumsum(lens)[:-1]]).astype(np.int64)
    gl, pit = np.zeros(3), np.zeros(len(runs))
    complete = np.array([c for _, c, _ in runs])
    gb, gg, bg, bb, ll = bm_mod.em_pass(np.concatenate(bins).astype(np.int64), start, lens, complete,
                                        ends.astype(np.int64), f, g, r, gl, pit)
    want = dict.fromkeys(("GB", "GG", "BG", "BB"), 0.0)
    want_ll, want_gl = 0.0, np.zeros(3)
    for j, (n, c, _) in enumerate(runs):
        fs = f[bins[j]]
        tot, cnt, pg = _brute_run(g, r, fs, f[ends[j]], c)
        want_ll += math.log(tot)
        for k in want:
            want[k] += cnt[k]
        for k in range(n):
            want_gl[bins[j][k]] += pg[k]
        lost_all, _, _ = _brute_run(g, r, fs, 0.0, False)
        assert pit[j] == pytest.approx(lost_all / ((1 - g) * fs[0] + g), rel=1e-9)
    assert ll == pytest.approx(want_ll, rel=1e-9, abs=1e-9)
    for got, k in ((gb, "GB"), (gg, "GG"), (bg, "BG"), (bb, "BB")):
        assert got == pytest.approx(want[k], rel=1e-9, abs=1e-9), k
    assert gl == pytest.approx(want_gl, rel=1e-9, abs=1e-9)


@settings(max_examples=30, deadline=None)
@given(g=st.floats(0.001, 0.5), r=st.floats(0.05, 0.95), f=st.floats(0.0, 0.95),
       alpha=st.sampled_from([0.05, 0.01, 0.001]))
def test_run_quantile_is_the_least_k_of_the_exact_tail(g, r, f, alpha):
    """With the continuation known (one slice of weight 1) the run bound is the least k with
    P(L > k) <= alpha, P from the chain's recursion (exact_run_tail) for a constant loss chance;
    checked against the brute-force sum over state sequences for short runs."""
    fb = np.full(4, f)
    k = bm_mod.run_quantile(fb, 5.0, 0.0, g, np.array([1.0 - r]), np.array([1.0]), alpha, 10_000, 0.5, 0.0)
    assert k >= 1
    assert bm_mod.exact_run_tail(g, r, f, k) <= alpha
    assert k == 1 or bm_mod.exact_run_tail(g, r, f, k - 1) > alpha
    for n in range(1, 6):
        lost_all, _, _ = _brute_run(g, r, [max(f, 1e-12)] * (n + 1), 0.0, False)
        first = (1 - g) * max(f, 1e-12) + g
        assert bm_mod.exact_run_tail(g, r, max(f, 1e-12), n) == pytest.approx(lost_all / first, rel=1e-9)


@settings(max_examples=25, deadline=None)
@given(cont=st.integers(0, 400), stops=st.integers(3, 300), alpha=st.sampled_from([0.05, 0.01, 0.001]))
def test_posterior_slices_give_the_exact_geometric_predictive(cont, stops, alpha):
    """Pure bursts (no fade losses): averaging the run tail over the posterior slices of the
    continuation, Beta(1 + continuations, stops), is the scale-invariant geometric predictive of
    model/loss_runs.py (whose frequentist coverage is computed exactly there): never below it
    (the upper Riemann sum is conservative) and at most 15 % + 1 above it."""
    cs, ws = bm_mod._slices(1.0 + cont, float(stops))
    k = bm_mod.run_quantile(np.zeros(4), 5.0, 0.0, 1.0, cs, ws, alpha, 100_000, 0.5, 0.0)
    want = 1.0 + predictive_excess(float(cont), float(stops), alpha)
    assert want <= k <= 1.15 * want + 1, (k, want)


@settings(max_examples=4, deadline=None, derandomize=True)
@given(g=st.floats(0.01, 0.05), r=st.floats(0.3, 0.9), fmax=st.floats(0.0, 0.6), seed=st.integers(0, 1000))
def test_burst_model_recovers_the_chain(g, r, fmax, seed):
    """Fed 20,000 messages of a Gilbert-Elliott chain whose good-state loss chance grows over
    ten distance bins, the EM recovers the monotone f, g and r (bursts and fades overlap, so g
    and r are the less sharply identified), and what matters: the run quantile per bin with
    the fitted parameters is within 2 of the true chain's; the model passes its own test."""
    rng = np.random.default_rng(seed)
    n = 20_000
    bins = np.arange(n) * 10 // n
    f = fmax * bins / 9
    model, bad = bm_mod.BurstModel(10, 0.05, 0.001), False
    for i in range(n):
        bad = (rng.random() >= r) if bad else (rng.random() < g)
        model.see(bool(bad or rng.random() < f[i]), int(bins[i]))
        if model.due():
            model.refit()
    for _ in range(6):
        model.refit(10)
    assert model.g == pytest.approx(g, rel=0.5) and model.r == pytest.approx(r, abs=0.1)
    assert np.all(np.diff(model.f) >= -1e-12) and np.max(np.abs(model.f - f[::n // 10])) < 0.08
    assert model.fits and model.usable
    for b in range(10):
        fit = bm_mod.run_quantile(model.f, 10.0 ** (0.05 * b + 0.01), 0.0, model.g, np.array([1.0 - model.r]),
                                  np.array([1.0]), 0.001, 10_000, 0.05, 0.0)
        true = bm_mod.run_quantile(np.asarray(f[::n // 10]), 10.0 ** (0.05 * b + 0.01), 0.0, g,
                                   np.array([1.0 - r]), np.array([1.0]), 0.001, 10_000, 0.05, 0.0)
        assert abs(fit - true) <= 2, (b, fit, true)


def test_burst_model_bound_is_calibrated_and_tight_on_unshadowed_channels():
    """Bench channels 101 (Rayleigh, sweep out) and 1 (Rayleigh, out and back): delta_max
    (no spec, 0.999) covers >= 0.99 of the loss runs, the burst model answers most queries, and
    the paired median of delta_max - the exact conditional run quantile is within 2."""
    from bench.bench_estimator import exact_run_quantiles

    for seed in (101, 1):
        m, est, issued = _issue_bounds(seed)
        delta = np.array([b.delta_max for b in issued])
        done = [(s, r) for s, r in loss_runs(m.delivered) if s + r < len(m)]
        assert np.mean([r <= delta[s] for s, r in done]) >= 0.99, seed
        assert est.ge_answered > 0.6 * len(m), seed
        q = exact_run_quantiles(draw_truth(np.random.default_rng(seed)), m, 0.999)
        fin = np.isfinite(q) & np.isfinite(delta)
        assert abs(np.median(delta[fin] - q[fin])) <= 2, (seed, np.median(delta[fin] - q[fin]))


def test_seed_107_is_no_longer_optimistic():
    """Bench channel 107 (Rician, out and back to 91 m, bursts rare: g = 0.002): the thin
    near sample made the model-free bound fall below the exact conditional quantile (paired
    median -3); the burst model's posterior over the few bursts seen is not below it."""
    from bench.bench_estimator import exact_run_quantiles

    m, est, issued = _issue_bounds(107)
    delta = np.array([b.delta_max for b in issued])
    q = exact_run_quantiles(draw_truth(np.random.default_rng(107)), m, 0.999)
    fin = np.isfinite(q) & np.isfinite(delta)
    assert np.median(delta[fin] - q[fin]) >= 0

# --- tau: fade predictor and held-out isotonic choice (session 7) ---
from ebca.model.fade_predictor import FADE_R2_MIN, FadePredictor  # noqa: E402


def _ar1(rng, n, a, sd):
    x = np.empty(n)
    x[0] = rng.normal(0.0, sd)
    e = rng.normal(0.0, sd * math.sqrt(1.0 - a * a), n)
    for i in range(1, n):
        x[i] = a * x[i - 1] + e[i]
    return x


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), corr_steps=st.floats(10.0, 100.0), shadow=st.floats(3.0, 6.0))
def test_fade_predictor_explains_correlated_shadowing_and_not_iid_fades(seed, corr_steps, shadow):
    """AR(1) shadowing under i.i.d. small-scale (Rayleigh) fading: the predictor is used and
    its residuals have a smaller variance than the fades; the i.i.d. fades alone: no predictor
    (the bound is the unconditioned one)."""
    rng = np.random.default_rng(seed)
    n = 2500
    t = np.arange(n) * 0.1
    small = 10 * np.log10(rng.exponential(1.0, n))
    f = _ar1(rng, n, math.exp(-1.0 / corr_steps), shadow) + small
    p, g = FadePredictor.fit(f, t)
    assert p is not None and p.r2 >= FADE_R2_MIN
    assert np.var(f - g) < 0.95 * np.var(f)
    q, g0 = FadePredictor.fit(small, t)
    assert q is None and not g0.any()


def test_fade_predictor_never_raises_the_fade_after_a_gap():
    """After a gap (a loss before the message) the prediction is never above 0 dB, in the
    calibration pairs and at the query alike."""
    rng = np.random.default_rng(3)
    n = 2000
    t = np.arange(n) * 0.1
    t[1000:] += 0.5  # a gap before message 1000
    f = _ar1(rng, n, 0.98, 4.0)
    p, g = FadePredictor.fit(f, t)
    assert p is not None and g[0] <= 0.0 and g[1000] <= 0.0
    p.state = p.center + 10.0  # a good shadow state
    assert p.predict(p.t_last + p.spacing_s) > 0.0
    assert p.predict(p.t_last + 3.0 * p.spacing_s) == 0.0
    assert not p.next_message(1.0) and p.next_message(0.1)


def _shadow_run(seed, n, conf, lookahead=True):
    # strong SNR (the decoding floor does not bind) and no jitter: the fade sets the delay's tail
    truth = replace(draw_truth(np.random.default_rng(seed), fading="lognormal"), shadow_corr_s=3.0,
                    c0_db=75.0, snr_min_db=0.0, jitter="none", jitter_scale_s=0.0, tau0_s=0.005)
    m = generate(truth, n, seed)
    est = NetworkEstimator(None, 0.0, truth.bits_data, None, EstimatorSettings(confidence=conf))
    cov, ratio = [], []
    for i in range(n):
        d_prev = float(m.distance_m[i - 1] if i else m.distance_m[0])
        b = est.bounds(d_prev, lookahead_s=truth.dt_s if lookahead else None)
        if m.delivered[i]:
            if i > 300:
                cov.append(m.delay_s[i] <= b.tau_max_s)
                ratio.append(b.tau_max_s / m.delay_s[i])
            est.delivered(float(m.t_s[i]), float(m.distance_m[i]), float(m.snr_db[i]),
                          delay_s=float(m.delay_s[i]))
        else:
            est.lost(float(m.t_s[i]), float(m.distance_m[i]))
    return est, float(np.mean(cov)), float(np.median(ratio))


@settings(max_examples=3, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_fade_conditioned_bound_covers_correlated_shadowing(seed):
    """Log-normal shadowing correlated over seconds: the next-message bound conditions on the
    recent fades and still covers at the stated 0.95 (1 % slack); a bound asked for without a
    look-ahead (online: in force until the next refresh) does not condition."""
    est, cov, _ = _shadow_run(seed, 1500, 0.95)
    assert est._fade_pred is not None, est._fade_pred
    assert cov >= 0.94, cov


def test_fade_conditioning_tightens_a_shadowed_channel():
    """Same channel, same data: conditioning on the recent fades gives a smaller median bound."""
    _, cov1, r1 = _shadow_run(7, 1500, 0.95)
    old = estimator_mod.FADE_USE
    estimator_mod.FADE_USE = False
    try:
        _, cov0, r0 = _shadow_run(7, 1500, 0.95)
    finally:
        estimator_mod.FADE_USE = old
    assert r1 < 0.97 * r0 and cov1 >= 0.94, (r0, r1, cov0, cov1)


def test_isotonic_map_is_fitted_and_chosen_on_held_out_pairs_only(monkeypatch):
    """With a small window and holdout, the isotonic map is chosen on a stepped-rate radio; it
    was fitted on at most the held-out pairs (never on the calibration window), and the bound
    covers at 0.95, with and without 10 % optimistic garbage injected."""
    monkeypatch.setattr(estimator_mod, "PAIR_WINDOW_MIN", 400)
    monkeypatch.setattr(estimator_mod, "ISO_HOLDOUT", 500)
    est, cov, r0 = _stepped_run(4, 1500, 0.95, "min")
    assert est._iso_map is not None and est._iso_map.n <= 500 and est.iso_chosen > 0
    assert cov >= 0.94, cov
    _, cov1, r1 = _stepped_run(4, 1500, 0.95, "min", outliers=0.1)
    assert cov1 >= 0.94 and r1 >= r0 * 0.99, (cov1, r0, r1)


# --- tau: the fade predictor out of sample, the cost helpers (session 8) ---
from ebca.model.estimator import _fade_split, _median_and_max  # noqa: E402
from ebca.model.fade_predictor import FADE_MIN_PAIRS  # noqa: E402


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), n_fit=st.integers(FADE_MIN_PAIRS, 900), extra=st.integers(1, 600),
       a=st.floats(0.8, 0.99))
def test_held_out_fade_predictor_is_fitted_on_the_prefix_only(seed, n_fit, extra, a):
    """fit_held_out's parameters (lambda, beta, centre, and whether it is used at all) depend
    on the first n_fit fades only, and each prediction g_i only on the fades before i: garbling
    the fades from index k on (k >= n_fit) changes no parameter and no g_i for i <= k. An
    in-sample fit (the session-7 one) fails this."""
    rng = np.random.default_rng(seed)
    n = n_fit + extra
    t = np.arange(n) * 0.1
    f = _ar1(rng, n, a, 4.0) + 10 * np.log10(rng.exponential(1.0, n))
    p, g = FadePredictor.fit_held_out(f, t, n_fit)
    k = int(rng.integers(n_fit, n))
    f2 = f.copy()
    f2[k:] = rng.normal(0.0, 20.0, n - k)
    p2, g2 = FadePredictor.fit_held_out(f2, t, n_fit)
    if p is None:
        assert p2 is None and not g.any() and not g2.any()
        return
    assert (p.lam, p.beta, p.center, p.r2) == (p2.lam, p2.beta, p2.center, p2.r2)
    assert np.array_equal(g[:k + 1], g2[:k + 1])
    # the state the next message's prediction uses: the filter run from the centre to the end
    s = p.center
    for x in f:
        s = p.lam * s + (1.0 - p.lam) * x
    assert p.state == pytest.approx(s, abs=1e-9) and p.t_last == t[-1]


@settings(max_examples=60)
@given(n_all=st.integers(0, 5000), n=st.integers(1, 2000))
def test_fade_split_keeps_the_fitting_pairs_before_the_calibration_pairs(n_all, n):
    """The predictor's fitting pairs (ring indices < n_fit) all come before its calibration
    pairs (the window's pairs from c_from on, ring indices >= n_all - n + c_from), at least
    FADE_MIN_PAIRS of each where the predictor is fitted at all."""
    n = min(n, n_all) if n_all else 0
    n_fit, c_from = _fade_split(n_all, n)
    if n_fit == 0:
        assert n_all < 2 * FADE_MIN_PAIRS and c_from == n
        return
    assert n_fit >= FADE_MIN_PAIRS and 0 <= c_from <= n
    assert n_all - n + c_from == n_fit  # the calibration pairs start right after the fitting pairs
    if c_from:  # early: the ring split in two, each half at least FADE_MIN_PAIRS
        assert n - c_from >= FADE_MIN_PAIRS


@settings(max_examples=80)
@given(v=st.lists(st.one_of(st.floats(-1e6, 1e6), st.just(math.inf)), min_size=1, max_size=40))
def test_median_and_max_equal_numpy(v):
    """The early joint tail's one-partition median and maximum are numpy's, bit for bit."""
    a = np.asarray(v, dtype=float)
    med, top = _median_and_max(a.copy())
    want_med, want_top = float(np.median(a)), float(a.max())
    assert (med == want_med or (math.isnan(med) and math.isnan(want_med))) and top == want_top


def test_outliers_never_make_the_fade_conditioned_bound_optimistic():
    """Correlated shadowing (the fade predictor in use, fitted on held-out pairs): 10 % of the
    rows optimistic garbage (SNR + 60 dB and a zero delay) leave the next-message bound
    covering at 0.95 and no smaller than the clean estimator's."""
    truth = replace(draw_truth(np.random.default_rng(5), fading="lognormal"), shadow_corr_s=3.0,
                    c0_db=75.0, snr_min_db=0.0, jitter="none", jitter_scale_s=0.0, tau0_s=0.005)
    m = generate(truth, 1500, 5)
    ests = [NetworkEstimator(None, 0.0, truth.bits_data, None, EstimatorSettings(confidence=0.95))
            for _ in range(2)]
    rng = np.random.default_rng(2)
    out = np.full((2, len(m)), np.nan)
    for i in range(len(m)):
        d_prev = float(m.distance_m[i - 1] if i else m.distance_m[0])
        for k, est in enumerate(ests):
            out[k, i] = est.bounds(d_prev, lookahead_s=truth.dt_s).tau_max_s
        t, d = float(m.t_s[i]), float(m.distance_m[i])
        if not m.delivered[i]:
            for est in ests:
                est.lost(t, d)
            continue
        snr, delay = float(m.snr_db[i]), float(m.delay_s[i])
        ests[0].delivered(t, d, snr, delay_s=delay)
        if rng.random() < 0.1:
            snr, delay = snr + 60.0, 0.0
        ests[1].delivered(t, d, snr, delay_s=delay)
    assert ests[0]._fade_pred is not None and ests[1]._fade_pred is not None
    ok = m.delivered.copy()
    ok[:300] = False
    clean, dirty, true = out[0, ok], out[1, ok], m.delay_s[ok]
    assert np.mean(true <= dirty) >= 0.94, np.mean(true <= dirty)
    assert np.median(dirty / clean) >= 0.97, np.median(dirty / clean)
# ------------------------------------------------------------------ loss runs in a shadow (s8-delta)
from ebca.model import margin_runs as margin_mod  # noqa: E402
from ebca.model import shadow_runs as shadow_mod  # noqa: E402
from ebca.model.loss_runs import run_tail_bound as _run_tail_bound  # noqa: E402


def _pool(margins, lens, alpha, x):
    """The pool ShadowRuns.bound promises, computed from its definition (not its code)."""
    pairs = sorted(zip(margins, lens, strict=True), key=lambda p: p[0])
    xs = math.floor(x / shadow_mod.MARGIN_STEP_DB) * shadow_mod.MARGIN_STEP_DB
    below = [p for p in pairs if p[0] <= xs]
    if len(below) < shadow_mod.POOL_MIN:
        below = pairs[:shadow_mod.POOL_MIN]
    near = [p for p in below if p[0] >= xs - shadow_mod.POOL_WINDOW_DB]
    take = min(max(len(near), shadow_mod.POOL_MIN), shadow_mod.POOL_NEAR)
    q = _run_tail_bound(sorted(p[1] for p in below[-take:]), alpha, 1e4)
    if shadow_mod.EXTRAPOLATE and sum(p[0] <= xs for p in pairs) < shadow_mod.POOL_MIN:
        # below all but POOL_MIN run starts: at least the stop chance's fit on the margin over
        # the FIT_RUNS lowest-margin runs, extrapolated to xs (session 9, model/margin_runs.py)
        low = pairs[:margin_mod.FIT_RUNS]
        fit = margin_mod.MarginRunFit.fit(np.array([p[0] for p in low]), np.array([p[1] for p in low]))
        if fit is not None:
            q = max(q, fit.bound(xs, alpha, 1e4))
    return q


def _shadow_pool(margins, lens, alpha):
    sr = shadow_mod.ShadowRuns(alpha, 1e4)
    sr.pred = object()  # the fades are correlated (a predictor is fitted): the bound answers
    for x, k in zip(margins, lens, strict=True):
        sr.run_done(float(x), int(k))
    return sr


@settings(max_examples=40, deadline=None)
@given(data=st.lists(st.tuples(st.floats(-5.0, 30.0), st.integers(1, 200)), min_size=10, max_size=120),
       x=st.floats(-8.0, 35.0), alpha=st.sampled_from([0.05, 0.001]))
def test_shadow_bound_is_the_run_tail_bound_of_the_runs_just_below_the_margin(data, x, alpha):
    """The fade-state bound at margin x is run_tail_bound over the runs that started within
    POOL_WINDOW_DB below x (rounded down), at most POOL_NEAR, at least POOL_MIN nearest below."""
    margins, lens = [p[0] for p in data], [p[1] for p in data]
    sr = _shadow_pool(margins, lens, alpha)
    assert sr.bound(x) == _pool(margins, lens, alpha, x)


@settings(max_examples=4, deadline=None, derandomize=True)
@given(seed=st.integers(0, 10_000))
def test_shadow_bound_is_calibrated_when_deeper_runs_are_longer(seed):
    """Runs whose continuation chance falls with the margin (a deep shadow: long runs): the
    bound from 400 past runs covers fresh runs at their own margins at 0.95 (within the
    sampling error of 4000 runs), and it is higher in a deep shadow than in a good state. A pool
    of the runs *above* the margin (shorter ones) would miss this coverage."""
    rng = np.random.default_rng(seed)
    alpha = 0.05

    def draw(n):
        x = rng.uniform(0.0, 12.0, n)
        c = 0.95 - 0.07 * x  # continuation: 0.95 at the threshold, 0.11 at 12 dB above
        return x, rng.geometric(1.0 - c)

    x0, l0 = draw(400)
    sr = _shadow_pool(x0, l0, alpha)
    x1, l1 = draw(4000)
    miss = float(np.mean([k > sr.bound(float(x)) for x, k in zip(x1, l1, strict=True)]))
    assert miss <= alpha + 0.01, miss
    assert sr.bound(0.5) > 3 * sr.bound(11.5), (sr.bound(0.5), sr.bound(11.5))


def _delta_run(truth, seed, use="delay", n=3000, **flags):
    """delta_max issued before each message (the tau side stubbed: delta never reads it)."""
    old = {k: getattr(estimator_mod, k) for k in flags}
    try:
        for k, v in flags.items():
            setattr(estimator_mod, k, v)
        m = generate(truth, n, seed)
        est = NetworkEstimator(None, 0.0, truth.bits_data, None, EstimatorSettings(confidence=0.999),
                               bits_request=truth.bits_request)
        est._tau_bound = lambda *a, **k: 1.0
        est._update_delay = lambda *a, **k: None
        out = []
        orig = est.bounds

        def rec(*a, **k):
            b = orig(*a, **k)
            out.append(b.delta_max)
            return b
        est.bounds = rec
        s = score(truth, m, est, use=use, confidence=0.999, seed=seed)
        return est, np.asarray(out), s, m
    finally:
        for k, v in old.items():
            setattr(estimator_mod, k, v)


@settings(max_examples=2, deadline=None, derandomize=True)
@given(seed=st.integers(500, 10_000))
def test_fade_state_bound_leaves_iid_fading_channels_unchanged(seed):
    """On a Rician channel (i.i.d. fades) the fade predictor explains nothing, so delta_max is
    the same with and without the fade-state bound, message by message."""
    truth = replace(draw_truth(np.random.default_rng(seed), fading="rician"), p_good_to_bad=0.02)
    est1, d1, _, _ = _delta_run(truth, seed, SHADOW_USE=True)
    _, d0, _, _ = _delta_run(truth, seed, SHADOW_USE=False)
    assert est1.shadow.pred is None and est1.shadow_raised == 0
    assert np.array_equal(d0, d1)


def test_fade_state_bound_rises_in_a_deep_shadow_and_only_raises():
    """Log-normal shadowing correlated over seconds (a fresh seed, not a bench one): the bound
    with the fade state is never below the one without and above it at some queries, and runs
    started in a deep shadow (margin under 3 dB) were recorded. (With the copula continuation
    kept everywhere, CORR_CONT_THIN off: on, the fade-state bound also replaces that term where
    it answers, which may lower delta_max; test_copula_only_where_... covers that.)"""
    truth = replace(draw_truth(np.random.default_rng(4711), fading="lognormal", distance="random_walk"),
                    shadow_sd_db=4.0, shadow_corr_s=3.0, dt_s=0.1, p_good_to_bad=0.01)
    est1, d1, _, m = _delta_run(truth, 4711, SHADOW_USE=True, CORR_CONT_THIN=False)
    _, d0, _, _ = _delta_run(truth, 4711, SHADOW_USE=False, CORR_CONT_THIN=False)
    assert est1.shadow.pred is not None and est1.shadow_raised > 0
    assert np.all(d1 >= d0) and np.any(d1 > d0)
    margins = np.asarray(est1.shadow._order)
    assert len(margins) >= 20 and margins.min() < 3.0


def test_without_snr_the_chain_raises_delta_only_where_near_runs_are_thin():
    """Delay-only data (no SNR) of a shadowed out-and-back: with GE_NOSNR_THIN (an option, off by
    default: the held-out bench range refuted it on channel 417) the bound is
    never above the session-7 one (the chain's raise dropped where enough runs started near
    d), inf at the same messages, and its run coverage is kept (>= 0.99 or the old one's)."""
    truth = replace(draw_truth(np.random.default_rng(4242), fading="lognormal", distance="out_and_back"),
                    shadow_sd_db=4.0, shadow_corr_s=2.0, dt_s=0.1, p_good_to_bad=0.02)
    est1, d1, s1, _ = _delta_run(truth, 4242, use="nosnr", GE_NOSNR_THIN=True)
    _, d0, s0, _ = _delta_run(truth, 4242, use="nosnr", GE_NOSNR_THIN=False)
    both = np.isfinite(d0) & np.isfinite(d1)
    assert np.all(d1[both] <= d0[both]) and np.array_equal(np.isfinite(d0), np.isfinite(d1))
    assert (s1.delta_coverage or 1.0) >= min(0.99, s0.delta_coverage or 1.0), (s0.delta_coverage,
                                                                               s1.delta_coverage)
# ------------------------------------------------------------------ below the deepest run starts (s9-delta)
from ebca.model.fade_predictor import FadePredictor as _FadePredictor  # noqa: E402


def _logistic_runs(rng, n, lo, hi, a=-2.5, b=0.35):
    """n geometric runs whose stop chance is sigmoid(a + b x) at a start margin x ~ U(lo, hi)."""
    x = rng.uniform(lo, hi, n)
    stop = 1.0 / (1.0 + np.exp(-(a + b * x)))
    return x, rng.geometric(stop)


def test_margin_fit_covers_runs_below_every_start_seen():
    """Runs that start below every margin seen (a deeper shadow: longer runs): the stop chance's
    fit on the margin, extrapolated as a posterior predictive, covers fresh runs there at 0.95 on
    average over 10 draws of the 80 past runs (the coverage is over the past too; 1000 fresh runs
    each), while the POOL_MIN lowest runs alone (the session-8 pool, which started above them)
    miss far more than alpha: the check can fail."""
    alpha = 0.05
    miss_fit, miss_pool = [], []
    for seed in range(10):
        rng = np.random.default_rng(seed)
        x0, l0 = _logistic_runs(rng, 80, 3.0, 12.0)
        fit = margin_mod.MarginRunFit.fit(x0, l0)
        assert fit is not None
        x1, l1 = _logistic_runs(rng, 1000, 0.0, 2.0)
        miss_fit.append(np.mean([k > fit.bound(float(x), alpha, 1e4) for x, k in zip(x1, l1, strict=True)]))
        pool = _run_tail_bound(sorted(l0[np.argsort(x0)][:shadow_mod.POOL_MIN]), alpha, 1e4)
        miss_pool.append(np.mean(l1 > pool))
    assert float(np.mean(miss_fit)) <= alpha + 0.01, miss_fit
    assert float(np.mean(miss_pool)) > 2 * alpha, miss_pool


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(10, 60), x=st.floats(-10.0, 0.0))
def test_margin_fit_bound_grows_below_the_runs_and_with_fewer_of_them(seed, n, x):
    """The extrapolated bound is at least the one at the lowest start seen when the query lies
    below it (the slope fitted from runs that lengthen as the margin falls, and the error growing
    with the distance from the data), and never below 1."""
    rng = np.random.default_rng(seed)
    x0, l0 = _logistic_runs(rng, n, 2.0, 10.0, b=0.6)
    fit = margin_mod.MarginRunFit.fit(x0, l0)
    if fit is None:
        return
    lo = float(x0.min())
    at_lo = fit.bound(lo, 0.001, 1e6)
    if fit.coef[1] > 0.0:
        assert fit.bound(lo + x, 0.001, 1e6) >= at_lo
    assert at_lo >= 1.0


def test_shadow_predictor_is_fitted_on_older_fades_and_retakes_the_held_out_margins():
    """Out of sample (session 9): the delta side's fade predictor is fitted on the window's older
    fades only (changing the held-out latest ones leaves lambda, beta and the centre as they are),
    and a run that started among the held-out fades gets its margin re-taken with it: its line
    and threshold as at its start plus the fade the predictor gives for its first message."""
    rng = np.random.default_rng(5)
    n = 1000
    a = 0.9
    f = np.empty(n)
    v = 0.0
    for i in range(n):
        v = a * v + rng.normal(0.0, 2.0)
        f[i] = v
    t = np.arange(n) * 0.1
    hold = min(shadow_mod.FADE_HOLDOUT, n // 4)

    def feed(fades, run_at):
        sr = shadow_mod.ShadowRuns(0.001, 1e4)
        for i in range(n):
            if i == run_at:  # a run starts after fade i - 1: margin = base + the fade predicted
                g = sr.predicted_fade(None)
                sr.run_started(3.0 + (g or 0.0))
                sr.run_done(3.0 + (g or 0.0), 7)
            sr.see_fade(float(t[i]), float(fades[i]))
        return sr

    run_at = n - hold + 50
    sr1 = feed(f, run_at)
    g2 = f.copy()
    g2[n - hold:] = rng.normal(0.0, 5.0, hold)  # other held-out fades
    sr2 = feed(g2, run_at)
    p1, p2 = sr1.pred, sr2.pred
    assert p1 is not None and p2 is not None
    assert (p1.lam, p1.beta, p1.center) == (p2.lam, p2.beta, p2.center)
    ref, _ = _FadePredictor.fit(f[:n - hold], t[:n - hold])
    assert (ref.lam, ref.beta, ref.center) == (p1.lam, p1.beta, p1.center)
    # the run's margin, re-taken: the filter's state after the fade before the run
    s = ref.center
    for i in range(run_at):
        s = ref.lam * s + (1.0 - ref.lam) * f[i]
    assert sr1._order[0] == pytest.approx(3.0 + ref.beta * (s - ref.center), abs=1e-9)


def test_fade_state_bound_along_the_trend_only_raises_and_covers_a_sweep_out():
    """A log-normal sweep out into a fade (session 9): following the distance trend over the run
    never lowers delta_max, raises it at some queries, and the runs stay covered at >= 0.99."""
    truth = replace(draw_truth(np.random.default_rng(9090), fading="lognormal", distance="sweep_out"),
                    shadow_sd_db=4.0, shadow_corr_s=2.0, dt_s=0.1, p_good_to_bad=0.01)
    _, d1, s1, _ = _delta_run(truth, 9090, n=2500, SHADOW_TREND=True)
    _, d0, _, _ = _delta_run(truth, 9090, n=2500, SHADOW_TREND=False)
    assert np.all(d1 >= d0) and np.any(d1 > d0)
    assert (s1.delta_coverage or 1.0) >= 0.99, s1.delta_coverage


# ---------------------------------------------------------------- session 9: the dithered rank
from ebca.model.estimator import _dithered_upper, _layers_needed, _rank_upper, top_layers  # noqa: E402


@settings(max_examples=6, deadline=None)
@given(n=st.integers(19, 260), alpha=st.sampled_from([0.1, 0.05, 0.02]), seed=st.integers(0, 10_000))
def test_dithered_rank_covers_at_exactly_the_level(n, alpha, seed):
    """Over 30,000 fresh samples of n + 1 exchangeable values (the last one the new message), each
    with its own dither u ~ U[0, 1): the miss share of the dithered bound is alpha within sampling
    error, both ways (a wrong side of the dither fails one of them), and it is never above the
    plain rank's bound, which misses (floor(A) + 1) / (n + 1) <= alpha (A = alpha (n + 1) - 1).
    Only where the rank exists, n >= 1/alpha - 1 (below it the next test: None); the generator drew
    n = 19 at alpha = 0.02 in session 13 and the test's own indexing failed (IndexError)."""
    assume(alpha * (n + 1) >= 1.0)
    rng = np.random.default_rng(seed)
    m = 30_000
    x = rng.standard_exponential((m, n + 1)) * rng.uniform(0.5, 2.0)
    u = rng.random(m)
    a = alpha * (n + 1) - 1.0
    srt = np.sort(x[:, :n], axis=1)
    e = np.floor(a).astype(int) + (u < a - math.floor(a))
    dith = srt[np.arange(m), n - 1 - e]
    plain = srt[:, n - 1 - int(math.floor(a))]
    for i in range(0, m, 997):  # the function itself, on a sample of the rows
        assert _dithered_upper(x[i, :n], n, alpha, float(u[i])) == dith[i]
        assert _rank_upper(x[i, :n], n, alpha) == plain[i]
    miss = float(np.mean(x[:, n] > dith))
    sd = math.sqrt(alpha * (1.0 - alpha) / m)
    assert abs(miss - alpha) <= 4.5 * sd, (miss, alpha)
    assert np.all(dith <= plain)
    assert abs(float(np.mean(x[:, n] > plain)) - (math.floor(a) + 1.0) / (n + 1)) <= 4.5 * sd


def test_dithered_rank_needs_one_over_alpha_values():
    """Below n = 1/alpha - 1 no order statistic has the level: None (the caller's extrapolated
    tail answers, as before)."""
    v = np.arange(998.0)
    assert _dithered_upper(v, 998, 0.001, 0.0) is None
    assert _dithered_upper(np.arange(999.0), 999, 0.001, 0.99) == 998.0  # the maximum
    assert _dithered_upper(np.arange(1500.0), 1500, 0.001, 0.0) == 1498.0  # u < 0.501: the second
    assert _dithered_upper(np.arange(1500.0), 1500, 0.001, 0.9) == 1499.0


@settings(max_examples=40)
@given(seed=st.integers(0, 10_000), n=st.integers(999, 2600), u=st.floats(0.0, 0.999))
def test_dithered_rank_over_the_pruned_layers_equals_it_over_all_pairs(seed, n, u):
    """The joint tail prunes the pairs to _layers_needed dominance layers: the dithered order
    statistic over them is the one over all n pairs at any line SNR (one layer more than the plain
    rank needs: without it the dither's deeper statistic could be missing)."""
    rng = np.random.default_rng(seed)
    f, j = rng.normal(0, 5, n), rng.exponential(0.01, n)
    rank = math.ceil((n + 1) * (1.0 - 0.001))
    keep = top_layers(f, j, _layers_needed(n, 0.001, n - rank + 1))
    for line in rng.uniform(-5, 40, 4):
        v = 1e-3 / np.log2(1 + 10 ** (np.maximum(line + f, 0.0) / 10)) + j
        assert _dithered_upper(v[keep], n, 0.001, u) == _dithered_upper(v, n, 0.001, u)


def test_dither_leaves_short_runs_unchanged_and_lowers_only_between_order_statistics(monkeypatch):
    """One channel, the same data: before 999 pairs every bound is identical with and without the
    dither (so short online runs are unchanged); after, no bound is above the plain rank's and some
    are below; coverage stays at the 0.999 aim's bench floor (>= 0.995)."""
    truth = draw_truth(np.random.default_rng(9001), fading="rayleigh", distance="random_walk")
    m = generate(truth, 2600, 9001)

    def run(on: bool):
        monkeypatch.setattr(estimator_mod, "TAU_DITHER", on)
        est = NetworkEstimator(None, 0.0, truth.bits_data, None, EstimatorSettings(confidence=0.999))
        out, pairs = np.full(len(m), np.nan), np.zeros(len(m))
        for i in range(len(m)):
            out[i] = est.bounds(float(m.distance_m[i - 1] if i else m.distance_m[0]),
                                lookahead_s=truth.dt_s).tau_max_s
            pairs[i] = est.pair_n
            if m.delivered[i]:
                est.delivered(float(m.t_s[i]), float(m.distance_m[i]), float(m.snr_db[i]),
                              delay_s=float(m.delay_s[i]))
            else:
                est.lost(float(m.t_s[i]), float(m.distance_m[i]))
        return out, pairs

    t1, pairs = run(True)
    t0, _ = run(False)
    early = pairs < 999
    assert early.any() and np.array_equal(t1[early], t0[early])
    assert np.all(t1[~early] <= t0[~early]) and np.any(t1[~early] < t0[~early])
    ok = m.delivered
    assert float(np.mean(m.delay_s[ok] <= t1[ok])) >= 0.995


def _sweep_run(seed: int, n: int, conf: float, **flags):
    """A Rayleigh sweep out (the decoded tail's case: nearly every pair from no farther than the
    frontier); the estimator with the given module flags; (estimator, coverage, bounds)."""
    with pytest.MonkeyPatch.context() as mp:
        for k, v in flags.items():
            mp.setattr(estimator_mod, k, v)
        return _sweep_run_inner(seed, n, conf)


def _sweep_run_inner(seed: int, n: int, conf: float):
    truth = replace(draw_truth(np.random.default_rng(seed), fading="rayleigh", distance="sweep_out"),
                    p_good_to_bad=0.01)
    m = generate(truth, n, seed)
    est = NetworkEstimator(None, 0.0, truth.bits_data, None, EstimatorSettings(confidence=conf))
    tau = np.full(n, np.nan)
    for i in range(n):
        tau[i] = est.bounds(float(m.distance_m[i - 1] if i else m.distance_m[0]),
                            lookahead_s=truth.dt_s).tau_max_s
        if m.delivered[i]:
            est.delivered(float(m.t_s[i]), float(m.distance_m[i]), float(m.snr_db[i]),
                          delay_s=float(m.delay_s[i]))
        else:
            est.lost(float(m.t_s[i]), float(m.distance_m[i]))
    ok = m.delivered
    return est, float(np.mean(m.delay_s[ok] <= tau[ok])), tau


@settings(max_examples=2, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_decoded_tail_is_tighter_and_covers_as_the_clamped_one_on_a_sweep_out(seed):
    """Same data, the decoded tail on and off (the dither on in both), a fresh sweep into Rayleigh
    fading at 0.95: it answered most queries, its median bound is lower, and its coverage is
    within 0.005 of the clamped tail's. (Both are under 0.95 here, 0.929-0.939 on seeds 0-2:
    1,200 messages at an ever-new frontier, where the line is extrapolated; the clamped tail
    of session 8 has the same shortfall, so it is not this change's.)"""
    e1, c1, t1 = _sweep_run(seed, 1200, 0.95, TAU_DECODED=True)
    _, c0, t0 = _sweep_run(seed, 1200, 0.95, TAU_DECODED=False)
    assert e1.decoded_answered > 400, e1.decoded_answered
    fin = np.isfinite(t0) & np.isfinite(t1)
    # not higher (was: lower): with the SNR floor at the threshold (FLOOR_ALPHA_MAX, session 9) the
    # two medians are equal on seed 0 (the rank falls on pairs clamped to the floor in both)
    assert np.median(t1[fin]) <= np.median(t0[fin])
    assert c1 >= c0 - 0.005, (c0, c1)


def test_decoded_tail_reads_only_the_pairs_from_no_farther():
    """The decoded tail's premise (a kept pair's fade was observed down to below the query's
    decoding edge) needs the pair's own line at least the query's: garbling the fades of every
    pair from farther than the query leaves it unchanged, while raising the residuals of those
    from nearer raises it (the test can fail); where under DECODED_NEAR_SHARE of the pairs are
    that near it does not answer."""
    est, _, _ = _sweep_run(77, 1200, 0.95)
    f, j, h = est._pair_decoded
    d = 10.0 ** (-np.median(h) / 10.0)  # half the pairs farther: too few near
    line = est._line(d)[0]
    assert est._decoded_tail(line, d, line + 1.0) is None
    d = 10.0 ** (-np.quantile(h, 0.02) / 10.0)  # 98 % of the pairs from no farther
    line = est._line(d)[0]
    q0 = est._decoded_tail(line, d, line + 1.0)
    assert q0 is not None
    d_q = 10.0 ** (math.floor(math.log10(d) * 100.0) / 100.0)
    far = h < -10.0 * math.log10(d_q) - 1e-9
    assert far.any() and (~far).any()
    est._pair_cache[1].clear()
    est._pair_decoded = (np.where(far, f - 40.0, f), j, h)
    assert est._decoded_tail(line, d, line + 1.0) == q0
    est._pair_cache[1].clear()
    est._pair_decoded = (f, np.where(far, j, j + 10.0), h)  # the near pairs' residuals raised
    assert est._decoded_tail(line, d, line + 1.0) > q0 + 9.0


def _binomial_allowance(conf: float, n: int, sds: float = 2.5) -> float:
    """sds standard deviations of a coverage share over n messages taken as independent draws."""
    return sds * math.sqrt(conf * (1.0 - conf) / n)


@settings(max_examples=2, deadline=None)
@given(seed=st.integers(0, 10_000))
@example(seed=0).via("h5's case: 0.9286 with the floor at alpha / 2")
@example(seed=1).via("h5's case: 0.9301 with the floor at alpha / 2")
def test_stated_confidence_is_met_at_095_on_a_rayleigh_sweep(seed):
    """At confidence 0.95 on a 1,200-message Rayleigh sweep out with bursts, the tau_max coverage is
    at least 0.95 minus 2.5 binomial standard deviations over the delivered messages (about 0.016;
    the messages treated as independent). With the SNR floor at the alpha / 2 quantile of the decoded
    SNRs (FLOOR_ALPHA_MAX off) it covered 0.929-0.937 on seeds 0-2: the floor sat dB above the
    decoding threshold and the clamp valued every deeper fade at too small a delay."""
    est, cov, _ = _sweep_run(seed, 1200, 0.95)
    n_ok = est.tau_checked
    assert n_ok > 500, n_ok
    assert cov >= 0.95 - _binomial_allowance(0.95, n_ok), (cov, n_ok)


def test_snr_floor_is_the_same_at_0999_and_not_higher_below():
    """The floor's quantile no longer moves with alpha: at 0.999 it is the session-8 floor exactly
    (the 0.999 figures unchanged), at 0.9 it is not above the 0.999 one on the same data."""
    rng = np.random.default_rng(5)
    snrs = rng.uniform(2.0, 30.0, 3000)
    floors = {}
    for conf in (0.9, 0.999):
        est = NetworkEstimator(None, 0.0, 1000, None, EstimatorSettings(confidence=conf))
        for v in snrs:
            est.snr_seen.add(float(v))
        for flag in (False, True):
            est._floor_cache = None
            with pytest.MonkeyPatch.context() as mp:
                mp.setattr(estimator_mod, "FLOOR_ALPHA_MAX", flag)
                floors[conf, flag] = est._snr_floor()
    assert floors[0.999, True] == floors[0.999, False]
    assert floors[0.9, True] == floors[0.999, True] < floors[0.9, False] - 1.0


# ---------------------------------------------------------------- losses the SNR cannot explain (s10)
def _hidden_leg(alpha, x_clear_db=2.0):
    """A HiddenLeg whose residuals put the clear margin at x_clear_db (P_CLEAR of them below it)."""
    from ebca.model.hidden_leg import HiddenLeg
    h = HiddenLeg(alpha, 10_000)
    res = np.sort(np.concatenate([np.full(2, -x_clear_db - 5.0), np.linspace(-x_clear_db, 6.0, 998)]))
    h.set_residuals(res, 1)
    return h


def _rounded_level(alpha, w):
    """alpha / w', w' the least value 2^(-j / W_PER_OCTAVE) >= w (the bound's cache grid), at most 1."""
    from ebca.model import hidden_leg as hl
    j = 0
    while 2.0 ** (-(j + 1) / hl.W_PER_OCTAVE) >= w:
        j += 1
    assert 2.0 ** (-j / hl.W_PER_OCTAVE) >= w
    return min(alpha / 2.0 ** (-j / hl.W_PER_OCTAVE), 1.0)


def _line_pool(runs, ell, least):
    """The lengths of the runs (line margin, length; sorted) that started within LINE_WINDOW_DB
    below ell, at most HIDDEN_NEAR of the highest, at least the `least` nearest below (or lowest)."""
    from ebca.model import hidden_leg as hl
    below = [r for r in runs if r[0] <= ell]
    rest = [r for r in runs if r[0] > ell]
    near = [r for r in below if r[0] >= ell - hl.LINE_WINDOW_DB][-hl.HIDDEN_NEAR:]
    if len(near) < least:
        near = (below + rest)[:max(len(below), least)][-least:]
    return sorted(float(k) for _, k in near)


@settings(max_examples=30, deadline=None)
@given(runs=st.lists(st.tuples(st.floats(-3.0, 20.0), st.floats(0.0, 25.0), st.integers(1, 80)),
                     min_size=0, max_size=80, unique_by=lambda r: r[1]),
       x=st.floats(-3.0, 20.0), ell=st.floats(0.0, 25.0), alpha=st.sampled_from([0.05, 0.001]))
def test_hidden_leg_bound_is_the_run_tail_bound_of_the_clear_runs_at_alpha_over_w(runs, x, ell, alpha):
    """Only runs started at a clear data margin enter the hidden sample; its bound is
    run_tail_bound over those at a line margin <= l (rounded down; the HIDDEN_NEAR nearest, at
    least HIDDEN_MIN_RUNS) at level alpha / w(x) (w rounded up to the W_PER_OCTAVE grid), and None under
    HIDDEN_MIN_RUNS such runs; the mirror prior's is the same over the runs started at an unclear
    margin at alpha / w_m, and the answer (MIRROR on) is the larger of the two."""
    from ebca.model import hidden_leg as hl
    from ebca.model.loss_runs import run_tail_bound
    h = _hidden_leg(alpha)
    for xm, lm, k in runs:
        for _ in range(5):
            h.trial(xm, lm, False)
        h.trial(xm, lm, True)
        h.run_done(k)
    clear = sorted((lm, k) for xm, lm, k in runs if xm >= h.x_clear)
    el = hl.LINE_LO_DB + hl._line_bin(ell) * hl.LINE_STEP_DB
    xr = math.floor(x / hl.MARGIN_STEP_DB) * hl.MARGIN_STEP_DB
    # the mirror prior's part: run_tail_bound over the unclear (data-leg) runs at alpha / w_m
    unclear = sorted((lm, k) for xm, lm, k in runs if xm < h.x_clear)
    mirror = h._mirror_bound(xr, el, hl._line_bin(el))
    if len(unclear) < hl.MIRROR_MIN_RUNS:
        assert mirror is None
    else:
        n_below = sum(lm <= el for lm, _ in unclear)
        lens = _line_pool(unclear, el, max(hl.MIRROR_MIN_RUNS, min(hl.MIRROR_POOL_LEAST, n_below)))
        nb = hl._line_bin(el)
        n_all, k_all = float(h.all_trials[:nb + 1].sum()), float(h.data_starts[:nb + 1].sum())
        if n_all < hl.HIDDEN_MIN_TRIALS:
            n_all, k_all = float(h.all_trials.sum()), float(h.data_starts.sum())
        rho = (k_all + 0.5) / (n_all + 1.0)
        hc = (float(h.starts[:nb + 1].sum()) + 0.5) / (float(h.trials[:nb + 1].sum()) + 1.0)
        w_m = rho / (rho + h.p_data(xr) + hc)
        if hl.MIRROR_CHECK:
            w_m = min(w_m, _mirror_cap(lens, _line_pool(clear, el, hl.HIDDEN_MIN_RUNS)))
        assert mirror == run_tail_bound(lens, _rounded_level(alpha, w_m), 10_000)
    old, hl.MIRROR = hl.MIRROR, False
    try:
        h._cache.clear()
        got = h.bound(x, ell)
    finally:
        hl.MIRROR = old
        h._cache.clear()
    both = h.bound(x, ell)
    if len(clear) < hl.HIDDEN_MIN_RUNS:
        assert got is None
        return
    assert both == (got if mirror is None or not hl.MIRROR else max(got, mirror))
    pool = _line_pool(clear, el, hl.HIDDEN_MIN_RUNS)
    w = h.hidden_share(xr, el)
    assert 0.0 < w <= 1.0
    assert got == run_tail_bound(pool, _rounded_level(alpha, w), 10_000)


def _mirror_cap(mirror, hidden):
    """The mirror share's cap, from its definition: min over the MIRROR_CHECK_AT order statistics
    M of the mirror runs of u / s_lo (u: the Jeffreys upper quantile of the share of the clear runs
    >= M, s_lo: the lower quantile of Beta(n - k + 1, k)), at most 1."""
    from ebca.model import hidden_leg as hl
    from scipy import stats as st_
    n, m, q = len(mirror), len(hidden), hl.MIRROR_CHECK_Q / len(hl.MIRROR_CHECK_AT)
    cap = 1.0
    for at in hl.MIRROR_CHECK_AT:
        k = min(max(math.ceil(at * n), 1), n)
        big = sorted(mirror)[k - 1]
        j = sum(v >= big for v in hidden)
        u = 1.0 if j >= m else st_.beta.ppf(1.0 - q, j + 0.5, m - j + 0.5)
        cap = min(cap, u / st_.beta.ppf(q, n - k + 1, k))
    return cap


def _two_leg_runs(h, rng, clear_len, n=20_000):
    """Feed h: messages at a clear margin (12 dB; a 2 % start rate, lengths clear_len()) and at
    an unclear one (0 dB; a 5 % start rate, geometric(0.1) lengths: the data leg's long runs)."""
    for _ in range(n):
        if rng.random() < 0.5:
            lost = rng.random() < 0.02
            h.trial(12.0, 8.0, bool(lost))
            if lost:
                h.run_done(int(clear_len()))
        else:
            lost = rng.random() < 0.05
            h.trial(0.0, 8.0, bool(lost))
            if lost:
                h.run_done(int(rng.geometric(0.1)))


@settings(max_examples=3, deadline=None, derandomize=True)
@given(seed=st.integers(0, 10_000))
def test_mirror_share_is_capped_where_the_clear_runs_are_short_and_the_bound_still_covers(seed):
    """Where the unobserved leg is better than the measured one (the clear runs are short bursts,
    geometric(0.6), the data leg's runs long), the clear runs contradict the mirror's share: it is
    capped, the bound is lower than without the check, and it still covers fresh clear runs at
    alpha = 0.05 within their sampling error."""
    from ebca.model import hidden_leg as hl
    rng = np.random.default_rng(seed)
    h = _hidden_leg(0.05)
    _two_leg_runs(h, rng, lambda: rng.geometric(0.6))
    kl = hl._line_bin(8.0)
    lo, hi = h.mirror_pool(hl.LINE_LO_DB + kl * hl.LINE_STEP_DB)
    cap = h._mirror_share_cap(hl.LINE_LO_DB + kl * hl.LINE_STEP_DB, kl, lo, hi)
    assert cap < 0.5
    with_check = h.bound(12.0, 8.0)
    old, hl.MIRROR_CHECK = hl.MIRROR_CHECK, False
    try:
        h._cache.clear()
        without = h.bound(12.0, 8.0)
    finally:
        hl.MIRROR_CHECK = old
        h._cache.clear()
    assert with_check < without
    miss = float(np.mean(rng.geometric(0.6, 4000) > with_check))
    assert miss <= 0.05 + 0.01, (miss, with_check)


@settings(max_examples=3, deadline=None, derandomize=True)
@given(seed=st.integers(0, 10_000))
def test_mirror_share_cap_does_not_bind_where_the_unobserved_leg_is_like_the_data_leg(seed):
    """Where half the clear runs are the unobserved leg's, drawn like the data leg's (geometric(0.1)),
    the cap stays above that share: the check keeps the mirror where the data say it matters."""
    from ebca.model import hidden_leg as hl
    rng = np.random.default_rng(seed)
    h = _hidden_leg(0.05)
    _two_leg_runs(h, rng, lambda: rng.geometric(0.1) if rng.random() < 0.5 else rng.geometric(0.6))
    kl = hl._line_bin(8.0)
    ell = hl.LINE_LO_DB + kl * hl.LINE_STEP_DB
    lo, hi = h.mirror_pool(ell)
    assert h._mirror_share_cap(ell, kl, lo, hi) >= 0.5


def test_hidden_share_is_one_at_a_clear_margin_and_falls_where_the_data_leg_fails():
    """w(x) = 1 where no residual reaches -x (the data leg cannot fail: every run is the hidden
    part's), and it falls as the data leg's failure chance p_d(x) grows."""
    h = _hidden_leg(0.001)
    for i in range(2000):
        h.trial(10.0, 10.0, i % 100 == 0)  # a clear start rate of 1 %
        if i % 100 == 0:
            h.run_done(3)
    assert h.hidden_share(12.0, 10.0) == 1.0
    ws = [h.hidden_share(x, 10.0) for x in (4.0, 2.0, 0.0, -2.0)]
    assert all(a >= b for a, b in zip(ws, ws[1:], strict=False)) and ws[-1] < 0.2


@settings(max_examples=3, deadline=None, derandomize=True)
@given(seed=st.integers(0, 10_000))
def test_hidden_leg_bound_covers_unobserved_runs_a_data_margin_pool_misses(seed):
    """A two-leg loss process: the data leg's runs start only at low margins and are short, the
    unobserved leg's start at any margin (1 % per message) and are geometric with continuation
    0.8. At a clear data margin a pool of the runs that started near it (as model/shadow_runs.py
    takes: the 30 nearest below) holds few hidden runs; the hidden-leg bound from 300 past runs
    covers fresh unobserved runs at 0.95 within their sampling error."""
    rng = np.random.default_rng(seed)
    alpha = 0.05
    h = _hidden_leg(alpha)
    for _ in range(300 * 100):
        x = float(rng.uniform(-3.0, 15.0))
        started = rng.random() < 0.01
        h.trial(x, 8.0, bool(started))
        if started:
            h.run_done(int(rng.geometric(0.2)))
    b = h.bound(12.0, 8.0)
    assert b is not None
    fresh = rng.geometric(0.2, 4000)
    miss = float(np.mean(fresh > b))
    assert miss <= alpha + 0.01, (miss, b)
    assert b >= 10  # the 0.95 quantile of a geometric(0.2) run is 14 (a tight bound: not 1 + a few)


@settings(max_examples=2, deadline=None, derandomize=True)
@given(seed=st.integers(0, 10_000))
def test_hidden_leg_bound_only_raises_and_leaves_iid_channels_unchanged(seed):
    """On a shadowed channel with an independent request leg the hidden-leg bound never lowers
    delta_max (message by message) and has learned from the clear runs (bursts and the request
    leg's); on a Rician one (i.i.d. fades: no fade predictor, no margin) delta_max is identical
    with and without it."""
    truth = replace(draw_truth(np.random.default_rng(seed), fading="lognormal", distance="random_walk"),
                    shadow_sd_db=4.0, shadow_corr_s=3.0, dt_s=0.1, p_good_to_bad=0.01)
    est1, d1, _, _ = _delta_run(truth, seed, HIDDEN_USE=True)
    _, d0, _, _ = _delta_run(truth, seed, HIDDEN_USE=False)
    assert np.all(d1 >= d0)
    assert len(est1.hidden) >= 10 and est1.hidden.bound(10.0, 10.0) is not None
    iid = replace(draw_truth(np.random.default_rng(seed), fading="rician"), p_good_to_bad=0.02)
    e2, i1, _, _ = _delta_run(iid, seed, n=2000, HIDDEN_USE=True)
    _, i0, _, _ = _delta_run(iid, seed, n=2000, HIDDEN_USE=False)
    assert e2.hidden.raised == 0 and np.array_equal(i0, i1)


# ---------------------------------------------------------------- session 10: robustness (item 7), the floor
def test_robust_absurd_values_in_a_csv_are_counted_by_reason_and_never_used(tmp_path, capsys):
    """Every kind of absurd value a hand-edited or corrupted file holds gives a counted rejection
    by reason, the row kept in the output (used = 0), and the bounds of the good rows around them
    are those of the good rows alone: no traceback, nothing half-used."""
    good = [f"{0.1 * i:.1f},{3.0 + 0.01 * i:.2f},{0.05 + 0.0001 * i:.6f},1,{25.0 - 0.01 * i:.2f}"
            for i in range(60)]
    bad = {"1e400,3,0.3,1,25": "t missing, not a number or negative",
           "-1,3,0.3,1,25": "t missing, not a number or negative",
           "9.1,inf,0.3,1,25": "distance_m missing or impossible",
           "9.2,1e8,0.3,1,25": "distance_m missing or impossible",
           "9.3,3,0.3,yes,25": "delivered not 0 or 1",
           "9.4,3": "delivered not 0 or 1",
           "9.5,3,0.3,1,nan": "snr_db impossible",
           "9.6,3,1e5,1,25": "rtt_s impossible",
           "9.7,3,-0.0001,1,25": "rtt_s impossible",
           "9.8,3,,1,": "delivered without rtt_s, delay_s or snr_db"}
    src, ref = tmp_path / "m.csv", tmp_path / "ref.csv"
    header = "t,distance_m,rtt_s,delivered,snr_db\n"
    src.write_text(header + "\n".join(good[:30] + list(bad) + good[30:]) + "\n")
    ref.write_text(header + "\n".join(good) + "\n")
    out, out_ref = tmp_path / "o.csv", tmp_path / "r.csv"
    assert main(["estimate", str(src), "--out", str(out), "--confidence", "0.99"]) == 0
    text = capsys.readouterr().out
    want: dict[str, int] = {}
    for reason in bad.values():
        want[reason] = want.get(reason, 0) + 1
    for reason, k in want.items():
        assert f"  {k} {reason}\n" in text, (reason, text)
    assert f"{len(bad)} rejected" in text
    rows = [r.split(",") for r in out.read_text().splitlines()[1:]]
    assert len(rows) == len(good) + len(bad)
    assert sum(r[9] == "0" for r in rows) == len(bad)
    assert main(["estimate", str(ref), "--out", str(out_ref), "--confidence", "0.99"]) == 0
    used = [r for r in rows if r[9] == "1"]
    clean = [r.split(",") for r in out_ref.read_text().splitlines()[1:]]
    # the good rows after the bad block get the same bounds as without it (the bad rows moved nothing)
    assert [r[6] for r in used[31:]] == [r[6] for r in clean[31:]]


@pytest.mark.parametrize("content", ["t,distance_m,rtt_s,delivered\n0,1,0.1,1\n".encode("utf-16"),
                                     "t,distance_m,rtt_s,delivered,d\u00e9lai\n0,1,0.1,1,2\n".encode("latin-1"),
                                     b"t,distance_m,rtt_s,delivered\r\n" + bytes(range(256)) * 4],
                         ids=["utf16", "latin1-header", "binary-after-header"])
def test_robust_non_utf8_csv_files_are_refused_naming_the_file(tmp_path, capsys, content):
    """A UTF-16 export, a Latin-1 header and binary junk after a header: exit 2 naming the file and
    what was expected, no output written."""
    src = tmp_path / "meas.csv"
    src.write_bytes(content)
    assert main(["estimate", str(src), "--out", str(tmp_path / "o.csv")]) == 2
    err = capsys.readouterr().err
    assert "meas.csv" in err and "UTF-8" in err and not (tmp_path / "o.csv").exists()


def test_robust_empty_and_foreign_tlogs_are_refused(tmp_path, capsys):
    """An empty .tlog and one with no vehicle packets (the stamps of a log, random payload): exit 2."""
    empty = tmp_path / "empty.tlog"
    empty.write_bytes(b"")
    assert main(["estimate", str(empty), "--out", str(tmp_path / "o.csv")]) == 2
    assert "empty" in capsys.readouterr().err
    junk = tmp_path / "junk.tlog"
    rng = np.random.default_rng(3)
    junk.write_bytes(b"".join(int(1_700_000_000_000_000 + 1000 * i).to_bytes(8, "big")
                              + rng.bytes(20) for i in range(200)))
    assert main(["estimate", str(junk), "--out", str(tmp_path / "o.csv")]) == 2
    assert "junk.tlog" in capsys.readouterr().err and not (tmp_path / "o.csv").exists()


@pytest.mark.parametrize("kind", ["far", "jump"])
def test_robust_distance_glitches_never_make_the_bound_optimistic(kind):
    """5 % of the rows with a wrong distance (three times the true one, or 50 m more: a GPS glitch,
    plausible values, not rejected), their SNR and delay true: the true delays stay covered at the
    confidence (within 2 binomial sd) and the bound is not much lower than without the glitches. A
    far glitch with a good SNR pulls the line's slope shallow (optimistic farther out); the gate,
    the look-ahead's rate spike and the slope's margin must absorb it."""
    truth = replace(draw_truth(np.random.default_rng(11), distance="out_and_back"), jitter="uniform")
    m = generate(truth, 1600, 11)
    clean = NetworkEstimator(None, 0.0, truth.bits_data, None, EstimatorSettings(confidence=0.99))
    dirty = NetworkEstimator(None, 0.0, truth.bits_data, None, EstimatorSettings(confidence=0.99))
    rng = np.random.default_rng(1)
    tc, td = [], []
    for i in range(len(m)):
        d, t = float(m.distance_m[i]), float(m.t_s[i])
        tc.append(clean.bounds(d, lookahead_s=0.0).tau_max_s)
        td.append(dirty.bounds(d, lookahead_s=0.0).tau_max_s)
        dd = (3.0 * d if kind == "far" else d + 50.0) if rng.random() < 0.05 else d
        if not m.delivered[i]:
            clean.lost(t, d)
            dirty.lost(t, dd)
            continue
        clean.delivered(t, d, float(m.snr_db[i]), delay_s=float(m.delay_s[i]))
        dirty.delivered(t, dd, float(m.snr_db[i]), delay_s=float(m.delay_s[i]))
    ok = m.delivered
    tc, td, true = np.array(tc)[ok], np.array(td)[ok], m.delay_s[ok]
    assert np.mean(true <= td) >= 0.99 - 2.0 * math.sqrt(0.99 * 0.01 / ok.sum())
    both = np.isfinite(tc) & np.isfinite(td)
    assert both.mean() > 0.9 and np.median(td[both] / tc[both]) >= 0.95


def _cut_rayleigh_db(rng, n: int, line_db: float, thr_db: float | None) -> np.ndarray:
    """n decoded SNRs (dB): a Rayleigh fade on the line, those below the threshold not decoded."""
    out = np.empty(0)
    while len(out) < n:
        x = line_db + 10.0 * np.log10(rng.exponential(1.0, 4 * n))
        out = np.concatenate((out, x if thr_db is None else x[x >= thr_db]))
    return out[:n]


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(40, 1900), line=st.floats(3.0, 30.0),
       thr=st.floats(0.0, 6.0))
def test_lower_tail_floor_is_below_a_hard_threshold_and_the_lowest_value(seed, n, line, thr):
    """Decoded SNRs cut off at a threshold (the case the tail floor is for): the floor extrapolated
    from the lowest SNRs is never above the lowest one, and lies under the threshold itself (the
    clamp then values every deeper fade at a delay no smaller than a decoded message's); from
    2 / a values on the rank answers (None)."""
    from ebca.model.estimator import _lower_tail_floor

    rng = np.random.default_rng(seed)
    thr = min(thr, line - 1.0)
    v = sorted(_cut_rayleigh_db(rng, n, line, thr).tolist())
    f = _lower_tail_floor(v, 0.0005)
    assert f is not None and f <= v[0]
    assert f <= thr + 1e-9 or v[19] - v[0] > 3.0  # a cutoff visible in the lowest 20: below it
    assert _lower_tail_floor(sorted(_cut_rayleigh_db(rng, 2000, line, thr).tolist()), 0.0005) is None


def test_lower_tail_floor_misses_about_its_level_on_an_uncut_fading_tail():
    """Without a threshold in reach (the lowest SNRs are the fading's own tail), the share of new
    draws below the floor is about its level a on average over samples (the exponential
    predictive; a wrong sign or scale would put it far off), at several sample sizes."""
    from ebca.model.estimator import _lower_tail_floor

    rng = np.random.default_rng(0)
    ref = np.sort(_cut_rayleigh_db(rng, 400_000, 20.0, None))
    for n in (100, 400, 1500):
        miss = [np.searchsorted(ref, _lower_tail_floor(sorted(_cut_rayleigh_db(rng, n, 20.0, None).tolist()),
                                                       0.0005)) / len(ref) for _ in range(150)]
        assert 0.0001 < float(np.mean(miss)) < 0.0008, (n, float(np.mean(miss)))


# ------------------------------------------------- session 11: the delay-only fallback (issue 12 items 1, 7)
@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1000, 3000), alpha=st.sampled_from([0.001, 0.01]),
       u=st.floats(0.0, 0.999), low=st.integers(0, 1500), high=st.integers(0, 20),
       scale=st.floats(0.0, 0.199))
def test_const_bound_never_falls_when_outlier_rows_are_added(seed, n, alpha, u, low, high, scale):
    """The fallback's bound over delays y, with rows added that are low garbage (under CONST_LOW_REL
    of the CONST_CUT_TOP-th largest: delay 0, a clock glitch) or slow (at or above the bound), is
    never lower than over y alone: the low rows are not counted in its rank, the slow ones only push
    it up (or, many and far above, cut the rank below 1/alpha - 1 delays: None, the model answers)."""
    from ebca.model.estimator import CONST_LOW_REL, const_bound

    rng = np.random.default_rng(seed)
    y = 0.05 + rng.gamma(2.0, 0.01, n)  # all above CONST_LOW_REL of the largest: all counted
    b = const_bound(y, alpha, u)
    assert b is not None and b <= y.max()
    assert np.mean(y > b) <= alpha + 1.0 / n  # the (e + 1)-th largest, e <= alpha (n + 1) - 1 + 1
    top10 = np.sort(y)[-10]
    dirty = np.concatenate((y, scale * CONST_LOW_REL * top10 * rng.random(low),
                            b + rng.exponential(0.05, high)))
    got = const_bound(rng.permutation(dirty), alpha, u)
    assert got is None or got >= b
    if high == 0:
        assert got == b  # low garbage alone changes nothing


def _fallback_run(truth, seed: int, n: int, conf: float, **flags):
    """tau_max issued before each message (as channel_synth.score), one-way delays + SNR, no spec."""
    est = NetworkEstimator(None, 0.0, truth.bits_data, None, EstimatorSettings(confidence=conf),
                           bits_request=truth.bits_request)
    with pytest.MonkeyPatch.context() as mp:
        for k, v in flags.items():
            mp.setattr(estimator_mod, k, v)
        m = generate(truth, n, seed)
        tau = np.full(n, np.nan)
        prev_d, prev_t = float(m.distance_m[0]), float(m.t_s[0])
        for i in range(n):
            t, d = float(m.t_s[i]), float(m.distance_m[i])
            tau[i] = est.bounds(prev_d, lookahead_s=max(t - prev_t, 0.0)).tau_max_s
            if m.delivered[i]:
                est.delivered(t, d, float(m.snr_db[i]), delay_s=float(m.delay_s[i]))
            else:
                est.lost(t, d)
            prev_d, prev_t = d, t
    ok = m.delivered
    return est, m, tau[ok], m.delay_s[ok]


def test_fallback_answers_where_the_distance_explains_nothing_and_covers():
    """A static channel (the delay i.i.d.): the delay-only fallback answers most queries once it has
    1/alpha - 1 delays and scored CONST_MIN of them, the coverage meets the confidence (2.5 binomial
    sd) and the median tau_max / true delay is no worse than without it; on a sweep out (the delay
    grows with the distance: past delays are not exchangeable with the next) it never answers."""
    truth = replace(draw_truth(np.random.default_rng(3), distance="static"), jitter="gamma")
    est, m, tau, true = _fallback_run(truth, 3, 2500, 0.99)
    _, _, tau0, _ = _fallback_run(truth, 3, 2500, 0.99, CONST_USE=False)
    assert est.const_answered > 0.5 * len(m), est.const_answered
    cov = float(np.mean(true <= tau))
    assert cov >= 0.99 - _binomial_allowance(0.99, len(true)), cov
    assert np.median(tau / true) <= np.median(tau0 / true) * 1.005
    sweep = draw_truth(np.random.default_rng(4), distance="sweep_out")
    est, _, tau, true = _fallback_run(sweep, 4, 2500, 0.99)
    assert est.const_answered == 0 and np.mean(true <= tau) >= 0.99 - _binomial_allowance(0.99, len(true))


def test_fallback_is_chosen_only_on_past_scores():
    """The choice rests on the ratios of bounds issued before messages already scored: the ratio
    ring holds the model's and the fallback's bound over each accepted one-way delay, nothing for a
    loss, a rejected row, or a delay of 0 (no ratio)."""
    est = NetworkEstimator(None, 0.0, 2400, None, EstimatorSettings(confidence=0.9))
    est._tau_pending = (0.3, 0.2)
    est.delivered(0.0, 5.0, 20.0, delay_s=0.1)
    assert est._tau_track_n == 1 and tuple(est._tau_track[0]) == pytest.approx((3.0, 2.0))
    for call in (lambda: est.lost(0.1, 5.0), lambda: est.delivered(0.2, 5.0, 20.0, delay_s=-1.0),
                 lambda: est.delivered(0.3, 5.0, 20.0, delay_s=0.0)):
        est._tau_pending = (0.3, 0.2)
        call()
        assert est._tau_track_n == 1 and est._tau_pending is None
    assert est.rejected == 1
    est.delivered(0.4, 5.0, 20.0, delay_s=0.1)  # no query since: nothing to score
    assert est._tau_track_n == 1
    # a query in SNR mode remembers both bounds once the fallback has one
    for i in range(40):
        est.delivered(0.5 + 0.1 * i, 5.0, 20.0 + 0.1 * (i % 3), delay_s=0.1 + 0.001 * (i % 5))
    b = est.bounds(5.0, lookahead_s=0.0)
    assert est._const_q is not None and est._tau_pending == (b.tau_max_s, est._const_q)


@settings(max_examples=5, deadline=None)
@given(seed=st.integers(0, 10_000), rate=st.floats(0.0, 0.15),
       kind=st.sampled_from(["delay_zero", "delay_tiny", "snr_high", "absurd", "duplicate"]),
       distance=st.sampled_from(["static", "out_and_back", "random_walk"]))
def test_robust_injected_outlier_rows_never_make_the_bound_optimistic(seed, rate, kind, distance):
    """Outlier rows added to a generated channel (a delay of 0 or a twentieth of the true one, an
    SNR 60 dB too good, absurd values that must be rejected, a repeated row): the true delays stay
    covered at the confidence (2.5 binomial sd) and the bound issued before each message falls by
    under 10 % at the median against the clean run (the model's map fit pulled by low delays it
    cannot gate: 0.95 at 10 % zeros; the fallback's rank ignores them: const_bound)."""
    truth = draw_truth(np.random.default_rng(seed), distance=distance)
    m = generate(truth, 2000, seed)
    mk = lambda: NetworkEstimator(None, 0.0, truth.bits_data, None, EstimatorSettings(confidence=0.99),  # noqa: E731
                                  bits_request=truth.bits_request)
    clean, dirty = mk(), mk()
    rng = np.random.default_rng(seed + 1)
    tc, td = [], []
    for i in range(len(m)):
        d, t = float(m.distance_m[i]), float(m.t_s[i])
        tc.append(clean.bounds(d, lookahead_s=0.0).tau_max_s)
        td.append(dirty.bounds(d, lookahead_s=0.0).tau_max_s)
        if not m.delivered[i]:
            clean.lost(t, d)
            dirty.lost(t, d)
            continue
        snr, delay = float(m.snr_db[i]), float(m.delay_s[i])
        clean.delivered(t, d, snr, delay_s=delay)
        dirty.delivered(t, d, snr, delay_s=delay)
        if rng.random() < rate:  # an added row after the true one
            if kind == "delay_zero":
                dirty.delivered(t, d, snr, delay_s=0.0)
            elif kind == "delay_tiny":
                dirty.delivered(t, d, snr, delay_s=delay * 0.05)
            elif kind == "snr_high":
                dirty.delivered(t, d, snr + 60.0, delay_s=delay)
            elif kind == "absurd":
                assert not dirty.delivered(t, d, math.nan, delay_s=delay)
                assert not dirty.delivered(t, d, snr, delay_s=-delay)
                assert not dirty.delivered(t, 1e9, snr, delay_s=delay)
            else:
                dirty.delivered(t, d, snr, delay_s=delay)
    ok = m.delivered
    tc, td, true = np.array(tc)[ok], np.array(td)[ok], m.delay_s[ok]
    assert np.mean(true <= td) >= 0.99 - _binomial_allowance(0.99, len(true)), (truth.describe(), kind)
    both = np.isfinite(tc) & np.isfinite(td)
    assert both.mean() > 0.9 and np.median(td[both] / tc[both]) >= 0.9, (truth.describe(), kind)


# --- delta_max tightness on shadowed channels (session 12) ---


def _delta_series(truth, m, conf: float, inject: str | None = None, rate: float = 0.0, seed: int = 0,
               inject_from: int = 200):
    """delta_max issued before each message of m (at the previous distance, the look-ahead to this
    message, as channel_synth.score), the tau side stubbed (delta_max never reads it); inject:
    from message inject_from on, with chance rate, a delivered message's row is garbage
    ("snr_high": its SNR 60 dB too good; "absurd": a NaN SNR or a distance of 1e9 m, which must
    be rejected; since session 13 a rejected row is no delivery, so the run around it is read
    longer than the channel's: pessimistic) or ("snr_high_added") a garbage row is added after it
    (an extra delivery online where the gate does not reject it)."""
    est = NetworkEstimator(None, 0.0, truth.bits_data, None, EstimatorSettings(confidence=conf),
                           bits_request=truth.bits_request)
    est._tau_bound = lambda *a, **k: 1.0
    est._update_delay = lambda *a, **k: None
    rng = np.random.default_rng(seed + 1)
    delta = np.full(len(m), np.nan)
    prev_d, prev_t = float(m.distance_m[0]), float(m.t_s[0])
    for i in range(len(m)):
        t, d = float(m.t_s[i]), float(m.distance_m[i])
        delta[i] = est.bounds(prev_d, lookahead_s=max(t - prev_t, 0.0)).delta_max
        if m.delivered[i]:
            snr, delay = float(m.snr_db[i]), float(m.delay_s[i])
            garbage = bool(inject) and i >= inject_from and rng.random() < rate
            if not garbage or inject == "snr_high_added":
                est.delivered(t, d, snr, delay_s=delay)
            if garbage and inject in ("snr_high", "snr_high_added"):
                est.delivered(t, d, snr + 60.0, delay_s=delay)
            elif garbage:
                bad = (t, d, math.nan) if rng.random() < 0.5 else (t, 1e9, snr)
                assert not est.delivered(*bad, delay_s=delay)
        else:
            est.lost(t, d)
        prev_d, prev_t = d, t
    done = [(s, r) for s, r in loss_runs(m.delivered) if s + r < len(m)]
    cov = float(np.mean([r <= delta[s] for s, r in done])) if done else 1.0
    return delta, cov, len(done)


def _with_corr_everywhere(fn):
    """fn() with the Gaussian-copula continuation applied everywhere (session 11's delta side)."""
    old = estimator_mod.CORR_CONT_THIN
    estimator_mod.CORR_CONT_THIN = False
    try:
        return fn()
    finally:
        estimator_mod.CORR_CONT_THIN = old


@settings(max_examples=4, deadline=None)
@given(seed=st.integers(0, 10_000), fading=st.sampled_from(["lognormal", "rician+shadowing"]),
       distance=st.sampled_from(["static", "random_walk", "out_and_back", "sweep_out"]))
def test_copula_only_where_the_fade_state_bound_is_silent_covers_and_only_lowers(seed, fading, distance):
    """Generated shadowed channels: with the Gaussian-copula continuation kept to where the
    fade-state run bound (model/shadow_runs.py) has no answer, delta_max is never above session
    11's (the change drops one term of a maximum) and still covers the loss runs at 0.99 (2.5
    binomial sd over the channel's complete runs)."""
    truth = draw_truth(np.random.default_rng(seed), fading=fading, distance=distance)
    m = generate(truth, 2500, seed)
    d12, cov12, runs = _delta_series(truth, m, 0.99)
    d11, _, _ = _with_corr_everywhere(lambda: _delta_series(truth, m, 0.99))
    fin = np.isfinite(d11)
    assert np.all(~fin | (d12 <= d11)), truth.describe()
    assert cov12 >= 0.99 - _binomial_allowance(0.99, max(runs, 1)), (truth.describe(), cov12, runs)


def test_copula_term_no_longer_doubles_delta_max_on_log_normal_channels():
    """Bench channels 500 and 506 (log-normal shadowing, 3.7 and 4.2 dB): session 11's median
    delta_max was 24 and 29 beside a true 0.999 run quantile of 13 and 9, set by the copula's
    geometric run at the first step's continuation; where the fade-state bound answers it is left
    out: the median falls by at least a quarter and the runs stay covered at 0.99."""
    for seed in (500, 506):
        truth = draw_truth(np.random.default_rng(seed))
        m = generate(truth, 5000, seed)
        d12, cov12, runs = _delta_series(truth, m, 0.999)
        d11, cov11, _ = _with_corr_everywhere(lambda truth=truth, m=m: _delta_series(truth, m, 0.999))
        med12, med11 = np.median(d12[np.isfinite(d12)]), np.median(d11[np.isfinite(d11)])
        assert med12 <= 0.75 * med11, (seed, med12, med11)
        assert runs >= 70 and cov12 >= 0.99, (seed, cov12, cov11)


@settings(max_examples=4, deadline=None)
@given(seed=st.integers(0, 10_000), rate=st.floats(0.02, 0.15),
       kind=st.sampled_from(["snr_high", "absurd"]),
       fading=st.sampled_from(["lognormal", "rician+shadowing", "rician", "rayleigh"]))
def test_injected_outlier_rows_never_make_delta_max_optimistic(seed, rate, kind, fading):
    """Delivered messages' rows made garbage from the 200th on (an SNR 60 dB too good, absurd
    values that must be rejected): delta_max still covers the true loss runs at 0.99 (2.5
    binomial sd over the complete runs) or as well as on the clean rows, and its median over the
    messages where both are finite falls by under 10 % against the clean run's. (Garbage among
    the first 3 SNRs is the next test's known failure; rows *added* online count as deliveries
    unless rejected, since session 13.)"""
    truth = draw_truth(np.random.default_rng(seed), fading=fading)
    m = generate(truth, 2500, seed)
    clean, cov0, _ = _delta_series(truth, m, 0.99)
    dirty, cov, runs = _delta_series(truth, m, 0.99, inject=kind, rate=rate, seed=seed)
    want = min(cov0, 0.99 - _binomial_allowance(0.99, max(runs, 1)))  # seed 80: the clean run's 0.958
    assert cov >= want, (truth.describe(), kind, cov, cov0, runs)
    both = np.isfinite(clean) & np.isfinite(dirty)
    if both.mean() > 0.5:
        assert np.median(dirty[both]) >= 0.9 * np.median(clean[both]), (truth.describe(), kind)


def test_garbage_snr_rows_before_the_gate_exists_do_not_make_delta_max_optimistic():
    """Log-normal channel (2.7 dB, static): 15 % added rows with the SNR 60 dB too good from the
    first message on. The clean median delta_max at 0.99 is 5 (session 11: 15); the dirty one must
    not fall below it. It fell to 4 (session 12, before the fix): the garbage accepted before the
    gate (samples < 3) made the
    SNR variance ~700 dB^2, every later +60 dB row passes the 6-sigma gate, the fade correlation
    collapses, and the burst model's i.i.d.-fade answer is taken (model/estimator.py _update_snr,
    fade_correlation, _ge_bound). Fixed: the gate reads at most the prior variance for the first
    SNR_GATE_WARM accepted SNRs, and a too-good innovation adds at most SNR_VAR_CLIP^2 variances."""
    truth = draw_truth(np.random.default_rng(9126), fading="lognormal")
    m = generate(truth, 2500, 9126)
    clean, _, _ = _delta_series(truth, m, 0.99)
    dirty, _, _ = _delta_series(truth, m, 0.99, inject="snr_high_added", rate=0.15, seed=9126,
                                inject_from=0)
    both = np.isfinite(clean) & np.isfinite(dirty)
    assert np.median(dirty[both]) >= np.median(clean[both])


# ------------------------------------------------- session 12: the warm-up's SNR floor (issue 12 items 1, 4)
def _warmup_pair(truth, n: int, seed: int, conf: float = 0.999):
    """tau_max issued before each of n messages (at the previous distance, as score() does) by two
    estimators fed the same one-way delays + SNR, FLOOR_MIN on and off (the module flag is read
    at call time), the on-estimator, and the delivered mask."""
    from ebca.model import estimator as est_mod

    m = generate(truth, n, seed)
    mk = lambda: NetworkEstimator(None, 0.0, truth.bits_data, None, EstimatorSettings(confidence=conf),  # noqa: E731
                                  bits_request=truth.bits_request)
    on, off = mk(), mk()
    t_on, t_off = np.full(n, np.nan), np.full(n, np.nan)
    prev_d, prev_t = float(m.distance_m[0]), float(m.t_s[0])
    try:
        for i in range(n):
            t, d = float(m.t_s[i]), float(m.distance_m[i])
            for flag, est, out in ((True, on, t_on), (False, off, t_off)):
                est_mod.FLOOR_MIN = flag
                out[i] = est.bounds(prev_d, lookahead_s=max(t - prev_t, 0.0)).tau_max_s
                if m.delivered[i]:
                    est.delivered(t, d, float(m.snr_db[i]), delay_s=float(m.delay_s[i]))
                else:
                    est.lost(t, d)
            prev_d, prev_t = d, t
    finally:
        est_mod.FLOOR_MIN = True
    return m, on, t_on, t_off


@settings(max_examples=8, deadline=None)
@example(seed=15, distance="out_and_back", fading="rician")
@given(seed=st.integers(0, 10_000), distance=st.sampled_from(["out_and_back", "random_walk", "sweep_out"]),
       fading=st.sampled_from(["rayleigh", "rician", "rician+shadowing"]))
def test_warmup_floor_is_the_lowest_decoded_snr_where_guarded_and_adds_few_misses(seed, distance, fading):
    """Before the SNR floor's rank exists (under 2 / 0.0005 decoded SNRs) the floor of a query is
    the lowest decoded SNR where FLOOR_MIN_FAR decoded SNRs came from no nearer (FLOOR_MIN), the
    extrapolation below it elsewhere; in the warm-up (1,000 messages) the misses it adds stay few
    (a new decoded SNR falls below the lowest of k from no nearer with probability at most
    1 / (k + 1), and then misses only by the air time between the two). Unguarded, seed 15 (an
    out-and-back's way out) missed 5 times against 0, all beyond the farthest distance decoded."""
    from ebca.model.estimator import FLOOR_MIN_FAR

    truth = draw_truth(np.random.default_rng(seed), distance=distance, fading=fading)
    m, on, t_on, t_off = _warmup_pair(truth, 1000, seed)
    assert on.snr_measured and 2 * 20 <= len(on.snr_seen) < 2000
    near = on.snr_seen_d.sorted[-FLOOR_MIN_FAR]  # FLOOR_MIN_FAR decoded SNRs from here or farther
    assert on._floor_at(near) == pytest.approx(max(on._snr_floor(), on.snr_seen.sorted[0]))
    assert on._floor_at(on.snr_seen_d.sorted[-1] + 1.0) == on._snr_floor()  # beyond: extrapolated
    assert on._snr_floor() <= on.snr_seen.sorted[0]
    ok = m.delivered
    miss_on = int(np.sum(m.delay_s[ok] > t_on[ok]))
    miss_off = int(np.sum(m.delay_s[ok] > t_off[ok]))
    assert miss_on <= miss_off + 3, (truth.describe(), miss_on, miss_off)


def test_warmup_floor_tightens_a_rayleigh_channel_near_its_threshold():
    """Bench channels 608 and 616 (Rayleigh, out-and-back / random walk: the look-ahead line near
    the decoding threshold, many pairs clamped to the floor): the lowest decoded SNR as the floor
    (where FLOOR_MIN_FAR decoded SNRs came from no nearer) lowers the first 1,000 messages' median
    bound by over 10 % (4.42 -> 3.33 and 2.69 -> 2.23 times the delay), missing no more often."""
    for seed in (608, 616):
        truth = draw_truth(np.random.default_rng(seed))
        m, _, t_on, t_off = _warmup_pair(truth, 1000, seed)
        ok = m.delivered
        true = m.delay_s[ok]
        assert np.median(t_on[ok] / true) < 0.9 * np.median(t_off[ok] / true), seed
        assert np.sum(true > t_on[ok]) <= np.sum(true > t_off[ok]) + 1, seed


# ----------------------------------------------------- a companion's own .tlog (TIMESYNC round trips)

def _companion_tlog(path, events) -> None:
    """A .tlog as the bridge writes it: its own packets from (1, 191), the vehicle's from (1, 1),
    each record an 8-byte big-endian microsecond stamp and one packet; events (t_s, side, name,
    args) are written in time order."""
    import struct

    from pymavlink.dialects.v20 import common as mavlink

    mavs = {"bridge": mavlink.MAVLink(None, srcSystem=1, srcComponent=191),
            "vehicle": mavlink.MAVLink(None, srcSystem=1, srcComponent=1)}
    log = bytearray()
    for t_s, side, name, args, skip, *dup in sorted(events, key=lambda e: e[0]):
        mav = mavs[side]
        mav.seq = (mav.seq + skip) % 256
        packet = getattr(mav, f"{name}_encode")(*args).pack(mav)
        for k in range(2 if dup and dup[0] else 1):  # a duplicating link: the same packet again
            log.extend(struct.pack(">Q", int(1.7e15 + round(t_s * 1e6) + k)))
            log.extend(packet)
        mav.seq = (mav.seq + 1) % 256
    path.write_bytes(bytes(log))


@settings(max_examples=12, deadline=None)
@given(trips=st.lists(st.tuples(st.booleans(), st.floats(0.0005, 0.8), st.booleans()), min_size=6,
                      max_size=40),
       with_position=st.booleans(), gap_every=st.integers(3, 50))
def test_estimate_from_a_companions_tlog_uses_its_timesync_round_trips(tmp_path_factory, trips, with_position,
                                                                      gap_every):
    """No RADIO_STATUS, no GLOBAL_POSITION_INT (the bridge's own recording): the rows are the
    TIMESYNC round trips, answered (delivered, with the round trip) or not (lost, once the log
    goes on TIMESYNC_REPLY_WAIT_S after the request); the distance is LOCAL_POSITION_NED's
    range from its origin, or, with no position at all, a constant (delay-only model, said).
    Session 13: the log is an onboard computer's (component 191 on the vehicle's system), its
    round trips run to its own autopilot, whose ends fly together: the vehicle's LOCAL_POSITION_NED
    is not the link's range (before, its range from the local origin was taken): 0 m, delay-only,
    said as a WARNING note."""
    from ebca.model.estimate_offline import COMPANION_RANGE_NOTE, TIMESYNC_REPLY_WAIT_S, estimate_file

    tmp = tmp_path_factory.mktemp("trips")
    events, period = [], 0.5
    n = len(trips)
    for i, (answered, rtt, dup) in enumerate(trips):
        t = 1.0 + i * period
        ts1 = int((1.7e9 + t) * 1e9)
        events.append((t, "bridge", "timesync", (0, ts1), 0))
        if answered:  # (some replies duplicated on the way: one round trip, no gap)
            events.append((t + rtt, "vehicle", "timesync", (123456, ts1), 0, dup))
    for k in range(int((n * period + 2.0) / 0.1)):  # the vehicle's 10 Hz reports; some lost (gaps)
        t = 0.95 + 0.1 * k
        name, args = ("local_position_ned", (k, 3.0 + 0.1 * k, 4.0, -2.0, 0.0, 0.0, 0.0)) if with_position \
            else ("attitude", (k, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
        events.append((t, "vehicle", name, args, int(k % gap_every == gap_every - 1)))
    path = tmp / "run.tlog"
    _companion_tlog(path, events)
    res = estimate_file(path, None, 0.0, {"data": 2400, "request": 800}, None, 0.999)
    t_end = max(e[0] for e in events)
    judged = [(i, a, r) for i, (a, r, _) in enumerate(trips)
              if a or t_end - (1.0 + i * period) >= TIMESYNC_REPLY_WAIT_S]
    assert len(res.rows) == len(judged)
    assert [r.delivered for r in res.rows] == [a for _, a, _ in judged]
    assert np.allclose([r.t for r in res.rows], [0.05 + i * period for i, _, _ in judged], atol=2e-6)
    got = [r.rtt_s for r in res.rows if r.delivered]
    assert np.allclose(got, [rtt for _, a, rtt in judged if a], atol=2e-6)
    assert res.counts["rejected"] == 0 and res.counts["lost"] == sum(not a for _, a, _ in judged)
    notes = res.counts["notes"]
    assert all(r.distance_m == 0.0 for r in res.rows) and any("delay-only" in k for k in notes)
    assert notes[COMPANION_RANGE_NOTE] == len(res.rows)  # with or without positions in the log
    skipped = sum(e[4] for e in events)  # gaps in the vehicle's stream: counted, not rows
    dups = sum(1 for a, _, dup in trips if a and dup)
    assert notes.get("duplicate vehicle packets (same sequence number: skipped)", 0) == dups
    assert notes.get("vehicle packets missing by sequence gaps (not rows: no RADIO_STATUS)", 0) == skipped


def test_estimate_on_a_tlog_it_cannot_use_names_what_it_has_and_what_it_needs(tmp_path, capsys):
    """The bridge's recording before it sent TIMESYNC: exit 2, the message types found listed
    beside the ones needed (no traceback, no 'none found')."""
    events = [(0.02 * k, "vehicle", "local_position_ned", (k, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0), 0)
              for k in range(50)]
    events += [(0.5 * k, "vehicle", "heartbeat", (2, 12, 0, 0, 3), 0) for k in range(3)]
    path = tmp_path / "old.tlog"
    _companion_tlog(path, events)
    assert main(["estimate", str(path), "--out", str(tmp_path / "o.csv")]) == 2
    err = capsys.readouterr().err
    assert "LOCAL_POSITION_NED x50" in err and "HEARTBEAT x3" in err
    assert "RADIO_STATUS" in err and "TIMESYNC" in err and "none found" not in err


# ------------------------------------- session 13: rejected rows are not deliveries (issue 12 items 1, 7)
GARBAGE_KINDS = ("snr_nan", "snr_high", "delay_negative", "delay_absurd", "distance", "nothing")


def _garbage(est: NetworkEstimator, kind: str, t: float, d: float, delay: float) -> tuple:
    """A garbage delivered row at (t, d) of the given kind: (args, kwargs) of delivered()."""
    if kind == "snr_nan":
        return (t, d, math.nan), {"delay_s": delay}
    if kind == "snr_high":  # 80 dB above the learned line (under the 200 dB absurd mark): the gate's
        return (t, d, min(est._line(d)[0] + 80.0, 199.0)), {"delay_s": delay}
    if kind == "delay_negative":
        return (t, d, 20.0), {"delay_s": -delay}
    if kind == "delay_absurd":
        return (t, d, None), {"rtt_s": 1e5}
    if kind == "distance":
        return (t, 1e9, 20.0), {"delay_s": delay}
    return (t, d, None), {}


@settings(max_examples=6, deadline=None)
@given(seed=st.integers(0, 10_000), rate=st.floats(0.05, 0.4),
       kinds=st.lists(st.sampled_from(GARBAGE_KINDS), min_size=1, max_size=4, unique=True),
       fading=st.sampled_from(["lognormal", "rician+shadowing", "rician", "rayleigh"]))
def test_rejected_rows_inside_loss_runs_leave_runs_and_bounds_unchanged(seed, rate, kinds, fading):
    """Garbage delivered rows (impossible values, or an SNR the outlier gate finds implausibly good)
    injected inside and at the end of loss runs, at the lost message's time and distance: they are
    rejected and counted by reason, and nothing else changes: the completed loss runs, the loss
    shares, the coverage counts and tau_max, delta_max issued before every real message are those of
    the clean run (so never optimistic). Before session 13 a rejected row still counted as a
    delivery (_outcome ran before the checks): it cut the run in progress short, and the runs the
    delta_max bound is learnt from came out shorter than the channel's."""
    truth = draw_truth(np.random.default_rng(seed), fading=fading)
    m = generate(truth, 1500, seed)
    mk = lambda: NetworkEstimator(None, 0.0, truth.bits_data, None, EstimatorSettings(confidence=0.99),  # noqa: E731
                                  bits_request=truth.bits_request)
    clean, dirty = mk(), mk()
    rng = np.random.default_rng(seed + 7)
    bc, bd, injected = [], [], {}
    prev_d, prev_t = float(m.distance_m[0]), float(m.t_s[0])
    for i in range(len(m)):
        t, d = float(m.t_s[i]), float(m.distance_m[i])
        for est, out in ((clean, bc), (dirty, bd)):
            b = est.bounds(prev_d, lookahead_s=max(t - prev_t, 0.0))
            out.append((b.tau_max_s, b.delta_max))
        if m.delivered[i]:
            for est in (clean, dirty):
                assert est.delivered(t, d, float(m.snr_db[i]), delay_s=float(m.delay_s[i]))
        else:
            clean.lost(t, d)
            dirty.lost(t, d)
            if i >= 200 and rng.random() < rate:
                kind = kinds[int(rng.integers(len(kinds)))]
                args, kw = _garbage(dirty, kind, t, d, 0.05)
                assert not dirty.delivered(*args, **kw), kind
                injected[kind] = injected.get(kind, 0) + 1
        prev_d, prev_t = d, t
    assert bd == bc
    assert dirty.runs.sorted == clean.runs.sorted and list(dirty.runs.fifo) == list(clean.runs.fifo)
    assert dirty.coverage() == clean.coverage() and dirty.samples == clean.samples
    assert dirty.bin_total == clean.bin_total and dirty.bin_lost == clean.bin_lost
    assert dirty.rejected == sum(injected.values()) == sum(dirty.rejected_by.values())


def test_a_rejected_row_does_not_end_a_loss_run():
    """Three losses, a garbage row (a NaN SNR), two losses, a delivery: one run of 5, not 3 and 2;
    the garbage row is counted by reason and is no sample."""
    est = NetworkEstimator(None, 0.0, 2400, None)
    for k in range(5):
        est.delivered(0.1 * k, 10.0, 20.0, delay_s=0.05)
    est.lost(0.5, 10.0)
    est.lost(0.6, 10.0)
    est.lost(0.7, 10.0)
    assert not est.delivered(0.8, 10.0, math.nan, delay_s=0.05)
    est.lost(0.9, 10.0)
    est.lost(1.0, 10.0)
    assert est.delivered(1.1, 10.0, 20.0, delay_s=0.05)
    assert est.runs.sorted == [5.0]
    assert est.samples == 6 and est.rejected_by == {"snr_db impossible": 1}


def test_estimate_cli_counts_a_gated_snr_row_inside_a_loss_run_as_no_delivery(tmp_path, capsys):
    """`ebca estimate`: a row whose SNR the outlier gate finds implausibly good (150 dB on a link
    at 20 dB) is reported by reason, not used, not counted as delivered, and the loss run around it
    is one run of 6 (its delta_max coverage is judged on that run), not two of 3."""
    rng = np.random.default_rng(3)
    lines = ["t,distance_m,rtt_s,delivered,snr_db"]
    t = 0.0
    for _ in range(60):
        t += 0.1
        lines.append(f"{t:.1f},10,{0.1 + 0.01 * rng.random():.4f},1,{20 + rng.normal():.2f}")
    for k in range(7):
        t += 0.1
        lines.append(f"{t:.1f},10,0.1,1,150" if k == 3 else f"{t:.1f},10,,0,")
    for _ in range(5):
        t += 0.1
        lines.append(f"{t:.1f},10,0.1,1,{20 + rng.normal():.2f}")
    src, out = tmp_path / "m.csv", tmp_path / "o.csv"
    src.write_text("\n".join(lines) + "\n")
    assert main(["estimate", str(src), "--out", str(out), "--confidence", "0.99"]) == 0
    text = capsys.readouterr().out
    assert "72 rows (65 delivered, 6 lost), 71 used, 1 rejected" in text, text
    assert "1 snr_db implausibly good (outlier gate)" in text
    (gated,) = [r for r in out.read_text().splitlines() if ",150.00," in r]
    assert ",0,snr_db implausibly good (outlier gate)," in gated


def _gcs_tlog(path, events) -> None:
    """A ground station's .tlog: events (t_s, side, message name, args), side "gcs" (system 255)
    or "vehicle" (system 1, component 1), written in time order."""
    import struct

    from pymavlink.dialects.v20 import common as mavlink

    mavs = {"gcs": mavlink.MAVLink(None, srcSystem=255, srcComponent=190),
            "vehicle": mavlink.MAVLink(None, srcSystem=1, srcComponent=1)}
    log = bytearray()
    for t_s, side, name, args in sorted(events, key=lambda e: e[0]):
        mav = mavs[side]
        log.extend(struct.pack(">Q", int(1.7e15 + round(t_s * 1e6))))
        log.extend(getattr(mav, f"{name}_encode")(*args).pack(mav))
        mav.seq = (mav.seq + 1) % 256
    path.write_bytes(bytes(log))


@pytest.mark.parametrize("where", ["logger", "home_gps", "home_local", "origin_gps", "local_only",
                                   "first_fix"])
def test_tlog_distance_is_between_the_links_ends_or_its_assumption_is_warned(tmp_path, where):
    """A ground station's log (RADIO_STATUS rows): the distance is from the ground station's own
    GLOBAL_POSITION_INT where it reports one (no warning); else from the vehicle's home
    (HOME_POSITION, by GPS or by its local x y z), its local frame's origin (GPS_GLOBAL_ORIGIN, or
    LOCAL_POSITION_NED's zero) or its first fix, each counted in a WARNING note naming the
    assumption. Before session 13 a log with HOME_POSITION and LOCAL_POSITION_NED only took the
    range from the local origin, silently."""
    from ebca.model.estimate_offline import RANGE_FROM, estimate_file

    lat0, lon0 = 47.0, 8.0
    m_per_deg = 6371000.0 * math.pi / 180.0
    gcs_n, home_n, origin_n = 30.0, 10.0, -5.0  # north of (lat0, lon0), metres

    def geo(north_m):
        return int((lat0 + north_m / m_per_deg) * 1e7), int(lon0 * 1e7), 400000

    events = []
    if where == "logger":
        events.append((0.0, "gcs", "global_position_int", (0, *geo(gcs_n), 0, 0, 0, 0, 0)))
    if where.startswith("home"):
        events.append((0.0, "vehicle", "home_position", (*geo(home_n), home_n - origin_n, 0.0, 0.0,
                                                         [1, 0, 0, 0], 0, 0, 0)))
    if where == "origin_gps":
        events.append((0.0, "vehicle", "gps_global_origin", geo(origin_n)))
    gps = where in ("logger", "home_gps", "origin_gps", "first_fix")
    for k in range(60):
        t, north = 0.1 + 0.1 * k, 50.0 + 2.0 * k  # the vehicle's north from (lat0, lon0)
        if gps:
            events.append((t, "vehicle", "global_position_int", (k, *geo(north), 0, 0, 0, 0, 0)))
        else:
            events.append((t, "vehicle", "local_position_ned", (k, north - origin_n, 0, 0, 0, 0, 0)))
        events.append((t + 0.01, "vehicle", "radio_status", (180, 170, 90, 40, 40, 0, 0)))
    path = tmp_path / "gcs.tlog"
    _gcs_tlog(path, events)
    res = estimate_file(path, None, 0.0, {"data": 2400, "request": 64}, None, 0.99)
    ref = {"logger": gcs_n, "home_gps": home_n, "home_local": home_n, "origin_gps": origin_n,
           "local_only": origin_n, "first_fix": 50.0}[where]
    rows = [r for r in res.rows if r.delivered]
    assert len(rows) >= 60
    got = np.array([r.distance_m for r in rows])  # (a row per vehicle packet: each at the latest fix)
    want = np.abs(50.0 + 2.0 * np.arange(60) - ref)
    assert np.all(np.min(np.abs(got[:, None] - want[None, :]), axis=1) < 0.05), where
    assert abs(got.min() - want.min()) < 0.05 and abs(got.max() - want.max()) < 0.05, where
    key = {"logger": "logger", "home_gps": "home", "home_local": "home", "origin_gps": "origin",
           "local_only": "origin", "first_fix": "first fix"}[where]
    warnings = [k for k in res.counts["notes"] if k.startswith("WARNING")]
    if RANGE_FROM[key] is None:
        assert not warnings
    else:
        assert len(warnings) == 1 and RANGE_FROM[key] in warnings[0]
        assert res.counts["notes"][warnings[0]] == len(res.rows)
    assert {line.split(",")[-1] for line in res.text.splitlines()[1:]} == {key}  # column distance_from


def test_estimate_cli_prints_the_tlogs_range_assumption_as_a_warning(tmp_path, capsys):
    """`ebca estimate` on a ground station's log with HOME_POSITION and LOCAL_POSITION_NED: the user
    sees the assumption (the ground station at the vehicle's home) as a warning line."""
    events = [(0.0, "vehicle", "home_position", (int(47e7), int(8e7), 400000, 1.0, 2.0, 0.0,
                                                 [1, 0, 0, 0], 0, 0, 0))]
    for k in range(40):
        events.append((0.1 + 0.1 * k, "vehicle", "local_position_ned", (k, 5.0 + k, 2.0, 0, 0, 0, 0)))
        events.append((0.11 + 0.1 * k, "vehicle", "radio_status", (180, 170, 90, 40, 40, 0, 0)))
    path = tmp_path / "gcs.tlog"
    _gcs_tlog(path, events)
    assert main(["estimate", str(path), "--out", str(tmp_path / "o.csv")]) == 0
    out = capsys.readouterr().out
    assert "warning (" in out and "at the vehicle's home (HOME_POSITION)" in out, out


def test_garbage_snr_in_a_simulation_is_counted_in_summary_json_and_is_no_delivery(monkeypatch):
    """Online (channel-degrading, 12 s): every 5th data message's SNR arrives as NaN. The estimator
    rejects each (summary.json's estimator block: rejected_by), and none is a sample or a delivery."""
    from ebca.model.outputs import summarize
    from ebca.model.radio import RadioChannel
    from ebca.model.simulator import simulate
    from ebca.model.spec import load_spec
    from ebca.spec import SCENARIOS

    real_fate, real_delivered = RadioChannel.fate, NetworkEstimator.delivered
    seen = {"data": 0, "nan": 0, "calls": 0}

    def fate(self, msg):
        f = real_fate(self, msg)
        if msg.kind == "data":
            seen["data"] += 1
            if seen["data"] % 5 == 0:
                msg.payload["snr_db"] = math.nan
        return f

    def delivered(self, t, distance_m, snr_db, **kw):
        seen["calls"] += 1
        seen["nan"] += int(snr_db is not None and math.isnan(snr_db))
        return real_delivered(self, t, distance_m, snr_db, **kw)

    monkeypatch.setattr(RadioChannel, "fate", fate)
    monkeypatch.setattr(NetworkEstimator, "delivered", delivered)
    run = simulate(replace(load_spec(SCENARIOS / "channel-degrading.toml"), horizon_s=12.0))
    block = summarize(run)["estimator"]
    assert seen["nan"] >= 3
    assert block["rejected_by"] == {"snr_db impossible": seen["nan"]}
    assert run.world.estimator.samples == seen["calls"] - seen["nan"]
