"""MAVLink FTP (FILE_TRANSFER_PROTOCOL): the plant has no file system, so every request gets a NAK.

GCSs (MAVProxy, QGroundControl) try a MAVFTP parameter download first; a prompt NAK makes them
fall back to PARAM_REQUEST_LIST at once instead of after their timeouts.
"""
from __future__ import annotations

import struct

OP_NAK = 129
OP_OPEN_FILE_RO = 4
ERR_UNKNOWN_COMMAND = 7
ERR_FILE_NOT_FOUND = 10
_HEADER = struct.Struct("<HBBBBBBI")   # seq, session, opcode, size, req_opcode, burst_complete, padding, offset


def nak_payload(request: bytes) -> list[int] | None:
    """The 251-byte FTP payload answering ``request`` with a NAK, or None if it is too short to parse."""
    if len(request) < _HEADER.size:
        return None
    seq, session, opcode, _size, _req, _burst, _pad, offset = _HEADER.unpack_from(bytes(request))
    if opcode in (OP_NAK, 128):        # never answer an ACK/NAK
        return None
    err = ERR_FILE_NOT_FOUND if opcode in (OP_OPEN_FILE_RO, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15) else ERR_UNKNOWN_COMMAND
    out = _HEADER.pack((seq + 1) & 0xFFFF, session, OP_NAK, 1, opcode, 0, 0, offset) + bytes([err])
    return list(out) + [0] * (251 - len(out))
