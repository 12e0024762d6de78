"""A periodic residual in the hold (ilc_gcs/vehicles/periodic.py): detected from the position error alone,
cancelled in the hold, and the phase every iteration after the first waits for. Deterministic: synthetic
signals with seeded noise, and the hold's cascade on the physical plant in process with eq. 5.2 on the plant's
clock through 5 control periods of transport delay (the delayed link's 20 + 20 ms and the half period)."""
from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from ilc_gcs.config import ConfigError, load_config
from ilc_gcs.vehicles.hold import HoldGains, RateFeedforward, hold_command, periodic_hold
from ilc_gcs.vehicles.periodic import (
    PeriodicFeedforward,
    PeriodicHold,
    PeriodicSettings,
    detect_periodic,
    hold_response,
    phase_wait_steps,
)
from protocol.frames import euler_rates_from_body_rates
from sitl_plant.disturbances import make_disturbance
from sitl_plant.inner_loop import AttitudeControlledPlant, AttitudeGains, AttitudeSetpoint
from sitl_plant.params import QuadParams

pytestmark = pytest.mark.timeout(120)
DT_S = 0.01
TOLS_M = (0.003, 0.003, 0.003)


def _signal(period_s: float, amp_m: tuple[float, float, float], noise_m: float, seconds: float = 4.0,
            t0_s: float = 12.345) -> tuple[np.ndarray, np.ndarray]:
    """Samples one control period apart from vehicle time t0_s: a sine per axis (phases 0, 1, 2 rad), a decaying
    approach on N and seeded white noise."""
    t = t0_s + np.arange(int(round(seconds / DT_S))) * DT_S
    rng = np.random.default_rng(7)
    w = 2 * math.pi / period_s
    x = np.column_stack([a * np.cos(w * t + ph) for a, ph in zip(amp_m, (0.0, 1.0, 2.0), strict=True)])
    x[:, 0] += 0.05 * np.exp(-(t - t0_s) / 1.5)
    return t, x + noise_m * rng.standard_normal(x.shape)


def test_a_periodic_residual_is_found_with_its_period_and_amplitude() -> None:
    t, x = _signal(1.0, (0.006, 0.003, 0.030), 0.0005)
    found = detect_periodic(t, x, PeriodicSettings(), TOLS_M)
    assert found is not None
    assert found.period_s == pytest.approx(1.0, abs=0.01)
    assert found.amplitude_m[2] == pytest.approx(0.030, rel=0.05) and found.amplitude_m[1] < 0.005
    assert found.correlation >= 0.8
    assert re.match(r"period 0\.99\d\d s \(autocorrelation 0\.9\d\), amplitude \(\d\.\d, \d\.\d, 30\.0\) mm",
                    found.describe())
    t, x = _signal(0.37, (0.0, 0.0, 0.010), 0.0005)         # another period: found, not assumed
    found = detect_periodic(t, x, PeriodicSettings(), TOLS_M)
    assert found is not None and found.period_s == pytest.approx(0.37, abs=0.005)


@pytest.mark.parametrize("case", ["noise", "approach", "small", "short"])
def test_nothing_is_found_where_there_is_no_periodic_residual_to_act_on(case: str) -> None:
    if case == "noise":                 # white noise above the tolerance, no period
        t, x = _signal(1.0, (0.0, 0.0, 0.0), 0.01)
    elif case == "approach":            # the decaying approach alone
        t, x = _signal(1.0, (0.0, 0.0, 0.0), 0.0002)
    elif case == "small":               # periodic, but within the settle tolerance: it settles anyway
        t, x = _signal(1.0, (0.001, 0.001, 0.002), 0.0002)
    else:                               # shorter than two of the longest periods looked for
        t, x = _signal(1.0, (0.0, 0.0, 0.03), 0.0002, seconds=3.0)
    assert detect_periodic(t, x, PeriodicSettings(), TOLS_M) is None


def test_the_phase_wait_returns_to_the_reference_within_one_period() -> None:
    assert phase_wait_steps(0.0, 0.0, 1.0, DT_S) == 0
    assert phase_wait_steps(0.0, math.pi / 2, 1.0, DT_S) == 25          # a quarter period ahead
    assert phase_wait_steps(math.pi / 2, 0.0, 1.0, DT_S) == 75          # just past it: wait for the next one
    assert phase_wait_steps(1e-9, 0.0, 1.0, DT_S) == 0                  # rounds to now, never a whole period
    assert all(0 <= phase_wait_steps(p, 0.3, 0.8, DT_S) < 80 for p in np.linspace(-7, 7, 101))


