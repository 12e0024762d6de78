"""sitl-plant: a simulated quadrotor autopilot over MAVLink 2 (python -m sitl_plant --help)."""
from __future__ import annotations

import argparse
import sys

from protocol.memory_key import add_memory_key_argument
from protocol.pauses import freeze_start_up_objects
from protocol.signing import SigningOptions
from protocol.zenoh_config import add_zenoh_arguments, options_from_args
from sitl_plant.config import AUTOPILOTS, CLOCKS, DEFAULT_OUTS, DISTURBANCES, PlantConfig
from sitl_plant.personality import CALIBRATIONS, Calibration
from sitl_plant.zenoh_link import PlantZenohOptions

DEFAULT_NOISE_POS_M, DEFAULT_NOISE_ATT_RAD = 0.005, 0.001


def _param(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"--param wants NAME=VALUE, got {text!r}")
    try:
        return name.strip(), float(value)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"--param {name}: {value!r} is not a number") from exc


def _home(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"--home wants LAT,LON,ALT, got {text!r}")
    try:
        lat, lon, alt = (float(p) for p in parts)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"--home: {text!r} is not three numbers") from exc
    return lat, lon, alt


def build_parser() -> argparse.ArgumentParser:
    """The sitl-plant command line."""
    p = argparse.ArgumentParser(prog="sitl-plant", description=__doc__,
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--out", action="append", metavar="CONN",
                   help="mavutil connection string, repeatable (e.g. udpin:127.0.0.1:14560, udpout:HOST:PORT, "
                        f"tcpin:0.0.0.0:5760); default: {' and '.join(DEFAULT_OUTS)}")
    p.add_argument("--sysid", type=int, default=1, help="MAVLink system id (component id is 1, autopilot)")
    p.add_argument("--autopilot", choices=AUTOPILOTS, default="px4", help="personality on the wire")
    p.add_argument("--clock", choices=CLOCKS, default="realtime",
                   help="realtime: paced to wall time; lockstep: one control period per received setpoint")
    p.add_argument("--speed", type=float, default=1.0, help="realtime only: run N times faster than wall time")
    p.add_argument("--rate-hz", type=float, default=100.0, help="control rate (lockstep step size = 1/rate)")
    p.add_argument("--physics-hz", type=float, default=1000.0, help="physics and attitude-loop rate")
    p.add_argument("--home", type=_home, default=(47.397742, 8.545594, 488.0), metavar="LAT,LON,ALT",
                   help="home for GLOBAL_POSITION_INT / HOME_POSITION (deg, deg, m AMSL)")
    p.add_argument("--tlog", metavar="PATH", help="write a .tlog of all traffic (both directions)")
    p.add_argument("--disturbance", choices=DISTURBANCES, default="none", help="eq. 5.2 (repetitive) or random")
    p.add_argument("--disturbance-level", type=float, default=1.0, help="disturbance scale")
    p.add_argument("--noise", action="store_true",
                   help=f"measurement noise ({DEFAULT_NOISE_POS_M} m, {DEFAULT_NOISE_ATT_RAD} rad std) on telemetry")
    p.add_argument("--noise-pos-m", type=float, help="position noise std (m), implies --noise")
    p.add_argument("--noise-att-rad", type=float, help="attitude noise std (rad), implies --noise")
    p.add_argument("--noise-vel-m-s", type=float, help="velocity noise std (m/s; 0 with --noise), implies --noise")
    p.add_argument("--seed", type=int, default=0, help="seed for random disturbance and noise")
    p.add_argument("--learn-attitude", action="store_true",
                   help="plant-side online ILC on u2..u4 (eq. 4.78 stored input), one iteration per reset command")
    p.add_argument("--learn-duration-s", type=float, default=30.0,
                   help="length of the plant's attitude-memory grid (mission time, s)")
    p.add_argument("--param", type=_param, action="append", default=[], metavar="NAME=VALUE",
                   help="initial parameter value, repeatable (e.g. GUID_OPTIONS=8, PLT_FS_HOLD_S=1)")
    c = p.add_argument_group("calibration against the real autopilot of --autopilot (docs/real_autopilots.md)")
    c.add_argument("--calibrated", action="store_true",
                   help="add the attitude delay and bandwidth, velocity bias, position noise and wander measured on "
                        "that autopilot's SITL (sitl_plant/personality.py CALIBRATIONS); the options below override")
    c.add_argument("--attitude-delay-ms", type=float, help="extra roll/pitch command delay (ms)")
    c.add_argument("--attitude-bandwidth-rad-s", type=float,
                   help="first-order lag on the roll/pitch command (rad/s; 0: none)")
    c.add_argument("--velocity-bias", type=_vec3, metavar="VN,VE,VD", help="bias added to the reported velocity (m/s)")
    c.add_argument("--position-wander-m", type=_vec3, metavar="N,E,D",
                   help="sd of the reported position's slow wander per axis (m; 0,0,0: none; sitl_plant/wander.py)")
    p.add_argument("--epoch-unix-s", type=float, help="SYSTEM_TIME epoch (default: wall clock; lockstep: fixed)")
    p.add_argument("--max-wall-s", type=float, help="exit after this many wall seconds (for scripts)")
    sg = p.add_argument_group("MAVLink 2 signing (docs/links.md)")
    sg.add_argument("--signing-key", metavar="FILE",
                    help="sign everything sent and check what is received: 32 raw bytes, 64 hex characters or a "
                         "passphrase (MAVProxy's 'signing setup'); refused if others can read it (chmod 600)")
    sg.add_argument("--require-signing", action="store_true",
                    help="with --signing-key: act on no unsigned frame (default: accept them, logged once)")
    sg.add_argument("--signing-state", metavar="FILE",
                    help="where signing timestamps survive a restart (default: KEY_FILE.state)")
    add_zenoh_arguments(p, "Zenoh telemetry (off unless an endpoint or config is given)", listen_default="none")
    z = p.add_argument_group("Zenoh vehicle")
    add_memory_key_argument(z)
    z.add_argument("--vehicle-id", help="vehicle name in the telemetry key (default: sys<sysid>)")
    z.add_argument("--telemetry-hz", type=float, default=20.0, help="state telemetry rate on Zenoh")
    z.add_argument("--learn-mission", default="mission",
                   help="with --learn-attitude: mission name of the attitude-memory keys "
                        "(mavilc/<vehicle>/ilc/<mission>/attitude/iter/<k>); use the ground station's mission name")
    return p


