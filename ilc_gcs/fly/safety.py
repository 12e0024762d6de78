"""Safety rules a real vehicle needs, checked on every state the ground station receives in flight.

An iteration (and a fly-back) is aborted, before the ground comes, when:

- the tilt (max of |roll|, |pitch|) exceeds ``max_tilt_deg`` (default 45 deg): loss of control;
- the height above ground falls below ``min_height_m`` (default 0.7 m), once the vehicle has been
  above it by ``floor_arm_margin_m`` (take-off from the ground is not a violation);
- the position error exceeds the bound, and the bound is min(``max_position_error_m``, height
  above ground): at 2 m above ground a 5 m bound would let the vehicle reach the ground first;
- the vehicle reports itself landed (EXTENDED_SYS_STATE), disarmed, in a failsafe or crashed
  (heartbeat system_status CRITICAL / EMERGENCY, or a "Crash" STATUSTEXT), or in a mode that the
  ground station did not ask for (a pilot or a failsafe took over).

Ground is the down position of the disarmed vehicle before arming, or the local origin (home) if
it is armed already (``set_ground``). A :class:`SafetyAbort` says whether the
ground station should still hover and land (tilt, floor, bound: yes) or keep its hands off (mode
taken over, landed, disarmed: no setpoints, no mode switch).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
from numpy.typing import NDArray

from protocol.types import VehicleState

from ..link import VehicleLink
from ..link.connection import mavlink
from ..link.listening import subscribe

FAILSAFE_STATES = (mavlink.MAV_STATE_CRITICAL, mavlink.MAV_STATE_EMERGENCY)
CRASH_WORDS = ("crash", "flip", "potential thrust loss")


@dataclass(frozen=True)
class SafetyLimits:
    """The abort rules' limits (``[safety]`` in the config)."""

    max_position_error_m: float = 5.0
    max_tilt_deg: float = 45.0
    min_height_m: float = 0.7
    floor_arm_margin_m: float = 0.3

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_position_error_m) and self.max_position_error_m > 0):
            raise ValueError(f"max_position_error_m must be > 0, got {self.max_position_error_m}")
        if not 0 < self.max_tilt_deg < 180:
            raise ValueError(f"max_tilt_deg must be in (0, 180), got {self.max_tilt_deg}")
        if not (math.isfinite(self.min_height_m) and self.min_height_m >= 0):
            raise ValueError(f"min_height_m must be >= 0, got {self.min_height_m}")


class SafetyAbort(RuntimeError):
    """A safety rule fired; ``hands_off``: someone else has the vehicle (do not hover, land or switch modes)."""

    def __init__(self, reason: str, hands_off: bool = False) -> None:
        super().__init__(reason)
        self.hands_off = hands_off


