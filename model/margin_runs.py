"""Loss runs below the deepest fade states seen: a run's stop chance fitted on its start margin.

model/shadow_runs.py bounds a run that starts at fade margin x by the runs that started at a
margin <= x (under its premise: deeper starts are no shorter). Where fewer than POOL_MIN runs
started that deep, it took the POOL_MIN lowest-margin runs: those started *above* x, so under
the same premise they are stochastically *shorter* than the run to bound, and the pool is
optimistic exactly where the runs are longest. On the bench that was where the misses were: 5
of the 9 loss runs not covered on shadowed channels 15, 16 and 402 started at a margin below
all but 0-2 of the runs seen (session-9 diagnosis, proofs/README.md section 7).

Extrapolating needs a model of how the run length grows as the margin falls. Choice: each loss
step of a run that started at margin x ends the run with chance s(x) = 1 / (1 + exp(-(a + b x))),
the run length geometric given x (the model of model/loss_runs.py with the continuation made a
function of the state), fitted by maximum likelihood over the FIT_RUNS lowest-margin runs (the
neighbourhood the extrapolation leaves from; a good state's burst runs far above would set the
slope otherwise). The bound is the posterior predictive: the least B with
E[(1 - s)^B] <= alpha, the expectation over eta = a + b x ~ N(eta_hat(x), se(x)^2) from the
inverse Fisher information (Gauss-Hermite). Few runs or a query far below them give a wide
se(x) and so a long bound: the honest answer where the data say little. The slope is not
forced positive: a fit that finds no dependence on the margin still widens with the distance
of x from the fitted runs through se(x).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import special

__all__ = ["MarginRunFit", "FIT_RUNS", "FIT_MIN_RUNS"]

FIT_RUNS = 60  # the stop chance is fitted over this many lowest-margin runs ...
FIT_MIN_RUNS = 10  # ... and answers only with at least this many (with 5: delta_max inf on up to 23 % more
# of the messages of channels with few runs, bench 110, 13, 15: a two-parameter fit on 5-9 runs says little)
NEWTON_ITER = 25
_GH_X, _GH_W = np.polynomial.hermite_e.hermegauss(40)  # probabilists' Gauss-Hermite: E over N(0, 1)
_GH_W = _GH_W / _GH_W.sum()


class MarginRunFit:
    """The logistic stop chance on the start margin, fitted to (margin, length) of past runs."""

    __slots__ = ("mu", "sd", "coef", "cov")

    def __init__(self, mu: float, sd: float, coef: np.ndarray, cov: np.ndarray) -> None:
        self.mu, self.sd, self.coef, self.cov = mu, sd, coef, cov

    @classmethod
    def fit(cls, margins_db: np.ndarray, lengths: np.ndarray) -> MarginRunFit | None:
        """Maximum likelihood (Newton) of the geometric runs with stop chance sigmoid(a + b z),
        z the standardised margin; None: too few runs, or no run ever continued or all stopped
        at once (the likelihood has no finite maximum)."""
        x = np.asarray(margins_db, dtype=float)
        n_len = np.asarray(lengths, dtype=float)
        if len(x) < FIT_MIN_RUNS or np.all(n_len <= 1.0):
            return None
        mu = float(x.mean())
        sd = float(x.std()) or 1.0
        z = (x - mu) / sd
        X = np.column_stack((np.ones_like(z), z))
        stops = len(x)
        conts = float(n_len.sum()) - stops
        # start at the pooled geometric fit (b = 0)
        coef = np.array([math.log(stops / conts), 0.0])
        info = np.eye(2)
        for _ in range(NEWTON_ITER):
            eta = X @ coef
            s = special.expit(eta)
            grad = X.T @ (1.0 - n_len * s)
            w = n_len * s * (1.0 - s)
            info = (X * w[:, None]).T @ X
            if not np.all(np.isfinite(info)) or np.linalg.det(info) <= 1e-12:
                return None
            step = np.linalg.solve(info, grad)
            coef = coef + step
            if float(np.max(np.abs(step))) < 1e-8:
                break
        if not np.all(np.isfinite(coef)):
            return None
        return cls(mu, sd, coef, np.linalg.inv(info))

    def eta(self, margin_db: float) -> tuple[float, float]:
        """The linear predictor at this margin and its standard error."""
        v = np.array([1.0, (margin_db - self.mu) / self.sd])
        return float(v @ self.coef), math.sqrt(max(float(v @ self.cov @ v), 0.0))

    def tail(self, margin_db: float, k: float) -> float:
        """The predictive P(L > k) of a run starting at this margin."""
        m, se = self.eta(margin_db)
        eta = m + se * _GH_X
        log_c = -np.logaddexp(0.0, eta)  # log(1 - sigmoid(eta))
        return float(np.dot(_GH_W, np.exp(k * log_c)))

    def bound(self, margin_db: float, alpha: float, cap: float) -> float:
        """The least k >= 1 with the predictive P(L > k) <= alpha; inf beyond cap."""
        if self.tail(margin_db, 1.0) <= alpha:
            return 1.0
        hi = 2.0
        while self.tail(margin_db, hi) > alpha:
            hi *= 2.0
            if hi > 2.0 * cap:
                return math.inf
        lo = hi / 2.0  # tail(lo) > alpha >= tail(hi)
        lo_i, hi_i = int(lo), int(hi)
        while hi_i - lo_i > 1:
            mid = (lo_i + hi_i) // 2
            if self.tail(margin_db, mid) <= alpha:
                hi_i = mid
            else:
                lo_i = mid
        return float(hi_i) if hi_i <= cap else math.inf
