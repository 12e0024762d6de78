"""Iteration 1's feed-forward table: hover everywhere, or the reference's own inputs.

The thesis starts learning from zero inputs about hover (u1 = g, u_x = u_y = 0), and its missions
are flown by the online feedback in iteration 1. A vehicle whose attitude delay caps the feedback
gains (PX4 SIH: 115 ms, Kp_xy 0.125) cannot fly a 10 m x-y move on feedback alone: it falls metres
behind (docs/real_autopilots.md). The thesis model is differentially flat: with psi = 0, eq. 3.12
gives (X'', Y'', Z'' + g) = u1 (-sin(theta) cos(phi), sin(phi), cos(phi) cos(theta)), and
quad_outer's dummy inputs are u_x = X'' / u1, u_y = Y'' / u1 (eqs. 4.81, 4.82). Inverted along the
reference: u1 = |(X_d'', Y_d'', Z_d'' + g)|, u_x = X_d'' / u1, u_y = Y_d'' / u1, and du_x, du_y
their time derivatives (channels as in quad_learner). ``"reference"`` starts from that table;
``"horizontal"`` from the same with the vertical acceleration left out (Z_d'' = 0: the tilt, and the
thrust that holds height while tilted; on PX4 SIH the reference's thrust made the take-off's z worse,
docs/real_autopilots.md); ``"hover"`` (the default, the thesis) from hover.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..missions.base import TrajectorySample

INITIAL_FEEDFORWARDS = ("hover", "reference", "horizontal")


def check_initial_feedforward(kind: str) -> None:
    """ValueError naming the choices unless ``kind`` is one of INITIAL_FEEDFORWARDS."""
    if kind not in INITIAL_FEEDFORWARDS:
        raise ValueError(f"initial_feedforward must be one of {', '.join(INITIAL_FEEDFORWARDS)}, got {kind!r}")


def drag_inclusive_acc_m_s2(ref: TrajectorySample, drag_1_s: float) -> NDArray[np.float64]:
    """The acceleration the thrust must give along the reference against a linear drag of ``drag_1_s`` times
    the velocity (1/s, per unit mass: PX4 SIH's SIH_KDV / SIH_MASS, 1 N s/m / 1 kg): a + drag v."""
    return np.asarray(ref.acc_m_s2, dtype=np.float64) + drag_1_s * np.asarray(ref.vel_m_s, dtype=np.float64)


def initial_table(kind: str, acc_m_s2: NDArray[np.float64], dt_s: float, gravity_m_s2: float,
                  u_min: tuple[float, ...], u_max: tuple[float, ...],
                  tilt_acc_m_s2: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
    """The (n, 5) table u1, u_x, u_y, du_x, du_y for iteration 1, clipped to [u_min, u_max] per channel.

    ``acc_m_s2``: the reference acceleration on the grid, (n, 3), thesis frame (X north, Y east, Z up).
    ``tilt_acc_m_s2``: where given, the tilt channels (u_x, u_y, du_x, du_y) come from this one instead (the
    reference sampled later by LearnerConfig.initial_tilt_advance_s, for a vehicle whose attitude lags)."""
    table = _flat_table(kind, acc_m_s2, dt_s, gravity_m_s2, u_min, u_max)
    if tilt_acc_m_s2 is not None and kind != "hover":
        table[:, 1:] = _flat_table(kind, tilt_acc_m_s2, dt_s, gravity_m_s2, u_min, u_max)[:, 1:]
    return table


def _flat_table(kind: str, acc_m_s2: NDArray[np.float64], dt_s: float, gravity_m_s2: float,
                u_min: tuple[float, ...], u_max: tuple[float, ...]) -> NDArray[np.float64]:
    check_initial_feedforward(kind)
    acc = np.asarray(acc_m_s2, dtype=np.float64)
    n = acc.shape[0]
    table = np.zeros((n, 5))
    if kind == "hover":
        table[:, 0] = gravity_m_s2
        return table
    if kind == "horizontal":
        acc = acc * np.array([1.0, 1.0, 0.0])
    thrust = acc + np.array([0.0, 0.0, gravity_m_s2])
    u1 = np.linalg.norm(thrust, axis=1)
    table[:, 0] = u1
    safe = np.where(u1 > 1e-9, u1, np.inf)           # free fall (no thrust): no tilt to ask for
    table[:, 1] = acc[:, 0] / safe
    table[:, 2] = acc[:, 1] / safe
    if n > 1:
        table[:, 3] = np.gradient(table[:, 1], dt_s)
        table[:, 4] = np.gradient(table[:, 2], dt_s)
    return np.clip(table, np.asarray(u_min), np.asarray(u_max))
