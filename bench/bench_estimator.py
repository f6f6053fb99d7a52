"""Benchmark: the network estimator scored against synthetic channels with known truth.

Per channel (drawn at random by model/channel_synth.py; the estimator sees only the
measurement columns, no radio spec): coverage of tau_max (each bound issued before its
message), tightness = median tau_max / true delay beside the best constant bound in
hindsight at the same coverage, the share of messages with tau_max = inf (outage
predicted), coverage of delta_max over the loss runs, median delta_max beside the truth's
run-length quantile; then the cost per update and per bound query. Prints figures only.

    python bench/bench_estimator.py [CHANNELS] [MESSAGES] [delay|rtt|nosnr] [FIRST_SEED] [nostep]
    python bench/bench_estimator.py cost    (the cost per update and per query only, in us)
    python bench/bench_estimator.py delta [CHANNELS] [MESSAGES] [delay|rtt|nosnr] [FIRST_SEED ...]
    python bench/bench_estimator.py tau [CHANNELS] [MESSAGES] [FIRST_SEED ...]
    python bench/bench_estimator.py phase [CHANNELS] [MESSAGES] [FIRST_SEED ...]
    python bench/bench_estimator.py decompose [SEED ...]
    python bench/bench_estimator.py calib [mix|sweep] [CHANNELS] [MESSAGES] [FIRST_SEED] [compare]

The calib mode scores tau and delta coverage at confidences 0.9, 0.95, 0.99 and 0.999 on each
channel (mix: the bench's random channels; sweep: Rayleigh sweeps out with bursts), with compare
before (the SNR floor at the confidence's own alpha) and after (at min(alpha, 0.001)).

The decompose mode replaces one part of the estimator at a time by the generator's truth (the
SNR floor, the line, its margin only, the delay map, the look-ahead distance, all of them) and
prints the median tau_max / true delay of each beside the oracle's, overall and by phase.

The phase mode prints, per moving channel where tau_max loses to the hindsight constant (or is
over 1.6), its median ratio in the warm-up (before 999 deliveries) and after, beside the
constant's, and whether the warm-up or the steady state explains the loss.

The tau mode scores tau_max only (one-way delays + SNR), before (TAU_FLAGS off: session 11's code)
and after (session 12: the SNR floor before its rank exists is the lowest decoded SNR where 40
decoded SNRs came from no nearer, FLOOR_MIN) in one run, on every seed range given, the oracle beside.

The delta mode scores delta_max only (the tau side stubbed out: delta_max does not depend on
it), on every seed range given, under each configuration of DELTA_CONFIGS in one run (s11: session
11's delta side; s12: the Gaussian-copula continuation only where the fade-state run bound has no
answer), and then the delta side's cost per update and per query; hid = the share of the last
configuration's queries the hidden-leg bound raised. After the ranges, a table per channel kind
(shadowed or not x distance profile) per configuration: min delta coverage, median of (median
delta_max - true q), the counts within 2, too high, too low, and why each channel off by more
than 2 is off (delta_why: the pooled true q set by outage runs, few runs, the exact conditional
quantile met, or loose). Session 13: beside that POOLED true q (the old target) each channel gets
its CONDITIONAL truth (cond_truth: per message, the 0.999 quantile of a run starting there given
the distance and the data leg's shadowing state, from the generator's law:
channel_synth.conditional_run_quantiles), "ct q" its median and "d-ct" the paired median
delta_max - truth; the kind table counts within 2 against both (EBCA_DELTA_CONFIGS=s13 runs one
column, EBCA_DELTA_NOCOST=1 skips the cost lines). The delta-calib mode scores delta coverage
only (tau stubbed) at every confidence of CALIB_CONFIDENCES:

    python bench/bench_estimator.py delta-calib [mix|sweep] [CHANNELS] [MESSAGES] [FIRST_SEED] [compare]

(compare: the table first under the first configuration of DELTA_CONFIGS, session 11's, then shipped.)

With one-way delays + SNR ("delay") a second table runs the first 8 channels again with a
stepped-rate radio (the parametric map misfits it): parametric map alone beside parametric +
isotonic (model/delay_map.py), and the share of queries the isotonic answered ("nostep": skip).

orac = median q/true delay, q the truth's own conditional delay quantile at the confidence
given the mean SNR (channel_synth.oracle_tau): what a calibrated bound of the paper's form
can reach at best (exponential jitter alone can put it above 1.6). true q = the run-length
quantile over all complete runs of 4 fresh draws of the same run; cond q = the median over
messages of that quantile among runs starting within 2 dB of the message's mean SNR (what
delta_max(t), conditional on the distance, aims at).

ex q = the exact conditional truth (exact_run_quantiles, channels without shadowing only):
per message, the 0.999 quantile of a run starting there given the distance profile, by a
forward recursion over the Gilbert-Elliott states with the fading's own loss chance; its
median over the messages where it and delta_max are finite, d@ex the median delta_max at
the same messages, d-ex the median over them of delta_max - ex q (paired: on a channel that
dwells at two distances the two medians can fall in different modes), infok the share of
the messages whose exact run has no finite quantile
(an outage: it ends when the distance comes back) where delta_max was inf too; d inf the
share of all messages with delta_max = inf (an outage predicted, or a run starting there
expected to run into one: no finite loss count); ge the share of the delta_max queries the
fitted burst model answered (model/burst_model.py; the rest: the model-free run bound, where
the chain misfits, is not fitted yet, or the answer is inf). true q and
cond q are sample maxima in effect (0.999 of a few hundred runs is the largest), biased low
and noisy; cond q also pools runs going into an outage with runs coming out of it.

Shadowed channels get a second tau table: orac|s = median q/true delay, q the truth's own
quantile given the mean SNR and the previous message's exact shadowing state (shadow_oracle:
the limit of any bound conditioned on the past; on unshadowed channels the fades and jitter
are i.i.d. and orac is that limit already), and the fade predictor the estimator ended with.

span = q90/q10 of the channel's noiseless delay over the run (how much the distance
moves the delay); a channel with span near 1 has an almost constant delay, where no
estimator can beat the hindsight constant by much.
"""

from __future__ import annotations

import math
import os
import sys
import time
from dataclasses import replace

import numpy as np
from ebca.model.channel_synth import (
    _distance,
    conditional_run_quantiles,
    draw_truth,
    generate,
    loss_runs,
    oracle_tau,
    score,
    true_run_conditional,
    true_run_quantile,
    true_runs,
)
from ebca.model.estimator import EstimatorSettings, NetworkEstimator

CONFIDENCE = 0.999
EXACT_EVERY = 5  # the exact conditional run quantile is computed at every this many messages
EXACT_STEPS = 4000  # ... following a run at most this many messages (longer: "until the outage ends")


def exact_run_quantiles(truth, m, confidence: float) -> np.ndarray | None:
    """Per message i (every EXACT_EVERY-th), the exact (1 - alpha) quantile of the length of a
    loss run that starts at i, given the distance profile (channel_synth.conditional_run_quantiles,
    exact on channels without shadowing: a forward recursion over the Gilbert-Elliott states with
    the fading's own loss chance, both legs). None for shadowed channels (there the conditional
    truth also conditions on the shadowing state: cond_truth). inf: still open with probability
    > alpha after EXACT_STEPS messages (an outage); nan where the data end first."""
    if truth.shadow_sd_db > 0:
        return None
    return conditional_run_quantiles(truth, m, confidence, every=EXACT_EVERY, max_steps=EXACT_STEPS)


TRUTH_EVERY_SHADOW = 25  # the shadowed channels' conditional truth at every this many messages (grid)


