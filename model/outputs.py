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

from .simulator import SimulationRun
from .trajectory import Trajectory

__all__ = ["Summary", "summarize", "path_judgement", "trace_rows", "write_outputs", "to_jsonable",
           "atomic_write", "OWNED_FILES", "clear_owned_files"]

# Every file a run writes into its --out folder. A reused folder is cleared of exactly
# these before a run, so no file of an earlier run (a channel.png of another scenario,
# PNGs beside the CSV of a --no-plots run) sits beside the new results; other files stay.
OWNED_FILES = ("trace.csv", "events.json", "summary.json", "paths.png", "events.png", "separation.png",
               "channel.png", "rotors.png", "path3d.png",  # (quadrotor followers)
               "bridge.json", "setpoints.csv")  # (ebca stream)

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


def _finite_or_none(v: float) -> float | None:
    return v if math.isfinite(v) else None


def _estimator_summary(run: SimulationRun) -> dict[str, Any] | None:
    """With the estimator on: the tau_max(t), delta_max(t) actually used and their coverage
    in this run (deliveries no later than the tau_max in force when sent; loss runs no
    longer than the delta_max in force when they began)."""
    est = [e for e in run.events if e["kind"] == "estimate"]
    if run.world.estimator is None or not est:
        return None
    taus = [e["tau_max_s"] for e in est]
    deltas = [e["delta_max"] for e in est]
    fin_d = [d for d in deltas if math.isfinite(d)]
    lost = {e["seq"] for e in run.events if e["kind"] == "loss"}
    delta_now, runs, covered = deltas[0], 0, 0
    run_len: dict[str, int] = {}
    bound_at: dict[str, float] = {}
    by_dir: dict[str, list[int]] = {}  # direction -> [complete runs, covered]
    for e in run.events:
        if e["kind"] == "estimate":
            delta_now = e["delta_max"]
        elif e["kind"] == "send":
            k = e["direction"]
            if e["seq"] in lost:
                if run_len.get(k, 0) == 0:
                    bound_at[k] = delta_now
                run_len[k] = run_len.get(k, 0) + 1
            elif run_len.get(k, 0):
                runs += 1
                ok = int(run_len[k] <= bound_at[k])
                covered += ok
                tally = by_dir.setdefault(k, [0, 0])
                tally[0] += 1
                tally[1] += ok
                run_len[k] = 0
    delivered = sum(1 for ok, _ in run.world.fates if ok)
    return {
        "tau_max_s_start": taus[0], "tau_max_s_min": min(taus), "tau_max_s_max": max(taus),
        "tau_max_s_final": taus[-1],
        "tau_max_infinite_estimates": sum(1 for e in est
                                          if not math.isfinite(e.get("tau_max_estimated_s", 0.0))),
        "delta_max_start": _finite_or_none(deltas[0]), "delta_max_min": min(fin_d) if fin_d else None,
        "delta_max_max": max(fin_d) if fin_d else None, "delta_max_final": _finite_or_none(deltas[-1]),
        # null above is "no finite bound" (an outage predicted), said here, not "not known"
        "delta_max_final_infinite": not math.isfinite(deltas[-1]),
        "delta_max_infinite_estimates": len(deltas) - len(fin_d),
        "tau_coverage": (1.0 - run.world.late_deliveries / delivered) if delivered else None,
        "loss_runs": runs, "delta_coverage": covered / runs if runs else None,
        # per direction (LF: the data the estimator learns from, its e0 misses; FL: requests, acks,
        # checks, which it never sees): runs and coverage
        "delta_coverage_by_direction": {k: {"loss_runs": n, "delta_coverage": c / n}
                                        for k, (n, c) in sorted(by_dir.items())},
        "estimates": len(est),
        # measurements the estimator rejected (not deliveries, not delay samples), by reason
        "rejected_by": dict(run.world.estimator.rejected_by),
    }


def separation_verdict(run: SimulationRun) -> tuple[float, float, float | None, np.ndarray, np.ndarray]:
    """(min separation, its time, the first violation of eqn (1) or None, the 1 ms grid, s on it):
    the part of `summarize` a sweep's verdict needs (proofs/exhaustive.py calls only this)."""
    from scipy.optimize import brentq, minimize_scalar  # here: ~0.4 s off the CLI's simulate import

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
    return s_min, t_min, first_violation, ts, s


