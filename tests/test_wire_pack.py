"""protocol.wire_pack packs the bytes pymavlink packs: every telemetry message the plant streams, signed and
unsigned, with the sequence number and signing timestamp moving as pymavlink's send moves them."""
from __future__ import annotations

import random

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from protocol.wire_pack import WireMessage, WirePacker, WireType


class _Sink:
    def __init__(self) -> None:
        self.out: list[bytes] = []

    def write(self, buf: bytes) -> None:
        self.out.append(bytes(buf))


def _samples(rng: random.Random) -> list[tuple[object, tuple]]:
    f = rng.uniform
    rotors = [f(0, 1) for _ in range(4)]
    return [
        (mavlink.MAVLink_attitude_message, (rng.randrange(2**32), f(-3, 3), f(-1, 1), f(-3, 3), f(-1, 1), 0.0, f(-1, 1))),
        (mavlink.MAVLink_local_position_ned_message, (rng.randrange(2**32), f(-9, 9), 0.0, f(-9, 9), 0.0, 0.0, 0.0)),
        (mavlink.MAVLink_attitude_quaternion_message,
         (rng.randrange(2**32), 1.0, 0.0, f(-1, 1), 0.0, 0.0, 0.0, 0.0, [0.0, 0.0, 0.0, 0.0])),
        (mavlink.MAVLink_actuator_output_status_message, (rng.randrange(2**63), 4, rotors + [0.0] * 28)),
        (mavlink.MAVLink_actuator_output_status_message, (0, 0, [0.0] * 32)),        # all zero: one byte kept
        (mavlink.MAVLink_debug_vect_message, (b"TRUTH_NED", rng.randrange(2**63), f(-9, 9), f(-9, 9), f(-9, 9))),
        (mavlink.MAVLink_global_position_int_message,
         (1, rng.randrange(-2**31, 2**31), 2, -3, 4, -5, 6, 0, 35999)),
        (mavlink.MAVLink_servo_output_raw_message, (7, 0, *[rng.randrange(1000, 2001) for _ in range(4)], *[0] * 12)),
        (mavlink.MAVLink_attitude_target_message, (9, 7, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.5)),
        (mavlink.MAVLink_sys_status_message, (1, 2, 3, 200, 16000, 100, 90, 0, 0, 0, 0, 0, 0)),
        (mavlink.MAVLink_battery_status_message, (0, 0, 1, 2500, [4000] * 4 + [65535] * 6, 100, 12, -1, 90)),
        (mavlink.MAVLink_extended_sys_state_message, (0, 1)),
        (mavlink.MAVLink_system_time_message, (1_700_000_000_000_000, 12345)),
    ]


@pytest.mark.parametrize("signed", [False, True])
def test_same_bytes_as_pymavlink(signed: bool) -> None:
    rng = random.Random(5)
    ref_sink, ref = _Sink(), None
    ref = mavlink.MAVLink(_Sink(), srcSystem=1, srcComponent=1)
    ref.file = ref_sink
    ours = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    ref.seq = ours.seq = 250                          # wraps at 256 within the run
    if signed:
        for mav in (ref, ours):
            mav.signing.secret_key, mav.signing.sign_outgoing = bytes(range(32)), True
            mav.signing.timestamp, mav.signing.link_id = 123_456_789, 3
    packer = WirePacker(ours)
    mine: list[bytes] = []
    for _ in range(3):
        for cls, fields in _samples(rng):
            ref.send(cls(*fields))
            mine.append(packer.pack(WireMessage(WireType.of(cls), fields)))
    assert mine == ref_sink.out
    assert ours.seq == ref.seq and ours.signing.timestamp == ref.signing.timestamp
    # and pymavlink reads them back (CRC, signature)
    rx = mavlink.MAVLink(None, srcSystem=2, srcComponent=1)
    if signed:
        rx.signing.secret_key = bytes(range(32))
    got = [rx.decode(bytearray(b)) for b in mine]
    assert [g.get_type() for g in got] == [cls.msgname for _ in range(3) for cls, _f in _samples(rng)]


def test_key_change_is_picked_up() -> None:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.timestamp = b"a" * 32, True, 1
    packer = WirePacker(mav)
    kind = WireType.of(mavlink.MAVLink_attitude_message)
    packer.pack(WireMessage(kind, (1, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)))
    mav.signing.secret_key = b"b" * 32                  # SETUP_SIGNING changed it
    buf = packer.pack(WireMessage(kind, (2, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)))
    rx = mavlink.MAVLink(None, srcSystem=2, srcComponent=1)
    rx.signing.secret_key = b"b" * 32
    assert rx.decode(bytearray(buf)).time_boot_ms == 2
    rx.signing.secret_key = b"a" * 32
    with pytest.raises(mavlink.MAVError):
        rx.decode(bytearray(buf))


def test_message_builds_the_pymavlink_object() -> None:
    m = WireMessage(WireType.of(mavlink.MAVLink_debug_vect_message), (b"TRUTH_NED", 5, 1.0, 2.0, 3.0))
    msg = m.message()
    assert msg.get_type() == "DEBUG_VECT" and msg.name == "TRUTH_NED" and msg.z == 3.0
