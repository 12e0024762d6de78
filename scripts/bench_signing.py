"""What MAVLink 2 signing costs the minimal lockstep loop (python scripts/bench_signing.py --help;
scripts/bench_plant.py prints the same lines after its own).

1. the lockstep steps/s of scripts/bench_loop.py's minimal loop with signing on both sides
   (``--signing-key`` on the plant with ``--require-signing``, the client signing with pymavlink and
   checking the signature of the ATTITUDE it reads) beside the same loop unsigned, in rounds that
   alternate signed and unsigned (a shared machine drifts within a run), medians of each; and what
   signing costs: in speed, and in both sides' CPU per step (the client's process time and the
   plant's), which a loaded machine moves less;
2. the same loop with both ends in this one process (the plant's own server, the client's pack and
   decode, over UDP on 127.0.0.1, no wake-ups): its CPU per step signed and unsigned, least of 7
   blocks, which the load hardly moves;
3. pymavlink's own CPU per message to sign and to check (timeit), and what that makes per step at
   the messages the plant sends per step;
4. with ``--instructions`` (valgrind installed): the machine instructions per step of item 2's loop,
   signed and unsigned, counted by ``valgrind --tool=callgrind`` over the timed steps only (switched on
   and off with ``callgrind_control``): what signing costs in work, the same on a loaded machine as on a
   quiet one (both runs go in parallel; each takes a few minutes under valgrind).
"""
from __future__ import annotations

import argparse
import contextlib
import io
import os
import re
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import timeit
from functools import partial
from typing import Callable, Iterator

from bench_loop import WARMUP_STEPS, RawClient, SignedAndPlain, load_text, lockstep, write_key_file
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from protocol import mavlink_profile as prof

# Seven alternating rounds of 10,000 steps (1.4 s each): with three of 3,000 (0.4 s) the cost swung from 2.9 to
# 17.3 % between four runs in a row on a quiet machine (session 10), the machine's own speed moving by more
# than signing costs within a run; with these, 10.3, 11.2, 11.0 % in three runs in a row (docs/speed.md)
SIGNING_STEPS = 10_000
SIGNING_ROUNDS = 7


@contextlib.contextmanager
def in_process_loop(autopilot: str, extra: list[str], key: bytes | None) -> Iterator[Callable[[], None]]:
    """The minimal lockstep loop with both ends in this one process: the plant's own server
    (sitl_plant.server.PlantServer, its UDP link and telemetry) and the client's pack, send, receive and
    decode, over 127.0.0.1, no other process in between (no wake-ups, no scheduler). Yields one step:
    a setpoint out, the plant's step, its answer read; warmed up by WARMUP_STEPS. Signed with ``key``
    (the plant requiring it), as in bench_loop.lockstep. RuntimeError if a setpoint did not step it."""
    from protocol.signing import now_ticks
    from sitl_plant.__main__ import build_parser, config_from_args
    from sitl_plant.server import PlantServer

    with tempfile.TemporaryDirectory() as tmp, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as client:
        client.bind(("127.0.0.1", 0))
        args = ["--out", f"udpout:127.0.0.1:{client.getsockname()[1]}", "--clock", "lockstep",
                "--autopilot", autopilot, *extra]
        mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        if key is not None:
            args += ["--signing-key", write_key_file(tmp, key), "--require-signing"]
        with contextlib.redirect_stdout(io.StringIO()):          # its start-up and closing log lines
            srv = PlantServer(config_from_args(build_parser().parse_args(args)))
        if key is not None:     # the clock after the plant's start-up (a minute under valgrind: "unknown link")
            mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.timestamp = key, True, now_ticks()
        try:
            srv.heartbeat()                                  # a udpout link binds its port on the first send
            plant_addr = ("127.0.0.1", srv.links.links[0].conn.port.getsockname()[1])
            srv.iteration_reset(0.0, 0.0, -10.0, 0.0, True)
            client.setblocking(False)
            c = RawClient(plant_addr[1], client, mav, frozenset({mavlink.MAVLINK_MSG_ID_ATTITUDE}))
            dt_ms = int(round(1000.0 / srv.params.get(prof.PARAM_CTRL_RATE_HZ)))
            stepped = [0]

            def step() -> None:
                stamp = srv.vehicle.t_us // 1000 + dt_ms
                client.sendto(mavlink.MAVLink_set_attitude_target_message(
                    stamp, 1, 1, 7, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 0.523).pack(mav), plant_addr)
                srv.poll(0.1)
                with contextlib.suppress(BlockingIOError):
                    while True:
                        c._messages(client.recv(4096))
                stepped[0] += 1

            for _ in range(WARMUP_STEPS):
                step()
            t0_ms, n0 = srv.vehicle.t_us // 1000, stepped[0]
            yield step
            if srv.vehicle.t_us // 1000 - t0_ms < (stepped[0] - n0) * dt_ms:       # every setpoint stepped it
                raise RuntimeError("the in-process plant did not step on every setpoint")
        finally:
            with contextlib.redirect_stdout(io.StringIO()):
                srv.links.close()


