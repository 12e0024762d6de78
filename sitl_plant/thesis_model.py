"""Thesis-exact model (eq. 4.75 as the listing runs it, a11 = l/Ix): exists only to reproduce the thesis.

The feedback of eqs. 4.78-4.82 is continuous, inside the integrator; the stored input is held
as the listing holds it (ERRATA items 8-12). The physical plant in :mod:`sitl_plant.physics`
is what the product flies.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from protocol.summary import IterationSummary, summarize

from .params import QuadParams
from .thesis_kernel import thesis_iteration

STANDARD_GAINS = (0.1, 0.1, 50.0, 5.0, 5.0, 500.0)   # eq. 5.1, K_on = 1
RANDOM_GAINS = (0.1, 0.1, 35.0, 15.0, 2.0, 75.0)     # Fig. 5-3 / the listing's k_on (ERRATA item 16)
SAMPLE_TIME_S = 0.01
DISTURBANCE_MODES = {"none": 0, "repetitive": 1}


class StiffnessBudgetError(RuntimeError):
    """The gains of this iteration make the loop too stiff for the fixed-step budget (e.g. s(k) = k!)."""


class SampledTrajectory(Protocol):
    """What the thesis-exact runner needs of a mission (see ilc_gcs.missions.base.Trajectory)."""

    duration_s: float

    def sample(self, t_s: NDArray[np.float64]): ...


class Schedule(Protocol):
    """s(k), as ilc_gcs.learning.schedules.GainSchedule defines it."""
    def factor(self, k: int, last_max_error: float | None, previous: float | None) -> float: ...


@dataclass(frozen=True)
class ThesisExactConfig:
    """Options of the thesis-exact reproduction. Defaults follow the listing except a11 = l/Ix."""

    k_pon: tuple[float, ...] = STANDARD_GAINS
    kd_ratio: float = 1.5
    k_on: float = 1.0
    listing_kd_quirk: bool = True        # kd = 1.5 K^2 k_on (ERRATA item 14)
    disturbance: str = "repetitive"
    disturbance_level: float = 1.0
    iy_from_listing: bool = True          # Iy = Ix = 6.228e-3 (ERRATA item 2)
    round_table_5_digits: bool = True     # the listing's %7.4e file round trip (item 15)
    sample_time_s: float = SAMPLE_TIME_S
    max_stage_pole_dt: float = 0.5        # RK4 substeps so that pole * h <= this (error < 1e-5 rel.)
    max_substeps: int = 4000              # per 0.01 s sample; beyond it the run stops (StiffnessBudgetError)
    params: QuadParams = field(default_factory=QuadParams)

    def __post_init__(self) -> None:
        if len(self.k_pon) != 6:
            raise ValueError(f"thesis gain vector must have 6 entries (x, y, z, phi, theta, psi), "
                             f"got {len(self.k_pon)}")
        if not all(math.isfinite(v) for v in self.k_pon):
            raise ValueError("thesis gain vector contains NaN or inf")
        if self.disturbance not in DISTURBANCE_MODES:
            raise ValueError(f"unknown disturbance {self.disturbance!r}; known: {', '.join(DISTURBANCE_MODES)}")

    def base_gains(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(kp, kd) of iteration 1 as the listing builds them."""
        kp = self.k_on * np.asarray(self.k_pon, dtype=float)
        kd = self.kd_ratio * (self.k_on * kp if self.listing_kd_quirk else kp)
        return kp, kd

    def constants(self) -> NDArray[np.float64]:
        p = self.params
        ix, iz = p.ixx_kg_m2, p.izz_kg_m2
        iy = ix if self.iy_from_listing else p.iyy_kg_m2
        b, m, g = p.thrust_coeff_n_s2, p.mass_kg, p.gravity_m_s2
        return np.array([(iy - iz) / ix, p.rotor_inertia_kg_m2 / ix, (iz - ix) / iy, p.rotor_inertia_kg_m2 / iy,
                         (ix - iy) / iz, p.arm_length_m / ix, p.arm_length_m / iy, p.drag_coeff_nm_s2 / iz,
                         b / m, g * m / b, g, b])


