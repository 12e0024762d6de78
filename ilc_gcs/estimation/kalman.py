"""Online state estimate at the control rate: a Kalman filter per axis on position, velocity and an
acceleration bias, driven by the commanded acceleration.

Per axis (thesis frame, Z up), state x = [p, v, b], the acceleration commanded over [t_i, t_i+1)
a_i known (the learner's thrust along the measured attitude, less gravity)::

    p+ = p + T v + T^2/2 (a + b)     v+ = v + T (a + b)     b+ = b + w_b

b takes up what the command does not explain (a disturbance, a mass the ground station does not
know); the measurement is [p, v] with the noise the data show (:mod:`.noise`). The gain is the
steady-state one, from ``scipy.linalg.solve_discrete_are``, recomputed when the noise estimate
changes. Below ``noise_floor_m`` (and its velocity twin) the measurements are used as they are (a clean vehicle flies
exactly as without the filter). Noisy positions are never differenced twice: the learner takes
velocity from the filter, and acceleration as the difference of the filtered velocity, or, once the
velocity itself is noisy (``velocity_noisy``), not from the velocity at all (quad_learner).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import solve_discrete_are

from .noise import NoiseEstimate

MIN_STD_P_M, MIN_STD_V_M_S = 1e-5, 1e-4
PRIOR_SIGMAS = 4.0
AXES = "xyz"               # thesis frame, Z up
REGAIN_RATIO = 1.2         # recompute the gain when a noise level moves by more than this factor


@dataclass(frozen=True)
class EstimatorSettings:
    """The online estimator (``[estimation]`` in the config).

    ``kind``: "kalman" or "none" (raw telemetry). ``position_noise_m`` / ``velocity_noise_m_s``: the
    measurement-noise standard deviations, or None to estimate them from the data as the flight goes.
    ``noise_floor_m``, ``velocity_noise_floor_m_s``: below both (m, m/s) the filter passes the
    measurements through.
    ``accel_noise_m_s2``: white acceleration the model does not explain (attitude-loop lag, mixer).
    ``bias_walk_m_s2``: how far the acceleration bias may move per control period.
    ``velocity_from_position``: the axes (thesis "x", "y", "z"; "" or "none": none) whose velocity's slow
    part comes from the position instead of the reported velocity: v = v_reported + lowpass(dp/dt -
    v_reported) at ``velocity_crossover_hz`` (one number, or x, y, z; a complementary filter:
    :class:`PositionVelocity`). ArduCopter's EKF reports a vertical velocity 2.5-5.5 cm/s off the
    derivative of its own position while a climb decelerates, and the learner then balanced Kp e
    against Kd de at e = -(Kd/Kp) de, 7-9 mm (docs/real_autopilots.md).
    """

    kind: str = "kalman"
    position_noise_m: float | None = None
    velocity_noise_m_s: float | None = None
    noise_floor_m: float = 5e-4
    velocity_noise_floor_m_s: float = 2e-3
    accel_noise_m_s2: float = 0.5
    bias_walk_m_s2: float = 0.1
    velocity_from_position: str = ""
    velocity_crossover_hz: float | tuple[float, float, float] = 5.0

    @property
    def velocity_axes(self) -> str:
        """The axes of velocity_from_position ("none": none)."""
        return "" if self.velocity_from_position == "none" else self.velocity_from_position

    @property
    def crossovers_hz(self) -> tuple[float, float, float]:
        """velocity_crossover_hz per axis (x, y, z)."""
        f = self.velocity_crossover_hz
        if isinstance(f, (int, float)):
            return (float(f),) * 3
        if len(f) != 3:
            raise ValueError(f"velocity_crossover_hz must be one number or three (x, y, z), got {f!r}")
        return (float(f[0]), float(f[1]), float(f[2]))

    def __post_init__(self) -> None:
        if self.kind not in ("kalman", "none"):
            raise ValueError(f"estimator kind must be 'kalman' or 'none', got {self.kind!r}")
        axes = "" if self.velocity_from_position == "none" else self.velocity_from_position
        if any(c not in AXES for c in axes) or len(set(axes)) != len(axes):
            raise ValueError(f"velocity_from_position takes axes from {AXES!r}, each once, got {axes!r}")
        if not all(math.isfinite(f) and f > 0 for f in self.crossovers_hz):
            raise ValueError(f"velocity_crossover_hz must be > 0 (one number or x, y, z), "
                             f"got {self.velocity_crossover_hz}")
        for name in ("noise_floor_m", "velocity_noise_floor_m_s", "accel_noise_m_s2", "bias_walk_m_s2"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {v}")
        for name in ("position_noise_m", "velocity_noise_m_s"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be finite and >= 0 (or unset: from the data), got {v}")


def accel_command_thesis(specific_thrust_m_s2: float, roll_rad: float, pitch_rad: float, yaw_rad: float,
                         gravity_m_s2: float) -> NDArray[np.float64]:
    """Eq. 3.7: the acceleration (thesis frame, Z up) of thrust T along the body's -z axis (ZYX)."""
    cr, sr, cp, sp = math.cos(roll_rad), math.sin(roll_rad), math.cos(pitch_rad), math.sin(pitch_rad)
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    t = specific_thrust_m_s2
    north = -t * (cy * sp * cr + sy * sr)
    east = -t * (sy * sp * cr - cy * sr)
    up = t * cp * cr - gravity_m_s2
    return np.array([north, east, up])


