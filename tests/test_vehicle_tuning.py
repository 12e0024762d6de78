"""Settle judging, attitude identification, gain choice and the plant's command shaping (no processes)."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from ilc_gcs.vehicles.base import SettleCriterion
from ilc_gcs.vehicles.gains import PROFILE_RESPONSES, choose_gains, margins
from ilc_gcs.vehicles.identify import AttitudeResponse, fit_response, simulate
from ilc_gcs.vehicles.settle import SettleJudge, VehicleNoise, hover_noise
from protocol.types import VehicleState
from sitl_plant.command_shaping import AttitudeCommandShaper

DT = 0.01


def _state(i: int, north_m: float, vn_m_s: float, roll_rad: float = 0.0) -> VehicleState:
    return VehicleState(i * DT, north_m, 0.0, -2.0, vn_m_s, 0.0, 0.0, roll_rad, 0.0, 0.0, 0.0, 0.0, 0.0)


def test_settle_judges_position_speed_from_position_and_finds_the_velocity_bias() -> None:
    """A vehicle at rest 1 mm off, whose EKF reports 1.7 cm/s (ArduCopter SITL): settled, since speed
    is judged from position; the bias is found. The same vehicle drifting at 2 cm/s is not, and the
    failure names the test and the value."""
    rng = np.random.default_rng(3)
    target = np.array([0.0, 0.0, -2.0])
    still = SettleJudge((0.003, 0.003, 0.003), 0.01, math.radians(2), 0.5, DT)
    ok = [still.feed(_state(i, 0.001 + rng.normal(0, 2e-4), 0.017 + rng.normal(0, 5e-3)), target) for i in range(60)]
    assert ok[-1] and not any(ok[:49])
    assert still.last is not None and abs(still.last.significant_bias()[0] - 0.017) < 0.003
    drift = SettleJudge((0.003, 0.003, 0.003), 0.01, math.radians(2), 0.5, DT)
    assert not any(drift.feed(_state(i, -0.005 + 0.02 * i * DT, 0.0), target) for i in range(60))
    assert "speed (from position) 2.00 cm/s > 1.00 cm/s" in drift.failure()


def test_settle_tolerances_scale_with_the_measured_noise_per_axis() -> None:
    noise = VehicleNoise((0.02, 0.001, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 300, 3.0)
    c = SettleCriterion().scaled(noise)
    assert c.position_tols_m() == pytest.approx((0.06, 0.003, 0.003))       # 3 sigma, floors 3 mm
    assert c.speed_tol_m_s > 0.01



def test_settle_widens_to_the_noise_of_a_held_hover_where_it_exceeds_the_rest_noise() -> None:
    """PX4 SIH: its estimate, held at a target by PX4's own controller, strays by decimetres (simulated
    GPS drift). A hover wandering +-0.2 m north at 0.1 Hz, still on the other axes: the north
    tolerance becomes 3 x its rms about the target, the others keep theirs, the speed tolerance
    grows to 3 x the rms speed of the settle windows."""
    target = np.array([0.0, 0.0, -2.0])
    t = np.arange(1000) * DT
    north = 0.2 * np.sin(2 * math.pi * 0.1 * t)
    states = [_state(i, float(n), 0.0) for i, n in enumerate(north)]
    hover = hover_noise(states, target, 1.0, DT)
    assert hover.position_rms_m[0] == pytest.approx(0.2 / math.sqrt(2), rel=0.02)
    assert hover.position_rms_m[1:] == pytest.approx((0.0, 0.0), abs=1e-12)
    # rms of the 1 s window slopes of 0.2 sin(0.2 pi t): about 0.2 * 0.2 pi / sqrt(2)
    assert hover.speed_rms_m_s == pytest.approx(0.2 * 0.2 * math.pi / math.sqrt(2), rel=0.05)
    rest = SettleCriterion(hold_s=1.0).scaled(VehicleNoise((0.01, 0.01, 0.02), (0.0,) * 3, (0.0,) * 3, 500, 5.0))
    wide = rest.widened(hover)
    assert wide.position_tols_m()[0] == pytest.approx(3 * hover.position_rms_m[0])
    assert wide.position_tols_m()[1:] == rest.position_tols_m()[1:]
    assert wide.speed_tol_m_s == pytest.approx(3 * hover.speed_rms_m_s)
    with pytest.raises(ValueError, match="shorter than two settle windows"):
        hover_noise(states[:150], target, 1.0, DT)


def test_settle_tolerance_never_lets_an_iteration_start_beyond_a_share_of_the_bound() -> None:
    """PX4 SIH's hover wander (57 cm rms east) widened the east tolerance to 1.72 m against a 1.57 m position
    bound: the xy iteration aborted in its first 3 s (session 11). Once the bound at the initial state is
    known, no axis tolerance exceeds max_start_offset_share of it (0.25 by default); below that the
    measured tolerances stand, and the criterion says when it was capped."""
    t = np.arange(1000) * DT
    east = 0.575 * math.sqrt(2) * np.sin(2 * math.pi * 0.05 * t)
    states = [VehicleState(i * DT, 0.0, float(e), -2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
              for i, e in enumerate(east)]
    hover = hover_noise(states, np.array([0.0, 0.0, -2.0]), 1.0, DT)
    rest = SettleCriterion(hold_s=1.0).scaled(VehicleNoise((0.06, 0.04, 0.04), (0.0,) * 3, (0.0,) * 3, 2000, 20.0))
    wide = rest.widened(hover)
    assert wide.position_tols_m()[1] == pytest.approx(3 * 0.575, rel=0.03)     # unbounded before the ground
    capped = wide.limited_by(1.57)
    n, e, d = capped.position_tols_m()
    assert e == pytest.approx(0.25 * 1.57) and (n, d) == pytest.approx(wide.position_tols_m()[::2])
    assert "capped at 392 mm: 0.25 of the position bound 1.57 m" in capped.describe()
    assert "capped" not in wide.describe()
    later = capped.widened(hover)                  # a later widening keeps the bound
    assert later.position_tols_m()[1] == pytest.approx(0.25 * 1.57)
    assert SettleCriterion().limited_by(1.57).position_tols_m() == (0.003,) * 3     # mm tolerances: untouched
    with pytest.raises(ValueError, match="max_start_offset_share must be > 0"):
        SettleCriterion(max_start_offset_share=0.0)


def test_a_relaxed_settle_widens_every_tolerance_but_keeps_the_start_offset_cap() -> None:
    """After relax_after_share of the timeout a settle passes within relax_factor x the criterion (PX4 SIH's
    hover held a 4.77 cm/s window against 4.71 cm/s for 60 s, session 12); the position never beyond the cap."""
    c = SettleCriterion(position_tol_m=0.1, speed_tol_m_s=0.05, tilt_tol_rad=math.radians(3.0)).limited_by(0.6)
    loose = c.relaxed()
    assert loose.position_tols_m() == pytest.approx((0.15,) * 3)            # 2 x 0.1, capped at 0.25 x 0.6
    assert loose.speed_tol_m_s == pytest.approx(0.1) and loose.tilt_tol_rad == pytest.approx(math.radians(6.0))
    judge = SettleJudge(c.position_tols_m(), c.speed_tol_m_s, c.tilt_tol_rad, 0.5, DT)
    drifting = [VehicleState(i * DT, 0.0, 0.07 * i * DT, -2.0, 0.0, 0.07, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
                for i in range(50)]          # 7 cm/s east, within 0.1 m of the target throughout
    target = np.array([0.0, 0.0, -2.0])
    assert not any(judge.feed(s, target) for s in drifting)
    assert "speed (from position) 7.00 cm/s > 5.00 cm/s" in judge.failure()
    judge.relax(loose.position_tols_m(), loose.speed_tol_m_s, loose.tilt_tol_rad)
    assert judge.relaxed and judge.relax_level == 1 and judge.feed(drifting[-1], target)
    with pytest.raises(ValueError, match="relax_factor must be finite and >= 1"):
        SettleCriterion(relax_factor=0.5)
    with pytest.raises(ValueError, match="relax_after_share must lie in"):
        SettleCriterion(relax_after_share=0.0)


def test_a_settle_relaxes_twice_within_its_timeout_and_never_beyond_the_cap() -> None:
    """relax_factor x the criterion after relax_after_share of the timeout, its square once half the time left
    has gone too (two CPU hogs held a PX4 settle's best 2 x window at 188 mm against 173 mm, session 14)."""
    c = SettleCriterion(position_tol_m=0.05, speed_tol_m_s=0.05, timeout_s=60.0).limited_by(0.6)
    assert c.relax_starts() == (0.5, 0.75)
    assert c.relaxed(2).speed_tol_m_s == pytest.approx(0.2)
    assert c.relaxed(2).position_tols_m() == pytest.approx((0.15,) * 3)       # 4 x 0.05, capped at 0.25 x 0.6
    assert c.describe_relaxed(2) == ("4 x the criterion (not met in its first 45 s: [settle] relax_after_share, "
                                     "relax_factor)")
    assert replace(c, relax_after_share=0.2, relax_factor=3.0).relax_starts() == (0.2, 0.6)
    assert replace(c, relax_factor=1.0).relax_starts() == () and replace(c, relax_after_share=1.0).relax_starts() == ()


def test_identification_recovers_delay_and_bandwidth() -> None:
    cmd = np.concatenate([np.zeros(20), np.full(60, 0.087), np.full(60, -0.087), np.zeros(60)])
    rng = np.random.default_rng(0)
    meas = simulate(cmd, DT, 0.04, 6.5, 0.0) + rng.normal(0, 0.002, len(cmd))
    r = fit_response(cmd, meas, DT)
    assert r.delay_s == pytest.approx(0.04, abs=0.006) and r.bandwidth_rad_s == pytest.approx(6.5, rel=0.1)


def test_gains_keep_the_stated_phase_margin_where_the_defaults_have_none() -> None:
    """ArduCopter's measured response: the default Kp = Kd = 2 (x3 multiplier) leave no margin (the
    2-3 Hz oscillation of issue 9); the chosen gains keep 40 deg with the multiplier capped at 1."""
    ac = PROFILE_RESPONSES["ardupilot"]
    assert margins(2.0, 2.0, ac, DT).phase_margin_deg < 0 and margins(6.0, 6.0, ac, DT).phase_margin_deg < 0
    chosen = choose_gains(ac, DT, 40.0, 0.5)
    assert chosen.schedule_s_max == 1.0
    assert margins(chosen.kp_xy, chosen.kd_xy, ac, DT).phase_margin_deg == pytest.approx(40.0, abs=0.5)
    assert chosen.lead_samples[1] > 2 and chosen.qfilter_hz < 10.0
    fast = choose_gains(AttitudeResponse(0.01, 60.0), DT, 40.0, 0.5)      # a fast vehicle keeps the multiplier
    assert fast.schedule_s_max == 3.0 and fast.kd_xy > chosen.kd_xy


def test_command_shaper_delays_and_lags() -> None:
    sh = AttitudeCommandShaper(0.04, 6.5, DT)
    out = [sh.shape(0.1 if i >= 10 else 0.0, 0.0)[0] for i in range(200)]
    assert out[13] == 0.0 and out[14] > 0.0                             # 4 periods late
    k = 14 + int(round(1 / 6.5 / DT))
    assert out[k] == pytest.approx(0.1 * (1 - math.exp(-1)), rel=0.1)   # one time constant later: 63 %
    assert out[-1] == pytest.approx(0.1, rel=1e-3)
