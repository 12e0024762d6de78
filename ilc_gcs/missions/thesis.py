"""The chapter-5 missions (eqs. 5.3-5.7) with the thesis's parameters, analytic pos/vel/acc.

All positions are thesis coordinates: X north, Y east, Z up. Every mission runs on the
unit polynomial f(t) of eq. 4.86 and starts and ends at rest; desired yaw is 0 (listing).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ilc_gcs.missions.base import FloatArray, Trajectory, TrajectorySample, as_times
from ilc_gcs.missions.polynomial import PolynomialSegment, SegmentPath, unit_quintic


class UnknownMissionError(ValueError):
    """Raised for a mission name that is not in the registry."""


@dataclass(frozen=True)
class CircleMission:
    """Eq. 5.6 (horizontal) or 5.7 (spatial), listing t_mode 6 / 5, with w = 2 pi.

    X = R cos(w f + pi) + R, Y = R sin(w f + pi): one turn about the centre (R, 0),
    starting at the origin and heading +X, -Y. The spatial circle adds
    Z = R/2 cos(w f) + 1.5 R/2, which starts (and ends) at 1.25 R, the listing's
    x3i = 2.5 R/2, and spans [0.25 R, 1.25 R]. (The text after eq. 5.7 quotes
    Z in [0.5 R, 2.5 R], which the equation itself does not give; the equation
    and the listing agree, so they are followed.)
    """

    name: str
    radius_m: float
    duration_s: float
    spatial: bool
    turns: float = 1.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.radius_m) and self.radius_m > 0):
            raise ValueError(f"radius_m must be finite and > 0, got {self.radius_m}")
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ValueError(f"duration_s must be finite and > 0, got {self.duration_s}")

    @property
    def centre_m(self) -> FloatArray:
        return np.array([self.radius_m, 0.0, 0.0])

    @property
    def initial_pos_m(self) -> FloatArray:
        return self.sample(np.array([0.0])).pos_m[0]

    def sample(self, t_s: FloatArray) -> TrajectorySample:
        t = as_times(t_s)
        f, df, ddf = unit_quintic(t, self.duration_s)
        w = 2.0 * math.pi * self.turns
        r = self.radius_m
        ang = w * f + math.pi
        c, s = np.cos(ang), np.sin(ang)
        pos = np.zeros((t.size, 3))
        vel = np.zeros((t.size, 3))
        acc = np.zeros((t.size, 3))
        pos[:, 0] = r * c + r
        pos[:, 1] = r * s
        vel[:, 0] = -w * r * s * df
        vel[:, 1] = w * r * c * df
        acc[:, 0] = -r * ((w * df) ** 2 * c + w * ddf * s)
        acc[:, 1] = -r * ((w * df) ** 2 * s - w * ddf * c)
        if self.spatial:
            cz, sz = np.cos(w * f), np.sin(w * f)
            h = r / 2.0
            pos[:, 2] = h * cz + 1.5 * h
            vel[:, 2] = -h * w * sz * df
            acc[:, 2] = -h * ((w * df) ** 2 * cz + w * ddf * sz)
        return TrajectorySample(t_s=t, pos_m=pos, vel_m_s=vel, acc_m_s2=acc, yaw_rad=np.zeros(t.size))


def _line(name: str, start_m: list[float], end_m: list[float], duration_s: float) -> SegmentPath:
    return SegmentPath(name=name, segments=(PolynomialSegment(np.array(start_m), np.array(end_m), duration_s),))


def takeoff(height_m: float = 10.0, duration_s: float = 5.0) -> SegmentPath:
    """Eq. 5.3: Z from 0 to h_d = 10 m in T = 5 s."""
    return _line("takeoff", [0.0, 0.0, 0.0], [0.0, 0.0, height_m], duration_s)


def landing(height_m: float = 10.0, duration_s: float = 5.0) -> SegmentPath:
    """Eq. 5.4: Z from Z_0 = 10 m to 0 in T = 5 s."""
    return _line("landing", [0.0, 0.0, height_m], [0.0, 0.0, 0.0], duration_s)


def xy_translation(distance_m: float = 10.0, duration_s: float = 5.0, name: str = "xy") -> SegmentPath:
    """Eq. 5.5: X and Y each from 0 to S (so the diagonal is S sqrt 2), Z = 0."""
    return _line(name, [0.0, 0.0, 0.0], [distance_m, distance_m, 0.0], duration_s)


def circle(radius_m: float = 20.0, duration_s: float = 20.0) -> CircleMission:
    """Eq. 5.6: horizontal circle, R = 20 m, T = 20 s (sec. 5.5)."""
    return CircleMission("circle", radius_m, duration_s, spatial=False)


def spatial_circle(radius_m: float = 20.0, duration_s: float = 20.0) -> CircleMission:
    """Eq. 5.7: sec. 5.6 calls it the horizontal circle plus a Z term, so R = 20 m, T = 20 s."""
    return CircleMission("spatial_circle", radius_m, duration_s, spatial=True)


_REGISTRY: dict[str, Callable[[], Trajectory]] = {
    "takeoff": takeoff,
    "landing": landing,
    "xy": lambda: xy_translation(10.0, 5.0, "xy"),
    "xy_long": lambda: xy_translation(100.0, 15.0, "xy_long"),
    "circle": circle,
    "spatial_circle": spatial_circle,
}

MISSION_NAMES: tuple[str, ...] = tuple(_REGISTRY)


def get_mission(name: str) -> Trajectory:
    """The built-in mission ``name`` with its thesis parameters."""
    try:
        factory = _REGISTRY[name]
    except KeyError:
        raise UnknownMissionError(
            f"unknown mission {name!r}; known missions: {', '.join(MISSION_NAMES)}"
        ) from None
    return factory()
