"""Do the simulator's calls of the model functions the prover reads pass what the prover assumed?

The obligations evaluate model functions on symbols (events.event_lipschitz_mps,
events.schedule_set, rules.on_track, rules.data_time_s, planner.escape_closure_m, the
prediction sets' formulas) with the arguments the proof stands on: the follower's v_F,max, the
leader's v_L,max, the spec's on-track tolerance, s_bar + e_bar, the dating the automaton's
edges name. A caller in the simulator that passed other arguments (the cruise speed for v_F,max,
a tolerance of 0, a threshold of s_bar) would leave every obligation proved while the simulation
runs another rule (issue 14: "obligations would miss a caller that passes other arguments").

`watched_run(spec)` runs one simulation with every such function wrapped, in every ebca module
that holds a reference to it (callers import them by name), and returns each call whose
arguments differ from the prover's assumption (CONTRACTS), with the count of calls checked. The
event search's compiled kernel (model/compiled_crossing.py) re-implements the sets' distance;
each watched search also compares it with the Python set's distance at a few times.
Used by tests/test_mutant_kills.py over generated specs and by the mutation harness's sweep
detector (proofs/mutation.py), so a caller mutant is killed by the harness, not only by a test.
"""

from __future__ import annotations

import sys
from collections import Counter
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["Contract", "CONTRACTS", "watched_run", "Watch"]

REL = 1e-9  # floats equal to this relative tolerance


def _eq(a: float, b: float) -> bool:
    return abs(float(a) - float(b)) <= REL * max(1.0, abs(float(a)), abs(float(b)))


def _ge(a: float, b: float) -> bool:
    return float(a) >= float(b) - REL * max(1.0, abs(float(b)))


@dataclass(frozen=True)
class Contract:
    module: str  # the defining module, e.g. "ebca.model.events"
    name: str
    assumed: str  # what the prover assumed, in words (and which obligation reads it)
    check: Callable[..., str | None]  # (watch, args, kwargs, result) -> a mismatch or None


@dataclass
class Watch:
    spec: Any
    dating: str  # how the automaton's ?data edges date data ('send' / 'receipt' / 'none')
    calls: Counter = field(default_factory=Counter)
    mismatches: list[str] = field(default_factory=list)
    compiled_checked: int = 0


def _arg(args, kwargs, i: int, name: str):
    return kwargs[name] if name in kwargs else args[i]


def _set_args(w: Watch, pset) -> str | None:
    from ebca.model.prediction import AccelBall, SpeedBall

    s = w.spec
    if type(pset) not in (SpeedBall, AccelBall):
        return f"a set of type {type(pset).__name__} (the prover reads SpeedBall and AccelBall only)"
    if not _ge(pset.v_max_mps, s.leader_v_max_mps):
        return f"set grows at {pset.v_max_mps} m/s < v_L,max = {s.leader_v_max_mps}"
    if type(pset) is AccelBall and (s.prediction_set != "accel_ball"
                                    or not _ge(pset.a_max_mps2, s.leader_a_max_mps2)):
        return f"an AccelBall with a_L = {pset.a_max_mps2} (spec: {s.prediction_set}, {s.leader_a_max_mps2})"
    return None


def _lipschitz(w, args, kwargs, result):
    v = _arg(args, kwargs, 0, "v_follower_max_mps")
    if not _ge(v, w.spec.follower_v_max_mps):
        return f"V_F passed {v} < v_F,max = {w.spec.follower_v_max_mps}"
    return _set_args(w, _arg(args, kwargs, 1, "pset"))


def _schedule_set(w, args, kwargs, result):
    v, tol = _arg(args, kwargs, 3, "v_leader_max_mps"), _arg(args, kwargs, 4, "deviation_tolerance_m")
    if not _ge(v, w.spec.leader_v_max_mps):
        return f"v_L passed {v} < v_L,max = {w.spec.leader_v_max_mps}"
    if not _eq(tol, w.spec.deviation_tolerance_m):
        return f"tolerance passed {tol} != the spec's {w.spec.deviation_tolerance_m} (on_track's)"
    return None


