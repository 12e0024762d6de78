"""Rigid-body quadrotor in NED/FRD (eqs. 3.5-3.12), fixed-step RK4, compiled with numba.

State vector (float64, length 17)::

    [0:3]  pos_ned_m         [3:6]  vel_ned_m_s
    [6:10] q (w, x, y, z), body FRD -> NED (protocol/frames.py)
    [10:13] omega_frd_rad_s  [13:17] rotor_omega_rad_s (integrated only with motor lag)

Forces and torques (see sitl_plant/mixer.py for the layout): thrust b sum(Omega_i^2) along
-z body, gravity +g down, optional linear drag -k v. Torque tau = (l b(-O2^2 + O4^2),
l b(O1^2 - O3^2), -d(O1^2 - O2^2 + O3^2 - O4^2)) plus the rotor gyroscopic torque -omega x h with
h = J_r Omega_r z_body, Omega_r = O1 - O2 + O3 - O4 (eq. 3.10), which is eq. 3.12's
(-q J_r Omega_r, +p J_r Omega_r). Body: I omega_dot = tau - omega x (I omega) (eq. 3.6).

Motor lag (motor_time_constant_s > 0): dOmega_i/dt = (cmd_i - Omega_i)/T_m and the yaw reaction
is -J_r dOmega_r/dt. Eq. 3.12 prints +J_r dOmega_r/dt; we use the minus sign because rotors 1
and 3 spin about +z body (their drag reaction is -d Omega^2 on tau_z), so spinning them up
takes +J_r dOmega/dt from the motors and returns the opposite torque to the body, in the same
direction as their growing drag.

Disturbance entries [down_accel_m_s2, p_dot, q_dot, r_dot] are ADDED to the NED down
acceleration and to the FRD angular acceleration (sitl_plant/disturbances.py gives eq. 5.2 in
that form).
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from sitl_plant.params import QuadParams

if TYPE_CHECKING:
    from sitl_plant.disturbances import Disturbance
    from sitl_plant.inner_loop import AttitudeSetpoint

STATE_SIZE = 17
POS = slice(0, 3)
VEL = slice(3, 6)
QUAT = slice(6, 10)
OMEGA = slice(10, 13)
ROTORS = slice(13, 17)

# packed parameter vector, see pack_params
P_L, P_M, P_G, P_B, P_D, P_IXX, P_IYY, P_IZZ, P_JR, P_OMAX, P_TM, P_KDRAG = range(12)


def pack_params(params: QuadParams) -> NDArray[np.float64]:
    """QuadParams -> float64 vector for the compiled code (index constants P_*)."""
    return np.array([
        params.arm_length_m, params.mass_kg, params.gravity_m_s2, params.thrust_coeff_n_s2,
        params.drag_coeff_nm_s2, params.ixx_kg_m2, params.iyy_kg_m2, params.izz_kg_m2,
        params.rotor_inertia_kg_m2, params.omega_max_rad_s, params.motor_time_constant_s,
        params.linear_drag_n_s_m,
    ])


@njit(cache=True)
def quat_to_euler_into(q: np.ndarray, out: np.ndarray) -> None:
    """Quaternion (w, x, y, z) body->NED -> ZYX (roll, pitch, yaw), as protocol.frames."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    out[0] = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    sinp = 2.0 * (w * y - z * x)
    sinp = min(1.0, max(-1.0, sinp))
    out[1] = np.arcsin(sinp)
    out[2] = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


@njit(cache=True)
def euler_rates_into(euler: np.ndarray, omega: np.ndarray, out: np.ndarray) -> None:
    """FRD body rates -> ZYX Euler rates, as protocol.frames.euler_rates_from_body_rates."""
    sr, cr = np.sin(euler[0]), np.cos(euler[0])
    cp = np.cos(euler[1])
    tp = np.tan(euler[1])
    a = omega[1] * sr + omega[2] * cr
    out[0] = omega[0] + a * tp
    out[1] = omega[1] * cr - omega[2] * sr
    out[2] = a / cp