def test_later_iterations_start_at_the_first_ones_phase_on_the_vehicle_clock() -> None:
    hold = PeriodicHold(PeriodicSettings(), lambda w: (1 + 0j,) * 3, 0.3, lambda s: None)
    assert hold.start_wait_steps(5.0, DT_S) == 0                        # nothing detected: nothing changes
    ff = PeriodicFeedforward(1.0, (1 + 0j,) * 3, 0.5)
    ff.coef[2], ff.updates = 0.8j, 4
    hold.feedforward = ff
    assert hold.start_wait_steps(100.27, DT_S) == 0                     # the first: its phase is the reference
    for t_s in (103.0, 140.55, 177.9):                                  # later: the same phase of the period
        n = hold.start_wait_steps(t_s, DT_S)
        assert 0 <= n < 100 and (t_s + n * DT_S - 100.27) % 1.0 == pytest.approx(0.0, abs=DT_S / 2 + 1e-9)


def _hold_in_process(periodic: PeriodicHold | None, seconds: float, delay_periods: int = 5) -> np.ndarray:
    """The hold from 0.3 m off in N and E at 2 m with eq. 5.2 on the plant's clock; position error per period."""
    params, gains, target = QuadParams(), HoldGains(), np.array([0.0, 0.0, -2.0])
    plant = AttitudeControlledPlant(params, AttitudeGains(), 1000.0, make_disturbance("repetitive", 1.0, 0))
    plant.reset(pos_ned_m=(0.3, -0.3, -2.0))
    integral, ff, line, out = np.zeros(3), RateFeedforward(DT_S), [], []
    for i in range(int(round(seconds / DT_S))):
        state = plant.vehicle_state()
        err = state.pos_ned_m() - target
        out.append(err)
        extra = None
        if periodic is not None:
            periodic.observe(i * DT_S, err, TOLS_M, DT_S)
            extra = periodic.accel(i * DT_S)
        roll, pitch, a = hold_command(state, target, 0.0, gains, params.gravity_m_s2, integral, DT_S, extra)
        droll, dpitch, dyaw = euler_rates_from_body_rates(roll, pitch, *(ff.rates(roll, pitch) or (0.0, 0.0, 0.0)))
        line.append(AttitudeSetpoint(roll, pitch, 0.0, droll, dpitch, dyaw, thrust_n=params.mass_kg * a))
        plant.advance(line.pop(0) if len(line) > delay_periods else line[0], 10)
    return np.asarray(out)


def test_the_hold_cancels_eq_5_2_on_the_plants_clock_through_a_delay() -> None:
    """Without: z +-67 mm about a 60 mm offset at 1 Hz (the integral only runs below 3 cm/s, the push keeps z
    faster); with: detected, cancelled, z within 1 mm over the last 3 s of 40 and the period found to 1e-4."""
    said: list[str] = []
    plain = _hold_in_process(None, 40.0)
    periodic = periodic_hold(PeriodicSettings(), HoldGains(), said.append)
    cancelled = _hold_in_process(periodic, 40.0)
    assert np.ptp(plain[-300:, 2]) > 0.1
    assert len(said) == 1 and re.search(r"period \d\.\d{4} s", said[0]), said
    assert periodic.feedforward is not None and periodic.feedforward.period_s == pytest.approx(1.0, abs=1e-4)
    assert np.abs(cancelled[-300:, 2]).max() < 1e-3, np.abs(cancelled[-300:, 2]).max()
    off = PeriodicHold(PeriodicSettings(enabled=False), lambda w: (1 + 0j,) * 3, 0.3, said.append)
    assert np.array_equal(_hold_in_process(off, 10.0), plain[:1000])      # switched off: the plain hold


def test_the_hold_response_is_the_cascades_closed_loop() -> None:
    g = hold_response(2 * math.pi, 2.5, 5.0, 4.0)
    assert abs(g) == pytest.approx(1 / abs(complex(12.5 - 4 * math.pi ** 2, 10 * math.pi - 4 / (2 * math.pi))))
    assert abs(g) * 1.0 == pytest.approx(0.024, abs=0.001)               # 24 mm per m/s^2 at 1 Hz (the xfail's)


def test_the_periodic_keys_are_read_and_checked(tmp_path: Path) -> None:
    from ilc_gcs.fly.command import _periodic
    path = tmp_path / "c.toml"
    path.write_text("[settle]\nperiodic = false\nperiodic_window_s = 6\nperiodic_feedforward_gain = 0.3\n")
    got = _periodic(load_config(path))
    assert got == PeriodicSettings(enabled=False, window_s=6.0, feedforward_gain=0.3)
    path.write_text("[settle]\nperiodic_window_s = 3\n")              # shorter than 2 x max_period_s
    with pytest.raises(ConfigError, match=r"\[settle\].*window_s"):
        _periodic(load_config(path))


