"""Benchmark the evasive planner: compiled candidate scoring vs the numpy reference path.

Prints (CPU seconds of this process; on a shared machine the steadier figure):
* the first-use JIT cost of model/planner_kernels (compile, or load from numba's cache);
* CPU ms per plan_evasive call over paper-3's and paper-3-quad's runs, numpy path and
  compiled path side by side, and whether every plan chosen was the same;
* `simulate paper-3` CPU s, paper-3-quad simulated s per CPU s, both paths;
* adversarial runs per CPU second on a few cases of paper-3's quick grid (run_one), both paths.
Asserts nothing. Run: python bench/bench_planner.py [--repeats N] [--numpy-only] [--cases N]
(--numpy-only forces the reference path everywhere: planner_kernels.enabled = False).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np


def _cpu(fn) -> float:
    c0 = time.process_time()
    fn()
    return time.process_time() - c0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--cases", type=int, default=6, help="adversary cases of paper-3's quick grid")
    ap.add_argument("--numpy-only", action="store_true", help="force the numpy reference path")
    args = ap.parse_args()

    t0 = time.process_time()
    from ebca.model import planner as pl
    from ebca.model import planner_kernels as pk
    from ebca.model.simulator import simulate
    from ebca.model.spec import load_spec
    from ebca.proofs.exhaustive import Grid, adversaries, run_one
    from ebca.spec import SCENARIOS
    print(f"imports: {time.process_time() - t0:.2f} s CPU; load average {os.getloadavg()[0]:.1f} "
          f"on {os.cpu_count()} cores (figures are under that load)")

    modes = [False] if args.numpy_only else [False, True]
    if pk.HAVE_NUMBA and not args.numpy_only:
        from ebca.model.trajectory import Polyline, StraightWithStop

        nominal = StraightWithStop(np.zeros(3), np.array([4.0, 0.0, 0.0]), 0.5, 1.0)
        lead = Polyline(np.array([[2.0, 2.0, 0.0], [2.0, -2.0, 0.0]]), 0.5)
        lim = pl.PlannerLimits(1.2, 14.0, 7.0, 1.6, 0.05, 0.05, 3.0)
        c0, w0 = time.process_time(), time.perf_counter()
        pl.plan_evasive(0.5, nominal, nominal, lead, lim)  # every kernel: compiled or loaded from cache
        print(f"first use of the planner kernels: {time.process_time() - c0:.2f} s CPU, "
              f"{time.perf_counter() - w0:.2f} s wall (numba cache=True: compiled once per install, "
              f"then loaded)")

    calls: dict[bool, list[float]] = {}
    chosen: dict[bool, list[tuple]] = {}
    orig = pl.plan_evasive

    def timed(mode):
        def wrapper(*a, **k):
            c0 = time.process_time()
            p = orig(*a, **k)
            calls[mode].append(time.process_time() - c0)
            chosen[mode].append((p.kind, p.min_clearance_m, p.offset_m, p.blend_s, p.feasible, p.delay_s))
            return p
        return wrapper

    import ebca.model.rules as rules

    for name in ("paper-3", "paper-3-quad"):
        spec = load_spec(SCENARIOS / f"{name}.toml")
        for mode in modes:
            pk.enabled = mode
            simulate(spec)  # warm
            calls[mode], chosen[mode] = [], []
            rules.plan_evasive = timed(mode)
            try:
                simulate(spec)
            finally:
                rules.plan_evasive = orig
            cpu = statistics.median(_cpu(lambda s=spec: simulate(s)) for _ in range(args.repeats))
            label = "compiled" if mode else "numpy   "
            print(f"{name} {label}: plan_evasive {1e3 * statistics.mean(calls[mode]):7.1f} ms CPU per call "
                  f"({len(calls[mode])} calls); simulate {cpu:.3f} s CPU = "
                  f"{spec.horizon_s / cpu:6.1f} simulated s per CPU s")
        if len(modes) == 2:
            print(f"{name}: the same plans on both paths: {chosen[False] == chosen[True]}")

    spec = load_spec(SCENARIOS / "paper-3.toml")
    advs = adversaries(spec, Grid.quick())
    pick = [advs[i] for i in np.linspace(0, len(advs) - 1, args.cases).astype(int)]
    verdicts: dict[bool, list] = {}
    for mode in modes:
        pk.enabled = mode
        run_one((0, spec, pick[0], {}))  # warm
        res: list = []
        cpu = _cpu(lambda r=res: r.extend(run_one((i, spec, a, {})) for i, a in enumerate(pick)))
        verdicts[mode] = [(r.collision_free, r.min_separation_m, r.error) for r in res]
        label = "compiled" if mode else "numpy   "
        print(f"paper-3 quick-grid adversaries {label}: {len(pick) / cpu:.2f} runs per CPU s "
              f"({len(pick)} cases, {cpu:.2f} s CPU)")
    if len(modes) == 2:
        print(f"adversaries: the same verdicts and min separations on both paths: "
              f"{verdicts[False] == verdicts[True]}")
    pk.enabled = True


if __name__ == "__main__":
    main()
