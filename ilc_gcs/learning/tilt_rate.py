"""The du_x, du_y channels (roll and pitch rates, eqs. 4.81, 4.82): their acceleration error and slew.

An eq. 4.78 attitude law answers a rate error through its Kd (on the OS4 7.5 N of rotor differential
per rad/s, a 279 1/s rate pole), so any sample-to-sample roughness in these channels goes straight to
the rotors (docs/gcs_gains.md).

* Acceleration error: on a clean vehicle the backward difference of the velocity error, measured
  acceleration (v_i - v_(i-1)) / T against the desired one taken the same way, so both lag T/2 alike.
  With ``model`` (velocity noise seen, quad_learner) a measured velocity is never differenced: the
  acceleration is the model's, the thrust commanded over the last period along the measured attitude
  (eq. 3.7). xy with 1 cm/s of velocity noise: 3-6 m, rotors 70-81 % saturated before; 0.10 m, none, after.
* Slew: du_x, du_y change by at most ``step`` per sample. Clean missions change them by at most 0.19
  rad/s per sample, so it never acts there (and the values are then left untouched, bit for bit).
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def edge_taper(n: int, ramp: int) -> NDArray[np.float64]:
    """(n,) weights rising from 0 to 1 over ``ramp`` samples at the start (half a cosine), falling at the end."""
    w = np.ones(n)
    m = min(max(ramp, 0), n // 2)
    if m:
        rise = 0.5 * (1.0 - np.cos(np.pi * np.arange(m) / m))
        w[:m] = rise
        w[n - m:] = rise[::-1]
    return w


class TiltRateChannels:
    """Per iteration: the previous velocity error, commanded acceleration and rate inputs."""

    def __init__(self, dt_s: float) -> None:
        self.dt_s = dt_s
        self._prev_e_vel: NDArray[np.float64] | None = None
        self._prev_accel: NDArray[np.float64] | None = None
        self._prev_du: NDArray[np.float64] | None = None
        self.slewed = 0                       # samples of this iteration whose rate change was bounded

    def begin(self) -> None:
        """A new iteration: nothing before sample 0."""
        self._prev_e_vel = self._prev_accel = self._prev_du = None
        self.slewed = 0

    def acceleration_error(self, e_vel: NDArray[np.float64], vel_d_m_s: NDArray[np.float64],
                           prev_vel_d_m_s: NDArray[np.float64], model: bool,
                           model_residual_m_s2: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        """ddX_d - ddX (thesis frame, 3 axes) at this sample (module doc); zero at sample 0. With ``model``,
        ``model_residual_m_s2`` is added to the model's acceleration: what it left out over the last period in
        the iterations before (quad_learner, LearnerConfig ``model_residual_gain``)."""
        if self._prev_e_vel is None or self._prev_accel is None:
            out = np.zeros(3)
        elif model:
            accel = self._prev_accel if model_residual_m_s2 is None else self._prev_accel + model_residual_m_s2
            out = (vel_d_m_s - prev_vel_d_m_s) / self.dt_s - accel
        else:
            out = (e_vel - self._prev_e_vel) / self.dt_s
        self._prev_e_vel = e_vel
        return out

    def commanded(self, accel_m_s2: NDArray[np.float64]) -> None:
        """The acceleration commanded for the coming period (the model's, at the next sample)."""
        self._prev_accel = accel_m_s2

    def slew(self, du: NDArray[np.float64], step_rad_s: float) -> NDArray[np.float64]:
        """(du_x, du_y) with their change from the last sample bounded by ``step_rad_s``."""
        prev = self._prev_du
        if prev is not None:
            change = du - prev
            if np.any(np.abs(change) > step_rad_s):
                self.slewed += 1
                du = np.where(np.abs(change) > step_rad_s, prev + np.clip(change, -step_rad_s, step_rad_s), du)
        self._prev_du = np.array(du, dtype=float)
        return du
