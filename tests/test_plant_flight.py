"""The plant flying, over real UDP to a separate sitl-plant process: setpoint tracking, failsafe
timing (in simulation time), iteration reset, invalid setpoints, lockstep determinism."""
from __future__ import annotations

import math
import time
from typing import Any

import pytest
from plant_process import PlantProcess, lockstep_step, mavlink

from protocol import mavlink_profile as prof
from protocol.frames import euler_to_quaternion

pytestmark = pytest.mark.timeout(120)
HOVER = 0.52 * 9.81 / (4 * 3.13e-5 * 279.0 ** 2)     # OS4 hover thrust fraction (params.py)


def reset(plant: PlantProcess, n: float, e: float, d: float, yaw: float, hover: bool) -> Any:
    return plant.command(prof.CMD_ITERATION_RESET, n, e, d, yaw, 1.0 if hover else 0.0)


def test_roll_10deg_is_reached_and_vehicle_accelerates_east() -> None:
    with PlantProcess(["--autopilot", "px4", "--clock", "lockstep"]) as plant:
        assert reset(plant, 0, 0, -10, 0, True).result == mavlink.MAV_RESULT_ACCEPTED
        t_ms = 0
        for _ in range(110):            # >1 s of simulated setpoint stream before OFFBOARD
            t_ms, _ = lockstep_step(plant, 0, 0, 0, HOVER, t_ms)
        ack = plant.command(mavlink.MAV_CMD_DO_SET_MODE, prof.PX4_DO_SET_MODE_BASE, prof.PX4_MAIN_MODE_OFFBOARD)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        roll_d = math.radians(10)
        lpos: list[Any] = []
        att = None
        for _ in range(600):            # 6 s: the thesis gains give a slow (1.5 s) attitude pole
            t_ms, got = lockstep_step(plant, roll_d, 0, 0, HOVER / math.cos(roll_d), t_ms)
            lpos += [m for m in got if m.get_type() == "LOCAL_POSITION_NED"]
            att = got[-1]
        assert att is not None and abs(math.degrees(att.roll) - 10.0) < 1.0
        assert abs(att.pitch) < math.radians(0.5)
        # east acceleration over the last 2 s: g tan(10 deg) = 1.73 m/s^2 once the roll is reached
        a = [m for m in lpos if m.time_boot_ms >= t_ms - 2000]
        accel = (a[-1].vy - a[0].vy) / ((a[-1].time_boot_ms - a[0].time_boot_ms) / 1000)
        assert 1.3 < accel < 2.0
        assert a[-1].vy > 3.0 and abs(a[-1].vx) < 0.05 and a[-1].y > 5.0


def test_failsafe_hold_after_0_5_s_land_and_disarm_after_5_s() -> None:
    # Paced in simulation time, so machine load cannot move it: lockstep, where every setpoint
    # addressed to the plant advances one control period. After the marked last valid setpoint,
    # invalid ones (NaN quaternion: rejected, the previous setpoint kept) keep the clock going
    # without feeding the failsafe, exactly as a stream that stopped.
    with PlantProcess(["--autopilot", "generic", "--clock", "lockstep"]) as plant:
        assert reset(plant, 0, 0, -3, 0, True).result == mavlink.MAV_RESULT_ACCEPTED
        assert plant.command(mavlink.MAV_CMD_DO_SET_MODE, 1, prof.COPTER_MODE_GUIDED_NOGPS).result == 0
        plant.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET, 10000)
        roll_d = math.radians(10)
        thrust = HOVER / math.cos(roll_d)
        t_ms = 0
        for _ in range(400):                      # 4 s simulated of valid setpoints
            t_ms, _ = lockstep_step(plant, roll_d, 0, 0, thrust, t_ms)
        t_last_ms, _ = lockstep_step(plant, roll_d, 0, 0, thrust, t_ms)   # the last valid setpoint's period
        t_ms = t_last_ms
        t_hold = t_land = t_disarm = None
        last_att = last_pos = None
        z_hold = roll_at_hold = roll_before_land = None
        z_in_hold: list[float] = []
        nan_q = [math.nan, 0.0, 0.0, 0.0]
        for _ in range(1500):                     # at most 15 s simulated
            t_ms, got = lockstep_step(plant, 0, 0, 0, thrust, t_ms, q=nan_q)
            for m in got:
                kind = m.get_type()
                if kind == "ATTITUDE":
                    last_att = m
                elif kind == "LOCAL_POSITION_NED":
                    last_pos = m
                    if t_hold is not None and t_land is None:
                        z_in_hold.append(m.z)
                elif kind == "STATUSTEXT" and last_att is not None:
                    if "level and hold" in m.text:
                        t_hold, z_hold, roll_at_hold = last_att.time_boot_ms, last_pos.z, last_att.roll
                    elif "landing" in m.text:
                        t_land = last_att.time_boot_ms
                        roll_before_land = last_att.roll
                    elif "Landed, disarmed" in m.text:
                        t_disarm = last_att.time_boot_ms
            if t_disarm is not None:
                break
        assert t_hold is not None and t_land is not None and t_disarm is not None
        assert abs((t_hold - t_last_ms) / 1000 - 0.5) < 0.025
        assert abs((t_land - t_last_ms) / 1000 - 5.0) < 0.025
        assert abs(roll_at_hold) > math.radians(7)             # was still tracking 10 deg
        assert abs(roll_before_land) < math.radians(2)         # levelled in the hold stage
        assert max(abs(z - z_hold) for z in z_in_hold) < 0.3   # altitude held
        assert t_disarm > t_land + 3000                        # it descended from 3 m before disarming
        assert last_pos is not None and abs(last_pos.z) < 0.05
        hb = plant.heartbeat(3.0)
        assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED and hb.custom_mode == prof.COPTER_MODE_LAND


