"""Rigid-body plant (eqs. 3.6-3.12 in NED/FRD), RK4, and the attitude-controlled plant."""
from __future__ import annotations

import math

import numpy as np
import pytest

from protocol.frames import euler_rates_from_body_rates, euler_to_quaternion, quaternion_to_euler
from sitl_plant.inner_loop import AttitudeControlledPlant, AttitudeGains, AttitudeSetpoint
from sitl_plant.mixer import mix
from sitl_plant.params import OS4
from sitl_plant.physics import (
    PlantModel,
    euler_rates_into,
    make_state,
    quat_to_euler_into,
    simulate_rotor_commands,
    state_derivative,
)

P = OS4
G = P.gravity_m_s2
HOVER_OMEGA = P.hover_omega_rad_s
HOVER_THRUST = P.mass_kg * G


def rotation_body_to_ned(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


# ---------------------------------------------------------------- open-loop rigid body

def test_hover_rotor_speed_holds_altitude_for_2_s() -> None:
    assert HOVER_OMEGA == pytest.approx(201.85, abs=0.01)
    x0 = make_state(pos_ned_m=(1.0, -2.0, -10.0), rotor_omega_rad_s=(HOVER_OMEGA,) * 4)
    x = simulate_rotor_commands(x0, [HOVER_OMEGA] * 4, 2000, P)
    assert abs(x[2] - x0[2]) < 1e-6
    assert np.abs(x[3:6]).max() < 1e-6
    # 1 % above hover climbs: NED z decreases by about (2 * 1 % of g) t^2 / 2
    x = simulate_rotor_commands(x0, [HOVER_OMEGA * 1.01] * 4, 1000, P)
    assert x[2] - x0[2] == pytest.approx(-(1.01**2 - 1) * G / 2, rel=1e-6)


def test_free_fall_is_exact_and_rk4_integrates_constant_acceleration() -> None:
    x = simulate_rotor_commands(make_state(), [0.0] * 4, 1500, P)
    assert x[2] == pytest.approx(0.5 * G * 1.5**2, rel=1e-12)
    assert x[5] == pytest.approx(G * 1.5, rel=1e-12)


@pytest.mark.parametrize("roll_deg", [5.0, 20.0, -30.0])
def test_positive_roll_at_hover_over_cos_accelerates_east_by_g_tan(roll_deg: float) -> None:
    phi = math.radians(roll_deg)
    omega, status = mix(HOVER_THRUST / math.cos(phi), [0.0, 0.0, 0.0], P)
    assert status == 0
    x = make_state(q_wxyz=euler_to_quaternion(phi, 0.0, 0.0), rotor_omega_rad_s=omega)
    dx = state_derivative(x, omega, P)
    assert dx[4] == pytest.approx(G * math.tan(phi), rel=1e-9)
    assert abs(dx[3]) < 1e-12 and abs(dx[5]) < 1e-9


@pytest.mark.parametrize("pitch_deg", [5.0, 20.0, -15.0])
def test_positive_pitch_accelerates_south(pitch_deg: float) -> None:
    theta = math.radians(pitch_deg)
    omega, _ = mix(HOVER_THRUST / math.cos(theta), [0.0, 0.0, 0.0], P)
    x = make_state(q_wxyz=euler_to_quaternion(0.0, theta, 0.0), rotor_omega_rad_s=omega)
    dx = state_derivative(x, omega, P)
    assert dx[3] == pytest.approx(-G * math.tan(theta), rel=1e-9)
    assert abs(dx[4]) < 1e-12 and abs(dx[5]) < 1e-9


def eq_3_12_thesis_z_up(phi: float, theta: float, rates: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """Right-hand side of eq. 3.12 (Z up, X north, Y east), written from the thesis text:
    returns (Xdd, Ydd, Zdd, phi_dd, theta_dd, psi_dd). Rotor speeds constant (dOmega_r/dt = 0)."""
    b, arm, d, m, jr = P.thrust_coeff_n_s2, P.arm_length_m, P.drag_coeff_nm_s2, P.mass_kg, P.rotor_inertia_kg_m2
    ixx, iyy, izz = P.ixx_kg_m2, P.iyy_kg_m2, P.izz_kg_m2
    o1, o2, o3, o4 = omega
    dphi, dtheta, dpsi = rates
    sum_thrust = b * (o1**2 + o2**2 + o3**2 + o4**2)
    om_r = o1 - o2 + o3 - o4
    return np.array([
        -math.sin(theta) * math.cos(phi) * sum_thrust / m,
        math.sin(phi) * sum_thrust / m,
        -G + math.cos(theta) * math.cos(phi) * sum_thrust / m,
        (dtheta * dpsi * (iyy - izz) - dtheta * om_r * jr + arm * b * (-o2**2 + o4**2)) / ixx,
        (dphi * dpsi * (izz - ixx) + dphi * om_r * jr + arm * b * (o1**2 - o3**2)) / iyy,
        (dtheta * dphi * (ixx - iyy) + sum((-1) ** i * d * omega[i - 1] ** 2 for i in range(1, 5))) / izz,
    ])


@pytest.mark.parametrize("case", range(4))
def test_agrees_with_eq_3_12_at_small_angles(case: int) -> None:
    rng = np.random.default_rng(100 + case)
    phi, theta = rng.uniform(-0.03, 0.03, 2)
    rates = rng.uniform(-2.0, 2.0, 3)               # large rates make the coupling terms count
    omega = rng.uniform(150.0, 260.0, 4)
    x = make_state(q_wxyz=euler_to_quaternion(phi, theta, 0.0), omega_frd_rad_s=rates, rotor_omega_rad_s=omega)
    dx = state_derivative(x, omega, P)
    ref = eq_3_12_thesis_z_up(phi, theta, rates, omega)
    # translation: NED (north, east, down) = thesis (X, Y, -Z); exact at psi = 0 (eq. 3.7 has no psi)
    np.testing.assert_allclose(dx[3:6], [ref[0], ref[1], -ref[2]], rtol=1e-10, atol=1e-12)
    # rotation: eq. 3.12 identifies the body rates with the Euler rates (small angles)
    np.testing.assert_allclose(dx[10:13], ref[3:6], rtol=1e-10, atol=1e-12)
    # the gyroscopic torque really is there: Omega_r != 0 and it moves roll by more than 1e-6
    assert abs(P.rotor_inertia_kg_m2 * rates[1] * (omega[0] - omega[1] + omega[2] - omega[3]) / P.ixx_kg_m2) > 1e-6


def test_torque_free_body_conserves_world_angular_momentum_and_energy() -> None:
    ixyz = np.diag([P.ixx_kg_m2, P.iyy_kg_m2, P.izz_kg_m2])
    w0 = np.array([3.0, -1.0, 2.0])
    x0 = make_state(q_wxyz=euler_to_quaternion(0.3, -0.2, 1.0), omega_frd_rad_s=w0)
    no_gyro = P.with_overrides(rotor_inertia_kg_m2=0.0)
    x = simulate_rotor_commands(x0, [0.0] * 4, 2000, no_gyro)
    l0 = rotation_body_to_ned(x0[6:10]) @ ixyz @ w0
    l1 = rotation_body_to_ned(x[6:10]) @ ixyz @ x[10:13]
    np.testing.assert_allclose(l1, l0, rtol=1e-8, atol=1e-10)
    assert x[10:13] @ ixyz @ x[10:13] == pytest.approx(w0 @ ixyz @ w0, rel=1e-9)
    assert abs(np.linalg.norm(x[6:10]) - 1.0) < 1e-12


def test_motor_lag_is_first_order() -> None:
    tm = 0.05
    lagged = P.with_overrides(motor_time_constant_s=tm)
    x0 = make_state(rotor_omega_rad_s=(HOVER_OMEGA,) * 4)
    cmd = np.full(4, 1.2 * HOVER_OMEGA)
    x = simulate_rotor_commands(x0, cmd, 50, lagged)           # t = tm
    expected = HOVER_OMEGA + 0.2 * HOVER_OMEGA * (1 - math.exp(-1.0))
    np.testing.assert_allclose(x[13:17], expected, rtol=1e-9)


def test_spin_up_reaction_conserves_yaw_angular_momentum() -> None:
    # negligible drag torque: only the rotor reaction acts on yaw, so Izz r + J_r Omega_r is constant
    p = P.with_overrides(motor_time_constant_s=0.02, drag_coeff_nm_s2=1e-15)
    x0 = make_state(rotor_omega_rad_s=(HOVER_OMEGA,) * 4)
    cmd = np.array([250.0, HOVER_OMEGA, 250.0, HOVER_OMEGA])        # rotors 1 and 3 spin up
    x = simulate_rotor_commands(x0, cmd, 300, p)
    d_omega_r = (x[13] - x0[13]) + (x[15] - x0[15])
    assert d_omega_r > 90.0
    assert x[12] == pytest.approx(-P.rotor_inertia_kg_m2 * d_omega_r / P.izz_kg_m2, rel=1e-6)


def test_linear_drag_gives_terminal_velocity() -> None:
    k = 0.8
    x = simulate_rotor_commands(make_state(), [0.0] * 4, 3000, P.with_overrides(linear_drag_n_s_m=k))
    tau = P.mass_kg / k
    assert x[5] == pytest.approx(G * tau * (1 - math.exp(-3.0 / tau)), rel=1e-9)


def test_compiled_euler_helpers_match_protocol_frames() -> None:
    rng = np.random.default_rng(5)
    e, r = np.empty(3), np.empty(3)
    for _ in range(20):
        angles = rng.uniform([-3, -1.4, -3], [3, 1.4, 3])
        q = np.array(euler_to_quaternion(*angles))
        quat_to_euler_into(q, e)
        np.testing.assert_allclose(e, quaternion_to_euler(q), atol=1e-12)
        np.testing.assert_allclose(e, angles, atol=1e-9)
        w = rng.uniform(-3, 3, 3)
        euler_rates_into(e, w, r)
        np.testing.assert_allclose(r, euler_rates_from_body_rates(e[0], e[1], *w), rtol=1e-12, atol=1e-12)


def test_make_state_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="q_wxyz"):
        make_state(q_wxyz=(0.0, 0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="pos_ned_m"):
        make_state(pos_ned_m=(0.0, float("nan"), 0.0))


# ---------------------------------------------------------------- attitude-controlled plant

def test_attitude_controlled_plant_is_a_plant_model_and_holds_hover() -> None:
    plant = AttitudeControlledPlant()
    assert isinstance(plant, PlantModel)
    plant.reset(pos_ned_m=(0.0, 0.0, -5.0))
    for _ in range(200):
        plant.advance(AttitudeSetpoint(thrust_n=plant.hover_thrust_n), 10)
    assert plant.t_s == pytest.approx(2.0, abs=1e-12)
    assert abs(plant.pos_ned_m[2] + 5.0) < 1e-6
    np.testing.assert_allclose(plant.rotor_omega_rad_s, HOVER_OMEGA, rtol=1e-9)


def test_held_roll_accelerates_east_by_g_tan() -> None:
    phi = math.radians(15.0)
    plant = AttitudeControlledPlant()
    plant.reset(euler_rad=(phi, 0.0, 0.0))
    plant.advance(AttitudeSetpoint(roll_rad=phi, thrust_n=plant.hover_thrust_n / math.cos(phi)), 1000)
    assert plant.pos_ned_m[1] == pytest.approx(0.5 * G * math.tan(phi) * 1.0**2, rel=1e-3)
    assert abs(plant.pos_ned_m[2]) < 1e-6 and abs(plant.pos_ned_m[0]) < 1e-9


@pytest.mark.parametrize("rate_hz", [500.0, 1000.0, 2000.0])
def test_roll_step_with_thesis_gains_follows_the_linear_second_order_response(rate_hz: float) -> None:
    """Pure roll: phi_dd = (l/Ixx)(Kp e - Kd phi_d) exactly, so the step response is analytic.
    With the thesis gains it is overdamped: poles near -0.67 and -278 1/s."""
    gains = AttitudeGains()
    a = P.arm_length_m / P.ixx_kg_m2
    s1, s2 = np.roots([1.0, a * gains.kd[0], a * gains.kp[0]])
    step = math.radians(10.0)
    plant = AttitudeControlledPlant(gains=gains, physics_rate_hz=rate_hz)
    plant.reset()
    sp = AttitudeSetpoint(roll_rad=step, thrust_n=plant.hover_thrust_n / math.cos(step))
    for t_check in (0.5, 1.0, 3.0):
        plant.advance(sp, int(round((t_check - plant.t_s) * rate_hz)))
        assert plant.t_s == pytest.approx(t_check, abs=1e-9)
        expected = step * (1 - (s2 * math.exp(s1 * t_check) - s1 * math.exp(s2 * t_check)) / (s2 - s1))
        assert plant.euler_rad[0] == pytest.approx(expected, rel=2e-3)
    assert abs(plant.euler_rad[1]) < 1e-5 and abs(plant.euler_rad[2]) < 1e-5


def test_roll_step_tracked_within_half_a_degree_in_under_a_second() -> None:
    gains = AttitudeGains(kp=(10.0, 10.0, 500.0), kd=(1.0, 1.0, 750.0))
    step = math.radians(10.0)
    plant = AttitudeControlledPlant(gains=gains)
    plant.reset(pos_ned_m=(0.0, 0.0, -10.0))
    sp = AttitudeSetpoint(roll_rad=step, thrust_n=plant.hover_thrust_n / math.cos(step))
    reached_s = None
    for _ in range(200):
        plant.advance(sp, 10)
        err = abs(plant.euler_rad[0] - step)
        if reached_s is None and err < math.radians(0.5):
            reached_s = plant.t_s
        if reached_s is not None:
            assert err < math.radians(0.5), plant.t_s      # and it stays there
    assert reached_s is not None and reached_s < 1.0
    assert plant.saturated_ticks == 0


def test_saturating_setpoint_keeps_rotors_in_range_and_rolls_the_right_way() -> None:
    plant = AttitudeControlledPlant(gains=AttitudeGains(kp=(200.0, 200.0, 500.0), kd=(20.0, 20.0, 750.0)))
    plant.reset(pos_ned_m=(0.0, 0.0, -50.0))
    sp = AttitudeSetpoint(roll_rad=math.radians(60.0), thrust_n=100.0)
    plant.advance(sp, 1)
    cmd = plant.rotor_cmd_rad_s
    assert cmd[3] > cmd[1]                      # left rotor up, right rotor down: roll right
    for _ in range(50):
        plant.advance(sp, 10)
        assert np.all(plant.rotor_omega_rad_s >= 0.0) and np.all(plant.rotor_omega_rad_s <= P.omega_max_rad_s)
    assert plant.saturated_ticks > 0
    assert plant.euler_rad[0] == pytest.approx(math.radians(60.0), abs=math.radians(2.0))


def test_reset_accepts_euler_or_quaternion_and_rejects_both() -> None:
    a, b = AttitudeControlledPlant(), AttitudeControlledPlant()
    e = (0.1, -0.2, 0.3)
    a.reset(euler_rad=e, omega_frd_rad_s=(0.1, 0.0, 0.0), t_s=5.0)
    b.reset(q_wxyz=euler_to_quaternion(*e), omega_frd_rad_s=(0.1, 0.0, 0.0), t_s=5.0)
    np.testing.assert_allclose(a.state, b.state)
    np.testing.assert_allclose(a.euler_rad, e, atol=1e-12)
    assert a.t_s == 5.0
    np.testing.assert_allclose(a.euler_rates_rad_s, euler_rates_from_body_rates(e[0], e[1], 0.1, 0.0, 0.0))
    with pytest.raises(ValueError, match="not both"):
        a.reset(euler_rad=e, q_wxyz=(1.0, 0.0, 0.0, 0.0))


def test_bad_setpoint_is_rejected_and_the_plant_keeps_running() -> None:
    plant = AttitudeControlledPlant()
    plant.reset()
    with pytest.raises(ValueError, match="finite"):
        plant.advance(AttitudeSetpoint(roll_rad=float("nan"), thrust_n=1.0), 10)
    with pytest.raises(ValueError, match="n_ticks"):
        plant.advance(AttitudeSetpoint(thrust_n=1.0), -1)
    assert plant.t_s == 0.0
    plant.advance(AttitudeSetpoint(thrust_n=plant.hover_thrust_n), 10)
    assert plant.t_s == pytest.approx(0.01)
    assert abs(plant.pos_ned_m[2]) < 1e-9


def test_stored_u_feedforward_shifts_the_equilibrium_by_u_over_kp() -> None:
    """Eq. 4.78 at rest: 0 = stored_u2 + Kp4 (phi_d - phi), so phi = phi_d + stored_u2 / Kp4."""
    plant = AttitudeControlledPlant()
    plant.reset(pos_ned_m=(0.0, 0.0, -100.0))
    sp = AttitudeSetpoint(pitch_rad=0.02, thrust_n=plant.hover_thrust_n, stored_u=(0.4, -0.1, 0.0))
    for _ in range(1200):
        plant.advance(sp, 10)
    np.testing.assert_allclose(plant.euler_rad[:2], [0.4 / 5.0, 0.02 - 0.1 / 5.0], atol=1e-4)


def test_setpoint_from_protocol_target_and_vehicle_state() -> None:
    from protocol.types import AttitudeThrustTarget

    target = AttitudeThrustTarget(0.1, -0.2, 0.3, 0.5, 0.0, -0.4, specific_thrust_m_s2=G)
    sp = AttitudeSetpoint.from_thrust_target(target, P.mass_kg)
    assert sp.thrust_n == pytest.approx(HOVER_THRUST)
    np.testing.assert_allclose([sp.droll_rad_s, sp.dpitch_rad_s, sp.dyaw_rad_s],
                               euler_rates_from_body_rates(0.1, -0.2, 0.5, 0.0, -0.4))
    plant = AttitudeControlledPlant()
    plant.reset(pos_ned_m=(1.0, 2.0, -3.0), vel_ned_m_s=(0.5, 0.0, 0.0), euler_rad=(0.1, -0.2, 0.3))
    plant.advance(sp, 10)
    vs = plant.vehicle_state()
    assert vs.t_s == pytest.approx(0.01)
    np.testing.assert_allclose([vs.north_m, vs.east_m, vs.down_m], plant.pos_ned_m)
    np.testing.assert_allclose([vs.roll_rad, vs.pitch_rad, vs.yaw_rad], plant.euler_rad)
    np.testing.assert_allclose([vs.rollspeed_rad_s, vs.pitchspeed_rad_s, vs.yawspeed_rad_s], plant.omega_frd_rad_s)
    assert vs.north_m == pytest.approx(1.0 + 0.5 * 0.01, abs=1e-4)


def test_attitude_loop_with_motor_lag_still_tracks_and_rotors_lag_commands() -> None:
    params = P.with_overrides(motor_time_constant_s=0.02)
    plant = AttitudeControlledPlant(params=params, gains=AttitudeGains(kp=(10.0, 10.0, 500.0), kd=(1.0, 1.0, 750.0)))
    plant.reset(pos_ned_m=(0.0, 0.0, -10.0))
    step = math.radians(10.0)
    sp = AttitudeSetpoint(roll_rad=step, thrust_n=plant.hover_thrust_n / math.cos(step))
    plant.advance(sp, 5)
    lag = plant.rotor_cmd_rad_s - plant.rotor_omega_rad_s
    assert lag[3] > 1.0 and lag[1] < -1.0      # left rotor still below its raised command, right above
    plant.advance(sp, 995)
    assert abs(plant.euler_rad[0] - step) < math.radians(0.5)
    np.testing.assert_allclose(plant.rotor_omega_rad_s, plant.rotor_cmd_rad_s, atol=0.01)
