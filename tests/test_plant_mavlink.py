"""The plant's MAVLink face, over real UDP to a separate sitl-plant process: identity, arming,
modes per personality, parameters, message intervals, robustness against bad input."""
from __future__ import annotations

import math
import socket
import time
from typing import Any

import pytest
from plant_process import PlantProcess, lockstep_step, mavlink

from protocol import mavlink_profile as prof

pytestmark = pytest.mark.timeout(90)


def _stream_mode(plant: PlantProcess, seconds: float, thrust: float = 0.0) -> None:
    """Stream level setpoints at 50 Hz (wall) for a while."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        plant.send_attitude(0.0, 0.0, 0.0, thrust)
        time.sleep(0.02)


def test_heartbeat_identity_and_requested_messages() -> None:
    with PlantProcess(["--autopilot", "px4"]) as plant:
        hb = plant.first_heartbeat
        assert hb.type == mavlink.MAV_TYPE_QUADROTOR and hb.autopilot == mavlink.MAV_AUTOPILOT_PX4
        assert hb.custom_mode == prof.PX4_CUSTOM_MODE_HOLD
        assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        # heartbeats are 1 Hz: two consecutive ones 0.7..1.5 s apart
        t0 = time.monotonic()
        assert plant.heartbeat(3.0) is not None
        assert plant.heartbeat(3.0) is not None
        assert 0.7 < time.monotonic() - t0 < 2.6
        ack = plant.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        ver = plant.recv("AUTOPILOT_VERSION", 2.0)
        for cap in (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2, mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET,
                    mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT):
            assert ver.capabilities & cap
        plant.command(mavlink.MAV_CMD_GET_HOME_POSITION)
        home = plant.recv("HOME_POSITION", 2.0)
        assert abs(home.latitude - 473977420) < 2 and abs(home.longitude - 85455940) < 2
        plant.conn.mav.timesync_send(0, 123456789)
        ts = plant.recv("TIMESYNC", 2.0, lambda m: m.ts1 == 123456789)
        assert ts is not None and ts.tc1 > 0
        assert plant.recv("EXTENDED_SYS_STATE", 2.0).landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
        assert plant.recv("BATTERY_STATUS", 3.0).battery_remaining > 90
        # MAVLink 2 framing
        m = plant.recv("ATTITUDE", 2.0)
        assert m.get_msgbuf()[0] == 0xFD
        # unknown command: UNSUPPORTED
        assert plant.command(12345).result == mavlink.MAV_RESULT_UNSUPPORTED


def test_arming_ack_and_refusal_reason() -> None:
    with PlantProcess(["--autopilot", "ardupilot"]) as plant:
        ack = plant.command(mavlink.MAV_CMD_DO_SET_MODE, 1, prof.COPTER_MODE_LAND)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        ack = plant.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack.result == mavlink.MAV_RESULT_DENIED
        assert plant.statustext("Arming denied") is not None
        plant.command(mavlink.MAV_CMD_DO_SET_MODE, 1, prof.COPTER_MODE_GUIDED_NOGPS)
        ack = plant.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        hb = plant.heartbeat(3.0, lambda m: m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        assert hb is not None and hb.custom_mode == prof.COPTER_MODE_GUIDED_NOGPS
        ack = plant.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        assert plant.heartbeat(3.0, lambda m: not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED) is not None


def _set_offboard(plant: PlantProcess) -> Any:
    return plant.command(mavlink.MAV_CMD_DO_SET_MODE, prof.PX4_DO_SET_MODE_BASE, prof.PX4_MAIN_MODE_OFFBOARD)


def _set_hold(plant: PlantProcess) -> Any:
    return plant.command(mavlink.MAV_CMD_DO_SET_MODE, prof.PX4_DO_SET_MODE_BASE, prof.PX4_MAIN_MODE_AUTO,
                         prof.PX4_SUB_MODE_AUTO_LOITER)


def test_px4_offboard_rule_is_px4s_a_setpoint_within_com_of_loss_t() -> None:
    # lockstep: the setpoint's age is simulation time, advanced by setpoints (NaN ones are
    # rejected but still step the clock), so no wall-clock pacing is involved
    nan_q = [math.nan, 0.0, 0.0, 0.0]
    with PlantProcess(["--autopilot", "px4", "--clock", "lockstep"]) as plant:
        assert plant.param(prof.PARAM_OFB_LOSS_S).param_value == 1.0
        assert plant.param(prof.PARAM_OFB_STREAM_S).param_value == 0.0
        assert _set_offboard(plant).result == mavlink.MAV_RESULT_ACCEPTED      # disarmed: any mode
        assert _set_hold(plant).result == mavlink.MAV_RESULT_ACCEPTED
        assert plant.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mavlink.MAV_RESULT_ACCEPTED
        ack = _set_offboard(plant)                                             # armed, never a setpoint
        assert ack.result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        assert plant.statustext("Switching to Offboard is currently not available") is not None
        t_ms, _ = lockstep_step(plant, 0.0, 0.0, 0.0, 0.0, 0)                  # one setpoint, then at once:
        assert _set_offboard(plant).result == mavlink.MAV_RESULT_ACCEPTED
        hb = plant.heartbeat(3.0, lambda m: m.custom_mode == prof.PX4_CUSTOM_MODE_OFFBOARD)
        assert mavlink_mode(hb) == "OFFBOARD"
        assert _set_hold(plant).result == mavlink.MAV_RESULT_ACCEPTED
        for _ in range(90):                                                    # 0.9 s: still present
            t_ms, _ = lockstep_step(plant, 0.0, 0.0, 0.0, 0.0, t_ms, q=nan_q)
        assert _set_offboard(plant).result == mavlink.MAV_RESULT_ACCEPTED
        assert _set_hold(plant).result == mavlink.MAV_RESULT_ACCEPTED
        for _ in range(20):                                                    # 1.1 s: the signal is lost
            t_ms, _ = lockstep_step(plant, 0.0, 0.0, 0.0, 0.0, t_ms, q=nan_q)
        assert _set_offboard(plant).result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED


def test_px4_optional_stream_rule_then_hold() -> None:
    with PlantProcess(["--autopilot", "px4", "--clock", "lockstep",
                       "--param", f"{prof.PARAM_OFB_STREAM_S}=1"]) as plant:
        t_ms, _ = lockstep_step(plant, 0.0, 0.0, 0.0, 0.0, 0)
        ack = _set_offboard(plant)
        assert ack.result == mavlink.MAV_RESULT_DENIED
        assert plant.statustext("no setpoint stream") is not None
        for _ in range(110):
            t_ms, _ = lockstep_step(plant, 0.0, 0.0, 0.0, 0.0, t_ms)
        assert _set_offboard(plant).result == mavlink.MAV_RESULT_ACCEPTED
        hb = plant.heartbeat(3.0, lambda m: m.custom_mode == prof.PX4_CUSTOM_MODE_OFFBOARD)
        assert mavlink_mode(hb) == "OFFBOARD"
        assert _set_hold(plant).result == mavlink.MAV_RESULT_ACCEPTED
        hb = plant.heartbeat(3.0, lambda m: m.custom_mode == prof.PX4_CUSTOM_MODE_HOLD)
        assert mavlink_mode(hb) == "LOITER"   # pymavlink's name for PX4 AUTO.LOITER (QGC: "Hold")
        ack = plant.command(mavlink.MAV_CMD_DO_SET_MODE, prof.PX4_DO_SET_MODE_BASE, 2)   # ALTCTL: not emulated
        assert ack.result == mavlink.MAV_RESULT_DENIED


def mavlink_mode(hb: object) -> str:
    from pymavlink import mavutil
    return mavutil.mode_string_v10(hb)


@pytest.mark.parametrize("autopilot", ["ardupilot", "generic"])
def test_guided_nogps_by_set_mode_and_do_set_mode(autopilot: str) -> None:
    with PlantProcess(["--autopilot", autopilot]) as plant:
        plant.conn.mav.set_mode_send(1, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, prof.COPTER_MODE_GUIDED_NOGPS)
        hb = plant.heartbeat(3.0, lambda m: m.custom_mode == prof.COPTER_MODE_GUIDED_NOGPS)
        assert hb is not None and mavlink_mode(hb) == "GUIDED_NOGPS"
        ack = plant.command(mavlink.MAV_CMD_DO_SET_MODE, 1, prof.COPTER_MODE_LAND)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        hb = plant.heartbeat(3.0, lambda m: m.custom_mode == prof.COPTER_MODE_LAND)
        assert mavlink_mode(hb) == "LAND"
        ack = plant.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 20 if autopilot == "generic" else 99)
        assert ack.result == (mavlink.MAV_RESULT_ACCEPTED if autopilot == "generic" else mavlink.MAV_RESULT_DENIED)


def test_params_list_read_set_and_unknown_refused() -> None:
    with PlantProcess(["--autopilot", "ardupilot"]) as plant:
        plant.drain()
        plant.conn.mav.param_request_list_send(1, 1)
        got: dict[str, tuple[float, int, int]] = {}
        deadline = time.monotonic() + 5
        count = None
        while time.monotonic() < deadline and (count is None or len(got) < count):
            m = plant.recv("PARAM_VALUE", 1.0)
            if m is None:
                break
            got[m.param_id] = (m.param_value, m.param_index, m.param_count)
            count = m.param_count
        assert count is not None and len(got) == count
        assert sorted(v[1] for v in got.values()) == list(range(count))
        for name in ("MDL_MASS_KG", "ATT_KP_ROLL", "DIST_MODE", prof.PARAM_FS_HOLD_S, "SR_ATTITUDE",
                     prof.HOVER_THRUST_PARAM["ardupilot"], prof.PARAM_GUID_OPTIONS):
            assert name in got
        assert abs(got["MOT_THST_HOVER"][0] - 0.52 * 9.81 / (4 * 3.13e-5 * 279.0 ** 2)) < 1e-4
        # read by index gives the same name
        idx = got["MDL_MASS_KG"][1]
        plant.conn.mav.param_request_read_send(1, 1, b"", idx)
        m = plant.recv("PARAM_VALUE", 2.0, lambda m: m.param_index == idx)
        assert m.param_id == "MDL_MASS_KG" and abs(m.param_value - 0.52) < 1e-6
        # set and read back
        plant.conn.mav.param_set_send(1, 1, b"GUID_OPTIONS", 8.0, mavlink.MAV_PARAM_TYPE_REAL32)
        assert plant.recv("PARAM_VALUE", 2.0, lambda m: m.param_id == "GUID_OPTIONS").param_value == 8.0
        assert plant.param("GUID_OPTIONS").param_value == 8.0
        # out of range: refused, old value echoed
        plant.conn.mav.param_set_send(1, 1, b"PLT_FS_HOLD_S", -3.0, mavlink.MAV_PARAM_TYPE_REAL32)
        assert plant.recv("PARAM_VALUE", 2.0, lambda m: m.param_id == "PLT_FS_HOLD_S").param_value == 0.5
        # unknown name: refused with STATUSTEXT, no PARAM_VALUE
        plant.conn.mav.param_set_send(1, 1, b"NO_SUCH_PARAM", 1.0, mavlink.MAV_PARAM_TYPE_REAL32)
        assert plant.statustext("unknown parameter NO_SUCH_PARAM") is not None
        plant.conn.mav.param_request_read_send(1, 1, b"NO_SUCH_PARAM", -1)
        assert plant.statustext("unknown parameter") is not None
        # read-only
        plant.conn.mav.param_set_send(1, 1, b"MOT_THST_HOVER", 0.3, mavlink.MAV_PARAM_TYPE_REAL32)
        assert plant.statustext("read-only") is not None


def _rate(plant: PlantProcess, kind: str, seconds: float) -> float:
    plant.drain()
    n = 0
    end = time.monotonic() + seconds
    first = last = None
    while time.monotonic() < end:
        m = plant.recv(kind, max(0.01, end - time.monotonic()))
        if m is not None:
            n += 1
            first = m.time_boot_ms if first is None else first
            last = m.time_boot_ms
    if n < 2 or first is None or last is None or last == first:
        return 0.0
    return (n - 1) / ((last - first) / 1000.0)   # per second of simulation time


def test_set_message_interval_changes_rate_disable_and_restore() -> None:
    with PlantProcess(["--autopilot", "px4"]) as plant:
        assert 25 < _rate(plant, "LOCAL_POSITION_NED", 1.0) < 36       # default 30 Hz
        ack = plant.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 200000)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        assert 4 < _rate(plant, "LOCAL_POSITION_NED", 1.5) < 6.5        # 5 Hz
        plant.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, -1)
        plant.drain()
        time.sleep(0.2)
        plant.drain()
        assert plant.recv("LOCAL_POSITION_NED", 0.6) is None             # disabled
        plant.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 0)
        assert 25 < _rate(plant, "LOCAL_POSITION_NED", 1.0) < 36       # default again
        # legacy REQUEST_DATA_STREAM (MAVProxy) sets a whole group
        plant.conn.mav.request_data_stream_send(1, 1, mavlink.MAV_DATA_STREAM_EXTRA1, 4, 1)
        assert 3 < _rate(plant, "ATTITUDE", 1.5) < 5.5
        ack = plant.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 99999, 1000)
        assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED


def test_garbage_and_nan_do_not_kill_the_plant() -> None:
    with PlantProcess(["--autopilot", "px4"]) as plant:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for payload in (b"\xfd\xff\x00garbage", b"\xfe\x09" + bytes(40), bytes(range(256)), b""):
                s.sendto(payload, ("127.0.0.1", plant.port))
        plant.conn.mav.command_long_send(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                         float("nan"), float("inf"), 0, 0, 0, 0, 0)
        ack = plant.recv("COMMAND_ACK", 2.0, lambda m: m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL)
        assert ack.result == mavlink.MAV_RESULT_DENIED
        plant.send_attitude(0, 0, 0, 0.5, q=[float("nan"), 0.0, 0.0, 0.0])
        assert plant.statustext("Setpoint rejected") is not None
        assert plant.command(prof.CMD_ITERATION_RESET, float("nan"), 0, 0, 0, 1).result == mavlink.MAV_RESULT_DENIED
        assert plant.proc is not None and plant.proc.poll() is None
        assert plant.heartbeat(3.0) is not None


def test_tlog_records_both_directions(tmp_path) -> None:
    path = tmp_path / "plant.tlog"
    with PlantProcess(["--autopilot", "px4", "--tlog", str(path)]) as plant:
        assert plant.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mavlink.MAV_RESULT_ACCEPTED
    from pymavlink import mavutil
    log = mavutil.mavlink_connection(str(path))
    kinds: dict[str, int] = {}
    stamps = []
    for _ in range(100000):
        m = log.recv_match()
        if m is None:
            break
        kinds[m.get_type()] = kinds.get(m.get_type(), 0) + 1
        stamps.append(m._timestamp)
    assert kinds.get("COMMAND_LONG") == 1 and kinds.get("COMMAND_ACK") == 1     # received and sent
    assert kinds.get("ATTITUDE", 0) > 10 and kinds.get("HEARTBEAT", 0) >= 2
    assert stamps == sorted(stamps) and stamps[-1] - stamps[0] < 60
