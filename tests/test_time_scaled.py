"""The slower version of a mission (ilc_gcs/missions/time_scaled.py) and the factor chosen from the vehicle's
thrust (issue 10: "keep flying the best feasible version"). Pure numpy, no processes: milliseconds."""
from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from ilc_gcs.config import GcsConfig, load_config
from ilc_gcs.fly.mission import feasibility_rule, fit_to_vehicle, fixed_time_scale, place_mission, time_scale_of
from ilc_gcs.memory.sync import trajectory_digest
from ilc_gcs.missions import MISSION_NAMES, get_mission, sample_on_grid
from ilc_gcs.missions.time_scaled import (
    FeasibilityRule,
    TimeScaledTrajectory,
    feasible_time_scale,
    horizontal_budget_m_s2,
    peak_horizontal_acceleration_m_s2,
    required_specific_force_m_s2,
)

NOMINAL_M_S2 = 9.81 / 0.5234                      # g / the OS4's hover thrust (sitl_plant params): 18.74 m/s^2
HEAVY_M_S2 = 9.81 / 0.6805                        # mass +30 %: the hover thrust sitl-plant publishes


@pytest.mark.parametrize("mission", ["circle", "spatial_circle", "takeoff", "xy"])
@pytest.mark.parametrize("factor", [1.25, 2.0])
def test_derivatives_are_those_of_the_stretched_position(mission: str, factor: float) -> None:
    """vel and acc are d/dt and d2/dt2 of the stretched position (central differences), and the path is the
    base's at t / factor: the same points, more slowly."""
    base = get_mission(mission)
    scaled = TimeScaledTrajectory(base, factor)
    h = 1e-4
    t = np.linspace(0.05, scaled.duration_s - 0.05, 41)
    s, ahead, behind = scaled.sample(t), scaled.sample(t + h), scaled.sample(t - h)
    np.testing.assert_allclose(s.vel_m_s, (ahead.pos_m - behind.pos_m) / (2 * h), atol=1e-6)
    np.testing.assert_allclose(s.acc_m_s2, (ahead.vel_m_s - behind.vel_m_s) / (2 * h), atol=1e-6)
    np.testing.assert_allclose(s.pos_m, base.sample(t / factor).pos_m, atol=1e-12)
    assert scaled.duration_s == pytest.approx(factor * base.duration_s)
    np.testing.assert_allclose(scaled.initial_pos_m, base.initial_pos_m)
    np.testing.assert_allclose(np.max(np.abs(s.acc_m_s2)) * factor**2, np.max(np.abs(base.sample(t / factor)
                                                                                       .acc_m_s2)), rtol=1e-12)


def test_name_and_digest_carry_the_factor() -> None:
    """A stretched table can never be taken for the mission's own: another name (memory key) and digest."""
    base = get_mission("circle")
    scaled = TimeScaledTrajectory(base, 1.5)
    assert scaled.name == "circle_x1.5" and TimeScaledTrajectory(base, 1.0).name == "circle"
    grid = sample_on_grid(base, 0.01).t_s
    assert trajectory_digest(scaled, grid) != trajectory_digest(base, grid)
    assert trajectory_digest(TimeScaledTrajectory(base, 1.0), grid) == trajectory_digest(base, grid)
    with pytest.raises(ValueError, match=">= 1"):
        TimeScaledTrajectory(base, 0.8)


def test_required_force_is_the_peak_of_a_plus_g() -> None:
    """Take-off (10 m in 5 s, eq. 4.86): peak vertical 5.77 h / T^2 = 2.31 m/s^2 on top of g; the circle
    (R 20 m, T 20 s): centripetal (2 pi R 1.875 / T)^2 / R = 6.94 m/s^2 beside g; /factor^2 when stretched."""
    assert required_specific_force_m_s2(get_mission("takeoff"), 0.01) == pytest.approx(9.81 + 2.31, abs=0.01)
    circle = get_mission("circle")
    assert required_specific_force_m_s2(circle, 0.01) == pytest.approx(np.hypot(9.81, 6.94), abs=0.01)
    assert required_specific_force_m_s2(circle, 0.01, 2.0, 4.0) == pytest.approx(np.hypot(13.81, 6.94 / 4),
                                                                                 abs=0.01)


def test_the_nominal_vehicle_flies_every_mission_as_given() -> None:
    """Factor 1 exactly on the nominal OS4, PX4's default hover thrust 0.5 and ArduCopter's 0.35 (0.39 seen in its
    SITL, shared/VEHICLES.md): the clean figures stand, and neither test acts on the real autopilots' missions."""
    for available in (NOMINAL_M_S2, 9.81 / 0.5, 9.81 / 0.35, 9.81 / 0.39):
        for name in MISSION_NAMES:
            d = feasible_time_scale(get_mission(name), 0.01, available)
            assert d.factor == 1.0 and d.feasible and d.message(name) is None, (name, available, d)


