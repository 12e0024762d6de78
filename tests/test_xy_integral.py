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


def test_the_config_key_reaches_the_learner_and_the_tuning_says_its_cost(tmp_path) -> None:
    import argparse

    from ilc_gcs.config import GcsConfig, load_config
    from ilc_gcs.fly.command import _learner_config
    from ilc_gcs.fly.tuning import tune
    from ilc_gcs.vehicles.gains import PROFILE_RESPONSES

    path = tmp_path / "int.toml"
    path.write_text("[gains]\nxy_integral_zero_rad_s = 0.46\nxy_integral_max_tilt_deg = 3.0\n")
    lcfg = _learner_config(argparse.Namespace(law=None), load_config(path), 20.0)
    assert lcfg.xy_integral == XyIntegralSettings(zero_rad_s=0.46, max_tilt_deg=3.0)
    said: list[str] = []
    tuned, chosen = tune(lcfg, load_config(path), PROFILE_RESPONSES["px4"], said.append, "px4")
    assert tuned.xy_integral.zero_rad_s == 0.46
    cost = math.degrees(math.atan2(0.46, chosen.margins.crossover_rad_s))
    assert any("x-y integral" in s and f"({cost:.1f} deg less)" in s for s in said)
    default, _ = tune(_learner_config(argparse.Namespace(law=None), GcsConfig(), 20.0), GcsConfig(),
                      PROFILE_RESPONSES["px4"], said.append, "px4")
    assert not default.xy_integral.enabled            # no profile turns it on (session 11: not adopted)


def test_the_learner_adds_the_integral_to_u_x_and_u_y() -> None:
    """A constant x-y offset from sample 1 on (none at sample 0): with the integral the tilt command grows."""
    from ilc_gcs.learning.quad_learner import LearnerConfig, QuadLearner
    from ilc_gcs.missions import get_mission
    from protocol.types import VehicleState

    def commands(settings: XyIntegralSettings) -> np.ndarray:
        learner = QuadLearner(get_mission("takeoff"), LearnerConfig(xy_integral=settings))
        learner.begin_iteration()
        des = learner.desired
        out = []
        for i in range(200):
            n, e, d = des.pos_m[i, 0], des.pos_m[i, 1], -des.pos_m[i, 2]
            off = 0.0 if i == 0 else 0.2            # 0.2 m south and west of the reference
            state = VehicleState(i * 0.01, n - off, e - off, d, *des.vel_m_s[i, 0:2], -des.vel_m_s[i, 2],
                                 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            sp = learner.setpoint(i, state)
            out.append((sp.roll_rad, sp.pitch_rad))
        return np.array(out)

    off = commands(XyIntegralSettings())
    on = commands(XyIntegralSettings(zero_rad_s=0.05))
    assert np.array_equal(off[:2], on[:2])          # nothing integrated yet at samples 0, 1
    growth = np.abs(np.sin(on[-1])) - np.abs(np.sin(off[-1]))     # in u (sine of the tilt; roll 0 measured)
    ki = 0.05 * 2.0                                 # zero x the learner's default Kp_xy
    assert growth == pytest.approx(ki * 0.2 * 1.98, rel=0.05)   # Ki x 0.2 m x 1.98 s (the free response ~ 0)
    clamped = commands(XyIntegralSettings(zero_rad_s=0.5, max_tilt_deg=2.0))
    assert np.abs(np.sin(clamped[-1])) - np.abs(np.sin(off[-1])) == pytest.approx(math.sin(math.radians(2.0)))
