"""ilc-gcs fly keeps what it learns in Zenoh: kill and resume, warm start, bad records, through a router.

Real processes: the plant (lockstep, eq. 5.2 disturbance) over UDP loopback, ``ilc-gcs fly`` with
its embedded store (or ``--no-store`` and a ``mavilc-store`` process behind a router), real Zenoh
sessions on loopback TCP with free ports. Every record found on disk is decoded (checksum,
version, lengths, finite values) before it is believed.
"""
from __future__ import annotations

import json
import signal
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from gcs_process import gcs_command, max_errors, read_report, start_plant, stop
from memory_process import PLANT, fly, received_by_plant, stored_files, stored_records
from plant_process import free_udp_port
from test_zenoh_session import Proc, start_router, start_store

from ilc_gcs.learning.memory import IterationMemory
from ilc_gcs.learning.quad_learner import CHANNELS
from ilc_gcs.memory.store import DiskStore
from ilc_gcs.memory.sync import RecordContext
from protocol.records import _frame, _header, encode_record
from protocol.summary import IterationSummary
from protocol.zenoh_config import ZenohOptions, free_tcp_endpoint, open_session
from protocol.zenoh_keys import iteration_key, latest_key, summary_key

pytestmark = pytest.mark.timeout(240)
ARM = "COMMAND_LONG:400"          # MAV_CMD_COMPONENT_ARM_DISARM
# Resumed vs uninterrupted iteration 3 and 4 (circle, lockstep): measured difference 0 (bit-identical
# summaries and learned tables: the restored memory is exact and the plant's reset is deterministic).
RESUME_MATCH_REL = 1e-9


def test_killed_mid_iteration_resumes_at_the_next_iteration(tmp_path: Path) -> None:
    root = tmp_path / "store"
    common = ["--mission", "circle", "--law", "spd", "--store-root", str(root)]
    port = free_udp_port()
    plant = start_plant(port, PLANT)
    try:
        first = Proc(gcs_command(port, [*common, "--vehicle-id", "q1", "--iterations", "6"], memory=True), "gcs")
        try:
            first.wait_line("circle iter   2", timeout_s=120)      # printed only once record 2 is on disk
            time.sleep(0.25)                                      # iteration 3 (20 s simulated, ~1 s wall) runs
        finally:
            first.kill(signal.SIGKILL)
        assert first.p.returncode == -signal.SIGKILL
        assert not any("iter   3" in line for line in first.lines), first.lines
        before = stored_files(root)
        recs = stored_records(root, "q1", "circle")
        assert sorted(recs) == ["iter/1", "iter/2", "latest"] and recs["latest"].k == 2   # nothing of iteration 3
        resumed = fly(port, [*common, "--vehicle-id", "q1", "--resume", "--iterations", "2",
                             "--json", str(tmp_path / "resumed.json")])
    finally:
        stop(plant)
    assert resumed.returncode == 0, resumed.stdout + resumed.stderr
    assert "resuming q1/circle after iteration 2: next is iteration 3" in resumed.stdout
    report = read_report(tmp_path / "resumed.json")
    assert [it["k"] for it in report["iterations"]] == [3, 4]
    after = stored_files(root)
    for k in (1, 2):                                              # completed iterations kept, bit for bit
        key = iteration_key("q1", "circle", k)
        assert after[key] == before[key]
    recs = stored_records(root, "q1", "circle")                   # every record decodes
    assert sorted(recs) == ["iter/1", "iter/2", "iter/3", "iter/4", "latest"]
    assert after[latest_key("q1", "circle")] == after[iteration_key("q1", "circle", 4)]
    history = recs["iter/4"].schedule["history_m"]               # the schedule state went on, too
    assert len(history) == 4 and history[:2] == recs["iter/2"].schedule["history_m"]

    # the same mission flown without interruption on a fresh plant, same store, another vehicle id
    port = free_udp_port()
    plant = start_plant(port, PLANT)
    try:
        ref = fly(port, [*common, "--vehicle-id", "ref", "--iterations", "4", "--json", str(tmp_path / "ref.json")])
    finally:
        stop(plant)
    assert ref.returncode == 0, ref.stdout + ref.stderr
    e_ref = max_errors(read_report(tmp_path / "ref.json"))
    e_res = max_errors(report)
    rel = [abs(a - b) / b for a, b in zip(e_res, e_ref[2:], strict=True)]
    ref_recs = stored_records(root, "ref", "circle")
    table_rel = [float(np.max(np.abs(recs[f"iter/{k}"].inputs[ch] - ref_recs[f"iter/{k}"].inputs[ch]))
                       / (np.max(np.abs(ref_recs[f"iter/{k}"].inputs[ch])) + 1e-12)) for k in (3, 4) for ch in CHANNELS]
    print(f"max error, resumed k=3,4: {e_res}; uninterrupted: {e_ref[2:]}; relative difference {rel}; "
          f"learned tables max relative difference {max(table_rel):.3g}")
    assert e_ref[2] < e_ref[1] / 5                                # iteration 3 is well into learning
    assert max(rel) <= RESUME_MATCH_REL and max(table_rel) <= RESUME_MATCH_REL


