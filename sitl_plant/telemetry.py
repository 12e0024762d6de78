"""Telemetry message builders: vehicle state -> MAVLink messages (NED/FRD, SI -> MAVLink units).

All timestamps are simulation time (time_boot_ms, time_usec), so lockstep runs repeat exactly. Array
fields go in as ``ndarray.tolist()`` (the same Python floats as ``float(x)``, without a call per value).
GLOBAL_POSITION_INT is the local NED position on a flat earth around the configured home.
Rotor outputs: SERVO_OUTPUT_RAW PWM = 1000 + 1000 Omega/Omega_max; ACTUATOR_OUTPUT_STATUS
carries Omega/Omega_max (0..1).
"""
from __future__ import annotations

import math
from typing import Callable

from sitl_plant.ground_truth import ground_truth
from sitl_plant.link import mavlink
from sitl_plant.vehicle import Vehicle

EARTH_RADIUS_M = 6378137.0
# SYS_STATUS sensor bits: gyro, accel, mag, baro, GPS, rate control, attitude, yaw, z/alt, xy,
# motor outputs, battery, prearm check.
_SENSORS = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
            | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | mavlink.MAV_SYS_STATUS_SENSOR_YAW_POSITION
            | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
            | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
            | mavlink.MAV_SYS_STATUS_PREARM_CHECK)

Builder = Callable[["TelemetryContext"], object]


class TelemetryContext:
    """What builders need: the vehicle, home, and the Unix epoch offset for SYSTEM_TIME."""

    def __init__(self, vehicle: Vehicle, home_lat_deg: float, home_lon_deg: float, home_alt_m: float,
                 epoch_unix_us: int) -> None:
        self.v = vehicle
        self.home_lat_deg, self.home_lon_deg, self.home_alt_m = home_lat_deg, home_lon_deg, home_alt_m
        self.epoch_unix_us = epoch_unix_us

    @property
    def time_boot_ms(self) -> int:
        return self.v.t_us // 1000

    def lat_lon_e7(self, north_m: float, east_m: float) -> tuple[int, int]:
        lat = self.home_lat_deg + math.degrees(north_m / EARTH_RADIUS_M)
        lon = self.home_lon_deg + math.degrees(east_m / (EARTH_RADIUS_M * math.cos(math.radians(self.home_lat_deg))))
        return int(round(lat * 1e7)), int(round(lon * 1e7))


def attitude(c: TelemetryContext) -> object:
    """ATTITUDE (30): ZYX Euler angles and FRD body rates."""
    r = c.v.reported()
    return mavlink.MAVLink_attitude_message(c.time_boot_ms, *r.euler_rad.tolist(), *r.omega_frd_rad_s.tolist())


def attitude_quaternion(c: TelemetryContext) -> object:
    """ATTITUDE_QUATERNION (31): body-to-NED quaternion (w, x, y, z) and body rates."""
    r = c.v.reported()
    return mavlink.MAVLink_attitude_quaternion_message(c.time_boot_ms, *r.q_wxyz.tolist(),
                                                       *r.omega_frd_rad_s.tolist(), [0.0, 0.0, 0.0, 0.0])


def local_position_ned(c: TelemetryContext) -> object:
    """LOCAL_POSITION_NED (32): position and velocity, NED from home, z down."""
    r = c.v.reported()
    return mavlink.MAVLink_local_position_ned_message(c.time_boot_ms, *r.pos_ned_m.tolist(), *r.vel_ned_m_s.tolist())


def global_position_int(c: TelemetryContext) -> object:
    """GLOBAL_POSITION_INT (33): flat-earth lat/lon around home, altitudes in mm."""
    r = c.v.reported()
    n, e, d = (float(x) for x in r.pos_ned_m)
    vn, ve, vd = (float(x) for x in r.vel_ned_m_s)
    lat, lon = c.lat_lon_e7(n, e)
    hdg = int(round(math.degrees(float(r.euler_rad[2])) % 360.0 * 100)) % 36000
    return mavlink.MAVLink_global_position_int_message(
        c.time_boot_ms, lat, lon, int(round((c.home_alt_m - d) * 1000)), int(round(-d * 1000)),
        int(round(vn * 100)), int(round(ve * 100)), int(round(vd * 100)), hdg)


def attitude_target(c: TelemetryContext) -> object:
    """ATTITUDE_TARGET (83): the setpoint being tracked."""
    sp = c.v.setpoint
    return mavlink.MAVLink_attitude_target_message(c.time_boot_ms, sp.type_mask, list(sp.q), *sp.body_rates_rad_s,
                                                   float(sp.thrust_norm))


