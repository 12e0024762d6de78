"""One MAVLink 2 endpoint, used by the plant and the ground station: open, send, receive, tlog.

Any mavutil connection string opens it (``udpin:``, ``udpout:``, ``udpbcast:``, ``tcp:``, ``tcpin:``,
serial devices); mavutil only opens the connection and moves bytes. The MAVLink objects are this
module's own, built from the explicit MAVLink 2 dialect :data:`mavlink` (pymavlink's
``dialects.v20.ardupilotmega``, what mavutil picks with ``MAVLINK20`` set), so nothing depends on a
process-wide environment switch or on import order.

- Sending: one packer (sequence numbers, signing) writes to a :class:`Writer` of this module: on
  datagram links it sends to the bound peer only (protocol.peer_binding.PeerWriter); a batch is
  packed into as few datagrams of whole packets as fit :data:`MAX_DATAGRAM_BYTES`.
- Receiving: bounded waits (:meth:`Endpoint.receive`), whole datagrams admitted by the link's
  :class:`~protocol.peer_binding.PeerBinding` before they are parsed. A datagram holds whole
  packets: :func:`datagram_packets` frames them by their length fields, as pymavlink's parser does,
  and each is decoded by pymavlink's ``MAVLink.decode`` (CRC, signature, payload); a truncated
  packet at the end is dropped with its datagram, with no parser state carried to the next one.
  pymavlink's byte-stream parser (kept for TCP and serial) took 29 us for a lockstep answer of four
  messages, this 22 us (timeit, best of 7, loaded machine).
- Only what is used: :meth:`Endpoint.accept_only` names the message ids the receiver reads (HEARTBEAT
  always, for the binding); a packet of any other id is dropped by its header's msgid, before it is
  decoded and before its signature is checked (a message dropped unread needs neither), and counted
  in :attr:`Endpoint.unread`. With a tlog every packet is decoded, so that the tlog stays complete.
- Read later: :meth:`Endpoint.defer` names ids that are read once in a while, not at every step (a
  report's rotor outputs and ground truth): their packets (from the bound peer) are kept whole and
  decoded when :meth:`Endpoint.take_deferred` asks, warm and in a row, or when MAX_DEFERRED are kept
  (then :meth:`Endpoint.receive` returns them, first). On a signed link each kept packet carries its
  stream's timestamp as it came, and its signature is checked when it is decoded, against that
  (protocol.signing.SigningGuard.check_late): a checked-late frame is not taken for a replay of itself,
  and a replayed copy still is.
- Signing: protocol.signing.SigningGuard sets it up with mavutil's ``setup_signing`` and checks
  every signed frame through :meth:`Parser.check_signature`.
- tlog: :class:`TlogWriter`, both directions, in mavutil's record format (big-endian Unix time in
  us with the low two bits clear, then the packet), readable by mavlogdump.py.
"""
from __future__ import annotations

import socket
import struct
import threading
import time
from dataclasses import dataclass
from functools import partial
from typing import Any, BinaryIO, Callable, Sequence

from pymavlink import mavutil

from protocol.lockstep import wait_readable
from protocol.mavlink_packets import (
    IFLAG_SIGNED,
    MARKER_V2,
    MAVError,
    MavMessage,
    Parser,
    datagram_packets,
    mavlink,
    packet_msgid,
)
from protocol.peer_binding import PeerBinding, PeerWriter, StreamPeer, recv_datagram, resolve_address

__all__ = ["MAX_DATAGRAM_BYTES", "MAVError", "MavMessage", "Endpoint", "Parser", "PeerRule", "TlogWriter",
           "Writer", "datagram_packets", "mavlink", "packet_msgid"]

MAX_DATAGRAM_BYTES = 1200      # below a typical 1500-byte MTU with headroom
MAX_READS = 64                 # datagrams (or stream chunks) read per receive call at most
MAX_EMPTY_READS = 256          # reads per receive call that hand nothing over (deferred, dropped) read past at most
MAX_DEFERRED = 20_000          # packets kept undecoded (Endpoint.defer) before receive decodes them anyway

