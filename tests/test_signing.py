"""MAVLink 2 signing (issue 12, first part): key files, and a signing plant that acts on nothing unsigned.

Process test: ``sitl-plant --signing-key K --require-signing`` in lockstep, a signed ``ilc-gcs fly``
flying the take-off through a relay that, after each datagram it forwards to the plant, injects one
of its own from the same address (the attacker on the path): 10,000 COMMAND_LONG (arm, OFFBOARD,
iteration reset), SET_ATTITUDE_TARGET and PARAM_SET frames, unsigned, signed with a wrong key,
replays of the ground station's own signed frames, signed with the right key but an old timestamp,
and signed on a new link with a timestamp over a minute old. None may act: lockstep would step on a
setpoint, a reset or PARAM_SET would change the run, so the table must equal an unsigned run's to
the last digit; the plant's counters must match what was injected, reason by reason.
"""
from __future__ import annotations

import json
import os
import random
import re
import socket
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from gcs_process import gcs_command, stop
from plant_process import free_udp_port, mavlink
from udp_relay import TO_GCS, UdpRelay

from protocol import mavlink_profile as prof
from protocol.signing import SigningKeyError, load_signing_key, now_ticks, passphrase_key

pytestmark = pytest.mark.timeout(300)
PLANT = ["--autopilot", "px4", "--clock", "lockstep", "--disturbance", "repetitive"]
FLY = ["--mission", "takeoff", "--law", "spd", "--iterations", "2"]
FRAMES_PER_DATAGRAM = 10
ATTACK_FRAMES = 10_000


# ----- key files -----
def _key_file(tmp: Path, content: bytes, mode: int = 0o600) -> Path:
    p = tmp / "key"
    p.write_bytes(content)
    os.chmod(p, mode)
    return p


def test_key_file_formats(tmp_path: Path) -> None:
    raw = bytes(range(32))
    assert load_signing_key(_key_file(tmp_path, raw)) == raw
    assert load_signing_key(_key_file(tmp_path, (raw.hex() + "\n").encode())) == raw
    assert load_signing_key(_key_file(tmp_path, b"my secret words\n")) == passphrase_key("my secret words")
    import hashlib
    assert passphrase_key("abc") == hashlib.sha256(b"abc").digest()      # MAVProxy's signing setup hashing


@pytest.mark.parametrize("mode", [0o640, 0o604, 0o660])
def test_a_key_file_others_can_read_is_refused(tmp_path: Path, mode: int) -> None:
    with pytest.raises(SigningKeyError, match="chmod 600"):
        load_signing_key(_key_file(tmp_path, bytes(32), mode))


def test_plant_refuses_a_readable_key_with_a_clear_error(tmp_path: Path) -> None:
    key = _key_file(tmp_path, b"passphrase\n", 0o644)
    proc = subprocess.run([sys.executable, "-m", "sitl_plant", "--signing-key", str(key), "--max-wall-s", "5"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "accessible by others" in proc.stderr and "chmod 600" in proc.stderr


# ----- the attacker on the path -----
def _signed(mav_key: bytes, link_id: int, timestamp: int, msgs: list[Any], src: tuple[int, int] = (255, 190)) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
    mav.signing.secret_key = mav_key
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = timestamp
    return b"".join(bytes(m.pack(mav)) for m in msgs)


def _attack_messages(rng: random.Random) -> list[Any]:
    pick = rng.randrange(5)
    if pick == 0:
        return [mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196,
                                                     0, 0, 0, 0, 0)]                    # forced disarm
    if pick == 1:
        return [mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0,
                                                     prof.PX4_DO_SET_MODE_BASE, 4, 3, 0, 0, 0, 0)]
    if pick == 2:
        return [mavlink.MAVLink_command_long_message(1, 1, prof.CMD_ITERATION_RESET, 0, 3, 3, -5, 0, 1, 0, 0)]
    if pick == 3:
        return [mavlink.MAVLink_param_set_message(1, 1, prof.PARAM_CTRL_RATE_HZ.encode(), 50.0,
                                                  mavlink.MAV_PARAM_TYPE_REAL32)]
    return [mavlink.MAVLink_set_attitude_target_message(0, 1, 1, prof.TYPEMASK_BODY_RATES_IGNORE,
                                                        [0.9, 0.1, 0.3, 0.0], 0, 0, 0, rng.random())]


