"""What the ground station sends: COMMAND_LONG with its ACK and reason, message requests, setpoints."""
from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

from protocol import mavlink_profile as prof
from protocol.frames import euler_to_quaternion
from protocol.mavlink_io import mavlink

from .errors import CommandRefused

if TYPE_CHECKING:
    from collections import deque

    from .options import LinkOptions
    from .statuslog import StatusLog

REASON_WAIT_S = 0.3       # how long after a refusing ACK to wait for the STATUSTEXT reason


class Commands:
    """Mixed into VehicleLink: needs its options, packer, target ids, ACKs, STATUSTEXTs and poll."""

    options: "LinkOptions"
    mav: Any
    target_system: int | None
    target_component: int
    acks: "deque[Any]"
    statustexts: "StatusLog"
    message_intervals: dict[int, int]
    _busy_until: float
    _busy_ended: float

    def poll(self, timeout_s: float) -> Any: ...

    def _recent_reason(self, since: float) -> str | None:
        texts = [t for when, t in self.statustexts if when >= since]
        return texts[-1] if texts else None

    def command(self, what: str, cmd: int, *params: float, check: bool = True, timeout_s: float | None = None) -> Any:
        """COMMAND_LONG with retries, each waiting ``timeout_s`` (default: the link's command timeout)
        for the ACK; returns the ACK. Refusal -> CommandRefused with the reason. While it waits,
        missing heartbeats do not count as a lost link (VehicleLink.check_alive)."""
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        opts = self.options
        wait_s = opts.command_timeout_s if timeout_s is None else timeout_s
        self._busy_until = time.monotonic() + wait_s * opts.command_retries
        try:
            return self._command(what, cmd, p, check, wait_s)
        finally:
            self._busy_until = 0.0
            self._busy_ended = time.monotonic()

    def _command(self, what: str, cmd: int, p: list[float], check: bool, wait_s: float) -> Any:
        """Send up to command_retries times: again after no ACK, and after a refusal whose STATUSTEXT
        reason did not arrive within REASON_WAIT_S (a lost datagram on a busy or lossy link: a refused
        command changed nothing, so asking again is safe and brings the reason with its answer); not after
        MAV_RESULT_UNSUPPORTED, which no text explains."""
        opts = self.options
        first_sent = time.monotonic()
        refused: str | None = None
        for attempt in range(opts.command_retries):
            sent = time.monotonic()
            self.acks.clear()
            self.mav.command_long_send(self.target_system or 0, self.target_component, cmd, attempt, *p)
            deadline = sent + wait_s
            ack = None
            while ack is None and time.monotonic() < deadline:
                self.poll(min(0.05, max(0.0, deadline - time.monotonic())))
                ack = next((a for a in self.acks if a.command == cmd), None)
            if ack is None:
                continue
            if ack.result in (mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_IN_PROGRESS) or not check:
                return ack
            end = time.monotonic() + REASON_WAIT_S
            while self._recent_reason(sent) is None and time.monotonic() < end:
                self.poll(0.05)
            refused = mavlink.enums["MAV_RESULT"][ack.result].name if ack.result in mavlink.enums["MAV_RESULT"] \
                else str(ack.result)
            if self._recent_reason(sent) is not None or ack.result == mavlink.MAV_RESULT_UNSUPPORTED:
                break                       # the reason came, or none will: the command is not known there
        if refused is None:
            raise CommandRefused(what, f"no COMMAND_ACK after {opts.command_retries} tries")
        reason = self._recent_reason(first_sent)
        raise CommandRefused(what, f"{reason} ({refused})" if reason else refused)

    def set_message_interval(self, msg_id: int, rate_hz: float) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL: rate_hz > 0 sets, 0 disables."""
        interval = -1 if rate_hz <= 0 else int(round(1e6 / rate_hz))
        self.command(f"SET_MESSAGE_INTERVAL({msg_id})", mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval)
        self.message_intervals[msg_id] = interval

    def request_message(self, msg_id: int) -> None:
        """MAV_CMD_REQUEST_MESSAGE without waiting for the ACK (the message itself answers)."""
        self.mav.command_long_send(self.target_system or 0, self.target_component,
                                   mavlink.MAV_CMD_REQUEST_MESSAGE, 0, msg_id, 0, 0, 0, 0, 0, 0)

    # ----- setpoints -----
    def send_attitude_target(self, roll_rad: float, pitch_rad: float, yaw_rad: float,
                             rates_frd_rad_s: tuple[float, float, float] | None, thrust_norm: float,
                             time_boot_ms: int = 0) -> None:
        """SET_ATTITUDE_TARGET: q (NED -> FRD, protocol.frames), FRD body rates (all three or none), thrust 0..1;
        ``time_boot_ms`` is 0 but in lockstep (protocol.mavlink_profile.lockstep_stamp_steps)."""
        q = euler_to_quaternion(roll_rad, pitch_rad, yaw_rad)
        mask = 0 if rates_frd_rad_s is not None else prof.TYPEMASK_BODY_RATES_IGNORE
        p, qr, r = rates_frd_rad_s if rates_frd_rad_s is not None else (0.0, 0.0, 0.0)
        thrust = min(max(float(thrust_norm), 0.0), 1.0)
        self.mav.set_attitude_target_send(int(time_boot_ms), self.target_system or 0, self.target_component, mask,
                                          list(q), float(p), float(qr), float(r), thrust)
