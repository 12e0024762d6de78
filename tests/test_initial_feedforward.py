"""Iteration 1's feed-forward (learning/initial_feedforward.py): hover, or the reference's flat inputs."""
from __future__ import annotations

import math

import numpy as np
import pytest

from ilc_gcs.config import GcsConfig
from ilc_gcs.fly.tuning import tune
from ilc_gcs.learning.initial_feedforward import initial_table
from ilc_gcs.learning.quad_learner import LearnerConfig, QuadLearner
from ilc_gcs.learning.quad_outer import desired_attitude
from ilc_gcs.missions.thesis import get_mission
from ilc_gcs.vehicles.gains import PROFILE_RESPONSES
from protocol.frames import thesis_to_ned_position
from protocol.types import VehicleState

G = 9.81
MISSIONS = ("takeoff", "xy", "landing", "circle")


def test_hover_is_the_thesis_start_bit_for_bit() -> None:
    """The default: u1 = g everywhere, the other channels 0 (the thesis reproduction depends on it)."""
    learner = QuadLearner(get_mission("xy"))
    u = learner.memory.u
    assert learner.config.initial_feedforward == "hover"
    assert np.array_equal(u[:, 0], np.full(len(u), G)) and not u[:, 1:].any()
    assert np.array_equal(learner.iteration_estimator.u_ref, u)


@pytest.mark.parametrize("mission", MISSIONS)
def test_reference_inputs_fly_the_reference_acceleration_through_eq_3_12(mission: str) -> None:
    """Forward through eqs. 4.81/4.82 (desired_attitude) and eq. 3.12's translation at psi = 0, the
    reference table gives back the reference's acceleration; du_x, du_y are the rates of u_x, u_y."""
    learner = QuadLearner(get_mission(mission), LearnerConfig(initial_feedforward="reference"))
    u, acc, dt = learner.memory.u, learner.desired.acc_m_s2, learner.config.dt_s
    back = np.zeros_like(acc)
    for i, (u1, ux, uy, dux, duy) in enumerate(u):
        att = desired_attitude(ux, uy, dux, duy, 0.0, 0.0)
        phi, theta = att.roll_rad, att.pitch_rad
        # the roll the vehicle has when eq. 4.82 divides by cos(phi): iterate once on the commanded roll
        att = desired_attitude(ux, uy, dux, duy, phi, 0.0)
        phi, theta = att.roll_rad, att.pitch_rad
        back[i] = (-math.sin(theta) * math.cos(phi) * u1, math.sin(phi) * u1, math.cos(phi) * math.cos(theta) * u1 - G)
    assert np.abs(back - acc).max() < 1e-9, np.abs(back - acc).max()
    for rate, value in ((3, 1), (4, 2)):
        assert np.allclose(u[1:-1, rate], (u[2:, value] - u[:-2, value]) / (2 * dt))
    if mission == "xy":
        assert np.abs(u[:, 1]).max() > 0.1 and np.abs(u[:, 2]).max() > 0.1      # it does tilt
    assert np.array_equal(learner.iteration_estimator.u_ref, u)                   # forgetting pulls back to it


