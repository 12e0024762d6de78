"""QuadLearner and the outer mapping (eqs. 4.79-4.82) on synthetic vehicle states: errors, lead, clips, yaw."""
from __future__ import annotations

import math

import numpy as np
import pytest

from ilc_gcs.learning.quad_learner import CHANNELS, LearnerConfig, QuadLearner
from ilc_gcs.learning.quad_outer import bound_direction, desired_attitude
from ilc_gcs.missions.thesis import get_mission
from protocol.frames import thesis_to_ned_position
from protocol.types import VehicleState


def _state(t_s: float, pos_m: np.ndarray, vel_m_s: np.ndarray, yaw_rad: float = 0.0) -> VehicleState:
    n, e, d = thesis_to_ned_position(np.asarray(pos_m, dtype=float))
    vn, ve, vd = thesis_to_ned_position(np.asarray(vel_m_s, dtype=float))
    return VehicleState(t_s, n, e, d, vn, ve, vd, 0.0, 0.0, yaw_rad, 0.0, 0.0, 0.0)


def _fly_exact(learner: QuadLearner, pos_offset: dict[int, np.ndarray] | None = None) -> None:
    """One iteration in which the 'vehicle' is exactly on the desired trajectory (plus offsets)."""
    d = learner.desired
    learner.begin_iteration()
    for i, t in enumerate(learner.grid_t_s):
        pos = d.pos_m[i] + (pos_offset or {}).get(i, 0.0)
        learner.setpoint(i, _state(float(t), pos, d.vel_m_s[i]))


def test_exact_tracking_gives_zero_error_in_every_channel() -> None:
    """A vehicle on the trajectory at every sample sees no error, including the acceleration error
    of du_x / du_y; comparing the backward-differenced measured velocity against the analytic
    desired acceleration would leave T/2 times the jerk (the old ~9 mm floor on X-Y)."""
    learner = QuadLearner(get_mission("xy"), LearnerConfig(qfilter_hz=None))
    _fly_exact(learner)
    assert np.abs(learner._e).max() < 1e-12
    assert np.abs(learner._de).max() < 1e-9
    before = learner.memory.u.copy()
    learner.end_iteration(0.0)
    # the learned update is zero: only the feedforward (hover, zeros) is stored again
    assert np.allclose(learner.memory.u, before, atol=1e-9)


@pytest.mark.parametrize("lead", [0, 1, 2])
def test_learning_lead_commits_later_feedback_to_earlier_sample(lead: int) -> None:
    """An error seen only at sample m is credited to the stored input at m - lead."""
    m = 40
    learner = QuadLearner(get_mission("takeoff"), LearnerConfig(qfilter_hz=None, lead_samples=lead, law="pd_on"))
    before = learner.memory.channel("u1").copy()
    _fly_exact(learner, {m: np.array([0.0, 0.0, -0.01])})   # 1 cm low at t_m only
    learner.end_iteration(0.0)
    du = learner.memory.channel("u1") - before
    changed = np.flatnonzero(np.abs(du) > 1e-9)
    # z error at m (position) and the velocity error stays zero: only one sample moves
    assert changed.tolist() == [m - lead]
    kp_z = learner.config.gains.kp_xyz[2] * learner.config.gravity_m_s2
    assert du[m - lead] == pytest.approx(kp_z * 0.01, rel=1e-9)


def test_thrust_and_stored_u1_are_clipped_to_the_vehicle_limit() -> None:
    cfg = LearnerConfig(max_specific_thrust_m_s2=15.0, qfilter_hz=None)
    learner = QuadLearner(get_mission("takeoff"), cfg)
    learner.begin_iteration()
    d = learner.desired
    thrusts = []
    for i, t in enumerate(learner.grid_t_s):
        tgt = learner.setpoint(i, _state(float(t), d.pos_m[i] - np.array([0.0, 0.0, 5.0]), np.zeros(3)))
        thrusts.append(tgt.specific_thrust_m_s2)
    assert max(thrusts) == pytest.approx(15.0)
    assert learner.thrust_capped
    learner.end_iteration(0.0)
    # at the limit the vehicle could not fly the update: those samples are not learned (capped_*)
    assert learner.memory.channel("u1").max() <= 15.0
    assert np.all(learner.memory.channel("u1")[1:] == pytest.approx(cfg.gravity_m_s2))


