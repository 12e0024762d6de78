"""Iteration record and JSON payload encoding: bit-exact round trip, every corruption refused."""
from __future__ import annotations

import hashlib
import json
import math
import struct
import zlib

import numpy as np
import pytest

from protocol import zenoh_keys as zk
from protocol.records import (
    IterationRecord,
    RecordCorruptError,
    RecordError,
    RecordSchemaError,
    RecordTruncatedError,
    RecordVersionError,
    _frame,
    _header,
    decode_json_payload,
    decode_record,
    decode_summary,
    encode_json_payload,
    encode_record,
    encode_summary,
)
from protocol.summary import IterationSummary
from protocol.telemetry import TelemetrySample, decode_telemetry, encode_telemetry

INPUTS = ("u1", "ux", "uy", "dux", "duy", "u2", "u3", "u4")


def make_record(k: int = 4, n: int = 501, seed: int = 0, vehicle: str = "quad1", mission: str = "square",
                **kw) -> IterationRecord:
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 10.0, n)
    return IterationRecord(
        vehicle_id=vehicle, mission=mission, k=k, law="pd-pd", gains={"kp1": [0.1, 0.1, 35.0], "kd1": [2.0]},
        schedule={"name": "spd", "s": 0.5, "k_switch": 3}, t_s=t,
        inputs={name: rng.standard_normal(n) * 10 ** rng.uniform(-3, 3) for name in INPUTS},
        errors={"e_x_m": rng.standard_normal(n) * 1e-3, "e_y_m": rng.standard_normal(n), "e_z_m": rng.random(n)},
        summary=IterationSummary(k, 0.1, 0.2, 0.3, 1.0, 2.0, 3.0, 10.0, 0.25),
        mission_params={"name": mission, "duration_s": 10.0, "waypoints_m": [[0, 0, 1], [1, 0, 1]]},
        vehicle_params={"mass_kg": 0.52, "arm_length_m": 0.232}, created_unix_s=1.7e9 + seed, **kw)


def test_round_trip_is_bit_exact() -> None:
    rec = make_record()
    rec.inputs["u1"]  # arrays are read-only copies
    assert not rec.inputs["u1"].flags.writeable
    data = encode_record(rec)
    back = decode_record(data)
    for name in ("vehicle_id", "mission", "k", "law", "gains", "schedule", "mission_params", "vehicle_params",
                 "created_unix_s", "loop", "units", "schema_version"):
        assert getattr(back, name) == getattr(rec, name), name
    assert back.summary == rec.summary
    assert back.t_s.tobytes() == rec.t_s.tobytes()
    for group in ("inputs", "errors"):
        assert list(getattr(back, group)) == list(getattr(rec, group))
        for name, arr in getattr(rec, group).items():
            assert getattr(back, group)[name].tobytes() == arr.tobytes()
    assert encode_record(back) == data
    # 12 channels (t_s, 8 inputs, 3 errors) x 501 samples x 8 bytes, plus a header of a few kB
    assert 12 * 501 * 8 < len(data) < 12 * 501 * 8 + 8192


def test_units_are_filled_from_names_and_required_otherwise() -> None:
    rec = make_record()
    assert rec.units["t_s"] == "s" and rec.units["e_x_m"] == "m" and rec.units["u1"] == "rad^2/s^2"
    assert rec.units["dux"] == "1/s"
    with pytest.raises(RecordSchemaError, match="no unit known for channel 'zeta'"):
        make_record().__class__(**{**_fields(make_record()), "inputs": {"zeta": np.zeros(501)}, "units": {}})
    ok = IterationRecord(**{**_fields(make_record()), "inputs": {"zeta": np.zeros(501)}, "units": {"zeta": "N"}})
    assert decode_record(encode_record(ok)).units["zeta"] == "N"


def _fields(rec: IterationRecord) -> dict:
    return {f: getattr(rec, f) for f in rec.__dataclass_fields__ if f != "units"}


@pytest.mark.parametrize("where", ["prefix_flags", "header", "data_first", "data_last", "digest"])
def test_any_flipped_byte_is_refused(where: str) -> None:
    data = bytearray(encode_record(make_record()))
    head_len = struct.unpack_from("<I", data, 8)[0]
    pos = {"prefix_flags": 6, "header": 16 + head_len // 2, "data_first": 16 + head_len,
           "data_last": len(data) - 33, "digest": len(data) - 1}[where]
    data[pos] ^= 0x40
    with pytest.raises(RecordCorruptError, match="checksum"):
        decode_record(bytes(data))


