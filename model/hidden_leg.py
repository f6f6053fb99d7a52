"""Loss runs the measured SNR cannot explain: an unobserved leg (or a burst) beside the data leg.

An exchange is lost when the data message is lost *or* the request it answers is (or the link
is in a burst). The estimator measures only the data leg's SNR, and only when the exchange was
delivered; the request leg's fade is never seen. Where the request leg has its own correlated
shadow (an AR(1) shadow independent of the data leg's: model/channel_synth.py), a loss run can
start while the data leg's fade is far above the decoding threshold and last as long as the
request's shadow stays deep. The fade-state bound (model/shadow_runs.py) pools runs by the
*data* leg's margin under the premise that a run starting at a lower margin is no shorter; a
hidden-leg run breaks it (its length does not depend on the data margin at all), so at a high
data margin the pool holds few such runs and its bound was short of them: bench channels 8, 17
and 517, every uncovered loss the request's (session-9 diagnosis, proofs/README.md section 7).

Model (choice): the exchange's loss is (the data leg's, predicted from the measured fades) OR
(a hidden part: the unobserved leg and bursts, independent of the data leg's fade). The hidden
part is learned from the runs the SNR does not predict: a run that started at a *clear* data
margin x >= x_clear, where the data leg fails with chance at most P_CLEAR (x_clear from the
fade predictor's residuals: -x_clear is their P_CLEAR quantile), was started by the hidden part
with probability near 1. From those runs:
- its run lengths, by the line margin l = line(d) - threshold at their start (a lower mean SNR
  makes the unobserved leg fail longer too: the pool is the runs that started at l_j <= l, the
  HIDDEN_NEAR nearest, at least HIDDEN_MIN_RUNS, under the same stochastic-monotonicity premise as
  the fade-state pool but in l, which the hidden leg shares), bounded by run_tail_bound
  (model/loss_runs.py: the scale-invariant posterior predictive, exact for geometric runs);
- its start rate h per message after a delivery, over the clear messages at l_i <= l (a lower
  line: no lower rate), with the posterior Beta(k + 1/2, n - k + 1/2) (Jeffreys).
A run that starts now at data margin x was started by the hidden part with probability
w(x) = E_h[h / (h + (1 - h) p_d(x))], p_d(x) the share of the residuals below -x (the data leg's
failure chance there; read from delivered messages it is if anything low, so w is if anything
high: conservative). The hidden component's share of P(L > k | x) is w P_H(L > k); the bound is
the least k with w P_H(L > k) <= alpha, i.e. run_tail_bound over the pool at level alpha / w,
and delta_max is at least it (model/estimator.py `_shadow_raise`). With the data-leg pool at alpha
too, the combination's tail is at most alpha where one part dominates and 2 alpha in the worst
case (both parts equally likely and equally long), the price of bounding the two by separate
samples; proofs/README.md section 7, "Losses the measured SNR cannot explain".

The mirror prior (MIRROR, on): the unobserved leg is taken to be no better than the measured one,
so a run may also be one of the data leg's runs (those started at an unclear margin, pooled by line
margin as above, at least MIRROR_POOL_LEAST of those below l) at the share w_m the data leg's start
rate gives. It is limited to where the data do not contradict it: the clear runs are a sample of
the hidden part, which holds the mirror's component, so where too few of them are as long as the
data leg's runs, w_m is capped (_mirror_share_cap: an unobserved leg better than the measured one).
"""

from __future__ import annotations

import bisect
import math

import numpy as np
from scipy import special

from .loss_runs import run_tail_bound

__all__ = ["HiddenLeg", "P_CLEAR", "HIDDEN_MIN_RUNS", "HIDDEN_NEAR", "LINE_STEP_DB"]