def cond_truth(truth, m, confidence: float = CONFIDENCE) -> np.ndarray:
    """The run-length truth delta_max(t) claims, per message: the (1 - alpha) quantile of a run
    starting there given the distance profile and (shadowed channels) the data leg's shadowing
    state before it (channel_synth.conditional_run_quantiles, given="shadow"); exact on
    unshadowed channels (every EXACT_EVERY-th message), a grid recursion on shadowed ones (every
    TRUTH_EVERY_SHADOW-th); inf beyond RUN_TRUTH_MAX_STEPS (an outage), nan elsewhere."""
    if truth.shadow_sd_db <= 0:
        return conditional_run_quantiles(truth, m, confidence, every=EXACT_EVERY, max_steps=EXACT_STEPS)
    return conditional_run_quantiles(truth, m, confidence, every=TRUTH_EVERY_SHADOW)


def truth_columns(q: np.ndarray, deltas) -> tuple[float, float, float, float]:
    """(median truth q over the messages where it and delta_max are finite, median delta_max
    there, the share of the messages whose truth has no finite quantile where delta_max was inf
    too, the median paired difference delta_max - q there)."""
    d = np.asarray(deltas[:len(q)], dtype=float)
    at = np.isfinite(q)
    fin = at & np.isfinite(d)
    inf_q = ~np.isnan(q) & ~at
    said = float(np.mean(~np.isfinite(d[inf_q]))) if inf_q.any() else math.nan
    if not fin.any():
        return math.nan, math.nan, said, math.nan
    return float(np.median(q[fin])), float(np.median(d[fin])), said, float(np.median(d[fin] - q[fin]))


class _Recording(NetworkEstimator):
    """The estimator, remembering every delta_max it issued (score() queries once per message)."""

    def __init__(self, *a, **k) -> None:
        super().__init__(*a, **k)
        self.deltas: list[float] = []

    def bounds(self, *a, **k):
        b = super().bounds(*a, **k)
        self.deltas.append(b.delta_max)
        return b


def _estimator(truth) -> NetworkEstimator:
    return _Recording(None, 0.0, truth.bits_data, None, EstimatorSettings(confidence=CONFIDENCE),
                      bits_request=truth.bits_request)


def _exact_columns(truth, m, est) -> tuple[float, float, float, float] | None:
    """(median exact q over the messages where it and delta_max are finite, median delta_max
    there, the share of the messages whose exact run has no finite quantile where delta_max
    was inf too, the median paired difference delta_max - exact q); None on shadowed channels."""
    q = exact_run_quantiles(truth, m, CONFIDENCE)
    if q is None:
        return None
    return truth_columns(q, est.deltas[:len(m)])


def table(channels: int, n: int, use: str, first_seed: int = 0) -> list:
    print(f"confidence {CONFIDENCE}, {n} messages per channel, measurements: {use}, seeds {first_seed}.."
          f"{first_seed + channels - 1}")
    print(f"{'seed':>4} {'tau cov':>7} {'tight':>5} {'const':>5} {'orac':>5} {'inf':>5} "
          f"{'d cov':>6} {'d med':>5} {'true q':>6} {'cond q':>6} {'ex q':>5} {'d@ex':>5} {'d-ex':>5} "
          f"{'infok':>5} {'d inf':>5} {'ge':>4} "
          f"{'runs':>5} {'span':>5}  channel")
    rows, exact = [], []
    est_by_seed: dict = {}
    for seed in range(first_seed, first_seed + channels):
        truth = draw_truth(np.random.default_rng(seed))
        m = generate(truth, n, seed)
        est = _estimator(truth)
        s = score(truth, m, est, use=use, confidence=CONFIDENCE, seed=seed)
        rows.append((truth, s))
        est_by_seed[seed] = (m, est)
        ex = _exact_columns(truth, m, est)
        exact.append(ex)
        exs = ("    -     -     -     -" if ex is None
               else f"{ex[0]:5.0f} {ex[1]:5.0f} {ex[3]:5.0f} {ex[2]:5.2f}")
        exs += f" {np.mean(~np.isfinite(np.asarray(est.deltas, dtype=float))):5.2f}"
        exs += f" {est.ge_answered / max(len(est.deltas), 1):4.2f}"
        dcov = "-" if s.delta_coverage is None else f"{s.delta_coverage:.4f}"
        print(f"{seed:4d} {s.tau_coverage:7.4f} {s.tau_tightness:5.2f} {s.const_tightness:5.2f} "
              f"{s.oracle_tightness:5.2f} {s.tau_inf_share:5.2f} {dcov:>6} {s.delta_median:5.0f} "
              f"{s.true_run_quantile:6.0f} {s.true_run_cond_median:6.0f} {exs} {s.runs:5d} "
              f"{s.delay_span:5.2f}  "
              f"{truth.describe()}")
    for label, varying in (("moving-distance", [s for t, s in rows if t.distance_varying]),
                           ("delay-varying (span >= 1.25)", [s for _, s in rows if s.delay_span >= 1.25])):
        print(f"{label} channels: tightness <= 1.6 in {sum(s.tau_tightness <= 1.6 for s in varying)}"
              f"/{len(varying)} (the truth's own quantile <= 1.6 in "
              f"{sum(s.oracle_tightness <= 1.6 for s in varying)}), better than the constant in "
              f"{sum(s.tau_tightness < s.const_tightness for s in varying)}/{len(varying)} (the truth's "
              f"own quantile in {sum(s.oracle_tightness < s.const_tightness for s in varying)})")
    _tau_by_kind(rows)
    _tau_shadow_table(rows, est_by_seed, first_seed)
    print(f"min tau coverage {min(s.tau_coverage for _, s in rows):.4f} "
          f"(>= 0.995 in {sum(s.tau_coverage >= 0.995 for _, s in rows)}/{len(rows)}); "
          f"delta coverage >= 0.99 in {sum((s.delta_coverage or 1.0) >= 0.99 for _, s in rows)}/{len(rows)}; "
          f"|median delta - true q| <= 2 in "
          f"{sum(abs(s.delta_median - s.true_run_quantile) <= 2 for _, s in rows)}/{len(rows)}, "
          f"|median delta - median conditional q| <= 2 in "
          f"{sum(abs(s.delta_median - s.true_run_cond_median) <= 2 for _, s in rows)}/{len(rows)}")
    ex = [e for e in exact if e is not None and math.isfinite(e[0])]
    print(f"channels without shadowing (exact conditional run quantile, 'ex q'): median delta_max within 2 "
          f"of it in {sum(abs(e[1] - e[0]) <= 2 for e in ex)}/{len(ex)}, the median paired difference "
          f"delta_max - ex q within 2 in {sum(abs(e[3]) <= 2 for e in ex)}/{len(ex)}, within 30 % + 2 in "
          f"{sum(e[1] <= 1.3 * e[0] + 2 and e[1] >= e[0] - 2 for e in ex)}/{len(ex)}")
    return rows


def _tau_by_kind(rows: list) -> None:
    """tau_max per distance kind: min coverage, median tightness beside the constant's."""
    print(f"{'tau by distance kind':<22} {'n':>3} {'min cov':>7} {'med tight':>9} {'med const':>9} "
          f"{'<= 1.6':>6} {'beats const':>11}")
    for kind in sorted({t.distance for t, _ in rows}):
        ss = [s for t, s in rows if t.distance == kind]
        print(f"{kind:<22} {len(ss):3d} {min(s.tau_coverage for s in ss):7.4f} "
              f"{float(np.median([s.tau_tightness for s in ss])):9.3f} "
              f"{float(np.median([s.const_tightness for s in ss])):9.3f} "
              f"{sum(s.tau_tightness <= 1.6 for s in ss):>6} "
              f"{sum(s.tau_tightness < s.const_tightness for s in ss):>11}")


