"""Estimator versus a fixed optimistic tau_max on the degrading radio channel, over seeds.

For each variant (estimator / fixed tau_max as shipped: 0.10 s, 0.12 s before session 12;
clocks unsynchronised as shipped,
and synchronised), prints: runs collision-free, runs whose true leader left the
prediction set (the safety argument's premise) and by how much, deliveries later than
the tau_max in force, events without data, e2 escapes, messages, runs that reached the
destination, the smallest separation. Run:
python bench/compare_channel.py [N] [SCENARIO ...] [--clock unsynchronised|synchronised]
(the scenarios default to both, the clocks to both; the fixed one does not depend on the
estimator, so it can be run once and the estimator's re-run alone).
"""

from __future__ import annotations

import sys
from dataclasses import replace

import numpy as np
from ebca.model.outputs import summarize
from ebca.model.simulator import simulate
from ebca.model.spec import load_spec
from ebca.spec import SCENARIOS


def _row(spec) -> tuple[float, ...]:
    s = summarize(simulate(spec))
    return (s["collision_free"], s["leader_outside_set_m"], s["deliveries_later_than_tau_max"],
            s["events_without_data"], s["event_counts"]["e2"], s["messages_sent"],
            s["reached_destination"], s["min_separation_m"])


def main(n: int = 12, names: tuple[str, ...] = ("channel-degrading", "channel-degrading-fixed"),
         clocks: tuple[str, ...] = ("unsynchronised", "synchronised")) -> None:
    for clock in clocks:
        for name in names:
            base = load_spec(SCENARIOS / f"{name}.toml")
            rows = []
            for seed in range(n):
                net = replace(base.network, clock=clock, radio=replace(base.network.radio, seed=seed))
                rows.append(_row(replace(base, network=net)))
                r = rows[-1]
                print(f"  {name} {clock} radio seed {seed}: collision-free {bool(r[0])}, leader outside "
                      f"{r[1]:.3f} m, late {int(r[2])}, e2 {int(r[4])}, messages {int(r[5])}, "
                      f"min separation {r[7]:.3f} m", flush=True)
            a = np.array(rows, dtype=float)
            outside = a[:, 1] > 1e-9
            print(f"{name:24s} clock {clock:15s}: collision-free {int(a[:, 0].sum())}/{n}; "
                  f"leader outside the set in {int(outside.sum())}/{n} (max {a[:, 1].max():.3f} m); "
                  f"late deliveries {a[:, 2].mean():.1f}; events without data {a[:, 3].mean():.1f}; "
                  f"e2 {a[:, 4].mean():.1f}; messages {a[:, 5].mean():.1f}; "
                  f"reached destination {int(a[:, 6].sum())}/{n}; min separation {a[:, 7].min():.3f} m",
                  flush=True)


if __name__ == "__main__":
    args = sys.argv[1:]
    clocks: tuple[str, ...] = ("unsynchronised", "synchronised")
    if "--clock" in args:
        i = args.index("--clock")
        clocks = (args[i + 1],)
        del args[i:i + 2]
    main(int(args[0]) if args else 12, tuple(args[1:]) or ("channel-degrading", "channel-degrading-fixed"),
         clocks)
