"""How the ground station reaches a vehicle: the link options (``[link]`` in the config, ``--connect``, ...)."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class LinkOptions:
    """How to reach the vehicle."""

    connect: str = "udpin:0.0.0.0:14550"
    target_system: int | None = None      # None: the first autopilot heartbeat decides
    source_system: int = 255
    heartbeat_timeout_s: float = 60.0     # first heartbeat: a vehicle may still be booting (a SITL compiling, an EKF)
    loss_timeout_s: float = 5.0           # MAVLink's heartbeat rule: lost after about 5 missed (1 Hz)
    command_timeout_s: float = 1.0
    command_retries: int = 5              # tries per request: 0.2 % fail on a link losing 10 % each way
    tlog_path: str | None = None
    signing_key_path: str | None = None   # sign all we send; act only on frames signed with this key

    def __post_init__(self) -> None:
        if not self.connect:
            raise ValueError("a connection string is needed (e.g. udpin:0.0.0.0:14550)")
        for name in ("heartbeat_timeout_s", "loss_timeout_s", "command_timeout_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"link option {name} must be > 0, got {getattr(self, name)}")
        if self.command_retries < 1:
            raise ValueError(f"link option request_tries must be >= 1, got {self.command_retries}")
        if self.target_system is not None and not 1 <= self.target_system <= 255:
            raise ValueError(f"target system must be 1..255, got {self.target_system}")
