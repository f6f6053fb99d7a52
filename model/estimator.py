"""Network estimator N: upper bounds tau_max(t) and delta_max(t) learned from measurements.

Everything the bounds use is learned from the data; the radio spec, where given, is only
the prior (and the fallback before there are data). Parts (proofs/README.md section 7):

1. SNR line (filterpy's KalmanFilter, through the Kalman2 adapter): the
   mean faded SNR in dB follows log-distance path loss, SNR(d) = c0 - c1 * 10 log10 d,
   x = [c0, c1] a slowly drifting state; H = [1, -10 log10 d] is linear in x, so the plain
   Kalman filter is exact. Its measurement variance is learned from the innovations.
2. Delay map (a second Kalman2, a recursive least-squares fit): a transfer of
   b bits over `legs` hops takes y = legs * tau_0 + b * k * x(SNR) + jitter, x(SNR) =
   1 / log2(1 + SNR): the paper's tau = tau_c + bits / (eta B log2(1 + SNR)) with tau_0 and
   k = 1 / (eta B) unknown. One-way delays (shared clock): legs = 1; round trips (request and
   reply, both seeing the same SNR): legs = 2. Without SNR measurements the map falls back to
   delay-only, log10 of the distance as the covariate; its bound is the fit plus the larger
   of the conformal (1 - alpha) residual quantiles over all messages and over those near the
   distance, the residuals re-taken against the current fit.
3. Joint fading + jitter tail: per delivered message its fade f_i (SNR minus the line) and
   its delay residual j_i against the current fits; at the look-ahead distance d,
   tau_max = tau_0 + Q_{1-alpha}{bits k x(max(line(d) - z sd_rel + f_i, floor)) + j_i} + z sd_rel,map,
   the sd's of the fits' errors relative to the pairs' mean (a common error is in f_i, j_i
   already), Q the conformal order statistic (rank ceil((n + 1)(1 - alpha))): it covers a new
   exchangeable message with probability >= 1 - alpha whatever the fading and jitter laws.
   Before n >= 1/alpha - 1 the tail is extrapolated with an exponential tail from the
   median and the extreme (exact for the Rician lower tail in dB, not guaranteed beyond).
   From there the rank is dithered between the two order statistics around (n + 1)(1 - alpha)
   (exact level alpha on average, _dithered_upper), and where nearly every pair is from no
   farther than the query, the pairs it could not decode are dropped, not clamped (_decoded_tail).
   Where the SNR and the distance explain nothing of the delay, the dithered rank of the one-way
   delays themselves answers instead (const_bound), chosen on the past scored queries (_choose_const).
4. Outages: where under 10 % of the messages are expected to be decoded at the look-ahead
   distance (the fades seen against the decoding threshold, or the share lost near that
   distance), there is no finite delay bound: tau_max = delta_max = inf, `Bounds.reason` says why.
5. Loss runs: delta_max = max(the geometric-tail run bound (run_tail_bound: peaks over a
   threshold, Beta-predictive) over the runs that started near the look-ahead distance, the
   same over those that started there or nearer (far outages do not inflate a nearer bound),
   ceil(ln alpha / ln c), c the run's continuation chance: the per-bin P(lost | lost) or the
   Gaussian-copula continuation of a correlated fade, correlated_continuation(p, rho), p the
   loss chance at the look-ahead distance, rho the fades' lag-1 correlation); before 3 runs
   the Beta-predictive Gilbert-Elliott run tail (prior from the spec's p_bad_to_good, else
   uniform). An outage predicted there sets Bounds.undecodable (model/rules.py acts on it).
   The run bound is exact with few runs (model/loss_runs.py: the scale-invariant predictive).
   A run that reaches a predicted outage (_outage_here) lasts as long as the outage, not a
   loss count: it is kept out of the finite samples, and where such runs are more than alpha
   of the runs that started near the look-ahead distance, delta_max = inf with the reason.
6. Bursts conditioned on decoding (model/burst_model.py): where it fits, delta_max is instead the
   posterior run quantile of a Gilbert-Elliott chain whose good state loses with a per-distance
   chance f(d) (EM online over the runs between deliveries; f >= 1 - (1 - p)^nu from the SNR model
   at the run's far end); (5) is its fallback where the chain misfits or is not fitted yet.
   Without SNR the chain only raises (5) (GE_NOSNR_THIN, off: only where few runs started near d).
7. Loss runs in a shadow (model/shadow_runs.py): where the fades are correlated, delta_max is at
   least the run bound over the past runs that started at a fade margin (SNR line + predicted
   fade - threshold) just below the next message's: long in a deep shadow, tight outside one.
   Below the deepest run starts it extrapolates (model/margin_runs.py), and it follows the
   distance's drift over the run (_shadow_along_trend); runs into a predicted outage join its pool.
8. Losses the measured SNR cannot explain (model/hidden_leg.py): the exchange is lost when the
   data leg or an unobserved one (the request; or a burst) fails. Where the fades are correlated,
   delta_max is at least the bound of the runs that started at a clear data margin (the hidden
   part's runs, their start rate with a posterior) at alpha / w(x), w the chance that a run now is
   the hidden part's, and of the data leg's runs mirrored onto the unobserved leg (_hidden_raise).
   In (5) the loss chance from the fades is 1 - (1 - p)^nu, nu the legs fitted from the loss
   shares by distance (_fit_legs), taken again at the run's far end along the trend.
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import KalmanFilter
from scipy import special, stats

from .burst_model import BurstModel
from .delay_map import IsotonicDelayMap
from .fade_predictor import FADE_MIN_PAIRS, FadePredictor
from .hidden_leg import HiddenLeg
from .loss_runs import run_tail_bound
from .radio import RadioSpec
from .shadow_runs import POOL_MIN as SHADOW_POOL_MIN
from .shadow_runs import ShadowRuns

__all__ = ["EstimatorSettings", "NetworkEstimator", "Bounds", "SortedWindow", "Kalman2", "top_layers",
           "x_of_snr", "run_tail_bound", "correlated_continuation", "const_bound"]

SNR_ABSURD_DB = 200.0
SNR_GATED = "snr_db implausibly good (outlier gate)"  # a rejection's reason (delivered)
DELAY_ABSURD_S = 3600.0
DISTANCE_ABSURD_M = 1e7
LOSS_BINS = 160  # 1 m .. 10^8 m in 0.05-decade bins
OUTAGE_LOSS_RATE = 0.9  # where at least this share is (expected to be) lost: an outage, no finite bound
PAIR_REFRESH = 16  # the joint tail is recomputed at most every this many new messages
PAIR_REFRESH_SLOW = 4  # ... once the calibration window is full, every this many PAIR_REFRESH
# (beyond the farthest distance the sets hold: every PAIR_REFRESH still)
RUN_BINS_NEAR = 2  # loss runs that started within this many 0.05-decade bins count as near
RUN_MIN_NEAR = 10  # fewer near runs than this: the runs of the next farther bins are added
RUN_MIN_WIDEN = 30  # ... the next farther bins, nearest first, until this many runs
ISO_MIN_PAIRS = 400  # one-way pairs before the isotonic delay map is used beside the parametric one
ISO_LACK_OF_FIT = 1.1  # the parametric residual variance over the isotonic's beyond which it misfits
ISO_USE = True
ISO_REFIT = 8  # the isotonic map is refitted every this many pair refreshes (PAIR_REFRESH messages each)
ISO_MODE = "min"  # "param": the parametric map only (for comparison in the bench)
ISO_HOLDOUT = 1000  # pairs held out of the calibration window: the isotonic map is fitted and chosen on them
PAIR_WINDOW_MIN = 2000  # the calibration window of the joint tail holds max(this, 2 / alpha) pairs
FADE_USE = True  # condition the joint tail on the recent fades (model/fade_predictor.py)
TREND_WEIGHT = 0.05  # the look-ahead's weight on the latest change of the distance rate
TREND_SIGMA = 4.0  # spreads of the rate's change added to the last rate
TREND_MIN = 20  # rate changes before the trend replaces 1.5 x the fastest rate seen
GATE_RESET = 10  # this many pessimistic gated measurements in a row: a real change, accept
GE_USE = True  # delta_max from the fitted burst model (model/burst_model.py) where it fits
GE_RHO_MAX = 0.3  # fades correlated more than this (upper bound, lag 1): the i.i.d.-fade model misfits
GE_BIN_DECADES = 0.01  # the burst model's distance bins (finer than LOSS_BINS': a frontier's f rises fast)
GE_BINS = 800  # 1 m .. 10^8 m
GE_NU_RANGE = (0.5, 4.0)  # the decodes a delivery needs (1 - f = P(decode)^nu), clipped to this
SHADOW_USE = True  # delta_max at least the run bound conditioned on the fade state (model/shadow_runs.py)
# without SNR the chain raises delta_max only where the runs near d are too few: OFF, refuted on the
# held-out bench range (channel 417, no SNR: coverage 0.9936 -> 0.9851; proofs/README.md section 7)
GE_NOSNR_THIN = False
# the joint tail's rank dithered between the two order statistics around (n + 1)(1 - alpha): the
# level is then exactly alpha on average over the refreshes, not 1 / (n + 1) below it
# (_dithered_upper; proofs/README.md section 7, session 9)
TAU_DITHER = True
GOLDEN = 0.6180339887498949  # the dither's low-discrepancy sequence: frac(epoch * GOLDEN)
# the joint tail conditioned on decoding where it can be (_decoded_tail): the pairs from no farther
# than the query, those a message at the query's line could not decode dropped, not clamped
TAU_DECODED = True
DECODED_NEAR_SHARE = 0.9  # ... where at least this share of the window's pairs is from no farther
# the SNR floor (the lowest SNR a decoded message may have) taken at min(alpha, 0.001) / 2 of the
# decoded SNRs, not at alpha / 2: the same at 0.999, lower at 0.9-0.99 (False: the old floor, bench)
FLOOR_ALPHA_MAX = True
# the fade-state pool holds the runs that ran into a predicted outage too (the deepest starts, the
# longest runs: leaving them out can only shorten the pool at a low margin; proofs/README.md section 7)
SHADOW_OUTAGE_RUNS = True
# the fade-state bound follows the distance trend over the run (_shadow_along_trend)
SHADOW_TREND = True
SHADOW_TREND_BELOW_DB = 3.0  # ... down to at most this far below the deepest run start seen
# delta_max at least the bound of the loss runs the measured SNR cannot explain (an unobserved leg
# or a burst: runs started at a clear data margin; model/hidden_leg.py, proofs/README.md section 7)
HIDDEN_USE = True
# the model-free loss chance at the look-ahead distance counts the unobserved leg: 1 - (1 - p)^nu, p
# the measured leg's fade-loss chance, nu fitted from the loss shares by distance (_fit_legs), and
# taken again at the run's far end along the distance trend (_legs_along_trend)
LEGS_USE = True
LEGS_NU_RANGE = (1.0, 4.0)  # nu: the exchange needs at least the measured leg's decode
LEGS_MIN_TOTAL = 20  # a loss bin enters the fit of nu with at least this many messages
# session 12 (issue 12 item 3, tightness): the Gaussian-copula continuation only where the fade-state
# run bound (model/shadow_runs.py) has no answer at the margin or at a frontier (_shadow_answers);
# off: everywhere (session 11)
CORR_CONT_THIN = True
# before the decoded SNRs are enough for the floor's rank (n < 2 / alpha_floor), the floor is at
# least the extrapolation from the FLOOR_TAIL_M lowest decoded SNRs (an exponential lower tail, the
# exact predictive of its scale: _lower_tail_floor), not only the median's: a decoding threshold is
# a hard cutoff at the lowest SNRs, of which the median's spread says nothing (session 10)
FLOOR_TAIL = True
FLOOR_TAIL_M = 20
# ... and from 2 FLOOR_TAIL_M decoded SNRs on, the floor before its rank exists is the lowest decoded
# SNR itself (session 12): a new decoded SNR falls below the lowest of n with probability at most
# 1 / (n + 1) whatever the law (distribution-free), and even then it costs a miss only by the air
# time between the two SNRs; the exponential extrapolation put the floor dB under a hard decoding
# threshold, and the pairs clamped to it (a Rayleigh fade at a line near the threshold) set the
# warm-up's bound (bench phase mode: seed 608 warm-up median 4.51 -> 3.09 x the delay, 616 2.70 -> 1.82)
FLOOR_MIN = True
# ... where at least this many decoded SNRs came from no nearer than the query's distance (their
# lines no higher: each is stochastically below a decoded SNR at the query, so a new one falls below
# their lowest with probability at most 1 / (FLOOR_MIN_FAR + 1)); elsewhere (a sweep out's frontier,
# an out-and-back's first way out) the extrapolation as before: unguarded, bench seed 103's coverage
# fell 0.9998 -> 0.9980 and a way out (test seed 15) missed 5 times in 1,000 messages, all beyond
# the farthest distance decoded before
FLOOR_MIN_FAR = 2 * FLOOR_TAIL_M
# a too-good SNR innovation enters the learned measurement variance clipped at this many of its
# standard deviations (a one-sided Huber update; fades count in full): garbage rows before the
# outlier gate exists (the first 3) must not widen the gate for good (session 12, issue 12 item 7)
SNR_VAR_CLIP = 3.0
SNR_GATE_WARM = 30  # ... and the gate reads at most the prior variance for this many accepted SNRs
# the delay-only fallback (_const_choice): where the SNR and the distance explain nothing of the
# delay (i.i.d. or slowly varying channels), the model's bound loses to a constant by its margins;
# then tau_max is the dithered conformal (1 - alpha) quantile of the window's one-way delays
# themselves. Chosen, per refresh, where over the latest CONST_TRACK scored messages its median
# bound / delay was below the model's and it missed no more often (both bounds issued before each
# message, past data only), and not beyond the farthest distance the window holds. Session 11.
CONST_USE = True
CONST_TRACK = 1000  # the latest scored messages the choice is made on
CONST_MIN = 200  # ... at least this many before the fallback may be chosen
CONST_MARGIN = 1.0  # chosen where its median bound / delay is under this times the model's
# never beyond the farthest distance the window holds (a sweep out's frontier: its delays are not
# exchangeable with the window's; off, bench seeds 5, 14, 17, 21: coverage 0.9954 -> 0.9946,
# 0.9994 -> 0.9983, 0.9998 -> 0.9980, 0.9998 -> 0.9975, for tightness 1.199 -> 1.174 on seed 9)
CONST_FRONTIER = True
CONST_LOW_REL = 0.2  # delays under this share of the window's CONST_CUT_TOP-th largest are not counted
CONST_CUT_TOP = 10  # ... (not the largest: one absurdly slow row would cut every delay)


@dataclass(frozen=True)
class EstimatorSettings:
    confidence: float = 0.999
    lookahead_s: float = 1.0
    delta_max_cap: int = 10_000  # finite bounds are capped here (inf where an outage is predicted)
    prior_c0_db: float | None = None  # None: from the radio's nominal link budget
    prior_c1: float | None = None  # None: the radio's nominal path-loss exponent
    prior_sd_c0_db: float = 6.0
    prior_sd_c1: float = 0.5
    drift_c0_db_per_sqrt_s: float = 0.3
    outlier_sigma: float = 6.0
    window: int = 0  # residual window; 0: max(4000, 4 / alpha)


@dataclass(frozen=True)
class Bounds:
    tau_max_s: float  # inf: no finite bound (decoding not expected at the look-ahead distance)
    delta_max: float  # an integer, or inf
    snr_low_db: float
    reason: str = ""
    # an outage is predicted at the look-ahead distance: no message is expected to be decoded
    # (tau_max = delta_max = inf); the follower acts on it (model/rules.py refresh_bounds)
    undecodable: bool = False


def x_of_snr(snr_db: float) -> float:
    """1 / log2(1 + SNR): air time per bit per unit rate (decreasing in SNR)."""
    s = min(max(snr_db, -30.0), 60.0)
    return 1.0 / math.log2(1.0 + 10.0 ** (s / 10.0))


class SortedWindow:
    """The last `size` values, kept sorted: O(log n) rank queries, O(n) memmove inserts."""

    def __init__(self, size: int) -> None:
        self.size = size
        self.fifo: deque[float] = deque()
        self.sorted: list[float] = []

    def __len__(self) -> int:
        return len(self.sorted)

    def add(self, v: float) -> None:
        self.fifo.append(v)
        bisect.insort(self.sorted, v)
        if len(self.fifo) > self.size:
            old = self.fifo.popleft()
            del self.sorted[bisect.bisect_left(self.sorted, old)]

    def upper(self, a: float) -> float | None:
        """A value a new exchangeable draw exceeds with probability <= a (None: no data)."""
        n = len(self.sorted)
        if n < 3:
            return None
        k = math.ceil((n + 1) * (1.0 - a))
        if k <= n:
            return self.sorted[k - 1]
        med, top = self.sorted[n // 2], self.sorted[-1]
        return med + (top - med) * math.log(0.5 / a) / math.log((n + 1) / 2.0)

    def lower(self, a: float) -> float | None:
        n = len(self.sorted)
        if n < 3:
            return None
        k = math.floor((n + 1) * a)
        if k >= 1:
            return self.sorted[k - 1]
        med, bot = self.sorted[n // 2], self.sorted[0]
        return med - (med - bot) * math.log(0.5 / a) / math.log((n + 1) / 2.0)

    def cdf_conservative(self, x: float) -> float:
        """(#{v < x} + 1) / (n + 1): an upper bound on P(V < x) for a new draw."""
        n = len(self.sorted)
        return (bisect.bisect_left(self.sorted, x) + 1) / (n + 1)


def _inverse_1x1(s: np.ndarray) -> np.ndarray:
    """The inverse of a 1 x 1 matrix (Kalman2's innovation covariance): its reciprocal."""
    return 1.0 / s


class Kalman2:
    """filterpy's KalmanFilter with two random-walk states (F = I) and one scalar measurement
    z = h0 x0 + h1 x1 + v, v ~ N(0, r): the estimator is built on filterpy (the user's named
    dependency); this adapter only gives the scalar views the bounds read (x0, x1, p00, p01,
    p11) and passes H and R per update, since both change with every message."""

    __slots__ = ("kf", "_h", "_r", "_q", "_z", "x0", "x1", "p00", "p01", "p11")

    def __init__(self, x: tuple[float, float], sd: tuple[float, float]) -> None:
        kf = KalmanFilter(dim_x=2, dim_z=1)
        kf.x = np.array([[float(x[0])], [float(x[1])]])
        kf.P = np.diag([float(sd[0]) ** 2, float(sd[1]) ** 2])
        kf.F = np.eye(2)
        # S = H P H^T + R is 1 x 1: filterpy's documented `inv` hook takes its reciprocal
        # (numpy.linalg.inv's LAPACK call on a 1 x 1 matrix was a third of the update's cost)
        kf.inv = _inverse_1x1
        self.kf = kf
        self._h = np.zeros((1, 2))
        self._r = np.zeros((1, 1))
        self._q = np.zeros((2, 2))
        self._z = np.zeros((1, 1))
        self._sync()

    def _sync(self) -> None:
        """The scalar views (x0, x1, p00, p01, p11), read once after each predict and update:
        the bounds read them many times per query, and numpy element reads cost a microsecond
        each (the same float64 values, so the same arithmetic)."""
        x, P = self.kf.x, self.kf.P
        self.x0, self.x1 = float(x[0, 0]), float(x[1, 0])
        self.p00, self.p01, self.p11 = float(P[0, 0]), float(P[0, 1]), float(P[1, 1])

    def predict(self, q0: float, q1: float) -> None:
        self._q[0, 0], self._q[1, 1] = q0, q1
        self.kf.predict(Q=self._q)
        self._sync()

    def mean_sd(self, h0: float, h1: float) -> tuple[float, float]:
        """h x and sqrt(h P h^T): the predicted measurement and its standard deviation."""
        var = h0 * h0 * self.p00 + 2.0 * h0 * h1 * self.p01 + h1 * h1 * self.p11
        return h0 * self.x0 + h1 * self.x1, math.sqrt(max(var, 0.0))

    def update(self, z: float, h0: float, h1: float, r: float) -> None:
        self._h[0, 0], self._h[0, 1] = h0, h1
        self._r[0, 0] = r
        self._z[0, 0] = z
        self.kf.update(self._z, R=self._r, H=self._h)
        self._sync()


class NetworkEstimator:
    def __init__(self, radio: RadioSpec | None, tau_c_s: float, bits_max: int, v_rel_max_mps: float | None,
                 settings: EstimatorSettings = EstimatorSettings(), *, bits_request: int = 64) -> None:
        if not 0.5 < settings.confidence < 1.0:
            raise ValueError("confidence must be in (0.5, 1)")
        self.radio, self.tau_c_s, self.bits_max, self.bits_request = radio, tau_c_s, bits_max, bits_request
        self.v_rel = v_rel_max_mps  # None: learned from the distances seen
        self.v_rel_seen = 0.0
        self.s = settings
        self.alpha = 1.0 - settings.confidence
        self.z = float(stats.norm.ppf(1.0 - self.alpha / 2.0))
        w = settings.window or max(4000, math.ceil(4.0 / self.alpha))
        # SNR line prior: the radio's nominal link budget, or a wide generic one
        if radio is not None:
            c0 = radio.tx_power_dbm - radio.path_loss_1m_db - radio.noise_dbm
            c1 = radio.path_loss_exponent
        else:
            c0, c1 = 50.0, 2.5
        c0 = c0 if settings.prior_c0_db is None else settings.prior_c0_db
        c1 = c1 if settings.prior_c1 is None else settings.prior_c1
        sd0 = settings.prior_sd_c0_db if radio is not None else max(settings.prior_sd_c0_db, 20.0)
        sd1 = settings.prior_sd_c1 if radio is not None else max(settings.prior_sd_c1, 1.0)
        self.kf = Kalman2((c0, c1), (sd0, sd1))
        self.snr_var = 16.0 if radio is None else _rician_db_var(radio.rician_k)
        self.snr_var_n = 0
        self.snr_var_prior = self.snr_var
        # delay map prior: tau_0 = tau_c, k = 1 / (eta B) (the spec), or wide generic values
        if radio is not None:
            k0 = 1.0 / (radio.efficiency * radio.bandwidth_hz)
            self.kd = Kalman2((tau_c_s + radio.jitter_s / 2, k0), (0.1 * tau_c_s + 0.005, 0.1 * k0))
            self.jitter_prior_s = radio.jitter_s / 2 + 1e-4
            self.snr_floor_prior = radio.snr_min_db
        else:
            self.kd = Kalman2((0.05, 1e-4), (0.2, 1e-3))
            self.jitter_prior_s = math.inf  # nothing known: no bound until data come
            self.snr_floor_prior = None
        self.delay_var = (self.jitter_prior_s if math.isfinite(self.jitter_prior_s) else 0.05) ** 2
        self.delay_var_n = 0
        self.fade = SortedWindow(w)  # SNR innovations, dB
        # lag-1 correlation of the fades of consecutive delivered messages (correlated shadowing):
        # sums n, x, y, xx, yy, xy over the pairs (previous fade, this fade)
        self._lag = [0.0] * 6
        self._lag_prev: float | None = None
        self.jit = SortedWindow(w)  # delay residuals, s
        self.snr_seen = SortedWindow(w)  # decoded SNRs (the decoding floor)
        self._floor_cache: float | None = None  # _snr_floor until the next decoded SNR
        self._floor_min: float | None = None  # ... the floor raised to the lowest decoded SNR (_floor_at)
        self.snr_seen_d = SortedWindow(w)  # the distances of the decoded SNRs in snr_seen (_floor_at)
        # paired (fade, jitter) of the same messages: the joint tail, no union bound needed
        self.pair_size = max(PAIR_WINDOW_MIN, math.ceil(2.0 / self.alpha))
        # raw (snr, -10 log10 d, y, legs, bits) per message; the residuals are taken against
        # the current fits when the tail is refreshed (early, poorer fits do not inflate it).
        # The ring holds ISO_HOLDOUT more than the calibration window: the isotonic map is
        # fitted and chosen on the pairs that just left the window (_refresh_pairs)
        self.pair_ring = self.pair_size + ISO_HOLDOUT
        self.pair_raw = np.zeros((self.pair_ring, 5))
        self.pair_t = np.zeros(self.pair_ring)  # the time of each pair (the fade predictor's gaps)
        self._fade_pred: FadePredictor | None = None  # conditions the fade on the recent fades
        self._fade_fit_epoch: int | None = None  # when the predictor's forgetting factor was chosen
        self._fade_lam: float | None = None  # ... and which (None: no predictor then)
        self.pair_n = 0
        # delay-only mode: raw (feature, delay, legs), residuals re-taken against the current fit
        self.dist_raw = np.zeros((self.pair_size, 4))
        self.dist_n = 0
        self._dist_cache: tuple[int, float, float, np.ndarray, dict[int, float]] | None = None
        self._last_fade: float | None = None
        self._last_snr = 0.0
        self._pair_means: tuple[float, float] | None = None
        self._pair_h_min = -math.inf  # -10 log10 of the farthest distance the pairs' sets hold
        self._pair_cache: tuple | None = None  # (epoch, bounds by query, param sets, iso sets, k, n)
        self._pair_decoded: tuple | None = None  # (f, j, -10 log10 d) of the window (_decoded_tail)
        self._iso_map: IsotonicDelayMap | None = None  # the map in use (None: parametric only)
        self._iso_fit: tuple[int, IsotonicDelayMap | None] | None = None
        self.iso_chosen = 0  # bound queries answered by the isotonic map (the smaller of the two)
        self.decoded_answered = 0  # bound queries answered by the tail conditioned on decoding
        # the delay-only fallback (_const_choice): its bound of the refresh, the (model, delay-only)
        # bounds of the last query, and per scored message their ratios to the delay that came
        self._const_q: float | None = None
        self._tau_pending: tuple[float, float] | None = None
        self._tau_track = np.full((CONST_TRACK, 2), np.nan)
        self._tau_track_n = 0
        self._const_chosen = False
        self.const_answered = 0  # bound queries answered by the delay-only fallback
        self.snr_min_seen = math.inf
        self.snr_measured = False
        self.delay_mode: str | None = None  # "snr", or "distance" (delay-only: no SNR measured)
        self.delay_unplaced = 0
        self.t_last: float | None = None
        self.gated_snr = self.gated_delay = 0
        self._snr_inn = (0.0, 0.0, 0.0)  # the last SNR's (innovation, line variance, gate variance)
        # loss runs: Beta counts of loss->loss (not explained by an outage) and loss->ok
        if radio is not None:
            q0 = 1.0 - radio.p_bad_to_good
            # the spec's p_bad_to_good, worth 20 observed transitions
            self.beta_a, self.beta_b = 1.0 + 20.0 * q0, 1.0 + 20.0 * (1.0 - q0)
        else:
            self.beta_a, self.beta_b = 1.0, 1.0
        self.prev_lost = False
        # the Gilbert-Elliott chain conditioned on decoding, fitted online (delta_max where it fits)
        self.burst = BurstModel(GE_BINS, GE_BIN_DECADES, self.alpha,
                                prior_b2g=radio.p_bad_to_good if radio is not None else None)
        self._dt_msg: float | None = None  # message spacing (EWMA), for the run's distance trend
        self._t_outcome: float | None = None
        self.ge_nu: float | None = None  # 1 - f = P(one decode)^nu, fitted (SNR measured only)
        self.ge_answered = 0  # delta_max queries answered by the burst model
        # loss runs by the fade margin at their start (correlated shadowing: model/shadow_runs.py)
        self.shadow = ShadowRuns(self.alpha, settings.delta_max_cap)
        self._run_margin: float | None = None  # the margin at the run in progress's start
        self.shadow_raised = 0  # delta_max queries the fade-state bound raised
        # the runs the data leg's SNR does not predict (the unobserved leg's and bursts)
        self.hidden = HiddenLeg(self.alpha, settings.delta_max_cap)
        self._legs_cache: tuple[int, float | None] | None = None  # (epoch, nu) of _fit_legs
        self.runs = SortedWindow(w)  # lengths of the completed loss runs
        self.run_bins: dict[int, SortedWindow] = {}  # the same, by the distance bin of their start
        self.run_start_bin = 0
        self._runs_near_cache: dict[int, float | None] = {}
        # runs that reached a predicted outage (their length is the outage's, not a loss count),
        # by the distance bin of their start; kept out of the finite run samples (run_bins)
        self.run_outage = False
        self.outage_run_bins: dict[int, int] = {}
        self._delta_reason = ""
        # loss rate per distance bin (0.05 decades): outages the distance trend predicts
        self.bin_lost = [0] * LOSS_BINS
        self.bin_total = [0] * LOSS_BINS
        # per distance bin, of the messages after a loss: how many were lost too (a run's
        # continuation chance there: bursts and correlated shadowing alike)
        self.bin_cont = [0] * LOSS_BINS
        self.bin_after = [0] * LOSS_BINS
        self.bin_max = -1
        self.samples = self.delay_samples = 0
        self.rejected = 0
        self.rejected_by: dict[str, int] = {}
        self.distance_m = 1.0
        self._d_time: tuple[float, float] | None = None
        self._rate_last: float | None = None  # the distance trend (trend_rate_mps)
        self._rate_n = 0
        self._dv_ms = 0.0
        self._delta_cache: dict[tuple[float, float, float], float] = {}
        # coverage bookkeeping (bounds issued before each message)
        self._issued: Bounds | None = None
        self.tau_checked = self.tau_covered = 0
        self.run_len = 0
        self.run_bound: float | None = None
        self.runs_checked = self.runs_covered = 0

    # ---------------------------------------------------------------- input checks
    def _reject(self, reason: str) -> bool:
        self.rejected += 1
        self.rejected_by[reason] = self.rejected_by.get(reason, 0) + 1
        return False

    def _see_distance(self, t: float, distance_m: float | None) -> bool:
        if distance_m is None or not math.isfinite(distance_m) or not 0 <= distance_m <= DISTANCE_ABSURD_M:
            return False
        d = max(float(distance_m), 1.0)
        if self._d_time is not None and t > self._d_time[0]:
            rate = (d - self._d_time[1]) / (t - self._d_time[0])
            self.v_rel_seen = max(self.v_rel_seen, abs(rate))
            self._see_trend(rate)
        self._d_time = (t, d)
        self.distance_m = d
        return True

    def _see_trend(self, rate_mps: float) -> None:
        """The distance trend: the last rate and the spread of its changes (exponentially
        weighted, TREND_WEIGHT), for the look-ahead without a given v_rel."""
        if self._rate_last is not None:
            dv = rate_mps - self._rate_last
            w = max(TREND_WEIGHT, 1.0 / (self._rate_n + 1))
            self._dv_ms = (1.0 - w) * self._dv_ms + w * dv * dv
            self._rate_n += 1
        self._rate_last = rate_mps

    def trend_rate_mps(self) -> float:
        """An upper bound on the distance rate over the next step: the last rate plus
        TREND_SIGMA spreads of its changes, never below 0 (closing: the current distance) nor
        above 1.5 times the fastest rate seen (the previous look-ahead)."""
        if self._rate_last is None or self._rate_n < TREND_MIN:
            return 1.5 * self.v_rel_seen
        up = self._rate_last + TREND_SIGMA * math.sqrt(self._dv_ms)
        return min(max(up, 0.0), 1.5 * self.v_rel_seen)

    # ---------------------------------------------------------------- updates
    def _predict_to(self, t: float) -> None:
        if self.t_last is not None and t > self.t_last:
            q = self.s.drift_c0_db_per_sqrt_s ** 2 * (t - self.t_last)
            self.kf.predict(q, q * 1e-3)
        self.t_last = t if self.t_last is None else max(self.t_last, t)

    def delivered(self, t: float, distance_m: float | None, snr_db: float | None, *,
                  delay_s: float | None = None, rtt_s: float | None = None) -> bool:
        """A message arrived; False when its measurement was rejected (counted by reason).

        delay_s: its one-way delay (a shared clock); rtt_s: the round trip of the request it
        answers. Either, both or neither may be known. A rejected row (an impossible value, or
        an SNR the outlier gate finds implausibly good) leaves no trace but its count: it is not
        a delivery in the loss runs, the loss shares or the burst model (a garbage row inside a
        loss run must not cut it short), not a delay sample, not scored for coverage; only the
        fades' lag-1 pairing does not cross it, as across a loss, and the last query's bounds are
        not paired with a later delay (_track_ratio) (issue 12 items 1, 7)."""
        reason = self._rejection(t, distance_m, snr_db, delay_s, rtt_s)
        if reason:
            self._lag_prev = None
            self._tau_pending = None  # the last query's bounds get no ratio (_track_ratio) from it
            return self._reject(reason)
        self._score_delivery(delay_s)
        pending, self._tau_pending = self._tau_pending, None  # the last query's (model, fallback) bounds
        after_loss = self.prev_lost
        self._outcome(False)
        self._see_distance(t, distance_m)
        self._last_fade = None
        if snr_db is not None:
            self._update_snr(t, float(snr_db))
        if delay_s is not None:
            self._track_ratio(float(delay_s), pending)
            self._update_delay(float(delay_s), 1, self.bits_max, snr_db)
        elif rtt_s is not None:
            self._update_delay(float(rtt_s), 2, self.bits_max + self.bits_request, snr_db)
        self._count_bin(False, after_loss)
        self.samples += 1
        if not after_loss:
            self._hidden_trial(False)
        if self._last_fade is not None:
            self.shadow.see_fade(t, self._last_fade)
        return True

    def _rejection(self, t: float, distance_m: float | None, snr_db: float | None,
                   delay_s: float | None, rtt_s: float | None) -> str:
        """Why this delivered row is garbage ("" if it is not); reads the state, changes nothing."""
        if distance_m is None or not math.isfinite(distance_m) or not 0 <= distance_m <= DISTANCE_ABSURD_M:
            return "distance missing or impossible"
        if snr_db is not None and (not math.isfinite(snr_db) or abs(snr_db) > SNR_ABSURD_DB):
            return "snr_db impossible"
        for name, v in (("delay_s", delay_s), ("rtt_s", rtt_s)):
            if v is not None and (not math.isfinite(v) or v < 0 or v > DELAY_ABSURD_S):
                return f"{name} impossible"
        if snr_db is None and delay_s is None and rtt_s is None:
            return "no snr_db, delay_s or rtt_s to learn from"
        if snr_db is not None:
            # the gate's numbers, kept for _update_snr (the same state: nothing changes in between)
            self._snr_inn = self._snr_innovation(t, float(distance_m), float(snr_db))
            if self._snr_too_good(*self._snr_inn):
                return SNR_GATED
        return ""

    def _snr_innovation(self, t: float, d: float, snr: float) -> tuple[float, float, float]:
        """The SNR's innovation against the line at distance d (predicted to time t without
        changing the filter), the line's variance there and the gate's variance (in the warm-up at
        most the prior's, so rows taken before the gate existed cannot widen it: SNR_VAR_CLIP)."""
        p00, p01, p11 = self.kf.p00, self.kf.p01, self.kf.p11
        if self.t_last is not None and t > self.t_last:
            q = self.s.drift_c0_db_per_sqrt_s ** 2 * (t - self.t_last)
            p00, p11 = p00 + q, p11 + q * 1e-3
        h1 = -10.0 * math.log10(max(d, 1.0))
        sd = math.sqrt(max(p00 + 2.0 * h1 * p01 + h1 * h1 * p11, 0.0))  # as Kalman2.mean_sd after predict
        hph = sd * sd
        var_gate = self.snr_var if self.snr_var_n >= SNR_GATE_WARM else min(self.snr_var, self.snr_var_prior)
        return snr - (self.kf.x0 + self.kf.x1 * h1), hph, hph + var_gate

    def _snr_too_good(self, innov: float, hph: float, s2: float) -> bool:
        """The outlier gate's optimistic side (_snr_innovation's numbers): an SNR more than
        outlier_sigma above the line (from the 4th SNR on). Such a row is rejected whole; a fade
        as far below is real until shown otherwise (_update_snr keeps it)."""
        return self.samples >= 3 and innov > self.s.outlier_sigma * math.sqrt(max(s2, 0.0))

    def _update_snr(self, t: float, snr: float) -> None:
        """Filter one SNR (delivered() has rejected the implausibly good ones: _snr_too_good)."""
        self.snr_measured = True
        innov, hph, s2 = self._snr_inn  # the gate's numbers (_rejection), before the predict
        self._predict_to(t)
        h1 = -10.0 * math.log10(max(self.distance_m, 1.0))
        self.snr_seen.add(snr)
        self.snr_seen_d.add(self.distance_m)
        self._floor_cache = None
        self.snr_min_seen = min(self.snr_min_seen, snr)
        gated = abs(innov) > self.s.outlier_sigma * math.sqrt(s2) and self.samples >= 3
        # a persistent change is accepted only in the pessimistic direction (lower SNR)
        if gated and innov < 0 and self.gated_snr < GATE_RESET:
            self.gated_snr += 1
            self.fade.add(innov)  # a deep fade is real until shown otherwise: keep it (conservative)
            self._last_fade = innov
            self._last_snr = snr
            return
        self.gated_snr = 0
        self.fade.add(innov)
        self._see_lag(innov)
        self._last_fade = innov
        self._last_snr = snr
        # learned measurement variance (Welford on the innovations, the filter's share removed)
        self.snr_var_n += 1
        w = 1.0 / min(self.snr_var_n + 4, 500)
        # a too-good innovation adds at most (SNR_VAR_CLIP sd)^2: unclipped, one garbage row of
        # +60 dB among the first three (before the gate exists) made the variance ~700 dB^2, the
        # 6-sigma gate then let every later one through and delta_max turned optimistic (session
        # 12); fades (innov < 0) are real until shown otherwise and count in full (pessimistic)
        add = innov * innov - hph
        if innov > 0:
            add = min(add, SNR_VAR_CLIP * SNR_VAR_CLIP * self.snr_var)
        self.snr_var = max((1 - w) * self.snr_var + w * max(add, 0.01), 0.01)
        self.kf.update(snr, 1.0, h1, self.snr_var)

    def _see_lag(self, f: float) -> None:
        if self._lag_prev is not None:
            x, L = self._lag_prev, self._lag
            L[0] += 1.0
            L[1] += x
            L[2] += f
            L[3] += x * x
            L[4] += f * f
            L[5] += x * f
        self._lag_prev = f

    def fade_correlation(self) -> float | None:
        """An upper bound on the lag-1 correlation of the fades of consecutive messages (the
        estimate plus 2 standard errors, (1 - r^2) / sqrt(n)); None: under 30 pairs."""
        n, sx, sy, sxx, syy, sxy = self._lag
        if n < 30:
            return None
        vx, vy = sxx - sx * sx / n, syy - sy * sy / n
        if vx <= 0 or vy <= 0:
            return None
        r = (sxy - sx * sy / n) / math.sqrt(vx * vy)
        return min(max(r + 2.0 * (1.0 - r * r) / math.sqrt(n), 0.0), 0.999)

    @staticmethod
    def _distance_feature(d: float) -> float:
        return math.log10(max(d, 1.0)) + 1.0

    def _update_delay(self, y: float, legs: int, bits: int, snr_db: float | None) -> None:
        if self.delay_mode is None:
            # decided by the first delay: without SNR the map is on the distance (delay-only)
            self.delay_mode = "snr" if snr_db is not None else "distance"
            if self.delay_mode == "distance":
                self.kd = Kalman2((0.05, 0.0), (0.2, 0.2))
        if self.delay_mode == "snr":
            if snr_db is None:
                self.delay_unplaced += 1  # cannot be placed on the SNR map: not used
                return
            h1 = bits * x_of_snr(snr_db)
        else:
            h1 = legs * self._distance_feature(self.distance_m)
        pred, sd = self.kd.mean_sd(float(legs), h1)
        hph = sd * sd
        # The whole residual, not per leg: of a round trip, the data leg's jitter can be most of
        # it (halving the sum would be optimistic where the request leg was quick).
        resid = y - pred
        s2 = hph + legs * self.delay_var
        gated = abs(y - pred) > self.s.outlier_sigma * math.sqrt(s2) and self.delay_samples >= 5
        if gated and (resid < 0 or self.gated_delay < GATE_RESET):
            self.gated_delay += 1
            if resid > 0:
                self.jit.add(resid)  # a slow message counts against the bound, never for it
                self._pair(y, legs, bits)
                self._dist(h1, y, legs)
            return
        self.gated_delay = 0
        self.jit.add(resid)
        self._pair(y, legs, bits)
        self._dist(h1, y, legs)
        self.delay_samples += 1
        w = 1.0 / min(self.delay_samples + 4, 500)
        self.delay_var = max((1 - w) * self.delay_var + w * max((resid * resid - hph) / legs, 1e-10), 1e-10)
        self.kd.update(y, float(legs), h1, legs * self.delay_var)

    def _dist(self, h1: float, y: float, legs: int) -> None:
        if self.delay_mode != "distance":
            return
        self.dist_raw[self.dist_n % self.pair_size] = (h1, y, legs, self._bin(self.distance_m))
        self.dist_n += 1

    def _dist_tail(self, d: float) -> tuple[float, float]:
        """Delay-only mode: the conformal (1 - alpha) quantile of the residuals against the
        current fit (not the fit each message met: early, poorer fits would inflate it), the
        larger of it over all messages and over those near d (the log-distance line is only
        a proxy of the rate: its misfit differs along the distance), and the messages' mean
        per-leg feature; refreshed every PAIR_REFRESH messages."""
        epoch = self.dist_n // PAIR_REFRESH if self.dist_n >= 20 * PAIR_REFRESH else -self.dist_n
        if self._dist_cache is None or self._dist_cache[0] != epoch:
            raw = self.dist_raw[:min(self.dist_n, self.pair_size)]
            j = raw[:, 1] - raw[:, 2] * self.kd.x0 - self.kd.x1 * raw[:, 0]
            self._dist_cache = (epoch, conformal_upper(j, self.alpha), float((raw[:, 0] / raw[:, 2]).mean()),
                                j, {})
        _, q_all, h_mean, j, near = self._dist_cache
        b = min(self._bin(d), max(self.bin_max, 0))
        if b not in near:
            bins = self.dist_raw[:len(j), 3]
            sel = j[np.abs(bins - b) <= RUN_BINS_NEAR]
            near[b] = conformal_upper(sel, self.alpha) if len(sel) >= 20 else -math.inf
        return max(q_all, near[b]), h_mean

    def _pair(self, y: float, legs: int, bits: int) -> None:
        if self.delay_mode != "snr" or self._last_fade is None:
            return
        i = self.pair_n % self.pair_ring
        h = -10.0 * math.log10(max(self.distance_m, 1.0))
        self.pair_raw[i] = (self._last_snr, h, y, legs, bits)
        t = self._d_time[0] if self._d_time is not None else 0.0
        self.pair_t[i] = t
        self.pair_n += 1
        if self._fade_pred is not None:
            # between refreshes the predictor's state follows the new fades (the current line)
            self._fade_pred.see(self._last_snr - (self.kf.x0 + self.kf.x1 * h), t)

    def _track_ratio(self, y: float, p: tuple[float, float] | None) -> None:
        """The last query's model and delay-only bounds p over this accepted one-way delay (the
        fallback's choice is made on these: _choose_const)."""
        if p is None or y <= 0.0:
            return
        self._tau_track[self._tau_track_n % CONST_TRACK] = (p[0] / y, p[1] / y)
        self._tau_track_n += 1

    def lost(self, t: float, distance_m: float | None = None) -> None:
        self._tau_pending = None
        self._lag_prev = None  # only consecutive deliveries pair their fades
        if distance_m is not None and self._see_distance(t, distance_m):
            self._count_bin(True, self.prev_lost)
        self._outcome(True)
        if self.run_len == 1:
            self._run_margin = self._shadow_margin(self.distance_m)
            if self._run_margin is not None:
                self.shadow.run_started(self._run_margin)
            self._hidden_trial(True)
        if not self.run_outage and self._outage_here(self.distance_m):
            self.run_outage = True

    def _outage_here(self, d: float) -> bool:
        """The link is down at distance d: under 1 - OUTAGE_LOSS_RATE of the messages are
        expected to reach the decoding threshold (the SNR line and the fades seen), or at
        least OUTAGE_LOSS_RATE of those near d were lost, this run's own losses not counted."""
        if self.snr_measured:
            p_decode = self._p_decode(self._line(d)[0], self._snr_threshold())
            if p_decode is not None and p_decode < 1.0 - OUTAGE_LOSS_RATE:
                return True
        # the share lost near d without this run's own losses (a burst in a thinly visited
        # bin is not an outage by itself); the same two criteria as Bounds.undecodable
        b = min(self._bin(d), self.bin_max)
        lo, hi = max(b - 1, 0), min(b + 2, LOSS_BINS)
        tot = sum(self.bin_total[lo:hi]) - self.run_len
        lost = sum(self.bin_lost[lo:hi]) - self.run_len
        return tot >= 10 and lost >= OUTAGE_LOSS_RATE * tot

    @staticmethod
    def _bin(d: float) -> int:
        return min(int(math.log10(max(d, 1.0)) / 0.05), LOSS_BINS - 1)

    def _count_bin(self, lost: bool, after_loss: bool) -> None:
        b = self._bin(self.distance_m)
        self.bin_total[b] += 1
        self.bin_lost[b] += int(lost)
        if after_loss:
            self.bin_after[b] += 1
            self.bin_cont[b] += int(lost)
        self.bin_max = max(self.bin_max, b)

    def loss_rate(self, d: float) -> float | None:
        """The share lost near distance d (None: too few messages there); beyond the farthest
        distance seen, the farthest bin's rate (the trend goes on, never assumed to improve)."""
        if self.bin_max < 0:
            return None
        b = min(self._bin(d), self.bin_max)
        lo, hi = max(b - 1, 0), min(b + 2, LOSS_BINS)
        tot = sum(self.bin_total[lo:hi])
        if tot < 10:
            return None
        return sum(self.bin_lost[lo:hi]) / tot

    def continuation(self, d: float) -> float | None:
        """P(lost | the previous message lost) near distance d, the Beta(1, 1) posterior mean
        over the bins b - 1 .. b + 1 (beyond the farthest seen, the farthest); None: under 5
        such messages there."""
        if self.bin_max < 0:
            return None
        b = min(self._bin(d), self.bin_max)
        lo, hi = max(b - 1, 0), min(b + 2, LOSS_BINS)
        tot = sum(self.bin_after[lo:hi])
        if tot < 5:
            return None
        return (sum(self.bin_cont[lo:hi]) + 1.0) / (tot + 2.0)

    def _outcome(self, lost: bool) -> None:
        self._see_burst(lost)
        b = self._issued
        if lost:
            if self.run_len == 0:
                self.run_bound = b.delta_max if b is not None else None
                self.run_start_bin = self._bin(self.distance_m)
            self.run_len += 1
        elif self.run_len:
            if self.run_bound is not None:
                self.runs_checked += 1
                self.runs_covered += int(self.run_len <= self.run_bound)
            self.runs.add(float(self.run_len))
            if self._run_margin is not None and (SHADOW_OUTAGE_RUNS or not self.run_outage):
                self.shadow.run_done(self._run_margin, self.run_len)
            self._run_margin = None
            self.hidden.run_done(self.run_len, self.run_outage)
            if self.run_outage:
                self.outage_run_bins[self.run_start_bin] = self.outage_run_bins.get(self.run_start_bin, 0) + 1
            else:
                near = self.run_bins.setdefault(self.run_start_bin, SortedWindow(self.runs.size))
                near.add(float(self.run_len))
            self._runs_near_cache.clear()
            self.run_len = 0
            self.run_outage = False
        if self.prev_lost:
            if lost:
                # a continuation the distance explains (predicted outage) is not a burst
                rate = self.loss_rate(self.distance_m)
                if rate is None or rate < 0.5:
                    self.beta_a += 1.0
            else:
                self.beta_b += 1.0
        self.prev_lost = lost
        self._issued = None

    def _score_delivery(self, delay_s: float | None) -> None:
        b = self._issued
        if b is not None and delay_s is not None and math.isfinite(delay_s):
            self.tau_checked += 1
            self.tau_covered += int(delay_s <= b.tau_max_s)

    # ---------------------------------------------------------------- bounds
    def _line(self, d: float) -> tuple[float, float]:
        """Mean SNR at d and its standard deviation (scalar arithmetic: this is the hot path)."""
        return self.kf.mean_sd(1.0, -10.0 * math.log10(max(d, 1.0)))

    def _snr_threshold(self) -> float | None:
        """The decoding threshold: the prior's, else the lowest SNR seen decoded."""
        if self.snr_floor_prior is not None:
            return self.snr_floor_prior
        return self.snr_min_seen if math.isfinite(self.snr_min_seen) else None

    def _snr_floor(self) -> float:
        """The lowest SNR a delivered message may have (clamps SNR_low from below); kept until
        the next decoded SNR (_update_snr clears it: a query reads it up to three times)."""
        if self._floor_cache is not None:
            return self._floor_cache
        self._floor_min = None
        # the floor estimates the decoding threshold, which does not depend on the confidence:
        # taken at alpha / 2 of the decoded SNRs it rose with alpha (at 0.95 the 2.5 % quantile, dB
        # above the threshold) and the clamp then undervalued every pair whose fade fell below it
        # (FLOOR_ALPHA_MAX: at most 0.001 / 2, as at 0.999; proofs/README section 7)
        a_floor = min(self.alpha, 0.001) if FLOOR_ALPHA_MAX else self.alpha
        lo = self.snr_seen.lower(a_floor / 2.0)
        if FLOOR_TAIL and lo is not None:
            # before the rank reaches the lowest decoded SNRs: the higher of the median's and the
            # lowest SNRs' extrapolations (_lower_tail_floor; proofs/README.md section 7, session 10)
            tail = _lower_tail_floor(self.snr_seen.sorted, a_floor / 2.0)
            lo = lo if tail is None else max(lo, tail)
            if FLOOR_MIN and tail is not None:
                # the lowest decoded SNR, where a query may use it (_floor_at; session 12)
                low = max(lo, float(self.snr_seen.sorted[0]))
                self._floor_min = low if self.snr_floor_prior is None else min(self.snr_floor_prior, low)
        cands = [v for v in (self.snr_floor_prior, lo) if v is not None]
        self._floor_cache = min(cands) if cands else -10.0
        return self._floor_cache

    def _floor_at(self, d: float | None) -> float:
        """The SNR floor for a query at the distance d (None: _snr_floor's): before the floor's
        rank exists, the lowest decoded SNR where at least FLOOR_MIN_FAR decoded SNRs came from no
        nearer than d (FLOOR_MIN; proofs/README.md section 7, session 12), else _snr_floor."""
        base = self._snr_floor()
        if not FLOOR_MIN or d is None or self._floor_min is None:
            return base
        far = self.snr_seen_d.sorted
        if len(far) < FLOOR_MIN_FAR or d > far[-FLOOR_MIN_FAR]:
            return base
        return max(base, self._floor_min)

    def _p_out(self, d: float) -> float:
        thr = self._snr_threshold()
        if thr is None or not self.snr_measured or len(self.fade) < 3:
            return 0.0
        mean, sd = self._line(d)
        return self.fade.cdf_conservative(thr - (mean - sd))

    def _p_decode(self, mean_db: float, thr: float | None) -> float | None:
        """The share of the fades seen that would lift a message at this mean SNR over the
        threshold (None: no SNR measured or too few fades to say)."""
        if thr is None or not self.snr_measured or len(self.fade) < 20:
            return None
        n = len(self.fade)
        return 1.0 - bisect.bisect_left(self.fade.sorted, thr - mean_db) / n

    def lookahead_distance(self, distance_m: float | None = None, lookahead_s: float | None = None) -> float:
        d = self.distance_m if distance_m is None or not math.isfinite(distance_m) else distance_m
        v = self.v_rel if self.v_rel is not None else self.trend_rate_mps()
        T = self.s.lookahead_s if lookahead_s is None else lookahead_s
        return max(d, 1.0) + v * T

    def bounds(self, distance_m: float | None = None, lookahead_s: float | None = None) -> Bounds:
        """The bounds for the next message (also remembered to score coverage)."""
        d = self.lookahead_distance(distance_m, lookahead_s)
        self._tau_pending = None
        a2 = self.alpha / 2.0
        mean, sd = self._line(d)
        thr = self._snr_threshold()
        fq = self.fade.lower(a2)
        if fq is None:
            fq = (-6.0 * math.sqrt(self.snr_var) if self.radio is None
                  else _rician_db_q(self.radio.rician_k, a2))
        snr_low = mean - self.z * sd + fq
        reason = ""
        rate = self.loss_rate(d)
        p_decode = self._p_decode(mean, thr)
        outage = p_decode is not None and p_decode < 1.0 - OUTAGE_LOSS_RATE
        if outage:
            reason = (f"mean SNR {mean:.1f} dB at the look-ahead distance {d:.1f} m: with the fading seen, "
                      f"{p_decode:.0%} of the messages would reach the decoding threshold {thr:.1f} dB")
            tau = math.inf
        elif rate is not None and rate >= OUTAGE_LOSS_RATE:
            outage = True
            reason = (f"{rate:.0%} of the messages near the look-ahead distance {d:.1f} m were lost: "
                      "the link is expected to be down")
            tau = math.inf
        else:
            rel = self._line_sd_relative(d, sd)
            tau = self._tau_bound(snr_low, d, mean - self.z * rel, lookahead_s, line_sd=rel)
            if not math.isfinite(tau):
                reason = "no delay measured yet and no prior (give --spec or more data)"
        # per-step loss chance from the outage: the fading's, or the share lost near d (which
        # also holds the bursts: counted twice, conservative), whichever is larger
        delta = math.inf if outage else self._delta_bound(max(self._p_out(d), rate or 0.0), d)
        if not outage and self._delta_reason and not reason:
            reason = self._delta_reason
        b = Bounds(tau, delta, snr_low, reason, undecodable=outage)
        self._issued = b
        return b

    def _ensure_pairs(self) -> None:
        """Refresh the paired sets every PAIR_REFRESH new messages (every message early on)."""
        epoch = self.pair_n // PAIR_REFRESH if self.pair_n >= 20 * PAIR_REFRESH else -self.pair_n
        if self._pair_cache is None or self._pair_cache[0] != epoch:
            # with a full calibration set, every PAIR_REFRESH_SLOW epochs (the refresh's cost;
            # the bound then rests on calibration pairs at most that many messages older: still
            # past data, exchangeable with the next message), except beyond the farthest distance
            # the sets hold (a sweep out's frontier: there the fits extrapolate and a set 64
            # messages old cost coverage, bench seed 5: 0.9954 -> 0.9950)
            last = self._pair_cache[0] if self._pair_cache is not None else -1
            frontier = -10.0 * math.log10(max(self.distance_m, 1.0)) < self._pair_h_min
            if (epoch < 0 or last < 0 or self.pair_n < self.pair_size or frontier
                    or epoch - last >= PAIR_REFRESH_SLOW):
                self._refresh_pairs(epoch)

    def _joint_tail(self, snr_line_db: float, alpha: float | None = None, iso: bool = False,
                    cond: bool = False, floor: float | None = None) -> float | None:
        """Upper conformal quantile at level alpha (default: the estimator's) of
        bits k x(SNR_line + f_i) + j_i over the paired past messages: the fading and the jitter
        of one message taken together (no union bound). iso: the same with the isotonic map,
        m(SNR_line + f_i) + r_i, r_i = y_i - m(SNR_i), the whole delay (None: no such map).
        cond: f_i are the residuals of the fade predictor (model/fade_predictor.py) and
        SNR_line holds the predicted fade already. The parametric sets' rank is dithered
        (TAU_DITHER, _dithered_upper) once there are 1/alpha - 1 pairs. floor: the SNR floor the
        fades are clamped to (None: _snr_floor; the query's is _floor_at)."""
        # Cached on a 0.25 dB grid of the line, rounded down (a lower SNR: a larger bound), and
        # refreshed every PAIR_REFRESH new messages or when the fit moved (only past data either way).
        alpha = self.alpha if alpha is None else alpha
        grid = math.floor(snr_line_db * 4.0) / 4.0
        self._ensure_pairs()
        floor = self._snr_floor() if floor is None else floor
        key = (grid, alpha, iso, cond, floor)
        cache = self._pair_cache[1]
        if key in cache:
            return cache[key]
        sets = self._pair_cache[(7 if cond else 3) if iso else (6 if cond else 2)]
        if sets is None:
            cache[key] = None
            return None
        f, j, n = sets
        # A past fade that would put the message below the decoding floor here is clamped to the
        # floor (its largest delay), not dropped: conditioning on decoding (dropping) was tried and
        # under-covered on a sweep out into Rayleigh fading (0.978 at 0.99, round trips), where
        # the clamp's margin was hiding the extrapolated line's error.
        snr = np.minimum(np.maximum(grid + f, floor), 60.0)
        if iso:
            up, low = self._iso_map.upper(snr)
            v = up + np.where(low, np.maximum(j, 0.0), j)
            # below every SNR the map was fitted on nothing is known (a sweep out's frontier):
            # inf, so the isotonic bound is finite only if its rank lies above all of those
            v[snr < self._iso_map.support_db] = math.inf
        else:
            v = self.bits_max * self._pair_cache[4] / np.log2(1.0 + 10.0 ** (snr / 10.0)) + j
        q = _dithered_upper(v, n, alpha, self._dither()) if TAU_DITHER and not iso else None
        q = _rank_upper(v, n, alpha) if q is None else q
        cache[key] = q
        return q

    def _decoded_tail(self, snr_line_db: float, d: float, snr_up_db: float) -> float | None:
        """The joint tail conditioned on decoding (parametric map, unconditioned fades): over the
        pairs from no farther than d (their own line at least the query's: their fades are then
        observed down to below the query's decoding edge), those that would not be decoded even
        at the upper line snr_up_db (line + z sd_rel) dropped, the rest valued at the lower line
        (clamped to the floor as before where they fall under it between the two lines), the
        dithered rank. Why it covers: a kept pair's fade is the fading law given F >= thr - L_i
        restricted to F >= thr - L_up, the law of a message decoded at the query (L <= L_up), so
        the kept pairs and the next decoded message are exchangeable. None where fewer than
        1/alpha - 1 pairs are kept (the clamped tail over all pairs answers, as before)."""
        full = self._pair_decoded
        if full is None or self.kf.x1 <= 0.0:
            return None
        alpha = self.alpha
        grid = math.floor(snr_line_db * 4.0) / 4.0
        d_q = 10.0 ** (math.floor(math.log10(max(d, 1.0)) * 100.0) / 100.0)  # rounded down: fewer pairs
        up = math.ceil(snr_up_db * 4.0) / 4.0  # rounded up: fewer dropped
        key = ("decoded", grid, d_q, up, self._floor_at(d))
        cache = self._pair_cache[1]
        if key in cache:
            return cache[key]
        f, j, h = full
        floor = self._floor_at(d)
        near = h >= -10.0 * math.log10(d_q) - 1e-9
        keep = near & (up + f >= floor)
        n = int(np.count_nonzero(keep))
        q = None
        # used only where nearly every pair is from no farther (DECODED_NEAR_SHARE: a share of the
        # trajectory, not of the fades or delays); elsewhere the smaller sample loses more to the
        # rank than dropping gains (bench channel 222, random walk: 1.623 -> 1.635)
        if alpha * (n + 1) - 1.0 >= 0.0 and np.count_nonzero(near) >= DECODED_NEAR_SHARE * len(h):
            snr = np.minimum(np.maximum(grid + f[keep], floor), 60.0)
            v = self.bits_max * self._pair_cache[4] / np.log2(1.0 + 10.0 ** (snr / 10.0)) + j[keep]
            q = _dithered_upper(v, n, alpha, self._dither())
        cache[key] = q
        return q

    def _dither(self) -> float:
        """The refresh's dither in [0, 1): frac(epoch * GOLDEN), a low-discrepancy sequence over
        the refreshes (independent of the pairs' values; the same for every query of a refresh)."""
        return (self._pair_cache[0] * GOLDEN) % 1.0

    def _refresh_pairs(self, epoch: int) -> None:
        """Fades and residuals of the paired messages against the current fits (parametric
        and, from one-way delays, isotonic), pruned to the dominance layers the ranks need.

        The calibration window is the latest pair_size pairs. The isotonic map is fitted, and
        chosen over the parametric one, on the ISO_HOLDOUT pairs before the window only (held
        out: the choice and the map are independent of the pairs the ranks are taken over, so
        the chosen bound keeps its level; before there are such pairs, the parametric map only).
        The fade predictor is fitted over the whole ring in time order."""
        n_all = min(self.pair_n, self.pair_ring)
        if self.pair_n > self.pair_ring:
            order = np.roll(np.arange(self.pair_ring), -(self.pair_n % self.pair_ring))
            ring, ring_t = self.pair_raw[order], self.pair_t[order]
        else:
            ring, ring_t = self.pair_raw[:n_all], self.pair_t[:n_all]
        n = min(self.pair_n, self.pair_size)
        c0, c1 = self.kf.x0, self.kf.x1
        tau0, k = self.kd.x0, self.kd.x1
        f_all = ring[:, 0] - (c0 + c1 * ring[:, 1])
        raw, f = ring[-n:], f_all[-n:]
        h, j = self._air_and_residual(raw, tau0, k)
        # the pairs' mean features, for the relative fit errors (_line_sd_relative)
        self._pair_means = (float(raw[:, 1].mean()), float(h.mean()))
        self._pair_h_min = float(raw[:, 1].min())  # -10 log10 of the farthest distance in the sets
        rank = math.ceil((n + 1) * (1.0 - self.alpha))
        top = n - rank + 1 if rank <= n and k >= 0.0 else None
        top = _layers_needed(n, self.alpha, top) if k >= 0.0 else None
        param = _prune(f, j, n, top)
        # the predictor's forgetting factor is chosen every ISO_REFIT refreshes (its cost), its
        # slope and state re-fitted with that factor at every refresh
        refit = self._fade_fit_epoch is None or abs(epoch - self._fade_fit_epoch) >= ISO_REFIT
        if refit:
            self._fade_fit_epoch = epoch
        lams = None if refit or self._fade_lam is None else (self._fade_lam,)
        # fitted out of sample: on the pairs before the calibration set only (_fade_split)
        n_fit, c_from = _fade_split(n_all, n)
        pred, g_all = (FadePredictor.fit_held_out(f_all, ring_t, n_fit, lams) if FADE_USE and n_fit
                       else (None, None))
        if refit:
            self._fade_lam = pred.lam if pred is not None else None
        self._fade_pred = pred
        e = f[c_from:] - g_all[n_all - n + c_from:] if pred is not None else None
        n_c = n - c_from
        rank_c = math.ceil((n_c + 1) * (1.0 - self.alpha))
        top_c = n_c - rank_c + 1 if rank_c <= n_c and k >= 0.0 else None
        top_c = _layers_needed(n_c, self.alpha, top_c) if k >= 0.0 else None
        cparam = _prune(e, j[c_from:], n_c, top_c) if e is not None else None
        iso = ciso = None
        self._iso_map = None
        one_way = (raw[:, 3] == 1.0) & (raw[:, 4] == self.bits_max)
        hold = ring[:-n]
        hold_ow = (hold[:, 3] == 1.0) & (hold[:, 4] == self.bits_max)
        m = None
        if ISO_USE and hold_ow.sum() >= ISO_MIN_PAIRS:
            # the map is refitted, and chosen or not, every ISO_REFIT refreshes (its cost), on the
            # held-out pairs only
            if self._iso_fit is None or abs(epoch - self._iso_fit[0]) >= ISO_REFIT:
                so_h, yo_h = hold[hold_ow, 0], hold[hold_ow, 2]
                m = IsotonicDelayMap.fit(so_h, yo_h)
                # chosen only where the parametric map misfits the held-out pairs: its residual
                # variance exceeds the isotonic's by more than ISO_LACK_OF_FIT (about 1 + blocks / n
                # where it is right)
                if m is not None and not (float(np.var(self._air_and_residual(hold[hold_ow], tau0, k)[1]))
                                          > ISO_LACK_OF_FIT * float(np.var(yo_h - m(so_h)))):
                    m = None
                self._iso_fit = (epoch, m)
            m = self._iso_fit[1]
        elif ISO_USE and ISO_MODE == "iso" and one_way.sum() >= ISO_MIN_PAIRS:
            # the comparison mode (bench, tests): the map alone, fitted on the window itself
            if self._iso_fit is None or abs(epoch - self._iso_fit[0]) >= ISO_REFIT:
                self._iso_fit = (epoch, IsotonicDelayMap.fit(raw[one_way, 0], raw[one_way, 2]))
            m = self._iso_fit[1]
        if m is not None and one_way.any():
            self._iso_map = m
            fo, yo, so = f[one_way], raw[one_way, 2], raw[one_way, 0]
            no = len(fo)
            rank_o = math.ceil((no + 1) * (1.0 - self.alpha))
            top_o = no - rank_o + 1 if rank_o <= no else None
            iso = _prune(fo, yo - m(so), no, top_o)
            if e is not None:
                ow_c = one_way[c_from:]
                nc_o = int(ow_c.sum())
                rank_co = math.ceil((nc_o + 1) * (1.0 - self.alpha))
                ciso = _prune(e[ow_c], raw[c_from:][ow_c, 2] - m(raw[c_from:][ow_c, 0]), nc_o,
                              nc_o - rank_co + 1 if rank_co <= nc_o else None) if nc_o else None
        self._pair_cache = (epoch, {}, param, iso, k, n, cparam, ciso)
        y_ow = raw[one_way, 2]
        self._choose_const(y_ow, (epoch * GOLDEN) % 1.0)
        # the whole window's fades, residuals and -10 log10 d, for the decoded tail (_decoded_tail)
        self._pair_decoded = (f, j, raw[:, 1].copy()) if TAU_DECODED and k >= 0.0 else None

    @staticmethod
    def _air_and_residual(raw: np.ndarray, tau0: float, k: float) -> tuple[np.ndarray, np.ndarray]:
        """The map's air-time feature bits x(SNR) and the whole delay residual (see
        _update_delay) of raw pairs (snr, -10 log10 d, y, legs, bits) against tau0, k."""
        snr = np.clip(raw[:, 0], -30.0, 60.0)
        h = raw[:, 4] / np.log2(1.0 + 10.0 ** (snr / 10.0))
        return h, raw[:, 2] - raw[:, 3] * tau0 - k * h

    # The fades and residuals of the joint tail are taken against the current fits, so a fit
    # error common to all messages (c0, tau_0) is in them already and cancels: only the part
    # that differs between the query and the past messages is added, z standard deviations of
    # the slope's error times the offset from the pairs' mean (log-distance, air time).
    def _line_sd_relative(self, d: float, sd_full: float) -> float:
        if self._pair_means is None:
            return sd_full
        off = -10.0 * math.log10(max(d, 1.0)) - self._pair_means[0]
        return min(math.sqrt(max(self.kf.p11, 0.0)) * abs(off), sd_full)

    def _map_sd_relative(self, snr_line: float, floor: float | None = None) -> float:
        floor = self._snr_floor() if floor is None else floor
        off = self.bits_max * x_of_snr(max(snr_line, floor)) - self._pair_means[1]
        return math.sqrt(max(self.kd.p11, 0.0)) * abs(off)

    def _tau_snr(self, snr_line: float, lookahead_s: float | None = None, d: float | None = None,
                 line_sd: float | None = None) -> float:
        """SNR mode: the parametric map's joint-tail bound at the whole alpha; where the
        isotonic map was chosen (on held-out pairs), the smaller of the two maps' bounds each at
        alpha / 2 (union bound: a miss of the smaller is a miss of one of them, P <= alpha / 2 +
        alpha / 2), chosen per query. A bound for the next message (lookahead_s within the
        predictor's step) conditions on the recent fades where they predict the next one."""
        self._ensure_pairs()
        pred = self._fade_pred
        cond = pred is not None and pred.next_message(lookahead_s) and self._d_time is not None
        if cond:
            snr_line += pred.predict(self._d_time[0] + lookahead_s)
        fl = self._floor_at(d)
        margin = self.z * self._map_sd_relative(snr_line, fl)
        mode = ISO_MODE
        if TAU_DECODED and not cond and d is not None and line_sd is not None and (
                mode == "param" or self._iso_map is None):
            q = self._decoded_tail(snr_line, d, snr_line + 2.0 * self.z * line_sd)
            if q is not None:
                self.decoded_answered += 1
                return max(self.kd.x0 + q + margin, 0.0)
        if (mode == "param" or self._iso_map is None
                or self._iso_q(snr_line, self.alpha / 2.0, cond, fl) is None):
            return max(self.kd.x0 + self._joint_tail(snr_line, cond=cond, floor=fl) + margin, 0.0)
        if mode == "iso":
            return max(self._iso_q(snr_line, self.alpha, cond, fl), 0.0)
        half = self.alpha / 2.0
        p = self.kd.x0 + self._joint_tail(snr_line, half, cond=cond, floor=fl) + margin
        q = self._iso_q(snr_line, half, cond, fl)
        self.iso_chosen += int(q < p)
        return max(min(p, q), 0.0)

    def _const_choice(self, model_s: float, d: float) -> float:
        """The model's bound, or the delay-only fallback's where it was chosen (CONST_USE): both
        remembered for scoring against the delay that comes (_track_ratio)."""
        c = self._const_q
        if not CONST_USE or c is None:
            return model_s
        self._tau_pending = (model_s, c)
        if not self._const_chosen or (CONST_FRONTIER and -10.0 * math.log10(max(d, 1.0)) < self._pair_h_min):
            return model_s
        self.const_answered += 1
        return c

    def _choose_const(self, y: np.ndarray, u: float) -> None:
        """The fallback's bound over the window's one-way delays y (const_bound), and whether it
        is in use: its median bound / delay below the model's over the latest scored messages."""
        self._const_q = const_bound(y, self.alpha, u) if CONST_USE else None
        k = min(self._tau_track_n, CONST_TRACK)
        if self._const_q is None or k < CONST_MIN:
            self._const_chosen = False
            return
        tr = self._tau_track[:k]
        med = np.median(tr, axis=0)
        # and where it missed no more often than the model there (a trend the window's delays lag
        # behind, e.g. a sweep out, shows as misses): its misses at most the model's plus 1 plus 2
        # binomial spreads of alpha k
        miss = np.count_nonzero(tr < 1.0, axis=0)
        allow = 1.0 + 2.0 * math.sqrt(self.alpha * k)
        self._const_chosen = bool(med[1] < CONST_MARGIN * med[0] and miss[1] <= miss[0] + allow)

    def _iso_q(self, snr_line: float, alpha: float | None = None, cond: bool = False,
               floor: float | None = None) -> float | None:
        a = alpha if alpha is not None else self.alpha / 2.0
        return self._joint_tail(snr_line, a, iso=True, cond=cond, floor=floor)

    def _tau_bound(self, snr_low: float, d: float, snr_line: float,
                   lookahead_s: float | None = None, line_sd: float | None = None) -> float:
        a2 = self.alpha / 2.0
        if self.delay_samples == 0 and self.radio is not None:
            # nothing measured yet: the spec's own slowest decodable delay (the prior)
            r = self.radio
            snr = max(snr_low, r.snr_min_db)
            return self.tau_c_s + self.bits_max * x_of_snr(snr) / (r.efficiency * r.bandwidth_hz) + r.jitter_s
        if self.delay_mode == "snr" and min(self.pair_n, self.pair_size) >= 20:
            # the hot path: nothing below is needed
            return self._const_choice(self._tau_snr(snr_line, lookahead_s, d, line_sd), d)
        if self.delay_mode == "distance":
            h1 = self._distance_feature(d)
        else:
            h1 = self.bits_max * x_of_snr(max(snr_low, self._snr_floor()))
        pred, sd = self.kd.mean_sd(1.0, h1)
        if self.delay_mode == "distance" and min(self.dist_n, self.pair_size) >= 20:
            q, h_mean = self._dist_tail(d)  # the whole alpha: there is no SNR term to share it with
            rel = math.sqrt(max(self.kd.p11, 0.0)) * abs(h1 - h_mean)
            return max(self.kd.x0 + self.kd.x1 * h1 + q + self.z * rel, 0.0)
        jq = self.jit.upper(a2)
        if jq is None or len(self.jit) < 20:
            jq = self.jitter_prior_s if jq is None else max(jq, self.jitter_prior_s if
                                                            math.isfinite(self.jitter_prior_s) else jq)
        return max(pred + self.z * sd + max(jq, 0.0), 0.0)

    def _runs_near(self, d: float) -> float | None:
        """The larger run-length bound (run_tail_bound) over the runs that started near
        distance d (within RUN_BINS_NEAR bins; beyond the farthest distance seen, near the
        farthest; with fewer than RUN_MIN_NEAR there, those of the next farther bins, nearest
        first, until RUN_MIN_WIDEN) and over those that started there or nearer; None under 3
        runs."""
        b = min(self._bin(d), max(self.bin_max, 0))
        if b in self._runs_near_cache:
            return self._runs_near_cache[b]
        near = [v for k in range(b - RUN_BINS_NEAR, b + RUN_BINS_NEAR + 1) if k in self.run_bins
                for v in self.run_bins[k].sorted]
        if len(near) < RUN_MIN_NEAR:
            # too few near: add the next farther bins, nearest first, until RUN_MIN_WIDEN runs
            # (farther runs are no shorter, so conservative; the first version pooled all the
            # farther runs, so an out-and-back's far outage-edge runs set the bound close in)
            for k in sorted(j for j in self.run_bins if j > b + RUN_BINS_NEAR):
                near.extend(self.run_bins[k].sorted)
                if len(near) >= RUN_MIN_WIDEN:
                    break
        # and the runs that started there or nearer: the far end's outages do not inflate the
        # bound at a nearer distance, while the nearer runs back a thin near sample
        upto = [v for k, w in self.run_bins.items() if k <= b + RUN_BINS_NEAR for v in w.sorted]
        cands = [run_tail_bound(sorted(x), self.alpha, self.s.delta_max_cap) for x in (near, upto)]
        cands = [c for c in cands if c is not None]
        q = max(cands) if cands else None
        self._runs_near_cache[b] = q
        return q

    def _outage_runs_near(self, d: float) -> tuple[int, int]:
        """(runs that ran into an outage, all runs) among those that started near distance d
        (within RUN_BINS_NEAR bins; beyond the farthest seen, near the farthest). Not widened
        to farther starts where the near sample is thin (as _runs_near is): an outage run that
        started farther out is no evidence that a run starting here ends in an outage."""
        if not self.outage_run_bins:
            return 0, 0
        b = min(self._bin(d), max(self.bin_max, 0))
        near = range(b - RUN_BINS_NEAR, b + RUN_BINS_NEAR + 1)
        k = sum(self.outage_run_bins.get(j, 0) for j in near)
        return k, k + sum(len(self.run_bins[j]) for j in near if j in self.run_bins)

    def _near_runs_thin(self, d: float) -> bool:
        b = min(self._bin(d), max(self.bin_max, 0))
        return sum(len(self.run_bins[k]) for k in range(b - RUN_BINS_NEAR, b + RUN_BINS_NEAR + 1)
                   if k in self.run_bins) < RUN_MIN_NEAR

    def _see_burst(self, lost: bool) -> None:
        """One outcome into the burst model (its distance bin: the latest distance seen, for a
        delivery the previous message's: _outcome runs before the distance is taken), the
        message spacing from the times seen, and a refit where one is due (model/burst_model.py)."""
        t = self._d_time[0] if self._d_time is not None else None
        if t is not None and self._t_outcome is not None and t > self._t_outcome:
            dt = t - self._t_outcome
            self._dt_msg = dt if self._dt_msg is None else 0.95 * self._dt_msg + 0.05 * dt
        if t is not None:
            self._t_outcome = t
        self.burst.see(lost, min(int(math.log10(max(self.distance_m, 1.0)) / GE_BIN_DECADES), GE_BINS - 1))
        if GE_USE and self.burst.due():
            self.burst.refit()
            self.ge_nu = self._fit_nu()

    def _p_fade(self, d: float) -> float | None:
        """One decode's failure chance at distance d: the share of the fades seen that leave
        the SNR line below the decoding threshold (None: no SNR measured, too few fades)."""
        pd = self._p_decode(self._line(d)[0], self._snr_threshold())
        return None if pd is None else 1.0 - pd

    def _fit_nu(self) -> float | None:
        """The loss chance in the good state given the SNR: 1 - f = (1 - p)^nu, p one decode's
        failure chance (_p_fade), nu the decodes a delivery needs (data and request: 2), fitted
        as the ratio of the summed log-survivals of the chain's per-bin f to p's, weighted by
        the good-state messages, over the bins where p is in (0.01, 0.99); None: no SNR or
        no such bins."""
        thr = self._snr_threshold()
        if not self.snr_measured or thr is None or len(self.fade) < 20:
            return None
        trials = self.burst.trials()
        seen = np.nonzero(trials > 0)[0]
        h1 = -10.0 * (seen + 0.5) * GE_BIN_DECADES  # -10 log10 of the bins' centre distances
        mean = self.kf.x0 + self.kf.x1 * h1
        p = np.searchsorted(np.asarray(self.fade.sorted), thr - mean) / len(self.fade)  # = _p_fade
        use = (p > 0.01) & (p < 0.99)
        if not use.any():
            return None
        f = np.minimum(self.burst.gl[seen][use] / trials[seen][use], 1.0 - 1e-9)
        w = trials[seen][use]
        num, den = float(np.sum(w * -np.log1p(-f))), float(np.sum(w * -np.log1p(-p[use])))
        if den <= 0.0:
            return None
        return min(max(num / den, GE_NU_RANGE[0]), GE_NU_RANGE[1])

    def _ge_bound(self, d: float) -> float | None:
        """The fitted burst model's run bound at distance d, the distance moving along its
        trend over the run (v_rel, else trend_rate_mps, per message spacing); None where the
        model is not fitted or misfits (its goodness-of-fit test failed, or the fades are
        correlated: shadowing makes fade runs longer than i.i.d. fades do)."""
        if not GE_USE or not self.burst.fits:
            return None
        rho = self.fade_correlation()
        if rho is not None and rho > GE_RHO_MAX:
            return None
        v = self.v_rel if self.v_rel is not None else self.trend_rate_mps()
        step = max(v, 0.0) * (self._dt_msg or 0.0)
        q = self.burst.quantile(d, step)
        if q is None or not math.isfinite(q):
            return q
        if self.ge_nu is None:
            return q
        # the loss chance the SNR model gives at the run's far end (d + step q) as a floor from
        # d on: the chain's per-bin f lags a frontier (a sweep out's last bin is half-visited)
        for _ in range(3):
            p = self._p_fade(d + step * q)
            if p is None:
                break
            f = 1.0 - (1.0 - p) ** self.ge_nu
            q2 = self.burst.quantile(d, step, f)
            if q2 is None or q2 <= q:
                break
            q = q2
            if not math.isfinite(q):
                break
        return q

    def _chain_raise_supported(self, d: float) -> bool:
        """Without SNR, may the chain raise the model-free bound at d? Only where fewer than
        RUN_MIN_NEAR runs started near d: there the model-free bound leans on farther runs and
        the chain's distance trend guards a frontier (bench channel 108). Where enough runs
        started near d, their run_tail_bound is the calibrated answer (model/loss_runs.py) and
        a chain that explains far-off fade clusters as long bursts (r near 0.1 against a true
        0.4-0.9) is contradicted by them: its raise there put delta_max in the hundreds 3 m
        from the leader (bench channel 109, no SNR)."""
        return not GE_NOSNR_THIN or self._near_runs_thin(d)

    def _shadow_answers(self, d: float) -> bool:
        """Does the fade-state run bound (model/shadow_runs.py) answer at d from runs that
        started at a fade margin as low as the next message's (at least POOL_MIN of them), away
        from a frontier? There it bounds the run from data, and the Gaussian-copula continuation
        (a geometric run at the first step's continuation, which overstates a Gaussian
        excursion's tail) is a second, looser model of the same runs. At a frontier (d in the
        farthest distance bin seen, the distance growing) the SNR line is lower than at every
        pooled run's start, and from the same fade margin a shadow takes longer to climb back
        over the threshold when the line is lower: the margin-pooled runs are short of the new
        ones (a sweep out into shadowing: bench channel 5's run of 9 near its end, where the
        fade-state bound said 7 and the copula 14), so there the copula term stays."""
        x = self._shadow_margin(d)
        if x is None or self.shadow.bound(x) is None or self.shadow.pool_size(x) < SHADOW_POOL_MIN:
            return False
        v = self.v_rel if self.v_rel is not None else (self._rate_last or 0.0)
        return not (v > 0.0 and self._bin(d) >= self.bin_max)

    def _shadow_margin(self, d: float, t_next: float | None = None) -> float | None:
        """The fade margin (dB) of a message at distance d: the SNR line there plus the fade the
        recent fades predict, minus the decoding threshold (model/shadow_runs.py); None where
        no SNR is measured, no threshold is known, or the fades are not correlated."""
        thr = self._snr_threshold()
        if not SHADOW_USE or not self.snr_measured or thr is None:
            return None
        g = self.shadow.predicted_fade(t_next)
        return None if g is None else self._line(d)[0] + g - thr

    def _hidden_trial(self, lost: bool) -> None:
        """A message after a delivery into the hidden-leg model: its data margin and line margin
        at the current distance (the fade predicted before its own fade is seen); lost: a run
        starts (model/hidden_leg.py)."""
        if not HIDDEN_USE:
            return
        self.hidden.set_residuals(self.shadow.residuals, self.shadow.fits)
        x = self._shadow_margin(self.distance_m)
        if x is None:
            return
        self.hidden.trial(x, self._line(self.distance_m)[0] - self._snr_threshold(), lost)

    def _hidden_raise(self, q: float, x: float, d: float) -> float:
        """q, raised to the bound of the runs the data leg's margin does not predict
        (model/hidden_leg.py: an unobserved leg or a burst at a clear data margin)."""
        if not HIDDEN_USE:
            return q
        self.hidden.set_residuals(self.shadow.residuals, self.shadow.fits)
        h = self.hidden.bound(x, self._line(d)[0] - self._snr_threshold())
        if h is None or h <= q:
            return q
        self.hidden.raised += 1
        return h

    def _shadow_raise(self, val: float, d: float) -> float:
        """val, raised to the run bound over the runs that started at a fade margin no higher
        than the next message's at d (model/shadow_runs.py; correlated shadowing only)."""
        x = self._shadow_margin(d)
        if x is None:
            return val
        q = self.shadow.bound(x)
        if q is None:
            q = self._hidden_raise(0.0, x, d)
            if q <= 0.0:
                return val
        if SHADOW_TREND and math.isfinite(q):
            q = self._shadow_along_trend(x, d, q)
        if math.isfinite(q):
            q = self._hidden_raise(q, x, d)
        q = math.inf if math.isinf(q) or q > self.s.delta_max_cap else float(max(math.ceil(q - 1e-9), 1))
        if q > val:
            self.shadow_raised += 1
            if math.isinf(q):
                self._delta_reason = (f"the loss-run bound over the runs that started in a fade as deep as "
                                      f"the one predicted near {d:.1f} m exceeds delta_max_cap "
                                      f"{self.s.delta_max_cap}")
            return q
        return val

    def _shadow_along_trend(self, x: float, d: float, q: float) -> float:
        """The fade-state bound q at margin x, taken again at the margin the distance trend
        gives after q messages (the line there, the same predicted fade), up to three times: a
        run that starts at a frontier moving out lasts into lower margins, where runs are no
        shorter (the premise of model/shadow_runs.py; the burst chain follows the trend the
        same way, _ge_bound)."""
        # the distance's drift, not trend_rate_mps's one-step upper rate (four spreads of the rate's
        # change above the last rate: over a run of q messages that put a random walk's look-ahead
        # tens of metres out, bench channel 402's median delta_max 37 -> 132)
        v = self.v_rel if self.v_rel is not None else (self._rate_last or 0.0)
        step = max(v, 0.0) * (self._dt_msg or 0.0)
        if step <= 0.0:
            return q
        line_d = self._line(d)[0]
        floor = self.shadow.lowest_margin() - SHADOW_TREND_BELOW_DB
        for _ in range(3):
            x2 = max(x + self._line(d + step * q)[0] - line_d, min(x, floor))
            q2 = self.shadow.bound(x2)
            if q2 is None or q2 <= q:
                break
            q = q2
            if not math.isfinite(q):
                break
        return q

    def _delta_bound(self, p: float, d: float | None = None) -> float:
        """The run-length bound learned from the past runs that started near the look-ahead
        distance (run_tail_bound: a geometric tail fitted above the upper runs, Beta-predictive;
        all runs where too few started near or beyond d), and never below the run an
        independent per-message loss chance p at the look-ahead distance gives (p^n <= alpha)."""
        d = d if d is not None else self.distance_m
        self._delta_reason = ""
        if LEGS_USE:
            p = max(p, self._legs_loss(d))
        k_out, n_near = self._outage_runs_near(d)
        if k_out and k_out > self.alpha * n_near:
            # more than alpha of the runs that started near d lasted until an outage ended:
            # at the confidence a run starting here has no finite loss count (its length is
            # the outage's, set by when the distance comes back); say so, not a huge number
            self._delta_reason = (f"{k_out} of {n_near} loss runs that started near {d:.1f} m ran into an "
                                  "outage: a run starting here lasts until the outage ends (no finite count)")
            return math.inf
        ge = self._ge_bound(d)
        if ge is not None:
            # the fitted chain (model/burst_model.py): the loss chance at d and the bursts
            # together, its posterior run quantile; the model-free terms below are its fallback
            if p >= 1.0:
                self._delta_reason = f"every message near {d:.1f} m is expected to be lost: the link is down"
                return math.inf
            if ge > self.s.delta_max_cap:
                self._delta_reason = (f"the burst model's run bound near {d:.1f} m exceeds delta_max_cap "
                                      f"{self.s.delta_max_cap} (a loss chance near 1 there)")
                return math.inf
            if self.snr_measured:
                self.ge_answered += 1
                return self._shadow_raise(ge, d)
            # without SNR the fades' correlation cannot be measured, and the runs' own test
            # misses shadowing (bench channels 103, 106 in delay-only mode: 0.969, 0.978):
            # there the chain only raises the model-free bound, never lowers it
        ge_floor = ge if ge is not None and self._chain_raise_supported(d) else 0.0
        q = self._runs_near(d)
        if q is None and self.radio is None:
            # under 3 runs and no spec: the data-free Beta(1, 1) tail would give about 1/alpha
            # (1000 at 0.999, 44 after one run of 1), a number from the prior, not the channel
            self._delta_reason = ("fewer than 3 loss runs seen and no radio spec for a prior: "
                                  "nothing bounds a run's length yet")
            return math.inf
        if q is None:
            base = self._delta_max(0.0)
        else:
            base = math.inf if math.isinf(q) else float(max(math.ceil(q - 1e-9), 1))
        if p >= 1.0:
            self._delta_reason = f"every message near {d:.1f} m is expected to be lost: the link is down"
            return math.inf
        out = math.ceil(math.log(self.alpha) / math.log(p)) if p > 0.0 else 1
        if LEGS_USE and 0.0 < p < 1.0:
            out = self._legs_along_trend(d, p, out)
        c = self.continuation(d) or 0.0
        if not CORR_CONT_THIN or not self._shadow_answers(d):
            c = max(c, correlated_continuation(p, self.fade_correlation() or 0.0))
        if 0.0 < c < 1.0:
            out = max(out, math.ceil(math.log(self.alpha) / math.log(c)))
        val = self._shadow_raise(float(max(base, out, 1, ge_floor)), d)
        if val > self.s.delta_max_cap:
            self._delta_reason = (f"the loss-run bound near {d:.1f} m exceeds delta_max_cap "
                                  f"{self.s.delta_max_cap} (runs or a continuation chance near 1)")
            return math.inf
        return val

    def _fit_legs(self) -> float | None:
        """nu in 1 - (lost share) = (1 - p)^nu, p the measured leg's fade-loss chance at a loss
        bin's centre (_p_fade): the ratio of the summed log-survivals, weighted by the messages,
        over the bins with LEGS_MIN_TOTAL messages and p in (0.01, 0.99); clipped to
        LEGS_NU_RANGE (None: no SNR, or no such bins). The lost share holds the bursts too, so nu
        is if anything high: conservative. Cached until the next refit of the loss counts'
        epoch (every 100 messages)."""
        key = self.samples // 100
        if self._legs_cache is not None and self._legs_cache[0] == key:
            return self._legs_cache[1]
        nu = None
        thr = self._snr_threshold()
        if self.snr_measured and thr is not None and len(self.fade) >= 20 and self.bin_max >= 0:
            tot = np.asarray(self.bin_total[:self.bin_max + 1], dtype=float)
            lost = np.asarray(self.bin_lost[:self.bin_max + 1], dtype=float)
            b = np.nonzero(tot >= LEGS_MIN_TOTAL)[0]
            if len(b):
                h1 = -10.0 * (b + 0.5) * 0.05  # -10 log10 of the bins' centre distances
                mean = self.kf.x0 + self.kf.x1 * h1
                pf = np.searchsorted(np.asarray(self.fade.sorted), thr - mean) / len(self.fade)
                use = (pf > 0.01) & (pf < 0.99)
                if use.any():
                    share = np.minimum(lost[b][use] / tot[b][use], 1.0 - 1e-9)
                    w = tot[b][use]
                    den = float(np.sum(w * -np.log1p(-pf[use])))
                    if den > 0.0:
                        nu = min(max(float(np.sum(w * -np.log1p(-share))) / den, LEGS_NU_RANGE[0]),
                                 LEGS_NU_RANGE[1])
        self._legs_cache = (key, nu)
        return nu

    def _legs_loss(self, d: float) -> float:
        """The exchange's loss chance at d from the fades: 1 - (1 - p(d))^nu (0: not fitted)."""
        nu = self._fit_legs()
        p = self._p_fade(d) if nu is not None else None
        return 0.0 if p is None else 1.0 - (1.0 - p) ** nu

    def _legs_along_trend(self, d: float, p: float, out: int) -> int:
        """The i.i.d. run bound ceil(ln alpha / ln p) taken again with the loss chance at the
        run's far end (d + v out dt, the distance's drift, as _shadow_along_trend), up to three
        times, never lowered: a run at a frontier moving out meets higher loss chances."""
        v = self.v_rel if self.v_rel is not None else (self._rate_last or 0.0)
        step = max(v, 0.0) * (self._dt_msg or 0.0)
        if step <= 0.0:
            return out
        for _ in range(3):
            p2 = max(p, self._legs_loss(d + step * out))
            if p2 >= 1.0:
                return out
            o2 = math.ceil(math.log(self.alpha) / math.log(p2)) if p2 > 0.0 else 1
            if o2 <= out:
                break
            out = o2
        return out

    def _delta_max(self, p_out: float) -> float:
        key = (self.beta_a, self.beta_b, math.ceil(p_out * 200.0) / 200.0)  # rounded up: conservative
        hit = self._delta_cache.get(key)
        if hit is not None:
            return hit
        a, b, p = self.beta_a, self.beta_b, min(key[2], 1.0)
        tail, n, cap = 1.0, 0, self.s.delta_max_cap
        # P(L > n) = prod_{i<n} (1 - (1 - p) b / (a + b + i)): the Beta-predictive run tail
        # (exact for p = 0), each step's stopping chance thinned by the outage probability
        while tail > self.alpha and n < cap:
            tail *= 1.0 - (1.0 - p) * b / (a + b + n)
            n += 1
        val = float(max(n, 1)) if tail <= self.alpha else math.inf
        if len(self._delta_cache) > 4096:
            self._delta_cache.clear()
        self._delta_cache[key] = val
        return val

    # ---------------------------------------------------------------- reports
    def coverage(self) -> dict[str, float | int | None]:
        """Coverage of the bounds issued before each message (delays known only where measured)."""
        return {"tau_checked": self.tau_checked,
                "tau_coverage": self.tau_covered / self.tau_checked if self.tau_checked else None,
                "loss_runs_checked": self.runs_checked,
                "delta_coverage": self.runs_covered / self.runs_checked if self.runs_checked else None}

    def state(self) -> dict[str, float]:
        kf, kd = self.kf, self.kd
        return {"c0_db": kf.x0, "c1": kf.x1, "sd_c0_db": math.sqrt(kf.p00),
                "sd_c1": math.sqrt(kf.p11), "tau0_s": kd.x0, "k_s_per_bit": kd.x1,
                "samples": self.samples, "rejected": self.rejected}


def _median_and_max(v: np.ndarray) -> tuple[float, float]:
    """np.median(v) and v.max() from one partition (the same values: the middle element, or
    the mean of the two middle ones; np.median's own per-call overhead was most of an early
    query's cost)."""
    n = len(v)
    hi = n // 2
    if np.isnan(v).any():
        return math.nan, math.nan
    if n % 2:
        p = np.partition(v, (hi, n - 1))
        return float(p[hi]), float(p[-1])
    p = np.partition(v, (hi - 1, hi, n - 1))
    return float((p[hi - 1] + p[hi]) / 2.0), float(p[-1])


def _lower_tail_floor(sorted_vals: list[float], a: float, m: int = FLOOR_TAIL_M) -> float | None:
    """A value a new exchangeable draw falls below with probability about a, from the m lowest of
    the n sorted values, where the rank floor((n + 1) a) does not exist yet (None where it does, or
    n < 2 m): a new draw is below the m-th lowest with probability m / (n + 1); below it the tail
    is taken exponential, its scale known only through the m - 1 excesses (sum S) under the m-th
    lowest, whose exact predictive is P(excess > y) = (1 + y / S)^-(m - 1); so
    y = S ((m / ((n + 1) a))^(1 / (m - 1)) - 1) under the m-th lowest, never above the lowest.
    Why exponential: the dB of a faded power gain has an exponential lower tail (Rayleigh: scale
    10 / ln 10 dB), and a decoding threshold cuts it off, which is lighter (the excesses of a
    locally uniform density), so the cutoff's floor lands below the threshold."""
    n = len(sorted_vals)
    if n < 2 * m or math.floor((n + 1) * a) >= 1:
        return None
    top = sorted_vals[m - 1]
    s = sum(top - v for v in sorted_vals[:m - 1])
    if s <= 0.0:
        return float(sorted_vals[0])
    y = s * ((m / ((n + 1) * a)) ** (1.0 / (m - 1)) - 1.0)
    return float(min(top - y, sorted_vals[0]))


def _rank_upper(v: np.ndarray, n: int, alpha: float) -> float:
    """The conformal (1 - alpha) rank over n values of which v holds (at least) the largest
    ones needed; below n = 1/alpha - 1 the exponential-tail extrapolation (SortedWindow.upper)."""
    rank = math.ceil((n + 1) * (1.0 - alpha))
    if rank <= n:
        top = n - rank + 1  # the rank-th smallest of n is the top-th largest
        return float(np.partition(v, len(v) - top)[len(v) - top])
    med, top = _median_and_max(v)
    return med + (top - med) * math.log(0.5 / alpha) / math.log((n + 1) / 2.0)


def _dithered_upper(v: np.ndarray, n: int, alpha: float, u: float) -> float | None:
    """The conformal upper bound at exactly level alpha on average over the dither u ~ U[0, 1):
    with A = alpha (n + 1) - 1 (the past values a bound may have above it, the new one counted
    as above too), the (e + 1)-th largest of the n values, e = floor(A) + [u < frac(A)]: a new
    exchangeable value exceeds it with probability (e + 1) / (n + 1), on average over u exactly
    alpha (randomised conformal prediction). None below n = 1/alpha - 1 (A < 0). v holds at
    least the e + 1 largest of the n values (_layers_needed)."""
    a = alpha * (n + 1) - 1.0
    if a < 0.0:
        return None
    e = int(math.floor(a)) + int(u < a - math.floor(a))
    if e + 1 > len(v):
        return None
    return float(np.partition(v, len(v) - 1 - e)[len(v) - 1 - e])


def _layers_needed(n: int, alpha: float, top: int | None) -> int | None:
    """Dominance layers the ranks need (top_layers): the plain rank's `top` and, for the dither,
    floor(A) + 2 (the dithered rank may take one order statistic further down); None (all
    pairs) where no rank exists yet (the extrapolated tail needs the median)."""
    need = [top] if top is not None else []
    if TAU_DITHER and alpha * (n + 1) - 1.0 >= 0.0:
        need.append(int(math.floor(alpha * (n + 1) - 1.0)) + 2)
    return max(need) if need else None


def _fade_split(n_all: int, n: int) -> tuple[int, int]:
    """(n_fit, c_from): the fade predictor is fitted on the first n_fit of the n_all pairs in the
    ring and its conditioned ranks are taken over the calibration window's pairs from index
    c_from on (the window is the last n pairs): the held-out pairs before the window where they
    are at least FADE_MIN_PAIRS, else the first half of the ring (the conditioned bound then
    calibrates on the second half only); n_fit = 0: too few pairs, no predictor."""
    hold = n_all - n
    if hold >= FADE_MIN_PAIRS:
        return hold, 0
    if n_all >= 2 * FADE_MIN_PAIRS:
        n_fit = n_all // 2
        return n_fit, n_fit - hold
    return 0, n


def _prune(f: np.ndarray, j: np.ndarray, n: int, top: int | None) -> tuple:
    """(f, j) pruned to the first `top` dominance layers (all where top is None), and n."""
    if top is not None:
        keep = top_layers(f, j, top)
        f, j = f[keep], j[keep]
    return f, j, n


def const_bound(y: np.ndarray, alpha: float, u: float) -> float | None:
    """The delay-only bound: the dithered conformal (1 - alpha) rank (_dithered_upper) over the
    delays y, those under CONST_LOW_REL of the CONST_CUT_TOP-th largest not counted (None below
    1/alpha - 1 counted delays: no extrapolated tail). Why the cut: low garbage (delay 0, a clock
    glitch) counted in n would lower the order statistic taken; the cut depends on the largest
    values only, so adding values under it never changes the bound, and adding values at or above
    the bound can only raise it or leave no bound (tests: hypothesis)."""
    if len(y) == 0:
        return None
    k = min(CONST_CUT_TOP, len(y))
    y = y[y >= CONST_LOW_REL * float(np.partition(y, len(y) - k)[len(y) - k])]
    return _dithered_upper(y, len(y), alpha, u)


def conformal_upper(v: np.ndarray, alpha: float) -> float:
    """The order statistic of rank ceil((n + 1)(1 - alpha)) (covers a new exchangeable draw
    with probability >= 1 - alpha); below n = 1/alpha - 1 the exponential-tail extrapolation
    from the median and the extreme (SortedWindow.upper)."""
    n = len(v)
    k = math.ceil((n + 1) * (1.0 - alpha))
    if k <= n:
        return float(np.partition(v, k - 1)[k - 1])
    med, top = float(np.median(v)), float(v.max())
    return med + (top - med) * math.log(0.5 / alpha) / math.log((n + 1) / 2.0)


def correlated_continuation(p: float, rho: float) -> float:
    """The chance a loss run goes on, for losses that come from a correlated fade below a
    level: a Gaussian copula with lag-1 correlation rho on the per-message loss chance p.
    With z = Phi^-1(p), P(lost now, not before) = Phi(z) - Phi2(z, z; rho) = 2 T(z, a),
    a = sqrt((1 - rho) / (1 + rho)) (Owen's T), so the mean run is p / (2 T) and the
    continuation 1 - 2 T / p (= p for rho = 0: independent losses)."""
    if p <= 0.0 or p >= 1.0:
        return min(max(p, 0.0), 1.0)
    z = float(special.ndtri(p))
    a = math.sqrt((1.0 - rho) / (1.0 + rho))
    return min(max(1.0 - 2.0 * float(special.owens_t(z, a)) / p, p), 1.0)


def top_layers(f: np.ndarray, j: np.ndarray, m: int) -> np.ndarray:
    """Indices of the first m dominance layers of the pairs (f_i, j_i), a message dominating
    another when its fade is no higher and its residual no lower (an earlier one in the order
    (f up, j down) breaking ties). For any value v_i = g(f_i) + j_i with g non-increasing, the
    m largest values are attained inside these layers (an element outside has a chain of m
    dominators, each with a value at least its own), so the m-th largest over the layers is the
    m-th largest over all: the conformal quantile from a few dozen candidates instead of n."""
    order = np.lexsort((-j, f))
    alive = order
    keep = []
    for _ in range(m):
        if len(alive) == 0:
            break
        jj = j[alive]
        prev = np.empty(len(jj))
        prev[0] = -np.inf
        np.maximum.accumulate(jj[:-1], out=prev[1:])
        sky = jj > prev
        keep.append(alive[sky])
        alive = alive[~sky]
    return np.concatenate(keep) if keep else order[:0]


def _rician_db_var(k: float) -> float:
    dist = stats.ncx2(df=2, nc=2 * k, scale=1.0 / (2 * (k + 1))) if k > 0 else stats.expon()
    xs = dist.ppf(np.linspace(0.0005, 0.9995, 2000))
    return float(np.var(10 * np.log10(np.maximum(xs, 1e-300))))


def _rician_db_q(k: float, p: float) -> float:
    dist = stats.ncx2(df=2, nc=2 * k, scale=1.0 / (2 * (k + 1))) if k > 0 else stats.expon()
    return 10 * math.log10(max(float(dist.ppf(p)), 1e-300))