def _vec3(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"need three comma-separated numbers, got {text!r}")
    try:
        return (float(parts[0]), float(parts[1]), float(parts[2]))
    except ValueError:
        raise argparse.ArgumentTypeError(f"need three comma-separated numbers, got {text!r}") from None


def config_from_args(args: argparse.Namespace) -> PlantConfig:
    """Parsed arguments -> PlantConfig (raises ValueError on inconsistent options)."""
    cal = CALIBRATIONS[args.autopilot] if args.calibrated else Calibration()
    noisy = args.noise or any(v is not None for v in (args.noise_pos_m, args.noise_att_rad, args.noise_vel_m_s))
    if args.calibrated and args.noise_pos_m is None and cal.position_noise_m > 0:
        args.noise_pos_m, noisy = cal.position_noise_m, True
    if args.calibrated and args.noise_att_rad is None and cal.attitude_noise_rad > 0:
        args.noise_att_rad = cal.attitude_noise_rad
    pos = args.noise_pos_m if args.noise_pos_m is not None else (DEFAULT_NOISE_POS_M if noisy else 0.0)
    att = args.noise_att_rad if args.noise_att_rad is not None else (DEFAULT_NOISE_ATT_RAD if noisy else 0.0)
    return PlantConfig(
        outs=tuple(args.out) if args.out else DEFAULT_OUTS, sysid=args.sysid, autopilot=args.autopilot,
        clock=args.clock, speed=args.speed, control_rate_hz=args.rate_hz, physics_rate_hz=args.physics_hz,
        home_lat_deg=args.home[0], home_lon_deg=args.home[1], home_alt_m=args.home[2], tlog_path=args.tlog,
        disturbance=args.disturbance, disturbance_level=args.disturbance_level, noise_pos_m=pos, noise_att_rad=att,
        noise_vel_m_s=args.noise_vel_m_s if args.noise_vel_m_s is not None else 0.0,
        seed=args.seed, learn_attitude=args.learn_attitude, learn_duration_s=args.learn_duration_s,
        param_overrides=tuple(args.param),
        epoch_unix_s=args.epoch_unix_s, max_wall_s=args.max_wall_s,
        signing=SigningOptions(args.signing_key, args.require_signing, args.signing_state),
        zenoh=PlantZenohOptions.from_session(options_from_args(args), args.vehicle_id, args.telemetry_hz,
                                             args.learn_mission, args.memory_key),
        attitude_delay_s=cal.attitude_delay_s if args.attitude_delay_ms is None else args.attitude_delay_ms * 1e-3,
        attitude_bandwidth_rad_s=cal.attitude_bandwidth_rad_s if args.attitude_bandwidth_rad_s is None
        else args.attitude_bandwidth_rad_s,
        velocity_bias_ned_m_s=cal.velocity_bias_ned_m_s if args.velocity_bias is None else args.velocity_bias,
        height_scale=cal.height_scale,
        position_wander_m=cal.position_wander_m if args.position_wander_m is None else args.position_wander_m,
        position_wander_tau_s=cal.position_wander_tau_s)


def main(argv: list[str] | None = None) -> int:
    """Console entry point: parse, build the server, serve until SIGINT/SIGTERM."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        cfg = config_from_args(args)
    except ValueError as exc:
        parser.error(str(exc))
    from sitl_plant.params_table import ParamError
    from sitl_plant.server import PlantServer
    print("sitl-plant: loading the numba kernels (compiled on the first run on a machine: up to a minute)",
          file=sys.stderr, flush=True)
    try:
        server = PlantServer(cfg)
    except (ParamError, ValueError) as exc:
        print(f"sitl-plant: {exc}", file=sys.stderr)
        return 2
    print(f"sitl-plant: numba kernels ready in {server.warmup_s:.1f} s (compiled, or loaded from the cache)",
          file=sys.stderr, flush=True)
    print(f"sitl-plant: {cfg.autopilot} sysid {cfg.sysid}, {cfg.clock}"
          f"{'' if cfg.clock == 'lockstep' else f' x{cfg.speed:g}'}, links: {', '.join(cfg.outs)}", flush=True)
    freeze_start_up_objects()       # no 25-70 ms collector pause in real time (protocol/pauses.py)
    server.run()
    return 0


if __name__ == "__main__":
    sys.exit(main())
