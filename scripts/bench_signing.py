"""Signing's cost in the lockstep benchmark (scripts/bench_plant.py runs it; split out of it in session 5).

- the minimal setpoint -> ATTITUDE loop against a plant process, signed (``--signing-key`` with
  ``--require-signing`` on the plant, the client signing with pymavlink and checking the ATTITUDE it reads)
  against unsigned, alternately: speed and both sides' CPU per step, medians;
- the same loop with both ends in one process (the plant's own server and the client, over UDP on
  127.0.0.1, no wake-ups): CPU per step, least of 7 blocks, which the load hardly moves;
- the sign and check CPU per message (timeit), on the wire path and on pymavlink's.
"""
from __future__ import annotations

import contextlib
import io
import os
import socket
import statistics
import tempfile
import time
import timeit
from functools import partial
from typing import Any, Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from protocol import mavlink_profile as prof


def in_process_cpu_us(autopilot: str, extra: list[str], key: bytes | None, client_cls: Any, warmup: int,
                      steps: int = 300, blocks: int = 7) -> float:
    """CPU us per step of the minimal lockstep loop with both ends in this one process: the plant's own
    server (sitl_plant.server.PlantServer, its UDP link and telemetry) and the client's pack, send,
    receive and decode, over 127.0.0.1, no other process in between: no wake-ups, no scheduler, so
    the least of ``blocks`` blocks is a figure the machine's load hardly moves. Signed with ``key``
    (the plant requiring it), as in bench_plant.lockstep; ``client_cls`` is bench_plant.RawClient."""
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
            c = client_cls(plant_addr[1], client, mav, frozenset({mavlink.MAVLINK_MSG_ID_ATTITUDE}))

            def step() -> None:
                stamp = srv.vehicle.t_us // 1000 + int(round(1000.0 / srv.params.get(prof.PARAM_CTRL_RATE_HZ)))
                c.send_setpoint(0.523, stamp)
                srv.poll(0.1)
                with contextlib.suppress(BlockingIOError):
                    while True:
                        c._messages(client.recv(4096))

            for _ in range(warmup):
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


def _pack_all(msgs: list, mav: object) -> None:
    for x in msgs:
        x.pack(mav)


def _wire_pack_all(msgs: list, packer: Any) -> None:
    for x in msgs:
        packer.pack(x)


def _parse_all(frames: list[bytearray], mav: Any, decode: Callable[[bytearray], Any]) -> None:
    for b in frames:
        mav.signing.stream_timestamps.clear()     # each frame counts as new (no replay refusal)
        decode(b)


def signing_cpu_us(wire: bool) -> tuple[float, float]:
    """CPU per message for signing (pack) and for checking (decode), signed minus unsigned, from timeit on
    ATTITUDE and LOCAL_POSITION_NED: a figure that the machine's load hardly moves. ``wire``: the path the
    plant and the ground station take since session 5 (protocol.wire_pack / wire_decode), else pymavlink's."""
    from protocol.wire_decode import WireDecoder
    from protocol.wire_pack import WireMessage, WirePacker, WireType

    def endpoint(key: bytes | None) -> Any:
        mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        if key is not None:
            mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.timestamp = key, True, 1
        return mav

    fields = [(mavlink.MAVLink_attitude_message, (1, .1, .2, .3, .01, .02, .03)),
              (mavlink.MAVLink_local_position_ned_message, (1, 1.0, 2.0, 3.0, .1, .2, .3))]
    msgs = [cls(*f) for cls, f in fields]
    wires = [WireMessage(WireType.of(cls), f) for cls, f in fields]
    out: dict[bool, tuple[float, float]] = {}
    for signed in (False, True):
        key = b"k" * 32 if signed else None
        tx, rx = endpoint(key), endpoint(key)
        frames = [bytearray(x.pack(tx)) for x in msgs]
        if wire:
            packer, decoder = WirePacker(tx), WireDecoder(rx, (msgs[0].id, msgs[1].id))
            pack = partial(_wire_pack_all, wires, packer)
            parse = partial(_parse_all, frames, rx, decoder.decode)
        else:
            pack, parse = partial(_pack_all, msgs, tx), partial(_parse_all, frames, rx, rx.decode)
        pack_s = min(timeit.repeat(pack, number=3000, repeat=5)) / 3000 / len(msgs)
        parse_s = min(timeit.repeat(parse, number=3000, repeat=5)) / 3000 / len(msgs)
        out[signed] = (pack_s, parse_s)
    return 1e6 * (out[True][0] - out[False][0]), 1e6 * (out[True][1] - out[False][1])


