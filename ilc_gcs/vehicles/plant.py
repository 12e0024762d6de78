"""Our plant (sitl_plant): the iteration-reset command instead of flying back, lockstep aware.

It is recognised by its PLT_CTRL_HZ parameter. Whatever personality it wears (generic, PX4,
ArduCopter), the mode logic is that autopilot's; on top:

* PLT_CTRL_HZ is set to the ground station's control rate (lockstep step = 1/rate);
* lockstep is detected by watching simulation time stand still without setpoints;
* each iteration starts with MAV_CMD_USER_1 (protocol.mavlink_profile.CMD_ITERATION_RESET):
  armed, hovering at rest at the initial pose, mission time 0 at the ACK's result_param2;
* ending a run: LAND (in lockstep the landing is stepped with setpoints until it disarms).
"""
from __future__ import annotations

import time

import numpy as np
from numpy.typing import NDArray

from protocol import mavlink_profile as prof
from protocol.types import VehicleState

from ..link import LinkError, LockstepStepper, Stepper, VehicleLink
from ..link.connection import mavlink
from .ardupilot import copter_set_mode, ensure_thrust_is_thrust
from .base import ThrustModel
from .clocked import VehicleClockStepper
from .px4 import PRESTREAM_S, arm, confirm_mode, px4_set_mode, set_message_intervals

PERSONALITY_BY_AUTOPILOT = {mavlink.MAV_AUTOPILOT_PX4: "px4", mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA: "ardupilot",
                            mavlink.MAV_AUTOPILOT_GENERIC: "generic"}
LOCKSTEP_PROBE_S = 0.3
# Lockstep: streams the learner does not use cost plant time every step; on this link only,
# they are turned off (-1) or slowed to 1 Hz of simulated time.
LOCKSTEP_QUIET_STREAMS_HZ: dict[str, float] = {
    "ATTITUDE_QUATERNION": 0.0, "GLOBAL_POSITION_INT": 0.0, "SERVO_OUTPUT_RAW": 0.0, "ACTUATOR_OUTPUT_STATUS": 0.0,
    "ATTITUDE_TARGET": 1.0, "SYS_STATUS": 1.0, "EXTENDED_SYS_STATE": 1.0, "BATTERY_STATUS": 1.0, "SYSTEM_TIME": 1.0,
}
LAND_MAX_SIM_S = 120.0
RESET_ACK_TIMEOUT_S = 5.0     # per try: a reset rebuilds the model (and commits the plant's attitude memory)


def is_plant(link: VehicleLink) -> bool:
    """True if the vehicle answers PLT_CTRL_HZ (a parameter only sitl_plant has)."""
    return link.read_param(prof.PARAM_CTRL_RATE_HZ, timeout_s=0.5) is not None


def _boot_ms(link: VehicleLink) -> int:
    link.state.clear()
    link.request_message_until(mavlink.MAVLINK_MSG_ID_ATTITUDE, lambda: link.state.attitude is not None,
                               "ATTITUDE (REQUEST_MESSAGE)")
    return int(link.state.attitude.time_boot_ms)


def detect_lockstep(link: VehicleLink) -> bool:
    """Simulation time stands still between two requests LOCKSTEP_PROBE_S apart: lockstep."""
    first = _boot_ms(link)
    end = time.monotonic() + LOCKSTEP_PROBE_S
    while time.monotonic() < end:
        link.poll(0.05)
    return _boot_ms(link) == first


