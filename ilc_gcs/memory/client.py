"""What the ground station (and the tools) use to put and fetch iteration memory over Zenoh.

``put_record`` puts the record on ``.../iter/<k>`` and then on ``.../latest`` (only for an iteration
that completed, i.e. ``summary.aborted`` is False), and by default waits until the store serves
those exact bytes back, so once it returns the record is on disk. ``latest`` therefore always names
the last completed iteration. Every record fetched is fully validated (checksum, version, lengths,
finite values, key matches content); a bad one raises a ``RecordError`` naming the key, it is
never returned. When the store refused the stored file of a key (``mavilc-store`` answers with an
error reply, see ``ilc_gcs.memory.store.service``, ``protocol.store_refusal``), ``latest`` / ``get``
raise the ``RecordError``
subclass of the store's reason instead of reporting "no memory".
"""
from __future__ import annotations

import builtins
import time
from typing import Callable

import zenoh

from protocol.records import (
    JSON_ENCODING,
    RECORD_ENCODING,
    IterationRecord,
    RecordError,
    decode_record,
    encode_record,
    encode_summary,
    record_signer,
    verify_record,
)
from protocol.store_refusal import REFUSED_ENCODING, Rejected
from protocol.summary import IterationSummary
from protocol.zenoh_config import has_match
from protocol.zenoh_keys import (
    InvalidKeyError,
    iteration_key,
    iterations_selector,
    latest_key,
    mission_prefix,
    missions_selector,
    parse_memory_key,
    summary_key,
)

DEFAULT_TIMEOUT_S = 2.0


class MemoryClientError(RuntimeError):
    """The memory could not be reached or answered with an error."""


class MemoryUnavailableError(MemoryClientError):
    """No store (queryable / subscriber) matches the key within the timeout."""


class MemoryTimeoutError(MemoryClientError):
    """The store did not confirm a put within the timeout."""


class RecordNotFoundError(MemoryClientError, LookupError):
    """The store answered but holds no record at that key."""


def _rewrap(exc: RecordError, key: str) -> RecordError:
    return type(exc)(f"{key}: {exc}")


