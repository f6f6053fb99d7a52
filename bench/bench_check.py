"""Benchmark the verification: obligations, and adversarial runs per second.

Prints: time to discharge all obligations; runs/s of the sweep on all cores versus a
plain one-run-at-a-time loop (the ratio is the parallel speed-up). Asserts nothing.
Run: python bench/bench_check.py [--grid quick|full]
"""

from __future__ import annotations

import argparse
import os
import time

from ebca.model.protocol import build_network
from ebca.model.spec import load_spec
from ebca.proofs.exhaustive import Grid, adversaries, sweep
from ebca.proofs.obligations import discharge_all
from ebca.spec import SCENARIOS


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--grid", choices=("quick", "full"), default="quick")
    args = ap.parse_args()
    spec = load_spec(SCENARIOS / "paper-3.toml")
    net = build_network(spec)
    discharge_all(spec, net)  # warm imports (z3, sympy)
    t0 = time.perf_counter()
    certs = discharge_all(spec, net)
    print(f"obligations: {len(certs)} discharged in {time.perf_counter() - t0:.3f} s "
          f"({sum(c.holds for c in certs)} proved)")
    grid = Grid.quick() if args.grid == "quick" else Grid.full()
    n = len(adversaries(spec, grid))
    plain = sweep(spec, grid, workers=1)
    par = sweep(spec, grid, workers=os.cpu_count())
    r1, rn = plain.runs / plain.elapsed_s, par.runs / par.elapsed_s
    print(f"sweep on paper-3 ({n} runs, {args.grid} grid): plain loop {r1:.2f} runs/s, "
          f"{par.workers} workers {rn:.2f} runs/s (x{rn / r1:.2f}); "
          f"violations {len(par.violations)}; min s {par.min_separation_m:.3f} m")


if __name__ == "__main__":
    main()
