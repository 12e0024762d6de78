"""The simulated vehicle: what its attitude loop tracks in each mode, and the parts that make it an autopilot.

Physics and the attitude loop (eq. 4.78 at the physics rate, through the mixer) are
``sitl_plant.inner_loop.AttitudeControlledPlant``. The parts, one job each: modes and arming
(sitl_plant/modes.py), the setpoint-loss failsafe (failsafe.py), ground contact (ground.py), the
battery (battery.py), the announcements and reported state (reported.py), the optional attitude
learning (attitude_learning.py). This module decides what the attitude loop tracks:

* setpoint modes (OFFBOARD, GUIDED_NOGPS): the last valid SET_ATTITUDE_TARGET;
* hold (HOLD, ALT_HOLD, ..., or the failsafe's first stage): level, yaw held, altitude held;
* land: level, descend at LAND_SPEED, disarm once on the ground.

Altitude hold, land and ArduCopter's climb-rate thrust share one vertical-speed loop
(sitl_plant/altitude_hold.py). NED z = 0 is the ground: the vehicle never goes below it.
Simulation time is an integer count of physics ticks since boot.
"""
from __future__ import annotations

import math
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from protocol import mavlink_profile as prof
from sitl_plant.altitude_hold import AltitudeHold, vertical_thrust_n
from sitl_plant.battery import Battery
from sitl_plant.command_shaping import AttitudeCommandShaper
from sitl_plant.config import DISTURBANCES, PlantConfig
from sitl_plant.disturbances import MeasurementNoise, iteration_seed, make_disturbance
from sitl_plant.failsafe import STAGE_HOLD, STAGE_LAND, FailsafeEvent, SetpointFailsafe
from sitl_plant.ground import GroundContact, on_the_ground
from sitl_plant.inner_loop import AttitudeControlledPlant, AttitudeGains
from sitl_plant.modes import ModesAndArming
from sitl_plant.offboard import ModeRefusal
from sitl_plant.params import OS4, QuadParams
from sitl_plant.params_table import ParamTable, attitude_gains
from sitl_plant.personality import Personality
from sitl_plant.physics import simulate_rotor_commands
from sitl_plant.reported import Reported, StateReporter, StatusText
from sitl_plant.setpoints import DecodedTarget, ThrustSemantics
from sitl_plant.wander import PositionWander

if TYPE_CHECKING:
    from sitl_plant.attitude_learning import PlantAttitudeLearning

LANDED_DISARM_S = 1.0     # LAND: disarm after this long on the ground


