"""Zenoh sessions for every mavilc process: one options class, one config builder, one argument group.

The plant, the ground station, ``mavilc-store`` and the tools open their sessions here. Default:
``mode=peer``, multicast scouting off (nothing leaves loopback, safe for CI), listening on
``tcp/127.0.0.1:<port>`` (a free port unless given). ``--zenoh-connect tcp/HOST:7447`` adds
endpoints to connect to (a router, or another peer); ``--zenoh-config FILE.json5`` replaces all of
it by a Zenoh configuration file (TLS, user/password: ``docs/zenoh.md``). A peer told not to listen
(``--zenoh-listen none``) that connects somewhere runs as a Zenoh client, since peers route nothing
to a listener-less peer (zenoh 1.x).
"""
from __future__ import annotations

import argparse
import json
import socket
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import zenoh

Mode = Literal["peer", "router", "client"]
NO_LISTENER = ("none",)
_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws", "unixsock-stream")


class ZenohConfigError(ValueError):
    """Bad session options: an unreadable config file, a malformed endpoint, a session Zenoh refused."""


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A TCP port that was free a moment ago (bind to port 0, read it, release it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def free_tcp_endpoint(host: str = "127.0.0.1", proto: str = "tcp") -> str:
    """A ``<proto>/127.0.0.1:<port>`` endpoint on a TCP port that is free now (tcp or tls)."""
    return f"{proto}/{host}:{free_tcp_port(host)}"


def check_endpoint(endpoint: str) -> str:
    """Return ``endpoint`` if it looks like ``proto/HOST:PORT``, else raise ``ZenohConfigError``."""
    proto, _, rest = endpoint.partition("/")
    if proto not in _PROTOCOLS or not rest:
        raise ZenohConfigError(f"bad Zenoh endpoint {endpoint!r}: expected e.g. tcp/127.0.0.1:7447")
    if proto != "unixsock-stream":
        host, sep, port = rest.rpartition(":")
        if not sep or not host or not port.split("#")[0].isdigit():
            raise ZenohConfigError(f"bad Zenoh endpoint {endpoint!r}: expected {proto}/HOST:PORT")
    return endpoint


@dataclass(frozen=True)
class ZenohOptions:
    """How to open a session; the defaults give a loopback-only peer on a free port."""

    mode: Mode = "peer"
    listen: tuple[str, ...] = ()          # empty: listen on tcp/127.0.0.1:<free port>; ("none",): no listener
    connect: tuple[str, ...] = ()
    config_file: Path | None = None

    def __post_init__(self) -> None:
        if self.mode not in ("peer", "router", "client"):
            raise ZenohConfigError(f"unknown Zenoh mode {self.mode!r}")
        for ep in self.connect:
            check_endpoint(ep)
        for ep in self.listen:
            if ep != "none":
                check_endpoint(ep)

    @property
    def explicit(self) -> bool:
        """True if an endpoint or a config file was given (the plant's Zenoh side is off otherwise)."""
        return bool(self.connect or self.listen or self.config_file)

    def resolved_listen(self) -> tuple[str, ...]:
        """The endpoints to listen on: none, the given ones, or one free loopback port."""
        if self.listen == NO_LISTENER or self.mode == "client":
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


def has_match(entity: Any) -> bool:
    """True once a publisher has a matching subscriber, or a querier a matching queryable (zenoh 1.x's
    ``matching_status.matching``; the package's stub types ``matching_status`` as a bool, it is an object)."""
    return bool(entity.matching_status.matching)


def undeclare(*entities: Any) -> None:
    """Undeclare zenoh publishers, subscribers, queryables (skipping None); their stub leaves it untyped."""
    for entity in entities:
        if entity is not None:
            entity.undeclare()


@dataclass
class OpenedSession:
    """A session plus the endpoints it listens on (so others can be told where to connect)."""

    session: zenoh.Session
    listen: tuple[str, ...]

    def close(self) -> None:
        """Close the session (idempotent)."""
        if not self.session.is_closed():
            self.session.close()  # type: ignore[no-untyped-call]  # zenoh's stub leaves Session.close untyped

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


def add_zenoh_arguments(parser: argparse.ArgumentParser, title: str = "zenoh",
                        listen_default: str = "tcp/127.0.0.1:<free port>") -> None:
    """``--zenoh-connect``, ``--zenoh-listen``, ``--zenoh-config``, ``--zenoh-mode`` on any command."""
    g = parser.add_argument_group(title)
    g.add_argument("--zenoh-connect", action="append", default=[], metavar="ENDPOINT",
                   help="connect to this endpoint (a router, e.g. tcp/HOST:7447 or tls/HOST:7447); repeatable")
    g.add_argument("--zenoh-listen", action="append", default=[], metavar="ENDPOINT",
                   help=f"listen on this endpoint (default {listen_default}; 'none' for no listener); repeatable")
    g.add_argument("--zenoh-config", type=Path, default=None, metavar="FILE.json5",
                   help="Zenoh configuration file (TLS, user/password: docs/zenoh.md); replaces the loopback defaults")
    g.add_argument("--zenoh-mode", choices=("peer", "client", "router"), default="peer",
                   help="Zenoh node mode (default peer)")


def options_from_args(args: argparse.Namespace) -> ZenohOptions:
    """Session options from the parsed --zenoh-* arguments (``ZenohConfigError`` if malformed)."""
    return ZenohOptions(mode=args.zenoh_mode, listen=tuple(args.zenoh_listen),
                        connect=tuple(args.zenoh_connect), config_file=args.zenoh_config)