@njit(cache=True)
def derivative_into(x: np.ndarray, rotor_cmd: np.ndarray, dist: np.ndarray, p: np.ndarray, out: np.ndarray) -> None:
    """dx/dt of the 17-state model for held rotor commands and one disturbance row (module doc)."""
    lag = p[P_TM] > 0.0
    if lag:
        o1, o2, o3, o4 = x[13], x[14], x[15], x[16]
        for i in range(4):
            out[13 + i] = (rotor_cmd[i] - x[13 + i]) / p[P_TM]
    else:
        o1, o2, o3, o4 = rotor_cmd[0], rotor_cmd[1], rotor_cmd[2], rotor_cmd[3]
        for i in range(4):
            out[13 + i] = 0.0
    b = p[P_B]
    s1, s2, s3, s4 = o1 * o1, o2 * o2, o3 * o3, o4 * o4
    thrust = b * (s1 + s2 + s3 + s4)
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]
    # third column of R(q) (body z in NED)
    zx = 2.0 * (qx * qz + qw * qy)
    zy = 2.0 * (qy * qz - qw * qx)
    zz = 1.0 - 2.0 * (qx * qx + qy * qy)
    m = p[P_M]
    kd = p[P_KDRAG]
    for i in range(3):
        out[i] = x[3 + i]
    out[3] = -thrust / m * zx - kd / m * x[3]
    out[4] = -thrust / m * zy - kd / m * x[4]
    out[5] = -thrust / m * zz + p[P_G] - kd / m * x[5] + dist[0]
    wx, wy, wz = x[10], x[11], x[12]
    out[6] = 0.5 * (-qx * wx - qy * wy - qz * wz)
    out[7] = 0.5 * (qw * wx + qy * wz - qz * wy)
    out[8] = 0.5 * (qw * wy - qx * wz + qz * wx)
    out[9] = 0.5 * (qw * wz + qx * wy - qy * wx)
    ixx, iyy, izz = p[P_IXX], p[P_IYY], p[P_IZZ]
    h = p[P_JR] * (o1 - o2 + o3 - o4)
    tx = p[P_L] * b * (s4 - s2) - wy * h
    ty = p[P_L] * b * (s1 - s3) + wx * h
    tz = p[P_D] * (-s1 + s2 - s3 + s4)
    if lag:
        tz -= p[P_JR] * (out[13] - out[14] + out[15] - out[16])
    out[10] = (tx - (wy * izz * wz - wz * iyy * wy)) / ixx + dist[1]
    out[11] = (ty - (wz * ixx * wx - wx * izz * wz)) / iyy + dist[2]
    out[12] = (tz - (wx * iyy * wy - wy * ixx * wx)) / izz + dist[3]


@njit(cache=True)
def rk4_step(x: np.ndarray, rotor_cmd: np.ndarray, dist3: np.ndarray, dt: float, p: np.ndarray,
             work: np.ndarray) -> None:
    """One RK4 step in place, rotor commands held (ZOH). dist3 rows are the disturbance at
    t, t + dt/2, t + dt; work is a (5, 17) scratch array. The quaternion is renormalized."""
    if p[P_TM] <= 0.0:
        for i in range(4):
            x[13 + i] = rotor_cmd[i]
    k1, k2, k3, k4, tmp = work[0], work[1], work[2], work[3], work[4]
    derivative_into(x, rotor_cmd, dist3[0], p, k1)
    for i in range(STATE_SIZE):
        tmp[i] = x[i] + 0.5 * dt * k1[i]
    derivative_into(tmp, rotor_cmd, dist3[1], p, k2)
    for i in range(STATE_SIZE):
        tmp[i] = x[i] + 0.5 * dt * k2[i]
    derivative_into(tmp, rotor_cmd, dist3[1], p, k3)
    for i in range(STATE_SIZE):
        tmp[i] = x[i] + dt * k3[i]
    derivative_into(tmp, rotor_cmd, dist3[2], p, k4)
    for i in range(STATE_SIZE):
        x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    n = np.sqrt(x[6] * x[6] + x[7] * x[7] + x[8] * x[8] + x[9] * x[9])
    for i in range(6, 10):
        x[i] /= n


@njit(cache=True)
def simulate_open_loop(x: np.ndarray, rotor_cmd: np.ndarray, n_steps: int, dt: float, p: np.ndarray,
                       dist_table: np.ndarray) -> None:
    """n_steps RK4 steps in place with constant rotor commands; dist_table is (n_steps, 3, 4)."""
    work = np.empty((5, STATE_SIZE))
    for k in range(n_steps):
        rk4_step(x, rotor_cmd, dist_table[k], dt, p, work)


