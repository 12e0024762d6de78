"""The MAVLink fly runner: a mission flown again and again on a vehicle, learning every time.

Per iteration: the profile brings the vehicle to the initial state (the plant's reset, or fly
back and settle); the learner gives one attitude+thrust target per control period from the state
measured at t_i, the profile normalizes the thrust and the stepper streams it (lockstep or real
time); after the last sample the learner updates its memory and a progress line is printed.

Aborts (heartbeat lost > 1.5 s, position error beyond the bound, Ctrl-C, link errors, non-finite
telemetry, an iteration sink that cannot save: OSError) drop the iteration (learner.abort_iteration:
the memory of completed iterations is untouched), level and hover the vehicle, then land it if
asked; the run ends there. Whatever happens, the vehicle is not left armed without setpoints: any
other exception also stops it (profile.stop(): land, or hand over to a hold mode) before it propagates.

Memory can be injected: build the learner with an initial IterationMemory (warm start, resume),
and pass ``on_iteration(k, memory, outcome)`` to receive each completed iteration (a store sink).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np
from numpy.typing import NDArray

from protocol.frames import thesis_to_ned_position
from protocol.mavlink_profile import GUID_TIMEOUT_RANGE_S
from protocol.summary import IterationSummary, summarize
from protocol.types import AttitudeThrustTarget, VehicleState

from ..learning.learner import IterationOutcome, Learner
from ..learning.memory import IterationMemory
from ..link import LinkError, LinkLost, Stepper, VehicleLink
from ..vehicles.base import VehicleProfile
from ..vehicles.clocked import VehicleClockStepper
from .safety import SafetyAbort, SafetyLimits, SafetyMonitor

IterationSink = Callable[[int, IterationMemory, IterationOutcome], None]
LAG_SAID_MS = 50.0          # a completed iteration whose setpoints fell further behind the vehicle says so


@dataclass(frozen=True)
class SafetyOptions:
    """Abort limits (safety.py), and what to do when stopping."""

    max_position_error_m: float = 5.0
    abort_hover_s: float = 1.0
    land: bool = True
    max_tilt_deg: float = 45.0
    min_height_m: float = 0.7
    # real time: an iteration in which a setpoint went out this far behind the vehicle's clock (it flew that
    # long on the previous one: a SITL catching up after a CPU stall) is not learned from but flown again,
    # up to max_reflights times in a row (measured: blow-ups of 0.1-10 m in z followed such 300-360 ms jumps)
    max_behind_s: float = 0.2
    max_reflights: int = 3
    # real time: an iteration in which a step waited longer than this (wall s) for the vehicle's state (its clock
    # or its telemetry stalled: a SITL that lost the CPU; PX4 SIH stopped sending 0.45 s into an xy iteration on a
    # loaded machine, session 4, and the iteration was flown on extrapolated states) is flown again in the same way
    max_stall_s: float = 0.5
    # the vehicle's own setpoint-loss timeout (s of vehicle time), where the profile can set it (ArduCopter's
    # GUID_TIMEOUT, 0.1-5 s; its default 3 s): a ground station that stalls leaves the vehicle levelled, its body
    # rates zeroed and its climb rate held at 0 by its own z controller after this long, not flying on the last
    # thrust and rates (a 1.15 s stall at x5 left ArduCopter on thrust 0.17 into the ground at 5.7 m/s). As
    # max_behind_s: a stall that long stops the iteration too. 0 leaves the vehicle's own value.
    vehicle_setpoint_timeout_s: float = 0.2
    # real time: an iteration is also flown again when its setpoints' latency averaged over 0.5 s (clocked.py
    # LATENCY_WINDOW) exceeded this: a latency held that long, each setpoint under max_behind_s, eats the z loop's
    # phase margin (tuning.py sets it for ArduCopter from the z gains, gains.z_delay_budget: 43 ms of vehicle time,
    # 9 ms of the ground station's wall time at x5); the default never fires before max_behind_s
    max_mean_behind_s: float = 0.2

    def __post_init__(self) -> None:
        self.limits()           # validates
        if not self.abort_hover_s >= 0:
            raise ValueError("abort_hover_s must be >= 0")
        if not (self.max_behind_s > 0 and self.max_mean_behind_s > 0 and self.max_reflights >= 1
                and self.max_stall_s > 0):
            raise ValueError("max_behind_s, max_mean_behind_s and max_stall_s must be > 0 and max_reflights >= 1")
        lo, hi = GUID_TIMEOUT_RANGE_S
        if not (self.vehicle_setpoint_timeout_s == 0 or lo <= self.vehicle_setpoint_timeout_s <= hi):
            raise ValueError(f"vehicle_setpoint_timeout_s must be 0 (the vehicle's own) or within {lo:g}..{hi:g} s, "
                             f"got {self.vehicle_setpoint_timeout_s:g}")

    def limits(self) -> SafetyLimits:
        return SafetyLimits(self.max_position_error_m, self.max_tilt_deg, self.min_height_m)


class IterationAborted(RuntimeError):
    """An iteration stopped before its last sample; the message is the reason."""


@dataclass
class FlyResult:
    """What a run leaves: one summary per iteration flown (aborted ones flagged), the outcomes of
    the completed ones, and the clock figures."""

    summaries: list[IterationSummary] = field(default_factory=list)
    outcomes: list[IterationOutcome] = field(default_factory=list)
    abort_reason: str | None = None
    sim_time_s: float = 0.0
    wall_time_s: float = 0.0
    lockstep: bool = False
    vehicle: str = ""
    late_setpoints: int = 0         # real time: setpoints sent on the newest telemetry, not on their stamp
    reflights: int = 0              # iterations flown again: setpoints too far behind the vehicle's clock
    stall_reflights: int = 0        # iterations flown again: the vehicle's clock or telemetry stalled
    setpoints: int = 0
    latency_reflights: int = 0      # ... of those: the latency averaged over 0.5 s beyond max_mean_behind_s
    # per iteration flown to its end or stopped for a re-flight: (k, the most a setpoint went out behind the vehicle's
    # clock, the worst 0.5 s mean of that, ms; learned from or not)
    latencies_ms: list[tuple[int, float, float, bool]] = field(default_factory=list)

    @property
    def speed_ratio(self) -> float:
        return self.sim_time_s / self.wall_time_s if self.wall_time_s > 0 else float("nan")


class FlyRunner:
    """Flies ``learner`` over ``link`` with ``profile``."""

    def __init__(self, link: VehicleLink, profile: VehicleProfile, learner: Learner, initial_pos_m: NDArray[np.float64],
                 desired_pos_m: NDArray[np.float64], control_rate_hz: float, yaw_rad: float = 0.0,
                 safety: SafetyOptions = SafetyOptions(), on_iteration: IterationSink | None = None,
                 print_fn: Callable[[str], None] = print, label: str = "",
                 annotate: Callable[[IterationSummary], IterationSummary] | None = None) -> None:
        self.link, self.profile, self.learner = link, profile, learner
        self.initial_ned_m = thesis_to_ned_position(np.asarray(initial_pos_m, dtype=float))
        self.desired_pos_m = np.asarray(desired_pos_m, dtype=float)
        if self.desired_pos_m.shape != (len(learner.grid_t_s), 3):
            raise ValueError(f"desired positions must be ({len(learner.grid_t_s)}, 3), got {self.desired_pos_m.shape}")
        # the error bound's reference, NED, converted once (plain floats: the per-sample check is scalar)
        self._desired_ned_m: list[list[float]] = thesis_to_ned_position(self.desired_pos_m).tolist()
        self.control_rate_hz = control_rate_hz
        self.yaw_rad = yaw_rad
        self.safety = safety
        self.on_iteration = on_iteration
        self.print = print_fn
        self.label = label
        self.annotate = annotate        # adds what the learner does not see (true error, saturation)
        self.stepper: Stepper | None = None
        self.monitor = SafetyMonitor(link, safety.limits(), getattr(profile, "setpoint_modes", None))
        self.on_started: Callable[[], None] | None = None      # after arming, before iteration 1 (--identify)

    # ----- one iteration -----
    def _fly_iteration(self, stepper: Stepper, state: VehicleState, rec: NDArray[np.float64]) -> int:
        """Stream the mission; fills rec (N, 6: thesis position, angles) and returns samples flown. The
        safety rules judge every sample before its setpoint goes out; the record is a row of plain floats
        (thesis Z up = -down, protocol.frames)."""
        learner, thrust, monitor, desired_ned_m = self.learner, self.profile.thrust, self.monitor, self._desired_ned_m
        rate_hz = self.control_rate_hz
        clocked = isinstance(stepper, VehicleClockStepper)
        periodic = getattr(self.profile, "periodic", None)      # a periodic residual the hold found (px4, ardupilot)
        for i in range(len(learner.grid_t_s)):
            rec[i] = (state.north_m, state.east_m, -state.down_m, state.roll_rad, state.pitch_rad, state.yaw_rad)
            monitor.check(state)
            monitor.check_error(state, desired_ned_m[i], i / rate_hz)
            target = learner.setpoint(i, state)
            if periodic is not None and isinstance(stepper, VehicleClockStepper):
                target = periodic.corrected(target, stepper.sample_stamp_ms * 1e-3, state.yaw_rad, thrust.gravity_m_s2)
            state = stepper.step(target.roll_rad, target.pitch_rad, target.yaw_rad,
                                 (target.roll_rate_rad_s, target.pitch_rate_rad_s, target.yaw_rate_rad_s),
                                 thrust.normalized(target.specific_thrust_m_s2))
            if isinstance(stepper, VehicleClockStepper) and self._refly_reason(stepper) is not None:
                # it will be flown again, not learned from: stop now rather than fly the rest on stale states
                # (the z loop, Kp_z g 118 1/s^2, answered such a backlog with thrust 0 and 1: ArduCopter and
                # the calibrated plant at x5, session 4) or on states extrapolated over a stall; the fly-back
                # skips to the newest state
                self._hold_attitude(target)
                return i + 1
        if clocked:
            self._hold_attitude(target)
        return len(learner.grid_t_s)

    def _refly_reason(self, stepper: VehicleClockStepper) -> str | None:
        """Why the iteration in progress must be flown again (not learned from), or None: a setpoint went out
        more than max_behind_s behind the vehicle's clock, or a step waited more than max_stall_s for its state."""
        if stepper.max_behind_ms > self.safety.max_behind_s * 1e3:
            return (f"a setpoint went out {stepper.max_behind_ms:.0f} ms behind the vehicle's clock (it flew that "
                    "long on the previous one)")
        if stepper.max_mean_behind_ms > self.safety.max_mean_behind_s * 1e3:
            return (f"its setpoints went out {stepper.max_mean_behind_ms:.0f} ms behind the vehicle's clock on average "
                    f"over {stepper.latency_window * stepper.dt_ms / 1e3:g} s, beyond the z loop's latency budget "
                    f"{self.safety.max_mean_behind_s * 1e3:.0f} ms (the ground station could not keep up)")
        if stepper.max_wait_s > self.safety.max_stall_s:
            return (f"the vehicle's telemetry stalled: no state stamped {stepper.max_wait_stamp_ms:.0f} ms for "
                    f"{stepper.max_wait_s:.2f} s of wall time (its clock or its link stopped; the iteration would "
                    "have flown on extrapolated states)")
        return None

    def _hold_attitude(self, target: AttitudeThrustTarget) -> None:
        """Real time, when the iteration's stream ends: the last target again with zero body rates, at once.
        The end-of-iteration work (the learning update, the store) keeps the ground station from streaming
        for 0.4-1.0 s of wall time, and ArduCopter keeps rotating its attitude target at the last setpoint's
        body rates until the next one comes (AC_AttitudeControl::input_quaternion advances the target by
        rate x dt every loop): the xy mission ends with the learner's 15-46 deg/s, and ArduCopter's roll
        ramped to 46.8 deg in a 957 ms gap (x1) and 70.8 deg at x5 before the fly-back's first setpoint
        came (the 'fly-back flips' of session 4, measured from its dataflash log, session 5)."""
        self.link.send_attitude_target(target.roll_rad, target.pitch_rad, target.yaw_rad, (0.0, 0.0, 0.0),
                                       self.profile.thrust.normalized(target.specific_thrust_m_s2))

    def _aborted_summary(self, k: int, rec: NDArray[np.float64], n: int, wall_s: float,
                         reason: str) -> IterationSummary:
        n = max(n, 1)
        err = self.desired_pos_m[:n] - rec[:n, :3]
        s = summarize(k, np.nan_to_num(err, nan=0.0), np.nan_to_num(rec[:n, 3:], nan=0.0), n / self.control_rate_hz,
                      wall_s)
        return IterationSummary(**{**s.to_dict(), "aborted": True, "note": reason})

    def iteration_t0_ms(self) -> int:
        """The vehicle stamp of sample 0 of the iteration just flown: in real time the stepper's anchor (the
        first state after the reset or the settle, a period or more after the reset's own t = 0), in lockstep
        the reset's t = 0. The observer takes the ground truth and rotor outputs from there."""
        stepper = self.stepper
        if isinstance(stepper, VehicleClockStepper) and stepper.anchor_ms is not None:
            return int(round(stepper.anchor_ms))
        return int(self.link.state.t0_ms)

    def run_iteration(self, stepper: Stepper, result: FlyResult) -> None:
        """One iteration, flown again (not learned from) while its setpoints fell too far behind the vehicle."""
        for _ in range(self.safety.max_reflights):
            if self._run_iteration(stepper, result):
                return
        s = self.safety
        mean = f" (or {s.max_mean_behind_s * 1e3:.0f} ms on average)" if s.max_mean_behind_s < s.max_behind_s else ""
        raise IterationAborted(f"{s.max_reflights} flights in a row had setpoints more than {s.max_behind_s * 1e3:.0f} "
                               f"ms behind the vehicle's clock{mean} or its telemetry stalled for more than "
                               f"{s.max_stall_s:g} s")

    def _run_iteration(self, stepper: Stepper, result: FlyResult) -> bool:
        learner = self.learner
        state = self.profile.to_initial_state(self.link, stepper, self.initial_ned_m, self.yaw_rad)
        self.monitor.begin_iteration()
        late0 = stepper.late_steps if isinstance(stepper, VehicleClockStepper) else 0
        k = learner.begin_iteration()
        rec = np.full((len(learner.grid_t_s), 6), np.nan)
        wall0 = time.perf_counter()
        try:
            self._fly_iteration(stepper, state, rec)
        except (IterationAborted, SafetyAbort, LinkError, KeyboardInterrupt) as exc:
            reason = "Ctrl-C" if isinstance(exc, KeyboardInterrupt) else str(exc)
            learner.abort_iteration(reason)
            flown = int(np.sum(np.isfinite(rec[:, 0])))
            summary = self._aborted_summary(k, rec, flown, time.perf_counter() - wall0, reason)
            if self.annotate is not None:
                summary = self.annotate(summary)
            result.summaries.append(summary)
            result.sim_time_s += flown / self.control_rate_hz
            self.print(summary.progress_line(self.label))
            if isinstance(stepper, VehicleClockStepper):        # was the ground station keeping up?
                self.print(f"  its setpoints went out up to {stepper.max_behind_ms:.0f} ms behind the vehicle's clock; "
                           f"the longest wait for a state {stepper.max_wait_s:.2f} s")
            raise IterationAborted(reason) from exc
        except BaseException as exc:
            learner.abort_iteration(f"{type(exc).__name__}: {exc}")
            raise
        refly = self._refly_reason(stepper) if isinstance(stepper, VehicleClockStepper) else None
        if refly is not None:
            assert isinstance(stepper, VehicleClockStepper)
            stalled = (stepper.max_behind_ms <= self.safety.max_behind_s * 1e3
                       and stepper.max_mean_behind_ms <= self.safety.max_mean_behind_s * 1e3)
            learner.abort_iteration("stalled telemetry" if stalled else "stale setpoints")
            result.latencies_ms.append((k, stepper.max_behind_ms, stepper.max_mean_behind_ms, False))
            if not stalled and stepper.max_behind_ms <= self.safety.max_behind_s * 1e3:
                result.latency_reflights += 1
            result.sim_time_s += float(learner.grid_t_s[-1]) + 1.0 / self.control_rate_hz
            if stalled:
                result.stall_reflights += 1
            else:
                result.reflights += 1
            self.print(f"  iteration {k} not learned from, flown again: {refly}")
            return False
        outcome = learner.end_iteration(time.perf_counter() - wall0)
        if isinstance(stepper, VehicleClockStepper):
            result.latencies_ms.append((k, stepper.max_behind_ms, stepper.max_mean_behind_ms, True))
        if self.annotate is not None:
            outcome = replace(outcome, summary=self.annotate(outcome.summary))
        result.summaries.append(outcome.summary)
        result.outcomes.append(outcome)
        result.sim_time_s += float(learner.grid_t_s[-1]) + 1.0 / self.control_rate_hz
        if self.on_iteration is not None:           # stored first: a printed line means a kept iteration
            try:
                self.on_iteration(outcome.summary.k, learner.memory, outcome)
            except OSError as exc:
                raise IterationAborted(f"iteration {outcome.summary.k} could not be saved: {exc}") from exc
        self.print(outcome.summary.progress_line(self.label))
        if isinstance(stepper, VehicleClockStepper) and stepper.max_behind_ms > LAG_SAID_MS:
            self.print(f"  iteration {outcome.summary.k}: setpoints up to {stepper.max_behind_ms:.0f} ms behind the "
                       f"vehicle's clock ({stepper.max_mean_behind_ms:.0f} ms at worst on average over "
                       f"{stepper.latency_window * stepper.dt_ms / 1e3:g} s)")
        if isinstance(stepper, VehicleClockStepper) and stepper.late_steps > late0:
            self.print(f"  iteration {outcome.summary.k}: {stepper.late_steps - late0} of {len(learner.grid_t_s)} "
                       "setpoints late (telemetry of their stamp not there in time: sent on the newest)")
        return True

    # ----- a run -----
    def _stop(self, stepper: Stepper | None, hover_first: bool, link_ok: bool) -> None:
        self.monitor.enabled = False            # stopping: the rules have fired already
        if isinstance(stepper, VehicleClockStepper):
            stepper.guard = None
        if not link_ok:
            self.print("link lost: cannot command the vehicle; its own setpoint-loss failsafe takes over")
            return
        # best effort, step by step: a failing hover must not keep the vehicle from its stop mode
        if hover_first and stepper is not None and self.safety.abort_hover_s > 0:
            try:
                self.profile.hover(self.link, stepper, self.safety.abort_hover_s)
            except (Exception, KeyboardInterrupt) as exc:
                self.print(f"hovering before the stop failed: {exc}")
        try:
            self.profile.stop(self.link, stepper, self.safety.land)
        except (Exception, KeyboardInterrupt) as exc:
            self.print(f"stopping the vehicle failed: {exc}")

    def run(self, iterations: int, prepared: bool = False) -> FlyResult:
        """Prepare (unless ``prepared``), start, fly ``iterations`` iterations (or until an abort), stop."""
        if iterations < 1:
            raise ValueError(f"iterations must be >= 1, got {iterations}")
        link, profile = self.link, self.profile
        if not prepared:
            profile.prepare(link, self.control_rate_hz)
        stepper = profile.make_stepper(link, self.control_rate_hz)
        self.stepper = stepper
        result = FlyResult(lockstep=profile.lockstep, vehicle=profile.name)
        started = False
        try:
            # ground: where a disarmed vehicle stands; a vehicle already armed (hovering from an earlier
            # run, our plant after a resume) is over its local origin's ground (home, at boot)
            self.monitor.set_ground(0.0 if link.armed else stepper.current().down_m)
            profile.limit_start_offset(self.monitor.bound_at_down_m(float(self.initial_ned_m[2])))
            profile.start(link, stepper, self.initial_ned_m, self.yaw_rad)
            started = True
            self.monitor.enabled = True
            if isinstance(stepper, VehicleClockStepper):          # fly-backs and hovers are guarded too
                stepper.guard = self.monitor.check
            if self.on_started is not None:
                self.on_started()
            wall0 = time.perf_counter()
            try:
                for _ in range(iterations):
                    self.run_iteration(stepper, result)
            except (LinkError, SafetyAbort) as exc:   # between iterations (reset, fly-back): the run ends
                raise IterationAborted(str(exc)) from exc
            finally:
                result.wall_time_s = time.perf_counter() - wall0
                if isinstance(stepper, VehicleClockStepper):
                    result.late_setpoints, result.setpoints = stepper.late_steps, stepper.steps
        except IterationAborted as exc:
            result.abort_reason = str(exc)
            cause = exc.__cause__
            lost = isinstance(cause, LinkLost)
            hands_off = isinstance(cause, SafetyAbort) and cause.hands_off
            self.print(f"run aborted: {exc}; " + ("hands off: the vehicle is not ours to command now" if hands_off
                                                  else "stopping the vehicle"))
            if hands_off:
                self.monitor.enabled = False
                return result
            self._stop(stepper, hover_first=not lost, link_ok=not lost)
            return result
        except KeyboardInterrupt:
            result.abort_reason = "Ctrl-C"
            self._stop(stepper, hover_first=started, link_ok=True)
            return result
        except LinkError:
            if started or link.armed:
                self._stop(stepper, hover_first=False, link_ok=True)
            raise
        except BaseException as exc:        # anything else (a bug, a failing learner): stop, then propagate
            self.print(f"unexpected {type(exc).__name__}: {exc}; stopping the vehicle")
            if started or link.armed:
                self._stop(stepper, hover_first=started, link_ok=True)
            raise
        self._stop(stepper, hover_first=False, link_ok=True)
        return result
