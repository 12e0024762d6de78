"""Start-up warm-up: compile (or load from numba's cache) every kernel the plant steps with.

A cold numba cache costs tens of seconds of compilation at the first call. Done inside the first
reset or step, that would freeze the autopilot mid-conversation: no heartbeat, no ACK, and a
ground station that rightly declares the link lost. So the server flies a scratch vehicle with
the same configuration through every stepping path before it opens a link or sends its first
heartbeat: armed hover (the attitude loop, mixer and rigid body), the setpoint mode (with the
plant's own attitude learning when configured), motors off in the air (free fall), and a reset.
"""
from __future__ import annotations

import time
from typing import Callable

from sitl_plant.config import PlantConfig
from sitl_plant.params_table import ParamTable
from sitl_plant.personality import Personality
from sitl_plant.vehicle import Vehicle

WARMUP_DOWN_M = -1.0      # hover 1 m up, clear of the ground contact logic


def warm_up(cfg: PlantConfig, pers: Personality, make_params: Callable[[], ParamTable]) -> float:
    """Fly a throw-away vehicle through every stepping path; returns the wall seconds it took.

    ``make_params`` builds a fresh parameter table, so the real vehicle's parameters, random
    streams and clock are untouched."""
    start = time.perf_counter()
    params = make_params()
    scratch = Vehicle(cfg, pers, params)
    ticks = scratch.control_ticks
    for _ in range(2):                       # the second reset commits the attitude learning's iteration
        scratch.iteration_reset((0.0, 0.0, WARMUP_DOWN_M), 0.0, hover=True)
        scratch.step(ticks)                  # hold mode: altitude-hold thrust through the attitude loop
        scratch.modes.mode = pers.mode_by_name(pers.setpoint_mode)
        scratch.step(ticks)                  # setpoint mode: the learned feed-forward path
    scratch.modes.armed = False              # motors still commanded on: the free-fall path
    scratch.step(ticks)                      # motors off in the air: free fall
    scratch.reported()                       # telemetry with measurement noise when configured
    return time.perf_counter() - start