def shadow_series(truth, m, seed: int) -> np.ndarray | None:
    """The shadowing (dB) of each message of generate(truth, len(m), seed), replayed from the
    generator's own random stream (the same draws in the same order); None: no shadowing.
    Checked: on log-normal channels SNR - mean SNR equals it exactly."""
    if truth.shadow_sd_db <= 0:
        return None
    n = len(m)
    rng = np.random.default_rng(seed)
    _distance(truth, np.arange(n) * truth.dt_s, rng)
    if truth.fading in ("rician", "rayleigh", "rician+shadowing"):
        rng.standard_normal(n)
        rng.standard_normal(n)
    a = math.exp(-truth.dt_s / truth.shadow_corr_s)
    e = rng.standard_normal(n) * truth.shadow_sd_db * math.sqrt(1 - a * a)
    x = rng.standard_normal() * truth.shadow_sd_db
    out = np.empty(n)
    for i in range(n):
        x = a * x + e[i]
        out[i] = x
    return out


def shadow_oracle(truth, m, seed: int, confidence: float = CONFIDENCE) -> np.ndarray | None:
    """Per message, the truth's own delay quantile given its mean SNR *and* the previous
    message's exact shadowing state s (more than any estimator sees: it sees the fades of the
    delivered messages only, small-scale fading included): the shadow is then
    N(a s, sd^2 (1 - a^2)), a = exp(-dt / corr). What a bound conditioned on the recent fades can
    reach at best; None on channels without shadowing (there oracle_tau is the limit: the fades
    and the jitter are i.i.d., so nothing in the past tells more than the mean SNR)."""
    s = shadow_series(truth, m, seed)
    if s is None:
        return None
    a = math.exp(-truth.dt_s / truth.shadow_corr_s)
    prev = np.concatenate(([0.0], s[:-1]))
    inno = replace(truth, shadow_sd_db=truth.shadow_sd_db * math.sqrt(1 - a * a))
    return oracle_tau(inno, m.mean_snr_db + a * prev, confidence, seed=seed)


def _tau_shadow_table(rows: list, est_by_seed: dict, first_seed: int) -> None:
    """Shadowed channels: tightness beside the truth's quantile given the mean SNR (orac) and
    given the previous message's shadowing too (orac|s: the limit of conditioning on the past)."""
    print(f"{'shadowed: seed':>14} {'tight':>5} {'const':>5} {'orac':>5} {'orac|s':>6} {'pred':>22}")
    for seed, (truth, s) in zip(range(first_seed, first_seed + len(rows)), rows, strict=True):
        m, est = est_by_seed[seed]
        q = shadow_oracle(truth, m, seed)
        if q is None:
            continue
        ok = m.delivered
        ratio = float(np.median(q[ok] / m.delay_s[ok]))
        pred = est._fade_pred
        ps = "-" if pred is None else f"lam={pred.lam} r2={pred.r2:.2f}"
        print(f"{seed:14d} {s.tau_tightness:5.2f} {s.const_tightness:5.2f} {s.oracle_tightness:5.2f} "
              f"{ratio:6.2f} {ps:>22}  {truth.describe()}")


def _stepped(truth, m, steps_db=(0.0, 6.0, 12.0, 18.0, 24.0)):
    """The same run with the delay of an adaptive-modulation radio: the rate is a step
    function of the SNR (one rate per step), not eta B log2(1 + SNR) - the parametric map
    misfits it, the isotonic one does not need the shape."""
    snr = np.where(m.delivered, m.snr_db, 0.0)
    lvl = np.searchsorted(np.asarray(steps_db), snr, side="right")
    rate = truth.rate_hz * (1.0 + lvl)  # bits/s per step
    jit = m.delay_s - (truth.tau0_s + truth.bits_data / (truth.rate_hz * np.log2(1 + 10 ** (
        np.maximum(snr, truth.snr_min_db) / 10))))
    delay = np.where(m.delivered, truth.tau0_s + truth.bits_data / rate + jit, np.nan)
    return replace(m, delay_s=delay, rtt_s=delay)


def stepped(channels: int, n: int, first_seed: int) -> None:
    """Isotonic map against the parametric one on stepped-rate radios (one-way delays + SNR)."""
    from ebca.model import estimator as est_mod
    print(f"stepped-rate radios (adaptive modulation, 5 SNR steps), {n} messages, seeds {first_seed}.."
          f"{first_seed + channels - 1}: parametric map only | parametric + isotonic (min at alpha/2)")
    print(f"{'seed':>4} {'cov':>7} {'tight':>5} | {'cov':>7} {'tight':>5} {'iso %':>5} {'const':>5}  channel")
    for seed in range(first_seed, first_seed + channels):
        truth = draw_truth(np.random.default_rng(seed))
        m = _stepped(truth, generate(truth, n, seed))
        out = []
        for mode in ("param", "min"):
            est_mod.ISO_MODE = mode
            e = _estimator(truth)
            out.append((score(truth, m, e, use="delay", confidence=CONFIDENCE, seed=seed), e))
        est_mod.ISO_MODE = "min"
        (a, _), (b, eb) = out
        print(f"{seed:4d} {a.tau_coverage:7.4f} {a.tau_tightness:5.2f} | {b.tau_coverage:7.4f} "
              f"{b.tau_tightness:5.2f} {100.0 * eb.iso_chosen / n:5.1f} {b.const_tightness:5.2f}  "
              f"{truth.describe()}")


def _feed(est: NetworkEstimator, m, i: int) -> None:
    """Message i of m to the estimator: its one-way delay and SNR if delivered, else a loss."""
    if m.delivered[i]:
        est.delivered(float(m.t_s[i]), float(m.distance_m[i]), float(m.snr_db[i]),
                      delay_s=float(m.delay_s[i]))
    else:
        est.lost(float(m.t_s[i]), float(m.distance_m[i]))


def _warm() -> None:
    """Compile the numba kernels (model/burst_model.py) and fill the caches of a first use on a
    throwaway estimator, as `ebca stream` does before its links run: the first call's JIT
    compile (seconds) is not a per-message cost."""
    truth = draw_truth(np.random.default_rng(3), distance="out_and_back")
    m = generate(truth, 800, 3)
    est = _estimator(truth)
    for i in range(len(m)):
        est.bounds(float(m.distance_m[i]), lookahead_s=truth.dt_s)
        _feed(est, m, i)


def cost(n: int = 5000) -> None:
    _warm()
    truth = draw_truth(np.random.default_rng(3), distance="out_and_back")
    m = generate(truth, n, 3)
    est = _estimator(truth)
    t_upd = t_b = c_upd = c_b = 0.0
    for i in range(n):
        t0, p0 = time.perf_counter(), time.thread_time()
        est.bounds(float(m.distance_m[i]), lookahead_s=truth.dt_s)
        t1, p1 = time.perf_counter(), time.thread_time()
        _feed(est, m, i)
        t2, p2 = time.perf_counter(), time.thread_time()
        t_b += t1 - t0
        t_upd += t2 - t1
        c_b += p1 - p0
        c_upd += p2 - p1
    # a second query at another distance after the same update (the cached tail is reused)
    t0 = time.perf_counter()
    for i in range(n):
        est.bounds(float(m.distance_m[i]) + 1.0)
    t_q = (time.perf_counter() - t0) / n
    print(f"estimator update: {t_upd / n * 1e6:.1f} us per measurement; bound query after an update: "
          f"{t_b / n * 1e6:.1f} us; repeated query (no new data): {t_q * 1e6:.1f} us "
          f"({n} messages, after a warm-up; wall clock)\n"
          f"CPU time (thread): update {c_upd / n * 1e6:.1f} us, query after an update {c_b / n * 1e6:.1f} us "
          f"per message (aim: <= 100 us each)")


