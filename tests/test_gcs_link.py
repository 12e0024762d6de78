"""The ground station's MAVLink link under faults, over real UDP loopback.

A relay thread sits between the plant and ``ilc-gcs fly`` and drops (or corrupts) exactly one
chosen datagram: lockstep must survive a lost telemetry datagram and a lost setpoint with the
same result as an undisturbed run (lockstep is deterministic), a NaN in the telemetry must abort
the iteration with a clear reason, and any failure mid-run must leave the vehicle landed. Units:
StateAssembler with real pymavlink messages (packed and decoded), StatusLog, RealtimeStepper's
position-lag warning.
"""
from __future__ import annotations

import json
import math
import subprocess
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pytest
from gcs_process import gcs_command, start_plant, stop
from plant_process import free_udp_port, mavlink, mavutil
from udp_relay import UdpRelay

from ilc_gcs.link import LinkOptions, RealtimeStepper, StateAssembler, StatusLog, TelemetryError, VehicleLink
from protocol import mavlink_profile as prof

pytestmark = pytest.mark.timeout(120)
PLANT = ["--autopilot", "px4", "--clock", "lockstep", "--disturbance", "repetitive"]
FIRST_ITERATION_RESET = 2        # start() resets once, then every iteration begins with its own reset
WALL_FIELDS = ("wall_time_s", "speed_ratio", "connect")


# ----- the relay -----
class Fault:
    """Decides, per datagram, what the relay forwards; watches the plant's iteration-reset ACKs."""

    def __init__(self, at_reset: int) -> None:
        self.at_reset = at_reset
        self.resets = 0
        self.t0_ms: int | None = None
        self.hits = 0

    def watch(self, direction: str, msgs: list[Any]) -> None:
        if direction != "to_gcs":
            return
        for m in msgs:
            if m.get_type() == "COMMAND_ACK" and m.command == prof.CMD_ITERATION_RESET \
                    and m.result == mavlink.MAV_RESULT_ACCEPTED:
                self.resets += 1
                if self.resets == self.at_reset:
                    self.t0_ms = int(m.result_param2)

    def apply(self, direction: str, data: bytes, msgs: list[Any]) -> bytes | None:
        """The bytes to forward, or None to drop."""
        return data


def _stamped(msgs: list[Any], kind: str, time_boot_ms: int) -> Any:
    return next((m for m in msgs if m.get_type() == kind and int(m.time_boot_ms) == time_boot_ms), None)


class DropTelemetry(Fault):
    """Drop the plant's step datagram carrying LOCAL_POSITION_NED at t0 + offset_ms (once)."""

    def __init__(self, at_reset: int, offset_ms: int) -> None:
        super().__init__(at_reset)
        self.offset_ms = offset_ms

    def apply(self, direction: str, data: bytes, msgs: list[Any]) -> bytes | None:
        if direction == "to_gcs" and self.t0_ms is not None and not self.hits \
                and _stamped(msgs, "LOCAL_POSITION_NED", self.t0_ms + self.offset_ms) is not None:
            self.hits += 1
            return None
        return data


class DropSetpoint(Fault):
    """Drop the nth SET_ATTITUDE_TARGET the GCS sends after the reset (once)."""

    def __init__(self, at_reset: int, nth: int) -> None:
        super().__init__(at_reset)
        self.nth = nth
        self.seen = 0

    def apply(self, direction: str, data: bytes, msgs: list[Any]) -> bytes | None:
        if direction == "to_plant" and self.t0_ms is not None \
                and any(m.get_type() == "SET_ATTITUDE_TARGET" for m in msgs):
            self.seen += 1
            if self.seen == self.nth and not self.hits:
                self.hits += 1
                return None
        return data


