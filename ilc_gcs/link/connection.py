"""One MAVLink link to one vehicle, over a pymavlink mavutil connection.

Connection strings are mavutil's (``udpin:0.0.0.0:14550``, ``udpout:HOST:PORT``, ``tcp:HOST:PORT``,
serial devices). Every wait is bounded: no heartbeat within the timeout raises
:class:`HeartbeatTimeout`; once connected, more than ``loss_timeout_s`` (1.5 s) without the
target's heartbeat raises :class:`LinkLost` from any receive. A refused command raises
:class:`CommandRefused` carrying the vehicle's reason (the STATUSTEXT that accompanies the
COMMAND_ACK). ``--tlog`` uses mavutil's logfile (setup_logfile), both directions, in mavutil's own record format.
"""
from __future__ import annotations

import os
import struct
import sys
import time
from collections import deque
from dataclasses import dataclass
from functools import partial
from typing import Any, Callable

os.environ.setdefault("MAVLINK20", "1")   # MAVLink 2 framing; must precede the mavutil import
from pymavlink import mavutil  # noqa: E402

from protocol import mavlink_profile as prof  # noqa: E402
from protocol.frames import euler_to_quaternion  # noqa: E402
from protocol.lockstep import wait_readable  # noqa: E402
from protocol.peer_binding import PeerBinding, PeerWriter, StreamPeer, recv_datagram, resolve_address  # noqa: E402
from protocol.signing import SigningGuard, SigningKeyError, load_signing_key  # noqa: E402

from .errors import CommandRefused, HeartbeatTimeout, LinkError, LinkLost, TelemetryError  # noqa: E402
from .requests import Requests  # noqa: E402
from .state import StateAssembler  # noqa: E402
from .statuslog import StatusLog  # noqa: E402

mavlink = mavutil.mavlink
GCS_HEARTBEAT_PERIOD_S = 1.0
REASON_WAIT_S = 0.3       # how long after a refusing ACK to wait for the STATUSTEXT reason
STATUSTEXT_KEEP = 256     # STATUSTEXTs kept (a long run must not grow without bound)
ACK_KEEP = 64             # COMMAND_ACKs kept between two commands (REQUEST_MESSAGE answers add up)

__all__ = ["ACK_KEEP", "CommandRefused", "HeartbeatTimeout", "LinkError", "LinkLost", "LinkOptions", "STATUSTEXT_KEEP",
           "StatusLog", "TelemetryError", "VehicleLink", "mavlink"]


