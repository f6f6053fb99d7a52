"""Paper-3 flown closed loop on two built-in PX4-style vehicles (the bridge test's flight), N
times: the vehicle's tracking error on its own clock and the event times of each flight.

Why: the flight's tracking error is bimodal under load (session 11: 0.18-0.22 m or 0.33-0.34 m
with one core busy; the later mode comes with a late e1 near 4.77 s). Run it beside a busy loop
(`python -c "while True: pass" &`) to see the spread.

    PYTHONPATH=. python bench/bench_flight_tracking.py --runs 3
"""

from __future__ import annotations

import argparse
import pathlib
import tempfile


def fly_once() -> dict:
    from ebca.mavlink_bridge.mission import run_mission, write_mission_outputs

    import tests.test_bridge_sitl as T

    out = pathlib.Path(tempfile.mkdtemp(prefix="ebca-flight-"))
    v, url = T.px4_vehicle()
    lv, lurl = T.px4_vehicle(instance=1)
    try:
        res = run_mission(T.mission(url, T.PAPER3.horizon_s, tlog=out / "run.tlog", leader_url=lurl))
    finally:
        v.stop()
        lv.stop()
    s = write_mission_outputs(res, out / "live", plots=False)
    return {"tracking_vehicle_clock_m": s["bridge"]["tracking_error_vehicle_clock_m"],
            "e1_s": s.get("e1_times_s"), "e2_s": s.get("e2_times_s")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    for i in range(args.runs):
        r = fly_once()
        tv = r["tracking_vehicle_clock_m"]
        print(f"flight {i}: tracking error max {tv['max']:.3f} m at {tv['t_max_s']:.2f} s, "
              f"rms {tv['rms']:.3f} m; e1 {[round(t, 3) for t in r['e1_s']]} "
              f"e2 {[round(t, 3) for t in r['e2_s']]}")


if __name__ == "__main__":
    main()