class NanVelocity(Fault):
    """Rewrite LOCAL_POSITION_NED.vx to NaN in the datagram stamped t0 + offset_ms (once), as a
    faulty vehicle would send it; the packet is re-packed with its own header (seq, ids)."""

    def __init__(self, at_reset: int, offset_ms: int) -> None:
        super().__init__(at_reset)
        self.offset_ms = offset_ms

    def apply(self, direction: str, data: bytes, msgs: list[Any]) -> bytes | None:
        if direction != "to_gcs" or self.t0_ms is None or self.hits:
            return data
        target = _stamped(msgs, "LOCAL_POSITION_NED", self.t0_ms + self.offset_ms)
        if target is None:
            return data
        self.hits += 1
        target.vx = float("nan")
        out = b""
        for m in msgs:
            mav = mavlink.MAVLink(None, srcSystem=m.get_srcSystem(), srcComponent=m.get_srcComponent())
            mav.seq = m.get_seq()
            out += m.pack(mav)
        return out


class FaultPolicy:
    """A Fault as a udp_relay policy: every datagram parsed, watched, and passed on as the fault says."""

    def __init__(self, fault: Fault) -> None:
        self.fault = fault

    def route(self, direction: str, data: bytes) -> list[tuple[float, bytes]]:
        msgs = [m for m in (mavlink.MAVLink(None).parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]
        self.fault.watch(direction, msgs)
        out = self.fault.apply(direction, data, msgs)
        return [] if out is None else [(0.0, out)]


# ----- running plant + GCS -----
def plant_armed_and_mode(side_port: int, timeout_s: float = 10.0) -> tuple[bool, int]:
    """(armed, custom_mode) from the plant's heartbeat, as a second GCS on its side link."""
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{side_port}", source_system=250)
    try:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.3)
            if hb is not None and hb.get_srcSystem() == 1:
                return bool(hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED), int(hb.custom_mode)
        raise TimeoutError("no HEARTBEAT from the plant on its side link")
    finally:
        conn.close()


def fly_through(tmp_path: Path, fault: Fault | None, gcs_args: list[str], side_port: int | None = None,
                after: Callable[[], Any] | None = None) -> tuple[subprocess.CompletedProcess[str], Any]:
    """Plant -> (relay with ``fault``) -> GCS; returns the GCS's result and ``after()`` run before the plant stops."""
    gcs_port = free_udp_port()
    relay = UdpRelay(gcs_port, FaultPolicy(fault)) if fault is not None else None
    if relay is not None:
        relay.start()
    side = ["--out", f"udpin:127.0.0.1:{side_port}"] if side_port is not None else []
    plant = start_plant(relay.port if relay is not None else gcs_port, [*PLANT, *side])
    try:
        proc = subprocess.run(gcs_command(gcs_port, gcs_args), capture_output=True, text=True, timeout=90)
        extra = after() if after is not None else None
    finally:
        stop(plant)
        if relay is not None:
            relay.close()
    return proc, extra


def comparable(report: Path, memory: Path) -> tuple[dict[str, Any], np.ndarray]:
    """The run report without its wall-clock figures, and the learned table."""
    rep = json.loads(report.read_text())
    for key in WALL_FIELDS:
        rep.pop(key)
    for it in rep["iterations"]:
        it.pop("wall_time_s")
    return rep, np.load(memory)["u"]


def takeoff_args(out: Path, iterations: int = 2) -> list[str]:
    return ["--mission", "takeoff", "--law", "spd", "--iterations", str(iterations), "--json", str(out / "run.json"),
            "--memory-out", str(out / "memory.npz")]


@pytest.fixture(scope="module")
def undisturbed(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, Any], np.ndarray]:
    out = tmp_path_factory.mktemp("undisturbed")
    proc, _ = fly_through(out, None, takeoff_args(out))
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    return comparable(out / "run.json", out / "memory.npz")


@pytest.mark.parametrize("make_fault", [lambda: DropTelemetry(FIRST_ITERATION_RESET, 1000),
                                        lambda: DropSetpoint(FIRST_ITERATION_RESET, 100)],
                         ids=["telemetry-datagram-lost", "setpoint-datagram-lost"])
def test_lockstep_survives_one_lost_datagram_with_the_same_result(
        tmp_path: Path, undisturbed: tuple[dict[str, Any], np.ndarray], make_fault: Callable[[], Fault]) -> None:
    fault = make_fault()
    proc, _ = fly_through(tmp_path, fault, takeoff_args(tmp_path))
    assert fault.hits == 1                       # exactly one datagram was lost, mid-iteration 1
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    rep, u = comparable(tmp_path / "run.json", tmp_path / "memory.npz")
    want_rep, want_u = undisturbed
    assert rep["completed_iterations"] == 2
    assert rep == want_rep                       # every summary figure identical: no double step, no skipped one
    np.testing.assert_array_equal(u, want_u)


