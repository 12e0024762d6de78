"""Measurement noise estimated from the data, per axis, as the flight goes.

With the acceleration a_i commanded over [t_i, t_i+1) known, the measured position and velocity
obey p_(i+1) - 2 p_i + p_(i-1) = T^2 (a_i + a_(i-1)) / 2 and v_(i+1) - v_i = T a_i up to the
unknown part of the acceleration (disturbance, a mass the ground station does not know). That part
changes slowly, so one more difference removes it: the third difference of position (less the
commanded part) has variance 20 sigma_p^2 from white measurement noise, the second difference of
velocity 6 sigma_v^2. Robust: the scale is the median absolute value (1.4826 MAD for a Gaussian), so
a saturation transient does not read as noise.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from protocol.types import vec3

MAD_TO_STD = 1.4826
P_DIFF_VAR = 20.0        # var of the third difference of white noise / sigma^2
V_DIFF_VAR = 6.0         # var of the second difference of white noise / sigma^2
MIN_SAMPLES = 20


@dataclass(frozen=True)
class NoiseEstimate:
    """Per-axis measurement-noise standard deviations (x, y, z of the thesis frame)."""

    position_m: tuple[float, float, float]
    velocity_m_s: tuple[float, float, float]
    samples: int

    @property
    def max_position_m(self) -> float:
        return max(self.position_m)


class NoiseMeter:
    """Collects measured position, velocity and commanded acceleration; estimates the noise."""

    def __init__(self, dt_s: float, capacity: int) -> None:
        self.dt_s = dt_s
        self._p = np.full((capacity, 3), np.nan)
        self._v = np.full((capacity, 3), np.nan)
        self._a = np.full((capacity, 3), np.nan)
        self._n = 0

    def reset(self) -> None:
        """A new iteration: differences must not span the reset."""
        self._p[:] = np.nan
        self._v[:] = np.nan
        self._a[:] = np.nan
        self._n = 0

    def add(self, pos_m: NDArray[np.float64], vel_m_s: NDArray[np.float64],
            accel_cmd_m_s2: NDArray[np.float64]) -> None:
        """Sample i: measured position and velocity at t_i, and the acceleration commanded for [t_i, t_i+1)."""
        if self._n >= len(self._p):
            return
        self._p[self._n], self._v[self._n], self._a[self._n] = pos_m, vel_m_s, accel_cmd_m_s2
        self._n += 1

    @property
    def samples(self) -> int:
        return self._n

    def residual_accel(self) -> NDArray[np.float64]:
        """(n - 1, 3): the acceleration the command does not explain, (v_(i+1) - v_i) / T - a_i."""
        n = self._n
        return (self._v[1:n] - self._v[:n - 1]) / self.dt_s - self._a[:n - 1]

    def estimate(self, min_samples: int | None = None) -> NoiseEstimate | None:
        """The estimate from the samples so far, or None before ``min_samples`` (default MIN_SAMPLES; at
        least 5, so that each axis has two second differences of velocity)."""
        n, T = self._n, self.dt_s
        if n < max(5, MIN_SAMPLES if min_samples is None else min_samples):
            return None
        p, v, a = self._p[:n], self._v[:n], self._a[:n]
        d2p = p[2:] - 2.0 * p[1:-1] + p[:-2] - 0.5 * T * T * (a[1:-1] + a[:-2])
        d3p = np.diff(d2p, axis=0)
        d1v = v[1:] - v[:-1] - T * a[:-1]
        d2v = np.diff(d1v, axis=0)
        sp = MAD_TO_STD * np.median(np.abs(d3p - np.median(d3p, axis=0)), axis=0) / np.sqrt(P_DIFF_VAR)
        sv = MAD_TO_STD * np.median(np.abs(d2v - np.median(d2v, axis=0)), axis=0) / np.sqrt(V_DIFF_VAR)
        return NoiseEstimate(vec3(sp), vec3(sv), n)
