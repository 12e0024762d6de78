"""How mavilc uses MAVLink: the contract the plant (sitl_plant) and the ground station (ilc_gcs) share.

Everything here is a plain constant or a pure function, so both sides import the same numbers:

* the iteration-reset command (simulation only) and its parameter layout;
* SET_ATTITUDE_TARGET type_mask bits (common.xml);
* the PX4 and ArduCopter custom-mode encodings and the mode numbers mavilc uses;
* parameter names a ground station may read (hover thrust, thrust semantics, failsafe timeouts);
* default stream rates (PX4's onboard link, VEHICLES.md).
"""
from __future__ import annotations

from dataclasses import dataclass

# --- Component identity ------------------------------------------------------------------------
AUTOPILOT_COMPONENT_ID = 1          # MAV_COMP_ID_AUTOPILOT1
DEFAULT_SYSID = 1

# --- SET_ATTITUDE_TARGET type_mask (common.xml ATTITUDE_TARGET_TYPEMASK) ------------------------
TYPEMASK_BODY_ROLL_RATE_IGNORE = 1
TYPEMASK_BODY_PITCH_RATE_IGNORE = 2
TYPEMASK_BODY_YAW_RATE_IGNORE = 4
TYPEMASK_BODY_RATES_IGNORE = 7
TYPEMASK_THRUST_BODY_SET = 32
TYPEMASK_THROTTLE_IGNORE = 64
TYPEMASK_ATTITUDE_IGNORE = 128

QUATERNION_UNIT_TOLERANCE = 1e-3    # |1 - |q|| above this is rejected (ArduPilot's rule)

# --- Iteration reset (simulation only; real vehicles fly back instead) --------------------------
# COMMAND_LONG with command = MAV_CMD_USER_1 (31010), a command id reserved by common.xml for
# user-defined use. Parameters:
#   param1 = initial north (m), param2 = initial east (m), param3 = initial down (m, NED, <= 0),
#   param4 = initial yaw (rad), param5 = 1: armed and hovering at rest at that pose,
#                               0: disarmed, rotors stopped, on the ground (param3 must be 0).
#   param6 = 1: forget the plant's own attitude memory (--learn-attitude) instead of moving it on
#            to the next iteration; 0 otherwise. param7: unused (0).
# Answered with COMMAND_ACK (MAV_RESULT_ACCEPTED, result_param2 = time_boot_ms at which mission
# time restarted). time_boot_ms itself keeps counting (it is monotonic simulation time since the
# process started); mission time t = 0 at that instant, announced also by a STATUSTEXT that starts
# with RESET_STATUSTEXT_PREFIX. The plant's own attitude memory (--learn-attitude) moves on to
# the next iteration, and model parameters changed by PARAM_SET take effect here.
CMD_ITERATION_RESET = 31010          # MAV_CMD_USER_1
RESET_PARAM_NORTH_M = 1
RESET_PARAM_EAST_M = 2
RESET_PARAM_DOWN_M = 3
RESET_PARAM_YAW_RAD = 4
RESET_PARAM_HOVER = 5
RESET_PARAM_FORGET = 6
RESET_STATUSTEXT_PREFIX = "Iteration reset"

# COMMAND_LONG with command = MAV_CMD_USER_2 (31011), simulation only: the ground station aborted
# the iteration in progress; the plant drops what its own attitude learning (--learn-attitude)
# recorded in it, so that the next reset does not commit a run the ground station threw away.
# No parameters. Answered with COMMAND_ACK (ACCEPTED, also when the plant is not learning).
CMD_DISCARD_ITERATION = 31011        # MAV_CMD_USER_2

# --- Custom modes --------------------------------------------------------------------------------
# Behaviour classes a mode maps to inside the plant.
MODE_CLASS_SETPOINT = "setpoint"    # tracks SET_ATTITUDE_TARGET (PX4 OFFBOARD, ArduCopter GUIDED_NOGPS)
MODE_CLASS_HOLD = "hold"            # level and hold altitude
MODE_CLASS_LAND = "land"            # level, descend, disarm on the ground

# PX4: custom_mode = main << 16 | sub << 24 (px4_custom_mode.h).
PX4_MAIN_MODE_AUTO = 4
PX4_MAIN_MODE_OFFBOARD = 6
PX4_SUB_MODE_AUTO_LOITER = 3        # "HOLD" in QGroundControl, "LOITER" in MAVProxy
PX4_SUB_MODE_AUTO_LAND = 6
PX4_DO_SET_MODE_BASE = 129          # MAVSDK: MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | SAFETY_ARMED