def test_bad_magic_and_trailing_bytes_are_corrupt() -> None:
    data = encode_record(make_record())
    with pytest.raises(RecordCorruptError, match="magic"):
        decode_record(b"XXXX" + data[4:])
    with pytest.raises(RecordCorruptError, match="trailing"):
        decode_record(data + b"\0")


@pytest.mark.parametrize("keep", [0, 3, 15, 16, 200, -33, -1])
def test_truncated_record_is_refused(keep: int) -> None:
    data = encode_record(make_record())
    with pytest.raises(RecordTruncatedError, match="truncated"):
        decode_record(data[:keep])


def test_unknown_version_is_refused_even_with_a_valid_checksum() -> None:
    header, arrays = _header(make_record())
    data = _frame(header, arrays, version=7)
    with pytest.raises(RecordVersionError, match="schema version 7"):
        decode_record(data)
    with pytest.raises(RecordVersionError):
        IterationRecord(**{**_fields(make_record()), "schema_version": 3})


def _reframe(mutate) -> bytes:  # type: ignore[no-untyped-def]
    header, arrays = _header(make_record())
    mutate(header, arrays)
    return _frame(header, arrays, version=1)


def test_array_length_mismatch_is_refused() -> None:
    def shorten(header: dict, arrays: list) -> None:
        arrays[3] = arrays[3][:-1]
        header["arrays"][3]["length"] = 500
    with pytest.raises(RecordSchemaError, match="do not match the grid of 501"):
        decode_record(_reframe(shorten))


def test_non_finite_value_is_refused_on_decode_and_on_construction() -> None:
    def poison(header: dict, arrays: list) -> None:
        arrays[2] = arrays[2].copy()
        arrays[2][17] = np.nan
    with pytest.raises(RecordSchemaError, match="non-finite value at sample 17"):
        decode_record(_reframe(poison))
    bad = make_record()
    errors = dict(bad.errors)
    errors["e_y_m"] = np.where(np.arange(501) == 5, np.inf, 0.0)
    with pytest.raises(RecordSchemaError, match="non-finite"):
        IterationRecord(**{**_fields(bad), "errors": errors})


def test_content_checks_on_construction() -> None:
    base = _fields(make_record())
    with pytest.raises(RecordSchemaError, match="summary.k=4 differs"):
        IterationRecord(**{**base, "k": 5})
    with pytest.raises(RecordSchemaError, match="strictly increasing"):
        IterationRecord(**{**base, "t_s": np.zeros(501)})
    with pytest.raises(RecordSchemaError, match="vehicle id"):
        IterationRecord(**{**base, "vehicle_id": "a/b"})
    with pytest.raises(RecordSchemaError, match="JSON"):
        IterationRecord(**{**base, "mission_params": {"x": object()}})


def test_summary_payload_round_trip_keeps_non_finite_values() -> None:
    s = IterationSummary(2, math.inf, 0.5, math.nan, 1, 2, 3, 10.0, 0.1, aborted=True, note="diverged")
    v, m, back = decode_summary(encode_summary("quad1", "square", s))
    assert (v, m) == ("quad1", "square")
    assert back.e_x_m == math.inf and math.isnan(back.e_z_m) and back.aborted and back.note == "diverged"
    raw = json.loads(encode_summary("quad1", "square", s))
    assert raw["units"]["e_x_m"] == "m" and raw["version"] == 1


def test_json_payload_checksum_and_version() -> None:
    data = encode_json_payload("x.test", {"a": 1.5}, {"a": "m"})
    assert decode_json_payload(data, "x.test") == (1, {"a": 1.5})
    tampered = data.replace(b"1.5", b"2.5")
    with pytest.raises(RecordCorruptError, match="CRC32"):
        decode_json_payload(tampered, "x.test")
    with pytest.raises(RecordVersionError):
        decode_json_payload(encode_json_payload("x.test", {"a": 1}, {}, version=9), "x.test")
    with pytest.raises(RecordSchemaError, match="expected a y.test"):
        decode_json_payload(data, "y.test")
    with pytest.raises(RecordCorruptError):
        decode_json_payload(b"\xff{", "x.test")