def tau_cost(n: int = 5000) -> None:
    """The tau side's share of the query (CPU time inside _tau_bound, which holds the pairs'
    refresh every PAIR_REFRESH messages) and the update's tau side (_update_delay), on the
    cost() channel and on a shadowed one (the fade predictor in use)."""
    for seed, kw in ((3, {"distance": "out_and_back"}), (4, {"fading": "lognormal"})):
        truth = draw_truth(np.random.default_rng(seed), **kw)
        m = generate(truth, n, seed)
        est = _estimator(truth)
        spent = {"_tau_bound": 0.0, "_update_delay": 0.0}
        for name in spent:
            inner = getattr(est, name)

            def timed(*a, _inner=inner, _name=name, _spent=spent, **k):
                c0 = time.thread_time()
                try:
                    return _inner(*a, **k)
                finally:
                    _spent[_name] += time.thread_time() - c0
            setattr(est, name, timed)
        for i in range(n):
            est.bounds(float(m.distance_m[i]), lookahead_s=truth.dt_s)
            _feed(est, m, i)
        print(f"tau side (thread CPU), {truth.fading} {truth.distance}: query "
              f"{spent['_tau_bound'] / n * 1e6:.1f} us, update {spent['_update_delay'] / n * 1e6:.1f} us "
              f"per message (fade predictor: {getattr(est, '_fade_pred', None)})")


def _delta_estimator(truth) -> NetworkEstimator:
    """The recording estimator with the tau side stubbed out (delta_max never reads it)."""
    est = _estimator(truth)
    est._tau_bound = lambda *a, **k: 1.0
    est._update_delay = lambda *a, **k: None
    return est


# the columns of the delta table: (label, (module, flag, value) ...); "s11" is session 11's shipped
# delta side (the Gaussian-copula continuation everywhere), "s12" session 12's (the copula only
# where the fade-state run bound has no answer: estimator.CORR_CONT_THIN), "s13" the shipped one
# (the copula on the fades' own loss chance, not the loss share with the bursts: CORR_CONT_FADE).
# Session 9's and 10's columns (HIDDEN_USE, LEGS_USE, hidden_leg.MIRROR_CHECK off) can be put back
# here the same way.
DELTA_CONFIGS = (("s11", (("estimator", "CORR_CONT_THIN", False),
                          ("estimator", "CORR_CONT_FADE", False))),
                 ("s12", (("estimator", "CORR_CONT_FADE", False),)),
                 ("s13", ()))


if os.environ.get("EBCA_DELTA_CONFIGS"):  # a subset of the columns, by label (comma-separated)
    DELTA_CONFIGS = tuple(c for c in DELTA_CONFIGS if c[0] in os.environ["EBCA_DELTA_CONFIGS"].split(","))


def _set_flags(flags) -> list:
    """Set (module, name, value) flags of the delta side; returns the old values (to restore)."""
    from ebca.model import burst_model, estimator, hidden_leg, shadow_runs
    mods = {"estimator": estimator, "shadow_runs": shadow_runs, "burst_model": burst_model,
            "hidden_leg": hidden_leg}
    old = [(mod, name, getattr(mods[mod], name)) for mod, name, _ in flags]
    for mod, name, val in flags:
        setattr(mods[mod], name, val)
    return old


FEW_RUNS = 60  # a channel with fewer complete loss runs: the finite-sample bound's price is large at 0.999


def delta_why(rec: dict) -> str:
    """Why a channel's median delta_max is off its true q by more than 2 ("" if within 2):
    low/outage - the pooled true q is set by long runs far out or into outages (it is more than 2
    above the distance-conditional q, cond q), which delta_max at the messages' own distance need
    not cover (it says inf where a run is expected to run into an outage: d inf); low/other;
    high/exact - unshadowed, and the paired median delta_max - exact conditional q is within 2
    (true q, the sample maximum of a few hundred runs, is biased low); high/few - fewer than
    FEW_RUNS complete runs (a 0.999 bound from so few runs must extrapolate: model/loss_runs.py);
    high/loose - none of these."""
    off = rec["med"] - rec["true_q"]
    if abs(off) <= 2:
        return ""
    if off < 0:
        return "low/outage" if rec["cond_q"] + 2 < rec["true_q"] else "low/other"
    ex = rec["ex"]
    if ex is not None and math.isfinite(ex[3]) and abs(ex[3]) <= 2:
        return "high/exact"
    return "high/few" if rec["runs"] < FEW_RUNS else "high/loose"


WHY_KINDS = ("low/outage", "low/other", "high/exact", "high/few", "high/loose")


def truth_off(rec: dict) -> str:
    """Against the conditional truth (cond_truth): "" within 2 (paired median delta_max - truth),
    "high/few" (fewer than FEW_RUNS complete runs), "high/loose", "low", or "none" (no message
    where both are finite)."""
    off = rec["ct"][3]
    if not math.isfinite(off):
        return "none"
    if abs(off) <= 2:
        return ""
    if off < 0:
        return "low"
    return "high/few" if rec["runs"] < FEW_RUNS else "high/loose"


def delta_kind_table(recs: dict) -> None:
    """Per channel kind (shadowed or not x distance profile), per configuration: channels, min
    delta coverage; against the pooled true q (the old target): median of (median delta_max - true
    q), within 2 / too high / too low, and the delta_why counts of the channels off by more than 2;
    against the conditional truth (cond_truth, the target delta_max claims): the median paired
    difference, within 2 (paired; and unpaired: the two medians at the same messages), too high
    (few runs / loose), too low."""
    print("vs the POOLED true q (old target)" + " " * 33 + "| vs the CONDITIONAL truth (cond_truth)")
    print(f"{'kind':<24} {'cfg':>4} {'n':>3} {'min cov':>7} {'med off':>7} {'in 2':>4} {'high':>4} "
          f"{'low':>4}  " + " ".join(f"{w:>10}" for w in WHY_KINDS)
          + f" | {'med off':>7} {'in 2':>4} {'in2u':>4} {'h/few':>5} {'h/loose':>7} {'low':>4}")
    kinds = sorted({r["kind"] for rs in recs.values() for r in rs})
    for kind in kinds + ["all"]:
        for label, rs in recs.items():
            rs = [r for r in rs if kind in ("all", r["kind"])]
            off = [r["med"] - r["true_q"] for r in rs]
            why = [delta_why(r) for r in rs]
            toff = [truth_off(r) for r in rs]
            coff = [r["ct"][3] for r in rs if math.isfinite(r["ct"][3])]
            unp = sum(math.isfinite(r["ct"][0]) and abs(r["ct"][1] - r["ct"][0]) <= 2 for r in rs)
            print(f"{kind:<24} {label:>4} {len(rs):3d} {min(r['cov'] for r in rs):7.4f} "
                  f"{float(np.median(off)):7.1f} {sum(abs(o) <= 2 for o in off):4d} "
                  f"{sum(o > 2 for o in off):4d} {sum(o < -2 for o in off):4d}  "
                  + " ".join(f"{why.count(w):10d}" for w in WHY_KINDS)
                  + f" | {float(np.median(coff)) if coff else math.nan:7.1f} {toff.count(''):4d} {unp:4d} "
                  f"{toff.count('high/few'):5d} {toff.count('high/loose'):7d} {toff.count('low'):4d}")


