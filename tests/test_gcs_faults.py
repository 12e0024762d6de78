"""ilc-gcs bad input and faults: no heartbeat, arming refused, malformed files, link lost mid-iteration."""
from __future__ import annotations

import os
import select
import subprocess
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from gcs_process import GcsRun, gcs_command, read_report, start_plant, stop
from plant_process import free_udp_port
from udp_relay import TO_GCS, UdpRelay

pytestmark = pytest.mark.timeout(120)


def test_no_heartbeat_is_a_clear_timeout_error() -> None:
    with GcsRun(None, ["--mission", "takeoff", "--heartbeat-timeout", "1.0"], timeout_s=30) as run:
        t0 = time.monotonic()
        rc, out, err = run.run()
        elapsed = time.monotonic() - t0
    assert rc == 3
    assert "no HEARTBEAT" in err and "within 1 s" in err
    assert elapsed < 15.0


def test_ground_station_started_first_waits_for_the_vehicle_says_so_then_flies() -> None:
    """As with MAVProxy or QGroundControl, the ground station may be started before the vehicle: it waits
    (default 60 s for the first heartbeat), says so every 10 s, and flies once the vehicle is up. The vehicle
    is started once the first note is out (a fixed 10.5 s raced the note once the plant started in 1 s)."""
    port = free_udp_port()
    gcs = subprocess.Popen(gcs_command(port, ["--mission", "takeoff", "--iterations", "1"]),
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    out_lines: list[str] = []
    err_lines: list[str] = []
    noted = threading.Event()

    def read(stream: Any, lines: list[str]) -> None:
        for line in stream:                       # ends when the ground station exits
            lines.append(line)
            if line.startswith("[link] waiting for a HEARTBEAT from any autopilot on udpin:127.0.0.1:"):
                noted.set()

    readers = [threading.Thread(target=read, args=(gcs.stdout, out_lines), daemon=True),
               threading.Thread(target=read, args=(gcs.stderr, err_lines), daemon=True)]
    for r in readers:                             # the only readers of its pipes (communicate() would race them)
        r.start()
    plant = None
    try:
        assert noted.wait(timeout=40.0), "".join(err_lines)[-2000:]
        assert gcs.poll() is None, "".join(err_lines)[-2000:]
        plant = start_plant(port, ["--clock", "lockstep"])
        gcs.wait(timeout=90)
    finally:
        stop(gcs)
        stop(plant)
    for r in readers:
        r.join(timeout=5)
    out, err = "".join(out_lines), "".join(err_lines)
    assert gcs.returncode == 0, err[-2000:]
    assert "bound to vehicle" in err
    assert out.count("takeoff iter") == 1


def _wait_battery_empty(port: int) -> None:
    """As a second GCS on the plant's other link: wait until BATTERY_STATUS says 5 % or less, below
    which the plant refuses to arm (a 1 mAh battery drains in about 35 s of simulated time)."""
    from plant_process import GCS_SYSID, mavlink, mavutil
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=GCS_SYSID - 1)
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            m = conn.recv_match(type="BATTERY_STATUS", blocking=True, timeout=0.5)
            if m is not None and 0 <= m.battery_remaining <= 5:
                return
        raise TimeoutError("the plant's battery did not drain")
    finally:
        conn.close()


def test_arming_refusal_reason_is_shown() -> None:
    side = free_udp_port()
    plant = ["--autopilot", "px4", "--speed", "20", "--param", "BATT_CAPACITY=1", "--out", f"udpin:127.0.0.1:{side}"]
    with GcsRun(plant, ["--mission", "takeoff"], timeout_s=60) as run:
        _wait_battery_empty(side)
        rc, out, err = run.run()
    assert rc == 3, (out, err)
    assert "arming refused" in err and "Arming denied: battery empty" in err
    assert "iter" not in out                        # nothing was flown