def test_the_heavier_vehicle_gets_the_smallest_factor_that_fits() -> None:
    """Mass +30 % (14.4 m/s^2, 0.61 of it spare above g + the 4 m/s^2 margin: 4 %): take-off and landing x2 by the
    vertical test; the tilt left is 0.87 of 4.14 m/s^2 (horizontal_budget_m_s2), so xy (3.27 m/s^2) x2, xy_long
    (3.63) x2.25, the circle (6.94) x3 (x2.75 leaves 0.92); the spatial circle fits at x3 and not at x2."""
    got = {name: feasible_time_scale(get_mission(name), 0.01, HEAVY_M_S2) for name in MISSION_NAMES}
    assert {n: d.factor for n, d in got.items()} == {"takeoff": 2.0, "landing": 2.0, "xy": 2.0, "xy_long": 2.25,
                                                      "circle": 3.0, "spatial_circle": 3.0}
    assert all(d.feasible for d in got.values())
    assert horizontal_budget_m_s2(HEAVY_M_S2, 4.0, 0.2) == pytest.approx(0.869, abs=1e-3)
    assert peak_horizontal_acceleration_m_s2(get_mission("circle"), 0.01, 2.75) > 0.869
    assert got["circle"].message("circle") == ("mission infeasible for this vehicle: circle needs 15.5 m/s^2 of "
                                               "14.4 (peak |a + g| with the margin); flying it 3 x slower")
    assert got["xy"].message("xy") == ("mission infeasible for this vehicle: xy needs 3.27 m/s^2 of horizontal "
                                       "acceleration, 0.87 left by 14.4 (short of spare thrust); flying it 2 x slower")
    spatial = feasible_time_scale(get_mission("spatial_circle"), 0.01, HEAVY_M_S2, FeasibilityRule(max_factor=2.0))
    assert not spatial.feasible and "still beyond it" in str(spatial.message("spatial_circle"))
    # other settings choose otherwise: the rule is the settings', not a table
    assert feasible_time_scale(get_mission("circle"), 0.01, HEAVY_M_S2, FeasibilityRule(4.0, spare_share=0.0)
                               ).factor == 1.5                      # the vertical test alone (session 7)
    assert feasible_time_scale(get_mission("circle"), 0.01, HEAVY_M_S2, FeasibilityRule(3.0, spare_share=0.0)
                               ).factor == 1.25
    assert feasible_time_scale(get_mission("takeoff"), 0.01, HEAVY_M_S2, FeasibilityRule(4.0, 1.5)).factor == 1.5


def test_horizontal_budget() -> None:
    """sqrt(T^2 - (g + margin)^2), whole from a spare share of T on, in proportion below it, 0 without spare."""
    full = float(np.sqrt(NOMINAL_M_S2 ** 2 - 13.81 ** 2))
    assert horizontal_budget_m_s2(NOMINAL_M_S2, 4.0, 0.2) == pytest.approx(full)          # 26 % spare
    assert horizontal_budget_m_s2(NOMINAL_M_S2, 4.0, 0.0) == pytest.approx(full)
    spare = (NOMINAL_M_S2 - 13.81) / NOMINAL_M_S2
    assert horizontal_budget_m_s2(NOMINAL_M_S2, 4.0, 2 * spare) == pytest.approx(full / 2)
    assert horizontal_budget_m_s2(13.0, 4.0, 0.2) == 0.0


def test_rule_factors_and_refusals() -> None:
    assert FeasibilityRule().factors() == [1.0, 1.25, 1.5, 1.75, 2.0, 2.25, 2.5, 2.75, 3.0]
    assert FeasibilityRule(max_factor=1.6).factors() == [1.0, 1.25, 1.5, 1.6]
    for bad in ({"margin_m_s2": -1.0}, {"max_factor": 0.9}, {"step": 0.0}, {"spare_share": 1.5},
                {"spare_share": -0.1}):
        with pytest.raises(ValueError):
            FeasibilityRule(**bad)          # type: ignore[arg-type]


def test_fit_to_vehicle_keeps_the_placement_and_says_the_factor() -> None:
    """The placed (shifted) mission is stretched under its placement; a configured time_scale wins over auto."""
    placed = place_mission(get_mission("takeoff"), "auto", 0.01)
    same, decision = fit_to_vehicle(placed, GcsConfig(), NOMINAL_M_S2, 0.01)
    assert same is placed and decision is not None and decision.factor == 1.0 and time_scale_of(same) == 1.0
    slow, decision = fit_to_vehicle(placed, GcsConfig(), HEAVY_M_S2, 0.01)
    assert time_scale_of(slow) == 2.0 and slow.name == "takeoff_x2" and slow.offset_up_m == placed.offset_up_m
    np.testing.assert_allclose(slow.initial_pos_m, placed.initial_pos_m)
    cfg = SimpleNamespace(get=lambda section, key, default: 1.25 if key == "time_scale" else default)
    fixed, decision = fit_to_vehicle(placed, cfg, NOMINAL_M_S2, 0.01)
    assert decision is None and time_scale_of(fixed) == 1.25


def test_config_keys(tmp_path: Path) -> None:
    """[mission] time_scale ("auto" or >= 1), feasibility_margin_m_s2, max_time_scale, feasibility_spare_share are
    read and checked."""
    path = tmp_path / "gcs.toml"
    path.write_text("[mission]\ntime_scale = 1.5\nfeasibility_margin_m_s2 = 2.5\nmax_time_scale = 2.0\n"
                    "feasibility_spare_share = 0.1\n")
    cfg = load_config(path)
    assert fixed_time_scale(cfg) == 1.5 and feasibility_rule(cfg) == FeasibilityRule(2.5, 2.0, spare_share=0.1)
    path.write_text('[mission]\ntime_scale = "auto"\n')
    assert fixed_time_scale(load_config(path)) is None and feasibility_rule(load_config(path)) == FeasibilityRule()
    path.write_text("[mission]\ntime_scale = 0.5\n")
    with pytest.raises(ValueError, match="never faster"):
        fixed_time_scale(load_config(path))
    path.write_text("[mission]\nmax_time_scale = 0.5\n")
    with pytest.raises(ValueError, match="max time scale"):
        feasibility_rule(load_config(path))
