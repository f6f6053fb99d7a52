"""A Gilbert-Elliott loss chain conditioned on decoding, fitted online: delta_max(t) from it.

The channel the estimator faces loses a message for two reasons: a burst (the chain's bad
state B, every message lost) or a fade below the decoding threshold in the good state G, with
a chance f(d) that grows with the distance (the mean SNR falls along the path-loss line). Per
message the chain moves first (G -> B with g, B -> G with r), then the message is lost in B,
or in G with chance f(d). This is the loss law of the bench's synthetic channels without
shadowing and of a SiK-style link with i.i.d. fading (proofs/README.md section 7, "A burst
model conditioned on decoding").

Fitted from the loss pattern alone (no SNR needed): a delivery proves the chain good, so the
record splits into independent episodes, each a run of losses between two deliveries started
from G; `em_pass` is the exact forward-backward over every stored run (scaled, numba-compiled),
giving the expected transitions and the expected good-state losses per 0.05-decade distance
bin, and the EM's M-step sets g, r and the per-bin f, the latter made non-decreasing in the
distance by pool-adjacent-violators (the fades' loss chance can only grow as the SNR falls).

The bound at the look-ahead distance d: the least k with P(L > k) <= alpha for a run that
starts there, L its length, computed by the same forward recursion with f along the distance
trend (d + v k dt, never assumed to improve beyond the farthest distance seen), averaged over
the posterior of the bad state's continuation c = 1 - r, Beta(1 + BB, BG) from the EM's
expected counts (the scale-invariant prior of model/loss_runs.py: for a pure burst channel
this is exactly the geometric predictive whose frequentist coverage is proven there). The
spec's p_bad_to_good, where given, is a prior worth PRIOR_WEIGHT transitions at first, its
weight shrinking as PRIOR_WEIGHT^2 / (PRIOR_WEIGHT + seen) as bad-state exits are seen.

Whether the model fits is tested on the same runs: under it, u_j = P(L >= l_j | run started)
of each run j is (super-)uniform, so the count of u_j <= GOF_LEVEL is binomial(n, <= GOF_LEVEL);
more than that at GOF_P significance (correlated shadowing makes long fade runs) and the
estimator keeps its model-free run bound (model/estimator.py `_delta_bound`).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import special, stats

from ._jit import njit

__all__ = ["BurstModel", "em_pass", "run_quantile", "pava_nondecreasing", "exact_run_tail", "L_CAP",
           "GE_MIN_RUNS"]

L_CAP = 400  # a run's first this many losses are fitted (a longer one is censored there)
GE_MIN_RUNS = 20  # completed runs before the model answers
EM_ITER = 5  # EM iterations per refit (warm-started from the last fit) ...
EM_ITER_FIRST = 30  # ... and at the first (EM is slow where fades and bursts overlap)
REFIT_SHARE = 0.1  # a refit once this share of the runs are new since the last (at least one) ...
REFIT_MAX = 16  # ... or this many (so the fit follows a changing channel)
REFIT_MESSAGES = 200  # ... or after this many messages with a run in progress (a frontier's long runs)
GE_MIN_EXITS = 3.0  # expected bad-state exits (with the prior's) before the model answers
PRIOR_WEIGHT = 20.0  # the spec's p_bad_to_good is worth this many transitions at first
SLICES_PER_HALVING = 8  # posterior slices of the continuation: 8 per halving of the upper tail mass
SLICE_HALVINGS = 20  # ... down to 2^-20 of mass (the rest counted as never ending: conservative)
GOF_LEVEL = 0.01  # the goodness-of-fit test counts the runs with P(L >= l | model) <= this
GOF_P = 0.001  # ... and rejects the model when that count is this unlikely under it
GOF_FISHER_P = 0.05  # ... or when Fisher's sum of -2 ln u_j is this unlikely (the whole lower tail)
K_MAX = 10_000  # the run quantile is searched up to this many losses (beyond: inf)
_EPS = 1e-9


@njit
def em_pass(pos_bin, start, length, complete, end_bin, f, g, r, gl, pit):
    """One E-step over all runs: the forward-backward of the two-state chain on each run (it
    starts from G, the delivery before it; a complete run ends in a delivery, so in G).
    Returns the expected transition counts (GB, GG, BG, BB) inside the runs (their first and
    last transitions included) and the log-likelihood; adds each lost position's posterior
    P(G) to gl[its bin] and writes pit[j] = P(L >= length_j | a run started) under the model."""
    gb = gg = bg = bb = 0.0
    loglik = 0.0
    nmax = 1
    for j in range(len(length)):
        if length[j] > nmax:
            nmax = length[j]
    aG = np.empty(nmax)
    aB = np.empty(nmax)
    for j in range(len(length)):
        s, n = start[j], length[j]
        f0 = f[pos_bin[s]]
        x, y = (1.0 - g) * f0, g
        c = x + y
        aG[0], aB[0] = x / c, y / c
        c0 = math.log(c)
        lp = c0
        for k in range(1, n):
            fk = f[pos_bin[s + k]]
            x = (aG[k - 1] * (1.0 - g) + aB[k - 1] * r) * fk
            y = aG[k - 1] * g + aB[k - 1] * (1.0 - r)
            c = x + y
            aG[k], aB[k] = x / c, y / c
            lp += math.log(c)
        pit[j] = math.exp(lp - c0)
        if complete[j]:
            fe = 1.0 - f[end_bin[j]]
            eG, eB = (1.0 - g) * fe, r * fe
        else:
            eG, eB = 1.0, 1.0
        z = aG[n - 1] * eG + aB[n - 1] * eB
        loglik += lp + math.log(z)
        # backward, normalised per position; the last position's posterior first
        bG, bB = eG, eB
        pG = aG[n - 1] * bG / z
        pB = 1.0 - pG
        if complete[j]:
            gg += pG
            bg += pB
        gl[pos_bin[s + n - 1]] += pG
        for k in range(n - 2, -1, -1):
            fk = f[pos_bin[s + k + 1]]
            # transitions k -> k + 1 with the emission at k + 1 and the backward there
            tGG = aG[k] * (1.0 - g) * fk * bG
            tGB = aG[k] * g * bB
            tBG = aB[k] * r * fk * bG
            tBB = aB[k] * (1.0 - r) * bB
            t = tGG + tGB + tBG + tBB
            gg += tGG / t
            gb += tGB / t
            bg += tBG / t
            bb += tBB / t
            nG = (1.0 - g) * fk * bG + g * bB
            nB = r * fk * bG + (1.0 - r) * bB
            m = nG + nB
            bG, bB = nG / m, nB / m
            pG = aG[k] * bG / (aG[k] * bG + aB[k] * bB)
            gl[pos_bin[s + k]] += pG
        # the first transition, from the delivery (G) into position 0
        pG0 = aG[0] * bG / (aG[0] * bG + aB[0] * bB)
        gg += pG0
        gb += 1.0 - pG0
    return gb, gg, bg, bb, loglik


@njit
def pava_nondecreasing(y, w):
    """Weighted pool-adjacent-violators: the least-squares non-decreasing fit of y (ordered
    by the covariate) with weights w > 0, one value per element."""
    n = len(y)
    val = np.empty(n)
    wt = np.empty(n)
    cnt = np.empty(n, dtype=np.int64)
    top = 0
    for i in range(n):
        val[top], wt[top], cnt[top] = y[i], w[i], 1
        top += 1
        while top > 1 and val[top - 1] < val[top - 2]:
            ww = wt[top - 1] + wt[top - 2]
            val[top - 2] = (val[top - 1] * wt[top - 1] + val[top - 2] * wt[top - 2]) / ww
            wt[top - 2] = ww
            cnt[top - 2] += cnt[top - 1]
            top -= 1
    out = np.empty(n)
    i = 0
    for b in range(top):
        for _ in range(cnt[b]):
            out[i] = val[b]
            i += 1
    return out


@njit
def run_quantile(fbin, d0, step_m, g, cs, ws, alpha, kmax, bin_decades, f_floor):
    """The least k with P(L > k) <= alpha for a run starting at distance d0 (L >= 1 losses),
    the good state's loss chance max(fbin[bin of d0 + k step_m], f_floor) at its k-th message, averaged over
    the bad state's continuation values cs (weights ws; their sum may be below 1: the rest
    is counted as a run that never ends). -1: not within kmax."""
    m = len(cs)
    last = len(fbin) - 1
    vG = np.empty(m)
    vB = np.empty(m)
    b = min(int(math.log10(max(d0, 1.0)) / bin_decades), last)
    f0 = max(fbin[b], f_floor)
    x, y = (1.0 - g) * f0, g
    for i in range(m):
        vG[i], vB[i] = x / (x + y), y / (x + y)
    rest = 1.0
    for i in range(m):
        rest -= ws[i]
    for k in range(1, kmax + 1):
        d = d0 + step_m * k
        b = min(int(math.log10(max(d, 1.0)) / bin_decades), last)
        fk = max(fbin[b], f_floor)
        tail = max(rest, 0.0)
        for i in range(m):
            r = 1.0 - cs[i]
            x = (vG[i] * (1.0 - g) + vB[i] * r) * fk
            y = vG[i] * g + vB[i] * cs[i]
            vG[i], vB[i] = x, y
            tail += ws[i] * (x + y)
        if tail <= alpha:  # P(L >= k + 1) <= alpha: P(L > k) <= alpha
            return k
    return -1


def exact_run_tail(g: float, r: float, f: float, k: int) -> float:
    """P(L > k) for a run of the chain with fixed parameters and a constant f (for tests)."""
    x, y = (1.0 - g) * f, g
    vG, vB = x / (x + y), y / (x + y)
    for _ in range(k):
        vG, vB = (vG * (1.0 - g) + vB * r) * f, vG * g + vB * (1.0 - r)
    return vG + vB


def _slices(a: float, b: float) -> tuple[np.ndarray, np.ndarray]:
    """Values of c ~ Beta(a, b) at the upper edges of slices of the posterior mass, 8 per
    halving of the upper tail (an upper Riemann sum of the run tail, which grows with c), and
    their weights; the last 2^-20 of the mass is left out (counted as never ending)."""
    j = np.arange(SLICES_PER_HALVING * SLICE_HALVINGS)
    lo = 1.0 - 0.5 ** (j / SLICES_PER_HALVING)
    hi = 1.0 - 0.5 ** ((j + 1) / SLICES_PER_HALVING)
    return np.asarray(special.betaincinv(a, b, hi), dtype=float), hi - lo


class BurstModel:
    """The loss record by episode (runs between deliveries) and the chain fitted to it."""

    def __init__(self, bins: int, bin_decades: float, alpha: float, prior_b2g: float | None = None,
                 window_runs: int = 4000) -> None:
        self.bins, self.bin_decades, self.alpha = bins, bin_decades, alpha
        self.prior_b2g = prior_b2g
        self.window_runs = window_runs
        self.delivered = np.zeros(bins)  # deliveries per bin: good-state trials without a loss
        self.ok_after_ok = 0  # deliveries after a delivery: G -> G, not lost
        self.runs: list[tuple[np.ndarray, bool, int]] = []  # (bins of the losses, complete, end bin)
        self._cur: list[int] = []
        self._censored = False  # the run in progress is longer than L_CAP
        self.g, self.r = 0.01, 0.5
        self.f = np.full(bins, 0.01)
        self.gl = np.zeros(bins)  # the last E-step's expected good-state losses per bin
        self.bb = self.bg = 0.0
        self.fitted_runs = 0
        self.epoch = 0
        self.fits = False  # the goodness-of-fit test passed at the last refit
        self.gof = (0, 0)  # (runs with u <= GOF_LEVEL, runs)
        self.fisher_p = 1.0  # Fisher's combined p of the runs' u_j
        self._slices: tuple[np.ndarray, np.ndarray] | None = None
        self._q_cache: dict[tuple[int, int, int], float] = {}
        self._prev_lost = False
        self._pending = 0
        self._since = 0  # messages since the last refit
        self.usable = False  # fitted, and enough bad-state exits seen to bound a burst

    # -------------------------------------------------------------- data
    def see(self, lost: bool, b: int) -> None:
        """One message's outcome in distance bin b (in time order)."""
        self._since += 1
        if lost:
            if len(self._cur) < L_CAP:
                self._cur.append(b)
            else:
                self._censored = True
        else:
            self.delivered[b] += 1.0
            if self._prev_lost:
                self.runs.append((np.asarray(self._cur, dtype=np.int64), not self._censored, b))
                self._cur = []
                self._censored = False
                self._pending += 1
                if len(self.runs) > self.window_runs:
                    del self.runs[0]
            else:
                self.ok_after_ok += 1
        self._prev_lost = lost

    def due(self) -> bool:
        """A refit is due: REFIT_SHARE of the runs ended since the last (at least one; the
        cost stays O(log n) refits over n runs) and there are GE_MIN_RUNS runs."""
        if len(self.runs) < GE_MIN_RUNS:
            return False
        return (self._pending >= min(max(1, math.ceil(REFIT_SHARE * self.fitted_runs)), REFIT_MAX)
                or (self._since >= REFIT_MESSAGES and (self._pending > 0 or len(self._cur) > 0)))

    # -------------------------------------------------------------- fit
    def refit(self, iterations: int | None = None) -> None:
        """EM from the last fit; then the posterior slices and the goodness of fit."""
        self._pending = self._since = 0
        runs = self.runs
        if self._cur:  # the run in progress, censored where it stands (a frontier's long run)
            runs = runs + [(np.asarray(self._cur, dtype=np.int64), False, 0)]
        n = len(runs)
        lens = np.array([len(x[0]) for x in runs], dtype=np.int64)
        start = np.zeros(n, dtype=np.int64)
        np.cumsum(lens[:-1], out=start[1:])
        pos = np.concatenate([x[0] for x in runs]) if n else np.zeros(0, dtype=np.int64)
        complete = np.array([x[1] for x in runs], dtype=np.bool_)
        end = np.array([x[2] for x in runs], dtype=np.int64)
        pit = np.zeros(n)
        if self.fitted_runs == 0:
            self._init_guess(lens, pos)
        if iterations is None:
            iterations = EM_ITER_FIRST if self.fitted_runs == 0 else EM_ITER
        for _ in range(iterations):
            gl = np.zeros(self.bins)
            f = np.clip(self.f, _EPS, 1.0 - _EPS)
            gb, gg, bg, bb, _ = em_pass(pos, start, lens, complete, end, f,
                                        min(max(self.g, _EPS), 1 - _EPS), min(max(self.r, _EPS), 1 - _EPS),
                                        gl, pit)
            gg += self.ok_after_ok
            self.g = gb / max(gb + gg, _EPS)
            pa, pb = self._prior()
            self.r = (bg + pa) / max(bg + bb + pa + pb, _EPS)
            self.bb, self.bg = bb, bg
            self.f = self._monotone_f(gl)
            self.gl = gl
        # the goodness of fit at the last E-step's parameters (one step before the final)
        k = int(np.sum(pit <= GOF_LEVEL))
        self.gof = (k, n)
        fisher = float(2.0 * np.sum(-np.log(np.maximum(pit, 1e-300))))
        self.fisher_p = float(stats.chi2.sf(fisher, 2 * n)) if n else 1.0
        count_ok = k == 0 or stats.binom.sf(k - 1, n, GOF_LEVEL) >= GOF_P
        self.fits = bool(count_ok and self.fisher_p >= GOF_FISHER_P)
        pa, pb = self._prior()
        # c = 1 - r ~ Beta(1 + BB + prior's continuations, BG + prior's exits)
        self._slices = _slices(1.0 + self.bb + pb, max(self.bg + pa, _EPS))
        self.usable = self.bg + pa >= GE_MIN_EXITS
        self.fitted_runs = n
        self.epoch += 1
        self._q_cache.clear()

    def _prior(self) -> tuple[float, float]:
        """(exits, continuations) of the bad state the spec's p_bad_to_good is worth now."""
        if self.prior_b2g is None:
            return 0.0, 0.0
        w = PRIOR_WEIGHT * PRIOR_WEIGHT / (PRIOR_WEIGHT + self.bg)
        return w * self.prior_b2g, w * (1.0 - self.prior_b2g)

    def _init_guess(self, lens: np.ndarray, pos: np.ndarray) -> None:
        """A start for EM: all losses bursts (r from the mean run), f from half the losses."""
        runs = max(len(lens), 1)
        self.r = min(max(runs / max(float(lens.sum()), 1.0), 0.05), 0.95)
        self.g = runs / max(runs + self.ok_after_ok, 1.0)
        gl = np.zeros(self.bins)
        np.add.at(gl, pos, 0.5)
        self.f = self._monotone_f(gl)

    def _monotone_f(self, gl: np.ndarray) -> np.ndarray:
        """Per bin the good state's loss share, gl / (gl + deliveries), made non-decreasing in
        the distance (weighted pool-adjacent-violators over the bins with trials); bins without
        trials take the nearer fitted value (beyond the farthest: the farthest)."""
        trials = gl + self.delivered
        seen = np.nonzero(trials > 0)[0]
        out = np.zeros(self.bins)
        if len(seen) == 0:
            return out + 0.01
        fit = pava_nondecreasing(gl[seen] / trials[seen], trials[seen])
        idx = np.searchsorted(seen, np.arange(self.bins), side="right") - 1
        out = np.where(idx >= 0, fit[np.maximum(idx, 0)], fit[0])
        return out

    # -------------------------------------------------------------- bound
    def quantile(self, d: float, step_m: float, f_floor: float = 0.0) -> float | None:
        """The run-length bound at distance d (the distance moving step_m per message), the
        good state's loss chance at least f_floor from d's bin on; None: not fitted yet; inf:
        beyond K_MAX."""
        if self._slices is None or not self.usable:
            return None
        # cached per refit on a conservative grid: d up to its bin's far edge (f is
        # non-decreasing in the distance), the step up to 1 mm, the floor up to 1/256
        b = min(int(math.log10(max(d, 1.0)) / self.bin_decades), self.bins - 1)
        key = (b, math.ceil(max(step_m, 0.0) * 1000.0), math.ceil(f_floor * 256.0))
        hit = self._q_cache.get(key)
        if hit is not None:
            return hit
        d_up = 10.0 ** ((b + 1) * self.bin_decades) * (1.0 - 1e-12)
        cs, ws = self._slices
        k = run_quantile(self.f, d_up, key[1] / 1000.0, min(max(self.g, 0.0), 1.0), cs, ws,
                         self.alpha, K_MAX, self.bin_decades, min(key[2] / 256.0, 1.0))
        q = math.inf if k < 0 else float(max(k, 1))
        self._q_cache[key] = q
        return q

    def trials(self) -> np.ndarray:
        """Per bin the expected good-state messages (deliveries + expected good-state losses)."""
        return self.delivered + self.gl

