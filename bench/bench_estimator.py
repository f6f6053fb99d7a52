"""Benchmark: network-estimator update and bound time per event. Prints figures only."""

from __future__ import annotations

import time

import numpy as np
from ebca.model.channel import Message
from ebca.model.estimator import EstimatorSettings, NetworkEstimator
from ebca.model.radio import RadioChannel, RadioSpec


def main() -> None:
    radio = RadioSpec(seed=1)
    ch = RadioChannel(radio, 0.09, {"request": 64, "data": 2400, "ack": 64, "nack": 64})
    est = NetworkEstimator(radio, 0.09, 2400, 2.0, EstimatorSettings(confidence=0.999))
    rng = np.random.default_rng(0)
    samples = []
    for i in range(5000):
        d = float(rng.uniform(1, 20))
        m = Message("data", "LF", i * 0.2, i, True)
        m.distance_m = d
        f = ch.fate(m)
        samples.append((i * 0.2, d, m.payload["snr_db"] if f.delivered else None))
    t0 = time.perf_counter()
    for t, d, snr in samples:
        if snr is None:
            est.lost(t)
        else:
            est.delivered(t, d, snr)
    t_upd = (time.perf_counter() - t0) / len(samples)
    t0 = time.perf_counter()
    for _, d, _ in samples:
        est.bounds(d)
    t_b = (time.perf_counter() - t0) / len(samples)
    print(f"estimator update: {t_upd * 1e3:.4f} ms per measurement; bounds: {t_b * 1e3:.4f} ms "
          f"per query ({len(samples)} samples)")


if __name__ == "__main__":
    main()