@dataclass(frozen=True)
class LinkOptions:
    """How to reach the vehicle."""

    connect: str = "udpin:0.0.0.0:14550"
    target_system: int | None = None      # None: the first autopilot heartbeat decides
    source_system: int = 255
    heartbeat_timeout_s: float = 10.0
    loss_timeout_s: float = 5.0           # MAVLink's heartbeat rule: lost after about 5 missed (1 Hz)
    command_timeout_s: float = 1.0
    command_retries: int = 5              # tries per request: 0.2 % fail on a link losing 10 % each way
    tlog_path: str | None = None
    signing_key_path: str | None = None   # sign all we send; act only on frames signed with this key

    def __post_init__(self) -> None:
        if not self.connect:
            raise ValueError("a connection string is needed (e.g. udpin:0.0.0.0:14550)")
        for name in ("heartbeat_timeout_s", "loss_timeout_s", "command_timeout_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"link option {name} must be > 0, got {getattr(self, name)}")
        if self.command_retries < 1:
            raise ValueError(f"link option request_tries must be >= 1, got {self.command_retries}")
        if self.target_system is not None and not 1 <= self.target_system <= 255:
            raise ValueError(f"target system must be 1..255, got {self.target_system}")


def _text(value: Any) -> str:
    if isinstance(value, (bytes, bytearray)):
        value = value.decode("utf-8", "replace")
    return str(value).rstrip("\x00")


class VehicleLink(Requests):
    """The GCS end of one link: heartbeats both ways, commands, parameters, streams, setpoints."""

    def __init__(self, options: LinkOptions, on_statustext: Callable[[str], None] | None = None,
                 on_warning: Callable[[str], None] | None = None) -> None:
        self.options = options
        self.on_warning = on_warning
        try:
            self.conn = mavutil.mavlink_connection(options.connect, source_system=options.source_system,
                                                   source_component=mavlink.MAV_COMP_ID_MISSIONPLANNER)
        except (OSError, ValueError) as exc:
            raise LinkError(f"cannot open {options.connect!r}: {exc}") from None
        self._udp = isinstance(self.conn, mavutil.mavudp)
        self.conn.mav.robust_parsing = True     # a rejected frame is BAD_DATA, the rest of its datagram is kept
        try:
            self.signing = None if options.signing_key_path is None else \
                SigningGuard(load_signing_key(options.signing_key_path), True, self.note)
        except SigningKeyError as exc:
            self.conn.close()
            raise LinkError(str(exc)) from None
        if self.signing is not None:
            self.signing.install(self.conn, 0)  # before binding: an unsigned heartbeat cannot bind the link
        self._pending: list[Any] = []
        self.binding: PeerBinding[Any] | None = self._bind_datagrams() if self._udp else None
        self._tcpin: StreamPeer | None = None
        if isinstance(self.conn, mavutil.mavtcpin):
            self.binding = PeerBinding(options.connect, "vehicle", options.loss_timeout_s, self._is_target_heartbeat,
                                       self.note)
            self._tcpin = StreamPeer(self.binding)
        if options.tlog_path:
            # mavfile.recv_msg writes this logfile, mavudp's does not: UDP receive logs in _recv_udp
            self.conn.setup_logfile(options.tlog_path, mode="wb")
            self.conn.mav.set_send_callback(self._log)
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

    def _bind_datagrams(self) -> PeerBinding[Any]:
        """udpin/udpbcast: bound to the first target heartbeat's address; udpout: to its destination
        (protocol.peer_binding, docs/links.md). What this link sends goes to the bound vehicle only."""
        conn = self.conn
        configured = None
        if not conn.udp_server and not conn.broadcast:
            try:
                configured = resolve_address(*conn.destination_addr)
            except OSError as exc:
                raise LinkError(f"cannot resolve {self.options.connect!r}: {exc}") from None
        binding: PeerBinding[Any] = PeerBinding(self.options.connect, "vehicle", self.options.loss_timeout_s,
                                                self._is_target_heartbeat, self.note, configured)
        conn.mav.file = PeerWriter(conn.port, binding, None if conn.udp_server else conn.write)
        return binding

    def _log(self, msg: Any) -> None:
        """One tlog record, exactly as mavfile.recv_msg writes it (Unix time in us, then the packet)."""
        if self.conn.logfile is not None and msg.get_type() != "BAD_DATA":
            self.conn.logfile.write(struct.pack(">Q", int(time.time() * 1.0e6) & ~3) + msg.get_msgbuf())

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
        for summary in (self.binding.summary() if self.binding is not None else None,
                        self.signing.summary() if self.signing is not None else None):
            if summary is not None:
                self.note(summary)
        if self.conn.logfile is not None:
            self.conn.logfile.close()
            self.conn.logfile = None
        self.conn.close()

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
            try:
                self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                             mavlink.MAV_STATE_ACTIVE)
            except OSError:
                pass        # udpin before the vehicle has spoken: nowhere to send yet

    def _is_target_heartbeat(self, msg: Any) -> bool:
        if msg.get_type() != "HEARTBEAT" or msg.get_srcComponent() != self.target_component:
            return False
        if not self.conn.probably_vehicle_heartbeat(msg):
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

    def _recv_udp(self, timeout_s: float) -> Any:
        """Datagram links: one datagram holds whole packets; parse it in one go (mavudp.recv keeps
        the peer bookkeeping). Skips mavutil's per-message recv_match loop, which lockstep feels."""
        if not self._pending:
            ready = wait_readable([self.conn.port], timeout_s)
            if not ready:
                return None
            got = recv_datagram(self.conn.port)
            if got is None:
                return None
            data, addr = got
            assert self.binding is not None
            msgs = self.binding.admit(addr, len(data), time.monotonic(), partial(self._parse_datagram, data))
            self._pending.extend(msgs or [])
            if not self._pending:
                return None
        msg = self._pending.pop(0)
        if self.conn.logfile is not None:
            self._log(msg)
        return msg

    def _parse_datagram(self, data: bytes) -> list[Any]:
        """The whole packets of one datagram (a truncated tail is dropped with the datagram)."""
        mav = self.conn.mav
        try:
            msgs = mav.parse_buffer(data) or []
        except mavlink.MAVError:
            msgs = []
        if mav.buf_len() > 0:
            mav.buf = bytearray()
            mav.buf_index = 0
            mav.expected_length = mavlink.HEADER_LEN_V1 + 2
            mav.have_prefix_error = False
        return [m for m in msgs if m.get_type() != "BAD_DATA"]

    def poll(self, timeout_s: float) -> Any:
        """Receive and dispatch at most one message, waiting up to timeout_s; returns it or None."""
        self.send_gcs_heartbeat()
        try:
            if self._udp:
                msg = self._recv_udp(max(0.0, timeout_s))
            else:
                msg = self.conn.recv_match(blocking=True, timeout=max(0.0, timeout_s))
                if msg is not None and self._tcpin is not None \
                        and not self._tcpin.admit(self.conn.port, 0, time.monotonic(), lambda: [msg]):
                    msg = None          # a new TCP connection that has not sent the vehicle's heartbeat yet
        except ConnectionRefusedError:
            msg = None                  # ICMP from a peer that went away: the watchdog decides
        except OSError as exc:
            raise LinkError(f"link {self.options.connect}: {exc}") from None
        if msg is not None and msg.get_type() != "BAD_DATA":
            self._dispatch(msg)
        else:
            msg = None
        self.check_alive()
        return msg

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
        deadline = time.monotonic() + timeout
        while self.heartbeat is None:
            left = deadline - time.monotonic()
            if left <= 0:
                who = "any autopilot" if self.target_system is None else f"system {self.target_system}"
                raise HeartbeatTimeout(f"no HEARTBEAT from {who} on {self.options.connect} within {timeout:g} s "
                                       "(is the vehicle running and sending to this address?)")
            self.poll(min(left, 0.2))
        self.send_gcs_heartbeat(force=True)
        return self.heartbeat

    # ----- commands -----
    def _recent_reason(self, since: float) -> str | None:
        texts = [t for when, t in self.statustexts if when >= since]
        return texts[-1] if texts else None

    def command(self, what: str, cmd: int, *params: float, check: bool = True, timeout_s: float | None = None) -> Any:
        """COMMAND_LONG with retries, each waiting ``timeout_s`` (default: the link's command timeout)
        for the ACK; returns the ACK. Refusal -> CommandRefused with the reason. While it waits,
        missing heartbeats do not count as a lost link (check_alive)."""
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
        opts = self.options
        for attempt in range(opts.command_retries):
            sent = time.monotonic()
            self.acks.clear()
            self.conn.mav.command_long_send(self.target_system or 0, self.target_component, cmd, attempt, *p)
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
            result = mavlink.enums["MAV_RESULT"][ack.result].name if ack.result in mavlink.enums["MAV_RESULT"] \
                else str(ack.result)
            reason = self._recent_reason(sent)
            raise CommandRefused(what, f"{reason} ({result})" if reason else result)
        raise CommandRefused(what, f"no COMMAND_ACK after {opts.command_retries} tries")

    def set_message_interval(self, msg_id: int, rate_hz: float) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL: rate_hz > 0 sets, 0 disables."""
        interval = -1 if rate_hz <= 0 else int(round(1e6 / rate_hz))
        self.command(f"SET_MESSAGE_INTERVAL({msg_id})", mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval)
        self.message_intervals[msg_id] = interval

    def request_message(self, msg_id: int) -> None:
        """MAV_CMD_REQUEST_MESSAGE without waiting for the ACK (the message itself answers)."""
        self.conn.mav.command_long_send(self.target_system or 0, self.target_component,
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
        self.conn.mav.set_attitude_target_send(int(time_boot_ms), self.target_system or 0, self.target_component, mask, list(q),
                                               float(p), float(qr), float(r), thrust)
