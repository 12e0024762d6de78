"""A periodic residual in a held hover: detect it, cancel it in the hold, start every iteration at its phase.

Why: a vehicle without a reset (the px4 profile) flies each iteration from a hold on its own clock. A
disturbance periodic in the vehicle's time (eq. 5.2: D = 10 + 20 sin(2 pi t), period 1 s, on the plant's
clock) then does two things no table can learn: the hold never settles (our plant in real time: z +-30 mm
at 1 Hz against a 3 mm criterion; the hold's z loop passes 1/|G^-1(j w)| = 24 mm per m/s^2 of it at 1 Hz,
below), and an iteration started at a random phase of it meets a different disturbance each time. The
ground station can see such a residual without the plant's truth, and use it:

- :func:`detect_periodic`: over ``window_s`` of the hold's position error on the vehicle's clock
  (time_boot_ms), detrended, the normalized autocorrelation summed over the axes; periodic when its first
  peak after the first zero crossing (lag P in [min_period_s, max_period_s]) is at least
  ``min_correlation`` and some axis's fitted amplitude at 1/P is above that axis's settle tolerance. P is
  refined to the periodogram's maximum near 1/P.
- :class:`PeriodicFeedforward`: repetitive control at the fundamental, per axis: an acceleration
  Re(c e^{j w t}) added to the hold's command, c updated after each period of error by c -= g E / G(j w),
  E the error's complex amplitude at w over that period and G the hold's own closed loop from an added
  acceleration to position, 1 / (-w^2 + j Kv w + Kv Kp - j Ki / w) (hold.py's cascade near the target).
  The estimate's phase on the vehicle's clock, arg(c e^{j w t}), is the disturbance's phase.
- :func:`phase_wait_steps`: how many control periods to hold until that phase comes back to the one at
  the first iteration's start (at most one period), so that each iteration meets the same disturbance
  from the same (settled) state.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize_scalar

from protocol.frames import rotate_to_heading
from protocol.types import AttitudeThrustTarget, vec3

TRIM_FRAMES = ("body", "ned")


@dataclass(frozen=True)
class PeriodicSettings:
    """[settle] periodic_* keys: detection of a periodic residual in the hold, and what is done with it."""

    enabled: bool = True                 # periodic: detect, cancel, start at the same phase (false: never)
    window_s: float = 4.0                # periodic_window_s: vehicle seconds of hold analysed per detection
    min_period_s: float = 0.2            # periodic_min_period_s
    max_period_s: float = 2.0            # periodic_max_period_s: window_s must cover at least 2 of these
    min_correlation: float = 0.8         # periodic_min_correlation: the autocorrelation's peak at P
    feedforward_gain: float = 0.5        # periodic_feedforward_gain: g of c -= g E / G(j w), per period (0: off)
    in_iteration: bool = True            # periodic_in_iteration: the cancellation also while an iteration flies
    trim_frame: str = "body"             # periodic_trim_frame: "body" or "ned", how the hold's x-y trim is carried
    trim_gain: float = 0.1               # periodic_trim_gain: share (per settle) of a new settle's trim taken in

    def __post_init__(self) -> None:
        if not 0 < self.min_period_s < self.max_period_s or self.window_s < 2 * self.max_period_s:
            raise ValueError("periodic: need 0 < min_period_s < max_period_s and window_s >= 2 max_period_s")
        if not 0 < self.min_correlation <= 1 or not 0 <= self.feedforward_gain <= 1:
            raise ValueError("periodic: min_correlation in (0, 1], feedforward_gain in [0, 1]")
        if not 0 <= self.trim_gain <= 1:
            raise ValueError(f"periodic: trim_gain must lie in [0, 1], got {self.trim_gain}")
        if self.trim_frame not in TRIM_FRAMES:
            raise ValueError(f"periodic: trim_frame must be one of {', '.join(TRIM_FRAMES)}, got {self.trim_frame!r}")


@dataclass(frozen=True)
class PeriodicResidual:
    """What was detected: period, per-axis amplitude (N, E, D) and phase at t = 0 of the vehicle's clock."""

    period_s: float
    amplitude_m: tuple[float, float, float]
    phase_rad: tuple[float, float, float]   # x_i(t) ~ a_i cos(w t + phase_i), t = time_boot_ms / 1000
    correlation: float

    def describe(self) -> str:
        amp = ", ".join(f"{a * 1e3:.1f}" for a in self.amplitude_m)
        return (f"period {self.period_s:.4f} s (autocorrelation {self.correlation:.2f}), amplitude ({amp}) mm "
                "(N, E, D)")


