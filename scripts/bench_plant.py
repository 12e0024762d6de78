"""Benchmark the lockstep plant against bare pymavlink on loopback (python scripts/bench_plant.py --help).

Prints, in one run, with the machine's load at the start and at the end:
1. the bare pymavlink ping-pong rate: a SET_ATTITUDE_TARGET out, an ATTITUDE back, between two
   processes on 127.0.0.1 (exchanges/s): the ceiling for any lockstep loop in Python; and the same answered
   with a lockstep step's whole message set, all of it decoded: the ceiling of item 4's ratio with no physics
   and no learner (the messages alone); and with only the two messages the ground station must have each step
   (ATTITUDE, LOCAL_POSITION_NED): the ceiling were the rotor outputs and the ground truth cut from the step;
2. the lockstep control steps/s of a minimal setpoint loop against a real sitl-plant process
   (one SET_ATTITUDE_TARGET, wait for the ATTITUDE of the new step; the client decodes only the
   ATTITUDE, as protocol.mavlink_io's ``accept_only`` reads a datagram), the real-time factor
   at the control rate, and the plant's CPU per step in it (items 1-2: scripts/bench_loop.py);
3. the ratio of the two;
4. the end-to-end lockstep speed of ``ilc-gcs fly`` (the demo's take-off, SPD, eq. 5.2) against a
   sitl-plant process, as simulated time / wall time and as steps/s beside the ping-pong floor, and
   the CPU (process time, user + system) per control step: the ground station's in its flight loop
   and the plant's over the same spans (``FlyRunner._fly_iteration`` timed inside the ``ilc-gcs fly``
   process: its own ``time.process_time``, the plant's ``/proc/PID/stat``, 10 ms ticks).
   Load on the machine affects CPU per step less than wall speed; and what a step may take at the 0.60
   target against what its messages alone take (item 1): the time left for both sides' work beside it;
5. items 1 and 4 again with one CPU hog (``python -c 'while 1: pass'``) running, as on a busy machine;
6. the lockstep steps/s again with MAVLink 2 signing on both sides beside off, and what signing costs
   in speed and in CPU per step, in rounds alternating signed and unsigned, medians
   (scripts/bench_signing.py, which also runs on its own);
7. item 4 with MAVLink 2 signing on both sides (``--signing-key`` on the plant with ``--require-signing``
   and on ``ilc-gcs fly``) beside off, in alternating rounds, medians: what signing costs a user's
   learning run, in speed and in each side's CPU per step.
"""
from __future__ import annotations

import argparse
import contextlib
import os
import re
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from typing import Iterator

import bench_signing
from bench_loop import SignedAndPlain, free_udp_port, load_text, lockstep, ping_pong, write_key_file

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


@dataclass(frozen=True)
class FlyRun:
    """One ``ilc-gcs fly`` run against a lockstep plant: its speed and each side's CPU per control step."""

    speed: float
    gcs_cpu_us: float
    plant_cpu_us: float


