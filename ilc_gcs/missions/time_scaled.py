"""The same path flown slower: the best feasible version of a mission a vehicle cannot fly as given (issue 10).

``TimeScaledTrajectory(base, factor)`` is ``base`` flown in ``factor`` x its duration: position
p(t) = p_base(t / factor), so velocity v_base / factor and acceleration a_base / factor^2 (the chain rule
on eq. 4.86's f(t / factor)). Its name says the factor (``circle_x1.5``), so a memory learned on the
stretched path is never taken for the mission's own, nor the other way round (the trajectory digest of
memory/sync.py differs too). Factor 1 is the mission itself, name included.

``required_specific_force_m_s2`` and ``feasible_time_scale`` decide the factor from what the ground station
knows before it flies: the vehicle's maximum specific thrust (g / its published hover thrust) against the
mission's peak |a_d + (g + margin) e_z|, the margin being kept on the vertical for disturbance rejection
(height first: the z channel has the thrust before the tilt, quad_outer.py).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ilc_gcs.missions.base import FloatArray, Trajectory, TrajectorySample, as_times, sample_on_grid

GRAVITY_M_S2 = 9.81


def scaled_name(name: str, factor: float) -> str:
    """``name`` for factor 1, else ``name_x<factor>`` (``circle_x1.25``)."""
    return name if factor == 1.0 else f"{name}_x{factor:g}"


@dataclass(frozen=True)
class TimeScaledTrajectory:
    """``base`` in ``factor`` x the time: pos(t) = base.pos(t / factor), vel / factor, acc / factor^2."""

    base: Trajectory
    factor: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.factor) and self.factor >= 1.0):
            raise ValueError(f"time-scale factor must be finite and >= 1 (slower, never faster), got {self.factor!r}")

    @property
    def name(self) -> str:
        return scaled_name(self.base.name, self.factor)

    @property
    def duration_s(self) -> float:
        return self.base.duration_s * self.factor

    @property
    def initial_pos_m(self) -> FloatArray:
        return self.base.initial_pos_m

    def sample(self, t_s: FloatArray) -> TrajectorySample:
        t = as_times(t_s)
        if self.factor == 1.0:
            return self.base.sample(t)
        s = self.base.sample(t / self.factor)
        return TrajectorySample(t_s=t, pos_m=s.pos_m, vel_m_s=s.vel_m_s / self.factor,
                                acc_m_s2=s.acc_m_s2 / self.factor**2, yaw_rad=s.yaw_rad)


def required_specific_force_m_s2(trajectory: Trajectory, dt_s: float, factor: float = 1.0,
                                 margin_m_s2: float = 0.0) -> float:
    """The peak specific force max_t |a_d(t / factor) / factor^2 + (g + margin) e_z| (thesis Z up), m/s^2: what
    the rotors' collective must give to follow the mission (eq. 3.12's translation, u1 = m |a + g e_z|) with
    ``margin_m_s2`` more on the vertical held back for the disturbance."""
    s = sample_on_grid(TimeScaledTrajectory(trajectory, factor), dt_s)
    force = s.acc_m_s2 + np.array([0.0, 0.0, GRAVITY_M_S2 + margin_m_s2])
    return float(np.max(np.linalg.norm(force, axis=1)))


@dataclass(frozen=True)
class FeasibilityRule:
    """When and how much a mission is stretched before it is flown ([mission] keys, ilc_gcs/config.py).

    feasible: peak |a_d + (g + margin_m_s2) e_z| <= max specific thrust; else the smallest factor among
    1 + k step (k = 1, 2, ...) up to max_factor that is. The margin is an allowance for disturbance rejection
    and attitude authority, not a measurement of the disturbance (the ground station does not know it).
    Default 4 m/s^2, measured (docs/gcs_gains.md, mass +30 %, inertia +20 %, full eq. 5.2): eq. 5.2's d1 peak
    alone, 3 m/s^2, chose x1.25 for the circle, whose iteration 1 then aborted at the position bound (1.94 m
    at t = 13.0 s, rotors 66 % saturated), x1.5 flies; above 4.14 the nominal OS4's spatial circle (18.6 of its
    18.75 m/s^2 at 4) would be stretched too, which it does not need at half eq. 5.2."""

    margin_m_s2: float = 4.0
    max_factor: float = 2.0
    step: float = 0.25

    def __post_init__(self) -> None:
        if not (math.isfinite(self.margin_m_s2) and self.margin_m_s2 >= 0):
            raise ValueError(f"feasibility margin must be >= 0 m/s^2, got {self.margin_m_s2!r}")
        if not (math.isfinite(self.max_factor) and self.max_factor >= 1):
            raise ValueError(f"max time scale must be >= 1, got {self.max_factor!r}")
        if not (math.isfinite(self.step) and self.step > 0):
            raise ValueError(f"time-scale step must be > 0, got {self.step!r}")

    def factors(self) -> list[float]:
        """1, then 1 + step, 1 + 2 step, ... up to max_factor (which is always the last)."""
        n = int(math.floor((self.max_factor - 1.0) / self.step + 1e-9))
        out = [1.0 + k * self.step for k in range(n + 1)]
        return out if out[-1] == self.max_factor else [*out, self.max_factor]


@dataclass(frozen=True)
class FeasibilityDecision:
    """The factor chosen and the figures it was chosen on (m/s^2)."""

    factor: float
    required_m_s2: float          # peak specific force of the mission as given, margin included
    available_m_s2: float         # the vehicle's maximum specific thrust
    scaled_required_m_s2: float   # ... of the stretched mission, margin included

    @property
    def feasible(self) -> bool:
        """The stretched mission (or the mission itself) fits."""
        return self.scaled_required_m_s2 <= self.available_m_s2

    def message(self, mission: str) -> str | None:
        """What is said, once, when the mission is not flown as given; None when it is."""
        if self.factor == 1.0:
            return None
        fits = "" if self.feasible else " (still beyond it at the largest factor allowed)"
        return (f"mission infeasible for this vehicle: {mission} needs {self.required_m_s2:.1f} m/s^2 of "
                f"{self.available_m_s2:.1f} (peak |a + g| with the margin); flying it {self.factor:g} x slower"
                f"{fits}")


def feasible_time_scale(trajectory: Trajectory, dt_s: float, available_m_s2: float,
                        rule: FeasibilityRule = FeasibilityRule()) -> FeasibilityDecision:
    """The smallest factor of ``rule`` at which the mission's peak specific force plus the margin fits in
    ``available_m_s2`` (the largest factor if none does); factor 1 exactly when the mission fits as given."""
    if not (math.isfinite(available_m_s2) and available_m_s2 > 0):
        raise ValueError(f"available specific thrust must be > 0 m/s^2, got {available_m_s2!r}")
    required = required_specific_force_m_s2(trajectory, dt_s, 1.0, rule.margin_m_s2)
    scaled = required
    factor = 1.0
    for factor in rule.factors():
        scaled = required_specific_force_m_s2(trajectory, dt_s, factor, rule.margin_m_s2)
        if scaled <= available_m_s2:
            break
    return FeasibilityDecision(factor, required, available_m_s2, scaled)
