"""Paper-3 flown closed loop on two built-in PX4-style vehicles (the bridge test's flight), N
times: the vehicle's tracking error on its own clock, the same plan flown offline with every
setpoint on time, the flight's own timing (least event lead, predictions made at the newest
report) and the event times of each flight.

Why: the flight's tracking error was bimodal under load (session 11: 0.18-0.22 m or 0.33-0.34 m
with one core busy; the worse mode with a late e1 near 4.77 s). The cause was the predictions
beyond the reports reading the newest report (realtime.ReportedCurve.horizon_s); the offline
column separates the plan's own tracking error (the events chose it) from what the delivery adds.
Run it beside a busy loop (`python -c "while True: pass" &`) and report the load.

    PYTHONPATH=. python bench/bench_flight_tracking.py --runs 3
"""

from __future__ import annotations

import argparse
import os
import pathlib
import tempfile


def fly_once() -> dict:
    import numpy as np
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
    run = res.run
    offline = T._flown_offline(run.world.follower.executed, np.array(res.stats["frame_offset_enu_m"]),
                               run.vehicle.track_vehicle_clock.position(0.0), T.PAPER3.horizon_s)
    b = s["bridge"]
    pred = b["prediction"]
    return {"tracking_vehicle_clock_m": b["tracking_error_vehicle_clock_m"], "offline_m": offline,
            "least_lead_s": b["event_lead_s"]["min"],
            "at_newest": sum(p["at_newest_report"] for p in pred.values()),
            "predictions": sum(p["predictions"] for p in pred.values()),
            "vehicle_lost_s": v.lost_s, "e1_s": s.get("e1_times_s"), "e2_s": s.get("e2_times_s")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    for i in range(args.runs):
        r = fly_once()
        tv = r["tracking_vehicle_clock_m"]
        print(f"flight {i}: tracking error max {tv['max']:.3f} m at {tv['t_max_s']:.2f} s, "
              f"rms {tv['rms']:.3f} m; offline {r['offline_m']:.3f} m; least event lead "
              f"{r['least_lead_s']:.2f} s; at newest report {r['at_newest']}/{r['predictions']}; "
              f"vehicle time lost {r['vehicle_lost_s']:.3f} s; e1 {[round(t, 3) for t in r['e1_s']]} "
              f"e2 {[round(t, 3) for t in r['e2_s']]}; load {os.getloadavg()[0]:.1f}", flush=True)


if __name__ == "__main__":
    main()
