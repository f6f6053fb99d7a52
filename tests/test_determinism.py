"""simulate is deterministic for a fixed spec: the same event log bit for bit, run twice in
one process (caches warm: compiled guards, networks, flattened curves keyed by object id)
and in fresh interpreters under two PYTHONHASHSEEDs (set and dict order of sympy symbols,
hash-keyed caches). A bench case once seemed to miss in one run and arrive in another with
the same seed (bench/bench_liveness.py, plan #22 of seed 13); on this code that case gives
the same log alone, after its 22 predecessors in one process, and under other hash seeds.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
from ebca.model.simulator import simulate
from ebca.model.spec import Spec

from bench.bench_liveness import generated_case

ROOT = Path(__file__).resolve().parents[1]
# short cases of the bench's generator (< 0.3 s of CPU each) that fly e1 and e2 replans
CASES = (("plan", 5), ("switch", 2))


def _case(policy: str, index: int) -> Spec:
    rng = np.random.default_rng([13, ("plan", "switch", "pursuit").index(policy)])
    for _ in range(index):
        generated_case(rng, policy)
    return generated_case(rng, policy)


def log_digest(policy: str, index: int) -> str:
    """SHA-256 of the run's event log with every number in full precision (repr)."""
    run = simulate(_case(policy, index))
    events = [{k: (v if isinstance(v, str | int | bool) else repr(v)) for k, v in ev.items()}
              for ev in run.events]
    fates = [[bool(d), repr(float(x))] for d, x in run.world.fates]
    text = json.dumps({"events": events, "fates": fates}, sort_keys=True, default=repr)
    return hashlib.sha256(text.encode()).hexdigest()


def test_the_same_spec_gives_the_same_log_twice_in_one_process():
    for policy, index in CASES:
        assert log_digest(policy, index) == log_digest(policy, index), (policy, index)


def test_the_same_spec_gives_the_same_log_under_other_hash_seeds():
    want = [log_digest(p, i) for p, i in CASES]
    code = ("import sys; from tests.test_determinism import CASES, log_digest; "
            "print(' '.join(log_digest(p, i) for p, i in CASES))")
    for seed in ("0", "12345"):  # (the parent's own seed is random: a third one)
        env = {**os.environ, "PYTHONHASHSEED": seed}
        out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True,
                             text=True, timeout=300, check=True)
        assert out.stdout.split() == want, (seed, out.stderr[-2000:])
