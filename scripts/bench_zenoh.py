"""Median latency of put, store and query for one iteration record, and the resume time.

The record is realistic: 501 samples x 12 channels (t_s, u1 ux uy dux duy u2 u3 u4, e_x e_y e_z).
The store runs as its own ``mavilc-store`` process on loopback (``--embedded``: in this process).

    put     session.put of the encoded record on iter/<k> (returns when handed to Zenoh)
    store   MemoryClient.put_record: put iter/<k> + latest, until the store serves it back (on disk)
    query   get of iter/<k>: request to payload received, not decoded
    resume  MemoryClient.latest(): fetch and fully validate/decode the last record

``--gcs N``: also time N real ``ilc-gcs fly --resume`` starts against a lockstep plant (take-off
learned for 2 iterations first, embedded store): the GCS's own figure for fetching, checking and
restoring the latest record, and the wall time from launching the process to its resume line and
to the first resumed iteration's progress line.
"""
from __future__ import annotations

import argparse
import os
import re
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable, TypeVar

import numpy as np
import zenoh

from ilc_gcs.memory.client import MemoryClient
from ilc_gcs.memory.store import MemoryStore
from protocol.records import RECORD_ENCODING, IterationRecord, decode_record, encode_record, verify_record
from protocol.summary import IterationSummary
from protocol.zenoh_config import ZenohOptions, free_tcp_endpoint, open_session
from protocol.zenoh_keys import iteration_key

FLEET_KEY = bytes(range(32))            # a benchmark key (--memory-key reads a file)


T = TypeVar("T")


def timed(into: list[float], fn: Callable[..., T], *args: object) -> T:
    """fn(*args), its wall time appended to ``into``."""
    t0 = time.perf_counter()
    out = fn(*args)
    into.append(time.perf_counter() - t0)
    return out

def make_record(k: int) -> IterationRecord:
    rng = np.random.default_rng(k)
    t = np.linspace(0.0, 10.0, 501)
    inputs = {n: rng.standard_normal(501) for n in ("u1", "ux", "uy", "dux", "duy", "u2", "u3", "u4")}
    errors = {n: rng.standard_normal(501) * 1e-2 for n in ("e_x_m", "e_y_m", "e_z_m")}
    return IterationRecord("bench", "square", k, "pd-pd", {"kp": [0.1, 0.1, 35, 15, 2, 75]}, {"s": 0.5}, t,
                           inputs, errors, IterationSummary(k, .1, .1, .1, 1, 1, 1, 10, .3),
                           {"duration_s": 10.0}, {"mass_kg": 0.52})


