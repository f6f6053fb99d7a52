"""A radio channel whose quality follows the vehicles' distance (paper Section 3).

Per message, at the distance d between the vehicles when it is sent:
* mean SNR from log-distance path loss: SNR_dB = P_t - PL0 - 10 n log10(d / 1 m) - N;
* small-scale Rician fading with factor K: power gain |h|^2, E|h|^2 = 1;
* a two-state Gilbert-Elliott chain (good/bad) for bursts: in "bad" every packet is lost;
  in "good" a packet is lost when the faded SNR is below the receiver's threshold;
* the sender adapts its rate to the SNR it estimates: R = eta B log2(1 + SNR);
* delay tau = tau_c (where a channel estimate is due) + bits / R + jitter.
The faded SNR is reported with each delivered message (the estimator's measurement).
Seeded and reproducible.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .channel import Channel, Fate, Message

__all__ = ["RadioSpec", "RadioChannel", "mean_snr_db", "rate_bps"]


@dataclass(frozen=True)
class RadioSpec:
    tx_power_dbm: float = 0.0
    path_loss_1m_db: float = 40.0
    path_loss_exponent: float = 2.5
    noise_dbm: float = -90.0
    bandwidth_hz: float = 20e3
    efficiency: float = 0.5  # share of the Shannon capacity the modem achieves
    rician_k: float = 4.0
    snr_min_db: float = 3.0  # below this the packet is not decoded
    p_good_to_bad: float = 0.02  # Gilbert-Elliott transitions, per message
    p_bad_to_good: float = 0.6
    jitter_s: float = 0.0
    seed: int = 0


def mean_snr_db(radio: RadioSpec, distance_m: float | np.ndarray) -> np.ndarray:
    d = np.maximum(np.asarray(distance_m, dtype=float), 1.0)
    return (radio.tx_power_dbm - radio.path_loss_1m_db - 10.0 * radio.path_loss_exponent
            * np.log10(d) - radio.noise_dbm)


def rate_bps(radio: RadioSpec, snr_db: float | np.ndarray) -> np.ndarray:
    snr = 10.0 ** (np.asarray(snr_db, dtype=float) / 10.0)
    return radio.efficiency * radio.bandwidth_hz * np.log2(1.0 + snr)


class RadioChannel(Channel):
    def __init__(self, radio: RadioSpec, tau_c_s: float, bits: dict[str, int]) -> None:
        self.radio = radio
        self.tau_c_s = tau_c_s
        self.bits = bits
        self.rng = np.random.default_rng(radio.seed)
        self.bad = False

    def draw(self, distance_m: float) -> tuple[bool, float]:
        """(decoded, faded SNR in dB) for one packet at this distance."""
        r = self.radio
        p = r.p_bad_to_good if self.bad else r.p_good_to_bad
        if self.rng.random() < p:
            self.bad = not self.bad
        k = r.rician_k
        los = math.sqrt(k / (k + 1.0))
        scatter = math.sqrt(1.0 / (2.0 * (k + 1.0)))
        h = complex(los + scatter * self.rng.standard_normal(), scatter * self.rng.standard_normal())
        snr_db = float(mean_snr_db(r, distance_m)) + 10.0 * math.log10(max(abs(h) ** 2, 1e-12))
        return (not self.bad) and snr_db >= r.snr_min_db, snr_db

    def fate(self, msg: Message) -> Fate:
        ok, snr_db = self.draw(msg.distance_m)
        estimate = msg.estimate and not msg.retransmission
        delay = (self.tau_c_s if estimate else 0.0) + self.bits[msg.kind] / float(
            rate_bps(self.radio, max(snr_db, self.radio.snr_min_db)))
        if self.radio.jitter_s > 0:
            delay += float(self.rng.uniform(0.0, self.radio.jitter_s))
        msg.payload["snr_db"] = snr_db
        return Fate(ok, delay)
