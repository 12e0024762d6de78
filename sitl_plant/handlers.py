"""The plant's incoming MAVLink: one small typed handler per message type, and the table that dispatches them.

Each route says which addressing a message must carry to be ours (``Addressing``); a message of a
type not in the table, or addressed to another system or component, is ignored, as an autopilot
does. Bad content gets a STATUSTEXT or a failed COMMAND_ACK from its handler, never an exception
for the caller to see (the server narrows what may still escape: server.py ``_receive_all``).
"""
from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from typing import TYPE_CHECKING, Any, Callable

from protocol import mavlink_profile as prof
from sitl_plant.commands import handle_command
from sitl_plant.ftp import nak_payload
from sitl_plant.link import Link, mavlink
from sitl_plant.lockstep_gate import answer_current_state, setpoint_steps
from sitl_plant.offboard import ModeRefusal
from sitl_plant.params_table import STREAM_PARAMS, ParamError
from sitl_plant.setpoints import SetpointError, decode_set_attitude_target

if TYPE_CHECKING:
    from pymavlink.dialects.v20 import ardupilotmega as dialect

    from sitl_plant.server import PlantServer

REJECT_TEXT_MIN_US = 100_000        # at most one STATUSTEXT per 0.1 s (sim) for rejected setpoints


class Addressing(Enum):
    """What a message's target fields must say for the plant to act on it."""

    ANY = "any"                  # no target fields, or the handler reads them itself
    SYSTEM = "system"            # target_system 0 or ours
    COMPONENT = "component"      # that, and target_component 0 or the autopilot's


@dataclass(frozen=True)
class Route:
    """One message type's handler and the addressing it needs."""

    handler: Callable[[Link, Any], None]
    addressing: Addressing


def param_name(raw: str | bytes) -> str:
    """A PARAM_* message's param_id as text (pymavlink gives str, NUL-padded, or bytes)."""
    return raw.rstrip("\x00") if isinstance(raw, str) else raw.decode()


