"""ENU (the model) <-> NED (the MAVLink wire): the only place the axes are swapped.

ENU (x east, y north, z up) and NED (x north, y east, z down) differ by the involution
(a, b, c) -> (b, a, -c), applied alike to positions, velocities and accelerations.
A vehicle's local frame is placed in the model frame by an offset (ENU, metres).
Headings: ENU yaw is counted from east, counter-clockwise; NED yaw (MAVLink's ``yaw``) from
north, clockwise; each is pi/2 minus the other (the same involution), wrapped to [-pi, pi).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["enu_to_ned", "ned_to_enu", "enu_yaw_to_ned", "ned_yaw_to_enu", "LocalFrame"]

_SWAP = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def enu_to_ned(v) -> np.ndarray:
    """A vector (or an (n, 3) array of vectors) from ENU to NED."""
    return np.asarray(v, dtype=float) @ _SWAP.T


def ned_to_enu(v) -> np.ndarray:
    """A vector (or an (n, 3) array) from NED to ENU (the same involution)."""
    return np.asarray(v, dtype=float) @ _SWAP.T


def enu_yaw_to_ned(yaw_enu_rad: float) -> float:
    """A heading from ENU (from east, counter-clockwise) to NED (from north, clockwise), rad."""
    return (math.pi / 2 - float(yaw_enu_rad) + math.pi) % (2 * math.pi) - math.pi


def ned_yaw_to_enu(yaw_ned_rad: float) -> float:
    """A heading from NED to ENU (the same involution), rad in [-pi, pi)."""
    return enu_yaw_to_ned(yaw_ned_rad)


@dataclass(frozen=True)
class LocalFrame:
    """Where a vehicle's local NED origin sits in the model's ENU frame.

    model_enu = ned_to_enu(local_ned) + offset_enu_m. Velocities and accelerations
    only swap axes (the frames do not move relative to each other)."""

    offset_enu_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def to_model(self, local_ned_m) -> np.ndarray:
        return ned_to_enu(local_ned_m) + np.asarray(self.offset_enu_m)

    def to_local(self, model_enu_m) -> np.ndarray:
        return enu_to_ned(np.asarray(model_enu_m, dtype=float) - np.asarray(self.offset_enu_m))

    @staticmethod
    def placing(model_start_enu_m, vehicle_ned_m) -> LocalFrame:
        """The frame that puts the vehicle's horizontal position at the model's start.

        Height is not shifted: the model's z is the height above the vehicle's local
        origin (its home), so a vehicle on the ground climbs to the spec's start height."""
        here = ned_to_enu(vehicle_ned_m)
        start = np.asarray(model_start_enu_m, dtype=float)
        return LocalFrame((float(start[0] - here[0]), float(start[1] - here[1]), 0.0))