def delta_table(channels: int, n: int, use: str, first_seed: int, recs: dict | None = None) -> dict:
    """delta_max under each configuration of DELTA_CONFIGS, per channel, and the counts of the aims;
    recs (label -> list) gets one record per channel and configuration for delta_kind_table.

    Two targets side by side: true q, the old pooled one (the 0.999 quantile of all complete runs
    of 4 replicas: runs far out and into outages mixed with runs near the leader), and ct q, the
    conditional truth delta_max claims (cond_truth: per message, the quantile of a run starting
    there given the distance and the data leg's shadowing state; exact or a grid recursion from the
    generator's law, not from observed runs); d-ct is the paired median of delta_max - that truth."""
    print(f"delta_max, confidence {CONFIDENCE}, {n} messages, measurements: {use}, seeds {first_seed}.."
          f"{first_seed + channels - 1}; columns " + " | ".join(lab for lab, _ in DELTA_CONFIGS))
    print("  true q = POOLED run quantile of 4 replicas (old target); ct q = CONDITIONAL truth (median"
          " over the messages where it and the first column's delta_max are finite); d-ct = paired"
          " median delta_max - conditional truth")
    print(f"{'seed':>4} {'runs':>5} {'true q':>6} {'ct q':>5} | "
          + " | ".join(f"{'d cov':>6} {'d med':>5} {'d-ct':>5} {'d inf':>5}" for _ in DELTA_CONFIGS)
          + f" {'hid':>4}  channel")
    # cov >= 0.99, channels, |d-ct| <= 2, ct finite somewhere, |d med - true q| <= 2
    counts = {lab: [0, 0, 0, 0, 0] for lab, _ in DELTA_CONFIGS}
    for seed in range(first_seed, first_seed + channels):
        truth = draw_truth(np.random.default_rng(seed))
        m = generate(truth, n, seed)
        cols = []
        runs = true_runs(truth, m, seed)
        true_q = true_run_quantile(truth, m, CONFIDENCE, seed, runs)
        cond_q = float(np.median(true_run_conditional(truth, m, CONFIDENCE, seed, runs)))
        ctq = cond_truth(truth, m)
        kind = f"{'shadow' if truth.shadow_sd_db > 0 else 'iid'}/{truth.distance}"
        for label, flags in DELTA_CONFIGS:
            old = _set_flags(flags)
            est = _delta_estimator(truth)
            dcov_v, n_runs, med = _delta_only_score(est, m, use)
            _set_flags(old)
            ex = _exact_columns(truth, m, est)
            ct = truth_columns(ctq, est.deltas)
            c = counts[label]
            c[0] += int((dcov_v or 1.0) >= 0.99)
            c[1] += 1
            c[4] += int(abs(med - true_q) <= 2)
            if math.isfinite(ct[0]):
                c[3] += 1
                c[2] += int(abs(ct[3]) <= 2)
            dinf = float(np.mean(~np.isfinite(np.asarray(est.deltas, dtype=float))))
            if recs is not None:
                recs.setdefault(label, []).append(dict(kind=kind, cov=1.0 if dcov_v is None else dcov_v,
                                                       med=med, true_q=true_q, cond_q=cond_q,
                                                       runs=n_runs, ex=ex, ct=ct, seed=seed))
            dcov = "-" if dcov_v is None else f"{dcov_v:.4f}"
            dct = "    -" if not math.isfinite(ct[3]) else f"{ct[3]:5.0f}"
            cols.append((n_runs, ct, f"{dcov:>6} {med:5.0f} {dct} {dinf:5.2f}",
                         est.hidden.raised / max(len(est.deltas), 1)))
        n_runs, ct = cols[0][0], cols[0][1]
        ctq_s = "    -" if not math.isfinite(ct[0]) else f"{ct[0]:5.0f}"
        print(f"{seed:4d} {n_runs:5d} {true_q:6.0f} {ctq_s} | " + " | ".join(c[2] for c in cols)
              + f" {cols[-1][3]:4.2f}  {truth.describe()}")
        sys.stdout.flush()
    for label, c in counts.items():
        print(f"  {label}: delta coverage >= 0.99 in {c[0]}/{c[1]}; paired median delta_max - CONDITIONAL "
              f"truth within 2 in {c[2]}/{c[3]}; median delta_max within 2 of the POOLED true q in "
              f"{c[4]}/{c[1]}")
    return counts


def delta_cost(n: int = 5000) -> None:
    """The delta side's CPU time per update (lost/delivered, the tau side stubbed) and per query
    (_delta_bound with its outage terms, as bounds() calls it), on a shadowed and an unshadowed channel."""
    for seed, kw in ((3, {"distance": "out_and_back"}), (4, {"fading": "lognormal"})):
        truth = draw_truth(np.random.default_rng(seed), **kw)
        m = generate(truth, n, seed)
        est = _delta_estimator(truth)
        c_upd = c_q = 0.0
        for i in range(n):
            d = float(m.distance_m[i])
            p0 = time.thread_time()
            est.bounds(d, lookahead_s=truth.dt_s)
            p1 = time.thread_time()
            _feed(est, m, i)
            p2 = time.thread_time()
            c_q += p1 - p0
            c_upd += p2 - p1
        print(f"delta side (thread CPU, tau stubbed), {truth.fading} {truth.distance}: query "
              f"{c_q / n * 1e3:.4f} ms, update {c_upd / n * 1e3:.4f} ms per message "
              f"(fade predictor on the delta side: {est.shadow.pred})")


def _delta_calib_estimator(truth, conf: float) -> NetworkEstimator:
    """The recording estimator at confidence conf with the tau side stubbed out."""
    est = _Recording(None, 0.0, truth.bits_data, None, EstimatorSettings(confidence=conf),
                     bits_request=truth.bits_request)
    est._tau_bound = lambda *a, **k: 1.0
    est._update_delay = lambda *a, **k: None
    return est


def _delta_only_score(est: NetworkEstimator, m, use: str = "delay") -> tuple[float | None, int, float]:
    """(delta coverage over the completed loss runs, their number, median finite delta_max), each
    bound issued before its message at the previous distance (as score() does, without its truth
    columns: the replicas and the delay oracle cost more than the estimator)."""
    n = len(m)
    delta = np.full(n, np.nan)
    prev_d, prev_t = float(m.distance_m[0]), float(m.t_s[0])
    for i in range(n):
        t, d = float(m.t_s[i]), float(m.distance_m[i])
        delta[i] = est.bounds(prev_d, lookahead_s=max(t - prev_t, 0.0)).delta_max
        if use == "nosnr" and m.delivered[i]:
            est.delivered(t, d, None, delay_s=float(m.delay_s[i]))
        elif use == "rtt" and m.delivered[i]:
            est.delivered(t, d, float(m.snr_db[i]), rtt_s=float(m.rtt_s[i]))
        else:
            _feed(est, m, i)
        prev_d, prev_t = d, t
    done = [(s, r) for s, r in loss_runs(m.delivered) if s + r < n]
    dcov = float(np.mean([r <= delta[s] for s, r in done])) if done else None
    fin = delta[np.isfinite(delta)]
    return dcov, len(done), float(np.median(fin)) if len(fin) else math.inf


