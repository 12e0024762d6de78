"""The link's exceptions (one module, so the state assembler and the connection share them)."""
from __future__ import annotations


class LinkError(RuntimeError):
    """Something went wrong on the link; the message says what."""


class HeartbeatTimeout(LinkError):
    """No heartbeat from the target system within the timeout."""


class LinkLost(LinkError):
    """The target's heartbeat stopped for longer than the loss timeout."""


class CommandRefused(LinkError):
    """The vehicle refused (or did not acknowledge) a command; ``reason`` is what it said."""

    def __init__(self, what: str, reason: str) -> None:
        super().__init__(f"{what} refused: {reason}")
        self.what = what
        self.reason = reason


class TelemetryError(LinkError):
    """The vehicle's telemetry cannot be used (e.g. a NaN or infinite field); the message names it."""
