"""Fly-back on the vehicle's own position controller: SET_POSITION_TARGET_LOCAL_NED in OFFBOARD (PX4), with
``[settle] fly_back = "position_targets"`` (PX4's default until session 12; now our cascade, px4.py says why).

Why: PX4 SIH's estimate wanders by centimetres to decimetres in hover, and its reported velocity
disagrees with its position by up to 0.4 m/s for seconds (docs/real_autopilots.md). Our cascade
(hold.py) flies on that velocity through a 115 ms attitude loop and did not settle within 60 s.
PX4's own position controller runs on the same estimate, inside the autopilot, at its own rate: it
holds the estimate at the target, so the settle is judged on PX4's own noise. Used only where the
vehicle says it takes position targets (AUTOPILOT_VERSION capability
MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED); our plant does not, and keeps the cascade.
The setpoints go out through the vehicle-clocked stepper, one per control period, so mission time 0
is still the vehicle's stamp and the switch to attitude setpoints at sample 0 is seamless (OFFBOARD
takes whichever setpoint is newest).
"""
from __future__ import annotations

import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from protocol.types import VehicleState

from ..link import VehicleLink
from ..link.connection import mavlink
from ..link.listening import subscribe
from .base import SettleCriterion
from .clocked import VehicleClockStepper
from .hold import catching_up, settle_by
from .settle import SettleJudge

# POSITION_TARGET_TYPEMASK: use x, y, z and yaw; ignore velocity, acceleration and yaw rate
POSITION_AND_YAW_MASK = (mavlink.POSITION_TARGET_TYPEMASK_VX_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_VY_IGNORE
                         | mavlink.POSITION_TARGET_TYPEMASK_VZ_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE
                         | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE
                         | mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
VERSION_TIMEOUT_S = 3.0


def takes_position_targets(link: VehicleLink, timeout_s: float = VERSION_TIMEOUT_S) -> bool:
    """True if the vehicle's AUTOPILOT_VERSION (asked for with REQUEST_MESSAGE, bounded by timeout_s)
    has the SET_POSITION_TARGET_LOCAL_NED capability; False if it lacks it or does not answer."""
    seen: list[Any] = []

    def on_msg(msg: Any) -> None:
        if msg.get_type() == "AUTOPILOT_VERSION":
            seen.append(msg)
    unsubscribe = subscribe(link, on_msg)
    try:
        deadline = time.monotonic() + timeout_s
        next_ask = 0.0
        while not seen and time.monotonic() < deadline:
            if time.monotonic() >= next_ask:
                link.request_message(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
                next_ask = time.monotonic() + 0.5
            link.poll(0.05)
    finally:
        unsubscribe()
    capability = mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    return bool(seen) and bool(int(seen[-1].capabilities) & capability)


def send_position_target(link: VehicleLink, target_ned_m: NDArray[np.float64], yaw_rad: float) -> None:
    """SET_POSITION_TARGET_LOCAL_NED: position (NED, m) and yaw (rad) in MAV_FRAME_LOCAL_NED."""
    n, e, d = (float(v) for v in target_ned_m)
    link.mav.set_position_target_local_ned_send(
        0, link.target_system or 0, link.target_component, mavlink.MAV_FRAME_LOCAL_NED, POSITION_AND_YAW_MASK,
        n, e, d, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, float(yaw_rad), 0.0)


def fly_back_on_position(stepper: VehicleClockStepper, target_ned_m: NDArray[np.float64], yaw_rad: float,
                         criterion: SettleCriterion) -> tuple[VehicleState, SettleJudge]:
    """Stream the target position until the vehicle's estimate settles there (hold.settle_by), on the vehicle's
    newest states (hold.catching_up): a ground station behind PX4 SIH at x4 (load 3-4) judged the settle on states
    seconds old, anchored iteration 1 on one (a re-flight) and extrapolated another back by 10 s into a height-floor
    abort, 0.13 m 'above ground' while PX4 held 1.9 m (session 5, docs/real_autopilots.md)."""
    target = np.asarray(target_ned_m, dtype=float)
    with catching_up(stepper):
        return settle_by(stepper, target, criterion,
                         lambda _state: stepper.step_with(lambda: send_position_target(stepper.link, target, yaw_rad)))


def hold_on_position(stepper: VehicleClockStepper, target_ned_m: NDArray[np.float64], yaw_rad: float,
                     duration_s: float) -> VehicleState:
    """Hold a position on the vehicle's own controller for duration_s of control periods, on its newest states
    (hold.catching_up)."""
    target = np.asarray(target_ned_m, dtype=float)
    state = stepper.current()
    with catching_up(stepper):
        for _ in range(max(1, int(round(duration_s / stepper.dt_s)))):
            state = stepper.step_with(lambda: send_position_target(stepper.link, target, yaw_rad))
    return state
