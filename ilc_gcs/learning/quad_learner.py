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

u1 is learned as specific thrust (m/s^2, hover = g), the thesis's (b/m) u1; the profile normalizes it. Measured
acceleration is the reported velocity's backward difference, so vehicles of unknown mass still learn.

With measurement noise (ilc_gcs.estimation): the errors are of the online Kalman estimate (below the noise floor:
the raw telemetry); the feedback enters the table through the zero-phase Q-filter and the iteration-domain gain;
once velocity noise is seen, stiffer x-y and a lower Q-filter (``velocity_noise_*``). Summaries: the estimate's error.

du_x, du_y are roll and pitch *rates*: their acceleration error and slew are ``tilt_rate.TiltRateChannels``.
A vehicle short of thrust (the thrust at its limit in the first iteration: ``thrust_capped``): height first with
a reserve, a rate term pulling the angle to its command, the tilt bound on the length of (u_x, u_y), no learning
at the samples at the limit, the best table kept once an iteration is worse (``capped_*``; docs/gcs_gains.md).
An iteration's start offset is not learned (``start_offset.py``).
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from protocol.frames import body_rates_from_euler_rates, euler_rates_from_body_rates, ned_to_thesis_position
from protocol.summary import summarize
from protocol.types import AttitudeThrustTarget, VehicleState

from ..estimation.iteration import IterationEstimator
from ..estimation.kalman import StateEstimator, accel_command_thesis
from ..estimation.noise import NoiseEstimate, NoiseMeter
from ..estimation.probe import noise_power
from ..estimation.repeat import RepeatMeter
from .gains import LearningGains, OuterGains, per_channel, stiffened_note, velocity_noise_kp_on
from .heading import HeadingLearner
from .initial_feedforward import drag_inclusive_acc_m_s2, initial_table
from .laws import PDILC, LawConfig, make_law
from .learner import IterationOutcome
from .learner_config import CHANNELS, NOISE_FIRST_SAMPLES, NOISE_UPDATE_SAMPLES, LearnerConfig
from .memory import IterationMemory
from .qfilter import QFilter
from .quad_outer import desired_attitude
from .schedules import make_schedule
from .start_offset import position_channels_offset_feedback
from .tilt_bound import tilt_limit, tilt_pull_rad_s
from .tilt_rate import TiltRateChannels, edge_taper
from .xy_integral import XyIntegral, at_tilt_bound

