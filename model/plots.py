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


def _save(fig: plt.Figure, path: Path, note: str | None = None) -> None:
    if note:  # wrapped to the figure's width, so it never runs off the canvas
        import textwrap

        width = int(fig.get_size_inches()[0] * 12)
        fig.suptitle("\n".join(textwrap.wrap(note, width)), color="tab:red", fontsize=9,
                     fontweight="bold")
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=120, bbox_inches="tight")
    plt.close(fig)
    tmp.replace(path)


def _set_circles(pset, t: float) -> list[tuple[tuple[float, float], float]]:
    """(centre, radius) of the circles that bound the prediction set at time t (xy plane):
    the speed ball; for the accel ball also the acceleration ball (the set is their meet)."""
    tau = max(t - pset.sample_time_s, 0.0)
    c = np.asarray(pset.centre_m, dtype=float)
    out = [((c[0], c[1]), float(pset.radius0_m + pset.v_max_mps * tau))]
    if hasattr(pset, "a_max_mps2"):
        ca = c + tau * np.asarray(pset.velocity_mps, dtype=float)
        out.append(((ca[0], ca[1]), float(pset.radius0_m + 0.5 * pset.a_max_mps2 * tau**2)))
    return out


def _set_at(run: SimulationRun, t: float):
    hist = run.world.follower.pset_history
    starts = np.array([h[0] for h in hist])
    i = int(np.searchsorted(starts, t + 1e-12, side="right")) - 1
    return hist[i][1] if i >= 0 else None


EVENT_STYLE = {"e0": ("D", "0.25", 18), "e1": ("o", "tab:orange", 46), "e2": ("s", "tab:purple", 46)}


