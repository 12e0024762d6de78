"""Disturbances (eq. 5.2, random bounded) and measurement noise: signs, repeatability, bounds."""
from __future__ import annotations

import math

import numpy as np
import pytest

from sitl_plant.disturbances import (
    Disturbance,
    MeasurementNoise,
    NoDisturbance,
    RandomBoundedDisturbance,
    RepetitiveDisturbance,
    make_disturbance,
)
from sitl_plant.inner_loop import AttitudeControlledPlant, AttitudeSetpoint
from sitl_plant.params import OS4
from sitl_plant.physics import make_state, simulate_rotor_commands, state_derivative

P = OS4
HOVER = P.hover_omega_rad_s


def test_repetitive_enters_the_plant_as_eq_4_75_subtracts_it() -> None:
    """Eq. 4.75 (Z up): Zdd = -g + T/m - d1, and phi/theta/psi accelerations get -d2, -d3, -d4,
    with eq. 5.2's D = 10 + 20 sin(2 pi t), d1 = 0.1 D, d2 = d3 = D, d4 = 0.001 D."""
    dist = RepetitiveDisturbance()
    x = make_state(rotor_omega_rad_s=(HOVER,) * 4)
    for t in (0.0, 0.1, 0.25, 0.6, 0.75, 3.3):
        big_d = 10.0 + 20.0 * math.sin(2 * math.pi * t)
        dx = state_derivative(x, [HOVER] * 4, P, dist.sample(np.array(t)))
        z_up_dd = -P.gravity_m_s2 + 4 * P.thrust_coeff_n_s2 * HOVER**2 / P.mass_kg - 0.1 * big_d
        assert -dx[5] == pytest.approx(z_up_dd, abs=1e-12)
        np.testing.assert_allclose(dx[10:13], [-big_d, -big_d, -0.001 * big_d], rtol=1e-12, atol=1e-12)
        down, ang = dist.accel(t)
        assert down == pytest.approx(0.1 * big_d) and ang[0] == pytest.approx(-big_d)


def test_repetitive_level_scales_and_is_a_pure_function_of_time() -> None:
    t = np.linspace(0.0, 5.0, 501)
    full, half = RepetitiveDisturbance().sample(t), RepetitiveDisturbance(level=0.5).sample(t)
    np.testing.assert_allclose(half, 0.5 * full, rtol=1e-15)
    np.testing.assert_array_equal(RepetitiveDisturbance().sample(t[::-1])[::-1], full)
    # the repetitive disturbance really is periodic with period 1 s: iteration k sees the same one
    np.testing.assert_allclose(RepetitiveDisturbance().sample(t + 7.0), full, atol=1e-10)


def test_open_loop_fall_under_the_vertical_disturbance_matches_its_double_integral() -> None:
    class DownOnly:
        """A user implementation of the Disturbance protocol: eq. 5.2's d1 only."""

        def sample(self, t_s: np.ndarray) -> np.ndarray:
            out = np.zeros(np.shape(t_s) + (4,))
            out[..., 0] = RepetitiveDisturbance().sample(t_s)[..., 0]
            return out

        def accel(self, t_s: float) -> tuple[float, np.ndarray]:
            return float(self.sample(np.array(t_s))[0]), np.zeros(3)

    d: Disturbance = DownOnly()
    x = simulate_rotor_commands(make_state(rotor_omega_rad_s=(HOVER,) * 4), [HOVER] * 4, 1000, P, disturbance=d)
    t = 1.0   # integral twice of 0.1 (10 + 20 sin 2 pi t) from rest
    expected = 0.1 * (5 * t**2 + 20 * (t / (2 * math.pi) - math.sin(2 * math.pi * t) / (4 * math.pi**2)))
    assert x[2] == pytest.approx(expected, rel=1e-9)


def test_random_is_repeatable_with_a_seed_and_order_independent() -> None:
    t = np.linspace(0.0, 120.0, 20001)
    a = RandomBoundedDisturbance(seed=7).sample(t)
    b = RandomBoundedDisturbance(seed=7).sample(t[::-1])[::-1]
    np.testing.assert_array_equal(a, b)
    c = RandomBoundedDisturbance(seed=7).with_seed(8).sample(t)
    assert np.abs(a - c).max() > 0.5
    # a query at a single time agrees with the vectorized one
    down, ang = RandomBoundedDisturbance(seed=7).accel(float(t[1234]))
    np.testing.assert_allclose([down, *ang], a[1234])


