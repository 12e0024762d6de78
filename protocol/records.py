"""Payload schemas carried over Zenoh: the iteration record (binary) and small JSON payloads.

Iteration record, schema version 2, all integers little-endian::

    0   4s  magic b"MVIL"
    4   u16 schema version (1 or 2)
    6   u16 flags: bit 0 = signed (version 2 only; version 1 records are always unsigned)
    8   u32 header length H (UTF-8 JSON, space-padded so the data starts 8-byte aligned)
    12  u32 data length D
    16  H   header: identity, law, gains, schedule, summary, parameters, units, array table
    16+H D  arrays: raw float64 little-endian, one after another, in the order of the table
    ..  40  signed only: 8-byte key id (SHA-256(key)[:8]) + HMAC-SHA256(key, every byte before the HMAC)
    ..  32  SHA-256 of every byte before it

The SHA-256 proves integrity; the HMAC with the fleet key (``--memory-key``, the key-file rules
of ``protocol.signing``) proves a key holder wrote it (``verify_record``; docs/zenoh.md says why
HMAC and not Ed25519). A version 1 record reads as ``"unsigned"``.

No pickle: the header is JSON and the arrays are raw IEEE-754 doubles, so any language can read it.
JSON payloads (summary, telemetry) are ``{"schema", "version", "units", "body", "crc32"}`` envelopes
whose CRC32 covers the canonical (sorted, compact) JSON of ``body``.
"""
from __future__ import annotations

import hashlib
import hmac
import json
import math
import re
import struct
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from protocol.json_payloads import (
    JSON_ENCODING,
    SUMMARY_SCHEMA,
    SUMMARY_UNITS,
    _summary_from_json,
    _summary_to_json,
    decode_json_payload,
    decode_summary,
    encode_json_payload,
    encode_summary,
)
from protocol.record_errors import (
    RecordCorruptError,
    RecordError,
    RecordSchemaError,
    RecordSignatureError,
    RecordTruncatedError,
    RecordVersionError,
)
from protocol.summary import IterationSummary
from protocol.zenoh_keys import LOOPS, validate_chunk

__all__ = ["IterationRecord", "encode_record", "decode_record", "unit_for", "KNOWN_UNITS", "RECORD_ENCODING",
           "JSON_ENCODING", "RecordError", "RecordTruncatedError", "RecordCorruptError", "RecordVersionError",
           "RecordSchemaError", "RecordSignatureError", "verify_record", "record_signer", "key_id",
           "encode_json_payload", "decode_json_payload", "encode_summary", "decode_summary",
           "SUMMARY_SCHEMA", "SUMMARY_UNITS"]

RECORD_MAGIC = b"MVIL"
RECORD_SCHEMA_VERSION = 2
KNOWN_RECORD_VERSIONS = frozenset({1, 2})
FLAG_SIGNED = 0x0001
UNSIGNED = "unsigned"
RECORD_ENCODING = "application/x-mavilc-iteration-record"   # Zenoh encoding of record payloads
_PREFIX = struct.Struct("<4sHHII")
_DIGEST_LEN = 32
_KEY_ID_LEN = 8
_SIGNATURE_LEN = _KEY_ID_LEN + 32
_F8 = np.dtype("<f8")

# Default units, used only when a producer gives none (decoding always uses the units in the record).
# ux, uy (eq. 4.79) are dimensionless direction components, dux, duy their time derivatives.
# u1..u4 default to the thesis model's units: u1 a sum of Omega^2 (eq. 4.77, ERRATA item 6), u2, u3
# in N and u4 in rad^2/s^2 (torque = (l u2, l u3, d u4), ERRATA item 5; sitl_plant/attitude_law.py).
# A producer whose channel means something else must say so: the ground station's u1 is specific
# thrust (m/s^2, hover = g, the thesis's (b/m) u1) and its records carry explicit units for every
# channel (ilc_gcs.memory.sync.CHANNEL_UNITS).
KNOWN_UNITS = {"t_s": "s", "u1": "rad^2/s^2", "u2": "N", "u3": "N", "u4": "rad^2/s^2",
               "ux": "1", "uy": "1", "dux": "1/s", "duy": "1/s"}
_SUFFIX_UNITS = (("_rad_s", "rad/s"), ("_m_s2", "m/s^2"), ("_m_s", "m/s"), ("_deg", "deg"), ("_rad", "rad"),
                 ("_nm", "N m"), ("_n", "N"), ("_m", "m"), ("_s", "s"))


def unit_for(name: str) -> str | None:
    """Unit of a channel from the known table or from its name's unit suffix (``e_x_m`` -> m)."""
    if name in KNOWN_UNITS:
        return KNOWN_UNITS[name]
    for suffix, unit in _SUFFIX_UNITS:
        if name.endswith(suffix):
            return unit
    return None


