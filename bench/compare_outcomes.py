"""Every run's outcome of a budgeted sweep, on a baseline commit and on this checkout, compared.

Issue 11 item 1: no optimisation may change an outcome. tests/test_reference_outcomes.py checks a
fixed selection of cases; this compares every case of `ebca check SPEC --budget N`'s grid
(proofs/coverage.budget_grid, the same cases the check sweeps): for each case the logged events
(kind and time), every message fate (delivered, delay), the verdict, the first violation and the
minimum separation, recorded unrounded in fresh interpreters of the two source trees, at once (the baseline
extracted with `git archive`, as bench/bench_engine.py does) and compared for exact equality
(floats by their bits, no tolerance).

The runs are those of the tree engine (proofs/tree.py, check's engine: each distinct run's
SimulationRun, seen through run_tree's on_leaf), or with `--engine plain` every case run alone.
Prints the number of cases equal and the first differences; exit 1 if any differs.
Run: python bench/compare_outcomes.py [--baseline main] [--spec paper-3] [--budget 24]
     [--engine tree|plain] [--save DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_engine import _PRELUDE, _baseline_tree, _current_tree  # noqa: E402

_CHILD = ("import sys; sys.path.insert(0, {bench!r}); import compare_outcomes; "
          "compare_outcomes._child({spec!r}, {budget}, {engine!r})")


def _outcome(run) -> dict:
    """A run's outcome, unrounded: what tests/reference_outcomes.outcome records, and more."""
    from ebca.model.outputs import summarize
    from ebca.proofs.exhaustive import result_of

    summ = summarize(run)
    res = result_of(-1, run)
    return {"events": [[ev["kind"], float(ev["t"])] for ev in run.events],
            "fates": [[bool(d), float(x)] for d, x in run.world.fates],
            "collision_free": bool(summ["collision_free"]),
            "first_violation_s": res.first_violation_s,
            "min_separation_m": float(summ["min_separation_m"])}


def _child(spec_name: str, budget: int, engine: str) -> None:
    """In the tree under test: every case's outcome, one JSON document on stdout."""
    import time

    from ebca.model.simulator import Simulator
    from ebca.model.spec import load_spec
    from ebca.proofs.coverage import budget_grid
    from ebca.proofs.exhaustive import AdversaryChannel, network_for, spec_with_adversary
    from ebca.proofs.tree import run_tree
    from ebca.spec import SCENARIOS

    spec = load_spec(SCENARIOS / f"{spec_name}.toml")
    advs = budget_grid(spec, runs=budget).adversaries
    out: dict[int, dict] = {}
    c0 = time.process_time()
    if engine == "tree":
        def on_leaf(run, indices: list[int]) -> None:
            o = _outcome(run)
            for i in indices:
                out[i] = o

        run_tree(spec, list(enumerate(advs)), {}, on_leaf=on_leaf)
    else:
        for i, adv in enumerate(advs):
            s = spec_with_adversary(spec, adv)
            out[i] = _outcome(Simulator(s, AdversaryChannel(adv), network=network_for(s, {})).run())
    cpu = time.process_time() - c0
    cases = [{"index": i, "adversary": adv.to_json(), **out.get(i, {"missing": True})}
             for i, adv in enumerate(advs)]
    print(json.dumps({"spec": spec_name, "budget": budget, "engine": engine, "cpu_s": cpu,
                      "cases": cases}))


def _start(tree: Path, args: argparse.Namespace) -> subprocess.Popen:
    """The recording of one tree, in a fresh interpreter (the two trees' recordings run at once)."""
    code = _CHILD.format(bench=str(Path(__file__).resolve().parent), spec=args.spec, budget=args.budget,
                         engine=args.engine)
    env = dict(os.environ, PYTHONPATH=str(tree))
    return subprocess.Popen([sys.executable, "-c", _PRELUDE + code], cwd=tree, env=env,
                            stdout=subprocess.PIPE, text=True)


def _result(proc: subprocess.Popen) -> dict:
    out, _ = proc.communicate()
    if proc.returncode:
        raise SystemExit(f"a recording failed (exit {proc.returncode})")
    return json.loads(out.strip().splitlines()[-1])


def _diff(a: dict, b: dict) -> list[str]:
    """The differences of two cases' outcomes (floats compared exactly: JSON keeps their bits)."""
    out = []
    for k in ("adversary", "collision_free", "first_violation_s", "min_separation_m", "missing"):
        if a.get(k) != b.get(k):
            out.append(f"{k}: {a.get(k)!r} -> {b.get(k)!r}")
    for k in ("events", "fates"):
        x, y = a.get(k, []), b.get(k, [])
        if x != y:
            pairs = enumerate(zip(x, y, strict=False))
            first = next((j for j, (p, q) in pairs if p != q), min(len(x), len(y)))
            out.append(f"{k}: {len(x)} -> {len(y)}, first difference at #{first}: "
                       f"{x[first] if first < len(x) else None} -> {y[first] if first < len(y) else None}")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--baseline", default="main", help="the commit to compare with (git rev)")
    ap.add_argument("--spec", default="paper-3")
    ap.add_argument("--budget", type=int, default=24, help="check's --budget RUNS: the grid's size")
    ap.add_argument("--engine", choices=("tree", "plain"), default="tree")
    ap.add_argument("--save", help="write the two recordings to this folder")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        procs = [_start(_baseline_tree(args.baseline, Path(tmp)), args),
                 _start(_current_tree(Path(tmp)), args)]
        base, cur = (_result(p) for p in procs)
    if args.save:
        d = Path(args.save)
        d.mkdir(parents=True, exist_ok=True)
        (d / "baseline.json").write_text(json.dumps(base) + "\n", encoding="utf-8")
        (d / "current.json").write_text(json.dumps(cur) + "\n", encoding="utf-8")
    diffs = [(a["index"], _diff(a, b)) for a, b in zip(base["cases"], cur["cases"], strict=True)]
    bad = [(i, d) for i, d in diffs if d]
    n_ev = sum(len(c.get("events", [])) for c in cur["cases"])
    n_fates = sum(len(c.get("fates", [])) for c in cur["cases"])
    print(f"{args.spec} --budget {args.budget} ({args.engine} engine): {len(diffs)} cases, {n_ev} events, "
          f"{n_fates} message fates; baseline {args.baseline} {base['cpu_s']:.1f} CPU-s, this checkout "
          f"{cur['cpu_s']:.1f} CPU-s (load average {' '.join(f'{x:.1f}' for x in os.getloadavg())})")
    print(f"identical (events, fates, verdict, first violation, min separation, bit for bit): "
          f"{len(diffs) - len(bad)} of {len(diffs)}")
    for i, d in bad[:10]:
        print(f"  case {i}: " + "; ".join(d))
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
