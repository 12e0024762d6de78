"""Plant-side attitude learning (--learn-attitude) over MAVLink: each reset command is one
iteration of the online ILC of eq. 4.78, so the repetitive disturbance (eq. 5.2) is learned away."""
from __future__ import annotations

import pytest
from plant_process import PlantProcess
from test_plant_flight import HOVER, lockstep_step, reset

from protocol import mavlink_profile as prof

pytestmark = pytest.mark.timeout(120)


def _peaks(extra: list[str], iterations: int) -> tuple[list[float], list[str]]:
    args = ["--autopilot", "generic", "--clock", "lockstep", "--disturbance", "repetitive", *extra]
    peaks, texts = [], []
    with PlantProcess(args) as plant:
        plant.command(176, 1, prof.COPTER_MODE_GUIDED_NOGPS)
        t_ms = 0
        for _ in range(iterations):
            assert reset(plant, 0, 0, -10, 0, True).result == 0
            peak = 0.0
            for _ in range(201):           # 2 s of level setpoints: the memory grid
                t_ms, got = lockstep_step(plant, 0.0, 0.0, 0.0, HOVER, t_ms)
                peak = max([peak] + [max(abs(m.roll), abs(m.pitch)) for m in got if m.get_type() == "ATTITUDE"])
                texts += [m.text for m in got if m.get_type() == "STATUSTEXT"]
            peaks.append(peak)
    return peaks, texts


def test_attitude_learning_over_reset_iterations() -> None:
    learned, texts = _peaks(["--learn-attitude", "--learn-duration-s", "2"], 4)
    plain, _ = _peaks([], 2)
    assert abs(plain[1] - plain[0]) < 0.05 * plain[0]        # without learning every run is the same
    assert abs(learned[0] - plain[0]) < 1e-6 + 0.01 * plain[0]  # iteration 1: nothing stored yet
    assert learned[-1] < 0.3 * learned[0]
    assert any("iteration 4" in t for t in texts)


def test_a_discarded_iteration_is_not_committed_at_the_next_reset() -> None:
    """MAV_CMD_USER_2 (CMD_DISCARD_ITERATION): the ground station aborted the run; the next reset
    starts the same attitude-learning iteration again instead of committing the aborted one."""
    args = ["--autopilot", "generic", "--clock", "lockstep", "--learn-attitude", "--learn-duration-s", "1"]
    with PlantProcess(args) as plant:
        plant.command(176, 1, prof.COPTER_MODE_GUIDED_NOGPS)
        t_ms = 0
        announced = []
        for discard in (False, True, False):
            ack = reset(plant, 0, 0, -10, 0, True)
            assert ack.result == 0
            for _ in range(50):
                t_ms, got = lockstep_step(plant, 0.05, 0.0, 0.0, HOVER, t_ms)
                announced += [m.text for m in got if m.get_type() == "STATUSTEXT" and "Attitude learning" in m.text]
            if discard:
                assert plant.command(prof.CMD_DISCARD_ITERATION).result == 0
        t_ms, got = lockstep_step(plant, 0.0, 0.0, 0.0, HOVER, t_ms)
        announced += [m.text for m in got if m.get_type() == "STATUSTEXT" and "Attitude learning" in m.text]
    starts = [t for t in announced if t.startswith("Attitude learning: iteration") and "discarded" not in t]
    assert starts[:3] == ["Attitude learning: iteration 1", "Attitude learning: iteration 2",
                          "Attitude learning: iteration 2"], announced
