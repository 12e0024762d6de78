"""The trajectory seam: what a mission gives the learner and the plant (thesis frame, Z up)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class TrajectorySample:
    """Desired states at times ``t_s``: X north, Y east, Z up (eq. 4.74 ordering), yaw in rad."""

    t_s: FloatArray
    pos_m: FloatArray
    vel_m_s: FloatArray
    acc_m_s2: FloatArray
    yaw_rad: FloatArray

    def __post_init__(self) -> None:
        n = self.t_s.shape[0]
        if self.t_s.shape != (n,) or self.yaw_rad.shape != (n,):
            raise ValueError(f"t_s and yaw_rad must have shape ({n},), got {self.t_s.shape} and {self.yaw_rad.shape}")
        for name in ("pos_m", "vel_m_s", "acc_m_s2"):
            arr = getattr(self, name)
            if arr.shape != (n, 3):
                raise ValueError(f"{name} must have shape ({n}, 3), got {arr.shape}")

    def __len__(self) -> int:
        return int(self.t_s.shape[0])


@runtime_checkable
class Trajectory(Protocol):
    """A desired path on [0, duration_s]; outside it, the end values hold (vel = acc = 0)."""

    @property
    def name(self) -> str: ...

    @property
    def duration_s(self) -> float: ...

    @property
    def initial_pos_m(self) -> FloatArray:
        """Position at t = 0, shape (3,); the vehicle starts there at rest."""
        ...

    def sample(self, t_s: FloatArray) -> TrajectorySample: ...


def time_grid(duration_s: float, dt_s: float) -> FloatArray:
    """The listing's grid ``0:samp:duration`` (both ends included), robust to float round-off."""
    if not (np.isfinite(duration_s) and duration_s > 0):
        raise ValueError(f"duration_s must be finite and > 0, got {duration_s}")
    if not (np.isfinite(dt_s) and dt_s > 0):
        raise ValueError(f"dt_s must be finite and > 0, got {dt_s}")
    n = int(np.floor(duration_s / dt_s + 1e-9))
    return np.arange(n + 1, dtype=float) * dt_s


def sample_on_grid(trajectory: Trajectory, dt_s: float) -> TrajectorySample:
    """Sample ``trajectory`` at ``time_grid(trajectory.duration_s, dt_s)``."""
    return trajectory.sample(time_grid(trajectory.duration_s, dt_s))


def as_times(t_s: FloatArray | float) -> FloatArray:
    """Validate a time argument: 1-D, finite, float."""
    t = np.atleast_1d(np.asarray(t_s, dtype=float))
    if t.ndim != 1:
        raise ValueError(f"t_s must be 1-D, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ValueError("t_s contains NaN or inf")
    return t
