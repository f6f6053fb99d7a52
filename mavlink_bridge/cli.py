"""The bridge's subcommands: `stream`, `sitl`, `replay-tlog` (registered by ebca/cli.py).

Exit codes of `stream`: 0 done, 1 a safety violation with --fail-on-violation, 2 bad
input, 3 vehicle lost (no HEARTBEAT > 3 s), 4 taken over (mode changed by someone
else, or disarmed), 5 held (planner stall, runtime monitor or planner failure),
6 link or handshake failure, 130 Ctrl-C or SIGTERM (after the hold and LOITER/LAND).
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path

from .ardupilot import DEFAULT_ORIGIN_TIMEOUT_S

__all__ = ["register"]


def register(sub) -> None:
    p = sub.add_parser("stream", help="fly the follower's plan on PX4 (offboard) or ArduPilot (guided)")
    p.add_argument("spec", nargs="?", default="paper-3", help="a shipped scenario name or a spec .toml "
                   "(default: paper-3)")
    p.add_argument("--connect", help="pymavlink URL (default: PX4 udpin:127.0.0.1:14540, "
                                     "ArduPilot tcp:127.0.0.1:5760)")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4",
                   help="PX4: OFFBOARD with SET_POSITION_TARGET_LOCAL_NED; ArduPilot: GUIDED (default: px4)")
    p.add_argument("--rate-hz", type=float, default=50.0,
                   help="setpoint rate, Hz (default 50; PX4 leaves OFFBOARD below 2 Hz)")
    p.add_argument("--tlog", help="record both directions to this .tlog")
    p.add_argument("--signing-key", help="MAVLink 2 signing key file (64 hex digits or a passphrase)")
    p.add_argument("--target-system", type=int, help="the vehicle's system id (default: the first autopilot "
                                                     "HEARTBEAT on the link)")
    p.add_argument("--leader-connect", metavar="URL",
                   help="a second vehicle as the leader, flown along the spec's leader path")
    p.add_argument("--leader-autopilot", choices=("px4", "ardupilot"), default="px4",
                   help="the leader vehicle's autopilot (default: px4)")
    p.add_argument("--leader-target-system", type=int, help="the leader vehicle's system id")
    p.add_argument("--ekf-origin", metavar="LAT,LON,ALT_M",
                   help="ArduPilot without an EKF origin (no GPS: indoor, a SITL without one): send it this "
                        "origin (SET_GPS_GLOBAL_ORIGIN; degrees WGS84, metres above mean sea level) and wait "
                        "for GPS_GLOBAL_ORIGIN; it is used only if the vehicle has none")
    p.add_argument("--origin-timeout-s", type=float, default=DEFAULT_ORIGIN_TIMEOUT_S,
                   help="ArduPilot: how long to wait for its EKF origin (its GPS fix, or the confirmation of "
                        f"--ekf-origin) before exit 6 (default {DEFAULT_ORIGIN_TIMEOUT_S:g})")
    p.add_argument("--method", choices=("earlier", "proposed"), help="override the spec's method")
    p.add_argument("--horizon-s", type=float, help="fly only this long (default: the spec's horizon)")
    p.add_argument("--lookahead-s", type=float, default=2.0,
                   help="how far the planner runs ahead of the wall clock (0: every position a report)")
    p.add_argument("--on-exit", choices=("loiter", "land"), default="loiter",
                   help="what the vehicle is told when the stream ends (default: loiter)")
    p.add_argument("--geofence-m", help="XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX in the model frame (ENU m)")
    p.add_argument("--heartbeat-timeout-s", type=float, default=3.0,
                   help="no vehicle HEARTBEAT for this long, s: the stream fails safe, exit 6 (default 3)")
    p.add_argument("--inject-stall-at-s", type=float, help="fault injection: the planner hangs at this time")
    p.add_argument("--no-realtime", action="store_true", help="do not ask for SCHED_FIFO for the stream")
    p.add_argument("--no-plots", action="store_true", help="write no PNGs")
    p.add_argument("--quiet", action="store_true", help="no live line")
    p.add_argument("--fail-on-violation", action="store_true", help="exit 1 if s(t) < s_bar was flown")
    p.set_defaults(func=cmd_stream)

    p = sub.add_parser("sitl", help="the built-in SITL-style vehicle (PX4 or ArduPilot rules)")
    p.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4")
    p.add_argument("--instance", type=int, default=0)
    p.add_argument("--sysid", type=int, help="default: instance + 1")
    p.add_argument("--api-port", type=int, help="PX4: the port it sends to; ArduPilot: the TCP port")
    p.add_argument("--listen-port", type=int, help="PX4: the port it listens on")
    p.add_argument("--gcs-port", type=int, help="also a ground station's link, as PX4's: telemetry to "
                   "this UDP port (PX4 SITL: 14550), listening on 18570 + instance")
    p.add_argument("--delay-s", type=float, default=0.0)
    p.add_argument("--drop", type=float, default=0.0, help="probability an outgoing packet is lost")
    p.add_argument("--duplicate", type=float, default=0.0)
    p.add_argument("--reorder", type=float, default=0.0)
    p.add_argument("--freeze-after-s", type=float, help="stop answering after this long")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--signing-key")
    p.add_argument("--no-ekf-origin", action="store_true",
                   help="ArduPilot: start without an EKF origin, as a vehicle without a GPS (no "
                        "LOCAL_POSITION_NED, no GUIDED until a SET_GPS_GLOBAL_ORIGIN)")
    p.add_argument("--gps-fix-after-s", type=float,
                   help="ArduPilot: its EKF origin sets itself this long after the start (a GPS fix; "
                        "default 0)")
    p.add_argument("--dynamics", choices=("quadrotor", "point_mass"), default="quadrotor",
                   help="the vehicle's motion model (default: the 6-DOF quadrotor of model/vehicle.py)")
    p.add_argument("--duration-s", type=float, help="stop after this long (default: until Ctrl-C)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_sitl)

    p = sub.add_parser("replay-tlog", help="rebuild the flown trace and summary from a .tlog")
    p.add_argument("file", help="a .tlog written by `ebca stream --tlog`")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--spec", help="the spec, if the recording does not name it")
    p.add_argument("--no-plots", action="store_true", help="write no PNGs")
    p.set_defaults(func=cmd_replay_tlog)


def _check_probability(name: str, x: float) -> None:
    from ebca.model.spec import SpecError

    if not 0.0 <= x <= 1.0:
        raise SpecError(f"--{name}", name, "a probability in [0, 1]", x)


_NET_SCHEMES = ("udpin", "udpout", "udp", "udpbcast", "tcp", "tcpin")


def check_mavlink_url(option: str, url: str | None) -> None:
    """A pymavlink URL, checked before the work: SCHEME:HOST:PORT with a known network scheme and
    a port in 1..65535, or a serial device path (pymavlink's own parse crashed on `bogus://`)."""
    if url is None:
        return
    from ebca.model.spec import SpecError

    scheme, _, rest = url.partition(":")
    if scheme in _NET_SCHEMES:
        host, _, port = rest.rpartition(":")
        if host and port.isdigit() and 1 <= int(port) <= 65535:
            return
    elif not rest and url.startswith("/"):  # a serial device (/dev/ttyACM0)
        return
    elif scheme.startswith("/") and rest.isdigit():  # a serial device with its baud rate
        return
    raise SpecError(option, "URL", f"SCHEME:HOST:PORT with SCHEME one of {', '.join(_NET_SCHEMES)} and a "
                    "port in 1..65535 (e.g. udpin:127.0.0.1:14540), or a serial device path", url)


def _check_tlog_path(tlog: str | None, out: str) -> None:
    """--tlog names a file to create before the flight: in an existing folder, or directly in
    --out (created for the run, as in `--out out/stream --tlog out/stream/run.tlog`); a missing
    folder was found only after the handshake, the stream's recording then lost."""
    if tlog is None:
        return
    from ebca.model.outputs import OWNED_FILES

    from ebca.cli import _path_error, _same_path, output_file

    p = Path(tlog)
    if _same_path(p.absolute().parent, Path(out).absolute()) and p.name in OWNED_FILES:
        raise _path_error("--tlog", tlog, f"names a file the run writes into --out ({p.name}); expected "
                          "another name, e.g. run.tlog")
    if not Path(out).exists() and _same_path(p.absolute().parent, Path(out).absolute()):
        if p.name in ("", ".", ".."):
            raise _path_error("--tlog", tlog, "is a folder; expected a file name")
        return
    output_file(tlog, "--tlog")


# PX4 takes OFFBOARD only from a setpoint stream of >= 2 Hz (autopilot-facts.md; the built-in
# vehicle counts a gap over 0.5 s as no stream), ArduPilot's position targets have no rate
PX4_MIN_RATE_HZ = 2.0
MAX_HEARTBEAT_TIMEOUT_S = 60.0
MAX_LOOKAHEAD_S = 60.0
MAX_ORIGIN_TIMEOUT_S = 600.0


def _check_stream_numbers(args: argparse.Namespace) -> None:
    """The stream's numbers, before connecting. A NaN passed every `x < bound` check: a NaN
    --heartbeat-timeout-s turned the lost-vehicle fail-safe off, a NaN --lookahead-s hung the
    planner; a system id outside MAVLink's 1..255 was waited for in vain; PX4 refused a 1 Hz
    stream's OFFBOARD only after the handshake."""
    import math

    from ebca.model.spec import SpecError

    px4 = "px4" in (args.autopilot, args.leader_autopilot if args.leader_connect else None)
    lo = PX4_MIN_RATE_HZ if px4 else 1.0
    if not (math.isfinite(args.rate_hz) and lo <= args.rate_hz <= 500.0):
        why = " (PX4 takes OFFBOARD only from a stream of >= 2 Hz)" if px4 else ""
        raise SpecError("--rate-hz", "rate_hz", f"a rate in [{lo:g}, 500] Hz{why}", args.rate_hz)
    if not (math.isfinite(args.lookahead_s) and 0.0 <= args.lookahead_s <= MAX_LOOKAHEAD_S):
        raise SpecError("--lookahead-s", "lookahead_s", f"a number of seconds in [0, {MAX_LOOKAHEAD_S:g}]",
                        args.lookahead_s)
    hb = args.heartbeat_timeout_s
    if not (math.isfinite(hb) and 1.0 < hb <= MAX_HEARTBEAT_TIMEOUT_S):
        raise SpecError("--heartbeat-timeout-s", "heartbeat_timeout_s", "a number of seconds in (1, "
                        f"{MAX_HEARTBEAT_TIMEOUT_S:g}] (autopilots send HEARTBEAT at 1 Hz)", hb)
    ot = args.origin_timeout_s
    if not (math.isfinite(ot) and 0.0 < ot <= MAX_ORIGIN_TIMEOUT_S):
        raise SpecError("--origin-timeout-s", "origin_timeout_s", f"a number of seconds in (0, "
                        f"{MAX_ORIGIN_TIMEOUT_S:g}]", ot)
    if args.ekf_origin is not None and "ardupilot" not in (
            args.autopilot, args.leader_autopilot if args.leader_connect else None):
        raise SpecError("--ekf-origin", "ekf_origin", "used with --autopilot ardupilot (PX4 flies OFFBOARD "
                        "on its local position without a global origin)", args.ekf_origin)
    if args.ekf_origin is not None:
        from .ardupilot import parse_origin

        parse_origin(args.ekf_origin)  # (exit 2 on a bad one, before connecting)
    for option in ("target_system", "leader_target_system"):
        sysid = getattr(args, option)
        if sysid is not None and not 1 <= sysid <= 255:
            raise SpecError("--" + option.replace("_", "-"), option, "a MAVLink system id in 1..255", sysid)


def cmd_stream(args: argparse.Namespace) -> int:
    import dataclasses
    import time

    from ebca.model.spec import SpecError

    from ebca.cli import _load, _print_summary

    from .ardupilot import parse_origin
    from .mission import MissionConfig, autopilot_rules, run_mission, write_mission_outputs
    from .monitor import parse_geofence
    from .signing import load_key

    spec = _load(args.spec, args.method)
    check_mavlink_url("--connect", args.connect)
    check_mavlink_url("--leader-connect", args.leader_connect)
    from ebca.cli import output_folder

    output_folder(args.out)  # (a file or an unwritable folder: exit 2 before connecting)
    _check_tlog_path(args.tlog, args.out)
    if args.horizon_s is not None:
        if not args.horizon_s > 0:
            raise SpecError("--horizon-s", "horizon_s", "a positive number", args.horizon_s)
        spec = dataclasses.replace(spec, horizon_s=min(args.horizon_s, spec.horizon_s))
    _check_stream_numbers(args)
    cfg = MissionConfig(
        spec=spec, url=args.connect or autopilot_rules(args.autopilot).default_url(0),
        autopilot=args.autopilot, rate_hz=args.rate_hz, lookahead_s=args.lookahead_s, on_exit=args.on_exit,
        heartbeat_timeout_s=args.heartbeat_timeout_s,
        geofence=parse_geofence(args.geofence_m) if args.geofence_m else None,
        tlog=Path(args.tlog) if args.tlog else None,
        signing_key=load_key(Path(args.signing_key)) if args.signing_key else None,
        stall_at_s=args.inject_stall_at_s, system_id=args.target_system, leader_url=args.leader_connect,
        leader_autopilot=args.leader_autopilot, leader_system_id=args.leader_target_system,
        realtime=not args.no_realtime, live=None if args.quiet else print,
        ekf_origin=parse_origin(args.ekf_origin) if args.ekf_origin else None,
        origin_timeout_s=args.origin_timeout_s)
    from ebca.cli import _prepare_run_folder

    # an earlier run's files cleared and named now, before the flight (a link that fails
    # leaves no folder behind: write_mission_outputs creates it, TlogWriter the tlog's)
    out = _prepare_run_folder(args.out)
    t_start = time.perf_counter()
    try:
        with _sigterm_as_interrupt():
            result = run_mission(cfg)
    except KeyboardInterrupt:
        print("ebca stream: interrupted before the mission started", file=sys.stderr)
        return 130
    print(f"ebca stream: {result.message} (exit {result.exit_code})")
    if result.run is None and result.stream is None:
        return result.exit_code
    summary = write_mission_outputs(result, out, plots=not args.no_plots)
    if result.run is not None:
        from ebca.model.outputs import Summary

        _print_summary(Summary(summary), time.perf_counter() - t_start, out)  # (handshake to landing)
        b = summary["bridge"]
        if b.get("judged_to_s") is not None and b["judged_to_s"] < b.get("horizon_s", b["judged_to_s"]):
            print(f"judged over the flown 0-{b['judged_to_s']:.2f} s of the {b['horizon_s']:g} s horizon: "
                  "the mission or the vehicle's reports ended there, nothing is known of the vehicle after")
        print(f"tracking error flown (beside the plan's departures above, not one): max "
              f"{b['tracking_error_m']['max']:.3f} m, p95 {b['tracking_error_m']['p95']:.3f} m, rms "
              f"{b['tracking_error_m']['rms']:.3f} m; period sd {b['period_ms']['sd']:.3f} ms, p99 "
              f"{b['period_ms']['p99']:.2f} ms; decision->wire p99 {b['decision_to_wire_ms']['p99']:.3f} ms")
        pred, lead = b.get("prediction", {}).get("follower"), b.get("event_lead_s", {}).get("min")
        if pred is not None:  # the flight's own timing: what its decisions read, how early they came
            print(f"predictions: the reports {pred['horizon_s']:g} s before their model time "
                  f"({pred['at_newest_report']} of {pred['predictions']} at the newest report instead)"
                  + ("" if lead is None else f"; least e1/e2 lead over the wall clock {lead:+.2f} s"))
        if result.exit_code == 0 and args.fail_on_violation and not summary["collision_free"]:
            return 1
    return result.exit_code


@contextlib.contextmanager
def _sigterm_as_interrupt():
    """While a mission flies, SIGTERM stops it as Ctrl-C does (hold, LOITER/LAND, exit 130)."""
    import signal
    import threading

    from .mission import Terminated

    if threading.current_thread() is not threading.main_thread():
        yield  # signal handlers can only be set from the main thread
        return

    def on_term(signum, frame):  # noqa: ARG001 - the signal module's signature
        raise Terminated()

    previous = signal.signal(signal.SIGTERM, on_term)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


MAX_INSTANCE = 254  # system id instance + 1 <= 255


def _check_sitl_numbers(args: argparse.Namespace) -> None:
    """The built-in vehicle's numbers, before it binds a port. `--sysid 300` and `--api-port 70000`
    ended in a thread's traceback with exit 0, `--sysid 0` silently became 1, `--instance -1` gave
    system id 0 (MAVLink's broadcast), NaN or negative times ran anyway (a NaN --duration-s
    stopped at once with exit 0)."""
    import math

    from ebca.model.spec import SpecError

    if not 0 <= args.instance <= MAX_INSTANCE:
        raise SpecError("--instance", "instance", f"an instance number in 0..{MAX_INSTANCE} (system id "
                        "instance + 1 <= 255)", args.instance)
    if args.sysid is not None and not 1 <= args.sysid <= 255:
        raise SpecError("--sysid", "sysid", "a MAVLink system id in 1..255", args.sysid)
    for name in ("api_port", "listen_port", "gcs_port"):
        port = getattr(args, name)
        if port is not None and not 1 <= port <= 65535:
            raise SpecError("--" + name.replace("_", "-"), name, "a port in 1..65535", port)
    if (args.no_ekf_origin or args.gps_fix_after_s is not None) and args.autopilot != "ardupilot":
        raise SpecError("--no-ekf-origin" if args.no_ekf_origin else "--gps-fix-after-s", "autopilot",
                        "used with --autopilot ardupilot (the built-in PX4 needs no global origin)",
                        args.autopilot)
    if args.no_ekf_origin and args.gps_fix_after_s is not None:
        raise SpecError("--gps-fix-after-s", "gps_fix_after_s", "not with --no-ekf-origin (no GPS, no fix)",
                        args.gps_fix_after_s)
    for name, positive in (("delay_s", False), ("freeze_after_s", False), ("duration_s", True),
                           ("gps_fix_after_s", False)):
        x = getattr(args, name)
        if x is not None and not (math.isfinite(x) and (x > 0 if positive else x >= 0)):
            raise SpecError("--" + name.replace("_", "-"), name, "a finite number of seconds "
                            + ("> 0" if positive else ">= 0"), x)


def cmd_sitl(args: argparse.Namespace) -> int:
    import time

    from .signing import load_key
    from .sitl import SitlConfig, SitlVehicle
    from .transport import Faults

    for name in ("drop", "duplicate", "reorder"):
        _check_probability(name, getattr(args, name))
    _check_sitl_numbers(args)
    cfg = SitlConfig(args.autopilot, args.instance, args.sysid, api_port=args.api_port,
                     listen_port=args.listen_port, gcs_port=args.gcs_port,
                     faults=Faults(args.delay_s, args.drop, args.duplicate, args.reorder, args.freeze_after_s,
                                   args.seed),
                     signing_key=load_key(Path(args.signing_key)) if args.signing_key else None,
                     dynamics=args.dynamics,
                     gps_fix_after_s=None if args.no_ekf_origin else (args.gps_fix_after_s or 0.0))
    vehicle = SitlVehicle(cfg)
    where = (f"UDP 127.0.0.1:{vehicle.link.sock.getsockname()[1]} -> :{vehicle.link.remote[1]}"
             if args.autopilot == "px4" else f"TCP 127.0.0.1:{vehicle.link.server.getsockname()[1]}")
    if vehicle.gcs_link is not None:
        gcs_here = vehicle.gcs_link.sock.getsockname()[1]
        where += f"; ground station: UDP 127.0.0.1:{gcs_here} -> :{args.gcs_port}"
    if args.no_ekf_origin:
        where += "; no EKF origin (no GPS): a SET_GPS_GLOBAL_ORIGIN sets it"
    elif args.gps_fix_after_s:
        where += f"; EKF origin at its GPS fix, {args.gps_fix_after_s:g} s after the start"
    print(f"ebca sitl: {args.autopilot} vehicle, system id {vehicle.system_id}, {where} (Ctrl-C stops)",
          flush=True)
    vehicle.start()
    t_end = time.monotonic() + args.duration_s if args.duration_s else float("inf")
    try:
        while time.monotonic() < t_end:
            time.sleep(min(1.0, max(t_end - time.monotonic(), 0.0)))
            if not args.quiet:
                p = vehicle.position_enu_m()
                print(f"{vehicle.mode:>11} {'ARMED' if vehicle.armed else 'disarmed'} ENU "
                      f"{p[0]:7.2f} {p[1]:7.2f} {p[2]:6.2f}  dropped setpoints {vehicle.rules.dropped}",
                      flush=True)
    except KeyboardInterrupt:
        pass
    vehicle.stop()
    return 0


def cmd_replay_tlog(args: argparse.Namespace) -> int:
    import time

    from ebca.model.outputs import write_outputs

    from ebca.cli import _prepare_run_folder, _print_summary, output_folder

    from .replay import replay_tlog

    output_folder(args.out)  # (--out naming a file: exit 2 naming the option, before the replay)
    t0 = time.perf_counter()
    run, rec = replay_tlog(Path(args.file), args.spec)
    elapsed = time.perf_counter() - t0
    out = _prepare_run_folder(args.out)  # (after the recording is known good: says what it clears)
    summary = write_outputs(run, out, plots=not args.no_plots)
    _print_summary(summary, elapsed, out)
    print(f"{len(rec.reports)} position reports, {len(rec.setpoints)} setpoints in {args.file}")
    recorded = rec.notes.get("horizon")
    if recorded is not None and run.spec.horizon_s < float(recorded):
        print(f"judged over the recorded 0-{run.spec.horizon_s:.2f} s of the {float(recorded):g} s horizon: "
              "the vehicle's reports end there")
    return 0
