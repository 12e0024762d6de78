"""Which address a link listens to and answers: its peer (both sides use this one rule).

The rule (``docs/links.md``):

- A link is bound to its peer from the start when the address is configured (a ``udpout``
  destination), otherwise to the address of the first datagram that carries a valid HEARTBEAT of
  the expected peer (the ground station: its target system's autopilot; the plant: a ground
  station). Before that, datagrams are dropped unparsed except to look for that heartbeat.
- Once bound, the link answers only its peer. Every datagram from any other address is dropped
  without being parsed and counted; the first from each address is reported once, with it.
- The peer changes only deliberately: after the bound peer has been silent for longer than
  ``hold_s`` (the heartbeat-loss timeout), a datagram from a new address that carries a valid
  heartbeat of the expected peer moves the binding there, with a log line. A configured address
  never changes. So a stranger cannot take over a live link, and a vehicle that restarts on a
  new port is found again as soon as it heartbeats.

Only datagrams that the caller's parser accepts count as a heartbeat: with MAVLink 2 signing an
unsigned or badly signed frame never binds or moves the link.
"""
from __future__ import annotations

import socket
from typing import Any, Callable, Generic, Sequence, TypeVar

Address = tuple[str, int]
M = TypeVar("M")
MAX_ADDRESSES_KEPT = 64          # foreign addresses counted one by one; more are summed as "others"


def format_address(addr: Address | None) -> str:
    """``HOST:PORT`` (or ``none``)."""
    return "none" if addr is None else f"{addr[0]}:{addr[1]}"


class PeerBinding(Generic[M]):
    """The peer of one datagram link, and the count of what other addresses sent.

    ``is_peer_heartbeat`` tells a valid heartbeat of the expected peer among parsed messages;
    ``log`` gets one line per binding, peer change and new foreign address.
    """

    def __init__(self, link_name: str, peer_kind: str, hold_s: float, is_peer_heartbeat: Callable[[M], bool],
                 log: Callable[[str], None], configured: Address | None = None) -> None:
        if not hold_s > 0:
            raise ValueError(f"peer hold time must be > 0 s, got {hold_s}")
        self.link_name = link_name
        self.peer_kind = peer_kind
        self.hold_s = hold_s
        self.is_peer_heartbeat = is_peer_heartbeat
        self.log = log
        self.peer: Address | None = configured
        self.fixed = configured is not None
        self.last_heard_s: float | None = None
        self.foreign_datagrams = 0
        self.foreign_bytes = 0
        self.unbound_datagrams = 0      # before the first peer heartbeat (not foreign: nobody was bound)
        self.peer_changes = 0
        self.foreign_by_address: dict[Address, int] = {}
        self.foreign_others = 0
        self.previous: Address | None = None

    def release(self) -> None:
        """The peer's connection closed (tcpin): the next connection must heartbeat to be bound."""
        if self.peer is not None and not self.fixed:
            self.previous, self.peer = self.peer, None

    def _bind(self, addr: Address, now_s: float) -> None:
        old = self.peer if self.peer is not None else self.previous
        self.peer = addr
        self.last_heard_s = now_s
        if old is None:
            self.log(f"link {self.link_name}: bound to {self.peer_kind} at {format_address(addr)}")
        else:
            self.peer_changes += 1
            self.log(f"link {self.link_name}: {self.peer_kind} moved from {format_address(old)} to "
                     f"{format_address(addr)} (the old one went silent or closed; the new one sent a heartbeat)")

    def _foreign(self, addr: Address, size: int) -> None:
        self.foreign_datagrams += 1
        self.foreign_bytes += size
        if addr in self.foreign_by_address:
            self.foreign_by_address[addr] += 1
        elif len(self.foreign_by_address) < MAX_ADDRESSES_KEPT:
            self.foreign_by_address[addr] = 1
            self.log(f"link {self.link_name}: dropping datagrams from {format_address(addr)}: bound to "
                     f"{self.peer_kind} at {format_address(self.peer)} (reported once per address)")
        else:
            self.foreign_others += 1

    def admit(self, addr: Address, size: int, now_s: float, parse: Callable[[], Sequence[M]]) -> Sequence[M] | None:
        """The parsed messages of a datagram from ``addr`` if it is the peer's, else None (dropped).

        ``parse`` is called only when the datagram may be used: from the peer, or while a new
        peer may be taken (unbound, or the bound one silent for over ``hold_s``)."""
        if addr == self.peer:
            self.last_heard_s = now_s
            return parse()
        silent = self.peer is None or (not self.fixed and self.last_heard_s is not None
                                       and now_s - self.last_heard_s > self.hold_s)
        if silent:
            msgs = parse()
            if any(self.is_peer_heartbeat(m) for m in msgs):
                self._bind(addr, now_s)
                return msgs
            if self.peer is None:
                self.unbound_datagrams += 1
                return None
        self._foreign(addr, size)
        return None

    def summary(self) -> str | None:
        """One line: how many foreign datagrams were dropped and from where (None if none)."""
        if not self.foreign_datagrams:
            return None
        top = sorted(self.foreign_by_address.items(), key=lambda kv: -kv[1])
        where = ", ".join(f"{format_address(a)}: {n}" for a, n in top[:8])
        rest = len(top) - 8
        if rest > 0:
            where += f", {rest} more address(es)"
        if self.foreign_others:
            where += f", others: {self.foreign_others}"
        return (f"link {self.link_name}: dropped {self.foreign_datagrams} foreign datagram(s) "
                f"({self.foreign_bytes} bytes) from {len(top) + (1 if self.foreign_others else 0)} address(es) "
                f"not the {self.peer_kind} at {format_address(self.peer)} ({where})")