def test_telemetry_round_trip_and_validation() -> None:
    s = TelemetrySample("quad1", 7, 1.25, (1, 2, -3), (0.1, 0, 0), (0.01, -0.02, 1.5), (200, 201, 202, 203),
                        {"roll_rad": 0.01, "specific_thrust_m_s2": 9.81})
    assert decode_telemetry(encode_telemetry(s)) == s
    with pytest.raises(RecordSchemaError, match="4 values"):
        TelemetrySample("quad1", 0, 0.0, (0, 0, 0), (0, 0, 0), (0, 0, 0), (1, 2, 3), {})
    with pytest.raises(RecordSchemaError, match="non-finite"):
        TelemetrySample("quad1", 0, 0.0, (0, 0, math.nan), (0, 0, 0), (0, 0, 0), (1, 2, 3, 4), {})


def test_keys_round_trip_and_reject_unsafe_chunks() -> None:
    for key, expect in [(zk.iteration_key("q1", "sq", 12), ("iteration", "position", 12)),
                        (zk.iteration_key("q1", "sq", 0, "attitude"), ("iteration", "attitude", 0)),
                        (zk.latest_key("q1", "sq"), ("latest", "position", None)),
                        (zk.latest_key("q1", "sq", "attitude"), ("latest", "attitude", None)),
                        (zk.summary_key("q1", "sq"), ("summary", "position", None))]:
        mk = zk.parse_memory_key(key)
        assert (mk.kind, mk.loop, mk.k) == expect and mk.key() == key and (mk.vehicle, mk.mission) == ("q1", "sq")
    for bad in ("", "a/b", "*", "**", "..", ".hidden", "a b", "x" * 65, "a$b"):
        with pytest.raises(zk.InvalidKeyError):
            zk.latest_key(bad, "sq")
    for bad_key in ("mavilc/q1/ilc/sq/iter/01", "mavilc/q1/ilc/sq/iter/-1", "mavilc/q1/ilc/sq/other",
                    "mavilc/q1/telemetry/state", "mavilc/q1/ilc/sq/attitude/summary", "mavilc/../ilc/sq/latest"):
        with pytest.raises(zk.InvalidKeyError):
            zk.parse_memory_key(bad_key)
    assert zk.parse_vehicle_mission("quad2/figure8") == ("quad2", "figure8")
    with pytest.raises(zk.InvalidKeyError):
        zk.parse_vehicle_mission("quad2")


def test_stored_keys_are_prefix_free() -> None:
    keys = [zk.iteration_key("v", "m", 3), zk.latest_key("v", "m"), zk.summary_key("v", "m"),
            zk.iteration_key("v", "m", 3, "attitude"), zk.latest_key("v", "m", "attitude"),
            zk.iteration_key("v", "iter", 3), zk.latest_key("v", "attitude")]
    for a in keys:
        for b in keys:
            assert a == b or not b.startswith(a + "/"), (a, b)


def test_any_record_error_is_a_value_error() -> None:
    assert issubclass(RecordError, ValueError)
    digest = hashlib.sha256(b"").digest()
    with pytest.raises(RecordError):
        decode_record(struct.pack("<4sHHII", b"MVIL", 1, 0, 0, 0) + digest)


def _env(schema: str, body, **over) -> bytes:  # type: ignore[no-untyped-def]
    """An envelope with a correct CRC32 over whatever ``body`` is (so only the content is wrong)."""
    canon = json.dumps(body, sort_keys=True, separators=(",", ":"))
    env = {"schema": schema, "version": 1, "units": {}, "body": body, "crc32": zlib.crc32(canon.encode()), **over}
    return json.dumps(env).encode()


_SUMMARY = json.loads(encode_summary("quad1", "square", IterationSummary(3, 0.1, 0.2, 0.3, 1, 2, 3, 10, 0.2)))["body"]
_TELE = json.loads(encode_telemetry(TelemetrySample("quad1", 7, 1.25, (1, 2, -3), (0.1, 0, 0), (0.01, -0.02, 1.5),
                                                    (200, 201, 202, 203), {"roll_rad": 0.01})))["body"]


