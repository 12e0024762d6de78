"""Position hold for vehicles without a reset: fly back to the initial state and settle, or hover.

A cascade on NED position, per axis, turned into level-relative attitude and specific thrust:
v_cmd = sign(e) min(Kp |e|, v_max, sqrt(2 a_brake |e|)) (e = p_target - p; the square root brakes
in time, no overshoot), a = Kv (v_cmd - v) + Ki integral(e), the integral running only within
``integral_zone_m`` of the target and below ``integral_speed_m_s`` (it absorbs a hover-thrust or
mass mismatch without winding up on the approach), clamped. Near the target this is a = Kv Kp e - Kv v: the
defaults put the x-y poles at -1, -1, -1 (1/s) and the z poles at -2.3 +- 2.3j and -0.37, so the
vehicle stops without the slow overshoot of the old PD-I (24 s to settle a 2 m climb, 25 s after a 10 m
take-off; now a few seconds). Horizontal gains stay gentle because attitude loops of unknown
vehicles (and the thesis's own, in the plant) are slow; z acts through thrust directly.
pitch = -atan(a_fwd / g), roll = atan(a_right / g) (positive roll pushes east, nose-up pitch
pushes south at yaw 0, protocol/frames.py); specific thrust (g - a_down) / (cos roll cos pitch).
Tilt and vertical acceleration are clamped.
"""
from __future__ import annotations

import math
import time
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Callable, Iterator

import numpy as np
from numpy.typing import NDArray

from protocol.frames import body_rates_from_euler_rates, rotate_to_heading
from protocol.types import VehicleState

from ..link import LinkError, Stepper
from .base import SettleCriterion, ThrustModel
from .clocked import VehicleClockStepper
from .periodic import PeriodicHold, PeriodicSettings, hold_response
from .settle import SettleJudge

FLYBACK_MAX_LAG_S = 0.1   # a fly-back or hover flies at most this long (vehicle time) on a stale state


@dataclass(frozen=True)
class HoldGains:
    """Gains of the fly-back / hover cascade, horizontal (xy) and vertical (z), and its limits."""

    kp_xy_1_s: float = 1.0            # position error -> velocity command
    kv_xy_1_s: float = 3.0            # velocity error -> acceleration
    kp_z_1_s: float = 2.5
    kv_z_1_s: float = 5.0
    ki_xy_1_s3: float = 1.0           # integral of position error -> acceleration (inside the zone)
    ki_z_1_s3: float = 4.0
    integral_zone_m: float = 0.3
    integral_speed_m_s: float = 0.03  # ... and only while slower than this (no wind-up on the approach)
    brake_accel_m_s2: float = 1.5     # v_cmd <= sqrt(2 a_brake |e|): stop without overshoot
    max_integral_m_s: float = 1.0
    max_speed_xy_m_s: float = 2.0
    max_speed_z_m_s: float = 2.5
    max_tilt_rad: float = math.radians(15.0)
    max_vertical_accel_m_s2: float = 3.0
    rate_feedforward: bool = True     # send the commanded roll/pitch's own rate with it (RateFeedforward)
    max_rate_feedforward_rad_s: float = 3.0   # ... clamped: a command jump must not become a rate kick


