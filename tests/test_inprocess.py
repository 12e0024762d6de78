"""The default learner flying the physical plant in process, eq. 5.2 disturbance on (issue 4 targets):
max position error below 1 cm by iteration 3 and below 1 mm by iteration 5, bounded over 30."""
from __future__ import annotations

import numpy as np
import pytest

from ilc_gcs.learning.quad_learner import LearnerConfig, QuadLearner
from ilc_gcs.missions.thesis import get_mission
from ilc_gcs.runner.inprocess import InProcessRunner, PlantSetup
from sitl_plant.params import QuadParams

pytestmark = pytest.mark.timeout(120)


def _fly(mission: str, iterations: int, setup: PlantSetup | None = None) -> tuple[list[float], QuadLearner]:
    traj = get_mission(mission)
    learner = QuadLearner(traj, LearnerConfig())
    runner = InProcessRunner(learner, traj.initial_pos_m, setup or PlantSetup())
    errors = [it.outcome.summary.max_position_error_m for it in runner.run(iterations)]
    return errors, learner


@pytest.mark.parametrize("mission", ["takeoff", "landing", "xy", "xy_long", "circle"])
def test_thesis_mission_converges_with_repetitive_disturbance(mission: str) -> None:
    errors, _ = _fly(mission, 5)
    assert errors[0] > 1e-2                      # iteration 1 is feedback only: learning has work to do
    assert errors[2] < 1e-2, errors
    assert errors[4] < 1e-3, errors


def test_spatial_circle_converges_where_the_rotors_can_fly_it() -> None:
    """At half of eq. 5.2 the spatial circle fits the OS4's thrust (module test below for full)."""
    errors, _ = _fly("spatial_circle", 5, PlantSetup(disturbance_level=0.5))
    assert errors[2] < 1e-2 and errors[4] < 1e-3, errors


@pytest.mark.xfail(strict=True, reason="infeasible: with eq. 5.2 at full level the spatial circle needs up to"
                   " 17.6 m/s^2 of specific thrust while the rotors give at most 15.6 m/s^2 besides the roll/pitch"
                   " differentials that reject the disturbance (docs/gcs_gains.md)")
def test_spatial_circle_full_disturbance() -> None:
    errors, _ = _fly("spatial_circle", 5)
    assert errors[2] < 1e-2 and errors[4] < 1e-3, errors


@pytest.mark.parametrize("mission", ["xy", "circle"])
def test_error_does_not_grow_over_30_iterations(mission: str) -> None:
    errors, _ = _fly(mission, 30)
    assert max(errors[4:]) < 1e-3, errors
    assert max(errors[20:]) <= 1.1 * max(errors[10:20]), errors


@pytest.mark.parametrize("mission", ["takeoff", "xy"])
def test_unknown_heavier_vehicle_still_converges(mission: str) -> None:
    """Mass +20 %, the ground station still believes the OS4's hover thrust 0.523: commanded g lifts
    only 5/6 of the weight. Half of eq. 5.2 (at full level a 0.624 kg OS4 cannot climb 10 m in 5 s
    and also reject the roll/pitch disturbance: 15.1 m/s^2 needed, 13 m/s^2 available)."""
    setup = PlantSetup(params=QuadParams(mass_kg=0.624), hover_thrust_norm=0.523, disturbance_level=0.5)
    errors, learner = _fly(mission, 5, setup)
    assert errors[2] < 1e-2 and errors[4] < 1e-3, errors
    # the stored thrust learned the mass error: at the end, at rest, it is (g + d1) m_true / m_believed
    g = 9.81
    d1_end = 0.5 * 0.1 * (10.0 + 20.0 * np.sin(2 * np.pi * learner.grid_t_s[-1]))
    expected = (g + d1_end) * 0.624 / (0.523 * QuadParams().max_total_thrust_n / g)
    assert learner.memory.channel("u1")[-1] == pytest.approx(expected, rel=0.02)


def test_random_disturbance_differs_between_iterations_and_repeats_between_runs():
    from ilc_gcs.learning.quad_learner import LearnerConfig as _LC
    from ilc_gcs.learning.quad_learner import QuadLearner as _QL
    from ilc_gcs.missions.thesis import get_mission as _gm
    from ilc_gcs.runner.inprocess import InProcessRunner as _IR
    from ilc_gcs.runner.inprocess import PlantSetup as _PS

    def errors(seed):
        traj = _gm("takeoff")
        r = _IR(_QL(traj, _LC(law="pd_on", qfilter_hz=None)), traj.initial_pos_m,
                _PS(disturbance="random", seed=seed))
        return [it.outcome.summary.psi_deg for it in r.run(2)]

    a, b, c = errors(1), errors(1), errors(2)
    assert a == b                      # the same run seed repeats exactly
    assert a[0] != a[1]                # but the disturbance is not the same in every iteration
    assert a != c
