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
and the table averages over about 1 / min_gain iterations instead of random-walking. Without
measurement noise (R = 0) the gain is 1: a clean vehicle learns exactly as with the plain law.
``forgetting`` = 1 - lambda pulls the table back towards u_ref (the first iteration's
hover table) each iteration, so that a disturbance that does not repeat is forgotten.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class IterationSettings:
    """The learning gain and forgetting (``[learner]`` in the config).

    ``learning_gain``: None (from the data, module doc) or a fixed gain in (0, 1] (1 = the plain law).
    ``min_learning_gain``: the floor of the data-driven gain (dimensionless, per iteration); 0 lets
    the update switch off where it sees only noise.
    ``forgetting``: 1 - lambda per iteration (dimensionless, 0 = keep everything).
    """

    learning_gain: float | None = None
    min_learning_gain: float = 0.1
    forgetting: float = 0.0

    def __post_init__(self) -> None:
        g = self.learning_gain
        if g is not None and not (math.isfinite(g) and 0.0 < g <= 1.0):
            raise ValueError(f"learning_gain must lie in (0, 1] (or unset: from the data), got {g}")
        if not (0.0 <= self.min_learning_gain <= 1.0):
            raise ValueError(f"min_learning_gain must lie in [0, 1], got {self.min_learning_gain}")
        if not (0.0 <= self.forgetting < 1.0):
            raise ValueError(f"forgetting must lie in [0, 1), got {self.forgetting}")


class IterationEstimator:
    """Per-channel gains from the data and the blended table."""

    def __init__(self, settings: IterationSettings, u_ref: NDArray[np.float64]) -> None:
        self.settings = settings
        self.u_ref = np.array(u_ref, dtype=float)
        self.last_gains: NDArray[np.float64] | None = None

    def gains(self, innovation: NDArray[np.float64], noise_power: NDArray[np.float64]) -> NDArray[np.float64]:
        """K per channel, (m,), from the innovation (N, m) and the noise power per channel (m,)."""
        s = self.settings
        m = innovation.shape[1]
        if s.learning_gain is not None:
            return np.full(m, s.learning_gain)
        S = np.mean(innovation ** 2, axis=0)
        with np.errstate(divide="ignore", invalid="ignore"):
            k = np.where(S > 0, 1.0 - noise_power / np.where(S > 0, S, 1.0), 1.0)
        return np.where(noise_power > 0, np.clip(k, s.min_learning_gain, 1.0), 1.0)

    def blend(self, u_k: NDArray[np.float64], c_k: NDArray[np.float64], noise_power: NDArray[np.float64],
              max_gain: float = 1.0) -> NDArray[np.float64]:
        """The new stored table from the old one and the plain law's (both (N, m)); the gain at most
        ``max_gain`` (a disturbance that does not repeat, ilc_gcs.estimation.repeat)."""
        innovation = c_k - u_k
        k = np.minimum(self.gains(innovation, noise_power), max_gain)
        self.last_gains = k
        lam = 1.0 - self.settings.forgetting
        if lam == 1.0 and np.all(k == 1.0):
            return c_k.copy()
        return self.u_ref + lam * (u_k + k[None, :] * innovation - self.u_ref)