def delta_calib(kind: str, channels: int, n: int, first: int, flags: tuple = ()) -> dict:
    """delta coverage at every confidence of CALIB_CONFIDENCES (the tau side stubbed), per channel;
    a coverage below conf - 2 sd (sd of a share over the channel's completed runs) is marked '!'.
    flags: (module, name, value) set for this table only (a before/after in one process)."""
    old = _set_flags(flags)
    short = {c: [0, 0, 1.0, 0.0] for c in CALIB_CONFIDENCES}
    print(f"delta calibration, {kind} channels, {n} messages, seeds {first}..{first + channels - 1}, "
          f"flags {flags or 'shipped'}; per confidence: delta cov (runs) median delta_max")
    for seed in range(first, first + channels):
        truth = _calib_channel(kind, seed)
        m = generate(truth, n, seed)
        cells = []
        for conf in CALIB_CONFIDENCES:
            est = _delta_calib_estimator(truth, conf)
            dcov, n_runs, med = _delta_only_score(est, m)
            allow = 2.0 * math.sqrt(conf * (1.0 - conf) / max(n_runs, 1))
            bad = dcov is not None and dcov < conf - allow
            short[conf][0] += int(bad)
            short[conf][1] += 1
            short[conf][2] = min(short[conf][2], 1.0 if dcov is None else dcov)
            short[conf][3] += 0.0 if dcov is None else 1.0 - dcov
            dc = "  -   " if dcov is None else f"{dcov:6.4f}"
            cells.append(f"{dc}{'!' if bad else ' '}{med:4.0f}")
        print(f"{seed:4d} {n_runs:4d}  " + " | ".join(cells) + f"  {truth.describe()}")
        sys.stdout.flush()
    for conf in CALIB_CONFIDENCES:
        c = short[conf]
        print(f"  {conf}: delta cov below conf - 2 sd on {c[0]}/{c[1]}, min {c[2]:.4f}, mean miss rate "
              f"{c[3] / max(c[1], 1):.4f}")
    _set_flags(old)
    return short


def delta_main(argv: list[str]) -> None:
    channels = int(argv[0]) if argv else 24
    n = int(argv[1]) if len(argv) > 1 else 5000
    use = argv[2] if len(argv) > 2 else "delay"
    firsts = [int(a) for a in argv[3:]] or [0]
    total = {lab: [0, 0, 0, 0, 0] for lab, _ in DELTA_CONFIGS}
    recs: dict = {}
    for first in firsts:
        c = delta_table(channels, n, use, first, recs)
        for k in total:
            total[k] = [x + y for x, y in zip(total[k], c[k], strict=True)]
    for label, c in total.items():
        print(f"all ranges, {label}: delta coverage >= 0.99 in {c[0]}/{c[1]}; paired median within 2 of "
              f"the CONDITIONAL truth in {c[2]}/{c[3]}; median within 2 of the POOLED true q in "
              f"{c[4]}/{c[1]}")
    delta_kind_table(recs)
    for label, rs in recs.items():
        print(f"  {label}: coverage < 0.99 on " + (", ".join(f"{r['seed']} ({r['cov']:.4f})" for r in rs
                                                       if r["cov"] < 0.99) or "none")
              + "; off the conditional truth by > 2: " + (", ".join(
                  f"{r['seed']} ({r['ct'][3]:+.0f}{'' if truth_off(r) != 'high/few' else ' few'})"
                  for r in rs if truth_off(r) not in ("", "none")) or "none"))
    if os.environ.get("EBCA_DELTA_NOCOST") != "1":
        delta_cost()


def _tau_series(m, est) -> np.ndarray:
    """tau_max issued before each message of m (at the previous distance and the look-ahead to
    this message, as channel_synth.score issues it), the estimator fed as it goes."""
    n = len(m)
    tau = np.full(n, np.nan)
    prev_d, prev_t = float(m.distance_m[0]), float(m.t_s[0])
    for i in range(n):
        t, d = float(m.t_s[i]), float(m.distance_m[i])
        tau[i] = est.bounds(prev_d, lookahead_s=max(t - prev_t, 0.0)).tau_max_s
        _feed(est, m, i)
        prev_d, prev_t = d, t
    return tau


def _tau_score(truth, m, est) -> tuple[float, float, float]:
    """tau_max only, as channel_synth.score issues it (before each message, at the previous
    distance and the look-ahead to this message): (coverage, median tau_max / true delay, the
    best constant's median ratio at the same coverage)."""
    tau = _tau_series(m, est)
    ok = m.delivered
    true = m.delay_s[ok]
    cov = float(np.mean(true <= tau[ok]))
    srt = np.sort(true)
    const = float(srt[min(len(srt) - 1, max(math.ceil(cov * len(srt)) - 1, 0))])
    return cov, float(np.median(tau[ok] / true)), float(np.median(const / true))


# the tau mode's "before" has these off (session 9's shipped code), "after" on: the SNR floor at
# least the extrapolation from the lowest decoded SNRs before the floor's rank exists (session 10),
# the delay-only fallback where it was the tighter over the past scored messages (session 11)
TAU_FLAGS = ("FLOOR_MIN",)  # session 12: the floor before its rank exists is the lowest decoded SNR


def tau_table(channels: int, n: int, firsts: list[int]) -> None:
    """tau_max before (TAU_FLAGS off: session 11's code, the floor extrapolated below the lowest
    decoded SNRs) and after (TAU_FLAGS on: the lowest decoded SNR where it may be used) in one run,
    one-way delays + SNR, no spec; per seed range the counts of the aims, the oracle beside.
    dec = the share of the queries the decoded tail answered."""
    from ebca.model import estimator as est_mod
    total = {"before": [0, 0, 0, 1.0], "after": [0, 0, 0, 1.0]}  # <= 1.6, beats const, moving, min cov
    orac_total = [0, 0]  # moving channels whose oracle is <= 1.6, below the constant
    for first in firsts:
        print(f"tau_max, confidence {CONFIDENCE}, {n} messages, one-way delays + SNR, seeds {first}.."
              f"{first + channels - 1}: before ({', '.join(TAU_FLAGS)} off) | after (on)")
        print(f"{'seed':>4} {'cov':>7} {'tight':>5} {'const':>5} | {'cov':>7} {'tight':>5} {'const':>5} "
              f"{'dec':>4} {'fall':>4} | {'orac':>5}  channel")
        counts = {"before": [0, 0, 0, 1.0], "after": [0, 0, 0, 1.0]}
        for seed in range(first, first + channels):
            truth = draw_truth(np.random.default_rng(seed))
            m = generate(truth, n, seed)
            cols = []
            for label, on in (("before", False), ("after", True)):
                for flag in TAU_FLAGS:
                    setattr(est_mod, flag, on)
                est = _estimator(truth)
                cov, tight, const = _tau_score(truth, m, est)
                c = counts[label]
                c[3] = min(c[3], cov)
                if truth.distance_varying:
                    c[0] += int(tight <= 1.6)
                    c[1] += int(tight < const)
                    c[2] += 1
                cols.append(f"{cov:7.4f} {tight:5.3f} {const:5.3f}")
            for flag in TAU_FLAGS:
                setattr(est_mod, flag, True)
            cols[1] += f" {est.decoded_answered / n:4.2f} {est.const_answered / n:4.2f}"
            ok = m.delivered
            q = oracle_tau(truth, m.mean_snr_db[ok], CONFIDENCE, seed=seed)
            orac = float(np.median(q / m.delay_s[ok]))
            if truth.distance_varying:
                orac_total[0] += int(orac <= 1.6)
                orac_total[1] += int(orac < const)
            print(f"{seed:4d} {cols[0]} | {cols[1]} | {orac:5.3f}  {truth.describe()}")
            sys.stdout.flush()
        for label, c in counts.items():
            print(f"  {label}: min coverage {c[3]:.4f}; moving channels <= 1.6 in {c[0]}/{c[2]}, "
                  f"better than the constant in {c[1]}/{c[2]}")
            t = total[label]
            total[label] = [t[0] + c[0], t[1] + c[1], t[2] + c[2], min(t[3], c[3])]
    for label, c in total.items():
        print(f"all ranges, {label}: min coverage {c[3]:.4f}; moving <= 1.6 in {c[0]}/{c[2]}, "
              f"better than the constant in {c[1]}/{c[2]}")
    print(f"all ranges, the oracle (the truth's own quantile): moving <= 1.6 in {orac_total[0]}, better than "
          f"the constant in {orac_total[1]}")