def ms(values: list[float]) -> str:
    return f"{1e3 * statistics.median(values):8.3f} ms  (p90 {1e3 * float(np.percentile(values, 90)):.3f})"


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _timed_lines(cmd: list[str], needles: tuple[str, ...], timeout_s: float = 120.0) -> tuple[list[float], str]:
    """Launch cmd; wall seconds until each needle first appears on stdout, and all of stdout."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    assert proc.stdout is not None
    found: dict[str, float] = {}
    out = []
    for line in proc.stdout:
        out.append(line)
        for n in needles:
            if n in line and n not in found:
                found[n] = time.perf_counter() - t0
        if time.perf_counter() - t0 > timeout_s:
            proc.kill()
            break
    proc.wait(timeout=30)
    if len(found) != len(needles) or proc.returncode != 0:
        raise RuntimeError(f"{cmd[3:6]} failed ({proc.returncode}):\n{''.join(out[-10:])}")
    return [found[n] for n in needles], "".join(out)


def gcs_resume(reps: int) -> None:
    """Median of ``reps`` real ``ilc-gcs fly --resume`` starts (plant in lockstep, embedded store)."""
    root = Path(tempfile.mkdtemp(prefix="mavilc-bench-gcs-"))
    port = _free_udp_port()
    plant = subprocess.Popen([sys.executable, "-m", "sitl_plant", "--out", f"udpout:127.0.0.1:{port}", "--clock",
                              "lockstep", "--disturbance", "repetitive", "--max-wall-s", "600"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    fly = [sys.executable, "-u", "-m", "ilc_gcs.cli", "fly", "--connect", f"udpin:127.0.0.1:{port}", "--mission",
           "circle", "--vehicle-id", "bench", "--store-root", str(root), "--heartbeat-timeout", "30", "--no-land"]
    inner, to_line, to_iter = [], [], []
    try:
        _timed_lines([*fly, "--iterations", "2"], ("circle iter   2",))
        for _ in range(reps):
            (t_line, t_iter), out = _timed_lines([*fly, "--resume", "--iterations", "1"],
                                                 ("memory: resuming", "circle iter "))
            inner.append(float(re.search(r"restored in ([0-9.]+) ms", out).group(1)) / 1e3)  # type: ignore[union-attr]
            to_line.append(t_line)
            to_iter.append(t_iter)
    finally:
        plant.terminate()
        plant.wait(timeout=10)
    print(f"ilc-gcs fly --resume (circle, 2001 samples; {reps} starts, median; store holds 2+{reps} iterations)")
    print(f"  fetch+check+restore in the GCS {ms(inner)}")
    print(f"  launch -> resume line          {ms(to_line)}   (Python start, Zenoh, store load, MAVLink heartbeat)")
    print(f"  launch -> first resumed iter   {ms(to_iter)}   (+ plant reset, arming, 20 s simulated in lockstep)")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--reps", type=int, default=50, help="repetitions per measurement (default 50)")
    p.add_argument("--embedded", action="store_true", help="run the store in this process instead")
    p.add_argument("--gcs", type=int, default=0, metavar="N",
                   help="also time N real 'ilc-gcs fly --resume' starts against a lockstep plant")
    args = p.parse_args()
    root = Path(tempfile.mkdtemp(prefix="mavilc-bench-"))
    ep = free_tcp_endpoint()
    proc = None
    if not args.embedded:
        proc = subprocess.Popen([sys.executable, "-m", "ilc_gcs.memory.store.cli", "--root", str(root),
                                 "--zenoh-listen", ep], stdout=subprocess.PIPE, text=True)
        assert proc.stdout is not None and "ready" in proc.stdout.readline()
    try:
        opts = ZenohOptions(listen=("none",), connect=(ep,)) if proc else ZenohOptions(listen=(ep,))
        with open_session(opts) as opened:
            s = opened.session
            store = MemoryStore(s, root).start() if args.embedded else None
            client = MemoryClient(s, timeout_s=10.0)
            recs = [make_record(k) for k in range(args.reps)]
            payload = encode_record(recs[0])
            enc, dec, put, stored, query, resume = [], [], [], [], [], []
            enc_signed, verify = [], []
            for rec in recs:
                data = timed(enc, encode_record, rec)
                timed(dec, decode_record, data)
                data = timed(enc_signed, encode_record, rec, FLEET_KEY)
                timed(verify, verify_record, data, FLEET_KEY)
                timed(stored, client.put_record, rec)
            for rec in recs:
                t0 = time.perf_counter()
                s.put(iteration_key("bench", "square", rec.k), encode_record(rec), encoding=RECORD_ENCODING,
                      congestion_control=zenoh.CongestionControl.BLOCK)
                put.append(time.perf_counter() - t0)
            time.sleep(0.5)
            with s.declare_querier(iteration_key("bench", "square", 3), timeout=10.0) as querier:
                for _ in recs:
                    t0 = time.perf_counter()
                    got = [r.ok.payload.to_bytes() for r in querier.get() if r.ok]
                    query.append(time.perf_counter() - t0)
                    assert got and len(got[0]) == len(payload)
            for _ in recs:
                t0 = time.perf_counter()
                latest = MemoryClient(s, timeout_s=10.0).latest("bench", "square")
                resume.append(time.perf_counter() - t0)
                assert latest is not None and latest.k == args.reps - 1
            if store is not None:
                store.close()
    finally:
        if proc is not None:
            proc.terminate()
            proc.wait(timeout=10)
    where = "embedded in this process" if args.embedded else "mavilc-store process over tcp/127.0.0.1"
    print(f"one iteration record: 501 samples x 12 channels = {len(payload)} bytes; store {where}; "
          f"{args.reps} reps (median)")
    print(f"  encode  {ms(enc)}")
    print(f"  decode  {ms(dec)}")
    print(f"  encode, signed (HMAC-SHA256)  {ms(enc_signed)}")
    print(f"  decode, verified              {ms(verify)}")
    print(f"  put     {ms(put)}")
    print(f"  store   {ms(stored)}   (put iter+latest, fsync'ed, served back)")
    print(f"  query   {ms(query)}")
    print(f"  resume  {ms(resume)}   (fetch latest + validate + decode)")
    if args.gcs > 0:
        gcs_resume(args.gcs)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
