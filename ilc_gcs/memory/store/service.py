"""The memory store as a Zenoh storage: keeps every put on ``mavilc/**/ilc/**``, answers gets.

Like a zenohd storage it subscribes to puts and deletes on its key expression and answers queries
with the stored value of every matching key, so ``mavilc/q1/ilc/square/latest``,
``.../iter/7`` and ``.../iter/*`` (the list) need no special protocol and zenohd with a storage
backend can take its place. Unlike a plain storage it checks each payload (checksum, version, key
matches content, and with a fleet key the record's signature) before it writes it, so a bad record
is refused at the door, and it honours the ``keys_only=true`` selector parameter (empty payloads)
so listing a mission stays cheap.

A stored file that fails the checks at start-up is not served; a query whose key expression
matches its key gets an error reply instead (``query.reply_err``, encoding ``REFUSED_ENCODING``,
body ``{"error": "refused", "key", "kind", "reason"}``), so a client of an external store learns
why ``latest`` is missing. A later valid put (or a delete) on that key clears the refusal.
"""
from __future__ import annotations

import logging
import threading
from collections import deque
from pathlib import Path

import zenoh

from ilc_gcs.memory.store.disk import DiskStore, validate_payload
from protocol.records import JSON_ENCODING, RECORD_ENCODING, RecordError
from protocol.store_refusal import REFUSED_ENCODING, Rejected
from protocol.zenoh_config import undeclare
from protocol.zenoh_keys import STORE_KEY_EXPR, InvalidKeyError

log = logging.getLogger("mavilc.store")


def encoding_for(key: str) -> str:
    """The Zenoh encoding a stored key's payload is served with."""
    return JSON_ENCODING if key.endswith("/summary") else RECORD_ENCODING


class MemoryStore:
    """Durable Zenoh storage of iteration memory; embed it (start/close) or run ``mavilc-store``."""

    def __init__(self, session: zenoh.Session, root: Path | str, key_expr: str = STORE_KEY_EXPR,
                 fleet_key: bytes | None = None) -> None:
        self.session = session
        self.disk = DiskStore(root, fleet_key=fleet_key)
        self.key_expr = key_expr
        self._sub: zenoh.Subscriber[None] | None = None
        self._queryable: zenoh.Queryable[None] | None = None
        self._lock = threading.Lock()
        self.stored_count = 0

    @property
    def rejected(self) -> deque[Rejected]:
        """The last refusals (files at start-up, payloads put), oldest first; each has ``.key`` and ``.reason``."""
        return self.disk.rejected

    def start(self) -> "MemoryStore":
        """Load what is on disk, then start answering queries and storing puts."""
        n = self.disk.load()
        log.info("memory store at %s: %d stored key(s)", self.disk.root, n)
        self._queryable = self.session.declare_queryable(self.key_expr, self._on_query, complete=True)
        self._sub = self.session.declare_subscriber(self.key_expr, self._on_sample)
        return self

    def close(self) -> None:
        undeclare(self._sub, self._queryable)
        self._sub = self._queryable = None

    def __enter__(self) -> "MemoryStore":
        return self.start()

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def _on_sample(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        try:
            if sample.kind == zenoh.SampleKind.DELETE:
                self.disk.delete(key)
                return
            payload = sample.payload.to_bytes()
            validate_payload(key, payload, self.disk.fleet_key)
            with self._lock:              # one writer at a time; readers see complete files
                self.disk.put(key, payload)
                self.stored_count += 1
        except (InvalidKeyError, RecordError) as exc:
            log.warning("refused put on %s: %s", key, exc)
            self.disk.reject(key, exc)
        except OSError as exc:
            log.error("could not store %s: %s", key, exc)
            self.disk.reject(key, exc, "I/O error: ")

    def _on_query(self, query: zenoh.Query) -> None:
        with query:
            keys_only = query.parameters.get("keys_only") == "true"
            try:
                for refused in self.disk.refused(str(query.key_expr)):
                    query.reply_err(refused.error_payload(), encoding=REFUSED_ENCODING)
                if keys_only:
                    for key in self.disk.keys(str(query.key_expr)):
                        query.reply(key, b"", encoding=encoding_for(key))
                else:
                    for key, data in self.disk.items(str(query.key_expr)):
                        query.reply(key, data, encoding=encoding_for(key))
            except (OSError, zenoh.ZError) as exc:
                log.error("query %s failed: %s", query.selector, exc)
                query.reply_err(f"mavilc-store: {exc}".encode())
