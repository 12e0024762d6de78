"""The plant publishes its state on Zenoh: a real plant, a router and ``ilc-gcs watch`` as three
processes, each knowing only the router's endpoint."""
from __future__ import annotations

import sys
import time

import pytest
from plant_process import PlantProcess
from test_zenoh_session import Proc, start_router

from protocol import mavlink_profile as prof
from protocol.zenoh_config import free_tcp_endpoint


def test_plant_telemetry_reaches_watch_through_a_router() -> None:
    ep = free_tcp_endpoint()
    router = start_router(ep)
    watch = None
    try:
        plant_args = ["--autopilot", "px4", "--speed", "2", "--zenoh-connect", ep, "--vehicle-id", "os4a",
                      "--telemetry-hz", "20"]
        with PlantProcess(plant_args) as plant:
            ack = plant.command(prof.CMD_ITERATION_RESET, 3.0, 4.0, -5.0, 0.0, 1.0)
            assert ack.result == 0
            watch = Proc([sys.executable, "-m", "ilc_gcs.memory.cli", "watch", "--no-summaries", "--count", "10",
                          "--duration", "20", "--vehicle", "os4a", "--zenoh-listen", "none", "--zenoh-connect", ep],
                         "watch")
            assert watch.p.wait(timeout=30) == 0, watch.err_lines
        lines = [line for line in watch.lines if line.startswith("telemetry os4a")]
        assert len(lines) == 10, watch.lines
        times = [float(line.split()[3]) for line in lines]
        assert times == sorted(times) and times[-1] > times[0]
        # hovering where the reset put it: N 3, E 4, D -5 (within the hover's small drift)
        words = lines[-1].split()
        ned = [float(v) for v in words[words.index("ned") + 1: words.index("ned") + 4]]
        assert abs(ned[0] - 3.0) < 0.05 and abs(ned[1] - 4.0) < 0.05 and abs(ned[2] + 5.0) < 0.05, lines[-1]
        assert "thrust_norm=0.523" in lines[-1]                  # the tracked setpoint: hover thrust
    finally:
        if watch is not None:
            watch.kill()
        router.kill()


def test_plant_puts_its_attitude_memory_after_each_committed_iteration(tmp_path) -> None:
    """--learn-attitude with Zenoh: each reset commits the finished run and puts it as an
    ``attitude`` iteration record, which a separate store keeps (issue 5: 'so does the plant'),
    signed with the fleet key (--memory-key; issue 12)."""
    import os

    import numpy as np
    from test_plant_flight import HOVER, lockstep_step, reset
    from test_zenoh_session import client_options, start_store

    from ilc_gcs.memory.client import MemoryClient
    from protocol.records import RecordSignatureError
    from protocol.signing import passphrase_key
    from protocol.zenoh_config import open_session

    key_file = tmp_path / "fleet.key"
    key_file.write_text("a fleet passphrase")
    os.chmod(key_file, 0o600)
    fleet_key = passphrase_key("a fleet passphrase")
    ep = free_tcp_endpoint()
    router = start_router(ep)
    store = start_store(tmp_path / "store", connect=ep)
    try:
        args = ["--autopilot", "generic", "--clock", "lockstep", "--learn-attitude", "--learn-duration-s", "0.5",
                "--disturbance", "repetitive", "--zenoh-connect", ep, "--vehicle-id", "os4b", "--learn-mission", "hop",
                "--memory-key", str(key_file)]
        with PlantProcess(args) as plant:
            plant.command(176, 1, prof.COPTER_MODE_GUIDED_NOGPS)
            t_ms = 0
            for _ in range(3):                        # resets 2 and 3 commit iterations 1 and 2
                assert reset(plant, 0, 0, -10, 0, True).result == 0
                for _ in range(51):
                    t_ms, _ = lockstep_step(plant, 0.0, 0.0, 0.0, HOVER, t_ms)
            with open_session(client_options(ep)) as s:
                client = MemoryClient(s.session, timeout_s=10.0, fleet_key=fleet_key)
                # the plant does not wait for the store, which writes each put with fsync as it comes
                # (on a loaded machine after the last reset): ask until both are kept, bounded
                deadline = time.monotonic() + 20.0
                while True:
                    latest = client.latest("os4b", "hop", loop="attitude")
                    ks = client.list("os4b", "hop", loop="attitude")
                    kept = latest is not None and latest.k == 2 and ks == [1, 2]
                    if kept or time.monotonic() > deadline:
                        break
                    time.sleep(0.05)
                first = client.get("os4b", "hop", 1, loop="attitude")
                with pytest.raises(RecordSignatureError, match="another key"):
                    MemoryClient(s.session, timeout_s=10.0, fleet_key=bytes(32)).latest("os4b", "hop", loop="attitude")
    finally:
        store.kill()
        router.kill()
    assert latest is not None and latest.k == 2 and latest.loop == "attitude"
    assert sorted(latest.inputs) == ["u2", "u3", "u4"] and latest.units["u2"] == "N"
    assert len(latest.t_s) == 51
    # the repetitive roll disturbance was being learned: the stored roll input grew from run 1 to 2
    assert np.max(np.abs(latest.inputs["u2"])) > np.max(np.abs(first.inputs["u2"])) > 0