def in_process_cpu_us(autopilot: str, extra: list[str], key: bytes | None, steps: int = 300,
                      blocks: int = 7) -> float:
    """CPU us per step of :func:`in_process_loop`: the least of ``blocks`` blocks, a figure the
    machine's load hardly moves."""
    best = float("inf")
    with in_process_loop(autopilot, extra, key) as step:
        for _ in range(blocks):
            c0 = time.process_time()
            for _ in range(steps):
                step()
            best = min(best, (time.process_time() - c0) / steps)
    return 1e6 * best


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


def compare(n: int, autopilot: str, extra: list[str], rounds: int, rate_hz: float,
            messages_per_step: float) -> None:
    """Print the signed against unsigned figures (the module docstring, items 1-3)."""
    runs = SignedAndPlain(rounds, lambda signed: lockstep(n, autopilot, extra,
                                                          key=os.urandom(32) if signed else None))
    plain, signed = runs.medians(lambda r: r.steps_per_s)
    plain_us, signed_us = runs.medians(lambda r: r.plant_cpu_us)
    plain_cpu, signed_cpu = runs.medians(lambda r: r.cpu_us)
    print(f"lockstep plant with MAVLink 2 signing (required, both sides): {signed:8.0f} steps/s "
          f"= {signed / rate_hz:.1f}x real time against {plain:.0f} unsigned (medians of {rounds}, "
          f"alternating); signing costs {100 * (1 - signed / plain):.1f} % of the speed (target < 15 %); "
          f"CPU per step, both sides: {signed_cpu:.0f} against {plain_cpu:.0f} us "
          f"({100 * (signed_cpu / plain_cpu - 1):+.1f} %), "
          f"of it the plant's {signed_us:.0f} against {plain_us:.0f} us ({100 * (signed_us / plain_us - 1):+.1f} %)")
    inproc = SignedAndPlain(rounds, lambda signed: in_process_cpu_us(autopilot, extra,
                                                                 os.urandom(32) if signed else None))
    p_us, s_us = inproc.medians(lambda us: us)
    print(f"the same loop, both ends in one process (no wake-ups; least of 7 blocks of 300 steps, medians of "
          f"{rounds}): {s_us:.1f} us CPU per step signed against {p_us:.1f} unsigned: signing costs "
          f"{100 * (s_us / p_us - 1):+.1f} % of the loop's CPU (a lockstep loop's speed is its CPU plus the wake-ups)")
    per_step = messages_per_step
    sign_us, check_us = signing_cpu_us()
    per_step_us = per_step * sign_us + check_us          # it signs what it sends, checks the one setpoint
    print(f"signing's own CPU (pymavlink, timeit): +{sign_us:.2f} us to sign and +{check_us:.2f} us to check a "
          f"message; at {per_step:.1f} messages sent per lockstep step the plant spends {per_step_us:.1f} us per step "
          f"on it, {100 * per_step_us / plain_us:.1f} % of its {plain_us:.0f} us")


