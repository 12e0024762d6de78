"""MAVLink 2 endpoints: one pymavlink mavutil connection per ``--out`` string, plus optional tlog.

``udpout:HOST:PORT`` sends there and listens only to replies from there (PX4 SITL's default
toward a GCS on 14550 and an API on 14540); ``udpin:HOST:PORT`` listens, binds to the first
ground station that heartbeats to it and then answers only that one (protocol.peer_binding,
docs/links.md: other senders are dropped unparsed, counted and reported once each); any other
mavutil string (tcp:, tcpin:, serial) works too.
Receiving bypasses mavutil's per-message bookkeeping: raw bytes -> ``mav.parse_buffer``.
The tlog is the standard format (8-byte big-endian Unix time in us, then the raw packet), both
directions, readable by mavlogdump.py.
"""
from __future__ import annotations

import os
import socket
import struct
import threading
import time
from functools import partial
from typing import Any, BinaryIO, Callable

os.environ.setdefault("MAVLINK20", "1")   # must precede the mavutil import: MAVLink 2 framing

from pymavlink import mavutil  # noqa: E402

from protocol.peer_binding import PeerBinding, PeerWriter, StreamPeer, recv_datagram, resolve_address  # noqa: E402
from protocol.signing import SigningGuard, SigningOptions  # noqa: E402

mavlink = mavutil.mavlink
MAVError = mavlink.MAVError


MAX_DATAGRAM_BYTES = 1200      # below a typical 1500-byte MTU with headroom
PEER_HOLD_S = 1.5              # a bound GCS silent this long may be replaced by one that heartbeats


def log_line(text: str) -> None:
    """The plant's log (stdout, as its start-up line)."""
    print(f"sitl-plant: {text}", flush=True)


class _Collector:
    """Stands in for a connection's file while a batch is packed."""

    def __init__(self) -> None:
        self.parts: list[bytes] = []

    def write(self, buf: bytes | bytearray) -> None:
        self.parts.append(bytes(buf))

    def chunks(self, limit: int) -> list[bytes]:
        out: list[bytes] = []
        cur = b""
        for p in self.parts:
            if cur and len(cur) + len(p) > limit:
                out.append(cur)
                cur = b""
            cur += p
        if cur:
            out.append(cur)
        return out


