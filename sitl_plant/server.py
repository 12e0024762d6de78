"""The plant's main loop: receive and dispatch MAVLink, step the vehicle, publish telemetry.

Realtime: control periods are stepped as the RealtimeClock says, telemetry goes out after each.
Lockstep: each SET_ATTITUDE_TARGET addressed to us (valid or not: an invalid one keeps the
previous setpoint) advances one control period (1/PLT_CTRL_HZ s); the telemetry due is sent
right after, before the next message is read. Heartbeats go out at 1 Hz of wall time in both
clocks, from their own thread, so that GCSs see a live vehicle however busy the loop is. Every
numba kernel is compiled before the first heartbeat (sitl_plant/warmup.py).
"""
from __future__ import annotations

import signal
import threading
import time

from protocol import mavlink_profile as prof
from protocol.lockstep import wait_readable
from sitl_plant.clock import RealtimeClock
from sitl_plant.commands import handle_command
from sitl_plant.config import PlantConfig
from sitl_plant.ftp import nak_payload
from sitl_plant.link import Link, Links, mavlink
from sitl_plant.offboard import ModeRefusal
from sitl_plant.lockstep_gate import answer_current_state, setpoint_steps
from sitl_plant.params_table import STREAM_PARAMS, ParamError, ParamTable, build_specs
from sitl_plant.personality import personality
from sitl_plant.setpoints import SetpointError, decode_set_attitude_target
from sitl_plant.streams import StreamSchedule
from sitl_plant.telemetry import BUILDERS, TelemetryContext, home_position
from sitl_plant.vehicle import StatusText, Vehicle
from sitl_plant.warmup import warm_up
from sitl_plant.zenoh_link import PlantTelemetry

CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT)
REJECT_TEXT_MIN_US = 100_000        # at most one STATUSTEXT per 0.1 s (sim) for rejected setpoints
LOCKSTEP_EPOCH_UNIX_US = 1_700_000_000_000_000