def recv_datagram(sock: socket.socket, max_bytes: int = 65535) -> tuple[bytes, Address] | None:
    """One datagram and its sender from a non-blocking socket, or None if nothing is queued (an ICMP
    port-unreachable from a peer that went away also reads as nothing: the heartbeat watchdog decides)."""
    try:
        data, addr = sock.recvfrom(max_bytes)
    except (BlockingIOError, ConnectionRefusedError):
        return None
    return data, (str(addr[0]), int(addr[1]))


class PeerWriter:
    """Stands in for a mavutil UDP connection's file: MAVLink it packs goes to the bound peer only.

    Until a peer is bound, ``fallback`` writes (udpbcast: broadcast until a vehicle answers), or,
    when there is none (udpin), nothing is sent: there is nobody to send to yet."""

    def __init__(self, sock: socket.socket, binding: PeerBinding[Any],
                 fallback: Callable[[bytes], object] | None) -> None:
        self.sock = sock
        self.binding = binding
        self.fallback = fallback

    def write(self, buf: bytes | bytearray) -> None:
        peer = self.binding.peer
        if peer is None:
            if self.fallback is not None:
                self.fallback(bytes(buf))
            return
        try:
            self.sock.sendto(buf, peer)
        except OSError:
            pass        # UDP: a send that fails (peer gone, buffer full) is a lost datagram


def resolve_address(host: str, port: int) -> Address:
    """(IPv4 address, port) as recvfrom reports a sender, so a configured peer compares equal."""
    return socket.gethostbyname(host), int(port)


class StreamPeer:
    """A ``tcpin`` link's peer: the accepted connection, once it has sent a valid heartbeat.

    mavutil's tcpin accepts one connection at a time, so nobody else can write while the peer is
    connected; a connection accepted later (the peer reconnecting, or anybody else) is unbound
    until it heartbeats, and the change is logged by the binding."""

    def __init__(self, binding: PeerBinding[Any]) -> None:
        self.binding = binding
        self._sock: socket.socket | None = None
        self._addr: Address = ("unknown", 0)

    def admit(self, sock: socket.socket | None, size: int, now_s: float,
              parse: Callable[[], Sequence[Any]]) -> Sequence[Any] | None:
        """The messages parsed from ``sock`` if it is the bound connection (see PeerBinding.admit)."""
        if sock is None:
            return None
        if sock is not self._sock:
            self._sock = sock
            try:
                peer = sock.getpeername()
                self._addr = (str(peer[0]), int(peer[1]))
            except OSError:
                self._addr = ("unknown", 0)
            self.binding.release()
        return self.binding.admit(self._addr, size, now_s, parse)
