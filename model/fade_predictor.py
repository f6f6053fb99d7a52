"""A one-step predictor of the next message's fade from the recent fades (correlated shadowing).

The joint tail (model/estimator.py) treats each past message's fade f_i = SNR_i - line(d_i)
as an exchangeable draw. Where the shadowing is correlated over many messages (log-normal
shadowing with a correlation time of seconds at a message every 0.05-0.2 s), the recent fades
tell much of the next one: the unconditioned fade sample mixes the good and the bad shadow
states, so the bound must cover the bad state while the channel is in the good one.

`FadePredictor` is the best linear predictor of that kind, g = beta (S - mean S), S an
exponentially weighted mean of the past fades with forgetting factor lambda; lambda is chosen
from FADE_LAMBDAS and beta fitted by least squares over the pairs' fades in time order. The
estimator then takes the conformal rank over the residuals e_i = f_i - g_i (each g_i from the
fades before message i only, the same rule the query uses) and queries line(d) + g_now + e_i:
the bound conditions on the recent fades and keeps the conformal premise (exchangeable
residuals). Where the fades are i.i.d. (Rician, Rayleigh) the fit explains nothing and the
predictor is not used (R^2 below FADE_R2_MIN): the bound is the unconditioned one, unchanged.

After a gap (a loss or a missing measurement: more than FADE_GAP median spacings since the
previous pair) the predictor may only lower the fade (g <= 0), for the calibration pairs and
for the query alike: a loss is evidence of a deep fade the predictor did not see.

Out of sample (`fit_held_out`): the estimator fits lambda, beta, the centre and the choice to
use the predictor at all on earlier pairs than those it calibrates the bound on, then only runs
the filter (`apply`) over the calibration pairs: their residuals e_i and the next message's are
exchangeable given the fitting pairs, so the conformal rank keeps its level without the
in-sample optimism of two fitted parameters and a choice among six values.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import lfilter

__all__ = ["FadePredictor", "FADE_LAMBDAS", "FADE_R2_MIN", "FADE_GAP", "FADE_MIN_PAIRS"]

FADE_LAMBDAS = (0.0, 0.5, 0.8, 0.9, 0.95, 0.98)  # forgetting factors tried (0: the last fade)
FADE_R2_MIN = 0.02  # the predictor's share of the fades' variance below which it is not used
FADE_GAP = 1.5  # a gap of more than this many median spacings: the predictor may not raise the fade
FADE_MIN_PAIRS = 200  # fewer pairs than this: no predictor


class FadePredictor:
    """g = beta (S - center), S the exponentially weighted mean (forgetting lam) of the past fades."""

    __slots__ = ("lam", "beta", "center", "state", "t_last", "spacing_s", "r2")

    def __init__(self, lam: float, beta: float, center: float, state: float, t_last: float,
                 spacing_s: float, r2: float) -> None:
        self.lam, self.beta, self.center, self.state = lam, beta, center, state
        self.t_last, self.spacing_s, self.r2 = t_last, spacing_s, r2

    def see(self, fade_db: float, t: float) -> None:
        """A new fade (dB) at time t: the state moves on."""
        self.state = self.lam * self.state + (1.0 - self.lam) * fade_db
        self.t_last = t

    def predict(self, t_next: float) -> float:
        """The predicted fade (dB, relative to the pairs' mean) of a message at t_next."""
        g = self.beta * (self.state - self.center)
        return min(g, 0.0) if t_next - self.t_last > FADE_GAP * self.spacing_s else g

    def next_message(self, lookahead_s: float | None) -> bool:
        """Is a query with this look-ahead a bound for the next message (the predictor's one
        step)? A bound that stays in force for longer (online: the whole look-ahead) is not."""
        return lookahead_s is not None and lookahead_s <= FADE_GAP * self.spacing_s

    @classmethod
    def fit(cls, fade_db: np.ndarray, t_s: np.ndarray,
            lambdas: tuple[float, ...] | None = None) -> tuple[FadePredictor | None, np.ndarray]:
        """From the fades in time order: the predictor (None where it explains under FADE_R2_MIN
        of the variance, or too few pairs) and each pair's prediction g_i from the fades before
        it (zeros where None). lambdas: the forgetting factors to try (default FADE_LAMBDAS)."""
        n = len(fade_db)
        g = np.zeros(n)
        if n < FADE_MIN_PAIRS:
            return None, g
        gaps = np.diff(t_s)
        pos = gaps[gaps > 0]
        if len(pos) < n // 2:
            return None, g
        spacing = float(np.median(pos))
        f = np.asarray(fade_db, dtype=float)
        fc = f[1:] - f[1:].mean()
        vf = float(np.dot(fc, fc))
        if vf <= 0.0:
            return None, g
        best = None
        for lam in FADE_LAMBDAS if lambdas is None else lambdas:
            s = lfilter([1.0 - lam], [1.0, -lam], f, zi=[lam * f[0]])[0]  # S_i after fade i
            e = s[:-1]  # the state before message i (i >= 1)
            ec = e - e.mean()
            ve = float(np.dot(ec, ec))
            if ve <= 0.0:
                continue
            cov = float(np.dot(fc, ec))
            r2 = cov * cov / (vf * ve)
            if cov > 0.0 and (best is None or r2 > best[0]):
                best = (r2, lam, cov / ve, float(e.mean()), float(s[-1]), e)
        if best is None or best[0] < FADE_R2_MIN:
            return None, g
        r2, lam, beta, center, state, e = best
        g[1:] = beta * (e - center)
        after_gap = np.concatenate(([True], gaps > FADE_GAP * spacing))
        g[after_gap] = np.minimum(g[after_gap], 0.0)
        return cls(lam, beta, center, state, float(t_s[-1]), spacing, r2), g

    def apply(self, fade_db: np.ndarray, t_s: np.ndarray) -> np.ndarray:
        """The predictions g_i of fades in time order with this predictor's parameters (each
        from the fades before it, the first from the filter's centre), the same gap rule as the
        query; the state and time move to the end (the next message's prediction)."""
        f = np.asarray(fade_db, dtype=float)
        n = len(f)
        g = np.zeros(n)
        if n == 0:
            return g
        lam = self.lam
        # S_i after fade i, started from the centre (the mean state over the fitting pairs)
        s = lfilter([1.0 - lam], [1.0, -lam], f, zi=[lam * self.center])[0]
        g[0] = 0.0
        g[1:] = self.beta * (s[:-1] - self.center)
        gaps = np.diff(np.asarray(t_s, dtype=float))
        after_gap = np.concatenate(([True], gaps > FADE_GAP * self.spacing_s))
        g[after_gap] = np.minimum(g[after_gap], 0.0)
        self.state, self.t_last = float(s[-1]), float(t_s[-1])
        return g

    @classmethod
    def fit_held_out(cls, fade_db: np.ndarray, t_s: np.ndarray, n_fit: int,
                     lambdas: tuple[float, ...] | None = None) -> tuple[FadePredictor | None, np.ndarray]:
        """Fitted on the first n_fit fades only (lambda, beta, centre, and whether to use it),
        applied to all of them in time order: (the predictor with the state after the last fade,
        or None; g_i for every fade, zeros where None). Only the g_i from index n_fit on are
        out of sample: the caller calibrates on those."""
        g = np.zeros(len(fade_db))
        pred, _ = cls.fit(np.asarray(fade_db)[:n_fit], np.asarray(t_s)[:n_fit], lambdas)
        if pred is None:
            return None, g
        return pred, pred.apply(fade_db, t_s)

    def __repr__(self) -> str:
        return (f"FadePredictor(lam={self.lam}, beta={self.beta:.3f}, r2={self.r2:.3f}, "
                f"spacing={self.spacing_s:.3f} s)")

