"""Requests that are tried again until answered, as MAVSDK does: parameters and any send-then-wait.

Each try waits ``LinkOptions.command_timeout_s`` (``[link] request_timeout_s``); a request is tried
``LinkOptions.command_retries`` times (``[link] request_tries``, default 3). COMMAND_LONG retries
live with the commands (commands.Commands.command).
"""
from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any, Callable

from .errors import LinkError

if TYPE_CHECKING:
    from .options import LinkOptions
    from .state import StateAssembler

MAV_PARAM_TYPE_REAL32 = 9
ATTITUDE_ID, LOCAL_POSITION_NED_ID = 30, 32       # MAVLINK_MSG_ID_*


class Requests:
    """Mixed into VehicleLink: needs its options, params, packer, target ids, poll and request_message."""

    options: "LinkOptions"
    params: dict[str, float]
    mav: Any
    target_system: int | None
    target_component: int
    state: "StateAssembler"

    def poll(self, timeout_s: float) -> Any: ...

    def request_message(self, msg_id: int) -> None: ...

    # ----- parameters -----
    def _tries(self, retries: int | None) -> int:
        return self.options.command_retries if retries is None else retries

    def read_param(self, name: str, timeout_s: float | None = None, retries: int | None = None) -> float | None:
        """PARAM_REQUEST_READ, tried ``retries`` times (LinkOptions.command_retries) ``timeout_s`` apart;
        the value, or None if the vehicle does not answer (unknown name)."""
        wait_s = self.options.command_timeout_s if timeout_s is None else timeout_s
        self.params.pop(name, None)
        for _ in range(self._tries(retries)):
            self.mav.param_request_read_send(self.target_system or 0, self.target_component, name.encode(), -1)
            deadline = time.monotonic() + wait_s
            while name not in self.params and time.monotonic() < deadline:
                self.poll(0.05)
            if name in self.params:
                return self.params[name]
        return None

    def require_param(self, name: str) -> float:
        value = self.read_param(name)
        if value is None:
            raise LinkError(f"parameter {name} not answered by system {self.target_system} "
                            f"after {self.options.command_retries} tries")
        return value

    def set_param(self, name: str, value: float, timeout_s: float | None = None, retries: int | None = None) -> float:
        """PARAM_SET and read the echo back (tried as read_param); LinkError unless the vehicle stored ``value``."""
        wait_s = self.options.command_timeout_s if timeout_s is None else timeout_s
        tries = self._tries(retries)
        for _ in range(tries):
            self.params.pop(name, None)
            self.mav.param_set_send(self.target_system or 0, self.target_component, name.encode(), float(value),
                                         MAV_PARAM_TYPE_REAL32)
            deadline = time.monotonic() + wait_s
            while name not in self.params and time.monotonic() < deadline:
                self.poll(0.05)
            if name in self.params:
                got = self.params[name]
                if abs(got - float(value)) > 1e-6 * max(1.0, abs(float(value))):
                    raise LinkError(f"parameter {name}: set {value:g}, vehicle kept {got:g}")
                return got
        raise LinkError(f"parameter {name}: no PARAM_VALUE echo after {tries} tries")

    def request_until(self, what: str, send: Callable[[], None], done: Callable[[], bool],
                      timeout_s: float | None = None, retries: int | None = None) -> None:
        """``send()``, then wait up to ``timeout_s`` for ``done()``; tried ``retries`` times (as MAVSDK
        retries its requests); LinkError naming ``what`` if it never holds."""
        wait_s = self.options.command_timeout_s if timeout_s is None else timeout_s
        tries = self._tries(retries)
        for _ in range(tries):
            send()
            deadline = time.monotonic() + wait_s
            while not done():
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self.poll(min(left, 0.05))
            else:
                return
        raise LinkError(f"no {what} after {tries} tries of {wait_s:g} s")

    def request_message_until(self, msg_id: int, done: Callable[[], bool], what: str) -> None:
        """MAV_CMD_REQUEST_MESSAGE until ``done()`` (the message, usually), tried as request_until."""
        self.request_until(what, lambda: self.request_message(msg_id), done)

    def wait_for_telemetry(self, timeout_s: float | None = None) -> None:
        """ATTITUDE and LOCAL_POSITION_NED both received: waited for (they stream), and asked for
        with REQUEST_MESSAGE on every try that has not brought them."""
        state = self.state
        if state.has_both():
            return

        def ask() -> None:
            for msg_id in (ATTITUDE_ID, LOCAL_POSITION_NED_ID):
                self.request_message(msg_id)
        self.request_until("ATTITUDE and LOCAL_POSITION_NED telemetry", ask, state.has_both, timeout_s)
