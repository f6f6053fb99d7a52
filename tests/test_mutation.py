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
from hypothesis import example, given, settings
from hypothesis import strategies as st


def test_every_declared_snippet_is_found_exactly_once():
    assert snippet_problems() == []
    assert len({m.name for m in MUTANTS}) == len(MUTANTS) >= 18
    kinds = {m.kind for m in MUTANTS}
    assert {"safety", "timing", "prover"} <= kinds


def test_a_missing_or_repeated_snippet_is_reported():
    m = MUTANTS[0]
    missing = replace(m, name="x", snippet="no such text anywhere 12345")
    twice = Mutant("y", "model/trajectory.py", "def ", "dfe ", "-", "safety")  # many definitions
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
                    "print('MUTATED' if '    return v_follower_max_mps\\n' in inspect.getsource(e) "
                    "else 'ORIG')")
            out = subprocess.run([sys.executable, "-c", code], cwd=copy, env=_env(copy),
                                 capture_output=True, text=True, timeout=60).stdout.split()
            assert out[0].startswith(str(copy)) and out[1] == "MUTATED"
        assert target.read_text() == before  # reverted
    assert not copy.exists()


# ---------------------------------------------------------------- tests that kill survivors
class _Reversal:
    """A follower plan along x: towards the set at v_F until t_turn, then away at v_F (any
    plan with speed <= v_F is allowed; the event search must not depend on smoothness)."""

    def __init__(self, x0: float, v: float, t_turn: float) -> None:
        self.x0, self.v, self.t_turn = x0, v, t_turn

    def position(self, t):
        import numpy as np

        t = np.asarray(t, dtype=float)
        x = np.where(t <= self.t_turn, self.x0 - self.v * t,
                     self.x0 - self.v * self.t_turn + self.v * (t - self.t_turn))
        return np.stack([x, np.zeros_like(x), np.zeros_like(x)], axis=-1)


@given(cell=st.integers(2, 8), eps=st.floats(0.0005, 0.004), back=st.floats(2.6, 3.4),
       vf=st.floats(1.0, 1.4), vl=st.floats(0.6, 0.9))
@example(cell=8, eps=0.002, back=3.0, vf=1.2, vl=0.8)
@settings(max_examples=25)
def test_a_brief_dip_below_the_threshold_is_never_skipped(cell, eps, back, vf, vl):
    """Eqn (3)'s certified search needs |f_k'| <= v_F + v_L: the set grows at v_L. A plan that
    turns just after touching s_bar + e_bar - eps dips below zero inside one search cell; with
    v_F alone as the bound the cell is certified free and the event is missed (the
    event_lipschitz mutant). The event time is never later than a dense brute-force scan's."""
    import numpy as np
    from ebca.model.events import event_function, next_event_time
    from ebca.model.prediction import SpeedBall

    thr, h = 1.1, 2.0 / 64  # the search's first cells (span 2 s for f(0) <= 2 (v_F + v_L) / 4)
    t_turn = (cell + 1) * h - back * eps
    f0 = (vf + vl) * t_turn - eps  # f(t_turn) = -eps
    plan = _Reversal(thr + f0, vf, t_turn)
    ball = SpeedBall(np.zeros(3), 0.0, vl)
    ts = np.linspace(0.0, 2.0, 400_001)
    fs = event_function(plan, ball, thr)(ts)
    assert fs.min() < 0
    first = float(ts[np.argmax(fs <= 0.0)])
    got = next_event_time(plan, ball, thr, 0.0, 5.0, vf)
    assert got is not None and got <= first + 1e-9


def test_quick_judging_stops_at_the_first_kill_and_checks_a_failing_subset_on_the_unmutated_code(
        tmp_path, monkeypatch):
    """Settings.quick: obligations first; a kill there skips the sweep and the tests. A test
    kill counts only if the same subset passes once the mutant is reverted."""
    from ebca.proofs import mutation as mu

    (tmp_path / "model").mkdir()
    (tmp_path / "model" / "x.py").write_text("a = 1\n")
    m = Mutant("m", "model/x.py", "a = 1\n", "a = 2\n", "-", "safety", tests=("t",))
    s = mu.Settings.quick()
    calls, base = [], {}

    def never(*a, **k):
        raise AssertionError("detector run after a kill")

    monkeypatch.setattr(mu, "_obligations", lambda *a: (mu.Detection(True, "ob"), {}))
    monkeypatch.setattr(mu, "_sweep", never)
    monkeypatch.setattr(mu, "_tests", never)
    r = mu._judge(tmp_path, m, s, {})
    assert r.killed and r.sweep.killed is None and r.tests.killed is None

    def tests(copy, mutant, settings):  # fails on the mutant; on the reverted copy per `base_fails`
        mutated = (copy / "model" / "x.py").read_text() == "a = 2\n"
        calls.append(mutated)
        return mu.Detection(True if mutated else base["fails"], "t")

    monkeypatch.setattr(mu, "_obligations", lambda *a: (mu.Detection(False, "ob"), {}))
    monkeypatch.setattr(mu, "_sweep", lambda *a: mu.Detection(False, "sw"))
    monkeypatch.setattr(mu, "_tests", tests)
    for fails, killed in ((True, None), (False, True)):
        base["fails"] = fails
        mu._BASE_TESTS.clear()
        calls.clear()
        r = mu._judge(tmp_path, m, s, {})
        assert r.tests.killed is killed and calls == [True, False]
    assert (tmp_path / "model" / "x.py").read_text() == "a = 1\n"


def test_the_detector_specs_build_and_the_refused_ones_are_refused():
    """The harness's own specs (proofs/mutation.py EXTRA_SPECS, REFUSED_SPECS): paper-3-tight's
    threshold is refuted by exactly 1 mm (a mutant that shrinks C or eps flips it), accel-ball is
    proved, and each refused spec raises SpecError naming the check it must trip."""
    import pytest
    from ebca.model.protocol import build_network
    from ebca.model.spec import SpecError
    from ebca.proofs.accel_ball import accel_ball_sound
    from ebca.proofs.mutation import detector_spec
    from ebca.proofs.obligations import threshold

    tight = detector_spec("paper-3-tight")
    cert = threshold(tight, build_network(tight))
    assert cert.verdict == "refuted" and abs(cert.margin + 0.001) < 1e-9
    ball = detector_spec("accel-ball")
    assert accel_ball_sound(ball, build_network(ball)).verdict == "proved"
    from ebca.proofs.assumptions import assumption_certificates

    lossy = {c.obligation: c for c in assumption_certificates(detector_spec("paper-3-lossy"))}
    assert lossy["channel"].verdict == "refuted"  # run bound 1 + delta_max: the prover_run_bound detector
    for name, key in (("quad-over-limit", "follower.a_max_mps2"), ("accel-ball-unsync", "network.clock")):
        with pytest.raises(SpecError, match=key):
            detector_spec(name)
