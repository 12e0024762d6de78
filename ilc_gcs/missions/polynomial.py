"""The 5th-order unit polynomial of eq. 4.86 and multi-segment paths built from it."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ilc_gcs.missions.base import FloatArray, TrajectorySample, as_times


def unit_quintic(t_s: FloatArray, duration_s: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Eq. 4.86, f = 10 r^3 - 15 r^4 + 6 r^5 with r = t/T, and its time derivatives.

    Returns (f, df/dt, d2f/dt2). Outside [0, T] the end values hold: f = 0 before,
    f = 1 after, and both derivatives are 0 (f' and f'' are 0 at both ends anyway).
    """
    if not (np.isfinite(duration_s) and duration_s > 0):
        raise ValueError(f"duration_s must be finite and > 0, got {duration_s}")
    r = np.clip(np.asarray(t_s, dtype=float) / duration_s, 0.0, 1.0)
    r2 = r * r
    f = r2 * r * (10.0 - 15.0 * r + 6.0 * r2)
    df = r2 * (30.0 - 60.0 * r + 30.0 * r2) / duration_s
    ddf = r * (60.0 - 180.0 * r + 120.0 * r2) / duration_s**2
    return f, df, ddf


def _as_point(value: Sequence[float] | FloatArray, what: str) -> FloatArray:
    p = np.asarray(value, dtype=float)
    if p.shape != (3,):
        raise ValueError(f"{what} must be [x, y, z] (3 numbers), got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError(f"{what} contains NaN or inf: {p.tolist()}")
    return p


@dataclass(frozen=True, eq=False)
class PolynomialSegment:
    """A rest-to-rest move ``start + (end - start) f(t)`` (eq. 4.86), thesis frame, Z up."""

    start_m: FloatArray
    end_m: FloatArray
    duration_s: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "start_m", _as_point(self.start_m, "start_m"))
        object.__setattr__(self, "end_m", _as_point(self.end_m, "end_m"))
        d = float(self.duration_s)
        if not (np.isfinite(d) and d > 0):
            raise ValueError(f"segment duration_s must be finite and > 0, got {self.duration_s}")
        object.__setattr__(self, "duration_s", d)

    def evaluate(self, t_local_s: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Position, velocity, acceleration, each (N, 3), at segment-local times."""
        f, df, ddf = unit_quintic(t_local_s, self.duration_s)
        delta = self.end_m - self.start_m
        return (
            self.start_m + f[:, None] * delta,
            df[:, None] * delta,
            ddf[:, None] * delta,
        )


@dataclass(frozen=True, eq=False)
class SegmentPath:
    """Consecutive polynomial segments; each starts where the previous one ended."""

    name: str
    segments: tuple[PolynomialSegment, ...]
    yaw_rad: float = 0.0

    def __post_init__(self) -> None:
        segs = tuple(self.segments)
        if not segs:
            raise ValueError("a segment path needs at least one segment")
        for i in range(1, len(segs)):
            gap = float(np.max(np.abs(segs[i].start_m - segs[i - 1].end_m)))
            if gap > 1e-9:
                raise ValueError(
                    f"segment {i + 1} starts at {segs[i].start_m.tolist()} but segment {i} ends at "
                    f"{segs[i - 1].end_m.tolist()}"
                )
        if not np.isfinite(self.yaw_rad):
            raise ValueError(f"yaw_rad must be finite, got {self.yaw_rad}")
        object.__setattr__(self, "segments", segs)

    @property
    def duration_s(self) -> float:
        return float(sum(s.duration_s for s in self.segments))

    @property
    def initial_pos_m(self) -> FloatArray:
        return self.segments[0].start_m.copy()

    def sample(self, t_s: FloatArray) -> TrajectorySample:
        t = as_times(t_s)
        n = t.shape[0]
        pos = np.empty((n, 3))
        vel = np.empty((n, 3))
        acc = np.empty((n, 3))
        starts = np.cumsum([0.0] + [s.duration_s for s in self.segments])
        # Segment index per sample; before 0 -> first segment (held start), after end -> last (held end).
        idx = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(self.segments) - 1)
        for i, seg in enumerate(self.segments):
            mask = idx == i
            if np.any(mask):
                p, v, a = seg.evaluate(t[mask] - starts[i])
                pos[mask], vel[mask], acc[mask] = p, v, a
        return TrajectorySample(t_s=t, pos_m=pos, vel_m_s=vel, acc_m_s2=acc, yaw_rad=np.full(n, float(self.yaw_rad)))