COUNT_STEPS = 1000
CALLGRIND_COLLECTED = re.compile(r"Collected : ([0-9]+)")


def _count_here(autopilot: str, extra: list[str], signed: bool, steps: int) -> None:
    """Inside valgrind: the in-process loop, instrumentation on for ``steps`` steps only."""
    key = bytes(range(32)) if signed else None
    with in_process_loop(autopilot, extra, key) as step:
        for _ in range(4 * WARMUP_STEPS):
            step()
        subprocess.run(["callgrind_control", "-i", "on", str(os.getpid())], check=True, capture_output=True)
        for _ in range(steps):
            step()
        subprocess.run(["callgrind_control", "-i", "off", str(os.getpid())], check=True, capture_output=True)


def instructions_per_step(autopilot: str, extra: list[str], steps: int = COUNT_STEPS) -> dict[bool, float]:
    """Item 4: {signed: instructions per step} of the in-process loop, from callgrind (both at once)."""
    if shutil.which("valgrind") is None or shutil.which("callgrind_control") is None:
        raise RuntimeError("--instructions needs valgrind (callgrind, callgrind_control)")
    with tempfile.TemporaryDirectory() as tmp:
        procs = {}
        for signed in (False, True):
            cmd = ["valgrind", "--tool=callgrind", "--instr-atstart=no",
                   f"--callgrind-out-file={os.path.join(tmp, f'cg.{int(signed)}')}", sys.executable,
                   os.path.abspath(__file__), "--count-here", "1" if signed else "0", "--count-steps", str(steps),
                   "--autopilot", autopilot, f"--extra={' '.join(extra)}"]
            procs[signed] = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        out = {}
        for signed, proc in procs.items():
            _, err = proc.communicate(timeout=1800)
            m = CALLGRIND_COLLECTED.search(err)
            if proc.returncode != 0 or m is None:
                raise RuntimeError(f"callgrind run failed ({proc.returncode}): {err[-500:]}")
            out[signed] = int(m.group(1)) / steps
    return out


def main(argv: list[str] | None = None) -> int:
    """The minimal loop unsigned (for the messages per step), then the comparison."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("-n", type=int, default=SIGNING_STEPS, help="control steps to time per run")
    p.add_argument("--autopilot", default="px4", choices=("generic", "px4", "ardupilot"))
    p.add_argument("--rate-hz", type=float, default=100.0, help="plant control rate (real-time factor base)")
    p.add_argument("--signing-rounds", type=int, default=SIGNING_ROUNDS,
                   help="signed/unsigned lockstep runs, alternating")
    p.add_argument("--instructions", action="store_true", help="only item 4: instructions per step (callgrind)")
    p.add_argument("--count-here", choices=("0", "1"), help=argparse.SUPPRESS)    # inside valgrind
    p.add_argument("--count-steps", type=int, default=COUNT_STEPS, help=argparse.SUPPRESS)
    p.add_argument("--extra", default="", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    extra = ["--rate-hz", str(args.rate_hz)]
    if args.count_here is not None:
        _count_here(args.autopilot, args.extra.split(), args.count_here == "1", args.count_steps)
        return 0
    print(f"start: {load_text()}")
    if args.instructions:
        ins = instructions_per_step(args.autopilot, extra)
        print(f"instructions per step of the in-process loop (callgrind, {COUNT_STEPS} steps): "
              f"{ins[True]:,.0f} signed against {ins[False]:,.0f} unsigned: signing costs "
              f"{100 * (ins[True] / ins[False] - 1):+.1f} % of the loop's work")
        print(f"end: {load_text()}")
        return 0
    base = lockstep(args.n, args.autopilot, extra)
    compare(args.n, args.autopilot, extra, args.signing_rounds, args.rate_hz, base.messages_per_step)
    print(f"end: {load_text()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