def test_exact_vehicle_gets_the_reference_attitude_from_the_first_setpoint() -> None:
    """On the reference, iteration 1 already commands the reference's tilt (hover would command level)."""
    learner = QuadLearner(get_mission("xy"), LearnerConfig(initial_feedforward="reference", qfilter_hz=None))
    d = learner.desired
    i = int(np.argmax(np.abs(d.acc_m_s2[:, 1])))
    learner.begin_iteration()
    for j in range(i + 1):
        n, e, dn = thesis_to_ned_position(d.pos_m[j])
        vn, ve, vd = thesis_to_ned_position(d.vel_m_s[j])
        target = learner.setpoint(j, VehicleState(float(learner.grid_t_s[j]), n, e, dn, vn, ve, vd,
                                                  0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    assert target.roll_rad == pytest.approx(math.asin(learner.memory.u[i, 2]), abs=1e-9)
    assert abs(target.roll_rad) > math.radians(5)


def test_clipped_to_the_channel_bounds_and_bad_names_refused() -> None:
    acc = np.array([[30.0, 0.0, 0.0], [0.0, 0.0, 40.0]])
    table = initial_table("reference", acc, 0.01, G, (0.0, -0.5, -0.5, -1.0, -1.0), (20.0, 0.5, 0.5, 1.0, 1.0))
    assert table[:, 0].max() == 20.0 and table[:, 1].max() == 0.5 and np.abs(table[:, 3]).max() == 1.0
    with pytest.raises(ValueError, match="initial_feedforward must be one of hover, reference, horizontal"):
        LearnerConfig(initial_feedforward="zeros")
    with pytest.raises(ValueError, match="initial_feedforward"):
        initial_table("zeros", acc, 0.01, G, (0,) * 5, (1,) * 5)


def test_px4_profile_starts_from_the_reference_unless_the_config_says() -> None:
    said: list[str] = []
    px4, _ = tune(LearnerConfig(), GcsConfig(), PROFILE_RESPONSES["px4"], said.append, "px4")
    lag_s = PROFILE_RESPONSES["px4"].delay_s + 1.0 / PROFILE_RESPONSES["px4"].bandwidth_rad_s
    assert px4.initial_feedforward == "horizontal" and px4.initial_drag_1_s == 1.0
    assert px4.initial_tilt_advance_s == pytest.approx(lag_s)
    assert (f"iteration 1 feed-forward: horizontal, tilt {lag_s * 1e3:.0f} ms ahead, against a drag of 1 1/s"
            in said)
    ardu, _ = tune(LearnerConfig(), GcsConfig(), PROFILE_RESPONSES["ardupilot"], said.append, "ardupilot")
    assert ardu.initial_feedforward == "hover" and ardu.initial_tilt_advance_s == 0 and ardu.initial_drag_1_s == 0
    cfg = GcsConfig(sections={"learner": {"initial_drag_1_s": 0.4, "initial_tilt_advance_s": 0.1}})
    set_here, _ = tune(LearnerConfig(initial_drag_1_s=0.4, initial_tilt_advance_s=0.1), cfg,   # as the file set
                       PROFILE_RESPONSES["px4"], said.append, "px4")
    assert (set_here.initial_drag_1_s, set_here.initial_tilt_advance_s) == (0.4, 0.1)
    cfg = GcsConfig(sections={"learner": {"initial_feedforward": "hover"}})
    kept, _ = tune(LearnerConfig(), cfg, PROFILE_RESPONSES["px4"], said.append, "px4")
    assert kept.initial_feedforward == "hover"


def test_horizontal_is_the_reference_without_its_vertical_acceleration() -> None:
    """"horizontal": the same tilt, u1 only what holds height while tilted; hover on a pure climb."""
    xy = QuadLearner(get_mission("xy"), LearnerConfig(initial_feedforward="horizontal"))
    acc = xy.desired.acc_m_s2
    u = xy.memory.u
    assert np.allclose(u[:, 0], np.sqrt(G ** 2 + acc[:, 0] ** 2 + acc[:, 1] ** 2))
    assert np.allclose(u[:, 1] * u[:, 0], acc[:, 0]) and np.allclose(u[:, 2] * u[:, 0], acc[:, 1])
    climb = QuadLearner(get_mission("takeoff"), LearnerConfig(initial_feedforward="horizontal")).memory.u
    assert np.allclose(climb, QuadLearner(get_mission("takeoff")).memory.u)


def test_px4_profile_caps_the_iteration_gain_unless_the_config_says() -> None:
    said: list[str] = []
    px4, _ = tune(LearnerConfig(), GcsConfig(), PROFILE_RESPONSES["px4"], said.append, "px4")
    assert px4.max_learning_gain == 0.5 and any("at most 0.5" in s for s in said)
    ardu, _ = tune(LearnerConfig(), GcsConfig(), PROFILE_RESPONSES["ardupilot"], said.append, "ardupilot")
    assert ardu.max_learning_gain == 1.0                        # ArduCopter keeps its default
    cfg = GcsConfig(sections={"learner": {"max_learning_gain": 1.0}})
    kept, _ = tune(LearnerConfig(), cfg, PROFILE_RESPONSES["px4"], said.append, "px4")
    assert kept.max_learning_gain == 1.0


def test_drag_and_tilt_advance_shape_the_tilt_channels_only() -> None:
    """Against a linear drag c the table asks for a + c v (PX4 SIH: 1 1/s; at 3.75 m/s that is 3.75 m/s^2 more
    than the 10 m in 5 s move's own 2.3); with an advance the tilt channels are the reference's that much later,
    u1 stays where it was (thrust does not go through the attitude loop)."""
    mission = get_mission("xy")
    plain = QuadLearner(mission, LearnerConfig(initial_feedforward="horizontal"))
    dragged = QuadLearner(mission, LearnerConfig(initial_feedforward="horizontal", initial_drag_1_s=1.0))
    ref = plain.desired
    a = ref.acc_m_s2 + ref.vel_m_s
    u = dragged.memory.u
    assert np.allclose(u[:, 1] * u[:, 0], a[:, 0]) and np.allclose(u[:, 2] * u[:, 0], a[:, 1])
    mid = len(u) // 2                               # peak speed, no acceleration: the tilt is the drag's alone
    assert math.degrees(math.atan(u[mid, 1] * u[mid, 0] / G)) > 15 \
        > abs(math.degrees(math.atan(plain.memory.u[mid, 1])))
    n = 29
    ahead = QuadLearner(mission, LearnerConfig(initial_feedforward="horizontal", initial_tilt_advance_s=n * 0.01))
    ua, up = ahead.memory.u, plain.memory.u
    assert np.allclose(ua[:-n, 1:3], up[n:, 1:3], atol=1e-9) and np.allclose(ua[:, 0], up[:, 0])
    hover = QuadLearner(mission, LearnerConfig(initial_drag_1_s=1.0, initial_tilt_advance_s=0.3)).memory.u
    assert np.array_equal(hover, QuadLearner(mission).memory.u)        # the thesis start is untouched
    with pytest.raises(ValueError, match="initial_drag_1_s must be in"):
        LearnerConfig(initial_drag_1_s=-1.0)
