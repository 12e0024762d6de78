"""Store, router, telemetry and tools as separate processes talking Zenoh over loopback."""
from __future__ import annotations

import argparse
import json
import signal
import sys
import time
import zlib
from pathlib import Path

import pytest
from test_records import make_record
from test_zenoh_session import Proc, client_options, start_router, start_store

from ilc_gcs.memory.client import MemoryClient
from ilc_gcs.memory.store import DiskStore
from protocol.records import (
    RECORD_ENCODING,
    RecordCorruptError,
    RecordTruncatedError,
    decode_record,
    encode_record,
    encode_summary,
)
from protocol.summary import IterationSummary
from protocol.telemetry import TelemetrySample, encode_telemetry
from protocol.zenoh_config import free_tcp_endpoint, open_session
from protocol.zenoh_keys import iteration_key, latest_key, summary_key, telemetry_key

PUBLISHER = """
import sys, time, math
from sitl_plant.telemetry_zenoh import TelemetryPublisher
from protocol.types import AttitudeThrustTarget, VehicleState
from protocol.zenoh_config import ZenohOptions, open_session
session = open_session(ZenohOptions(listen=("none",), connect=(sys.argv[1],))).session
pub = TelemetryPublisher(session, "quad7", rate_hz=40.0).start()
print("publishing", flush=True)
t0 = time.monotonic()
while time.monotonic() - t0 < 20.0:
    t = time.monotonic() - t0
    st = VehicleState(t, math.sin(t), 2.0, -1.0, 0.0, 0.0, 0.0, 0.01, -0.02, 0.5, 0.0, 0.0, 0.0)
    pub.offer_state(st, (200.0, 201.0, 202.0, 203.0), AttitudeThrustTarget(0.01, 0.0, 0.5, 0.0, 0.0, 0.0, 9.81))
    time.sleep(0.001)
"""


def _records_equal_after_restart(root: Path, n: int) -> None:
    ep = free_tcp_endpoint()
    store = start_store(root, listen=ep)
    try:
        with open_session(client_options(ep)) as s:
            c = MemoryClient(s.session, timeout_s=10.0)
            assert c.list("quad1", "square") == list(range(n))
            assert encode_record(c.latest("quad1", "square")) == encode_record(make_record(k=n - 1, seed=n - 1))
            for k in range(n):
                assert encode_record(c.get("quad1", "square", k)) == encode_record(make_record(k=k, seed=k))
    finally:
        store.kill()


def test_store_process_keeps_memory_across_kill_9(tmp_path: Path) -> None:
    ep = free_tcp_endpoint()
    store = start_store(tmp_path, listen=ep)
    try:
        with open_session(client_options(ep)) as s:
            c = MemoryClient(s.session, timeout_s=10.0)
            for k in range(3):
                c.put_record(make_record(k=k, seed=k))    # confirmed: on disk when it returns
    finally:
        store.kill(signal.SIGKILL)
    assert store.p.returncode == -signal.SIGKILL
    _records_equal_after_restart(tmp_path, 3)


def test_store_killed_mid_stream_serves_only_whole_records(tmp_path: Path) -> None:
    ep = free_tcp_endpoint()
    store = start_store(tmp_path, listen=ep)
    payloads = {k: encode_record(make_record(k=k, seed=k)) for k in range(40)}
    try:
        with open_session(client_options(ep)) as s:
            MemoryClient(s.session, timeout_s=10.0).put_record(make_record(k=0, seed=0))
            for k in range(1, 40):                        # unconfirmed puts, as fast as possible ...
                s.session.put(iteration_key("quad1", "square", k), payloads[k], encoding=RECORD_ENCODING)
                s.session.put(latest_key("quad1", "square"), payloads[k], encoding=RECORD_ENCODING)
                if k == 20:
                    store.p.send_signal(signal.SIGKILL)   # ... and the store dies in the middle of them
    finally:
        store.kill()
    ep2 = free_tcp_endpoint()
    store = start_store(tmp_path, listen=ep2)
    try:
        assert not [p for p in tmp_path.rglob(".*") if p.is_file()], "temp files left after load"
        with open_session(client_options(ep2)) as s:
            c = MemoryClient(s.session, timeout_s=10.0)
            ks = c.list("quad1", "square")
            assert ks[0] == 0 and len(ks) >= 1
            for k in ks:                                  # every visible record is complete and valid
                assert encode_record(c.get("quad1", "square", k)) == payloads[k]
            latest = c.latest("quad1", "square")
            assert encode_record(latest) == payloads[latest.k]
        assert not any("skipping" in line for line in store.err_lines)
    finally:
        store.kill()


