"""Modes and arming: the flight mode, armed and motors, the setpoint stream the mode rules look at,
and why a mode switch, arming or disarming is refused (PX4's OFFBOARD rule: sitl_plant/offboard.py)."""
from __future__ import annotations

from protocol import mavlink_profile as prof
from sitl_plant.offboard import ModeRefusal, SetpointSignal, offboard_refusal, offboard_signal_present
from sitl_plant.params_table import ParamTable
from sitl_plant.personality import Personality

STREAM_GAP_S = 0.5        # a setpoint stream with a gap longer than this restarts (PX4: >= 2 Hz)
EMPTY_BATTERY_PCT = 5     # arming is refused at or below this charge


class ModesAndArming:
    """The autopilot's mode and arming state; the vehicle applies what follows from a change."""

    def __init__(self, pers: Personality, params: ParamTable) -> None:
        self.pers, self.params = pers, params
        self.mode = pers.mode_by_name(pers.initial_mode)
        self.armed = False
        self.motors_on = False
        self.stream_start_us: int | None = None
        self.last_setpoint_us: int | None = None

    # ----- the setpoint stream -----
    def setpoint_received(self, t_us: int) -> None:
        """A valid setpoint at t_us: the stream goes on, or starts again after a gap."""
        if self.last_setpoint_us is None or (t_us - self.last_setpoint_us) * 1e-6 > STREAM_GAP_S:
            self.stream_start_us = t_us
        self.last_setpoint_us = t_us

    def forget_setpoints(self) -> None:
        """An iteration reset: no stream, no last setpoint."""
        self.last_setpoint_us = None
        self.stream_start_us = None

    def setpoint_stream_s(self, t_us: int) -> float:
        """How long valid setpoints have streamed without a gap > STREAM_GAP_S (0 if not streaming)."""
        if self.last_setpoint_us is None or self.stream_start_us is None:
            return 0.0
        if (t_us - self.last_setpoint_us) * 1e-6 > STREAM_GAP_S:
            return 0.0
        return (self.last_setpoint_us - self.stream_start_us) * 1e-6

    def setpoint_signal(self, t_us: int) -> SetpointSignal:
        """The stream as the OFFBOARD rule sees it."""
        return SetpointSignal(t_us, self.last_setpoint_us, self.setpoint_stream_s(t_us))

    def _stream_rule_applies(self, mode: prof.ModeSpec) -> bool:
        return mode.behaviour == prof.MODE_CLASS_SETPOINT and self.pers.requires_setpoint_stream_for_setpoint_mode

    # ----- what is refused -----
    def mode_refusal(self, mode: prof.ModeSpec, t_us: int) -> ModeRefusal | None:
        """Why switching to ``mode`` now is refused, or None."""
        if self._stream_rule_applies(mode):
            return offboard_refusal(mode.name, self.armed, self.setpoint_signal(t_us), self.params)
        return None

    def arm_refusal(self, t_us: int, battery_pct: int) -> str | None:
        """Why arming (not forced) is refused now, or None."""
        if self.mode.behaviour == prof.MODE_CLASS_LAND:
            return f"Arming denied: {self.mode.name} mode"
        signal = self.setpoint_signal(t_us)
        if self._stream_rule_applies(self.mode) and not offboard_signal_present(signal, self.params):
            return "Arming denied: no offboard setpoint stream"
        if battery_pct <= EMPTY_BATTERY_PCT:
            return "Arming denied: battery empty"
        return None

    @staticmethod
    def disarm_refusal(force: bool, on_ground: bool) -> str | None:
        """Why disarming is refused, or None: in the air only when forced."""
        return None if force or on_ground else "Disarming denied: not landed"

    # ----- state -----
    def set_armed(self, armed: bool) -> None:
        """Arm (motors spin) or disarm (motors stop)."""
        self.armed = self.motors_on = armed

    def in_setpoint_mode(self) -> bool:
        """The mode tracks SET_ATTITUDE_TARGET (OFFBOARD, GUIDED_NOGPS)."""
        return self.mode.behaviour == prof.MODE_CLASS_SETPOINT
