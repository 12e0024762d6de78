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
import io
import os
import re
import select
import socket
import statistics
import subprocess
import sys
import tempfile
import time
import timeit
from dataclasses import dataclass
from functools import partial
from typing import Callable, Iterator

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from protocol import mavlink_profile as prof
from protocol.mavlink_io import datagram_packets, packet_msgid

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))
from plant_process import PlantProcess, free_udp_port  # noqa: E402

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


def in_process_cpu_us(autopilot: str, extra: list[str], key: bytes | None, steps: int = 300,
                      blocks: int = 7) -> float:
    """CPU us per step of the minimal lockstep loop with both ends in this one process: the plant's own
    server (sitl_plant.server.PlantServer, its UDP link and telemetry) and the client's pack, send,
    receive and decode, over 127.0.0.1, no other process in between: no wake-ups, no scheduler, so
    the least of ``blocks`` blocks is a figure the machine's load hardly moves. Signed with ``key``
    (the plant requiring it), as in :func:`lockstep`."""
    from protocol.signing import now_ticks
    from sitl_plant.__main__ import build_parser, config_from_args
    from sitl_plant.server import PlantServer

    with tempfile.TemporaryDirectory() as tmp, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as client:
        client.bind(("127.0.0.1", 0))
        args = ["--out", f"udpout:127.0.0.1:{client.getsockname()[1]}", "--clock", "lockstep",
                "--autopilot", autopilot, *extra]
        mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        if key is not None:
            key_file = os.path.join(tmp, "key")
            with open(os.open(key_file, os.O_WRONLY | os.O_CREAT, 0o600), "wb") as f:
                f.write(key)
            args += ["--signing-key", key_file, "--require-signing"]
            mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.timestamp = key, True, now_ticks()
        with contextlib.redirect_stdout(io.StringIO()):          # its start-up and closing log lines
            srv = PlantServer(config_from_args(build_parser().parse_args(args)))
        try:
            srv.heartbeat()                                  # a udpout link binds its port on the first send
            plant_addr = ("127.0.0.1", srv.links.links[0].conn.port.getsockname()[1])
            srv.iteration_reset(0.0, 0.0, -10.0, 0.0, True)
            client.setblocking(False)
            c = RawClient(plant_addr[1], client, mav, frozenset({mavlink.MAVLINK_MSG_ID_ATTITUDE}))

            def step() -> None:
                stamp = srv.vehicle.t_us // 1000 + int(round(1000.0 / srv.params.get(prof.PARAM_CTRL_RATE_HZ)))
                client.sendto(mavlink.MAVLink_set_attitude_target_message(
                    stamp, 1, 1, 7, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 0.523).pack(mav), plant_addr)
                srv.poll(0.1)
                with contextlib.suppress(BlockingIOError):
                    while True:
                        c._messages(client.recv(4096))

            for _ in range(WARMUP_STEPS):
                step()
            t0_ms = srv.vehicle.t_us // 1000
            best = float("inf")
            for _ in range(blocks):
                c0 = time.process_time()
                for _ in range(steps):
                    step()
                best = min(best, (time.process_time() - c0) / steps)
            if srv.vehicle.t_us // 1000 - t0_ms < blocks * steps:       # every setpoint stepped it
                raise RuntimeError("the in-process plant did not step on every setpoint")
            return 1e6 * best
        finally:
            with contextlib.redirect_stdout(io.StringIO()):
                srv.links.close()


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


def _pack_all(msgs: list, mav: object) -> None:
    for x in msgs:
        x.pack(mav)


def _parse_all(frames: list[bytearray], mav: object) -> None:
    for b in frames:
        mav.signing.stream_timestamps.clear()     # each frame counts as new (no replay refusal)
        mav.decode(b)


