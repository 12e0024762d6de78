#!/usr/bin/env python3
"""What wanders on PX4 SIH: its estimate, its GPS, or the vehicle? (docs/real_autopilots.md)

Run beside a PX4 SIH SITL (scripts/real_sitl.py px4 -- python scripts/px4_estimate_drift.py):
arms, climbs to --alt-m on PX4's own position controller (SET_POSITION_TARGET_LOCAL_NED in
OFFBOARD), holds --hold-s of vehicle time and records, against the vehicle's clock,

- LOCAL_POSITION_NED: the EKF's estimate (what a ground station sees and learns on);
- HIL_STATE_QUATERNION: PX4's ground truth (SIH's state; PX4 streams it from the
  ``vehicle_*_groundtruth`` topics), converted to NED about the home position;
- GPS_RAW_INT: the simulated GPS (``sensor_gps_sim``), converted likewise.

It prints, per axis, the range and standard deviation of each, and of estimate minus truth and
GPS minus truth, and the estimate error's spectrum split at 0.1 Hz (what a per-iteration offset
would remove). Lands at the end. Sim-only: real vehicles have no ground truth.
"""
from __future__ import annotations

import argparse
import json
import math
import struct
import time
from pathlib import Path

import numpy as np
from pymavlink import mavutil

EARTH_RADIUS_M = 6_371_000.0          # PX4's CONSTANTS_RADIUS_OF_EARTH
POS_MASK = 0b0000_1101_1111_1000      # x, y, z and yaw used (POSITION_TARGET_TYPEMASK)
RATE_HZ = 50.0
PARAMS = ("EKF2_HGT_REF", "EKF2_GPS_CTRL", "EKF2_BARO_CTRL", "EKF2_GPS_P_NOISE", "EKF2_GPS_V_NOISE", "EKF2_BARO_NOISE",
          "MPC_XY_P", "MPC_Z_P", "SENS_EN_GPSSIM", "SENS_EN_BAROSIM")


