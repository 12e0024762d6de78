"""Does the disturbance repeat? The iteration-to-iteration change of the unexplained acceleration.

Within an iteration the ground station knows what it commanded (the thrust along the measured
attitude, eq. 3.7) and what the vehicle did (the backward difference of its measured velocity). The
difference, r_k(t), is what the model does not explain: eq. 5.2's disturbance, an unknown mass,
drag. The whole iteration is recorded, so it is low-passed zero-phase (``cutoff_hz``, scipy
``sosfiltfilt``) to leave the measurement noise out. Its non-repeating share between iterations is

    nu_k = mean |r_k - r_(k-1)|^2 / (0.5 (mean |r_k|^2 + mean |r_(k-1)|^2))

0 for a disturbance that repeats exactly (eq. 5.2, a heavier vehicle: large r, the same every time),
about 1 or more for one that does not (measured on the X-Y mission: 0.000 with eq. 5.2, 1.7 with
``--disturbance random`` at iteration 2). It does not depend on what the learner learned: r is the
vehicle's answer to the command, whatever the command was.

The SPD law's multiplier s(k) > 1 (eqs. 4.84, 4.85) raises the online gains to learn a repeating
error faster; against a disturbance that does not repeat it only feeds more of it back, and the
rotors saturate (X-Y, random: 30-50 % of the time at s = 3, none at s = 1). So while nu exceeds
``tolerance`` the learner caps s(k) at ``schedule_s_max`` and the iteration-domain gain at
``learning_gain``. (Capping s(k) on the x-y channels only kept the take-off's z error under the
random disturbance at 3.2 mm instead of 4.5 mm, but xy_long then saturated 2.8 % in a later
iteration; the whole cap saturates none.) It also lowers the Q-filter's cutoff to ``qfilter_hz``: what
the table stores of a disturbance that does not repeat is, iteration after iteration, the feedback's
answer to the last realization, and above a few hertz that answer fed forward again grew the rate
channels' tables (du_x, du_y) to their 3 rad/s bound on the circle (session 7, in process, seeds 0-2:
max |du| 2.9 rad/s and 0.4-0.9 m by iteration 15 at 10 Hz; 0.6-0.9 rad/s and 0.1-0.17 m at 3 Hz).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.signal import butter, sosfiltfilt


@dataclass(frozen=True)
class RepeatSettings:
    """``tolerance``: largest non-repeating share nu (dimensionless) still treated as repeating;
    ``cutoff_hz``: the zero-phase low-pass on r (Hz); above it, ``schedule_s_max`` caps s(k) and
    ``learning_gain`` (dimensionless, (0, 1]) the iteration-domain gain (ilc_gcs.estimation.iteration), and
    ``qfilter_hz`` (Hz, None: unchanged) lowers the Q-filter's cutoff (module doc)."""

    tolerance: float = 0.25
    cutoff_hz: float = 2.0
    schedule_s_max: float = 1.0
    learning_gain: float = 0.5
    qfilter_hz: float | None = 3.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.tolerance) and self.tolerance > 0):
            raise ValueError(f"repeat tolerance must be > 0, got {self.tolerance}")
        if not (math.isfinite(self.cutoff_hz) and self.cutoff_hz > 0):
            raise ValueError(f"repeat cutoff_hz must be > 0, got {self.cutoff_hz}")
        if not (math.isfinite(self.schedule_s_max) and self.schedule_s_max > 0):
            raise ValueError(f"nonrepeating schedule_s_max must be > 0, got {self.schedule_s_max}")
        if not (math.isfinite(self.learning_gain) and 0.0 < self.learning_gain <= 1.0):
            raise ValueError(f"nonrepeating learning_gain must lie in (0, 1], got {self.learning_gain}")
        q = self.qfilter_hz
        if q is not None and not (math.isfinite(q) and q > 0):
            raise ValueError(f"nonrepeating qfilter_hz must be > 0 (or unset), got {q}")


class RepeatMeter:
    """nu between the last two completed iterations (None until there are two)."""

    def __init__(self, settings: RepeatSettings, sample_rate_hz: float) -> None:
        if not settings.cutoff_hz < 0.5 * sample_rate_hz:
            raise ValueError(f"repeat cutoff {settings.cutoff_hz} Hz must lie below Nyquist"
                             f" ({0.5 * sample_rate_hz} Hz)")
        self.settings = settings
        self._sos = butter(2, settings.cutoff_hz, fs=sample_rate_hz, output="sos")
        self._prev: NDArray[np.float64] | None = None
        self.ratio: float | None = None

    def add(self, residual_m_s2: NDArray[np.float64]) -> float | None:
        """One completed iteration's r (N, 3); returns the new nu (None for the first)."""
        padlen = 3 * (2 * len(self._sos) + 1)
        if residual_m_s2.shape[0] <= padlen or not np.all(np.isfinite(residual_m_s2)):
            return self.ratio
        r = sosfiltfilt(self._sos, residual_m_s2, axis=0)
        if self._prev is not None and self._prev.shape == r.shape:
            power = 0.5 * (np.mean(np.sum(r ** 2, axis=1)) + np.mean(np.sum(self._prev ** 2, axis=1)))
            change = float(np.mean(np.sum((r - self._prev) ** 2, axis=1)))
            self.ratio = change / power if power > 0 else 0.0
        self._prev = r
        return self.ratio

    @property
    def last_residual_m_s2(self) -> NDArray[np.float64] | None:
        """The last completed iteration's r, zero-phase low-passed ((N - 1, 3); row i over [t_i, t_(i+1))), or None."""
        return self._prev

    @property
    def repeating(self) -> bool:
        """False once nu exceeds the tolerance (True while unknown)."""
        return self.ratio is None or self.ratio <= self.settings.tolerance