@dataclass(frozen=True)
class ThesisIteration:
    """One thesis-exact run: its summary and its samples (thesis coordinates, Z up)."""

    summary: IterationSummary
    t_s: NDArray[np.float64]
    x: NDArray[np.float64]            # (N, 12) state
    desired_pos_m: NDArray[np.float64]  # (N, 3)
    omega_rad_s: NDArray[np.float64]  # (N, 4) the listing's sqrt(inv(C) u), ERRATA item 5
    schedule_factor: float


def _round_sig(a: NDArray[np.float64], digits: int = 5) -> NDArray[np.float64]:
    """Round to ``digits`` significant digits, as '%7.4e' printing does."""
    out = np.array(a, dtype=float)
    nz = out != 0
    exp = np.floor(np.log10(np.abs(out[nz])))
    scale = 10.0 ** (exp - (digits - 1))
    out[nz] = np.round(out[nz] / scale) * scale
    return out


def _desired(trajectory: SampledTrajectory, t: NDArray[np.float64]) -> NDArray[np.float64]:
    s = trajectory.sample(np.asarray(t, dtype=float).ravel())
    return np.hstack([s.pos_m, s.vel_m_s, s.acc_m_s2]).reshape(*np.shape(t), 9)


class ThesisExactRunner:
    """Flies a mission again and again with the thesis's online PD / SPD ILC (eqs. 4.78-4.85)."""

    def __init__(self, trajectory: SampledTrajectory, schedule: Schedule | None,
                 config: ThesisExactConfig | None = None) -> None:
        """``schedule`` None: a runner used only for its grid and stage sizes (the gain sweeps)."""
        self.config = config or ThesisExactConfig()
        self.trajectory = trajectory
        self.schedule = schedule
        dt = self.config.sample_time_s
        n = int(round(trajectory.duration_s / dt)) + 1
        self.t_s = np.arange(n, dtype=np.float64) * dt
        self._des_sample = _desired(trajectory, self.t_s)
        self._des_stage_cache: dict[int, NDArray[np.float64]] = {}
        init = self._des_sample[0]
        self.x0 = np.zeros(12)
        self.x0[0:3] = init[0:3]
        self.x0[6:9] = init[3:6]
        c = self.config.constants()
        self._c = c
        self.table = np.zeros((n, 8))
        self.table[0, 0] = c[9]          # first sample holds hover thrust g m / b (item 8)
        self.om_r = 0.0                  # held for the run at the last run's final value (item 12)
        self.k = 0
        self._factor: float | None = None
        self._last_error: float | None = None

    def _des_stage(self, n_sub: int) -> NDArray[np.float64]:
        if n_sub not in self._des_stage_cache:
            frac = np.arange(2 * n_sub + 1) / (2 * n_sub)
            t = self.t_s[:-1, None] + frac[None, :] * np.diff(self.t_s)[:, None]
            self._des_stage_cache[n_sub] = np.ascontiguousarray(_desired(self.trajectory, t))
        return self._des_stage_cache[n_sub]

    def _substeps(self, kp: NDArray[np.float64], kd: NDArray[np.float64]) -> int:
        c = self._c
        pole = max(c[10] * kd[2], c[10] * kp[2] / max(kd[2], 1e-12), c[5] * kd[3], c[6] * kd[4], c[7] * kd[5],
                   math.sqrt(abs(c[5] * kp[3])), math.sqrt(abs(c[6] * kp[4])), 1.0)
        return max(4, math.ceil(self.config.sample_time_s * pole / self.config.max_stage_pole_dt))

    def run_iteration(self) -> ThesisIteration:
        """Fly iteration k+1, then update the stored table."""
        if self.schedule is None:
            raise RuntimeError("this runner has no gain schedule: it was made for a gain sweep")
        k = self.k + 1
        factor = self.schedule.factor(k, self._last_error, self._factor)
        kp0, kd0 = self.config.base_gains()
        kp, kd = factor * kp0, factor * kd0
        n_sub = self._substeps(kp, kd)
        if n_sub > self.config.max_substeps:
            raise StiffnessBudgetError(
                f"iteration {k}: gain factor s(k) = {factor:g} needs {n_sub} RK4 substeps per sample,"
                f" over the budget of {self.config.max_substeps}")
        n = len(self.t_s)
        x = np.empty((n, 12))
        table_out = np.empty_like(self.table)
        omega = np.empty((n, 4))
        dist = DISTURBANCE_MODES[self.config.disturbance]
        wall0 = time.perf_counter()
        om_r = thesis_iteration(self.x0, self.t_s, self.table, self._des_stage(n_sub), self._des_sample, kp, kd,
                                self._c, self.om_r, dist, self.config.disturbance_level, n_sub, x, table_out, omega)
        wall = time.perf_counter() - wall0
        if self.config.round_table_5_digits:
            table_out = _round_sig(table_out)
        self.table = table_out
        self.om_r = float(om_r)
        des = self._des_sample[:, 0:3]
        summary = summarize(k, des - x[:, 0:3], x[:, 3:6], float(self.t_s[-1]), wall)
        if not np.all(np.isfinite(x)):
            summary = IterationSummary(**{**summary.to_dict(), "aborted": True, "note": "diverged (non-finite state)"})
        self.k = k
        self._factor = factor
        self._last_error = summary.max_position_error_m
        return ThesisIteration(summary, self.t_s, x, des.copy(), omega, factor)

    def run(self, iterations: int) -> list[ThesisIteration]:
        if iterations < 1:
            raise ValueError(f"iterations must be >= 1, got {iterations}")
        return [self.run_iteration() for _ in range(iterations)]


