"""JSON payloads over Zenoh (iteration summary, telemetry): ``{"schema", "version", "units", "body",
"crc32"}`` envelopes whose CRC32 covers the canonical (sorted, compact) JSON of ``body``."""
from __future__ import annotations

import json
import math
import zlib
from dataclasses import fields
from typing import Any

from protocol.record_errors import RecordCorruptError, RecordSchemaError, RecordVersionError
from protocol.summary import IterationSummary
from protocol.zenoh_keys import validate_chunk

JSON_ENCODING = "application/json"


def _summary_to_json(s: IterationSummary) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for f in fields(s):
        v = getattr(s, f.name)
        out[f.name] = repr(float(v)) if isinstance(v, float) and not math.isfinite(v) else v
    return out


_NON_FINITE = {"nan": math.nan, "inf": math.inf, "-inf": -math.inf}
# optional observations (ground truth, saturation): absent or null in records written before them
_SUMMARY_OPTIONAL = ("true_max_position_error_m", "saturated_fraction")
_SUMMARY_FLOATS = tuple(f.name for f in fields(IterationSummary)
                        if f.name not in ("k", "aborted", "note", *_SUMMARY_OPTIONAL))


def _summary_float(name: str, v: Any) -> float:
    if isinstance(v, str) and v in _NON_FINITE:
        return _NON_FINITE[v]
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise RecordSchemaError(f"summary field {name!r} must be a number (or \"nan\", \"inf\", \"-inf\"), "
                                f"got {type(v).__name__} {v!r:.40}")
    return float(v)


def _summary_from_json(d: Any) -> IterationSummary:
    """Check every field's type (k int, the Table 5-1 maxima numbers, aborted bool, note str)."""
    if not isinstance(d, dict):
        raise RecordSchemaError(f"summary must be an object, got {type(d).__name__}")
    names = {f.name for f in fields(IterationSummary)}
    unknown = sorted(str(k) for k in set(d) - names)
    if unknown:
        raise RecordSchemaError(f"summary has unknown field(s): {', '.join(unknown)}")
    missing = [f.name for f in fields(IterationSummary) if f.name not in d and f.name not in _SUMMARY_OPTIONAL]
    if missing:
        raise RecordSchemaError(f"summary lacks field(s): {', '.join(missing)}")
    k = d["k"]
    if isinstance(k, bool) or not isinstance(k, int) or k < 0:
        raise RecordSchemaError(f"summary field 'k' must be an int >= 0, got {type(k).__name__} {k!r:.40}")
    aborted, note = d["aborted"], d["note"]
    if not isinstance(aborted, bool):
        raise RecordSchemaError(f"summary field 'aborted' must be a bool, got {type(aborted).__name__}")
    if not isinstance(note, str):
        raise RecordSchemaError(f"summary field 'note' must be a string, got {type(note).__name__}")
    given = {n: d[n] for n in _SUMMARY_OPTIONAL if n in d}              # absent: not observed
    optional = {n: None if n not in given or given[n] is None else _summary_float(n, given[n])
                for n in _SUMMARY_OPTIONAL}
    values: dict[str, Any] = {"k": k, "aborted": aborted, "note": note, **optional,
                              **{n: _summary_float(n, d[n]) for n in _SUMMARY_FLOATS}}
    return IterationSummary(**values)


def _canonical(body: Any, what: str) -> str:
    try:
        return json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False)
    except (TypeError, ValueError, RecursionError) as exc:
        raise RecordSchemaError(f"{what} must be JSON data with finite numbers: {exc}") from exc


def _reject_constant(name: str) -> Any:
    raise RecordSchemaError(f"non-finite number {name} (JSON allows only finite numbers)")


def encode_json_payload(schema: str, body: dict[str, Any], units: dict[str, str], version: int = 1) -> bytes:
    """A versioned JSON envelope with a CRC32 over the canonical JSON of ``body``."""
    canon = _canonical(body, f"{schema} body")
    env = {"schema": schema, "version": version, "units": units, "body": body,
           "crc32": zlib.crc32(canon.encode()) & 0xFFFFFFFF}
    return _canonical(env, f"{schema} envelope").encode()