WARMUP_PAIRS = 999  # the warm-up: before this many delivered messages (1/alpha - 1 at 0.999)


def _hindsight_const(true: np.ndarray, cov: float) -> float:
    """The best constant bound in hindsight at coverage cov over the delays true."""
    srt = np.sort(true)
    return float(srt[min(len(srt) - 1, max(math.ceil(cov * len(srt)) - 1, 0))])


def phase_table(channels: int, n: int, firsts: list[int]) -> None:
    """Where in time tau_max loses to the hindsight constant: per moving channel on which it
    loses (or is over 1.6), the median tau_max / true delay in the warm-up (before WARMUP_PAIRS
    delivered messages: the conformal rank at 0.999 does not exist yet) and after it, beside the
    constant's over the same messages, the misses in each phase, and the whole run's median had
    the warm-up's ratios been the constant's (w=c) or the steady state's (s=c): which phase the
    loss comes from."""
    print(f"tau_max by phase, confidence {CONFIDENCE}, {n} messages, one-way delays + SNR; warm-up = "
          f"before {WARMUP_PAIRS} deliveries; rows: moving channels losing to the constant or over 1.6")
    print(f"{'seed':>4} {'cov':>7} {'tight':>5} {'const':>5} | {'warm':>5} {'c':>5} {'miss':>4} | "
          f"{'stdy':>5} {'c':>5} {'miss':>4} | {'w=c':>5} {'s=c':>5}  channel")
    tot = [0, 0, 0, 0, 0, 1.0, 0]  # moving, <= 1.6, beats, warm-up explains, steady explains, min cov, losing
    for first in firsts:
        for seed in range(first, first + channels):
            truth = draw_truth(np.random.default_rng(seed))
            m = generate(truth, n, seed)
            tau = _tau_series(m, _estimator(truth))
            ok = m.delivered
            true = m.delay_s[ok]
            r = tau[ok] / true
            cov = float(np.mean(true <= tau[ok]))
            tot[5] = min(tot[5], cov)
            c = _hindsight_const(true, cov) / true
            tight, const = float(np.median(r)), float(np.median(c))
            if not truth.distance_varying:
                continue
            tot[0] += 1
            tot[1] += int(tight <= 1.6)
            tot[2] += int(tight < const)
            if tight < const and tight <= 1.6:
                continue
            w = np.arange(len(true)) < WARMUP_PAIRS
            rw, rs = np.where(w, c, r), np.where(w, r, c)
            mw, ms = float(np.median(rw)), float(np.median(rs))
            if tight >= const:  # of the channels losing to the constant: which phase alone explains it
                tot[3] += int(mw < const)
                tot[4] += int(ms < const)
                tot[6] += 1
            print(f"{seed:4d} {cov:7.4f} {tight:5.3f} {const:5.3f} | "
                  f"{np.median(r[w]):5.3f} {np.median(c[w]):5.3f} "
                  f"{int(np.sum(r[w] < 1.0)):4d} | {np.median(r[~w]):5.3f} {np.median(c[~w]):5.3f} "
                  f"{int(np.sum(r[~w] < 1.0)):4d} | {mw:5.3f} {ms:5.3f}  {truth.describe()}")
            sys.stdout.flush()
    print(f"moving channels {tot[0]}: <= 1.6 in {tot[1]}, better than the constant in {tot[2]}; of the "
          f"{tot[6]} losing to it, the warm-up as the constant would win in {tot[3]}, the steady state as "
          f"the constant in {tot[4]}; min coverage {tot[5]:.4f}")


class _Truthful(_Recording):
    """The estimator with some of its parts replaced by the generator's truth, to see which part
    separates it from the oracle: "floor" (the decoding threshold as the SNR floor), "line" (the
    SNR line reset to the true c0, n after every update, its covariance ~0: no margin), "map"
    (the delay map reset to the true tau_0, 1 / rate), "look" (queried at the true next distance),
    "nolinemargin" (the line's relative-error margin at 0, the line estimated)."""

    def __init__(self, truth, parts: set[str]) -> None:
        super().__init__(None, 0.0, truth.bits_data, None, EstimatorSettings(confidence=CONFIDENCE),
                         bits_request=truth.bits_request)
        self.truth, self.parts = truth, parts

    @staticmethod
    def _pin(kf, x0: float, x1: float) -> None:
        kf.kf.x = np.array([[x0], [x1]])
        kf.kf.P = np.diag([1e-12, 1e-12])
        kf._sync()

    def _update_snr(self, t, snr):
        ok = super()._update_snr(t, snr)
        if "line" in self.parts:
            self._pin(self.kf, self.truth.c0_db, self.truth.path_loss_exponent)
        return ok

    def _update_delay(self, y, legs, bits, snr_db):
        super()._update_delay(y, legs, bits, snr_db)
        if "map" in self.parts and self.delay_mode == "snr":
            self._pin(self.kd, self.truth.tau0_s, 1.0 / self.truth.rate_hz)

    def _snr_floor(self):
        return self.truth.snr_min_db if "floor" in self.parts else super()._snr_floor()

    def _line_sd_relative(self, d, sd_full):
        return 0.0 if "nolinemargin" in self.parts else super()._line_sd_relative(d, sd_full)


DECOMPOSE_PARTS = ("", "floor", "line", "nolinemargin", "map", "look", "floor+line+map+look")
PHASES = ((0, 1000), (1000, 2000), (2000, 3000), (3000, 5000))


def _decompose_line(label: str, tau: np.ndarray, m, extra: str = "") -> None:
    ok, idx = m.delivered, np.arange(len(m))
    r = tau / m.delay_s
    ph = " ".join(f"{np.median(r[ok & (idx >= a) & (idx < b)]):.3f}" for a, b in PHASES
                  if (ok & (idx >= a) & (idx < b)).any())
    print(f"  {label:>24} cov {np.mean(m.delay_s[ok] <= tau[ok]):.4f} tight {np.median(r[ok]):.3f} "
          f"| phases {ph}{extra}")


def decompose(seeds: list[int], n: int = 5000) -> None:
    """Per channel, median tau_max / true delay of the estimator with each part replaced by the
    truth (_Truthful), beside the oracle and the hindsight constant, overall and by phase."""
    for seed in seeds:
        truth = draw_truth(np.random.default_rng(seed))
        m = generate(truth, n, seed)
        ok = m.delivered
        orac = np.full(n, np.nan)
        orac[ok] = oracle_tau(truth, m.mean_snr_db[ok], CONFIDENCE, seed=seed)
        print(f"seed {seed}: {truth.describe()} threshold {truth.snr_min_db:.2f} dB")

        _decompose_line("oracle", orac, m)
        for parts in DECOMPOSE_PARTS:
            est = _Truthful(truth, set(parts.split("+")) if parts else set())
            tau = np.full(n, np.nan)
            prev_d, prev_t = float(m.distance_m[0]), float(m.t_s[0])
            for i in range(n):
                t, d = float(m.t_s[i]), float(m.distance_m[i])
                look = "look" in est.parts
                b = est.bounds(d if look else prev_d, lookahead_s=0.0 if look else max(t - prev_t, 0.0))
                tau[i] = b.tau_max_s
                _feed(est, m, i)
                prev_d, prev_t = d, t
            extra = ""
            if not parts:
                cov = float(np.mean(m.delay_s[ok] <= tau[ok]))
                srt = np.sort(m.delay_s[ok])
                const = srt[min(len(srt) - 1, max(math.ceil(cov * len(srt)) - 1, 0))]
                extra = f"  (constant at this coverage: {np.median(const / m.delay_s[ok]):.3f})"
            _decompose_line("estimator" if not parts else "true " + parts, tau, m, extra)
        sys.stdout.flush()


