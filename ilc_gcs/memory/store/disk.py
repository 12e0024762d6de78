"""Durable one-file-per-key storage of memory payloads (the layout of zenoh's filesystem backend).

Key ``mavilc/q1/ilc/square/iter/3`` lives in ``<root>/mavilc/q1/ilc/square/iter/3`` and holds the
exact payload bytes. A write goes to a dot-named temp file in the same directory, is fsync'ed,
renamed over the final name, and the directory is fsync'ed: a reader (or a restart after SIGKILL)
sees either the previous file or the complete new one, never a partial one.
"""
from __future__ import annotations

import logging
import os
import threading
from collections import deque
from pathlib import Path
from typing import Iterator

import zenoh

from protocol.records import RecordError, RecordSchemaError, decode_record, decode_summary, verify_record
from protocol.store_refusal import Rejected
from protocol.zenoh_keys import ROOT, InvalidKeyError, MemoryKey, parse_memory_key

log = logging.getLogger("mavilc.store")
TMP_SUFFIX = ".tmp"
REJECTED_MAXLEN = 256          # how many refusals the store remembers (newest first out of the deque's end)


def validate_payload(key: str, payload: bytes, fleet_key: bytes | None = None) -> MemoryKey:
    """Parse ``key`` and check ``payload`` fits it; raise ``InvalidKeyError`` or ``RecordError``.
    With a ``fleet_key`` a record must be signed with it (``RecordSignatureError``); summaries are not records."""
    mk = parse_memory_key(key)
    if mk.kind == "summary":
        vehicle, mission, _ = decode_summary(payload)
        if (vehicle, mission) != (mk.vehicle, mk.mission):
            raise RecordSchemaError(f"summary for {vehicle}/{mission} put on key {key}")
        return mk
    rec = decode_record(payload) if fleet_key is None else verify_record(payload, fleet_key)
    if (rec.vehicle_id, rec.mission, rec.loop) != (mk.vehicle, mk.mission, mk.loop) or (
            mk.kind == "iteration" and rec.k != mk.k):
        raise RecordSchemaError(f"record of {rec.vehicle_id}/{rec.mission} {rec.loop} k={rec.k} put on key {key}")
    return mk


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class DiskStore:
    """Thread-safe durable key -> bytes map under ``root``, indexed in memory.

    ``rejected`` holds the last ``REJECTED_MAXLEN`` refusals (files at load, payloads at put),
    oldest first. ``refused(selector)`` lists the stored files that ``load`` refused and that no
    later put or delete replaced: queries for those keys get an error reply, not silence.
    """

    def __init__(self, root: Path | str, rejected_maxlen: int = REJECTED_MAXLEN,
                 fleet_key: bytes | None = None) -> None:
        self.root = Path(root)
        self.fleet_key = fleet_key
        self.root.mkdir(parents=True, exist_ok=True)
        self._lock = threading.Lock()
        self._keys: set[str] = set()
        self._refused: dict[str, Rejected] = {}      # bounded by the files on disk
        self.rejected: deque[Rejected] = deque(maxlen=rejected_maxlen)

    def reject(self, key: str, exc: BaseException, prefix: str = "") -> Rejected:
        """Remember a refusal (the last ``rejected.maxlen`` are kept); return it."""
        r = Rejected(key, f"{prefix}{exc}", type(exc).__name__)
        self.rejected.append(r)
        return r

    def _path(self, key: str) -> Path:
        parse_memory_key(key)            # only validated chunks ever become path components
        return self.root.joinpath(*key.split("/"))

    def load(self) -> int:
        """Index every valid file; remove stale temp files; skip (with a warning) invalid ones."""
        keys: set[str] = set()
        refused: dict[str, Rejected] = {}
        top = self.root / ROOT
        for dirpath, dirnames, filenames in os.walk(top):
            dirnames[:] = [d for d in dirnames if not d.startswith(".")]
            for name in filenames:
                path = Path(dirpath) / name
                if name.startswith("."):
                    if name.endswith(TMP_SUFFIX):
                        log.warning("removing unfinished write %s (store stopped mid-write)", path)
                        path.unlink(missing_ok=True)
                    continue
                key = path.relative_to(self.root).as_posix()
                try:
                    parse_memory_key(key)
                except InvalidKeyError as exc:          # not a key: nothing can ask for it
                    log.warning("skipping %s: %s", path, exc)
                    self.reject(key, exc)
                    continue
                try:
                    validate_payload(key, path.read_bytes(), self.fleet_key)
                except (RecordError, OSError) as exc:
                    log.warning("skipping %s: %s (queries for %s get an error reply)", path, exc, key)
                    refused[key] = self.reject(key, exc, "I/O error: " if isinstance(exc, OSError) else "")
                    continue
                keys.add(key)
        with self._lock:
            self._keys = keys
            self._refused = refused
        return len(keys)

    def refused(self, selector: str | None = None) -> list[Rejected]:
        """Files ``load`` refused (still on disk, not replaced since) whose key intersects ``selector``."""
        with self._lock:
            items = sorted(self._refused.items())
        if selector is None:
            return [r for _, r in items]
        ke = zenoh.KeyExpr(selector)
        return [r for k, r in items if ke.intersects(k)]

    def put(self, key: str, payload: bytes) -> None:
        """Durably write ``payload`` under ``key`` (temp file, fsync, rename, fsync directory)."""
        path = self._path(key)
        created: list[Path] = []
        d = path.parent
        while not d.exists():
            created.append(d)
            d = d.parent
        for new_dir in reversed(created):
            new_dir.mkdir(exist_ok=True)
        tmp = path.parent / f".{path.name}.{os.getpid()}.{threading.get_ident()}{TMP_SUFFIX}"
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        try:
            view = memoryview(payload)
            while view:
                view = view[os.write(fd, view):]
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
        _fsync_dir(path.parent)
        for new_dir in created:
            _fsync_dir(new_dir.parent)
        with self._lock:
            self._keys.add(key)
            self._refused.pop(key, None)

    def delete(self, key: str) -> bool:
        path = self._path(key)
        with self._lock:
            self._keys.discard(key)
            self._refused.pop(key, None)
        if not path.exists():
            return False
        path.unlink()
        _fsync_dir(path.parent)
        return True

    def keys(self, selector: str | None = None) -> list[str]:
        """Stored keys intersecting a key expression (all keys when None), sorted."""
        with self._lock:
            keys = sorted(self._keys)
        if selector is None:
            return keys
        ke = zenoh.KeyExpr(selector)
        return [k for k in keys if ke.intersects(k)]

    def read(self, key: str) -> bytes | None:
        with self._lock:
            if key not in self._keys:
                return None
        try:
            return self._path(key).read_bytes()
        except FileNotFoundError:
            return None

    def items(self, selector: str) -> Iterator[tuple[str, bytes]]:
        for key in self.keys(selector):
            data = self.read(key)
            if data is not None:
                yield key, data
