"""Start a real sitl-plant process on a free UDP port and talk to it with pymavlink (for tests).

Reusable by other test files: ``with PlantProcess(["--autopilot", "px4"]) as plant: ...``.
Every wait is bounded; the process is killed on exit even if the test fails.
"""
from __future__ import annotations

import itertools
import os
import socket
import subprocess
import sys
import time
from typing import Any, Callable

os.environ.setdefault("MAVLINK20", "1")   # the tests' own mavutil clients speak MAVLink 2 (the product never reads it)
from pymavlink import mavutil  # noqa: E402

mavutil.set_dialect("ardupilotmega")      # so also when mavutil was imported first (protocol.mavlink_io imports it)
mavlink = mavutil.mavlink
GCS_SYSID = 255


# Under pytest-xdist each worker takes its ports in turn from its own block below the kernel's ephemeral range
# (32768 and up): a port handed out here and released is then never given to another worker's socket by the
# kernel, nor picked by another worker (a plant failed to bind once, "Address already in use", with port 0).
_XDIST_BLOCK_BASE, _XDIST_BLOCK_PORTS = 20000, 1000
_next_in_block = itertools.count(os.getpid() % _XDIST_BLOCK_PORTS)


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that was free a moment ago (in this xdist worker's own block, if any)."""
    worker = os.environ.get("PYTEST_XDIST_WORKER")
    if worker is None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            return int(s.getsockname()[1])
    base = _XDIST_BLOCK_BASE + (int(worker.removeprefix("gw")) % 12) * _XDIST_BLOCK_PORTS
    for _ in range(_XDIST_BLOCK_PORTS):
        port = base + next(_next_in_block) % _XDIST_BLOCK_PORTS
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
            return port
    raise RuntimeError(f"no free UDP port in {base}-{base + _XDIST_BLOCK_PORTS - 1}")


class PlantProcess:
    """A plant process listening on udpin:127.0.0.1:<free port>, and a GCS-side connection to it."""

    def __init__(self, args: list[str] | None = None, startup_timeout_s: float = 30.0, max_wall_s: float = 120.0,
                 signing_key: bytes | None = None) -> None:
        self.port = free_udp_port()
        self.args = list(args or [])
        self.startup_timeout_s = startup_timeout_s
        self.max_wall_s = max_wall_s
        self.proc: subprocess.Popen[bytes] | None = None
        self.conn: Any = None
        self.sysid = 1
        self.signing_key = signing_key

    def __enter__(self) -> "PlantProcess":
        cmd = [sys.executable, "-m", "sitl_plant", "--out", f"udpin:127.0.0.1:{self.port}",
               "--max-wall-s", str(self.max_wall_s), *self.args]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        try:
            self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{self.port}", source_system=GCS_SYSID,
                                                   source_component=mavlink.MAV_COMP_ID_MISSIONPLANNER)
            # the plant streams ~300 msg/s: a test that pauses reading must not overflow and lose an ACK
            self.conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 * 1024 * 1024)
            if self.signing_key is not None:
                self.conn.setup_signing(self.signing_key, sign_outgoing=True, link_id=0)
            deadline = time.monotonic() + self.startup_timeout_s
            while time.monotonic() < deadline:
                if self.proc.poll() is not None:
                    raise RuntimeError(f"plant exited early: {self.proc.stderr.read().decode()}")  # type: ignore[union-attr]
                self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                hb = self.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.3)
                if hb is not None and hb.get_srcSystem() == self.sysid:
                    self.first_heartbeat = hb
                    return self
            raise TimeoutError("no HEARTBEAT from the plant")
        except BaseException:
            self.__exit__(None, None, None)
            raise

    def __exit__(self, *exc: object) -> None:
        if self.conn is not None:
            self.conn.close()
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
        if self.proc is not None:
            for stream in (self.proc.stdout, self.proc.stderr):
                if stream is not None:
                    stream.close()

    # ----- helpers -----
    def recv(self, types: str | list[str] | None = None, timeout_s: float = 2.0,
             cond: Callable[[Any], bool] | None = None) -> Any:
        """First message of the given type(s) that satisfies cond, or None after timeout_s."""
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            m = self.conn.recv_match(type=types, blocking=True, timeout=min(left, 0.2))
            if m is not None and (cond is None or cond(m)):
                return m

    def drain(self) -> None:
        """Drop what is queued."""
        for _ in range(100000):
            if self.conn.recv_match(blocking=False) is None:
                return

    def command(self, cmd: int, *params: float, timeout_s: float = 3.0) -> Any:
        """COMMAND_LONG; returns the matching COMMAND_ACK (or None). Drops the backlog first."""
        self.drain()
        p = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(self.sysid, 1, cmd, 0, *p)
        return self.recv("COMMAND_ACK", timeout_s, lambda m: m.command == cmd)

    def statustext(self, contains: str, timeout_s: float = 3.0) -> Any:
        return self.recv("STATUSTEXT", timeout_s, lambda m: contains in m.text)

    def heartbeat(self, timeout_s: float = 3.0, cond: Callable[[Any], bool] | None = None) -> Any:
        return self.recv("HEARTBEAT", timeout_s,
                         lambda m: m.get_srcSystem() == self.sysid and (cond is None or cond(m)))

    def send_attitude(self, roll_rad: float, pitch_rad: float, yaw_rad: float, thrust: float,
                      type_mask: int = 7, rates: tuple[float, float, float] = (0.0, 0.0, 0.0),
                      q: list[float] | None = None, target_system: int | None = None) -> None:
        from protocol.frames import euler_to_quaternion
        qq = list(euler_to_quaternion(roll_rad, pitch_rad, yaw_rad)) if q is None else q
        self.conn.mav.set_attitude_target_send(0, self.sysid if target_system is None else target_system, 1,
                                               type_mask, qq, *rates, thrust)

    def param(self, name: str, timeout_s: float = 2.0) -> Any:
        self.conn.mav.param_request_read_send(self.sysid, 1, name.encode(), -1)
        return self.recv("PARAM_VALUE", timeout_s, lambda m: m.param_id == name)


def lockstep_step(plant: "PlantProcess", roll: float, pitch: float, yaw: float, thrust: float,
                  prev_ms: int, **kw: Any) -> tuple[int, list[Any]]:
    """Send one setpoint; collect everything up to the ATTITUDE of the new step (10 ms later)."""
    plant.send_attitude(roll, pitch, yaw, thrust, **kw)
    got: list[Any] = []
    deadline = time.monotonic() + 3.0
    while time.monotonic() < deadline:
        m = plant.conn.recv_match(blocking=True, timeout=0.5)
        if m is None:
            continue
        got.append(m)
        if m.get_type() == "ATTITUDE" and m.time_boot_ms > prev_ms:
            return m.time_boot_ms, got
    raise TimeoutError("lockstep: no ATTITUDE after a setpoint")