def batch_sweep(trajectory: SampledTrajectory, k_pon_sets: NDArray[np.float64], factors: NDArray[np.float64],
                config: ThesisExactConfig | None = None) -> NDArray[np.float64]:
    """Fly M gain sets (rows of ``k_pon_sets``, 6 each) for len(factors) iterations, in parallel.

    Returns (M, K, 6): max |e_x|, |e_y|, |e_z| in m and max |phi|, |theta|, |psi| in deg.
    The stored table is kept at full precision (no 5-digit rounding), so rows differ from
    :class:`ThesisExactRunner` by well under 0.1 % (ERRATA item 15).
    """
    from .thesis_kernel import thesis_batch

    config = config or ThesisExactConfig()
    sets = np.atleast_2d(np.asarray(k_pon_sets, dtype=float))
    if sets.shape[1] != 6:
        raise ValueError(f"each gain set must have 6 entries (x, y, z, phi, theta, psi), got {sets.shape[1]}")
    if not np.all(np.isfinite(sets)):
        raise ValueError("gain sets contain NaN or inf")
    factors = np.asarray(factors, dtype=float)
    kp0 = config.k_on * sets
    kd0 = config.kd_ratio * (config.k_on * kp0 if config.listing_kd_quirk else kp0)
    runner = ThesisExactRunner(trajectory, schedule=None, config=config)
    from numba.typed import List

    f_max = float(factors.max())
    n_sub = np.array([runner._substeps(f_max * kp, f_max * kd) for kp, kd in zip(kp0, kd0, strict=True)],
                     dtype=np.int64)
    if n_sub.max() > config.max_substeps:
        raise StiffnessBudgetError(f"gain factor {f_max:g} needs {n_sub.max()} RK4 substeps per sample")
    stages = List([runner._des_stage(int(n)) for n in n_sub])
    out = np.zeros((len(sets), len(factors), 6))
    thesis_batch(runner.x0, runner.t_s, runner.table, stages, runner._des_sample, kp0, kd0, factors,
                 runner._c, DISTURBANCE_MODES[config.disturbance], config.disturbance_level, n_sub, out)
    out[:, :, 3:] = np.degrees(out[:, :, 3:])
    return out
