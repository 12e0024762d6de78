"""``mavilc-store``: the memory store as its own process."""
from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
from pathlib import Path
from typing import Sequence

from ilc_gcs.memory.store.service import MemoryStore
from protocol.memory_key import SigningKeyError, add_memory_key_argument, load_memory_key
from protocol.zenoh_config import ZenohConfigError, add_zenoh_arguments, open_session, options_from_args
from protocol.zenoh_keys import STORE_KEY_EXPR

DEFAULT_ROOT = Path.home() / ".local" / "share" / "mavilc" / "store"


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of mavilc-store; returns the exit code."""
    p = argparse.ArgumentParser(
        prog="mavilc-store",
        description="Keep every mavilc iteration record durably and answer Zenoh queries on "
                    f"{STORE_KEY_EXPR} (latest, iter/<k>, iter/*). Runs until SIGINT/SIGTERM.")
    p.add_argument("--root", type=Path, default=DEFAULT_ROOT, help=f"storage directory (default {DEFAULT_ROOT})")
    p.add_argument("--key-expr", default=STORE_KEY_EXPR, help=f"key expression to store (default {STORE_KEY_EXPR})")
    p.add_argument("-v", "--verbose", action="store_true", help="log every stored key")
    add_memory_key_argument(p)
    add_zenoh_arguments(p)
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO, stream=sys.stderr,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        fleet_key = load_memory_key(args.memory_key)
        opened = open_session(options_from_args(args))
    except (ZenohConfigError, SigningKeyError) as exc:
        print(f"mavilc-store: {exc}", file=sys.stderr)
        return 2
    with opened, MemoryStore(opened.session, args.root, args.key_expr, fleet_key) as store:
        print(f"mavilc-store ready root={args.root} keys={len(store.disk.keys())} "
              f"listen={','.join(opened.listen) or '-'} records={'signed only' if fleet_key else 'any'}", flush=True)
        stop.wait()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
