"""OS4 quadrotor parameters (thesis Table 3-2) as a frozen dataclass, each field overridable."""
from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any


@dataclass(frozen=True)
class QuadParams:
    """Physical parameters of the quadrotor, SI units (Table 3-2)."""

    arm_length_m: float = 0.232
    mass_kg: float = 0.52
    gravity_m_s2: float = 9.81
    thrust_coeff_n_s2: float = 3.13e-5      # b: thrust = b * Omega^2
    drag_coeff_nm_s2: float = 7.5e-7        # d: drag torque = d * Omega^2
    ixx_kg_m2: float = 6.228e-3
    iyy_kg_m2: float = 6.225e-3
    izz_kg_m2: float = 1.121e-2
    rotor_inertia_kg_m2: float = 6e-5       # J_r
    omega_max_rad_s: float = 279.0
    motor_time_constant_s: float = 0.0      # first-order motor lag; 0 = off
    linear_drag_n_s_m: float = 0.0          # translational drag; 0 = off

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"QuadParams.{f.name} must be a finite number, got {v!r}")
        for name in ("arm_length_m", "mass_kg", "gravity_m_s2", "thrust_coeff_n_s2", "drag_coeff_nm_s2",
                     "ixx_kg_m2", "iyy_kg_m2", "izz_kg_m2", "omega_max_rad_s"):
            if getattr(self, name) <= 0:
                raise ValueError(f"QuadParams.{name} must be positive, got {getattr(self, name)!r}")
        if self.motor_time_constant_s < 0 or self.linear_drag_n_s_m < 0 or self.rotor_inertia_kg_m2 < 0:
            raise ValueError("motor_time_constant_s, linear_drag_n_s_m and rotor_inertia_kg_m2 must be >= 0")

    @property
    def max_total_thrust_n(self) -> float:
        """4 b Omega_max^2 (9.75 N for OS4)."""
        return 4.0 * self.thrust_coeff_n_s2 * self.omega_max_rad_s**2

    @property
    def hover_omega_rad_s(self) -> float:
        """Rotor speed at which four rotors carry the weight (201.9 rad/s for OS4)."""
        return math.sqrt(self.mass_kg * self.gravity_m_s2 / (4.0 * self.thrust_coeff_n_s2))

    @property
    def hover_thrust_fraction(self) -> float:
        """m g / max thrust (0.523 for OS4): the normalized hover thrust."""
        return self.mass_kg * self.gravity_m_s2 / self.max_total_thrust_n

    def with_overrides(self, **overrides: Any) -> "QuadParams":
        """Copy with named fields replaced; an unknown name raises ``ValueError``."""
        known = {f.name for f in fields(self)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise ValueError(f"unknown QuadParams field(s): {', '.join(unknown)}; known: {', '.join(sorted(known))}")
        return replace(self, **overrides)


OS4 = QuadParams()
