"""The learner's settings for a real vehicle, chosen from its attitude response (vehicles/gains.py).

For the ``px4`` and ``ardupilot`` profiles the x-y gains, the SPD multiplier cap, the Q-filter and
the leads come from the vehicle's attitude delay and bandwidth (the per-profile default measured on
the SITLs, or identified at the start of the run with ``--identify``), for the phase margin of
``[learner] phase_margin_deg``. Anything the config file sets explicitly wins. Our plant keeps the
learner's own defaults (it answers in a few ms; docs/gcs_gains.md).
"""
from __future__ import annotations

from dataclasses import replace
from typing import Any, Callable

from protocol.types import vec3

from ..config import GcsConfig
from ..learning.quad_learner import LearnerConfig, OuterGains
from ..vehicles.gains import PROFILE_RESPONSES, ChosenGains, choose_gains, z_delay_budget
from ..vehicles.identify import AttitudeResponse
from .runner import SafetyOptions

DEFAULT_PHASE_MARGIN_DEG = 40.0
DEFAULT_KP_OVER_KD = 0.5
# The online estimator per profile where its default does not fit the vehicle. PX4 SIH's reported velocity
# and position disagree by decimetres per second for seconds (its EKF's position wanders slowly with the
# white 0.2/0.5 m noise of the simulated GPS it fuses, its velocity does not): a Kalman filter that fuses them
# as one consistent state turned that into thrust at 0 and 1 (take-off at x4: e_z 1.5-2.0 m in 3 of 10
# iterations, xy: the height floor in iteration 1); on the raw estimate 0.06-0.18 m (docs/real_autopilots.md).
# ArduCopter's EKF reports a vertical velocity 2-5 cm/s off the derivative of its own position while a climb
# decelerates, and the z channel stalled at e = -(Kd/Kp) de, 7-9 mm; horizontally its velocity bias (1-2 cm/s)
# alternated from settle to settle and the x error with it (2-11 mm): below 2, 2, 5 Hz its velocity comes from
# the position on all three axes (session 4, docs/real_autopilots.md). Any [estimation] key set in the config
# wins over these.
# PX4 (session 12): below 0.5 Hz the velocity comes from the position too; the take-off's errors at x4 halved
# (with the fly-back on our cascade, which did not settle in 60 s on the reported velocity), xy's unchanged; at
# 2 Hz xy's iteration 1 grew to 1.1-1.4 m (the estimate's position lags in the manoeuvre).
PROFILE_ESTIMATOR: dict[str, dict[str, Any]] = {
    "px4": {"kind": "none", "velocity_from_position": "xyz", "velocity_crossover_hz": 0.5},
    "ardupilot": {"velocity_from_position": "xyz", "velocity_crossover_hz": (2.0, 2.0, 5.0)}}