def _detrended(t_s: NDArray[np.float64], x: NDArray[np.float64]) -> NDArray[np.float64]:
    """x minus a least-squares quadratic in t per column (a decaying approach is not a period)."""
    tc = (t_s - t_s.mean()) / max(float(np.ptp(t_s)), 1e-9)
    basis = np.column_stack([np.ones_like(tc), tc, tc * tc])
    coef, *_ = np.linalg.lstsq(basis, x, rcond=None)
    return x - basis @ coef


def _fit(t_s: NDArray[np.float64], x: NDArray[np.float64], omega: float) -> NDArray[np.complex128]:
    """Per column, the complex amplitude z of x ~ Re(z e^{j w t}) + quadratic trend (least squares)."""
    tc = (t_s - t_s.mean()) / max(float(np.ptp(t_s)), 1e-9)
    basis = np.column_stack([np.cos(omega * t_s), -np.sin(omega * t_s), np.ones_like(tc), tc, tc * tc])
    coef, *_ = np.linalg.lstsq(basis, x, rcond=None)
    return np.asarray(coef[0] + 1j * coef[1], dtype=np.complex128)


def _autocorrelation(x: NDArray[np.float64], max_lag: int) -> NDArray[np.float64]:
    """Normalized autocorrelation summed over columns, lags 0..max_lag (overlapping parts only)."""
    r = np.empty(max_lag + 1)
    for lag in range(max_lag + 1):
        a, b = x[:len(x) - lag], x[lag:]
        den = math.sqrt(float(np.sum(a * a)) * float(np.sum(b * b)))
        r[lag] = float(np.sum(a * b)) / den if den > 0 else 0.0
    return r


def detect_periodic(t_s: NDArray[np.float64], error_ned_m: NDArray[np.float64], settings: PeriodicSettings,
                    min_amplitude_m: tuple[float, float, float]) -> PeriodicResidual | None:
    """A periodic residual in samples ``error_ned_m`` (position minus target, N, E, D) one control period apart
    at vehicle times ``t_s``, or None (module doc). ``min_amplitude_m``: per axis, the amplitude that counts."""
    t = np.asarray(t_s, dtype=float)
    x = _detrended(t, np.asarray(error_ned_m, dtype=float))
    dt = float(np.median(np.diff(t)))
    lo, hi = max(1, int(round(settings.min_period_s / dt))), int(round(settings.max_period_s / dt))
    if len(t) < 2 * hi:
        return None
    r = _autocorrelation(x, hi + 1)
    below = np.nonzero(r[:hi + 1] < 0)[0]
    if len(below) == 0:
        return None
    peaks = [k for k in range(max(lo, int(below[0]) + 1), hi + 1) if r[k] >= r[k - 1] and r[k] >= r[k + 1]]
    if not peaks:
        return None
    lag = max(peaks[:1] + [k for k in peaks if r[k] > r[peaks[0]] + 0.05 and k < 1.5 * peaks[0]], key=lambda k: r[k])
    if r[lag] < settings.min_correlation:
        return None
    # refine: the periodogram's maximum within a sample of the lag
    power = lambda period: -float(np.sum(np.abs(_fit(t, x, 2 * math.pi / period)) ** 2))  # noqa: E731
    best = minimize_scalar(power, bounds=((lag - 1) * dt, (lag + 1) * dt), method="bounded",
                           options={"xatol": 1e-6})
    period = float(best.x)
    z = _fit(t, x, 2 * math.pi / period)
    amplitude = np.abs(z)
    if not np.any(amplitude > np.asarray(min_amplitude_m, dtype=float)):
        return None
    return PeriodicResidual(period, vec3(amplitude), vec3(np.angle(z)), float(r[lag]))


def hold_response(omega_rad_s: float, kp_1_s: float, kv_1_s: float, ki_1_s3: float) -> complex:
    """G(j w): position per added acceleration of the hold's cascade near the target, x'' = -Kv Kp x - Kv x'
    - Ki int x + a (hold.py), so G = 1 / (-w^2 + j Kv w + Kv Kp - j Ki / w)."""
    w = omega_rad_s
    return 1.0 / complex(kv_1_s * kp_1_s - w * w, kv_1_s * w - ki_1_s3 / w)


