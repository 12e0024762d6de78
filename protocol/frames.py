"""Frames and units: the one place where the thesis's Z-up model meets MAVLink's NED/FRD.

Convention (pinned by physical tests in ``tests/test_physics.py`` and ``tests/test_plant_flight.py``):

* Thesis world axes (eq. 3.7, 4.74): X = North, Y = East, Z = Up (= -Down).
  With that mapping the thesis angles phi, theta, psi are exactly MAVLink's
  roll, pitch, yaw (ZYX intrinsic, FRD body): eq. 3.7 at psi = 0 gives
  ``Xdd = -sin(theta) cos(phi) T/m`` (nose up pushes south) and
  ``Ydd = sin(phi) T/m`` (right wing down pushes east), which is what a
  NED/FRD rigid body does.
* Quaternions are (w, x, y, z) and rotate LOCAL_NED into BODY_FRD, as
  SET_ATTITUDE_TARGET and ATTITUDE_QUATERNION define them (body-to-NED
  attitude quaternion, v_ned = q v_frd q*).
"""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray


def thesis_to_ned_position(xyz_up_m: NDArray[np.float64]) -> NDArray[np.float64]:
    """Thesis (X north, Y east, Z up) position or velocity -> NED, last axis of size 3."""
    out = np.array(xyz_up_m, dtype=float, copy=True)
    out[..., 2] = -out[..., 2]
    return out


def ned_to_thesis_position(ned_m: NDArray[np.float64]) -> NDArray[np.float64]:
    """NED position or velocity -> thesis (X north, Y east, Z up)."""
    return thesis_to_ned_position(ned_m)


def euler_to_quaternion(roll_rad: float, pitch_rad: float, yaw_rad: float) -> tuple[float, float, float, float]:
    """ZYX intrinsic Euler angles (MAVLink ATTITUDE) -> quaternion (w, x, y, z), NED to FRD."""
    cr, sr = math.cos(roll_rad / 2), math.sin(roll_rad / 2)
    cp, sp = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
    cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def quaternion_to_euler(q_wxyz: tuple[float, float, float, float] | NDArray[np.float64]) -> tuple[float, float, float]:
    """Quaternion (w, x, y, z), NED to FRD -> ZYX Euler (roll, pitch, yaw) in rad."""
    w, x, y, z = q_wxyz.tolist() if isinstance(q_wxyz, np.ndarray) else q_wxyz   # per step: no generator
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    sinp = max(-1.0, min(1.0, 2 * (w * y - z * x)))
    pitch = math.asin(sinp)
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def quaternion_norm_error(q_wxyz: tuple[float, float, float, float] | NDArray[np.float64]) -> float:
    """|1 - ||q|||, the unit-length check ArduPilot and the plant apply (tolerance 1e-3)."""
    w, x, y, z = q_wxyz.tolist() if isinstance(q_wxyz, np.ndarray) else q_wxyz
    return abs(1.0 - math.sqrt(w * w + x * x + y * y + z * z))


def body_rates_from_euler_rates(
    roll_rad: float, pitch_rad: float, droll_rad_s: float, dpitch_rad_s: float, dyaw_rad_s: float
) -> tuple[float, float, float]:
    """ZYX Euler angle rates -> FRD body rates (p, q, r) in rad/s."""
    sr, cr = math.sin(roll_rad), math.cos(roll_rad)
    sp, cp = math.sin(pitch_rad), math.cos(pitch_rad)
    p = droll_rad_s - sp * dyaw_rad_s
    q = cr * dpitch_rad_s + sr * cp * dyaw_rad_s
    r = -sr * dpitch_rad_s + cr * cp * dyaw_rad_s
    return p, q, r


def euler_rates_from_body_rates(
    roll_rad: float, pitch_rad: float, p_rad_s: float, q_rad_s: float, r_rad_s: float
) -> tuple[float, float, float]:
    """FRD body rates (p, q, r) -> ZYX Euler angle rates in rad/s."""
    sr, cr = math.sin(roll_rad), math.cos(roll_rad)
    tp, cp = math.tan(pitch_rad), math.cos(pitch_rad)
    droll = p_rad_s + (q_rad_s * sr + r_rad_s * cr) * tp
    dpitch = q_rad_s * cr - r_rad_s * sr
    dyaw = (q_rad_s * sr + r_rad_s * cr) / cp
    return droll, dpitch, dyaw


def wrap_pi(angle_rad: float) -> float:
    """The angle in [-pi, pi) (the yaw error of eq. 4.78 and of the heading learner)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def rotate_to_heading(north: float, east: float, yaw_rad: float) -> tuple[float, float]:
    """A horizontal NED vector (or the thesis's X-Y, X = north) in the frame turned by yaw: (forward, right)."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return c * north + s * east, -s * north + c * east
