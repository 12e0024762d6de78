"""The PX4 and ArduPilot vehicle profiles against sitl-plant in real time (no reset command, no lockstep).

Two real processes over UDP loopback; the GCS's tlog (both directions) is the witness for what
went over the wire. A 2 s hop (1 m up) keeps the file short. Disturbance off.
"""
from __future__ import annotations

from itertools import pairwise
from pathlib import Path
from typing import Any

import pytest
from gcs_process import GcsRun, max_errors, read_report

from protocol import mavlink_profile as prof

pytestmark = pytest.mark.timeout(150)
ARMED = 128                       # MAV_MODE_FLAG_SAFETY_ARMED
HOP_TOML = 'name = "hop"\n[[segment]]\nduration_s = 2.0\nfrom = [0.0, 0.0, 0.0]\nto = [0.0, 0.0, 1.0]\n'
START_DOWN_M, TOP_DOWN_M = -2.0, -3.0          # the hop placed 2 m above the ground (origin "auto")
SETTLE_TOL_M = 0.003                            # SettleCriterion's default position tolerance


def _messages(tlog: Path) -> list[Any]:
    from pymavlink import mavutil
    log = mavutil.mavlink_connection(str(tlog))
    out = []
    for _ in range(5_000_000):
        m = log.recv_match()
        if m is None:
            break
        out.append(m)
    log.close()
    return out


def _fly(tmp_path: Path, autopilot: str, iterations: int,
         mission_toml: str = HOP_TOML) -> tuple[dict, str, str, list[Any]]:
    mission = tmp_path / "hop.toml"
    mission.write_text(mission_toml)
    report, tlog = tmp_path / "run.json", tmp_path / "gcs.tlog"
    args = ["--vehicle", autopilot, "--mission", str(mission), "--iterations", str(iterations),
            "--json", str(report), "--tlog", str(tlog)]
    with GcsRun(["--autopilot", autopilot, "--disturbance", "none"], args, timeout_s=130.0) as run:
        rc, out, err = run.run()
    assert rc == 0, f"ilc-gcs failed ({rc}):\n{out}\n{err}"
    return read_report(report), out, err, _messages(tlog)


def _vehicle_heartbeats(msgs: list[Any]) -> list[Any]:
    return [m for m in msgs if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1]


def _returns_to_start(msgs: list[Any]) -> int:
    """How often LOCAL_POSITION_NED went from the top of the hop back to rest within the settle
    tolerance of the start (one per fly-back)."""
    count, at_top = 0, False
    for m in msgs:
        if m.get_type() != "LOCAL_POSITION_NED":
            continue
        if m.z < TOP_DOWN_M + 0.05:
            at_top = True
        elif at_top and abs(m.z - START_DOWN_M) <= SETTLE_TOL_M and abs(m.vz) <= 0.01:
            count, at_top = count + 1, False
    return count


def test_px4_profile_streams_arms_offboard_settles_and_learns(tmp_path: Path) -> None:
    report, out, _, msgs = _fly(tmp_path, "px4", 4)
    assert report["vehicle"] == "px4" and report["lockstep"] is False
    assert "vehicle profile px4" in out

    # setpoints were streaming (>= 2 Hz for over a second) before the arming command
    arm_t = next(m._timestamp for m in msgs if m.get_type() == "COMMAND_LONG"
                 and m.command == 400 and m.param1 == 1.0)
    before = [m._timestamp for m in msgs if m.get_type() == "SET_ATTITUDE_TARGET" and m._timestamp < arm_t]
    assert before and arm_t - before[0] > 1.0
    assert len([t for t in before if t > arm_t - 1.0]) >= 50           # 100 Hz, not a trickle
    # OFFBOARD entered, armed, and reported by the vehicle's own heartbeat
    hbs = _vehicle_heartbeats(msgs)
    offboard = [m for m in hbs if m.custom_mode == prof.PX4_CUSTOM_MODE_OFFBOARD and m.base_mode & ARMED]
    assert offboard and offboard[0]._timestamp > arm_t
    assert not any(m.custom_mode == prof.PX4_CUSTOM_MODE_OFFBOARD for m in hbs if m._timestamp < arm_t)

    # between iterations the vehicle flew back down and settled at the start (3 fly-backs for 4 runs)
    assert _returns_to_start(msgs) >= 3

    e = max_errors(report)
    assert len(e) == 4 and not any(it["aborted"] for it in report["iterations"])
    assert e[0] > 3e-3                                  # iteration 1 is feedback only
    assert e[2] < 0.5 * e[0]                            # learning, not just the settle
    assert e[3] <= max(1.5 * e[2], SETTLE_TOL_M + 5e-4)  # and no growth (floor: the settled start)


