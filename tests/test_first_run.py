"""The first run on a fresh machine: a cold numba cache, and a vehicle busy with a command.

* With an empty NUMBA_CACHE_DIR the plant compiles its kernels before its first heartbeat (and
  says so on stderr); the ground station started at the same moment flies at once.
* A vehicle that goes quiet while it works on a command (a reset, arming) is not declared lost
  before the command's own bounded timeout; one that goes quiet otherwise still is. The vehicle
  here is a scripted MAVLink peer on real UDP: a fault (a busy autopilot) our plant no longer shows.
"""
from __future__ import annotations

import os
import socket
import subprocess
import threading
import time
from pathlib import Path

import pytest
from gcs_process import gcs_command, start_plant, stop
from plant_process import free_udp_port, mavlink

from ilc_gcs.link import LinkOptions, VehicleLink
from ilc_gcs.link.errors import LinkLost

pytestmark = pytest.mark.timeout(240)
SLOW_CMD = mavlink.MAV_CMD_DO_SET_MODE


def test_cold_numba_cache_plant_ready_before_heartbeat_and_first_run_flies(tmp_path: Path) -> None:
    cache = tmp_path / "numba-cache"
    cache.mkdir()
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    port = free_udp_port()
    plant = start_plant(port, ["--autopilot", "px4", "--clock", "lockstep", "--disturbance", "repetitive"], env=env)
    try:
        gcs = subprocess.run(gcs_command(port, ["--iterations", "2"]), capture_output=True, text=True, env=env,
                             timeout=200)
        assert gcs.returncode == 0, gcs.stderr[-2000:]
        assert "heartbeat lost" not in gcs.stderr
        assert gcs.stdout.count("takeoff iter") == 2
        assert plant.stderr is not None
        plant.terminate()
        plant.wait(timeout=10)
        assert "numba kernels ready in" in plant.stderr.read().decode()
    finally:
        stop(plant)
    assert any(cache.rglob("*.nbi")), "the plant did not use the given NUMBA_CACHE_DIR"


class BusyVehicle:
    """A MAVLink autopilot on UDP that stops its heartbeats for ``busy_s`` while it works on a
    COMMAND_LONG, then ACKs it; or, with ``mute()``, stops them for good."""

    def __init__(self, gcs_port: int, busy_s: float) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.gcs = ("127.0.0.1", gcs_port)
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.busy_s = busy_s
        self.quiet_until = 0.0
        self.muted = False
        self.running = True
        self.thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> "BusyVehicle":
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.running = False
        self.thread.join(timeout=5)
        self.sock.close()

    def mute(self) -> None:
        self.muted = True

    def _send(self, msg: object) -> None:
        self.sock.sendto(msg.pack(self.mav), self.gcs)  # type: ignore[attr-defined]

    def _run(self) -> None:
        next_hb = 0.0
        pending: list[object] = []
        end = time.monotonic() + 60.0
        while self.running and time.monotonic() < end:
            now = time.monotonic()
            if not self.muted and now >= self.quiet_until:
                for ack in pending:
                    self._send(ack)
                pending.clear()
                if now >= next_hb:
                    self._send(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                                                                 0, 0, mavlink.MAV_STATE_STANDBY, 3))
                    next_hb = now + 1.0
            try:
                data = self.sock.recv(2048)
            except socket.timeout:
                continue
            for m in self.mav.parse_buffer(data) or []:
                if m.get_type() == "COMMAND_LONG" and m.command == SLOW_CMD and not pending:
                    self.quiet_until = time.monotonic() + self.busy_s      # busy: no heartbeat, no ACK
                    pending.append(mavlink.MAVLink_command_ack_message(SLOW_CMD, mavlink.MAV_RESULT_ACCEPTED))


def test_vehicle_busy_with_a_command_is_not_lost_but_a_silent_one_is() -> None:
    port = free_udp_port()
    with BusyVehicle(port, busy_s=2.5) as vehicle:
        link = VehicleLink(LinkOptions(connect=f"udpin:127.0.0.1:{port}", heartbeat_timeout_s=5.0, loss_timeout_s=1.5),
                           on_warning=lambda _t: None)
        try:
            link.connect()
            ack = link.command("slow mode change", SLOW_CMD, 1, 4, timeout_s=4.0)   # 2.5 s without heartbeats
            assert ack.result == mavlink.MAV_RESULT_ACCEPTED
            vehicle.mute()
            with pytest.raises(LinkLost):
                deadline = time.monotonic() + 10.0
                while time.monotonic() < deadline:
                    link.poll(0.1)
        finally:
            link.close()
