"""A real EKF's slow wander of the reported position (``--calibrated``): seeded Gauss-Markov, one per axis.

ArduCopter SITL's LOCAL_POSITION_NED against the simulator's truth (SIM2 in its dataflash log) parts by
centimetres in flight; over take-offs 2-10 the part that does not repeat from one to the next (what a
learner cannot learn) has sd 4.8-5.0 / 6.5-6.6 / 7.6-11.3 mm and is smooth (sd over 1 s windows 0.3-0.4 /
0.2-0.3 / 1.3-1.5 mm): a second-order Gauss-Markov process (two equal poles, autocovariance
sigma^2 (1 + |l| / tau) exp(-|l| / tau)) fits it with sigma 4.9 / 6.6 / 9.9 mm and tau 1.9 / 5.7 / 0.65 s
(N / E / D, the mean of two runs; session 8, ``scripts/ardupilot_wander.py``, docs/real_autopilots.md).
Our plant's reported position held still to 0.04 mm instead, and the learner's stall on it was 0.2-0.5 x
ArduCopter's. White noise through two first-order lags (``scipy.signal.lfilter``), scaled to the
stationary sd, started from a warmed-up state.
On the ground the reported wander holds still (ArduCopter's estimate at rest wanders by 0.5-0.8 mm over
120 s, 0.1-0.2 mm within 3 s: the ground station's rest noise, and with it its settle criterion, stay
ArduCopter's); in the air it moves on from where it stood.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

BLOCK_SAMPLES = 4096
WARMUP_TAUS = 10.0          # samples discarded first: the process is stationary from its first sample
WANDER_STREAM = 0x57414E44  # a separate random stream: the measurement noise's draws stay what they were


@dataclass(frozen=True)
class PositionWander:
    """Stationary sd (m) and time constant (s) per axis (N, E, D) of the reported position's wander."""

    sigma_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    tau_ned_s: tuple[float, float, float] = (1.0, 1.0, 1.0)

    def __post_init__(self) -> None:
        if not all(math.isfinite(s) and s >= 0 for s in self.sigma_ned_m):
            raise ValueError(f"wander sigma must be finite and >= 0, got {self.sigma_ned_m}")
        if not all(math.isfinite(t) and t > 0 for t in self.tau_ned_s):
            raise ValueError(f"wander tau must be > 0, got {self.tau_ned_s}")

    @property
    def active(self) -> bool:
        return any(s > 0 for s in self.sigma_ned_m)

    def generator(self, dt_s: float, seed: int) -> "WanderGenerator":
        """Samples every ``dt_s``; equal (wander, dt_s, seed) give equal sequences."""
        return WanderGenerator(self, dt_s, seed)


class WanderGenerator:
    """The wander at sample n (n = 0 at the first tick asked for), generated in blocks."""

    def __init__(self, wander: PositionWander, dt_s: float, seed: int) -> None:
        if not dt_s > 0:
            raise ValueError("dt_s must be > 0")
        from scipy.signal import lfilter  # here, not at the top: scipy.signal takes ~1 s to import (plant start-up)
        self._lfilter = lfilter
        self._rng = np.random.default_rng([int(seed), WANDER_STREAM])
        poles = [math.exp(-dt_s / tau) for tau in wander.tau_ned_s]
        # two equal poles a: h[n] = g (n + 1) a^n, sum of h^2 = g^2 (1 + a^2) / (1 - a^2)^3
        self._filters = [([s * math.sqrt((1 - a * a) ** 3 / (1 + a * a))], [1.0, -2 * a, a * a])
                         for s, a in zip(wander.sigma_ned_m, poles, strict=True)]
        self._state = [np.zeros(2) for _ in self._filters]
        self._first_tick: int | None = None
        self._held = np.zeros(3)          # the process's value less what is reported (fixed while in the air)
        self._last = np.zeros(3)
        self._filtered(int(math.ceil(WARMUP_TAUS * max(wander.tau_ned_s) / dt_s)))     # discarded
        self._block_start = 0
        self._block = self._filtered(BLOCK_SAMPLES)

    def _filtered(self, n: int) -> NDArray[np.float64]:
        """The next ``n`` samples, (n, 3)."""
        w = self._rng.standard_normal((3, n))
        out = np.empty((n, 3))
        for axis, (b, a) in enumerate(self._filters):
            out[:, axis], self._state[axis] = self._lfilter(b, a, w[axis], zi=self._state[axis])
        return out

    def at(self, tick: int, airborne: bool = True) -> NDArray[np.float64]:
        """The reported wander (N, E, D m) at this tick (ticks only go forward): the process, less its value
        when the vehicle last left the ground; on the ground, what it was when it landed (0 at first)."""
        if self._first_tick is None:
            self._first_tick = tick
        n = max(tick - self._first_tick, self._block_start)
        while n >= self._block_start + len(self._block):
            self._block_start += len(self._block)
            self._block = self._filtered(BLOCK_SAMPLES)
        w = self._block[n - self._block_start]
        if not airborne:
            self._held = w - self._last
        self._last = w - self._held
        return self._last
