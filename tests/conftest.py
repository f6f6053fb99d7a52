"""Shared fixtures: the shipped scenarios, and a settings profile for hypothesis."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from ebca.model.outputs import summarize
from ebca.model.simulator import simulate
from ebca.model.spec import load_spec
from ebca.spec import SCENARIOS
from hypothesis import HealthCheck, settings

settings.register_profile(
    "ci", deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True
)
settings.register_profile("dev", deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def scenario_runs():
    """Each shipped paper scenario simulated once per test session."""
    out = {}
    for name in ("paper-1", "paper-2", "paper-3"):
        spec = load_spec(SCENARIOS / f"{name}.toml")
        run = simulate(spec)
        out[name] = (spec, run, summarize(run))
    return out