class Attacker:
    """Makes the injected frames, each kind counted by the reason the plant must give."""

    def __init__(self, key: bytes, seed: int) -> None:
        self.key = key
        self.wrong = bytes(b ^ 0x5A for b in key)
        self.rng = random.Random(seed)
        self.captured: list[bytes] = []          # the GCS's own signed frames, seen on the path
        self.expected = {"unsigned": 0, "bad signature": 0, "old timestamp": 0, "unknown link": 0}
        self.frames = 0

    def capture(self, data: bytes) -> None:
        if len(self.captured) < 200 and data[:1] == b"\xfd" and data[2] & 1:
            self.captured.append(data)

    def datagram(self) -> bytes:
        out = b""
        for _ in range(FRAMES_PER_DATAGRAM):
            kind = self.rng.randrange(5)
            if kind == 3 and not self.captured:
                kind = 0
            msgs = _attack_messages(self.rng)
            if kind == 0:
                out += b"".join(bytes(m.pack(mavlink.MAVLink(None, srcSystem=255, srcComponent=190))) for m in msgs)
                self.expected["unsigned"] += 1
            elif kind == 1:
                out += _signed(self.wrong, 0, now_ticks() + 10 ** 9, msgs)      # wrong key, far-future stamp
                self.expected["bad signature"] += 1
            elif kind == 2:
                out += _signed(self.key, 0, now_ticks() - 100 * 6000 * 1000, msgs)   # the GCS's stream, old stamp
                self.expected["old timestamp"] += 1
            elif kind == 3:
                out += self.rng.choice(self.captured)                           # a replay
                self.expected["old timestamp"] += 1
            else:
                out += _signed(self.key, 7, now_ticks() - 2 * 6000 * 1000, msgs)   # new link, 2 min old
                self.expected["unknown link"] += 1
            self.frames += 1
        return out


class AttackPolicy:
    """A udp_relay policy: after each datagram forwarded to the plant, one from the attacker (same socket)."""

    def __init__(self, attacker: Attacker) -> None:
        self.attacker = attacker

    def route(self, direction: str, data: bytes) -> list[tuple[float, bytes]]:
        if direction == TO_GCS:
            return [(0.0, data)]
        self.attacker.capture(data)
        if self.attacker.frames < ATTACK_FRAMES:
            return [(0.0, data), (0.0, self.attacker.datagram())]
        return [(0.0, data)]


def _table(stdout: str) -> list[str]:
    lines = stdout.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("k ") and "|e_x| (m)" in line)
    end = next(i for i in range(start, len(lines)) if lines[i].startswith("simulated"))
    return lines[start:end]


def _run(plant_args: list[str], gcs_args: list[str], attacker: Attacker | None,
         tmp: Path) -> tuple[subprocess.CompletedProcess[str], str]:
    gcs_port = free_udp_port()
    relay = UdpRelay(gcs_port, AttackPolicy(attacker)) if attacker is not None else None
    port = relay.port if relay is not None else gcs_port
    if relay is not None:
        relay.start()
    plant = subprocess.Popen([sys.executable, "-m", "sitl_plant", "--out", f"udpout:127.0.0.1:{port}",
                              "--max-wall-s", "200", *plant_args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True)
    try:
        proc = subprocess.run(gcs_command(gcs_port, [*FLY, "--json", str(tmp / "run.json"), *gcs_args]),
                              capture_output=True, text=True, timeout=200)
    finally:
        if relay is not None:
            relay.close()
        plant.terminate()
        out, _ = plant.communicate(timeout=20)
        stop(plant)
    return proc, out


def test_signing_plant_acts_on_no_forged_frame_while_a_signed_gcs_flies(tmp_path: Path) -> None:
    key = _key_file(tmp_path, b"correct horse battery staple\n")
    (tmp_path / "clean").mkdir()
    clean, _ = _run(PLANT, [], None, tmp_path / "clean")
    assert clean.returncode == 0, clean.stderr[-2000:]
    attacker = Attacker(load_signing_key(key), seed=3)
    signing = ["--signing-key", str(key)]
    proc, plant_log = _run([*PLANT, *signing, "--require-signing"], signing, attacker, tmp_path)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:] + plant_log[-2000:]
    assert attacker.frames == ATTACK_FRAMES
    assert _table(proc.stdout) == _table(clean.stdout)      # no step, reset, mode or PARAM_SET of theirs acted
    assert "[vehicle] Signing rejected" in proc.stdout        # the plant's STATUSTEXT summary reached the GCS
    got = re.search(r"signing: rejected (\d+) frame\(s\) \(unsigned (\d+), bad signature (\d+), "
                    r"old timestamp (\d+), unknown link (\d+)\)", plant_log)
    assert got is not None, plant_log[-2000:]
    names = ["unsigned", "bad signature", "old timestamp", "unknown link"]
    counts = dict(zip(names, map(int, got.groups()[1:]), strict=True))
    assert counts == attacker.expected
    assert int(got.group(1)) == ATTACK_FRAMES
    state = json.loads((tmp_path / "key.state").read_text())
    assert state["timestamp"] > 0 and [0, 255, 190] in [s[:3] for s in state["streams"]]


