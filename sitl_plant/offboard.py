"""When PX4 accepts OFFBOARD: the px4 personality's rule for entering the setpoint mode.

PX4's commander offers OFFBOARD as soon as its offboard signal is present: a valid setpoint newer
than ``COM_OF_LOSS_T`` (default 1 s). Without one, an armed vehicle answers the switch with
MAV_RESULT_TEMPORARILY_REJECTED and "Switching to Offboard is currently not available"; a disarmed
vehicle accepts any mode switch (measured on PX4 SITL: ../shared/sitl/README.md). MAVSDK's own
example relies on this: one ``set_attitude``, then ``offboard.start()`` at once.

PX4's documentation asks for more (setpoints at >= 2 Hz for over a second before the switch).
That stricter rule is kept as an option: ``PLT_OFB_STRM_S`` > 0 asks for that many seconds of
unbroken stream, armed or not, and answers MAV_RESULT_DENIED without it. Default 0: PX4's rule.
"""
from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from protocol import mavlink_profile as prof
from sitl_plant.params_table import ParamTable


@dataclass(frozen=True)
class ModeRefusal:
    """Why a mode switch was refused, and the MAV_RESULT that says so."""

    reason: str
    result: int = mavlink.MAV_RESULT_DENIED


@dataclass(frozen=True)
class SetpointSignal:
    """The setpoint stream as the mode logic sees it (simulation time, us)."""

    now_us: int
    last_setpoint_us: int | None      # the newest valid setpoint, None if there never was one
    stream_s: float                   # how long valid setpoints have streamed without a gap


def offboard_refusal(mode_name: str, armed: bool, signal: SetpointSignal, params: ParamTable) -> ModeRefusal | None:
    """The px4 personality's rule for switching into ``mode_name`` (OFFBOARD); None = accepted."""
    need_s = params.get(prof.PARAM_OFB_STREAM_S)
    if need_s > 0:
        if signal.last_setpoint_us is None or signal.stream_s < need_s:
            return ModeRefusal(f"{mode_name} denied: no setpoint stream ({signal.stream_s:.1f}/{need_s:.1f} s)")
        return None
    if not armed:
        return None
    loss_s = params.get(prof.PARAM_OFB_LOSS_S)
    if signal.last_setpoint_us is None or (signal.now_us - signal.last_setpoint_us) * 1e-6 > loss_s:
        return ModeRefusal("Switching to Offboard is currently not available",
                           mavlink.MAV_RESULT_TEMPORARILY_REJECTED)
    return None


def offboard_signal_present(signal: SetpointSignal, params: ParamTable) -> bool:
    """A valid setpoint newer than COM_OF_LOSS_T (what arming in OFFBOARD needs)."""
    return signal.last_setpoint_us is not None and \
        (signal.now_us - signal.last_setpoint_us) * 1e-6 <= params.get(prof.PARAM_OFB_LOSS_S)
