"""Attitude-loop learning (eq. 4.78 for u2..u4), for a plant that learns its own attitude loop.

The plant's inner loop applies ``u_k(t) + Kp e(t) + Kd de(t)`` continuously (at its physics
rate); this class keeps u_k on the control grid. At each control sample t_i the plant measures
the attitude error and the stored table is updated to ``u_k(t_i) + Kp e(t_i) + Kd de(t_i)``,
the online PD ILC of eq. 4.78 as the listing samples it (ERRATA item 9). The grid may be longer
than a run: what a run does not reach keeps its stored value. The memory resets when asked
(``reset_memory``).

A zero-phase Q-filter (10 Hz by default) smooths the stored table after each run. Without it the
plant's learner and the ground station's learner, which both see the roll/pitch disturbance,
drive each other up over the iterations (take-off: error 1e-4 m at k = 3, 14 m at k = 12); with
it the split stays at 2e-5 to 3e-5 m to k = 15 and yaw learns as in the thesis.
"""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from protocol.frames import wrap_pi

from .laws import PDILC, LawConfig, gains_for_law
from .memory import IterationMemory
from .qfilter import QFilter

ATTITUDE_CHANNELS = ("u2", "u3", "u4")


class AttitudeLearner:
    """Online PD ILC on (u2, u3, u4) over a fixed control grid."""

    def __init__(self, duration_s: float, control_rate_hz: float, kp: tuple[float, float, float],
                 kd: tuple[float, float, float], u_limit: tuple[float, float, float] = (50.0, 50.0, 1e5),
                 qfilter_hz: float | None = 10.0) -> None:
        if not (math.isfinite(duration_s) and duration_s > 0):
            raise ValueError(f"duration_s must be > 0, got {duration_s}")
        n = int(math.floor(duration_s * control_rate_hz + 1e-9)) + 1
        self._t = np.arange(n) / control_rate_hz
        self._kp, self._kd, self._lim = tuple(kp), tuple(kd), tuple(u_limit)
        self._qfilter = QFilter(qfilter_hz, control_rate_hz) if qfilter_hz else None
        self.reset_memory()

    def reset_memory(self) -> None:
        """Forget everything learned (a new mission)."""
        memory = IterationMemory.zeros(self._t, ATTITUDE_CHANNELS)
        lim = np.asarray(self._lim)
        self._law = PDILC(gains_for_law("pd_on", self._kp, self._kd), memory,
                          LawConfig(qfilter=self._qfilter, u_min=tuple(-lim), u_max=tuple(lim)))
        self._active = False
        self._seen = np.zeros(len(self._t), dtype=bool)

    @property
    def memory(self) -> IterationMemory:
        return self._law.memory

    @property
    def n_samples(self) -> int:
        return len(self._t)

    def begin_iteration(self) -> int:
        """Start iteration k+1 (abandoning an unfinished one); returns k+1."""
        if self._active:
            self._law.abort_iteration()
        self._law.begin_iteration()
        self._active = True
        self._seen[:] = False
        return self._law.k_next

    def step(self, i: int, angle_err_rad: NDArray[np.float64],
             rate_err_rad_s: NDArray[np.float64]) -> NDArray[np.float64]:
        """Record the error at control sample i; return the stored feedforward u_k(t_i) to apply
        over [t_i, t_i+1). Past the end of the grid the last stored value holds and nothing is learned."""
        if not self._active:
            return np.zeros(3)
        if i >= self.n_samples:
            return self._law.feedforward(self.n_samples - 1).copy()
        ff = self._law.feedforward(i).copy()
        self._law.input(i, np.asarray(angle_err_rad, dtype=float), np.asarray(rate_err_rad_s, dtype=float))
        self._seen[i] = True
        return ff

    def step_tracking(self, i: int, angles_d_rad: NDArray[np.float64], rates_d_rad_s: NDArray[np.float64],
                      angles_rad: NDArray[np.float64], rates_rad_s: NDArray[np.float64]) -> NDArray[np.float64]:
        """``step`` from desired and measured (roll, pitch, yaw) and their Euler rates; the yaw
        error is wrapped to [-pi, pi) (eq. 4.78's errors, as the plant's inner loop sees them)."""
        angle_err = np.asarray(angles_d_rad, dtype=float) - np.asarray(angles_rad, dtype=float)
        angle_err[2] = wrap_pi(float(angle_err[2]))
        rate_err = np.asarray(rates_d_rad_s, dtype=float) - np.asarray(rates_rad_s, dtype=float)
        return self.step(i, angle_err, rate_err)

    def discard_iteration(self) -> None:
        """Drop the iteration in progress (the ground station aborted it): the memory is untouched."""
        if self._active:
            self._law.abort_iteration()
            self._active = False

    def end_iteration(self) -> bool:
        """Commit the run. Samples the run did not record (it ended before the grid did, or it left
        the setpoint mode for a while, e.g. a failsafe hold) keep their stored value. A run that
        recorded nothing is dropped. Returns True if committed."""
        if not self._active:
            return False
        self._active = False
        if not self._seen.any():
            self._law.abort_iteration()
            return False
        zero = np.zeros(3)
        for i in np.flatnonzero(~self._seen):
            self._law.record(int(i), zero, zero, self._law.feedforward(int(i)).copy())
        self._law.end_iteration()
        return True
