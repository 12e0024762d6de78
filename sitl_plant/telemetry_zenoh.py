"""Plant telemetry over Zenoh: the latest state, published at a fixed wall-clock rate.

The plant calls ``offer`` / ``offer_state`` from its physics loop; that only swaps a reference
under a lock (no I/O, no encoding), so the plant never blocks on the network. A daemon thread
encodes the newest sample and puts it on ``mavilc/<vehicle>/telemetry/state`` with congestion
control DROP at ``rate_hz``; samples in between are skipped, not queued.
Imports only ``protocol`` and ``zenoh``; the session is opened with ``protocol.zenoh_config``.
"""
from __future__ import annotations

import threading
import time
from dataclasses import asdict, is_dataclass
from typing import Any, Iterable, Mapping

import zenoh

from protocol.records import JSON_ENCODING
from protocol.telemetry import TelemetrySample, encode_telemetry
from protocol.types import AttitudeThrustTarget, VehicleState
from protocol.zenoh_config import undeclare
from protocol.zenoh_keys import telemetry_key, validate_chunk


class TelemetryPublisher:
    """Rate-limited, non-blocking publisher of ``TelemetrySample``s for one vehicle."""

    def __init__(self, session: zenoh.Session, vehicle_id: str, rate_hz: float = 20.0) -> None:
        if not (0.1 <= rate_hz <= 1000.0):
            raise ValueError(f"telemetry rate_hz must be in [0.1, 1000], got {rate_hz}")
        self.vehicle_id = validate_chunk(vehicle_id, "vehicle id")
        self.rate_hz = float(rate_hz)
        self.key = telemetry_key(vehicle_id)
        self._session = session
        self._lock = threading.Lock()
        self._pending: dict[str, Any] | None = None
        self._seq = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._publisher: zenoh.Publisher | None = None
        self.published = 0
        self.errors = 0
        self.last_error = ""

    def start(self) -> "TelemetryPublisher":
        self._publisher = self._session.declare_publisher(
            self.key, encoding=JSON_ENCODING, congestion_control=zenoh.CongestionControl.DROP)
        self._thread = threading.Thread(target=self._run, args=(self._publisher,), name=f"telemetry-{self.vehicle_id}",
                                        daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        undeclare(self._publisher)
        self._thread = self._publisher = None

    def __enter__(self) -> "TelemetryPublisher":
        return self.start()

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def offer(self, t_s: float, position_ned_m: Iterable[float], velocity_ned_m_s: Iterable[float],
              attitude_rpy_rad: Iterable[float], rotor_omega_rad_s: Iterable[float],
              setpoint: Mapping[str, float] | AttitudeThrustTarget | None = None) -> None:
        """Hand over the newest state; O(1), never blocks on I/O. Validation happens when sent."""
        if is_dataclass(setpoint):
            setpoint = asdict(setpoint)
        raw = {"t_s": t_s, "position_ned_m": tuple(position_ned_m), "velocity_ned_m_s": tuple(velocity_ned_m_s),
               "attitude_rpy_rad": tuple(attitude_rpy_rad), "rotor_omega_rad_s": tuple(rotor_omega_rad_s),
               "setpoint": dict(setpoint) if setpoint is not None else {}}
        with self._lock:
            self._pending = raw

    def offer_state(self, state: VehicleState, rotor_omega_rad_s: Iterable[float],
                    setpoint: Mapping[str, float] | AttitudeThrustTarget | None = None) -> None:
        self.offer(state.t_s, state.pos_ned_m(), state.vel_ned_m_s(),
                   (state.roll_rad, state.pitch_rad, state.yaw_rad), rotor_omega_rad_s, setpoint)

    def _take(self) -> dict[str, Any] | None:
        with self._lock:
            raw, self._pending = self._pending, None
        return raw

    def _run(self, publisher: zenoh.Publisher) -> None:
        period = 1.0 / self.rate_hz
        next_t = time.monotonic()
        while not self._stop.is_set():
            raw = self._take()
            if raw is not None:
                try:
                    sample = TelemetrySample(vehicle_id=self.vehicle_id, seq=self._seq, **raw)
                    publisher.put(encode_telemetry(sample))
                    self._seq += 1
                    self.published += 1
                except (ValueError, zenoh.ZError) as exc:      # a bad sample is dropped, the plant goes on
                    self.errors += 1
                    self.last_error = str(exc)
            next_t += period
            delay = next_t - time.monotonic()
            if delay < 0:
                next_t, delay = time.monotonic(), 0.0
            self._stop.wait(delay)