class TlogWriter:
    """The one tlog writer: every packet sent or received, on any endpoint that shares it."""

    def __init__(self, path: str) -> None:
        self._file: BinaryIO = open(path, "wb")
        self._lock = threading.Lock()

    def record(self, msg: Any) -> None:
        """One record: mavutil's timestamp (Unix us, low two bits clear), then the packet."""
        with self._lock:
            self._file.write(struct.pack(">Q", int(time.time() * 1.0e6) & ~3) + msg.get_msgbuf())

    def close(self) -> None:
        with self._lock:
            self._file.close()


class Writer:
    """The file the packer writes to: straight to ``send``, or into a batch while one is packed."""

    def __init__(self, send: Callable[[bytes], object]) -> None:
        self._send = send
        self._batch: list[bytes] | None = None

    def write(self, buf: bytes | bytearray) -> None:
        if self._batch is not None:
            self._batch.append(bytes(buf))
            return
        try:
            self._send(bytes(buf))
        except OSError:
            pass            # a send that fails (peer gone, buffer full) is a lost datagram

    def begin_batch(self) -> None:
        self._batch = []

    def end_batch(self, limit: int) -> list[bytes]:
        """The packets written since begin_batch, joined into chunks of at most ``limit`` bytes."""
        parts, self._batch = self._batch or [], None
        out: list[bytes] = []
        cur = b""
        for p in parts:
            if cur and len(cur) + len(p) > limit:
                out.append(cur)
                cur = b""
            cur += p
        if cur:
            out.append(cur)
        return out


@dataclass(frozen=True)
class PeerRule:
    """Who may bind a ``udpin``/``tcpin`` endpoint (protocol.peer_binding): a valid heartbeat of ``kind``."""

    kind: str                                   # "ground station", "vehicle": for the log lines
    hold_s: float                               # the bound peer silent this long may be replaced
    is_peer_heartbeat: Callable[[Any], bool]


