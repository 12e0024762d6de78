"""The re-flight rule with a real fault (docs/real_autopilots.md, "Re-flights"): the ground station
flying a real-time ``sitl-plant`` is stopped with SIGSTOP for 0.4 s in the middle of iteration 2 and
continued. The vehicle flew on, on its last setpoint, so its telemetry runs 0.4 s ahead of the sample
the ground station is on (measured 390 ms): more than max_behind_s = 0.2 s. (Stopping the plant
instead reads only 170 ms since session 4: on SIGCONT it catches up in one burst, sitl_plant/clock.py,
and the ground station answers the burst's states as they come.) That iteration must not be learned
from but flown again (it stops at once, runner.py); the run ends normally, ``reflights`` is in
the report and the memory holds the completed iterations only. The real-time true error (the plant's
ground truth) agrees with the measured one.

About 25 s of wall time (two 5 s take-offs and the re-flight, in real time, plus start-up).
"""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest
from gcs_process import free_udp_port, gcs_command, start_plant, stop

pytestmark = pytest.mark.timeout(120)
STALL_S = 0.4
STALL_AT_S = 2.5            # into iteration 2 (a 5 s take-off)


def test_a_stalled_iteration_is_flown_again_and_not_learned_from(tmp_path: Path) -> None:
    port = free_udp_port()
    report = tmp_path / "run.json"
    plant = start_plant(port, ["--clock", "realtime", "--disturbance", "repetitive"], max_wall_s=110)
    lines: list[str] = []
    stalled = threading.Event()
    try:
        gcs = subprocess.Popen(gcs_command(port, ["--mission", "takeoff", "--law", "spd", "--iterations", "2",
                                                  "--json", str(report)]),
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        timer: threading.Timer | None = None

        def stall() -> None:
            os.kill(gcs.pid, signal.SIGSTOP)
            try:
                time.sleep(STALL_S)
            finally:
                os.kill(gcs.pid, signal.SIGCONT)
            stalled.set()

        try:
            assert gcs.stdout is not None
            for line in gcs.stdout:                   # ends when fly exits (bounded by the timeout mark)
                lines.append(line)
                if timer is None and re.search(r"iter\s+1\b", line):
                    timer = threading.Timer(STALL_AT_S, stall)
                    timer.start()
            rc = gcs.wait(timeout=30)
        finally:
            if timer is not None:
                timer.join(timeout=STALL_AT_S + STALL_S + 5)
            stop(gcs)
    finally:
        stop(plant)
    out = "".join(lines)
    assert stalled.is_set(), out
    assert rc == 0, out
    data = json.loads(report.read_text())
    assert data["exit_status"] == 0 and data["reason"] == "completed"
    assert data["reflights"] == 1, out
    assert re.search(r"iteration 2 not learned from, flown again: a setpoint went out (\d+) ms behind", out), out
    behind_ms = int(re.search(r"went out (\d+) ms behind", out).group(1))  # type: ignore[union-attr]
    assert 200 < behind_ms < 1000, behind_ms
    # the memory is the completed iterations': two, numbered 1 and 2, neither aborted; the stalled
    # flight left no record and did not advance the memory
    assert [it["k"] for it in data["iterations"]] == [1, 2]
    assert not any(it["aborted"] for it in data["iterations"])
    assert data["completed_iterations"] == 2 and data["memory_k"] == 2
    assert "iterations flown again (a setpoint more than 200 ms behind the vehicle's clock): 1" in out
    # the re-flown iteration 2 learned from iteration 1's table, as an unstalled one does: below 1 cm
    errors = [max(it["e_x_m"], it["e_y_m"], it["e_z_m"]) for it in data["iterations"]]
    assert errors[1] < 0.25 * errors[0], errors
    # in real time the true error is taken from sample 0's own stamp (the stepper's anchor, a period or more
    # after the reset's t = 0): it agrees with the measured one (before: off by one period, 37 mm at the
    # take-off's 3.75 m/s against 0.79 mm measured)
    for it, measured in zip(data["iterations"], errors, strict=True):
        assert it["true_max_position_error_m"] == pytest.approx(measured, rel=0.05), (it, measured)
