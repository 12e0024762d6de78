"""User trajectories from files: a CSV time series or TOML polynomial segments (eq. 4.86).

CSV: a header row, then one row per sample. Required columns ``t_s, x_m, y_m, z_m``
(thesis frame, Z up, time from 0 and strictly increasing); optional
``vx_m_s, vy_m_s, vz_m_s`` (all three), ``ax_m_s2, ay_m_s2, az_m_s2`` (all three,
only together with the velocities) and ``yaw_rad``. Between samples the path is a
scipy piecewise polynomial: a cubic spline through the positions when no
derivatives are given, else the Hermite polynomial matching the given
derivatives (``BPoly.from_derivatives``). Missing derivatives come from that
polynomial. Yaw is interpolated linearly.

TOML: see ``load_mission_toml``.
"""
from __future__ import annotations

import csv
import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.interpolate import BPoly, CubicSpline, PPoly

from ilc_gcs.missions.base import FloatArray, Trajectory, TrajectorySample, as_times
from ilc_gcs.missions.polynomial import PolynomialSegment, SegmentPath
from ilc_gcs.missions.thesis import UnknownMissionError, get_mission


class TrajectoryFileError(ValueError):
    """A trajectory or mission file that cannot be used; the message names file, line and problem."""


POS_COLUMNS = ("x_m", "y_m", "z_m")
VEL_COLUMNS = ("vx_m_s", "vy_m_s", "vz_m_s")
ACC_COLUMNS = ("ax_m_s2", "ay_m_s2", "az_m_s2")
CSV_COLUMNS = ("t_s", *POS_COLUMNS, *VEL_COLUMNS, *ACC_COLUMNS, "yaw_rad")


@dataclass(frozen=True, eq=False)
class SampledTrajectory:
    """A trajectory through samples, interpolated by a piecewise polynomial per axis."""

    name: str
    t_knots_s: FloatArray
    pos_poly: tuple[PPoly | BPoly, PPoly | BPoly, PPoly | BPoly]
    yaw_knots_rad: FloatArray

    @property
    def duration_s(self) -> float:
        return float(self.t_knots_s[-1])

    @property
    def initial_pos_m(self) -> FloatArray:
        return np.array([float(p(0.0)) for p in self.pos_poly])

    def sample(self, t_s: FloatArray) -> TrajectorySample:
        t = as_times(t_s)
        tc = np.clip(t, 0.0, self.duration_s)
        inside = ((t >= 0.0) & (t <= self.duration_s))[:, None]
        pos = np.stack([p(tc) for p in self.pos_poly], axis=1)
        vel = np.where(inside, np.stack([p.derivative(1)(tc) for p in self.pos_poly], axis=1), 0.0)
        acc = np.where(inside, np.stack([p.derivative(2)(tc) for p in self.pos_poly], axis=1), 0.0)
        yaw = np.interp(tc, self.t_knots_s, self.yaw_knots_rad)
        return TrajectorySample(t_s=t, pos_m=pos, vel_m_s=vel, acc_m_s2=acc, yaw_rad=yaw)


def _fail(path: Path, message: str, line: int | None = None) -> TrajectoryFileError:
    where = f"{path}:{line}" if line is not None else str(path)
    return TrajectoryFileError(f"{where}: {message}")


