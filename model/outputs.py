"""Results of a run: trace, events, summary; written atomically (ENU, m, s).

The separation s(t) = |p_F(t) - p_L(t)| is evaluated on a 1 ms grid; its minimum is
refined with a bounded scalar search and the first violation of eqn (1) with a
root finder to 1e-12 s, so reported times do not depend on the trace sampling.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import brentq, minimize_scalar

from .simulator import SimulationRun
from .trajectory import Trajectory

__all__ = ["Summary", "summarize", "trace_rows", "write_outputs", "to_jsonable", "atomic_write"]

TRACE_DT_S = 0.01
CHECK_DT_S = 1e-3
ON_PATH_TOL_M = 0.05
DESTINATION_TOL_M = 0.1


@dataclass(frozen=True)
class Summary:
    data: dict[str, Any]

    def __getitem__(self, key: str) -> Any:
        return self.data[key]


def _separation(run: SimulationRun, ts: np.ndarray) -> np.ndarray:
    return np.linalg.norm(run.follower_actual.position(ts) - run.leader.positions(ts), axis=1)


def _mode_at(history: list[tuple[float, str]], ts: np.ndarray) -> list[str]:
    starts = np.array([h[0] for h in history])
    idx = np.searchsorted(starts, ts, side="right") - 1
    return [history[max(i, 0)][1] for i in idx]


def _set_excess_m(run: SimulationRun, ts: np.ndarray) -> float:
    """How far the true leader ever was outside the prediction set in force (0 if never)."""
    hist = run.world.follower.pset_history
    starts = np.array([h[0] for h in hist])
    idx = np.searchsorted(starts, ts, side="right") - 1
    lead = run.leader.positions(ts)
    worst = 0.0
    for i in np.unique(idx[idx >= 0]):
        mask = idx == i
        worst = max(worst, float(np.max(hist[i][1].distance(lead[mask], ts[mask]))))
    return worst


def summarize(run: SimulationRun) -> Summary:
    spec = run.spec
    H = spec.horizon_s
    ts = np.linspace(0.0, H, int(round(H / CHECK_DT_S)) + 1)
    s = _separation(run, ts)
    i = int(np.argmin(s))
    lo, hi = ts[max(i - 1, 0)], ts[min(i + 1, len(ts) - 1)]
    t_min, s_min = float(ts[i]), float(s[i])
    if hi > lo:
        res = minimize_scalar(lambda x: float(_separation(run, np.array([x]))[0]), bounds=(lo, hi),
                              method="bounded", options={"xatol": 1e-10})
        if res.fun < s_min:
            t_min, s_min = float(res.x), float(res.fun)
    below = np.nonzero(s < spec.s_bar_m)[0]
    first_violation = None
    if below.size:
        j = int(below[0])
        if j == 0:
            first_violation = 0.0
        else:
            f = lambda x: float(_separation(run, np.array([x]))[0]) - spec.s_bar_m  # noqa: E731
            first_violation = float(brentq(f, ts[j - 1], ts[j], xtol=1e-12))
    follower = run.follower_actual
    nominal = run.world.follower.nominal
    pos = follower.position(ts)
    dev = np.linalg.norm(pos - nominal.position(ts), axis=1)
    off = np.nonzero(dev > ON_PATH_TOL_M)[0]
    returned = None if off.size and off[-1] == len(ts) - 1 else (float(ts[off[-1] + 1]) if off.size else 0.0)
    dest = np.asarray(spec.follower_destination_m)
    at_dest = np.linalg.norm(pos - dest, axis=1) <= DESTINATION_TOL_M
    arrival = None
    if at_dest[-1]:
        away = np.nonzero(~at_dest)[0]
        arrival = float(ts[away[-1] + 1]) if away.size else 0.0
    speed = np.linalg.norm(follower.velocity(ts), axis=1)
    accel = np.linalg.norm(follower.acceleration(ts), axis=1)
    counts: dict[str, int] = {}
    for ev in run.events:
        counts[ev["kind"]] = counts.get(ev["kind"], 0) + 1
    w = run.world
    outside = _set_excess_m(run, ts)
    data = {
        "scenario": spec.name,
        "method": spec.method,
        "horizon_s": H,
        "s_bar_m": spec.s_bar_m,
        "e_bar_m": spec.e_bar_m,
        "min_separation_m": s_min,
        "t_min_separation_s": t_min,
        "first_violation_s": first_violation,
        "collision_free": first_violation is None,
        "messages_sent": int(sum(w.messages_sent.values())),
        "messages_by_kind": dict(sorted(w.messages_sent.items())),
        "messages_lost": counts.get("loss", 0),
        "max_consecutive_losses": w.max_loss_run,
        "delta_max": spec.network.delta_max,
        "tau_max_s": spec.network.tau_max_s,
        "max_delay_s": max((d for ok, d in w.fates if ok), default=0.0),
        "deliveries_later_than_tau_max": w.late_deliveries,
        "events_without_data": sum(1 for ev in run.events if ev["kind"] == "e0"
                                   and ev.get("data_available") is False),
        # > 0: the true leader left the prediction set (the safety argument's premise broke)
        "leader_outside_set_m": outside,
        "reached_destination": arrival is not None,
        "arrival_time_s": arrival,
        "returned_to_path_s": returned,
        "event_counts": {k: counts.get(k, 0) for k in ("e0", "e1", "e2")},
        "e1_times_s": [ev["t"] for ev in run.events if ev["kind"] == "e1"],
        "e2_times_s": [ev["t"] for ev in run.events if ev["kind"] == "e2"],
        "follower_max_speed_mps": float(speed.max()),
        "follower_max_accel_mps2": float(accel.max()),
        "follower_speed_bound_mps": spec.follower_v_max_mps,
        "follower_accel_bound_mps2": spec.follower_a_max_mps2,
        "final_follower_mode": run.mode_history[-1][1],
    }
    from .vehicle import quadrotor_summary

    data.update(quadrotor_summary(run))  # rotor speeds, tilt, tracking error (quadrotor only)
    return Summary(data)


def trace_rows(run: SimulationRun) -> tuple[list[str], list[list[Any]]]:
    spec = run.spec
    grid = np.linspace(0.0, spec.horizon_s, int(round(spec.horizon_s / TRACE_DT_S)) + 1)
    ev_t = np.array([ev["t"] for ev in run.events if 0.0 <= ev["t"] <= spec.horizon_s])
    ts = np.unique(np.concatenate([grid, ev_t]))
    lead = run.leader.positions(ts)
    fol = run.follower_actual.position(ts)
    sep = np.linalg.norm(fol - lead, axis=1)
    modes = _mode_at(run.mode_history, ts)
    header = ["t", "leader_x", "leader_y", "leader_z", "follower_x", "follower_y", "follower_z",
              "follower_mode", "separation_m"]
    rows = [[f"{t:.9f}", *(f"{x:.6f}" for x in lead[k]), *(f"{x:.6f}" for x in fol[k]), modes[k],
             f"{sep[k]:.6f}"] for k, t in enumerate(ts)]
    from .vehicle import quadrotor_trace_columns

    q_head, q_rows = quadrotor_trace_columns(run, ts)  # attitude and rotor speeds (quadrotor only)
    if q_head:
        header += q_head
        rows = [r + q for r, q in zip(rows, q_rows, strict=True)]
    return header, rows


def to_jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return [to_jsonable(v) for v in obj.tolist()]
    if isinstance(obj, np.generic):
        return to_jsonable(obj.item())
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Trajectory):
        return type(obj).__name__
    return obj


def events_json(run: SimulationRun) -> list[dict[str, Any]]:
    return [to_jsonable(ev) for ev in run.events]


def atomic_write(path: Path, text: str) -> None:
    """Write via a temporary file and rename, so no half-written file is ever seen."""
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def write_outputs(run: SimulationRun, out_dir: Path, *, plots: bool = True) -> Summary:
    out_dir.mkdir(parents=True, exist_ok=True)
    summary = summarize(run)
    header, rows = trace_rows(run)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(rows)
    atomic_write(out_dir / "trace.csv", buf.getvalue())
    atomic_write(out_dir / "events.json", json.dumps(events_json(run), indent=1) + "\n")
    atomic_write(out_dir / "summary.json", json.dumps(to_jsonable(summary.data), indent=2) + "\n")
    if plots:
        from .plots import write_plots  # matplotlib only when plots are asked for

        write_plots(run, summary, out_dir)
    return summary