class MemoryClient:
    """Put and fetch ``IterationRecord``s through any Zenoh storage on ``mavilc/**/ilc/**``.

    With a ``fleet_key`` every record put is signed with it and every record fetched must be
    (``RecordSignatureError`` otherwise, naming the key)."""

    def __init__(self, session: zenoh.Session, timeout_s: float = DEFAULT_TIMEOUT_S,
                 fleet_key: bytes | None = None) -> None:
        if timeout_s <= 0:
            raise ValueError(f"timeout_s must be > 0, got {timeout_s}")
        self.session = session
        self.fleet_key = fleet_key
        self.signers: dict[str, str] = {}      # key -> "unsigned" / "hmac-sha256 key <id>" of the last record read
        self.timeout_s = float(timeout_s)

    def _wait(self, matching: Callable[[], bool], what: str, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while not matching():
            if time.monotonic() >= deadline:
                raise MemoryUnavailableError(
                    f"no memory store {what} within {timeout_s:.1f} s: start mavilc-store, embed a "
                    f"MemoryStore, or connect to the router that runs the storage (--zenoh-connect)")
            time.sleep(0.01)

    def wait_for_store(self, key: str, timeout_s: float | None = None) -> None:
        """Block until a queryable answers ``key`` (else ``MemoryUnavailableError``)."""
        with self.session.declare_querier(key) as querier:
            self._wait(lambda: has_match(querier), f"answers queries on {key}",
                       self.timeout_s if timeout_s is None else timeout_s)

    def _query(self, key: str, timeout_s: float | None, parameters: str | None = None) -> list[zenoh.Sample]:
        return self._query_all(key, timeout_s, parameters)[0]

    def _query_all(self, key: str, timeout_s: float | None,
                   parameters: str | None = None) -> tuple[list[zenoh.Sample], list[Rejected]]:
        """Samples and store refusals answering ``key``; any other error reply raises ``MemoryClientError``."""
        t = self.timeout_s if timeout_s is None else timeout_s
        samples, refused = [], []
        with self.session.declare_querier(key, timeout=t) as querier:
            self._wait(lambda: has_match(querier), f"answers queries on {key}", t)
            for reply in querier.get(parameters=parameters):
                if reply.ok is not None:
                    samples.append(reply.ok)
                    continue
                err = reply.err
                if err is None:
                    raise MemoryClientError(f"store reply to {key} is neither a sample nor an error")
                body = err.payload.to_bytes()
                if str(err.encoding) == REFUSED_ENCODING:
                    try:
                        refused.append(Rejected.from_error_payload(body))
                        continue
                    except ValueError:
                        pass
                raise MemoryClientError(f"store replied with an error to {key}: {body.decode(errors='replace')}")
        return samples, refused

    def _fetch_one(self, key: str, timeout_s: float | None) -> IterationRecord | None:
        found, refused = self._query_all(key, timeout_s)
        samples = [s for s in found if str(s.key_expr) == key]
        if not samples:
            for r in refused:
                if r.key == key:
                    raise r.error()
            return None
        return self._decode(key, samples[-1].payload.to_bytes())

    def refused(self, vehicle: str, mission: str, timeout_s: float | None = None) -> list[Rejected]:
        """Stored files of a mission (both loops) the store refused at start-up, with the reasons."""
        _, refused = self._query_all(f"{mission_prefix(vehicle, mission)}/**", timeout_s, "keys_only=true")
        return sorted(refused, key=lambda r: r.key)

    def _decode(self, key: str, payload: bytes) -> IterationRecord:
        try:
            record = decode_record(payload) if self.fleet_key is None else verify_record(payload, self.fleet_key)
            self.signers[key] = record_signer(payload)
        except RecordError as exc:
            raise _rewrap(exc, key) from exc
        mk = parse_memory_key(key)
        if (record.vehicle_id, record.mission, record.loop) != (mk.vehicle, mk.mission, mk.loop) or (
                mk.kind == "iteration" and record.k != mk.k):
            raise RecordError(f"{key}: holds the record of {record.vehicle_id}/{record.mission} "
                              f"{record.loop} k={record.k}")
        return record

    def put_record(self, record: IterationRecord, confirm: bool = True, timeout_s: float | None = None) -> bytes:
        """Put ``record`` on its iteration key (and ``latest`` if it completed); return the payload.

        With ``confirm`` (the default), wait until the store serves the same bytes back, i.e. the
        record is durable; raise ``MemoryTimeoutError`` otherwise.
        """
        t = self.timeout_s if timeout_s is None else timeout_s
        payload = encode_record(record, self.fleet_key)
        ikey = iteration_key(record.vehicle_id, record.mission, record.k, record.loop)
        keys = [ikey] if record.summary.aborted else [ikey, latest_key(record.vehicle_id, record.mission, record.loop)]
        with self.session.declare_publisher(ikey, encoding=RECORD_ENCODING) as pub:
            self._wait(lambda: has_match(pub), f"subscribes to {ikey}", t)
        self._put(keys, payload)
        if confirm:
            deadline = time.monotonic() + t
            next_put = time.monotonic() + 1.0
            while True:
                samples = self._query(keys[-1], max(0.05, deadline - time.monotonic()))
                if any(s.payload.to_bytes() == payload for s in samples if str(s.key_expr) == keys[-1]):
                    break
                now = time.monotonic()
                if now >= deadline:
                    raise MemoryTimeoutError(f"store did not confirm {keys[-1]} within {t:.1f} s")
                if now >= next_put:                 # puts are idempotent: repeat one that got lost
                    self._put(keys, payload)
                    next_put = now + 1.0
                time.sleep(0.005)
        return payload

    def _put(self, keys: list[str], payload: bytes) -> None:
        for key in keys:   # BLOCK: a record must never be dropped by congestion control
            self.session.put(key, payload, encoding=RECORD_ENCODING, congestion_control=zenoh.CongestionControl.BLOCK)

    def publish_summary(self, vehicle: str, mission: str, summary: IterationSummary) -> None:
        """Publish the iteration summary on ``mavilc/<vehicle>/ilc/<mission>/summary`` (JSON)."""
        self.session.put(summary_key(vehicle, mission), encode_summary(vehicle, mission, summary),
                         encoding=JSON_ENCODING)

    def latest(self, vehicle: str, mission: str, loop: str = "position",
               timeout_s: float | None = None) -> IterationRecord | None:
        """The last completed iteration's record, or None if the mission has no memory yet.

        A stored ``latest`` file the store refused raises its ``RecordError`` subclass (with the key and
        the store's reason): that is not "no memory".
        """
        return self._fetch_one(latest_key(vehicle, mission, loop), timeout_s)

    def get(self, vehicle: str, mission: str, k: int, loop: str = "position",
            timeout_s: float | None = None) -> IterationRecord:
        """The record of iteration ``k``; ``RecordNotFoundError`` if none is stored."""
        key = iteration_key(vehicle, mission, k, loop)
        record = self._fetch_one(key, timeout_s)
        if record is None:
            raise RecordNotFoundError(f"no record stored at {key}")
        return record

    def list(self, vehicle: str, mission: str, loop: str = "position",
             timeout_s: float | None = None) -> builtins.list[int]:
        """Iteration indices stored for a mission, ascending (keys only: payloads are not checked)."""
        ks = set()
        for s in self._query(iterations_selector(vehicle, mission, loop), timeout_s, "keys_only=true"):
            try:
                mk = parse_memory_key(str(s.key_expr))
            except InvalidKeyError:
                continue
            if mk.kind == "iteration" and mk.k is not None:
                ks.add(mk.k)
        return sorted(ks)

    def missions(self, vehicle: str | None = None, timeout_s: float | None = None) -> builtins.list[tuple[str, str]]:
        """(vehicle, mission) pairs that have a latest record, sorted."""
        out = set()
        for s in self._query(missions_selector(vehicle), timeout_s, "keys_only=true"):
            try:
                mk = parse_memory_key(str(s.key_expr))
            except InvalidKeyError:
                continue
            out.add((mk.vehicle, mk.mission))
        return sorted(out)
