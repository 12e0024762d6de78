"""The learner seam: what both the in-process runner and the MAVLink ground station drive."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from protocol.summary import IterationSummary
from protocol.types import AttitudeThrustTarget, VehicleState

from .memory import IterationMemory


@dataclass(frozen=True)
class IterationOutcome:
    """What a finished (or aborted) iteration leaves: its summary and its samples."""

    summary: IterationSummary
    t_s: NDArray[np.float64]
    pos_m: NDArray[np.float64]        # (N, 3) thesis frame, Z up
    pos_d_m: NDArray[np.float64]      # (N, 3)
    angles_rad: NDArray[np.float64]   # (N, 3) roll, pitch, yaw
    errors: dict[str, NDArray[np.float64]]


class Learner(Protocol):
    """An iterative learner flying one mission on a fixed grid.

    Per iteration: ``begin_iteration()``; then for i = 0..N-1, ``setpoint(i, state)`` with the
    vehicle state measured at grid time t_i; then ``end_iteration(wall_time_s)``, or
    ``abort_iteration(reason)`` which leaves the memory untouched.
    """

    @property
    def grid_t_s(self) -> NDArray[np.float64]: ...

    @property
    def memory(self) -> IterationMemory: ...

    def begin_iteration(self) -> int: ...

    def setpoint(self, i: int, state: VehicleState) -> AttitudeThrustTarget: ...

    def end_iteration(self, wall_time_s: float) -> IterationOutcome: ...

    def abort_iteration(self, reason: str) -> None: ...
