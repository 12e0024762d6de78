"""Zenoh session defaults (loopback, no multicast) and the process helpers the other Zenoh tests use."""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import zenoh

from ilc_gcs.memory.router import open_router
from protocol.zenoh_config import ZenohConfigError, ZenohOptions, build_config, free_tcp_endpoint, open_session

REPO = Path(__file__).resolve().parents[1]


class Proc:
    """A child process whose stdout lines are collected by a thread (so waits are bounded)."""

    def __init__(self, args: list[str], name: str) -> None:
        self.name = name
        self.lines: list[str] = []
        self.p = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO,
                                  env={**os.environ, "PYTHONUNBUFFERED": "1"})
        self.err_lines: list[str] = []
        self._pumps = [threading.Thread(target=self._pump, args=(stream, sink), daemon=True)
                       for stream, sink in ((self.p.stdout, self.lines), (self.p.stderr, self.err_lines))]
        for t in self._pumps:
            t.start()

    @staticmethod
    def _pump(stream, sink: list[str]) -> None:  # type: ignore[no-untyped-def]
        for line in stream:
            sink.append(line.rstrip("\n"))

    def wait_done(self, timeout_s: float = 20.0) -> int:
        """Wait for the process to exit and for every line it printed to be collected; return its code."""
        rc = self.p.wait(timeout=timeout_s)
        for t in self._pumps:            # the pipes close at exit, so the pumps end at EOF
            t.join(timeout=timeout_s)
            if t.is_alive():
                raise AssertionError(f"{self.name}: output not drained {timeout_s} s after exit")
        return rc

    def wait_line(self, needle: str, timeout_s: float = 15.0) -> str:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for line in list(self.lines):
                if needle in line:
                    return line
            if self.p.poll() is not None:
                self.wait_done()
                if any(needle in line for line in self.lines):
                    return next(line for line in self.lines if needle in line)
                break
            time.sleep(0.02)
        raise AssertionError(f"{self.name} never printed {needle!r}; rc={self.p.poll()} "
                             f"stdout={self.lines[-10:]} stderr={self.err_lines[-20:]}")

    def kill(self, sig: int = signal.SIGKILL) -> None:
        if self.p.poll() is None:
            self.p.send_signal(sig)
            try:
                self.p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait(timeout=10)


def start_store(root: Path, listen: str | None = None, connect: str | None = None) -> Proc:
    args = [sys.executable, "-m", "ilc_gcs.memory.store.cli", "--root", str(root)]
    args += ["--zenoh-listen", listen] if listen else ["--zenoh-listen", "none"]
    if connect:
        args += ["--zenoh-connect", connect]
    proc = Proc(args, "mavilc-store")
    proc.wait_line("mavilc-store ready")
    return proc


def start_router(listen: str) -> Proc:
    """zenohd if it is installed, else a Python Zenoh router process."""
    if shutil.which("zenohd"):
        proc = Proc(["zenohd", "--listen", listen, "--no-multicast-scouting"], "zenohd")
        _wait_port(listen)
        return proc
    proc = Proc([sys.executable, "-m", "ilc_gcs.memory.router", "--listen", listen], "router")
    proc.wait_line("listening on")
    return proc


def _wait_port(endpoint: str, timeout_s: float = 10.0) -> None:
    import socket
    host, port = endpoint.split("/", 1)[1].rsplit(":", 1)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            socket.create_connection((host, int(port)), timeout=0.2).close()
            return
        except OSError:
            time.sleep(0.05)
    raise AssertionError(f"nothing listens on {endpoint}")


def client_options(*connect: str) -> ZenohOptions:
    return ZenohOptions(listen=("none",), connect=tuple(connect))


def test_default_session_is_a_loopback_peer_without_multicast() -> None:
    cfg, listen = build_config(ZenohOptions())
    assert json.loads(cfg.get_json("mode")) == "peer"
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False
    assert len(listen) == 1 and listen[0].startswith("tcp/127.0.0.1:")
    assert json.loads(cfg.get_json("listen/endpoints")) == list(listen)
    ep = free_tcp_endpoint()
    cfg, listen = build_config(ZenohOptions(listen=("none",), connect=(ep,)))
    assert listen == () and json.loads(cfg.get_json("mode")) == "client"   # a listener-less peer would be cut off
    assert json.loads(cfg.get_json("connect/endpoints")) == [ep]


def test_two_default_peers_talk_only_when_told_where() -> None:
    with open_session() as a, open_session(client_options(*open_session_listen(a))) as b:
        got: list[bytes] = []
        sub = a.session.declare_subscriber("mavilc/test/**", lambda s: got.append(s.payload.to_bytes()))
        deadline = time.monotonic() + 5
        while not got and time.monotonic() < deadline:
            b.session.put("mavilc/test/x", b"hello")
            time.sleep(0.05)
        sub.undeclare()
        assert got and got[0] == b"hello"
    # a third peer with no endpoints hears nothing: no multicast scouting
    with open_session() as c, open_session(ZenohOptions(listen=("none",))) as d:
        got2: list[bytes] = []
        sub = c.session.declare_subscriber("mavilc/test/**", lambda s: got2.append(s.payload.to_bytes()))
        for _ in range(10):
            d.session.put("mavilc/test/x", b"lost")
            time.sleep(0.02)
        sub.undeclare()
        assert got2 == []


def open_session_listen(opened) -> tuple[str, ...]:  # type: ignore[no-untyped-def]
    return opened.listen


def test_config_file_and_bad_options(tmp_path: Path) -> None:
    ep = free_tcp_endpoint()
    cfg = tmp_path / "z.json5"
    cfg.write_text('{ mode: "peer", listen: { endpoints: ["%s"] }, scouting: { multicast: { enabled: false } } }' % ep)
    with open_session(ZenohOptions(config_file=cfg)) as s:
        assert s.listen == (ep,)
        with pytest.raises(ZenohConfigError, match="Address already in use|cannot open"):
            open_session(ZenohOptions(listen=(ep,)))
    with pytest.raises(ZenohConfigError, match="not found"):
        open_session(ZenohOptions(config_file=tmp_path / "missing.json5"))
    (tmp_path / "bad.json5").write_text("{ mode: ")
    with pytest.raises(ZenohConfigError, match="cannot load"):
        open_session(ZenohOptions(config_file=tmp_path / "bad.json5"))
    for bad in ("tcp/localhost", "foo/1.2.3.4:5", "tcp/:7447"):
        with pytest.raises(ZenohConfigError, match="bad Zenoh endpoint"):
            ZenohOptions(connect=(bad,))


def test_router_relays_between_peers_that_only_know_the_router() -> None:
    ep = free_tcp_endpoint()
    with open_router(ep) as router, open_session(client_options(ep)) as a, open_session(client_options(ep)) as b:
        assert router.session.info.zid() is not None
        q = a.session.declare_queryable("mavilc/r/**", lambda query: query.reply(query.key_expr, b"pong"))
        deadline = time.monotonic() + 5
        replies: list[bytes] = []
        while not replies and time.monotonic() < deadline:
            replies = [r.ok.payload.to_bytes() for r in b.session.get("mavilc/r/ping", timeout=1.0) if r.ok]
            time.sleep(0.05)
        q.undeclare()
        assert replies == [b"pong"]
        assert isinstance(a.session, zenoh.Session)
