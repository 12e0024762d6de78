"""The thesis architecture split across two processes: the ground station learns u1, u_x, u_y
(eqs. 4.79-4.82) over MAVLink, the plant learns its own attitude loop u2..u4 (eq. 4.78,
``sitl-plant --learn-attitude``). The run must match the in-process runner doing the same
(PlantSetup(learn_attitude=True)), and the plant-side learning must show in yaw, which the ground
station does not learn: max |psi| falls over the iterations as in Table 5-1 (6.86, 4.76, 3.06 deg
at k = 1, 3, 5 with the thesis's yaw gains).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from gcs_process import GcsRun, read_report

from ilc_gcs.fly.mission import place_mission
from ilc_gcs.learning.quad_learner import LearnerConfig, QuadLearner
from ilc_gcs.missions import get_mission
from ilc_gcs.runner.inprocess import InProcessRunner, PlantSetup
from sitl_plant.params import OS4

pytestmark = pytest.mark.timeout(180)
ITERATIONS = 5
# Measured: max position error per iteration agrees to 9e-8 m, max |psi| to 2e-7 deg (float32 on
# the wire); asserted with margin.
MATCH_ERROR_M = 1e-5
MATCH_PSI_DEG = 1e-3


def test_split_architecture_matches_in_process(tmp_path: Path) -> None:
    report_path = tmp_path / "split.json"
    plant = ["--autopilot", "px4", "--clock", "lockstep", "--disturbance", "repetitive", "--learn-attitude",
             "--learn-duration-s", "5"]
    args = ["--mission", "takeoff", "--law", "spd", "--iterations", str(ITERATIONS), "--json", str(report_path)]
    with GcsRun(plant, args) as run:
        rc, out, err = run.run()
    assert rc == 0, f"ilc-gcs failed ({rc}):\n{out[-2000:]}\n{err[-2000:]}"
    remote = read_report(report_path)["iterations"]

    traj = place_mission(get_mission("takeoff"), "auto", 0.01)
    cfg = LearnerConfig(law="spd", max_specific_thrust_m_s2=9.81 / OS4.hover_thrust_fraction)
    runner = InProcessRunner(QuadLearner(traj, cfg), traj.initial_pos_m,
                             PlantSetup(disturbance="repetitive", learn_attitude=True), cfg.control_rate_hz)
    local = [runner.run_iteration().outcome.summary for _ in range(ITERATIONS)]

    e_remote = np.array([max(it["e_x_m"], it["e_y_m"], it["e_z_m"]) for it in remote])
    e_local = np.array([s.max_position_error_m for s in local])
    psi_remote = np.array([it["psi_deg"] for it in remote])
    psi_local = np.array([s.psi_deg for s in local])
    print(f"split vs in-process: |d max error| {np.abs(e_remote - e_local).tolist()} m,"
          f" |d psi| {np.abs(psi_remote - psi_local).tolist()} deg")
    assert np.all(np.abs(e_remote - e_local) < MATCH_ERROR_M)
    assert np.all(np.abs(psi_remote - psi_local) < MATCH_PSI_DEG)
    assert psi_remote[4] < 0.6 * psi_remote[0]          # the plant learned yaw
    assert e_remote[2] < 1e-2 and e_remote[4] < 1e-3    # and the split still converges


def test_an_aborted_iteration_is_discarded_by_the_plant_too(tmp_path: Path) -> None:
    """The ground station drops an aborted iteration; it tells the plant (MAV_CMD_USER_2) to drop
    its attitude-learning record of it as well, so neither side learns from a broken run."""
    plant = ["--autopilot", "px4", "--clock", "lockstep", "--learn-attitude", "--learn-duration-s", "5"]
    args = ["--mission", "takeoff", "--iterations", "2", "--max-error-m", "0.005"]   # iteration 1 breaks it
    with GcsRun(plant, args) as run:
        rc, out, err = run.run()
    assert rc == 1, (out[-1500:], err[-1500:])
    assert "Attitude learning: iteration 1 discarded" in out, out[-3000:]
