"""Readiness before arming: wait, bounded and reported, until a real vehicle can fly; arm with retries.

A vehicle that has just booted answers the arming command with a refusal for tens of seconds
(ArduCopter SITL: "Arm: Need Alt Estimate", "Arm: Gyros inconsistent" for about 22 s, and
LOCAL_POSITION_NED only after about 40-50 s once the EKF uses GPS; PX4: "Arming denied: Resolve
system health failures first" for about 3 s). What MAVProxy and QGroundControl show before
they let a pilot arm, in order:

- SYS_STATUS pre-arm check bit (MAV_SYS_STATUS_PREARM_CHECK, 0x10000000) healthy, where the vehicle
  reports it as present (ArduPilot does; PX4 sends the arming-check result in the same bit);
- LOCAL_POSITION_NED flowing (``min_position_msgs`` received within the last ``position_window_s``);
- EKF_STATUS_REPORT's position flags set, where the vehicle sends that message (ArduPilot);
- a home position (HOME_POSITION, asked for with MAV_CMD_REQUEST_MESSAGE);
- disarmed: a vehicle still landing from an earlier run is waited for (its noise at rest is
  measured next, and arming it again mid-descent would be someone else's flight).

Each condition met is printed once; the pre-arm STATUSTEXTs are kept and the last one is given in
the error if the deadline passes (VehicleNotReady -> exit 3). Arming is then retried after a
"PreArm:"/"Arm:"/"Arming denied" refusal until ``arm_deadline_s`` (a check that flickers), and the
last reason is raised.
"""
from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass
from typing import Any, Callable

from ..link import CommandRefused, LinkError, VehicleLink
from ..link.connection import mavlink
from ..link.listening import subscribe

PREARM_BIT = mavlink.MAV_SYS_STATUS_PREARM_CHECK
EKF_POS_FLAGS = mavlink.EKF_POS_HORIZ_ABS | mavlink.EKF_POS_VERT_ABS
ARM_REFUSAL_PREFIXES = ("PreArm:", "Arm:", "Arming denied", "Preflight Fail", "Preflight")


class VehicleNotReady(LinkError):
    """The vehicle did not become ready to arm in time; the message lists what was missing and why."""


@dataclass(frozen=True)
class ReadinessOptions:
    """Bounds of the wait (wall seconds) and what counts as a flowing position estimate."""

    timeout_s: float = 180.0
    arm_deadline_s: float = 60.0
    arm_retry_s: float = 1.0
    position_window_s: float = 1.0
    min_position_msgs: int = 5
    home_request_s: float = 2.0

    def __post_init__(self) -> None:
        if not (self.timeout_s > 0 and self.arm_deadline_s >= 0 and self.arm_retry_s > 0):
            raise ValueError("readiness timeouts must be > 0")


