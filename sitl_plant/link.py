"""The plant's MAVLink 2 endpoints: one protocol.mavlink_io.Endpoint per ``--out`` string, one tlog.

``udpout:HOST:PORT`` sends there and listens only to replies from there (PX4 SITL's default
toward a GCS on 14550 and an API on 14540); ``udpin:HOST:PORT`` listens, binds to the first
ground station that heartbeats to it and then answers only that one (protocol.peer_binding,
docs/links.md: other senders are dropped unparsed, counted and reported once each); any other
mavutil string (tcp:, tcpin:, serial) works too. The tlog (protocol.mavlink_io.TlogWriter) holds
both directions of every endpoint, readable by mavlogdump.py.
"""
from __future__ import annotations

from typing import Any, Callable

from protocol.mavlink_io import Endpoint, PeerRule, TlogWriter, mavlink
from protocol.signing import SigningGuard, SigningOptions

__all__ = ["Link", "Links", "log_line", "mavlink"]

PEER_HOLD_S = 1.5              # a bound GCS silent this long may be replaced by one that heartbeats


def log_line(text: str) -> None:
    """The plant's log (stdout, as its start-up line)."""
    print(f"sitl-plant: {text}", flush=True)


class Link(Endpoint):
    """One endpoint of the plant: bound to the first ground station (any other system) that heartbeats."""

    def __init__(self, conn_str: str, sysid: int, compid: int, tlog: TlogWriter | None,
                 log: Callable[[str], None] = log_line, signing: SigningGuard | None = None, link_id: int = 0) -> None:
        self.sysid, self.compid = sysid, compid
        super().__init__(conn_str, sysid, compid, PeerRule("ground station", PEER_HOLD_S, self._is_gcs_heartbeat),
                         log, tlog=tlog, signing=signing, link_id=link_id, autoreconnect=True)

    def _is_gcs_heartbeat(self, msg: Any) -> bool:
        """A heartbeat of another system (a ground station, an API, a companion): what binds a udpin link."""
        return bool(msg.get_type() == "HEARTBEAT" and msg.get_srcSystem() != self.sysid)

    def receive(self, timeout_s: float = 0.0, max_reads: int = 64) -> list[Any]:
        """All complete messages currently readable (non-blocking); a socket error reads as nothing."""
        try:
            return super().receive(timeout_s, max_reads)
        except OSError:
            return []

    def close(self) -> None:
        summary = self.summary()
        if summary is not None:
            self.log(summary)
        super().close()


class Links:
    """All endpoints of one plant."""

    def __init__(self, outs: tuple[str, ...], sysid: int, compid: int, tlog_path: str | None,
                 signing: SigningOptions | None = None) -> None:
        signing = SigningOptions() if signing is None else signing
        self.signing = signing.guard(log_line)
        self._key_path = signing.key_path
        self._tlog = TlogWriter(tlog_path) if tlog_path else None
        self.links = [Link(o, sysid, compid, self._tlog, signing=self.signing, link_id=i) for i, o in enumerate(outs)]
        if self.signing is not None:
            self.signing.report = lambda text: self.broadcast(
                mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_WARNING, text[:50].encode(), 0, 0))
            log_line(f"signing: on ({'required' if signing.require else 'unsigned accepted, logged once'}), "
                     f"timestamps kept in {self.signing.state_path}")

    def setup_signing(self, msg: object) -> str | None:
        """SETUP_SIGNING (protocol.signing.SigningGuard.setup_signing); the refusal, or None if applied."""
        if self.signing is None:
            return "SETUP_SIGNING refused: this plant was started without --signing-key"
        refused = self.signing.setup_signing(msg, self._key_path)
        if refused is None:
            log_line("signing: key changed by SETUP_SIGNING (over a signed link); saved to the key file")
        return refused

    def fds(self) -> list[int]:
        """The fds to wait on now (a tcpin link's change when a ground station connects)."""
        return [fd for lk in self.links for fd in lk.fds()]

    def broadcast(self, msg: object) -> None:
        for lk in self.links:
            lk.send(msg)

    def close(self) -> None:
        for lk in self.links:
            lk.close()
        if self.signing is not None:
            self.signing.save_state()
            summary = self.signing.summary()
            if summary is not None:
                log_line(summary)
        if self._tlog is not None:
            self._tlog.close()
