"""A deliberate change of peer (docs/links.md): a vehicle restarting on a new port, a ground station reconnecting.

- The ground station's udpin link bound to a plant keeps ignoring a second plant's datagrams while
  the first is alive; once the first has been silent for the loss timeout, the second's heartbeat
  moves the binding there, with a log line.
- A plant's tcpin link: a new connection's messages are ignored until it heartbeats; the change of
  ground station is logged.
"""
from __future__ import annotations

import subprocess
import sys
import time
from typing import Any

import pytest
from gcs_process import start_plant, stop
from plant_process import free_udp_port, mavlink, mavutil

from ilc_gcs.link import LinkOptions, VehicleLink
from protocol import mavlink_profile as prof

pytestmark = pytest.mark.timeout(120)


def _poll_until(link: VehicleLink, cond: Any, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        link.poll(0.05)
    return bool(cond())


def test_gcs_moves_to_a_restarted_vehicle_only_after_the_old_one_went_silent(
        capsys: pytest.CaptureFixture[str]) -> None:
    port = free_udp_port()
    first = start_plant(port, ["--autopilot", "px4"])
    second = None
    try:
        with VehicleLink(LinkOptions(connect=f"udpin:127.0.0.1:{port}", heartbeat_timeout_s=30)) as link:
            link.watchdog = False                    # the restart is longer than the heartbeat-loss rule
            link.connect()
            assert link.binding is not None
            old = link.binding.peer
            second = start_plant(port, ["--autopilot", "px4"])    # a second vehicle on a new port, first alive
            assert _poll_until(link, lambda: link.binding.foreign_datagrams > 20, 30)
            assert link.binding.peer == old          # ignored while the first is alive
            stop(first)                              # the vehicle "restarts": the old address goes silent
            first = None
            assert _poll_until(link, lambda: link.binding.peer != old, 15)
            moved_at = time.monotonic()
            assert link.binding.peer_changes == 1
            heard = link.last_heartbeat_mono
            assert _poll_until(link, lambda: link.last_heartbeat_mono != heard, 5)   # its heartbeats arrive
            assert link.last_heartbeat_mono is not None and link.last_heartbeat_mono >= moved_at - 1.0
    finally:
        stop(first)
        stop(second)
    err = capsys.readouterr().err
    assert f"moved from {old[0]}:{old[1]} to" in err


def test_plant_tcpin_takes_a_new_connection_only_after_its_heartbeat() -> None:
    port = free_udp_port()
    plant = subprocess.Popen([sys.executable, "-m", "sitl_plant", "--out", f"tcpin:127.0.0.1:{port}", "--max-wall-s",
                              "60"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        def connect() -> Any:
            deadline = time.monotonic() + 30
            while True:
                try:
                    return mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=255, retries=1)
                except OSError:
                    if time.monotonic() > deadline:
                        raise
                    time.sleep(0.2)

        def param(conn: Any, timeout_s: float) -> Any:
            conn.mav.param_request_read_send(1, 1, prof.PARAM_CTRL_RATE_HZ.encode(), -1)
            return conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=timeout_s)

        first = connect()
        first.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        assert param(first, 5) is not None
        first.close()
        second = connect()
        assert second.recv_match(type="HEARTBEAT", blocking=True, timeout=10) is not None   # the plant sends
        assert param(second, 1.5) is None                      # but acts on nothing before a heartbeat
        second.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        assert param(second, 5) is not None
        second.close()
    finally:
        plant.terminate()
        out, _ = plant.communicate(timeout=20)
    assert "bound to ground station at" in out and "ground station moved from" in out
