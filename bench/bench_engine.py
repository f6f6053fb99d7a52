"""Benchmark: the engine before and after the per-run optimisations, side by side in one run.

For two source trees, the optimised one (this checkout) and a baseline commit (extracted
with `git archive` into a temporary folder), each measured in fresh interpreters:
* import of the CLI's simulate path (ebca.cli, outputs, simulator), s;
* `simulate paper-3` after imports: first run in the process (compiles the guards) and a
  second run, s;
* adversarial closed-loop runs of paper-3 per second (a fixed selection of the quick grid of
  proofs/exhaustive.py, one core, after one warm-up run);
* the event-time search (eqn 3 in the schedule and the simulator's signal guards: first_crossing,
  or event_crossing with its compiled kernel): calls and mean time per call during those runs, us.
Wall-clock figures and CPU-time figures (time.process_time of the measuring process) are both
printed: on a shared machine the CPU figures are the steadier ones.

Then (issue 11 items 2, 7) the sweep's engines side by side on the same budgeted grids of
paper-3 (default budgets 240, 2,400, 10^4; each in the budget's refinement order with pursuit
starts last and in the old order, every dimension in turn, `--orders`): the plain loop (every
case alone from t = 0; on an even sample of each grid, `--plain-sample`), the tree engine
(proofs/tree.py: common prefixes run once) on 1 worker and on 2: cases/s (wall) and cases
per CPU second (this process and its worker processes), the distinct runs the tree found and
their rate, its segments (nodes) and its sharing factor (lone-run simulated seconds per
simulated second), and whether the full rows' verdicts and minimum separations agree.

Prints figures; asserts nothing. The machine may be shared: compare the two columns of one
run, not figures of different runs.
Run: python bench/bench_engine.py [--baseline REV] [--runs N] [--rounds R] [--budgets 240,2400,10000]
     [--plain-sample K] [--rows plain1,tree1,tree2] [--orders new,old] [--sizes 2,4,8]
     [--part loop|engines|growth|side|all]
`--part side` prints the issue's item-7 table in one run: the baseline commit's plain loop, today's
plain loop on 1 and 2 workers and the tree engine on 1 and 2 workers, on the same `--runs` cases.
`--part versus --baseline main [--versus-budget N] [--rows plain1,plain2,tree1,tree2]` runs `ebca check
--budget N`'s cases on the baseline and on this checkout, each engine and worker count in fresh interpreters.
`--part profile [--stride K] [--profile-out FILE]` profiles the tree engine (cProfile on CPU time, one
process) over every K-th case of the spec's default budgeted grid and prints where the CPU goes, by
function group (nested calls inside their callers; the profiler's own overhead inflates the Python-heavy
rows); FILE gets the pstats of every function.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# The last commit before the optimisations of issue 11 (guards compiled once, batched leader).
BASELINE_REV = "bb36419"
_PACKAGES = ("model", "proofs", "spec", "mavlink_bridge")

_IMPORT = ("import time; t, c = time.perf_counter(), time.process_time(); import ebca.cli; "
           "from ebca.model.outputs import summarize; from ebca.model.simulator import simulate; "
           "import sys; print(time.perf_counter() - t); print(time.process_time() - c); "
           "print(int(any(m.startswith(('filterpy', 'scipy.stats')) for m in sys.modules)))")

_PRELUDE = ("import sys; sys.meta_path[:] = [f for f in sys.meta_path "
            "if 'editable' not in repr(f).lower()]\n")


def _child() -> None:
    """Measure in this interpreter (the tree on sys.path) and print one JSON line."""
    import time

    from ebca.model import simulator as sim_mod
    from ebca.model.outputs import summarize
    from ebca.model.simulator import simulate
    from ebca.model.spec import load_spec
    from ebca.proofs.exhaustive import Grid, adversaries, run_one
    from ebca.spec import SCENARIOS

    runs = int(os.environ["EBCA_BENCH_RUNS"])
    spec = load_spec(SCENARIOS / "paper-3.toml")
    sims = []
    for _ in range(2):
        t0, c0 = time.perf_counter(), time.process_time()
        summarize(simulate(spec))
        sims.append(time.perf_counter() - t0)
    sim_cpu = time.process_time() - c0
    advs = adversaries(spec, Grid.quick())
    stride = max(len(advs) // runs, 1)
    sel = [advs[i] for i in range(0, len(advs), stride)][:runs]
    run_one((0, spec, sel[0], {}))  # warm-up
    calls, spent, spent_cpu, depth = [0], [0.0], [0.0], [0]
    from ebca.model import events as ev_mod

    def timed(inner):
        def wrapper(*a, **k):
            depth[0] += 1
            t, c = time.perf_counter(), time.process_time()
            try:
                return inner(*a, **k)
            finally:
                depth[0] -= 1
                if depth[0] == 0:  # the outermost search only (the compiled one may fall back)
                    calls[0] += 1
                    spent[0] += time.perf_counter() - t
                    spent_cpu[0] += time.process_time() - c
        return wrapper

    # every event-time search: the simulator's signal guards and the schedule's (eqn 3), in
    # whichever form the tree has (first_crossing, or event_crossing with its compiled kernel)
    for mod in (sim_mod, ev_mod):
        for name in ("first_crossing", "event_crossing"):
            if hasattr(mod, name):
                setattr(mod, name, timed(getattr(mod, name)))
    t0, c0 = time.perf_counter(), time.process_time()
    for i, adv in enumerate(sel):
        run_one((i, spec, adv, {}))
    elapsed, cpu = time.perf_counter() - t0, time.process_time() - c0
    print(json.dumps({"simulate_first_s": sims[0], "simulate_again_s": sims[1],
                      "simulate_again_cpu_s": sim_cpu, "runs": len(sel),
                      "runs_per_s": len(sel) / elapsed, "runs_per_cpu_s": len(sel) / cpu,
                      "event_calls": calls[0], "event_us": 1e6 * spent[0] / max(calls[0], 1),
                      "event_cpu_us": 1e6 * spent_cpu[0] / max(calls[0], 1)}))


def _baseline_tree(rev: str, tmp: Path) -> Path:
    src, pkg = tmp / "src", tmp / "pkg"
    src.mkdir()
    pkg.mkdir()
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev], check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(src)], input=archive, check=True)
    shutil.copytree(src / "ebca", pkg / "ebca")
    for d in _PACKAGES:
        if (src / d).exists():
            (pkg / "ebca" / d).symlink_to(src / d)
    return pkg


def _current_tree(tmp: Path) -> Path:
    pkg = tmp / "cur"
    (pkg / "ebca").mkdir(parents=True)
    for f in (ROOT / "ebca").iterdir():
        (pkg / "ebca" / f.name).symlink_to(f)
    for d in _PACKAGES:
        (pkg / "ebca" / d).symlink_to(ROOT / d)
    return pkg


def _run(tree: Path, code: str, runs: int) -> str:
    env = dict(os.environ, PYTHONPATH=str(tree), EBCA_BENCH_RUNS=str(runs))
    return subprocess.run([sys.executable, "-c", _PRELUDE + code], cwd=tree, env=env, check=True,
                          capture_output=True, text=True).stdout


def _cpu_s() -> float:
    """CPU seconds of this process and of its reaped children (the pool's workers)."""
    import resource
    import time

    ch = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + ch.ru_utime + ch.ru_stime


def _engines(budgets: list[int], spec_name: str, plain_sample: int = 0,
             rows: str = "plain1,tree1,tree2", orders: str = "new") -> None:
    """The plain loop and the tree engine side by side on the same cases (see the docstring).

    Rows (`rows`): plain1 (every case alone, one worker), plain2, tree1 (one tree in this process),
    tree2 (the tree split into top-level groups on two worker processes). With plain_sample K > 0
    the plain loop runs every k-th case only (at most K cases; its runs/s is then an estimate of the
    whole grid's, marked "sampled") - at 10^4 cases the full plain loop takes hours.

    orders: the budget's refinement order(s), "new" (pursuit starts last, proofs/coverage.py) and/or
    "old" (every dimension in turn): the same budget of distinct runs, different cases; each order's
    rows are compared with that order's first full row."""
    import time

    from ebca.model.spec import load_spec
    from ebca.proofs.coverage import budget_grid
    from ebca.proofs.exhaustive import Adversary, run_one, sweep
    from ebca.spec import SCENARIOS

    spec = load_spec(SCENARIOS / f"{spec_name}.toml")
    run_one((0, spec, Adversary("none"), {}))  # warm: guard compilation, imports
    print(f"\nsweep engines on {spec_name} (load average {' '.join(f'{x:.1f}' for x in os.getloadavg())} on "
          f"{os.cpu_count()} cores; under load the figures are lower bounds)")
    print(f"{'budget':>7} {'order':>5} {'cases':>6} {'pursuits':>8} {'engine':>6} {'workers':>7} "
          f"{'wall s':>8} {'cases/s':>8} "
          f"{'CPU s':>8} {'cases/CPU s':>11} {'distinct runs':>13} {'runs/s':>7} {'segments':>8} "
          f"{'sharing':>7} {'bound':>6}  verdicts")

    def key(res, only=None):
        return sorted((repr(a.to_json()), r.first_violation_s, r.min_separation_m)
                      for a, r in res.violations if only is None or repr(a.to_json()) in only)

    for budget, order in [(b, o) for b in budgets for o in orders.split(",") if o]:
        g = budget_grid(spec, runs=budget, pursuits_last=order == "new")
        n_pursuits = sum(a.deviation == "pursuit" for a in g.adversaries)
        ref = None  # (violations, min s) of the first full row
        for row in [r for r in rows.split(",") if r]:
            engine, workers = row[:-1], int(row[-1])
            advs = g.adversaries
            sampled = engine == "plain" and plain_sample and len(advs) > plain_sample
            if sampled:
                stride = -(-len(advs) // plain_sample)
                advs = advs[::stride]
            c0, t0 = _cpu_s(), time.perf_counter()
            res = sweep(spec, g, workers=workers, advs=advs, engine=engine)
            wall, cpu = time.perf_counter() - t0, _cpu_s() - c0
            if sampled:
                same = f"sampled {len(advs)} of {g.runs}"
            else:
                same = "reference" if ref is None else (
                    "same" if (key(res), res.min_separation_m) == ref else "ERROR: differ")
                ref = ref or (key(res), res.min_separation_m)
            t = res.tree
            leaves = t.leaves if t else res.runs
            print(f"{budget:>7} {order:>5} {res.runs:>6} {n_pursuits:>8} {engine:>6} {workers:>7} "
                  f"{wall:>8.1f} {res.runs / wall:>8.3f} {cpu:>8.1f} {res.runs / cpu:>11.3f} {leaves:>13} "
                  f"{leaves / wall:>7.3f} {(t.nodes if t else res.runs):>8} "
                  f"{(f'{t.sharing_factor:.2f}' if t else '1.00'):>7} "
                  f"{(f'{t.sharing_bound:.2f}' if t else '1.00'):>6}  {same}; "
                  f"{len(res.violations)} violating, min s {res.min_separation_m:.4f} m", flush=True)


def _growth(spec_name: str, sizes: list[int]) -> None:
    """The cost per distinct case as one late-forking dimension grows, the others held (issue 11
    item 2): the tree engine on one worker, in this process, over (a) every data-loss pattern within
    delta_max of the first N data messages (plan leader, delays tau_max) and (b) switch deviations
    at n times i*H/n (one heading, v_L,max; no losses). CPU seconds per distinct case, the sharing
    factor and its bound (every distinct run still simulates its own tail after its last fork)."""
    import time

    from ebca.model.spec import load_spec
    from ebca.proofs.coverage import Resolution, grid_for_resolution
    from ebca.proofs.exhaustive import Adversary, run_one
    from ebca.proofs.tree import run_tree
    from ebca.spec import SCENARIOS

    spec = load_spec(SCENARIOS / f"{spec_name}.toml")
    run_one((0, spec, Adversary("none"), {}))  # warm
    tau = spec.network.tau_max_s
    print(f"\ncost per distinct case as a dimension grows ({spec_name}, tree engine, 1 worker; load average "
          f"{' '.join(f'{x:.1f}' for x in os.getloadavg())} on {os.cpu_count()} cores)")
    print(f"{'dimension':>22} {'n':>4} {'cases':>6} {'distinct':>8} {'segments':>8} {'CPU s':>7} "
          f"{'CPU s/case':>10} {'sharing':>7} {'bound':>6}")
    for n in sizes:
        grids = {
            "data-loss window N": [a for a in grid_for_resolution(spec, Resolution(
                delay_levels=2, data_loss_window=n)).adversaries
                if a.deviation == "none" and a.delay_s == tau],
            "deviation times n": [Adversary("switch", round(spec.horizon_s * i / n, 9), 90.0)
                                  for i in range(n)],
        }
        for label, advs in grids.items():
            c0 = time.process_time()
            _, st = run_tree(spec, list(enumerate(advs)))
            cpu = time.process_time() - c0
            print(f"{label:>22} {n:>4} {st.cases:>6} {st.leaves:>8} {st.nodes:>8} {cpu:>7.1f} "
                  f"{cpu / max(st.leaves, 1):>10.3f} {st.sharing_factor:>7.2f} {st.sharing_bound:>6.2f}",
                  flush=True)


_SIDE_CHILD = """
import json, os, time
from ebca.model.spec import load_spec
from ebca.proofs.exhaustive import Grid, adversaries, run_one
from ebca.spec import SCENARIOS
spec = load_spec(SCENARIOS / 'paper-3.toml')
advs = adversaries(spec, Grid.quick())
runs = int(os.environ['EBCA_BENCH_RUNS'])
sel = [advs[i] for i in range(0, len(advs), max(len(advs) // runs, 1))][:runs]
run_one((0, spec, sel[0], {}))
t0, c0 = time.perf_counter(), time.process_time()
res = [run_one((i, spec, a, {})) for i, a in enumerate(sel)]
print(json.dumps({'runs': len(res), 'wall_s': time.perf_counter() - t0, 'cpu_s': time.process_time() - c0,
                  'violating': sum(not r.collision_free for r in res),
                  'min_s': min(r.min_separation_m for r in res),
                  'cases': [[a.deviation, a.t_dev_s, a.heading_deg, a.delay_s, list(a.lost_data),
                             list(a.lost_requests)] for a in sel]}))
"""


_VERSUS_CHILD = """
import json, os, resource, time
from ebca.model.spec import load_spec
from ebca.proofs.coverage import budget_grid
from ebca.proofs.exhaustive import run_one, sweep
from ebca.spec import SCENARIOS
def cpu():
    ch = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + ch.ru_utime + ch.ru_stime
spec = load_spec(SCENARIOS / (os.environ['EBCA_BENCH_SPEC'] + '.toml'))
g = budget_grid(spec, runs=int(os.environ['EBCA_BENCH_RUNS']))
engine, workers = os.environ['EBCA_BENCH_ENGINE'], int(os.environ['EBCA_BENCH_WORKERS'])
run_one((0, spec, g.adversaries[-1], {}))
t0, c0 = time.perf_counter(), cpu()
res = sweep(spec, g, workers=workers, advs=g.adversaries, engine=engine)
print(json.dumps({'cases': len(g.adversaries), 'wall_s': time.perf_counter() - t0, 'cpu_s': cpu() - c0,
                  'violating': len(res.violations), 'min_s': res.min_separation_m}))
"""


def _versus(args: argparse.Namespace) -> None:
    """The baseline commit (default main) against this checkout on the same budgeted grid (`ebca check
    --budget RUNS`'s cases, `--versus-budget`): the plain loop and the tree engine on 1 and 2 workers,
    each row in a fresh interpreter of each tree (one warm-up run first: guards, JIT caches), the two
    trees alternated row by row so that a change of the machine's load hits both alike."""
    rows = [r for r in args.rows.split(",") if r]
    print(f"\n{args.spec} --budget {args.versus_budget}: baseline {args.baseline} against this checkout "
          f"(load average {' '.join(f'{x:.1f}' for x in os.getloadavg())} on {os.cpu_count()} cores; CPU s "
          "include the worker processes; wall excludes imports and the warm-up, includes the workers' start)")
    print(f"{'row':>8} {'tree':>14} {'cases':>6} {'wall s':>8} {'cases/s':>8} {'CPU s':>8} "
          f"{'cases/CPU s':>11} {'x CPU':>6}  verdicts")
    with tempfile.TemporaryDirectory() as d:
        trees = {args.baseline: _baseline_tree(args.baseline, Path(d)),
                 "this checkout": _current_tree(Path(d))}
        for row in rows:
            engine, workers = row[:-1], row[-1]
            got = {}
            for name, tree in trees.items():
                env = dict(os.environ, PYTHONPATH=str(tree), EBCA_BENCH_RUNS=str(args.versus_budget),
                           EBCA_BENCH_SPEC=args.spec, EBCA_BENCH_ENGINE=engine, EBCA_BENCH_WORKERS=workers)
                out = subprocess.run([sys.executable, "-c", _PRELUDE + _VERSUS_CHILD], cwd=tree, env=env,
                                     check=True, capture_output=True, text=True).stdout
                got[name] = json.loads(out.strip().splitlines()[-1])
            base = got[args.baseline]
            for name, r in got.items():
                verdict = (r["violating"], r["min_s"])
                same = "reference" if name == args.baseline else (
                    "same" if verdict == (base["violating"], base["min_s"]) else "ERROR: differ")
                print(f"{row:>8} {name:>14} {r['cases']:>6} {r['wall_s']:>8.1f} "
                      f"{r['cases'] / r['wall_s']:>8.2f} {r['cpu_s']:>8.1f} {r['cases'] / r['cpu_s']:>11.2f} "
                      f"{base['cpu_s'] / r['cpu_s']:>6.2f}  {same}: {r['violating']} violating, "
                      f"min s {r['min_s']!r} m", flush=True)


def _side(args: argparse.Namespace) -> None:
    """Issue 11 item 7 in one run, on the same cases: the plain loop of the baseline commit (every
    case alone, before the per-run optimisations), today's plain loop (the optimised one-at-a-time
    loop) on 1 and 2 workers, and the tree engine on 1 and 2 workers. The cases are an even selection
    of `--runs` of paper-3's quick grid (the baseline knows that grid; it has no budgeted one)."""
    import time

    from ebca.model.spec import load_spec
    from ebca.proofs.exhaustive import Grid, adversaries, run_one, sweep
    from ebca.spec import SCENARIOS

    spec = load_spec(SCENARIOS / "paper-3.toml")
    advs = adversaries(spec, Grid.quick())
    sel = [advs[i] for i in range(0, len(advs), max(len(advs) // args.runs, 1))][:args.runs]
    print(f"\nside by side, {len(sel)} cases of paper-3's quick grid (load average "
          f"{' '.join(f'{x:.1f}' for x in os.getloadavg())} on {os.cpu_count()} cores; under load the "
          "figures are lower bounds; wall excludes imports and one warm-up run, includes the workers' start)")
    print(f"{'row':>34} {'wall s':>8} {'runs/s':>8} {'CPU s':>8} {'runs/CPU s':>10} {'x wall':>7} "
          f"{'x CPU':>6}  verdicts")
    rows = []
    with tempfile.TemporaryDirectory() as d:
        base = json.loads(_run(_baseline_tree(args.baseline, Path(d)), _SIDE_CHILD, len(sel))
                          .strip().splitlines()[-1])
    mine = [[a.deviation, a.t_dev_s, a.heading_deg, a.delay_s, list(a.lost_data), list(a.lost_requests)]
            for a in sel]
    if json.loads(json.dumps(mine)) != base["cases"]:
        print("ERROR: the baseline's quick grid selects other cases; its row is not comparable")
    rows.append((f"plain loop, baseline {args.baseline}, 1 worker", base["wall_s"], base["cpu_s"],
                 (base["violating"], round(base["min_s"], 9))))
    run_one((0, spec, sel[0], {}))  # warm, as the baseline's child is
    for engine, workers in (("plain", 1), ("plain", 2), ("tree", 1), ("tree", 2)):
        c0, t0 = _cpu_s(), time.perf_counter()
        res = sweep(spec, Grid.quick(), workers=workers, advs=sel, engine=engine)
        label = "plain loop, optimised" if engine == "plain" else "tree engine"
        rows.append((f"{label}, {workers} worker(s)", time.perf_counter() - t0, _cpu_s() - c0,
                     (len(res.violations), round(res.min_separation_m, 9))))
    # the speed-ups are over the baseline's loop; the verdicts are compared with today's plain loop (the
    # baseline runs the rules of its own commit, which later issues changed on purpose)
    ref_wall, ref_cpu, ref = rows[0][1], rows[0][2], rows[1][3]
    for k, (name, wall, cpu, verdict) in enumerate(rows):
        same = ("baseline's own rules" if k == 0 else "reference" if k == 1 else
                "same" if verdict == ref else "ERROR: differ")
        print(f"{name:>34} {wall:>8.1f} {len(sel) / wall:>8.3f} {cpu:>8.1f} {len(sel) / cpu:>10.3f} "
              f"{ref_wall / wall:>7.2f} {ref_cpu / cpu:>6.2f}  {same}: {verdict[0]} violating, "
              f"min s {verdict[1]:.4f} m", flush=True)


def main() -> None:
    if os.environ.get("EBCA_BENCH_CHILD"):
        _child()
        return
    ap = argparse.ArgumentParser()
    ap.add_argument("--baseline", default=BASELINE_REV, help="git revision of the plain loop")
    ap.add_argument("--runs", type=int, default=12, help="adversarial runs per tree and round")
    ap.add_argument("--rounds", type=int, default=1,
                    help="alternate the trees this many times; the median of each figure is printed")
    ap.add_argument("--budgets", default="240,2400,10000",
                    help="budgets (distinct runs) of the engines' comparison")
    ap.add_argument("--plain-sample", type=int, default=120,
                    help="the plain loop runs at most this many cases of each grid, evenly spread (0: all)")
    ap.add_argument("--rows", default="plain1,tree1,tree2",
                    help="engine+workers rows, e.g. plain1,plain2,tree1,tree2")
    ap.add_argument("--spec", default="paper-3", help="the engines' comparison's spec")
    ap.add_argument("--orders", default="new,old",
                    help="the budget's refinement orders to compare: new (pursuits last), old (in turn)")
    ap.add_argument("--sizes", default="2,4,8", help="the growth part's dimension sizes")
    ap.add_argument("--stride", type=int, default=6, help="the profile part's every K-th case")
    ap.add_argument("--profile-out", help="the profile part also writes its pstats file here")
    ap.add_argument("--versus-budget", type=int, default=120, help="the versus part's budget (distinct runs)")
    ap.add_argument("--part", choices=("loop", "engines", "growth", "side", "versus", "profile", "all"),
                    default="all",
                    help="loop: this tree against the baseline; engines: plain against tree; side: the "
                         "baseline's plain loop, today's and the tree on 1 and 2 workers in one table")
    args = ap.parse_args()
    if args.part == "profile":
        _profile(args.spec, args.stride, args.profile_out)
        return
    if args.part == "versus":  # (not in "all": its baseline is main, the others' the pre-issue commit)
        _versus(args)
        return
    if args.part in ("side", "all"):
        _side(args)
    if args.part in ("loop", "all"):
        _loop(args)
    if args.part in ("engines", "all"):
        _engines([int(b) for b in args.budgets.split(",") if b], args.spec, args.plain_sample, args.rows,
                 args.orders)
    if args.part in ("growth", "all"):
        _growth(args.spec, [int(n) for n in args.sizes.split(",") if n])


def _loop(args: argparse.Namespace) -> None:
    import statistics

    with tempfile.TemporaryDirectory() as d:
        trees = {"baseline " + args.baseline: _baseline_tree(args.baseline, Path(d)),
                 "optimised (this tree)": _current_tree(Path(d))}
        samples: dict[str, list[dict]] = {n: [] for n in trees}
        for _ in range(args.rounds):  # alternated, so a change of load hits both trees alike
            for name, tree in trees.items():
                imp = _run(tree, _IMPORT, args.runs).split()
                child = ("import os; os.environ['EBCA_BENCH_CHILD'] = '1'; import runpy; "
                         f"runpy.run_path({str(ROOT / 'bench' / 'bench_engine.py')!r}, run_name='__main__')")
                res = json.loads(_run(tree, child, args.runs).strip().splitlines()[-1])
                samples[name].append({"import_s": float(imp[0]), "import_cpu_s": float(imp[1]),
                                      "estimator_imported": bool(int(imp[2])),
                                      **res})
        rows = {n: {k: (statistics.median(x[k] for x in v) if isinstance(v[0][k], float) else v[0][k])
                    for k in v[0]} for n, v in samples.items()}
    names = list(rows)
    print(f"{'':34s}" + "".join(f"{n:>26s}" for n in names))
    labels = [("CLI simulate-path import, s", "import_s", "{:.2f}"),
              ("CLI simulate-path import, CPU s", "import_cpu_s", "{:.2f}"),
              ("filterpy/scipy.stats imported", "estimator_imported", "{}"),
              ("simulate paper-3, first run, s", "simulate_first_s", "{:.3f}"),
              ("simulate paper-3, again, s", "simulate_again_s", "{:.3f}"),
              ("simulate paper-3, again, CPU s", "simulate_again_cpu_s", "{:.3f}"),
              ("adversarial runs (quick grid)", "runs", "{}"),
              ("runs per second, one core", "runs_per_s", "{:.3f}"),
              ("runs per CPU second", "runs_per_cpu_s", "{:.3f}"),
              ("event searches", "event_calls", "{}"),
              ("event search, us per call", "event_us", "{:.0f}"),
              ("event search, CPU us per call", "event_cpu_us", "{:.0f}")]
    for label, key, fmt in labels:
        print(f"{label:34s}" + "".join(f"{fmt.format(rows[n][key]):>26s}" for n in names))
    a, b = (rows[n]["runs_per_s"] for n in names)
    ca, cb = (rows[n]["runs_per_cpu_s"] for n in names)
    ea, eb = (rows[n]["event_cpu_us"] for n in names)
    print(f"speed-up of the one-at-a-time loop: {b / a:.2f}x wall, {cb / ca:.2f}x CPU; "
          f"event search {ea / max(eb, 1e-9):.1f}x faster (CPU)")


# (label, function name, file part or None, cumulative (True) or own time): the profile part's rows
_PROFILE_ROWS = (
    ("plan_evasive (every e1 / relax candidate search)", "plan_evasive", "planner.py", True),
    ("  _flyable (certified v/a limits, flatness hook)", "_flyable", None, True),
    ("  bump family _plan_evasive_from", "_plan_evasive_from", None, True),
    ("  warp family _plan_warp_from", "_plan_warp_from", None, True),
    ("  arrive, then step aside _plan_arrive_aside", "_plan_arrive_aside", None, True),
    ("  resume_from_escape", "resume_from_escape", None, True),
    ("  rejoin _plan_rejoin", "_plan_rejoin", None, True),
    ("  hurry warps, minimum-time runs", ("_hurry_warps", "min_time_runs", "hurry_from_escape"), None, True),
    ("  arrivals _arrival_s (delays, on-time tests)", "_arrival_s", "planner.py", True),
    ("  family set-up _Family.__init__ (grid samples)", "__init__", "planner.py", True),
    ("  scoring kernels (own time)", ("score_bumps", "score_targets", "score_offset_targets", "score_rejoin"),
     "planner_kernels", False),
    ("plan_emergency (e2 escape)", "plan_emergency", None, True),
    ("  escape_closure_m (the certificate's closure)", "escape_closure_m", None, True),
    ("conflict test conflict_e1", "conflict_e1", None, True),
    ("event-time search (next_event_time, event_crossing)", ("next_event_time", "event_crossing"), None,
     True),
    ("firing edges Simulator._fire (escapes included)", "_fire", "simulator", True),
    ("forks (copy.deepcopy)", "deepcopy", "copy.py", True),
    ("verdict result_of", "result_of", None, True),
)


def _profile(spec_name: str, stride: int, save: str | None = None) -> None:
    """Where the CPU of the tree engine goes on a sample of the default check's grid (one process)."""
    import cProfile
    import pstats
    import time

    from ebca.model.spec import load_spec
    from ebca.proofs.coverage import DEFAULT_BUDGET_RUNS, budget_grid
    from ebca.proofs.tree import run_tree
    from ebca.spec import SCENARIOS

    spec = load_spec(SCENARIOS / f"{spec_name}.toml")
    jobs = list(enumerate(budget_grid(spec, runs=DEFAULT_BUDGET_RUNS).adversaries))[::max(stride, 1)]
    run_tree(spec, jobs[:3])  # compiles and caches outside the profile
    prof = cProfile.Profile(time.process_time)
    c0 = time.process_time()
    prof.enable()
    _, stats = run_tree(spec, jobs)
    prof.disable()
    cpu = time.process_time() - c0
    if save:  # (for pstats / snakeviz: every function, not only the groups below)
        prof.dump_stats(save)
    st = pstats.Stats(prof).stats  # type: ignore[attr-defined]
    total = max(v[3] for v in st.values())
    print(f"{spec_name}: {len(jobs)} cases (every {stride}th of the default grid), {stats.leaves} distinct "
          f"runs, {cpu:.1f} CPU-s with the profiler on, sharing {stats.sharing_factor:.2f} (bound "
          f"{stats.sharing_bound:.2f}), {stats.nodes} segments")
    for label, names, part, cumulative in _PROFILE_ROWS:
        names = (names,) if isinstance(names, str) else names
        v = sum(x[3] if cumulative else x[2] for k, x in st.items()
                if k[2] in names and (part is None or part in k[0]))
        print(f"{label:56s} {v:7.2f} CPU-s {100 * v / total:5.1f} %")


if __name__ == "__main__":
    main()