P_CLEAR = 0.002  # a data margin where the data leg fails with at most this chance is clear
HIDDEN_MIN_RUNS = 10  # hidden runs before the bound answers (and the pool's least size)
HIDDEN_NEAR = 60  # the pool: at most this many runs at the highest line margins at or below l ...
LINE_WINDOW_DB = 3.0  # ... and within this much below l (at least the least size nearest below): the
# farthest-out runs do not set the bound close in (a mirror pool of all the runs below l put the
# outage edge's runs into it: bench channel 16's median delta_max 71 -> 1107)
HIDDEN_MIN_TRIALS = 200  # the start rate over at least this many clear messages (the lowest l first)
LINE_STEP_DB = 0.5  # line margins are binned (rounded down: a lower line, conservative)
W_PER_OCTAVE = 4  # the shares w are rounded up to 2^(-j / W_PER_OCTAVE) (the bound's cache key)
MARGIN_STEP_DB = 0.25  # the query's data margin rounded down (cache key; a lower x: higher p_d, lower w)
LINE_BINS = 400  # line margins -50 .. 150 dB
LINE_LO_DB = -50.0
RUN_WINDOW = 4000  # hidden runs kept (the oldest dropped)
# the mirror prior: the unobserved leg is taken to be no better than the measured one, so a run at
# any data margin is also, at the data leg's average start rate, one of the data leg's runs from an
# unconditioned margin (the runs started at unclear margins, by line margin; module docstring)
MIRROR = True
MIRROR_MIN_RUNS = 3  # the data leg's runs before the mirror prior answers
# ... and the least size of its pool at l, of the runs below l where there are that many (else those
# below, at least the MIRROR_MIN_RUNS lowest): as the hidden and the fade-state pools' (the 3 nearest
# below, s10's first version, gave a 3-run predictive where 32 runs lay below: bench channel 513)
MIRROR_POOL_LEAST = HIDDEN_MIN_RUNS
# the mirror's share capped where the clear runs contradict it (_mirror_share_cap): where the
# unobserved leg is better than the measured one, the clear runs hold fewer runs as long as the data
# leg's than the mirror's share would put there. Each of the two bounds of each order statistic
# tried fails with chance MIRROR_CHECK_Q / len(MIRROR_CHECK_AT): the cap holds with >= 1 - 2 Q
MIRROR_CHECK = True
MIRROR_CHECK_Q = 0.05
MIRROR_CHECK_AT = (0.5, 0.75, 0.9)  # the mirror pool's quantiles M is taken at
_H_NODES = np.array([0.05, 0.15, 0.25, 0.35, 0.45, 0.55, 0.65, 0.75, 0.85, 0.95])  # posterior quantiles of h


def _line_bin(line_margin_db: float) -> int:
    return min(max(int(math.floor((line_margin_db - LINE_LO_DB) / LINE_STEP_DB)), 0), LINE_BINS - 1)


def w_key(w: float) -> int:
    """j with 2^(-j / W_PER_OCTAVE) the least grid value >= w (w in (0, 1])."""
    return max(int(math.floor(-math.log2(min(max(w, 1e-12), 1.0)) * W_PER_OCTAVE)), 0)


def w_level(alpha: float, j: int) -> float:
    """The bound's level alpha / w for the share rounded up to grid value j (at most 1)."""
    return min(alpha * 2.0 ** (j / W_PER_OCTAVE), 1.0)


def _pool(lines: list[float], ell: float, least: int) -> tuple[int, int]:
    """The pool [lo, hi) of sorted line margins for a query at l: those within LINE_WINDOW_DB
    below l, at most HIDDEN_NEAR, at least the `least` nearest below (or the lowest)."""
    hi = max(bisect.bisect_right(lines, ell), least)
    lo = max(min(bisect.bisect_left(lines, ell - LINE_WINDOW_DB), hi - least), hi - HIDDEN_NEAR, 0)
    return lo, hi


