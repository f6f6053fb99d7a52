"""SET_POSITION_TARGET_LOCAL_NED: type masks, the packet, and what an autopilot accepts.

A type-mask bit set means "ignore this field" (MAVLink POSITION_TARGET_TYPEMASK). The
bridge sends position + velocity + acceleration (mask 3072 = yaw and yaw rate ignored),
the family PX4 documents with 3576 (position), 3527 (velocity) and 3520 (position and
velocity). A setpoint with every field ignored, with the FORCE bit, with a NaN in a
used field or in a frame the autopilot does not support is dropped by the autopilot,
so the bridge checks every packet with `rejection_reason` before it leaves.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .mav import mavlink

__all__ = ["Setpoint", "MASK_POS", "MASK_VEL", "MASK_POS_VEL", "MASK_POS_VEL_ACC",
           "rejection_reason", "ardupilot_rejection_reason", "send_setpoint", "from_message", "PX4_FRAMES",
           "ARDUPILOT_FRAMES"]

_X, _Y, _Z = 1, 2, 4
_VX, _VY, _VZ = 8, 16, 32
_AX, _AY, _AZ = 64, 128, 256
FORCE = 512
YAW, YAW_RATE = 1024, 2048
POS_BITS, VEL_BITS, ACC_BITS = _X | _Y | _Z, _VX | _VY | _VZ, _AX | _AY | _AZ

MASK_POS_VEL_ACC = YAW | YAW_RATE                      # 3072
MASK_POS_VEL = MASK_POS_VEL_ACC | ACC_BITS             # 3520
MASK_POS = MASK_POS_VEL | VEL_BITS                     # 3576
MASK_VEL = MASK_POS_VEL_ACC | ACC_BITS | POS_BITS      # 3527

PX4_FRAMES = frozenset({mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_NED})
ARDUPILOT_FRAMES = frozenset({mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_OFFSET_NED,
                              mavlink.MAV_FRAME_BODY_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED})


@dataclass(frozen=True)
class Setpoint:
    """A local NED target (m, m/s, m/s^2); the mask says which fields are used."""

    position_ned_m: tuple[float, float, float]
    velocity_ned_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    accel_ned_mps2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    type_mask: int = MASK_POS_VEL_ACC
    frame: int = mavlink.MAV_FRAME_LOCAL_NED
    yaw_ned_rad: float = 0.0  # used only where the mask clears YAW (the bridge's 3072 ignores it)

    @staticmethod
    def full(p, v, a) -> Setpoint:
        return Setpoint(tuple(map(float, p)), tuple(map(float, v)), tuple(map(float, a)))

    def uses(self, bits: int) -> bool:
        return (self.type_mask & bits) != bits  # some field of the group is used


def rejection_reason(sp: Setpoint, frames: frozenset[int] = PX4_FRAMES) -> str | None:
    """Why an autopilot would drop this setpoint (None: it is accepted)."""
    if sp.frame not in frames:
        return f"frame {sp.frame} not supported"
    if sp.type_mask & ~0xFFF:
        return f"type_mask {sp.type_mask} has undefined bits"
    if sp.type_mask & FORCE:
        return "FORCE bit set (acceleration as force is not supported)"
    groups = ((POS_BITS, sp.position_ned_m), (VEL_BITS, sp.velocity_ned_mps), (ACC_BITS, sp.accel_ned_mps2))
    if not any(sp.uses(bits) for bits, _ in groups):
        return "every position, velocity and acceleration field ignored"
    values = (*sp.position_ned_m, *sp.velocity_ned_mps, *sp.accel_ned_mps2)
    for k, x in enumerate(values):  # bits 0..8 in the order x y z vx vy vz ax ay az
        if not sp.type_mask & (1 << k) and not math.isfinite(x):
            return "a used field is not a finite number"
    if not sp.type_mask & YAW and not math.isfinite(sp.yaw_ned_rad):
        return "a used field is not a finite number"
    return None


def ardupilot_rejection_reason(sp: Setpoint) -> str | None:
    """Why ArduCopter's GUIDED mode would not take this setpoint (None: it does).

    ArduCopter 4.1+ (GCS_Mavlink.cpp, SET_POSITION_TARGET_LOCAL_NED) ignores a whole group when
    *any* of its bits is set, takes position + velocity (+ acceleration), velocity (+ acceleration),
    acceleration alone or position alone, and answers every other input (another frame, position
    with acceleration but no velocity, every group ignored) by stopping: mode_guided.init(), a brake
    to hover. It does not read the FORCE bit. A used field that is not finite is refused here too."""
    if sp.frame not in ARDUPILOT_FRAMES:
        return f"frame {sp.frame} not supported"
    pos, vel, acc = (not sp.type_mask & bits for bits in (POS_BITS, VEL_BITS, ACC_BITS))
    if not (vel or (acc and not pos) or (pos and not acc)):
        return "no position/velocity/acceleration combination ArduCopter takes"
    used = [v for flag, v in ((pos, sp.position_ned_m), (vel, sp.velocity_ned_mps), (acc, sp.accel_ned_mps2))
            if flag]
    if not all(math.isfinite(x) for v in used for x in v):
        return "a used field is not a finite number"
    return None


def send_setpoint(mav, target_system: int, target_component: int, sp: Setpoint, time_boot_ms: int) -> None:
    (x, y, z), (vx, vy, vz), (ax, ay, az) = sp.position_ned_m, sp.velocity_ned_mps, sp.accel_ned_mps2
    mav.set_position_target_local_ned_send(time_boot_ms & 0xFFFFFFFF, target_system, target_component,
                                           sp.frame, sp.type_mask, x, y, z, vx, vy, vz, ax, ay, az,
                                           sp.yaw_ned_rad, 0.0)


def from_message(msg) -> Setpoint:
    """A SET_POSITION_TARGET_LOCAL_NED or POSITION_TARGET_LOCAL_NED message as a Setpoint."""
    return Setpoint((msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz), (msg.afx, msg.afy, msg.afz),
                    int(msg.type_mask), int(msg.coordinate_frame), float(msg.yaw))


def as_arrays(sp: Setpoint) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return (np.asarray(sp.position_ned_m), np.asarray(sp.velocity_ned_mps), np.asarray(sp.accel_ned_mps2))
