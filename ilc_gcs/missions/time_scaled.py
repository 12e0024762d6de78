"""The same path flown slower: the best feasible version of a mission a vehicle cannot fly as given (issue 10).

``TimeScaledTrajectory(base, factor)`` is ``base`` flown in ``factor`` x its duration: position
p(t) = p_base(t / factor), so velocity v_base / factor and acceleration a_base / factor^2 (the chain rule
on eq. 4.86's f(t / factor)). Its name says the factor (``circle_x1.5``), so a memory learned on the
stretched path is never taken for the mission's own, nor the other way round (the trajectory digest of
memory/sync.py differs too). Factor 1 is the mission itself, name included.

``required_specific_force_m_s2`` and ``feasible_time_scale`` decide the factor from what the ground station
knows before it flies: the vehicle's maximum specific thrust (g / its published hover thrust) against the
mission's peak |a_d + (g + margin) e_z|, the margin being kept on the vertical for disturbance rejection
(height first: the z channel has the thrust before the tilt, quad_outer.py), and the mission's peak horizontal
acceleration against ``horizontal_budget_m_s2``: the tilt height first leaves, sqrt(T^2 - (g + margin)^2), in
full on a vehicle with thrust to spare, shrunk in proportion on one whose spare thrust above hover and the
margin is below ``spare_share`` of its maximum (session 8: near the limit the differentials that hold the
attitude against the disturbance saturate the rotors in hover already, and every change of tilt costs thrust
the vertical norm does not see: docs/gcs_gains.md).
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


def peak_horizontal_acceleration_m_s2(trajectory: Trajectory, dt_s: float, factor: float = 1.0) -> float:
    """max_t |(a_x, a_y)(t / factor)| / factor^2 (m/s^2): the horizontal part of eq. 4.86's acceleration."""
    s = sample_on_grid(TimeScaledTrajectory(trajectory, factor), dt_s)
    return float(np.max(np.linalg.norm(s.acc_m_s2[:, :2], axis=1)))


def horizontal_budget_m_s2(available_m_s2: float, margin_m_s2: float, spare_share: float) -> float:
    """The horizontal acceleration a path may ask of a vehicle of maximum specific thrust T = ``available_m_s2``
    (m/s^2): sqrt(T^2 - V^2) with V = g + margin (what height first leaves the tilt), times
    min(1, (T - V) / (spare_share T)): in full while the spare thrust T - V is at least ``spare_share`` of T,
    shrunk in proportion below that; 0 when V >= T. ``spare_share`` 0 gives the full tilt budget always."""
    v = GRAVITY_M_S2 + margin_m_s2
    if v >= available_m_s2:
        return 0.0
    tilt = math.sqrt(available_m_s2 ** 2 - v ** 2)
    if spare_share <= 0.0:
        return tilt
    return tilt * min(1.0, (available_m_s2 - v) / (spare_share * available_m_s2))