def test_with_noise_seen_keep_best_takes_an_iteration_as_worse_only_beyond_the_noise() -> None:
    """capped_noisy_worse_ratio (1.5): with 1 cm/s of velocity noise the nominal take-off met the thrust limit in
    iteration 1, the capped_* rules latched, and over MAVLink iteration 9 at 6.95 mm "worse" than 8 at 6.56 mm
    froze the table at about 7 mm. While noise is seen an iteration is worse only above 1.5 x the best; a clean
    vehicle keeps the best table at the first worse iteration, as before. The thrust meets its limit in every
    iteration here (11 m/s^2: a vehicle short of thrust); one never at it is the next test's."""
    kept_after = {}
    for name, pos_noise_m, vel_noise_m_s in (("clean", 0.0, 0.0), ("noisy", 0.005, 0.01)):
        rng = np.random.default_rng(7)
        learner = QuadLearner(get_mission("takeoff"), LearnerConfig(qfilter_hz=None, max_specific_thrust_m_s2=11.0))
        learner.thrust_capped = True            # as a vehicle short of thrust in its iteration 1
        d = learner.desired
        for k, dz_m in enumerate((0.020, 0.024, 0.040), start=1):
            learner.begin_iteration()
            for i, t in enumerate(learner.grid_t_s):
                pos = d.pos_m[i] - np.array([0.0, 0.0, dz_m]) + rng.normal(0.0, pos_noise_m, 3)
                learner.setpoint(i, _state(float(t), pos, d.vel_m_s[i] + rng.normal(0.0, vel_noise_m_s, 3)))
            learner.end_iteration(0.0)
            assert learner.estimator.filtering == (name == "noisy")
            if learner.capped_note is not None:
                kept_after[name] = k
                break
    assert kept_after == {"clean": 2, "noisy": 3}


def test_with_noise_seen_an_iteration_never_at_the_thrust_limit_learns_faster_and_freezes_only_twice_worse() -> None:
    """capped_noisy_free_learning_gain (0.5): the noisy circle's iteration 1 met the thrust limit, the capped_* rules
    latched, and their gain of 0.3 took 0.7 x per iteration (10.6 mm at iteration 10 over MAVLink). While noise is
    seen, an iteration whose thrust never met the limit is learned at 0.5 as long as every such iteration's error
    falls (0.3 from the first that does not), and freezes the table only when worse than the best twice in a row.
    One at the limit (11 m/s^2) is learned at 0.3 and freezes at the first worse iteration, as before."""
    outcome = {}
    for limit_m_s2 in (18.75, 11.0):
        rng = np.random.default_rng(7)
        cfg = LearnerConfig(qfilter_hz=None, max_specific_thrust_m_s2=limit_m_s2)
        learner = QuadLearner(get_mission("takeoff"), cfg)
        learner.thrust_capped = True            # latched in an iteration 1
        d = learner.desired
        gains = []
        for dz_m in (0.020, 0.024, 0.040, 0.045):
            learner.begin_iteration()
            for i, t in enumerate(learner.grid_t_s):
                pos = d.pos_m[i] - np.array([0.0, 0.0, dz_m]) + rng.normal(0.0, 0.005, 3)
                learner.setpoint(i, _state(float(t), pos, d.vel_m_s[i] + rng.normal(0.0, 0.01, 3)))
            learner.end_iteration(0.0)
            gains.append(float(np.max(learner.iteration_estimator.last_gains)))
            if learner.capped_note is not None:
                break
        outcome[limit_m_s2] = (len(gains), learner.capped_note, gains)
    n, note, gains = outcome[18.75]
    assert n == 4 and note is not None and "twice in a row" in note
    assert gains[0] == pytest.approx(0.5) and max(gains[2:]) <= 0.3 + 1e-12     # iteration 3 did not fall
    n, note, gains = outcome[11.0]
    assert n == 3 and note is not None and "with the thrust at its limit" in note
    assert max(gains) == pytest.approx(0.3)


