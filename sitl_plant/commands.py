"""COMMAND_LONG / COMMAND_INT: one small handler per command (the COMMANDS table); every command gets a COMMAND_ACK.

Supported: COMPONENT_ARM_DISARM (400), DO_SET_MODE (176), SET_MESSAGE_INTERVAL (511),
GET_MESSAGE_INTERVAL (510), REQUEST_MESSAGE (512: AUTOPILOT_VERSION, HOME_POSITION, any streamed
message, PARAM-free), REQUEST_AUTOPILOT_CAPABILITIES (520), GET_HOME_POSITION (410),
NAV_LAND (21), the iteration reset (protocol.mavlink_profile.CMD_ITERATION_RESET) and the discard of an
aborted iteration (CMD_DISCARD_ITERATION).
Anything else: MAV_RESULT_UNSUPPORTED.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Protocol

from protocol import mavlink_profile as prof
from sitl_plant.link import mavlink
from sitl_plant.offboard import ModeRefusal
from sitl_plant.streams import NAMES_BY_ID, StreamSchedule
from sitl_plant.vehicle import Vehicle

FORCE_MAGIC = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2: force

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
DENIED = mavlink.MAV_RESULT_DENIED
FAILED = mavlink.MAV_RESULT_FAILED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED


@dataclass(frozen=True)
class CommandResult:
    """MAV_RESULT, optional STATUSTEXT reason, result_param2 for the ACK."""

    result: int
    reason: str | None = None
    result_param2: int = 0
    followups: tuple[object, ...] = ()


class PlantServices(Protocol):
    """What commands need from the server."""

    vehicle: Vehicle

    def autopilot_version(self) -> object: ...
    def home_position(self) -> object: ...
    def message_now(self, name: str) -> object: ...
    def iteration_reset(self, north_m: float, east_m: float, down_m: float, yaw_rad: float, hover: bool,
                        forget: bool = False) -> int: ...


def _as_int(x: float) -> int:
    """A float command parameter as an integer; NaN (MAVSDK's "unused") and inf read as 0."""
    return int(round(x)) if math.isfinite(x) else 0


Params = tuple[float, float, float, float, float, float, float]
CommandHandler = Callable[[PlantServices, StreamSchedule, Params], CommandResult]


def _arm_disarm(svc: PlantServices, streams: StreamSchedule, p: Params) -> CommandResult:
    """MAV_CMD_COMPONENT_ARM_DISARM: p1 1 arm / 0 disarm, p2 21196 forces."""
    v = svc.vehicle
    force = _as_int(p[1]) == FORCE_MAGIC
    if p[0] == 1.0:
        reason = v.arm(force)
    elif p[0] == 0.0:
        reason = v.disarm(force)
    else:
        return CommandResult(DENIED, f"ARM_DISARM param1 must be 0 or 1, got {p[0]:g}")
    return CommandResult(DENIED if reason else ACCEPTED, reason)


def _refused_or_accepted(refusal: ModeRefusal | None) -> CommandResult:
    return CommandResult(ACCEPTED) if refusal is None else CommandResult(refusal.result, refusal.reason)


def _do_set_mode(svc: PlantServices, streams: StreamSchedule, p: Params) -> CommandResult:
    """MAV_CMD_DO_SET_MODE: (base mode, custom main mode, custom sub mode) as the personality reads them."""
    v = svc.vehicle
    mode = v.pers.decode_do_set_mode(_as_int(p[0]), _as_int(p[1]), _as_int(p[2]))
    if mode is None:
        return CommandResult(DENIED, f"Mode ({p[0]:g}, {p[1]:g}, {p[2]:g}) not supported by {v.pers.key}")
    return _refused_or_accepted(v.set_mode(mode))


def _set_message_interval(svc: PlantServices, streams: StreamSchedule, p: Params) -> CommandResult:
    """MAV_CMD_SET_MESSAGE_INTERVAL: p1 message id, p2 interval us (-1 off, 0 default)."""
    if not (math.isfinite(p[0]) and math.isfinite(p[1])):
        return CommandResult(DENIED, "SET_MESSAGE_INTERVAL: non-finite parameters")
    ok = streams.set_message_interval(int(p[0]), p[1])
    return CommandResult(ACCEPTED if ok else UNSUPPORTED,
                         None if ok else f"SET_MESSAGE_INTERVAL: message {int(p[0])} not streamed")


def _message_id(p: Params) -> int:
    return int(p[0]) if math.isfinite(p[0]) else -1


def _get_message_interval(svc: PlantServices, streams: StreamSchedule, p: Params) -> CommandResult:
    """MAV_CMD_GET_MESSAGE_INTERVAL: answered with MESSAGE_INTERVAL."""
    msg_id = _message_id(p)
    if msg_id not in NAMES_BY_ID:
        return CommandResult(UNSUPPORTED)
    iv = streams.interval_us(NAMES_BY_ID[msg_id])
    return CommandResult(ACCEPTED, followups=(mavlink.MAVLink_message_interval_message(msg_id, iv if iv > 0 else -1),))


def _request_message(svc: PlantServices, streams: StreamSchedule, p: Params) -> CommandResult:
    """MAV_CMD_REQUEST_MESSAGE: AUTOPILOT_VERSION, HOME_POSITION or any streamed message, once."""
    msg_id = _message_id(p)
    if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
        return CommandResult(ACCEPTED, followups=(svc.autopilot_version(),))
    if msg_id == mavlink.MAVLINK_MSG_ID_HOME_POSITION:
        return CommandResult(ACCEPTED, followups=(svc.home_position(),))
    if msg_id in NAMES_BY_ID:
        return CommandResult(ACCEPTED, followups=(svc.message_now(NAMES_BY_ID[msg_id]),))
    return CommandResult(UNSUPPORTED, f"REQUEST_MESSAGE: message {msg_id} not available")


def _autopilot_capabilities(svc: PlantServices, streams: StreamSchedule, p: Params) -> CommandResult:
    """MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: AUTOPILOT_VERSION."""
    return CommandResult(ACCEPTED, followups=(svc.autopilot_version(),))


def _get_home_position(svc: PlantServices, streams: StreamSchedule, p: Params) -> CommandResult:
    """MAV_CMD_GET_HOME_POSITION: HOME_POSITION."""
    return CommandResult(ACCEPTED, followups=(svc.home_position(),))


def _nav_land(svc: PlantServices, streams: StreamSchedule, p: Params) -> CommandResult:
    """MAV_CMD_NAV_LAND: the personality's land mode."""
    v = svc.vehicle
    return _refused_or_accepted(v.set_mode(v.pers.mode_by_name(v.pers.land_mode)))


def _iteration_reset(svc: PlantServices, streams: StreamSchedule, p: Params) -> CommandResult:
    """The iteration reset (protocol.mavlink_profile.CMD_ITERATION_RESET); result_param2 = t0 in ms."""
    if not all(math.isfinite(x) for x in p[:5]) or p[4] not in (0.0, 1.0) or p[5] not in (0.0, 1.0):
        return CommandResult(DENIED, "Reset: params 1-4 finite, param5 and param6 0 or 1")
    try:
        t0_ms = svc.iteration_reset(p[0], p[1], p[2], p[3], p[4] == 1.0, p[5] == 1.0)
    except ValueError as exc:
        return CommandResult(DENIED, f"Reset denied: {exc}")
    # the ground truth of the new t0 (its stamp was already sent, with the state before the reset)
    truth = (svc.message_now("DEBUG_VECT"),) if streams.interval_us("DEBUG_VECT") > 0 else ()
    return CommandResult(ACCEPTED, None, t0_ms, followups=truth)


def _discard_iteration(svc: PlantServices, streams: StreamSchedule, p: Params) -> CommandResult:
    """CMD_DISCARD_ITERATION: drop what the plant's attitude learning recorded in this iteration."""
    svc.vehicle.discard_learning_iteration()
    return CommandResult(ACCEPTED, None)


COMMANDS: dict[int, CommandHandler] = {
    mavlink.MAV_CMD_COMPONENT_ARM_DISARM: _arm_disarm,
    mavlink.MAV_CMD_DO_SET_MODE: _do_set_mode,
    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: _set_message_interval,
    mavlink.MAV_CMD_GET_MESSAGE_INTERVAL: _get_message_interval,
    mavlink.MAV_CMD_REQUEST_MESSAGE: _request_message,
    mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: _autopilot_capabilities,
    mavlink.MAV_CMD_GET_HOME_POSITION: _get_home_position,
    mavlink.MAV_CMD_NAV_LAND: _nav_land,
    prof.CMD_ITERATION_RESET: _iteration_reset,
    prof.CMD_DISCARD_ITERATION: _discard_iteration,
}


def handle_command(svc: PlantServices, streams: StreamSchedule, cmd: int, p: Params) -> CommandResult:
    """Execute one command (its handler in COMMANDS); never raises for bad input. Unknown: UNSUPPORTED."""
    if cmd not in COMMANDS:
        return CommandResult(UNSUPPORTED, None)
    return COMMANDS[cmd](svc, streams, p)
