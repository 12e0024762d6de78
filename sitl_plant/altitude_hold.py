"""The vertical-speed loop shared by altitude hold, land and ArduCopter's climb-rate thrust, and what a hold holds.

a_down = K_V (vz_cmd - vz), thrust = m (g - a_down) / (cos(roll) cos(pitch)), the tilt boosted as
ArduPilot's angle boost does; a hold commands vz from the altitude error, K_ALT (z_hold - z), bounded.
"""
from __future__ import annotations

import math

from sitl_plant.inner_loop import AttitudeControlledPlant
from sitl_plant.params import QuadParams

K_ALT_1_S = 1.5           # altitude error -> vertical speed command
K_VZ_1_S = 4.0            # vertical speed error -> vertical acceleration
MAX_HOLD_VZ_M_S = 2.0
MIN_TILT_FACTOR = 0.5     # the angle boost stops at 60 deg of tilt


def vertical_thrust_n(plant: AttitudeControlledPlant, quad: QuadParams, vz_cmd_down_m_s: float) -> float:
    """Collective thrust for a climb-rate command, boosted by the actual tilt (as ArduPilot's
    angle boost does): levelling from a bank keeps the lift until the vehicle is level."""
    vz = float(plant.vel_ned_m_s[2])
    a_down = K_VZ_1_S * (vz_cmd_down_m_s - vz)
    roll, pitch, _ = plant.euler_rad
    tilt = max(MIN_TILT_FACTOR, math.cos(roll) * math.cos(pitch))
    thrust = quad.mass_kg * (quad.gravity_m_s2 - a_down) / tilt
    return min(max(thrust, 0.0), quad.max_total_thrust_n)


class AltitudeHold:
    """The altitude and yaw a hold keeps, and the vertical speed that brings it back there."""

    def __init__(self) -> None:
        self.z_m, self.yaw_rad = 0.0, 0.0

    def set(self, down_m: float, yaw_rad: float) -> None:
        """Hold this height (NED down) and yaw."""
        self.z_m, self.yaw_rad = down_m, yaw_rad

    def capture(self, plant: AttitudeControlledPlant) -> None:
        """Hold where the vehicle is now."""
        self.set(float(plant.pos_ned_m[2]), float(plant.euler_rad[2]))

    def vz_cmd_down_m_s(self, plant: AttitudeControlledPlant) -> float:
        """The vertical speed (down) that returns to the held height, bounded."""
        z = float(plant.pos_ned_m[2])
        return max(-MAX_HOLD_VZ_M_S, min(MAX_HOLD_VZ_M_S, K_ALT_1_S * (self.z_m - z)))
