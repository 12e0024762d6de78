"""Signed iteration records (schema version 2, HMAC-SHA256 with the fleet key): sign, verify, refuse forgeries."""
from __future__ import annotations

import hashlib
import struct

import pytest
from test_records import _fields, make_record

from protocol.records import (
    IterationRecord,
    RecordSignatureError,
    RecordVersionError,
    _frame,
    _header,
    decode_record,
    encode_record,
    key_id,
    record_signer,
    verify_record,
)

KEY = bytes(range(32))
OTHER = bytes(range(1, 33))


def _reseal(body: bytes) -> bytes:
    """A payload with its SHA-256 recomputed: what a forger who knows the format can always make."""
    return body + hashlib.sha256(body).digest()


def test_signed_record_verifies_and_decodes_to_the_same_record() -> None:
    rec = make_record()
    signed = encode_record(rec, KEY)
    assert signed == encode_record(rec, KEY)                         # deterministic
    assert len(signed) == len(encode_record(rec)) + 40               # key id + HMAC
    assert record_signer(signed) == f"hmac-sha256 key {key_id(KEY).hex()}"
    assert record_signer(encode_record(rec)) == "unsigned"
    back = verify_record(signed, KEY)
    assert encode_record(back, KEY) == signed
    assert decode_record(signed).k == rec.k                          # readable without the key


def test_unsigned_or_other_key_or_forged_signature_is_refused() -> None:
    rec = make_record()
    with pytest.raises(RecordSignatureError, match="unsigned"):
        verify_record(encode_record(rec), KEY)
    with pytest.raises(RecordSignatureError, match="another key"):
        verify_record(encode_record(rec, OTHER), KEY)
    signed = bytearray(encode_record(rec, KEY))
    signed[-33] ^= 0x01                                              # last HMAC byte, SHA-256 resealed
    with pytest.raises(RecordSignatureError, match="does not verify"):
        verify_record(_reseal(bytes(signed[:-32])), KEY)
    # the content changed under a copied signature: right format, right SHA-256, wrong HMAC
    forged_rec = IterationRecord(**{**_fields(rec), "k": rec.k + 1,
                                    "summary": make_record(k=rec.k + 1).summary})
    genuine = encode_record(rec, KEY)
    forged = encode_record(forged_rec)[:-32]
    prefix = struct.unpack_from("<4sHHII", forged)
    forged = struct.pack("<4sHHII", prefix[0], prefix[1], 1, prefix[3], prefix[4]) + forged[16:]
    forged = _reseal(forged + genuine[-72:-32])
    assert decode_record(forged).k == rec.k + 1                      # integrity alone accepts it
    with pytest.raises(RecordSignatureError, match="does not verify"):
        verify_record(forged, KEY)


def test_version_1_records_stay_readable_as_unsigned() -> None:
    header, arrays = _header(make_record())
    v1 = _frame(header, arrays, version=1)
    assert decode_record(v1).schema_version == 1
    assert record_signer(v1) == "unsigned"
    with pytest.raises(RecordSignatureError, match="unsigned"):
        verify_record(v1, KEY)
    with pytest.raises(RecordVersionError, match="version 1"):
        encode_record(decode_record(v1), KEY)
