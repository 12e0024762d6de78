"""Plant-side attitude learning (eq. 4.78 on u2..u4) flown on the physical plant."""
from __future__ import annotations

import numpy as np

from ilc_gcs.learning.attitude_learner import AttitudeLearner
from sitl_plant.disturbances import make_disturbance
from sitl_plant.inner_loop import AttitudeControlledPlant, AttitudeSetpoint
from sitl_plant.params import OS4


def _fly(learner: AttitudeLearner | None, iterations: int) -> list[float]:
    plant = AttitudeControlledPlant(OS4, physics_rate_hz=1000.0, disturbance=make_disturbance("repetitive"))
    worst = []
    for _ in range(iterations):
        plant.reset(pos_ned_m=(0.0, 0.0, -10.0))
        if learner:
            learner.begin_iteration()
        peak = 0.0
        for i in range(201):
            e_ang = -plant.euler_rad                 # desired attitude: level, yaw 0
            e_rate = -plant.euler_rates_rad_s
            ff = learner.step(i, e_ang, e_rate) if learner else np.zeros(3)
            peak = max(peak, float(np.max(np.abs(plant.euler_rad[:2]))))
            plant.advance(AttitudeSetpoint(thrust_n=OS4.mass_kg * OS4.gravity_m_s2, stored_u=tuple(ff)), 10)
        if learner:
            assert learner.end_iteration()
        worst.append(peak)
    return worst


def test_attitude_learning_rejects_the_repetitive_disturbance():
    learner = AttitudeLearner(2.0, 100.0, kp=(5.0, 5.0, 500.0), kd=(7.5, 7.5, 750.0))
    learned = _fly(learner, 6)
    plain = _fly(None, 1)[0]
    assert abs(learned[0] - plain) < 1e-9      # iteration 1 is feedback only: nothing stored yet
    assert learned[-1] < 0.2 * learned[0]
    assert learner.memory.k == 6


def test_a_short_run_updates_only_the_samples_it_reached():
    learner = AttitudeLearner(1.0, 100.0, kp=(5.0, 5.0, 500.0), kd=(7.5, 7.5, 750.0), qfilter_hz=None)
    learner.begin_iteration()
    for i in range(50):
        learner.step(i, np.ones(3), np.zeros(3))
    assert learner.end_iteration()
    u = learner.memory.u
    assert learner.memory.k == 1
    assert np.allclose(u[:50], [5.0, 5.0, 500.0]) and np.all(u[50:] == 0.0)


def test_a_run_that_recorded_nothing_is_dropped():
    learner = AttitudeLearner(1.0, 100.0, kp=(5.0, 5.0, 500.0), kd=(7.5, 7.5, 750.0))
    learner.begin_iteration()
    assert not learner.end_iteration()
    assert learner.memory.k == 0


def test_a_gap_in_the_run_keeps_the_stored_values_there():
    # e.g. a failsafe hold in the middle: the plant records nothing for a while, then resumes
    learner = AttitudeLearner(1.0, 100.0, kp=(5.0, 5.0, 500.0), kd=(7.5, 7.5, 750.0), qfilter_hz=None)
    learner.begin_iteration()
    for i in list(range(0, 20)) + list(range(60, 101)):
        learner.step(i, np.ones(3), np.zeros(3))
    assert learner.end_iteration()
    u = learner.memory.u
    assert np.allclose(u[:20], [5.0, 5.0, 500.0]) and np.all(u[20:60] == 0.0) and np.allclose(u[60:], [5.0, 5.0, 500.0])


def test_a_discarded_iteration_leaves_the_memory_untouched():
    learner = AttitudeLearner(1.0, 100.0, kp=(5.0, 5.0, 500.0), kd=(7.5, 7.5, 750.0))
    learner.begin_iteration()
    for i in range(101):
        learner.step(i, np.ones(3), np.zeros(3))
    learner.discard_iteration()
    assert not learner.end_iteration()
    assert learner.memory.k == 0 and np.all(learner.memory.u == 0.0)


def test_step_tracking_wraps_the_yaw_error():
    learner = AttitudeLearner(1.0, 100.0, kp=(5.0, 5.0, 500.0), kd=(7.5, 7.5, 750.0), qfilter_hz=None)
    learner.begin_iteration()
    learner.step_tracking(0, np.array([0.0, 0.0, 3.1]), np.zeros(3), np.array([0.0, 0.0, -3.1]), np.zeros(3))
    for i in range(1, 101):
        learner.step(i, np.zeros(3), np.zeros(3))
    learner.end_iteration()
    assert abs(learner.memory.u[0, 2] - 500.0 * (6.2 - 2 * np.pi)) < 1e-9     # -0.083 rad, not +6.2