class Link:
    """One endpoint."""

    def __init__(self, conn_str: str, sysid: int, compid: int, tlog: BinaryIO | None,
                 log: Callable[[str], None] = log_line, signing: SigningGuard | None = None, link_id: int = 0) -> None:
        self.name = conn_str
        self.sysid, self.compid = sysid, compid
        self.conn = mavutil.mavlink_connection(conn_str, source_system=sysid, source_component=compid,
                                               autoreconnect=True)
        self.mav = self.conn.mav
        self.mav.robust_parsing = True
        self.conn.WIRE_PROTOCOL_VERSION = "2.0"
        self._tlog = tlog
        if tlog is not None:
            self.mav.set_send_callback(self._log_sent)
        self._send_lock = threading.Lock()   # the heartbeat thread sends too: one packet sequence
        self._datagrams = isinstance(self.conn, mavutil.mavudp)
        self.signing = signing
        if signing is not None:
            signing.install(self.conn, link_id)     # before binding: only accepted frames can bind
        self.binding: PeerBinding[Any] | None = self._bind_datagrams(log) if self._datagrams else None
        self._tcpin: StreamPeer | None = None
        if isinstance(self.conn, mavutil.mavtcpin):
            self.binding = PeerBinding(self.name, "ground station", PEER_HOLD_S, self._is_gcs_heartbeat, log)
            self._tcpin = StreamPeer(self.binding)

    def fds(self) -> list[int]:
        """What to wait on now: a tcpin link's listening socket and, once accepted, its connection."""
        conn = self.conn
        if self._tcpin is not None:
            return [conn.listen.fileno()] + ([conn.port.fileno()] if conn.port is not None else [])
        return [conn.fd if conn.fd is not None else conn.port.fileno()]

    def _is_gcs_heartbeat(self, msg: Any) -> bool:
        """A heartbeat of another system (a ground station, an API, a companion): what binds a udpin link."""
        return msg.get_type() == "HEARTBEAT" and msg.get_srcSystem() != self.sysid

    def _bind_datagrams(self, log: Callable[[str], None]) -> PeerBinding[Any]:
        conn = self.conn
        configured = None if conn.udp_server or conn.broadcast else resolve_address(*conn.destination_addr)
        binding: PeerBinding[Any] = PeerBinding(self.name, "ground station", PEER_HOLD_S, self._is_gcs_heartbeat,
                                                log, configured)
        self.mav.file = PeerWriter(conn.port, binding, None if conn.udp_server else conn.write)
        return binding

    def _log_sent(self, msg: object) -> None:
        assert self._tlog is not None
        self._tlog.write(struct.pack(">Q", int(time.time() * 1e6)) + msg.get_msgbuf())  # type: ignore[attr-defined]

    def send(self, msg: object) -> None:
        """Pack with this link's sequence number and write; socket errors are dropped (UDP)."""
        with self._send_lock:
            try:
                self.mav.send(msg)
            except OSError:
                pass

    def send_batch(self, msgs: list[object]) -> None:
        """Send several messages; on UDP, packed into as few datagrams as fit ``MAX_DATAGRAM_BYTES``
        (a datagram of whole MAVLink packets, as every MAVLink parser reads them). One sendto per
        lockstep step instead of one per message."""
        if not self._datagrams or len(msgs) < 2:
            for m in msgs:
                self.send(m)
            return
        with self._send_lock:
            real = self.mav.file
            parts = _Collector()
            self.mav.file = parts
            try:
                for m in msgs:
                    self.mav.send(m)
            finally:
                self.mav.file = real
            for chunk in parts.chunks(MAX_DATAGRAM_BYTES):
                try:
                    real.write(chunk)
                except OSError:
                    pass

    def receive(self) -> list[object]:
        """All complete messages currently readable (non-blocking); bad bytes (and, with signing,
        rejected frames) are skipped."""
        out: list[object] = []
        if self.signing is not None:
            now = time.monotonic()
            self.signing.maybe_save(now)
            self.signing.maybe_report(now)
        for _ in range(64):
            if self.binding is not None and self._tcpin is None:
                try:
                    got = recv_datagram(self.conn.port)
                except OSError:
                    return out
                if got is None:
                    return out
                data, addr = got
                msgs = self.binding.admit(addr, len(data), time.monotonic(), partial(self._parse, data))
            else:
                if self._tcpin is not None and self._tcp_peer_closed():
                    return out
                try:
                    stream = self.conn.recv()
                except OSError:
                    return out
                if not stream:
                    return out
                chunk = stream.encode("latin-1") if isinstance(stream, str) else stream
                if self._tcpin is not None:
                    msgs = self._tcpin.admit(self.conn.port, len(chunk), time.monotonic(), partial(self._parse, chunk))
                else:
                    msgs = self._parse(chunk)
            if msgs:
                for m in msgs:
                    if m.get_type() == "BAD_DATA":
                        continue
                    if self._tlog is not None:
                        self._tlog.write(struct.pack(">Q", int(time.time() * 1e6)) + m.get_msgbuf())
                    out.append(m)
        return out

    def _tcp_peer_closed(self) -> bool:
        """tcpin: the ground station closed its connection (EOF). mavutil's tcpin would read nothing from it
        for ever and never accept the next one; close it, so that the next connection is accepted."""
        conn = self.conn
        if conn.port is None:
            return False
        try:
            if conn.port.recv(1, socket.MSG_PEEK | socket.MSG_DONTWAIT) != b"":
                return False
        except BlockingIOError:
            return False
        except OSError:
            pass
        conn.port.close()
        conn.port = None
        conn.fd = conn.listen.fileno()
        return True

    def _parse(self, data: bytes) -> list[Any]:
        try:
            msgs = self.mav.parse_buffer(data) or []
        except MAVError:
            msgs = []
        if self._datagrams and self.mav.buf_len() > 0:
            self._reset_parser()   # a UDP datagram holds whole packets: drop a truncated tail
        return msgs

    def _reset_parser(self) -> None:
        mav = self.mav
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = mavlink.HEADER_LEN_V1 + 2
        mav.have_prefix_error = False

    def close(self) -> None:
        summary = self.binding.summary() if self.binding is not None else None
        if summary is not None:
            self.binding.log(summary)  # type: ignore[union-attr]
        self.conn.close()


class Links:
    """All endpoints of one plant."""

    def __init__(self, outs: tuple[str, ...], sysid: int, compid: int, tlog_path: str | None,
                 signing: SigningOptions = SigningOptions()) -> None:
        self.signing = signing.guard(log_line)
        self._key_path = signing.key_path
        self._tlog: BinaryIO | None = open(tlog_path, "wb") if tlog_path else None
        self.links = [Link(o, sysid, compid, self._tlog, signing=self.signing, link_id=i) for i, o in enumerate(outs)]
        if self.signing is not None:
            self.signing.report = lambda text: self.broadcast(
                mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_WARNING, text[:50].encode(), 0, 0))
            log_line(f"signing: on ({'required' if signing.require else 'unsigned accepted, logged once'}), "
                     f"timestamps kept in {self.signing.state_path}")

    def setup_signing(self, msg: object) -> str | None:
        """SETUP_SIGNING (protocol.signing.SigningGuard.setup_signing); the refusal, or None if applied."""
        if self.signing is None:
            return "SETUP_SIGNING refused: this plant was started without --signing-key"
        refused = self.signing.setup_signing(msg, self._key_path)
        if refused is None:
            log_line("signing: key changed by SETUP_SIGNING (over a signed link); saved to the key file")
        return refused

    def fds(self) -> list[int]:
        """The fds to wait on now (a tcpin link's change when a ground station connects)."""
        return [fd for lk in self.links for fd in lk.fds()]

    def broadcast(self, msg: object) -> None:
        for lk in self.links:
            lk.send(msg)

    def close(self) -> None:
        for lk in self.links:
            lk.close()
        if self.signing is not None:
            self.signing.save_state()
            summary = self.signing.summary()
            if summary is not None:
                log_line(summary)
        if self._tlog is not None:
            self._tlog.close()
