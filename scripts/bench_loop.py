"""The minimal lockstep loop and its floor, shared by scripts/bench_plant.py and scripts/bench_signing.py.

- :func:`ping_pong`: the bare pymavlink ping-pong rate, a SET_ATTITUDE_TARGET out and an ATTITUDE back
  between two processes on 127.0.0.1 (exchanges/s): the ceiling for any lockstep loop in Python; with
  ``answer="step"``, the answer is a lockstep step's whole message set (ATTITUDE, LOCAL_POSITION_NED,
  ACTUATOR_OUTPUT_STATUS, the DEBUG_VECT ground truth: what sitl-plant sends ``ilc-gcs fly`` per step, in one
  datagram) and the client decodes all four: the ceiling of ``ilc-gcs fly`` with no physics and no learner;
  with ``answer="state"``, only the two of them the ground station must have to close its loop each step
  (ATTITUDE, LOCAL_POSITION_NED): the ceiling were the rotor outputs and the ground truth cut from the step;
- :func:`lockstep`: the control steps/s of a minimal setpoint loop against a real sitl-plant process
  (one SET_ATTITUDE_TARGET, wait for the ATTITUDE of the new step; the client decodes only the
  ATTITUDE, as protocol.mavlink_io's ``accept_only`` reads a datagram), optionally signed, with each
  side's CPU per step and the messages the plant sent per step.
"""
from __future__ import annotations

import contextlib
import os
import select
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from typing import Callable, Generic, TypeVar

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from protocol import mavlink_profile as prof
from protocol.mavlink_io import datagram_packets, packet_msgid

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))
from plant_process import PlantProcess, free_udp_port  # noqa: E402


def write_key_file(directory: str, key: bytes) -> str:
    """A signing key file (mode 600, as --signing-key wants it) in ``directory``; its path."""
    key_file = os.path.join(directory, "key")
    with open(os.open(key_file, os.O_WRONLY | os.O_CREAT, 0o600), "wb") as f:
        f.write(key)
    return key_file


def load_text() -> str:
    """The machine's load averages (1, 5, 15 min): printed beside every figure (a shared machine)."""
    one, five, fifteen = os.getloadavg()
    return f"load {one:.2f} {five:.2f} {fifteen:.2f}, {os.cpu_count()} CPUs"


ECHO_SERVER = r"""
import socket, sys
from pymavlink.dialects.v20 import ardupilotmega as mavlink
mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.bind(("127.0.0.1", int(sys.argv[1])))
s.settimeout(10)
answer = sys.argv[2]
print("ready", flush=True)
t = 0
while True:
    try:
        data, addr = s.recvfrom(2048)
    except socket.timeout:
        break
    for m in mav.parse_buffer(data) or []:
        if m.get_type() == "SET_ATTITUDE_TARGET":
            t += 10
            out = mavlink.MAVLink_attitude_message(t, 0, 0, 0, 0, 0, 0).pack(mav)
            if answer != "attitude":
                out += mavlink.MAVLink_local_position_ned_message(t, 1.0, 2.0, -3.0, 0.1, 0.2, 0.3).pack(mav)
            if answer == "step":    # as sitl_plant.telemetry packs them (the unused actuator channels as -0.0)
                out += (mavlink.MAVLink_actuator_output_status_message(t * 1000, 4, [0.5] * 4 + [-0.0] * 28).pack(mav)
                        + mavlink.MAVLink_debug_vect_message(b"TRUTH_NED", t * 1000, 1.0, 2.0, -3.0).pack(mav))
            s.sendto(out, addr)
"""
STEP_MESSAGE_IDS = frozenset({30, 32, 375, 250})     # ATTITUDE, LOCAL_POSITION_NED, ACTUATOR_OUTPUT_STATUS, DEBUG_VECT
ANSWERS = ("attitude", "state", "step")             # ping_pong's answers: 1, 2 or 4 messages


class RawClient:
    """A minimal GCS socket: pack with pymavlink, parse with mav.parse_buffer; or, given ``used`` message
    ids, as the ground station's endpoint reads a datagram (protocol.mavlink_io): framed by length, and
    only the packets of those ids decoded (CRC, signature check, payload: pymavlink's ``decode``)."""

    def __init__(self, port: int, sock: socket.socket | None = None, mav: object | None = None,
                 used: frozenset[int] | None = None) -> None:
        self.sock = sock if sock is not None else socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.addr = ("127.0.0.1", port)
        self.mav = mav if mav is not None else mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.used = used
        self.received = 0       # messages received (parsed, or dropped unread by msgid)

    def _messages(self, data: bytes) -> list:
        if self.used is None:
            msgs = self.mav.parse_buffer(data) or []
            self.received += len(msgs)
            return msgs
        packets = datagram_packets(data)
        self.received += len(packets)
        out = []
        for p in packets:
            if packet_msgid(p) in self.used:
                with contextlib.suppress(mavlink.MAVError):
                    out.append(self.mav.decode(p))
        return out

    def send_setpoint(self, thrust: float) -> None:
        msg = mavlink.MAVLink_set_attitude_target_message(0, 1, 1, 7, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, thrust)
        self.sock.sendto(msg.pack(self.mav), self.addr)

    def wait_attitude(self, after_ms: int, timeout_s: float = 2.0) -> int:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            r, _, _ = select.select([self.sock], [], [], 0.1)
            if not r:
                continue
            for m in self._messages(self.sock.recv(4096)):
                if m.get_type() == "ATTITUDE" and m.time_boot_ms > after_ms:
                    return int(m.time_boot_ms)
        raise TimeoutError("no ATTITUDE")


