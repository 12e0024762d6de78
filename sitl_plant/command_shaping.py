"""A real autopilot's attitude response on top of our plant's: transport delay and a first-order lag.

Our plant tracks an attitude setpoint in about 4 ms; ArduCopter SITL answers 48 ms late with a
6.5 rad/s bandwidth, PX4 SIH 115 ms and 5.8 rad/s (measured with scripts/identify_attitude.py,
docs/real_autopilots.md). ``--calibrated`` puts the difference in front of the inner loop: the
roll and pitch commands (and their rate feed-forward) go through a delay line of whole control
periods and a first-order lag, discretised exactly, so that what learns on ``sitl-plant
--autopilot ardupilot --calibrated`` predicts what learns on ArduCopter.
"""
from __future__ import annotations

import math
from collections import deque


class AttitudeCommandShaper:
    """roll/pitch command -> delayed by ``delay_s`` (whole periods) -> lag of ``bandwidth_rad_s`` (0: none)."""

    def __init__(self, delay_s: float, bandwidth_rad_s: float, dt_s: float) -> None:
        if not (delay_s >= 0 and bandwidth_rad_s >= 0 and dt_s > 0):
            raise ValueError("attitude delay and bandwidth must be >= 0")
        self.n = int(round(delay_s / dt_s))
        self.a = math.exp(-bandwidth_rad_s * dt_s) if bandwidth_rad_s > 0 else 0.0
        self.bandwidth_rad_s = bandwidth_rad_s
        self._queue: deque[tuple[float, float]] = deque()
        self._y: tuple[float, float] | None = None

    @property
    def active(self) -> bool:
        return self.n > 0 or self.bandwidth_rad_s > 0

    def reset(self) -> None:
        self._queue.clear()
        self._y = None

    def shape(self, roll_rad: float, pitch_rad: float) -> tuple[float, float, float, float]:
        """(roll, pitch, roll rate, pitch rate) actually tracked this period."""
        self._queue.append((roll_rad, pitch_rad))
        x = self._queue.popleft() if len(self._queue) > self.n else self._queue[0]
        if self._y is None:
            self._y = x
        if self.bandwidth_rad_s <= 0:
            self._y = x
            return x[0], x[1], 0.0, 0.0
        y = (self.a * self._y[0] + (1 - self.a) * x[0], self.a * self._y[1] + (1 - self.a) * x[1])
        self._y = y
        w = self.bandwidth_rad_s
        return y[0], y[1], w * (x[0] - y[0]), w * (x[1] - y[1])
