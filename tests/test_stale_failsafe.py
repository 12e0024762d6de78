"""A failsafe that a reset ended is not judged on the heartbeat that told of it (fly/safety.py begin_iteration).

On a loaded machine (the suite with two CPU hogs) the ground station took more than 0.5 s between our plant's
first reset and its first setpoint; the plant went into its setpoint failsafe (heartbeat MAV_STATE_CRITICAL),
the iteration's own reset cleared it, and iteration 1 aborted at t = 0 on the heartbeat from before that reset
(session 12). A real plant in real time, a real link: the failsafe is produced as it happened, by sending
no setpoint.
"""
from __future__ import annotations

import time

import pytest
from gcs_process import free_udp_port, start_plant, stop

from ilc_gcs.fly.safety import SafetyAbort, SafetyLimits, SafetyMonitor
from ilc_gcs.link import VehicleLink
from ilc_gcs.link.connection import mavlink
from ilc_gcs.link.options import LinkOptions
from ilc_gcs.vehicles.ardupilot import copter_set_mode
from protocol import mavlink_profile as prof

pytestmark = pytest.mark.timeout(60)
CRITICAL = mavlink.MAV_STATE_CRITICAL


def _reset(link: VehicleLink) -> None:
    link.command("iteration reset", prof.CMD_ITERATION_RESET, 0.0, 0.0, -3.0, 0.0, 1.0, timeout_s=5.0)


def _heartbeat_with(link: VehicleLink, critical: bool, after_mono: float, timeout_s: float = 10.0) -> None:
    link.wait_for(lambda: link.heartbeat is not None and (link.last_heartbeat_mono or 0.0) > after_mono
                  and (int(link.heartbeat.system_status) == CRITICAL) == critical, timeout_s,
                  f"a heartbeat {'in' if critical else 'out of'} failsafe")


def test_a_failsafe_heartbeat_from_before_the_reset_does_not_abort_the_iteration() -> None:
    port = free_udp_port()
    plant = start_plant(port, ["--autopilot", "ardupilot", "--disturbance", "none"])
    try:
        with VehicleLink(LinkOptions(connect=f"udpin:127.0.0.1:{port}", heartbeat_timeout_s=30.0)) as link:
            link.connect()
            _reset(link)
            copter_set_mode(link, prof.COPTER_MODE_GUIDED_NOGPS)
            t = time.monotonic()
            _heartbeat_with(link, True, t)          # no setpoint for 0.5 s: the plant's failsafe, in its heartbeat
            monitor = SafetyMonitor(link, SafetyLimits())
            monitor.enabled = True
            with pytest.raises(SafetyAbort, match="heartbeat system_status MAV_STATE_CRITICAL"):
                monitor.check_reports()             # before an iteration begins it counts
            _reset(link)                            # the next iteration's reset ends the failsafe
            monitor.begin_iteration()
            monitor.check_reports()                 # the heartbeat from before it does not abort the iteration
            begun = time.monotonic()
            _heartbeat_with(link, True, begun)      # a failsafe that goes on (still no setpoint) does
            with pytest.raises(SafetyAbort, match="MAV_STATE_CRITICAL"):
                monitor.check_reports()
            monitor.close()
    finally:
        stop(plant)
