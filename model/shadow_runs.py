"""Loss runs conditioned on the fade state: delta_max(t) where the shadowing is correlated.

Under correlated shadowing (an AR(1) shadow with a correlation time of seconds, a message
every 0.05-0.2 s) a loss run lasts while the shadow stays below the decoding threshold, so a
run that starts in a deep shadow is much longer than one that starts from a passing
small-scale fade. The Gilbert-Elliott chain (model/burst_model.py) assumes i.i.d. fades and
cannot express this; the distance-pooled run sample (model/estimator.py `_runs_near`) mixes
both kinds, so its bound is too short in a deep shadow (the session-7 misses: bench seeds 8,
15, 16, 17, 103, 106) and longer than needed outside one.

The fade state here is the margin x = line(d) + g - threshold (dB) at a run's first message:
the SNR line at the distance, g the predicted next fade of the recent fades (FadePredictor of
model/fade_predictor.py, fitted on this module's own record of the delivered messages' fades,
so it does not depend on the delay side), the decoding threshold. Premise (stochastic
monotonicity): a run that starts at a lower margin is no shorter in distribution, which holds
for a shadow below a threshold (the deeper it starts, the longer it takes to come back) and
for the distance (a lower mean SNR). Under it the runs that started at a margin <= x are a
sample whose every run is stochastically at least as long as a run starting at x, so the
loss-run bound of model/loss_runs.py (run_tail_bound: exact for geometric runs with few
samples) over any such pool covers a new run at x with probability >= 1 - alpha. The pool is
the runs that started within POOL_WINDOW_DB below x, at most the POOL_NEAR nearest: all runs
below x would be conservative too, but far too loose in a good state (a query 40 dB above the
threshold pooled the outage-edge runs: bench channel 109's median delta_max 29 -> 199 in a
first version, 147 with the 30 nearest below and no window, 51 with the 3-dB window).
Where fewer than POOL_MIN runs started that low, the POOL_MIN lowest-margin runs are taken
(the current state is deeper than nearly every run start seen: the nearest data). The query's
margin is rounded down to MARGIN_STEP_DB (a pool of deeper runs: conservative under the
premise) so the bound can be cached per refit.

Used only where the fades are correlated (the predictor explains at least FADE_R2_MIN of their
variance, as on the delay side) and the SNR is measured; the estimator takes the larger of this
bound and its distance-pooled one (proofs/README.md section 7, "Loss runs in a shadow").

Session 9 (proofs/README.md section 7, "Below the deepest run starts"): where fewer than
POOL_MIN runs started at or below x, the POOL_MIN lowest runs started *above* x and are, under
the premise, shorter than the run to bound; the bound is then at least the stop chance's fit on
the margin, extrapolated (model/margin_runs.py; from FIT_MIN_RUNS runs on, = POOL_MIN: an
earlier answer, from 5 runs, was tried and put delta_max at inf on many more messages). The
predictor is fitted out of sample (HELD_OUT): on the window's older fades, the latest
FADE_HOLDOUT (a quarter of the window at most) held out, and the runs that started among those
get their margins re-taken with it, so the pool's recent runs and the query share one
predictor that saw none of their fades.
"""

from __future__ import annotations

import bisect
import math

import numpy as np
from scipy.signal import lfilter

from .fade_predictor import FadePredictor
from .loss_runs import run_tail_bound
from .margin_runs import FIT_MIN_RUNS, FIT_RUNS, MarginRunFit

__all__ = ["ShadowRuns", "POOL_MIN", "POOL_NEAR", "MARGIN_STEP_DB", "FADE_REFIT"]

POOL_MIN = 10  # fewer runs at or below the margin than this: the POOL_MIN lowest-margin runs
POOL_NEAR = 30  # the pool: at most the POOL_NEAR runs that started at the highest margins at or below x ...
POOL_WINDOW_DB = 3.0  # ... and within this much below x (at least POOL_MIN of them)
MARGIN_STEP_DB = 0.25  # the query's margin is rounded down to this grid (cache; conservative)
FADE_REFIT = 250  # the fade predictor is refitted every this many new fades
FADE_WINDOW = 4000  # ... over at most this many of the latest fades
RUN_WINDOW = 4000  # completed runs kept (the oldest dropped)
# below all but POOL_MIN run starts the bound is at least the stop chance's fit on the margin,
# extrapolated (model/margin_runs.py): the POOL_MIN lowest runs started above x, so they alone are
# optimistic (the code also answers from FIT_MIN_RUNS runs on if that is set below POOL_MIN)
EXTRAPOLATE = True
# the fade predictor fitted out of sample: on the window's older fades, FADE_HOLDOUT held out, the
# held-out runs' margins re-taken with it (_refit_held_out); off: fitted on the whole window
HELD_OUT = True
FADE_HOLDOUT = 1000