def _read_csv_columns(path: Path) -> tuple[list[str], dict[str, FloatArray], list[int]]:
    try:
        text = path.read_text()
    except OSError as exc:
        raise _fail(path, f"cannot read file: {exc.strerror}") from None
    rows = [(i, row) for i, row in enumerate(csv.reader(text.splitlines()), start=1)
            if row and any(c.strip() for c in row)]
    rows = [(i, row) for i, row in rows if not row[0].lstrip().startswith("#")]
    if not rows:
        raise _fail(path, "empty file: expected a header row with columns t_s, x_m, y_m, z_m")
    header_line, header = rows[0]
    names = [h.strip() for h in header]
    unknown = [n for n in names if n not in CSV_COLUMNS]
    if unknown:
        raise _fail(path, f"unknown column(s) {unknown}; allowed columns: {', '.join(CSV_COLUMNS)}", header_line)
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise _fail(path, f"duplicate column(s) {dupes}", header_line)
    missing = [c for c in ("t_s", *POS_COLUMNS) if c not in names]
    if missing:
        raise _fail(path, f"missing required column(s) {missing}; header is {names}", header_line)
    data = rows[1:]
    if len(data) < 2:
        raise _fail(path, f"need at least 2 data rows, got {len(data)}")
    values = np.empty((len(data), len(names)))
    for r, (line, row) in enumerate(data):
        if len(row) != len(names):
            raise _fail(path, f"expected {len(names)} values, got {len(row)}", line)
        for c, cell in enumerate(row):
            try:
                v = float(cell)
            except ValueError:
                raise _fail(path, f"column {names[c]}: {cell.strip()!r} is not a number", line) from None
            if not math.isfinite(v):
                raise _fail(path, f"column {names[c]}: value {cell.strip()!r} is NaN or inf", line)
            values[r, c] = v
    return names, {n: values[:, i] for i, n in enumerate(names)}, [line for line, _ in data]


def _group(path: Path, names: list[str], cols: dict[str, FloatArray], group: tuple[str, ...]) -> FloatArray | None:
    present = [c for c in group if c in names]
    if not present:
        return None
    if len(present) != len(group):
        missing = [c for c in group if c not in names]
        raise _fail(path, f"columns {present} need {missing} too (give all of {list(group)} or none)")
    return np.stack([cols[c] for c in group], axis=1)


def load_csv_trajectory(path: str | Path) -> SampledTrajectory:
    """Read a CSV time series (columns in the module docstring) into a trajectory."""
    p = Path(path)
    names, cols, lines = _read_csv_columns(p)
    t = cols["t_s"]
    if t[0] != 0.0:
        raise _fail(p, f"time must start at t_s = 0, got {t[0]!r}", lines[0])
    steps = np.diff(t)
    bad = np.flatnonzero(steps <= 0.0)
    if bad.size:
        i = int(bad[0]) + 1
        raise _fail(p, f"time is not strictly increasing: t_s = {t[i]!r} after {t[i - 1]!r}", lines[i])
    pos = np.stack([cols[c] for c in POS_COLUMNS], axis=1)
    vel = _group(p, names, cols, VEL_COLUMNS)
    acc = _group(p, names, cols, ACC_COLUMNS)
    if acc is not None and vel is None:
        raise _fail(p, f"acceleration columns {list(ACC_COLUMNS)} need the velocity columns {list(VEL_COLUMNS)}")
    polys: list[PPoly | BPoly] = []
    for axis in range(3):
        if vel is None:
            polys.append(CubicSpline(t, pos[:, axis]))
        else:
            derivs = [pos[:, axis], vel[:, axis]] + ([acc[:, axis]] if acc is not None else [])
            polys.append(BPoly.from_derivatives(t, np.stack(derivs, axis=1)))
    yaw = np.unwrap(cols["yaw_rad"]) if "yaw_rad" in names else np.zeros_like(t)
    return SampledTrajectory(name=p.stem, t_knots_s=t, pos_poly=(polys[0], polys[1], polys[2]), yaw_knots_rad=yaw)


TOP_KEYS = {"name", "mission", "yaw_rad", "segment"}
SEGMENT_KEYS = {"duration_s", "from", "to"}


def _segment_lines(text: str) -> list[int]:
    return [i for i, line in enumerate(text.splitlines(), start=1) if re.match(r"\s*\[\[\s*segment\s*\]\]", line)]


def _point(path: Path, value: Any, what: str, line: int | None) -> FloatArray:
    ok = isinstance(value, list) and len(value) == 3 and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in value
    )
    if not ok:
        raise _fail(path, f"{what} must be a list of 3 numbers [x, y, z], got {value!r}", line)
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise _fail(path, f"{what} contains NaN or inf: {value!r}", line)
    return arr


