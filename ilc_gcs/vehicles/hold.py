"""Position hold for vehicles without a reset: fly back to the initial state and settle, or hover.

A PID on NED position, turned into level-relative attitude and specific thrust:
a = Kp (p_target - p) - Kd v + Ki integral(p_target - p) (the integral absorbs a hover-thrust or
mass mismatch, clamped); pitch = -atan(a_fwd / g), roll = atan(a_right / g) (positive
roll pushes east, nose-up pitch pushes south at yaw 0, protocol/frames.py); specific thrust
(g - a_down) / (cos roll cos pitch). Gentle gains, because attitude loops of unknown vehicles
(and the thesis's own, in the plant) are slow; tilt and vertical acceleration are clamped.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from protocol.types import VehicleState

from ..link import LinkError, Stepper
from .base import SettleCriterion, ThrustModel


@dataclass(frozen=True)
class HoldGains:
    """PD gains of the fly-back / hover controller, per axis (1/s^2, 1/s), and its limits."""

    kp_1_s2: float = 0.6
    kd_1_s: float = 1.4
    ki_1_s3: float = 0.25
    max_integral_m_s: float = 2.0
    max_tilt_rad: float = math.radians(15.0)
    max_vertical_accel_m_s2: float = 3.0


def hold_command(state: VehicleState, target_ned_m: NDArray[np.float64], yaw_rad: float, gains: HoldGains,
                 gravity_m_s2: float = 9.81, integral: NDArray[np.float64] | None = None,
                 dt_s: float = 0.0) -> tuple[float, float, float]:
    """(roll, pitch, specific thrust) that pull the vehicle toward target_ned_m and stop it there.
    ``integral`` (NED, m s) is updated in place by dt_s of position error, if given."""
    pos = np.array([state.north_m, state.east_m, state.down_m])
    vel = np.array([state.vn_m_s, state.ve_m_s, state.vd_m_s])
    err = np.asarray(target_ned_m) - pos
    a = gains.kp_1_s2 * err - gains.kd_1_s * vel
    if integral is not None:
        integral += err * dt_s
        np.clip(integral, -gains.max_integral_m_s, gains.max_integral_m_s, out=integral)
        a = a + gains.ki_1_s3 * integral
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    a_fwd, a_right = c * a[0] + s * a[1], -s * a[0] + c * a[1]
    lim = gains.max_tilt_rad
    pitch = min(max(-math.atan2(a_fwd, gravity_m_s2), -lim), lim)
    roll = min(max(math.atan2(a_right, gravity_m_s2), -lim), lim)
    a_down = min(max(float(a[2]), -gains.max_vertical_accel_m_s2), gains.max_vertical_accel_m_s2)
    thrust = (gravity_m_s2 - a_down) / (math.cos(roll) * math.cos(pitch))
    return roll, pitch, thrust


def hold_at(stepper: Stepper, thrust: ThrustModel, target_ned_m: NDArray[np.float64], yaw_rad: float,
            duration_s: float, gains: HoldGains = HoldGains()) -> VehicleState:
    """Hold a position for duration_s of control periods."""
    state = stepper.current()
    integral = np.zeros(3)
    for _ in range(max(1, int(round(duration_s / stepper.dt_s)))):
        roll, pitch, a = hold_command(state, target_ned_m, yaw_rad, gains, thrust.gravity_m_s2, integral, stepper.dt_s)
        state = stepper.step(roll, pitch, yaw_rad, None, thrust.normalized(a))
    return state


def fly_back(stepper: Stepper, thrust: ThrustModel, target_ned_m: NDArray[np.float64], yaw_rad: float,
             criterion: SettleCriterion, gains: HoldGains = HoldGains()) -> VehicleState:
    """Fly to target_ned_m and settle there against ``criterion``; LinkError after its timeout."""
    state = stepper.current()
    need = max(1, int(math.ceil(criterion.hold_s / stepper.dt_s)))
    run = 0
    integral = np.zeros(3)
    deadline = time.monotonic() + criterion.timeout_s
    max_steps = int(math.ceil(criterion.timeout_s / stepper.dt_s))
    for _ in range(max_steps):
        if criterion.holds(state, np.asarray(target_ned_m)):
            run += 1
            if run >= need:
                return state
        else:
            run = 0
        if time.monotonic() > deadline:
            break
        roll, pitch, a = hold_command(state, target_ned_m, yaw_rad, gains, thrust.gravity_m_s2, integral, stepper.dt_s)
        state = stepper.step(roll, pitch, yaw_rad, None, thrust.normalized(a))
    raise LinkError(f"did not settle at the initial state {np.round(target_ned_m, 3).tolist()} (NED) within "
                    f"{criterion.timeout_s:g} s (criterion: {criterion.position_tol_m} m, {criterion.speed_tol_m_s} m/s, "
                    f"{math.degrees(criterion.tilt_tol_rad):.1f} deg for {criterion.hold_s} s)")