def decode_json_payload(payload: bytes | bytearray | memoryview, schema: str,
                        known_versions: frozenset[int] = frozenset({1})) -> tuple[int, dict[str, Any]]:
    """Check an envelope's schema name, version and CRC32; return (version, body).

    Any malformed payload (not JSON, NaN/Infinity tokens, wrong field types, a non-object body)
    raises a ``RecordError`` subclass naming the problem, never another exception.
    """
    try:
        env = json.loads(bytes(payload), parse_constant=_reject_constant)
    except RecordSchemaError as exc:
        raise RecordSchemaError(f"{schema} payload holds a {exc}") from exc
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise RecordCorruptError(f"{schema} payload is not JSON: {exc}") from exc
    if not isinstance(env, dict):
        raise RecordSchemaError(f"{schema} payload must be a JSON object, got {type(env).__name__}")
    missing = [name for name in ("schema", "version", "body", "crc32") if name not in env]
    if missing:
        raise RecordSchemaError(f"{schema} payload lacks envelope field(s): {', '.join(missing)}")
    if env["schema"] != schema:
        raise RecordSchemaError(f"expected a {schema} payload, got {env['schema']!r:.60}")
    for name in ("version", "crc32"):
        if isinstance(env[name], bool) or not isinstance(env[name], int):
            raise RecordSchemaError(f"{schema} envelope field {name!r} must be an integer, "
                                    f"got {type(env[name]).__name__}")
    canon = _canonical(env["body"], f"{schema} body")
    if zlib.crc32(canon.encode()) & 0xFFFFFFFF != env["crc32"]:
        raise RecordCorruptError(f"{schema} payload corrupt: CRC32 mismatch")
    if env["version"] not in known_versions:
        raise RecordVersionError(f"{schema} payload has version {env['version']}; known {sorted(known_versions)}")
    if not isinstance(env["body"], dict):
        raise RecordSchemaError(f"{schema} body must be an object, got {type(env['body']).__name__}")
    return int(env["version"]), env["body"]


SUMMARY_SCHEMA = "mavilc.iteration_summary"
SUMMARY_UNITS = {"e_x_m": "m", "e_y_m": "m", "e_z_m": "m", "phi_deg": "deg", "theta_deg": "deg",
                 "psi_deg": "deg", "sim_time_s": "s", "wall_time_s": "s"}


def encode_summary(vehicle_id: str, mission: str, summary: IterationSummary) -> bytes:
    """The JSON published on ``mavilc/<vehicle>/ilc/<mission>/summary`` after each iteration."""
    body = {"vehicle_id": validate_chunk(vehicle_id, "vehicle id"), "mission": validate_chunk(mission, "mission name"),
            "summary": _summary_to_json(summary)}
    return encode_json_payload(SUMMARY_SCHEMA, body, SUMMARY_UNITS)


def decode_summary(payload: bytes | bytearray | memoryview) -> tuple[str, str, IterationSummary]:
    """Decode and check a summary envelope (schema, version, CRC32, field types); raises RecordError."""
    _, body = decode_json_payload(payload, SUMMARY_SCHEMA)
    missing = [name for name in ("vehicle_id", "mission", "summary") if name not in body]
    if missing:
        raise RecordSchemaError(f"summary payload lacks field(s): {', '.join(missing)}")
    unknown = sorted(str(k) for k in set(body) - {"vehicle_id", "mission", "summary"})
    if unknown:
        raise RecordSchemaError(f"summary payload has unknown field(s): {', '.join(unknown)}")
    try:
        vehicle = validate_chunk(body["vehicle_id"], "vehicle id")
        mission = validate_chunk(body["mission"], "mission name")
    except ValueError as exc:
        raise RecordSchemaError(f"summary payload: {exc}") from exc
    return vehicle, mission, _summary_from_json(body["summary"])