def mission_from_toml_dict(data: dict[str, Any], path: str | Path, text: str = "") -> Trajectory:
    """Build a trajectory from parsed TOML (see ``load_mission_toml``); ``path`` names errors."""
    p = Path(path)
    unknown = sorted(set(data) - TOP_KEYS)
    if unknown:
        raise _fail(p, f"unknown key(s) {unknown}; allowed: {sorted(TOP_KEYS)}")
    has_mission, has_segments = "mission" in data, "segment" in data
    if has_mission == has_segments:
        raise _fail(p, 'give exactly one of mission = "<name>" or [[segment]] tables')
    if has_mission:
        extra = sorted(set(data) - {"mission"})
        if extra:
            raise _fail(p, f"key(s) {extra} do not apply to a built-in mission")
        if not isinstance(data["mission"], str):
            raise _fail(p, f"mission must be a string, got {data['mission']!r}")
        try:
            return get_mission(data["mission"])
        except UnknownMissionError as exc:
            raise _fail(p, str(exc)) from None
    tables = data["segment"]
    if not isinstance(tables, list) or not tables or not all(isinstance(s, dict) for s in tables):
        raise _fail(p, "segment must be one or more [[segment]] tables")
    lines = _segment_lines(text)
    segments: list[PolynomialSegment] = []
    for i, seg in enumerate(tables):
        line = lines[i] if i < len(lines) else None
        label = f"segment {i + 1}"
        bad = sorted(set(seg) - SEGMENT_KEYS)
        if bad:
            raise _fail(p, f"{label}: unknown key(s) {bad}; allowed: {sorted(SEGMENT_KEYS)}", line)
        for key in ("duration_s", "to") + (("from",) if i == 0 else ()):
            if key not in seg:
                raise _fail(p, f"{label}: missing {key!r}", line)
        d = seg["duration_s"]
        if isinstance(d, bool) or not isinstance(d, (int, float)) or not math.isfinite(d):
            raise _fail(p, f"{label}: duration_s must be a finite number, got {d!r}", line)
        if d <= 0:
            raise _fail(p, f"{label}: duration_s must be > 0, got {d!r} (negative or zero duration)", line)
        end = _point(p, seg["to"], f"{label}: 'to'", line)
        if "from" in seg:
            start = _point(p, seg["from"], f"{label}: 'from'", line)
            if segments and float(np.max(np.abs(start - segments[-1].end_m))) > 1e-9:
                raise _fail(p, f"{label}: 'from' {start.tolist()} differs from the previous 'to' "
                            f"{segments[-1].end_m.tolist()} (the path must be continuous)", line)
        else:
            start = segments[-1].end_m
        segments.append(PolynomialSegment(start, end, float(d)))
    yaw = data["yaw_rad"] if "yaw_rad" in data else 0.0
    if isinstance(yaw, bool) or not isinstance(yaw, (int, float)) or not math.isfinite(yaw):
        raise _fail(p, f"yaw_rad must be a finite number, got {yaw!r}")
    name = data["name"] if "name" in data else p.stem
    if not isinstance(name, str):
        raise _fail(p, f"name must be a string, got {name!r}")
    return SegmentPath(name=name, segments=tuple(segments), yaw_rad=float(yaw))


def load_mission_toml(path: str | Path) -> Trajectory:
    """A mission file: ``mission = "takeoff"`` (built-in) or ``[[segment]]`` tables.

    Segment tables take ``duration_s`` (> 0), ``from = [x, y, z]`` and ``to = [x, y, z]``
    in metres, thesis frame (Z up). ``from`` may be left out after the first segment,
    which then starts where the previous one ended. Optional top-level ``name`` (default:
    the file stem) and ``yaw_rad`` (constant desired yaw, default 0 as in the thesis).
    """
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise _fail(p, f"cannot read file: {exc.strerror}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise _fail(p, f"invalid TOML: {exc}") from None
    return mission_from_toml_dict(data, p, text)


def load_trajectory(path: str | Path) -> Trajectory:
    """Load a user trajectory, picking the format by suffix (.csv or .toml)."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix == ".csv":
        return load_csv_trajectory(p)
    if suffix == ".toml":
        return load_mission_toml(p)
    raise _fail(p, f"unsupported trajectory file suffix {p.suffix!r}; use .csv or .toml")
