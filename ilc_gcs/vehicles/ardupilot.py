"""ArduCopter: GUIDED_NOGPS (custom mode 20), set after "ArduPilot Ready"; real thrust via GUID_OPTIONS.

Thrust reading: this profile needs SET_ATTITUDE_TARGET thrust to be *thrust* (0..1), not
ArduCopter's default climb rate, so it sets GUID_OPTIONS bit 3 (value 8) and reads the
parameter back before flying; it refuses to fly if the bit does not stick. Hover thrust is
MOT_THST_HOVER (learned in flight; read before the first iteration). The mode is checked in
the heartbeat just before arming, because a mode set during boot is silently overwritten.
Ending a run switches to LAND (9); hold means ALT_HOLD (2).
"""
from __future__ import annotations

import time
from functools import partial
from typing import Callable

from numpy.typing import NDArray

from protocol import mavlink_profile as prof

from ..link import LinkError, Stepper, VehicleLink
from ..link.connection import mavlink
from .base import SettleCriterion, ThrustModel
from .hold import HoldGains, hold_at
from .px4 import Px4Profile, arm, confirm_mode, position_ned, set_message_intervals
from .readiness import ReadinessOptions, arm_with_retries, wait_until_ready

READY_TEXT = "ArduPilot Ready"
READY_TIMEOUT_S = 90.0
READY_GRACE_S = 2.0


def copter_set_mode(link: VehicleLink, mode: int) -> None:
    """Ask for an ArduCopter mode by number (MAV_CMD_DO_SET_MODE with p1 = 1, p2 = mode)."""
    link.command(f"mode {mode}", mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode)


def ensure_thrust_is_thrust(link: VehicleLink) -> int:
    """Set GUID_OPTIONS bit 3 and read it back; returns the value the vehicle holds."""
    current = int(link.require_param(prof.PARAM_GUID_OPTIONS))
    if not current & prof.GUID_OPTIONS_THRUST_AS_THRUST:
        link.set_param(prof.PARAM_GUID_OPTIONS, current | prof.GUID_OPTIONS_THRUST_AS_THRUST)
    value = int(link.require_param(prof.PARAM_GUID_OPTIONS))
    if not value & prof.GUID_OPTIONS_THRUST_AS_THRUST:
        raise LinkError(f"GUID_OPTIONS is {value}: bit 3 (thrust as thrust) did not stick; refusing to fly "
                        "(SET_ATTITUDE_TARGET thrust would be read as a climb rate)")
    return value


def set_setpoint_timeout(link: VehicleLink, timeout_s: float) -> float:
    """GUID_TIMEOUT = ``timeout_s`` (vehicle seconds), read back; returns what the vehicle holds. Without a
    setpoint for that long ArduCopter levels, zeroes the body rates and holds its climb rate at 0 on its own z
    controller (ModeGuided::angle_control_run); the next setpoint takes over again."""
    return link.set_param(prof.PARAM_GUID_TIMEOUT, timeout_s)


def wait_ready(link: VehicleLink, timeout_s: float = READY_TIMEOUT_S, joined_grace_s: float = READY_GRACE_S) -> bool:
    """Until STATUSTEXT "ArduPilot Ready" (True), or, if we joined after boot and the text never
    comes, a standby/active heartbeat for ``joined_grace_s`` (False). Joining late is normal (the
    text is sent once, at boot), so it is not warned about: readiness (readiness.py) decides when
    the vehicle can arm, and the mode is checked in the heartbeat again before arming."""
    deadline = time.monotonic() + timeout_s
    joined = time.monotonic()
    while not any(READY_TEXT in t for _, t in link.statustexts):
        hb = link.heartbeat
        booted = hb is not None and hb.system_status in (mavlink.MAV_STATE_STANDBY, mavlink.MAV_STATE_ACTIVE)
        if booted and time.monotonic() - joined > joined_grace_s:
            return False
        if time.monotonic() > deadline:
            raise LinkError(f"no {READY_TEXT!r} within {timeout_s:g} s")
        link.poll(0.1)
    return True


