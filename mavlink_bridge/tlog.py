"""Recording (.tlog) and replay.

Format (MAVProxy's): each record is an 8-byte big-endian timestamp in microseconds
since the epoch, then the raw MAVLink packet; both directions go in, so mavlogdump.py
and MAVProxy read it. Every record is one unbuffered write, so a crash or Ctrl-C loses
at most the packet being written. The bridge adds annotation records (STATUSTEXT from
its own id, written to the file only, never sent): the spec, the frame offset and the
mission's t = 0, so a recording alone rebuilds the flown run.
"""

from __future__ import annotations

import os
import struct
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .mav import BRIDGE_COMPONENT_ID, mavlink, mavutil

__all__ = ["TlogWriter", "read_tlog", "Recording", "ANNOTATION_PREFIX"]

ANNOTATION_PREFIX = "ebca "


class TlogWriter:
    def __init__(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self.fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self.lock = threading.Lock()
        self.records = 0
        self._mav = mavlink.MAVLink(None, srcSystem=0, srcComponent=BRIDGE_COMPONENT_ID)

    def write(self, packet: bytes, t_epoch_s: float | None = None) -> None:
        t = time.time() if t_epoch_s is None else t_epoch_s
        rec = struct.pack(">Q", int(t * 1e6)) + bytes(packet)
        with self.lock:
            if self.fd >= 0:
                os.write(self.fd, rec)
                self.records += 1

    def annotate(self, text: str, system_id: int, t_epoch_s: float | None = None) -> None:
        """A STATUSTEXT record for the file only (replay reads it back)."""
        self._mav.srcSystem = system_id
        msg = mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_INFO,
                                                 (ANNOTATION_PREFIX + text).encode()[:50])
        self.write(msg.pack(self._mav), t_epoch_s)

    def close(self) -> None:
        with self.lock:
            if self.fd >= 0:
                os.close(self.fd)
                self.fd = -1


@dataclass
class Recording:
    notes: dict[str, str]
    t0_s: float | None                 # epoch seconds of the mission's t = 0
    vehicle_system: int | None
    reports: list[tuple[float, tuple[float, ...]]]  # (epoch s, x y z vx vy vz NED)
    setpoints: list[tuple[float, tuple[float, ...]]]
    messages: dict[str, int]
    leader_reports: list[tuple[float, tuple[float, ...]]] | None = None  # a leader vehicle's

    def track(self, offset_enu_m, leader: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(model t, position ENU, velocity ENU) of the vehicle's (or the leader's) reports."""
        from .frames import LocalFrame, ned_to_enu

        reports = self.leader_reports if leader else self.reports
        if not reports or self.t0_s is None:
            raise ValueError("the recording has no mission start or no position reports")
        data = np.array([r[1] for r in reports])
        ts = np.array([r[0] for r in reports]) - self.t0_s
        return ts, LocalFrame(tuple(offset_enu_m)).to_model(data[:, :3]), ned_to_enu(data[:, 3:])


def read_tlog(path: Path) -> Recording:
    """Parse a .tlog with pymavlink's own reader (the format MAVProxy writes)."""
    if not path.is_file():
        raise FileNotFoundError(2, "no such recording", str(path))
    log = mavutil.mavlink_connection(str(path), robust_parsing=True)
    notes: dict[str, str] = {}
    t0 = None
    vehicle = None
    reports, setpoints, counts = [], [], {}
    while True:
        try:
            msg = log.recv_msg()
        except (struct.error, mavlink.MAVError):
            continue
        if msg is None:
            break
        kind = msg.get_type()
        counts[kind] = counts.get(kind, 0) + 1
        ts = float(getattr(msg, "_timestamp", 0.0))
        if kind == "STATUSTEXT" and msg.get_srcComponent() == BRIDGE_COMPONENT_ID and \
                msg.text.startswith(ANNOTATION_PREFIX):
            key, _, value = msg.text[len(ANNOTATION_PREFIX):].partition("=")
            notes[key] = value
            if key == "t0":
                t0 = ts
                vehicle = int(value)
        elif kind == "LOCAL_POSITION_NED":
            reports.append((ts, (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz), msg.get_srcSystem()))
        elif kind == "SET_POSITION_TARGET_LOCAL_NED" and msg.get_srcComponent() == BRIDGE_COMPONENT_ID \
                and (vehicle is None or msg.target_system == vehicle):
            setpoints.append((ts, (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz)))
    log.close()
    lead = int(notes["leader"]) if notes.get("leader", "").isdigit() else None
    leader_reports = [(t, r) for t, r, src in reports if src == lead] if lead is not None else None
    reports = [(t, r) for t, r, src in reports if vehicle is None or src == vehicle]
    return Recording(notes, t0, vehicle, reports, setpoints, counts, leader_reports)