CALIB_CONFIDENCES = (0.9, 0.95, 0.99, 0.999)


def _calib_channel(kind: str, seed: int):
    """A bench channel ("mix": draw_truth's random kind) or a Rayleigh sweep out with bursts
    (p_good_to_bad = 0.01, the test's case where h5 found 0.929-0.939 at 0.95)."""
    if kind == "sweep":
        return replace(draw_truth(np.random.default_rng(seed), fading="rayleigh", distance="sweep_out"),
                       p_good_to_bad=0.01)
    return draw_truth(np.random.default_rng(seed))


def _calib_score(truth, m, conf: float) -> tuple[float, float | None, float, int]:
    """(tau coverage over the delivered messages, delta coverage over the completed loss runs,
    median tau_max / true delay, completed runs), every bound issued before its message (as score() does)."""
    est = NetworkEstimator(None, 0.0, truth.bits_data, None, EstimatorSettings(confidence=conf),
                           bits_request=truth.bits_request)
    n = len(m)
    tau, delta = np.full(n, np.nan), np.full(n, np.nan)
    prev_d, prev_t = float(m.distance_m[0]), float(m.t_s[0])
    for i in range(n):
        t, d = float(m.t_s[i]), float(m.distance_m[i])
        b = est.bounds(prev_d, lookahead_s=max(t - prev_t, 0.0))
        tau[i], delta[i] = b.tau_max_s, b.delta_max
        _feed(est, m, i)
        prev_d, prev_t = d, t
    ok = m.delivered
    cov = float(np.mean(m.delay_s[ok] <= tau[ok]))
    runs = loss_runs(ok)
    done = [(s, r) for s, r in runs if s + r < n]
    dcov = float(np.mean([r <= delta[s] for s, r in done])) if done else None
    return cov, dcov, float(np.median(tau[ok] / m.delay_s[ok])), len(done)


def calib(kind: str, channels: int, n: int, first: int, compare: bool) -> None:
    """tau and delta coverage at every confidence of CALIB_CONFIDENCES, per channel; with
    compare, before (FLOOR_ALPHA_MAX off: the SNR floor at the confidence's own alpha / 2) |
    after, in one run. The binomial allowance: a coverage below 1 - alpha - 2 sd (sd of a
    share over the channel's delivered messages, treated as independent) is marked '!'; delta's
    allowance is over the channel's completed loss runs."""
    from ebca.model import estimator as est_mod
    labels = ("before", "after") if compare else ("after",)
    print(f"calibration, {kind} channels, {n} messages, one-way delays + SNR, no spec, seeds {first}.."
          f"{first + channels - 1}; per confidence: tau cov / delta cov / median tau_max/true"
          + (" (before | after: the SNR floor at alpha_floor = min(alpha, 0.001))" if compare else ""))
    short = {lab: {c: [0, 0, 0, 0, 1.0, 1.0] for c in CALIB_CONFIDENCES} for lab in labels}
    for seed in range(first, first + channels):
        truth = _calib_channel(kind, seed)
        m = generate(truth, n, seed)
        row = []
        for conf in CALIB_CONFIDENCES:
            cells = []
            for lab in labels:
                est_mod.FLOOR_ALPHA_MAX = lab == "after"
                cov, dcov, tight, n_runs = _calib_score(truth, m, conf)
                n_ok = int(m.delivered.sum())
                allow = 2.0 * math.sqrt(conf * (1.0 - conf) / max(n_ok, 1))
                allow_d = 2.0 * math.sqrt(conf * (1.0 - conf) / max(n_runs, 1))
                s = short[lab][conf]
                s[0] += int(cov < conf - allow)
                s[1] += int(dcov is not None and dcov < conf - allow_d)
                s[2] += 1
                s[3] += tight
                s[4] = min(s[4], cov)
                s[5] = min(s[5], dcov if dcov is not None else 1.0)
                mark = "!" if cov < conf - allow else " "
                dc = "  -   " if dcov is None else f"{dcov:6.4f}"
                cells.append(f"{cov:6.4f}{mark}{dc} {tight:5.3f}")
            est_mod.FLOOR_ALPHA_MAX = True
            row.append(" | ".join(cells))
        print(f"{seed:4d}  " + "  ||  ".join(row) + f"  {truth.describe()}")
        sys.stdout.flush()
    for lab in labels:
        for conf in CALIB_CONFIDENCES:
            s = short[lab][conf]
            print(f"  {lab} {conf}: min tau cov {s[4]:.4f}, min delta cov {s[5]:.4f}; tau cov below "
                  f"conf - 2 sd on {s[0]}/{s[2]}, delta cov below it on {s[1]}/{s[2]}; mean median "
                  f"tau_max/true {s[3] / s[2]:.3f}")


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "calib":  # coverage at 0.9, 0.95, 0.99, 0.999
        a = sys.argv[2:]
        calib(a[0] if a else "mix", int(a[1]) if len(a) > 1 else 24, int(a[2]) if len(a) > 2 else 2000,
              int(a[3]) if len(a) > 3 else 0, len(a) > 4 and a[4] == "compare")
        return
    if len(sys.argv) > 1 and sys.argv[1] == "decompose":  # which part separates tau_max from the oracle
        decompose([int(x) for x in sys.argv[2:]] or [222, 223])
        return
    if len(sys.argv) > 1 and sys.argv[1] == "tau":  # tau_max before/after only
        a = sys.argv[2:]
        tau_table(int(a[0]) if a else 24, int(a[1]) if len(a) > 1 else 5000, [int(x) for x in a[2:]] or [0])
        return
    if len(sys.argv) > 1 and sys.argv[1] == "phase":  # where in time tau_max loses to the constant
        a = sys.argv[2:]
        phase_table(int(a[0]) if a else 24, int(a[1]) if len(a) > 1 else 5000, [int(x) for x in a[2:]] or [0])
        return
    if len(sys.argv) > 1 and sys.argv[1] == "cost":  # the cost figures only
        cost()
        tau_cost()
        return
    if len(sys.argv) > 1 and sys.argv[1] == "delta-calib":  # delta coverage at 0.9 .. 0.999
        a = sys.argv[2:]
        args = (a[0] if a else "mix", int(a[1]) if len(a) > 1 else 24, int(a[2]) if len(a) > 2 else 2000,
                int(a[3]) if len(a) > 3 else 0)
        if len(a) > 4 and a[4] == "compare":
            delta_calib(*args, flags=DELTA_CONFIGS[0][1])
        delta_calib(*args)
        return
    if len(sys.argv) > 1 and sys.argv[1] == "delta":
        delta_main(sys.argv[2:])
        return
    channels = int(sys.argv[1]) if len(sys.argv) > 1 else 12
    n = int(sys.argv[2]) if len(sys.argv) > 2 else 5000
    use = sys.argv[3] if len(sys.argv) > 3 else "delay"
    first = int(sys.argv[4]) if len(sys.argv) > 4 else 0
    table(channels, n, use, first)
    if use == "delay" and (len(sys.argv) <= 5 or sys.argv[5] != "nostep"):
        stepped(min(channels, 8), n, first)
    cost()
    tau_cost()


if __name__ == "__main__":
    main()