def ned_from(lat_e7: int, lon_e7: int, alt_mm: int, home: tuple[float, float, float]) -> tuple[float, float, float]:
    """Small-distance NED (m) of a lat/lon/alt about home (lat rad, lon rad, alt m): enough for metres."""
    lat, lon = math.radians(lat_e7 * 1e-7), math.radians(lon_e7 * 1e-7)
    return ((lat - home[0]) * EARTH_RADIUS_M, (lon - home[1]) * EARTH_RADIUS_M * math.cos(home[0]),
            -(alt_mm * 1e-3 - home[2]))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--connect", default="udpin:127.0.0.1:14540")
    p.add_argument("--alt-m", type=float, default=2.0)
    p.add_argument("--hold-s", type=float, default=60.0, help="vehicle time held and recorded (default 60 s)")
    p.add_argument("--json", type=Path, help="write the series here")
    p.add_argument("--param", action="append", default=[], metavar="NAME=INT",
                   help="set an integer vehicle parameter before the flight (e.g. EKF2_HGT_REF=0: baro height)")
    p.add_argument("--timeout-s", type=float, default=600.0)
    p.add_argument("--mission", help="then fly this built-in mission --repeats times on PX4's own position controller "
                   "(SET_POSITION_TARGET_LOCAL_NED with the reference's position, velocity and acceleration)")
    p.add_argument("--repeats", type=int, default=5)
    a = p.parse_args()
    deadline = time.monotonic() + a.timeout_s
    m = mavutil.mavlink_connection(a.connect, source_system=255)
    if m.wait_heartbeat(timeout=60) is None:
        raise SystemExit("no heartbeat in 60 s")
    for msg_id, hz in ((mavutil.mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, RATE_HZ),
                       (mavutil.mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, RATE_HZ),
                       (mavutil.mavlink.MAVLINK_MSG_ID_GPS_RAW_INT, 10.0),
                       (mavutil.mavlink.MAVLINK_MSG_ID_SCALED_PRESSURE, 10.0)):
        m.mav.command_long_send(m.target_system, m.target_component, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                                0, msg_id, 1e6 / hz, 0, 0, 0, 0, 0)
    series: dict[str, list[tuple[float, float, float, float]]] = {"est": [], "truth": [], "gps": [], "baro": []}
    params: dict[str, float] = {}
    home: tuple[float, float, float] | None = None
    last_est: list[float] | None = None
    last_t_s = 0.0

    def pump(seconds_vehicle: float, target: tuple[float, float, float] | None, record: bool) -> None:
        nonlocal home, last_est, last_t_s
        t_end: float | None = None
        next_send = 0.0
        while time.monotonic() < deadline:
            now = time.monotonic()
            if target is not None and now >= next_send:
                m.mav.set_position_target_local_ned_send(0, m.target_system, m.target_component,
                                                         mavutil.mavlink.MAV_FRAME_LOCAL_NED, POS_MASK,
                                                         *target, 0, 0, 0, 0, 0, 0, 0.0, 0.0)
                next_send = now + 0.05
            msg = m.recv_match(blocking=True, timeout=0.02)
            if msg is None:
                continue
            kind = msg.get_type()
            t_s: float | None = None
            if kind == "LOCAL_POSITION_NED":
                t_s = last_t_s = msg.time_boot_ms * 1e-3
                last_est = [msg.x, msg.y, msg.z]
                if record:
                    series["est"].append((t_s, msg.x, msg.y, msg.z))
            elif kind == "HIL_STATE_QUATERNION" and last_est is not None:
                t_s = last_t_s            # its time_usec is 0 in this build: the newest estimate's stamp
                if home is None:   # truth's origin: the estimate's origin, at the moment of the first sample
                    lat, lon = math.radians(msg.lat * 1e-7), math.radians(msg.lon * 1e-7)
                    home = (lat - last_est[0] / EARTH_RADIUS_M,
                            lon - last_est[1] / (EARTH_RADIUS_M * math.cos(lat)), msg.alt * 1e-3 + last_est[2])
                if record:
                    series["truth"].append((t_s, *ned_from(msg.lat, msg.lon, msg.alt, home)))
            elif kind == "PARAM_VALUE":
                params[msg.param_id] = msg.param_value
            elif kind == "SCALED_PRESSURE" and record:   # the baro's altitude (ISA, as sensor_baro_sim makes it)
                alt_m = 288.0 / 0.0065 * (1.0 - (msg.press_abs * 100.0 / 101325.0) ** (1.0 / 5.256))
                series["baro"].append((last_t_s, 0.0, 0.0, -alt_m))
            elif kind == "GPS_RAW_INT" and home is not None and record:
                t_s = msg.time_usec * 1e-6
                series["gps"].append((t_s, *ned_from(msg.lat, msg.lon, msg.alt, home)))
            if t_s is not None and kind == "LOCAL_POSITION_NED":
                if t_end is None:
                    t_end = t_s + seconds_vehicle
                if t_s >= t_end:
                    return
        raise SystemExit("timed out")

    for name in PARAMS:
        m.mav.param_request_read_send(m.target_system, m.target_component, name.encode(), -1)
    pump(5.0, None, False)
    for item in a.param:
        name, value = item.split("=")
        m.mav.param_set_send(m.target_system, m.target_component, name.encode(),
                             struct.unpack("<f", struct.pack("<i", int(value)))[0],   # PX4 sends ints bytewise
                             mavutil.mavlink.MAV_PARAM_TYPE_INT32)
    pump(20.0, None, False)                                           # the EKF converges, "Ready for takeoff"
    print("parameters: " + ", ".join(f"{k} {v:g}" for k, v in sorted(params.items())))
    assert last_est is not None
    ground = (last_est[0], last_est[1], last_est[2] - a.alt_m)
    pump(1.5, ground, False)                                          # setpoints before OFFBOARD
    m.mav.command_long_send(m.target_system, m.target_component, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 0,
                            129, 6, 0, 0, 0, 0, 0)
    pump(0.5, ground, False)
    m.mav.command_long_send(m.target_system, m.target_component, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                            0, 1, 0, 0, 0, 0, 0, 0)
    pump(15.0, ground, False)                                         # climb and settle in
    pump(a.hold_s, ground, True)
    report(series, ground, a.json)
    if a.mission:
        fly_mission(m, a.mission, a.repeats, ground, deadline)
    m.mav.command_long_send(m.target_system, m.target_component, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 0,
                            129, 4, 6, 0, 0, 0, 0)                    # AUTO.LAND
    return 0


