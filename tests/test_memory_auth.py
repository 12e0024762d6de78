"""Authenticated iteration memory (issue 12): forged records put by a second Zenoh peer, out-of-limits records.

Real processes: ``mavilc-store`` over loopback TCP, the plant (lockstep) over UDP loopback with a tlog,
``ilc-gcs fly --memory-key``; the forger is this test's own Zenoh session, a second peer of the store.
What the plant received (its tlog) proves that nothing was armed or steered.
"""
from __future__ import annotations

import hashlib
import os
import struct
import sys
import time
from pathlib import Path
from typing import Callable

import numpy as np
import pytest
from gcs_process import start_plant, stop
from memory_process import PLANT, fly, received_by_plant, stored_files
from plant_process import free_udp_port
from test_zenoh_session import Proc, start_store

from ilc_gcs.learning.memory import IterationMemory
from ilc_gcs.learning.quad_learner import CHANNELS
from ilc_gcs.memory.client import MemoryClient
from ilc_gcs.memory.store import DiskStore
from ilc_gcs.memory.sync import RecordContext
from protocol.records import IterationRecord, RecordSignatureError, encode_record, record_signer, verify_record
from protocol.summary import IterationSummary
from protocol.zenoh_config import ZenohOptions, free_tcp_endpoint, open_session
from protocol.zenoh_keys import iteration_key, latest_key

pytestmark = pytest.mark.timeout(240)
ARM = "COMMAND_LONG:400"          # MAV_CMD_COMPONENT_ARM_DISARM
FLEET_KEY = bytes(range(32))
N_TAKEOFF = 501                   # take-off at 100 Hz


def _key_file(tmp_path: Path, key: bytes = FLEET_KEY, name: str = "fleet.key") -> Path:
    path = tmp_path / name
    path.write_text(key.hex())
    os.chmod(path, 0o600)
    return path


def _memory_record(k: int, u1_m_s2: float = 9.81, ux: float = 0.0, vehicle: str = "q1") -> IterationRecord:
    """A valid take-off memory after iteration k (hover thrust, ``ux`` over 0.1 s) as a record."""
    t = np.arange(N_TAKEOFF) * 0.01
    ctx = RecordContext(vehicle, "takeoff", "spd", {"kp_on": [1.0] * 5}, {"name": "bounded"}, {}, {})
    mem = IterationMemory.zeros(t, CHANNELS)
    mem.u[:, 0] = u1_m_s2
    mem.u[200:210, 1] = ux
    mem.k, mem.schedule_factor, mem.last_max_error, mem.history = k, float(k), 0.01, [0.02, 0.01][:k]
    return ctx.record(mem, IterationSummary(k, .01, .01, .01, 1, 1, 1, 5, .1), 1.7e9)


def _forged(kind: str) -> bytes:
    """Right format and SHA-256: unsigned, or a genuine signature block under altered content."""
    rec = _memory_record(2)
    if kind == "unsigned":
        return encode_record(rec)
    genuine = encode_record(_memory_record(2, u1_m_s2=9.0), FLEET_KEY)
    body = encode_record(rec)[:-32]
    magic, version, _flags, head, data = struct.unpack_from("<4sHHII", body)
    body = struct.pack("<4sHHII", magic, version, 1, head, data) + body[16:] + genuine[-72:-32]
    return body + hashlib.sha256(body).digest()


def _put_as_second_peer(ep: str, keys: list[str], payload: bytes, arrived: Callable[[], bool]) -> None:
    """Put ``payload`` on ``keys`` from a peer of our own until ``arrived()`` (bounded; puts are idempotent,
    and the session stays open until then, so nothing is lost in a closing session)."""
    with open_session(ZenohOptions(listen=("none",), connect=(ep,))) as peer:
        deadline = time.monotonic() + 30
        next_put = 0.0
        while not arrived():
            assert time.monotonic() < deadline, f"the store never received the put on {keys}"
            if time.monotonic() >= next_put:
                for key in keys:
                    peer.session.put(key, payload)
                next_put = time.monotonic() + 1.0
            time.sleep(0.05)


def _fly_refused(tmp_path: Path, args: list[str]) -> tuple[str, str]:
    """``ilc-gcs fly`` against a plant with a tlog: exit 2, no iteration, nothing armed; (stdout, stderr)."""
    tlog = tmp_path / "plant.tlog"
    port = free_udp_port()
    plant = start_plant(port, [*PLANT, "--tlog", str(tlog)])
    try:
        proc = fly(port, [*args, "--heartbeat-timeout", "30"], timeout_s=90)
    finally:
        stop(plant)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "connected: system 1" in proc.stdout and " iter " not in proc.stdout
    seen = received_by_plant(tlog)
    assert seen.get("HEARTBEAT", 0) > 0, seen
    assert ARM not in seen and "SET_ATTITUDE_TARGET" not in seen, seen     # never armed nor steered
    return proc.stdout, proc.stderr


