#!/usr/bin/env python3
"""Identify a vehicle's attitude response (delay, bandwidth) in hover: arm, climb to --height-m,
fly --repeats roll doublets (ilc_gcs/vehicles/identify.py), print each fit and the median, land.

    python scripts/real_sitl.py ardupilot --speedup 5 -- python scripts/identify_attitude.py --vehicle ardupilot
    python scripts/real_sitl.py px4 -- python scripts/identify_attitude.py --vehicle px4 --connect udpin:127.0.0.1:14540

These figures are the per-profile defaults of ilc_gcs/vehicles/gains.py (docs/real_autopilots.md).
"""
from __future__ import annotations

import argparse
import json
import math
import statistics
import sys

import numpy as np

from ilc_gcs.link import LinkError, LinkOptions, VehicleLink
from ilc_gcs.vehicles import select_profile
from ilc_gcs.vehicles.hold import fly_back, hold_at
from ilc_gcs.vehicles.identify import identify_attitude


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--connect", default="udpin:0.0.0.0:14550")
    p.add_argument("--vehicle", default="auto", choices=("auto", "px4", "ardupilot"))
    p.add_argument("--height-m", type=float, default=2.0)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--amplitude-deg", type=float, default=5.0)
    p.add_argument("--json", help="write the fits here")
    args = p.parse_args()
    with VehicleLink(LinkOptions(connect=args.connect, heartbeat_timeout_s=30.0)) as link:
        try:
            link.connect()
            profile = select_profile(link, args.vehicle)
            profile.prepare(link, 100.0)
            stepper = profile.make_stepper(link, 100.0)
            start = stepper.current()
            profile.start(link, stepper, np.array([start.north_m, start.east_m, start.down_m]), 0.0)
            target = np.array([start.north_m, start.east_m, start.down_m - args.height_m])
            fits = []
            try:
                for i in range(args.repeats):
                    fly_back(stepper, profile.thrust, target, 0.0, profile.settle, profile.hold_gains)
                    r = identify_attitude(stepper, profile.thrust, target, 0.0, math.radians(args.amplitude_deg))
                    print(f"doublet {i + 1}: {r.describe()}", flush=True)
                    fits.append(r)
            finally:
                hold_at(stepper, profile.thrust, target, 0.0, 1.0)
                profile.stop(link, stepper, True)
        except LinkError as exc:
            print(f"identify_attitude: error: {exc}", file=sys.stderr)
            return 3
    delay = statistics.median(f.delay_s for f in fits)
    bw = statistics.median(f.bandwidth_rad_s for f in fits)
    print(f"median: delay {delay * 1e3:.0f} ms, bandwidth {bw:.1f} rad/s over {len(fits)} doublets")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"fits": [{"delay_s": r.delay_s, "bandwidth_rad_s": r.bandwidth_rad_s, "rms_deg": r.fit_rms_deg}
                                for r in fits], "delay_s": delay, "bandwidth_rad_s": bw}, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
