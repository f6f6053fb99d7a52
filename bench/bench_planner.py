"""Benchmark the evasive planner: compiled candidate scoring vs the numpy reference path.

Prints (CPU seconds of this process; on a shared machine the steadier figure):
* the first-use JIT cost of model/planner_kernels (compile, or load from numba's cache);
* CPU ms per plan_evasive call over paper-3's and paper-3-quad's runs, numpy path and
  compiled path side by side, and whether every plan chosen was the same;
* `simulate paper-3` CPU s, paper-3-quad simulated s per CPU s, both paths;
* (with --baseline) the planner's CPU s in `simulate paper-3-quad` and the CPU ms per flatness
  feasibility check of a plan (flatness.plan_feasible, as vehicle.check_plan calls it) there;
* adversarial runs per CPU second on a few cases of paper-3's quick grid (run_one), both paths.
Asserts nothing. Run: python bench/bench_planner.py [--repeats N] [--numpy-only] [--cases N]
(--numpy-only forces the reference path everywhere: planner_kernels.enabled = False).
`--breakdown` instead prints where plan_evasive's CPU goes in the 22-run sweep sample below:
inclusive process time of its parts and of each compiled kernel (wrappers, a few us per call).

Before/after, side by side (`--baseline DIR`, DIR a source tree of the code to compare with,
e.g. `mkdir /tmp/base && git archive main | tar -x -C /tmp/base`): the same measurements run in
a subprocess on each tree (alternating, `--rounds N`, the least CPU figure of each kept, since
the machine is shared): plan_evasive CPU ms per call, `simulate paper-3` CPU s, paper-3-quad
simulated s per CPU s, and the 22-run sample of paper-3's default grid
(coverage.budget_grid(runs=240).adversaries[::10], plain engine, 1 worker): runs per CPU s and
the planner's CPU s in it; then whether both trees chose the same plans and gave the same
outcomes (verdicts and minimum separations of every run, every plan's fields).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def _cpu(fn) -> float:
    c0 = time.process_time()
    fn()
    return time.process_time() - c0


def measure(repeats: int) -> dict:
    """The before/after figures of this process's code (the tree it imports ebca from)."""
    from ebca.model import planner as pl
    from ebca.model import rules
    from ebca.model.simulator import simulate
    from ebca.model.spec import load_spec
    from ebca.proofs import coverage, exhaustive
    from ebca.spec import SCENARIOS

    orig = pl.plan_evasive
    calls: list[float] = []
    plans: list[str] = []

    def timed(*a, **k):
        c0 = time.process_time()
        p = orig(*a, **k)
        calls.append(time.process_time() - c0)
        plans.append(repr((p.kind, p.min_clearance_m, p.offset_m, p.blend_s, p.feasible, p.delay_s,
                           p.rejoin_time_s, type(p.trajectory).__name__)))
        return p

    from ebca.model import flatness

    feas_orig = flatness.plan_feasible
    feas: list[float] = []

    def timed_feasible(*a, **k):  # model/vehicle.check_plan imports it at each call: this wrapper
        c0 = time.process_time()
        r = feas_orig(*a, **k)
        feas.append(time.process_time() - c0)
        return r

    out: dict = {}
    spec3 = load_spec(SCENARIOS / "paper-3.toml")
    advs = coverage.budget_grid(spec3, runs=240).adversaries[::10]
    exhaustive.sweep(spec3, None, advs=advs[:2], workers=1, engine="plain")  # warm: every kernel loaded
    rules.plan_evasive = timed
    flatness.plan_feasible = timed_feasible
    try:
        for name in ("paper-3", "paper-3-quad"):
            spec = load_spec(SCENARIOS / f"{name}.toml")
            simulate(spec)
            calls.clear()
            cpus, plan_cpus, feas_ms = [], [], []
            for _ in range(repeats):
                n0 = len(calls)
                feas.clear()
                c0 = time.process_time()
                simulate(spec)
                cpus.append(time.process_time() - c0)
                n_calls, plan_s = len(calls) - n0, sum(calls[n0:])
                plan_cpus.append(plan_s)
                feas_ms.append(1e3 * sum(feas) / len(feas) if feas else float("nan"))
            cpu = min(cpus)
            out[name] = {"cpu_s": cpu, "sim_per_cpu": spec.horizon_s / cpu, "calls": n_calls,
                         "plan_ms": 1e3 * min(plan_cpus) / max(n_calls, 1), "plan_s": min(plan_cpus),
                         "feasible_ms": min(feas_ms), "feasible_calls": len(feas)}
        calls.clear()
        plans.clear()
        c0 = time.process_time()  # what sweep(workers=1, engine="plain") runs, each result kept
        res = [exhaustive.run_one((i, spec3, a, {})) for i, a in enumerate(advs)]
        cpu = time.process_time() - c0
    finally:
        rules.plan_evasive = orig
        flatness.plan_feasible = feas_orig
    out["sweep"] = {"runs": len(res), "cpu_s": cpu, "runs_per_cpu_s": len(res) / cpu, "plan_s": sum(calls),
                    "calls": len(calls), "plan_ms": 1e3 * sum(calls) / max(len(calls), 1)}
    out["outcomes"] = [repr((r.index, r.collision_free, r.first_violation_s, r.min_separation_m, r.error))
                       for r in res]
    out["plans"] = plans
    return out