def test_unsigned_gcs_cannot_fly_a_signing_plant(tmp_path: Path) -> None:
    key = _key_file(tmp_path, bytes(range(32)))
    proc, plant_log = _run([*PLANT, "--signing-key", str(key), "--require-signing"], ["--heartbeat-timeout", "5"],
                           None, tmp_path)
    assert proc.returncode == 3, proc.stdout + proc.stderr
    assert "iter" not in proc.stdout                         # nothing was flown
    assert "rejecting frames: unsigned" in plant_log


def test_setup_signing_only_over_a_signed_link(tmp_path: Path) -> None:
    from plant_process import PlantProcess
    old, new = bytes(range(32)), bytes(range(100, 132))
    key = _key_file(tmp_path, old)
    with PlantProcess(["--signing-key", str(key)], signing_key=None) as plant:     # unsigned accepted, logged once
        plant.conn.mav.setup_signing_send(1, 1, list(new), 0)                        # unsigned: refused
        assert plant.statustext("only over a signed link") is not None
        assert key.read_bytes() == old
    with PlantProcess(["--signing-key", str(key), "--require-signing"], signing_key=old) as plant:
        plant.conn.mav.setup_signing_send(1, 1, list(new), now_ticks())             # signed with the old key
        plant.conn.mav.signing.secret_key = new                                      # what the plant now signs with
        assert plant.statustext("Signing key changed") is not None
        assert key.read_bytes() == new and (key.stat().st_mode & 0o077) == 0
        assert plant.param(prof.PARAM_CTRL_RATE_HZ) is not None                      # the new key flies


# MAVProxy is in the test extra: its mavproxy.py sits beside this interpreter (a venv's bin/), whether or not
# the venv is activated; MAVPROXY=/path/to/mavproxy.py picks another
_BESIDE = Path(sys.executable).parent / "mavproxy.py"
MAVPROXY = os.environ.get("MAVPROXY", str(_BESIDE) if _BESIDE.exists() else "mavproxy.py")


@pytest.mark.skipif(__import__("shutil").which(MAVPROXY) is None,
                    reason="MAVProxy is not installed "
                           "(pip install -e '.[test]' installs it; MAVPROXY=/path/to/mavproxy.py)")
