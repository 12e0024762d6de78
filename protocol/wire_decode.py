"""MAVLink 2 packets of a few hot message ids decoded into pymavlink's own message objects, in one function.

pymavlink's ``MAVLink.decode`` is general: two header unpacks, slices, a per-field loop that sums array
lengths again for every field of a message with arrays, and the message class's constructor (a header
object, then one attribute per field): about 450 bytecodes for one SET_ATTITUDE_TARGET, the plant's one
received message per lockstep step, and 650 for the ground station's ATTITUDE + LOCAL_POSITION_NED
(``scripts/bench_step_work.py``). :class:`WireDecoder` decodes the message ids it is given the same way
and to the same object: the length and CRC (MAVLink's CRC-16 as pymavlink computes it, with the message's
CRC extra) checked first, then the signature through the parser's own ``check_signature`` (so a signed
link checks what it checked before: protocol.signing.SigningGuard) with pymavlink's accounting and its
``allow_unsigned_callback`` rule, line for line; the payload zero-padded to the message's size (MAVLink 2
truncation) and unpacked by the class's own ``unpacker``; the object an instance of pymavlink's class with
the attributes its constructor and ``decode`` set (``tests/test_wire_decode.py`` compares them, and the
errors, with pymavlink's). Message ids not given, MAVLink 1 packets, and classes with char fields (whose
constructors convert text) go to pymavlink's ``decode``. :func:`datagram_packets` frames a datagram's
packets by their length fields (protocol.mavlink_io reads every datagram with it).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Iterable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from protocol.wire_pack import crc16

__all__ = ["WireDecoder", "datagram_packets", "packet_msgid"]

_MARKER_V2 = mavlink.PROTOCOL_MARKER_V2
MARKER_V1, MARKER_V2 = mavlink.PROTOCOL_MARKER_V1, mavlink.PROTOCOL_MARKER_V2
IFLAG_SIGNED = mavlink.MAVLINK_IFLAG_SIGNED
_IFLAG_SIGNED = mavlink.MAVLINK_IFLAG_SIGNED
_SIG_LEN = mavlink.MAVLINK_SIGNATURE_BLOCK_LEN
_HEADER_LEN = 10
_MAVError = mavlink.MAVError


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



@dataclass(frozen=True)
class _Layout:
    """What decoding one message class needs, computed once."""

    cls: Any
    crc_extra: bytes                                     # one byte, appended for the CRC
    size: int                                            # the payload's full size (before MAVLink 2 truncation)
    unpack: Callable[[bytes], tuple[Any, ...]]
    values: Callable[[tuple[Any, ...]], dict[str, Any]]  # the unpacked wire tuple -> fields by name (arrays: lists)
    template: dict[str, Any]                             # what the constructor sets besides the fields

    @classmethod
    def of(cls, msg_cls: Any) -> "_Layout":
        names = tuple(msg_cls.fieldnames)
        ordered = list(msg_cls.ordered_fieldnames)
        starts, spans, at = {}, {}, 0                    # each field's index in the unpacked tuple, its length
        for j, name in enumerate(ordered):
            n = msg_cls.array_lengths[j]
            span = n if n > 0 else 1
            starts[name], spans[name] = at, span
            at += span
        # one generated expression, e.g. ATTITUDE's ``lambda t: {'time_boot_ms': t[0], ...}``, arrays as lists
        # (``'q': [t[1], t[2], t[3], t[4]]``): the unpacked wire tuple -> the fields by name (pymavlink's tables)
        items = ", ".join(f"{n!r}: t[{starts[n]}]" if spans[n] == 1 else
                          f"{n!r}: [{', '.join(f't[{i}]' for i in range(starts[n], starts[n] + spans[n]))}]"
                          for n in names)
        values: Callable[[tuple[Any, ...]], dict[str, Any]] = eval(f"lambda t: {{{items}}}", {})  # noqa: S307
        zeros = values(tuple(0 for _ in range(at)))
        proto = msg_cls(**zeros)
        template = {k: v for k, v in vars(proto).items() if k not in names}
        return cls(msg_cls, bytes((msg_cls.crc_extra,)), msg_cls.unpacker.size, msg_cls.unpacker.unpack, values,
                   template)


class WireDecoder:
    """``decode(packet)`` as ``parser.decode(packet)`` (pymavlink), for ``msg_ids`` without its general path."""

    def __init__(self, parser: Any, msg_ids: Iterable[int]) -> None:
        self.parser = parser
        self._layouts: dict[int, _Layout] = {}
        for msg_id in msg_ids:
            msg_cls = mavlink.mavlink_map[msg_id]
            if "char" not in msg_cls.fieldtypes:
                self._layouts[msg_id] = _Layout.of(msg_cls)

    @property
    def msg_ids(self) -> frozenset[int]:
        """The ids decoded here (the rest go to pymavlink's decode)."""
        return frozenset(self._layouts)

    def decode(self, packet: bytearray) -> Any:
        """The message object; MAVError as pymavlink raises it (length, CRC, signature)."""
        if packet[0] != _MARKER_V2 or len(packet) < _HEADER_LEN + 2:
            return self.parser.decode(packet)
        msg_id = packet[7] | packet[8] << 8 | packet[9] << 16
        if msg_id not in self._layouts:
            return self.parser.decode(packet)
        lay = self._layouts[msg_id]
        mlen, incompat = packet[1], packet[2]
        sig_len = _SIG_LEN if incompat & _IFLAG_SIGNED else 0
        end = _HEADER_LEN + mlen
        if end + 2 + sig_len != len(packet):
            raise _MAVError("invalid MAVLink message length. Got %u expected %u, msgId=%u headerlen=%u"
                            % (len(packet) - (_HEADER_LEN + 2 + sig_len), mlen, msg_id, _HEADER_LEN))
        crc = packet[end] | packet[end + 1] << 8
        crc2 = crc16(bytes(packet[1:end]) + lay.crc_extra)
        if crc != crc2 and not mavlink.MAVLINK_IGNORE_CRC:
            raise _MAVError("invalid MAVLink CRC in msgID %u 0x%04x should be 0x%04x" % (msg_id, crc, crc2))
        src_system, src_component = packet[5], packet[6]
        sig_ok = False
        parser = self.parser
        signing = parser.signing
        if sig_len:
            signing.sig_count += 1
        if signing.secret_key is not None:            # pymavlink's MAVLink.decode, line for line
            accept = False
            if sig_len:
                sig_ok = parser.check_signature(packet, src_system, src_component)
                accept = sig_ok
                if sig_ok:
                    signing.goodsig_count += 1
                else:
                    signing.badsig_count += 1
                if not accept and signing.allow_unsigned_callback is not None:
                    accept = signing.allow_unsigned_callback(parser, msg_id)
                    if accept:
                        signing.unsigned_count += 1
                    else:
                        signing.reject_count += 1
            elif signing.allow_unsigned_callback is not None:
                accept = signing.allow_unsigned_callback(parser, msg_id)
                if accept:
                    signing.unsigned_count += 1
                else:
                    signing.reject_count += 1
            if not accept:
                raise _MAVError("Invalid signature")
        payload = bytes(packet[_HEADER_LEN:end])
        if mlen < lay.size:
            payload += bytes(lay.size - mlen)
        elif mlen > lay.size:
            payload = payload[:lay.size]
        m = lay.cls.__new__(lay.cls)
        d = m.__dict__
        d.update(lay.template)
        d.update(lay.values(lay.unpack(payload)))
        d["_signed"] = sig_ok
        if sig_ok:
            d["_link_id"] = packet[-13]
        d["_msgbuf"] = packet
        d["_payload"] = packet[6:end]
        d["_crc"] = crc
        d["_header"] = mavlink.MAVLink_header(msg_id, incompat, packet[3], mlen, packet[4], src_system, src_component)
        return m
