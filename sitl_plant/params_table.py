"""The plant's MAVLink parameter table: PARAM_REQUEST_LIST / _READ / PARAM_SET semantics.

All parameters are MAV_PARAM_TYPE_REAL32. Each has a range and an "applies" class:
``reset`` (model, gains, disturbance: take effect at the next iteration reset), ``live``
(failsafe timeouts, stream rates, thrust semantics: at once) or ``readonly``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from protocol import mavlink_profile as prof
from sitl_plant.config import DISTURBANCES, PlantConfig
from sitl_plant.params import QuadParams

APPLIES = ("reset", "live", "readonly")

# MAVLink name -> QuadParams field (the model; effective at the next reset).
MODEL_PARAMS: dict[str, str] = {
    "MDL_MASS_KG": "mass_kg",
    "MDL_IXX": "ixx_kg_m2",
    "MDL_IYY": "iyy_kg_m2",
    "MDL_IZZ": "izz_kg_m2",
    "MDL_B": "thrust_coeff_n_s2",
    "MDL_D": "drag_coeff_nm_s2",
    "MDL_L": "arm_length_m",
    "MDL_OMEGA_MAX": "omega_max_rad_s",
    "MDL_JR": "rotor_inertia_kg_m2",
    "MDL_MOTOR_TAU": "motor_time_constant_s",
    "MDL_LIN_DRAG": "linear_drag_n_s_m",
}
# Thesis eq. 5.1 standard gains on (phi, theta, psi): Kp = [5 5 500], Kd = 1.5 Kp.
GAIN_PARAMS: dict[str, float] = {
    "ATT_KP_ROLL": 5.0, "ATT_KP_PITCH": 5.0, "ATT_KP_YAW": 500.0,
    "ATT_KD_ROLL": 7.5, "ATT_KD_PITCH": 7.5, "ATT_KD_YAW": 750.0,
}
# Stream-rate parameter -> message name (Hz; setting one changes that message's default rate).
STREAM_PARAMS: dict[str, str] = {
    "SR_ATTITUDE": "ATTITUDE",
    "SR_ATT_QUAT": "ATTITUDE_QUATERNION",
    "SR_LOCAL_POS": "LOCAL_POSITION_NED",
    "SR_GLOBAL_POS": "GLOBAL_POSITION_INT",
    "SR_ATT_TARGET": "ATTITUDE_TARGET",
    "SR_SERVO_OUT": "SERVO_OUTPUT_RAW",
    "SR_ACTUATOR_OUT": "ACTUATOR_OUTPUT_STATUS",
    "SR_SYS_STATUS": "SYS_STATUS",
    "SR_EXT_SYS_STATE": "EXTENDED_SYS_STATE",
    "SR_BATTERY": "BATTERY_STATUS",
    "SR_SYSTEM_TIME": "SYSTEM_TIME",
}


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: name (<= 16 chars), default, inclusive range, when it applies, a description."""

    name: str
    default: float
    min_value: float
    max_value: float
    applies: str
    description: str

    def __post_init__(self) -> None:
        if not 1 <= len(self.name) <= 16:
            raise ValueError(f"parameter name {self.name!r} must have 1..16 characters")
        if self.applies not in APPLIES:
            raise ValueError(f"parameter {self.name}: applies must be one of {APPLIES}")


class ParamError(ValueError):
    """A refused PARAM_SET (unknown name, out of range, read-only, not finite)."""


