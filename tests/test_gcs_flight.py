"""ilc-gcs flying the plant: two processes over UDP loopback, lockstep, eq. 5.2 disturbance on.

Convergence on take-off and X-Y, the frames (LOCAL_POSITION_NED moves north and east as the
X-Y mission asks), and the distributed run against the in-process runner with the same learner.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from gcs_process import GcsRun, max_errors, read_report

from ilc_gcs.fly.mission import place_mission
from ilc_gcs.learning.quad_learner import LearnerConfig, QuadLearner
from ilc_gcs.missions import get_mission
from ilc_gcs.runner.inprocess import InProcessRunner, PlantSetup
from sitl_plant.params import OS4

pytestmark = pytest.mark.timeout(180)
PLANT = ["--autopilot", "px4", "--clock", "lockstep", "--disturbance", "repetitive"]
# Distributed vs in-process (take-off, 3 iterations): measured agreement 3.4e-7 m in max position
# error and 2.4e-6 relative in the learned tables (float32 telemetry and setpoints on the wire);
# asserted with a 15x / 40x margin.
MATCH_ERROR_M = 5e-6
MATCH_TABLE_REL = 1e-4


def fly(tmp_path: Path, mission: str, iterations: int, extra: list[str] | None = None) -> tuple[dict, str, Path]:
    report, memory = tmp_path / "run.json", tmp_path / "memory.npz"
    args = ["--mission", mission, "--law", "spd", "--iterations", str(iterations), "--json", str(report),
            "--memory-out", str(memory), *(extra or [])]
    with GcsRun(PLANT, args) as run:
        rc, out, err = run.run()
    assert rc == 0, f"ilc-gcs failed ({rc}):\n{out}\n{err}"
    return read_report(report), out, memory


def test_takeoff_converges_in_lockstep(tmp_path: Path) -> None:
    report, out, memory = fly(tmp_path, "takeoff", 5)
    e = max_errors(report)
    assert len(e) == 5 and not any(it["aborted"] for it in report["iterations"])
    assert report["vehicle"] == "plant" and report["lockstep"] is True
    assert e[0] > 1e-2                      # iteration 1 is feedback only: centimetres
    assert e[2] < 1e-2                      # below 1 cm by iteration 3
    assert e[4] < 1e-3                      # below 1 mm by iteration 5
    assert e[4] <= e[2]                     # not growing
    assert np.load(memory)["k"] == 5
    assert "iter   5" in out and "speed x" in out


def _tlog_positions(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(t_s, NED) of LOCAL_POSITION_NED after the last iteration reset, from the GCS's tlog."""
    from pymavlink import mavutil
    log = mavutil.mavlink_connection(str(path))
    t0_ms, rows = None, []
    for _ in range(2_000_000):
        m = log.recv_match(type=["STATUSTEXT", "LOCAL_POSITION_NED"])
        if m is None:
            break
        if m.get_type() == "STATUSTEXT" and m.text.startswith("Iteration reset"):
            t0_ms, rows = int(m.text.split("boot ")[1].split(" ms")[0]), []
        elif m.get_type() == "LOCAL_POSITION_NED" and t0_ms is not None:
            rows.append(((m.time_boot_ms - t0_ms) / 1000.0, m.x, m.y, m.z))
    log.close()
    a = np.array(rows)
    return a[:, 0], a[:, 1:]


def test_xy_converges_and_local_position_moves_north_and_east(tmp_path: Path) -> None:
    tlog = tmp_path / "gcs.tlog"
    report, _, _ = fly(tmp_path, "xy", 3, ["--tlog", str(tlog)])
    e = max_errors(report)
    assert e[2] < 1e-2 and e[2] < e[0]
    t, ned = _tlog_positions(tlog)
    keep = t <= 5.0 + 1e-9
    t, ned = t[keep], ned[keep]
    assert len(t) >= 490                    # the whole of iteration 3, 100 Hz
    traj = place_mission(get_mission("xy"), "auto", 0.01)
    want = traj.sample(t).pos_m             # thesis frame: X north, Y east, Z up
    assert np.max(np.abs(ned[:, 0] - want[:, 0])) < 1e-2       # north follows X
    assert np.max(np.abs(ned[:, 1] - want[:, 1])) < 1e-2       # east follows Y
    assert np.max(np.abs(ned[:, 2] + want[:, 2])) < 1e-2       # down is -Z (2 m up)
    mid = np.argmin(np.abs(t - 2.5))
    assert 4.0 < ned[mid, 0] < 6.0 and 4.0 < ned[mid, 1] < 6.0
    assert ned[-1, 0] > 9.9 and ned[-1, 1] > 9.9 and abs(ned[-1, 2] + 2.0) < 1e-2


def test_distributed_matches_in_process(tmp_path: Path) -> None:
    iterations = 3
    report, _, memory = fly(tmp_path, "takeoff", iterations)
    traj = place_mission(get_mission("takeoff"), "auto", 0.01)
    cfg = LearnerConfig(law="spd", max_specific_thrust_m_s2=9.81 / OS4.hover_thrust_fraction)
    learner = QuadLearner(traj, cfg)
    runner = InProcessRunner(learner, traj.initial_pos_m, PlantSetup(disturbance="repetitive"), cfg.control_rate_hz)
    local = [runner.run_iteration().outcome.summary.max_position_error_m for _ in range(iterations)]
    remote = max_errors(report)
    diff = np.abs(np.array(remote) - np.array(local))
    print(f"max-error difference per iteration (m): {diff.tolist()}")
    assert np.all(diff < MATCH_ERROR_M), (remote, local)
    assert local[0] > 100 * MATCH_ERROR_M                  # the comparison is not trivially small
    u_remote = np.load(memory)["u"]
    u_local = learner.memory.u
    scale = np.max(np.abs(u_local), axis=0) + 1e-12
    rel = np.max(np.abs(u_remote - u_local), axis=0) / scale
    print(f"learned-table relative difference per channel: {rel.tolist()}")
    assert np.all(rel < MATCH_TABLE_REL)


def test_plots_of_a_take_off_whose_x_and_y_are_exactly_zero(tmp_path: Path) -> None:
    """No disturbance: e_x = e_y = psi = 0 in every iteration. --plots used to raise at the end (a log
    axis with nothing on it) and lose the --json report; the report is now written first, and the plots."""
    report_path, plots = tmp_path / "run.json", tmp_path / "plots"
    with GcsRun(["--clock", "lockstep"], ["--mission", "takeoff", "--iterations", "2", "--json", str(report_path),
                                          "--plots", str(plots)]) as run:
        rc, out, err = run.run()
    assert rc == 0, f"ilc-gcs failed ({rc}):\n{out}\n{err}"
    report = read_report(report_path)
    assert [it["e_x_m"] for it in report["iterations"]] == [0.0, 0.0]
    for name in ("convergence.png", "tracking.png"):
        assert (plots / name).stat().st_size > 10_000
    assert out.index("report: ") < out.index("plot: ")
