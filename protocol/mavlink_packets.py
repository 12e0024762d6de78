"""MAVLink packets, below the endpoint (protocol.mavlink_io): the dialect, pymavlink's parser with a
replaceable signature check, and the framing of a datagram into whole packets.

The dialect is explicit, MAVLink 2 :data:`mavlink` (pymavlink's ``dialects.v20.ardupilotmega``, what
mavutil picks with ``MAVLINK20`` set), so nothing depends on a process-wide environment switch or on
import order. Every packet is decoded by pymavlink's ``MAVLink.decode`` (CRC, signature, payload);
:func:`datagram_packets` only finds where each whole packet of a datagram starts and ends.
"""
from __future__ import annotations

from typing import Any, Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

__all__ = ["MAVError", "MavMessage", "Parser", "SignatureCheck", "datagram_packets", "mavlink", "packet_msgid"]

MAVError = mavlink.MAVError
MARKER_V1, MARKER_V2 = mavlink.PROTOCOL_MARKER_V1, mavlink.PROTOCOL_MARKER_V2
IFLAG_SIGNED = mavlink.MAVLINK_IFLAG_SIGNED

MavMessage = Any   # a decoded pymavlink message: pymavlink ships no type stubs
SignatureCheck = Callable[[MavMessage, bytearray, int, int], bool]


class Parser(mavlink.MAVLink):  # type: ignore[misc]   # pymavlink's generated class is untyped
    """pymavlink's MAVLink packer/parser; ``signature_check`` (if set) replaces its signature check."""

    signature_check: SignatureCheck | None = None

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:  # noqa: N803
        if self.signature_check is None:
            return bool(super().check_signature(msgbuf, srcSystem, srcComponent))
        return self.signature_check(self, msgbuf, srcSystem, srcComponent)


def datagram_packets(data: bytes) -> list[bytearray]:
    """The whole packets of one datagram, framed by their length fields as pymavlink's robust parser
    frames a stream: bytes before a start marker are skipped, a truncated packet at the end is dropped."""
    buf = bytearray(data)
    out: list[bytearray] = []
    i, n = 0, len(buf)
    while i + 3 <= n:
        magic = buf[i]
        if magic == MARKER_V2:
            size = mavlink.HEADER_LEN_V2 + 2 + buf[i + 1]
            if buf[i + 2] & IFLAG_SIGNED:
                size += mavlink.MAVLINK_SIGNATURE_BLOCK_LEN
        elif magic == MARKER_V1:
            size = mavlink.HEADER_LEN_V1 + 2 + buf[i + 1]
        else:
            starts = [j for j in (buf.find(MARKER_V2, i), buf.find(MARKER_V1, i)) if j >= 0]
            i = min(starts) if starts else n
            continue
        if i + size > n:
            break
        out.append(buf[i:i + size])
        i += size
    return out


def packet_msgid(packet: bytearray) -> int:
    """The message id in a whole packet's header (MAVLink 2: 24 bits at bytes 7-9; MAVLink 1: byte 5)."""
    if packet[0] == MARKER_V2:
        return packet[7] | packet[8] << 8 | packet[9] << 16
    return packet[5]
