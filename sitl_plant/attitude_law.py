"""The plant's attitude control law u2..u4 (eq. 4.78) and its torque mapping, as numba kernels.

The law gives the virtual inputs of eq. 4.75::

    u_{i,k+1}(t) = u_{i,k}(t) + Kp_{i+2} (x_{i+2,d} - x_{i+2}) + Kd_{i+2} (x_{i+8,d} - x_{i+8}),  i = 2..4

and the angular accelerations they ask for are ``a11 u2``, ``a22 u3`` and ``a33 u4`` with
a11 = l/Ix, a22 = l/Iy, a33 = d/Iz (ERRATA item 1). In physical units that is the body torque
``tau = (l u2, l u3, d u4)``: u2, u3 in newtons, u4 in rad^2/s^2 (ERRATA item 5).

The functions are numba ``njit`` so that the plant's compiled 1 kHz loop (sitl_plant/inner_loop.py,
which the in-process runner also flies) can call them; they are plain Python callables too. The
yaw error is wrapped by ``protocol.frames.wrap_pi``, the one wrap the plant's attitude learning
(ilc_gcs/learning/attitude_learner.py) uses too.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from protocol.frames import wrap_pi

_wrap_pi = njit(cache=True)(wrap_pi)


@njit(cache=True)
def attitude_virtual_inputs(
    stored_u: np.ndarray,
    angles_d_rad: np.ndarray,
    angles_rad: np.ndarray,
    rates_d_rad_s: np.ndarray,
    rates_rad_s: np.ndarray,
    kp: np.ndarray,
    kd: np.ndarray,
    out_u: np.ndarray,
) -> None:
    """Eq. 4.78 for (roll, pitch, yaw): out_u = stored_u + kp*(angle error) + kd*(rate error).

    Arrays have length 3 and are ordered (phi, theta, psi); gains are (Kp4, Kp5, Kp6) and
    (Kd4, Kd5, Kd6). The yaw error is wrapped to [-pi, pi).
    """
    for j in range(3):
        err = angles_d_rad[j] - angles_rad[j]
        if j == 2:
            err = _wrap_pi(err)
        out_u[j] = stored_u[j] + kp[j] * err + kd[j] * (rates_d_rad_s[j] - rates_rad_s[j])


@njit(cache=True)
def virtual_inputs_to_torque_frd(u: np.ndarray, arm_length_m: float, drag_coeff_nm_s2: float,
                                 out_tau: np.ndarray) -> None:
    """Virtual inputs (u2, u3, u4) -> body torque (N m): (l u2, l u3, d u4), so that the angular
    accelerations are a11 u2, a22 u3, a33 u4 as in eq. 4.75."""
    out_tau[0] = arm_length_m * u[0]
    out_tau[1] = arm_length_m * u[1]
    out_tau[2] = drag_coeff_nm_s2 * u[2]