def _paths(run: SimulationRun, summary: Summary, path: Path, note: str | None = None) -> None:
    """Both paths with time marks (every second and at every event) so positions can be
    matched in time, the prediction set at every event, and the s_bar, s_bar + e_bar
    circles around the follower at e1/e2."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    spec = run.spec
    ts = np.linspace(0.0, spec.horizon_s, 2001)
    lead = run.leader.positions(ts)
    fol = run.follower_actual.position(ts)
    nom = run.world.follower.nominal.position(ts)
    plan = run.leader.plan.position(ts)
    fig, ax = plt.subplots(figsize=(8.5, 6.5))
    ax.plot(plan[:, 0], plan[:, 1], "r:", lw=1)
    ax.plot(lead[:, 0], lead[:, 1], "r-", lw=2)
    ax.plot(nom[:, 0], nom[:, 1], "b:", lw=1)
    ax.plot(fol[:, 0], fol[:, 1], "b-", lw=2)
    # time marks every second on both actual paths, labelled with the time
    marks = np.arange(0.0, spec.horizon_s + 1e-9, 1.0)
    for pos_fn, colour in ((run.leader.positions, "darkred"), (run.follower_actual.position, "navy")):
        pts = np.atleast_2d(pos_fn(marks))
        ax.plot(pts[:, 0], pts[:, 1], "o", ms=3.5, color=colour, mfc="white", zorder=4)
        k = 0
        while k < len(marks):  # a vehicle at rest: one label "t1-t2" for marks at one place
            j = k
            while j + 1 < len(marks) and np.linalg.norm(pts[j + 1] - pts[k]) < 0.1:
                j += 1
            text = f"{marks[k]:g}" if j == k else f"{marks[k]:g}-{marks[j]:g}"
            ax.annotate(text, (pts[k][0], pts[k][1]), xytext=(3, 3), textcoords="offset points",
                        fontsize=6.5, color=colour, zorder=4)
            k = j + 1
    events = [ev for ev in run.events if ev["kind"] in EVENT_STYLE and 0.0 <= ev["t"] <= spec.horizon_s]
    for ev in events:  # the prediction set in force at each event
        pset = _set_at(run, ev["t"])
        if pset is None:
            continue
        for centre, r in _set_circles(pset, ev["t"]):
            ax.add_patch(plt.Circle(centre, max(r, 0.02), fill=True, fc=(1, 0, 0, 0.04),
                                    ec=(0.8, 0.1, 0.1, 0.45), lw=0.7, ls="-"))
    for ev in events:
        if ev["kind"] in ("e1", "e2"):
            p = run.follower_actual.position(ev["t"])
            for r, style in ((spec.s_bar_m, "-"), (spec.s_bar_m + spec.e_bar_m, "--")):
                ax.add_patch(plt.Circle((p[0], p[1]), r, fill=False, ls=style, color="0.45", lw=0.8))
    for ev in events:  # a thin line joins the two vehicles at each e1/e2: matched in time
        if ev["kind"] in ("e1", "e2"):
            pf, pl = run.follower_actual.position(ev["t"]), run.leader.position(ev["t"])
            ax.plot([pf[0], pl[0]], [pf[1], pl[1]], ls=(0, (1, 2)), lw=0.8,
                    color=EVENT_STYLE[ev["kind"]][1], zorder=3)
    labelled: list[tuple[float, str, np.ndarray]] = []
    for ev in events:  # event marks on BOTH paths at the same instant (drawn last: t = 0 visible)
        marker, colour, size = EVENT_STYLE[ev["kind"]]
        pf, pl = run.follower_actual.position(ev["t"]), run.leader.position(ev["t"])
        ax.scatter([pf[0], pl[0]], [pf[1], pl[1]], marker=marker, s=size, color=colour,
                   edgecolors="k", linewidths=0.5, zorder=6)
        if ev["kind"] != "e0" and not any(abs(t - ev["t"]) < 1e-9 and k == ev["kind"]
                                          for t, k, _ in labelled):
            near = sum(np.linalg.norm(q[:2] - pf[:2]) < 0.4 for _, _, q in labelled)
            labelled.append((ev["t"], ev["kind"], pf))
            ax.annotate(f"{ev['kind']} {ev['t']:.2f} s", (pf[0], pf[1]), xytext=(-6, -11 - 9 * near),
                        textcoords="offset points", fontsize=7, color=colour, ha="right", zorder=6,
                        bbox={"fc": "white", "ec": "none", "alpha": 0.6, "pad": 0.5})
    tm = summary["t_min_separation_s"]
    pf, pl = run.follower_actual.position(tm), run.leader.position(tm)
    ax.plot([pf[0], pl[0]], [pf[1], pl[1]], "k-", lw=0.9, zorder=5)
    ax.annotate(f"min $s$ = {summary['min_separation_m']:.3f} m at {tm:.2f} s",
                ((pf[0] + pl[0]) / 2, (pf[1] + pl[1]) / 2), xytext=(6, -2), textcoords="offset points",
                fontsize=7.5, zorder=6, bbox={"fc": "white", "ec": "none", "alpha": 0.7, "pad": 1})
    handles = [
        Line2D([], [], color="r", ls=":", lw=1, label="leader plan (communicated at $t = 0$)"),
        Line2D([], [], color="r", ls="-", lw=2, label="leader (actual)"),
        Line2D([], [], color="b", ls=":", lw=1, label="follower nominal path"),
        Line2D([], [], color="b", ls="-", lw=2, label="follower (actual)"),
        Line2D([], [], color="0.3", marker="o", ls="", ms=4, mfc="white",
               label="time marks, every 1 s (labels: $t$ in s)"),
        Patch(fc=(1, 0, 0, 0.04), ec=(0.8, 0.1, 0.1, 0.45), label="prediction set $P_L(t)$ at each event"),
        Line2D([], [], color="0.45", ls="-", lw=0.8, label=r"$\bar{s}$ around the follower at e1/e2"),
        Line2D([], [], color="0.45", ls="--", lw=0.8,
               label=r"$\bar{s} + \bar{e}$ around the follower at e1/e2"),
        Line2D([], [], color="k", lw=0.9, label="minimum separation"),
        Line2D([], [], color="tab:orange", ls=(0, (1, 2)), lw=0.8,
               label="follower to leader at an e1/e2 (same instant)"),
    ]
    for kind, text in (("e0", "e0 (communication event $t_k$)"), ("e1", "e1 (replanning)"),
                       ("e2", "e2 (emergency escape)")):
        if any(ev["kind"] == kind for ev in events):
            marker, colour, size = EVENT_STYLE[kind]
            handles.append(Line2D([], [], marker=marker, color=colour, mec="k", mew=0.5, ls="",
                                  ms=np.sqrt(size), label=f"{text}: both vehicles"))
    ax.set_xlabel("$x$ (m, east)")
    ax.set_ylabel("$y$ (m, north)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(f"{spec.name}: {spec.method} method; "
                 rf"$\bar{{s}}$ = {spec.s_bar_m:g} m, $\bar{{e}}$ = {spec.e_bar_m:g} m", fontsize=10)
    ax.legend(handles=handles, fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0)
    ax.grid(alpha=0.3)
    ax.margins(0.05)
    _save(fig, path, note)


def _events(run: SimulationRun, path: Path, note: str | None = None) -> None:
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
    ax.set_yticks(list(rows.values()), ["e0 ($t_k$)", "$t_{c,k}$ / request", "e1", "e2", "loss"])
    ax.set_xlim(-0.01 * spec.horizon_s, spec.horizon_s * 1.01)  # events at t = 0 stay visible
    ax.set_ylim(-0.7, 4.7)
    ax.set_xlabel("$t$ (s)")
    ax.set_title("events: black e0 at $t_k$, grey sends (requests and leader data), red e1, "
                 "magenta e2, x lost", fontsize=10)
    ax.grid(axis="x", alpha=0.3)
    _save(fig, path, note)


def _separation(run: SimulationRun, summary: Summary, path: Path, note: str | None = None) -> None:
    spec = run.spec
    ts = np.linspace(0.0, spec.horizon_s, 4001)
    s = np.linalg.norm(run.follower_actual.position(ts) - run.leader.positions(ts), axis=1)
    fig, ax = plt.subplots(figsize=(9, 3.2))
    ax.plot(ts, s, "b-", label=r"$s(t) = \|p_F(t) - p_L(t)\|$")
    ax.axhline(spec.s_bar_m, color="r", ls="-", lw=1, label=rf"$\bar{{s}}$ = {spec.s_bar_m:g} m")
    ax.axhline(spec.s_bar_m + spec.e_bar_m, color="r", ls="--", lw=1,
               label=rf"$\bar{{s}} + \bar{{e}}$ = {spec.s_bar_m + spec.e_bar_m:g} m")
    if summary["first_violation_s"] is not None:
        ax.axvline(summary["first_violation_s"], color="k", ls=":", label="first violation")
    ax.set_xlabel("$t$ (s)")
    ax.set_ylabel("separation $s$ (m)")
    ax.set_xlim(-0.01 * spec.horizon_s, spec.horizon_s * 1.01)
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    _save(fig, path, note)


def _channel(run: SimulationRun, path: Path, note: str | None = None) -> None:
    est = [e for e in run.events if e["kind"] == "estimate"]
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 4), sharex=True)
    t = [e["t"] for e in est] + [run.spec.horizon_s]  # the last bound stays in force to the end
    est = est + est[-1:]
    a1.step(t, [e["tau_max_s"] for e in est], where="post", color="b", label=r"$\tau_{\max}(t)$")
    sends = [e for e in run.events if e["kind"] == "send" and e["message"] == "data"]
    a1.plot([e["t"] for e in sends], [e["delay_s"] for e in sends], "k.", ms=4,
            label="data delays")
    a1.set_ylabel("delay (s)")
    a1.legend(fontsize=8)
    a1.grid(alpha=0.3)
    a2.step(t, [e["delta_max"] for e in est], where="post", color="m", label=r"$\delta_{\max}(t)$")
    a2.set_ylabel("losses")
    a2.set_xlabel("$t$ (s)")
    a1.set_xlim(-0.01 * run.spec.horizon_s, 1.01 * run.spec.horizon_s)
    a1.set_ylim(bottom=0)
    a2.set_ylim(bottom=0)
    a2.yaxis.get_major_locator().set_params(integer=True)
    a2.legend(fontsize=8)
    a2.grid(alpha=0.3)
    a1.set_title("network estimator: bounds in force and the delays that occurred")
    _save(fig, path, note)


def write_plots(run: SimulationRun, summary: Summary, out_dir: Path, *,
                title_note: str | None = None) -> list[Path]:
    """The figures of a run; title_note (e.g. "counterexample of ebca check ...") heads each."""
    paths = [out_dir / "paths.png", out_dir / "events.png", out_dir / "separation.png"]
    _paths(run, summary, paths[0], title_note)
    _events(run, paths[1], title_note)
    _separation(run, summary, paths[2], title_note)
    if any(e["kind"] == "estimate" for e in run.events):
        paths.append(out_dir / "channel.png")
        _channel(run, paths[-1], title_note)
    from .plots_quadrotor import write_quadrotor_plots

    paths += write_quadrotor_plots(run, out_dir)  # rotors.png, path3d.png (quadrotor only)
    return paths


