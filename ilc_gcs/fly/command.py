"""``ilc-gcs fly``: options, config merge, and the run from connection to report.

Exit status: 0 all iterations flown; 1 the run was aborted (heartbeat lost, error bound, Ctrl-C);
2 bad input (options, config or mission file; a stored memory that is refused: corrupt, unknown
version, unfit for the mission, or no store answering; nothing is armed then); 3 link or vehicle
refused (no heartbeat within the timeout, arming refused with its reason, a parameter that would
not stick). Iteration memory in Zenoh (store modes, --resume, --warm-start-from): memory_link.py.
"""
from __future__ import annotations

import argparse
import contextlib
import math
import sys
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from protocol.pauses import freeze_start_up_objects

from ..config import (
    ConfigError,
    GcsConfig,
    estimation_settings,
    heading_settings,
    iteration_settings,
    load_config,
    repeat_settings,
)
from ..learning.laws import LAW_NAMES
from ..learning.memory import IterationMemory
from ..learning.quad_learner import CHANNELS, LearnerConfig, LearningGains, OuterGains, QuadLearner
from ..learning.xy_integral import XyIntegralSettings
from ..link import LinkError, LinkOptions, VehicleLink
from ..memory.sync import InputLimits, trajectory_digest
from ..missions import MISSION_NAMES, TrajectoryFileError, UnknownMissionError, get_mission, sample_on_grid
from ..report.observers import IterationObserver, request_observations
from ..vehicles import VEHICLE_CHOICES, ArduPilotProfile, Px4Profile, SettleCriterion, select_profile
from ..vehicles.clocked import VehicleClockStepper
from ..vehicles.periodic import PeriodicSettings
from .memory_link import FlyMemory, MemorySetupError, add_memory_arguments, record_context, refuse_out_of_limits
from .mission import (
    ShiftedTrajectory,
    feasibility_rule,
    fit_to_vehicle,
    fixed_time_scale,
    place_mission,
    resolve_mission,
    time_scale_of,
)
from .output import profile_report, save_memory, table_text, write_failure_report, write_plots, write_report
from .runner import FlyRunner, IterationSink, SafetyOptions
from .tuning import default_response, profile_safety, tune

EXIT_OK, EXIT_ABORTED, EXIT_BAD_INPUT, EXIT_LINK = 0, 1, 2, 3
LAW_ALIASES = {"pd": "pd_on"}


