"""Benchmark the verification: obligations, and adversarial runs per second on 1 and 2 workers.

Prints: the time to discharge all obligations; the runs/s of one budgeted grid of paper-3
run four ways, side by side on the same cases (the in-process loop = 1 worker, the process
pool on 2 workers, a dask.distributed LocalCluster of 1 and of 2 worker processes), each
with its speed-up over the loop; then the mean CPU seconds per run of each leader kind
(every K-th case of the default grid) and what the default budget and a budget of 10^4
distinct runs cost at that rate, in the budget's order (pursuit starts last) and in the old one
(every dimension in turn). The verdicts
of the four sweeps must agree (a difference is printed as an error). Wall times include
starting the workers and their imports. Asserts nothing; the machine's load is printed.
Run: python bench/bench_check.py [--budget RUNS] [--spec paper-3] [--no-dask] [--estimate-every K]
The plain loop of the baseline commit, today's plain loop and the tree engine on 1 and 2 workers in
one table: python bench/bench_engine.py --part side.
"""

from __future__ import annotations

import argparse
import os
import time

from ebca.model.protocol import build_network
from ebca.model.spec import load_spec
from ebca.proofs.coverage import DEFAULT_BUDGET_RUNS, budget_grid
from ebca.proofs.exhaustive import Adversary, run_one, sweep
from ebca.proofs.obligations import discharge_all
from ebca.spec import SCENARIOS


def _cpu_by_kind_s(spec, every: int) -> dict[str, float]:
    """Mean CPU seconds per run of each leader kind, timed in-process on every `every`-th case
    of the default budget's grid (leader-major order: each leader is sampled)."""
    g = budget_grid(spec, runs=DEFAULT_BUDGET_RUNS)
    run_one((0, spec, Adversary("none"), {}))  # warm: guard compilation
    times: dict[str, list[float]] = {}
    for i in range(0, g.runs, every):
        adv = g.adversaries[i]
        t0 = time.process_time()
        run_one((i, spec, adv, {}))
        times.setdefault(adv.deviation, []).append(time.process_time() - t0)
    return {k: sum(v) / len(v) for k, v in times.items()}


def _estimate_cpu_s(spec, budget: int, cpu: dict[str, float], pursuits_last: bool = True
                    ) -> tuple[int, int, float]:
    g = budget_grid(spec, runs=budget, pursuits_last=pursuits_last)
    fallback = max(cpu.values())
    n_p = sum(a.deviation == "pursuit" for a in g.adversaries)
    return g.runs, n_p, sum(cpu.get(a.deviation, fallback) for a in g.adversaries)


def _verdicts(res) -> list:
    return sorted((a.to_json()["deviation"], a.t_dev_s, a.heading_deg, a.delay_s, a.delays_s, a.lost_data,
                   a.lost_requests) for a, _ in res.violations)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--spec", default="paper-3")
    ap.add_argument("--budget", type=int, default=24, help="runs of the benchmarked grid")
    ap.add_argument("--no-dask", action="store_true", help="skip the dask LocalCluster rows")
    ap.add_argument("--estimate-every", type=int, default=12, metavar="K",
                    help="time every K-th case of the default grid to estimate its cost and that of 10^4 "
                         "runs (0: skip)")
    args = ap.parse_args()
    spec = load_spec(SCENARIOS / f"{args.spec}.toml")
    print(f"load average at start: {' '.join(f'{x:.1f}' for x in os.getloadavg())} "
          f"on {os.cpu_count()} cores (figures under load are lower bounds of the speed)")
    net = build_network(spec)
    discharge_all(spec, net)  # warm imports (z3, sympy)
    t0 = time.perf_counter()
    certs = discharge_all(spec, net)
    print(f"obligations: {len(certs)} discharged in {time.perf_counter() - t0:.3f} s "
          f"({sum(c.holds for c in certs)} proved)")
    g = budget_grid(spec, runs=args.budget)
    print(f"benchmarked grid: {g.runs} distinct runs of {spec.name} (--budget {args.budget})")
    loop = sweep(spec, g, workers=1, advs=g.adversaries)
    base = loop.runs / loop.elapsed_s
    print(f"engine: {loop.engine} (the sweep's default; bench/bench_engine.py --part engines compares "
          f"tree and plain)")

    def row(name: str, res) -> None:  # printed as measured, so a long benchmark shows progress
        rate = res.runs / res.elapsed_s
        same = "" if _verdicts(res) == _verdicts(loop) else "  ERROR: verdicts differ from the loop"
        print(f"  {name:<30} {res.runs} runs in {res.elapsed_s:7.1f} s: {rate:6.3f} runs/s "
              f"(x{rate / base:.2f}); violations {len(res.violations)}; min s {res.min_separation_m:.3f} m"
              f"{same}", flush=True)

    row("in-process loop, 1 worker", loop)
    row("process pool, 2 workers", sweep(spec, g, workers=2, advs=g.adversaries))
    if not args.no_dask:
        from dask.distributed import LocalCluster

        for n in (1, 2):
            with LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                              dashboard_address=None) as cluster:
                row(f"dask LocalCluster, {n} worker(s)",
                    sweep(spec, g, scheduler=cluster.scheduler_address, advs=g.adversaries))
    if args.estimate_every:
        cpu = _cpu_by_kind_s(spec, args.estimate_every)
        print(f"CPU per run by leader (every {args.estimate_every}th case of the default grid, in-process): "
              + ", ".join(f"{k} {v:.2f} s" for k, v in cpu.items()), flush=True)
        for label, budget in (("default budget", DEFAULT_BUDGET_RUNS), ("budget 10^4", 10_000)):
            for order, last in (("pursuits last", True), ("old order", False)):
                n, n_p, est = _estimate_cpu_s(spec, budget, cpu, last)
                print(f"{label} ({budget}), {order}: {n} distinct runs ({n_p} pursuits): about {est:.0f} "
                      f"CPU-s, {est / 2 / 60:.1f} min on 2 cores")
    print(f"load average at end: {' '.join(f'{x:.1f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
