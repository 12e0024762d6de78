"""PX4: OFFBOARD (main mode 6) with setpoints streaming before the switch; hover from MPC_THR_HOVER.

No reset: each iteration flies back to the initial state and settles (SettleCriterion). Ending a
run switches to AUTO.LAND (PX4 lands and disarms itself) or AUTO.LOITER (HOLD).
"""
from __future__ import annotations

import math
from dataclasses import replace
from functools import partial
from typing import Callable

import numpy as np
from numpy.typing import NDArray

from protocol import mavlink_profile as prof
from protocol.types import VehicleState, vec3

from ..link import CommandRefused, LinkError, Stepper, VehicleLink
from ..link.connection import mavlink
from .base import SettleCriterion, ThrustModel
from .clocked import VehicleClockStepper
from .hold import HoldGains, fly_back, hold_at, periodic_hold
from .identify import AttitudeResponse, identify_attitude
from .periodic import PeriodicHold, PeriodicSettings
from .position_hold import fly_back_on_position, hold_on_position, takes_position_targets
from .readiness import ReadinessOptions, arm_with_retries, wait_until_ready
from .settle import HoverNoise, SettleJudge, VehicleNoise, hover_noise, measure_rest_noise

APPROACH_M = 0.5          # the hover-noise measurement starts once within this of the target on every axis ...
SETTLE_IN_S = 3.0         # ... and held there this long (vehicle time)
# share of a settle window's residual velocity bias added to the bias in use: the whole of it over-corrected on
# ArduCopter (the north bias alternated -1.05, -1.52, -1.05, ... cm/s between settles, the x error with it:
# 10 mm and 1.5 mm in turn); the residual is about -2 (b - b*), so half of it lands on b*
BIAS_STEP = 0.5
NEAR_FACTOR = 5.0
PRESTREAM_S = 1.5          # PX4 wants > 1 s of setpoints at >= 2 Hz before OFFBOARD / arming
MODE_CONFIRM_S = 3.0
ARM_ACK_TIMEOUT_S = 3.0    # per try: a real autopilot runs its arming checks before it ACKs


STATUS_RATE_HZ = 5.0       # SYS_STATUS, EXTENDED_SYS_STATE (readiness, landed state for the safety monitor)


def set_message_intervals(link: VehicleLink, control_rate_hz: float, extra: tuple[int, ...] = ()) -> None:
    """ATTITUDE and LOCAL_POSITION_NED at the control rate; SYS_STATUS, EXTENDED_SYS_STATE (and
    ``extra``) at STATUS_RATE_HZ."""
    for msg_id in (mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED):
        link.set_message_interval(msg_id, control_rate_hz)
    for msg_id in (mavlink.MAVLINK_MSG_ID_SYS_STATUS, mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, *extra):
        try:                        # best effort: readiness and safety use them where the vehicle sends them
            link.set_message_interval(msg_id, STATUS_RATE_HZ)
        except CommandRefused as exc:
            link.warn(f"{exc}: judged without it")


def arm(link: VehicleLink) -> None:
    """MAV_CMD_COMPONENT_ARM_DISARM(1); CommandRefused carries the vehicle's STATUSTEXT reason."""
    link.command("arming", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout_s=ARM_ACK_TIMEOUT_S)


def position_ned(state: VehicleState) -> NDArray[np.float64]:
    """The reported position as an NED array (m)."""
    return state.pos_ned_m()


def px4_set_mode(link: VehicleLink, main_mode: int, sub_mode: int = 0) -> None:
    """Ask for a PX4 mode: MAV_CMD_DO_SET_MODE with p1 = 129 (custom), p2 = main mode, p3 = sub mode."""
    link.command(f"mode {main_mode}.{sub_mode}", mavlink.MAV_CMD_DO_SET_MODE, prof.PX4_DO_SET_MODE_BASE,
                 main_mode, sub_mode)


def confirm_mode(link: VehicleLink, accept: "set[int]", name: str, stepper: Stepper | None = None,
                 hold: "tuple[ThrustModel, NDArray[np.float64], float] | None" = None) -> None:
    """Wait up to MODE_CONFIRM_S for a heartbeat showing one of the custom modes in ``accept``
    (streaming holds meanwhile, if a stepper and hold target are given)."""
    if stepper is None or hold is None:
        try:
            link.wait_for(lambda: link.custom_mode in accept, MODE_CONFIRM_S, f"mode {name} in the heartbeat")
        except LinkError:
            raise LinkError(f"the vehicle did not report mode {name} within {MODE_CONFIRM_S:g} s "
                            f"(custom_mode {link.custom_mode})") from None
        return
    for _ in range(max(1, int(MODE_CONFIRM_S / stepper.dt_s))):
        if link.custom_mode in accept:
            return
        hold_at(stepper, hold[0], hold[1], hold[2], stepper.dt_s)
    raise LinkError(f"the vehicle did not report mode {name} (custom_mode {link.custom_mode})")


