#!/usr/bin/env python3
"""The vehicle's position noise at rest against the window length: how long a rest measurement must be.

Records LOCAL_POSITION_NED of a disarmed vehicle on the ground for ``--hold-s`` of vehicle time (after
``--skip-s`` for its estimate to settle) and prints, per window length (3, 5, 10, 20, 40 s), the median
and largest per-axis sd (N, E, D) over the windows, detrended and raw. An estimate that wanders slowly
(PX4 SIH: below 0.1 Hz) shows an sd that grows with the window; one that does not (ArduCopter) stays flat
(docs/real_autopilots.md, "How long a window at rest"). Run it beside a SITL:

    python scripts/real_sitl.py px4 --speedup 4 -- python scripts/rest_noise_windows.py --connect udpin:127.0.0.1:14540
    python scripts/real_sitl.py ardupilot --speedup 5 -- python scripts/rest_noise_windows.py
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np
from pymavlink import mavutil

WINDOWS_S = (3.0, 5.0, 10.0, 20.0, 40.0)


def window_sds(t_s: np.ndarray, pos_m: np.ndarray, window_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Per window of ``window_s`` (back to back), the per-axis sd about a least-squares line and about the mean."""
    det, raw = [], []
    for start in np.arange(0.0, t_s[-1] - window_s + 1e-9, window_s):
        sel = (t_s >= start) & (t_s < start + window_s)
        tt, pp = t_s[sel], pos_m[sel]
        a = np.c_[tt - tt.mean(), np.ones_like(tt)]
        coef, *_ = np.linalg.lstsq(a, pp, rcond=None)
        det.append((pp - a @ coef).std(axis=0))
        raw.append(pp.std(axis=0))
    return np.array(det), np.array(raw)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--connect", default="udpin:127.0.0.1:14550", help="MAVLink connection (default %(default)s)")
    p.add_argument("--hold-s", type=float, default=80.0, help="vehicle seconds recorded (default %(default)s)")
    p.add_argument("--skip-s", type=float, default=10.0, help="vehicle seconds skipped first (default %(default)s)")
    p.add_argument("--timeout-s", type=float, default=600.0, help="bound in wall seconds (default %(default)s)")
    p.add_argument("--json", help="write the samples (t_s, position N/E/D m) here")
    args = p.parse_args(argv)
    link = mavutil.mavlink_connection(args.connect, source_system=255)
    if link.wait_heartbeat(timeout=60) is None:
        print("no heartbeat within 60 s", file=sys.stderr)
        return 2
    for _ in range(3):          # LOCAL_POSITION_NED at 100 Hz (ArduCopter streams nothing unasked)
        link.mav.command_long_send(link.target_system, link.target_component,
                                   mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 32, 10000, 0, 0, 0, 0, 0)
        time.sleep(0.2)
    seen: list[tuple[int, float, float, float]] = []
    deadline = time.monotonic() + args.timeout_s
    while time.monotonic() < deadline:
        m = link.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=1.0)
        if m is None:
            continue
        seen.append((int(m.time_boot_ms), m.x, m.y, m.z))
        if seen[-1][0] - seen[0][0] >= (args.hold_s + args.skip_s) * 1e3:
            break
    a = np.array(seen, dtype=float)
    if len(a) < 10:
        print(f"only {len(a)} LOCAL_POSITION_NED within {args.timeout_s:g} s", file=sys.stderr)
        return 2
    a = a[a[:, 0] >= a[0, 0] + args.skip_s * 1e3]
    t, pos = (a[:, 0] - a[0, 0]) * 1e-3, a[:, 1:]
    print(f"{len(t)} samples over {t[-1]:.1f} s of vehicle time at rest (first at {int(a[0, 0])} ms)")
    cm = lambda v: " / ".join(f"{x * 100:.2f}" for x in v)  # noqa: E731
    for w in WINDOWS_S:
        det, raw = window_sds(t, pos, w)
        if len(det):
            print(f"{w:4.0f} s x {len(det):2d}: detrended median {cm(np.median(det, axis=0))}, "
                  f"max {cm(det.max(axis=0))}; raw median {cm(np.median(raw, axis=0))} cm (N / E / D)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"t_s": t.tolist(), "pos_ned_m": pos.tolist()}, fh)
    return 0


if __name__ == "__main__":
    sys.exit(main())
