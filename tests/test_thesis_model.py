"""Thesis-exact model: Table 5-1 and the convergence claims of sec. 5.2 (ERRATA: a11 = l/Ix)."""
from __future__ import annotations

import numpy as np
import pytest

from ilc_gcs.learning.schedules import make_schedule
from ilc_gcs.missions.thesis import get_mission
from sitl_plant.thesis_model import STANDARD_GAINS, StiffnessBudgetError, ThesisExactConfig, ThesisExactRunner
from sitl_plant.thesis_reference import COLUMNS, GAIN_SETS, SUSPECT_GAIN_SET, TABLE_5_1

REPRODUCIBLE = [g for g in GAIN_SETS if g != SUSPECT_GAIN_SET]


def _fly(gains=STANDARD_GAINS, schedule="const", iterations=9, mission="takeoff", **kw):
    runner = ThesisExactRunner(get_mission(mission), make_schedule(schedule), ThesisExactConfig(k_pon=gains, **kw))
    return [it.summary for it in runner.run(iterations)]


@pytest.fixture(scope="module")
def table_runs():
    return {g: _fly(g) for g in REPRODUCIBLE}


@pytest.mark.parametrize("gains", REPRODUCIBLE, ids=lambda g: "-".join(f"{v:g}" for v in g))
def test_table_5_1_iteration_1_within_7_4_percent(table_runs, gains):
    # README: iteration 1 is within 7.4 % of the table in every column (measured: 7.35 %)
    s = table_runs[gains][0]
    for col, ref in zip(COLUMNS, TABLE_5_1[gains][1], strict=True):
        assert getattr(s, col) == pytest.approx(ref, rel=0.074), col


@pytest.mark.parametrize("gains", REPRODUCIBLE, ids=lambda g: "-".join(f"{v:g}" for v in g))
def test_table_5_1_later_iterations(table_runs, gains):
    # README: iterations 3-9 at 0.71-1.13 of the table for e_x, e_y, phi, theta; psi within 0.1 %;
    # e_z within 1.83 (measured 0.90-1.83)
    for k in (3, 5, 9):
        s = table_runs[gains][k - 1]
        for col, ref in zip(COLUMNS, TABLE_5_1[gains][k], strict=True):
            ratio = getattr(s, col) / ref
            if col == "psi_deg":
                assert ratio == pytest.approx(1.0, abs=0.001), (k, col)
            elif col == "e_z_m":
                assert 0.90 <= ratio <= 1.83, (k, col, ratio)
            else:
                assert 0.71 <= ratio <= 1.13, (k, col, ratio)


def test_pd_reaches_1cm_at_iteration_7_and_spd_at_3():
    pd = [s.max_position_error_m for s in _fly(schedule="const")]
    spd = [s.max_position_error_m for s in _fly(schedule="k")]
    first_pd = next(k for k, e in enumerate(pd, 1) if e < 0.01)
    first_spd = next(k for k, e in enumerate(spd, 1) if e < 0.01)
    assert first_pd == 7
    assert first_spd == 3
    assert spd[-1] < pd[-1] / 10


def test_first_iteration_z_error_is_feedback_only():
    # ERRATA item 8: iteration 1 is pure feedback after the first sample, so e_z ~ 1/kp_z of the lift-off
    s1 = _fly(iterations=1)[0]
    s1_stiff = _fly(gains=(0.1, 0.1, 100.0, 5.0, 5.0, 500.0), iterations=1)[0]
    assert s1_stiff.e_z_m < 0.6 * s1.e_z_m


def test_no_disturbance_learns_faster_than_with_it():
    quiet = _fly(iterations=5, disturbance="none")
    noisy = _fly(iterations=5)
    assert quiet[-1].psi_deg < 0.01 * noisy[-1].psi_deg
    assert quiet[-1].max_position_error_m < noisy[-1].max_position_error_m


def test_factorial_schedule_stops_with_a_clear_error():
    runner = ThesisExactRunner(get_mission("takeoff"), make_schedule("k!"), ThesisExactConfig())
    with pytest.raises(StiffnessBudgetError, match="gain factor"):
        runner.run(9)
    assert 4 <= runner.k < 9


def test_wrong_gain_vector_length_is_named():
    with pytest.raises(ValueError, match="6 entries"):
        ThesisExactConfig(k_pon=(0.1, 0.1, 50.0))


def test_unknown_disturbance_is_named():
    with pytest.raises(ValueError, match="unknown disturbance 'wind'"):
        ThesisExactConfig(disturbance="wind")


def test_listing_rotor_speeds_are_near_sqrt_u1_over_4():
    runner = ThesisExactRunner(get_mission("takeoff"), make_schedule("const"), ThesisExactConfig())
    it = runner.run(2)[-1]
    hover = np.sqrt(9.81 * 0.52 / 3.13e-5 / 4)
    end = it.omega_rad_s[-1]
    assert np.allclose(end, hover, rtol=0.05)
