"""Mutation score of the model's own code: which of obligations / sweep / tests kills each mutant.

Plants each declared mutant of proofs/mutation.py (one at a time, in a temporary copy of
the sources), then prints per mutant whether (a) the obligations on the shipped specs,
(b) the sweep (paper-3's quick grid, then the falsifier) and (c) its fast test subset
notice it, and the score. Asserts nothing; the unmutated sources run first and every
detector must pass there.
Run: python bench/mutation_score.py [--quick] [--only NAME ...] [--no-tests] [--all-detectors] [--json FILE]
     python bench/mutation_score.py --list
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace

from ebca.proofs.mutation import MUTANTS, Settings, format_table, run_mutants, score


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", action="append", metavar="NAME", help="run only this mutant (repeatable)")
    ap.add_argument("--quick", action="store_true",
                    help="obligations on paper-2, paper-3 (and the mutant's sweep spec) only; 6 grid runs, "
                         "no falsifier, 480 s per detector, stop at the first kill; declared-equivalent "
                         "mutants skipped")
    ap.add_argument("--no-tests", action="store_true", help="skip detector (c)")
    ap.add_argument("--all-detectors", action="store_true",
                    help="run every detector on every mutant (default with --quick: stop at the first kill, "
                         "obligations first)")
    ap.add_argument("--sweep-runs", type=int, default=None, help="grid runs per mutant (default: all, "
                    "or 6 with --quick)")
    ap.add_argument("--falsify", type=int, default=None, metavar="ITERATIONS",
                    help="falsifier iterations after a clean grid (default 2, 0 with --quick; 0: off)")
    ap.add_argument("--jobs", type=int, default=1, help="mutants judged in parallel (one copy each)")
    ap.add_argument("--timeout", type=float, default=None, help="seconds per detector and mutant "
                    "(a timeout is undecided, never a kill)")
    ap.add_argument("--json", help="write the results here")
    ap.add_argument("--list", action="store_true", help="list the declared mutants and exit")
    args = ap.parse_args()
    if args.list:
        for m in MUTANTS:
            print(f"{m.name:30s} {m.kind:11s} {m.file:22s} {m.rule}"
                  + (f"  [equivalent: {m.equivalent}]" if m.equivalent else ""))
        return 0
    chosen = MUTANTS
    if args.only:
        known = {m.name for m in MUTANTS}
        unknown = [n for n in args.only if n not in known]
        if unknown:
            print(f"unknown mutant(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}",
                  file=sys.stderr)
            return 2
        chosen = tuple(m for m in MUTANTS if m.name in args.only)
    elif args.quick:
        chosen = tuple(m for m in MUTANTS if not m.equivalent)
    s = Settings.quick() if args.quick else Settings()
    if args.sweep_runs is not None:
        s = replace(s, sweep_runs=args.sweep_runs)
    if args.falsify is not None:
        s = replace(s, falsify_iterations=args.falsify)
    if args.timeout is not None:
        s = replace(s, timeout_s=args.timeout)
    if args.no_tests:
        s = replace(s, tests=False)
    if args.all_detectors:
        s = replace(s, first_kill=False)
    t0 = time.perf_counter()

    def progress(r):
        print(f"[{time.perf_counter() - t0:6.0f} s] {r.mutant.name}: "
              f"obligations {r.obligations.killed}, sweep {r.sweep.killed}, tests {r.tests.killed}",
              file=sys.stderr, flush=True)

    results, base = run_mutants(chosen, s, jobs=args.jobs, progress=progress)
    print(format_table(results, base))
    sc = score(results)
    print(f"\nscore: {sc['killed']} of {sc['mutants']} non-equivalent mutants killed "
          f"(obligations {sc['by_detector']['obligations']}, sweep {sc['by_detector']['sweep']}, "
          f"tests {sc['by_detector']['tests']}); safety-relevant killed by obligations or sweep: "
          f"{sc['safety_killed_by_obligations_or_sweep']} of {sc['safety']}")
    if sc["findings"]:
        print("findings (safety-relevant, survive obligations and sweep): " + ", ".join(sc["findings"]))
    if sc["undecided"]:
        print("not killed, with a detector undecided (timeout or not run): " + ", ".join(sc["undecided"]))
    if sc["survivors"]:
        print("survivors (no detector): " + ", ".join(sc["survivors"]))
    if sc["equivalent"]:
        print("declared equivalent: " + ", ".join(sc["equivalent"]))
    print(f"settings: {s}; wall {time.perf_counter() - t0:.0f} s")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"settings": s.__dict__, "baseline": base.to_json(),
                       "results": [r.to_json() for r in results], "score": sc}, fh, indent=2, default=str)
    return 0


if __name__ == "__main__":
    sys.exit(main())
