"""Opening Zenoh sessions: an embedded loopback peer by default, a router deployment on request.

Default: ``mode=peer``, multicast scouting off (nothing leaves loopback, safe for CI), listening on
``tcp/127.0.0.1:<port>`` (a free port unless given). ``--zenoh-connect tcp/HOST:7447`` adds
endpoints to connect to (a router, or another peer); ``--zenoh-config FILE.json5`` replaces all of
it by a Zenoh configuration file. A peer told not to listen (``--zenoh-listen none``) that connects
somewhere runs as a Zenoh client, since peers route nothing to a listener-less peer. ``python -m ilc_gcs.zenoh_session --listen tcp/127.0.0.1:7447``
runs a Python Zenoh router (what the tests start when zenohd is absent).
"""
from __future__ import annotations

import argparse
import json
import signal
import socket
import sys
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Sequence

import zenoh

Mode = Literal["peer", "router", "client"]


class ZenohConfigError(ValueError):
    """Bad session options: an unreadable config file or a malformed endpoint."""


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A TCP port that was free a moment ago (bind to port 0, read it, release it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def free_tcp_endpoint(host: str = "127.0.0.1") -> str:
    """A tcp/127.0.0.1:<port> endpoint on a port that is free now."""
    return f"tcp/{host}:{free_tcp_port(host)}"


def _check_endpoint(endpoint: str) -> str:
    proto, _, rest = endpoint.partition("/")
    if proto not in ("tcp", "udp", "tls", "quic", "ws", "unixsock-stream") or not rest:
        raise ZenohConfigError(f"bad Zenoh endpoint {endpoint!r}: expected e.g. tcp/127.0.0.1:7447")
    if proto in ("tcp", "udp", "tls", "quic", "ws"):
        host, sep, port = rest.rpartition(":")
        if not sep or not host or not port.split("#")[0].isdigit():
            raise ZenohConfigError(f"bad Zenoh endpoint {endpoint!r}: expected {proto}/HOST:PORT")
    return endpoint


@dataclass(frozen=True)
class ZenohOptions:
    """How to open a session; the defaults give a loopback-only peer."""

    mode: Mode = "peer"
    listen: tuple[str, ...] = ()          # empty: listen on tcp/127.0.0.1:<free port>; ("none",): no listener
    connect: tuple[str, ...] = ()
    config_file: Path | None = None

    def __post_init__(self) -> None:
        if self.mode not in ("peer", "router", "client"):
            raise ZenohConfigError(f"unknown Zenoh mode {self.mode!r}")
        for ep in self.connect:
            _check_endpoint(ep)
        for ep in self.listen:
            if ep != "none":
                _check_endpoint(ep)

    def resolved_listen(self) -> tuple[str, ...]:
        if self.listen == ("none",) or self.mode == "client":
            return ()
        return self.listen or (free_tcp_endpoint(),)


def build_config(options: ZenohOptions) -> tuple[zenoh.Config, tuple[str, ...]]:
    """The Zenoh config for ``options`` and the endpoints it will listen on."""
    if options.config_file is not None:
        path = Path(options.config_file)
        if not path.is_file():
            raise ZenohConfigError(f"Zenoh config file not found: {path}")
        try:
            cfg = zenoh.Config.from_file(str(path))
        except zenoh.ZError as exc:
            raise ZenohConfigError(f"cannot load Zenoh config {path}: {exc}") from exc
        raw = json.loads(cfg.get_json("listen/endpoints"))
        if options.connect:
            cfg.insert_json5("connect/endpoints", json.dumps(list(options.connect)))
        return cfg, tuple(raw) if isinstance(raw, list) else ()
    listen = options.resolved_listen()
    mode = options.mode
    if mode == "peer" and not listen and options.connect:
        # A peer without a listener behind a router is not routed to by other peers (zenoh 1.10);
        # a client sends everything through the endpoint it connects to, which is what is meant.
        mode = "client"
    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps(mode))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("listen/endpoints", json.dumps(list(listen)))
    cfg.insert_json5("connect/endpoints", json.dumps(list(options.connect)))
    return cfg, listen


@dataclass
class OpenedSession:
    """A session plus the endpoints it listens on (so others can be told where to connect)."""

    session: zenoh.Session
    listen: tuple[str, ...]

    def close(self) -> None:
        if not self.session.is_closed():
            self.session.close()

    def __enter__(self) -> "OpenedSession":
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


def open_session(options: ZenohOptions | None = None) -> OpenedSession:
    """Open a session; raise ``ZenohConfigError`` with Zenoh's reason if it cannot be opened."""
    cfg, listen = build_config(options or ZenohOptions())
    try:
        return OpenedSession(zenoh.open(cfg), listen)
    except zenoh.ZError as exc:
        raise ZenohConfigError(f"cannot open Zenoh session: {exc}") from exc


def open_router(listen: str) -> OpenedSession:
    """A Python Zenoh router listening on ``listen`` (for tests and single-machine deployments)."""
    return open_session(ZenohOptions(mode="router", listen=(_check_endpoint(listen),)))


def add_zenoh_arguments(parser: argparse.ArgumentParser) -> None:
    """``--zenoh-connect``, ``--zenoh-listen``, ``--zenoh-config``, ``--zenoh-mode`` on any command."""
    g = parser.add_argument_group("zenoh")
    g.add_argument("--zenoh-connect", action="append", default=[], metavar="ENDPOINT",
                   help="connect to this endpoint (a router, e.g. tcp/HOST:7447); repeatable")
    g.add_argument("--zenoh-listen", action="append", default=[], metavar="ENDPOINT",
                   help="listen on this endpoint (default tcp/127.0.0.1:<free port>; 'none' for no listener)")
    g.add_argument("--zenoh-config", type=Path, default=None, metavar="FILE.json5",
                   help="Zenoh configuration file; replaces the loopback defaults")
    g.add_argument("--zenoh-mode", choices=("peer", "client", "router"), default="peer",
                   help="Zenoh node mode (default peer)")


def options_from_args(args: argparse.Namespace) -> ZenohOptions:
    """Session options from the parsed --zenoh-* arguments."""
    return ZenohOptions(mode=args.zenoh_mode, listen=tuple(args.zenoh_listen),
                        connect=tuple(args.zenoh_connect), config_file=args.zenoh_config)


def main(argv: Sequence[str] | None = None) -> int:
    """Run a Zenoh router until SIGINT/SIGTERM."""
    p = argparse.ArgumentParser(prog="python -m ilc_gcs.zenoh_session", description=main.__doc__)
    p.add_argument("--listen", default="tcp/127.0.0.1:7447", help="router endpoint (default tcp/127.0.0.1:7447)")
    args = p.parse_args(argv)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        router = open_router(args.listen)
    except ZenohConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"zenoh router {router.session.zid()} listening on {args.listen}", flush=True)
    with router:
        stop.wait()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
