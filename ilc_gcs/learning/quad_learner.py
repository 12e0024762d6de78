"""The quadrotor learner: online PD / SPD ILC on u1, u_x, u_y, du_x, du_y (eqs. 4.78-4.85), sampled.

Channels and their errors (thesis frame, Z up; ERRATA item 10 and the robustness study):

=======  ==============  ======================  ==================
channel  e               de                      gains (Kp, Kd)
=======  ==============  ======================  ==================
u1       Z_d - Z         dZ_d - dZ               g Kp_z, g Kd_z
ux       X_d - X         dX_d - dX               Kp_x, Kd_x
uy       Y_d - Y         dY_d - dY               Kp_y, Kd_y
dux      dX_d - dX       ddX_d - ddX (see below) Kp_x, Kd_x
duy      dY_d - dY       ddY_d - ddY (see below) Kp_y, Kd_y
=======  ==============  ======================  ==================

u1 is learned as specific thrust (m/s^2, hover = g), which is the thesis's (b/m) u1; the vehicle
profile turns it into normalized thrust. Measured acceleration is the backward difference of the
reported velocity, not the nominal model's (b/m) u1, so vehicles of unknown mass still learn.

With measurement noise (ilc_gcs.estimation): the errors are of the online Kalman estimate, not of the
raw telemetry (below the noise floor the two are the same); the feedback recorded in an iteration
enters the table only through the zero-phase Q-filter (sosfiltfilt) and the iteration-domain gain,
and the summaries' errors are the estimate's (the plant's ground truth gives the true ones).

du_x, du_y are roll and pitch *rates*: their acceleration error and slew are ``tilt_rate.TiltRateChannels``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from protocol.frames import body_rates_from_euler_rates, euler_rates_from_body_rates, ned_to_thesis_position
from protocol.summary import summarize
from protocol.types import AttitudeThrustTarget, VehicleState

from ..estimation.iteration import IterationEstimator, IterationSettings
from ..estimation.kalman import EstimatorSettings, StateEstimator, accel_command_thesis
from ..estimation.noise import NoiseEstimate, NoiseMeter
from ..estimation.probe import noise_power
from ..estimation.repeat import RepeatMeter, RepeatSettings
from .gains import LearningGains, OuterGains, per_channel
from .heading import HeadingLearner, HeadingSettings
from .initial_feedforward import check_initial_feedforward, initial_table
from .laws import PDILC, LawConfig, make_law
from .learner import IterationOutcome
from .memory import IterationMemory
from .qfilter import QFilter
from .quad_outer import LIM_U, desired_attitude
from .schedules import make_schedule
from .tilt_rate import TiltRateChannels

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

    ``initial_feedforward``: iteration 1's table, ``"hover"`` (the thesis: u1 = g, the rest 0),
    ``"reference"`` (the reference's own inputs by differential flatness) or ``"horizontal"`` (those
    without its vertical acceleration; initial_feedforward.py); also what ``forgetting`` pulls back to.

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
    noisy_schedule_s_max: float = 2.0
    tilt_rate_acceleration: str = "auto"
    velocity_noise_schedule_s_max: float = 0.5
    estimation: EstimatorSettings = field(default_factory=EstimatorSettings)
    iteration: IterationSettings = field(default_factory=IterationSettings)
    heading: HeadingSettings = field(default_factory=HeadingSettings)
    repeat: RepeatSettings = field(default_factory=RepeatSettings)
    initial_feedforward: str = "hover"

    def __post_init__(self) -> None:
        check_initial_feedforward(self.initial_feedforward)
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


class QuadLearner:
    """Implements :class:`ilc_gcs.learning.learner.Learner` for a quadrotor mission."""

    def __init__(self, trajectory, config: LearnerConfig | None = None, memory: IterationMemory | None = None) -> None:
        self.config = config or LearnerConfig()
        self.trajectory = trajectory
        dt = self.config.dt_s
        n = int(math.floor(trajectory.duration_s / dt + 1e-9)) + 1
        t = np.arange(n, dtype=np.float64) * dt
        self._des = trajectory.sample(t)
        g = self.config.gravity_m_s2
        big = self.config.thrust_limit_m_s2
        du = self.config.max_tilt_rate_rad_s
        u_min, u_max = (0.0, -0.95, -0.95, -du, -du), (big, 0.95, 0.95, du, du)
        # iteration 1 feedforward: hover everywhere (the thesis), or the reference's flat inputs
        u_initial = initial_table(self.config.initial_feedforward, self._des.acc_m_s2, dt, g, u_min, u_max)
        if memory is None:
            memory = IterationMemory.zeros(t, CHANNELS)
            memory.u[:] = u_initial
        memory.check_compatible(t, CHANNELS)
        kp, kd = per_channel(self.config.gains.kp_xyz, self.config.gains.kd_xyz, g)
        lkp, lkd = self.config.learning.per_channel(g)
        qf = QFilter(self.config.qfilter_hz, self.config.control_rate_hz) if self.config.qfilter_hz else None
        cfg = LawConfig(qfilter=qf, lead_samples=self.config.leads, u_min=u_min, u_max=u_max,
                        filter_offline=any(lkp) or any(lkd))
        schedule = make_schedule(self.config.schedule, self.config.schedule_s_max,
                                 self.config.schedule_error_threshold_m) if self.config.law.startswith("spd") else None
        law = make_law(self.config.law, kp, kd, memory, cfg, schedule=schedule)
        if any(lkp) or any(lkd):
            gains = replace(law.gains, kp_off=tuple(np.add(law.gains.kp_off, lkp)),
                            kd_off=tuple(np.add(law.gains.kd_off, lkd)))
            law = PDILC(gains, memory, law.config)
        self._law: PDILC = law
        self._pos = np.zeros((n, 3))
        self._ang = np.zeros((n, 3))
        self._tilt = TiltRateChannels(dt)
        self.slewed_fraction: float | None = None   # the last completed iteration's share of slewed samples
        self._ff = np.zeros((n, len(CHANNELS)))
        self._applied = np.zeros((n, len(CHANNELS)))
        self._e = np.zeros((n, len(CHANNELS)))
        self._de = np.zeros((n, len(CHANNELS)))
        self._active = False
        yaw_d = np.unwrap(self._des.yaw_rad)
        self._yaw_rate = np.gradient(yaw_d, self.config.dt_s) if n > 1 else np.zeros(n)
        self._estimator = StateEstimator(self.config.estimation, dt)
        self._meter = NoiseMeter(dt, n)
        self.noise: NoiseEstimate | None = None      # the last measurement-noise estimate
        self._iteration = IterationEstimator(self.config.iteration, u_initial)
        self._u_before: NDArray[np.float64] | None = None
        self._heading = HeadingLearner(self.config.heading, n, dt, qf)
        self._repeat = RepeatMeter(self.config.repeat, self.config.control_rate_hz)

    @property
    def grid_t_s(self) -> NDArray[np.float64]:
        return self.memory.t_s

    @property
    def memory(self) -> IterationMemory:
        return self._law.memory

    @property
    def law(self) -> PDILC:
        return self._law

    @property
    def desired(self):
        return self._des

    def begin_iteration(self) -> int:
        self._law.begin_iteration()
        self._pos[:] = np.nan
        self._ang[:] = np.nan
        self._tilt.begin()
        self._applied[:] = np.nan
        self._active = True
        self._u_before = self.memory.u.copy()
        self._heading.begin()
        self._meter.reset()
        self._estimator.set_noise(self.noise)
        self._estimator.begin(self._des.pos_m[0])
        if self._estimator.filtering:
            self._law.limit_factor(self.config.noisy_schedule_s_max)
        if self._estimator.velocity_noisy:
            self._law.limit_factor(self.config.velocity_noise_schedule_s_max)
        if not self._repeat.repeating:
            self._law.limit_factor(self.config.repeat.schedule_s_max)
        if self.slewed_fraction:
            self._law.limit_factor(self.config.slewed_schedule_s_max)
        return self._law.k_next

    @property
    def repeat_ratio(self) -> float | None:
        """nu: the non-repeating share of the unexplained acceleration (ilc_gcs.estimation.repeat)."""
        return self._repeat.ratio

    @property
    def repeat_note(self) -> str | None:
        """One line for the operator while the disturbance is judged not to repeat, else None."""
        r = self.config.repeat
        if self._repeat.repeating or self._repeat.ratio is None:
            return None
        return (f"the disturbance does not repeat (nu = {self._repeat.ratio:.2f} > repeat_tolerance {r.tolerance:g}):"
                f" SPD factor capped at {r.schedule_s_max:g}, learning gain at {r.learning_gain:g}")

    @property
    def model_acceleration(self) -> bool:
        """Whether the du_x, du_y errors take the model's acceleration (module doc), not the measured one."""
        mode = self.config.tilt_rate_acceleration
        return mode == "model" or (mode == "auto" and self._estimator.velocity_noisy)

    @property
    def estimator(self) -> StateEstimator:
        return self._estimator

    @property
    def iteration_estimator(self) -> IterationEstimator:
        return self._iteration

    def setpoint(self, i: int, state: VehicleState) -> AttitudeThrustTarget:
        """The attitude+thrust target for grid sample i, from the state measured at t_i."""
        if not self._active:
            raise RuntimeError("begin_iteration() must be called before setpoint()")
        pos = ned_to_thesis_position(state.pos_ned_m())
        # eqs. 4.81/4.82 take Euler-angle rates; ATTITUDE reports FRD body rates
        droll, dpitch, dyaw = euler_rates_from_body_rates(state.roll_rad, state.pitch_rad, state.rollspeed_rad_s,
                                                     state.pitchspeed_rad_s, state.yawspeed_rad_s)
        vel = ned_to_thesis_position(state.vel_ned_m_s())
        meas_pos, meas_vel = pos, vel
        pos, vel = self._estimator.update(pos, vel)
        d = self._des
        e_pos = d.pos_m[i] - pos
        e_vel = d.vel_m_s[i] - vel
        # acceleration error of the du channels (tilt_rate.py): with noise of the filtered velocity (a noisy
        # position is never differenced twice), with velocity noise the model's (never a differenced velocity)
        e_acc = self._tilt.acceleration_error(e_vel, d.vel_m_s[i], d.vel_m_s[max(i - 1, 0)], self.model_acceleration)
        e = np.array([e_pos[2], e_pos[0], e_pos[1], e_vel[0], e_vel[1]])
        de = np.array([e_vel[2], e_vel[0], e_vel[1], e_acc[0], e_acc[1]])
        u = self._law.propose(i, e, de)
        u[3:5] = self._tilt.slew(u[3:5], self.config.max_tilt_rate_step_rad_s)
        lim = self.tilt_limit(u[0])
        if self.config.compensate_yaw:
            att = desired_attitude(u[1], u[2], u[3], u[4], state.roll_rad, droll, lim=lim,
                                   yaw_rad=state.yaw_rad, yaw_rate_rad_s=dyaw)
        else:
            att = desired_attitude(u[1], u[2], u[3], u[4], state.roll_rad, droll, lim=lim)
        thrust = min(max(u[0], 0.0), self.config.thrust_limit_m_s2)
        # the attitude over the coming period: the measured one, advanced half a period at its rates
        half = 0.5 * self.config.dt_s
        accel = accel_command_thesis(thrust, state.roll_rad + half * droll, state.pitch_rad + half * dpitch,
                                     state.yaw_rad + half * dyaw, self.config.gravity_m_s2)
        self._estimator.command(accel)
        self._tilt.commanded(accel)
        self._meter.add(meas_pos, meas_vel, accel)
        first = self.noise is None and i + 1 == NOISE_FIRST_SAMPLES
        if self.config.estimation.kind == "kalman" and ((i + 1) % NOISE_UPDATE_SAMPLES == 0 or first):
            est = self._meter.estimate(min_samples=NOISE_FIRST_SAMPLES if first else None)
            if est is not None and (self.noise is None or est.samples >= self.noise.samples // 2):
                self._estimator.set_noise(est)
        self._ff[i] = self._law.feedforward(i)
        self._applied[i] = (thrust, att.ux_used, att.uy_used, u[3], u[4])
        self._e[i] = e
        self._de[i] = de
        self._pos[i] = pos
        self._ang[i] = (state.roll_rad, state.pitch_rad, state.yaw_rad)
        yaw_d = self.config.yaw_rad + float(d.yaw_rad[i])        # eq. 4.83: the mission's yaw (0 in chapter 5)
        self._heading.record(i, yaw_d, state.yaw_rad)
        yaw, yaw_rate = self._heading.command(i, yaw_d, float(self._yaw_rate[i]))
        lim = self.config.max_tilt_rate_rad_s
        p, q, r = body_rates_from_euler_rates(att.roll_rad, att.pitch_rad, min(max(att.roll_rate_rad_s, -lim), lim),
                                              min(max(att.pitch_rate_rad_s, -lim), lim), yaw_rate)
        return AttitudeThrustTarget(att.roll_rad, att.pitch_rad, yaw, p, q, r, thrust)

    def tilt_limit(self, u1_m_s2: float) -> float:
        """The bound on the normalized horizontal inputs (sine of the tilt): the listing's 0.95, or less
        when the thrust the z channel asks for (u1) leaves less: height first, so that a vehicle short
        of thrust gives up some x-y tracking instead of falling. With tilt theta at the thrust limit
        T_max the lift is T_max cos(theta), which must stay >= min(u1, T_max) cos_margin."""
        t_max = self.config.thrust_limit_m_s2
        need = min(max(u1_m_s2, 0.0), t_max) / t_max
        if not self.config.height_first:
            return LIM_U
        return min(LIM_U, math.sqrt(max(1.0 - need * need, MIN_TILT_SINE ** 2)))

    @property
    def initial_yaw_rad(self) -> float:
        """The heading the vehicle should start each iteration at."""
        return self.config.yaw_rad + float(self._des.yaw_rad[0])

    def _commit_table(self) -> None:
        """Hand the law the table to store: feedforward at t_n plus the feedback applied at t_{n+L}."""
        fb = self._applied - self._ff
        n = fb.shape[0]
        rows = np.arange(n)
        table = self._ff.copy()
        share = self.config.feedback_learning
        for c, lead in enumerate(self.config.leads):
            table[:, c] += share * fb[np.minimum(rows + lead, n - 1), c]
        for i in range(n):
            self._law.record(i, self._e[i], self._de[i], table[i])

    def end_iteration(self, wall_time_s: float) -> IterationOutcome:
        if not self._active:
            raise RuntimeError("no iteration in progress")
        k = self._law.k_next
        err = self._des.pos_m - self._pos
        summary = summarize(k, err, self._ang, float(self.grid_t_s[-1]), wall_time_s)
        missing = np.isnan(self._applied).any(axis=1)
        if missing.any():
            raise RuntimeError(f"iteration incomplete: no setpoint at sample {int(np.argmax(missing))}; "
                               "abort it instead")
        self._commit_table()
        self.slewed_fraction = self._tilt.slewed / len(self._applied)
        self._heading.end()
        factor = self._law.factor
        self._law.end_iteration(summary.max_position_error_m)
        self._active = False
        est = self._meter.estimate()
        if est is not None:
            self.noise = est
        self._repeat.add(self._meter.residual_accel())
        cap = 1.0 if self._repeat.repeating else self.config.repeat.learning_gain
        assert self._u_before is not None
        power = self.noise_power(factor)
        self.memory.u = self._iteration.blend(self._u_before, self.memory.u, power, cap)
        errors = {"e_x_m": err[:, 0].copy(), "e_y_m": err[:, 1].copy(), "e_z_m": err[:, 2].copy()}
        return IterationOutcome(summary, self.grid_t_s.copy(), self._pos.copy(), self._des.pos_m.copy(),
                                self._ang.copy(), errors)

    def abort_iteration(self, reason: str) -> None:
        self._law.abort_iteration()
        self._active = False

    def noise_power(self, factor: float) -> NDArray[np.float64]:
        """Per channel, the mean square of the stored correction that measurement noise alone causes
        (ilc_gcs.estimation.probe); zero when the estimator sees no noise."""
        cfg, g = self.config, self._law.gains
        n = self._ff.shape[0]
        return noise_power(cfg.estimation, self.noise, cfg.dt_s, n, cfg.feedback_learning * np.asarray(g.kp_on),
                           cfg.feedback_learning * np.asarray(g.kd_on), np.asarray(g.kp_off), np.asarray(g.kd_off),
                           factor, self._law.config.qfilter, accel_from_velocity=not self.model_acceleration)
