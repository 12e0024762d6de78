"""Zero-phase low-pass Q-filter applied to stored tables between iterations (ERRATA, sampled split)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.signal import butter, sosfiltfilt


@dataclass(frozen=True)
class QFilter:
    """Butterworth low-pass run forward and backward (scipy ``sosfiltfilt``): zero phase."""

    cutoff_hz: float
    sample_rate_hz: float
    order: int = 2

    def __post_init__(self) -> None:
        nyquist = 0.5 * self.sample_rate_hz
        if not (0 < self.cutoff_hz < nyquist):
            raise ValueError(f"Q-filter cutoff {self.cutoff_hz} Hz must lie in (0, {nyquist}) Hz")
        if self.order < 1:
            raise ValueError("Q-filter order must be >= 1")

    def apply(self, table: NDArray[np.float64]) -> NDArray[np.float64]:
        """Filter each column of an (N, m) table along time; short tables pass through unchanged."""
        sos = butter(self.order, self.cutoff_hz, fs=self.sample_rate_hz, output="sos")
        table = np.asarray(table, dtype=float)
        padlen = 3 * (2 * len(sos) + 1)
        if table.shape[0] <= padlen:
            return table.copy()
        return sosfiltfilt(sos, table, axis=0)
