"""Benchmark the lockstep plant against bare pymavlink on loopback (python scripts/bench_plant.py --help).

Prints, in one run:
1. the bare pymavlink ping-pong rate: a SET_ATTITUDE_TARGET out, an ATTITUDE back, between two
   processes on 127.0.0.1 (exchanges/s): the ceiling for any lockstep loop in Python;
2. the lockstep control steps/s of a minimal setpoint loop against a real sitl-plant process
   (one SET_ATTITUDE_TARGET, wait for the ATTITUDE of the new step; the client decodes only the
   ATTITUDE, as protocol.mavlink_io's ``accept_only`` reads a datagram), the real-time factor
   at the control rate, and the plant's CPU per step in it;
3. the ratio of the two;
4. the end-to-end lockstep speed of ``ilc-gcs fly`` (the demo's take-off, SPD, eq. 5.2) against a
   sitl-plant process, as simulated time / wall time and as steps/s beside the ping-pong floor, and
   the CPU (process time, user + system) per control step: the ground station's in its flight loop
   and the plant's over the same spans (``FlyRunner._fly_iteration`` timed inside the ``ilc-gcs fly``
   process: its own ``time.process_time``, the plant's ``/proc/PID/stat``, 10 ms ticks).
   Load on the machine affects CPU per step less than wall speed;
5. items 1 and 4 again with one CPU hog (``python -c 'while 1: pass'``) running, as on a busy machine;
6. the lockstep steps/s again with MAVLink 2 signing on both sides (``--signing-key`` on the plant
   with ``--require-signing``, the client signing with pymavlink and checking the signature of the
   ATTITUDE it reads), and what signing costs: in speed, and in both sides' CPU per step (the
   client's process time and the plant's), which a loaded machine moves less; and the same loop with
   both ends in this one process (the plant's own server, the client's pack and decode, over UDP on
   127.0.0.1, no wake-ups): its CPU per step signed and unsigned, least of 7 blocks, which the load
   hardly moves.
"""
from __future__ import annotations

import argparse
import contextlib
import os
import re
import select
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from typing import Iterator

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from protocol import mavlink_profile as prof
from protocol.mavlink_io import FAST_DECODE_IDS, datagram_packets, packet_msgid
from protocol.wire_decode import WireDecoder
from protocol.wire_pack import WireMessage, WirePacker, WireType

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))
from plant_process import PlantProcess, free_udp_port  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_signing import report_signing  # noqa: E402

ECHO_SERVER = r"""
import socket, sys
from pymavlink.dialects.v20 import ardupilotmega as mavlink
mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.bind(("127.0.0.1", int(sys.argv[1])))
s.settimeout(10)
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
            s.sendto(mavlink.MAVLink_attitude_message(t, 0, 0, 0, 0, 0, 0).pack(mav), addr)
"""


SET_ATTITUDE_TARGET = WireType.of(mavlink.MAVLink_set_attitude_target_message)


class RawClient:
    """A minimal GCS socket: pack with pymavlink, parse with mav.parse_buffer; or, given ``used`` message
    ids, as the ground station's endpoint reads a datagram and sends its setpoint (protocol.mavlink_io):
    framed by length, only the packets of those ids decoded (CRC, signature check, payload: by
    protocol.wire_decode, to pymavlink's objects), the setpoint packed by protocol.wire_pack."""

    def __init__(self, port: int, sock: socket.socket | None = None, mav: object | None = None,
                 used: frozenset[int] | None = None) -> None:
        self.sock = sock if sock is not None else socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.addr = ("127.0.0.1", port)
        self.mav = mav if mav is not None else mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.used = used
        self.received = 0       # messages received (parsed, or dropped unread by msgid)
        self._decode = WireDecoder(self.mav, FAST_DECODE_IDS).decode
        self._packer = WirePacker(self.mav) if used is not None else None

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
                    out.append(self._decode(p))
        return out

    def send_setpoint(self, thrust: float, stamp_ms: int = 0) -> None:
        fields = (stamp_ms, 1, 1, 7, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, thrust)
        if self._packer is not None:
            self.sock.sendto(self._packer.pack(WireMessage(SET_ATTITUDE_TARGET, fields)), self.addr)
            return
        self.sock.sendto(mavlink.MAVLink_set_attitude_target_message(*fields).pack(self.mav), self.addr)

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


