"""The plant's own attitude learning (``--learn-attitude``): one AttitudeLearner iteration per
iteration reset, the eq. 4.78 laws' stored input fed to the 1 kHz loop at each control sample."""
from __future__ import annotations

import math

import numpy as np

from ilc_gcs.learning.attitude_learner import AttitudeLearner
from ilc_gcs.learning.memory import IterationMemory
from protocol import mavlink_profile as prof
from protocol.records import IterationRecord
from protocol.summary import IterationSummary
from sitl_plant.params_table import ParamTable, attitude_gains


class PlantAttitudeLearning:
    """Owns the plant's attitude memory; the vehicle tells it about resets, aborts and samples."""

    def __init__(self, duration_s: float, params: ParamTable) -> None:
        self.duration_s = duration_s
        self.params = params
        self.learner: AttitudeLearner | None = None
        self.iteration = 0
        self.committed: IterationMemory | None = None    # the memory after the last committed run

    def next_iteration(self, forget: bool) -> str:
        """At a reset: commit the finished run (the samples it recorded), start the next one.
        ``forget``: start over from an empty memory. Returns the announcement."""
        if self.learner is None or forget:
            kp, kd = attitude_gains(self.params)
            self.learner = AttitudeLearner(self.duration_s, self.params.get(prof.PARAM_CTRL_RATE_HZ), kp, kd)
        elif self.learner.end_iteration():
            self.committed = self.learner.memory.copy()
        self.iteration = self.learner.begin_iteration()
        return f"Attitude learning: iteration {self.iteration}"

    def gains(self) -> dict[str, list[float]]:
        """The eq. 4.78 gains the memory was learned with, as a record stores them."""
        kp, kd = attitude_gains(self.params)
        return {"kp_on": list(kp), "kd_on": list(kd)}

    def take_committed(self) -> IterationMemory | None:
        """The memory of the run committed at the last reset, once (for the Zenoh record)."""
        memory, self.committed = self.committed, None
        return memory

    def record(self, memory: IterationMemory, vehicle_id: str, mission: str) -> IterationRecord:
        """The attitude memory after iteration k (eq. 4.78 on u2..u4) as a ``protocol`` record: stored
        inputs u2, u3 (N) and u4 (rad^2/s^2), the angle and angle-rate errors it learned from."""
        names = ("phi", "theta", "psi")
        errors = {f"e_{n}_rad": memory.e[:, j] for j, n in enumerate(names)}
        errors.update({f"de_{n}_rad_s": memory.de[:, j] for j, n in enumerate(names)})
        peak_deg = [float(np.degrees(np.max(np.abs(memory.e[:, j])))) for j in range(3)]
        summary = IterationSummary(memory.k, math.nan, math.nan, math.nan, peak_deg[0], peak_deg[1], peak_deg[2],
                                   sim_time_s=float(memory.t_s[-1]), wall_time_s=0.0)
        return IterationRecord(
            vehicle_id=vehicle_id, mission=mission, k=memory.k, law="pd_on", gains=self.gains(),
            schedule={"name": "const", "factor": memory.schedule_factor}, t_s=memory.t_s,
            inputs={ch: memory.u[:, j] for j, ch in enumerate(memory.channels)}, errors=errors, summary=summary,
            mission_params={"source": "sitl-plant --learn-attitude"},
            vehicle_params={"loop": "attitude, eq. 4.78"}, loop="attitude")

    def discard(self) -> str | None:
        """The iteration was aborted: drop what it recorded. Returns the announcement, if any."""
        if self.learner is None:
            return None
        self.learner.discard_iteration()
        return f"Attitude learning: iteration {self.iteration} discarded"

    def feedforward(self, sample: int, cmd: tuple[float, ...], euler_rad: np.ndarray,
                    euler_rates_rad_s: np.ndarray) -> tuple[float, float, float]:
        """Eq. 4.78's stored input u_k(t_i) for control sample i; records this sample's error."""
        if self.learner is None:
            return (0.0, 0.0, 0.0)
        ff = self.learner.step_tracking(sample, np.array(cmd[0:3]), np.array(cmd[3:6]), euler_rad, euler_rates_rad_s)
        return (float(ff[0]), float(ff[1]), float(ff[2]))
