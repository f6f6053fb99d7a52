"""The falsifier on paper-3 and on the mutated rules of issue 3: lowest margin per mutant.

Prints, for the unmutated rules and each mutant, the lowest margin min s - s_bar the
cross-entropy search found, the runs it took, the time and the case. Asserts nothing.
Run: python bench/falsify_mutants.py [--iterations N] [--workers W] [--spec paper-3]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

from ebca.model.spec import LossRule, load_spec
from ebca.proofs.falsify import SearchSettings, falsify
from ebca.spec import SCENARIOS

MUTANTS = {
    "(none: the proposed rules)": ({}, None),
    "set grown from the time of receipt": ({"stamp_at_send": 0.0}, None),
    "(4) without the 2 tau_max lead": ({"request_lead_tau": 0.0}, None),
    "(5) without the tau_max lead": ({"send_lead_tau": 0.0}, None),
    "e_bar halved": ({}, lambda s: replace(s, e_bar_m=s.e_bar_m / 2)),
    "delta_max underestimated": ({}, lambda s: replace(s, network=replace(
        s.network, losses=s.network.losses + (LossRule(kind="data", nth=4),)))),
    "emergency manoeuvre disabled": ({"escape_on_missing_data": 0.0}, None),
    "resend after 4 tau_max": ({"ack_timeout_tau": 4.0}, None),
}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--spec", default="paper-3")
    ap.add_argument("--iterations", type=int, default=3)
    ap.add_argument("--population", type=int, default=16)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    base = load_spec(SCENARIOS / f"{args.spec}.toml")
    for name, (overrides, edit) in MUTANTS.items():
        spec = edit(base) if edit else base
        t0 = time.perf_counter()
        r = falsify(spec, SearchSettings(iterations=args.iterations, population=args.population),
                    overrides=overrides, workers=args.workers)
        case = {k: v for k, v in r.best.to_json().items() if k != "delays_s"}
        print(f"{name:38s} lowest margin {r.best_margin_m:+.3f} m  "
              f"{'VIOLATION' if r.violated else 'none found':10s} {r.evaluations:3d} runs "
              f"{time.perf_counter() - t0:6.1f} s  {case}", flush=True)


if __name__ == "__main__":
    main()