class SafetyMonitor:
    """Judges each state against the limits, and the vehicle's own reports (listened to on the link)."""

    def __init__(self, link: VehicleLink, limits: SafetyLimits, setpoint_modes: frozenset[int] | None = None) -> None:
        self.link, self.limits = link, limits
        self.setpoint_modes = setpoint_modes
        self.ground_down_m: float | None = None
        self.airborne = False
        self.landed_state: int | None = None
        self.crash_text: str | None = None
        self.enabled = False
        self.seen_armed = False          # heartbeats lag (1 Hz): judge disarm / mode only after seeing ours
        self.seen_mode = False
        self.status_since_mono = -math.inf   # heartbeats received before this are not judged (begin_iteration)
        self.close = subscribe(link, self._on_message)      # stops listening

    def _on_message(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "EXTENDED_SYS_STATE":
            self.landed_state = int(msg.landed_state)
        elif kind == "STATUSTEXT" and self.enabled:
            text = str(msg.text).rstrip("\x00")
            if any(w in text.lower() for w in CRASH_WORDS) and int(msg.severity) <= mavlink.MAV_SEVERITY_CRITICAL:
                self.crash_text = text

    def begin_iteration(self) -> None:
        """An iteration begins (after its reset or settle): the vehicle's heartbeat status is judged on heartbeats
        received from now on. One from before (1 Hz: up to a second old) tells of a state that ended there: our
        plant's setpoint failsafe, which its reset clears, aborted iteration 1 at t = 0 on a loaded machine
        (session 12); a failsafe that goes on is in the next heartbeat."""
        self.status_since_mono = time.monotonic()

    def set_ground(self, down_m: float) -> None:
        """The ground's down position (at arming)."""
        self.ground_down_m = float(down_m)

    def height_m(self, state: VehicleState) -> float:
        return self.height_at_down_m(state.down_m)

    def height_at_down_m(self, down_m: float) -> float:
        """Height above the ground (m) of a down position (NED); inf before the ground is known."""
        return math.inf if self.ground_down_m is None else self.ground_down_m - down_m

    def bound_m(self, state: VehicleState) -> float:
        """The position-error bound: never more than the height above ground."""
        return self.bound_at_down_m(state.down_m)

    def bound_at_down_m(self, down_m: float) -> float:
        """The bound at a down position (NED, m): min(max_position_error_m, height above ground there)."""
        return min(self.limits.max_position_error_m, max(self.height_at_down_m(down_m), 0.0))

    def check(self, state: VehicleState) -> None:
        """Raise SafetyAbort if a rule fires on ``state`` or on what the vehicle reported."""
        if not self.enabled:
            return
        lim = self.limits
        tilt = math.degrees(max(abs(state.roll_rad), abs(state.pitch_rad)))
        if tilt > lim.max_tilt_deg:
            raise SafetyAbort(f"tilt {tilt:.1f} deg beyond the limit {lim.max_tilt_deg:g} deg (loss of control)")
        h = self.height_m(state)
        if not self.airborne and h >= lim.min_height_m + lim.floor_arm_margin_m:
            self.airborne = True
        if self.airborne and h < lim.min_height_m:
            raise SafetyAbort(f"height above ground {h:.2f} m below the floor {lim.min_height_m:g} m")
        self.check_reports()

    def check_reports(self) -> None:
        """The vehicle's own word: crash, failsafe, disarmed, landed, a mode that was not ours."""
        if not self.enabled:
            return
        link = self.link
        if self.crash_text is not None:
            raise SafetyAbort(f"the vehicle reports {self.crash_text!r}", hands_off=True)
        hb, heard = link.heartbeat, link.last_heartbeat_mono
        if hb is not None and heard is not None and heard >= self.status_since_mono \
                and int(hb.system_status) in FAILSAFE_STATES:
            name = mavlink.enums["MAV_STATE"][int(hb.system_status)].name
            raise SafetyAbort(f"the vehicle reports a failsafe (heartbeat system_status {name})", hands_off=True)
        self.seen_armed = self.seen_armed or link.armed
        if self.seen_armed and not link.armed:
            raise SafetyAbort("the vehicle disarmed in flight", hands_off=True)
        if self.airborne and self.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND:
            raise SafetyAbort("the vehicle reports itself landed (EXTENDED_SYS_STATE)", hands_off=True)
        if self.setpoint_modes is None:
            return
        in_mode = link.custom_mode in self.setpoint_modes
        self.seen_mode = self.seen_mode or in_mode
        if self.seen_mode and not in_mode:
            raise SafetyAbort(f"the vehicle left the setpoint mode (custom_mode {link.custom_mode}): "
                              "a mode change that the ground station did not ask for", hands_off=True)

    def check_error(self, state: VehicleState, desired_ned_m: Sequence[float] | NDArray[np.float64],
                    t_s: float) -> None:
        """The position-error bound at mission time t_s (max over N, E, D; a NaN fails it). Scalar: every
        sample of an iteration is judged before its setpoint goes out."""
        if not self.enabled:
            return
        errs = (abs(float(desired_ned_m[0]) - state.north_m), abs(float(desired_ned_m[1]) - state.east_m),
                abs(float(desired_ned_m[2]) - state.down_m))
        bound = self.bound_m(state)
        if not (errs[0] <= bound and errs[1] <= bound and errs[2] <= bound):
            err = math.nan if any(math.isnan(e) for e in errs) else max(errs)
            raise SafetyAbort(f"position error {err:.2f} m beyond the bound {bound:.2f} m at t = {t_s:.2f} s "
                              f"(min of {self.limits.max_position_error_m:g} m and the height above ground)")
