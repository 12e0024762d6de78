"""A stranger on the same host: a UDP socket that sends junk and forged MAVLink to a link's port (for tests).

Seeded: the same seed sends the same datagrams in the same order. What it sends, in turn:
random bytes, bit-flipped copies of valid frames, and well-formed MAVLink 2 claiming the given
system and component (HEARTBEAT, ATTITUDE with roll NaN, LOCAL_POSITION_NED with x inf,
STATUSTEXT, COMMAND_ACK), or, toward a plant, a ground station's commands and setpoints
(arm, OFFBOARD, iteration reset, PARAM_SET, SET_ATTITUDE_TARGET). It counts what it sent and
what anyone sent back to it (a bound link must send it nothing).
"""
from __future__ import annotations

import random
import select
import socket
import threading
from typing import Any

from plant_process import mavlink

from protocol import mavlink_profile as prof


def _forged_vehicle(mav: Any, rng: random.Random) -> list[Any]:
    t_ms = rng.randrange(0, 20_000)
    return [
        mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0,
                                          mavlink.MAV_STATE_ACTIVE, 3),
        mavlink.MAVLink_attitude_message(t_ms, float("nan"), 0.0, 0.0, 0.0, 0.0, 0.0),
        mavlink.MAVLink_local_position_ned_message(t_ms, float("inf"), 0.0, 0.0, 0.0, 0.0, 0.0),
        mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_CRITICAL, b"Stranger: land now", 0, 0),
        mavlink.MAVLink_command_ack_message(prof.CMD_ITERATION_RESET, mavlink.MAV_RESULT_ACCEPTED, 0, t_ms, 255, 190),
    ]


def _forged_gcs(mav: Any, rng: random.Random) -> list[Any]:
    thrust = rng.random()
    return [
        mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                          mavlink.MAV_STATE_ACTIVE, 3),
        mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0),
        mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, prof.PX4_DO_SET_MODE_BASE, 6,
                                             0, 0, 0, 0, 0),
        mavlink.MAVLink_command_long_message(1, 1, prof.CMD_ITERATION_RESET, 0, 5, 5, -3, 0, 1, 0, 0),
        mavlink.MAVLink_param_set_message(1, 1, prof.PARAM_CTRL_RATE_HZ.encode(), 50.0, mavlink.MAV_PARAM_TYPE_REAL32),
        mavlink.MAVLink_set_attitude_target_message(0, 1, 1, prof.TYPEMASK_BODY_RATES_IGNORE, [1.0, 0.0, 0.0, 0.0],
                                                    0.0, 0.0, 0.0, thrust),
    ]


def datagrams(seed: int, n: int, claim_system: int, claim_component: int, toward: str) -> list[bytes]:
    """``n`` datagrams of junk and forgeries (``toward`` "gcs": forged vehicle telemetry; "plant":
    forged ground-station commands), deterministic in ``seed``."""
    rng = random.Random(seed)
    mav = mavlink.MAVLink(None, srcSystem=claim_system, srcComponent=claim_component)
    make = _forged_vehicle if toward == "gcs" else _forged_gcs
    out: list[bytes] = []
    while len(out) < n:
        kind = rng.randrange(3)
        if kind == 0:
            out.append(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))))
            continue
        frames = [bytes(m.pack(mav)) for m in make(mav, rng)]
        if kind == 1:
            frame = bytearray(rng.choice(frames))
            for _ in range(rng.randrange(1, 4)):
                frame[rng.randrange(len(frame))] ^= 1 << rng.randrange(8)
            out.append(bytes(frame))
        else:
            out.extend(frames)
    return out[:n]


class Stranger(threading.Thread):
    """Sends ``datagrams`` to 127.0.0.1:port one after another, ``gap_s`` apart, once started; counts replies."""

    def __init__(self, port: int, payloads: list[bytes], gap_s: float = 0.002) -> None:
        super().__init__(daemon=True)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.address = self.sock.getsockname()
        self.dest = ("127.0.0.1", port)
        self.payloads = payloads
        self.gap_s = gap_s
        self.sent = 0
        self.replies = 0
        self._halt = threading.Event()

    def run(self) -> None:
        for data in self.payloads:
            if self._halt.is_set():
                break
            try:
                self.sock.sendto(data, self.dest)
                self.sent += 1
            except OSError:
                pass        # ICMP from a port already closed: nobody listens any more
            self._read_replies()
            self._halt.wait(self.gap_s)
        self._read_replies()

    def _read_replies(self) -> None:
        while select.select([self.sock], [], [], 0)[0]:
            try:
                self.sock.recvfrom(65535)
            except OSError:
                return
            self.replies += 1

    def close(self) -> None:
        self._halt.set()
        self.join(timeout=10)
        self.sock.close()
