"""In-process runner: the learner flies the physical plant in the same process, no network.

It drives the learner through the same :class:`~ilc_gcs.learning.learner.Learner` seam as the
MAVLink ground station: state at t_i in, attitude+thrust target for [t_i, t_i+1) out, then the
plant advances one control period (its own 1 kHz attitude loop and mixer inside).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from protocol.frames import thesis_to_ned_position
from sitl_plant.disturbances import iteration_seed, make_disturbance
from sitl_plant.inner_loop import AttitudeControlledPlant, AttitudeGains, AttitudeSetpoint
from sitl_plant.params import QuadParams

from ..learning.attitude_learner import AttitudeLearner
from ..learning.learner import IterationOutcome, Learner


@dataclass(frozen=True)
class PlantSetup:
    """The simulated vehicle of an in-process run.

    ``hover_thrust_norm``: the hover thrust (0..1 of the maximum) the ground station believes the
    vehicle has; specific thrust a becomes thrust hover_thrust_norm * a / g of the maximum, as a
    vehicle profile normalizes it. None: the vehicle's own (exact). Set it to the nominal OS4's
    0.523 with a heavier ``params`` to fly a vehicle whose mass the learner does not know.
    """

    params: QuadParams = QuadParams()
    attitude_gains: AttitudeGains = AttitudeGains()
    physics_rate_hz: float = 1000.0
    disturbance: str = "repetitive"
    disturbance_level: float = 1.0
    seed: int = 0
    hover_thrust_norm: float | None = None
    learn_attitude: bool = False            # the plant's own online ILC on u2..u4, as sitl-plant --learn-attitude

    def __post_init__(self) -> None:
        h = self.hover_thrust_norm
        if h is not None and not (0.0 < h < 1.0):
            raise ValueError(f"hover_thrust_norm must lie in (0, 1), got {h!r}")

    @property
    def thrust_per_specific_thrust_kg(self) -> float:
        """Newtons the vehicle makes per m/s^2 of commanded specific thrust (its mass if known exactly)."""
        p = self.params
        h = p.hover_thrust_fraction if self.hover_thrust_norm is None else self.hover_thrust_norm
        return h * p.max_total_thrust_n / p.gravity_m_s2


@dataclass(frozen=True)
class InProcessIteration:
    """One in-process iteration: the learner's outcome and the rotor speeds flown."""
    outcome: IterationOutcome
    rotor_omega_rad_s: NDArray[np.float64]   # (N, 4)


class InProcessRunner:
    """Flies ``learner`` on an :class:`AttitudeControlledPlant`, iteration after iteration."""

    def __init__(self, learner: Learner, initial_pos_m: NDArray[np.float64], setup: PlantSetup | None = None,
                 control_rate_hz: float = 100.0) -> None:
        self.learner = learner
        self.setup = setup or PlantSetup()
        s = self.setup
        ticks = s.physics_rate_hz / control_rate_hz
        if abs(ticks - round(ticks)) > 1e-9 or round(ticks) < 1:
            raise ValueError(f"physics rate {s.physics_rate_hz} Hz must be a multiple of the control rate "
                             f"{control_rate_hz} Hz")
        self.ticks_per_control = int(round(ticks))
        self.initial_ned_m = thesis_to_ned_position(np.asarray(initial_pos_m, dtype=float))
        self.plant = AttitudeControlledPlant(
            s.params, s.attitude_gains, physics_rate_hz=s.physics_rate_hz,
            disturbance=make_disturbance(s.disturbance, s.disturbance_level, s.seed))
        self.iterations_flown = 0
        g = s.attitude_gains
        self.attitude_learner = (AttitudeLearner(float(learner.grid_t_s[-1]), control_rate_hz, g.kp, g.kd)
                                 if s.learn_attitude else None)

    def _with_learned_attitude(self, i: int, sp: AttitudeSetpoint) -> AttitudeSetpoint:
        """The plant-side learner's feedforward for sample i (what sitl-plant --learn-attitude does)."""
        if self.attitude_learner is None:
            return sp
        ff = self.attitude_learner.step_tracking(
            i, np.array([sp.roll_rad, sp.pitch_rad, sp.yaw_rad]),
            np.array([sp.droll_rad_s, sp.dpitch_rad_s, sp.dyaw_rad_s]),
            self.plant.euler_rad, self.plant.euler_rates_rad_s)
        return replace(sp, stored_u=(float(ff[0]), float(ff[1]), float(ff[2])))

    def run_iteration(self) -> InProcessIteration:
        plant, learner = self.plant, self.learner
        s = self.setup
        self.iterations_flown += 1
        if s.disturbance == "random":       # a new realization every iteration, as sitl-plant does per reset
            plant.disturbance = make_disturbance("random", s.disturbance_level,
                                                 iteration_seed(s.seed, self.iterations_flown))
        plant.reset(pos_ned_m=self.initial_ned_m)
        learner.begin_iteration()
        if self.attitude_learner is not None:
            self.attitude_learner.begin_iteration()
        n = len(learner.grid_t_s)
        rotors = np.zeros((n, 4))
        mass = self.setup.thrust_per_specific_thrust_kg
        wall0 = time.perf_counter()
        for i in range(n):
            state = plant.vehicle_state()
            rotors[i] = plant.rotor_omega_rad_s
            target = learner.setpoint(i, state)
            sp = self._with_learned_attitude(i, AttitudeSetpoint.from_thrust_target(target, mass))
            plant.advance(sp, self.ticks_per_control)
        outcome = learner.end_iteration(time.perf_counter() - wall0)
        if self.attitude_learner is not None:
            self.attitude_learner.end_iteration()
        return InProcessIteration(outcome, rotors)

    def run(self, iterations: int) -> list[InProcessIteration]:
        if iterations < 1:
            raise ValueError(f"iterations must be >= 1, got {iterations}")
        return [self.run_iteration() for _ in range(iterations)]
