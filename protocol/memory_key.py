"""``--memory-key FILE``: the fleet key that signs and checks iteration records, for every process.

The key file follows ``protocol.signing.load_signing_key`` (32 raw bytes, 64 hex characters or a
passphrase hashed with SHA-256; refused if its group or others can read it, as ssh does), so one
file can serve both MAVLink signing and the memory, or each its own.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from protocol.signing import SigningKeyError, load_signing_key

__all__ = ["SigningKeyError", "add_memory_key_argument", "load_memory_key"]

MEMORY_KEY_HELP = ("fleet key of the iteration memory: records are signed with it (HMAC-SHA256) and unsigned or "
                   "wrongly signed ones refused; 32 raw bytes, 64 hex characters or a passphrase, chmod 600")


def add_memory_key_argument(parser: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """Add ``--memory-key FILE`` (default: none, records unsigned and accepted unsigned)."""
    parser.add_argument("--memory-key", type=Path, default=None, metavar="FILE", help=MEMORY_KEY_HELP)


def load_memory_key(path: Path | str | None) -> bytes | None:
    """The fleet key in ``path`` (None without one); ``SigningKeyError`` saying why a file is refused."""
    return None if path is None else load_signing_key(path)
