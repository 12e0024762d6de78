"""[estimation] velocity_from_position: the velocity's slow part from the position (a complementary filter).

ArduCopter's EKF reports a vertical velocity 2-5 cm/s off the derivative of its own position while a
climb decelerates (session 4, docs/real_autopilots.md); the learner took that for a velocity error.
"""
from __future__ import annotations

import numpy as np
import pytest

from ilc_gcs.estimation.kalman import EstimatorSettings, StateEstimator

DT_S = 0.01


def takeoff(t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    s = t_s / 5.0
    return 2 + 10 * (10 * s**3 - 15 * s**4 + 6 * s**5), 2 * (30 * s**2 - 60 * s**3 + 30 * s**4)


def run(settings: EstimatorSettings, vel_error_m_s: np.ndarray) -> np.ndarray:
    est = StateEstimator(settings, DT_S)
    est.set_noise(None)
    est.begin(np.array([0.0, 0.0, 2.0]))
    t = np.arange(len(vel_error_m_s)) * DT_S
    p, v = takeoff(t)
    return np.array([est.update(np.array([0.0, 0.0, p[i]]), np.array([0.0, 0.0, v[i] + vel_error_m_s[i]]))[1]
                     for i in range(len(t))]) - np.column_stack([np.zeros_like(v), np.zeros_like(v), v])


def test_a_slow_velocity_error_is_taken_out_on_the_chosen_axis_only() -> None:
    t = np.arange(0, 5.0, DT_S)
    bump = -0.04 * np.exp(-((t - 2.8) / 0.5) ** 2)       # what ArduCopter's EKF does while the climb decelerates
    err = run(EstimatorSettings(velocity_from_position="z"), bump)
    assert np.max(np.abs(err[:, 2])) < 0.1 * np.max(np.abs(bump))            # 5.5 % at the default 5 Hz
    raw = run(EstimatorSettings(), bump)
    assert np.max(np.abs(raw[:, 2] - bump)) < 1e-12          # default: the reported velocity as it is


@pytest.mark.parametrize("kind", ["kalman", "none"])
def test_consistent_data_pass_unchanged_and_fast_motion_is_kept(kind: str) -> None:
    t = np.arange(0, 5.0, DT_S)
    err = run(EstimatorSettings(kind=kind, velocity_from_position="z"), np.zeros_like(t))
    assert np.max(np.abs(err)) < 1e-4                      # agreeing position and velocity: no change


@pytest.mark.parametrize("bad", ["w", "zz", "xq"])
def test_bad_axes_are_refused(bad: str) -> None:
    with pytest.raises(ValueError, match="velocity_from_position"):
        EstimatorSettings(velocity_from_position=bad)
    with pytest.raises(ValueError, match="velocity_crossover_hz"):
        EstimatorSettings(velocity_crossover_hz=0.0)


def test_crossover_per_axis_and_from_the_config(tmp_path) -> None:
    s = EstimatorSettings(velocity_from_position="xyz", velocity_crossover_hz=(2.0, 2.0, 5.0))
    assert s.crossovers_hz == (2.0, 2.0, 5.0) and s.velocity_axes == "xyz"
    assert EstimatorSettings(velocity_from_position="none").velocity_axes == ""
    with pytest.raises(ValueError, match="velocity_crossover_hz"):
        EstimatorSettings(velocity_crossover_hz=(2.0, -1.0, 5.0))
    from ilc_gcs.config import estimation_settings, load_config
    cfg = tmp_path / "c.toml"
    cfg.write_text('[estimation]\nvelocity_from_position = "z"\nvelocity_crossover_hz = [1, 2, 3]\n')
    est = estimation_settings(load_config(cfg))
    assert est.velocity_axes == "z" and est.crossovers_hz == (1.0, 2.0, 3.0)
