"""The learner's estimation (ilc_gcs.estimation): noise from the data, the online Kalman filter and
the iteration-domain gain, on synthetic signals whose truth is known."""
from __future__ import annotations

import numpy as np
import pytest

from ilc_gcs.estimation import (
    EstimatorSettings,
    IterationEstimator,
    IterationSettings,
    NoiseMeter,
    RepeatMeter,
    RepeatSettings,
    StateEstimator,
)
from ilc_gcs.estimation.kalman import AxisKalman, accel_command_thesis

DT = 0.01


def _flight(n: int = 500) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A smooth climb and sideways acceleration: true position, velocity, commanded acceleration."""
    t = np.arange(n) * DT
    a = np.column_stack([np.sin(t), 0.5 * np.cos(2 * t), 2.0 * np.sin(0.5 * t)])
    v = np.vstack([np.zeros((1, 3)), np.cumsum(a[:-1] * DT, axis=0)])
    p = np.vstack([np.zeros((1, 3)), np.cumsum(v[:-1] * DT + 0.5 * a[:-1] * DT * DT, axis=0)])
    return p, v, a


@pytest.mark.parametrize("sp, sv", [(0.005, 0.0), (0.002, 0.01), (0.0, 0.0)])
def test_noise_meter_finds_the_noise_level(sp: float, sv: float) -> None:
    p, v, a = _flight()
    rng = np.random.default_rng(3)
    meter = NoiseMeter(DT, len(p))
    for i in range(len(p)):
        meter.add(p[i] + rng.normal(0, sp, 3), v[i] + rng.normal(0, sv, 3), a[i])
    est = meter.estimate()
    assert est is not None
    for got in est.position_m:
        assert got == pytest.approx(sp, rel=0.15, abs=1e-5)
    for got in est.velocity_m_s:
        assert got == pytest.approx(sv, rel=0.15, abs=1e-5)


def test_estimator_passes_clean_measurements_through() -> None:
    est = StateEstimator(EstimatorSettings(), DT)
    meter = NoiseMeter(DT, 10)
    est.set_noise(meter.estimate())               # no estimate yet: raw
    assert not est.filtering
    p, v = np.array([1.0, 2.0, 3.0]), np.array([0.1, 0.2, 0.3])
    out_p, out_v = est.update(p, v)
    assert np.array_equal(out_p, p) and np.array_equal(out_v, v)


def test_kalman_filter_removes_most_position_noise() -> None:
    p, v, a = _flight(2000)
    rng = np.random.default_rng(5)
    est = StateEstimator(EstimatorSettings(position_noise_m=0.005, velocity_noise_m_s=0.0005), DT)
    est.set_noise(None)
    assert est.filtering
    est.begin(p[0])
    errs = []
    for i in range(len(p)):
        ph, _ = est.update(p[i] + rng.normal(0, 0.005, 3), v[i] + rng.normal(0, 0.0005, 3))
        est.command(a[i])
        errs.append(ph - p[i])
    rms = np.sqrt(np.mean(np.square(errs[100:]), axis=0))
    assert np.all(rms < 0.005 / 5), rms          # the raw samples are 5 mm off; the estimate < 1 mm


def test_axis_gain_is_the_riccati_steady_state() -> None:
    ax = AxisKalman(DT, 0.005, 0.01, 0.5, 0.1)
    assert ax.K.shape == (3, 2) and np.all(np.isfinite(ax.K))
    assert 0 < ax.K[0, 0] < 1 and 0 < ax.K[1, 1] < 1


def test_accel_command_is_eq_3_7() -> None:
    g = 9.81
    assert accel_command_thesis(g, 0.0, 0.0, 0.0, g) == pytest.approx([0.0, 0.0, 0.0], abs=1e-12)
    east = accel_command_thesis(g, 0.1, 0.0, 0.0, g)          # roll right: east
    assert east[1] == pytest.approx(g * np.sin(0.1)) and east[0] == pytest.approx(0.0, abs=1e-12)
    south = accel_command_thesis(g, 0.0, 0.1, 0.0, g)         # nose up: south (thesis X < 0)
    assert south[0] == pytest.approx(-g * np.sin(0.1))


def test_iteration_gain_is_one_without_noise_and_falls_to_the_floor_on_noise() -> None:
    n, m = 200, 2
    u_ref = np.zeros((n, m))
    est = IterationEstimator(IterationSettings(min_learning_gain=0.1), u_ref)
    rng = np.random.default_rng(1)
    big = np.outer(np.sin(np.linspace(0, 3, n)), [1.0, 1.0])
    c = est.blend(u_ref, big, np.zeros(m))
    assert np.array_equal(c, big)                  # R = 0: exactly the plain law's table
    noise = rng.normal(0, 1.0, (n, m))
    est.blend(big, big + noise, np.full(m, 1.0))   # innovation is all noise: S ~ R
    assert np.all(est.last_gains <= 0.2)
    est.blend(big, big + 10 * noise, np.full(m, 1.0))
    assert np.all(est.last_gains > 0.95)           # S >> R: a repeating error is learned at full gain


def test_forgetting_pulls_back_to_the_reference() -> None:
    u_ref = np.ones((50, 1))
    est = IterationEstimator(IterationSettings(learning_gain=1.0, forgetting=0.5), u_ref)
    out = est.blend(np.full((50, 1), 3.0), np.full((50, 1), 3.0), np.zeros(1))
    assert np.allclose(out, 2.0)


@pytest.mark.parametrize("kw", [{"learning_gain": 0.0}, {"min_learning_gain": 1.5}, {"forgetting": 1.0}])
def test_iteration_settings_are_checked(kw: dict) -> None:
    with pytest.raises(ValueError):
        IterationSettings(**kw)


@pytest.mark.parametrize("kw", [{"kind": "ekf"}, {"noise_floor_m": -1.0}, {"position_noise_m": float("nan")}])
def test_estimator_settings_are_checked(kw: dict) -> None:
    with pytest.raises(ValueError):
        EstimatorSettings(**kw)


def test_repeat_meter_tells_a_repeating_disturbance_from_one_that_does_not() -> None:
    """nu ~ 0 for the same unexplained acceleration every iteration (plus white noise, which the
    zero-phase low-pass removes), ~ 1 for independent realizations."""
    n, rate = 500, 100.0
    t = np.arange(n) / rate
    rng = np.random.default_rng(3)
    same = np.column_stack([np.sin(2 * np.pi * t), np.cos(2 * np.pi * t), 1.0 + 2.0 * np.sin(2 * np.pi * t)])
    meter = RepeatMeter(RepeatSettings(), rate)
    assert meter.add(same + rng.normal(0, 0.05, (n, 3))) is None and meter.repeating
    assert meter.add(same + rng.normal(0, 0.05, (n, 3))) < 0.01 and meter.repeating
    knots = lambda: np.interp(t, np.arange(0, 5.1, 0.05), rng.uniform(-1, 1, 102))   # noqa: E731
    other = RepeatMeter(RepeatSettings(), rate)
    for _ in range(2):
        other.add(np.column_stack([knots(), knots(), knots()]))
    assert other.ratio is not None and other.ratio > 0.5 and not other.repeating


def test_blend_gain_is_capped_when_the_disturbance_does_not_repeat() -> None:
    u_ref = np.zeros((50, 1))
    est = IterationEstimator(IterationSettings(), u_ref)
    out = est.blend(u_ref, np.ones((50, 1)), np.zeros(1), max_gain=0.5)
    assert np.allclose(out, 0.5)


@pytest.mark.parametrize("kw", [{"tolerance": 0.0}, {"cutoff_hz": -1.0}, {"schedule_s_max": 0.0},
                                {"learning_gain": 1.5}])
def test_repeat_settings_are_checked(kw: dict) -> None:
    with pytest.raises(ValueError):
        RepeatSettings(**kw)
