"""The engine's optimisations leave every outcome unchanged (issue 11 item 1).

tests/data/reference_outcomes.json was recorded by tests/reference_outcomes.py on the code
before the optimisations (guards compiled once per process, resets by compiled lambdas, the
pursuit leader stepped in batches). Each case is run again and compared: the same events in
the same order (kind, and time to 1e-9 s), the same message fates, the same verdict and the
same minimum separation (to 1e-9 m). A change that alters any of these fails here.
"""

from __future__ import annotations

import json

import pytest

from tests.reference_outcomes import DATA, adversary_cases, run_adversary, run_scenario

REF = json.loads(DATA.read_text(encoding="utf-8"))
T_TOL_S = 2e-9  # two roundings of 1e-9 apart at most, for an event time equal up to round-off
SEP_TOL_M = 1e-9


def _same(got: dict, want: dict) -> None:
    assert [k for k, _ in got["events"]] == [k for k, _ in want["events"]]
    for (k, tg), (_, tw) in zip(got["events"], want["events"], strict=True):
        assert abs(tg - tw) <= T_TOL_S, (k, tg, tw)
    assert len(got["fates"]) == len(want["fates"])
    for (dg, xg), (dw, xw) in zip(got["fates"], want["fates"], strict=True):
        assert dg == dw and abs(xg - xw) <= 1e-12
    assert got["collision_free"] == want["collision_free"]
    assert abs(got["min_separation_m"] - want["min_separation_m"]) <= SEP_TOL_M


@pytest.mark.parametrize("name", sorted(REF["scenarios"]))
def test_shipped_scenario_outcome_unchanged(name):
    _same(run_scenario(name), REF["scenarios"][name])


def test_reference_covers_the_adversary_selection():
    assert [i for i, _ in adversary_cases()] == [c["index"] for c in REF["adversaries"]]
    kinds = {c["adversary"]["deviation"] for c in REF["adversaries"]}
    assert {"none", "switch", "pursuit"} <= kinds


@pytest.mark.parametrize("case", REF["adversaries"], ids=lambda c: f"adv{c['index']}")
def test_adversary_outcome_unchanged(case):
    from ebca.proofs.exhaustive import Adversary

    _same(run_adversary(Adversary.from_json(case["adversary"])), case)
