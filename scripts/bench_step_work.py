"""Work per lockstep control step, counted, not timed: Python bytecodes and C calls (python scripts/bench_step_work.py).

On a shared machine every timed figure moves with the load (the same code ran the take-off at x6 to
x24 within minutes). A count of what the interpreter executes does not: this flies the demo's
take-off (SPD, eq. 5.2, lockstep, 3 iterations) between a real sitl-plant and a real ``ilc-gcs fly``,
and counts, with ``sys.settrace`` (opcode events) and ``sys.setprofile`` (C calls), on one side at a
time, what its main thread executes: the ground station inside ``FlyRunner._fly_iteration`` (per
flight sample: record, safety checks, the learner, the setpoint out, the answer in), the plant
inside ``PlantServer._receive_all`` (per datagram handled: receive, decode, step, telemetry out).
The other side runs untraced. Tracing slows the traced side about 5x; the lockstep stamps keep the
flight identical (a slow plant may be sent a setpoint again after 10 ms: it answers with its state,
so the plant's figure is per datagram handled). ``--top N`` prints the N functions with the most
bytecodes per step. C work (struct, hashlib, sendto, numba kernels) is counted as calls, not time.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))
from bench_loop import write_key_file  # noqa: E402
from plant_process import free_udp_port  # noqa: E402

COUNTER = r"""
import atexit, sys
side, out, top, argv = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4:]
count = [0, 0, 0]
per = {}
def tracer(frame, event, arg):
    frame.f_trace_opcodes, frame.f_trace_lines = True, False
    if event == "opcode":
        count[0] += 1
        if top:
            k = frame.f_code.co_filename.rsplit("/", 1)[-1] + ":" + frame.f_code.co_name
            per[k] = per.get(k, 0) + 1
    return tracer
def profiler(frame, event, arg):
    if event == "c_call":
        count[1] += 1
def wrap(owner, name):
    f = getattr(owner, name)
    def counted(*a, **k):
        count[2] += 1
        sys.settrace(tracer); sys.setprofile(profiler)
        try:
            return f(*a, **k)
        finally:
            sys.settrace(None); sys.setprofile(None)
    setattr(owner, name, counted)
def report():
    with open(out, "w") as fh:
        fh.write(f"{count[0]} {count[1]} {count[2]}\n")
        for k, v in sorted(per.items(), key=lambda kv: -kv[1])[:top]:
            fh.write(f"{v} {k}\n")
atexit.register(report)
if side == "plant":
    from sitl_plant.server import PlantServer
    wrap(PlantServer, "_receive_all")
    from sitl_plant.__main__ import main
else:
    from ilc_gcs.fly.runner import FlyRunner
    wrap(FlyRunner, "_fly_iteration")
    from ilc_gcs.cli import main
sys.exit(main(argv))
"""
SAMPLES_PER_ITERATION = 501      # the take-off: 5 s at 100 Hz, both ends


def count_side(side: str, iterations: int, top: int,
               signed: bool = False) -> tuple[float, float, list[tuple[float, str]]]:
    """(bytecodes, C calls) per step of ``side`` ("gcs" or "plant") and its top functions by bytecodes per step;
    ``signed``: MAVLink 2 signing on both sides (a fresh key; the plant requires it)."""
    port = free_udp_port()
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "count")
        plant_key, gcs_key = [], []
        if signed:
            key_file = write_key_file(tmp, os.urandom(32))
            plant_key = ["--signing-key", key_file, "--require-signing"]
            gcs_key = ["--signing-key", key_file]
        plant_cmd = ["-c", COUNTER, "plant", out, str(top)] if side == "plant" else ["-m", "sitl_plant"]
        gcs_cmd = ["-c", COUNTER, "gcs", out, str(top)] if side == "gcs" else ["-m", "ilc_gcs.cli"]
        plant = subprocess.Popen([sys.executable, *plant_cmd, "--out", f"udpout:127.0.0.1:{port}", "--clock",
                                  "lockstep", "--disturbance", "repetitive", "--max-wall-s", "900", *plant_key],
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            run = subprocess.run([sys.executable, *gcs_cmd, "fly", "--connect", f"udpin:127.0.0.1:{port}",
                                  "--mission", "takeoff", "--law", "spd", "--iterations", str(iterations),
                                  "--no-memory", "--heartbeat-timeout", "120", *gcs_key],
                                 capture_output=True, text=True, timeout=900)
        finally:
            plant.terminate()
            plant.wait(timeout=30)
        if run.returncode != 0:
            raise RuntimeError(f"ilc-gcs fly failed ({run.returncode}): {run.stderr[-500:]}")
        with open(out) as f:
            lines = f.read().splitlines()
    ops, calls, n = (int(x) for x in lines[0].split())
    steps = iterations * SAMPLES_PER_ITERATION if side == "gcs" else n
    tops: list[tuple[float, str]] = []
    for line in lines[1:]:
        v, name = line.split(" ", 1)
        tops.append((int(v) / steps, name))
    return ops / steps, calls / steps, tops


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--iterations", type=int, default=3)
    p.add_argument("--top", type=int, default=0, help="print the N functions with the most bytecodes per step")
    p.add_argument("--signing", action="store_true", help="MAVLink 2 signing on both sides (the plant requires it)")
    args = p.parse_args(argv)
    signed = " (signed)" if args.signing else ""
    for side, label in (("gcs", "ground station, per flight sample"), ("plant", "plant, per datagram handled")):
        ops, calls, tops = count_side(side, args.iterations, args.top, args.signing)
        print(f"{label}{signed}: {ops:7.0f} bytecodes, {calls:5.0f} C calls")
        for v, name in tops:
            print(f"    {v:7.1f}  {name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
