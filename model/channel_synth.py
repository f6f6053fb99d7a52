"""Synthetic radio channels with known truth, for scoring the network estimator.

A channel is drawn at random (`draw_truth`): a distance profile, log-distance path
loss, one of several fading/shadowing kinds, Gilbert-Elliott bursts, a decoding
threshold (SNR-dependent losses and long outages where the distance grows), a
capacity-based delay tau = tau_0 + bits / (eta B log2(1 + SNR)) + jitter (jitter of
several kinds). `generate` gives, per message, both the measurement columns an
estimator may see (t, distance_m, delivered, snr_db, delay_s, rtt_s) and the truth it
must not see (the mean SNR, the GE state). Seeded and reproducible; ENU metres, s.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

__all__ = ["ChannelTruth", "Measurements", "draw_truth", "generate", "loss_runs", "FADING_KINDS",
           "JITTER_KINDS", "DISTANCE_KINDS", "conditional_run_quantiles"]

FADING_KINDS = ("rician", "rayleigh", "lognormal", "rician+shadowing")
JITTER_KINDS = ("none", "uniform", "exponential", "gamma")
DISTANCE_KINDS = ("static", "random_walk", "out_and_back", "sweep_out")


@dataclass(frozen=True)
class ChannelTruth:
    c0_db: float  # mean SNR at 1 m
    path_loss_exponent: float
    fading: str
    rician_k: float
    shadow_sd_db: float
    shadow_corr_s: float
    snr_min_db: float  # not decoded below
    p_good_to_bad: float
    p_bad_to_good: float
    tau0_s: float  # per-transmission fixed cost (channel estimate, processing)
    rate_hz: float  # eta * B: the rate is rate_hz * log2(1 + SNR)
    bits_data: int
    bits_request: int
    jitter: str
    jitter_scale_s: float
    distance: str
    d_near_m: float
    d_far_m: float
    period_s: float
    dt_s: float

    @property
    def distance_varying(self) -> bool:
        return self.distance != "static"

    def describe(self) -> str:
        return (f"{self.fading}(K={self.rician_k:.1f},sh={self.shadow_sd_db:.1f}dB) "
                f"n={self.path_loss_exponent:.2f} ge={self.p_good_to_bad:.3f}/{self.p_bad_to_good:.2f} "
                f"jit={self.jitter}:{self.jitter_scale_s * 1e3:.1f}ms "
                f"d={self.distance}[{self.d_near_m:.0f},{self.d_far_m:.0f}]")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class Measurements:
    t_s: np.ndarray
    distance_m: np.ndarray
    delivered: np.ndarray  # bool
    snr_db: np.ndarray  # faded SNR of the data message; nan where lost
    delay_s: np.ndarray  # one-way delay of the data message (the truth to bound); nan where lost
    rtt_s: np.ndarray  # request + data round trip; nan where the data were lost
    mean_snr_db: np.ndarray  # truth, not for the estimator
    bad_state: np.ndarray  # truth: Gilbert-Elliott bad state
    shadow_db: np.ndarray | None = None  # truth: the data leg's shadowing (dB; None: no shadowing)
    shadow_req_db: np.ndarray | None = None  # truth: the request leg's own shadowing

    def __len__(self) -> int:
        return len(self.t_s)


def draw_truth(rng: np.random.Generator, *, distance: str | None = None,
               fading: str | None = None) -> ChannelTruth:
    """A random channel; its far distance is chosen so that outages occur on some channels."""
    fading = fading or str(rng.choice(FADING_KINDS))
    distance = distance or str(rng.choice(DISTANCE_KINDS))
    n_exp = float(rng.uniform(2.0, 3.5))
    c0 = float(rng.uniform(45.0, 65.0))
    snr_min = float(rng.uniform(0.0, 6.0))
    d_near = float(rng.uniform(1.0, 4.0))
    # where the mean SNR reaches the threshold plus a margin in [-4, 15] dB
    margin = float(rng.uniform(-4.0, 15.0))
    d_far = min(10 ** ((c0 - snr_min - margin) / (10 * n_exp)), 200.0)
    d_far = max(d_far, d_near + 3.0)
    k = {"rician": float(rng.uniform(2.0, 12.0)), "rayleigh": 0.0, "lognormal": 0.0,
         "rician+shadowing": float(rng.uniform(3.0, 10.0))}[fading]
    shadow = {"lognormal": float(rng.uniform(2.0, 6.0)), "rician+shadowing": float(rng.uniform(1.0, 4.0))}
    jitter = str(rng.choice(JITTER_KINDS))
    return ChannelTruth(
        c0_db=c0, path_loss_exponent=n_exp, fading=fading, rician_k=k,
        shadow_sd_db=shadow.get(fading, 0.0), shadow_corr_s=float(rng.uniform(0.5, 5.0)),
        snr_min_db=snr_min, p_good_to_bad=float(rng.uniform(0.0, 0.05)),
        p_bad_to_good=float(rng.uniform(0.3, 0.9)), tau0_s=float(rng.uniform(0.005, 0.1)),
        rate_hz=float(rng.uniform(5e3, 60e3)), bits_data=int(rng.choice([800, 1600, 2400])),
        bits_request=64, jitter=jitter,
        jitter_scale_s=0.0 if jitter == "none" else float(rng.uniform(0.001, 0.02)),
        distance=distance, d_near_m=d_near, d_far_m=d_far, period_s=float(rng.uniform(60.0, 240.0)),
        dt_s=float(rng.choice([0.05, 0.1, 0.2])))


def _distance(truth: ChannelTruth, t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    lo, hi = truth.d_near_m, truth.d_far_m
    if truth.distance == "static":
        return np.full_like(t, 0.5 * (lo + hi) if hi < 4 * lo else 2.0 * lo)
    if truth.distance == "out_and_back":
        return lo + (hi - lo) * 0.5 * (1 - np.cos(2 * math.pi * t / truth.period_s))
    if truth.distance == "sweep_out":
        return lo + (hi - lo) * np.minimum(t / max(t[-1], 1e-9), 1.0)
    # a reflected random walk: the closing speed is a mean-reverting process clipped to 2 m/s
    v_max = min(2.0, (hi - lo) / 20.0)
    kick = rng.normal(0.0, 1.0, len(t)) * 0.3 * v_max
    d = np.empty_like(t)
    x, v = lo, 0.0
    for i, k in enumerate(kick):
        v = float(np.clip(0.95 * v + k, -v_max, v_max))
        x += v * truth.dt_s
        if x < lo or x > hi:
            x = 2 * lo - x if x < lo else 2 * hi - x
            v = -v
        d[i] = x
    return d


def _fading_parts(truth: ChannelTruth, n: int,
                  rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray | None]:
    """(small-scale fade, shadowing or None), dB: the parts of _fading_db, the same draws in the
    same order (the conditional run truth needs the shadowing state alone)."""
    small = np.zeros(n)
    if truth.fading in ("rician", "rayleigh", "rician+shadowing"):
        k = truth.rician_k
        los, sc = math.sqrt(k / (k + 1)), math.sqrt(1 / (2 * (k + 1)))
        h = (los + sc * rng.standard_normal(n)) + 1j * sc * rng.standard_normal(n)
        small = small + 10 * np.log10(np.maximum(np.abs(h) ** 2, 1e-12))
    if truth.shadow_sd_db <= 0:
        return small, None
    # AR(1) shadowing with the correlation time shadow_corr_s
    a = math.exp(-truth.dt_s / truth.shadow_corr_s)
    e = rng.standard_normal(n) * truth.shadow_sd_db * math.sqrt(1 - a * a)
    s = np.empty(n)
    x = rng.standard_normal() * truth.shadow_sd_db
    for i in range(n):
        x = a * x + e[i]
        s[i] = x
    return small, s


def _fading_db(truth: ChannelTruth, n: int, rng: np.random.Generator) -> np.ndarray:
    small, s = _fading_parts(truth, n, rng)
    return small if s is None else small + s


def _jitter(truth: ChannelTruth, n: int, rng: np.random.Generator) -> np.ndarray:
    s = truth.jitter_scale_s
    if truth.jitter == "none" or s <= 0:
        return np.zeros(n)
    if truth.jitter == "uniform":
        return rng.uniform(0.0, s, n)
    if truth.jitter == "exponential":
        return rng.exponential(s / 3, n)
    return rng.gamma(2.0, s / 6, n)


def _delay(truth: ChannelTruth, snr_db: np.ndarray, bits: int, jitter: np.ndarray) -> np.ndarray:
    snr = 10 ** (np.maximum(snr_db, truth.snr_min_db) / 10)
    return truth.tau0_s + bits / (truth.rate_hz * np.log2(1 + snr)) + jitter


def generate(truth: ChannelTruth, n: int, seed: int, distance_m: np.ndarray | None = None) -> Measurements:
    """n data messages, one per dt_s; each answers a request sent at the same time.
    distance_m: a given distance profile (another draw of the same run's fading and bursts)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * truth.dt_s
    d = _distance(truth, t, rng)
    if distance_m is not None:
        d = np.asarray(distance_m, dtype=float)
    mean = truth.c0_db - 10 * truth.path_loss_exponent * np.log10(np.maximum(d, 1.0))
    small, shadow = _fading_parts(truth, n, rng)
    snr = mean + (small if shadow is None else small + shadow)
    bad = np.zeros(n, dtype=bool)
    state = False
    u = rng.random(n)
    for i in range(n):
        p = truth.p_bad_to_good if state else truth.p_good_to_bad
        if u[i] < p:
            state = not state
        bad[i] = state
    delivered = (~bad) & (snr >= truth.snr_min_db)
    delay = _delay(truth, snr, truth.bits_data, _jitter(truth, n, rng))
    # the request sees the same mean channel, its own small-scale fade and jitter
    small_req, shadow_req = _fading_parts(truth, n, rng)
    snr_req = mean + (small_req if shadow_req is None else small_req + shadow_req)
    req = _delay(truth, snr_req, truth.bits_request, _jitter(truth, n, rng))
    req_ok = snr_req >= truth.snr_min_db
    ok = delivered & req_ok
    return Measurements(t, d, ok, np.where(ok, snr, np.nan), np.where(ok, delay, np.nan),
                        np.where(ok, req + delay, np.nan), mean, bad, shadow, shadow_req)


def loss_runs(delivered: np.ndarray) -> list[tuple[int, int]]:
    """(index of the first loss, length) of every run of consecutive losses."""
    runs, start = [], None
    for i, ok in enumerate(delivered):
        if not ok and start is None:
            start = i
        elif ok and start is not None:
            runs.append((start, i - start))
            start = None
    if start is not None:
        runs.append((start, len(delivered) - start))
    return runs


@dataclass(frozen=True)
class Score:
    n_delivered: int
    tau_coverage: float
    tau_tightness: float  # median tau_max / true delay over delivered messages
    const_bound_s: float  # best constant bound in hindsight at the same coverage
    const_tightness: float
    tau_inf_share: float  # share of messages with no finite delay bound (predicted outage)
    delta_coverage: float | None  # share of loss runs no longer than the delta_max issued before
    delta_median: float  # median finite delta_max issued
    true_run_quantile: float  # the truth's run-length quantile at the confidence
    runs: int
    delay_span: float  # q90 / q10 of the noiseless delay over the run: how much the distance matters
    oracle_tightness: float  # median q / true delay, q the truth's conditional quantile given the mean SNR
    true_run_cond_median: float  # median over messages of the truth's run quantile near their mean SNR


def _upper_q(lens: list[int] | np.ndarray, confidence: float) -> float:
    lens = sorted(lens)
    if not lens:
        return 0.0
    return float(lens[min(len(lens) - 1, math.ceil(confidence * len(lens)) - 1)])


REPLICAS = 4


def true_runs(truth: ChannelTruth, m: Measurements, seed: int) -> tuple[list[int], list[float]]:
    """The complete loss runs (length, mean SNR at their start) of REPLICAS independent draws
    of the same run: the same distance profile, fresh fading, bursts and jitter."""
    lens, where = [], []
    for r in range(REPLICAS):
        rep = generate(truth, len(m), seed + 7919 * (r + 1), distance_m=m.distance_m)
        for s, k in loss_runs(rep.delivered):
            if s + k < len(m):
                lens.append(k)
                where.append(float(rep.mean_snr_db[s]))
    return lens, where


def true_run_quantile(truth: ChannelTruth, m: Measurements, confidence: float, seed: int,
                      runs: tuple[list[int], list[float]] | None = None) -> float:
    """The run-length quantile of this run's channel over all its complete runs."""
    return _upper_q((runs or true_runs(truth, m, seed))[0], confidence)


def true_run_conditional(truth: ChannelTruth, m: Measurements, confidence: float, seed: int,
                         runs: tuple[list[int], list[float]] | None = None,
                         bin_db: float = 2.0) -> np.ndarray:
    """Per message, the truth's run-length quantile over the runs that started at a mean SNR
    within the same bin_db bin (the distance-conditional target of delta_max(t))."""
    lens, where = runs or true_runs(truth, m, seed)
    if not lens:
        return np.zeros(len(m))
    b = np.floor(np.asarray(where) / bin_db)
    lens_a = np.asarray(lens)
    q = {k: _upper_q(lens_a[b == k], confidence) for k in np.unique(b)}
    allq = _upper_q(lens, confidence)
    return np.array([q.get(k, allq) for k in np.floor(m.mean_snr_db / bin_db)])


def oracle_tau(truth: ChannelTruth, mean_snr_db: np.ndarray, confidence: float, samples: int = 40_000,
               seed: int = 0) -> np.ndarray:
    """The truth's own delay quantile at the confidence for a decoded message, given its mean
    SNR (the fading and jitter laws known, the current shadowing state not): the tightest a
    calibrated bound of the paper's form can be. Sampled i.i.d., on a 0.1 dB grid."""
    rng = np.random.default_rng(seed + 104729)
    iid = ChannelTruth(**{**truth.to_dict(), "shadow_corr_s": 1e-9})
    fade, jit = _fading_db(iid, samples, rng), _jitter(truth, samples, rng)
    lo, hi = math.floor(float(np.min(mean_snr_db)) * 10) / 10, math.ceil(float(np.max(mean_snr_db)) * 10) / 10
    grid = np.arange(lo, hi + 0.1, 0.1)
    q = np.full(len(grid), np.nan)
    for i, g in enumerate(grid):
        snr = g + fade
        ok = snr >= truth.snr_min_db
        if ok.sum() >= 50:
            q[i] = np.quantile(_delay(truth, snr[ok], truth.bits_data, jit[ok]), confidence)
    good = np.isfinite(q)
    if not good.any():
        return np.full(len(mean_snr_db), np.nan)
    return np.interp(mean_snr_db, grid[good], q[good])


def score(truth: ChannelTruth, m: Measurements, estimator, *, use: str = "delay",
          confidence: float = 0.999, seed: int = 0) -> Score:
    """Run `estimator` (a NetworkEstimator) over m, each bound issued before its message.

    use: "delay" (one-way delays and SNR), "rtt" (round trips and SNR) or "nosnr" (one-way
    delays only). The estimator never sees the truth columns."""
    n = len(m)
    tau = np.full(n, np.nan)
    delta = np.full(n, np.nan)
    prev_d, prev_t = float(m.distance_m[0]), float(m.t_s[0])
    for i in range(n):
        t, d = float(m.t_s[i]), float(m.distance_m[i])
        b = estimator.bounds(prev_d, lookahead_s=max(t - prev_t, 0.0))
        tau[i], delta[i] = b.tau_max_s, b.delta_max
        if m.delivered[i]:
            snr = None if use == "nosnr" else float(m.snr_db[i])
            if use == "rtt":
                estimator.delivered(t, d, snr, rtt_s=float(m.rtt_s[i]))
            else:
                estimator.delivered(t, d, snr, delay_s=float(m.delay_s[i]))
        else:
            estimator.lost(t, d)
        prev_d, prev_t = d, t
    ok = m.delivered
    true = m.delay_s[ok]
    cov = float(np.mean(true <= tau[ok])) if ok.any() else 1.0
    ratio = tau[ok] / true
    srt = np.sort(true)
    const = float(srt[min(len(srt) - 1, max(math.ceil(cov * len(srt)) - 1, 0))]) if len(srt) else math.nan
    runs = loss_runs(ok)
    done = [(s, r) for s, r in runs if s + r < n]
    dcov = float(np.mean([r <= delta[s] for s, r in done])) if done else None
    fin = delta[np.isfinite(delta)]
    clean = _delay(truth, m.mean_snr_db, truth.bits_data, np.zeros(n))
    span = float(np.percentile(clean, 90) / np.percentile(clean, 10))
    orc = oracle_tau(truth, m.mean_snr_db[ok], confidence, seed=seed) / true if len(true) else np.array([])
    truth_runs = true_runs(truth, m, seed)
    cond = true_run_conditional(truth, m, confidence, seed, truth_runs)
    return Score(int(ok.sum()), cov, float(np.median(ratio)) if len(ratio) else math.nan, const,
                 float(np.median(const / true)) if len(true) else math.nan,
                 float(np.mean(~np.isfinite(tau))), dcov, float(np.median(fin)) if len(fin) else math.inf,
                 true_run_quantile(truth, m, confidence, seed, truth_runs), len(done), span,
                 float(np.median(orc)) if len(orc) else math.nan, float(np.median(cond)))


# ---------------------------------------------------------------- the conditional run truth
# delta_max(t) bounds the length of a loss run that would start at the next message, given what
# is known when it is issued: the distance profile and, on a shadowed channel, the fade state the
# delivered messages' SNRs show. Its truth is that run's (1 - alpha) quantile under the channel's
# own law, per message, not the quantile of all runs pooled (true_run_quantile), which mixes runs
# far out or into outages with runs near the leader (session 12: channel 16 pooled 1229 against
# a distance-conditional 30).
RUN_TRUTH_MAX_STEPS = 500  # a run still open with probability > alpha after this many: inf (an outage)
RUN_TRUTH_GRID_DB = 0.01  # the one-leg fade-loss chance is tabulated on this grid of margins


def _leg_loss_fn(truth: ChannelTruth):
    """The chance that one leg's small-scale fade takes a message below the decoding threshold,
    as a function of its margin x = mean SNR + shadowing - threshold (dB): exact where there is
    no shadowing to average over, tabulated on RUN_TRUTH_GRID_DB otherwise."""
    from scipy import stats
    if truth.fading == "lognormal":
        return lambda x: (np.asarray(x) < 0.0).astype(float)
    k = truth.rician_k
    dist = stats.ncx2(df=2, nc=2 * k, scale=1.0 / (2 * (k + 1))) if k > 0 else stats.expon()
    if truth.shadow_sd_db <= 0:
        return lambda x: dist.cdf(10.0 ** (-np.asarray(x) / 10.0))
    grid = np.arange(-80.0, 100.0 + RUN_TRUTH_GRID_DB, RUN_TRUTH_GRID_DB)
    table = dist.cdf(10.0 ** (-grid / 10.0))
    return lambda x: np.interp(x, grid, table)


def _iid_run_quantiles(truth: ChannelTruth, m: Measurements, confidence: float, every: int,
                       max_steps: int, at: np.ndarray | None = None) -> np.ndarray:
    """Without shadowing, exact: a message is lost when the Gilbert-Elliott chain is bad or its
    data or its request fades below the threshold (i.i.d. fades, both legs), so P(L >= k | a run
    starts at i) is a forward recursion over the chain's two states."""
    alpha = 1.0 - confidence
    p = _leg_loss_fn(truth)(m.mean_snr_db - truth.snr_min_db)
    f = 1.0 - (1.0 - p) ** 2  # data or request faded: lost in the good state
    n = len(m)
    g2b, b2g = truth.p_good_to_bad, truth.p_bad_to_good
    starts = np.arange(1, n, every) if at is None else np.asarray(at, dtype=np.int64)
    # after a delivery the chain is good; the first loss: good and faded, or turned bad
    vg, vb = (1.0 - g2b) * f[starts], np.full(len(starts), g2b)
    z = vg + vb
    vg, vb = vg / z, vb / z
    q = np.full(len(starts), np.inf)
    open_ = np.ones(len(starts), dtype=bool)
    for step in range(1, max_steps):
        idx = starts + step
        inside = idx < n
        fi = np.where(inside, f[np.minimum(idx, n - 1)], 1.0)
        vg, vb = (vg * (1.0 - g2b) + vb * b2g) * fi, vg * g2b + vb * (1.0 - b2g)
        tail = vg + vb  # P(L >= step + 1)
        done = open_ & inside & (tail <= alpha)
        q[done] = step
        open_ &= ~done
        q[open_ & ~inside] = np.nan  # the data ended first: unknown, not counted
        open_ &= inside
        if not open_.any():
            break
    out = np.full(n, np.nan)
    out[starts] = q
    return out


RUN_TRUTH_HALF_SD = 4.5  # the shadow grid spans this many standard deviations either side of 0
RUN_TRUTH_CELLS_PER_STEP = 1.0  # grid cells per standard deviation of the shadow's one-step innovation
# (2.5 per sd and 5 sd either side: the same quantiles within 1-6 %, 3-40x the CPU time)


def _shadow_grid(a: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(cell edges, cell centres, transition matrix K[j, l] = P(z' in cell l | z = centre j)) of
    the standardised AR(1) shadow z' = a z + sqrt(1 - a^2) e on a grid of RUN_TRUTH_HALF_SD
    either side, cells RUN_TRUTH_CELLS_PER_STEP per innovation sd (at most 0.25 wide); the
    mass beyond the grid goes to its end cells."""
    from scipy.special import ndtr
    sig = math.sqrt(1.0 - a * a)
    h = min(sig / RUN_TRUTH_CELLS_PER_STEP, 0.25)
    cells = int(math.ceil(2 * RUN_TRUTH_HALF_SD / h))
    edges = np.linspace(-RUN_TRUTH_HALF_SD, RUN_TRUTH_HALF_SD, cells + 1)
    mid = 0.5 * (edges[1:] + edges[:-1])
    e = edges.copy()
    e[0], e[-1] = -np.inf, np.inf
    cdf = ndtr((e[None, :] - a * mid[:, None]) / sig)
    return edges, mid, np.diff(cdf, axis=1)


def _cell_masses(edges: np.ndarray, mean: np.ndarray, sd: float) -> np.ndarray:
    """P(z in each cell) for z ~ N(mean, sd^2) per row (the end cells take the tails)."""
    from scipy.special import ndtr
    e = edges.copy()
    e[0], e[-1] = -np.inf, np.inf
    return np.diff(ndtr((e[None, :] - np.asarray(mean)[:, None]) / sd), axis=1)


def _cell_loss(truth: ChannelTruth, leg, edges: np.ndarray, mid: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Per row of margins x (line - threshold, dB) and per shadow cell, one leg's loss chance:
    log-normal, the share of the cell whose shadow is below -x (uniform within the cell);
    with small-scale fading, its loss chance at the cell's centre."""
    sd = truth.shadow_sd_db
    if truth.fading == "lognormal":
        lo, hi = edges[:-1], edges[1:]
        return np.clip((-np.asarray(x)[:, None] / sd - lo[None, :]) / (hi - lo)[None, :], 0.0, 1.0)
    return leg(np.asarray(x)[:, None] + sd * mid[None, :])


def conditional_run_quantiles(truth: ChannelTruth, m: Measurements, confidence: float, *,
                              given: str = "shadow", every: int = 5,
                              max_steps: int = RUN_TRUTH_MAX_STEPS, chunk: int = 64,
                              at: np.ndarray | None = None) -> np.ndarray:
    """Per message i (every `every`-th from 1, or the indices `at` (>= 1); nan elsewhere), the
    (1 - alpha) quantile of the length of a loss run that starts at i (message i - 1 delivered,
    i lost), given the distance profile m.distance_m and, with given="shadow", the data leg's
    exact shadowing state at i - 1 (what the delivered SNRs show; more exactly than an estimator
    sees it). The request leg's
    shadowing is never seen by the estimator and is averaged over; given="distance" averages over
    the data leg's too. inf: the run is still open with probability > alpha after max_steps (an
    outage: its length is set by when the distance comes back); nan: the data end first.

    Without shadowing exact (the Gilbert-Elliott forward recursion with the fades' loss chance).
    With it, the same forward recursion over the joint state (chain state, data shadow, request
    shadow), the two shadows on a grid (_shadow_grid; a Monte Carlo over shadow paths was tried
    first and was biased low by 25 % at 64000 paths on a log-normal channel: the 0.999 tail of a
    run in a deep shadow is a rare path): P(L >= k + 1 | start at i) = P(lost i..i+k | delivered
    at i - 1, state) / P(lost i | ...), the previous delivery weighing the unseen states."""
    if m.shadow_db is None or truth.shadow_sd_db <= 0:
        return _iid_run_quantiles(truth, m, confidence, every, max_steps, at)
    if given not in ("shadow", "distance"):
        raise ValueError(f"given must be 'shadow' or 'distance', not {given!r}")
    alpha = 1.0 - confidence
    leg = _leg_loss_fn(truth)
    n = len(m)
    a = math.exp(-truth.dt_s / truth.shadow_corr_s)
    sd = truth.shadow_sd_db
    sig = math.sqrt(1.0 - a * a)
    edges, mid, kern = _shadow_grid(a)
    stat = _cell_masses(edges, np.zeros(1), 1.0)[0]  # the stationary N(0, 1)
    g2b, b2g = truth.p_good_to_bad, truth.p_bad_to_good
    x_mean = m.mean_snr_db - truth.snr_min_db  # the line's margin per message
    starts_all = np.arange(1, n, every) if at is None else np.asarray(at, dtype=np.int64)
    out = np.full(n, np.nan)
    for c0 in range(0, len(starts_all), chunk):
        st = starts_all[c0:c0 + chunk]
        c = len(st)
        # the unseen request shadow at i - 1: stationary, weighed by its decoding then; at i
        lp = _cell_loss(truth, leg, edges, mid, x_mean[st - 1])
        req = (stat[None, :] * (1.0 - lp)) @ kern
        if given == "shadow":  # the data shadow at i - 1 known: its transition from the value
            dat = _cell_masses(edges, a * m.shadow_db[st - 1] / sd, sig)
        else:
            dat = req.copy()
        loss = _cell_loss(truth, leg, edges, mid, x_mean[st])
        # f[l, m] = the good state's loss chance, data shadow in cell l, request in m
        f = 1.0 - (1.0 - loss)[:, :, None] * (1.0 - loss)[:, None, :]
        mass = dat[:, :, None] * req[:, None, :]
        vg, vb = (1.0 - g2b) * mass * f, g2b * mass
        den = (vg + vb).sum(axis=(1, 2))
        q = np.full(c, np.inf)
        q[den <= 0.0] = np.nan
        rows = np.nonzero(den > 0.0)[0]
        vg, vb = vg[rows], vb[rows]
        cells = len(mid)
        for step in range(1, max_steps):
            if not len(rows):
                break
            idx = st[rows] + step
            inside = idx < n
            # the transition of both shadows (the grid's states are symmetric in the two legs,
            # and f is too: the transposed product K' X K, one right multiply at a time)
            tg = np.swapaxes((vg.reshape(-1, cells) @ kern).reshape(vg.shape), 1, 2)
            tg = (np.ascontiguousarray(tg).reshape(-1, cells) @ kern).reshape(vg.shape)
            tb = np.swapaxes((vb.reshape(-1, cells) @ kern).reshape(vb.shape), 1, 2)
            tb = (np.ascontiguousarray(tb).reshape(-1, cells) @ kern).reshape(vb.shape)
            loss = _cell_loss(truth, leg, edges, mid, x_mean[np.minimum(idx, n - 1)])
            f = 1.0 - (1.0 - loss)[:, :, None] * (1.0 - loss)[:, None, :]
            vg = (tg * (1.0 - g2b) + tb * b2g) * f
            vb = tg * g2b + tb * (1.0 - b2g)
            tail = (vg + vb).sum(axis=(1, 2)) / den[rows]  # P(L >= step + 1)
            done = inside & (tail <= alpha)
            q[rows[done]] = step
            q[rows[~inside]] = np.nan
            keep = inside & ~done
            if not keep.all():
                rows, vg, vb = rows[keep], vg[keep], vb[keep]
        out[st] = q
    return out
