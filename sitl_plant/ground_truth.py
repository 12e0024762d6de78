"""Sim-only ground truth on MAVLink: the true position as DEBUG_VECT ``TRUTH_NED``
(protocol.mavlink_profile.GROUND_TRUTH_NAME), so that a ground station can judge its tracking by
the true error, not the noisy measured one. Off unless the ground station sets its interval."""
from __future__ import annotations

from typing import TYPE_CHECKING

from protocol.mavlink_profile import GROUND_TRUTH_NAME
from sitl_plant.link import mavlink

TRUTH_NAME = GROUND_TRUTH_NAME.encode()

if TYPE_CHECKING:
    from sitl_plant.telemetry import TelemetryContext


def ground_truth(c: "TelemetryContext") -> object:
    """DEBUG_VECT (250) TRUTH_NED: time_usec = simulation time, x, y, z = true NED position (m)."""
    return mavlink.MAVLink_debug_vect_message(TRUTH_NAME, c.v.t_us, *c.v.plant.pos_ned_m.tolist())
