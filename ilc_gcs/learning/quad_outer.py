"""Quadrotor outer-loop mapping (eqs. 4.79-4.82): dummy inputs u_x, u_y and thrust u1 -> attitude target.

u_y and u_x are normalized horizontal accelerations: eq. 3.7 gives Ydd = sin(phi) T/m and
Xdd = -sin(theta) cos(phi) T/m, so phi_d = asin(u_y) and theta_d = -asin(u_x / cos(phi)).
Both are clamped to 0.95 as in the listing (ERRATA item 11).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

LIM_U = 0.95


@dataclass(frozen=True)
class DesiredAttitude:
    """Eqs. 4.81-4.83: desired roll, pitch and their rates; the clamped dummy inputs actually used."""

    roll_rad: float
    pitch_rad: float
    roll_rate_rad_s: float
    pitch_rate_rad_s: float
    ux_used: float
    uy_used: float


def _clamp(v: float, lim: float) -> float:
    return max(-lim, min(lim, v))


def desired_attitude(ux: float, uy: float, dux: float, duy: float, roll_rad: float, roll_rate_rad_s: float,
                     lim: float = LIM_U) -> DesiredAttitude:
    """Eqs. 4.81 and 4.82 with the listing's clamps on u_y and u_x / cos(phi)."""
    uy_c = _clamp(uy, lim)
    cphi = math.cos(roll_rad)
    uxc = _clamp(ux / cphi, lim)
    roll_d = math.asin(uy_c)
    pitch_d = -math.asin(uxc)
    roll_rate_d = duy / math.sqrt(1.0 - uy_c * uy_c)
    pitch_rate_d = -(dux + math.tan(roll_rad) * roll_rate_rad_s * ux) / (cphi * math.sqrt(1.0 - uxc * uxc))
    return DesiredAttitude(roll_d, pitch_d, roll_rate_d, pitch_rate_d, uxc * cphi, uy_c)
