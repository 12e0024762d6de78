"""The plant's own attitude loop (eq. 4.78) closed at every physics tick, and its Python face.

Per tick: ZYX Euler angles and Euler rates from the state, eq. 4.78 for (phi, theta, psi) via
``sitl_plant.attitude_law`` (torque = (l u2, l u3, d u4), ERRATA items 1 and 5), the mixer of
sitl_plant/mixer.py with the setpoint's collective thrust, then one RK4 step with the rotor
commands held. One numba call per ``advance()``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from protocol.frames import euler_rates_from_body_rates, euler_to_quaternion, quaternion_to_euler
from protocol.types import AttitudeThrustTarget, VehicleState
from sitl_plant.attitude_law import attitude_virtual_inputs, virtual_inputs_to_torque_frd
from sitl_plant.disturbances import Disturbance, NoDisturbance
from sitl_plant.mixer import mix_into
from sitl_plant.params import OS4, QuadParams
from sitl_plant.physics import (
    P_B,
    P_D,
    P_L,
    P_OMAX,
    STATE_SIZE,
    euler_rates_into,
    make_state,
    pack_params,
    quat_to_euler_into,
    rk4_step,
)


@dataclass(frozen=True)
class AttitudeGains:
    """Eq. 4.78 gains on (phi, theta, psi); thesis eq. 5.1: Kp4..6 = 5, 5, 500, Kd = 1.5 Kp."""

    kp: tuple[float, float, float] = (5.0, 5.0, 500.0)
    kd: tuple[float, float, float] = (7.5, 7.5, 750.0)

    def __post_init__(self) -> None:
        for name in ("kp", "kd"):
            v = getattr(self, name)
            if len(v) != 3 or not all(math.isfinite(g) for g in v):
                raise ValueError(f"AttitudeGains.{name} must be 3 finite numbers, got {v!r}")


@dataclass(frozen=True)
class AttitudeSetpoint:
    """What the attitude loop tracks: ZYX angles (rad), Euler-angle rates (rad/s), collective
    thrust (N), and an optional feedforward of the three virtual inputs (u2, u3 in N; u4 in
    rad^2/s^2), which eq. 4.78 calls the stored input."""

    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    yaw_rad: float = 0.0
    droll_rad_s: float = 0.0
    dpitch_rad_s: float = 0.0
    dyaw_rad_s: float = 0.0
    thrust_n: float = 0.0
    stored_u: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @classmethod
    def from_thrust_target(cls, target: AttitudeThrustTarget, mass_kg: float) -> "AttitudeSetpoint":
        """From the protocol type: specific thrust times mass; FRD body rates converted to Euler
        rates at the target attitude."""
        rates = euler_rates_from_body_rates(target.roll_rad, target.pitch_rad, target.roll_rate_rad_s,
                                            target.pitch_rate_rad_s, target.yaw_rate_rad_s)
        return cls(target.roll_rad, target.pitch_rad, target.yaw_rad, *rates,
                   thrust_n=target.specific_thrust_m_s2 * mass_kg)


@njit(cache=True)
def advance_attitude_controlled(
    x: np.ndarray, n_ticks: int, dt: float, p: np.ndarray,
    angles_d: np.ndarray, rates_d: np.ndarray, thrust_n: float, stored_u: np.ndarray,
    kp: np.ndarray, kd: np.ndarray, dist_table: np.ndarray,
    work: np.ndarray, scratch: np.ndarray, rotor_cmd: np.ndarray,
) -> int:
    """n_ticks of (attitude law -> mixer -> RK4 step) on x in place. dist_table is
    (n_ticks, 3, 4); work is (5, 17); scratch is (5, 3). Returns how many ticks saturated."""
    euler, rates, u, tau = scratch[0], scratch[1], scratch[2], scratch[3]
    n_sat = 0
    for k in range(n_ticks):
        quat_to_euler_into(x[6:10], euler)
        euler_rates_into(euler, x[10:13], rates)
        attitude_virtual_inputs(stored_u, angles_d, euler, rates_d, rates, kp, kd, u)
        virtual_inputs_to_torque_frd(u, p[P_L], p[P_D], tau)
        status = mix_into(thrust_n, tau[0], tau[1], tau[2], p[P_L], p[P_B], p[P_D], p[P_OMAX], rotor_cmd)
        if status != 0:
            n_sat += 1
        rk4_step(x, rotor_cmd, dist_table[k], dt, p, work)
    return n_sat


class AttitudeControlledPlant:
    """Quadrotor plus its attitude loop; satisfies sitl_plant.physics.PlantModel.

    >>> plant = AttitudeControlledPlant()
    >>> plant.reset(pos_ned_m=(0, 0, -1))
    >>> plant.advance(AttitudeSetpoint(thrust_n=plant.hover_thrust_n), n_ticks=10)   # 10 ms
    """

    def __init__(self, params: QuadParams = OS4, gains: AttitudeGains = AttitudeGains(),
                 physics_rate_hz: float = 1000.0, disturbance: Disturbance = NoDisturbance()) -> None:
        if not (math.isfinite(physics_rate_hz) and physics_rate_hz > 0):
            raise ValueError(f"physics_rate_hz must be positive, got {physics_rate_hz!r}")
        self.params = params
        self.gains = gains
        self.disturbance = disturbance
        self._rate_hz = float(physics_rate_hz)
        self._dt = 1.0 / self._rate_hz
        self._p = pack_params(params)
        self._kp = np.array(gains.kp, dtype=float)
        self._kd = np.array(gains.kd, dtype=float)
        self._work = np.empty((5, STATE_SIZE))
        self._scratch = np.empty((5, 3))
        self._rotor_cmd = np.full(4, params.hover_omega_rad_s)
        self._angles_d = np.zeros(3)
        self._rates_d = np.zeros(3)
        self._stored_u = np.zeros(3)
        self._offsets: dict[int, NDArray[np.float64]] = {}
        self._zero_tables: dict[int, NDArray[np.float64]] = {}
        self._no_disturbance = isinstance(disturbance, NoDisturbance)
        self.saturated_ticks = 0
        self.reset()

    @property
    def hover_thrust_n(self) -> float:
        return self.params.mass_kg * self.params.gravity_m_s2

    @property
    def physics_rate_hz(self) -> float:
        return self._rate_hz

    def reset(self, pos_ned_m: ArrayLike = (0.0, 0.0, 0.0), vel_ned_m_s: ArrayLike = (0.0, 0.0, 0.0),
              euler_rad: ArrayLike | None = None, q_wxyz: ArrayLike | None = None,
              omega_frd_rad_s: ArrayLike = (0.0, 0.0, 0.0), t_s: float = 0.0) -> None:
        """Set the state; give euler_rad (roll, pitch, yaw) or q_wxyz (default level). Rotors at hover."""
        if euler_rad is not None and q_wxyz is not None:
            raise ValueError("give euler_rad or q_wxyz, not both")
        if not math.isfinite(t_s):
            raise ValueError(f"t_s must be finite, got {t_s!r}")
        q: ArrayLike = (1.0, 0.0, 0.0, 0.0) if q_wxyz is None else q_wxyz
        if euler_rad is not None:
            r, pch, y = (float(v) for v in np.asarray(euler_rad, dtype=float).reshape(3))
            q = euler_to_quaternion(r, pch, y)
        hover = self.params.hover_omega_rad_s
        self._x = make_state(pos_ned_m, vel_ned_m_s, q, omega_frd_rad_s, (hover,) * 4)
        self._rotor_cmd[:] = hover
        self._t0 = float(t_s)
        self._ticks = 0
        self.saturated_ticks = 0

    def _disturbance_table(self, n_ticks: int) -> NDArray[np.float64]:
        if self._no_disturbance:
            table = self._zero_tables.get(n_ticks)
            if table is None:
                table = self._zero_tables.setdefault(n_ticks, np.zeros((n_ticks, 3, 4)))
            return table
        offsets = self._offsets.get(n_ticks)
        if offsets is None:
            offsets = (np.arange(n_ticks)[:, None] + np.array([0.0, 0.5, 1.0])) * self._dt
            self._offsets[n_ticks] = offsets
        return np.ascontiguousarray(self.disturbance.sample(self.t_s + offsets))

    def advance(self, setpoint: AttitudeSetpoint, n_ticks: int) -> None:
        """Run n_ticks physics ticks (1/physics_rate_hz each) tracking the setpoint."""
        self.advance_raw(setpoint.roll_rad, setpoint.pitch_rad, setpoint.yaw_rad, setpoint.droll_rad_s,
                         setpoint.dpitch_rad_s, setpoint.dyaw_rad_s, setpoint.thrust_n, setpoint.stored_u, n_ticks)

    def advance_raw(self, roll_rad: float, pitch_rad: float, yaw_rad: float, droll_rad_s: float,
                    dpitch_rad_s: float, dyaw_rad_s: float, thrust_n: float,
                    stored_u: tuple[float, float, float], n_ticks: int) -> None:
        """advance() without building an AttitudeSetpoint; same meaning and units."""
        if n_ticks < 0:
            raise ValueError(f"n_ticks must be >= 0, got {n_ticks!r}")
        u2, u3, u4 = stored_u
        # one check for all: NaN and inf propagate through the sum (so does a sum overflowing)
        if not math.isfinite(roll_rad + pitch_rad + yaw_rad + droll_rad_s + dpitch_rad_s + dyaw_rad_s
                             + thrust_n + u2 + u3 + u4):
            raise ValueError("setpoint must be finite")
        a, r, s = self._angles_d, self._rates_d, self._stored_u
        a[0], a[1], a[2] = roll_rad, pitch_rad, yaw_rad
        r[0], r[1], r[2] = droll_rad_s, dpitch_rad_s, dyaw_rad_s
        s[0], s[1], s[2] = u2, u3, u4
        table = self._disturbance_table(int(n_ticks))
        self.saturated_ticks += advance_attitude_controlled(
            self._x, int(n_ticks), self._dt, self._p, a, r, float(thrust_n), s, self._kp, self._kd, table,
            self._work, self._scratch, self._rotor_cmd)
        self._ticks += int(n_ticks)

    # --- state accessors (copies, SI units) ---
    @property
    def t_s(self) -> float:
        return self._t0 + self._ticks * self._dt

    @property
    def state(self) -> NDArray[np.float64]:
        """The full 17-state vector (layout in sitl_plant/physics.py)."""
        return self._x.copy()

    @property
    def pos_ned_m(self) -> NDArray[np.float64]:
        return self._x[0:3].copy()

    @property
    def vel_ned_m_s(self) -> NDArray[np.float64]:
        return self._x[3:6].copy()

    @property
    def q_wxyz(self) -> NDArray[np.float64]:
        return self._x[6:10].copy()

    @property
    def euler_rad(self) -> NDArray[np.float64]:
        """(roll, pitch, yaw), ZYX."""
        return np.array(quaternion_to_euler(self._x[6:10]))

    @property
    def omega_frd_rad_s(self) -> NDArray[np.float64]:
        return self._x[10:13].copy()

    @property
    def euler_rates_rad_s(self) -> NDArray[np.float64]:
        e = quaternion_to_euler(self._x[6:10])
        return np.array(euler_rates_from_body_rates(e[0], e[1], *self._x[10:13]))

    @property
    def rotor_omega_rad_s(self) -> NDArray[np.float64]:
        """Actual rotor speeds (the commands when motor lag is off)."""
        return self._x[13:17].copy()

    @property
    def rotor_cmd_rad_s(self) -> NDArray[np.float64]:
        """Rotor speeds the mixer commanded at the last tick."""
        return self._rotor_cmd.copy()

    def vehicle_state(self) -> VehicleState:
        """The state as protocol.types.VehicleState (LOCAL_POSITION_NED + ATTITUDE)."""
        e = quaternion_to_euler(self._x[6:10])
        x = self._x
        return VehicleState(self.t_s, x[0], x[1], x[2], x[3], x[4], x[5], e[0], e[1], e[2], x[10], x[11], x[12])
