"""A lockstep step's MAVLink work: pymavlink's path against protocol.wire_pack / wire_decode.

python scripts/bench_wire.py [--number N] [--repeat R]

CPU per step by timeit (least of --repeat blocks: short blocks, so the least is one the machine's load did not
interrupt), unsigned and signed:
- the plant's telemetry of one step of ``ilc-gcs fly`` (ATTITUDE, LOCAL_POSITION_NED, ACTUATOR_OUTPUT_STATUS,
  DEBUG_VECT): pymavlink's message objects packed by ``MAVLink.send`` against WireMessages packed by WirePacker;
- the setpoint (SET_ATTITUDE_TARGET): packed (the ground station) and decoded (the plant);
- the ground station's read of the step's state (ATTITUDE + LOCAL_POSITION_NED): pymavlink's ``decode``
  against WireDecoder.
Both paths give the same bytes and the same objects (tests/test_wire_pack.py, tests/test_wire_decode.py).
"""
from __future__ import annotations

import argparse
import sys
import timeit
from typing import Any, Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from protocol.wire_decode import WireDecoder
from protocol.wire_pack import WireMessage, WirePacker, WireType


class _Null:
    def write(self, _buf: bytes) -> None:
        pass


def _endpoint(key: bytes | None) -> Any:
    mav = mavlink.MAVLink(_Null(), srcSystem=1, srcComponent=1)
    if key is not None:
        mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.timestamp = key, True, 1
    return mav


TELEMETRY = [
    (mavlink.MAVLink_attitude_message, (1000, 0.01, -0.02, 0.3, 0.001, 0.002, 0.003)),
    (mavlink.MAVLink_local_position_ned_message, (1000, 0.1, -0.2, -5.0, 0.01, 0.02, -1.0)),
    (mavlink.MAVLink_actuator_output_status_message, (1_000_000, 4, [0.52, 0.53, 0.51, 0.52] + [0.0] * 28)),
    (mavlink.MAVLink_debug_vect_message, (b"TRUTH_NED", 1_000_000, 0.1, -0.2, -5.0)),
]
# what the plant sent before protocol.wire_pack: ACTUATOR_OUTPUT_STATUS's unused channels as -0.0, which
# pymavlink's packer has no trailing zeros to strip from (one Python loop turn per zero byte)
PYMAVLINK_TELEMETRY = TELEMETRY[:2] + [(mavlink.MAVLink_actuator_output_status_message,
                                        (1_000_000, 4, [0.52, 0.53, 0.51, 0.52] + [-0.0] * 28))] + TELEMETRY[3:]
SETPOINT = (mavlink.MAVLink_set_attitude_target_message, (1010, 1, 1, 0, [1.0, 0.001, -0.002, 0.1], 0.0, 0.0, 0.0,
                                                          0.52))


def _least_us(fn: Callable[[], None], number: int, repeat: int) -> float:
    return 1e6 * min(timeit.repeat(fn, number=number, repeat=repeat)) / number


def measure(key: bytes | None, number: int, repeat: int) -> dict[str, tuple[float, float]]:
    """(pymavlink us, wire us) per step for each part."""
    out: dict[str, tuple[float, float]] = {}
    mav = _endpoint(key)
    packer = WirePacker(mav)
    wires = [WireMessage(WireType.of(cls), fields) for cls, fields in TELEMETRY]
    sp_cls, sp_fields = SETPOINT
    sp_wire = WireMessage(WireType.of(sp_cls), sp_fields)

    def py_telemetry() -> None:
        for cls, fields in PYMAVLINK_TELEMETRY:
            mav.send(cls(*fields))

    def wire_telemetry() -> None:
        for w in wires:
            packer.pack(w)

    out["plant: pack the step's 4 telemetry messages"] = (_least_us(py_telemetry, number, repeat),
                                                         _least_us(wire_telemetry, number, repeat))
    out["ground station: pack the setpoint"] = (_least_us(lambda: mav.send(sp_cls(*sp_fields)), number, repeat),
                                                _least_us(lambda: packer.pack(sp_wire), number, repeat))
    tx = _endpoint(key)
    sp_packet = bytearray(sp_cls(*sp_fields).pack(tx))
    state = [bytearray(cls(*fields).pack(tx)) for cls, fields in TELEMETRY[:2]]
    rx = _endpoint(key)
    dec = WireDecoder(rx, (mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET, mavlink.MAVLINK_MSG_ID_ATTITUDE,
                           mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED))

    def decode_all(decode: Callable[[bytearray], Any], packets: list[bytearray]) -> Callable[[], None]:
        def run() -> None:
            rx.signing.stream_timestamps.clear()        # each packet counts as new (no replay refusal)
            for p in packets:
                decode(p)
        return run

    out["plant: decode the setpoint"] = (_least_us(decode_all(rx.decode, [sp_packet]), number, repeat),
                                         _least_us(decode_all(dec.decode, [sp_packet]), number, repeat))
    gcs_read = "ground station: decode ATTITUDE + LOCAL_POSITION_NED"
    out[gcs_read] = (_least_us(decode_all(rx.decode, state), number, repeat),
                     _least_us(decode_all(dec.decode, state), number, repeat))
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--number", type=int, default=2000, help="steps per timeit block")
    p.add_argument("--repeat", type=int, default=7, help="blocks (the least is kept)")
    args = p.parse_args(argv)
    totals = {}
    for label, key in (("unsigned", None), ("signed", b"k" * 32)):
        res = measure(key, args.number, args.repeat)
        print(f"{label}:")
        totals[label] = (sum(a for a, _ in res.values()), sum(b for _, b in res.values()))
        for part, (py_us, wire_us) in [*res.items(), ("all of it, per step", totals[label])]:
            print(f"  {part:55s} pymavlink {py_us:6.1f} us, wire {wire_us:6.1f} us "
                  f"({100 * (wire_us / py_us - 1):+.0f} %)")
    (pu, wu), (ps, ws) = totals["unsigned"], totals["signed"]
    print(f"signing adds per step: pymavlink +{ps - pu:.1f} us, wire +{ws - wu:.1f} us")
    return 0


if __name__ == "__main__":
    sys.exit(main())
