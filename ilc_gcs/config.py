"""``ilc-gcs fly --config FILE.toml``: mission, learner gains and link options from a TOML file.

Every section and key is optional; command-line options override the file. Unknown sections or
keys, wrong types and bad values are errors that name the file, section and key::

    [mission]
    name = "takeoff"          # a built-in mission, or
    # file = "my_path.toml"   # a trajectory file (.toml or .csv), relative to this file, or
    # [[mission.segment]]     # segments inline (the mission-file format of ilc_gcs.missions)
    origin_up_m = 2.0         # shift the mission up (m); "auto": lowest point 2 m above ground
    time_scale = "auto"       # fly the same path this many times slower (>= 1), or "auto": 1 if its peak
                              # |a + (g + margin) e_z| fits the vehicle's g / hover thrust, else the smallest
                              # of 1.25, 1.5, ... up to max_time_scale that does (missions/time_scaled.py)
    feasibility_margin_m_s2 = 4.0  # vertical allowance for disturbance rejection and attitude authority (m/s^2)
    feasibility_spare_share = 0.2  # and its peak horizontal acceleration must fit the tilt left, shrunk where
                              # the spare thrust (g / hover - g - margin) is below this share of g / hover
    max_time_scale = 3.0      # the slowest "auto" flies a mission

    [learner]
    law = "spd"               # spd, pd (= pd_on), or any ilc_gcs.learning.laws.LAW_NAMES
    schedule = "bounded"      # SPD schedule: const, k, k!, bounded
    schedule_s_max = 3.0
    schedule_error_threshold_m = 0.002
    control_rate_hz = 100.0
    qfilter_hz = 10.0         # 0 disables the Q-filter
    lead_samples = [1, 2, 2, 2, 2]   # per channel (u1, ux, uy, dux, duy), or one integer
    learning_gain = "auto"    # iteration-domain gain: "auto" (from the data) or a number in (0, 1]
    min_learning_gain = 0.1   # floor of the data-driven gain (per iteration; 0: the update may switch off)
    max_learning_gain = 1.0   # cap of the iteration-domain gain, every channel (1: none; the px4 profile's 0.5)
    forgetting = 0.0          # per iteration, fraction pulled back to the hover table (1 - lambda)
    thrust_headroom = 0.0     # fraction of the maximum thrust kept free for the attitude loop
    max_tilt_rate_rad_s = 3.0 # largest roll/pitch rate commanded, bound of the stored du_x, du_y
    max_tilt_rate_step_rad_s = 0.5  # largest change of du_x, du_y from one sample to the next (rad/s)
    slewed_schedule_s_max = 1.0     # cap of s(k) after an iteration in which that bound acted
    height_first = true       # tilt bounded by the thrust the z channel leaves (sin tilt <= sqrt(1 - (u1/T)^2))
    # once the thrust command has reached its limit (a vehicle short of thrust; never on a clean mission):
    capped_height_reserve = 0.93   # height first reserves at most this share of the limit while z is on track
    capped_height_full_m = 0.3     # ... all of it once z is this far too low (m),
    capped_height_lookahead_s = 0.3  # predicted this far ahead at the vertical velocity error (s)
    capped_tilt_gain_1_s = 5.0     # rate term pulling the angle to its command beyond the deadband (1/s)
    capped_tilt_deadband_rad = 0.05
    capped_learning_gain = 0.3     # cap of the iteration gain; samples at the limit are not learned
    capped_schedule_s_max = 1.0    # cap of s(k)
    capped_keep_best = true        # once an iteration is worse than the best: fly the best table, stop learning
    tilt_keeps_direction = true  # once thrust-capped or the disturbance does not repeat, the tilt bound
                              # shortens (u_x, u_y) along its direction, not per axis
    capped_noisy_worse_ratio = 1.5  # with measurement noise seen, "worse" is above this many times the best
    capped_noisy_free_learning_gain = 0.5  # noise seen, an iteration never at the thrust limit: its gain cap, no freeze
    noisy_schedule_s_max = 2.0  # cap of the SPD factor s(k) while measurement noise is seen
    velocity_noise_schedule_s_max = 0.5  # its cap while velocity noise is seen
    velocity_noise_rate_position_gain_1_s = 3.0  # while velocity noise is seen, du_x, du_y's error is
                              # dX_d - dX + this x (X_d - X) (1/s; 0: off)
    velocity_noise_kp_xy_scale = 3.0  # once velocity noise is seen, Kp_x, Kp_y times this (1: off; px4 and
                              # ardupilot profiles: 1, their gains hold a phase margin)
    velocity_noise_qfilter_hz = 4.0  # once velocity noise is seen, the Q-filter's cutoff at most this (Hz; 0: off)
    tilt_rate_acceleration = "auto"  # du_x, du_y's acceleration: measured (differenced velocity), model
                              # (thrust along the measured attitude), auto (model once velocity is noisy)
    model_residual_gain = 0.2  # with the model's acceleration: the share of the last iteration's residual
                              # (measured less model, zero-phase 2 Hz) added to it (per iteration; 0: off)
    rectify_start_offset = true  # the feedback on the start offset's free response (z, x, y) is not stored
                              # (learning/start_offset.py): an initial condition is not a repeating error
    # qfilter_even_thrust_start = true  # the Q-filter mirrors the thrust table's start evenly (qfilter.py):
                              # a correction piled up at t = 0 is smoothed, not kept. Default: true for a
                              # vehicle in real time (iterations start from a hold, off by the settle
                              # tolerance), false in lockstep (from the plant's exact reset)
    heading_gain = 0.0        # yaw feed-forward learned from the ground station (0 = off; take-off, landing: 6)
    heading_lead_samples = 100  # 1 s at 100 Hz: the OS4's yaw loop is slow (Kd/Kp = 1.5 s)
    heading_max_offset_rad = 0.5
    feedback_learning = 1.0   # fraction of the online feedback stored for the next iteration (1: eqs. 4.79-4.85)
    learning_kp_xyz = [0.0, 0.0, 0.0]  # learning gains apart from [gains] (offline PD on e_k(t+L); 1/s^2, 1/s)
    learning_kd_xyz = [0.0, 0.0, 0.0]
    repeat_tolerance = 0.25   # non-repeating share nu of the unexplained acceleration still called repeating
    repeat_cutoff_hz = 2.0    # zero-phase low-pass on that acceleration before comparing iterations
    nonrepeating_schedule_s_max = 1.0   # above the tolerance: cap of the SPD factor s(k)
    nonrepeating_learning_gain = 0.5    # and of the iteration-domain gain (estimation/repeat.py)
    nonrepeating_qfilter_hz = 3.0       # and the Q-filter's cutoff (Hz; 0: keep qfilter_hz)

    initial_feedforward = "hover"  # iteration 1: "hover" (the thesis), "reference" (the reference's flat inputs,
                              # learning/initial_feedforward.py) or "horizontal" (those without the vertical
                              # acceleration; the px4 profile's default)
    initial_tilt_advance_s = 0.0   # its tilt channels from the reference this much later (s); real vehicles
                              # with a non-hover table: the attitude response's delay + 1 / bandwidth
    initial_drag_1_s = 0.0    # linear drag (1/s per unit mass) that table works against (px4: 1, SIH's)
    phase_margin_deg = 40.0   # real vehicles (px4, ardupilot): xy gains, SPD cap, Q-filter and leads
    kp_over_kd_xy = 0.5       # are chosen from the attitude response for this margin (vehicles/gains.py),
                              # unless set here ([gains] kp_xyz/kd_xyz, [learner] keys above)
    [estimation]              # the online state estimator (ilc_gcs/estimation)
    kind = "kalman"           # kalman, or none (raw telemetry)
    position_noise_m = "auto" # measurement noise std (m), or "auto": estimated from the data
    velocity_noise_m_s = "auto"
    noise_floor_m = 0.0005    # below this position noise (and the next) measurements pass through
    velocity_noise_floor_m_s = 0.002
    accel_noise_m_s2 = 0.5    # unmodelled white acceleration (m/s^2)
    bias_walk_m_s2 = 0.1      # acceleration-bias change per control period (m/s^2)
    velocity_from_position = ""  # axes ("x", "y", "z") whose velocity's slow part comes from the position
    velocity_crossover_hz = 5.0  # ... below this, or [x, y, z] (a complementary filter; ardupilot: "xyz", [2, 2, 5])

    [gains]                   # outer-loop gains on (x, y, z), sampled-link defaults (docs/gcs_gains.md)
    kp_xyz = [2.0, 2.0, 12.0]
    kd_xyz = [2.0, 2.0, 3.0]
    xy_integral_zero_rad_s = 0.0  # integral on the online x-y feedback: Ki = this x Kp_xy (rad/s; 0: off), the
                              # start offset's free response not integrated, reset each iteration
                              # (learning/xy_integral.py); at most crossover / 5 keeps the margin within 11 deg
    xy_integral_max_tilt_deg = 4.0  # clamp of the integral's share of u_x, u_y (as a tilt); frozen at the tilt bound

    [link]
    connect = "udpin:0.0.0.0:14550"
    vehicle = "auto"          # auto, plant, px4, ardupilot
    target_system = 1
    heartbeat_timeout_s = 60.0  # wait this long for the first heartbeat (said every 10 s)
    loss_timeout_s = 5.0      # no heartbeat for this long: the link is lost (MAVLink: about 5 missed)
    request_timeout_s = 1.0   # each try of a command, parameter read/set or message request
    request_tries = 5         # tries per request (MAVSDK tries 3); raise it on a very lossy link (docs/links.md)

    [safety]                  # abort rules (ilc_gcs/fly/safety.py)
    max_position_error_m = 5.0    # never more than the height above ground
    max_tilt_deg = 45.0
    min_height_m = 0.7        # floor above ground (the down position at arming), once above it
    land = true               # land at the end / after an abort (false: hand over to a hold mode)
    abort_hover_s = 1.0
    max_behind_s = 0.2        # an iteration with a setpoint this far behind the vehicle's clock is flown again (s)
    max_mean_behind_s = 0.2   # ... or whose setpoints were this far behind on average over 0.5 s (s; ardupilot: its
                              # z loop's latency budget, printed; a latency held that long eats the z loop's margin)
    max_stall_s = 0.5         # ... or with a step that waited this long (wall s) for the vehicle's state (a stall)
    max_reflights = 3         # ... at most this many times in a row, then the run aborts
    vehicle_setpoint_timeout_s = 0.2   # the vehicle levels and holds height itself after this long without a
                              # setpoint (s, vehicle time; ArduCopter GUID_TIMEOUT 0.1-5; 0: the vehicle's own)

    [settle]                  # vehicles without a reset: when they are back at the initial state
    position_tol_m = 0.003    # floors: raised to k_sigma x the noise measured at rest (vehicles/settle.py)
    speed_tol_m_s = 0.01      # speed from position (reported velocity is biased on real EKFs)
    k_sigma = 3.0
    rest_s = 3.0              # vehicle seconds at rest to measure the noise; 0: fixed tolerances (px4: 20)
    rest_detrend = true       # the rest noise's sd about a fitted line (a drift not counted); px4: false
    max_start_offset_share = 0.25   # no position tolerance above this share of the position-error bound at the
                              # initial state (at most the height above ground): a start that far off aborts
    relax_after_share = 0.5   # a settle not passed after this share of timeout_s passes from then on within
    relax_factor = 2.0        # ... this many times the criterion, after half the time left within its square
                              # (the position at most the cap above; 1: never)
    fly_back = "cascade"      # how PX4 flies back and settles: "cascade" (ours, attitude + thrust setpoints) or
                              # "position_targets" (its own position controller); ArduCopter: "cascade" only
    tilt_deg = 2.0
    hold_s = 0.5
    timeout_s = 30.0
    periodic = true           # a periodic residual in the hold (a disturbance on the vehicle's clock): detect it,
                              # cancel it in the hold, start each iteration at the first one's phase of it
    periodic_window_s = 4.0   # vehicle seconds of hold per detection (at least 2 x periodic_max_period_s)
    periodic_min_period_s = 0.2
    periodic_max_period_s = 2.0
    periodic_min_correlation = 0.8    # the position error's autocorrelation at the period (and an amplitude
                              # above the settle tolerance on some axis)
    periodic_feedforward_gain = 0.5   # per period, share of the residual's fundamental cancelled (0: detect only)
    periodic_in_iteration = true      # that cancellation also while an iteration flies (the learner's Q-filter
                              # cannot learn a push at its own cutoff: the px4 tuning's is 1 Hz, eq. 5.2's 1 Hz)
    periodic_trim_frame = "body"      # the hold's x-y trim in the iteration: "body" (turns with the vehicle from the
                              # settled heading: a tilt offset of its own) or "ned" (fixed: a wind)
    periodic_trim_gain = 0.1          # share of a later settle's trim taken in (1: each settle's own; the first
                              # is taken whole): the settle's own scatter is an error no table can learn
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable, TypeVar

from .estimation import EstimatorSettings, IterationSettings, RepeatSettings
from .learning.heading import HeadingSettings
from .missions import Trajectory, TrajectoryFileError, load_trajectory, mission_from_toml_dict

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

D = TypeVar("D", bound="DataclassInstance")


def estimation_settings(cfg: "GcsConfig") -> EstimatorSettings:
    """[estimation] over the defaults of EstimatorSettings."""
    return cfg.overlay("estimation", EstimatorSettings(), SCHEMA["estimation"])


def heading_settings(cfg: "GcsConfig") -> HeadingSettings:
    """The heading_* keys of [learner] over the defaults of HeadingSettings."""
    d = HeadingSettings()
    return HeadingSettings(cfg.get("learner", "heading_gain", d.gain),
                           cfg.get("learner", "heading_lead_samples", d.lead_samples),
                           cfg.get("learner", "heading_max_offset_rad", d.max_offset_rad))


def repeat_settings(cfg: "GcsConfig") -> RepeatSettings:
    """The repeat_* / nonrepeating_* keys of [learner] over the defaults of RepeatSettings."""
    d = RepeatSettings()
    return RepeatSettings(cfg.get("learner", "repeat_tolerance", d.tolerance),
                          cfg.get("learner", "repeat_cutoff_hz", d.cutoff_hz),
                          cfg.get("learner", "nonrepeating_schedule_s_max", d.schedule_s_max),
                          cfg.get("learner", "nonrepeating_learning_gain", d.learning_gain),
                          cfg.get("learner", "nonrepeating_qfilter_hz", d.qfilter_hz or 0.0) or None)


def iteration_settings(cfg: "GcsConfig") -> IterationSettings:
    """The iteration-domain keys of [learner] over the defaults of IterationSettings."""
    return cfg.overlay("learner", IterationSettings(), ("learning_gain", "min_learning_gain", "forgetting"))


class ConfigError(ValueError):
    """A malformed configuration file; the message names file, section and key."""


NUM, INT, STR, BOOL, VEC3 = "number", "integer", "string", "boolean", "list of 3 numbers"
NUM_AUTO = "number >= 0 or \"auto\""
NUM_OR_VEC3 = "number or list of 3 numbers"
LEADS = "integer or list of 5 integers"
SCHEMA: dict[str, dict[str, str]] = {
    "mission": {"name": STR, "file": STR, "origin_up_m": "number or \"auto\"", "segment": "segments", "yaw_rad": NUM,
                "time_scale": NUM_AUTO, "feasibility_margin_m_s2": NUM, "max_time_scale": NUM,
                "feasibility_spare_share": NUM},
    "learner": {"law": STR, "schedule": STR, "schedule_s_max": NUM, "schedule_error_threshold_m": NUM,
                "control_rate_hz": NUM, "qfilter_hz": NUM, "lead_samples": LEADS,
                "learning_gain": NUM_AUTO, "min_learning_gain": NUM, "max_learning_gain": NUM, "forgetting": NUM,
                "thrust_headroom": NUM, "max_tilt_rate_rad_s": NUM, "height_first": BOOL,
                "capped_height_reserve": NUM, "capped_height_full_m": NUM, "capped_tilt_gain_1_s": NUM,
                "capped_tilt_deadband_rad": NUM, "capped_learning_gain": NUM, "capped_height_lookahead_s": NUM,
                "capped_schedule_s_max": NUM, "capped_keep_best": BOOL,
                "tilt_keeps_direction": BOOL,
                "capped_noisy_worse_ratio": NUM, "capped_noisy_free_learning_gain": NUM,
                "max_tilt_rate_step_rad_s": NUM, "slewed_schedule_s_max": NUM,
                "noisy_schedule_s_max": NUM, "velocity_noise_schedule_s_max": NUM,
                "velocity_noise_rate_position_gain_1_s": NUM,
                "velocity_noise_kp_xy_scale": NUM, "velocity_noise_qfilter_hz": NUM,
                "tilt_rate_acceleration": STR, "model_residual_gain": NUM,
                "rectify_start_offset": BOOL, "qfilter_even_thrust_start": BOOL,
                "heading_gain": NUM, "heading_lead_samples": INT,
                "heading_max_offset_rad": NUM, "phase_margin_deg": NUM, "kp_over_kd_xy": NUM,
                "feedback_learning": NUM, "learning_kp_xyz": VEC3, "learning_kd_xyz": VEC3,
                "repeat_tolerance": NUM, "repeat_cutoff_hz": NUM, "nonrepeating_schedule_s_max": NUM,
                "nonrepeating_learning_gain": NUM, "nonrepeating_qfilter_hz": NUM, "initial_feedforward": STR,
                "initial_tilt_advance_s": NUM, "initial_drag_1_s": NUM},
    "estimation": {"kind": STR, "position_noise_m": NUM_AUTO, "velocity_noise_m_s": NUM_AUTO, "noise_floor_m": NUM,
                   "velocity_noise_floor_m_s": NUM, "accel_noise_m_s2": NUM, "bias_walk_m_s2": NUM,
                   "velocity_from_position": STR, "velocity_crossover_hz": NUM_OR_VEC3},
    "gains": {"kp_xyz": VEC3, "kd_xyz": VEC3, "xy_integral_zero_rad_s": NUM, "xy_integral_max_tilt_deg": NUM},
    "link": {"connect": STR, "vehicle": STR, "target_system": INT, "heartbeat_timeout_s": NUM, "loss_timeout_s": NUM,
             "request_timeout_s": NUM, "request_tries": INT},
    "safety": {"max_position_error_m": NUM, "land": BOOL, "abort_hover_s": NUM, "max_tilt_deg": NUM,
               "min_height_m": NUM, "max_behind_s": NUM, "max_mean_behind_s": NUM,
               "max_stall_s": NUM, "max_reflights": INT,
               "vehicle_setpoint_timeout_s": NUM},
    "settle": {"position_tol_m": NUM, "speed_tol_m_s": NUM, "tilt_deg": NUM, "hold_s": NUM, "timeout_s": NUM,
               "k_sigma": NUM, "rest_s": NUM, "max_start_offset_share": NUM, "relax_after_share": NUM,
               "relax_factor": NUM, "fly_back": STR,
               "rest_detrend": BOOL, "periodic": BOOL, "periodic_window_s": NUM, "periodic_min_period_s": NUM,
               "periodic_max_period_s": NUM, "periodic_min_correlation": NUM, "periodic_feedforward_gain": NUM,
               "periodic_in_iteration": BOOL, "periodic_trim_frame": STR,
               "periodic_trim_gain": NUM},
}


@dataclass(frozen=True)
class GcsConfig:
    """The parsed file: per section, the keys that were given (validated), plus the mission."""

    path: Path | None = None
    mission: Trajectory | None = None
    sections: dict[str, dict[str, Any]] = field(default_factory=dict)

    def get(self, section: str, key: str, default: Any) -> Any:
        """The file's value, or ``default`` when the file does not set it. Asking for a key the
        schema does not know is a programming error, not a silent default."""
        if section not in SCHEMA or key not in SCHEMA[section]:
            raise KeyError(f"config key [{section}] {key} is not in ilc_gcs.config.SCHEMA")
        values = self.sections[section] if section in self.sections else {}
        return values[key] if key in values else default

    def overlay(self, section: str, defaults: D, keys: Iterable[str]) -> D:
        """``defaults`` (a frozen dataclass) with the file's values of [section] ``keys`` (named as its fields)."""
        return replace(defaults, **{k: self.get(section, k, getattr(defaults, k)) for k in keys})

    def has(self, section: str, key: str) -> bool:
        """Whether the file sets [section] key."""
        self.get(section, key, None)            # the schema check
        return section in self.sections and key in self.sections[section]


