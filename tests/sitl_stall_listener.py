"""Stop a real SITL's process group for a while once PX4's take-off iteration climbs past 3 m (run inside the
SITL's network namespace by tests/test_real_sitl.py): ``python sitl_stall_listener.py PGID STALL_S DEADLINE_S``.
Prints what it did; a stall that never came prints nothing."""
import os
import signal
import sys
import time

from pymavlink import mavutil

pgid, stall_s, deadline = int(sys.argv[1]), float(sys.argv[2]), time.monotonic() + float(sys.argv[3])
link = mavutil.mavlink_connection("udpin:127.0.0.1:14550")     # PX4's GCS link: nobody else listens there
while time.monotonic() < deadline:
    m = link.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=1.0)
    if m is not None and m.z < -3.0 and m.vz < -1.0:              # above 3 m and climbing: the take-off iteration
        os.killpg(pgid, signal.SIGSTOP)
        try:
            time.sleep(stall_s)
        finally:
            os.killpg(pgid, signal.SIGCONT)
        print(f"stalled the SITL for {stall_s:g} s at its stamp {m.time_boot_ms} ms, height {-m.z:.2f} m", flush=True)
        break
