"""The plant's optional Zenoh side: state telemetry on ``mavilc/<vehicle>/telemetry/state`` and,
with ``--learn-attitude``, its attitude memory on ``mavilc/<vehicle>/ilc/<mission>/attitude/...``.

Off unless a Zenoh endpoint or config is given (with multicast scouting off, a peer nobody
knows the address of would publish to no one). The vehicle id defaults to ``sys<sysid>``, the
same default the ground station uses for its memory keys.
"""
from __future__ import annotations

from dataclasses import dataclass

import math

import numpy as np
import zenoh

from ilc_gcs.learning.memory import IterationMemory
from protocol.records import RECORD_ENCODING, IterationRecord, encode_record
from protocol.summary import IterationSummary
from protocol.zenoh_keys import iteration_key, latest_key, validate_chunk
from sitl_plant.telemetry_zenoh import TelemetryPublisher, plant_zenoh_config


@dataclass(frozen=True)
class ZenohOptions:
    """``--zenoh-connect``, ``--zenoh-listen``, ``--zenoh-config``, ``--vehicle-id``, ``--telemetry-hz``."""

    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    config_file: str | None = None
    vehicle_id: str | None = None
    telemetry_hz: float = 20.0
    learn_mission: str = "mission"       # the mission name of the attitude-memory keys

    @property
    def enabled(self) -> bool:
        return bool(self.connect or self.listen or self.config_file)

    def vehicle_name(self, sysid: int) -> str:
        return self.vehicle_id or f"sys{sysid}"


def attitude_record(vehicle_id: str, mission: str, memory: IterationMemory,
                    gains: dict[str, list[float]]) -> IterationRecord:
    """The plant's attitude memory after iteration k (eq. 4.78 on u2..u4) as an iteration record:
    stored inputs u2, u3 (N) and u4 (rad^2/s^2), the angle and angle-rate errors it learned from."""
    names = ("phi", "theta", "psi")
    errors = {f"e_{n}_rad": memory.e[:, j] for j, n in enumerate(names)}
    errors.update({f"de_{n}_rad_s": memory.de[:, j] for j, n in enumerate(names)})
    peak_deg = [float(np.degrees(np.max(np.abs(memory.e[:, j])))) for j in range(3)]
    summary = IterationSummary(memory.k, math.nan, math.nan, math.nan, *peak_deg,
                               sim_time_s=float(memory.t_s[-1]), wall_time_s=0.0)
    return IterationRecord(
        vehicle_id=vehicle_id, mission=mission, k=memory.k, law="pd_on", gains=gains,
        schedule={"name": "const", "factor": memory.schedule_factor}, t_s=memory.t_s,
        inputs={ch: memory.u[:, j] for j, ch in enumerate(memory.channels)}, errors=errors, summary=summary,
        mission_params={"source": "sitl-plant --learn-attitude"}, vehicle_params={"loop": "attitude, eq. 4.78"},
        loop="attitude")


class PlantTelemetry:
    """Owns the plant's Zenoh session: state telemetry (``offer`` never blocks) and, with
    ``--learn-attitude``, one attitude-memory record per committed iteration."""

    def __init__(self, options: ZenohOptions, sysid: int) -> None:
        self._session = zenoh.open(plant_zenoh_config(options.connect, options.listen, options.config_file))
        self.vehicle_id = validate_chunk(options.vehicle_name(sysid), "vehicle id")
        self.mission = validate_chunk(options.learn_mission, "mission name")
        self.publisher = TelemetryPublisher(self._session, self.vehicle_id, options.telemetry_hz).start()

    def put_attitude_memory(self, memory: IterationMemory, gains: dict[str, list[float]]) -> None:
        """Put ``.../<mission>/attitude/iter/<k>`` then ``.../attitude/latest`` (what a store keeps)."""
        payload = encode_record(attitude_record(self.vehicle_id, self.mission, memory, gains))
        for key in (iteration_key(self.vehicle_id, self.mission, memory.k, "attitude"),
                    latest_key(self.vehicle_id, self.mission, "attitude")):
            self._session.put(key, payload, encoding=RECORD_ENCODING,
                              congestion_control=zenoh.CongestionControl.BLOCK)

    def offer(self, vehicle: object) -> None:
        """Hand the vehicle's newest state and tracked setpoint to the publisher thread."""
        sp = vehicle.setpoint  # type: ignore[attr-defined]
        setpoint = {"roll_rad": sp.roll_rad, "pitch_rad": sp.pitch_rad, "yaw_rad": sp.yaw_rad,
                    "thrust_norm": sp.thrust_norm}
        self.publisher.offer_state(vehicle.plant.vehicle_state(), vehicle.rotor_omega_rad_s(), setpoint)  # type: ignore[attr-defined]

    def close(self) -> None:
        self.publisher.close()
        self._session.close()
