"""How close a flown paper-3 run's leader data come to the 0.05 m on-track tolerance (the knife
edge of issue 13): the bridge test's flight (two built-in PX4-style vehicles), N times; for
every leader data sample the follower took, its receipt time, sample time and deviation
|p_s - w_L(t_s)| from the communicated plan (model.rules.on_track's argument), and the e1/e2
sequence of each flight.

Why: a sample over the tolerance marks the data as changed and may start an e1, so a flown
run's sequence turns on where its samples fall against 0.05 m (proofs/README section 11);
the margin of the nearest sample says how much more leader lag would change the sequence.
The deviations are recorded by wrapping rules.on_track (read-only: it returns what it did).

    PYTHONPATH=. python bench/bench_on_track_margin.py --runs 2
"""

from __future__ import annotations

import argparse
import os
import pathlib
import resource
import sys
import tempfile


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=2)
    args = ap.parse_args()
    from ebca.mavlink_bridge.mission import run_mission, write_mission_outputs
    from ebca.model import rules

    import tests.test_bridge_sitl as T

    samples: list[tuple[float, float, float]] = []
    on_track = rules.on_track

    def recorded(deviation_m: float, tolerance_m: float) -> bool:
        caller = sys._getframe(1).f_locals  # rules._take_data: its receipt time t and sample time stamp
        samples.append((float(caller["t"]), float(caller["stamp"]), float(deviation_m)))
        return on_track(deviation_m, tolerance_m)

    rules.on_track = recorded
    tol = T.PAPER3.deviation_tolerance_m
    for k in range(args.runs):
        v, url = T.px4_vehicle()
        lv, lurl = T.px4_vehicle(instance=1)
        try:
            cfg = T.mission(url, T.PAPER3.horizon_s, leader_url=lurl)
            # the throwaway simulator that compiles the model before connecting takes data too: not counted
            cfg.say = lambda text: text.startswith("model compiled") and samples.clear()
            res = run_mission(cfg)
        finally:
            v.stop()
            lv.stop()
        s = write_mission_outputs(res, pathlib.Path(tempfile.mkdtemp(prefix="ebca-margin-")), plots=False)
        seq = " ".join(f"{e['kind']}@{e['t']:.3f}" for e in res.run.events if e["kind"] in ("e1", "e2"))
        near = min((x for x in samples if x[2] <= tol), key=lambda x: tol - x[2], default=None)
        print(f"flight {k}: exit {res.exit_code}, {seq}; min separation {s['min_separation_m']:.3f} m")
        for t, ts, d in samples:
            print(f"  receipt {t:7.3f} s  sample {ts:7.3f} s  deviation {d:.4f} m  "
                  + ("OFF TRACK" if d > tol else f"margin {tol - d:.4f} m"))
        if near is not None:
            print(f"  nearest on-track sample: receipt {near[0]:.3f} s, margin {tol - near[2]:.4f} m")
        samples.clear()
    ru = resource.getrusage(resource.RUSAGE_SELF)
    print(f"CPU {ru.ru_utime:.1f} s user + {ru.ru_stime:.1f} s sys; load {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
