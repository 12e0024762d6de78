"""The plant's optional Zenoh side: state telemetry on ``mavilc/<vehicle>/telemetry/state`` and,
with ``--learn-attitude``, its attitude memory on ``mavilc/<vehicle>/ilc/<mission>/attitude/...``.

Off unless a Zenoh endpoint or config is given (with multicast scouting off, a peer nobody
knows the address of would publish to no one). The session comes from ``protocol.zenoh_config``,
as the ground station's does; the plant listens nowhere unless told to. The vehicle id defaults
to ``sys<sysid>``, the same default the ground station uses for its memory keys.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import zenoh

from protocol.memory_key import load_memory_key
from protocol.records import RECORD_ENCODING, IterationRecord, encode_record
from protocol.zenoh_config import NO_LISTENER, ZenohOptions, open_session
from protocol.zenoh_keys import iteration_key, latest_key, validate_chunk
from sitl_plant.telemetry_zenoh import TelemetryPublisher

if TYPE_CHECKING:
    from sitl_plant.vehicle import Vehicle


@dataclass(frozen=True)
class PlantZenohOptions:
    """``--zenoh-*`` (None: no Zenoh), ``--vehicle-id``, ``--telemetry-hz``, ``--learn-mission``."""

    session: ZenohOptions | None = None
    vehicle_id: str | None = None
    telemetry_hz: float = 20.0
    learn_mission: str = "mission"       # the mission name of the attitude-memory keys
    memory_key_path: Path | None = None  # --memory-key: sign the attitude records with the fleet key

    @classmethod
    def from_session(cls, session: ZenohOptions, vehicle_id: str | None, telemetry_hz: float,
                     learn_mission: str, memory_key_path: Path | None = None) -> "PlantZenohOptions":
        """Zenoh on only if an endpoint or config was given; no listener unless one was."""
        on = replace(session, listen=session.listen or NO_LISTENER) if session.explicit else None
        return cls(on, vehicle_id, telemetry_hz, learn_mission, memory_key_path)

    @property
    def enabled(self) -> bool:
        """True when the plant opens a Zenoh session."""
        return self.session is not None

    def vehicle_name(self, sysid: int) -> str:
        """The vehicle id of the keys: ``--vehicle-id`` or ``sys<sysid>``."""
        return self.vehicle_id or f"sys{sysid}"


class PlantTelemetry:
    """Owns the plant's Zenoh session: state telemetry (``offer`` never blocks) and, with
    ``--learn-attitude``, one attitude-memory record per committed iteration."""

    def __init__(self, options: PlantZenohOptions, sysid: int) -> None:
        if options.session is None:
            raise ValueError("PlantTelemetry needs Zenoh options: --zenoh-connect, --zenoh-listen or --zenoh-config")
        self.vehicle_id = validate_chunk(options.vehicle_name(sysid), "vehicle id")
        self.mission = validate_chunk(options.learn_mission, "mission name")
        self._fleet_key = load_memory_key(options.memory_key_path)
        self._opened = open_session(options.session)
        self.publisher = TelemetryPublisher(self._opened.session, self.vehicle_id, options.telemetry_hz).start()

    def put_record(self, record: IterationRecord) -> None:
        """Put ``.../<mission>/attitude/iter/<k>`` then ``.../attitude/latest`` (what a store keeps), signed
        with the fleet key if one was given."""
        payload = encode_record(record, self._fleet_key)
        for key in (iteration_key(record.vehicle_id, record.mission, record.k, record.loop),
                    latest_key(record.vehicle_id, record.mission, record.loop)):
            self._opened.session.put(key, payload, encoding=RECORD_ENCODING,
                                     congestion_control=zenoh.CongestionControl.BLOCK)

    def offer(self, vehicle: Vehicle) -> None:
        """Hand the vehicle's newest state and tracked setpoint to the publisher thread."""
        sp = vehicle.setpoint
        setpoint = {"roll_rad": sp.roll_rad, "pitch_rad": sp.pitch_rad, "yaw_rad": sp.yaw_rad,
                    "thrust_norm": sp.thrust_norm}
        self.publisher.offer_state(vehicle.plant.vehicle_state(), vehicle.rotor_omega_rad_s(), setpoint)

    def close(self) -> None:
        """Stop the publisher, close the session."""
        self.publisher.close()
        self._opened.close()