@pytest.mark.parametrize("kind", ["unsigned", "forged"])
def test_a_forged_record_put_by_a_second_peer_is_refused_and_nothing_is_armed(tmp_path: Path, kind: str) -> None:
    root = tmp_path / "store"
    ep = free_tcp_endpoint()
    store = start_store(root, listen=ep)                 # a store without the key keeps what it is given
    try:
        _put_as_second_peer(ep, [iteration_key("q1", "takeoff", 2), latest_key("q1", "takeoff")], _forged(kind),
                            lambda: latest_key("q1", "takeoff") in stored_files(root))
        _, stderr = _fly_refused(tmp_path, ["--mission", "takeoff", "--vehicle-id", "q1", "--no-store", "--resume",
                                            "--zenoh-connect", ep, "--memory-key", str(_key_file(tmp_path))])
    finally:
        store.kill()
    why = "record is unsigned" if kind == "unsigned" else "record signature does not verify: forged or altered"
    print(f"{kind}: {stderr.strip()}")
    assert latest_key("q1", "takeoff") in stderr and why in stderr


def test_a_store_with_the_key_refuses_unsigned_puts_and_files(tmp_path: Path) -> None:
    root = tmp_path / "store"
    DiskStore(root).put(latest_key("q2", "takeoff"), encode_record(_memory_record(2, vehicle="q2")))  # old, unsigned
    ep = free_tcp_endpoint()
    store = Proc([sys.executable, "-m", "ilc_gcs.memory.store.cli", "--root", str(root), "--zenoh-listen", ep,
                  "--memory-key", str(_key_file(tmp_path))], "store")
    try:
        assert "records=signed only" in store.wait_line("mavilc-store ready", timeout_s=30)
        _put_as_second_peer(ep, [iteration_key("q1", "takeoff", 1)], encode_record(_memory_record(1)),
                            lambda: any("refused put on mavilc/q1/ilc/takeoff/iter/1" in line
                                        for line in store.err_lines))
        assert iteration_key("q1", "takeoff", 1) not in stored_files(root)
        with open_session(ZenohOptions(listen=("none",), connect=(ep,))) as peer:
            client = MemoryClient(peer.session, timeout_s=10, fleet_key=FLEET_KEY)
            client.put_record(_memory_record(1))           # signed by the client, confirmed by the store
            with pytest.raises(RecordSignatureError, match="the store refused its file: record is unsigned"):
                client.latest("q2", "takeoff")
    finally:
        store.kill()
    stored = stored_files(root)
    assert stored[latest_key("q1", "takeoff")] == encode_record(_memory_record(1), FLEET_KEY)
    assert verify_record(stored[iteration_key("q1", "takeoff", 1)], FLEET_KEY).k == 1
    assert record_signer(stored[latest_key("q2", "takeoff")]) == "unsigned"       # refused, not deleted


@pytest.mark.parametrize("case", ["thrust", "tilt"])
def test_an_out_of_limits_record_is_refused_even_when_correctly_signed(tmp_path: Path, case: str) -> None:
    root = tmp_path / "store"
    rec = _memory_record(2, u1_m_s2=25.0) if case == "thrust" else _memory_record(2, ux=0.8)   # 1.33 x max; 53 deg
    disk = DiskStore(root)
    for key in (iteration_key("q1", "takeoff", 2), latest_key("q1", "takeoff")):
        disk.put(key, encode_record(rec, FLEET_KEY))
    stdout, stderr = _fly_refused(tmp_path, ["--mission", "takeoff", "--vehicle-id", "q1", "--store-root", str(root),
                                             "--resume", "--memory-key", str(_key_file(tmp_path))])
    print(f"{case}: {stderr.strip()}")
    assert "resuming q1/takeoff after iteration 2" in stdout         # the signature was good ...
    assert "refusing the memory: the memory after iteration 2 asks for" in stderr     # ... the inputs are not
    if case == "thrust":
        assert "of the maximum at t = 0.00 s (u1 = 25.000 m/s^2" in stderr and "allowed [0, 1]" in stderr
    else:
        assert "asks for a tilt of 53.1 deg" in stderr and "the bound is 45 deg" in stderr


def test_a_run_with_the_key_stores_only_signed_records(tmp_path: Path) -> None:
    root = tmp_path / "store"
    port = free_udp_port()
    plant = start_plant(port, PLANT)
    try:
        proc = fly(port, ["--mission", "takeoff", "--vehicle-id", "q3", "--iterations", "1", "--store-root", str(root),
                          "--memory-key", str(_key_file(tmp_path))])
    finally:
        stop(plant)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "records signed with the fleet key, unsigned refused" in proc.stdout
    records = {k: v for k, v in stored_files(root).items() if not k.endswith("/summary")}
    assert sorted(records) == [iteration_key("q3", "takeoff", 1), latest_key("q3", "takeoff")]
    for data in records.values():
        assert verify_record(data, FLEET_KEY).k == 1
        with pytest.raises(RecordSignatureError, match="another key"):
            verify_record(data, bytes(32))