@dataclass(frozen=True)
class FeasibilityRule:
    """When and how much a mission is stretched before it is flown ([mission] keys, ilc_gcs/config.py).

    feasible: peak |a_d + (g + margin_m_s2) e_z| <= max specific thrust; else the smallest factor among
    1 + k step (k = 1, 2, ...) up to max_factor that is. The margin is an allowance for disturbance rejection
    and attitude authority, not a measurement of the disturbance (the ground station does not know it).
    Default 4 m/s^2, measured (docs/gcs_gains.md, mass +30 %, inertia +20 %, full eq. 5.2): eq. 5.2's d1 peak
    alone, 3 m/s^2, chose x1.25 for the circle, whose iteration 1 then aborted at the position bound (1.94 m
    at t = 13.0 s, rotors 66 % saturated), x1.5 flies; above 4.14 the nominal OS4's spatial circle (18.6 of its
    18.75 m/s^2 at 4) would be stretched too, which it does not need at half eq. 5.2.

    And: peak |(a_x, a_y)| <= horizontal_budget_m_s2(T, margin_m_s2, spare_share) (dimensionless share of T).
    Default 0.2, measured (session 8, the same vehicle, over MAVLink, lockstep): its spare thrust is 0.61 of
    14.4 m/s^2 (4 %), so 0.87 of the 4.14 m/s^2 of tilt is kept; the missions flown with a peak horizontal
    acceleration up to 0.82 m/s^2 (xy x2, circle x3: 0.77) learn like the nominal ones, falling every
    iteration with the rotors saturated no more than in hover (44-45 %), those at 0.91-3.3 (xy_long x2, circle
    x2.75 .. x1.5, xy as given) go up and down by 10-50 % between iterations at 47-69 %. Every vehicle with
    20 % or more to spare (the OS4: 26 %, PX4's default hover 0.5: 30 %) keeps the whole tilt budget: its
    factors are those of the vertical test alone. max_factor 3 (was 2): the circle needs x3 by this test."""

    margin_m_s2: float = 4.0
    max_factor: float = 3.0
    step: float = 0.25
    spare_share: float = 0.2

    def __post_init__(self) -> None:
        if not (math.isfinite(self.margin_m_s2) and self.margin_m_s2 >= 0):
            raise ValueError(f"feasibility margin must be >= 0 m/s^2, got {self.margin_m_s2!r}")
        if not (math.isfinite(self.max_factor) and self.max_factor >= 1):
            raise ValueError(f"max time scale must be >= 1, got {self.max_factor!r}")
        if not (math.isfinite(self.step) and self.step > 0):
            raise ValueError(f"time-scale step must be > 0, got {self.step!r}")
        if not (math.isfinite(self.spare_share) and 0.0 <= self.spare_share <= 1.0):
            raise ValueError(f"feasibility spare share must lie in [0, 1], got {self.spare_share!r}")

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
    horizontal_m_s2: float = 0.0          # peak horizontal acceleration of the mission as given
    horizontal_budget_m_s2: float = math.inf  # what the vehicle leaves it (horizontal_budget_m_s2)
    scaled_horizontal_m_s2: float = 0.0   # ... of the stretched mission

    @property
    def feasible(self) -> bool:
        """The stretched mission (or the mission itself) fits."""
        return (self.scaled_required_m_s2 <= self.available_m_s2
                and self.scaled_horizontal_m_s2 <= self.horizontal_budget_m_s2)

    def message(self, mission: str) -> str | None:
        """What is said, once, when the mission is not flown as given; None when it is."""
        if self.factor == 1.0:
            return None
        fits = "" if self.feasible else " (still beyond it at the largest factor allowed)"
        if self.required_m_s2 > self.available_m_s2:
            need = (f"{mission} needs {self.required_m_s2:.1f} m/s^2 of {self.available_m_s2:.1f} (peak |a + g| with"
                    " the margin)")
        else:
            need = (f"{mission} needs {self.horizontal_m_s2:.2f} m/s^2 of horizontal acceleration, "
                    f"{self.horizontal_budget_m_s2:.2f} left by {self.available_m_s2:.1f} (short of spare thrust)")
        return f"mission infeasible for this vehicle: {need}; flying it {self.factor:g} x slower{fits}"


def feasible_time_scale(trajectory: Trajectory, dt_s: float, available_m_s2: float,
                        rule: FeasibilityRule = FeasibilityRule()) -> FeasibilityDecision:
    """The smallest factor of ``rule`` at which the mission's peak specific force plus the margin fits in
    ``available_m_s2`` and its peak horizontal acceleration in ``horizontal_budget_m_s2`` (the largest factor if
    none does); factor 1 exactly when the mission fits as given."""
    if not (math.isfinite(available_m_s2) and available_m_s2 > 0):
        raise ValueError(f"available specific thrust must be > 0 m/s^2, got {available_m_s2!r}")
    budget = horizontal_budget_m_s2(available_m_s2, rule.margin_m_s2, rule.spare_share)
    required = required_specific_force_m_s2(trajectory, dt_s, 1.0, rule.margin_m_s2)
    horizontal = peak_horizontal_acceleration_m_s2(trajectory, dt_s)
    scaled, scaled_h = required, horizontal
    factor = 1.0
    for factor in rule.factors():
        scaled = required_specific_force_m_s2(trajectory, dt_s, factor, rule.margin_m_s2)
        scaled_h = horizontal / factor ** 2
        if scaled <= available_m_s2 and scaled_h <= budget:
            break
    return FeasibilityDecision(factor, required, available_m_s2, scaled, horizontal, budget, scaled_h)