class Vehicle:
    """One simulated quadrotor with an autopilot's state machine."""

    def __init__(self, cfg: PlantConfig, pers: Personality, params: ParamTable) -> None:
        self.cfg, self.pers, self.params = cfg, pers, params
        self.dt_us = int(round(1e6 / cfg.physics_rate_hz))
        if abs(self.dt_us - 1e6 / cfg.physics_rate_hz) > 1e-6:
            raise ValueError("physics rate must give an integer tick in microseconds")
        self.tick = 0
        self.mission_start_us = 0
        self.modes = ModesAndArming(pers, params)
        self.failsafe = SetpointFailsafe()
        self.guided_timed_out = False          # ardupilot: no setpoint for GUID_TIMEOUT (levels and holds, quietly)
        self.ground = GroundContact()
        self.battery = Battery(params)
        self.outbox: list[StatusText] = []
        self.setpoint = DecodedTarget.level(0.0, 0.0)
        self.hold = AltitudeHold()
        self.thrust_cmd_n = 0.0
        self.tracked_thrust_norm = 0.0
        self.learning: PlantAttitudeLearning | None = None
        if cfg.learn_attitude:        # imported only here: its Q-filter's scipy.signal takes ~1 s to import
            from sitl_plant.attitude_learning import PlantAttitudeLearning
            self.learning = PlantAttitudeLearning(cfg.learn_duration_s, params)
        self.resets = 0          # iteration resets so far: seeds the random disturbance and noise
        self.shaper = AttitudeCommandShaper(cfg.attitude_delay_s, cfg.attitude_bandwidth_rad_s,
                                            1.0 / cfg.control_rate_hz)
        self._build_plant()
        self._place((0.0, 0.0, 0.0), 0.0, hover=False)

    # ----- time -----
    @property
    def t_us(self) -> int:
        """Simulation time since boot (us): time_boot_ms / time_usec on the wire."""
        return self.tick * self.dt_us

    @property
    def mission_t_s(self) -> float:
        """Simulation time since the last iteration reset (s)."""
        return (self.t_us - self.mission_start_us) * 1e-6

    @property
    def control_ticks(self) -> int:
        """Physics ticks per control period (PLT_CTRL_HZ; 10 at 100 Hz control, 1 kHz physics)."""
        return int(round(self.cfg.physics_rate_hz / self.params.get(prof.PARAM_CTRL_RATE_HZ)))

    @property
    def armed(self) -> bool:
        """Armed (the modes-and-arming part's state)."""
        return self.modes.armed

    @property
    def mode(self) -> prof.ModeSpec:
        """The flight mode (the modes-and-arming part's state)."""
        return self.modes.mode

    # ----- construction and reset -----
    def _build_plant(self) -> None:
        self.quad: QuadParams = self.params.quad_params(OS4)
        g = self.params
        kp, kd = attitude_gains(g)
        gains = AttitudeGains(kp=kp, kd=kd)
        kind = DISTURBANCES[int(g.get("DIST_MODE"))]
        # random disturbance and noise differ between iterations (that is what makes them non-repetitive)
        # yet repeat from run to run: the seed is (--seed, number of resets so far)
        seed = iteration_seed(self.cfg.seed, self.resets)
        self.plant = AttitudeControlledPlant(self.quad, gains, self.cfg.physics_rate_hz,
                                             make_disturbance(kind, g.get("DIST_LEVEL"), seed))
        noise = MeasurementNoise(g.get("NOISE_POS_M"), g.get("NOISE_ATT_RAD"), seed, g.get("NOISE_VEL_M_S"))
        wander = PositionWander(self.cfg.position_wander_m, self.cfg.position_wander_tau_s)
        self.reporter = StateReporter(noise, self.cfg.velocity_bias_ned_m_s, self.cfg.height_scale,
                                      wander.generator(self.dt_us * 1e-6, seed) if wander.active else None)
        self.params.set(prof.PARAM_MAX_THRUST_N, self.quad.max_total_thrust_n, force=True)
        self.params.set(prof.HOVER_THRUST_PARAM[self.cfg.autopilot], self.quad.hover_thrust_fraction, force=True)

    def _place(self, pos_ned_m: tuple[float, float, float], yaw_rad: float, hover: bool) -> None:
        self.shaper.reset()
        self.plant.reset(pos_ned_m=pos_ned_m, euler_rad=(0.0, 0.0, yaw_rad), t_s=self.mission_t_s)
        self.modes.motors_on = hover
        self.ground.place(pos_ned_m[2])
        self.hold.set(pos_ned_m[2], yaw_rad)
        thrust = self.quad.hover_thrust_fraction if hover else 0.0
        self.setpoint = DecodedTarget.level(yaw_rad, thrust)
        if self.pers.thrust_is_climb_rate_by_default and not self._thrust_is_thrust():
            self.setpoint = replace(self.setpoint, thrust_norm=0.5, climb_rate_m_s=0.0)
        self.tracked_thrust_norm = thrust
        self.thrust_cmd_n = thrust * self.quad.max_total_thrust_n

    def iteration_reset(self, pos_ned_m: tuple[float, float, float], yaw_rad: float, hover: bool,
                        forget: bool = False) -> None:
        """MAV_CMD_USER_1: new model from the parameters, pose, armed+hover or disarmed on ground; t = 0.
        With --learn-attitude the attitude memory moves to its next iteration (``forget``: back to zero)."""
        if not all(math.isfinite(v) for v in (*pos_ned_m, yaw_rad)):
            raise ValueError("reset pose must be finite")
        if pos_ned_m[2] > 0:
            raise ValueError("reset down must be <= 0 (NED z = 0 is the ground)")
        if not hover and not on_the_ground(pos_ned_m[2]):
            raise ValueError("a disarmed reset must be on the ground (down = 0)")
        self.resets += 1
        self._build_plant()
        if self.learning is not None:
            self.outbox.append(StatusText(mavlink.MAV_SEVERITY_INFO, self.learning.next_iteration(forget)))
        self.mission_start_us = self.t_us
        self._place(pos_ned_m, yaw_rad, hover)
        self.modes.armed = hover
        self.failsafe.restart(self.t_us)
        self.modes.forget_setpoints()
        self.ground.touched_down_at(self.t_us)

    def discard_learning_iteration(self) -> None:
        """MAV_CMD_USER_2 or a setpoint-loss failsafe: drop what the attitude learning recorded in
        this iteration (the next reset starts it again without committing)."""
        text = self.learning.discard() if self.learning is not None else None
        if text:
            self.outbox.append(StatusText(mavlink.MAV_SEVERITY_INFO, text))

    def _learned_feedforward(self, cmd: tuple[float, ...]) -> tuple[float, float, float]:
        """The attitude learning's stored input for this control sample (setpoint mode only)."""
        if self.learning is None or not self.modes.in_setpoint_mode() or self.failsafe.stage:
            return (0.0, 0.0, 0.0)
        ctrl_us = int(round(1e6 / self.params.get(prof.PARAM_CTRL_RATE_HZ)))
        i = (self.t_us - self.mission_start_us) // ctrl_us
        return self.learning.feedforward(int(i), cmd, self.plant.euler_rad, self.plant.euler_rates_rad_s)

    # ----- GCS requests -----
    def _thrust_is_thrust(self) -> bool:
        if self.cfg.autopilot != "ardupilot":
            return True
        return bool(int(self.params.get(prof.PARAM_GUID_OPTIONS)) & prof.GUID_OPTIONS_THRUST_AS_THRUST)

    def thrust_semantics(self) -> ThrustSemantics:
        """How SET_ATTITUDE_TARGET's thrust reads now: thrust, or ArduCopter's climb rate."""
        if self._thrust_is_thrust():
            return ThrustSemantics(climb_rate=False)
        up_cm_s, down_cm_s = self.params.get("PILOT_SPEED_UP"), self.params.get("PILOT_SPEED_DN")
        return ThrustSemantics(True, up_cm_s / 100.0, down_cm_s / 100.0)

    def accept_setpoint(self, sp: DecodedTarget) -> None:
        """A validated SET_ATTITUDE_TARGET."""
        t = self.t_us
        self.modes.setpoint_received(t)
        self.setpoint = sp
        self.guided_timed_out = False
        ev = self.failsafe.setpoint_received(t)
        if ev is not None:
            self._announce_failsafe(ev)

    def set_mode(self, mode: prof.ModeSpec) -> ModeRefusal | None:
        """Switch mode; returns the refusal or None."""
        refusal = self.modes.mode_refusal(mode, self.t_us)
        if refusal is not None:
            return refusal
        if mode.behaviour == prof.MODE_CLASS_HOLD:
            self.hold.capture(self.plant)
        self.modes.mode = mode
        last = self.modes.last_setpoint_us
        self.failsafe.restart(self.t_us if last is None else max(last, self.t_us))
        return None

    def arm(self, force: bool) -> str | None:
        """Arm; returns a refusal reason or None."""
        if self.modes.armed:
            return None
        if not force:
            reason = self.modes.arm_refusal(self.t_us, self.battery.remaining_pct())
            if reason is not None:
                return reason
        self.modes.set_armed(True)
        self.ground.touched_down_at(self.t_us)
        self.failsafe.restart(self.t_us)
        self.hold.capture(self.plant)
        return None

    def disarm(self, force: bool) -> str | None:
        """Disarm; returns a refusal reason or None."""
        if not self.modes.armed:
            return None
        reason = self.modes.disarm_refusal(force, self.ground.on_ground)
        if reason is None:
            self.modes.set_armed(False)
        return reason

    def _announce_failsafe(self, ev: FailsafeEvent) -> None:
        """Say it, and act: hold where it is (the iteration is broken), or land."""
        self.outbox.append(StatusText(ev.severity, ev.text))
        if ev.stage == STAGE_HOLD:
            self.hold.capture(self.plant)
            self.discard_learning_iteration()     # setpoints stopped: this iteration is broken
        elif ev.stage == STAGE_LAND:
            self.modes.mode = self.pers.mode_by_name(self.pers.land_mode)

    # ----- stepping -----
    def _command(self, dt_s: float) -> tuple[float, float, float, float, float, float, float]:
        """(roll, pitch, yaw, droll, dpitch, dyaw, thrust_n) for this control period."""
        behaviour = self.mode.behaviour
        if behaviour == prof.MODE_CLASS_SETPOINT and (self.failsafe.stage == STAGE_HOLD or self.guided_timed_out):
            behaviour = prof.MODE_CLASS_HOLD
        if behaviour == prof.MODE_CLASS_SETPOINT:
            sp = self.setpoint
            if sp.integrate_rates:
                r, p, y = (sp.roll_rad + sp.euler_rates_rad_s[0] * dt_s, sp.pitch_rad + sp.euler_rates_rad_s[1] * dt_s,
                           sp.yaw_rad + sp.euler_rates_rad_s[2] * dt_s)
                self.setpoint = replace(sp, roll_rad=r, pitch_rad=p, yaw_rad=y)
                sp = self.setpoint
            if sp.climb_rate_m_s is not None:
                thrust_n = vertical_thrust_n(self.plant, self.quad, -sp.climb_rate_m_s)
                self.hold.z_m = float(self.plant.pos_ned_m[2])
            else:
                thrust_n = sp.thrust_norm * self.quad.max_total_thrust_n
            if self.shaper.active:          # --calibrated: a real autopilot's attitude response
                r, p, dr, dp = self.shaper.shape(sp.roll_rad, sp.pitch_rad)
                return (r, p, sp.yaw_rad, dr, dp, sp.euler_rates_rad_s[2], thrust_n)
            return (sp.roll_rad, sp.pitch_rad, sp.yaw_rad, *sp.euler_rates_rad_s, thrust_n)
        self.shaper.reset()
        if behaviour == prof.MODE_CLASS_LAND:
            vz_cmd = self.params.get("LAND_SPEED")
        else:
            vz_cmd = self.hold.vz_cmd_down_m_s(self.plant)
        return (0.0, 0.0, self.hold.yaw_rad, 0.0, 0.0, 0.0, vertical_thrust_n(self.plant, self.quad, vz_cmd))

    def step(self, n_ticks: int) -> None:
        """Advance simulation by n_ticks physics ticks (one control period normally)."""
        dt_s = n_ticks * self.dt_us * 1e-6
        if self.armed:
            cmd = self._command(dt_s)
            self.thrust_cmd_n = cmd[6]
            self.tracked_thrust_norm = cmd[6] / self.quad.max_total_thrust_n
            self.plant.advance_raw(*cmd, self._learned_feedforward(cmd), n_ticks)
        else:
            self.thrust_cmd_n = 0.0
            if not self.ground.on_ground:   # motors off in the air: it falls
                x = simulate_rotor_commands(self.plant.state, np.zeros(4), n_ticks, self.quad, self.cfg.physics_rate_hz)
                self.plant.reset(pos_ned_m=x[0:3], vel_ned_m_s=x[3:6], q_wxyz=x[6:10], omega_frd_rad_s=x[10:13],
                                 t_s=self.plant.t_s + dt_s)
        self.tick += n_ticks
        self.ground.update(self.plant, self.t_us, self.armed, self.modes.motors_on)
        self.battery.drain(dt_s, self.armed, self.thrust_cmd_n)
        self._state_machine()

    def _state_machine(self) -> None:
        """After a step: the failsafe's stage, and disarming on the ground (landed, or DISARM_DELAY)."""
        t = self.t_us
        active = self.armed and self.modes.in_setpoint_mode()
        hold_s, land_s = self.params.get(prof.PARAM_FS_HOLD_S), self.params.get(prof.PARAM_FS_LAND_S)
        ev = self.failsafe.update(t, active, hold_s, land_s)
        if ev is not None:
            self._announce_failsafe(ev)
        if prof.PARAM_GUID_TIMEOUT in self.params:     # the ardupilot personality: ArduCopter's GUID_TIMEOUT, quiet
            age_s = (t - self.failsafe.last_setpoint_us) * 1e-6
            timed_out = active and age_s > self.params.get(prof.PARAM_GUID_TIMEOUT)
            if timed_out and not self.guided_timed_out:
                self.hold.capture(self.plant)          # level, hold the height (ModeGuided::angle_control_run)
            self.guided_timed_out = timed_out
        if not (self.armed and self.ground.on_ground):
            return
        on_ground_s = self.ground.on_ground_s(t)
        if self.mode.behaviour == prof.MODE_CLASS_LAND and on_ground_s >= LANDED_DISARM_S:
            self.modes.set_armed(False)
            self.outbox.append(StatusText(mavlink.MAV_SEVERITY_INFO, "Landed, disarmed"))
        delay = self.params.get("DISARM_DELAY")
        below_hover = self.thrust_cmd_n < self.quad.mass_kg * self.quad.gravity_m_s2
        if self.armed and delay > 0 and on_ground_s >= delay and below_hover:
            self.modes.set_armed(False)
            self.outbox.append(StatusText(mavlink.MAV_SEVERITY_INFO, f"Auto-disarmed: on the ground for {delay:.0f} s"))

    # ----- telemetry helpers -----
    def reported(self) -> Reported:
        """Reported state at this tick (noise drawn once per tick, shared by all messages)."""
        return self.reporter.at(self.tick, self.plant, airborne=not self.ground.on_ground)

    def landed_state(self) -> int:
        """MAV_LANDED_STATE: on the ground, landing (LAND mode in the air), or in the air."""
        if self.ground.on_ground:
            return int(mavlink.MAV_LANDED_STATE_ON_GROUND)
        if self.mode.behaviour == prof.MODE_CLASS_LAND:
            return int(mavlink.MAV_LANDED_STATE_LANDING)
        return int(mavlink.MAV_LANDED_STATE_IN_AIR)

    def rotor_omega_rad_s(self) -> np.ndarray:
        """The rotor speeds (zero with the motors off or disarmed)."""
        if not self.modes.motors_on or (not self.armed):
            return np.zeros(4)
        return self.plant.rotor_omega_rad_s
