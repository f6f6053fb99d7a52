"""Loss-run length bounds from past runs: the small-sample law of a geometric run tail.

A Gilbert-Elliott bad state ends with the same chance at every step, so its loss runs are
geometric, P(L > k) = c^k (L >= 1 losses, c the continuation chance), and the far tail of any
finite Markov loss chain is geometric too. Given n past runs, the bound must cover a new run
with probability >= 1 - alpha *over the draw of the past runs* (frequentist), already with a
few dozen runs. proofs/README.md section 7 ("Loss runs, small samples") has the derivation.

Choice and reason: the Beta-predictive run tail under the scale-invariant prior on the stop
chance, Beta(1, 0) on c (density proportional to 1 / (1 - c)): P(E >= k) = prod_{i<k}
(a + i) / (a + b + i), a = 1 + the continuations seen, b = the stops seen. For exponential
run lengths this predictive is exactly the frequentist prediction bound (the pivot E / mean is
F-distributed whatever the rate); for the geometric its coverage is computed exactly by
`geometric_coverage` (a sum over the negative-binomial law of the continuations) and is
>= 1 - alpha on the tested grid (n 5..300, c 0.05..0.99, alpha 0.1..0.001). The previous
Beta(1, 1) prior counted one stop that was never seen: 0.947 at 30 runs for alpha = 0.05
(optimistic); a Clopper-Pearson bound on c with a split alpha is exact too, but 0.99999 at
alpha = 0.001 for 30 runs (about twice as long a bound: not tight).
"""

from __future__ import annotations

import bisect
import math

import numpy as np
from scipy import stats

__all__ = ["predictive_excess", "geometric_run_bound", "run_tail_bound", "geometric_coverage",
           "RUN_TAIL_MIN", "RUN_TAIL_SHARE"]

RUN_TAIL_MIN = 10  # the geometric tail is fitted over at least this many of the longest runs
RUN_TAIL_SHARE = 0.2  # ... and at least this share of them


def predictive_excess(continuations: float, stops: float, target: float, limit: float = 1e6) -> float:
    """The least k >= 0 with P(E >= k + 1) <= target, E a geometric excess whose continuation
    chance has the posterior Beta(1 + continuations, stops) (the scale-invariant prior); inf
    beyond limit. target >= 1: 0."""
    if target >= 1.0:
        return 0.0
    if stops <= 0:
        return math.inf  # no run has ended: nothing bounds the next one
    a, b = 1.0 + continuations, float(stops)
    target_log = math.log(target)

    def log_tail(k: float) -> float:  # log P(E >= k + 1)
        return (math.lgamma(a + k + 1) - math.lgamma(a) + math.lgamma(a + b) - math.lgamma(a + b + k + 1))

    if log_tail(0) <= target_log:
        return 0.0
    hi = 1.0
    while log_tail(hi) > target_log:
        hi *= 2.0
        if hi > 2.0 * limit:
            return math.inf
    lo = hi / 2.0 if hi > 1.0 else 0.0  # log_tail(lo) > target, log_tail(hi) <= target
    lo_i, hi_i = int(lo), int(hi)
    while hi_i - lo_i > 1:
        mid = (lo_i + hi_i) // 2
        if log_tail(mid) <= target_log:
            hi_i = mid
        else:
            lo_i = mid
    return float(hi_i) if hi_i <= limit else math.inf


def geometric_run_bound(lens: list[float] | np.ndarray, alpha: float, cap: float = math.inf) -> float | None:
    """A run length L a new geometric run (P(L > k) = c^k, L >= 1) exceeds with probability
    <= alpha over the draw of the past runs too: the whole sample's continuations (L - 1
    each) and stops (one each) in the scale-invariant predictive. None: no runs."""
    n = len(lens)
    if n == 0:
        return None
    cont = float(np.sum(lens)) - n
    k = predictive_excess(cont, n, alpha, cap)
    return 1.0 + k if 1.0 + k <= cap else math.inf


def run_tail_bound(lens_sorted: list[float], alpha: float, cap: float = math.inf) -> float | None:
    """A loss-run length a new run exceeds with probability <= alpha (None: under 3 runs).

    Peaks over a threshold with a geometric tail: u the m-th longest run (m = the larger of
    RUN_TAIL_MIN and RUN_TAIL_SHARE of the runs), the excesses E = L - u of the runs L >= u
    geometric (memoryless: for a geometric L the excess over any u is the same geometric),
    P(L >= u) counted conservatively, (m_u + 1) / (n + 1) (1 where u is the shortest run),
    and the excesses' tail the scale-invariant predictive (predictive_excess). Fitting above
    u lets a mixture (short fade runs, longer bursts) be judged by its heavier component. The
    answer is the least u + k with P(L >= u) P(E >= k + 1) <= alpha, and at least the whole
    sample's geometric_run_bound (exact for geometric runs: with a data-chosen u the tail fit
    alone covered 0.9467 at 30 runs, c = 0.9, alpha = 0.05); inf beyond cap."""
    n = len(lens_sorted)
    if n < 3:
        return None
    m = min(n, max(RUN_TAIL_MIN, math.ceil(RUN_TAIL_SHARE * n)))
    u = lens_sorted[n - m]
    lo = bisect.bisect_left(lens_sorted, u)
    m_u = n - lo
    excess = sum(lens_sorted[lo:]) - u * m_u
    p_u = 1.0 if lo == 0 else (m_u + 1) / (n + 1)
    limit = cap if math.isfinite(cap) else 1e6
    k = predictive_excess(excess, m_u, alpha / p_u, limit - u)
    pot = float(u + k) if u + k <= limit else math.inf
    # never below the whole sample's geometric fit: that one alone is exact for geometric runs
    # (geometric_coverage), the tail fit above u only guards a heavier component
    return max(pot, geometric_run_bound(lens_sorted, alpha, limit))


def geometric_coverage(n: int, c: float, alpha: float, bound=geometric_run_bound,
                       tol: float = 1e-12) -> float:
    """The exact frequentist coverage P(L_new <= bound(past runs)) of a bound fed n past
    geometric runs of continuation c: bound() depends on the past runs only through their sum
    (true for geometric_run_bound), whose continuations are negative binomial (n stops); the
    miss given the bound B is c^B. Summed to a remaining mass below tol."""
    dist = stats.nbinom(n, 1.0 - c)
    top = int(dist.ppf(1.0 - tol)) + 1
    s = np.arange(top + 1)
    pmf = dist.pmf(s)
    miss = 0.0
    for cont, p in zip(s, pmf, strict=True):
        if p <= 0.0:
            continue
        lens = np.ones(n)
        lens[0] += cont  # only the sum matters
        b = bound(lens, alpha)
        miss += p * (c ** b if math.isfinite(b) else 0.0)
    return 1.0 - miss - dist.sf(top)