def test_abort_leaves_memory_untouched() -> None:
    learner = QuadLearner(get_mission("xy"))
    _fly_exact(learner, {10: np.array([0.02, 0.0, 0.0])})
    learner.end_iteration(0.0)
    snapshot = learner.memory.copy()
    learner.begin_iteration()
    d = learner.desired
    for i in range(30):
        learner.setpoint(i, _state(i * 0.01, d.pos_m[i] + 0.5, d.vel_m_s[i]))
    learner.abort_iteration("test")
    assert np.array_equal(learner.memory.u, snapshot.u) and learner.memory.k == snapshot.k


def test_incomplete_iteration_cannot_be_ended() -> None:
    learner = QuadLearner(get_mission("takeoff"))
    learner.begin_iteration()
    learner.setpoint(0, _state(0.0, np.zeros(3), np.zeros(3)))
    with pytest.raises(RuntimeError, match="incomplete"):
        learner.end_iteration(0.0)


@pytest.mark.parametrize("kwargs", [{"lead_samples": -1}, {"lead_samples": (1, 2)},
                                    {"max_specific_thrust_m_s2": 9.0}, {"thrust_headroom": 1.0},
                                    {"capped_height_reserve": 0.0}, {"capped_learning_gain": 1.5},
                                    {"capped_height_full_m": 0.0}, {"capped_tilt_gain_1_s": -1.0},
                                    {"model_residual_gain": -0.1}, {"model_residual_gain": 1.5}])
def test_bad_config_is_rejected(kwargs: dict) -> None:
    with pytest.raises(ValueError):
        LearnerConfig(**kwargs)


def test_yaw_zero_is_eqs_4_81_4_82() -> None:
    a = desired_attitude(0.2, -0.1, 0.05, 0.03, 0.0, 0.0)
    assert a.roll_rad == pytest.approx(math.asin(-0.1))
    assert a.pitch_rad == pytest.approx(-math.asin(0.2))
    assert a.roll_rate_rad_s == pytest.approx(0.03 / math.sqrt(1 - 0.01))
    assert a.pitch_rate_rad_s == pytest.approx(-0.05 / math.sqrt(1 - 0.04))


def test_yawed_vehicle_gets_the_north_push_from_roll() -> None:
    """Facing east (yaw 90 deg), north is the vehicle's left: a north acceleration needs negative roll
    (positive roll pushes to the body right) and no pitch."""
    a = desired_attitude(0.1, 0.0, 0.0, 0.0, 0.0, 0.0, yaw_rad=math.pi / 2)
    assert a.roll_rad == pytest.approx(-math.asin(0.1))
    assert abs(a.pitch_rad) < 1e-12
    assert (a.ux_used, a.uy_used) == pytest.approx((0.1, 0.0))


def test_rate_does_not_push_past_the_tilt_clamp() -> None:
    clamped = desired_attitude(0.0, 2.0, 0.0, 0.5, 0.0, 0.0)
    assert clamped.roll_rad == pytest.approx(math.asin(0.95))
    assert clamped.roll_rate_rad_s == 0.0
    back = desired_attitude(0.0, 2.0, 0.0, -0.5, 0.0, 0.0)       # turning back inside is allowed
    assert back.roll_rate_rad_s < 0.0
    assert desired_attitude(-2.0, 0.0, -0.5, 0.0, 0.0, 0.0).pitch_rate_rad_s == 0.0