def test_ardupilot_profile_thrust_option_guided_nogps_hover_and_flies(tmp_path: Path) -> None:
    report, out, err, msgs = _fly(tmp_path, "ardupilot", 2)
    assert report["vehicle"] == "ardupilot"

    # GUID_OPTIONS bit 3 set by the GCS, and read back from the vehicle with the bit set
    sets = [m for m in msgs if m.get_type() == "PARAM_SET" and m.param_id == prof.PARAM_GUID_OPTIONS]
    assert sets and int(sets[0].param_value) & prof.GUID_OPTIONS_THRUST_AS_THRUST
    echoes = [m for m in msgs if m.get_type() == "PARAM_VALUE" and m.param_id == prof.PARAM_GUID_OPTIONS
              and m._timestamp >= sets[0]._timestamp]
    assert echoes and all(int(m.param_value) & prof.GUID_OPTIONS_THRUST_AS_THRUST for m in echoes)
    # MOT_THST_HOVER asked for and answered; the GCS uses the answer
    hover_name = prof.HOVER_THRUST_PARAM["ardupilot"]
    assert any(m.get_type() == "PARAM_REQUEST_READ" and m.param_id == hover_name for m in msgs)
    hover = [m.param_value for m in msgs if m.get_type() == "PARAM_VALUE" and m.param_id == hover_name]
    assert hover and f"hover thrust {hover[-1]:.4f}" in out
    # GUIDED_NOGPS (custom mode 20) entered and armed, in the vehicle's heartbeat
    hbs = _vehicle_heartbeats(msgs)
    assert any(m.custom_mode == prof.COPTER_MODE_GUIDED_NOGPS and m.base_mode & ARMED for m in hbs)
    # "ArduPilot Ready": waited for if the vehicle sends it; joining late (no text) is normal, not warned about
    assert "ArduPilot Ready" not in err
    # GUID_TIMEOUT 0.2 s set and read back ([safety] vehicle_setpoint_timeout_s): a stalled ground station
    # leaves the vehicle levelled and holding its height after 0.2 s, not on the last thrust and body rates
    timeouts = [m.param_value for m in msgs if m.get_type() == "PARAM_VALUE" and m.param_id == prof.PARAM_GUID_TIMEOUT]
    assert timeouts and abs(timeouts[-1] - 0.2) < 1e-6 and "setpoint-loss timeout: GUID_TIMEOUT 0.2 s" in out

    e = max_errors(report)
    assert len(e) == 2 and not any(it["aborted"] for it in report["iterations"])
    assert e[1] < e[0]


def test_iteration_end_repeats_the_last_target_without_body_rates(tmp_path: Path) -> None:
    """When an iteration's stream ends, its last target goes out again at once with zero body rates: ArduCopter
    rotates its attitude target at the last setpoint's body rates until the next setpoint, and the end-of-iteration
    work pauses the stream for 0.4-1 s (its roll ramped to 46.8 deg at x1, 70.8 deg at x5: docs/real_autopilots.md).
    A 1 m diagonal move, so that the learner's last setpoint has body rates."""
    diagonal = 'name = "hop"\n[[segment]]\nduration_s = 2.0\nfrom = [0.0, 0.0, 0.0]\nto = [1.0, 1.0, 0.0]\n'
    _, _, _, msgs = _fly(tmp_path, "ardupilot", 2, diagonal)
    # a target with body rates, then the same attitude and thrust with zero rates (a hold's own commands change)
    sent = [m for m in msgs if m.get_type() == "SET_ATTITUDE_TARGET"]
    held = [b for a, b in pairwise(sent) if list(a.q) == list(b.q) and a.thrust == b.thrust and b.type_mask == 0
            and (a.body_roll_rate, a.body_pitch_rate) != (0.0, 0.0)
            and (b.body_roll_rate, b.body_pitch_rate, b.body_yaw_rate) == (0.0, 0.0, 0.0)]
    assert len(held) == 2, f"{len(held)} rate-free repeats of an iteration's last target (2 iterations)"


def test_plant_profile_in_real_time_learns_as_in_lockstep(tmp_path: Path) -> None:
    """Our plant in real time (not lockstep): the reset command, then the vehicle-clocked stepper
    pairs sample n with the plant's state at t0 + n T, so the hop learns as in lockstep: 10.4 mm, then
    0.28 mm. Below that the plant applies each setpoint when it arrives, so a busy machine's latency
    jitter is a non-repeating error: quiet, iteration 3 flies 0.017 mm; with two CPU hogs 0.28-0.30 mm
    (1 of 3 runs above iteration 2's), never back near iteration 1's."""
    mission = tmp_path / "hop.toml"
    mission.write_text(HOP_TOML)
    report = tmp_path / "run.json"
    with GcsRun(["--autopilot", "px4"], ["--mission", str(mission), "--vehicle", "plant", "--iterations", "3",
                                        "--json", str(report)], timeout_s=90) as run:
        rc, out, err = run.run()
    assert rc == 0, (out[-2000:], err[-2000:])
    e = max_errors(read_report(report))
    assert read_report(report)["lockstep"] is False
    assert e[1] < 0.1 * e[0] and e[2] < 0.1 * e[0], (e, out[-1500:])