def breakdown() -> None:
    """Inclusive CPU time of plan_evasive's parts and kernels over the 22-run sweep sample (each
    part wrapped where planner.py calls it; a kernel's figure is its own time, it calls nothing)."""
    import collections

    from ebca.model import plan_limits, rules
    from ebca.model import planner as pl
    from ebca.model import planner_kernels as pk
    from ebca.model.spec import load_spec
    from ebca.proofs import coverage, exhaustive
    from ebca.spec import SCENARIOS

    spent: dict[str, float] = collections.defaultdict(float)
    count: collections.Counter = collections.Counter()

    def wrap(owner, name: str, label: str) -> None:
        fn = getattr(owner, name)

        def timed(*a, **k):
            c0 = time.process_time()
            try:
                return fn(*a, **k)
            finally:
                spent[label] += time.process_time() - c0
                count[label] += 1
        setattr(owner, name, timed)

    spec3 = load_spec(SCENARIOS / "paper-3.toml")
    advs = coverage.budget_grid(spec3, runs=240).adversaries[::10]
    exhaustive.sweep(spec3, None, advs=advs, workers=1, engine="plain")  # warm: every kernel loaded
    for name in ("score_bumps", "score_targets", "score_offset_targets", "score_rejoin",
                 "straight_warp_rows_into", "interval_bounds_into", "hermite_basis_into"):
        wrap(pk, name, f"kernel {name}")
    for name in ("_plan_evasive_from", "_plan_warp_from", "_plan_arrive_aside", "_plan_rejoin",
                 "_hurry_warps", "_flyable", "_grid_samples", "_distinct_rows", "smooth_ramp",
                 "_blend_weights"):
        wrap(pl, name, name)
    for name in ("__init__", "evaluate", "evaluate_targets", "warp_targets"):
        wrap(pl._Family, name, f"_Family.{name}")
    for name in ("_norms", "_samples", "_interval_bounds"):
        wrap(plan_limits, name, f"plan_limits.{name}")
    orig = rules.plan_evasive
    wrap(pl, "plan_evasive", "plan_evasive")
    rules.plan_evasive = pl.plan_evasive
    try:
        c0 = time.process_time()
        for i, a in enumerate(advs):
            exhaustive.run_one((i, spec3, a, {}))
        total = time.process_time() - c0
    finally:
        rules.plan_evasive = orig
    pe = spent["plan_evasive"]
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores (CPU seconds under that load)")
    print(f"22-run sweep sample: {total:.3f} s CPU; plan_evasive {count['plan_evasive']} calls, {pe:.3f} s "
          f"({100 * pe / total:.0f} %), {1e3 * pe / max(count['plan_evasive'], 1):.2f} ms per call")
    for label, sec in sorted(spent.items(), key=lambda kv: -kv[1]):
        print(f"  {label:34s} {count[label]:6d} calls {1e3 * sec:9.1f} ms "
              f"{100 * sec / pe:6.1f} % of plan_evasive")


