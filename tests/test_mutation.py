"""The mutation harness itself: every declared mutation point exists exactly once in the
current sources (so a refactor that moves a rule must move its mutant too), and a mutant
is applied and reverted in a temporary copy, never in the checkout."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace

from ebca.proofs.mutation import (
    MUTANTS,
    Mutant,
    _env,
    applied,
    snippet_problems,
    source_copy,
    source_file,
)


def test_every_declared_snippet_is_found_exactly_once():
    assert snippet_problems() == []
    assert len({m.name for m in MUTANTS}) == len(MUTANTS) >= 18
    kinds = {m.kind for m in MUTANTS}
    assert {"safety", "timing", "prover"} <= kinds


def test_a_missing_or_repeated_snippet_is_reported():
    m = MUTANTS[0]
    missing = replace(m, name="x", snippet="no such text anywhere 12345")
    twice = Mutant("y", "model/events.py", "import", "imp0rt", "-", "safety")  # many imports
    same = replace(m, name="z", replacement=m.snippet)
    probs = snippet_problems((missing, twice, same))
    assert any(p.startswith("x: snippet found 0 times") for p in probs)
    assert any(p.startswith("y: snippet found") and "0 times" not in p for p in probs)
    assert any(p.startswith("z: the replacement equals") for p in probs)


def test_a_mutant_is_applied_in_a_copy_imported_from_there_and_reverted():
    m = next(x for x in MUTANTS if x.name == "event_lipschitz")
    checkout = source_file(m.file)
    before = checkout.read_text()
    with source_copy(with_tests=False) as copy:
        target = copy / m.file
        with applied(copy, m):
            text = target.read_text()
            assert m.replacement in text and m.snippet not in text
            assert checkout.read_text() == before  # the checkout is never touched
            code = ("import inspect, ebca.model.events as e; print(e.__file__); "
                    "print('MUTATED' if 'lip = v_follower_max_mps\\n' in inspect.getsource(e) else 'ORIG')")
            out = subprocess.run([sys.executable, "-c", code], cwd=copy, env=_env(copy),
                                 capture_output=True, text=True, timeout=60).stdout.split()
            assert out[0].startswith(str(copy)) and out[1] == "MUTATED"
        assert target.read_text() == before  # reverted
    assert not copy.exists()