# Iteration 1's feed-forward per profile (learning/initial_feedforward.py) where hover is not the right start.
# PX4 SIH's 115 ms attitude delay caps Kp_xy at 0.125: on feedback alone the xy mission fell 1.68 m behind at
# t = 1.95 s and aborted in iteration 1; the reference's vertical thrust made the take-off's z worse there
# (0.14-0.38 m against 0.04-0.18 m from hover; docs/real_autopilots.md). [learner] initial_feedforward wins.
PROFILE_INITIAL_FEEDFORWARD: dict[str, str] = {"px4": "horizontal"}
# [safety] per profile where the default does not fit the vehicle. PX4: an iteration whose setpoints fell 110 and
# 136 ms behind the vehicle's clock (the ground station at load 6 could not keep x4's 400 steps per wall second)
# lost control (thrust saturated half the time, position bound at 1.5-2.6 s): its z loop (Kp_z 12, Kd_z 3, times g:
# 74 deg at 29.7 rad/s) has no margin left beyond 43 ms (vehicles/gains.py z_delay_budget; session 5 reckoned
# 46 deg at 4.2 rad/s without g). Such an iteration is flown again instead (runner.py);
# [safety] max_behind_s in the config wins.
PROFILE_MAX_BEHIND_S: dict[str, float] = {"px4": 0.08}
# Profiles whose iterations are also flown again when the setpoints' latency, averaged over 0.5 s (2.3 periods of
# the z loop's 4.7 Hz crossover), exceeds what the z loop stands with Z_LATENCY_MARGIN_DEG of phase margin left
# (gains.z_delay_budget; Kp_z 12, Kd_z 3: 43 ms of vehicle time, 9 ms of wall time at x5), each setpoint within
# max_behind_s. A stop rule, not a design target: at 0 deg the loop stops damping. 20 deg (32 ms, over 0.25 s)
# stopped iterations at load 7 that flew as well as the others (33-36 ms, 3-6 mm), and 3 re-flights in a row
# ended the run; with 0 deg over 0.5 s, 3 take-offs x5 at load 7-10 had no such stop (docs/real_autopilots.md,
# "A latency held"). [safety] max_mean_behind_s wins.
PROFILE_Z_LATENCY_GUARD = frozenset({"ardupilot"})
# [learner] max_learning_gain per profile. PX4 through the 20 +- 5 ms relay (session 10): at gain 1 the table took
# in each iteration's part that does not repeat and the next iteration flew its negative (y at t = 5 s, iterations
# 3-15: lag-1 autocorrelation -0.37..-0.64, sd 1.64-2.01 mm, single iterations at 3.5-4.8 mm); at 0.5 sd 1.26 mm,
# none above 3.3 mm (docs/gcs_gains.md). [learner] max_learning_gain in the config wins.
PROFILE_MAX_LEARNING_GAIN: dict[str, float] = {"px4": 0.5}
# The linear drag iteration 1's table works against (1/s per unit mass). PX4 SIH: SIH_KDV 1 N s/m on SIH_MASS 1 kg
# (its defaults); measured in an xy iteration at 3.2 m/s and 20-23 deg of tilt per axis: 1.0 m/s^2 where the tilt
# gives 4.0-4.2, (4.1 - 1.0) / 3.2 = 1.0 1/s. Without it iteration 1 fell 1.6 m behind in 2.6-2.8 s and aborted
# on the position bound (5 of 6 runs, session 11). [learner] initial_drag_1_s wins.
PROFILE_INITIAL_DRAG_1_S: dict[str, float] = {"px4": 1.0}
Z_LATENCY_MARGIN_DEG = 0.0
# The x-y integral's zero per profile, as a share of the chosen crossover (learning/xy_integral.py; 0.2 costs
# atan(0.2) = 11.3 deg of phase margin). None: on PX4 SIH x4 (session 11, 6 alternating 10-iteration take-offs
# each) the zero at 0.46 rad/s (0.2 of the crossover) took iterations 2-10 from 453 to 412 mm on average (p 0.05-0.12)
# and the x-y error over 2.5-5 s from 320 to 266 mm rms, but iteration 10 stayed at 71-200 % of iteration 1 (default
# 70-136 %), two landings each showed no gain, and the start offset (median 0.59 of each iteration's max) is
# untouched (docs/real_autopilots.md). [gains] xy_integral_zero_rad_s in the config turns it on.
PROFILE_XY_INTEGRAL_CROSSOVER_SHARE: dict[str, float] = {}


def default_response(profile_name: str) -> AttitudeResponse | None:
    """The measured per-profile attitude response, or None for vehicles we do not tune (our plant)."""
    return PROFILE_RESPONSES[profile_name] if profile_name in PROFILE_RESPONSES else None


def tune(lcfg: LearnerConfig, cfg: GcsConfig, response: AttitudeResponse,
         print_fn: Callable[[str], None] = print, profile_name: str | None = None) -> tuple[LearnerConfig, ChosenGains]:
    """``lcfg`` with the gains chosen for ``response`` (and the online estimator settings of PROFILE_ESTIMATOR
    for ``profile_name``), except where the config file sets them."""
    chosen = choose_gains(response, lcfg.dt_s, cfg.get("learner", "phase_margin_deg", DEFAULT_PHASE_MARGIN_DEG),
                          cfg.get("learner", "kp_over_kd_xy", DEFAULT_KP_OVER_KD), base_leads=lcfg.leads)
    kp, kd = list(lcfg.gains.kp_xyz), list(lcfg.gains.kd_xyz)
    if not cfg.has("gains", "kp_xyz"):
        kp[0] = kp[1] = chosen.kp_xy
    if not cfg.has("gains", "kd_xyz"):
        kd[0] = kd[1] = chosen.kd_xy
    out = replace(lcfg, gains=OuterGains(vec3(kp), vec3(kd)))
    if profile_name in PROFILE_ESTIMATOR:
        chosen_est = {k: v for k, v in PROFILE_ESTIMATOR[profile_name].items() if not cfg.has("estimation", k)}
        if chosen_est:
            out = replace(out, estimation=replace(out.estimation, **chosen_est))
            said = ", ".join(v if k == "kind" else f"{k} = {v!r}" for k, v in chosen_est.items())
            print_fn(f"online estimator: {said} (the {profile_name} profile's default)")
    if profile_name in PROFILE_INITIAL_FEEDFORWARD and not cfg.has("learner", "initial_feedforward"):
        out = replace(out, initial_feedforward=PROFILE_INITIAL_FEEDFORWARD[profile_name])
    if out.initial_feedforward != "hover" and not cfg.has("learner", "initial_tilt_advance_s"):
        out = replace(out, initial_tilt_advance_s=response.lag_s)
    if profile_name in PROFILE_INITIAL_DRAG_1_S and not cfg.has("learner", "initial_drag_1_s"):
        out = replace(out, initial_drag_1_s=PROFILE_INITIAL_DRAG_1_S[profile_name])
    if profile_name is not None:
        advance = f", tilt {out.initial_tilt_advance_s * 1e3:.0f} ms ahead" if out.initial_tilt_advance_s else ""
        drag = f", against a drag of {out.initial_drag_1_s:g} 1/s" if out.initial_drag_1_s else ""
        print_fn(f"iteration 1 feed-forward: {out.initial_feedforward}{advance}{drag}")
    if profile_name in PROFILE_MAX_LEARNING_GAIN and not cfg.has("learner", "max_learning_gain"):
        out = replace(out, max_learning_gain=PROFILE_MAX_LEARNING_GAIN[profile_name])
        print_fn(f"iteration-domain gain at most {out.max_learning_gain:g} (the {profile_name} profile's default)")
    if not cfg.has("learner", "schedule_s_max"):
        out = replace(out, schedule_s_max=chosen.schedule_s_max)
    if not cfg.has("learner", "velocity_noise_kp_xy_scale"):     # the chosen Kp_xy holds the phase margin
        out = replace(out, velocity_noise_kp_xy_scale=1.0)
    out = _xy_integral(out, cfg, chosen, profile_name, print_fn)
    if not cfg.has("learner", "qfilter_hz"):
        out = replace(out, qfilter_hz=chosen.qfilter_hz)
    if not cfg.has("learner", "lead_samples"):
        leads = lcfg.leads
        # u1 keeps its lead: thrust acts without the attitude loop
        out = replace(out, lead_samples=(leads[0], *chosen.lead_samples[1:]))
    print_fn(f"attitude response: {response.describe()}")
    print_fn(f"chosen for {cfg.get('learner', 'phase_margin_deg', DEFAULT_PHASE_MARGIN_DEG):g} deg of phase margin: "
             f"{chosen.describe()}; in use: kp_xyz {list(out.gains.kp_xyz)}, kd_xyz {list(out.gains.kd_xyz)}, "
             f"SPD cap {out.schedule_s_max:g}, Q-filter {out.qfilter_hz} Hz, leads {list(out.leads)}")
    return out, chosen


