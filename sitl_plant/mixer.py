"""Rotor mixer for the "+" quadrotor (eq. 4.77 in physical units) and its forward map.

Layout in FRD (eqs. 3.4, 3.12): rotor 1 front (x = +l), 2 right (y = +l), 3 back, 4 left
(y = -l); each thrust b*Omega_i^2 acts along -z body. With s_i = Omega_i^2 and eq. 4.77's
u = A s::

    thrust_n = b u1,  tau_x = l b u2,  tau_y = l b u3,  tau_z = -d u4   (ERRATA item 4)

The mixer inverts A, then saturates to [0, omega_max] while keeping attitude authority: the
collective (u1/4 per rotor) moves first, the differentials are kept; only if the differentials
alone do not fit in [0, omega_max^2] are they scaled: yaw first, then (if roll/pitch alone do
not fit) roll/pitch by a common factor, yaw then keeping whatever still fits (OS4's yaw needs
Omega^2 differentials ~ l b / d = 9.7 times larger than roll/pitch for the same torque, and
roll/pitch are what keep the vehicle upright).
"""
from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from sitl_plant.params import QuadParams

MIX_UNSATURATED = 0
MIX_COLLECTIVE_SHIFTED = 1
MIX_YAW_SCALED = 2
MIX_ROLL_PITCH_SCALED = 3

ALLOCATION_MATRIX = np.array(
    [[1.0, 1.0, 1.0, 1.0], [0.0, -1.0, 0.0, 1.0], [1.0, 0.0, -1.0, 0.0], [1.0, -1.0, 1.0, -1.0]]
)
"""Eq. 4.77: u = ALLOCATION_MATRIX @ Omega^2."""


@njit(cache=True)
def _span(d: np.ndarray) -> float:
    return d.max() - d.min()


@njit(cache=True)
def mix_into(
    thrust_n: float,
    tau_x_nm: float,
    tau_y_nm: float,
    tau_z_nm: float,
    arm_length_m: float,
    thrust_coeff_n_s2: float,
    drag_coeff_nm_s2: float,
    omega_max_rad_s: float,
    out_omega_rad_s: np.ndarray,
) -> int:
    """Inverse of eq. 4.77 with authority-preserving saturation; writes 4 rotor speeds (rad/s).

    Returns MIX_UNSATURATED, MIX_COLLECTIVE_SHIFTED, MIX_YAW_SCALED or MIX_ROLL_PITCH_SCALED.
    """
    s_max = omega_max_rad_s * omega_max_rad_s
    u1 = thrust_n / thrust_coeff_n_s2
    u2 = tau_x_nm / (arm_length_m * thrust_coeff_n_s2)
    u3 = tau_y_nm / (arm_length_m * thrust_coeff_n_s2)
    u4 = -tau_z_nm / drag_coeff_nm_s2
    collective = 0.25 * u1
    rp = np.empty(4)
    yw = np.empty(4)
    # A^-1 u: s1 = u1/4 + u3/2 + u4/4, s2 = u1/4 - u2/2 - u4/4, s3 = u1/4 - u3/2 + u4/4, s4 = u1/4 + u2/2 - u4/4
    rp[0] = 0.5 * u3
    rp[1] = -0.5 * u2
    rp[2] = -0.5 * u3
    rp[3] = 0.5 * u2
    yw[0] = 0.25 * u4
    yw[1] = -0.25 * u4
    yw[2] = 0.25 * u4
    yw[3] = -0.25 * u4
    status = MIX_UNSATURATED
    diff = rp + yw
    if _span(diff) > s_max:
        status = MIX_YAW_SCALED
        span_rp = _span(rp)
        if span_rp > s_max:
            rp = rp * (s_max / span_rp)
            status = MIX_ROLL_PITCH_SCALED
        # largest k in [0, 1] with span(rp + k yw) <= s_max: every ordered pair (i, j) must
        # satisfy (rp_i - rp_j) + k (yw_i - yw_j) <= s_max
        k = 1.0
        for i in range(4):
            for j in range(4):
                db = yw[i] - yw[j]
                if db > 0.0:
                    k = min(k, (s_max - (rp[i] - rp[j])) / db)
        k = max(0.0, k)
        diff = rp + k * yw
    lo = -diff.min()
    hi = s_max - diff.max()
    if collective < lo:
        collective = lo
        if status == MIX_UNSATURATED:
            status = MIX_COLLECTIVE_SHIFTED
    elif collective > hi:
        collective = hi
        if status == MIX_UNSATURATED:
            status = MIX_COLLECTIVE_SHIFTED
    for i in range(4):
        s = collective + diff[i]
        if s < 0.0:
            s = 0.0
        elif s > s_max:
            s = s_max
        out_omega_rad_s[i] = np.sqrt(s)
    return status


@njit(cache=True)
def forward_into(
    omega_rad_s: np.ndarray,
    arm_length_m: float,
    thrust_coeff_n_s2: float,
    drag_coeff_nm_s2: float,
    out_thrust_tau: np.ndarray,
) -> None:
    """Eq. 4.77 forward: rotor speeds -> [thrust_n, tau_x, tau_y, tau_z] (N, N m, FRD)."""
    s1 = omega_rad_s[0] * omega_rad_s[0]
    s2 = omega_rad_s[1] * omega_rad_s[1]
    s3 = omega_rad_s[2] * omega_rad_s[2]
    s4 = omega_rad_s[3] * omega_rad_s[3]
    out_thrust_tau[0] = thrust_coeff_n_s2 * (s1 + s2 + s3 + s4)
    out_thrust_tau[1] = arm_length_m * thrust_coeff_n_s2 * (-s2 + s4)
    out_thrust_tau[2] = arm_length_m * thrust_coeff_n_s2 * (s1 - s3)
    out_thrust_tau[3] = -drag_coeff_nm_s2 * (s1 - s2 + s3 - s4)


def mix(thrust_n: float, tau_frd_nm: ArrayLike, params: QuadParams) -> tuple[NDArray[np.float64], int]:
    """(thrust_n, tau_frd_nm[3]) -> (rotor_omega_rad_s[4], saturation status); see ``mix_into``."""
    tau = np.asarray(tau_frd_nm, dtype=float)
    if tau.shape != (3,) or not np.all(np.isfinite(tau)) or not np.isfinite(thrust_n):
        raise ValueError(f"mix needs a finite thrust_n and a finite 3-vector tau_frd_nm, "
                         f"got {thrust_n!r}, {tau_frd_nm!r}")
    out = np.empty(4)
    status = mix_into(float(thrust_n), tau[0], tau[1], tau[2], params.arm_length_m, params.thrust_coeff_n_s2,
                      params.drag_coeff_nm_s2, params.omega_max_rad_s, out)
    return out, int(status)


def forward(rotor_omega_rad_s: ArrayLike, params: QuadParams) -> tuple[float, NDArray[np.float64]]:
    """rotor_omega_rad_s[4] -> (thrust_n, tau_frd_nm[3]) (eqs. 3.2-3.4, 3.12)."""
    omega = np.asarray(rotor_omega_rad_s, dtype=float)
    if omega.shape != (4,):
        raise ValueError(f"rotor_omega_rad_s must have 4 entries, got shape {omega.shape}")
    out = np.empty(4)
    forward_into(omega, params.arm_length_m, params.thrust_coeff_n_s2, params.drag_coeff_nm_s2, out)
    return float(out[0]), out[1:].copy()
