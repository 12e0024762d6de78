"""Telemetry payload published on ``mavilc/<vehicle>/telemetry/state`` (NED/FRD, SI units).

Time: ``t_s`` is **mission time**, in seconds of simulation time since the plant's last iteration
reset (MAV_CMD_USER_1 restarts it at 0 for every ILC iteration; before the first reset it counts
from boot). It is not MAVLink's ``time_boot_ms``, which counts since the plant booted and never
restarts: ``time_boot_ms / 1000 = t_s + (boot time of the last reset)``. Compare ``t_s`` with the
mission grid (the record's ``t_s``), not with MAVLink timestamps.
"""
from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from protocol.records import RecordSchemaError, decode_json_payload, encode_json_payload, unit_for
from protocol.zenoh_keys import validate_chunk

TELEMETRY_SCHEMA = "mavilc.telemetry.state"
TELEMETRY_UNITS = {"t_s": "s", "position_ned_m": "m", "velocity_ned_m_s": "m/s", "attitude_rpy_rad": "rad",
                   "rotor_omega_rad_s": "rad/s"}
# Setpoint names without a unit suffix, with their unit. "thrust_norm" is the plant's collective
# thrust setpoint normalized to 0..1 of the maximum thrust (SET_ATTITUDE_TARGET's thrust): "1".
SETPOINT_UNITS = {"thrust_norm": "1"}
_FIELDS = ("vehicle_id", "seq", "t_s", "position_ned_m", "velocity_ned_m_s", "attitude_rpy_rad",
           "rotor_omega_rad_s", "setpoint")


def setpoint_unit(name: str) -> str | None:
    """Unit of a setpoint entry: ``SETPOINT_UNITS``, else its name's unit suffix (``roll_rad`` -> rad)."""
    return SETPOINT_UNITS[name] if name in SETPOINT_UNITS else unit_for(name)


def _number(v: Any, what: str) -> float:
    if isinstance(v, bool) or not isinstance(v, numbers.Real):
        raise RecordSchemaError(f"{what} must be a number, got {type(v).__name__} {v!r:.40}")
    out = float(v)
    if not math.isfinite(out):
        raise RecordSchemaError(f"{what} has a non-finite value: {out}")
    return out


def _floats(values: Any, n: int, what: str) -> tuple[float, ...]:
    if isinstance(values, (str, bytes, Mapping)) or not hasattr(values, "__iter__"):
        raise RecordSchemaError(f"{what} must be a list of {n} numbers, got {type(values).__name__}")
    out = tuple(_number(v, what) for v in values)
    if len(out) != n:
        raise RecordSchemaError(f"{what} must hold {n} values, got {len(out)}")
    return out


def _setpoint(values: Any) -> dict[str, float]:
    if not isinstance(values, Mapping):
        raise RecordSchemaError(f"setpoint must be an object of name -> number, got {type(values).__name__}")
    out = {}
    for name, v in values.items():
        if not isinstance(name, str) or setpoint_unit(name) is None:
            raise RecordSchemaError(f"setpoint name {name!r:.40} has no known unit: use a unit suffix "
                                    f"(_rad, _m_s2, ...) or one of {sorted(SETPOINT_UNITS)}")
        out[name] = _number(v, f"setpoint {name!r}")
    return out


@dataclass(frozen=True)
class TelemetrySample:
    """One plant state sample: position/velocity NED, roll/pitch/yaw, rotor speeds, current setpoint.

    ``t_s`` is mission time (restarts at 0 at each iteration reset; see the module docstring).
    ``setpoint`` maps names with a known unit (``roll_rad``, ``specific_thrust_m_s2``, ``north_m``,
    ``thrust_norm`` ...) to finite floats; it is empty before the first setpoint arrives.
    """

    vehicle_id: str
    seq: int
    t_s: float
    position_ned_m: tuple[float, float, float]
    velocity_ned_m_s: tuple[float, float, float]
    attitude_rpy_rad: tuple[float, float, float]
    rotor_omega_rad_s: tuple[float, float, float, float]
    setpoint: dict[str, float]

    def __post_init__(self) -> None:
        try:
            validate_chunk(self.vehicle_id, "vehicle id")
        except ValueError as exc:
            raise RecordSchemaError(str(exc)) from exc
        if isinstance(self.seq, bool) or not isinstance(self.seq, numbers.Integral) or self.seq < 0:
            raise RecordSchemaError(f"seq must be an int >= 0, got {type(self.seq).__name__} {self.seq!r:.40}")
        object.__setattr__(self, "seq", int(self.seq))
        object.__setattr__(self, "t_s", _number(self.t_s, "t_s"))
        object.__setattr__(self, "position_ned_m", _floats(self.position_ned_m, 3, "position_ned_m"))
        object.__setattr__(self, "velocity_ned_m_s", _floats(self.velocity_ned_m_s, 3, "velocity_ned_m_s"))
        object.__setattr__(self, "attitude_rpy_rad", _floats(self.attitude_rpy_rad, 3, "attitude_rpy_rad"))
        object.__setattr__(self, "rotor_omega_rad_s", _floats(self.rotor_omega_rad_s, 4, "rotor_omega_rad_s"))
        object.__setattr__(self, "setpoint", _setpoint(self.setpoint))

    def units(self) -> dict[str, str]:
        """Units of every field, setpoint entries as ``setpoint.<name>`` (the envelope's ``units``)."""
        return {**TELEMETRY_UNITS, **{f"setpoint.{k}": str(setpoint_unit(k)) for k in sorted(self.setpoint)}}

    def line(self) -> str:
        """One human-readable line for ``ilc-gcs watch``."""
        n, e, d = self.position_ned_m
        r, p, y = (math.degrees(a) for a in self.attitude_rpy_rad)
        sp = " ".join(f"{k}={v:.3g}" for k, v in sorted(self.setpoint.items()))
        return (f"{self.vehicle_id} t {self.t_s:8.3f} s  ned {n:+.3f} {e:+.3f} {d:+.3f} m"
                f"  rpy {r:+.2f} {p:+.2f} {y:+.2f} deg  omega {' '.join(f'{w:.1f}' for w in self.rotor_omega_rad_s)}"
                f" rad/s  sp {sp or '-'}")


def encode_telemetry(sample: TelemetrySample) -> bytes:
    """Telemetry sample -> JSON envelope bytes with a CRC32."""
    body = {"vehicle_id": sample.vehicle_id, "seq": sample.seq, "t_s": sample.t_s,
            "position_ned_m": list(sample.position_ned_m), "velocity_ned_m_s": list(sample.velocity_ned_m_s),
            "attitude_rpy_rad": list(sample.attitude_rpy_rad), "rotor_omega_rad_s": list(sample.rotor_omega_rad_s),
            "setpoint": sample.setpoint}
    return encode_json_payload(TELEMETRY_SCHEMA, body, sample.units())


def decode_telemetry(payload: bytes | bytearray | memoryview) -> TelemetrySample:
    """JSON envelope bytes -> telemetry sample; any malformed payload raises a ``RecordError`` subclass."""
    _, body = decode_json_payload(payload, TELEMETRY_SCHEMA)
    missing = [name for name in _FIELDS if name not in body]
    if missing:
        raise RecordSchemaError(f"telemetry body lacks field(s): {', '.join(missing)}")
    unknown = sorted(str(k) for k in set(body) - set(_FIELDS))
    if unknown:
        raise RecordSchemaError(f"telemetry body has unknown field(s): {', '.join(unknown)}")
    return TelemetrySample(**{name: body[name] for name in _FIELDS})