def _on_track(w, args, kwargs, result):
    tol = _arg(args, kwargs, 1, "tolerance_m")
    if not _eq(tol, w.spec.deviation_tolerance_m):
        return f"tolerance passed {tol} != the spec's {w.spec.deviation_tolerance_m} (schedule_set's)"
    return None


def _data_time(w, args, kwargs, result):
    at_receipt = bool(kwargs.get("at_receipt", args[3] if len(args) > 3 else False))
    if at_receipt != (w.dating == "receipt"):
        return f"at_receipt={at_receipt}, but the automaton's ?data edges date at '{w.dating}'"
    return None


def _closure(w, args, kwargs, result):
    s = w.spec
    vl, vf, af = (_arg(args, kwargs, i, n) for i, n in
                  enumerate(("v_leader_max_mps", "v_follower_max_mps", "a_follower_max_mps2")))
    rows = (("v_L", vl, s.leader_v_max_mps, _ge(vl, s.leader_v_max_mps)),
            ("v_F", vf, s.follower_v_max_mps, _eq(vf, s.follower_v_max_mps)),
            ("a_F", af, s.follower_a_max_mps2, _eq(af, s.follower_a_max_mps2)))
    bad = [f"{n} {x} vs {y}" for n, x, y, ok in rows if not ok]
    if bad:
        return "closure with " + ", ".join(bad) + " (the threshold obligation's C reads the spec's)"
    return None


def _emergency(w, args, kwargs, result):
    from ebca.model.vehicle import effective_tracking_error_m

    s = w.spec
    bad = []
    if not _eq(kwargs.get("s_bar_m", np.nan), s.s_bar_m):
        bad.append(f"s_bar {kwargs.get('s_bar_m')} != {s.s_bar_m}")
    if not _ge(kwargs.get("v_leader_max_mps", -1.0), s.leader_v_max_mps):
        bad.append(f"v_L {kwargs.get('v_leader_max_mps')} < {s.leader_v_max_mps}")
    if kwargs.get("tracking_error_at") is None and \
            not _ge(kwargs.get("tracking_error_m", 0.0), effective_tracking_error_m(s)):
        bad.append(f"tracking error {kwargs.get('tracking_error_m', 0.0)} < {effective_tracking_error_m(s)}")
    at = kwargs.get("tracking_error_at")
    quad = getattr(s, "follower_quadrotor", None)
    if at is not None and quad is not None:
        # the escape lemma's certificate adds the controller's bound for the state the escape
        # starts from (proofs/README 3.5, 12): at least TrackingBound.bound_at_state there
        from ebca.model.controller import tracking_error_bound

        tb = tracking_error_bound(quad, s.follower_v_max_mps, s.follower_a_max_mps2)
        for a, j in ((0.0, 0.0), (0.5 * s.follower_a_max_mps2, 0.0), (s.follower_a_max_mps2, 0.0)):
            if not _ge(at(a, j), tb.bound_at_state(a, j)):
                bad.append(f"tracking error at |a| = {a:g} m/s^2: {at(a, j):.4f} < the bound "
                           f"{tb.bound_at_state(a, j):.4f} m")
                break
    lim = _arg(args, kwargs, 3, "limits")
    if not (_eq(lim.v_max_mps, s.follower_v_max_mps) and _eq(lim.a_max_mps2, s.follower_a_max_mps2)):
        bad.append(f"limits v {lim.v_max_mps}, a {lim.a_max_mps2} != the spec's")
    return ("escape certificate with " + "; ".join(bad)) if bad else None