def _shim(tree: Path, into: Path) -> Path:
    """A directory that makes `import ebca` load the source tree `tree` (its top-level folders
    mapped as pyproject.toml maps them), ahead of this checkout's editable install."""
    pkg = into / "ebca"
    pkg.mkdir(parents=True)
    for f in (tree / "ebca").iterdir():
        (pkg / f.name).symlink_to(f)
    for sub in ("model", "proofs", "mavlink_bridge", "spec"):
        (pkg / sub).symlink_to(tree / sub)
    return into


def compare(baseline: Path, rounds: int, repeats: int) -> None:
    """Before (baseline tree) and after (this tree) side by side, each in its own process."""
    here = Path(__file__).resolve().parents[1]
    figures: dict[str, list[dict]] = {"before": [], "after": []}
    with tempfile.TemporaryDirectory() as tmp:
        envs = {"before": _shim(baseline.resolve(), Path(tmp) / "before"),
                "after": _shim(here, Path(tmp) / "after")}
        for _ in range(rounds):
            for label, path in envs.items():
                env = {**os.environ, "PYTHONPATH": str(path)}
                cmd = [sys.executable, __file__, "--json", "--repeats", str(repeats)]
                proc = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
                figures[label].append(json.loads(proc.stdout.strip().splitlines()[-1]))
    best = {k: v[0] for k, v in figures.items()}
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores: figures measured under that "
          f"load (CPU seconds; the best of {rounds} round(s) per row)")
    print(f"{'':48s}{'before':>12s}{'after':>12s}{'ratio':>8s}")

    def row(label: str, get, fmt: str = "{:12.3f}", higher_better: bool = False) -> None:
        pick = max if higher_better else min
        b, a = (pick(get(f) for f in figures[k]) for k in ("before", "after"))
        ratio = a / b if higher_better else b / a
        print(f"{label:48s}{fmt.format(b)}{fmt.format(a)}{ratio:7.2f}x")

    row("plan_evasive CPU ms/call, paper-3", lambda f: f["paper-3"]["plan_ms"], "{:12.1f}")
    row("plan_evasive CPU ms/call, paper-3-quad", lambda f: f["paper-3-quad"]["plan_ms"], "{:12.1f}")
    row("plan_evasive CPU ms/call, 22-run sweep sample", lambda f: f["sweep"]["plan_ms"], "{:12.1f}")
    row("planner CPU s in the 22-run sweep sample", lambda f: f["sweep"]["plan_s"])
    row("planner CPU s in simulate paper-3-quad", lambda f: f["paper-3-quad"]["plan_s"])
    row("flatness feasibility CPU ms per plan, paper-3-quad", lambda f: f["paper-3-quad"]["feasible_ms"])
    row("simulate paper-3 CPU s", lambda f: f["paper-3"]["cpu_s"])
    row("paper-3-quad simulated s per CPU s", lambda f: f["paper-3-quad"]["sim_per_cpu"], "{:12.1f}", True)
    row("22-run sweep sample: runs per CPU s", lambda f: f["sweep"]["runs_per_cpu_s"], "{:12.2f}", True)
    same_plans = best["before"]["plans"] == best["after"]["plans"]
    same_out = best["before"]["outcomes"] == best["after"]["outcomes"]
    print(f"the same plans chosen in the sweep sample ({len(best['after']['plans'])} calls): {same_plans}; "
          f"the same outcomes (verdicts, min separations): {same_out}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--cases", type=int, default=6, help="adversary cases of paper-3's quick grid")
    ap.add_argument("--numpy-only", action="store_true", help="force the numpy reference path")
    ap.add_argument("--baseline", type=Path, help="source tree to compare with (before/after side by side)")
    ap.add_argument("--rounds", type=int, default=1, help="alternating rounds of --baseline's comparison")
    ap.add_argument("--json", action="store_true", help=argparse.SUPPRESS)  # one tree's figures (internal)
    ap.add_argument("--breakdown", action="store_true", help="where plan_evasive's CPU goes (sweep sample)")
    args = ap.parse_args()
    if args.breakdown:
        breakdown()
        return
    if args.json:
        print(json.dumps(measure(args.repeats)))
        return
    if args.baseline is not None:
        compare(args.baseline, args.rounds, args.repeats)
        return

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
