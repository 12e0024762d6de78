"""Disturbances on the plant (eq. 5.2 and variants) and seeded measurement noise.

Sign convention: a disturbance returns what is ADDED to the NED down acceleration (m/s^2) and to
the FRD angular acceleration (p_dot, q_dot, r_dot in rad/s^2). Eq. 4.75 SUBTRACTS d1 from the
Z-up vertical acceleration and d2..d4 from the angular accelerations, so eq. 5.2 becomes
``(+d1, -d2, -d3, -d4)`` here.

Every disturbance is a pure function of time (and of its seed), so the same run repeats exactly
and every ILC iteration that restarts its clock sees the same repetitive disturbance. For a
random disturbance that differs between iterations, give each iteration its own seed
(``RandomBoundedDisturbance.with_seed``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from protocol.frames import euler_to_quaternion


class Disturbance(Protocol):
    """Accelerations added to the plant as a function of time (module doc for signs)."""

    def accel(self, t_s: float) -> tuple[float, NDArray[np.float64]]:
        """(down_accel_m_s2, ang_accel_rad_s2[3]) at time t_s."""
        ...

    def sample(self, t_s: ArrayLike) -> NDArray[np.float64]:
        """Vectorized: t_s of any shape -> array of shape t_s.shape + (4,), [down, p_dot, q_dot, r_dot]."""
        ...


def _accel_from_sample(d: "Disturbance", t_s: float) -> tuple[float, NDArray[np.float64]]:
    row = d.sample(np.array([float(t_s)]))[0]
    return float(row[0]), row[1:].copy()


@dataclass(frozen=True)
class NoDisturbance:
    """Zero disturbance."""

    def accel(self, t_s: float) -> tuple[float, NDArray[np.float64]]:
        return 0.0, np.zeros(3)

    def sample(self, t_s: ArrayLike) -> NDArray[np.float64]:
        return np.zeros(np.shape(t_s) + (4,))


@dataclass(frozen=True)
class RepetitiveDisturbance:
    """Eq. 5.2: D = 10 + 20 sin(2 pi t); d1 = 0.1 D (down, m/s^2), d2 = d3 = D, d4 = 0.001 D
    (rad/s^2), all times ``level`` (1 = the thesis)."""

    level: float = 1.0
    offset: float = 10.0
    amplitude: float = 20.0
    frequency_hz: float = 1.0

    def __post_init__(self) -> None:
        for name in ("level", "offset", "amplitude", "frequency_hz"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"RepetitiveDisturbance.{name} must be finite")

    def sample(self, t_s: ArrayLike) -> NDArray[np.float64]:
        t = np.asarray(t_s, dtype=float)
        d = self.level * (self.offset + self.amplitude * np.sin(2.0 * np.pi * self.frequency_hz * t))
        out = np.empty(t.shape + (4,))
        out[..., 0] = 0.1 * d
        out[..., 1] = -d
        out[..., 2] = -d
        out[..., 3] = -0.001 * d
        return out

    def accel(self, t_s: float) -> tuple[float, NDArray[np.float64]]:
        return _accel_from_sample(self, t_s)


@dataclass(frozen=True)
class RandomBoundedDisturbance:
    """Seeded, bounded, band-limited noise on the same four channels.

    Knots uniform in [-1, 1] at ``knot_rate_hz`` are interpolated linearly (a triangular
    low-pass of white uniform noise), scaled per channel by ``amplitude`` times ``level``, so
    |channel| <= level * amplitude always. Knots come in chunks drawn from
    ``default_rng([seed, chunk])``: a pure function of (seed, t) for t >= 0, in any query order.
    """

    seed: int = 0
    level: float = 1.0
    amplitude: tuple[float, float, float, float] = (1.0, 10.0, 10.0, 0.01)
    knot_rate_hz: float = 20.0
    chunk_knots: int = 1024
    _cache: dict[int, NDArray[np.float64]] = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if len(self.amplitude) != 4 or not all(math.isfinite(a) and a >= 0 for a in self.amplitude):
            raise ValueError(f"amplitude must be 4 finite non-negative numbers, got {self.amplitude!r}")
        if not (math.isfinite(self.level) and self.knot_rate_hz > 0 and self.chunk_knots >= 2):
            raise ValueError("level must be finite, knot_rate_hz > 0 and chunk_knots >= 2")

    def with_seed(self, seed: int) -> "RandomBoundedDisturbance":
        """Same statistics, another realization (e.g. one seed per iteration)."""
        return RandomBoundedDisturbance(seed, self.level, self.amplitude, self.knot_rate_hz, self.chunk_knots)

    def _chunk(self, c: int) -> NDArray[np.float64]:
        if c not in self._cache:
            rng = np.random.default_rng([int(self.seed), c])
            self._cache[c] = rng.uniform(-1.0, 1.0, size=(self.chunk_knots, 4))
        return self._cache[c]

    def _knots(self, k: NDArray[np.int64]) -> NDArray[np.float64]:
        out = np.empty(k.shape + (4,))
        chunks = k // self.chunk_knots
        for c in np.unique(chunks):
            sel = chunks == c
            out[sel] = self._chunk(int(c))[k[sel] % self.chunk_knots]
        return out

    def sample(self, t_s: ArrayLike) -> NDArray[np.float64]:
        t = np.asarray(t_s, dtype=float)
        if np.any(~np.isfinite(t)) or np.any(t < 0):
            raise ValueError("RandomBoundedDisturbance is defined for finite t_s >= 0")
        u = t * self.knot_rate_hz
        k0 = np.floor(u).astype(np.int64)
        frac = (u - k0)[..., None]
        v = (1.0 - frac) * self._knots(k0) + frac * self._knots(k0 + 1)
        return v * (self.level * np.asarray(self.amplitude))

    def accel(self, t_s: float) -> tuple[float, NDArray[np.float64]]:
        return _accel_from_sample(self, t_s)


DISTURBANCE_KINDS = ("none", "repetitive", "random")


def iteration_seed(seed: int, iteration: int) -> int:
    """One seed per (run seed, iteration): a non-repetitive disturbance changes from iteration to
    iteration but the whole run repeats for the same run seed."""
    return int(np.random.SeedSequence([int(seed), int(iteration)]).generate_state(1)[0])


def make_disturbance(kind: str, level: float = 1.0, seed: int = 0) -> Disturbance:
    """Factory for command lines: 'none', 'repetitive' (eq. 5.2) or 'random' (bounded, seeded)."""
    if kind == "none":
        return NoDisturbance()
    if kind == "repetitive":
        return RepetitiveDisturbance(level=level)
    if kind == "random":
        return RandomBoundedDisturbance(seed=seed, level=level)
    raise ValueError(f"unknown disturbance kind {kind!r}; known: {', '.join(DISTURBANCE_KINDS)}")


@dataclass(frozen=True)
class MeasurementNoise:
    """Seeded Gaussian noise on reported position (m), attitude (rad, per Euler angle) and velocity (m/s)."""

    position_std_m: float = 0.0
    attitude_std_rad: float = 0.0
    seed: int = 0
    velocity_std_m_s: float = 0.0

    def __post_init__(self) -> None:
        stds = (self.position_std_m, self.attitude_std_rad, self.velocity_std_m_s)
        if not all(v >= 0 and math.isfinite(v) for v in stds):
            raise ValueError("position_std_m, attitude_std_rad and velocity_std_m_s must be finite and >= 0")

    @property
    def active(self) -> bool:
        return self.position_std_m > 0 or self.attitude_std_rad > 0 or self.velocity_std_m_s > 0

    def generator(self) -> "MeasurementNoiseGenerator":
        """A fresh generator; two generators from equal MeasurementNoise give equal sequences."""
        return MeasurementNoiseGenerator(self)


class MeasurementNoiseGenerator:
    """Draws the noise of a MeasurementNoise in sequence (its own numpy Generator)."""

    def __init__(self, noise: MeasurementNoise) -> None:
        self.noise = noise
        self._rng = np.random.default_rng(noise.seed)

    def position_ned_m(self, pos_ned_m: ArrayLike) -> NDArray[np.float64]:
        """pos + N(0, position_std_m^2) per axis."""
        pos = np.asarray(pos_ned_m, dtype=float)
        return pos + self._rng.normal(0.0, self.noise.position_std_m, size=pos.shape)

    def velocity_ned_m_s(self, vel_ned_m_s: ArrayLike) -> NDArray[np.float64]:
        """vel + N(0, velocity_std_m_s^2) per axis (no draw at all when the std is 0, so that runs
        without velocity noise repeat the sequences of before)."""
        vel = np.asarray(vel_ned_m_s, dtype=float)
        if self.noise.velocity_std_m_s == 0:
            return vel
        return vel + self._rng.normal(0.0, self.noise.velocity_std_m_s, size=vel.shape)

    def euler_rad(self, euler_rad: ArrayLike) -> NDArray[np.float64]:
        """(roll, pitch, yaw) + N(0, attitude_std_rad^2) per angle."""
        e = np.asarray(euler_rad, dtype=float)
        return e + self._rng.normal(0.0, self.noise.attitude_std_rad, size=e.shape)

    def q_wxyz(self, euler_rad: ArrayLike) -> NDArray[np.float64]:
        """Noisy attitude quaternion (w, x, y, z) built from noisy Euler angles."""
        r, p, y = self.euler_rad(euler_rad)
        return np.array(euler_to_quaternion(float(r), float(p), float(y)))