def _with(base: dict, path: str, value) -> dict:  # type: ignore[no-untyped-def]
    out = json.loads(json.dumps(base))
    *parents, last = path.split(".")
    d = out
    for p in parents:
        d = d[p]
    if value is _DROP:
        del d[last]
    else:
        d[last] = value
    return out


_DROP = object()
S, T = "mavilc.iteration_summary", "mavilc.telemetry.state"
MALFORMED = [
    # (name, payload, decoder, error class, words the message must contain)
    ("not json", b"not json", "summary", RecordCorruptError, "not JSON"),
    ("deep nesting", b"[" * 100_000 + b"]" * 100_000, "telemetry", RecordCorruptError, "not JSON"),
    ("array envelope", b"[1, 2]", "summary", RecordSchemaError, "JSON object, got list"),
    ("no crc", json.dumps({"schema": S, "version": 1, "body": {}}).encode(), "summary", RecordSchemaError, "crc32"),
    ("NaN token in body", _env(S, _SUMMARY).replace(b'"e_x_m": 0.1', b'"e_x_m": NaN'), "summary",
     RecordSchemaError, "non-finite number NaN"),
    ("Infinity in telemetry", _env(T, _TELE).replace(b'"t_s": 1.25', b'"t_s": Infinity'), "telemetry",
     RecordSchemaError, "non-finite number Infinity"),
    ("version is a list", _env(S, _SUMMARY, version=[1]), "summary", RecordSchemaError, "'version' must be an integer"),
    ("crc is a string", _env(S, _SUMMARY, crc32="0"), "summary", RecordSchemaError, "'crc32' must be an integer"),
    ("body is a list", _env(S, [1, 2]), "summary", RecordSchemaError, "body must be an object, got list"),
    ("summary k is a string", _env(S, _with(_SUMMARY, "summary.k", "x")), "summary", RecordSchemaError,
     "'k' must be an int"),
    ("summary k is a bool", _env(S, _with(_SUMMARY, "summary.k", True)), "summary", RecordSchemaError, "'k'"),
    ("summary e_x_m is a list", _env(S, _with(_SUMMARY, "summary.e_x_m", [1])), "summary", RecordSchemaError,
     "'e_x_m' must be a number"),
    ("summary e_z_m is a bogus string", _env(S, _with(_SUMMARY, "summary.e_z_m", "nanx")), "summary",
     RecordSchemaError, "'e_z_m' must be a number"),
    ("summary aborted is a string", _env(S, _with(_SUMMARY, "summary.aborted", "no")), "summary",
     RecordSchemaError, "'aborted' must be a bool"),
    ("summary note is a number", _env(S, _with(_SUMMARY, "summary.note", 3)), "summary", RecordSchemaError,
     "'note' must be a string"),
    ("summary lacks psi_deg", _env(S, _with(_SUMMARY, "summary.psi_deg", _DROP)), "summary", RecordSchemaError,
     "lacks field(s): psi_deg"),
    ("summary is a list", _env(S, _with(_SUMMARY, "summary", [])), "summary", RecordSchemaError,
     "summary must be an object"),
    ("summary lacks mission", _env(S, _with(_SUMMARY, "mission", _DROP)), "summary", RecordSchemaError,
     "lacks field(s): mission"),
    ("summary vehicle is a number", _env(S, _with(_SUMMARY, "vehicle_id", 5)), "summary", RecordSchemaError,
     "invalid vehicle id"),
    ("setpoint is a list", _env(T, _with(_TELE, "setpoint", [1.0])), "telemetry", RecordSchemaError,
     "setpoint must be an object"),
    ("setpoint is a number", _env(T, _with(_TELE, "setpoint", 3)), "telemetry", RecordSchemaError,
     "setpoint must be an object"),
    ("setpoint value is a string", _env(T, _with(_TELE, "setpoint.roll_rad", "0.1")), "telemetry",
     RecordSchemaError, "setpoint 'roll_rad' must be a number"),
    ("setpoint name without unit", _env(T, _with(_TELE, "setpoint.gain", 1.0)), "telemetry", RecordSchemaError,
     "'gain' has no known unit"),
    ("position is a digit string", _env(T, _with(_TELE, "position_ned_m", "123")), "telemetry", RecordSchemaError,
     "position_ned_m must be a list"),
    ("position has a string", _env(T, _with(_TELE, "position_ned_m", [1, "2", 3])), "telemetry",
     RecordSchemaError, "position_ned_m must be a number"),
    ("t_s is a string", _env(T, _with(_TELE, "t_s", "1.0")), "telemetry", RecordSchemaError, "t_s must be a number"),
    ("seq is a float", _env(T, _with(_TELE, "seq", 1.5)), "telemetry", RecordSchemaError, "seq must be an int"),
    ("seq is negative", _env(T, _with(_TELE, "seq", -1)), "telemetry", RecordSchemaError, "seq must be an int"),
    ("rotor omega has 3", _env(T, _with(_TELE, "rotor_omega_rad_s", [1, 2, 3])), "telemetry", RecordSchemaError,
     "4 values"),
    ("telemetry lacks setpoint", _env(T, _with(_TELE, "setpoint", _DROP)), "telemetry", RecordSchemaError,
     "lacks field(s): setpoint"),
    ("telemetry unknown field", _env(T, _with(_TELE, "extra", 1)), "telemetry", RecordSchemaError,
     "unknown field(s): extra"),
    ("telemetry vehicle is a list", _env(T, _with(_TELE, "vehicle_id", ["q"])), "telemetry", RecordSchemaError,
     "invalid vehicle id"),
    ("summary sent as telemetry", _env(S, _SUMMARY), "telemetry", RecordSchemaError, "expected a mavilc.telemetry"),
]


