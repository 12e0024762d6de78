"""Settling against the vehicle's own noise: measure it at rest, then judge a window of hold_s.

Real estimators do not sit still: ArduCopter SITL's EKF reports 1.4-1.7 cm/s of velocity while its
position holds within millimetres, and PX4 SIH's position estimate has a standard deviation of
2-6 cm at rest. A fixed criterion of millimetres and 1 cm/s cannot be met there. So:

- :func:`measure_rest_noise` samples LOCAL_POSITION_NED on the ground before arming (``rest_s`` of
  vehicle time): per-axis position standard deviation, mean and standard deviation of the reported
  velocity (its mean is the velocity bias at rest).
- :meth:`SettleCriterion.scaled` (base.py) puts each tolerance at max(floor, k sigma).
- :class:`SettleJudge` judges windows of ``hold_s``: the window-mean position and the last sample
  (mission time 0) within the position tolerance of the target on every axis, the speed *from position*
  (first to last sample of the window, least squares) under the speed tolerance -- reported velocity
  is not trusted for this, it is biased -- and the tilt under its tolerance. It also estimates the
  velocity bias of the window (mean reported velocity minus the position-derived one), and keeps
  the best window so that a timeout names the failing test and the values observed.
"""
from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from protocol.mavlink_io import MavMessage
from protocol.types import VehicleState, vec3

from ..link import LinkError, VehicleLink
from ..link.listening import subscribe


@dataclass(frozen=True)
class VehicleNoise:
    """The vehicle's estimate at rest: per-axis (N, E, D) standard deviations and the velocity bias."""

    position_sd_m: tuple[float, float, float]
    velocity_mean_m_s: tuple[float, float, float]
    velocity_sd_m_s: tuple[float, float, float]
    samples: int
    duration_s: float
    velocity_bias_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)   # significant part of mean v - slope(p)
    detrended: bool = True             # position sd about a least-squares line (else about the mean)

    def describe(self) -> str:
        f = lambda v: "(" + ", ".join(f"{x * 100:.2f}" for x in v) + ")"  # noqa: E731
        return (f"position sd {f(self.position_sd_m)} cm, velocity mean {f(self.velocity_mean_m_s)} cm/s, "
                f"sd {f(self.velocity_sd_m_s)} cm/s, bias beyond the position's drift {f(self.velocity_bias_m_s)} cm/s "
                f"(N, E, D; {self.samples} samples over {self.duration_s:.1f} s; position sd "
                + ("detrended)" if self.detrended else "about the mean, not detrended)"))


def measure_rest_noise(link: VehicleLink, rest_s: float, timeout_s: float = 30.0, detrend: bool = True) -> VehicleNoise:
    """LOCAL_POSITION_NED statistics over ``rest_s`` of vehicle time (time_boot_ms), bounded by timeout_s wall.
    ``detrend``: the position sd about a least-squares line, else about the mean. The window has to be long
    enough to see the estimate's own slow wander: PX4 SIH's sd at rest, detrended, grew with the window, 1.2-1.4 cm
    over 3 s, 1.9-2.1 over 5 s, 2.7-3.2 over 10 s, 2.7-4.5 over 20 s, 3.1-5.8 over 40 s (raw 20 s: 3.0-6.0 cm);
    ArduCopter's stayed at 0.01-0.03 cm from 3 s to 40 s (session 5, docs/real_autopilots.md)."""
    seen: list[tuple[int, float, float, float, float, float, float]] = []

    def on_msg(m: MavMessage) -> None:
        if m.get_type() == "LOCAL_POSITION_NED":
            seen.append((int(m.time_boot_ms), m.x, m.y, m.z, m.vx, m.vy, m.vz))
    unsubscribe = subscribe(link, on_msg)
    try:
        deadline = time.monotonic() + timeout_s
        while not (len(seen) > 2 and seen[-1][0] - seen[0][0] >= rest_s * 1e3):
            if time.monotonic() > deadline:
                break
            link.poll(0.05)
    finally:
        unsubscribe()
    if len(seen) < 3:
        raise LinkError(f"only {len(seen)} LOCAL_POSITION_NED within {timeout_s:g} s: "
                        "cannot measure the vehicle's noise")
    a = np.array(seen, dtype=float)
    t, pos, vel = (a[:, 0] - a[0, 0]) * 1e-3, a[:, 1:4], a[:, 4:7]
    slope, se = _slope(t, pos)
    bias = vel.mean(axis=0) - slope          # what the velocity says beyond the position's own drift
    bias = np.where(np.abs(bias) > 3.0 * (se + vel.std(axis=0) / np.sqrt(len(t))), bias, 0.0)
    about = pos - np.outer(t - t.mean(), slope) if detrend else pos
    return VehicleNoise(vec3(np.std(about, axis=0)), vec3(np.mean(vel, axis=0)),
                        vec3(np.std(vel, axis=0)), len(seen), float(t[-1]), vec3(bias), detrend)