def test_an_iterations_setpoint_carries_the_cancellation_only_once_one_is_found() -> None:
    from dataclasses import replace

    from protocol.types import AttitudeThrustTarget
    target = AttitudeThrustTarget(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 9.81)
    hold = PeriodicHold(PeriodicSettings(), lambda w: (1 + 0j,) * 3, 0.3, lambda s: None)
    assert hold.corrected(target, 3.0, 0.0, 9.81) == target                 # nothing detected: unchanged
    ff = PeriodicFeedforward(1.0, (1 + 0j,) * 3, 0.5)
    ff.coef[:], ff.updates = (0.2, -0.1j, 2.0), 3           # N 0.2 cos, E 0.1 sin, D 2 cos (m/s^2)
    hold.feedforward = ff
    out = hold.corrected(target, 2.0, 0.0, 9.81)                            # cos = 1, sin = 0 at whole periods
    assert out.specific_thrust_m_s2 == pytest.approx(9.81 - 2.0)            # 2 m/s^2 down: less thrust
    assert out.pitch_rad == pytest.approx(-0.2 / 9.81) and out.roll_rad == pytest.approx(0.0, abs=1e-12)
    assert out.roll_rate_rad_s == pytest.approx(2 * math.pi * 0.1 / 9.81)   # E's rate: 0.1 w cos
    turned = hold.corrected(target, 2.0, math.pi / 2, 9.81)                 # facing east: north is to the left
    assert turned.roll_rad == pytest.approx(-0.2 / 9.81) and abs(turned.pitch_rad) < 1e-12
    hold.settings = replace(hold.settings, in_iteration=False)
    assert hold.corrected(target, 2.0, 0.0, 9.81) == target


def test_the_holds_trim_turns_with_the_vehicle_in_the_body_frame_and_stays_put_in_ned() -> None:
    from dataclasses import replace

    from protocol.types import AttitudeThrustTarget
    target = AttitudeThrustTarget(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 9.81)
    hold = PeriodicHold(PeriodicSettings(), lambda w: (1 + 0j,) * 3, 0.3, lambda s: None)
    ff = PeriodicFeedforward(1.0, (1 + 0j,) * 3, 0.5)
    ff.updates = 3                                          # found, nothing periodic left: the trim alone
    hold.feedforward = ff
    hold.set_trim(np.array([0.0, 0.7, -0.9]), -math.pi / 2)    # settled facing west: east is behind it
    assert hold.trim_forward_right_m_s2(0.0) == pytest.approx((-0.7, 0.0), abs=1e-12)
    for yaw in (-math.pi / 2, -0.3, 0.0, 1.0):               # body (default): the same tilt whatever the heading
        out = hold.corrected(target, 2.0, yaw, 9.81)
        assert out.pitch_rad == pytest.approx(0.7 / 9.81) and out.roll_rad == pytest.approx(0.0, abs=1e-12)
        assert out.specific_thrust_m_s2 == pytest.approx(9.81 + 0.9)
    hold.settings = replace(hold.settings, trim_frame="ned")  # fixed in NED: turned with the measured heading
    out = hold.corrected(target, 2.0, 0.0, 9.81)                # facing north: east is to the right
    assert out.roll_rad == pytest.approx(0.7 / 9.81) and out.pitch_rad == pytest.approx(0.0, abs=1e-12)
    assert hold.corrected(target, 2.0, -math.pi / 2, 9.81).pitch_rad == pytest.approx(0.7 / 9.81)
    with pytest.raises(ValueError, match="trim_frame"):
        PeriodicSettings(trim_frame="world")


def test_a_later_settles_trim_moves_the_trim_by_the_gain_in_its_frame() -> None:
    hold = PeriodicHold(PeriodicSettings(trim_gain=0.1), lambda w: (1 + 0j,) * 3, 0.3, lambda s: None)
    hold.set_trim(np.array([0.0, 0.7, -0.9]), -math.pi / 2)      # the first is taken whole: 0.7 behind
    assert hold.trim_forward_right_m_s2(0.0) == pytest.approx((-0.7, 0.0), abs=1e-12)
    hold.set_trim(np.array([0.8, 0.0, -1.9]), math.pi)            # facing south: 0.8 behind, settled 0.1 more
    assert hold.trim_forward_right_m_s2(0.0) == pytest.approx((-0.71, 0.0), abs=1e-12)   # 10 % of the step
    assert hold.trim_yaw_rad == math.pi and hold.trim_accel_ned_m_s2[2] == pytest.approx(-1.0)
    hold.settings = PeriodicSettings(trim_gain=1.0)             # 1: each settle's own, as before
    hold.set_trim(np.array([0.0, -0.3, -0.9]), math.pi / 2)
    assert hold.trim_forward_right_m_s2(0.0) == pytest.approx((-0.3, 0.0), abs=1e-12)
    with pytest.raises(ValueError, match="trim_gain"):
        PeriodicSettings(trim_gain=1.5)
