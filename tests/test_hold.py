"""The ground station's position hold (ilc_gcs/vehicles/hold.py) on the physical plant in process: the
cascade of hold_command, with and without the rate of its own roll/pitch command (RateFeedforward),
against the plant's eq. 4.78 attitude law (Kp 5, Kd 7.5: an angle command without its rate is
followed at Kp/Kd = 0.67 1/s), optionally through a transport delay of whole control periods (the
20 ms + 20 ms of a delayed link and the half period: 5 periods)."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from ilc_gcs.vehicles.hold import HoldGains, RateFeedforward, hold_command
from protocol.frames import euler_rates_from_body_rates
from sitl_plant.disturbances import make_disturbance
from sitl_plant.inner_loop import AttitudeControlledPlant, AttitudeGains, AttitudeSetpoint
from sitl_plant.params import QuadParams

pytestmark = pytest.mark.timeout(120)
DT_S = 0.01
TARGET_NED_M = np.array([0.0, 0.0, -2.0])


def _hold(gains: HoldGains, delay_periods: int, seconds: float, disturbance: str = "none") -> np.ndarray:
    """Hold from 0.3 m off in north and east; the position (NED) every control period."""
    params = QuadParams()
    plant = AttitudeControlledPlant(params, AttitudeGains(), 1000.0, make_disturbance(disturbance, 1.0, 0))
    plant.reset(pos_ned_m=(0.3, -0.3, -2.0))
    integral = np.zeros(3)
    ff = RateFeedforward(DT_S, gains.rate_feedforward)
    line: list[AttitudeSetpoint] = []
    out = []
    for _ in range(int(round(seconds / DT_S))):
        state = plant.vehicle_state()
        out.append(state.pos_ned_m())
        roll, pitch, a = hold_command(state, TARGET_NED_M, 0.0, gains, params.gravity_m_s2, integral, DT_S)
        rates = ff.rates(roll, pitch) or (0.0, 0.0, 0.0)
        droll, dpitch, dyaw = euler_rates_from_body_rates(roll, pitch, *rates)
        line.append(AttitudeSetpoint(roll, pitch, 0.0, droll, dpitch, dyaw, thrust_n=params.mass_kg * a))
        plant.advance(line.pop(0) if len(line) > delay_periods else line[0], 10)
    return np.asarray(out)


@pytest.mark.parametrize("delay_periods", [0, 5])
def test_hold_with_rate_feedforward_settles(delay_periods: int) -> None:
    pos = _hold(HoldGains(), delay_periods, 20.0)
    last = np.abs(pos[-100:] - TARGET_NED_M).max()
    assert last < 3e-3, last                               # the settle criterion's 3 mm, over the last second
    assert np.abs(pos[:, :2]).max() < 0.31                 # no overshoot beyond the start offset


def test_hold_without_rate_feedforward_diverges_on_this_attitude_law() -> None:
    """What the rate is for: without it the x-y loop (Kv 3) runs far faster than the 0.67 1/s attitude
    response and oscillates up (measured: 3.6 m within 21 s from 0.3 m)."""
    pos = _hold(replace(HoldGains(), rate_feedforward=False), 0, 20.0)
    assert np.abs(pos[-300:, :2]).max() > 1.0


def test_rate_feedforward_is_the_command_rate() -> None:
    ff = RateFeedforward(DT_S)
    assert ff.rates(0.0, 0.0) == (0.0, 0.0, 0.0)
    rates = ff.rates(0.01, -0.02)
    assert rates is not None
    p, q, r = rates
    assert p == pytest.approx(1.0) and q == pytest.approx(-2.0, rel=1e-3) and abs(r) < 0.03
    assert RateFeedforward(DT_S, enabled=False).rates(0.1, 0.1) is None
    assert math.isfinite(p)


def test_rate_feedforward_is_clamped_and_restarts_after_a_skip() -> None:
    """A jump of the command (a stale stretch of states, a skip of the stepper) is not a rate kick."""
    ff = RateFeedforward(0.01, True, max_rate_rad_s=3.0)
    ff.rates(math.radians(-15.0), 0.0)
    p, q, _ = ff.rates(math.radians(15.0), 0.0) or (0.0, 0.0, 0.0)     # 30 deg in one period: 52 rad/s unclamped
    assert p == pytest.approx(3.0, rel=1e-3) and abs(q) < 1e-9
    ff.reset()
    assert ff.rates(0.3, 0.2) == (0.0, 0.0, 0.0)
