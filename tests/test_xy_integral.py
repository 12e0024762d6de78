"""The x-y integral (ilc_gcs/learning/xy_integral.py) on a sampled double integrator x'' = g (u + b): a constant
tilt bias b is removed, the start offset is not integrated, the clamp and the freeze at the tilt bound hold."""
from __future__ import annotations

import math

import numpy as np
import pytest

from ilc_gcs.learning.xy_integral import XyIntegral, XyIntegralSettings, at_tilt_bound

G = 9.80665
DT = 0.01
KP, KD = 0.125, 0.25            # the px4 profile's Kp_xy, Kd_xy (normalized input per m, per m/s)
ZERO = 0.46                     # crossover / 5 (0.37 Hz)


def fly(settings: XyIntegralSettings, bias: float, e0: float = 0.0, duration_s: float = 20.0,
        lim: float = 0.95) -> tuple[np.ndarray, XyIntegral]:
    """x (m) on the grid: the reference is 0, e = -x; u = Kp e + Kd de + u_I, bounded to lim."""
    t = np.arange(int(round(duration_s / DT)) + 1) * DT
    integ = XyIntegral(settings, t, G)
    integ.begin((KP, KP), (KD, KD))
    x, v = np.array([-e0, -e0]), np.zeros(2)
    xs = np.zeros(len(t))
    for i in range(len(t)):
        e, de = -x, -v
        u = KP * e + KD * de + integ.contribution(i, e, de)
        used = np.clip(u, -lim, lim)
        integ.integrate(at_tilt_bound((float(u[0]), float(u[1])), (float(used[0]), float(used[1]))))
        a = G * (used + bias)
        x, v = x + v * DT + 0.5 * a * DT * DT, v + a * DT
        xs[i] = x[0]
    return xs, integ


def test_a_constant_tilt_bias_is_removed_within_fifteen_seconds() -> None:
    bias = math.sin(math.radians(1.5))              # 1.5 deg of attitude-estimate bias
    off, _ = fly(XyIntegralSettings(), bias)
    on, _ = fly(XyIntegralSettings(zero_rad_s=ZERO), bias)
    t = np.arange(len(on)) * DT
    standing = bias / KP                            # the PD's standing error: 0.21 m
    assert abs(off[-1]) == pytest.approx(standing, rel=0.02)
    assert np.max(np.abs(on[t >= 15.0])) < 0.05 * standing
    # within one 5 s iteration: the PD reaches 0.95 of its standing error, the integral holds the peak to 0.64
    assert np.max(np.abs(off[t <= 5.0])) > 0.9 * standing
    assert np.max(np.abs(on[t <= 5.0])) < 0.7 * standing
    assert abs(on[t <= 5.0][-1]) < 0.45 * standing


def test_off_adds_nothing() -> None:
    integ = XyIntegral(XyIntegralSettings(), np.arange(10) * DT, G)
    integ.begin((KP, KP), (KD, KD))
    assert not integ.settings.enabled
    assert np.all(integ.contribution(0, np.array([1.0, -1.0]), np.zeros(2)) == 0.0)
    integ.integrate(False)
    assert np.all(integ.term() == 0.0)


def test_the_start_offset_is_not_integrated() -> None:
    pd, _ = fly(XyIntegralSettings(), 0.0, e0=0.5, duration_s=10.0)
    on, integ = fly(XyIntegralSettings(zero_rad_s=ZERO), 0.0, e0=0.5, duration_s=10.0)
    assert np.max(np.abs(on - pd)) < 0.02           # the PD's own recovery, within 2 cm
    assert np.max(np.abs(integ.term())) < 0.002


def test_the_integral_is_clamped_and_frozen_at_the_tilt_bound() -> None:
    settings = XyIntegralSettings(zero_rad_s=ZERO, max_tilt_deg=4.0)
    t = np.arange(2001) * DT
    integ = XyIntegral(settings, t, G)
    integ.begin((KP, KP), (KD, KD))
    integ.contribution(0, np.zeros(2), np.zeros(2))     # no start offset
    integ.integrate(False)
    for i in range(1, 2001):                            # a 10 m error held for 20 s
        integ.contribution(i, np.array([10.0, -10.0]), np.zeros(2))
        integ.integrate(False)
    assert np.allclose(integ.term(), [settings.max_u, -settings.max_u])
    before = integ.term().copy()
    for i in range(1, 500):                             # at the bound: frozen, even against the error's sign
        integ.contribution(i, np.array([-10.0, 10.0]), np.zeros(2))
        integ.integrate(True)
    assert np.all(integ.term() == before)
    assert integ.frozen_samples == 499
    # a tilt bound below the clamp: the integral does not wind up beyond what the bound lets through
    bias = math.sin(math.radians(3.0))
    xs, integ = fly(XyIntegralSettings(zero_rad_s=ZERO, max_tilt_deg=10.0), bias, duration_s=20.0, lim=0.03)
    assert integ.frozen_samples > 0
    assert np.max(np.abs(integ.term())) < 0.03 + KP * np.max(np.abs(xs)) + 0.01


def test_settings_are_checked() -> None:
    with pytest.raises(ValueError):
        XyIntegralSettings(zero_rad_s=-1.0)
    with pytest.raises(ValueError):
        XyIntegralSettings(max_tilt_deg=0.0)
    assert XyIntegralSettings(zero_rad_s=0.2).phase_cost_deg(1.0) == pytest.approx(math.degrees(math.atan(0.2)))
