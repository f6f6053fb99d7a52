"""The falsifier (proofs/falsify.py) finds the earlier method's violation on paper-2 by search."""

from __future__ import annotations

import math

from ebca.model.spec import load_spec
from ebca.proofs.exhaustive import Adversary, run_one
from ebca.proofs.falsify import SearchSettings, falsify, margin_m
from ebca.spec import SCENARIOS


def test_falsifier_finds_the_earlier_methods_violation_and_it_replays():
    spec = load_spec(SCENARIOS / "paper-2.toml")
    res = falsify(spec, SearchSettings(iterations=4, population=8, seed=0))
    assert res.violated and res.best_margin_m < 0.0
    assert not res.best_run.collision_free and res.best_run.fates  # a counterexample with its fates
    assert res.best.deviation in ("switch", "pursuit") and res.best.delays_s
    assert all(b <= a for a, b in zip(res.history, res.history[1:], strict=False))
    # The case found is a real run: run again from its JSON form, it gives the same margin.
    again = run_one((0, spec, Adversary.from_json(res.best.to_json()), {}))
    assert math.isclose(margin_m(spec, again), res.best_margin_m, abs_tol=1e-12)
