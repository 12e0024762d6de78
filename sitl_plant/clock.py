"""Simulation clocks: realtime (paced to wall time, optionally N times faster) and lockstep.

Realtime: the simulation target time is ``speed * (wall - wall0)``; the server steps control
periods until it catches up, and if it falls more than ``max_lag_s`` of simulation time behind
(an overloaded machine) it steps only ``max_lag_s`` and lets the target slip instead of bursting
(0.5 s: 50 control periods at 100 Hz). Lockstep: no target;
simulation time advances one control period per received setpoint (server.py).
"""
from __future__ import annotations

import time


class RealtimeClock:
    """Maps wall time to the simulation time the plant should have reached."""

    def __init__(self, speed: float, max_lag_s: float = 0.5) -> None:
        if speed <= 0:
            raise ValueError(f"speed must be positive, got {speed}")
        if not max_lag_s > 0:
            raise ValueError(f"max_lag_s must be positive, got {max_lag_s}")
        self.speed = speed
        self.max_lag_us = int(max_lag_s * 1e6)
        self._wall0 = time.monotonic()
        self._sim0_us = 0

    def due_periods(self, sim_us: int, period_us: int) -> int:
        """How many control periods to step now from sim_us to reach the target. More than
        ``max_lag_s`` (at least one period) re-anchors the target there: the rest is let slip."""
        n = max(0, (self.target_us() - sim_us) // period_us)
        most = max(1, self.max_lag_us // period_us)
        if n > most:
            self.slip_to(sim_us + most * period_us)
            return most
        return n

    def target_us(self) -> int:
        """The simulation time (us) the plant should have reached by now."""
        return self._sim0_us + int((time.monotonic() - self._wall0) * self.speed * 1e6)

    def slip_to(self, sim_us: int) -> None:
        """Re-anchor so that now corresponds to sim_us (after falling behind)."""
        self._wall0 = time.monotonic()
        self._sim0_us = sim_us

    def wall_until(self, sim_us: int) -> float:
        """Wall seconds until the simulation should reach sim_us (<= 0 if already due)."""
        return (sim_us - self._sim0_us) / (self.speed * 1e6) - (time.monotonic() - self._wall0)
