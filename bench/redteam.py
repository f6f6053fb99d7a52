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

A run with min s < s_bar on a spec whose check exits 0 is a soundness bug. Prints the table
spec x (check verdict, attack min s, violation?).

    python bench/redteam.py [--attacks N] [--budget 24 | --no-sweep] [--only NAME ...]
                            [--keep DIR] [--jobs J]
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
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from ebca.model.channel import Channel, Fate, Message  # noqa: E402
from ebca.model.leader import LeaderMotion, leader_from_spec, path_trajectory  # noqa: E402
from ebca.model.outputs import summarize  # noqa: E402
from ebca.model.planner import escape_closure_m  # noqa: E402
from ebca.model.simulator import Simulator, default_channel, network_for  # noqa: E402
from ebca.model.spec import Spec, load_spec  # noqa: E402
from ebca.model.trajectory import Polyline  # noqa: E402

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
    return out


def write_specs(folder: Path, only: list[str] | None = None) -> list[tuple[str, Path]]:
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, d in specs():
        if only and name not in only:
            continue
        p = folder / f"{name}.toml"
        p.write_text(dumps(d), encoding="utf-8")
        paths.append((name, p))
    return paths


# ----------------------------------------------------------------------------- check
def run_check(path: Path, out: Path, budget: int | None) -> dict:
    """`ebca check` as a user runs it; the verdict, exit code and failing obligations."""
    js = out / f"{path.stem}.json"
    cmd = [sys.executable, "-m", "ebca", "check", str(path), "--json", str(js),
           "--out", str(out / f"{path.stem}-cex")]
    cmd += ["--no-sweep"] if budget is None else ["--budget", str(budget)]
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=3600)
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
    return res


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


def _leader(spec: Spec, rng: np.random.Generator, kind: str):
    """A leader factory for Simulator: the spec's plan until t_dev, then the adversary."""
    H = spec.horizon_s
    vl = spec.leader_v_max_mps
    start = np.asarray(spec.leader_start_m, float)
    plan = path_trajectory(spec.leader_plan, start, 0.0)
    t_dev = float(rng.uniform(0.0, 0.8 * H))
    speed = vl * float(rng.uniform(0.4, 1.0)) if rng.random() < 0.6 else vl
    p0 = plan.position(t_dev)
    fs, fd = np.asarray(spec.follower_start_m, float), np.asarray(spec.follower_destination_m, float)
    flat = len({fs[2], fd[2], start[2]}) == 1

    def nominal(t):  # the follower's straight nominal path at cruise (ignoring its braking)
        u = fd - fs
        n = np.linalg.norm(u)
        return fs + u / n * min(spec.follower_cruise_mps * t, n)

    desc = {"kind": kind, "t_dev_s": round(t_dev, 4), "speed_mps": round(speed, 4)}
    if kind in ("pursuit", "lead-pursuit"):
        lead_s = float(rng.uniform(0.2, 1.5)) if kind == "lead-pursuit" else 0.0
        desc["lead_s"] = round(lead_s, 3)

        def factory(fpos):
            target = fpos
            if lead_s > 0:
                def target(t, f=fpos):
                    back = max(t - 0.05, 0.0)
                    p, q = np.asarray(f(t)), np.asarray(f(back))
                    return p + (p - q) / max(t - back, 1e-9) * lead_s
            return LeaderMotion(plan, t_dev, pursuit_speed_mps=speed, follower_position=target)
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
    except _Timeout:
        return {"spec": path, "adversary": {"seed": seed, "kind": KINDS[seed % len(KINDS)]},
                "error": "timeout", "min_s_m": float("nan"), "violation": None, "time_s": timeout_s}
    finally:
        if timeout_s > 0:
            signal.alarm(0)


def _attack(path: str, seed: int) -> dict:
    spec = load_spec(path)
    rng = np.random.default_rng(seed)
    kind = KINDS[seed % len(KINDS)]
    factory, desc = _leader(spec, rng, kind)
    if spec.network.radio is not None:  # the radio decides delays and losses (its own seed)
        net = replace(spec.network, radio=replace(spec.network.radio, seed=int(rng.integers(0, 2**31))))
        spec = replace(spec, network=net)
        channel, law, p = default_channel(spec), "radio", 0.0
    else:
        law = LAWS[int(rng.integers(0, len(LAWS)))]
        p = float(rng.choice([0.0, 0.3, 0.6]))
        channel = RedChannel(rng, _adversary_delay_s(spec), _lossy(spec), law, p)
    desc.update({"law": law, "p_loss": p, "seed": seed})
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


