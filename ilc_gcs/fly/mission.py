"""Resolving ``--mission`` (a built-in name or a file) and placing it above the ground.

The thesis model has no ground; the plant and real vehicles do. ``origin_up_m`` shifts a mission
up; "auto" puts its lowest point AUTO_CLEARANCE_M above the ground (take-off then starts at 2 m,
X-Y translations fly at 2 m), so ground contact never enters the learning problem.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..missions import MISSION_NAMES, Trajectory, TrajectorySample, get_mission, load_trajectory, sample_on_grid
from ..missions.base import FloatArray

AUTO_CLEARANCE_M = 2.0


@dataclass(frozen=True)
class ShiftedTrajectory:
    """``base`` moved up by ``offset_up_m`` (thesis Z up)."""

    base: Trajectory
    offset_up_m: float

    @property
    def name(self) -> str:
        return self.base.name

    @property
    def duration_s(self) -> float:
        return self.base.duration_s

    @property
    def initial_pos_m(self) -> FloatArray:
        return self.base.initial_pos_m + np.array([0.0, 0.0, self.offset_up_m])

    def sample(self, t_s: FloatArray) -> TrajectorySample:
        s = self.base.sample(t_s)
        return TrajectorySample(s.t_s, s.pos_m + np.array([0.0, 0.0, self.offset_up_m]), s.vel_m_s, s.acc_m_s2,
                                s.yaw_rad)


def resolve_mission(text: str) -> Trajectory:
    """A built-in mission name, or a .toml / .csv trajectory file."""
    if text in MISSION_NAMES:
        return get_mission(text)
    p = Path(text)
    if p.suffix.lower() in (".toml", ".csv") or p.exists():
        return load_trajectory(p)
    return get_mission(text)     # raises UnknownMissionError naming the built-in missions


def place_mission(trajectory: Trajectory, origin_up_m: float | str, dt_s: float) -> ShiftedTrajectory:
    """Shift by origin_up_m, or by what "auto" needs for AUTO_CLEARANCE_M above the ground."""
    if origin_up_m == "auto":
        lowest = float(np.min(sample_on_grid(trajectory, dt_s).pos_m[:, 2]))
        return ShiftedTrajectory(trajectory, max(0.0, AUTO_CLEARANCE_M - lowest))
    return ShiftedTrajectory(trajectory, float(origin_up_m))