def _check(path: Path, section: str, key: str, kind: str, value: Any) -> Any:
    where = f"{path}: [{section}] {key}"
    is_num = isinstance(value, (int, float)) and not isinstance(value, bool)
    if kind == NUM_AUTO:
        if value == "auto":
            return None
        if not is_num or not math.isfinite(value) or value < 0:
            raise ConfigError(f"{where} must be a number >= 0 or \"auto\", got {value!r}")
        return float(value)
    if kind == NUM:
        if not is_num or not math.isfinite(value):
            raise ConfigError(f"{where} must be a finite number, got {value!r}")
        return float(value)
    if kind == INT:
        if not isinstance(value, int) or isinstance(value, bool):
            raise ConfigError(f"{where} must be an integer, got {value!r}")
        return value
    if kind == LEADS:
        items = value if isinstance(value, list) else [value]
        ok = len(items) in (1, 5) and all(isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in items)
        if not ok:
            raise ConfigError(f"{where} must be an integer >= 0 or a list of 5 (u1, ux, uy, dux, duy), got {value!r}")
        return tuple(items) if isinstance(value, list) else value
    if kind == STR:
        if not isinstance(value, str) or not value:
            raise ConfigError(f"{where} must be a non-empty string, got {value!r}")
        return value
    if kind == BOOL:
        if not isinstance(value, bool):
            raise ConfigError(f"{where} must be true or false, got {value!r}")
        return value
    if kind == NUM_OR_VEC3:
        if is_num and math.isfinite(value):
            return float(value)
        kind = VEC3
    if kind == VEC3:
        ok = isinstance(value, list) and len(value) == 3 and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v >= 0 for v in value)
        if not ok:
            raise ConfigError(f"{where} must be a list of 3 finite numbers >= 0 [x, y, z], got {value!r}")
        return tuple(float(v) for v in value)
    if key == "origin_up_m":
        if value == "auto":
            return value
        if not is_num or not math.isfinite(value):
            raise ConfigError(f"{where} must be a number or \"auto\", got {value!r}")
        return float(value)
    return value


