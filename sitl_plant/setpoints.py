"""SET_ATTITUDE_TARGET validation and decoding into the target the vehicle tracks (``DecodedTarget``).

q (w, x, y, z) rotates LOCAL_NED into BODY_FRD; it becomes ZYX roll, pitch, yaw
(protocol/frames.py). Body rates (FRD) become Euler-angle rates at the setpoint attitude, the
x_{10..12,d} of eq. 4.78. thrust is 0..1 of the maximum total thrust, or, in the ardupilot
personality without GUID_OPTIONS bit 3, a climb rate (0.5 = hold altitude) as in ArduCopter.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from protocol import mavlink_profile as prof
from protocol.frames import euler_rates_from_body_rates, quaternion_norm_error, quaternion_to_euler
from protocol.mavlink_io import MavMessage
from protocol.types import vec3


@dataclass(frozen=True)
class DecodedTarget:
    """A validated SET_ATTITUDE_TARGET as the vehicle keeps it: attitude (rad), Euler rates (rad/s)
    and either thrust or a climb rate. Each control period the vehicle turns it into the attitude
    loop's one setpoint type, ``sitl_plant.inner_loop.AttitudeSetpoint``."""

    q: tuple[float, float, float, float]
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    body_rates_rad_s: tuple[float, float, float]
    euler_rates_rad_s: tuple[float, float, float]
    thrust_norm: float
    climb_rate_m_s: float | None
    type_mask: int
    integrate_rates: bool

    @staticmethod
    def level(yaw_rad: float, thrust_norm: float) -> "DecodedTarget":
        """Level attitude at this yaw, no rates."""
        cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
        return DecodedTarget((cy, 0.0, 0.0, sy), 0.0, 0.0, yaw_rad, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                                thrust_norm, None, prof.TYPEMASK_BODY_RATES_IGNORE, False)


@dataclass(frozen=True)
class ThrustSemantics:
    """How to read the thrust field: as thrust, or as ArduCopter's climb rate."""

    climb_rate: bool
    speed_up_m_s: float = 2.5
    speed_down_m_s: float = 1.5

    def climb_rate_m_s(self, thrust: float) -> float:
        """ArduCopter: 0.5 holds, 1 climbs at PILOT_SPEED_UP, 0 descends at PILOT_SPEED_DN (up positive)."""
        if thrust >= 0.5:
            return (thrust - 0.5) * 2.0 * self.speed_up_m_s
        return (thrust - 0.5) * 2.0 * self.speed_down_m_s


class SetpointError(ValueError):
    """An invalid SET_ATTITUDE_TARGET; the message says why."""


def decode_set_attitude_target(msg: MavMessage, own_sysid: int, previous: DecodedTarget,
                               semantics: ThrustSemantics) -> DecodedTarget:
    """Validate and decode; raises SetpointError (the caller keeps ``previous``)."""
    target = int(msg.target_system)
    if target not in (0, own_sysid):
        raise SetpointError(f"setpoint for system {target}, this is system {own_sysid}")
    mask = int(msg.type_mask)
    q0, q1, q2, q3 = (float(v) for v in msg.q)
    q = (q0, q1, q2, q3)
    rates = (float(msg.body_roll_rate), float(msg.body_pitch_rate), float(msg.body_yaw_rate))
    thrust = float(msg.thrust)
    if mask & prof.TYPEMASK_THRUST_BODY_SET:
        raise SetpointError("thrust_body (type_mask bit 32) is not supported")
    use_att = not mask & prof.TYPEMASK_ATTITUDE_IGNORE
    use_thr = not mask & prof.TYPEMASK_THROTTLE_IGNORE
    rate_used = [not mask & bit for bit in (prof.TYPEMASK_BODY_ROLL_RATE_IGNORE, prof.TYPEMASK_BODY_PITCH_RATE_IGNORE,
                                            prof.TYPEMASK_BODY_YAW_RATE_IGNORE)]
    if use_att:
        if not all(math.isfinite(v) for v in q):
            raise SetpointError("quaternion has NaN/inf")
        err = quaternion_norm_error(q)
        if err > prof.QUATERNION_UNIT_TOLERANCE:
            raise SetpointError(f"quaternion norm off unit by {err:.2g} (> {prof.QUATERNION_UNIT_TOLERANCE:g})")
    for used, v in zip(rate_used, rates, strict=True):
        if used and not math.isfinite(v):
            raise SetpointError("body rate is NaN/inf")
    if use_thr:
        if not math.isfinite(thrust):
            raise SetpointError("thrust is NaN/inf")
        if not 0.0 <= thrust <= 1.0:
            raise SetpointError(f"thrust {thrust:g} outside [0, 1]")
    if use_att:
        roll, pitch, yaw = quaternion_to_euler(q)
        q_out = q
    else:
        roll, pitch, yaw, q_out = previous.roll_rad, previous.pitch_rad, previous.yaw_rad, previous.q
    body = vec3(v if used else 0.0 for used, v in zip(rate_used, rates, strict=True))
    if any(rate_used):
        euler_rates = euler_rates_from_body_rates(roll, pitch, *body)
    else:
        euler_rates = (0.0, 0.0, 0.0)
    if use_thr:
        thrust_norm = thrust
        climb = semantics.climb_rate_m_s(thrust) if semantics.climb_rate else None
    else:
        thrust_norm, climb = previous.thrust_norm, previous.climb_rate_m_s
    return DecodedTarget(q_out, roll, pitch, yaw, body, euler_rates, thrust_norm, climb, mask,
                            integrate_rates=not use_att and any(rate_used))