def _rotor_fraction(c: TelemetryContext) -> list[float]:
    omax = c.v.quad.omega_max_rad_s
    return [min(1.0, max(0.0, float(w) / omax)) for w in c.v.rotor_omega_rad_s()]


def servo_output_raw(c: TelemetryContext) -> object:
    """SERVO_OUTPUT_RAW (36): PWM 1000 + 1000 Omega/Omega_max per rotor."""
    pwm = [int(round(1000 + 1000 * f)) for f in _rotor_fraction(c)] + [0] * 12
    return mavlink.MAVLink_servo_output_raw_message(c.v.t_us & 0xFFFFFFFF, 0, *pwm)


# ACTUATOR_OUTPUT_STATUS's 28 unused channels: zero, as MAVLink marks them, written as -0.0 (== 0.0, sign
# bit set). With +0.0 the packet ends in 112 zero bytes, and pymavlink's MAVLink 2 packer strips them one byte
# per Python loop turn: 2,236 bytecodes to pack this message against 290 for ATTITUDE, a quarter of the
# plant's work per lockstep step (scripts/bench_step_work.py). The payload is sent whole instead (128 bytes).
UNUSED_CHANNELS = [-0.0] * 28


def actuator_output_status(c: TelemetryContext) -> object:
    """ACTUATOR_OUTPUT_STATUS (375): Omega/Omega_max per rotor, then the unused channels (zero)."""
    return mavlink.MAVLink_actuator_output_status_message(c.v.t_us, 4, _rotor_fraction(c) + UNUSED_CHANNELS)


def _battery_current_ca(c: TelemetryContext) -> int:
    """The battery current now, in MAVLink's cA."""
    return int(c.v.battery.current_a(c.v.armed, c.v.thrust_cmd_n) * 100)


def sys_status(c: TelemetryContext) -> object:
    """SYS_STATUS (1): sensors present/enabled/healthy (prearm ok), battery. Like ArduPilot, bits of
    absent subsystems (e.g. geofence) read healthy, so GCSs do not report a breach."""
    b = c.v.battery
    return mavlink.MAVLink_sys_status_message(
        _SENSORS, _SENSORS, _SENSORS | mavlink.MAV_SYS_STATUS_GEOFENCE, 200, int(b.voltage_v() * 1000),
        _battery_current_ca(c), b.remaining_pct(), 0, 0, 0, 0, 0, 0)


def extended_sys_state(c: TelemetryContext) -> object:
    """EXTENDED_SYS_STATE (245): landed state."""
    return mavlink.MAVLink_extended_sys_state_message(mavlink.MAV_VTOL_STATE_UNDEFINED, c.v.landed_state())


def battery_status(c: TelemetryContext) -> object:
    """BATTERY_STATUS (147): a 4S LiPo discharged by the commanded thrust."""
    b = c.v.battery
    cell_mv = int(b.voltage_v() / b.model.cells * 1000)
    return mavlink.MAVLink_battery_status_message(
        0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO, 2500,
        [cell_mv] * b.model.cells + [65535] * (10 - b.model.cells),
        _battery_current_ca(c), int(b.consumed_mah), -1, b.remaining_pct())


def system_time(c: TelemetryContext) -> object:
    """SYSTEM_TIME (2): Unix time = epoch + simulation time."""
    return mavlink.MAVLink_system_time_message(c.epoch_unix_us + c.v.t_us, c.time_boot_ms)


BUILDERS: dict[str, Builder] = {
    "ATTITUDE": attitude,
    "ATTITUDE_QUATERNION": attitude_quaternion,
    "LOCAL_POSITION_NED": local_position_ned,
    "GLOBAL_POSITION_INT": global_position_int,
    "ATTITUDE_TARGET": attitude_target,
    "SERVO_OUTPUT_RAW": servo_output_raw,
    "ACTUATOR_OUTPUT_STATUS": actuator_output_status,
    "SYS_STATUS": sys_status,
    "EXTENDED_SYS_STATE": extended_sys_state,
    "BATTERY_STATUS": battery_status,
    "SYSTEM_TIME": system_time,
    "DEBUG_VECT": ground_truth,
}


def home_position(c: TelemetryContext) -> object:
    """HOME_POSITION (242): the configured home, NED origin."""
    lat, lon = c.lat_lon_e7(0.0, 0.0)
    return mavlink.MAVLink_home_position_message(lat, lon, int(round(c.home_alt_m * 1000)), 0.0, 0.0, 0.0,
                                                 [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, c.v.t_us)
