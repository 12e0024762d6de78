"""MAVLink 2 signing for both sides: the key file, pymavlink's setup_signing, and a stricter check.

Key file (``--signing-key FILE``), as MAVProxy's ``signing setup`` understands keys: exactly 32 raw
bytes; or 64 hexadecimal characters; or else a passphrase (one line), whose SHA-256 is the key, so
the same passphrase works in MAVProxy and here. A key file that its group or others can read or
write is refused, as ssh refuses a private key (chmod 600).

Signing is set up with pymavlink's own ``mavfile.setup_signing``. Its signature check is replaced
(:meth:`SigningGuard.check_signature`, called by protocol.mavlink_io.Parser) for two reasons:
pymavlink records a stream's timestamp before it checks the hash, so one forged frame with a future
timestamp would lock out the real sender; and the rejections are counted here by reason: ``unsigned``,
``bad signature``, ``old timestamp`` (a replay, or a timestamp not newer than the stream's last), ``unknown link`` (a
new stream whose timestamp is over a minute older than ours). The timestamps (our own and every
stream's) can be kept in a state file, so that a frame recorded before a restart is refused after it.
"""
from __future__ import annotations

import hashlib
import json
import os
import stat
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

KEY_BYTES = 32
EPOCH_2015_UNIX_S = 1_420_070_400
TICKS_PER_S = 100_000                 # signing timestamps count 10 us since 2015-01-01
NEW_STREAM_MAX_AGE_TICKS = 60 * TICKS_PER_S
REASONS = ("unsigned", "bad signature", "old timestamp", "unknown link")
# The messages MAVLink's signing spec lets a signing system accept unsigned (a radio's own status).
UNSIGNED_ALLOWED_MSG_IDS = frozenset({109})      # RADIO_STATUS
SAVE_PERIOD_S = 10.0           # the timestamps are saved at most this often (SigningGuard.maybe_save)
REPORT_PERIOD_S = 10.0         # a STATUSTEXT summary of rejections at most this often


@dataclass(frozen=True)
class SigningOptions:
    """``--signing-key FILE`` [``--require-signing``] [``--signing-state FILE``]."""

    key_path: str | None = None
    require: bool = False
    state_path: str | None = None          # None: KEY_FILE.state next to the key

    def __post_init__(self) -> None:
        if self.require and self.key_path is None:
            raise ValueError("--require-signing needs --signing-key FILE")

    def guard(self, on_first: Callable[[str], None]) -> "SigningGuard | None":
        """The guard for these options (the key loaded and checked), or None without a key."""
        if self.key_path is None:
            return None
        state = self.state_path if self.state_path is not None else self.key_path + ".state"
        return SigningGuard(load_signing_key(self.key_path), self.require, on_first, state)


class SigningKeyError(ValueError):
    """A key file that cannot be used; the message says why and what to do."""


def passphrase_key(passphrase: str) -> bytes:
    """MAVProxy's ``signing setup <passphrase>``: the key is SHA-256 of the passphrase."""
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def load_signing_key(path: str | Path) -> bytes:
    """The 32-byte key in ``path`` (raw, hex or passphrase); SigningKeyError if unusable."""
    p = Path(path)
    try:
        st = p.stat()
        raw = p.read_bytes()
    except OSError as exc:
        raise SigningKeyError(f"signing key {p}: {exc.strerror}") from None
    if st.st_mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise SigningKeyError(f"signing key {p} is accessible by others (mode {stat.S_IMODE(st.st_mode):04o}): "
                              f"chmod 600 {p}")
    if len(raw) == KEY_BYTES:
        return raw
    text = raw.decode("utf-8", "replace").strip()
    if not text:
        raise SigningKeyError(f"signing key {p} is empty")
    if len(text) == 2 * KEY_BYTES and all(c in "0123456789abcdefABCDEF" for c in text):
        return bytes.fromhex(text)
    return passphrase_key(text)


def now_ticks() -> int:
    """The signing clock now: 10 us units since 2015-01-01 (as pymavlink's setup_signing)."""
    return int((max(time.time(), EPOCH_2015_UNIX_S) - EPOCH_2015_UNIX_S) * TICKS_PER_S)