def test_warm_start_from_another_vehicle_starts_far_below_a_cold_start(tmp_path: Path) -> None:
    root = tmp_path / "store"
    common = ["--mission", "takeoff", "--law", "spd", "--store-root", str(root)]
    port = free_udp_port()
    plant = start_plant(port, PLANT)                               # MAVLink system 1: vehicle id sys1
    try:
        cold = fly(port, [*common, "--iterations", "3", "--json", str(tmp_path / "cold.json")])
    finally:
        stop(plant)
    assert cold.returncode == 0, cold.stdout + cold.stderr
    port = free_udp_port()
    plant = start_plant(port, [*PLANT, "--sysid", "2"])            # a second vehicle: sys2
    try:
        warm = fly(port, [*common, "--warm-start-from", "sys1/takeoff", "--iterations", "1",
                          "--json", str(tmp_path / "warm.json")])
    finally:
        stop(plant)
    assert warm.returncode == 0, warm.stdout + warm.stderr
    assert "warm start of sys2/takeoff from sys1/takeoff after its iteration 3" in warm.stdout
    e_cold = max_errors(read_report(tmp_path / "cold.json"))
    e_warm = max_errors(read_report(tmp_path / "warm.json"))
    ratio = e_cold[0] / e_warm[0]
    print(f"first-iteration max error: cold {e_cold[0]:.3e} m, warm-started {e_warm[0]:.3e} m, ratio {ratio:.0f}x")
    assert ratio > 5.0
    recs = stored_records(root, "sys2", "takeoff")
    assert sorted(recs) == ["iter/1", "latest"] and recs["latest"].k == 1
    assert recs["iter/1"].schedule["factor"] == 1.0 and recs["iter/1"].schedule["history_m"] == [e_warm[0]]
    assert sorted(stored_records(root, "sys1", "takeoff")) == ["iter/1", "iter/2", "iter/3", "latest"]


def _store_with_memory(root: Path, vehicle: str, mission: str, n: int) -> dict[str, bytes]:
    """Records k = 1, 2 of a synthetic but valid memory on a grid of n samples, written as a store would."""
    t = np.arange(n) * 0.01
    ctx = RecordContext(vehicle, mission, "spd", {"kp_on": [1.0] * 5}, {"name": "bounded"}, {}, {})
    disk = DiskStore(root)
    files = {}
    for k in (1, 2):
        mem = IterationMemory.zeros(t, CHANNELS)
        mem.u[:, 0] = 9.81
        mem.k, mem.schedule_factor, mem.last_max_error, mem.history = k, float(k), 0.01, [0.02, 0.01][:k]
        data = encode_record(ctx.record(mem, IterationSummary(k, .01, .01, .01, 1, 1, 1, 5, .1), 1.7e9))
        for key in ([iteration_key(vehicle, mission, k)] + ([latest_key(vehicle, mission)] if k == 2 else [])):
            disk.put(key, data)
            files[key] = data
    return files


def _corrupt(path: Path) -> str:
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x01
    path.write_bytes(bytes(data))
    return "SHA-256 checksum mismatch"


def _version_3(path: Path) -> str:
    from protocol.records import decode_record
    header, arrays = _header(decode_record(path.read_bytes()))
    path.write_bytes(_frame(header, arrays, 3))                   # well framed, checksum right, version 3
    return "record has schema version 3"