class _DropFirstRefusalText:
    """A udp_relay policy: the first datagram to the ground station that carries the arming refusal's
    STATUSTEXT is lost (as on a busy or lossy link); everything else passes."""

    def __init__(self) -> None:
        self.dropped = 0

    def route(self, direction: str, data: bytes) -> list[tuple[float, bytes]]:
        if direction == TO_GCS and b"Arming denied" in data and self.dropped == 0:
            self.dropped += 1
            return []
        return [(0.0, data)]


def test_arming_refusal_reason_survives_a_lost_statustext() -> None:
    """The refusal's ACK arrives, its STATUSTEXT does not: the ground station asks again (a refused
    command changed nothing) and reports the reason that came with the second answer."""
    side, gcs_port = free_udp_port(), free_udp_port()
    policy = _DropFirstRefusalText()
    relay = UdpRelay(gcs_port, policy)
    relay.start()
    plant = start_plant(relay.port, ["--autopilot", "px4", "--speed", "20", "--param", "BATT_CAPACITY=1",
                                     "--out", f"udpin:127.0.0.1:{side}"])
    try:
        _wait_battery_empty(side)
        proc = subprocess.run(gcs_command(gcs_port, ["--mission", "takeoff"]), capture_output=True, text=True,
                              timeout=60)
    finally:
        stop(plant)
        relay.close()
    assert policy.dropped == 1
    assert proc.returncode == 3, (proc.stdout, proc.stderr)
    assert "arming refused: Arming denied: battery empty (MAV_RESULT_DENIED)" in proc.stderr
    assert "iter" not in proc.stdout