def make_state(
    pos_ned_m: ArrayLike = (0.0, 0.0, 0.0),
    vel_ned_m_s: ArrayLike = (0.0, 0.0, 0.0),
    q_wxyz: ArrayLike = (1.0, 0.0, 0.0, 0.0),
    omega_frd_rad_s: ArrayLike = (0.0, 0.0, 0.0),
    rotor_omega_rad_s: ArrayLike = (0.0, 0.0, 0.0, 0.0),
) -> NDArray[np.float64]:
    """Pack a 17-state vector; the quaternion is normalized, a zero or non-finite one is an error."""
    parts = [(pos_ned_m, 3, "pos_ned_m"), (vel_ned_m_s, 3, "vel_ned_m_s"), (q_wxyz, 4, "q_wxyz"),
             (omega_frd_rad_s, 3, "omega_frd_rad_s"), (rotor_omega_rad_s, 4, "rotor_omega_rad_s")]
    arrays = []
    for value, size, name in parts:
        a = np.asarray(value, dtype=float).reshape(-1)
        if a.shape != (size,) or not np.all(np.isfinite(a)):
            raise ValueError(f"{name} must be {size} finite numbers, got {value!r}")
        arrays.append(a)
    norm = float(np.linalg.norm(arrays[2]))
    if norm < 1e-9:
        raise ValueError("q_wxyz must not be zero")
    arrays[2] = arrays[2] / norm
    return np.concatenate(arrays)


def state_derivative(state: ArrayLike, rotor_cmd_rad_s: ArrayLike, params: QuadParams,
                     disturbance: ArrayLike = (0.0, 0.0, 0.0, 0.0)) -> NDArray[np.float64]:
    """dx/dt at one state (for analysis and tests); disturbance = [down, p_dot, q_dot, r_dot]."""
    out = np.empty(STATE_SIZE)
    derivative_into(np.asarray(state, dtype=float), np.asarray(rotor_cmd_rad_s, dtype=float),
                    np.asarray(disturbance, dtype=float), pack_params(params), out)
    return out


def simulate_rotor_commands(state: ArrayLike, rotor_cmd_rad_s: ArrayLike, n_steps: int, params: QuadParams,
                            physics_rate_hz: float = 1000.0, disturbance: "Disturbance | None" = None,
                            t0_s: float = 0.0) -> NDArray[np.float64]:
    """Open loop: hold rotor commands for n_steps RK4 steps from t0_s; returns the new state."""
    if n_steps < 0 or physics_rate_hz <= 0:
        raise ValueError("n_steps must be >= 0 and physics_rate_hz > 0")
    n = int(n_steps)
    dt = 1.0 / physics_rate_hz
    if disturbance is None:
        table = np.zeros((n, 3, 4))
    else:
        t = t0_s + (np.arange(n)[:, None] + np.array([0.0, 0.5, 1.0])) * dt
        table = np.ascontiguousarray(disturbance.sample(t))
    x = np.array(state, dtype=float)
    simulate_open_loop(x, np.asarray(rotor_cmd_rad_s, dtype=float), n, dt, pack_params(params), table)
    return x


@runtime_checkable
class PlantModel(Protocol):
    """What a plant process or an in-process runner needs from a simulated vehicle."""

    @property
    def t_s(self) -> float: ...
    @property
    def physics_rate_hz(self) -> float: ...
    @property
    def pos_ned_m(self) -> NDArray[np.float64]: ...
    @property
    def vel_ned_m_s(self) -> NDArray[np.float64]: ...
    @property
    def q_wxyz(self) -> NDArray[np.float64]: ...
    @property
    def euler_rad(self) -> NDArray[np.float64]: ...
    @property
    def omega_frd_rad_s(self) -> NDArray[np.float64]: ...
    @property
    def rotor_omega_rad_s(self) -> NDArray[np.float64]: ...

    def reset(self, pos_ned_m: ArrayLike = ..., vel_ned_m_s: ArrayLike = ..., euler_rad: ArrayLike | None = None,
              q_wxyz: ArrayLike | None = None, omega_frd_rad_s: ArrayLike = ..., t_s: float = 0.0) -> None: ...

    def advance(self, setpoint: "AttitudeSetpoint", n_ticks: int) -> None: ...