@pytest.mark.parametrize("case", ["corrupt", "version", "unfit", "no-store", "external-corrupt"])
def test_bad_memory_is_refused_and_nothing_is_armed(tmp_path: Path, case: str) -> None:
    root = tmp_path / "store"
    files = _store_with_memory(root, "q1", "takeoff", 501)        # take-off at 100 Hz: 501 samples
    key = latest_key("q1", "takeoff")
    args = ["--mission", "takeoff", "--vehicle-id", "q1", "--store-root", str(root), "--resume"]
    if case == "corrupt":
        needle = _corrupt(root / key)
    elif case == "version":
        needle = _version_3(root / key)
    elif case == "unfit":                                         # the circle lasts 20 s: 2001 samples
        args = ["--mission", "circle", "--vehicle-id", "q2", "--store-root", str(root),
                "--warm-start-from", "q1/takeoff"]
        key, needle = "q1/takeoff k=2 is on a grid of 501 samples", "this mission's grid has 2001"
    elif case == "no-store":                                      # --no-store, and no store anywhere
        args = ["--mission", "takeoff", "--vehicle-id", "q1", "--no-store", "--resume", "--memory-timeout", "1"]
        key, needle = "no memory store answers queries on mavilc/q1/ilc/takeoff/latest", "start mavilc-store"
    else:                  # a mavilc-store process refuses the corrupt latest and says why when asked
        _corrupt(root / key)
        ep = free_tcp_endpoint()
        store = start_store(root, listen=ep)
        args = ["--mission", "takeoff", "--vehicle-id", "q1", "--no-store", "--resume", "--zenoh-connect", ep]
        needle = "the store refused its file: record corrupt: SHA-256 checksum mismatch"
    tlog = tmp_path / "plant.tlog"
    port = free_udp_port()
    plant = start_plant(port, [*PLANT, "--tlog", str(tlog)])
    try:
        t0 = time.monotonic()
        proc = fly(port, [*args, "--heartbeat-timeout", "30"], timeout_s=90)
        elapsed = time.monotonic() - t0
    finally:
        stop(plant)
        if case == "external-corrupt":
            store.kill()
    print(f"{case}: exit {proc.returncode} after {elapsed:.1f} s: {proc.stderr.strip()}")
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert key in proc.stderr and needle in proc.stderr
    assert "connected: system 1" in proc.stdout and " iter " not in proc.stdout
    seen = received_by_plant(tlog)
    assert seen.get("HEARTBEAT", 0) > 0, seen                     # the plant heard the ground station ...
    assert ARM not in seen and "SET_ATTITUDE_TARGET" not in seen, seen   # ... which never armed nor steered
    if case in ("corrupt", "version"):
        assert (root / iteration_key("q1", "takeoff", 1)).read_bytes() == files[iteration_key("q1", "takeoff", 1)]


def test_through_a_router_the_records_land_in_the_separate_store(tmp_path: Path) -> None:
    ep = free_tcp_endpoint()
    root = tmp_path / "separate-store"
    home = tmp_path / "home"
    procs: list[Proc] = []
    plant = None
    try:
        procs.append(start_router(ep))
        watch = Proc([sys.executable, "-m", "ilc_gcs.cli", "watch", "--vehicle", "q9", "--no-telemetry",
                      "--count", "2", "--duration", "120", "--zenoh-connect", ep, "--zenoh-listen", "none"], "watch")
        procs.append(watch)
        with open_session(ZenohOptions(listen=("none",), connect=(ep,))) as probe:   # watch subscribed?
            with probe.session.declare_publisher(summary_key("q9", "takeoff")) as pub:
                deadline = time.monotonic() + 30
                while not pub.matching_status.matching:
                    assert time.monotonic() < deadline, "watch never subscribed through the router"
                    time.sleep(0.05)
        procs.append(start_store(root, connect=ep))
        port = free_udp_port()
        plant = start_plant(port, PLANT)
        proc = fly(port, ["--mission", "takeoff", "--vehicle-id", "q9", "--iterations", "2", "--no-store",
                          "--zenoh-connect", ep], env={"HOME": str(home)})
        assert proc.returncode == 0, proc.stdout + proc.stderr
        watch.wait_line("summary q9/takeoff iter   2", timeout_s=30)
    finally:
        stop(plant)
        for p in reversed(procs):
            p.kill()
    assert "external store through Zenoh" in proc.stdout
    recs = stored_records(root, "q9", "takeoff")
    assert sorted(recs) == ["iter/1", "iter/2", "latest"] and recs["latest"].k == 2
    assert recs["iter/2"].units["u1"] == "m/s^2" and recs["iter/2"].vehicle_params["profile"] == "plant"
    assert not (home / ".local" / "share" / "mavilc").exists()   # no embedded store at the default root
    gcs_lines = [line[line.index(" iter "):] for line in proc.stdout.splitlines() if line.startswith("takeoff iter ")]
    watched = [line[line.index(" iter "):] for line in watch.lines if line.startswith("summary q9/takeoff iter ")]
    assert watched == gcs_lines and len(watched) == 2             # the same lines, through the router
    meta = json.loads(json.dumps(recs["latest"].mission_params))
    assert meta["name"] == "takeoff" and meta["n_samples"] == 501


