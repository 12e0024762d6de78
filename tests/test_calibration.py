"""``sitl-plant --calibrated``: the reported state carries the real autopilot's estimator traits."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from sitl_plant.__main__ import build_parser, config_from_args
from sitl_plant.disturbances import MeasurementNoise
from sitl_plant.params_table import ParamTable, build_specs
from sitl_plant.personality import CALIBRATIONS, personality
from sitl_plant.reported import StateReporter
from sitl_plant.vehicle import Vehicle
from sitl_plant.wander import PositionWander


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


def _vehicle(argv: list[str], airborne: bool = True) -> Vehicle:
    """A plant vehicle as the server builds it, hovering 2 m up (or on the ground)."""
    from sitl_plant.params import OS4
    cfg = config_from_args(build_parser().parse_args(argv))
    v = Vehicle(cfg, personality(cfg.autopilot), ParamTable(build_specs(cfg, OS4, {})))
    if airborne:
        v.iteration_reset((0.0, 0.0, -2.0), 0.0, hover=True)
    return v


def _reported_minus_true(vehicle: Vehicle, seconds: float, every_s: float = 0.01) -> np.ndarray:
    """Reported minus true position (N, E, D m; the true height scaled by the calibration's height scale) of a
    vehicle held still, sampled on its own ticks."""
    step = int(round(every_s * 1e6 / vehicle.dt_us))
    scale = np.array([1.0, 1.0, vehicle.cfg.height_scale])
    rows = []
    for tick in range(0, int(seconds * 1e6 / vehicle.dt_us), step):
        vehicle.tick = tick
        rows.append(vehicle.reported().pos_ned_m - vehicle.plant.pos_ned_m * scale)
    return np.array(rows)


def test_the_calibrated_wander_reaches_the_reported_position_with_arducopters_sigma() -> None:
    """sitl_plant/wander.py through the vehicle's reporter: the reported position less the true one has the
    calibration's sd per axis (ArduCopter's in flight, 4.9-9.9 mm) and is smooth (its sd over 1 s windows
    a fraction of that, as ArduCopter's 0.2-1.5 mm); the reported velocity carries none of it; seeded."""
    cal = CALIBRATIONS["ardupilot"]
    assert min(cal.position_wander_m) > 0.003
    d = _reported_minus_true(_vehicle(["--autopilot", "ardupilot", "--calibrated"]), 1500.0)
    sd = d.std(axis=0)
    assert sd == pytest.approx(cal.position_wander_m, rel=0.15), sd
    one_s = np.median([d[i:i + 100].std(axis=0) for i in range(0, len(d) - 100, 100)], axis=0)
    assert np.all(one_s < 0.4 * np.array(cal.position_wander_m)), one_s
    again = _reported_minus_true(_vehicle(["--autopilot", "ardupilot", "--calibrated"]), 5.0)
    assert np.array_equal(again, d[:len(again)])
    v = _vehicle(["--autopilot", "ardupilot", "--calibrated"])
    v.tick = 5000
    assert np.allclose(v.reported().vel_ned_m_s, np.array(cal.velocity_bias_ned_m_s))


def test_the_wander_holds_still_on_the_ground_is_off_without_calibration_and_can_be_switched_off() -> None:
    """On the ground (ArduCopter's estimate at rest: 0.1-0.2 mm within 3 s) the ground station's rest noise, and
    so its settle criterion, stay as before; the ideal plant and ``--position-wander-m 0,0,0`` have none."""
    grounded = _reported_minus_true(_vehicle(["--autopilot", "ardupilot", "--calibrated"], airborne=False), 30.0)
    assert np.abs(grounded).max() < 5e-4, np.abs(grounded).max()      # the white noise only (0.04 mm)
    off = ["--autopilot", "ardupilot", "--calibrated", "--position-wander-m", "0,0,0"]
    for argv in (["--autopilot", "ardupilot"], off):
        d = _reported_minus_true(_vehicle(argv), 30.0)
        assert np.abs(d).max() < 5e-4, (argv, np.abs(d).max())
    with pytest.raises(ValueError, match="tau"):
        PositionWander((0.001, 0.001, 0.001), (1.0, 0.0, 1.0))