def ping_pong(n: int) -> float:
    """Exchanges per second between two pymavlink processes."""
    port = free_udp_port()
    proc = subprocess.Popen([sys.executable, "-c", ECHO_SERVER, str(port)], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        if proc.stdout.readline().strip() != "ready":     # bound: on a busy machine a fixed sleep was too short
            raise RuntimeError("the ping-pong echo server did not start")
        return _exchanges_per_s(RawClient(port), n, 0.5)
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
            key_file = os.path.join(tmp, "key")
            with open(os.open(key_file, os.O_WRONLY | os.O_CREAT, 0o600), "wb") as f:
                f.write(key)
            args += ["--signing-key", key_file, "--require-signing"]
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


FLY_SPEED = re.compile(r"simulated ([0-9.]+) s in ([0-9.]+) s wall")


GCS_TIMED = r"""
import os, sys, time
from ilc_gcs import cli
from ilc_gcs.fly.runner import FlyRunner
plant_pid = int(sys.argv[1])
def plant_cpu_s():
    with open(f"/proc/{plant_pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
spent = [0.0, 0.0, 0]
fly = FlyRunner._fly_iteration
def timed(self, *args):
    c0, p0 = time.process_time(), plant_cpu_s()
    n = fly(self, *args)
    spent[0] += time.process_time() - c0
    spent[1] += plant_cpu_s() - p0
    spent[2] += n
    return n
FlyRunner._fly_iteration = timed
code = cli.main(sys.argv[2:])
print(f"flight loop cpu {spent[0]:.6f} s, plant {spent[1]:.6f} s over {spent[2]} steps", flush=True)
sys.exit(code)
"""
GCS_CPU = re.compile(r"flight loop cpu ([0-9.]+) s, plant ([0-9.]+) s over ([0-9]+) steps")


def process_cpu_s(pid: int) -> float:
    """User + system CPU of a running process (``/proc/PID/stat``, clock ticks; as GCS_TIMED reads it)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


@dataclass(frozen=True)
class FlyRun:
    """One ``ilc-gcs fly`` run against a lockstep plant: its speed and each side's CPU per control step."""

    speed: float
    gcs_cpu_us: float
    plant_cpu_us: float


def fly_run(iterations: int) -> FlyRun:
    """``ilc-gcs fly`` (take-off, SPD) against a lockstep plant process."""
    port = free_udp_port()
    plant = subprocess.Popen([sys.executable, "-m", "sitl_plant", "--out", f"udpout:127.0.0.1:{port}",
                              "--clock", "lockstep", "--disturbance", "repetitive", "--max-wall-s", "600"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        out = subprocess.run([sys.executable, "-c", GCS_TIMED, str(plant.pid), "fly", "--connect",
                              f"udpin:127.0.0.1:{port}", "--mission", "takeoff", "--law", "spd",
                              "--iterations", str(iterations), "--no-memory"],
                             capture_output=True, text=True, timeout=600)
    finally:
        plant.terminate()
        plant.wait(timeout=10)
    m, c = FLY_SPEED.search(out.stdout), GCS_CPU.search(out.stdout)
    if out.returncode != 0 or m is None or c is None:
        raise RuntimeError(f"ilc-gcs fly failed ({out.returncode}): {out.stderr[-500:]}")
    steps = int(c.group(3))
    return FlyRun(float(m.group(1)) / float(m.group(2)), 1e6 * float(c.group(1)) / steps,
                  1e6 * float(c.group(2)) / steps)


@contextlib.contextmanager
def cpu_hog(on: bool) -> Iterator[None]:
    """One CPU-bound process for the duration (a build, a second test run: a busy machine)."""
    hog = subprocess.Popen([sys.executable, "-c", "while 1: pass"]) if on else None
    try:
        yield
    finally:
        if hog is not None:
            hog.kill()
            hog.wait(timeout=5)


def main(argv: list[str] | None = None) -> int:
    """Run both benchmarks and print the figures."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("-n", type=int, default=3000, help="exchanges / control steps to time")
    p.add_argument("--autopilot", default="px4", choices=("generic", "px4", "ardupilot"))
    p.add_argument("--rate-hz", type=float, default=100.0, help="plant control rate (real-time factor base)")
    p.add_argument("--fly-iterations", type=int, default=3, help="take-off iterations of the end-to-end run")
    p.add_argument("--signing-rounds", type=int, default=3, help="signed/unsigned lockstep runs, alternating")
    p.add_argument("--minimal-streams", action="store_true",
                   help="stream only ATTITUDE (SR_* = 0 otherwise) to see the cost of the default streams")
    args = p.parse_args(argv)
    extra = ["--rate-hz", str(args.rate_hz)]
    if args.minimal_streams:
        from sitl_plant.params_table import STREAM_PARAMS
        extra += [x for name, msg in STREAM_PARAMS.items() if msg != "ATTITUDE" for x in ("--param", f"{name}=0")]
        extra += ["--param", "SR_ATTITUDE=100"]
    pp = ping_pong(args.n)
    print(f"bare pymavlink ping-pong on loopback: {pp:8.0f} exchanges/s")
    base = lockstep(args.n, args.autopilot, extra)
    ls, plant_us = base.steps_per_s, base.plant_cpu_us
    print(f"lockstep plant ({args.autopilot}, {args.rate_hz:g} Hz control, 1 kHz physics): {ls:8.0f} steps/s "
          f"= {ls / args.rate_hz:.1f}x real time (target >= 30x); plant CPU {plant_us:.0f} us per step")
    print(f"ratio lockstep / ping-pong: {ls / pp:.2f}")
    for hog in (False, True):
        label = "one CPU hog" if hog else "quiet"
        with cpu_hog(hog):
            floor = ping_pong(args.n) if hog else pp
            run = fly_run(args.fly_iterations)
        x = run.speed
        print(f"ilc-gcs fly lockstep, {label}: x{x:.1f} real time = {x * args.rate_hz:6.0f} steps/s; "
              f"ping-pong floor {floor:6.0f}/s; ratio {x * args.rate_hz / floor:.2f} "
              f"(targets: >= 0.60 quiet, >= x20 with the hog); CPU per step: ground station {run.gcs_cpu_us:.0f} us "
              f"and plant {run.plant_cpu_us:.0f} us (in its flight loop)")
    report_signing(args.signing_rounds, args.n, args.autopilot, extra, args.rate_hz, base, lockstep, RawClient,
                   WARMUP_STEPS)
    return 0


if __name__ == "__main__":
    sys.exit(main())
