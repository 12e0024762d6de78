"""Flying through a bad link (issue 10, link part): a UDP relay between the plant and ``ilc-gcs fly``.

- Lossy, lockstep: 10 % of the datagrams dropped, 5 % duplicated, 5 % reordered, both directions,
  seeded. The ground station connects and flies 9 take-off iterations with eq. 5.2 on; lockstep is
  deterministic, so the table must be the clean run's to the last digit: no step stalled for
  good, none was taken twice. The default heartbeat rule (lost after 5 s) holds; requests get 8
  tries instead of 5, so that the run cannot fail by chance (docs/links.md).
- Delayed, real time: the px4 profile against ``sitl-plant --autopilot px4 --clock realtime``
  through 20 ms one-way latency with 5 ms jitter: below 5 mm by iteration 5, no growth to 15. About 7 min
  of real time, so opt-in (``MAVILC_LINK_REALTIME=1``); its cheap parts are tests/test_periodic.py and
  tests/test_reordered_sample.py.
"""
from __future__ import annotations

import json
import os
import re
import subprocess
from pathlib import Path
from typing import Any

import pytest
from gcs_process import gcs_command, max_errors, start_plant, stop
from plant_process import free_udp_port
from udp_relay import LinkFaults, LossyPolicy, UdpRelay

LOCKSTEP = ["--autopilot", "px4", "--clock", "lockstep", "--disturbance", "repetitive"]
LOSSY = LinkFaults(drop=0.10, duplicate=0.05, reorder=0.05)
DELAYED = LinkFaults(latency_s=0.020, jitter_s=0.005)
LOSSY_LINK_TOML = "[link]\nrequest_tries = 8\n"
REALTIME = os.environ.get("MAVILC_LINK_REALTIME") == "1"


def _fly(tmp: Path, plant_args: list[str], gcs_args: list[str], faults: LinkFaults | None, seed: int,
         timeout_s: float) -> tuple[subprocess.CompletedProcess[str], dict[str, int]]:
    gcs_port = free_udp_port()
    policy = LossyPolicy(faults, seed) if faults is not None else None
    relay = UdpRelay(gcs_port, policy) if policy is not None else None
    if relay is not None:
        relay.start()
    plant = start_plant(relay.port if relay is not None else gcs_port, plant_args, max_wall_s=timeout_s + 30)
    try:
        proc = subprocess.run(gcs_command(gcs_port, [*gcs_args, "--json", str(tmp / "run.json")]),
                              capture_output=True, text=True, timeout=timeout_s)
    finally:
        stop(plant)
        if relay is not None:
            relay.close()
    return proc, ({**relay.counts, **policy.counts} if relay is not None and policy is not None else {})


def _table(stdout: str) -> list[str]:
    lines = stdout.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("k ") and "|e_x| (m)" in line)
    end = next(i for i in range(start, len(lines)) if lines[i].startswith("simulated"))
    return lines[start:end]


OBSERVED = ("true_max_position_error_m", "saturated_fraction")   # sampled through the link (report/observers.py)


def _report(path: Path) -> dict[str, Any]:
    """The run report without wall-clock figures and without what is observed through the link: the
    ground truth and actuator outputs are samples, and a lossy link loses some of them."""
    rep = json.loads(path.read_text())
    for key in ("wall_time_s", "speed_ratio", "connect"):
        rep.pop(key)
    for it in rep["iterations"]:
        it.pop("wall_time_s")
        for key in OBSERVED:
            it.pop(key, None)
    return rep


def _true_errors(path: Path) -> list[float]:
    return [it["true_max_position_error_m"] for it in json.loads(path.read_text())["iterations"]]


@pytest.mark.timeout(400)
def test_lockstep_through_a_lossy_link_flies_the_clean_table(tmp_path: Path) -> None:
    config = tmp_path / "lossy.toml"
    config.write_text(LOSSY_LINK_TOML)
    args = ["--mission", "takeoff", "--law", "spd", "--iterations", "9", "--config", str(config)]
    (tmp_path / "clean").mkdir()
    (tmp_path / "lossy").mkdir()
    clean, _ = _fly(tmp_path / "clean", LOCKSTEP, args, None, 0, 120)
    assert clean.returncode == 0, clean.stdout[-2000:] + clean.stderr[-2000:]
    lossy, counts = _fly(tmp_path / "lossy", LOCKSTEP, args, LOSSY, 11, 300)
    assert lossy.returncode == 0, lossy.stdout[-2000:] + lossy.stderr[-2000:] + str(counts)
    assert counts["dropped"] > 0.05 * counts["received"]          # the link really was that bad
    assert counts["duplicated"] > 0 and counts["reordered"] > 0
    errors = max_errors(json.loads((tmp_path / "lossy" / "run.json").read_text()))
    assert len(errors) == 9 and errors[6] < 1e-3
    assert _table(lossy.stdout) == _table(clean.stdout)            # no stall, no double step: the same run
    assert _report(tmp_path / "lossy" / "run.json") == _report(tmp_path / "clean" / "run.json")
    # the same flight, its ground truth seen through the lossy link: the max over the samples that
    # arrived is at most the clean run's max over all of them
    clean_true = _true_errors(tmp_path / "clean" / "run.json")
    assert all(e is not None for e in clean_true)
    for lossy_e, clean_e in zip(_true_errors(tmp_path / "lossy" / "run.json"), clean_true, strict=True):
        assert lossy_e is None or lossy_e <= clean_e * (1 + 1e-12)      # None: no ground truth got through


@pytest.mark.timeout(900)
@pytest.mark.skipif(not REALTIME, reason="15 real-time iterations, about 7 min: opt-in MAVILC_LINK_REALTIME=1 "
                    "(figures in docs/gcs_gains.md)")
def test_px4_profile_in_real_time_through_a_delayed_link_learns_without_growth(tmp_path: Path) -> None:
    proc, counts = _fly(tmp_path, ["--autopilot", "px4", "--clock", "realtime", "--disturbance", "repetitive"],
                        ["--mission", "takeoff", "--law", "spd", "--vehicle", "px4", "--iterations", "15"],
                        DELAYED, 5, 840)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert counts["dropped"] == 0 and counts["sent"] > 1000
    errors = max_errors(json.loads((tmp_path / "run.json").read_text()))
    assert len(errors) == 15
    assert errors[4] < 5e-3, errors                               # below 5 mm by iteration 5
    assert max(errors[5:]) <= 1.25 * max(errors[2:5]), errors     # no growth to iteration 15
    assert re.search(r"iter\s+15", proc.stdout)
