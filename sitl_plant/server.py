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
import traceback
from typing import Any

from protocol import mavlink_profile as prof
from protocol.lockstep import wait_readable
from sitl_plant.clock import RealtimeClock
from sitl_plant.config import PlantConfig
from sitl_plant.handlers import MessageHandlers
from sitl_plant.link import Link, Links, log_line, mavlink
from sitl_plant.params_table import STREAM_PARAMS, ParamTable, build_specs
from sitl_plant.personality import personality
from sitl_plant.reported import StatusText
from sitl_plant.streams import StreamSchedule
from sitl_plant.telemetry import BUILDERS, TelemetryContext, home_position
from sitl_plant.vehicle import Vehicle
from sitl_plant.warmup import warm_up
from sitl_plant.zenoh_link import PlantTelemetry

CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT)
# what a message's content can raise as we read it (UnicodeDecodeError is a ValueError): reported by name
DECODE_ERRORS = (ValueError, OverflowError)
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
        self.lockstep = cfg.clock == "lockstep"
        self.handlers = MessageHandlers(self)
        # a message the plant has no handler for is dropped by its msgid, undecoded (protocol.mavlink_io)
        served = frozenset(getattr(mavlink, f"MAVLINK_MSG_ID_{name}") for name in self.handlers.routes)
        for lk in self.links.links:
            lk.accept_only(served)
        self._bugs_logged: set[tuple[str, str, str, int | None]] = set()
        self._heartbeat_armed = self.vehicle.armed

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
        """HEARTBEAT: type, autopilot, mode, armed bit, MAV_STATE."""
        v = self.vehicle
        self._heartbeat_armed = v.armed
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

    def flush_outbox(self) -> None:
        """Send the vehicle's announcements as STATUSTEXT, and a HEARTBEAT at once when it armed or
        disarmed since the last one (a GCS reads arming from the heartbeat's armed bit)."""
        box = self.vehicle.outbox
        while box:
            st: StatusText = box.pop(0)
            self.statustext(st.severity, st.text)
        if self.vehicle.armed != self._heartbeat_armed:
            self.heartbeat()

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
        self.vehicle.step(self.vehicle.control_ticks)
        self.flush_outbox()
        self._publish_due()
        if self.telemetry is not None:
            self.telemetry.offer(self.vehicle)

    def iteration_reset(self, north_m: float, east_m: float, down_m: float, yaw_rad: float, hover: bool,
                        forget: bool = False) -> int:
        """The reset command: see protocol.mavlink_profile.CMD_ITERATION_RESET; returns t0 in ms."""
        self.vehicle.iteration_reset((north_m, east_m, down_m), yaw_rad, hover, forget)
        learning = self.vehicle.learning
        committed = learning.take_committed() if learning is not None else None
        if learning is not None and committed is not None and self.telemetry is not None:
            self.telemetry.put_record(learning.record(committed, self.telemetry.vehicle_id, self.telemetry.mission))
        t0_ms = self.vehicle.t_us // 1000
        self.vehicle.outbox.append(StatusText(mavlink.MAV_SEVERITY_INFO,
                                              f"{prof.RESET_STATUSTEXT_PREFIX}: t=0 at boot {t0_ms} ms"))
        return t0_ms

    # ----- incoming -----
    def handle(self, link: Link, msg: Any) -> None:
        """Dispatch one received message (sitl_plant/handlers.py); bad content gets STATUSTEXT / a failed ACK."""
        self.handlers.dispatch(link, msg)

    def poll(self, timeout_s: float) -> None:
        """Wait at most timeout_s for a datagram on any link, then handle all that arrived."""
        if wait_readable(self.links.fds(), timeout_s):
            self._receive_all()

    def _receive_all(self) -> None:
        for lk in self.links.links:
            for msg in lk.receive():
                try:
                    self.handle(lk, msg)
                except DECODE_ERRORS as exc:
                    # content pymavlink decoded but we cannot read (a bad number or text): reported, flying on
                    self.statustext(mavlink.MAV_SEVERITY_ERROR, f"Bad {msg.get_type()}: {type(exc).__name__}")
                except Exception as exc:  # noqa: BLE001  # the loop's boundary: a bug must not stop the autopilot
                    self._report_bug(lk, msg, exc)

    def _report_bug(self, link: Link, msg: Any, exc: Exception) -> None:
        """A handler failed on a message for a reason other than its content: a bug. Its traceback goes
        to the log once per (message type, exception type, place); the GCS gets STATUSTEXT and, for a
        command, COMMAND_ACK MAV_RESULT_FAILED; the loop keeps running."""
        kind = msg.get_type()
        frame = traceback.extract_tb(exc.__traceback__)[-1]
        key = (kind, type(exc).__name__, frame.filename, frame.lineno)
        if key not in self._bugs_logged:
            self._bugs_logged.add(key)
            log_line(f"error handling {kind} (logged once):\n"
                     + "".join(traceback.format_exception(type(exc), exc, exc.__traceback__)).rstrip())
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            link.send(mavlink.MAVLink_command_ack_message(msg.command, mavlink.MAV_RESULT_FAILED, 0, 0,
                                                          msg.get_srcSystem(), msg.get_srcComponent()))
        self.statustext(mavlink.MAV_SEVERITY_ERROR, f"Bad {kind}: {type(exc).__name__}")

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
        lockstep = self.lockstep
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
                    for _ in range(clock.due_periods(self.vehicle.t_us, ctrl_us)):
                        self.step()
                    wait = clock.wall_until(self.vehicle.t_us + ctrl_us)
                self.poll(min(wait, 0.5))
        finally:
            stop_heartbeats.set()
            heartbeats.join(timeout=2.0)
            self.links.close()
            if self.telemetry is not None:
                self.telemetry.close()
