"""The vehicle-profile seam: how the ground station arms, enters its setpoint mode, normalizes thrust,
brings a vehicle to a mission's initial state and stops it, per autopilot.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Protocol

import numpy as np
from numpy.typing import NDArray

from protocol.types import VehicleState, vec3

from ..link import Stepper, VehicleLink

if TYPE_CHECKING:
    from .settle import HoverNoise, VehicleNoise


@dataclass(frozen=True)
class ThrustModel:
    """Specific thrust (m/s^2, hover = g) -> SET_ATTITUDE_TARGET thrust (0..1 of the maximum).

    thrust_norm = hover_thrust_norm * a / g: at hover the vehicle's own hover thrust, scaled
    linearly to its maximum (thrust = 1), so a_max = g / hover_thrust_norm.
    """

    hover_thrust_norm: float
    gravity_m_s2: float = 9.81

    def __post_init__(self) -> None:
        if not (math.isfinite(self.hover_thrust_norm) and 0.05 <= self.hover_thrust_norm <= 0.95):
            raise ValueError(f"hover thrust {self.hover_thrust_norm!r} is not a plausible normalized thrust "
                             "(0.05..0.95)")

    @property
    def max_specific_thrust_m_s2(self) -> float:
        return self.gravity_m_s2 / self.hover_thrust_norm

    def normalized(self, specific_thrust_m_s2: float) -> float:
        return min(max(self.hover_thrust_norm * specific_thrust_m_s2 / self.gravity_m_s2, 0.0), 1.0)


@dataclass(frozen=True)
class SettleCriterion:
    """When a vehicle that has no reset counts as back at the initial state (settle.py judges it).

    Settled: over a window of ``hold_s``, the mean position within ``position_tol_m`` of the initial
    position on every axis, the speed measured from the position (first to last sample) below
    ``speed_tol_m_s``, and roll and pitch below ``tilt_tol_rad``; give up (error naming the failing
    test and the observed values) after ``timeout_s``. With a measured rest noise, :meth:`scaled`
    raises each tolerance to ``k_sigma`` times the vehicle's own standard deviation (the given
    tolerances are then floors). Defaults: 3 mm, 1 cm/s, 2 deg, 0.5 s, 30 s, k = 3. The position
    tolerance is a floor under every iteration's max error (the error at t = 0 cannot be learned away).
    """

    position_tol_m: float = 0.003
    speed_tol_m_s: float = 0.01
    tilt_tol_rad: float = math.radians(2.0)
    hold_s: float = 0.5
    timeout_s: float = 30.0
    k_sigma: float = 3.0
    rest_s: float = 3.0               # vehicle seconds of telemetry at rest to measure the noise (0: don't)
    # the rest noise's position sd about a least-squares line (True: a steady drift, as ArduCopter's estimate
    # converging after readiness, is not counted) or about the mean (False: an estimate that wanders below
    # 0.1 Hz, PX4 SIH's, wanders in flight too: that wander is its noise; settle.measure_rest_noise)
    rest_detrend: bool = True
    axis_tol_m: tuple[float, float, float] | None = None    # per axis (N, E, D), set by scaled()
    # no position tolerance above this share of the position-error bound at the initial state (the safety
    # monitor's: at most the height above ground): an iteration that starts 1.7 m off (3 sigma of PX4 SIH's
    # hover wander) against a 1.6 m bound aborts in its first seconds (session 11)
    max_start_offset_share: float = 0.25
    start_bound_m: float = math.inf     # that bound, set by limited_by() once the ground is known
    # a settle not passed after this share of timeout_s passes from then on within relax_factor x the criterion,
    # and once half the time left has gone too, within relax_factor^2 x (the position always at most the start-
    # offset cap): PX4 SIH's hover wander held a 4.77 cm/s window against 4.71 cm/s for 60 s and ended the run
    # (session 12); with two CPU hogs beside it a settle's best 2 x window was 188 mm against 173 mm and 7.27
    # against 7.19 cm/s (session 14); a start a little further off beats no run
    relax_after_share: float = 0.5
    relax_factor: float = 2.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_start_offset_share) and self.max_start_offset_share > 0):
            raise ValueError(f"max_start_offset_share must be > 0, got {self.max_start_offset_share!r}")
        if not (0.0 < self.relax_after_share <= 1.0):
            raise ValueError(f"relax_after_share must lie in (0, 1], got {self.relax_after_share!r}")
        if not (math.isfinite(self.relax_factor) and self.relax_factor >= 1.0):
            raise ValueError(f"relax_factor must be finite and >= 1 (1: never relax), got {self.relax_factor!r}")

    def relaxed(self, level: int = 1) -> "SettleCriterion":
        """Every tolerance times relax_factor^level (the position still at most the start-offset cap)."""
        f = self.relax_factor ** level
        return replace(self, axis_tol_m=vec3(f * t for t in self.position_tols_m()),
                       speed_tol_m_s=f * self.speed_tol_m_s, tilt_tol_rad=f * self.tilt_tol_rad)

    def relax_starts(self) -> tuple[float, ...]:
        """The shares of timeout_s at which relaxed(1) and relaxed(2) take over: relax_after_share, then half
        of the time left; none when relax_factor is 1 (never relax) or relax_after_share is 1."""
        if self.relax_factor <= 1.0 or self.relax_after_share >= 1.0:
            return ()
        return self.relax_after_share, (1.0 + self.relax_after_share) / 2.0

    def describe_relaxed(self, level: int) -> str:
        """What relaxed(level) is and since when, for the lines that say a settle passed (or failed) relaxed."""
        return (f"{self.relax_factor ** level:g} x the criterion (not met in its first "
                f"{self.relax_starts()[level - 1] * self.timeout_s:g} s: [settle] relax_after_share, relax_factor)")

    def position_tols_m(self) -> tuple[float, float, float]:
        """The position tolerance per axis (N, E, D), at most max_start_offset_share x start_bound_m."""
        tols = self.axis_tol_m if self.axis_tol_m is not None else (self.position_tol_m,) * 3
        cap = self.start_offset_cap_m()
        return vec3(min(t, cap) for t in tols)

    def start_offset_cap_m(self) -> float:
        """The largest position tolerance the start bound allows (inf before it is known)."""
        return self.max_start_offset_share * self.start_bound_m

    def limited_by(self, bound_m: float) -> "SettleCriterion":
        """This criterion with the position-error bound at the initial state known."""
        return replace(self, start_bound_m=float(bound_m))

    def scaled(self, noise: "VehicleNoise") -> "SettleCriterion":
        """Tolerances max(floor, k sigma): per axis from that axis's position sd; the speed from the
        standard error of a least-squares slope over the window, sd sqrt(12 / n) / hold_s (n samples at 100 Hz)."""
        axis = vec3(max(self.position_tol_m, self.k_sigma * sd) for sd in noise.position_sd_m)
        n = max(3.0, self.hold_s * 100.0)
        speed = max(self.speed_tol_m_s, self.k_sigma * max(noise.position_sd_m) * math.sqrt(12.0 / n) / self.hold_s)
        return replace(self, axis_tol_m=axis, speed_tol_m_s=speed)

    def widened(self, hover: "HoverNoise") -> "SettleCriterion":
        """Tolerances raised to k sigma of what the vehicle's estimate does in a held hover (settle.HoverNoise),
        where that is more than at rest (PX4 SIH: its EKF's estimate wanders by decimetres, the vehicle with it)."""
        axis = vec3(max(t, self.k_sigma * r)
                    for t, r in zip(self.position_tols_m(), hover.position_rms_m, strict=True))
        return replace(self, axis_tol_m=axis, speed_tol_m_s=max(self.speed_tol_m_s, self.k_sigma * hover.speed_rms_m_s),
                       tilt_tol_rad=max(self.tilt_tol_rad, self.k_sigma * hover.tilt_rms_rad))

    def describe(self) -> str:
        pos = "/".join(f"{t * 1e3:.1f}" for t in self.position_tols_m())
        raw = self.axis_tol_m if self.axis_tol_m is not None else (self.position_tol_m,) * 3
        cap = self.start_offset_cap_m()
        capped = (f" (capped at {cap * 1e3:.0f} mm: {self.max_start_offset_share:g} of the position bound "
                  f"{self.start_bound_m:.2f} m at the initial state)" if any(t > cap for t in raw) else "")
        return (f"{pos} mm (N/E/D){capped}, {self.speed_tol_m_s * 1e2:.2f} cm/s (from position), "
                f"{math.degrees(self.tilt_tol_rad):.1f} deg, for {self.hold_s:g} s, within {self.timeout_s:g} s")


class VehicleProfile(Protocol):
    """One autopilot as the fly runner sees it."""

    name: str
    thrust: ThrustModel

    @property
    def lockstep(self) -> bool:
        """True when the vehicle advances one control period per setpoint (simulation only)."""
        ...

    def prepare(self, link: VehicleLink, control_rate_hz: float) -> None:
        """Read hover thrust and whatever else is needed; set the message intervals."""
        ...

    def make_stepper(self, link: VehicleLink, control_rate_hz: float) -> Stepper: ...

    def limit_start_offset(self, bound_m: float) -> None:
        """The safety monitor's position-error bound at the initial state (m), once the ground is known: no
        settle lets an iteration start further off than SettleCriterion.max_start_offset_share of it."""
        ...

    def start(self, link: VehicleLink, stepper: Stepper, initial_ned_m: NDArray[np.float64], yaw_rad: float) -> None:
        """Arm and enter the setpoint mode; CommandRefused carries the vehicle's reason."""
        ...

    def to_initial_state(self, link: VehicleLink, stepper: Stepper, initial_ned_m: NDArray[np.float64],
                         yaw_rad: float) -> VehicleState:
        """Bring the vehicle to rest at the initial state; returns the state at mission time 0."""
        ...

    def hover(self, link: VehicleLink, stepper: Stepper, duration_s: float) -> None:
        """Level and hover where it is (after an abort)."""
        ...

    def stop(self, link: VehicleLink, stepper: Stepper | None, land: bool) -> None:
        """End of run or abort: never leave it armed without setpoints (land, or hand over to a hold mode)."""
        ...
