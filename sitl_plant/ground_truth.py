"""Sim-only ground truth on MAVLink: the true position as DEBUG_VECT ``TRUTH_NED``
(protocol.mavlink_profile.GROUND_TRUTH_NAME), so that a ground station can judge its tracking by
the true error, not the noisy measured one. Off unless the ground station sets its interval."""
from __future__ import annotations

from typing import TYPE_CHECKING

from protocol.mavlink_profile import GROUND_TRUTH_NAME
from sitl_plant.link import mavlink

if TYPE_CHECKING:
    from sitl_plant.telemetry import TelemetryContext


def ground_truth(c: "TelemetryContext") -> object:
    """DEBUG_VECT (250) TRUTH_NED: time_usec = simulation time, x, y, z = true NED position (m)."""
    n, e, d = (float(v) for v in c.v.plant.pos_ned_m)
    return mavlink.MAVLink_debug_vect_message(GROUND_TRUTH_NAME.encode(), c.v.t_us, n, e, d)
