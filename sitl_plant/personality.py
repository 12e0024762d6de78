"""Autopilot personalities: what the plant claims to be (generic, PX4, ArduCopter) on the wire.

A personality fixes the heartbeat's autopilot type, the custom-mode encoding and mode table
(protocol/mavlink_profile.py), how MAV_CMD_DO_SET_MODE / SET_MODE are decoded, the meaning of
SET_ATTITUDE_TARGET's thrust, and which streams are on at boot.
"""
from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from protocol import mavlink_profile as prof


@dataclass(frozen=True)
class Personality:
    """Static description of one autopilot personality."""

    key: str
    autopilot_type: int
    modes: tuple[prof.ModeSpec, ...]
    initial_mode: str
    setpoint_mode: str
    land_mode: str
    hold_mode: str
    thrust_is_climb_rate_by_default: bool
    streams_on_by_default: bool
    flight_sw_version: int
    requires_setpoint_stream_for_setpoint_mode: bool

    def mode_by_name(self, name: str) -> prof.ModeSpec:
        for m in self.modes:
            if m.name == name:
                return m
        raise KeyError(f"{self.key} has no mode {name!r}")

    def mode_by_custom(self, custom_mode: int) -> prof.ModeSpec | None:
        """The mode a heartbeat custom_mode (or SET_MODE custom_mode) designates, or None."""
        if self.key == "px4":
            main, sub = prof.px4_main_sub(custom_mode)
            if main == prof.PX4_MAIN_MODE_OFFBOARD:
                sub = 0
            custom_mode = prof.px4_custom_mode(main, sub)
        for m in self.modes:
            if m.custom_mode == custom_mode:
                return m
        return None

    def decode_do_set_mode(self, p1: float, p2: float, p3: float) -> prof.ModeSpec | None:
        """MAV_CMD_DO_SET_MODE (176): p1 base mode (custom-mode flag needed), p2 main/custom, p3 sub."""
        if not int(p1) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return None
        if self.key == "px4":
            return self.mode_by_custom(prof.px4_custom_mode(int(p2), int(p3)))
        return self.mode_by_custom(int(p2))

    def base_mode(self, armed: bool, mode: prof.ModeSpec) -> int:
        """Heartbeat base_mode: custom mode enabled, stabilize/guided flags, armed flag."""
        flags = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        if mode.behaviour != prof.MODE_CLASS_HOLD:
            flags |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.key == "px4" and mode.behaviour != prof.MODE_CLASS_SETPOINT:
            flags |= mavlink.MAV_MODE_FLAG_AUTO_ENABLED
        if armed:
            flags |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        return flags


def _version(major: int, minor: int, patch: int) -> int:
    """AUTOPILOT_VERSION.flight_sw_version: major.minor.patch, release type 0xFF (official)."""
    return major << 24 | minor << 16 | patch << 8 | 0xFF


PERSONALITIES: dict[str, Personality] = {
    "generic": Personality("generic", mavlink.MAV_AUTOPILOT_GENERIC, prof.GENERIC_MODES, "ALT_HOLD",
                           "GUIDED_NOGPS", "LAND", "ALT_HOLD", False, True, _version(0, 1, 0), False),
    "px4": Personality("px4", mavlink.MAV_AUTOPILOT_PX4, prof.PX4_MODES, "HOLD", "OFFBOARD", "LAND", "HOLD",
                       False, True, _version(1, 14, 0), True),
    "ardupilot": Personality("ardupilot", mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, prof.ARDUCOPTER_MODES, "STABILIZE",
                             "GUIDED_NOGPS", "LAND", "BRAKE", True, False, _version(4, 5, 0), False),
}


@dataclass(frozen=True)
class Calibration:
    """What a real autopilot of this personality adds to our plant (``--calibrated``), measured on the
    SITLs in ../shared/sitl (docs/real_autopilots.md): attitude command delay and first-order bandwidth
    (beyond our inner loop's own ~4 ms; scripts/identify_attitude.py), the EKF's velocity bias at rest
    (N, E, D), the white noise of its reported position (sd, m) and attitude (sd, rad), and the slow
    wander of its reported position against the truth (sitl_plant/wander.py: sd, m, and time constant, s,
    per axis N, E, D; scripts/ardupilot_wander.py)."""

    attitude_delay_s: float = 0.0
    attitude_bandwidth_rad_s: float = 0.0
    velocity_bias_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    position_noise_m: float = 0.0
    attitude_noise_rad: float = 0.0
    height_scale: float = 1.0     # reported down / true down (the velocity unscaled)
    position_wander_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    position_wander_tau_s: tuple[float, float, float] = (1.0, 1.0, 1.0)


CALIBRATIONS: dict[str, Calibration] = {
    "generic": Calibration(),
    # identified: ArduCopter 48 ms / 6.5 rad/s, our plant (ardupilot personality) 10 ms / fast: +38 ms. Its
    # LOCAL_POSITION_NED and ATTITUDE are smooth (EKF outputs): the white part (sd of second differences / sqrt 6)
    # in hover is 0.03-0.045 mm and 0.0015 deg (session 4; the 0.5 mm used before was its slow wander at rest)
    # Its EKF height ran 80-126 mm ahead of the truth (SIM2) over the 10 m take-off, its vertical velocity
    # not: dp/dt - v was +25..+55 mm/s at the climb's top speed, about 1 % of it (session 4)
    # Session 8, speedup 1, two runs (load 3-7 and 9-12): LOCAL_POSITION_NED - SIM2 over take-offs 2-10, less
    # its mean over them (what the learner cannot learn), fits a second-order Gauss-Markov process of sigma
    # 4.9 / 6.7 / 7.8 mm, tau 2.1 / 6.5 / 0.70 s and 5.0 / 6.4 / 12.0 mm, 1.7 / 4.9 / 0.60 s (N / E / D): their
    # mean here (at rest it is 0.5-0.8 mm: it comes with flight)
    "ardupilot": Calibration(0.038, 6.5, (-0.014, 0.013, 0.009), 0.00004, 0.000026, 1.01,
                             (0.0049, 0.0066, 0.0099), (1.9, 5.7, 0.65)),
    # identified: PX4 SIH 115 ms / 5.8 rad/s; its estimate noise sd 2-5 cm at rest
    "px4": Calibration(0.105, 5.8, (0.0, 0.0, 0.0), 0.03),
}


def personality(key: str) -> Personality:
    """Look up a personality by its --autopilot name."""
    if key not in PERSONALITIES:
        raise ValueError(f"unknown autopilot personality {key!r}; known: {', '.join(PERSONALITIES)}")
    return PERSONALITIES[key]
