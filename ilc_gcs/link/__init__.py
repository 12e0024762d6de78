"""The ground station's MAVLink link: connection, heartbeats, commands, parameters, setpoints."""
from ilc_gcs.link.connection import (
    CommandRefused,
    HeartbeatTimeout,
    LinkError,
    LinkLost,
    LinkOptions,
    StatusLog,
    TelemetryError,
    VehicleLink,
)
from ilc_gcs.link.state import StateAssembler
from ilc_gcs.link.stepping import LockstepStepper, RealtimeStepper, Stepper

__all__ = ["CommandRefused", "HeartbeatTimeout", "LinkError", "LinkLost", "LinkOptions", "LockstepStepper",
           "RealtimeStepper", "StateAssembler", "StatusLog", "Stepper", "TelemetryError", "VehicleLink"]