def add_fly_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``fly`` (MAVLink, learner, safety and iteration-memory options) on ``ilc-gcs``."""
    p = subparsers.add_parser("fly", help="fly a mission again and again over MAVLink, learning each time",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--connect", help="mavutil connection string (default: udpin:0.0.0.0:14550)")
    p.add_argument("--mission", help=f"built-in mission ({', '.join(MISSION_NAMES)}) or a .toml/.csv file "
                   "(default: takeoff)")
    p.add_argument("--law", help=f"ILC law: spd (default), pd, or one of {', '.join(LAW_NAMES)}")
    p.add_argument("--iterations", type=int, default=9, help="iterations to fly (default: 9)")
    p.add_argument("--vehicle", choices=VEHICLE_CHOICES, help="vehicle profile (default: auto)")
    p.add_argument("--config", type=Path,
                   help="TOML file: mission, learner gains, link, safety (see ilc_gcs/config.py)")
    p.add_argument("--json", type=Path, help="write the run report (one record per iteration) here")
    p.add_argument("--plots", type=Path, help="write convergence.png and tracking.png in this directory")
    p.add_argument("--tlog", type=Path, help="write a .tlog of the received MAVLink traffic")
    p.add_argument("--signing-key", metavar="FILE",
                   help="MAVLink 2 signing: sign all sent, ignore unsigned or badly signed telemetry (32 raw bytes, "
                        "64 hex characters or a MAVProxy passphrase; chmod 600)")
    p.add_argument("--memory-out", type=Path, help="save the learner's memory (.npz) after each completed iteration")
    p.add_argument("--target-system", type=int, help="MAVLink system id of the vehicle (default: first heartbeat)")
    p.add_argument("--heartbeat-timeout", type=float, help="seconds to wait for the first heartbeat (default: 60)")
    p.add_argument("--origin-up-m", help='shift the mission up by this many metres, or "auto" (default: auto, '
                   "lowest point 2 m above ground)")
    p.add_argument("--max-error-m", type=float, help="abort an iteration beyond this position error (default: 5 m; "
                   "never more than the height above ground)")
    p.add_argument("--max-tilt-deg", type=float, help="abort beyond this roll or pitch (default: 45 deg)")
    p.add_argument("--min-height-m", type=float,
                   help="abort below this height above ground, once above it (default: 0.7 m)")
    p.add_argument("--identify", action="store_true",
                   help="real vehicles: identify the attitude delay and bandwidth in hover at the start (three "
                        "bounded 5 deg roll doublets) and choose the gains from that, instead of the profile's "
                        "measured default (docs/real_autopilots.md)")
    p.add_argument("--no-land", action="store_true",
                   help="at the end / after an abort hand over to a hold mode instead of landing")
    add_memory_arguments(p)
    p.set_defaults(func=cmd_fly)
    return p


def _pick(cli: Any, cfg: GcsConfig, section: str, key: str, default: Any) -> Any:
    return cli if cli is not None else cfg.get(section, key, default)


def _learner_config(args: argparse.Namespace, cfg: GcsConfig, max_specific_thrust_m_s2: float) -> LearnerConfig:
    d = LearnerConfig()
    law = _pick(args.law, cfg, "learner", "law", d.law)
    law = LAW_ALIASES[law] if law in LAW_ALIASES else law
    if law not in LAW_NAMES:
        raise ValueError(f"unknown law {law!r}; choose spd, pd or one of {', '.join(LAW_NAMES)}")
    gains = OuterGains(cfg.get("gains", "kp_xyz", d.gains.kp_xyz), cfg.get("gains", "kd_xyz", d.gains.kd_xyz))
    q = cfg.get("learner", "qfilter_hz", d.qfilter_hz)
    same_names = ("control_rate_hz", "schedule", "schedule_s_max", "schedule_error_threshold_m", "feedback_learning",
                  "lead_samples", "thrust_headroom", "max_tilt_rate_rad_s", "height_first", "noisy_schedule_s_max",
                  "tilt_rate_acceleration", "velocity_noise_schedule_s_max", "velocity_noise_rate_position_gain_1_s",
                  "velocity_noise_kp_xy_scale", "velocity_noise_qfilter_hz", "model_residual_gain",
                  "rectify_start_offset", "qfilter_even_thrust_start",
                  "initial_feedforward", "initial_tilt_advance_s", "initial_drag_1_s",
                  "max_tilt_rate_step_rad_s", "slewed_schedule_s_max",
                  "capped_height_reserve", "capped_height_full_m", "capped_tilt_gain_1_s", "capped_tilt_deadband_rad",
                  "capped_learning_gain", "capped_height_lookahead_s", "capped_schedule_s_max", "capped_keep_best",
                  "tilt_keeps_direction", "capped_noisy_worse_ratio", "capped_noisy_free_learning_gain",
                  "max_learning_gain")
    return replace(
        cfg.overlay("learner", d, same_names), law=law, gains=gains,
        learning=LearningGains(cfg.get("learner", "learning_kp_xyz", d.learning.kp_xyz),
                               cfg.get("learner", "learning_kd_xyz", d.learning.kd_xyz)),
        qfilter_hz=q if q else None, max_specific_thrust_m_s2=max_specific_thrust_m_s2,
        estimation=estimation_settings(cfg), iteration=iteration_settings(cfg), heading=heading_settings(cfg),
        repeat=repeat_settings(cfg),
        xy_integral=XyIntegralSettings(cfg.get("gains", "xy_integral_zero_rad_s", d.xy_integral.zero_rad_s),
                                       cfg.get("gains", "xy_integral_max_tilt_deg", d.xy_integral.max_tilt_deg)))


def _settle(cfg: GcsConfig, d: SettleCriterion = SettleCriterion()) -> SettleCriterion:
    """[settle] over the defaults ``d`` (a vehicle profile's own)."""
    same_names = ("position_tol_m", "speed_tol_m_s", "hold_s", "timeout_s", "k_sigma", "rest_s", "rest_detrend",
                  "max_start_offset_share", "relax_after_share", "relax_factor")
    try:
        return replace(cfg.overlay("settle", d, same_names),
                       tilt_tol_rad=math.radians(cfg.get("settle", "tilt_deg", math.degrees(d.tilt_tol_rad))),
                       axis_tol_m=None)      # the per-axis tolerances come from scaled(), at each settle
    except ValueError as exc:
        raise ConfigError(f"{cfg.path}: [settle] {exc}") from None


def _fly_back(cfg: GcsConfig, allowed: tuple[str, ...], default: str = "", vehicle: str = "") -> str:
    """[settle] fly_back, one of ``allowed`` (a profile's); ConfigError otherwise."""
    value = str(cfg.get("settle", "fly_back", default or allowed[0]))
    if value not in allowed:
        raise ConfigError(f"{cfg.path}: [settle] fly_back must be one of {', '.join(map(repr, allowed))}"
                          f"{' for ' + vehicle if vehicle else ''}, got {value!r}")
    return value


def _periodic(cfg: GcsConfig) -> PeriodicSettings:
    """[settle] periodic_* over the defaults (vehicles/periodic.py); ConfigError for values it refuses."""
    d = PeriodicSettings()
    keys = ("window_s", "min_period_s", "max_period_s", "min_correlation", "feedforward_gain", "in_iteration",
            "trim_frame", "trim_gain")
    try:
        return replace(d, enabled=cfg.get("settle", "periodic", d.enabled),
                       **{k: cfg.get("settle", "periodic_" + k, getattr(d, k)) for k in keys})
    except ValueError as exc:
        raise ConfigError(f"{cfg.path}: [settle] {exc}") from None


def _origin(args: argparse.Namespace, cfg: GcsConfig) -> float | str:
    value = _pick(args.origin_up_m, cfg, "mission", "origin_up_m", "auto")
    if value == "auto" or isinstance(value, float):
        return value
    try:
        out = float(value)
    except ValueError:
        raise ValueError(f'--origin-up-m must be a number or "auto", got {value!r}') from None
    if not math.isfinite(out):
        raise ValueError(f"--origin-up-m must be finite, got {value!r}")
    return out


def fly(args: argparse.Namespace, initial_memory: IterationMemory | None = None,
        on_iteration: IterationSink | None = None) -> int:
    """The whole command; memory sources/sinks can be injected by callers (Zenoh store wiring)."""
    try:
        cfg = load_config(args.config) if args.config is not None else GcsConfig()
        base = resolve_mission(args.mission) if args.mission is not None else (cfg.mission or get_mission("takeoff"))
        if args.iterations < 1:
            raise ValueError(f"--iterations must be >= 1, got {args.iterations}")
        rate = cfg.get("learner", "control_rate_hz", LearnerConfig().control_rate_hz)
        traj = place_mission(base, _origin(args, cfg), 1.0 / rate)
        dl = LinkOptions()
        timeout = _pick(args.heartbeat_timeout, cfg, "link", "heartbeat_timeout_s", dl.heartbeat_timeout_s)
        opts = LinkOptions(connect=_pick(args.connect, cfg, "link", "connect", dl.connect),
                           target_system=_pick(args.target_system, cfg, "link", "target_system", dl.target_system),
                           heartbeat_timeout_s=timeout,
                           loss_timeout_s=cfg.get("link", "loss_timeout_s", dl.loss_timeout_s),
                           command_timeout_s=cfg.get("link", "request_timeout_s", dl.command_timeout_s),
                           command_retries=cfg.get("link", "request_tries", dl.command_retries),
                           tlog_path=str(args.tlog) if args.tlog else None, signing_key_path=args.signing_key)
        d = SafetyOptions()
        safety = SafetyOptions(_pick(args.max_error_m, cfg, "safety", "max_position_error_m", d.max_position_error_m),
                               cfg.get("safety", "abort_hover_s", d.abort_hover_s),
                               False if args.no_land else cfg.get("safety", "land", d.land),
                               _pick(args.max_tilt_deg, cfg, "safety", "max_tilt_deg", d.max_tilt_deg),
                               _pick(args.min_height_m, cfg, "safety", "min_height_m", d.min_height_m),
                               cfg.get("safety", "max_behind_s", d.max_behind_s),
                               cfg.get("safety", "max_reflights", d.max_reflights),
                               cfg.get("safety", "max_stall_s", d.max_stall_s),
                               max_mean_behind_s=cfg.get("safety", "max_mean_behind_s", d.max_mean_behind_s),
                               vehicle_setpoint_timeout_s=cfg.get("safety", "vehicle_setpoint_timeout_s",
                                                                  d.vehicle_setpoint_timeout_s))
        vehicle = _pick(args.vehicle, cfg, "link", "vehicle", "auto")
        settle = _settle(cfg)
        _learner_config(args, cfg, 40.0)          # validate before connecting
        feasibility_rule(cfg), fixed_time_scale(cfg), _periodic(cfg), _fly_back(cfg, Px4Profile.fly_backs)
    except (ConfigError, TrajectoryFileError, UnknownMissionError, ValueError) as exc:
        return _error_exit(args, EXIT_BAD_INPUT, str(exc))
    try:
        memory = FlyMemory.open(args)
    except MemorySetupError as exc:
        return _error_exit(args, EXIT_BAD_INPUT, str(exc))
    plan = FlyPlan(cfg, traj, opts, safety, vehicle, settle)
    with memory if memory is not None else contextlib.nullcontext():
        return _fly_connected(args, plan, memory, initial_memory, on_iteration)


@dataclass(frozen=True)
class FlyPlan:
    """Everything decided before connecting: config, placed mission, link, safety, profile choice."""

    cfg: GcsConfig
    traj: ShiftedTrajectory
    opts: LinkOptions
    safety: SafetyOptions
    vehicle: str
    settle: SettleCriterion          # [settle] validated over the generic defaults; profiles apply it over theirs


def _fly_connected(args: argparse.Namespace, plan: FlyPlan, memory: FlyMemory | None,
                   initial_memory: IterationMemory | None, on_iteration: IterationSink | None) -> int:
    cfg, traj, opts, safety, vehicle = plan.cfg, plan.traj, plan.opts, plan.safety, plan.vehicle

    def vehicle_says(text: str) -> None:
        print(f"[vehicle] {text}", flush=True)

    try:
        link = VehicleLink(opts, on_statustext=vehicle_says)
    except LinkError as exc:
        return _error_exit(args, EXIT_LINK, str(exc), traj.name)
    with link:
        try:
            hb = link.connect()
            system_id = int(hb.get_srcSystem())     # the link is bound to it from here on
            print(f"connected: system {system_id}, autopilot {hb.autopilot}, type {hb.type}", flush=True)
            rate = cfg.get("learner", "control_rate_hz", LearnerConfig().control_rate_hz)
            profile = select_profile(link, vehicle)
            if isinstance(profile, Px4Profile):         # [settle] over the profile's measured defaults
                profile.settle = _settle(cfg, profile.default_settle)
                profile.periodic_settings = _periodic(cfg)
                profile.fly_back = _fly_back(cfg, profile.fly_backs, profile.default_fly_back, profile.name)
            if isinstance(profile, ArduPilotProfile):
                profile.setpoint_timeout_s = safety.vehicle_setpoint_timeout_s
            profile.prepare(link, rate)                 # parameters and streams only: nothing armed yet
            print(f"vehicle profile {profile.name}{' (lockstep)' if profile.lockstep else ''}, hover thrust "
                  f"{profile.thrust.hover_thrust_norm:.4f}, control rate {rate:g} Hz", flush=True)
            given = traj.name
            traj, decision = fit_to_vehicle(traj, cfg, profile.thrust.max_specific_thrust_m_s2, 1.0 / rate)
            said = None if decision is None else decision.message(given)
            if said is not None:
                print(said, flush=True)
            if memory is not None:          # a stretched mission has its own key: never warm-started from the other
                grid = sample_on_grid(traj, 1.0 / rate).t_s
                initial_memory = memory.initial_memory(system_id, traj.name, grid, CHANNELS,
                                                       _learner_config(args, cfg, 40.0).law,
                                                       trajectory_digest(traj, grid)) or initial_memory
            base_lcfg = _learner_config(args, cfg, profile.thrust.max_specific_thrust_m_s2)
            if not profile.lockstep and not cfg.has("learner", "qfilter_even_thrust_start"):
                base_lcfg = replace(base_lcfg, qfilter_even_thrust_start=True)    # starts from a hold (qfilter.py)
            refuse_out_of_limits(initial_memory, InputLimits(profile.thrust.max_specific_thrust_m_s2,
                                                             safety.max_tilt_deg))      # nothing armed yet
            lcfg, tuned = base_lcfg, None
            response = default_response(profile.name)
            if response is not None:
                lcfg, tuned = tune(base_lcfg, cfg, response, lambda s: print(s, flush=True), profile.name)
            safety = profile_safety(safety, cfg, profile.name, lambda s: print(s, flush=True), lcfg)
            user_sink = on_iteration

            def build(lcfg_: LearnerConfig) -> tuple[QuadLearner, IterationSink | None]:
                learner_ = QuadLearner(traj, lcfg_, initial_memory)
                sink_ = user_sink
                if memory is not None:
                    sink_ = memory.sink(record_context(memory.vehicle_id, memory.mission, learner_, lcfg_, profile,
                                                       traj, system_id, hb, args.mission or traj.name), sink_)
                return learner_, _with_memory_file(args.memory_out, sink_)

            learner, sink = build(lcfg)
            desired = sample_on_grid(traj, lcfg.dt_s).pos_m
            observer = IterationObserver(desired, 1000.0 * lcfg.dt_s, lambda s: print(s, flush=True),
                                         flush=link.flush_deferred, stretched=said is not None)
            link.listeners.append(observer.feed)
            for warning in request_observations(link, rate, simulator=profile.name == "plant"):
                link.warn(warning)
            runner = FlyRunner(link, profile, learner, traj.initial_pos_m, desired, rate, learner.initial_yaw_rad,
                               safety, sink, lambda s: print(s, flush=True), label=traj.name,
                               annotate=lambda summary: observer.annotate(summary, runner.iteration_t0_ms(),
                                                                          (learner.repeat_note, learner.capped_note,
                                                                           learner.stiff_note)))

            def retune() -> None:           # --identify: the response measured after arming replaces the default
                nonlocal lcfg, tuned, learner
                assert isinstance(profile, Px4Profile) and runner.stepper is not None
                profile.identify_if_asked(runner.stepper, runner.initial_ned_m, runner.yaw_rad)
                assert profile.response is not None
                lcfg, tuned = tune(base_lcfg, cfg, profile.response, lambda s: print(s, flush=True), profile.name)
                learner, runner.on_iteration = build(lcfg)
                runner.learner = learner

            if args.identify and isinstance(profile, Px4Profile):
                profile.identify = True
                runner.on_started = retune
            freeze_start_up_objects()       # no 25-70 ms collector pause in flight (protocol/pauses.py)
            result = runner.run(args.iterations, prepared=True)
        except LinkError as exc:
            return _error_exit(args, EXIT_LINK, str(exc), traj.name)
        except (MemorySetupError, ConfigError) as exc:        # ConfigError: a key the vehicle found cannot take
            return _error_exit(args, EXIT_BAD_INPUT, str(exc), traj.name)
        except KeyboardInterrupt:
            return _error_exit(args, EXIT_ABORTED, "interrupted before the first iteration", traj.name)
    title = f"{traj.name}, law {lcfg.law}, {profile.name}{' lockstep' if profile.lockstep else ''} over MAVLink"
    print(table_text(result, title))
    print(f"simulated {result.sim_time_s:.2f} s in {result.wall_time_s:.2f} s wall: speed x{result.speed_ratio:.1f}")
    if result.setpoints:
        print(f"late setpoints: {result.late_setpoints} of {result.setpoints} "
              f"({100.0 * result.late_setpoints / result.setpoints:.2f} %; "
              "sent on the newest telemetry, not on its stamp)")
        print(f"iterations flown again (a setpoint more than {safety.max_behind_s * 1e3:.0f} ms behind the vehicle's "
              f"clock): {result.reflights}")
        print(f"  of them for a latency held (setpoints more than {safety.max_mean_behind_s * 1e3:.0f} ms behind on "
              f"average over 0.5 s): {result.latency_reflights}")
        print(f"iterations flown again (the vehicle's telemetry stalled for more than {safety.max_stall_s:g} s): "
              f"{result.stall_reflights}")
        skips = runner.stepper.skips if isinstance(runner.stepper, VehicleClockStepper) else 0
        print(f"fly-back and hold skips to the vehicle's newest state (more than 0.1 s behind it): {skips}")
    status = EXIT_ABORTED if result.abort_reason is not None else EXIT_OK
    try:
        if args.memory_out is not None:
            save_memory(learner.memory, args.memory_out)
        if args.json is not None:
            gains = {**learner.law.gains.as_dict(), "kp_xyz": list(lcfg.gains.kp_xyz),
                     "kd_xyz": list(lcfg.gains.kd_xyz)}
            write_report(result, args.json, traj.name, lcfg.law, gains,
                         {"memory_k": learner.memory.k, "control_rate_hz": rate, "origin_up_m": traj.offset_up_m,
                          "time_scale": time_scale_of(traj),
                          "connect": opts.connect, "hover_thrust": profile.thrust.hover_thrust_norm,
                          "exit_status": status, "reason": result.abort_reason or "completed",
                          "tuning": None if tuned is None else {
                              "delay_s": tuned.response.delay_s, "bandwidth_rad_s": tuned.response.bandwidth_rad_s,
                              "source": tuned.response.source, "phase_margin_deg": tuned.margins.phase_margin_deg,
                              "crossover_hz": tuned.margins.crossover_rad_s / (2 * math.pi),
                              "schedule_s_max": lcfg.schedule_s_max, "qfilter_hz": lcfg.qfilter_hz,
                              "lead_samples": list(lcfg.leads)},
                          **profile_report(profile)})
            print(f"report: {args.json}")
        if args.plots is not None:         # last: the report and the memory first
            for path in write_plots(result, args.plots, traj.name, title):
                print(f"plot: {path}")
    except OSError as exc:                  # the vehicle is down already; say what could not be written
        print(f"ilc-gcs fly: error: cannot write {exc.filename}: {exc.strerror}", file=sys.stderr)
        return EXIT_ABORTED if result.abort_reason is not None else EXIT_BAD_INPUT
    if result.abort_reason is not None:
        print(f"ilc-gcs fly: run aborted: {result.abort_reason}", file=sys.stderr)
        return EXIT_ABORTED
    return EXIT_OK


def _error_exit(args: argparse.Namespace, status: int, reason: str, mission: str | None = None) -> int:
    """Print the error and, with --json, write a report that says why (every exit path leaves one)."""
    print(f"ilc-gcs fly: error: {reason}", file=sys.stderr)
    if getattr(args, "json", None) is not None:
        try:
            write_failure_report(args.json, mission or str(args.mission or "takeoff"), status, reason)
        except OSError as exc:
            print(f"ilc-gcs fly: error: cannot write {exc.filename}: {exc.strerror}", file=sys.stderr)
    return status


def _with_memory_file(path: Path | None, sink: IterationSink | None) -> IterationSink | None:
    if path is None:
        return sink

    def both(k: int, memory: IterationMemory, outcome: Any) -> None:
        save_memory(memory, path)
        if sink is not None:
            sink(k, memory, outcome)
    return both


def cmd_fly(args: argparse.Namespace) -> int:
    """``ilc-gcs fly`` handler: the exit status of :func:`fly`."""
    return fly(args)
