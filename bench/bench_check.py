"""Benchmark the verification: obligations, and adversarial runs per second on 1 and 2 workers.

Prints: the time to discharge all obligations; the runs/s of one budgeted grid of paper-3
run four ways, side by side on the same cases (the in-process loop = 1 worker, the process
pool on 2 workers, a dask.distributed LocalCluster of 1 and of 2 worker processes), each
with its speed-up over the loop; the CPU seconds per plan run and per pursuit run; and what
the default budget and a budget of 10^4 distinct runs would take at that cost. The verdicts
of the four sweeps must agree (a difference is printed as an error). Wall times include
starting the workers and their imports. Asserts nothing; the machine's load is printed.
Run: python bench/bench_check.py [--budget RUNS] [--spec paper-3] [--no-dask]
"""

from __future__ import annotations

import argparse
import os
import time

from ebca.model.protocol import build_network
from ebca.model.spec import load_spec
from ebca.proofs.coverage import DEFAULT_BUDGET_RUNS, _counts, budget_grid
from ebca.proofs.exhaustive import Adversary, run_one, sweep
from ebca.proofs.obligations import discharge_all
from ebca.spec import SCENARIOS


def _cpu_per_run_s(spec) -> tuple[float, float]:
    """CPU seconds of one plan run and one pursuit run from t = 0 (the longest pursuit)."""
    out = []
    for adv in (Adversary("none"), Adversary("pursuit", 0.0)):
        t0 = time.process_time()
        run_one((0, spec, adv, {}))
        out.append(time.process_time() - t0)
    return out[0], out[1]


def _estimate_s(spec, budget: int, cpu: tuple[float, float], workers: int) -> tuple[int, int, float]:
    g = budget_grid(spec, runs=budget)
    n, n_p, _ = _counts(spec, g.resolution)
    return n, n_p, ((n - n_p) * cpu[0] + n_p * cpu[1]) / workers


def _verdicts(res) -> list:
    return sorted((a.to_json()["deviation"], a.t_dev_s, a.heading_deg, a.delay_s, a.delays_s, a.lost_data,
                   a.lost_requests) for a, _ in res.violations)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--spec", default="paper-3")
    ap.add_argument("--budget", type=int, default=24, help="runs of the benchmarked grid")
    ap.add_argument("--no-dask", action="store_true", help="skip the dask LocalCluster rows")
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
    cpu = _cpu_per_run_s(spec)
    print(f"CPU per run (in-process, warm): plan {cpu[0]:.2f} s, pursuit from t = 0 {cpu[1]:.2f} s")
    g = budget_grid(spec, runs=args.budget)
    print(f"benchmarked grid: {g.runs} distinct runs of {spec.name} (--budget {args.budget})")
    rows = []
    loop = sweep(spec, g, workers=1, advs=g.adversaries)
    rows.append(("in-process loop, 1 worker", loop))
    rows.append(("process pool, 2 workers", sweep(spec, g, workers=2, advs=g.adversaries)))
    if not args.no_dask:
        from dask.distributed import LocalCluster

        for n in (1, 2):
            with LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                              dashboard_address=None) as cluster:
                rows.append((f"dask LocalCluster, {n} worker(s)",
                             sweep(spec, g, scheduler=cluster.scheduler_address, advs=g.adversaries)))
    base = loop.runs / loop.elapsed_s
    for name, res in rows:
        rate = res.runs / res.elapsed_s
        same = "" if _verdicts(res) == _verdicts(loop) else "  ERROR: verdicts differ from the loop"
        print(f"  {name:<30} {res.runs} runs in {res.elapsed_s:7.1f} s: {rate:6.3f} runs/s "
              f"(x{rate / base:.2f}); violations {len(res.violations)}; min s {res.min_separation_m:.3f} m"
              f"{same}")
    for label, budget in (("default budget", DEFAULT_BUDGET_RUNS), ("budget 10^4", 10_000)):
        n, n_p, est = _estimate_s(spec, budget, cpu, 2)
        print(f"{label} ({budget}): {n} distinct runs ({n_p} pursuits): about {est / 60:.1f} min of "
              "CPU on 2 workers at the CPU cost above")
    print(f"load average at end: {' '.join(f'{x:.1f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
