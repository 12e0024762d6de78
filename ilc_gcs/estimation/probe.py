"""The part of an iteration's stored correction that measurement noise alone explains.

White noise of the estimated level is run through the online estimator and the law's gains (the
online feedback, scaled by the SPD factor s(k), and the offline learning terms) and the zero-phase
Q-filter; its mean square per channel is R of the iteration-domain gain (``iteration.py``).
Seeded: a pure function of the noise estimate.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .kalman import EstimatorSettings, StateEstimator
from .noise import NoiseEstimate

NOISE_PROBE_SEED = 20120          # the probe's seed (any fixed value)


def noise_power(settings: EstimatorSettings, noise: NoiseEstimate | None, dt_s: float, n_samples: int,
                kp_on: NDArray[np.float64], kd_on: NDArray[np.float64], kp_off: NDArray[np.float64],
                kd_off: NDArray[np.float64], factor: float, qfilter,
                accel_from_velocity: bool = True) -> NDArray[np.float64]:
    """Per channel (u1, ux, uy, dux, duy), the mean square of the Q-filtered correction that noise
    alone causes. Zero when the estimator sees no noise. ``accel_from_velocity``: the du_x, du_y
    channels' acceleration error is the difference of the filtered velocity (else it is the model's,
    quad_learner, and velocity noise does not reach it)."""
    m = len(kp_on)
    if noise is None or settings.kind == "none":
        return np.zeros(m)
    probe = StateEstimator(settings, dt_s)
    probe.set_noise(noise)
    if not probe.filtering:
        return np.zeros(m)
    rng = np.random.default_rng(NOISE_PROBE_SEED)
    sp = np.asarray(noise.position_m if settings.position_noise_m is None else (settings.position_noise_m,) * 3)
    sv = np.asarray(noise.velocity_m_s if settings.velocity_noise_m_s is None else (settings.velocity_noise_m_s,) * 3)
    probe.begin()
    zero = np.zeros(3)
    probe.update(zero, zero)
    ep, ev = np.zeros((n_samples, 3)), np.zeros((n_samples, 3))
    for i in range(n_samples):
        ep[i], ev[i] = probe.update(rng.normal(0.0, 1.0, 3) * sp, rng.normal(0.0, 1.0, 3) * sv)
    ea = np.vstack([np.zeros((1, 3)), np.diff(ev, axis=0) / dt_s]) if accel_from_velocity else np.zeros((n_samples, 3))
    e = np.column_stack([ep[:, 2], ep[:, 0], ep[:, 1], ev[:, 0], ev[:, 1]])
    de = np.column_stack([ev[:, 2], ev[:, 0], ev[:, 1], ea[:, 0], ea[:, 1]])
    fb = factor * (e * kp_on + de * kd_on) + e * kp_off + de * kd_off
    if qfilter is not None:
        fb = qfilter.apply(fb)
    return np.asarray(np.mean(fb ** 2, axis=0))