def test_plant_store_gcs_and_viewer_through_a_router(tmp_path: Path) -> None:
    """Each process knows only the router's endpoint."""
    ep = free_tcp_endpoint()
    procs: list[Proc] = []
    try:
        procs.append(start_router(ep))
        procs.append(start_store(tmp_path, connect=ep))
        procs.append(Proc([sys.executable, "-c", PUBLISHER, ep], "plant-telemetry"))
        procs[-1].wait_line("publishing")
        tele = Proc([sys.executable, "-m", "ilc_gcs.memory.cli", "watch", "--no-summaries", "--count", "5",
                     "--duration", "20", "--vehicle", "quad7", "--zenoh-listen", "none", "--zenoh-connect", ep],
                    "watch")
        summ = Proc([sys.executable, "-m", "ilc_gcs.memory.cli", "watch", "--no-telemetry", "--count", "1",
                     "--duration", "20", "--zenoh-listen", "none", "--zenoh-connect", ep], "watch-summary")
        procs += [tele, summ]
        with open_session(client_options(ep)) as s:       # the ground station
            c = MemoryClient(s.session, timeout_s=10.0)
            for k in range(2):
                c.put_record(make_record(k=k, seed=k))
            assert c.latest("quad1", "square").k == 1 and c.list("quad1", "square") == [0, 1]
            deadline = time.monotonic() + 15
            while summ.p.poll() is None and time.monotonic() < deadline:
                c.publish_summary("quad1", "square", make_record(k=1).summary)
                time.sleep(0.2)
        assert summ.wait_done(timeout_s=15) == 0 and tele.wait_done(timeout_s=20) == 0
        assert len(summ.lines) == 1 and summ.lines[0].startswith("summary quad1/square iter   1")
        assert len(tele.lines) == 5 and all(line.startswith("telemetry quad7 t ") for line in tele.lines)
        times = [float(line.split()[3]) for line in tele.lines]
        assert times == sorted(times) and times[-1] > times[0]
        assert all("omega 200.0 201.0 202.0 203.0 rad/s" in line and "roll_rad=0.01" in line for line in tele.lines)
        # the memory CLI, as yet another process behind the router
        ls = Proc([sys.executable, "-m", "ilc_gcs.memory.cli", "memory", "ls", "quad1/square", "--timeout", "10",
                   "--zenoh-listen", "none", "--zenoh-connect", ep], "memory-ls")
        procs.append(ls)
        assert ls.wait_done(timeout_s=20) == 0, ls.err_lines
        assert [line.split()[:3] for line in ls.lines] == [["quad1/square", "iter", "0"], ["quad1/square", "iter", "1"]]
    finally:
        for p in reversed(procs):
            p.kill()