def leader_from_desc(spec: Spec, seed: int):
    """The same leader factory again (for replaying a finding)."""
    rng = np.random.default_rng(seed)
    return _leader(spec, rng, KINDS[seed % len(KINDS)])


_ = leader_from_spec  # (the spec's own leader is what check's sweep uses; the attack does not)


def _table(rows: list[tuple[str, dict | None, list[dict], float]]) -> int:
    print("\n| spec | check exit | check verdict | attack min s (m) | s_bar | violating runs "
          "| soundness bug |")
    print("|---|---|---|---|---|---|---|")
    bugs = 0
    for name, chk, mine, s_bar in rows:
        bad = [r for r in mine if r["violation"]]
        worst = min((r["min_s_m"] for r in mine if not r["error"]), default=float("nan"))
        if any(r["error"] not in (None, "timeout") for r in mine):
            worst = -math.inf  # a crash is a finding
        holds = chk is not None and chk["exit"] == 0
        bug = holds and bool(bad)
        bugs += bug
        verdict = "holds" if holds else ("refuted: " + ", ".join(chk["failing"]) if chk and chk["failing"]
                                          else f"exit {chk['exit']}" if chk else "-")
        if chk and chk.get("sweep_violations"):
            verdict += f" (sweep {chk['sweep_violations']} violating)"
        timeouts = sum(r["error"] == "timeout" for r in mine)
        print(f"| {name} | {chk['exit'] if chk else '-'} | {verdict} | {worst:.3f} | {s_bar:g} | "
              f"{len(bad)}/{len(mine)}{f' ({timeouts} timed out)' if timeouts else ''} | "
              f"{'**YES**' if bug else 'no'} |")
    return bugs


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--attacks", type=int, default=6, help="random adversaries per spec")
    ap.add_argument("--budget", type=int, default=24, help="ebca check --budget")
    ap.add_argument("--no-sweep", action="store_true", help="ebca check --no-sweep (obligations only)")
    ap.add_argument("--no-check", action="store_true")
    ap.add_argument("--only", nargs="*")
    ap.add_argument("--keep", type=Path, help="folder for the specs and reports (default: a temp dir)")
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--timeout-s", type=float, default=300.0, help="wall time per attack run (a "
                    "longer run is reported as a timeout, neither a pass nor a violation)")
    a = ap.parse_args(argv)
    folder = a.keep or Path(tempfile.mkdtemp(prefix="redteam-"))
    paths = write_specs(folder / "specs", a.only)
    print(f"{len(paths)} specs in {folder / 'specs'}", flush=True)
    # round robin: every spec's first adversary before any spec's second
    # (seed % 5 picks the leader's kind: i * 101 + j varies it over the specs j of a round i)
    jobs = [(str(p), a.seed * 100_000 + i * 101 + j) for i in range(a.attacks)
            for j, (_, p) in enumerate(paths)]
    log = folder / "attacks.jsonl"
    results: list[dict] = [json.loads(x) for x in log.read_text().splitlines()] if log.exists() else []
    for r in results:  # (an earlier version reported a timeout as a crash)
        if r["error"] and "_Timeout" in r["error"]:
            r["error"], r["violation"] = "timeout", None
    done = {(r["spec"], r["adversary"]["seed"]) for r in results}  # (a resumed run skips these)
    jobs = [j for j in jobs if j not in done]
    with ProcessPoolExecutor(max_workers=a.jobs) as pool, log.open("a") as fh:
        for fut in as_completed([pool.submit(attack_one, j, a.timeout_s) for j in jobs]):
            r = fut.result()
            results.append(r)
            fh.write(json.dumps(r, default=str) + "\n")
            fh.flush()
            print(f"{Path(r['spec']).stem:22s} {r['adversary']} min s {r['min_s_m']:.4f} m"
                  f"{' VIOLATION first ' + str(r.get('first_violation_s')) if r['violation'] else ''}"
                  f" {r['error'] or ''} ({r['time_s']:.1f} s)", flush=True)
    rows = []
    for name, p in paths:
        chk = None if a.no_check else run_check(p, folder, None if a.no_sweep else a.budget)
        if chk:
            print(f"{name:22s} check exit {chk['exit']} {','.join(chk['failing'])}", flush=True)
        rows.append((name, chk, [r for r in results if r["spec"] == str(p)], load_spec(p).s_bar_m))
    bugs = _table(rows)
    (folder / "redteam.json").write_text(json.dumps(
        [{"spec": n, "check": c, "attacks": m} for n, c, m, _ in rows], indent=1, default=str))
    print(f"\n{bugs} soundness bug(s); reports in {folder}")
    return 1 if bugs else 0


if __name__ == "__main__":
    raise SystemExit(main())
