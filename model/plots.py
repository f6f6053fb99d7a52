"""Figures in the manner of the paper's Fig. 10-12 (xy plane, ENU metres)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .outputs import Summary  # noqa: E402
from .simulator import SimulationRun  # noqa: E402

__all__ = ["write_plots"]


def _save(fig: plt.Figure, path: Path) -> None:
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=120, bbox_inches="tight")
    plt.close(fig)
    tmp.replace(path)


def _paths(run: SimulationRun, summary: Summary, path: Path) -> None:
    spec = run.spec
    ts = np.linspace(0.0, spec.horizon_s, 2001)
    lead = run.leader.positions(ts)
    fol = run.follower_actual.position(ts)
    nom = run.world.follower.nominal.position(ts)
    plan = run.leader.plan.position(ts)
    fig, ax = plt.subplots(figsize=(7, 6))
    ax.plot(plan[:, 0], plan[:, 1], "r:", lw=1, label="leader plan (communicated at t=0)")
    ax.plot(lead[:, 0], lead[:, 1], "r-", lw=2, label="leader (actual)")
    ax.plot(nom[:, 0], nom[:, 1], "b:", lw=1, label="follower nominal path")
    ax.plot(fol[:, 0], fol[:, 1], "b-", lw=2, label="follower (actual)")
    ev_times = sorted({ev["t"] for ev in run.events if ev["kind"] in ("e1", "e2")})
    for t in ev_times:
        p = run.follower_actual.position(t)
        for r, style in ((spec.s_bar_m, "-"), (spec.s_bar_m + spec.e_bar_m, "--")):
            ax.add_patch(plt.Circle((p[0], p[1]), r, fill=False, ls=style, color="0.5", lw=0.8))
    for kind, marker, color in (("e1", "o", "tab:orange"), ("e2", "s", "tab:purple")):
        pts = [run.follower_actual.position(ev["t"]) for ev in run.events if ev["kind"] == kind]
        if pts:
            arr = np.array(pts)
            ax.scatter(arr[:, 0], arr[:, 1], marker=marker, color=color, zorder=5, label=kind)
    tm = summary["t_min_separation_s"]
    pf, pl = run.follower_actual.position(tm), run.leader.position(tm)
    ax.plot([pf[0], pl[0]], [pf[1], pl[1]], "k-", lw=0.8)
    ax.annotate(f"min s = {summary['min_separation_m']:.3f} m at {tm:.2f} s", (pf[0], pf[1]),
                fontsize=8)
    ax.set_xlabel("x (m, east)")
    ax.set_ylabel("y (m, north)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(f"{spec.name}: {spec.method} method (circles: s_bar, s_bar + e_bar at e1/e2)")
    ax.legend(fontsize=7, loc="best")
    ax.grid(alpha=0.3)
    _save(fig, path)


def _events(run: SimulationRun, path: Path) -> None:
    spec = run.spec
    fig, ax = plt.subplots(figsize=(9, 2.8))
    rows = {"e0 (t_k)": 4, "t_c,k / request": 3, "e1": 2, "e2": 1, "loss": 0}
    for ev in run.events:
        k, t = ev["kind"], ev["t"]
        if k == "e0":
            ax.vlines(t, rows["e0 (t_k)"] - 0.4, rows["e0 (t_k)"] + 0.4, color="k", lw=2)
        elif k == "send" and (ev.get("message") == "request" or (ev.get("message") == "data"
                                                                  and ev.get("direction") == "LF")):
            ax.vlines(t, rows["t_c,k / request"] - 0.4, rows["t_c,k / request"] + 0.4, color="0.6",
                      lw=2)
        elif k == "e1":
            ax.vlines(t, rows["e1"] - 0.4, rows["e1"] + 0.4, color="r", lw=2)
        elif k == "e2":
            ax.vlines(t, rows["e2"] - 0.4, rows["e2"] + 0.4, color="m", lw=2)
        elif k == "loss":
            ax.plot(t, rows["loss"], "rx")
    ax.set_yticks(list(rows.values()), list(rows.keys()))
    ax.set_xlim(0, spec.horizon_s)
    ax.set_xlabel("t (s)")
    ax.set_title("events: black e0 at t_k, grey sends (requests and leader data), red e1, "
                 "magenta e2, x lost")
    ax.grid(axis="x", alpha=0.3)
    _save(fig, path)


def _separation(run: SimulationRun, summary: Summary, path: Path) -> None:
    spec = run.spec
    ts = np.linspace(0.0, spec.horizon_s, 4001)
    s = np.linalg.norm(run.follower_actual.position(ts) - run.leader.positions(ts), axis=1)
    fig, ax = plt.subplots(figsize=(9, 3.2))
    ax.plot(ts, s, "b-", label="s(t) = |p_F - p_L|")
    ax.axhline(spec.s_bar_m, color="r", ls="-", lw=1, label="s_bar")
    ax.axhline(spec.s_bar_m + spec.e_bar_m, color="r", ls="--", lw=1, label="s_bar + e_bar")
    if summary["first_violation_s"] is not None:
        ax.axvline(summary["first_violation_s"], color="k", ls=":", label="first violation")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("separation (m)")
    ax.set_xlim(0, spec.horizon_s)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    _save(fig, path)


def _channel(run: SimulationRun, path: Path) -> None:
    est = [e for e in run.events if e["kind"] == "estimate"]
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 4), sharex=True)
    t = [e["t"] for e in est]
    a1.step(t, [e["tau_max_s"] for e in est], where="post", color="b", label="tau_max(t)")
    sends = [e for e in run.events if e["kind"] == "send" and e["message"] == "data"]
    a1.plot([e["t"] for e in sends], [e["delay_s"] for e in sends], "k.", ms=4,
            label="data delays")
    a1.set_ylabel("delay (s)")
    a1.legend(fontsize=8)
    a1.grid(alpha=0.3)
    a2.step(t, [e["delta_max"] for e in est], where="post", color="m", label="delta_max(t)")
    a2.set_ylabel("losses")
    a2.set_xlabel("t (s)")
    a2.legend(fontsize=8)
    a2.grid(alpha=0.3)
    a1.set_title("network estimator: bounds in force and the delays that occurred")
    _save(fig, path)


def write_plots(run: SimulationRun, summary: Summary, out_dir: Path) -> list[Path]:
    paths = [out_dir / "paths.png", out_dir / "events.png", out_dir / "separation.png"]
    _paths(run, summary, paths[0])
    _events(run, paths[1])
    _separation(run, summary, paths[2])
    if any(e["kind"] == "estimate" for e in run.events):
        paths.append(out_dir / "channel.png")
        _channel(run, paths[-1])
    from .plots_quadrotor import write_quadrotor_plots

    paths += write_quadrotor_plots(run, out_dir)  # rotors.png, path3d.png (quadrotor only)
    return paths


