"""Time and peak memory of `simulate` at the loader's limits (the figures behind the ranges of
scenario.horizon_s, planner.grid_dt_s and planner.max_offset_m in spec/README.md).

Each case runs paper-3 in a fresh process (peak RSS is per process). Usage:
    python bench/bench_spec_limits.py                # a few horizons at the default planner
    python bench/bench_spec_limits.py 120:0.02:8     # horizon_s:grid_dt_s:max_offset_m ...
"""

from __future__ import annotations

import subprocess
import sys

CHILD = r"""
import copy, resource, sys, time, tomllib
from ebca.model.spec import parse_spec
from ebca.model.simulator import simulate
from ebca.spec import SCENARIOS
h, dt, off = (float(x) for x in sys.argv[1:4])
d = tomllib.loads((SCENARIOS / "paper-3.toml").read_text())
d["scenario"]["horizon_s"] = h
d["planner"] = {"grid_dt_s": dt, "max_offset_m": off}
spec = parse_spec(copy.deepcopy(d), "bench")
t0 = time.perf_counter()
simulate(spec)
print(f"{time.perf_counter() - t0:.2f} {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f}")
"""


def main(argv: list[str]) -> None:
    cases = [tuple(float(x) for x in a.split(":")) for a in argv] or [
        (12.0, 0.05, 4.0), (30.0, 0.05, 4.0), (60.0, 0.05, 4.0), (120.0, 0.05, 4.0)]
    print(f"{'horizon_s':>10} {'grid_dt_s':>10} {'max_offset_m':>13} {'wall_s':>8} {'peak_MB':>8}")
    for h, dt, off in cases:
        out = subprocess.run([sys.executable, "-c", CHILD, str(h), str(dt), str(off)],
                             capture_output=True, text=True, check=True).stdout.split()
        print(f"{h:>10g} {dt:>10g} {off:>13g} {out[0]:>8} {out[1]:>8}")


if __name__ == "__main__":
    main(sys.argv[1:])
