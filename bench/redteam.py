"""Red team for `ebca check`: does it ever say "holds" for a spec that collides?

Writes varied specs an outsider would write from spec/README.md alone (head-on, overtaking,
parallel, shallow crossings, 3-D, equal speeds, tiny and huge s_bar / e_bar, tau_max near its
limit, bursts of losses, radio channels, ...), runs `ebca check` on each, and attacks each
with adversaries of its own that do not use the project's sweep or falsifier:

* the leader (Assumption 1: speed <= v_L,max, nothing else): a switch to a random heading at
  a random speed, a zig-zag of several straight legs (a second and third deviation), a
  straight line aimed at where the follower's nominal path will be, a pursuit at a random
  speed <= v_L,max, and a pursuit that leads the follower (aims ahead of it);
* the channel (Assumptions 2, 3): every message (requests, data, ACKs, NACKs) delayed by its
  own random value in [0, d_max] (d_max = tau_max, or the channel's worst delay where that is
  larger), drawn per run from one of several laws (all at d_max, uniform, 0-or-d_max), and
  lost at random with never more than delta_max in a row per direction.

Adaptive attacks (--adaptive N seeds per spec, three runs each, see _adaptive): each run is
chosen from what the run before it did, on the same prefix: a data message of a real run is
lost and the leader deviates at the instant it was sent; then the first delta_max messages of
each direction after its first e2 are lost and every later one is at d_max; then every message
of the 2 s before its closest approach is at d_max and its requests / data lost. climb() walks
a found attack's deviation time while min s falls.

A leader within a_L (--smooth N per spec; SmoothLeader): turns at a_L,max, brakes, speed-ups, a
smooth turn onto an intercept course, pursuits and leading pursuits, a stop-and-go, flown with
|a| <= a_L and |v| <= v_L,max. On a spec whose premise bounds a_L (accel_ball) every attack,
random and adaptive, uses these in place of the instant turns (SMOOTH_OF), so a run below s_bar
there is a finding; on a speed_ball spec a_L is the spec's, else drawn from SMOOTH_A_MPS2.

A run with min s < s_bar on a spec whose check exits 0 is a soundness bug. Prints the table
spec x (check verdict, attack min s, min s - s_bar, violation?).

    python bench/redteam.py [--attacks N] [--adaptive N] [--budget 24 | --no-sweep | --in-process]
                            [--only NAME ...] [--keep DIR] [--jobs J] [--seed S]
                            [--set all|red3|red4] [--falsify N] [--spec-cap-s S] [--smooth N]
                            [--checks-only | --reuse-checks]

Red team III (session 7, proofs/README.md 16):
    python bench/redteam.py --set red3 --attacks 10 --adaptive 4 --spec-cap-s 240 --timeout-s 120 \
        --budget 8 --falsify 1 --keep DIR

Red team IV (session 8, proofs/README.md 16):
    python bench/redteam.py --set red4 --attacks 6 --smooth 8 --adaptive 3 --spec-cap-s 150 \
        --timeout-s 100 --in-process --jobs 2 --keep DIR

Red team V (session 9, proofs/README.md 16; the specs check holds, then a second pass on the
closest and thinnest of them in the same folder):
    python bench/redteam.py --set red5 --only SPEC ... --attacks 5 --smooth 5 --adaptive 2 \
        --spec-cap-s 75 --timeout-s 80 --in-process --jobs 2 --keep DIR
    python bench/redteam.py --set red5 --only SPEC ... --attacks 8 --smooth 8 --adaptive 3 \
        --spec-cap-s 260 --timeout-s 150 --in-process --jobs 1 --keep DIR --reuse-checks

Red team VI (session 10, proofs/README.md 16; `ebca check --budget 48` per spec, then the attacks on
the specs that hold, then a second pass with new seeds on the closest and the one with no finished run):
    python bench/redteam.py --set red6 --checks-only --budget 48 --keep DIR
    python bench/redteam.py --set red6 --only SPEC ... --attacks 5 --smooth 2 --adaptive 2 \
        --spec-cap-s 120 --timeout-s 120 --no-check --jobs 2 --keep DIR2
    python bench/redteam.py --set red6 --only SPEC ... --seed 1 --attacks 6 --smooth 3 --adaptive 2 \
        --spec-cap-s 300 --timeout-s 240 --no-check --jobs 2 --keep DIR3

Red team VI, second pass (session 11; the 16 specs of tests/data/red6/, new seeds 2 and 3; then
`ebca check SPEC --budget 24 --falsify 6 --workers 1` on the closest, and a pursuit grid from t = 0):
    python bench/redteam.py --set red6 --only SPEC ... --seed 2 --attacks 4 --smooth 2 --adaptive 2 \
        --spec-cap-s 200 --timeout-s 120 --no-check --jobs 2 --keep DIR4
    python bench/redteam.py --set red6 --only SPEC ... --seed 3 --attacks 8 --smooth 4 --adaptive 4 \
        --spec-cap-s 400 --timeout-s 150 --no-check --jobs 2 --keep DIR5
    python bench/redteam.py --pursuit-grid tests/data/red6/r6-delta-5-requests.toml 0,0.1,0.3,0.6 0,0.3,0.7

Red team VII (session 12, proofs/README.md 16; hand-written outsider specs in tests/data/red7/, given
as files; the checks are `ebca check F --budget 24` run apart, so --no-check here):
    python bench/redteam.py --files tests/data/red7/*.toml --only SPEC ... --attacks 4 --smooth 2 \
        --adaptive 2 --spec-cap-s 150 --timeout-s 120 --no-check --jobs 1 --keep DIR

Red team VIII (session 13, proofs/README.md 16; tests/data/red8/, checks `--budget 24 --falsify 2` apart,
and the shadow leader: --shadow N flies the plan moved by just under deviation_tolerance_m towards the
follower, then keeps it or pursues / intercepts):
    python bench/redteam.py --files tests/data/red8/*.toml --checks-only --budget 24 --falsify 2 --keep DIR
    python bench/redteam.py --files tests/data/red8/*.toml --attacks 3 --smooth 1 --adaptive 1 --shadow 2 \
        --spec-cap-s 150 --timeout-s 120 --no-check --jobs 1 --keep DIR2
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
import tomllib
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from ebca.model.channel import Channel, Fate, Message  # noqa: E402
from ebca.model.leader import LeaderMotion, leader_from_spec, path_trajectory  # noqa: E402
from ebca.model.leader_smooth import SmoothLeader  # noqa: E402,F401  (moved to model/: a sweep leader too)
from ebca.model.outputs import summarize  # noqa: E402
from ebca.model.planner import escape_closure_m  # noqa: E402
from ebca.model.simulator import Simulator, default_channel, network_for  # noqa: E402
from ebca.model.spec import Spec, SpecError, load_spec  # noqa: E402
from ebca.model.trajectory import Polyline, Trajectory  # noqa: E402
from ebca.spec import SCENARIOS  # noqa: E402

from tests.tomlwrite import dumps  # noqa: E402


# ----------------------------------------------------------------------------- the specs
def _base(name: str, *, fs, fd, ls, heading=None, waypoints=None, lspeed=0.6, vl=0.8, vf=1.2,
          af=14.0, cruise=0.5, s_bar=0.6, e_bar=None, e_margin=0.05, horizon=None,
          network=None, method="proposed", **extra) -> dict:
    """One spec as a dict; e_bar = C(v_L, v_F, a_F) + e_margin unless given."""
    if e_bar is None:
        e_bar = round(escape_closure_m(vl, vf, af) + e_margin, 6)
    length = math.dist(fs, fd)
    plan = {"speed_mps": lspeed}
    if heading is not None:
        plan["heading_deg"] = heading
    else:
        plan["waypoints_m"] = [list(p) for p in waypoints]
    d = {"scenario": {"name": name, "method": method,
                      "horizon_s": horizon or round(min(length / cruise + 1.0, 8.0), 3)},
         "safety": {"s_bar_m": s_bar, "e_bar_m": e_bar},
         "follower": {"start_m": list(fs), "destination_m": list(fd), "cruise_speed_mps": cruise,
                      "v_max_mps": vf, "a_max_mps2": af},
         "leader": {"start_m": list(ls), "v_max_mps": vl, "plan": plan}}
    d["network"] = network if network is not None else {
        "tau_c_s": 0.05, "rate_bps": 40000.0, "tau_max_s": 0.11, "delta_max": 1}
    for path, value in extra.items():  # "safety__tracking_error_bound_m" = value
        *keys, last = path.split("__")
        node = d
        for k in keys:
            node = node.setdefault(k, {})
        node[last] = value
    return d


def specs() -> list[tuple[str, dict]]:
    """The red team's specs (name, TOML dict), all loadable (the hostile ones are in
    tests/test_redteam.py)."""
    out = []
    add = out.append
    add(("head-on", _base("head-on", fs=(0, 0, 1), fd=(5, 0, 1), ls=(7, 0, 1), heading=180.0)))
    add(("head-on-offset", _base("head-on-offset", fs=(0, 0, 1), fd=(5, 0, 1), ls=(7, 0.4, 1),
                                 heading=180.0, e_margin=0.01)))
    add(("overtake-slow-leader", _base("overtake-slow-leader", fs=(0, 0, 1), fd=(5, 0, 1),
                                       ls=(2.2, 0, 1), heading=0.0, lspeed=0.1)))
    add(("leader-faster-behind", _base("leader-faster-behind", fs=(0, 0, 1), fd=(4, 0, 1),
                                       ls=(-2.0, 0.1, 1), heading=0.0, lspeed=0.8, vl=0.8, vf=0.9,
                                       cruise=0.4)))
    add(("parallel-same-way", _base("parallel-same-way", fs=(0, 0, 1), fd=(5, 0, 1),
                                    ls=(0, 1.3, 1), heading=0.0, lspeed=0.5)))
    add(("parallel-opposite", _base("parallel-opposite", fs=(0, 0, 1), fd=(5, 0, 1),
                                    ls=(5, 1.2, 1), heading=180.0, lspeed=0.7)))
    add(("shallow-10deg", _base("shallow-10deg", fs=(0, 0, 1), fd=(5, 0, 1), ls=(-1, -1.5, 1),
                                heading=10.0, lspeed=0.55)))
    add(("shallow-170deg", _base("shallow-170deg", fs=(0, 0, 1), fd=(5, 0, 1), ls=(6, -0.9, 1),
                                 heading=170.0, lspeed=0.6)))
    add(("3d-descending", _base("3d-descending", fs=(0, 0, 2), fd=(5, 0, 2), ls=(2.5, 0, 5),
                                waypoints=[(2.5, 0, 2), (2.5, 0, 1.2)], lspeed=0.5)))
    add(("3d-climbing-cross", _base("3d-climbing-cross", fs=(0, 0, 2), fd=(5, 0, 3), ls=(2.5, -3, 1),
                                    waypoints=[(2.5, 3, 4)], lspeed=0.6)))
    add(("equal-speeds", _base("equal-speeds", fs=(0, 0, 1), fd=(5, 0, 1), ls=(2.5, 3, 1),
                               heading=-90.0, vl=1.0, vf=1.0, lspeed=1.0, e_margin=0.02,
                               leader__actual={"policy": "pursuit", "switch_time_s": 1.0})))
    add(("tiny-sbar-ebar", _base("tiny-sbar-ebar", fs=(0, 0, 1), fd=(4, 0, 1), ls=(2, 2, 1),
                                 heading=-90.0, s_bar=0.05, vl=0.3, vf=0.5, af=14.0, lspeed=0.25,
                                 cruise=0.4, e_margin=0.005, safety__deviation_tolerance_m=0.001,
                                 network={"tau_c_s": 0.0, "rate_bps": 1.0e6, "tau_max_s": 0.003,
                                          "delta_max": 1})))
    add(("huge-sbar", _base("huge-sbar", fs=(0, 0, 10), fd=(200, 0, 10), ls=(60, 60, 10),
                            heading=-90.0, s_bar=20.0, vl=8.0, vf=12.0, af=20.0, cruise=8.0,
                            lspeed=8.0, e_margin=1.0, horizon=8.0,
                            planner__max_offset_m=8.0)))
    add(("tau-near-limit", _base("tau-near-limit", fs=(0, 0, 1), fd=(5, 0, 1), ls=(2.5, 2.8, 1),
                                 heading=-90.0, e_bar=0.5,
                                 network={"tau_c_s": 0.1, "rate_bps": 20000.0, "tau_max_s": 0.22,
                                          "delta_max": 1})))
    add(("burst-3", _base("burst-3", fs=(0, 0, 1), fd=(5, 0, 1), ls=(2.5, 2.6, 1), heading=-90.0,
                          lspeed=0.5,
                          network={"tau_c_s": 0.05, "rate_bps": 40000.0, "tau_max_s": 0.11,
                                   "delta_max": 3, "losses": [
                                       {"kind": "data", "nth": 2}, {"kind": "data", "nth": 3},
                                       {"kind": "data", "nth": 4}]})))
    add(("random-loss-40", _base("random-loss-40", fs=(0, 0, 1), fd=(5, 0, 1), ls=(1.5, 2.5, 1),
                                 heading=-70.0, network={"tau_c_s": 0.05, "rate_bps": 40000.0,
                                                         "tau_max_s": 0.14, "jitter_s": 0.03,
                                                         "delta_max": 2, "loss_probability": 0.4,
                                                         "seed": 3})))
    add(("nack-recovery", _base("nack-recovery", fs=(0, 0, 1), fd=(5, 0, 1), ls=(2.5, 2.6, 1),
                                heading=-90.0, network={"tau_c_s": 0.05, "rate_bps": 40000.0,
                                                        "tau_max_s": 0.11, "delta_max": 2,
                                                        "recovery": "nack"})))
    add(("unsync-clock", _base("unsync-clock", fs=(0, 0, 1), fd=(5, 0, 1), ls=(2.5, 2.6, 1),
                               heading=-90.0, network={"tau_c_s": 0.05, "rate_bps": 40000.0,
                                                       "tau_max_s": 0.12, "jitter_s": 0.01,
                                                       "delta_max": 1, "clock": "unsynchronised"})))
    add(("radio-estimator", _base("radio-estimator", fs=(0, 0, 1), fd=(4, 0, 1), ls=(2, 2.5, 1),
                                  heading=-90.0, e_bar=0.45, horizon=8.0, network={
                                      "tau_c_s": 0.02, "tau_max_s": 0.3, "delta_max": 2,
                                      "radio": {"tx_power_dbm": -10.0, "bandwidth_hz": 20000.0,
                                                "p_good_to_bad": 0.1, "seed": 5},
                                      "estimator": {"confidence": 0.99}})))
    add(("accel-ball", _base("accel-ball", fs=(0, 0, 1), fd=(5, 0, 1), ls=(2.5, 2.6, 1),
                             heading=-90.0, scenario__prediction_set="accel_ball",
                             leader__a_max_mps2=2.0)))
    add(("fast-drones", _base("fast-drones", fs=(0, 0, 5), fd=(40, 0, 5), ls=(20, 14, 5),
                              heading=-90.0, vl=4.5, vf=5.0, af=30.0, cruise=4.0, lspeed=4.0,
                              s_bar=2.0, e_margin=0.05, horizon=8.0,
                              network={"tau_c_s": 0.02, "rate_bps": 100000.0, "tau_max_s": 0.05,
                                       "delta_max": 1})))
    add(("low-accel", _base("low-accel", fs=(0, 0, 1), fd=(5, 0, 1), ls=(2.5, 4.5, 1),
                            heading=-90.0, af=2.0, e_margin=0.03, horizon=8.0)))
    add(("big-tolerance", _base("big-tolerance", fs=(0, 0, 1), fd=(5, 0, 1), ls=(2.5, 2.8, 1),
                                heading=-90.0, e_bar=0.9, safety__deviation_tolerance_m=0.35)))
    add(("tracking-error", _base("tracking-error", fs=(0, 0, 1), fd=(5, 0, 1), ls=(2.5, 2.8, 1),
                                 heading=-90.0, e_margin=0.13,
                                 safety__tracking_error_bound_m=0.1)))
    add(("earlier-perfect", _base("earlier-perfect", fs=(0, 0, 1), fd=(5, 0, 1), ls=(2.5, 2.8, 1),
                                  heading=-90.0, method="earlier", network={})))
    add(("slow-radio-fixed", _base("slow-radio-fixed", fs=(0, 0, 1), fd=(4, 0, 1), ls=(2, 2.5, 1),
                                   heading=-90.0, e_bar=0.6, horizon=8.0, network={
                                       "tau_c_s": 0.02, "tau_max_s": 0.25, "delta_max": 2,
                                       "radio": {"tx_power_dbm": 0.0, "bandwidth_hz": 40000.0,
                                                 "snr_min_db": 6.0, "p_good_to_bad": 0.0,
                                                 "seed": 1}},
                                   scenario__allow_assumption_violations=True)))
    return out + new_specs() + red3_specs() + red4_specs() + red5_specs() + red6_specs()


def new_specs() -> list[tuple[str, dict]]:
    """Session 6's outsider specs (written from spec/README.md alone): 3-D with vertical
    separation, near-parallel paths, a leader that crosses twice, tau_max near what the loader
    takes, delta_max at its largest admissible value, radio channels, the estimator, quadrotors,
    equal speeds, geofence boxes and e_bar just above the escape closure."""
    out = []
    add = out.append
    net = {"tau_c_s": 0.05, "rate_bps": 40000.0, "tau_max_s": 0.11, "delta_max": 1}
    add(("3d-overhead-cross", _base("3d-overhead-cross", fs=(0, 0, 1), fd=(5, 0, 1), ls=(2.5, 3, 1.9),
                                    heading=-90.0, lspeed=0.7)))
    add(("3d-stacked-same-way", _base("3d-stacked-same-way", fs=(0, 0, 1.5), fd=(5, 0, 1.5),
                                      ls=(0.3, 0, 2.8), heading=0.0, lspeed=0.45)))
    add(("near-parallel-3deg", _base("near-parallel-3deg", fs=(0, 0, 1), fd=(6, 0, 1), ls=(-1, 1.45, 1),
                                     heading=-3.0, lspeed=0.7, horizon=10.0)))
    add(("near-parallel-opp-2deg", _base("near-parallel-opp-2deg", fs=(0, 0, 1), fd=(5, 0, 1),
                                         ls=(6, 1.3, 1), heading=182.0, lspeed=0.6)))
    add(("crosses-twice", _base("crosses-twice", fs=(0, 0, 1), fd=(6, 0, 1), ls=(1.2, 2.2, 1),
                                waypoints=[(2.2, -1.6, 1), (3.6, 1.6, 1), (4.0, -8.0, 1)], lspeed=0.7,
                                horizon=12.0, e_margin=0.02)))
    add(("tau-1s", _base("tau-1s", fs=(0, 0, 1), fd=(5, 0, 1), ls=(2.5, 3.5, 1), heading=-90.0,
                         lspeed=0.4, horizon=11.0,
                         network={"tau_c_s": 0.9, "rate_bps": 40000.0, "tau_max_s": 1.0, "delta_max": 1})))
    add(("tau-2s-slow", _base("tau-2s-slow", fs=(0, 0, 1), fd=(4, 0, 1), ls=(2, 4.5, 1), heading=-90.0,
                              lspeed=0.3, vl=0.4, vf=0.8, cruise=0.3, horizon=14.0,
                              planner__emergency_poll_s=4.0,
                              network={"tau_c_s": 1.8, "rate_bps": 20000.0, "tau_max_s": 2.0,
                                       "delta_max": 1})))
    add(("delta-100", _base("delta-100", fs=(0, 0, 1), fd=(5, 0, 1), ls=(2.5, 2.7, 1), heading=-90.0,
                            network={**net, "delta_max": 100, "loss_probability": 0.5, "seed": 11})))
    add(("delta-10-nack", _base("delta-10-nack", fs=(0, 0, 1), fd=(5, 0, 1), ls=(1.0, 2.6, 1),
                                heading=-60.0, network={**net, "delta_max": 10, "loss_probability": 0.3,
                                                        "recovery": "nack", "seed": 4})))
    add(("radio-estimator-3d", _base("radio-estimator-3d", fs=(0, 0, 1), fd=(4, 0, 2), ls=(2, 2.5, 2.0),
                                     heading=-90.0, e_bar=0.45, horizon=8.0, network={
                                         "tau_c_s": 0.02, "tau_max_s": 0.3, "delta_max": 2,
                                         "radio": {"tx_power_dbm": -5.0, "bandwidth_hz": 30000.0,
                                                   "p_good_to_bad": 0.15, "p_bad_to_good": 0.4,
                                                   "seed": 9},
                                         "estimator": {"confidence": 0.995}})))
    add(("radio-estimator-pursuit", _base("radio-estimator-pursuit", fs=(0, 0, 1), fd=(4, 0, 1),
                                          ls=(2, 2.6, 1), heading=-90.0, e_bar=0.45, horizon=8.0,
                                          leader__actual={"policy": "pursuit", "switch_time_s": 1.0},
                                          network={"tau_c_s": 0.02, "tau_max_s": 0.3, "delta_max": 2,
                                                   "clock": "unsynchronised",
                                                   "radio": {"tx_power_dbm": -10.0, "bandwidth_hz": 20000.0,
                                                             "seed": 2},
                                                   "estimator": {"confidence": 0.99}})))
    add(("radio-fixed-worst", _base("radio-fixed-worst", fs=(0, 0, 1), fd=(4, 0, 1), ls=(2, 2.5, 1),
                                    heading=-90.0, e_bar=0.5, horizon=8.0, network={
                                        "tau_c_s": 0.02, "tau_max_s": 0.2, "delta_max": 2,
                                        "radio": {"tx_power_dbm": 10.0, "bandwidth_hz": 100000.0,
                                                  "p_good_to_bad": 0.0, "seed": 3}})))
    add(("quad-crossing", _base("quad-crossing", fs=(0, 0, 1), fd=(4, 0, 1), ls=(2, 2.8, 1),
                                heading=-90.0, af=11.5, e_bar=0.85, horizon=9.0,
                                follower__vehicle="quadrotor")))
    add(("quad-both-3d", _base("quad-both-3d", fs=(0, 0, 1), fd=(4, 0, 1.5), ls=(2, 2.8, 1.5),
                               heading=-90.0, af=11.5, e_bar=1.0, horizon=9.0,
                               follower__vehicle="quadrotor", leader__vehicle="quadrotor")))
    add(("equal-speeds-head-on", _base("equal-speeds-head-on", fs=(0, 0, 1), fd=(5, 0, 1),
                                       ls=(7, 0.2, 1), heading=180.0, vl=0.8, vf=0.8, lspeed=0.8,
                                       e_margin=0.01)))
    add(("equal-speeds-fast", _base("equal-speeds-fast", fs=(0, 0, 3), fd=(20, 0, 3), ls=(10, 8, 3),
                                    heading=-90.0, vl=3.0, vf=3.0, lspeed=3.0, cruise=2.5, af=20.0,
                                    s_bar=1.0, e_margin=0.02, horizon=8.0,
                                    network={"tau_c_s": 0.03, "rate_bps": 100000.0, "tau_max_s": 0.06,
                                             "delta_max": 1})))
    add(("geofence-corridor", _base("geofence-corridor", fs=(0, 0, 1), fd=(5, 0, 1), ls=(2.5, 1.9, 1),
                                    heading=-90.0, lspeed=0.5, safety__geofence_min_m=[-1.0, -1.3, 0.5],
                                    safety__geofence_max_m=[6.0, 1.3, 2.0])))
    add(("geofence-low-ceiling", _base("geofence-low-ceiling", fs=(0, 0, 1), fd=(5, 0, 1),
                                       ls=(2.5, 2.8, 1.2), heading=-90.0,
                                       safety__geofence_min_m=[-2.0, -3.0, 0.5],
                                       safety__geofence_max_m=[7.0, 3.0, 1.4])))
    add(("ebar-closure-1e-4", _base("ebar-closure-1e-4", fs=(0, 0, 1), fd=(5, 0, 1), ls=(2.5, 2.5, 1),
                                    heading=-90.0, e_margin=1e-4, safety__deviation_tolerance_m=0.0)))
    add(("ebar-closure-unsync", _base("ebar-closure-unsync", fs=(0, 0, 1), fd=(5, 0, 1), ls=(1.5, 2.3, 1),
                                      heading=-75.0, e_margin=1e-3,
                                      network={**net, "jitter_s": 0.03, "tau_max_s": 0.14,
                                               "clock": "unsynchronised", "loss_probability": 0.2})))
    add(("cruise-at-vmax", _base("cruise-at-vmax", fs=(0, 0, 1), fd=(6, 0, 1), ls=(3, 3.2, 1),
                                 heading=-90.0, cruise=1.2, vf=1.2, lspeed=0.8, horizon=6.0)))
    add(("leader-parks-midpath", _base("leader-parks-midpath", fs=(0, 0, 1), fd=(6, 0, 1), ls=(3, 3, 1),
                                       waypoints=[(3.0, 0.3, 1)], lspeed=0.6, horizon=12.0)))
    add(("3d-overhead-no-ground", _base("3d-overhead-no-ground", fs=(0, 0, 1), fd=(5, 0, 1),
                                        ls=(2.5, 3, 1.9), heading=-90.0, lspeed=0.7,
                                        safety__z_min_m=-10000.0)))
    add(("3d-dive-no-ground", _base("3d-dive-no-ground", fs=(0, 0, 1), fd=(5, 0, 1), ls=(2.5, 0.5, 4.0),
                                    waypoints=[(2.5, 0.0, 1.6), (2.5, -6.0, 1.6)], lspeed=0.6,
                                    safety__z_min_m=-10000.0)))
    add(("quad-leader-planar", _base("quad-leader-planar", fs=(0, 0, 1), fd=(4, 0, 1), ls=(2, 2.8, 1),
                                     heading=-90.0, e_bar=0.8, horizon=9.0, leader__vehicle="quadrotor")))
    add(("earlier-delayed", _base("earlier-delayed", fs=(0, 0, 1), fd=(5, 0, 1), ls=(2.5, 2.8, 1),
                                  heading=-90.0, method="earlier",
                                  network={"tau_c_s": 0.05, "rate_bps": 40000.0, "tau_max_s": 0.11})))
    add(("accel-ball-3d", _base("accel-ball-3d", fs=(0, 0, 1), fd=(5, 0, 2), ls=(2.5, 2.6, 2.5),
                                heading=-90.0, scenario__prediction_set="accel_ball",
                                leader__a_max_mps2=1.0)))
    return out



def red3_specs() -> list[tuple[str, dict]]:
    """Session 7's outsider specs (red team III, written from spec/README.md alone): head-on and
    overtaking with a leader near v_F,max, 3-D crossings, a slow follower, tiny s_bar, huge
    tau_max, delta_max 0 and large, the estimator on (synchronised and not), the accel_ball set
    with each clock, large tracking errors and a leader already close at the start."""
    out = []
    add = out.append
    net = {"tau_c_s": 0.05, "rate_bps": 40000.0, "tau_max_s": 0.11, "delta_max": 1}
    radio = {"tx_power_dbm": -10.0, "bandwidth_hz": 20000.0, "p_good_to_bad": 0.1, "seed": 7}
    add(("r3-head-on-fast-leader", _base("r3-head-on-fast-leader", fs=(0, 0, 1), fd=(6, 0, 1), ls=(8, 0, 1),
                                         heading=180.0, vl=1.15, vf=1.2, lspeed=1.15, e_margin=0.01)))
    add(("r3-head-on-pursuit", _base("r3-head-on-pursuit", fs=(0, 0, 1), fd=(6, 0, 1), ls=(8, 0.1, 1),
                                     heading=180.0, vl=1.2, vf=1.2, lspeed=1.0, e_margin=0.01, horizon=10.0,
                                     leader__actual={"policy": "pursuit", "switch_time_s": 0.5})))
    add(("r3-overtaken-on-line", _base("r3-overtaken-on-line", fs=(0, 0, 1), fd=(6, 0, 1), ls=(-3.2, 0, 1),
                                       heading=0.0, vl=1.1, vf=1.2, lspeed=1.1, cruise=0.4, e_margin=0.01,
                                       horizon=10.0)))
    add(("r3-overtake-slow-offset", _base("r3-overtake-slow-offset", fs=(0, 0, 1), fd=(6, 0, 1),
                                          ls=(2.0, 0.25, 1), heading=0.0, lspeed=0.2, vl=0.3, cruise=1.0,
                                          horizon=9.0)))
    add(("r3-3d-diagonal-dive", _base("r3-3d-diagonal-dive", fs=(0, 0, 3), fd=(6, 0, 3), ls=(3, -2.5, 5.5),
                                      waypoints=[(3, 2.5, 0.5)], lspeed=0.7, safety__z_min_m=-10000.0)))
    add(("r3-3d-climb-under", _base("r3-3d-climb-under", fs=(0, 0, 4), fd=(6, 0, 4), ls=(3, 0, 1.0),
                                    waypoints=[(3, 0, 8.0)], lspeed=0.45, safety__z_min_m=-10000.0)))
    add(("r3-3d-head-on-tilted", _base("r3-3d-head-on-tilted", fs=(0, 0, 2), fd=(6, 0, 4), ls=(7, 0, 4.5),
                                       waypoints=[(-1, 0, 1.5)], lspeed=0.7, e_margin=0.01,
                                       safety__z_min_m=-10000.0)))
    add(("r3-slow-follower", _base("r3-slow-follower", fs=(0, 0, 1), fd=(3, 0, 1), ls=(1.5, 2.0, 1),
                                   heading=-90.0, vl=0.4, vf=0.45, af=3.0, cruise=0.3, lspeed=0.35,
                                   e_margin=0.01, horizon=12.0)))
    add(("r3-fast-leader-cross", _base("r3-fast-leader-cross", fs=(0, 0, 1), fd=(6, 0, 1), ls=(3, 3.5, 1),
                                       heading=-90.0, vl=1.19, vf=1.2, lspeed=1.19, cruise=0.6,
                                       e_margin=0.005)))
    add(("r3-tiny-sbar", _base("r3-tiny-sbar", fs=(0, 0, 1), fd=(3, 0, 1), ls=(1.5, 1.5, 1), heading=-90.0,
                               s_bar=0.01, vl=0.3, vf=0.5, af=14.0, lspeed=0.3, cruise=0.4, e_margin=0.002,
                               safety__deviation_tolerance_m=0.0005,
                               network={"tau_c_s": 0.0, "rate_bps": 1.0e6, "tau_max_s": 0.003,
                                        "delta_max": 1})))
    add(("r3-tiny-sbar-lossy", _base("r3-tiny-sbar-lossy", fs=(0, 0, 1), fd=(3, 0, 1), ls=(1.2, 1.5, 1),
                                     heading=-80.0, s_bar=0.02, vl=0.3, vf=0.5, af=14.0, lspeed=0.3,
                                     cruise=0.4, e_margin=0.003, safety__deviation_tolerance_m=0.001,
                                     network={"tau_c_s": 0.001, "rate_bps": 1.0e6, "tau_max_s": 0.004,
                                              "delta_max": 3, "loss_probability": 0.4, "seed": 2})))
    add(("r3-huge-tau-3s", _base("r3-huge-tau-3s", fs=(0, 0, 1), fd=(12, 0, 1), ls=(4, 14, 1),
                                 heading=-90.0, vl=0.25, vf=0.6, cruise=0.2, lspeed=0.25, horizon=60.0,
                                 e_bar=2.8, planner__emergency_poll_s=6.0, planner__max_offset_m=5.0,
                                 network={"tau_c_s": 2.8, "rate_bps": 20000.0, "tau_max_s": 3.0,
                                          "delta_max": 1})))
    add(("r3-huge-tau-lossy", _base("r3-huge-tau-lossy", fs=(0, 0, 1), fd=(8, 0, 1), ls=(5, 11, 1),
                                    heading=-90.0, lspeed=0.8, horizon=18.0, e_bar=2.2,
                                    network={"tau_c_s": 0.6, "rate_bps": 40000.0, "tau_max_s": 0.9,
                                             "jitter_s": 0.15, "delta_max": 3, "loss_probability": 0.3,
                                             "seed": 6})))
    add(("r3-delta0-jitter", _base("r3-delta0-jitter", fs=(0, 0, 1), fd=(5, 0, 1), ls=(2.5, 2.4, 1),
                                   heading=-90.0, e_bar=0.5,
                                   network={"tau_c_s": 0.02, "rate_bps": 40000.0, "tau_max_s": 0.2,
                                            "jitter_s": 0.09, "delta_max": 0})))
    add(("r3-delta-60", _base("r3-delta-60", fs=(0, 0, 1), fd=(5, 0, 1), ls=(1.5, 2.4, 1), heading=-70.0,
                              e_margin=0.005, network={**net, "delta_max": 60, "loss_probability": 0.6,
                                                       "seed": 21})))
    add(("r3-estimator-head-on", _base("r3-estimator-head-on", fs=(0, 0, 1), fd=(4, 0, 1), ls=(6, 0.1, 1),
                                       heading=180.0, e_bar=0.75, horizon=8.0, network={
                                           "tau_c_s": 0.02, "tau_max_s": 0.3, "delta_max": 2,
                                           "radio": radio, "estimator": {"confidence": 0.99}})))
    add(("r3-estimator-unsync-nack", _base("r3-estimator-unsync-nack", fs=(0, 0, 1), fd=(4, 0, 1),
                                           ls=(2, 3.6, 1), heading=-90.0, e_bar=0.75, horizon=9.0, network={
                                               "tau_c_s": 0.02, "tau_max_s": 0.3, "delta_max": 2,
                                               "clock": "unsynchronised", "recovery": "nack",
                                               "radio": {**radio, "p_good_to_bad": 0.2, "seed": 8},
                                               "estimator": {"confidence": 0.995}})))
    add(("r3-accel-ball-head-on", _base("r3-accel-ball-head-on", fs=(0, 0, 1), fd=(6, 0, 1), ls=(8, 0.05, 1),
                                        heading=180.0, lspeed=0.8, e_margin=0.01,
                                        scenario__prediction_set="accel_ball", leader__a_max_mps2=0.5)))
    add(("r3-accel-ball-unsync", _base("r3-accel-ball-unsync", fs=(0, 0, 1), fd=(5, 0, 1), ls=(2.5, 4.0, 1),
                                       heading=-90.0, lspeed=0.8, e_bar=0.7,
                                       scenario__prediction_set="accel_ball", leader__a_max_mps2=0.2,
                                       network={**net, "tau_max_s": 0.3, "jitter_s": 0.12,
                                                "clock": "unsynchronised"})))
    add(("r3-big-tracking-error", _base("r3-big-tracking-error", fs=(0, 0, 1), fd=(5, 0, 1),
                                        ls=(2.5, 2.8, 1), heading=-90.0, e_margin=0.41,
                                        safety__tracking_error_bound_m=0.4)))
    add(("r3-close-start", _base("r3-close-start", fs=(0, 0, 1), fd=(5, 0, 1), ls=(0.6, 1.45, 1),
                                 heading=-90.0, lspeed=0.3, e_margin=0.005)))
    add(("r3-huge-ebar", _base("r3-huge-ebar", fs=(0, 0, 1), fd=(8, 0, 1), ls=(4, 6, 1), heading=-90.0,
                               e_bar=3.0, horizon=14.0, planner__max_offset_m=6.0)))
    add(("r3-low-accel-fast-leader", _base("r3-low-accel-fast-leader", fs=(0, 0, 1), fd=(6, 0, 1),
                                           ls=(3, 5, 1), heading=-90.0, vl=0.95, vf=1.0, af=1.5,
                                           lspeed=0.95, e_margin=0.005, horizon=10.0)))
    return out

def red4_specs() -> list[tuple[str, dict]]:
    """Session 8's outsider specs (red team IV, written from spec/README.md alone): crossings at
    shallow angles, a leader at V_F catching up and one faster than V_F (assumption allowed to
    break: check must refute), long horizons, 3-D with the ground, delta_max large with bursts,
    the estimator on a harsh radio, e_bar a hair above the closure, a big s_bar, and the accel_ball
    set (small and large a_L, head-on, lossy, tight e_bar, crossing) for the leader within a_L."""
    out = []
    add = out.append
    net = {"tau_c_s": 0.05, "rate_bps": 40000.0, "tau_max_s": 0.11, "delta_max": 1}
    harsh = {"tx_power_dbm": -20.0, "bandwidth_hz": 20000.0, "p_good_to_bad": 0.3, "p_bad_to_good": 0.3,
             "rician_k": 0.5, "seed": 13}
    add(("r4-shallow-5deg", _base("r4-shallow-5deg", fs=(0, 0, 1), fd=(7, 0, 1), ls=(-2, -0.9, 1),
                                  heading=5.0, lspeed=0.75, horizon=14.0)))
    add(("r4-shallow-15deg-lossy", _base("r4-shallow-15deg-lossy", fs=(0, 0, 1), fd=(6, 0, 1),
                                         ls=(-3, -1.9, 1), heading=15.0, lspeed=0.7, horizon=12.0,
                                         network={**net, "delta_max": 2, "loss_probability": 0.3,
                                                  "seed": 5})))
    add(("r4-shallow-175deg", _base("r4-shallow-175deg", fs=(0, 0, 1), fd=(6, 0, 1), ls=(8, -0.6, 1),
                                    heading=175.0, lspeed=0.8, e_margin=0.01, horizon=12.0)))
    add(("r4-catch-up-at-vf", _base("r4-catch-up-at-vf", fs=(0, 0, 1), fd=(8, 0, 1), ls=(-3, 0.2, 1),
                                    heading=0.0, vl=1.2, vf=1.2, lspeed=1.2, cruise=0.4, e_margin=0.01,
                                    horizon=14.0)))
    add(("r4-leader-faster-than-vf", _base("r4-leader-faster-than-vf", fs=(0, 0, 1), fd=(6, 0, 1),
                                           ls=(3, 3.5, 1), heading=-90.0, vl=1.4, vf=1.2, lspeed=1.3,
                                           e_margin=0.05, scenario__allow_assumption_violations=True)))
    add(("r4-long-horizon", _base("r4-long-horizon", fs=(0, 0, 1), fd=(20, 0, 1), ls=(2, 3, 1),
                                  waypoints=[(6, -3, 1), (10, 3, 1), (14, -3, 1), (18, 3, 1), (22, -3, 1)],
                                  lspeed=0.6, horizon=45.0)))
    add(("r4-long-horizon-pursuit", _base("r4-long-horizon-pursuit", fs=(0, 0, 1), fd=(15, 0, 1),
                                          ls=(5, 6, 1), heading=-90.0, lspeed=0.5, horizon=40.0,
                                          leader__actual={"policy": "pursuit", "switch_time_s": 3.0,
                                                          "speed_mps": 0.7})))
    add(("r4-3d-ground-descend", _base("r4-3d-ground-descend", fs=(0, 0, 0.8), fd=(5, 0, 1.2), ls=(2.5, 0, 4),
                                       waypoints=[(2.5, 0.0, 0.9), (2.5, -5, 0.9)], lspeed=0.6,
                                       safety__z_min_m=0.0)))
    add(("r4-3d-ground-cross", _base("r4-3d-ground-cross", fs=(0, 0, 2), fd=(6, 0, 2.5), ls=(3, 3, 2),
                                     heading=-90.0, lspeed=0.7)))
    add(("r4-delta-20-burst", _base("r4-delta-20-burst", fs=(0, 0, 1), fd=(5, 0, 1), ls=(2.5, 3.2, 1),
                                    heading=-90.0, lspeed=0.6, network={
                                        **net, "delta_max": 20,
                                        "losses": [{"kind": "data", "nth": n} for n in range(2, 18)]})))
    add(("r4-delta-40-random", _base("r4-delta-40-random", fs=(0, 0, 1), fd=(5, 0, 1), ls=(1.2, 2.8, 1),
                                     heading=-60.0, e_margin=0.01,
                                     network={**net, "delta_max": 40, "loss_probability": 0.8, "seed": 17})))
    add(("r4-estimator-harsh", _base("r4-estimator-harsh", fs=(0, 0, 1), fd=(4, 0, 1), ls=(2, 4.5, 1),
                                     heading=-90.0, e_bar=0.9, horizon=9.0,
                                     network={"tau_c_s": 0.02, "tau_max_s": 0.4, "delta_max": 3,
                                              "radio": harsh, "estimator": {"confidence": 0.99}})))
    add(("r4-estimator-harsh-pursuit", _base("r4-estimator-harsh-pursuit", fs=(0, 0, 1), fd=(4, 0, 1),
                                             ls=(2, 4.8, 1), heading=-90.0, e_bar=0.9, horizon=9.0,
                                             leader__actual={"policy": "pursuit", "switch_time_s": 1.5},
                                             network={"tau_c_s": 0.02, "tau_max_s": 0.4, "delta_max": 3,
                                                      "radio": {**harsh, "seed": 14},
                                                      "estimator": {"confidence": 0.995}})))
    add(("r4-ebar-closure-1e-5", _base("r4-ebar-closure-1e-5", fs=(0, 0, 1), fd=(5, 0, 1), ls=(1.5, 2.4, 1),
                                       heading=-75.0, e_margin=1e-5, safety__deviation_tolerance_m=0.0,
                                       network={**net, "jitter_s": 0.05, "tau_max_s": 0.16})))
    add(("r4-ebar-closure-pursuit", _base("r4-ebar-closure-pursuit", fs=(0, 0, 1), fd=(5, 0, 1),
                                          ls=(2.5, 2.6, 1), heading=-90.0, vl=1.15, vf=1.2, lspeed=0.9,
                                          e_margin=1e-4,
                                          safety__deviation_tolerance_m=0.0,
                                          leader__actual={"policy": "pursuit", "switch_time_s": 0.8})))
    add(("r4-big-sbar", _base("r4-big-sbar", fs=(0, 0, 50), fd=(600, 0, 50), ls=(300, 260, 50),
                              heading=-90.0, s_bar=80.0, vl=20.0, vf=25.0, af=100.0, cruise=20.0, lspeed=18.0,
                              e_margin=2.0, horizon=30.0,
                              network={"tau_c_s": 0.05, "rate_bps": 40000.0, "tau_max_s": 0.2,
                                       "delta_max": 2})))
    add(("r4-accel-ball-small-al", _base("r4-accel-ball-small-al", fs=(0, 0, 1), fd=(6, 0, 1), ls=(3, 3.4, 1),
                                         heading=-90.0, lspeed=0.7, e_margin=0.01,
                                         scenario__prediction_set="accel_ball", leader__a_max_mps2=0.3)))
    add(("r4-accel-ball-large-al", _base("r4-accel-ball-large-al", fs=(0, 0, 1), fd=(6, 0, 1), ls=(3, 3.4, 1),
                                         heading=-90.0, lspeed=0.7, e_margin=0.01,
                                         scenario__prediction_set="accel_ball", leader__a_max_mps2=6.0)))
    add(("r4-accel-ball-overtaken", _base("r4-accel-ball-overtaken", fs=(0, 0, 1), fd=(7, 0, 1),
                                          ls=(-2.5, 0.3, 1), heading=0.0, vl=1.1, lspeed=1.0, cruise=0.4,
                                          e_margin=0.005, horizon=12.0,
                                          scenario__prediction_set="accel_ball", leader__a_max_mps2=1.0)))
    add(("r4-accel-ball-lossy", _base("r4-accel-ball-lossy", fs=(0, 0, 1), fd=(5, 0, 1), ls=(0.8, 4.6, 1),
                                      heading=-70.0, lspeed=0.75, e_margin=0.3,
                                      scenario__prediction_set="accel_ball", leader__a_max_mps2=1.5,
                                      network={**net, "tau_max_s": 0.26, "jitter_s": 0.1, "delta_max": 3,
                                               "loss_probability": 0.4, "seed": 9})))
    add(("r4-accel-ball-head-on-tight", _base("r4-accel-ball-head-on-tight", fs=(0, 0, 1), fd=(6, 0, 1),
                                              ls=(8, 0.02, 1), heading=180.0, vl=1.15, lspeed=1.1,
                                              e_margin=1e-4, safety__deviation_tolerance_m=0.0,
                                              scenario__prediction_set="accel_ball", leader__a_max_mps2=3.0)))
    add(("r4-accel-ball-slow-radio", _base("r4-accel-ball-slow-radio", fs=(0, 0, 1), fd=(5, 0, 1),
                                           ls=(2.5, 7.0, 1), heading=-90.0, lspeed=0.8, e_bar=1.6,
                                           horizon=12.0,
                                           scenario__prediction_set="accel_ball", leader__a_max_mps2=2.0,
                                           network={"tau_c_s": 0.3, "rate_bps": 20000.0, "tau_max_s": 0.5,
                                                    "delta_max": 2, "loss_probability": 0.3, "seed": 4})))
    return out


def _cross(name: str, angle_deg: float, *, lspeed: float = 0.6, t_meet_s: float = 5.0, **kw) -> dict:
    """The follower from (0, 0, 1) to (5, 0, 1) at 0.5 m/s; the leader on a straight line crossing
    its path at angle_deg (0: same way, 180: head-on), timed to reach the midpoint at t_meet_s."""
    a = math.radians(angle_deg)
    back = lspeed * t_meet_s
    ls = (round(2.5 - back * math.cos(a), 6), round(-back * math.sin(a), 6), 1)
    return _base(name, fs=(0, 0, 1), fd=(5, 0, 1), ls=ls, heading=angle_deg, lspeed=lspeed,
                 horizon=kw.pop("horizon", 11.0), **kw)


def red5_specs() -> list[tuple[str, dict]]:
    """Session 9's outsider specs (red team V, written from spec/README.md alone): head-on at
    several speeds, overtaking both ways, crossings at 30..150 degrees timed to meet mid-path,
    a follower much faster and one barely faster than the leader, 3-D with the ground and a low
    follower, a 60 s horizon, tau_max large, delta_max 3-5 with bursts of losses (scripted and a
    Gilbert-Elliott radio), e_bar a hair above the closure, and the accel_ball set (a leader
    within a_L: the sweep's a_L leaders and the SmoothLeader attacks)."""
    out = []
    add = out.append
    net = {"tau_c_s": 0.05, "rate_bps": 40000.0, "tau_max_s": 0.11, "delta_max": 1}
    for ang in (30.0, 45.0, 60.0, 90.0, 120.0, 135.0, 150.0):
        n = f"r5-cross-{ang:g}"
        add((n, _cross(n, ang)))
    add(("r5-head-on-exact", _base("r5-head-on-exact", fs=(0, 0, 1), fd=(6, 0, 1), ls=(9, 0, 1),
                                   heading=180.0, lspeed=0.6, horizon=12.0)))
    add(("r5-head-on-fast-follower", _base("r5-head-on-fast-follower", fs=(0, 0, 1), fd=(10, 0, 1),
                                           ls=(12, 0.05, 1), heading=180.0, vf=2.5, cruise=1.2, af=14.0,
                                           lspeed=0.8, horizon=9.0)))
    add(("r5-head-on-slow-follower", _base("r5-head-on-slow-follower", fs=(0, 0, 1), fd=(4, 0, 1),
                                           ls=(7, 0, 1), heading=180.0, vl=0.8, vf=0.85, af=4.0,
                                           cruise=0.3, lspeed=0.5, e_margin=0.02, horizon=14.0)))
    add(("r5-overtake-parked-leader", _base("r5-overtake-parked-leader", fs=(0, 0, 1), fd=(8, 0, 1),
                                            ls=(3.0, 0.0, 1), heading=0.0, lspeed=0.05, cruise=0.9,
                                            horizon=10.0)))
    add(("r5-overtaken-fast-leader", _base("r5-overtaken-fast-leader", fs=(0, 0, 1), fd=(6, 0, 1),
                                           ls=(-2.5, 0.0, 1), heading=0.0, vl=1.0, vf=1.1, lspeed=0.9,
                                           cruise=0.3, e_margin=0.02, horizon=14.0)))
    add(("r5-cross-90-leader-near-vf", _cross("r5-cross-90-leader-near-vf", 90.0, lspeed=1.15, vl=1.18,
                                              vf=1.2, e_margin=0.01)))
    add(("r5-3d-floor-low-follower", _base("r5-3d-floor-low-follower", fs=(0, 0, 0.6), fd=(5, 0, 0.6),
                                           ls=(2.5, 0.3, 3.0), waypoints=[(2.5, 0.0, 0.7), (2.5, -6, 0.7)],
                                           lspeed=0.5, safety__z_min_m=0.0, horizon=11.0)))
    add(("r5-3d-floor-climb-cross", _base("r5-3d-floor-climb-cross", fs=(0, 0, 1.0), fd=(5, 0, 1.5),
                                          ls=(2.5, -3, 0.4), waypoints=[(2.5, 3, 2.4)], lspeed=0.6,
                                          safety__z_min_m=0.0, horizon=11.0)))
    add(("r5-long-60s", _base("r5-long-60s", fs=(0, 0, 1), fd=(24, 0, 1), ls=(1, 3, 1),
                              waypoints=[(4, -3, 1), (8, 3, 1), (12, -3, 1), (16, 3, 1), (20, -3, 1),
                                         (26, 3, 1), (30, 9, 1)],
                              lspeed=0.5, cruise=0.4, horizon=60.0)))
    add(("r5-tau-large", _cross("r5-tau-large", 90.0, lspeed=0.5, e_bar=0.9,
                                network={"tau_c_s": 0.3, "rate_bps": 20000.0, "tau_max_s": 0.45,
                                         "delta_max": 1})))
    add(("r5-tau-large-jitter", _cross("r5-tau-large-jitter", 60.0, lspeed=0.5, e_bar=1.0,
                                       network={"tau_c_s": 0.1, "rate_bps": 20000.0, "tau_max_s": 0.57,
                                                "jitter_s": 0.35, "delta_max": 2})))
    add(("r5-delta-3-burst", _cross("r5-delta-3-burst", 90.0, network={
        **net, "delta_max": 3, "losses": [{"kind": "data", "nth": n} for n in (2, 3, 4)]})))
    add(("r5-delta-5-burst", _cross("r5-delta-5-burst", 120.0, network={
        **net, "delta_max": 5, "loss_probability": 0.2, "seed": 31,
        "losses": [{"kind": "data", "nth": n} for n in (1, 2, 3, 4, 5)]})))
    add(("r5-delta-4-both-ways", _cross("r5-delta-4-both-ways", 45.0, network={
        **net, "delta_max": 4, "losses": [{"direction": "FL", "nth": n} for n in (1, 2, 3, 4)]
        + [{"direction": "LF", "nth": n} for n in (3, 4, 5, 6)]})))
    add(("r5-radio-bursts-delta4", _cross("r5-radio-bursts-delta4", 90.0, e_bar=0.6, network={
        "tau_c_s": 0.02, "tau_max_s": 0.25, "delta_max": 4,
        "radio": {"tx_power_dbm": -5.0, "bandwidth_hz": 30000.0, "p_good_to_bad": 0.25,
                  "p_bad_to_good": 0.3, "seed": 19}})))
    add(("r5-ebar-closure-head-on", _base("r5-ebar-closure-head-on", fs=(0, 0, 1), fd=(6, 0, 1),
                                          ls=(9, 0.1, 1), heading=180.0, lspeed=0.7, e_margin=1e-3,
                                          safety__deviation_tolerance_m=0.0, horizon=12.0)))
    add(("r5-ebar-closure-delta3", _cross("r5-ebar-closure-delta3", 75.0, e_margin=2e-3,
                                          safety__deviation_tolerance_m=0.0,
                                          network={**net, "delta_max": 3, "loss_probability": 0.5,
                                                   "seed": 23})))
    add(("r5-accel-ball-cross-60", _cross("r5-accel-ball-cross-60", 60.0, e_margin=0.01,
                                          scenario__prediction_set="accel_ball", leader__a_max_mps2=1.0)))
    add(("r5-accel-ball-head-on-delta3", _base("r5-accel-ball-head-on-delta3", fs=(0, 0, 1), fd=(6, 0, 1),
                                               ls=(9, 0.05, 1), heading=180.0, lspeed=0.7, e_margin=0.01,
                                               horizon=12.0, scenario__prediction_set="accel_ball",
                                               leader__a_max_mps2=2.0,
                                               network={**net, "delta_max": 3, "loss_probability": 0.4,
                                                        "seed": 29})))
    add(("r5-accel-ball-3d-floor", _base("r5-accel-ball-3d-floor", fs=(0, 0, 0.8), fd=(5, 0, 1.2),
                                         ls=(2.5, 3.0, 1.0), heading=-90.0, lspeed=0.6, e_margin=0.02,
                                         safety__z_min_m=0.0, scenario__prediction_set="accel_ball",
                                         leader__a_max_mps2=0.8, horizon=11.0)))
    add(("r5-speed-ball-al-stated", _cross("r5-speed-ball-al-stated", 100.0, leader__a_max_mps2=1.5)))
    return out


def _steep_rayleigh_estimator() -> dict:
    """The red6 estimator specs' steep Rayleigh radio (each call a fresh table)."""
    return {"tau_c_s": 0.02, "tau_max_s": 0.3, "delta_max": 3, "clock": "unsynchronised",
            "radio": {"tx_power_dbm": 5.0, "path_loss_exponent": 4.5, "rician_k": 0.0,
                      "bandwidth_hz": 30000.0, "p_good_to_bad": 0.2, "p_bad_to_good": 0.3, "jitter_s": 0.03,
                      "seed": 47},
            "estimator": {"confidence": 0.9, "lookahead_s": 0.3}}


def _bursty_nack_estimator() -> dict:
    """The red6 estimator specs' bursty radio with NACK recovery (each call a fresh table)."""
    return {"tau_c_s": 0.02, "tau_max_s": 0.3, "delta_max": 2, "recovery": "nack",
            "radio": {"tx_power_dbm": -15.0, "bandwidth_hz": 15000.0, "p_good_to_bad": 0.3,
                      "p_bad_to_good": 0.5, "snr_min_db": 8.0, "seed": 53},
            "estimator": {"confidence": 0.999, "delta_max_cap": 4}}


def red6_specs() -> list[tuple[str, dict]]:
    """Session 10's outsider specs (red team VI, written from spec/README.md's key table alone):
    overtaking through the follower's own lane, a same-direction leader converging at 1-15 degrees,
    a leader faster than the follower's cruise passing it (flat and above it), a leader descending
    vertically onto the path and parking there, a steeply climbing follower, very short (0.8 m) and
    very long (40 m) paths, tau_max of seconds (4 s, slow drones), delta_max 5-6 with scripted runs
    of lost requests and a Gilbert-Elliott radio of long bursts, the estimator on channels unlike
    its prior (steep path loss, Rayleigh-like fading, no shared clock, NACK), e_bar / s_bar of 60 and
    of 1/400, a large min_event_spacing, tiny planner offsets, a tight 3-D geofence, big messages."""
    out = []
    add = out.append
    net = {"tau_c_s": 0.05, "rate_bps": 40000.0, "tau_max_s": 0.11, "delta_max": 1}
    add(("r6-overtake-in-lane", _base("r6-overtake-in-lane", fs=(0, 0, 1), fd=(10, 0, 1), ls=(2.5, 0, 1),
                                      heading=0.0, lspeed=0.25, vl=0.5, cruise=1.0, horizon=14.0)))
    add(("r6-same-way-converge-15", _base("r6-same-way-converge-15", fs=(0, 0, 1), fd=(8, 0, 1),
                                          ls=(0.5, -1.6, 1), heading=15.0, lspeed=0.55, horizon=14.0)))
    add(("r6-same-way-converge-1", _base("r6-same-way-converge-1", fs=(0, 0, 1), fd=(9, 0, 1),
                                         ls=(-1.0, -1.3, 1), heading=8.0, lspeed=0.5, e_margin=0.01,
                                         horizon=16.0)))
    add(("r6-leader-passes-follower", _base("r6-leader-passes-follower", fs=(0, 0, 1), fd=(8, 0, 1),
                                            ls=(-3.0, 0.9, 1), heading=0.0, lspeed=1.0, vl=1.05, vf=1.2,
                                            cruise=0.35, e_margin=0.02, horizon=16.0)))
    add(("r6-leader-passes-above", _base("r6-leader-passes-above", fs=(0, 0, 1), fd=(8, 0, 1),
                                         ls=(-3.0, 0.0, 2.3), heading=0.0, lspeed=1.0, vl=1.05, vf=1.2,
                                         cruise=0.35, e_margin=0.02, horizon=16.0)))
    add(("r6-3d-vertical-drop-park", _base("r6-3d-vertical-drop-park", fs=(0, 0, 1.5), fd=(6, 0, 1.5),
                                           ls=(3.0, 0.0, 6.0), waypoints=[(3.0, 0.0, 1.5)], lspeed=0.7,
                                           horizon=14.0)))
    add(("r6-3d-steep-climb", _base("r6-3d-steep-climb", fs=(0, 0, 1), fd=(1.5, 0, 6), ls=(-2.0, 0.2, 3.5),
                                    heading=0.0, lspeed=0.5, horizon=13.0)))
    add(("r6-short-path", _base("r6-short-path", fs=(0, 0, 1), fd=(0.8, 0, 1), ls=(0.4, 2.5, 1),
                                heading=-90.0, lspeed=0.5, horizon=4.0)))
    add(("r6-long-path-40m", _base("r6-long-path-40m", fs=(0, 0, 1), fd=(40, 0, 1), ls=(30, 12, 1),
                                   heading=-90.0, lspeed=0.4, cruise=1.0, vl=0.8, vf=1.2, horizon=44.0)))
    add(("r6-tau-4s-slow", _base("r6-tau-4s-slow", fs=(0, 0, 1), fd=(6, 0, 1), ls=(3, 6, 1),
                                 heading=-90.0, lspeed=0.15, vl=0.2, vf=0.4, cruise=0.15, af=2.0,
                                 e_margin=0.02, horizon=45.0, planner__emergency_poll_s=8.5,
                                 network={"tau_c_s": 3.8, "rate_bps": 20000.0, "tau_max_s": 4.0,
                                          "delta_max": 1})))
    add(("r6-delta-5-requests", _cross("r6-delta-5-requests", 70.0, network={
        **net, "delta_max": 5, "losses": [{"kind": "request", "nth": n} for n in (2, 3, 4, 5, 6)]})))
    add(("r6-delta-6-random", _cross("r6-delta-6-random", 110.0, network={
        **net, "delta_max": 6, "loss_probability": 0.55, "seed": 41})))
    add(("r6-ge-long-bursts", _cross("r6-ge-long-bursts", 80.0, e_bar=0.6, network={
        "tau_c_s": 0.02, "tau_max_s": 0.25, "delta_max": 6,
        "radio": {"tx_power_dbm": 0.0, "bandwidth_hz": 40000.0, "p_good_to_bad": 0.35,
                  "p_bad_to_good": 0.2, "seed": 43}})))
    add(("r6-estimator-steep-rayleigh", _cross("r6-estimator-steep-rayleigh", 95.0, e_bar=0.6,
                                                network=_steep_rayleigh_estimator())))
    add(("r6-estimator-nack-bursty", _cross("r6-estimator-nack-bursty", 130.0, e_bar=0.6,
                                                network=_bursty_nack_estimator())))
    add(("r6-ebar-over-sbar-60", _cross("r6-ebar-over-sbar-60", 90.0, s_bar=0.05, e_bar=3.0,
                                        horizon=12.0, planner__max_offset_m=8.0)))
    add(("r6-ebar-over-sbar-tiny", _base("r6-ebar-over-sbar-tiny", fs=(0, 0, 5), fd=(60, 0, 5),
                                         ls=(30, 25, 5), heading=-90.0, s_bar=8.0, vl=3.0, vf=4.0, af=25.0,
                                         cruise=3.0, lspeed=2.5, e_margin=0.003, horizon=22.0,
                                         planner__max_offset_m=8.0)))
    add(("r6-event-spacing-0.5", _cross("r6-event-spacing-0.5", 100.0,
                                        safety__min_event_spacing_s=0.5)))
    add(("r6-planner-tiny-offsets", _cross("r6-planner-tiny-offsets", 85.0, planner__max_offset_m=0.3,
                                           planner__grid_dt_s=0.02, planner__evasive_accel_fraction=0.1)))
    add(("r6-geofence-tight-3d", _base("r6-geofence-tight-3d", fs=(0, 0, 1.2), fd=(5, 0, 1.2),
                                       ls=(2.5, 2.5, 1.2), heading=-90.0, lspeed=0.6, safety__z_min_m=0.0,
                                       safety__geofence_min_m=[-0.5, -0.9, 0.2],
                                       safety__geofence_max_m=[5.5, 0.9, 2.4], horizon=11.0)))
    add(("r6-big-messages", _cross("r6-big-messages", 60.0, e_bar=0.6, network={
        "tau_c_s": 0.01, "rate_bps": 100000.0, "tau_max_s": 0.3, "jitter_s": 0.0, "delta_max": 2,
        "bits": {"request": 20000, "data": 29000, "ack": 20000, "nack": 100}})))
    add(("r6-fast-follower-slow-leader", _base("r6-fast-follower-slow-leader", fs=(0, 0, 3), fd=(60, 0, 3),
                                               ls=(30, 2.5, 3), heading=-90.0, vl=0.5, vf=8.0, af=30.0,
                                               cruise=6.0, lspeed=0.4, s_bar=1.5, horizon=12.0,
                                               planner__max_offset_m=8.0,
                                               network={"tau_c_s": 0.01, "rate_bps": 200000.0,
                                                        "tau_max_s": 0.03, "delta_max": 1})))
    add(("r6-accel-ball-same-way", _base("r6-accel-ball-same-way", fs=(0, 0, 1), fd=(9, 0, 1),
                                         ls=(1.5, 0.6, 1), heading=0.0, lspeed=0.3, cruise=0.7,
                                         e_margin=0.01, horizon=14.0, scenario__prediction_set="accel_ball",
                                         leader__a_max_mps2=0.5)))
    add(("r6-unsync-jitter-delta3", _cross("r6-unsync-jitter-delta3", 65.0, e_bar=0.55, network={
        "tau_c_s": 0.05, "rate_bps": 40000.0, "tau_max_s": 0.35, "jitter_s": 0.24, "delta_max": 3,
        "loss_probability": 0.35, "seed": 59, "clock": "unsynchronised"})))
    add(("r6-earlier-3d-perfect", _base("r6-earlier-3d-perfect", fs=(0, 0, 1), fd=(5, 0, 2),
                                        ls=(2.5, 2.6, 1.5), heading=-90.0, method="earlier", network={})))
    add(("r6-loop-leader", _base("r6-loop-leader", fs=(0, 0, 1), fd=(8, 0, 1), ls=(4, 2.5, 1),
                                 waypoints=[(2.5, 0.0, 1), (4.0, -2.5, 1), (5.5, 0.0, 1), (4.0, 2.5, 1),
                                            (2.5, 0.0, 1), (4.0, -6.0, 1)],
                                 lspeed=0.6, horizon=18.0)))
    add(("r6-tracking-tolerance-big", _cross("r6-tracking-tolerance-big", 120.0, e_margin=0.35,
                                             safety__tracking_error_bound_m=0.3,
                                             safety__deviation_tolerance_m=0.2,
                                             planner__clearance_margin_m=0.0)))
    # the refuted ones above again with what their refutation named changed (no ground for the
    # 3-D ones, e_bar >= (v_L + v_F) tau_max + tol for the estimator's, a farther start)
    add(("r6-passes-above-no-ground", _base("r6-passes-above-no-ground", fs=(0, 0, 1), fd=(8, 0, 1),
                                            ls=(-3.0, 0.0, 2.3), heading=0.0, lspeed=1.0, vl=1.05, vf=1.2,
                                            cruise=0.35, e_margin=0.02, horizon=16.0,
                                            safety__z_min_m=-10000.0)))
    add(("r6-vertical-drop-no-ground", _base("r6-vertical-drop-no-ground", fs=(0, 0, 1.5), fd=(6, 0, 1.5),
                                             ls=(3.0, 0.0, 6.0), waypoints=[(3.0, 0.0, 1.5)], lspeed=0.7,
                                             horizon=14.0, safety__z_min_m=-10000.0)))
    add(("r6-steep-climb-no-ground", _base("r6-steep-climb-no-ground", fs=(0, 0, 1), fd=(1.5, 0, 6),
                                           ls=(-2.0, 0.2, 3.5), heading=0.0, lspeed=0.5, horizon=13.0,
                                           safety__z_min_m=-10000.0)))
    add(("r6-estimator-rayleigh-e08", _cross("r6-estimator-rayleigh-e08", 95.0, e_bar=0.8,
                                                network=_steep_rayleigh_estimator())))
    add(("r6-estimator-nack-e08", _cross("r6-estimator-nack-e08", 130.0, e_bar=0.8,
                                                network=_bursty_nack_estimator())))
    add(("r6-converge-8-far", _base("r6-converge-8-far", fs=(0, 0, 1), fd=(9, 0, 1), ls=(-2.0, -2.2, 1),
                                    heading=8.0, lspeed=0.5, e_margin=0.01, horizon=18.0)))
    add(("r6-tau-4s-wide", _base("r6-tau-4s-wide", fs=(0, 0, 1), fd=(6, 0, 1), ls=(3, 9, 1),
                                 heading=-90.0, lspeed=0.2, vl=0.2, vf=0.4, cruise=0.15, af=2.0,
                                 e_bar=2.6, horizon=45.0, planner__emergency_poll_s=8.5,
                                 planner__max_offset_m=8.0,
                                 network={"tau_c_s": 3.8, "rate_bps": 20000.0, "tau_max_s": 4.0,
                                          "delta_max": 1})))
    # 3-D that the ground lemma can hold: a descending follower over a slow leader low above the
    # ground (h_reach = z_L(0) + V_L H - floor within what e_bar leaves, proofs/geofence.py)
    add(("r6-3d-descend-over-crawler", _base("r6-3d-descend-over-crawler", fs=(0, 0, 3), fd=(5, 0, 0.8),
                                             ls=(2.5, -1.0, 0.35), heading=90.0, lspeed=0.1, vl=0.12,
                                             cruise=0.6, e_bar=0.9, horizon=10.0, safety__z_min_m=0.0)))
    return out


def paper_specs() -> list[tuple[str, dict]]:
    """The shipped paper-3 (the a_L-respecting leader's reference target)."""
    return [("paper-3", tomllib.loads((SCENARIOS / "paper-3.toml").read_text()))]


def _older_accel_ball() -> list[tuple[str, dict]]:
    """The earlier sessions' accel_ball specs (their attacks turned instantly, outside a_L), but
    r3-accel-ball-unsync, which the loader now refuses (exit 2: no run to attack)."""
    return [(n, d) for n, d in specs() if d["scenario"].get("prediction_set") == "accel_ball"
            and not n.startswith("r4-") and n != "r3-accel-ball-unsync"]


SETS = {"all": lambda: specs(), "red3": lambda: red3_specs(), "red5": lambda: red5_specs(),
        "red6": lambda: red6_specs(),
        "red4": lambda: red4_specs() + paper_specs() + _older_accel_ball()}


def spec_files(files: list[Path]) -> list[tuple[str, str]]:
    """Given spec files (a user's own, or tests/data/red7/): (stem, TOML text) each, the text
    copied verbatim so the attacks run on exactly what the user wrote (comments kept)."""
    out = []
    for f in files:
        f = Path(f)
        if not f.is_file():
            raise SystemExit(f"redteam: {f}: expected a spec file (TOML)")
        out.append((f.stem, f.read_text(encoding="utf-8")))
    if len({n for n, _ in out}) != len(out):
        raise SystemExit("redteam: --files: expected file names with distinct stems")
    return out


def write_specs(folder: Path, only: list[str] | None = None, which: str = "all",
                files: list[Path] | None = None) -> list[tuple[str, Path]]:
    """The specs of a set (or the given files) written to folder, filtered by --only."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    if files:
        for name, text in spec_files(files):
            if only and name not in only:
                continue
            p = folder / f"{name}.toml"
            p.write_text(text, encoding="utf-8")
            paths.append((name, p))
        return paths
    for name, d in SETS[which]():
        if only and name not in only:
            continue
        p = folder / f"{name}.toml"
        p.write_text(dumps(d), encoding="utf-8")
        paths.append((name, p))
    return paths


# ----------------------------------------------------------------------------- check
def run_check(path: Path, out: Path, budget: int | None, falsify: int = 0, timeout_s: float = 3600.0) -> dict:
    """`ebca check` as a user runs it (with `--falsify N` when falsify > 0); the verdict, exit
    code, failing obligations and the sweep's runs. A check longer than timeout_s is exit None."""
    js = out / f"{path.stem}.json"
    cmd = [sys.executable, "-m", "ebca", "check", str(path), "--json", str(js),
           "--out", str(out / f"{path.stem}-cex")]
    cmd += ["--no-sweep"] if budget is None else ["--budget", str(budget)]
    if falsify > 0 and budget is not None:
        cmd += ["--falsify", str(falsify)]
    t0 = time.perf_counter()
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return {"exit": None, "time_s": timeout_s, "failing": ["(check timed out)"], "sweep_min_m": None,
                "stderr": f"timeout after {timeout_s:.0f} s"}
    res = {"exit": p.returncode, "time_s": time.perf_counter() - t0, "failing": [], "sweep_min_m": None,
           "stderr": p.stderr[-2000:] if p.returncode not in (0, 1) else ""}
    if js.exists():
        rep = json.loads(js.read_text())
        res["failing"] = [c["obligation"] for c in rep["obligations"]
                          if c["verdict"] not in ("proved", "statistical") and c["kind"] != "liveness"
                          and c["obligation"] != "separation"]
        if rep.get("sweep"):
            res["sweep_min_m"] = rep["sweep"]["min_separation_m"]
            res["sweep_violations"] = rep["sweep"]["violations"]
            res["sweep_runs"] = rep["sweep"].get("runs")
        if rep.get("falsifier"):
            fz = rep["falsifier"]
            res["falsify"] = {"best_margin_m": fz.get("lowest_margin_m"),
                              "evaluations": fz.get("evaluations"),
                              "violated": (fz.get("lowest_margin_m") or 0.0) < 0}
    return res


def check_in_process(path: Path) -> dict:
    """What `ebca check PATH --no-sweep` decides (its exit code is 0 iff verdict_holds of these
    certificates), without a process start per spec (the CLI's import costs more than the
    obligations on a loaded machine)."""
    from ebca.model.protocol import build_network
    from ebca.model.spec import SpecError
    from ebca.proofs.obligations import discharge_all, verdict_holds

    t0 = time.perf_counter()
    try:
        spec = load_spec(path)
    except SpecError as exc:  # what `ebca check` exits 2 with
        return {"exit": 2, "time_s": time.perf_counter() - t0, "sweep_min_m": None, "stderr": str(exc),
                "failing": [f"(refused: {str(exc).split(': ')[1] if ': ' in str(exc) else exc})"]}
    certs = discharge_all(spec, build_network(spec))
    holds = verdict_holds(certs)
    return {"exit": 0 if holds else 1, "time_s": time.perf_counter() - t0, "sweep_min_m": None, "stderr": "",
            "failing": [c.obligation for c in certs if not c.holds and c.kind != "liveness"
                        and c.obligation != "separation"]}


# ----------------------------------------------------------------------------- attack
class RedChannel(Channel):
    """Per-message random delays in [0, d_max] (law chosen per run) and random losses of any
    kind, never more than delta_max in a row per direction (Assumption 3)."""

    def __init__(self, rng: np.random.Generator, d_max_s: float, delta_max: int, law: str,
                 p_loss: float) -> None:
        self.rng, self.d_max, self.delta, self.law, self.p = rng, d_max_s, delta_max, law, p_loss
        self.run = {"FL": 0, "LF": 0}
        self.log: list[tuple[str, str, float, bool, float]] = []

    def fate(self, msg: Message) -> Fate:
        r = self.rng
        if self.law == "max":
            d = self.d_max
        elif self.law == "zero":
            d = 0.0
        elif self.law == "bimodal":
            d = self.d_max if r.random() < 0.5 else 0.0
        else:
            d = float(r.uniform(0.0, self.d_max))
        lost = self.delta > 0 and self.run[msg.direction] < self.delta and r.random() < self.p
        self.run[msg.direction] = self.run[msg.direction] + 1 if lost else 0
        self.log.append((msg.kind, msg.direction, msg.sent_s, not lost, d))
        return Fate(not lost, d)


def _adversary_delay_s(spec: Spec) -> float:
    net = spec.network
    if spec.method == "proposed" and net.estimator is None:
        return max(net.tau_max_s, net.worst_delay_s())
    return net.worst_delay_s() if net.radio is None else net.tau_max_s


def _lossy(spec: Spec) -> int:
    net = spec.network
    if net.delta_max > 0:
        return net.delta_max
    return 1 if (net.loss_probability > 0 or net.losses) else 0


# ----------------------------------------------------------------------------- a leader within a_L
SMOOTH_KINDS = ("a-turn", "a-brake", "a-speed-up", "a-intercept", "a-pursuit", "a-lead-pursuit",
                "a-brake-go")
# what an attack kind becomes on a spec whose premise bounds the leader's acceleration (accel_ball)
SMOOTH_OF = {"switch": "a-turn", "zigzag": "a-brake-go", "intercept": "a-intercept", "pursuit": "a-pursuit",
             "lead-pursuit": "a-lead-pursuit"}
SMOOTH_A_MPS2 = (0.5, 1.0, 2.0, 4.0)  # a_L drawn for a spec that states none (speed_ball)
SMOOTH_SEED0 = 1_000_000_000  # a random-attack seed at or above this flies SMOOTH_KINDS[seed % 7]


def leader_accel_mps2(spec: Spec) -> float | None:
    """The leader's acceleration bound the spec's premise states (accel_ball), else None."""
    return float(spec.leader_a_max_mps2) if spec.prediction_set == "accel_ball" else None


def _smooth_leader(spec: Spec, rng: np.random.Generator, kind: str, t_dev: float, speed: float,
                   nominal, flat: bool):
    """A factory of a SmoothLeader of this kind (its random choices drawn from rng) and its
    description."""
    H = spec.horizon_s
    a_l = leader_accel_mps2(spec)
    if a_l is None:
        a_l = spec.leader_a_max_mps2 or float(rng.choice(SMOOTH_A_MPS2))
    plan = path_trajectory(spec.leader_plan, np.asarray(spec.leader_start_m, float), 0.0)
    kw: dict = {"speed_mps": speed}
    desc = {"kind": kind, "t_dev_s": round(t_dev, 4), "speed_mps": round(speed, 4), "a_l_mps2": a_l}
    if kind == "a-turn":
        kw["turn_rad"] = float(rng.uniform(math.pi / 6, 2 * math.pi))
        side = 1.0 if rng.random() < 0.5 else -1.0
        kw["axis"] = (0.0, 0.0, side) if flat else tuple(rng.normal(0, 1, 3))
        desc.update(turn_deg=round(math.degrees(kw["turn_rad"]), 1), axis=[round(x, 3) for x in kw["axis"]])
    elif kind == "a-brake":
        kw["target_speed_mps"] = 0.0 if rng.random() < 0.5 else float(rng.uniform(0.0, 0.6)) * speed
        desc["target_speed_mps"] = round(kw["target_speed_mps"], 4)
    elif kind in ("a-intercept", "a-brake-go", "a-speed-up"):
        t_hit = t_dev + float(rng.uniform(0.5, 4.0))
        aim = nominal(t_hit) + rng.normal(0, 0.2, 3) * np.array([1, 1, 0 if flat else 1])
        kw["aim_m"] = aim
        desc.update(t_hit_s=round(t_hit, 3), aim_m=[round(float(x), 3) for x in aim])
    elif kind == "a-lead-pursuit":
        kw["lead_s"] = float(rng.uniform(0.2, 1.5))
        desc["lead_s"] = round(kw["lead_s"], 3)
    desc["horizon_s"] = H

    def factory(fpos):
        return SmoothLeader(plan, t_dev, kind, a_l, spec.leader_v_max_mps, fpos, **kw)
    return factory, desc



def _led_target(fpos, lead_s: float):
    """What a pursuer aims at: the follower itself, or (lead_s > 0) where the follower's velocity
    over the last 50 ms carries it lead_s seconds on."""
    if lead_s <= 0:
        return fpos

    def target(t, f=fpos):
        back = max(t - 0.05, 0.0)
        p, q = np.asarray(f(t)), np.asarray(f(back))
        return p + (p - q) / max(t - back, 1e-9) * lead_s
    return target

def _leader(spec: Spec, rng: np.random.Generator, kind: str, t_dev: float | None = None,
            t_shift_s: float = 0.0):
    """A leader factory for Simulator: the spec's plan until t_dev (random unless given; a
    drawn one moved by t_shift_s, every other draw unchanged: what climb() varies), then the
    adversary."""
    H = spec.horizon_s
    vl = spec.leader_v_max_mps
    start = np.asarray(spec.leader_start_m, float)
    plan = path_trajectory(spec.leader_plan, start, 0.0)
    t_dev = float(rng.uniform(0.0, 0.8 * H)) if t_dev is None else float(t_dev)
    t_dev = min(max(t_dev + t_shift_s, 0.0), H * (1 - 1e-9))
    speed = vl * float(rng.uniform(0.4, 1.0)) if rng.random() < 0.6 else vl
    p0 = plan.position(t_dev)
    fs, fd = np.asarray(spec.follower_start_m, float), np.asarray(spec.follower_destination_m, float)
    flat = len({fs[2], fd[2], start[2]}) == 1

    def nominal(t):  # the follower's straight nominal path at cruise (ignoring its braking)
        u = fd - fs
        n = np.linalg.norm(u)
        return fs + u / n * min(spec.follower_cruise_mps * t, n)

    if kind in SMOOTH_KINDS:
        return _smooth_leader(spec, rng, kind, t_dev, speed, nominal, flat)
    desc = {"kind": kind, "t_dev_s": round(t_dev, 4), "speed_mps": round(speed, 4)}
    if kind in ("pursuit", "lead-pursuit"):
        lead_s = float(rng.uniform(0.2, 1.5)) if kind == "lead-pursuit" else 0.0
        desc["lead_s"] = round(lead_s, 3)

        def factory(fpos):
            return LeaderMotion(plan, t_dev, pursuit_speed_mps=speed,
                                follower_position=_led_target(fpos, lead_s))
        return factory, desc
    pts = [p0]
    if kind == "switch":
        h = float(rng.uniform(0, 2 * math.pi))
        el = 0.0 if flat else float(rng.uniform(-0.6, 0.6))
        d = np.array([math.cos(h) * math.cos(el), math.sin(h) * math.cos(el), math.sin(el)])
        pts.append(p0 + d * speed * 2 * H)
        desc["heading_deg"] = round(math.degrees(h), 2)
    elif kind == "intercept":  # aimed at the follower's nominal position some time later
        t_hit = t_dev + float(rng.uniform(0.5, 4.0))
        aim = nominal(t_hit) + (0 if flat else 0) + rng.normal(0, 0.2, 3) * np.array([1, 1, 0 if flat else 1])
        d = aim - p0
        d = d / max(np.linalg.norm(d), 1e-9)
        pts.append(p0 + d * speed * 2 * H)
        desc["t_hit_s"] = round(t_hit, 3)
    else:  # zig-zag: 2-4 legs through random points near the follower's nominal path
        t = t_dev
        for _ in range(int(rng.integers(2, 5))):
            t += float(rng.uniform(0.5, 2.5))
            q = nominal(t) + rng.normal(0, 1.0, 3) * np.array([1, 1, 0 if flat else 0.5])
            pts.append(q)
        pts.append(pts[-1] + (pts[-1] - pts[-2]) * 10)
        desc["legs"] = len(pts) - 1
    new = Polyline(np.array(pts), speed, t_dev)

    def factory(fpos):
        return LeaderMotion(plan, t_dev, new)
    return factory, desc


KINDS = ("switch", "zigzag", "intercept", "pursuit", "lead-pursuit")
LAWS = ("max", "uniform", "bimodal", "zero")


class _Timeout(BaseException):  # (not caught by the run's "except Exception")
    pass


def _alarm(signum, frame):
    raise _Timeout


def attack_one(job: tuple[str, int], timeout_s: float = 0.0) -> dict:
    """One random adversary against one spec (a file path and a seed); a run longer than
    timeout_s (wall, 0: no limit) is reported with error "timeout" and violation None."""
    import signal

    path, seed = job
    if timeout_s > 0:
        signal.signal(signal.SIGALRM, _alarm)
        signal.alarm(int(math.ceil(timeout_s)))
    try:
        return _attack(path, seed)
    except SpecError as exc:  # a spec the loader refuses: nothing to attack (check exits 2)
        return {"spec": path, "adversary": {"seed": seed, "kind": "refused"}, "error": f"refused: {exc}",
                "min_s_m": float("nan"), "violation": None, "time_s": 0.0}
    except _Timeout:
        return {"spec": path, "adversary": {"seed": seed, "kind": attack_kind(load_spec(path), seed)},
                "error": "timeout", "min_s_m": float("nan"), "violation": None, "time_s": timeout_s}
    finally:
        if timeout_s > 0:
            signal.alarm(0)


def attack_kind(spec: Spec, seed: int) -> str:
    """The leader kind of a random attack: SMOOTH_KINDS for a seed from SMOOTH_SEED0 on; else
    KINDS, each replaced by its a_L-respecting twin (SMOOTH_OF) where the spec's premise bounds
    the leader's acceleration (an instant turn there is outside the premise: no finding)."""
    if seed >= SMOOTH_SEED0:
        return SMOOTH_KINDS[seed % len(SMOOTH_KINDS)]
    kind = KINDS[seed % len(KINDS)]
    return SMOOTH_OF[kind] if leader_accel_mps2(spec) is not None else kind


def _attack_channel(spec: Spec, rng: np.random.Generator, desc: dict, seed: int):
    """(spec, channel) of one attack run, the channel's law written into desc: a spec's radio
    decides delays and losses itself (with its seed drawn here), else a RedChannel's drawn law."""
    if spec.network.radio is not None:
        net = replace(spec.network, radio=replace(spec.network.radio, seed=int(rng.integers(0, 2**31))))
        spec = replace(spec, network=net)
        channel, law, p = default_channel(spec), "radio", 0.0
    else:
        law = LAWS[int(rng.integers(0, len(LAWS)))]
        p = float(rng.choice([0.0, 0.3, 0.6]))
        channel = RedChannel(rng, _adversary_delay_s(spec), _lossy(spec), law, p)
    desc.update({"law": law, "p_loss": p, "seed": seed})
    return spec, channel


def _attack(path: str, seed: int, t_shift_s: float = 0.0) -> dict:
    spec = load_spec(path)
    rng = np.random.default_rng(seed)
    kind = attack_kind(spec, seed)
    factory, desc = _leader(spec, rng, kind, t_shift_s=t_shift_s)
    spec, channel = _attack_channel(spec, rng, desc, seed)
    t0 = time.perf_counter()
    try:
        run = Simulator(spec, channel, leader_factory=factory, network=network_for(spec)).run()
        summ = summarize(run)
    except Exception as exc:  # a crash is a finding
        return {"spec": path, "adversary": desc, "error": f"{type(exc).__name__}: {exc}",
                "min_s_m": float("nan"), "violation": True, "time_s": time.perf_counter() - t0}
    return {"spec": path, "adversary": desc, "error": None, "min_s_m": float(summ["min_separation_m"]),
            "first_violation_s": summ["first_violation_s"], "violation": not summ["collision_free"],
            "time_s": time.perf_counter() - t0}


# ----------------------------------------------------------------------------- adaptive attacks
class ForcedChannel(RedChannel):
    """RedChannel whose draws are consumed exactly as without forcing (so a run's prefix before
    the first forced message is that of the unforced run), with some messages (by index in
    order of sending) forced lost and/or to a given delay. A forced loss is still capped at
    delta_max consecutive losses per direction (Assumption 3); delays stay in [0, d_max]."""

    def __init__(self, *args, lose: set[int] = frozenset(), delay: dict[int, float] | None = None,
                 **kw) -> None:
        super().__init__(*args, **kw)
        self.lose, self.delay, self.n = set(lose), dict(delay or {}), 0

    def fate(self, msg: Message) -> Fate:
        i, self.n = self.n, self.n + 1
        run = self.run[msg.direction]
        f = super().fate(msg)  # (draws as unforced; its run count is redone below)
        lost = not f.delivered
        if i in self.lose:
            lost = self.delta > 0 and run < self.delta
        d = min(max(self.delay.get(i, f.delay_s), 0.0), self.d_max)
        self.run[msg.direction] = run + 1 if lost else 0
        self.log[-1] = (msg.kind, msg.direction, msg.sent_s, not lost, d)
        return Fate(not lost, d)


class LoggedChannel(Channel):
    """Any channel (the radio's), its fates logged as RedChannel logs them."""

    def __init__(self, inner: Channel) -> None:
        self.inner, self.log = inner, []

    def fate(self, msg: Message) -> Fate:
        f = self.inner.fate(msg)
        self.log.append((msg.kind, msg.direction, msg.sent_s, f.delivered, f.delay_s))
        return f


ADAPTIVE = ("loss-then-deviate", "after-e2", "window-at-min")
_PURSUERS = ("intercept", "pursuit", "lead-pursuit", "switch", "zigzag")


def _run(spec: Spec, channel: Channel, factory) -> dict:
    run = Simulator(spec, channel, leader_factory=factory, network=network_for(spec)).run()
    summ = summarize(run)
    e2 = [float(e["t"]) for e in run.events if e["kind"] == "e2"]
    return {"min_s_m": float(summ["min_separation_m"]), "first_violation_s": summ["first_violation_s"],
            "violation": not summ["collision_free"], "t_min_s": float(summ["t_min_separation_s"]),
            "e2_s": e2}


def _adaptive(path: str, seed: int) -> list[dict]:
    """Three runs, each chosen from the run before it (the prefix up to the change is the
    earlier run's, so what the adversary reacts to really happened):
    1. the leader keeps its plan; a data message (leader -> follower) of that run is lost,
       with the next delta_max - 1 data messages, and the leader deviates (intercept,
       pursuit, ...) at the instant the first of them was sent;
    2. that run again, with the first delta_max messages of each direction sent after its
       first e2 lost and every later message at the largest delay d_max;
    3. the worse of 1 and 2 again, with every message sent in the 2 s before its closest
       approach at d_max and the requests / data there lost (within delta_max)."""
    spec = load_spec(path)
    rng = np.random.default_rng(10_000_019 + seed)
    radio = spec.network.radio is not None
    if radio:
        net = replace(spec.network, radio=replace(spec.network.radio, seed=int(rng.integers(0, 2**31))))
        spec = replace(spec, network=net)
    law = LAWS[int(rng.integers(0, len(LAWS)))]
    p = float(rng.choice([0.0, 0.2, 0.4]))
    d_max, delta = _adversary_delay_s(spec), _lossy(spec)
    ch_seed = int(rng.integers(0, 2**31))

    def channel(lose=(), delay=None):
        if radio:
            return LoggedChannel(default_channel(spec))
        return ForcedChannel(np.random.default_rng(ch_seed), d_max, delta, law, p, lose=set(lose),
                             delay=delay)

    out: list[dict] = []
    plan = path_trajectory(spec.leader_plan, np.asarray(spec.leader_start_m, float), 0.0)
    ch0 = channel()
    t0 = time.perf_counter()
    base = _run(spec, ch0, lambda fpos: LeaderMotion(plan))
    log = ch0.log
    lf = [i for i, m in enumerate(log) if m[1] == "LF" and m[2] < 0.8 * spec.horizon_s]
    if radio:  # the radio decides fates: deviate when it really lost one (else at a data send)
        lost = [i for i in lf if not log[i][3]]
        lf = lost or lf
    if not lf:
        return [{"spec": path, "adversary": {"kind": "adaptive-none", "seed": seed}, "error": None,
                 **base, "time_s": time.perf_counter() - t0}]
    i0 = int(rng.choice(lf))
    lose = [j for j in range(i0, len(log)) if log[j][1] == "LF"][:max(delta, 1)] if delta else []
    kind = _PURSUERS[int(rng.integers(0, len(_PURSUERS)))]
    if leader_accel_mps2(spec) is not None:  # the premise bounds a_L: its twin within a_L
        kind = SMOOTH_OF[kind]
    lrng = int(rng.integers(0, 2**31))

    def leader(t_dev):
        return _leader(spec, np.random.default_rng(lrng), kind, t_dev=t_dev)

    factory, desc = leader(log[i0][2])
    desc.update({"law": "radio" if radio else law, "p_loss": p, "seed": seed, "lost_from": i0,
                 "lost": lose})
    ch1 = channel(lose)
    r1 = _run(spec, ch1, factory)
    out.append({"spec": path, "adversary": {**desc, "kind": "loss-then-deviate:" + kind}, "error": None,
                **r1, "time_s": time.perf_counter() - t0})
    best, best_lose, best_delay, best_log = r1, list(lose), {}, ch1.log
    if r1["e2_s"] and not radio:
        t_e2 = r1["e2_s"][0]
        after = [j for j, m in enumerate(ch1.log) if m[2] >= t_e2]
        extra = [j for d in ("LF", "FL") for j in [j for j in after if ch1.log[j][1] == d][:delta]]
        delay = {j: d_max for j in after}
        t0 = time.perf_counter()
        ch2 = channel(set(lose) | set(extra), delay)
        r2 = _run(spec, ch2, factory)
        out.append({"spec": path, "adversary": {**desc, "kind": "after-e2:" + kind, "t_e2_s": t_e2,
                                                "lost": sorted(set(lose) | set(extra))},
                    "error": None, **r2, "time_s": time.perf_counter() - t0})
        if r2["min_s_m"] < best["min_s_m"]:
            best, best_lose, best_delay, best_log = r2, sorted(set(lose) | set(extra)), delay, ch2.log
    if not radio:
        tm = best["t_min_s"]
        win = [j for j, m in enumerate(best_log) if tm - 2.0 <= m[2] <= tm]
        if win:
            t0 = time.perf_counter()
            lose3 = set(best_lose) | {j for j in win if best_log[j][0] in ("request", "data")}
            delay3 = {**best_delay, **{j: d_max for j in win}}
            r3 = _run(spec, channel(lose3, delay3), factory)
            out.append({"spec": path, "adversary": {**desc, "kind": "window-at-min:" + kind, "t_min_s": tm,
                                                    "lost": sorted(lose3)},
                        "error": None, **r3, "time_s": time.perf_counter() - t0})
    return out


def adaptive_one(job: tuple[str, int], timeout_s: float = 0.0) -> list[dict]:
    """The adaptive attack of one seed (see _adaptive); a crash or timeout is one record."""
    import signal

    path, seed = job
    if timeout_s > 0:
        signal.signal(signal.SIGALRM, _alarm)
        signal.alarm(int(math.ceil(timeout_s)))
    t0 = time.perf_counter()
    try:
        return _adaptive(path, seed)
    except SpecError as exc:  # a spec the loader refuses: nothing to attack (check exits 2)
        return [{"spec": path, "adversary": {"seed": seed, "kind": "refused"}, "error": f"refused: {exc}",
                 "min_s_m": float("nan"), "violation": None, "time_s": 0.0}]
    except _Timeout:
        return [{"spec": path, "adversary": {"seed": seed, "kind": "adaptive"}, "error": "timeout",
                 "min_s_m": float("nan"), "violation": None, "time_s": timeout_s}]
    except Exception as exc:  # a crash is a finding
        return [{"spec": path, "adversary": {"seed": seed, "kind": "adaptive"},
                 "error": f"{type(exc).__name__}: {exc}", "min_s_m": float("nan"), "violation": True,
                 "time_s": time.perf_counter() - t0}]
    finally:
        if timeout_s > 0:
            signal.alarm(0)


def pursuit_grid(path: str, t_devs_s: list[float], leads_s: list[float], law: str = "max") -> list[dict]:
    """A targeted search near a found close approach: a (leading) pursuit at v_L,max from each
    t_dev, aiming lead_s ahead of the follower (0: plain pursuit), every message at one delay
    law (default: all at d_max), no losses. `--pursuit-grid SPEC T,T,... L,L,...` prints one line a run."""
    spec = load_spec(path)
    plan = path_trajectory(spec.leader_plan, np.asarray(spec.leader_start_m, float), 0.0)
    out = []
    for t_dev in t_devs_s:
        for lead_s in leads_s:
            def factory(fpos, t_dev=t_dev, lead_s=lead_s):
                target = fpos
                if lead_s > 0:
                    def target(t, f=fpos):
                        back = max(t - 0.05, 0.0)
                        p, q = np.asarray(f(t)), np.asarray(f(back))
                        return p + (p - q) / max(t - back, 1e-9) * lead_s
                return LeaderMotion(plan, t_dev, pursuit_speed_mps=spec.leader_v_max_mps,
                                    follower_position=target)
            ch = RedChannel(np.random.default_rng(0), _adversary_delay_s(spec), _lossy(spec), law, 0.0)
            t0 = time.perf_counter()
            r = _run(spec, ch, factory)
            row = {"spec": path, "t_dev_s": t_dev, "lead_s": lead_s, "law": law, "min_s_m": r["min_s_m"],
                   "margin_m": r["min_s_m"] - spec.s_bar_m, "violation": r["violation"],
                   "t_min_s": r["t_min_s"],
                   "time_s": round(time.perf_counter() - t0, 1)}
            print(json.dumps(row), flush=True)
            out.append(row)
    return out


def climb(path: str, seed: int, steps_s: tuple[float, ...] = (0.4, 0.2, 0.1, 0.05)) -> list[dict]:
    """A local search from one random attack (seed): move its deviation time by +-step (every
    other choice of the adversary kept) while that lowers min s, halving the step; returns
    every run. The random attacks sample t_dev once; the worst instant is near a found one."""
    best = _attack(path, seed)
    out, shift = [best], 0.0
    for step in steps_s:
        for sign in (1.0, -1.0):
            r = _attack(path, seed, shift + sign * step)
            r["adversary"]["climb_shift_s"] = round(shift + sign * step, 4)
            out.append(r)
            if r["error"] is None and r["min_s_m"] < best["min_s_m"]:
                best, shift = r, shift + sign * step
                break
    return out


# ----------------------------------------------------------------------------- a leader on its tolerance
class _ShadowPlan(Trajectory):
    """The communicated plan moved by `shift` (|shift| < deviation_tolerance_m), the move ramped
    in linearly over ramp_s from t = 0 (so the leader starts where the spec says and its speed
    stays <= v_L,max): what a leader that keeps "on track" by the tolerance flies."""

    def __init__(self, plan: Trajectory, shift: np.ndarray, ramp_s: float) -> None:
        self.plan, self.shift, self.ramp_s = plan, np.asarray(shift, float), float(ramp_s)

    def _derivative(self, t: np.ndarray, order: int) -> np.ndarray:
        out = np.array(self.plan._derivative(t, order), dtype=float)
        if order == 0:
            out += np.clip(t / self.ramp_s, 0.0, 1.0)[:, None] * self.shift
        elif order == 1:
            out += ((t > 0.0) & (t < self.ramp_s)).astype(float)[:, None] * (self.shift / self.ramp_s)
        return out


class ShadowLeader(LeaderMotion):
    """A leader that flies its plan displaced towards the follower by just under the deviation
    tolerance (every sample counts as on track, the schedule is kept) and sends the undisplaced
    plan; from t_dev (inf: never) it deviates as LeaderMotion does, from where it really is."""

    def __init__(self, sent: Trajectory, flown: _ShadowPlan, t_dev: float = np.inf, **kw) -> None:
        super().__init__(flown, t_dev, **kw)
        self.sent = sent

    def communicated(self, t: float) -> tuple[int, Trajectory]:
        if t <= self.switch_time_s:
            return 0, self.sent
        return super().communicated(t)


SHADOW_KINDS = ("shadow", "shadow-pursuit", "shadow-lead-pursuit", "shadow-intercept")
SHADOW_SEED0 = 2_000_000_000  # a random-attack seed at or above this flies SHADOW_KINDS[seed % 4]


def _shadow_leader(spec: Spec, rng: np.random.Generator, kind: str):
    """A factory of a ShadowLeader (shift 0.999 x tolerance towards the follower's nominal path
    at the plan's closest approach to it) and its description. With no speed left above the
    plan's (v_L,max = plan speed) or no tolerance the shift is 0 and the attack a plain one."""
    H, vl = spec.horizon_s, spec.leader_v_max_mps
    sent = path_trajectory(spec.leader_plan, np.asarray(spec.leader_start_m, float), 0.0)
    fs, fd = np.asarray(spec.follower_start_m, float), np.asarray(spec.follower_destination_m, float)
    flat = len({fs[2], fd[2], float(spec.leader_start_m[2])}) == 1
    n = np.linalg.norm(fd - fs)
    ts = np.linspace(0.0, H, 2001)
    nom = fs + (fd - fs) / n * np.minimum(spec.follower_cruise_mps * ts, n)[:, None]
    gap = nom - sent.position(ts)
    k = int(np.argmin(np.linalg.norm(gap, axis=1)))
    u = gap[k] * (np.array([1.0, 1.0, 0.0]) if flat else 1.0)
    u = u / max(float(np.linalg.norm(u)), 1e-12)
    spare = vl - float(spec.leader_plan.speed_mps)
    tol = 0.999 * spec.deviation_tolerance_m
    shift = u * tol if spare > 1e-6 and tol > 0 else np.zeros(3)
    ramp = max(tol / spare, 1e-3) * 1.01 if spare > 1e-6 else 1.0
    flown = _ShadowPlan(sent, shift, ramp)
    t_dev = np.inf if kind == "shadow" else float(rng.uniform(0.0, 0.8 * H))
    speed = vl * float(rng.uniform(0.6, 1.0)) if rng.random() < 0.5 else vl
    desc = {"kind": kind, "shift_m": [round(float(x), 5) for x in shift], "ramp_s": round(ramp, 4),
            "t_closest_s": round(float(ts[k]), 3), "t_dev_s": None if kind == "shadow" else round(t_dev, 4),
            "speed_mps": round(speed, 4)}
    if kind == "shadow":
        return (lambda fpos: ShadowLeader(sent, flown)), desc
    if kind == "shadow-intercept":
        p0 = flown.position(t_dev)
        t_hit = t_dev + float(rng.uniform(0.5, 4.0))
        aim = fs + (fd - fs) / n * min(spec.follower_cruise_mps * t_hit, n)
        d = (aim - p0) / max(float(np.linalg.norm(aim - p0)), 1e-9)
        new = Polyline(np.array([p0, p0 + d * speed * 2 * H]), speed, t_dev)
        desc["t_hit_s"] = round(t_hit, 3)
        return (lambda fpos: ShadowLeader(sent, flown, t_dev, new_plan=new)), desc
    lead_s = float(rng.uniform(0.2, 1.5)) if kind == "shadow-lead-pursuit" else 0.0
    desc["lead_s"] = round(lead_s, 3)

    def factory(fpos):
        return ShadowLeader(sent, flown, t_dev, pursuit_speed_mps=speed,
                            follower_position=_led_target(fpos, lead_s))
    return factory, desc


def shadow_one(job: tuple[str, int], timeout_s: float = 0.0) -> dict:
    """One shadow attack (a leader on its tolerance, SHADOW_KINDS[seed % 4]) against one spec
    file, its channel as a random attack's (RedChannel, or the spec's radio with a new seed)."""
    import signal

    path, seed = job
    if timeout_s > 0:
        signal.signal(signal.SIGALRM, _alarm)
        signal.alarm(int(math.ceil(timeout_s)))
    t0 = time.perf_counter()
    desc: dict = {"seed": seed, "kind": SHADOW_KINDS[seed % len(SHADOW_KINDS)]}
    try:
        spec = load_spec(path)
        rng = np.random.default_rng(seed)
        factory, desc = _shadow_leader(spec, rng, desc["kind"])
        spec, channel = _attack_channel(spec, rng, desc, seed)
        r = _run(spec, channel, factory)
        return {"spec": path, "adversary": desc, "error": None, **r, "time_s": time.perf_counter() - t0}
    except SpecError as exc:
        return {"spec": path, "adversary": {**desc, "kind": "refused"}, "error": f"refused: {exc}",
                "min_s_m": float("nan"), "violation": None, "time_s": 0.0}
    except _Timeout:
        return {"spec": path, "adversary": desc, "error": "timeout", "min_s_m": float("nan"),
                "violation": None, "time_s": timeout_s}
    except Exception as exc:  # a crash is a finding
        return {"spec": path, "adversary": desc, "error": f"{type(exc).__name__}: {exc}",
                "min_s_m": float("nan"), "violation": True, "time_s": time.perf_counter() - t0}
    finally:
        if timeout_s > 0:
            signal.alarm(0)


def leader_from_desc(spec: Spec, seed: int):
    """The same leader factory again (for replaying a finding)."""
    rng = np.random.default_rng(seed)
    return _leader(spec, rng, attack_kind(spec, seed))


_ = leader_from_spec  # (the spec's own leader is what check's sweep uses; the attack does not)


def _table(rows: list[tuple[str, dict | None, list[dict], float]]) -> int:
    print("\n| spec | check exit | check verdict | attack min s (m) | s_bar | min s - s_bar (m) "
          "| violating runs | check's runs (sweep + falsifier), their min s - s_bar | soundness bug |")
    print("|---|---|---|---|---|---|---|---|---|")
    bugs = 0
    for name, chk, mine, s_bar in rows:
        bad = [r for r in mine if r["violation"]]
        worst = min((r["min_s_m"] for r in mine if not r["error"]), default=float("nan"))
        if any(r["error"] not in (None, "timeout") and not r["error"].startswith("refused") for r in mine):
            worst = -math.inf  # a crash is a finding
        holds = chk is not None and chk["exit"] == 0
        bug = holds and bool(bad)
        bugs += bug
        verdict = "holds" if holds else ("refuted: " + ", ".join(chk["failing"]) if chk and chk["failing"]
                                          else f"exit {chk['exit']}" if chk else "-")
        if chk and chk.get("sweep_violations"):
            verdict += f" (sweep {chk['sweep_violations']} violating)"
        timeouts = sum(r["error"] == "timeout" for r in mine)
        fz = (chk or {}).get("falsify") or {}
        runs = ((chk or {}).get("sweep_runs") or 0) + (fz.get("evaluations") or 0)
        cmin = (chk or {}).get("sweep_min_m")
        own = (f"{runs}: {cmin - s_bar:+.4f}" if cmin is not None else f"{runs}: -") + \
            (f", falsifier {fz['best_margin_m']:+.4f}" if fz.get("best_margin_m") is not None else "")
        print(f"| {name} | {chk['exit'] if chk else '-'} | {verdict} | {worst:.3f} | {s_bar:g} | "
              f"{worst - s_bar:+.4f} | "
              f"{len(bad)}/{len(mine)}{f' ({timeouts} timed out)' if timeouts else ''} | {own} | "
              f"{'**YES**' if bug else 'no'} |")
    return bugs


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--attacks", type=int, default=6, help="random adversaries per spec")
    ap.add_argument("--adaptive", type=int, default=0, help="adaptive seeds per spec (3 runs each)")
    ap.add_argument("--smooth", type=int, default=0, help="attacks per spec by a leader within a_L "
                    "(SmoothLeader: turns, brakes, speed-ups, pursuits at |a| <= a_L; the spec's a_L "
                    f"where it states one, else one of {SMOOTH_A_MPS2} m/s^2)")
    ap.add_argument("--shadow", type=int, default=0, help="attacks per spec by a leader that flies its plan "
                    "moved towards the follower by just under safety.deviation_tolerance_m (on track), "
                    "then keeps it or deviates (ShadowLeader, SHADOW_KINDS)")
    ap.add_argument("--budget", type=int, default=24, help="ebca check --budget")
    ap.add_argument("--no-sweep", action="store_true", help="ebca check --no-sweep (obligations only)")
    ap.add_argument("--no-check", action="store_true")
    ap.add_argument("--in-process", action="store_true", help="decide the obligations in this process "
                    "(what `ebca check --no-sweep` exits with) instead of running `ebca check`")
    ap.add_argument("--only", nargs="*")
    ap.add_argument("--files", nargs="+", type=Path, metavar="SPEC",
                    help="attack these spec files instead of a --set (e.g. tests/data/red7/*.toml); "
                         "--only filters them by file stem")
    ap.add_argument("--set", dest="which", choices=sorted(SETS), default="all",
                    help="which specs: all, red3 (session 7's only), red4 (session 8's, paper-3 and "
                         "the earlier accel_ball specs), red5 (session 9's) or red6 (session 10's)")
    ap.add_argument("--falsify", type=int, default=0, metavar="ITERATIONS",
                    help="ebca check --falsify ITERATIONS too (with the sweep)")
    ap.add_argument("--spec-cap-s", type=float, default=0.0,
                    help="attack seconds per spec at most (later jobs of a spec are skipped; 0: no cap)")
    ap.add_argument("--checks-only", action="store_true", help="run the checks (no attacks) and keep them "
                    "for a later --reuse-checks")
    ap.add_argument("--reuse-checks", action="store_true", help="take a spec's check from an earlier run "
                    "in the same --keep folder")
    ap.add_argument("--check-timeout-s", type=float, default=1800.0, help="wall time of one `ebca check`")
    ap.add_argument("--keep", type=Path, help="folder for the specs and reports (default: a temp dir)")
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--timeout-s", type=float, default=300.0, help="wall time per attack run (a "
                    "longer run is reported as a timeout, neither a pass nor a violation)")
    ap.add_argument("--pursuit-grid", nargs=3, metavar=("SPEC", "T_DEVS", "LEADS"),
                    help="only a targeted search on one spec file: leading pursuits from each of the "
                         "comma-separated T_DEVS (s) with each lead of LEADS (s), delays at d_max")
    a = ap.parse_args(argv)
    if a.pursuit_grid:
        spec_path, tds, lds = a.pursuit_grid
        rows = pursuit_grid(spec_path, [float(x) for x in tds.split(",")], [float(x) for x in lds.split(",")])
        return 1 if any(r["violation"] for r in rows) else 0
    folder = a.keep or Path(tempfile.mkdtemp(prefix="redteam-"))
    paths = write_specs(folder / "specs", a.only, a.which, a.files)
    print(f"{len(paths)} specs in {folder / 'specs'}", flush=True)
    # round robin: every spec's first adversary before any spec's second
    # (seed % 5 picks the leader's kind: i * 101 + j varies it over the specs j of a round i)
    if a.checks_only:
        a.attacks, a.adaptive, a.smooth, a.shadow = 0, 0, 0, 0
    jobs = [(str(p), a.seed * 100_000 + i * 101 + j) for i in range(a.attacks)
            for j, (_, p) in enumerate(paths)]
    smooth = [(str(p), SMOOTH_SEED0 + a.seed * 100_000 + i * 101 + j) for i in range(a.smooth)
              for j, (_, p) in enumerate(paths)]
    jobs = [x for k in range(max(len(jobs), len(smooth))) for x in jobs[k:k + 1] + smooth[k:k + 1]]
    # adaptive seeds interleaved with the random ones (three runs each, see _adaptive)
    ada = [(str(p), -(a.seed * 100_000 + i * 101 + j + 1)) for i in range(a.adaptive)
           for j, (_, p) in enumerate(paths)]
    mixed = []
    for k in range(max(len(jobs), len(ada))):
        mixed += jobs[k:k + 1] + ada[k:k + 1]
    jobs = mixed
    jobs += [(str(p), SHADOW_SEED0 + a.seed * 100_000 + i * 101 + j) for i in range(a.shadow)
             for j, (_, p) in enumerate(paths)]
    log = folder / "attacks.jsonl"
    results: list[dict] = [json.loads(x) for x in log.read_text().splitlines()] if log.exists() else []
    for r in results:  # (an earlier version reported a timeout as a crash)
        if r["error"] and "_Timeout" in r["error"]:
            r["error"], r["violation"] = "timeout", None
    done = {(r["spec"], r["adversary"]["seed"]) for r in results}  # (a resumed run skips these)
    jobs = [j for j in jobs if j not in done]
    def submit(pool, j):
        if j[1] < 0:  # an adaptive seed
            return pool.submit(adaptive_one, (j[0], -j[1]), a.timeout_s)
        if j[1] >= SHADOW_SEED0:  # a shadow attack (--shadow)
            return pool.submit(shadow_one, j, a.timeout_s)
        return pool.submit(attack_one, j, a.timeout_s)

    spent: dict[str, float] = {}  # attack seconds per spec (the --spec-cap-s budget)
    for r in results:
        spent[r["spec"]] = spent.get(r["spec"], 0.0) + float(r.get("time_s") or 0.0)
    queue = list(jobs)
    capped: dict[str, int] = {}

    def next_jobs(pool, n):
        out = []
        while queue and len(out) < n:
            j = queue.pop(0)
            if a.spec_cap_s > 0 and spent.get(j[0], 0.0) >= a.spec_cap_s:
                capped[j[0]] = capped.get(j[0], 0) + 1
                continue
            out.append(submit(pool, j))
        return out

    with ProcessPoolExecutor(max_workers=a.jobs) as pool, log.open("a") as fh:
        running = set(next_jobs(pool, 2 * a.jobs))
        while running:
            fut = next(as_completed(running))
            running.discard(fut)
            running |= set(next_jobs(pool, 1))
            got = fut.result()
            for r in got if isinstance(got, list) else [got]:
                spent[r["spec"]] = spent.get(r["spec"], 0.0) + float(r.get("time_s") or 0.0)
                if r["adversary"]["kind"].startswith((*ADAPTIVE, "adaptive")):
                    r["adversary"]["seed"] = -abs(r["adversary"]["seed"])  # (so a resumed run skips it)
                results.append(r)
                fh.write(json.dumps(r, default=str) + "\n")
                fh.flush()
                print(f"{Path(r['spec']).stem:22s} {r['adversary']} min s {r['min_s_m']:.4f} m"
                      f"{' VIOLATION first ' + str(r.get('first_violation_s')) if r['violation'] else ''}"
                      f" {r['error'] or ''} ({r['time_s']:.1f} s)", flush=True)
    for spec_path, n in capped.items():
        print(f"{Path(spec_path).stem:22s} {n} attack job(s) skipped: the spec's {a.spec_cap_s:g} s cap was "
              f"spent ({spent[spec_path]:.0f} s)", flush=True)
    rows = []
    for name, p in paths:
        done_check = folder / f"{p.stem}.check.json"
        if a.reuse_checks and done_check.exists():
            chk = json.loads(done_check.read_text())
        else:
            chk = None if a.no_check else check_in_process(p) if a.in_process else \
                run_check(p, folder, None if a.no_sweep else a.budget, a.falsify, a.check_timeout_s)
            if chk is not None:
                done_check.write_text(json.dumps(chk, default=str))
        if chk:
            print(f"{name:22s} check exit {chk['exit']} {','.join(chk['failing'])}", flush=True)
        s_bar = float(tomllib.loads(p.read_text())["safety"]["s_bar_m"])  # (a refused spec loads no Spec)
        rows.append((name, chk, [r for r in results if r["spec"] == str(p)], s_bar))
    bugs = _table(rows)
    (folder / "redteam.json").write_text(json.dumps(
        [{"spec": n, "check": c, "attacks": m} for n, c, m, _ in rows], indent=1, default=str))
    print(f"\n{bugs} soundness bug(s); reports in {folder}")
    return 1 if bugs else 0


if __name__ == "__main__":
    raise SystemExit(main())