class Endpoint:
    """One MAVLink 2 connection: bound to its peer, sending with one sequence, receiving with timeouts."""

    def __init__(self, conn_str: str, source_system: int, source_component: int, peer: PeerRule,
                 log: Callable[[str], None], *, tlog: TlogWriter | None = None, signing: Any = None,
                 link_id: int = 0, autoreconnect: bool = False) -> None:
        """``signing``: a protocol.signing.SigningGuard, installed before binding (only accepted frames bind).
        OSError or ValueError if the connection cannot be opened or its address resolved."""
        self.name = conn_str
        self.log = log
        self.conn = mavutil.mavlink_connection(conn_str, source_system=source_system,
                                               source_component=source_component, autoreconnect=autoreconnect)
        self.datagrams = isinstance(self.conn, mavutil.mavudp)
        self.binding: PeerBinding[Any] | None = None
        self._tcpin: StreamPeer | None = None
        self._send_lock = threading.Lock()     # a heartbeat thread may send too: one packet sequence
        try:
            send = self._datagram_sender(peer) if self.datagrams else self.conn.write
        except OSError:
            self.conn.close()
            raise
        self.writer = Writer(send)
        self.mav = Parser(self.writer, srcSystem=source_system, srcComponent=source_component)
        self.conn.mav = self.mav                # mavutil's helpers (setup_signing) act on this packer
        self.conn.WIRE_PROTOCOL_VERSION = "2.0"
        self.tlog = tlog
        if tlog is not None:
            self.mav.set_send_callback(tlog.record)
        self.signing = signing
        if signing is not None:
            signing.install(self.conn, link_id)
        self._rx = self._parser()
        self._rx_late = self._late_parser()
        self._accept: frozenset[int] | None = None
        self.unread = 0                         # packets dropped by msgid, unread (accept_only)
        self._defer: frozenset[int] | None = None
        self._deferred: list[tuple[bytearray, int]] = []     # (packet, its stream's timestamp as it came)
        self._late_floor = -1                                 # the floor of the packet take_deferred decodes
        self._datagram_fds = [self.conn.port.fileno()] if self.datagrams else None   # never changes
        if isinstance(self.conn, mavutil.mavtcpin):
            self.binding = PeerBinding(conn_str, peer.kind, peer.hold_s, peer.is_peer_heartbeat, log)
            self._tcpin = StreamPeer(self.binding)

    def _datagram_sender(self, peer: PeerRule) -> Callable[[bytes], object]:
        """udpin/udpbcast: bound to the first peer heartbeat's address; udpout: to its destination."""
        conn = self.conn
        configured = None if conn.udp_server or conn.broadcast else resolve_address(*conn.destination_addr)
        self.binding = PeerBinding(self.name, peer.kind, peer.hold_s, peer.is_peer_heartbeat, self.log, configured)
        return PeerWriter(conn.port, self.binding, None if conn.udp_server else conn.write).write

    def _parser(self) -> Parser:
        rx = Parser(None, srcSystem=self.mav.srcSystem, srcComponent=self.mav.srcComponent)
        rx.robust_parsing = True               # a rejected frame is BAD_DATA, the rest of its datagram is kept
        rx.signing = self.mav.signing           # one signing state (keys, timestamps) for both directions
        if self.signing is not None:
            rx.signature_check = self.signing.check_signature
        return rx

    def _late_parser(self) -> Parser:
        """The parser of take_deferred: on a signed link its check is SigningGuard.check_late."""
        rx = self._parser()
        guard = self.signing
        if guard is not None:
            rx.signature_check = lambda mav, buf, src, comp: guard.check_late(mav, buf, src, comp, self._late_floor)
        return rx

    def accept_only(self, msg_ids: frozenset[int] | None) -> None:
        """Decode only packets of these message ids (and HEARTBEAT, which binds the link); None: all.
        Ignored while a tlog records (it keeps every packet). Datagram links only: a stream's bytes go
        through pymavlink's own parser."""
        if msg_ids is None or self.tlog is not None:
            self._accept = None
        else:
            self._accept = frozenset(msg_ids) | {mavlink.MAVLINK_MSG_ID_HEARTBEAT}

    def defer(self, msg_ids: frozenset[int]) -> bool:
        """Keep packets of these ids undecoded until take_deferred (see the module docstring); returns
        whether it is on: not with a tlog, or on a stream link."""
        on = bool(msg_ids) and self.tlog is None and self.datagrams
        self._defer = frozenset(msg_ids) if on else None
        return on

    def take_deferred(self) -> list[Any]:
        """The packets kept by defer, decoded in the order they came (one that fails its CRC, or its
        signature checked late, is skipped)."""
        packets, self._deferred = self._deferred, []
        rx = self._rx_late
        out = []
        for packet, floor in packets:
            self._late_floor = floor
            try:
                out.append(rx.decode(packet))
            except MAVError:
                continue
        return out

    # ----- sending -----
    def send(self, msg: Any) -> None:
        """Pack with this endpoint's sequence number and write; a failed write is a lost datagram."""
        with self._send_lock:
            try:
                self.mav.send(msg)
            except OSError:
                pass

    def send_batch(self, msgs: Sequence[Any]) -> None:
        """Several messages; on datagram links packed into as few datagrams of whole packets as fit
        MAX_DATAGRAM_BYTES (as every MAVLink parser reads them): one sendto per lockstep step."""
        if not self.datagrams or len(msgs) < 2:
            for m in msgs:
                self.send(m)
            return
        with self._send_lock:
            self.writer.begin_batch()
            try:
                for m in msgs:
                    self.mav.send(m)
            finally:
                chunks = self.writer.end_batch(MAX_DATAGRAM_BYTES)
            for chunk in chunks:
                self.writer.write(chunk)

    # ----- receiving -----
    def fds(self) -> list[int]:
        """What to wait on now: a tcpin link's listening socket and, once accepted, its connection."""
        conn = self.conn
        if self._tcpin is not None:
            return [conn.listen.fileno()] + ([conn.port.fileno()] if conn.port is not None else [])
        return [conn.fd if conn.fd is not None else conn.port.fileno()]

    def receive(self, timeout_s: float = 0.0, max_reads: int = MAX_READS) -> list[Any]:
        """The messages of up to ``max_reads`` datagrams (or stream reads), waiting up to ``timeout_s``
        for the first; bad bytes and rejected frames are skipped, other senders dropped unparsed. A read
        that hands nothing over (all its packets deferred or dropped unread, another sender's) does not
        count: it is read past, up to MAX_EMPTY_READS of them, so that [] means nothing (more) is waiting.
        OSError from the socket propagates (a refused port, ICMP, reads as nothing)."""
        if self.signing is not None:
            self.signing.tick(time.monotonic())
        if timeout_s > 0 and not wait_readable(self._datagram_fds or self.fds(), timeout_s):
            return []
        out: list[Any] = self.take_deferred() if len(self._deferred) >= MAX_DEFERRED else []
        reads, empty_left = 0, MAX_EMPTY_READS
        while reads < max_reads:
            msgs = self._read_datagram() if self.datagrams else self._read_stream()
            if msgs is None:
                break
            kept = 0
            for m in msgs:
                if m.get_type() == "BAD_DATA":
                    continue
                if self.tlog is not None:
                    self.tlog.record(m)
                out.append(m)
                kept += 1
            if kept == 0 and empty_left > 0:
                # nothing to hand over from this read (its packets kept for later, dropped unread, or from
                # another sender): not the read asked for, read on. Returning nothing here read as "nothing
                # waiting" to a caller draining the link (vehicles/clocked.py), which then stopped at the first
                # datagram of deferred rotor outputs: a backlog of seconds stayed in the socket unseen, and the
                # ground station flew ArduCopter at x5 on states 0.6 s old while it measured 20 ms behind
                # (thrust 0 for 1.6 s, into the ground at 8.7 m/s; docs/real_autopilots.md)
                empty_left -= 1
                continue
            reads += 1
        return out

    def _read_datagram(self) -> Sequence[Any] | None:
        got = recv_datagram(self.conn.port)
        if got is None:
            return None
        data, addr = got
        assert self.binding is not None
        return self.binding.admit(addr, len(data), time.monotonic(), partial(self._parse_datagram, data)) or ()

    def _read_stream(self) -> Sequence[Any] | None:
        if self._tcpin is not None and self._tcp_peer_closed():
            return None
        stream = self.conn.recv()
        if not stream:
            return None
        chunk = stream.encode("latin-1") if isinstance(stream, str) else bytes(stream)
        if self._tcpin is not None:
            return self._tcpin.admit(self.conn.port, len(chunk), time.monotonic(), partial(self._parse, chunk)) or ()
        return self._parse(chunk)

    def _parse(self, data: bytes) -> list[Any]:
        try:
            return self._rx.parse_buffer(data) or []
        except MAVError:
            return []

    def _parse_datagram(self, data: bytes) -> list[Any]:
        """The packets of one datagram, decoded; one that fails (CRC, signature, flags) is skipped, one
        of an id not accepted (accept_only) is dropped unread, one of an id deferred (defer) is kept whole."""
        rx = self._rx
        accept, defer = self._accept, self._defer
        msgs = []
        for packet in datagram_packets(data):
            if packet[0] == MARKER_V2 and packet[2] & ~IFLAG_SIGNED:
                continue                        # an incompatibility flag we do not know: not ours to read
            if accept is not None or defer is not None:
                msg_id = packet_msgid(packet)
                if accept is not None and msg_id not in accept:
                    self.unread += 1
                    continue
                if defer is not None and msg_id in defer:
                    guard = self.signing
                    signed = guard is not None and packet[0] == MARKER_V2 and packet[2] & IFLAG_SIGNED
                    self._deferred.append((packet, guard.stream_floor(rx, packet) if signed else -1))
                    continue
            try:
                msgs.append(rx.decode(packet))
            except MAVError:
                continue
        return msgs

    def _tcp_peer_closed(self) -> bool:
        """tcpin: the peer closed its connection (EOF). mavutil's tcpin would read nothing from it for
        ever and never accept the next one; close it, so that the next connection is accepted."""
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

    def is_vehicle_heartbeat(self, msg: Any) -> bool:
        """mavutil's test: a heartbeat from a vehicle (not a GCS, an antenna tracker, ...)."""
        return bool(self.conn.probably_vehicle_heartbeat(msg))

    def summary(self) -> str | None:
        """The binding's line about foreign datagrams dropped (None if none)."""
        return self.binding.summary() if self.binding is not None else None

    def close(self) -> None:
        self.conn.close()
