"""One MAVLink link to one vehicle: a protocol.mavlink_io.Endpoint bound to the vehicle, heartbeats both ways.

Connection strings are mavutil's (``udpin:0.0.0.0:14550``, ``udpout:HOST:PORT``, ``tcp:HOST:PORT``,
serial devices). Every wait is bounded: no heartbeat within the timeout raises
:class:`HeartbeatTimeout`; once connected, more than ``loss_timeout_s`` without the target's
heartbeat raises :class:`LinkLost` from any receive. Commands and setpoints (commands.Commands),
parameters and requests (requests.Requests) are mixed in. ``--tlog`` records both directions
(protocol.mavlink_io.TlogWriter, mavutil's format).
"""
from __future__ import annotations

import sys
import time
from collections import deque
from typing import Any, Callable

from protocol import mavlink_profile as prof
from protocol.mavlink_io import Endpoint, PeerRule, TlogWriter, mavlink
from protocol.signing import SigningGuard, SigningKeyError, load_signing_key

from .commands import Commands
from .errors import CommandRefused, HeartbeatTimeout, LinkError, LinkLost, TelemetryError
from .options import LinkOptions
from .requests import Requests
from .state import StateAssembler
from .statuslog import StatusLog

GCS_HEARTBEAT_PERIOD_S = 1.0
HEARTBEAT_NOTE_S = 10.0  # while waiting for the first heartbeat, say so this often
STATUSTEXT_KEEP = 256     # STATUSTEXTs kept (a long run must not grow without bound)
ACK_KEEP = 64             # COMMAND_ACKs kept between two commands (REQUEST_MESSAGE answers add up)

__all__ = ["ACK_KEEP", "CommandRefused", "HeartbeatTimeout", "LinkError", "LinkLost", "LinkOptions", "STATUSTEXT_KEEP",
           "StatusLog", "TelemetryError", "VehicleLink", "mavlink"]


def _text(value: Any) -> str:
    if isinstance(value, (bytes, bytearray)):
        value = value.decode("utf-8", "replace")
    return str(value).rstrip("\x00")