class PlantProfile:
    """sitl_plant, any personality."""

    name = "plant"

    def __init__(self) -> None:
        self.thrust = ThrustModel(0.5)
        self.personality = "generic"
        self._lockstep = False

    @property
    def lockstep(self) -> bool:
        return self._lockstep

    def prepare(self, link: VehicleLink, control_rate_hz: float) -> None:
        if link.autopilot not in PERSONALITY_BY_AUTOPILOT:
            raise LinkError(f"plant with unknown autopilot type {link.autopilot}")
        self.personality = PERSONALITY_BY_AUTOPILOT[link.autopilot]
        link.set_param(prof.PARAM_CTRL_RATE_HZ, control_rate_hz)
        if self.personality == "ardupilot":
            ensure_thrust_is_thrust(link)
        self.thrust = ThrustModel(link.require_param(prof.HOVER_THRUST_PARAM[self.personality]))
        set_message_intervals(link, control_rate_hz)
        self._lockstep = detect_lockstep(link)
        if self._lockstep:
            for name, hz in LOCKSTEP_QUIET_STREAMS_HZ.items():
                link.set_message_interval(getattr(mavlink, f"MAVLINK_MSG_ID_{name}"), hz)

    def make_stepper(self, link: VehicleLink, control_rate_hz: float) -> Stepper:
        if self._lockstep:
            return LockstepStepper(link, control_rate_hz)
        return VehicleClockStepper(link, control_rate_hz)

    def _reset(self, link: VehicleLink, ned_m: NDArray[np.float64], yaw_rad: float, hover: bool) -> int:
        ack = link.command("iteration reset", prof.CMD_ITERATION_RESET, float(ned_m[0]), float(ned_m[1]),
                           float(ned_m[2]), yaw_rad, 1.0 if hover else 0.0, timeout_s=RESET_ACK_TIMEOUT_S)
        return int(ack.result_param2)

    def _level(self, stepper: Stepper, yaw_rad: float, duration_s: float) -> VehicleState:
        state = stepper.current()
        thrust = self.thrust.hover_thrust_norm
        for _ in range(max(1, int(round(duration_s / stepper.dt_s)))):
            state = stepper.step(0.0, 0.0, yaw_rad, None, thrust)
        return state

    def _leave_land(self, link: VehicleLink) -> None:
        """A plant that landed at the end of an earlier run is still in LAND, where arming is
        refused (as on ArduCopter): switch to the hold mode first."""
        if self.personality == "px4":
            if link.custom_mode == prof.PX4_CUSTOM_MODE_LAND:
                px4_set_mode(link, prof.PX4_MAIN_MODE_AUTO, prof.PX4_SUB_MODE_AUTO_LOITER)
        elif link.custom_mode == prof.COPTER_MODE_LAND:
            copter_set_mode(link, prof.COPTER_MODE_ALT_HOLD)

    def limit_start_offset(self, bound_m: float) -> None:
        """Nothing to limit: every iteration starts from the reset, exactly at the initial state."""

    def start(self, link: VehicleLink, stepper: Stepper, initial_ned_m: NDArray[np.float64], yaw_rad: float) -> None:
        self._leave_land(link)
        arm(link)
        self.to_initial_state(link, stepper, initial_ned_m, yaw_rad)
        if self.personality == "px4":
            self._level(stepper, yaw_rad, PRESTREAM_S)
            px4_set_mode(link, prof.PX4_MAIN_MODE_OFFBOARD)
            accept = {prof.PX4_CUSTOM_MODE_OFFBOARD}
        else:
            copter_set_mode(link, prof.COPTER_MODE_GUIDED_NOGPS)
            accept = {prof.COPTER_MODE_GUIDED_NOGPS}
        if self._lockstep:
            link.wait_for(lambda: link.custom_mode in accept, 3.0, "the setpoint mode in the heartbeat")
        else:
            confirm_mode(link, accept, "setpoint mode", stepper, None)

    def to_initial_state(self, link: VehicleLink, stepper: Stepper, initial_ned_m: NDArray[np.float64],
                         yaw_rad: float) -> VehicleState:
        t0_ms = self._reset(link, initial_ned_m, yaw_rad, True)
        link.state.t0_ms = t0_ms
        if isinstance(stepper, LockstepStepper):
            return stepper.sync(t0_ms)
        link.state.clear()
        link.wait_for(lambda: (link.state.newest_ms() or -1) >= t0_ms, 2.0, "telemetry after the reset")
        if isinstance(stepper, VehicleClockStepper):    # sample n = the plant's state at t0 + n T
            stepper.anchor(link.state.state())
            return stepper.current()
        return link.state.state()

    def hover(self, link: VehicleLink, stepper: Stepper, duration_s: float) -> None:
        """After an abort: tell the plant to drop what its own attitude learning recorded in the
        aborted iteration (MAV_CMD_USER_2), then level and hover."""
        link.command("discard iteration", prof.CMD_DISCARD_ITERATION)
        self._level(stepper, stepper.current().yaw_rad, duration_s)

    def stop(self, link: VehicleLink, stepper: Stepper | None, land: bool) -> None:
        mode = prof.COPTER_MODE_LAND if land else prof.COPTER_MODE_ALT_HOLD
        if self.personality == "px4":
            sub = prof.PX4_SUB_MODE_AUTO_LAND if land else prof.PX4_SUB_MODE_AUTO_LOITER
            px4_set_mode(link, prof.PX4_MAIN_MODE_AUTO, sub)
        else:
            copter_set_mode(link, mode)
        if not (land and self._lockstep and stepper is not None):
            return
        heard = link.last_heartbeat_mono
        for _ in range(int(LAND_MAX_SIM_S / stepper.dt_s)):   # lockstep: time moves only with setpoints
            stepper.step(0.0, 0.0, 0.0, None, self.thrust.hover_thrust_norm)
            if link.last_heartbeat_mono != heard and not link.armed:   # our plant beats at once when it disarms
                return
        raise LinkError(f"the plant did not land within {LAND_MAX_SIM_S:g} s of simulated time")
