"""Simulation clocks: realtime (paced to wall time, optionally N times faster) and lockstep.

Realtime: the simulation target time is ``speed * (wall - wall0)``; the server steps control
periods until it catches up, and if it falls more than ``max_lag_s`` of simulation time behind
(an overloaded machine) it lets the target slip instead of bursting. Lockstep: no target;
simulation time advances one control period per received setpoint (server.py).
"""
from __future__ import annotations

import time


class RealtimeClock:
    """Maps wall time to the simulation time the plant should have reached."""

    def __init__(self, speed: float, max_lag_s: float = 0.25) -> None:
        if speed <= 0:
            raise ValueError(f"speed must be positive, got {speed}")
        self.speed = speed
        self.max_lag_us = int(max_lag_s * 1e6)
        self._wall0 = time.monotonic()
        self._sim0_us = 0

    def target_us(self) -> int:
        return self._sim0_us + int((time.monotonic() - self._wall0) * self.speed * 1e6)

    def slip_to(self, sim_us: int) -> None:
        """Re-anchor so that now corresponds to sim_us (after falling behind)."""
        self._wall0 = time.monotonic()
        self._sim0_us = sim_us

    def wall_until(self, sim_us: int) -> float:
        """Wall seconds until the simulation should reach sim_us (<= 0 if already due)."""
        return (sim_us - self._sim0_us) / (self.speed * 1e6) - (time.monotonic() - self._wall0)