@pytest.mark.parametrize("name,payload,decoder,exc,words", MALFORMED, ids=[m[0] for m in MALFORMED])
def test_malformed_json_payloads_raise_only_record_errors_naming_the_problem(
        name: str, payload: bytes, decoder: str, exc: type, words: str) -> None:
    decode = decode_summary if decoder == "summary" else decode_telemetry
    with pytest.raises(RecordError) as info:
        decode(payload)
    assert type(info.value) is exc, (name, repr(info.value))
    assert words in str(info.value), (name, str(info.value))


def test_valid_bodies_of_the_malformed_table_decode() -> None:
    """The table's mutations are the only thing wrong: the untouched bodies decode."""
    v, m, s = decode_summary(_env(S, _SUMMARY))
    assert (v, m, s.k, s.e_x_m) == ("quad1", "square", 3, 0.1)
    t = decode_telemetry(_env(T, _TELE))
    assert t.seq == 7 and t.setpoint == {"roll_rad": 0.01}


def test_record_header_with_bad_array_table_types_is_a_schema_error() -> None:
    header, arrays = _header(make_record(k=2))
    for entry_key, value in (("name", ["t_s"]), ("unit", None)):
        h = json.loads(json.dumps(header))
        h["arrays"][1][entry_key] = value
        with pytest.raises(RecordSchemaError, match="string name and unit"):
            decode_record(_frame(h, arrays, 1))
    h = json.loads(json.dumps(header))
    h["summary"]["e_x_m"] = "x"
    with pytest.raises(RecordSchemaError, match="'e_x_m' must be a number"):
        decode_record(_frame(h, arrays, 1))


def test_setpoint_units_accept_thrust_norm_as_dimensionless() -> None:
    s = TelemetrySample("quad1", 0, 0.0, (0, 0, -1), (0, 0, 0), (0, 0, 0), (1, 2, 3, 4),
                        {"roll_rad": 0.1, "thrust_norm": 0.55, "specific_thrust_m_s2": 9.81})
    units = json.loads(encode_telemetry(s))["units"]
    assert units["setpoint.thrust_norm"] == "1" and units["setpoint.roll_rad"] == "rad"
    assert units["setpoint.specific_thrust_m_s2"] == "m/s^2" and units["t_s"] == "s"
    assert decode_telemetry(encode_telemetry(s)).setpoint["thrust_norm"] == 0.55
    with pytest.raises(RecordSchemaError, match="'thrust' has no known unit"):
        TelemetrySample("quad1", 0, 0.0, (0, 0, -1), (0, 0, 0), (0, 0, 0), (1, 2, 3, 4), {"thrust": 0.5})