class MessageHandlers:
    """The plant's handlers, bound to one server; ``dispatch`` routes a received message."""

    def __init__(self, server: PlantServer) -> None:
        self.srv = server
        self._last_reject_us = -REJECT_TEXT_MIN_US
        self.routes: dict[str, Route] = {
            "SET_ATTITUDE_TARGET": Route(self.set_attitude_target, Addressing.ANY),
            "COMMAND_LONG": Route(self.command_long, Addressing.COMPONENT),
            "COMMAND_INT": Route(self.command_int, Addressing.COMPONENT),
            "SET_MODE": Route(self.set_mode, Addressing.SYSTEM),
            "SETUP_SIGNING": Route(self.setup_signing, Addressing.COMPONENT),
            "PARAM_REQUEST_LIST": Route(self.param_request_list, Addressing.COMPONENT),
            "PARAM_REQUEST_READ": Route(self.param_request_read, Addressing.COMPONENT),
            "PARAM_SET": Route(self.param_set, Addressing.COMPONENT),
            "REQUEST_DATA_STREAM": Route(self.request_data_stream, Addressing.COMPONENT),
            "TIMESYNC": Route(self.timesync, Addressing.ANY),
            "PING": Route(self.ping, Addressing.ANY),
            "FILE_TRANSFER_PROTOCOL": Route(self.file_transfer_protocol, Addressing.SYSTEM),
            "MISSION_REQUEST_LIST": Route(self.mission_request_list, Addressing.COMPONENT),
        }

    # ----- routing -----
    def for_us(self, msg: Any) -> bool:
        """target_system and target_component name this autopilot (or broadcast)."""
        return msg.target_system in (0, self.srv.cfg.sysid) and msg.target_component in (0, prof.AUTOPILOT_COMPONENT_ID)

    def dispatch(self, link: Link, msg: Any) -> None:
        """Route one received message to its handler, if it is ours."""
        kind = msg.get_type()
        if kind not in self.routes:
            return                              # not a message the plant serves
        route = self.routes[kind]
        if route.addressing is Addressing.SYSTEM and msg.target_system not in (0, self.srv.cfg.sysid):
            return
        if route.addressing is Addressing.COMPONENT and not self.for_us(msg):
            return
        route.handler(link, msg)

    # ----- setpoints -----
    def set_attitude_target(self, link: Link, msg: dialect.MAVLink_set_attitude_target_message) -> None:
        """A setpoint; in lockstep one addressed to us steps one control period (a resend does not)."""
        srv = self.srv
        if srv.lockstep and self.for_us(msg) and not setpoint_steps(msg, srv.vehicle.t_us,
                                                                    srv.params.get(prof.PARAM_CTRL_RATE_HZ)):
            answer_current_state(link, srv.ctx)     # a duplicate or resend: the state, not a second step
            return
        if self._accept_setpoint(msg) and srv.lockstep:
            srv.step()

    def _accept_setpoint(self, msg: dialect.MAVLink_set_attitude_target_message) -> bool:
        """Decode and track it; returns whether the message counts as a lockstep tick (addressed to us)."""
        v = self.srv.vehicle
        try:
            sp = decode_set_attitude_target(msg, self.srv.cfg.sysid, v.setpoint, v.thrust_semantics())
        except SetpointError as exc:
            if v.t_us - self._last_reject_us >= REJECT_TEXT_MIN_US:
                self._last_reject_us = v.t_us
                self.srv.statustext(mavlink.MAV_SEVERITY_WARNING, f"Setpoint rejected: {exc}")
            return msg.target_system in (0, self.srv.cfg.sysid)
        v.accept_setpoint(sp)
        return True

    # ----- commands and modes -----
    def command_long(self, link: Link, msg: dialect.MAVLink_command_long_message) -> None:
        """COMMAND_LONG: params 1-7 as sent."""
        self._command(link, msg, (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7))

    def command_int(self, link: Link, msg: dialect.MAVLink_command_int_message) -> None:
        """COMMAND_INT: x, y (integers on the wire) and z as params 5-7."""
        self._command(link, msg, (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z))

    def _command(self, link: Link, msg: Any, p: tuple[float, float, float, float, float, float, float]) -> None:
        """Execute, ACK, send what the command answers with, and say why it was refused."""
        srv = self.srv
        p1, p2, p3, p4, p5, p6, p7 = (float(x) for x in p)
        res = handle_command(srv, srv.streams[id(link)], msg.command, (p1, p2, p3, p4, p5, p6, p7))
        link.send(mavlink.MAVLink_command_ack_message(msg.command, res.result, 0, res.result_param2,
                                                      msg.get_srcSystem(), msg.get_srcComponent()))
        for follow in res.followups:
            link.send(follow)
        if res.reason:
            srv.statustext(mavlink.MAV_SEVERITY_WARNING, res.reason)
        srv.flush_outbox()

    def set_mode(self, link: Link, msg: dialect.MAVLink_set_mode_message) -> None:
        """SET_MODE (custom mode): ACKed as MAVLink's SET_MODE id, a refusal's reason in STATUSTEXT."""
        srv = self.srv
        mode = srv.pers.mode_by_custom(msg.custom_mode)
        if mode is None or not msg.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            refusal: ModeRefusal | None = ModeRefusal(f"Mode {msg.custom_mode} not supported by {srv.pers.key}")
        else:
            refusal = srv.vehicle.set_mode(mode)
        result = mavlink.MAV_RESULT_ACCEPTED if refusal is None else refusal.result
        link.send(mavlink.MAVLink_command_ack_message(mavlink.MAVLINK_MSG_ID_SET_MODE, result))
        if refusal is not None:
            srv.statustext(mavlink.MAV_SEVERITY_WARNING, refusal.reason)

    def setup_signing(self, link: Link, msg: dialect.MAVLink_setup_signing_message) -> None:
        """SETUP_SIGNING: a new key, accepted only over a signed link (sitl_plant/link.py)."""
        refused = self.srv.links.setup_signing(msg)
        self.srv.statustext(mavlink.MAV_SEVERITY_WARNING if refused else mavlink.MAV_SEVERITY_INFO,
                            refused or "Signing key changed")

    # ----- parameters -----
    def param_value(self, link: Link, index: int) -> None:
        """PARAM_VALUE of the parameter at index."""
        params = self.srv.params
        name, value = params.by_index(index)
        link.send(mavlink.MAVLink_param_value_message(name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32,
                                                      len(params), index))

    def param_request_list(self, link: Link, msg: dialect.MAVLink_param_request_list_message) -> None:
        """Every parameter, in index order."""
        for i in range(len(self.srv.params)):
            self.param_value(link, i)

    def param_request_read(self, link: Link, msg: dialect.MAVLink_param_request_read_message) -> None:
        """One parameter by index (>= 0) or by name."""
        params = self.srv.params
        try:
            if msg.param_index >= 0:
                idx = msg.param_index
                params.by_index(idx)
            else:
                idx = params.index_of(param_name(msg.param_id))
            self.param_value(link, idx)
        except ParamError as exc:
            self.srv.statustext(mavlink.MAV_SEVERITY_WARNING, f"PARAM_REQUEST_READ: {exc}")

    def param_set(self, link: Link, msg: dialect.MAVLink_param_set_message) -> None:
        """Set a known parameter (range-checked), answer with its PARAM_VALUE; stream rates apply now."""
        srv = self.srv
        params = srv.params
        name = param_name(msg.param_id)
        if name not in params:
            srv.statustext(mavlink.MAV_SEVERITY_WARNING, f"PARAM_SET: unknown parameter {name}")
            return
        old = params.get(name)
        try:
            value = params.set(name, float(msg.param_value))
            if name == prof.PARAM_CTRL_RATE_HZ:
                ratio = srv.cfg.physics_rate_hz / value
                if abs(ratio - round(ratio)) > 1e-9:
                    params.set(name, old)
                    raise ParamError(f"{name}: physics rate must be a multiple of it")
            if name in STREAM_PARAMS:
                for s in srv.streams.values():
                    s.set_default_rate(STREAM_PARAMS[name], value)
            if params.spec(name).applies == "reset" and value != old:
                srv.statustext(mavlink.MAV_SEVERITY_INFO, f"{name} takes effect at the next reset")
        except ParamError as exc:
            srv.statustext(mavlink.MAV_SEVERITY_WARNING, f"PARAM_SET: {exc}")
        self.param_value(link, params.index_of(name))

    # ----- streams, time, the rest -----
    def request_data_stream(self, link: Link, msg: dialect.MAVLink_request_data_stream_message) -> None:
        """MAVLink 1 style stream rates, for GCSs that still ask that way."""
        self.srv.streams[id(link)].request_data_stream(msg.req_stream_id, msg.req_message_rate, bool(msg.start_stop))

    def timesync(self, link: Link, msg: dialect.MAVLink_timesync_message) -> None:
        """Answer a TIMESYNC request (tc1 = 0) with our simulation time in ns."""
        if msg.tc1 == 0:
            link.send(mavlink.MAVLink_timesync_message(self.srv.vehicle.t_us * 1000, msg.ts1))

    def ping(self, link: Link, msg: dialect.MAVLink_ping_message) -> None:
        """Answer a PING request (target_system 0); a PING to a system is someone's answer."""
        if msg.target_system == 0:
            link.send(mavlink.MAVLink_ping_message(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()))

    def file_transfer_protocol(self, link: Link, msg: dialect.MAVLink_file_transfer_protocol_message) -> None:
        """MAVLink FTP: NAK what it asks (no file system), so that GCSs stop asking."""
        reply = nak_payload(bytes(msg.payload))
        if reply is not None:
            link.send(mavlink.MAVLink_file_transfer_protocol_message(0, msg.get_srcSystem(), msg.get_srcComponent(),
                                                                     reply))

    def mission_request_list(self, link: Link, msg: dialect.MAVLink_mission_request_list_message) -> None:
        """No mission: MISSION_COUNT 0 of the type asked."""
        link.send(mavlink.MAVLink_mission_count_message(msg.get_srcSystem(), msg.get_srcComponent(), 0,
                                                        msg.mission_type))