def px4_custom_mode(main_mode: int, sub_mode: int = 0) -> int:
    """PX4 heartbeat custom_mode from main and sub mode."""
    return (int(main_mode) & 0xFF) << 16 | (int(sub_mode) & 0xFF) << 24


def px4_main_sub(custom_mode: int) -> tuple[int, int]:
    """Inverse of px4_custom_mode: (main, sub)."""
    return (int(custom_mode) >> 16) & 0xFF, (int(custom_mode) >> 24) & 0xFF


PX4_CUSTOM_MODE_OFFBOARD = px4_custom_mode(PX4_MAIN_MODE_OFFBOARD)
PX4_CUSTOM_MODE_HOLD = px4_custom_mode(PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_LOITER)
PX4_CUSTOM_MODE_LAND = px4_custom_mode(PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_LAND)

# ArduCopter mode numbers (custom_mode is the number itself).
COPTER_MODE_STABILIZE = 0
COPTER_MODE_ALT_HOLD = 2
COPTER_MODE_GUIDED = 4
COPTER_MODE_LOITER = 5
COPTER_MODE_LAND = 9
COPTER_MODE_BRAKE = 17
COPTER_MODE_GUIDED_NOGPS = 20

# ArduCopter GUID_OPTIONS bit 3: SET_ATTITUDE_TARGET thrust is thrust (0..1), not a climb rate.
GUID_OPTIONS_THRUST_AS_THRUST = 8


@dataclass(frozen=True)
class ModeSpec:
    """One flight mode of a personality: its name as GCSs show it, custom_mode and behaviour class."""

    name: str
    custom_mode: int
    behaviour: str


PX4_MODES: tuple[ModeSpec, ...] = (
    ModeSpec("OFFBOARD", PX4_CUSTOM_MODE_OFFBOARD, MODE_CLASS_SETPOINT),
    ModeSpec("HOLD", PX4_CUSTOM_MODE_HOLD, MODE_CLASS_HOLD),
    ModeSpec("LAND", PX4_CUSTOM_MODE_LAND, MODE_CLASS_LAND),
)
ARDUCOPTER_MODES: tuple[ModeSpec, ...] = (
    ModeSpec("STABILIZE", COPTER_MODE_STABILIZE, MODE_CLASS_HOLD),
    ModeSpec("ALT_HOLD", COPTER_MODE_ALT_HOLD, MODE_CLASS_HOLD),
    ModeSpec("GUIDED", COPTER_MODE_GUIDED, MODE_CLASS_SETPOINT),
    ModeSpec("LOITER", COPTER_MODE_LOITER, MODE_CLASS_HOLD),
    ModeSpec("LAND", COPTER_MODE_LAND, MODE_CLASS_LAND),
    ModeSpec("BRAKE", COPTER_MODE_BRAKE, MODE_CLASS_HOLD),
    ModeSpec("GUIDED_NOGPS", COPTER_MODE_GUIDED_NOGPS, MODE_CLASS_SETPOINT),
)
# The generic personality (MAV_AUTOPILOT_GENERIC) numbers its three modes like ArduCopter, because
# pymavlink/MAVProxy name custom modes of a generic quadrotor from ArduCopter's table.
GENERIC_MODES: tuple[ModeSpec, ...] = (
    ModeSpec("ALT_HOLD", COPTER_MODE_ALT_HOLD, MODE_CLASS_HOLD),
    ModeSpec("LAND", COPTER_MODE_LAND, MODE_CLASS_LAND),
    ModeSpec("GUIDED_NOGPS", COPTER_MODE_GUIDED_NOGPS, MODE_CLASS_SETPOINT),
)

# The mode in which each personality tracks attitude setpoints, by name.
SETPOINT_MODE_NAME = {"generic": "GUIDED_NOGPS", "px4": "OFFBOARD", "ardupilot": "GUIDED_NOGPS"}

