"""The store's refusal reply (wire contract): why a stored key is not served, and the error it maps to.

A store that refused the stored file of a key answers queries for it with an error reply of
encoding ``REFUSED_ENCODING`` and body ``{"error": "refused", "key", "kind", "reason"}``, so a
client learns why ``latest`` is missing instead of reading "no memory".
"""
from __future__ import annotations

import json
from dataclasses import dataclass

from protocol.record_errors import ERRORS_BY_NAME, RecordCorruptError, RecordError, RecordSchemaError

REFUSED_ENCODING = "application/json;mavilc.store.refused"   # Zenoh encoding of a refusal error reply


@dataclass(frozen=True)
class Rejected:
    """A payload or file the store refused, and why (kept for the operator and the tests).

    ``kind`` is the name of the exception that refused it (``RecordCorruptError``, ``OSError`` ...).
    """

    key: str
    reason: str
    kind: str = "RecordError"

    def error_payload(self) -> bytes:
        """The body of the error reply to a query for this key (encoding ``REFUSED_ENCODING``)."""
        return json.dumps({"error": "refused", "key": self.key, "kind": self.kind, "reason": self.reason},
                          sort_keys=True).encode()

    @classmethod
    def from_error_payload(cls, payload: bytes) -> "Rejected":
        """Parse ``error_payload()``; raise ``ValueError`` if it is not one."""
        try:
            d = json.loads(payload)
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ValueError(f"not a store refusal: {exc}") from exc
        if not isinstance(d, dict) or d.get("error") != "refused" or not all(
                isinstance(d.get(name), str) for name in ("key", "kind", "reason")):
            raise ValueError(f"not a store refusal: {payload[:120]!r}")
        return cls(d["key"], d["reason"], d["kind"])

    def error(self) -> RecordError:
        """The ``RecordError`` subclass for this refusal (a plain RecordError: schema; I/O errors: corrupt)."""
        if self.kind in ERRORS_BY_NAME:
            cls = ERRORS_BY_NAME[self.kind]
        else:
            cls = RecordSchemaError if self.kind == "RecordError" else RecordCorruptError
        return cls(f"{self.key}: the store refused its file: {self.reason}")