def ping_pong(n: int, answer: str = "attitude") -> float:
    """Exchanges per second between two pymavlink processes, each answered with ``answer``'s messages
    (one of ANSWERS), all of them decoded (module docstring)."""
    if answer not in ANSWERS:
        raise ValueError(f"answer {answer!r}: one of {', '.join(ANSWERS)}")
    port = free_udp_port()
    proc = subprocess.Popen([sys.executable, "-c", ECHO_SERVER, str(port), answer], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        if proc.stdout.readline().strip() != "ready":     # bound: on a busy machine a fixed sleep was too short
            raise RuntimeError("the ping-pong echo server did not start")
        return _exchanges_per_s(RawClient(port, used=None if answer == "attitude" else STEP_MESSAGE_IDS), n, 0.5)
    finally:
        proc.terminate()
        proc.wait(timeout=5)


WARMUP_STEPS = 50


def _exchanges_per_s(c: "RawClient", n: int, thrust: float, warmup: int = WARMUP_STEPS) -> float:
    """Setpoint -> ATTITUDE round trips per second, after ``warmup`` untimed ones."""
    t_ms = 0
    for _ in range(warmup):
        c.send_setpoint(thrust)
        t_ms = c.wait_attitude(t_ms)
    t0 = time.perf_counter()
    for _ in range(n):
        c.send_setpoint(thrust)
        t_ms = c.wait_attitude(t_ms)
    return n / (time.perf_counter() - t0)


@dataclass(frozen=True)
class LockstepRun:
    """One minimal setpoint -> ATTITUDE loop against a lockstep plant process."""

    steps_per_s: float
    plant_cpu_us: float         # the plant's CPU per step (/proc/PID/stat, 10 ms ticks)
    client_cpu_us: float        # the client's (this process's time.process_time) per step
    messages_per_step: float    # what the plant sent per step

    @property
    def cpu_us(self) -> float:
        """Both sides' CPU per step: what the loop costs whatever else runs on the machine."""
        return self.plant_cpu_us + self.client_cpu_us


def lockstep(n: int, autopilot: str, extra: list[str], key: bytes | None = None) -> LockstepRun:
    """Control steps per second of a setpoint -> ATTITUDE loop against the lockstep plant (signed with
    ``key``), each side's CPU us per step in it, and the messages the plant sent per step."""
    args = ["--autopilot", autopilot, "--clock", "lockstep", *extra]
    with tempfile.TemporaryDirectory() as tmp:
        if key is not None:
            args += ["--signing-key", write_key_file(tmp, key), "--require-signing"]
        with PlantProcess(args, signing_key=key) as plant:
            plant.command(prof.CMD_ITERATION_RESET, 0, 0, -10, 0, 1)
            # the plant is bound to this socket (docs/links.md): time the loop on it, with its parser (and
            # signing state), reading only the ATTITUDE it waits for, as the ground station's endpoint would
            c = RawClient(plant.port, plant.conn.port, plant.conn.mav, frozenset({mavlink.MAVLINK_MSG_ID_ATTITUDE}))
            plant.drain()
            assert plant.proc is not None
            before, client0 = process_cpu_s(plant.proc.pid), time.process_time()
            rate = _exchanges_per_s(c, n, 0.523, warmup=WARMUP_STEPS)
            steps = n + WARMUP_STEPS
            return LockstepRun(rate, 1e6 * (process_cpu_s(plant.proc.pid) - before) / steps,
                               1e6 * (time.process_time() - client0) / steps, c.received / steps)


R = TypeVar("R")


class SignedAndPlain(Generic[R]):
    """Runs signed and unsigned in alternating rounds (a shared machine drifts within a run), and the
    median of any figure of each."""

    def __init__(self, rounds: int, run: Callable[[bool], R]) -> None:
        self.rounds = rounds
        self.runs: dict[bool, list[R]] = {False: [], True: []}
        for _ in range(rounds):
            for signed in (False, True):
                self.runs[signed].append(run(signed))

    def medians(self, what: Callable[[R], float]) -> tuple[float, float]:
        """(unsigned, signed) medians of ``what``."""
        return (statistics.median(what(r) for r in self.runs[False]),
                statistics.median(what(r) for r in self.runs[True]))


def process_cpu_s(pid: int) -> float:
    """User + system CPU of a running process (``/proc/PID/stat``, clock ticks; as GCS_TIMED reads it)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