def _slope(t_s: NDArray[np.float64], pos: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Least-squares slope per column of pos over t_s, and its standard error."""
    tc = t_s - t_s.mean()
    centred = pos - pos.mean(axis=0)
    slope = tc @ centred / (tc @ tc)
    resid = centred - np.outer(tc, slope)
    se = np.sqrt(np.sum(resid ** 2, axis=0) / max(1, len(t_s) - 2) / (tc @ tc))
    return slope, se


@dataclass(frozen=True)
class WindowStats:
    """One hold_s window: how far each test is from passing."""

    position_ratio: float          # max over axes of |window-mean position - target| / that axis's tolerance
    offset_m: NDArray[np.float64]  # max of |window mean - target| and |last sample - target|, per axis (N, E, D)
    speed_m_s: float               # least-squares speed from the window's positions
    tilt_rad: float                # max over the window of max(|roll|, |pitch|)
    velocity_bias_m_s: NDArray[np.float64]      # mean reported velocity minus the speed from position (N, E, D)
    speed_se_m_s: NDArray[np.float64]           # standard error of the speed from position, per axis

    def significant_bias(self, k: float = 3.0) -> NDArray[np.float64]:
        """The velocity bias where it exceeds k standard errors, else 0 (per axis)."""
        return np.where(np.abs(self.velocity_bias_m_s) > k * self.speed_se_m_s, self.velocity_bias_m_s, 0.0)


class SettleJudge:
    """Feeds states one control period apart; ``settled`` once a whole window passes."""

    def __init__(self, position_tols_m: tuple[float, float, float], speed_tol_m_s: float, tilt_tol_rad: float,
                 hold_s: float, dt_s: float) -> None:
        self.axis_tols = np.asarray(position_tols_m, dtype=float)
        self.tols = (1.0, speed_tol_m_s, tilt_tol_rad)        # position as a ratio to each axis's tolerance
        self.n = max(2, int(math.ceil(hold_s / dt_s)))
        self.dt_s = dt_s
        self.window: deque[VehicleState] = deque(maxlen=self.n)
        self.best: WindowStats | None = None
        self.last: WindowStats | None = None
        self.relax_level = 0

    @property
    def relaxed(self) -> bool:
        """Judged against relaxed tolerances now (``relax_level`` says which)."""
        return self.relax_level > 0

    def relax(self, position_tols_m: tuple[float, float, float], speed_tol_m_s: float, tilt_tol_rad: float,
              level: int = 1) -> None:
        """Judge from now on against these (wider) tolerances (SettleCriterion.relaxed(level))."""
        self.axis_tols = np.asarray(position_tols_m, dtype=float)
        self.tols = (1.0, speed_tol_m_s, tilt_tol_rad)
        self.best, self.relax_level = None, level

    def stats(self, target_ned_m: NDArray[np.float64]) -> WindowStats:
        w = list(self.window)
        pos = np.array([s.pos_ned_m() for s in w])
        vel = np.array([s.vel_ned_m_s() for s in w])
        t = np.arange(len(w), dtype=np.float64) * self.dt_s   # the stepper's samples: one period apart (vehicle time)
        slope, slope_se = _slope(t, pos)                 # least-squares speed from position, per axis
        tilt = max(max(abs(s.roll_rad), abs(s.pitch_rad)) for s in w)
        # the window's mean and its last sample (the one that becomes mission time 0) within tolerance
        off = np.maximum(np.abs(pos.mean(axis=0) - target_ned_m), np.abs(pos[-1] - target_ned_m))
        return WindowStats(float(np.max(off / self.axis_tols)), off, float(np.linalg.norm(slope)),
                           tilt, vel.mean(axis=0) - slope, slope_se)

    def feed(self, state: VehicleState, target_ned_m: NDArray[np.float64]) -> bool:
        """True when the last hold_s of states pass all three tests."""
        self.window.append(state)
        if len(self.window) < self.n:
            return False
        st = self.stats(np.asarray(target_ned_m, dtype=float))
        self.last = st
        if self.best is None or self._score(st) < self._score(self.best):
            self.best = st
        ok = st.position_ratio <= self.tols[0] and st.speed_m_s <= self.tols[1] and st.tilt_rad <= self.tols[2]
        return ok

    def _score(self, st: WindowStats) -> float:
        return max(st.position_ratio / self.tols[0], st.speed_m_s / self.tols[1], st.tilt_rad / self.tols[2])

    def failure(self) -> str:
        """Which tests failed in the best window seen, with the observed values."""
        st = self.best
        if st is None:
            return f"no full {self.n}-sample window was flown"
        p, v, t = self.tols
        out = []
        if st.position_ratio > p:
            out.append(f"position offset {'/'.join(f'{o * 1e3:.1f}' for o in st.offset_m)} mm > "
                       f"{'/'.join(f'{t * 1e3:.1f}' for t in self.axis_tols)} mm (N/E/D)")
        if st.speed_m_s > v:
            out.append(f"speed (from position) {st.speed_m_s * 1e2:.2f} cm/s > {v * 1e2:.2f} cm/s")
        if st.tilt_rad > t:
            out.append(f"tilt {math.degrees(st.tilt_rad):.2f} deg > {math.degrees(t):.2f} deg")
        return ("best window: " + ", ".join(out)) if out else "no window passed all tests at once"


@dataclass(frozen=True)
class HoverNoise:
    """How far the vehicle's estimate strays in a hover held at a target (its own position controller):
    per-axis rms of position minus target (N, E, D), rms of the hold_s-window speed from position, rms tilt."""

    position_rms_m: tuple[float, float, float]
    speed_rms_m_s: float
    tilt_rms_rad: float
    samples: int
    duration_s: float

    def describe(self) -> str:
        pos = ", ".join(f"{x * 100:.1f}" for x in self.position_rms_m)
        return (f"position rms about the target ({pos}) cm (N, E, D), speed from position over the settle window "
                f"rms {self.speed_rms_m_s * 100:.1f} cm/s, tilt rms {math.degrees(self.tilt_rms_rad):.2f} deg "
                f"({self.samples} samples over {self.duration_s:.1f} s)")


def hover_noise(states: list[VehicleState], target_ned_m: NDArray[np.float64], hold_s: float,
                dt_s: float) -> HoverNoise:
    """HoverNoise of ``states`` (one control period apart) held at ``target_ned_m``."""
    n = max(2, int(math.ceil(hold_s / dt_s)))
    if len(states) < 2 * n:
        raise ValueError(f"a hover of {len(states)} samples is shorter than two settle windows ({2 * n})")
    pos = np.array([s.pos_ned_m() for s in states])
    rms = np.sqrt(np.mean((pos - np.asarray(target_ned_m, dtype=float)) ** 2, axis=0))
    t = np.arange(n, dtype=np.float64) * dt_s
    speeds = [float(np.linalg.norm(_slope(t, pos[i:i + n])[0])) for i in range(0, len(pos) - n + 1, max(1, n // 4))]
    tilt = np.array([max(abs(s.roll_rad), abs(s.pitch_rad)) for s in states])
    return HoverNoise(vec3(rms), float(np.sqrt(np.mean(np.square(speeds)))),
                      float(np.sqrt(np.mean(tilt ** 2))), len(states), len(states) * dt_s)