def report_signing(rounds: int, n: int, autopilot: str, extra: list[str], rate_hz: float, base: Any,
                   lockstep: Callable[..., Any], client_cls: Any, warmup: int) -> None:
    """Print signing's cost: ``lockstep`` is bench_plant.lockstep, ``base`` its unsigned run, ``client_cls``
    bench_plant.RawClient."""
    # signed against unsigned, alternately (a shared machine drifts within a run): medians of each
    runs: dict[bool, list[Any]] = {False: [], True: []}
    for _ in range(rounds):
        for signed in (False, True):
            runs[signed].append(lockstep(n, autopilot, extra, key=os.urandom(32) if signed else None))

    def median(signed: bool, what: Callable[[Any], float]) -> float:
        return statistics.median(what(r) for r in runs[signed])

    plain, signed = median(False, lambda r: r.steps_per_s), median(True, lambda r: r.steps_per_s)
    plain_us, signed_us = median(False, lambda r: r.plant_cpu_us), median(True, lambda r: r.plant_cpu_us)
    plain_cpu, signed_cpu = median(False, lambda r: r.cpu_us), median(True, lambda r: r.cpu_us)
    print(f"lockstep plant with MAVLink 2 signing (required, both sides): {signed:8.0f} steps/s "
          f"= {signed / rate_hz:.1f}x real time against {plain:.0f} unsigned (medians of {rounds}, "
          f"alternating); signing costs {100 * (1 - signed / plain):.1f} % of the speed (target < 15 %); "
          f"CPU per step, both sides: {signed_cpu:.0f} against {plain_cpu:.0f} us "
          f"({100 * (signed_cpu / plain_cpu - 1):+.1f} %), "
          f"of it the plant's {signed_us:.0f} against {plain_us:.0f} us ({100 * (signed_us / plain_us - 1):+.1f} %)")
    inproc: dict[bool, list[float]] = {False: [], True: []}
    for _ in range(rounds):
        for signed in (False, True):
            inproc[signed].append(in_process_cpu_us(autopilot, extra, os.urandom(32) if signed else None,
                                                    client_cls, warmup))
    p_us, s_us = statistics.median(inproc[False]), statistics.median(inproc[True])
    print(f"the same loop, both ends in one process (no wake-ups; least of 7 blocks of 300 steps, medians of "
          f"{rounds}): {s_us:.1f} us CPU per step signed against {p_us:.1f} unsigned: signing costs "
          f"{100 * (s_us / p_us - 1):+.1f} % of the loop's CPU (a lockstep loop's speed is its CPU plus the wake-ups)")
    per_step = base.messages_per_step
    py_sign_us, py_check_us = signing_cpu_us(wire=False)
    sign_us, check_us = signing_cpu_us(wire=True)
    per_step_us = per_step * sign_us + check_us          # it signs what it sends, checks the one setpoint
    print(f"signing's own CPU (timeit): +{sign_us:.2f} us to sign and +{check_us:.2f} us to check a message on the "
          f"wire path (pymavlink's: +{py_sign_us:.2f} and +{py_check_us:.2f}); at {per_step:.1f} messages sent per "
          f"lockstep step the plant spends {per_step_us:.1f} us per step on it, {100 * per_step_us / plain_us:.1f} % "
          f"of its {plain_us:.0f} us")

