"""Every thesis mission learned over MAVLink: plant and ground station as two processes, lockstep,
eq. 5.2 disturbance on (issue 4: below 1 cm by iteration 3, below 1 mm by iteration 5).

The spatial circle needs more thrust than the OS4 rotors have left at the full disturbance level
(docs/gcs_gains.md: short by up to 2 m/s^2 around t = 9-11 s), so it is flown at half level, and
its failure at full level is recorded as an expected failure rather than hidden.
"""
from __future__ import annotations

from pathlib import Path

import pytest
from gcs_process import GcsRun, max_errors, read_report

pytestmark = pytest.mark.timeout(240)


def _fly(tmp_path: Path, mission: str, iterations: int, level: float) -> list[float]:
    report = tmp_path / f"{mission}.json"
    plant = ["--autopilot", "px4", "--clock", "lockstep", "--disturbance", "repetitive",
             "--disturbance-level", str(level)]
    args = ["--mission", mission, "--law", "spd", "--iterations", str(iterations), "--json", str(report)]
    with GcsRun(plant, args) as run:
        rc, out, err = run.run()
    assert rc == 0, f"ilc-gcs failed ({rc}):\n{out[-2000:]}\n{err[-2000:]}"
    return max_errors(read_report(report))


@pytest.mark.parametrize("mission,level", [("landing", 1.0), ("xy_long", 1.0), ("circle", 1.0),
                                           ("spatial_circle", 0.5)])
def test_mission_below_1cm_at_3_and_1mm_at_5(tmp_path: Path, mission: str, level: float) -> None:
    e = _fly(tmp_path, mission, 5, level)
    assert e[0] > e[2]
    assert e[2] < 1e-2, e
    assert e[4] < 1e-3, e


@pytest.mark.xfail(strict=True, reason="rotor limit: the spatial circle needs up to 17.6 m/s^2 of specific "
                                       "thrust, 15.6 remain beside the full eq. 5.2 roll/pitch disturbance")
def test_spatial_circle_at_full_disturbance(tmp_path: Path) -> None:
    e = _fly(tmp_path, "spatial_circle", 3, 1.0)
    assert e[2] < 1e-2, e


def test_error_does_not_grow_over_30_iterations(tmp_path: Path) -> None:
    e = _fly(tmp_path, "xy", 30, 1.0)
    assert max(e[4:]) < 1e-3, e
    assert e[-1] < 3 * min(e[4:]) + 1e-4, e


def test_a_second_run_on_the_same_plant_arms_after_the_first_landed(tmp_path: Path) -> None:
    """The first run ends in LAND (disarmed on the ground); LAND refuses arming, so the ground
    station must leave it before arming again."""
    import subprocess

    from gcs_process import gcs_command, start_plant, stop
    from plant_process import free_udp_port

    port = free_udp_port()
    plant = start_plant(port, ["--autopilot", "px4", "--clock", "lockstep"])
    try:
        for run in range(2):
            proc = subprocess.run(gcs_command(port, ["--mission", "takeoff", "--iterations", "1"]),
                                  capture_output=True, text=True, timeout=120)
            assert proc.returncode == 0, (run, proc.stdout[-1500:], proc.stderr[-1500:])
            assert "Landed, disarmed" in proc.stdout
    finally:
        stop(plant)
