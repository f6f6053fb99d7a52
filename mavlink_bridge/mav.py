"""pymavlink, loaded with MAVLink 2 selected, and the bridge's identity.

pymavlink picks its wire version process-wide from the environment variable MAVLINK20
when `mavutil` is first imported, so every bridge module imports it from here.
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"  # before the first import of mavutil (autopilot-facts)

from pymavlink import mavutil  # noqa: E402

mavlink = mavutil.mavlink

__all__ = ["mavutil", "mavlink", "BRIDGE_COMPONENT_ID", "send_heartbeat", "connect",
           "COMMAND_RESULT_NAMES"]

BRIDGE_COMPONENT_ID = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER  # 191
COMMAND_RESULT_NAMES = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED",
                        4: "FAILED", 5: "IN_PROGRESS", 6: "CANCELLED"}


def connect(url: str, source_system: int = 1, source_component: int = BRIDGE_COMPONENT_ID):
    """A pymavlink connection (``udpin:``, ``udpout:``, ``tcp:``) speaking MAVLink 2."""
    conn = mavutil.mavlink_connection(url, source_system=source_system,
                                      source_component=source_component, autoreconnect=False)
    conn.WIRE_PROTOCOL_VERSION = "2.0"
    return conn


def send_heartbeat(mav) -> None:
    """The companion's 1 Hz heartbeat: an onboard controller, not an autopilot."""
    mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                       mavlink.MAV_STATE_ACTIVE)
