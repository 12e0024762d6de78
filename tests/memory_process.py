"""Helpers for the ground-station memory tests: a plant with a tlog, ``ilc-gcs fly`` with memory on,
the records a store directory holds, and what the plant received (to prove nothing was armed).

Builds on gcs_process (plant and GCS over UDP loopback) and test_zenoh_session (Proc, router, store).
"""
from __future__ import annotations

import os
import subprocess
from pathlib import Path

from gcs_process import gcs_command

from protocol.records import IterationRecord, decode_record
from protocol.zenoh_keys import ROOT, parse_memory_key

PLANT = ["--autopilot", "px4", "--clock", "lockstep", "--disturbance", "repetitive"]
GCS_SYSID = 255


def fly(port: int, args: list[str], timeout_s: float = 120.0, env: dict[str, str] | None = None
        ) -> subprocess.CompletedProcess[str]:
    """Run ``ilc-gcs fly`` with Zenoh memory on (the embedded store unless ``args`` say otherwise);
    the heartbeat wait is 30 s unless ``args`` set it (a plant starting on a busy machine)."""
    extra = [] if "--heartbeat-timeout" in args else ["--heartbeat-timeout", "30"]
    return subprocess.run(gcs_command(port, [*args, *extra], memory=True), capture_output=True, text=True,
                          timeout=timeout_s, env={**os.environ, **(env or {})})


def stored_files(root: Path) -> dict[str, bytes]:
    """Every stored key under a store directory (no temp files) -> its exact bytes."""
    top = root / ROOT
    out = {}
    for path in sorted(top.rglob("*")) if top.exists() else []:
        if path.is_file() and not path.name.startswith("."):
            out[path.relative_to(root).as_posix()] = path.read_bytes()
    return out


def stored_records(root: Path, vehicle: str, mission: str) -> dict[str, IterationRecord]:
    """Decode (fully validate) every record of vehicle/mission on disk; keys 'latest' and 'iter/<k>'."""
    out = {}
    for key, data in stored_files(root).items():
        mk = parse_memory_key(key)
        if (mk.vehicle, mk.mission) != (vehicle, mission) or mk.kind == "summary":
            continue
        rec = decode_record(data)
        assert (rec.vehicle_id, rec.mission) == (vehicle, mission) and (mk.k is None or rec.k == mk.k), key
        out["latest" if mk.kind == "latest" else f"iter/{mk.k}"] = rec
    return out


def received_by_plant(tlog: Path) -> dict[str, int]:
    """Message type -> count of what the ground station (system 255) sent the plant, from its tlog."""
    from pymavlink import mavutil
    log = mavutil.mavlink_connection(str(tlog))
    counts: dict[str, int] = {}
    try:
        for _ in range(2_000_000):
            m = log.recv_match()
            if m is None:
                break
            if m.get_srcSystem() == GCS_SYSID:
                name = m.get_type()
                if name == "COMMAND_LONG":
                    name = f"COMMAND_LONG:{m.command}"
                counts[name] = counts.get(name, 0) + 1
    finally:
        log.close()
    return counts
