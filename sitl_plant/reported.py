"""What the simulated vehicle tells its ground station: announcements, and the reported state (with its noise)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from protocol.frames import euler_to_quaternion
from sitl_plant.disturbances import MeasurementNoise
from sitl_plant.inner_loop import AttitudeControlledPlant
from sitl_plant.wander import WanderGenerator


@dataclass(frozen=True)
class StatusText:
    """A message for the GCS (MAV_SEVERITY_*, text <= 50 chars preferred)."""

    severity: int
    text: str


@dataclass(frozen=True)
class Reported:
    """The state as telemetry reports it at one tick (with measurement noise if configured)."""

    tick: int
    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    euler_rad: np.ndarray
    q_wxyz: np.ndarray
    omega_frd_rad_s: np.ndarray


class StateReporter:
    """The state as telemetry reports it: measurement noise drawn once per tick (every message of a
    tick reports the same draw) and, with --calibrated, a real EKF's velocity bias and height scale (the
    reported down is the true one times ``height_scale``, the reported velocity is not scaled: ArduCopter's
    EKF height ran 0.8-1.3 % ahead of the truth over a 10 m climb while its vertical velocity did not) and
    its slow wander on the reported position (``wander``, sitl_plant/wander.py; the velocity is left alone: the
    ground station takes the low frequencies of its velocity from the position)."""

    def __init__(self, noise: MeasurementNoise, velocity_bias_ned_m_s: ArrayLike, height_scale: float = 1.0,
                 wander: WanderGenerator | None = None) -> None:
        self._noise = noise.generator() if noise.active else None
        self._height_scale = height_scale
        self._wander = wander
        bias = np.asarray(velocity_bias_ned_m_s, dtype=float)
        self._velocity_bias = bias if bias.any() else None
        self._last: Reported | None = None

    def at(self, tick: int, plant: AttitudeControlledPlant, airborne: bool = True) -> Reported:
        """What is reported at this tick of this plant (``airborne``: the wander moves)."""
        r = self._last
        if r is not None and r.tick == tick:
            return r
        pos, vel, euler, q = plant.pos_ned_m, plant.vel_ned_m_s, plant.euler_rad, plant.q_wxyz
        if self._height_scale != 1.0:
            pos = np.array([pos[0], pos[1], pos[2] * self._height_scale])
        if self._wander is not None:                                 # --calibrated: the EKF's slow wander
            pos = pos + self._wander.at(tick, airborne)
        if self._noise is not None:
            pos = self._noise.position_ned_m(pos)
            euler = self._noise.euler_rad(euler)
            q = np.array(euler_to_quaternion(*(float(v) for v in euler)))
            vel = self._noise.velocity_ned_m_s(vel)
        if self._velocity_bias is not None:                          # --calibrated: the EKF's bias
            vel = vel + self._velocity_bias
        r = Reported(tick, pos, vel, euler, q, plant.omega_frd_rad_s)
        self._last = r
        return r
