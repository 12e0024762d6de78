"""protocol.wire_decode decodes to what pymavlink's decode gives: the same class and attributes, the same errors
(length, CRC, signature), the same signing accounting; other ids and MAVLink 1 go to pymavlink."""
from __future__ import annotations

import math
import random

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from protocol.wire_decode import WireDecoder

IDS = (mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
       mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET, mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS,
       mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, mavlink.MAVLINK_MSG_ID_DEBUG_VECT)
KEY = bytes(range(32))


def _messages(rng: random.Random) -> list[object]:
    f = rng.uniform
    return [
        mavlink.MAVLink_attitude_message(rng.randrange(2**32), f(-3, 3), 0.0, f(-3, 3), 0.0, 0.0, 0.0),
        mavlink.MAVLink_local_position_ned_message(rng.randrange(2**32), f(-9, 9), f(-9, 9), 0.0, 0.0, 0.0, 0.0),
        mavlink.MAVLink_set_attitude_target_message(rng.randrange(2**32), 1, 1, 7, [1.0, 0.0, f(-1, 1), 0.0],
                                                    0.0, 0.0, 0.0, f(0, 1)),
        mavlink.MAVLink_set_attitude_target_message(0, 0, 0, 0, [0.0] * 4, 0.0, 0.0, 0.0, 0.0),   # all zero
        mavlink.MAVLink_actuator_output_status_message(rng.randrange(2**63), 4, [f(0, 1) for _ in range(4)] + [0.0] * 28),
        mavlink.MAVLink_attitude_quaternion_message(5, 1.0, 0.0, 0.0, 0.0, 0.1, 0.2, 0.3, [0.0, 0.0, 0.0, 0.0]),
        mavlink.MAVLink_debug_vect_message(b"TRUTH_NED", 7, 1.0, 2.0, 3.0),          # char field: pymavlink's
        mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3),                           # not in IDS: pymavlink's
    ]


def _same(a: object, b: object) -> None:
    assert type(a) is type(b)
    va, vb = dict(vars(a)), dict(vars(b))
    ha, hb = vars(va.pop("_header")), vars(vb.pop("_header"))
    assert ha == hb
    assert va.keys() == vb.keys()
    for k in va:
        x, y = va[k], vb[k]
        if isinstance(x, float) and math.isnan(x):
            assert math.isnan(y)
        else:
            assert x == y, k


def _endpoint(key: bytes | None, system: int) -> object:
    mav = mavlink.MAVLink(None, srcSystem=system, srcComponent=1)
    if key is not None:
        mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.timestamp = key, True, 1000
    return mav


@pytest.mark.parametrize("signed", [False, True])
def test_same_messages_as_pymavlink(signed: bool) -> None:
    tx = _endpoint(KEY if signed else None, 1)
    packets = [bytearray(m.pack(tx)) for _ in range(3) for m in _messages(random.Random(3))]
    ref, fast = _endpoint(KEY if signed else None, 2), _endpoint(KEY if signed else None, 2)
    dec = WireDecoder(fast, IDS)
    assert mavlink.MAVLINK_MSG_ID_DEBUG_VECT not in dec.msg_ids       # char fields: pymavlink's decode
    for p in packets:
        _same(dec.decode(bytearray(p)), ref.decode(bytearray(p)))
    for k in ("sig_count", "goodsig_count", "badsig_count", "unsigned_count", "reject_count"):
        assert getattr(fast.signing, k) == getattr(ref.signing, k), k
    assert fast.signing.stream_timestamps == ref.signing.stream_timestamps


def _error(fn: object, packet: bytearray) -> str:
    with pytest.raises(mavlink.MAVError) as e:
        fn(packet)      # type: ignore[operator]
    return str(e.value)


def test_same_errors_as_pymavlink() -> None:
    tx = _endpoint(None, 1)
    good = bytearray(mavlink.MAVLink_attitude_message(1, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0).pack(tx))
    bad_crc = bytearray(good)
    bad_crc[12] ^= 0xFF
    short = good[:-1]
    for p in (bad_crc, short):
        ref, fast = _endpoint(None, 2), _endpoint(None, 2)
        assert _error(WireDecoder(fast, IDS).decode, bytearray(p)) == _error(ref.decode, bytearray(p))


@pytest.mark.parametrize("how", ["unsigned", "wrong key", "replay"])
def test_signature_refused_as_pymavlink_refuses(how: bool) -> None:
    tx = _endpoint(None if how == "unsigned" else (b"x" * 32 if how == "wrong key" else KEY), 1)
    p = bytearray(mavlink.MAVLink_set_attitude_target_message(1, 1, 1, 7, [1.0, 0, 0, 0], 0, 0, 0, 0.5).pack(tx))
    ref, fast = _endpoint(KEY, 2), _endpoint(KEY, 2)
    for mav in (ref, fast):
        mav.signing.allow_unsigned_callback = lambda _mav, _id: False
    dec = WireDecoder(fast, IDS)
    if how == "replay":
        dec.decode(bytearray(p))
        ref.decode(bytearray(p))
    assert _error(dec.decode, bytearray(p)) == _error(ref.decode, bytearray(p)) == "Invalid signature"
    for k in ("sig_count", "goodsig_count", "badsig_count", "reject_count"):
        assert getattr(fast.signing, k) == getattr(ref.signing, k), k