def _xy_integral(lcfg: LearnerConfig, cfg: GcsConfig, chosen: ChosenGains, profile_name: str | None,
                 print_fn: Callable[[str], None]) -> LearnerConfig:
    """``lcfg`` with the profile's x-y integral zero (PROFILE_XY_INTEGRAL_CROSSOVER_SHARE of the crossover) unless
    the config sets one; the zero in use and the phase it costs at the crossover are printed."""
    wc = chosen.margins.crossover_rad_s
    share = PROFILE_XY_INTEGRAL_CROSSOVER_SHARE.get(profile_name or "")
    if share is not None and not cfg.has("gains", "xy_integral_zero_rad_s"):
        lcfg = replace(lcfg, xy_integral=replace(lcfg.xy_integral, zero_rad_s=share * wc))
    xi = lcfg.xy_integral
    if xi.enabled:
        cost = xi.phase_cost_deg(wc)
        print_fn(f"x-y integral: zero {xi.zero_rad_s:.3g} rad/s ({xi.zero_rad_s / wc:.2f} of the crossover, "
                 f"{wc:.2f} rad/s), clamp {xi.max_tilt_deg:g} deg: phase margin about "
                 f"{chosen.margins.phase_margin_deg - cost:.1f} deg ({cost:.1f} deg less)")
    return lcfg


def profile_safety(safety: SafetyOptions, cfg: GcsConfig, profile_name: str,
                   print_fn: Callable[[str], None] = print, lcfg: LearnerConfig | None = None) -> SafetyOptions:
    """``safety`` with the PROFILE_MAX_BEHIND_S default of ``profile_name`` and, for PROFILE_Z_LATENCY_GUARD, a
    max_mean_behind_s from the z gains of ``lcfg`` (gains.z_delay_budget), unless the config file sets them."""
    if profile_name in PROFILE_MAX_BEHIND_S and not cfg.has("safety", "max_behind_s"):
        print_fn(f"safety: max_behind_s = {PROFILE_MAX_BEHIND_S[profile_name]:g} s (the {profile_name} profile's "
                 "default)")
        safety = replace(safety, max_behind_s=PROFILE_MAX_BEHIND_S[profile_name])
    if profile_name in PROFILE_Z_LATENCY_GUARD and lcfg is not None and not cfg.has("safety", "max_mean_behind_s"):
        budget = z_delay_budget(lcfg.gains.kp_xyz[2], lcfg.gains.kd_xyz[2], lcfg.dt_s, Z_LATENCY_MARGIN_DEG,
                                lcfg.gravity_m_s2)
        if budget.delay_s > 0:
            print_fn(f"safety: max_mean_behind_s = {budget.delay_s:.3f} s (setpoint latency averaged over 0.5 s; "
                     f"the z loop's budget, Kp_z {lcfg.gains.kp_xyz[2]:g}, Kd_z {lcfg.gains.kd_xyz[2]:g}: "
                     f"{budget.describe()})")
            safety = replace(safety, max_mean_behind_s=min(budget.delay_s, safety.max_behind_s))
    return safety
