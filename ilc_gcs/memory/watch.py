"""``ilc-gcs watch``: live telemetry and iteration-summary lines read from Zenoh."""
from __future__ import annotations

import queue
import sys
import time
from typing import TextIO

import zenoh

from protocol.records import RecordError, decode_summary
from protocol.telemetry import decode_telemetry
from protocol.zenoh_config import undeclare
from protocol.zenoh_keys import summary_selector, telemetry_selector


def format_sample(sample: zenoh.Sample) -> str:
    """One output line for a telemetry or summary sample; raise ``RecordError`` if it is invalid."""
    key = str(sample.key_expr)
    payload = sample.payload.to_bytes()
    if "/telemetry/" in key:
        return "telemetry " + decode_telemetry(payload).line()
    vehicle, mission, summary = decode_summary(payload)
    return summary.progress_line(f"summary {vehicle}/{mission}")


def watch(session: zenoh.Session, vehicle: str | None = None, duration_s: float | None = None,
          count: int | None = None, telemetry: bool = True, summaries: bool = True,
          max_rate_hz: float = 0.0, out: TextIO = sys.stdout, err: TextIO = sys.stderr) -> int:
    """Print lines until ``duration_s`` elapses or ``count`` lines were printed; return the count.

    ``max_rate_hz`` > 0 thins telemetry lines per vehicle (summaries always print). Invalid
    payloads (the decoders raise only ``RecordError`` subclasses for any malformed payload) print
    one warning line on ``err`` naming the key and the problem, and watching goes on.
    """
    if duration_s is None and count is None:
        duration_s = float("inf")
    inbox: queue.SimpleQueue[zenoh.Sample] = queue.SimpleQueue()
    subs = []
    if telemetry:
        subs.append(session.declare_subscriber(telemetry_selector(vehicle), inbox.put))
    if summaries:
        subs.append(session.declare_subscriber(summary_selector(vehicle), inbox.put))
    printed = 0
    last_line_t: dict[str, float] = {}
    deadline = time.monotonic() + (duration_s if duration_s is not None else float("inf"))
    try:
        while count is None or printed < count:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                break
            try:
                sample = inbox.get(timeout=min(remaining, 0.5))
            except queue.Empty:
                continue
            key = str(sample.key_expr)
            now = time.monotonic()
            if max_rate_hz > 0 and "/telemetry/" in key and now - last_line_t.get(key, -1e9) < 1.0 / max_rate_hz:
                continue
            try:
                line = format_sample(sample)
            except RecordError as exc:
                print(f"warning: ignoring bad payload on {key} ({type(exc).__name__}): {exc}", file=err, flush=True)
                continue
            last_line_t[key] = now
            print(line, file=out, flush=True)
            printed += 1
    finally:
        undeclare(*subs)
    return printed