def _crossing(w, args, kwargs, result):
    from ebca.model import compiled_crossing as cc
    from ebca.model.events import event_function, event_lipschitz_mps

    s = w.spec
    plan, pset, thr = args[0], args[1], args[2]
    shift, lip, t0, t1 = args[3], args[4], args[5], args[6]
    if not _ge(thr + shift, s.s_bar_m + s.e_bar_m):
        return f"threshold + shift {thr + shift} < s_bar + e_bar = {s.s_bar_m + s.e_bar_m}"
    bad = _set_args(w, pset)
    if bad:
        return bad
    need = event_lipschitz_mps(s.follower_v_max_mps, pset, t1)
    if not _ge(lip, need):
        return f"Lipschitz bound {lip} < V_F,max + growth = {need} (event_search_sound's)"
    prog = cc.program(plan)
    ps = cc.pset_params(pset) if prog is not None else None
    if ps is not None and t1 > t0 and w.compiled_checked < 200:
        w.compiled_checked += 1
        ts = np.linspace(t0, min(t1, t0 + 10.0), 7)
        want = np.asarray(event_function(plan, pset, thr)(ts), dtype=float)
        n = prog.ints.shape[0]
        tim, pos = np.empty(n), np.empty((n, 3))
        tup = (prog.ints, prog.kids, prog.par, prog.aux)
        got = np.array([cc._f(tup, ps, float(thr), 0.0, float(t), tim, pos) for t in ts])
        if not np.allclose(got, want, rtol=1e-9, atol=1e-9):
            i = int(np.argmax(np.abs(got - want)))
            return (f"the compiled event function differs from the set's distance at t = {ts[i]:.3f} s: "
                    f"{got[i]:.6f} vs {want[i]:.6f} m")
    return None


CONTRACTS: tuple[Contract, ...] = (
    Contract("ebca.model.events", "event_lipschitz_mps",
             "V_F >= v_F,max and a set of the spec's kind growing at >= v_L,max (event_search_sound)",
             _lipschitz),
    Contract("ebca.model.events", "schedule_set",
             "v_L >= v_L,max and the spec's on-track tolerance (set_nesting)", _schedule_set),
    Contract("ebca.model.rules", "on_track", "the spec's on-track tolerance (set_nesting)", _on_track),
    Contract("ebca.model.rules", "data_time_s",
             "the dating the automaton's ?data edges name (set_soundness, accel_ball)", _data_time),
    Contract("ebca.model.planner", "escape_closure_m",
             "the spec's v_L,max (or more), v_F,max, a_F,max (threshold, escape_lemma)", _closure),
    Contract("ebca.model.planner", "plan_emergency",
             "s_bar, v_L,max, the tracking error and the follower's limits of the spec (escape_lemma)",
             _emergency),
    Contract("ebca.model.events", "event_crossing",
             "threshold >= s_bar + e_bar, L >= V_F,max + the set's growth, the compiled f = the set's "
             "distance (event_search_sound)", _crossing),
)


@contextmanager
def _wrapped(watch: Watch):
    """Every contract's function wrapped in every loaded ebca module that refers to it."""
    import importlib

    undo = []
    for c in CONTRACTS:
        mod = importlib.import_module(c.module)
        orig = getattr(mod, c.name)

        def wrapper(*args, __orig=orig, __c=c, **kwargs):
            result = __orig(*args, **kwargs)
            watch.calls[__c.name] += 1
            bad = __c.check(watch, args, kwargs, result)
            if bad and len(watch.mismatches) < 50:
                caller = sys._getframe(1).f_code
                where = "/".join(caller.co_filename.rsplit("/", 2)[-2:])
                watch.mismatches.append(f"{__c.name} called from {caller.co_name} ({where}): {bad}")
            return result

        for name, m in list(sys.modules.items()):
            ours = name == "ebca" or name.startswith("ebca.")
            if ours and m is not None and getattr(m, c.name, None) is orig:
                setattr(m, c.name, wrapper)
                undo.append((m, c.name, orig))
    try:
        yield
    finally:
        for m, name, orig in undo:
            setattr(m, name, orig)


def watched_run(spec, run: Callable[[Any], Any] | None = None) -> Watch:
    """One simulation of the spec (or `run(spec)`) with the contracts watched."""
    from ebca.model import planner, rules, simulator  # noqa: F401  (loaded: their references are wrapped)
    from ebca.model.protocol import build_network

    from .obligations import _dating

    watch = Watch(spec, _dating(build_network(spec))[0])
    with _wrapped(watch):
        (run or simulator.simulate)(spec)
    return watch