class SigningGuard:
    """One link's signing: setup, the check, unsigned policy, counters, persisted timestamps."""

    def __init__(self, key: bytes, require: bool, on_first: Callable[[str], None],
                 state_path: str | Path | None = None) -> None:
        if len(key) != KEY_BYTES:
            raise SigningKeyError(f"a signing key has {KEY_BYTES} bytes, got {len(key)}")
        self.key = key
        self.require = require
        self.on_first = on_first
        self.state_path = Path(state_path) if state_path is not None else None
        self.rejected = {r: 0 for r in REASONS}
        self.rejected_total = 0                              # sum(rejected.values()), kept as frames are rejected
        self.accepted_unsigned = 0
        self._failed_check = False
        self._late_last: dict[tuple[int, int, int], int] = {}     # check_late: the last accepted per stream
        self._mavs: list[Any] = []
        self._next_save_s = 0.0
        self.report: Callable[[str], None] | None = None     # a STATUSTEXT sender for the periodic summary
        self._next_report_s = 0.0
        self._reported_total = 0

    # ----- setup -----
    def install(self, conn: Any, link_id: int) -> None:
        """pymavlink's setup_signing on ``conn`` (a mavfile) and the kept stream timestamps; the endpoint
        checks frames with :meth:`check_signature` (protocol.mavlink_io.Parser). One guard may serve
        several links: counters and the state file are shared."""
        streams, ts = self._load_state()
        conn.setup_signing(self.key, sign_outgoing=True, allow_unsigned_callback=self.allow_unsigned,
                           initial_timestamp=max(now_ticks(), ts + 1), link_id=link_id)
        conn.mav.signing.stream_timestamps.update(streams)
        self._mavs.append(conn.mav)

    # ----- receiving -----
    def check_signature(self, mav: Any, msgbuf: bytearray, src_system: int, src_component: int,
                        late_floor: int | None = None) -> bool:
        """The hash first, then the timestamp; a stream's timestamp moves only on a good frame. The
        signature block is the last 13 bytes: link id, 48-bit little-endian timestamp, 6 bytes of
        SHA-256(key + the frame up to them); read in place (no copies: it runs on every signed frame).
        ``late_floor``: the frame was kept since it came (:meth:`check_late`)."""
        signing = mav.signing
        self._failed_check = True
        if hashlib.sha256(signing.secret_key + msgbuf[:-6]).digest()[:6] != msgbuf[-6:]:
            return self._reject("bad signature", src_system, src_component)
        timestamp = int.from_bytes(msgbuf[-12:-6], "little")
        stream = (msgbuf[-13], src_system, src_component)
        if late_floor is None:
            last = signing.stream_timestamps.get(stream)
            new = last is None
        else:
            last, new = max(late_floor, self._late_last.get(stream, -1)), late_floor < 0
        if last is not None and timestamp <= last:
            return self._reject("old timestamp", src_system, src_component)
        if new and timestamp + NEW_STREAM_MAX_AGE_TICKS < signing.timestamp:
            return self._reject("unknown link", src_system, src_component)
        if late_floor is None:
            signing.stream_timestamps[stream] = timestamp
            if timestamp > signing.timestamp:
                signing.timestamp = timestamp
        else:
            self._late_last[stream] = timestamp
        self._failed_check = False
        return True

    def stream_floor(self, mav: Any, packet: bytearray) -> int:
        """A signed MAVLink 2 packet kept to be checked later (protocol.mavlink_io.Endpoint.defer): its
        stream's last accepted timestamp as it arrives (-1: a new stream), for :meth:`check_late`."""
        last = mav.signing.stream_timestamps.get((packet[-13], packet[5], packet[6]))
        return -1 if last is None else int(last)

    def check_late(self, mav: Any, msgbuf: bytearray, src_system: int, src_component: int, floor: int) -> bool:
        """The check of a frame kept since it arrived, when its stream has moved on past it: the hash
        first; then its timestamp must be newer than its stream's was when it came (``floor``, from
        :meth:`stream_floor`) and than the last frame accepted late on that stream (late frames are
        checked in the order they came). A replayed copy repeats a timestamp (refused as old), a frame
        replayed after its stream moved on arrives with a newer floor (refused as old). A late frame never
        moves its stream's timestamp (the frames checked at once do)."""
        return self.check_signature(mav, msgbuf, src_system, src_component, floor)

    def allow_unsigned(self, _mav: Any, msg_id: int) -> bool:
        """pymavlink's callback: after a failed check (never accepted), or for an unsigned frame."""
        if self._failed_check:
            self._failed_check = False
            return False
        if self.require and msg_id not in UNSIGNED_ALLOWED_MSG_IDS:
            self._reject("unsigned", None, None)
            return False
        self.accepted_unsigned += 1
        if self.accepted_unsigned == 1 and msg_id not in UNSIGNED_ALLOWED_MSG_IDS:
            self.on_first(f"signing: accepting unsigned MAVLink (message {msg_id} first); "
                          "signing is not required on this link")
        return True

    def _reject(self, reason: str, src_system: int | None, src_component: int | None) -> bool:
        self.rejected[reason] += 1
        self.rejected_total += 1
        if self.rejected[reason] == 1:
            who = "" if src_system is None else f" from {src_system}/{src_component}"
            self.on_first(f"signing: rejecting frames: {reason}{who} (counted; reported once per reason)")
        return False

    def summary(self) -> str | None:
        """``signing: rejected N (unsigned a, bad signature b, ...)`` or None if none was rejected."""
        total = self.rejected_total
        if not total:
            return None
        return f"signing: rejected {total} frame(s) (" + ", ".join(f"{r} {n}" for r, n in self.rejected.items()) + ")"

    # ----- persisted timestamps -----
    def _load_state(self) -> tuple[dict[tuple[int, int, int], int], int]:
        if self.state_path is None or not self.state_path.exists():
            return {}, 0
        try:
            data = json.loads(self.state_path.read_text())
            streams = {(int(s[0]), int(s[1]), int(s[2])): int(s[3]) for s in data["streams"]}
            return streams, int(data["timestamp"])
        except (OSError, ValueError, KeyError, TypeError, IndexError) as exc:
            raise SigningKeyError(f"signing state {self.state_path}: unreadable ({exc}); "
                                  "remove it to start the timestamps afresh") from None

    def tick(self, now_s: float) -> None:
        """What an endpoint does on each receive: maybe_save, maybe_report (one comparison each, when not due)."""
        if now_s >= self._next_save_s:
            self.maybe_save(now_s)
        if self.rejected_total != self._reported_total:
            self.maybe_report(now_s)

    def maybe_save(self, now_s: float, period_s: float = SAVE_PERIOD_S) -> None:
        """save_state at most every ``period_s`` (as ArduPilot stores its signing timestamp)."""
        if now_s >= self._next_save_s:
            self._next_save_s = now_s + period_s
            self.save_state()

    def maybe_report(self, now_s: float, period_s: float = REPORT_PERIOD_S) -> None:
        """A short summary through ``report`` (a STATUSTEXT) when more were rejected, at most every ``period_s``."""
        total = self.rejected_total
        if self.report is None or total == self._reported_total or now_s < self._next_report_s:
            return
        self._next_report_s = now_s + period_s
        self._reported_total = total
        r = self.rejected
        self.report(f"Signing rejected {total}: u{r['unsigned']} b{r['bad signature']} "
                    f"o{r['old timestamp']} l{r['unknown link']}")

    def save_state(self) -> None:
        """Write our timestamp and every stream's (write-and-rename, owner-only)."""
        if self.state_path is None or not self._mavs:
            return
        streams: dict[tuple[int, int, int], int] = {}
        for mav in self._mavs:
            for k, v in mav.signing.stream_timestamps.items():
                streams[k] = max(int(v), streams[k]) if k in streams else int(v)
        data = {"timestamp": max(int(m.signing.timestamp) for m in self._mavs),
                "streams": [[k[0], k[1], k[2], v] for k, v in sorted(streams.items())]}
        tmp = self.state_path.with_suffix(self.state_path.suffix + ".tmp")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "w") as f:
            json.dump(data, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.state_path)

    # ----- SETUP_SIGNING -----
    def setup_signing(self, msg: Any, key_path: str | Path | None) -> str | None:
        """MAVLink's SETUP_SIGNING, as ArduPilot takes it, but only when the message itself was signed
        with the current key: the new key (an all-zero one, which would switch signing off, is refused)
        and the initial timestamp, kept in ``key_path`` (mode 600). Returns why it was refused, or None."""
        if not getattr(msg, "_signed", False):
            return "SETUP_SIGNING refused: only over a signed link"
        key = bytes(msg.secret_key)
        if len(key) != KEY_BYTES or not any(key):
            return "SETUP_SIGNING refused: an all-zero key would switch signing off"
        self.key = key
        for mav in self._mavs:
            mav.signing.secret_key = key
            mav.signing.timestamp = max(int(mav.signing.timestamp), int(msg.initial_timestamp))
        if key_path is not None:
            p = Path(key_path)
            tmp = p.with_suffix(p.suffix + ".tmp")
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
            with os.fdopen(fd, "wb") as f:
                f.write(key)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, p)
        self.save_state()
        return None
