"""Options of one plant process (the CLI's parsed form), as a frozen dataclass."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from protocol.signing import SigningOptions
from sitl_plant.zenoh_link import PlantZenohOptions

AUTOPILOTS = ("generic", "px4", "ardupilot")
CLOCKS = ("realtime", "lockstep")
DISTURBANCES = ("none", "repetitive", "random")
# PX4 SITL: a GCS listens on 14550, an API (MAVSDK, offboard) on 14540; we answer whoever talks back.
DEFAULT_OUTS = ("udpout:127.0.0.1:14550", "udpout:127.0.0.1:14540")


@dataclass(frozen=True)
class PlantConfig:
    """Everything the server needs besides the MAVLink parameter table."""

    outs: tuple[str, ...] = DEFAULT_OUTS
    sysid: int = 1
    autopilot: str = "px4"
    clock: str = "realtime"
    speed: float = 1.0
    control_rate_hz: float = 100.0
    physics_rate_hz: float = 1000.0
    home_lat_deg: float = 47.397742
    home_lon_deg: float = 8.545594
    home_alt_m: float = 488.0
    tlog_path: str | None = None
    disturbance: str = "none"
    disturbance_level: float = 1.0
    noise_pos_m: float = 0.0
    noise_att_rad: float = 0.0
    noise_vel_m_s: float = 0.0
    seed: int = 0
    learn_attitude: bool = False
    learn_duration_s: float = 30.0
    param_overrides: tuple[tuple[str, float], ...] = field(default_factory=tuple)
    epoch_unix_s: float | None = None
    heartbeat_hz: float = 1.0
    max_wall_s: float | None = None
    zenoh: PlantZenohOptions = field(default_factory=PlantZenohOptions)
    signing: SigningOptions = field(default_factory=SigningOptions)
    # a real autopilot's attitude response and estimator on top of ours (command_shaping.py; --calibrated)
    attitude_delay_s: float = 0.0
    attitude_bandwidth_rad_s: float = 0.0
    velocity_bias_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    height_scale: float = 1.0       # reported down = true down x this; the reported velocity is not scaled
    position_wander_m: tuple[float, float, float] = (0.0, 0.0, 0.0)      # sd per axis N, E, D (wander.py)
    position_wander_tau_s: tuple[float, float, float] = (1.0, 1.0, 1.0)  # its time constant per axis

    def __post_init__(self) -> None:
        if not self.outs:
            raise ValueError("at least one --out connection is needed")
        if not 1 <= self.sysid <= 255:
            raise ValueError(f"--sysid must be in 1..255, got {self.sysid}")
        if self.autopilot not in AUTOPILOTS:
            raise ValueError(f"--autopilot must be one of {AUTOPILOTS}, got {self.autopilot!r}")
        if self.clock not in CLOCKS:
            raise ValueError(f"--clock must be one of {CLOCKS}, got {self.clock!r}")
        if not (math.isfinite(self.height_scale) and self.height_scale > 0):
            raise ValueError(f"height_scale must be > 0, got {self.height_scale}")
        if self.disturbance not in DISTURBANCES:
            raise ValueError(f"--disturbance must be one of {DISTURBANCES}, got {self.disturbance!r}")
        for name in ("speed", "control_rate_hz", "physics_rate_hz", "heartbeat_hz", "learn_duration_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number, got {v!r}")
        ratio = self.physics_rate_hz / self.control_rate_hz
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(f"physics rate {self.physics_rate_hz} Hz must be an integer multiple of the "
                             f"control rate {self.control_rate_hz} Hz")
        if not (self.attitude_delay_s >= 0 and self.attitude_bandwidth_rad_s >= 0):
            raise ValueError("--attitude-delay-ms and --attitude-bandwidth-rad-s must be >= 0")
        if min(self.noise_pos_m, self.noise_att_rad, self.noise_vel_m_s, self.disturbance_level) < 0:
            raise ValueError("--noise and --disturbance-level must be >= 0")