class VehicleLink(Commands, Requests):
    """The GCS end of one link: heartbeats both ways, commands, parameters, streams, setpoints."""

    def __init__(self, options: LinkOptions, on_statustext: Callable[[str], None] | None = None,
                 on_warning: Callable[[str], None] | None = None) -> None:
        self.options = options
        self.on_warning = on_warning
        try:
            signing = None if options.signing_key_path is None else \
                SigningGuard(load_signing_key(options.signing_key_path), True, self.note)
        except SigningKeyError as exc:
            raise LinkError(str(exc)) from None
        self.tlog = TlogWriter(options.tlog_path) if options.tlog_path else None
        rule = PeerRule("vehicle", options.loss_timeout_s, self._is_target_heartbeat)
        try:
            # the binding (udpin: the first target heartbeat's address; udpout: its destination; docs/links.md)
            # is made after signing is installed: an unsigned heartbeat cannot bind the link
            self.io = Endpoint(options.connect, options.source_system, mavlink.MAV_COMP_ID_MISSIONPLANNER, rule,
                               self.note, tlog=self.tlog, signing=signing)
        except (OSError, ValueError) as exc:
            if self.tlog is not None:
                self.tlog.close()
            raise LinkError(f"cannot open {options.connect!r}: {exc}") from None
        self.mav = self.io.mav
        self.signing = signing
        self.binding = self.io.binding
        self._pending: deque[Any] = deque()
        self.on_statustext = on_statustext
        self.state = StateAssembler()
        self.target_system = options.target_system
        self.target_component = prof.AUTOPILOT_COMPONENT_ID
        self.heartbeat: Any = None
        self.last_heartbeat_mono: float | None = None
        self.statustexts = StatusLog(STATUSTEXT_KEEP)
        self.acks: deque[Any] = deque(maxlen=ACK_KEEP)
        self.params: dict[str, float] = {}
        self.message_intervals: dict[int, int] = {}
        self._next_gcs_hb = 0.0
        self.watchdog = True
        self._busy_until = 0.0      # a command is waiting for its ACK until then (check_alive)
        self._busy_ended = 0.0
        self.listeners: list[Callable[[Any], None]] = []   # called with every message from the target

    def warn(self, text: str) -> None:
        """A ground-station warning (on_warning, or ``[gcs] warning: ...`` on stderr)."""
        if self.on_warning is not None:
            self.on_warning(text)
        else:
            print(f"[gcs] warning: {text}", file=sys.stderr, flush=True)

    def note(self, text: str) -> None:
        """A ground-station log line about the link (``[gcs] ...`` on stderr)."""
        print(f"[gcs] {text}", file=sys.stderr, flush=True)

    # ----- lifecycle -----
    def close(self) -> None:
        for summary in (self.io.summary(), self.signing.summary() if self.signing is not None else None):
            if summary is not None:
                self.note(summary)
        self.io.close()
        if self.tlog is not None:
            self.tlog.close()
            self.tlog = None

    def __enter__(self) -> "VehicleLink":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def autopilot(self) -> int:
        """MAV_AUTOPILOT_* of the target's heartbeat."""
        if self.heartbeat is None:
            raise LinkError("not connected")
        return int(self.heartbeat.autopilot)

    @property
    def armed(self) -> bool:
        return self.heartbeat is not None and bool(self.heartbeat.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def custom_mode(self) -> int:
        return -1 if self.heartbeat is None else int(self.heartbeat.custom_mode)

    # ----- receiving -----
    def send_gcs_heartbeat(self, force: bool = False) -> None:
        now = time.monotonic()
        if force or now >= self._next_gcs_hb:
            self._next_gcs_hb = now + GCS_HEARTBEAT_PERIOD_S
            self.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                    mavlink.MAV_STATE_ACTIVE)   # udpin before the vehicle spoke: sent nowhere

    def _is_target_heartbeat(self, msg: Any) -> bool:
        if msg.get_type() != "HEARTBEAT" or msg.get_srcComponent() != self.target_component:
            return False
        if not self.io.is_vehicle_heartbeat(msg):
            return False
        return self.target_system is None or msg.get_srcSystem() == self.target_system

    def _dispatch(self, msg: Any) -> None:
        kind = msg.get_type()
        src = msg.get_srcSystem()
        if kind == "HEARTBEAT":
            if self._is_target_heartbeat(msg):
                if self.target_system is None:
                    self.target_system = src
                self.heartbeat = msg
                self.last_heartbeat_mono = time.monotonic()
            return
        if src != self.target_system or msg.get_srcComponent() != self.target_component:
            return          # another system or component (on the bound address) moves nothing
        for listener in self.listeners:
            listener(msg)
        if self.state.feed(msg):
            return
        if kind == "STATUSTEXT":
            text = _text(msg.text)
            self.statustexts.append((time.monotonic(), text))
            if self.on_statustext is not None:
                self.on_statustext(text)
        elif kind == "COMMAND_ACK":
            if msg.target_system in (0, self.options.source_system):     # MAVLink 1 ACKs carry 0
                self.acks.append(msg)
        elif kind == "PARAM_VALUE":
            self.params[_text(msg.param_id)] = float(msg.param_value)

    def read_later(self, msg_ids: frozenset[int]) -> bool:
        """Messages that only a listener reads, once in a while (a report's, per iteration): kept undecoded on
        arrival and dispatched by :meth:`flush_deferred` (protocol.mavlink_io.Endpoint.defer; on a signed link
        their signatures are checked then, against their stream's timestamp as they came); returns whether it is on."""
        return self.io.defer(msg_ids)

    def flush_deferred(self) -> None:
        """Decode and dispatch what read_later kept, in the order it came."""
        for msg in self.io.take_deferred():
            self._dispatch(msg)

    def check_alive(self) -> None:
        """Raise LinkLost if the target's heartbeat is older than the loss timeout.

        While a command waits for its COMMAND_ACK (its bounded timeout and retries), a vehicle that
        is busy with it (a reset, arming, a calibration) is not declared lost: the command's own
        deadline decides, then the heartbeat rule applies again."""
        now = time.monotonic()
        if not self.watchdog or self.last_heartbeat_mono is None or now < self._busy_until:
            return
        age = now - max(self.last_heartbeat_mono, self._busy_ended)
        if age > self.options.loss_timeout_s:
            raise LinkLost(f"heartbeat lost: none from system {self.target_system} for {age:.1f} s "
                           f"(limit {self.options.loss_timeout_s:g} s)")

    def poll(self, timeout_s: float) -> Any:
        """Receive and dispatch at most one message, waiting up to timeout_s; returns it or None."""
        self.send_gcs_heartbeat()
        if not self._pending:
            try:
                self._pending.extend(self.io.receive(max(0.0, timeout_s), max_reads=1))
            except ConnectionRefusedError:
                pass                    # ICMP from a peer that went away: the watchdog decides
            except OSError as exc:
                raise LinkError(f"link {self.options.connect}: {exc}") from None
        msg = self._pending.popleft() if self._pending else None
        if msg is not None:
            self._dispatch(msg)
        self.check_alive()
        return msg

    def pump(self, timeout_s: float) -> bool:
        """Dispatch what is queued, or else what one read brings (waiting up to timeout_s): all of a
        datagram's messages in one call, in order (the lockstep loop's receive); True if any came."""
        self.send_gcs_heartbeat()
        msgs = self._pending
        if not msgs:
            try:
                msgs.extend(self.io.receive(max(0.0, timeout_s), max_reads=1))
            except ConnectionRefusedError:
                pass                    # ICMP from a peer that went away: the watchdog decides
            except OSError as exc:
                raise LinkError(f"link {self.options.connect}: {exc}") from None
        came = bool(msgs)
        while msgs:
            self._dispatch(msgs.popleft())
        self.check_alive()
        return came

    def wait_for(self, predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
        """Poll until predicate() holds; LinkError naming ``what`` after timeout_s."""
        deadline = time.monotonic() + timeout_s
        while not predicate():
            left = deadline - time.monotonic()
            if left <= 0:
                raise LinkError(f"timed out after {timeout_s:g} s waiting for {what}")
            self.poll(min(left, 0.1))

    def drain(self, max_messages: int = 10000) -> None:
        """Dispatch whatever is queued, without waiting."""
        for _ in range(max_messages):
            if self.poll(0.0) is None:
                return

    def connect(self) -> Any:
        """Wait for the target's heartbeat; HeartbeatTimeout after heartbeat_timeout_s."""
        timeout = self.options.heartbeat_timeout_s
        start = time.monotonic()
        deadline, next_note = start + timeout, start + HEARTBEAT_NOTE_S
        who = "any autopilot" if self.target_system is None else f"system {self.target_system}"
        while self.heartbeat is None:
            now = time.monotonic()
            if now >= deadline:
                raise HeartbeatTimeout(f"no HEARTBEAT from {who} on {self.options.connect} within {timeout:g} s "
                                       "(is the vehicle running and sending to this address?)")
            if now >= next_note:     # as MAVProxy's "Waiting for heartbeat", so a user knows it is not hung
                print(f"[link] waiting for a HEARTBEAT from {who} on {self.options.connect} "
                      f"({now - start:.0f} of {timeout:g} s)", file=sys.stderr, flush=True)
                next_note += HEARTBEAT_NOTE_S
            self.poll(min(deadline - now, 0.2))
        self.send_gcs_heartbeat(force=True)
        return self.heartbeat
