"""Time-indexed iteration memory on a fixed grid: the stored input u_k and error e_k of the last run."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray


@dataclass
class IterationMemory:
    """What an ILC keeps between iterations, on the grid ``t_s`` (N samples, m channels).

    ``u``: stored input u_k(t_i), (N, m). ``e`` and ``de``: error and error rate of iteration k,
    (N, m). ``k``: the number of completed iterations (0 before the first run).
    ``schedule_factor``: s(k) used in iteration k (None before the first run).
    """

    t_s: NDArray[np.float64]
    channels: tuple[str, ...]
    u: NDArray[np.float64]
    e: NDArray[np.float64]
    de: NDArray[np.float64]
    k: int = 0
    schedule_factor: float | None = None
    last_max_error: float | None = None
    history: list[float] = field(default_factory=list)

    @classmethod
    def zeros(cls, t_s: NDArray[np.float64], channels: tuple[str, ...]) -> "IterationMemory":
        t = np.asarray(t_s, dtype=float)
        if t.ndim != 1 or len(t) < 2 or not np.all(np.diff(t) > 0) or not np.all(np.isfinite(t)):
            raise ValueError("memory grid t_s must be a finite, strictly increasing 1-D array of >= 2 samples")
        n, m = len(t), len(channels)
        return cls(t_s=t, channels=tuple(channels), u=np.zeros((n, m)), e=np.zeros((n, m)), de=np.zeros((n, m)))

    @property
    def n_samples(self) -> int:
        return len(self.t_s)

    def channel(self, name: str) -> NDArray[np.float64]:
        """The stored input of one channel (a view)."""
        if name not in self.channels:
            raise KeyError(f"no channel {name!r} in memory; channels: {', '.join(self.channels)}")
        return self.u[:, self.channels.index(name)]

    def copy(self) -> "IterationMemory":
        return IterationMemory(self.t_s.copy(), self.channels, self.u.copy(), self.e.copy(), self.de.copy(),
                               self.k, self.schedule_factor, self.last_max_error, list(self.history))

    def check_compatible(self, t_s: NDArray[np.float64], channels: tuple[str, ...]) -> None:
        """Raise ``ValueError`` unless this memory fits the given grid and channels (warm start, resume)."""
        if tuple(channels) != self.channels:
            raise ValueError(f"memory channels {self.channels} do not match {tuple(channels)}")
        if len(t_s) != len(self.t_s) or not np.allclose(t_s, self.t_s, atol=1e-9):
            raise ValueError(f"memory grid ({len(self.t_s)} samples) does not match the mission grid "
                             f"({len(t_s)} samples)")
