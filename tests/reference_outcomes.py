"""Outcomes that an optimisation must not change, recorded before it and compared after.

For every shipped scenario and for a fixed selection of adversary cases of the exhaustive
sweep's quick grid on paper-3 this records: every logged event (kind, t rounded to 1e-9 s),
every message fate (delivered, delay), the verdict and the minimum separation. Record with
`python -m tests.reference_outcomes` (only when a change of outcome is intended and
justified); tests/test_reference_outcomes.py compares against the file.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from ebca.model.outputs import summarize
from ebca.model.protocol import build_network
from ebca.model.simulator import Simulator
from ebca.model.spec import load_spec
from ebca.proofs.exhaustive import AdversaryChannel, Grid, adversaries, spec_with_adversary
from ebca.spec import SCENARIOS

DATA = Path(__file__).resolve().parent / "data" / "reference_outcomes.json"
# Every STRIDE-th case of paper-3's quick grid (120 cases): 14 cases over the leader kinds,
# both delays and the loss patterns (the suite's time budget; stride 3 was checked once).
ADVERSARY_STRIDE = 9


def outcome(run) -> dict[str, Any]:
    summ = summarize(run)
    return {
        "events": [[ev["kind"], round(float(ev["t"]), 9)] for ev in run.events],
        "fates": [[bool(d), round(float(x), 12)] for d, x in run.world.fates],
        "collision_free": bool(summ["collision_free"]),
        "min_separation_m": float(summ["min_separation_m"]),
    }


def scenario_cases() -> list[str]:
    return sorted(p.stem for p in SCENARIOS.glob("*.toml"))


def run_scenario(name: str) -> dict[str, Any]:
    spec = load_spec(SCENARIOS / f"{name}.toml")
    return outcome(Simulator(spec).run())


def adversary_cases() -> list[tuple[int, Any]]:
    spec = load_spec(SCENARIOS / "paper-3.toml")
    advs = adversaries(spec, Grid.quick())
    return [(i, advs[i]) for i in range(0, len(advs), ADVERSARY_STRIDE)]


def run_adversary(adv) -> dict[str, Any]:
    spec = spec_with_adversary(load_spec(SCENARIOS / "paper-3.toml"), adv)
    run = Simulator(spec, AdversaryChannel(adv), network=build_network(spec, {})).run()
    return outcome(run)


def record() -> dict[str, Any]:
    doc: dict[str, Any] = {"scenarios": {}, "adversaries": []}
    for name in scenario_cases():
        doc["scenarios"][name] = run_scenario(name)
        print("scenario", name, file=sys.stderr)
    for i, adv in adversary_cases():
        doc["adversaries"].append({"index": i, "adversary": adv.to_json(), **run_adversary(adv)})
        print("adversary", i, file=sys.stderr)
    return doc


if __name__ == "__main__":
    DATA.parent.mkdir(parents=True, exist_ok=True)
    DATA.write_text(json.dumps(record(), separators=(",", ":")) + "\n", encoding="utf-8")
    print(DATA)
