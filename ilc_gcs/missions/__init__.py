"""Desired trajectories: the chapter-5 missions (eqs. 4.86, 5.3-5.7) and user files."""
from ilc_gcs.missions.base import Trajectory, TrajectorySample, sample_on_grid, time_grid
from ilc_gcs.missions.files import (
    TrajectoryFileError,
    load_csv_trajectory,
    load_mission_toml,
    load_trajectory,
    mission_from_toml_dict,
)
from ilc_gcs.missions.polynomial import PolynomialSegment, SegmentPath, unit_quintic
from ilc_gcs.missions.thesis import MISSION_NAMES, CircleMission, UnknownMissionError, get_mission

__all__ = [
    "MISSION_NAMES",
    "CircleMission",
    "PolynomialSegment",
    "SegmentPath",
    "Trajectory",
    "TrajectoryFileError",
    "TrajectorySample",
    "UnknownMissionError",
    "get_mission",
    "load_csv_trajectory",
    "load_mission_toml",
    "load_trajectory",
    "mission_from_toml_dict",
    "sample_on_grid",
    "time_grid",
    "unit_quintic",
]
