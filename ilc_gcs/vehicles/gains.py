"""Outer-loop gains chosen from the vehicle's attitude response, for a stated phase margin.

The horizontal loop: position error -> u_x = Kp e + Kd de (a normalized acceleration, quad_learner)
-> roll/pitch command -> the vehicle's attitude loop (delay tau, first-order bandwidth w_a,
identify.py) -> acceleration g * angle. Its open loop, with the zero-order hold's half period:

    L(jw) = g s (Kd jw + Kp) e^(-jw (tau + T/2)) w_a / (jw + w_a) / (jw)^2

where s is the SPD gain multiplier (schedules.py; up to ``schedule_s_max``). Our plant answers in
about 4 ms, and the default gains (Kp = Kd = 2, s up to 3) cross over at 3-9 Hz. ArduCopter SITL
answers in 48 ms with w_a = 6.5 rad/s (measured): the same gains leave no phase margin, and a
2.8 Hz roll/pitch oscillation grows (issue 9). :func:`choose_gains` picks Kd (Kp = ratio Kd) so that
the loop at the largest multiplier keeps ``phase_margin_deg``, caps the multiplier, and sets the
Q-filter below the crossover and the leads by the delay, in samples.

Per-profile defaults (:data:`PROFILE_RESPONSES`) are what scripts/identify_attitude.py measured on
the SITLs in ../shared/sitl (docs/real_autopilots.md); ``--identify`` measures at the start of a run.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from .identify import AttitudeResponse

PROFILE_RESPONSES: dict[str, AttitudeResponse] = {
    # scripts/identify_attitude.py, 3 doublets of 5 deg at 2 m, median (docs/real_autopilots.md)
    "ardupilot": AttitudeResponse(0.048, 6.5, source="ArduCopter SITL 4.6.0-dev, measured"),
    "px4": AttitudeResponse(0.115, 5.8, source="PX4 SITL SIH, measured"),
}


@dataclass(frozen=True)
class LoopMargins:
    """Phase margin (deg) and crossover (rad/s) of the horizontal loop."""

    phase_margin_deg: float
    crossover_rad_s: float


def open_loop(w: np.ndarray, kp: float, kd: float, resp: AttitudeResponse, dt_s: float, g: float = 9.81) -> np.ndarray:
    """L(jw) of the horizontal loop (module docstring) at the frequencies w (rad/s)."""
    jw = 1j * w
    lag = resp.bandwidth_rad_s / (jw + resp.bandwidth_rad_s)
    return g * (kd * jw + kp) * np.exp(-jw * (resp.delay_s + dt_s / 2)) * lag / jw ** 2


def margins(kp: float, kd: float, resp: AttitudeResponse, dt_s: float, g: float = 9.81) -> LoopMargins:
    """Phase margin at the (first) gain crossover of L."""
    w = np.logspace(-2, math.log10(math.pi / dt_s), 4000)
    mag = np.abs(open_loop(w, kp, kd, resp, dt_s, g))
    idx = np.nonzero(mag < 1.0)[0]
    if len(idx) == 0:
        return LoopMargins(-180.0, float(w[-1]))
    i = int(idx[0])
    def gain_minus_1(x: float) -> float:
        return float(abs(open_loop(np.array([x]), kp, kd, resp, dt_s, g)[0]) - 1.0)

    wc = float(brentq(gain_minus_1, w[max(i - 1, 0)], w[i])) if i > 0 else float(w[0])
    # unwrapped from low frequency, where L is a double integrator (-180 deg) plus the PD's lead
    ph = np.unwrap(np.angle(open_loop(np.linspace(1e-3, wc, 2000), kp, kd, resp, dt_s, g)))[-1]
    return LoopMargins(float(math.degrees(ph) + 180.0), wc)


@dataclass(frozen=True)
class ChosenGains:
    """What :func:`choose_gains` picked, and the margin it keeps."""

    kp_xy: float
    kd_xy: float
    schedule_s_max: float
    qfilter_hz: float
    lead_samples: tuple[int, int, int, int, int]
    margins: LoopMargins
    response: AttitudeResponse

    def describe(self) -> str:
        m = self.margins
        return (f"xy Kp {self.kp_xy:.3f}, Kd {self.kd_xy:.3f} (x SPD multiplier up to {self.schedule_s_max:g}): "
                f"phase margin {m.phase_margin_deg:.1f} deg at {m.crossover_rad_s / (2 * math.pi):.2f} Hz; "
                f"Q-filter {self.qfilter_hz:g} Hz; leads {list(self.lead_samples)}")


def choose_gains(resp: AttitudeResponse, dt_s: float, phase_margin_deg: float = 45.0, kp_over_kd: float = 1.0,
                 kd_max: float = 2.0, s_max: float = 3.0, base_leads: tuple[int, ...] = (1, 2, 2, 2, 2),
                 qfilter_max_hz: float = 10.0) -> ChosenGains:
    """Kd (<= kd_max) such that s_cap Kd keeps the phase margin; the multiplier is capped to 1 when
    the delay is more than one period (the vehicle is not ours: no room for a tripled gain)."""
    cap = s_max if resp.delay_s <= 1.5 * dt_s else 1.0

    # the margin rises with Kd (the PD's lead grows with the crossover), peaks, then falls with the
    # delay: take the largest Kd on the falling side that keeps the target, else the peak
    grid = np.logspace(-2, math.log10(kd_max), 120)
    pms = np.array([margins(cap * kp_over_kd * k, cap * k, resp, dt_s).phase_margin_deg for k in grid])
    ok = np.nonzero(pms >= phase_margin_deg)[0]
    if len(ok) == 0:
        raise ValueError(f"no Kd <= {kd_max:g} keeps {phase_margin_deg:g} deg of phase margin with {resp.describe()} "
                         f"(best {pms.max():.1f} deg at Kd {grid[int(np.argmax(pms))]:.3f})")
    j = int(ok[-1])
    if j + 1 < len(grid):
        def excess_deg(k: float) -> float:
            return margins(cap * kp_over_kd * k, cap * k, resp, dt_s).phase_margin_deg - phase_margin_deg

        kd = float(brentq(excess_deg, grid[j], grid[j + 1], xtol=1e-4))
    else:
        kd = float(grid[j])
    m = margins(cap * kp_over_kd * kd, cap * kd, resp, dt_s)
    extra = int(round((resp.delay_s - dt_s) / dt_s))         # beyond the one period every sampled link has
    l1, lx, ly, ldx, ldy = (int(b) + max(0, extra) for b in base_leads)
    q = min(qfilter_max_hz, max(1.0, round(2.0 * m.crossover_rad_s / (2 * math.pi), 1)))
    return ChosenGains(kp_over_kd * kd, kd, cap, q, (l1, lx, ly, ldx, ldy), m, resp)


@dataclass(frozen=True)
class ZLoopBudget:
    """How much setpoint latency the z loop stands: the extra delay (s) at which it keeps ``phase_margin_deg``."""

    delay_s: float
    phase_margin_deg: float
    crossover_rad_s: float
    margin_without_delay_deg: float

    def describe(self) -> str:
        hz = self.crossover_rad_s / (2 * math.pi)
        return (f"{self.delay_s * 1e3:.0f} ms: beyond it the z loop has less than {self.phase_margin_deg:g} deg of "
                f"phase margin at {hz:.1f} Hz ({self.margin_without_delay_deg:.0f} deg with no latency)")


def z_delay_budget(kp_z: float, kd_z: float, dt_s: float, phase_margin_deg: float,
                   g: float = 9.81) -> ZLoopBudget:
    """The z channel's loop through the ground station: u1 = g (Kp_z e + Kd_z de) (quad_learner, eq. 4.79,
    sampled) acts on the acceleration at once (thrust does not go through the attitude loop), so

        L(jw) = g (Kd jw + Kp) e^(-jw (T/2 + d)) / (jw)^2,

    whose gain crosses 1 at w_c^2 = g sqrt(Kp^2 + Kd^2 w_c^2) whatever the delay d. Its phase margin is
    atan(Kd w_c / Kp) - w_c (T/2 + d); the d that leaves ``phase_margin_deg`` is returned (0 if none is left).
    Kp_z 12, Kd_z 3 (x g: 118 1/s^2, 29 1/s) cross over at 4.7 Hz with 82 deg: 30 deg is left at 26 ms of
    delay beyond the hold's half period, none at 43 ms. At x5 that is 5 and 9 ms of the ground station's own
    wall time (docs/real_autopilots.md)."""
    a, b = (g * kd_z) ** 2, (g * kp_z) ** 2
    wc = math.sqrt((a + math.sqrt(a * a + 4.0 * b)) / 2.0)
    lead = math.atan2(kd_z * wc, kp_z)
    delay = (lead - math.radians(phase_margin_deg)) / wc - dt_s / 2.0
    return ZLoopBudget(max(0.0, delay), phase_margin_deg, wc, math.degrees(lead - wc * dt_s / 2.0))
