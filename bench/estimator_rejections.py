"""Rows of generated clean channels the estimator rejects (impossible values, the SNR gate).

A rejected row is no delivery since session 13 (issue 12 items 1, 7); where a clean channel has
none, its bounds are those of before the change by construction. Prints counts only.

    python bench/estimator_rejections.py [FIRST_SEED] [CHANNELS] [MESSAGES]   (default 0 24 4000)
"""

from __future__ import annotations

import sys

import numpy as np
from ebca.model.channel_synth import draw_truth, generate
from ebca.model.estimator import EstimatorSettings, NetworkEstimator


def count(first: int, channels: int, n: int, use: str) -> dict[str, int]:
    """Rejections by reason over the channels (one-way delays or round trips, with the SNR)."""
    tot: dict[str, int] = {}
    for seed in range(first, first + channels):
        truth = draw_truth(np.random.default_rng(seed))
        m = generate(truth, n, seed)
        est = NetworkEstimator(None, 0.0, truth.bits_data, None, EstimatorSettings(confidence=0.999),
                               bits_request=truth.bits_request)
        for i in range(n):
            t, d = float(m.t_s[i]), float(m.distance_m[i])
            if m.delivered[i]:
                kw = {"rtt_s": float(m.rtt_s[i])} if use == "rtt" else {"delay_s": float(m.delay_s[i])}
                est.delivered(t, d, float(m.snr_db[i]), **kw)
            else:
                est.lost(t, d)
        for k, v in est.rejected_by.items():
            tot[k] = tot.get(k, 0) + v
            print(f"  {use} seed {seed}: {v} {k} ({truth.describe()})")
    return tot


def main() -> None:
    a = [int(x) for x in sys.argv[1:4]]
    first, channels, n = (a + [0, 24, 4000][len(a):])[:3]
    for use in ("delay", "rtt"):
        tot = count(first, channels, n, use)
        print(f"{use}: seeds {first}-{first + channels - 1}, {n} messages each: rejected {tot or 'none'}")


if __name__ == "__main__":
    main()