class ArduPilotProfile(Px4Profile):
    """An ArduCopter vehicle: same fly-back and hold as PX4, its own modes and thrust semantics."""

    name = "ardupilot"
    # its EKF holds within 0.5 mm at rest (detrended); 1.4-1.7 cm/s velocity bias (removed). Session 3 saw it
    # wander by about 5 mm in hover and chose 6 mm; with the fly-back on fresh states and the velocity's slow
    # part from the position (session 4) the 3 mm default settles: take-off, xy, landing x5, no timeout
    default_settle = SettleCriterion(position_tol_m=0.003, timeout_s=45.0)
    velocity_bias_tau_s = None              # a steady bias: the settle windows' estimate is enough
    setpoint_modes = frozenset({prof.COPTER_MODE_GUIDED_NOGPS})
    default_fly_back = "cascade"
    fly_backs = ("cascade",)                # GUIDED_NOGPS takes attitude targets only
    hover_noise_s = 0.0                     # its estimate holds within millimetres: the floors above
    # the 6 mm floor started every take-off 5.5 mm high (the fly-back comes from above and passes at the
    # edge), and the learner kept feeding that unlearnable offset into u1(0) (9.3 -> 0 m/s^2 in 10 iterations).
    # The height-floor aborts once seen with 2 mm were fly-backs flown on states 1-2 s old by a ground station
    # behind the SITL (now skipped to the newest: hold.catching_up); session 4, docs/real_autopilots.md
    vertical_floor_m = 0.002

    def __init__(self, settle: SettleCriterion | None = None, hold_gains: HoldGains = HoldGains(),
                 readiness: ReadinessOptions = ReadinessOptions(),
                 print_fn: Callable[[str], None] = partial(print, flush=True)) -> None:
        super().__init__(settle, hold_gains, readiness, print_fn)
        self.guid_options: int | None = None
        self.ready_text_seen: bool | None = None
        # GUID_TIMEOUT to set (s; [safety] vehicle_setpoint_timeout_s, 0: the vehicle's own): ArduCopter keeps
        # flying the last setpoint, its thrust and its body rates (it rotates the attitude target at them), for
        # GUID_TIMEOUT (3 s by default) when the ground station stalls or pauses
        self.setpoint_timeout_s = 0.2

    def prepare(self, link: VehicleLink, control_rate_hz: float) -> None:
        self.ready_text_seen = wait_ready(link)
        self.guid_options = ensure_thrust_is_thrust(link)
        if self.setpoint_timeout_s > 0:
            held = set_setpoint_timeout(link, self.setpoint_timeout_s)
            self.print(f"setpoint-loss timeout: {prof.PARAM_GUID_TIMEOUT} {held:g} s (without a setpoint that long "
                       "the vehicle levels and holds its height itself)")
        set_message_intervals(link, control_rate_hz, (mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT,))
        wait_until_ready(link, self.readiness, self.print).close()
        self.thrust = ThrustModel(link.require_param(prof.HOVER_THRUST_PARAM["ardupilot"]))
        self.calibrate_settle(link)

    def enter_setpoint_mode(self, link: VehicleLink, stepper: Stepper, yaw_rad: float) -> None:
        copter_set_mode(link, prof.COPTER_MODE_GUIDED_NOGPS)
        confirm_mode(link, {prof.COPTER_MODE_GUIDED_NOGPS}, "GUIDED_NOGPS")

    def start(self, link: VehicleLink, stepper: Stepper, initial_ned_m: NDArray, yaw_rad: float) -> None:
        self.enter_setpoint_mode(link, stepper, yaw_rad)
        link.drain()
        if link.custom_mode != prof.COPTER_MODE_GUIDED_NOGPS:      # overwritten at the end of boot
            self.enter_setpoint_mode(link, stepper, yaw_rad)
        arm_with_retries(link, lambda: self._arm_in_mode(link, stepper, yaw_rad), self.readiness, None, self.print)
        here = position_ned(stepper.current())      # stream at once: no thrust for ~10 s disarms it
        hold_at(stepper, self.thrust, here, yaw_rad, 0.2, self.hold_gains)

    def _arm_in_mode(self, link: VehicleLink, stepper: Stepper, yaw_rad: float) -> None:
        if link.custom_mode != prof.COPTER_MODE_GUIDED_NOGPS:
            self.enter_setpoint_mode(link, stepper, yaw_rad)
        arm(link)

    def stop(self, link: VehicleLink, stepper: Stepper | None, land: bool) -> None:
        copter_set_mode(link, prof.COPTER_MODE_LAND if land else prof.COPTER_MODE_ALT_HOLD)