@pytest.mark.parametrize("signed", [True, False], ids=["signing-setup", "no-signing"])
def test_mavproxy_controls_a_signing_plant_only_with_signing_setup(tmp_path: Path, signed: bool) -> None:
    key = _key_file(tmp_path, b"staple-horse-42\n")          # MAVProxy hashes the first word only: no spaces
    port = free_udp_port()
    plant = subprocess.Popen([sys.executable, "-m", "sitl_plant", "--out", f"udpout:127.0.0.1:{port}", "--autopilot",
                              "ardupilot", "--signing-key", str(key), "--require-signing", "--max-wall-s", "60"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        cmd = "signing setup staple-horse-42" if signed else "status"
        with open(tmp_path / "mp.out", "w") as session_log:
            try:
                subprocess.run([MAVPROXY, f"--master=udpin:127.0.0.1:{port}", f"--state-basedir={tmp_path}",
                                "--non-interactive", f"--cmd={cmd}"], stdout=session_log, stderr=subprocess.STDOUT,
                               timeout=15, cwd=tmp_path)
            except subprocess.TimeoutExpired:
                pass                                        # MAVProxy runs until stopped: 15 s is the session
    finally:
        plant.terminate()
        out, _ = plant.communicate(timeout=20)
    session = (tmp_path / "mp.out").read_text()
    assert "Detected vehicle 1:1" in session
    if signed:
        assert re.search(r"Received \d+ parameters", session), session[-2000:]
    else:
        assert "parameters" not in session.replace("Received 0 parameters", "")
        assert "rejecting frames: unsigned" in out


def test_with_a_key_an_unsigned_heartbeat_cannot_bind_the_link(tmp_path: Path) -> None:
    from gcs_process import start_plant

    from ilc_gcs.link import LinkOptions, VehicleLink
    key = _key_file(tmp_path, bytes(range(32)))
    port = free_udp_port()
    forged = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 4, 3)
    with VehicleLink(LinkOptions(connect=f"udpin:127.0.0.1:{port}", signing_key_path=str(key),
                                 heartbeat_timeout_s=30)) as link, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as stranger:
        stranger.bind(("127.0.0.1", 0))
        stranger.sendto(bytes(forged.pack(mavlink.MAVLink(None, srcSystem=1, srcComponent=1))), ("127.0.0.1", port))
        link.poll(1.0)                                   # the stranger's unsigned heartbeat is read first
        assert link.binding is not None and link.binding.peer is None and link.heartbeat is None
        assert link.signing is not None and link.signing.rejected["unsigned"] == 1
        plant = start_plant(port, ["--autopilot", "px4", "--signing-key", str(key)])
        try:
            link.connect()
            assert link.binding.peer is not None and link.binding.peer != stranger.getsockname()
        finally:
            stop(plant)


def test_a_frame_replayed_after_a_plant_restart_is_refused(tmp_path: Path) -> None:
    from plant_process import PlantProcess
    key_bytes = bytes(range(7, 39))
    key = _key_file(tmp_path, key_bytes)
    args = ["--signing-key", str(key), "--require-signing"]
    mav = mavlink.MAVLink(None, srcSystem=250, srcComponent=190)       # a second stream (link 3) on the bound socket
    mav.signing.secret_key = key_bytes
    mav.signing.sign_outgoing = True
    mav.signing.link_id = 3
    mav.signing.timestamp = now_ticks()
    recorded = bytes(mavlink.MAVLink_param_set_message(1, 1, prof.PARAM_FS_HOLD_S.encode(), 1.5,
                                                       mavlink.MAV_PARAM_TYPE_REAL32).pack(mav))
    with PlantProcess(args, signing_key=key_bytes) as plant:
        plant.conn.port.sendto(recorded, ("127.0.0.1", plant.port))
        hold = plant.recv("PARAM_VALUE", 5, lambda m: m.param_id == prof.PARAM_FS_HOLD_S)
        assert hold.param_value == pytest.approx(1.5)
        plant.conn.mav.param_set_send(1, 1, prof.PARAM_FS_HOLD_S.encode(), 0.7, mavlink.MAV_PARAM_TYPE_REAL32)
        hold = plant.recv("PARAM_VALUE", 5, lambda m: m.param_id == prof.PARAM_FS_HOLD_S)
        assert hold.param_value == pytest.approx(0.7)
    with PlantProcess([*args, "--param", f"{prof.PARAM_FS_HOLD_S}=0.7"], signing_key=key_bytes) as plant:
        plant.conn.port.sendto(recorded, ("127.0.0.1", plant.port))   # the replay, first frame of its stream
        assert plant.param(prof.PARAM_FS_HOLD_S).param_value == pytest.approx(0.7)    # not acted on
        assert plant.proc is not None
        plant.proc.terminate()
        out, _ = plant.proc.communicate(timeout=20)
    assert "rejected 1 frame(s) (unsigned 0, bad signature 0, old timestamp 1, unknown link 0)" in out.decode()
