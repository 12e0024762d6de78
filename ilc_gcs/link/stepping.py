"""Control-period stepping over a link: lockstep (the plant's ``--clock lockstep``) or real time.

A stepper sends one SET_ATTITUDE_TARGET per control period and hands back the state of the
next period. Lockstep: the plant advances exactly one period per setpoint and answers with
ATTITUDE and LOCAL_POSITION_NED stamped with the new time; the stepper waits for that pair
before returning, so the learner always sees the state its setpoint produced (no transport
delay). Each setpoint is stamped with the time it steps the plant to
(protocol.mavlink_profile.lockstep_stamp_steps): the plant steps only on that stamp and answers any
other copy with its current state. So when the pair does not come back within RESEND_S (the
setpoint or its answer lost), the same stamped setpoint is simply sent again: a plant that missed it
steps, one that stepped answers again, and a duplicated or late datagram never steps it twice.
Real time: paced by the monotonic clock
at the control rate; the newest telemetry is the state (a position older than one control
period than the attitude is warned about once).
"""
from __future__ import annotations

import time
from typing import Protocol

from protocol.types import VehicleState

from .connection import LinkError, VehicleLink, mavlink

STALL_S = 0.25            # sync: ask for the state again after this long
RESEND_S = 0.01           # step: resend the stamped setpoint after this long without its answer
LOCKSTEP_STEP_TIMEOUT_S = 5.0


class Stepper(Protocol):
    """What flies a vehicle one control period at a time."""

    dt_s: float

    def current(self) -> VehicleState: ...

    def step(self, roll_rad: float, pitch_rad: float, yaw_rad: float,
             rates_frd_rad_s: tuple[float, float, float] | None, thrust_norm: float) -> VehicleState: ...


def _request_state(link: VehicleLink) -> None:
    link.request_message(mavlink.MAVLINK_MSG_ID_ATTITUDE)
    link.request_message(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED)


class LockstepStepper:
    """One setpoint = one plant period of ``dt_ms`` milliseconds."""

    def __init__(self, link: VehicleLink, control_rate_hz: float) -> None:
        dt_ms = 1000.0 / control_rate_hz
        if abs(dt_ms - round(dt_ms)) > 1e-9:
            raise ValueError(f"lockstep needs a control period of whole milliseconds, got {dt_ms} ms")
        self.link = link
        self.dt_ms = int(round(dt_ms))
        self.dt_s = self.dt_ms * 1e-3
        self.expected_ms: int | None = None
        self.resends = 0

    def sync(self, time_boot_ms: int | None = None) -> VehicleState:
        """Wait for the pair at ``time_boot_ms`` (after a reset), or at whatever time the plant is at."""
        link = self.link
        link.state.clear()
        _request_state(link)
        deadline = time.monotonic() + LOCKSTEP_STEP_TIMEOUT_S
        next_request = time.monotonic() + STALL_S
        while True:
            st = link.state
            if time_boot_ms is not None and st.synchronized_at(time_boot_ms):
                break
            if time_boot_ms is None and st.has_both() \
                    and int(st.attitude.time_boot_ms) == int(st.position.time_boot_ms):
                time_boot_ms = int(st.attitude.time_boot_ms)
                break
            now = time.monotonic()
            if now > deadline:
                raise LinkError(f"lockstep: no ATTITUDE + LOCAL_POSITION_NED at boot time {time_boot_ms} ms")
            if now > next_request:
                _request_state(link)
                next_request = now + STALL_S
            link.poll(0.05)
        self.expected_ms = time_boot_ms
        return link.state.state()

    def current(self) -> VehicleState:
        if self.expected_ms is None:
            return self.sync()
        return self.link.state.state()

    def step(self, roll_rad: float, pitch_rad: float, yaw_rad: float,
             rates_frd_rad_s: tuple[float, float, float] | None, thrust_norm: float) -> VehicleState:
        if self.expected_ms is None:
            self.sync()
        assert self.expected_ms is not None
        link = self.link
        self.expected_ms += self.dt_ms
        stamp = self.expected_ms                    # the time this setpoint steps the plant to
        link.send_attitude_target(roll_rad, pitch_rad, yaw_rad, rates_frd_rad_s, thrust_norm, stamp)
        start = time.monotonic()
        resend_at = start + RESEND_S
        st = link.state
        while not st.synchronized_at(stamp):
            now = time.monotonic()
            if now - start > LOCKSTEP_STEP_TIMEOUT_S:
                link.check_alive()
                raise LinkError(f"lockstep: the plant did not answer the setpoint for {stamp} ms "
                                f"({self.resends} resends so far)")
            stamps = [int(m.time_boot_ms) for m in (st.attitude, st.position) if m is not None]
            if any(t > stamp for t in stamps):
                raise LinkError(f"lockstep: the plant is at {max(stamps)} ms, past the {stamp} ms "
                                "this setpoint was for (stepped twice)")
            if now >= resend_at:                    # lost setpoint or lost answer: the same stamp is safe
                link.send_attitude_target(roll_rad, pitch_rad, yaw_rad, rates_frd_rad_s, thrust_norm, stamp)
                self.resends += 1
                resend_at = now + RESEND_S
            link.pump(min(0.05, max(0.0, resend_at - now)))
        return st.state()


class RealtimeStepper:
    """Setpoints at the control rate of wall time; the newest telemetry is the state.

    Kept for vehicles whose telemetry stamps cannot be trusted; the vehicle profiles fly real time
    with :class:`ilc_gcs.vehicles.clocked.VehicleClockStepper`, which pairs sample n with the
    vehicle's state stamped t0 + n T (newest-telemetry pairing is sometimes one sample off)."""

    def __init__(self, link: VehicleLink, control_rate_hz: float, state_timeout_s: float = 1.0) -> None:
        self.link = link
        self.dt_s = 1.0 / control_rate_hz
        self.state_timeout_s = state_timeout_s
        self._next = time.monotonic()
        self.position_lag_warned = False

    def current(self) -> VehicleState:
        """The newest pair, at the older stamp; warns once if the position lags by more than a period."""
        link = self.link
        link.wait_for_telemetry(self.state_timeout_s)
        state = link.state.state()
        lag_ms = link.state.position_lag_ms()
        if not self.position_lag_warned and lag_ms > self.dt_s * 1e3:
            self.position_lag_warned = True
            link.warn(f"LOCAL_POSITION_NED is {lag_ms} ms older than ATTITUDE (control period "
                      f"{self.dt_s * 1e3:g} ms): states are taken at the older stamp; raise the position rate")
        return state

    def restart_clock(self) -> None:
        self._next = time.monotonic()

    def step(self, roll_rad: float, pitch_rad: float, yaw_rad: float,
             rates_frd_rad_s: tuple[float, float, float] | None, thrust_norm: float) -> VehicleState:
        link = self.link
        link.send_attitude_target(roll_rad, pitch_rad, yaw_rad, rates_frd_rad_s, thrust_norm)
        self._next += self.dt_s
        now = time.monotonic()
        if self._next < now - 5 * self.dt_s:       # fell far behind: do not burst to catch up
            self._next = now
        while True:
            left = self._next - time.monotonic()
            if left <= 0:
                break
            link.poll(left)
        link.drain(200)
        return self.current()
