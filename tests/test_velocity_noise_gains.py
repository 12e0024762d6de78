"""The x-y position gains and the Q-filter under velocity noise (LearnerConfig ``velocity_noise_kp_xy_scale``,
``velocity_noise_qfilter_hz``): the learner's rules and the tuned profiles' exemption, in process. The flights
they were measured on are tests/test_robustness.py's and scripts/bench_robustness.py's (noise+velocity)."""
from __future__ import annotations

import numpy as np
import pytest

from ilc_gcs.config import GcsConfig
from ilc_gcs.fly.tuning import tune
from ilc_gcs.learning.gains import velocity_noise_kp_on
from ilc_gcs.learning.quad_learner import LearnerConfig, QuadLearner
from ilc_gcs.missions.thesis import get_mission
from ilc_gcs.report.observers import IterationObserver
from ilc_gcs.vehicles.gains import PROFILE_RESPONSES
from protocol.frames import thesis_to_ned_position
from protocol.summary import summarize
from protocol.types import VehicleState


def _state(t_s: float, pos_m: np.ndarray, vel_m_s: np.ndarray) -> VehicleState:
    n, e, d = thesis_to_ned_position(np.asarray(pos_m, dtype=float))
    vn, ve, vd = thesis_to_ned_position(np.asarray(vel_m_s, dtype=float))
    return VehicleState(t_s, n, e, d, vn, ve, vd, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def _hover_noisy(learner: QuadLearner, pos_noise_m: float, vel_noise_m_s: float, seed: int = 5) -> None:
    """One iteration of measurements on the reference with white noise; the learner's next iteration begun."""
    rng = np.random.default_rng(seed)
    d = learner.desired
    learner.begin_iteration()
    for i, t in enumerate(learner.grid_t_s):
        learner.setpoint(i, _state(float(t), d.pos_m[i] + rng.normal(0.0, pos_noise_m, 3),
                                   d.vel_m_s[i] + rng.normal(0.0, vel_noise_m_s, 3)))
    learner.end_iteration(0.0)
    learner.begin_iteration()


def test_only_the_x_y_position_gains_scale() -> None:
    kp_on = (117.7, 2.0, 2.5, 2.0, 2.5)            # u1 (g Kp_z), ux, uy, dux, duy
    assert velocity_noise_kp_on(kp_on, 3.0) == pytest.approx((117.7, 6.0, 7.5, 6.0, 7.5))
    assert velocity_noise_kp_on(kp_on, 1.0) == kp_on


def test_velocity_noise_stiffens_x_y_from_the_next_iteration_and_says_so_once() -> None:
    """1 cm/s of velocity noise (and 5 mm of position noise) in iteration 1: iteration 2 flies Kp_x, Kp_y x3
    (the configured gains in iteration 1, when the noise was not yet known), z and the damping unchanged, and one
    line says what and why."""
    learner = QuadLearner(get_mission("takeoff"))
    configured_kp, configured_kd = learner.law.gains.kp_on, learner.law.gains.kd_on
    _hover_noisy(learner, 0.005, 0.01)
    assert learner.estimator.velocity_noisy
    assert learner.law.gains.kp_on == pytest.approx(velocity_noise_kp_on(configured_kp, 3.0))
    assert learner.law.gains.kd_on == configured_kd
    assert learner.stiff_note is not None
    assert "x-y position gains x3 from iteration 2" in learner.stiff_note
    assert "Kp_x, Kp_y 6 1/s^2, Q-filter 4 Hz" in learner.stiff_note


@pytest.mark.parametrize("pos_noise_m, vel_noise_m_s, scale", [
    (0.005, 0.0, 3.0),              # position noise alone: the velocity is exact, the gains stay
    (0.005, 0.01, 1.0)])            # velocity noise with the rule off
def test_gains_stay_as_configured_without_velocity_noise_or_with_scale_1(pos_noise_m: float, vel_noise_m_s: float,
                                                                        scale: float) -> None:
    learner = QuadLearner(get_mission("takeoff"), LearnerConfig(velocity_noise_kp_xy_scale=scale))
    configured = learner.law.gains.kp_on
    _hover_noisy(learner, pos_noise_m, vel_noise_m_s)
    assert learner.estimator.filtering
    assert learner.law.gains.kp_on == configured and learner.stiff_note is None


@pytest.mark.parametrize("configured_hz, vel_noise_m_s, rule_hz, expected_hz", [
    (10.0, 0.01, 4.0, 4.0),         # velocity noise: lowered to the rule's cutoff
    (10.0, 0.0, 4.0, 10.0),         # position noise alone: unchanged
    (2.0, 0.01, 4.0, 2.0),          # never raised (a tuned profile's 1.0-1.2 Hz stays)
    (10.0, 0.01, 0.0, 10.0)])       # the rule off
def test_velocity_noise_lowers_the_q_filter_from_the_next_iteration(configured_hz: float, vel_noise_m_s: float,
                                                                   rule_hz: float, expected_hz: float) -> None:
    learner = QuadLearner(get_mission("takeoff"), LearnerConfig(qfilter_hz=configured_hz,
                                                                velocity_noise_qfilter_hz=rule_hz))
    _hover_noisy(learner, 0.005, vel_noise_m_s)
    q = learner.law.config.qfilter
    assert q is not None and q.cutoff_hz == expected_hz


def test_a_cutoff_at_or_above_nyquist_is_not_applied() -> None:
    """A 6 Hz learner without a Q-filter: 4 Hz is beyond its 3 Hz Nyquist, so velocity noise leaves it unfiltered
    instead of failing the run."""
    learner = QuadLearner(get_mission("takeoff"), LearnerConfig(control_rate_hz=6.0, qfilter_hz=None))
    _hover_noisy(learner, 0.005, 0.01)
    assert learner.estimator.velocity_noisy and learner.law.config.qfilter is None


def test_tuned_profiles_keep_their_phase_margin_gains_unless_the_config_says() -> None:
    """px4 and ardupilot choose Kp_xy for a phase margin against their attitude delay: x3 would spend it."""
    for name in ("px4", "ardupilot"):
        tuned, _ = tune(LearnerConfig(), GcsConfig(), PROFILE_RESPONSES[name], lambda s: None, name)
        assert tuned.velocity_noise_kp_xy_scale == 1.0
    cfg = GcsConfig(sections={"learner": {"velocity_noise_kp_xy_scale": 2.0}})
    kept, _ = tune(LearnerConfig(velocity_noise_kp_xy_scale=2.0), cfg, PROFILE_RESPONSES["px4"], lambda s: None,
                   "px4")
    assert kept.velocity_noise_kp_xy_scale == 2.0


def test_bad_scale_is_rejected() -> None:
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="velocity_noise_kp_xy_scale"):
            LearnerConfig(velocity_noise_kp_xy_scale=bad)
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="velocity_noise_qfilter_hz"):
            LearnerConfig(velocity_noise_qfilter_hz=bad)


def test_the_observer_prints_each_kind_of_note_once() -> None:
    printed: list[str] = []
    obs = IterationObserver(np.zeros((3, 3)), 10.0, printed.append)
    for k, notes in enumerate(((None, None), ("repeat 0.8", None), ("repeat 0.9", "stiff"), (None, "stiff")), 1):
        obs.annotate(summarize(k, np.zeros((3, 3)), np.zeros((3, 3)), 0.02, 0.1), t0_ms=1000 * k, notes=notes)
    assert printed == ["repeat 0.8", "stiff"]