@pytest.mark.parametrize("content, needle", [
    ('[[segment]]\nduration_s = -1\nfrom = [0, 0, 0]\nto = [0, 0, 1]\n', "duration_s must be > 0"),
    ('[[segment]]\nduration_s = 5\nfrom = [0, 0]\nto = [0, 0, 1]\n', "list of 3 numbers"),
    ('mission = "takeof"\n', "takeof"),
    ('this is = not toml [\n', "invalid TOML"),
])
def test_malformed_mission_file_is_a_clear_error(tmp_path: Path, content: str, needle: str) -> None:
    bad = tmp_path / "bad_mission.toml"
    bad.write_text(content)
    proc = subprocess.run(gcs_command(free_udp_port(), ["--mission", str(bad), "--heartbeat-timeout", "1"]),
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "bad_mission.toml" in proc.stderr and needle in proc.stderr
    assert "no HEARTBEAT" not in proc.stderr        # rejected before connecting


def test_malformed_config_file_is_a_clear_error(tmp_path: Path) -> None:
    cfg = tmp_path / "gcs.toml"
    cfg.write_text('[gains]\nkp_xyz = [0.4, 0.4]\n')
    proc = subprocess.run(gcs_command(free_udp_port(), ["--config", str(cfg)]), capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2
    assert "gcs.toml: [gains] kp_xyz must be a list of 3" in proc.stderr
    cfg.write_text('[learner]\nlaw = "spd"\nspeed = 3\n')
    proc = subprocess.run(gcs_command(free_udp_port(), ["--config", str(cfg)]), capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2 and "[learner] unknown key(s) ['speed']" in proc.stderr
    cfg.write_text('[settle]\nmax_start_offset_share = 0\n')
    proc = subprocess.run(gcs_command(free_udp_port(), ["--config", str(cfg)]), capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2 and "gcs.toml: [settle] max_start_offset_share must be > 0, got 0" in proc.stderr


class _Lines:
    """A process's stdout read unbuffered (os.read), so no line hides in a reader's buffer between waits."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        assert proc.stdout is not None
        self.proc, self.fd = proc, proc.stdout.fileno()
        self.buf, self.seen = b"", []

    def wait_for(self, needle: str, timeout_s: float) -> str:
        """The next line containing needle; TimeoutError after timeout_s."""
        deadline = time.monotonic() + timeout_s
        while True:
            while b"\n" in self.buf:
                raw, self.buf = self.buf.split(b"\n", 1)
                line = raw.decode("utf-8", "replace")
                self.seen.append(line)
                if needle in line:
                    return line
            left = deadline - time.monotonic()
            if left <= 0 or self.proc.poll() is not None and not select.select([self.fd], [], [], 0)[0]:
                raise TimeoutError(f"no line with {needle!r} within {timeout_s} s; got {self.seen[-5:]}")
            if select.select([self.fd], [], [], min(left, 0.2))[0]:
                chunk = os.read(self.fd, 65536)
                if not chunk and self.proc.poll() is not None:
                    raise TimeoutError(f"no line with {needle!r}: the process ended; got {self.seen[-5:]}")
                self.buf += chunk


def _reset_t0_ms(line: str) -> int:
    """t0 of a ``[vehicle] Iteration reset: t=0 at boot N ms`` line."""
    return int(line.split("boot ")[1].split(" ms")[0])


def _wait_for_plant_time_after(side_port: int, t0_ms: int, timeout_s: float) -> int:
    """As a second GCS on the plant's side link: wait for an ATTITUDE stamped after t0_ms (the plant
    has stepped past the reset: lockstep time moves only with the GCS's setpoints). Returns the stamp."""
    from plant_process import mavlink, mavutil
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{side_port}", source_system=250)
    try:
        deadline = time.monotonic() + timeout_s
        next_hb = 0.0
        while time.monotonic() < deadline:
            if time.monotonic() >= next_hb:
                conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                next_hb = time.monotonic() + 0.5
            m = conn.recv_match(type="ATTITUDE", blocking=True, timeout=0.1)
            if m is not None and int(m.time_boot_ms) > t0_ms:
                return int(m.time_boot_ms)
        raise TimeoutError(f"the plant did not step past boot time {t0_ms} ms within {timeout_s} s")
    finally:
        conn.close()


def test_link_lost_mid_iteration_aborts_and_keeps_the_memory(tmp_path: Path) -> None:
    port, side = free_udp_port(), free_udp_port()
    report, memory = tmp_path / "run.json", tmp_path / "memory.npz"
    plant = start_plant(port, ["--autopilot", "px4", "--clock", "lockstep", "--disturbance", "repetitive",
                               "--out", f"udpin:127.0.0.1:{side}"])
    gcs = None
    try:
        gcs = subprocess.Popen(gcs_command(port, ["--mission", "circle", "--iterations", "6", "--json", str(report),
                                                  "--memory-out", str(memory)]),
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        lines = _Lines(gcs)
        lines.wait_for("iter   2", timeout_s=90)
        snapshot = np.load(memory)
        u_after_2, k_after_2 = snapshot["u"].copy(), int(snapshot["k"])
        # iteration 3 is under way once its reset is announced and the plant has stepped past it
        t0_ms = _reset_t0_ms(lines.wait_for("Iteration reset: t=0 at boot", timeout_s=30))
        _wait_for_plant_time_after(side, t0_ms, timeout_s=10)
        plant.kill()
        plant.wait(timeout=5)
        t_kill = time.monotonic()
        _, err = gcs.communicate(timeout=60)
        assert gcs.returncode == 1, err
        assert time.monotonic() - t_kill < 10.0
    finally:
        stop(gcs)
        stop(plant)
    rep = read_report(report)
    its = rep["iterations"]
    assert [it["aborted"] for it in its] == [False, False, True]
    assert "heartbeat lost" in its[2]["note"] and "heartbeat lost" in rep["abort_reason"]
    assert rep["completed_iterations"] == 2 and rep["memory_k"] == 2
    assert 0.0 < its[2]["sim_time_s"] < 20.0          # aborted part-way through
    saved = np.load(memory)
    assert k_after_2 == 2 and int(saved["k"]) == 2
    np.testing.assert_array_equal(saved["u"], u_after_2)  # the aborted iteration did not touch it
