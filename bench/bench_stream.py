"""Setpoint stream timing at 50 Hz: the bridge's absolute-deadline loop beside a naive sleep loop.

Prints, for each loop over --seconds (default 60): period mean / sd / p99 / max and, for the
bridge's loop, the time from the setpoint decision (sampling the C^4 plan, the runtime
monitor) to the packet leaving the socket (p50 / p99 / max). Both loops send real
SET_POSITION_TARGET_LOCAL_NED packets over loopback UDP to a sink. The planner is not in
this process: `ebca stream` prints the same figures for a mission with the automaton running
beside the stream. Last, an injected planner failure: how soon the hold is on the wire.
Figures depend on the machine's load: say how loaded it was.

    python bench/bench_stream.py [--seconds 60] [--rate-hz 50]
"""

from __future__ import annotations

import argparse
import os
import socket
import threading
import time

import numpy as np
from ebca.mavlink_bridge.frames import LocalFrame
from ebca.mavlink_bridge.mav import mavlink
from ebca.mavlink_bridge.monitor import RuntimeMonitor
from ebca.mavlink_bridge.setpoint import PX4_FRAMES, Setpoint, send_setpoint
from ebca.mavlink_bridge.stream import SetpointStream
from ebca.model.trajectory import StraightWithStop


class _UdpFile:
    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.addr = ("127.0.0.1", port)

    def write(self, buf: bytes) -> None:
        self.sock.sendto(buf, self.addr)


class _View:
    system_id, component_id, position_ned_m = 1, 1, np.zeros(3)


class _Link:
    """The part of mavlink_bridge.link.Link the stream uses, sending to a UDP sink."""

    def __init__(self, port: int) -> None:
        self.mav = mavlink.MAVLink(_UdpFile(port), srcSystem=1, srcComponent=191)
        self.lock = threading.Lock()
        self.view = _View()

    def send(self, fn, *args) -> None:
        with self.lock:
            fn(*args)


def _sink() -> tuple[socket.socket, threading.Event]:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.2)
    stop = threading.Event()

    def drain() -> None:
        while not stop.is_set():
            try:
                s.recv(65535)
            except TimeoutError:
                pass

    threading.Thread(target=drain, daemon=True).start()
    return s, stop


def _row(name: str, periods_ms: np.ndarray, lat_ms: np.ndarray | None = None,
         late_ms: np.ndarray | None = None, decide_ms: np.ndarray | None = None) -> str:
    text = (f"{name:<40} n={len(periods_ms):5d}  period mean {periods_ms.mean():7.3f} ms  sd "
            f"{periods_ms.std():6.3f}  p99 {np.percentile(periods_ms, 99):7.3f}  max {periods_ms.max():7.3f}")
    if lat_ms is not None:
        text += (f"\n{'':40} decision->wire p50 {np.percentile(lat_ms, 50):.3f} p99 "
                 f"{np.percentile(lat_ms, 99):.3f} max {lat_ms.max():.3f} ms; past the deadline p50 "
                 f"{np.percentile(late_ms, 50):.3f} p99 {np.percentile(late_ms, 99):.3f} "
                 f"max {late_ms.max():.3f} ms; deciding (plan sample + monitor) p50 "
                 f"{np.percentile(decide_ms, 50):.3f} p99 {np.percentile(decide_ms, 99):.3f} ms")
    return text


def naive(seconds: float, rate_hz: float, port: int) -> np.ndarray:
    link = _Link(port)
    period = 1.0 / rate_hz
    sent = []
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        time.sleep(period)
        send_setpoint(link.mav, 1, 1, Setpoint((0.0, 0.0, -1.0)), 0)
        sent.append(time.monotonic())
    return np.diff(sent) * 1e3


def bridge(seconds: float, rate_hz: float, port: int, realtime: bool):
    link = _Link(port)
    plan = StraightWithStop(np.array([0.0, 2.2, 1.0]), np.array([2.5, 6.53, 1.0]), 0.5, 2.0)
    stream = SetpointStream(link, PX4_FRAMES, LocalFrame((0.0, 2.2, 0.0)), rate_hz, 14.0, say=lambda m: None,
                            realtime=realtime)
    t0 = time.monotonic()
    stream.source = lambda now: (plan.position(now - t0), plan.velocity(now - t0),
                                 plan.acceleration(now - t0))
    stream.monitor = RuntimeMonitor(1.2, 14.0, 0.6)
    stream.model_time = lambda now: now - t0
    stream.sending.set()
    stream.start()
    time.sleep(seconds)
    stream.stop()
    sent = np.array(stream.stats.sent_s)
    st = stream.stats
    return (np.diff(sent) * 1e3, np.array(st.latency_s) * 1e3, np.array(st.lateness_s) * 1e3,
            np.array(st.decide_s) * 1e3, st.skipped_ticks, st.scheduler)


def planner_failure(rate_hz: float, port: int, fail_after_s: float = 1.0) -> str:
    """The plan source raises after fail_after_s (an injected planner failure): when the first held
    setpoint left, how long the brake took, and whether the stream kept its period through it."""
    link = _Link(port)
    plan = StraightWithStop(np.array([0.0, 2.2, 1.0]), np.array([2.5, 6.53, 1.0]), 0.5, 2.0)
    stream = SetpointStream(link, PX4_FRAMES, LocalFrame((0.0, 2.2, 0.0)), rate_hz, 14.0, say=lambda m: None,
                            realtime=False)
    t0 = time.monotonic()

    def source(now: float):
        if now - t0 > fail_after_s:
            raise RuntimeError("injected planner failure")
        return plan.position(now - t0), plan.velocity(now - t0), plan.acceleration(now - t0)

    stream.source, stream.model_time = source, lambda now: now - t0
    stream.sending.set()
    stream.start()
    time.sleep(fail_after_s + 1.0)
    stream.stop()
    st = stream.stats
    held = [i for i, r in enumerate(r for r in st.log if "p" in r) if r["held"]]
    first = held[0]
    after = np.diff(np.array(st.sent_s[first - 1:])) * 1e3
    return (f"{'planner raises at ' + format(fail_after_s, 'g') + ' s':<40} first held setpoint on the wire "
            f"{(st.sent_s[first] - (t0 + fail_after_s)) * 1e3:.2f} ms after the failure (the next tick), "
            f"brake {st.hold['brake_s']:.3f} s; period after it mean {after.mean():.3f} max "
            f"{after.max():.3f} ms; stream alive until stopped: {st.error is None}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--rate-hz", type=float, default=50.0)
    args = ap.parse_args()
    sink, stop = _sink()
    port = sink.getsockname()[1]
    load = os.getloadavg()
    print(f"{args.rate_hz:g} Hz for {args.seconds:g} s each; load average {load[0]:.2f} on "
          f"{os.cpu_count()} cores")
    print(_row("naive time.sleep(period) loop", naive(args.seconds, args.rate_hz, port)))
    for realtime in (False, True):
        periods, lat, late, decide, skipped, sched = bridge(args.seconds, args.rate_hz, port, realtime)
        print(_row(f"bridge stream, {sched}", periods, lat, late, decide) + f"; skipped ticks {skipped}")
    print(planner_failure(args.rate_hz, port))
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    stop.set()


if __name__ == "__main__":
    main()
