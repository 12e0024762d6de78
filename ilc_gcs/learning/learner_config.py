"""The quadrotor learner's settings (:class:`LearnerConfig`) and its channels (eqs. 4.78-4.85).

The channels, their errors and gains are in quad_learner's module doc; each field's meaning and unit
is in the class doc. Every field is a named ``[learner]`` config setting (ilc_gcs.fly.config).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..estimation.iteration import IterationSettings
from ..estimation.kalman import EstimatorSettings
from ..estimation.repeat import RepeatSettings
from .gains import LearningGains, OuterGains
from .heading import HeadingSettings
from .initial_feedforward import check_initial_feedforward
from .xy_integral import XyIntegralSettings

__all__ = ["CHANNELS", "LearnerConfig", "LearningGains", "OuterGains"]

CHANNELS = ("u1", "ux", "uy", "dux", "duy")
NOISE_UPDATE_SAMPLES = 20         # how often (samples) the noise estimate re-tunes the online filter
NOISE_FIRST_SAMPLES = 8           # the first estimate of a run that knows no noise yet (differenced noisy
                                  # velocity saturates the rotors within a tenth of a second)
TILT_RATE_ACCELERATIONS = ("auto", "measured", "model")
MIN_TILT_SINE = 0.1               # height first never takes x-y authority below this (about 6 deg)


@dataclass(frozen=True)
class LearnerConfig:
    """How the quadrotor learner flies and learns a mission.

    ``lead_samples``: per channel (u1, ux, uy, dux, duy), how many samples later the feedback that
    is committed to the stored input at t_n was taken (u_{k+1}(t_n) = u_k(t_n) + fb_k(t_{n+L})): the
    error at t_n cannot depend on the input at t_n, so a lead matching the relative degree lets every
    sample learn (ERRATA, robustness study). One int applies to every channel.

    ``max_specific_thrust_m_s2``: the vehicle's maximum collective thrust over its mass, that is
    g / hover_thrust_norm (the vehicle profile knows it). The default is the OS4's 9.75 N / 0.52 kg.

    ``thrust_headroom``: the fraction of the maximum kept free for the vehicle's attitude loop. The
    learner never asks for more than (1 - headroom) of the maximum, and its stored u1 is clipped there
    (anti-windup): a mixer that keeps attitude authority lowers the collective whenever the
    differentials need room, and an outer loop that then asks for still more thrust and a faster
    turn runs away (eq. 5.2's roll and pitch disturbance alone take 17 % of the OS4's rotor range).

    ``compensate_yaw``: rotate the learned (u_x, u_y) into the measured heading (quad_outer).

    ``max_tilt_rate_rad_s``: the largest roll and pitch rate the learner commands, and the bound of
    its stored du_x, du_y (which are rates of the normalized horizontal acceleration, ~ rad/s): a rate
    command beyond what the attitude loop can follow only saturates the rotors (clean missions need
    under 0.8 rad/s; a non-repeating disturbance learned at high frequency asked for tens).

    ``max_tilt_rate_step_rad_s``: the largest change of du_x, du_y (~ the roll and pitch rate commands,
    rad/s) from one sample to the next. Clean missions change them by at most 0.19 rad/s per sample (xy,
    iteration 2), so it never acts there; a disturbance with 20 Hz content reached them through the
    differenced velocity at 3 rad/s per sample, and an eq. 4.78 attitude law answers a rate step with its
    Kd, straight to the rotors (the circle under --disturbance random lost control in iteration 1).
    ``slewed_schedule_s_max``: s(k) is capped here after an iteration in which that bound acted.

    ``height_first``: bound the tilt by the thrust the z channel leaves (``tilt_limit``).

    Once the thrust command has reached ``thrust_limit_m_s2`` in the run's first iteration (the vehicle is
    short of thrust for the mission: the heavier OS4 at full eq. 5.2; never on a clean mission, whose u1
    peaks at 15.3 of 18.75 m/s^2; a limit first reached by a later iteration is the learning's or a
    non-repeating disturbance's doing, not the vehicle's), for the rest of the run (``thrust_capped``):

    * ``capped_height_reserve`` (dimensionless, of the thrust limit): height first reserves at most this
      share of the thrust for z, so that the z feedback's transient demand (g Kp_z = 118 m/s^2 per m) does
      not starve x-y at the MIN_TILT_SINE floor while z is on track; the reserve ramps up to the whole
      limit as the height error (too low) predicted ``capped_height_lookahead_s`` (s) ahead at the vertical
      velocity error grows to ``capped_height_full_m`` (m).
    * ``capped_tilt_gain_1_s`` (1/s): the roll and pitch rate commands get a term pulling the measured
      angle to the commanded one beyond ``capped_tilt_deadband_rad``: an eq. 4.78 attitude law follows the
      rate command (Kd) far more than the angle (Kp / Kd = 0.67 1/s on the OS4), so a clamped angle
      command alone left the heavier vehicle at 15-25 deg against 4 deg commanded.
    * the learning is frozen at the samples whose thrust command was at the limit (the table there keeps
      the last iteration's value: an update the vehicle could not fly is not learned), and the iteration
      gain is capped at ``capped_learning_gain``, s(k) at ``capped_schedule_s_max``.
    * ``capped_keep_best``: once an iteration is worse than the best so far, the best iteration's table is
      flown from then on, without learning (quad_learner ``_keep_best``); only iterations begun with these
      rules on are candidates (the one that latched them part way through would not fly again as it did).
      While the estimator sees measurement noise, an iteration is worse only above ``capped_noisy_worse_ratio``
      (dimensionless) times the best: with 1 cm/s of velocity noise the z feedback alone put the nominal OS4's
      take-off at the thrust limit for 0.13-0.16 s of iteration 1 (in process, seeds 0-2), the rules latched,
      and over MAVLink iteration 9 at 6.95 mm "worse" than 8 at 6.56 mm froze the table: 6.0-11 mm over
      iterations 10-50. (Latching only after 0.3-0.5 s at the limit spared the take-off but not the noisy
      circle, whose iteration 1 does fall 1.5 m behind: unlatched it aborted at the 2 m bound.)
    * While the estimator sees measurement noise, an iteration whose thrust command never met the limit is
      learned at ``capped_noisy_free_learning_gain`` (dimensionless, (0, 1]; = ``capped_learning_gain``: off)
      while every such iteration's error has fallen (the capped gain from the first that did not), and it
      freezes the table only when worse than the best twice in a row: the limit was met in a noisy iteration
      1, not by a vehicle short of thrust. The noisy circle's iteration 1 (1.5 m) latched the rules and the
      gain of 0.3 took 0.7 x per iteration, 10.6 mm at iteration 10; now 4.41 mm over MAVLink (session 9).
      Never freezing let a slow growth run to 85-111 mm (docs/gcs_gains.md).
    * ``max_learning_gain`` (dimensionless, (0, 1]; 1: no cap) caps the iteration-domain gain of every channel,
      below the data-driven one. At gain 1 the table takes in all of an iteration's part that does not repeat, and
      the next iteration flies its negative: the px4 profile through the 20 +- 5 ms relay had y at t = 5 s with a
      lag-1 autocorrelation of -0.37..-0.64 over iterations 3-15 (the echo e_k = w_k - w_(k-1): -0.5) and single
      later iterations at 3.5-4.8 mm; at 0.5 (the px4 profile's default, fly/tuning.py) 1.26 mm sd instead of
      1.64-2.01 and no later iteration above 3.3 mm (session 10, docs/gcs_gains.md).

    ``noisy_schedule_s_max``: the SPD factor s(k) is capped here while the estimator sees measurement
    noise (the online gain multiplies the noise it feeds back, and the filter's lag eats into the
    sampled loop's margin: at s = 3 the circle with 5 mm noise ran away in iteration 3, at 2 it did not).

    ``feedback_learning``: the fraction (dimensionless, [0, 1]) of the online feedback applied in an
    iteration that is stored for the next: 1 is the thesis's online law (eqs. 4.79-4.85: the feedback
    gains are the learning gains); 0 makes the feedback only feedback, and the learning then comes
    from ``learning`` alone. ``learning``: learning gains apart from the feedback gains
    (:class:`LearningGains`), so that a vehicle whose attitude delay caps its feedback gains (phase
    margin, vehicles/gains.py) can still learn at its own rate.

    ``tilt_rate_acceleration``: the acceleration in the du_x, du_y errors: "measured" (backward
    difference of the velocity error), "model" (the commanded thrust along the measured attitude) or
    "auto" (model while the estimator sees velocity noise, module doc).
    ``velocity_noise_schedule_s_max``: the cap of s(k) while velocity noise is seen (below
    ``noisy_schedule_s_max``: the online feedback answers the filtered velocity's error every
    iteration, and ILC cannot learn what does not repeat; measured on xy with 1 cm/s: s = 1 levels off at
    1-2 cm true error, s = 0.5 at 3-9 mm).
    ``velocity_noise_rate_position_gain_1_s`` (1/s): while velocity noise is seen, the du_x, du_y errors are
    dX_d - dX + c (X_d - X) instead of dX_d - dX. The attitude loop follows the rate command far more than
    the angle, so the position term of u_x, u_y barely holds the position, and the velocity estimate's slow
    error (with the model's acceleration along a noisy attitude) walked it off by up to 9 mm over an
    iteration (xy, 1 cm/s, 5 mm, 0.2 deg). 0 turns it off; without velocity noise it never acts.
    ``velocity_noise_kp_xy_scale`` (dimensionless): from the iteration after velocity noise is seen, the x-y
    position gains (Kp_x, Kp_y of u_x, u_y, du_x, du_y) are this many times the configured ones. Below its
    bandwidth a PD loop's position follows Kd / Kp times the velocity estimate's error, and 1 cm/s of white
    velocity noise leaves the Kalman estimate 1-2 mm/s off over half a second: at Kp = Kd = 2 the x-y error
    wandered 5-6.5 mm at 0.2-0.3 Hz in single iterations, the feedback's answer, not the table's (frozen tables
    gave the same). 3 (Kp 6) with the Q-filter below, over 50 noisy iterations: 4.3-4.9 mm at most over
    iterations 10-50 on all five missions (was 6.0-6.6 mm). 1 turns it off; without velocity noise it never acts.
    The px4 and ardupilot profiles take 1: their gains are chosen for a phase margin (fly/tuning.py).
    ``velocity_noise_qfilter_hz`` (Hz; 0: off): from the iteration after velocity noise is seen, the Q-filter's
    cutoff is at most this. Each table takes in the feedback's answer to that iteration's noise; at 10 Hz the
    circle's (thrust-capped, learned at 0.5) rose from 3.1 mm at iteration 9 to 6.1 at 15 and the table was kept
    there (capped_keep_best), 10 of iterations 10-50 at 5.1-6.6 mm; at 4 Hz none, at most 4.5 mm. The px4 and
    ardupilot profiles' chosen cutoffs (1.0, 1.2 Hz) are lower already.
    ``tilt_keeps_direction``: the height-first tilt bound shortens (u_x, u_y) along its own direction
    (quad_outer ``bound_direction``) before the listing's per-axis clamps, once thrust-capped (session 6) or
    once the disturbance is judged not to repeat (session 7; ilc_gcs.estimation.repeat). Clamped per axis the
    acceleration points along the heading frame's diagonal, and once eq. 5.2's d4 (or a random one) has
    turned the heading 5-30 deg that is away from the path: the heavier xy_long's iteration 1 (y fell 5 m
    behind x, then the vehicle turned past 90 deg), the circle under ``--disturbance random`` (z's answers to
    d1 shrink the bound for a moment; e_y 0.04 -> 5.8 m within 4 s of an iteration). Not on every flight:
    the circle with 1 cm/s of velocity noise then aborted in iteration 1 (1.88-2 m against its 1.87 m bound;
    1.53 m with the per-axis clamps).

    ``initial_feedforward``: iteration 1's table, ``"hover"`` (the thesis: u1 = g, the rest 0),
    ``"reference"`` (the reference's own inputs by differential flatness) or ``"horizontal"`` (those
    without its vertical acceleration; initial_feedforward.py); also what ``forgetting`` pulls back to.
    ``initial_tilt_advance_s``: that table's tilt channels (u_x, u_y, du_x, du_y) taken from the reference
    this much later (s; 0: aligned), so that a vehicle whose attitude follows its command late (delay plus a
    first-order lag, vehicles/identify.py) tilts when the reference does; u1 stays aligned (no attitude loop).
    ``initial_drag_1_s``: a linear drag (1/s, per unit mass) that table works against: the flat inputs of
    a + drag v instead of a (PX4 SIH: SIH_KDV 1 N s/m on SIH_MASS 1 kg).

    ``estimation``: the online state estimator (ilc_gcs.estimation.kalman); ``iteration``: the
    learning gain from the data and forgetting (ilc_gcs.estimation.iteration); ``heading``: the yaw
    feed-forward learned from the ground station (ilc_gcs.learning.heading); ``repeat``: when the
    disturbance does not repeat, s(k) is capped (ilc_gcs.estimation.repeat).
    """

    control_rate_hz: float = 100.0
    law: str = "spd"
    schedule: str = "bounded"
    schedule_s_max: float = 3.0
    schedule_error_threshold_m: float = 2e-3
    gains: OuterGains = field(default_factory=OuterGains)
    learning: LearningGains = field(default_factory=LearningGains)
    feedback_learning: float = 1.0
    qfilter_hz: float | None = 10.0
    lead_samples: int | tuple[int, int, int, int, int] = (1, 2, 2, 2, 2)
    gravity_m_s2: float = 9.81
    max_specific_thrust_m_s2: float = 18.75
    thrust_headroom: float = 0.0
    yaw_rad: float = 0.0                  # heading offset added to the mission's own yaw (rad)
    compensate_yaw: bool = True
    max_tilt_rate_rad_s: float = 3.0
    max_tilt_rate_step_rad_s: float = 0.5
    slewed_schedule_s_max: float = 1.0
    height_first: bool = True
    capped_height_reserve: float = 0.93
    capped_height_full_m: float = 0.3
    capped_height_lookahead_s: float = 0.3
    capped_tilt_gain_1_s: float = 5.0
    capped_tilt_deadband_rad: float = 0.05
    capped_learning_gain: float = 0.3
    capped_schedule_s_max: float = 1.0
    capped_keep_best: bool = True
    capped_noisy_worse_ratio: float = 1.5
    capped_noisy_free_learning_gain: float = 0.5
    max_learning_gain: float = 1.0
    tilt_keeps_direction: bool = True
    noisy_schedule_s_max: float = 2.0
    tilt_rate_acceleration: str = "auto"
    velocity_noise_schedule_s_max: float = 0.5
    velocity_noise_rate_position_gain_1_s: float = 3.0
    velocity_noise_kp_xy_scale: float = 3.0
    velocity_noise_qfilter_hz: float = 4.0
    model_residual_gain: float = 0.2
    rectify_start_offset: bool = True
    qfilter_even_thrust_start: bool = False
    estimation: EstimatorSettings = field(default_factory=EstimatorSettings)
    iteration: IterationSettings = field(default_factory=IterationSettings)
    heading: HeadingSettings = field(default_factory=HeadingSettings)
    repeat: RepeatSettings = field(default_factory=RepeatSettings)
    initial_feedforward: str = "hover"
    initial_tilt_advance_s: float = 0.0
    initial_drag_1_s: float = 0.0
    xy_integral: XyIntegralSettings = field(default_factory=XyIntegralSettings)   # off by default (xy_integral.py)

    def __post_init__(self) -> None:
        check_initial_feedforward(self.initial_feedforward)
        if not (math.isfinite(self.initial_tilt_advance_s) and 0.0 <= self.initial_tilt_advance_s <= 2.0):
            raise ValueError(f"initial_tilt_advance_s must be in [0, 2] s, got {self.initial_tilt_advance_s!r}")
        if not (math.isfinite(self.initial_drag_1_s) and 0.0 <= self.initial_drag_1_s <= 10.0):
            raise ValueError(f"initial_drag_1_s must be in [0, 10] 1/s, got {self.initial_drag_1_s!r}")
        if not (math.isfinite(self.control_rate_hz) and self.control_rate_hz > 0):
            raise ValueError(f"control_rate_hz must be > 0, got {self.control_rate_hz}")
        leads = self.leads
        if len(leads) != len(CHANNELS) or any(v < 0 for v in leads):
            raise ValueError(f"lead_samples must be one int >= 0 or {len(CHANNELS)} of them, got {self.lead_samples!r}")
        if not (math.isfinite(self.max_specific_thrust_m_s2) and self.max_specific_thrust_m_s2 > self.gravity_m_s2):
            raise ValueError(f"max_specific_thrust_m_s2 must exceed g = {self.gravity_m_s2} (a vehicle that can hover),"
                             f" got {self.max_specific_thrust_m_s2}")
        if not (0.0 <= self.feedback_learning <= 1.0):
            raise ValueError(f"feedback_learning must lie in [0, 1], got {self.feedback_learning}")
        if not (0.0 <= self.thrust_headroom < 1.0):
            raise ValueError(f"thrust_headroom must lie in [0, 1), got {self.thrust_headroom}")
        if self.tilt_rate_acceleration not in TILT_RATE_ACCELERATIONS:
            raise ValueError(f"tilt_rate_acceleration must be one of {', '.join(TILT_RATE_ACCELERATIONS)},"
                             f" got {self.tilt_rate_acceleration!r}")
        if not 0.0 < self.max_learning_gain <= 1.0:
            raise ValueError(f"max_learning_gain must lie in (0, 1], got {self.max_learning_gain}")
        if not 0.0 < self.capped_noisy_free_learning_gain <= 1.0:
            raise ValueError(f"capped_noisy_free_learning_gain must lie in (0, 1], got "
                             f"{self.capped_noisy_free_learning_gain}")
        if not (0.0 < self.capped_height_reserve <= 1.0 and 0.0 < self.capped_learning_gain <= 1.0):
            raise ValueError(f"capped_height_reserve and capped_learning_gain must lie in (0, 1], got "
                             f"{self.capped_height_reserve}, {self.capped_learning_gain}")
        for name in ("capped_height_full_m", "capped_tilt_deadband_rad", "capped_schedule_s_max"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be finite and > 0, got {v}")
        if not (math.isfinite(self.capped_noisy_worse_ratio) and self.capped_noisy_worse_ratio >= 1.0):
            raise ValueError(f"capped_noisy_worse_ratio must be finite and >= 1, got {self.capped_noisy_worse_ratio}")
        if not (math.isfinite(self.capped_tilt_gain_1_s) and self.capped_tilt_gain_1_s >= 0):
            raise ValueError(f"capped_tilt_gain_1_s must be finite and >= 0, got {self.capped_tilt_gain_1_s}")
        if not (math.isfinite(self.velocity_noise_rate_position_gain_1_s)
                and self.velocity_noise_rate_position_gain_1_s >= 0):
            raise ValueError("velocity_noise_rate_position_gain_1_s must be finite and >= 0, got "
                             f"{self.velocity_noise_rate_position_gain_1_s}")
        if not (math.isfinite(self.velocity_noise_kp_xy_scale) and self.velocity_noise_kp_xy_scale > 0):
            raise ValueError(f"velocity_noise_kp_xy_scale must be finite and > 0, got "
                             f"{self.velocity_noise_kp_xy_scale}")
        if not (math.isfinite(self.velocity_noise_qfilter_hz) and self.velocity_noise_qfilter_hz >= 0):
            raise ValueError(f"velocity_noise_qfilter_hz must be finite and >= 0 Hz (0: off), "
                             f"got {self.velocity_noise_qfilter_hz}")
        if not (0.0 <= self.model_residual_gain <= 1.0):
            raise ValueError(f"model_residual_gain must lie in [0, 1], got {self.model_residual_gain}")
        for name in ("max_tilt_rate_rad_s", "max_tilt_rate_step_rad_s", "slewed_schedule_s_max", "noisy_schedule_s_max",
                     "velocity_noise_schedule_s_max"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be finite and > 0, got {v}")

    @property
    def thrust_limit_m_s2(self) -> float:
        """The largest specific thrust the learner commands or stores."""
        return (1.0 - self.thrust_headroom) * self.max_specific_thrust_m_s2

    @property
    def leads(self) -> tuple[int, ...]:
        if isinstance(self.lead_samples, int):
            return (self.lead_samples,) * len(CHANNELS)
        return tuple(int(v) for v in self.lead_samples)

    @property
    def dt_s(self) -> float:
        return 1.0 / self.control_rate_hz