__all__ = ["CHANNELS", "LearnerConfig", "LearningGains", "OuterGains", "QuadLearner"]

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
        acc, tilt_acc = (drag_inclusive_acc_m_s2(trajectory.sample(t + adv), self.config.initial_drag_1_s)
                         for adv in (0.0, self.config.initial_tilt_advance_s))
        u_initial = initial_table(self.config.initial_feedforward, acc, dt, g, u_min, u_max, tilt_acc)
        if memory is None:
            memory = IterationMemory.zeros(t, CHANNELS)
            memory.u[:] = u_initial
        memory.check_compatible(t, CHANNELS)
        kp, kd = per_channel(self.config.gains.kp_xyz, self.config.gains.kd_xyz, g)
        lkp, lkd = self.config.learning.per_channel(g)
        qf = self._qfilter(self.config.qfilter_hz) if self.config.qfilter_hz else None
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
        self._kp_on = law.gains.kp_on     # as configured (velocity_noise_kp_xy_scale acts on a copy)
        self.stiff_note: str | None = None      # set once velocity noise stiffens the x-y gains
        self._pos = np.zeros((n, 3))
        self._ang = np.zeros((n, 3))
        self._tilt = TiltRateChannels(dt)
        self._xyi = XyIntegral(self.config.xy_integral, t, g)      # off unless [gains] xy_integral_zero_rad_s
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
        self.thrust_capped = False      # the thrust command reached its limit in the run's first iteration (capped_*)
        self._iterations_done = 0       # completed by this learner (an aborted or re-flown one is not)
        self._best: tuple[int, float, NDArray[np.float64]] | None = None   # capped: (k, error, table flown)
        self.capped_note: str | None = None     # set once the best table is kept (capped_keep_best)
        self._kept: NDArray[np.float64] | None = None
        self._capped_throughout = False     # the iteration in progress began with the capped_* rules on
        self._free_falling = True       # no iteration free of the thrust limit has failed to fall yet
        self._worse_once = False        # the last iteration was worse than the best (capped_keep_best)
        self._last_error_m = math.inf
        self._model_residual = np.zeros((n, 3))     # what the model's acceleration left out (model_residual_gain)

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
            self._lower_qfilter(self.config.velocity_noise_qfilter_hz or None)
        scale = self.config.velocity_noise_kp_xy_scale if self._estimator.velocity_noisy else 1.0
        self._law.set_online_kp(velocity_noise_kp_on(self._kp_on, scale))      # LearnerConfig velocity_noise_*
        if scale != 1.0 and self.stiff_note is None and self.noise is not None:     # said once
            self.stiff_note = stiffened_note(max(self.noise.velocity_m_s), scale, self._kp_on[1], self._law.k_next,
                                             self._law.config.qfilter)
        if not self._repeat.repeating:
            self._law.limit_factor(self.config.repeat.schedule_s_max)
            self._lower_qfilter(self.config.repeat.qfilter_hz)
        if self.slewed_fraction:
            self._law.limit_factor(self.config.slewed_schedule_s_max)
        if self.thrust_capped:
            self._law.limit_factor(self.config.capped_schedule_s_max)
        self._capped_throughout = self.thrust_capped
        self._xyi.begin(self._law.gains.kp_on[1:3], self._law.gains.kd_on[1:3], self._law.factor)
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
                f" SPD factor capped at {r.schedule_s_max:g}, learning gain at {r.learning_gain:g}"
                + ("" if r.qfilter_hz is None else f", Q-filter at {r.qfilter_hz:g} Hz"))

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
        e_acc = self._tilt.acceleration_error(e_vel, d.vel_m_s[i], d.vel_m_s[max(i - 1, 0)], self.model_acceleration,
                                              self._model_residual[i])
        e = np.array([e_pos[2], e_pos[0], e_pos[1], e_vel[0], e_vel[1]])
        if self._estimator.velocity_noisy:      # the rate channels hold the position too (LearnerConfig)
            e[3:5] += self.config.velocity_noise_rate_position_gain_1_s * e_pos[0:2]
        de = np.array([e_vel[2], e_vel[0], e_vel[1], e_acc[0], e_acc[1]])
        u = self._law.propose(i, e, de)
        if self.config.xy_integral.enabled:
            u[1:3] += self._xyi.contribution(i, e_pos[0:2], e_vel[0:2])
        u[3:5] = self._tilt.slew(u[3:5], self.config.max_tilt_rate_step_rad_s)
        lim = self.tilt_limit(u[0], float(e_pos[2] + self.config.capped_height_lookahead_s * e_vel[2]))
        keep = self.config.tilt_keeps_direction and (self.thrust_capped or not self._repeat.repeating)
        if self.config.compensate_yaw:
            att = desired_attitude(u[1], u[2], u[3], u[4], state.roll_rad, droll, lim=lim,
                                   yaw_rad=state.yaw_rad, yaw_rate_rad_s=dyaw, keep_direction=keep)
        else:
            att = desired_attitude(u[1], u[2], u[3], u[4], state.roll_rad, droll, lim=lim, keep_direction=keep)
        self._xyi.integrate(at_tilt_bound((u[1], u[2]), (att.ux_used, att.uy_used)))
        thrust = min(max(u[0], 0.0), self.config.thrust_limit_m_s2)
        if self._iterations_done == 0 and thrust >= self.config.thrust_limit_m_s2:
            self.thrust_capped = True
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
        capped = self.thrust_capped
        roll_rate = att.roll_rate_rad_s + tilt_pull_rad_s(self.config, capped, att.roll_rad - state.roll_rad)
        pitch_rate = att.pitch_rate_rad_s + tilt_pull_rad_s(self.config, capped, att.pitch_rad - state.pitch_rad)
        p, q, r = body_rates_from_euler_rates(att.roll_rad, att.pitch_rad, min(max(roll_rate, -lim), lim),
                                              min(max(pitch_rate, -lim), lim), yaw_rate)
        return AttitudeThrustTarget(att.roll_rad, att.pitch_rad, yaw, p, q, r, thrust)

    def tilt_limit(self, u1_m_s2: float, e_z_m: float = 0.0) -> float:
        """The bound on the normalized horizontal inputs now (tilt_bound.tilt_limit)."""
        return tilt_limit(self.config, self.thrust_capped, u1_m_s2, e_z_m)

    def _lower_qfilter(self, cutoff_hz: float | None) -> None:
        """The Q-filter at ``cutoff_hz`` from now on where below the one in use and Nyquist (None: unchanged)."""
        q, nyquist = self._law.config.qfilter, 0.5 * self.config.control_rate_hz
        if cutoff_hz is not None and cutoff_hz < (nyquist if q is None else min(q.cutoff_hz, nyquist)):
            self._law.config = replace(self._law.config, qfilter=self._qfilter(cutoff_hz))

    def _qfilter(self, cutoff_hz: float) -> QFilter:
        """The Q-filter at cutoff_hz; the thrust table's start mirrored evenly where asked (qfilter.py)."""
        return QFilter(cutoff_hz, self.config.control_rate_hz, even_start_columns=(0,) if
                       self.config.qfilter_even_thrust_start else ())

    @property
    def initial_yaw_rad(self) -> float:
        """The heading the vehicle should start each iteration at."""
        return self.config.yaw_rad + float(self._des.yaw_rad[0])

    def _commit_table(self) -> None:
        """Hand the law the table to store: feedforward at t_n plus the feedback applied at t_{n+L}."""
        fb = self._applied - self._ff
        if self.config.rectify_start_offset:     # the start offset's feedback is not learned (start_offset.py)
            fb[:, :3] -= position_channels_offset_feedback(self._e[0], self._de[0], self._law.gains, self._law.factor,
                                                           self.config.gravity_m_s2, self.grid_t_s)
        n, table, share = fb.shape[0], self._ff.copy(), self.config.feedback_learning
        for c, lead in enumerate(self.config.leads):
            table[:, c] += share * fb[np.minimum(np.arange(n) + lead, n - 1), c]
        if self.thrust_capped:      # what the vehicle could not fly is not learned (LearnerConfig: capped_*)
            at_limit = self._applied[:, 0] >= self.config.thrust_limit_m_s2
            table[at_limit] = self._ff[at_limit]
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
        self._iterations_done += 1
        self.slewed_fraction = self._tilt.slewed / len(self._applied)
        self._heading.end()
        factor = self._law.factor
        self._law.end_iteration(summary.max_position_error_m)
        self._active = False
        est = self._meter.estimate()
        if est is not None:
            self.noise = est
        self._repeat.add(self._meter.residual_accel())
        self._learn_model_residual()
        cap = min(self.config.max_learning_gain, 1.0 if self._repeat.repeating else self.config.repeat.learning_gain)
        free = self.thrust_capped and self._estimator.filtering and not bool(   # noise seen, never at the limit:
            (self._applied[:, 0] >= self.config.thrust_limit_m_s2).any())      # capped_noisy_free_learning_gain
        self._free_falling &= not (free and summary.max_position_error_m >= self._last_error_m)
        self._last_error_m = summary.max_position_error_m
        if self.thrust_capped:
            fast = free and self._free_falling
            cap = min(cap, self.config.capped_noisy_free_learning_gain if fast else self.config.capped_learning_gain)
        assert self._u_before is not None
        power = self.noise_power(factor)
        self.memory.u = self._iteration.blend(self._u_before, self.memory.u, power, cap)
        if self.thrust_capped and self.config.capped_keep_best:
            self._keep_best(k, summary.max_position_error_m, self._u_before, self._capped_throughout, free)
        errors = {"e_x_m": err[:, 0].copy(), "e_y_m": err[:, 1].copy(), "e_z_m": err[:, 2].copy()}
        return IterationOutcome(summary, self.grid_t_s.copy(), self._pos.copy(), self._des.pos_m.copy(),
                                self._ang.copy(), errors)

    def _learn_model_residual(self) -> None:
        """The model's acceleration (thrust along the measured attitude) misses a part of the true one that repeats
        (LearnerConfig ``model_residual_gain``): the last iteration's residual, zero-phase low-passed
        (estimation.repeat), row i - 1 (over [t_(i-1), t_i]) for sample i, enters the table of it at this gain.
        Tapered to 0 over 1 / cutoff at both ends: there the zero-phase filter passes the differenced velocity's
        noise (up to 1.1-2.3 m/s^2 at the first and last sample with 1 cm/s, which unsettled the take-off)."""
        r = self._repeat.last_residual_m_s2
        gain = self.config.model_residual_gain
        if r is None or gain == 0.0 or r.shape[0] != self._model_residual.shape[0] - 1:
            return
        target = np.zeros_like(self._model_residual)
        ramp = int(round(self.config.control_rate_hz / self.config.repeat.cutoff_hz))
        target[1:] = r * edge_taper(r.shape[0], ramp)[:, None]
        self._model_residual += gain * (target - self._model_residual)

    def _keep_best(self, k: int, error_m: float, flown: NDArray[np.float64], throughout: bool,
                   free: bool = False) -> None:
        """Short of thrust, learning cannot reach zero error and the flights are sensitive to small changes of
        the table (heavier vehicle, xy: 0.3-0.8 m from one iteration to the next): once an iteration is worse
        than the best so far, the best iteration's table is flown from then on, without learning
        (``capped_keep_best``): the best feasible version found, and the error never grows again."""
        if self._kept is not None:
            self.memory.u = self._kept.copy()
            return
        if not throughout:      # the rules latched part way through: its table under the rules is another flight
            return
        if self._best is None or error_m <= self._best[1]:
            self._best, self._worse_once = (k, error_m, flown.copy()), False
            return
        if self._estimator.filtering and error_m <= self.config.capped_noisy_worse_ratio * self._best[1]:
            self._worse_once = False
            return      # within what the noise explains: not worse, learning goes on (LearnerConfig)
        if free and not self._worse_once:   # never at the limit: worse twice in a row, not once (LearnerConfig)
            self._worse_once = True
            return
        k_best, e_best, table = self._best
        self._kept = table
        self.memory.u = table.copy()
        self.capped_note = (f"iteration {k} ({error_m:.3g} m) is worse than iteration {k_best} ({e_best:.3g} m)"
                            + (" twice in a row" if free else " with the thrust at its limit") + f": flying iteration "
                            f"{k_best}'s table from now on, without learning (the best feasible version found)")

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
