"""Value types that cross the seam between the learner and any vehicle, in NED/FRD and SI."""
from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


def vec3(values: Iterable[float]) -> tuple[float, float, float]:
    """Three floats from any 3-vector (sequence or array); another length raises ValueError."""
    x, y, z = (float(v) for v in values)
    return (x, y, z)


@dataclass(frozen=True)
class VehicleState:
    """What a vehicle reports, as the learner needs it (LOCAL_POSITION_NED + ATTITUDE)."""

    t_s: float
    north_m: float
    east_m: float
    down_m: float
    vn_m_s: float
    ve_m_s: float
    vd_m_s: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    rollspeed_rad_s: float
    pitchspeed_rad_s: float
    yawspeed_rad_s: float

    def pos_ned_m(self) -> NDArray[np.float64]:
        """(north, east, down) in m, as an array."""
        return np.array([self.north_m, self.east_m, self.down_m])

    def vel_ned_m_s(self) -> NDArray[np.float64]:
        """(vn, ve, vd) in m/s, as an array."""
        return np.array([self.vn_m_s, self.ve_m_s, self.vd_m_s])


@dataclass(frozen=True)
class AttitudeThrustTarget:
    """An attitude+thrust setpoint before a vehicle profile normalizes the thrust.

    ``specific_thrust_m_s2`` is the collective thrust divided by mass (hover = g).
    Body rates are FRD, in rad/s (SET_ATTITUDE_TARGET's body_*_rate).
    """

    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    roll_rate_rad_s: float
    pitch_rate_rad_s: float
    yaw_rate_rad_s: float
    specific_thrust_m_s2: float