class PlantServer:
    """One plant process: config -> links, parameters, vehicle; run() until stopped."""

    def __init__(self, cfg: PlantConfig) -> None:
        self.cfg = cfg
        self.pers = personality(cfg.autopilot)
        self.params = self._make_params()
        # compile every kernel now, before any link opens: a first reset that compiles for
        # tens of seconds would look like a dead vehicle (sitl_plant/warmup.py)
        self.warmup_s = warm_up(cfg, self.pers, self._make_params)
        self.vehicle = Vehicle(cfg, self.pers, self.params)
        self.links = Links(cfg.outs, cfg.sysid, prof.AUTOPILOT_COMPONENT_ID, cfg.tlog_path, cfg.signing)
        rates = {msg: self.params.get(p) for p, msg in STREAM_PARAMS.items()}
        self.streams: dict[int, StreamSchedule] = {id(lk): StreamSchedule(rates) for lk in self.links.links}
        if cfg.epoch_unix_s is not None:
            epoch_us = int(cfg.epoch_unix_s * 1e6)
        elif cfg.clock == "lockstep":
            epoch_us = LOCKSTEP_EPOCH_UNIX_US
        else:
            epoch_us = int(time.time() * 1e6)
        self.ctx = TelemetryContext(self.vehicle, cfg.home_lat_deg, cfg.home_lon_deg, cfg.home_alt_m, epoch_us)
        self.telemetry = PlantTelemetry(cfg.zenoh, cfg.sysid) if cfg.zenoh.enabled else None
        self.running = True
        self._last_reject_us = -REJECT_TEXT_MIN_US

    def _make_params(self) -> ParamTable:
        """The parameter table at boot: defaults of this personality, then the --param overrides."""
        from sitl_plant.params import OS4
        defaults = dict(prof.DEFAULT_STREAM_RATES_HZ) if self.pers.streams_on_by_default else {}
        params = ParamTable(build_specs(self.cfg, OS4, defaults))
        for name, value in self.cfg.param_overrides:
            params.set(name, value)
        return params

    # ----- outgoing -----
    def statustext(self, severity: int, text: str) -> None:
        self.links.broadcast(mavlink.MAVLink_statustext_message(severity, text[:50].encode(), 0, 0))

    def heartbeat(self) -> None:
        v = self.vehicle
        status = mavlink.MAV_STATE_ACTIVE if v.armed else mavlink.MAV_STATE_STANDBY
        if v.failsafe.stage:
            status = mavlink.MAV_STATE_CRITICAL
        self.links.broadcast(mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_QUADROTOR, self.pers.autopilot_type, self.pers.base_mode(v.armed, v.mode),
            v.mode.custom_mode, status, 3))

    def autopilot_version(self) -> object:
        return mavlink.MAVLink_autopilot_version_message(
            CAPABILITIES, self.pers.flight_sw_version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
            self.cfg.sysid, [0] * 18)

    def home_position(self) -> object:
        return home_position(self.ctx)

    def message_now(self, name: str) -> object:
        return BUILDERS[name](self.ctx)

    def _flush_outbox(self) -> None:
        box = self.vehicle.outbox
        while box:
            st: StatusText = box.pop(0)
            self.statustext(st.severity, st.text)

    def _publish_due(self) -> None:
        t = self.vehicle.t_us
        built: dict[str, object] = {}
        for lk in self.links.links:
            batch = []
            for name in self.streams[id(lk)].due(t):
                msg = built.get(name) if name in built else None
                if msg is None:
                    msg = built[name] = BUILDERS[name](self.ctx)
                batch.append(msg)
            lk.send_batch(batch)

    def step(self) -> None:
        """One control period, then announcements and the telemetry due."""
        ticks = int(round(self.cfg.physics_rate_hz / self.params.get(prof.PARAM_CTRL_RATE_HZ)))
        self.vehicle.step(ticks)
        self._flush_outbox()
        self._publish_due()
        if self.telemetry is not None:
            self.telemetry.offer(self.vehicle)

    def iteration_reset(self, north_m: float, east_m: float, down_m: float, yaw_rad: float, hover: bool,
                        forget: bool = False) -> int:
        """The reset command: see protocol.mavlink_profile.CMD_ITERATION_RESET; returns t0 in ms."""
        self.vehicle.iteration_reset((north_m, east_m, down_m), yaw_rad, hover, forget)
        learning = self.vehicle.learning
        committed = learning.take_committed() if learning is not None else None
        if committed is not None and self.telemetry is not None:
            self.telemetry.put_record(learning.record(committed, self.telemetry.vehicle_id, self.telemetry.mission))
        t0_ms = self.vehicle.t_us // 1000
        self.vehicle.outbox.append(StatusText(mavlink.MAV_SEVERITY_INFO,
                                              f"{prof.RESET_STATUSTEXT_PREFIX}: t=0 at boot {t0_ms} ms"))
        return t0_ms

    # ----- incoming -----
    def _for_us(self, msg: object) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, self.cfg.sysid) and tc in (0, prof.AUTOPILOT_COMPONENT_ID)

    def _param_value(self, link: Link, index: int) -> None:
        name, value = self.params.by_index(index)
        link.send(mavlink.MAVLink_param_value_message(name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32,
                                                      len(self.params), index))

    def _param_set(self, link: Link, msg: object) -> None:
        name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else msg.param_id.decode()  # type: ignore[attr-defined]
        if name not in self.params:
            self.statustext(mavlink.MAV_SEVERITY_WARNING, f"PARAM_SET: unknown parameter {name}")
            return
        old = self.params.get(name)
        try:
            value = self.params.set(name, float(msg.param_value))  # type: ignore[attr-defined]
            if name == prof.PARAM_CTRL_RATE_HZ:
                ratio = self.cfg.physics_rate_hz / value
                if abs(ratio - round(ratio)) > 1e-9:
                    self.params.set(name, old)
                    raise ParamError(f"{name}: physics rate must be a multiple of it")
            if name in STREAM_PARAMS:
                for s in self.streams.values():
                    s.set_default_rate(STREAM_PARAMS[name], value)
            if self.params.spec(name).applies == "reset" and value != old:
                self.statustext(mavlink.MAV_SEVERITY_INFO, f"{name} takes effect at the next reset")
        except ParamError as exc:
            self.statustext(mavlink.MAV_SEVERITY_WARNING, f"PARAM_SET: {exc}")
        self._param_value(link, self.params.index_of(name))

    def _setpoint(self, msg: object) -> bool:
        """Returns whether the message counts as a lockstep tick (addressed to us)."""
        v = self.vehicle
        try:
            sp = decode_set_attitude_target(msg, self.cfg.sysid, v.setpoint, v.thrust_semantics())
        except SetpointError as exc:
            if v.t_us - self._last_reject_us >= REJECT_TEXT_MIN_US:
                self._last_reject_us = v.t_us
                self.statustext(mavlink.MAV_SEVERITY_WARNING, f"Setpoint rejected: {exc}")
            return msg.target_system in (0, self.cfg.sysid)  # type: ignore[attr-defined]
        v.accept_setpoint(sp)
        return True

    def handle(self, link: Link, msg: object, lockstep: bool) -> None:
        """Dispatch one received message; bad content gets STATUSTEXT / a failed ACK, never an exception."""
        kind = msg.get_type()  # type: ignore[attr-defined]
        if kind == "SET_ATTITUDE_TARGET":
            if lockstep and self._for_us(msg) and not setpoint_steps(msg, self.vehicle.t_us,
                                                                     self.params.get(prof.PARAM_CTRL_RATE_HZ)):
                answer_current_state(link, self.ctx)     # a duplicate or resend: the state, not a second step
                return
            if self._setpoint(msg) and lockstep:
                self.step()
            return
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            if not self._for_us(msg):
                return
            m = msg
            if kind == "COMMAND_LONG":
                p = (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7)  # type: ignore[attr-defined]
            else:
                p = (m.param1, m.param2, m.param3, m.param4, float(m.x), float(m.y), m.z)  # type: ignore[attr-defined]
            res = handle_command(self, link, self.streams[id(link)], m.command, tuple(float(x) for x in p))  # type: ignore[attr-defined,arg-type]
            link.send(mavlink.MAVLink_command_ack_message(m.command, res.result, 0, res.result_param2,  # type: ignore[attr-defined]
                                                          m.get_srcSystem(), m.get_srcComponent()))  # type: ignore[attr-defined]
            for follow in res.followups:
                link.send(follow)
            if res.reason:
                self.statustext(mavlink.MAV_SEVERITY_WARNING, res.reason)
            self._flush_outbox()
            return
        if kind == "SET_MODE":
            if msg.target_system not in (0, self.cfg.sysid):  # type: ignore[attr-defined]
                return
            mode = self.pers.mode_by_custom(msg.custom_mode)  # type: ignore[attr-defined]
            if mode is None or not msg.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:  # type: ignore[attr-defined]
                refusal: ModeRefusal | None = ModeRefusal(f"Mode {msg.custom_mode} not supported by {self.pers.key}")  # type: ignore[attr-defined]
            else:
                refusal = self.vehicle.set_mode(mode)
            link.send(mavlink.MAVLink_command_ack_message(mavlink.MAVLINK_MSG_ID_SET_MODE,
                                                          mavlink.MAV_RESULT_ACCEPTED if refusal is None else refusal.result))
            if refusal is not None:
                self.statustext(mavlink.MAV_SEVERITY_WARNING, refusal.reason)
            return
        if kind == "SETUP_SIGNING":
            if self._for_us(msg):
                refused = self.links.setup_signing(msg)
                self.statustext(mavlink.MAV_SEVERITY_WARNING if refused else mavlink.MAV_SEVERITY_INFO,
                                refused or "Signing key changed")
            return
        if kind == "PARAM_REQUEST_LIST":
            if self._for_us(msg):
                for i in range(len(self.params)):
                    self._param_value(link, i)
            return
        if kind == "PARAM_REQUEST_READ":
            if not self._for_us(msg):
                return
            try:
                if msg.param_index >= 0:  # type: ignore[attr-defined]
                    idx = msg.param_index  # type: ignore[attr-defined]
                    self.params.by_index(idx)
                else:
                    raw = msg.param_id  # type: ignore[attr-defined]
                    idx = self.params.index_of(raw.rstrip("\x00") if isinstance(raw, str) else raw.decode())
                self._param_value(link, idx)
            except ParamError as exc:
                self.statustext(mavlink.MAV_SEVERITY_WARNING, f"PARAM_REQUEST_READ: {exc}")
            return
        if kind == "PARAM_SET":
            if self._for_us(msg):
                self._param_set(link, msg)
            return
        if kind == "REQUEST_DATA_STREAM":
            if self._for_us(msg):
                self.streams[id(link)].request_data_stream(msg.req_stream_id, msg.req_message_rate,  # type: ignore[attr-defined]
                                                           bool(msg.start_stop))  # type: ignore[attr-defined]
            return
        if kind == "TIMESYNC":
            if msg.tc1 == 0:  # type: ignore[attr-defined]
                link.send(mavlink.MAVLink_timesync_message(self.vehicle.t_us * 1000, msg.ts1))  # type: ignore[attr-defined]
            return
        if kind == "PING":
            if msg.target_system == 0:  # type: ignore[attr-defined]
                link.send(mavlink.MAVLink_ping_message(msg.time_usec, msg.seq, msg.get_srcSystem(),  # type: ignore[attr-defined]
                                                       msg.get_srcComponent()))  # type: ignore[attr-defined]
            return
        if kind == "FILE_TRANSFER_PROTOCOL":
            if msg.target_system in (0, self.cfg.sysid):  # type: ignore[attr-defined]
                reply = nak_payload(bytes(msg.payload))  # type: ignore[attr-defined]
                if reply is not None:
                    link.send(mavlink.MAVLink_file_transfer_protocol_message(0, msg.get_srcSystem(),  # type: ignore[attr-defined]
                                                                             msg.get_srcComponent(), reply))  # type: ignore[attr-defined]
            return
        if kind == "MISSION_REQUEST_LIST":
            if self._for_us(msg):
                link.send(mavlink.MAVLink_mission_count_message(msg.get_srcSystem(), msg.get_srcComponent(), 0,  # type: ignore[attr-defined]
                                                                msg.mission_type))  # type: ignore[attr-defined]
            return

    def _receive_all(self, lockstep: bool) -> None:
        for lk in self.links.links:
            for msg in lk.receive():
                try:
                    self.handle(lk, msg, lockstep)
                except (ValueError, TypeError, AttributeError, UnicodeDecodeError, OverflowError, RuntimeError) as exc:
                    # a bad message (or a bug it exposes) is reported; the autopilot keeps flying
                    self.statustext(mavlink.MAV_SEVERITY_ERROR, f"Bad {msg.get_type()}: {type(exc).__name__}")  # type: ignore[attr-defined]

    # ----- loop -----
    def _heartbeats(self, stop: threading.Event) -> None:
        """HEARTBEAT at heartbeat_hz of wall time, on its own thread: whatever the main loop is
        doing (a long reset, a burst of commands, a machine busy elsewhere), GCSs keep seeing a
        live vehicle, in lockstep as in real time."""
        period_s = 1.0 / self.cfg.heartbeat_hz
        while not stop.is_set():
            self.heartbeat()
            stop.wait(period_s)

    def run(self) -> None:
        """Serve until SIGINT/SIGTERM (or --max-wall-s)."""
        def stop(_sig: int, _frm: object) -> None:
            self.running = False
        signal.signal(signal.SIGTERM, stop)
        signal.signal(signal.SIGINT, stop)
        deadline = None if self.cfg.max_wall_s is None else time.monotonic() + self.cfg.max_wall_s
        lockstep = self.cfg.clock == "lockstep"
        clock = None if lockstep else RealtimeClock(self.cfg.speed)
        stop_heartbeats = threading.Event()
        heartbeats = threading.Thread(target=self._heartbeats, args=(stop_heartbeats,), name="heartbeat", daemon=True)
        heartbeats.start()
        try:
            while self.running and (deadline is None or time.monotonic() < deadline):
                if lockstep:
                    wait = 0.5
                else:
                    assert clock is not None
                    ctrl_us = int(round(1e6 / self.params.get(prof.PARAM_CTRL_RATE_HZ)))
                    n = 0
                    while self.vehicle.t_us + ctrl_us <= clock.target_us():
                        self.step()
                        n += 1
                        if n >= 50:
                            clock.slip_to(self.vehicle.t_us)
                            break
                    wait = clock.wall_until(self.vehicle.t_us + ctrl_us)
                readable = wait_readable(self.links.fds(), min(wait, 0.5))
                if readable:
                    self._receive_all(lockstep)
        finally:
            stop_heartbeats.set()
            heartbeats.join(timeout=2.0)
            self.links.close()
            if self.telemetry is not None:
                self.telemetry.close()
