"""Vehicle profiles: our plant (reset, lockstep), PX4 (OFFBOARD) and ArduCopter (GUIDED_NOGPS)."""
from __future__ import annotations

from ilc_gcs.link import LinkError, VehicleLink
from ilc_gcs.link.connection import mavlink
from ilc_gcs.vehicles.ardupilot import ArduPilotProfile
from ilc_gcs.vehicles.base import SettleCriterion, ThrustModel, VehicleProfile
from ilc_gcs.vehicles.hold import HoldGains
from ilc_gcs.vehicles.plant import PlantProfile, is_plant
from ilc_gcs.vehicles.px4 import Px4Profile

VEHICLE_CHOICES = ("auto", "plant", "px4", "ardupilot")


def select_profile(link: VehicleLink, requested: str, settle: SettleCriterion | None = None) -> VehicleProfile:
    """The profile for ``requested``; 'auto' asks for PLT_CTRL_HZ, then looks at the heartbeat's autopilot.
    ``settle`` None: the profile's own defaults (``default_settle``)."""
    if requested not in VEHICLE_CHOICES:
        raise ValueError(f"unknown vehicle {requested!r}; choose one of {', '.join(VEHICLE_CHOICES)}")
    if requested == "auto":
        if is_plant(link):
            requested = "plant"
        elif link.autopilot == mavlink.MAV_AUTOPILOT_PX4:
            requested = "px4"
        elif link.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA:
            requested = "ardupilot"
        else:
            raise LinkError(f"cannot tell the vehicle type (autopilot {link.autopilot}); pass --vehicle")
    if requested == "plant":
        return PlantProfile()
    if requested == "px4":
        return Px4Profile(settle)
    return ArduPilotProfile(settle)


__all__ = ["ArduPilotProfile", "HoldGains", "PlantProfile", "Px4Profile", "SettleCriterion", "ThrustModel",
           "VEHICLE_CHOICES", "VehicleProfile", "select_profile"]