def test_iteration_reset_pose_mission_time_and_model_params() -> None:
    with PlantProcess(["--autopilot", "generic", "--speed", "4"]) as plant:
        before = plant.recv("ATTITUDE", 2.0).time_boot_ms
        plant.conn.mav.param_set_send(1, 1, b"MDL_MASS_KG", 0.6, mavlink.MAV_PARAM_TYPE_REAL32)
        plant.recv("PARAM_VALUE", 2.0, lambda m: m.param_id == "MDL_MASS_KG")
        assert abs(plant.param("PLT_THR_HOVER").param_value - HOVER) < 1e-5     # not before the reset
        ack = reset(plant, 2.0, -3.0, -4.0, 0.5, True)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED and ack.result_param2 >= before
        assert plant.statustext(f"t=0 at boot {ack.result_param2} ms") is not None
        p = plant.recv("LOCAL_POSITION_NED", 2.0)
        assert p.time_boot_ms >= ack.result_param2                    # time_boot_ms keeps counting
        assert abs(p.x - 2) < 0.05 and abs(p.y + 3) < 0.05 and abs(p.z + 4) < 0.2 and abs(p.vx) < 0.05
        assert abs(plant.recv("ATTITUDE", 2.0).yaw - 0.5) < 0.02
        assert plant.heartbeat(3.0).base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        assert abs(plant.param("PLT_THR_HOVER").param_value - 0.6 * 9.81 / (4 * 3.13e-5 * 279.0 ** 2)) < 1e-5
        # it hovers (holds altitude) with the heavier model
        time.sleep(0.5)
        plant.drain()
        assert abs(plant.recv("LOCAL_POSITION_NED", 2.0).z + 4) < 0.3
        ack = reset(plant, 1.0, 1.0, 0.0, 0.0, False)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        assert plant.heartbeat(3.0, lambda m: not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED) is not None
        assert plant.recv("EXTENDED_SYS_STATE", 2.0).landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
        p = plant.recv("LOCAL_POSITION_NED", 2.0)
        assert abs(p.x - 1) < 1e-3 and p.z == 0.0
        ack = reset(plant, 0.0, 0.0, -2.0, 0.0, False)        # disarmed in the air: refused
        assert ack.result == mavlink.MAV_RESULT_DENIED
        assert plant.statustext("Reset denied") is not None


def test_invalid_setpoints_are_rejected_and_previous_one_kept() -> None:
    with PlantProcess(["--autopilot", "generic", "--clock", "lockstep"]) as plant:
        reset(plant, 0, 0, -5, 0, True)
        plant.command(mavlink.MAV_CMD_DO_SET_MODE, 1, prof.COPTER_MODE_GUIDED_NOGPS)
        plant.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET, 10000)
        roll_d = math.radians(5)
        q_ok = list(euler_to_quaternion(roll_d, 0, 0))
        t_ms = 0
        bad = [("NaN", dict(q=[float("nan"), 0, 0, 0])),
               ("norm", dict(q=[v * 1.01 for v in q_ok])),
               ("thrust", dict(thrust=1.5)),
               ("thrust", dict(thrust=float("nan"))),
               ("system 7", dict(target_system=7))]
        for why, kw in bad:
            for _ in range(12):
                t_ms, _ = lockstep_step(plant, roll_d, 0, 0, HOVER, t_ms)
            thrust = kw.pop("thrust", HOVER)
            if "target_system" in kw:      # not for us: no lockstep tick, only a STATUSTEXT
                plant.send_attitude(roll_d, 0, 0, thrust, **kw)
                st = plant.statustext("Setpoint rejected")
                assert st is not None and why in st.text
                continue
            t_ms, got = lockstep_step(plant, roll_d, 0, 0, thrust, t_ms, **kw)
            t_ms, more = lockstep_step(plant, roll_d, 0, 0, HOVER, t_ms, type_mask=7 | 64 | 128)   # ignore all
            got += more
            texts = [m.text for m in got if m.get_type() == "STATUSTEXT"]
            assert any("Setpoint rejected" in t and why in t for t in texts), (why, texts)
            targets = [m for m in got if m.get_type() == "ATTITUDE_TARGET"]
            assert targets and all(abs(a - b) < 1e-6 for a, b in zip(targets[-1].q, q_ok, strict=True))
            assert abs(targets[-1].thrust - HOVER) < 1e-6
        assert plant.proc is not None and plant.proc.poll() is None


def _lockstep_run(seed: int) -> list[tuple[int, bytes]]:
    args = ["--autopilot", "px4", "--clock", "lockstep", "--disturbance", "random", "--noise", "--seed", str(seed)]
    with PlantProcess(args) as plant:
        reset(plant, 0, 0, -5, 0, True)
        assert plant.statustext(prof.RESET_STATUSTEXT_PREFIX) is not None   # follows the ACK
        plant.drain()
        t_ms = 0
        out: list[tuple[int, bytes]] = []
        for k in range(300):
            roll = math.radians(5) * math.sin(2 * math.pi * k / 100)
            t_ms, got = lockstep_step(plant, roll, 0.02, 0.1, HOVER, t_ms)
            out += [(m.get_msgId(), bytes(m.get_payload())) for m in got
                    if m.get_type() not in ("HEARTBEAT", "TIMESYNC")]
        return out


def test_lockstep_runs_are_bit_identical() -> None:
    a = _lockstep_run(3)
    b = _lockstep_run(3)
    assert len(a) > 600 and a == b
    c = _lockstep_run(4)                      # a different noise/disturbance seed does change them
    assert a != c