# --- Parameters a ground station may read ---------------------------------------------------------
# Normalized hover thrust, per personality (the plant reports the model's true m g / T_max).
HOVER_THRUST_PARAM = {"generic": "PLT_THR_HOVER", "px4": "MPC_THR_HOVER", "ardupilot": "MOT_THST_HOVER"}
PARAM_GUID_OPTIONS = "GUID_OPTIONS"           # ardupilot personality only
# ArduCopter GUID_TIMEOUT (s, 0.1-5, default 3): no setpoint for this long in GUIDED(_NOGPS) angle control and it
# levels, zeroes the body rates and holds its climb rate at 0 on its own z controller (ModeGuided::angle_control_run)
PARAM_GUID_TIMEOUT = "GUID_TIMEOUT"
GUID_TIMEOUT_RANGE_S = (0.1, 5.0)
PARAM_FS_HOLD_S = "PLT_FS_HOLD_S"             # setpoint loss -> level and hold (default 0.5 s)
PARAM_FS_LAND_S = "PLT_FS_LAND_S"             # setpoint loss -> land and disarm (default 5 s)
PARAM_CTRL_RATE_HZ = "PLT_CTRL_HZ"            # lockstep: one setpoint advances 1/PLT_CTRL_HZ s
PARAM_MAX_THRUST_N = "PLT_MAX_THRUST"         # thrust = 1.0 means this many newtons (read-only)
PARAM_OFB_STREAM_S = "PLT_OFB_STRM_S"         # px4, optional: setpoint stream age needed before OFFBOARD (0 = off)
PARAM_OFB_LOSS_S = "COM_OF_LOSS_T"            # px4: offboard signal lost after (s); OFFBOARD needs a newer setpoint

# --- Ground truth (sim only) -----------------------------------------------------------------------
# sitl_plant knows its true state. Asked for with SET_MESSAGE_INTERVAL(DEBUG_VECT), it sends each
# control period a DEBUG_VECT named GROUND_TRUTH_NAME: time_usec = the tick's simulation time (the
# same stamp as that tick's ATTITUDE / LOCAL_POSITION_NED), x, y, z = the TRUE position, LOCAL_NED,
# metres, without measurement noise. A real vehicle never sends it; a ground station uses it only
# to judge (the true tracking error in its report), never to fly.
GROUND_TRUTH_NAME = "TRUTH_NED"

# --- Streams ---------------------------------------------------------------------------------------
# Default rates (Hz) of the px4 and generic personalities: PX4's onboard (API, 14540) link.
# The ardupilot personality streams nothing by default, like ArduCopter (SRx_* = 0).
DEFAULT_STREAM_RATES_HZ: dict[str, float] = {
    "ATTITUDE": 100.0,
    "ATTITUDE_QUATERNION": 50.0,
    "LOCAL_POSITION_NED": 30.0,
    "GLOBAL_POSITION_INT": 10.0,
    "ATTITUDE_TARGET": 10.0,
    "SERVO_OUTPUT_RAW": 10.0,
    "ACTUATOR_OUTPUT_STATUS": 10.0,
    "SYS_STATUS": 5.0,
    "EXTENDED_SYS_STATE": 5.0,
    "BATTERY_STATUS": 1.0,
    "SYSTEM_TIME": 1.0,
    "DEBUG_VECT": 0.0,          # sim only: the true position (GROUND_TRUTH_NAME), off unless asked for
}
STREAMED_MESSAGES: tuple[str, ...] = tuple(DEFAULT_STREAM_RATES_HZ)

# --- Lockstep setpoint stamps ----------------------------------------------------------------------
# In lockstep a ground station stamps each SET_ATTITUDE_TARGET's time_boot_ms with the boot time
# (ms) the setpoint steps the plant TO: the plant's time + one control period. The plant steps only
# on a setpoint stamped exactly that (or stamped 0: unstamped, stepped as before). Any other stamp
# (a duplicate, a resend after a lost answer, a late reordered datagram) does not step: the plant
# answers it with ATTITUDE + LOCAL_POSITION_NED at its current time, so that a ground station whose
# answer was lost can simply resend the same stamped setpoint, and a link that duplicates or
# reorders never steps the plant twice.
LOCKSTEP_UNSTAMPED_MS = 0


def lockstep_stamp_steps(stamp_ms: int, plant_ms: int, dt_ms: int) -> bool:
    """Whether a lockstep setpoint stamped ``stamp_ms`` steps a plant at ``plant_ms`` (see above)."""
    return stamp_ms == LOCKSTEP_UNSTAMPED_MS or stamp_ms == plant_ms + dt_ms
