"""Heading learned from the ground station: a yaw feed-forward table, without the plant's own
attitude learning (``--learn-attitude``).

The vehicle's yaw loop holds the commanded heading only up to the torques it does not model
(eq. 5.2's d4, the rotors' drag-torque imbalance while they hold roll and pitch): on the take-off
the OS4 turns by 6.9 deg every iteration. The ground station commands psi_d(t) + w_k(t) instead of
psi_d(t), and after each iteration learns, P-type with a lead L and the zero-phase Q-filter::

    w_(k+1)(t) = w_k(t) + gamma Q[e_psi,k(t + L)],     e_psi = psi_d - psi (wrapped to +-pi)

with the feed-forward's own rate added to the commanded yaw rate. gamma = 0 turns it off. The OS4's yaw
loop is soft (Kd / Kp = 1.5 s) and its authority is the rotors' drag torque, which the mixer gives
last: the heading answers an offset about a second late, so the lead is L = 100 samples (1 s at
100 Hz; at 20 samples gamma = 2 reached 1.07 deg at iteration 5 and gamma >= 3 oscillated), and a
radian of w removes only part of a radian of error, so gamma > 1. Measured in process, take-off
(landing alike), |psi| at iterations 1-5: gamma 6, L 100: 6.86, 2.16, 0.47, 0.21, 0.17 deg, then
down to 0.10 at 15, the position error unchanged (1.9e-5 m from iteration 5); gamma 5 and 7 also
reach 0.2 deg by 5; gamma 10 or L = 150 at gamma 8 oscillate. On xy it stays at 1.7 deg; on
xy_long and the circle (26 and 37 deg of yaw, beyond ``max_offset_rad``) it makes both yaw and
position worse (circle: 72 deg in iteration 3, 15 mm). So it is off by default (gamma = 0, the clean
results unchanged) and turned on per mission (``[learner] heading_gain``); docs/gcs_gains.md,
"Heading", has the figures.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from protocol.frames import wrap_pi

from .qfilter import QFilter


@dataclass(frozen=True)
class HeadingSettings:
    """``gain`` gamma (dimensionless, 0 = off); ``lead_samples`` L; ``max_offset_rad`` bounds w."""

    gain: float = 0.0
    lead_samples: int = 100
    max_offset_rad: float = 0.5

    def __post_init__(self) -> None:
        if not (math.isfinite(self.gain) and 0.0 <= self.gain <= 10.0):
            raise ValueError(f"heading gain must lie in [0, 10], got {self.gain}")
        if self.lead_samples < 0:
            raise ValueError(f"heading lead_samples must be >= 0, got {self.lead_samples}")
        if not (math.isfinite(self.max_offset_rad) and self.max_offset_rad > 0):
            raise ValueError(f"heading max_offset_rad must be > 0, got {self.max_offset_rad}")


class HeadingLearner:
    """The yaw feed-forward table w on the mission grid and its update."""

    def __init__(self, settings: HeadingSettings, n_samples: int, dt_s: float, qfilter: QFilter | None) -> None:
        self.settings, self.dt_s, self.qfilter = settings, dt_s, qfilter
        self.offset_rad = np.zeros(n_samples)
        self._rate = np.zeros(n_samples)
        self._err = np.full(n_samples, np.nan)

    def begin(self) -> None:
        self._err[:] = np.nan

    def command(self, i: int, yaw_d_rad: float, yaw_rate_d_rad_s: float) -> tuple[float, float]:
        """(yaw, yaw rate) to command at sample i for the mission's (yaw_d, yaw rate)."""
        return yaw_d_rad + float(self.offset_rad[i]), yaw_rate_d_rad_s + float(self._rate[i])

    def record(self, i: int, yaw_d_rad: float, yaw_rad: float) -> None:
        """The measured heading at sample i against the mission's."""
        self._err[i] = wrap_pi(yaw_d_rad - yaw_rad)

    def end(self) -> None:
        """Learn from the completed iteration (every sample recorded)."""
        s = self.settings
        if s.gain == 0.0 or np.isnan(self._err).any():
            return
        n = len(self._err)
        idx = np.minimum(np.arange(n) + s.lead_samples, n - 1)
        step = s.gain * self._err[idx]
        if self.qfilter is not None:
            step = self.qfilter.apply(step[:, None])[:, 0]
        new = np.clip(self.offset_rad + step, -s.max_offset_rad, s.max_offset_rad)
        self.offset_rad = new
        self._rate = np.gradient(self.offset_rad, self.dt_s) if n > 1 else np.zeros(n)
