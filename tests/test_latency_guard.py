"""The z loop's latency budget (docs/real_autopilots.md, "A latency held"): an iteration whose setpoints
went out, on average over 0.5 s, further behind the vehicle's clock than the z loop stands is stopped
and flown again, not learned from.

The budget (gains.z_delay_budget) is checked against the loop's own frequency response; the rule is
checked with a real fault: ``ilc-gcs fly`` against ``sitl-plant --autopilot ardupilot --speed 2`` in real
time, throttled from arming until its first iteration is stopped, stopped 60 ms in every 90 (a
ground station that keeps losing the CPU in bursts, as beside CI's other xdist worker). The vehicle then
runs up to about 130 ms ahead of a setpoint, under max_behind_s (0.2 s), and about 60 ms on average,
over the budget (43 ms). About 25 s of wall time. The throttle goes on until that stop is said: in a fresh-clone
CI run (session 7) a single setpoint 210 ms late came first, was flown again, and ended the throttle too early.
"""
from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from gcs_process import free_udp_port, gcs_command, start_plant, stop

from ilc_gcs.config import GcsConfig
from ilc_gcs.fly.runner import SafetyOptions
from ilc_gcs.fly.tuning import Z_LATENCY_MARGIN_DEG, profile_safety
from ilc_gcs.learning.learner_config import LearnerConfig
from ilc_gcs.vehicles.gains import z_delay_budget

STOP_S, RUN_S = 0.06, 0.03     # stopped this long, then running this long
THROTTLE_FOR_S = 30.0        # at most, from just before arming until the held-latency re-flight is said (10 s
                             # ran out before iteration 1 under two CPU hogs, session 9: arming and settling throttled)


@pytest.mark.parametrize(("kp", "kd", "pm_deg"), [(12.0, 3.0, 20.0), (12.0, 3.0, 0.0), (4.0, 1.5, 30.0)])
def test_z_budget_leaves_the_stated_phase_margin(kp: float, kd: float, pm_deg: float) -> None:
    """At the returned delay (plus the hold's half period) L(jw) = g (Kd jw + Kp) e^(-jw tau) / (jw)^2 crosses
    1 at the returned frequency with the stated margin; a millisecond more delay leaves less."""
    g, dt = 9.81, 0.01
    b = z_delay_budget(kp, kd, dt, pm_deg, g)
    assert b.delay_s > 0

    def loop(w: float, delay_s: float) -> complex:
        jw = 1j * w
        return complex(g * (kd * jw + kp) * np.exp(-jw * (dt / 2 + delay_s)) / jw ** 2)

    w = np.logspace(-1, 3, 20000)
    mag = np.abs([loop(x, b.delay_s) for x in w])
    wc = float(w[np.argmin(np.abs(mag - 1.0))])
    assert wc == pytest.approx(b.crossover_rad_s, rel=1e-3)
    margin = math.degrees(np.angle(-loop(b.crossover_rad_s, b.delay_s)))     # angle(L) + 180, wrapped
    assert margin == pytest.approx(pm_deg, abs=0.01)
    later = math.degrees(np.angle(-loop(b.crossover_rad_s, b.delay_s + 1e-3)))
    assert later < pm_deg - 0.1


def test_ardupilot_profile_takes_the_budget_unless_the_config_sets_it() -> None:
    said: list[str] = []
    lcfg = LearnerConfig()
    safety = profile_safety(SafetyOptions(), GcsConfig(), "ardupilot", said.append, lcfg)
    budget = z_delay_budget(lcfg.gains.kp_xyz[2], lcfg.gains.kd_xyz[2], lcfg.dt_s, Z_LATENCY_MARGIN_DEG)
    assert safety.max_mean_behind_s == pytest.approx(budget.delay_s) and 0.02 < budget.delay_s < 0.05
    assert any("max_mean_behind_s = 0.043 s" in s for s in said), said
    cfg = GcsConfig(sections={"safety": {"max_mean_behind_s": 0.15}})
    assert profile_safety(SafetyOptions(max_mean_behind_s=0.15), cfg, "ardupilot", said.append,
                          lcfg).max_mean_behind_s == 0.15
    # our plant (the generic profile) keeps the default, which never fires before max_behind_s
    assert profile_safety(SafetyOptions(), GcsConfig(), "plant", said.append, lcfg).max_mean_behind_s == 0.2


def test_a_held_latency_stops_the_iteration_and_it_is_flown_again(tmp_path: Path) -> None:
    port = free_udp_port()
    report = tmp_path / "run.json"
    plant = start_plant(port, ["--autopilot", "ardupilot", "--clock", "realtime", "--speed", "2"], max_wall_s=110)
    lines: list[str] = []
    throttled, reflown = threading.Event(), threading.Event()
    try:
        gcs = subprocess.Popen(gcs_command(port, ["--vehicle", "ardupilot", "--mission", "takeoff", "--iterations",
                                                  "1", "--json", str(report)]),
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        thread: threading.Thread | None = None

        def throttle() -> None:
            end = time.monotonic() + THROTTLE_FOR_S
            try:
                while time.monotonic() < end and gcs.poll() is None and not reflown.is_set():
                    os.kill(gcs.pid, signal.SIGSTOP)
                    time.sleep(STOP_S)
                    os.kill(gcs.pid, signal.SIGCONT)
                    time.sleep(RUN_S)
            finally:
                if gcs.poll() is None:
                    os.kill(gcs.pid, signal.SIGCONT)
            throttled.set()

        try:
            assert gcs.stdout is not None
            for line in gcs.stdout:                   # ends when fly exits (bounded by the timeout mark)
                lines.append(line)
                if thread is None and line.startswith("safety: max_mean_behind_s"):     # before arming
                    thread = threading.Thread(target=throttle)
                    thread.start()
                # the held-latency stop ends the throttle; a single setpoint more than 200 ms late (the
                # scheduler on a busy CI machine adding to a 60 ms stop) is flown again too, and throttled on
                if "not learned from, flown again: its setpoints went out" in line and "on average" in line:
                    reflown.set()
            rc = gcs.wait(timeout=30)
        finally:
            if thread is not None:
                thread.join(timeout=THROTTLE_FOR_S + 5)
            stop(gcs)
    finally:
        stop(plant)
    out = "".join(lines)
    assert throttled.is_set(), out
    assert "safety: max_mean_behind_s = 0.043 s" in out, out
    assert rc == 0, out
    data = json.loads(report.read_text())
    assert data["exit_status"] == 0 and data["reason"] == "completed", out
    # the throttled flight was stopped for its held latency (not a single late setpoint) and not learned from
    assert data["latency_reflights"] >= 1, out
    assert "iteration 1 not learned from, flown again: its setpoints went out" in out and "on average" in out, out
    flights = data["setpoint_latency_ms"]
    stopped = [f for f in flights if not f["learned"]]
    assert stopped and all(f["worst_mean"] > 43.0 for f in stopped), flights
    # not for one setpoint beyond max_behind_s (200 ms: that rule is "more than", runner._refly_reason); the lag
    # is counted in 10 ms control steps, so a throttled flight on a busy machine may reach 200 ms exactly
    assert any(f["max"] <= 200.0 for f in stopped), flights
    # the memory holds the one completed iteration, flown after the throttle ended, within the budget
    assert [it["k"] for it in data["iterations"]] == [1] and data["memory_k"] == 1
    assert flights[-1]["learned"] and flights[-1]["worst_mean"] <= 43.0, flights
