"""Each link is bound to its peer: a stranger's datagrams change nothing (issue 13).

Units: protocol.peer_binding's rule with explicit times. Processes: the issue's scenario, a
plant (``--out udpout``) and ``ilc-gcs fly`` (``udpin``) in lockstep while a second socket on the
same host sends junk and forged MAVLink claiming system 1, component 1 to the ground station's
port, 10 times with fixed seeds: every run exits 0 with the table of a clean run to the last digit,
the ground station says how many foreign datagrams it dropped and sends the stranger nothing. And
the same at the plant: ``--out udpin`` bound to its ground station ignores, counts and reports a
stranger's commands and setpoints (lockstep: a setpoint it took would step its clock).
"""
from __future__ import annotations

import json
import re
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from gcs_process import gcs_command, start_plant, stop, wait_for_line
from plant_process import free_udp_port, mavlink, mavutil
from stranger import Stranger, datagrams

from protocol import mavlink_profile as prof
from protocol.peer_binding import PeerBinding

pytestmark = pytest.mark.timeout(300)
PLANT = ["--autopilot", "px4", "--clock", "lockstep", "--disturbance", "repetitive"]
WALL_FIELDS = ("wall_time_s", "speed_ratio", "connect")
A, B, C = ("127.0.0.1", 1000), ("127.0.0.1", 2000), ("127.0.0.1", 3000)


# ----- the rule -----
def _binding(lines: list[str], configured: tuple[str, int] | None = None) -> PeerBinding[str]:
    return PeerBinding("test", "vehicle", 1.5, lambda m: m == "HB", lines.append, configured)


def test_binds_to_the_first_heartbeat_and_drops_the_rest_unparsed() -> None:
    lines: list[str] = []
    b = _binding(lines)
    assert b.admit(A, 10, 0.0, lambda: ["ATT"]) is None            # before any heartbeat: nobody is bound
    assert b.admit(A, 10, 0.1, lambda: ["HB", "ATT"]) == ["HB", "ATT"]
    assert b.peer == A and lines == ["link test: bound to vehicle at 127.0.0.1:1000"]
    parsed: list[int] = []
    for i in range(5):                                              # a stranger, heartbeat or not
        assert b.admit(B, 7, 0.2 + i * 0.1, lambda: parsed.append(1) or ["HB"]) is None
    assert parsed == []                                             # never parsed while the peer is live
    assert b.foreign_datagrams == 5 and b.foreign_bytes == 35 and b.foreign_by_address == {B: 5}
    assert len(lines) == 2 and "dropping datagrams from 127.0.0.1:2000" in lines[1]   # once per address
    assert b.admit(A, 10, 0.8, lambda: ["ATT"]) == ["ATT"]
    summary = b.summary()
    assert summary is not None and "dropped 5 foreign datagram(s)" in summary and "127.0.0.1:2000: 5" in summary


def test_peer_moves_only_after_silence_and_a_heartbeat() -> None:
    lines: list[str] = []
    b = _binding(lines)
    b.admit(A, 10, 0.0, lambda: ["HB"])
    assert b.admit(B, 10, 1.4, lambda: ["HB"]) is None              # A heard 1.4 s ago: still bound
    assert b.admit(B, 10, 2.0, lambda: ["ATT"]) is None             # A silent 2 s, but B sent no heartbeat
    assert b.peer == A
    assert b.admit(B, 10, 2.1, lambda: ["HB"]) == ["HB"]            # silent > 1.5 s and a heartbeat: moved
    assert b.peer == B and b.peer_changes == 1
    assert "moved from 127.0.0.1:1000 to 127.0.0.1:2000" in lines[-1]
    assert b.admit(A, 10, 2.2, lambda: ["HB"]) is None              # the old address is now the stranger


def test_a_configured_peer_never_moves() -> None:
    b = _binding([], configured=A)
    assert b.admit(B, 10, 100.0, lambda: ["HB"]) is None
    assert b.admit(A, 10, 100.1, lambda: ["ATT"]) == ["ATT"] and b.peer == A


# ----- the ground station, the scenario -----
def _table(stdout: str) -> list[str]:
    """The final table (title to the last row) and every progress line without its wall time."""
    lines = stdout.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("k ") and "|e_x| (m)" in line)
    end = next(i for i in range(start, len(lines)) if lines[i].startswith("simulated"))
    progress = [re.sub(r"wall [0-9.]+ s", "", line) for line in lines if " iter " in line]
    return progress + lines[start:end]


def _report(path: Path) -> dict[str, Any]:
    rep = json.loads(path.read_text())
    for key in WALL_FIELDS:
        rep.pop(key)
    for it in rep["iterations"]:
        it.pop("wall_time_s")
    return rep


