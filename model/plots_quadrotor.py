"""Quadrotor figures: rotors.png in the manner of the paper's Fig. 13 (rotor speeds with
n_lo, n_hi; roll and pitch with the tilt limit) and path3d.png in the manner of Fig. 9
(both objects in 3-D, ENU metres). Written only for quadrotor followers."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .quadrotor import quats_to_euler_deg  # noqa: E402

__all__ = ["write_quadrotor_plots"]


def _save(fig, path: Path) -> None:
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=120, bbox_inches="tight")
    plt.close(fig)
    tmp.replace(path)


def _event_lines(ax, run) -> None:
    for ev in run.events:
        if ev["kind"] in ("e1", "e2"):
            ax.axvline(ev["t"], color="r" if ev["kind"] == "e2" else "orange", lw=0.8, ls="--")


def rotors(run, path: Path) -> None:
    q = run.quadrotor
    p = q.params
    m = q.motion(run.spec.horizon_s)
    keep = m.ts <= run.spec.horizon_s + 1e-9
    ts, X = m.ts[keep], m.states[keep]
    eul = quats_to_euler_deg(X[:, 6:10])
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for i in range(4):
        a1.plot(ts, X[:, 13 + i], lw=1, label=f"n_{i + 1}")
    for lim, name in ((p.n_min_rps, "n_lo"), (p.n_max_rps, "n_hi")):
        a1.axhline(lim, color="k", ls=":", lw=1)
        a1.text(ts[-1], lim, f" {name} = {lim:g}", va="center", fontsize=8)
    a1.set_ylabel("rotor speed [rev/s]")
    a1.legend(ncol=4, fontsize=8, loc="lower left")
    _event_lines(a1, run)
    a2.plot(ts, eul[:, 0], lw=1, label="roll phi")
    a2.plot(ts, eul[:, 1], lw=1, label="pitch theta")
    for s in (-1, 1):
        a2.axhline(s * p.tilt_max_deg, color="k", ls=":", lw=1)
    a2.set_ylabel("angle [deg]")
    a2.set_xlabel("t [s]")
    a2.legend(fontsize=8, loc="lower left")
    _event_lines(a2, run)
    a1.set_title(f"{run.spec.name}: follower rotor speeds and attitude (dashed: e1 orange, e2 red)")
    _save(fig, path)


def path3d(run, path: Path) -> None:
    H = run.spec.horizon_s
    ts = np.linspace(0.0, H, 1201)
    fol = run.follower_actual.position(ts)
    lead = run.leader.positions(ts)
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    ax.plot(lead[:, 0], lead[:, 1], lead[:, 2], "r-", lw=2, label="leader")
    ax.plot(fol[:, 0], fol[:, 1], fol[:, 2], "b-", lw=2, label="follower (flown)")
    nom = run.world.follower.nominal.position(ts)
    ax.plot(nom[:, 0], nom[:, 1], nom[:, 2], "b:", lw=1, label="follower nominal")
    for arr, c in ((lead, "r"), (fol, "b")):
        ax.scatter(*arr[0], color=c, marker="o")
        ax.scatter(*arr[-1], color=c, marker="x")
    ax.set_xlabel("x (east) [m]")
    ax.set_ylabel("y (north) [m]")
    ax.set_zlabel("z (up) [m]")
    lo = min(float(fol[:, 2].min()), float(lead[:, 2].min()))
    ax.set_zlim(lo - 0.5, lo + 1.5)
    ax.legend(fontsize=8)
    ax.set_title(f"{run.spec.name}: paths in 3-D (ENU)")
    _save(fig, path)


def write_quadrotor_plots(run, out_dir: Path) -> list[Path]:
    if getattr(run, "quadrotor", None) is None:
        return []
    paths = [out_dir / "rotors.png", out_dir / "path3d.png"]
    rotors(run, paths[0])
    path3d(run, paths[1])
    return paths