def test_nan_velocity_aborts_the_iteration_with_a_clear_reason(tmp_path: Path) -> None:
    fault = NanVelocity(FIRST_ITERATION_RESET, 1000)
    side = free_udp_port()
    proc, (armed, mode) = fly_through(tmp_path, fault, takeoff_args(tmp_path), side, lambda: plant_armed_and_mode(side))
    assert fault.hits == 1
    assert proc.returncode == 1, proc.stdout[-2000:] + proc.stderr[-2000:]
    rep = json.loads((tmp_path / "run.json").read_text())
    assert [it["aborted"] for it in rep["iterations"]] == [True]
    note = rep["iterations"][0]["note"]
    assert "non-finite telemetry" in note and "LOCAL_POSITION_NED.vx=nan" in note
    assert 0.9 < rep["iterations"][0]["sim_time_s"] < 1.1      # aborted at the corrupted sample (t = 1 s)
    assert rep["completed_iterations"] == 0
    assert not armed and mode == prof.PX4_CUSTOM_MODE_LAND     # hovered, then landed


def test_memory_out_write_failure_lands_the_vehicle(tmp_path: Path) -> None:
    memory = tmp_path / "memory.npz"
    memory.mkdir()                              # a directory: saving after iteration 1 fails (IsADirectoryError)
    side = free_udp_port()
    args = ["--mission", "takeoff", "--iterations", "3", "--memory-out", str(memory)]
    proc, (armed, mode) = fly_through(tmp_path, None, args, side, lambda: plant_armed_and_mode(side))
    assert proc.returncode != 0
    assert "run aborted: iteration 1 could not be saved" in proc.stdout, proc.stdout[-2000:]
    assert str(memory) in proc.stdout
    assert "iter   2" not in proc.stdout         # the run ended there
    assert "Landed, disarmed" in proc.stdout
    assert not armed and mode == prof.PX4_CUSTOM_MODE_LAND


def test_unexpected_exception_in_the_runner_lands_the_vehicle_then_propagates() -> None:
    from ilc_gcs.fly.mission import place_mission
    from ilc_gcs.fly.runner import FlyRunner, SafetyOptions
    from ilc_gcs.learning.quad_learner import LearnerConfig, QuadLearner
    from ilc_gcs.missions import get_mission, sample_on_grid
    from ilc_gcs.vehicles import SettleCriterion, select_profile

    port = free_udp_port()
    plant = start_plant(port, PLANT)
    lines: list[str] = []

    def broken_sink(k: int, memory: Any, outcome: Any) -> None:
        raise RuntimeError(f"sink bug at iteration {k}")
    try:
        with VehicleLink(LinkOptions(connect=f"udpin:127.0.0.1:{port}", heartbeat_timeout_s=30)) as link:
            link.connect()
            profile = select_profile(link, "auto", SettleCriterion())
            profile.prepare(link, 100.0)
            traj = place_mission(get_mission("takeoff"), "auto", 0.01)
            cfg = LearnerConfig(law="spd", max_specific_thrust_m_s2=profile.thrust.max_specific_thrust_m_s2)
            learner = QuadLearner(traj, cfg)
            runner = FlyRunner(link, profile, learner, traj.initial_pos_m, sample_on_grid(traj, cfg.dt_s).pos_m,
                               100.0, cfg.yaw_rad, SafetyOptions(), broken_sink, lines.append, label="takeoff")
            with pytest.raises(RuntimeError, match="sink bug at iteration 1"):
                runner.run(3, prepared=True)
            link.wait_for(lambda: not link.armed and link.custom_mode == prof.PX4_CUSTOM_MODE_LAND, 5.0,
                          "the plant disarmed in LAND")
    finally:
        stop(plant)
    assert any("unexpected RuntimeError: sink bug at iteration 1; stopping the vehicle" in s for s in lines), lines
    assert not any("iter   " in s for s in lines)


