"""Resolving ``--mission`` (a built-in name or a file) and placing it above the ground.

The thesis model has no ground; the plant and real vehicles do. ``origin_up_m`` shifts a mission
up; "auto" puts its lowest point AUTO_CLEARANCE_M above the ground (take-off then starts at 2 m,
X-Y translations fly at 2 m), so ground contact never enters the learning problem.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..missions import MISSION_NAMES, Trajectory, TrajectorySample, get_mission, load_trajectory, sample_on_grid
from ..missions.base import FloatArray
from ..missions.time_scaled import FeasibilityDecision, FeasibilityRule, TimeScaledTrajectory, feasible_time_scale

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


def feasibility_rule(cfg: Any) -> FeasibilityRule:
    """[mission] feasibility_margin_m_s2 and max_time_scale over FeasibilityRule's defaults (ValueError if bad)."""
    d = FeasibilityRule()
    return FeasibilityRule(cfg.get("mission", "feasibility_margin_m_s2", d.margin_m_s2),
                           cfg.get("mission", "max_time_scale", d.max_factor), d.step,
                           cfg.get("mission", "feasibility_spare_share", d.spare_share))


def fixed_time_scale(cfg: Any) -> float | None:
    """[mission] time_scale: a number >= 1, or None for "auto" (the default)."""
    value = cfg.get("mission", "time_scale", None)
    if value is not None and not (math.isfinite(value) and value >= 1.0):
        raise ValueError(f"[mission] time_scale must be >= 1 (slower, never faster) or \"auto\", got {value!r}")
    return None if value is None else float(value)


def fit_to_vehicle(traj: ShiftedTrajectory, cfg: Any, available_m_s2: float,
                   dt_s: float) -> tuple[ShiftedTrajectory, FeasibilityDecision | None]:
    """The placed mission, stretched in time where the vehicle's maximum specific thrust (g / its hover thrust,
    what the ground station reads) cannot fly it as given ("auto"), or by the configured factor; the decision
    (None for a configured factor). Factor 1 returns ``traj`` itself."""
    fixed = fixed_time_scale(cfg)
    decision = None
    if fixed is None:
        decision = feasible_time_scale(traj.base, dt_s, available_m_s2, feasibility_rule(cfg))
        factor = decision.factor
    else:
        factor = fixed
    if factor == 1.0:
        return traj, decision
    return ShiftedTrajectory(TimeScaledTrajectory(traj.base, factor), traj.offset_up_m), decision


def time_scale_of(traj: ShiftedTrajectory) -> float:
    """The factor a placed mission is flown at (1 unless fit_to_vehicle stretched it)."""
    return traj.base.factor if isinstance(traj.base, TimeScaledTrajectory) else 1.0
