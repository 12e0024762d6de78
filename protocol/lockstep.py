"""Lockstep waiting, shared by the plant and the ground station: block on the socket.

In lockstep the two processes hand the turn back and forth every step (a setpoint out, the
stepped state back). Each side blocks in ``select`` until the other's datagram arrives, so a
waiting side leaves its core to the side that works, and to whatever else runs on the machine.

An earlier version busy-polled for 1 ms before blocking. On a quiet machine that saved the
wake-up, but on a busy one two spinning processes took the cores their peer needed. Measured on
the 2-core development machine with other CPU-bound work running, the 3-iteration take-off ran
at 9.4-9.9x real time with the spin and 32-34x blocking. ``scripts/bench_plant.py`` prints the
end-to-end ``ilc-gcs fly`` speed, quiet and with a CPU hog, beside the bare pymavlink ping-pong
floor measured the same way (both ends blocking).
"""
from __future__ import annotations

import select
from typing import Sequence


def wait_readable(fds: Sequence[int], timeout_s: float) -> list[int]:
    """The readable fds, blocking at most ``timeout_s`` (0: just look)."""
    ready, _, _ = select.select(fds, [], [], max(0.0, timeout_s))
    return ready
