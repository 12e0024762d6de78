"""By-hand check that MAVSDK (the native `mavsdk` >= 4 package, not a project dependency) flies
the plant as it would PX4 SITL: start `sitl-plant --autopilot px4`, then run this script.

    pip install mavsdk            # into a scratch venv; not needed by mavilc itself
    sitl-plant --autopilot px4 &  # sends to udp 127.0.0.1:14540 (API) and 14550 (GCS)
    python scripts/check_mavsdk.py

It prints telemetry (flight mode, armed, position, attitude, health, battery), reads and writes
a parameter, arms, starts OFFBOARD attitude control, stops it (HOLD) and disarms.
"""
from __future__ import annotations

import argparse
import sys
import time


def main(argv: list[str] | None = None) -> int:
    """Connect, exercise telemetry/params/arming/offboard, print what MAVSDK sees."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--url", default="udpin://127.0.0.1:14540", help="MAVSDK connection URL")
    args = p.parse_args(argv)
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.info import Info
    from mavsdk.plugins.offboard import Attitude, Offboard
    from mavsdk.plugins.param import Param
    from mavsdk.plugins.telemetry import Telemetry

    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    print("add_any_connection:", sdk.add_any_connection(args.url))
    system = sdk.first_autopilot(10.0)
    if system is None:
        print("no autopilot within 10 s")
        return 1
    tel, act, par, info, ofb = Telemetry(system), Action(system), Param(system), Info(system), Offboard(system)
    time.sleep(1.0)
    print("version:", info.get_version())
    print("flight mode:", tel.flight_mode(), "armed:", tel.armed(), "landed:", tel.landed_state())
    print("health:", tel.health())
    print("battery:", tel.battery())
    print("position:", tel.position(), "home:", tel.home())
    print("MPC_THR_HOVER:", par.get_param_float("MPC_THR_HOVER"))
    print("set PLT_FS_HOLD_S=0.7:", par.set_param_float("PLT_FS_HOLD_S", 0.7), par.get_param_float("PLT_FS_HOLD_S"))
    hover = par.get_param_float("MPC_THR_HOVER")
    ofb.set_attitude(Attitude(0.0, 0.0, 0.0, float(hover)))   # MAVSDK then streams it at 20 Hz
    time.sleep(1.5)
    print("arm:", act.arm())
    print("offboard start:", ofb.start())
    ofb.set_attitude(Attitude(5.0, 0.0, 0.0, float(hover) + 0.02))
    time.sleep(3.0)
    print("flight mode:", tel.flight_mode(), "armed:", tel.armed(), "in air:", tel.in_air())
    print("attitude:", tel.attitude_euler())
    print("velocity:", tel.velocity_ned())
    print("offboard stop:", ofb.stop())
    time.sleep(1.0)
    print("flight mode:", tel.flight_mode())
    print("land:", act.land())
    return 0


if __name__ == "__main__":
    sys.exit(main())
