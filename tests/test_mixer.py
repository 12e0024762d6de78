"""Mixer (eq. 4.77) and forward map: physics of the '+' layout, round trip, saturation."""
from __future__ import annotations

import numpy as np
import pytest

from sitl_plant.mixer import (
    ALLOCATION_MATRIX,
    MIX_COLLECTIVE_SHIFTED,
    MIX_ROLL_PITCH_SCALED,
    MIX_UNSATURATED,
    MIX_YAW_SCALED,
    forward,
    mix,
)
from sitl_plant.params import OS4

P = OS4
L, B, D = P.arm_length_m, P.thrust_coeff_n_s2, P.drag_coeff_nm_s2
# '+' layout in FRD: 1 front, 2 right, 3 back, 4 left; 1 and 3 spin about +z body, 2 and 4 about -z
ROTOR_POS_FRD = np.array([[L, 0, 0], [0, L, 0], [-L, 0, 0], [0, -L, 0]], dtype=float)
SPIN_DIR = np.array([1.0, -1.0, 1.0, -1.0])


def wrench_from_first_principles(omega: np.ndarray) -> tuple[float, np.ndarray]:
    """Sum of r_i x F_i with F_i = -b Omega_i^2 z_body, plus drag reactions -spin_i d Omega_i^2 z_body."""
    tau = np.zeros(3)
    thrust = 0.0
    for i in range(4):
        f = np.array([0.0, 0.0, -B * omega[i] ** 2])
        tau += np.cross(ROTOR_POS_FRD[i], f)
        tau[2] += -SPIN_DIR[i] * D * omega[i] ** 2
        thrust += B * omega[i] ** 2
    return thrust, tau


def test_forward_map_is_the_plus_layout_in_frd() -> None:
    rng = np.random.default_rng(1)
    for _ in range(20):
        omega = rng.uniform(0, P.omega_max_rad_s, 4)
        thrust, tau = forward(omega, P)
        t_ref, tau_ref = wrench_from_first_principles(omega)
        assert thrust == pytest.approx(t_ref, rel=1e-12)
        np.testing.assert_allclose(tau, tau_ref, rtol=1e-12, atol=1e-15)
        # eq. 4.77: u = A Omega^2, thrust = b u1, tau = (l b u2, l b u3, -d u4)
        u = ALLOCATION_MATRIX @ omega**2
        np.testing.assert_allclose([thrust, *tau], [B * u[0], L * B * u[1], L * B * u[2], -D * u[3]], rtol=1e-12)


def test_mix_then_forward_reproduces_unsaturated_demands() -> None:
    rng = np.random.default_rng(2)
    hover = P.mass_kg * P.gravity_m_s2
    for _ in range(50):
        thrust = rng.uniform(0.6, 1.4) * hover
        tau = rng.uniform(-1, 1, 3) * np.array([0.2, 0.2, 0.005])
        omega, status = mix(thrust, tau, P)
        assert status == MIX_UNSATURATED
        t_back, tau_back = forward(omega, P)
        assert t_back == pytest.approx(thrust, rel=1e-10)
        np.testing.assert_allclose(tau_back, tau, rtol=1e-9, atol=1e-12)


def test_hover_mix_gives_hover_rotor_speed() -> None:
    omega, status = mix(P.mass_kg * P.gravity_m_s2, [0, 0, 0], P)
    assert status == MIX_UNSATURATED
    np.testing.assert_allclose(omega, np.sqrt(P.mass_kg * P.gravity_m_s2 / (4 * B)), rtol=1e-12)
    assert omega[0] == pytest.approx(201.85, abs=0.01)


def test_collective_moves_first_and_differentials_are_kept() -> None:
    # near full thrust with a roll demand: the torque is delivered exactly, the thrust gives way
    tau = np.array([0.4, -0.1, 0.0])
    omega, status = mix(0.99 * P.max_total_thrust_n, tau, P)
    assert status == MIX_COLLECTIVE_SHIFTED
    assert np.all(omega <= P.omega_max_rad_s + 1e-9) and np.all(omega >= 0)
    thrust, tau_back = forward(omega, P)
    np.testing.assert_allclose(tau_back, tau, rtol=1e-9, atol=1e-12)
    assert thrust < 0.99 * P.max_total_thrust_n
    # at zero (and negative) thrust demand the collective is raised to keep the torque
    for demand in (0.0, -3.0):
        omega, status = mix(demand, tau, P)
        assert status == MIX_COLLECTIVE_SHIFTED
        thrust, tau_back = forward(omega, P)
        np.testing.assert_allclose(tau_back, tau, rtol=1e-9, atol=1e-12)
        assert thrust > 0.0
        assert omega.min() == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("thrust_n", [1e3, 5.0, 0.0, -1e3])
@pytest.mark.parametrize("tau", [(50.0, -20.0, 3.0), (-1e3, 0.0, 0.0), (0.0, 1e3, -1e3), (0.0, 0.0, 10.0)])
def test_saturation_stays_in_range_and_keeps_torque_sign(thrust_n: float, tau: tuple[float, float, float]) -> None:
    omega, status = mix(thrust_n, tau, P)
    assert status != MIX_UNSATURATED
    assert np.all(omega >= 0.0) and np.all(omega <= P.omega_max_rad_s)
    _, tau_back = forward(omega, P)
    for axis in range(3):
        if tau[axis] != 0.0:
            assert np.sign(tau_back[axis]) == np.sign(tau[axis]), (axis, tau_back)
            assert abs(tau_back[axis]) > 0.05 * min(abs(tau[axis]), 1e-3)
    # roll/pitch demands in a fixed ratio keep that ratio (scaling, not clipping per rotor)
    if tau[0] != 0.0 and tau[1] != 0.0:
        assert tau_back[0] / tau_back[1] == pytest.approx(tau[0] / tau[1], rel=1e-9)
    # the full differential span is used when roll/pitch alone overflow
    if status == MIX_ROLL_PITCH_SCALED:
        assert omega.max() == pytest.approx(P.omega_max_rad_s) and omega.min() == pytest.approx(0.0, abs=1e-6)


def test_yaw_gives_way_before_roll_and_pitch() -> None:
    tau = np.array([0.3, 0.2, 0.5])          # roll/pitch fit, yaw cannot
    omega, status = mix(P.mass_kg * P.gravity_m_s2, tau, P)
    assert status == MIX_YAW_SCALED
    _, tau_back = forward(omega, P)
    np.testing.assert_allclose(tau_back[:2], tau[:2], rtol=1e-9)
    assert 0.0 < tau_back[2] < tau[2]
    # and the yaw kept is the most that fits: the differential span fills [0, omega_max^2]
    s = omega**2
    assert s.max() - s.min() == pytest.approx(P.omega_max_rad_s**2, rel=1e-9)


def test_bad_input_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="tau_frd_nm"):
        mix(1.0, [0.0, 0.0], P)
    with pytest.raises(ValueError, match="finite"):
        mix(float("nan"), [0.0, 0.0, 0.0], P)
    with pytest.raises(ValueError, match="4 entries"):
        forward([1.0, 2.0, 3.0], P)