def test_a_tilt_bound_that_keeps_direction_shortens_the_horizontal_input_along_it() -> None:
    """tilt_keeps_direction: at the height-first floor (0.1) and a heading turned 20 deg, (0.3, 0.3)
    clamped per axis points the acceleration 20 deg off the path; shortened along its direction it stays on
    it, 0.1 long, and the outward part of its rate is dropped, the tangential kept."""
    yaw = math.radians(-20.0)
    box = desired_attitude(0.3, 0.3, 0.0, 0.0, 0.0, 0.0, lim=0.1, yaw_rad=yaw)
    kept = desired_attitude(0.3, 0.3, 0.0, 0.0, 0.0, 0.0, lim=0.1, yaw_rad=yaw, keep_direction=True)
    assert math.degrees(abs(math.atan2(box.uy_used, box.ux_used) - math.pi / 4)) > 15.0
    assert math.atan2(kept.uy_used, kept.ux_used) == pytest.approx(math.pi / 4, abs=1e-9)
    assert math.hypot(kept.ux_used, kept.uy_used) == pytest.approx(0.1, rel=1e-9)
    ux, uy, dux, duy = bound_direction(0.3, 0.0, 0.5, 0.2, 0.1)
    assert (ux, uy, dux, duy) == pytest.approx((0.1, 0.0, 0.0, 0.2 / 3))
    assert bound_direction(0.3, 0.0, -0.5, 0.0, 0.1)[2] == pytest.approx(-0.5 / 3)    # back inside: kept
    assert bound_direction(0.05, 0.05, 0.5, 0.2, 0.1) == (0.05, 0.05, 0.5, 0.2)       # inside: untouched


def test_channels_are_the_thesis_five() -> None:
    assert CHANNELS == ("u1", "ux", "uy", "dux", "duy")


def test_mission_yaw_is_commanded_with_its_rate():
    """A trajectory with a heading (e.g. a CSV yaw_rad column) is flown with that heading (eq. 4.83
    generalised), and the yaw rate goes out as a body rate."""
    from dataclasses import replace as _replace

    from ilc_gcs.missions.thesis import get_mission
    from protocol.types import VehicleState as _VS

    base = get_mission("takeoff")

    class Yawing:
        name, duration_s = "yawing", base.duration_s
        initial_pos_m = base.initial_pos_m

        def sample(self, t):
            s = base.sample(t)
            return _replace(s, yaw_rad=0.2 * np.asarray(t, dtype=float))      # 0.2 rad/s

    learner = QuadLearner(Yawing(), LearnerConfig())
    assert learner.initial_yaw_rad == 0.0
    learner.begin_iteration()
    st = _VS(1.0, 0, 0, 0, 0, 0, 0, 0, 0, 0.2, 0, 0, 0.2)
    target = learner.setpoint(100, st)
    assert abs(target.yaw_rad - 0.2) < 1e-12
    assert abs(target.yaw_rate_rad_s - 0.2) < 1e-6


def test_a_vehicle_short_of_thrust_keeps_x_y_and_its_attitude() -> None:
    """In process, mass +30 %, inertia +20 %, full eq. 5.2, xy (the learner knows the true hover thrust, as
    over MAVLink): the capped_* rules (LearnerConfig) keep iterations 1-3 at 0.43, 0.38, 0.43 m (was 1.78 m, 64 %
    saturated, aborted at the position bound over MAVLink in iteration 2); a clean vehicle never reaches
    its thrust limit, so none of them acts there (the clean figures are bit for bit those of before)."""
    from ilc_gcs.runner.inprocess import InProcessRunner, PlantSetup
    from sitl_plant.params import QuadParams

    p = QuadParams(mass_kg=0.676, ixx_kg_m2=0.007474, iyy_kg_m2=0.00747, izz_kg_m2=0.013452)
    traj = get_mission("xy")
    learner = QuadLearner(traj, LearnerConfig(max_specific_thrust_m_s2=p.gravity_m_s2 / p.hover_thrust_fraction))
    runner = InProcessRunner(learner, traj.initial_pos_m, PlantSetup(params=p))
    errs = [runner.run_iteration().outcome.summary.max_position_error_m for _ in range(3)]
    assert learner.thrust_capped
    assert max(errs) < 1.0, errs
    clean = QuadLearner(traj, LearnerConfig())
    InProcessRunner(clean, traj.initial_pos_m, PlantSetup()).run_iteration()
    assert not clean.thrust_capped


