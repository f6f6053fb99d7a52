"""Falsification: an adversary that searches for the smallest separation margin.

The grid of proofs/exhaustive.py samples the adversary's choices at fixed points; between
them a worse case may hide. This module searches: a cross-entropy method over
* the leader's deviation: switch to a heading, or pursue the follower (categorical);
* the deviation time t_dev in [0, horizon) and the heading in [0, 360) deg (Gaussians,
  t_dev clipped, heading wrapped);
* the delay of each of the first `messages` messages: one of `delay_levels` points of
  [0, tau_max] (both ends in; tau_max as the grid's, incl. the channel's worst delay where
  that exceeds a fixed tau_max), a categorical distribution per message;
* the loss pattern: one of the grid's patterns (within delta_max), categorical;
minimising the margin min_t s(t) - s_bar. Each iteration samples `population` cases, keeps
the best `elite` fraction and moves every distribution towards them (smoothing `alpha`).
Every case is run by exhaustive.run_one, i.e. the same automaton and simulator as `ebca
simulate` and the grid; a crash counts as margin -inf (a finding, never a pass).

The search is a falsifier, not a proof: a negative margin is a counterexample (replayable,
with every message fate); a positive lowest margin says only that this search did not
find one within its budget.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field

import numpy as np
from ebca.model.spec import Spec

from .exhaustive import Adversary, RunResult, _loss_sets, max_adversary_delay_s, run_one

__all__ = ["SearchSettings", "FalsifyResult", "falsify", "margin_m"]


@dataclass(frozen=True)
class SearchSettings:
    iterations: int = 6
    population: int = 16
    elite_fraction: float = 0.25
    alpha: float = 0.7  # weight of the elite in each update
    messages: int = 16  # per-message delays chosen for the first this many messages
    delay_levels: int = 3
    loss_window: int = 6
    max_losses: int = 1
    seed: int = 0


@dataclass
class FalsifyResult:
    best: Adversary
    best_margin_m: float
    best_run: RunResult
    evaluations: int
    history: list[float] = field(default_factory=list)  # lowest margin after each iteration

    @property
    def violated(self) -> bool:
        return self.best_margin_m < 0.0


def margin_m(spec: Spec, r: RunResult) -> float:
    """min_t s(t) - s_bar of a run; -inf for a crash or a run without a separation."""
    if r.error is not None or math.isnan(r.min_separation_m):
        return -math.inf
    if not r.collision_free:
        return min(r.min_separation_m - spec.s_bar_m, -0.0)
    return r.min_separation_m - spec.s_bar_m


class _Distribution:
    """The search distribution over the adversary's choices, and its cross-entropy update."""

    def __init__(self, spec: Spec, s: SearchSettings, start: Adversary | None) -> None:
        self.spec, self.s = spec, s
        tau = max_adversary_delay_s(spec)
        self.levels = np.array([tau * i / max(s.delay_levels - 1, 1) for i in range(s.delay_levels)]
                               if tau > 0 else [0.0])
        delta = spec.network.delta_max
        net = spec.network
        if delta == 0 and (net.loss_probability > 0 or net.losses):
            delta = 1
        self.losses = list(_loss_sets(s.loss_window, s.max_losses, delta)) if delta > 0 else [()]
        h = spec.horizon_s
        self.p_pursuit = 0.5
        self.t_mean, self.t_std = h / 2.0, h / 2.0
        self.h_mean, self.h_std = 180.0, 180.0
        self.p_delay = np.full((s.messages, len(self.levels)), 1.0 / len(self.levels))
        self.p_loss = np.full(len(self.losses), 1.0 / len(self.losses))
        if start is not None and start.deviation in ("switch", "pursuit") and math.isfinite(start.t_dev_s):
            self.p_pursuit = 0.75 if start.deviation == "pursuit" else 0.25
            self.t_mean, self.t_std = start.t_dev_s, h / 4.0
            self.h_mean, self.h_std = start.heading_deg, 90.0

    def sample(self, rng: np.random.Generator) -> tuple[Adversary, dict]:
        h = self.spec.horizon_s
        pursuit = bool(rng.random() < self.p_pursuit)
        t_dev = float(np.clip(rng.normal(self.t_mean, self.t_std), 0.0, h * (1 - 1e-9)))
        heading = float(rng.normal(self.h_mean, self.h_std)) % 360.0
        idx = [int(rng.choice(len(self.levels), p=row)) for row in self.p_delay]
        li = int(rng.choice(len(self.losses), p=self.p_loss))
        adv = Adversary("pursuit" if pursuit else "switch", round(t_dev, 6),
                        0.0 if pursuit else round(heading, 3), float(self.levels[idx[-1]]),
                        tuple(self.losses[li]), (), tuple(float(self.levels[i]) for i in idx))
        return adv, {"pursuit": pursuit, "t": t_dev, "h": heading, "delay": idx, "loss": li}

    def update(self, elite: list[dict]) -> None:
        a, n = self.s.alpha, len(elite)
        self.p_pursuit = (1 - a) * self.p_pursuit + a * sum(e["pursuit"] for e in elite) / n
        self.p_pursuit = float(np.clip(self.p_pursuit, 0.05, 0.95))
        ts = np.array([e["t"] for e in elite])
        self.t_mean = (1 - a) * self.t_mean + a * float(ts.mean())
        self.t_std = max((1 - a) * self.t_std + a * float(ts.std()), 0.05)
        hs = [e["h"] for e in elite if not e["pursuit"]]
        if hs:  # circular mean and spread of the headings
            rad = np.radians(hs)
            c, s = float(np.cos(rad).mean()), float(np.sin(rad).mean())
            mean = math.degrees(math.atan2(s, c)) % 360.0
            spread = math.degrees(math.sqrt(max(-2.0 * math.log(max(math.hypot(c, s), 1e-9)), 0.0)))
            d = (mean - self.h_mean + 180.0) % 360.0 - 180.0
            self.h_mean = (self.h_mean + a * d) % 360.0
            self.h_std = max((1 - a) * self.h_std + a * spread, 2.0)
        counts = np.zeros_like(self.p_delay)
        for e in elite:
            counts[np.arange(len(e["delay"])), e["delay"]] += 1.0
        self.p_delay = _floor((1 - a) * self.p_delay + a * counts / n)
        lc = np.bincount([e["loss"] for e in elite], minlength=len(self.losses)).astype(float)
        self.p_loss = _floor((1 - a) * self.p_loss + a * lc / n)


