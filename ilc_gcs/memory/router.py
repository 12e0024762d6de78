"""``python -m ilc_gcs.memory.router``: a Python Zenoh router (what the tests start when zenohd is absent).

``--listen tcp/127.0.0.1:7447`` for a plain router; ``--zenoh-config FILE.json5`` for one with TLS
and user/password authentication (``docs/zenoh.md``).
"""
from __future__ import annotations

import argparse
import signal
import sys
import threading
from pathlib import Path
from typing import Sequence

from protocol.zenoh_config import OpenedSession, ZenohConfigError, ZenohOptions, check_endpoint, open_session


def open_router(listen: str, config_file: Path | None = None) -> OpenedSession:
    """A Python Zenoh router listening on ``listen`` (or as ``config_file`` says, mode forced to router)."""
    if config_file is not None:
        return open_session(ZenohOptions(mode="router", config_file=config_file))
    return open_session(ZenohOptions(mode="router", listen=(check_endpoint(listen),)))


def main(argv: Sequence[str] | None = None) -> int:
    """Run a Zenoh router until SIGINT/SIGTERM."""
    p = argparse.ArgumentParser(prog="python -m ilc_gcs.memory.router", description=main.__doc__)
    p.add_argument("--listen", default="tcp/127.0.0.1:7447", help="router endpoint (default tcp/127.0.0.1:7447)")
    p.add_argument("--zenoh-config", type=Path, default=None, metavar="FILE.json5",
                   help="router configuration file (its mode must be router); replaces --listen")
    args = p.parse_args(argv)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        router = open_router(args.listen, args.zenoh_config)
    except ZenohConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"zenoh router {router.session.zid()} listening on {','.join(router.listen) or args.listen}", flush=True)
    with router:
        stop.wait()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
