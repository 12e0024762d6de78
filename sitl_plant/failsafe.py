"""The setpoint-loss failsafe: when a vehicle whose setpoints stopped levels and holds, then lands (simulation time).

In a setpoint mode, armed: no valid SET_ATTITUDE_TARGET for ``hold_s`` (PLT_FS_HOLD_S, default
0.5 s) -> level and hold altitude; for ``land_s`` (PLT_FS_LAND_S, default 5 s, counted from the
last setpoint, like a GCS failsafe) -> switch to LAND, which lands and disarms. A setpoint that
arrives in the hold stage clears it. Each transition is announced (the server sends STATUSTEXT).
"""
from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

STAGE_NONE = 0
STAGE_HOLD = 1
STAGE_LAND = 2


@dataclass(frozen=True)
class FailsafeEvent:
    """A stage change and its announcement."""

    stage: int
    text: str

    @property
    def severity(self) -> int:
        """MAV_SEVERITY of the announcement: a failsafe warns, clearing it informs."""
        return mavlink.MAV_SEVERITY_WARNING if self.stage else mavlink.MAV_SEVERITY_INFO


class SetpointFailsafe:
    """Tracks setpoint age and decides the failsafe stage."""

    def __init__(self) -> None:
        self.stage = STAGE_NONE
        self.last_setpoint_us = 0

    def restart(self, t_us: int) -> None:
        """Mode entered, armed or reset at t_us: setpoint age counts from now."""
        self.stage = STAGE_NONE
        self.last_setpoint_us = t_us

    def setpoint_received(self, t_us: int) -> FailsafeEvent | None:
        """A valid setpoint arrived; clears the hold stage."""
        self.last_setpoint_us = t_us
        if self.stage == STAGE_HOLD:
            self.stage = STAGE_NONE
            return FailsafeEvent(STAGE_NONE, "Failsafe cleared: setpoints resumed")
        return None

    def update(self, t_us: int, active: bool, hold_s: float, land_s: float) -> FailsafeEvent | None:
        """Call once per control period; ``active`` = armed and in a setpoint mode."""
        if not active:
            if self.stage == STAGE_HOLD:
                self.stage = STAGE_NONE
            return None
        age_s = (t_us - self.last_setpoint_us) * 1e-6
        if self.stage < STAGE_LAND and age_s >= land_s:
            self.stage = STAGE_LAND
            return FailsafeEvent(STAGE_LAND, f"Failsafe: no setpoint {land_s:.1f} s, landing")
        if self.stage == STAGE_NONE and age_s >= hold_s:
            self.stage = STAGE_HOLD
            return FailsafeEvent(STAGE_HOLD, f"Failsafe: no setpoint {hold_s:.2f} s, level and hold")
        return None