_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]{0,63}")


def _check_json(value: Any, what: str) -> None:
    try:
        json.dumps(value, allow_nan=False, sort_keys=True)
    except (TypeError, ValueError) as exc:
        raise RecordSchemaError(f"{what} must be JSON data with finite numbers: {exc}") from exc


def _as_array(values: Any, what: str) -> NDArray[np.float64]:
    try:
        arr = np.array(values, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise RecordSchemaError(f"{what} is not a float array: {exc}") from exc
    if arr.ndim != 1:
        raise RecordSchemaError(f"{what} must be 1-D, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.flatnonzero(~np.isfinite(arr))[0])
        raise RecordSchemaError(f"{what} has a non-finite value at sample {bad}: {arr[bad]!r}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class IterationRecord:
    """What one completed ILC iteration leaves behind: enough to resume or warm-start from it.

    ``inputs`` are the learned feed-forward inputs (eq. 4.79 virtual inputs u1, ux, uy, dux, duy,
    u2..u4, or the attitude law's eq. 4.78 inputs) and ``errors`` the tracking errors, each a float64
    array on the grid ``t_s``. ``units`` maps every array name to its unit; names in ``KNOWN_UNITS``
    or with a unit suffix are filled in automatically when not given (the ground station gives all
    of them: its u1 is m/s^2, not the thesis default).
    """

    vehicle_id: str
    mission: str
    k: int
    law: str
    gains: dict[str, list[float]]
    schedule: dict[str, Any]
    t_s: NDArray[np.float64]
    inputs: dict[str, NDArray[np.float64]]
    errors: dict[str, NDArray[np.float64]]
    summary: IterationSummary
    mission_params: dict[str, Any]
    vehicle_params: dict[str, Any]
    created_unix_s: float = field(default_factory=time.time)
    loop: str = "position"
    units: dict[str, str] = field(default_factory=dict)
    schema_version: int = RECORD_SCHEMA_VERSION

    def __post_init__(self) -> None:
        try:
            validate_chunk(self.vehicle_id, "vehicle id")
            validate_chunk(self.mission, "mission name")
        except ValueError as exc:
            raise RecordSchemaError(str(exc)) from exc
        if self.schema_version not in KNOWN_RECORD_VERSIONS:
            raise RecordVersionError(f"unknown record schema version {self.schema_version}")
        if not isinstance(self.k, int) or isinstance(self.k, bool) or self.k < 0:
            raise RecordSchemaError(f"k must be an int >= 0, got {self.k!r}")
        if self.loop not in LOOPS:
            raise RecordSchemaError(f"loop must be one of {LOOPS}, got {self.loop!r}")
        if not isinstance(self.law, str) or not self.law:
            raise RecordSchemaError("law must be a non-empty string")
        if not isinstance(self.summary, IterationSummary):
            raise RecordSchemaError("summary must be an IterationSummary")
        if self.summary.k != self.k:
            raise RecordSchemaError(f"summary.k={self.summary.k} differs from record k={self.k}")
        if not isinstance(self.created_unix_s, (int, float)) or not math.isfinite(self.created_unix_s):
            raise RecordSchemaError(f"created_unix_s must be a finite number, got {self.created_unix_s!r}")
        gains = {}
        for name, g in dict(self.gains).items():
            gains[str(name)] = [float(x) for x in _as_array(np.atleast_1d(g), f"gain {name!r}")]
        object.__setattr__(self, "gains", gains)
        for what in ("schedule", "mission_params", "vehicle_params"):
            value = getattr(self, what)
            if not isinstance(value, dict):
                raise RecordSchemaError(f"{what} must be a dict, got {type(value).__name__}")
            _check_json(value, what)
        t = _as_array(self.t_s, "t_s")
        if t.size < 1:
            raise RecordSchemaError("t_s must hold at least one sample")
        if t.size > 1 and not np.all(np.diff(t) > 0):
            raise RecordSchemaError("t_s must be strictly increasing")
        object.__setattr__(self, "t_s", t)
        units = dict(self.units)
        for group in ("inputs", "errors"):
            arrays = {}
            for name, values in dict(getattr(self, group)).items():
                if not isinstance(name, str) or not _NAME.fullmatch(name) or name == "t_s":
                    raise RecordSchemaError(f"{group} channel name {name!r} is not a valid identifier")
                arr = _as_array(values, f"{group}[{name!r}]")
                if arr.size != t.size:
                    raise RecordSchemaError(f"{group}[{name!r}] has {arr.size} samples, the grid t_s has {t.size}")
                arrays[name] = arr
            object.__setattr__(self, group, arrays)
        overlap = sorted(set(self.inputs) & set(self.errors))
        if overlap:
            raise RecordSchemaError(f"channel name(s) in both inputs and errors: {', '.join(overlap)}")
        for name in ("t_s", *self.inputs, *self.errors):
            if name not in units:
                unit = unit_for(name)
                if unit is None:
                    raise RecordSchemaError(f"no unit known for channel {name!r}: pass it in units")
                units[name] = unit
        extra = sorted(set(units) - {"t_s", *self.inputs, *self.errors})
        if extra:
            raise RecordSchemaError(f"units given for unknown channel(s): {', '.join(extra)}")
        object.__setattr__(self, "units", units)

    @property
    def n_samples(self) -> int:
        return int(self.t_s.size)


def _header(record: IterationRecord) -> tuple[dict[str, Any], list[NDArray[np.float64]]]:
    table, arrays, offset = [], [], 0
    for group, name, arr in [("grid", "t_s", record.t_s),
                             *[("inputs", n, a) for n, a in record.inputs.items()],
                             *[("errors", n, a) for n, a in record.errors.items()]]:
        nbytes = arr.size * _F8.itemsize
        table.append({"group": group, "name": name, "unit": record.units[name], "dtype": "<f8",
                      "offset": offset, "length": int(arr.size)})
        arrays.append(arr)
        offset += nbytes
    header = {
        "kind": "mavilc.iteration_record", "vehicle_id": record.vehicle_id, "mission": record.mission,
        "loop": record.loop, "k": record.k, "law": record.law, "gains": record.gains,
        "schedule": record.schedule, "summary": _summary_to_json(record.summary),
        "mission_params": record.mission_params, "vehicle_params": record.vehicle_params,
        "created_unix_s": float(record.created_unix_s), "n_samples": record.n_samples, "arrays": table,
    }
    return header, arrays


def key_id(key: bytes) -> bytes:
    """The 8-byte id of a fleet key a signed record names (SHA-256 of the key, truncated): says which
    key signed it without revealing the key."""
    return hashlib.sha256(key).digest()[:_KEY_ID_LEN]


def _frame(header: dict[str, Any], arrays: list[NDArray[np.float64]], version: int, key: bytes | None = None) -> bytes:
    head = json.dumps(header, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()
    head += b" " * (-(len(head) + _PREFIX.size) % 8)
    data = b"".join(np.ascontiguousarray(a, dtype=_F8).tobytes() for a in arrays)
    flags = 0 if key is None else FLAG_SIGNED
    body = _PREFIX.pack(RECORD_MAGIC, version, flags, len(head), len(data)) + head + data
    if key is not None:
        body += key_id(key)
        body += hmac.new(key, body, hashlib.sha256).digest()
    return body + hashlib.sha256(body).digest()


def encode_record(record: IterationRecord, key: bytes | None = None) -> bytes:
    """Serialize a record (deterministic: the same record and key always give the same bytes);
    with a fleet ``key``, signed (HMAC-SHA256, schema version 2)."""
    if key is not None and record.schema_version < 2:
        raise RecordVersionError("a version 1 record cannot be signed: re-create it with schema_version 2")
    header, arrays = _header(record)
    return _frame(header, arrays, record.schema_version, key)


def _split(buf: bytes) -> tuple[bytes, bytes | None, int, int]:
    """Check framing and SHA-256: (bytes the HMAC covers, the 40-byte signature block or None, H, D)."""
    if len(buf) < _PREFIX.size:
        raise RecordTruncatedError(f"record truncated: {len(buf)} bytes, the fixed prefix alone is {_PREFIX.size}")
    magic, version, flags, head_len, data_len = _PREFIX.unpack_from(buf)
    if magic != RECORD_MAGIC:
        raise RecordCorruptError(f"not an iteration record: magic {magic!r}, expected {RECORD_MAGIC!r}")
    signed = version >= 2 and bool(flags & FLAG_SIGNED)
    end = _PREFIX.size + head_len + data_len
    total = end + (_SIGNATURE_LEN if signed else 0) + _DIGEST_LEN
    if len(buf) < total:
        raise RecordTruncatedError(f"record truncated: {len(buf)} of {total} bytes")
    if len(buf) > total:
        raise RecordCorruptError(f"record corrupt: {len(buf) - total} trailing bytes after the checksum")
    if hashlib.sha256(buf[:-_DIGEST_LEN]).digest() != buf[-_DIGEST_LEN:]:
        raise RecordCorruptError("record corrupt: SHA-256 checksum mismatch")
    if version not in KNOWN_RECORD_VERSIONS:
        raise RecordVersionError(
            f"record has schema version {version}; this build reads {sorted(KNOWN_RECORD_VERSIONS)}")
    if version >= 2 and flags & ~FLAG_SIGNED:
        raise RecordCorruptError(f"record corrupt: unknown flags {flags:#06x}")
    return buf[:end], (buf[end:end + _SIGNATURE_LEN] if signed else None), head_len, data_len


def record_signer(payload: bytes | bytearray | memoryview) -> str:
    """``"unsigned"``, or ``"hmac-sha256 key <id hex>"`` (framing and SHA-256 checked, not the HMAC)."""
    _, signature, _, _ = _split(bytes(payload))
    return UNSIGNED if signature is None else f"hmac-sha256 key {signature[:_KEY_ID_LEN].hex()}"


def verify_record(payload: bytes | bytearray | memoryview, key: bytes) -> IterationRecord:
    """Decode a record and check it was signed with the fleet ``key``; ``RecordSignatureError`` if it is
    unsigned, names another key, or its HMAC does not verify (forged or altered)."""
    buf = bytes(payload)
    body, signature, _, _ = _split(buf)
    if signature is None:
        raise RecordSignatureError("record is unsigned; --memory-key accepts only records signed with the fleet key")
    if signature[:_KEY_ID_LEN] != key_id(key):
        raise RecordSignatureError(f"record is signed with another key (key id {signature[:_KEY_ID_LEN].hex()}, "
                                   f"the fleet key's is {key_id(key).hex()})")
    expected = hmac.new(key, body + signature[:_KEY_ID_LEN], hashlib.sha256).digest()
    if not hmac.compare_digest(expected, signature[_KEY_ID_LEN:]):
        raise RecordSignatureError("record signature does not verify: forged or altered")
    return decode_record(buf)


def _field(header: dict[str, Any], name: str, kind: type | tuple[type, ...]) -> Any:
    if name not in header:
        raise RecordSchemaError(f"record header lacks field {name!r}")
    value = header[name]
    if not isinstance(value, kind):
        raise RecordSchemaError(f"record header field {name!r} has type {type(value).__name__}")
    return value


def decode_record(payload: bytes | bytearray | memoryview) -> IterationRecord:
    """Parse and fully validate a record; raise a ``RecordError`` subclass, never return bad data."""
    buf = bytes(payload)
    body, _, head_len, _ = _split(buf)
    version = _PREFIX.unpack_from(buf)[1]
    try:
        header = json.loads(body[_PREFIX.size:_PREFIX.size + head_len])
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise RecordSchemaError(f"record header is not JSON: {exc}") from exc
    if not isinstance(header, dict) or header.get("kind") != "mavilc.iteration_record":
        raise RecordSchemaError("record header is not a mavilc.iteration_record")
    data = memoryview(body)[_PREFIX.size + head_len:]
    n = _field(header, "n_samples", int)
    if isinstance(n, bool) or n < 1:
        raise RecordSchemaError(f"record header field 'n_samples' must be an int >= 1, got {n!r}")
    groups: dict[str, dict[str, NDArray[np.float64]]] = {"grid": {}, "inputs": {}, "errors": {}}
    units: dict[str, str] = {}
    offset = 0
    for entry in _field(header, "arrays", list):
        if not isinstance(entry, dict) or entry.get("dtype") != "<f8" or entry.get("group") not in groups:
            raise RecordSchemaError(f"bad array table entry {entry!r}")
        name, length, unit = entry.get("name"), entry.get("length"), entry.get("unit")
        if not isinstance(name, str) or not isinstance(unit, str):
            raise RecordSchemaError(f"array table entry needs a string name and unit, got {entry!r:.120}")
        if entry.get("offset") != offset or length != n:
            raise RecordSchemaError(f"array {name!r}: length {length} / offset {entry.get('offset')} "
                                    f"do not match the grid of {n} samples at offset {offset}")
        end = offset + n * _F8.itemsize
        if end > len(data):
            raise RecordSchemaError(f"array {name!r} runs past the data section")
        groups[entry["group"]][name] = np.frombuffer(data[offset:end], dtype=_F8).copy()
        units[name] = unit
        offset = end
    if offset != len(data):
        raise RecordSchemaError(f"{len(data) - offset} unexplained bytes in the data section")
    if list(groups["grid"]) != ["t_s"]:
        raise RecordSchemaError("record must hold exactly one grid array, t_s")
    try:
        return IterationRecord(
            vehicle_id=_field(header, "vehicle_id", str), mission=_field(header, "mission", str),
            k=_field(header, "k", int), law=_field(header, "law", str), gains=_field(header, "gains", dict),
            schedule=_field(header, "schedule", dict), t_s=groups["grid"]["t_s"], inputs=groups["inputs"],
            errors=groups["errors"], summary=_summary_from_json(_field(header, "summary", dict)),
            mission_params=_field(header, "mission_params", dict),
            vehicle_params=_field(header, "vehicle_params", dict),
            created_unix_s=float(_field(header, "created_unix_s", (int, float))),
            loop=_field(header, "loop", str), units=units, schema_version=version,
        )
    except RecordError:
        raise
    except (TypeError, ValueError) as exc:
        raise RecordSchemaError(f"record content invalid: {exc}") from exc


