"""``sitl-plant --calibrated``: the reported state carries the real autopilot's estimator traits."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from sitl_plant.__main__ import build_parser, config_from_args
from sitl_plant.disturbances import MeasurementNoise
from sitl_plant.reported import StateReporter


def plant_at(down_m: float, vd_m_s: float) -> SimpleNamespace:
    return SimpleNamespace(pos_ned_m=np.array([1.0, 2.0, down_m]), vel_ned_m_s=np.array([0.1, 0.2, vd_m_s]),
                           euler_rad=np.zeros(3), q_wxyz=np.array([1.0, 0.0, 0.0, 0.0]), omega_frd_rad_s=np.zeros(3))


def test_height_scale_scales_the_reported_down_position_not_the_velocity() -> None:
    rep = StateReporter(MeasurementNoise(0.0, 0.0, 1, 0.0), (0.0, 0.0, 0.0), height_scale=1.01)
    r = rep.at(1, plant_at(-12.0, -2.0))          # type: ignore[arg-type]
    assert r.pos_ned_m[2] == pytest.approx(-12.12) and r.pos_ned_m[:2].tolist() == [1.0, 2.0]
    assert r.vel_ned_m_s.tolist() == [0.1, 0.2, -2.0]      # so dp/dt and v disagree by 1 % of the climb rate


def test_the_ardupilot_calibration_reaches_the_plant_and_bad_scales_are_refused() -> None:
    args = build_parser().parse_args(["--autopilot", "ardupilot", "--calibrated"])
    cfg = config_from_args(args)
    assert cfg.height_scale > 1.0 and cfg.attitude_delay_s > 0 and cfg.noise_pos_m < 1e-4
    plain = config_from_args(build_parser().parse_args(["--autopilot", "ardupilot"]))
    assert plain.height_scale == 1.0 and plain.noise_pos_m == 0.0
    from dataclasses import replace
    with pytest.raises(ValueError, match="height_scale"):
        replace(cfg, height_scale=0.0)