def build_specs(cfg: PlantConfig, quad: QuadParams, stream_defaults_hz: dict[str, float]) -> list[ParamSpec]:
    """The parameter list of a plant with these options, personality and model."""
    specs: list[ParamSpec] = []
    for name, fld in MODEL_PARAMS.items():
        v = float(getattr(quad, fld))
        lo = 0.0 if fld in ("rotor_inertia_kg_m2", "motor_time_constant_s", "linear_drag_n_s_m") else 1e-12
        specs.append(ParamSpec(name, v, lo, 1e6, "reset", f"model {fld} (QuadParams)"))
    for name, v in GAIN_PARAMS.items():
        specs.append(ParamSpec(name, v, 0.0, 1e6, "reset", "attitude gain, eq. 4.78"))
    specs += [
        ParamSpec("DIST_MODE", float(DISTURBANCES.index(cfg.disturbance)), 0, len(DISTURBANCES) - 1, "reset",
                  "disturbance: 0 none, 1 repetitive (eq. 5.2), 2 random"),
        ParamSpec("DIST_LEVEL", cfg.disturbance_level, 0.0, 100.0, "reset", "disturbance scale (1 = eq. 5.2)"),
        ParamSpec("NOISE_POS_M", cfg.noise_pos_m, 0.0, 100.0, "reset", "reported position noise std (m)"),
        ParamSpec("NOISE_ATT_RAD", cfg.noise_att_rad, 0.0, 1.0, "reset", "reported attitude noise std (rad)"),
        ParamSpec("NOISE_VEL_M_S", cfg.noise_vel_m_s, 0.0, 10.0, "reset", "reported velocity noise std (m/s)"),
        ParamSpec(prof.PARAM_FS_HOLD_S, 0.5, 0.05, 600.0, "live", "setpoint loss: level and hold after (s)"),
        ParamSpec(prof.PARAM_FS_LAND_S, 5.0, 0.1, 3600.0, "live", "setpoint loss: land and disarm after (s)"),
        ParamSpec(prof.PARAM_CTRL_RATE_HZ, cfg.control_rate_hz, 1.0, cfg.physics_rate_hz, "live",
                  "control period: one lockstep setpoint advances 1/PLT_CTRL_HZ s"),
        ParamSpec(prof.PARAM_OFB_STREAM_S, 0.0, 0.0, 60.0, "live",
                  "px4: setpoint stream needed before OFFBOARD (s); 0 = PX4's rule (COM_OF_LOSS_T)"),
        ParamSpec(prof.PARAM_MAX_THRUST_N, quad.max_total_thrust_n, 0.0, 1e6, "readonly", "thrust 1.0 in newtons"),
        ParamSpec("LAND_SPEED", 0.5, 0.05, 5.0, "live", "LAND descent speed (m/s)"),
        ParamSpec("DISARM_DELAY", 10.0, 0.0, 127.0, "live", "auto-disarm on the ground after (s); 0 = never"),
        ParamSpec("BATT_CAPACITY", 2200.0, 1.0, 1e6, "live", "battery capacity (mAh)"),
    ]
    hover = prof.HOVER_THRUST_PARAM[cfg.autopilot]
    specs.append(ParamSpec(hover, quad.hover_thrust_fraction, 0.0, 1.0, "readonly", "normalized hover thrust"))
    if cfg.autopilot == "px4":
        specs.append(ParamSpec(prof.PARAM_OFB_LOSS_S, 1.0, 0.0, 60.0, "live",
                               "offboard signal lost after (s): OFFBOARD needs a setpoint newer than this"))
    if cfg.autopilot == "ardupilot":
        specs += [
            ParamSpec(prof.PARAM_GUID_OPTIONS, 0.0, 0.0, 65535.0, "live",
                      "bit 3 (8): thrust is thrust, not climb rate"),
            ParamSpec(prof.PARAM_GUID_TIMEOUT, 3.0, *prof.GUID_TIMEOUT_RANGE_S, "live",
                      "no setpoint this long: level and hold, quietly (ArduCopter's GUID_TIMEOUT, s)"),
            ParamSpec("PILOT_SPEED_UP", 250.0, 10.0, 1000.0, "live", "climb rate at thrust 1 (cm/s)"),
            ParamSpec("PILOT_SPEED_DN", 150.0, 10.0, 500.0, "live", "descent rate at thrust 0 (cm/s)"),
        ]
    for name, msg in STREAM_PARAMS.items():
        specs.append(ParamSpec(name, stream_defaults_hz.get(msg, 0.0) if msg in stream_defaults_hz else 0.0,
                               0.0, 1000.0, "live", f"default rate of {msg} (Hz)"))
    return specs


def attitude_gains(params: "ParamTable") -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """Eq. 4.78's gains (Kp4..6, Kd4..6) on (roll, pitch, yaw) from the ATT_* parameters."""
    return ((params.get("ATT_KP_ROLL"), params.get("ATT_KP_PITCH"), params.get("ATT_KP_YAW")),
            (params.get("ATT_KD_ROLL"), params.get("ATT_KD_PITCH"), params.get("ATT_KD_YAW")))


class ParamTable:
    """Ordered parameter values with index and name lookup."""

    def __init__(self, specs: list[ParamSpec]) -> None:
        names = [s.name for s in specs]
        if len(set(names)) != len(names):
            raise ValueError("duplicate parameter names")
        self._specs = list(specs)
        self._index = {s.name: i for i, s in enumerate(specs)}
        self._values = [float(s.default) for s in specs]

    def __len__(self) -> int:
        return len(self._specs)

    def __contains__(self, name: str) -> bool:
        return name in self._index

    def names(self) -> list[str]:
        return [s.name for s in self._specs]

    def index_of(self, name: str) -> int:
        if name not in self._index:
            raise ParamError(f"unknown parameter {name!r}")
        return self._index[name]

    def spec(self, name: str) -> ParamSpec:
        return self._specs[self.index_of(name)]

    def get(self, name: str) -> float:
        return self._values[self.index_of(name)]

    def by_index(self, index: int) -> tuple[str, float]:
        if not 0 <= index < len(self._specs):
            raise ParamError(f"parameter index {index} out of range 0..{len(self._specs) - 1}")
        return self._specs[index].name, self._values[index]

    def set(self, name: str, value: float, *, force: bool = False) -> float:
        """Validate and store; returns the stored value. ``force`` also writes read-only values."""
        spec = self.spec(name)
        value = float(value)
        if spec.applies == "readonly" and not force:
            raise ParamError(f"parameter {name} is read-only")
        if not math.isfinite(value):
            raise ParamError(f"parameter {name}: value must be finite")
        if not spec.min_value <= value <= spec.max_value:
            raise ParamError(f"parameter {name}: {value:g} outside [{spec.min_value:g}, {spec.max_value:g}]")
        self._values[self._index[name]] = value
        return value

    def quad_params(self, base: QuadParams) -> QuadParams:
        """The model the next reset builds (MDL_* values over ``base``)."""
        return base.with_overrides(**{fld: self.get(name) for name, fld in MODEL_PARAMS.items()})