def test_random_is_bounded_uses_its_band_and_is_continuous() -> None:
    amp = (0.5, 3.0, 2.0, 0.01)
    dist = RandomBoundedDisturbance(seed=3, level=2.0, amplitude=amp, knot_rate_hz=20.0)
    dt = 1e-3
    t = np.arange(0.0, 200.0, dt)
    v = dist.sample(t)
    bound = 2.0 * np.array(amp)
    assert np.all(np.abs(v) <= bound + 1e-12)
    assert np.all(np.abs(v).max(axis=0) > 0.9 * bound)                # fills the band
    assert np.all(np.abs(v.mean(axis=0)) < 0.05 * bound)              # zero mean
    # linear interpolation of knots: slope at most 2 * bound * knot rate
    assert np.all(np.abs(np.diff(v, axis=0)).max(axis=0) <= 2 * bound * 20.0 * dt + 1e-12)
    with pytest.raises(ValueError, match="t_s >= 0"):
        dist.sample(np.array([-1.0]))


def test_plant_runs_repeat_exactly_with_the_same_disturbance_seed() -> None:
    def run(seed: int) -> np.ndarray:
        plant = AttitudeControlledPlant(disturbance=RandomBoundedDisturbance(seed=seed))
        plant.reset(pos_ned_m=(0.0, 0.0, -10.0))
        for _ in range(100):
            plant.advance(AttitudeSetpoint(thrust_n=plant.hover_thrust_n), 10)
        return plant.state

    a, b, c = run(11), run(11), run(12)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a[:3] - c[:3]).max() > 1e-4


def test_plant_attitude_loop_under_repetitive_disturbance_settles_at_the_static_offset() -> None:
    """A constant roll disturbance -D0 against eq. 4.78's PD settles at phi = -D0 / (a11 Kp)."""
    const = RepetitiveDisturbance(offset=10.0, amplitude=0.0)
    plant = AttitudeControlledPlant(disturbance=const)
    plant.reset(pos_ned_m=(0.0, 0.0, -10.0))
    for _ in range(1000):
        plant.advance(AttitudeSetpoint(thrust_n=plant.hover_thrust_n), 10)
    a11 = P.arm_length_m / P.ixx_kg_m2
    assert plant.euler_rad[0] == pytest.approx(-10.0 / (a11 * 5.0), rel=0.01)


def test_make_disturbance_and_no_disturbance() -> None:
    assert isinstance(make_disturbance("repetitive", level=0.3), RepetitiveDisturbance)
    assert make_disturbance("random", seed=4) == RandomBoundedDisturbance(seed=4)
    np.testing.assert_array_equal(NoDisturbance().sample(np.zeros((2, 3))), np.zeros((2, 3, 4)))
    with pytest.raises(ValueError, match="known: none, repetitive, random"):
        make_disturbance("gusty")


def test_measurement_noise_is_seeded_and_has_the_configured_std() -> None:
    noise = MeasurementNoise(position_std_m=0.005, attitude_std_rad=math.radians(0.2), seed=9)
    g1, g2 = noise.generator(), noise.generator()
    pos = np.array([1.0, 2.0, -3.0])
    draws = np.array([g1.position_ned_m(pos) for _ in range(20000)])
    np.testing.assert_array_equal(draws[0], g2.position_ned_m(pos))
    np.testing.assert_allclose(draws.mean(axis=0), pos, atol=3e-4)
    np.testing.assert_allclose(draws.std(axis=0), 0.005, rtol=0.03)
    e = np.array([0.1, 0.2, 0.3])
    angles = np.array([g1.euler_rad(e) for _ in range(20000)])
    np.testing.assert_allclose(angles.std(axis=0), math.radians(0.2), rtol=0.03)
    q = g1.q_wxyz(e)
    assert abs(np.linalg.norm(q) - 1.0) < 1e-12
    silent = MeasurementNoise().generator()
    np.testing.assert_array_equal(silent.position_ned_m(pos), pos)
    with pytest.raises(ValueError):
        MeasurementNoise(position_std_m=-1.0)