class RateFeedforward:
    """The body rates of the roll/pitch command sequence: its backward difference over one period, yaw
    rate 0. An attitude law of the eq. 4.78 kind (Kp on the angle, Kd on the rate error) follows an angle
    command without its rate at Kp/Kd only: 0.67 1/s on our plant (Kp 5, Kd 7.5), far below the hold's
    x-y velocity loop (Kv 3), which then diverged from a 0.3 m offset even without disturbance or delay
    (in process: to 3.6 m in 21 s; over MAVLink in real time with eq. 5.2: 15 m in 30 s). With the rate
    the angle follows at the rate loop's bandwidth (279 1/s). None when ``enabled`` is False. Each Euler
    rate is clamped to ``max_rate_rad_s``: the hold's own commands change slowly (Kv 3 1/s, tilt <= 15 deg),
    but a jump of the state (a stale stretch, a skip) jumps the command, and its difference over one period
    is then a rate kick of up to 52 rad/s (ArduCopter flipped to 64-66 deg in two xy fly-backs at load 7)."""

    def __init__(self, dt_s: float, enabled: bool = True, max_rate_rad_s: float = 3.0) -> None:
        self.dt_s, self.enabled, self.max_rate_rad_s = dt_s, enabled, max_rate_rad_s
        self._last: tuple[float, float] | None = None

    def reset(self) -> None:
        """The next command has no predecessor one period back (after the stepper skipped ahead)."""
        self._last = None

    def rates(self, roll_rad: float, pitch_rad: float) -> tuple[float, float, float] | None:
        if not self.enabled:
            return None
        last, self._last = self._last, (roll_rad, pitch_rad)
        if last is None:
            return 0.0, 0.0, 0.0
        lim = self.max_rate_rad_s
        droll = min(max((roll_rad - last[0]) / self.dt_s, -lim), lim)
        dpitch = min(max((pitch_rad - last[1]) / self.dt_s, -lim), lim)
        return body_rates_from_euler_rates(roll_rad, pitch_rad, droll, dpitch, 0.0)


def hold_command(state: VehicleState, target_ned_m: NDArray[np.float64], yaw_rad: float, gains: HoldGains,
                 gravity_m_s2: float = 9.81, integral: NDArray[np.float64] | None = None,
                 dt_s: float = 0.0,
                 extra_accel_ned_m_s2: NDArray[np.float64] | None = None) -> tuple[float, float, float]:
    """(roll, pitch, specific thrust) that pull the vehicle toward target_ned_m and stop it there.
    ``integral`` (NED, m s) is updated in place by dt_s of position error (inside the zone), if given;
    ``extra_accel_ned_m_s2`` is added to the commanded acceleration (a periodic residual's cancellation)."""
    pos = state.pos_ned_m()
    vel = state.vel_ned_m_s()
    err = np.asarray(target_ned_m) - pos
    kp = np.array([gains.kp_xy_1_s, gains.kp_xy_1_s, gains.kp_z_1_s])
    kv = np.array([gains.kv_xy_1_s, gains.kv_xy_1_s, gains.kv_z_1_s])
    ki = np.array([gains.ki_xy_1_s3, gains.ki_xy_1_s3, gains.ki_z_1_s3])
    vmax = np.array([gains.max_speed_xy_m_s, gains.max_speed_xy_m_s, gains.max_speed_z_m_s])
    speed = np.minimum(np.minimum(kp * np.abs(err), vmax), np.sqrt(2.0 * gains.brake_accel_m_s2 * np.abs(err)))
    a = kv * (np.sign(err) * speed - vel)
    if integral is not None:
        near = (np.abs(err) <= gains.integral_zone_m) & (np.abs(vel) <= gains.integral_speed_m_s)
        integral += np.where(near, err * dt_s, 0.0)
        np.clip(integral, -gains.max_integral_m_s, gains.max_integral_m_s, out=integral)
        a = a + ki * integral
    if extra_accel_ned_m_s2 is not None:
        a = a + extra_accel_ned_m_s2
    # roll and pitch tilt the thrust in the heading the vehicle has, not the one it is told to hold: a yaw
    # that wanders (eq. 5.2's d4 turned the plant 24 deg in a hold) would rotate the feedback by as much
    a_fwd, a_right = rotate_to_heading(float(a[0]), float(a[1]), state.yaw_rad)
    lim = gains.max_tilt_rad
    pitch = min(max(-math.atan2(a_fwd, gravity_m_s2), -lim), lim)
    roll = min(max(math.atan2(a_right, gravity_m_s2), -lim), lim)
    a_down = min(max(float(a[2]), -gains.max_vertical_accel_m_s2), gains.max_vertical_accel_m_s2)
    thrust = (gravity_m_s2 - a_down) / (math.cos(roll) * math.cos(pitch))
    return roll, pitch, thrust


