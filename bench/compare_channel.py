"""Estimator versus a fixed optimistic tau_max on the degrading radio channel, over seeds.

Prints, for each variant: runs collision-free, mean e2 escapes, mean messages, runs that
reached the destination, smallest separation. Run: python bench/compare_channel.py [N]
"""

from __future__ import annotations

import sys
from dataclasses import replace

import numpy as np
from ebca.model.outputs import summarize
from ebca.model.simulator import simulate
from ebca.model.spec import load_spec
from ebca.spec import SCENARIOS


def main(n: int = 12) -> None:
    for name in ("channel-degrading", "channel-degrading-fixed"):
        base = load_spec(SCENARIOS / f"{name}.toml")
        rows = []
        for seed in range(n):
            radio = replace(base.network.radio, seed=seed)
            s = summarize(simulate(replace(base, network=replace(base.network, radio=radio))))
            rows.append((s["collision_free"], s["event_counts"]["e2"], s["messages_sent"],
                         s["reached_destination"], s["min_separation_m"]))
        a = np.array(rows, dtype=float)
        print(f"{name}: collision-free {int(a[:, 0].sum())}/{n}; mean e2 {a[:, 1].mean():.2f}; "
              f"mean messages {a[:, 2].mean():.1f}; reached destination {int(a[:, 3].sum())}/{n}; "
              f"min separation {a[:, 4].min():.3f} m")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 12)
