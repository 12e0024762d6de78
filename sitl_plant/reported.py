"""What the simulated vehicle hands to its telemetry and its ground station: announcements and the reported state."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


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