@contextmanager
def catching_up(stepper: Stepper, max_lag_s: float = FLYBACK_MAX_LAG_S) -> Iterator[None]:
    """While flying back or hovering (no learning, so the sample grid does not matter): on a vehicle-clocked
    stepper, skip to the vehicle's newest state whenever its clock is more than ``max_lag_s`` ahead of the
    next sample, instead of replaying older states (clocked.py ``catch_up_ms``). Restored on exit."""
    if not isinstance(stepper, VehicleClockStepper):
        yield
        return
    before = stepper.catch_up_ms
    stepper.catch_up_ms = max_lag_s * 1e3
    try:
        yield
    finally:
        stepper.catch_up_ms = before


def hold_at(stepper: Stepper, thrust: ThrustModel, target_ned_m: NDArray[np.float64], yaw_rad: float,
            duration_s: float, gains: HoldGains = HoldGains()) -> VehicleState:
    """Hold a position for duration_s of control periods."""
    state = stepper.current()
    integral = np.zeros(3)
    ff = RateFeedforward(stepper.dt_s, gains.rate_feedforward, gains.max_rate_feedforward_rad_s)
    with catching_up(stepper):
        for _ in range(max(1, int(round(duration_s / stepper.dt_s)))):
            roll, pitch, a = hold_command(state, target_ned_m, yaw_rad, gains, thrust.gravity_m_s2, integral,
                                          stepper.dt_s)
            state = _step_hold(stepper, ff, roll, pitch, yaw_rad, thrust.normalized(a))
    return state


def _step_hold(stepper: Stepper, ff: RateFeedforward, roll: float, pitch: float, yaw_rad: float,
               thrust_norm: float) -> VehicleState:
    """One hold step; after the stepper skipped ahead the rate feed-forward starts again (a difference over
    one period of commands that are further apart would command a rate many times too large: ArduCopter
    flipped to 64 deg in an xy fly-back under load 7, session 4)."""
    skips = stepper.skips if isinstance(stepper, VehicleClockStepper) else 0
    state = stepper.step(roll, pitch, yaw_rad, ff.rates(roll, pitch), thrust_norm)
    if isinstance(stepper, VehicleClockStepper) and stepper.skips != skips:
        ff.reset()
    return state


def settle_by(stepper: Stepper, target_ned_m: NDArray[np.float64], criterion: SettleCriterion,
              step_toward: Callable[[VehicleState], VehicleState],
              on_window: Callable[[SettleJudge], None] | None = None) -> tuple[VehicleState, SettleJudge]:
    """Step with ``step_toward(state)`` (one control period toward target_ned_m) until a window passes
    ``criterion`` (settle.SettleJudge); returns the state and the judge (its ``last`` window holds the
    velocity bias); LinkError after the timeout, naming the failing test and the values observed.
    ``on_window(judge)`` is called once per window length while it has not settled."""
    state = stepper.current()
    judge = SettleJudge(criterion.position_tols_m(), criterion.speed_tol_m_s, criterion.tilt_tol_rad,
                        criterion.hold_s, stepper.dt_s)
    target = np.asarray(target_ned_m, dtype=float)
    deadline = time.monotonic() + criterion.timeout_s
    skips0 = stepper.skips if isinstance(stepper, VehicleClockStepper) else 0
    n_steps = int(math.ceil(criterion.timeout_s / stepper.dt_s))
    # SettleCriterion.relax_starts: from each of these steps on, within relax_factor^level x the criterion
    relax_at = {int(math.ceil(share * n_steps)): level for level, share in enumerate(criterion.relax_starts(), 1)}
    for i in range(n_steps):
        if i in relax_at:
            loose = criterion.relaxed(relax_at[i])
            judge.relax(loose.position_tols_m(), loose.speed_tol_m_s, loose.tilt_tol_rad, relax_at[i])
        if judge.feed(state, target):
            return state, judge
        if time.monotonic() > deadline:
            break
        if on_window is not None and judge.last is not None and i % judge.n == 0:
            on_window(judge)
        skips = stepper.skips if isinstance(stepper, VehicleClockStepper) else 0
        state = step_toward(state)
        if isinstance(stepper, VehicleClockStepper) and stepper.skips != skips:
            judge.window.clear()            # the window's samples are one period apart: start it again
    skipped = (stepper.skips if isinstance(stepper, VehicleClockStepper) else 0) - skips0
    behind = ""
    if skipped:         # each skip starts the window again: a ground station always behind never judges one
        behind = (f"; {'the ground station could not keep up: ' if judge.best is None else ''}it fell more than "
                  f"{FLYBACK_MAX_LAG_S:g} s behind the vehicle's clock {skipped} times (skipped to its newest state)")
    relaxed = "".join(f", {criterion.relax_factor ** level:g} x it after {share * criterion.timeout_s:g} s"
                      for level, share in enumerate(criterion.relax_starts()[:judge.relax_level], 1))
    raise LinkError(f"did not settle at the initial state {np.round(target, 3).tolist()} (NED) within "
                    f"{criterion.timeout_s:g} s: {judge.failure()} "
                    f"(criterion: {criterion.describe()}{relaxed}){behind}")


