"""The plant's message dispatch, in process over real UDP: a handler that fails for a reason other
than the message's content (a bug, injected here) is logged with its traceback once, answered with
COMMAND_ACK MAV_RESULT_FAILED and STATUSTEXT each time, and the plant keeps serving."""
from __future__ import annotations

import time
from typing import Any

import pytest
from plant_process import GCS_SYSID, free_udp_port, mavlink, mavutil

from sitl_plant.config import PlantConfig
from sitl_plant.handlers import Addressing, Route
from sitl_plant.server import PlantServer

pytestmark = pytest.mark.timeout(60)


def _receive(server: PlantServer, gcs: Any, kind: str, within_s: float = 3.0) -> list[Any]:
    """Serve and read until the GCS side has a message of ``kind``; returns all it read (bounded)."""
    got: list[Any] = []
    deadline = time.monotonic() + within_s
    while time.monotonic() < deadline:
        server.poll(0.05)
        while (m := gcs.recv_match(blocking=False)) is not None:
            got.append(m)
        if any(m.get_type() == kind for m in got):
            return got
    raise AssertionError(f"no {kind} within {within_s} s; got {sorted({m.get_type() for m in got})}")


def test_a_handler_bug_is_logged_once_answered_each_time_and_the_plant_keeps_serving(capsys) -> None:
    port = free_udp_port()
    server = PlantServer(PlantConfig(outs=(f"udpin:127.0.0.1:{port}",), clock="lockstep"))
    gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=GCS_SYSID,
                                     source_component=mavlink.MAV_COMP_ID_MISSIONPLANNER)
    try:
        gcs.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        server.poll(2.0)                       # the plant binds to this GCS
        server.heartbeat()
        assert _receive(server, gcs, "HEARTBEAT")

        def broken(link: Any, msg: Any) -> None:
            raise KeyError("injected bug")
        server.handlers.routes["COMMAND_LONG"] = Route(broken, Addressing.COMPONENT)
        capsys.readouterr()
        for _ in range(2):
            gcs.mav.command_long_send(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            got = _receive(server, gcs, "COMMAND_ACK")
            ack = next(m for m in got if m.get_type() == "COMMAND_ACK")
            assert ack.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM and ack.result == mavlink.MAV_RESULT_FAILED
            texts = [m.text for m in got if m.get_type() == "STATUSTEXT"]
            assert "Bad COMMAND_LONG: KeyError" in texts
        log = capsys.readouterr().out
        assert log.count("Traceback") == 1 and "injected bug" in log, log
        assert not server.vehicle.armed

        # the plant still serves: a ping is answered, a parameter read too
        gcs.mav.ping_send(123, 7, 0, 0)
        pong = next(m for m in _receive(server, gcs, "PING") if m.get_type() == "PING")
        assert pong.seq == 7 and pong.target_system == GCS_SYSID
        gcs.mav.param_request_read_send(1, 1, b"PLT_CTRL_HZ", -1)
        value = next(m for m in _receive(server, gcs, "PARAM_VALUE") if m.get_type() == "PARAM_VALUE")
        assert value.param_id == "PLT_CTRL_HZ" and value.param_value == 100.0
    finally:
        gcs.close()
        server.links.close()
