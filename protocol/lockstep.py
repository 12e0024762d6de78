"""Lockstep waiting, shared by the plant and the ground station.

In lockstep the two processes hand the turn back and forth about every 0.1 ms; blocking in
``select`` at every turn costs a scheduler wake-up each time, which on a quiet (idle, power-saving)
machine is most of the round trip. So each side first polls for up to ``spin_s`` (default 1 ms,
far below one control period) before it blocks, as simulators' lockstep loops do. Measured on the
2-core development machine: the lockstep demo went from 18-21x to 33-40x real time.
"""
from __future__ import annotations

import select
import time
from typing import Sequence

LOCKSTEP_SPIN_S = 1e-3


def wait_readable(fds: Sequence[int], timeout_s: float, spin_s: float = 0.0) -> list[int]:
    """The readable fds, waiting at most ``timeout_s``; busy-poll the first ``spin_s`` of it."""
    if spin_s > 0.0 and timeout_s > 0.0:
        end = time.perf_counter() + min(spin_s, timeout_s)
        while True:
            ready, _, _ = select.select(fds, [], [], 0.0)
            if ready:
                return ready
            now = time.perf_counter()
            if now >= end:
                break
        timeout_s = max(0.0, timeout_s - min(spin_s, timeout_s))
    ready, _, _ = select.select(fds, [], [], timeout_s)
    return ready