def _mission(path: Path, table: dict[str, Any], text: str) -> Trajectory | None:
    given = [k for k in ("name", "file", "segment") if k in table]
    if len(given) > 1:
        raise ConfigError(f"{path}: [mission] give one of name, file or [[mission.segment]], not {' and '.join(given)}")
    try:
        if "name" in table:
            return mission_from_toml_dict({"mission": table["name"]}, path)
        if "file" in table:
            file = Path(table["file"])
            return load_trajectory(file if file.is_absolute() else path.parent / file)
        if "segment" in table:
            data: dict[str, Any] = {k: table[k] for k in ("segment", "yaw_rad") if k in table}
            return mission_from_toml_dict(data, path, text)
    except TrajectoryFileError as exc:
        raise ConfigError(f"[mission] {exc}") from None
    return None


def load_config(path: str | Path) -> GcsConfig:
    """Parse and validate a GCS config file; ConfigError for anything malformed."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read config file: {exc.strerror}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: invalid TOML: {exc}") from None
    unknown = sorted(set(data) - set(SCHEMA))
    if unknown:
        raise ConfigError(f"{p}: unknown section(s) {unknown}; allowed: {sorted(SCHEMA)}")
    sections: dict[str, dict[str, Any]] = {}
    for section, table in data.items():
        if not isinstance(table, dict):
            raise ConfigError(f"{p}: {section} must be a [{section}] table, got {table!r}")
        bad = sorted(set(table) - set(SCHEMA[section]))
        if bad:
            raise ConfigError(f"{p}: [{section}] unknown key(s) {bad}; allowed: {sorted(SCHEMA[section])}")
        sections[section] = {k: _check(p, section, k, SCHEMA[section][k], v) for k, v in table.items()
                             if k not in ("segment", "name", "file", "yaw_rad") or section != "mission"}
    mission = _mission(p, data["mission"], text) if "mission" in data else None
    return GcsConfig(p, mission, sections)