def _floor(p: np.ndarray, eps: float = 0.02) -> np.ndarray:
    """Keep every choice possible (no premature collapse), rows summing to 1."""
    p = np.maximum(p, eps)
    return p / p.sum(axis=-1, keepdims=True)


def falsify(spec: Spec, settings: SearchSettings | None = None, *, start: Adversary | None = None,
            overrides: dict[str, float] | None = None, workers: int = 1,
            progress: Callable[[int, float], None] | None = None) -> FalsifyResult:
    """Cross-entropy search for the lowest separation margin (see the module docstring).

    `start` (e.g. the grid's worst case) centres the first distribution; the search stops
    early once a violation is found."""
    s = settings or SearchSettings()
    rng = np.random.default_rng(s.seed)
    dist = _Distribution(spec, s, start)
    best: tuple[float, Adversary, RunResult] | None = None
    history: list[float] = []
    evaluations = 0
    pool = ProcessPoolExecutor(max_workers=workers) if workers > 1 else None
    try:
        for it in range(s.iterations):
            cases = [dist.sample(rng) for _ in range(s.population)]
            jobs = [(evaluations + i, spec, adv, dict(overrides or {})) for i, (adv, _) in enumerate(cases)]
            results = list(pool.map(run_one, jobs)) if pool else [run_one(j) for j in jobs]
            evaluations += len(jobs)
            scored = sorted(((margin_m(spec, r), i) for i, r in enumerate(results)), key=lambda x: x[0])
            m0, i0 = scored[0]
            if best is None or m0 < best[0]:
                best = (m0, cases[i0][0], results[i0])
            history.append(best[0])
            if progress:
                progress(it + 1, best[0])
            if best[0] < 0.0:
                break
            n_elite = max(2, int(round(s.elite_fraction * s.population)))
            dist.update([cases[i][1] for _, i in scored[:n_elite]])
    finally:
        if pool:
            pool.shutdown()
    assert best is not None
    return FalsifyResult(best[1], best[0], best[2], evaluations, history)