# ----- units: real pymavlink messages, packed and decoded -----
def _decoded(msg: Any) -> Any:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    (out,) = mavlink.MAVLink(None).parse_buffer(msg.pack(mav))
    return out


def _attitude(t_ms: int, **over: float) -> Any:
    f = {"roll": 0.1, "pitch": -0.2, "yaw": 0.3, "rollspeed": 0.01, "pitchspeed": 0.02, "yawspeed": 0.03, **over}
    return _decoded(mavlink.MAVLink_attitude_message(t_ms, f["roll"], f["pitch"], f["yaw"], f["rollspeed"],
                                                     f["pitchspeed"], f["yawspeed"]))


def _position(t_ms: int, **over: float) -> Any:
    f = {"x": 1.0, "y": 2.0, "z": -3.0, "vx": 0.5, "vy": -0.5, "vz": 0.25, **over}
    return _decoded(mavlink.MAVLink_local_position_ned_message(t_ms, f["x"], f["y"], f["z"], f["vx"], f["vy"], f["vz"]))


@pytest.mark.parametrize("kind, field, value", [
    ("position", "vx", math.nan), ("position", "z", math.inf), ("attitude", "roll", math.nan),
    ("attitude", "yawspeed", -math.inf)])
def test_state_rejects_non_finite_fields(kind: str, field: str, value: float) -> None:
    st = StateAssembler()
    st.feed(_attitude(1000, **({field: value} if kind == "attitude" else {})))
    st.feed(_position(1000, **({field: value} if kind == "position" else {})))
    name = "ATTITUDE" if kind == "attitude" else "LOCAL_POSITION_NED"
    with pytest.raises(TelemetryError, match=rf"non-finite telemetry at boot time 1000 ms: {name}\.{field}="):
        st.state()
    st.feed(_attitude(1010))
    st.feed(_position(1010))
    assert st.state().north_m == 1.0                 # the next finite pair is usable again


def test_state_is_stamped_with_the_older_message() -> None:
    st = StateAssembler()
    st.t0_ms = 500
    st.feed(_attitude(1033))
    st.feed(_position(1000))
    s = st.state()
    assert s.t_s == pytest.approx(0.5)              # the position's time, not the attitude's 0.533 s
    assert st.position_lag_ms() == 33
    assert (s.north_m, s.vn_m_s, s.roll_rad) == pytest.approx((1.0, 0.5, 0.1))
    st.feed(_position(1043))
    assert st.position_lag_ms() == -10 and st.state().t_s == pytest.approx(0.533)


def test_realtime_stepper_warns_once_about_a_stale_position() -> None:
    warnings: list[str] = []
    with VehicleLink(LinkOptions(connect=f"udpin:127.0.0.1:{free_udp_port()}"), on_warning=warnings.append) as link:
        stepper = RealtimeStepper(link, 100.0)
        link.state.feed(_attitude(1005))
        link.state.feed(_position(1000))
        stepper.current()                          # 5 ms: within one 10 ms period
        assert warnings == []
        link.state.feed(_attitude(1033))
        stepper.current()
        link.state.feed(_attitude(1050))
        stepper.current()
    assert len(warnings) == 1
    assert "LOCAL_POSITION_NED is 33 ms older than ATTITUDE" in warnings[0] and "10 ms" in warnings[0]


def test_status_log_is_bounded_and_keeps_marks_working() -> None:
    log = StatusLog(4)
    for i in range(3):
        log.append((float(i), f"t{i}"))
    mark = len(log)
    for i in range(3, 10):
        log.append((float(i), f"t{i}"))
    assert len(log) == 10 and [t for _, t in log] == ["t6", "t7", "t8", "t9"]      # only 4 kept
    assert [t for _, t in log[mark:]] == ["t6", "t7", "t8", "t9"]                   # since the mark, what is kept
    assert [t for _, t in log[8:]] == ["t8", "t9"] and log[-1][1] == "t9" and log[7][1] == "t7"
    with pytest.raises(IndexError):
        log[2]
    with VehicleLink(LinkOptions(connect=f"udpin:127.0.0.1:{free_udp_port()}")) as link:
        assert isinstance(link.statustexts, StatusLog)
        assert link.acks.maxlen is not None
