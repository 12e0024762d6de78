"""Collector pauses in the real-time loops, shared by the plant and the ground station: freeze start-up's objects.

CPython's cyclic garbage collector stops the process while it scans a generation. The oldest one holds what
start-up made (pymavlink's dialect, numpy, zenoh, the configuration: about 89,000 objects in ``ilc-gcs fly``),
and a scan of it took 25-70 ms of wall time on the 2-core development machine: at ArduCopter's speedup 5 that is
125-350 ms of the vehicle's time with no new setpoint. Measured (session 9, ArduCopter x5 take-off, quiet): one
such pause sent a setpoint 400 ms behind the vehicle's clock, and the iteration was flown again.

``gc.freeze()`` moves every object alive at that moment out of all later scans (reference counting still frees
them); a scan then sees only what the flight made: the same generation-2 collection took 1.2 ms (1,577 objects).
Objects frozen in a reference cycle are never collected, so this runs once, after start-up, not per iteration.
"""
from __future__ import annotations

import gc


def freeze_start_up_objects() -> int:
    """Collect once, then keep every object alive now out of the collector's later scans; how many are frozen."""
    gc.collect()
    gc.freeze()
    return gc.get_freeze_count()
