"""Lockstep: which SET_ATTITUDE_TARGET steps the plant (protocol.mavlink_profile.lockstep_stamp_steps).

A setpoint stamped for the next period steps it; any other stamp (duplicate, resend, late) is
answered with the state at the current time instead, and never steps it a second time.
"""
from __future__ import annotations

from protocol import mavlink_profile as prof
from protocol.mavlink_io import MavMessage
from sitl_plant.link import Link
from sitl_plant.telemetry import BUILDERS, TelemetryContext

ANSWER_MESSAGES = ("ATTITUDE", "LOCAL_POSITION_NED")


def setpoint_steps(msg: MavMessage, t_us: int, ctrl_rate_hz: float) -> bool:
    """Whether this setpoint is for the next control period (or unstamped)."""
    dt_ms = int(round(1000.0 / ctrl_rate_hz))
    return prof.lockstep_stamp_steps(int(msg.time_boot_ms), t_us // 1000, dt_ms)


def answer_current_state(link: Link, ctx: TelemetryContext) -> None:
    """ATTITUDE + LOCAL_POSITION_NED at the current time, in one datagram, to the link it came from."""
    link.send_batch([BUILDERS[name](ctx) for name in ANSWER_MESSAGES])
