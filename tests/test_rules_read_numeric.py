"""The obligations that read the model's numeric rules on symbols (proofs/README.md 8):
plant a bug in the function an obligation reads (scaled by a generated factor) and the
obligation is refuted exactly when the bug makes the rule unsound; the real code proves it.

Each rule is one named function the simulator calls too (events.event_lipschitz_mps,
events.schedule_set, rules.on_track, rules.data_time_s, World.threshold_m,
planner.flee_ramp_time_s, planner.escape_closure_m, planner.escape_certified).
"""

from __future__ import annotations

from functools import cache

import pytest
from ebca.model import events, planner, rules
from ebca.model.prediction import SpeedBall
from ebca.model.protocol import build_network
from ebca.model.spec import load_spec
from ebca.proofs.induction import escape_lemma, event_search_sound, set_nesting
from ebca.proofs.obligations import prediction_set_sound, threshold
from ebca.spec import SCENARIOS
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

_FAST = settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
# the real functions, taken once: the monkeypatch fixture is shared by a test's hypothesis examples
_RAMP, _CLOSURE = planner.flee_ramp_time_s, planner.escape_closure_m
_FACTOR = st.sampled_from([0.0, 0.5, 0.9, 1.0, 1.5]) | st.floats(0.0, 2.0)


@cache
def _paper3():
    spec = load_spec(SCENARIOS / "paper-3.toml")
    return spec, build_network(spec)


def _escape(spec, net):
    return escape_lemma(spec, net, threshold(spec, net))


def test_the_real_rules_are_proved():
    spec, net = _paper3()
    for cert in (event_search_sound(spec, net), set_nesting(spec, net), _escape(spec, net),
                 prediction_set_sound(spec, net)):
        assert cert.verdict == "proved", (cert.obligation, cert.details.get("failing_rules"))


@_FAST
@given(c=_FACTOR)
def test_a_search_bound_without_the_sets_growth_is_refuted(monkeypatch, c):
    """L = V_F + c dr/dt: the certified search may skip a crossing iff c < 1."""
    monkeypatch.setattr(events, "event_lipschitz_mps",
                        lambda vf, pset, t: vf + c * pset.growth_rate_bound(t))
    cert = event_search_sound(*_paper3())
    assert cert.verdict == ("refuted" if c < 1 else "proved"), cert.details["failing_rules"]


@_FAST
@given(c=_FACTOR)
def test_an_event_threshold_below_s_bar_plus_e_bar_is_refuted(monkeypatch, c):
    monkeypatch.setattr(rules.World, "threshold_m", lambda self: self.spec.s_bar_m + c * self.spec.e_bar_m)
    cert = event_search_sound(*_paper3())
    assert cert.verdict == ("refuted" if c < 1 else "proved"), cert.details["failing_rules"]


@_FAST
@given(c=_FACTOR)
def test_a_schedule_set_grown_after_its_send_time_is_refuted(monkeypatch, c):
    """The schedule's set sampled at t_c,k + c (t_k - t_c,k): nesting fails iff c > 0."""
    def late(leader_plan, t_send, t_event, v, tol):
        at = t_send + c * (t_event - t_send)
        return SpeedBall(centre_m=leader_plan.position(at), sample_time_s=at, v_max_mps=v, radius0_m=tol)

    monkeypatch.setattr(events, "schedule_set", late)
    cert = set_nesting(*_paper3())
    assert cert.verdict == ("refuted" if c > 0 else "proved"), cert.details["failing_rules"]


@_FAST
@given(k=_FACTOR)
def test_an_on_track_test_wider_than_the_sets_tolerance_is_refuted(monkeypatch, k):
    monkeypatch.setattr(rules, "on_track", lambda dev, tol: dev <= k * tol)
    cert = set_nesting(*_paper3())
    assert cert.verdict == ("refuted" if k > 1 else "proved"), cert.details["failing_rules"]


def test_data_dated_later_than_their_send_time_are_refuted(monkeypatch):
    """paper-3 has delays and a shared clock: dating at receipt (t) loses v_L * delay."""
    real = rules.data_time_s
    monkeypatch.setattr(rules, "data_time_s", lambda w, msg, t, at_receipt=False: t)
    assert prediction_set_sound(*_paper3()).verdict == "refuted"
    monkeypatch.setattr(rules, "data_time_s", lambda w, msg, t, at_receipt=False: real(w, msg, t, at_receipt)
                        - 0.01)  # earlier than the stamp: conservative
    assert prediction_set_sound(*_paper3()).verdict == "proved"


@_FAST
@given(c=st.sampled_from([0.5, 0.99, 1.0]) | st.floats(0.3, 1.0))
def test_a_ramp_shorter_than_the_acceleration_allows_is_refuted(monkeypatch, c):
    """(A longer ramp is flyable but loses more distance: the threshold decides that one.)"""
    monkeypatch.setattr(planner, "flee_ramp_time_s", lambda v, a: c * _RAMP(v, a))
    cert = _escape(*_paper3())
    assert cert.verdict == ("refuted" if c < 1 else "proved"), cert.details["failing_rules"]


@_FAST
@given(c=_FACTOR)
def test_an_optimistic_closure_is_refuted(monkeypatch, c):
    monkeypatch.setattr(planner, "escape_closure_m", lambda *a, **k: c * _CLOSURE(*a, **k))
    cert = _escape(*_paper3())
    assert cert.verdict == ("refuted" if c < 1 else "proved"), cert.details["failing_rules"]


@_FAST
@given(c=_FACTOR)
def test_a_certificate_without_the_full_set_radius_is_refuted(monkeypatch, c):
    monkeypatch.setattr(planner, "escape_certified",
                        lambda x, s_bar, r, closure: x >= s_bar + c * r + closure)
    cert = _escape(*_paper3())
    assert cert.verdict == ("refuted" if c < 1 else "proved"), cert.details["failing_rules"]


@pytest.mark.parametrize("name", ["event_lipschitz_mps", "schedule_set"])
def test_the_simulator_calls_the_functions_the_prover_reads(name):
    """Single source: the schedule and the simulator's urgent crossing use these names (a
    copy of the expression elsewhere would let the prover read a rule nobody runs)."""
    import inspect

    from ebca.model import simulator

    src = inspect.getsource(events.predict_schedule) + inspect.getsource(events.next_event_time)
    assert f"{name}(" in src
    if name == "event_lipschitz_mps":
        assert "event_lipschitz_mps(" in inspect.getsource(simulator)


def test_a_reaim_to_an_uncertified_direction_is_refuted(monkeypatch):
    """The escape lemma runs rules.a_replan_emergency itself: an action that installs every
    re-aim (certified or not) is refuted; one that keeps every running escape is safe."""
    monkeypatch.setattr(rules, "a_replan_emergency",
                        lambda w, t: rules._install_emergency(w, t, rules._emergency_plan(w, t)))
    cert = _escape(*_paper3())
    assert cert.verdict == "refuted" and any("does not certify" in r for r in cert.details["failing_rules"])
    monkeypatch.setattr(rules, "a_replan_emergency", lambda w, t: None)
    assert _escape(*_paper3()).verdict == "proved"