def test_store_lost_mid_run_ends_the_run_safely_without_a_false_progress_line(tmp_path: Path) -> None:
    ep = free_tcp_endpoint()
    store = start_store(tmp_path / "store", listen=ep)
    port = free_udp_port()
    plant = start_plant(port, PLANT)
    gcs = Proc(gcs_command(port, ["--mission", "circle", "--vehicle-id", "q5", "--iterations", "6", "--no-store",
                                  "--zenoh-connect", ep, "--memory-timeout", "2", "--heartbeat-timeout", "30"],
                           memory=True), "gcs")
    try:
        gcs.wait_line("circle iter   1", timeout_s=120)
        store.kill(signal.SIGKILL)                                 # during iteration 2
        deadline = time.monotonic() + 60
        while gcs.p.poll() is None:
            assert time.monotonic() < deadline, "ground station did not end the run"
            time.sleep(0.1)
        time.sleep(0.2)                                            # let the pump threads drain the pipes
    finally:
        gcs.kill()
        stop(plant)
        store.kill()
    err = "\n".join(gcs.err_lines)
    print(err)
    assert gcs.p.returncode == 1, (gcs.lines, err)
    assert "run aborted: iteration 2 could not be stored" in err and "no memory store" in err
    assert not any("circle iter   2" in line for line in gcs.lines)   # no line for an iteration not kept
    assert any("Landed, disarmed" in line for line in gcs.lines)       # the vehicle was brought down
    assert sorted(stored_records(tmp_path / "store", "q5", "circle")) == ["iter/1", "latest"]


def test_fresh_run_replaces_the_old_memory_of_that_vehicle_and_mission_only(tmp_path: Path) -> None:
    root = tmp_path / "store"
    before = _store_with_memory(root, "q1", "takeoff", 501)
    other = _store_with_memory(root, "q7", "takeoff", 501)      # another vehicle: untouched
    port = free_udp_port()
    plant = start_plant(port, PLANT)
    try:
        base = ["--mission", "takeoff", "--vehicle-id", "q1", "--store-root", str(root), "--iterations", "1"]
        refused = fly(port, base)                                 # no --resume, no --fresh: nothing is lost
        assert refused.returncode == 2, refused.stdout + refused.stderr
        assert "holds iterations 1..2 of an earlier run: pass --resume" in refused.stderr
        assert {k: v for k, v in stored_files(root).items() if "/q1/" in k} == before
        proc = fly(port, [*base, "--fresh"])
    finally:
        stop(plant)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "q1/takeoff holds iterations 1..2 of an earlier run; --fresh: this run replaces them" in proc.stdout
    recs = stored_records(root, "q1", "takeoff")
    assert sorted(recs) == ["iter/1", "latest"] and recs["latest"].k == 1
    assert recs["iter/1"].schedule["history_m"] == [recs["iter/1"].summary.max_position_error_m]  # the new run's
    assert {k: v for k, v in stored_files(root).items() if "/q7/" in k} == other


HEAVY = ["--param", "MDL_MASS_KG=0.676", "--param", "MDL_IXX=0.007474", "--param", "MDL_IYY=0.00747",
         "--param", "MDL_IZZ=0.013452"]                                   # mass +30 %, inertia +20 %


def test_a_stretched_mission_has_its_own_memory(tmp_path: Path) -> None:
    """The heavier vehicle flies the take-off 2 x slower (missions/time_scaled.py): its records are kept under
    takeoff_x2 with the factor in their mission parameters, and they are never warm-started into the take-off as
    given (another grid: refused before arming)."""
    root = tmp_path / "store"
    port = free_udp_port()
    plant = start_plant(port, [*PLANT, *HEAVY])
    try:
        run = fly(port, ["--mission", "takeoff", "--iterations", "1", "--store-root", str(root), "--vehicle-id", "h1",
                         "--json", str(tmp_path / "heavy.json")])
    finally:
        stop(plant)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "flying it 2 x slower" in run.stdout and "memory: h1/takeoff_x2: fresh start" in run.stdout
    assert read_report(tmp_path / "heavy.json")["time_scale"] == 2.0
    recs = stored_records(root, "h1", "takeoff_x2")
    assert sorted(recs) == ["iter/1", "latest"] and not stored_records(root, "h1", "takeoff")
    meta = recs["latest"].mission_params
    assert meta["time_scale"] == 2.0 and meta["name"] == "takeoff_x2" and meta["n_samples"] == 1001
    port = free_udp_port()
    plant = start_plant(port, PLANT)                               # the nominal vehicle: the take-off as given
    try:
        warm = fly(port, ["--mission", "takeoff", "--iterations", "1", "--store-root", str(root), "--vehicle-id", "n1",
                          "--warm-start-from", "h1/takeoff_x2"])
    finally:
        stop(plant)
    assert warm.returncode == 2, warm.stdout + warm.stderr
    assert "memory does not fit this mission: h1/takeoff_x2 k=1 is on a grid of 1001 samples" in warm.stderr
    assert "slower" not in warm.stdout and not stored_records(root, "n1", "takeoff")