def test_edge_taper_rises_and_falls_over_the_ramp() -> None:
    from ilc_gcs.learning.tilt_rate import edge_taper
    w = edge_taper(200, 50)
    assert w[0] == 0.0 and w[-1] == 0.0 and np.all(w[50:150] == 1.0)
    assert np.all(np.diff(w[:50]) > 0) and np.allclose(w[::-1], w)
    assert np.all(edge_taper(10, 0) == 1.0) and edge_taper(4, 50).max() < 1.0


def test_the_model_acceleration_takes_the_learned_residual_and_the_measured_one_does_not() -> None:
    from ilc_gcs.learning.tilt_rate import TiltRateChannels
    vd, vd_prev = np.array([0.2, 0.0, 0.0]), np.zeros(3)
    residual = np.array([0.3, -0.1, 0.0])
    for model, want in ((True, 20.0 - 1.0 - 0.3), (False, (0.2 - 0.1) / 0.01)):
        ch = TiltRateChannels(0.01)
        ch.acceleration_error(np.array([0.1, 0, 0]), vd, vd_prev, model, residual)      # sample 0
        ch.commanded(np.array([1.0, 0.0, 0.0]))
        e = ch.acceleration_error(vd, vd, vd_prev, model, residual)
        assert abs(e[0] - want) < 1e-9, (model, e)


def test_a_repeating_model_acceleration_error_is_learned_away() -> None:
    """In process, the clean circle with the model's acceleration forced (``tilt_rate_acceleration = "model"``,
    what a vehicle with noisy velocity gets): the thrust along the measured attitude misses a part of the true
    acceleration that repeats, so the learning converges to zero feedback, not zero error (measured, 10
    iterations: 264, 2.06, 0.139, 0.072, then 0.0698 mm in every iteration). With the last iterations' residual
    (measured less model, zero-phase, at ``model_residual_gain`` 0.2) in the model: 0.116, 0.036, 0.027, then
    0.022 mm. On a clean vehicle in "auto" it never acts (the measured acceleration is used)."""
    from ilc_gcs.runner.inprocess import InProcessRunner, PlantSetup

    traj = get_mission("circle")
    errs = {}
    for gain in (0.0, 0.2):
        learner = QuadLearner(traj, LearnerConfig(tilt_rate_acceleration="model", model_residual_gain=gain))
        runner = InProcessRunner(learner, traj.initial_pos_m, PlantSetup())
        errs[gain] = [runner.run_iteration().outcome.summary.max_position_error_m for _ in range(4)]
        assert (np.abs(learner._model_residual).max() > 0) == (gain > 0)
    assert errs[0.0][0] == errs[0.2][0]             # nothing is learned before iteration 1 ends
    assert errs[0.2][3] < 0.6 * errs[0.0][3], errs


def test_max_learning_gain_takes_that_share_of_the_update() -> None:
    """[learner] max_learning_gain caps the iteration-domain gain: 0.5 stores half of the plain law's update."""
    m = 40
    full = {}
    for cap in (1.0, 0.5):
        learner = QuadLearner(get_mission("takeoff"), LearnerConfig(qfilter_hz=None, lead_samples=0, law="pd_on",
                                                                    max_learning_gain=cap))
        before = learner.memory.channel("u1").copy()
        _fly_exact(learner, {m: np.array([0.0, 0.0, -0.01])})   # 1 cm low at t_m only
        learner.end_iteration(0.0)
        full[cap] = learner.memory.channel("u1") - before
    assert full[1.0][m] != 0.0 and full[0.5] == pytest.approx(0.5 * full[1.0], abs=1e-12)
    for bad in (0.0, 1.5):
        with pytest.raises(ValueError, match="max_learning_gain"):
            LearnerConfig(max_learning_gain=bad)