def fly_run(iterations: int, key_path: str | None = None) -> FlyRun:
    """``ilc-gcs fly`` (take-off, SPD) against a lockstep plant process; with ``key_path``, MAVLink 2
    signing on both sides (the plant requiring it)."""
    port = free_udp_port()
    plant_signing = [] if key_path is None else ["--signing-key", key_path, "--require-signing"]
    gcs_signing = [] if key_path is None else ["--signing-key", key_path]
    plant = subprocess.Popen([sys.executable, "-m", "sitl_plant", "--out", f"udpout:127.0.0.1:{port}",
                              "--clock", "lockstep", "--disturbance", "repetitive", "--max-wall-s", "600",
                              *plant_signing], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        out = subprocess.run([sys.executable, "-c", GCS_TIMED, str(plant.pid), "fly", "--connect",
                              f"udpin:127.0.0.1:{port}", "--mission", "takeoff", "--law", "spd",
                              "--iterations", str(iterations), "--no-memory", *gcs_signing],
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


def compare_signed_fly(iterations: int, rounds: int) -> None:
    """Item 7: ``ilc-gcs fly`` signed beside unsigned, alternating (a shared machine drifts), medians."""
    with tempfile.TemporaryDirectory() as tmp:
        key_path = write_key_file(tmp, os.urandom(32))
        runs = SignedAndPlain(rounds, lambda signed: fly_run(iterations, key_path if signed else None))
    plain, signed = runs.medians(lambda r: r.speed)
    g0, g1 = runs.medians(lambda r: r.gcs_cpu_us)
    p0, p1 = runs.medians(lambda r: r.plant_cpu_us)
    print(f"ilc-gcs fly lockstep with MAVLink 2 signing (required, both sides): x{signed:.1f} against x{plain:.1f} "
          f"unsigned (medians of {rounds}, alternating); signing costs {100 * (1 - signed / plain):.1f} % of the "
          f"speed (target < 15 %); CPU per step: ground station {g1:.0f} against {g0:.0f} us "
          f"({100 * (g1 / g0 - 1):+.1f} %), plant {p1:.0f} against {p0:.0f} us ({100 * (p1 / p0 - 1):+.1f} %)")


def budget_text(floor: float, step_floor: float, state_floor: float, steps_per_s: float) -> str:
    """What a step may take at 0.60 of the floor, what its messages alone take (4, or the 2 the ground
    station needs), and what is left beside them for both sides' work, against what that work takes now."""
    allowed_us, step_us = 1e6 / (0.60 * floor), 1e6 / steps_per_s
    four_us, two_us = 1e6 / step_floor, 1e6 / state_floor
    return (f"at 0.60 of the floor a step may take {allowed_us:.0f} us; its messages alone take {four_us:.0f} us "
            f"(four) or {two_us:.0f} us (two), leaving {allowed_us - four_us:.0f} or {allowed_us - two_us:.0f} us "
            f"for both sides' physics, attitude loop, estimator, safety and learner, which take "
            f"{step_us - four_us:.0f} us a step now ({step_us:.0f} us in all)")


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
    p.add_argument("--fly-iterations", type=int, default=9, help="take-off iterations of the end-to-end run")
    p.add_argument("--signing-rounds", type=int, default=bench_signing.SIGNING_ROUNDS,
                   help="signed/unsigned runs, alternating (the minimal loop's and ilc-gcs fly's)")
    p.add_argument("--signing-n", type=int, default=bench_signing.SIGNING_STEPS,
                   help="control steps per signed/unsigned run of the minimal loop")
    p.add_argument("--minimal-streams", action="store_true",
                   help="stream only ATTITUDE (SR_* = 0 otherwise) to see the cost of the default streams")
    p.add_argument("--signed-fly-only", action="store_true", help="only item 7: ilc-gcs fly signed beside unsigned")
    args = p.parse_args(argv)
    if args.signed_fly_only:
        print(f"start: {load_text()}")
        compare_signed_fly(args.fly_iterations, args.signing_rounds)
        print(f"end: {load_text()}")
        return 0
    extra = ["--rate-hz", str(args.rate_hz)]
    if args.minimal_streams:
        from sitl_plant.params_table import STREAM_PARAMS
        extra += [x for name, msg in STREAM_PARAMS.items() if msg != "ATTITUDE" for x in ("--param", f"{name}=0")]
        extra += ["--param", "SR_ATTITUDE=100"]
    print(f"start: {load_text()}")
    pp = ping_pong(args.n)
    print(f"bare pymavlink ping-pong on loopback: {pp:8.0f} exchanges/s")
    step_floor = ping_pong(args.n, answer="step")
    print(f"the same, answered with a lockstep step's four messages, all decoded (no physics, no learner): "
          f"{step_floor:8.0f} exchanges/s, ratio {step_floor / pp:.2f}: the ceiling of ilc-gcs fly's ratio below")
    state_floor = ping_pong(args.n, answer="state")
    print(f"the same, answered with only ATTITUDE and LOCAL_POSITION_NED (the rotor outputs and ground truth cut): "
          f"{state_floor:8.0f} exchanges/s, ratio {state_floor / pp:.2f}")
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
        if not hog:
            print(budget_text(pp, step_floor, state_floor, x * args.rate_hz))
    bench_signing.compare(args.signing_n, args.autopilot, extra, args.signing_rounds, args.rate_hz,
                          base.messages_per_step)
    compare_signed_fly(args.fly_iterations, args.signing_rounds)
    print(f"end: {load_text()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