class PeriodicFeedforward:
    """Repetitive control at the fundamental (module doc): ``accel(t)`` to add, ``observe(t, x)`` per sample."""

    def __init__(self, period_s: float, response: tuple[complex, complex, complex], gain: float) -> None:
        self.period_s = period_s
        self.omega = 2.0 * math.pi / period_s
        self.response = np.asarray(response, dtype=np.complex128)
        self.gain = gain
        self.coef = np.zeros(3, dtype=np.complex128)     # acceleration, N, E, D (m/s^2)
        self.updates = 0
        self.frequency_gain = 0.5
        self._last_mid_s: float | None = None
        self._t: list[float] = []
        self._x: list[NDArray[np.float64]] = []

    def accel(self, t_s: float) -> NDArray[np.float64]:
        """The acceleration (N, E, D, m/s^2) to add to the hold's command at vehicle time t_s."""
        return np.real(self.coef * np.exp(1j * self.omega * t_s))

    def jerk(self, t_s: float) -> NDArray[np.float64]:
        """The time derivative of ``accel`` (N, E, D, m/s^3)."""
        return np.real(1j * self.omega * self.coef * np.exp(1j * self.omega * t_s))

    def restart(self) -> None:
        """Forget the samples of a period in progress (the hold was left, or the stepper skipped)."""
        self._t.clear()
        self._x.clear()

    def observe(self, t_s: float, error_ned_m: NDArray[np.float64]) -> None:
        """One sample of position minus target; after a whole period, one update of ``coef``."""
        if self._t and t_s <= self._t[-1]:
            self.restart()
        self._t.append(t_s)
        self._x.append(np.asarray(error_ned_m, dtype=float))
        if self._t[-1] - self._t[0] < self.period_s - 0.5 * (self._t[-1] - self._t[0]) / max(1, len(self._t) - 1):
            return
        t_mid = 0.5 * (self._t[0] + self._t[-1])
        z = _fit(np.asarray(self._t), np.asarray(self._x), self.omega)
        before = self.coef.copy()
        self.coef = self.coef - self.gain * z / self.response
        self.updates += 1
        self.restart()
        self._track_frequency(before, t_mid)

    def _track_frequency(self, before: NDArray[np.complex128], t_mid_s: float) -> None:
        """The detected period is only as good as a few seconds of hold allow (1.0084 s for eq. 5.2's 1 s from a
        4 s window of an approach); a frequency off by dw turns the disturbance's phasor by dw per second in the
        estimate's frame, which c follows one update late. Half of that turn per second goes into w (c re-expressed
        so that c e^{j w t} is unchanged at the period's middle)."""
        if self.updates < 3 or self._last_mid_s is None:
            self._last_mid_s = t_mid_s
            return
        axis = int(np.argmax(np.abs(self.coef)))
        if abs(before[axis]) <= 0:
            self._last_mid_s = t_mid_s
            return
        turn = float(np.angle(self.coef[axis] * np.conj(before[axis])))
        dw = self.frequency_gain * turn / max(t_mid_s - self._last_mid_s, 1e-3)
        self.coef = self.coef * np.exp(-1j * dw * t_mid_s)
        self.omega += dw
        self.period_s = 2.0 * math.pi / self.omega
        self._last_mid_s = t_mid_s

    def phase_rad(self, t_s: float) -> float:
        """The estimated disturbance's phase at vehicle time t_s, on the axis where it is largest."""
        axis = int(np.argmax(np.abs(self.coef)))
        return float(np.angle(self.coef[axis] * np.exp(1j * self.omega * t_s)))


def phase_wait_steps(phase_now_rad: float, phase_ref_rad: float, period_s: float, dt_s: float) -> int:
    """Control periods to wait from phase_now to phase_ref of a period_s cycle: in [0, period_s / dt_s)."""
    ahead = (phase_ref_rad - phase_now_rad) % (2.0 * math.pi)
    steps = int(round(ahead / (2.0 * math.pi) * period_s / dt_s))
    return steps % max(1, int(round(period_s / dt_s)))


Response = tuple[complex, complex, complex]


