"""The tilt the thrust leaves (height first) and the capped vehicle's pull of an angle back to its command.

Both are pure functions of the learner's configuration and whether the vehicle was found short of thrust
(``QuadLearner.thrust_capped``: the thrust at its limit in the first iteration; docs/gcs_gains.md).
"""
from __future__ import annotations

import math

from .learner_config import MIN_TILT_SINE, LearnerConfig
from .quad_outer import LIM_U


def tilt_limit(config: LearnerConfig, thrust_capped: bool, u1_m_s2: float, e_z_m: float = 0.0) -> float:
    """The bound on the normalized horizontal inputs (sine of the tilt): the listing's 0.95, or less
    when the thrust the z channel asks for (u1) leaves less: height first, so that a vehicle short
    of thrust gives up some x-y tracking instead of falling. With tilt theta at the thrust limit
    T_max the lift is T_max cos(theta), which must stay >= min(u1, T_max) cos_margin. Once
    thrust-capped, z is given at most ``capped_height_reserve`` T_max while its error ``e_z_m`` (too
    low, m) is small, all of T_max from ``capped_height_full_m`` on (LearnerConfig)."""
    t_max = config.thrust_limit_m_s2
    reserve = t_max
    if thrust_capped:
        ramp = min(max(e_z_m / config.capped_height_full_m, 0.0), 1.0)
        reserve = t_max * (config.capped_height_reserve + (1.0 - config.capped_height_reserve) * ramp)
    need = min(max(u1_m_s2, 0.0), reserve) / t_max
    if not config.height_first:
        return LIM_U
    return min(LIM_U, math.sqrt(max(1.0 - need * need, MIN_TILT_SINE ** 2)))


def tilt_pull_rad_s(config: LearnerConfig, thrust_capped: bool, err_rad: float) -> float:
    """Once thrust-capped: the rate (rad/s) that pulls an angle error beyond the deadband back
    (LearnerConfig ``capped_tilt_gain_1_s``); else 0."""
    band = config.capped_tilt_deadband_rad
    if not thrust_capped or abs(err_rad) <= band:
        return 0.0
    return config.capped_tilt_gain_1_s * (err_rad - math.copysign(band, err_rad))
