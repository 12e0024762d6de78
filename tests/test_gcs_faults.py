"""ilc-gcs bad input and faults: no heartbeat, arming refused, malformed files, link lost mid-iteration."""
from __future__ import annotations

import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from gcs_process import GcsRun, gcs_command, read_report, start_plant, stop, wait_for_line
from plant_process import free_udp_port

pytestmark = pytest.mark.timeout(120)


def test_no_heartbeat_is_a_clear_timeout_error() -> None:
    with GcsRun(None, ["--mission", "takeoff", "--heartbeat-timeout", "1.0"], timeout_s=30) as run:
        t0 = time.monotonic()
        rc, out, err = run.run()
        elapsed = time.monotonic() - t0
    assert rc == 3
    assert "no HEARTBEAT" in err and "within 1 s" in err
    assert elapsed < 15.0


def _set_land_mode(port: int) -> None:
    """As a second GCS on the plant's other link: switch to LAND, in which the plant refuses to arm."""
    from plant_process import GCS_SYSID, mavlink, mavutil
    from protocol import mavlink_profile as prof
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=GCS_SYSID - 1)
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            if conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.3) is not None:
                break
        for _ in range(10):
            conn.mav.command_long_send(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, prof.PX4_DO_SET_MODE_BASE,
                                       prof.PX4_MAIN_MODE_AUTO, prof.PX4_SUB_MODE_AUTO_LAND, 0, 0, 0, 0)
            ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=1.0)
            if ack is not None and ack.command == mavlink.MAV_CMD_DO_SET_MODE:
                assert ack.result == mavlink.MAV_RESULT_ACCEPTED
                return
        raise TimeoutError("plant did not acknowledge LAND")
    finally:
        conn.close()


def test_arming_refusal_reason_is_shown() -> None:
    side = free_udp_port()
    with GcsRun(["--autopilot", "px4", "--out", f"udpin:127.0.0.1:{side}"], ["--mission", "takeoff"],
                timeout_s=60) as run:
        _set_land_mode(side)
        rc, out, err = run.run()
    assert rc == 3, (out, err)
    assert "arming refused" in err and "Arming denied: LAND mode" in err
    assert "iter" not in out                        # nothing was flown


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


def test_link_lost_mid_iteration_aborts_and_keeps_the_memory(tmp_path: Path) -> None:
    port = free_udp_port()
    report, memory = tmp_path / "run.json", tmp_path / "memory.npz"
    plant = start_plant(port, ["--autopilot", "px4", "--clock", "lockstep", "--disturbance", "repetitive"])
    gcs = None
    try:
        gcs = subprocess.Popen(gcs_command(port, ["--mission", "circle", "--iterations", "6", "--json", str(report),
                                                  "--memory-out", str(memory)]),
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        wait_for_line(gcs, "iter   2", timeout_s=90)
        snapshot = np.load(memory)
        u_after_2, k_after_2 = snapshot["u"].copy(), int(snapshot["k"])
        time.sleep(0.1)                   # iteration 3 (20 s of simulated time) is under way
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