def signing_cpu_us() -> tuple[float, float]:
    """pymavlink's CPU per message for signing (pack) and for checking (parse), signed minus unsigned, from
    timeit on ATTITUDE and LOCAL_POSITION_NED: a figure that the machine's load does not move."""
    from pymavlink.dialects.v20 import common as m

    def endpoint(key: bytes | None) -> object:
        mav = m.MAVLink(None, srcSystem=1, srcComponent=1)
        if key is not None:
            mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.timestamp = key, True, 1
        return mav

    msgs = [m.MAVLink_attitude_message(1, .1, .2, .3, .01, .02, .03),
            m.MAVLink_local_position_ned_message(1, 1.0, 2.0, 3.0, .1, .2, .3)]
    out: dict[bool, tuple[float, float]] = {}
    for signed in (False, True):
        key = b"k" * 32 if signed else None
        tx, rx = endpoint(key), endpoint(key)
        frames = [bytearray(x.pack(tx)) for x in msgs]
        pack_s = min(timeit.repeat(partial(_pack_all, msgs, tx), number=3000, repeat=5)) / 3000 / len(msgs)
        parse_s = min(timeit.repeat(partial(_parse_all, frames, rx), number=3000, repeat=5)) / 3000 / len(msgs)
        out[signed] = (pack_s, parse_s)
    return 1e6 * (out[True][0] - out[False][0]), 1e6 * (out[True][1] - out[False][1])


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
    # signed against unsigned, alternately (a shared machine drifts within a run): medians of each
    runs: dict[bool, list[LockstepRun]] = {False: [], True: []}
    for _ in range(args.signing_rounds):
        for signed in (False, True):
            runs[signed].append(lockstep(args.n, args.autopilot, extra, key=os.urandom(32) if signed else None))

    def median(signed: bool, what: Callable[[LockstepRun], float]) -> float:
        return statistics.median(what(r) for r in runs[signed])

    plain, signed = median(False, lambda r: r.steps_per_s), median(True, lambda r: r.steps_per_s)
    plain_us, signed_us = median(False, lambda r: r.plant_cpu_us), median(True, lambda r: r.plant_cpu_us)
    plain_cpu, signed_cpu = median(False, lambda r: r.cpu_us), median(True, lambda r: r.cpu_us)
    print(f"lockstep plant with MAVLink 2 signing (required, both sides): {signed:8.0f} steps/s "
          f"= {signed / args.rate_hz:.1f}x real time against {plain:.0f} unsigned (medians of {args.signing_rounds}, "
          f"alternating); signing costs {100 * (1 - signed / plain):.1f} % of the speed (target < 15 %); "
          f"CPU per step, both sides: {signed_cpu:.0f} against {plain_cpu:.0f} us "
          f"({100 * (signed_cpu / plain_cpu - 1):+.1f} %), "
          f"of it the plant's {signed_us:.0f} against {plain_us:.0f} us ({100 * (signed_us / plain_us - 1):+.1f} %)")
    inproc: dict[bool, list[float]] = {False: [], True: []}
    for _ in range(args.signing_rounds):
        for signed in (False, True):
            inproc[signed].append(in_process_cpu_us(args.autopilot, extra, os.urandom(32) if signed else None))
    p_us, s_us = statistics.median(inproc[False]), statistics.median(inproc[True])
    print(f"the same loop, both ends in one process (no wake-ups; least of 7 blocks of 300 steps, medians of "
          f"{args.signing_rounds}): {s_us:.1f} us CPU per step signed against {p_us:.1f} unsigned: signing costs "
          f"{100 * (s_us / p_us - 1):+.1f} % of the loop's CPU (a lockstep loop's speed is its CPU plus the wake-ups)")
    per_step = base.messages_per_step
    sign_us, check_us = signing_cpu_us()
    per_step_us = per_step * sign_us + check_us          # it signs what it sends, checks the one setpoint
    print(f"signing's own CPU (pymavlink, timeit): +{sign_us:.2f} us to sign and +{check_us:.2f} us to check a "
          f"message; at {per_step:.1f} messages sent per lockstep step the plant spends {per_step_us:.1f} us per step "
          f"on it, {100 * per_step_us / plain_us:.1f} % of its {plain_us:.0f} us")
    return 0


if __name__ == "__main__":
    sys.exit(main())
