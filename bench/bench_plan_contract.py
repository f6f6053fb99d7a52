"""The plan contract's cost in the sweep: CPU seconds of the same sweep with the contract on and off.

Runs `exhaustive.sweep` (the default tree engine, one worker, in this process) over every
STRIDE-th adversary of the spec's default grid, alternately with the plan contract
(proofs/call_contracts.check_installed_plan, what `ebca check` runs) and without it (watch_plans
made a no-op), REPEAT times each, and prints the CPU seconds, the extra share and how many plans
were checked. Asserts nothing; on a loaded machine compare the pairs, not single runs.
With --redteam EVERY it instead looks for false alarms (and findings) on generated specs: the
first --per runs (the mutation harness's sweep order) of each EVERY-th red team spec's quick grid
(bench/redteam.py, 226 specs), printing every contract failure and the counts.
Run: python bench/bench_plan_contract.py [SPEC] [--stride N] [--repeat N]
     python bench/bench_plan_contract.py --redteam 5 [--per 2]
"""

from __future__ import annotations

import argparse
import time
from unittest import mock

from ebca.model.spec import load_spec
from ebca.proofs import call_contracts, exhaustive, tree
from ebca.proofs.exhaustive import Grid, adversaries, sweep
from ebca.spec import SCENARIOS


def _one(spec, advs, on: bool) -> tuple[float, int, int]:
    checked = [0]
    real = call_contracts.check_installed_plan

    def counting(w, t, plan):
        checked[0] += 1
        real(w, t, plan)

    def watch(sim):
        sim.world.plan_contract = counting if on else None
        return sim

    with mock.patch.object(exhaustive, "watch_plans", watch), mock.patch.object(tree, "watch_plans", watch):
        t0 = time.process_time()
        res = sweep(spec, Grid(), advs=advs, workers=1)
        cpu = time.process_time() - t0
    return cpu, checked[0], len(res.violations)


def redteam(every: int, per: int) -> None:
    """The plan contract over generated (red team) specs: failures printed, counts at the end."""
    import importlib.util
    from collections import Counter
    from pathlib import Path

    from ebca.model.spec import parse_spec
    from ebca.proofs.exhaustive import run_one
    from ebca.proofs.mutation import _sweep_order

    mod_spec = importlib.util.spec_from_file_location("redteam", Path(__file__).with_name("redteam.py"))
    rt = importlib.util.module_from_spec(mod_spec)
    mod_spec.loader.exec_module(rt)
    every_spec = rt.specs() + rt.new_specs() + rt.red3_specs() + rt.red4_specs() + rt.red5_specs()
    t0, counts = time.process_time(), Counter()
    for name, d in every_spec[::every]:
        spec = parse_spec(d, name)
        advs = adversaries(spec, Grid.quick())
        for i in _sweep_order(advs)[:per]:
            r = run_one((i, spec, advs[i], {}))
            e = r.error or ""
            kind = "contract" if e.startswith("plan contract") else "crash" if e else \
                "separation" if not r.collision_free else "ok"
            counts[kind] += 1
            if kind in ("contract", "crash"):
                print(f"{name} {advs[i].to_json()}: {e[:300]}", flush=True)
    print(f"{sum(counts.values())} runs of {len(every_spec[::every])} red team specs: {dict(counts)}; "
          f"{time.process_time() - t0:.1f} s CPU")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("spec", nargs="?", default="paper-3")
    ap.add_argument("--stride", type=int, default=8, help="every N-th adversary of the default grid")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--redteam", type=int, metavar="EVERY",
                    help="the contract on every EVERY-th red team spec (no timing)")
    ap.add_argument("--per", type=int, default=2, help="quick-grid runs per red team spec")
    args = ap.parse_args()
    if args.redteam:
        redteam(args.redteam, args.per)
        return 0
    spec = load_spec(args.spec if args.spec.endswith(".toml") else SCENARIOS / f"{args.spec}.toml")
    advs = adversaries(spec, Grid())[:: args.stride]
    sweep(spec, Grid(), advs=advs[:4], workers=1)  # warm the caches (numba, tables) first
    pairs = []
    for _ in range(args.repeat):
        off, _, v_off = _one(spec, advs, False)
        on, n, v_on = _one(spec, advs, True)
        pairs.append((off, on))
        print(f"{len(advs)} cases: off {off:.2f} s CPU ({v_off} violating), on {on:.2f} s CPU "
              f"({v_on} violating, {n} plans checked): {100 * (on / off - 1):+.1f} %", flush=True)
    off, on = sum(p[0] for p in pairs), sum(p[1] for p in pairs)
    print(f"total: off {off:.2f} s, on {on:.2f} s CPU: {100 * (on / off - 1):+.1f} % for the contract")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
