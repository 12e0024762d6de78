"""Telemetry stream scheduling per link, in simulation time.

MAV_CMD_SET_MESSAGE_INTERVAL (511) semantics: interval_us > 0 sets it, -1 disables, 0 restores
the default. Legacy REQUEST_DATA_STREAM (MAVProxy) sets the rate of a whole group, grouped as
ArduPilot groups them. Due messages are checked after every control period, so the highest
effective rate is the control rate.
"""
from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from protocol import mavlink_profile as prof

MESSAGE_IDS: dict[str, int] = {name: getattr(mavlink, f"MAVLINK_MSG_ID_{name}") for name in prof.STREAMED_MESSAGES}
NAMES_BY_ID: dict[int, str] = {v: k for k, v in MESSAGE_IDS.items()}

DATA_STREAM_GROUPS: dict[int, tuple[str, ...]] = {
    mavlink.MAV_DATA_STREAM_RAW_SENSORS: (),
    mavlink.MAV_DATA_STREAM_EXTENDED_STATUS: ("SYS_STATUS", "EXTENDED_SYS_STATE"),
    mavlink.MAV_DATA_STREAM_RC_CHANNELS: ("SERVO_OUTPUT_RAW", "ACTUATOR_OUTPUT_STATUS"),
    mavlink.MAV_DATA_STREAM_RAW_CONTROLLER: ("ATTITUDE_TARGET",),
    mavlink.MAV_DATA_STREAM_POSITION: ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED"),
    mavlink.MAV_DATA_STREAM_EXTRA1: ("ATTITUDE", "ATTITUDE_QUATERNION"),
    mavlink.MAV_DATA_STREAM_EXTRA2: (),
    mavlink.MAV_DATA_STREAM_EXTRA3: ("SYSTEM_TIME", "BATTERY_STATUS"),
}


def hz_to_interval_us(rate_hz: float) -> int:
    """Rate in Hz -> interval in us (0 Hz -> 0 = off)."""
    return 0 if rate_hz <= 0 else max(1, int(round(1e6 / rate_hz)))


@dataclass
class _Stream:
    default_us: int
    interval_us: int
    overridden: bool = False
    next_due_us: int = 0


class StreamSchedule:
    """Per-link message intervals and due times."""

    def __init__(self, default_rates_hz: dict[str, float]) -> None:
        self._streams = {name: _Stream(hz_to_interval_us(default_rates_hz.get(name, 0.0)),
                                       hz_to_interval_us(default_rates_hz.get(name, 0.0)))
                         for name in prof.STREAMED_MESSAGES}
        self._active: list[tuple[str, _Stream]] = []
        self._refresh()

    def _refresh(self) -> None:
        """The streams that are on, in the order they are sent (due() looks at these only, once per step)."""
        self._active = [(name, s) for name, s in self._streams.items() if s.interval_us > 0]

    def interval_us(self, name: str) -> int:
        """Current interval (0 = off)."""
        return self._streams[name].interval_us

    def set_default_rate(self, name: str, rate_hz: float) -> None:
        """A stream-rate parameter changed: new default, applied unless this link overrode it."""
        s = self._streams[name]
        s.default_us = hz_to_interval_us(rate_hz)
        if not s.overridden:
            s.interval_us = s.default_us
        self._refresh()

    def set_message_interval(self, msg_id: int, interval_us: float) -> bool:
        """MAV_CMD_SET_MESSAGE_INTERVAL; False if the message is not one we stream."""
        name = NAMES_BY_ID.get(msg_id) if msg_id in NAMES_BY_ID else None
        if name is None:
            return False
        s = self._streams[name]
        if interval_us == 0:
            s.interval_us, s.overridden = s.default_us, False
        elif interval_us < 0:
            s.interval_us, s.overridden = 0, True
        else:
            s.interval_us, s.overridden = max(1, int(interval_us)), True
        s.next_due_us = 0
        self._refresh()
        return True

    def request_data_stream(self, stream_id: int, rate_hz: int, start: bool) -> None:
        """REQUEST_DATA_STREAM: set (or stop) a whole group; MAV_DATA_STREAM_ALL sets every group."""
        if stream_id == mavlink.MAV_DATA_STREAM_ALL:
            names: tuple[str, ...] = prof.STREAMED_MESSAGES
        elif stream_id in DATA_STREAM_GROUPS:
            names = DATA_STREAM_GROUPS[stream_id]
        else:
            return
        for name in names:
            s = self._streams[name]
            s.interval_us = hz_to_interval_us(rate_hz) if start else 0
            s.overridden = True
            s.next_due_us = 0
        self._refresh()

    def due(self, t_us: int) -> list[str]:
        """Messages due at simulation time t_us (and advance their due times)."""
        out = []
        for name, s in self._active:
            if t_us >= s.next_due_us:
                out.append(name)
                s.next_due_us += s.interval_us
                if s.next_due_us <= t_us:
                    s.next_due_us = t_us + s.interval_us
        return out
