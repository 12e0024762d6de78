"""The vehicle-profile seam: how the ground station arms, enters its setpoint mode, normalizes thrust,
brings a vehicle to a mission's initial state and stops it, per autopilot.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from protocol.types import VehicleState

from ..link import Stepper, VehicleLink


@dataclass(frozen=True)
class ThrustModel:
    """Specific thrust (m/s^2, hover = g) -> SET_ATTITUDE_TARGET thrust (0..1 of the maximum).

    thrust_norm = hover_thrust_norm * a / g: at hover the vehicle's own hover thrust, scaled
    linearly to its maximum (thrust = 1), so a_max = g / hover_thrust_norm.
    """

    hover_thrust_norm: float
    gravity_m_s2: float = 9.81

    def __post_init__(self) -> None:
        if not (math.isfinite(self.hover_thrust_norm) and 0.05 <= self.hover_thrust_norm <= 0.95):
            raise ValueError(f"hover thrust {self.hover_thrust_norm!r} is not a plausible normalized thrust (0.05..0.95)")

    @property
    def max_specific_thrust_m_s2(self) -> float:
        return self.gravity_m_s2 / self.hover_thrust_norm

    def normalized(self, specific_thrust_m_s2: float) -> float:
        return min(max(self.hover_thrust_norm * specific_thrust_m_s2 / self.gravity_m_s2, 0.0), 1.0)


@dataclass(frozen=True)
class SettleCriterion:
    """When a vehicle that has no reset counts as back at the initial state.

    Settled: within ``position_tol_m`` of the initial position, speed below ``speed_tol_m_s``
    and roll and pitch below ``tilt_tol_rad``, continuously for ``hold_s``; give up (error)
    after ``timeout_s``. Defaults: 3 mm, 1 cm/s, 2 deg, for 0.5 s, within 30 s. The position
    tolerance is a floor under every iteration's max error (the error at t = 0 cannot be learned
    away), so it sits below the learning target; a vehicle whose position estimate is noisier
    than that needs a looser [settle] in the config, and its floor rises with it.
    """

    position_tol_m: float = 0.003
    speed_tol_m_s: float = 0.01
    tilt_tol_rad: float = math.radians(2.0)
    hold_s: float = 0.5
    timeout_s: float = 30.0

    def holds(self, state: VehicleState, target_ned_m: NDArray[np.float64]) -> bool:
        pos = np.array([state.north_m, state.east_m, state.down_m])
        vel = np.array([state.vn_m_s, state.ve_m_s, state.vd_m_s])
        return (float(np.linalg.norm(pos - target_ned_m)) <= self.position_tol_m
                and float(np.linalg.norm(vel)) <= self.speed_tol_m_s
                and max(abs(state.roll_rad), abs(state.pitch_rad)) <= self.tilt_tol_rad)


class VehicleProfile(Protocol):
    """One autopilot as the fly runner sees it."""

    name: str
    thrust: ThrustModel

    @property
    def lockstep(self) -> bool:
        """True when the vehicle advances one control period per setpoint (simulation only)."""
        ...

    def prepare(self, link: VehicleLink, control_rate_hz: float) -> None:
        """Read hover thrust and whatever else is needed; set the message intervals."""
        ...

    def make_stepper(self, link: VehicleLink, control_rate_hz: float) -> Stepper: ...

    def start(self, link: VehicleLink, stepper: Stepper, initial_ned_m: NDArray[np.float64], yaw_rad: float) -> None:
        """Arm and enter the setpoint mode; CommandRefused carries the vehicle's reason."""
        ...

    def to_initial_state(self, link: VehicleLink, stepper: Stepper, initial_ned_m: NDArray[np.float64],
                         yaw_rad: float) -> VehicleState:
        """Bring the vehicle to rest at the initial state; returns the state at mission time 0."""
        ...

    def hover(self, link: VehicleLink, stepper: Stepper, duration_s: float) -> None:
        """Level and hover where it is (after an abort)."""
        ...

    def stop(self, link: VehicleLink, stepper: Stepper | None, land: bool) -> None:
        """End of run or abort: never leave it armed without setpoints (land, or hand over to a hold mode)."""
        ...
