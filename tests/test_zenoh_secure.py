"""A secured Zenoh network (issue 12): a router with TLS and user/password authentication (zenoh's own
``transport/link/tls`` and ``transport/auth/usrpwd``), no zenohd needed (``python -m ilc_gcs.memory.router``).

The store, the plant and the ground station connect through it with their own credentials and the CA,
the take-off's records land in the store and the plant's telemetry reaches a subscriber; a client with
a wrong password can neither read nor write memory. The CA and the router's certificate are made here
with openssl (nothing committed); every endpoint is on 127.0.0.1.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from gcs_process import start_plant, stop
from memory_process import PLANT, fly, stored_files
from plant_process import free_udp_port
from test_memory_auth import _memory_record
from test_zenoh_session import Proc

from ilc_gcs.memory.client import MemoryClient, MemoryUnavailableError
from protocol.records import decode_record, encode_record
from protocol.telemetry import decode_telemetry
from protocol.zenoh_config import ZenohConfigError, ZenohOptions, free_tcp_port, open_session
from protocol.zenoh_keys import latest_key, telemetry_selector

pytestmark = pytest.mark.timeout(240)
USERS = {"store": "store-secret", "plant": "plant-secret", "gcs": "gcs-secret"}


def _certificates(d: Path) -> None:
    """A throw-away CA and a router certificate for localhost / 127.0.0.1, signed by it (openssl)."""
    if shutil.which("openssl") is None:
        pytest.skip("openssl is not installed: cannot make the test certificates")
    def run(*args: str) -> None:
        subprocess.run(["openssl", *args], cwd=d, check=True, capture_output=True, timeout=60)
    ec = ("-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256", "-nodes")
    run("req", "-x509", *ec, "-keyout", "ca.key", "-out", "ca.pem", "-days", "1", "-subj", "/CN=mavilc test CA")
    run("req", *ec, "-keyout", "router.key", "-out", "router.csr", "-subj", "/CN=localhost")
    (d / "ext.cnf").write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\nbasicConstraints=CA:FALSE\n"
                               "extendedKeyUsage=serverAuth\n")
    run("x509", "-req", "-in", "router.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial",
        "-out", "router.pem", "-days", "1", "-extfile", "ext.cnf")
    for key in ("ca.key", "router.key"):
        os.chmod(d / key, 0o600)


def _write(path: Path, config: dict) -> Path:
    path.write_text(json.dumps(config, indent=2))
    os.chmod(path, 0o600)                       # it holds a password
    return path


def _client_config(d: Path, endpoint: str, user: str, password: str) -> Path:
    """What docs/zenoh.md gives every process: client mode, the router's tls endpoint, the CA, its credentials."""
    return _write(d / f"{user}-{password}.json5", {
        "mode": "client", "connect": {"endpoints": [endpoint]}, "scouting": {"multicast": {"enabled": False}},
        "transport": {"link": {"tls": {"root_ca_certificate": str(d / "ca.pem")}},
                      "auth": {"usrpwd": {"user": user, "password": password}}}})


def _router_config(d: Path, endpoint: str) -> Path:
    (d / "users.txt").write_text("".join(f"{u}:{p}\n" for u, p in USERS.items()))
    os.chmod(d / "users.txt", 0o600)
    return _write(d / "router.json5", {
        "mode": "router", "listen": {"endpoints": [endpoint]}, "scouting": {"multicast": {"enabled": False}},
        "transport": {"link": {"tls": {"listen_private_key": str(d / "router.key"),
                                       "listen_certificate": str(d / "router.pem")}},
                      "auth": {"usrpwd": {"user": "router", "password": "router-secret",
                                          "dictionary_file": str(d / "users.txt")}}}})


def test_tls_and_password_router_carries_memory_and_telemetry_keeps_a_wrong_password_out(tmp_path: Path) -> None:
    d = tmp_path / "pki"
    d.mkdir()
    _certificates(d)
    endpoint = f"tls/localhost:{free_tcp_port()}"
    root = tmp_path / "store"
    procs: list[Proc] = []
    plant = None
    try:
        router = Proc([sys.executable, "-m", "ilc_gcs.memory.router",
                       "--zenoh-config", str(_router_config(d, endpoint))], "router")
        procs.append(router)
        router.wait_line("listening on", timeout_s=30)
        store = Proc([sys.executable, "-m", "ilc_gcs.memory.store.cli", "--root", str(root), "--zenoh-config",
                      str(_client_config(d, endpoint, "store", USERS["store"]))], "store")
        procs.append(store)
        store.wait_line("mavilc-store ready", timeout_s=30)
        with open_session(ZenohOptions(config_file=_client_config(d, endpoint, "gcs", USERS["gcs"]))) as tool:
            telemetry: list[bytes] = []
            sub = tool.session.declare_subscriber(telemetry_selector("q5"),
                                                  lambda s: telemetry.append(s.payload.to_bytes()))
            port = free_udp_port()
            plant = start_plant(port, [*PLANT, "--vehicle-id", "q5", "--zenoh-config",
                                       str(_client_config(d, endpoint, "plant", USERS["plant"]))])
            proc = fly(port, ["--mission", "takeoff", "--vehicle-id", "q5", "--iterations", "1", "--no-store",
                              "--zenoh-config", str(_client_config(d, endpoint, "gcs", USERS["gcs"]))])
            assert proc.returncode == 0, proc.stdout + proc.stderr
            sub.undeclare()
            assert telemetry and decode_telemetry(telemetry[-1]).vehicle_id == "q5"     # plant -> router -> us
            stored = stored_files(root)
            assert decode_record(stored[latest_key("q5", "takeoff")]).k == 1          # gcs -> router -> store
            n_telemetry = len(telemetry)

            # a wrong password: a client cannot even open its session ...
            with pytest.raises(ZenohConfigError, match="cannot open Zenoh session"):
                open_session(ZenohOptions(config_file=_client_config(d, endpoint, "gcs", "wrong")))
            ls = subprocess.run([sys.executable, "-m", "ilc_gcs.cli", "memory", "ls", "q5/takeoff", "--zenoh-config",
                                 str(_client_config(d, endpoint, "gcs", "guess"))], capture_output=True, text=True,
                                timeout=60)
            assert ls.returncode == 2 and "cannot open Zenoh session" in ls.stderr, ls.stdout + ls.stderr
            # ... and a peer (which opens without a link) neither reads nor writes through the router
            peer_cfg = json.loads(_client_config(d, endpoint, "store", "wrong").read_text())
            peer = _write(d / "peer-wrong.json5", {**peer_cfg, "mode": "peer", "listen": {"endpoints": []}})
            with open_session(ZenohOptions(config_file=peer)) as intruder:
                with pytest.raises(MemoryUnavailableError):
                    MemoryClient(intruder.session, timeout_s=1.0).latest("q5", "takeoff")
                intruder.session.put(latest_key("q5", "takeoff"), encode_record(_memory_record(7, vehicle="q5")))
                intruder.session.put(latest_key("q6", "takeoff"), encode_record(_memory_record(7, vehicle="q6")))
                # barrier, the intruder's session still open: a put by the rightful client, confirmed on disk
                MemoryClient(tool.session, timeout_s=10).put_record(_memory_record(2, vehicle="q5"))
    finally:
        stop(plant)
        for p in reversed(procs):
            p.kill()
    after = stored_files(root)
    assert decode_record(after[latest_key("q5", "takeoff")]).k == 2 and latest_key("q6", "takeoff") not in after
    print(f"through tls+usrpwd: {n_telemetry} telemetry samples, records {sorted(after)}")