class PeriodicHold:
    """A vehicle's periodic residual across its holds: detection (once, reported once), its cancellation in every
    hold after that, and the start phase of the first iteration, which later iterations wait for."""

    def __init__(self, settings: PeriodicSettings, response_at: Callable[[float], Response],
                 zone_m: float, say: Callable[[str], None]) -> None:
        self.settings = settings
        self.response_at = response_at        # G(j w) per axis for a frequency w (rad/s)
        self.zone_m = zone_m                  # samples count only within this of the target on every axis
        self.say = say
        self.detected: PeriodicResidual | None = None
        self.feedforward: PeriodicFeedforward | None = None
        self.reference_phase_rad: float | None = None
        self.trim_accel_ned_m_s2 = np.zeros(3)   # the settled hold's integral term (N, E, D), set by the fly-back
        self.trim_yaw_rad = 0.0                  # the measured heading at which it was taken (set_trim)
        self.trims = 0                           # settles whose trim was taken in (set_trim)
        self._t: list[float] = []
        self._x: list[NDArray[np.float64]] = []

    def accel(self, t_s: float) -> NDArray[np.float64] | None:
        """The acceleration to add to the hold's command at vehicle time t_s (None before a detection)."""
        return None if self.feedforward is None else self.feedforward.accel(t_s)

    def restart(self) -> None:
        """Samples before this are not contiguous with the next (a new hold, a skip of the stepper)."""
        self._t.clear()
        self._x.clear()
        if self.feedforward is not None:
            self.feedforward.restart()

    def observe(self, t_s: float, error_ned_m: NDArray[np.float64], tols_m: tuple[float, float, float],
                dt_s: float) -> None:
        """One hold sample (position minus target, vehicle time); detects, then feeds the cancellation."""
        if not self.settings.enabled:
            return
        err = np.asarray(error_ned_m, dtype=float)
        if np.any(np.abs(err) > self.zone_m) or (self._t and t_s - self._t[-1] > 2.5 * dt_s):
            self.restart()
            if np.any(np.abs(err) > self.zone_m):
                return
        if self.feedforward is not None:
            self.feedforward.observe(t_s, err)
            self._t.append(t_s)             # only for the contiguity check
            del self._t[:-1]
            return
        self._t.append(t_s)
        self._x.append(err)
        n = int(round(self.settings.window_s / dt_s))
        if len(self._t) < n or (len(self._t) - n) % max(1, n // 4):
            return
        found = detect_periodic(np.asarray(self._t[-n:]), np.asarray(self._x[-n:]), self.settings, tols_m)
        del self._t[:-n], self._x[:-n]
        if found is None:
            return
        self.detected = found
        self.say(f"periodic residual in the hold: {found.describe()}; cancelled in the hold from here on "
                 f"(gain {self.settings.feedforward_gain:g} per period), each iteration started at the same phase "
                 "of it on the vehicle's clock")
        if self.settings.feedforward_gain > 0:
            self.feedforward = PeriodicFeedforward(found.period_s, self.response_at(2 * math.pi / found.period_s),
                                                   self.settings.feedforward_gain)

    def start_wait_steps(self, t_s: float, dt_s: float) -> int:
        """Control periods to hold before the iteration starts: 0 without a periodic residual or at the first
        iteration (its phase becomes the reference), else until that phase comes back (< one period)."""
        ff = self.feedforward
        if ff is None or ff.updates == 0:
            return 0
        phase = ff.phase_rad(t_s)
        if self.reference_phase_rad is None:
            self.reference_phase_rad = phase
            return 0
        return phase_wait_steps(phase, self.reference_phase_rad, ff.period_s, dt_s)

    def set_trim(self, accel_ned_m_s2: NDArray[np.float64], yaw_rad: float) -> None:
        """A settled hold's integral term (N, E, D, m/s^2) at the measured heading ``yaw_rad`` (rad): the first is
        the trim, later ones move it by ``trim_gain`` of the difference (in ``trim_frame``).

        Why not each settle's own: the integral at the moment a settle passes is the vehicle's offset plus the
        hold's own transient, and the x-y loop of the px4 tuning (Kp 0.125 g: 8 mm per 0.01 m/s^2) turns its
        scatter into an error no table can learn: body-frame trims of -0.519 to -0.532 m/s^2 forward over 7
        settles (session 10, the px4 profile through the 20 +- 5 ms relay), and x at t = 5 s followed the
        step from one to the next (+8.7 mm/s^2 forward: x +3.3 -> -7.4 mm, iterations 4 -> 5)."""
        new, old, g = np.asarray(accel_ned_m_s2, dtype=float).copy(), self.trim_accel_ned_m_s2, self.settings.trim_gain
        if self.trims == 0 or g == 1.0:
            self.trim_accel_ned_m_s2, self.trim_yaw_rad = new, float(yaw_rad)
        elif self.settings.trim_frame == "ned":
            self.trim_accel_ned_m_s2 = old + g * (new - old)
        else:       # in the body: the old trim at its heading, the new one at this one
            old_fwd, old_right = rotate_to_heading(float(old[0]), float(old[1]), self.trim_yaw_rad)
            new_fwd, new_right = rotate_to_heading(float(new[0]), float(new[1]), yaw_rad)
            fwd, right = old_fwd + g * (new_fwd - old_fwd), old_right + g * (new_right - old_right)
            north, east = rotate_to_heading(fwd, right, -yaw_rad)          # back to NED at this heading
            self.trim_accel_ned_m_s2 = np.array([north, east, float(old[2] + g * (new[2] - old[2]))])
            self.trim_yaw_rad = float(yaw_rad)
        self.trims += 1

    def trim_forward_right_m_s2(self, yaw_rad: float) -> tuple[float, float]:
        """The x-y trim in the frame turned by the vehicle's heading ``yaw_rad`` (forward, right; m/s^2).

        ``trim_frame = "body"``: the trim turns with the vehicle, as it was at the settled heading. The hold's
        integral takes up a tilt offset of the vehicle's own (eq. 5.2's mean roll and pitch torque against the
        attitude loop: 0.74 m/s^2, 4.3 deg, on ``sitl-plant --autopilot px4``), fixed in the body, and the
        heading is not held in an iteration: the take-off turned 7 deg in iteration 1 and 2.7 in iteration 2
        from starts 5.5 deg apart (-27.0 and -21.5 deg), so a trim kept in NED was 0.74 x 0.12 = 0.09 m/s^2
        off by the end, by a different amount every iteration (feedback only, through the 20 +- 5 ms relay:
        x at t = 5 s -33.4 then -8.6 mm with the same table). ``"ned"``: fixed in NED (a wind)."""
        n, e = float(self.trim_accel_ned_m_s2[0]), float(self.trim_accel_ned_m_s2[1])
        frame_yaw = self.trim_yaw_rad if self.settings.trim_frame == "body" else yaw_rad
        return rotate_to_heading(n, e, frame_yaw)

    def corrected(self, target: AttitudeThrustTarget, t_s: float, yaw_rad: float,
                  gravity_m_s2: float) -> AttitudeThrustTarget:
        """An iteration's setpoint with the hold's cancellation added (``in_iteration``; unchanged before a detection):
        the learner's Q-filter (the px4 tuning's 1 Hz) halves a 1 Hz disturbance in its tables every iteration,
        so it cannot learn eq. 5.2's push; this cancels its fundamental as the hold measured it, with the settled
        hold's trim (without it the trim's end at t = 0 was a step of the push's 1 m/s^2 mean, and z peaked at
        4.4-10 mm at 0.16 s in iterations 2-12, growing), and the learner learns what remains. Small angles:
        pitch -a_fwd / g, roll a_right / g with their rates, thrust -a_down
        along the body axis."""
        ff = self.feedforward
        if ff is None or ff.updates == 0 or not self.settings.in_iteration:
            return target
        a, j = ff.accel(t_s), ff.jerk(t_s)
        a_fwd, a_right = rotate_to_heading(float(a[0]), float(a[1]), yaw_rad)
        trim_fwd, trim_right = self.trim_forward_right_m_s2(yaw_rad)
        a_fwd, a_right = a_fwd + trim_fwd, a_right + trim_right
        a_down = float(a[2] + self.trim_accel_ned_m_s2[2])
        j_fwd, j_right = rotate_to_heading(float(j[0]), float(j[1]), yaw_rad)
        tilt = math.cos(target.roll_rad) * math.cos(target.pitch_rad)
        return replace(target, roll_rad=target.roll_rad + a_right / gravity_m_s2,
                       pitch_rad=target.pitch_rad - a_fwd / gravity_m_s2,
                       roll_rate_rad_s=target.roll_rate_rad_s + j_right / gravity_m_s2,
                       pitch_rate_rad_s=target.pitch_rate_rad_s - j_fwd / gravity_m_s2,
                       specific_thrust_m_s2=target.specific_thrust_m_s2 - a_down / tilt)