def fly_back(stepper: Stepper, thrust: ThrustModel, target_ned_m: NDArray[np.float64], yaw_rad: float,
             criterion: SettleCriterion, gains: HoldGains = HoldGains(),
             on_window: Callable[[SettleJudge], None] | None = None,
             periodic: PeriodicHold | None = None) -> tuple[VehicleState, SettleJudge]:
    """Fly to target_ned_m on our cascade (attitude + thrust setpoints) and settle there (settle_by). With
    ``periodic`` (periodic.py; a vehicle-clocked stepper only): a periodic residual of the hold is detected,
    then cancelled in it, and the settled hold goes on until the residual's phase is the first iteration's."""
    integral = np.zeros(3)
    ff = RateFeedforward(stepper.dt_s, gains.rate_feedforward, gains.max_rate_feedforward_rad_s)
    target = np.asarray(target_ned_m, dtype=float)
    if periodic is not None:
        periodic.restart()

    def toward(state: VehicleState) -> VehicleState:
        extra = None
        if periodic is not None and isinstance(stepper, VehicleClockStepper):
            t_s = stepper.sample_stamp_ms * 1e-3        # the vehicle's clock: the disturbance's, if it has one
            periodic.observe(t_s, state.pos_ned_m() - target, criterion.position_tols_m(), stepper.dt_s)
            extra = periodic.accel(t_s)
        roll, pitch, a = hold_command(state, target, yaw_rad, gains, thrust.gravity_m_s2, integral, stepper.dt_s,
                                      extra)
        return _step_hold(stepper, ff, roll, pitch, yaw_rad, thrust.normalized(a))
    with catching_up(stepper):
        state, judge = settle_by(stepper, target, criterion, toward, on_window)
        if periodic is not None and isinstance(stepper, VehicleClockStepper):
            for _ in range(periodic.start_wait_steps(stepper.sample_stamp_ms * 1e-3, stepper.dt_s)):
                state = toward(state)
            # the settled hold's trim (its integral: the push's mean, a hover-thrust mismatch) goes on with it
            periodic.set_trim(integral * np.array([gains.ki_xy_1_s3, gains.ki_xy_1_s3, gains.ki_z_1_s3]), state.yaw_rad)
        return state, judge


def periodic_hold(settings: PeriodicSettings, gains: HoldGains, say: Callable[[str], None]) -> PeriodicHold:
    """A PeriodicHold for this cascade: G(j w) from its gains (x, y alike, z), samples within its integral zone."""
    def response_at(omega_rad_s: float) -> tuple[complex, complex, complex]:
        xy = hold_response(omega_rad_s, gains.kp_xy_1_s, gains.kv_xy_1_s, gains.ki_xy_1_s3)
        return xy, xy, hold_response(omega_rad_s, gains.kp_z_1_s, gains.kv_z_1_s, gains.ki_z_1_s3)
    return PeriodicHold(settings, response_at, gains.integral_zone_m, say)
