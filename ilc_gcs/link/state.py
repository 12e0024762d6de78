"""VehicleState from MAVLink telemetry: LOCAL_POSITION_NED (position, velocity) + ATTITUDE (angles, rates)."""
from __future__ import annotations

import math
from typing import Any

from protocol.types import VehicleState

from .errors import TelemetryError

POSITION_FIELDS = ("x", "y", "z", "vx", "vy", "vz")
REORDER_WINDOW_MS = 10_000     # an older stamp within this is a late (reordered) datagram; beyond it, a reboot
ATTITUDE_FIELDS = ("roll", "pitch", "yaw", "rollspeed", "pitchspeed", "yawspeed")


def _non_finite(msg: Any, fields: tuple[str, ...]) -> list[str]:
    return [f"{f}={getattr(msg, f)!r}" for f in fields if not math.isfinite(float(getattr(msg, f)))]


def _not_older(msg: Any, kept: Any) -> bool:
    if kept is None:
        return True
    back_ms = int(kept.time_boot_ms) - int(msg.time_boot_ms)
    return back_ms <= 0 or back_ms > REORDER_WINDOW_MS


class StateAssembler:
    """Keeps the newest ATTITUDE and LOCAL_POSITION_NED and pairs them by time_boot_ms.

    ``t0_ms`` is the boot time at which mission time restarts (the plant's reset ACK says it;
    other vehicles: the instant the mission starts); VehicleState.t_s is mission time, at the
    OLDER of the two stamps (the time the whole state is at least as new as);
    :meth:`position_lag_ms` says how much older the position is than the attitude.
    A pair with a NaN or infinite field raises :class:`TelemetryError` naming it.
    """

    def __init__(self) -> None:
        self.attitude: Any = None
        self.position: Any = None
        self.t0_ms = 0

    def feed(self, msg: Any) -> bool:
        """Take one message; True if it was telemetry this assembler uses. A late datagram (a stamp
        older than the one kept, by less than REORDER_WINDOW_MS) does not replace the newer one."""
        kind = msg.get_type()
        if kind == "ATTITUDE":
            if _not_older(msg, self.attitude):
                self.attitude = msg
            return True
        if kind == "LOCAL_POSITION_NED":
            if _not_older(msg, self.position):
                self.position = msg
            return True
        return False

    def clear(self) -> None:
        self.attitude = None
        self.position = None

    def has_both(self) -> bool:
        return self.attitude is not None and self.position is not None

    def synchronized_at(self, time_boot_ms: int) -> bool:
        """Both messages are present and stamped exactly ``time_boot_ms`` (lockstep)."""
        return (self.has_both() and int(self.attitude.time_boot_ms) == time_boot_ms
                and int(self.position.time_boot_ms) == time_boot_ms)

    def newest_ms(self) -> int | None:
        """The older of the two stamps (the time both are at least as new as), or None."""
        if not self.has_both():
            return None
        return min(int(self.attitude.time_boot_ms), int(self.position.time_boot_ms))

    def position_lag_ms(self) -> int:
        """ATTITUDE stamp minus LOCAL_POSITION_NED stamp (ms): > 0 when the position is older."""
        if not self.has_both():
            raise RuntimeError("no ATTITUDE and LOCAL_POSITION_NED received yet")
        return int(self.attitude.time_boot_ms) - int(self.position.time_boot_ms)

    def state(self) -> VehicleState:
        """The newest pair as a VehicleState (NED/FRD, SI) at the older stamp; RuntimeError if one is
        missing, TelemetryError if a field is NaN or infinite."""
        if not self.has_both():
            raise RuntimeError("no ATTITUDE and LOCAL_POSITION_NED received yet")
        a, p = self.attitude, self.position
        values = (float(p.x), float(p.y), float(p.z), float(p.vx), float(p.vy), float(p.vz), float(a.roll),
                  float(a.pitch), float(a.yaw), float(a.rollspeed), float(a.pitchspeed), float(a.yawspeed))
        if not math.isfinite(sum(values)):      # a NaN or infinity makes the sum so (or a huge sum: checked too)
            bad = [f"LOCAL_POSITION_NED.{b}" for b in _non_finite(p, POSITION_FIELDS)]
            bad += [f"ATTITUDE.{b}" for b in _non_finite(a, ATTITUDE_FIELDS)]
            if bad:
                raise TelemetryError(f"non-finite telemetry at boot time "
                                     f"{min(int(a.time_boot_ms), int(p.time_boot_ms))} ms: " + ", ".join(bad))
        t_s = (min(int(a.time_boot_ms), int(p.time_boot_ms)) - self.t0_ms) * 1e-3
        return VehicleState(t_s, *values)
