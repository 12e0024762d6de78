"""Quadrotor outer-loop mapping (eqs. 4.79-4.82): dummy inputs u_x, u_y and thrust u1 -> attitude target.

u_y and u_x are normalized horizontal accelerations: eq. 3.7 gives Ydd = sin(phi) T/m and
Xdd = -sin(theta) cos(phi) T/m, so phi_d = asin(u_y) and theta_d = -asin(u_x / cos(phi)).
Both are clamped to 0.95 as in the listing (ERRATA item 11).

Eq. 3.7 holds at psi = 0. A real vehicle's yaw wanders (eq. 5.2's d4 turns the OS4 by up to 36 deg
on the circle, and its yaw loop is weak), so the learned (u_x, u_y), which live in the thesis frame
(north, east), are first rotated into the heading frame by the measured yaw. With yaw 0 the
mapping is exactly eqs. 4.81 and 4.82.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from protocol.frames import rotate_to_heading

LIM_U = 0.95


@dataclass(frozen=True)
class DesiredAttitude:
    """Eqs. 4.81-4.83: desired roll, pitch and their rates; the clamped dummy inputs actually used
    (thesis frame: u_x north, u_y east)."""

    roll_rad: float
    pitch_rad: float
    roll_rate_rad_s: float
    pitch_rate_rad_s: float
    ux_used: float
    uy_used: float


def _clamp(v: float, lim: float) -> float:
    return max(-lim, min(lim, v))


def to_heading_frame(ux: float, uy: float, dux: float, duy: float, yaw_rad: float,
                     yaw_rate_rad_s: float) -> tuple[float, float, float, float]:
    """(u_x, u_y) and their rates from the thesis frame into the frame turned by yaw (and its rate)."""
    uxh, uyh = rotate_to_heading(ux, uy, yaw_rad)
    dux_turned, duy_turned = rotate_to_heading(dux, duy, yaw_rad)
    duxh = dux_turned + yaw_rate_rad_s * uyh
    duyh = duy_turned - yaw_rate_rad_s * uxh
    return uxh, uyh, duxh, duyh


def bound_direction(ux: float, uy: float, dux: float, duy: float, lim: float) -> tuple[float, float, float, float]:
    """(u_x, u_y) no longer than ``lim`` (the sine of the tilt), shortened along its own direction, and its
    rate: at the bound the radial part of the rate is dropped where it points outward (as the per-axis
    clamps do), the rest scaled with the vector. A per-axis clamp of both at a small bound turns the
    acceleration towards the diagonal of the heading frame, away from the one asked for once the heading
    has drifted."""
    norm = math.hypot(ux, uy)
    if norm <= lim:
        return ux, uy, dux, duy
    rx, ry = ux / norm, uy / norm
    radial = dux * rx + duy * ry
    if radial > 0.0:
        dux, duy = dux - radial * rx, duy - radial * ry
    scale = lim / norm
    return ux * scale, uy * scale, dux * scale, duy * scale


def desired_attitude(ux: float, uy: float, dux: float, duy: float, roll_rad: float, roll_rate_rad_s: float,
                     lim: float = LIM_U, yaw_rad: float = 0.0, yaw_rate_rad_s: float = 0.0,
                     keep_direction: bool = False) -> DesiredAttitude:
    """Eqs. 4.81 and 4.82 with the listing's clamps on u_y and u_x / cos(phi), in the heading frame
    of the measured yaw (module doc). With ``keep_direction`` a horizontal input longer than ``lim`` is
    first shortened to it along its own direction (``bound_direction``)."""
    uxh, uyh, duxh, duyh = to_heading_frame(ux, uy, dux, duy, yaw_rad, yaw_rate_rad_s)
    if keep_direction:
        uxh, uyh, duxh, duyh = bound_direction(uxh, uyh, duxh, duyh, lim)
    uy_c = _clamp(uyh, lim)
    cphi = math.cos(roll_rad)
    uxc = _clamp(uxh / cphi, lim)
    roll_d = math.asin(uy_c)
    pitch_d = -math.asin(uxc)
    roll_rate_d = duyh / math.sqrt(1.0 - uy_c * uy_c)
    pitch_rate_d = -(duxh + math.tan(roll_rad) * roll_rate_rad_s * uxh) / (cphi * math.sqrt(1.0 - uxc * uxc))
    # at a clamp, the angle is held there, so its rate must not push on past it: the attitude loop
    # follows the rate command far more than the angle (its Kd dominates), and would keep turning
    if abs(uyh) >= lim and roll_rate_d * uyh > 0.0:
        roll_rate_d = 0.0
    if abs(uxh / cphi) >= lim and pitch_rate_d * uxh < 0.0:
        pitch_rate_d = 0.0
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    ux_used_h = uxc * cphi
    return DesiredAttitude(roll_d, pitch_d, roll_rate_d, pitch_rate_d,
                           c * ux_used_h - s * uy_c, s * ux_used_h + c * uy_c)
