"""An integral term on the online x-y feedback (u_x, u_y): a per-iteration bias the PD loop leaves standing.

Measured on PX4 SIH (session 11, docs/real_autopilots.md): its attitude estimate differs from the truth by
0.1-1.9 deg per iteration (a different amount in each), so holding still needs that much commanded tilt, which
the PD feedback gives only at a standing error of bias / (g Kp): 1 deg is 0.14 m at the px4 profile's Kp_xy
0.125. ILC learns what repeats; this does not. The integral adds

    u_I = Ki int (e - phi) dt,   Ki = ``zero_rad_s`` x Kp (per axis, the online Kp times the SPD factor)

so the loop is PID with its integral zero at ``zero_rad_s``: at most a fifth of the crossover keeps the phase
margin within atan(1/5) = 11.3 deg of the PD's. ``phi`` is the start offset's free response under the PD loop
(start_offset.free_response from e(0), e'(0)): an initial condition is answered by the PD, not integrated (a
0.5 m start offset integrated would overshoot by decimetres). Anti-windup: |u_I| is clamped to the sine of
``max_tilt_deg`` per axis, and nothing is integrated while the tilt command is at its bound (the applied input
differs from the one proposed). Reset to 0 at each iteration's start. ``zero_rad_s`` 0 (the default): off, the
learner's inputs bit for bit as without it.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .start_offset import free_response

FloatArray = NDArray[np.float64]
BOUND_TOLERANCE = 1e-9      # applied and proposed inputs closer than this: not at the bound


@dataclass(frozen=True)
class XyIntegralSettings:
    """``[gains] xy_integral_zero_rad_s`` (Ki / Kp, rad/s; 0: off) and ``xy_integral_max_tilt_deg`` (the clamp
    of the integral's share of u_x and u_y, as a tilt)."""

    zero_rad_s: float = 0.0
    max_tilt_deg: float = 4.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.zero_rad_s) and self.zero_rad_s >= 0.0):
            raise ValueError(f"xy_integral_zero_rad_s must be finite and >= 0, got {self.zero_rad_s}")
        if not (0.0 < self.max_tilt_deg < 90.0):
            raise ValueError(f"xy_integral_max_tilt_deg must lie in (0, 90), got {self.max_tilt_deg}")

    @property
    def enabled(self) -> bool:
        return self.zero_rad_s > 0.0

    @property
    def max_u(self) -> float:
        """The clamp on |u_I| per axis (normalized input: the sine of the tilt)."""
        return math.sin(math.radians(self.max_tilt_deg))

    def phase_cost_deg(self, crossover_rad_s: float) -> float:
        """The phase the integral's zero takes at the loop's crossover (deg)."""
        return math.degrees(math.atan2(self.zero_rad_s, crossover_rad_s))


class XyIntegral:
    """The integral's state over one iteration: ``begin``, then per sample ``contribution`` before the input
    is bounded and ``integrate`` after, told whether the bound was met."""

    def __init__(self, settings: XyIntegralSettings, t_s: FloatArray, gravity_m_s2: float) -> None:
        self.settings = settings
        self._t = np.asarray(t_s, dtype=float)
        self._dt = float(self._t[1] - self._t[0]) if len(self._t) > 1 else 0.0
        self._g = gravity_m_s2
        self._ki = np.zeros(2)
        self._kp = np.zeros(2)
        self._kd = np.zeros(2)
        self._acc = np.zeros(2)         # int (e - phi) dt (m s)
        self._phi: FloatArray | None = None
        self._pending: FloatArray | None = None
        self.frozen_samples = 0         # samples not integrated at the tilt bound (this iteration)

    def begin(self, kp_xy: Sequence[float], kd_xy: Sequence[float], factor: float = 1.0) -> None:
        """A new iteration with these online gains (normalized input per m and per m/s) times the SPD factor: the
        integral at 0."""
        self._kp, self._kd = factor * np.asarray(kp_xy, dtype=float), factor * np.asarray(kd_xy, dtype=float)
        self._ki = self.settings.zero_rad_s * self._kp
        self._acc[:] = 0.0
        self._phi, self._pending = None, None
        self.frozen_samples = 0

    def _free_response(self, e0: FloatArray, de0: FloatArray) -> FloatArray:
        phi = np.zeros((len(self._t), 2))
        for c in range(2):
            if self._kp[c] > 0.0:
                phi[:, c] = free_response(float(e0[c]), float(de0[c]), self._g * self._kp[c], self._g * self._kd[c],
                                          self._t)[0]
        return phi

    def contribution(self, i: int, e_xy: FloatArray, de_xy: FloatArray) -> FloatArray:
        """u_I (u_x, u_y) to add at sample i, from the samples before it; the error at i (position, m, and its
        rate, m/s, thesis X and Y; sample 0 defines the start offset) is kept for ``integrate``."""
        if not self.settings.enabled:
            return np.zeros(2)
        if self._phi is None:
            self._phi = self._free_response(np.asarray(e_xy, dtype=float), np.asarray(de_xy, dtype=float))
        self._pending = np.asarray(e_xy, dtype=float) - self._phi[min(i, len(self._t) - 1)]
        return self.term()

    def term(self) -> FloatArray:
        """The integral's share of (u_x, u_y) now."""
        return self._ki * self._acc

    def integrate(self, at_bound: bool) -> None:
        """Add the kept sample's error over one period unless the tilt command is ``at_bound``; clamp |u_I|."""
        if self._pending is None:
            return
        if at_bound:
            self.frozen_samples += 1
        else:
            self._acc += self._pending * self._dt
            lim = self.settings.max_u
            for c in range(2):
                if self._ki[c] > 0.0:
                    self._acc[c] = min(max(self._acc[c], -lim / self._ki[c]), lim / self._ki[c])
        self._pending = None


def at_tilt_bound(proposed_xy: tuple[float, float], used_xy: tuple[float, float]) -> bool:
    """Whether the horizontal input was bounded: the one used differs from the one proposed."""
    return any(abs(a - b) > BOUND_TOLERANCE for a, b in zip(proposed_xy, used_xy, strict=True))
