"""learning/start_offset.py: the feedback that answered an iteration's start offset is not stored (an initial
condition is not a repeating error). Measured before it (session 9, px4 profile, real time through a delayed
link): e_z(0) +1.2..+3.2 mm in every iteration, u1(0) 10.2 -> 16.8 m/s^2 over 10 iterations, z growing."""
from __future__ import annotations

import numpy as np
import pytest

from ilc_gcs.learning.quad_learner import LearnerConfig, QuadLearner
from ilc_gcs.learning.start_offset import free_response, start_offset_feedback
from ilc_gcs.missions.thesis import get_mission
from protocol.frames import thesis_to_ned_position
from protocol.types import VehicleState


@pytest.mark.parametrize("kp, kd", [(117.72, 29.43), (1.226, 2.45), (4.0, 4.0), (25.0, 2.0)])
def test_free_response_solves_the_closed_loop_from_the_offset(kp: float, kd: float) -> None:
    t = np.arange(500) * 0.01
    phi, dphi = free_response(0.0025, -0.01, kp, kd, t)
    assert phi[0] == pytest.approx(0.0025) and dphi[0] == pytest.approx(-0.01)
    ddphi = np.gradient(dphi, t)
    resid = ddphi[1:-1] + kp * phi[1:-1] + kd * dphi[1:-1]
    assert np.abs(resid).max() < 0.05 * (kp * 0.0025 + kd * 0.01)   # the ODE, to the central difference's error
    assert np.allclose(np.gradient(phi, t)[1:-1], dphi[1:-1], atol=0.05 * np.abs(dphi).max())
    assert abs(phi[-1]) < 0.1 * 0.0025                                  # it decays


def test_no_offset_no_correction() -> None:
    t = np.arange(100) * 0.01
    out = start_offset_feedback(np.zeros(3), np.zeros(3), np.array([117.7, 0.125, 0.125]),
                                np.array([29.4, 0.25, 0.25]), np.array([1.0, 9.81, 9.81]), t)
    assert not out.any()


def _fly_offset_decay(rectify: bool, e0_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One take-off iteration whose z error is exactly the online loop's free decay of a start offset e0; the
    stored u1 before and after, and the online z feedback s (Kp phi + Kd phi') that the decay drew."""
    cfg = LearnerConfig(qfilter_hz=None, law="pd_on", rectify_start_offset=rectify)
    learner = QuadLearner(get_mission("takeoff"), cfg)
    before = learner.memory.channel("u1").copy()
    d, t = learner.desired, learner.grid_t_s
    learner.begin_iteration()
    s = learner._law.factor
    kp, kd = s * np.asarray(learner._law.gains.kp_on)[0], s * np.asarray(learner._law.gains.kd_on)[0]
    phi, dphi = free_response(e0_m, 0.0, kp, kd, t)
    for i, ti in enumerate(t):
        pos = d.pos_m[i] - np.array([0.0, 0.0, phi[i]])        # e = desired - measured
        vel = d.vel_m_s[i] - np.array([0.0, 0.0, dphi[i]])
        n, e, dn = thesis_to_ned_position(pos)
        vn, ve, vd = thesis_to_ned_position(vel)
        learner.setpoint(i, VehicleState(float(ti), n, e, dn, vn, ve, vd, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    learner.end_iteration(0.0)
    return before, learner.memory.channel("u1").copy(), kp * phi + kd * dphi


def test_an_iteration_whose_error_is_the_start_offset_alone_stores_nothing() -> None:
    before, after, _ = _fly_offset_decay(True, 0.0025)
    assert np.abs(after - before).max() < 1e-9


def test_without_rectification_the_start_offset_is_learned_as_thrust_at_the_start() -> None:
    before, after, feedback = _fly_offset_decay(False, 0.0025)
    lead = LearnerConfig().leads[0]
    assert after[0] - before[0] == pytest.approx(feedback[lead], rel=1e-6)     # row 0 stores the feedback at t_L
    assert after[0] - before[0] > 0.2                       # m/s^2: what the next iteration would fly at t = 0