class AxisKalman:
    """One axis: state [p, v, b], steady-state gain for the given noise levels."""

    def __init__(self, dt_s: float, std_p_m: float, std_v_m_s: float, accel_noise_m_s2: float,
                 bias_walk_m_s2: float) -> None:
        T = dt_s
        self.A = np.array([[1.0, T, 0.5 * T * T], [0.0, 1.0, T], [0.0, 0.0, 1.0]])
        self.B = np.array([0.5 * T * T, T, 0.0])
        C = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
        g = self.B[:, None]
        Q = accel_noise_m_s2 ** 2 * (g @ g.T) + np.diag([0.0, 0.0, bias_walk_m_s2 ** 2]) + 1e-14 * np.eye(3)
        R = np.diag([max(std_p_m, MIN_STD_P_M) ** 2, max(std_v_m_s, MIN_STD_V_M_S) ** 2])
        P = solve_discrete_are(self.A.T, C.T, Q, R)
        self.K = P @ C.T @ np.linalg.inv(C @ P @ C.T + R)
        self.x = np.zeros(3)

    def reset(self, p: float, v: float) -> None:
        self.x = np.array([p, v, 0.0])

    def update(self, p: float, v: float, a_prev: float) -> tuple[float, float]:
        """Predict with the acceleration commanded over the last period, correct with (p, v)."""
        xp = self.A @ self.x + self.B * a_prev
        self.x = xp + self.K @ (np.array([p, v]) - xp[:2])
        return float(self.x[0]), float(self.x[1])


class PositionVelocity:
    """Per chosen axis, the reported velocity with its slow part taken from the position: v + c, where c is
    (p_n - p_n-1) / T - (v_n + v_n-1) / 2 low-passed (first order, per axis at ``crossovers_hz``). Where the two agree
    nothing changes; a reported velocity off the position's derivative for seconds is corrected, while the reported
    velocity still carries everything faster than the crossover (no model, no lag added)."""

    def __init__(self, axes: str, crossovers_hz: tuple[float, float, float], dt_s: float) -> None:
        self.idx = [AXES.index(c) for c in axes]
        self.dt_s = dt_s
        self.alpha = np.array([1.0 - math.exp(-2.0 * math.pi * crossovers_hz[i] * dt_s) for i in self.idx])
        self.reset()

    def reset(self) -> None:
        self._last_p: NDArray[np.float64] | None = None
        self._last_v: NDArray[np.float64] | None = None
        self._c = np.zeros(len(self.idx))

    def apply(self, pos_m: NDArray[np.float64], vel_m_s: NDArray[np.float64]) -> NDArray[np.float64]:
        if not self.idx:
            return vel_m_s
        p, v = pos_m[self.idx], vel_m_s[self.idx]
        if self._last_p is not None and self._last_v is not None:   # the difference belongs mid-period
            self._c += self.alpha * ((p - self._last_p) / self.dt_s - 0.5 * (v + self._last_v) - self._c)
        self._last_p, self._last_v = p.copy(), v.copy()
        out = vel_m_s.copy()
        out[self.idx] = v + self._c
        return out


