"""The plant's optional Zenoh side: state telemetry on ``mavilc/<vehicle>/telemetry/state``.

Off unless a Zenoh endpoint or config is given (with multicast scouting off, a peer nobody
knows the address of would publish to no one). The vehicle id defaults to ``sys<sysid>``, the
same default the ground station uses for its memory keys.
"""
from __future__ import annotations

from dataclasses import dataclass

import zenoh

from sitl_plant.telemetry_zenoh import TelemetryPublisher, plant_zenoh_config


@dataclass(frozen=True)
class ZenohOptions:
    """``--zenoh-connect``, ``--zenoh-listen``, ``--zenoh-config``, ``--vehicle-id``, ``--telemetry-hz``."""

    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    config_file: str | None = None
    vehicle_id: str | None = None
    telemetry_hz: float = 20.0

    @property
    def enabled(self) -> bool:
        return bool(self.connect or self.listen or self.config_file)

    def vehicle_name(self, sysid: int) -> str:
        return self.vehicle_id or f"sys{sysid}"


class PlantTelemetry:
    """Owns the plant's Zenoh session and telemetry publisher; ``offer`` never blocks."""

    def __init__(self, options: ZenohOptions, sysid: int) -> None:
        self._session = zenoh.open(plant_zenoh_config(options.connect, options.listen, options.config_file))
        self.publisher = TelemetryPublisher(self._session, options.vehicle_name(sysid), options.telemetry_hz).start()

    def offer(self, vehicle: object) -> None:
        """Hand the vehicle's newest state and tracked setpoint to the publisher thread."""
        sp = vehicle.setpoint  # type: ignore[attr-defined]
        setpoint = {"roll_rad": sp.roll_rad, "pitch_rad": sp.pitch_rad, "yaw_rad": sp.yaw_rad,
                    "thrust_norm": sp.thrust_norm}
        self.publisher.offer_state(vehicle.plant.vehicle_state(), vehicle.rotor_omega_rad_s(), setpoint)  # type: ignore[attr-defined]

    def close(self) -> None:
        self.publisher.close()
        self._session.close()
