"""`ebca estimate --plot`: tau_max(t) over the measured delays, delta_max(t) over the loss runs."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .estimate_offline import EstimateResult  # noqa: E402

__all__ = ["estimate_plot"]


def estimate_plot(res: EstimateResult, path: Path) -> None:
    rows = res.rows
    t = np.array([r.t for r in rows])
    tau = np.array(res.tau_max_s, dtype=float)
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(10, 5), sharex=True)
    fin = np.isfinite(tau)
    a1.step(t[fin], tau[fin], where="post", color="b", lw=1, label="tau_max(t) (in force before each row)")
    # the early bounds (little data, wide prior) can be huge: show the range that matters
    top = 2.0 * float(np.percentile(tau[fin], 90)) if fin.any() else 1.0
    if (~fin).any():
        a1.plot(t[~fin], np.full((~fin).sum(), top * 1.05), "r|", ms=6,
                label="tau_max = inf (outage predicted)")
    one = [(r.t, r.delay_s) for r in rows if r.delivered and r.delay_s is not None and not r.reject]
    rtt = [(r.t, r.rtt_s) for r in rows if r.delivered and r.rtt_s is not None and not r.reject]
    if one:
        a1.plot(*zip(*one, strict=True), "k.", ms=2, label="measured one-way delay")
    elif rtt:
        a1.plot(*zip(*rtt, strict=True), ".", color="grey", ms=2, label="measured round trip")
    a1.set_ylim(0.0, top * 1.1)
    a1.set_ylabel("delay (s)")
    a1.legend(fontsize=7, loc="upper left")
    a1.grid(alpha=0.3)
    dm = np.array([v if math.isfinite(v) else np.nan for v in res.delta_max], dtype=float)
    a2.step(t, dm, where="post", color="m", lw=1, label="delta_max(t)")
    run, starts, lens = 0, [], []
    for r in rows:
        if r.reject:
            continue
        if not r.delivered:
            if run == 0:
                starts.append(r.t)
            run += 1
        elif run:
            lens.append(run)
            run = 0
    if run:
        lens.append(run)
    if lens:
        a2.plot(starts[: len(lens)], lens, "kv", ms=3, label="loss run (length, at its start)")
    a2.set_ylabel("consecutive losses")
    a2.set_xlabel("t (s)")
    a2.set_yscale("symlog", linthresh=10)
    a2.legend(fontsize=7, loc="upper left")
    a2.grid(alpha=0.3)
    a1.set_title("network estimator: bounds issued before each message vs what happened")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