def fly_mission(m: mavutil.mavfile, name: str, repeats: int, start_ned: tuple[float, float, float],
                deadline: float) -> None:
    """The mission (its start at start_ned) on PX4's own position controller, with the reference's
    velocity and acceleration as feed-forward, on the vehicle's clock; max |estimate - reference| per run."""
    from ilc_gcs.missions import get_mission
    traj = get_mission(name)
    t = np.arange(0.0, traj.duration_s + 1e-9, 0.01)
    ref = traj.sample(t)

    def ned(v: np.ndarray) -> np.ndarray:             # thesis frame (Z up, from the start) -> NED
        return np.column_stack([v[:, 0], v[:, 1], -v[:, 2]])
    pos = ned(ref.pos_m - ref.pos_m[0]) + np.asarray(start_ned)
    vel, acc = ned(ref.vel_m_s), ned(ref.acc_m_s2)
    full = 0b0000_1100_0000_0000                       # position, velocity, acceleration used; yaw used, rate not
    for r in range(repeats):
        for phase in ("back", "mission"):
            t0: float | None = None
            errs: list[np.ndarray] = []
            span = 12.0 if phase == "back" else traj.duration_s
            while time.monotonic() < deadline:
                msg = m.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.05)
                if msg is None:
                    continue
                now = msg.time_boot_ms * 1e-3
                t0 = now if t0 is None else t0
                k = min(int(round((now - t0) / 0.01)), len(t) - 1)
                if phase == "back":
                    m.mav.set_position_target_local_ned_send(0, m.target_system, m.target_component,
                                                             mavutil.mavlink.MAV_FRAME_LOCAL_NED, POS_MASK,
                                                             *pos[0], 0, 0, 0, 0, 0, 0, 0.0, 0.0)
                else:
                    j = min(k + 1, len(t) - 1)          # the next sample: what the vehicle should be at next
                    m.mav.set_position_target_local_ned_send(0, m.target_system, m.target_component,
                                                             mavutil.mavlink.MAV_FRAME_LOCAL_NED, full,
                                                             *pos[j], *vel[j], *acc[j], 0.0, 0.0)
                    errs.append(np.array([msg.x, msg.y, msg.z]) - pos[k])
                if now - t0 >= span:
                    break
            if phase == "mission":
                e = np.abs(np.array(errs)).max(axis=0)
                print(f"{name} on PX4's position controller, run {r + 1}: max |estimate - reference| "
                      f"{e[0] * 1e3:.0f}/{e[1] * 1e3:.0f}/{e[2] * 1e3:.0f} mm (N/E/D), max {e.max() * 1e3:.0f} mm",
                      flush=True)


def report(series: dict[str, list[tuple[float, float, float, float]]], target: tuple[float, float, float],
           out: Path | None) -> None:
    est, truth, gps = (np.array(series[k]) for k in ("est", "truth", "gps"))
    truth_at_est = np.column_stack([np.interp(est[:, 0], truth[:, 0], truth[:, i]) for i in (1, 2, 3)])
    truth_at_gps = np.column_stack([np.interp(gps[:, 0], truth[:, 0], truth[:, i]) for i in (1, 2, 3)])
    err = est[:, 1:] - truth_at_est
    dt = float(np.median(np.diff(est[:, 0])))
    print(f"held {est[-1, 0] - est[0, 0]:.1f} s of vehicle time at {np.round(target, 2).tolist()} (NED); "
          f"{len(est)} estimates, {len(truth)} truths, {len(gps)} GPS; per axis N, E, D in cm:")

    def row(name: str, v: np.ndarray) -> None:
        print(f"  {name:34s} sd " + "/".join(f"{s * 100:5.1f}" for s in v.std(axis=0))
              + "   range " + "/".join(f"{r * 100:5.1f}" for r in np.ptp(v, axis=0)))
    row("estimate - target", est[:, 1:] - np.asarray(target))
    row("truth - target", truth[:, 1:] - np.asarray(target))
    row("GPS - truth", gps[:, 1:] - truth_at_gps)
    row("estimate - truth", err)
    baro = np.array(series["baro"])
    if len(baro):
        b = baro[:, 3] - np.interp(baro[:, 0], truth[:, 0], truth[:, 3])
        print(f"  {'baro altitude - truth (D)':34s} sd {b.std() * 100:5.1f}   range {np.ptp(b) * 100:5.1f}")
    # the estimate error's slow part (below 0.1 Hz: one iteration's offset) and the rest
    n = len(err)
    spec = np.fft.rfft(err - err.mean(axis=0), axis=0)
    f = np.fft.rfftfreq(n, dt)
    slow = np.fft.irfft(np.where((f < 0.1)[:, None], spec, 0), n=n, axis=0)
    row("estimate - truth, below 0.1 Hz", slow)
    row("estimate - truth, above 0.1 Hz", err - err.mean(axis=0) - slow)
    if out is not None:
        out.write_text(json.dumps({k: v for k, v in series.items()}))


if __name__ == "__main__":
    raise SystemExit(main())
