"""The vehicle's attitude response, identified in hover from a short bounded roll doublet.

Model: the measured roll follows the commanded roll through a pure delay and a first-order lag,
roll(s) / roll_cmd(s) = e^(-tau s) w_a / (s + w_a). The delay includes the sampled link (a state
stamped t_n answers setpoints sent up to t_(n-1)) and the vehicle's own setpoint latency. The
doublet is +A for ``step_s``, -A for ``step_s``, then back, on top of a position hold that keeps the
vehicle near where it was (hold.py), so the excursion is bounded (at 5 deg and 0.6 s: about 0.3 m).
The fit is least squares over a grid of delays (fractional, by linear interpolation of the command)
and, for each, the bandwidth (scipy.optimize.minimize_scalar, bounded).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize_scalar

from ..link import Stepper
from .base import ThrustModel
from .hold import HoldGains, hold_command


@dataclass(frozen=True)
class AttitudeResponse:
    """Delay (s) and first-order bandwidth (rad/s) of roll/pitch tracking; how it was obtained."""

    delay_s: float
    bandwidth_rad_s: float
    fit_rms_deg: float = float("nan")
    source: str = "default"

    @property
    def lag_s(self) -> float:
        """How late the attitude follows a slow command: the delay plus the first-order lag's 1 / bandwidth."""
        return self.delay_s + 1.0 / self.bandwidth_rad_s

    def describe(self) -> str:
        fit = f", fit rms {self.fit_rms_deg:.2f} deg" if math.isfinite(self.fit_rms_deg) else ""
        return (f"delay {self.delay_s * 1e3:.0f} ms, bandwidth {self.bandwidth_rad_s:.1f} rad/s "
                f"({self.bandwidth_rad_s / (2 * math.pi):.2f} Hz){fit} ({self.source})")


def simulate(cmd: NDArray[np.float64], dt_s: float, delay_s: float, bandwidth_rad_s: float,
             y0: float) -> NDArray[np.float64]:
    """The model's response to ``cmd`` (sampled at dt_s), exact discretisation of the lag."""
    n = len(cmd)
    t = np.arange(n) * dt_s
    delayed = np.interp(t - delay_s, t, cmd, left=cmd[0])
    a = math.exp(-bandwidth_rad_s * dt_s)
    y = np.empty(n)
    y[0] = y0
    for i in range(1, n):
        y[i] = a * y[i - 1] + (1.0 - a) * delayed[i - 1]
    return y


def fit_response(cmd: NDArray[np.float64], measured: NDArray[np.float64], dt_s: float,
                 max_delay_s: float = 0.2, bandwidth_bounds: tuple[float, float] = (1.0, 200.0)) -> AttitudeResponse:
    """Least-squares delay and bandwidth for measured ~ model(cmd)."""
    best: tuple[float, float, float] | None = None
    for delay in np.arange(0.0, max_delay_s + 1e-9, dt_s / 4):
        res = minimize_scalar(lambda w, d=delay: float(np.mean((simulate(cmd, dt_s, d, w, measured[0])
                                                                - measured) ** 2)),
                              bounds=bandwidth_bounds, method="bounded")
        if best is None or res.fun < best[0]:
            best = (float(res.fun), float(delay), float(res.x))
    assert best is not None
    return AttitudeResponse(best[1], best[2], math.degrees(math.sqrt(best[0])), "identified")


def excite_roll(stepper: Stepper, thrust: ThrustModel, target_ned_m: NDArray[np.float64], yaw_rad: float,
                amplitude_rad: float = math.radians(5.0), step_s: float = 0.6, tail_s: float = 0.6,
                gains: HoldGains = HoldGains()) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Fly the doublet on top of a position hold; returns (commanded roll, measured roll) per sample."""
    n_step, n_tail = int(round(step_s / stepper.dt_s)), int(round(tail_s / stepper.dt_s))
    extra = np.concatenate([np.full(n_step, amplitude_rad), np.full(n_step, -amplitude_rad), np.zeros(n_tail)])
    integral = np.zeros(3)
    state = stepper.current()
    cmd, meas = np.empty(len(extra)), np.empty(len(extra))
    for i, d in enumerate(extra):
        roll, pitch, a = hold_command(state, target_ned_m, yaw_rad, gains, thrust.gravity_m_s2, integral, stepper.dt_s)
        meas[i] = state.roll_rad
        cmd[i] = roll + d
        state = stepper.step(cmd[i], pitch, yaw_rad, None, thrust.normalized(a))
    return cmd, meas


def identify_attitude(stepper: Stepper, thrust: ThrustModel, target_ned_m: NDArray[np.float64], yaw_rad: float,
                      amplitude_rad: float = math.radians(5.0), step_s: float = 0.6) -> AttitudeResponse:
    """Excite in hover and fit. The state at sample i answers the commands sent before it, so a
    vehicle that tracks at once shows one period of delay: the reported delay includes it."""
    cmd, meas = excite_roll(stepper, thrust, target_ned_m, yaw_rad, amplitude_rad, step_s)
    r = fit_response(cmd, meas, stepper.dt_s)
    return AttitudeResponse(r.delay_s + stepper.dt_s, r.bandwidth_rad_s, r.fit_rms_deg, r.source)