class HiddenLeg:
    """The runs started at a clear data margin (the hidden part's), its start rate, and the bound."""

    def __init__(self, alpha: float, cap: float) -> None:
        self.alpha, self.cap = alpha, cap
        self.trials = np.zeros(LINE_BINS)  # clear messages after a delivery, by line-margin bin
        self.starts = np.zeros(LINE_BINS)  # ... of which a loss (a hidden run started)
        self._lines: list[float] = []  # sorted line margins of the hidden runs' starts ...
        self._lens: list[float] = []  # ... their lengths in the same order
        self._order: list[float] = []  # the line margins in arrival order (the window's oldest first)
        self._open: float | None = None  # the line margin of the hidden run in progress
        # every message after a delivery with a margin, and the runs started at an unclear margin
        # (the data leg's: the mirror prior's sample), by line margin
        self.all_trials = np.zeros(LINE_BINS)
        self.data_starts = np.zeros(LINE_BINS)
        self._d_lines: list[float] = []
        self._d_lens: list[float] = []
        self._d_open: float | None = None
        self._res: np.ndarray | None = None  # the fade predictor's residuals, sorted
        self._res_key: object = None
        self.x_clear = math.inf  # no residuals yet: no margin is clear
        self._cache: dict[tuple, float | None] = {}  # keyed by kind (h, m, c), pools' index ranges, share
        self._h_nodes: dict[int, tuple[float, float, np.ndarray]] = {}  # (k, n, h's posterior nodes) by bin
        self.raised = 0  # queries the hidden bound answered above the rest

    # -------------------------------------------------------------- data
    def set_residuals(self, residuals_sorted: np.ndarray | None, key: object) -> None:
        """The fade predictor's residuals (sorted, dB) of its latest fit; key changes with the fit."""
        if key == self._res_key:
            return
        self._res_key = key
        self._res = residuals_sorted  # (the cached bounds hold no residuals: w is in their key)
        if residuals_sorted is None or len(residuals_sorted) == 0:
            self.x_clear = math.inf
            return
        i = max(int(math.floor(P_CLEAR * len(residuals_sorted))) - 1, 0)
        self.x_clear = -float(residuals_sorted[i])

    def trial(self, margin_db: float, line_margin_db: float, lost: bool) -> None:
        """A message after a delivery at data margin x and line margin l; lost: a run starts."""
        if lost:
            self._open = self._d_open = None
        b = _line_bin(line_margin_db)
        self.all_trials[b] += 1.0
        if margin_db < self.x_clear:
            if lost:
                self.data_starts[b] += 1.0
                self._d_open = line_margin_db
            return
        self.trials[b] += 1.0
        if lost:
            self.starts[b] += 1.0
            self._open = line_margin_db

    def run_done(self, length: int, outage: bool = False) -> None:
        """The run in progress ended after `length` losses (kept only if it started clear; the
        data leg's, for the mirror prior, only if it did not run into a predicted outage: its
        length is the outage's, which the estimator's outage rule answers, not a leg's fade)."""
        ell, self._open = self._open, None
        d_ell, self._d_open = self._d_open, None
        if d_ell is not None and not outage and len(self._d_lines) < RUN_WINDOW:
            j = bisect.bisect_right(self._d_lines, d_ell)
            self._d_lines.insert(j, d_ell)
            self._d_lens.insert(j, float(length))
            self._drop("mc")
        if ell is None:
            return
        j = bisect.bisect_right(self._lines, ell)
        self._lines.insert(j, ell)
        self._lens.insert(j, float(length))
        self._order.append(ell)
        if len(self._order) > RUN_WINDOW:
            old = self._order.pop(0)
            k = bisect.bisect_left(self._lines, old)
            del self._lines[k]
            del self._lens[k]
        self._drop("hc")

    def _drop(self, kinds: str) -> None:
        """Forget the cached bounds of these kinds (h: the hidden pool's, m: the mirror's, c: the
        mirror share's cap, which reads both pools): a run enters only its own pool."""
        for k in [k for k in self._cache if k[0] in kinds]:
            del self._cache[k]

    def __len__(self) -> int:
        return len(self._lines)

    # -------------------------------------------------------------- bound
    def p_data(self, margin_db: float) -> float:
        """The data leg's failure chance at margin x: the share of the residuals below -x."""
        r = self._res
        if r is None or len(r) == 0:
            return 1.0
        return bisect.bisect_left(r, -margin_db) / len(r)

    def hidden_share(self, margin_db: float, line_margin_db: float) -> float:
        """w(x): the posterior mean chance that a run starting now was started by the hidden part."""
        b = _line_bin(line_margin_db)
        n = float(self.trials[:b + 1].sum())
        k = float(self.starts[:b + 1].sum())
        if n < HIDDEN_MIN_TRIALS:  # too few at or below l: the lowest HIDDEN_MIN_TRIALS upwards
            c = np.cumsum(self.trials)
            top = int(np.searchsorted(c, HIDDEN_MIN_TRIALS))
            n, k = float(c[min(top, LINE_BINS - 1)]), float(self.starts[:top + 1].sum())
        if n <= 0.0:
            return 1.0
        pd = self.p_data(margin_db)
        if pd <= 0.0:
            return 1.0
        # the posterior's nodes, kept until a new start or 5 % more trials (cost: the kept ones are
        # from fewer trials with the same starts, so h is if anything high and w too: conservative)
        hit = self._h_nodes.get(b)
        if hit is None or hit[0] != k or n > 1.05 * hit[1]:
            hit = (k, n, special.betaincinv(k + 0.5, max(n - k, 0.0) + 0.5, _H_NODES))
            self._h_nodes[b] = hit
        h = hit[2]
        return float(np.mean(h / (h + (1.0 - h) * pd)))

    def bound(self, margin_db: float, line_margin_db: float) -> float | None:
        """The least k with w(x) P_H(L > k) <= alpha (w rounded up to the W_PER_OCTAVE grid) over the hidden
        runs of _pool at l (at least HIDDEN_MIN_RUNS), and (MIRROR) at least the mirror prior's
        bound; None: fewer than HIDDEN_MIN_RUNS hidden runs."""
        if len(self._lines) < HIDDEN_MIN_RUNS:
            return None
        kx = math.floor(margin_db / MARGIN_STEP_DB)
        kl = _line_bin(line_margin_db)
        ell = LINE_LO_DB + kl * LINE_STEP_DB  # rounded down
        # cached per pool and share, the share rounded up to the grid (a lower level: conservative)
        wk = w_key(self.hidden_share(kx * MARGIN_STEP_DB, ell))
        lo, hi = _pool(self._lines, ell, HIDDEN_MIN_RUNS)
        key = ("h", lo, hi, wk)  # by the pool's index range: many line bins share one pool
        if key in self._cache:
            q = self._cache[key]
        else:
            q = run_tail_bound(sorted(self._lens[lo:hi]), w_level(self.alpha, wk), self.cap)
            self._cache[key] = q
        if MIRROR:
            m = self._mirror_bound(kx * MARGIN_STEP_DB, ell, kl)
            if m is not None:
                q = m if q is None else max(q, m)
        return q

    def _mirror_bound(self, margin_db: float, ell: float, kl: int) -> float | None:
        """The mirror prior's bound: the data leg's runs (started at an unclear margin; the pool of
        _pool at l, at least MIRROR_MIN_RUNS) at level alpha / w_m, w_m (rounded up to the W_PER_OCTAVE grid)
        the share of runs a second leg like the data leg would start: rho / (rho + p_d(x) + h),
        rho the data leg's start rate over all messages at line margins <= l (posterior mean)."""
        if len(self._d_lines) < MIRROR_MIN_RUNS:
            return None
        lo, hi = self.mirror_pool(ell)
        b = _line_bin(ell)
        n = float(self.all_trials[:b + 1].sum())
        if n < HIDDEN_MIN_TRIALS:
            n = float(self.all_trials.sum())
            k = float(self.data_starts.sum())
        else:
            k = float(self.data_starts[:b + 1].sum())
        nc = float(self.trials[:b + 1].sum())
        kc = float(self.starts[:b + 1].sum())
        rho = (k + 0.5) / (n + 1.0)
        h = (kc + 0.5) / (nc + 1.0)
        w_m = rho / (rho + self.p_data(margin_db) + h)
        if MIRROR_CHECK:
            w_m = min(w_m, self._mirror_share_cap(ell, kl, lo, hi))
        wk = w_key(w_m)
        key = ("m", lo, hi, wk)
        if key not in self._cache:
            self._cache[key] = run_tail_bound(sorted(self._d_lens[lo:hi]), w_level(self.alpha, wk), self.cap)
        return self._cache[key]

    def mirror_pool(self, ell: float) -> tuple[int, int]:
        """The mirror prior's pool [lo, hi) of the data leg's runs at line margin l: _pool with at
        least MIRROR_POOL_LEAST of the runs below l where there are that many, and never more runs
        from above l than MIRROR_MIN_RUNS needs (under the premise a run above l is if anything
        shorter)."""
        below = bisect.bisect_right(self._d_lines, ell)
        return _pool(self._d_lines, ell, max(MIRROR_MIN_RUNS, min(MIRROR_POOL_LEAST, below)))

    def _mirror_share_cap(self, ell: float, kl: int, lo: int, hi: int) -> float:
        """An upper bound on pi, the share of the runs starting at a clear margin that are the
        mirror prior's (the unobserved leg's, like the data leg's), from the clear runs themselves.
        M the k-th shortest of the mirror pool's n runs [lo, hi): a run of that component is at
        least M with a chance s ~ Beta(n - k + 1, k) (stochastically more for discrete lengths and
        for a leg no better than the data leg), s_lo its lower quantile; pi s <= P(a clear run >=
        M) <= u, the Jeffreys upper quantile from the j of the hidden pool's m runs (at l) that
        long (bursts that long count too: u if anything high). So pi <= u / s_lo, the least over
        k at the MIRROR_CHECK_AT quantiles (both quantiles at MIRROR_CHECK_Q / their number), at
        most 1. At a margin x the mirror's share w_m is at most pi (the data leg adds runs there,
        never mirror ones). Few mirror runs give a low s_lo and few clear runs a high u: no cap.
        Cached per pair of pools until a run ends."""
        hlo, hhi = _pool(self._lines, ell, HIDDEN_MIN_RUNS)
        key = ("c", lo, hi, hlo, hhi)
        if key in self._cache:
            return self._cache[key]
        mirror = sorted(self._d_lens[lo:hi])
        n = len(mirror)
        hid = sorted(self._lens[hlo:hhi])
        m = len(hid)
        q = MIRROR_CHECK_Q / len(MIRROR_CHECK_AT)  # Bonferroni over the order statistics tried
        cap = 1.0
        for at in MIRROR_CHECK_AT:
            k = min(max(math.ceil(at * n), 1), n)  # M: the k-th shortest mirror run
            j = m - bisect.bisect_left(hid, mirror[k - 1])  # the clear runs at least M long
            s_lo = float(special.betaincinv(n - k + 1.0, float(k), q))
            u = 1.0 if j >= m else float(special.betaincinv(j + 0.5, m - j + 0.5, 1.0 - q))
            if s_lo > 0.0:
                cap = min(cap, u / s_lo)
        self._cache[key] = cap
        return cap