def test_memory_cli_on_a_store_directory(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from ilc_gcs.memory.cli import main
    from ilc_gcs.memory.store import DiskStore
    disk = DiskStore(tmp_path / "store")
    for k in range(3):
        disk.put(iteration_key("quad1", "square", k), encode_record(make_record(k=k, seed=k)))
    disk.put(latest_key("quad1", "square"), encode_record(make_record(k=2, seed=2)))
    common = ["--store-root", str(tmp_path / "store"), "--zenoh-listen", "none"]
    assert main(["memory", "ls", *common]) == 0
    assert "quad1/square  latest k=2  law=pd-pd" in capsys.readouterr().out
    assert main(["memory", "show", "quad1/square", "--k", "1", *common]) == 0
    shown = capsys.readouterr().out
    assert '"k": 1' in shown and '"signature": "unsigned"' in shown
    key_file = tmp_path / "fleet.key"                   # --memory-key: signed records shown, unsigned refused
    key_file.write_bytes(bytes(range(32)))
    key_file.chmod(0o600)
    disk.put(latest_key("quad2", "square"), encode_record(make_record(k=2, vehicle="quad2"), bytes(range(32))))
    assert main(["memory", "show", "quad2/square", "--memory-key", str(key_file), *common]) == 0
    assert '"signature": "hmac-sha256 key ' in capsys.readouterr().out
    signed_raw = tmp_path / "signed.raw"
    assert main(["memory", "export", "quad2/square", "--out", str(signed_raw), "--memory-key", str(key_file),
                 *common]) == 0
    assert signed_raw.read_bytes() == disk.read(latest_key("quad2", "square"))      # the signature is kept
    assert main(["memory", "show", "quad1/square", "--memory-key", str(key_file), *common]) == 2
    assert "the store refused its file: record is unsigned" in capsys.readouterr().err
    out = tmp_path / "k1.raw"
    assert main(["memory", "export", "quad1/square", "--k", "1", "--out", str(out), *common]) == 0
    assert decode_record(out.read_bytes()).k == 1 and out.read_bytes() == encode_record(make_record(k=1, seed=1))
    csv = tmp_path / "latest.csv"
    assert main(["memory", "export", "quad1/square", "--out", str(csv), *common]) == 0
    rows = csv.read_text().splitlines()
    assert rows[0].startswith("t_s[s],u1[rad^2/s^2]") and len(rows) == 502
    png = tmp_path / "plot.png"
    assert main(["memory", "plot", "quad1/square", "--out", str(png), *common]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    capsys.readouterr()
    assert main(["memory", "show", "quad1/square", "--k", "9", *common]) == 2
    assert "no record stored at mavilc/quad1/ilc/square/iter/9" in capsys.readouterr().err


def _tele_body(vehicle: str, seq: int) -> dict:
    return json.loads(encode_telemetry(TelemetrySample(vehicle, seq, 0.5, (1, 2, -3), (0, 0, 0), (0, 0, 0),
                                                       (200, 201, 202, 203), {"thrust_norm": 0.5})))["body"]


def _envelope(schema: str, body: dict, nan_at: str | None = None) -> bytes:
    """An envelope with a correct CRC32; ``nan_at`` replaces that number in the text by a NaN token."""
    canon = json.dumps(body, sort_keys=True, separators=(",", ":"))
    text = json.dumps({"schema": schema, "version": 1, "units": {}, "body": body, "crc32": zlib.crc32(canon.encode())})
    return (text.replace(nan_at, nan_at.split(":")[0] + ": NaN") if nan_at else text).encode()


def test_watch_process_survives_malformed_samples_and_prints_the_next_valid_one() -> None:
    """Each malformed payload crashed ``watch`` (AttributeError, ValueError) before the decoders were fixed."""
    summary = IterationSummary(4, 0.01, 0.02, 0.03, 1, 2, 3, 10, 0.2)
    good_summary = encode_summary("quadw", "square", summary)
    summary_body = json.loads(good_summary)["body"]
    bad = {
        telemetry_key("quadw"): [
            (_envelope("mavilc.telemetry.state", {**_tele_body("quadw", 1), "setpoint": [0.5]}),
             "setpoint must be an object"),
            (_envelope("mavilc.telemetry.state", _tele_body("quadw", 2), nan_at='"t_s": 0.5'), "non-finite number NaN"),
        ],
        summary_key("quadw", "square"): [
            (_envelope("mavilc.iteration_summary", {**summary_body, "summary": {**summary_body["summary"], "k": "x"}}),
             "'k' must be an int"),
        ],
    }
    with open_session() as s:
        watcher = Proc([sys.executable, "-m", "ilc_gcs.memory.cli", "watch", "--vehicle", "quadw", "--count", "2",
                        "--duration", "30", "--zenoh-listen", "none", "--zenoh-connect", s.listen[0]], "watch")
        try:
            reasons = [why for payloads in bad.values() for _, why in payloads]
            deadline = time.monotonic() + 20           # until the watcher's subscribers see every bad payload
            while not all(any(why in line for line in list(watcher.err_lines)) for why in reasons):
                assert time.monotonic() < deadline, watcher.err_lines[-10:]
                assert watcher.p.poll() is None, ("watch died on a bad payload", watcher.err_lines[-20:])
                for key, payloads in bad.items():
                    for payload, _ in payloads:
                        s.session.put(key, payload)
                time.sleep(0.05)
            assert watcher.p.poll() is None and watcher.lines == []   # nothing printed for the bad ones
            valid = encode_telemetry(TelemetrySample("quadw", 9, 1.5, (1, 2, -3), (0, 0, 0), (0, 0, 0),
                                                     (200, 201, 202, 203), {"thrust_norm": 0.5}))
            deadline = time.monotonic() + 20
            while watcher.p.poll() is None and time.monotonic() < deadline:
                s.session.put(summary_key("quadw", "square"), good_summary)
                s.session.put(telemetry_key("quadw"), valid)
                time.sleep(0.05)
            assert watcher.wait_done(timeout_s=10) == 0, watcher.err_lines[-20:]
        finally:
            watcher.kill()
    assert len(watcher.lines) == 2, watcher.lines
    for line in watcher.lines:
        assert line == summary.progress_line("summary quadw/square") or (
            line.startswith("telemetry quadw t    1.500 s") and "thrust_norm=0.5" in line), line
    warnings = [line for line in watcher.err_lines if line.startswith("warning: ignoring bad payload on mavilc/quadw/")]
    assert warnings and all("RecordSchemaError" in line for line in warnings)
    assert not any("Traceback" in line for line in watcher.err_lines)


def _store_with_bad_files(root: Path) -> dict[str, str]:
    """iter/0 good, iter/1 truncated, latest corrupt (a flipped bit); returns key -> expected reason."""
    disk = DiskStore(root)
    for k in range(2):
        disk.put(iteration_key("quad1", "square", k), encode_record(make_record(k=k, seed=k)))
    disk.put(latest_key("quad1", "square"), encode_record(make_record(k=1, seed=1)))
    latest = root / latest_key("quad1", "square")
    data = bytearray(latest.read_bytes())
    data[len(data) // 2] ^= 0x01
    latest.write_bytes(bytes(data))
    it1 = root / iteration_key("quad1", "square", 1)
    it1.write_bytes(it1.read_bytes()[:5000])
    return {latest_key("quad1", "square"): "SHA-256 checksum mismatch",
            iteration_key("quad1", "square", 1): "record truncated: 5000 of"}


def test_store_process_answers_a_refused_file_with_an_error_reply(tmp_path: Path) -> None:
    why = _store_with_bad_files(tmp_path)
    ep = free_tcp_endpoint()
    store = start_store(tmp_path, listen=ep)
    try:
        with open_session(client_options(ep)) as s:
            c = MemoryClient(s.session, timeout_s=10.0)
            with pytest.raises(RecordCorruptError) as info:
                c.latest("quad1", "square")                     # not None: that would read as "no memory"
            msg = str(info.value)
            assert latest_key("quad1", "square") in msg and why[latest_key("quad1", "square")] in msg
            assert "the store refused its file" in msg
            with pytest.raises(RecordTruncatedError, match="record truncated: 5000 of"):
                c.get("quad1", "square", 1)
            assert c.get("quad1", "square", 0).k == 0 and c.list("quad1", "square") == [0]
            assert [(r.key, why[r.key] in r.reason) for r in c.refused("quad1", "square")] == [
                (iteration_key("quad1", "square", 1), True), (latest_key("quad1", "square"), True)]
            # a valid put replaces the refused file: the key is served again, the refusal is gone
            c.put_record(make_record(k=1, seed=1))
            assert encode_record(c.latest("quad1", "square")) == encode_record(make_record(k=1, seed=1))
            assert encode_record(c.get("quad1", "square", 1)) == encode_record(make_record(k=1, seed=1))
            assert c.refused("quad1", "square") == []
    finally:
        store.kill()
    assert sum("skipping" in line for line in store.err_lines) == 2


def test_resume_against_an_external_store_refuses_with_the_stores_reason(tmp_path: Path) -> None:
    """``ilc-gcs fly --no-store --resume``: the refused latest is an error, not "no memory yet"."""
    from ilc_gcs.fly.memory_link import FlyMemory, MemorySetupError, add_memory_arguments
    why = _store_with_bad_files(tmp_path)
    ep = free_tcp_endpoint()
    store = start_store(tmp_path, listen=ep)
    try:
        parser = argparse.ArgumentParser()
        add_memory_arguments(parser)
        args = parser.parse_args(["--vehicle-id", "quad1", "--no-store", "--resume", "--memory-timeout", "10",
                                  "--zenoh-listen", "none", "--zenoh-connect", ep])
        with FlyMemory.open(args) as memory:
            with pytest.raises(MemorySetupError) as info:
                memory.initial_memory(1, "square", make_record().t_s, ("u1",), "pd-pd")
    finally:
        store.kill()
    msg = str(info.value)
    assert msg.startswith("refusing to resume") and latest_key("quad1", "square") in msg
    assert why[latest_key("quad1", "square")] in msg