class ShadowRuns:
    """The delivered messages' fades (for the fade predictor) and the completed loss runs with
    the margin at their start; the run bound conditioned on the margin now."""

    def __init__(self, alpha: float, cap: float) -> None:
        self.alpha, self.cap = alpha, cap
        self._fade = np.zeros(FADE_WINDOW)
        self._fade_t = np.zeros(FADE_WINDOW)
        self._fade_n = 0
        self._since_fit = 0
        self.pred: FadePredictor | None = None
        self._margins: list[float] = []  # sorted run-start margins ...
        self._lens: list[float] = []  # ... and the run lengths in the same order
        self._order: list[float] = []  # the margins in arrival order (the window's oldest first)
        self._order_len: list[float] = []  # ... their lengths
        self._start_n: list[int | None] = []  # ... the fades seen before each run (None: unknown)
        self._base: list[float] = []  # ... the margin without the predicted fade (line - threshold)
        self._started: tuple[int, float] | None = None  # the run in progress: (fades seen, base)
        self._cache: dict[int, float | None] = {}
        # run_tail_bound by the pool's index range (many margins share one pool); cleared with _cache
        self._pool_cache: dict[tuple[int, int], float | None] = {}
        self._fit: MarginRunFit | None | bool = False  # False: not fitted since the last run
        # the predictor's one-step residuals over its window (sorted, dB; None: no predictor) and
        # a count of its fits: the hidden-leg model reads the data leg's failure chance from them
        self.residuals: np.ndarray | None = None
        self.fits = 0

    # -------------------------------------------------------------- data
    def see_fade(self, t: float, fade_db: float) -> None:
        """A delivered message's fade (SNR minus the line) at time t; refits the predictor
        every FADE_REFIT fades (over the latest FADE_WINDOW, in time order)."""
        i = self._fade_n % FADE_WINDOW
        self._fade[i], self._fade_t[i] = fade_db, t
        self._fade_n += 1
        self._since_fit += 1
        if self.pred is not None:
            self.pred.see(fade_db, t)
        if self._since_fit >= FADE_REFIT:
            self._since_fit = 0
            n = min(self._fade_n, FADE_WINDOW)
            idx = (np.arange(self._fade_n - n, self._fade_n)) % FADE_WINDOW
            if HELD_OUT:
                self._refit_held_out(self._fade[idx], self._fade_t[idx])
            else:
                self.pred, g = FadePredictor.fit(self._fade[idx], self._fade_t[idx])
                self.residuals = None if self.pred is None else np.sort(self._fade[idx][1:] - g[1:])
            self.fits += 1
            self._cache.clear()
            self._pool_cache.clear()
            self._fit = False

    def _refit_held_out(self, fade: np.ndarray, t: np.ndarray) -> None:
        """The predictor fitted (lambda, beta, centre, whether to use it at all) on the window's
        older fades only, FADE_HOLDOUT held out (a quarter of the window at most); the runs that
        started among the held-out fades get their margins re-taken with it (their line and
        threshold as at their start, the fade it predicts for their first message), so they and
        the queries share one predictor that saw none of their fades (as the delay side's
        fit_held_out). Older runs keep the margins of the predictor of their time, also fitted
        before them."""
        n = len(fade)
        hold = min(FADE_HOLDOUT, n // 4)
        pred, _ = FadePredictor.fit(fade[:n - hold], t[:n - hold])
        self.pred = pred
        if pred is None:
            self.residuals = None
            return
        # the filter's state after each fade (from the centre at the window's start): the fade it
        # predicts for the next message, as predicted_fade(None) gives it then
        s = lfilter([1.0 - pred.lam], [1.0, -pred.lam], fade, zi=[pred.lam * pred.center])[0]
        # the one-step residuals (each fade minus the prediction from the fades before it)
        self.residuals = np.sort(fade[1:] - pred.beta * (s[:-1] - pred.center))
        pred.state, pred.t_last = float(s[-1]), float(t[-1])
        first = self._fade_n - hold  # the fade count where the held-out fades begin
        changed = False
        for j in range(len(self._start_n) - 1, -1, -1):
            c = self._start_n[j]
            if c is None or c <= first:
                if c is not None:
                    break
                continue
            # c fades were seen before the run: the last one is at window index c - 1 - (count - n)
            i = c - 1 - (self._fade_n - n)
            self._order[j] = self._base[j] + pred.beta * (float(s[i]) - pred.center)
            changed = True
        if changed:
            pairs = sorted(zip(self._order, self._order_len, strict=True), key=lambda p: p[0])
            self._margins = [p[0] for p in pairs]
            self._lens = [p[1] for p in pairs]

    def predicted_fade(self, t_next: float | None) -> float | None:
        """The predicted fade (dB) of a message at t_next (None: the fades are not correlated
        enough to predict, or too few seen). t_next None: the next message."""
        p = self.pred
        if p is None:
            return None
        return p.predict(p.t_last + p.spacing_s if t_next is None else t_next)

    def run_started(self, margin_db: float) -> None:
        """A loss run starts at this margin (taken with predicted_fade(None) now): remembered
        so that a later out-of-sample predictor can re-take it (_refit_held_out)."""
        g = self.predicted_fade(None)
        self._started = None if g is None else (self._fade_n, margin_db - g)

    def run_done(self, margin_db: float, length: int) -> None:
        """A completed loss run of `length` losses that started at this margin."""
        j = bisect.bisect_right(self._margins, margin_db)
        self._margins.insert(j, margin_db)
        self._lens.insert(j, float(length))
        self._order.append(margin_db)
        self._order_len.append(float(length))
        st = self._started
        self._start_n.append(None if st is None else st[0])
        self._base.append(math.nan if st is None else st[1])
        self._started = None
        if len(self._order) > RUN_WINDOW:
            old = self._order.pop(0)
            for lst in (self._order_len, self._start_n, self._base):
                del lst[0]
            k = bisect.bisect_left(self._margins, old)
            del self._margins[k]
            del self._lens[k]
        self._cache.clear()
        self._pool_cache.clear()
        self._fit = False

    def lowest_margin(self) -> float:
        """The lowest margin a run started at (inf: none)."""
        return self._margins[0] if self._margins else math.inf

    def __len__(self) -> int:
        return len(self._margins)

    # -------------------------------------------------------------- bound
    def bound(self, margin_db: float) -> float | None:
        """The run-length bound for a run starting at this margin x (rounded down to
        MARGIN_STEP_DB): run_tail_bound over the runs that started within POOL_WINDOW_DB below
        x, at most the POOL_NEAR nearest, at least the POOL_MIN nearest below (or the POOL_MIN
        lowest); where fewer than POOL_MIN started at or below x, at least the extrapolated
        stop-chance fit (margin_fit, EXTRAPOLATE); None: fewer than POOL_MIN runs in all (or
        FIT_MIN_RUNS, the fit on), or the fades are not correlated."""
        if self.pred is None or len(self._margins) < (FIT_MIN_RUNS if EXTRAPOLATE else POOL_MIN):
            return None
        key = math.floor(margin_db / MARGIN_STEP_DB)
        if key in self._cache:
            return self._cache[key]
        x = key * MARGIN_STEP_DB
        below = bisect.bisect_right(self._margins, x)
        q = None
        if len(self._margins) >= POOL_MIN:
            k = max(below, POOL_MIN)
            lo = max(min(bisect.bisect_left(self._margins, x - POOL_WINDOW_DB), k - POOL_MIN),
                     k - POOL_NEAR, 0)
            if (lo, k) in self._pool_cache:
                q = self._pool_cache[lo, k]
            else:
                q = run_tail_bound(sorted(self._lens[lo:k]), self.alpha, self.cap)
                self._pool_cache[lo, k] = q
        if EXTRAPOLATE and below < POOL_MIN:
            fit = self.margin_fit()
            if fit is not None:
                e = fit.bound(x, self.alpha, self.cap)
                q = e if q is None else max(q, e)
        self._cache[key] = q
        return q

    def margin_fit(self) -> MarginRunFit | None:
        """The stop chance's fit on the margin over the FIT_RUNS lowest-margin runs (cached until
        the next run ends)."""
        if self._fit is False:
            m = min(FIT_RUNS, len(self._margins))
            self._fit = MarginRunFit.fit(np.asarray(self._margins[:m]), np.asarray(self._lens[:m]))
        return self._fit

    def pool_size(self, margin_db: float) -> int:
        """How many runs started at a margin at most this one (rounded down as in bound)."""
        return bisect.bisect_right(self._margins, math.floor(margin_db / MARGIN_STEP_DB) * MARGIN_STEP_DB)
