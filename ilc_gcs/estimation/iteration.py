"""The iteration-domain estimate of the repeating input correction (after Mueller, Schoellig and
D'Andrea 2012, "Iterative learning of feed-forward corrections for high-performance tracking").

The online law would store c_k, the input the vehicle needed in iteration k (feedforward plus the
feedback applied, zero-phase Q-filtered). That is the repeating correction plus what did not repeat:
measurement noise that the feedback answered, a disturbance that will not come again. Storing c_k
as it is (gain 1) accumulates the noise iteration after iteration. Per channel, the stored table is
instead the estimate

    u_(k+1) = u_ref + lambda [u_k + K_k (c_k - u_k) - u_ref]

with K_k = 1 - R / S (clipped to [min_gain, 1]): S is the mean square of the innovation c_k - u_k,
R the part of it that noise explains (the measured noise level run through the estimator, the
gains and the Q-filter). A repeating error (S >> R) is learned at full gain, exactly as the plain
law; where the iteration-to-iteration variation is noise (S ~ R) the gain falls to ``min_gain``
and the table averages over about 1 / min_gain iterations instead of random-walking. A
non-repeating disturbance shows as innovations that reverse from one iteration to the next
(negative correlation rho between c_k - u_k and the previous innovation): the gain is then scaled by
(1 + rho). ``forgetting`` = 1 - lambda pulls the table back towards u_ref (the first iteration's
hover table) each iteration, so that a disturbance that does not repeat is forgotten.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.signal import butter, sosfiltfilt


@dataclass(frozen=True)
class IterationSettings:
    """The learning gain and forgetting (``[learner]`` in the config).

    ``learning_gain``: None (from the data, module doc) or a fixed gain in (0, 1] (1 = the plain law).
    ``min_learning_gain``: the floor of the data-driven gain (dimensionless, per iteration); 0 lets
    the update switch off where it sees only noise.
    ``forgetting``: 1 - lambda per iteration (dimensionless, 0 = keep everything).
    ``band_split_hz``: the innovation is judged in two bands, below and above this frequency (Hz).
    ``trust_recovery``: how much of a band's trust (dimensionless, up to 1) comes back per iteration
    in which its innovation repeats again.
    """

    learning_gain: float | None = None
    min_learning_gain: float = 0.1
    forgetting: float = 0.0
    band_split_hz: float = 3.0
    trust_recovery: float = 0.25

    def __post_init__(self) -> None:
        g = self.learning_gain
        if g is not None and not (math.isfinite(g) and 0.0 < g <= 1.0):
            raise ValueError(f"learning_gain must lie in (0, 1] (or unset: from the data), got {g}")
        if not (0.0 <= self.min_learning_gain <= 1.0):
            raise ValueError(f"min_learning_gain must lie in [0, 1], got {self.min_learning_gain}")
        if not (0.0 <= self.forgetting < 1.0):
            raise ValueError(f"forgetting must lie in [0, 1), got {self.forgetting}")
        if not (math.isfinite(self.band_split_hz) and self.band_split_hz > 0):
            raise ValueError(f"band_split_hz must be > 0, got {self.band_split_hz}")
        if not (0.0 <= self.trust_recovery <= 1.0):
            raise ValueError(f"trust_recovery must lie in [0, 1], got {self.trust_recovery}")


class IterationEstimator:
    """Per-channel, per-band gains and the blended table; keeps the previous innovation for rho."""

    def __init__(self, settings: IterationSettings, u_ref: NDArray[np.float64], sample_rate_hz: float) -> None:
        self.settings = settings
        self.u_ref = np.array(u_ref, dtype=float)
        self._sos = butter(2, settings.band_split_hz, fs=sample_rate_hz, output="sos")
        self._prev: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
        m = self.u_ref.shape[1]
        self._trust = np.ones((2, m))          # per band (low, high) and channel: how far it repeats
        self.last_gains: NDArray[np.float64] | None = None       # (2, m): low band, high band
        self.last_rho: NDArray[np.float64] | None = None

    def _split(self, x: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        if x.shape[0] <= 3 * (2 * len(self._sos) + 1):
            return x.copy(), np.zeros_like(x)
        lo = sosfiltfilt(self._sos, x, axis=0)
        return lo, x - lo

    def gains(self, innovation: NDArray[np.float64], noise_power: NDArray[np.float64]) -> NDArray[np.float64]:
        """K per band (low, high) and channel, (2, m), from the innovation (N, m) and the noise power (m,)."""
        s = self.settings
        m = innovation.shape[1]
        if s.learning_gain is not None:
            return np.full((2, m), s.learning_gain)
        S = np.mean(innovation ** 2, axis=0)
        with np.errstate(divide="ignore", invalid="ignore"):
            k_noise = np.where(S > 0, 1.0 - noise_power / np.where(S > 0, S, 1.0), 1.0)
        bands = self._split(innovation)
        rho = np.zeros((2, m))
        if self._prev is not None:
            for b in range(2):
                cur, old = bands[b], self._prev[b]
                s_cur, s_old = np.sum(cur ** 2, axis=0), np.sum(old ** 2, axis=0)
                den = np.sqrt(s_cur * s_old)
                rho[b] = np.where(den > 0, np.sum(cur * old, axis=0) / np.where(den > 0, den, 1.0), 0.0)
                # not repeating: the innovation reverses AND grows -> trust that band less; else recover
                grew = s_cur > s_old
                hit = grew & (rho[b] < 0.0)
                self._trust[b] = np.where(hit, self._trust[b] * np.clip(1.0 + 2.0 * rho[b], 0.0, 1.0),
                                          np.minimum(1.0, self._trust[b] + s.trust_recovery))
        self._prev = bands
        self.last_rho = rho
        return np.clip(k_noise[None, :] * self._trust, s.min_learning_gain, 1.0)

    def blend(self, u_k: NDArray[np.float64], c_k: NDArray[np.float64], noise_power: NDArray[np.float64]) -> NDArray[np.float64]:
        """The new stored table from the old one and the plain law's (both (N, m))."""
        innovation = c_k - u_k
        k = self.gains(innovation, noise_power)
        self.last_gains = k
        if np.all(k == 1.0):
            step = innovation
        else:
            lo, hi = self._split(innovation)
            step = k[0][None, :] * lo + k[1][None, :] * hi
        lam = 1.0 - self.settings.forgetting
        if lam == 1.0:
            return u_k + step
        return self.u_ref + lam * (u_k + step - self.u_ref)

    def forget_history(self) -> None:
        """After an aborted iteration the next innovation is not comparable with the last one."""
        self._prev = None
