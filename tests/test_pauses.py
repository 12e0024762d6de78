"""protocol/pauses.py: after start-up the collector's scans no longer walk what start-up made (a 25-70 ms pause
at ArduCopter's speedup 5 sent a setpoint 400 ms late, session 9). Run in a child process: freezing is for good."""
from __future__ import annotations

import json
import subprocess
import sys

CHILD = """
import gc, json
import pymavlink.dialects.v20.ardupilotmega, ilc_gcs.fly.command, sitl_plant.server
from protocol.pauses import freeze_start_up_objects
before = len(gc.get_objects())
frozen = freeze_start_up_objects()
made = [[i] for i in range(1000)]           # what a flight makes is still collected
cycle = []; cycle.append(cycle); del cycle  # a cycle made after the freeze
print(json.dumps({"before": before, "frozen": frozen, "scanned": len(gc.get_objects()),
                  "collected": gc.collect(), "enabled": gc.isenabled()}))
"""


def test_start_up_objects_leave_the_scans_and_new_garbage_is_still_collected() -> None:
    out = subprocess.run([sys.executable, "-c", CHILD], capture_output=True, text=True, timeout=120, check=True)
    r = json.loads(out.stdout.strip().splitlines()[-1])
    assert r["before"] > 20_000 and r["frozen"] >= 0.9 * r["before"], r
    assert r["scanned"] < 2_000, r          # the 1,000 lists and little else
    assert r["collected"] >= 1 and r["enabled"], r
