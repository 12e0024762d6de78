"""Memory store and client over real Zenoh sessions (two sessions linked over loopback TCP)."""
from __future__ import annotations

import logging
import os
from dataclasses import replace
from pathlib import Path

import pytest
import zenoh
from test_records import make_record
from test_zenoh_session import client_options

from ilc_gcs.memory.client import MemoryClient, MemoryUnavailableError, RecordNotFoundError
from ilc_gcs.memory.store import DiskStore, MemoryStore
from ilc_gcs.memory.store.disk import REJECTED_MAXLEN
from protocol.records import (
    RECORD_ENCODING,
    RecordCorruptError,
    RecordError,
    RecordTruncatedError,
    RecordVersionError,
    _frame,
    _header,
    encode_record,
)
from protocol.zenoh_config import open_session
from protocol.zenoh_keys import iteration_key, latest_key


@pytest.fixture
def linked():  # type: ignore[no-untyped-def]
    """(store-side session, client-side session) connected over tcp/127.0.0.1."""
    with open_session() as a, open_session(client_options(*a.listen)) as b:
        yield a.session, b.session


def test_put_latest_get_list(linked, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    store_s, client_s = linked
    with MemoryStore(store_s, tmp_path) as store:
        c = MemoryClient(client_s, timeout_s=5.0)
        assert c.latest("quad1", "square") is None
        assert c.list("quad1", "square") == []
        recs = [make_record(k=k, seed=k) for k in range(4)]
        for rec in recs:
            c.put_record(rec)
        latest = c.latest("quad1", "square")
        assert latest is not None and latest.k == 3
        assert encode_record(latest) == encode_record(recs[3])
        assert encode_record(c.get("quad1", "square", 1)) == encode_record(recs[1])
        assert c.list("quad1", "square") == [0, 1, 2, 3]
        assert c.missions() == [("quad1", "square")]
        with pytest.raises(RecordNotFoundError, match="iter/9"):
            c.get("quad1", "square", 9)
        # a second vehicle/mission does not leak into the first
        c.put_record(make_record(k=0, vehicle="quad2", mission="square"))
        assert c.list("quad1", "square") == [0, 1, 2, 3] and c.missions("quad2") == [("quad2", "square")]
        assert store.stored_count == 2 * 4 + 2


def test_aborted_iteration_never_becomes_latest(linked, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    store_s, client_s = linked
    with MemoryStore(store_s, tmp_path):
        c = MemoryClient(client_s, timeout_s=5.0)
        c.put_record(make_record(k=2))
        aborted = make_record(k=3)
        aborted = replace(aborted, summary=replace(aborted.summary, aborted=True, note="geofence"))
        c.put_record(aborted)
        assert c.latest("quad1", "square").k == 2
        assert c.list("quad1", "square") == [2, 3] and c.get("quad1", "square", 3).summary.aborted


def test_store_refuses_bad_puts_and_serves_none_of_them(linked, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    store_s, client_s = linked
    with MemoryStore(store_s, tmp_path) as store:
        c = MemoryClient(client_s, timeout_s=5.0)
        c.put_record(make_record(k=1))
        good = encode_record(make_record(k=2))
        corrupt = bytearray(good)
        corrupt[len(corrupt) // 2] ^= 1
        header, arrays = _header(make_record(k=2))
        bad = {"corrupt": bytes(corrupt), "truncated": good[:-100], "version": _frame(header, arrays, 9)}
        for payload in bad.values():
            client_s.put(iteration_key("quad1", "square", 2), payload, encoding=RECORD_ENCODING)
            client_s.put(latest_key("quad1", "square"), payload, encoding=RECORD_ENCODING)
        client_s.put(iteration_key("quad1", "square", 2), encode_record(make_record(k=5)))   # k=5 under iter/2
        client_s.put("mavilc/quad1/ilc/square/unknown", good)
        # a confirmed put after the bad ones proves they were all processed (in order) first
        c.put_record(make_record(k=3, mission="other"))
        reasons = [r.reason for r in store.rejected]
        assert len(reasons) == 8
        assert sum("checksum" in r for r in reasons) == 2 and sum("truncated" in r for r in reasons) == 2
        assert sum("schema version 9" in r for r in reasons) == 2 and sum("k=5" in r for r in reasons) == 1
        assert sum("not a mavilc memory key" in r for r in reasons) == 1
        assert c.list("quad1", "square") == [1] and c.latest("quad1", "square").k == 1


def test_client_refuses_corrupt_or_unknown_version_from_any_storage(linked) -> None:  # type: ignore[no-untyped-def]
    """A storage that does not check (e.g. zenohd) may serve bad bytes: the client never returns them."""
    serve_s, client_s = linked
    good = encode_record(make_record(k=2))
    header, arrays = _header(make_record(k=2))
    served = {"corrupt": good[:40] + bytes([good[40] ^ 0xFF]) + good[41:], "truncated": good[:1000],
              "version": _frame(header, arrays, 3)}
    current = {"payload": b""}
    q = serve_s.declare_queryable("mavilc/**/ilc/**", lambda query: query.reply(query.key_expr, current["payload"]))
    try:
        c = MemoryClient(client_s, timeout_s=5.0)
        for name, exc, msg in [("corrupt", RecordCorruptError, "checksum"),
                               ("truncated", RecordTruncatedError, "1000 of"),
                               ("version", RecordVersionError, "schema version 3")]:
            current["payload"] = served[name]
            with pytest.raises(exc, match=msg) as info:
                c.latest("quad1", "square")
            assert "mavilc/quad1/ilc/square/latest" in str(info.value)
            with pytest.raises(exc):
                c.get("quad1", "square", 2)
        current["payload"] = good
        with pytest.raises(RecordError, match="k=2"):
            c.get("quad1", "square", 7)              # a valid record under the wrong key
        assert c.get("quad1", "square", 2).k == 2
    finally:
        q.undeclare()


def test_no_store_is_a_clear_error_not_an_empty_memory(linked) -> None:  # type: ignore[no-untyped-def]
    _, client_s = linked
    c = MemoryClient(client_s, timeout_s=0.3)
    with pytest.raises(MemoryUnavailableError, match="no memory store answers"):
        c.latest("quad1", "square")
    with pytest.raises(MemoryUnavailableError, match="subscribes"):
        c.put_record(make_record(k=0))


def test_embedded_store_serves_its_own_session(tmp_path: Path) -> None:
    with open_session() as s, MemoryStore(s.session, tmp_path):
        c = MemoryClient(s.session, timeout_s=5.0)
        c.put_record(make_record(k=0))
        assert c.latest("quad1", "square").k == 0


def test_load_skips_truncated_file_and_removes_unfinished_temp(tmp_path: Path, caplog) -> None:  # type: ignore[no-untyped-def]
    disk = DiskStore(tmp_path)
    for k in range(3):
        disk.put(iteration_key("quad1", "square", k), encode_record(make_record(k=k)))
    disk.put(latest_key("quad1", "square"), encode_record(make_record(k=2)))
    it_dir = tmp_path / "mavilc/quad1/ilc/square/iter"
    full = (it_dir / "1").read_bytes()
    (it_dir / "1").write_bytes(full[: len(full) // 2])          # a torn file (not written by DiskStore)
    (it_dir / ".3.999.1.tmp").write_bytes(full[:100])           # what a kill -9 mid-write leaves
    assert sorted(os.listdir(it_dir)) == [".3.999.1.tmp", "0", "1", "2"]
    fresh = DiskStore(tmp_path)
    with caplog.at_level(logging.WARNING, logger="mavilc.store"):
        n = fresh.load()
    assert n == 3
    assert fresh.keys("mavilc/quad1/ilc/square/iter/*") == [iteration_key("quad1", "square", k) for k in (0, 2)]
    assert any("skipping" in r.message and "truncated" in r.message for r in caplog.records)
    assert any("unfinished write" in r.message for r in caplog.records)
    assert not (it_dir / ".3.999.1.tmp").exists()
    assert [r.key for r in fresh.rejected] == [iteration_key("quad1", "square", 1)]
    refused = fresh.refused("mavilc/quad1/ilc/square/**")
    assert [(r.key, r.kind) for r in refused] == [(iteration_key("quad1", "square", 1), "RecordTruncatedError")]
    assert fresh.refused("mavilc/quad1/ilc/square/latest") == []
    fresh.put(iteration_key("quad1", "square", 1), full)      # a valid write replaces the refused file
    assert fresh.refused() == [] and fresh.read(iteration_key("quad1", "square", 1)) == full


def test_load_refusal_is_cleared_by_a_delete_and_files_off_the_key_space_are_not_refusals(tmp_path: Path) -> None:
    disk = DiskStore(tmp_path)
    disk.put(latest_key("quad1", "square"), encode_record(make_record(k=2)))
    (tmp_path / latest_key("quad1", "square")).write_bytes(b"MVIL junk")
    (tmp_path / "mavilc/quad1/ilc/square/notes.txt").write_bytes(b"hello")
    fresh = DiskStore(tmp_path)
    assert fresh.load() == 0
    assert sorted(r.key for r in fresh.rejected) == [latest_key("quad1", "square"), "mavilc/quad1/ilc/square/notes.txt"]
    assert [r.key for r in fresh.refused()] == [latest_key("quad1", "square")]   # notes.txt is no key: no one asks
    assert fresh.delete(latest_key("quad1", "square"))
    assert fresh.refused() == [] and not (tmp_path / latest_key("quad1", "square")).exists()


def test_rejected_log_is_bounded_and_keeps_the_newest(linked, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    store_s, client_s = linked
    n_bad = REJECTED_MAXLEN + 40
    with MemoryStore(store_s, tmp_path) as store:
        c = MemoryClient(client_s, timeout_s=10.0)
        c.put_record(make_record(k=0))
        for i in range(n_bad):
            client_s.put(iteration_key("quad1", "square", 1000 + i), b"MVIL" + bytes([i % 256]),
                         congestion_control=zenoh.CongestionControl.BLOCK)
        c.put_record(make_record(k=1))         # confirmed after the bad puts: they were all handled
        assert len(store.rejected) == REJECTED_MAXLEN == store.rejected.maxlen
        keys = [r.key for r in store.rejected]  # what ilc_gcs.fly.memory_link reads: .key and .reason
        assert keys == [iteration_key("quad1", "square", 1000 + i) for i in range(n_bad - REJECTED_MAXLEN, n_bad)]
        assert all("truncated" in r.reason for r in store.rejected)
        assert c.list("quad1", "square") == [0, 1]


def test_disk_writes_leave_no_temp_files_and_replace_atomically(tmp_path: Path) -> None:
    disk = DiskStore(tmp_path)
    key = latest_key("quad1", "square")
    for k in range(5):
        disk.put(key, encode_record(make_record(k=k)))
    files = [p.name for p in (tmp_path / "mavilc/quad1/ilc/square").iterdir()]
    assert files == ["latest"]
    assert disk.read(key) == encode_record(make_record(k=4))
    with pytest.raises(ValueError):
        disk.put("mavilc/../../etc/ilc/x/latest", b"")
