"""Telemetry payload published on ``mavilc/<vehicle>/telemetry/state`` (NED/FRD, SI units)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from protocol.records import RecordSchemaError, decode_json_payload, encode_json_payload
from protocol.zenoh_keys import validate_chunk

TELEMETRY_SCHEMA = "mavilc.telemetry.state"
TELEMETRY_UNITS = {"t_s": "s", "position_ned_m": "m", "velocity_ned_m_s": "m/s", "attitude_rpy_rad": "rad",
                   "rotor_omega_rad_s": "rad/s", "setpoint": "per name suffix"}


def _floats(values: Any, n: int | None, what: str) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in values)
    except (TypeError, ValueError) as exc:
        raise RecordSchemaError(f"{what} must be numbers: {exc}") from exc
    if n is not None and len(out) != n:
        raise RecordSchemaError(f"{what} must hold {n} values, got {len(out)}")
    if not all(math.isfinite(v) for v in out):
        raise RecordSchemaError(f"{what} has a non-finite value: {out}")
    return out


@dataclass(frozen=True)
class TelemetrySample:
    """One plant state sample: position/velocity NED, roll/pitch/yaw, rotor speeds, current setpoint.

    ``setpoint`` maps unit-suffixed names (``roll_rad``, ``specific_thrust_m_s2``, ``north_m`` ...)
    to finite floats; it is empty before the first setpoint arrives.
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
        object.__setattr__(self, "t_s", _floats([self.t_s], 1, "t_s")[0])
        object.__setattr__(self, "position_ned_m", _floats(self.position_ned_m, 3, "position_ned_m"))
        object.__setattr__(self, "velocity_ned_m_s", _floats(self.velocity_ned_m_s, 3, "velocity_ned_m_s"))
        object.__setattr__(self, "attitude_rpy_rad", _floats(self.attitude_rpy_rad, 3, "attitude_rpy_rad"))
        object.__setattr__(self, "rotor_omega_rad_s", _floats(self.rotor_omega_rad_s, 4, "rotor_omega_rad_s"))
        names = [str(k) for k in self.setpoint]
        object.__setattr__(self, "setpoint", dict(zip(names, _floats(self.setpoint.values(), None, "setpoint"))))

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
    return encode_json_payload(TELEMETRY_SCHEMA, body, TELEMETRY_UNITS)


def decode_telemetry(payload: bytes | bytearray | memoryview) -> TelemetrySample:
    """JSON envelope bytes -> telemetry sample; raises RecordError when corrupt or of another schema."""
    _, body = decode_json_payload(payload, TELEMETRY_SCHEMA)
    try:
        return TelemetrySample(**body)
    except TypeError as exc:
        raise RecordSchemaError(f"telemetry body invalid: {exc}") from exc