def _fly(tmp: Path, seed: int | None) -> tuple[subprocess.CompletedProcess[str], Stranger | None]:
    """Plant + GCS, take-off x 2; with a seed, a stranger floods the GCS's port from 'connected' on."""
    port = free_udp_port()
    plant = start_plant(port, PLANT)
    gcs = stranger = None
    try:
        gcs = subprocess.Popen(gcs_command(port, ["--mission", "takeoff", "--law", "spd", "--iterations", "2",
                                                  "--json", str(tmp / "run.json")]),
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        head = wait_for_line(gcs, "connected:", timeout_s=60)
        if seed is not None:
            stranger = Stranger(port, datagrams(seed, 3000, 1, 1, toward="gcs"))
            stranger.start()
        out, err = gcs.communicate(timeout=120)
        return subprocess.CompletedProcess(gcs.args, gcs.returncode, "".join(head) + out, err), stranger
    finally:
        if stranger is not None:
            stranger.close()
        if gcs is not None and gcs.poll() is None:
            gcs.kill()
            gcs.communicate(timeout=10)
        stop(plant)


@pytest.fixture(scope="module")
def clean(tmp_path_factory: pytest.TempPathFactory) -> tuple[list[str], dict[str, Any]]:
    out = tmp_path_factory.mktemp("clean")
    proc, _ = _fly(out, None)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert "foreign" not in proc.stderr
    return _table(proc.stdout), _report(out / "run.json")


def test_a_stranger_flooding_the_ground_station_changes_nothing_10_runs(
        tmp_path: Path, clean: tuple[list[str], dict[str, Any]]) -> None:
    want_table, want_report = clean
    for seed in range(10):
        run = tmp_path / f"run{seed}"
        run.mkdir()
        proc, stranger = _fly(run, seed)
        assert stranger is not None
        assert proc.returncode == 0, f"seed {seed}: " + proc.stdout[-2000:] + proc.stderr[-2000:]
        assert _table(proc.stdout) == want_table, f"seed {seed}"
        assert _report(run / "run.json") == want_report, f"seed {seed}"
        host, port = stranger.address
        assert f"dropping datagrams from {host}:{port}" in proc.stderr
        dropped = re.search(r"dropped (\d+) foreign datagram\(s\)", proc.stderr)
        assert dropped is not None, proc.stderr[-2000:]
        assert 0 < int(dropped.group(1)) <= stranger.sent
        assert stranger.replies == 0                    # the ground station answered only its vehicle


# ----- the plant -----
class _Gcs:
    """A pymavlink ground station on udpout to the plant's udpin port."""

    def __init__(self, port: int) -> None:
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255,
                                               source_component=mavlink.MAV_COMP_ID_MISSIONPLANNER)

    def recv(self, kind: str, timeout_s: float, cond: Any = None, ask: Any = None) -> Any:
        """The first ``kind`` from the plant; ``ask()`` is sent now and again every 0.5 s (a request
        may be lost to a full receive buffer right after a flood)."""
        deadline = time.monotonic() + timeout_s
        next_hb = 0.0
        while time.monotonic() < deadline:
            if time.monotonic() >= next_hb:
                self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                if ask is not None:
                    ask()
                next_hb = time.monotonic() + 0.5
            m = self.conn.recv_match(type=kind, blocking=True, timeout=0.1)
            if m is not None and m.get_srcSystem() == 1 and (cond is None or cond(m)):
                return m
        raise TimeoutError(f"no {kind} from the plant within {timeout_s} s")


def test_a_plant_bound_to_its_ground_station_ignores_and_counts_a_stranger() -> None:
    port = free_udp_port()
    plant = subprocess.Popen([sys.executable, "-m", "sitl_plant", "--out", f"udpin:127.0.0.1:{port}",
                              "--max-wall-s", "120", *PLANT], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    gcs = _Gcs(port)
    stranger = Stranger(port, datagrams(7, 600, 250, 190, toward="plant"), gap_s=0.001)
    try:
        hb = gcs.recv("HEARTBEAT", 60)
        assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        mav = gcs.conn.mav

        def read_rate() -> None:
            mav.param_request_read_send(1, 1, prof.PARAM_CTRL_RATE_HZ.encode(), -1)

        assert gcs.recv("PARAM_VALUE", 10, ask=read_rate).param_value == pytest.approx(100.0)
        stranger.start()
        stranger.join(timeout=60)
        assert stranger.sent == 600
        # the stranger's datagrams were queued before these: the plant has read them when it answers
        att = gcs.recv("ATTITUDE", 10, ask=lambda: mav.command_long_send(
            1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, mavlink.MAVLINK_MSG_ID_ATTITUDE, 0, 0, 0, 0, 0, 0))
        assert att.time_boot_ms == 0                    # lockstep: not one of its setpoints stepped the plant
        assert gcs.recv("PARAM_VALUE", 10, ask=read_rate).param_value == pytest.approx(100.0)   # PARAM_SET ignored
        hb = gcs.recv("HEARTBEAT", 10)
        assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED             # its arm command too
        assert stranger.replies == 0                    # and the plant kept answering its own GCS only
    finally:
        stranger.close()
        gcs.conn.close()
        plant.terminate()
        out, err = plant.communicate(timeout=20)
    assert plant.returncode == 0, err
    host, sport = stranger.address
    assert f"dropping datagrams from {host}:{sport}" in out
    dropped = re.search(r"dropped (\d+) foreign datagram\(s\)", out)
    # all 600 unless the kernel dropped some while the plant was descheduled (UDP receive buffer full)
    assert dropped is not None and 0 < int(dropped.group(1)) <= stranger.sent, out