class ReadinessWatch:
    """Listens to the link and keeps what readiness is judged on."""

    def __init__(self, link: VehicleLink, opts: ReadinessOptions) -> None:
        self.link, self.opts = link, opts
        self.sys_status: Any = None
        self.ekf_flags: int | None = None
        self.home: Any = None
        self.position_times: deque[float] = deque(maxlen=max(64, opts.min_position_msgs))
        self.prearm_texts: list[str] = []
        self.close = subscribe(link, self._on_message)      # stops listening

    def _on_message(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "SYS_STATUS":
            self.sys_status = msg
        elif kind == "EKF_STATUS_REPORT":
            self.ekf_flags = int(msg.flags)
        elif kind == "HOME_POSITION":
            self.home = msg
        elif kind == "LOCAL_POSITION_NED":
            self.position_times.append(time.monotonic())
        elif kind == "STATUSTEXT":
            text = str(msg.text).rstrip("\x00")
            if text.startswith(ARM_REFUSAL_PREFIXES):
                self.prearm_texts.append(text)

    # ----- the conditions -----
    def prearm_ok(self) -> bool | None:
        """True/False from SYS_STATUS's pre-arm bit; None while no SYS_STATUS or the bit is not reported."""
        s = self.sys_status
        if s is None or not int(s.onboard_control_sensors_present) & PREARM_BIT:
            return None
        return bool(int(s.onboard_control_sensors_health) & PREARM_BIT)

    def position_flowing(self) -> bool:
        now = time.monotonic()
        recent = [t for t in self.position_times if now - t <= self.opts.position_window_s]
        return len(recent) >= self.opts.min_position_msgs

    def ekf_ok(self) -> bool | None:
        return None if self.ekf_flags is None else (self.ekf_flags & EKF_POS_FLAGS) == EKF_POS_FLAGS

    def missing(self) -> list[str]:
        """What still keeps the vehicle from being ready (empty: ready)."""
        out = []
        if self.sys_status is None:
            out.append("no SYS_STATUS yet")
        elif self.prearm_ok() is False:
            out.append("SYS_STATUS pre-arm check not passed")
        if not self.position_flowing():
            out.append("LOCAL_POSITION_NED not flowing (no position estimate)")
        if self.ekf_ok() is False:
            out.append(f"EKF_STATUS_REPORT flags 0x{self.ekf_flags:x} lack absolute position")
        if self.home is None:
            out.append("no HOME_POSITION")
        if self.link.armed:
            out.append("still armed (landing from an earlier run?): waiting until it disarms")
        return out

    def last_reason(self) -> str | None:
        return self.prearm_texts[-1] if self.prearm_texts else None


def wait_until_ready(link: VehicleLink, opts: ReadinessOptions = ReadinessOptions(),
                     print_fn: Callable[[str], None] = print) -> ReadinessWatch:
    """Poll until nothing is missing (each condition reported once); VehicleNotReady after timeout_s."""
    watch = ReadinessWatch(link, opts)
    start = time.monotonic()
    deadline = start + opts.timeout_s
    next_home = start
    reported: set[str] = set()
    conditions = {"pre-arm checks passed (SYS_STATUS)":
                  lambda: watch.prearm_ok() is not False and watch.sys_status is not None,
                  "position estimate flowing (LOCAL_POSITION_NED)": watch.position_flowing,
                  "home position set": lambda: watch.home is not None,
                  "disarmed, at rest": lambda: not link.armed}
    while True:
        for name, ok in conditions.items():
            if name not in reported and ok():
                reported.add(name)
                print_fn(f"readiness: {name} after {time.monotonic() - start:.1f} s")
        missing = watch.missing()
        if not missing:
            return watch
        now = time.monotonic()
        if now > deadline:
            reason = watch.last_reason()
            raise VehicleNotReady(f"vehicle not ready to arm after {opts.timeout_s:g} s: {'; '.join(missing)}"
                                  + (f"; last report: {reason!r}" if reason else ""))
        if watch.home is None and now >= next_home:
            link.request_message(mavlink.MAVLINK_MSG_ID_HOME_POSITION)
            next_home = now + opts.home_request_s
        link.poll(0.1)


def is_arming_refusal(exc: CommandRefused) -> bool:
    """A refusal whose reason is a pre-arm / arming check (worth retrying), not a malformed command."""
    return any(p in str(exc) for p in ARM_REFUSAL_PREFIXES)


def arm_with_retries(link: VehicleLink, arm: Callable[[], None], opts: ReadinessOptions,
                     between: Callable[[float], object] | None = None,
                     print_fn: Callable[[str], None] = print) -> int:
    """Call ``arm`` until it succeeds; after an arming-check refusal wait arm_retry_s (``between``
    keeps setpoints streaming meanwhile, else the link is polled) and try again until arm_deadline_s.
    Returns the number of refusals; re-raises the last refusal, with its reason, at the deadline."""
    deadline = time.monotonic() + opts.arm_deadline_s
    refusals = 0
    while True:
        try:
            arm()
            return refusals
        except CommandRefused as exc:
            if not is_arming_refusal(exc) or time.monotonic() + opts.arm_retry_s > deadline:
                raise
            refusals += 1
            print_fn(f"arming refused ({exc}); retrying in {opts.arm_retry_s:g} s "
                     f"(until {max(0.0, deadline - time.monotonic()):.0f} s from now)")
            if between is not None:
                between(opts.arm_retry_s)
            else:
                end = time.monotonic() + opts.arm_retry_s
                while time.monotonic() < end:
                    link.poll(0.05)
