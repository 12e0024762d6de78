"""MAVLink 2 packets packed from field values, without pymavlink message objects: a lockstep step's telemetry.

pymavlink sends a message in four Python layers: the message class's constructor (a header object and one
attribute per field), its ``pack`` (the payload's ``struct.pack``), ``MAVLink_message._pack`` (a second
header object, MAVLink 2's trailing-zero strip one Python loop turn per zero byte, CRC, signature) and
``MAVLink.send``: about 600 bytecodes per message, half of the plant's work per lockstep step
(``scripts/bench_step_work.py``). :class:`WirePacker` writes the same bytes in one function: the payload
in wire order with the message class's own ``struct`` (its ``unpacker``), the trailing zeros stripped by
``bytes.rstrip``, the header by one ``struct.pack``, the CRC by pymavlink's ``x25crc`` with the message's
CRC extra, and the signature exactly as pymavlink's ``MAVLink_message.sign_packet`` makes it (SHA-256
over the key, then the packet with link id and 48-bit timestamp; the first 6 bytes), from the same
signing state (``mav.signing``: key, link id, timestamp; ``mav.seq``), so that the two paths can be mixed
on one link. The key's hash state is kept and copied per packet (``hashlib``'s ``copy``), not rebuilt.
``tests/test_wire_pack.py`` checks the bytes against pymavlink's, signed and unsigned.

What is packed is a :class:`WireMessage`: a :class:`WireType` (one per pymavlink message class) and the
field values in the class's constructor order; ``WireMessage.message()`` builds pymavlink's object where
one is needed (a tlog, a stream link, an answer to REQUEST_MESSAGE).
"""
from __future__ import annotations

import hashlib
import struct
from dataclasses import dataclass
from typing import Any, Callable, NamedTuple

from pymavlink.dialects.v20 import ardupilotmega as mavlink

__all__ = ["WireMessage", "WirePacker", "WireType", "crc16"]

_HEADER = struct.Struct("<BBBBBBBHB")        # MAVLink 2: magic, len, incompat, compat, seq, sys, comp, msgid 24 bit
_SIGN_TAIL = struct.Struct("<BQ")            # link id, timestamp (48 bit: the first 7 bytes of these 9)
_MARKER_V2 = mavlink.PROTOCOL_MARKER_V2
_IFLAG_SIGNED = mavlink.MAVLINK_IFLAG_SIGNED
_SIGNATURE_BYTES = 6
_MCRF4XX = mavlink.mcrf4xx                    # fastcrc's, where pymavlink found it; else pymavlink's own loop


def crc16(buf: bytes) -> int:
    """MAVLink's CRC-16/MCRF4XX of ``buf`` (what pymavlink's ``x25crc(buf).crc`` is), in one call."""
    if _MCRF4XX is not None:
        return int(_MCRF4XX(buf, 0xFFFF))
    return int(mavlink.x25crc(buf).crc)


@dataclass(frozen=True)
class WireType:
    """One pymavlink message class's wire layout: id, CRC extra, payload struct, constructor order -> wire order."""

    cls: type
    msg_id: int
    crc_extra: int
    payload_struct: struct.Struct
    wire_values: Callable[[tuple[Any, ...]], tuple[Any, ...] | list[Any]]
    n_fields: int
    defaults: tuple[Any, ...]                         # the constructor's defaults (MAVLink 2 extension fields)

    def complete(self, fields: tuple[Any, ...]) -> tuple[Any, ...]:
        """Fields given without their trailing extension fields, completed with the constructor's defaults."""
        missing = self.n_fields - len(fields)
        if missing < 0 or missing > len(self.defaults):
            raise TypeError(f"{self.cls.__name__}: {len(fields)} fields given, {self.n_fields} expected")
        return fields + self.defaults[len(self.defaults) - missing:]

    @classmethod
    def of(cls, msg_cls: Any) -> "WireType":
        """The layout of a pymavlink message class (``mavlink.MAVLink_attitude_message``, ...)."""
        names: list[str] = list(msg_cls.fieldnames)
        plan = []                                     # per wire field: (constructor index, values it expands to)
        for j, name in enumerate(msg_cls.ordered_fieldnames):
            k = names.index(name)
            n = msg_cls.array_lengths[j]
            plan.append((k, n if n > 0 and msg_cls.fieldtypes[k] != "char" else 0))
        # one generated expression, e.g. ATTITUDE's ``lambda f: (f[0], f[1], ...)``, SET_ATTITUDE_TARGET's
        # ``lambda f: (f[0], *f[4], f[5], ...)``: the fields in wire order, arrays spread (from pymavlink's tables)
        items = ", ".join(f"*f[{k}]" if n else f"f[{k}]" for k, n in plan)
        wire_values: Callable[[tuple[Any, ...]], Any] = eval(f"lambda f: ({items},)", {})  # noqa: S307
        defaults = tuple(msg_cls.__init__.__defaults__ or ())
        return cls(msg_cls, int(msg_cls.id), int(msg_cls.crc_extra), msg_cls.unpacker, wire_values, len(names),
                   defaults)


class WireMessage(NamedTuple):
    """A message to send: its type and its field values in the pymavlink constructor's order."""

    kind: WireType
    fields: tuple[Any, ...]

    def message(self) -> Any:
        """pymavlink's message object with these fields."""
        return self.kind.cls(*self.fields)


class WirePacker:
    """Packs WireMessages with a pymavlink ``MAVLink`` object's sequence number, ids and signing state."""

    def __init__(self, mav: Any) -> None:
        self.mav = mav
        self._key: bytes | None = None
        self._key_hash: Any = None

    def _keyed(self, key: bytes) -> Any:
        """SHA-256 after the key (kept until the key changes: SETUP_SIGNING can change it), a fresh copy."""
        if key != self._key:
            self._key, self._key_hash = key, hashlib.sha256(key)
        return self._key_hash.copy()

    def pack(self, m: WireMessage) -> bytes:
        """The whole packet, as pymavlink's ``m.message().pack(mav)`` would write it; advances seq (and the
        signing timestamp, when signing) as pymavlink's ``MAVLink.send`` does."""
        kind = m.kind
        mav = self.mav
        fields = m.fields if len(m.fields) == kind.n_fields else kind.complete(m.fields)
        payload = kind.payload_struct.pack(*kind.wire_values(fields))
        payload = payload.rstrip(b"\x00") or payload[:1]          # MAVLink 2: trailing zeros off, one byte kept
        signing = mav.signing
        sign = signing.sign_outgoing
        msg_id = kind.msg_id
        buf = bytearray(_HEADER.pack(_MARKER_V2, len(payload), _IFLAG_SIGNED if sign else 0, 0, mav.seq,
                                     mav.srcSystem, mav.srcComponent, msg_id & 0xFFFF, msg_id >> 16))
        buf += payload
        buf.append(kind.crc_extra)
        crc = crc16(bytes(buf[1:]))
        buf[-1:] = crc.to_bytes(2, "little")
        if sign:
            buf += _SIGN_TAIL.pack(signing.link_id, signing.timestamp)[:7]
            h = self._keyed(signing.secret_key)
            h.update(buf)
            buf += h.digest()[:_SIGNATURE_BYTES]
            signing.timestamp += 1
        mav.seq = (mav.seq + 1) % 256
        mav.total_packets_sent += 1
        mav.total_bytes_sent += len(buf)
        return bytes(buf)
