"""Start-offset rectification: the feedback that answered an iteration's start offset is not learned.

ILC assumes that every iteration starts at the same state (the thesis's repeated runs of one mission, eqs.
4.78-4.85). A real vehicle starts within the settle tolerance of it. The online feedback answers that offset
(z: s Kp_z e(0) = 0.3 m/s^2 for 2.5 mm at Kp_z 12 g), the table stores what was applied, and the next
iteration feeds it forward while its own offset, of the same sign (the hold comes from one side), adds more.
Measured (session 9, the px4 profile against ``sitl-plant --clock realtime`` through a link of 20 +- 5 ms each
way, take-off): e_z(0) +1.2..+3.2 mm in iterations 4-10, u1(0) 10.2 -> 16.8 m/s^2 over 10 iterations, and the
z error at 0.17 s -17.5 mm and growing. No input can change e(0): it is an initial condition, not a
repeating error.

The part of the error that the offset causes is modelled as the free response phi of the channel's closed
loop, phi'' = -b s (Kp phi + Kd phi'), from phi(0) = e(0), phi'(0) = e'(0) (b: the channel's gain from its
input to the error's second derivative; s: the iteration's SPD factor), and the feedback on it,
s (Kp phi + Kd phi'), is taken out of the feedback that is stored (an initial rectifying action: Sun and
Wang, 2002). At t = 0 the stored input is then the feed-forward alone. An iteration that starts exactly at
its initial state (the plant's lockstep reset) is not changed at all.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.signal import StateSpace, lsim

from .laws import PDGains


def free_response(e0: float, de0: float, kp_1_s2: float, kd_1_s: float,
                  t_s: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """phi, phi' of phi'' = -(kp phi + kd phi') from (e0, de0), on the grid t_s (from 0)."""
    if e0 == 0.0 and de0 == 0.0:
        z = np.zeros(len(t_s))
        return z, z.copy()
    a = np.array([[0.0, 1.0], [-kp_1_s2, -kd_1_s]])
    sys = StateSpace(a, np.zeros((2, 1)), np.eye(2), np.zeros((2, 1)))
    _, _, x = lsim(sys, np.zeros(len(t_s)), t_s - t_s[0], X0=[e0, de0])
    x = np.asarray(x).reshape(len(t_s), 2)
    return x[:, 0], x[:, 1]


def start_offset_feedback(e0: NDArray[np.float64], de0: NDArray[np.float64], kp: NDArray[np.float64],
                          kd: NDArray[np.float64], plant_gain: NDArray[np.float64],
                          t_s: NDArray[np.float64]) -> NDArray[np.float64]:
    """(N, m): per channel, the online feedback s (Kp phi + Kd phi') on the start offset's free response; ``kp``,
    ``kd`` the online gains times s, ``plant_gain`` b. A channel with b or Kp at 0 gets 0."""
    out = np.zeros((len(t_s), len(e0)))
    for c in range(len(e0)):
        if plant_gain[c] <= 0.0 or kp[c] <= 0.0:
            continue
        phi, dphi = free_response(float(e0[c]), float(de0[c]), plant_gain[c] * kp[c], plant_gain[c] * kd[c], t_s)
        out[:, c] = kp[c] * phi + kd[c] * dphi
    return out


def position_channels_offset_feedback(e0: NDArray[np.float64], de0: NDArray[np.float64], gains: PDGains,
                                      factor: float, gravity_m_s2: float,
                                      t_s: NDArray[np.float64]) -> NDArray[np.float64]:
    """(N, 3): :func:`start_offset_feedback` for QuadLearner's position channels u1, u_x, u_y (eqs. 4.79-4.80:
    b = 1 from u1 to z'', g from the normalized u_x, u_y to x'', y''), at the iteration's SPD factor s."""
    b = np.array([1.0, gravity_m_s2, gravity_m_s2])
    return start_offset_feedback(e0[:3], de0[:3], factor * np.asarray(gains.kp_on[:3]),
                                 factor * np.asarray(gains.kd_on[:3]), b, t_s)
