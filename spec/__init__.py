"""ebca.spec: the shipped scenario files (data only)."""

from pathlib import Path

SCENARIOS = Path(__file__).resolve().parent / "scenarios"