class StateEstimator:
    """Three :class:`AxisKalman` (x, y, z, thesis frame) with gains from the measured noise."""

    def __init__(self, settings: EstimatorSettings, dt_s: float) -> None:
        self.settings, self.dt_s = settings, dt_s
        self._axes: list[AxisKalman] | None = None
        self._levels: tuple[tuple[float, float], ...] | None = None
        self._a_prev = np.zeros(3)
        self._started = False
        self._prior: NDArray[np.float64] | None = None
        self._pv = PositionVelocity(settings.velocity_axes, settings.crossovers_hz, dt_s)

    @property
    def filtering(self) -> bool:
        """True when the filter is in use (noise above the floor), False when it passes through."""
        return self._axes is not None

    @property
    def velocity_noisy(self) -> bool:
        """True when the filter is in use and the velocity noise of some axis reaches
        ``velocity_noise_floor_m_s``: the measured velocity must then not be differenced."""
        floor = self.settings.velocity_noise_floor_m_s
        return self._levels is not None and max(v for _, v in self._levels) >= floor

    def set_noise(self, estimate: NoiseEstimate | None) -> None:
        """Take the noise levels (given ones override the estimate); rebuild the gains if they moved."""
        s = self.settings
        if s.kind == "none":
            return
        sp = [s.position_noise_m] * 3 if s.position_noise_m is not None else (
            list(estimate.position_m) if estimate is not None else [0.0] * 3)
        sv = [s.velocity_noise_m_s] * 3 if s.velocity_noise_m_s is not None else (
            list(estimate.velocity_m_s) if estimate is not None else [0.0] * 3)
        if max(sp) < s.noise_floor_m and max(sv) < s.velocity_noise_floor_m_s:
            self._axes, self._levels = None, None
            return
        levels = tuple((float(p), float(v)) for p, v in zip(sp, sv, strict=True))
        if self._levels is not None and all(
                max(a, 1e-12) / max(b, 1e-12) < REGAIN_RATIO and max(b, 1e-12) / max(a, 1e-12) < REGAIN_RATIO
                for old, new in zip(self._levels, levels, strict=True) for a, b in zip(old, new, strict=True)):
            return
        old = self._axes
        self._axes = [AxisKalman(self.dt_s, p, v, s.accel_noise_m_s2, s.bias_walk_m_s2) for p, v in levels]
        self._levels = levels
        if old is not None:
            for new_axis, old_axis in zip(self._axes, old, strict=True):
                new_axis.x = old_axis.x.copy()
        else:
            self._started = False

    def begin(self, prior_pos_m: NDArray[np.float64] | None = None) -> None:
        """A new iteration: the next measurement initialises the state. ``prior_pos_m``: where the
        vehicle was put (the reset pose, or the settled start): the position starts there unless the
        first measurement is more than PRIOR_SIGMAS noise deviations from it. The steady-state gain
        corrects the position slowly when the velocity is measured well (about 10 s at 5 mm, 0.5 mm/s),
        so starting from one noisy sample would carry that sample's error through the iteration."""
        self._started = False
        self._a_prev = np.zeros(3)
        self._prior = None if prior_pos_m is None else np.asarray(prior_pos_m, dtype=float)
        self._pv.reset()

    def update(self, pos_m: NDArray[np.float64],
               vel_m_s: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Estimated (position, velocity) at this sample from the measured ones."""
        vel_m_s = self._pv.apply(pos_m, vel_m_s)
        if self._axes is None:
            return pos_m, vel_m_s
        if not self._started:
            start = pos_m.copy()
            if self._prior is not None and self._levels is not None:
                sigma = np.array([lv[0] for lv in self._levels])
                near = np.abs(pos_m - self._prior) <= PRIOR_SIGMAS * np.maximum(sigma, MIN_STD_P_M)
                start = np.where(near, self._prior, pos_m)
            for ax, p, v in zip(self._axes, start, vel_m_s, strict=True):
                ax.reset(float(p), float(v))
            self._started = True
            return start, vel_m_s.copy()
        out = [ax.update(float(p), float(v), float(a))
               for ax, p, v, a in zip(self._axes, pos_m, vel_m_s, self._a_prev, strict=True)]
        return np.array([o[0] for o in out]), np.array([o[1] for o in out])

    def command(self, accel_m_s2: NDArray[np.float64]) -> None:
        """The acceleration commanded for the coming period (input of the next prediction)."""
        self._a_prev = np.asarray(accel_m_s2, dtype=float)
