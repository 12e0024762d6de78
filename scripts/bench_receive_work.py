"""A ground station's work per lockstep answer, counted, not timed (python scripts/bench_receive_work.py).

The answer ``ilc-gcs fly`` gets from our plant at each lockstep step is one datagram of four messages:
ATTITUDE and LOCAL_POSITION_NED (read at once: they are the state), and the report's
ACTUATOR_OUTPUT_STATUS and DEBUG_VECT ground truth, which ``VehicleLink.read_later`` keeps undecoded
until the iteration's report (protocol.mavlink_io.Endpoint.defer). This sends N such answers over
UDP on 127.0.0.1 to a ground station's endpoint, unsigned and signed (the receiver requiring it), and
counts with ``sys.settrace`` the bytecodes of each ``receive`` (the lockstep step's critical path) and,
once at the end, of ``take_deferred`` per packet taken. The count does not move with the machine's load.
"""
from __future__ import annotations

import argparse
import sys
import time
from typing import Any

from protocol.mavlink_io import Endpoint, PeerRule, mavlink
from protocol.signing import SigningGuard, now_ticks

KEY = bytes(range(32))
STATE_IDS = frozenset({mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED})
REPORT_IDS = frozenset({mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS, mavlink.MAVLINK_MSG_ID_DEBUG_VECT})


class Counter:
    """Bytecodes executed while on (sys.settrace opcode events)."""

    def __init__(self) -> None:
        self.ops = 0

    def _trace(self, frame: Any, event: str, _arg: object) -> Any:
        frame.f_trace_opcodes, frame.f_trace_lines = True, False
        if event == "opcode":
            self.ops += 1
        return self._trace

    def on(self) -> None:
        sys.settrace(self._trace)

    def off(self) -> None:
        sys.settrace(None)


def answer(k: int) -> list[object]:
    """What the plant sends at step k in ``ilc-gcs fly`` lockstep (sitl_plant/telemetry.py's shapes)."""
    return [mavlink.MAVLink_attitude_message(k, .1, .2, .3, .01, .02, .03),
            mavlink.MAVLink_local_position_ned_message(k, 1.0, 2.0, 3.0, .1, .2, .3),
            mavlink.MAVLink_actuator_output_status_message(k, 4, [.5, .5, .5, .5] + [-0.0] * 28),
            mavlink.MAVLink_debug_vect_message(b"TRUTH_NED", k, 1.0, 2.0, 3.0)]


def count(signed: bool, n: int) -> tuple[float, float, float, bool]:
    """(bytecodes per answer, messages returned at once per answer, bytecodes per packet taken later, defer on)."""
    def is_heartbeat(m: Any) -> bool:
        return bool(m.get_type() == "HEARTBEAT")
    guard = SigningGuard(KEY, True, lambda _: None) if signed else None
    rx = Endpoint("udpin:127.0.0.1:0", 255, 190, PeerRule("vehicle", 5.0, is_heartbeat), lambda _: None, signing=guard)
    tx = Endpoint(f"udpout:127.0.0.1:{rx.conn.port.getsockname()[1]}", 1, 1, PeerRule("gcs", 5.0, is_heartbeat),
                  lambda _: None)
    try:
        if signed:
            tx.mav.signing.secret_key, tx.mav.signing.sign_outgoing, tx.mav.signing.timestamp = KEY, True, now_ticks()
        on = rx.defer(REPORT_IDS)
        rx.accept_only(STATE_IDS | REPORT_IDS)
        tx.send(mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3))        # binds the link
        for _ in range(50):                                                   # bounded: 50 x 0.1 s
            if rx.receive(0.1):
                break
        c, got, step_ops = Counter(), 0, 0
        for k in range(n):
            tx.send_batch(answer(k))
            time.sleep(0.0005)                                                # the datagram is there to read
            c0 = c.ops
            c.on()
            msgs = rx.receive(0.5)
            c.off()
            step_ops += c.ops - c0
            got += len(msgs)
        c0 = c.ops
        c.on()
        later = rx.take_deferred()
        c.off()
        return step_ops / n, got / n, (c.ops - c0) / max(1, len(later)), on
    finally:
        rx.close()
        tx.close()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("-n", type=int, default=500, help="answers to send")
    args = p.parse_args(argv)
    for signed in (False, True):
        per, msgs, later, on = count(signed, args.n)
        print(f"{'signed (required)' if signed else 'unsigned'}: {per:6.0f} bytecodes per answer, {msgs:.2f} messages "
              f"decoded at once; the report's {'kept' if on else 'decoded at once too (not kept)'}"
              + (f", {later:.0f} bytecodes per packet when taken" if on else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