class Px4Profile:
    """A PX4 vehicle (or anything that behaves like one on the wire)."""

    name = "px4"
    lockstep = False
    # PX4 SIH's estimate wanders by centimetres at rest, below 0.1 Hz (detrended sd 0.9-1.4 cm over 3 s, 1.3-2.1 over
    # 5 s, 2.7-4.5 over 20 s, 3.1-5.8 over 40 s: session 5): the rest noise over 20 s, detrended (about the mean,
    # a vehicle that has just landed and disarmed read 17.5 cm in D: its estimate still settling); a longer settle
    # window, and more time (docs/real_autopilots.md)
    default_settle = SettleCriterion(tilt_tol_rad=math.radians(3.0), hold_s=1.0, timeout_s=60.0, rest_s=20.0)
    # its reported velocity and position disagree by up to 0.4 m/s for seconds in hover: track the bias
    velocity_bias_tau_s: float | None = 2.0
    setpoint_modes = frozenset({prof.PX4_CUSTOM_MODE_OFFBOARD})    # heartbeat custom_mode while we fly (safety)
    # [settle] fly_back: "cascade" flies back and hovers on ours (hold.py), "position_targets" on PX4's own position
    # controller where the vehicle takes position targets (position_hold.py). PX4 SIH's controller holds its
    # wandering estimate at decimetres from the target (hover rms 12-18 / 33-56 / 7-10 cm N/E/D): settles 3 sigma
    # of that wide started iterations up to 0.39 m off. Ours, on the velocity's slow part from the position
    # (fly/tuning.py PROFILE_ESTIMATOR), holds it closer, and the iterations start where the learner's own loop
    # takes over: take-off and landing at x4 fly at half PX4's errors or less (session 12, docs/real_autopilots.md)
    default_fly_back = "cascade"
    fly_backs: tuple[str, ...] = ("cascade", "position_targets")
    # PX4 SIH's EKF estimate wanders slowly (it filters the simulated GPS's white 0.2/0.5 m noise, GNSS height
    # reference; docs/real_autopilots.md): held by its own controller, it strays by decimetres in hover, far
    # more than at rest. Seconds of hover measured before the first settle.
    hover_noise_s = 10.0
    vertical_floor_m: float | None = None  # the down axis's settle floor, if not the horizontal one (ArduPilot)

    def __init__(self, settle: SettleCriterion | None = None, hold_gains: HoldGains = HoldGains(),
                 readiness: ReadinessOptions = ReadinessOptions(),
                 print_fn: Callable[[str], None] = partial(print, flush=True)) -> None:
        self.settle = settle if settle is not None else self.default_settle
        self.hold_gains = hold_gains
        self.readiness = readiness
        self.print = print_fn
        self.thrust = ThrustModel(0.5)
        self.noise: VehicleNoise | None = None
        self.identify = False                      # --identify: measure the attitude response after arming
        self.response: AttitudeResponse | None = None
        self.fly_back = self.default_fly_back      # [settle] fly_back
        self.position_targets = False              # set by prepare(): fly-backs on the vehicle's position controller
        self.hover_noise: HoverNoise | None = None
        self.periodic_settings = PeriodicSettings()   # [settle] periodic_*: a periodic residual in the hold
        self.periodic: PeriodicHold | None = None      # made at the first fly-back on our cascade

    def prepare(self, link: VehicleLink, control_rate_hz: float) -> None:
        self.thrust = ThrustModel(link.require_param(prof.HOVER_THRUST_PARAM["px4"]))
        set_message_intervals(link, control_rate_hz)
        wait_until_ready(link, self.readiness, self.print).close()
        self.calibrate_settle(link)
        self.check_position_targets(link)

    def check_position_targets(self, link: VehicleLink) -> None:
        """Fly-backs on the vehicle's own position controller if [settle] fly_back asks for it and the vehicle
        says it takes position targets; on our cascade otherwise."""
        self.position_targets = self.fly_back == "position_targets" and takes_position_targets(link)
        self.print("fly-back: " + ("the vehicle's own position controller (SET_POSITION_TARGET_LOCAL_NED)"
                                   if self.position_targets else "attitude and thrust setpoints (our position hold)")
                   + f" ([settle] fly_back = {self.fly_back!r})")

    def _fly_back(self, stepper: Stepper, initial_ned_m: NDArray[np.float64],
                  yaw_rad: float) -> tuple[VehicleState, SettleJudge]:
        if self.position_targets and isinstance(stepper, VehicleClockStepper):
            self.calibrate_in_hover(stepper, initial_ned_m, yaw_rad)
            return fly_back_on_position(stepper, initial_ned_m, yaw_rad, self.settle)
        if self.periodic is None:
            self.periodic = periodic_hold(self.periodic_settings, self.hold_gains, self.print)
        return fly_back(stepper, self.thrust, initial_ned_m, yaw_rad, self.settle, self.hold_gains,
                        partial(self._correct_bias_near, stepper), self.periodic)

    def _correct_bias_near(self, stepper: Stepper, judge: SettleJudge) -> None:
        """While a settle has not passed: the bias correction, only once the window is near the target and
        slow (NEAR_FACTOR times the tolerances; on the approach the reported velocity lags the position's)."""
        last = judge.last
        if (last is not None and last.position_ratio <= NEAR_FACTOR
                and last.speed_m_s <= NEAR_FACTOR * self.settle.speed_tol_m_s):
            self._correct_bias(stepper, judge)

    def _correct_bias(self, stepper: Stepper, judge: SettleJudge, say: bool = False) -> None:
        """Half of the settle window's significant residual velocity bias into the stepper's, where the
        stepper does not track the bias continuously (ArduCopter's is steady); on PX4 SIH a 1 s window's
        residual is the GPS drift's noise (+-0.3 m/s measured), not a bias. Also while a settle is not
        passing yet: a bias measured at rest just after a landing was 3 cm/s off in E, and the fly-back
        could then not settle in 45 s (it drifted at 2.2 cm/s)."""
        if not isinstance(stepper, VehicleClockStepper) or judge.last is None or stepper.bias_tau_s is not None:
            return
        residual = judge.last.significant_bias()     # what the reported velocity still says beyond the position
        if any(residual):
            stepper.velocity_bias_ned_m_s = vec3(b + BIAS_STEP * r
                                                 for b, r in zip(stepper.velocity_bias_ned_m_s, residual, strict=True))
            if say:
                self.print("velocity bias removed from the reported velocity: ("
                           + ", ".join(f"{b * 100:.2f}" for b in stepper.velocity_bias_ned_m_s) + ") cm/s N, E, D")

    def calibrate_settle(self, link: VehicleLink) -> None:
        """Measure the noise at rest (settle.rest_s of vehicle time) and scale the settle criterion to it."""
        if self.settle.rest_s <= 0:
            return
        self.noise = measure_rest_noise(link, self.settle.rest_s, timeout_s=max(30.0, 3 * self.settle.rest_s),
                                        detrend=self.settle.rest_detrend)
        self.settle = self.settle.scaled(self.noise)
        if self.vertical_floor_m is not None:
            n, e, d = self.settle.position_tols_m()
            d_tol = max(self.vertical_floor_m, self.settle.k_sigma * self.noise.position_sd_m[2])
            self.settle = replace(self.settle, axis_tol_m=(n, e, d_tol))
        self.print(f"noise at rest: {self.noise.describe()}")
        self.print(f"settle criterion (k = {self.settle.k_sigma:g} sigma, floors as configured): "
                   f"{self.settle.describe()}")

    def make_stepper(self, link: VehicleLink, control_rate_hz: float) -> Stepper:
        """Real time, sample n = the vehicle's state stamped anchor + n T (clocked.py); the velocity
        bias measured at rest, if any, removed from the start."""
        stepper = VehicleClockStepper(link, control_rate_hz, bias_tau_s=self.velocity_bias_tau_s)
        if self.noise is not None:
            stepper.velocity_bias_ned_m_s = self.noise.velocity_bias_m_s
        return stepper

    def enter_setpoint_mode(self, link: VehicleLink, stepper: Stepper, yaw_rad: float) -> None:
        here = position_ned(stepper.current())
        hold_at(stepper, self.thrust, here, yaw_rad, PRESTREAM_S, self.hold_gains)
        px4_set_mode(link, prof.PX4_MAIN_MODE_OFFBOARD)
        confirm_mode(link, {prof.PX4_CUSTOM_MODE_OFFBOARD}, "OFFBOARD", stepper, (self.thrust, here, yaw_rad))

    def calibrate_in_hover(self, stepper: VehicleClockStepper, initial_ned_m: NDArray[np.float64],
                           yaw_rad: float) -> None:
        """Once, before the first settle: hover_noise_s held at the initial state on the vehicle's own
        position controller; the settle criterion widened to k sigma of what the estimate did there."""
        if self.hover_noise is not None or self.hover_noise_s <= 0:
            return
        target = np.asarray(initial_ned_m, dtype=float)
        for _ in range(int(math.ceil(self.settle.timeout_s / stepper.dt_s))):
            state = hold_on_position(stepper, target, yaw_rad, stepper.dt_s)
            if np.all(np.abs(position_ned(state) - target) <= APPROACH_M):
                break
        else:
            raise LinkError(f"did not come within {APPROACH_M:g} m of the initial state {np.round(target, 3).tolist()} "
                            f"(NED) in {self.settle.timeout_s:g} s of vehicle time "
                            f"(last {np.round(position_ned(state), 3).tolist()})")
        hold_on_position(stepper, target, yaw_rad, SETTLE_IN_S)
        states = [hold_on_position(stepper, target, yaw_rad, stepper.dt_s)
                  for _ in range(int(round(self.hover_noise_s / stepper.dt_s)))]
        self.hover_noise = hover_noise(states, target, self.settle.hold_s, stepper.dt_s)
        self.settle = self.settle.widened(self.hover_noise)
        self.print(f"noise in hover: {self.hover_noise.describe()}")
        self.print(f"settle criterion (k = {self.settle.k_sigma:g} sigma of the hover noise where above): "
                   f"{self.settle.describe()}")

    def limit_start_offset(self, bound_m: float) -> None:
        self.settle = self.settle.limited_by(bound_m)

    def start(self, link: VehicleLink, stepper: Stepper, initial_ned_m: NDArray[np.float64], yaw_rad: float) -> None:
        here = position_ned(stepper.current())
        hold_at(stepper, self.thrust, here, yaw_rad, PRESTREAM_S, self.hold_gains)
        arm_with_retries(link, lambda: arm(link), self.readiness,
                         lambda s: hold_at(stepper, self.thrust, here, yaw_rad, s, self.hold_gains), self.print)
        self.enter_setpoint_mode(link, stepper, yaw_rad)

    def identify_if_asked(self, stepper: Stepper, initial_ned_m: NDArray[np.float64], yaw_rad: float,
                          repeats: int = 3) -> None:
        """--identify (after start, with the safety monitor on): at the initial state, ``repeats`` bounded
        roll doublets; the median is ``response``."""
        if not self.identify:
            return
        fits = []
        for _ in range(repeats):
            self._fly_back(stepper, initial_ned_m, yaw_rad)
            fits.append(identify_attitude(stepper, self.thrust, initial_ned_m, yaw_rad))
            self.print(f"identified: {fits[-1].describe()}")
        delays = sorted(f.delay_s for f in fits)
        bws = sorted(f.bandwidth_rad_s for f in fits)
        self.response = AttitudeResponse(delays[len(fits) // 2], bws[len(fits) // 2],
                                         source=f"identified, median of {repeats}")

    def to_initial_state(self, link: VehicleLink, stepper: Stepper, initial_ned_m: NDArray[np.float64],
                         yaw_rad: float) -> VehicleState:
        state, judge = self._fly_back(stepper, initial_ned_m, yaw_rad)
        if judge.relaxed:
            self.print(f"settled within {self.settle.describe_relaxed(judge.relax_level)}")
        self._correct_bias(stepper, judge, say=True)
        if isinstance(stepper, VehicleClockStepper):        # mission time 0 = the stamp of this state
            if self.position_targets:
                # the vehicle's newest state (at most catch-up's 0.1 s after the settled one): a ground station
                # that flew back behind the vehicle would otherwise start the iteration as far behind it, and
                # PX4's z loop lost control at 110-136 ms of lag (thrust saturated half the time; session 5)
                stepper.drain()
                state = stepper.current_newest()
            stepper.anchor(state)
            link.state.t0_ms = stepper.sample_stamp_ms
            return stepper.current()
        t0 = link.state.newest_ms()
        link.state.t0_ms = 0 if t0 is None else t0
        return link.state.state() if t0 is not None else state

    def hover(self, link: VehicleLink, stepper: Stepper, duration_s: float) -> None:
        state = stepper.current()
        if self.position_targets and isinstance(stepper, VehicleClockStepper):
            hold_on_position(stepper, position_ned(state), state.yaw_rad, duration_s)
            return
        hold_at(stepper, self.thrust, position_ned(state), state.yaw_rad, duration_s, self.hold_gains)

    def stop(self, link: VehicleLink, stepper: Stepper | None, land: bool) -> None:
        if land:
            px4_set_mode(link, prof.PX4_MAIN_MODE_AUTO, prof.PX4_SUB_MODE_AUTO_LAND)
        else:
            px4_set_mode(link, prof.PX4_MAIN_MODE_AUTO, prof.PX4_SUB_MODE_AUTO_LOITER)
