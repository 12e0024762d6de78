"""Zero-phase low-pass Q-filter applied to stored tables between iterations (ERRATA, sampled split)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.signal import butter, sosfiltfilt


@dataclass(frozen=True)
class QFilter:
    """Butterworth low-pass run forward and backward (scipy ``sosfiltfilt``): zero phase.

    Before filtering, the start of the columns in ``even_start_columns`` is extended by its mirror image
    (even), every other edge as scipy does by default (odd: the value and slope at the edge kept). The odd
    extension keeps a table's value at the edge whatever it is: a correction that piles up at t = 0, where no
    input of the iteration can change the error yet (the start offset, the link's delay), then passes the
    filter untouched every iteration. Measured
    (session 9, the px4 profile against ``sitl-plant --clock realtime`` through 20 +- 5 ms of link delay each
    way, take-off): u1(0) 10.0 -> 15.7 m/s^2 over 12 iterations and z 3.2 -> 14.1 mm over iterations 7-12 with
    the odd extension; 10.2-10.4 m/s^2 and z 1.1-3.3 mm in every iteration with the even one. Every iteration
    starts from a hold, at rest, where the tables' slope is zero. Only the thrust channel's start (QuadLearner,
    ``qfilter_even_thrust_start``): its online gain (Kp_z 12 g) answers a start offset within 0.3 s, x-y's
    (Kp 0.125-0.23 g) over seconds. And only where iterations start from a hold (``ilc-gcs fly`` on a vehicle
    in real time): after the plant's exact lockstep reset there is no start offset, and the odd extension keeps
    what was learned at t = 0 (an even start took the random-disturbance circle's iteration 3 or 4 to 1.7-2.6 x
    its iteration 1, tests/test_robustness.py).
    """

    cutoff_hz: float
    sample_rate_hz: float
    order: int = 2
    even_start_columns: tuple[int, ...] = ()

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
        if not self.even_start_columns:
            return sosfiltfilt(sos, table, axis=0)
        start = 2.0 * table[0] - table[padlen:0:-1]             # odd, as scipy's default
        cols = list(self.even_start_columns)
        start[:, cols] = table[padlen:0:-1][:, cols]            # even: the mirror image about t = 0
        end = 2.0 * table[-1] - table[-2:-padlen - 2:-1]        # odd
        out = sosfiltfilt(sos, np.concatenate([start, table, end], axis=0), axis=0, padtype=None)
        return out[padlen:padlen + table.shape[0]]
