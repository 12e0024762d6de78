"""MAVSDK's own offboard example flow against `sitl-plant --autopilot px4`, over real UDP.

The example in MAVSDK's documentation: arm, ``offboard.set_attitude(...)``, then
``offboard.start()`` at once. PX4's commander accepts that (a setpoint newer than COM_OF_LOSS_T),
so the plant must too: OFFBOARD in the heartbeat, the commanded roll tracked. And the two ways
that flow is refused: MAVSDK itself refuses ``start()`` before any setpoint (NO_SETPOINT_SET),
and the plant refuses a switch to OFFBOARD while armed when nothing was ever streamed, with
TEMPORARILY_REJECTED and PX4's reason in a STATUSTEXT.

The native ``mavsdk`` package (a test dependency) runs its own MAVLink stack; the plant sends to
it with a second ``--out`` link, beside the pymavlink link of the test's PlantProcess.
"""
from __future__ import annotations

import math
import time
from typing import Any, Callable, Iterator

import pytest
from plant_process import PlantProcess, free_udp_port, mavlink

from protocol import mavlink_profile as prof

mavsdk = pytest.importorskip("mavsdk",
                             reason="the native mavsdk package is a test dependency: pip install -e '.[test]'")
from mavsdk.plugins.action import Action  # noqa: E402
from mavsdk.plugins.offboard import Attitude, Offboard, OffboardError, OffboardResult  # noqa: E402
from mavsdk.plugins.param import Param  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode, Telemetry  # noqa: E402

pytestmark = pytest.mark.timeout(120)
ROLL_DEG = 5.0


def _wait(cond: Callable[[], bool], timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.05)
    return cond()


@pytest.fixture()
def vehicle() -> Iterator[tuple[PlantProcess, Any]]:
    """A real-time px4 plant with a pymavlink link (PlantProcess) and a MAVSDK system on another link."""
    sdk_port = free_udp_port()
    with PlantProcess(["--autopilot", "px4", "--out", f"udpout:127.0.0.1:{sdk_port}"]) as plant:
        sdk = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION))
        try:
            assert sdk.add_any_connection(f"udpin://127.0.0.1:{sdk_port}") == mavsdk.ConnectionResult.SUCCESS
            system = sdk.first_autopilot(10.0)
            assert system is not None, "MAVSDK found no autopilot within 10 s"
            yield plant, system
        finally:
            sdk.destroy()


def test_mavsdk_example_set_attitude_then_start_at_once(vehicle: tuple[PlantProcess, Any]) -> None:
    _plant, system = vehicle
    tel, act, ofb, par = Telemetry(system), Action(system), Offboard(system), Param(system)
    hover = float(par.get_param_float("MPC_THR_HOVER"))
    assert 0.3 < hover < 0.7
    act.arm()
    assert _wait(tel.armed, 5.0)
    ofb.set_attitude(Attitude(0.0, 0.0, 0.0, hover + 0.05))     # climb off the ground
    ofb.start()                                                  # at once, as MAVSDK's example does
    assert _wait(lambda: tel.flight_mode() == FlightMode.OFFBOARD, 5.0)
    time.sleep(1.0)
    ofb.set_attitude(Attitude(ROLL_DEG, 0.0, 0.0, hover / math.cos(math.radians(ROLL_DEG)) + 0.02))
    # the plant's attitude loop has the thesis gains: about 1.5 s to settle; bounded wait
    assert _wait(lambda: abs(tel.attitude_euler().roll_deg - ROLL_DEG) < 0.5, 10.0), tel.attitude_euler()
    assert abs(tel.attitude_euler().pitch_deg) < 0.5
    assert tel.flight_mode() == FlightMode.OFFBOARD and tel.armed()
    ofb.stop()                                                   # MAVSDK: back to HOLD
    assert _wait(lambda: tel.flight_mode() == FlightMode.HOLD, 5.0)


def test_start_refused_without_any_setpoint(vehicle: tuple[PlantProcess, Any]) -> None:
    plant, system = vehicle
    tel, act, ofb = Telemetry(system), Action(system), Offboard(system)
    act.arm()
    assert _wait(tel.armed, 5.0)
    with pytest.raises(OffboardError) as err:                    # MAVSDK's own rule, before the wire
        ofb.start()
    assert err.value.result == OffboardResult.NO_SETPOINT_SET
    # the vehicle's rule, as PX4's commander: armed and nothing ever streamed
    ack = plant.command(mavlink.MAV_CMD_DO_SET_MODE, prof.PX4_DO_SET_MODE_BASE, prof.PX4_MAIN_MODE_OFFBOARD)
    assert ack is not None and ack.result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    assert plant.statustext("Switching to Offboard is currently not available") is not None
    assert tel.flight_mode() == FlightMode.HOLD
