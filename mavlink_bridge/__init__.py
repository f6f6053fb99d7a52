"""ebca.mavlink_bridge: the link to PX4 / ArduPilot (not built yet; no issue has asked for it)."""
