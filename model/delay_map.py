"""A monotone non-parametric delay map on the SNR: isotonic regression (pool adjacent violators).

The paper's map tau = tau_0 + bits / (eta B log2(1 + SNR)) is one decreasing function of the
SNR; a real radio's (rate steps of an adaptive modulation, retransmissions, a MAC's queueing)
need not have that shape, only the monotonicity: a better channel never makes the air time
longer. `IsotonicDelayMap` fits the least-squares non-increasing step function of the delay on
the SNR (scipy has no isotonic regression; sklearn is not a dependency). For speed and against
over-fitting, the SNRs are first binned on a BIN_DB grid and adjacent bins pooled until each
block holds at least MIN_BLOCK messages; PAV then merges blocks that violate the order.
The bound built on it (model/estimator.py `_joint_tail`) takes the conformal rank of
m(SNR_line + f_i) + r_i, r_i = y_i - m(SNR_i), exactly as for the parametric map.
"""

from __future__ import annotations

import numpy as np

__all__ = ["pava_nonincreasing", "IsotonicDelayMap", "BIN_DB", "MIN_BLOCK"]

BIN_DB = 0.25  # SNR grid of the pre-binning
MIN_BLOCK = 100  # messages per block at least (a block mean is then within ~ sd / 10 of the truth)


def pava_nonincreasing(y: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pool adjacent violators for a non-increasing fit of y (ordered by the covariate) with
    weights w. Returns (start index of each block, block value); values are non-increasing."""
    starts: list[int] = []
    vals: list[float] = []
    wts: list[float] = []
    for i in range(len(y)):
        starts.append(i)
        vals.append(float(y[i]))
        wts.append(float(w[i]))
        # a later block higher than the one before it violates the order: pool them
        while len(vals) > 1 and vals[-1] > vals[-2]:
            wv = wts[-1] + wts[-2]
            v = (vals[-1] * wts[-1] + vals[-2] * wts[-2]) / wv
            starts.pop()
            vals.pop()
            wts.pop()
            vals[-1], wts[-1] = v, wv
    return np.asarray(starts, dtype=int), np.asarray(vals, dtype=float)


class IsotonicDelayMap:
    """The non-increasing step map SNR (dB) -> delay (s), fitted from pairs.

    `edges[b]` is the lowest SNR of block b (ascending), `values[b]` its mean delay
    (non-increasing). A query between two edges takes the block at or below it, i.e. the one
    at the lower SNR side: the larger delay of the two neighbours' choice. Below the lowest
    edge there is no data: `support_db` says where the map is known."""

    __slots__ = ("edges", "values", "support_db", "n", "low_max_s")

    def __init__(self, edges: np.ndarray, values: np.ndarray, n: int, low_max_s: float) -> None:
        self.edges, self.values, self.n, self.low_max_s = edges, values, n, low_max_s
        self.support_db = float(edges[0]) if len(edges) else float("inf")

    @classmethod
    def fit(cls, snr_db: np.ndarray, delay_s: np.ndarray,
            min_block: int = MIN_BLOCK) -> IsotonicDelayMap | None:
        """None: fewer than 2 * min_block pairs (too few for two blocks)."""
        n = len(snr_db)
        if n < 2 * min_block:
            return None
        key = np.floor(np.asarray(snr_db) / BIN_DB).astype(np.int64)
        uniq, inv = np.unique(key, return_inverse=True)
        cnt = np.bincount(inv).astype(float)
        tot = np.bincount(inv, weights=delay_s)
        # pool adjacent bins (ascending SNR) until each holds min_block messages
        lo_edges, sums, counts = [], [], []
        acc_s = acc_c = 0.0
        first = None
        for b in range(len(uniq)):
            if first is None:
                first = uniq[b]
            acc_s += tot[b]
            acc_c += cnt[b]
            if acc_c >= min_block:
                lo_edges.append(first * BIN_DB)
                sums.append(acc_s)
                counts.append(acc_c)
                acc_s = acc_c = 0.0
                first = None
        if acc_c:  # the remainder joins the last block
            sums[-1] += acc_s
            counts[-1] += acc_c
        c = np.asarray(counts)
        starts, vals = pava_nonincreasing(np.asarray(sums) / c, c)
        edges = np.asarray(lo_edges)[starts]
        snr_db, delay_s = np.asarray(snr_db), np.asarray(delay_s)
        in_low = snr_db < edges[1] if len(edges) > 1 else np.ones(n, dtype=bool)
        return cls(edges, vals, n, float(delay_s[in_low].max()))

    def __call__(self, snr_db: np.ndarray) -> np.ndarray:
        """The fitted step value at each SNR (the block holding it; below the support the
        lowest block's): for residuals of the fitted pairs."""
        idx = np.searchsorted(self.edges, snr_db, side="right") - 1
        return self.values[np.clip(idx, 0, len(self.values) - 1)]

    def upper(self, snr_db: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """An upper envelope for a query, and where it is only the lowest block's maximum.

        At an SNR in block b >= 1 the value of block b - 1: for a non-increasing true map m,
        block b - 1's mean is over SNRs below edge b, so it is at least m(edge b) >= m(SNR) (up
        to the noise of a mean over >= MIN_BLOCK messages). In the lowest block or below it
        there is no block below: the largest delay measured in the lowest block (`low_max_s`),
        the map not extrapolated; the caller adds only a positive residual to it."""
        idx = np.searchsorted(self.edges, snr_db, side="right") - 1
        low = idx < 1
        return np.where(low, self.low_max_s, self.values[np.maximum(idx - 1, 0)]), low

    @property
    def upper_support_db(self) -> float:
        """The lowest SNR `upper` answers for (the second block's edge)."""
        return float(self.edges[1]) if len(self.edges) > 1 else float("inf")