def path_judgement(run: SimulationRun, ts: np.ndarray,
                   flown_m: np.ndarray) -> tuple[float | None, float | None, dict[str, float]]:
    """(left_path_s, returned_to_path_s, tracking_error_m): when the *commanded* follower
    trajectory (the executed plan) first left the nominal by more than ON_PATH_TOL_M and when it
    was back for good (None: never left / never back), and, separately, how far the vehicle
    flew from that command (max and p95 over the judged span, metres).

    Judged on the plan, not on the vehicle, because the departures are the automaton's
    decisions (its e1/e2 plans); a vehicle's tracking error is another quantity: a flown
    vehicle (mavlink_bridge) or a simulated quadrotor is centimetres off its setpoints from the
    start, which the vehicle-based rule read as "left its path at 0.00 s" and "never back"
    (proofs/README section 11). For the point mass the two are the same (it tracks exactly)."""
    plan = run.world.follower.executed
    commanded = flown_m if run.follower_actual is plan else plan.position(ts)
    dev = np.linalg.norm(commanded - run.world.follower.nominal.position(ts), axis=1)
    off = np.nonzero(dev > ON_PATH_TOL_M)[0]
    returned = None if off.size and off[-1] == len(ts) - 1 else (float(ts[off[-1] + 1]) if off.size else 0.0)
    left = float(ts[off[0]]) if off.size else None  # None: the plan never left the nominal
    err = np.linalg.norm(flown_m - commanded, axis=1)
    tracking = {"max": float(err.max()), "p95": float(np.percentile(err, 95))}
    return left, returned, tracking


def summarize(run: SimulationRun) -> Summary:
    spec = run.spec
    H = spec.horizon_s
    s_min, t_min, first_violation, ts, s = separation_verdict(run)
    follower = run.follower_actual
    pos = follower.position(ts)
    left, returned, tracking = path_judgement(run, ts, pos)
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
        # e0 events whose data had not arrived; the earlier method's e0 events at which data
        # are only assumed (eqn (3), `assumed`) are not counted: nothing was missing there
        "events_without_data": sum(1 for ev in run.events if ev["kind"] == "e0"
                                   and ev.get("data_available") is False and not ev.get("assumed")),
        # > 0: the true leader left the prediction set (the safety argument's premise broke)
        "leader_outside_set_m": outside,
        "reached_destination": arrival is not None,
        "arrival_time_s": arrival,
        "returned_to_path_s": returned,
        "left_path_s": left,
        "tracking_error_m": tracking,
        "event_counts": {k: counts.get(k, 0) for k in ("e0", "e1", "e2")},
        "e1_times_s": [ev["t"] for ev in run.events if ev["kind"] == "e1"],
        "e2_times_s": [ev["t"] for ev in run.events if ev["kind"] == "e2"],
        "follower_max_speed_mps": float(speed.max()),
        "follower_max_accel_mps2": float(accel.max()),
        "follower_speed_bound_mps": spec.follower_v_max_mps,
        "follower_accel_bound_mps2": spec.follower_a_max_mps2,
        "final_follower_mode": run.mode_history[-1][1],
    }
    est = _estimator_summary(run)
    if est is not None:
        # the bounds actually used, not the spec's start values (which read as if broken)
        data["tau_max_s"] = est["tau_max_s_final"]
        data["delta_max"] = est["delta_max_final"]
        data["estimator"] = est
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
    """Write via a temporary file and rename, so no half-written file is ever seen.
    An error names `path`, the file the user asked for, not the temporary file."""
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise OSError(exc.errno, exc.strerror, str(path)) from None


def clear_owned_files(out_dir: Path) -> list[str]:
    """Remove the files a run owns (OWNED_FILES) from a reused folder; return their names."""
    removed = []
    for name in OWNED_FILES:
        p = out_dir / name
        if p.is_file() or p.is_symlink():
            p.unlink()
            removed.append(name)
    return removed


def write_outputs(run: SimulationRun, out_dir: Path, *, plots: bool = True,
                  title_note: str | None = None) -> Summary:
    """Write trace, events, summary (and the PNGs) into out_dir, after clearing the files
    of an earlier run there (the CLI clears and reports them before the work).
    title_note labels every figure (e.g. "counterexample of ebca check ...")."""
    out_dir.mkdir(parents=True, exist_ok=True)
    clear_owned_files(out_dir)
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

        write_plots(run, summary, out_dir, title_note=title_note)
    return summary
