"""Network estimator N: upper bounds tau_max(t) and delta_max(t) from measurements.

Filter (filterpy KalmanFilter, linear): the mean SNR in dB follows log-distance path
loss, SNR(d) = c0 - c1 * 10 log10(d), with unknown c0 (power budget) and c1 (path-loss
exponent) as a slowly drifting state x = [c0, c1]. The distance d is a known input, so
the measurement matrix H = [1, -10 log10 d] changes per sample; the model is linear in
x, so the plain Kalman filter is exact here (an EKF/UKF would add nothing). Each
delivered message reports its faded SNR z = SNR(d) + F, F = 10 log10 |h|^2 with Rician
|h|^2 (factor K known from the spec): z - E[F] is an unbiased measurement with
variance Var[F].

Delay bound at confidence c = 1 - alpha (split alpha/2 + alpha/2):
  SNR_q = H x - z_{1-alpha/2} sqrt(H P H^T) + F_{alpha/2},
F_{alpha/2} the lower fading quantile (noncentral chi-square, exact for Rician), and
tau_max = tau_c + bits / R(max(SNR_q, SNR_min)) + jitter, with R = eta B log2(1 + SNR)
the sender's rate: tau is decreasing in SNR, so P(tau <= tau_max) >= c. The bound is
evaluated at a look-ahead distance d + (v_L + v_F) T (the vehicles move until the next
messages). The prior is the radio's nominal link budget with wide uncertainty (6 dB, 0.5 in the
exponent); with little data P stays wide, SNR_q falls towards SNR_min and tau_max
towards the slowest decodable delay: conservative, never optimistic.

Loss bound: losses come in Gilbert-Elliott bursts; with q = P(loss | previous loss)
and a Beta(1, 1) prior updated on observed transitions, q_hi is its c-quantile and
delta_max = min{n >= 1 : q_hi^n <= alpha} (capped), the run length exceeded with
probability at most alpha.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from filterpy.kalman import KalmanFilter
from scipy import integrate, stats

from .radio import RadioSpec, rate_bps

__all__ = ["EstimatorSettings", "NetworkEstimator", "fading_db_stats", "Bounds"]


@dataclass(frozen=True)
class EstimatorSettings:
    confidence: float = 0.999
    lookahead_s: float = 1.0
    delta_max_cap: int = 10
    prior_c0_db: float | None = None  # None: from the radio's nominal link budget
    prior_c1: float | None = None  # None: the radio's nominal path-loss exponent
    prior_sd_c0_db: float = 6.0
    prior_sd_c1: float = 0.5
    drift_c0_db_per_sqrt_s: float = 0.3
    outlier_sigma: float = 6.0


@dataclass(frozen=True)
class Bounds:
    tau_max_s: float
    delta_max: int
    snr_low_db: float


@lru_cache(maxsize=64)
def fading_db_stats(k: float) -> tuple[float, float]:
    """Mean and variance of 10 log10 |h|^2 for Rician fading with E|h|^2 = 1."""
    dist = stats.ncx2(df=2, nc=2 * k, scale=1.0 / (2 * (k + 1)))
    f = lambda x: 10 * math.log10(max(x, 1e-300)) * dist.pdf(x)  # noqa: E731
    g = lambda x: (10 * math.log10(max(x, 1e-300))) ** 2 * dist.pdf(x)  # noqa: E731
    hi = float(dist.ppf(1 - 1e-12))
    mean = integrate.quad(f, 0, hi, limit=200)[0]
    m2 = integrate.quad(g, 0, hi, limit=200)[0]
    return mean, max(m2 - mean**2, 1e-6)


def fading_quantile_db(k: float, p: float) -> float:
    dist = stats.ncx2(df=2, nc=2 * k, scale=1.0 / (2 * (k + 1)))
    return 10 * math.log10(max(float(dist.ppf(p)), 1e-300))


class NetworkEstimator:
    def __init__(self, radio: RadioSpec, tau_c_s: float, bits_max: int, v_rel_max_mps: float,
                 settings: EstimatorSettings = EstimatorSettings()) -> None:
        if not 0.5 < settings.confidence < 1.0:
            raise ValueError("confidence must be in (0.5, 1)")
        self.radio, self.tau_c_s, self.bits_max = radio, tau_c_s, bits_max
        self.v_rel = v_rel_max_mps
        self.s = settings
        self.kf = KalmanFilter(dim_x=2, dim_z=1)
        c0 = settings.prior_c0_db
        if c0 is None:
            c0 = radio.tx_power_dbm - radio.path_loss_1m_db - radio.noise_dbm
        c1 = radio.path_loss_exponent if settings.prior_c1 is None else settings.prior_c1
        self.kf.x = np.array([[c0], [c1]])
        self.kf.P = np.diag([settings.prior_sd_c0_db**2, settings.prior_sd_c1**2])
        self.kf.F = np.eye(2)
        self.fade_mean_db, self.fade_var_db2 = fading_db_stats(radio.rician_k)
        self.kf.R = np.array([[self.fade_var_db2]])
        alpha = 1.0 - settings.confidence
        self.z_param = float(stats.norm.ppf(1.0 - alpha / 2.0))
        self.fade_q_db = fading_quantile_db(radio.rician_k, alpha / 2.0)
        self.t_last: float | None = None
        self.loss_after_loss = 0
        self.ok_after_loss = 0
        self.prev_lost = False
        self.samples = 0
        self.rejected = 0
        self.distance_m = 1.0

    # ---------------------------------------------------------------- updates
    def _predict_to(self, t: float) -> None:
        if self.t_last is not None and t > self.t_last:
            dt = t - self.t_last
            q = self.s.drift_c0_db_per_sqrt_s**2 * dt
            self.kf.predict(Q=np.diag([q, q * 1e-3]))
        self.t_last = t if self.t_last is None else max(self.t_last, t)

    def delivered(self, t: float, distance_m: float, snr_db: float | None) -> bool:
        """A message arrived; returns False when its measurement was rejected."""
        self._outcome(False)
        if distance_m is None or not math.isfinite(distance_m) or distance_m < 0:
            self.rejected += 1
            return False
        self.distance_m = max(float(distance_m), 1.0)
        if snr_db is None or not math.isfinite(snr_db) or abs(snr_db) > 200:
            self.rejected += 1
            return False
        self._predict_to(t)
        H = np.array([[1.0, -10.0 * math.log10(self.distance_m)]])
        z = float(snr_db) - self.fade_mean_db
        innov = z - float((H @ self.kf.x)[0, 0])
        s2 = float((H @ self.kf.P @ H.T)[0, 0]) + self.fade_var_db2
        if abs(innov) > self.s.outlier_sigma * math.sqrt(s2) and self.samples >= 3:
            self.rejected += 1
            return False
        self.kf.update(np.array([[z]]), H=H)
        self.samples += 1
        return True

    def lost(self, t: float) -> None:
        self._outcome(True)

    def _outcome(self, lost: bool) -> None:
        if self.prev_lost:
            if lost:
                self.loss_after_loss += 1
            else:
                self.ok_after_loss += 1
        self.prev_lost = lost

    # ---------------------------------------------------------------- bounds
    def bounds(self, distance_m: float | None = None) -> Bounds:
        d = self.distance_m if distance_m is None or not math.isfinite(distance_m) else distance_m
        d = max(d, 1.0) + self.v_rel * self.s.lookahead_s
        H = np.array([[1.0, -10.0 * math.log10(d)]])
        mean = float((H @ self.kf.x)[0, 0])
        sd = math.sqrt(max(float((H @ self.kf.P @ H.T)[0, 0]), 0.0))
        snr_low = mean - self.z_param * sd + self.fade_q_db
        snr_use = max(snr_low, self.radio.snr_min_db)
        tau = self.tau_c_s + self.bits_max / float(rate_bps(self.radio, snr_use)) + self.radio.jitter_s
        alpha = 1.0 - self.s.confidence
        q_hi = float(stats.beta.ppf(self.s.confidence, 1 + self.loss_after_loss, 1 + self.ok_after_loss))
        if q_hi <= 0.0:
            n = 1
        elif q_hi >= 1.0:
            n = self.s.delta_max_cap
        else:
            n = math.ceil(math.log(alpha) / math.log(q_hi))
        return Bounds(tau, int(min(max(n, 1), self.s.delta_max_cap)), snr_low)

    def state(self) -> dict[str, float]:
        x, P = self.kf.x.ravel(), self.kf.P
        return {"c0_db": float(x[0]), "c1": float(x[1]), "sd_c0_db": math.sqrt(P[0, 0]),
                "sd_c1": math.sqrt(P[1, 1]), "samples": self.samples, "rejected": self.rejected}
